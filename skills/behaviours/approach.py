"""A straight move of the tip along its view axis, for a skill that must see closer (``inspect``).

Not a mission skill of its own: :class:`Approach` is the ``tip_follow`` motion along the body's
own path extended straight, run by ``inspect`` between two measurements when the first is too uncertain. The tip
advances straight along its heading (the cameras' optical axis, ``skills.world.cameras``) by a
given length and the body follows it with the same guards as a navigation (drift, tip error,
clearance to the engine before contact, tensions, pack faults). Every step is appended to
``insertion_record``, so ``retract`` backs out through it. It does not write ``navigation``:
that stays the result of the navigation that brought the arm in.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import py_trees

from skills.behaviours.motion import SteppedMotionSkill, clearance_guard
from skills.behaviours.tip_follow import TipFollow, make_follower
from skills.models.arm import Arm
from skills.models.insertion import exposed_backbone, tcp_pose_base

__all__ = ["Approach", "advance_to_standoff_mm", "body_path", "tip_heading"]


def tip_heading(arm: Arm, q: np.ndarray, feed_mm: float) -> np.ndarray:
    """The tip's heading (unit vector, base frame) in the insertion model, the coil's exit error
    included: the TCP's x, which is the tip cameras' optical axis."""
    h = np.asarray(tcp_pose_base(arm, np.asarray(q, dtype=float), float(feed_mm))[:3, 0], dtype=float)
    return h / np.linalg.norm(h)


def body_path(arm: Arm, q: np.ndarray, feed_mm: float) -> np.ndarray:
    """The path the body lies on now (N, 3), base frame from the guide exit to the tip disk: the
    exposed backbone of ``q`` at ``feed_mm`` with the coil's exit error, as the tip-follower
    places the arm. (``path_from_configuration`` gives it without the exit error: deep in the
    engine that is ~10 mm off, and the first step would jump there.)"""
    pts = exposed_backbone(arm, np.asarray(q, dtype=float), float(feed_mm))[0]
    return np.vstack([np.zeros(3), pts])


def advance_to_standoff_mm(camera_pose_base: np.ndarray, target_base_mm: np.ndarray, standoff_mm: float) -> float:
    """How far the camera must move along its optical axis (its pose's z) to stand ``standoff_mm``
    in front of ``target_base_mm`` along that axis (negative: it is already closer)."""
    C = np.asarray(camera_pose_base, dtype=float).reshape(4, 4)
    along = float((np.asarray(target_base_mm, dtype=float).reshape(3) - C[:3, 3]) @ C[:3, 2])
    return along - float(standoff_mm)


class Approach(TipFollow):
    """Advance the tip straight along ``heading`` by ``length_mm`` (see the module docstring).

    Built by the skill that runs it (``Approach(name, heading_vec=..., length_mm=..., ...)`` with
    ``tip_follow``'s guards) and set up with the same links; ticked by that skill.
    """

    def __init__(self, name: str, **params: Any) -> None:
        self._heading = np.zeros(3)
        super().__init__(name, **{"path_file": "", "shape_deg": None, "heading": True, "path_key": "", **params})

    def aim(self, heading: np.ndarray, length_mm: float) -> None:
        """Set the next move: ``length_mm`` along ``heading`` (base frame)."""
        h = np.asarray(heading, dtype=float).reshape(3)
        n = float(np.linalg.norm(h))
        if not (math.isfinite(n) and n > 1e-9) or not (math.isfinite(length_mm) and length_mm > 0.0):
            raise ValueError(f"an approach needs a heading and a positive length (got {h.tolist()}, {length_mm} mm)")
        self._heading = h / n
        self.params["length_mm"] = float(length_mm)

    def start_motion(self, q0: np.ndarray, feed0_mm: float) -> str:
        length = float(self.params["length_mm"])
        if length <= 0.0 or not np.any(self._heading):
            return "internal: the approach was not aimed"
        if self.arm is None:
            return "no arm model: the executive passes it to skills in setup()"
        self._guard = clearance_guard(self.world, self.arm)
        self._stats = {"steps": 0, "feed_mm": feed0_mm, "max_drift_mm": 0.0, "max_tip_error_mm": 0.0, "min_clearance_mm": math.inf}
        self._follower = make_follower(self.arm, self.params)
        self._follower.start(body_path(self.arm, q0, feed0_mm), q0, feed0_mm)
        self._follower.extend_straight(self._heading.copy(), length)
        return ""

    def motion_update(self) -> py_trees.common.Status:
        status = SteppedMotionSkill.motion_update(self)
        self.feedback_message = f"approaching: insertion {self._stats['feed_mm']:.1f} mm"
        return status

    @property
    def stats(self) -> dict[str, float]:
        """The move's step statistics (steps, feed_mm, max_drift_mm, max_tip_error_mm, min_clearance_mm)."""
        return dict(getattr(self, "_stats", {}))
