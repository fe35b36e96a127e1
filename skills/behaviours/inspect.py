"""The ``inspect`` skill: capture the tip's stereo pair and measure the leading-edge defect."""

from __future__ import annotations

import math
from concurrent.futures import Future
from typing import Any

import numpy as np
import py_trees

from skills.behaviours.approach import Approach, advance_to_standoff_mm, tip_heading
from skills.behaviours.base import Skill
from skills.behaviours.motion import FEED_KEY, Q_KEY, Report
from skills.behaviours.registry import Limit, Param, Result, register
from skills.behaviours.stereo import capture_pair, measure
from skills.models.arm import Arm
from skills.models.insertion import tcp_pose_base
from skills.pack.link import LinkError
from skills.pack.protocol import CameraFrame
from skills.world.cameras import camera_poses
from skills.world.measure import Defect

__all__ = ["Inspect", "DEFECT_FIELDS", "defect_record", "to_model_frame"]


def defect_record(d: Defect) -> dict[str, Any]:
    """A measured defect as plain numbers for the blackboard (``defect`` entry)."""
    out: dict[str, Any] = {
        "depth_mm": float(d.depth_mm),
        "length_mm": float(d.length_mm),
        "span_position": float(d.span_position),
        "uncertainty_mm": float(d.uncertainty_mm),
        "blade": d.blade,
        "centre_base_mm": [float(v) for v in d.centre_base_mm],
        "edge_point_mm": [float(v) for v in d.edge_point_mm],
        "span_dir": [float(v) for v in d.span_dir],
        "chord_dir": [float(v) for v in d.chord_dir],
        "span_length_mm": float(d.span_length_mm),
        "shape": d.shape,
        "kind": d.kind or "notch",
        "edge_offset_mm": float(d.edge_offset_mm),
    }
    if d.standoff_mm > 0.0:
        out["standoff_mm"] = float(d.standoff_mm)
    return out


#: the fields of the measurement ``inspect`` writes to ``{defect_key}`` (``defect_record`` and the
#: capture's feed and model-frame offset; ``standoff_mm`` when the measurement gives one)
DEFECT_FIELDS = (
    "depth_mm",
    "length_mm",
    "span_position",
    "uncertainty_mm",
    "blade",
    "centre_base_mm",
    "edge_point_mm",
    "span_dir",
    "chord_dir",
    "span_length_mm",
    "shape",
    "kind",
    "edge_offset_mm",
    "standoff_mm",
    "feed_mm",
    "camera_model_offset_mm",
    "tries",
    "approach_mm",
)

#: the parameters of inspect's re-approach when a measurement is too uncertain
APPROACH_PARAMS: tuple[Param, ...] = (
    Param(
        "max_tries",
        int,
        "measurements made before failing as too uncertain; each after the first from closer along the view axis",
        default=3,
        minimum=1,
        maximum=6,
    ),
    Param(
        "approach_standoff_mm",
        float,
        "stand-off along the view axis the cameras move to when a measurement is too uncertain, mm",
        unit="mm",
        default=10.0,
        minimum=5.0,
        maximum=40.0,
    ),
    Param(
        "approach_clearance_mm",
        float,
        "the arm stops short of coming closer than this to the engine while it approaches, mm",
        unit="mm",
        default=0.5,
        minimum=0.1,
        maximum=20.0,
    ),
)


