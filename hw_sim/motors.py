"""The pack's motors: the spool position loops (two per section: 24 for the shipped 12-section
arm) and the drum (vectorised), and the spindle.

Pure numpy, no I/O. One :class:`Motors` holds one position axis per spool and the drum after
them (the shipped arm: index 0..23 the spools, 24 the drum; :attr:`Motors.drum` is the drum's
index for any arm) and steps them all at once:

- a reference generator drives each axis' reference toward its target within the axis'
  speed and acceleration limits (trapezoidal profile, no overshoot);
- the servo follows the reference with a first-order lag closed on the *measured* position
  (time constant ``SERVO_TAU_S``), which gives a following error proportional to speed, as a
  position loop with velocity gain 1/tau does; an encoder offset (a jumped encoder) therefore
  moves the true axis, not the measured one;
- encoders quantise: spool encoder resolution and the drum's 0.5 um of feed per motor step
  (the drum encoder sits on the motor, before the 236:1 gear);
- the drum's gear backlash is a dead band between the motor-side feed and the true feed
  (``backlash_rad * coil_radius_mm`` wide), invisible to the encoder;
- a stalled axis does not move; stall and following-error detection feed the pack's faults.

The spindle accelerates linearly to its target speed (``spindle_max_rpm / spindle_spinup_s``
rpm/s) and stops the same way.
"""

from __future__ import annotations

import numpy as np

from skills.models.arm import Arm

__all__ = ["Motors", "Spindle", "N_AXES", "DRUM", "SERVO_TAU_S", "STALL_TIME_S", "MOTOR_SPEED_FACTOR"]

#: axes and the drum's index of the shipped 12-section arm (:attr:`Motors.n_axes`, :attr:`Motors.drum` for any arm)
N_AXES = 25
DRUM = 24
#: Servo lag of the spool loops and of the drum loop (s). CHOICE: a stiff position loop.
SPOOL_TAU_S = 0.010
DRUM_TAU_S = 0.050
SERVO_TAU_S = np.array([SPOOL_TAU_S] * 24 + [DRUM_TAU_S])
#: The motors' top speed as a multiple of the profile's speed limit (what the servo can do
#: when it has to catch up, e.g. after an encoder jump). CHOICE.
MOTOR_SPEED_FACTOR = 1.5
#: An axis commanded to move whose true position does not move for this long is stalled (s).
STALL_TIME_S = 0.10


