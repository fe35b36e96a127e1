"""The coil on the drum and the guide: what they do to the arm behind the exit, and the exit error.

The arm is fed by a drum (paper IV.A, V.B): behind the guide it is coiled on the drum's
casing, a helix of radius ``drum.coil_radius_mm`` R and pitch ``drum.helix_pitch_mm`` p. It
leaves the drum at a tangent point, climbing at the helix angle ``alpha = atan(p / (2 pi R))``,
and runs through the guide, of length ``guide_length_mm`` (default 2R: the guide spans the pack),
which levels it, to the guide exit, the origin of the base frame. At feed f the arm's arc length
at the exit is ``L - f`` and at the drum's tangent point ``s_t = L - f - guide_length``.

Behind the exit the arm is bent by the pack, not by its spools (:func:`coil_bend_q`): on the
drum toward the drum (-y, curvature ``R / (R^2 + (p / 2 pi)^2)``), in the guide downward by the
helix angle spread over the guide's length, joint by joint. Every cable of a section further out
runs through those bends, so the spools must pay out or take in the length the coil takes (the
reason the paper sizes the spools' stroke at +-200 mm): the insertion model
(``skills.models.insertion``) adds these bends to the commanded configuration before the spool
map. A section the tangent point or the exit straddles takes the bends of its joints behind the
exit, summed into its configuration as the kinematic model shares a section's bend among its joints.

What is left at the exit (paper V.B: the errors coiling leaves there) is modelled as the tilt of
the arm within the guide's play under the weight of the part out of the guide: the guide holds
the arm with a diametral play ``play_mm`` (default ``p - d_base``: the helix pitch is one base
diameter plus clearance, and the guide shares it), so the moment of the arm and end-effector out
of the guide, ``M(f)`` (taken straight and level), tilts it down about the guide's middle until
it rests on the walls: ``pitch = -(play / l_g) tanh(M / M_0)``, ``dz = (l_g / 2) pitch`` at the
exit, with ``M_0 = GUIDE_SETTLE_MOMENT_NMM``, the moment the guide's friction holds before the
arm settles. There is no lateral error in this model: the drum is beside the guide, not above.
With the shipped drum (R = 125 mm, p = 42 mm, 40 mm base) the error is -1 mm and -8 mrad once
more than a few centimetres are out. Everything is in the base frame: +x along the exit, +z up,
the drum on the -y side of the guide. :func:`exit_transform` is the pose of the arm's centreline
at the exit relative to the ideal one (identity = no error); the uncoil S-bend and tip-following
correct it.

A calibrated robot file (``skills.models.arm.Calibration``) gives the guide's length and play as
identified, and the exit's misalignment as built: its axis offset by (dy, dz) and turned by
(yaw, pitch), a rigid transform composed onto the tilt (:func:`exit_transform`). Uncalibrated,
the guide is the default above and the exit has no misalignment.
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np

from skills.models import kinematics
from skills.models.arm import Arm

__all__ = [
    "ExitError",
    "exit_error",
    "exit_transform",
    "coil_bend_q",
    "coil_centreline",
    "free_arm_moment_nmm",
    "guide_length_mm",
    "helix_angle_rad",
    "play_mm",
    "misalignment_transform",
    "tangent_arc_mm",
    "GUIDE_SETTLE_MOMENT_NMM",
]

#: moment of the arm out of the guide (N mm) that the guide's friction holds before the arm
#: tilts onto the walls of its play (CHOICE: a few grams a few centimetres out)
GUIDE_SETTLE_MOMENT_NMM = 50.0
_G_N_PER_G = 9.80665e-3


class ExitError(tuple):  # type: ignore[type-arg]
    """(dy_mm, dz_mm, yaw_rad, pitch_rad) as a plain tuple with named fields."""

    __slots__ = ()

    def __new__(cls, dy_mm: float, dz_mm: float, yaw_rad: float, pitch_rad: float) -> ExitError:
        return tuple.__new__(cls, (float(dy_mm), float(dz_mm), float(yaw_rad), float(pitch_rad)))

    @property
    def dy_mm(self) -> float:
        """Lateral offset of the centreline at the exit (+y), mm."""
        return float(self[0])

    @property
    def dz_mm(self) -> float:
        """Vertical offset at the exit (+z up), mm."""
        return float(self[1])

    @property
    def yaw_rad(self) -> float:
        """Heading error about +z (toward +y positive), rad."""
        return float(self[2])

    @property
    def pitch_rad(self) -> float:
        """Heading error toward +z (positive up), rad."""
        return float(self[3])


def guide_length_mm(arm: Arm) -> float:
    """Length of the guide from the drum's tangent point to the exit, mm: the calibration's, else 2R."""
    if arm.calibration.guide_length_mm > 0.0:
        return float(arm.calibration.guide_length_mm)
    return 2.0 * arm.drum.coil_radius_mm


def play_mm(arm: Arm) -> float:
    """Diametral play of the arm in the guide, mm: the calibration's, else helix pitch minus base diameter."""
    if arm.calibration.guide_play_mm >= 0.0:
        return float(arm.calibration.guide_play_mm)
    return max(arm.drum.helix_pitch_mm - arm.sections[0].outer_diameter_mm, 0.0)


