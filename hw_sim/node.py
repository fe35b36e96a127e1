"""The simulated pack as a Zenoh node: queryables, publishers, liveliness, the clock loop.

Threads: Zenoh calls the queryable callbacks on its own threads; they only put the query in
an inbox (never any work: callbacks of one entity run one at a time, and the GIL is shared).
The main thread owns the :class:`~hw_sim.sim.PackSim`: it decodes and carries out commands
and steps the physics, the motors and the watchdog. It never sends anything itself: every
publication and every reply goes into the :class:`Outbox`, which a sender thread of its own
empties in order (so the frames of an ``advance`` still go out before its reply). A link that
stops taking data (a cut cable: TCP neither fails nor moves, and Zenoh's congestion control
blocks a ``put`` up to seconds) stalls that thread alone; the control loop goes on, its
watchdog holds the arm on time, and publications beyond the outbox's bound are dropped (the
telemetry's sequence numbers show the gap). Camera captures, which render images, and the simulator-only profile queries
(``pack/truth/profile``) run on a worker thread of their own so that they never delay a command.

Describe: the pack serves ``pack/describe`` (its :class:`~skills.pack.protocol.PackDescription`:
robot name, sections, spools, cables, the SHA-256 of its arm as designed) and holds a second liveliness
token whose key carries the same counts. Commands must name this robot: a query whose key
expression has wildcards (``onwing/@v1/*/pack/cmd/estop``) is refused, except ``state``.

Memory: the main loop gives the C heap's free memory back to the system every 5 s of wall
time (:class:`skills.pack.heap.HeapTrimmer`): freed memory that glibc would otherwise keep (49 MB
after nine demos in a soak). Over a soak of 35 demos the pack's resident size stayed within
287.6-291.9 MB from the 5th on (``docs/safety.md``, Load and soak).

Clocks: ``lockstep`` (time moves only by ``advance`` commands), ``realtime`` and ``xN``
(N times faster than the wall clock; telemetry frames stay at the telemetry rate of wall
time, each covering N periods of simulated time).

Shutdown: :meth:`PackNode.stop` (called from the SIGTERM / SIGINT handlers) makes the main
loop leave within one inbox timeout (50 ms); the liveliness token, every queryable and the
session are then closed on every exit path.
"""

from __future__ import annotations

import collections
import contextlib
import gc
import logging
import os
import queue
import threading
import time
from dataclasses import dataclass
from typing import Any

import zenoh

from hw_sim.sim import PackSim
from skills.pack import protocol as P
from skills.pack import turning as TP
from skills.pack.heap import HeapTrimmer
from skills.pack.netconfig import zenoh_error_text

__all__ = ["PackNode", "ClockSpec", "parse_clock", "Outbox", "OUTBOX_MAX"]

log = logging.getLogger("hw_sim")

_POLL_S = 0.05
_JSON = "application/json"
_MSGPACK = "application/msgpack"
#: messages the outbox holds before it drops the oldest publication (2 s of 500 Hz telemetry)
OUTBOX_MAX = 1000
#: realtime/xN: a loop this far behind the wall clock drops the lost time instead of catching up
#: in a burst (during which simulated time would run faster than the commands could arrive), s
RESYNC_S = 0.02
#: ... and says so when it lost more than this, s
OVERRUN_LOG_S = 0.1
#: the control loop's nice value, where the process may raise a thread's priority
LOOP_NICE = -10
#: read-only commands that may be sent to many packs at once (a key expression with wildcards)
_MANY_OK = frozenset({"state"})


