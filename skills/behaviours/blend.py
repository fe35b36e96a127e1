"""The ``blend`` skill: machine a circular stress-relief blend over a measured leading-edge defect."""

from __future__ import annotations

from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

import numpy as np
import py_trees

from skills.behaviours.motion import Report, SteppedMotionSkill, StepResult
from skills.behaviours.registry import Limit, Param, Result, register
from skills.behaviours.tip_follow import make_follower
from skills.models import blendplan as bp
from skills.models.arm import Arm
from skills.models.insertion import base_to_fk, tcp_pose_base
from skills.models.kinematics import forward_kinematics
from skills.pack.link import LinkError
from skills.solvers.tool_path import AXIS_TOLERANCE_RAD, TURN_STEP_RAD, ToolPath, frames_between, rotation_vector
from skills.world.model import World

if TYPE_CHECKING:
    from skills.solvers.tip_follower import TipFollower

__all__ = ["Blend", "EdgeFrame", "edge_frame", "envelope_depth_mm"]


class EdgeFrame:
    """The blade's local edge frame in the base frame: origin on the original edge at the
    defect's centre, ``u`` along the span, ``v`` into the blade (chordwise), ``n`` the normal."""

    def __init__(self, origin_mm: np.ndarray, u: np.ndarray, v: np.ndarray) -> None:
        self.origin = np.asarray(origin_mm, dtype=float).reshape(3)
        uu = np.asarray(u, dtype=float).reshape(3)
        self.u = uu / np.linalg.norm(uu)
        vv = np.asarray(v, dtype=float).reshape(3)
        vv = vv - (vv @ self.u) * self.u
        self.v = vv / np.linalg.norm(vv)
        self.n = np.cross(self.u, self.v)

    def to_base(self, uv: np.ndarray) -> np.ndarray:
        """(M, 2) edge-frame points -> (M, 3) base-frame points, mm."""
        a = np.asarray(uv, dtype=float).reshape(-1, 2)
        return self.origin + a[:, :1] * self.u + a[:, 1:2] * self.v

    def to_edge(self, p: np.ndarray) -> np.ndarray:
        """(M, 3) base-frame points -> (M, 3) (u, v, n) edge-frame coordinates, mm."""
        d = np.asarray(p, dtype=float).reshape(-1, 3) - self.origin
        return np.column_stack([d @ self.u, d @ self.v, d @ self.n])


def edge_frame(defect: Mapping[str, Any], world: World | None = None, arm: Arm | None = None) -> EdgeFrame:
    """The edge frame at the measured defect.

    Uses the measurement's own edge point and directions (``edge_point_mm``, ``span_dir``,
    ``chord_dir`` in the base frame); else the world model's leading-edge directions of the
    measured blade at the measured span position (``World.edge_frame``) through the measured
    centre of the notch on the undamaged edge (``centre_base_mm``).

    Raises:
        ValueError: neither the measurement nor the world says where the edge is.
    """
    if all(k in defect for k in ("edge_point_mm", "span_dir", "chord_dir")):
        # the measured edge line is the silhouette, ``edge_offset_mm`` into the chord from the
        # leading edge (skills.world.measure_defect): the blend's depth counts from the edge itself
        chord = np.asarray(defect["chord_dir"], dtype=float)
        origin = np.asarray(defect["edge_point_mm"], dtype=float) - float(defect.get("edge_offset_mm", 0.0)) * chord / np.linalg.norm(chord)
        return EdgeFrame(origin, np.asarray(defect["span_dir"]), chord)
    if world is not None and defect.get("blade"):
        T = np.asarray(world.edge_frame(str(defect["blade"]), float(defect["span_position"]), base=True), dtype=float)
        origin = np.asarray(defect["centre_base_mm"], dtype=float) if defect.get("centre_base_mm") is not None else T[:3, 3]
        return EdgeFrame(origin, T[:3, 0], T[:3, 1])
    raise ValueError("the defect record does not say where the edge is (edge_point_mm, span_dir, chord_dir, or a blade of the world model)")


