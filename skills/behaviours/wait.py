"""The ``wait`` skill: wait on the mission clock (the pack's time, not the wall clock)."""

from __future__ import annotations

import py_trees

from skills.behaviours.base import Skill
from skills.behaviours.registry import Param, register

__all__ = ["Wait"]


@register(
    "wait",
    params=(
        Param(
            "duration_s",
            float,
            "time to wait from the skill's start, s (mission time)",
            unit="s",
            default=0.0,
            minimum=0.0,
            maximum=86400.0,
        ),
        Param("until_s", float, "or wait until this mission time, s (0: not used)", unit="s", default=0.0, minimum=0.0, maximum=86400.0),
    ),
    example={"wait": {"duration_s": 5.0}},
)
class Wait(Skill):
    """Wait ``duration_s`` of mission time (or until mission time ``until_s``) without moving.

    Mission time is the clock the executive gives (the pack's simulated or real time), so a
    lockstep simulation waits in simulated seconds, and a paused mission does not count.

    Reads: nothing. Writes: nothing.
    Fails: never (a missing clock counts as time 0, which ends a wait of 0 s at once).
    """

    def initialise(self) -> None:
        self.failure_reason = ""
        until = float(self.params["until_s"])
        self._until = until if until > 0.0 else self.now() + float(self.params["duration_s"])

    def update(self) -> py_trees.common.Status:
        left = self._until - self.now()
        if left <= 1e-9:
            return py_trees.common.Status.SUCCESS
        self.feedback_message = f"waiting, {left:.1f} s left"
        return py_trees.common.Status.RUNNING
