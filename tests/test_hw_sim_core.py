"""hw_sim's motor loops and state machine, in process (no Zenoh): fast and exact."""

from __future__ import annotations

import math
from pathlib import Path

import msgspec
import numpy as np
import pytest

from hw_sim.motors import DRUM, Motors, Spindle
from hw_sim.sim import PackSim
from skills.models.arm import Arm
from skills.pack import protocol as P
from tests.support.robots import ten_section_robot


def _run(m: Motors, seconds: float, dt: float = 0.002) -> dict[str, float]:
    vmax = amax = 0.0
    v_prev = m.ref_vel.copy()
    ferr = 0.0
    for _ in range(round(seconds / dt)):
        m.step(dt)
        vmax = max(vmax, float(np.abs(m.ref_vel).max()))
        amax = max(amax, float((np.abs(m.ref_vel - v_prev) / dt).max()))
        ferr = max(ferr, float(np.abs(m.following_error()[:24]).max()))
        v_prev = m.ref_vel.copy()
    return {"vmax": vmax, "amax": amax, "ferr": ferr}


def test_spools_reach_their_targets_within_speed_and_acceleration_limits(arm: Arm) -> None:
    m = Motors(arm)
    tgt = np.linspace(-150.0, 150.0, 24)
    m.set_targets(tgt, 0.0)
    st = _run(m, 5.0)
    assert np.allclose(m.measured()[:24], tgt, atol=arm.spool.encoder_resolution_mm)
    assert m.at_rest()
    assert st["vmax"] <= arm.spool.max_speed_mm_s + 1e-9
    # acceleration limit, except the one arrival step (< one step of a * dt)
    assert st["amax"] <= 2 * arm.spool.max_accel_mm_s2 + 1e-6
    # the position loop lags the reference at speed, but within its following-error limit
    assert 0.05 < st["ferr"] < arm.spool.following_error_limit_mm
    assert m.faults() == []


def test_reference_does_not_overshoot(arm: Arm) -> None:
    m = Motors(arm)
    m.set_targets(np.full(24, 5.0), 0.0)
    peak = 0.0
    for _ in range(500):
        m.step(0.002)
        peak = max(peak, float(m.ref[:24].max()))
    assert peak - 5.0 < arm.spool.encoder_resolution_mm


def test_encoders_quantise(arm: Arm) -> None:
    m = Motors(arm)
    m.pos[:] = 0.0123456
    meas = m.measured()
    assert meas[0] == pytest.approx(0.012, abs=1e-12)
    assert meas[DRUM] == pytest.approx(0.0125, abs=1e-12)  # 0.5 um drum steps


def test_drum_feeds_at_its_speed_and_backlash_hides_from_the_encoder(arm: Arm) -> None:
    m = Motors(arm, feed0_mm=100.0)
    m.set_targets(np.zeros(24), 110.0)
    _run(m, 2.0)
    # about 2 mm/s once accelerated (10 mm/s^2)
    assert 3.0 < m.measured()[DRUM] - 100.0 < 4.0
    _run(m, 5.0)
    assert m.measured()[DRUM] == pytest.approx(110.0, abs=arm.drum.encoder_step_mm)
    b = arm.drum.backlash_rad * arm.drum.coil_radius_mm
    assert m.feed_out_mm == pytest.approx(110.0 - b / 2, abs=1e-6)  # pushed forward: lags by half the play
    m.set_targets(np.zeros(24), 105.0)
    _run(m, 6.0)
    assert m.measured()[DRUM] == pytest.approx(105.0, abs=arm.drum.encoder_step_mm)
    assert m.feed_out_mm == pytest.approx(105.0 + b / 2, abs=1e-6)  # reversed: the play is taken up the other way


def test_stalled_spool_faults(arm: Arm) -> None:
    m = Motors(arm)
    m.stalled[5] = True
    m.wake()
    m.set_targets(np.full(24, 20.0), 0.0)
    found: list[str] = []
    for _ in range(200):
        m.step(0.002)
        found = m.faults()
        if found:
            break
    assert found and found[0].startswith("spool 5:")
    assert m.pos[5] == 0.0


def test_encoder_jump_moves_the_true_axis_not_the_reading(arm: Arm) -> None:
    m = Motors(arm)
    m.enc_offset[2] = 1.0
    _run(m, 0.5)
    assert m.measured()[2] == pytest.approx(0.0, abs=1e-3)
    assert m.pos[2] == pytest.approx(-1.0, abs=1e-3)


