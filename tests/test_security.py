"""Security: Zenoh authentication and access control of deploy/secure/router.json5, role by role.

A real router subprocess (``onwing router --config`` on a copy of the shipped file, with a
throwaway user dictionary) on a free loopback port; a real pack subprocess logged in as
``pack`` with the shipped client config; the executive's own pack link and remote-control
server (``executive.packlink`` / ``executive.remote``) in a session logged in as
``executive``; and one session for each other role (operator, viewer, and impostors): a
session's own traffic skips the router's ACL, so every role gets its own session.

The executive's mission is replaced by a small recorder of the requests that reach it (the
real :class:`~executive.remote.RemoteServer` decodes and forwards them): a command "has no
effect" when nothing reaches the executive, the pack's state (its last command sequence
number, its mode and its simulated time) is unchanged and the sender got no reply. Every such
test also sends the same thing from a role that may (or with the right credentials) and sees
it get through, so an ACL that let nothing through at all could not pass.
"""

from __future__ import annotations

import contextlib
import secrets
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import msgspec
import pytest
import zenoh

from executive.packlink import PackLink
from executive.remote import RemoteServer, list_robots, send_command
from skills.pack import netconfig as nc
from skills.pack import protocol as P
from skills.pack.link import LinkError
from tests.support.packproc import REPO, ProcessError, rest_spools, stop_process, wait_port
from tests.support.ports import free_port

SECURE = REPO / "deploy" / "secure"
ROLES = ("executive", "pack", "operator-r1", "operator-r2", "viewer", "tracker")
#: the shipped client config each role starts from (an operator of any robot: operator.json5)
CLIENT_FILE = {"operator-r1": "operator", "operator-r2": "operator"}
RID = "r1"
KEYS = P.Keys(RID)


# ----------------------------------------------------------------------------- set-up
class Site:
    """Router + pack subprocesses and the passwords of this test module."""

    def __init__(self, tmp: Path) -> None:
        self.tmp = tmp
        self.port = free_port()
        self.endpoint = nc.loopback_endpoint(self.port)
        self.passwords = {r: secrets.token_urlsafe(12) for r in ROLES}
        users = tmp / "users.txt"
        users.write_text("".join(f"{r}:{pw}\n" for r, pw in self.passwords.items()))
        users.chmod(0o600)
        text = (SECURE / "router.json5").read_text()
        assert "deploy/secure/users.example.txt" in text
        self.router_file = tmp / "router.json5"
        self.router_file.write_text(text.replace("deploy/secure/users.example.txt", str(users)))
        self.procs: list[subprocess.Popen[bytes]] = []
        self.logs: list[Any] = []

    def config(self, role: str, password: str | None = None, **kw: Any) -> Any:
        """The shipped client config of ``role`` with this site's endpoint and password."""
        pw = self.passwords[role] if password is None else password
        cfg = nc.client_config([self.endpoint], user=role, password=pw, **kw)
        return nc.zenoh_config(cfg, str(SECURE / "clients" / f"{CLIENT_FILE.get(role, role)}.json5"))

    def session(self, role: str) -> zenoh.Session:
        return zenoh.open(self.config(role))

    def start(self, cmd: list[str], what: str) -> subprocess.Popen[bytes]:
        log = tempfile.TemporaryFile()  # noqa: SIM115 - closed in close()
        self.logs.append(log)
        proc = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, cwd=str(REPO))
        self.procs.append(proc)
        return proc

    def log(self, i: int) -> str:
        f = self.logs[i]
        f.flush()
        f.seek(0)
        return f.read().decode(errors="replace")[-3000:]

    def close(self) -> None:
        for p in reversed(self.procs):
            stop_process(p)
        for f in self.logs:
            f.close()


_SITE_ERROR: list[str] = []


