"""The pack as a real subprocess, talked to over Zenoh through a router subprocess (all on loopback).

Topology (as in production): ``onwing router`` on a free loopback port; the pack and the
test are Zenoh clients of it. Every process is stopped by the helpers in ``tests/support/packproc.py``.
"""

from __future__ import annotations

import signal
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
import zenoh

from skills.models.arm import Arm
from skills.pack import protocol as P
from tests.support.packproc import PackClient, ProcessError, start_pack, start_router
from tests.support.ports import free_port

L = Arm.default().total_length_mm
FULL = ["--feed-mm", f"{L}"]  # the whole arm out of the guide: every section free to bend


@pytest.fixture(scope="module")
def router_port() -> Iterator[int]:
    port = free_port()
    with start_router(port):
        yield port


@pytest.fixture(scope="module")
def lockstep_pack(router_port: int) -> Iterator[str]:
    with start_pack(router_port, "ls1", fault_injection=True, extra_args=FULL):
        yield "ls1"


@pytest.fixture
def client(router_port: int, lockstep_pack: str) -> Iterator[PackClient]:
    with PackClient(router_port, lockstep_pack) as c:
        # each test starts from a held, fault-free pack
        c.send("fault", kind="clear")
        c.send("estop")
        assert c.send("reset").ok
        yield c


def _sp(i: int | None = None, v: float = 0.0) -> list[float]:
    out = [0.0] * 24
    if i is not None:
        out[i] = v
    return out


def test_commands_move_motors_within_their_limits(client: PackClient) -> None:
    arm = Arm.default()
    sub = client.subscribe("telemetry")
    time.sleep(0.2)  # let the subscription reach the router
    start = client.state().spool_pos_mm
    target = list(start)
    target[2] = start[2] + 10.0
    target[5] = start[5] - 4.0
    assert client.setpoint(target, L).ok
    vmax = 0.0
    for _ in range(40):
        assert client.send("heartbeat").ok
        ack = client.advance(0.02)
    tel = ack.telemetry
    assert tel is not None and tel.state == "ok", tel
    assert tel.spool_pos_mm[2] == pytest.approx(target[2], abs=2e-3)
    assert tel.spool_pos_mm[5] == pytest.approx(target[5], abs=2e-3)
    seqs = []
    while (s := sub.handler.try_recv()) is not None:
        t = P.decode_telemetry(s.payload.to_bytes())
        vmax = max(vmax, *map(abs, t.spool_vel_mm_s))
        seqs.append(t.seq)
    sub.undeclare()
    assert len(seqs) == 400 and seqs == list(range(seqs[0], seqs[0] + 400))  # 500 Hz of sim time over 0.8 s, none lost
    assert 0 < vmax <= arm.spool.max_speed_mm_s * 1.01


def test_bad_frames_get_error_replies_and_the_pack_keeps_state(client: PackClient) -> None:
    assert client.setpoint(_sp(22, 1.0), L).ok
    client.advance(0.1)
    before = client.state()
    k = client.keys
    frames = [
        (k.pack_cmd("setpoint"), b"not json at all"),
        (k.pack_cmd("setpoint"), b'{"type":"setpoint","schema":7,"seq":1,"spools_mm":[],"drum_feed_mm":0}'),
        (k.pack_cmd("setpoint"), P.encode(P.Setpoint(schema=1, seq=2, spools_mm=[0.0] * 25, drum_feed_mm=0.0))),
        (k.pack_cmd("setpoint"), P.encode(P.Setpoint(schema=1, seq=3, spools_mm=_sp(3, 999.0), drum_feed_mm=0.0))),
        (k.pack_cmd("spindle"), P.encode(P.Spindle(schema=1, seq=4, on=True, rpm=-5.0))),
        (k.pack_cmd("estop"), P.encode(P.Reset(schema=1, seq=5))),
        (k.pack_cmd("advance"), P.encode(P.Advance(schema=1, seq=6, dt_s=-1.0))),
    ]
    for key, payload in frames:
        ack = P.decode_ack(client.send_raw(key, payload))
        assert not ack.ok and ack.error, payload
    after = client.state()
    assert after.state == before.state == "ok"
    assert after.spool_pos_mm == before.spool_pos_mm and after.sim_time_s == before.sim_time_s
    assert client.send("heartbeat").ok  # still serving


def test_estop_latches_until_reset(client: PackClient) -> None:
    assert client.send("estop", reason="test").state == "estop"
    ack = client.setpoint(_sp(), L)
    assert not ack.ok and "estop" in ack.error
    client.send("heartbeat")
    assert client.advance(0.5).state == "estop"
    ack = client.send("reset")
    assert ack.ok and ack.state == "hold"
    assert client.setpoint(_sp(), L).state == "ok"


def test_snapped_cable_faults_motion_stops_and_reset_is_refused(client: PackClient) -> None:
    client.setpoint(_sp(1, 20.0), L)
    client.advance(0.1)
    assert client.send("fault", kind="snap_cable", index=9).ok
    tel = client.advance(0.5).telemetry
    assert tel is not None and tel.state == "fault" and tel.tension_n[9] == 0.0
    assert any("cable 9" in f for f in tel.faults)
    assert tel.spool_pos_mm[1] < 15.0  # stopped short of 20 mm
    ack = client.send("reset")
    assert not ack.ok and "snapped" in ack.error


