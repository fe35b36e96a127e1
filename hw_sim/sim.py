"""The simulated pack's state machine and physics, without any transport.

:class:`PackSim` takes command frames (bytes, as they arrive on the wire) and returns Ack
frames (bytes); :meth:`PackSim.advance` moves simulated time forward and hands telemetry and
truth frames to a ``publish(kind, payload)`` callback. ``hw_sim.node`` wires it to Zenoh; tests
and benchmarks may drive it directly. Everything here runs on one thread; time is integer
nanoseconds of simulated time, so a lockstep run is bit-for-bit reproducible.

States (``Telemetry.state``): ``hold`` (motors hold where they are: at start, after the
watchdog, a ``hold`` command or a reset), ``ok`` (tracking setpoints), ``fault`` (a limit was
hit: controlled stop, then the drives are powered off; latched until ``reset`` once the cause
is gone), ``estop`` (the same stop, latched until ``reset``). The watchdog runs on simulated
time; ``docs/protocol.md`` has the whole contract.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from typing import Any

import msgspec
import numpy as np

from hw_sim.as_built import AsBuilt
from hw_sim.motors import DRUM, STALL_TIME_S, Motors, Spindle
from skills.models.arm import Arm
from skills.pack import protocol as P
from skills.world.clearance import ClearanceResult

__all__ = ["PackSim", "FAULT_KINDS"]

log = logging.getLogger("hw_sim")

FAULT_KINDS = P.FAULT_KINDS
_NS = 1_000_000_000
_msgpack = msgspec.msgpack.Encoder()


def _seq_of(payload: bytes) -> int:
    """The ``seq`` of a frame that did not decode, if it can be read at all (else -1)."""
    try:
        d = msgspec.json.decode(payload)
    except Exception:
        return -1
    s = d.get("seq") if isinstance(d, dict) else None
    return s if isinstance(s, int) and not isinstance(s, bool) else -1


class PackSim:
    """One simulated actuation pack: 24 spools, the drum, the spindle, the arm they move.

    Args:
        arm: the robot.
        lockstep: True if time advances only by ``advance`` commands.
        payload_g: payload carried at the TCP besides the end-effector (whose own mass the
            statics always include), g; it sags the arm and loads the cables.
        telemetry_hz: telemetry frames per second of simulated time.
        watchdog_s: hold the arm when no command or heartbeat came for this long (sim time);
            0 disables it.
        shape_hz: minimum rate of the arm shape computation (sim time).
        contact_hz: rate of the world clearance check for ``Truth.contacts`` (sim time; it
            costs a few ms, so it runs less often than the shape).
        feed0_mm: initial drum feed.
        fault_injection: accept ``fault`` frames.
        tracker: also publish the true TCP position as an external tip tracker would
            (``protocol.TrackerSample`` on ``tracker/tip``), for ``onwing characterise``.
        as_built: the arm as built (``hw_sim.as_built``), simulated with the physics the
            controller's model leaves out (``hw_sim.arm_physics``); None: the robot file's
            perfect arm, simulated with the controller's own models.
        env: a ``hw_sim.environment.SimEnvironment`` (cameras, material removal) or None.
        publish: ``publish(kind, payload)`` with kind ``telemetry`` or ``truth``.
    """

    def __init__(
        self,
        arm: Arm,
        *,
        lockstep: bool = True,
        payload_g: float = 0.0,
        telemetry_hz: float = 500.0,
        watchdog_s: float = 0.2,
        shape_hz: float = 50.0,
        contact_hz: float = 10.0,
        feed0_mm: float = 0.0,
        fault_injection: bool = False,
        tracker: bool = False,
        env: Any = None,
        publish: Callable[[str, bytes], None] | None = None,
        as_built: AsBuilt | None = None,
    ) -> None:
        from hw_sim.shape import ShapeModel, TrueShapeModel  # the one place the arm models enter

        if not 0.0 <= feed0_mm <= arm.total_length_mm:
            raise ValueError(f"initial feed {feed0_mm} mm outside 0..{arm.total_length_mm:g} mm")
        if telemetry_hz <= 0 or shape_hz <= 0:
            raise ValueError("telemetry and shape rates must be positive")
        self.arm = arm
        self.lockstep = lockstep
        if not 0.0 <= payload_g <= 10.0 * arm.payload_max_g:
            raise ValueError(f"payload {payload_g} g outside 0..{10.0 * arm.payload_max_g:g} g")
        self.payload_g = float(payload_g)
        self.period_ns = max(1, round(_NS / telemetry_hz))
        self.shape_period_ns = max(1, round(_NS / shape_hz))
        self.watchdog_ns = round(watchdog_s * _NS)
        self.fault_injection = fault_injection
        self.tracker = tracker
        self.tracker_seq = 0
        self.env = env
        self.env_lock = threading.Lock()  # held while the blades change (cutting) or are rendered
        self.publish = publish or (lambda kind, payload: None)
        self.as_built = as_built
        self.model: ShapeModel | TrueShapeModel = (
            ShapeModel(arm, self.payload_g) if as_built is None else TrueShapeModel(arm, as_built, self.payload_g)
        )
        # the arm starts at rest at its feed: coiled behind the exit, straight out of it
        self.motors = Motors(arm, feed0_mm, self.model.rest_spools(feed0_mm))
        if as_built is not None:
            self.motors.backlash_mm = float(as_built.drum_backlash_rad * as_built.coil_radius_mm)
        self.spindle = Spindle(arm)
        self.t_ns = 0
        self.state = "hold"
        self.faults: list[str] = []
        self.estop_reason = ""  # the text of the e-stop that latched the pack (telemetry.estop_reason)
        self.last_cmd_seq = -1
        self.last_feed_ns = 0
        self.watchdog_ok = False  # nothing has spoken to the pack yet
        self.tel_seq = 0
        self.truth_seq = 0
        self.contacts: list[str] = []
        # injected faults
        self.snapped = np.zeros(P.N_CABLES, dtype=bool)
        self.tension_offset = np.zeros(P.N_CABLES)
        self.stall_until: dict[int, int] = {}
        self.over_until: dict[int, int] = {}
        self.freeze_until = -1
        self.drop_until = -1
        self._frozen: bytes | None = None
        self.shape = self.model.compute(self.motors.true_spools_mm(), self.motors.feed_out_mm)
        self._last_shape_ns = 0
        self._last_env_ns = 0
        self._last_contact_ns = -(2**62)
        self.contact_period_ns = round(_NS / contact_hz)
        self.stats_shape_s = 0.0

    # ------------------------------------------------------------------ telemetry
    @property
    def sim_time_s(self) -> float:
        """Simulated time, s."""
        return self.t_ns / _NS

    def tension_n(self) -> np.ndarray:
        """Cable tensions as a load cell reads them (model, plus injected faults)."""
        t = self.shape.tension_n + self.tension_offset
        return np.where(self.snapped, 0.0, t)

    def telemetry(self, seq: int | None = None) -> P.Telemetry:
        """The current state as a telemetry frame (does not advance the sequence number).

        Args:
            seq: the frame's seq; default: that of the last frame published (what the
                snapshot in an Ack repeats or updates).
        """
        m = self.motors
        meas = m.measured()
        ferr = m.ref - meas
        return P.Telemetry(
            schema=P.SCHEMA,
            seq=max(self.tel_seq - 1, 0) if seq is None else seq,
            sim_time_s=self.sim_time_s,
            state=self.state,
            faults=list(self.faults),
            spool_pos_mm=meas[:24].tolist(),
            spool_vel_mm_s=m.vel[:24].tolist(),
            spool_err_mm=ferr[:24].tolist(),
            tension_n=self.tension_n().tolist(),
            drum_feed_mm=float(meas[DRUM]),
            drum_vel_mm_s=float(m.vel[DRUM]),
            spindle_rpm=float(self.spindle.rpm),
            spindle_on=self.spindle.on,
            watchdog_ok=self.watchdog_ok,
            last_cmd_seq=self.last_cmd_seq,
            estop_reason=self.estop_reason if self.state == "estop" else "",
        )

    def truth(self) -> P.Truth:
        """The simulation's ground truth for the current shape."""
        s = self.shape
        return P.Truth(
            schema=P.SCHEMA,
            seq=self.truth_seq,
            sim_time_s=self.sim_time_s,
            q_rad=s.q_true.reshape(-1).tolist(),
            backbone_mm=s.backbone_mm.reshape(-1).tolist(),
            tip_pose=s.tip_pose.reshape(-1).tolist(),
            payload_g=self.payload_g,
            feed_mm=s.feed_mm,
            tcp_pose=s.tcp_pose.reshape(-1).tolist(),
            contacts=list(self.contacts),
        )

    def _publish_telemetry(self) -> None:
        t = self.t_ns
        if t < self.drop_until:
            self.tel_seq += 1
            return
        if t < self.freeze_until and self._frozen is not None:
            self.publish("telemetry", self._frozen)
            self.tel_seq += 1
            return
        frame = _msgpack.encode(self.telemetry(self.tel_seq))
        self._frozen = frame
        self.publish("telemetry", frame)
        self.tel_seq += 1

    # ------------------------------------------------------------------ time
    def advance(self, dt_s: float, *, shape_at_end: bool = True) -> None:
        """Advance simulated time by ``dt_s``: motor substeps at the telemetry period, a
        telemetry frame at every period boundary, the arm shape at the end (if
        ``shape_at_end``) and at least at the shape rate."""
        end = self.t_ns + max(1, round(dt_s * _NS))
        P_ns = self.period_ns
        while self.t_ns < end:
            nxt = (self.t_ns // P_ns + 1) * P_ns
            t1 = min(nxt, end)
            dt = (t1 - self.t_ns) / _NS
            self.motors.step(dt)
            self.spindle.step(dt)
            self.t_ns = t1
            self._expire_injections()
            self._check_motor_faults()
            self._check_watchdog()
            if t1 - self._last_shape_ns >= self.shape_period_ns or (shape_at_end and t1 == end):
                self._update_shape()
            if t1 == nxt:
                self._publish_telemetry()

    def _update_shape(self) -> None:
        c0 = time.process_time()
        m = self.motors
        self._last_shape_ns = self.t_ns
        try:
            self.shape = self.model.compute(m.true_spools_mm(), m.feed_out_mm)
            faults = list(self.shape.faults)
        except Exception as exc:  # e.g. spools outside the reachable set: the arm model has no answer
            faults = [f"arm model: {exc} (spools at {np.round(m.true_spools_mm(), 2).tolist()} mm)"]
        tens = self.tension_n()
        lim = self.arm.cable.tension_limit_n
        if np.any(self.tension_offset > 0):
            faults = [f for f in faults if not f.startswith("cable ")]
            faults += [f"cable {int(i)}: tension {tens[i]:.1f} N exceeds the limit of {lim:g} N" for i in np.flatnonzero(tens > lim)]
        faults += [f"cable {int(i)}: snapped (tension reads 0 N)" for i in np.flatnonzero(self.snapped)]
        if faults:
            self._fault(faults)
        if self.env is not None:
            dt_env = (self.t_ns - self._last_env_ns) / _NS
            self._last_env_ns = self.t_ns
            # every shape: the environment follows the cutter even with the spindle stopped;
            # only a turning cutter changes the blades, and only then may a capture (which
            # reads them) make the loop wait
            if self.spindle.rpm > 0.0:
                with self.env_lock:
                    self.env.step(self.shape.tcp_pose, self.spindle.rpm, dt_env)
            else:
                self.env.step(self.shape.tcp_pose, 0.0, dt_env)
            if self.t_ns - self._last_contact_ns >= self.contact_period_ns:
                self._last_contact_ns = self.t_ns
                try:
                    res = self.env.clearance(self.shape.backbone_mm)
                    self.contacts = _contact_strings(res)
                except Exception as exc:  # the environment's problem must not stop the pack
                    log.warning("clearance check failed: %s", exc)
        self.publish("truth", _msgpack.encode(self.truth()))
        self.truth_seq += 1
        if self.tracker:
            tcp = self.shape.tcp_pose[:3, 3]
            sample = P.TrackerSample(
                schema=P.SCHEMA, seq=self.tracker_seq, time_s=self.sim_time_s, tip_mm=[float(v) for v in tcp], source="hw_sim truth (TCP)"
            )
            self.publish("tracker", _msgpack.encode(sample))
            self.tracker_seq += 1
        self.stats_shape_s += time.process_time() - c0

    def _check_motor_faults(self) -> None:
        if self.state in ("fault", "estop") and self.faults:
            return
        f = self.motors.faults()
        if self.spindle.stall_time >= STALL_TIME_S:
            f.append(f"spindle: stalled (on at {self.spindle.target_rpm:.0f} rpm, not turning for {self.spindle.stall_time:.2f} s)")
        if f:
            self._fault(f)

    def _fault(self, reasons: list[str]) -> None:
        have = {_fault_key(f) for f in self.faults}
        new = [r for r in reasons if _fault_key(r) not in have]
        if not new:
            return
        self.faults.extend(new)
        for r in new:
            log.error("fault: %s", r)
        if self.state != "estop":
            self.state = "fault"
        self.motors.stop(brake=True)
        self.spindle.command(False, 0.0)

    def _check_watchdog(self) -> None:
        if self.watchdog_ns <= 0 or not self.watchdog_ok:
            return
        if self.t_ns - self.last_feed_ns > self.watchdog_ns:
            self.watchdog_ok = False
            log.warning("watchdog: no command or heartbeat for %.0f ms: holding the arm, spindle off", self.watchdog_ns / 1e6)
            if self.state == "ok":
                self.state = "hold"
                self.motors.stop()
            self.spindle.command(False, 0.0)

    def _expire_injections(self) -> None:
        t = self.t_ns
        if self.stall_until:
            for i, until in list(self.stall_until.items()):
                if 0 <= until <= t:
                    self._set_stall(i, False)
                    del self.stall_until[i]
        if self.over_until:
            for i, until in list(self.over_until.items()):
                if 0 <= until <= t:
                    self.tension_offset[i] = 0.0
                    del self.over_until[i]

    def _set_stall(self, i: int, on: bool) -> None:
        if i == 25:
            self.spindle.stalled = on
            self.spindle.stall_time = 0.0
            return
        self.motors.stalled[i] = on
        self.motors.wake()

    # ------------------------------------------------------------------ commands
    def handle(self, name: str, payload: bytes) -> bytes:
        """Decode, check and carry out one command frame; returns the encoded Ack.

        Never raises for a bad frame: the Ack says why it was refused, and the state is kept.
        """
        try:
            msg = P.decode_command(payload, expected=name)
        except P.ProtocolError as exc:
            return self._refuse(name, _seq_of(payload), str(exc))
        try:
            return self._apply(name, msg)
        except P.ProtocolError as exc:
            return self._refuse(name, msg.seq, str(exc))

    def _refuse(self, name: str, seq: int, why: str) -> bytes:
        log.warning("refused %s (seq %d): %s", name, seq, why)
        return P.encode(P.Ack(schema=P.SCHEMA, seq=seq, ok=False, error=why, sim_time_s=self.sim_time_s, state=self.state))

    def _ack(self, seq: int, telemetry: bool = False, feed: bool = True) -> bytes:
        if feed:
            self._feed_watchdog(seq)
        return P.encode(
            P.Ack(
                schema=P.SCHEMA,
                seq=seq,
                ok=True,
                error="",
                sim_time_s=self.sim_time_s,
                state=self.state,
                telemetry=self.telemetry() if telemetry else None,
            )
        )

    def _feed_watchdog(self, seq: int) -> None:
        self.last_feed_ns = self.t_ns
        self.watchdog_ok = True
        self.last_cmd_seq = seq

    def _latched(self) -> str:
        why = "; ".join(self.faults) if self.faults else "e-stop"
        return f"the pack is in {self.state} ({why}): send reset once the cause is gone"

    def _apply(self, name: str, msg: P.Command) -> bytes:
        if isinstance(msg, P.Setpoint):
            self._setpoint(msg.spools_mm, msg.drum_feed_mm)
            return self._ack(msg.seq)
        if isinstance(msg, P.Spindle):
            mx = self.spindle.max_rpm
            if not 0.0 <= msg.rpm <= mx:
                raise P.ProtocolError(f"rpm = {msg.rpm:g} is outside 0..{mx:g}")
            if msg.on and self.state in ("fault", "estop"):
                raise P.ProtocolError(self._latched())
            self.spindle.command(msg.on, msg.rpm)
            return self._ack(msg.seq)
        if isinstance(msg, P.Hold):
            self.motors.stop()
            self.spindle.command(False, 0.0)
            if self.state == "ok":
                self.state = "hold"
            return self._ack(msg.seq)
        if isinstance(msg, P.EStop):
            log.error("e-stop%s", f": {msg.reason}" if msg.reason else "")
            if self.state != "estop" or not self.estop_reason:  # the first e-stop's reason stands while latched
                self.estop_reason = _reason_text(msg.reason)
            self.state = "estop"
            self.motors.stop(brake=True)
            self.spindle.command(False, 0.0)
            return self._ack(msg.seq)
        if isinstance(msg, P.Reset):
            if self.state not in ("fault", "estop"):
                return self._ack(msg.seq)
            remaining = self._causes()
            if remaining:
                raise P.ProtocolError("cannot reset, the cause is still there: " + "; ".join(remaining))
            log.info("reset from %s (%s)", self.state, "; ".join(self.faults) or "e-stop")
            self.faults.clear()
            self.estop_reason = ""
            self.motors.stall_time[:] = 0.0
            self.motors.hold_here()
            self.state = "hold"
            return self._ack(msg.seq)
        if isinstance(msg, P.Heartbeat):
            return self._ack(msg.seq)
        if isinstance(msg, P.StateQuery):
            return self._ack(msg.seq, telemetry=True, feed=False)
        if isinstance(msg, P.Advance):
            if not self.lockstep:
                raise P.ProtocolError("advance is for the lockstep clock only; this pack runs on its own clock")
            if msg.spools_mm is not None and msg.drum_feed_mm is not None:
                # the tick's setpoint rides on the advance: the same checks, and a refusal refuses
                # the whole advance (nothing changes, time does not move)
                self._setpoint(msg.spools_mm, msg.drum_feed_mm)
                self._feed_watchdog(msg.seq)
            elif msg.heartbeat:
                self._feed_watchdog(msg.seq)
            self.advance(msg.dt_s)
            return self._ack(msg.seq, telemetry=True, feed=False)
        if isinstance(msg, P.FaultInject):
            if not self.fault_injection:
                raise P.ProtocolError("fault injection is off (start the pack with --fault-injection)")
            self._inject(msg)
            return self._ack(msg.seq, feed=False)
        raise P.ProtocolError(f"unknown command {name!r}")  # pragma: no cover (decode_command rejects it)

    def _setpoint(self, spools_mm: list[float], drum_feed_mm: float) -> None:
        """Check and apply position targets (``setpoint``, or the setpoint an ``advance`` carries)."""
        if self.state in ("fault", "estop"):
            raise P.ProtocolError(self._latched())
        arm = self.arm
        sp = np.asarray(spools_mm, dtype=float)
        stroke = arm.spool.stroke_mm
        bad = np.flatnonzero(np.abs(sp) > stroke)
        if bad.size:
            i = int(bad[0])
            raise P.ProtocolError(f"spools_mm[{i}] = {sp[i]:g} mm is beyond the spool stroke of +-{stroke:g} mm")
        if not 0.0 <= drum_feed_mm <= arm.total_length_mm:
            raise P.ProtocolError(f"drum_feed_mm = {drum_feed_mm:g} mm is outside 0..{arm.total_length_mm:g} mm (the arm's length)")
        self.motors.set_targets(sp, drum_feed_mm)
        self.state = "ok"

    def _causes(self) -> list[str]:
        """Fault causes that are still present (a reset is refused while there are any)."""
        out = [f"cable {int(i)} is snapped: replace it" for i in np.flatnonzero(self.snapped)]
        out += [f"{'spool ' + str(i) if i < 24 else 'the drum'} is stalled" for i in np.flatnonzero(self.motors.stalled)]
        out += ["the spindle is stalled"] if self.spindle.stalled else []
        lim = self.arm.cable.tension_limit_n
        tens = self.tension_n()
        out += [f"cable {int(i)}: tension {tens[i]:.1f} N is over {lim:g} N" for i in np.flatnonzero(tens > lim)]
        m = self.motors
        out += [f"spool {i} is beyond its stroke" for i in np.flatnonzero((m.pos < m.lower - 1e-6) | (m.pos > m.upper + 1e-6))]
        out += [f for f in self.shape.faults if "joint limit" in f]
        return out

    def _inject(self, msg: P.FaultInject) -> None:
        kind, i = msg.kind, msg.index
        until = self.t_ns + round(msg.duration_s * _NS) if msg.duration_s > 0 else -1
        if kind not in FAULT_KINDS:
            raise P.ProtocolError(f"unknown fault kind {kind!r}: use one of {', '.join(FAULT_KINDS)}")
        if kind == "stall" and not 0 <= i < P.N_MOTORS:
            raise P.ProtocolError(f"motor index {i} out of range 0..{P.N_MOTORS - 1} (spools 0..23, drum 24, spindle 25)")
        if kind == "encoder_jump" and not 0 <= i < 25:
            raise P.ProtocolError(f"motor index {i} out of range 0..24 (spools 0..23, drum 24)")
        if kind in ("snap_cable", "over_tension") and not 0 <= i < P.N_CABLES:
            raise P.ProtocolError(f"cable index {i} out of range 0..{P.N_CABLES - 1}")
        if kind == "restore_blades":
            self._restore_blades()
            return
        log.warning("fault injection: %s index %d value %g duration %g s", kind, i, msg.value, msg.duration_s)
        self._apply_injection(kind, i, msg.value, until)
        self.motors.wake()

    def _restore_blades(self) -> None:
        if self.env is None:
            raise P.ProtocolError("restore_blades: this pack has no world (start it with --world)")
        if self.spindle.on or self.spindle.rpm > 0.0:
            raise P.ProtocolError("restore_blades: the spindle is running; switch it off and wait until it has stopped")
        with self.env_lock:
            n = self.env.restore_blades()
        log.warning("test control: %d simulated blade(s) restored as built (their cuts forgotten)", n)

    def _apply_injection(self, kind: str, i: int, value: float, until: int) -> None:
        if kind == "stall":
            self._set_stall(i, True)
            self.stall_until[i] = until
        elif kind == "encoder_jump":
            self.motors.enc_offset[i] += value
        elif kind == "snap_cable":
            self.snapped[i] = True
            self._fault([f"cable {i}: snapped (tension reads 0 N)"])
        elif kind == "over_tension":
            self.tension_offset[i] += value
            self.over_until[i] = until
            tens = self.tension_n()
            lim = self.arm.cable.tension_limit_n
            if tens[i] > lim:
                self._fault([f"cable {i}: tension {tens[i]:.1f} N exceeds the limit of {lim:g} N"])
        elif kind == "freeze_telemetry":
            self.freeze_until = until if until >= 0 else 2**62
        elif kind == "drop_telemetry":
            self.drop_until = until if until >= 0 else 2**62
        elif kind == "clear":
            self.motors.stalled[:] = False
            self.spindle.stalled = False
            self.spindle.stall_time = 0.0
            self.stall_until.clear()
            self.motors.enc_offset[:] = 0.0
            self.snapped[:] = False
            self.tension_offset[:] = 0.0
            self.over_until.clear()
            self.freeze_until = self.drop_until = -1


#: longest e-stop reason the telemetry repeats, characters
ESTOP_REASON_MAX = 200


def _reason_text(reason: str) -> str:
    """An e-stop's reason as telemetry carries it: one line, at most ``ESTOP_REASON_MAX`` characters."""
    text = " ".join(str(reason).split())
    return text if len(text) <= ESTOP_REASON_MAX else text[: ESTOP_REASON_MAX - 3] + "..."


def _fault_key(reason: str) -> str:
    """What a fault is about ("cable 6: tension", "spool 3: following"): one entry per cause."""
    return " ".join(reason.split()[:3])


def _contact_strings(res: ClearanceResult) -> list[str]:
    """Contacts from the environment's clearance check, as 'section N: surface (d mm)' strings."""
    return [f"section {c.section}: {c.surface} ({c.distance_mm:.2f} mm)" for c in res.contacts]
