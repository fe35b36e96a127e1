"""The blend with the solvers' own machining IK: the cutter's axis planned and held along the cut.

Against the fake pack (``tests.fakes.FakeLink``) from the pose and defect of
``tests/test_skill_inspect_blend.py``: the skill plans its passes with one tool frame (the IK's
``cut_frame``), streams exactly the configurations it checked, and those hold the TCP within
``ik_tolerance_mm`` and the cutter's axis within 1 deg of the plan; a cut the arm cannot follow
with the axis held is refused, saying where and what to do, before the spindle starts or
anything moves.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from skills.behaviours.blend import Blend
from skills.behaviours.motion import FEED_KEY, Q_KEY, MotionStreamer, Waypoint
from skills.models.arm import Arm
from skills.models.kinematics import forward_kinematics
from skills.solvers import machining_ik
from skills.solvers.tool_path import AXIS_TOLERANCE_RAD, ToolPath
from tests.support.fakes import tick_tree
from tests.support.skill_env import S
from tests.support.skill_env import bb_client as _bb
from tests.support.skill_env import pose_and_defect as _pose_and_defect
from tests.support.skill_env import skill_env as _env


def _blend(arm: Arm, depth: float, **params: float) -> tuple[Blend, Any, Any, Any, np.ndarray]:
    q, feed, d = _pose_and_defect(arm, depth=depth)
    link, clock, _ev, kw = _env(arm, feed0_mm=feed, q0=q)
    b = _bb("defect", Q_KEY, FEED_KEY, "blend_result", "blend_plan", "insertion_record")
    b.set("defect", d)
    b.set(Q_KEY, q)
    b.set(FEED_KEY, feed)
    sk = Blend("blend", limit_depth_mm=1.5, limit_length_mm=10.0, depth_per_pass_mm=0.25, cut_speed_mm_s=2.0, **params)
    sk.setup(**kw)
    return sk, link, clock, b, q


def test_the_blend_holds_the_cutter_axis_it_planned(arm: Arm, monkeypatch: pytest.MonkeyPatch) -> None:
    tracked: list[tuple[ToolPath, list[np.ndarray]]] = []
    track = machining_ik.MachiningIK.track

    def spy(self: machining_ik.MachiningIK, path: ToolPath) -> machining_ik.TrackResult:
        r = track(self, path)
        tracked.append((path, [q.copy() for q in r]))
        return r

    sent: list[np.ndarray] = []
    push = MotionStreamer.push

    def spy_push(self: MotionStreamer, wp: Waypoint) -> None:
        sent.append(wp.q.copy())
        push(self, wp)

    monkeypatch.setattr(machining_ik.MachiningIK, "track", spy)
    monkeypatch.setattr(MotionStreamer, "push", spy_push)
    sk, link, clock, b, q_hold = _blend(arm, 0.4)
    assert tick_tree(sk, link, clock, max_ticks=20000) == S.SUCCESS, sk.failure_reason
    n_pass = len(b.get("blend_plan")["passes_mm"])
    assert len(tracked) == n_pass + 1  # every pass and the way back, tracked before the first was sent
    arrival = forward_kinematics(arm, q_hold).tcp_pose[:3, :3]
    cut = tracked[0][0].frames[-1]
    turn = np.degrees(np.arccos(np.clip(cut[:, 0] @ arrival[:, 0], -1.0, 1.0)))
    assert turn > 1.0  # the cut's axis is not the arrival's (MachiningIK.cut_frame)
    for path, qs in tracked[:n_pass]:
        held = np.flatnonzero(np.abs(path.frames - cut).max(axis=(1, 2)) < 1e-12)
        assert len(held) >= len(path) - 10 * int(np.ceil(turn))  # one frame along the passes
        tcp = np.array([forward_kinematics(arm, q).tcp_pose for q in qs])
        assert np.linalg.norm(tcp[:, :3, 3] - path.positions_mm, axis=1).max() <= 0.02
        tilt = np.arccos(np.clip(np.einsum("ij,ij->i", tcp[:, :3, 0], path.axes), -1.0, 1.0))
        assert tilt.max() <= AXIS_TOLERANCE_RAD
    back = tracked[-1][0]
    np.testing.assert_allclose(back.frames[-1], arrival, atol=1e-12)  # turned back to the arrival frame
    streamed = np.array(sent[-sum(len(qs) for _p, qs in tracked) :])
    np.testing.assert_array_equal(streamed, np.array([q for _p, qs in tracked for q in qs]))  # sent = checked
    assert b.get("blend_result")["max_ik_error_mm"] <= 0.02


@pytest.mark.parametrize("tol_mm", [0.02, 1.0])  # 1 mm: only the cutter's axis is out of tolerance
def test_a_cut_out_of_reach_is_refused_before_anything_moves(arm: Arm, tol_mm: float) -> None:
    sk, link, clock, _b, _q = _blend(arm, 1.0, ik_tolerance_mm=tol_mm)  # 1.1 mm deep from a tool stage bent alike
    assert tick_tree(sk, link, clock, max_ticks=20000) == S.FAILURE
    why = sk.failure_reason
    assert why.startswith("pass ") and f"the arm cannot follow the cutter path within {tol_mm:g} mm" in why  # what
    assert "within 1 deg of the planned one" in why and "mm along the edge" in why and "mm into the chord" in why  # where
    assert "nothing of the cut was sent" in why and "for=blend" in why  # what to do
    assert link.setpoints == []  # no partial path: no cutter target left the controller
    assert not any(c.startswith("spindle True") for c in link.commands)
