"""The ``spindle`` skill: switch the end-effector's spindle and wait until it is at speed."""

from __future__ import annotations

import contextlib

import py_trees

from skills.behaviours.base import Skill
from skills.behaviours.registry import Param, register
from skills.pack.link import LinkError

__all__ = ["SpindleSkill", "SPINDLE_KEY"]

SPINDLE_KEY = "spindle_rpm"


@register(
    "spindle",
    params=(
        Param("on", bool, "true: spin up; false: stop", default=True),
        Param(
            "rpm",
            float,
            "spindle speed, rpm",
            unit="rpm",
            default=8000.0,
            minimum=0.0,
            maximum=100000.0,
            robot_max="end_effector.spindle_max_rpm",
        ),
        Param("tolerance", float, "at speed when within this fraction of the target", default=0.05, minimum=0.001, maximum=0.5),
        Param(
            "timeout_s",
            float,
            "fail if not at speed within this time, s (mission time)",
            unit="s",
            default=10.0,
            minimum=0.1,
            maximum=120.0,
        ),
    ),
    writes=("spindle_rpm",),
    example={"spindle": {"on": True, "rpm": 8000}},
)
class SpindleSkill(Skill):
    """Switch the spindle on at ``rpm`` (or off) and wait until the telemetry shows it at speed.

    Reads: nothing (the pack's telemetry).
    Writes: ``spindle_rpm`` (the commanded speed, 0 when off).
    Fails: ``rpm`` above the end-effector's limit, the pack refuses, or the spindle does not
    reach speed (or stop) within ``timeout_s``. Halted while spinning up: the spindle stops.
    """

    def initialise(self) -> None:
        self.failure_reason = ""
        self._err = ""
        on = bool(self.params["on"])
        rpm = float(self.params["rpm"]) if on else 0.0
        self._target = rpm
        self._deadline = self.now() + float(self.params["timeout_s"])
        if self.arm is not None and rpm > self.arm.end_effector.spindle_max_rpm:
            self._err = f"{rpm:g} rpm is above the spindle's limit of {self.arm.end_effector.spindle_max_rpm:g} rpm"
            return
        try:
            ack = self.link.spindle(on, rpm)
            if not ack.ok:
                self._err = f"the pack refused the spindle command: {ack.error}"
        except LinkError as exc:
            self._err = f"pack link: {exc}"
        self.bb.set(SPINDLE_KEY, rpm)

    def update(self) -> py_trees.common.Status:
        if self._err:
            return self.fail(self._err)
        tel = self.link.latest()
        actual = float(tel.spindle_rpm) if tel is not None else 0.0
        tol = float(self.params["tolerance"])
        if (self._target == 0.0 and actual <= 50.0) or (self._target > 0.0 and abs(actual - self._target) <= tol * self._target):
            return py_trees.common.Status.SUCCESS
        if self.now() > self._deadline:
            return self.fail(f"spindle at {actual:.0f} rpm, not {self._target:.0f} rpm, after {self.params['timeout_s']:g} s")
        self.feedback_message = f"spindle {actual:.0f} -> {self._target:.0f} rpm"
        return py_trees.common.Status.RUNNING

    def terminate(self, new_status: py_trees.common.Status) -> None:
        was_running = self.status == py_trees.common.Status.RUNNING
        if was_running and new_status == py_trees.common.Status.INVALID and self._target > 0.0 and self.link is not None:
            with contextlib.suppress(LinkError):
                self.link.spindle(False, 0.0)
