"""Statics: eq. (11)/(21)/(22) hand calculations, pull sharing, tensions, payload sag (Table IV)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from skills.models import cables as C
from skills.models import statics as S
from skills.models.arm import Arm
from skills.models.kinematics import forward_kinematics

G = 9.80665e-3  # N per g


def test_eq11_single_gap_by_hand() -> None:
    g_l, g_r, k, r, b = 2.0, 0.3, 1500.0, 5.0, 0.15
    hand = ((g_l * math.sin(b) + g_r * math.sin(b / 2)) * r + k * b) / (r * math.cos(b / 2))
    assert float(S.gap_actuation_force_n(g_l, g_r, k, r, b)) == pytest.approx(hand, abs=1e-9)


def test_eq21_tip_section_by_hand(arm: Arm) -> None:
    k_idx = arm.n_sections - 1
    sec = arm.sections[k_idx]
    payload = 120.0
    beta = 1.1
    g_l = (payload + arm.end_effector.mass_g) * G  # nothing distal to the tip section
    g_r = sec.mass_g * G
    # rods: I = 2 * pi d^4 / 64, joint k = E_b I / l_j, section k = joint k / n
    i_twin = 2 * math.pi * sec.joint_thickness_mm**4 / 64
    k = sec.effective_bending_modulus_mpa * i_twin / sec.joint_length_mm / sec.n_segments
    s_mm, r = sec.length_mm, sec.cable_radius_mm
    hand = ((g_l * math.sin(beta) + g_r * math.sin(beta / 2)) * s_mm / beta + k * beta) / r
    q = arm.zero_q()
    q[k_idx] = [beta * math.sin(0.4), beta * math.cos(0.4)]  # any direction: eq. (21) uses |beta|
    f = S.actuation_force_n(arm, q, payload)
    assert f[k_idx] == pytest.approx(hand, abs=1e-9)

    # buckling, eq. (22), K = 2: only the tip section's own 4 cables pass its joints
    p_cr = math.pi**2 * sec.youngs_modulus_mpa * i_twin / (2.0 * sec.joint_length_mm) ** 2
    assert S.critical_load_n(arm)[k_idx] == pytest.approx(p_cr, abs=1e-9)
    pulls = S.pull_forces_n(arm, q, payload)[2 * k_idx : 2 * k_idx + 2]
    load = 4 * arm.cable.pretension_n + abs(pulls[0]) + abs(pulls[1])
    assert S.joint_load_n(arm, q, payload)[k_idx] == pytest.approx(load, abs=1e-9)
    assert S.buckling_margin(arm, q, payload)[k_idx] == pytest.approx(p_cr / load, abs=1e-9)


def test_section_loads(arm: Arm) -> None:
    g_l, g_r = S.section_loads_n(arm, 200.0)
    masses = np.array([s.mass_g for s in arm.sections])
    assert g_l[0] == pytest.approx((200.0 + arm.end_effector.mass_g + masses[1:].sum()) * G)
    assert g_l[-1] == pytest.approx((200.0 + arm.end_effector.mass_g) * G)
    np.testing.assert_allclose(g_r, masses * G)


def test_eq21_continuous_at_straight(arm: Arm) -> None:
    f0 = S.actuation_force_n(arm, arm.zero_q(), 100.0)
    q = np.full((arm.n_sections, 2), 1e-7)
    np.testing.assert_allclose(S.actuation_force_n(arm, q, 100.0), f0, rtol=1e-5)
    g_l, g_r = S.section_loads_n(arm, 100.0)
    r = np.array([s.cable_radius_mm for s in arm.sections])
    np.testing.assert_allclose(f0, (g_l + 0.5 * g_r) * arm.section_lengths_mm / r, rtol=1e-12)


def test_pulls_carry_the_section_moment(arm: Arm) -> None:
    rng = np.random.default_rng(1)
    q = rng.uniform(-1.2, 1.2, (arm.n_sections, 2))
    fa = S.actuation_force_n(arm, q, 150.0)
    p = S.pull_forces_n(arm, q, 150.0).reshape(-1, 2)
    ang = np.array([s.cable_angle_rad for s in arm.sections])
    # back-rotate the pair forces into (beta1, beta2) moments: must be F_a along the bend
    m1 = p[:, 0] * np.cos(ang) + p[:, 1] * np.sin(ang)
    m2 = -p[:, 0] * np.sin(ang) + p[:, 1] * np.cos(ang)
    beta = np.hypot(q[:, 0], q[:, 1])
    np.testing.assert_allclose(m1, fa * q[:, 0] / beta, atol=1e-9)
    np.testing.assert_allclose(m2, fa * q[:, 1] / beta, atol=1e-9)


def test_joint_load_counts_all_passing_cables(arm: Arm) -> None:
    load = S.joint_load_n(arm, arm.zero_q(), 0.0)
    pulls = np.abs(S.pull_forces_n(arm, arm.zero_q(), 0.0)).sum()
    assert load[0] == pytest.approx(48 * arm.cable.pretension_n + pulls)
    assert np.all(np.diff(load) < 0)  # fewer cables toward the tip


def test_paper_design_case_is_within_limits(arm: Arm) -> None:
    """90 deg bend with 200 g: every cable stays under its limit and no joint buckles."""
    q = np.zeros((arm.n_sections, 2))
    q[:, 0] = math.pi / 2
    pulls = np.abs(S.pull_forces_n(arm, q, 200.0))
    assert np.all(pulls + arm.cable.pretension_n < arm.cable.tension_limit_n)
    assert np.all(S.buckling_margin(arm, q, 200.0) > 1.0)


def _balance_residual(arm: Arm, q: np.ndarray, payload: float, t: np.ndarray) -> tuple[float, float]:
    """|-J_L^T T - K_j q - dV/dq| (the static balance of the 24 generalised forces), and |tau|."""
    jl = C._cables_eval(arm)(q.reshape(-1))[1].copy()
    dv, dz = S._gravity_grads(arm, q)
    kj = np.repeat([s.section_stiffness_nmm_per_rad for s in arm.sections], 2)
    tau = kj * q.reshape(-1) + dv + payload * G * dz
    return float(np.max(np.abs(-jl.T @ t - tau))), float(np.max(np.abs(tau)))


def test_holding_pulls_balance_the_arm(arm: Arm) -> None:
    rng = np.random.default_rng(2)
    for payload in (0.0, 150.0):
        q = rng.uniform(-1.0, 1.0, (arm.n_sections, 2))
        f = S.holding_pulls_n(arm, q, payload)
        t = np.full(48, arm.cable.pretension_n)
        t[0::2] += np.maximum(f, 0)
        t[1::2] += np.maximum(-f, 0)
        res, tau = _balance_residual(arm, q, payload, t)
        assert res < 1e-9 * max(tau, 1.0)


def test_holding_pulls_payload_term_matches_the_tip_jacobian(arm: Arm) -> None:
    """The payload's share of the pulls is J_s^-T of its generalised force -J_tcp,z^T (m g)."""
    from skills.models.kinematics import tip_jacobian

    q = S.table_iv_q(arm)
    d = S.holding_pulls_n(arm, q, 100.0) - S.holding_pulls_n(arm, q, 0.0)
    js = C.spool_jacobian(arm, q)
    jz = tip_jacobian(arm, q, tcp=True)[2]
    # |f| enters the balance through the small mismatch term only: compare to 1 %
    np.testing.assert_allclose(js.T @ d, 100.0 * G * jz, rtol=0.01, atol=1e-3 * np.abs(100.0 * G * jz).max())


