"""The ``tip_follow`` skill: navigate the arm along a path, its body following its tip."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import py_trees

from skills.behaviours.motion import RECORD_KEY, Report, SteppedMotionSkill, StepResult, as_q, clearance_guard
from skills.behaviours.registry import Limit, Param, Result, register
from skills.behaviours.stereo import capture_pair, measure
from skills.models.arm import Arm
from skills.models.drum import exit_transform
from skills.models.insertion import base_to_fk, tcp_pose_base
from skills.pack.link import LinkError
from skills.pack.protocol import CameraFrame
from skills.world.cameras import camera_poses
from skills.world.measure import Defect, MeasurementError
from skills.world.model import World

if TYPE_CHECKING:
    from skills.solvers.tip_follower import FollowStep, TipFollower

__all__ = ["TipFollow", "HEADING_KEY", "NAVIGATION_FIELDS", "make_follower"]

#: where the endoscope keeps the tip heading (unit vector, base frame)
HEADING_KEY = "endoscope_heading"

#: the fields of the ``navigation`` entry tip_follow and endoscope write (their step statistics)
NAVIGATION_FIELDS = (
    "steps",
    "feed_mm",
    "max_drift_mm",
    "max_tip_error_mm",
    "min_clearance_mm",
    "arrival_error_mm",
    "arrival_corrected_mm",
    "arrival_corrections",
)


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
        Param(
            "register_blade",
            str,
            "on arrival, register this blade (<row>/<index>, its notch in view) in the tip cameras and move the tool "
            "(the TCP, with the tip stage) until they see it where the path put it (empty: no camera correction)",
            default="",
            names="blade",
        ),
        Param(
            "register_tolerance_mm",
            float,
            "stop correcting when the cameras put the tool this close to its target, mm",
            unit="mm",
            default=0.05,
            minimum=0.005,
            maximum=5.0,
        ),
        Param(
            "register_max_mm",
            float,
            "fail when the cameras put the tool further than this from its target (the wrong blade in view?), mm",
            unit="mm",
            default=15.0,
            minimum=0.1,
            maximum=50.0,
        ),
        Param("register_iterations", int, "camera corrections at most (each: capture, measure, move)", default=4, minimum=1, maximum=10),
        Param("left_camera", str, "name of the left camera of the stereo pair", default="left"),
        Param("right_camera", str, "name of the right camera of the stereo pair", default="right"),
        Param("capture_timeout_s", float, "time allowed for each capture, s", unit="s", default=5.0, minimum=0.1, maximum=60.0),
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
    With ``register_blade``, on arrival the tip cameras register that blade (its leading edge
    and notch, measured as ``inspect`` does) and the tool is moved with the tip stage (the last
    three sections, ``skills.solvers.machining_ik.MachiningIK``) until the cameras put the TCP
    within ``register_tolerance_mm`` of where the path put it, relative to the blade: the arm
    as built ends its path millimetres from where the model puts it, the cameras see where. With
    the notch not in view there is nothing to register the blade by: a warning, no correction.

    Reads: ``q_cmd``, ``feed_cmd_mm`` (the arm's commanded state), ``endoscope_heading``
    (heading mode only), ``{path_key}`` (planned-path mode: the entry ``plan_path`` wrote,
    whose ``points_mm`` is the path from the guide exit).
    Writes: ``q_cmd``, ``feed_cmd_mm``; appends each step (feed_mm, q) to
    ``insertion_record`` (for ``retract``); ``navigation``: {steps, feed_mm, max_drift_mm,
    max_tip_error_mm, min_clearance_mm}, with ``register_blade`` also arrival_error_mm (the
    cameras' first look), arrival_corrected_mm (their last) and arrival_corrections.
    Fails: no path given (or more than one source), a path file that does not load, a step
    whose drift, tip error or clearance is out of bounds (naming the section and surface),
    the solver's own failure, a tension over the bound, or a pack fault; with
    ``register_blade``, a camera that does not answer, the cameras putting
    the tool more than ``register_max_mm`` off, or a correction the tip stage cannot make.
    """

    records = True
    #: steps solved ahead of the pack (the solver shares the GIL with the tick loop)
    lookahead = 4

    def __init__(self, name: str, **params: Any) -> None:
        super().__init__(name, **params)
        self.bb.register_key(key="navigation", access=py_trees.common.Access.WRITE)
        self.bb.register_key(key=HEADING_KEY, access=py_trees.common.Access.READ)
        self.tension_fraction = float(self.params["tension_fraction"])
        #: the path being followed (points from the guide exit, base frame; None in heading mode)
        self.path_mm: np.ndarray | None = None
        #: ``following`` the path, then ``correcting`` the arrival with the cameras, then ``done``
        self.phase = "following"
        #: where the model put the tip's last step: its feed (mm) and its TCP (base frame, mm)
        self.arrival_feed_mm: float | None = None
        self.arrival_tcp_mm: np.ndarray | None = None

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
        self.phase = "following"
        self.path_mm, self.arrival_feed_mm, self.arrival_tcp_mm = None, None, None
        self._last_step: tuple[float, np.ndarray] = (feed0_mm, q0)
        pts, why = self._path_points(q0, feed0_mm)
        if why:
            return why
        self.path_mm = None if pts is None else np.asarray(pts, dtype=float)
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
            feed, q = self._last_step
            self.arrival_feed_mm = feed
            self.arrival_tcp_mm = tcp_pose_base(self.arm, q, feed)[:3, 3].copy()
            return None
        res = self.check_follow_step(fs)
        if not res.reason:
            self._last_step = (res.feed_mm, res.q)
        return res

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
        if self.phase == "correcting":
            return self._correcting()
        status = super().motion_update()
        self.feedback_message = f"insertion {self._stats['feed_mm']:.1f} mm, drift {self.last_metrics.get('drift_mm', 0.0):.2f} mm"
        if status == py_trees.common.Status.SUCCESS and self.phase == "following" and self.params.get("register_blade"):
            self.phase = "correcting"  # arrived: the cameras correct where the tool is
            self._corr_future = None
            self._corrections = 0
            self._settle_since = None
            return py_trees.common.Status.RUNNING
        if status == py_trees.common.Status.SUCCESS:
            self.phase = "done"
        return status

    # ---------------------------------------------------------------- the camera correction on arrival
    def _correcting(self) -> py_trees.common.Status:
        """Capture, register the blade, and move the tool until the cameras put it on its target."""
        assert self.streamer is not None
        self.feedback_message = f"registering {self.params['register_blade']} in the cameras ({self._corrections} corrections)"
        if not self.streamer.idle or self.settled() == py_trees.common.Status.RUNNING:
            return py_trees.common.Status.RUNNING
        fut = getattr(self, "_corr_future", None)
        if fut is None:
            feed, q = self._last_step
            self._corr_future = self.submit(self._correction_work, feed, np.asarray(q, dtype=float).copy())
            return py_trees.common.Status.RUNNING
        if not fut.done():
            return py_trees.common.Status.RUNNING
        self._corr_future = None
        try:
            left, right, corr = fut.result()
        except LinkError as exc:
            return self.fail(f"camera: {exc}")
        except Exception as exc:  # noqa: BLE001 - the correction's own failure, with its reason
            return self.fail(f"the camera correction on arrival failed: {type(exc).__name__}: {exc}")
        if self.events is not None:
            self.events.image(str(self.params["left_camera"]), left)
            self.events.image(str(self.params["right_camera"]), right)
        if corr is None:  # nothing to register by: the tool stays where tip-following left it
            self.log(
                "warn",
                f"{self.name}: the notch of {self.params['register_blade']} is not in view on arrival: no camera correction "
                f"({self._corrections} made)",
            )
            self.phase = "done"
            return py_trees.common.Status.SUCCESS
        err = float(corr.error_mm)
        st = self._stats
        st.setdefault("arrival_error_mm", err)  # the first look: where tip-following left the tool
        st["arrival_corrected_mm"] = err  # the last: where the corrections left it
        st["arrival_corrections"] = self._corrections
        self.bb.set("navigation", Report(st))
        self.log("info", f"{self.name}: the cameras put the tool {err:.3f} mm from its target ({self._corrections} corrections)")
        if err > float(self.params["register_max_mm"]):
            return self.fail(
                f"the cameras put the tool {err:.2f} mm from its target, more than the {self.params['register_max_mm']:g} mm "
                f"the camera correction may move it: is {self.params['register_blade']} the blade in view?"
            )
        if err <= float(self.params["register_tolerance_mm"]) or self._corrections >= int(self.params["register_iterations"]):
            if err > float(self.params["register_tolerance_mm"]):
                self.log("warn", f"{self.name}: after {self._corrections} corrections the tool is still {err:.3f} mm from its target")
            self.phase = "done"
            return py_trees.common.Status.SUCCESS
        if corr.q is None:
            return self.fail(f"the tool cannot be moved onto its target at {corr.feed_mm:.1f} mm of feed: {corr.reason}")
        self._corrections += 1
        self._last_step = (corr.feed_mm, corr.q)
        self.streamer.push(self.waypoint(corr.feed_mm, corr.q))
        if self.records and self.bb.exists(RECORD_KEY) and self.bb.get(RECORD_KEY):
            rec = self.bb.get(RECORD_KEY)
            rec[-1] = (corr.feed_mm, corr.q.copy())  # retract and verify come back to the corrected pose
        self._settle_since = None
        return py_trees.common.Status.RUNNING

    def _correction_work(self, feed_mm: float, q: np.ndarray) -> tuple[Any, Any, ArrivalCorrection | None]:
        """Off the tick: capture the pair, register the blade, solve the tool's corrected pose."""
        p = self.params
        if self.link is None:
            raise LinkError("no pack link: the executive passes it to skills in setup()")
        if self.world is None:
            raise ValueError("no world model: the camera correction needs the blade's nominal geometry")
        left, right = capture_pair(self.link, str(p["left_camera"]), str(p["right_camera"]), float(p["capture_timeout_s"]))
        try:
            d = measure(left, right, self.world, str(p["register_blade"]))
        except MeasurementError:  # the edge is not in view either
            d = None
        if d is None:
            return left, right, None
        assert self.arrival_tcp_mm is not None
        return left, right, arrival_correction(self.arm, self.world, d, left, q, feed_mm, self.arrival_tcp_mm)


