"""Helpers for tests that need a real router or pack process (anyone's tests may use them).

Topology: a router subprocess listens on a free loopback port; the pack subprocess and the
test's own Zenoh session are clients of it (the production topology). Every subprocess is
killed and reaped whatever happens, and every wait has a timeout.

Example::

    from tests.support.ports import free_port
    from tests.support.packproc import start_router, start_pack, PackClient

    port = free_port()
    with start_router(port), start_pack(port, "r1") as pack, PackClient(port, "r1") as c:
        ack = c.send("heartbeat")
        assert ack.ok
        c.advance(0.1)
"""

from __future__ import annotations

import contextlib
import os
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from typing import Any

import msgspec
import numpy as np

from executive.embedded import stop_process
from skills.pack import netconfig
from skills.pack import protocol as P
from tests.support import REPO

__all__ = [
    "start_router",
    "start_pack",
    "PackProcess",
    "PackClient",
    "wait_port",
    "wait_alive",
    "warm_models",
    "stop_process",
    "ProcessError",
    "REPO",
]


class ProcessError(RuntimeError):
    """A helper subprocess did not start (the message carries its stderr)."""


def _env() -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(REPO), *([env["PYTHONPATH"]] if env.get("PYTHONPATH") else [])])
    env.setdefault("PYTHONUNBUFFERED", "1")
    return env


def wait_port(port: int, timeout_s: float = 10.0, proc: subprocess.Popen[Any] | None = None) -> None:
    """Wait until something accepts TCP connections on 127.0.0.1:port."""
    import socket

    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if proc is not None and proc.poll() is not None:
            raise ProcessError(f"process exited with code {proc.returncode} before listening on port {port}")
        with socket.socket() as s:
            s.settimeout(0.2)
            if s.connect_ex(("127.0.0.1", port)) == 0:
                return
        time.sleep(0.02)
    raise ProcessError(f"nothing listens on 127.0.0.1:{port} after {timeout_s} s")


def _read(f: Any) -> str:
    f.flush()
    f.seek(0)
    return f.read().decode(errors="replace")[-4000:]


@contextlib.contextmanager
def start_router(port: int, *, timeout_s: float = 10.0, extra_args: Sequence[str] = ()) -> Iterator[subprocess.Popen[bytes]]:
    """Run ``onwing router --listen tcp/127.0.0.1:<port>`` until the block ends."""
    cmd = [sys.executable, "-m", "executive.cli", "router", "--listen", f"tcp/127.0.0.1:{port}", "--quiet", *extra_args]
    with tempfile.TemporaryFile() as log:
        proc = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, env=_env(), cwd=str(REPO))
        try:
            try:
                wait_port(port, timeout_s, proc)
            except ProcessError as exc:
                raise ProcessError(f"router did not start: {exc}\n{_read(log)}") from None
            yield proc
        finally:
            stop_process(proc)


@dataclass
class PackProcess:
    """A running pack subprocess."""

    proc: subprocess.Popen[bytes]
    robot_id: str
    port: int
    log_file: Any

    def log(self) -> str:
        """The pack's stderr/stdout so far (last 4000 characters)."""
        return _read(self.log_file)


def open_client_session(port: int) -> Any:
    """A Zenoh client session of the router on loopback ``port`` (onwing's client config)."""
    import zenoh

    return zenoh.open(netconfig.zenoh_config(netconfig.client_config([netconfig.loopback_endpoint(port)])))


def status_mb(pid: int) -> dict[str, float]:
    """Private (``RssAnon``: ``private_mb``) and shared-memory (``RssShmem``: ``shm_mb``) resident
    sizes of a process, MB (Linux; else {})."""
    out: dict[str, float] = {}
    try:
        with open(f"/proc/{pid}/status") as f:
            for line in f:
                key, _, rest = line.partition(":")
                if key in ("RssAnon", "RssShmem"):
                    out["private_mb" if key == "RssAnon" else "shm_mb"] = int(rest.split()[0]) / 1024
    except (OSError, ValueError, IndexError):
        return {}
    return out


def wait_alive(session: Any, robot_id: str, timeout_s: float, proc: subprocess.Popen[Any] | None = None) -> bool:
    """Poll the pack's liveliness token until it is present (True) or ``timeout_s`` passes."""
    key = P.Keys(robot_id).alive_pack
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if proc is not None and proc.poll() is not None:
            return False
        if list(session.liveliness().get(key, timeout=0.5)):
            return True
        time.sleep(0.02)
    return False


_WARM: set[str] = set()


def warm_models(robot_file: str | None = None) -> None:
    """Compute one arm shape in this process, once: it compiles the models' C code into the
    disk cache (``$ONWING_CACHE``) if it is not there yet, which on a fresh machine takes
    longer than a pack's start-up should; pack subprocesses then only load it."""
    key = robot_file or ""
    if key in _WARM:
        return
    from hw_sim.shape import ShapeModel
    from skills.models.arm import Arm

    arm = Arm.load(robot_file) if robot_file else Arm.default()
    ShapeModel(arm, 0.0).compute(np.zeros(arm.n_dof), arm.total_length_mm * 0.5)
    _WARM.add(key)


