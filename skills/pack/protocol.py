"""The pack protocol, version 1: key expressions and message schemas.

This module is the contract between the executive and any actuation pack (``hw_sim`` or
real firmware in any language); ``docs/protocol.md`` is its prose. It has no I/O.

Key expressions (``<id>`` is the robot id, e.g. ``r1``)::

    onwing/@v1/<id>/pack/cmd/<command>     queryables: setpoint, spindle, hold, estop, reset,
                                           heartbeat, advance (lockstep clock only), state
    onwing/@v1/<id>/pack/telemetry         publication, msgpack Telemetry, fixed rate
    onwing/@v1/<id>/pack/truth             publication, msgpack Truth (simulator only)
    onwing/@v1/<id>/pack/truth/profile     queryable, JSON ProfileRequest -> msgpack BladeProfile
                                           (simulator only: a blade's true leading edge)
    onwing/@v1/<id>/pack/camera/<name>/capture   queryable -> msgpack CameraFrame
    onwing/@v1/<id>/pack/fault             queryable, fault injection (tests only, off by default)
    onwing/@v1/<id>/alive/pack             liveliness token of the pack
    onwing/@v1/<id>/alive/exec             liveliness token of the executive
    onwing/@v1/<id>/exec/cmd/<command>     queryables: status, pause, resume, abort, step, nudge
    onwing/@v1/<id>/exec/status            publication, JSON ExecStatus
    onwing/@v1/<id>/tracker/tip            publication, msgpack TrackerSample (external truth)

Commands travel as JSON (readable, any language); replies are JSON :class:`Ack`. Telemetry,
truth and camera frames travel as msgpack. Every message carries ``schema`` (= SCHEMA); a
frame with another version is refused. Lengths are mm, angles rad, times s, forces N.
"""

from __future__ import annotations

import math
from typing import Literal

import msgspec

__all__ = [
    "SCHEMA",
    "N_SPOOLS",
    "N_CABLES",
    "Keys",
    "Setpoint",
    "Spindle",
    "Hold",
    "EStop",
    "Reset",
    "Heartbeat",
    "Advance",
    "StateQuery",
    "FaultInject",
    "Command",
    "Ack",
    "Telemetry",
    "Truth",
    "ProfileRequest",
    "BladeProfile",
    "CameraRequest",
    "CameraFrame",
    "TrackerSample",
    "ExecCommand",
    "ExecStatus",
    "ProtocolError",
    "decode_command",
    "encode",
    "decode_ack",
    "decode_telemetry",
    "decode_truth",
    "decode_camera_frame",
    "decode_profile_request",
    "decode_blade_profile",
    "encode_msgpack",
    "check_finite",
    "check_telemetry",
    "N_MOTORS",
    "FAULT_KINDS",
    "MAX_FRAME_BYTES",
    "PACK_COMMANDS",
    "TELEMETRY_STATES",
    "EXEC_COMMANDS",
]

SCHEMA = 1
N_SPOOLS = 24
N_CABLES = 48
N_MOTORS = 26  # 24 spools, the drum (24), the spindle (25)
FAULT_KINDS = ("stall", "encoder_jump", "snap_cable", "freeze_telemetry", "drop_telemetry", "over_tension", "clear", "restore_blades")
MAX_FRAME_BYTES = 64 * 1024  # commands larger than this are refused unread

TELEMETRY_STATES = ("ok", "hold", "fault", "estop")
PACK_COMMANDS = ("setpoint", "spindle", "hold", "estop", "reset", "heartbeat", "advance", "state")
EXEC_COMMANDS = ("status", "pause", "resume", "abort", "step", "nudge")


