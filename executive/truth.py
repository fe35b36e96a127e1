"""The simulator's truth beside the executive's own figures (simulator only, labelled as truth).

On a simulated pack the executive's figures (the ``navigation`` entry's drift and tip error, the
``blend_check`` of ``verify_blend``) are what the controller believes: its model of the arm, its
cameras. :class:`TruthReport` puts the true ones beside them, for an engineer judging the
controller, never for a skill (the skills never see a truth frame or the profile query):

* **navigation**: while a ``tip_follow`` runs, from the pack's ``Truth`` frames (the true
  backbone and tip, ``docs/protocol.md``): the paper's drift of the true body from the path (every
  path point up to the insertion, to the closest point of the true backbone) and the true tip's
  distance from its target on the path (the path point at the arc length of the measured feed);
  at the end of the skill the true tip's and TCP's error at the target, before the skill's
  arrival correction (``tip_error_arrival_mm``) and after it (``tip_error_mm``, ``tcp_error_mm``:
  the TCP against where the model put it at the path's end);
* **blend**: once a ``blend`` has written its result, the blade's true leading edge, queried from
  the simulator (``pack/truth/profile``), against the plan: the largest |true - planned| depth
  over the blend's length (``error_mm``, what ``verify_blend`` estimates from its images).

The run's results get them as the ``truth_navigation`` and ``truth_blend`` entries; the recorder
logs the per-tick scalars (``truth_drift_mm``, ``truth_tip_error_mm``) through ``log_metrics``.
A real pack publishes no truth and serves no profile: the report stays empty.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
import py_trees
from py_trees.common import Status

from executive.run_results import ResultLine
from skills.behaviours.blend import Blend
from skills.behaviours.motion import Report
from skills.behaviours.tip_follow import TipFollow
from skills.behaviours.verify_blend import plan_from_record
from skills.models import blendplan as bp
from skills.pack import protocol as P
from skills.pack.link import LinkError
from skills.solvers.tip_follower import drift_mm
from skills.world.model import World

__all__ = ["TruthReport", "true_drift_mm", "truth_result_lines", "TRUTH_DRIFT_EVERY"]

#: the true drift (a search over the whole path so far) is computed every this many truth frames
TRUTH_DRIFT_EVERY = 5
#: path points for the drift, at most this far apart along the path, mm (the follower's step)
DRIFT_STEP_MM = 2.0


def true_drift_mm(path_mm: np.ndarray, feed_mm: float, backbone_mm: np.ndarray) -> float:
    """The paper's drift of a body from a path: every path point up to arc length ``feed_mm``
    (every ``DRIFT_STEP_MM`` and the last) to the closest point of the body polyline
    ``backbone_mm`` (N, 3), the largest, mm (``skills.solvers.tip_follower.drift_mm``, every
    segment searched)."""
    pts = _sample(path_mm, np.unique(np.append(np.arange(0.0, max(feed_mm, 0.0), DRIFT_STEP_MM), max(feed_mm, 0.0))))
    bb = np.asarray(backbone_mm, dtype=float).reshape(-1, 3)
    out = np.flatnonzero(bb[:, 0] > 0.0)  # the part in the guide and on the drum follows no path
    if len(out) == 0:
        return 0.0
    return float(drift_mm(pts, bb[max(int(out[0]) - 1, 0) :])[0])


def _arc(path_mm: np.ndarray) -> np.ndarray:
    return np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(path_mm, axis=0), axis=1))])


def _sample(path_mm: np.ndarray, s_mm: np.ndarray) -> np.ndarray:
    """Points of a polyline at arc lengths ``s_mm`` (clamped to its ends)."""
    p = np.asarray(path_mm, dtype=float)
    s = _arc(p)
    return np.column_stack([np.interp(s_mm, s, p[:, i]) for i in range(3)])


class _Navigation:
    """The truth of one tip_follow run (the skill instance it watches)."""

    def __init__(self, skill: TipFollow) -> None:
        self.skill = skill
        self.max_drift_mm = 0.0
        self.max_tip_error_mm = 0.0
        self.tip_error_arrival_mm: float | None = None
        self.tcp_error_arrival_mm: float | None = None
        self.tip_error_mm: float | None = None
        self.tcp_error_mm: float | None = None
        self.frames = 0
        self.last_truth: P.Truth | None = None
        self.last_feed_mm: float | None = None

    def errors(self, truth: P.Truth, feed_mm: float) -> tuple[float, float | None]:
        """(true tip error to its target on the path, true TCP error to the model's arrival TCP or None)."""
        path = self.skill.path_mm
        assert path is not None
        tip = np.asarray(truth.tip_pose, dtype=float).reshape(4, 4)[:3, 3]
        target = _sample(path, np.array([feed_mm]))[0]
        tcp_err = None
        arrival = self.skill.arrival_tcp_mm
        if arrival is not None and len(truth.tcp_pose) == 16:
            tcp_err = float(np.linalg.norm(np.asarray(truth.tcp_pose, dtype=float).reshape(4, 4)[:3, 3] - arrival))
        return float(np.linalg.norm(tip - target)), tcp_err

    def as_report(self) -> Report:
        out: dict[str, float | str] = {
            "max_drift_mm": self.max_drift_mm,
            "max_tip_error_mm": self.max_tip_error_mm,
        }
        for k in ("tip_error_arrival_mm", "tcp_error_arrival_mm", "tip_error_mm", "tcp_error_mm"):
            v = getattr(self, k)
            if v is not None:
                out[k] = v
        out["source"] = "simulator truth"
        return Report(out)


class TruthReport:
    """Collects the simulator's true figures during a run (see the module docstring).

    Args:
        root: the mission tree (its ``tip_follow`` and ``blend`` skills are watched).
        world: the world model (the blades' spans), or None.
        profile_query: ``blade -> protocol.BladeProfile`` (the link's simulator-only
            ``true_profile``), or None when the link has none.
        log_metrics: where the per-tick truth scalars go (the recorder's ``log_metrics``), or None.
    """

    def __init__(
        self,
        root: py_trees.behaviour.Behaviour,
        world: World | None,
        profile_query: Callable[[str], P.BladeProfile] | None,
        log_metrics: Callable[..., None] | None = None,
    ) -> None:
        self.root = root
        self.world = world
        self.profile_query = profile_query
        self.log_metrics = log_metrics
        self._navs: dict[int, _Navigation] = {}
        self._last_nav: _Navigation | None = None
        self._blend_done: set[int] = set()
        self.blend: Report | None = None
        self.notes: list[str] = []
        self.frames = 0

    # ------------------------------------------------------------------ per tick
    def observe(self, truth: P.Truth | None, feed_mm: float | None) -> None:
        """One tick: the newest truth frame (None: none came) and the measured drum feed, mm."""
        if truth is not None:
            self.frames += 1
        for b in self.root.iterate():
            if isinstance(b, TipFollow):
                self._observe_navigation(b, truth, feed_mm)
            elif isinstance(b, Blend) and b.status == Status.SUCCESS and id(b) not in self._blend_done:
                self._blend_done.add(id(b))
                self._observe_blend(b)

    def _observe_navigation(self, skill: TipFollow, truth: P.Truth | None, feed_mm: float | None) -> None:
        nav = self._navs.get(id(skill))
        if skill.status == Status.RUNNING and skill.path_mm is not None:
            if nav is None or nav.skill is not skill:
                nav = self._navs[id(skill)] = _Navigation(skill)
                self._last_nav = nav
            if truth is None or feed_mm is None:
                return
            nav.frames += 1
            if skill.phase == "following":
                tip_err, _ = nav.errors(truth, feed_mm)
                nav.max_tip_error_mm = max(nav.max_tip_error_mm, tip_err)
                scalars = {"truth_tip_error_mm": tip_err}
                if nav.frames % TRUTH_DRIFT_EVERY == 1:
                    d = true_drift_mm(skill.path_mm, feed_mm, np.asarray(truth.backbone_mm, dtype=float))
                    nav.max_drift_mm = max(nav.max_drift_mm, d)
                    scalars["truth_drift_mm"] = d
                self._log(**scalars)
            elif nav.tip_error_arrival_mm is None:  # the arrival correction begins: the uncorrected arrival
                nav.tip_error_arrival_mm, nav.tcp_error_arrival_mm = nav.errors(truth, float(skill.arrival_feed_mm or feed_mm))
            nav.last_truth, nav.last_feed_mm = truth, feed_mm
        elif nav is not None and nav.tip_error_mm is None and skill.status == Status.SUCCESS:
            truth = truth if truth is not None else nav.last_truth
            if truth is None:
                return
            f = skill.arrival_feed_mm if skill.arrival_feed_mm is not None else (nav.last_feed_mm or feed_mm or 0.0)
            d = true_drift_mm(skill.path_mm, f, np.asarray(truth.backbone_mm, dtype=float)) if skill.path_mm is not None else 0.0
            nav.max_drift_mm = max(nav.max_drift_mm, d)
            nav.tip_error_mm, nav.tcp_error_mm = nav.errors(truth, f)
            if nav.tip_error_arrival_mm is None:
                nav.tip_error_arrival_mm, nav.tcp_error_arrival_mm = nav.tip_error_mm, nav.tcp_error_mm
            self._log(truth_tip_error_at_target_mm=nav.tip_error_mm, truth_max_drift_mm=nav.max_drift_mm)

    def _observe_blend(self, skill: Blend) -> None:
        res = _bb("blend_result")
        defect = _bb(str(skill.params.get("defect_key", "defect")))
        if not res or not isinstance(defect, dict) or not defect.get("blade"):
            return
        blade = str(defect["blade"])
        if self.profile_query is None or self.world is None:
            return
        try:
            prof = self.profile_query(blade)
        except LinkError as exc:
            self.notes.append(f"no true profile of {blade}: {exc}")
            return
        try:
            self.blend = blend_truth(self.world, blade, res, prof)
        except (KeyError, ValueError) as exc:
            self.notes.append(f"the true profile of {blade} could not be compared with the plan: {exc}")
            return
        self._log(truth_blend_error_mm=float(self.blend["error_mm"]))

    def _log(self, **scalars: float) -> None:
        if self.log_metrics is not None and scalars:
            self.log_metrics(**scalars)

    # ------------------------------------------------------------------ the run's results
    def results(self) -> dict[str, Report]:
        """The truth entries for the run's results (empty without truth)."""
        out: dict[str, Report] = {}
        if self._last_nav is not None and self.frames:
            out["truth_navigation"] = self._last_nav.as_report()
        if self.blend is not None:
            out["truth_blend"] = self.blend
        return out


def _bb(key: str) -> Any:
    """A blackboard entry as the skills left it (the executive reads, never writes, here)."""
    return py_trees.blackboard.Blackboard.storage.get("/" + key.lstrip("/"))


def blend_truth(world: World, blade: str, blend_result: dict[str, Any], profile: P.BladeProfile) -> Report:
    """The blend's true profile (a ``BladeProfile`` of ``blade``) against its plan (``blend_result``).

    The plan is centred at its span position on the true leading edge: ``error_mm`` is the
    largest |true - planned| depth over the blend's length, ``mean_error_mm`` the mean, and
    ``depth_mm`` the true depth at the plan's centre.
    """
    plan = plan_from_record(blend_result)
    span = world.row(blade.split("/")[0]).span_mm
    u = np.asarray(profile.w_mm, dtype=float) - plan.span_position * span
    d = np.asarray(profile.depth_mm, dtype=float)
    sel = np.abs(u) <= 0.5 * plan.length_mm
    if not sel.any():
        raise ValueError(f"the profile's stations ({u.min():.1f}..{u.max():.1f} mm from the blend's centre) miss the blend")
    err = np.abs(d[sel] - bp.arc_depth_mm(plan, u[sel]))
    return Report(
        {
            "error_mm": float(err.max()),
            "mean_error_mm": float(err.mean()),
            "depth_mm": float(np.interp(0.0, u, d)),
            "planned_depth_mm": plan.depth_mm,
            "blade": blade,
            "source": "simulator truth",
        }
    )


def _mm(fields: dict[str, Any], key: str) -> str:
    v = fields.get(key)
    return "n/a" if not isinstance(v, int | float) else f"{float(v):.3f} mm"


def truth_result_lines(truth: dict[str, Report]) -> list[ResultLine]:
    """The truth entries (:meth:`TruthReport.results`) as lines of the run's results, in words,
    labelled as the simulator's truth (``onwing run`` lists them after the skills' own)."""
    out: list[ResultLine] = []
    nav = truth.get("truth_navigation")
    if nav is not None:
        f = {k: v for k, v in dict(nav).items()}
        text = (
            f"simulator truth: max drift {_mm(f, 'max_drift_mm')}, tip {_mm(f, 'tip_error_mm')} from its target at the end "
            f"({_mm(f, 'tip_error_arrival_mm')} on arrival), TCP {_mm(f, 'tcp_error_mm')} from where the model put it"
        )
        out.append(ResultLine("truth_navigation", "true nav", text, "", "simulator", f))
    blend = truth.get("truth_blend")
    if blend is not None:
        f = {k: v for k, v in dict(blend).items()}
        text = (
            f"simulator truth: the true edge {_mm(f, 'error_mm')} from the plan at worst ({_mm(f, 'mean_error_mm')} on average), "
            f"{_mm(f, 'depth_mm')} deep at the centre (plan {_mm(f, 'planned_depth_mm')})"
        )
        out.append(ResultLine("truth_blend", "true blend", text, "", "simulator", f))
    return out
