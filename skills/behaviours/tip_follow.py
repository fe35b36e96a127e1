"""The ``tip_follow`` skill: navigate the arm along a path, its body following its tip."""

from __future__ import annotations

import math
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import py_trees

from skills.behaviours.motion import Report, SteppedMotionSkill, StepResult, as_q, clearance_guard
from skills.behaviours.registry import Limit, Param, Result, register
from skills.models.arm import Arm
from skills.models.drum import exit_transform

if TYPE_CHECKING:
    from skills.solvers.tip_follower import FollowStep, TipFollower

__all__ = ["TipFollow", "HEADING_KEY", "NAVIGATION_FIELDS", "make_follower"]

#: where the endoscope keeps the tip heading (unit vector, base frame)
HEADING_KEY = "endoscope_heading"

#: the fields of the ``navigation`` entry tip_follow and endoscope write (their step statistics)
NAVIGATION_FIELDS = ("steps", "feed_mm", "max_drift_mm", "max_tip_error_mm", "min_clearance_mm")


#: the guards every navigating skill takes (tip_follow, endoscope), with their units and ranges
NAVIGATION_GUARDS: tuple[Param, ...] = (
    Param("step_mm", float, "insertion between tip-following solves, mm", unit="mm", default=2.0, minimum=0.2, maximum=20.0),
    Param(
        "drift_limit_mm",
        float,
        "fail when the body drifts more than this from the path, mm",
        unit="mm",
        default=10.0,
        minimum=0.1,
        maximum=100.0,
    ),
    Param(
        "tip_error_limit_mm",
        float,
        "fail when the tip is further than this from the path, mm",
        unit="mm",
        default=2.0,
        minimum=0.01,
        maximum=50.0,
    ),
    Param(
        "clearance_mm",
        float,
        "fail before any section comes closer than this to the engine, mm",
        unit="mm",
        default=0.5,
        minimum=0.0,
        maximum=50.0,
    ),
    Param("tension_fraction", float, "fail when a cable passes this fraction of its tension limit", default=0.9, minimum=0.1, maximum=1.0),
    Param("feed_speed_mm_s", float, "drum speed (0: the drum's feed speed), mm/s", unit="mm/s", default=0.0, minimum=0.0, maximum=20.0),
)

#: how a navigation (``tip_follow``, ``endoscope``) reads as a result, checked against NAVIGATION_GUARDS
NAVIGATION_RESULT = Result(
    "navigation",
    "navigation",
    "{steps} steps to {feed_mm:.0f} mm of insertion, max drift {max_drift_mm:.2f} mm, max tip error {max_tip_error_mm:.2f} mm, "
    "min clearance {min_clearance_mm:.1f} mm",
    ("steps", "feed_mm", "max_drift_mm", "max_tip_error_mm", "min_clearance_mm"),
    limits=(
        Limit("max_drift_mm", "<=", "drift_limit_mm", "body drift from the path"),
        Limit("max_tip_error_mm", "<=", "tip_error_limit_mm", "tip error from the path"),
        Limit("min_clearance_mm", ">=", "clearance_mm", "clearance to the engine"),
    ),
)


