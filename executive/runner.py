"""The tick loop: ticks the mission tree on the mission clock, under the safety layer.

:class:`Executive` owns one run. Every loop iteration it

1. applies the operator commands waiting in its :class:`~executive.operator_queue.OperatorQueue`
   (pause, resume, step, abort, nudge: from :mod:`executive.remote`, Ctrl-C or a test), one
   at a time and only here, so the tree is never touched from two threads;
2. asks the safety layer (:mod:`executive.safety`) whether to stop: pack gone, pack fault,
   e-stop, tension over limit, telemetry stale. If so the tree is halted, the spindle
   switched off, the arm held and the run ends with that reason (paused or not);
3. unless paused, ticks the tree once, then records what changed (node transitions,
   blackboard entries from its :class:`~executive.blackboard_diff.BlackboardDiff`, the newest
   telemetry frame) in the journal and the recorder;
4. waits for the next tick: in lockstep it collects the reply of the advance by one tick
   period that it sent once the tree had ticked (``link.advance_begin`` / ``advance_end``);
   otherwise it sleeps until the next deadline of the wall schedule.

The link is a :class:`~skills.pack.link.PipelinedLinkLike` (the executive's
:class:`~executive.packlink.PackLink`; the tests' in-process fakes implement it too). In
lockstep the tick costs one round trip: the link holds the skill's setpoint and sends it,
with a heartbeat, on the tick's ``advance``; the advance goes out as soon as the tree has
ticked (the telemetry and truth the tick is recorded with are taken first), so the pack steps its physics while the executive journals and records
the tick, and its reply is collected at the end. A setpoint the pack refuses refuses that
advance whole (no time passes) and comes back to the skill from its next ``setpoint`` call, so
the skill fails with the pack's reason as before (one tick later, at the same mission time);
if no skill takes the refusal on that tick, the run halts with it.

Pause stops ticking but keeps every node's state: running skills get ``on_pause`` (they hold)
and the pack is told to hold; mission time freezes. Resume calls ``on_resume`` and carries on
from exactly where it stopped. Step ticks once while paused. Abort halts the tree and holds
the arm. Long work never blocks a tick: skills submit it to the worker pool they are given
(``executor``).
"""

from __future__ import annotations

import contextlib
import threading
import time
import traceback
from collections.abc import Callable, Mapping
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np
import py_trees
from py_trees.common import Status

from executive import tree as T
from executive.blackboard_diff import BLACKBOARD_JOURNAL_TICKS, BlackboardDiff, summarise
from executive.clock import MissionClock
from executive.journal import Journal
from executive.operator_queue import MAX_NUDGE_RAD, OperatorQueue, OperatorRequest, nudge_problem
from executive.safety import SafetyMonitor
from executive.schema import EXEC_PROVIDED_KEYS, NUDGE_KEY
from executive.truth import TruthReport
from skills.behaviours.base import Skill
from skills.pack import protocol as P
from skills.pack.heap import HeapTrimmer
from skills.pack.link import LinkError, PipelinedLinkLike, SetpointRefused

if TYPE_CHECKING:
    from executive.recording import Recorder
    from skills.models.arm import Arm
    from skills.world.model import World

__all__ = [
    "Executive",
    "RunResult",
    "RunEvents",
    "summarise",
    "EXIT_CODES",
    "MAX_NUDGE_RAD",
    "BLACKBOARD_JOURNAL_TICKS",
]

#: outcome -> exit code of ``onwing run``
EXIT_CODES = {"succeeded": 0, "failed": 1, "aborted": 1, "halted": 1}

#: how long a link-level command failure waits for the safety layer to name the cause, s (wall)
SETTLE_S = 0.1
#: the event levels said on the operator's terminal as well (``Executive(say=...)``)
SAID_LEVELS = frozenset({"warn", "warning", "error"})


@dataclass
class RunResult:
    """How a run ended."""

    outcome: str
    reason: str
    ticks: int
    sim_time_s: float
    results: dict[str, str] = field(default_factory=dict)
    tree_text: str = ""

    @property
    def exit_code(self) -> int:
        """0 succeeded, 1 anything else."""
        return EXIT_CODES.get(self.outcome, 1)