def test_holding_pulls_signs(arm: Arm) -> None:
    # straight and horizontal: the tip section (no cables pass it) holds its end-effector up
    # with its +z cable; further back, the distal cables share the moment (coupling)
    f = S.holding_pulls_n(arm, arm.zero_q(), 0.0)
    assert f[22] > 0 and abs(f[23]) < 0.2 * f[22]
    # a section bent toward +y with the others straight: its y pair pulls the first cable
    q = arm.zero_q()
    q[11, 1] = 1.2
    f2 = S.holding_pulls_n(arm, q, 0.0)
    assert f2[23] > 0.5 * arm.sections[11].section_stiffness_nmm_per_rad * 1.2 / arm.sections[11].cable_radius_mm


def test_cable_tensions(arm: Arm) -> None:
    rng = np.random.default_rng(2)
    q = rng.uniform(-1.0, 1.0, (arm.n_sections, 2))
    s = C.spool_positions(arm, q)
    t = S.cable_tensions_n(arm, q, s, 100.0)
    pulls = S.holding_pulls_n(arm, q, 100.0)
    kc = S.cable_stiffness_n_per_mm(arm)
    mm = C.pair_mismatch_mm(arm, q)
    pre = arm.cable.pretension_n
    np.testing.assert_allclose(t[0::2], pre + np.maximum(pulls, 0) + kc[0::2] * mm / 2, atol=1e-6)
    np.testing.assert_allclose(t[1::2], pre + np.maximum(-pulls, 0) + kc[1::2] * mm / 2, atol=1e-6)
    # the payload counts once: the sagged configuration (same spools) gives nearly the same
    # tensions, not the extra stretch of the sag on top of the statics
    qs = S.payload_sag_q(arm, q, 200.0)
    t_sag = S.cable_tensions_n(arm, qs, s, 200.0)
    t_nom = S.cable_tensions_n(arm, q, s, 200.0)
    t_none = S.cable_tensions_n(arm, q, s, 0.0)
    assert np.max(np.abs(t_sag - t_nom)) < 0.3 * np.max(np.abs(t_nom - t_none))
    assert np.max(t_nom - t_none) > 5.0  # 200 g is felt
    # shorter cables are stiffer
    assert np.all(np.diff(kc[0::4]) < 0)


