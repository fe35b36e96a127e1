"""Machining IK, eq. 26 in full: the last 6 DoF hold the TCP position and the cutter's axis.

The 6x6 pose Jacobian against finite differences of the forward kinematics; blend-shaped arcs
(R 2.25 mm and 10 mm, the shallow arcs a blend's cutter centre follows, plunging along the tool
axis) tracked within 0.02 mm with the tool axis within 1 deg of the planned one at every sample
(measured on the forward kinematics of the returned q, not the solver's own figures), where the
position-only solver swings the axis by several degrees; the damping at and near the straight
(singular) tool stage; the cut frame that gives a constant-curvature tool stage room to plunge;
and a cut out of reach refused with its reason, the IK left where it was.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from skills.models import kinematics
from skills.models.arm import Arm
from skills.solvers.machining_ik import MachiningIK, ToolPath, arc_path, line_path, rotation_vector
from skills.solvers.tool_path import frames_between

ONE_DEG = math.radians(1.0)


@pytest.fixture(scope="module")
def q_work(arm: Arm) -> np.ndarray:
    q = arm.zero_q()
    q[1] = [0.3, 0.1]
    q[5] = [0.2, -0.4]
    q[9] = [0.4, 0.2]
    q[10] = [0.3, 0.3]
    q[11] = [0.2, -0.1]
    return q


def blend_arc(p0: np.ndarray, radius_mm: float, chord_mm: float, axis: np.ndarray, side: np.ndarray, speed_mm_s: float = 0.5) -> np.ndarray:
    """A blend's shallow arc from p0, ``chord_mm`` along ``side``, bulging along ``axis`` (into the cut)."""
    half = 0.5 * chord_mm
    sag = radius_mm - math.sqrt(radius_mm**2 - half**2)
    centre = p0 + half * side - (radius_mm - sag) * axis
    return arc_path(centre, p0, np.cross(axis, side), 2 * math.asin(half / radius_mm), speed_mm_s, 100.0)


def _axis_errors(arm: Arm, qs: list[np.ndarray], axes: np.ndarray) -> np.ndarray:
    got = np.array([kinematics.forward_kinematics(arm, q).tcp_pose[:3, 0] for q in qs])
    return np.arccos(np.clip(np.einsum("ij,ij->i", got, axes), -1.0, 1.0))


