"""In-process fakes of the pack link, the mission clock and the event sink, for skill tests.

:class:`FakeLink` implements :class:`skills.pack.link.PackLinkLike`: every motor tracks its
setpoint as a first-order lag (time constant ``tau_s``) capped at its speed limit, advanced
by :meth:`FakeLink.advance` (the lockstep clock of the real pack). Cable tensions are the
pretension plus an optional extra the test sets; cameras answer through a function the test
gives (``capture_fn``) or raise :class:`~skills.pack.link.LinkError`. :func:`tick_tree` ticks a
behaviour (tree) with the clock and link advancing in lockstep, as the executive does.

Lockstep and the skills' worker threads: the real pack in lockstep is another process, so
each ``advance`` is a round trip during which the executive's thread waits on the socket and
the skills' worker pool has the interpreter to itself (a tip-following step, 1-7 ms, is done
long before the next tick). An in-process fake's ``advance`` returns in microseconds; the tick
loop then never lets go of the GIL and starves the worker (each CasADi call releases the GIL,
and the worker waits up to the 5 ms switch interval to get it back): the solver falls ever
further behind the ticks, the arm stops and goes at every step, and mission time runs away
(the shipped inspect mission had reached 434 mm of 1161 after 200 000 ticks). Give a fake
link a :class:`LockstepExecutor` (``link.executor``; :func:`lockstep_executor` puts one in an
``executive.runner.Executive``) and its ``advance`` first lets the work submitted so far
finish, as the real round trip does.

Both in-process links (:class:`FakeLink` here and ``tests.support.missions.FakeLink``) are
:class:`~skills.pack.link.PipelinedLinkLike` through :class:`PipelinedFake`, so the executive
runs them exactly as it runs a ``PackLink``.
"""

from __future__ import annotations

import threading
import time
from abc import ABC, abstractmethod
from collections.abc import Callable, Sequence
from concurrent.futures import Executor, Future, ThreadPoolExecutor, wait
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import py_trees

from skills.models import insertion
from skills.pack.link import CommandHook, LinkError
from skills.pack.protocol import N_CABLES, N_SPOOLS, SCHEMA, Ack, CameraFrame, Telemetry

__all__ = [
    "PipelinedFake",
    "FakeLink",
    "SimFakeLink",
    "FakeClock",
    "FakeEvents",
    "InlineExecutor",
    "LockstepExecutor",
    "lockstep_executor",
    "tick_tree",
    "setup_tree",
]


class FakeClock:
    """Mission time advanced by the test (lockstep)."""

    def __init__(self, tick_period_s: float = 0.02) -> None:
        self.t = 0.0
        self._period = tick_period_s

    def now(self) -> float:
        """Current mission time, s."""
        return self.t

    @property
    def tick_period_s(self) -> float:
        """Tick period, s."""
        return self._period


@dataclass
class FakeEvents:
    """Collects what skills report."""

    events: list[tuple[str, str]] = field(default_factory=list)
    images: list[tuple[str, CameraFrame]] = field(default_factory=list)
    points_logged: dict[str, np.ndarray] = field(default_factory=dict)
    scalars: dict[str, list[float]] = field(default_factory=dict)

    def event(self, level: str, text: str) -> None:
        self.events.append((level, text))

    def image(self, camera: str, frame: CameraFrame) -> None:
        self.images.append((camera, frame))

    def points(self, name: str, points_mm: np.ndarray, *, static: bool = False) -> None:
        self.points_logged[name] = np.asarray(points_mm)

    def scalar(self, name: str, value: float) -> None:
        self.scalars.setdefault(name, []).append(float(value))

    def texts(self, level: str | None = None) -> list[str]:
        """Logged texts (of one level)."""
        return [t for lv, t in self.events if level is None or lv == level]


class InlineExecutor(Executor):
    """Runs submitted work at once (deterministic tests); ``delay_ticks`` holds results back."""

    def submit(self, fn: Callable[..., Any], /, *args: Any, **kwargs: Any) -> Future[Any]:
        fut: Future[Any] = Future()
        try:
            fut.set_result(fn(*args, **kwargs))
        except BaseException as exc:  # noqa: BLE001
            fut.set_exception(exc)
        return fut


