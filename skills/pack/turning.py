"""The turning-tool protocol, version 1: key expressions and message schemas.

The turning tool is a second device beside the pack: it is fitted to the engine and turns one
rotor stage about the engine axis so that each blade in turn passes the arm's cameras. This
module is the contract with any turning tool (``hw_sim``'s or a real one); ``docs/protocol.md``
§ Turning tool is its prose. It has no I/O.

Key expressions (``<id>`` is the robot id)::

    onwing/@v1/<id>/turning/cmd/<command>  queryables: turn_to, turn_by, stop, state
    onwing/@v1/<id>/turning/telemetry      publication, msgpack TurningTelemetry
    onwing/@v1/<id>/turning/fault          queryable, fault injection (tests only, off by default)
    onwing/@v1/<id>/alive/turning          liveliness token of the turning tool

Commands travel as JSON, replies are JSON :class:`TurnAck`; telemetry is msgpack. Angles are
rad (the rotor angle, + about the engine's +X axis, 0 where the tool was zeroed on the datum
blade), speeds rad/s, times s.
"""

from __future__ import annotations

import math

import msgspec

from skills.pack.protocol import MAX_FRAME_BYTES, SCHEMA, Keys, ProtocolError, decode_frame

__all__ = [
    "TurningKeys",
    "TurnTo",
    "TurnBy",
    "TurnStop",
    "TurnState",
    "TurnFault",
    "TurnCommand",
    "TurnAck",
    "TurningTelemetry",
    "TURN_COMMANDS",
    "TURN_STATES",
    "TURN_FAULT_KINDS",
    "decode_turn_command",
    "decode_turn_ack",
    "decode_turning_telemetry",
]

TURN_COMMANDS = ("turn_to", "turn_by", "stop", "state")
#: idle: at rest; moving: turning to its target; fault: stopped by a fault (stall), latched until a stop
TURN_STATES = ("idle", "moving", "fault")
#: stall: the rotor stops turning (the tool sees it and faults); slip: the rotor slips on the
#: tool's drive by ``value`` rad per turn (the tool's encoder cannot see it); lost: the tool's
#: liveliness token goes and it stops answering; clear: all off
TURN_FAULT_KINDS = ("stall", "slip", "lost", "clear")


class TurningKeys:
    """Key expressions of one robot's turning tool."""

    def __init__(self, robot_id: str) -> None:
        k = Keys(robot_id)  # the same robot-id rules as the pack's
        self.robot_id = robot_id
        root = f"{k.root}/turning"
        self.cmd_prefix = f"{root}/cmd"
        self.telemetry = f"{root}/telemetry"
        self.fault = f"{root}/fault"
        self.alive = f"{k.root}/alive/turning"

    def cmd(self, name: str) -> str:
        """Key of a turning-tool command queryable."""
        return f"{self.cmd_prefix}/{name}"


class _TMsg(msgspec.Struct, forbid_unknown_fields=True, tag_field="type"):
    schema: int
    seq: int


class TurnTo(_TMsg, tag="turn_to"):
    """Turn the rotor to ``angle_rad`` (absolute, the shorter way is not taken: the rotor
    turns from where it is to exactly that angle) at ``speed_rad_s``."""

    angle_rad: float
    speed_rad_s: float


class TurnBy(_TMsg, tag="turn_by"):
    """Turn the rotor by ``delta_rad`` (+ about +X) at ``speed_rad_s``."""

    delta_rad: float
    speed_rad_s: float


class TurnStop(_TMsg, tag="stop"):
    """Stop turning where the rotor is; clears a latched fault."""


class TurnState(_TMsg, tag="state"):
    """Ask for the tool's telemetry in the reply (``TurnAck.telemetry``)."""


class TurnFault(_TMsg, tag="fault"):
    """Tests only: inject a fault (:data:`TURN_FAULT_KINDS`); ``value`` is the slip, rad per turn."""

    kind: str
    value: float = 0.0