def test_pose_jacobian_matches_finite_differences(arm: Arm, q_work: np.ndarray) -> None:
    rng = np.random.default_rng(19)
    h = 1e-6
    for _ in range(5):
        q = q_work.copy()
        q[9:] = rng.uniform(-0.6, 0.6, (3, 2))
        ik = MachiningIK(arm, q)
        T, J = ik.pose_jacobian()
        np.testing.assert_allclose(T, kinematics.forward_kinematics(arm, q).tcp_pose, atol=1e-9)
        Jfd = np.zeros((6, 6))
        for j in range(6):
            qp, qm = q.copy(), q.copy()
            qp[9 + j // 2, j % 2] += h
            qm[9 + j // 2, j % 2] -= h
            Tp, Tm = (kinematics.forward_kinematics(arm, x).tcp_pose for x in (qp, qm))
            Jfd[:3, j] = (Tp[:3, 3] - Tm[:3, 3]) / (2 * h)
            Jfd[3:, j] = rotation_vector(Tp[:3, :3] @ Tm[:3, :3].T) / (2 * h)  # log map of the change
        np.testing.assert_allclose(J[:3], Jfd[:3], atol=1e-5 * np.abs(J[:3]).max())  # mm/rad
        np.testing.assert_allclose(J[3:], Jfd[3:], atol=1e-7)  # rad/rad
        assert np.linalg.matrix_rank(J, tol=1e-6) == 6  # a bent tool stage: all six directions


@pytest.mark.parametrize(("radius_mm", "chord_mm"), [(2.25, 3.6), (10.0, 8.0)])
@pytest.mark.parametrize("side", [1, 2])
def test_blend_arcs_hold_the_tcp_and_the_tool_axis(arm: Arm, q_work: np.ndarray, radius_mm: float, chord_mm: float, side: int) -> None:
    ik = MachiningIK(arm, q_work)
    F = ik.frame_start
    pts = blend_arc(ik.tcp_start_mm, radius_mm, chord_mm, F[:, 0], F[:, side])
    assert ((pts - ik.tcp_start_mm) @ F[:, 0]).max() > 0.8  # it plunges along the tool axis
    path = ToolPath(pts, F)  # the tool axis held where the arm arrived
    r = ik.track(path)
    assert r.ok, r.reason
    assert np.linalg.norm(r.tcp_mm - pts, axis=1).max() <= 0.02
    assert _axis_errors(arm, r, path.axes).max() <= ONE_DEG
    for q in r[:: max(len(r) // 10, 1)]:
        np.testing.assert_allclose(q[:9], q_work[:9])  # the other 18 DoF are held
    # without the orientation rows the same arc swings the cutter's axis well past 1 deg
    free = MachiningIK(arm, q_work, orientation="position").track(path)
    assert np.linalg.norm(free.tcp_mm - pts, axis=1).max() <= 0.02
    assert _axis_errors(arm, free, path.axes).max() > 1.5 * ONE_DEG


def test_frame_mode_holds_the_whole_frame(arm: Arm, q_work: np.ndarray) -> None:
    ik = MachiningIK(arm, q_work, orientation="frame")
    F = ik.frame_start
    pts = blend_arc(ik.tcp_start_mm, 2.25, 3.6, F[:, 0], F[:, 1])
    r = ik.track(ToolPath(pts, F))
    assert r.ok, r.reason
    got = [kinematics.forward_kinematics(arm, q).tcp_pose[:3, :3] for q in r]
    assert max(np.linalg.norm(rotation_vector(F @ R.T)) for R in got) <= ONE_DEG  # roll included
    # the axis mode leaves the roll to the null space: it holds the axis, not the frame
    r_axis = MachiningIK(arm, q_work).track(ToolPath(pts, F))
    assert r_axis.frame_errors_rad.max() > r_axis.axis_errors_rad.max()


def test_damped_and_bounded_at_the_straight_singular_pose(arm: Arm) -> None:
    ik = MachiningIK(arm, arm.zero_q())
    p0 = ik.tcp_start_mm
    u = ik.update(p0)  # exactly singular: the TCP cannot move along the axis, the tool not roll
    assert u.sigma_min_mm_rad == 0.0 and u.damping_mm == pytest.approx(0.1)
    assert np.isfinite(u.q6).all() and np.abs(u.q6).max() < 1e-12
    line = line_path(p0, p0 + [-2.0, 3.0, 1.0], 1.0, 100.0)  # partly along the arm's axis
    r = MachiningIK(arm, arm.zero_q()).track(line)
    qs = np.array(r)
    assert np.isfinite(qs).all()
    jumps = np.abs(np.diff(np.vstack([arm.zero_q()[None], qs]), axis=0)).max()
    assert jumps < 0.04  # per update; the trust region alone would allow 0.15
    assert r.damping_mm[0] == pytest.approx(0.1) and r.sigma_min_mm_rad[0] < 1e-3  # reported
    assert r.damping_mm[50:].max() < 1e-9  # and let go once the stage is bent
    assert r.errors_mm.max() <= 0.02 and (r.errors_mm[20:] <= 1e-3).all()
    assert _axis_errors(arm, r, np.repeat(ik.frame_start[None, :, 0], len(r), axis=0)).max() <= ONE_DEG
    # undamped, only the trust region stops the first step
    raw = MachiningIK(arm, arm.zero_q(), lam_max=1e-9).track(line)
    assert np.abs(np.diff(np.vstack([arm.zero_q()[None], np.array(raw)]), axis=0)).max() > 1.2 * jumps


def _stage_as_an_arc(arm: Arm) -> np.ndarray:
    q = arm.zero_q()
    q[9:] = [0.2, 0.0]  # the tool stage bent as one arc, as the planner's blend stand-offs end
    return q


def _plunge_and_arc(ik: MachiningIK, lead_mm: float) -> np.ndarray:
    F, p0 = ik.frame_start, ik.tcp_start_mm
    a = p0 + lead_mm * F[:, 0] - 1.8 * F[:, 2]
    return np.vstack([line_path(p0, a, 0.5, 100.0), blend_arc(a, 2.25, 3.6, F[:, 0], F[:, 2])])


def test_cut_frame_gives_an_arc_shaped_stage_room_to_plunge(arm: Arm) -> None:
    q = _stage_as_an_arc(arm)
    ik = MachiningIK(arm, q)
    cut = _plunge_and_arc(ik, 0.3)
    held = MachiningIK(arm, q).track(ToolPath(cut, ik.frame_start))
    assert not held.ok and held.axis_errors_rad.max() > ONE_DEG  # the arrival axis: no room
    Rc = ik.cut_frame(cut)
    assert np.abs(ik.q - q).max() == 0.0  # cut_frame leaves the IK where it was
    turn = float(np.linalg.norm(rotation_vector(ik.frame_start.T @ Rc)))
    assert math.radians(1.0) < turn < math.radians(6.0)
    n_in = 60
    frames = np.vstack([frames_between(ik.frame_start, Rc, n_in), np.repeat(Rc[None], len(cut), axis=0)])
    path = ToolPath(np.vstack([np.repeat(ik.tcp_start_mm[None], n_in, axis=0), cut]), frames)
    r = ik.track(path)
    assert r.ok, r.reason
    assert np.linalg.norm(r.tcp_mm - path.positions_mm, axis=1).max() <= 0.02
    assert _axis_errors(arm, r, path.axes).max() <= ONE_DEG


def test_a_cut_out_of_reach_is_refused_and_nothing_of_it_is_kept(arm: Arm) -> None:
    q = _stage_as_an_arc(arm)
    ik = MachiningIK(arm, q)
    deep = _plunge_and_arc(ik, 1.2)  # 2.1 mm along the tool axis with the axis held
    r = ik.track(ToolPath(deep, ik.frame_start))
    assert not r.ok
    assert r.reason.startswith("target ") and f"of {len(deep)} at (" in r.reason  # what and where
    assert "out of reach of the last 3 sections" in r.reason and "deg from the planned one (limit 1 deg)" in r.reason
    assert "stand-off" in r.reason  # what to do
    np.testing.assert_array_equal(ik.q, q)  # put back: the next path starts from the holding pose
    ok = ik.track(ToolPath(_plunge_and_arc(ik, 0.0)[:50], ik.frame_start))
    assert ok.ok, ok.reason
    np.testing.assert_allclose(ok[0], MachiningIK(arm, q).track(ToolPath(_plunge_and_arc(ik, 0.0)[:1], ik.frame_start))[0])


def test_bad_orientation_mode(arm: Arm, q_work: np.ndarray) -> None:
    with pytest.raises(ValueError, match="orientation must be one of axis, frame, position"):
        MachiningIK(arm, q_work, orientation="roll")