@pytest.fixture(scope="module")
def site(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Site]:
    """The router (ACL on) and the pack (fault injection on), logged in as ``pack`` (one of each for the module)."""
    if _SITE_ERROR:  # a module fixture that failed is set up again for every test: fail at once instead
        raise ProcessError(_SITE_ERROR[0])
    s = Site(tmp_path_factory.mktemp("secure"))
    try:
        router = s.start(
            [sys.executable, "-m", "executive.cli", "router", "--config", str(s.router_file), "--listen", s.endpoint, "--quiet"], "router"
        )
        try:
            wait_port(s.port, 10.0, router)
        except ProcessError as exc:
            raise ProcessError(f"secure router did not start: {exc}\n{s.log(0)}") from None
        pack_cfg = s.tmp / "pack.json5"
        text = (SECURE / "clients" / "pack.json5").read_text().replace("CHANGE-ME-pack", s.passwords["pack"])
        pack_cfg.write_text(text)
        pack = s.start(
            [
                sys.executable,
                "-m",
                "hw_sim",
                "--id",
                RID,
                "--connect",
                s.endpoint,
                "--clock",
                "lockstep",
                "--zenoh-config",
                str(pack_cfg),
                "--fault-injection",  # the fault key is served: only the executive may reach it
            ],
            "pack",
        )
        with s.session("executive") as probe:
            end = time.monotonic() + 60.0  # the pack imports the arm models: slow on a loaded machine
            while not list(probe.liveliness().get(KEYS.alive_pack, timeout=0.5)):
                if pack.poll() is not None or time.monotonic() > end:
                    raise ProcessError(f"pack did not come up (exit {pack.poll()}):\n{s.log(1)}")
                time.sleep(0.05)
    except BaseException as exc:  # nothing is left running whatever went wrong
        _SITE_ERROR.append(f"{type(exc).__name__}: {exc}")
        s.close()
        raise
    try:
        yield s
    finally:
        s.close()


class FakeMission:
    """What RemoteServer steers: records every request that reaches the executive."""

    def __init__(self, robot_id: str = RID) -> None:
        self.robot_id = robot_id
        self.listeners: list[Any] = []
        self.state = "running"
        self.requests: list[tuple[str, str]] = []
        self.lock = threading.Lock()

    def status(self) -> P.ExecStatus:
        return P.ExecStatus(
            schema=P.SCHEMA,
            robot_id=self.robot_id,
            mission="secure_test",
            state=self.state,  # type: ignore[arg-type]
            tick=len(self.requests),
            sim_time_s=0.0,
            active_path=[],
            nodes={},
            blackboard={},
        )

    def request(
        self, cmd: str, *, yaw_rad: float = 0.0, pitch_rad: float = 0.0, operator: str = "", wait_s: float = 0.0
    ) -> tuple[bool, str]:
        with self.lock:
            self.requests.append((cmd, operator))
            if cmd == "pause":
                self.state = "paused"
            elif cmd == "resume":
                self.state = "running"
            elif cmd == "abort":
                self.state = "aborted"
        for fn in list(self.listeners):
            fn(self.status())
        return True, ""


@contextlib.contextmanager
def executive(site: Site) -> Iterator[tuple[PackLink, FakeMission, RemoteServer]]:
    """The executive's session (user ``executive``): pack link + remote-control server."""
    session = site.session("executive")
    link = server = None
    try:
        link = PackLink(None, RID, session=session)
        assert link.wait_alive(10.0), "the executive does not see the pack's liveliness token"
        mission = FakeMission()
        server = RemoteServer(session, RID, mission, min_period_s=0.0)
        yield link, mission, server
    finally:
        if server is not None:
            server.close()
        if link is not None:
            link.close()
        session.close()


def pack_state(link: PackLink) -> tuple[int, str, float, bool, float]:
    """(last command seq the pack carried out, mode, sim time, spindle on, drum feed) from a state query."""
    tel = link.state().telemetry
    assert tel is not None
    return tel.last_cmd_seq, tel.state, tel.sim_time_s, tel.spindle_on, tel.drum_feed_mm


def replies(session: zenoh.Session, key: str, payload: bytes = b"", timeout_s: float = 1.0) -> list[Any]:
    return list(session.get(key, payload=payload, timeout=timeout_s))


def _cmd(cls: type, **fields: Any) -> bytes:
    return P.encode(cls(schema=P.SCHEMA, seq=10_000, **fields))


