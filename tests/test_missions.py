"""The shipped missions, and injected faults, through the executive's tick loop.

The missions run in-process on :class:`tests.fakes.SimFakeLink` (the model's own shape with
the world's cameras and material removal; the executive's ``Executive`` loop, lockstep
mission clock, real skills, solvers and world). The fault tests start at the stand-off in
front of the notched blade (the insertion record of a tip-following plan of the shipped path,
computed once) so that they need not navigate 1.2 m each: a notch too deep for the limits, a
path into a vane, a camera that fails; each falls back to retract as the tree says, with the
reason in the result. When a tree test fails it prints the tree with statuses.
"""

from __future__ import annotations

import os
import textwrap
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from executive.clock import MissionClock
from executive.mission import load_mission
from executive.runner import Executive, RunResult
from executive.tree import build_tree, render
from skills.motion import FEED_KEY, Q_KEY, RECORD_KEY, InsertionRecord
from tests.fakes import FakeLink, SimFakeLink

MISSIONS = Path(__file__).resolve().parents[1] / "missions"
SHIPPED = ("ipc_stage1_inspect.yaml", "ipc_stage1_inspect_and_blend.yaml", "endoscope_survey.yaml")


def _run(
    path: Path, link: Any = None, blackboard: dict[str, Any] | None = None, max_ticks: int = 200_000, on_start: Any = None
) -> tuple[RunResult, Any, Any]:
    m = load_mission(path)
    root = build_tree(m.root)
    if link is None:
        link = SimFakeLink(m.arm, m.world) if m.world is not None else FakeLink()
    clock = MissionClock("lockstep", m.tick_hz, source=lambda: link.t)
    ex = Executive(root, link, clock, arm=m.arm, world=m.world, blackboard={**m.blackboard, **(blackboard or {})}, heartbeat_s=None)
    if on_start is not None:
        on_start(ex)
    res = ex.run(max_ticks=max_ticks)
    return res, root, link


def _explain(res: RunResult, root: Any) -> str:
    return f"{res.outcome}: {res.reason}\n{render(root)}"


@pytest.mark.parametrize("name", SHIPPED)
def test_shipped_missions_validate(name: str) -> None:
    m = load_mission(MISSIONS / name)
    assert m.name == name.removesuffix(".yaml")


# --------------------------------------------------------------------- at the stand-off
@pytest.fixture(scope="module")
def at_standoff() -> dict[str, Any]:
    """The insertion record of following the shipped path to the stand-off (planned once)."""
    from skills.arm import Arm
    from skills.drum import exit_transform
    from skills.paths import load_path
    from skills.solvers.tip_follow import TipFollower

    arm = Arm.default()
    tf = TipFollower(arm, 4.0, exit_transform=lambda f: exit_transform(arm, f))
    steps = tf.plan(load_path(MISSIONS / "paths" / "trent_xwb_ipc_stage1.yaml"), arm.zero_q(), 0.0)
    assert steps[-1].ok
    rec = [(0.0, arm.zero_q())] + [(float(s.insertion_mm), np.asarray(s.q)) for s in steps]
    return {"arm": arm, "record": rec}


def _standoff_link(st: dict[str, Any], world_file: Path, **kw: Any) -> tuple[SimFakeLink, dict[str, Any]]:
    from skills.cables import spool_positions
    from skills.world import load_world

    arm = st["arm"]
    feed, q = st["record"][-1]
    link = SimFakeLink(arm, load_world(world_file), **kw)
    link.spools = link.spool_target = spool_positions(arm, q)
    link.feed = link.feed_target = feed
    # the record's last 40 mm: retract backs out that far (to_feed_mm in the test missions)
    rec = InsertionRecord((f, q) for f, q in st["record"] if f >= feed - 40.0)
    return link, {Q_KEY: q.copy(), FEED_KEY: feed, RECORD_KEY: rec}


def _mission(tmp_path: Path, body: str, world: str = "worlds/trent_ipc_mockup.yaml") -> Path:
    text = textwrap.dedent(
        f"""\
        mission: test
        robot: {MISSIONS / "robots/slender_25dof.yaml"}
        world: {MISSIONS / world if not os.path.isabs(world) else world}
        blackboard: {{blend_verified: false}}
        tree:
        """
    ) + textwrap.indent(textwrap.dedent(body), "  ")
    p = tmp_path / "m.yaml"
    p.write_text(text)
    return p


REPAIR_TREE = """\
selector:
  name: mission
  children:
    - sequence:
        name: repair
        children:
          - inspect: {blade: ipc_r1/00}
          - blend: {limit_depth_mm: 1.5, limit_length_mm: 10.0, depth_per_pass_mm: 0.3, cut_speed_mm_s: 1.0}
          - verify_blend: {max_error_mm: 0.1}
          - retract: {to_feed_mm: %(to)s}
    - sequence:
        name: fallback
        children:
          - retract: {to_feed_mm: %(to)s}
          - check: {name: repaired, expression: "blend_verified == True"}
"""


