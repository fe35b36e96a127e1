"""The path planner: world + arm + target -> a centreline the arm can follow, and a report.

Pipeline (one function per stage; each step's reason is kept for the report when it fails):

1. **Goals** (:func:`_goals_from_target`). The target becomes candidate final poses
   (:func:`goal_candidates`): the nominal view first, then tilted ones. A pose is kept when
   the end-effector, the tip and a straight approach behind it are clear by the tip's radius
   plus the margin. None kept: the target is inside material, behind the annulus wall, or has
   no room for the tip. For ``for=blend`` the goals are stand-offs from which the bent tip
   stage reaches the whole blend (:mod:`skills.planning.reach`). Each is a :class:`Goal`.
2. **Reach** (:func:`_goals_within_reach`). The straight line from the exit bounds the path's
   length from below; a target farther than the arm is long is unreachable.
3. **Search** (:func:`_search_way_in`, :mod:`skills.planning.search`, OMPL) for a polyline
   from a straight lead-out along +x to any approach start, every point clear by the radius
   of the part of the arm that will pass there plus the margin (and a small allowance for
   smoothing). If none is found, the search is repeated for the thin tip alone to tell "no
   gap wide enough for the body" from "no way in at all" (:func:`_diagnose_no_path`).
4. **Rounding and smoothing** (:func:`_round_and_check`): corners become arcs the passing
   sections can hold (:mod:`skills.planning.fillet`); a corner that cannot be rounded within
   its legs is a bend too tight for that section, and a rounded corner that cuts too close
   to a surface is tightened and checked again. Then the curvature is made to vary gently
   where the long base sections pass (:mod:`skills.planning.smooth`, CasADi/IPOPT), staying
   inside the room the path has, and checked against each passing section's limit. A blend's
   tool arc is appended and its reach checked (:func:`_end_with_tool_arc`).
5. **Body clearance** (:func:`_check_insertion`): the whole tapered body's clearance at every
   step of an ideal follow-the-leader insertion; the report (:func:`_plan_report`).
6. **Tip-following** (if asked, :func:`_tip_follow_check`) with
   :class:`skills.solvers.tip_follower.TipFollower`: drift and the clearance of the arm's
   actual body at every step. A path refused there is replanned with a fresh search
   (:func:`_replan_after_tip_following`); :func:`_search_and_check` runs stages 3-6 until a
   path passes or the attempts or the time budget run out.

Pure: no I/O. :func:`path_file_text` renders the result as a ``points_mm`` path file.
"""

from __future__ import annotations

import bisect
import dataclasses
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from skills.models.arm import Arm
from skills.planning.curves import arc_lengths, curvature, resample
from skills.planning.field import LipschitzCache, WorldDistance
from skills.planning.fillet import Corner, fillet_path
from skills.planning.profile import ArmProfile
from skills.planning.reach import BlendEnvelope, ReachResult, blend_envelope, blend_reach
from skills.planning.search import SearchProblem, SearchResult, search
from skills.planning.targets import BladeTarget, GoalCandidate, Target, _perp_basis, goal_candidates
from skills.world.model import World

if TYPE_CHECKING:
    from skills.solvers.tip_follower import FollowStep

__all__ = ["Goal", "PlanOptions", "PlanReport", "PlanResult", "plan_path", "path_file_text", "insertion_clearance", "FAILURES"]

#: failure kinds in :attr:`PlanReport.failure`
FAILURES = (
    "target_inside_material",
    "target_outside_gas_path",
    "target_blocked",
    "target_unreachable",
    "no_gap",
    "bend_too_tight",
    "body_clearance",
    "drift",
    "machining_reach",
)


@dataclass(frozen=True)
class PlanOptions:
    """Settings of one planning run (defaults suit the shipped arm and mock-up).

    Attributes:
        margin_mm: clearance required beyond the arm's radius at each section.
        search_extra_mm: extra room asked of the search, spent by rounding and smoothing.
        approach_mm: straight approach of the tip to its goal.
        lead_out_mm: straight lead-out from the guide exit along +x.
        planner: OMPL planner (see :data:`skills.planning.search.PLANNERS`).
        search_time_s: time budget of one search.
        bend_use: fraction of each section's bend limit a path may use.
        preferred_radius_mm: largest corner radius.
        step_mm: spacing of the output points.
        smooth: run the CasADi smoothing step.
        follow: run tip-following on the result (drift and actual-body clearance).
        follow_step_mm: tip-following step.
        drift_limit_mm: largest acceptable tip-following drift.
        max_goals: how many goal poses the search may aim for at once.
        attempts: searches tried (each a fresh random tree) before giving up.
        time_budget_s: no new search starts when it would likely end after this much planning
            CPU time of the planning thread (tip-following not counted).
        tool_bend_deg: for a ``for=blend`` target, the turn of the arc the path ends with (the
            tip stage must be bent to move its TCP along its own axis, see
            :mod:`skills.planning.reach`).
        tool_arc_mm: length of that arc (it ends at the tip disk).
        machining_checks: most stand-offs whose blend reach is checked before the search.
        machining_goals: the search aims for at most this many of the stand-offs that pass.
    """

    margin_mm: float = 2.0
    search_extra_mm: float = 1.0
    approach_mm: float = 30.0
    lead_out_mm: float = 60.0
    planner: str = "rrtconnect"
    search_time_s: float = 3.0
    bend_use: float = 0.9
    preferred_radius_mm: float = 600.0
    step_mm: float = 2.0
    smooth: bool = True
    follow: bool = True
    follow_step_mm: float = 2.0
    drift_limit_mm: float = 5.0
    max_goals: int = 8
    attempts: int = 6
    time_budget_s: float = 9.0
    tool_bend_deg: float = 35.0
    tool_arc_mm: float = 110.0
    machining_checks: int = 12
    machining_goals: int = 4


