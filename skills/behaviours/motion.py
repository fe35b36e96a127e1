"""Shared motion plumbing of the skills: configuration + feed -> spool setpoints -> the pack.

:class:`MotionStreamer` keeps a FIFO of waypoints (drum feed mm, configuration q (12, 2),
spool positions (24,) mm) and, once per tick, sends the pack one setpoint interpolated
between the last reached waypoint and the next. Each leg takes as long as its slowest axis
needs: the drum at its feed speed, the spools at a fraction of their speed limit; so a
tip-following step of 2 mm takes 1 s at the drum's 2 mm/s. Only interpolation and one
``link.setpoint`` happen on the tick (microseconds): spool positions are computed with the
waypoint, off the tick where the skill wants.

:class:`MotionSkill` is the base of every skill that moves the arm. It reads the commanded
state of the arm from the blackboard (``q_cmd``: (12, 2) rad, ``feed_cmd_mm``: mm; from the
pack's telemetry the first time), writes it back as it moves, checks the pack's telemetry
each tick (state, cable tension, following error), freezes its motion on pause, and never
raises out of ``update``.
"""

from __future__ import annotations

import math
import time
from collections import deque
from collections.abc import Sequence
from concurrent.futures import Future
from dataclasses import dataclass
from typing import Any

import numpy as np
import py_trees

from skills.behaviours.base import Skill
from skills.models import insertion, statics
from skills.models.arm import Arm
from skills.models.insertion import exposed_backbone
from skills.pack.link import LinkError, PackLinkLike
from skills.pack.protocol import Telemetry
from skills.world.clearance import Clearance, ClearanceResult
from skills.world.model import World

__all__ = [
    "Waypoint",
    "MotionStreamer",
    "MotionSkill",
    "spools_for",
    "Q_KEY",
    "FEED_KEY",
    "RECORD_KEY",
    "telemetry_problem",
    "StepResult",
    "SteppedMotionSkill",
    "InsertionRecord",
    "clearance_guard",
    "Report",
]

#: blackboard entries shared by every motion skill
Q_KEY = "q_cmd"
FEED_KEY = "feed_cmd_mm"
RECORD_KEY = "insertion_record"

#: fraction of the spools' speed limit used for interpolated legs
SPOOL_SPEED_FRACTION = 0.5


def spools_for(arm: Arm, q: np.ndarray, feed_mm: float) -> np.ndarray:
    """Spool setpoints (24,) mm for configuration ``q`` at a drum feed (:func:`skills.models.insertion.spools_for`)."""
    return insertion.spools_for(arm, q, feed_mm)


class InsertionRecord(list):  # type: ignore[type-arg]
    """The insertion so far: a list of (feed_mm, q (12, 2)) in the order taken.

    A plain list with a short ``repr`` (the executive renders blackboard values every tick).
    """

    def __repr__(self) -> str:
        if not self:
            return "InsertionRecord(empty)"
        return f"InsertionRecord({len(self)} steps, feed {self[0][0]:.1f}..{self[-1][0]:.1f} mm)"


class Report(dict):  # type: ignore[type-arg]
    """A result dictionary for the blackboard whose ``repr`` shows only its scalars, rounded.

    Expressions reach into it as into any mapping (``blend_result.depth_mm``).
    """

    def __repr__(self) -> str:
        parts = []
        for k, v in self.items():
            if isinstance(v, bool) or v is None:
                parts.append(f"{k}={v}")
            elif isinstance(v, int | float):
                parts.append(f"{k}={v:.4g}")
            elif isinstance(v, str) and len(v) <= 24:
                parts.append(f"{k}={v}")
        return "{" + ", ".join(parts) + "}"


@dataclass
class Waypoint:
    """A point the arm passes through: drum feed (mm), configuration (12, 2) rad, spools (24,) mm."""

    feed_mm: float
    q: np.ndarray
    spools_mm: np.ndarray
    min_duration_s: float = 0.0


