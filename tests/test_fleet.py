"""Several robots on one network: a mesh of routers, arms of two sizes, commands that reach only
their robot, and ``onwing remote list`` from any router.

Real processes on loopback: routers (``onwing router``, the second one ``--connect``-ed to the
first), lockstep packs (``python -m hw_sim``; one drives a 10-section arm: the shipped robot file
with two middle sections removed), executives (in-process ``Executive`` + ``RemoteServer`` for
the command tests, ``onwing run --connect`` subprocesses for the missions).
"""

from __future__ import annotations

import contextlib
import json
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from skills.pack import protocol as P
from tests.support import REPO
from tests.support.packproc import PackClient, open_client_session, start_pack, start_router
from tests.support.ports import free_port
from tests.support.remote import running, wait_for
from tests.support.robots import SHIPPED, ten_section_robot


def _remote(port: int, *args: str) -> subprocess.CompletedProcess[str]:
    cmd = [sys.executable, "-m", "executive.cli", "remote", "--connect", f"tcp/127.0.0.1:{port}", *args]
    return subprocess.run(cmd, capture_output=True, text=True, cwd=str(REPO), timeout=60)


@contextlib.contextmanager
def _mesh(tmp: Path) -> Iterator[dict[str, Any]]:
    """Router A; router B linked to A; packs r1 (12 sections) on A, r2 (10) and r3 (12) on B."""
    pa, pb = free_port(), free_port()
    robot10 = ten_section_robot(tmp)
    with contextlib.ExitStack() as st:
        st.enter_context(start_router(pa))
        st.enter_context(start_router(pb, extra_args=["--connect", f"tcp/127.0.0.1:{pa}"]))
        packs = {
            "r1": st.enter_context(start_pack(pa, "r1")),
            "r2": st.enter_context(start_pack(pb, "r2", extra_args=["--robot", str(robot10)])),
            "r3": st.enter_context(start_pack(pb, "r3")),
        }
        yield {"a": pa, "b": pb, "packs": packs, "robot10": robot10}


def test_a_mesh_of_two_routers_lists_every_robot_and_commands_reach_only_their_robot(tmp_path: Path, test_registry: None) -> None:
    with _mesh(tmp_path) as m, contextlib.ExitStack() as st:
        pa, pb = m["a"], m["b"]
        # executives: r1's on router B (its pack is on A), r2's and r3's on A (theirs are on B)
        ex = {}
        for rid, port in (("r1", pb), ("r2", pa), ("r3", pa)):
            (tmp_path / rid).mkdir()
            ex[rid] = st.enter_context(
                running(tmp_path / rid, "sequence: {children: [{t_forever: {}}]}", robot_id=rid, shared=(port, m["packs"][rid]))
            )
        assert wait_for(lambda: all(e["ex"].tick_count > 5 for e in ex.values()), 30), {k: e["ex"].tick_count for k, e in ex.items()}
        assert ex["r2"]["link"].counts == P.Counts(20, 40), "r2's link checks frames against its pack's counts"
        # the fleet, from either router
        for port in (pa, pb):
            r = _remote(port, "list", "--json")
            assert r.returncode == 0, r.stderr
            fleet = {e["robot_id"]: e for e in json.loads(r.stdout)}
            assert sorted(fleet) == ["r1", "r2", "r3"], fleet
            for rid, sections in (("r1", 12), ("r2", 10), ("r3", 12)):
                e = fleet[rid]
                assert e["pack"] and e["executive"], e
                assert (e["sections"], e["spools"], e["cables"]) == (sections, 2 * sections, 4 * sections), e
                assert e["status"]["state"] == "running" and e["status"]["active_path"][-1] == "t_forever", e
        table = _remote(pb, "list").stdout
        assert "r2" in table and "10 sections, 20 spools, 40 cables" in table and "t_forever" in table, table
        # a command to r2 reaches r2 only
        r = _remote(pb, "--id", "r2", "pause")
        assert r.returncode == 0, r.stderr
        assert wait_for(lambda: ex["r2"]["ex"].state == "paused", 5)
        before = {k: e["ex"].tick_count for k, e in ex.items()}
        time.sleep(0.5)
        assert ex["r1"]["ex"].state == ex["r3"]["ex"].state == "running"
        assert ex["r1"]["ex"].tick_count > before["r1"] and ex["r3"]["ex"].tick_count > before["r3"], "r1 and r3 go on"
        assert ex["r2"]["ex"].tick_count == before["r2"], "r2 is paused"
        # ... and abort to r3 ends r3 alone
        assert _remote(pa, "--id", "r3", "abort").returncode == 0
        assert wait_for(lambda: "result" in ex["r3"], 15) and ex["r3"]["result"].outcome == "aborted"
        assert ex["r1"]["ex"].state == "running" and ex["r2"]["ex"].state == "paused"
        # a command with a wildcard for the robot reaches nobody: every executive and pack refuses it
        with contextlib.closing(open_client_session(pb)) as s:
            body = P.encode(P.ExecCommand(schema=P.SCHEMA))
            replies = list(s.get("onwing/@v1/*/exec/cmd/resume", payload=body, timeout=3.0))
            errs = [P.decode_ack(r.err.payload.to_bytes()).error for r in replies if r.err is not None]
            assert len(errs) == 3 and all("must name one robot" in e for e in errs), errs  # (r3 has ended: its server still refuses)
            assert not [r for r in replies if r.ok is not None]
            estop = P.encode(P.EStop(schema=P.SCHEMA, seq=1, reason="every pack?"))
            replies = list(s.get("onwing/@v1/*/pack/cmd/estop", payload=estop, timeout=3.0))
            acks = [P.decode_ack(r.ok.payload.to_bytes(), P.Counts(20, 40)) for r in replies if r.ok is not None]
            assert len(acks) == 3 and not any(a.ok for a in acks) and all("must name one robot" in a.error for a in acks), acks
        assert ex["r2"]["ex"].state == "paused", "the wildcard resume did not resume r2"
        for rid in ("r1", "r2", "r3"):
            with PackClient(pa, rid) as c:
                c.describe()
                assert c.send("state").state != "estop", f"{rid} was e-stopped by a wildcard"
        assert ex["r1"]["ex"].state == "running"