@dataclass
class PlanReport:
    """What the planner found, in an operator's terms.

    Attributes:
        ok: a path was found and passed every check.
        failure: one of :data:`FAILURES`, or "" when ok.
        reason: one sentence saying why it failed (or "").
        target: the target as the operator gave it.
        length_mm: path length from the exit to the tip disk.
        min_clearance_mm: smallest clearance of the tapered body beyond its radius over the
            ideal follow-the-leader insertion.
        min_clearance_at: where that is: section and surface.
        follow_min_clearance_mm: the same for the arm's actual body under tip-following (None
            when not run).
        max_drift_mm: largest tip-following drift (None when not run).
        max_tip_error_mm: largest tip-following tip error (None when not run).
        max_curvature_ratio: largest path curvature over the passing section's limit (<= 1).
        view_tilt_deg: tilt of the chosen view from the nominal one.
        goals_tried: goal poses kept for the search; goals_rejected: rejected ones.
        corners: number of rounded corners.
        planner: OMPL planner used; states_checked: validity checks it made.
        plan_s: time to plan (goals, search, rounding, smoothing, checks), without
            tip-following, s (wall clock: on a shared machine mostly the others' load).
        plan_cpu_s: the same in CPU time of the planning thread, s (the steadier figure).
        follow_s: time spent tip-following (over every attempt), s.
        blend_error_mm: for a ``for=blend`` target, the largest distance by which the tool
            stage's model misses the blend's cutter path from the stand-off (None otherwise).
        blend_margin_mm_rad: the reach margin there (smallest singular value of the tool
            stage's TCP Jacobian along the cut, mm/rad).
        tool_bend_deg: the tool stage's bend at the stand-off.
        plans_refused: other paths found and refused under tip-following (the actual body
            too close, or the drift over the limit), each followed by a fresh search.
    """

    ok: bool
    failure: str
    reason: str
    target: str
    length_mm: float = float("nan")
    min_clearance_mm: float = float("nan")
    min_clearance_at: str = ""
    follow_min_clearance_mm: float | None = None
    max_drift_mm: float | None = None
    max_tip_error_mm: float | None = None
    max_curvature_ratio: float = float("nan")
    view_tilt_deg: float = 0.0
    goals_tried: int = 0
    goals_rejected: int = 0
    corners: int = 0
    planner: str = ""
    states_checked: int = 0
    plan_s: float = 0.0
    plan_cpu_s: float = 0.0
    follow_s: float = 0.0
    blend_error_mm: float | None = None
    blend_margin_mm_rad: float | None = None
    tool_bend_deg: float | None = None
    plans_refused: int = 0

    def as_dict(self) -> dict[str, Any]:
        """A JSON-ready dict."""
        out: dict[str, Any] = {}
        for k, v in self.__dict__.items():
            if isinstance(v, float) and not math.isfinite(v):
                out[k] = None
            else:
                out[k] = v
        return out

    def summary(self) -> str:
        """A few lines for the terminal."""
        if not self.ok and not math.isfinite(self.length_mm):
            return f"no path to {self.target}: {self.reason}"
        lines = [
            f"{'path' if self.ok else 'REJECTED path'} to {self.target}",
            f"  length {self.length_mm:.1f} mm, {self.corners} bends, curvature at most {100 * self.max_curvature_ratio:.0f} % of the passing section's limit",
            f"  body clearance beyond radius: min {self.min_clearance_mm:.2f} mm ({self.min_clearance_at})",
        ]
        if self.max_drift_mm is not None:
            lines.append(
                f"  tip-following: max drift {self.max_drift_mm:.2f} mm, max tip error {self.max_tip_error_mm:.3f} mm, "
                f"actual body clearance min {self.follow_min_clearance_mm:.2f} mm"
            )
        if self.plans_refused:
            lines.append(f"  {self.plans_refused} earlier path(s) refused under tip-following, each replanned")
        if self.blend_error_mm is not None:
            lines.append(
                f"  blend from the stand-off: tool stage bent {self.tool_bend_deg:.0f} deg, cutter path missed by at most "
                f"{self.blend_error_mm:.3f} mm (model), reach margin {self.blend_margin_mm_rad:.1f} mm/rad"
            )
        lines.append(
            f"  planned in {self.plan_s:.2f} s, {self.plan_cpu_s:.2f} s CPU ({self.planner}, {self.states_checked} states checked), tip-following {self.follow_s:.2f} s"
        )
        if not self.ok:
            lines.append(f"  rejected: {self.reason}")
        return "\n".join(lines)


@dataclass
class PlanResult:
    """The planned path (empty when none) and its report.

    Attributes:
        report: :class:`PlanReport`.
        points_mm: (N, 3) centreline from the exit (origin) to the tip disk, base frame.
        tcp_mm, heading: the final TCP position and tool heading (base frame).
        clearance_mm: (N,) clearance beyond the passing radius at each point.
        rejected_mm: (R, 3) sampled points the search found too close to a surface.
        rejected_goals: goal poses rejected, with the reason.
        follow_steps: tip-following steps (when run).
    """

    report: PlanReport
    points_mm: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    tcp_mm: np.ndarray | None = None
    heading: np.ndarray | None = None
    clearance_mm: np.ndarray = field(default_factory=lambda: np.zeros(0))
    rejected_mm: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    rejected_goals: list[tuple[GoalCandidate, str]] = field(default_factory=list)
    follow_steps: list[FollowStep] | None = None
    _follow_cpu_s: float = field(default=0.0, repr=False)


# ----------------------------------------------------------------------------- helpers


def _segment(a: np.ndarray, b: np.ndarray, step: float = 1.0) -> np.ndarray:
    n = max(2, int(math.ceil(np.linalg.norm(b - a) / step)) + 1)
    return a + np.linspace(0.0, 1.0, n)[:, None] * (b - a)


def insertion_clearance(
    dist: WorldDistance, profile: ArmProfile, points_mm: np.ndarray, heading_end: np.ndarray, feeds_mm: np.ndarray
) -> tuple[float, str, float]:
    """Clearance of the whole tapered body during an ideal follow-the-leader insertion.

    At feed f the arm's centreline is the path from the exit to arc length f, the part at path
    arc u being the arm's arc u + L - f (its radius); the end-effector continues straight with
    the tip's radius. Checked with the world's :class:`~skills.world.clearance.Clearance`
    (which also tests segment midpoints near a surface). Returns (smallest clearance beyond
    the radius, "section k / surface", feed at which it occurs).
    """
    arm = profile.arm
    P = np.asarray(points_mm, dtype=float)
    s = arc_lengths(P)
    L = profile.length_mm
    ee = arm.end_effector.length_mm
    best = (math.inf, "", 0.0)
    for f in feeds_mm:
        f = float(min(f, s[-1]))
        u = np.append(np.arange(0.0, f, 2.0), f)
        pts = np.stack([np.interp(u, s, P[:, i]) for i in range(3)], axis=1)
        arc = u + L - f
        sec = profile.section_at(arc)
        rad = arm.section_outer_radii_mm[sec]
        if len(pts) >= 2:
            h = pts[-1] - pts[-2]
            h = h / max(np.linalg.norm(h), 1e-12)
        else:
            h = np.asarray(heading_end, dtype=float)
        if f >= s[-1] - 1e-9:
            h = np.asarray(heading_end, dtype=float)
        tail = pts[-1] + np.outer(np.arange(2.0, ee + 1e-9, 2.0), h)
        allp = np.vstack([pts, tail])
        allr = np.concatenate([rad, np.full(len(tail), arm.section_outer_radii_mm[-1])])
        alls = np.concatenate([sec, np.full(len(tail), arm.n_sections - 1)])
        res = dist.clearance.check(allp, allr, alls)
        k = int(np.argmin(res.min_distance_mm))
        if res.min_distance_mm[k] < best[0]:
            best = (float(res.min_distance_mm[k]), f"section {k + 1} / {res.nearest_surface[k]}", f)
    return best


