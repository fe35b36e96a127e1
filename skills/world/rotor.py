"""A rotor stage turned about the engine axis: the world with one row's blades at a rotor angle.

The turning tool turns one blade row (a rotor stage) about the engine's +X axis. The world
stays immutable: :func:`turned` gives the world with that row's phase advanced by the rotor
angle, so everything built from a world (cameras, clearance, material, measurement) sees the
blades where the rotor has put them. Blade ``k`` of a row stands at the *station* (where the
datum blade stands at rotor angle 0) when the rotor angle is ``-k * pitch``
(:func:`angle_for_blade`); :func:`blade_at_station` reads the blade from an angle.

:func:`stage_envelope` is the stage's clearance envelope: the axial band the turning blades
sweep, widened by a margin. Nothing of the arm may be inside it while the rotor turns
(the interlock of ``skills.behaviours.turn_rotor``).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from skills.world.model import Row, World

__all__ = ["turned", "angle_for_blade", "blade_at_station", "StageEnvelope", "stage_envelope", "wrap_angle"]


def wrap_angle(a_rad: float) -> float:
    """An angle wrapped to [-pi, pi)."""
    return (float(a_rad) + math.pi) % (2.0 * math.pi) - math.pi


def _blade_row(world: World, row_name: str) -> Row:
    row = world.row(row_name)
    if row.kind != "blade":
        raise KeyError(f"row {row_name!r} of world {world.name!r} is a vane row: only a blade row (a rotor stage) turns")
    return row


def turned(world: World, row_name: str, angle_rad: float) -> World:
    """``world`` with the blades of ``row_name`` turned by ``angle_rad`` about +X (from the world
    file's position); every other row, the walls and the defects' blade names stay.

    Raises:
        KeyError: no such row, or it is a vane row.
    """
    row = _blade_row(world, row_name)
    a = float(angle_rad)
    if not math.isfinite(a):
        raise ValueError(f"rotor angle {angle_rad!r} is not a finite number")
    if a == 0.0:
        return world
    new_row = dataclasses.replace(row, phase_rad=row.phase_rad + a)
    rows = tuple(new_row if r.name == row_name else r for r in world.rows)
    return dataclasses.replace(world, rows=rows)


def angle_for_blade(world: World, row_name: str, index: int, datum_index: int = 0) -> float:
    """The rotor angle (rad, in [-pi, pi)) that puts blade ``index`` at the station, where
    blade ``datum_index`` stands at rotor angle 0."""
    row = _blade_row(world, row_name)
    if not 0 <= int(index) < row.count:
        raise KeyError(f"row {row_name!r} has blades 00..{row.count - 1:02d}, not {index}")
    return wrap_angle(-(int(index) - int(datum_index)) * row.pitch_rad)


def blade_at_station(world: World, row_name: str, angle_rad: float, datum_index: int = 0) -> tuple[int, float]:
    """The blade nearest the station at rotor angle ``angle_rad`` and how far off it is (rad,
    + when the rotor is past it)."""
    row = _blade_row(world, row_name)
    steps = -float(angle_rad) / row.pitch_rad
    k = int(round(steps))
    off = wrap_angle(-(steps - k) * row.pitch_rad)
    return (k + int(datum_index)) % row.count, off


@dataclass(frozen=True)
class StageEnvelope:
    """The volume a turning stage sweeps, widened by a margin (engine frame, mm).

    Attributes:
        row: the stage.
        x_min_mm, x_max_mm: the axial band.
        r_min_mm, r_max_mm: the radial band.
    """

    row: str
    x_min_mm: float
    x_max_mm: float
    r_min_mm: float
    r_max_mm: float

    def inside(self, points_engine_mm: np.ndarray) -> np.ndarray:
        """Which points (N, 3, engine frame) are inside the envelope, (N,) bool."""
        p = np.atleast_2d(np.asarray(points_engine_mm, dtype=float))
        r = np.hypot(p[:, 1], p[:, 2])
        return (p[:, 0] >= self.x_min_mm) & (p[:, 0] <= self.x_max_mm) & (r >= self.r_min_mm) & (r <= self.r_max_mm)

    def depth_mm(self, points_engine_mm: np.ndarray, radii_mm: np.ndarray | float = 0.0) -> float:
        """How far the deepest of the balls (centres (N, 3) engine frame, radii (N,) or one
        radius) reaches into the envelope, mm; <= 0: every ball is outside it."""
        p = np.atleast_2d(np.asarray(points_engine_mm, dtype=float))
        rad = np.broadcast_to(np.asarray(radii_mm, dtype=float), (len(p),))
        r = np.hypot(p[:, 1], p[:, 2])
        ax = np.minimum(p[:, 0] - self.x_min_mm, self.x_max_mm - p[:, 0]) + rad
        rd = np.minimum(r - self.r_min_mm, self.r_max_mm - r) + rad
        d = np.minimum(ax, rd)
        return float(d.max()) if len(d) else -math.inf


def stage_envelope(world: World, row_name: str, margin_mm: float = 5.0) -> StageEnvelope:
    """The clearance envelope of a rotor stage: the axial extent of its blades and their radial
    span, each widened by ``margin_mm``."""
    row = _blade_row(world, row_name)
    if not (math.isfinite(margin_mm) and margin_mm >= 0.0):
        raise ValueError(f"envelope margin {margin_mm!r} mm must be a number >= 0")
    a0, a1 = row.aerofoil.axial_extent_mm
    return StageEnvelope(
        row.name,
        row.axial_position_mm + a0 - margin_mm,
        row.axial_position_mm + a1 + margin_mm,
        row.hub_radius_mm - margin_mm,
        row.tip_radius_mm + row.tip_gap_mm + margin_mm,
    )
