"""The path planner: world + arm + target -> a centreline the arm can follow, and a report.

Pipeline (each step's reason is kept for the report when it fails):

1. **Goals.** The target becomes candidate final poses (:func:`goal_candidates`): the nominal
   view first, then tilted ones. A pose is kept when the end-effector, the tip and a straight
   approach behind it are clear by the tip's radius plus the margin. None kept: the target is
   inside material, behind the annulus wall, or has no room for the tip.
2. **Reach.** The straight line from the exit bounds the path's length from below; a target
   farther than the arm is long is unreachable.
3. **Search** (:mod:`skills.planning.search`, OMPL) for a polyline from a straight lead-out
   along +x to any approach start, every point clear by the radius of the part of the arm
   that will pass there plus the margin (and a small allowance for smoothing). If none is
   found, the search is repeated for the thin tip alone to tell "no gap wide enough for the
   body" from "no way in at all".
4. **Rounding** (:mod:`skills.planning.fillet`): corners become arcs the passing sections can
   hold; a corner that cannot be rounded within its legs is a bend too tight for that section.
   A rounded corner that cuts too close to a surface is tightened and checked again.
5. **Smoothing** (:mod:`skills.planning.smooth`, CasADi/IPOPT): the curvature is made to vary
   gently where the long base sections pass, staying inside the room the path has.
6. **Checks**: the path's curvature against each passing section's limit, the whole tapered
   body's clearance at every step of an ideal follow-the-leader insertion, and (if asked)
   tip-following with :class:`skills.solvers.tip_follower.TipFollower`: drift and the clearance
   of the arm's actual body at every step.

Pure: no I/O. :func:`path_file_text` renders the result as a ``points_mm`` path file.
"""

from __future__ import annotations

import bisect
import dataclasses
import math
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from skills.models.arm import Arm
from skills.planning.curves import arc_lengths, curvature, resample
from skills.planning.field import LipschitzCache, WorldDistance
from skills.planning.fillet import fillet_path
from skills.planning.profile import ArmProfile
from skills.planning.search import SearchProblem, search
from skills.planning.targets import BladeTarget, GoalCandidate, Target, _perp_basis, goal_candidates

__all__ = ["PlanOptions", "PlanReport", "PlanResult", "plan_path", "path_file_text", "insertion_clearance", "FAILURES"]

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
    follow_steps: list[Any] | None = None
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


def _classify_goal(dist: WorldDistance, cand: GoalCandidate, arm: Arm, opt: PlanOptions) -> tuple[bool, str, str, np.ndarray, np.ndarray]:
    """Is the final pose feasible? Returns (ok, failure kind, reason, tip, approach start).

    The approach is the longest of ``approach_mm``, half and a quarter of it that is clear.
    """
    ee = arm.end_effector.length_mm
    tip = cand.tcp_mm - ee * cand.heading
    need = float(arm.section_outer_radii_mm[-1]) + opt.margin_mm
    d_tcp, name_tcp = dist.nearest(cand.tcp_mm[None])
    if d_tcp[0] < 0:
        pre = tip - opt.approach_mm * cand.heading
        if name_tcp[0].startswith("annulus"):
            return (
                False,
                "target_outside_gas_path",
                f"the target is behind the annulus wall ({name_tcp[0]}, {-d_tcp[0]:.1f} mm beyond it)",
                tip,
                pre,
            )
        return False, "target_inside_material", f"the target is inside {name_tcp[0]} ({-d_tcp[0]:.1f} mm deep)", tip, pre
    why = ""
    for app in (opt.approach_mm, 0.5 * opt.approach_mm, 0.25 * opt.approach_mm):
        pre = tip - app * cand.heading
        pts = np.vstack([_segment(pre, tip), _segment(tip, cand.tcp_mm)])
        d, names = dist.nearest(pts)
        j = int(np.argmin(d))
        if d[j] >= need:
            return True, "", f"{d[j] - need:.6f}", tip, pre
        if not why:
            why = f"no room for the tip at the target: {names[j]} is {max(d[j], 0.0):.1f} mm from the tip's centreline, which needs {need:.1f} mm"
    return False, "target_blocked", why, tip, pre