@dataclass(frozen=True, eq=False)
class Goal:
    """One pose the search may aim for, and what the path does after it.

    Attributes:
        aim: the pose whose approach the search aims for: the final pose, or for a blend the
            pose at the start of the arc that bends the tip stage.
        tip_mm: the tip disk at ``aim``, base frame.
        approach_start_mm: where the straight approach to ``tip_mm`` starts (the search's goal).
        tool_arc_mm: (K, 3) the arc the path ends with after ``tip_mm`` (a blend's bent tip
            stage, ending at the final tip disk), or None.
        final: the pose the arm ends in (``aim`` itself without a tool arc).
    """

    aim: GoalCandidate
    tip_mm: np.ndarray
    approach_start_mm: np.ndarray
    tool_arc_mm: np.ndarray | None
    final: GoalCandidate

    @property
    def tool_arc_length_mm(self) -> float:
        """Length of the tool arc (0 without one)."""
        return 0.0 if self.tool_arc_mm is None else float(arc_lengths(self.tool_arc_mm)[-1])

    @property
    def after_approach_start_mm(self) -> float:
        """Path length from the approach start to the path's end: the approach and the tool arc."""
        return float(np.linalg.norm(self.tip_mm - self.approach_start_mm)) + self.tool_arc_length_mm

    @property
    def straight_reach_mm(self) -> float:
        """The shortest conceivable path: straight from the exit to the approach start, then on."""
        a, t = self.approach_start_mm, self.tip_mm
        return float(np.linalg.norm(a) + np.linalg.norm(t - a)) + self.tool_arc_length_mm


@dataclass(frozen=True, eq=False)
class _PoseCheck:
    """Whether a final pose leaves room for the tip (:func:`_check_final_pose`).

    Attributes:
        ok: the end-effector, the tip and an approach behind it are clear.
        failure, reason: why not (a kind of :data:`FAILURES`, a sentence), "" when ok.
        tip_mm, approach_start_mm: the tip disk and the start of the approach, base frame.
        room_mm: room beyond the tip's radius and the margin along the approach (when ok).
    """

    ok: bool
    failure: str
    reason: str
    tip_mm: np.ndarray
    approach_start_mm: np.ndarray
    room_mm: float = 0.0


@dataclass(frozen=True)
class _Refusal:
    """Why a stage refused a path: a kind of :data:`FAILURES` (or "search": nothing found) and a sentence."""

    failure: str
    reason: str


@dataclass(frozen=True, eq=False)
class _Path:
    """A rounded, smoothed centreline that passed the curvature and clearance checks.

    Attributes:
        points_mm: (N, 3) from the exit to the tip disk, base frame.
        clearance_mm: (N,) clearance beyond the passing radius and the margin at each point.
        corners: rounded corners.
        curvature_ratio: largest curvature over the passing section's limit.
    """

    points_mm: np.ndarray
    clearance_mm: np.ndarray
    corners: int
    curvature_ratio: float


@dataclass
class _Run:
    """What the stages of one planning run share."""

    world: World
    arm: Arm
    target: Target
    opt: PlanOptions
    dist: WorldDistance
    profile: ArmProfile
    t0: float
    rejected_goals: list[tuple[GoalCandidate, str]] = field(default_factory=list)
    envelope: BlendEnvelope | None = None  # for a ``for=blend`` target: the blend the stand-off must reach

    def refused(
        self, failure: str, reason: str, *, with_rejected_goals: bool = False, goals_tried: int = 0, goals_rejected: int = 0
    ) -> PlanResult:
        """A result without a path, timed from the start of the run."""
        report = PlanReport(
            False,
            failure,
            reason,
            self.target.describe(),
            goals_tried=goals_tried,
            goals_rejected=goals_rejected,
            plan_s=time.perf_counter() - self.t0,
        )
        return PlanResult(report, rejected_goals=self.rejected_goals if with_rejected_goals else [])


@dataclass
class _Attempts:
    """The state of the search-and-check loop over its attempts."""

    states: int = 0  # validity checks of every search
    rejected_mm: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    boost_mm: float = 0.0  # more room asked after the body came too close
    follow_s: float = 0.0  # wall time tip-following, over every attempt
    follow_cpu_s: float = 0.0
    longest_attempt_cpu_s: float = 0.0  # search, rounding, smoothing, checks
    search_failures: int = 0
    last_problem: SearchProblem | None = None
    last_fail: _Refusal = _Refusal("no_gap", "")
    refused: int = 0  # paths refused under tip-following, each followed by a fresh search
    least_drift: PlanResult | None = None  # the refused path with the least drift, if the attempts run out


# ----------------------------------------------------------------------------- the planner


def plan_path(
    world: World, arm: Arm, target: Target, options: PlanOptions | None = None, distance: WorldDistance | None = None
) -> PlanResult:
    """Plan a path from the guide exit to ``target`` through ``world``.

    Args:
        world: :class:`skills.world.World`.
        arm: the robot.
        target: :class:`~skills.planning.targets.BladeTarget` or ``PoseTarget``.
        options: :class:`PlanOptions`.
        distance: a prebuilt :class:`WorldDistance` (saves its setup when planning many targets).

    Returns:
        :class:`PlanResult`; ``result.report.ok`` says whether the path passed every check, and
        ``report.failure``/``report.reason`` why not.

    Raises:
        skills.planning.targets.TargetError: the target names something the world does not have.
    """
    c0 = time.thread_time()
    res = _plan(world, arm, target, options, distance)
    res.report.plan_cpu_s = time.thread_time() - c0 - res._follow_cpu_s
    return res


def _plan(world: World, arm: Arm, target: Target, options: PlanOptions | None, distance: WorldDistance | None) -> PlanResult:
    """:func:`plan_path`'s stages: goals from the target, reach, then search and check until a path passes."""
    opt = options or PlanOptions()
    t0 = time.perf_counter()
    run = _Run(world, arm, target, opt, distance or WorldDistance(world, arm), ArmProfile(arm, opt.bend_use), t0)
    goals = _goals_from_target(run)
    if isinstance(goals, PlanResult):
        return goals
    goals = _goals_within_reach(run, goals)
    if isinstance(goals, PlanResult):
        return goals
    return _search_and_check(run, goals)


# ----------------------------------------------------------------------------- 1. goals


