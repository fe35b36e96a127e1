"""hw_sim.node in a thread of the test process: peer mode, cameras through an environment, the xN clock.

The node listens as a Zenoh peer on a free loopback port and the test connects to it
directly (the two-node set-up without a router). The environment is a small fake that
records what the pack asks of it (the world engineer's ``SimEnvironment`` has the same
methods); every node is stopped and its thread joined in ``finally``.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

import numpy as np
import pytest
import zenoh

from hw_sim.node import PackNode, parse_clock
from hw_sim.sim import PackSim
from skills.models.arm import Arm
from skills.pack import netconfig as nc
from skills.pack import protocol as P
from skills.world.clearance import ClearanceResult, Contact
from tests.support.packproc import wait_alive
from tests.support.ports import free_port


class FakeEnv:
    """Records steps; renders a frame whose pixels encode the TCP x position."""

    def __init__(self) -> None:
        self.steps: list[tuple[float, float]] = []
        self.captures: list[str] = []

    def capture(self, camera: str, tcp_pose: np.ndarray, sim_time: float) -> P.CameraFrame:
        if camera not in ("left", "right"):
            raise ValueError(f"unknown camera {camera!r}")
        self.captures.append(camera)
        return P.CameraFrame(
            schema=P.SCHEMA,
            camera=camera,
            sim_time_s=sim_time,
            width=4,
            height=2,
            pixels=bytes([int(tcp_pose[0, 3]) % 256] * 8),
            pose=np.asarray(tcp_pose).reshape(-1).tolist(),
            fx=100.0,
            fy=100.0,
            cx=2.0,
            cy=1.0,
        )

    def step(self, tcp_pose: np.ndarray, spindle_rpm: float, dt_s: float) -> None:
        self.steps.append((spindle_rpm, dt_s))

    def clearance(self, backbone_mm: np.ndarray) -> ClearanceResult:
        contacts = (Contact(11, "row1/03", 0.25, np.zeros(3)),) if any(rpm > 0 for rpm, _dt in self.steps) else ()
        n = 12
        return ClearanceResult(np.full(n, np.inf), ("",) * n, contacts, np.full(len(backbone_mm), np.nan))


@contextmanager
def node_thread(clock: str = "lockstep", env: Any = None) -> Iterator[tuple[zenoh.Session, P.Keys, PackSim]]:
    arm = Arm.default()
    port = free_port()
    ep = nc.loopback_endpoint(port)
    sim = PackSim(arm, lockstep=parse_clock(clock).lockstep, feed0_mm=arm.total_length_mm, env=env, watchdog_s=0.0)
    node = PackNode(sim, "n1", nc.zenoh_config(nc.peer_config(listen_endpoints=[ep])), parse_clock(clock))
    th = threading.Thread(target=node.run, daemon=True)
    th.start()
    try:
        assert node.ready.wait(10.0), "node did not start"
        session = zenoh.open(nc.zenoh_config(nc.peer_config(connect_endpoints=[ep])))
        try:
            assert wait_alive(session, "n1", 5.0)
            yield session, node.keys, sim
        finally:
            session.close()
    finally:
        node.stop()
        th.join(timeout=5.0)
        assert not th.is_alive(), "node thread did not stop"


def _ack(session: zenoh.Session, key: str, msg: Any) -> P.Ack:
    r = list(session.get(key, payload=P.encode(msg), timeout=5.0))
    assert r and r[0].ok is not None
    return P.decode_ack(r[0].ok.payload.to_bytes())


def test_capture_and_material_removal_through_the_environment() -> None:
    env = FakeEnv()
    with node_thread(env=env) as (s, k, sim):
        r = list(s.get(k.camera("left"), payload=P.encode(P.CameraRequest(schema=1, seq=1)), timeout=5.0))
        assert r and r[0].ok is not None
        f = P.decode_camera_frame(r[0].ok.payload.to_bytes())
        assert f.camera == "left" and f.width * f.height == len(f.pixels)
        assert f.pose == pytest.approx(sim.shape.tcp_pose.reshape(-1).tolist())
        bad = list(s.get(k.camera("middle"), timeout=5.0))
        assert bad and bad[0].err is not None and "unknown camera" in P.decode_ack(bad[0].err.payload.to_bytes()).error
        # the spindle on: every advance removes material over its interval, and contacts reach the truth
        assert _ack(s, k.pack_cmd("spindle"), P.Spindle(schema=1, seq=2, on=True, rpm=8000.0)).ok
        sub = s.declare_subscriber(k.truth, zenoh.handlers.FifoChannel(100))
        time.sleep(0.1)
        assert _ack(s, k.pack_cmd("advance"), P.Advance(schema=1, seq=3, dt_s=0.1)).ok
        cutting = env.steps[-5:]  # one step per shape, i.e. per 20 ms of the advance
        assert len(cutting) == 5 and all(rpm > 0 for rpm, _dt in cutting)
        assert sum(dt for _rpm, dt in cutting) == pytest.approx(0.1, abs=1e-9)
        truth = P.decode_truth(sub.handler.recv().payload.to_bytes())
        sub.undeclare()
        assert truth.contacts == ["section 11: row1/03 (0.25 mm)"]


def test_no_world_means_capture_errors() -> None:
    with node_thread() as (s, k, _sim):
        r = list(s.get(k.camera("left"), timeout=5.0))
        assert r and r[0].err is not None
        assert "without --world" in P.decode_ack(r[0].err.payload.to_bytes()).error


def test_accelerated_clock_runs_faster_than_the_wall() -> None:
    with node_thread(clock="x10") as (s, k, _sim):
        a0 = _ack(s, k.pack_cmd("state"), P.StateQuery(schema=1, seq=1))
        t0 = time.monotonic()
        time.sleep(0.5)
        a1 = _ack(s, k.pack_cmd("state"), P.StateQuery(schema=1, seq=2))
        wall = time.monotonic() - t0
        ratio = (a1.sim_time_s - a0.sim_time_s) / wall
        assert 5.0 < ratio <= 10.5, (
            f"x10 ran {ratio:.2f} times the wall: wanted 10 (down to 5 on a loaded machine, up to 10.5 for the clock reads)"
        )
        assert not _ack(s, k.pack_cmd("advance"), P.Advance(schema=1, seq=3, dt_s=0.02)).ok


@pytest.mark.parametrize("text", ["lockstep", "realtime", "x10", "x0.5"])
def test_clock_names_parse(text: str) -> None:
    c = parse_clock(text)
    assert c.lockstep == (text == "lockstep") and str(c) in (text, "realtime")


@pytest.mark.parametrize("text", ["", "x", "x-1", "fast", "x1e9"])
def test_bad_clock_names_are_refused(text: str) -> None:
    with pytest.raises(ValueError, match="invalid clock"):
        parse_clock(text)
