"""The simulated pack as a Zenoh node: queryables, publishers, liveliness, the clock loop.

Threads: Zenoh calls the queryable callbacks on its own threads; they only put the query in
an inbox (never any work: callbacks of one entity run one at a time, and the GIL is shared).
The main thread owns the :class:`~hw_sim.sim.PackSim` and does everything else: it decodes
and carries out commands, steps the physics and publishes. Camera captures, which render
images, and the simulator-only profile queries (``pack/truth/profile``) run on a worker thread
of their own so that they never delay a command.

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

import logging
import queue
import threading
import time
from dataclasses import dataclass
from typing import Any

import zenoh

from hw_sim.sim import PackSim
from skills.pack import protocol as P
from skills.pack.heap import HeapTrimmer
from skills.pack.netconfig import zenoh_error_text

__all__ = ["PackNode", "ClockSpec", "parse_clock"]

log = logging.getLogger("hw_sim")

_POLL_S = 0.05
_JSON = "application/json"
_MSGPACK = "application/msgpack"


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
    """

    def __init__(self, sim: PackSim, robot_id: str, config: Any, clock: ClockSpec) -> None:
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

    def stop(self) -> None:
        """Ask the main loop to end (safe from a signal handler or another thread)."""
        self._stop.set()
        self.inbox.put(("__stop__", None))

    # ------------------------------------------------------------------ zenoh
    def _publish(self, kind: str, payload: bytes) -> None:
        pub = self._pubs.get(kind)
        if pub is not None:
            pub.put(payload)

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
            # simulator only: the blades' true leading edges, for the executive's truth figures
            qables.append(session.declare_queryable(k.truth_profile, self._on_profile, complete=True))
            self._entities = qables
            cam_thread = threading.Thread(target=self._camera_worker, name="camera", daemon=True)
            cam_thread.start()
            token = session.liveliness().declare_token(k.alive_pack)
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
            session.close()
            if cam_thread is not None:
                cam_thread.join(timeout=1.0)
            log.info("pack %s stopped", k.robot_id)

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
        try:
            payload = query.payload
            data = payload.to_bytes() if payload is not None else b""
            try:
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
            query.reply(query.key_expr, reply, encoding=_JSON)
        except zenoh.ZError as exc:
            log.warning("could not reply to %s: %s", name, exc)
        finally:
            query.drop()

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
            # behind the wall clock (the process was starved): apply the commands that arrived
            # meanwhile before stepping on, so a heartbeat sent in time does not trip the watchdog
            while True:
                try:
                    name, q = self.inbox.get_nowait()
                except queue.Empty:
                    break
                if q is not None:
                    self._serve(name, q)
            sim.advance(sim_dt, shape_at_end=False)
            deadline += period
            if now - deadline > 0.1:  # fell far behind (a stall of the machine): do not burst
                log.warning("clock overrun of %.0f ms: resynchronising", (now - deadline) * 1e3)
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