@contextlib.contextmanager
def start_pack(
    connect_port: int,
    robot_id: str = "r1",
    clock: str = "lockstep",
    world: str | os.PathLike[str] | None = None,
    fault_injection: bool = False,
    extra_args: Sequence[str] = (),
    *,
    timeout_s: float = 60.0,
) -> Iterator[PackProcess]:
    """Run ``python -m hw_sim`` as a client of the router on ``connect_port``; wait (with a
    timeout) until its liveliness token is seen; kill and reap it when the block ends.

    The models' compiled code is warmed in this process first (:func:`warm_models`).
    """
    robot = next((extra_args[i + 1] for i, a in enumerate(extra_args[:-1]) if a == "--robot"), None)
    warm_models(robot)
    cmd = [sys.executable, "-m", "hw_sim", "--id", robot_id, "--connect", f"tcp/127.0.0.1:{connect_port}", "--clock", clock]
    if world is not None:
        cmd += ["--world", str(world)]
    if fault_injection:
        cmd.append("--fault-injection")
    cmd += list(extra_args)
    with tempfile.TemporaryFile() as log:
        proc = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, env=_env(), cwd=str(REPO))
        try:
            session = open_client_session(connect_port)
            try:
                ok = wait_alive(session, robot_id, timeout_s, proc)
            finally:
                session.close()
            if not ok:
                raise ProcessError(f"pack {robot_id} did not come up within {timeout_s} s (exit code {proc.poll()}):\n{_read(log)}")
            yield PackProcess(proc, robot_id, connect_port, log)
        finally:
            stop_process(proc)


class PackClient:
    """A test's Zenoh client session to one pack: send commands, read telemetry.

    Use as a context manager (the session is always closed).
    """

    def __init__(self, port: int, robot_id: str = "r1", timeout_s: float = 5.0) -> None:
        self.keys = P.Keys(robot_id)
        self.timeout_s = timeout_s
        self.session = open_client_session(port)
        self.seq = 0
        #: the pack's counts the replies are checked against (the shipped arm's until :meth:`describe`)
        self.counts = P.DEFAULT_COUNTS

    def __enter__(self) -> PackClient:
        return self

    def __exit__(self, *_exc: object) -> None:
        self.close()

    def close(self) -> None:
        """Close the session."""
        self.session.close()

    def send_raw(self, key: str, payload: bytes, timeout_s: float | None = None) -> bytes:
        """Query ``key`` with ``payload``; the reply's bytes (raises ProcessError on no reply or an error reply)."""
        replies = list(self.session.get(key, payload=payload, timeout=timeout_s or self.timeout_s))
        if not replies:
            raise ProcessError(f"no reply from {key}")
        r = replies[0]
        if r.ok is None:
            raise ProcessError(f"error reply from {key}: {r.err.payload.to_bytes().decode(errors='replace')}")
        return r.ok.payload.to_bytes()

    def send(self, command: str, **fields: Any) -> P.Ack:
        """Send a pack command (``setpoint``, ``hold``, ...; fields as keyword arguments) and decode the Ack."""
        self.seq += 1
        cls = {
            "setpoint": P.Setpoint,
            "spindle": P.Spindle,
            "hold": P.Hold,
            "estop": P.EStop,
            "reset": P.Reset,
            "heartbeat": P.Heartbeat,
            "advance": P.Advance,
            "state": P.StateQuery,
            "fault": P.FaultInject,
        }[command]
        msg = cls(schema=P.SCHEMA, seq=self.seq, **fields)
        key = self.keys.fault if command == "fault" else self.keys.pack_cmd(command)
        return P.decode_ack(self.send_raw(key, P.encode(msg)), self.counts)

    def describe(self) -> P.PackDescription:
        """The pack's description (its counts check the replies from then on)."""
        d = P.decode_description(self.send_raw(self.keys.describe, b""))
        self.counts = d.counts
        return d

    def state(self) -> P.Telemetry:
        """The pack's current telemetry (from a ``state`` query)."""
        ack = self.send("state")
        assert ack.telemetry is not None
        return ack.telemetry

    def advance(self, dt_s: float) -> P.Ack:
        """Lockstep: advance sim time (in steps of at most 1 s)."""
        ack = None
        left = dt_s
        while left > 1e-12:
            step = min(1.0, left)
            ack = self.send("advance", dt_s=step)
            if not ack.ok:
                return ack
            left -= step
        assert ack is not None
        return ack

    def setpoint(self, spools_mm: Sequence[float], drum_feed_mm: float) -> P.Ack:
        """Send a setpoint."""
        return self.send("setpoint", spools_mm=[float(x) for x in spools_mm], drum_feed_mm=float(drum_feed_mm))

    def subscribe(self, kind: str = "telemetry") -> Any:
        """A subscriber (FIFO handler, no callback thread) on ``telemetry`` or ``truth``."""
        import zenoh

        key = self.keys.telemetry if kind == "telemetry" else self.keys.truth
        return self.session.declare_subscriber(key, zenoh.handlers.FifoChannel(100_000))


def rest_spools(feed_mm: float = 0.0) -> list[float]:
    """The spool positions (24,) mm of the shipped arm at rest at this feed (coiled behind the exit,
    straight out of it): where a simulated pack started at that feed holds them, and what a test
    sends to keep the arm still."""
    from skills.models.arm import Arm
    from skills.models.insertion import spools_for

    arm = Arm.default()
    return [float(x) for x in spools_for(arm, arm.zero_q(), feed_mm)]


def decode_msgpack(payload: bytes, typ: type) -> Any:
    """Decode a msgpack frame as ``typ`` (Telemetry, Truth, CameraFrame)."""
    return msgspec.msgpack.decode(payload, type=typ)
