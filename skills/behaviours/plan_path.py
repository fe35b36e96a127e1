"""The ``plan_path`` skill: plan the way in to a target and leave the path for ``tip_follow``."""

from __future__ import annotations

from concurrent.futures import Future
from typing import Any

import numpy as np
import py_trees

from skills.behaviours.base import Skill
from skills.behaviours.motion import Report
from skills.behaviours.registry import Param, Result, register
from skills.planning import PlanOptions, PlanResult, parse_target, plan_path
from skills.planning.search import PLANNERS

__all__ = ["PlanPath", "PLANNED_PATH_KEY"]

#: default blackboard entry of the planned path (see :class:`PlanPath`)
PLANNED_PATH_KEY = "planned_path"
#: the planner's own defaults are the skill's (one place: skills.planning.PlanOptions)
_DEFAULTS = PlanOptions()


@register(
    "plan_path",
    params=(
        Param(
            "target",
            str,
            'what to reach: "blade=ipc_r1/07 span=60% standoff_mm=15", "blade=ipc_r1/00 look=notch", the same with "for=blend" '
            '(a stand-off from which the tip stage can machine the blend there) or "tcp_mm=x,y,z heading=dx,dy,dz"',
            names="target",
        ),
        Param(
            "clearance_mm",
            float,
            "clearance required beyond the arm's radius at each section, mm",
            unit="mm",
            default=_DEFAULTS.margin_mm,
            minimum=0.0,
            maximum=50.0,
        ),
        Param(
            "planner",
            str,
            "OMPL planner",
            default=_DEFAULTS.planner,
            choices=PLANNERS,
        ),
        Param("time_s", float, "time budget of one search, s", unit="s", default=_DEFAULTS.search_time_s, minimum=0.1, maximum=60.0),
        Param(
            "check_follow",
            bool,
            "also run tip-following on the plan (drift and actual body clearance) before accepting it",
            default=_DEFAULTS.follow,
        ),
        Param(
            "drift_limit_mm",
            float,
            "largest acceptable tip-following drift, mm",
            unit="mm",
            default=_DEFAULTS.drift_limit_mm,
            minimum=0.1,
            maximum=50.0,
        ),
        Param("path_key", str, "blackboard entry to write the planned path to", default=PLANNED_PATH_KEY),
    ),
    writes=("{path_key}",),
    fields={"{path_key}": ("points_mm", "length_mm", "tcp_mm", "heading", "target", "report")},
    example={"plan_path": {"target": "blade=ipc_r1/00 look=notch", "clearance_mm": 2.0}},
    results=(
        Result(
            "{path_key}",
            "path",
            "{length_mm:.0f} mm to {target}, body clearance {min_clearance_mm:.2f} mm beyond the arm's radius",
            ("length_mm", "target", "report.min_clearance_mm", "report.max_drift_mm"),
        ),
    ),
)
class PlanPath(Skill):
    """Plan a path from the guide exit to a target through the engine model.

    The search (OMPL), rounding and smoothing (CasADi) and the checks (the whole tapered body
    clear by ``clearance_mm`` at every step of the insertion, each section's bend limit, and,
    with ``check_follow``, the tip-following drift) run off the tick. No motion.

    Writes: ``{path_key}`` (default ``planned_path``): a dict with ``points_mm`` ((N, 3) numpy
    array, base frame, from the guide exit to the tip disk), ``length_mm``, ``tcp_mm``,
    ``heading``, ``target`` and ``report`` (the planner's report as a dict).
    Fails: no world model, a target the world does not have, or no acceptable path, with the
    planner's reason (target unreachable, inside a vane or behind the annulus wall, no gap wide
    enough, bend too tight for a section, drift, no stand-off from which the blend is
    reachable).
    """

    def __init__(self, name: str, **params: Any) -> None:
        super().__init__(name, **params)
        self._future: Future[PlanResult] | None = None
        self.result: PlanResult | None = None

    def initialise(self) -> None:
        """Start the planning off the tick."""
        self._future = None
        self.result = None
        if self.world is None or self.arm is None:
            return
        p = self.params
        try:
            target = parse_target(str(p["target"]))
        except ValueError as exc:
            self._future = Future()
            self._future.set_exception(exc)
            return
        opt = PlanOptions(
            margin_mm=float(p["clearance_mm"]),
            planner=str(p["planner"]),
            search_time_s=float(p["time_s"]),
            follow=bool(p["check_follow"]),
            drift_limit_mm=float(p["drift_limit_mm"]),
        )
        self.log("info", f"{self.name}: planning a path to {target.describe()}")
        self._future = self.submit(plan_path, self.world, self.arm, target, opt)

    def update(self) -> py_trees.common.Status:
        """RUNNING while planning; SUCCESS with the path on the blackboard; FAILURE with the reason."""
        if self.world is None:
            return self.fail("no world model: give the mission a world file so the planner can see the engine")
        if self.arm is None:
            return self.fail("no robot model: the executive passes the arm to skills in setup()")
        fut = self._future
        if fut is None:
            return self.fail("planning did not start")
        if not fut.done():
            return py_trees.common.Status.RUNNING
        try:
            result = fut.result()
        except ValueError as exc:  # a bad target (TargetError) or bad options
            return self.fail(f"bad target: {exc}")
        self.result = result
        rep = result.report
        self._show(result)
        if not rep.ok:
            return self.fail(f"no path to {rep.target}: {rep.reason}")
        # A Report: the journal and the recorder summarise the blackboard every tick, and a plain dict's
        # repr would print the whole (N, 3) path each time (1-2 ms a tick).
        entry = Report(
            {
                "points_mm": np.asarray(result.points_mm, dtype=float),
                "length_mm": float(rep.length_mm),
                "tcp_mm": None if result.tcp_mm is None else np.asarray(result.tcp_mm, dtype=float),
                "heading": None if result.heading is None else np.asarray(result.heading, dtype=float),
                "target": rep.target,
                "report": rep.as_dict(),
            }
        )
        self.bb.set(str(self.params["path_key"]), entry, overwrite=True)
        drift = "" if rep.max_drift_mm is None else f", tip-following drift {rep.max_drift_mm:.2f} mm"
        if rep.blend_error_mm is not None:
            drift += f", blend reachable from the stand-off (tool stage bent {rep.tool_bend_deg:.0f} deg, margin {rep.blend_margin_mm_rad:.1f} mm/rad)"
        self.log(
            "info",
            f"{self.name}: path of {rep.length_mm:.0f} mm, body clearance {rep.min_clearance_mm:.2f} mm{drift}, planned in {rep.plan_s:.1f} s ({rep.plan_cpu_s:.1f} s CPU)",
        )
        self.feedback_message = f"planned {rep.length_mm:.0f} mm"
        return py_trees.common.Status.SUCCESS

    def _show(self, result: PlanResult) -> None:
        """The plan, where it is tight, and what was rejected, to the event sink (Rerun)."""
        ev = self.events
        if ev is None:
            return
        rep = result.report
        if len(result.points_mm):
            ev.points("planning/path", np.asarray(result.points_mm), static=True)
            tight = np.asarray(result.clearance_mm) < 1.0
            if tight.any():
                ev.points("planning/tight", np.asarray(result.points_mm)[tight], static=True)
            ev.scalar("planning/min_clearance_mm", float(rep.min_clearance_mm))
            if rep.max_drift_mm is not None:
                ev.scalar("planning/max_drift_mm", float(rep.max_drift_mm))
        if len(result.rejected_mm):
            ev.points("planning/rejected_samples", np.asarray(result.rejected_mm), static=True)
        if result.rejected_goals:
            ev.points("planning/rejected_goals", np.array([g.tcp_mm for g, _why in result.rejected_goals]), static=True)
