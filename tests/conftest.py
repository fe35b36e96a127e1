"""Shared test fixtures, and SIGTERM unwinding the test run.

Fixtures: a clean py_trees blackboard per test, a free loopback ``port``, the shipped ``arm``
and ``world`` (session scope: both are immutable), ``test_registry`` (the test skills of
:mod:`tests.support.missions` for one test), and ``at_standoff``.

Processes: a SIGTERM to the test run (a CI job's timeout, ``kill``) becomes a KeyboardInterrupt,
so pytest unwinds and every fixture and ``with start_router(...)`` block stops its subprocesses;
Python's default would end the run at once and leave the routers and packs running.
"""

from __future__ import annotations

import signal
import threading
from collections.abc import Iterator
from typing import Any

import py_trees
import pytest

from tests.support.ports import free_port


def _sigterm_unwinds(signum: int, _frame: object) -> None:
    raise KeyboardInterrupt(f"signal {signum} (SIGTERM): stopping the test run and its subprocesses")


def pytest_configure(config: pytest.Config) -> None:
    """Turn SIGTERM into a KeyboardInterrupt (module docstring) unless someone else handles it."""
    if threading.current_thread() is threading.main_thread() and signal.getsignal(signal.SIGTERM) is signal.SIG_DFL:
        signal.signal(signal.SIGTERM, _sigterm_unwinds)


# ----------------------------------------------------------------------------- fixtures
@pytest.fixture(autouse=True)
def _clean_blackboard() -> Iterator[None]:
    """py_trees' blackboard is process-global: clear it around every test."""
    py_trees.blackboard.Blackboard.enable_activity_stream(maximum_size=500)
    py_trees.blackboard.Blackboard.clear()
    yield
    py_trees.blackboard.Blackboard.clear()


@pytest.fixture
def port() -> int:
    """A free loopback port for this test."""
    return free_port()


@pytest.fixture(scope="session")
def arm() -> Any:
    """The shipped arm (``missions/robots/slender_25dof.yaml``); immutable, shared by the session."""
    from skills.models.arm import Arm

    return Arm.default()


@pytest.fixture(scope="session")
def world() -> Any:
    """The shipped engine mock-up (``missions/worlds/trent_ipc_mockup.yaml``); immutable (material
    removed by a cutter lives elsewhere), shared by the session."""
    from skills.world import load_world

    return load_world()


@pytest.fixture
def test_registry(monkeypatch: pytest.MonkeyPatch) -> Iterator[None]:
    """The test skills of :mod:`tests.support.missions` registered for one test (removed
    afterwards, so no other test sees them); the validator sees the registry without importing
    the real catalogue."""
    from skills.behaviours import registry
    from tests.support.missions import register_test_skills

    added = register_test_skills()
    monkeypatch.setattr(registry, "all_skills", lambda: dict(sorted(registry._REGISTRY.items())))
    try:
        yield
    finally:
        for name in added:
            registry._REGISTRY.pop(name, None)


@pytest.fixture(scope="session")
def at_standoff(arm: Any) -> dict[str, Any]:
    """The arm and the insertion record of following the shipped Trent path to the stand-off
    (planned once per test session; treat it as read-only)."""
    import numpy as np

    from skills.models.drum import exit_transform
    from skills.models.paths import load_path
    from skills.solvers.tip_follower import TipFollower
    from tests.support import REPO

    tf = TipFollower(arm, 4.0, exit_transform=lambda f: exit_transform(arm, f))
    steps = tf.plan(load_path(REPO / "missions" / "paths" / "trent_xwb_ipc_stage1.yaml"), arm.zero_q(), 0.0)
    assert steps[-1].ok
    rec = [(0.0, arm.zero_q())] + [(float(s.insertion_mm), np.asarray(s.q)) for s in steps]
    return {"arm": arm, "record": rec}