class LockstepExecutor(ThreadPoolExecutor):
    """A worker pool whose outstanding work a lockstep fake pack lets finish before it steps.

    Work still runs on worker threads (the skills' not-done / done / cancelled paths are the
    real ones); :meth:`drain` blocks the caller (the fake's ``advance``) until everything
    submitted so far is done, or ``drain_timeout_s`` of wall time has passed (a hung solver
    then shows as the skill waiting, as it would on the real pack).

    Args:
        max_workers: worker threads.
        drain_timeout_s: longest wait in one :meth:`drain`, s (wall).
    """

    def __init__(self, max_workers: int = 2, drain_timeout_s: float = 5.0) -> None:
        super().__init__(max_workers=max_workers, thread_name_prefix="skill")
        self.drain_timeout_s = drain_timeout_s
        self._pending: set[Future[Any]] = set()
        self._lock = threading.Lock()
        self.drains_timed_out = 0

    def submit(self, fn: Callable[..., Any], /, *args: Any, **kwargs: Any) -> Future[Any]:
        fut = super().submit(fn, *args, **kwargs)
        with self._lock:
            self._pending.add(fut)
        fut.add_done_callback(self._done)
        return fut

    def _done(self, fut: Future[Any]) -> None:
        with self._lock:
            self._pending.discard(fut)

    def drain(self) -> bool:
        """Wait for the work submitted so far; False if it was still running after the timeout."""
        with self._lock:
            pending = set(self._pending)
        if not pending:
            return True
        _done, not_done = wait(pending, timeout=self.drain_timeout_s)
        if not_done:
            self.drains_timed_out += 1
        return not not_done


def lockstep_executor(executive: Any, link: FakeLink, **kw: Any) -> LockstepExecutor:
    """Give ``executive`` (before its ``run``/``setup``) a :class:`LockstepExecutor` that ``link`` drains."""
    old = executive.executor
    ex = LockstepExecutor(**kw)
    executive.executor = ex
    link.executor = ex
    old.shutdown(wait=False)
    return ex


class PipelinedFake(ABC):
    """The part of :class:`~skills.pack.link.PipelinedLinkLike` an in-process pack shares: the
    advance split in two and the command reports.

    In-process there is nothing for the advance to overlap with, so :meth:`advance_begin` runs
    the subclass's ``advance`` at once (a :class:`~skills.pack.link.LinkError` it raises is "could
    not be sent") and :meth:`advance_end` hands back its Ack. A fake applies every setpoint at
    once and its motors move only on an advance, which is what holding the setpoint for the
    advance (``batch_setpoints``) amounts to, so it never has a refusal pending
    (``setpoint_refusal`` stays None: a refused setpoint is refused by ``setpoint`` itself).
    Subclasses call :meth:`_report` after each command, as ``PackLink`` calls ``on_command``.
    """

    batch_setpoints: bool = False
    setpoint_refusal: str | None = None
    last_failure_wall: float = float("-inf")
    on_command: CommandHook | None = None
    _advance_ack: Ack | None = None

    @abstractmethod
    def advance(self, dt_s: float) -> Ack:
        """Step the in-process pack by ``dt_s`` and return its Ack (each fake has its physics)."""

    def advance_begin(self, dt_s: float) -> None:
        """Advance by ``dt_s`` now; :meth:`advance_end` returns the Ack."""
        if self._advance_ack is not None:
            self.advance_end()
        try:
            self._advance_ack = self.advance(dt_s)
        except LinkError:
            self.last_failure_wall = time.monotonic()
            raise

    def advance_end(self) -> Ack:
        """The Ack of the advance :meth:`advance_begin` made (LinkError if none was)."""
        ack, self._advance_ack = self._advance_ack, None
        if ack is None:
            raise LinkError("advance: none in flight")
        return ack

    def _report(self, name: str, fields: dict[str, object], ack: Ack | None, error: str = "") -> None:
        if ack is None or not ack.ok:
            self.last_failure_wall = time.monotonic()
        if self.on_command is not None:
            self.on_command(name, fields, ack, error)