def _check_final_pose(dist: WorldDistance, cand: GoalCandidate, arm: Arm, opt: PlanOptions) -> _PoseCheck:
    """Is the final pose feasible: the TCP outside material, the end-effector, the tip and an
    approach behind it clear by the tip's radius plus the margin?

    The approach is the longest of ``approach_mm``, half and a quarter of it that is clear.
    """
    ee = arm.end_effector.length_mm
    tip = cand.tcp_mm - ee * cand.heading
    need = float(arm.section_outer_radii_mm[-1]) + opt.margin_mm
    d_tcp, name_tcp = dist.nearest(cand.tcp_mm[None])
    if d_tcp[0] < 0:
        pre = tip - opt.approach_mm * cand.heading
        if name_tcp[0].startswith("annulus"):
            why = f"the target is behind the annulus wall ({name_tcp[0]}, {-d_tcp[0]:.1f} mm beyond it)"
            return _PoseCheck(False, "target_outside_gas_path", why, tip, pre)
        return _PoseCheck(False, "target_inside_material", f"the target is inside {name_tcp[0]} ({-d_tcp[0]:.1f} mm deep)", tip, pre)
    why = ""
    for app in (opt.approach_mm, 0.5 * opt.approach_mm, 0.25 * opt.approach_mm):
        pre = tip - app * cand.heading
        pts = np.vstack([_segment(pre, tip), _segment(tip, cand.tcp_mm)])
        d, names = dist.nearest(pts)
        j = int(np.argmin(d))
        if d[j] >= need:
            return _PoseCheck(True, "", "", tip, pre, room_mm=float(d[j] - need))
        if not why:
            why = f"no room for the tip at the target: {names[j]} is {max(d[j], 0.0):.1f} mm from the tip's centreline, which needs {need:.1f} mm"
    return _PoseCheck(False, "target_blocked", why, tip, pre)


def _feasible_final_poses(run: _Run) -> list[Goal] | PlanResult:
    """The target's candidate final poses (:func:`goal_candidates`) that leave the tip room.

    Poses with room to spare for tip-following's small deviations come first, then small
    tilts. None kept: refused (the target is inside material, behind the annulus wall, or has
    no room for the tip).
    """
    opt, L = run.opt, run.arm.total_length_mm
    cands = goal_candidates(run.world, run.target)
    kept: list[Goal] = []
    rooms: list[float] = []
    first_fail: _Refusal | None = None
    n_good = 0  # kept poses with room to spare and within the arm's reach
    for c in cands:
        if n_good >= opt.max_goals:
            break  # poses come by increasing tilt: the rest would sort after these
        chk = _check_final_pose(run.dist, c, run.arm, opt)
        if not chk.ok:
            run.rejected_goals.append((c, chk.reason))
            if first_fail is None:
                first_fail = _Refusal(chk.failure, chk.reason)
            continue
        tip, pre = chk.tip_mm, chk.approach_start_mm
        kept.append(Goal(c, tip, pre, None, c))
        rooms.append(chk.room_mm)
        if chk.room_mm >= 1.0 and np.linalg.norm(pre) + np.linalg.norm(tip - pre) <= L:
            n_good += 1
    if not kept:
        fail = first_fail or _Refusal("target_blocked", "no feasible final pose")
        why = fail.reason
        if fail.failure == "target_blocked" and len(cands) > 1:
            why += f" (tried {len(cands)} view directions within the cone)"
        return run.refused(fail.failure, why, with_rejected_goals=True, goals_rejected=len(run.rejected_goals))
    order = sorted(range(len(kept)), key=lambda i: (rooms[i] < 1.0, kept[i].aim.tilt_deg))
    return [kept[i] for i in order]


def _goals_from_target(run: _Run) -> list[Goal] | PlanResult:
    """Stage 1: the goals the search aims for: the feasible final poses, or for a ``for=blend``
    target the stand-offs from which the bent tip stage reaches the whole blend
    (:mod:`skills.planning.reach`), best reach margin first."""
    kept = _feasible_final_poses(run)
    target = run.target
    if isinstance(kept, PlanResult) or not (isinstance(target, BladeTarget) and target.purpose == "blend"):
        return kept
    run.envelope = _blend_envelope(run.world, run.arm, target)
    goals, why = _machining_goals(run.dist, run.arm, run.opt, kept, run.envelope, run.rejected_goals)
    if not goals:
        return run.refused("machining_reach", why, with_rejected_goals=True, goals_tried=len(kept))
    return goals


def _blend_envelope(world: World, arm: Arm, target: BladeTarget) -> BlendEnvelope:
    """The blend the stand-off must allow for: the operator's size, else the world's defect with a margin."""
    defects = world.defects_on(target.blade)
    span = target.span_position if target.span_position is not None else float(defects[0].span_position)
    T = np.asarray(world.edge_frame(target.blade, float(span), base=True), dtype=float)
    depth, length = 1.0, 3.0
    if defects:  # a little deeper and longer than expected: the measured one may differ
        depth, length = float(defects[0].depth_mm) + 0.2, float(defects[0].width_mm) + 0.5
    depth = target.blend_depth_mm or depth
    length = target.blend_length_mm or length
    return blend_envelope(T, depth, length, cutter_diameter_mm=float(arm.end_effector.cutter_diameter_mm))


def _machining_goals(
    dist: WorldDistance,
    arm: Arm,
    opt: PlanOptions,
    kept: list[Goal],
    envelope: BlendEnvelope,
    rejected: list[tuple[GoalCandidate, str]],
) -> tuple[list[Goal], str]:
    """Stand-offs from which the tip stage reaches the whole blend, best reach margin first.

    For each feasible view (in the planner's order) and each of 8 bending planes, the path is
    to end with an arc of ``tool_bend_deg`` over ``tool_arc_mm`` into the stand-off, so the tip
    stage is bent there; the search then aims for the arc's start. A stand-off is kept when
    the arc and the end-effector are clear by the tip's radius plus the margin and the tip
    stage, lying on an ideal path that ends so, tracks the blend's cutter path within the
    blend's tolerance (:func:`skills.planning.reach.blend_reach`). Of those, the ones whose arc
    starts heading the way the path comes in (from the guide exit) come first (10 deg bins),
    then the best reach margin.

    Returns:
        (goals, reason when there are none).
    """
    ee = arm.end_effector.length_mm
    need = float(arm.section_outer_radii_mm[-1]) + opt.margin_mm
    theta = math.radians(opt.tool_bend_deg)
    R = opt.tool_arc_mm / theta
    phi = np.linspace(theta, 0.0, max(3, int(math.ceil(opt.tool_arc_mm / 2.0)) + 1))
    scored: list[tuple[tuple[int, float], Goal]] = []
    checks = 0
    best_fail = (math.inf, "no stand-off leaves room for the bent tip stage the blend needs")
    for g in kept:
        c, tip = g.aim, g.tip_mm
        h = c.heading
        a, b = _perp_basis(h)
        for j in range(8):
            if checks >= opt.machining_checks or len(scored) >= opt.machining_goals:
                break
            az = 2 * math.pi * j / 8
            nv = math.cos(az) * a + math.sin(az) * b
            arc = tip - R * np.sin(phi)[:, None] * h + R * (1 - np.cos(phi))[:, None] * nv
            h0 = math.cos(theta) * h - math.sin(theta) * nv
            d, names = dist.nearest(np.vstack([arc, _segment(tip, c.tcp_mm)]))
            virt = GoalCandidate(arc[0] + ee * h0, h0, c.tilt_deg)
            if d.min() < need:
                rejected.append((c, f"no room for the bent tip stage: {names[int(np.argmin(d))]}"))
                continue
            chk = _check_final_pose(dist, virt, arm, opt)
            if not chk.ok:
                rejected.append((c, "no room for the approach to the bent tip stage"))
                continue
            ideal = np.vstack([_segment(arc[0] - 200.0 * h0, arc[0], 2.0)[:-1], arc])
            checks += 1
            rr = blend_reach(arm, ideal, h, envelope, step_mm=0.1)  # a screen: the final path is checked at the blend's spacing
            if not rr.ok:
                rejected.append((c, rr.reason))
                if rr.max_error_mm < best_fail[0]:
                    best_fail = (rr.max_error_mm, rr.reason)
                continue
            # the way in arrives roughly from the guide exit: an arc whose start heads along it
            # leaves the search's last corner small and behind the tip stage (a corner right
            # behind the arc bends the tip stage into an S, whose tip-followed heading strays)
            come = chk.approach_start_mm - np.array([opt.lead_out_mm, 0.0, 0.0])
            turn = math.degrees(math.acos(max(-1.0, min(1.0, float(come @ h0) / max(float(np.linalg.norm(come)), 1e-9)))))
            scored.append(((round(turn / 10.0), -rr.min_sigma_mm_rad), Goal(virt, chk.tip_mm, chk.approach_start_mm, arc, c)))
    scored.sort(key=lambda t: t[0])
    return [g for _s, g in scored], best_fail[1]


