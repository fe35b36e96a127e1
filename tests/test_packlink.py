"""PackLink against a real router and simulated pack subprocess (tests.support.packproc)."""

from __future__ import annotations

import contextlib
import os
import signal
import threading
import time

import pytest

from executive.packlink import LinkError, PackLink
from executive.safety import SafetyLimits, SafetyMonitor
from skills.pack.link import SetpointRefused
from tests.support.packproc import rest_spools, start_pack, start_router
from tests.support.ports import free_port


@pytest.fixture(scope="module")
def lockstep_pack():  # type: ignore[no-untyped-def]
    """One router and lockstep pack (with fault injection) shared by this module's tests; yields the port."""
    port = free_port()
    with start_router(port), start_pack(port, "r1", fault_injection=True):
        yield port


def _caught_up(link: PackLink, timeout_s: float = 5.0) -> bool:
    """Wait until the frames of the last lockstep advance have arrived (they are published just
    after its reply): the newest frame is within one 2 ms period of the pack's time (no frame yet:
    not caught up)."""
    end = time.monotonic() + timeout_s
    while (lag := link.telemetry_lag(lockstep=True)) is None or lag > 2.5e-3:
        if time.monotonic() > end:
            return False
        time.sleep(0.002)
    return True


def test_commands_telemetry_and_lockstep_time(lockstep_pack: int) -> None:
    port = lockstep_pack
    link = PackLink(f"tcp/127.0.0.1:{port}", "r1")
    try:
        assert link.wait_alive(5.0) and link.alive()
        ack = link.state()
        assert ack.ok and ack.telemetry is not None and link.latest() is not None
        t0 = link.pack_time_s()
        assert link.heartbeat().ok
        assert link.setpoint(rest_spools(1.0), 1.0).ok
        for _ in range(10):
            link.advance(0.02)
        assert link.pack_time_s() == pytest.approx(t0 + 0.2, abs=1e-6)
        deadline = time.monotonic() + 5.0
        while (link.telemetry_lag(lockstep=True) > 2.5e-3) and time.monotonic() < deadline:
            time.sleep(0.01)  # the last advance's frames are published just after its reply
        assert link.latest().sim_time_s == pytest.approx(t0 + 0.2, abs=2.5e-3)
        assert link.health.frames >= 50 and link.health.seq_gaps == 0 and link.health.bad_frames == 0
        assert link.telemetry_lag(lockstep=True) <= 2.5e-3, "every advance's frames arrive (500 Hz: one per 2 ms)"
        with pytest.raises(LinkError, match="refused"):
            link.spindle(True, 1e9)  # beyond the spindle's range
    finally:
        link.close()


def test_refuses_to_send_without_a_pack_and_sees_it_die() -> None:
    port = free_port()
    with start_router(port):
        link = PackLink(f"tcp/127.0.0.1:{port}", "r9")
        try:
            assert not link.alive()
            with pytest.raises(LinkError, match="no pack is listening"):
                link.setpoint(rest_spools(0.0), 0.0)
            assert link.commands_sent == 0, "nothing went out"
            with start_pack(port, "r9") as pack:
                assert link.wait_alive(5.0)
                link.hold()
                os.kill(pack.proc.pid, signal.SIGKILL)
                t = time.monotonic()
                while link.alive() and time.monotonic() - t < 2.0:
                    time.sleep(0.002)
                took = time.monotonic() - t
                assert not link.alive(), "liveliness lost when the pack dies"
                assert took < 0.5, (
                    f"the link saw the pack die {took * 1000:.0f} ms after its SIGKILL: the bound is 500 ms (typically a few ms)"
                )
                with pytest.raises(LinkError, match="no pack is listening"):
                    link.hold()
        finally:
            link.close()


@pytest.mark.parametrize("kind", ["freeze_telemetry", "drop_telemetry"])
def test_stale_telemetry_while_link_up_is_detected(lockstep_pack: int, kind: str) -> None:
    port = lockstep_pack
    link = PackLink(f"tcp/127.0.0.1:{port}", "r1")
    safety = SafetyMonitor(SafetyLimits(stale_after_s=0.2), lockstep=True)
    try:
        assert link.wait_alive(5.0)
        link.state()
        link.heartbeat()
        for _ in range(5):
            link.advance(0.02)
        assert _caught_up(link), "the advances' frames arrive"
        assert safety.check(link) is None
        link.inject_fault(kind, duration_s=10.0)
        reason = None
        steps = 0
        while reason is None and steps < 50:
            link.advance(0.02)
            link.heartbeat()
            steps += 1
            time.sleep(0.002)
            reason = safety.check(link)
        assert reason is not None and reason.startswith("telemetry stale"), reason
        assert steps * 0.02 <= 0.2 + 0.04, f"detected after {steps * 20} ms of sim time"
        assert link.alive(), "the link itself stayed up"
        link.inject_fault("clear")
        link.advance(0.02)
        assert _caught_up(link), "fresh frames again once the fault is cleared"
        assert safety.check(link) is None
    finally:
        link.close()