class FakeLink(PipelinedFake):
    """A pack in-process: first-order motor tracking, telemetry, spindle, hold, cameras.

    Args:
        robot_id: the robot's id.
        tau_s: motor time constant.
        spool_speed_mm_s, drum_speed_mm_s: speed caps.
        capture_fn: ``(camera, link) -> CameraFrame``; None makes capture fail.
        arm: the robot; with it the spools start where the arm rests at ``feed0_mm`` (coiled behind
            the exit, straight out of it), else at zero.
        feed0_mm: the drum's feed at the start, mm.
        q0: the arm's configuration at the start (with ``arm``; default straight).
    """

    def __init__(
        self,
        robot_id: str = "r1",
        *,
        tau_s: float = 0.05,
        spool_speed_mm_s: float = 40.0,
        drum_speed_mm_s: float = 4.0,
        pretension_n: float = 10.0,
        capture_fn: Callable[[str, FakeLink], CameraFrame] | None = None,
        spinup_s: float = 0.5,
        arm: Any = None,
        feed0_mm: float = 0.0,
        q0: Any = None,
    ) -> None:
        self.robot_id = robot_id
        self.tau = tau_s
        self.vmax_spool = spool_speed_mm_s
        self.vmax_drum = drum_speed_mm_s
        self.pretension = pretension_n
        self.capture_fn = capture_fn
        self.spinup_s = spinup_s
        self.t = 0.0
        self.seq = 0
        self.state = "ok"
        self.faults: list[str] = []
        # the arm starts coiled at feed 0: its spools hold the coil's bend (skills.models.insertion)
        q_start = None if arm is None else (arm.zero_q() if q0 is None else np.asarray(q0, dtype=float))
        self.spools = np.zeros(N_SPOOLS) if arm is None else insertion.spools_for(arm, q_start, feed0_mm)
        self.spool_vel = np.zeros(N_SPOOLS)
        self.spool_target = self.spools.copy()
        self.feed = float(feed0_mm)
        self.feed_vel = 0.0
        self.feed_target = float(feed0_mm)
        self.spindle_on = False
        self.spindle_target_rpm = 0.0
        self.spindle_rpm = 0.0
        self.extra_tension_n = np.zeros(N_CABLES)
        self.setpoints: list[tuple[float, list[float], float]] = []
        self.commands: list[str] = []
        self.is_alive = True
        self.refuse = ""
        #: a :class:`LockstepExecutor` whose work ``advance`` lets finish first (None: none)
        self.executor: LockstepExecutor | None = None

    # ------------------------------------------------------------- PackLinkLike
    def _ack(self, ok: bool = True, error: str = "") -> Ack:
        self.seq += 1
        return Ack(schema=SCHEMA, seq=self.seq, ok=ok, error=error, sim_time_s=self.t, state=self.state)

    def latest(self) -> Telemetry:
        err = (self.spool_target - self.spools).tolist()
        return Telemetry(
            schema=SCHEMA,
            seq=self.seq,
            sim_time_s=self.t,
            state=self.state,
            faults=list(self.faults),
            spool_pos_mm=self.spools.tolist(),
            spool_vel_mm_s=self.spool_vel.tolist(),
            spool_err_mm=err,
            tension_n=(self.pretension + self.extra_tension_n).tolist(),
            drum_feed_mm=float(self.feed),
            drum_vel_mm_s=float(self.feed_vel),
            spindle_rpm=float(self.spindle_rpm),
            spindle_on=self.spindle_on,
            watchdog_ok=True,
            last_cmd_seq=self.seq,
        )

    def telemetry_lag(self, lockstep: bool) -> float:
        """The fake's telemetry is always the newest: no lag."""
        return 0.0

    def telemetry_sim_lag(self) -> float:
        """No lag (see :meth:`telemetry_lag`)."""
        return 0.0

    def maybe_heartbeat(self, period_s: float = 0.1) -> None:
        """The fake pack has no watchdog to feed."""
        return None

    def take_new_truth(self) -> None:
        """A fake pack publishes no truth frames."""
        return None

    def alive(self) -> bool:
        return self.is_alive

    def setpoint(self, spools_mm: Sequence[float], drum_feed_mm: float) -> Ack:
        fields: dict[str, object] = {"spools_mm": [float(x) for x in spools_mm], "drum_feed_mm": float(drum_feed_mm)}
        if not self.is_alive:
            self._report("setpoint", fields, None, "no pack answers on r1 (liveliness token gone)")
            raise LinkError("no pack answers on r1 (liveliness token gone)")
        ack = self._setpoint(spools_mm, drum_feed_mm)
        self._report("setpoint", fields, ack)
        return ack

    def _setpoint(self, spools_mm: Sequence[float], drum_feed_mm: float) -> Ack:
        if len(spools_mm) != N_SPOOLS or not np.all(np.isfinite(spools_mm)) or not np.isfinite(drum_feed_mm):
            return self._ack(False, "bad setpoint")
        if self.refuse:
            return self._ack(False, self.refuse)
        if self.state in ("estop", "fault"):
            return self._ack(False, f"pack is in {self.state}")
        self.state = "ok"
        self.spool_target = np.asarray(spools_mm, dtype=float).copy()
        self.feed_target = float(drum_feed_mm)
        self.setpoints.append((self.t, list(spools_mm), float(drum_feed_mm)))
        return self._ack()

    def spindle(self, on: bool, rpm: float = 0.0) -> Ack:
        self.commands.append(f"spindle {on} {rpm:g}")
        self.spindle_on = bool(on)
        self.spindle_target_rpm = float(rpm) if on else 0.0
        ack = self._ack()
        self._report("spindle", {"on": bool(on), "rpm": float(rpm)}, ack)
        return ack

    def hold(self) -> Ack:
        self.commands.append("hold")
        self.spool_target = self.spools.copy()
        self.feed_target = self.feed
        self.spindle_on = False
        self.spindle_target_rpm = 0.0
        self.state = "hold"
        ack = self._ack()
        self._report("hold", {}, ack)
        return ack

    def capture(self, camera: str, timeout_s: float = 5.0) -> CameraFrame:
        self.commands.append(f"capture {camera}")
        if self.capture_fn is None:
            raise LinkError(f"camera {camera!r} did not answer within {timeout_s:g} s")
        return self.capture_fn(camera, self)

    # ------------------------------------------------------------- simulation
    def advance(self, dt_s: float) -> Ack:
        """Advance the motors by ``dt_s`` (first-order tracking with speed caps); the Ack at the new time.

        With an ``executor``, the skills' work submitted so far finishes first (the real
        pack's round trip; see the module docstring).
        """
        if self.executor is not None:
            self.executor.drain()
        a = 1.0 - np.exp(-dt_s / self.tau)
        dv = np.clip(a * (self.spool_target - self.spools), -self.vmax_spool * dt_s, self.vmax_spool * dt_s)
        self.spools = self.spools + dv
        self.spool_vel = dv / dt_s
        df = float(np.clip(a * (self.feed_target - self.feed), -self.vmax_drum * dt_s, self.vmax_drum * dt_s))
        self.feed += df
        self.feed_vel = df / dt_s
        # spindle ramps linearly to its target over spinup_s
        rate = 10000.0 / max(self.spinup_s, 1e-6)
        d = self.spindle_target_rpm - self.spindle_rpm
        self.spindle_rpm += float(np.clip(d, -rate * dt_s, rate * dt_s))
        self.t += dt_s
        return Ack(schema=SCHEMA, seq=self.seq, ok=True, error="", sim_time_s=self.t, state=self.state)