def _short_mission(tmp: Path, name: str, robot: Path, robot_id: str) -> Path:
    p = tmp / f"{name}.yaml"
    p.write_text(
        f"mission: {name}\nrobot: {robot}\npack: {{robot_id: {robot_id}}}\ntick_hz: 25\n"
        "tree:\n  sequence:\n    children:\n      - uncoil: {feed_mm: 6.0}\n      - hold: {duration_s: 0.5}\n      - retract: {}\n"
    )
    return p


def _run(port: int, mission: Path, robot_id: str, out: Path) -> subprocess.CompletedProcess[str]:
    cmd = [sys.executable, "-m", "executive.cli", "run", str(mission), "--headless", "--no-record", "--out", str(out)]
    cmd += ["--connect", f"tcp/127.0.0.1:{port}", "--id", robot_id]
    return subprocess.run(cmd, capture_output=True, text=True, cwd=str(REPO), timeout=600)


def test_ten_and_twelve_section_arms_on_one_router(tmp_path: Path) -> None:
    port = free_port()
    robot10 = ten_section_robot(tmp_path)
    edited = tmp_path / "slender_25dof_edited.yaml"  # the same name and sizes, another value
    edited.write_text(SHIPPED.read_text().replace("pretension_n: 20.0", "pretension_n: 21.0"))
    with start_router(port), start_pack(port, "big") as big, start_pack(port, "small", extra_args=["--robot", str(robot10)]) as small:
        with PackClient(port, "small") as c:
            d = c.describe()
            assert (d.robot_name, d.sections, d.spools, d.cables) == ("slender_21dof", 10, 20, 40)
            assert d.length_mm == pytest.approx(1026.0, abs=1e-3) and d.simulator and d.clock == "lockstep"
            t = P.decode_ack(c.send_raw(P.Keys("small").pack_cmd("state"), P.encode(P.StateQuery(schema=P.SCHEMA, seq=1))), d.counts)
            assert t.telemetry is not None and len(t.telemetry.spool_pos_mm) == 20 and len(t.telemetry.tension_n) == 40
        # each arm runs its own mission, at the same time
        m12, m10 = _short_mission(tmp_path, "fleet12", SHIPPED, "big"), _short_mission(tmp_path, "fleet10", robot10, "small")
        procs = {}
        for name, mission, rid in (("12", m12, "big"), ("10", m10, "small")):
            cmd = [sys.executable, "-m", "executive.cli", "run", str(mission), "--headless", "--no-record", "--out", str(tmp_path / name)]
            cmd += ["--connect", f"tcp/127.0.0.1:{port}", "--id", rid]
            procs[name] = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=str(REPO))
        for name, p in procs.items():
            out, err = p.communicate(timeout=600)
            assert p.returncode == 0, f"{name}-section mission: {out}\n{err[-3000:]}"
            assert "SUCCEEDED" in out
        # a mission whose robot differs from the pack's is refused before anything moves, saying what differs
        with PackClient(port, "small") as c:
            c.describe()
            seq0 = c.state().last_cmd_seq
        r = _run(port, m12, "small", tmp_path / "bad")
        assert r.returncode == 2, r.stdout + r.stderr
        for what in (
            "robot name",
            "sections: the pack's arm has 10, the mission's robot 12",
            "spools: the pack has 20",
            "cables: the pack has 40",
        ):
            assert what in r.stderr, r.stderr
        assert "nothing was moved" in r.stderr
        assert "Traceback" not in r.stderr
        with PackClient(port, "small") as c:
            c.describe()
            assert c.state().last_cmd_seq == seq0, "the refused mission sent the pack a command"
        m_edit = _short_mission(tmp_path, "fleet_edit", edited, "big")
        r = _run(port, m_edit, "big", tmp_path / "bad2")
        assert r.returncode == 2 and "robot file: the pack's has SHA-256" in r.stderr, r.stderr
        assert "sections:" not in r.stderr and "spools:" not in r.stderr, "only the file differs"
        assert big.proc.poll() is None and small.proc.poll() is None


def test_a_second_executive_for_a_robot_is_refused(tmp_path: Path, test_registry: None) -> None:
    port = free_port()
    with (
        start_router(port),
        start_pack(port, "solo") as pack,
        running(tmp_path, "sequence: {children: [{t_forever: {}}]}", robot_id="solo", shared=(port, pack)) as ex,
    ):
        assert wait_for(lambda: ex["ex"].tick_count > 3, 20)
        r = _run(port, _short_mission(tmp_path, "second", SHIPPED, "solo"), "solo", tmp_path / "second")
        assert r.returncode == 2 and "already has an executive" in r.stderr, r.stderr
        assert ex["ex"].state == "running"
