"""The simulated turning tool (hw_sim.turning_tool), its protocol (skills.pack.turning) and the world
turned with it (skills.world.rotor, SimEnvironment.set_rotor): turns at a set speed, faults
stall and slip, refusals, and the cameras and clearance following the blades."""

from __future__ import annotations

import math

import msgspec
import numpy as np
import pytest

from hw_sim.environment import SimEnvironment
from hw_sim.turning_tool import STALL_DETECT_S, TurningToolSim
from skills.pack import turning as T
from skills.pack.protocol import SCHEMA, ProtocolError
from skills.world.measure import measure_defect
from skills.world.rotor import angle_for_blade, blade_at_station, stage_envelope, turned
from tests.support.recordings import tcp_at_notch

enc = msgspec.json.Encoder().encode


def _send(tool: TurningToolSim, name: str, **fields: object) -> T.TurnAck:
    return T.decode_turn_ack(tool.handle(name, enc({"type": name if name != "fault" else "fault", "schema": SCHEMA, "seq": 1, **fields})))


def _run(tool: TurningToolSim, seconds: float, dt: float = 0.04) -> None:
    for _ in range(int(round(seconds / dt))):
        tool.step(dt)


def test_turn_to_moves_at_the_set_speed_and_settles_exactly() -> None:
    tool = TurningToolSim("ipc_r1")
    ack = _send(tool, "turn_to", angle_rad=math.radians(20.0), speed_rad_s=math.radians(10.0))
    assert ack.ok and ack.state == "moving"
    _run(tool, 1.0)
    assert tool.angle_rad == pytest.approx(math.radians(10.0), abs=1e-9)  # 10 deg/s for 1 s
    assert tool.telemetry().speed_rad_s == pytest.approx(math.radians(10.0))
    _run(tool, 1.2)
    tel = tool.telemetry()
    assert tel.state == "idle" and tel.angle_rad == math.radians(20.0) and tel.speed_rad_s == 0.0
    assert _send(tool, "turn_by", delta_rad=-math.radians(5.0), speed_rad_s=1.0).ok
    _run(tool, 0.2)
    assert tool.angle_rad == pytest.approx(math.radians(15.0)) and tool.state == "idle"


def test_stall_latches_a_fault_with_the_reason_until_cleared_and_stopped() -> None:
    tool = TurningToolSim("ipc_r1", fault_injection=True)
    assert _send(tool, "fault", kind="stall").ok
    _send(tool, "turn_to", angle_rad=1.0, speed_rad_s=0.5)
    _run(tool, STALL_DETECT_S + 0.08)
    tel = tool.telemetry()
    assert tel.state == "fault" and "rotor stalled at 0.00 deg" in tel.fault and tool.angle_rad == 0.0
    refused = _send(tool, "turn_to", angle_rad=1.0, speed_rad_s=0.5)
    assert not refused.ok and "in fault (rotor stalled" in refused.error
    assert not _send(tool, "stop").ok  # the rotor is still stalled
    _send(tool, "fault", kind="clear")
    assert _send(tool, "stop").ok and tool.state == "idle" and tool.fault == ""


def test_slip_moves_the_rotor_less_than_the_encoder_says() -> None:
    tool = TurningToolSim("ipc_r1", fault_injection=True)
    _send(tool, "fault", kind="slip", value=math.radians(0.5))
    _send(tool, "turn_to", angle_rad=math.radians(10.0), speed_rad_s=1.0)
    _run(tool, 0.4)
    assert tool.angle_rad == pytest.approx(math.radians(10.0))  # the encoder
    assert tool.rotor_rad == pytest.approx(math.radians(9.5))  # the blades


@pytest.mark.parametrize(
    ("payload", "why", "key"),
    [
        (b'{"type":"turn_to","schema":1,"seq":1,"angle_rad":1.0,"speed_rad_s":0.0}', "must be > 0", "turn_to"),
        (b'{"type":"turn_to","schema":1,"seq":1,"angle_rad":1e999,"speed_rad_s":1.0}', "Number out of range", "turn_to"),
        (b'{"type":"turn_to","schema":7,"seq":1,"angle_rad":1.0,"speed_rad_s":1.0}', "schema version 7", "turn_to"),
        (b'{"type":"fault","schema":1,"seq":1,"kind":"melt"}', "unknown fault kind 'melt'", "fault"),
        (b'{"type":"stop","schema":1,"seq":1}', "a 'stop' frame was sent to the 'turn_to' key", "turn_to"),
    ],
)
def test_bad_commands_are_refused_with_the_reason(payload: bytes, why: str, key: str) -> None:
    with pytest.raises(ProtocolError, match=why):
        T.decode_turn_command(payload, expected=key)
    ack = T.decode_turn_ack(TurningToolSim("ipc_r1", fault_injection=True).handle(key, payload))
    assert not ack.ok and why.split(":")[0] in ack.error