def _rotation(yaw: float, pitch: float) -> np.ndarray:
    """``Rz(yaw) @ Ry(-pitch)``: the heading (cos yaw cos pitch, sin yaw cos pitch, sin pitch)."""
    cy, sy = math.cos(yaw), math.sin(yaw)
    cp, sp = math.cos(pitch), math.sin(pitch)
    Rz = np.array([[cy, -sy, 0.0], [sy, cy, 0.0], [0.0, 0.0, 1.0]])
    Ry = np.array([[cp, 0.0, -sp], [0.0, 1.0, 0.0], [sp, 0.0, cp]])  # Ry(-pitch)
    return Rz @ Ry


def misalignment_transform(arm: Arm) -> np.ndarray:
    """The exit axis' misalignment as built (4x4, base frame): the calibration's offset (0, dy, dz)
    and turn ``Rz(yaw) @ Ry(-pitch)``; the identity for an uncalibrated arm."""
    T = np.eye(4)
    cal = arm.calibration
    if cal.has_exit_misalignment:
        T[:3, :3] = _rotation(*cal.exit_angle_rad)
        T[:3, 3] = (0.0, *cal.exit_offset_mm)
    return T


def helix_angle_rad(arm: Arm) -> float:
    """The angle at which the coil climbs the drum, rad: atan(p / (2 pi R))."""
    return math.atan2(arm.drum.helix_pitch_mm, 2.0 * math.pi * arm.drum.coil_radius_mm)


def coil_curvature_per_mm(arm: Arm) -> float:
    """Curvature of the coil's helix, 1/mm: R / (R^2 + (p / 2 pi)^2)."""
    R = arm.drum.coil_radius_mm
    c = arm.drum.helix_pitch_mm / (2.0 * math.pi)
    return R / (R * R + c * c)


def tangent_arc_mm(arm: Arm, feed_mm: float, guide_mm: float | None = None) -> float:
    """Arc length of the arm (from its base) at the drum's tangent point, mm."""
    lg = guide_length_mm(arm) if guide_mm is None else guide_mm
    return arm.total_length_mm - float(feed_mm) - lg