def test_spindle_spins_up_in_its_spinup_time(arm: Arm) -> None:
    s = Spindle(arm)
    s.command(True, arm.end_effector.spindle_max_rpm)
    t = 0.0
    while s.rpm < s.max_rpm:
        s.step(0.002)
        t += 0.002
    assert t == pytest.approx(arm.end_effector.spindle_spinup_s, abs=0.003)
    s.command(False, 0.0)
    s.step(0.1)
    assert 0 < s.rpm < s.max_rpm


# ---------------------------------------------------------------------- PackSim


def _sim(arm: Arm, **kw: object) -> tuple[PackSim, list[tuple[str, bytes]]]:
    out: list[tuple[str, bytes]] = []
    kw.setdefault("feed0_mm", arm.total_length_mm)
    sim = PackSim(arm, publish=lambda k, b: out.append((k, b)), **kw)  # type: ignore[arg-type]
    return sim, out


def _cmd(sim: PackSim, name: str, **fields: object) -> P.Ack:
    cls = {"setpoint": P.Setpoint, "estop": P.EStop, "reset": P.Reset, "heartbeat": P.Heartbeat, "hold": P.Hold, "spindle": P.Spindle}
    cls.update({"advance": P.Advance, "state": P.StateQuery, "fault": P.FaultInject})
    return P.decode_ack(sim.handle(name, P.encode(cls[name](schema=P.SCHEMA, seq=1, **fields))))


def _sp(value: float = 0.0, i: int | None = None) -> list[float]:
    v = [0.0] * 24
    if i is not None:
        v[i] = value
    return v


def test_advance_publishes_a_frame_per_period_and_one_truth(arm: Arm) -> None:
    sim, out = _sim(arm)
    ack = _cmd(sim, "advance", dt_s=0.02)
    assert ack.ok and ack.telemetry is not None and ack.sim_time_s == pytest.approx(0.02)
    tel = [P.decode_telemetry(b) for k, b in out if k == "telemetry"]
    assert [t.seq for t in tel] == list(range(10))
    assert [round(t.sim_time_s * 1000) for t in tel] == list(range(2, 22, 2))
    truths = [P.decode_truth(b) for k, b in out if k == "truth"]
    assert len(truths) == 1 and len(truths[0].backbone_mm) % 3 == 0


def test_setpoint_moves_the_arm_and_truth_follows(arm: Arm) -> None:
    sim, out = _sim(arm)
    assert _cmd(sim, "setpoint", spools_mm=_sp(3.0, 22), drum_feed_mm=arm.total_length_mm).ok
    for _ in range(30):
        _cmd(sim, "heartbeat")
        _cmd(sim, "advance", dt_s=0.02)
    tel = sim.telemetry()
    assert tel.state == "ok" and tel.spool_pos_mm[22] == pytest.approx(3.0, abs=1e-3)
    truth = P.decode_truth([b for k, b in out if k == "truth"][-1])
    assert abs(truth.q_rad[22]) > 0.05  # section 11's first pair bent it


def test_bad_frames_are_refused_and_state_is_kept(arm: Arm) -> None:
    sim, _ = _sim(arm)
    _cmd(sim, "setpoint", spools_mm=_sp(1.0, 0), drum_feed_mm=arm.total_length_mm)
    before = msgspec.structs.asdict(sim.telemetry())
    bad = [
        ("setpoint", b"\x00\xff not json"),
        ("setpoint", b'{"type":"setpoint","schema":2,"seq":9,"spools_mm":[],"drum_feed_mm":0}'),
        ("setpoint", P.encode(P.Setpoint(schema=1, seq=9, spools_mm=[0.0] * 23, drum_feed_mm=0.0))),
        ("setpoint", P.encode(P.Setpoint(schema=1, seq=9, spools_mm=_sp(250.0, 4), drum_feed_mm=0.0))),
        ("setpoint", P.encode(P.Setpoint(schema=1, seq=9, spools_mm=_sp(), drum_feed_mm=5000.0))),
        ("setpoint", b'{"type":"setpoint","schema":1,"seq":9,"spools_mm":[null],"drum_feed_mm":0}'),
        ("hold", P.encode(P.Heartbeat(schema=1, seq=9))),
        ("spindle", P.encode(P.Spindle(schema=1, seq=9, on=True, rpm=20000.0))),
        ("fault", P.encode(P.FaultInject(schema=1, seq=9, kind="stall"))),
        ("setpoint", b"{" + b" " * (P.MAX_FRAME_BYTES + 1) + b"}"),
    ]
    for name, payload in bad:
        ack = P.decode_ack(sim.handle(name, payload))
        assert not ack.ok and ack.error, (name, payload[:40])
    assert msgspec.structs.asdict(sim.telemetry()) == before


