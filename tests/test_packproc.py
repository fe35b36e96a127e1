"""tests/support/packproc.py and tests/conftest.py: helper subprocesses stop whatever ends the test run."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from tests.support.packproc import REPO, stop_process

INNER = textwrap.dedent(
    """
    import os, time
    from pathlib import Path
    from tests.support.ports import free_port
    from tests.support.packproc import start_router

    def test_holds_a_router():
        with start_router(free_port()) as proc:
            Path(os.environ["ONWING_PIDFILE"]).write_text(str(proc.pid))
            time.sleep(120)
    """
)


def _alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_sigterm_to_the_test_run_stops_the_routers_it_started(tmp_path: Path) -> None:
    test_file = tmp_path / "test_inner.py"
    test_file.write_text(INNER)
    pidfile = tmp_path / "router.pid"
    env = dict(os.environ, ONWING_PIDFILE=str(pidfile), PYTHONPATH=str(REPO))
    cmd = [
        sys.executable,
        "-m",
        "pytest",
        "-q",
        "-p",
        "no:cacheprovider",
        "-p",
        "tests.conftest",  # the file is outside tests/: load its conftest as the suite does
        "--rootdir",
        str(REPO),
        "-c",
        str(REPO / "pyproject.toml"),
        str(test_file),
    ]
    run = subprocess.Popen(cmd, cwd=str(REPO), env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    router_pid = None
    try:
        deadline = time.monotonic() + 60.0
        while not pidfile.exists() and run.poll() is None and time.monotonic() < deadline:
            time.sleep(0.1)
        assert pidfile.exists(), "the inner test run never started its router"
        time.sleep(0.2)
        router_pid = int(pidfile.read_text())
        assert _alive(router_pid)
        run.send_signal(signal.SIGTERM)
        run.wait(timeout=30)
        deadline = time.monotonic() + 10.0
        while _alive(router_pid) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert not _alive(router_pid), "the router outlived the test run that was sent SIGTERM"
    finally:
        stop_process(run)
        if router_pid is not None and _alive(router_pid):
            os.kill(router_pid, signal.SIGKILL)
