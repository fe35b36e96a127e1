"""The simulated turning tool: a drive fitted to the engine that turns one rotor stage.

:class:`TurningToolSim` is the tool's state machine and physics (no I/O): commands
(``skills.pack.turning``) set a target angle and speed; :meth:`~TurningToolSim.step` moves the
rotor toward it at that speed (trapezoid-free: a gear-reduced drive reaches its speed within a
tick) and tells the environment where the blades are (``SimEnvironment.set_rotor``), so the
cameras, the clearance and the material removal follow the rotor.

Faults (``fault`` key, tests only): ``stall`` stops the rotor; the tool notices that its
motor turns no more (no progress for :data:`STALL_DETECT_S`) and latches ``fault``
(``rotor stalled at ...``) until a ``stop``. ``slip`` makes the rotor slip on the drive by
``value`` rad at the end of every turn: the encoder (the telemetry's ``angle_rad``) does not see
it, only the cameras can. ``lost``: the node drops the tool's liveliness token and stops
answering (``hw_sim.node``).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from typing import Any

import msgspec

from skills.pack import turning as T
from skills.pack.protocol import SCHEMA, ProtocolError

__all__ = ["TurningToolSim", "MAX_SPEED_RAD_S", "STALL_DETECT_S"]

log = logging.getLogger("hw_sim")

MAX_SPEED_RAD_S = math.radians(90.0)  # the drive's top speed at the rotor
STALL_DETECT_S = 0.2  # the tool faults when its rotor has not moved for this long while turning
_SETTLE_RAD = 1e-6
_encode = msgspec.json.Encoder().encode
_encode_mp = msgspec.msgpack.Encoder().encode


class TurningToolSim:
    """One simulated turning tool on the rotor stage ``stage`` (a blade row of the world).

    Args:
        stage: the row it turns (``ipc_r1``).
        env: the pack's ``SimEnvironment`` (its blades are turned with the rotor) or None.
        fault_injection: accept ``fault`` frames.
        publish: ``publish(payload)`` of a msgpack telemetry frame.
        telemetry_hz: telemetry frames per second of simulated time.
    """

    def __init__(
        self,
        stage: str,
        env: Any = None,
        *,
        fault_injection: bool = False,
        publish: Callable[[bytes], None] | None = None,
        telemetry_hz: float = 50.0,
    ) -> None:
        if env is not None:
            env.world.row(stage)  # KeyError naming the rows for a stage the world lacks
        self.stage = stage
        self.env = env
        self.fault_injection = fault_injection
        self.publish = publish or (lambda payload: None)
        self.period_s = 1.0 / float(telemetry_hz)
        self.t_s = 0.0
        self._next_tel_s = 0.0
        self.angle_rad = 0.0  # the encoder
        self.rotor_rad = 0.0  # where the blades really are (differs by the slip)
        self.target_rad = 0.0
        self.speed_rad_s = 0.0
        self.cmd_speed_rad_s = 0.0
        self.state = "idle"
        self.fault = ""
        self.stalled = False
        self.slip_rad = 0.0
        self.lost = False
        self.seq = 0
        self._no_progress_s = 0.0

    # ------------------------------------------------------------------ telemetry
    def telemetry(self) -> T.TurningTelemetry:
        """The tool's state as a telemetry frame."""
        return T.TurningTelemetry(
            schema=SCHEMA,
            seq=self.seq,
            sim_time_s=self.t_s,
            stage=self.stage,
            state=self.state,
            angle_rad=self.angle_rad,
            speed_rad_s=self.speed_rad_s,
            target_rad=self.target_rad,
            fault=self.fault,
        )

    # ------------------------------------------------------------------ physics
    def step(self, dt_s: float) -> None:
        """Advance the tool by ``dt_s`` of simulated time."""
        if dt_s <= 0.0:
            return
        self.t_s += dt_s
        if self.state == "moving":
            err = self.target_rad - self.angle_rad
            if self.stalled:
                self.speed_rad_s = 0.0
                self._no_progress_s += dt_s
                if self._no_progress_s >= STALL_DETECT_S:
                    self.state = "fault"
                    self.fault = f"rotor stalled at {math.degrees(self.angle_rad):.2f} deg (target {math.degrees(self.target_rad):.2f} deg)"
                    log.error("turning tool: %s", self.fault)
            else:
                move = math.copysign(min(abs(err), self.cmd_speed_rad_s * dt_s), err)
                self.angle_rad += move
                self.rotor_rad += move
                self.speed_rad_s = move / dt_s
                if abs(self.target_rad - self.angle_rad) <= _SETTLE_RAD:
                    self.angle_rad = self.target_rad
                    self.rotor_rad -= math.copysign(self.slip_rad, err) if self.slip_rad else 0.0
                    self.speed_rad_s = 0.0
                    self.state = "idle"
            self._apply_to_world()
        if self.t_s + 1e-12 >= self._next_tel_s:
            self._next_tel_s = self.t_s + self.period_s
            self.seq += 1
            if not self.lost:
                self.publish(_encode_mp(self.telemetry()))

    def _apply_to_world(self) -> None:
        if self.env is not None:
            self.env.set_rotor(self.stage, self.rotor_rad)

    # ------------------------------------------------------------------ commands
    def handle(self, name: str, payload: bytes) -> bytes:
        """Decode and carry out one command frame; returns the encoded :class:`TurnAck`
        (never raises for a bad frame: the ack says why it was refused)."""
        try:
            msg = T.decode_turn_command(payload, expected=name)
        except ProtocolError as exc:
            return self._ack(-1, str(exc))
        try:
            self._apply(msg)
        except ProtocolError as exc:
            log.warning("turning tool refused %s (seq %d): %s", name, msg.seq, exc)
            return self._ack(msg.seq, str(exc))
        return self._ack(msg.seq, "", telemetry=isinstance(msg, T.TurnState))

    def _ack(self, seq: int, error: str, telemetry: bool = False) -> bytes:
        return _encode(
            T.TurnAck(
                schema=SCHEMA, seq=seq, ok=not error, error=error, state=self.state, telemetry=self.telemetry() if telemetry else None
            )
        )

    def _apply(self, msg: T.TurnCommand) -> None:
        if isinstance(msg, T.TurnTo | T.TurnBy):
            if self.state == "fault":
                raise ProtocolError(f"the turning tool is in fault ({self.fault}): send stop once the cause is gone")
            if msg.speed_rad_s > MAX_SPEED_RAD_S:
                raise ProtocolError(f"speed {msg.speed_rad_s:.3f} rad/s is above the drive's {MAX_SPEED_RAD_S:.3f} rad/s")
            base = self.target_rad if self.state == "moving" else self.angle_rad
            self.target_rad = msg.angle_rad if isinstance(msg, T.TurnTo) else base + msg.delta_rad
            self.cmd_speed_rad_s = msg.speed_rad_s
            self._no_progress_s = 0.0
            self.state = "moving" if abs(self.target_rad - self.angle_rad) > _SETTLE_RAD else "idle"
        elif isinstance(msg, T.TurnStop):
            if self.state == "fault" and self.stalled:
                raise ProtocolError(f"cannot clear the fault, the rotor is still stalled ({self.fault})")
            self.target_rad = self.angle_rad
            self.speed_rad_s = 0.0
            self.state, self.fault = "idle", ""
        elif isinstance(msg, T.TurnFault):
            if not self.fault_injection:
                raise ProtocolError("fault injection is off (start the pack with --fault-injection)")
            self.inject(msg.kind, msg.value)

    def inject(self, kind: str, value: float = 0.0) -> None:
        """Inject a fault (:data:`skills.pack.turning.TURN_FAULT_KINDS`)."""
        if kind == "stall":
            self.stalled = True
        elif kind == "slip":
            self.slip_rad = float(value)
        elif kind == "lost":
            self.lost = True
        elif kind == "clear":
            self.stalled, self.slip_rad, self.lost = False, 0.0, False
        else:
            raise ProtocolError(f"unknown fault kind {kind!r} (use one of {', '.join(T.TURN_FAULT_KINDS)})")
        log.warning("turning tool: fault %s injected (value %g)", kind, value)