class TensionBalance:
    """Keeps the cable pairs of the sections behind the exit balanced on their measured tensions.

    Behind the exit the drum and the guide hold a section's shape, and its spools only stretch its
    cables: the insertion model's coil compensation (``skills.models.insertion``) is the robot
    file's drum, and the drum as built differs by a fraction of a millimetre, which the short,
    stiff cables of the base sections turn into tens of newtons. Each tick the pairs of every
    section wholly behind the exit are moved toward equal tensions (a pair's spool moves its two
    cables oppositely: its imbalance ``T_first - T_second`` falls by ``2 k s`` for a move ``s``),
    at a fraction ``GAIN`` of the way, within +-``MAX_MM``. A section out of the guide needs its
    pairs' imbalance to hold its weight; its offset fades out as it leaves the guide. One balance
    per pack link (:func:`tension_balance`), so it carries over from one skill to the next.
    """

    GAIN = 0.3
    MAX_MM = 1.0

    def __init__(self, arm: Arm) -> None:
        self.arm = arm
        k = statics.cable_stiffness_n_per_mm(arm)
        self.k_pair = 0.5 * (k[0::2] + k[1::2])  # (2n,) the stiffness of each pair's cables, N/mm
        self.offset_mm = np.zeros(2 * arm.n_sections)
        self._starts = np.asarray(arm.section_starts_mm)
        self._lengths = np.asarray(arm.section_lengths_mm)

    def behind_fraction(self, feed_mm: float) -> np.ndarray:
        """(n,) the fraction of each section behind the exit at this feed."""
        return np.clip((insertion.behind_mm(self.arm, feed_mm) - self._starts) / self._lengths, 0.0, 1.0)

    def update(self, tension_n: Sequence[float] | None, feed_mm: float) -> None:
        """Move the held sections' pairs toward balance from the measured tensions (48,) N."""
        if not tension_n:
            return
        held = np.repeat(insertion.held_sections(self.arm, feed_mm), 2)
        if not held.any():
            return
        t = np.asarray(tension_n, dtype=float)
        imbalance = t[0::2] - t[1::2]
        step = -self.GAIN * imbalance / (2.0 * self.k_pair)
        self.offset_mm = np.clip(np.where(held, self.offset_mm + step, self.offset_mm), -self.MAX_MM, self.MAX_MM)

    def applied_mm(self, feed_mm: float) -> np.ndarray:
        """The offsets (24,) mm to add to the spools at this feed (faded out as a section leaves the guide)."""
        return self.offset_mm * np.repeat(self.behind_fraction(feed_mm), 2)


_BALANCES: dict[int, tuple[Any, TensionBalance]] = {}


def tension_balance(link: PackLinkLike, arm: Arm) -> TensionBalance:
    """The :class:`TensionBalance` of this link's pack (one per link, kept while the link lives)."""
    hit = _BALANCES.get(id(link))
    if hit is None or hit[0] is not link or hit[1].arm is not arm:
        hit = (link, TensionBalance(arm))
        _BALANCES[id(link)] = hit
    return hit[1]