def test_estop_latches_until_reset(arm: Arm) -> None:
    sim, _ = _sim(arm)
    _cmd(sim, "spindle", on=True, rpm=5000.0)
    assert _cmd(sim, "estop", reason="test").state == "estop"
    assert not _cmd(sim, "setpoint", spools_mm=_sp(), drum_feed_mm=arm.total_length_mm).ok
    assert not _cmd(sim, "spindle", on=True, rpm=100.0).ok
    _cmd(sim, "heartbeat")
    _cmd(sim, "advance", dt_s=0.5)
    assert sim.state == "estop" and sim.spindle.target_rpm == 0.0
    ack = _cmd(sim, "reset")
    assert ack.ok and ack.state == "hold"
    assert _cmd(sim, "setpoint", spools_mm=_sp(), drum_feed_mm=arm.total_length_mm).state == "ok"


def test_watchdog_holds_in_sim_time(arm: Arm) -> None:
    sim, _ = _sim(arm, watchdog_s=0.2)
    _cmd(sim, "setpoint", spools_mm=_sp(100.0, 12), drum_feed_mm=arm.total_length_mm)
    _cmd(sim, "spindle", on=True, rpm=3000.0)
    _cmd(sim, "advance", dt_s=0.18)
    assert sim.state == "ok" and sim.watchdog_ok
    _cmd(sim, "advance", dt_s=0.04)
    assert sim.state == "hold" and not sim.watchdog_ok and sim.spindle.target_rpm == 0.0
    _cmd(sim, "advance", dt_s=1.0)
    assert sim.telemetry().spool_pos_mm[20] < 20.0  # stopped well short of 100 mm


def test_snapped_cable_faults_and_reset_needs_the_cause_gone(arm: Arm) -> None:
    sim, _ = _sim(arm, fault_injection=True)
    assert _cmd(sim, "fault", kind="snap_cable", index=7).ok
    tel = sim.telemetry()
    assert tel.state == "fault" and tel.tension_n[7] == 0.0 and "cable 7" in tel.faults[0]
    ack = _cmd(sim, "reset")
    assert not ack.ok and "snapped" in ack.error and sim.state == "fault"
    _cmd(sim, "fault", kind="clear")
    assert _cmd(sim, "reset").ok and sim.state == "hold"


def test_over_tension_and_stall_injection_fault(arm: Arm) -> None:
    sim, _ = _sim(arm, fault_injection=True)
    _cmd(sim, "fault", kind="over_tension", index=3, value=500.0)
    assert sim.state == "fault" and any("tension" in f for f in sim.faults)
    sim2, _ = _sim(arm, fault_injection=True)
    _cmd(sim2, "fault", kind="stall", index=12)
    _cmd(sim2, "setpoint", spools_mm=_sp(30.0, 12), drum_feed_mm=arm.total_length_mm)
    _cmd(sim2, "heartbeat")
    _cmd(sim2, "advance", dt_s=0.15)
    assert sim2.state == "fault" and sim2.faults[0].startswith("spool 12:")


def test_drop_and_freeze_telemetry(arm: Arm) -> None:
    sim, out = _sim(arm, fault_injection=True)
    _cmd(sim, "fault", kind="drop_telemetry", duration_s=0.01)
    _cmd(sim, "advance", dt_s=0.02)
    seqs = [P.decode_telemetry(b).seq for k, b in out if k == "telemetry"]
    assert seqs == [4, 5, 6, 7, 8, 9]  # frames at 2..8 ms dropped: the gap shows in the sequence numbers
    out.clear()
    _cmd(sim, "fault", kind="freeze_telemetry", duration_s=0.01)
    _cmd(sim, "advance", dt_s=0.02)
    frames = [b for k, b in out if k == "telemetry"]
    assert len(frames) == 10 and len(set(frames[:4])) == 1 and len(set(frames[4:])) == 6  # repeats while frozen