@register(
    "inspect",
    params=(
        Param(
            "blade",
            str,
            "the blade in view, <row>/<index> of the world (for the blend's edge frame); empty: the measurement's",
            default="",
            names="blade",
        ),
        Param("left_camera", str, "name of the left camera of the stereo pair", default="left"),
        Param("right_camera", str, "name of the right camera of the stereo pair", default="right"),
        Param(
            "max_uncertainty_mm",
            float,
            "fail when the measurement is less certain than this, mm",
            unit="mm",
            default=0.05,
            minimum=0.001,
            maximum=5.0,
        ),
        Param(
            "min_depth_mm", float, "a notch shallower than this counts as no defect, mm", unit="mm", default=0.05, minimum=0.0, maximum=10.0
        ),
        Param(
            "capture_timeout_s",
            float,
            "time allowed for each capture, s (wall clock: the camera's own)",
            unit="s",
            default=5.0,
            minimum=0.1,
            maximum=60.0,
        ),
        Param("defect_key", str, "blackboard entry to write the measurement to", default="defect"),
        *APPROACH_PARAMS,
    ),
    writes=("{defect_key}", "defect_found", "q_cmd", "feed_cmd_mm", "insertion_record"),
    fields={"{defect_key}": DEFECT_FIELDS},
    example={"inspect": {"blade": "ipc_r1/00", "max_uncertainty_mm": 0.05}},
    results=(
        Result(
            "{defect_key}",
            "defect",
            "{kind} on {blade} at {span_position:.0%} of the span, {depth_mm:.2f} ± {uncertainty_mm:.2f} mm deep, {length_mm:.2f} mm long",
            (
                "blade",
                "kind",
                "span_position",
                "depth_mm",
                "length_mm",
                "uncertainty_mm",
                "shape",
                "standoff_mm",
                "feed_mm",
                "tries",
                "approach_mm",
            ),
            limits=(Limit("uncertainty_mm", "<=", "max_uncertainty_mm", "measurement uncertainty"),),
        ),
    ),
)
class Inspect(Skill):
    """Capture the stereo pair at the tip's stand-off and measure the leading-edge defect.

    Both images are captured off the tick (``link.capture``) and measured there
    (``skills.world.measure_defect``); the tick only waits for the result. The navigation
    before it brings the cameras to their stand-off. When a measurement is less certain than
    ``max_uncertainty_mm`` and the cameras stand further than ``approach_standoff_mm`` from the
    defect along their view axis, the tip advances straight along that axis to it
    (:class:`skills.behaviours.approach.Approach`: the body follows, every navigation guard
    holds, the arm stops short of ``approach_clearance_mm`` to the engine) and measures again,
    up to ``max_tries`` measurements in all.

    Reads: ``q_cmd``, ``feed_cmd_mm`` (where the arm is).
    Writes: ``{defect_key}`` (default ``defect``): {depth_mm, length_mm, span_position,
    uncertainty_mm, standoff_mm, feed_mm (the drum feed of the capture), blade, edge point and
    directions, tries (measurements made), approach_mm (how far the tip advanced), ...};
    ``defect_found`` (bool); after a re-approach ``q_cmd``, ``feed_cmd_mm`` and
    ``insertion_record`` (so ``retract`` backs out through it).
    Fails: a camera that does not answer (naming it), no world or no blade named, an edge
    that is not in view, no defect in view (or shallower than ``min_depth_mm``), a
    measurement still less certain than ``max_uncertainty_mm`` after ``max_tries`` (or from
    as close as the arm can come), or a re-approach stopped by a guard (naming it).
    """

    def __init__(self, name: str, **params: Any) -> None:
        super().__init__(name, **params)
        self._future: Future[tuple[CameraFrame, CameraFrame, Defect | None]] | None = None
        self._approach: Approach | None = None
        self._approaching = False
        self._tries = 0
        self._approach_mm = 0.0

    def setup(self, **kwargs: Any) -> None:
        """Take the links (see :class:`Skill`) and build the re-approach's motion with them."""
        super().setup(**kwargs)
        if self.arm is not None and int(self.params["max_tries"]) > 1:
            self._approach = Approach(f"{self.name}.approach", clearance_mm=float(self.params["approach_clearance_mm"]))
            self._approach.setup(**kwargs)

    def initialise(self) -> None:
        self.failure_reason = ""
        self._tries = 1
        self._approach_mm = 0.0
        self._approaching = False
        self._future = self.submit(self._work)

    def _work(self) -> tuple[CameraFrame, CameraFrame, Defect | None]:
        p = self.params
        if self.link is None:
            raise LinkError("no pack link: the executive passes it to skills in setup()")
        left, right = capture_pair(self.link, str(p["left_camera"]), str(p["right_camera"]), float(p["capture_timeout_s"]))
        return left, right, measure(left, right, self.world, str(p["blade"]))

    def update(self) -> py_trees.common.Status:
        if self._approaching:
            return self._approach_update()
        fut = self._future
        if fut is None:
            return self.fail("internal: no measurement under way")
        if not fut.done():
            self.feedback_message = "capturing and measuring"
            return py_trees.common.Status.RUNNING
        self._future = None
        try:
            left, right, d = fut.result()
        except LinkError as exc:
            self.bb.set("defect_found", False)
            return self.fail(f"camera: {exc}")
        except Exception as exc:  # noqa: BLE001 - a measurement that cannot be made is a failure with its reason
            self.bb.set("defect_found", False)
            return self.fail(f"measurement failed: {type(exc).__name__}: {exc}")
        if self.events is not None:
            self.events.image(str(self.params["left_camera"]), left)
            self.events.image(str(self.params["right_camera"]), right)
        p = self.params
        if d is None or float(d.depth_mm) < float(p["min_depth_mm"]):
            self.bb.set("defect_found", False)
            depth = "" if d is None else f" (deepest {float(d.depth_mm):.3f} mm < {p['min_depth_mm']:g} mm)"
            return self.fail(f"no defect found on the leading edge in view{depth}")
        unc = float(d.uncertainty_mm)
        if not math.isfinite(unc) or unc > float(p["max_uncertainty_mm"]):
            why_not = self._start_approach(left, d)
            if not why_not:
                return py_trees.common.Status.RUNNING
            self.bb.set("defect_found", False)
            return self.fail(
                f"measurement too uncertain: +-{unc:.3f} mm > {p['max_uncertainty_mm']:g} mm (move closer or improve lighting, then inspect again)"
                f"; {why_not}"
            )
        rec = defect_record(d)
        rec["tries"] = self._tries
        rec["approach_mm"] = self._approach_mm
        if self.bb.exists(FEED_KEY) and self.bb.get(FEED_KEY) is not None:
            rec["feed_mm"] = float(self.bb.get(FEED_KEY))  # where the cameras were: verify_blend comes back here
            if self.bb.exists(Q_KEY) and self.bb.get(Q_KEY) is not None and self.arm is not None:
                to_model_frame(rec, self.arm, np.asarray(self.bb.get(Q_KEY), dtype=float), rec["feed_mm"], left)
        self.bb.set(str(p["defect_key"]), Report(rec))
        self.bb.set("defect_found", True)
        msg = f"defect: depth {rec['depth_mm']:.3f} mm, length {rec['length_mm']:.3f} mm at span {rec['span_position']:.3f}, +-{unc:.3f} mm"
        self.log("info", f"{self.name}: {msg}")
        self.feedback_message = msg
        return py_trees.common.Status.SUCCESS

    def _start_approach(self, left: CameraFrame, d: Defect) -> str:
        """Start moving closer along the view axis for another measurement; "" once started,
        else why the measurement stands (the tries used, no stand-off measured, already close)."""
        p = self.params
        n = self._tries
        tried = f"{n} measurement{'s' if n > 1 else ''}"
        if n >= int(p["max_tries"]) or self._approach is None or self.arm is None:
            return f"{tried} (max_tries {int(p['max_tries'])})"
        if float(d.standoff_mm) <= 0.0:
            return f"{tried}; no stand-off measured to approach from"
        if not all(self.bb.exists(k) and self.bb.get(k) is not None for k in (Q_KEY, FEED_KEY)):
            return f"{tried}; the arm's configuration is not known (q_cmd), so it cannot approach"
        pose = np.asarray(left.pose, dtype=float).reshape(4, 4)
        adv = advance_to_standoff_mm(pose, np.asarray(d.centre_base_mm, dtype=float), float(p["approach_standoff_mm"]))
        if adv < 0.5:
            return f"{tried}, the last from {float(d.standoff_mm):.1f} mm: already within approach_standoff_mm {float(p['approach_standoff_mm']):g} mm"
        q = np.asarray(self.bb.get(Q_KEY), dtype=float)
        self._approach.aim(tip_heading(self.arm, q, float(self.bb.get(FEED_KEY))), adv)
        self._approaching = True
        self._approach_mm += adv
        msg = f"{self.name}: +-{float(d.uncertainty_mm):.3f} mm from {float(d.standoff_mm):.1f} mm; moving {adv:.1f} mm closer along the view axis"
        self.log("info", msg)
        self.feedback_message = msg
        return ""

    def _approach_update(self) -> py_trees.common.Status:
        """Tick the re-approach; when it is done, measure again from there."""
        ap = self._approach
        assert ap is not None
        ap.tick_once()
        if ap.status == py_trees.common.Status.RUNNING:
            self.feedback_message = ap.feedback_message
            return py_trees.common.Status.RUNNING
        self._approaching = False
        if ap.status != py_trees.common.Status.SUCCESS:
            self.bb.set("defect_found", False)
            return self.fail(f"re-approach for a closer measurement stopped: {ap.failure_reason or ap.feedback_message}")
        self._tries += 1
        self._future = self.submit(self._work)
        return py_trees.common.Status.RUNNING

    def terminate(self, new_status: py_trees.common.Status) -> None:
        if self._future is not None:
            self._future.cancel()
            self._future = None
        if self._approaching and self._approach is not None:
            self._approach.stop(py_trees.common.Status.INVALID)
            self._approaching = False

    def on_pause(self) -> None:
        """Hold a re-approach where it is."""
        if self._approaching and self._approach is not None:
            self._approach.on_pause()

    def on_resume(self) -> None:
        """Carry a re-approach on."""
        if self._approaching and self._approach is not None:
            self._approach.on_resume()


