"""PackLink against a real router and simulated pack subprocess (tests.packproc)."""

from __future__ import annotations

import os
import signal
import time

import pytest

from executive.packlink import LinkError, PackLink
from executive.safety import SafetyLimits, SafetyMonitor
from tests.conftest import free_port
from tests.packproc import start_pack, start_router


@pytest.fixture(scope="module")
def lockstep_pack():  # type: ignore[no-untyped-def]
    """One router and lockstep pack (with fault injection) shared by this module's tests; yields the port."""
    port = free_port()
    with start_router(port), start_pack(port, "r1", fault_injection=True):
        yield port


def test_commands_telemetry_and_lockstep_time(lockstep_pack: int) -> None:
    port = lockstep_pack
    link = PackLink(f"tcp/127.0.0.1:{port}", "r1")
    try:
        assert link.wait_alive(5.0) and link.alive()
        ack = link.state()
        assert ack.ok and ack.telemetry is not None and link.latest() is not None
        t0 = link.pack_time_s()
        assert link.heartbeat().ok
        assert link.setpoint([0.0] * 24, 1.0).ok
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
                link.setpoint([0.0] * 24, 0.0)
            assert link.commands_sent == 0, "nothing went out"
            with start_pack(port, "r9") as pack:
                assert link.wait_alive(5.0)
                link.hold()
                os.kill(pack.proc.pid, signal.SIGKILL)
                t = time.monotonic()
                while link.alive() and time.monotonic() - t < 2.0:
                    time.sleep(0.002)
                assert not link.alive(), "liveliness lost when the pack dies"
                assert time.monotonic() - t < 0.5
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
        time.sleep(0.05)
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
        time.sleep(0.05)
        assert safety.check(link) is None, "fresh frames again once the fault is cleared"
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
