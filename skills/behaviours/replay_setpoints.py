"""The ``replay_setpoints`` skill: send recorded setpoints back to the pack, one per tick, under a guard.

``onwing recover`` runs it as a one-skill tree under the executive: it gives it the journal's
retract order (the setpoints the run sent, reversed; :func:`executive.recovery.retract_order`)
and a guard that bounds the measured body's drift from the way-in path
(:class:`executive.recovery.DriftGuard`). The setpoints go out exactly as recorded (spools and
drum feed, one per tick, so at the rate they were sent), not re-derived from configurations:
the arm retraces the motor positions it took on the way in.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from typing import Any, Protocol, runtime_checkable

import py_trees

from skills.behaviours.base import Skill
from skills.behaviours.registry import Param, register
from skills.pack.link import LinkError
from skills.pack.protocol import N_SPOOLS, Telemetry

__all__ = ["ReplaySetpoints", "RecordedSetpoints", "ReplayGuard", "SETPOINTS_KEY", "GUARD_KEY", "REACH_TOL_MM"]

#: default blackboard entries: the setpoints to send and the guard (recover fills both)
SETPOINTS_KEY = "replay_setpoints"
GUARD_KEY = "replay_guard"

#: the last setpoint is reached when the drum and every spool are this close to it, mm
REACH_TOL_MM = 0.5


class RecordedSetpoints(list):  # type: ignore[type-arg]
    """Setpoints to send, in order: (spools_mm (24,), drum_feed_mm) pairs.

    A plain list with a short ``repr`` (the executive renders the blackboard every tick).
    """

    def __repr__(self) -> str:
        if not self:
            return "RecordedSetpoints(empty)"
        return f"RecordedSetpoints({len(self)}, feed {float(self[0][1]):.1f}..{float(self[-1][1]):.1f} mm)"


@runtime_checkable
class ReplayGuard(Protocol):
    """A check of the pack's telemetry while setpoints are replayed (recover: the drift from the way in)."""

    #: the name its value is logged under (``drift_mm``)
    metric: str

    def check(self, telemetry: Telemetry) -> tuple[float, str]:
        """(the value checked, the reason to stop or "")."""
        ...


def _setpoints(value: object, key: str) -> tuple[list[tuple[list[float], float]], str]:
    """The setpoints in a blackboard value, checked: (setpoints, "") or ([], what is wrong)."""
    if not isinstance(value, Sequence) or isinstance(value, str) or not value:
        return [], f"no setpoints to replay in {key!r} (give a list of (spools_mm, drum_feed_mm) pairs)"
    out: list[tuple[list[float], float]] = []
    for i, item in enumerate(value):
        try:
            spools, feed = item
            sp = [float(x) for x in spools]
            f = float(feed)
        except (TypeError, ValueError):
            return [], f"{key}[{i}] is not a (spools_mm, drum_feed_mm) pair"
        if len(sp) != N_SPOOLS or not all(math.isfinite(x) for x in sp) or not math.isfinite(f):
            return [], f"{key}[{i}] needs {N_SPOOLS} finite spool positions and a finite feed, mm"
        out.append((sp, f))
    return out, ""


