"""Remote control: an operator's client in another process pauses, resumes and aborts a mission
running against a simulated pack subprocess; malformed and unknown commands change nothing."""

from __future__ import annotations

import contextlib
import json
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import msgspec
import numpy as np
import pytest

from executive import tree as T
from executive.clock import MissionClock
from executive.mission import load_mission
from executive.packlink import PackLink
from executive.remote import RemoteServer, send_command
from executive.runner import Executive
from executive.safety import SafetyLimits, SafetyMonitor
from skills.pack import protocol as P
from tests.conftest import free_port
from tests.packproc import start_pack, start_router
from tests.test_mission_fixtures import test_registry, write_mission  # noqa: F401

pytestmark = pytest.mark.usefixtures("test_registry")
REPO = Path(__file__).resolve().parents[1]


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
    subprocess: the ``shared`` (port, pack) one, or a new router + pack."""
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


@pytest.fixture(scope="module")
def shared_pack() -> Iterator[tuple[int, Any]]:
    """One router and lockstep pack for this module's tests (each runs its own executive on it)."""
    port = free_port()
    with start_router(port), start_pack(port, "r1") as pack:
        yield port, pack


def remote(port: int, *args: str) -> subprocess.CompletedProcess[str]:
    cmd = [sys.executable, "-m", "executive.cli", "remote", "--connect", f"tcp/127.0.0.1:{port}", *args]
    return subprocess.run(cmd, capture_output=True, text=True, cwd=str(REPO), timeout=60)


def wait_for(pred: Any, timeout_s: float = 10.0) -> bool:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if pred():
            return True
        time.sleep(0.01)
    return False


def test_remote_client_in_another_process_pauses_resumes_aborts(tmp_path: Path, shared_pack: tuple[int, Any]) -> None:
    with running(tmp_path, "sequence: {name: main, children: [{t_move: {duration_s: 1000.0}}]}", shared=shared_pack) as r:
        ex, port = r["ex"], r["port"]
        assert wait_for(lambda: ex.tick_count > 20)
        p = remote(port, "pause", "--operator", "carol")
        assert p.returncode == 0 and "pause: ok" in p.stdout, p.stderr
        assert ex.state == "paused"
        ticks = ex.tick_count
        t_paused = ex.clock.now()
        mover = T.node_paths(ex.root)["main/t_move"]
        time.sleep(0.3)
        assert ex.tick_count == ticks and ex.clock.now() == pytest.approx(t_paused), "nothing ticks while paused"
        assert mover.hooks == ["pause"]
        s = remote(port, "status", "--json")
        assert s.returncode == 0, s.stderr
        st = json.loads(s.stdout)["status"]
        assert st["state"] == "paused" and st["active_path"] == ["main", "t_move"] and st["nodes"]["main/t_move"] == "RUNNING"
        assert st["mission"] == "remote_test" and st["tick"] == ticks
        st_ = remote(port, "step")
        assert st_.returncode == 0, st_.stderr
        assert ex.tick_count == ticks + 1 and ex.state == "paused", "step ticks once and stays paused"
        ticks += 1
        res_ = remote(port, "resume")
        assert res_.returncode == 0, res_.stderr
        assert wait_for(lambda: ex.tick_count > ticks + 10)
        assert mover.hooks == ["pause", "resume", "pause", "resume"], "step resumes and re-pauses the running skill"
        again = remote(port, "resume")
        assert again.returncode == 1 and "not paused" in again.stderr
        a = remote(port, "abort", "--operator", "carol")
        assert a.returncode == 0, a.stderr
        assert wait_for(lambda: "result" in r)
        res = r["result"]
        assert res.outcome == "aborted" and res.reason == "aborted by carol"
        tel = r["link"].state().telemetry
        assert tel.state == "hold", "the arm holds after an abort"
        cmds = [rec for rec in ex.journal.records if rec["kind"] == "cmd"]
        sp = [c for c in cmds if c["command"] == "setpoint"]
        assert len(sp) >= 20 and all(c["ok"] and len(c["spools_mm"]) == 24 and "drum_feed_mm" in c for c in sp), (
            "setpoints and acks journaled"
        )
        assert [c["command"] for c in cmds if c["command"] != "setpoint"][:1] == ["hold"], "the pause's hold is journaled"