HOSTILE_PACK_COMMANDS = [
    ("setpoint", _cmd(P.Setpoint, spools_mm=[5.0] * P.N_SPOOLS, drum_feed_mm=50.0)),
    ("spindle", _cmd(P.Spindle, on=True, rpm=20000.0)),
    ("estop", _cmd(P.EStop, reason="not yours")),
    ("reset", _cmd(P.Reset)),
    ("hold", _cmd(P.Hold)),
    ("advance", _cmd(P.Advance, dt_s=1.0)),
    ("state", _cmd(P.StateQuery)),
]


# ----------------------------------------------------------------------------- connection
@pytest.mark.parametrize(
    "user, password",
    [("operator-r1", "wrong-password"), ("nobody", "whatever"), ("viewer", ""), (None, None)],
    ids=["wrong-password", "unknown-user", "empty-password", "no-credentials"],
)
def test_wrong_or_missing_credentials_are_refused_at_connection(site: Site, user: str | None, password: str | None) -> None:
    cfg = nc.client_config([site.endpoint], user=user, password=password, connect_timeout_ms=600)
    with pytest.raises(zenoh.ZError, match="Unable to connect"):
        zenoh.open(nc.zenoh_config(cfg)).close()
    # the same config with a user's right password connects
    good = nc.client_config([site.endpoint], user="operator-r1", password=site.passwords["operator-r1"], connect_timeout_ms=600)
    with zenoh.open(nc.zenoh_config(good)) as s:
        assert len(s.info.routers_zid()) == 1


def test_every_role_with_its_password_connects(site: Site) -> None:
    for role in ROLES:
        with site.session(role) as s:
            assert len(s.info.routers_zid()) == 1, role


# ----------------------------------------------------------------------------- executive
def test_operator_commands_work_and_viewer_sees_status_and_liveliness(site: Site) -> None:
    with executive(site) as (_link, mission, _server), site.session("operator-r1") as op, site.session("viewer") as vw:
        seen: list[P.ExecStatus] = []
        sub = vw.declare_subscriber(KEYS.exec_status, lambda s: seen.append(msgspec.json.decode(s.payload.to_bytes(), type=P.ExecStatus)))
        try:
            alive = {str(r.ok.key_expr) for r in vw.liveliness().get(f"{KEYS.root}/alive/*", timeout=1.0) if r.ok is not None}
            assert alive == {KEYS.alive_pack, KEYS.alive_exec}
            time.sleep(0.2)
            st = send_command(op, RID, "status", timeout_s=2.0)
            assert st is not None and st.ok and st.status is not None and st.status.mission == "secure_test"
            for cmd, state in (("pause", "paused"), ("resume", "running"), ("abort", "aborted")):
                r = send_command(op, RID, cmd, operator="alice", timeout_s=2.0)
                assert r is not None and r.ok and r.state == state, (cmd, r)
            assert mission.requests == [("pause", "alice"), ("resume", "alice"), ("abort", "alice")]
            end = time.monotonic() + 2.0
            while len(seen) < 3 and time.monotonic() < end:
                time.sleep(0.02)
            assert [s.state for s in seen][-3:] == ["paused", "running", "aborted"]
        finally:
            sub.undeclare()


@pytest.mark.parametrize("role", ["viewer", "tracker", "pack"])
def test_a_non_operator_cannot_command_the_executive(site: Site, role: str) -> None:
    cmds = ("pause", "step", "nudge", "status", "abort")
    with executive(site) as (_link, mission, _server), site.session(role) as s, site.session("operator-r1") as op:
        for cmd in cmds:
            assert replies(s, KEYS.exec_cmd(cmd), P.encode(P.ExecCommand(schema=P.SCHEMA)), 0.5) == [], cmd
            assert send_command(s, RID, cmd, timeout_s=0.5) is None
        assert mission.requests == [] and mission.state == "running"
        # the same commands from the operator reach the executive
        for cmd in cmds:
            r = send_command(op, RID, cmd, operator="alice", timeout_s=2.0)
            assert r is not None and r.ok, (cmd, r)
        assert mission.requests == [(c, "alice") for c in cmds if c != "status"] and mission.state == "aborted"


