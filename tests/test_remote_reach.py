"""``onwing remote`` finds its run: the run's reach.json (``--run``, or the newest run by
default), an ended run said at once, what to check when nothing answers, and the ids that are
there when the asked one is not."""

from __future__ import annotations

import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from executive.journal import Journal, RunFolder, write_reach
from tests.support.packproc import start_pack, start_router
from tests.support.ports import free_port
from tests.support.remote import running, wait_for

pytestmark = pytest.mark.usefixtures("test_registry")


@pytest.fixture(scope="module")
def shared_pack() -> Iterator[tuple[int, Any]]:
    """One router and lockstep pack for this module's tests (each runs its own executive on it)."""
    port = free_port()
    with start_router(port), start_pack(port, "r1") as pack:
        yield port, pack


def _remote(cwd: Path, *args: str) -> subprocess.CompletedProcess[str]:
    """``onwing remote ARGS...`` run in ``cwd`` (so ``runs/`` is that folder's)."""
    return subprocess.run([sys.executable, "-m", "executive.cli", "remote", *args], capture_output=True, text=True, cwd=cwd, timeout=60)


def _run_folder(out: Path, name: str, endpoint: str, robot_id: str = "r1", *, pid: int | None = None, stamp: str) -> RunFolder:
    f = RunFolder.create(out, name, stamp=stamp)
    write_reach(f, endpoint=endpoint, robot_id=robot_id, mission=name, embedded=True, zenoh_config=None)
    if pid is not None:  # write_reach records this process; a run of another process has another
        import json

        data = json.loads(f.reach.read_text())
        data["pid"] = pid
        f.reach.write_text(json.dumps(data))
    j = Journal(f.journal)
    j.write("start", mission=name, robot_id=robot_id)
    j.close()
    return f


def _dead_pid() -> int:
    p = subprocess.Popen([sys.executable, "-c", "pass"])
    p.wait()
    return p.pid


def test_remote_reaches_the_newest_run_or_the_one_named(tmp_path: Path, shared_pack: tuple[int, Any]) -> None:
    port = shared_pack[0]
    with running(tmp_path, "sequence: {children: [{t_forever: {}}]}", shared=shared_pack) as r:
        assert wait_for(lambda: r["ex"].tick_count > 2)
        dead = f"tcp/127.0.0.1:{free_port()}"
        old = _run_folder(tmp_path / "runs", "old", dead, pid=_dead_pid(), stamp="20260101-100000")
        time.sleep(0.05)
        new = _run_folder(tmp_path / "runs", "new", f"tcp/127.0.0.1:{port}", stamp="20260101-110000")
        p = _remote(tmp_path, "status")
        assert p.returncode == 0 and "running" in p.stdout, p.stdout + p.stderr
        assert f"the newest run, runs/{new.path.name}" in p.stderr, "it says which run it picked"
        p = _remote(tmp_path, "--run", str(tmp_path / "runs"), "status")
        assert p.returncode == 0 and "running" in p.stdout, "a folder of runs: the newest"
        p = _remote(tmp_path, "--run", str(new.path), "pause")
        assert p.returncode == 0 and "pause: ok" in p.stdout, p.stderr
        assert r["ex"].state == "paused"
        p = _remote(tmp_path, "--run", str(old.path), "--timeout", "1", "status")
        assert p.returncode == 2
        assert "no outcome and its process" in p.stderr and f"onwing recover --journal {old.journal}" in p.stderr, p.stderr
    p = _remote(tmp_path, "--run", str(tmp_path / "nowhere"), "status")
    assert p.returncode == 2 and "no run there" in p.stderr


def test_a_run_that_ended_is_said_at_once(tmp_path: Path) -> None:
    f = _run_folder(tmp_path / "runs", "done", f"tcp/127.0.0.1:{free_port()}", stamp="20260101-100000")
    j = Journal(f.journal)
    j.write("outcome", outcome="aborted", reason="operator abort", results={})
    j.close()
    t0 = time.monotonic()
    p = _remote(tmp_path, "status")
    took = time.monotonic() - t0
    assert p.returncode == 2
    assert f"the run runs/{f.path.name} has ended (aborted: operator abort)" in p.stderr, p.stderr
    assert "Timeout" not in p.stderr and took < 5.0, "nothing connects: no 5 s connect timeout"


def test_a_timeout_on_a_run_still_going_says_what_to_check(tmp_path: Path) -> None:
    import os

    f = _run_folder(tmp_path / "runs", "going", f"tcp/127.0.0.1:{free_port()}", pid=os.getpid(), stamp="20260101-100000")
    p = _remote(tmp_path, "--timeout", "0.5", "status")
    assert p.returncode == 2
    assert "nothing answered at" in p.stderr and f"the run runs/{f.path.name} has not ended" in p.stderr, p.stderr
    assert "check that its `onwing run` is still going" in p.stderr


def test_a_wrong_id_lists_the_ids_present(tmp_path: Path, shared_pack: tuple[int, Any]) -> None:
    port = shared_pack[0]
    with running(tmp_path, "sequence: {children: [{t_forever: {}}]}", shared=shared_pack) as r:
        assert wait_for(lambda: r["ex"].tick_count > 2)
        p = _remote(tmp_path, "--connect", f"tcp/127.0.0.1:{port}", "--id", "r2", "status")
        assert p.returncode == 2
        assert "no executive answered for robot 'r2'" in p.stderr and "the executives there are for: r1 (use --id r1)" in p.stderr, p.stderr