def test_malformed_and_unknown_commands_change_nothing_and_nudge_reaches_the_skill(tmp_path: Path, shared_pack: tuple[int, Any]) -> None:
    tree = "sequence: {children: [{parallel: {policy: success_on_one, children: [{t_forever: {}}, {t_endoscope: {}}]}}]}"
    with running(tmp_path, tree, shared=shared_pack) as r:
        ex, link = r["ex"], r["link"]
        assert wait_for(lambda: ex.tick_count > 5)
        keys = P.Keys("r1")
        cases = {
            keys.exec_cmd("pause"): b"{not json",
            keys.exec_cmd("resume"): b'{"schema": 99}',
            keys.exec_cmd("abort"): b'{"schema": 1, "bogus": 3}',
            keys.exec_cmd("launch"): b"",
        }
        for key, payload in cases.items():
            replies = list(link.session.get(key, payload=payload, timeout=5.0))
            assert len(replies) == 1 and replies[0].err is not None, key
            ack = P.decode_ack(replies[0].err.payload.to_bytes())
            assert not ack.ok and ack.error, key
            assert ex.state == "running", f"{key} with {payload!r} changed the state"
        big = send_command(link.session, "r1", "nudge", yaw_rad=0.9)
        assert big is not None and not big.ok and "exceeds" in big.error
        n = remote(r["port"], "nudge", "--yaw-deg", "3", "--pitch-deg", "-1.5", "--operator", "dave")
        assert n.returncode == 0, n.stderr
        endo = T.node_paths(ex.root)["sequence/parallel/t_endoscope"]
        assert wait_for(lambda: len(endo.got) == 1)
        got = endo.got[0]
        assert got["yaw_rad"] == pytest.approx(0.05235988, abs=1e-7) and got["pitch_rad"] == pytest.approx(-0.02617994, abs=1e-7)
        status = send_command(link.session, "r1", "status")
        assert status is not None and status.ok and status.status.state == "running"


def test_a_nudge_is_clipped_to_the_skills_limit_and_the_answer_says_what_was_applied(tmp_path: Path, shared_pack: tuple[int, Any]) -> None:
    tree = "sequence: {children: [{t_endoscope_max: {max_nudge_deg: 5}}]}"
    with running(tmp_path, tree, shared=shared_pack) as r:
        ex = r["ex"]
        assert wait_for(lambda: ex.tick_count > 5)
        n = remote(r["port"], "nudge", "--yaw-deg", "40", "--pitch-deg", "-3", "--operator", "erin")
        assert n.returncode == 0, n.stderr
        assert n.stdout.startswith("nudge: ok, the heading turns by yaw +5.0 deg, pitch -3.0 deg"), n.stdout
        assert "(asked yaw +40.0 deg: clipped to t_endoscope_max's max_nudge_deg of 5 deg)" in n.stdout, n.stdout
        endo = T.node_paths(ex.root)["sequence/t_endoscope_max"]
        assert wait_for(lambda: len(endo.got) == 1)
        assert endo.got[0]["yaw_rad"] == pytest.approx(np.radians(5.0)) and endo.got[0]["pitch_rad"] == pytest.approx(np.radians(-3.0))
        small = send_command(r["link"].session, "r1", "nudge", yaw_rad=float(np.radians(2.0)))
        assert small is not None and small.ok and small.error == ""
        assert small.note.startswith("the heading turns by yaw +2.0 deg, pitch +0.0 deg") and "clipped" not in small.note


def test_status_is_published_and_liveliness_declared(tmp_path: Path, shared_pack: tuple[int, Any]) -> None:
    with running(tmp_path, "sequence: {children: [{t_forever: {}}]}", shared=shared_pack) as r:
        link = r["link"]
        keys = P.Keys("r1")
        got: list[P.ExecStatus] = []
        sub = link.session.declare_subscriber(
            keys.exec_status, lambda s: got.append(msgspec.json.decode(s.payload.to_bytes(), type=P.ExecStatus))
        )
        try:
            assert wait_for(lambda: len(got) >= 3)
            assert got[-1].state == "running" and got[-1].tick >= got[0].tick
            alive = list(link.session.liveliness().get(keys.alive_exec, timeout=2.0))
            assert alive and all(str(a.ok.key_expr) == keys.alive_exec for a in alive)
        finally:
            sub.undeclare()


def test_no_executive_answering_is_exit_2(shared_pack: tuple[int, Any]) -> None:
    r = remote(shared_pack[0], "status", "--id", "nobody")
    assert r.returncode == 2 and "no executive answered" in r.stderr
