"""inspect, blend and verify_blend against the fake pack, with fake measurement and machining IK.

The world's measurement and the solvers' machining IK have their own tests; here they are
replaced by small fakes so that these tests check what the skills do: off-tick capture and
measurement, the defect record, refusing a blend outside the limits before anything moves,
spindle up / passes / spindle down, the result written, the spindle stopped on a halt, and
the verification against the plan. The fake measurement returns real
:class:`~skills.world.measure.Defect` records, as ``measure_defect`` would.
"""

from __future__ import annotations

import sys
import types

import numpy as np
import pytest

import skills.behaviours.inspect
from skills.behaviours.blend import Blend
from skills.behaviours.inspect import Inspect
from skills.behaviours.motion import FEED_KEY, Q_KEY
from skills.behaviours.verify_blend import VerifyBlend
from skills.models import blendplan as bp
from skills.models.arm import Arm
from skills.models.insertion import config_from_spools
from skills.models.kinematics import forward_kinematics, tip_jacobian
from skills.pack.protocol import CameraFrame
from skills.solvers.tool_path import ToolPath, turn_axis
from skills.world import World
from skills.world.measure import Defect
from tests.support.fakes import tick_tree
from tests.support.skill_env import S
from tests.support.skill_env import bb_client as _bb
from tests.support.skill_env import pose_and_defect as _pose_and_defect
from tests.support.skill_env import skill_env as _env


def _defect(
    depth_mm: float, length_mm: float, span_position: float, uncertainty_mm: float, *, found: bool = True, **fields: object
) -> Defect:
    """A measurement of the blade in view, as measure_defect reports it."""
    return Defect(depth_mm, length_mm, span_position, uncertainty_mm, found=found, blade="ipc_r1/00", span_length_mm=130.0, **fields)  # type: ignore[arg-type]


# --------------------------------------------------------------------- inspect
@pytest.mark.parametrize(
    ("measured", "ok", "why"),
    [
        (_defect(0.8, 3.0, 0.6, 0.02), True, ""),
        (_defect(0.8, 3.0, 0.6, 0.2), False, "too uncertain: +-0.200 mm > 0.05 mm"),
        (_defect(0.0, 0.0, 0.0, 0.05, found=False), False, "no defect found"),
        (_defect(0.01, 0.5, 0.6, 0.01), False, "no defect found on the leading edge in view (deepest 0.010 mm"),
    ],
)
def test_inspect_measures_or_fails_clearly(
    arm: Arm, world: World, monkeypatch: pytest.MonkeyPatch, measured: Defect, ok: bool, why: str
) -> None:
    seen: list[tuple[str, str]] = []

    def measure_defect(left: CameraFrame, right: CameraFrame, **_kw: object) -> Defect:
        seen.append((left.camera, right.camera))
        return measured

    monkeypatch.setattr(skills.behaviours.inspect, "measure_defect", measure_defect)
    link, clock, ev, kw = _env(arm, world=world)
    sk = Inspect("inspect", blade="ipc_r1/00")
    sk.setup(**kw)
    status = tick_tree(sk, link, clock)
    assert seen == [("left", "right")]
    assert link.setpoints == []  # inspect never moves the arm
    b = _bb("defect", "defect_found")
    if ok:
        assert status == S.SUCCESS
        d = b.get("defect")
        assert (d["depth_mm"], d["length_mm"], d["span_position"], d["uncertainty_mm"]) == (0.8, 3.0, 0.6, 0.02)
        assert d["blade"] == "ipc_r1/00" and b.get("defect_found") is True
        assert [c for c, _f in ev.images] == ["left", "right"]
    else:
        assert status == S.FAILURE and why in sk.failure_reason
        assert b.get("defect_found") is False