#: the camera correction's tip stage may leave the TCP this far from where it was asked to go
MAX_SOLVER_MISS_MM = 0.05


@dataclass(frozen=True)
class ArrivalCorrection:
    """What the cameras say of the tool on arrival, and where to move it.

    Attributes:
        error_mm: how far the tool (TCP) is from its target, as the cameras place it.
        feed_mm: the feed (unchanged by the correction).
        q: the configuration that puts the tip where the cameras want it (None: none found).
        reason: why not, when ``q`` is None.
        target_model_mm: that TCP position in the model's base frame.
    """

    error_mm: float
    feed_mm: float
    q: np.ndarray | None
    reason: str = ""
    target_model_mm: np.ndarray | None = None


def registration(world: World, d: Defect, left: CameraFrame, model_left_pose: np.ndarray) -> np.ndarray:
    """The rigid transform (4x4) that takes a point of the nominal world to where the model must
    put it for it to sit, relative to the blade the cameras measured, where the nominal world has
    it: the measured blade as the model's camera would see it.

    The measurement (``d``, from the pair whose left frame is ``left``) is made in the frame of the
    pose the pack gives with the images and moved to the model's camera pose (``model_left_pose``,
    base frame: :func:`skills.behaviours.inspect.to_model_frame`'s transform), and the measured
    leading edge at the notch (the edge line less its silhouette offset) against the world's
    nominal leading edge at the defect (the measured span position when the world has no defect
    on that blade) adds the blade's own offset.
    """
    M = np.asarray(model_left_pose, dtype=float) @ np.linalg.inv(np.asarray(left.pose, dtype=float).reshape(4, 4))
    chord = np.asarray(d.chord_dir, dtype=float)
    p_le = np.asarray(d.edge_point_mm, dtype=float) - float(d.edge_offset_mm) * chord / np.linalg.norm(chord)
    on_blade = [x for x in world.defects if x.blade == d.blade]
    span = on_blade[0].span_position if on_blade else float(d.span_position)
    p_nom = np.asarray(world.edge_frame(d.blade, span, base=True), dtype=float)[:3, 3]
    shift = np.eye(4)
    shift[:3, 3] = p_le - p_nom
    return M @ shift


