"""Helpers of the remote-control tests: an in-process executive running a tree against a pack
subprocess with its remote-control server (:func:`running`), ``onwing remote`` as a
subprocess (:func:`remote`), and polling with a timeout (:func:`wait_for`)."""

from __future__ import annotations

import contextlib
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

from executive import tree as T
from executive.clock import MissionClock
from executive.mission import load_mission
from executive.packlink import PackLink
from executive.remote import RemoteServer
from executive.runner import Executive
from executive.safety import SafetyLimits, SafetyMonitor
from tests.support import REPO
from tests.support.missions import write_mission
from tests.support.packproc import start_pack, start_router
from tests.support.ports import free_port


@contextlib.contextmanager
def _pack(port: int | None, pack: Any, robot_id: str, clock: str) -> Iterator[tuple[int, Any]]:
    if port is not None:
        yield port, pack
        return
    port = free_port()
    with start_router(port), start_pack(port, robot_id, clock=clock) as p:
        yield port, p


@contextlib.contextmanager
def running(
    tmp: Path, tree: str, *, clock: str = "lockstep", robot_id: str = "r1", shared: tuple[int, Any] | None = None
) -> Iterator[dict[str, Any]]:
    """An in-process executive running ``tree`` in a thread, with remote control, against a pack
    subprocess: the ``shared`` (port, pack) one, or a new router + pack.

    Yields a dict: ``ex`` (the Executive), ``link``, ``pack``, ``port``, ``thread``, and
    ``result`` once the run has ended. The tree's skills must be registered (the
    ``test_registry`` fixture for the ``t_*`` ones)."""
    m = load_mission(write_mission(tmp, tree), load_models=False)
    with _pack(*(shared or (None, None)), robot_id, clock) as (port, pack):
        link = PackLink(f"tcp/127.0.0.1:{port}", robot_id)
        server = None
        thread = None
        ex = None
        try:
            assert link.wait_alive(10.0)
            link.state()
            mc = MissionClock(clock, 50, source=link.pack_time_s)
            ex = Executive(
                T.build_tree(m.root),
                link,
                mc,
                robot_id=robot_id,
                mission_name="remote_test",
                safety=SafetyMonitor(SafetyLimits(tension_limit_n=120.0), lockstep=mc.lockstep, factor=mc.factor or 1.0),
            )
            server = RemoteServer(link.session, robot_id, ex)
            out: dict[str, Any] = {"ex": ex, "link": link, "pack": pack, "port": port}
            thread = threading.Thread(target=lambda: out.__setitem__("result", ex.run(max_wall_s=60)), daemon=True)
            thread.start()
            out["thread"] = thread
            yield out
        finally:
            if ex is not None and not ex.finished:
                ex.post("abort", operator="test cleanup")
            if thread is not None:
                thread.join(15)
            if server is not None:
                server.close()
            link.close()


def remote(port: int, *args: str) -> subprocess.CompletedProcess[str]:
    """``onwing remote --connect tcp/127.0.0.1:PORT ARGS...`` (output captured, 60 s at most)."""
    cmd = [sys.executable, "-m", "executive.cli", "remote", "--connect", f"tcp/127.0.0.1:{port}", *args]
    return subprocess.run(cmd, capture_output=True, text=True, cwd=str(REPO), timeout=60)


def wait_for(pred: Callable[[], Any], timeout_s: float = 10.0) -> bool:
    """Poll ``pred`` every 10 ms until it is true (True) or ``timeout_s`` passes (False)."""
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if pred():
            return True
        time.sleep(0.01)
    return False
