"""An in-process turning tool for tests that run skills on a :class:`tests.support.fakes.SimFakeLink`:
:class:`SimTurningLink` speaks the turning-tool protocol (``skills.pack.turning``, encoded and
decoded as over Zenoh) to a ``hw_sim.turning_tool.TurningToolSim`` that turns the fake pack's
world and is stepped with the fake pack's clock."""

from __future__ import annotations

from typing import Any

import msgspec

from hw_sim.turning_tool import TurningToolSim
from skills.pack import turning as T
from skills.pack.link import LinkError
from skills.pack.protocol import SCHEMA

__all__ = ["SimTurningLink", "attach_turning"]

_enc = msgspec.json.Encoder().encode


class SimTurningLink:
    """A ``TurningLinkLike`` over a :class:`TurningToolSim` (telemetry taken as it is published)."""

    def __init__(self, tool: TurningToolSim) -> None:
        self.tool = tool
        self._latest: T.TurningTelemetry | None = None
        self.commands: list[str] = []
        self.seq = 0
        tool.publish = self._on_publish

    def _on_publish(self, payload: bytes) -> None:
        self._latest = T.decode_turning_telemetry(payload)

    def alive(self) -> bool:
        return not self.tool.lost

    def latest(self) -> T.TurningTelemetry | None:
        return self._latest

    def _cmd(self, name: str, msg: Any) -> T.TurnAck:
        if self.tool.lost:
            raise LinkError(f"turning tool {name} not sent: turning tool lost (its liveliness token is absent)")
        self.commands.append(name)
        return T.decode_turn_ack(self.tool.handle(name, _enc(msg)))

    def turn_to(self, angle_rad: float, speed_rad_s: float) -> T.TurnAck:
        self.seq += 1
        return self._cmd("turn_to", T.TurnTo(schema=SCHEMA, seq=self.seq, angle_rad=angle_rad, speed_rad_s=speed_rad_s))

    def turn_by(self, delta_rad: float, speed_rad_s: float) -> T.TurnAck:
        self.seq += 1
        return self._cmd("turn_by", T.TurnBy(schema=SCHEMA, seq=self.seq, delta_rad=delta_rad, speed_rad_s=speed_rad_s))

    def stop(self) -> T.TurnAck:
        self.seq += 1
        return self._cmd("stop", T.TurnStop(schema=SCHEMA, seq=self.seq))


def attach_turning(link: Any, stage: str = "ipc_r1") -> SimTurningLink:
    """A turning tool on ``stage`` of a SimFakeLink's world, stepped by the link's ``advance``."""
    tool = TurningToolSim(stage, link.env, fault_injection=True)
    tl = SimTurningLink(tool)
    step = link.advance

    def advance(dt_s: float) -> None:
        step(dt_s)
        tool.step(dt_s)

    link.advance = advance
    tool.step(1e-3)  # the first telemetry frame
    return tl
