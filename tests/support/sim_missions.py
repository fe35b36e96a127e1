"""Helpers of the tests that run missions in-process on :class:`tests.support.fakes.SimFakeLink`
(the executive's tick loop, lockstep mission clock, real skills, solvers and world): run a
mission file (:func:`run_mission`), explain a result with the tree's statuses, start at the
stand-off in front of the notched blade (:func:`standoff_link`), and a repair mission file
(:func:`repair_mission`, :data:`REPAIR_TREE`)."""

from __future__ import annotations

import os
import textwrap
import time
from pathlib import Path
from typing import Any

from executive.clock import MissionClock
from executive.mission import load_mission
from executive.runner import Executive, RunResult
from executive.tree import build_tree, render
from skills.behaviours.motion import FEED_KEY, Q_KEY, RECORD_KEY, InsertionRecord
from tests.support import REPO
from tests.support.fakes import FakeLink, SimFakeLink, lockstep_executor

MISSIONS = REPO / "missions"


def run_mission(
    path: Path, link: Any = None, blackboard: dict[str, Any] | None = None, max_ticks: int = 200_000, on_start: Any = None
) -> tuple[RunResult, Any, Any]:
    """Run the mission file ``path`` to its end in lockstep (on ``link``, default a SimFakeLink of
    its world or a FakeLink); returns (result, tree root, link) and prints the figures."""
    m = load_mission(path)
    root = build_tree(m.root)
    if link is None:
        link = SimFakeLink(m.arm, m.world) if m.world is not None else FakeLink(arm=m.arm)
    clock = MissionClock("lockstep", m.tick_hz, source=lambda: link.t)
    ex = Executive(root, link, clock, arm=m.arm, world=m.world, blackboard={**m.blackboard, **(blackboard or {})}, heartbeat_s=None)
    lockstep_executor(ex, link)
    if on_start is not None:
        on_start(ex)
    wall0, cpu0 = time.monotonic(), time.process_time()
    res = ex.run(max_ticks=max_ticks)
    print(
        f"{path.name}: {res.outcome}, {res.ticks} ticks, {res.sim_time_s:.0f} s mission time, "
        f"{time.monotonic() - wall0:.1f} s wall, {time.process_time() - cpu0:.1f} s CPU"
    )
    return res, root, link


def explain(res: RunResult, root: Any) -> str:
    """The outcome, reason and tree with statuses (an assertion's message)."""
    return f"{res.outcome}: {res.reason}\n{render(root)}"


def standoff_link(st: dict[str, Any], world_file: Path, **kw: Any) -> tuple[SimFakeLink, dict[str, Any]]:
    """A SimFakeLink of ``world_file`` with the arm at the end of ``st`` (the ``at_standoff``
    fixture's arm and record) and the blackboard that goes with it (q, feed, the last 40 mm of
    the record)."""
    from skills.models.insertion import spools_for
    from skills.world import load_world

    arm = st["arm"]
    feed, q = st["record"][-1]
    link = SimFakeLink(arm, load_world(world_file), **kw)
    link.spools = link.spool_target = spools_for(arm, q, feed)
    link.feed = link.feed_target = feed
    # the record's last 40 mm: retract backs out that far (to_feed_mm in the test missions)
    rec = InsertionRecord((f, q) for f, q in st["record"] if f >= feed - 40.0)
    return link, {Q_KEY: q.copy(), FEED_KEY: feed, RECORD_KEY: rec}


def repair_mission(tmp_path: Path, body: str, world: str = "worlds/trent_ipc_mockup.yaml") -> Path:
    """``tmp_path/m.yaml``: the shipped robot, ``world`` (relative to missions/ or absolute) and the tree ``body``."""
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


#: inspect, blend, verify and retract, with a fallback that retracts (``%(to)s``: the retract's feed)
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