class MotionStreamer:
    """Interpolates a FIFO of waypoints into one setpoint per tick (see the module docstring).

    Args:
        arm: the robot (feed speed and spool speed limit come from it).
        link: the pack link (``setpoint``).
        start: where the arm is commanded now.
        feed_speed_mm_s: drum speed for legs that feed (default: the drum's feed speed).
        spool_speed_mm_s: spool speed for legs that bend (default: half the spool limit).
        balance: keep the pairs of the sections behind the exit balanced on their tensions
            (:class:`TensionBalance`, shared by every streamer of this link).
    """

    def __init__(
        self,
        arm: Arm,
        link: PackLinkLike,
        start: Waypoint,
        *,
        feed_speed_mm_s: float | None = None,
        spool_speed_mm_s: float | None = None,
        balance: bool = True,
    ) -> None:
        self.arm = arm
        self.link = link
        self.feed_speed = float(feed_speed_mm_s or arm.drum.feed_speed_mm_s)
        self.spool_speed = float(spool_speed_mm_s or SPOOL_SPEED_FRACTION * arm.spool.max_speed_mm_s)
        self.prev = start
        self.queue: deque[Waypoint] = deque()
        self.leg_t = 0.0  # seconds into the current leg
        self.leg_T = 0.0
        self.paused = False
        self.last_sent: tuple[np.ndarray, float] = (start.spools_mm.copy(), start.feed_mm)
        self.reached: Waypoint = start
        self.n_sent = 0
        self.balance: TensionBalance | None = tension_balance(link, arm) if balance else None

    # ----------------------------------------------------------------- queue
    def push(self, wp: Waypoint) -> None:
        """Append a waypoint to the FIFO."""
        self.queue.append(wp)

    @property
    def pending(self) -> int:
        """Waypoints not yet reached."""
        return len(self.queue)

    @property
    def idle(self) -> bool:
        """True when every waypoint has been reached."""
        return not self.queue

    def _duration(self, a: Waypoint, b: Waypoint) -> float:
        df = abs(b.feed_mm - a.feed_mm) / self.feed_speed
        ds = float(np.max(np.abs(b.spools_mm - a.spools_mm))) / self.spool_speed if len(a.spools_mm) else 0.0
        return max(df, ds, b.min_duration_s)

    # ----------------------------------------------------------------- ticking
    def step(self, dt_s: float) -> tuple[np.ndarray, float]:
        """Advance ``dt_s`` along the FIFO and send the pack the resulting setpoint.

        Returns:
            (spools_mm (24,), feed_mm) that were sent.

        Raises:
            LinkError: the pack refused or could not be reached (the caller fails).
        """
        if not self.paused:
            remaining = max(0.0, float(dt_s))
            while self.queue:
                nxt = self.queue[0]
                if self.leg_T <= 0.0:
                    self.leg_T = self._duration(self.prev, nxt)
                if self.leg_t + remaining >= self.leg_T:
                    remaining -= self.leg_T - self.leg_t
                    self.prev = self.queue.popleft()
                    self.reached = self.prev
                    self.leg_t = 0.0
                    self.leg_T = 0.0
                    if remaining <= 0.0:
                        break
                else:
                    self.leg_t += remaining
                    break
        spools, feed = self.current()
        if self.balance is not None:
            tel = self.link.latest()
            self.balance.update(tel.tension_n if tel is not None else None, float(feed))
            spools = spools + self.balance.applied_mm(float(feed))
        ack = self.link.setpoint(spools.tolist(), float(feed))
        if not ack.ok:
            raise LinkError(f"the pack refused the setpoint: {ack.error}")
        self.last_sent = (spools, feed)
        self.n_sent += 1
        return spools, feed

    def current(self) -> tuple[np.ndarray, float]:
        """The interpolated (spools_mm, feed_mm) at the present point of the leg."""
        if not self.queue or self.leg_T <= 0.0:
            return self.prev.spools_mm, self.prev.feed_mm
        s = min(1.0, self.leg_t / self.leg_T)
        nxt = self.queue[0]
        return (1.0 - s) * self.prev.spools_mm + s * nxt.spools_mm, (1.0 - s) * self.prev.feed_mm + s * nxt.feed_mm

    def current_q(self) -> np.ndarray:
        """The interpolated configuration at the present point of the leg (12, 2)."""
        if not self.queue or self.leg_T <= 0.0:
            return self.prev.q
        s = min(1.0, self.leg_t / self.leg_T)
        return (1.0 - s) * self.prev.q + s * self.queue[0].q

    def pause(self) -> None:
        """Freeze where the interpolation is (the last setpoint stands)."""
        self.paused = True

    def resume(self) -> None:
        """Carry on from where :meth:`pause` froze."""
        self.paused = False

    def stop_here(self) -> None:
        """Drop the rest of the FIFO and make the present point the last waypoint."""
        spools, feed = self.current()
        self.prev = Waypoint(float(feed), self.current_q().copy(), np.asarray(spools, dtype=float).copy())
        self.queue.clear()
        self.leg_t = self.leg_T = 0.0


def telemetry_problem(arm: Arm, tel: Telemetry | None, *, tension_fraction: float = 0.9, check_following: bool = True) -> str:
    """The reason the pack's telemetry says motion must stop, or "" when it is fine."""
    if tel is None:
        return ""
    if tel.state in ("fault", "estop"):
        why = "; ".join(tel.faults) or "no reason given"
        return f"the pack is in {tel.state} ({why})"
    if tel.tension_n:
        tmax = max(tel.tension_n)
        limit = tension_fraction * arm.cable.tension_limit_n
        if tmax > limit:
            i = int(np.argmax(tel.tension_n))
            return (
                f"cable {i} (section {i // 4 + 1}) tension {tmax:.1f} N is over {limit:.1f} N "
                f"({tension_fraction:.0%} of the {arm.cable.tension_limit_n:g} N limit)"
            )
    if check_following and tel.spool_err_mm:
        emax = max(abs(e) for e in tel.spool_err_mm)
        if emax > arm.spool.following_error_limit_mm:
            i = int(np.argmax(np.abs(tel.spool_err_mm)))
            return f"spool {i} following error {emax:.2f} mm exceeds {arm.spool.following_error_limit_mm:g} mm"
    return ""