TurnCommand = TurnTo | TurnBy | TurnStop | TurnState | TurnFault


class TurningTelemetry(msgspec.Struct, forbid_unknown_fields=True):
    """What the turning tool measures: its encoder's rotor angle and speed, its target and
    state (:data:`TURN_STATES`) and, in ``fault``, why."""

    schema: int
    seq: int
    sim_time_s: float
    stage: str
    state: str
    angle_rad: float
    speed_rad_s: float
    target_rad: float
    fault: str = ""


class TurnAck(msgspec.Struct, forbid_unknown_fields=True):
    """Reply to every turning-tool command: ``ok`` false means refused, ``error`` says why."""

    schema: int
    seq: int
    ok: bool
    error: str
    state: str
    telemetry: TurningTelemetry | None = None


_cmd_decoder = msgspec.json.Decoder(TurnCommand)
_ack_decoder = msgspec.json.Decoder(TurnAck)
_tel_decoder = msgspec.msgpack.Decoder(TurningTelemetry)


def _finite(name: str, v: float) -> None:
    if not math.isfinite(v):
        raise ProtocolError(f"{name} is {v}: must be finite")


def decode_turn_command(payload: bytes, expected: str | None = None) -> TurnCommand:
    """Decode and check a turning-tool command (raises ProtocolError: oversized, not JSON,
    wrong schema or type, a non-finite number, a speed that is not positive)."""
    if len(payload) > MAX_FRAME_BYTES:
        raise ProtocolError(f"frame of {len(payload)} bytes exceeds {MAX_FRAME_BYTES}")
    try:
        msg = _cmd_decoder.decode(payload)
    except msgspec.ValidationError as exc:
        raise ProtocolError(f"invalid turning-tool command: {exc}") from None
    except msgspec.DecodeError as exc:
        raise ProtocolError(f"frame does not decode as JSON: {exc}") from None
    if msg.schema != SCHEMA:
        raise ProtocolError(f"schema version {msg.schema} is not supported (this tool speaks {SCHEMA})")
    tag = type(msg).__struct_config__.tag
    if expected is not None and tag != expected:
        raise ProtocolError(f"a {tag!r} frame was sent to the {expected!r} key")
    if isinstance(msg, TurnTo | TurnBy):
        _finite("angle_rad" if isinstance(msg, TurnTo) else "delta_rad", msg.angle_rad if isinstance(msg, TurnTo) else msg.delta_rad)
        _finite("speed_rad_s", msg.speed_rad_s)
        if msg.speed_rad_s <= 0.0:
            raise ProtocolError(f"speed_rad_s = {msg.speed_rad_s} must be > 0")
    elif isinstance(msg, TurnFault):
        _finite("value", msg.value)
        if msg.kind not in TURN_FAULT_KINDS:
            raise ProtocolError(f"unknown fault kind {msg.kind!r} (use one of {', '.join(TURN_FAULT_KINDS)})")
    return msg


def _check_tel(t: TurningTelemetry) -> None:
    if t.schema != SCHEMA:
        raise ProtocolError(f"turning telemetry schema {t.schema} is not {SCHEMA}")
    if t.state not in TURN_STATES:
        raise ProtocolError(f"turning telemetry state {t.state!r} is not one of {', '.join(TURN_STATES)}")
    for name in ("angle_rad", "speed_rad_s", "target_rad", "sim_time_s"):
        _finite(name, getattr(t, name))


def decode_turn_ack(payload: bytes) -> TurnAck:
    """Decode a :class:`TurnAck` (raises ProtocolError)."""
    ack = decode_frame(_ack_decoder, payload, "turning-tool ack", "ack")
    if ack.telemetry is not None:
        _check_tel(ack.telemetry)
    return ack


def decode_turning_telemetry(payload: bytes) -> TurningTelemetry:
    """Decode and check a turning-tool telemetry frame (raises ProtocolError)."""
    t = decode_frame(_tel_decoder, payload, "turning telemetry", None)
    _check_tel(t)
    return t