def test_cable_tensions_spools_out_of_reach_show_as_stretch(arm: Arm) -> None:
    q = arm.zero_q()
    s = np.zeros(arm.n_dof)
    s[0] = 1e6  # no configuration gives this: the spool error stretches cable 0 and slackens 1
    t = S.cable_tensions_n(arm, q, s, 0.0)
    assert t[0] > arm.cable.tension_limit_n and t[1] == 0.0


def test_payload_sag_table_iv_within_5_percent(arm: Arm) -> None:
    q = S.table_iv_q(arm)
    for m, want in S.TABLE_IV_DEFLECTION_MM.items():
        got = S.tcp_deflection_mm(arm, q, m)
        assert abs(got - want) / want < 0.05, (m, got, want)


def test_payload_sag_physics(arm: Arm) -> None:
    q = S.table_iv_q(arm)
    np.testing.assert_array_equal(S.payload_sag_q(arm, q, 0.0), q)
    qs = S.payload_sag_q(arm, q, 200.0)
    a = forward_kinematics(arm, q).tcp_pose[:3, 3]
    b = forward_kinematics(arm, qs).tcp_pose[:3, 3]
    assert b[2] < a[2]  # the load pulls the TCP down
    assert (a[2] - b[2]) > 0.8 * np.linalg.norm(b - a)  # mostly along gravity
    # proportional to the scale and (nearly) to the load
    d1 = S.tcp_deflection_mm(arm, q, 100.0, compliance_scale=1.0)
    d2 = S.tcp_deflection_mm(arm, q, 100.0, compliance_scale=2.0)
    assert d2 == pytest.approx(2 * d1, rel=0.02)
    assert S.tcp_deflection_mm(arm, q, 200.0) == pytest.approx(2 * S.tcp_deflection_mm(arm, q, 100.0), rel=0.03)
    with pytest.raises(ValueError, match="payload"):
        S.payload_sag_q(arm, q, -1.0)


def test_stiffness_is_symmetric_positive_definite(arm: Arm) -> None:
    k = S.q_stiffness_nmm_per_rad(arm, S.table_iv_q(arm))
    np.testing.assert_allclose(k, k.T, atol=1e-6 * np.abs(k).max())
    assert np.all(np.linalg.eigvalsh(k) > 0)


def test_shipped_scale_is_the_calibrated_one(arm: Arm) -> None:
    assert S.calibrate_compliance_scale(arm) == pytest.approx(arm.compliance_scale, rel=0.01)
