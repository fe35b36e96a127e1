"""What a recording keeps of the per-tick data: log what changes, at full rate where it matters.

A run's recording would otherwise hold the arm's 12 sections, its frames, tip and true shape,
the 24 spools and 48 tensions at every tick (the demo: 364 MB for 35,000 ticks). A
:class:`RecordPolicy` says what to keep, and a :class:`Thinner` applies it to each batch of
buffered ticks before the flush sends them (and before the recorder estimates a shape it would
drop):

- the arm (its estimate from the telemetry: sections, frames, tip) is logged again when the
  drum has fed ``arm_step_mm`` or a spool has moved ``spool_step_mm`` since it was last logged,
  at most ``arm_max_hz`` times a second of mission time during long feeds; at every tick where
  it moves while the spindle turns (machining) and for ``full_rate_after_capture_s`` after
  each camera capture; and once more where it comes to rest, so a still arm is drawn exactly
  where it stopped;
- spools, tensions, drum feed and spindle speed with every arm row, and when a tension has
  changed by ``tension_step_n`` or the spindle by ``RPM_STEP`` since they were last logged;
- the simulator's true shape with every arm row, and when a point of it has moved
  ``truth_step_mm`` (at the same bounded rate, full rate in the same windows, once at rest),
  every ``truth_every_nth`` point of it (the backbone's points are 2.7 mm apart: every second
  one draws a bend of 30 mm radius within 0.1 mm) and its tip;
- of the arm's rows, each section only where it moved (0.01 mm): while the tool sections cut,
  the sections that hold still are not sent again.

Images, events, log lines, the tree, point sets, metrics and ``exec/sim_time_s`` are always
kept whole. ``docs/recording.md`` lists what each policy keeps.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from executive.recording.batch import TelemetryRow, TruthRow

__all__ = ["RecordPolicy", "RECORD_POLICIES", "FULL", "Thinner", "record_policy"]

#: spindle speeds closer than this are the same for the recording, rpm
RPM_STEP = 100.0
#: a spindle turning faster than this is machining, rpm
MACHINING_RPM = 1.0
#: changes smaller than this are no change (floating-point noise), mm or N
_EPS = 1e-6
#: a section whose points moved less than this since it was last sent is not sent again, mm
SECTION_STEP_MM = 0.01


@dataclass(frozen=True)
class RecordPolicy:
    """What a recording keeps of the per-tick data (see the module docstring).

    Attributes:
        name: ``full``, ``default`` or ``light`` (``onwing run --record``).
        every_tick: keep everything at every tick (the other fields are not used).
        arm_step_mm: the drum feed that makes the arm worth logging again, mm.
        spool_step_mm: the spool movement that does, mm.
        arm_max_hz: the most arm (and truth) rows a second of mission time outside the full-rate windows.
        tension_step_n: the tension change that makes spools and tensions worth logging again, N.
        truth_step_mm: the movement of a point of the true shape that makes it worth logging again, mm.
        full_rate_machining: every tick where the arm moves while the spindle turns.
        full_rate_after_capture_s: every tick where the arm moves this long after a capture, s.
        blackboard_every_s: a blackboard entry's changes at most this often (its newest value is
            logged when the interval has passed, at a tree transition and at the end), s.
        truth_every_nth: every this many points of the true backbone drawn (and its last).
    """

    name: str
    every_tick: bool = False
    arm_step_mm: float = 0.0
    spool_step_mm: float = 0.0
    arm_max_hz: float = 0.0
    tension_step_n: float = 0.0
    truth_step_mm: float = 0.0
    full_rate_machining: bool = True
    full_rate_after_capture_s: float = 0.0
    blackboard_every_s: float = 0.0
    truth_every_nth: int = 1


FULL = RecordPolicy("full", every_tick=True)
#: what ``onwing run`` records unless told otherwise: the demo in about a tenth of ``full``
DEFAULT = RecordPolicy(
    "default",
    arm_step_mm=1.0,
    spool_step_mm=0.02,
    arm_max_hz=2.0,
    tension_step_n=0.5,
    truth_step_mm=1.0,
    full_rate_machining=True,
    full_rate_after_capture_s=2.0,
    blackboard_every_s=1.0,
    truth_every_nth=2,
)
#: a recording to send: the arm once a second at most, no full-rate windows
LIGHT = RecordPolicy(
    "light",
    arm_step_mm=2.0,
    spool_step_mm=0.05,
    arm_max_hz=1.0,
    tension_step_n=1.0,
    truth_step_mm=2.0,
    full_rate_machining=False,
    full_rate_after_capture_s=0.0,
    blackboard_every_s=5.0,
    truth_every_nth=3,
)
RECORD_POLICIES = {p.name: p for p in (FULL, DEFAULT, LIGHT)}


def record_policy(name: str) -> RecordPolicy:
    """The policy called ``name``.

    Raises:
        ValueError: no such policy (the message lists them).
    """
    try:
        return RECORD_POLICIES[name]
    except KeyError:
        raise ValueError(f"record policy {name!r} is not one of {', '.join(RECORD_POLICIES)}") from None


@dataclass
class _Kept:
    """The last values logged (or seen), to compare the next ones with."""

    t_ns: int
    feed_mm: float
    spools_mm: np.ndarray


class Thinner:
    """Applies a :class:`RecordPolicy` to batches of buffered ticks, batch after batch (one per recorder)."""

    def __init__(self, policy: RecordPolicy) -> None:
        self.policy = policy
        self._arm: _Kept | None = None  # the arm as last logged
        self._prev: _Kept | None = None  # the arm at the last telemetry row seen
        self._scalars_t: np.ndarray | None = None  # tensions as last logged
        self._scalars_rpm: float | None = None
        self._truth: np.ndarray | None = None  # the true backbone as last logged
        self._truth_t = 0
        self._truth_prev: np.ndarray | None = None
        self._captures_ns: list[int] = []
        self._sections: dict[int, np.ndarray] = {}  # each section's strip as last sent

    def note_capture(self, sim_ns: int) -> None:
        """A camera captured at mission time ``sim_ns``: full rate for the window after it."""
        if self.policy.full_rate_after_capture_s > 0.0:
            self._captures_ns.append(int(sim_ns))

    def _after_capture(self, t_ns: int) -> bool:
        w = int(self.policy.full_rate_after_capture_s * 1e9)
        return any(0 <= t_ns - c <= w for c in self._captures_ns)

    def _rate_ok(self, t_ns: int, last_ns: int) -> bool:
        hz = self.policy.arm_max_hz
        return hz <= 0.0 or t_ns - last_ns >= int(1e9 / hz) - 1

    def telemetry(self, rows: Sequence[TelemetryRow], sim_ns: Sequence[int]) -> tuple[list[bool], list[bool]]:
        """For each telemetry row: (draw the arm at it, log its spools, tensions, feed and spindle)."""
        if self.policy.every_tick:
            return [True] * len(rows), [True] * len(rows)
        arm_keep, scalar_keep = [], []
        for r in rows:
            t = int(sim_ns[r.row])
            spools = np.asarray(r.spools_mm, dtype=float)
            now = _Kept(t, float(r.feed_mm), spools)
            keep = self._arm_keep(now, float(r.spindle_rpm))
            self._prev = now
            if keep:
                self._arm = now
            tensions = np.asarray(r.tensions_n, dtype=float)
            rpm = float(r.spindle_rpm)
            scal = keep or self._scalars_t is None or self._scalars_rpm is None
            if not scal:
                assert self._scalars_t is not None and self._scalars_rpm is not None
                scal = (
                    tensions.shape != self._scalars_t.shape
                    or float(np.max(np.abs(tensions - self._scalars_t), initial=0.0)) >= self.policy.tension_step_n
                    or abs(rpm - self._scalars_rpm) >= RPM_STEP
                )
            if scal:
                self._scalars_t, self._scalars_rpm = tensions, rpm
            arm_keep.append(keep)
            scalar_keep.append(scal)
        return arm_keep, scalar_keep

    def _arm_keep(self, now: _Kept, rpm: float) -> bool:
        last, prev, p = self._arm, self._prev, self.policy
        if last is None or last.spools_mm.shape != now.spools_mm.shape:
            return True
        d_feed = abs(now.feed_mm - last.feed_mm)
        d_spool = float(np.max(np.abs(now.spools_mm - last.spools_mm), initial=0.0))
        if d_feed <= _EPS and d_spool <= _EPS:
            return False  # as logged
        if (p.full_rate_machining and rpm > MACHINING_RPM) or self._after_capture(now.t_ns):
            return True
        if (d_feed >= p.arm_step_mm or d_spool >= p.spool_step_mm) and self._rate_ok(now.t_ns, last.t_ns):
            return True
        # came to rest (the same as the row before) away from where it was logged: log where it stopped
        return (
            prev is not None
            and prev.spools_mm.shape == now.spools_mm.shape
            and abs(now.feed_mm - prev.feed_mm) <= _EPS
            and float(np.max(np.abs(now.spools_mm - prev.spools_mm), initial=0.0)) <= _EPS
        )

    def section_rows(self, k: int, strips: Sequence[np.ndarray]) -> list[bool]:
        """Which of section ``k``'s strips (one per arm row) to send: those where it moved since it was last sent."""
        out = []
        for s in strips:
            last = self._sections.get(k)
            moved = last is None or last.shape != s.shape or (len(s) > 0 and float(np.max(np.abs(s - last))) >= SECTION_STEP_MM)
            if moved:
                self._sections[k] = s
            out.append(moved)
        return out

    def truth_points(self, strip: np.ndarray) -> np.ndarray:
        """The points of a true backbone to draw: every ``truth_every_nth`` one and the last (the tip)."""
        n = self.policy.truth_every_nth
        if n <= 1 or len(strip) <= 2:
            return strip
        idx = np.arange(0, len(strip), n)
        if idx[-1] != len(strip) - 1:
            idx = np.append(idx, len(strip) - 1)
        return strip[idx]

    def truth(self, rows: Sequence[TruthRow], sim_ns: Sequence[int], arm_rows: set[int], rpm_at: dict[int, float]) -> list[bool]:
        """For each truth row: log it (``arm_rows``: the rows where the arm is drawn; ``rpm_at``: spindle speed by row)."""
        if self.policy.every_tick:
            return [True] * len(rows)
        out = []
        for r in rows:
            t = int(sim_ns[r.row])
            bb = r.backbone_mm
            keep = r.row in arm_rows or self._truth_keep(bb, t, rpm_at.get(r.row, 0.0))
            self._truth_prev = bb
            if keep:
                self._truth, self._truth_t = bb, t
            out.append(keep)
        return out

    def _truth_keep(self, bb: np.ndarray, t: int, rpm: float) -> bool:
        last, prev, p = self._truth, self._truth_prev, self.policy
        if last is None or last.shape != bb.shape:
            return True
        moved = float(np.max(np.abs(bb - last), initial=0.0))
        if moved <= _EPS:
            return False  # as logged
        if (p.full_rate_machining and rpm > MACHINING_RPM) or self._after_capture(t):
            return True
        if moved >= p.truth_step_mm and self._rate_ok(t, self._truth_t):
            return True
        # came to rest away from where it was logged
        return prev is not None and prev.shape == bb.shape and float(np.max(np.abs(bb - prev), initial=0.0)) <= _EPS