@register(
    "replay_setpoints",
    params=(
        Param(
            "setpoints_key",
            str,
            "blackboard entry with the setpoints to send: (spools_mm, drum_feed_mm) pairs, in order",
            default=SETPOINTS_KEY,
        ),
        Param("guard_key", str, "blackboard entry with the guard to check (empty: none)", default=""),
        Param(
            "guard_every",
            int,
            "check the guard before every this many setpoints (and every tick at the end)",
            default=5,
            minimum=1,
            maximum=10000,
        ),
        Param(
            "settle_timeout_s",
            float,
            "wall time the pack has to reach the last setpoint after it went out, s",
            unit="s",
            default=120.0,
            minimum=0.0,
            maximum=3600.0,
        ),
    ),
    reads=("{setpoints_key}", "{guard_key}"),
    example={"replay_setpoints": {"setpoints_key": SETPOINTS_KEY}},
)
class ReplaySetpoints(Skill):
    """Send recorded setpoints (spools and drum feed) to the pack one per tick, in order, then wait
    until the pack has reached the last one.

    ``onwing recover`` runs it to take the arm out along the journal; a guard on the blackboard
    (recover's: the measured body's drift from the way-in path) is checked on the newest
    telemetry before the first setpoint, every ``guard_every`` setpoints after it, and every
    tick while the pack reaches the last one: when it gives a reason the skill fails with it
    (the executive then holds the arm). The setpoints are sent as recorded, not re-derived.

    Reads: ``{setpoints_key}`` (a list of (spools_mm (24,), drum_feed_mm) pairs), ``{guard_key}``.
    Writes: nothing.
    Fails: no or malformed setpoints, the guard's reason, the pack refuses a setpoint or cannot
    be reached, or the last setpoint is not reached within ``settle_timeout_s`` (wall time).
    """

    def __init__(self, name: str, **params: Any) -> None:
        super().__init__(name, **params)
        self._todo: list[tuple[list[float], float]] = []
        self._guard: ReplayGuard | None = None
        self._sent = 0
        self._start_error = ""
        self._settle_wall: float | None = None
        self._paused_wall: float | None = None
        self.last_metrics: dict[str, float] = {}
        #: the largest value the guard gave (-inf before its first check)
        self.max_guard_value = -math.inf

    def initialise(self) -> None:
        """Take the setpoints and the guard from the blackboard."""
        self.failure_reason = ""
        self.feedback_message = ""
        self._sent = 0
        self._settle_wall = None
        self._paused_wall = None
        self.last_metrics = {}
        key = str(self.params["setpoints_key"])
        self._todo, self._start_error = _setpoints(self.bb.get(key) if self.bb.exists(key) else None, key)
        self._guard = None
        gkey = str(self.params["guard_key"])
        if gkey and not self._start_error:
            g = self.bb.get(gkey) if self.bb.exists(gkey) else None
            if isinstance(g, ReplayGuard):
                self._guard = g
            else:
                self._start_error = f"{gkey!r} holds no guard (an object with a metric name and check(telemetry))"

    def _check_guard(self, tel: Telemetry | None) -> str:
        """The guard's reason to stop on ``tel`` ("" without a guard or telemetry); logs its value."""
        if self._guard is None or tel is None:
            return ""
        value, why = self._guard.check(tel)
        self.max_guard_value = max(self.max_guard_value, float(value))
        self.last_metrics = {self._guard.metric: float(value)}
        if self.events is not None:
            self.events.scalar(self._guard.metric, float(value))
        return why

    def update(self) -> py_trees.common.Status:
        """Send the next setpoint (or wait at the last), after the guard where it is due."""
        if self._start_error:
            return self.fail(self._start_error)
        try:
            tel = self.link.latest()
            if self._sent < len(self._todo):
                return self._send(tel)
            return self._settle(tel)
        except LinkError as exc:
            return self.fail(str(exc))
        except Exception as exc:  # noqa: BLE001 - never raise out of update
            return self.fail(f"{type(exc).__name__}: {exc}")

    def _send(self, tel: Telemetry | None) -> py_trees.common.Status:
        if self._sent % int(self.params["guard_every"]) == 0:
            why = self._check_guard(tel)
            if why:
                return self.fail(why)
        spools, feed = self._todo[self._sent]
        ack = self.link.setpoint(spools, feed)
        if not ack.ok:
            return self.fail(f"the pack refused the setpoint: {ack.error}")
        self._sent += 1
        self.feedback_message = f"setpoint {self._sent} of {len(self._todo)}, feed {feed:.1f} mm"
        return py_trees.common.Status.RUNNING

    def _settle(self, tel: Telemetry | None) -> py_trees.common.Status:
        if self._settle_wall is None:
            self._settle_wall = time.monotonic()
        spools, feed = self._todo[-1]
        if tel is not None and _reached(tel, spools, feed):
            why = self._check_guard(tel)
            return self.fail(why) if why else py_trees.common.Status.SUCCESS
        why = self._check_guard(tel)
        if why:
            return self.fail(why)
        limit = float(self.params["settle_timeout_s"])
        if time.monotonic() - self._settle_wall > limit:
            return self.fail(f"the arm did not reach feed {feed:.1f} mm within {limit:g} s")
        self.feedback_message = f"waiting for the pack to reach feed {feed:.1f} mm"
        return py_trees.common.Status.RUNNING

    def on_pause(self) -> None:
        """Time paused does not count against ``settle_timeout_s``."""
        self._paused_wall = time.monotonic()

    def on_resume(self) -> None:
        """Carry on with the next setpoint (the pack held the last one meanwhile)."""
        if self._paused_wall is not None and self._settle_wall is not None:
            self._settle_wall += time.monotonic() - self._paused_wall
        self._paused_wall = None


def _reached(tel: Telemetry, spools_mm: Sequence[float], feed_mm: float) -> bool:
    """True when the measured drum feed and every spool are within :data:`REACH_TOL_MM` of the setpoint."""
    if abs(tel.drum_feed_mm - feed_mm) >= REACH_TOL_MM:
        return False
    return max(abs(a - b) for a, b in zip(tel.spool_pos_mm, spools_mm, strict=False)) < REACH_TOL_MM
