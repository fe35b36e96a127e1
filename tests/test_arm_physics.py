"""The as-built arm's physics (hw_sim.arm_physics, hw_sim.friction) against closed forms and the paper."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from hw_sim import as_built as AB
from hw_sim.arm_physics import ArmPhysics, chord_length_mm
from hw_sim.friction import CableSlip, capstan_ratio, tension_along
from skills.models import insertion, kinematics, statics
from skills.models.arm import Arm

G = 9.80665e-3


def _homed(arm: Arm, ab: AB.AsBuilt, payload_g: float = 0.0, feed_mm: float | None = None) -> ArmPhysics:
    """The physics of ``ab``, homed as the pack is: at rest at the feed, the encoders read the model's rest spools."""
    ph = ArmPhysics(arm, ab, payload_g)
    f = arm.total_length_mm if feed_mm is None else feed_mm
    ph.home(f, insertion.spools_for(arm, arm.zero_q(), f))
    return ph


# ----------------------------------------------------------------------------- friction
def test_the_capstan_law_on_one_bend() -> None:
    mu, theta = 0.04, 0.5 * math.pi
    assert capstan_ratio(mu, theta) == pytest.approx(math.exp(-mu * theta))
    t = tension_along(np.array([40.0, 40.0]), np.array([mu, mu]), np.array([1.0, -1.0]), np.array([[0.0, theta], [0.0, theta]]))
    # pulled in: the tension falls past the bend by e^-mu theta; paid out it rises by e^mu theta
    assert t[0, 1] == pytest.approx(40.0 * math.exp(-mu * theta)) and t[1, 1] == pytest.approx(40.0 * math.exp(mu * theta))
    assert t[0, 0] == t[1, 0] == 40.0


def test_a_reversing_spool_sticks_for_its_band_then_slips_the_other_way() -> None:
    s = CableSlip(1)
    band = np.array([0.02])
    assert s.update(np.array([0.005]), band)[0] == 1.0  # pulling on: sliding toward the spool
    assert s.update(np.array([-0.005]), band)[0] == pytest.approx(0.5)  # reversed by a quarter of the band: sticking
    assert s.update(np.array([-0.005]), band)[0] == pytest.approx(0.0)
    assert s.update(np.array([-0.1]), band)[0] == -1.0  # past the band: sliding away


# ----------------------------------------------------------------------------- the chord model
def test_a_cable_across_a_gap_bends_once_at_the_bisector_plane() -> None:
    lj, rho = 1.5, 8.0
    phi = np.linspace(-0.15, 0.15, 31)
    for axis, (ya, za) in ((0, (0.0, rho)), (1, (rho, 0.0))):
        L, dL = chord_length_mm(np.full_like(phi, axis), phi, lj, ya, za, ya, za)
        assert L[15] == pytest.approx(lj)  # straight: the joint's length
        assert dL[15] == pytest.approx(-rho, rel=1e-9)  # the cable on the bend's side shortens by rho phi
        np.testing.assert_allclose(dL[1:-1], np.gradient(L, phi)[1:-1], rtol=2e-3, atol=1e-3)
        # the paper's eq. (1): 2 (lj / phi - rho) tan(phi / 2)
        nz = phi != 0.0
        np.testing.assert_allclose(L[nz], 2 * (lj / phi[nz] - rho) * np.tan(phi[nz] / 2), rtol=1e-9)
    # a hole across the bend keeps its length to first order; taper adds the offset between the holes' axes
    L0, _ = chord_length_mm(np.array([0]), np.array([0.1]), lj, rho, 0.0, rho, 0.0)
    assert L0[0] == pytest.approx(2 * (lj / 0.1) * math.tan(0.05))
    Lt, _ = chord_length_mm(np.array([0]), np.array([0.0]), lj, 0.0, rho + 0.01, 0.0, rho)
    assert Lt[0] == pytest.approx(lj + 0.01, abs=1e-6)


# ----------------------------------------------------------------------------- the coil
def test_the_coil_is_a_helix_of_the_drum_as_built(arm: Arm) -> None:
    ab = dataclasses.replace(AB.draw(arm, 5))
    ph = ArmPhysics(arm, ab)
    R, p = ab.coil_radius_mm, ab.helix_pitch_mm
    assert ph.helix_turn_mm() == pytest.approx(math.sqrt((2 * math.pi * R) ** 2 + p**2))
    alpha = math.atan2(p, 2 * math.pi * R)
    assert ph.helix_angle_rad() == pytest.approx(alpha)
    # one turn of the coil turns its heading once round the drum's axis: curvature x turn length = 2 pi cos(alpha)
    assert ph.coil_curvature_per_mm() * ph.helix_turn_mm() == pytest.approx(2 * math.pi * math.cos(alpha), rel=1e-12)
    # and the drum imposes it: a section wholly on the drum is bent by its length times the curvature
    feed = 0.0
    n_free, n_guide, n_drum, _w = ph._counts(feed)
    _guide, drum = ph._imposed()
    sec0 = ph.true.sections[0]
    assert (n_drum * drum)[1] == pytest.approx(-ph.coil_curvature_per_mm() * sec0.length_mm, rel=1e-9)
    assert n_free.sum() < 1.0  # coiled: only the tip disk's last joint at the exit