class MotionSkill(Skill):
    """Base of the skills that move the arm (see the module docstring).

    Subclasses implement :meth:`start_motion` (called from ``initialise``; returns a reason
    to fail or "") and :meth:`motion_update` (called each tick after the setpoint went out;
    returns a status). They push waypoints to ``self.streamer``.
    """

    #: tension guard as a fraction of the cable limit
    tension_fraction = 0.9

    def __init__(self, name: str, **params: Any) -> None:
        super().__init__(name, **params)
        for key, acc in ((Q_KEY, py_trees.common.Access.WRITE), (FEED_KEY, py_trees.common.Access.WRITE)):
            self.bb.register_key(key=key, access=acc)
        self.streamer: MotionStreamer | None = None
        self._t_last = 0.0
        self._start_error = ""
        self._settle_since: float | None = None
        self._q_written: Waypoint | None = None

    def setup(self, **kwargs: Any) -> None:
        """Take the links (see :class:`Skill`) and warm the models (compiled once, not on a tick)."""
        super().setup(**kwargs)
        if self.arm is not None:
            spools_for(self.arm, self.arm.zero_q(), 0.0)

    # ----------------------------------------------------------------- state
    def commanded_state(self) -> tuple[np.ndarray, float]:
        """(q (12, 2), feed_mm) the arm is commanded to now (blackboard, else telemetry)."""
        if self.bb.exists(Q_KEY) and self.bb.exists(FEED_KEY) and self.bb.get(Q_KEY) is not None and self.bb.get(FEED_KEY) is not None:
            return np.asarray(self.bb.get(Q_KEY), dtype=float).reshape(self.arm.n_sections, 2).copy(), float(self.bb.get(FEED_KEY))
        tel = self.link.latest() if self.link is not None else None
        feed = float(tel.drum_feed_mm) if tel is not None else 0.0
        return self.arm.zero_q(), feed

    def waypoint(self, feed_mm: float, q: np.ndarray) -> Waypoint:
        """A waypoint with its spool positions."""
        q = np.asarray(q, dtype=float).reshape(self.arm.n_sections, 2)
        return Waypoint(float(feed_mm), q, spools_for(self.arm, q, feed_mm))

    def _write_state(self, final: bool = False) -> None:
        """Write the commanded feed (every tick) and configuration (at each waypoint and at the end)."""
        if self.streamer is None:
            return
        _s, feed = self.streamer.current()
        if final or self.streamer.reached is not self._q_written:
            self.bb.set(Q_KEY, np.array(self.streamer.current_q(), dtype=float))
            self._q_written = self.streamer.reached
        self.bb.set(FEED_KEY, float(feed))

    # ----------------------------------------------------------------- lifecycle
    def initialise(self) -> None:
        """Start the streamer at the commanded state and let the subclass queue its motion."""
        self.failure_reason = ""
        self.feedback_message = ""
        self._start_error = ""
        self.streamer = None
        self._settle_since = None
        try:
            q0, f0 = self.commanded_state()
            self.streamer = MotionStreamer(self.arm, self.link, self.waypoint(f0, q0), **self.streamer_options())
            self._t_last = self.now()
            self._start_error = self.start_motion(q0, f0)
        except Exception as exc:  # noqa: BLE001 - reported as the skill's failure
            self._start_error = f"could not start: {exc}"

    def streamer_options(self) -> dict[str, Any]:
        """Keyword options for the :class:`MotionStreamer` (speeds)."""
        return {}

    def start_motion(self, q0: np.ndarray, feed0_mm: float) -> str:
        """Queue the skill's motion from (q0, feed0); return a reason to fail, or ""."""
        return ""

    def motion_update(self) -> py_trees.common.Status:
        """The skill's own check each tick, after the setpoint went out."""
        return self.settled() if self.streamer is not None and self.streamer.idle else py_trees.common.Status.RUNNING

    #: the motion is over when the drum and spools are this close to the last setpoint, mm
    settle_mm = 0.05
    #: ... or after this long at the last setpoint (the position loops go on holding it), s
    settle_timeout_s = 2.0

    def settled(self) -> py_trees.common.Status:
        """SUCCESS once the pack has reached the last setpoint (or ``settle_timeout_s`` passed)."""
        if self._settle_since is None:
            self._settle_since = self.now()
        tel = self.link.latest() if self.link is not None else None
        if tel is None:
            return py_trees.common.Status.SUCCESS
        spools, feed = self.streamer.last_sent if self.streamer is not None else (None, tel.drum_feed_mm)
        ferr = abs(float(tel.drum_feed_mm) - float(feed))
        serr = float(np.max(np.abs(np.asarray(tel.spool_pos_mm) - spools))) if spools is not None and len(tel.spool_pos_mm) else 0.0
        if max(ferr, serr) <= self.settle_mm:
            return py_trees.common.Status.SUCCESS
        if self.now() - self._settle_since >= self.settle_timeout_s:
            self.log(
                "warn", f"{self.name}: pack {max(ferr, serr):.3f} mm from the last setpoint after {self.settle_timeout_s:g} s; carrying on"
            )
            return py_trees.common.Status.SUCCESS
        return py_trees.common.Status.RUNNING

    def update(self) -> py_trees.common.Status:
        """Check the pack, advance the streamer one tick, then the subclass's check."""
        if self._start_error:
            return self.fail(self._start_error)
        assert self.streamer is not None
        try:
            problem = telemetry_problem(self.arm, self.link.latest(), tension_fraction=self.tension_fraction)
            if problem:
                self.streamer.stop_here()
                return self.fail(problem)
            t = self.now()
            dt = t - self._t_last
            self._t_last = t
            period = float(self.clock.tick_period_s) if self.clock is not None else 0.02
            self.streamer.step(min(max(dt, 0.0), 2.0 * period))
            self._write_state()
            return self.motion_update()
        except LinkError as exc:
            return self.fail(f"pack link: {exc}")
        except Exception as exc:  # noqa: BLE001 - never raise out of update
            return self.fail(f"{type(exc).__name__}: {exc}")

    def terminate(self, new_status: py_trees.common.Status) -> None:
        """Record where the arm is commanded; on a halt, stop the motion where it is.

        Only a skill that was running acts: a finished one stopped later by its parent
        leaves the blackboard to the skills that ran after it.
        """
        if self.status != py_trees.common.Status.RUNNING:
            return
        if self.streamer is not None:
            if new_status != py_trees.common.Status.SUCCESS:
                self.streamer.stop_here()
            self._write_state(final=True)
        self.on_terminate(new_status)

    def on_terminate(self, new_status: py_trees.common.Status) -> None:
        """Subclass hook of :meth:`terminate` (spindle off, ...)."""

    def on_pause(self) -> None:
        """Freeze the motion (the last setpoint stands)."""
        if self.streamer is not None:
            self.streamer.pause()

    def on_resume(self) -> None:
        """Carry on without a jump: mission time spent paused is not motion time."""
        self._t_last = self.now()
        if self.streamer is not None:
            self.streamer.resume()


