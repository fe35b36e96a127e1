"""Machining-aware targets: a stand-off from which the tip stage can machine the blend.

``for=blend`` targets end the path with the tip stage bent, and the planner checks with the
solvers' ``MachiningIK`` that the blend's cutter path is reachable from there
(``skills.planning.reach``). The plain camera stand-off's nearly straight tip stage cannot
follow it (the demo's blend refused at 0.72 mm off). The last test machines the blend on the
in-process simulator at the planned stand-off, through the executive's tick loop.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from skills.behaviours.motion import FEED_KEY
from skills.models.arm import Arm
from skills.planning import BladeTarget, PlanOptions, TargetError, parse_target, plan_path
from skills.planning.field import WorldDistance
from skills.planning.reach import blend_envelope, blend_reach, tool_stage_q

MISSIONS = Path(__file__).resolve().parents[1] / "missions"
FAST = PlanOptions(follow=False, time_budget_s=60.0)  # all attempts even on a loaded machine (speed is for bench/)
NOTCH = "blade=ipc_r1/00 look=notch"


@pytest.fixture(scope="module")
def dist(world, arm: Arm) -> WorldDistance:  # noqa: ANN001
    return WorldDistance(world, arm)


@pytest.fixture(scope="module")
def envelope(world, arm: Arm):  # noqa: ANN001, ANN201
    T = world.edge_frame("ipc_r1/00", 0.6, base=True)
    return blend_envelope(T, 0.8, 3.0, cutter_diameter_mm=arm.end_effector.cutter_diameter_mm)


@pytest.fixture(scope="module")
def blend_plan(world, arm: Arm, dist: WorldDistance):  # noqa: ANN001, ANN201
    return plan_path(world, arm, parse_target(NOTCH + " for=blend"), FAST, distance=dist)


def test_parse_target_for_blend_and_its_errors() -> None:
    t = parse_target("blade=ipc_r1/00 look=notch for=blend blend_depth_mm=1.2 blend_length_mm=5")
    assert isinstance(t, BladeTarget)
    assert (t.purpose, t.blend_depth_mm, t.blend_length_mm) == ("blend", 1.2, 5.0)
    assert "blend" in t.describe()
    assert parse_target(NOTCH).purpose == "inspect"  # type: ignore[union-attr]
    for text, words in (
        (NOTCH + " for=grind", "inspect or blend"),
        (NOTCH + " blend_depth_mm=1", "needs for=blend"),
        (NOTCH + " for=blend blend_depth_mm=-1", "> 0"),
        ("tcp_mm=1,2,3 heading=1,0,0 for=blend", "blade target"),
    ):
        with pytest.raises(TargetError, match=words):
            parse_target(text)


def _ending(tip: np.ndarray, h: np.ndarray, nv: np.ndarray, bend_deg: float, arc_mm: float = 110.0) -> np.ndarray:
    """A path ending at ``tip`` along ``h``: 250 mm straight, then an arc bending ``bend_deg`` toward -nv."""
    if bend_deg == 0:
        return tip - np.linspace(330.0, 0.0, 166)[:, None] * h
    th = math.radians(bend_deg)
    R = arc_mm / th
    phi = np.linspace(th, 0.0, 41)
    arc = tip - R * np.sin(phi)[:, None] * h + R * (1 - np.cos(phi))[:, None] * nv
    h0 = math.cos(th) * h - math.sin(th) * nv
    line = arc[0] - np.linspace(250.0, 2.0, 125)[:, None] * h0
    return np.vstack([line, arc])


def test_tool_stage_fit_follows_the_path(arm: Arm) -> None:
    h = np.array([1.0, 0.0, 0.0])
    P = _ending(np.array([400.0, 0.0, 0.0]), h, np.array([0.0, 0.0, 1.0]), 35.0)
    q, _o, _R, rms = tool_stage_q(arm, P)
    assert rms < 0.5  # constant curvature per section against a line-to-arc step inside section 10
    assert np.all(q[:9] == 0.0)
    assert np.degrees(np.abs(q[9:]).sum()) > 20.0  # the fitted tool stage is bent like the path


def test_reach_needs_a_bent_tool_stage(world, arm: Arm, envelope) -> None:  # noqa: ANN001
    """From a straight tip stage the cutter cannot plunge along the tool's axis; bent 35 deg it can."""
    from skills.planning.targets import _perp_basis, goal_candidates

    c = goal_candidates(world, parse_target(NOTCH))[0]
    tip = c.tcp_mm - arm.end_effector.length_mm * c.heading
    nv = _perp_basis(c.heading)[0]
    straight = blend_reach(arm, _ending(tip, c.heading, nv, 0.0), c.heading, envelope)
    bent = blend_reach(arm, _ending(tip, c.heading, nv, 35.0), c.heading, envelope)
    assert not straight.ok and straight.max_error_mm > 0.1
    assert "cannot follow the blend's cutter path" in straight.reason
    assert bent.ok and bent.max_error_mm <= 0.02, bent
    assert bent.min_sigma_mm_rad > 5 * straight.min_sigma_mm_rad
    assert 10.0 < bent.approach_mm < 15.0  # the blend's approach from the 15 mm stand-off


