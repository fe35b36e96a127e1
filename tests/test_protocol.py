"""skills.pack.protocol: key expressions, command checks, frame round trips."""

from __future__ import annotations

import msgspec
import pytest

from skills.pack import protocol as P


def test_keys_are_versioned_under_the_robot_id() -> None:
    k = P.Keys("r1")
    assert k.pack_cmd("setpoint") == "onwing/@v1/r1/pack/cmd/setpoint"
    assert k.telemetry == "onwing/@v1/r1/pack/telemetry"
    assert k.truth == "onwing/@v1/r1/pack/truth"
    assert k.camera("left") == "onwing/@v1/r1/pack/camera/left/capture"
    assert k.fault == "onwing/@v1/r1/pack/fault"
    assert k.alive_pack == "onwing/@v1/r1/alive/pack"


@pytest.mark.parametrize("bad", ["", "a/b", "r*", "x y", "@v1", "r" * 65])
def test_bad_robot_ids_are_refused(bad: str) -> None:
    with pytest.raises(ValueError, match="robot id"):
        P.Keys(bad)


def test_every_command_round_trips() -> None:
    msgs = [
        P.Setpoint(schema=1, seq=1, spools_mm=[0.5] * 24, drum_feed_mm=12.0),
        P.Spindle(schema=1, seq=2, on=True, rpm=5000.0),
        P.Hold(schema=1, seq=3),
        P.EStop(schema=1, seq=4, reason="operator"),
        P.Reset(schema=1, seq=5),
        P.Heartbeat(schema=1, seq=6),
        P.Advance(schema=1, seq=7, dt_s=0.02),
        P.StateQuery(schema=1, seq=8),
        P.FaultInject(schema=1, seq=9, kind="stall", index=3, duration_s=0.5),
    ]
    for m in msgs:
        tag = type(m).__struct_config__.tag
        assert P.decode_command(P.encode(m), expected=tag) == m
    assert set(P.PACK_COMMANDS) <= {type(m).__struct_config__.tag for m in msgs}


@pytest.mark.parametrize(
    ("payload", "match"),
    [
        (b"\xff", "does not decode"),
        (b'{"type":"setpoint","schema":2,"seq":1,"spools_mm":[],"drum_feed_mm":0}', "schema version 2"),
        (b'{"type":"warp","schema":1,"seq":1}', "invalid command"),
        (b'{"type":"hold","schema":1,"seq":1,"extra":3}', "invalid command"),
        (b'{"type":"setpoint","schema":1,"seq":1,"spools_mm":[1,2],"drum_feed_mm":0}', "24"),
        (b'{"type":"setpoint","schema":1,"seq":1,"spools_mm":"x","drum_feed_mm":0}', "invalid command"),
        (b'{"type":"advance","schema":1,"seq":1,"dt_s":0}', "out of range"),
        (b'{"type":"advance","schema":1,"seq":1,"dt_s":1e400}', "finite|out of range"),
        (b" " * (P.MAX_FRAME_BYTES + 1), "exceeds"),
    ],
)
def test_bad_commands_say_why(payload: bytes, match: str) -> None:
    with pytest.raises(P.ProtocolError, match=match):
        P.decode_command(payload)


def test_a_frame_on_the_wrong_key_is_refused() -> None:
    with pytest.raises(P.ProtocolError, match="'hold' frame was sent to the 'estop' key"):
        P.decode_command(P.encode(P.Hold(schema=1, seq=1)), expected="estop")


def _telemetry(**kw: object) -> P.Telemetry:
    base = dict(
        schema=1,
        seq=0,
        sim_time_s=0.0,
        state="ok",
        faults=[],
        spool_pos_mm=[0.0] * 24,
        spool_vel_mm_s=[0.0] * 24,
        spool_err_mm=[0.0] * 24,
        tension_n=[10.0] * 48,
        drum_feed_mm=0.0,
        drum_vel_mm_s=0.0,
        spindle_rpm=0.0,
        spindle_on=False,
        watchdog_ok=True,
        last_cmd_seq=0,
    )
    base.update(kw)
    return P.Telemetry(**base)  # type: ignore[arg-type]


