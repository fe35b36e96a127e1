"""The ``endoscope`` skill: the operator steers the tip heading; the arm advances straight; the body follows."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import py_trees

from skills.behaviours.motion import StepResult, clearance_guard
from skills.behaviours.registry import Param, register
from skills.behaviours.tip_follow import (
    HEADING_KEY,
    NAVIGATION_FIELDS,
    NAVIGATION_GUARDS,
    NAVIGATION_RESULT,
    TipFollow,
    make_follower,
)

__all__ = ["Endoscope", "NUDGE_KEY", "apply_nudge"]

#: the executive writes remote nudges here: {"yaw_rad", "pitch_rad", "seq"}, None once consumed
NUDGE_KEY = "endoscope_nudge"


def apply_nudge(heading: np.ndarray, yaw_rad: float, pitch_rad: float) -> np.ndarray:
    """Turn a unit heading by ``yaw_rad`` about the base +z, then ``pitch_rad`` about its own
    horizontal axis z x heading (the base +y when looking along +x; right-handed, so a
    positive pitch turns a +x heading toward -z, as ``onwing remote nudge --pitch-deg``)."""
    h = np.asarray(heading, dtype=float)
    h = h / np.linalg.norm(h)
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    h = np.array([c * h[0] - s * h[1], s * h[0] + c * h[1], h[2]])
    k = np.cross([0.0, 0.0, 1.0], h)
    if np.linalg.norm(k) < 1e-9:  # looking straight up or down: pitch about base y
        k = np.array([0.0, 1.0, 0.0])
    k = k / np.linalg.norm(k)
    h = h * math.cos(pitch_rad) + np.cross(k, h) * math.sin(pitch_rad) + k * float(k @ h) * (1.0 - math.cos(pitch_rad))
    return h / np.linalg.norm(h)


@register(
    "endoscope",
    params=(
        Param("length_mm", float, "total length to advance, mm", unit="mm", minimum=0.0, maximum=1300.0),
        Param(
            "advance_mm",
            float,
            "length of each straight advance; nudges take effect at the next one, mm",
            unit="mm",
            default=10.0,
            minimum=1.0,
            maximum=200.0,
        ),
        Param(
            "max_nudge_deg",
            float,
            "largest heading change one nudge makes, per axis: a larger nudge is clipped to it "
            "(`onwing remote nudge` answers with the angles applied), deg",
            unit="deg",
            default=15.0,
            minimum=0.1,
            maximum=20.0,
        ),
        *NAVIGATION_GUARDS,
    ),
    reads=("endoscope_nudge",),
    writes=("q_cmd", "feed_cmd_mm", "insertion_record", "navigation", "endoscope_heading", "endoscope_nudge"),
    fields={"navigation": NAVIGATION_FIELDS},
    example={"endoscope": {"length_mm": 200.0, "advance_mm": 10.0}},
    results=(NAVIGATION_RESULT,),
)
class Endoscope(TipFollow):
    """Endoscope mode: advance straight along a heading the operator steers with remote nudges.

    The arm advances ``length_mm`` in straight pieces of ``advance_mm`` from the tip along
    the current heading (initially the tip's own heading); the tip-following solver makes the
    body follow the tip's path. An operator's ``onwing remote nudge --yaw-deg .. --pitch-deg ..``
    reaches the blackboard as ``endoscope_nudge``; the skill consumes it (sets it back to
    None), turns the heading (yaw about the base +z, pitch about its horizontal axis, as
    ``apply_nudge`` says) and the next straight piece
    follows it. The same guards as ``tip_follow`` apply to every step.

    Reads: ``q_cmd``, ``feed_cmd_mm``, ``endoscope_nudge``, ``endoscope_heading`` (if set,
    the heading to start with).
    Writes: ``q_cmd``, ``feed_cmd_mm``, ``insertion_record``, ``navigation``,
    ``endoscope_heading`` (unit vector, base frame), ``endoscope_nudge`` (None once used).
    Fails: as ``tip_follow`` (drift, tip error, clearance before contact, tension, solver,
    pack), or a nudge that is not {yaw_rad, pitch_rad} numbers.
    """

    def __init__(self, name: str, **params: Any) -> None:
        params.setdefault("path_file", "")
        params.setdefault("shape_deg", None)
        params.setdefault("heading", True)
        super().__init__(name, **params)
        self.bb.register_key(key=NUDGE_KEY, access=py_trees.common.Access.WRITE)
        self.bb.register_key(key=HEADING_KEY, access=py_trees.common.Access.WRITE)
        self.n_nudges = 0

    def start_motion(self, q0: np.ndarray, feed0_mm: float) -> str:
        from skills.models.kinematics import forward_kinematics

        self._guard = clearance_guard(self.world, self.arm)
        self._stats = {"steps": 0, "feed_mm": feed0_mm, "max_drift_mm": 0.0, "max_tip_error_mm": 0.0, "min_clearance_mm": math.inf}
        if self.bb.exists(HEADING_KEY) and self.bb.get(HEADING_KEY) is not None:
            h = np.asarray(self.bb.get(HEADING_KEY), dtype=float).reshape(3)
        else:
            # the tip's heading in the ideal insertion model (uncoil and tip-following cancel the exit error)
            h = forward_kinematics(self.arm, q0).tip_pose[:3, 0]
        self.heading = h / np.linalg.norm(h)
        self.bb.set(HEADING_KEY, self.heading.copy())
        self._advanced = 0.0
        self._target = float(self.params["length_mm"])
        self._follower = make_follower(self.arm, self.params)
        self._follower.start(None, q0, feed0_mm)
        return ""

    def _take_nudge(self) -> str:
        """Apply a pending nudge to the heading (on the tick)."""
        if not self.bb.exists(NUDGE_KEY):
            return ""
        n = self.bb.get(NUDGE_KEY)
        if n is None:
            return ""
        try:
            if not isinstance(n, dict):
                raise TypeError(type(n).__name__)
            yaw, pitch = float(n.get("yaw_rad", 0.0)), float(n.get("pitch_rad", 0.0))
        except (TypeError, ValueError):
            return f"a nudge must carry yaw_rad and pitch_rad numbers, got {n!r}"
        self.bb.set(NUDGE_KEY, None)
        if not (math.isfinite(yaw) and math.isfinite(pitch)):
            return f"a nudge must be finite, got yaw {yaw}, pitch {pitch}"
        lim = math.radians(float(self.params["max_nudge_deg"]))
        yaw, pitch = max(-lim, min(lim, yaw)), max(-lim, min(lim, pitch))
        self.heading = apply_nudge(self.heading, yaw, pitch)
        self.bb.set(HEADING_KEY, self.heading.copy())
        self.n_nudges += 1
        self.log("info", f"{self.name}: nudged by yaw {math.degrees(yaw):.1f} deg, pitch {math.degrees(pitch):.1f} deg")
        return ""

    def produce(self) -> StepResult | None:
        fs = self._follower.next()
        while fs is None:
            if self._advanced >= self._target - 1e-9:
                return None
            seg = min(float(self.params["advance_mm"]), self._target - self._advanced)
            self._follower.extend_straight(self.heading.copy(), seg)
            self._advanced += seg
            fs = self._follower.next()
        return self.check_follow_step(fs)

    def update(self) -> py_trees.common.Status:
        why = self._take_nudge() if not self._start_error else ""
        if why:
            return self.fail(why)
        return super().update()