@lru_cache(maxsize=8)
def _gap_layout(arm: Arm) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Per joint (gap) of the arm, base first: its section, axis (0: beta1, 1: beta2), pivot's arc
    length, its section's segment length and joint length, mm."""
    sec, s = kinematics.backbone_layout(arm)
    pivots = np.asarray(s)[1::2]
    ks = np.asarray(sec)[1::2]
    axis = np.tile([0, 1], len(pivots) // 2)
    seg = np.asarray(arm.section_lengths_mm)[ks] / np.array([arm.sections[k].n_segments for k in ks])
    lj = np.array([arm.sections[k].joint_length_mm for k in ks])
    return ks, axis, pivots, seg, lj


def coil_bend_q(arm: Arm, feed_mm: float, *, guide_mm: float | None = None) -> np.ndarray:
    """The bend (n, 2) rad the drum and the guide give each section's part behind the exit.

    The arm bends only at its joints: on the drum each gap-2 joint takes the coil's bend over one
    segment toward the drum (beta2 < 0), in the guide each gap-1 joint its share of levelling the
    helix's climb (beta1 < 0); a joint takes its bend smoothly as it crosses the drum's tangent
    point (over a segment) and the exit (over its own length). Sections wholly out get zero.
    """
    f = float(feed_mm)
    if not math.isfinite(f):
        raise ValueError(f"feed_mm must be finite, got {feed_mm!r}")
    lg = guide_length_mm(arm) if guide_mm is None else float(guide_mm)
    ks, axis, piv, seg, lj = _gap_layout(arm)
    s_exit = arm.total_length_mm - f
    s_t = s_exit - lg
    w_out = np.clip((piv - s_exit) / lj + 0.5, 0.0, 1.0)
    w_drum = np.clip((s_t - piv) / seg + 0.5, 0.0, 1.0)
    w_guide = np.clip(1.0 - w_out - w_drum, 0.0, 1.0)
    bend = np.where(axis == 0, -helix_angle_rad(arm) / lg * seg * w_guide if lg > 0.0 else 0.0, -coil_curvature_per_mm(arm) * seg * w_drum)
    q = np.zeros((arm.n_sections, 2))
    np.add.at(q, (ks, axis), bend)
    return q


def free_arm_moment_nmm(arm: Arm, feed_mm: float) -> float:
    """Moment about the exit (N mm) of the arm and end-effector out of the guide, taken straight and level."""
    s_exit = arm.total_length_mm - float(feed_mm)
    m = 0.0
    for sec, a in zip(arm.sections, arm.section_starts_mm, strict=True):
        lo, hi = max(float(a), s_exit), float(a) + sec.length_mm
        if hi > lo:
            rho = sec.mass_g / sec.length_mm
            m += rho * 0.5 * ((hi - s_exit) ** 2 - (lo - s_exit) ** 2)
    ee = arm.end_effector
    m += ee.mass_g * (float(feed_mm) + 0.5 * ee.length_mm)
    return _G_N_PER_G * m


def exit_error(arm: Arm, feed_mm: float, *, guide_mm: float | None = None, play: float | None = None) -> ExitError:
    """The error the guide leaves at its exit at a given feed: the arm tilted down within the play.

    Args:
        arm: the robot (its drum, base section, masses).
        feed_mm: length of arm out of the guide exit, mm.
        guide_mm: length of the guide from the tangent point to the exit (default 2R).
        play: diametral play of the arm in the guide, mm (default helix pitch - base diameter).

    Returns:
        :class:`ExitError` (dy_mm, dz_mm, yaw_rad, pitch_rad): offset and heading error of the
        arm's centreline at the exit relative to the ideal exit line (the +x axis).
    """
    if not math.isfinite(float(feed_mm)):
        raise ValueError(f"feed_mm must be finite, got {feed_mm!r}")
    lg = guide_length_mm(arm) if guide_mm is None else float(guide_mm)
    dl = play_mm(arm) if play is None else float(play)
    if dl <= 0.0 or lg <= 0.0:
        return ExitError(0.0, 0.0, 0.0, 0.0)
    pitch = -(dl / lg) * math.tanh(free_arm_moment_nmm(arm, feed_mm) / GUIDE_SETTLE_MOMENT_NMM)
    return ExitError(0.0, 0.5 * lg * math.sin(pitch), 0.0, pitch)


def exit_transform(arm: Arm, feed_mm: float, *, guide_mm: float | None = None, play: float | None = None) -> np.ndarray:
    """The true pose (4x4, base frame) of the arm's centreline at the exit relative to the ideal.

    The tilt in the guide's play (:func:`exit_error`): translation (0, dy, dz), rotation
    ``Rz(yaw) @ Ry(-pitch)``, so the exit heading is ``(cos yaw cos pitch, sin yaw cos pitch,
    sin pitch)``; then, in a calibrated file, the exit axis' misalignment
    (:func:`misalignment_transform`) on top. Identity means no error. A point ``p`` of the ideal
    (error-free) arm maps to ``T[:3, :3] @ p + T[:3, 3]``.
    """
    dy, dz, yaw, pitch = exit_error(arm, feed_mm, guide_mm=guide_mm, play=play)
    T = np.eye(4)
    T[:3, :3] = _rotation(yaw, pitch)
    T[:3, 3] = (0.0, dy, dz)
    if arm.calibration.has_exit_misalignment:
        T = misalignment_transform(arm) @ T
    return T


def coil_centreline(arm: Arm, feed_mm: float, s_mm: np.ndarray, *, guide_mm: float | None = None) -> np.ndarray:
    """Where the parts of the arm behind the exit really are: in the guide, or on the drum.

    For visualisation and the simulator's picture of the pack. Points with arc length
    ``s >= L - feed`` are out of the guide and are returned as NaN (their place is the
    kinematics'). The guide runs from the tangent point (-l_g, 0, 0) to the exit; the drum's
    axis is vertical through (-l_g, -R, 0) and the coil descends the helix by the pitch per turn.

    Args:
        arm: the robot.
        feed_mm: length of arm out of the guide, mm.
        s_mm: (N,) arc lengths from the arm's base, mm.

    Returns:
        (N, 3) points in the base frame, mm.
    """
    lg = guide_length_mm(arm) if guide_mm is None else float(guide_mm)
    R = arm.drum.coil_radius_mm
    s = np.asarray(s_mm, dtype=float).reshape(-1)
    s_exit = arm.total_length_mm - float(feed_mm)
    s_t = s_exit - lg
    out = np.full((s.size, 3), np.nan)
    guide = (s < s_exit) & (s >= s_t)
    out[guide, 0] = s[guide] - s_exit
    out[guide, 1:] = 0.0
    coil = s < s_t
    phi = (s_t - s[coil]) / R  # angle wound back around the drum
    out[coil, 0] = -lg - R * np.sin(phi)
    out[coil, 1] = -R + R * np.cos(phi)
    out[coil, 2] = -arm.drum.helix_pitch_mm * phi / (2.0 * math.pi)
    return out