# ----------------------------------------------------------------------------- 2. reach


def _goals_within_reach(run: _Run, goals: list[Goal]) -> list[Goal] | PlanResult:
    """Stage 2: the goals the arm is long enough for (at most ``max_goals``): the straight line
    from the exit is the shortest conceivable path; none: the target is unreachable."""
    L = run.arm.total_length_mm
    reach = [g.straight_reach_mm for g in goals]
    if min(reach) > L:
        why = f"the target is out of reach: the tip would need at least {min(reach):.0f} mm of arm (straight line from the exit), the arm is {L:.0f} mm"
        return run.refused("target_unreachable", why, goals_tried=len(goals))
    return [g for g, r in zip(goals, reach, strict=True) if r <= L][: run.opt.max_goals]


# ----------------------------------------------------------------------------- 3. search


Validity = Callable[[float, float, float], bool]


class _SearchSpace:
    """The search's goals, bounds and validity tests (one centreline point at a time: the
    search's inner loop, in plain floats)."""

    def __init__(self, run: _Run, goals: list[Goal]) -> None:
        arm, opt = run.arm, run.opt
        self.margin_mm = opt.margin_mm
        self.goals = goals
        self.approach_starts_mm = np.array([g.approach_start_mm for g in goals])
        allp = np.vstack([np.zeros((1, 3)), self.approach_starts_mm])
        self.low_mm = allp.min(axis=0) - 200.0
        self.high_mm = allp.max(axis=0) + 200.0
        self.low_mm[0] = max(self.low_mm[0], -20.0)
        self._clear = LipschitzCache(run.dist.distance, cell_mm=3.0).clear
        self._r_tip = float(arm.section_outer_radii_mm[-1])
        self._L = arm.total_length_mm
        self._starts = [float(v) for v in arm.section_starts_mm]
        self._radii = [float(v) for v in arm.section_outer_radii_mm]
        self._goal_pts = [(float(p[0]), float(p[1]), float(p[2])) for p in self.approach_starts_mm]
        self._goal_app = [g.after_approach_start_mm for g in goals]
        # path arc from the goal the tip stage covers, and a bit
        self._tip_zone = self._L - float(arm.section_starts_mm[-3]) + 2.0 * arm.end_effector.length_mm
        self._reach_len = 1.0 * self._L  # longest way in worth searching (from the exit, through a point, to a goal)

    def valid_for_tip(self) -> Validity:
        """Clear for the thin tip alone (tells "no gap for the body" from "no way in")."""
        clear, need_thin = self._clear, self._r_tip + self.margin_mm

        def valid_thin(x: float, y: float, z: float) -> bool:
            return clear(x, y, z, need_thin)

        return valid_thin

    def valid_for_body(self, extra_mm: float) -> Validity:
        """Clear by the radius of the part of the arm that will pass the point, the margin and ``extra_mm``."""
        clear, dist3, bis = self._clear, math.dist, bisect.bisect_right
        goal_pts, goal_app, starts, radii = self._goal_pts, self._goal_app, self._starts, self._radii
        n_sec, L, tip_zone, reach_len = len(starts), self._L, self._tip_zone, self._reach_len
        add = self.margin_mm + extra_mm

        def valid(x: float, y: float, z: float) -> bool:
            p = (x, y, z)
            ds = [dist3(p, g) for g in goal_pts]
            # a way through p is at least this long: no use looking where the arm cannot reach
            # (the informed set; 1 % allowance, as rounding the corners shortens the path)
            if math.hypot(x, y, z) + min([d + a for d, a in zip(ds, goal_app)]) > reach_len:
                return False
            rem = min([1.05 * d + a for d, a in zip(ds, goal_app)])
            # radius of the part of the arm at arm arc L - rem (profile.radius_at1, inlined: the inner loop)
            arc = min(max(L - rem, 0.0), L)
            k = max(0, min(bis(starts, arc) - 1, n_sec - 1))
            # where the tip sections will pass, the end-effector sticks out straight ahead of the
            # tip at each bend of the insertion: 1 mm more room there
            return clear(x, y, z, radii[k] + add + (1.0 if rem < tip_zone else 0.0))

        return valid


def _lead_out_mm(opt: PlanOptions, valid: Validity) -> float | None:
    """The longest of ``lead_out_mm``, 30 and 10 mm that is clear straight out of the exit (None: none)."""
    for lo in (opt.lead_out_mm, 30.0, 10.0):
        if all(valid(x, 0.0, 0.0) for x in np.arange(0.0, lo + 1e-9, 1.0)):
            return lo
    return None


def _search_way_in(run: _Run, space: _SearchSpace, att: _Attempts, valid: Validity, lead_mm: float) -> SearchResult:
    """Stage 3: one search (a fresh random tree) from the lead-out to any goal's approach start."""
    opt = run.opt
    prob = SearchProblem(
        np.array([lead_mm, 0.0, 0.0]),
        space.approach_starts_mm,
        valid,
        space.low_mm,
        space.high_mm,
        planner=opt.planner,
        time_s=opt.search_time_s,
    )
    att.last_problem = prob
    sr = search(prob)
    att.states += sr.states_checked
    att.rejected_mm = np.vstack([att.rejected_mm, sr.rejected_mm])
    return sr