# ----------------------------------------------------------------------------- pack
def test_only_the_executive_commands_the_pack(site: Site) -> None:
    with executive(site) as (link, _mission, _server):
        before = pack_state(link)
        for role in ("operator-r1", "viewer", "tracker"):
            with site.session(role) as s:
                for name, payload in HOSTILE_PACK_COMMANDS:
                    assert replies(s, KEYS.pack_cmd(name), payload, 0.5) == [], (role, name)
                assert replies(s, KEYS.camera("left"), b"", 0.5) == [], role
                assert replies(s, KEYS.fault, b"", 0.5) == [], role
        # nothing reached the pack: no new command sequence number, same mode, time not moved, spindle off
        assert pack_state(link) == before
        assert before[0] != 10_000 and not before[3]
        # the executive's own commands work
        ack = link.setpoint(rest_spools(5.0), 5.0)
        assert ack.ok and pack_state(link)[0] == ack.seq
        link.advance(0.1)
        seq, mode, t, _spindle, _feed = pack_state(link)
        assert seq == ack.seq and mode == "ok" and t == pytest.approx(before[2] + 0.1)
        tel = link.latest()
        assert tel is not None and tel.drum_feed_mm > 0.0
        assert link.health.frames > 0 and link.health.bad_frames == 0, "the executive receives the pack's telemetry"
        with pytest.raises(LinkError, match="no cameras"):  # the capture query reaches the pack (started without a world)
            link.capture("left", timeout_s=2.0)
        fault = replies(link.session, KEYS.fault, _cmd(P.FaultInject, kind="clear"), 2.0)  # and the fault query
        assert len(fault) == 1 and fault[0].ok is not None and P.decode_ack(fault[0].ok.payload.to_bytes()).ok
        link.hold()


def test_operators_and_viewers_do_not_receive_pack_telemetry(site: Site) -> None:
    with (
        executive(site) as (link, _m, _s),
        site.session("operator-r1") as op,
        site.session("viewer") as vw,
        site.session("executive") as ex,
    ):
        got: list[bytes] = []
        allowed: list[bytes] = []
        subs = [s.declare_subscriber(KEYS.telemetry, lambda smp: got.append(smp.payload.to_bytes())) for s in (op, vw)]
        subs.append(ex.declare_subscriber(KEYS.telemetry, lambda smp: allowed.append(smp.payload.to_bytes())))
        try:
            time.sleep(0.2)  # the subscriptions reach the router
            link.advance(0.1)
            # the same subscription from the executive's role receives the advance's frames ...
            end = time.monotonic() + 5.0
            while len(allowed) < 50 and time.monotonic() < end:
                time.sleep(0.02)
            assert len(allowed) >= 50, f"the executive's second session got {len(allowed)} of the 50 frames of 0.1 s at 500 Hz"
            time.sleep(0.1)
            # ... and the operator's and the viewer's none of them
            assert got == []
        finally:
            for sub in subs:
                sub.undeclare()