class Keys:
    """Key expressions of one robot."""

    def __init__(self, robot_id: str) -> None:
        if not robot_id or any(c in robot_id for c in "/*$?#@ ") or len(robot_id) > 64:
            raise ValueError(f"invalid robot id {robot_id!r}: use letters, digits, '-' or '_' (at most 64)")
        self.robot_id = robot_id
        root = f"onwing/@v1/{robot_id}"
        self.root = root
        self.pack_cmd_prefix = f"{root}/pack/cmd"
        self.telemetry = f"{root}/pack/telemetry"
        self.truth = f"{root}/pack/truth"
        self.truth_profile = f"{root}/pack/truth/profile"  # simulator only
        self.camera_prefix = f"{root}/pack/camera"
        self.fault = f"{root}/pack/fault"
        self.alive_pack = f"{root}/alive/pack"
        self.alive_exec = f"{root}/alive/exec"
        self.exec_cmd_prefix = f"{root}/exec/cmd"
        self.exec_status = f"{root}/exec/status"
        self.tracker_tip = f"{root}/tracker/tip"

    def pack_cmd(self, name: str) -> str:
        """Key of a pack command queryable."""
        return f"{self.pack_cmd_prefix}/{name}"

    def camera(self, name: str) -> str:
        """Key of a camera's capture queryable."""
        return f"{self.camera_prefix}/{name}/capture"

    def exec_cmd(self, name: str) -> str:
        """Key of an executive command queryable."""
        return f"{self.exec_cmd_prefix}/{name}"


class _Msg(msgspec.Struct, forbid_unknown_fields=True, tag_field="type"):
    schema: int
    seq: int


class Setpoint(_Msg, tag="setpoint"):
    """Position targets: 24 spools (mm of cable, + pulls the pair's first cable) and the drum
    feed (mm of arm out of the guide). The pack's position loops track them within their
    speed and acceleration limits."""

    spools_mm: list[float]
    drum_feed_mm: float


class Spindle(_Msg, tag="spindle"):
    """Spindle on/off and speed (rpm, 0..spindle_max_rpm)."""

    on: bool
    rpm: float


class Hold(_Msg, tag="hold"):
    """Hold every motor where it is (category-2 stop); the spindle stops."""


class EStop(_Msg, tag="estop"):
    """Emergency stop: latched until Reset."""

    reason: str = ""


class Reset(_Msg, tag="reset"):
    """Clear a latched e-stop or fault (only when the cause is gone)."""


class Heartbeat(_Msg, tag="heartbeat"):
    """Keeps the pack's watchdog from holding the arm."""


class Advance(_Msg, tag="advance", omit_defaults=True):
    """Lockstep clock only: advance simulated time by ``dt_s`` and reply when done.

    Optional (protocol 1, additive): ``spools_mm`` + ``drum_feed_mm`` carry the tick's setpoint,
    applied (with the ``setpoint`` command's checks) before time moves; if it is refused the
    whole advance is refused and nothing changes. ``heartbeat`` true also feeds the watchdog,
    as a ``heartbeat`` command would. Left out (the defaults), the frame is the plain advance.
    """

    dt_s: float
    spools_mm: list[float] | None = None
    drum_feed_mm: float | None = None
    heartbeat: bool = False


class StateQuery(_Msg, tag="state"):
    """Ask for the latest telemetry in the reply (``Ack.telemetry``)."""


class FaultInject(_Msg, tag="fault"):
    """Tests only: inject a fault. kind: stall, encoder_jump, snap_cable, freeze_telemetry,
    drop_telemetry, over_tension, clear; or restore_blades (a simulator's reset between
    missions: the simulated blades lose their cuts). ``index`` is a motor (0..25) or cable (0..47)."""

    kind: str
    index: int = 0
    value: float = 0.0
    duration_s: float = 0.0


Command = Setpoint | Spindle | Hold | EStop | Reset | Heartbeat | Advance | StateQuery | FaultInject


class Telemetry(msgspec.Struct, forbid_unknown_fields=True, omit_defaults=True):
    """What a real pack measures, published at a fixed rate.

    ``state`` is one of ok, hold, fault, estop. ``faults`` are human-readable reasons.
    ``estop_reason`` (additive, default "" and then left out of the frame): the text of the
    e-stop that latched the pack, while it is in ``estop``.
    Motor index 0..23 are the spools (2k: section k's first pair, 2k+1: its second), 24 the
    drum, 25 the spindle.
    """

    schema: int
    seq: int
    sim_time_s: float
    state: str
    faults: list[str]
    spool_pos_mm: list[float]
    spool_vel_mm_s: list[float]
    spool_err_mm: list[float]
    tension_n: list[float]
    drum_feed_mm: float
    drum_vel_mm_s: float
    spindle_rpm: float
    spindle_on: bool
    watchdog_ok: bool
    last_cmd_seq: int
    estop_reason: str = ""


