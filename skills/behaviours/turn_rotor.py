"""The ``turn_rotor`` skill: turn the engine's rotor stage with the turning tool, to a blade or by an angle.

The interlock lives here (:func:`envelope_intrusion_mm`): the rotor is never commanded while
any part of the arm is inside the stage's clearance envelope (``skills.world.rotor.stage_envelope``);
the arm stands off first. :class:`RotorMove` is the turn itself (command, follow the tool's
telemetry, settle, fail on a lost or faulted tool), shared with ``survey``.
"""

from __future__ import annotations

import contextlib
import math
from typing import Any

import numpy as np
import py_trees

from skills.behaviours.base import Skill
from skills.behaviours.motion import FEED_KEY, Q_KEY, Report
from skills.behaviours.registry import Param, Result, register
from skills.models.arm import Arm
from skills.models.insertion import config_from_spools, exposed_backbone, tcp_pose_base
from skills.pack.link import LinkError, PackLinkLike, TurningLinkLike
from skills.world.model import World
from skills.world.rotor import angle_for_blade, blade_at_station, stage_envelope, turned

__all__ = ["TurnRotor", "RotorMove", "ROTOR_KEY", "envelope_intrusion_mm", "arm_state", "rotor_world"]

ROTOR_KEY = "rotor"
ROTOR_FIELDS = ("stage", "angle_rad", "angle_deg", "blade", "offset_deg")


def arm_state(bb: Any, link: PackLinkLike | None, arm: Arm) -> tuple[np.ndarray, float] | None:
    """The arm's configuration and feed: the motion skills' last command on the blackboard, else
    the pack's telemetry (spools and drum); None when neither is known."""
    if bb.exists(FEED_KEY) and bb.get(FEED_KEY) is not None and bb.exists(Q_KEY) and bb.get(Q_KEY) is not None:
        return np.asarray(bb.get(Q_KEY), dtype=float), float(bb.get(FEED_KEY))
    tel = link.latest() if link is not None else None
    if tel is None:
        return None
    feed = float(tel.drum_feed_mm)
    return config_from_spools(arm, np.asarray(tel.spool_pos_mm, dtype=float), feed), feed


def envelope_intrusion_mm(arm: Arm, world: World, q: np.ndarray, feed_mm: float, stage: str, margin_mm: float) -> float:
    """How far the arm (its exposed body, each point with its section's radius, and the cutter)
    reaches into the stage's clearance envelope, mm; <= 0: clear of it."""
    env = stage_envelope(world, stage, margin_mm)
    pts, radii, _sec = exposed_backbone(arm, q, feed_mm)
    tcp = tcp_pose_base(arm, q, feed_mm)[:3, 3]
    allp = world.to_engine(np.vstack([pts, tcp[None, :]]))
    allr = np.concatenate([radii, [0.5 * arm.end_effector.cutter_diameter_mm]])
    return env.depth_mm(allp, allr)


def rotor_world(world: World, stage: str, turning: TurningLinkLike | None) -> World:
    """The world model with the stage where the turning tool's telemetry says the rotor is."""
    tel = turning.latest() if turning is not None else None
    return world if tel is None else turned(world, stage, float(tel.angle_rad))


