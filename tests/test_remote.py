"""Remote control: an operator's client in another process pauses, resumes and aborts a mission
running against a simulated pack subprocess; malformed and unknown commands change nothing."""

from __future__ import annotations

import json
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import msgspec
import numpy as np
import pytest

from executive import tree as T
from executive.remote import send_command
from skills.pack import protocol as P
from tests.support.packproc import start_pack, start_router
from tests.support.ports import free_port
from tests.support.remote import remote, running, wait_for

pytestmark = pytest.mark.usefixtures("test_registry")
REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def shared_pack() -> Iterator[tuple[int, Any]]:
    """One router and lockstep pack for this module's tests (each runs its own executive on it)."""
    port = free_port()
    with start_router(port), start_pack(port, "r1") as pack:
        yield port, pack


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
        assert wait_for(lambda: ex.tick_count > ticks + 10), "ticking goes on after the resume"
        assert ex.clock.now() > t_paused + 0.1, "and mission time with it"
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


def test_no_executive_answering_is_exit_2(tmp_path: Path, shared_pack: tuple[int, Any]) -> None:
    with running(tmp_path, "sequence: {children: [{t_forever: {}}]}", shared=shared_pack) as r:
        assert wait_for(lambda: r["ex"].tick_count > 2)
        r_ = remote(shared_pack[0], "status", "--id", "nobody")
        assert r_.returncode == 2 and "no executive answered" in r_.stderr
        ok = remote(shared_pack[0], "status", "--id", "r1")  # the same query to the running executive's id is answered
        assert ok.returncode == 0 and "running" in ok.stdout, ok.stdout + ok.stderr