# ----------------------------------------------------------------------------- impostors
def test_impostors_cannot_serve_exec_or_pack_queryables(site: Site) -> None:
    fake_ack = P.encode(P.Ack(schema=P.SCHEMA, seq=0, ok=True, error="", sim_time_s=999.0, state="fake"))
    with executive(site) as (link, mission, _server), site.session("viewer") as vw, site.session("tracker") as tr:
        calls: list[str] = []

        def fake(q: zenoh.Query) -> None:
            calls.append(str(q.key_expr))
            q.reply(q.key_expr, fake_ack)

        ents = [
            vw.declare_queryable(f"{KEYS.pack_cmd_prefix}/*", fake, complete=True),
            tr.declare_queryable(f"{KEYS.camera_prefix}/*/capture", fake, complete=True),
            vw.declare_queryable(f"{KEYS.exec_cmd_prefix}/*", fake, complete=True),
            tr.declare_queryable("onwing/@v1/r2/pack/cmd/*", fake, complete=True),
            vw.declare_queryable("onwing/@v1/r2/exec/cmd/*", fake, complete=True),
            vw.liveliness().declare_token("onwing/@v1/r2/alive/pack"),
            tr.liveliness().declare_token("onwing/@v1/r2/alive/exec"),
        ]
        try:
            time.sleep(0.3)
            with site.session("operator-r1") as op, site.session("operator-r2") as op2:
                # the operator reaches only the real executive, never the impostor
                rs = replies(op, KEYS.exec_cmd("status"), b"", 1.0)
                assert len(rs) == 1 and rs[0].ok is not None
                assert msgspec.json.decode(rs[0].ok.payload.to_bytes(), type=P.ExecStatus).mission == "secure_test"
                # (r2's operator, who may query r2: the impostor's queryable is what stays unreached)
                assert replies(op2, "onwing/@v1/r2/exec/cmd/status", b"", 0.5) == []
                assert list(op2.liveliness().get("onwing/@v1/r2/alive/*", timeout=0.5)) == []
            # the executive reaches only the real pack
            for name in ("state", "hold", "heartbeat"):
                rs = replies(
                    link.session, KEYS.pack_cmd(name), _cmd({"state": P.StateQuery, "hold": P.Hold, "heartbeat": P.Heartbeat}[name])
                )
                assert len(rs) == 1 and rs[0].ok is not None, name
                assert P.decode_ack(rs[0].ok.payload.to_bytes()).state != "fake"
            assert replies(link.session, "onwing/@v1/r2/pack/cmd/state", _cmd(P.StateQuery), 0.5) == []
            with PackLink(None, "r2", session=link.session) as fake_link:
                assert not fake_link.wait_alive(0.5), "an impostor's liveliness token must not make a pack appear"
                # the same queryables and token from the roles that may serve them are reached
                with site.session("pack") as pk, site.session("executive") as ex2:
                    real_ack = P.encode(P.Ack(schema=P.SCHEMA, seq=0, ok=True, error="", sim_time_s=1.0, state="ok"))
                    real_status = msgspec.json.encode(P.ExecStatus(P.SCHEMA, "r2", "real_r2", "running", 0, 0.0, [], {}, {}))
                    legit = [
                        pk.declare_queryable("onwing/@v1/r2/pack/cmd/*", lambda q: q.reply(q.key_expr, real_ack), complete=True),
                        pk.liveliness().declare_token("onwing/@v1/r2/alive/pack"),
                        ex2.declare_queryable("onwing/@v1/r2/exec/cmd/*", lambda q: q.reply(q.key_expr, real_status), complete=True),
                    ]
                    try:
                        assert fake_link.wait_alive(5.0), "the pack role's liveliness token makes r2's pack appear"
                        rs = replies(link.session, "onwing/@v1/r2/pack/cmd/state", _cmd(P.StateQuery), 2.0)
                        assert [P.decode_ack(r.ok.payload.to_bytes()).state for r in rs if r.ok is not None] == ["ok"]
                        with site.session("operator-r2") as op:
                            rs = replies(op, "onwing/@v1/r2/exec/cmd/status", b"", 2.0)
                            assert [msgspec.json.decode(r.ok.payload.to_bytes(), type=P.ExecStatus).mission for r in rs] == ["real_r2"]
                            alive = {str(r.ok.key_expr) for r in op.liveliness().get("onwing/@v1/r2/alive/*", timeout=1.0) if r.ok}
                            assert alive == {"onwing/@v1/r2/alive/pack"}, "the impostor's exec token stays hidden"
                    finally:
                        for e in legit:
                            e.undeclare()
            assert calls == []
            assert mission.requests == []
        finally:
            for e in ents:
                e.undeclare()


@pytest.mark.parametrize("role", ["viewer", "operator-r1", "tracker", "pack"])
def test_impostors_cannot_publish_status(site: Site, role: str) -> None:
    with executive(site) as (_link, mission, _server), site.session("viewer") as vw, site.session(role) as imp:
        got: list[bytes] = []
        sub = vw.declare_subscriber(KEYS.exec_status, lambda s: got.append(s.payload.to_bytes()))
        try:
            time.sleep(0.2)
            fake = msgspec.json.encode(P.ExecStatus(P.SCHEMA, RID, "FAKE", "succeeded", 0, 0.0, [], {}, {}))
            for _ in range(5):
                imp.put(KEYS.exec_status, fake)
            mission.request("pause")  # the real executive's status change goes out
            end = time.monotonic() + 2.0
            while not got and time.monotonic() < end:
                time.sleep(0.02)
            time.sleep(0.1)
            assert got and all(b"FAKE" not in g for g in got)
            assert msgspec.json.decode(got[-1], type=P.ExecStatus).state == "paused"
        finally:
            sub.undeclare()