class RotorMove:
    """One turn of the rotor to ``target_rad``: send it, follow the telemetry until the tool is
    idle within ``tolerance_rad`` of it; :meth:`poll` says running (None), done ("") or why it failed."""

    def __init__(
        self, turning: TurningLinkLike, target_rad: float, speed_rad_s: float, tolerance_rad: float, timeout_s: float, now: float
    ) -> None:
        self.turning = turning
        self.target_rad = float(target_rad)
        self.tolerance_rad = float(tolerance_rad)
        self.deadline = now + float(timeout_s)
        self.timeout_s = float(timeout_s)
        self.error = ""
        self.sent_at_seq = -1
        try:
            tel = turning.latest()
            self.sent_at_seq = tel.seq if tel is not None else -1
            ack = turning.turn_to(self.target_rad, float(speed_rad_s))
            if not ack.ok:
                self.error = f"the turning tool refused the turn: {ack.error}"
        except LinkError as exc:
            self.error = str(exc)

    def poll(self, now: float) -> str | None:
        """None while turning; "" when the rotor is at its target; else the reason it is not."""
        if self.error:
            return self.error
        if not self.turning.alive():
            return "turning tool lost: its liveliness token went during the turn"
        tel = self.turning.latest()
        if tel is not None and tel.seq > self.sent_at_seq:
            if tel.state == "fault":
                return f"turning tool fault: {tel.fault or 'no reason given'}"
            if tel.state == "idle" and abs(float(tel.angle_rad) - self.target_rad) <= self.tolerance_rad:
                return ""
        if now > self.deadline:
            at = "no telemetry" if tel is None else f"at {math.degrees(float(tel.angle_rad)):.2f} deg ({tel.state})"
            return f"the rotor did not reach {math.degrees(self.target_rad):.2f} deg within {self.timeout_s:g} s ({at})"
        return None

    def abort(self) -> None:
        """Stop the rotor where it is (a halted turn)."""
        with contextlib.suppress(LinkError):
            self.turning.stop()


_STAGE = Param("stage", str, "the rotor stage the turning tool turns, a blade row of the world", default="ipc_r1")
_DATUM = Param("datum_index", int, "the blade at the arm when the tool reads 0 (the datum blade)", default=0, minimum=0, maximum=400)
_SPEED = Param("speed_deg_s", float, "turning speed, deg/s", unit="deg/s", default=30.0, minimum=0.1, maximum=90.0)
_MARGIN = Param(
    "envelope_margin_mm",
    float,
    "the stage's clearance envelope: its blades' swept volume widened by this, mm (the arm must be out of it)",
    unit="mm",
    default=5.0,
    minimum=0.0,
    maximum=100.0,
)