def test_advance_refused_off_lockstep(arm: Arm) -> None:
    sim, _ = _sim(arm, lockstep=False)
    ack = _cmd(sim, "advance", dt_s=0.02)
    assert not ack.ok and "lockstep" in ack.error


def test_lockstep_is_deterministic(arm: Arm) -> None:
    def run() -> list[bytes]:
        sim, out = _sim(arm, feed0_mm=600.0)
        for i in range(40):
            _cmd(sim, "setpoint", spools_mm=_sp(2.0 * math.sin(i / 5), 21), drum_feed_mm=600.0 + i)
            _cmd(sim, "advance", dt_s=0.02)
        return [b for _k, b in out]

    a, b = run(), run()
    assert len(a) == 40 * 11 and a == b


def test_resting_axes_skip_work_and_wake_on_a_change(arm: Arm) -> None:
    # no watchdog: the long advances below would trip it, and a trip that interrupts motion
    # refuses setpoints until a hold (test_watchdog_trip_latches_until_hold)
    sim, _ = _sim(arm, fault_injection=True, watchdog_s=0.0)
    rest = sim.motors.pos[:24].copy()  # where the pack starts: the arm at rest
    sp = rest.copy()
    sp[4] += 2.0
    _cmd(sim, "setpoint", spools_mm=sp.tolist(), drum_feed_mm=arm.total_length_mm)
    _cmd(sim, "heartbeat")
    _cmd(sim, "advance", dt_s=1.0)
    m = sim.motors
    assert m.resting and m.pos[4] == pytest.approx(rest[4] + 2.0, abs=1e-9)
    # an injected encoder jump wakes the loops: the true axis moves by minus the jump
    _cmd(sim, "fault", kind="encoder_jump", index=4, value=0.5)
    assert not m.resting
    _cmd(sim, "heartbeat")
    _cmd(sim, "advance", dt_s=0.5)
    assert m.pos[4] == pytest.approx(rest[4] + 1.5, abs=1e-6) and sim.telemetry().spool_pos_mm[4] == pytest.approx(rest[4] + 2.0, abs=1e-3)
    # a new target wakes them too
    assert m.resting
    sp[4] += 1.0
    _cmd(sim, "setpoint", spools_mm=sp.tolist(), drum_feed_mm=arm.total_length_mm)
    _cmd(sim, "advance", dt_s=0.1)
    assert m.pos[4] > rest[4] + 1.6


def test_payload_sags_the_true_arm_as_in_table_iv(arm: Arm) -> None:
    from skills.models import cables, statics

    spools = cables.spool_positions(arm, statics.table_iv_q(arm)).tolist()
    tcp = {}
    for payload in (0.0, 200.0):
        sim, _ = _sim(arm, payload_g=payload, watchdog_s=0.0)
        assert _cmd(sim, "setpoint", spools_mm=spools, drum_feed_mm=arm.total_length_mm).ok
        for _ in range(5):
            _cmd(sim, "advance", dt_s=1.0)
        assert sim.state == "ok" and sim.motors.resting
        tcp[payload] = sim.shape.tcp_pose[:3, 3]
    sag = tcp[200.0] - tcp[0.0]
    assert np.linalg.norm(sag) == pytest.approx(21.1, rel=0.05)  # the paper's Table IV, 200 g
    assert sag[2] < -15.0  # mostly downwards


def test_true_shape_leaves_the_guide_with_the_drum_exit_error(arm: Arm) -> None:
    from skills.models import drum, kinematics

    feed = 300.0
    sim, out = _sim(arm, feed0_mm=feed)
    _cmd(sim, "advance", dt_s=0.02)
    truth = P.decode_truth([b for k, b in out if k == "truth"][-1])
    bb = np.array(truth.backbone_mm).reshape(-1, 3)
    assert truth.feed_mm == pytest.approx(feed)
    _idx, s = kinematics.backbone_layout(arm)
    behind = arm.total_length_mm - feed
    inside, outside = s < behind, s >= behind
    # the part still in the guide is straight, along the exit's tilted line (skills.models.insertion)
    T = drum.exit_transform(arm, feed)
    line = np.column_stack([s[inside] - behind, np.zeros((int(inside.sum()), 2))]) @ T[:3, :3].T + T[:3, 3]
    np.testing.assert_allclose(bb[inside], line, atol=1e-6)
    dy, dz, _yaw, _pitch = drum.exit_error(arm, feed)
    first_out = bb[np.flatnonzero(outside)[0]]
    assert first_out[1] == pytest.approx(dy, abs=0.05) and first_out[2] == pytest.approx(dz, abs=0.05)
    assert abs(dz) > 0.5  # the error the uncoil S-bend has to correct is there