class Outbox:
    """What the pack sends, sent in order by a thread of its own, never by the control loop.

    :meth:`publish` and :meth:`reply` return at once. When more than ``maxlen`` messages wait
    (the link has stopped taking them), the oldest publication is dropped and counted
    (:attr:`dropped`); replies are kept. The sender logs when it starts dropping and, once the
    link takes data again, how many it dropped and for how long.
    """

    def __init__(self, maxlen: int = OUTBOX_MAX) -> None:
        self.maxlen = maxlen
        self._q: collections.deque[tuple[Any, ...]] = collections.deque()
        self._cv = threading.Condition()
        self._closed = False
        self.dropped = 0
        self.sent = 0
        self._drop_start: float | None = None
        self._dropped_at_start = 0
        self._thread = threading.Thread(target=self._run, name="outbox", daemon=True)
        self._thread.start()

    def publish(self, pub: Any, payload: bytes) -> None:
        """Queue a publication."""
        self._put(("pub", pub, payload))

    def reply(self, query: Any, key: Any, payload: bytes, encoding: str, *, error: bool = False) -> None:
        """Queue a reply (or an error reply) to ``query``; the query is finished after it."""
        self._put(("err" if error else "reply", query, key, payload, encoding))

    def _put(self, item: tuple[Any, ...]) -> None:
        with self._cv:
            if self._closed:
                if item[0] != "pub":
                    item[1].drop()
                return
            if len(self._q) >= self.maxlen:
                self._drop_one()
            self._q.append(item)
            self._cv.notify()

    def _drop_one(self) -> None:
        for i, it in enumerate(self._q):
            if it[0] == "pub":
                del self._q[i]
                break
        else:
            it = self._q.popleft()
            it[1].drop()
        self.dropped += 1
        if self._drop_start is None:
            self._drop_start = time.monotonic()
            self._dropped_at_start = self.dropped - 1
            log.warning("outbox: the link is not taking data: dropping the oldest publications (the control loop goes on)")

    def _run(self) -> None:
        while True:
            with self._cv:
                while not self._q and not self._closed:
                    self._cv.wait()
                if not self._q:
                    return
                item = self._q.popleft()
            self._send(item)
            if self._drop_start is not None and not self._q:
                n = self.dropped - self._dropped_at_start
                log.warning(
                    "outbox: the link takes data again: %d publications dropped over %.1f s", n, time.monotonic() - self._drop_start
                )
                self._drop_start = None

    def _send(self, item: tuple[Any, ...]) -> None:
        kind = item[0]
        try:
            if kind == "pub":
                item[1].put(item[2])
            elif kind == "reply":
                item[1].reply(item[2], item[3], encoding=item[4])
            else:
                item[1].reply_err(item[3], encoding=item[4])
            self.sent += 1
        except zenoh.ZError as exc:
            log.warning("could not send (%s): %s", kind, zenoh_error_text(exc))
        except Exception:  # a bug must not end the sender: the control loop depends on it
            log.exception("outbox: sending failed")
        finally:
            if kind != "pub":
                with contextlib.suppress(Exception):
                    item[1].drop()

    def close(self, timeout_s: float = 1.0) -> None:
        """Send what is queued (within ``timeout_s``), then stop; queries left are dropped."""
        with self._cv:
            self._closed = True
            self._cv.notify()
        self._thread.join(timeout_s)
        with self._cv:
            left, self._q = list(self._q), collections.deque()
        for it in left:
            if it[0] != "pub":
                with contextlib.suppress(Exception):
                    it[1].drop()


def _raise_all_threads(nice: int) -> None:
    """Set every thread of this process to ``nice`` where allowed (Linux: nice is per thread)."""
    try:
        tids = [int(t) for t in os.listdir("/proc/self/task")]
    except OSError:
        tids = [threading.get_native_id()]
    for tid in tids:
        with contextlib.suppress(OSError, AttributeError):
            os.setpriority(os.PRIO_PROCESS, tid, nice)


@dataclass(frozen=True)
class ClockSpec:
    """``lockstep``, or wall-clock driven with a speed factor (1.0 = realtime)."""

    lockstep: bool
    factor: float = 1.0

    def __str__(self) -> str:
        return "lockstep" if self.lockstep else ("realtime" if self.factor == 1.0 else f"x{self.factor:g}")


