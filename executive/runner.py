"""The tick loop: ticks the mission tree on the mission clock, under the safety layer.

:class:`Executive` owns one run. Every loop iteration it

1. applies queued operator commands (pause, resume, step, abort, nudge: from
   :mod:`executive.remote`, Ctrl-C or a test), one at a time and only here, so the tree is
   never touched from two threads;
2. asks the safety layer (:mod:`executive.safety`) whether to stop: pack gone, pack fault,
   e-stop, tension over limit, telemetry stale. If so the tree is halted, the spindle
   switched off, the arm held and the run ends with that reason (paused or not);
3. unless paused, ticks the tree once, then records what changed (node transitions,
   blackboard entries, telemetry) in the journal and the recorder;
4. waits for the next tick: in lockstep it advances the pack by one tick period
   (``link.advance``); otherwise it sleeps until the next deadline of the wall schedule.

In lockstep with a :class:`~executive.packlink.PackLink` the tick costs one round trip: the
link holds the skill's setpoint and sends it, with a heartbeat, on the tick's ``advance``; the
advance goes out as soon as the tree has ticked (the telemetry and truth the tick is recorded
with are taken first), so the pack steps its physics while the executive journals and records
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

import queue
import sys
import threading
import time
import traceback
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import py_trees
from py_trees.common import Status

try:  # the formatter np.array2string uses for floats (an internal: summarise falls back without it)
    from numpy._core.arrayprint import FloatingFormat as _FloatingFormat  # type: ignore[attr-defined]
except ImportError:  # pragma: no cover - another numpy layout
    _FloatingFormat = None  # type: ignore[assignment,misc]

from executive import tree as T
from executive.clock import MissionClock
from executive.journal import Journal
from executive.safety import SafetyMonitor
from executive.schema import EXEC_PROVIDED_KEYS, NUDGE_KEY
from skills.behaviours.base import Skill
from skills.pack import protocol as P
from skills.pack.heap import HeapTrimmer
from skills.pack.link import LinkError, SetpointRefused

__all__ = ["Executive", "RunResult", "RunEvents", "summarise", "EXIT_CODES", "MAX_NUDGE_RAD"]

#: outcome -> exit code of ``onwing run``
EXIT_CODES = {"succeeded": 0, "failed": 1, "aborted": 1, "halted": 1}

#: blackboard changes are journaled at every tree transition and otherwise every this many ticks
BLACKBOARD_JOURNAL_TICKS = 25

#: how long a link-level command failure waits for the safety layer to name the cause, s (wall)
SETTLE_S = 0.1

#: largest single nudge, rad (about 20 deg): bigger steps are refused
MAX_NUDGE_RAD = 0.35


def _head_text(head: np.ndarray) -> str:
    """``np.array2string(head, precision=3, separator=",")`` for up to 6 values, faster for finite floats."""
    if _FloatingFormat is not None and head.dtype.kind == "f" and head.size > 0 and bool(np.all(np.isfinite(head))):
        try:
            fmt = _FloatingFormat(head, 3, "maxprec", False, "-", legacy=sys.maxsize)
            text = "[" + ",".join(fmt(x) for x in head) + "]"
            if len(text) <= 70:  # no line wrapping to mimic
                return text
        except Exception:  # noqa: BLE001 - numpy's internals moved: the public function below
            pass
    return np.array2string(head, precision=3, separator=",")


def summarise(value: Any, n: int = 100) -> str:
    """A short, readable rendering of a blackboard value."""
    if isinstance(value, np.ndarray):
        s = f"array{value.shape} " + _head_text(value.ravel()[:6])
    elif isinstance(value, float):
        s = f"{value:.6g}"
    else:
        s = repr(value)
    return s if len(s) <= n else s[: n - 3] + "..."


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

    def __init__(self, journal: Journal, recorder: Any = None, on_error: Callable[[str, Exception], None] | None = None) -> None:
        self.journal = journal
        self.recorder = recorder
        self._on_error = on_error
        self.lines: list[tuple[str, str]] = []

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


@dataclass
class _Request:
    cmd: str
    yaw_rad: float = 0.0
    pitch_rad: float = 0.0
    operator: str = ""
    done: threading.Event = field(default_factory=threading.Event)
    ok: bool = False
    error: str = ""


class Executive:
    """One mission run: tree, clock, link, safety, journal, recorder.

    Args:
        root: the built tree (see :func:`executive.tree.build_tree`).
        link: the pack link (:class:`executive.packlink.PackLink` or a fake with the same methods).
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
    """

    def __init__(
        self,
        root: py_trees.behaviour.Behaviour,
        link: Any,
        clock: MissionClock,
        *,
        mission_name: str = "mission",
        robot_id: str = "r1",
        safety: SafetyMonitor | None = None,
        journal: Journal | None = None,
        recorder: Any = None,
        arm: Any = None,
        world: Any = None,
        blackboard: dict[str, Any] | None = None,
        workers: int = 2,
        heartbeat_s: float | None = 0.1,
    ) -> None:
        self.root = root
        self.link = link
        self.clock = clock
        self.mission_name = mission_name
        self.robot_id = robot_id
        self.safety = safety
        self.journal = journal or Journal(None)
        self.recorder = recorder
        self.arm = arm
        self.world = world
        self.heartbeat_s = heartbeat_s
        self.executor = ThreadPoolExecutor(max_workers=workers, thread_name_prefix="skill")
        self._recorder_failed = False
        self.events = RunEvents(self.journal, recorder, self._recorder_error)
        self.state = "starting"
        self.reason = ""
        self.tick_count = 0
        self.result: RunResult | None = None
        self._requests: queue.Queue[_Request] = queue.Queue()
        self._interrupts = 0
        self._paused_nodes: list[Skill] = []
        self._prev_status: dict[str, str] = {}
        self._prev_bb: dict[str, str] = {}
        self._pending_bb: dict[str, str] = {}
        self._snap_tick = -1  # the tick the cached snapshot below belongs to
        self._snap: tuple[dict[str, str], list[str], dict[str, str]] = ({}, [], {})  # nodes, active path, blackboard
        self._summaries: dict[str, tuple[Any, ...]] = {}  # blackboard arrays already summarised: dtype, bytes, text, shape
        self._status_lock = threading.Lock()
        self._status: P.ExecStatus = self._make_status()
        self.listeners: list[Callable[[P.ExecStatus], None]] = []
        self._nudge_seq = 0
        self.metrics: dict[str, float] = {}  # latest metrics of the running skills (drift_mm, insertion_mm...)
        self.failures: list[tuple[str, str]] = []  # (node path, reason) of every skill failure, in order
        self._advance_sent = False
        self._advance_error: LinkError | None = None
        self._deferred_status: P.ExecStatus | None = None
        if clock.lockstep and hasattr(link, "batch_setpoints") and hasattr(link, "advance_begin"):
            link.batch_setpoints = True  # one round trip per tick (see the module docstring)
        self._bb = py_trees.blackboard.Client(name="executive")
        initial = {**EXEC_PROVIDED_KEYS, **(blackboard or {})}
        for k, v in initial.items():
            self._bb.register_key(key=k, access=py_trees.common.Access.WRITE)
            self._bb.set(k, v, overwrite=True)
        self._initial_bb = self._blackboard()
        if hasattr(link, "on_command"):
            link.on_command = self._journal_command

    def _journal_command(self, name: str, fields: dict[str, Any], ack: P.Ack | None, error: str) -> None:
        fields = {k: [round(x, 5) for x in v] if isinstance(v, list) else v for k, v in fields.items()}  # 10 nm: below any encoder
        if ack is not None:
            self.journal.write("cmd", command=name, **fields, ok=ack.ok, ack_state=ack.state, ack_time_s=ack.sim_time_s, error=ack.error)
        else:
            self.journal.write("cmd", command=name, **fields, ok=False, error=error)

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
        if cmd not in ("pause", "resume", "step", "abort", "nudge"):
            return False, f"unknown command {cmd!r}: use one of pause, resume, step, abort, nudge"
        req = _Request(cmd, yaw_rad, pitch_rad, operator)
        self._requests.put(req)
        if not req.done.wait(wait_s):
            return False, f"{cmd}: the executive did not handle the command within {wait_s:g} s"
        return req.ok, req.error

    def post(self, cmd: str, operator: str = "") -> None:
        """Queue a command without waiting (safe from a signal handler)."""
        self._requests.put(_Request(cmd, operator=operator))

    def interrupt(self) -> None:
        """Ctrl-C: the first pauses, a second aborts (safe from a signal handler)."""
        self._interrupts += 1
        self.post("pause" if self._interrupts == 1 else "abort", operator="Ctrl-C")

    def status(self) -> P.ExecStatus:
        """The latest status snapshot (any thread)."""
        with self._status_lock:
            return self._status

    @property
    def finished(self) -> bool:
        """True once the run has ended."""
        return self.result is not None

    def _apply(self, req: _Request) -> None:
        ok, err = True, ""
        who = req.operator or "operator"
        if self.finished:
            ok, err = False, f"the mission has already ended ({self.state})"
        elif req.cmd == "pause":
            if self.state == "running":
                self._pause(who)
        elif req.cmd == "resume":
            if self.state == "paused":
                self._interrupts = 0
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
            self._finish("aborted", f"aborted by {who}")
        elif req.cmd == "nudge":
            ok, err = self._nudge(req.yaw_rad, req.pitch_rad, who)
        req.ok, req.error = ok, err
        if req.cmd != "abort" and ok:
            self.journal.write("operator", command=req.cmd, operator=who)
        elif not ok:
            self.journal.write("operator_refused", command=req.cmd, operator=who, error=err)
        req.done.set()
        self._publish(force=True)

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
            getattr(s, name)()
        except Exception as exc:  # noqa: BLE001 - a skill's hook must not crash the run
            self.journal.write("error", text=f"{s.name}.{name} raised {type(exc).__name__}: {exc}", traceback=traceback.format_exc())

    def _nudge(self, yaw: float, pitch: float, who: str) -> tuple[bool, str]:
        if not (np.isfinite(yaw) and np.isfinite(pitch)):
            return False, "nudge angles must be finite"
        if abs(yaw) > MAX_NUDGE_RAD or abs(pitch) > MAX_NUDGE_RAD:
            return (
                False,
                f"nudge of ({np.degrees(yaw):.1f}, {np.degrees(pitch):.1f}) deg exceeds {np.degrees(MAX_NUDGE_RAD):.0f} deg per axis",
            )
        if yaw == 0.0 and pitch == 0.0:
            return False, "nudge needs a non-zero --yaw-deg or --pitch-deg"
        consumers = [
            b
            for b in self.root.iterate()
            if isinstance(b, Skill) and b.status == Status.RUNNING and NUDGE_KEY in getattr(type(b).spec, "reads", ())
        ]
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
        while not self.finished:
            try:
                req = self._requests.get_nowait()
            except queue.Empty:
                break
            self._apply(req)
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
        if not why and settle and time.monotonic() - getattr(self.link, "last_failure_wall", -1e9) < 1.0:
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
        sent, self._advance_sent = self._advance_sent, False
        err, self._advance_error = self._advance_error, None
        try:
            if err is not None:
                raise err
            if sent:
                self.link.advance_end()
            else:
                self.link.advance(self.clock.tick_period_s)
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

    def _begin_advance(self) -> tuple[Any, Any]:
        """Lockstep pipelining: take the telemetry and truth this tick is recorded with, then send
        the advance (the pack steps while the tick is recorded). Returns (telemetry, truth)."""
        tel = self.link.take_new_telemetry() if hasattr(self.link, "take_new_telemetry") else None
        truth = self.link.take_new_truth() if hasattr(self.link, "take_new_truth") else None
        try:
            self.link.advance_begin(self.clock.tick_period_s)
            self._advance_sent = True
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
        refusal = getattr(self.link, "setpoint_refusal", None)
        if refusal and self.root.status != Status.FAILURE:
            # the refusal of the last tick's setpoint: no skill called setpoint again to take it
            self.link.setpoint_refusal = None
            self._record()
            self._finish("halted", f"{refusal} (the skill that sent it did not send another)")
            return
        snap: tuple[Any, Any] | None = None
        if self.clock.lockstep and self.root.status == Status.RUNNING and getattr(self.link, "batch_setpoints", False):
            snap = self._begin_advance()
        self._record(snap)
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
        elif self._advance_sent:
            # the tick is done once its setpoint's record (written when the advance's reply comes)
            # is in the journal: its status goes out then (a status never runs ahead of the journal)
            self._deferred_status = self._make_status(fresh=False)
        else:
            self._publish()

    def _record(self, snap: tuple[Any, Any] | None = None) -> None:
        """Journal and record the tick; ``snap``: (telemetry, truth) taken already (else taken here)."""
        nodes = T.statuses(self.root)
        changes = {p: s for p, s in nodes.items() if self._prev_status.get(p, "INVALID") != s}
        if changes:
            self.journal.write("tree", changes=changes)
            paths = None
            for p, st in changes.items():
                if st == "FAILURE":
                    paths = paths or T.node_paths(self.root)
                    b = paths.get(p)
                    why = (getattr(b, "failure_reason", "") or getattr(b, "feedback_message", "")) if b is not None else ""
                    if why and isinstance(b, Skill):
                        self.failures.append((p, why))
                        self.journal.write("failure", node=p, reason=why)
        self._prev_status = nodes
        bb = self._blackboard()
        bb_changes = {k: v for k, v in bb.items() if self._prev_bb.get(k) != v}
        self._pending_bb.update(bb_changes)
        if self._pending_bb and (changes or self.tick_count % BLACKBOARD_JOURNAL_TICKS == 0):
            # journal entries that change every tick (q_cmd...) at most every few ticks, and at every transition
            self.journal.write("blackboard", changes=self._pending_bb)
            self._pending_bb = {}
        self._prev_bb = bb
        active = T.active_path(self.root)
        self._snap_tick, self._snap = self.tick_count, (nodes, active, bb)
        self._rec("log_tree", nodes, active, bb_changes)
        if snap is not None:
            tel, truth = snap
        else:
            tel = self.link.take_new_telemetry() if hasattr(self.link, "take_new_telemetry") else None
            truth = self.link.take_new_truth() if hasattr(self.link, "take_new_truth") else None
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
        metrics: dict[str, float] = {}
        for b in self.root.iterate():
            lm = getattr(b, "last_metrics", None) if b.status == Status.RUNNING else None
            if isinstance(lm, dict):
                metrics.update({k: float(v) for k, v in lm.items() if isinstance(v, int | float) and not isinstance(v, bool)})
        if tel is not None:
            metrics["insertion_mm"] = float(tel.drum_feed_mm)
        if metrics:
            self.metrics = metrics
            self._rec("log_metrics", **metrics)
        if truth is not None:
            self._rec("log_truth", truth)
        self.journal.flush()

    def _blackboard(self) -> dict[str, str]:
        out = {}
        cache = self._summaries
        for k, v in py_trees.blackboard.Blackboard.storage.items():
            key = k.lstrip("/")
            if isinstance(v, np.ndarray) and not v.dtype.hasobject:
                # an array's summary (its shape and first 6 values) costs ~50 us: redo it only when those change
                raw = v.ravel()[:6].tobytes()
                hit = cache.get(key)
                if hit is not None and hit[0] == v.dtype.num and hit[1] == raw and len(hit) == 4 and hit[3] == v.shape:
                    out[key] = hit[2]
                    continue
                text = summarise(v)
                cache[key] = (v.dtype.num, raw, text, v.shape)  # type: ignore[assignment]
                out[key] = text
            else:
                out[key] = summarise(v)
        return out

    def _safe_hold(self) -> None:
        try:
            if self.link.alive():
                self.link.hold()
        except LinkError as exc:
            self.journal.write("warning", text=f"hold failed: {exc}")

    def _finish(self, outcome: str, reason: str) -> None:
        if self.finished:
            return
        if self.root.status == Status.RUNNING:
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
        tree_text = T.render(self.root)
        try:
            if self.link.alive():
                self.link.spindle(False, 0.0)
        except LinkError as exc:
            self.journal.write("warning", text=f"spindle off failed: {exc}")
        self._safe_hold()
        self.state = outcome
        self.reason = reason
        bb = self._blackboard()
        results = {k: v for k, v in bb.items() if k not in EXEC_PROVIDED_KEYS and self._initial_bb.get(k) != v}
        self.result = RunResult(outcome, reason, self.tick_count, self.clock.now(), results, tree_text)
        self.events.event("info" if outcome == "succeeded" else "error", f"mission {outcome}" + (f": {reason}" if reason else ""))
        if self._pending_bb:
            self.journal.write("blackboard", changes=self._pending_bb)
            self._pending_bb = {}
        self.journal.write("outcome", outcome=outcome, reason=reason, results=results)
        self.journal.flush()
        self._publish(force=True)
        self.executor.shutdown(wait=False, cancel_futures=True)

    # ------------------------------------------------------------------ status
    def _make_status(self, fresh: bool = True) -> P.ExecStatus:
        if not fresh and getattr(self, "_snap_tick", -1) == self.tick_count and self.tick_count and not self.finished:
            nodes, active, bb = self._snap  # what this tick recorded: the same, computed once
        else:
            nodes = T.statuses(self.root)
            active = T.active_path(self.root) if self.tick_count else []
            bb = self._blackboard() if hasattr(self, "_prev_bb") else {}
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