class RunEvents:
    """The event sink given to skills: forwards to the journal and (if any) the recorder."""

    def __init__(
        self, journal: Journal, recorder: Recorder | None = None, on_error: Callable[[str, Exception], None] | None = None
    ) -> None:
        self.journal = journal
        self.recorder = recorder
        self._on_error = on_error
        self.lines: list[tuple[str, str]] = []
        #: where warnings and errors are said as well (the operator's terminal), or None
        self.say: Callable[[str, str], None] | None = None

    def _rec(self, method: str, *args: Any, **kwargs: Any) -> None:
        if self.recorder is None:
            return
        try:
            getattr(self.recorder, method)(*args, **kwargs)
        except Exception as exc:  # noqa: BLE001 - a recorder problem must never stop the arm's run
            if self._on_error is not None:
                self._on_error(method, exc)

    def event(self, level: str, text: str) -> None:
        """A log line (debug, info, warn, error)."""
        self.lines.append((level, text))
        self.journal.write("event", level=level, text=text)
        self._rec("event", level, text)
        if self.say is not None and level.lower() in SAID_LEVELS:
            self.say(level, text)

    def image(self, camera: str, frame: P.CameraFrame) -> None:
        """A captured image (journal keeps only its size and time)."""
        self.journal.write("image", camera=camera, width=frame.width, height=frame.height, frame_time_s=frame.sim_time_s)
        self._rec("image", camera, frame)

    def points(self, name: str, points_mm: np.ndarray, *, static: bool = False) -> None:
        """A named point set / polyline in the base frame."""
        self.journal.write("points", name=name, n=int(np.asarray(points_mm).shape[0]))
        self._rec("points", name, points_mm, static=static)

    def scalar(self, name: str, value: float) -> None:
        """A named time-series value."""
        self.journal.write("scalar", name=name, value=float(value))
        self._rec("scalar", name, value)


