"""Cable model: eq. (1) for a single gap, symmetry, coupling, pair mismatch, inverse maps."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from skills.models import cables as C
from skills.models import kinematics as K
from skills.models.arm import DEFAULT_ROBOT, Arm


def _variant(tmp_path: Path, name: str, **repl: str) -> Arm:
    text = DEFAULT_ROBOT.read_text()
    for old, new in repl.items():
        assert old in text
        text = text.replace(old, new)
    p = tmp_path / f"{name}.yaml"
    p.write_text(text)
    return Arm.load(p)


def _random_q(arm: Arm, rng: np.random.Generator) -> np.ndarray:
    lim = arm.joint_limits_rad[:, None]
    return rng.uniform(-1.0, 1.0, (arm.n_sections, 2)) * lim


def test_straight_lengths_and_zero_spools(arm: Arm) -> None:
    q0 = arm.zero_q()
    np.testing.assert_allclose(C.cable_lengths(arm, q0), C.straight_lengths_mm(arm), atol=1e-12)
    np.testing.assert_allclose(C.spool_positions(arm, q0), 0.0, atol=1e-12)
    np.testing.assert_allclose(C.pair_mismatch_mm(arm, q0), 0.0, atol=1e-12)
    # a cable is at least as long as the arm up to its section's tip disk
    ends = arm.section_starts_mm + arm.section_lengths_mm
    assert np.all(C.straight_lengths_mm(arm)[0::4] >= ends - 1e-9)


def test_single_gap_matches_paper_eq1(tmp_path: Path) -> None:
    """One segment per section: section 1's cables cross one gap-1 joint and one gap-2 joint."""
    one = _variant(tmp_path, "one_segment", **{"segments_per_section: 10": "segments_per_section: 1"})
    sec = one.sections[0]
    assert sec.cable_radius_step_mm == 0.0  # no taper in section 1
    lj, ld, r = sec.joint_length_mm, sec.disk_thickness_mm, sec.cable_radius_mm
    theta = C.hole_angles_rad(one)[:4]
    for beta in (0.3, -0.7, 1.2, 1e-4):
        q = one.zero_q()
        q[0, 0] = beta
        got = C.cable_lengths(one, q)[:4]
        eta = lj / beta
        for j in range(4):
            d = r * math.sin(theta[j])  # offset toward the bend (+z)
            gap1 = 2.0 * (eta - d) * math.tan(beta / 2.0)  # eq. (1)
            assert got[j] == pytest.approx(gap1 + lj + 2.0 * ld, abs=1e-9)
        # gap 2 (toward +y), eq. (2)
        q = one.zero_q()
        q[0, 1] = beta
        got = C.cable_lengths(one, q)[:4]
        for j in range(4):
            d = r * math.cos(theta[j])
            gap2 = 2.0 * (eta - d) * math.tan(beta / 2.0)
            assert got[j] == pytest.approx(lj + gap2 + 2.0 * ld, abs=1e-9)


def test_reference_and_compiled_agree(arm: Arm) -> None:
    rng = np.random.default_rng(3)
    for _ in range(3):
        q = _random_q(arm, rng)
        np.testing.assert_allclose(C.cable_lengths(arm, q), C.cable_lengths_reference(arm, q), atol=1e-9)


def test_negating_beta_swaps_opposite_cables(arm: Arm) -> None:
    rng = np.random.default_rng(4)
    q = _random_q(arm, rng)
    lp, lm = C.cable_lengths(arm, q), C.cable_lengths(arm, -q)
    np.testing.assert_allclose(lm[0::2], lp[1::2], atol=1e-9)
    np.testing.assert_allclose(lm[1::2], lp[0::2], atol=1e-9)
    # and the spools reverse
    np.testing.assert_allclose(C.spool_positions(arm, -q), -C.spool_positions(arm, q), atol=1e-9)


def test_signs_beta1_pulls_plus_z_beta2_pulls_plus_y(arm: Arm) -> None:
    for k in range(arm.n_sections):
        q = arm.zero_q()
        q[k, 0] = 0.5
        dl = C.cable_lengths(arm, q) - C.straight_lengths_mm(arm)
        assert dl[4 * k] < 0 < dl[4 * k + 1]
        s = C.spool_positions(arm, q)
        assert s[2 * k] > 0
        q = arm.zero_q()
        q[k, 1] = 0.5
        dl = C.cable_lengths(arm, q) - C.straight_lengths_mm(arm)
        assert dl[4 * k + 2] < 0 < dl[4 * k + 3]
        assert C.spool_positions(arm, q)[2 * k + 1] > 0


def test_coupling_proximal_bend_changes_distal_cables_only(arm: Arm) -> None:
    q = arm.zero_q()
    q[4, 0] = 0.8
    dl = C.cable_lengths(arm, q) - C.straight_lengths_mm(arm)
    assert np.all(np.abs(dl[: 4 * 4]) < 1e-12)  # cables of sections 0..3 do not pass section 4
    assert np.all(np.abs(dl[4 * 4 :]) > 1e-3)  # all others do