def to_model_frame(rec: dict[str, Any], arm: Arm, q: np.ndarray, feed_mm: float, left: CameraFrame) -> None:
    """Re-express the measured edge relative to where the arm's model puts the camera.

    The measurement is made in the camera's frame and reported in the base frame through the
    pose the pack gives with the image; the blend is machined through the arm's model. Moving
    the edge by (model camera pose) x (reported camera pose)^-1 makes the cut relative to the
    camera, as visual servoing does, so an error of the model's absolute pose cancels. A
    camera the robot file does not place (neither ``left`` nor ``right``) keeps the pack's pose.
    """
    model_poses = camera_poses(tcp_pose_base(arm, q, feed_mm), arm.end_effector.cameras)
    if left.camera not in model_poses:
        return
    C_rep = np.asarray(left.pose, dtype=float).reshape(4, 4)
    M = model_poses[left.camera] @ np.linalg.inv(C_rep)
    for k in ("edge_point_mm", "centre_base_mm"):
        p = np.asarray(rec[k], dtype=float)
        moved = M[:3, :3] @ p + M[:3, 3]
        if k == "edge_point_mm":
            rec["camera_model_offset_mm"] = float(np.linalg.norm(moved - p))
        rec[k] = moved.tolist()
    for k in ("span_dir", "chord_dir"):
        rec[k] = (M[:3, :3] @ np.asarray(rec[k], dtype=float)).tolist()
