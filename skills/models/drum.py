"""The coil on the drum, and the errors that coiling leaves where the arm leaves the guide.

The arm is fed by a drum (paper IV.A, V.B): behind the guide it is coiled on the drum's
casing, a helix of radius ``drum.coil_radius_mm`` R and pitch ``drum.helix_pitch_mm`` p. It
leaves the drum at a tangent point and runs straight through the guide, of length
``guide_length_mm`` (default 2R: the guide spans the pack), to the guide exit, the origin of
the base frame. At feed f the arm's arc length at the exit is ``L - f`` and at the drum's
tangent point ``s_t = L - f - guide_length``.

Coiling leaves errors at the exit (paper V.B: "coiling the system creates lateral errors,
while ascending the helix creates a vertical shift"). This module models them as smooth
functions of feed, from two physical causes, each limited by the play of the arm in the guide
(``play_mm``, default ``p - d_base``: the helix pitch is one base diameter plus clearance, and
the guide groove shares that clearance):

* Lateral (y, toward the drum: -y). The section that straddles the tangent point cannot be
  both coiled (curvature 1/R) and straight: its joints share one bend, so it keeps a residual
  curvature toward the drum, largest when half of it is coiled. With c the coiled fraction of
  that section, the weight ``w = sin^2(pi c)`` is 0 when a section boundary sits at the
  tangent point and 1 when the tangent point is mid-section; it is C1 across boundaries. The
  curved arm presses across the guide's play: ``dy = -(play/2) w``, and in a straight sleeve
  an offset of the exit by ``d`` comes with a tilt ``2 d / guide_length``: ``yaw = 2 dy / l_g``.
* Vertical (z). The coil climbs the helix at ``alpha = atan(p / (2 pi R))``; the guide
  levels the arm but within its play, so the arm leaves raised and tilted up by up to
  ``play/2`` and ``play / l_g`` (scaled by ``tanh(alpha l_g / play)``, which is 1 unless the
  helix is nearly flat). The straddling section absorbs part of the climb (it can bend out of
  the coil plane), ``dz = (play/2) h e (1 - w/2)``, ``pitch = 2 dz / l_g``; the envelope
  ``e = tanh^2(s_t / (pi R))`` fades the climb out as the last half turn leaves the drum.

With the shipped drum (R = 125 mm, p = 42 mm, 40 mm base) the errors are up to 1 mm and
8 mrad in each direction. Everything is in the base frame: +x along the exit, +z up, the
drum on the -y side of the guide. :func:`exit_transform` is the pose of the arm's true
centreline at the exit relative to the ideal one (identity = no error); the simulator applies
it to its true shape, and the uncoil S-bend and tip-following correct it.
"""

from __future__ import annotations

import math

import numpy as np

from skills.models.arm import Arm

__all__ = ["ExitError", "exit_error", "exit_transform", "coil_centreline", "guide_length_mm", "play_mm", "tangent_arc_mm"]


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
    """Default length of the straight guide from the drum's tangent point to the exit: 2R, mm."""
    return 2.0 * arm.drum.coil_radius_mm


def play_mm(arm: Arm) -> float:
    """Default diametral play of the arm in the guide: helix pitch minus base diameter, mm."""
    return max(arm.drum.helix_pitch_mm - arm.sections[0].outer_diameter_mm, 0.0)


def tangent_arc_mm(arm: Arm, feed_mm: float, guide_mm: float | None = None) -> float:
    """Arc length of the arm (from its base) at the drum's tangent point, mm."""
    lg = guide_length_mm(arm) if guide_mm is None else guide_mm
    return arm.total_length_mm - float(feed_mm) - lg


def _straddle_weight(arm: Arm, s_t: float) -> float:
    """sin^2(pi c) for the coiled fraction c of the section straddling arc length s_t."""
    if s_t <= 0.0 or s_t >= arm.total_length_mm:
        return 0.0
    starts = arm.section_starts_mm
    k = int(np.searchsorted(starts, s_t, side="right") - 1)
    c = (s_t - starts[k]) / arm.section_lengths_mm[k]
    return math.sin(math.pi * c) ** 2


def exit_error(arm: Arm, feed_mm: float, *, guide_mm: float | None = None, play: float | None = None) -> ExitError:
    """The errors coiling leaves at the guide exit at a given feed.

    Args:
        arm: the robot (its drum and base section).
        feed_mm: length of arm out of the guide exit, mm.
        guide_mm: length of the guide from the tangent point to the exit (default 2R).
        play: diametral play of the arm in the guide, mm (default helix pitch - base diameter).

    Returns:
        :class:`ExitError` (dy_mm, dz_mm, yaw_rad, pitch_rad): offset and heading error of the
        arm's centreline at the exit relative to the ideal exit line (the +x axis).
    """
    lg = guide_length_mm(arm) if guide_mm is None else float(guide_mm)
    dl = play_mm(arm) if play is None else float(play)
    if not math.isfinite(float(feed_mm)):
        raise ValueError(f"feed_mm must be finite, got {feed_mm!r}")
    if dl <= 0.0 or lg <= 0.0:
        return ExitError(0.0, 0.0, 0.0, 0.0)
    R = arm.drum.coil_radius_mm
    s_t = tangent_arc_mm(arm, feed_mm, lg)
    w = _straddle_weight(arm, s_t)
    alpha = math.atan2(arm.drum.helix_pitch_mm, 2.0 * math.pi * R)
    h = math.tanh(alpha * lg / dl)
    e = math.tanh(max(s_t, 0.0) / (math.pi * R)) ** 2
    dy = -0.5 * dl * w
    dz = 0.5 * dl * h * e * (1.0 - 0.5 * w)
    return ExitError(dy, dz, 2.0 * dy / lg, 2.0 * dz / lg)


def exit_transform(arm: Arm, feed_mm: float, *, guide_mm: float | None = None, play: float | None = None) -> np.ndarray:
    """The true pose (4x4, base frame) of the arm's centreline at the exit relative to the ideal.

    Translation (0, dy, dz); rotation ``Rz(yaw) @ Ry(-pitch)``, so the exit heading is
    ``(cos yaw cos pitch, sin yaw cos pitch, sin pitch)``. Identity means no error. A point
    ``p`` of the ideal (error-free) arm maps to ``T[:3, :3] @ p + T[:3, 3]``.
    """
    dy, dz, yaw, pitch = exit_error(arm, feed_mm, guide_mm=guide_mm, play=play)
    cy, sy = math.cos(yaw), math.sin(yaw)
    cp, sp = math.cos(pitch), math.sin(pitch)
    Rz = np.array([[cy, -sy, 0.0], [sy, cy, 0.0], [0.0, 0.0, 1.0]])
    Ry = np.array([[cp, 0.0, -sp], [0.0, 1.0, 0.0], [sp, 0.0, cp]])  # Ry(-pitch)
    T = np.eye(4)
    T[:3, :3] = Rz @ Ry
    T[:3, 3] = (0.0, dy, dz)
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