def test_spool_map_near_linear_r_beta(arm: Arm) -> None:
    """A small bend of the tip section needs about r * beta * (hole's share) of spool."""
    k = arm.n_sections - 1
    sec = arm.sections[k]
    q = arm.zero_q()
    q[k, 0] = 1e-4
    s = C.spool_positions(arm, q)
    rbar = sec.cable_radius_mm + sec.cable_radius_step_mm * (2 * sec.n_segments - 1) / 2.0
    assert s[2 * k] == pytest.approx(rbar * 1e-4 * math.cos(sec.cable_angle_rad), rel=2e-3)


def test_spool_jacobian_matches_finite_differences(arm: Arm) -> None:
    rng = np.random.default_rng(5)
    q = _random_q(arm, rng)
    J = C.spool_jacobian(arm, q)
    h = 1e-6
    Jn = np.zeros_like(J)
    for i in range(arm.n_dof):
        dq = np.zeros(arm.n_dof)
        dq[i] = h
        Jn[:, i] = (C.spool_positions(arm, q + dq.reshape(-1, 2)) - C.spool_positions(arm, q - dq.reshape(-1, 2))) / (2 * h)
    np.testing.assert_allclose(J, Jn, atol=1e-6)
    # coupling structure: block lower triangular
    for k in range(arm.n_sections):
        assert np.all(J[2 * k : 2 * k + 2, 2 * k + 2 :] == 0.0)


def test_inverse_round_trips_inside_limits(arm: Arm) -> None:
    rng = np.random.default_rng(6)
    for i in range(12):
        q = _random_q(arm, rng)
        if i == 0:
            q = np.sign(q) * arm.joint_limits_rad[:, None]  # corners of the limits
        s = C.spool_positions(arm, q)
        q_cold = C.q_from_spools(arm, s)
        assert np.max(np.abs(q_cold - q)) < 1e-9
        q_warm = C.q_from_spools(arm, s, q0=q + rng.normal(0, 0.01, q.shape))
        assert np.max(np.abs(q_warm - q)) < 1e-9
        q_len = C.q_from_cable_lengths(arm, C.cable_lengths(arm, q))
        assert np.max(np.abs(q_len - q)) < 1e-9


def test_inverse_reports_unreachable(arm: Arm) -> None:
    s = np.full(arm.n_dof, 1e6)
    with pytest.raises(C.ConvergenceError, match="reach"):
        C.q_from_spools(arm, s, max_iter=10)


def test_coupling_compensation_keeps_distal_shape(arm: Arm) -> None:
    """Moving section 2 (index 1): sections 3..12 keep their shape in section 2's end frame."""
    rng = np.random.default_rng(7)
    q = _random_q(arm, rng) * 0.7
    q2 = q.copy()
    q2[1] = [0.9, -0.6]
    s, s2 = C.spool_positions(arm, q), C.spool_positions(arm, q2)
    assert np.max(np.abs(s2[4:] - s[4:])) > 1.0  # compensation moves the distal spools
    rec = C.q_from_spools(arm, s2, q0=q)
    idx, _ = K.backbone_layout(arm)

    def distal_in_frame(qq: np.ndarray) -> np.ndarray:
        fk = K.forward_kinematics(arm, qq)
        T = fk.section_frames[1]
        pts = fk.backbone_mm[idx >= 2]
        return (pts - T[:3, 3]) @ T[:3, :3]

    assert np.max(np.abs(distal_in_frame(rec) - distal_in_frame(q))) < 1e-6
    # without compensation (distal spools held) the distal shape would change
    naive = s.copy()
    naive[:4] = s2[:4]
    rec_naive = C.q_from_spools(arm, naive, q0=q)
    assert np.max(np.abs(distal_in_frame(rec_naive) - distal_in_frame(q))) > 1.0


def test_pair_mismatch_and_stretch(arm: Arm) -> None:
    rng = np.random.default_rng(8)
    q = _random_q(arm, rng)
    dl = C.cable_lengths(arm, q) - C.straight_lengths_mm(arm)
    mm = C.pair_mismatch_mm(arm, q)
    np.testing.assert_allclose(mm, dl[0::2] + dl[1::2], atol=1e-12)
    assert np.max(np.abs(mm)) > 1e-3  # the pairs are not complementary
    st = C.cable_stretch_mm(arm, q, C.spool_positions(arm, q))
    np.testing.assert_allclose(st[0::2], mm / 2, atol=1e-12)
    np.testing.assert_allclose(st[1::2], mm / 2, atol=1e-12)
    # one mm of extra spool on pair 0 tightens its first cable and slackens its second
    s = C.spool_positions(arm, q)
    s[0] += 1.0
    st2 = C.cable_stretch_mm(arm, q, s)
    assert st2[0] - st[0] == pytest.approx(1.0)
    assert st2[1] - st[1] == pytest.approx(-1.0)