class Executive:
    """One mission run: tree, clock, link, safety, journal, recorder.

    It keeps the tick loop and composes the pieces around it: the operator commands wait in an
    :class:`~executive.operator_queue.OperatorQueue` (``operators``), the blackboard's text and changes come
    from a :class:`~executive.blackboard_diff.BlackboardDiff`.

    Args:
        root: the built tree (see :func:`executive.tree.build_tree`).
        link: the pack link: in lockstep it carries the tick's setpoint on the advance, and
            its commands are journaled.
        clock: the mission clock.
        mission_name: for status and the journal.
        robot_id: for status.
        safety: the safety monitor (None: no checks, for tests of the tree alone).
        journal: the journal (None: in memory).
        recorder: the Rerun recorder (optional).
        arm, world: given to skills.
        blackboard: initial blackboard values.
        workers: threads in the worker pool given to skills.
        heartbeat_s: heartbeat period (None: no heartbeats).
        say: where what happens during the run is said, one line each (``onwing run``: stderr):
            every operator command (and its refusal), every skill's start and end, the pack's
            watchdog holds, faults and e-stops, warnings and errors. None: nothing is said
            (the journal and the recording have it all either way).
    """

    def __init__(
        self,
        root: py_trees.behaviour.Behaviour,
        link: PipelinedLinkLike,
        clock: MissionClock,
        *,
        mission_name: str = "mission",
        robot_id: str = "r1",
        safety: SafetyMonitor | None = None,
        journal: Journal | None = None,
        recorder: Recorder | None = None,
        arm: Arm | None = None,
        world: World | None = None,
        blackboard: Mapping[str, Any] | None = None,
        workers: int = 2,
        heartbeat_s: float | None = 0.1,
        say: Callable[[str], None] | None = None,
        turning: Any = None,
    ) -> None:
        if not isinstance(link, PipelinedLinkLike):
            raise TypeError(
                f"Executive: the link {type(link).__name__} does not implement skills.pack.link.PipelinedLinkLike "
                "(advance_begin/advance_end, batch_setpoints, setpoint_refusal, last_failure_wall, on_command): "
                "give it an executive.packlink.PackLink"
            )
        self.root = root
        self.say = say
        self._watchdog_holds = 0  # the link's count of watchdog holds already said
        self._pack_state = ""  # the pack's state in the newest frame said about
        self.link = link
        self.clock = clock
        self.mission_name = mission_name
        self.robot_id = robot_id
        self.safety = safety
        self.journal = journal or Journal(None)
        self.recorder = recorder
        self.arm = arm
        self.world = world
        self.turning = turning  # a TurningLinkLike (the turning tool) or None
        self.heartbeat_s = heartbeat_s
        self.executor = ThreadPoolExecutor(max_workers=workers, thread_name_prefix="skill")
        self._recorder_failed = False
        self.events = RunEvents(self.journal, recorder, self._recorder_error)
        if say is not None:
            self.events.say = lambda level, text: self._tell(f"{level}: {text}")
        self.state = "starting"
        self.reason = ""
        self.tick_count = 0
        self.result: RunResult | None = None
        self.operators = OperatorQueue()
        self.bb_diff = BlackboardDiff(BLACKBOARD_JOURNAL_TICKS, not_results=EXEC_PROVIDED_KEYS)
        self._paused_nodes: list[Skill] = []
        self._prev_status: dict[str, str] = {}
        self._last_done: dict[str, str] = {}  # path -> the last status other than INVALID each node had
        self._snap_tick = -1  # the tick the cached snapshot below belongs to
        self._snap: tuple[dict[str, str], list[str], dict[str, str]] = ({}, [], {})  # nodes, active path, blackboard
        self._last_tel: P.Telemetry | None = None  # the newest frame recorded (a new one is recorded once)
        self.listeners: list[Callable[[P.ExecStatus], None]] = []
        self._nudge_seq = 0
        self.metrics: dict[str, float] = {}  # latest metrics of the running skills (drift_mm, insertion_mm...)
        self.failures: list[tuple[str, str]] = []  # (node path, reason) of every skill failure, in order
        # lockstep: the tick's advance went out before the tick was recorded (its reply to collect)
        self._inflight = False
        self._advance_error: LinkError | None = None
        self._deferred_status: P.ExecStatus | None = None
        link.on_command = self._journal_command
        if clock.lockstep:
            link.batch_setpoints = True  # one round trip per tick (see the module docstring)
        # the simulator's truth beside the executive's own figures (empty on a real pack)
        self.truth = TruthReport(root, world, getattr(link, "true_profile", None), lambda **kw: self._rec("log_metrics", **kw))
        self._bb = py_trees.blackboard.Client(name="executive")
        for k, v in {**EXEC_PROVIDED_KEYS, **(blackboard or {})}.items():
            self._bb.register_key(key=k, access=py_trees.common.Access.WRITE)
            self._bb.set(k, v, overwrite=True)
        self.bb_diff.mark_initial()
        self._status_lock = threading.Lock()
        self._status: P.ExecStatus = self._make_status()

    def _journal_command(self, name: str, fields: Mapping[str, object], ack: P.Ack | None, error: str) -> None:
        out = {k: [round(x, 5) for x in v] if isinstance(v, list) else v for k, v in fields.items()}  # 10 nm: below any encoder
        if ack is not None:
            self.journal.write("cmd", command=name, **out, ok=ack.ok, ack_state=ack.state, ack_time_s=ack.sim_time_s, error=ack.error)
        else:
            self.journal.write("cmd", command=name, **out, ok=False, error=error)

    def _tell(self, text: str) -> None:
        """Say one line of what happened, stamped with the mission time (nothing without ``say``)."""
        if self.say is None:
            return
        with contextlib.suppress(Exception):  # a closed terminal must never stop the arm's run
            self.say(f"[{self.clock.now():8.2f} s] {text}")

    def _tell_pack(self, tel: P.Telemetry | None) -> None:
        """Say the pack's watchdog holds (counted by the link on every frame) and its faults and e-stops."""
        health = getattr(self.link, "health", None)
        holds = getattr(health, "watchdog_holds", 0)
        if isinstance(holds, int) and holds > self._watchdog_holds:
            n = holds - self._watchdog_holds
            self._watchdog_holds = holds
            text = "pack: its watchdog held the arm (no command or heartbeat in time), spindle off" + (f" ({n} times)" if n > 1 else "")
            self.events.event("warn", text)
        if tel is None or tel.state == self._pack_state:
            return
        before, self._pack_state = self._pack_state, tel.state
        if tel.state == "fault":
            self._tell_event("error", f"pack: fault: {'; '.join(tel.faults) or 'no reason given'}")
        elif tel.state == "estop":
            self._tell_event("error", f"pack: e-stop: {tel.estop_reason or 'no reason given'}")
        elif before in ("fault", "estop"):
            self._tell(f"pack: {before} cleared, now {tel.state}")

    def _tell_event(self, level: str, text: str) -> None:
        """An event for the journal and the recording, said as well."""
        self.events.event(level, text)
        if level.lower() not in SAID_LEVELS:
            self._tell(text)

    def _tell_skills(self, changes: Mapping[str, str]) -> None:
        """Say each skill that started, succeeded or failed this tick."""
        if self.say is None:
            return
        paths = T.node_paths(self.root)
        for p, st in changes.items():
            b = paths.get(p)
            if not isinstance(b, Skill) or st == "INVALID":
                continue
            if st == "RUNNING":
                self._tell(f"{p}: started")
            elif st == "SUCCESS":
                self._tell(f"{p}: succeeded")
            elif st == "FAILURE":
                why = b.failure_reason or b.feedback_message
                self._tell(f"{p}: failed" + (f": {why}" if why else ""))

    # ------------------------------------------------------------------ recorder guard
    def _recorder_error(self, method: str, exc: Exception) -> None:
        if not self._recorder_failed:
            self._recorder_failed = True
            self.journal.write("warning", text=f"recorder.{method} failed ({type(exc).__name__}: {exc}); recording stopped")
        self.events.recorder = None
        self.recorder = None

    def _rec(self, method: str, *args: Any, **kwargs: Any) -> None:
        self.events._rec(method, *args, **kwargs)

    # ------------------------------------------------------------------ setup
    def setup(self) -> bool:
        """Give every node the link, clock, events, arm, world and executor. False (run over) on error."""
        kwargs = {
            "link": self.link,
            "clock": self.clock,
            "events": self.events,
            "arm": self.arm,
            "world": self.world,
            "executor": self.executor,
            "turning": self.turning,
        }
        for node in self.root.iterate():
            try:
                node.setup(**kwargs)
            except Exception as exc:  # noqa: BLE001 - reported as the run's reason, never a traceback
                self.journal.write("error", text=f"setup of {node.name} failed", traceback=traceback.format_exc())
                self._finish("halted", f"setup of {node.name!r} failed: {type(exc).__name__}: {exc}")
                return False
        self.state = "running"
        self.journal.write("start", mission=self.mission_name, robot_id=self.robot_id, clock=self.clock.mode, tick_hz=self.clock.tick_hz)
        self._publish(force=True)
        return True

    # ------------------------------------------------------------------ operator commands (any thread)
    def request(
        self, cmd: str, *, yaw_rad: float = 0.0, pitch_rad: float = 0.0, operator: str = "", wait_s: float = 2.0
    ) -> tuple[bool, str]:
        """Queue an operator command and wait (up to ``wait_s``) for the loop to apply it.

        Returns:
            (accepted, error): error says why a command was refused.
        """
        return self.operators.request(cmd, yaw_rad=yaw_rad, pitch_rad=pitch_rad, operator=operator, wait_s=wait_s)

    def post(self, cmd: str, operator: str = "", *, yaw_rad: float = 0.0, pitch_rad: float = 0.0) -> OperatorRequest:
        """Queue a command without waiting (safe from a signal handler); the verdict lands in the returned request."""
        return self.operators.post(cmd, yaw_rad=yaw_rad, pitch_rad=pitch_rad, operator=operator)

    def interrupt(self) -> None:
        """Ctrl-C: the first pauses, a second aborts (safe from a signal handler)."""
        self.operators.interrupt()

    def status(self) -> P.ExecStatus:
        """The latest status snapshot (any thread)."""
        with self._status_lock:
            return self._status

    @property
    def finished(self) -> bool:
        """True once the run has ended."""
        return self.result is not None

    def _finished_now(self) -> bool:
        return self.result is not None

    def _apply(self, req: OperatorRequest) -> tuple[bool, str]:
        """Do one operator command (the loop's thread only); (accepted, why not)."""
        ok, err = True, ""
        who = req.who
        if self.finished:
            ok, err = False, f"the mission has already ended ({self.state})"
        elif req.cmd == "pause":
            if self.state == "running":
                self._pause(who)
        elif req.cmd == "resume":
            if self.state == "paused":
                self.operators.clear_interrupts()
                self._resume(who)
            else:
                ok, err = False, f"not paused (state {self.state}): nothing to resume"
        elif req.cmd == "step":
            if self.state == "paused":
                self._step()
            else:
                ok, err = False, f"step needs a paused mission (state {self.state}): pause first"
        elif req.cmd == "abort":
            self.journal.write("operator", command="abort", operator=who)
            self._tell(f"operator {who}: abort: the tree halts, the spindle stops, the pack holds the arm")
            self._finish("aborted", f"aborted by {who}")
        elif req.cmd == "nudge":
            ok, err = self._nudge(req.yaw_rad, req.pitch_rad, who)
        else:
            ok, err = False, f"unknown command {req.cmd!r}"
        if req.cmd != "abort" and ok:
            self.journal.write("operator", command=req.cmd, operator=who)
        elif not ok:
            self.journal.write("operator_refused", command=req.cmd, operator=who, error=err)
        self._tell_operator(req, ok, err)
        self._publish(force=True)
        return ok, err

    def _tell_operator(self, req: OperatorRequest, ok: bool, err: str) -> None:
        """Say an operator's command: what it did, or why it was refused (an abort is said before it halts the run)."""
        if not ok:
            self._tell(f"operator {req.who}: {req.cmd} refused: {err}")
        elif req.cmd == "pause":
            self._tell(f"operator {req.who}: pause: the mission waits, the pack holds the arm")
        elif req.cmd == "resume":
            self._tell(f"operator {req.who}: resume")
        elif req.cmd == "step":
            self._tell(f"operator {req.who}: step: one tick, paused again (tick {self.tick_count})")
        elif req.cmd == "nudge":
            self._tell(
                f"operator {req.who}: nudge yaw {np.degrees(req.yaw_rad):+.1f} deg, pitch {np.degrees(req.pitch_rad):+.1f} deg"
                " (the arm follows from its next advance)"
            )

    def _running_skills(self) -> list[Skill]:
        return [b for b in self.root.iterate() if isinstance(b, Skill) and b.status == Status.RUNNING]

    def _pause(self, who: str) -> None:
        self.state = "paused"
        self.clock.pause()
        self._paused_nodes = self._running_skills()
        for s in self._paused_nodes:
            self._hook(s, "on_pause")
        self._safe_hold()
        self.journal.write("pause", operator=who, running=[s.name for s in self._paused_nodes])
        self.events.event("info", f"paused by {who}")

    def _resume(self, who: str) -> None:
        for s in self._paused_nodes:
            if s.status == Status.RUNNING:
                self._hook(s, "on_resume")
        self._paused_nodes = []
        self.clock.resume()
        self.state = "running"
        self.journal.write("resume", operator=who)
        self.events.event("info", f"resumed by {who}")

    def _step(self) -> None:
        for s in self._paused_nodes:
            if s.status == Status.RUNNING:
                self._hook(s, "on_resume")
        self.clock.resume()
        self._tick()
        if not self.finished:
            self._advance()
        if not self.finished:
            self.clock.pause()
            self._paused_nodes = self._running_skills()
            for s in self._paused_nodes:
                self._hook(s, "on_pause")
            self._safe_hold()

    def _hook(self, s: Skill, name: str) -> None:
        try:
            if name == "on_pause":
                s.on_pause()
            else:
                s.on_resume()
        except Exception as exc:  # noqa: BLE001 - a skill's hook must not crash the run
            self.journal.write("error", text=f"{s.name}.{name} raised {type(exc).__name__}: {exc}", traceback=traceback.format_exc())

    def _nudge(self, yaw: float, pitch: float, who: str) -> tuple[bool, str]:
        why = nudge_problem(yaw, pitch)
        if why:
            return False, why
        consumers = [b for b in self._running_skills() if NUDGE_KEY in type(b).spec.reads]
        if not consumers:
            return False, "no endoscope-mode skill is running: nudge only steers the tip in endoscope mode"
        cur = self._bb.get(NUDGE_KEY)
        if isinstance(cur, dict):
            yaw += float(cur.get("yaw_rad", 0.0))
            pitch += float(cur.get("pitch_rad", 0.0))
        self._nudge_seq += 1
        self._bb.set(NUDGE_KEY, {"yaw_rad": float(yaw), "pitch_rad": float(pitch), "seq": self._nudge_seq}, overwrite=True)
        self.events.event("info", f"nudge by {who}: yaw {np.degrees(yaw):+.2f} deg, pitch {np.degrees(pitch):+.2f} deg (pending)")
        return True, ""

    # ------------------------------------------------------------------ the loop
    def run(self, max_ticks: int | None = None, max_wall_s: float | None = None) -> RunResult:
        """Run until the tree ends, the safety layer stops it, or an operator aborts.

        Args:
            max_ticks: stop (outcome halted) after this many ticks (tests).
            max_wall_s: stop (halted) after this much wall time.
        """
        if self.state == "starting" and not self.setup():
            assert self.result is not None
            return self.result
        t0 = time.monotonic()
        trimmer = HeapTrimmer()  # glibc keeps freed memory; give it back now and then
        try:
            while not self.finished:
                self.iterate()
                trimmer.maybe_trim()
                if max_ticks is not None and self.tick_count >= max_ticks and not self.finished:
                    self._finish("halted", f"stopped after {max_ticks} ticks (limit)")
                if max_wall_s is not None and time.monotonic() - t0 > max_wall_s and not self.finished:
                    self._finish("halted", f"stopped after {max_wall_s:g} s of wall time (limit)")
        except BaseException as exc:  # KeyboardInterrupt or a bug: leave the pack safe, then report
            if not self.finished:
                self.journal.write("error", text="loop error", traceback=traceback.format_exc())
                self._finish("halted", f"internal error: {type(exc).__name__}: {exc}")
            if not isinstance(exc, Exception):
                raise
        assert self.result is not None
        return self.result

    def iterate(self) -> None:
        """One loop iteration: commands, safety, tick (unless paused), pacing."""
        self.operators.drain(self._apply, self._finished_now)
        if self.finished:
            return
        if self._check_safety():
            return
        if self.heartbeat_s is not None:
            try:
                self.link.maybe_heartbeat(self.heartbeat_s)
            except LinkError as exc:
                if self._check_safety():
                    return
                self.journal.write("warning", text=f"heartbeat failed: {exc}")
        if self.state == "paused":
            self._publish()
            self.journal.flush()
            time.sleep(min(self.clock.tick_period_s, 0.02))
            return
        self._tick()
        if self.finished:
            return
        self._advance()
        if not self.finished and not self.clock.lockstep:
            self.clock.wait_next_tick()

    def _check_safety(self, settle: bool = False) -> bool:
        """Stop the run if the safety layer says so.

        Args:
            settle: a command just failed at the link level (a skill failed on it): give the
                pack's liveliness up to ``SETTLE_S`` to tell whether the pack went away, so the
                run ends with that cause rather than the skill's failure it caused.
        """
        if self.safety is None:
            return False
        why = self._safety_reason()
        if not why and settle and time.monotonic() - self.link.last_failure_wall < 1.0:
            end = time.monotonic() + SETTLE_S
            while not why and time.monotonic() < end:
                time.sleep(0.005)
                why = self._safety_reason()
        if why:
            self.journal.write("safety", reason=why)
            self._finish("halted", why)
            return True
        return False

    def _safety_reason(self) -> str | None:
        try:
            return self.safety.check(self.link) if self.safety is not None else None
        except Exception as exc:  # noqa: BLE001
            return f"safety check failed: {type(exc).__name__}: {exc}"

    def _advance(self) -> None:
        if not self.clock.lockstep:
            return
        inflight, self._inflight = self._inflight, False
        err, self._advance_error = self._advance_error, None
        try:
            if err is not None:
                raise err
            if inflight:
                self.link.advance_end()
            self.clock.advanced(self.clock.tick_period_s)  # used only by a clock without a pack time source
        except SetpointRefused as exc:
            self.journal.write("warning", text=f"{exc}: this tick's advance did not happen; the skill hears of it on its next setpoint")
        except LinkError as exc:
            if not self._check_safety():
                self._finish("halted", f"pack did not advance the clock: {exc}")
        finally:
            self.journal.flush()
            st, self._deferred_status = self._deferred_status, None
            if st is not None and not self.finished:
                self._publish(status=st)

    def _take_telemetry(self) -> P.Telemetry | None:
        """The newest telemetry frame if it is not the one the last tick recorded, else None."""
        tel = self.link.latest()
        if tel is self._last_tel:
            return None
        self._last_tel = tel
        return tel

    def _take_truth(self) -> P.Truth | None:
        """The simulator's newest truth frame (for the recorder and the truth figures; a real pack sends none)."""
        take = getattr(self.link, "take_new_truth", None)  # (test fakes of a pack may have none)
        return take() if take is not None else None

    def _begin_advance(self) -> tuple[P.Telemetry | None, P.Truth | None]:
        """Lockstep pipelining: take the telemetry and truth this tick is recorded with, then send
        the advance (the pack steps while the tick is recorded). Returns (telemetry, truth)."""
        tel, truth = self._take_telemetry(), self._take_truth()
        try:
            self.link.advance_begin(self.clock.tick_period_s)
            self._inflight = True
        except LinkError as exc:
            self._advance_error = exc
        return tel, truth

    def _tick(self) -> None:
        self.tick_count += 1
        now = self.clock.now()
        self.journal.tick, self.journal.sim_time_s = self.tick_count, now
        self._rec("begin_tick", self.tick_count, now)
        try:
            self.root.tick_once()
        except Exception as exc:  # noqa: BLE001 - a bug in a node: halt safely with the reason
            self.journal.write("error", text="exception in the tree", traceback=traceback.format_exc())
            self._finish("halted", f"internal error while ticking: {type(exc).__name__}: {exc}")
            return
        link = self.link
        if link.setpoint_refusal and self.root.status != Status.FAILURE:
            # the refusal of the last tick's setpoint: no skill called setpoint again to take it
            refusal, link.setpoint_refusal = link.setpoint_refusal, None
            self._record()
            self._finish("halted", f"{refusal} (the skill that sent it did not send another)")
            return
        taken: tuple[P.Telemetry | None, P.Truth | None] | None = None
        if self.clock.lockstep and self.root.status == Status.RUNNING:
            taken = self._begin_advance()
        self._record(taken)
        if self.root.status == Status.SUCCESS:
            self._finish("succeeded", "")
        elif self.root.status == Status.FAILURE:
            if self._check_safety(settle=True):  # the failure came from the pack going away or faulting: say that
                return
            reason = T.failure_reason(self.root) or "the tree failed"
            if self.failures and self.failures[0][1] not in reason:
                first = self.failures[0]
                reason += f" (first failure: {first[0].rsplit('/', 1)[-1]}: {first[1]})"
            self._finish("failed", reason)
        elif self._inflight:
            # the tick is done once its setpoint's record (written when the advance's reply comes)
            # is in the journal: its status goes out then (a status never runs ahead of the journal)
            self._deferred_status = self._make_status(fresh=False)
        else:
            self._publish()

    def _record(self, taken: tuple[P.Telemetry | None, P.Truth | None] | None = None) -> None:
        """Journal and record the tick; ``taken``: (telemetry, truth) taken already (else taken here)."""
        nodes = T.statuses(self.root)
        transition = self._journal_transitions(nodes)
        bb, bb_changes = self.bb_diff.changes()
        due = self.bb_diff.journal_due(self.tick_count, transition)
        if due is not None:
            self.journal.write("blackboard", changes=due)
        active = T.active_path(self.root)
        self._snap_tick, self._snap = self.tick_count, (nodes, active, bb)
        self._rec("log_tree", nodes, active, bb_changes)
        tel, truth = taken if taken is not None else (self._take_telemetry(), self._take_truth())
        if tel is not None:
            self._rec("log_telemetry", tel)
            if self.tick_count % 10 == 1:
                self.journal.write(
                    "telemetry",
                    seq=tel.seq,
                    pack_time_s=tel.sim_time_s,
                    state=tel.state,
                    drum_feed_mm=tel.drum_feed_mm,
                    max_tension_n=max(tel.tension_n) if tel.tension_n else 0.0,
                    faults=tel.faults,
                )
        self._record_metrics(tel)
        self._tell_pack(tel)
        if truth is not None:
            self._rec("log_truth", truth)
        if truth is not None or self.truth.frames:
            latest = self.link.latest() if tel is None else tel
            self.truth.observe(truth, float(latest.drum_feed_mm) if latest is not None else None)
        self.journal.flush()

    def _journal_transitions(self, nodes: dict[str, str]) -> bool:
        """Journal the nodes whose status changed this tick (and the skills that failed); True if any did."""
        prev = self._prev_status
        changes = {p: s for p, s in nodes.items() if prev.get(p, "INVALID") != s}
        self._prev_status = nodes
        self._last_done.update({p: s for p, s in changes.items() if s != "INVALID"})
        if not changes:
            return False
        self.journal.write("tree", changes=changes)
        self._tell_skills(changes)
        paths = None
        for p, st in changes.items():
            if st == "FAILURE":
                paths = paths or T.node_paths(self.root)
                b = paths.get(p)
                if isinstance(b, Skill):
                    why = b.failure_reason or b.feedback_message
                    if why:
                        self.failures.append((p, why))
                        self.journal.write("failure", node=p, reason=why)
        return True

    def _record_metrics(self, tel: P.Telemetry | None) -> None:
        """The running skills' metrics (``last_metrics``) and the measured insertion, to the recorder."""
        metrics: dict[str, float] = {}
        for b in self._running_skills():
            metrics.update({k: float(v) for k, v in b.last_metrics.items() if isinstance(v, int | float) and not isinstance(v, bool)})
        if tel is not None:
            metrics["insertion_mm"] = float(tel.drum_feed_mm)
        if metrics:
            self.metrics = metrics
            self._rec("log_metrics", **metrics)

    def _safe_hold(self) -> None:
        try:
            if self.link.alive():
                self.link.hold()
        except LinkError as exc:
            self.journal.write("warning", text=f"hold failed: {exc}")

    def _halt_tree(self) -> None:
        """Halt every running node (one by one if a terminate hook raises)."""
        if self.root.status != Status.RUNNING:
            return
        try:
            self.root.stop(Status.INVALID)
        except Exception:  # noqa: BLE001 - a terminate hook failed: halt the rest one by one
            self.journal.write("error", text="halting the tree raised", traceback=traceback.format_exc())
            for b in list(self.root.iterate()):
                if b.status == Status.RUNNING:
                    try:
                        b.stop(Status.INVALID)
                    except Exception:  # noqa: BLE001
                        self.journal.write("error", text=f"halting {b.name} raised", traceback=traceback.format_exc())
                        b.status = Status.INVALID

    def _finish(self, outcome: str, reason: str) -> None:
        if self.finished:
            return
        # before the halt, each node as it last was: what had succeeded (a selector that moved on
        # forgets it), what was running ([*])
        now = {p: s for p, s in T.statuses(self.root).items() if s != "INVALID"}
        tree_text = T.render_statuses(self.root, {**self._last_done, **now})
        self._halt_tree()
        try:
            if self.link.alive():
                self.link.spindle(False, 0.0)
        except LinkError as exc:
            self.journal.write("warning", text=f"spindle off failed: {exc}")
        self._safe_hold()
        self.state = outcome
        self.reason = reason
        results = self.bb_diff.results()
        truth = self.truth.results()
        if truth:  # simulator only, labelled as truth: beside the executive's own figures
            results.update({k: summarise(v, 400) for k, v in truth.items()})
            self.journal.write("truth", **{k: dict(v) for k, v in truth.items()}, notes=list(self.truth.notes))
        self.result = RunResult(outcome, reason, self.tick_count, self.clock.now(), results, tree_text)
        self.events.event("info" if outcome == "succeeded" else "error", f"mission {outcome}" + (f": {reason}" if reason else ""))
        pending = self.bb_diff.take_pending()
        if pending:
            self.journal.write("blackboard", changes=pending)
        self.journal.write("outcome", outcome=outcome, reason=reason, results=results)
        self.journal.flush()
        self._publish(force=True)
        self.executor.shutdown(wait=False, cancel_futures=True)

    # ------------------------------------------------------------------ status
    def _make_status(self, fresh: bool = True) -> P.ExecStatus:
        if not fresh and self._snap_tick == self.tick_count and self.tick_count and not self.finished:
            nodes, active, bb = self._snap  # what this tick recorded: the same, computed once
        else:
            nodes = T.statuses(self.root)
            active = T.active_path(self.root) if self.tick_count else []
            bb = self.bb_diff.snapshot()
        return P.ExecStatus(
            schema=P.SCHEMA,
            robot_id=self.robot_id,
            mission=self.mission_name,
            state=self.state,  # type: ignore[arg-type]
            tick=self.tick_count,
            sim_time_s=self.clock.now(),
            active_path=list(active),
            nodes=dict(nodes),
            blackboard=dict(bb),
            reason=self.reason,
        )

    def _publish(self, force: bool = False, status: P.ExecStatus | None = None) -> None:
        st = status if status is not None else self._make_status(fresh=force)
        with self._status_lock:
            self._status = st
        for fn in list(self.listeners):
            try:
                fn(st)
            except Exception as exc:  # noqa: BLE001 - a display or publisher must not stop the run
                self.journal.write("warning", text=f"status listener failed: {exc}")
