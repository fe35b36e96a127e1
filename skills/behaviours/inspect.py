"""The ``inspect`` skill: capture the tip's stereo pair and measure the leading-edge defect."""

from __future__ import annotations

import math
from concurrent.futures import Future
from typing import Any

import numpy as np
import py_trees

from skills.behaviours.base import Skill
from skills.behaviours.motion import FEED_KEY, Q_KEY, Report
from skills.behaviours.registry import Limit, Param, Result, register
from skills.models.arm import Arm
from skills.models.insertion import tcp_pose_base
from skills.pack.link import LinkError, PackLinkLike
from skills.pack.protocol import CameraFrame
from skills.world.cameras import camera_poses
from skills.world.measure import Defect, measure_defect
from skills.world.model import World

__all__ = ["Inspect", "DEFECT_FIELDS", "capture_pair", "defect_record", "measure"]


def capture_pair(link: PackLinkLike, left: str, right: str, timeout_s: float) -> tuple[CameraFrame, CameraFrame]:
    """Capture both cameras (blocking: run it off the tick)."""
    return link.capture(left, timeout_s), link.capture(right, timeout_s)


def measure(left: CameraFrame, right: CameraFrame, world: World | None, blade: str) -> Defect | None:
    """The world's stereo measurement of the blade's leading edge (``skills.world.measure_defect``).

    Returns the measured defect, or None when the edge shows none.
    """
    if world is None:
        raise ValueError("no world model: the measurement needs the blade's nominal geometry (give the mission a world)")
    if not blade:
        raise ValueError("name the blade in view (blade: <row>/<index>)")
    d = measure_defect(left, right, world=world, blade=blade)
    return d if d.found else None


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
    "edge_offset_mm",
    "standoff_mm",
    "feed_mm",
    "camera_model_offset_mm",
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
    ),
    writes=("{defect_key}", "defect_found"),
    fields={"{defect_key}": DEFECT_FIELDS},
    example={"inspect": {"blade": "ipc_r1/00", "max_uncertainty_mm": 0.05}},
    results=(
        Result(
            "{defect_key}",
            "defect",
            "notch on {blade} at {span_position:.0%} of the span, {depth_mm:.2f} ± {uncertainty_mm:.2f} mm deep, {length_mm:.2f} mm long",
            ("blade", "span_position", "depth_mm", "length_mm", "uncertainty_mm", "shape", "standoff_mm", "feed_mm"),
            limits=(Limit("uncertainty_mm", "<=", "max_uncertainty_mm", "measurement uncertainty"),),
        ),
    ),
)
class Inspect(Skill):
    """Capture the stereo pair at the tip's stand-off and measure the leading-edge defect.

    Both images are captured off the tick (``link.capture``) and measured there
    (``skills.world.measure_defect``); the tick only waits for the result. The arm is not
    moved: the navigation before it brings the cameras to their stand-off.

    Reads: nothing (the pack's cameras).
    Writes: ``{defect_key}`` (default ``defect``): {depth_mm, length_mm, span_position,
    uncertainty_mm, standoff_mm, feed_mm (the drum feed of the capture), blade, edge point and
    directions, ...}; ``defect_found`` (bool).
    Fails: a camera that does not answer (naming it), no world or no blade named, an edge
    that is not in view, no defect in view (or shallower than ``min_depth_mm``), or a
    measurement less certain than ``max_uncertainty_mm``.
    """

    def __init__(self, name: str, **params: Any) -> None:
        super().__init__(name, **params)
        self._future: Future[tuple[CameraFrame, CameraFrame, Defect | None]] | None = None
        for k in (FEED_KEY, Q_KEY):
            self.bb.register_key(key=k, access=py_trees.common.Access.READ)

    def initialise(self) -> None:
        self.failure_reason = ""
        self._future = self.submit(self._work)

    def _work(self) -> tuple[CameraFrame, CameraFrame, Defect | None]:
        p = self.params
        if self.link is None:
            raise LinkError("no pack link: the executive passes it to skills in setup()")
        left, right = capture_pair(self.link, str(p["left_camera"]), str(p["right_camera"]), float(p["capture_timeout_s"]))
        return left, right, measure(left, right, self.world, str(p["blade"]))

    def update(self) -> py_trees.common.Status:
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
            self.bb.set("defect_found", False)
            return self.fail(
                f"measurement too uncertain: +-{unc:.3f} mm > {p['max_uncertainty_mm']:g} mm (move closer or improve lighting, then inspect again)"
            )
        rec = defect_record(d)
        if self.bb.exists(FEED_KEY) and self.bb.get(FEED_KEY) is not None:
            rec["feed_mm"] = float(self.bb.get(FEED_KEY))  # where the cameras were: verify_blend comes back here
            if self.bb.exists(Q_KEY) and self.bb.get(Q_KEY) is not None and self.arm is not None:
                _to_model_frame(rec, self.arm, np.asarray(self.bb.get(Q_KEY), dtype=float), rec["feed_mm"], left)
        self.bb.set(str(p["defect_key"]), Report(rec))
        self.bb.set("defect_found", True)
        msg = f"defect: depth {rec['depth_mm']:.3f} mm, length {rec['length_mm']:.3f} mm at span {rec['span_position']:.3f}, +-{unc:.3f} mm"
        self.log("info", f"{self.name}: {msg}")
        self.feedback_message = msg
        return py_trees.common.Status.SUCCESS

    def terminate(self, new_status: py_trees.common.Status) -> None:
        if self._future is not None:
            self._future.cancel()
            self._future = None


def _to_model_frame(rec: dict[str, Any], arm: Arm, q: np.ndarray, feed_mm: float, left: CameraFrame) -> None:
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