def _line(a: np.ndarray, b: np.ndarray, step_mm: float, n_min: int = 1) -> np.ndarray:
    """Points from a to b (both included) at most ``step_mm`` apart, at least ``n_min`` + 1 of them."""
    n = max(1, int(n_min), int(np.ceil(float(np.linalg.norm(b - a)) / step_mm)))
    return a + np.linspace(0.0, 1.0, n + 1)[:, None] * (b - a)


def envelope_depth_mm(centres_uv: np.ndarray, radius_mm: float, u_mm: np.ndarray) -> np.ndarray:
    """Depth below the original edge cut by a round cutter whose centre visited ``centres_uv``."""
    c = np.asarray(centres_uv, dtype=float).reshape(-1, 2)
    u = np.asarray(u_mm, dtype=float)
    du = u[:, None] - c[None, :, 0]
    reach = np.where(np.abs(du) <= radius_mm, c[None, :, 1] + np.sqrt(np.clip(radius_mm**2 - du**2, 0.0, None)), -np.inf)
    return np.clip(reach.max(axis=1), 0.0, None)


#: the engine manual's limits a blend is checked against (the blend's parameters)
BLEND_LIMITS = (
    Limit("depth_mm", "<=", "limit_depth_mm", "blend depth"),
    Limit("length_mm", "<=", "limit_length_mm", "blend length"),
    Limit("span_position", ">=", "limit_span_min", "blend position along the span"),
    Limit("span_position", "<=", "limit_span_max", "blend position along the span"),
)