def test_bending_past_the_joint_limit_faults_and_stops(arm: Arm) -> None:
    sim, _ = _sim(arm)
    # 12 mm on a tip section's pair (5 mm pitch radius) asks for about 2.4 rad: beyond +-90 deg
    _cmd(sim, "setpoint", spools_mm=_sp(12.0, 22), drum_feed_mm=arm.total_length_mm)
    for _ in range(50):
        _cmd(sim, "heartbeat")
        _cmd(sim, "advance", dt_s=0.02)
    assert sim.state == "fault" and any("joint limit" in f for f in sim.faults)
    assert sim.telemetry().spool_pos_mm[22] < 11.5  # stopped short of the 12 mm asked for
    ack = _cmd(sim, "reset")
    assert not ack.ok and "joint limit" in ack.error  # still bent past it: the operator must unbend first


def test_a_huge_encoder_jump_faults_and_the_brakes_stop_the_runaway(arm: Arm) -> None:
    sim, _ = _sim(arm, fault_injection=True)
    _cmd(sim, "fault", kind="encoder_jump", index=22, value=150.0)
    _cmd(sim, "heartbeat")
    _cmd(sim, "advance", dt_s=0.02)
    assert sim.state == "fault" and any("following error" in f for f in sim.faults)
    # the loop chases the wrong reading, no faster than the motor can go...
    assert abs(sim.motors.pos[22]) <= 1.5 * arm.spool.max_speed_mm_s * 0.02 + 1e-9
    for _ in range(50):
        _cmd(sim, "heartbeat")
        assert _cmd(sim, "advance", dt_s=0.02).ok
    # ...until the controlled stop ends and the drives are powered off (category 1)
    assert sim.motors.braked and abs(sim.motors.pos[22]) < 5.0
    # a reset takes the (wrong) reading as the truth, as real firmware would: nothing runs away after it
    held = float(sim.motors.pos[22])
    assert _cmd(sim, "reset").ok
    _cmd(sim, "heartbeat")
    _cmd(sim, "advance", dt_s=0.5)
    assert sim.state == "hold" and sim.motors.pos[22] == pytest.approx(held, abs=1e-6)
    assert sim.telemetry().spool_pos_mm[22] == pytest.approx(held + 150.0, abs=1e-3)


def test_the_guide_holds_coiled_sections_and_bending_them_stretches_their_cables(arm: Arm) -> None:
    sim, _ = _sim(arm, feed0_mm=0.0)
    # all coiled: the drum and the guide carry the arm: no load on the cables, whatever the payload
    loaded, _ = _sim(arm, feed0_mm=0.0, payload_g=200.0)
    np.testing.assert_allclose(loaded.shape.tension_n, sim.shape.tension_n)
    assert np.all(sim.shape.tension_n >= arm.cable.pretension_n - 1e-9) and sim.state == "hold" and not sim.shape.faults
    free, _ = _sim(arm)  # all out: the base cables hold the cantilever
    assert free.shape.tension_n[0] > arm.cable.pretension_n + 10.0
    # pulling a coiled section's pair cannot bend it: its cable stretches until the limit faults
    rest = sim.model.rest_spools(0.0)
    _cmd(sim, "setpoint", spools_mm=(rest + np.array(_sp(1.0, 2))).tolist(), drum_feed_mm=0.0)
    for _ in range(20):
        _cmd(sim, "heartbeat")
        _cmd(sim, "advance", dt_s=0.02)
    assert sim.state == "fault" and any(f.startswith("cable 4: tension") for f in sim.faults)
    assert np.allclose(np.array(P.decode_truth(P.encode_msgpack(sim.truth())).q_rad), 0.0)