def test_inspect_fails_when_a_camera_fails(arm: Arm, world: World, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(skills.behaviours.inspect, "measure_defect", lambda *a, **k: _defect(0.8, 3, 0.6, 0.01))
    link, clock, _ev, kw = _env(arm, capture=False, world=world)
    sk = Inspect("inspect", blade="ipc_r1/00")
    sk.setup(**kw)
    assert tick_tree(sk, link, clock) == S.FAILURE
    assert sk.failure_reason.startswith("camera: camera 'left' did not answer")


# --------------------------------------------------------------------- blend
class FakeMachiningIK:
    """Damped least squares of the TCP and the tool axis on the last three sections (the solvers' own IK has its tests)."""

    def __init__(self, arm: Arm, q_hold: np.ndarray) -> None:
        self.arm, self.q = arm, np.asarray(q_hold, dtype=float).copy()

    def cut_frame(self, targets: np.ndarray) -> np.ndarray:
        """The holding pose's tool frame turned to the mean axis the targets take with the axis free."""
        axes = [forward_kinematics(self.arm, q).tcp_pose[:3, 0] for q in self._solve(np.asarray(targets), None)]
        return turn_axis(forward_kinematics(self.arm, self.q).tcp_pose[:3, :3], np.mean(axes, axis=0))

    def track(self, path: ToolPath) -> list[np.ndarray]:
        return self._solve(path.positions_mm, path.axes)

    def _solve(self, targets: np.ndarray, axes: np.ndarray | None) -> list[np.ndarray]:
        out = []
        q = self.q.copy()
        for i, t in enumerate(targets):
            for _ in range(20):
                T = forward_kinematics(self.arm, q).tcp_pose
                J = tip_jacobian(self.arm, q, tcp=True)[:, 18:]
                e, Jt = t - T[:3, 3], J[:3]
                if axes is not None:  # turn the tool axis onto the planned one (rates across it)
                    a = T[:3, 0]
                    e, Jt = np.r_[e, np.cross(a, axes[i])], np.vstack([Jt, J[3:] - np.outer(a, a @ J[3:])])
                if np.linalg.norm(e) < 1e-9:
                    break
                dq = Jt.T @ np.linalg.solve(Jt @ Jt.T + 1e-8 * np.eye(len(e)), e)
                q = q.copy()
                q[9:] += dq.reshape(3, 2)
            out.append(q.copy())
        return out


@pytest.fixture
def machining(monkeypatch: pytest.MonkeyPatch) -> None:
    mod = types.ModuleType("skills.solvers.machining_ik")
    mod.MachiningIK = FakeMachiningIK  # type: ignore[attr-defined]
    monkeypatch.setitem(sys.modules, "skills.solvers.machining_ik", mod)


def test_blend_refuses_outside_limits_before_moving(arm: Arm, machining: None) -> None:
    q, feed, d = _pose_and_defect(arm, depth=1.8)
    link, clock, _ev, kw = _env(arm, feed0_mm=feed, q0=q)
    b = _bb("defect", Q_KEY, FEED_KEY)
    b.set("defect", d)
    b.set(Q_KEY, q)
    b.set(FEED_KEY, feed)
    sk = Blend("blend", limit_depth_mm=1.5, limit_length_mm=10.0)
    sk.setup(**kw)
    assert tick_tree(sk, link, clock) == S.FAILURE
    assert sk.failure_reason.startswith("blend refused, outside the limits: blend depth 1.900 mm")
    assert "beyond on-wing repair" in sk.failure_reason
    assert not any(c.startswith("spindle True") for c in link.commands)
    assert link.setpoints == []


def test_blend_machines_the_passes_and_stops_the_spindle(arm: Arm, machining: None) -> None:
    q, feed, d = _pose_and_defect(arm)
    link, clock, ev, kw = _env(arm, feed0_mm=feed, q0=q)
    b = _bb("defect", Q_KEY, FEED_KEY, "blend_result", "blend_plan", "insertion_record")
    b.set("defect", d)
    b.set(Q_KEY, q)
    b.set(FEED_KEY, feed)
    sk = Blend("blend", limit_depth_mm=1.5, limit_length_mm=10.0, depth_per_pass_mm=0.25, cut_speed_mm_s=2.0)
    sk.setup(**kw)
    cutting: list[tuple[list[float], float]] = []

    def watch(i: int) -> None:
        if link.spindle_on and link.setpoints:
            cutting.append((link.setpoints[-1][1], link.setpoints[-1][2]))

    status = tick_tree(sk, link, clock, max_ticks=20000, on_tick=watch)
    assert status == S.SUCCESS, sk.failure_reason
    assert link.commands[0] == "spindle True 8000" and link.commands[-1] == "spindle False 0"
    res = b.get("blend_result")
    plan = bp.plan_blend(0.4, 1.0, 0.5, ratio=4.0, cleanup_margin_mm=0.1, cutter_diameter_mm=1.0, depth_per_pass_mm=0.25)
    assert res["depth_mm"] == pytest.approx(plan.depth_mm) and res["radius_mm"] == pytest.approx(plan.radius_mm)
    assert res["passes_done"] == 2
    assert res["predicted_error_mm"] < 0.01
    assert res["max_ik_error_mm"] < 1e-3
    # any approach toward the edge is recorded for retract; while cutting the feed held and
    # only the last three sections moved
    rec = b.get("insertion_record")
    assert cutting
    feeds = {round(f, 9) for _s, f in cutting}
    assert len(feeds) == 1 and next(iter(feeds)) >= feed
    # the proximal spools move only to keep compensating the arm's weight: their sections hold their shape
    qs = np.array([config_from_spools(arm, np.asarray(s), f) for s, f in cutting[:: max(1, len(cutting) // 40)]])
    assert np.ptp(qs[:, :9], axis=0).max() < 1e-5 and np.ptp(qs[:, 9:], axis=0).max() > 1e-3
    assert rec[-1][0] == pytest.approx(next(iter(feeds)))


def test_blend_halted_stops_the_spindle(arm: Arm, machining: None) -> None:
    q, feed, d = _pose_and_defect(arm)
    link, clock, _ev, kw = _env(arm, feed0_mm=feed, q0=q)
    b = _bb("defect", Q_KEY, FEED_KEY)
    b.set("defect", d)
    b.set(Q_KEY, q)
    b.set(FEED_KEY, feed)
    sk = Blend("blend", limit_depth_mm=1.5, limit_length_mm=10.0)
    sk.setup(**kw)
    for _ in range(200):
        sk.tick_once()
        link.advance(0.02)
        clock.t += 0.02
    assert link.spindle_on and sk.status == S.RUNNING
    sk.stop(S.INVALID)
    assert not link.spindle_on and link.commands[-1] == "spindle False 0"


# --------------------------------------------------------------------- verify_blend
def test_inspect_needs_a_world_and_a_blade(arm: Arm, world: World) -> None:
    link, clock, _ev, kw = _env(arm)
    sk = Inspect("inspect", blade="ipc_r1/00")
    sk.setup(**kw)
    assert tick_tree(sk, link, clock) == S.FAILURE and "no world model" in sk.failure_reason
    link, clock, _ev, kw = _env(arm, world=world)
    sk = Inspect("inspect2")
    sk.setup(**kw)
    assert tick_tree(sk, link, clock) == S.FAILURE and "name the blade" in sk.failure_reason


@pytest.mark.parametrize(("offset", "ok"), [(0.01, True), (0.05, False)])
def test_verify_blend_against_the_plan(arm: Arm, world: World, monkeypatch: pytest.MonkeyPatch, offset: float, ok: bool) -> None:
    plan = bp.plan_blend(0.8, 3.0, 0.6, ratio=4.0, cleanup_margin_mm=0.1)
    u = np.linspace(-3.0, 3.0, 61)  # mm from the blend's centre, at 0.6 of the 130 mm span
    depth = bp.arc_depth_mm(plan, u) + offset * (np.abs(u) < 1.0)
    measured = _defect(plan.depth_mm + offset, plan.length_mm, 0.6, 0.01, profile_w_mm=u + 0.6 * 130.0, profile_depth_mm=depth)
    monkeypatch.setattr(skills.behaviours.inspect, "measure_defect", lambda *a, **k: measured)
    link, clock, _ev, kw = _env(arm, world=world)
    b = _bb("blend_result", "defect", "blend_verified", "blend_error_mm")
    b.set("blend_result", plan.as_dict())
    b.set("defect", {"span_length_mm": 130.0, "blade": "ipc_r1/00"})
    sk = VerifyBlend("verify", max_error_mm=0.02)
    sk.setup(**kw)
    status = tick_tree(sk, link, clock)
    assert b.get("blend_error_mm") == pytest.approx(offset)
    if ok:
        assert status == S.SUCCESS and b.get("blend_verified") is True
    else:
        assert status == S.FAILURE and "profile error 0.050 mm exceeds 0.02 mm" in sk.failure_reason
        assert b.get("blend_verified") is False


@pytest.mark.parametrize(
    ("params", "standoff_mm", "why"),
    [
        ({"max_tries": 1}, 15.0, "1 measurement (max_tries 1)"),
        ({}, 0.0, "no stand-off measured to approach from"),
        ({"approach_standoff_mm": 20.0}, 15.0, "already within approach_standoff_mm 20 mm"),
    ],
)
def test_inspect_says_why_it_did_not_move_closer(
    arm: Arm, world: World, monkeypatch: pytest.MonkeyPatch, params: dict, standoff_mm: float, why: str
) -> None:
    """An uncertain measurement that inspect cannot improve by moving closer fails as before, with why it did not."""
    monkeypatch.setattr(
        skills.behaviours.inspect,
        "measure_defect",
        lambda *a, **k: _defect(0.8, 3.0, 0.6, 0.2, standoff_mm=standoff_mm, centre_base_mm=(0.0, 0.0, 1.0)),
    )
    link, clock, _ev, kw = _env(arm, world=world)
    sk = Inspect("inspect", blade="ipc_r1/00", **params)
    sk.setup(**kw)
    b = _bb(Q_KEY, FEED_KEY)
    b.set(Q_KEY, arm.zero_q())
    b.set(FEED_KEY, 0.0)
    assert tick_tree(sk, link, clock) == S.FAILURE
    assert link.setpoints == []
    assert "measurement too uncertain: +-0.200 mm > 0.05 mm" in sk.failure_reason and why in sk.failure_reason, sk.failure_reason