# ----------------------------------------------------------------------------- the planner


def plan_path(
    world: Any, arm: Arm, target: Target, options: PlanOptions | None = None, distance: WorldDistance | None = None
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


def _plan(world: Any, arm: Arm, target: Target, options: PlanOptions | None, distance: WorldDistance | None) -> PlanResult:
    """:func:`plan_path`'s work."""
    opt = options or PlanOptions()
    t0 = time.perf_counter()
    dist = distance or WorldDistance(world, arm)
    profile = ArmProfile(arm, opt.bend_use)
    L = arm.total_length_mm
    desc = target.describe()

    # 1. goals
    cands = goal_candidates(world, target)
    kept: list[tuple[GoalCandidate, np.ndarray, np.ndarray]] = []
    rejected_goals: list[tuple[GoalCandidate, str]] = []
    first_fail: tuple[str, str] | None = None
    rooms: list[float] = []
    n_good = 0  # kept poses with room to spare and within the arm's reach
    for c in cands:
        if n_good >= opt.max_goals:
            break  # poses come by increasing tilt: the rest would sort after these
        ok, kind, why, tip, pre = _classify_goal(dist, c, arm, opt)
        if ok:
            kept.append((c, tip, pre))
            rooms.append(float(why))
            if rooms[-1] >= 1.0 and np.linalg.norm(pre) + np.linalg.norm(tip - pre) <= L:
                n_good += 1
        else:
            rejected_goals.append((c, why))
            if first_fail is None:
                first_fail = (kind, why)
    if not kept:
        kind, why = first_fail or ("target_blocked", "no feasible final pose")
        if kind == "target_blocked" and len(cands) > 1:
            why += f" (tried {len(cands)} view directions within the cone)"
        return PlanResult(
            PlanReport(False, kind, why, desc, goals_rejected=len(rejected_goals), plan_s=time.perf_counter() - t0),
            rejected_goals=rejected_goals,
        )

    # prefer poses with room to spare for tip-following's small deviations, then small tilts
    order = sorted(range(len(kept)), key=lambda i: (rooms[i] < 1.0, kept[i][0].tilt_deg))
    kept = [kept[i] for i in order]
    # each goal: (pose the search aims for, its tip, its approach start, the arc appended after
    # it (None: none), the final pose)
    goals: list[tuple[GoalCandidate, np.ndarray, np.ndarray, np.ndarray | None, GoalCandidate]] = [(c, t, p, None, c) for c, t, p in kept]
    envelope = None
    if isinstance(target, BladeTarget) and target.purpose == "blend":
        # 1b. machining: end with an arc that bends the tip stage, at a stand-off from which
        # the tip stage reaches the whole blend (skills.planning.reach); best reach margin first
        envelope = _blend_envelope(world, arm, target)
        goals, why = _machining_goals(dist, arm, opt, kept, envelope, rejected_goals)
        if not goals:
            return PlanResult(
                PlanReport(False, "machining_reach", why, desc, goals_tried=len(kept), plan_s=time.perf_counter() - t0),
                rejected_goals=rejected_goals,
            )

    # 2. reach: the straight line from the exit is the shortest conceivable path
    def tail_len(t: np.ndarray | None) -> float:
        return 0.0 if t is None else float(arc_lengths(t)[-1])

    reach = [float(np.linalg.norm(g[2]) + np.linalg.norm(g[1] - g[2])) + tail_len(g[3]) for g in goals]
    if min(reach) > L:
        why = f"the target is out of reach: the tip would need at least {min(reach):.0f} mm of arm (straight line from the exit), the arm is {L:.0f} mm"
        return PlanResult(PlanReport(False, "target_unreachable", why, desc, goals_tried=len(goals), plan_s=time.perf_counter() - t0))
    goals = [g for g, r in zip(goals, reach, strict=True) if r <= L][: opt.max_goals]
    kept = [(g[0], g[1], g[2]) for g in goals]

    r_tip = float(arm.section_outer_radii_mm[-1])
    cache = LipschitzCache(dist.distance, cell_mm=3.0)
    pres = np.array([pre for _c, _t, pre in kept])
    apps = np.array([float(np.linalg.norm(g[1] - g[2])) + tail_len(g[3]) for g in goals])
    goal_list = [(tuple(float(v) for v in g), float(a)) for g, a in zip(pres, apps, strict=True)]
    allp = np.vstack([np.zeros((1, 3)), pres])
    low = allp.min(axis=0) - 200.0
    high = allp.max(axis=0) + 200.0
    low[0] = max(low[0], -20.0)

    starts = [float(v) for v in arm.section_starts_mm]
    radii = [float(v) for v in arm.section_outer_radii_mm]
    n_sec = len(starts)
    goal_pts = [(g[0], g[1], g[2]) for g, _a in goal_list]
    goal_app = [a for _g, a in goal_list]
    clear = cache.clear
    dist3 = math.dist
    bis = bisect.bisect_right
    tip_zone = (
        L - float(arm.section_starts_mm[-3]) + 2.0 * arm.end_effector.length_mm
    )  # path arc from the goal the tip stage covers, and a bit
    reach_len = 1.0 * L  # longest way in worth searching (from the exit, through a point, to a goal)

    def make_valid(extra: float, thin: bool) -> Any:
        if thin:
            need_thin = r_tip + opt.margin_mm

            def valid_thin(x: float, y: float, z: float) -> bool:
                return clear(x, y, z, need_thin)

            return valid_thin
        add = opt.margin_mm + extra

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

    last_fail: tuple[str, str] = ("no_gap", "")
    states = 0
    rejected_pts = np.zeros((0, 3))
    schedule = [opt.search_extra_mm] * opt.attempts + [opt.search_extra_mm + 2.0]
    boost = 0.0  # more room asked after the actual body came too close under tip-following
    follow_time = 0.0
    # the budget counts the planning thread's CPU time: on a shared machine wall time mostly
    # measures the others (and in a mission the executive's threads share the process)
    c0 = time.thread_time()
    search_failures = 0
    last_prob: SearchProblem | None = None
    t_attempt = 0.0  # longest attempt so far (search, rounding, smoothing, checks), CPU s
    follow_cpu = 0.0
    refused = 0  # paths refused under tip-following, each followed by a fresh search
    best_drift: PlanResult | None = None  # the refused path with the least drift, if the attempts run out
    for attempt, extra0 in enumerate(schedule):
        extra = extra0 + boost
        spent = time.thread_time() - c0 - follow_cpu
        if attempt > 0 and spent + t_attempt > opt.time_budget_s:
            break
        t_a0 = time.thread_time()
        valid = make_valid(extra, thin=False)
        lead = next((lo for lo in (opt.lead_out_mm, 30.0, 10.0) if all(valid(x, 0.0, 0.0) for x in np.arange(0.0, lo + 1e-9, 1.0))), None)
        if lead is None:
            d0, n0 = dist.nearest(np.array([[0.0, 0.0, 0.0]]))
            why = f"no gap wide enough at the guide exit: {n0[0]} is {d0[0]:.1f} mm from it"
            return PlanResult(PlanReport(False, "no_gap", why, desc, plan_s=time.perf_counter() - t0))
        prob = SearchProblem(np.array([lead, 0.0, 0.0]), pres, valid, low, high, planner=opt.planner, time_s=opt.search_time_s)
        last_prob = prob
        sr = search(prob)
        states += sr.states_checked
        rejected_pts = np.vstack([rejected_pts, sr.rejected_mm])
        if not sr.found:
            search_failures += 1
            last_fail = ("search", "")
            if search_failures >= 2:
                break
            continue
        cand, tip, pre, tail, final = goals[sr.goal_index]
        V = np.vstack([np.zeros((1, 3)), sr.points_mm, tip[None]])
        prof = profile if tail is None else dataclasses.replace(profile, tail_mm=tail_len(tail))
        res = _round_and_check(dist, prof, opt, V, cand.heading, valid)
        t_attempt = max(t_attempt, time.thread_time() - t_a0)
        if res[0] is None:
            last_fail = res[1]
            continue
        pts, clear_pts, n_corners, kratio = res[0]
        reach_res = None
        if tail is not None:
            pts = resample(np.vstack([pts, tail[1:]]), opt.step_mm)
            u = arc_lengths(pts)
            clear_pts = dist.distance(pts) - profile.required_distance(u, float(u[-1]), opt.margin_mm)
            k = curvature(pts)
            kratio = max(kratio, float(np.max(k[1:-1] / profile.curvature_limit_on_path(u, float(u[-1]))[1:-1])))
            if u[-1] > L:
                last_fail = ("target_unreachable", f"the way found is {u[-1]:.0f} mm long, longer than the {L:.0f} mm arm")
                continue
            if kratio > 1.03:
                last_fail = (
                    "bend_too_tight",
                    f"the bend into the blend's stand-off asks {100 * kratio / 1.0:.0f} % of the passing section's planned limit",
                )
                continue
            assert envelope is not None
            from skills.planning.reach import blend_reach

            reach_res = blend_reach(arm, pts, final.heading, envelope)
            if not reach_res.ok:
                last_fail = ("machining_reach", reach_res.reason)
                continue
        cand = final
        length = float(arc_lengths(pts)[-1])
        feeds = np.append(np.arange(0.0, length, 10.0), length)
        cmin, cwhere, _cf = insertion_clearance(dist, profile, pts, cand.heading, feeds)
        report = PlanReport(
            True,
            "",
            "",
            desc,
            length_mm=length,
            min_clearance_mm=cmin,
            min_clearance_at=cwhere,
            max_curvature_ratio=kratio,
            view_tilt_deg=cand.tilt_deg,
            goals_tried=len(kept),
            goals_rejected=len(rejected_goals),
            corners=n_corners,
            planner=opt.planner,
            states_checked=states,
        )
        if reach_res is not None:
            report.blend_error_mm = reach_res.max_error_mm
            report.blend_margin_mm_rad = reach_res.min_sigma_mm_rad
            report.tool_bend_deg = reach_res.tool_bend_deg
        if cmin < opt.margin_mm - 1e-6:
            last_fail = ("body_clearance", f"the body comes within {cmin:.2f} mm of a surface during insertion ({cwhere})")
            boost += 1.0  # the next search keeps farther from surfaces (the end-effector sticks out ahead of the tip at bends)
            continue
        report.plan_s = time.perf_counter() - t0 - follow_time
        result = PlanResult(report, pts, cand.tcp_mm, cand.heading, clear_pts, rejected_pts, rejected_goals)
        if opt.follow:
            f_c0 = time.thread_time()
            _follow(result, dist, arm, opt)
            follow_cpu += time.thread_time() - f_c0
            result._follow_cpu_s = follow_cpu
            follow_time += result.report.follow_s
            result.report.follow_s = follow_time
            result.report.plans_refused = refused
            failure = result.report.failure
            if not result.report.ok and failure == "drift":
                # the drift comes from where the path's bends meet the long base sections: a
                # fresh random tree gives other bends (on stage 2, about one path in four drifts
                # 5-6 mm, the rest 3.0-3.2 mm)
                last_fail = (failure, result.report.reason)
                refused += 1
                if best_drift is None or _drift_of(result) < _drift_of(best_drift):
                    best_drift = result
                continue
            if not result.report.ok and failure == "body_clearance" and attempt < len(schedule) - 1:
                last_fail = (failure, result.report.reason)
                refused += 1
                boost += 1.5
                continue
        return result
    if best_drift is not None:  # the attempts or the budget ran out: the least-drifting refused path, with its figures
        best_drift.report.plans_refused = refused - 1
        best_drift.report.follow_s = follow_time
        return best_drift
    kind, why = last_fail
    if kind == "search" and last_prob is not None:
        kind, why = _diagnose_no_path(dist, profile, opt, last_prob, make_valid(0.0, thin=True), pres, L)
    return PlanResult(
        PlanReport(
            False,
            kind,
            why,
            desc,
            goals_tried=len(kept),
            goals_rejected=len(rejected_goals),
            planner=opt.planner,
            states_checked=states,
            plan_s=time.perf_counter() - t0 - follow_time,
            follow_s=follow_time,
        ),
        rejected_mm=rejected_pts,
        rejected_goals=rejected_goals,
        _follow_cpu_s=follow_cpu,
    )


def _blend_envelope(world: Any, arm: Arm, target: BladeTarget) -> Any:
    """The blend the stand-off must allow for: the operator's size, else the world's defect with a margin."""
    from skills.planning.reach import blend_envelope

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
    kept: list[tuple[GoalCandidate, np.ndarray, np.ndarray]],
    envelope: Any,
    rejected: list[tuple[GoalCandidate, str]],
) -> tuple[list[tuple[GoalCandidate, np.ndarray, np.ndarray, np.ndarray | None, GoalCandidate]], str]:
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
    from skills.planning.reach import blend_reach

    ee = arm.end_effector.length_mm
    need = float(arm.section_outer_radii_mm[-1]) + opt.margin_mm
    theta = math.radians(opt.tool_bend_deg)
    R = opt.tool_arc_mm / theta
    phi = np.linspace(theta, 0.0, max(3, int(math.ceil(opt.tool_arc_mm / 2.0)) + 1))
    scored: list[tuple[tuple[int, float], tuple[GoalCandidate, np.ndarray, np.ndarray, np.ndarray | None, GoalCandidate]]] = []
    checks = 0
    best_fail = (math.inf, "no stand-off leaves room for the bent tip stage the blend needs")
    for c, tip, _pre in kept:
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
            ok, _kind, _why, vtip, vpre = _classify_goal(dist, virt, arm, opt)
            if not ok:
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
            come = vpre - np.array([opt.lead_out_mm, 0.0, 0.0])
            turn = math.degrees(math.acos(max(-1.0, min(1.0, float(come @ h0) / max(float(np.linalg.norm(come)), 1e-9)))))
            scored.append(((round(turn / 10.0), -rr.min_sigma_mm_rad), (virt, vtip, vpre, arc, c)))
    scored.sort(key=lambda t: t[0])
    return [g for _s, g in scored], best_fail[1]


