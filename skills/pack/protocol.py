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
    onwing/@v1/<id>/pack/describe          queryable -> JSON PackDescription (what arm the pack drives)
    onwing/@v1/<id>/alive/pack             liveliness token of the pack
    onwing/@v1/<id>/alive/pack/describe/<sections>/<spools>/<cables>/<robot sha256, 16 hex>
                                           liveliness token: the same pack's counts (beside the first)
    onwing/@v1/<id>/alive/exec             liveliness token of the executive
    onwing/@v1/<id>/exec/cmd/<command>     queryables: status, pause, resume, abort, step, nudge
    onwing/@v1/<id>/exec/status            publication, JSON ExecStatus
    onwing/@v1/<id>/tracker/tip            publication, msgpack TrackerSample (external truth)

Commands travel as JSON (readable, any language); replies are JSON :class:`Ack`. Telemetry,
truth and camera frames travel as msgpack. Every message carries ``schema`` (= SCHEMA); a
frame with another version is refused. Lengths are mm, angles rad, times s, forces N.

Counts: a pack drives two spools per section and four cables per section. :data:`N_SPOOLS` and
:data:`N_CABLES` are those of the shipped 12-section arm, and what a pack that does not
describe itself (an older one) is taken to have; every check that depends on them takes the
pack's own counts (:class:`Counts`, from its :class:`PackDescription`).
"""

from __future__ import annotations

import math
from typing import Any, Literal, Protocol, TypeVar

import msgspec

__all__ = [
    "SCHEMA",
    "N_SPOOLS",
    "N_CABLES",
    "Counts",
    "DEFAULT_COUNTS",
    "Keys",
    "PackDescription",
    "describe_token_fields",
    "decode_description",
    "description_mismatch",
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
N_SPOOLS = 24  # the shipped 12-section arm's (Counts for any arm)
N_CABLES = 48
N_MOTORS = 26  # 24 spools, the drum (24), the spindle (25)
FAULT_KINDS = ("stall", "encoder_jump", "snap_cable", "freeze_telemetry", "drop_telemetry", "over_tension", "clear", "restore_blades")
MAX_FRAME_BYTES = 64 * 1024  # commands larger than this are refused unread

TELEMETRY_STATES = ("ok", "hold", "fault", "estop")
PACK_COMMANDS = ("setpoint", "spindle", "hold", "estop", "reset", "heartbeat", "advance", "state")
EXEC_COMMANDS = ("status", "pause", "resume", "abort", "step", "nudge")


class Counts(msgspec.Struct, frozen=True):
    """How many spools and cables a pack drives (two spools and four cables per section).

    Motor indices follow: 0..spools-1 the spools, ``spools`` the drum, ``spools + 1`` the spindle.
    """

    spools: int = N_SPOOLS
    cables: int = N_CABLES

    @property
    def sections(self) -> int:
        """Sections of the arm (two spools each)."""
        return self.spools // 2

    @property
    def drum(self) -> int:
        """The drum's motor index."""
        return self.spools

    @property
    def motors(self) -> int:
        """Motors: the spools, the drum, the spindle."""
        return self.spools + 2

    @classmethod
    def for_sections(cls, sections: int) -> Counts:
        """The counts of an arm of ``sections`` sections."""
        if not 1 <= sections <= 64:
            raise ValueError(f"an arm has 1 to 64 sections, not {sections}")
        return cls(2 * sections, 4 * sections)


#: what a pack that does not describe itself is taken to have (the shipped 12-section arm)
DEFAULT_COUNTS = Counts()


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
        self.describe = f"{root}/pack/describe"
        self.alive_pack = f"{root}/alive/pack"
        #: the pack's tokens: ``alive/pack`` and its describe token below it
        self.alive_pack_all = f"{root}/alive/pack/**"
        self.alive_exec = f"{root}/alive/exec"
        self.exec_cmd_prefix = f"{root}/exec/cmd"
        self.exec_status = f"{root}/exec/status"
        self.tracker_tip = f"{root}/tracker/tip"

    def pack_cmd(self, name: str) -> str:
        """Key of a pack command queryable."""
        return f"{self.pack_cmd_prefix}/{name}"

    def alive_pack_describe(self, desc: PackDescription) -> str:
        """The pack's second liveliness token: its counts and robot file in the key (a token has no payload)."""
        return f"{self.alive_pack}/describe/{desc.sections}/{desc.spools}/{desc.cables}/{desc.robot_sha256[:16]}"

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