class Motors:
    """The position axes stepped together: the spools (``arm.n_dof`` of them), then the drum.

    Axes that are on target, stopped and settled are not stepped (``resting``); whoever changes
    ``enc_offset`` or ``stalled`` directly must call :meth:`wake`.

    Attributes (all (n_dof + 1,) arrays, mm and mm/s; the drum's unit is mm of feed):
        target: where each axis is told to go.
        ref, ref_vel: the reference generator's position and speed.
        pos, vel: the true (motor-side) position and speed.
        enc_offset: encoder error added to the measured position (fault injection).
        stalled: axes that cannot move (fault injection).
        feed_out_mm: the true drum feed after the backlash dead band (scalar).
    """

    def __init__(self, arm: Arm, feed0_mm: float = 0.0, spools0_mm: np.ndarray | None = None) -> None:
        sp, dr = arm.spool, arm.drum
        n = arm.n_dof
        #: number of spools, and the drum's axis index (after them)
        self.n_spools = self.drum = n
        self.n_axes = n + 1
        self.vmax = np.array([sp.max_speed_mm_s] * n + [dr.feed_speed_mm_s])
        self.amax = np.array([sp.max_accel_mm_s2] * n + [dr.max_accel_mm_s2])
        self.resolution = np.array([sp.encoder_resolution_mm] * n + [dr.encoder_step_mm])
        self.ferr_limit = np.array([sp.following_error_limit_mm] * n + [max(sp.following_error_limit_mm, 10 * dr.encoder_step_mm)])
        self.lower = np.array([-sp.stroke_mm] * n + [0.0])
        self.upper = np.array([sp.stroke_mm] * n + [arm.total_length_mm])
        self.tau = np.array([SPOOL_TAU_S] * n + [DRUM_TAU_S])
        self.vmotor = MOTOR_SPEED_FACTOR * self.vmax
        self.backlash_mm = float(dr.backlash_rad * dr.coil_radius_mm)
        z = np.zeros(self.n_axes)
        self.target = z.copy()
        self.ref = z.copy()
        self.ref_vel = z.copy()
        self.pos = z.copy()
        self.vel = z.copy()
        self.enc_offset = z.copy()
        self.stalled = np.zeros(self.n_axes, dtype=bool)
        self.stall_time = z.copy()
        self._dt_cache: dict[float, tuple[np.ndarray, float, np.ndarray, np.ndarray]] = {}
        for a in (self.target, self.ref, self.pos):
            a[n] = feed0_mm
            if spools0_mm is not None:
                a[:n] = np.asarray(spools0_mm, dtype=float)
        self.feed_out_mm = float(feed0_mm)
        self.resting = False
        self.brake_pending = False
        self.braked = False
        self._stall_watch = False  # stall detection runs only while an axis is (or was) stalled
        self._quiet = False
        self._lo = self.lower - 1e-6
        self._hi = self.upper + 1e-6

    # ------------------------------------------------------------------ commands
    def set_targets(self, spools_mm: np.ndarray, drum_feed_mm: float) -> None:
        """New targets (callers check ranges first)."""
        self.target[: self.drum] = spools_mm
        self.target[self.drum] = drum_feed_mm
        self.resting = False

    def stop(self, brake: bool = False) -> None:
        """Controlled stop: each axis' target becomes where its reference can stop at full deceleration.

        Args:
            brake: then power off (stop category 1): once every reference has stopped, the
                servos stop correcting and the brakes hold the true positions, until
                :meth:`hold_here`.
        """
        stop_dist = self.ref_vel * np.abs(self.ref_vel) / (2.0 * self.amax)
        self.target[:] = np.clip(self.ref + stop_dist, self.lower, self.upper)
        self.brake_pending = self.brake_pending or brake
        self.resting = False

    def hold_here(self) -> None:
        """Targets and references snap to the measured positions (used after a reset)."""
        meas = self.pos + self.enc_offset
        self.target[:] = np.clip(meas, self.lower, self.upper)
        self.ref[:] = self.target
        self.ref_vel[:] = 0.0
        self.brake_pending = self.braked = False
        self.resting = False

    # ------------------------------------------------------------------ stepping
    def _constants(self, dt: float) -> tuple[np.ndarray, float, np.ndarray, np.ndarray]:
        c = self._dt_cache.get(dt)
        if c is None:
            a = self.amax
            c = (a * dt, 0.25 * dt * dt, 2.0 / a, 1.0 - np.exp(-dt / self.tau))
            if len(self._dt_cache) > 8:
                self._dt_cache.clear()
            self._dt_cache[dt] = c
        return c

    def wake(self) -> None:
        """Leave the resting fast path (call after changing targets, offsets or stalls)."""
        self.resting = False
        self._stall_watch = bool(self.stalled.any() or self.stall_time.any())

    def step(self, dt: float) -> None:
        """Advance every axis by ``dt`` seconds."""
        if self.resting:
            return  # every axis is on its target, stopped and settled: nothing changes
        adt, dt2q, two_over_a, alpha = self._constants(dt)
        e = self.target - self.ref
        ae = np.abs(e)
        # the fastest speed from which a stop at full deceleration, in steps of dt, ends on the target
        v_stop = self.amax * (np.sqrt(dt2q + two_over_a * ae) - 0.5 * dt)
        v_des = np.copysign(np.minimum(np.minimum(self.vmax, v_stop), ae / dt), e)
        v_new = np.minimum(np.maximum(v_des, self.ref_vel - adt), self.ref_vel + adt)
        ref = self.ref + v_new * dt
        arrived = (np.abs(self.target - ref) < 1e-9) & (np.abs(v_new) <= adt)
        if arrived.any():
            ref[arrived] = self.target[arrived]
            v_new[arrived] = 0.0
        self.ref = ref
        self.ref_vel = v_new
        old = self.pos
        if self.braked or (self.brake_pending and not v_new.any() and (ref == self.target).all()):
            self.braked = True  # powered off: the brakes hold the true positions
            self.vel = np.zeros(self.n_axes)
            self.resting = True
            return
        # servo: first-order lag closed on the measured position (exact discretisation)
        step = (ref - (old + self.enc_offset)) * alpha
        vm = self.vmotor * dt
        new = old + np.minimum(np.maximum(step, -vm), vm)  # the motor's own top speed
        # the lag converges geometrically and never lands exactly: settle it within a picometre
        settled = np.abs(ref - (new + self.enc_offset)) < 1e-9
        new = np.where(settled, ref - self.enc_offset, new)
        if self._stall_watch:
            new = np.where(self.stalled, old, new)
            moving = (np.abs(v_new) > 0.02 * self.vmax) & (np.abs(new - old) < 1e-9 * dt)
            self.stall_time = np.where(moving, self.stall_time + dt, 0.0)
            self._stall_watch = bool(self.stalled.any() or self.stall_time.any())
        self.vel = (new - old) / dt
        self.resting = not v_new.any() and bool((new == old).all() and (ref == self.target).all())
        self.pos = new
        # drum backlash dead band between motor-side feed and true feed
        half = 0.5 * self.backlash_mm
        m = float(new[self.drum])
        if self.feed_out_mm < m - half:
            self.feed_out_mm = m - half
        elif self.feed_out_mm > m + half:
            self.feed_out_mm = m + half

    def at_rest(self) -> bool:
        """True if every axis has reached its target and stopped (to within an encoder count)."""
        return bool(
            np.all(self.ref == self.target)
            and np.all(self.ref_vel == 0.0)
            and np.all(np.abs(self.ref - self.pos - self.enc_offset) < 0.1 * self.resolution)
        )

    # ------------------------------------------------------------------ measurement
    def measured(self) -> np.ndarray:
        """Encoder readings (n_dof + 1,), quantised to each axis' resolution."""
        return np.round((self.pos + self.enc_offset) / self.resolution) * self.resolution

    def following_error(self) -> np.ndarray:
        """Reference minus measured position (n_dof + 1,)."""
        return self.ref - self.measured()

    def true_spools_mm(self) -> np.ndarray:
        """True spool positions (n_dof,) (what sets the cable lengths)."""
        return self.pos[: self.drum]

    def faults(self) -> list[str]:
        """Reasons for a fault found in the current state (empty if none)."""
        if self.resting and self._quiet:
            return []
        ferr = np.abs(self.ref - (self.pos + self.enc_offset))
        pos = self.pos
        bad = ((ferr > self.ferr_limit) | (pos < self._lo) | (pos > self._hi) | (self.stall_time >= STALL_TIME_S)).any()
        self._quiet = not bad
        if not bad:
            return []
        tol = 1e-6
        out: list[str] = []
        for i in np.flatnonzero(ferr > self.ferr_limit):
            out.append(f"{self._axis_name(int(i))}: following error {ferr[i]:.3f} mm exceeds {self.ferr_limit[i]:.3f} mm")
        for i in np.flatnonzero(self.stall_time >= STALL_TIME_S):
            out.append(f"{self._axis_name(int(i))}: stalled (commanded to move, no motion for {self.stall_time[i]:.2f} s)")
        for i in np.flatnonzero((self.pos < self.lower - tol) | (self.pos > self.upper + tol)):
            what = "stroke" if i < self.drum else "feed range"
            out.append(
                f"{self._axis_name(int(i))}: position {self.pos[i]:.3f} mm is beyond its {what} [{self.lower[i]:g}, {self.upper[i]:g}] mm"
            )
        return out

    def _axis_name(self, i: int) -> str:
        return f"spool {i}" if i < self.drum else "drum"


class Spindle:
    """The end-effector spindle: linear spin-up and spin-down."""

    def __init__(self, arm: Arm) -> None:
        ee = arm.end_effector
        self.max_rpm = float(ee.spindle_max_rpm)
        self.rate_rpm_s = self.max_rpm / max(ee.spindle_spinup_s, 1e-6)
        self.on = False
        self.target_rpm = 0.0
        self.rpm = 0.0
        self.stalled = False  # fault injection: the spindle cannot turn
        self.stall_time = 0.0

    def command(self, on: bool, rpm: float) -> None:
        """Switch on at ``rpm`` (callers check 0..max) or off."""
        self.on = bool(on)
        self.target_rpm = float(rpm) if on else 0.0

    def step(self, dt: float) -> None:
        """Advance the spin-up or spin-down by ``dt`` seconds."""
        if self.stalled:
            self.rpm = 0.0
            self.stall_time = self.stall_time + dt if self.target_rpm > 0.0 else 0.0
            return
        d = self.target_rpm - self.rpm
        lim = self.rate_rpm_s * dt
        self.rpm = self.target_rpm if abs(d) <= lim else self.rpm + (lim if d > 0 else -lim)