@dataclass
class StepResult:
    """One step a :class:`SteppedMotionSkill` computed off the tick.

    Attributes:
        feed_mm: drum feed of the step.
        q: configuration (12, 2) rad.
        spools_mm: spool positions (24,) mm (computed with the step, off the tick).
        reason: non-empty: the step must not be taken, the skill fails with this reason.
        metrics: scalars to log (drift_mm, tip_error_mm, clearance_mm, ...).
    """

    feed_mm: float
    q: np.ndarray
    spools_mm: np.ndarray
    reason: str = ""
    metrics: dict[str, float] | None = None
    min_duration_s: float = 0.0


class SteppedMotionSkill(MotionSkill):
    """A motion skill whose steps are computed one at a time off the tick, as they are needed.

    The subclass implements :meth:`produce` (runs in the executive's worker pool; returns
    the next :class:`StepResult`, or None when the motion is complete). While the FIFO holds
    fewer than ``lookahead`` waypoints, the next step is being computed, so the solver works
    while the pack moves; the tick only collects finished steps and interpolates. A step
    with a ``reason`` is never sent: the arm stops at the last good waypoint and the skill
    fails (so a clearance guard fails *before* contact). If ``records`` is true, every step
    taken is appended to ``insertion_record`` (feed_mm, q) for ``retract``.

    A step that is not computed within ``step_timeout_s`` of wall time (a solver that hangs)
    fails the skill once the arm has reached the last step it was given, so the skill never
    waits for ever with the arm standing still. Wall time, not mission time: computing takes
    wall time in every clock mode, while lockstep mission time runs at whatever rate the
    ticks go. The bound is generous because a first step may compile its solver to C (once
    per machine: 25-160 s, several times that on a loaded machine); a step takes milliseconds.
    """

    lookahead = 2
    records = False
    #: longest wall time one :meth:`produce` may take before the skill fails, s
    step_timeout_s = 600.0

    def __init__(self, name: str, **params: Any) -> None:
        super().__init__(name, **params)
        if self.records:
            self.bb.register_key(key=RECORD_KEY, access=py_trees.common.Access.WRITE)
        self._future: Future[StepResult | None] | None = None
        self._submitted_wall = 0.0
        self._producing = False
        self.n_steps = 0
        self.last_metrics: dict[str, float] = {}

    def produce(self) -> StepResult | None:
        """Compute the next step (off the tick). None: no more steps."""
        return None

    def recording_now(self) -> bool:
        """Whether the steps being taken go into ``insertion_record`` (when ``records``)."""
        return True

    def step_result(
        self, feed_mm: float, q: np.ndarray, reason: str = "", /, *, min_duration_s: float = 0.0, **metrics: float
    ) -> StepResult:
        """A :class:`StepResult` with its spool positions computed."""
        qq = np.asarray(q, dtype=float).reshape(self.arm.n_sections, 2)
        return StepResult(float(feed_mm), qq, spools_for(self.arm, qq, feed_mm), reason, dict(metrics), float(min_duration_s))

    def initialise(self) -> None:
        self._future = None
        self._producing = True
        self.n_steps = 0
        self.last_metrics = {}
        super().initialise()
        if self.records and not self._start_error:
            if not self.bb.exists(RECORD_KEY) or self.bb.get(RECORD_KEY) is None:
                self.bb.set(RECORD_KEY, InsertionRecord())
            elif not isinstance(self.bb.get(RECORD_KEY), InsertionRecord):
                self.bb.set(RECORD_KEY, InsertionRecord(self.bb.get(RECORD_KEY)))
            rec = self.bb.get(RECORD_KEY)
            assert self.streamer is not None
            if not rec:
                rec.append((self.streamer.prev.feed_mm, self.streamer.prev.q.copy()))

    def _collect(self) -> str:
        """Take a finished step from the worker; returns a reason to fail or ""."""
        fut = self._future
        if fut is None or not fut.done():
            return ""
        self._future = None
        try:
            res = fut.result()
        except Exception as exc:  # noqa: BLE001 - the solver's error becomes the skill's reason
            return f"{type(exc).__name__}: {exc}"
        if res is None:
            self._producing = False
            return ""
        if res.metrics:
            self.last_metrics = dict(res.metrics)
            if self.events is not None:
                for k, v in res.metrics.items():
                    self.events.scalar(k, float(v))
        if res.reason:
            return res.reason
        assert self.streamer is not None
        self.streamer.push(Waypoint(res.feed_mm, res.q, res.spools_mm, res.min_duration_s))
        self.n_steps += 1
        if self.records and self.recording_now():
            self.bb.get(RECORD_KEY).append((res.feed_mm, res.q.copy()))
        return ""

    def update(self) -> py_trees.common.Status:
        if self._start_error:
            return self.fail(self._start_error)
        assert self.streamer is not None
        why = self._collect()
        if why:
            self.streamer.stop_here()
            self._producing = False
            status = super().update()  # still send the hold-here setpoint and check the pack
            return status if status == py_trees.common.Status.FAILURE else self.fail(why)
        if self._producing and self._future is None and self.streamer.pending < self.lookahead:
            self._submitted_wall = time.monotonic()
            self._future = self.submit(self.produce)
            why = self._collect()  # an inline executor has it at once
            if why:
                self.streamer.stop_here()
                self._producing = False
                return self.fail(why)
        if self._future is not None and self.streamer.idle and time.monotonic() - self._submitted_wall > self.step_timeout_s:
            # the arm stands at the last step it was given, waiting for one that does not come
            self._future.cancel()
            self._future = None
            self._producing = False
            _s, feed = self.streamer.current()
            status = super().update()
            if status == py_trees.common.Status.FAILURE:
                return status
            return self.fail(
                f"step {self.n_steps + 1} was not computed within {self.step_timeout_s:g} s (the solver is stuck); "
                f"the arm holds at {feed:.1f} mm of feed"
            )
        return super().update()

    def motion_update(self) -> py_trees.common.Status:
        assert self.streamer is not None
        if not self._producing and self._future is None and self.streamer.idle:
            return self.settled()
        return py_trees.common.Status.RUNNING

    def on_terminate(self, new_status: py_trees.common.Status) -> None:
        self._producing = False
        if self._future is not None:
            self._future.cancel()
            self._future = None