def test_bad_inputs(arm: Arm) -> None:
    with pytest.raises(ValueError, match="shape"):
        C.cable_lengths(arm, np.zeros(5))
    with pytest.raises(ValueError, match="24"):
        C.q_from_spools(arm, np.zeros(5))
    with pytest.raises(ValueError, match="48"):
        C.q_from_cable_lengths(arm, np.zeros(5))


def test_thread_safe(arm: Arm) -> None:
    """Compiled evaluators keep per-thread buffers: concurrent inverses give the serial answers."""
    from concurrent.futures import ThreadPoolExecutor

    rng = np.random.default_rng(9)
    qs = [_random_q(arm, rng) for _ in range(8)]
    spools = [C.spool_positions(arm, q) for q in qs]

    def work(i: int) -> float:
        err = 0.0
        for _ in range(30):
            q = C.q_from_spools(arm, spools[i], q0=qs[i] * 0.9)
            err = max(err, float(np.max(np.abs(q - qs[i]))))
            err = max(err, float(np.max(np.abs(K.forward_kinematics(arm, q).backbone_mm - K.forward_kinematics(arm, qs[i]).backbone_mm))))
        return err

    with ThreadPoolExecutor(max_workers=4) as pool:
        errs = list(pool.map(work, range(8)))
    assert max(errs) < 1e-6


def test_vm_fallback_matches_compiled(arm: Arm) -> None:
    """Without a compiler the CasADi Function is used: same numbers."""
    from skills.models.kinematics import FastEval

    ev = FastEval(C.spool_function(arm))
    q = _random_q(arm, np.random.default_rng(10))
    compiled = [o.copy() for o in ev(q.reshape(-1))]
    ev.compiled = None  # force the VM path
    vm = ev(q.reshape(-1))
    for a, b in zip(compiled, vm):
        np.testing.assert_allclose(a, b, atol=1e-9)


def test_round_trip_property() -> None:
    """Hypothesis: any q inside the limits survives q -> spools -> q and q -> lengths -> q."""
    from hypothesis import given, settings
    from hypothesis import strategies as st
    from hypothesis.extra.numpy import arrays

    arm = Arm.default()
    lim = float(arm.joint_limits_rad[0])

    @settings(max_examples=25, deadline=None, derandomize=True)
    @given(arrays(np.float64, (arm.n_sections, 2), elements=st.floats(-lim, lim, allow_nan=False)))
    def check(q: np.ndarray) -> None:
        assert np.max(np.abs(C.q_from_spools(arm, C.spool_positions(arm, q)) - q)) < 1e-9
        assert np.max(np.abs(C.q_from_cable_lengths(arm, C.cable_lengths(arm, q)) - q)) < 1e-9

    check()


def test_tapered_section_spool_is_eq9_difference(arm: Arm) -> None:
    """A tapered section bent alone: spool = 2n * mean radius * tan(beta/2n) * cos(cable angle).

    This is the pair difference of the paper's eq. (9) (the radii at the gap-1 joints' faces
    averaged, the taper terms of opposite cables cancelling), exactly.
    """
    k = arm.n_sections - 1
    sec = arm.sections[k]
    n = sec.n_segments
    assert sec.cable_radius_step_mm > 0
    r, dr = sec.cable_radius_mm, sec.cable_radius_step_mm
    after = [r + dr * (2 * n - 1 - i) for i in range(2 * n)]  # disk i of the section
    before = [arm.sections[k - 1].cable_radius_mm, *after[:-1]]
    for axis in (0, 1):
        faces = [before[i] + after[i] for i in range(axis, 2 * n, 2)]  # the joints of this axis
        mean_r = sum(faces) / (2 * n)
        for beta in (0.4, -1.3):
            q = arm.zero_q()
            q[k, axis] = beta
            s = C.spool_positions(arm, q)[2 * k + axis]
            want = 2 * n * mean_r * math.tan(beta / (2 * n)) * math.cos(sec.cable_angle_rad)
            assert s == pytest.approx(want, abs=1e-9)


def test_lengths_inverse_is_the_least_squares_fit(arm: Arm) -> None:
    rng = np.random.default_rng(12)
    q = _random_q(arm, rng)
    noisy = C.cable_lengths(arm, q) + rng.normal(0.0, 0.02, 48)
    fit = C.q_from_cable_lengths(arm, noisy, q0=q)
    assert np.linalg.norm(C.cable_lengths(arm, fit) - noisy) <= np.linalg.norm(C.cable_lengths(arm, q) - noisy)
    assert np.max(np.abs(fit - q)) < 0.02  # 20 um of noise moves q by milliradians
    # the pair mismatch is even in q (both cables of a pair lengthen alike)
    np.testing.assert_allclose(C.pair_mismatch_mm(arm, -q), C.pair_mismatch_mm(arm, q), atol=1e-12)