def test_refusals_over_the_tool_a_too_fast_turn_and_fault_injection_off() -> None:
    tool = TurningToolSim("ipc_r1")
    ack = _send(tool, "turn_to", angle_rad=1.0, speed_rad_s=10.0)
    assert not ack.ok and "above the drive's" in ack.error and tool.state == "idle"
    ack = _send(tool, "fault", kind="stall")
    assert not ack.ok and "fault injection is off" in ack.error


def test_blade_angles_count_from_the_datum(world) -> None:
    pitch = 2 * math.pi / 36
    assert angle_for_blade(world, "ipc_r1", 1) == pytest.approx(-pitch)
    for k in (0, 1, 17, 35):
        assert blade_at_station(world, "ipc_r1", angle_for_blade(world, "ipc_r1", k))[0] == k
        assert blade_at_station(world, "ipc_r1", angle_for_blade(world, "ipc_r1", k, datum_index=3), datum_index=3)[0] == k
    # turned: blade 05 stands where blade 00 stood, everything else stays
    w = turned(world, "ipc_r1", angle_for_blade(world, "ipc_r1", 5))
    assert np.allclose(w.edge_frame("ipc_r1/05", 0.6), world.edge_frame("ipc_r1/00", 0.6))
    assert w.row("igv") is world.row("igv")
    with pytest.raises(KeyError, match="vane row"):
        turned(world, "igv", 0.1)


def test_the_cameras_and_clearance_follow_the_turned_blades(world, arm) -> None:
    """After turning blade 01 to the arm the notch of blade 00 is gone from view (the scene's
    triangles turned, the same image as a scene meshed with the blades there); turning back
    brings it again; the clearance's nearest blade code follows."""
    env = SimEnvironment(world, arm)
    pose = tcp_at_notch(world, 15.0)

    def seen(blade: str) -> float:
        left, right = env.capture("left", pose, 1.0), env.capture("right", pose, 1.0)
        d = measure_defect(left, right, world=env.world, blade=blade)
        return d.depth_mm if d.found else 0.0

    assert seen("ipc_r1/00") == pytest.approx(0.8, abs=0.05)  # the scene built with the rotor at 0
    tip = world.to_base(world.edge_frame("ipc_r1/00", 0.6, base=False)[:3, 3][None, :] - np.array([[2.0, 0.0, 0.0]]))
    assert env._clearance.surface_name(int(env._clearance.distances(tip)[1][0])) == "ipc_r1/00"
    env.set_rotor("ipc_r1", angle_for_blade(world, "ipc_r1", 1))  # the scene's blade triangles turned
    assert seen("ipc_r1/01") == 0.0
    fresh = SimEnvironment(turned(world, "ipc_r1", angle_for_blade(world, "ipc_r1", 1)), arm)  # meshed where they now are
    a = env.capture("left", pose, 2.0).pixels
    b = fresh.capture("left", pose, 2.0).pixels
    assert np.abs(np.frombuffer(a, np.uint8).astype(int) - np.frombuffer(b, np.uint8).astype(int)).mean() < 0.5
    assert env._clearance.surface_name(int(env._clearance.distances(tip)[1][0])) == "ipc_r1/01"
    env.set_rotor("ipc_r1", 0.0)
    assert seen("ipc_r1/00") == pytest.approx(0.8, abs=0.05)


def test_the_envelope_is_the_stage_swept_volume_with_its_margin(world) -> None:
    env = stage_envelope(world, "ipc_r1", 5.0)
    row = world.row("ipc_r1")
    le = world.edge_frame("ipc_r1/00", 0.5, base=False)[:3, 3]
    assert env.inside(le[None, :])[0]
    assert env.depth_mm(le - np.array([4.0, 0.0, 0.0])) > 0.0  # 4 mm in front of the edge: inside the 5 mm margin
    assert env.depth_mm(le - np.array([6.0, 0.0, 0.0])) < 0.0
    assert env.depth_mm(le - np.array([6.0, 0.0, 0.0]), 1.5) > 0.0  # a 1.5 mm-radius body there reaches in
    assert env.x_max_mm > row.axial_position_mm + row.aerofoil.axial_extent_mm[1]