@register(
    "blend",
    params=(
        Param(
            "ratio",
            float,
            "length-to-depth ratio of the blend (engine manual; 4 gentlest allowed here)",
            default=4.0,
            minimum=4.0,
            maximum=10.0,
        ),
        Param(
            "cleanup_margin_mm",
            float,
            "depth (and length at each end) cut beyond the defect, mm",
            unit="mm",
            default=0.1,
            minimum=0.0,
            maximum=2.0,
        ),
        Param(
            "cutter_diameter_mm", float, "cutter diameter (0: the end-effector's), mm", unit="mm", default=0.0, minimum=0.0, maximum=10.0
        ),
        Param("depth_per_pass_mm", float, "largest depth removed in one pass, mm", unit="mm", default=0.1, minimum=0.005, maximum=2.0),
        Param("limit_depth_mm", float, "deepest blend the engine manual allows here, mm", unit="mm", minimum=0.0, maximum=20.0),
        Param("limit_length_mm", float, "longest blend the engine manual allows here, mm", unit="mm", minimum=0.0, maximum=100.0),
        Param(
            "limit_span_min",
            float,
            "lowest span position (0 root .. 1 tip) where blending is allowed",
            default=0.0,
            minimum=0.0,
            maximum=1.0,
        ),
        Param("limit_span_max", float, "highest span position where blending is allowed", default=1.0, minimum=0.0, maximum=1.0),
        Param(
            "rpm",
            float,
            "spindle speed while cutting, rpm",
            unit="rpm",
            default=8000.0,
            minimum=100.0,
            maximum=100000.0,
            robot_max="end_effector.spindle_max_rpm",
        ),
        Param("cut_speed_mm_s", float, "cutter speed along its path, mm/s", unit="mm/s", default=0.5, minimum=0.01, maximum=10.0),
        Param("approach_mm", float, "lead-in and lead-out clear of the edge, mm", unit="mm", default=0.5, minimum=0.0, maximum=10.0),
        Param(
            "approach_min_mm",
            float,
            "feed toward the edge first when the cutter's targets are further ahead than this, mm",
            unit="mm",
            default=0.5,
            minimum=0.0,
            maximum=100.0,
        ),
        Param("step_mm", float, "feed between tip-following solves on the approach, mm", unit="mm", default=1.0, minimum=0.2, maximum=20.0),
        Param("drift_limit_mm", float, "drift bound on the approach, mm", unit="mm", default=10.0, minimum=0.1, maximum=100.0),
        Param("tip_error_limit_mm", float, "tip error bound on the approach, mm", unit="mm", default=0.5, minimum=0.01, maximum=50.0),
        Param("path_step_mm", float, "spacing of the cutter's targets, mm", unit="mm", default=0.05, minimum=0.005, maximum=1.0),
        Param(
            "ik_tolerance_mm",
            float,
            "fail if the arm's model cannot reach a cutter target this closely, mm",
            unit="mm",
            default=0.02,
            minimum=0.0001,
            maximum=1.0,
        ),
        Param("defect_key", str, "blackboard entry holding the measured defect", default="defect"),
    ),
    reads=("{defect_key}",),
    writes=("blend_plan", "blend_result", "spindle_rpm", "q_cmd", "feed_cmd_mm", "insertion_record"),
    fields={"blend_plan": ("depth_mm", "length_mm", "radius_mm", "ratio", "span_position", "cutter_diameter_mm", "n_passes", "passes_mm")},
    example={"blend": {"ratio": 6, "limit_depth_mm": 1.5, "limit_length_mm": 12.0}},
    results=(
        Result(
            "blend_result",
            "blend",
            "R {radius_mm:.2f} mm, {depth_mm:.2f} mm deep, {length_mm:.2f} mm long, {passes_done} passes at {span_position:.0%} of the span",
            (
                "radius_mm",
                "depth_mm",
                "length_mm",
                "ratio",
                "span_position",
                "n_passes",
                "passes_done",
                "cutter_diameter_mm",
                "predicted_error_mm",
                "max_ik_error_mm",
            ),
            limits=BLEND_LIMITS,
        ),
        Result(
            "blend_plan",
            "blend planned",
            "R {radius_mm:.2f} mm, {depth_mm:.2f} mm deep, {length_mm:.2f} mm long in {n_passes} passes at {span_position:.0%} of the span; not made",
            ("radius_mm", "depth_mm", "length_mm", "ratio", "span_position", "n_passes", "cutter_diameter_mm"),
            limits=BLEND_LIMITS,
            unless="blend_result",
        ),
    ),
)
class Blend(SteppedMotionSkill):
    """Plan and machine a circular stress-relief blend over the measured defect.

    From ``defect`` (written by ``inspect``): depth h = defect depth + cleanup margin, length
    L = ratio x h (longer if the defect is longer), radius R = (L^2/4 + h^2)/(2h)
    (``skills.models.blendplan``). The plan is checked against the mission's blend limits before
    anything moves; outside them the skill refuses (the engine comes off the wing instead).
    Then: if the cutter's targets lie ahead of the tool (the inspection stand-off), an approach
    straight along the tool's heading with the tip-follower (recorded for ``retract``); the
    whole cut tracked with the last three sections (``skills.solvers.machining_ik.MachiningIK``)
    while the rest of the arm holds, the cutter's axis held to one direction along the passes
    (the arrival axis turned to the mean one the cut asks for, ``MachiningIK.cut_frame``);
    spindle up; the passes (each a circular arc, deeper each time by at most
    ``depth_per_pass_mm``), back to the holding pose, spindle down.

    Reads: ``{defect_key}`` (default ``defect``), ``q_cmd``, ``feed_cmd_mm``.
    Writes: ``insertion_record`` (the approach), ``blend_plan`` (depth_mm, length_mm, radius_mm, ratio, passes_mm, ...);
    ``blend_result`` (the plan plus passes_done, the achieved profile predicted from the
    tracked cutter path: profile_u_mm, profile_depth_mm, predicted_error_mm); ``spindle_rpm``.
    Fails: no defect, a plan outside the limits (saying which), a cutter too big for the
    arc, an approach the tip-follower cannot make, a cutter target the arm cannot reach within
    ``ik_tolerance_mm`` with the cutter's axis within 1 deg of the planned one (found before
    the spindle starts: nothing of the cut is sent), the spindle not reaching
    speed, or any pack fault. The spindle is stopped whenever the skill ends or is halted.
    """

    lookahead = 3
    records = True

    def __init__(self, name: str, **params: Any) -> None:
        super().__init__(name, **params)
        for k in ("blend_plan", "blend_result", "spindle_rpm"):
            self.bb.register_key(key=k, access=py_trees.common.Access.WRITE)
        self.bb.register_key(key=str(self.params["defect_key"]), access=py_trees.common.Access.READ)
        self.plan: bp.BlendPlan | None = None
        self.phase = ""
        self._t_spin = 0.0

    # ---------------------------------------------------------------- planning
    def make_plan(self) -> tuple[bp.BlendPlan | None, str]:
        """The plan from the blackboard's defect, or (None, reason to refuse)."""
        key = str(self.params["defect_key"])
        d = self.bb.get(key) if self.bb.exists(key) else None
        if not d:
            return None, f"no measured defect in {key!r}: run inspect first"
        p = self.params
        cutter = float(p["cutter_diameter_mm"]) or float(self.arm.end_effector.cutter_diameter_mm)
        try:
            plan = bp.plan_blend(
                float(d["depth_mm"]),
                float(d["length_mm"]),
                float(d["span_position"]),
                ratio=float(p["ratio"]),
                cleanup_margin_mm=float(p["cleanup_margin_mm"]),
                cutter_diameter_mm=cutter,
                depth_per_pass_mm=float(p["depth_per_pass_mm"]),
            )
        except ValueError as exc:
            return None, f"cannot plan the blend: {exc}"
        limits = bp.BlendLimits(
            max_depth_mm=float(p["limit_depth_mm"]),
            max_length_mm=float(p["limit_length_mm"]),
            span_min=float(p["limit_span_min"]),
            span_max=float(p["limit_span_max"]),
            min_ratio=4.0,
        )
        span_len = d.get("span_length_mm")
        why = bp.check_limits(plan, limits, span_length_mm=float(span_len) if span_len else None)
        if why:
            return plan, "blend refused, outside the limits: " + "; ".join(why)
        return plan, ""

    def start_motion(self, q0: np.ndarray, feed0_mm: float) -> str:
        plan, why = self.make_plan()
        if plan is not None:
            self.bb.set("blend_plan", Report(plan.as_dict()))
        if why:
            return why
        assert plan is not None
        self.plan = plan
        key = str(self.params["defect_key"])
        self.frame = edge_frame(self.bb.get(key), self.world, self.arm)
        self._q_hold = q0.copy()
        self._feed = feed0_mm
        self._pass = 0
        self._queue: list[tuple[np.ndarray, float, np.ndarray]] = []
        self._cut: list[tuple[np.ndarray, list[tuple[np.ndarray, float, np.ndarray]]]] | None = None
        self._centres_done: list[np.ndarray] = []
        self._max_ik_err = 0.0
        # approach: feed straight along the tool's heading until the cutter's first targets
        # are level with the TCP (the last sections then reach them by bending)
        T = tcp_pose_base(self.arm, q0, feed0_mm)
        heading = T[:3, 0]
        targets = self.frame.to_base(self._pass_targets(plan.passes_mm[0]))
        # the approach ends with the cutter clear of the edge: its centre at v = -(r_c + clearance)
        rc = 0.5 * plan.cutter_diameter_mm
        clear_v = -(rc + float(self.params["approach_mm"]) + 0.2)
        hv = float(heading @ self.frame.v)
        v_now = float((T[:3, 3] - self.frame.origin) @ self.frame.v)
        # (a tool that does not look into the chord comes level with the cutter's nearest target)
        ahead = (clear_v - v_now) / hv if hv > 0.2 else float(np.min((targets - T[:3, 3]) @ heading))
        self._follower: TipFollower | None = None
        # the phase "approach" ends with the whole cut tracked (off the tick) before the spindle starts
        self.phase = "approach"
        if ahead > float(self.params["approach_min_mm"]):
            self._follower = make_follower(self.arm, self.params)
            self._follower.start(None, q0, feed0_mm)
            self._follower.extend_straight(heading, ahead)
            self.log("info", f"{self.name}: approaching {ahead:.2f} mm along the tool's heading")
        self.log(
            "info",
            f"{self.name}: blend planned: depth {plan.depth_mm:.3f} mm, length {plan.length_mm:.3f} mm, R {plan.radius_mm:.3f} mm, {len(plan.passes_mm)} passes",
        )
        return ""

    # the tip-follower's parameters for the approach (see tip_follow)
    def recording_now(self) -> bool:
        return self.phase == "approach"

    def _start_spindle(self) -> str:
        try:
            ack = self.link.spindle(True, float(self.params["rpm"]))
        except LinkError as exc:
            return f"pack link: could not start the spindle: {exc}"
        if not ack.ok:
            return f"the pack refused to start the spindle: {ack.error}"
        self.bb.set("spindle_rpm", float(self.params["rpm"]))
        self._t_spin = self.now()
        self.phase = "spinup"
        return ""

    # ---------------------------------------------------------------- passes (off the tick)
    def _pass_targets(self, depth_mm: float) -> np.ndarray:
        """Edge-frame (u, v) cutter-centre targets of one pass: lead-in, the arc, lead-out."""
        assert self.plan is not None
        uv = bp.cutter_centre_path(self.plan, depth_mm, step_mm=float(self.params["path_step_mm"]))
        a = float(self.params["approach_mm"])
        lead_in = uv[0] + np.array([0.0, -a])
        lead_out = uv[-1] + np.array([0.0, -a])
        return np.vstack([lead_in, uv, lead_out])

    def _plan_cut(self) -> str:
        """Track every pass and the way back with the machining IK before any of it moves.

        The tool frame held along the passes is the IK's :meth:`~skills.solvers.machining_ik
        .MachiningIK.cut_frame` for them: the frame the arm arrived in, its axis turned to the
        mean axis the cut asks for; the tool turns into it on the way to the first pass and back
        on the way back to the holding pose. Returns "" with the cut in ``self._cut``, or why
        the arm cannot follow it with the cutter's axis held (nothing of the cut is then sent).
        """
        assert self.plan is not None
        from skills.solvers.machining_ik import MachiningIK

        ik = MachiningIK(self.arm, self._q_hold)
        tool = tcp_pose_base(self.arm, self._q_hold, self._feed)
        frame_fk = forward_kinematics(self.arm, self._q_hold).tcp_pose[:3, :3]  # the solver works in the model's frame
        to_base = tool[:3, :3] @ frame_fk.T  # directions, model frame -> base frame
        hold_point = tool[:3, 3]
        step = float(self.params["path_step_mm"])
        tol = float(self.params["ik_tolerance_mm"])
        speed = float(self.params["cut_speed_mm_s"])
        n = len(self.plan.passes_mm)
        passes = [self.frame.to_base(self._pass_targets(d)) for d in self.plan.passes_mm]
        cut_frame = ik.cut_frame(base_to_fk(self.arm, np.vstack(passes), self._feed))
        turn = float(np.linalg.norm(rotation_vector(frame_fk.T @ cut_frame)))
        n_turn = max(1, int(np.ceil(turn / TURN_STEP_RAD)))  # updates to turn the tool by, at least
        last = hold_point.copy()
        cut: list[tuple[np.ndarray, list[tuple[np.ndarray, float, np.ndarray]]]] = []
        worst_axis = 0.0
        for k in range(n + 1):
            if k < n:
                way = _line(last, passes[k][0], step, n_turn if k == 0 else 1)[:-1]
                targets_base = np.vstack([way, passes[k]])
                frames = np.repeat(cut_frame[None], len(targets_base), axis=0)
                if k == 0:  # turn into the cut's frame on the way to the first pass
                    frames[: len(way)] = frames_between(frame_fk, cut_frame, len(way))
                what = f"pass {k + 1} of {n}"
            else:  # back to the holding point, the cutter clear of the edge, in a straight line, turning back
                targets_base = _line(last, hold_point, step, n_turn)
                frames = frames_between(cut_frame, frame_fk, len(targets_base))
                what = "the way back to the holding pose"
            path = ToolPath(base_to_fk(self.arm, targets_base, self._feed), frames)
            qs = [np.asarray(q, dtype=float).reshape(self.arm.n_sections, 2) for q in ik.track(path)]
            poses = [tcp_pose_base(self.arm, q, self._feed) for q in qs]
            errs = np.array([float(np.linalg.norm(P[:3, 3] - t)) for P, t in zip(poses, targets_base, strict=True)])
            planned = path.axes @ to_base.T
            tilt = np.array([float(np.arccos(np.clip(P[:3, 0] @ a, -1.0, 1.0))) for P, a in zip(poses, planned, strict=True)])
            self._max_ik_err = max(self._max_ik_err, float(errs.max()))
            worst_axis = max(worst_axis, float(tilt.max()))
            bad = np.flatnonzero((errs > tol) | (tilt > AXIS_TOLERANCE_RAD))
            if bad.size:
                i = int(bad[0])
                t = self.frame.to_edge(targets_base[i : i + 1])[0]
                return (
                    f"{what}: the arm cannot follow the cutter path within {tol:g} mm with the cutter's axis within "
                    f"{np.degrees(AXIS_TOLERANCE_RAD):g} deg of the planned one (off by {errs.max():.3f} mm and {np.degrees(tilt.max()):.2f} deg "
                    f"at worst, first at target {i + 1} of {len(qs)}: {t[0]:.2f} mm along the edge, {t[1]:.2f} mm into the chord); "
                    "nothing of the cut was sent: machine from a stand-off planned for the blend (plan_path target ... for=blend), "
                    "or reduce cleanup_margin_mm"
                )
            uv = self.frame.to_edge(targets_base)[:, :2]
            steps = []
            prev = last
            for q, t, c in zip(qs, targets_base, uv, strict=True):
                steps.append((q, float(np.linalg.norm(t - prev)) / speed, c))
                prev = t
            cut.append((targets_base, steps))
            last = targets_base[-1].copy()
        self._cut = cut
        self.log(
            "info",
            f"{self.name}: cutter path tracked with the tool axis turned {np.degrees(turn):.2f} deg from the arrival: "
            f"TCP within {self._max_ik_err:.4f} mm, axis within {np.degrees(worst_axis):.3f} deg of the planned one",
        )
        return ""

    def produce(self) -> StepResult | None:
        assert self.plan is not None
        if self.phase == "approach":
            if self._follower is not None:
                fs = self._follower.next()
                if fs is not None:
                    if not fs.ok:
                        return self.step_result(float(fs.insertion_mm), fs.q, f"approach to the edge failed: {fs.reason}")
                    self._q_hold = np.asarray(fs.q, dtype=float).reshape(self.arm.n_sections, 2)
                    self._feed = float(fs.insertion_mm)
                    return self.step_result(self._feed, self._q_hold, insertion_mm=self._feed)
            if self._cut is None:
                why = self._plan_cut()
                if why:
                    return self.step_result(self._feed, self._q_hold, why)
            return None
        if not self._queue:
            assert self._cut is not None  # planned at the end of the approach
            if self._pass >= len(self._cut):
                return None
            targets_base, steps = self._cut[self._pass]
            if self.events is not None and self._pass < len(self.plan.passes_mm):
                self.events.points(f"blend/pass_{self._pass + 1:02d}", targets_base, static=True)
            self._queue = list(reversed(steps))
            self._pass += 1
        q, dur, c = self._queue.pop()
        self._centres_done.append(c)
        return self.step_result(self._feed, q, min_duration_s=max(dur, 0.0))

    # ---------------------------------------------------------------- phases
    def motion_update(self) -> py_trees.common.Status:
        assert self.streamer is not None and self.plan is not None
        if self.phase == "approach":
            self.feedback_message = "approaching the edge"
            if self._producing or self._future is not None or not self.streamer.idle:
                return py_trees.common.Status.RUNNING
            if self.settled() == py_trees.common.Status.RUNNING:
                return py_trees.common.Status.RUNNING
            self._settle_since = None
            self.phase = "approached"
        if self.phase == "approached":
            why = self._start_spindle()
            if why:
                return self.fail(why)
            return py_trees.common.Status.RUNNING
        if self.phase == "spinup":
            tel = self.link.latest()
            rpm = float(tel.spindle_rpm) if tel is not None else 0.0
            target = float(self.params["rpm"])
            if abs(rpm - target) <= 0.05 * target:
                self.phase = "cutting"
                self._producing = True
                self.log("info", f"{self.name}: spindle at {rpm:.0f} rpm, cutting")
            elif self.now() - self._t_spin > 3.0 * float(self.arm.end_effector.spindle_spinup_s) + 2.0:
                return self.fail(f"the spindle reached {rpm:.0f} rpm, not {target:.0f} rpm")
            self.feedback_message = f"spindle {rpm:.0f} -> {target:.0f} rpm"
            return py_trees.common.Status.RUNNING
        if self.phase == "cutting":
            self.feedback_message = f"pass {min(self._pass, len(self.plan.passes_mm))}/{len(self.plan.passes_mm)}"
            if self._producing or self._future is not None or not self.streamer.idle:
                return py_trees.common.Status.RUNNING
            if self.settled() == py_trees.common.Status.RUNNING:
                return py_trees.common.Status.RUNNING
            self.phase = "spindown"
            self._spindle_off()
            self._t_spin = self.now()
            return py_trees.common.Status.RUNNING
        if self.phase == "respin":
            self.feedback_message = "spinning up again after the pause"
            return py_trees.common.Status.RUNNING
        if self.phase == "spindown":
            tel = self.link.latest()
            rpm = float(tel.spindle_rpm) if tel is not None else 0.0
            if rpm <= 50.0 or self.now() - self._t_spin > 3.0 * float(self.arm.end_effector.spindle_spinup_s) + 2.0:
                self._write_result()
                self.phase = "done"
                return py_trees.common.Status.SUCCESS
            return py_trees.common.Status.RUNNING
        return py_trees.common.Status.SUCCESS

    def _write_result(self) -> None:
        assert self.plan is not None
        rc = 0.5 * self.plan.cutter_diameter_mm
        u = np.linspace(-0.6 * self.plan.length_mm, 0.6 * self.plan.length_mm, 121)
        depth = envelope_depth_mm(np.array(self._centres_done), rc, u) if self._centres_done else np.zeros_like(u)
        err = bp.profile_error_mm(self.plan, u, depth)
        pd = self.plan.as_dict()
        # the headline first (the run summary shows the first ~100 characters)
        res = {k: pd[k] for k in ("depth_mm", "length_mm", "radius_mm", "ratio")}
        res["n_passes"] = pd["n_passes"]
        res.update({k: v for k, v in pd.items() if k not in res})
        res.update(
            {
                "passes_done": len(self.plan.passes_mm),
                "profile_u_mm": u.tolist(),
                "profile_depth_mm": depth.tolist(),
                "predicted_error_mm": err,
                "max_ik_error_mm": self._max_ik_err,
                "edge_origin_mm": self.frame.origin.tolist(),
                "edge_u": self.frame.u.tolist(),
                "edge_v": self.frame.v.tolist(),
            }
        )
        self.bb.set("blend_result", Report(res))
        self.log(
            "info",
            f"{self.name}: blend made: depth {self.plan.depth_mm:.3f} mm, length {self.plan.length_mm:.3f} mm, R {self.plan.radius_mm:.3f} mm",
        )

    def _spindle_off(self) -> None:
        try:
            self.link.spindle(False, 0.0)
        except LinkError as exc:
            self.log("error", f"{self.name}: could not stop the spindle: {exc}")
        self.bb.set("spindle_rpm", 0.0)

    def on_pause(self) -> None:
        super().on_pause()
        if self.phase in ("spinup", "cutting"):
            self._spindle_off()

    def on_resume(self) -> None:
        super().on_resume()
        if self.phase in ("spinup", "cutting"):
            # spin up again before cutting on
            try:
                self.link.spindle(True, float(self.params["rpm"]))
            except LinkError as exc:
                self.log("error", f"{self.name}: could not restart the spindle: {exc}")
            self.bb.set("spindle_rpm", float(self.params["rpm"]))
            if self.streamer is not None:
                self.streamer.pause()
            self.phase = "respin"
            self._t_spin = self.now()

    def update(self) -> py_trees.common.Status:
        if self.phase == "respin" and self.streamer is not None:
            tel = self.link.latest()
            rpm = float(tel.spindle_rpm) if tel is not None else 0.0
            target = float(self.params["rpm"])
            if abs(rpm - target) <= 0.05 * target:
                self.phase = "cutting"
                self.streamer.resume()
            elif self.now() - self._t_spin > 3.0 * float(self.arm.end_effector.spindle_spinup_s) + 2.0:
                return self.fail(f"after the pause the spindle reached {rpm:.0f} rpm, not {target:.0f} rpm")
        return super().update()

    def on_terminate(self, new_status: py_trees.common.Status) -> None:
        super().on_terminate(new_status)
        if self.phase in ("spinup", "cutting", "respin", "spindown") and self.link is not None:
            self._spindle_off()