def _diagnose_no_path(dist: WorldDistance, profile: ArmProfile, opt: PlanOptions, prob: SearchProblem, thin_valid: Validity) -> _Refusal:
    """Why the search failed: no gap for the body (a way exists for the tip alone) or none at all."""
    thin = SearchProblem(
        prob.start_mm, prob.goals_mm, thin_valid, prob.low_mm, prob.high_mm, planner="rrtconnect", time_s=min(2.0, opt.search_time_s)
    )
    sr = search(thin)
    arm = profile.arm
    if not sr.found:
        return _Refusal(
            "no_gap",
            f"no way in: no gap wide enough even for the {2 * arm.section_outer_radii_mm[-1]:.0f} mm tip with a {opt.margin_mm:g} mm margin",
        )
    V = np.vstack([np.zeros((1, 3)), sr.points_mm])
    pts = resample(V, 2.0)
    P = float(arc_lengths(pts)[-1]) + 0.5 * opt.approach_mm
    u = arc_lengths(pts)
    need = profile.required_distance(u, P, opt.margin_mm)
    d, names = dist.nearest(pts)
    j = int(np.argmin(d - need))
    sec = int(profile.section_on_path(u[j : j + 1], P)[0])
    return _Refusal(
        "no_gap",
        f"no gap wide enough for the body: section {sec + 1} ({2 * arm.section_outer_radii_mm[sec]:.0f} mm) would pass "
        f"{names[j]} with {d[j]:.1f} mm from its centreline where it needs {need[j]:.1f} mm (a way exists only for the tip)",
    )


# ----------------------------------------------------------------------------- 4. rounding and smoothing


def _rounded_path(run: _Run, goal: Goal, sr: SearchResult, valid: Validity) -> _Path | _Refusal:
    """Stage 4: the search's polyline to ``goal``'s tip, rounded, smoothed and checked."""
    V = np.vstack([np.zeros((1, 3)), sr.points_mm, goal.tip_mm[None]])
    prof = run.profile if goal.tool_arc_mm is None else dataclasses.replace(run.profile, tail_mm=goal.tool_arc_length_mm)
    return _round_and_check(run.dist, prof, run.opt, V, goal.aim.heading, valid)


def _drop_tight_corner(V: np.ndarray, scale: np.ndarray, bad: list[Corner], valid: Validity) -> tuple[np.ndarray, np.ndarray] | None:
    """A corner too tight between short legs: drop an inner vertex where the straight line
    between its neighbours is clear (a local shortcut the search did not take); None: none can be."""
    for c in bad:
        for i in (c.index, c.index - 1, c.index + 1):
            if 1 < i < len(V) - 2 and all(valid(*p) for p in _segment(V[i - 1], V[i + 1], 1.5)):
                return np.delete(V, i, axis=0), np.delete(scale, i)
    return None


