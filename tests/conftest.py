"""Shared test fixtures and the test run's process hygiene.

Fixtures: a clean py_trees blackboard per test, a free loopback ``port``, the shipped ``arm``
and ``world`` (session scope: both are immutable), ``test_registry`` (the test skills of
:mod:`tests.support.missions` for one test), and ``at_standoff``.

Processes: a SIGTERM to the test run (a CI job's timeout, ``kill``) becomes a KeyboardInterrupt,
so pytest unwinds and every fixture and ``with start_router(...)`` block stops its subprocesses;
Python's default would end the run at once and leave the routers and packs running. Every
process the run starts inherits ``ONWING_TEST_SESSION`` (this pytest's pid and start time); when
the session ends, every process still running that the run started (a descendant of this
pytest, or a process re-parented to init that carries the marker) is killed and the session
FAILS with their command lines (counted as "left running" on the closing line). The Rerun
viewer's binary is put first on PATH (:func:`_viewer_binary_first_on_path`). ``ONWING_COMPILE``
defaults to ``wait``: a function missing from the compiled-code cache compiles before use.
"""

from __future__ import annotations

import importlib.util
import os
import signal
import threading
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import psutil
import py_trees
import pytest

from tests.support.ports import free_port

#: the environment variable every process the test run starts inherits: the tokens (pid-start
#: time) of the pytest processes it runs under, comma-separated (an inner pytest adds its own)
SESSION_MARKER = "ONWING_TEST_SESSION"


def _session_token() -> str:
    """This pytest's token: its pid and start time (a reused pid does not match)."""
    return f"{os.getpid()}-{psutil.Process().create_time():.3f}"


def _sigterm_unwinds(signum: int, _frame: object) -> None:
    raise KeyboardInterrupt(f"signal {signum} (SIGTERM): stopping the test run and its subprocesses")


def _viewer_binary_first_on_path() -> None:
    """Put the Rerun viewer's own binary first on PATH for the processes the tests start.

    The ``rerun`` that pip installs is a Python script that runs the binary as its child
    (``rerun_cli``'s ``subprocess.call``); a SIGTERM to that script ends the script alone and
    leaves the viewer or server orphaned and listening. With the binary itself first on PATH,
    the process a test starts as ``rerun`` is the viewer, and stopping it stops the viewer.
    """
    spec = importlib.util.find_spec("rerun_cli")
    if spec is None or spec.origin is None:
        return
    folder = Path(spec.origin).parent
    if os.access(folder / "rerun", os.X_OK):
        os.environ["PATH"] = os.pathsep.join([str(folder), os.environ.get("PATH", "")])


def pytest_configure(config: pytest.Config) -> None:
    """Mark the processes this run starts (module docstring); SIGTERM unwinds unless someone else handles it."""
    os.environ[SESSION_MARKER] = ",".join(filter(None, [os.environ.get(SESSION_MARKER, ""), _session_token()]))
    _viewer_binary_first_on_path()
    # a function missing from the compiled-code cache compiles before it is used, as it did
    # before the background compiles: tests that time a run do not time CasADi's virtual
    # machine, and no compile outlives the test that asked for it (.ci/warm_cache.py fills
    # the cache first; tests/test_codegen.py sets the mode it tests)
    os.environ.setdefault("ONWING_COMPILE", "wait")
    if threading.current_thread() is threading.main_thread() and signal.getsignal(signal.SIGTERM) is signal.SIG_DFL:
        signal.signal(signal.SIGTERM, _sigterm_unwinds)


# ----------------------------------------------------------------------------- stray processes
def _is_exempt(p: psutil.Process) -> bool:
    """Processes that end with this pytest by design: Python's multiprocessing resource tracker."""
    try:
        return any("multiprocessing.resource_tracker" in a for a in p.cmdline())
    except (psutil.NoSuchProcess, psutil.AccessDenied):
        return True


def stray_processes() -> list[psutil.Process]:
    """Processes still running that this test run started: descendants of this process, and
    processes anywhere whose ``ONWING_TEST_SESSION`` carries this pytest's token, e.g. a
    grandchild re-parented to init when its parent died."""
    token = _session_token()
    me = psutil.Process()
    found: dict[int, psutil.Process] = {p.pid: p for p in me.children(recursive=True)}
    for p in psutil.process_iter():
        if p.pid in found or p.pid == me.pid:
            continue
        try:
            if token in p.environ().get(SESSION_MARKER, "").split(","):
                found[p.pid] = p
        except (psutil.NoSuchProcess, psutil.AccessDenied, psutil.ZombieProcess, OSError):
            continue
    alive = []
    for p in found.values():
        try:
            if p.status() != psutil.STATUS_ZOMBIE and not _is_exempt(p):
                alive.append(p)
        except (psutil.NoSuchProcess, psutil.AccessDenied):
            continue
    return alive


@dataclass
class _StrayReport:
    """One process left running, as an entry of the terminal's statistics (the closing line counts them)."""

    process: str


def _describe(p: psutil.Process) -> str:
    try:
        return f"pid {p.pid} (parent {p.ppid()}): {' '.join(p.cmdline()) or p.name()}"
    except (psutil.NoSuchProcess, psutil.AccessDenied):
        return f"pid {p.pid}: (gone)"


def _kill_all(procs: list[psutil.Process]) -> None:
    for p in procs:
        try:
            p.terminate()
        except psutil.NoSuchProcess:
            continue
    _gone, alive = psutil.wait_procs(procs, timeout=3.0)
    for p in alive:
        try:
            p.kill()
        except psutil.NoSuchProcess:
            continue
    psutil.wait_procs(alive, timeout=5.0)


@pytest.hookimpl(trylast=True)  # after pytest-xdist has stopped its workers
def pytest_sessionfinish(session: pytest.Session, exitstatus: int) -> None:
    """Kill what the run left running and fail the session with their command lines.

    Under pytest-xdist the controller checks (its workers' processes carry its token too)."""
    if hasattr(session.config, "workerinput"):
        return
    strays = stray_processes()
    if not strays:
        return
    lines = [_describe(p) for p in strays]
    _kill_all(strays)
    session.exitstatus = pytest.ExitCode.TESTS_FAILED
    tr = session.config.pluginmanager.get_plugin("terminalreporter")
    text = "the test run left these processes running (now killed):\n" + "\n".join("  " + ln for ln in lines)
    if tr is not None:
        tr.write_line("")
        tr.write_sep("=", "processes left running", red=True, bold=True)
        tr.write_line(text)
        tr.stats.setdefault("left running", []).extend(_StrayReport(ln) for ln in lines)  # counted on the closing line
    else:
        print(text)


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


@pytest.fixture
def fake_solvers(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> Any:
    """The solvers the motion skills call, replaced by small fakes (:mod:`tests.support.motion`)."""
    from tests.support.motion import install_fake_solvers

    return install_fake_solvers(monkeypatch, tmp_path)
