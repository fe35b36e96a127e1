"""Machining IK: the TCP tracks lines, arcs and splines within 0.02 mm at 100 Hz updates.

With the default orientation mode the tool axis is held too (``track`` reports a path whose axis
leaves the planned one by more than 1 deg as not ok); ``tests/test_solvers_machining_pose.py``
has the 6-D behaviour. The straight-pose test here is the position-only mode's.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from skills.models import kinematics
from skills.models.arm import Arm
from skills.solvers.machining_ik import MachiningIK, arc_path, line_path, spline_path
from skills.solvers.tool_path import ToolPath, frame_from_axis, frames_between, rotation_vector, turn_axis


@pytest.fixture(scope="module")
def q_work(arm: Arm) -> np.ndarray:
    q = arm.zero_q()
    q[1] = [0.3, 0.1]
    q[5] = [0.2, -0.4]
    q[9] = [0.4, 0.2]
    q[10] = [0.3, 0.3]
    q[11] = [0.2, -0.1]
    return q


def _check(arm: Arm, ik: MachiningIK, q_hold: np.ndarray, targets: np.ndarray) -> None:
    r = ik.track(targets)
    assert r.ok, r.reason
    err = np.linalg.norm(r.tcp_mm - targets, axis=1)  # model space: FK of the returned q
    assert err.max() <= 0.02
    for q in r[:: max(len(r) // 10, 1)]:
        np.testing.assert_allclose(q[:9], q_hold[:9])  # the other sections are held
        assert np.all(np.abs(q) <= arm.joint_limits_rad[:, None])


def test_arc_line_and_spline(arm: Arm, q_work: np.ndarray) -> None:
    ik = MachiningIK(arm, q_work)
    tip = kinematics.forward_kinematics(arm, q_work).tip_pose
    p0 = ik.tcp_start_mm
    arc = arc_path(p0 + 5.0 * tip[:3, 1], p0, tip[:3, 0], 2 * np.pi, speed_mm_s=1.0, rate_hz=100.0)
    assert np.linalg.norm(np.diff(arc, axis=0), axis=1).max() == pytest.approx(0.01, rel=1e-3)
    _check(arm, ik, q_work, arc)
    ik = MachiningIK(arm, q_work)
    _check(arm, ik, q_work, line_path(p0, p0 + [3.0, 2.0, -4.0], 2.0, 100.0))
    ik = MachiningIK(arm, q_work)
    _check(arm, ik, q_work, spline_path(np.array([p0, p0 + [0, 2, 1], p0 + [0, 4, -1], p0 + [-1, 5, 0]]), 1.0, 100.0))


def test_behaves_near_the_straight_singular_pose(arm: Arm) -> None:
    ik = MachiningIK(arm, arm.zero_q(), orientation="position")
    p0 = ik.tcp_start_mm
    line = line_path(p0, p0 + [-2.0, 3.0, 1.0], 1.0, 100.0)  # partly along the arm's axis
    r = ik.track(line)
    qs = np.array(r)
    assert np.isfinite(qs).all()
    assert np.abs(np.diff(qs, axis=0)).max() < 0.02  # no jumps at the singularity
    assert r.errors_mm.max() < 0.05
    assert (r.errors_mm[20:] <= 0.02).all()  # and it settles onto the path


def test_unreachable_target_is_reported(arm: Arm, q_work: np.ndarray) -> None:
    ik = MachiningIK(arm, q_work)
    far = ik.tcp_start_mm + [0.0, 500.0, 0.0]
    r = ik.track(line_path(ik.tcp_start_mm, far, 1000.0, 100.0))
    assert not r.ok and r.reason.startswith("target ")
    with pytest.raises(ValueError):
        ik.track(np.array([[np.nan, 0, 0]]))


def test_tool_paths_carry_the_planned_frame(arm: Arm, q_work: np.ndarray) -> None:
    F = kinematics.forward_kinematics(arm, q_work).tcp_pose[:3, :3]
    p0 = np.array([1.0, 2.0, 3.0])
    line = line_path(p0, p0 + [3.0, 0.0, 0.0], 1.0, 100.0, frame=F[:, 0])
    assert isinstance(line, ToolPath) and len(line) == 300
    np.testing.assert_allclose(line.axes, np.repeat(F[None, :, 0], 300, axis=0))
    np.testing.assert_allclose(np.asarray(line), line.positions_mm)  # array-like as its targets
    arc = arc_path(p0 + [0.0, 5.0, 0.0], p0, [0.0, 0.0, 1.0], math.pi / 2, 1.0, 100.0, frame=np.eye(3), frame_turns=True)
    np.testing.assert_allclose(arc.axes[-1], [0.0, 1.0, 0.0], atol=1e-12)  # turned with the arc
    assert isinstance(line_path(p0, p0 + 1.0), np.ndarray)  # no frame: plain targets as before
    with pytest.raises(ValueError, match="rotation"):
        ToolPath(line.positions_mm, 2.0 * np.eye(3))
    with pytest.raises(ValueError, match="one frame per target"):
        ToolPath(line.positions_mm, np.repeat(np.eye(3)[None], 3, axis=0))
    R1 = turn_axis(F, F[:, 0] + 0.1 * F[:, 1])
    np.testing.assert_allclose(R1[:, 0], frame_from_axis(F[:, 0] + 0.1 * F[:, 1])[:, 0], atol=1e-12)
    between = frames_between(F, R1, 4)
    np.testing.assert_allclose(between[-1], R1, atol=1e-12)
    steps = [np.linalg.norm(rotation_vector(a.T @ b)) for a, b in zip(np.vstack([F[None], between])[:-1], between, strict=True)]
    np.testing.assert_allclose(steps, steps[0])  # evenly