def test_camera_standoff_is_not_machinable_and_blend_standoff_is(world, arm: Arm, dist: WorldDistance, envelope, blend_plan) -> None:  # noqa: ANN001
    plain = plan_path(world, arm, parse_target(NOTCH), FAST, distance=dist)
    assert plain.report.ok and plain.report.blend_error_mm is None
    assert plain.heading is not None
    assert not blend_reach(arm, plain.points_mm, plain.heading, envelope).ok

    rep = blend_plan.report
    assert rep.ok, rep.reason
    assert rep.blend_error_mm is not None and rep.blend_error_mm <= 0.02
    assert rep.tool_bend_deg is not None and rep.tool_bend_deg > 20.0
    assert rep.min_clearance_mm >= 2.0 - 1e-6
    assert rep.max_curvature_ratio <= 1.03
    assert blend_reach(arm, blend_plan.points_mm, blend_plan.heading, envelope).ok
    # the same camera stand-off: 15 mm in front of the notch, the path ending at the tip disk
    ee = arm.end_effector.length_mm
    assert np.linalg.norm(blend_plan.points_mm[-1] + ee * blend_plan.heading - blend_plan.tcp_mm) < 0.5
    edge = world.edge_frame("ipc_r1/00", 0.6, base=True)[:3, 3]
    assert np.linalg.norm(blend_plan.tcp_mm - edge) == pytest.approx(15.0, abs=0.5)
    assert "blend from the stand-off" in rep.summary()


def test_blend_standoff_refused_when_no_stand_off_leaves_room(world, arm: Arm, dist: WorldDistance) -> None:  # noqa: ANN001
    """A bend so small the tool stage stays near-straight: every stand-off fails the reach check, with the reason."""
    opt = PlanOptions(follow=False, tool_bend_deg=3.0, time_budget_s=60.0)
    res = plan_path(world, arm, parse_target(NOTCH + " for=blend"), opt, distance=dist)
    assert not res.report.ok
    assert res.report.failure == "machining_reach"
    assert "cannot follow the blend's cutter path" in res.report.reason
    assert len(res.points_mm) == 0


def test_blend_at_the_planned_standoff_on_the_simulator(arm: Arm, blend_plan: Any, tmp_path: Path) -> None:
    """Follow the planned path (tip-following), then inspect, blend, verify and retract in the tick loop."""
    from skills.models.drum import exit_transform
    from skills.solvers.tip_follower import TipFollower
    from tests.support.sim_missions import REPAIR_TREE
    from tests.support.sim_missions import explain as _explain
    from tests.support.sim_missions import repair_mission as _mission
    from tests.support.sim_missions import run_mission as _run
    from tests.support.sim_missions import standoff_link as _standoff_link

    tf = TipFollower(arm, 4.0, exit_transform=lambda f: exit_transform(arm, f))
    steps = tf.plan(blend_plan.points_mm, arm.zero_q(), 0.0)
    assert steps[-1].ok, steps[-1].reason
    assert max(s.drift_mm for s in steps) <= 5.0
    st = {"arm": arm, "record": [(0.0, arm.zero_q())] + [(float(s.insertion_mm), np.asarray(s.q)) for s in steps]}
    link, bb = _standoff_link(st, MISSIONS / "worlds/trent_ipc_mockup.yaml")
    to = bb[FEED_KEY] - 30.0
    res, root, link = _run(_mission(tmp_path, REPAIR_TREE % {"to": to}), link, bb)
    assert res.outcome == "succeeded", _explain(res, root)
    assert float(res.results["blend_error_mm"]) <= 0.1
    assert link.env.materials["ipc_r1/00"].version > 0  # material was removed


def test_skill_and_cli_take_a_blend_target(world, arm: Arm, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:  # noqa: ANN001
    """The plan_path skill writes the blend figures to the blackboard and says so; plan-path --json reports them."""
    import json

    import py_trees

    from executive.cli import main as cli_main
    from skills.world import DEFAULT_WORLD
    from tests.support.fakes import FakeEvents, InlineExecutor
    from tests.support.skill_env import plan_path_skill as _skill

    sk = _skill(target=NOTCH + " for=blend", check_follow=False)
    ev = FakeEvents()
    sk.setup(arm=arm, world=world, events=ev, executor=InlineExecutor())
    for _ in range(10):
        sk.tick_once()
        if sk.status != py_trees.common.Status.RUNNING:
            break
    assert sk.status == py_trees.common.Status.SUCCESS, sk.failure_reason
    entry = py_trees.blackboard.Blackboard.get("/planned_path")
    assert entry["report"]["blend_error_mm"] <= 0.02 and entry["report"]["tool_bend_deg"] > 20.0
    assert any("blend reachable from the stand-off" in t for t in ev.texts())
    # The journal and the recorder summarise the blackboard every tick: the path's entry shows its
    # scalars, not its (N, 3) points (printing those cost 1-2 ms a tick).
    from executive.runner import summarise

    line = summarise(entry)
    assert "length_mm=" in line and "array" not in line and len(line) < 120, line

    out = tmp_path / "p.yaml"
    rc = cli_main(
        ["plan-path", "--world", str(DEFAULT_WORLD), "--target", NOTCH + " for=blend", "--no-follow", "--json", "--out", str(out)]
    )
    rep = json.loads(capsys.readouterr().out)
    assert rc == 0 and rep["ok"] and rep["blend_error_mm"] <= 0.02
    assert "# blend from the stand-off" in out.read_text()
