"""The ``retract`` skill: leave the engine along the recorded insertion, spindle off."""

from __future__ import annotations

from typing import Any

import numpy as np
import py_trees

from skills.behaviours.motion import RECORD_KEY, ReplaySkill, Waypoint
from skills.behaviours.registry import Param, register
from skills.pack.link import LinkError

__all__ = ["Retract", "reverse_record"]


def reverse_record(record: list[tuple[float, np.ndarray]], feed_now_mm: float, to_feed_mm: float) -> list[tuple[float, np.ndarray]]:
    """The recorded (feed, q) steps behind ``feed_now_mm``, newest first, down to ``to_feed_mm``."""
    out = [(float(f), np.asarray(q, dtype=float)) for f, q in record if float(f) < feed_now_mm - 1e-9 and float(f) >= to_feed_mm - 1e-9]
    out.sort(key=lambda fq: -fq[0])
    return out


@register(
    "retract",
    params=(
        Param(
            "to_feed_mm",
            float,
            "feed to retract to (0: tip back at the guide exit), mm",
            unit="mm",
            default=0.0,
            minimum=0.0,
            maximum=1300.0,
        ),
        Param("feed_speed_mm_s", float, "drum speed (0: the drum's feed speed), mm/s", unit="mm/s", default=0.0, minimum=0.0, maximum=20.0),
    ),
    writes=("q_cmd", "feed_cmd_mm", "insertion_record", "spindle_rpm"),
    example={"retract": {}},
)
class Retract(ReplaySkill):
    """Switch the spindle off and back the arm out along the recorded insertion.

    Each (feed, q) that ``uncoil``, ``tip_follow``, ``endoscope`` and ``blend`` recorded is
    visited in reverse, so the body retraces exactly the shapes it took on the way in (each
    of which passed the clearance and drift guards then); the first move goes from the
    present shape to the last recorded one at the same feed (after machining: the tool
    sections back to their holding pose). The record is trimmed as the arm backs out, so a
    retract that is interrupted and run again starts where it stopped. Works from wherever
    the arm is along the record (after a failure part-way in too).

    Reads: ``q_cmd``, ``feed_cmd_mm``, ``insertion_record``.
    Writes: ``q_cmd``, ``feed_cmd_mm``, ``insertion_record`` (trimmed), ``spindle_rpm`` (0).
    Fails: no insertion record while the arm is out and bent (recover by hand: nothing
    safe to retrace), the pack refuses the spindle stop or a setpoint, or a pack fault.
    """

    def __init__(self, name: str, **params: Any) -> None:
        super().__init__(name, **params)
        self.bb.register_key(key=RECORD_KEY, access=py_trees.common.Access.WRITE)
        self.bb.register_key(key="spindle_rpm", access=py_trees.common.Access.WRITE)
        self._trimmed_at: Waypoint | None = None

    def streamer_options(self) -> dict[str, Any]:
        v = float(self.params["feed_speed_mm_s"])
        return {"feed_speed_mm_s": v} if v > 0 else {}

    def start_motion(self, q0: np.ndarray, feed0_mm: float) -> str:
        try:
            ack = self.link.spindle(False, 0.0)
            if not ack.ok:
                return f"the pack refused to stop the spindle: {ack.error}"
        except LinkError as exc:
            return f"pack link: could not stop the spindle: {exc}"
        self.bb.set("spindle_rpm", 0.0)
        to = float(self.params["to_feed_mm"])
        record = self.bb.get(RECORD_KEY) if self.bb.exists(RECORD_KEY) else None
        if not record:
            if np.max(np.abs(q0)) > 1e-6 and feed0_mm > to:
                return "no insertion record and the arm is bent: nothing safe to retrace (recover along the journal)"
            record = [(to, np.zeros_like(q0))]
        self._queue = reverse_record(list(record), feed0_mm, to)
        if not self._queue or self._queue[-1][0] > to + 1e-6:
            self._queue.append((to, self._queue[-1][1] if self._queue else q0))
        self._i = 0
        self._trimmed_at = None
        return ""

    def motion_update(self) -> py_trees.common.Status:
        assert self.streamer is not None
        # trim the record to what is still ahead of the arm (once per waypoint reached: the
        # record is in insertion order, so the steps passed are at its end)
        if self.streamer.reached is not self._trimmed_at and self.bb.exists(RECORD_KEY) and self.bb.get(RECORD_KEY):
            self._trimmed_at = self.streamer.reached
            feed_reached = self.streamer.reached.feed_mm
            rec = self.bb.get(RECORD_KEY)
            while rec and rec[-1][0] > feed_reached + 1e-9:
                rec.pop()
            if any(f > feed_reached + 1e-9 for f, _q in rec):  # not in insertion order (edited by hand): filter it all
                rec[:] = [(f, q) for f, q in rec if f <= feed_reached + 1e-9]
        _s, feed = self.streamer.current()
        self.feedback_message = f"retracting, feed {feed:.1f} mm"
        return super().motion_update()
