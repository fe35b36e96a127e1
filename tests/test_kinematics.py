"""Forward kinematics of the twin-pivot chain: geometry, numpy vs CasADi, Jacobian."""

from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest

from skills.models import kinematics as K
from skills.models.arm import Arm


def _rx(d: float) -> np.ndarray:
    c, s = math.cos(d), math.sin(d)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def _random_q(arm: Arm, rng: np.random.Generator) -> np.ndarray:
    return rng.uniform(-1.0, 1.0, (arm.n_sections, 2)) * arm.joint_limits_rad[:, None]


def test_straight_tip_at_total_length(arm: Arm) -> None:
    fk = K.forward_kinematics(arm, arm.zero_q())
    np.testing.assert_allclose(fk.tip_pose[:3, 3], [arm.total_length_mm, 0.0, 0.0], atol=1e-9)
    np.testing.assert_allclose(fk.tip_pose[:3, :3], np.eye(3), atol=1e-12)
    np.testing.assert_allclose(fk.tcp_pose[:3, 3], [arm.total_length_mm + arm.end_effector.length_mm, 0, 0], atol=1e-9)
    ends = arm.section_starts_mm + arm.section_lengths_mm
    np.testing.assert_allclose(fk.section_frames[:, 0, 3], ends, atol=1e-9)
    # backbone layout: at straight, every point's x is its arc length
    idx, s = K.backbone_layout(arm)
    assert fk.backbone_mm.shape == (len(idx), 3) == (1 + 4 * 10 * 12, 3)
    np.testing.assert_allclose(fk.backbone_mm[:, 0], s, atol=1e-9)
    assert idx[0] == -1 and np.all(np.diff(idx) >= 0)


def _planar_closed_form(arm: Arm, q: np.ndarray, axis: int) -> np.ndarray:
    """Tip of a chain bent in one plane, summed piece by piece (independent of the 3D chain).

    axis 0: beta1 (gap 1 joints, x-z plane); axis 1: beta2 (gap 2 joints, x-y plane).
    Returns the tip (in-plane coordinates along x and along the bend).
    """
    pos = np.zeros(2)
    heading = 0.0
    for k, sec in enumerate(arm.sections):
        n, lj, ld = sec.n_segments, sec.joint_length_mm, sec.disk_thickness_mm
        phi = q[k, axis] / n
        a = lj / 2 if phi == 0 else (lj / phi) * math.tan(phi / 2)
        for _ in range(n):
            for gap in (0, 1):
                if gap == axis:
                    pos += a * np.array([math.cos(heading), math.sin(heading)])
                    heading += phi
                    pos += (a + ld) * np.array([math.cos(heading), math.sin(heading)])
                else:
                    pos += (lj + ld) * np.array([math.cos(heading), math.sin(heading)])
    return pos


def test_equal_curvature_planar_bend_lies_on_circle(arm: Arm) -> None:
    """Every section bent toward +y with the same curvature: the circle of radius 1/kappa.

    (The beta2 joints sit at the middle of each segment, so their polygon is tangent to the
    constant-curvature arc; the beta1 joints sit half a segment earlier, which shifts a
    beta1 arc by about half a segment along itself: see docs/frames.md and the closed form below.)
    """
    kappa = 1.0 / 1000.0  # 1/mm
    q = arm.zero_q()
    q[:, 1] = kappa * arm.section_lengths_mm
    fk = K.forward_kinematics(arm, q)
    radius = 1.0 / kappa
    theta = kappa * arm.total_length_mm
    tip_closed = np.array([radius * math.sin(theta), radius * (1.0 - math.cos(theta)), 0.0])
    assert np.linalg.norm(fk.tip_pose[:3, 3] - tip_closed) < 1.0
    centre = np.array([0.0, radius, 0.0])
    dist = np.linalg.norm(fk.backbone_mm - centre, axis=1)
    assert np.max(np.abs(dist - radius)) < 1.0
    np.testing.assert_allclose(fk.backbone_mm[:, 2], 0.0, atol=1e-12)
    assert math.atan2(fk.tip_pose[1, 0], fk.tip_pose[0, 0]) == pytest.approx(theta, abs=1e-9)


@pytest.mark.parametrize("axis", [0, 1])
def test_planar_bends_match_the_piecewise_closed_form(arm: Arm, axis: int) -> None:
    rng = np.random.default_rng(11 + axis)
    q = arm.zero_q()
    q[:, axis] = rng.uniform(-1.5, 1.5, arm.n_sections)
    tip = K.forward_kinematics(arm, q).tip_pose[:3, 3]
    x, w = _planar_closed_form(arm, q, axis)
    np.testing.assert_allclose(tip, [x, 0.0, w] if axis == 0 else [x, w, 0.0], atol=1e-9)