def _diagnose_no_path(
    dist: WorldDistance, profile: ArmProfile, opt: PlanOptions, prob: SearchProblem, thin_valid: Any, pres: np.ndarray, L: float
) -> tuple[str, str]:
    """Why the search failed: no gap for the body (a way exists for the tip alone) or none at all."""
    thin = SearchProblem(
        prob.start_mm, prob.goals_mm, thin_valid, prob.low_mm, prob.high_mm, planner="rrtconnect", time_s=min(2.0, opt.search_time_s)
    )
    sr = search(thin)
    arm = profile.arm
    if not sr.found:
        return (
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
    return (
        "no_gap",
        f"no gap wide enough for the body: section {sec + 1} ({2 * arm.section_outer_radii_mm[sec]:.0f} mm) would pass "
        f"{names[j]} with {d[j]:.1f} mm from its centreline where it needs {need[j]:.1f} mm (a way exists only for the tip)",
    )


def _round_and_check(
    dist: WorldDistance, profile: ArmProfile, opt: PlanOptions, V: np.ndarray, heading: np.ndarray, valid: Any = None
) -> tuple[tuple[np.ndarray, np.ndarray, int, float] | None, tuple[str, str]]:
    """Round the corners, smooth, and check clearance and curvature; tighten corners that cut too close."""
    scale = np.ones(len(V))
    arm = profile.arm
    for _attempt in range(10):
        fr = fillet_path(V, profile, preferred_radius_mm=opt.preferred_radius_mm, radius_scale=scale, step_mm=1.0)
        bad = [c for c in fr.corners if not c.ok]
        if bad and valid is not None:
            # a corner too tight between short legs: drop an inner vertex where the straight
            # line between its neighbours is clear (a local shortcut the search did not take)
            dropped = False
            for c in bad:
                for i in (c.index, c.index - 1, c.index + 1):
                    if 1 < i < len(V) - 2 and all(valid(*p) for p in _segment(V[i - 1], V[i + 1], 1.5)):
                        V = np.delete(V, i, axis=0)
                        scale = np.delete(scale, i)
                        dropped = True
                        break
                if dropped:
                    break
            if dropped:
                continue
        if bad:
            c = bad[0]
            return None, (
                "bend_too_tight",
                f"bend too tight for section {c.section + 1}: a {math.degrees(c.angle_rad):.0f} deg turn at {c.path_arc_mm:.0f} mm along the path "
                f"needs a radius of at most {c.radius_mm:.0f} mm there, and a {arm.section_lengths_mm[c.section]:.0f} mm section bending at most "
                f"{math.degrees(arm.joint_limits_rad[c.section]):.0f} deg can hold {c.min_radius_mm:.0f} mm (at {100 * profile.bend_use:.0f} % of its limit)",
            )
        pts = resample(fr.points_mm, opt.step_mm)
        u = arc_lengths(pts)
        plen = float(u[-1])
        if plen + profile.tail_mm > profile.length_mm:
            return None, ("target_unreachable", f"the way found is {plen:.0f} mm long, longer than the {profile.length_mm:.0f} mm arm")
        need = profile.required_distance(u, plen, opt.margin_mm)
        d = dist.distance(pts)
        slack = d - need
        if slack.min() >= 0.0:
            if opt.smooth:
                from skills.planning.smooth import smooth_centreline

                sm = smooth_centreline(pts, slack, profile, heading)
                if sm is not None:
                    u2 = arc_lengths(sm)
                    need2 = profile.required_distance(u2, float(u2[-1]), opt.margin_mm)
                    slack2 = dist.distance(sm) - need2
                    if slack2.min() >= 0.0 and u2[-1] + profile.tail_mm <= profile.length_mm:
                        pts, u, plen, need, slack = sm, u2, float(u2[-1]), need2, slack2
            k = curvature(pts)
            lim = profile.curvature_limit_on_path(u, plen)
            kratio = float(np.max(k[1:-1] / lim[1:-1])) if len(pts) > 2 else 0.0
            if kratio > 1.03:
                j = int(np.argmax(k[1:-1] / lim[1:-1])) + 1
                sec = int(profile.section_on_path(u[j : j + 1], plen)[0])
                return None, (
                    "bend_too_tight",
                    f"bend too tight for section {sec + 1} at {u[j]:.0f} mm along the path ({1 / k[j]:.0f} mm radius)",
                )
            n_corners = sum(1 for c in fr.corners if c.radius_mm > 0)
            return (pts, slack, n_corners, kratio), ("", "")
        # which corners cut too close: tighten them
        bad_u = u[slack < 0.0]
        hit = False
        for c in fr.corners:
            reach = c.radius_mm * math.tan(0.5 * c.angle_rad) + 5.0
            if np.any(np.abs(bad_u - c.path_arc_mm) <= reach):
                scale[c.index] *= 0.5
                hit = True
        if not hit:
            j = int(np.argmin(slack))
            names = dist.nearest(pts[j : j + 1])[1]
            sec = int(profile.section_on_path(u[j : j + 1], plen)[0])
            return None, (
                "no_gap",
                f"no gap wide enough for section {sec + 1}: {names[0]} at {d[j]:.1f} mm where it needs {need[j]:.1f} mm",
            )
    j = int(np.argmin(slack))
    names = dist.nearest(pts[j : j + 1])[1]
    sec = int(profile.section_on_path(u[j : j + 1], plen)[0])
    return None, (
        "no_gap",
        f"no gap wide enough for section {sec + 1} to turn: {names[0]} at {d[j]:.1f} mm where it needs {need[j]:.1f} mm",
    )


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
