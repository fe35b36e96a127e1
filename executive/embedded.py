"""An embedded Zenoh router and simulated pack on loopback, for commands that need a pack.

``onwing run``, ``onwing characterise`` and ``onwing recover`` default to the simulator: this
module starts a router (a Zenoh session in router mode, listening on a free 127.0.0.1 port)
and ``python -m hw_sim`` as a subprocess connected to it, and stops both on every exit path.
The executive never imports ``hw_sim``: it only starts it as a process.
"""

from __future__ import annotations

import contextlib
import os
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from executive.packlink import PackLink

__all__ = ["EmbeddedPack", "die_with_parent", "free_port", "stop_process"]


def free_port() -> int:
    """A TCP port on 127.0.0.1 that nothing listens on right now."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def die_with_parent() -> None:
    """In a child process (Linux): get SIGTERM when the parent dies, even by SIGKILL."""
    if sys.platform.startswith("linux"):
        import ctypes

        with contextlib.suppress(OSError, AttributeError):
            ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG


def stop_process(proc: subprocess.Popen[Any], timeout_s: float = 3.0) -> int | None:
    """SIGTERM, wait, then SIGKILL: the process is gone (reaped) when this returns; its exit code."""
    if proc.poll() is None:
        with contextlib.suppress(ProcessLookupError):
            proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            with contextlib.suppress(ProcessLookupError):
                proc.kill()
            proc.wait(timeout=5.0)
    return proc.returncode


class EmbeddedPack:
    """A router session plus a simulated pack subprocess.

    Args:
        robot_file: robot file for the simulator.
        robot_id: the pack's id.
        clock: lockstep | realtime | xN.
        world_file: optional world file (cameras, material removal).
        log_path: where the pack's stdout/stderr go.
        extra_args: more ``hw_sim`` arguments.
        listen: router endpoint (default: a free loopback port).
    """

    def __init__(
        self,
        robot_file: Path | str,
        robot_id: str = "r1",
        *,
        clock: str = "lockstep",
        world_file: Path | str | None = None,
        log_path: Path | None = None,
        extra_args: Sequence[str] = (),
        listen: str | None = None,
    ) -> None:
        self.robot_file = str(robot_file)
        self.robot_id = robot_id
        self.clock = clock
        self.world_file = None if world_file is None else str(world_file)
        self.log_path = log_path
        self.extra_args = list(extra_args)
        self.endpoint = listen or f"tcp/127.0.0.1:{free_port()}"
        self.router: Any = None
        self.proc: subprocess.Popen[bytes] | None = None
        self._logf: Any = None

    def start(self) -> str:
        """Open the router and start the pack; returns the endpoint to connect to.

        Raises:
            skills.pack.link.LinkError: the router cannot listen on the endpoint.
        """
        from executive.packlink import open_session
        from skills.pack import netconfig

        self.router = open_session(netconfig.router_config([self.endpoint]))
        self.start_pack()
        return self.endpoint

    def start_pack(self, *more: str) -> None:
        """(Re)start the simulated pack process with the configured and ``more`` arguments."""
        self.stop_pack()
        cmd = [sys.executable, "-m", "hw_sim", "--robot", self.robot_file, "--id", self.robot_id, "--connect", self.endpoint]
        cmd += ["--clock", self.clock]
        if self.world_file is not None:
            cmd += ["--world", self.world_file]
        cmd += [*self.extra_args, *more]
        if self._logf is None:
            self._logf = self.log_path.open("ab") if self.log_path is not None else subprocess.DEVNULL
        env = dict(os.environ)
        repo = str(Path(__file__).resolve().parents[1])
        env["PYTHONPATH"] = os.pathsep.join([repo, *([env["PYTHONPATH"]] if env.get("PYTHONPATH") else [])])
        self.proc = subprocess.Popen(
            cmd, stdout=self._logf, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, env=env, start_new_session=True
        )

    def pack_exited(self) -> int | None:
        """The pack's exit code if it has exited, else None."""
        return None if self.proc is None else self.proc.poll()

    def stop_pack(self) -> None:
        """Stop the pack process (if running)."""
        if self.proc is not None:
            stop_process(self.proc)
            self.proc = None

    def close(self) -> None:
        """Stop the pack and close the router, whatever state they are in."""
        try:
            self.stop_pack()
        finally:
            if self.router is not None:
                with contextlib.suppress(Exception):
                    self.router.close()
                self.router = None
            if self._logf not in (None, subprocess.DEVNULL):
                with contextlib.suppress(Exception):
                    self._logf.close()
            self._logf = None

    def __enter__(self) -> EmbeddedPack:
        self.start()
        return self

    def __exit__(self, *_exc: object) -> None:
        self.close()

    @staticmethod
    def wait(link: PackLink, timeout_s: float, proc_exited: Callable[[], int | None] | None = None) -> bool:
        """Wait until ``link`` sees the pack's liveliness token (False on timeout or exit)."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if link.wait_alive(0.2):
                return True
            if proc_exited is not None and proc_exited() is not None:
                return False
        return False


#: what ``--as-built`` of ``onwing run``, ``characterise`` and ``calibrate`` take by default: a typical as-built arm
DEFAULT_AS_BUILT = "0"


def as_built_spec(spec: str) -> str:
    """Check the form of an ``--as-built`` value before a pack is started with it.

    The executive cannot read an as-built file (only the simulator can); it checks that the
    value is ``nominal``, ``physics``, a seed or a file that exists, and leaves the rest to the pack.

    Raises:
        ValueError: what is wrong and what to give.
    """
    s = str(spec).strip()
    if s in ("nominal", "physics") or (s.isdigit() and int(s) >= 0):
        return s
    if Path(s).is_file():
        return str(Path(s).resolve())
    raise ValueError(
        f"--as-built {spec!r}: give a seed (a whole number >= 0), an as-built file (onwing sim --as-built SEED --write-as-built FILE), "
        "'physics' (the robot file's arm with the simulator's physics) or 'nominal' (the robot file's perfect arm)"
    )