def test_beta1_and_beta2_bend_in_orthogonal_planes(arm: Arm) -> None:
    rng = np.random.default_rng(1)
    b = rng.uniform(-1.2, 1.2, arm.n_sections)
    q1 = arm.zero_q()
    q1[:, 0] = b
    q2 = arm.zero_q()
    q2[:, 1] = b
    s1 = K.forward_kinematics(arm, q1).backbone_mm
    s2 = K.forward_kinematics(arm, q2).backbone_mm
    np.testing.assert_allclose(s1[:, 1], 0.0, atol=1e-9)  # beta1: x-z plane
    np.testing.assert_allclose(s2[:, 2], 0.0, atol=1e-9)  # beta2: x-y plane
    assert np.max(np.abs(s1[:, 2])) > 100 and np.max(np.abs(s2[:, 1])) > 100
    # positive beta1 bends toward +z, positive beta2 toward +y
    q = arm.zero_q()
    q[-1] = [0.5, 0.0]
    assert K.forward_kinematics(arm, q).tip_pose[2, 3] > 0
    q[-1] = [0.0, 0.5]
    assert K.forward_kinematics(arm, q).tip_pose[1, 3] > 0


def test_rotating_the_bending_direction_rotates_the_shape(arm: Arm) -> None:
    rng = np.random.default_rng(2)
    beta = rng.uniform(0.1, 1.4, arm.n_sections)
    gamma = rng.uniform(-math.pi, math.pi, arm.n_sections)
    base = K.forward_kinematics(arm, K.q_from_bend(beta, gamma)).backbone_mm
    # half a turn maps each joint onto its own axis reversed: exactly rigid
    half = K.forward_kinematics(arm, K.q_from_bend(beta, gamma + math.pi)).backbone_mm
    np.testing.assert_allclose(half, base @ _rx(math.pi).T, atol=1e-9)
    # any other turn: rigid up to the twin pivots' stagger (the two axes' joints sit half a
    # segment apart, and R_y R_z is not R_z R_y), bounded by total bend x half a segment
    seg = max(s.segment_length_mm for s in arm.sections)
    for d in (0.3, 1.0, math.pi / 2):
        rot = K.forward_kinematics(arm, K.q_from_bend(beta, gamma + d)).backbone_mm
        dev = np.linalg.norm(rot - base @ _rx(d).T, axis=1)
        assert dev.max() < beta.sum() * seg / 2
        # the shape itself (distances from the base) is nearly unchanged
        np.testing.assert_allclose(np.linalg.norm(rot, axis=1), np.linalg.norm(base, axis=1), atol=0.02 * arm.total_length_mm)


def test_numpy_and_casadi_agree(arm: Arm) -> None:
    rng = np.random.default_rng(3)
    f_sx = K.fk_function(arm)
    for _ in range(3):
        q = _random_q(arm, rng)
        ref = K.forward_kinematics_reference(arm, q)
        fast = K.forward_kinematics(arm, q)
        np.testing.assert_allclose(fast.backbone_mm, ref.backbone_mm, atol=1e-9, rtol=0)
        np.testing.assert_allclose(fast.section_frames, ref.section_frames, atol=1e-9, rtol=0)
        np.testing.assert_allclose(fast.tip_pose, ref.tip_pose, atol=1e-9, rtol=0)
        np.testing.assert_allclose(fast.tcp_pose, ref.tcp_pose, atol=1e-9, rtol=0)
        frames, bb, tip = (np.asarray(o) for o in f_sx(q.reshape(-1)))
        np.testing.assert_allclose(bb, ref.backbone_mm, atol=1e-9, rtol=0)
        np.testing.assert_allclose(frames[9:12].T, ref.section_frames[:, :3, 3], atol=1e-9, rtol=0)
        np.testing.assert_allclose(tip[:, 0], np.concatenate([ref.tip_pose[:3, c] for c in range(4)]), atol=1e-9, rtol=0)
    # the generic chain also builds symbolic expressions directly
    qs = ca.SX.sym("q", arm.n_sections, 2)
    _pts, _ends, _cols, p = K.chain(arm, qs, K._CA)
    f = ca.Function("tip", [qs], [ca.vertcat(*p)])
    q = _random_q(arm, rng)
    np.testing.assert_allclose(np.asarray(f(q)).ravel(), K.forward_kinematics_reference(arm, q).tip_pose[:3, 3], atol=1e-9)


def test_frames_are_rotations(arm: Arm) -> None:
    fk = K.forward_kinematics(arm, _random_q(arm, np.random.default_rng(4)))
    for T in fk.section_frames:
        np.testing.assert_allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3), atol=1e-12)
        assert np.linalg.det(T[:3, :3]) == pytest.approx(1.0)
        np.testing.assert_array_equal(T[3], [0, 0, 0, 1])