def test_frozen_telemetry_detected_in_realtime_on_the_packs_clock() -> None:
    port = free_port()
    with start_router(port), start_pack(port, "r1", clock="realtime", fault_injection=True):
        link = PackLink(f"tcp/127.0.0.1:{port}", "r1")
        safety = SafetyMonitor(SafetyLimits(stale_after_s=0.2), lockstep=False, factor=1.0)
        try:
            assert link.wait_alive(5.0)
            link.heartbeat()
            time.sleep(0.2)
            assert safety.check(link) is None
            link.inject_fault("freeze_telemetry", duration_s=10.0)
            t0 = link.pack_time_s()
            reason = None
            deadline = time.monotonic() + 5.0
            while reason is None and time.monotonic() < deadline and link.pack_time_s() - t0 < 2.0:
                link.heartbeat()  # the pack keeps answering: only its telemetry is frozen
                time.sleep(0.02)
                reason = safety.check(link)
            assert reason is not None and reason.startswith("telemetry stale"), reason
            assert link.pack_time_s() - t0 <= 0.2 + 0.1, "caught within 200 ms of the pack's clock (+ one heartbeat)"
        finally:
            link.close()


def test_batched_setpoint_rides_on_the_advance_one_round_trip_per_tick(lockstep_pack: int) -> None:
    port = lockstep_pack
    link = PackLink(f"tcp/127.0.0.1:{port}", "r1")
    journal: list[tuple[str, dict, bool | None, str]] = []
    link.on_command = lambda name, fields, ack, error: journal.append((name, fields, None if ack is None else ack.ok, error))
    try:
        assert link.wait_alive(5.0)
        link.state()
        feed0 = link.latest().drum_feed_mm
        link.batch_setpoints = True
        sent0 = link.commands_sent
        ack = link.setpoint(rest_spools(feed0 + 0.5), feed0 + 0.5)
        assert ack.ok and link.commands_sent == sent0, "held for the advance: nothing sent yet"
        t0 = link.pack_time_s()
        for _ in range(25):
            link.advance(0.04)
            link.setpoint(rest_spools(feed0 + 0.5), feed0 + 0.5)
        link.advance(0.04)
        assert link.commands_sent == sent0 + 26, "one query per tick: setpoint and heartbeat ride on the advance"
        t = link.latest()
        assert t.state == "ok" and t.watchdog_ok, t
        assert t.drum_feed_mm == pytest.approx(feed0 + 0.5, abs=0.01), "the carried setpoint was applied"
        assert link.pack_time_s() == pytest.approx(t0 + 26 * 0.04, abs=1e-6)
        sps = [j for j in journal if j[0] == "setpoint"]
        assert len(sps) == 26 and all(ok for _n, _f, ok, _e in sps), "every carried setpoint journaled with its ack"
        assert link.maybe_heartbeat(0.1) is None, "the advances fed the watchdog: no heartbeat due"
    finally:
        link.close()


def test_batched_setpoint_refused_refuses_the_advance_and_comes_back_to_the_skill(lockstep_pack: int) -> None:
    port = lockstep_pack
    link = PackLink(f"tcp/127.0.0.1:{port}", "r1")
    try:
        assert link.wait_alive(5.0)
        link.state()
        link.batch_setpoints = True
        t0 = link.pack_time_s()
        link.setpoint([250.0] + rest_spools(1.0)[1:], 1.0)  # beyond the spool stroke
        with pytest.raises(SetpointRefused, match="stroke"):
            link.advance(0.04)
        assert link.pack_time_s() == t0, "a refused setpoint refuses its advance: no time passed"
        with pytest.raises(LinkError, match=r"pack refused setpoint: spools_mm\[0\] = 250"):
            link.setpoint(rest_spools(1.0), 1.0)  # the skill hears of the refusal on its next setpoint
        assert link.setpoint_refusal is None
        link.setpoint(rest_spools(1.0), 1.0)
        assert link.advance(0.04).ok and link.pack_time_s() == pytest.approx(t0 + 0.04, abs=1e-9)
    finally:
        link.close()


def test_batched_setpoint_goes_out_before_a_later_command(lockstep_pack: int) -> None:
    port = lockstep_pack
    link = PackLink(f"tcp/127.0.0.1:{port}", "r1")
    seen: list[str] = []
    link.on_command = lambda name, fields, ack, error: seen.append(name)
    try:
        assert link.wait_alive(5.0)
        link.state()
        link.batch_setpoints = True
        link.setpoint(rest_spools(1.0), 1.0)
        link.hold()  # the held setpoint must not land after the hold
        assert seen[-2:] == ["setpoint", "hold"]
        link.advance(0.04)
        assert link.latest().state == "hold", "the hold came last: the pack holds"
    finally:
        link.close()