def test_fault_notch_too_deep_refuses_and_retracts(at_standoff: dict[str, Any], tmp_path: Path) -> None:
    src = (MISSIONS / "worlds/trent_ipc_mockup.yaml").read_text()
    deep = src.replace("depth_mm: 0.8             # into the chord", "depth_mm: 1.6             # into the chord")
    assert deep != src
    wf = tmp_path / "deep_world.yaml"
    wf.write_text(deep)
    link, bb = _standoff_link(at_standoff, wf)
    to = bb[FEED_KEY] - 30.0
    res, root, link = _run(_mission(tmp_path, REPAIR_TREE % {"to": to}, world=str(wf)), link, bb)
    assert res.outcome == "failed", _explain(res, root)
    assert "blend refused, outside the limits: blend depth" in res.reason, _explain(res, root)
    assert "exceeds the limit of 1.500 mm" in res.reason
    assert not any(c.startswith("spindle True") for c in link.commands)  # nothing was cut
    assert link.feed == pytest.approx(to, abs=0.1)  # the fallback retracted


def test_fault_camera_failing_falls_back(at_standoff: dict[str, Any], tmp_path: Path) -> None:
    link, bb = _standoff_link(at_standoff, MISSIONS / "worlds/trent_ipc_mockup.yaml", fail_camera="right")
    to = bb[FEED_KEY] - 30.0
    res, root, link = _run(_mission(tmp_path, REPAIR_TREE % {"to": to}), link, bb)
    assert res.outcome == "failed", _explain(res, root)
    assert "camera" in res.reason and "right" in res.reason, _explain(res, root)
    assert link.feed == pytest.approx(to, abs=0.1)


def test_fault_path_into_a_vane_stops_before_contact(at_standoff: dict[str, Any], tmp_path: Path) -> None:
    # from the stand-off, a straight path sideways into the blade row's vanes
    link, bb = _standoff_link(at_standoff, MISSIONS / "worlds/trent_ipc_mockup.yaml")
    arm = at_standoff["arm"]
    from skills.motion import tcp_pose_base

    T = tcp_pose_base(arm, bb[Q_KEY], bb[FEED_KEY])
    path = tmp_path / "into_vane.yaml"
    # the path so far (the record's tip targets are the path) then 60 mm along the tool axis
    from skills.solvers.tip_follow import TipFollower  # noqa: F401 - the solver must be there

    pts = np.array([p for p in _tip_points(arm, at_standoff["record"])])
    end = pts[-1] + np.outer(np.arange(1, 31) * 2.0, T[:3, 0])
    path.write_text("points_mm:\n" + "".join(f"  - [{x:.4f}, {y:.4f}, {z:.4f}]\n" for x, y, z in np.vstack([pts, end])))
    to = bb[FEED_KEY] - 30.0
    tree = f"""\
selector:
  name: mission
  children:
    - sequence:
        name: go
        children:
          - tip_follow: {{path_file: {path}, clearance_mm: 0.5}}
    - sequence:
        name: fallback
        children:
          - retract: {{to_feed_mm: {to}}}
          - check: {{name: arrived, expression: "False"}}
"""
    res, root, link = _run(_mission(tmp_path, tree), link, bb)
    assert res.outcome == "failed", _explain(res, root)
    assert "stopped before contact" in res.reason, _explain(res, root)
    assert link.feed == pytest.approx(to, abs=0.1)


def _tip_points(arm: Any, record: list[tuple[float, np.ndarray]]) -> list[np.ndarray]:
    from skills.kinematics import forward_kinematics
    from skills.motion import fk_to_base

    out = [np.zeros(3)]
    for f, q in record[1:]:
        out.append(fk_to_base(arm, forward_kinematics(arm, q).tip_pose[:3, 3][None, :], f, exit_error=False)[0])
    return out


def test_repair_at_the_standoff(at_standoff: dict[str, Any], tmp_path: Path) -> None:
    """inspect -> blend -> verify -> retract from the stand-off on the simulated engine."""
    link, bb = _standoff_link(at_standoff, MISSIONS / "worlds/trent_ipc_mockup.yaml")
    to = bb[FEED_KEY] - 30.0
    res, root, link = _run(_mission(tmp_path, REPAIR_TREE % {"to": to}), link, bb)
    assert res.outcome == "succeeded", _explain(res, root)
    err = float(res.results["blend_error_mm"])
    import py_trees

    from skills import blendplan as bp
    from skills.verify_blend import plan_from_record

    plan = plan_from_record(py_trees.blackboard.Blackboard.storage["/blend_result"])
    u, depth = link.env.materials["ipc_r1/00"].edge_profile(plan.span_position)
    true_err = bp.profile_error_mm(plan, u, depth)
    sel = np.abs(u) <= 0.5 * plan.length_mm
    e = depth[sel] - bp.arc_depth_mm(plan, u[sel])
    print("true error by u:", [(round(float(a), 2), round(float(b), 3)) for a, b in zip(u[sel][::15], e[::15], strict=False)])
    print(f"blend: measured error against the plan {err:.4f} mm, true {true_err:.4f} mm;", res.results["blend_check"])
    assert err <= 0.1 and true_err <= 0.1
    assert link.env.materials["ipc_r1/00"].version > 0  # material was removed
    assert link.feed == pytest.approx(to, abs=0.1)


# --------------------------------------------------------------------- whole shipped missions
SLOW = pytest.mark.skipif(not os.environ.get("ONWING_FULL_MISSIONS"), reason="set ONWING_FULL_MISSIONS=1 (each navigates 1.2 m: minutes)")


@SLOW
@pytest.mark.parametrize("name", SHIPPED)
def test_shipped_mission_succeeds(name: str) -> None:
    res, root, _link = _run(MISSIONS / name)
    assert res.outcome == "succeeded", _explain(res, root)
