"""Remote control through the secured router of deploy/secure: credentials and roles by user name.

The router runs deploy/secure/router.json5 (user/password authentication, access control);
the pack, the executive, an operator and a viewer each log in with their own client config
from deploy/secure/clients/. The operator's commands work; a viewer's are denied (no
executive answers it) and change nothing; wrong credentials are refused at connection.
"""

from __future__ import annotations

import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from executive import tree as T
from executive.clock import MissionClock
from executive.mission import load_mission
from executive.packlink import LinkError, PackLink
from executive.remote import RemoteServer
from executive.runner import Executive
from executive.safety import SafetyLimits, SafetyMonitor
from tests.support.missions import write_mission
from tests.support.packproc import start_router, stop_process
from tests.support.ports import free_port
from tests.support.remote import wait_for

pytestmark = pytest.mark.usefixtures("test_registry")
REPO = Path(__file__).resolve().parents[1]
CLIENTS = REPO / "deploy" / "secure" / "clients"


def _remote(port: int, role: str, *args: str) -> subprocess.CompletedProcess[str]:
    cmd = [
        sys.executable,
        "-m",
        "executive.cli",
        "remote",
        "--connect",
        f"tcp/127.0.0.1:{port}",
        "--zenoh-config",
        str(CLIENTS / f"{role}.json5"),
        "--timeout",
        "3",
        *args,
    ]
    return subprocess.run(cmd, capture_output=True, text=True, cwd=str(REPO), timeout=60)


def test_operator_commands_work_viewer_commands_do_not(tmp_path: Path) -> None:
    port = free_port()
    ep = f"tcp/127.0.0.1:{port}"
    m = load_mission(write_mission(tmp_path, "sequence: {children: [{t_forever: {}}]}"), load_models=False)
    with start_router(port, extra_args=["--config", "deploy/secure/router.json5", "--demo"]):
        log = (tmp_path / "pack.log").open("wb")
        pack = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "hw_sim",
                "--id",
                "r1",
                "--connect",
                ep,
                "--clock",
                "lockstep",
                "--zenoh-config",
                str(CLIENTS / "pack.json5"),
            ],
            stdout=log,
            stderr=subprocess.STDOUT,
            cwd=str(REPO),
        )
        link = None
        server = None
        thread = None
        ex = None
        try:
            with pytest.raises(LinkError, match="cannot open a Zenoh session"):
                PackLink(ep, "r1")  # no credentials: refused at connection
            link = PackLink(ep, "r1", zenoh_config_file=str(CLIENTS / "executive.json5"))
            assert link.wait_alive(60), (tmp_path / "pack.log").read_text()
            link.state()
            ex = Executive(
                T.build_tree(m.root),
                link,
                MissionClock("lockstep", 50, source=link.pack_time_s),
                safety=SafetyMonitor(SafetyLimits(120.0), lockstep=True),
            )
            server = RemoteServer(link.session, "r1", ex)
            thread = threading.Thread(target=lambda: ex.run(max_wall_s=60), daemon=True)
            thread.start()
            assert wait_for(lambda: ex.tick_count > 5)
            v = _remote(port, "viewer", "pause")
            assert v.returncode == 2 and "no executive answered" in v.stderr, v.stderr
            time.sleep(0.1)
            assert ex.state == "running", "a viewer cannot pause"
            o = _remote(port, "operator", "pause")
            assert o.returncode == 0, o.stderr
            assert ex.state == "paused"
            assert _remote(port, "operator", "status").returncode == 0
            assert _remote(port, "operator", "abort").returncode == 0
            thread.join(15)
            assert ex.result is not None and ex.result.outcome == "aborted"
        finally:
            if ex is not None and not ex.finished:
                ex.post("abort")
            if thread is not None:
                thread.join(15)
            if server is not None:
                server.close()
            if link is not None:
                link.close()
            stop_process(pack)
            log.close()