def test_capture_without_world_gets_an_error_reply(client: PackClient) -> None:
    replies = list(client.session.get(client.keys.camera("left"), timeout=5.0))
    assert len(replies) == 1 and replies[0].err is not None
    ack = P.decode_ack(replies[0].err.payload.to_bytes())
    assert "without --world" in ack.error


def test_lockstep_is_deterministic_across_processes(router_port: int) -> None:
    def run(c: PackClient) -> list[tuple[float, list[float], list[float]]]:
        out = []
        for i in range(25):
            c.setpoint(_sp(20, 0.2 * i), 700.0 + 0.5 * i)
            t = c.advance(0.02).telemetry
            assert t is not None
            out.append((t.sim_time_s, t.spool_pos_mm, t.tension_n))
        return out

    args = ["--feed-mm", "700"]
    with (
        start_pack(router_port, "det1", extra_args=args),
        start_pack(router_port, "det2", extra_args=args),
        PackClient(router_port, "det1") as c1,
        PackClient(router_port, "det2") as c2,
    ):
        assert run(c1) == run(c2)


def test_watchdog_holds_in_realtime_and_sigterm_stops_within_1s(router_port: int) -> None:
    with start_pack(router_port, "rt1", clock="realtime", extra_args=FULL) as pack, PackClient(router_port, "rt1") as c:
        ack = c.setpoint(_sp(1, 150.0), L)
        assert ack.state == "ok"
        tel = c.state()
        end = time.monotonic() + 5.0
        while tel.state != "hold" and time.monotonic() < end:
            time.sleep(0.02)
            tel = c.state()
        # held once 200 ms of the pack's time passed without a command, not before
        assert tel.state == "hold" and not tel.watchdog_ok
        assert tel.sim_time_s - ack.sim_time_s >= 0.2
        time.sleep(0.3)  # the controlled stop takes 0.1 s at 400 mm/s^2
        held = c.state().spool_pos_mm[1]
        assert 0.0 < held < 30.0  # stopped well short of 150 mm
        time.sleep(0.2)
        assert c.state().spool_pos_mm[1] == pytest.approx(held, abs=1e-3)
        assert c.send("advance", dt_s=0.02).error.startswith("advance is for the lockstep clock")
        t0 = time.monotonic()
        pack.proc.send_signal(signal.SIGTERM)
        code = pack.proc.wait(timeout=5)
        took = time.monotonic() - t0
        assert code == 0, pack.log()
        assert took < 1.0, (
            f"SIGTERM to exit took {took * 1000:.0f} ms: the bound is 1 s (the pack's stop is a few ms; the rest is margin for a loaded machine)"
        )


def test_no_fault_key_without_the_flag_and_liveliness_gone_within_100ms_of_sigkill(router_port: int) -> None:
    with start_pack(router_port, "kill1") as pack, PackClient(router_port, "kill1") as c:
        assert list(c.session.get(c.keys.fault, payload=b"{}", timeout=1.0)) == []
        with start_pack(router_port, "kill1f", fault_injection=True), PackClient(router_port, "kill1f") as cf:
            assert cf.send("fault", kind="clear").ok, "with the flag, the same query is served"
        assert c.send("heartbeat").ok
        sub = c.session.liveliness().declare_subscriber(c.keys.alive_pack, zenoh.handlers.FifoChannel(16), history=True)
        try:
            s = sub.handler.recv()
            assert s.kind == zenoh.SampleKind.PUT
            t0 = time.monotonic()
            pack.proc.kill()
            gone = None
            while time.monotonic() - t0 < 3.0:
                s = sub.handler.try_recv()
                if s is not None and s.kind == zenoh.SampleKind.DELETE:
                    gone = time.monotonic() - t0
                    break
                time.sleep(0.001)
            assert gone is not None, "the pack's liveliness token was not withdrawn within 3 s of its SIGKILL"
            assert gone < 0.1, (
                f"withdrawn {gone * 1000:.0f} ms after the SIGKILL: the bound is 100 ms (the router sees the socket close at once; typically a few ms)"
            )
        finally:
            sub.undeclare()


def test_a_pack_that_cannot_start_reports_why(router_port: int) -> None:
    with pytest.raises(ProcessError, match="clock"), start_pack(router_port, "bad", clock="sideways", timeout_s=10):
        pass


def test_with_a_world_the_pack_serves_cameras_and_reports_contacts(router_port: int) -> None:
    world = Path(__file__).resolve().parents[1] / "missions" / "worlds" / "trent_ipc_mockup.yaml"
    with start_pack(router_port, "w1", world=world, extra_args=["--feed-mm", "600"]), PackClient(router_port, "w1") as c:
        sub = c.subscribe("truth")
        time.sleep(0.2)
        assert c.advance(0.1).ok
        frame = P.decode_camera_frame(c.send_raw(c.keys.camera("left"), P.encode(P.CameraRequest(schema=1, seq=1)), timeout_s=60.0))
        arm = Arm.default()
        assert (frame.camera, frame.width, frame.height) == ("left", arm.end_effector.cameras.width_px, arm.end_effector.cameras.height_px)
        assert frame.sim_time_s == pytest.approx(0.1)
        truths = []
        while (s := sub.handler.try_recv()) is not None:
            truths.append(P.decode_truth(s.payload.to_bytes()))
        sub.undeclare()
        # the straight arm pushed 600 mm out runs into the mock-up: the truth says where
        assert truths and any(t.contacts for t in truths)