def test_a_stalled_spindle_faults(arm: Arm) -> None:
    sim, _ = _sim(arm, fault_injection=True)
    assert _cmd(sim, "fault", kind="stall", index=25).ok
    _cmd(sim, "spindle", on=True, rpm=6000.0)
    _cmd(sim, "advance", dt_s=0.2)
    tel = sim.telemetry()
    assert tel.state == "fault" and tel.spindle_rpm == 0.0 and any(f.startswith("spindle: stalled") for f in tel.faults)
    assert not _cmd(sim, "reset").ok
    _cmd(sim, "fault", kind="clear")
    assert _cmd(sim, "reset").ok
    assert not _cmd(sim, "fault", kind="stall", index=26).ok


def test_an_advance_carrying_the_setpoint_is_the_setpoint_then_the_advance_bit_for_bit(arm: Arm) -> None:
    a, out_a = _sim(arm, lockstep=True, telemetry_hz=25)
    b, out_b = _sim(arm, lockstep=True, telemetry_hz=25)
    feed = arm.total_length_mm
    for k in range(30):
        sp = _sp(0.02 * k, i=k % 24)
        assert _cmd(a, "setpoint", spools_mm=sp, drum_feed_mm=feed - 0.5 * k).ok
        ack_a = _cmd(a, "advance", dt_s=0.04)
        ack_b = _cmd(b, "advance", dt_s=0.04, spools_mm=sp, drum_feed_mm=feed - 0.5 * k, heartbeat=True)
        assert ack_a.ok and ack_b.ok
        ta, tb = ack_a.telemetry, ack_b.telemetry
        assert ta is not None and tb is not None
        assert ta.spool_pos_mm == tb.spool_pos_mm and ta.tension_n == tb.tension_n and ta.drum_feed_mm == tb.drum_feed_mm
        assert ta.state == tb.state == "ok" and ta.watchdog_ok and tb.watchdog_ok
    assert [k for k, _ in out_a] == [k for k, _ in out_b], "the same frames published"
    assert [P.decode_truth(p).backbone_mm for k, p in out_a if k == "truth"] == [
        P.decode_truth(p).backbone_mm for k, p in out_b if k == "truth"
    ]


def test_an_advance_whose_setpoint_is_refused_changes_nothing(arm: Arm) -> None:
    sim, out = _sim(arm, lockstep=True, telemetry_hz=25)
    _cmd(sim, "advance", dt_s=0.04)
    t0, n0 = sim.t_ns, len(out)
    ack = _cmd(sim, "advance", dt_s=0.04, spools_mm=_sp(250.0, i=5), drum_feed_mm=arm.total_length_mm, heartbeat=True)
    assert not ack.ok and "spools_mm[5] = 250 mm is beyond the spool stroke" in ack.error
    assert sim.t_ns == t0 and len(out) == n0 and sim.state == "hold", "no time, no frames, no state change"
    _cmd(sim, "estop", reason="test")
    ack = _cmd(sim, "advance", dt_s=0.04, spools_mm=_sp(), drum_feed_mm=arm.total_length_mm)
    assert not ack.ok and "estop" in ack.error and sim.t_ns == t0


def test_heartbeat_on_the_advance_feeds_the_watchdog(arm: Arm) -> None:
    sim, _ = _sim(arm, lockstep=True, telemetry_hz=25, watchdog_s=0.2)
    _cmd(sim, "heartbeat")
    for _ in range(20):  # 0.8 s of advances that carry a heartbeat
        assert _cmd(sim, "advance", dt_s=0.04, heartbeat=True).ok
    assert sim.watchdog_ok
    for _ in range(6):  # plain advances do not
        _cmd(sim, "advance", dt_s=0.04)
    assert not sim.watchdog_ok


def test_estop_reason_is_in_the_telemetry_until_reset(arm: Arm) -> None:
    sim, _ = _sim(arm, lockstep=True, telemetry_hz=25)
    assert _cmd(sim, "state").telemetry.estop_reason == ""
    _cmd(sim, "estop", reason="x" * 500)
    t = _cmd(sim, "state").telemetry
    assert t.state == "estop" and len(t.estop_reason) == 200 and t.estop_reason.endswith("..."), "bounded"
    assert _cmd(sim, "reset").ok
    assert _cmd(sim, "state").telemetry.estop_reason == ""