@register(
    "tip_follow",
    params=(
        Param("path_file", str, "path file (missions/paths/*.yaml) to follow from the guide exit", default="", file=True),
        Param(
            "shape_deg",
            list,
            "or: the final configuration, 24 numbers (beta1, beta2 per section, base first), deg",
            unit="deg",
            default=None,
        ),
        Param("heading", bool, "or: follow the endoscope heading (blackboard endoscope_heading) straight for length_mm", default=False),
        Param("path_key", str, "or: follow the path a plan_path skill wrote to this blackboard entry (e.g. planned_path)", default=""),
        Param("length_mm", float, "how far along the path to go (0: to its end), mm", unit="mm", default=0.0, minimum=0.0, maximum=2000.0),
        *NAVIGATION_GUARDS,
    ),
    reads=("{path_key}",),
    writes=("q_cmd", "feed_cmd_mm", "insertion_record", "navigation"),
    fields={"navigation": NAVIGATION_FIELDS},
    example={"tip_follow": {"path_file": "paths/trent_xwb_ipc_stage1.yaml", "drift_limit_mm": 10.0}},
    results=(NAVIGATION_RESULT,),
)
class TipFollow(SteppedMotionSkill):
    """Navigate along a path file, to a final-configuration shape, or along the endoscope heading.

    The tip-following solver (``skills.solvers.tip_follower.TipFollower``) computes one step
    of ``step_mm`` of insertion at a time, off the tick, while the pack moves through the
    previous one; between steps the spool setpoints are interpolated at the drum's feed
    speed. Each step is checked before it is sent: the body's drift from the path, the
    tip's error, and the clearance of every exposed section to the engine model (so the
    skill fails before contact, not after). The pack's cable tensions are checked every tick.

    Reads: ``q_cmd``, ``feed_cmd_mm`` (the arm's commanded state), ``endoscope_heading``
    (heading mode only), ``{path_key}`` (planned-path mode: the entry ``plan_path`` wrote,
    whose ``points_mm`` is the path from the guide exit).
    Writes: ``q_cmd``, ``feed_cmd_mm``; appends each step (feed_mm, q) to
    ``insertion_record`` (for ``retract``); ``navigation``: {steps, feed_mm, max_drift_mm,
    max_tip_error_mm, min_clearance_mm}.
    Fails: no path given (or more than one source), a path file that does not load, a step
    whose drift, tip error or clearance is out of bounds (naming the section and surface),
    the solver's own failure, a tension over the bound, or a pack fault.
    """

    records = True
    #: steps solved ahead of the pack (the solver shares the GIL with the tick loop)
    lookahead = 4

    def __init__(self, name: str, **params: Any) -> None:
        super().__init__(name, **params)
        self.bb.register_key(key="navigation", access=py_trees.common.Access.WRITE)
        self.bb.register_key(key=HEADING_KEY, access=py_trees.common.Access.READ)
        self.tension_fraction = float(self.params["tension_fraction"])

    def setup(self, **kwargs: Any) -> None:
        """Take the links and build the solver once (its compiled problem is cached), off the ticks."""
        super().setup(**kwargs)
        if self.arm is not None:
            make_follower(self.arm, self.params)
            clearance_guard(self.world, self.arm)

    def streamer_options(self) -> dict[str, Any]:
        v = float(self.params["feed_speed_mm_s"])
        return {"feed_speed_mm_s": v} if v > 0 else {}

    # ---------------------------------------------------------------- planning
    def _path_points(self, q0: np.ndarray, feed0: float) -> tuple[np.ndarray | None, str]:
        """(path points from the exit, mm) for path or shape mode; (None, "") in heading mode."""
        p = self.params
        sources = [bool(p["path_file"]), p["shape_deg"] is not None and len(p["shape_deg"]) > 0, bool(p["heading"]), bool(p["path_key"])]
        if sum(sources) != 1:
            return None, "give exactly one of path_file, shape_deg, heading: true or path_key"
        if p["path_key"]:
            key = str(p["path_key"])
            entry = self.bb.get(key) if self.bb.exists(key) else None
            pts = entry.get("points_mm") if isinstance(entry, dict) else None
            if pts is None or np.asarray(pts).ndim != 2 or np.asarray(pts).shape[0] < 2:
                return None, f"no planned path on the blackboard at {key!r} (run plan_path first)"
            pts = np.asarray(pts, dtype=float)
            from skills.models.paths import path_from_points

            try:
                dense = np.asarray(path_from_points(pts, source=f"blackboard {key}").dense_mm, dtype=float)
            except ValueError as exc:
                return None, f"the planned path at {key!r} is not usable: {exc}"
            length = float(p["length_mm"])
            return (_truncate(dense, length) if length > 0 else dense), ""
        if p["path_file"]:
            from skills.models.paths import load_path

            spec = load_path(Path(str(p["path_file"])))
            length = float(p["length_mm"])
            if length > 0:
                return _truncate(np.asarray(spec.dense_mm, dtype=float), length), ""
            return np.asarray(spec.dense_mm, dtype=float), ""
        if sources[1]:
            shape = list(p["shape_deg"])
            if len(shape) != 2 * self.arm.n_sections:
                return None, f"shape_deg has {len(shape)} numbers; give {2 * self.arm.n_sections} (beta1, beta2 per section, deg)"
            q_f = as_q(shape, self.arm.n_sections)
            lim = np.asarray(self.arm.joint_limits_rad)[:, None]
            if np.any(np.abs(q_f) > lim + 1e-9):
                return None, "shape_deg bends a section past its joint limit"
            feed_end = float(p["length_mm"]) or self.arm.total_length_mm
            from skills.solvers.tip_follower import path_from_configuration

            return np.asarray(path_from_configuration(self.arm, q_f, feed_end).dense_mm, dtype=float), ""
        return None, ""

    def start_motion(self, q0: np.ndarray, feed0_mm: float) -> str:
        self._q0 = q0
        self._feed0 = feed0_mm
        self._guard = clearance_guard(self.world, self.arm)
        self._stats = {"steps": 0, "feed_mm": feed0_mm, "max_drift_mm": 0.0, "max_tip_error_mm": 0.0, "min_clearance_mm": math.inf}
        pts, why = self._path_points(q0, feed0_mm)
        if why:
            return why
        self._follower = make_follower(self.arm, self.params)
        length = float(self.params["length_mm"])
        if pts is not None:
            if len(pts) < 2 or float(np.linalg.norm(np.diff(pts, axis=0), axis=1).sum()) <= feed0_mm + 1e-6:
                return f"the path ({float(np.linalg.norm(np.diff(pts, axis=0), axis=1).sum()) if len(pts) > 1 else 0.0:.1f} mm) ends before the arm's insertion of {feed0_mm:.1f} mm"
            self._follower.start(pts, q0, feed0_mm)
        else:
            if not self.bb.exists(HEADING_KEY) or self.bb.get(HEADING_KEY) is None:
                return "heading mode needs endoscope_heading on the blackboard (run endoscope first)"
            if length <= 0:
                return "heading mode needs length_mm > 0"
            heading = np.asarray(self.bb.get(HEADING_KEY), dtype=float).reshape(3)
            self._follower.start(None, q0, feed0_mm)
            self._follower.extend_straight(heading / np.linalg.norm(heading), length)
        return ""

    def produce(self) -> StepResult | None:
        fs = self._follower.next()
        if fs is None:
            return None
        return self.check_follow_step(fs)

    def check_follow_step(self, fs: FollowStep) -> StepResult:
        """The guards on one FollowStep (drift, tip error, clearance) -> a StepResult."""
        p = self.params
        feed = float(fs.insertion_mm)
        q = np.asarray(fs.q, dtype=float).reshape(self.arm.n_sections, 2)
        clear, where = self._guard.check(q, feed)
        st = self._stats
        st["steps"] += 1
        st["feed_mm"] = feed
        st["max_drift_mm"] = max(st["max_drift_mm"], float(fs.drift_mm))
        st["max_tip_error_mm"] = max(st["max_tip_error_mm"], float(fs.tip_error_mm))
        st["min_clearance_mm"] = min(st["min_clearance_mm"], clear)
        metrics = {
            "insertion_mm": feed,
            "drift_mm": float(fs.drift_mm),
            "tip_error_mm": float(fs.tip_error_mm),
            "solve_ms": float(fs.solve_ms),
        }
        if math.isfinite(clear):
            metrics["clearance_mm"] = clear
        at = f"at {feed:.1f} mm of insertion"
        if not fs.ok:
            return self.step_result(feed, q, f"tip-following failed {at}: {fs.reason or 'no reason given'}", **metrics)
        if fs.drift_mm > float(p["drift_limit_mm"]):
            return self.step_result(feed, q, f"drift {fs.drift_mm:.1f} mm {at} exceeds the {p['drift_limit_mm']:g} mm bound", **metrics)
        if fs.tip_error_mm > float(p["tip_error_limit_mm"]):
            return self.step_result(feed, q, f"tip error {fs.tip_error_mm:.2f} mm {at} exceeds {p['tip_error_limit_mm']:g} mm", **metrics)
        if clear < float(p["clearance_mm"]):
            return self.step_result(
                feed, q, f"stopped before contact {at}: {where} would be {clear:.2f} mm away (< {p['clearance_mm']:g} mm)", **metrics
            )
        return self.step_result(feed, q, **metrics)

    def motion_update(self) -> py_trees.common.Status:
        self.bb.set("navigation", Report(self._stats))
        status = super().motion_update()
        self.feedback_message = f"insertion {self._stats['feed_mm']:.1f} mm, drift {self.last_metrics.get('drift_mm', 0.0):.2f} mm"
        return status


def make_follower(arm: Arm, params: Mapping[str, Any]) -> TipFollower:
    """The tip-follower for a navigating skill's parameters (``step_mm``, ``tip_error_limit_mm``,
    ``drift_limit_mm``: :data:`NAVIGATION_GUARDS`), with the coil's exit error model."""
    from skills.solvers.tip_follower import TipFollower  # CasADi: imported when a skill first navigates

    return TipFollower(
        arm,
        step_mm=float(params["step_mm"]),
        tip_tolerance_mm=float(params["tip_error_limit_mm"]),
        drift_limit_mm=float(params["drift_limit_mm"]),
        exit_transform=lambda f: exit_transform(arm, f),
    )


def _truncate(points: np.ndarray, length_mm: float) -> np.ndarray:
    """The first ``length_mm`` of a polyline."""
    seg = np.linalg.norm(np.diff(points, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    if length_mm >= s[-1]:
        return points
    k = int(np.searchsorted(s, length_mm))
    t = (length_mm - s[k - 1]) / max(seg[k - 1], 1e-12)
    end = points[k - 1] + t * (points[k] - points[k - 1])
    return np.vstack([points[:k], end])