@pytest.mark.parametrize("tcp", [False, True])
def test_jacobian_matches_finite_differences(arm: Arm, tcp: bool) -> None:
    rng = np.random.default_rng(5)
    q = _random_q(arm, rng)
    J = K.tip_jacobian(arm, q, tcp=tcp)
    assert J.shape == (6, 24)
    h = 1e-6

    def pose(qq: np.ndarray) -> np.ndarray:
        fk = K.forward_kinematics(arm, qq)  # equal to the numpy reference to 1e-9 (tested above)
        return fk.tcp_pose if tcp else fk.tip_pose

    T0 = pose(q)
    Jn = np.zeros((6, 24))
    for i in range(24):
        dq = np.zeros(24)
        dq[i] = h
        Tp, Tm = pose(q + dq.reshape(-1, 2)), pose(q - dq.reshape(-1, 2))
        Jn[:3, i] = (Tp[:3, 3] - Tm[:3, 3]) / (2 * h)
        W = (Tp[:3, :3] - Tm[:3, :3]) / (2 * h) @ T0[:3, :3].T
        Jn[3:, i] = [W[2, 1], W[0, 2], W[1, 0]]
    np.testing.assert_allclose(J[:3], Jn[:3], atol=1e-5)
    np.testing.assert_allclose(J[3:], Jn[3:], atol=1e-8)


def test_jacobian_at_straight_is_smooth(arm: Arm) -> None:
    """At q = 0 (the Taylor branch of tan(x)/x) the Jacobian is the lever arms."""
    J = K.tip_jacobian(arm, arm.zero_q())
    L = arm.total_length_mm
    # each joint of section k turns by d(beta)/n about its pivot: the tip moves by the mean
    # lever arm of the section's gap-1 (beta1, toward +z) or gap-2 (beta2, toward +y) pivots
    idx, s = K.backbone_layout(arm)
    for k in range(arm.n_sections):
        pts = s[idx == k]  # per segment: pivot 1, disk, pivot 2, disk
        assert J[2, 2 * k] == pytest.approx(np.mean(L - pts[0::4]), abs=1e-9)
        assert J[1, 2 * k + 1] == pytest.approx(np.mean(L - pts[2::4]), abs=1e-9)
    np.testing.assert_allclose(J[4, 0::2], -1.0, atol=1e-12)  # about -y
    np.testing.assert_allclose(J[5, 1::2], 1.0, atol=1e-12)  # about +z


def test_bend_conversions_round_trip() -> None:
    rng = np.random.default_rng(6)
    beta = rng.uniform(0.01, 1.5, 20)
    gamma = rng.uniform(-math.pi + 0.01, math.pi - 0.01, 20)
    q = K.q_from_bend(beta, gamma)
    b2, g2 = K.bend_from_q(q)
    np.testing.assert_allclose(b2, beta, atol=1e-12)
    np.testing.assert_allclose(g2, gamma, atol=1e-12)
    np.testing.assert_allclose(K.q_from_bend(1.0, math.pi / 2), [1.0, 0.0], atol=1e-12)  # gamma 90: pure beta1


def test_bad_q_shape(arm: Arm) -> None:
    with pytest.raises(ValueError, match="shape"):
        K.forward_kinematics(arm, np.zeros(7))
    # flattened section-major q is accepted
    q = _random_q(arm, np.random.default_rng(7))
    np.testing.assert_allclose(K.forward_kinematics(arm, q.reshape(-1)).tip_pose, K.forward_kinematics(arm, q).tip_pose)


@pytest.mark.parametrize("tcp", [False, True])
def test_closed_form_jacobian_equals_automatic_differentiation(arm: Arm, tcp: bool) -> None:
    rng = np.random.default_rng(8)
    f_ad = K.jacobian_function_ad(arm, tcp)
    for q in (arm.zero_q(), _random_q(arm, rng), np.full((arm.n_sections, 2), 0.05)):
        ad = np.asarray(f_ad(q.reshape(-1)))
        np.testing.assert_allclose(K.tip_jacobian(arm, q, tcp=tcp), ad, atol=1e-9)
        np.testing.assert_allclose(np.array(K.jacobian_generic(arm, q, K._NP, tcp), dtype=float), ad, atol=1e-9)


def test_half_tan_ratio_and_derivative_across_the_series_switch() -> None:
    """Series and closed form agree at the switch (|phi/2| = 0.2): no jump in value or slope."""
    u = np.array([0.2 - 1e-12, 0.2 + 1e-12, -0.2 + 1e-12, -0.2 - 1e-12])
    r = K.half_tan_ratio(K._NP, 2 * u)
    assert abs(r[0] - r[1]) < 1e-12 and abs(r[2] - r[3]) < 1e-12
    d = K.half_tan_ratio_dphi(K._NP, 2 * u)
    assert abs(d[0] - d[1]) < 1e-10 and abs(d[2] - d[3]) < 1e-10
    phis = np.array([-0.7, -0.39, -0.1, 0.0, 1e-6, 0.2, 0.39, 0.41, 1.3])
    h = 1e-6
    fd = (K.half_tan_ratio(K._NP, phis + h) - K.half_tan_ratio(K._NP, phis - h)) / (2 * h)
    np.testing.assert_allclose(K.half_tan_ratio_dphi(K._NP, phis), fd, atol=1e-8)
    big = np.array([0.5, 1.0, 2.0])
    np.testing.assert_allclose(K.half_tan_ratio(K._NP, big), np.tan(big / 2) / (big / 2), rtol=1e-14)