class Ack(msgspec.Struct, forbid_unknown_fields=True):
    """Reply to every command. ``ok`` false means refused; ``error`` says why."""

    schema: int
    seq: int
    ok: bool
    error: str
    sim_time_s: float
    state: str
    telemetry: Telemetry | None = None


class Truth(msgspec.Struct, forbid_unknown_fields=True):
    """Simulation ground truth (a real pack cannot publish this): the true configuration
    (24, rad, section-major), the true backbone in the base frame (flattened N x 3, mm),
    the tip pose (16, row-major), the payload, the true drum feed (after the backlash the
    encoder cannot see), the TCP pose (16, row-major) and, with a world, the contacts."""

    schema: int
    seq: int
    sim_time_s: float
    q_rad: list[float]
    backbone_mm: list[float]
    tip_pose: list[float]
    payload_g: float
    feed_mm: float = 0.0  # true drum feed (after the gear backlash), mm
    tcp_pose: list[float] = msgspec.field(default_factory=list)  # 16, row-major
    contacts: list[str] = msgspec.field(default_factory=list)  # "section N: surface" (world only)


class ProfileRequest(msgspec.Struct, forbid_unknown_fields=True):
    """Simulator only: ask for a blade's true leading-edge profile (JSON payload of a query to
    ``pack/truth/profile``). ``blade`` is ``<row>/<index>`` of the pack's world."""

    schema: int
    blade: str
    seq: int = 0


class BladeProfile(msgspec.Struct, forbid_unknown_fields=True):
    """Simulation ground truth (a real pack cannot answer it): the true cut-back depth of a
    blade's leading edge into the chord (``depth_mm``, mm) at span stations (``w_mm``, mm from
    the hub), as the simulated material holds it at ``sim_time_s``: the notch as built and every
    cut since. For the executive's truth reporting, never for a skill."""

    schema: int
    blade: str
    sim_time_s: float
    w_mm: list[float]
    depth_mm: list[float]


class CameraRequest(msgspec.Struct, forbid_unknown_fields=True):
    """Capture request (JSON payload of the capture query; may be empty)."""

    schema: int
    seq: int = 0


class CameraFrame(msgspec.Struct, forbid_unknown_fields=True):
    """An image (8-bit greyscale, row-major) with the camera's pose in the base frame (16,
    row-major, camera looks along its +z, image x right, y down) and pinhole intrinsics."""

    schema: int
    camera: str
    sim_time_s: float
    width: int
    height: int
    pixels: bytes
    pose: list[float]
    fx: float
    fy: float
    cx: float
    cy: float


class TrackerSample(msgspec.Struct, forbid_unknown_fields=True):
    """An external measurement of the tip position (base frame, mm) with its time."""

    schema: int
    seq: int
    time_s: float
    tip_mm: list[float]
    source: str = ""


class ExecCommand(msgspec.Struct, forbid_unknown_fields=True):
    """Remote command to the executive (JSON). ``yaw_rad``/``pitch_rad`` are for nudge."""

    schema: int
    seq: int = 0
    yaw_rad: float = 0.0
    pitch_rad: float = 0.0
    operator: str = ""


class ExecStatus(msgspec.Struct):
    """The executive's published status."""

    schema: int
    robot_id: str
    mission: str
    state: Literal["starting", "running", "paused", "succeeded", "failed", "aborted", "halted"]
    tick: int
    sim_time_s: float
    active_path: list[str]
    nodes: dict[str, str]
    blackboard: dict[str, str]
    reason: str = ""


class ProtocolError(ValueError):
    """A frame that cannot be accepted; the message says why."""


_cmd_decoder = msgspec.json.Decoder(Command)
_ack_decoder = msgspec.json.Decoder(Ack)
_tel_decoder = msgspec.msgpack.Decoder(Telemetry)
_truth_decoder = msgspec.msgpack.Decoder(Truth)
_cam_decoder = msgspec.msgpack.Decoder(CameraFrame)
_profile_request_decoder = msgspec.json.Decoder(ProfileRequest)
_profile_decoder = msgspec.msgpack.Decoder(BladeProfile)
_json_encoder = msgspec.json.Encoder()
_msgpack_encoder = msgspec.msgpack.Encoder()


def encode_msgpack(msg: msgspec.Struct) -> bytes:
    """msgpack-encode a telemetry, truth or camera frame."""
    return _msgpack_encoder.encode(msg)