def as_q(values: Sequence[float], n_sections: int, *, degrees: bool = True) -> np.ndarray:
    """A (n, 2) configuration from 2n numbers (section-major; degrees unless said otherwise)."""
    a = np.asarray(values, dtype=float).reshape(n_sections, 2)
    return np.radians(a) if degrees else a


def finite(x: float) -> bool:
    """True for a finite number."""
    return math.isfinite(x)


class ClearanceGuard:
    """Clearance of the arm's exposed part to the world (``skills.world.Clearance``), per step.

    Args:
        world: the engine mock-up (None: nothing to hit, clearance is infinite).
        arm: the robot.
    """

    def __init__(self, world: World | None, arm: Arm) -> None:
        self.world = world
        self.arm = arm
        self._checker = Clearance(world, arm) if world is not None else None
        self.last_result: ClearanceResult | None = None

    def check(self, q: np.ndarray, feed_mm: float) -> tuple[float, str]:
        """(smallest clearance mm over the exposed sections, "section N to SURFACE" of the closest)."""
        if self._checker is None:
            return math.inf, ""
        pts, radii, sec = exposed_backbone(self.arm, q, feed_mm)
        if len(pts) == 0:
            return math.inf, ""
        res = self._checker.check(pts, radii, np.clip(sec, 0, self.arm.n_sections - 1))
        self.last_result = res
        return _min_clearance(res)