def arrival_correction(
    arm: Arm, world: World, d: Defect, left: CameraFrame, q: np.ndarray, feed_mm: float, target_mm: np.ndarray
) -> ArrivalCorrection:
    """Where the cameras put the tool (the TCP, where the cameras and the cutter are) of
    configuration ``q`` at ``feed_mm`` against its target (``target_mm``, base frame: where the
    model put it at the path's end), and the configuration that corrects it: the blade registered
    (:func:`registration`), the model's TCP target is the target so transformed, and the tip
    stage (the last three sections, ``skills.solvers.machining_ik.MachiningIK``) moves the TCP
    there in a straight line while the rest of the arm holds."""
    from skills.solvers.machining_ik import MachiningIK  # CasADi: imported when a correction is made

    G = registration(world, d, left, camera_poses(tcp_pose_base(arm, q, feed_mm), arm.end_effector.cameras)[left.camera])
    tcp = tcp_pose_base(arm, q, feed_mm)[:3, 3]
    Gi = np.linalg.inv(G)
    seen = Gi[:3, :3] @ tcp + Gi[:3, 3]
    err = float(np.linalg.norm(seen - target_mm))
    want = G[:3, :3] @ np.asarray(target_mm, dtype=float) + G[:3, 3]
    n = max(2, int(np.ceil(float(np.linalg.norm(want - tcp)) / 0.1)) + 1)
    line = tcp + np.linspace(0.0, 1.0, n)[:, None] * (want - tcp)
    qs = MachiningIK(arm, q).track(base_to_fk(arm, line, feed_mm))
    q_new = np.asarray(qs[-1], dtype=float).reshape(arm.n_sections, 2)
    miss = float(np.linalg.norm(tcp_pose_base(arm, q_new, feed_mm)[:3, 3] - want))
    if miss > MAX_SOLVER_MISS_MM:
        return ArrivalCorrection(err, feed_mm, None, f"the tip stage cannot move the TCP there: it stays {miss:.2f} mm off", want)
    return ArrivalCorrection(err, feed_mm, q_new, "", want)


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