def encode(msg: msgspec.Struct) -> bytes:
    """JSON-encode a command or ack."""
    return _json_encoder.encode(msg)


def check_finite(name: str, values: float | list[float]) -> None:
    """Raise :class:`ProtocolError` if any value is NaN or infinite."""
    vals = values if isinstance(values, list) else [values]
    for i, v in enumerate(vals):
        if not math.isfinite(v):
            raise ProtocolError(
                f"{name}[{i}] is {v}: values must be finite" if isinstance(values, list) else f"{name} is {v}: must be finite"
            )


def decode_command(payload: bytes, expected: str | None = None) -> Command:
    """Decode and check a command frame.

    Args:
        payload: the JSON bytes.
        expected: the command the key named (e.g. ``setpoint``); the frame's ``type`` must match.

    Raises:
        ProtocolError: oversized, not JSON, wrong schema, wrong type, missing or extra
            fields, non-finite numbers, wrong array sizes.
    """
    if len(payload) > MAX_FRAME_BYTES:
        raise ProtocolError(f"frame of {len(payload)} bytes exceeds {MAX_FRAME_BYTES}")
    try:
        msg = _cmd_decoder.decode(payload)
    except msgspec.ValidationError as exc:
        raise ProtocolError(f"invalid command: {exc}") from None
    except msgspec.DecodeError as exc:
        raise ProtocolError(f"frame does not decode as JSON: {exc}") from None
    if msg.schema != SCHEMA:
        raise ProtocolError(f"schema version {msg.schema} is not supported (this pack speaks {SCHEMA})")
    tag = type(msg).__struct_config__.tag
    if expected is not None and tag != expected:
        raise ProtocolError(f"a {tag!r} frame was sent to the {expected!r} key")
    if isinstance(msg, Setpoint):
        if len(msg.spools_mm) != N_SPOOLS:
            raise ProtocolError(f"spools_mm has {len(msg.spools_mm)} values, expected {N_SPOOLS}")
        check_finite("spools_mm", msg.spools_mm)
        check_finite("drum_feed_mm", msg.drum_feed_mm)
    elif isinstance(msg, Spindle):
        check_finite("rpm", msg.rpm)
    elif isinstance(msg, Advance):
        check_finite("dt_s", msg.dt_s)
        if not 0.0 < msg.dt_s <= 1.0:
            raise ProtocolError(f"dt_s = {msg.dt_s} out of range (0, 1] s")
        if (msg.spools_mm is None) != (msg.drum_feed_mm is None):
            raise ProtocolError("advance: spools_mm and drum_feed_mm come together (the tick's setpoint) or not at all")
        if msg.spools_mm is not None and msg.drum_feed_mm is not None:
            if len(msg.spools_mm) != N_SPOOLS:
                raise ProtocolError(f"spools_mm has {len(msg.spools_mm)} values, expected {N_SPOOLS}")
            check_finite("spools_mm", msg.spools_mm)
            check_finite("drum_feed_mm", msg.drum_feed_mm)
    elif isinstance(msg, FaultInject):
        check_finite("value", msg.value)
        check_finite("duration_s", msg.duration_s)
    return msg


def decode_ack(payload: bytes) -> Ack:
    """Decode an Ack (raises ProtocolError)."""
    try:
        ack = _ack_decoder.decode(payload)
    except (msgspec.ValidationError, msgspec.DecodeError) as exc:
        raise ProtocolError(f"invalid ack: {exc}") from None
    if ack.schema != SCHEMA:
        raise ProtocolError(f"ack schema {ack.schema} is not {SCHEMA}")
    if ack.telemetry is not None:
        try:
            check_telemetry(ack.telemetry)
        except ProtocolError as exc:
            raise ProtocolError(f"invalid ack: {exc}") from None
    return ack


def decode_telemetry(payload: bytes) -> Telemetry:
    """Decode and check a telemetry frame (raises ProtocolError)."""
    try:
        t = _tel_decoder.decode(payload)
    except (msgspec.ValidationError, msgspec.DecodeError) as exc:
        raise ProtocolError(f"invalid telemetry: {exc}") from None
    check_telemetry(t)
    return t