# ----------------------------------------------------------------------------- gravity
def _joints_only(arm: Arm) -> AB.AsBuilt:
    """The nominal arm with stiff joints (small deflections), cables too soft to carry anything, a guide without play."""
    nom = AB.nominal(arm)
    return dataclasses.replace(
        nom,
        joint_stiffness_scale=np.full(12, 1000.0),
        cable_stiffness_n_per_mm=np.full(48, 1e-9),
        pretension_n=np.full(48, 1e-9),
        friction_per_rad=np.zeros(48),
        guide_play_mm=0.0,
        end_effector_com_mm=np.array([0.0, 0.0, 0.0]),
    )


def test_a_cantilever_of_joints_sags_as_the_closed_form(arm: Arm) -> None:
    ab = _joints_only(arm)
    ph = _homed(arm, ab)
    L = arm.total_length_mm
    st = ph.solve(insertion.spools_for(arm, arm.zero_q(), L), L, max_iter=60, tol_rad=1e-12)
    # small deflection: each gap-1 joint turns by the moment beyond it over the joints' stiffness, shared
    # equally by a section's joints (one lump); the tip moves down by that angle times its lever
    t = ph.true
    _idx, s = kinematics.backbone_layout(t)
    masses = ph.lay.node_mass_g
    x_nodes = np.asarray(s)
    ee = ab.end_effector_mass_g
    x_tip = float(t.total_length_mm)
    drop = 0.0
    start = 0.0
    for sec in t.sections:
        n = sec.n_segments
        piv = start + np.arange(n) * sec.segment_length_mm + 0.5 * sec.joint_length_mm  # gap-1 pivots
        M = np.array([G * (np.sum(masses[x_nodes > p] * (x_nodes[x_nodes > p] - p)) + ee * (x_tip - p)) for p in piv])
        phi = M.sum() / (n * sec.joint_stiffness_nmm_per_rad * 1000.0)
        drop += phi * np.sum(x_tip - piv)
        start += sec.length_mm
    sag = -(st.tip_pose[2, 3] - 0.0)
    assert drop > 1.0  # the closed form is not trivially small
    assert sag == pytest.approx(drop, rel=0.02)


def test_the_unloaded_arm_sags_under_its_own_weight(arm: Arm) -> None:
    ph = _homed(arm, AB.nominal(arm))
    L = arm.total_length_mm
    q = arm.zero_q()
    st = ph.solve(insertion.spools_for(arm, q, L), L, max_iter=40)
    for _ in range(3):
        st = ph.solve(insertion.spools_for(arm, q, L), L, max_iter=40)
    model = insertion.tcp_pose_base(arm, q, L)
    assert model[2, 3] - st.tcp_pose[2, 3] > 5.0  # the controller's model does not sag without a payload; this arm does


def test_table_iv_the_payload_sags_the_arm_as_the_paper_measured(arm: Arm) -> None:
    L = arm.total_length_mm
    q = statics.table_iv_q(arm)
    sp = insertion.spools_for(arm, q, L)
    tcp = {}
    for load in (0.0, 50.0, 100.0, 150.0, 200.0):
        ph = _homed(arm, AB.nominal(arm), load)
        for _ in range(4):
            st = ph.solve(sp, L, max_iter=40)
        tcp[load] = st.tcp_pose[:3, 3]
    for load, paper in statics.TABLE_IV_DEFLECTION_MM.items():
        d = float(np.linalg.norm(tcp[load] - tcp[0.0]))
        assert d == pytest.approx(paper, rel=0.1), (load, d, paper)


# ----------------------------------------------------------------------------- hysteresis
def test_friction_makes_the_arm_depend_on_the_way_it_came(arm: Arm) -> None:
    L = arm.total_length_mm
    base = insertion.spools_for(arm, arm.zero_q(), L)
    k = 2 * 10  # a tip section's beta1 pair

    def approach(ab: AB.AsBuilt, from_mm: float) -> np.ndarray:
        ph = _homed(arm, ab)
        for s in np.linspace(from_mm, 0.0, 12):
            sp = base.copy()
            sp[k] += s
            st = ph.solve(sp, L, max_iter=40)
        return st.tcp_pose[:3, 3]

    with_friction = dataclasses.replace(AB.nominal(arm), friction_per_rad=np.full(48, 0.05))
    without = dataclasses.replace(AB.nominal(arm), friction_per_rad=np.zeros(48))
    gap_f = float(np.linalg.norm(approach(with_friction, 2.0) - approach(with_friction, -2.0)))
    gap_0 = float(np.linalg.norm(approach(without, 2.0) - approach(without, -2.0)))
    assert gap_0 < 1e-3  # no friction: the same place whichever side the spool came from
    assert gap_f > 10 * max(gap_0, 1e-4)  # friction: a hysteresis the controller's model does not have