def test_impostors_cannot_publish_telemetry_to_the_executive(site: Site) -> None:
    with (
        executive(site) as (link, _m, _s),
        site.session("operator-r1") as op,
        site.session("tracker") as tr,
        site.session("pack") as pk,
    ):
        link.state()
        link.take_new_truth()
        before = (link.health.frames, link.health.bad_frames, link.latest())
        tel = before[2]
        assert tel is not None
        fake = P.encode_msgpack(msgspec.structs.replace(tel, seq=tel.seq + 1000, state="ok", drum_feed_mm=123.0))
        fake_truth = P.encode_msgpack(P.Truth(P.SCHEMA, 1, tel.sim_time_s, [0.0] * 24, [], [0.0] * 16, 0.0, feed_mm=123.0))
        garbage = b"\x00garbage"
        for s in (op, tr):
            for _ in range(5):
                s.put(KEYS.telemetry, fake)
                s.put(KEYS.telemetry, garbage)
                s.put(KEYS.truth, fake_truth)
        time.sleep(0.3)
        assert (link.health.frames, link.health.bad_frames) == before[:2]
        latest = link.latest()
        assert latest is not None and latest.drum_feed_mm != 123.0
        assert link.take_new_truth() is None
        # the same frames from the pack's role reach the executive (the lockstep pack itself publishes nothing meanwhile)
        pk.put(KEYS.telemetry, garbage)
        pk.put(KEYS.telemetry, fake)
        pk.put(KEYS.truth, fake_truth)
        end = time.monotonic() + 5.0
        while ((lt := link.latest()) is None or lt.drum_feed_mm != 123.0) and time.monotonic() < end:
            time.sleep(0.02)
        assert link.latest() is not None and link.latest().drum_feed_mm == 123.0, "the pack's own frame did not arrive"
        assert link.health.bad_frames == before[1] + 1
        truth = link.take_new_truth()
        end = time.monotonic() + 2.0
        while truth is None and time.monotonic() < end:
            time.sleep(0.02)
            truth = link.take_new_truth()
        assert truth is not None and truth.feed_mm == 123.0


def test_only_the_tracker_publishes_tip_measurements(site: Site) -> None:
    with site.session("executive") as ex, site.session("tracker") as tr, site.session("operator-r1") as op, site.session("viewer") as vw:
        got: list[str] = []
        sub = ex.declare_subscriber(KEYS.tracker_tip, lambda s: got.append(s.payload.to_bytes().decode()))
        try:
            time.sleep(0.2)
            for name, s in (("operator-r1", op), ("viewer", vw), ("tracker", tr)):  # (the pack may too: its simulated tracker)
                s.put(KEYS.tracker_tip, name.encode())
            end = time.monotonic() + 2.0
            while not got and time.monotonic() < end:
                time.sleep(0.02)
            time.sleep(0.1)
            assert got == ["tracker"]
        finally:
            sub.undeclare()