def check_telemetry(t: Telemetry) -> None:
    """Check a decoded telemetry frame (a publication or an Ack's snapshot): schema, array
    lengths, state, finite numbers (raises ProtocolError)."""
    if t.schema != SCHEMA:
        raise ProtocolError(f"telemetry schema {t.schema} is not {SCHEMA}")
    if len(t.spool_pos_mm) != N_SPOOLS or len(t.tension_n) != N_CABLES:
        raise ProtocolError("telemetry arrays have the wrong length")
    if len(t.spool_vel_mm_s) != N_SPOOLS or len(t.spool_err_mm) != N_SPOOLS:
        raise ProtocolError(f"telemetry spool_vel_mm_s / spool_err_mm must have {N_SPOOLS} values")
    if t.state not in TELEMETRY_STATES:
        raise ProtocolError(f"telemetry state {t.state!r} is not one of {', '.join(TELEMETRY_STATES)}")
    check_finite("spool_pos_mm", t.spool_pos_mm)
    check_finite("spool_vel_mm_s", t.spool_vel_mm_s)
    check_finite("spool_err_mm", t.spool_err_mm)
    check_finite("tension_n", t.tension_n)
    check_finite("sim_time_s", t.sim_time_s)
    check_finite("drum_feed_mm", t.drum_feed_mm)
    check_finite("drum_vel_mm_s", t.drum_vel_mm_s)
    check_finite("spindle_rpm", t.spindle_rpm)


def decode_truth(payload: bytes) -> Truth:
    """Decode a Truth frame (raises ProtocolError)."""
    try:
        t = _truth_decoder.decode(payload)
    except (msgspec.ValidationError, msgspec.DecodeError) as exc:
        raise ProtocolError(f"invalid truth frame: {exc}") from None
    if t.schema != SCHEMA:
        raise ProtocolError(f"truth schema {t.schema} is not {SCHEMA}")
    if len(t.q_rad) != N_SPOOLS or len(t.backbone_mm) % 3 or len(t.tip_pose) != 16:
        raise ProtocolError("truth arrays have the wrong length")
    return t


def decode_camera_frame(payload: bytes) -> CameraFrame:
    """Decode a CameraFrame (raises ProtocolError; the pixel count must match width x height)."""
    try:
        f = _cam_decoder.decode(payload)
    except (msgspec.ValidationError, msgspec.DecodeError) as exc:
        raise ProtocolError(f"invalid camera frame: {exc}") from None
    if f.schema != SCHEMA:
        raise ProtocolError(f"camera frame schema {f.schema} is not {SCHEMA}")
    if len(f.pixels) != f.width * f.height or len(f.pose) != 16:
        raise ProtocolError(f"camera frame of {f.width}x{f.height} has {len(f.pixels)} pixel bytes and {len(f.pose)} pose values")
    return f


def decode_profile_request(payload: bytes) -> ProfileRequest:
    """Decode a simulator-only profile request (raises ProtocolError: not JSON, unknown or
    missing fields, another schema, no blade named, oversized)."""
    if len(payload) > MAX_FRAME_BYTES:
        raise ProtocolError(f"frame of {len(payload)} bytes exceeds {MAX_FRAME_BYTES}")
    try:
        req = _profile_request_decoder.decode(payload)
    except (msgspec.ValidationError, msgspec.DecodeError) as exc:
        raise ProtocolError(f"invalid profile request: {exc}") from None
    if req.schema != SCHEMA:
        raise ProtocolError(f"profile request schema {req.schema} is not {SCHEMA}")
    if not req.blade:
        raise ProtocolError("profile request: name the blade (<row>/<index>)")
    return req


def decode_blade_profile(payload: bytes) -> BladeProfile:
    """Decode a simulator-only BladeProfile (raises ProtocolError: another schema, arrays of
    different lengths or non-finite values)."""
    try:
        p = _profile_decoder.decode(payload)
    except (msgspec.ValidationError, msgspec.DecodeError) as exc:
        raise ProtocolError(f"invalid blade profile: {exc}") from None
    if p.schema != SCHEMA:
        raise ProtocolError(f"blade profile schema {p.schema} is not {SCHEMA}")
    if len(p.w_mm) != len(p.depth_mm):
        raise ProtocolError(f"blade profile: {len(p.w_mm)} stations but {len(p.depth_mm)} depths")
    check_finite("w_mm", p.w_mm)
    check_finite("depth_mm", p.depth_mm)
    return p
