"""The simulated turning tool over Zenoh (``onwing sim --world ... --turning-tool ipc_r1``) through
the executive's TurningLink: its own liveliness token beside the pack's, telemetry of the rotor
angle moving with the lockstep clock, a turn at the set speed, a stall reported as a fault, and a
lost tool (token gone, nothing sent) told apart from the pack, which stays."""

from __future__ import annotations

import math
import time

import pytest

from executive.turninglink import TURNING_LOST, TurningLink
from skills.pack.link import LinkError
from tests.support import REPO
from tests.support.packproc import PackClient, start_pack, start_router
from tests.support.ports import free_port

WORLD = REPO / "missions" / "worlds" / "trent_ipc_mockup.yaml"


def _until(pred, timeout_s: float = 10.0) -> bool:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if pred():
            return True
        time.sleep(0.02)
    return False


def test_the_turning_tool_over_zenoh() -> None:
    port = free_port()
    with (
        start_router(port),
        start_pack(port, "r1", world=WORLD, fault_injection=True, extra_args=["--turning-tool", "ipc_r1"]),
        PackClient(port, "r1") as c,
    ):
        tl = TurningLink(c.session, "r1")
        try:
            assert tl.wait_alive(10.0), "no turning-tool liveliness token"
            ack = tl.turn_to(math.radians(20.0), math.radians(10.0))
            assert ack.ok, ack.error
            for _ in range(25):  # 1 s of lockstep time: the rotor moves only as the pack's clock does
                c.advance(0.04)
            assert _until(lambda: tl.latest() is not None and tl.latest().sim_time_s >= 0.99)
            assert tl.latest().angle_rad == pytest.approx(math.radians(10.0), abs=1e-6) and tl.latest().state == "moving"
            for _ in range(30):
                c.advance(0.04)
            assert _until(lambda: tl.latest().state == "idle")
            assert tl.state().telemetry.angle_rad == pytest.approx(math.radians(20.0))
            # a stall: the tool faults with the reason
            assert tl.inject_fault("stall").ok
            tl.turn_by(0.1, 0.5)
            for _ in range(10):
                c.advance(0.04)
            assert _until(lambda: tl.latest().state == "fault")
            assert "rotor stalled at 20.00 deg" in tl.latest().fault
            # lost: the token goes, nothing more is sent; the pack stays
            tl.inject_fault("lost")
            assert _until(lambda: not tl.alive())
            with pytest.raises(LinkError, match=TURNING_LOST):
                tl.stop()
            assert c.send("heartbeat").ok
        finally:
            tl.close()