# ----------------------------------------------------------------------------- per-robot rights
def test_an_operator_has_rights_on_named_robots_only_and_viewers_see_every_robot(site: Site) -> None:
    """operator-r1 pauses r1 and is refused on r2 (no executive answers it, r2 never hears of it);
    operator-r2 pauses r2 (the positive control); a viewer's list shows both robots."""
    with site.session("executive") as es, site.session("operator-r1") as op1, site.session("operator-r2") as op2:
        m1, m2 = FakeMission("r1"), FakeMission("r2")
        servers = [RemoteServer(es, "r1", m1, min_period_s=0.0), RemoteServer(es, "r2", m2, min_period_s=0.0)]
        stop = threading.Event()

        def tick() -> None:  # the executives' status publications, as a ticking executive makes them
            while not stop.wait(0.02):
                for m in (m1, m2):
                    for fn in list(m.listeners):
                        fn(m.status())

        ticker = threading.Thread(target=tick, daemon=True)
        ticker.start()
        try:
            time.sleep(0.3)
            r = send_command(op1, "r1", "pause", operator="op1", timeout_s=2.0)
            assert r is not None and r.ok, r
            assert m1.requests == [("pause", "op1")]
            assert send_command(op1, "r2", "pause", operator="op1", timeout_s=1.0) is None, "operator-r1 reached r2's executive"
            assert send_command(op1, "r2", "status", timeout_s=1.0) is None
            assert m2.requests == [] and m2.state == "running"
            # a wildcard for the robot reaches no executive either (the ACL, and each executive refuses it)
            body = P.encode(P.ExecCommand(schema=P.SCHEMA, operator="op1"))
            list(op1.get("onwing/@v1/*/exec/cmd/abort", payload=body, timeout=1.0))
            assert m2.requests == [] and [c for c, _ in m1.requests] == ["pause"]
            # the positive control: r2's operator pauses r2
            r = send_command(op2, "r2", "pause", operator="op2", timeout_s=2.0)
            assert r is not None and r.ok, r
            assert m2.requests == [("pause", "op2")] and m2.state == "paused"
            assert send_command(op2, "r1", "resume", operator="op2", timeout_s=1.0) is None and m1.state == "paused"
            with site.session("viewer") as vw:
                fleet = {e.robot_id: e for e in list_robots(vw, timeout_s=1.0)}
            assert set(fleet) >= {"r1", "r2"}, fleet
            assert fleet["r1"].executive and fleet["r2"].executive
            assert fleet["r1"].status is not None and fleet["r1"].status.state == "paused"
            assert fleet["r2"].status is not None and fleet["r2"].status.state == "paused"
            assert fleet["r1"].pack and fleet["r1"].sections == 12, "the viewer sees the pack's describe token"
        finally:
            stop.set()
            ticker.join(2)
            for sv in servers:
                sv.close()


# ----------------------------------------------------------------------------- credentials
def _router(config: Path, port: int, *extra: str) -> subprocess.Popen[bytes]:
    cmd = [sys.executable, "-m", "executive.cli", "router", "--config", str(config), "--listen", f"tcp/127.0.0.1:{port}", *extra]
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, cwd=str(REPO))


def test_the_secure_router_refuses_the_example_passwords_unless_told_it_is_a_demo() -> None:
    port = free_port()
    p = _router(SECURE / "router.json5", port)
    try:
        _out, err = p.communicate(timeout=30)
    finally:
        stop_process(p)
    text = err.decode()
    assert p.returncode == 2, text
    assert "example passwords" in text and "make-credentials.sh" in text and "--demo" in text, text
    assert "Traceback" not in text
    p = _router(SECURE / "router.json5", port, "--demo")
    try:
        wait_port(port, 15.0, p)
    finally:
        stop_process(p)


def test_make_credentials_makes_a_router_and_clients_that_work(tmp_path: Path) -> None:
    out = tmp_path / "site"
    r = subprocess.run(["sh", str(SECURE / "make-credentials.sh"), str(out)], capture_output=True, text=True, cwd=str(REPO), timeout=60)
    assert r.returncode == 0, r.stderr
    users = dict(ln.split(":", 1) for ln in (out / "users.txt").read_text().splitlines())
    assert set(users) >= {"executive", "pack", "operator-r1", "operator-r2", "viewer", "tracker"}
    assert not any(pw.startswith("CHANGE-ME") for pw in users.values()) and len(set(users.values())) == len(users)
    assert (out / "users.txt").stat().st_mode & 0o077 == 0, "the dictionary is readable by others"
    port = free_port()
    p = _router(out / "router.json5", port)  # real passwords: no --demo needed
    try:
        wait_port(port, 15.0, p)
        ep = nc.loopback_endpoint(port)
        conf = nc.zenoh_config({"connect": {"endpoints": [ep]}}, str(out / "clients" / "operator-r1.json5"))
        with zenoh.open(conf) as s:
            assert len(s.info.routers_zid()) == 1
        wrong = nc.zenoh_config(nc.client_config([ep], user="operator-r1", password="CHANGE-ME-operator-r1", connect_timeout_ms=600))
        with pytest.raises(zenoh.ZError):
            zenoh.open(wrong).close()
    finally:
        stop_process(p)
