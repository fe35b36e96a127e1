"""Shared test fixtures: a clean py_trees blackboard per test, free loopback ports.

Also: a SIGTERM to the test run (a CI job's timeout, ``kill``) becomes a KeyboardInterrupt, so
pytest unwinds and every fixture and ``with start_router(...)`` block stops its subprocesses;
Python's default would end the run at once and leave the routers and packs running.
"""

from __future__ import annotations

import signal
import socket
import threading
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import py_trees
import pytest


def _sigterm_unwinds(signum: int, _frame: object) -> None:
    raise KeyboardInterrupt(f"signal {signum} (SIGTERM): stopping the test run and its subprocesses")


def pytest_configure(config: pytest.Config) -> None:
    """Turn SIGTERM into a KeyboardInterrupt (module docstring) unless someone else handles it."""
    if threading.current_thread() is threading.main_thread() and signal.getsignal(signal.SIGTERM) is signal.SIG_DFL:
        signal.signal(signal.SIGTERM, _sigterm_unwinds)


@pytest.fixture(autouse=True)
def _clean_blackboard() -> Iterator[None]:
    """py_trees' blackboard is process-global: clear it around every test."""
    py_trees.blackboard.Blackboard.enable_activity_stream(maximum_size=500)
    py_trees.blackboard.Blackboard.clear()
    yield
    py_trees.blackboard.Blackboard.clear()


def free_port() -> int:
    """A TCP port on 127.0.0.1 that nothing listens on right now."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@pytest.fixture
def port() -> int:
    """A free loopback port for this test."""
    return free_port()


@pytest.fixture(scope="session")
def at_standoff() -> dict[str, Any]:
    """The arm and the insertion record of following the shipped Trent path to the stand-off
    (planned once per test session; treat it as read-only)."""
    import numpy as np

    from skills.models.arm import Arm
    from skills.models.drum import exit_transform
    from skills.models.paths import load_path
    from skills.solvers.tip_follower import TipFollower

    arm = Arm.default()
    tf = TipFollower(arm, 4.0, exit_transform=lambda f: exit_transform(arm, f))
    steps = tf.plan(load_path(Path(__file__).resolve().parents[1] / "missions" / "paths" / "trent_xwb_ipc_stage1.yaml"), arm.zero_q(), 0.0)
    assert steps[-1].ok
    rec = [(0.0, arm.zero_q())] + [(float(s.insertion_mm), np.asarray(s.q)) for s in steps]
    return {"arm": arm, "record": rec}
