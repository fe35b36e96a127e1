"""A telemetry burst at 5x the normal rate does not delay the safety layer's reaction beyond one tick.

A lockstep pack publishing 2500 frames per second of simulated time (the normal rate is 500):
each 20 ms tick's ``advance`` sends a burst of 50 frames at once instead of 10. It runs under an
executive in this process (so the test can see when the fault's first frame reached the link); a
cable is over-tensioned from another session while a skill that sends nothing runs (so the safety
layer, not a refused setpoint, is what notices). The run must stop at most one tick after the tick
during which that frame arrived, and at most two after the tick during which the fault was
injected (the next advance publishes it; the check before the following tick sees it). Lockstep
keeps the burst exact on a loaded machine, where a realtime pack cannot hold 2500 Hz.
"""

from __future__ import annotations

import threading
import time
from pathlib import Path

import pytest

from executive import tree as T
from executive.clock import MissionClock
from executive.journal import Journal
from executive.mission import load_mission
from executive.packlink import PackLink
from executive.runner import Executive
from executive.safety import SafetyLimits, SafetyMonitor
from tests.support.missions import write_mission
from tests.support.packproc import PackClient, start_pack, start_router
from tests.support.ports import free_port

pytestmark = pytest.mark.timeout(180)

NORMAL_HZ = 500.0


class SpyLink(PackLink):
    """A PackLink that notes the executive's tick when the first fault frame arrives."""

    ex: Executive | None = None
    fault_tick: int | None = None
    fault_wall: float | None = None
    frames_after = 0

    def _on_telemetry(self, sample) -> None:  # noqa: ANN001 - a zenoh.Sample
        super()._on_telemetry(sample)
        t = self._latest_pub
        if t is not None and t.state == "fault" and self.fault_tick is None and self.ex is not None:
            self.fault_tick, self.fault_wall = self.ex.tick_count, time.monotonic()
        self.frames_after += 1


@pytest.mark.usefixtures("test_registry")
def test_telemetry_at_5x_rate_the_safety_layer_reacts_within_one_tick(tmp_path: Path) -> None:
    port = free_port()
    m = load_mission(write_mission(tmp_path, "sequence: {children: [{t_forever: {}}]}"), load_models=False)
    rate = 5 * NORMAL_HZ
    with (
        start_router(port),
        start_pack(port, "burst", clock="lockstep", fault_injection=True, extra_args=["--telemetry-hz", f"{rate:g}"]),
        PackClient(port, "burst") as c,
    ):
        link = SpyLink(f"tcp/127.0.0.1:{port}", "burst")
        try:
            assert link.wait_alive(10)
            link.state()
            journal = Journal(tmp_path / "burst.jsonl")
            ex = Executive(
                T.build_tree(m.root),
                link,
                MissionClock("lockstep", 50, source=link.pack_time_s),
                safety=SafetyMonitor(SafetyLimits(120.0), lockstep=True),
                journal=journal,
            )
            link.ex = ex
            result: dict[str, object] = {}
            th = threading.Thread(target=lambda: result.setdefault("r", ex.run(max_wall_s=60)), daemon=True)
            th.start()
            try:
                t0 = time.monotonic()
                while ex.tick_count < 25 and time.monotonic() - t0 < 30:
                    time.sleep(0.01)
                frames0, ticks0 = link.health.frames, ex.tick_count
                time.sleep(0.5)
                frames_per_tick = (link.health.frames - frames0) / max(ex.tick_count - ticks0, 1)
                inject_tick = ex.tick_count
                c.send("fault", kind="over_tension", index=11, value=500.0, duration_s=5.0)
                th.join(30)
            finally:
                if th.is_alive():
                    ex.post("abort")
                    th.join(10)
                journal.close()
            r = result["r"]
        finally:
            link.close()
    assert r.outcome == "halted" and "cable 11" in r.reason, r.reason
    assert link.fault_tick is not None, "no fault frame reached the link"
    # a frame that arrives during tick k is seen by the safety check before tick k+1
    assert r.ticks - link.fault_tick <= 1, f"stopped {r.ticks - link.fault_tick} ticks after the fault frame arrived"
    assert r.ticks - inject_tick <= 2, f"stopped {r.ticks - inject_tick} ticks after the fault was injected"
    assert frames_per_tick > 0.8 * 5 * NORMAL_HZ * 0.02, f"only {frames_per_tick:.0f} frames per tick"
    print(
        f"\nburst: {frames_per_tick:.0f} frames per 20 ms tick; stop {r.ticks - link.fault_tick} tick(s) after the fault frame's tick, "
        f"{r.ticks - inject_tick} after the injection's"
    )
