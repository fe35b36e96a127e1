"""Mission time: the pack's clock, in lockstep, realtime or accelerated (xN) simulation.

The tree ticks at a fixed rate on mission time, so a ``timeout`` of 30 s or a ``wait`` of
2 s means the same in every clock mode:

- ``lockstep``: the pack's simulated time advances only when the executive asks
  (``link.advance(tick period)`` once per tick); mission time is the pack time the last
  advance reported. Nothing moves between ticks, so the run is exactly repeatable and as
  fast as the CPUs allow.
- ``realtime`` / ``xN``: the pack runs its own clock (N times faster than the wall for
  ``xN``); the loop paces ticks at ``period / N`` of wall time and mission time is the
  pack's time from its latest frame.

Time spent paused does not count (:meth:`MissionClock.pause` / :meth:`MissionClock.resume`),
so a timeout around a paused skill resumes with the time it had left.
"""

from __future__ import annotations

import re
import time
from collections.abc import Callable

__all__ = ["MissionClock", "parse_clock_mode"]


def parse_clock_mode(text: str) -> tuple[str, float]:
    """``lockstep`` | ``realtime`` | ``xN`` -> (mode, speed factor).

    Raises:
        ValueError: naming the accepted forms.
    """
    t = str(text).strip().lower()
    if t == "lockstep":
        return "lockstep", 0.0
    if t == "realtime":
        return "realtime", 1.0
    m = re.fullmatch(r"x(\d+(\.\d+)?)", t)
    if m and 0.0 < float(m.group(1)) <= 1000.0:
        return f"x{m.group(1)}", float(m.group(1))
    raise ValueError(f"clock {text!r}: use lockstep, realtime or xN (N a speed factor in (0, 1000], e.g. x4)")


class MissionClock:
    """Mission time and the tick schedule (implements :class:`skills.pack.link.ClockLike`).

    Args:
        mode: ``lockstep``, ``realtime`` or ``xN``.
        tick_hz: tick rate on mission time.
        source: callable giving the pack's current time, s (None while unknown). Without
            a source (tests) lockstep time is the ticks counted, realtime the wall clock
            times the factor.
        wall: the wall clock (injectable for tests), s.
        sleep: the sleep function (injectable for tests).
    """

    def __init__(
        self,
        mode: str = "lockstep",
        tick_hz: float = 50.0,
        source: Callable[[], float | None] | None = None,
        *,
        wall: Callable[[], float] = time.monotonic,
        sleep: Callable[[float], None] = time.sleep,
    ) -> None:
        self.mode, self.factor = parse_clock_mode(mode)
        if not 0.0 < tick_hz <= 10000.0:
            raise ValueError(f"tick_hz {tick_hz} out of range (0, 10000]")
        self.tick_hz = float(tick_hz)
        self._source = source
        self._wall = wall
        self._sleep = sleep
        self._wall0 = wall()
        self._own_s = 0.0  # lockstep time without a source: advanced per tick
        self._paused_at: float | None = None  # raw time when paused
        self._paused_total_s = 0.0
        self._next_wall = self._wall0
        self.late_ticks = 0

    @property
    def lockstep(self) -> bool:
        """True in lockstep mode."""
        return self.mode == "lockstep"

    @property
    def tick_period_s(self) -> float:
        """Period of the tick loop on mission time, s."""
        return 1.0 / self.tick_hz

    def raw(self) -> float:
        """The pack's time (or the stand-in), s, pauses included."""
        t = self._source() if self._source is not None else None
        if t is not None:
            return float(t)
        if self.lockstep:
            return self._own_s
        return (self._wall() - self._wall0) * self.factor

    def now(self) -> float:
        """Mission time, s: pack time minus the time spent paused."""
        if self._paused_at is not None:
            return self._paused_at - self._paused_total_s
        return self.raw() - self._paused_total_s

    def advanced(self, dt_s: float) -> None:
        """Lockstep without a source: count ``dt_s`` of mission time."""
        self._own_s += dt_s

    def pause(self) -> None:
        """Freeze mission time."""
        if self._paused_at is None:
            self._paused_at = self.raw()

    def resume(self) -> None:
        """Continue mission time from where it froze; re-anchor the wall schedule."""
        if self._paused_at is not None:
            self._paused_total_s += max(0.0, self.raw() - self._paused_at)
            self._paused_at = None
        self._next_wall = self._wall()

    @property
    def paused(self) -> bool:
        """True while frozen."""
        return self._paused_at is not None

    def wait_next_tick(self) -> float:
        """Realtime/xN: sleep until the next tick's wall deadline; returns the lateness, s.

        A loop more than one period late re-anchors (it does not try to catch up in a burst).
        In lockstep it returns at once (the pack's advance paces the loop).
        """
        if self.lockstep:
            return 0.0
        period_wall = self.tick_period_s / self.factor
        self._next_wall += period_wall
        now = self._wall()
        delay = self._next_wall - now
        if delay > 0:
            self._sleep(delay)
            return 0.0
        if -delay > period_wall:
            self.late_ticks += 1
            self._next_wall = now
        return -delay
