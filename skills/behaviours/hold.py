"""The ``hold`` skill: keep the arm where it is commanded for a while."""

from __future__ import annotations

import numpy as np
import py_trees

from skills.behaviours.motion import MotionSkill
from skills.behaviours.registry import Param, register

__all__ = ["Hold"]


@register(
    "hold",
    params=(Param("duration_s", float, "how long to hold, s (mission time)", unit="s", default=1.0, minimum=0.0, maximum=3600.0),),
    writes=("q_cmd", "feed_cmd_mm"),
    example={"hold": {"duration_s": 2.0}},
)
class Hold(MotionSkill):
    """Hold the arm at its commanded configuration and feed for ``duration_s`` of mission time.

    Re-sends the commanded setpoint every tick (so the pack's position loops hold it).

    Reads: ``q_cmd``, ``feed_cmd_mm`` (or the pack's telemetry when unset).
    Writes: ``q_cmd``, ``feed_cmd_mm`` (unchanged).
    Fails: the pack refuses the setpoint, reports a fault or e-stop, or a cable is over tension.
    """

    def start_motion(self, q0: np.ndarray, feed0_mm: float) -> str:
        self._until = self.now() + float(self.params["duration_s"])
        return ""

    def motion_update(self) -> py_trees.common.Status:
        if self.now() >= self._until - 1e-9:
            return py_trees.common.Status.SUCCESS
        self.feedback_message = f"holding, {self._until - self.now():.1f} s left"
        return py_trees.common.Status.RUNNING