_GUARDS: dict[tuple[int, int], ClearanceGuard] = {}


def clearance_guard(world: World | None, arm: Arm) -> ClearanceGuard:
    """A :class:`ClearanceGuard` shared per (world, arm), built and warmed once (about 1 s)."""
    key = (id(world), id(arm))
    g = _GUARDS.get(key)
    if g is None or g.world is not world or g.arm is not arm:
        g = ClearanceGuard(world, arm)
        if world is not None:
            g.check(arm.zero_q(), min(10.0, arm.total_length_mm))
        _GUARDS[key] = g
    return g


def _min_clearance(res: ClearanceResult) -> tuple[float, str]:
    """The smallest per-section distance of a clearance result and where it is: (mm, "section N to SURFACE")."""
    per = np.asarray(res.min_distance_mm, dtype=float).reshape(-1)
    finite_sel = np.isfinite(per)
    if not finite_sel.any():
        return math.inf, ""
    k = int(np.argmin(np.where(finite_sel, per, np.inf)))
    where = f"section {k + 1}"
    if res.nearest_surface[k]:
        where += f" to {res.nearest_surface[k]}"
    return float(per[k]), where


class ReplaySkill(SteppedMotionSkill):
    """A stepped skill that plays back a queue of recorded (feed_mm, q) waypoints.

    Subclasses fill ``self._queue`` (and reset ``self._i``) in their planning hook; each
    :meth:`produce` hands the next waypoint to the streamer.
    """

    _queue: list[tuple[float, Any]]
    _i: int = 0

    def produce(self) -> StepResult | None:
        """The next recorded waypoint, or None at the end of the queue."""
        if self._i >= len(self._queue):
            return None
        f, q = self._queue[self._i]
        self._i += 1
        return self.step_result(f, q, insertion_mm=f)