@register(
    "turn_rotor",
    params=(
        _STAGE,
        Param("blade", str, "turn this blade (<row>/<index>) to the arm", default="", names="blade"),
        Param(
            "angle_deg",
            float,
            "or: turn the rotor to this angle, deg (0: the datum blade at the arm)",
            unit="deg",
            default=None,
            minimum=-3600.0,
            maximum=3600.0,
        ),
        Param("by_deg", float, "or: turn the rotor by this angle, deg", unit="deg", default=None, minimum=-3600.0, maximum=3600.0),
        _DATUM,
        _SPEED,
        Param(
            "tolerance_deg", float, "at the target when the tool is within this, deg", unit="deg", default=0.01, minimum=0.0001, maximum=1.0
        ),
        Param(
            "timeout_s",
            float,
            "fail if the rotor is not there within this, s (mission time)",
            unit="s",
            default=60.0,
            minimum=0.1,
            maximum=3600.0,
        ),
        _MARGIN,
    ),
    writes=(ROTOR_KEY,),
    fields={ROTOR_KEY: ROTOR_FIELDS},
    example={"turn_rotor": {"blade": "ipc_r1/05"}},
    results=(
        Result(ROTOR_KEY, "rotor", "rotor {stage} at {angle_deg:.2f} deg, blade {blade} at the arm", ("stage", "angle_deg", "blade")),
    ),
)
class TurnRotor(Skill):
    """Turn the rotor stage with the turning tool: a blade to the arm, to an angle, or by an angle.

    Refuses to turn while the arm is inside the stage's clearance envelope (the interlock):
    the arm stands off first. Reads: ``q_cmd``, ``feed_cmd_mm`` (or the pack's telemetry) for the
    interlock; the turning tool's telemetry. Writes: ``rotor`` {stage, angle_rad, angle_deg,
    blade (at the arm), offset_deg}. Fails: no turning tool, the arm in the envelope (how far),
    the tool lost, faulted (stall) or refusing, or the rotor not there within ``timeout_s``.
    Halted while turning: the rotor stops.
    """

    def __init__(self, name: str, **params: Any) -> None:
        super().__init__(name, **params)
        for k in (FEED_KEY, Q_KEY):
            self.bb.register_key(key=k, access=py_trees.common.Access.READ)
        self._move: RotorMove | None = None
        self._err = ""

    def setup(self, **kwargs: Any) -> None:
        super().setup(**kwargs)
        self.turning: TurningLinkLike | None = kwargs.get("turning")

    def _target_rad(self) -> float:
        p = self.params
        given = [k for k in ("blade", "angle_deg", "by_deg") if p.get(k) not in (None, "")]
        if len(given) != 1:
            raise ValueError(f"give exactly one of blade, angle_deg, by_deg (given: {', '.join(given) or 'none'})")
        stage = str(p["stage"])
        if given[0] == "blade":
            row, k = self.world.blade(str(p["blade"]))
            if row.name != stage:
                raise ValueError(f"blade {p['blade']} is not on stage {stage}")
            tel = self.turning.latest()
            here = float(tel.angle_rad) if tel is not None else 0.0
            a = angle_for_blade(self.world, stage, k, int(p["datum_index"]))
            return here + math.remainder(a - here, 2.0 * math.pi)  # the shorter way round
        if given[0] == "angle_deg":
            return math.radians(float(p["angle_deg"]))
        tel = self.turning.latest()
        return (float(tel.angle_rad) if tel is not None else 0.0) + math.radians(float(p["by_deg"]))

    def initialise(self) -> None:
        self.failure_reason = ""
        self._err = ""
        self._move = None
        p = self.params
        if self.turning is None:
            self._err = "no turning tool: the mission needs one (turning_tool: in the mission file) to turn the rotor"
            return
        if self.world is None or self.arm is None:
            self._err = "no world or arm model: the interlock needs both to know where the arm is against the stage"
            return
        self._err = interlock_reason(self.bb, self.link, self.arm, self.world, str(p["stage"]), float(p["envelope_margin_mm"]))
        if self._err:
            return
        try:
            target = self._target_rad()
        except (KeyError, ValueError) as exc:
            self._err = str(exc.args[0]) if exc.args else str(exc)
            return
        self._move = RotorMove(
            self.turning,
            target,
            math.radians(float(p["speed_deg_s"])),
            math.radians(float(p["tolerance_deg"])),
            float(p["timeout_s"]),
            self.now(),
        )

    def update(self) -> py_trees.common.Status:
        if self._err:
            return self.fail(self._err)
        assert self._move is not None
        why = self._move.poll(self.now())
        if why is None:
            tel = self.turning.latest() if self.turning is not None else None
            self.feedback_message = f"turning to {math.degrees(self._move.target_rad):.2f} deg" + (
                f" (at {math.degrees(float(tel.angle_rad)):.2f})" if tel is not None else ""
            )
            return py_trees.common.Status.RUNNING
        if why:
            return self.fail(why)
        stage = str(self.params["stage"])
        k, off = blade_at_station(self.world, stage, self._move.target_rad, int(self.params["datum_index"]))
        row = self.world.row(stage)
        self.bb.set(
            ROTOR_KEY,
            Report(
                stage=stage,
                angle_rad=self._move.target_rad,
                angle_deg=math.degrees(self._move.target_rad),
                blade=row.blade_name(k),
                offset_deg=math.degrees(off),
            ),
        )
        self.feedback_message = f"rotor at {math.degrees(self._move.target_rad):.2f} deg, blade {row.blade_name(k)} at the arm"
        return py_trees.common.Status.SUCCESS

    def terminate(self, new_status: py_trees.common.Status) -> None:
        if self._move is not None and new_status == py_trees.common.Status.INVALID:
            self._move.abort()
        self._move = None


def interlock_reason(bb: Any, link: PackLinkLike | None, arm: Arm, world: World, stage: str, margin_mm: float) -> str:
    """Why the rotor may not turn now ("" when it may): the arm's position unknown, or the arm
    inside the stage's clearance envelope (by how much)."""
    st = arm_state(bb, link, arm)
    if st is None:
        return "interlock: where the arm is is not known (no motion command and no pack telemetry yet): the rotor is not turned"
    q, feed = st
    depth = envelope_intrusion_mm(arm, world, q, feed, stage, margin_mm)
    if depth > 0.0:
        return (
            f"interlock: the arm reaches {depth:.1f} mm into stage {stage}'s clearance envelope "
            f"(its blades' swept volume + {margin_mm:g} mm): stand the arm off before turning the rotor"
        )
    return ""