def _smoothed(
    dist: WorldDistance, profile: ArmProfile, opt: PlanOptions, pts: np.ndarray, slack: np.ndarray, heading: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """The CasADi smoothing of a clear centreline: (points, arc lengths, slack), or None when
    it fails or leaves the room the path has."""
    from skills.planning.smooth import smooth_centreline

    sm = smooth_centreline(pts, slack, profile, heading)
    if sm is None:
        return None
    u2 = arc_lengths(sm)
    need2 = profile.required_distance(u2, float(u2[-1]), opt.margin_mm)
    slack2 = dist.distance(sm) - need2
    if slack2.min() >= 0.0 and u2[-1] + profile.tail_mm <= profile.length_mm:
        return sm, u2, slack2
    return None


def _round_and_check(
    dist: WorldDistance, profile: ArmProfile, opt: PlanOptions, V: np.ndarray, heading: np.ndarray, valid: Validity | None = None
) -> _Path | _Refusal:
    """Round the corners, smooth, and check clearance and curvature; tighten corners that cut too close."""
    scale = np.ones(len(V))
    arm = profile.arm
    for _attempt in range(10):
        fr = fillet_path(V, profile, preferred_radius_mm=opt.preferred_radius_mm, radius_scale=scale, step_mm=1.0)
        bad = [c for c in fr.corners if not c.ok]
        if bad and valid is not None:
            shortcut = _drop_tight_corner(V, scale, bad, valid)
            if shortcut is not None:
                V, scale = shortcut
                continue
        if bad:
            c = bad[0]
            return _Refusal(
                "bend_too_tight",
                f"bend too tight for section {c.section + 1}: a {math.degrees(c.angle_rad):.0f} deg turn at {c.path_arc_mm:.0f} mm along the path "
                f"needs a radius of at most {c.radius_mm:.0f} mm there, and a {arm.section_lengths_mm[c.section]:.0f} mm section bending at most "
                f"{math.degrees(arm.joint_limits_rad[c.section]):.0f} deg can hold {c.min_radius_mm:.0f} mm (at {100 * profile.bend_use:.0f} % of its limit)",
            )
        pts = resample(fr.points_mm, opt.step_mm)
        u = arc_lengths(pts)
        plen = float(u[-1])
        if plen + profile.tail_mm > profile.length_mm:
            return _Refusal("target_unreachable", f"the way found is {plen:.0f} mm long, longer than the {profile.length_mm:.0f} mm arm")
        need = profile.required_distance(u, plen, opt.margin_mm)
        d = dist.distance(pts)
        slack = d - need
        if slack.min() >= 0.0:
            if opt.smooth:
                sm = _smoothed(dist, profile, opt, pts, slack, heading)
                if sm is not None:
                    pts, u, slack = sm
                    plen = float(u[-1])
            k = curvature(pts)
            lim = profile.curvature_limit_on_path(u, plen)
            kratio = float(np.max(k[1:-1] / lim[1:-1])) if len(pts) > 2 else 0.0
            if kratio > 1.03:
                j = int(np.argmax(k[1:-1] / lim[1:-1])) + 1
                sec = int(profile.section_on_path(u[j : j + 1], plen)[0])
                return _Refusal(
                    "bend_too_tight", f"bend too tight for section {sec + 1} at {u[j]:.0f} mm along the path ({1 / k[j]:.0f} mm radius)"
                )
            n_corners = sum(1 for c in fr.corners if c.radius_mm > 0)
            return _Path(pts, slack, n_corners, kratio)
        # which corners cut too close: tighten them
        bad_u = u[slack < 0.0]
        hit = False
        for c in fr.corners:
            reach = c.radius_mm * math.tan(0.5 * c.angle_rad) + 5.0
            if np.any(np.abs(bad_u - c.path_arc_mm) <= reach):
                scale[c.index] *= 0.5
                hit = True
        if not hit:
            return _no_gap_at(dist, profile, pts, u, plen, d, need, slack, "")
    return _no_gap_at(dist, profile, pts, u, plen, d, need, slack, " to turn")


def _no_gap_at(
    dist: WorldDistance,
    profile: ArmProfile,
    pts: np.ndarray,
    u: np.ndarray,
    plen: float,
    d: np.ndarray,
    need: np.ndarray,
    slack: np.ndarray,
    doing: str,
) -> _Refusal:
    """The refusal of a rounded path that cuts too close where no corner can be tightened."""
    j = int(np.argmin(slack))
    names = dist.nearest(pts[j : j + 1])[1]
    sec = int(profile.section_on_path(u[j : j + 1], plen)[0])
    return _Refusal(
        "no_gap", f"no gap wide enough for section {sec + 1}{doing}: {names[0]} at {d[j]:.1f} mm where it needs {need[j]:.1f} mm"
    )


def _end_with_tool_arc(run: _Run, goal: Goal, path: _Path) -> tuple[_Path, ReachResult | None] | _Refusal:
    """For a blend's goal, the rounded path with the tool arc appended, checked for length,
    curvature and the tip stage's reach of the whole blend (:func:`blend_reach`); the path
    itself otherwise."""
    if goal.tool_arc_mm is None:
        return path, None
    opt, profile, L = run.opt, run.profile, run.arm.total_length_mm
    pts = resample(np.vstack([path.points_mm, goal.tool_arc_mm[1:]]), opt.step_mm)
    u = arc_lengths(pts)
    clear_pts = run.dist.distance(pts) - profile.required_distance(u, float(u[-1]), opt.margin_mm)
    k = curvature(pts)
    kratio = max(path.curvature_ratio, float(np.max(k[1:-1] / profile.curvature_limit_on_path(u, float(u[-1]))[1:-1])))
    if u[-1] > L:
        return _Refusal("target_unreachable", f"the way found is {u[-1]:.0f} mm long, longer than the {L:.0f} mm arm")
    if kratio > 1.03:
        return _Refusal(
            "bend_too_tight", f"the bend into the blend's stand-off asks {100 * kratio / 1.0:.0f} % of the passing section's planned limit"
        )
    assert run.envelope is not None  # set with the blend's goals
    reach_res = blend_reach(run.arm, pts, goal.final.heading, run.envelope)
    if not reach_res.ok:
        return _Refusal("machining_reach", reach_res.reason)
    return _Path(pts, clear_pts, path.corners, kratio), reach_res


# ----------------------------------------------------------------------------- 5. the body's clearance, the report


def _check_insertion(
    run: _Run, goal: Goal, path: _Path, reach_res: ReachResult | None, att: _Attempts, n_goals: int
) -> PlanResult | _Refusal:
    """Stage 5: the whole tapered body's clearance over an ideal follow-the-leader insertion
    (every 10 mm of feed); the result with its report when it keeps the margin."""
    opt, final = run.opt, goal.final
    length = float(arc_lengths(path.points_mm)[-1])
    feeds = np.append(np.arange(0.0, length, 10.0), length)
    cmin, cwhere, _cf = insertion_clearance(run.dist, run.profile, path.points_mm, final.heading, feeds)
    if cmin < opt.margin_mm - 1e-6:
        return _Refusal("body_clearance", f"the body comes within {cmin:.2f} mm of a surface during insertion ({cwhere})")
    report = _plan_report(run, goal, path, reach_res, att, n_goals, length, (cmin, cwhere))
    return PlanResult(report, path.points_mm, final.tcp_mm, final.heading, path.clearance_mm, att.rejected_mm, run.rejected_goals)


def _plan_report(
    run: _Run,
    goal: Goal,
    path: _Path,
    reach_res: ReachResult | None,
    att: _Attempts,
    n_goals: int,
    length_mm: float,
    clearance: tuple[float, str],
) -> PlanReport:
    """The report of a path that passed the checks so far (tip-following adds its figures)."""
    report = PlanReport(
        True,
        "",
        "",
        run.target.describe(),
        length_mm=length_mm,
        min_clearance_mm=clearance[0],
        min_clearance_at=clearance[1],
        max_curvature_ratio=path.curvature_ratio,
        view_tilt_deg=goal.final.tilt_deg,
        goals_tried=n_goals,
        goals_rejected=len(run.rejected_goals),
        corners=path.corners,
        planner=run.opt.planner,
        states_checked=att.states,
        plan_s=time.perf_counter() - run.t0 - att.follow_s,
    )
    if reach_res is not None:
        report.blend_error_mm = reach_res.max_error_mm
        report.blend_margin_mm_rad = reach_res.min_sigma_mm_rad
        report.tool_bend_deg = reach_res.tool_bend_deg
    return report


# ----------------------------------------------------------------------------- 6. tip-following, replanning


def _drift_of(result: PlanResult) -> float:
    """The tip-following drift of a checked plan (inf when tip-following did not finish)."""
    d = result.report.max_drift_mm
    steps = result.follow_steps
    last_ok = steps is not None and len(steps) > 0 and bool(steps[-1].ok)
    return d if d is not None and last_ok else math.inf


def _follow(result: PlanResult, dist: WorldDistance, arm: Arm, opt: PlanOptions) -> None:
    """Tip-following on the planned path: drift, tip error and the actual body's clearance."""
    from skills.solvers.tip_follower import TipFollower

    t0 = time.perf_counter()
    tf = TipFollower(arm, step_mm=opt.follow_step_mm, drift_limit_mm=max(15.0, 3 * opt.drift_limit_mm))
    steps = tf.plan(result.points_mm)
    rep = result.report
    rep.follow_s = time.perf_counter() - t0
    result.follow_steps = steps
    if not steps:
        return
    rep.max_drift_mm = float(max(s.drift_mm for s in steps if math.isfinite(s.drift_mm)))
    rep.max_tip_error_mm = float(max(s.tip_error_mm for s in steps if math.isfinite(s.tip_error_mm)))
    cl = dist.clearance
    worst = (math.inf, "", 0.0)
    for s in steps:
        if s.backbone_mm is None:
            continue
        r = cl.check(s.backbone_mm)
        m = r.min_mm
        if m < worst[0]:
            k = int(np.argmin(r.min_distance_mm))
            worst = (m, f"section {k + 1} / {r.nearest_surface[k]}", s.insertion_mm)
    rep.follow_min_clearance_mm = float(worst[0])
    last = steps[-1]
    if not last.ok:
        rep.ok, rep.failure, rep.reason = False, "drift", f"tip-following failed: {last.reason}"
    elif rep.max_drift_mm > opt.drift_limit_mm:
        rep.ok, rep.failure, rep.reason = False, "drift", f"tip-following drift {rep.max_drift_mm:.2f} mm exceeds {opt.drift_limit_mm:g} mm"
    elif worst[0] < opt.margin_mm - 1e-6:
        rep.ok, rep.failure = False, "body_clearance"
        rep.reason = f"under tip-following the body comes within {worst[0]:.2f} mm of a surface ({worst[1]}) at insertion {worst[2]:.0f} mm"


def _tip_follow_check(run: _Run, result: PlanResult, att: _Attempts) -> None:
    """Stage 6: tip-following on the result (:func:`_follow`), its time counted over every attempt."""
    f_c0 = time.thread_time()
    _follow(result, run.dist, run.arm, run.opt)
    att.follow_cpu_s += time.thread_time() - f_c0
    result._follow_cpu_s = att.follow_cpu_s
    att.follow_s += result.report.follow_s
    result.report.follow_s = att.follow_s
    result.report.plans_refused = att.refused


def _replan_after_tip_following(result: PlanResult, att: _Attempts, last_attempt: bool) -> bool:
    """Whether a path tip-following refused is to be replanned (a fresh search): on drift
    (keeping the least-drifting one in case the attempts run out), or when the actual body
    came within the margin (asking more room of the next search), unless this was the last
    attempt."""
    rep = result.report
    if rep.ok:
        return False
    if rep.failure == "drift":
        # the drift comes from where the path's bends meet the long base sections: a fresh
        # random tree gives other bends (on stage 2, about one path in four drifts 5-6 mm,
        # the rest 3.0-3.2 mm)
        att.last_fail = _Refusal(rep.failure, rep.reason)
        att.refused += 1
        if att.least_drift is None or _drift_of(result) < _drift_of(att.least_drift):
            att.least_drift = result
        return True
    if rep.failure == "body_clearance" and not last_attempt:
        att.last_fail = _Refusal(rep.failure, rep.reason)
        att.refused += 1
        att.boost_mm += 1.5
        return True
    return False


def _search_and_check(run: _Run, goals: list[Goal]) -> PlanResult:
    """Stages 3-6 over fresh searches until a path passes, or the attempts or the time budget
    run out: search, round and smooth, end with the tool arc, check the body's clearance,
    tip-follow; a refusal at any stage is followed by a fresh search."""
    opt = run.opt
    space = _SearchSpace(run, goals)
    att = _Attempts()
    schedule = [opt.search_extra_mm] * opt.attempts + [opt.search_extra_mm + 2.0]
    # the budget counts the planning thread's CPU time: on a shared machine wall time mostly
    # measures the others (and in a mission the executive's threads share the process)
    c0 = time.thread_time()
    for attempt, extra0 in enumerate(schedule):
        extra = extra0 + att.boost_mm
        spent = time.thread_time() - c0 - att.follow_cpu_s
        if attempt > 0 and spent + att.longest_attempt_cpu_s > opt.time_budget_s:
            break
        t_a0 = time.thread_time()
        valid = space.valid_for_body(extra)
        lead = _lead_out_mm(opt, valid)
        if lead is None:
            d0, n0 = run.dist.nearest(np.array([[0.0, 0.0, 0.0]]))
            return run.refused("no_gap", f"no gap wide enough at the guide exit: {n0[0]} is {d0[0]:.1f} mm from it")
        sr = _search_way_in(run, space, att, valid, lead)
        if not sr.found:
            att.search_failures += 1
            att.last_fail = _Refusal("search", "")
            if att.search_failures >= 2:
                break
            continue
        goal = goals[sr.goal_index]
        rounded = _rounded_path(run, goal, sr, valid)
        att.longest_attempt_cpu_s = max(att.longest_attempt_cpu_s, time.thread_time() - t_a0)
        ended = rounded if isinstance(rounded, _Refusal) else _end_with_tool_arc(run, goal, rounded)
        if isinstance(ended, _Refusal):
            att.last_fail = ended
            continue
        checked = _check_insertion(run, goal, ended[0], ended[1], att, len(goals))
        if isinstance(checked, _Refusal):
            att.last_fail = checked
            att.boost_mm += 1.0  # the next search keeps farther from surfaces (the end-effector sticks out ahead of the tip at bends)
            continue
        if opt.follow:
            _tip_follow_check(run, checked, att)
            if _replan_after_tip_following(checked, att, last_attempt=attempt == len(schedule) - 1):
                continue
        return checked
    return _no_accepted_path(run, space, att, len(goals))


def _no_accepted_path(run: _Run, space: _SearchSpace, att: _Attempts, n_goals: int) -> PlanResult:
    """When the attempts or the budget ran out: the least-drifting refused path with its
    figures, else the last refusal (a failed search diagnosed: no gap for the body, or none)."""
    if att.least_drift is not None:
        att.least_drift.report.plans_refused = att.refused - 1
        att.least_drift.report.follow_s = att.follow_s
        return att.least_drift
    fail = att.last_fail
    if fail.failure == "search" and att.last_problem is not None:
        fail = _diagnose_no_path(run.dist, run.profile, run.opt, att.last_problem, space.valid_for_tip())
    return PlanResult(
        PlanReport(
            False,
            fail.failure,
            fail.reason,
            run.target.describe(),
            goals_tried=n_goals,
            goals_rejected=len(run.rejected_goals),
            planner=run.opt.planner,
            states_checked=att.states,
            plan_s=time.perf_counter() - run.t0 - att.follow_s,
            follow_s=att.follow_s,
        ),
        rejected_mm=att.rejected_mm,
        rejected_goals=run.rejected_goals,
        _follow_cpu_s=att.follow_cpu_s,
    )


def path_file_text(result: PlanResult, *, name: str = "planned", step_mm: float = 5.0) -> str:
    """A ``points_mm`` path file (``skills.models.paths`` format) with the report as comments."""
    rep = result.report
    pts = resample(result.points_mm, step_mm)
    lines = [
        f"# Planned by onwing plan-path: {rep.target}",
        f"# length {rep.length_mm:.1f} mm; min body clearance beyond radius {rep.min_clearance_mm:.2f} mm ({rep.min_clearance_at})",
    ]
    if rep.max_drift_mm is not None:
        lines.append(
            f"# tip-following: max drift {rep.max_drift_mm:.2f} mm, actual body clearance min {rep.follow_min_clearance_mm:.2f} mm"
        )
    if rep.blend_error_mm is not None:
        lines.append(
            f"# blend from the stand-off: tool stage bent {rep.tool_bend_deg:.0f} deg, cutter path missed by at most "
            f"{rep.blend_error_mm:.3f} mm (model), reach margin {rep.blend_margin_mm_rad:.1f} mm/rad"
        )
    if result.tcp_mm is not None and result.heading is not None:
        lines.append(
            "# final TCP [mm] "
            + ", ".join(f"{v:.3f}" for v in result.tcp_mm)
            + "; heading "
            + ", ".join(f"{v:.5f}" for v in result.heading)
        )
    lines.append(f"name: {name}")
    lines.append(f'description: "{rep.target}"')
    lines.append("points_mm:")
    for p in pts:
        lines.append(f"  - [{p[0]:.3f}, {p[1]:.3f}, {p[2]:.3f}]")
    return "\n".join(lines) + "\n"