def test_a_command_in_flight_ends_at_once_when_the_pack_dies() -> None:
    port = free_port()
    with start_router(port), start_pack(port, "r7") as pack:
        link = PackLink(f"tcp/127.0.0.1:{port}", "r7", command_timeout_s=5.0)
        try:
            assert link.wait_alive(10.0)
            link.state()
            os.kill(pack.proc.pid, signal.SIGSTOP)  # the query will wait: nobody serves it
            out: dict[str, object] = {}

            def send() -> None:
                t = time.monotonic()
                try:
                    link.setpoint(rest_spools(1.0), 1.0)
                    out["error"] = None
                except LinkError as exc:
                    out["error"] = str(exc)
                out["wall_s"] = time.monotonic() - t

            th = threading.Thread(target=send, daemon=True)
            th.start()
            time.sleep(0.3)
            assert th.is_alive(), "the setpoint waits for the frozen pack"
            t_kill = time.monotonic()
            os.kill(pack.proc.pid, signal.SIGKILL)
            th.join(timeout=6.0)
            assert not th.is_alive()
            took = time.monotonic() - t_kill
            print(f"\nsetpoint in flight, pack SIGKILL -> LinkError after {took * 1000:.0f} ms (timeout 5000 ms)")
            assert out["error"] and "pack lost" in str(out["error"]), out
            assert took < 1.0, f"the wait ended {took:.2f} s after the kill (the timeout is 5 s)"
        finally:
            link.close()


def test_estop_reason_in_telemetry_and_the_safety_reason(lockstep_pack: int) -> None:
    port = lockstep_pack
    link = PackLink(f"tcp/127.0.0.1:{port}", "r1")
    safety = SafetyMonitor(SafetyLimits(), lockstep=True)
    try:
        assert link.wait_alive(5.0)
        t = link.state().telemetry
        assert t is not None and t.estop_reason == ""
        link.estop("operator: smoke\nfrom the nacelle")
        t = link.state().telemetry
        assert t is not None and t.state == "estop"
        assert t.estop_reason == "operator: smoke from the nacelle", "one line, as sent"
        link.advance(0.04)
        assert _caught_up(link), "the advance's frames arrive"
        assert link.latest().estop_reason == "operator: smoke from the nacelle"
        reason = safety.check(link)
        assert reason is not None and reason.startswith("e-stop: operator: smoke"), reason
        link.estop("a second press")  # the first reason stands while latched
        assert link.state().telemetry.estop_reason == "operator: smoke from the nacelle"
        assert link.reset().ok
        t = link.state().telemetry
        assert t.state == "hold" and t.estop_reason == "", "reset clears it"
    finally:
        link.close()


def _hold_the_interpreter(seconds: float) -> float:
    """Tree work at its worst: C calls that never release the interpreter lock, for ``seconds``
    of wall time; returns the wall time it took."""
    t0 = time.monotonic()
    while time.monotonic() - t0 < seconds:
        sum(range(2_000_000))  # one C call, the lock held throughout (tens of ms)
    return time.monotonic() - t0


def _tick_heartbeat(link: PackLink) -> None:
    """What the tick loop does every iteration: renew the heartbeats; a late heartbeat's failure
    is a warning (executive/runner.py journals it), not the end of the run."""
    with contextlib.suppress(LinkError):
        link.maybe_heartbeat(0.1)


def test_heartbeats_do_not_wait_for_the_tick_thread_and_stop_when_its_loop_hangs(monkeypatch: pytest.MonkeyPatch) -> None:
    import executive.packlink as PL

    monkeypatch.setattr(PL, "LOOP_LEASE_S", 4.0)  # a lease longer than the stall below, on any load
    port = free_port()
    with start_router(port), start_pack(port, "hb", clock="realtime"):
        link = PackLink(f"tcp/127.0.0.1:{port}", "hb")
        try:
            assert link.wait_alive(10.0)
            spools = [float(x) for x in link.state().telemetry.spool_pos_mm]  # where it rests
            end = time.monotonic() + 60.0
            while not link.heartbeats_by_process:
                assert time.monotonic() < end, "the heartbeat process never took over"
                _tick_heartbeat(link)
                time.sleep(0.02)
            _tick_heartbeat(link)
            assert link.setpoint(spools, link.latest().drum_feed_mm).ok  # the arm "moves": a trip would latch
            stalled = _hold_the_interpreter(1.0)  # five watchdog periods with this process stalled
            _tick_heartbeat(link)
            assert stalled >= 1.0
            ack = link.setpoint(spools, link.latest().drum_feed_mm)
            assert ack.ok, f"the pack's watchdog held the arm while the tick thread stalled {stalled:.2f} s: {ack.error}"
            assert link.watchdog_trip is None
            # a tick loop that hangs (no call for longer than the lease) stops the heartbeats: the pack holds
            time.sleep(PL.LOOP_LEASE_S + 1.0)
            deadline = time.monotonic() + 5.0
            while link.watchdog_trip is None and time.monotonic() < deadline:
                time.sleep(0.05)
            assert link.watchdog_trip is not None, "the heartbeats went on without the tick loop"
            assert link.latest().state == "hold" and not link.latest().watchdog_ok
        finally:
            link.close()