def setup_tree(root: py_trees.behaviour.Behaviour, **kwargs: Any) -> None:
    """Call ``setup(**kwargs)`` on every node of ``root``."""
    for node in root.iterate():
        node.setup(**kwargs)


def tick_tree(
    root: py_trees.behaviour.Behaviour,
    link: FakeLink,
    clock: FakeClock,
    *,
    max_ticks: int = 10000,
    on_tick: Callable[[int], None] | None = None,
) -> py_trees.common.Status:
    """Tick ``root`` until it leaves RUNNING (or ``max_ticks``), advancing the link and clock.

    Returns the final status (RUNNING if it ran out of ticks).
    """
    status = py_trees.common.Status.INVALID
    for i in range(max_ticks):
        root.tick_once()
        status = root.status
        if on_tick is not None:
            on_tick(i)
        if status != py_trees.common.Status.RUNNING:
            return status
        link.advance(clock.tick_period_s)
        clock.t += clock.tick_period_s
    return status


class SimFakeLink(FakeLink):
    """A :class:`FakeLink` with the engine around it: cameras and material removal.

    The arm's true shape is the model's at the tracked spools and feed (``q_from_spools``, the
    insertion model and the coil's exit transform): no sag, no backlash. Captures render the
    world from that TCP (``hw_sim.environment.SimEnvironment``); while the spindle turns the
    cutter removes material along it.

    Args:
        arm: the robot.
        world: the mock-up.
        fail_camera: a camera name whose capture fails (fault injection).
    """

    def __init__(self, arm: Any, world: Any, *, fail_camera: str = "", **kw: Any) -> None:
        from hw_sim.environment import SimEnvironment

        super().__init__(
            capture_fn=self._capture, spool_speed_mm_s=arm.spool.max_speed_mm_s, drum_speed_mm_s=arm.drum.feed_speed_mm_s, arm=arm, **kw
        )
        self.arm = arm
        self.env = SimEnvironment(world, arm, noise_dn=1.0)
        self.fail_camera = fail_camera
        self._q = arm.zero_q()

    def tcp_pose(self) -> np.ndarray:
        """The TCP pose (base frame) of the tracked spools and feed."""
        from skills.models.insertion import config_from_spools, tcp_pose_base

        self._q = config_from_spools(self.arm, self.spools, self.feed, self._q)
        return tcp_pose_base(self.arm, self._q, self.feed)

    def _capture(self, camera: str, _link: FakeLink) -> CameraFrame:
        if camera == self.fail_camera:
            raise LinkError(f"capture {camera}: the camera did not answer within 5 s")
        return self.env.capture(camera, self.tcp_pose(), self.t)

    def advance(self, dt_s: float) -> Ack:
        ack = super().advance(dt_s)
        if self.spindle_rpm > 100.0:
            self.env.step(self.tcp_pose(), self.spindle_rpm, dt_s)
        return ack


