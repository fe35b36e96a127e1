"""The safety layer: checked on every tick, above the mission tree, paused or not.

:class:`SafetyMonitor` looks at the pack link and its newest telemetry and returns the reason
to stop, or None:

- pack gone: its liveliness token is absent (the process died or the network dropped);
- pack fault or e-stop: the pack's state says so (with the pack's own reasons, and the
  e-stop's reason text from ``Telemetry.estop_reason``);
- a cable's tension over the robot file's ``cable.tension_limit_n``;
- telemetry stale: frames stopped (or lag) while the link stays up. The lag is measured on
  simulated time (the pack time of the last ack, e.g. ``advance`` or a heartbeat, minus the
  newest frame's time); in realtime/xN also on the wall clock (frames stopped altogether).

What happens then (halt the tree, spindle off, hold the arm, end the run with the reason)
is the tick loop's job (:mod:`executive.runner`); this module only decides.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

from skills.pack.link import TickLinkLike

__all__ = ["SafetyLimits", "SafetyMonitor"]


@dataclass(frozen=True)
class SafetyLimits:
    """Limits the safety layer enforces.

    Attributes:
        tension_limit_n: highest cable tension allowed, N (None: not checked).
        stale_after_s: telemetry older than this (mission seconds) stops the run.
        min_stale_wall_s: floor on the wall-clock threshold (realtime/xN), s: it catches a pack
            whose every message stopped (frozen process) on a loaded machine without false
            alarms; telemetry that stops while the pack still answers is caught on sim time.
        delivery_grace_wall_s: in lockstep, how long (wall) frames the pack has already
            published may take to reach the subscriber before they count as stale.
    """

    tension_limit_n: float | None = None
    stale_after_s: float = 0.2
    min_stale_wall_s: float = 0.25
    delivery_grace_wall_s: float = 0.25


class SafetyMonitor:
    """Decides, each tick, whether the run must stop.

    Args:
        limits: the limits.
        lockstep: True if the clock is lockstep (staleness on sim time).
        factor: the clock's speed factor (realtime 1, xN N).
    """

    def __init__(self, limits: SafetyLimits, *, lockstep: bool, factor: float = 1.0) -> None:
        self.limits = limits
        self.lockstep = lockstep
        self.factor = factor if factor > 0 else 1.0

    def check(self, link: TickLinkLike) -> str | None:
        """The reason to stop now, or None if all is well."""
        if not link.alive():
            return "pack gone: its liveliness token disappeared (process died or network lost)"
        t = link.latest()
        if t is None:
            return "no telemetry from the pack"
        if t.state == "estop":
            why = [r for r in (t.estop_reason, *t.faults) if r]
            return "e-stop: " + ("; ".join(why) if why else "the pack is e-stopped (no reason given)")
        if t.state == "fault":
            return "pack fault: " + ("; ".join(t.faults) if t.faults else "the pack reports a fault")
        lim = self.limits.tension_limit_n
        if lim is not None and t.tension_n:
            i = max(range(len(t.tension_n)), key=lambda k: t.tension_n[k])
            if t.tension_n[i] > lim:
                return f"tension over limit: cable {i} at {t.tension_n[i]:.1f} N (limit {lim:g} N)"
        lag = link.telemetry_lag(self.lockstep)
        if lag is not None:
            if self.lockstep:
                if lag > self.limits.stale_after_s:
                    # frames the pack has published may still be on their way to the
                    # subscriber (a loaded machine starves its callback thread): in lockstep
                    # time stands still meanwhile, so give them a bounded moment to arrive
                    lag = self._after_grace(link.telemetry_lag, self.limits.stale_after_s)
                if lag > self.limits.stale_after_s:
                    return f"telemetry stale: the newest frame is {lag * 1000:.0f} ms of sim time old while the link is up"
            else:
                sim_lag = link.telemetry_sim_lag()
                if sim_lag is not None and sim_lag > self.limits.stale_after_s:
                    return f"telemetry stale: the pack's clock is {sim_lag * 1000:.0f} ms ahead of its newest frame while the link is up"
                thr = max(self.limits.stale_after_s / self.factor, self.limits.min_stale_wall_s)
                if lag > thr:
                    return f"telemetry stale: no frame for {lag * 1000:.0f} ms (wall) while the link is up"
        return None

    def _after_grace(self, lag_now: Any, threshold: float) -> float:
        """Poll ``lag_now(True)`` (lockstep lag) for up to ``delivery_grace_wall_s``; the last value (s)."""
        deadline = time.monotonic() + self.limits.delivery_grace_wall_s
        lag = float(lag_now(True) or 0.0)
        while lag > threshold and time.monotonic() < deadline:
            time.sleep(0.005)
            lag = float(lag_now(True) or 0.0)
        return lag