def parse_clock(text: str) -> ClockSpec:
    """Parse ``lockstep``, ``realtime`` or ``xN`` (N > 0, e.g. ``x10``, ``x0.5``).

    Raises:
        ValueError: anything else.
    """
    t = text.strip().lower()
    if t == "lockstep":
        return ClockSpec(True)
    if t == "realtime":
        return ClockSpec(False, 1.0)
    if t.startswith("x"):
        try:
            f = float(t[1:])
        except ValueError:
            f = -1.0
        if f > 0 and f <= 1000:
            return ClockSpec(False, f)
    raise ValueError(f"invalid clock {text!r}: use lockstep, realtime or xN (N in (0, 1000], e.g. x10)")


class PackNode:
    """Serves one :class:`PackSim` over Zenoh.

    Args:
        sim: the pack simulation (its ``publish`` is replaced by this node's).
        robot_id: the robot id of the key expressions.
        config: the ``zenoh.Config`` of the session.
        clock: the clock.
        robot_sha256: SHA-256 (hex) of the robot file's arm as designed, for the description.
    """

    def __init__(self, sim: PackSim, robot_id: str, config: Any, clock: ClockSpec, robot_sha256: str = "0" * 64) -> None:
        self.sim = sim
        self.keys = P.Keys(robot_id)
        self.config = config
        self.clock = clock
        self.inbox: queue.SimpleQueue[tuple[str, Any]] = queue.SimpleQueue()
        self.camera_inbox: queue.SimpleQueue[Any] = queue.SimpleQueue()
        self._stop = threading.Event()
        self._pubs: dict[str, Any] = {}
        self.sim.publish = self._publish
        self.ready = threading.Event()
        self.outbox: Outbox | None = None
        arm = sim.arm
        self.description = P.PackDescription(
            schema=P.SCHEMA,
            robot_id=robot_id,
            robot_name=arm.name,
            sections=arm.n_sections,
            spools=sim.counts.spools,
            cables=sim.counts.cables,
            robot_sha256=robot_sha256,
            length_mm=round(arm.total_length_mm, 6),
            stroke_mm=arm.spool.stroke_mm,
            clock=str(clock),
            telemetry_hz=1e9 / sim.period_ns,
            watchdog_ms=sim.watchdog_ns / 1e6,
            simulator=True,
            cameras=["left", "right"] if sim.env is not None else [],
            software="onwing hw_sim",
        )
        self._description_bytes = P.encode(self.description)
        #: wall time (monotonic) of the last heartbeat taken, and the gaps between heartbeats, s
        self._last_heartbeat_wall: float | None = None
        self.heartbeat_gaps_s: list[float] = []
        self.turning_keys = TP.TurningKeys(robot_id)
        self._turning_token: Any = None
        self._turning_entities: list[Any] = []
        if sim.turning is not None:
            sim.turning.publish = lambda payload: self._publish("turning", payload)

    def stop(self) -> None:
        """Ask the main loop to end (safe from a signal handler or another thread)."""
        self._stop.set()
        self.inbox.put(("__stop__", None))

    # ------------------------------------------------------------------ zenoh
    def _publish(self, kind: str, payload: bytes) -> None:
        pub = self._pubs.get(kind)
        if pub is not None and self.outbox is not None:
            self.outbox.publish(pub, payload)

    def _on_query(self, name: str) -> Any:
        inbox = self.inbox

        def cb(query: zenoh.Query) -> None:
            inbox.put((name, query))

        return cb

    def _on_camera(self, query: zenoh.Query) -> None:
        self.camera_inbox.put(("capture", query))

    def _on_profile(self, query: zenoh.Query) -> None:
        self.camera_inbox.put(("profile", query))

    def run(self) -> int:
        """Open the session, serve until :meth:`stop`, close everything. Returns an exit code."""
        k = self.keys
        try:
            session = zenoh.open(self.config)
        except zenoh.ZError as exc:
            log.error("cannot open the Zenoh session: %s (is the router running at the --connect endpoint?)", zenoh_error_text(exc))
            return 2
        cam_thread: threading.Thread | None = None
        token = None
        desc_token = None
        self.outbox = Outbox()
        try:
            # congestion control BLOCK: a subscriber that cannot keep up for a moment slows the
            # publisher down instead of losing frames (the loop catches up afterwards)
            block = zenoh.CongestionControl.BLOCK
            self._pubs["telemetry"] = session.declare_publisher(k.telemetry, encoding=_MSGPACK, congestion_control=block)
            self._pubs["truth"] = session.declare_publisher(k.truth, encoding=_MSGPACK, congestion_control=block)
            if self.sim.tracker:
                self._pubs["tracker"] = session.declare_publisher(k.tracker_tip, encoding=_MSGPACK, congestion_control=block)
            qables = [session.declare_queryable(k.pack_cmd(name), self._on_query(name), complete=True) for name in P.PACK_COMMANDS]
            if self.sim.fault_injection:
                qables.append(session.declare_queryable(k.fault, self._on_query("fault"), complete=True))
            qables.append(session.declare_queryable(f"{k.camera_prefix}/*/capture", self._on_camera, complete=True))
            qables.append(session.declare_queryable(k.describe, self._on_query("describe"), complete=True))
            # simulator only: the blades' true leading edges, for the executive's truth figures
            qables.append(session.declare_queryable(k.truth_profile, self._on_profile, complete=True))
            self._entities = qables
            cam_thread = threading.Thread(target=self._camera_worker, name="camera", daemon=True)
            cam_thread.start()
            desc_token = session.liveliness().declare_token(k.alive_pack_describe(self.description))
            token = session.liveliness().declare_token(k.alive_pack)
            if self.sim.turning is not None:
                self._declare_turning(session)
            log.info(
                "pack %s up: clock %s, telemetry %.0f Hz, watchdog %.0f ms%s%s",
                k.robot_id,
                self.clock,
                1e9 / self.sim.period_ns,
                self.sim.watchdog_ns / 1e6,
                ", fault injection ON" if self.sim.fault_injection else "",
                ", world loaded" if self.sim.env is not None else ", no world (no cameras)",
            )
            self.ready.set()
            # what the models allocated at start-up is there for good: keep it out of the
            # collector's full passes, so none of them pauses the control loop for long
            gc.collect()
            gc.freeze()
            # the pack before everything else on a shared machine, where the process may (root,
            # CAP_SYS_NICE): a real pack runs on a controller of its own. Every thread of it, not
            # the loop alone: a loop above the Zenoh threads that bring the commands in went on
            # simulating while they starved, and its watchdog held the arm at load 20 with every
            # heartbeat sent on time (the network-cut test)
            _raise_all_threads(LOOP_NICE)
            try:
                if self.clock.lockstep:
                    self._loop_lockstep()
                else:
                    self._loop_clocked()
            except Exception:
                log.exception("the pack's loop failed: stopping")
                return 1
            return 0
        finally:
            self._stop.set()
            self.camera_inbox.put(None)
            self._drain()
            if token is not None:
                token.undeclare()
            if desc_token is not None:
                desc_token.undeclare()
            self._log_timing()
            self._drop_turning()
            self.outbox.close()
            session.close()
            if cam_thread is not None:
                cam_thread.join(timeout=1.0)
            log.info("pack %s stopped", k.robot_id)

    def _declare_turning(self, session: Any) -> None:
        """The turning tool's own keys: its command queryables, telemetry and liveliness token."""
        tk = self.turning_keys
        tool = self.sim.turning
        self._pubs["turning"] = session.declare_publisher(tk.telemetry, encoding=_MSGPACK, congestion_control=zenoh.CongestionControl.BLOCK)
        names = [*TP.TURN_COMMANDS, *(["fault"] if tool.fault_injection else [])]
        for name in names:
            key = tk.fault if name == "fault" else tk.cmd(name)
            self._turning_entities.append(session.declare_queryable(key, self._on_query(f"turning:{name}"), complete=True))
        self._turning_token = session.liveliness().declare_token(tk.alive)
        log.info("turning tool on stage %s up (%s)", tool.stage, tk.alive)

    def _drop_turning(self) -> None:
        """The turning tool goes (its token first): on ``lost`` and when the node stops."""
        if self._turning_token is not None:
            self._turning_token.undeclare()
            self._turning_token = None
        for q in self._turning_entities:
            q.undeclare()
        self._turning_entities = []
        self._pubs.pop("turning", None)

    def _drain(self) -> None:
        """Drop queries nobody will answer (so queriers are not left hanging)."""
        while True:
            try:
                _name, q = self.inbox.get_nowait()
            except queue.Empty:
                return
            if q is not None:
                q.drop()

    def _serve(self, name: str, query: Any) -> None:
        out = self.outbox
        assert out is not None
        try:
            if name == "describe":
                out.reply(query, self.keys.describe, self._description_bytes, _JSON)
                return
            payload = query.payload
            data = payload.to_bytes() if payload is not None else b""
            if name.startswith("turning:"):
                sub = name[len("turning:") :]
                key = self.turning_keys.fault if sub == "fault" else self.turning_keys.cmd(sub)
            else:
                key = self.keys.pack_cmd(name) if name != "fault" else self.keys.fault
            if name not in _MANY_OK and str(query.key_expr) != key:
                reply = self._refusal(
                    f"{name} sent to {query.key_expr}: a command must name one robot ({key}); only state may go to many packs at once"
                )
                out.reply(query, key, reply, _JSON)
                return
            if name == "heartbeat":
                self._heartbeat_taken()
            try:
                if name.startswith("turning:"):
                    if self.sim.turning.lost:
                        query.drop()  # a lost tool answers nothing
                        return
                    reply = self.sim.turning.handle(name[len("turning:") :], data)
                    if self.sim.turning.lost:
                        self._drop_turning()
                else:
                    reply = self.sim.handle(name, data)
            except Exception as exc:  # a bug in the simulator: say so, keep serving
                log.exception("internal error while handling %s", name)
                reply = P.encode(
                    P.Ack(
                        schema=P.SCHEMA,
                        seq=-1,
                        ok=False,
                        error=f"pack internal error: {exc!r}",
                        sim_time_s=self.sim.sim_time_s,
                        state=self.sim.state,
                    )
                )
            out.reply(query, key, reply, _JSON)
        except Exception:  # noqa: BLE001 - a bug here must not end the loop; the query is finished
            log.exception("could not answer %s", name)
            query.drop()

    def _heartbeat_taken(self) -> None:
        now = time.monotonic()
        if self._last_heartbeat_wall is not None:
            self.heartbeat_gaps_s.append(now - self._last_heartbeat_wall)
            if len(self.heartbeat_gaps_s) > 200_000:
                del self.heartbeat_gaps_s[:100_000]
        self._last_heartbeat_wall = now

    def _log_timing(self) -> None:
        """What the watchdog saw, logged once at the end (``bench/bench_ontime.py`` reads it)."""
        gaps = sorted(self.heartbeat_gaps_s)

        def p(q: float) -> float:
            return gaps[min(len(gaps) - 1, int(q * len(gaps)))] * 1e3

        if gaps:
            log.info(
                "timing: %d heartbeats, gap median %.1f ms, p99 %.1f ms, worst %.1f ms; watchdog holds %d; outbox dropped %d",
                len(gaps) + 1,
                p(0.5),
                p(0.99),
                gaps[-1] * 1e3,
                self.sim.watchdog_trips,
                self.outbox.dropped if self.outbox is not None else 0,
            )
        else:
            log.info("timing: no heartbeats; watchdog holds %d", self.sim.watchdog_trips)

    def _refusal(self, why: str) -> bytes:
        log.warning("refused: %s", why)
        return P.encode(P.Ack(schema=P.SCHEMA, seq=-1, ok=False, error=why, sim_time_s=self.sim.sim_time_s, state=self.sim.state))

    # ------------------------------------------------------------------ loops
    def _loop_lockstep(self) -> None:
        trimmer = HeapTrimmer()
        while not self._stop.is_set():
            try:
                name, q = self.inbox.get(timeout=_POLL_S)
            except queue.Empty:
                continue
            if q is not None:
                self._serve(name, q)
                trimmer.maybe_trim()

    def _loop_clocked(self) -> None:
        sim = self.sim
        period = sim.period_ns / 1e9
        sim_dt = period * self.clock.factor
        deadline = time.monotonic() + period
        trimmer = HeapTrimmer()
        while not self._stop.is_set():
            trimmer.maybe_trim()
            now = time.monotonic()
            wait = deadline - now
            if wait > 0:
                try:
                    name, q = self.inbox.get(timeout=min(wait, _POLL_S))
                except queue.Empty:
                    continue
                if q is not None:
                    self._serve(name, q)
                continue
            # behind the wall clock (the process was starved, or a step took long): first let the
            # Zenoh callback threads hand over what arrived meanwhile (they wait for the
            # interpreter this loop held), then apply it before stepping on, so that a heartbeat
            # sent in time does not trip the watchdog
            time.sleep(0)
            while True:
                try:
                    name, q = self.inbox.get_nowait()
                except queue.Empty:
                    break
                if q is not None:
                    self._serve(name, q)
            sim.advance(sim_dt, shape_at_end=False)
            deadline += period
            late = now - deadline
            if late > RESYNC_S:  # do not burst: simulated time would run ahead of the commands
                if late > OVERRUN_LOG_S:
                    log.warning("clock overrun of %.0f ms: resynchronising (simulated time drops it)", late * 1e3)
                deadline = now + period

    # ------------------------------------------------------------------ cameras
    def _camera_worker(self) -> None:
        env = self.sim.env
        if env is not None and hasattr(type(env), "renderer"):
            try:  # build the camera scene now, not on the first capture (it takes seconds)
                _ = env.renderer
            except Exception as exc:
                log.warning("camera scene could not be built: %s", exc)
        while True:
            item = self.camera_inbox.get()
            if item is None or self._stop.is_set():
                if item is not None:
                    item[1].drop()
                return
            kind, q = item
            try:
                if kind == "profile":
                    self._profile(q)
                else:
                    self._capture(q)
            except Exception as exc:  # keep serving whatever one query did
                log.warning("%s failed: %s", kind, exc)
            finally:
                q.drop()

    def _profile(self, q: Any) -> None:
        """Reply to a simulator-only profile query (``docs/protocol.md``: truth/profile)."""
        payload = q.payload
        data = payload.to_bytes() if payload is not None else b""
        try:
            reply = self.sim.blade_profile(data)
        except P.ProtocolError as exc:
            q.reply_err(self._err(f"profile: {exc}"), encoding=_JSON)
            return
        q.reply(q.key_expr, reply, encoding=_MSGPACK)

    def _capture(self, q: Any) -> None:
        key = str(q.key_expr)
        name = key[len(self.keys.camera_prefix) + 1 : -len("/capture")]
        sim = self.sim
        env = sim.env
        if env is None:
            q.reply_err(self._err("no cameras: this pack was started without --world"), encoding=_JSON)
            return
        payload = q.payload
        if payload is not None and len(payload):
            try:
                import msgspec

                req = msgspec.json.decode(payload.to_bytes(), type=P.CameraRequest)
                if req.schema != P.SCHEMA:
                    raise ValueError(f"schema {req.schema} is not {P.SCHEMA}")
            except Exception as exc:
                q.reply_err(self._err(f"invalid capture request: {exc}"), encoding=_JSON)
                return
        shape, t = sim.shape, sim.sim_time_s  # one consistent snapshot (atomic reads)
        try:
            with sim.env_lock:
                frame = env.capture(name, shape.tcp_pose, t)
        except Exception as exc:
            q.reply_err(self._err(f"capture from camera {name!r} failed: {exc}"), encoding=_JSON)
            return
        q.reply(q.key_expr, P.encode_msgpack(frame), encoding=_MSGPACK)

    def _err(self, why: str) -> bytes:
        log.warning("%s", why)
        return P.encode(P.Ack(schema=P.SCHEMA, seq=-1, ok=False, error=why, sim_time_s=self.sim.sim_time_s, state=self.sim.state))