def test_telemetry_round_trip_and_checks() -> None:
    t = _telemetry(seq=5)
    assert P.decode_telemetry(P.encode_msgpack(t)) == t
    with pytest.raises(P.ProtocolError, match="wrong length"):
        P.decode_telemetry(P.encode_msgpack(_telemetry(tension_n=[1.0])))
    with pytest.raises(P.ProtocolError, match="schema"):
        P.decode_telemetry(P.encode_msgpack(_telemetry(schema=3)))
    with pytest.raises(P.ProtocolError, match="finite"):
        P.decode_telemetry(P.encode_msgpack(_telemetry(drum_feed_mm=float("nan"))))


def test_truth_defaults_keep_old_frames_readable() -> None:
    old = msgspec.msgpack.encode(
        {"schema": 1, "seq": 0, "sim_time_s": 0.0, "q_rad": [0.0] * 24, "backbone_mm": [0.0] * 6, "tip_pose": [0.0] * 16, "payload_g": 45.0}
    )
    t = P.decode_truth(old)
    assert t.feed_mm == 0.0 and t.contacts == [] and t.tcp_pose == []
    with pytest.raises(P.ProtocolError, match="wrong length"):
        P.decode_truth(msgspec.msgpack.encode({**msgspec.msgpack.decode(old), "tip_pose": [0.0]}))


def test_camera_frame_pixel_count_is_checked() -> None:
    f = P.CameraFrame(schema=1, camera="left", sim_time_s=0.0, width=4, height=2, pixels=bytes(8), pose=[0.0] * 16, fx=1, fy=1, cx=2, cy=1)
    assert P.decode_camera_frame(P.encode_msgpack(f)) == f
    bad = msgspec.structs.replace(f, pixels=bytes(7))
    with pytest.raises(P.ProtocolError, match="pixel bytes"):
        P.decode_camera_frame(P.encode_msgpack(bad))


def test_advance_carries_an_optional_setpoint_and_heartbeat_and_the_plain_form_is_unchanged() -> None:
    plain = P.Advance(schema=1, seq=4, dt_s=0.04)
    assert P.encode(plain) == b'{"type":"advance","schema":1,"seq":4,"dt_s":0.04}', "the old form on the wire, byte for byte"
    full = P.Advance(schema=1, seq=5, dt_s=0.04, spools_mm=[1.0] * 24, drum_feed_mm=3.0, heartbeat=True)
    assert P.decode_command(P.encode(full), expected="advance") == full
    for bad, match in [
        (b'{"type":"advance","schema":1,"seq":1,"dt_s":0.04,"spools_mm":[' + b",".join([b"0"] * 24) + b"]}", "come together"),
        (b'{"type":"advance","schema":1,"seq":1,"dt_s":0.04,"drum_feed_mm":1}', "come together"),
        (b'{"type":"advance","schema":1,"seq":1,"dt_s":0.04,"spools_mm":[1,2],"drum_feed_mm":1}', "24"),
        (b'{"type":"advance","schema":1,"seq":1,"dt_s":0.04,"heartbeat":1}', "invalid command"),
    ]:
        with pytest.raises(P.ProtocolError, match=match):
            P.decode_command(bad)


def test_telemetry_estop_reason_is_optional_and_left_out_when_empty() -> None:
    t = _telemetry()
    assert b"estop_reason" not in P.encode_msgpack(t), "frames without an e-stop reason are the old frames"
    assert P.decode_telemetry(P.encode_msgpack(t)).estop_reason == ""
    e = _telemetry(state="estop", estop_reason="operator: smoke")
    assert P.decode_telemetry(P.encode_msgpack(e)).estop_reason == "operator: smoke"


def test_an_acks_telemetry_snapshot_is_checked_like_a_frame() -> None:
    good = P.Ack(schema=1, seq=1, ok=True, error="", sim_time_s=0.0, state="ok", telemetry=_telemetry())
    assert P.decode_ack(P.encode(good)) == good
    bad = P.Ack(schema=1, seq=1, ok=True, error="", sim_time_s=0.0, state="ok", telemetry=_telemetry(tension_n=[1.0]))
    with pytest.raises(P.ProtocolError, match="invalid ack: telemetry arrays have the wrong length"):
        P.decode_ack(P.encode(bad))