class PackSimLink(PipelinedFake):
    """The simulated pack (``hw_sim.sim.PackSim``) in-process, behind the skills' link Protocols.

    Unlike :class:`SimFakeLink`, the arm is the pack's own: the robot file's perfect arm
    (``as_built=None``) or an as-built one (``hw_sim.as_built``) with its physics, its drum
    backlash, its encoders; commands and telemetry go through the protocol's encoding and the
    pack's state machine exactly as over Zenoh, only without the transport. Lockstep only:
    :meth:`advance` (with a :class:`LockstepExecutor` in ``executor``, the skills' work
    submitted so far finishes first). The truth frames and the simulator-only profile query
    are served as ``executive.packlink.PackLink`` serves them.

    Args:
        arm: the robot file's arm (what the controller knows).
        world: the mock-up (cameras, material removal).
        as_built: the arm as built (None: the robot file's perfect arm).
        feed0_mm: the drum's feed at the start (the arm rests straight out of the exit).
        telemetry_hz: telemetry frames per second of simulated time (one per tick is enough).
    """

    def __init__(self, arm: Any, world: Any, as_built: Any = None, *, feed0_mm: float = 0.0, telemetry_hz: float = 25.0) -> None:
        import msgspec

        from hw_sim.environment import SimEnvironment
        from hw_sim.sim import PackSim
        from skills.pack import protocol as P

        self._P = P
        self.robot_id = "r1"
        self.arm = arm
        self.env = SimEnvironment(world, arm, noise_dn=1.0)
        self._tel: Telemetry | None = None
        self._truth: Any = None
        self._truth_new = False
        self._tel_dec = msgspec.msgpack.Decoder(Telemetry)
        self._truth_dec = msgspec.msgpack.Decoder(P.Truth)
        self.sim = PackSim(
            arm, lockstep=True, env=self.env, as_built=as_built, feed0_mm=feed0_mm, telemetry_hz=telemetry_hz, publish=self._publish
        )
        self.seq = 0
        self.commands: list[str] = []
        self.executor: LockstepExecutor | None = None
        self._t_beat = -1.0
        self._tel = self._ack("state", P.StateQuery(schema=SCHEMA, seq=self._next())).telemetry

    def _publish(self, kind: str, payload: bytes) -> None:
        if kind == "telemetry":
            self._tel = self._tel_dec.decode(payload)
        elif kind == "truth":
            self._truth = self._truth_dec.decode(payload)
            self._truth_new = True

    def _next(self) -> int:
        self.seq += 1
        return self.seq

    def _ack(self, name: str, msg: Any) -> Ack:
        return self._P.decode_ack(self.sim.handle(name, self._P.encode(msg)))

    @property
    def t(self) -> float:
        """The pack's clock, s."""
        return self.sim.sim_time_s

    @property
    def feed(self) -> float:
        """The drum's measured feed, mm."""
        return float(self._tel.drum_feed_mm) if self._tel is not None else 0.0

    @property
    def spindle_on(self) -> bool:
        """Whether the spindle is commanded on."""
        return bool(self.sim.spindle.on)

    # ------------------------------------------------------------- PackLinkLike
    def latest(self) -> Telemetry | None:
        return self._tel

    def alive(self) -> bool:
        return True

    def setpoint(self, spools_mm: Sequence[float], drum_feed_mm: float) -> Ack:
        P = self._P
        fields: dict[str, object] = {"spools_mm": list(map(float, spools_mm)), "drum_feed_mm": float(drum_feed_mm)}
        ack = self._ack("setpoint", P.Setpoint(schema=SCHEMA, seq=self._next(), **fields))  # type: ignore[arg-type]
        self._report("setpoint", fields, ack)
        return ack

    def spindle(self, on: bool, rpm: float = 0.0) -> Ack:
        self.commands.append(f"spindle {on} {rpm:g}")
        ack = self._ack("spindle", self._P.Spindle(schema=SCHEMA, seq=self._next(), on=bool(on), rpm=float(rpm)))
        self._report("spindle", {"on": bool(on), "rpm": float(rpm)}, ack)
        return ack

    def hold(self) -> Ack:
        self.commands.append("hold")
        ack = self._ack("hold", self._P.Hold(schema=SCHEMA, seq=self._next()))
        self._report("hold", {}, ack)
        return ack

    def capture(self, camera: str, timeout_s: float = 5.0) -> CameraFrame:
        self.commands.append(f"capture {camera}")
        with self.sim.env_lock:
            try:
                return self.env.capture(camera, self.sim.shape.tcp_pose, self.sim.sim_time_s)
            except KeyError as exc:
                raise LinkError(f"capture from camera {camera!r} failed: {exc}") from None

    # ------------------------------------------------------------- TickLinkLike
    def advance(self, dt_s: float) -> Ack:
        if self.executor is not None:
            self.executor.drain()
        ack = self._ack("advance", self._P.Advance(schema=SCHEMA, seq=self._next(), dt_s=float(dt_s), heartbeat=True))
        if ack.telemetry is not None:
            self._tel = ack.telemetry
        return ack

    def maybe_heartbeat(self, period_s: float = 0.1) -> Ack | None:
        return None  # every advance carries a heartbeat

    def telemetry_lag(self, lockstep: bool) -> float | None:
        """The pack's time minus the newest frame's, sim s (lockstep only: there is no wall lag)."""
        return self.telemetry_sim_lag()

    def telemetry_sim_lag(self) -> float | None:
        """The pack's time minus the newest frame's, s (None before one)."""
        return None if self._tel is None else max(0.0, self.sim.sim_time_s - float(self._tel.sim_time_s))

    def take_new_truth(self) -> Any:
        if not self._truth_new:
            return None
        self._truth_new = False
        return self._truth

    def true_profile(self, blade: str, timeout_s: float = 5.0) -> Any:
        """The simulator-only query of a blade's true leading-edge profile (``protocol.BladeProfile``)."""
        P = self._P
        return P.decode_blade_profile(self.sim.blade_profile(P.encode(P.ProfileRequest(schema=SCHEMA, seq=self._next(), blade=blade))))