class PackDescription(msgspec.Struct, forbid_unknown_fields=True):
    """What a pack says of itself (JSON, the reply of ``pack/describe``).

    ``robot_sha256`` is the digest of the arm as designed in the robot file the pack was configured
    with (``skills.models.arm.Arm.design_sha256``; a calibrated file gives its design's; its first 16 hex digits are in the describe token's key); ``spools`` = 2 x ``sections`` and
    ``cables`` = 4 x ``sections``. The executive compares these with its mission's robot
    before anything moves (:func:`description_mismatch`).
    """

    schema: int
    robot_id: str
    robot_name: str
    sections: int
    spools: int
    cables: int
    robot_sha256: str
    length_mm: float
    stroke_mm: float
    clock: str = ""  # the simulator's clock: lockstep, realtime, xN ("" for a real pack)
    telemetry_hz: float = 500.0
    watchdog_ms: float = 200.0
    simulator: bool = False
    cameras: list[str] = msgspec.field(default_factory=list)
    software: str = ""

    @property
    def counts(self) -> Counts:
        """Spools and cables."""
        return Counts(self.spools, self.cables)


def describe_token_fields(key: str) -> tuple[str, int, int, int, str] | None:
    """(robot id, sections, spools, cables, robot sha256 prefix) from a describe token's key, or
    None if ``key`` is not one (e.g. the plain ``alive/pack`` token)."""
    parts = str(key).split("/")
    if len(parts) != 10 or parts[:2] != ["onwing", "@v1"] or parts[3:6] != ["alive", "pack", "describe"]:
        return None
    try:
        sections, spools, cables = int(parts[6]), int(parts[7]), int(parts[8])
    except ValueError:
        return None
    return parts[2], sections, spools, cables, parts[9]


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


_T = TypeVar("_T")
_T_co = TypeVar("_T_co", covariant=True)


class _Decoder(Protocol[_T_co]):
    def decode(self, buf: bytes, /) -> _T_co: ...


def decode_frame(decoder: _Decoder[_T], payload: bytes, what: str, schema_of: str | None) -> _T:
    """Decode ``payload`` with ``decoder`` (a msgspec decoder), the one way every frame is decoded.

    Args:
        what: the frame's name in the error ("invalid <what>: ...").
        schema_of: the name its schema is checked under ("<name> schema N is not 1"); None: the
            caller checks it (with the frame's other fields).

    Raises:
        ProtocolError: the payload does not decode, or has another schema.
    """
    try:
        msg = decoder.decode(payload)
    except (msgspec.ValidationError, msgspec.DecodeError) as exc:
        raise ProtocolError(f"invalid {what}: {exc}") from None
    schema: Any = getattr(msg, "schema", SCHEMA)
    if schema_of is not None and schema != SCHEMA:
        raise ProtocolError(f"{schema_of} schema {schema} is not {SCHEMA}")
    return msg


def check_finite(name: str, values: float | list[float]) -> None:
    """Raise :class:`ProtocolError` if any value is NaN or infinite."""
    vals = values if isinstance(values, list) else [values]
    for i, v in enumerate(vals):
        if not math.isfinite(v):
            raise ProtocolError(
                f"{name}[{i}] is {v}: values must be finite" if isinstance(values, list) else f"{name} is {v}: must be finite"
            )