def test_restore_blades_is_test_control_refused_without_a_world_or_with_the_spindle_on(arm: Arm) -> None:
    from hw_sim.environment import SimEnvironment
    from skills.world import load_world

    sim, _ = _sim(arm)
    assert "fault injection is off" in _cmd(sim, "fault", kind="restore_blades").error
    sim, _ = _sim(arm, fault_injection=True)
    assert "no world" in _cmd(sim, "fault", kind="restore_blades").error
    world = load_world()
    env = SimEnvironment(world, arm)
    (d,) = world.defects_on("ipc_r1/00")  # the demo's notch
    env.materials[d.blade].set_profile(np.array([0.0, world.row(d.blade.split("/")[0]).span_mm]), np.array([1.4, 1.4]))
    sim, _ = _sim(arm, fault_injection=True, env=env, lockstep=True)
    assert _cmd(sim, "reset").ok and _cmd(sim, "spindle", on=True, rpm=5000.0).ok
    for _ in range(10):
        _cmd(sim, "advance", dt_s=0.02)
    ack = _cmd(sim, "fault", kind="restore_blades")
    assert not ack.ok and "spindle is running" in ack.error and env.profile(d.blade)[1].max() > 1.39
    assert _cmd(sim, "spindle", on=False, rpm=0.0).ok
    assert "spindle is running" in _cmd(sim, "fault", kind="restore_blades").error  # still spinning down
    for _ in range(100):
        _cmd(sim, "advance", dt_s=0.02)
    assert _cmd(sim, "fault", kind="restore_blades").ok
    assert math.isclose(env.profile(d.blade)[1].max(), d.depth_mm, abs_tol=1e-9)


def test_watchdog_trip_latches_until_hold(arm: Arm) -> None:
    # a trip that interrupted motion is not undone by a late command: setpoints and spindle-on
    # are refused (heartbeats are taken) until a hold takes the arm as it is
    sim, _ = _sim(arm, watchdog_s=0.2)
    feed = arm.total_length_mm
    rest = sim.motors.pos[:24].copy()  # where the pack starts: the arm at rest
    sp = rest.copy()
    sp[4] += 2.0
    _cmd(sim, "setpoint", spools_mm=sp.tolist(), drum_feed_mm=feed)
    _cmd(sim, "advance", dt_s=0.3)
    assert sim.state == "hold" and sim.watchdog_trips == 1
    late = _cmd(sim, "setpoint", spools_mm=sp.tolist(), drum_feed_mm=feed)
    assert not late.ok and "watchdog held the arm" in late.error and "send hold" in late.error
    assert not _cmd(sim, "spindle", on=True, rpm=3000.0).ok
    assert _cmd(sim, "heartbeat").ok and not sim.watchdog_ok  # fed, but still latched
    assert _cmd(sim, "hold").ok
    assert sim.watchdog_ok
    again = _cmd(sim, "setpoint", spools_mm=rest.tolist(), drum_feed_mm=feed)
    assert again.ok and sim.state == "ok"


def test_an_idle_pack_whose_watchdog_expires_does_not_latch(arm: Arm) -> None:
    sim, _ = _sim(arm, watchdog_s=0.2)
    _cmd(sim, "hold")
    _cmd(sim, "advance", dt_s=0.5)
    assert sim.watchdog_trips == 0 and sim.watchdog_latched_ns is None
    rest = sim.motors.pos[:24].copy()
    assert _cmd(sim, "setpoint", spools_mm=rest.tolist(), drum_feed_mm=arm.total_length_mm).ok


def test_a_ten_section_pack_counts_twenty_spools_and_forty_cables(tmp_path: Path) -> None:
    arm10 = Arm.load(ten_section_robot(tmp_path))
    sim, _ = _sim(arm10)
    assert (sim.counts.spools, sim.counts.cables, sim.counts.drum) == (20, 40, 20)
    t = sim.telemetry()
    assert len(t.spool_pos_mm) == 20 and len(t.tension_n) == 40
    P.check_telemetry(t, sim.counts)
    with pytest.raises(P.ProtocolError, match="wrong length"):
        P.check_telemetry(t)  # against the shipped arm's 24 and 48
    shipped = _cmd(sim, "setpoint", spools_mm=_sp(), drum_feed_mm=arm10.total_length_mm)
    assert not shipped.ok and "expected 20" in shipped.error
    ok = P.decode_ack(
        sim.handle("setpoint", P.encode(P.Setpoint(schema=P.SCHEMA, seq=2, spools_mm=[0.0] * 20, drum_feed_mm=arm10.total_length_mm))),
        sim.counts,
    )
    assert ok.ok