def decode_command(payload: bytes, expected: str | None = None, counts: Counts = DEFAULT_COUNTS) -> Command:
    """Decode and check a command frame.

    Args:
        payload: the JSON bytes.
        expected: the command the key named (e.g. ``setpoint``); the frame's ``type`` must match.
        counts: the pack's spools and cables (the length ``spools_mm`` must have).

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
    n = counts.spools
    if isinstance(msg, Setpoint):
        if len(msg.spools_mm) != n:
            raise ProtocolError(f"spools_mm has {len(msg.spools_mm)} values, expected {n} (this pack's spools)")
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
            if len(msg.spools_mm) != n:
                raise ProtocolError(f"spools_mm has {len(msg.spools_mm)} values, expected {n} (this pack's spools)")
            check_finite("spools_mm", msg.spools_mm)
            check_finite("drum_feed_mm", msg.drum_feed_mm)
    elif isinstance(msg, FaultInject):
        check_finite("value", msg.value)
        check_finite("duration_s", msg.duration_s)
    return msg


def decode_ack(payload: bytes, counts: Counts = DEFAULT_COUNTS) -> Ack:
    """Decode an Ack; its telemetry (if any) is checked against ``counts`` (raises ProtocolError)."""
    ack = decode_frame(_ack_decoder, payload, "ack", "ack")
    if ack.telemetry is not None:
        try:
            check_telemetry(ack.telemetry, counts)
        except ProtocolError as exc:
            raise ProtocolError(f"invalid ack: {exc}") from None
    return ack


def decode_telemetry(payload: bytes, counts: Counts = DEFAULT_COUNTS) -> Telemetry:
    """Decode and check a telemetry frame of a pack with ``counts`` (raises ProtocolError)."""
    t = decode_frame(_tel_decoder, payload, "telemetry", None)
    check_telemetry(t, counts)
    return t


def check_telemetry(t: Telemetry, counts: Counts = DEFAULT_COUNTS) -> None:
    """Check a decoded telemetry frame (a publication or an Ack's snapshot) of a pack with
    ``counts``: schema, array lengths, state, finite numbers (raises ProtocolError)."""
    if t.schema != SCHEMA:
        raise ProtocolError(f"telemetry schema {t.schema} is not {SCHEMA}")
    ns, nc = counts.spools, counts.cables
    if len(t.spool_pos_mm) != ns or len(t.tension_n) != nc:
        raise ProtocolError(
            f"telemetry arrays have the wrong length: {len(t.spool_pos_mm)} spools and {len(t.tension_n)} cables, "
            f"the pack has {ns} and {nc}"
        )
    if len(t.spool_vel_mm_s) != ns or len(t.spool_err_mm) != ns:
        raise ProtocolError(f"telemetry spool_vel_mm_s / spool_err_mm must have {ns} values")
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


def decode_truth(payload: bytes, counts: Counts = DEFAULT_COUNTS) -> Truth:
    """Decode a Truth frame of a pack with ``counts`` (raises ProtocolError)."""
    t = decode_frame(_truth_decoder, payload, "truth frame", "truth")
    if len(t.q_rad) != counts.spools or len(t.backbone_mm) % 3 or len(t.tip_pose) != 16:
        raise ProtocolError("truth arrays have the wrong length")
    return t


def decode_camera_frame(payload: bytes) -> CameraFrame:
    """Decode a CameraFrame (raises ProtocolError; the pixel count must match width x height)."""
    f = decode_frame(_cam_decoder, payload, "camera frame", "camera frame")
    if len(f.pixels) != f.width * f.height or len(f.pose) != 16:
        raise ProtocolError(f"camera frame of {f.width}x{f.height} has {len(f.pixels)} pixel bytes and {len(f.pose)} pose values")
    return f


_desc_decoder = msgspec.json.Decoder(PackDescription)


def decode_description(payload: bytes) -> PackDescription:
    """Decode and check a :class:`PackDescription` (raises ProtocolError)."""
    d = decode_frame(_desc_decoder, payload, "pack description", "pack description")
    if not 1 <= d.sections <= 64 or d.spools != 2 * d.sections or d.cables != 4 * d.sections:
        raise ProtocolError(
            f"pack description: {d.sections} sections, {d.spools} spools and {d.cables} cables do not agree "
            "(two spools and four cables a section)"
        )
    if len(d.robot_sha256) != 64 or any(c not in "0123456789abcdef" for c in d.robot_sha256):
        raise ProtocolError("pack description: robot_sha256 must be 64 lower-case hex digits")
    check_finite("length_mm", d.length_mm)
    check_finite("stroke_mm", d.stroke_mm)
    return d


def description_mismatch(pack: PackDescription, robot_name: str, sections: int, robot_sha256: str) -> list[str]:
    """What differs between the pack's description and the robot a mission was written for
    (its robot file's name, sections and SHA-256); empty when they match."""
    out = []
    if pack.robot_name != robot_name:
        out.append(f"robot name: the pack drives {pack.robot_name!r}, the mission's robot file is {robot_name!r}")
    want = Counts.for_sections(sections)
    if pack.sections != sections:
        out.append(f"sections: the pack's arm has {pack.sections}, the mission's robot {sections}")
    if pack.spools != want.spools:
        out.append(f"spools: the pack has {pack.spools}, the mission's robot needs {want.spools}")
    if pack.cables != want.cables:
        out.append(f"cables: the pack has {pack.cables}, the mission's robot needs {want.cables}")
    if pack.robot_sha256 != robot_sha256:
        out.append(
            f"robot file: the pack's has SHA-256 {pack.robot_sha256[:16]}..., the mission's {robot_sha256[:16]}... "
            "(both must be configured from the same design file, or the mission from a calibration of it)"
        )
    return out


def decode_profile_request(payload: bytes) -> ProfileRequest:
    """Decode a simulator-only profile request (raises ProtocolError: not JSON, unknown or
    missing fields, another schema, no blade named, oversized)."""
    if len(payload) > MAX_FRAME_BYTES:
        raise ProtocolError(f"frame of {len(payload)} bytes exceeds {MAX_FRAME_BYTES}")
    req = decode_frame(_profile_request_decoder, payload, "profile request", "profile request")
    if not req.blade:
        raise ProtocolError("profile request: name the blade (<row>/<index>)")
    return req


def decode_blade_profile(payload: bytes) -> BladeProfile:
    """Decode a simulator-only BladeProfile (raises ProtocolError: another schema, arrays of
    different lengths or non-finite values)."""
    p = decode_frame(_profile_decoder, payload, "blade profile", "blade profile")
    if len(p.w_mm) != len(p.depth_mm):
        raise ProtocolError(f"blade profile: {len(p.w_mm)} stations but {len(p.depth_mm)} depths")
    check_finite("w_mm", p.w_mm)
    check_finite("depth_mm", p.depth_mm)
    return p
