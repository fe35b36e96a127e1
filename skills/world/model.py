"""The engine mock-up as an immutable :class:`World`, loaded from a world file.

A world file (``missions/worlds/*.yaml``) describes, in the engine frame, the gas path from the
core inlet to the first compressor stages: the annulus (hub and casing radius at axial
stations), rows of vanes and blades (count, chord, stagger, camber, thickness, axial
position), the access port and the pose of the guide exit, and defects on named blades.
``docs/world.md`` has the format and the frames.

Engine frame: X along the engine axis, downstream; Z up (top dead centre); Y = Z x X; origin on
the axis at the mock-up's datum plane. An angular position ``phi`` is a rotation about +X from
top dead centre: the point at radius r is ``(x, -r sin phi, r cos phi)``.

Aerofoils are simple cambered plates with a NACA 4-digit thickness distribution, stacked
radially (the same section at every radius, no twist). A section is written in chord
coordinates ``(u, n)``: u from the leading edge (0) to the trailing edge (chord), n normal to
the chord. The section sits in the row's ``(a, t)`` plane (a axial from the row's leading-edge
plane, t tangential arc length at the radius, toward +phi) rotated by the stagger angle.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path

import numpy as np

from skills.yamlio import Doc, FileError, load_yaml

__all__ = [
    "Annulus",
    "Aerofoil",
    "Row",
    "NotchSpec",
    "AccessPort",
    "World",
    "load_world",
    "world_from_doc",
    "DEFAULT_WORLD",
    "SHAPES",
    "KINDS",
]

SHAPES = ("u", "v")  # notch shapes: u = elliptical bottom, v = straight flanks
#: defect kinds: a notch (material gone, a sharp-cornered nick), erosion (the edge worn back a
#: little over a band of span, flat with rounded-off ends), a dent (the edge bent back into the
#: chord, its nose kept: a smooth bell along the span)
KINDS = ("notch", "erosion", "dent")
#: share of an erosion band's length over which each end tapers (a half cosine) to the undamaged edge
EROSION_TAPER = 0.25
#: how far into the chord a dent's bend reaches, mm: the section is bent back by the dent's
#: depth at the nose, less linearly to nothing here
DENT_REACH_MM = 4.0


def _default_world_path() -> Path:
    from importlib import resources

    return Path(str(resources.files("missions") / "worlds" / "trent_ipc_mockup.yaml"))


DEFAULT_WORLD = _default_world_path()


def _ro(a: np.ndarray) -> np.ndarray:
    a.setflags(write=False)
    return a


@dataclass(frozen=True)
class Annulus:
    """Hub (inner) and casing (outer) radius at axial stations, linear in between.

    Attributes:
        x_mm: (K,) increasing axial positions, engine frame.
        inner_radius_mm: (K,) hub radius.
        outer_radius_mm: (K,) casing radius.
    """

    x_mm: np.ndarray
    inner_radius_mm: np.ndarray
    outer_radius_mm: np.ndarray

    def inner_at(self, x_mm: float | np.ndarray) -> np.ndarray:
        """Hub radius at ``x_mm`` (held constant beyond the end stations)."""
        return np.interp(x_mm, self.x_mm, self.inner_radius_mm)

    def outer_at(self, x_mm: float | np.ndarray) -> np.ndarray:
        """Casing radius at ``x_mm`` (held constant beyond the end stations)."""
        return np.interp(x_mm, self.x_mm, self.outer_radius_mm)


@dataclass(frozen=True)
class Aerofoil:
    """A cambered plate section with a NACA 4-digit thickness distribution.

    Attributes:
        chord_mm: chord length.
        stagger_rad: angle of the chord from the axial direction toward +t.
        camber: maximum camber over chord (parabolic camber line, maximum at mid-chord).
        thickness: maximum thickness over chord.
    """

    chord_mm: float
    stagger_rad: float
    camber: float
    thickness: float

    def camber_n(self, u_mm: np.ndarray) -> np.ndarray:
        """Camber line offset n(u), mm."""
        x = np.clip(np.asarray(u_mm, dtype=float) / self.chord_mm, 0.0, 1.0)
        return 4.0 * self.camber * self.chord_mm * x * (1.0 - x)

    def half_thickness(self, u_mm: np.ndarray) -> np.ndarray:
        """Half thickness at u (NACA 00xx distribution), mm."""
        x = np.clip(np.asarray(u_mm, dtype=float) / self.chord_mm, 0.0, 1.0)
        yt = 0.2969 * np.sqrt(x) - 0.1260 * x - 0.3516 * x**2 + 0.2843 * x**3 - 0.1015 * x**4
        return 5.0 * self.thickness * self.chord_mm * yt

    @property
    def le_radius_mm(self) -> float:
        """Leading-edge radius of the NACA distribution, mm."""
        return 1.1019 * self.thickness**2 * self.chord_mm

    def u_stations(self, u_start_mm: float = 0.0, m: int = 40) -> np.ndarray:
        """m chordwise stations from ``u_start_mm`` to the trailing edge, dense at the start."""
        s = 0.5 * (1.0 - np.cos(np.linspace(0.0, math.pi, m)))
        return u_start_mm + (self.chord_mm - u_start_mm) * s

    def ring_un(self, u_start_mm: float = 0.0, m: int = 40) -> np.ndarray:
        """Closed outline (2m, 2) in (u, n): the +n side from ``u_start_mm`` to the trailing edge,
        then the -n side back. A ``u_start_mm`` > 0 cuts the nose off flat (a notched or blended
        leading edge)."""
        u = self.u_stations(u_start_mm, m)
        c = self.camber_n(u)
        h = self.half_thickness(u)
        upper = np.stack([u, c + h], axis=1)
        lower = np.stack([u, c - h], axis=1)[::-1]
        return np.concatenate([upper, lower])

    def to_at(self, un: np.ndarray) -> np.ndarray:
        """(u, n) -> (a, t): rotate by the stagger."""
        cs, sn = math.cos(self.stagger_rad), math.sin(self.stagger_rad)
        u, n = un[..., 0], un[..., 1]
        return np.stack([u * cs - n * sn, u * sn + n * cs], axis=-1)

    def to_un(self, at: np.ndarray) -> np.ndarray:
        """(a, t) -> (u, n)."""
        cs, sn = math.cos(self.stagger_rad), math.sin(self.stagger_rad)
        a, t = at[..., 0], at[..., 1]
        return np.stack([a * cs + t * sn, -a * sn + t * cs], axis=-1)

    @cached_property
    def outline_at(self) -> np.ndarray:
        """The nominal closed outline in (a, t), (2m, 2), read-only."""
        return _ro(self.to_at(self.ring_un(0.0, 48)))

    @property
    def tangential_extent_mm(self) -> float:
        """Width of the section along t, mm."""
        t = self.outline_at[:, 1]
        return float(t.max() - t.min())

    @property
    def axial_extent_mm(self) -> tuple[float, float]:
        """(min, max) of a over the section, mm."""
        a = self.outline_at[:, 0]
        return float(a.min()), float(a.max())


@dataclass(frozen=True)
class Row:
    """One row of identical aerofoils (vanes or blades), radially stacked.

    Aerofoil k sits at ``phi_k = phase + 2 pi k / count``; its leading edge at the hub-to-tip
    line ``(axial_position_mm, phi_k, r)``. Vanes span hub to casing; blades hub to casing
    less ``tip_gap_mm``.
    """

    name: str
    kind: str  # vane | blade
    count: int
    axial_position_mm: float
    phase_rad: float
    aerofoil: Aerofoil
    tip_gap_mm: float
    hub_radius_mm: float
    tip_radius_mm: float

    @property
    def pitch_rad(self) -> float:
        """Angular pitch, rad."""
        return 2.0 * math.pi / self.count

    @property
    def span_mm(self) -> float:
        """Radial span of the aerofoils, mm."""
        return self.tip_radius_mm - self.hub_radius_mm

    def angle_of(self, k: int) -> float:
        """Angular position of aerofoil k, rad."""
        return self.phase_rad + k * self.pitch_rad

    def blade_name(self, k: int) -> str:
        """The name of aerofoil k: ``<row>/<kk>``."""
        return f"{self.name}/{k:02d}"

    def throat_mm(self, radius_mm: float) -> float:
        """Narrowest passage between two neighbours at a radius (2-D, in the (a, t) plane), mm."""
        pitch_t = radius_mm * self.pitch_rad
        poly = self.aerofoil.outline_at
        other = poly + np.array([0.0, pitch_t])
        return float(_poly_poly_distance(poly, other))


def _poly_poly_distance(p: np.ndarray, q: np.ndarray) -> float:
    """Minimum distance between two closed outlines (vertex-to-edge both ways)."""
    from skills.world.geom2d import points_to_polyline

    d1 = points_to_polyline(p, np.vstack([q, q[:1]]))[0].min()
    d2 = points_to_polyline(q, np.vstack([p, p[:1]]))[0].min()
    return float(min(d1, d2))


@dataclass(frozen=True)
class NotchSpec:
    """A leading-edge defect on a named blade (a notch, erosion or a dent: :data:`KINDS`).

    Attributes:
        blade: ``<row>/<kk>``.
        span_position: centre of the defect along the span, 0 at the hub, 1 at the tip.
        width_mm: length of the defect along the edge (a notch's mouth, an erosion band's or a
            dent's whole extent).
        depth_mm: depth into the chord (the deepest set-back of the edge).
        shape: a notch's ``u`` (elliptical bottom) or ``v`` (straight flanks); "" for the others.
        kind: ``notch`` (material cut away), ``erosion`` (material worn away: flat, its ends
            tapering over :data:`EROSION_TAPER` of its length each) or ``dent`` (the edge bent
            back, no material gone: a cosine bell along the span, see :meth:`bend_at`).
    """

    blade: str
    span_position: float
    width_mm: float
    depth_mm: float
    shape: str
    kind: str = "notch"

    def profile_at(self, w_mm: np.ndarray, span_mm: float) -> np.ndarray:
        """Set-back of the edge at spanwise positions ``w_mm`` (from the hub) by this defect, mm."""
        x = (np.asarray(w_mm, dtype=float) - self.span_position * span_mm) / (0.5 * self.width_mm)
        inside = np.abs(x) < 1.0
        if self.kind == "erosion":
            t = 2.0 * EROSION_TAPER  # the taper in units of the half length
            ramp = np.clip((1.0 - np.abs(x)) / t, 0.0, 1.0)
            d = self.depth_mm * 0.5 * (1.0 - np.cos(math.pi * ramp))
        elif self.kind == "dent":
            d = self.depth_mm * 0.5 * (1.0 + np.cos(math.pi * np.clip(x, -1.0, 1.0)))
        elif self.shape == "v":
            d = self.depth_mm * (1.0 - np.abs(x))
        else:
            d = self.depth_mm * np.sqrt(np.clip(1.0 - x * x, 0.0, 1.0))
        return np.where(inside, d, 0.0)

    def depth_at(self, w_mm: np.ndarray, span_mm: float) -> np.ndarray:
        """Material gone from the edge (cut back into the chord) at ``w_mm``, mm: a notch's or
        erosion's set-back; 0 for a dent, which bends the edge instead (:meth:`bend_at`)."""
        if self.kind == "dent":
            return np.zeros(np.shape(np.asarray(w_mm, dtype=float)))
        return self.profile_at(w_mm, span_mm)

    def bend_at(self, w_mm: np.ndarray, span_mm: float) -> np.ndarray:
        """How far a dent bends the nose back into the chord at ``w_mm``, mm (0 for the other kinds)."""
        if self.kind != "dent":
            return np.zeros(np.shape(np.asarray(w_mm, dtype=float)))
        return self.profile_at(w_mm, span_mm)


@dataclass(frozen=True)
class AccessPort:
    """Where the guide enters the engine (engine frame)."""

    name: str
    centre_mm: np.ndarray
    axis: np.ndarray
    diameter_mm: float


@dataclass(frozen=True)
class World:
    """The engine mock-up: immutable; arrays are read-only.

    Build it with :func:`load_world`. Blade state that changes (material removed by the cutter)
    lives in :class:`skills.world.material.BladeMaterial`, not here.
    """

    name: str
    description: str
    annulus: Annulus
    rows: tuple[Row, ...]
    defects: tuple[NotchSpec, ...]
    access_port: AccessPort
    engine_from_base: np.ndarray
    source: str = field(default="", compare=False)

    # ------------------------------------------------------------------ frames
    @cached_property
    def base_from_engine(self) -> np.ndarray:
        """Inverse of :attr:`engine_from_base` (read-only)."""
        T = np.eye(4)
        R = self.engine_from_base[:3, :3]
        T[:3, :3] = R.T
        T[:3, 3] = -R.T @ self.engine_from_base[:3, 3]
        return _ro(T)

    @property
    def guide_exit(self) -> np.ndarray:
        """Pose of the guide exit (= the base frame) in the engine frame, 4x4."""
        return self.engine_from_base

    def to_engine(self, points_base_mm: np.ndarray) -> np.ndarray:
        """Base-frame points (N, 3) to the engine frame."""
        p = np.asarray(points_base_mm, dtype=float)
        return p @ self.engine_from_base[:3, :3].T + self.engine_from_base[:3, 3]

    def to_base(self, points_engine_mm: np.ndarray) -> np.ndarray:
        """Engine-frame points (N, 3) to the base frame."""
        p = np.asarray(points_engine_mm, dtype=float)
        return p @ self.base_from_engine[:3, :3].T + self.base_from_engine[:3, 3]

    # ------------------------------------------------------------------ blades
    def row(self, name: str) -> Row:
        """The row called ``name`` (KeyError naming the rows otherwise)."""
        for r in self.rows:
            if r.name == name:
                return r
        raise KeyError(f"no row {name!r} in world {self.name!r} (rows: {', '.join(r.name for r in self.rows)})")

    def blade(self, blade: str) -> tuple[Row, int]:
        """(row, index) of a blade named ``<row>/<kk>``."""
        row_name, _, idx = blade.rpartition("/")
        if not row_name or not idx.isdigit():
            raise KeyError(f"blade name {blade!r} must read <row>/<index>, e.g. 'ipc_r1/00'")
        row = self.row(row_name)
        k = int(idx)
        if not 0 <= k < row.count:
            raise KeyError(f"row {row.name!r} has aerofoils 00..{row.count - 1:02d}, not {idx}")
        return row, k

    def defects_on(self, blade: str) -> tuple[NotchSpec, ...]:
        """The defects on one blade."""
        return tuple(d for d in self.defects if d.blade == blade)

    def section_frame(self, blade: str) -> np.ndarray:
        """4x4 engine-from-blade frame at the hub leading edge: x along the chord (into the
        blade, at the stagger), y along +n (the section normal, in the tangential plane), z
        radial (along the span). Exact at the stacking line; the blade is stacked radially."""
        row, k = self.blade(blade)
        phi = row.angle_of(k)
        e_r = np.array([0.0, -math.sin(phi), math.cos(phi)])
        e_t = np.array([0.0, -math.cos(phi), -math.sin(phi)])
        e_a = np.array([1.0, 0.0, 0.0])
        st = row.aerofoil.stagger_rad
        x = math.cos(st) * e_a + math.sin(st) * e_t
        y = -math.sin(st) * e_a + math.cos(st) * e_t
        T = np.eye(4)
        T[:3, 0], T[:3, 1], T[:3, 2] = x, y, e_r
        T[:3, 3] = np.array([row.axial_position_mm, 0.0, 0.0]) + row.hub_radius_mm * e_r
        return T

    def edge_frame(self, blade: str, span_position: float, base: bool = True) -> np.ndarray:
        """Frame of the leading edge at a span position (0 hub .. 1 tip), 4x4.

        The frame of ``skills.models.blendplan``: x (u) along the edge toward the tip, y (v) into the
        chord, z = x cross y; origin on the nominal edge. In the base frame if ``base``, else
        the engine frame.
        """
        row, _k = self.blade(blade)
        S = self.section_frame(blade)
        T = np.eye(4)
        T[:3, 0] = S[:3, 2]
        T[:3, 1] = S[:3, 0]
        T[:3, 2] = np.cross(S[:3, 2], S[:3, 0])
        T[:3, 3] = S[:3, 3] + span_position * row.span_mm * S[:3, 2]
        return self.base_from_engine @ T if base else T

    def point_to_blade_local(self, blade: str, points_engine_mm: np.ndarray) -> np.ndarray:
        """Engine points (N, 3) -> (u, n, w) in the blade's cylindrical section coordinates:
        u, n chord coordinates of the section at the point's radius, w = radius - hub radius."""
        row, k = self.blade(blade)
        p = np.atleast_2d(np.asarray(points_engine_mm, dtype=float))
        r = np.hypot(p[:, 1], p[:, 2])
        phi = np.arctan2(-p[:, 1], p[:, 2])
        dphi = (phi - row.angle_of(k) + math.pi) % (2 * math.pi) - math.pi
        at = np.stack([p[:, 0] - row.axial_position_mm, r * dphi], axis=1)
        un = row.aerofoil.to_un(at)
        return np.column_stack([un, r - row.hub_radius_mm])

    def blade_local_to_engine(self, blade: str, unw: np.ndarray) -> np.ndarray:
        """Inverse of :meth:`point_to_blade_local`."""
        row, k = self.blade(blade)
        q = np.atleast_2d(np.asarray(unw, dtype=float))
        at = row.aerofoil.to_at(q[:, :2])
        r = q[:, 2] + row.hub_radius_mm
        phi = row.angle_of(k) + at[:, 1] / r
        return np.column_stack([row.axial_position_mm + at[:, 0], -r * np.sin(phi), r * np.cos(phi)])


# ---------------------------------------------------------------------- loading
_CACHE: dict[tuple[str, float], World] = {}


def load_world(path: str | Path | None = None) -> World:
    """Load and check a world file (default: the shipped Trent-class IPC mock-up).

    Raises:
        FileError: naming the file, line and field of anything missing, out of range or
            inconsistent (a vane wider than its pitch, a defect deeper than the blade, ...).
    """
    p = Path(path) if path is not None else DEFAULT_WORLD
    try:
        mtime = p.stat().st_mtime
    except OSError:
        raise FileError(str(p), 0, 0, "", "file not found", "check the world file's path") from None
    key = (str(p.resolve()), mtime)
    if key not in _CACHE:
        _CACHE[key] = world_from_doc(load_yaml(p))
    return _CACHE[key]


def _vec(doc: Doc, path: tuple, n: int = 3, unit: bool = False) -> np.ndarray:
    v = doc.get(path)
    if not isinstance(v, list) or len(v) != n:
        raise doc.error(path, f"expected a list of {n} numbers, got {v!r}", f"write [{', '.join(['0'] * n)}]")
    out = np.array([doc.number((*path, i)) for i in range(n)])
    if unit:
        nv = np.linalg.norm(out)
        if nv < 1e-9:
            raise doc.error(path, "a direction must not be zero", "give a unit vector")
        if abs(nv - 1.0) > 1e-3:
            raise doc.error(path, f"a direction must be a unit vector (its length is {nv:.6g})", "normalise it")
        out = out / nv
    return out


def _str(doc: Doc, path: tuple) -> str:
    v = doc.get(path)
    if not isinstance(v, str) or not v:
        raise doc.error(path, "missing or not text", "give a name")
    return v


def world_from_doc(doc: Doc) -> World:
    """Build a :class:`World` from a parsed world document (see :func:`load_world`).

    Each part is read and checked in the file's order: the annulus, the rows, the defects,
    the access port and the guide exit.
    """
    if not isinstance(doc.data, dict):
        raise doc.error((), "a world file must be a mapping", "see missions/worlds/trent_ipc_mockup.yaml")
    known = {"name", "description", "annulus", "rows", "defects", "access_port", "guide_exit", "estimates"}
    for k in doc.data:
        if k not in known:
            raise doc.error((k,), f"unknown field {k!r}", f"use one of {sorted(known)}")
    name = _str(doc, ("name",))
    description = doc.get(("description",), "") or ""
    annulus = _annulus_from_doc(doc)
    rows = _rows_from_doc(doc, annulus)
    defects = _defects_from_doc(doc, name, annulus, rows)
    port = _access_port_from_doc(doc)
    exit_T = _guide_exit_from_doc(doc, port, annulus)
    return World(name, str(description), annulus, rows, defects, port, _ro(exit_T), source=doc.file)


def _annulus_from_doc(doc: Doc) -> Annulus:
    """The gas path's walls from ``annulus.stations`` (at least two, increasing along the axis)."""
    st = doc.get(("annulus", "stations"))
    if not isinstance(st, list) or len(st) < 2:
        raise doc.error(("annulus", "stations"), "need at least two stations", "list {x_mm, inner_radius_mm, outer_radius_mm}")
    num = doc.number
    xs: list[float] = []
    ri: list[float] = []
    ro: list[float] = []
    for i in range(len(st)):
        sp = ("annulus", "stations", i)
        x = num((*sp, "x_mm"), unit="mm")
        a = num((*sp, "inner_radius_mm"), minimum=0, exclusive_min=True, unit="mm")
        b = num((*sp, "outer_radius_mm"), minimum=0, exclusive_min=True, unit="mm")
        if xs and x <= xs[-1]:
            raise doc.error((*sp, "x_mm"), f"stations must increase along the axis ({x:g} after {xs[-1]:g})", "sort them downstream")
        if b <= a:
            raise doc.error((*sp, "outer_radius_mm"), f"casing radius {b:g} mm is not outside the hub radius {a:g} mm", "swap or fix them")
        xs.append(x)
        ri.append(a)
        ro.append(b)
    return Annulus(_ro(np.array(xs)), _ro(np.array(ri)), _ro(np.array(ro)))


def _rows_from_doc(doc: Doc, annulus: Annulus) -> tuple[Row, ...]:
    """The vane and blade rows, upstream first, each inside the annulus and clear of the others."""
    rows_raw = doc.get(("rows",))
    if not isinstance(rows_raw, list) or not rows_raw:
        raise doc.error(("rows",), "missing or empty", "list the vane and blade rows, upstream first")
    rows: list[Row] = []
    for i in range(len(rows_raw)):
        rows.append(_row_from_doc(doc, ("rows", i), annulus, rows))
    return tuple(rows)


def _row_from_doc(doc: Doc, rp: tuple[str, int], annulus: Annulus, before: list[Row]) -> Row:
    """One row at ``rp``: its aerofoil fits its pitch, its span the annulus, and it overlaps none of the rows ``before`` it."""
    num = doc.number
    rname = _str(doc, (*rp, "name"))
    if "/" in rname or any(r.name == rname for r in before):
        raise doc.error((*rp, "name"), f"row name {rname!r} is repeated or contains '/'", "give each row its own name")
    kind = doc.get((*rp, "kind"))
    if kind not in ("vane", "blade"):
        raise doc.error((*rp, "kind"), f"kind must be 'vane' or 'blade', got {kind!r}")
    cnt = num((*rp, "count"), minimum=2, maximum=400)
    if cnt != int(cnt):
        raise doc.error((*rp, "count"), "must be a whole number")
    xa = num((*rp, "axial_position_mm"), unit="mm")
    phase = math.radians(num((*rp, "phase_deg"), required=False, default=0.0, minimum=-360, maximum=360, unit="deg"))
    chord = num((*rp, "chord_mm"), minimum=0, exclusive_min=True, maximum=500, unit="mm")
    stagger = math.radians(num((*rp, "stagger_deg"), minimum=-75, maximum=75, unit="deg"))
    camber = num((*rp, "camber"), minimum=-0.2, maximum=0.2)
    thick = num((*rp, "thickness"), minimum=0.005, maximum=0.3)
    gap = num((*rp, "tip_gap_mm"), required=False, default=0.0, minimum=0, unit="mm") if kind == "blade" else 0.0
    foil = Aerofoil(chord, stagger, camber, thick)
    a0, a1 = foil.axial_extent_mm
    hub = float(annulus.inner_at(xa + 0.5 * (a0 + a1)))
    tip = float(annulus.outer_at(xa + 0.5 * (a0 + a1))) - gap
    if xa + a0 < annulus.x_mm[0] or xa + a1 > annulus.x_mm[-1]:
        raise doc.error(
            (*rp, "axial_position_mm"),
            f"the row spans x = {xa + a0:.1f}..{xa + a1:.1f} mm, outside the annulus ({annulus.x_mm[0]:g}..{annulus.x_mm[-1]:g} mm)",
            "move the row or extend the annulus stations",
        )
    if tip - hub < 5.0:
        raise doc.error((*rp, "tip_gap_mm"), f"leaves a span of {tip - hub:.1f} mm", "reduce the tip gap")
    row = Row(rname, str(kind), int(cnt), xa, phase, foil, gap, hub, tip)
    pitch_hub = hub * row.pitch_rad
    if foil.tangential_extent_mm >= pitch_hub or row.throat_mm(hub) <= 0.5:
        what = "vane" if kind == "vane" else "blade"
        raise doc.error(
            (*rp, "chord_mm"),
            f"a {what} {foil.tangential_extent_mm:.1f} mm wide (chord {chord:g} mm at {math.degrees(stagger):g} deg stagger) "
            f"does not fit its {pitch_hub:.1f} mm pitch at the hub (throat {row.throat_mm(hub):.1f} mm)",
            "reduce chord_mm, stagger_deg or thickness, or the count",
        )
    for prev in before:
        p0, p1 = prev.axial_position_mm + prev.aerofoil.axial_extent_mm[0], prev.axial_position_mm + prev.aerofoil.axial_extent_mm[1]
        if xa + a0 < p1 and p0 < xa + a1:
            raise doc.error(
                (*rp, "axial_position_mm"),
                f"row {rname!r} (x = {xa + a0:.1f}..{xa + a1:.1f} mm) overlaps row {prev.name!r} ({p0:.1f}..{p1:.1f} mm)",
                "leave an axial gap between rows",
            )
    return row


def _defects_from_doc(doc: Doc, name: str, annulus: Annulus, rows: tuple[Row, ...]) -> tuple[NotchSpec, ...]:
    """The leading-edge notches (``defects``, may be absent), each on a blade of ``rows``."""
    draw = doc.get(("defects",), [])
    if draw is None:
        draw = []
    if not isinstance(draw, list):
        raise doc.error(("defects",), "must be a list")
    # the rows alone, to look the blades up
    blades = World(name, "", annulus, rows, (), AccessPort("", np.zeros(3), np.array([1.0, 0, 0]), 1.0), np.eye(4))
    defects: list[NotchSpec] = []
    for i in range(len(draw)):
        defects.append(_defect_from_doc(doc, ("defects", i), blades, defects))
    return tuple(defects)


def _defect_from_doc(doc: Doc, dp: tuple[str, int], blades: World, before: list[NotchSpec]) -> NotchSpec:
    """One notch at ``dp``: on a blade of ``blades``, within its chord and span, clear of the notches ``before`` it."""
    num = doc.number
    bname = _str(doc, (*dp, "blade"))
    kind = doc.get((*dp, "kind"), "notch")
    if kind not in KINDS:
        raise doc.error((*dp, "kind"), f"unknown defect kind {kind!r}", f"use one of {list(KINDS)}")
    try:
        row, _k = blades.blade(bname)
    except KeyError as exc:
        raise doc.error((*dp, "blade"), str(exc.args[0]), "name a blade as <row>/<index>") from None
    span_pos = num((*dp, "span_position"), minimum=0, maximum=1)
    width = num((*dp, "width_mm"), minimum=0, exclusive_min=True, unit="mm")
    depth = num((*dp, "depth_mm"), minimum=0, exclusive_min=True, unit="mm")
    if kind == "notch":
        shape = doc.get((*dp, "shape"), "u")
        if shape not in SHAPES:
            raise doc.error((*dp, "shape"), f"unknown notch shape {shape!r}", f"use one of {list(SHAPES)}")
    else:
        shape = ""
        if doc.get((*dp, "shape")) is not None:
            raise doc.error((*dp, "shape"), f"a {kind} has no shape", "leave shape out (it is a notch's: u or v)")
        _check_kind_size(doc, dp, str(kind), depth, width)
    max_depth = 0.5 * row.aerofoil.chord_mm
    if depth >= max_depth:
        raise doc.error(
            (*dp, "depth_mm"),
            f"a notch {depth:g} mm deep is deeper than the blade allows (chord {row.aerofoil.chord_mm:g} mm; at most half of it)",
            "reduce depth_mm",
        )
    w_c = span_pos * row.span_mm
    if w_c - 0.5 * width < 0.0 or w_c + 0.5 * width > row.span_mm:
        raise doc.error(
            (*dp, "width_mm"),
            f"a notch {width:g} mm wide at span position {span_pos:g} runs off the {row.span_mm:.1f} mm span",
            "move it inward or make it narrower",
        )
    for other in before:
        if other.blade == bname and abs(other.span_position * row.span_mm - w_c) < 0.5 * (other.width_mm + width):
            raise doc.error((*dp, "span_position"), "overlaps another defect on the same blade", "merge them or move one")
    return NotchSpec(bname, span_pos, width, depth, str(shape), str(kind))


#: (largest depth mm, smallest and largest length mm) the world holds of each kind but the notch
#: (a notch: any depth under half the chord): erosion is worn a little over a band, a dent is a
#: local bend a few millimetres long
KIND_SIZES = {"erosion": (0.5, 2.0, 12.0), "dent": (1.0, 1.0, 8.0)}


def _check_kind_size(doc: Doc, dp: tuple[str, int], kind: str, depth: float, width: float) -> None:
    """An erosion band or a dent within the sizes the world holds (:data:`KIND_SIZES`)."""
    dmax, lmin, lmax = KIND_SIZES[kind]
    if depth > dmax:
        raise doc.error((*dp, "depth_mm"), f"a {kind} {depth:g} mm deep is deeper than the {dmax:g} mm the world holds", "reduce depth_mm")
    if not lmin <= width <= lmax:
        raise doc.error(
            (*dp, "width_mm"), f"a {kind} {width:g} mm long is outside the {lmin:g}-{lmax:g} mm the world holds", "change width_mm"
        )


def _access_port_from_doc(doc: Doc) -> AccessPort:
    """The borescope port the guide tube enters by."""
    pp = ("access_port",)
    return AccessPort(
        name=_str(doc, (*pp, "name")),
        centre_mm=_ro(_vec(doc, (*pp, "centre_mm"))),
        axis=_ro(_vec(doc, (*pp, "axis"), unit=True)),
        diameter_mm=doc.number((*pp, "diameter_mm"), minimum=0, exclusive_min=True, unit="mm"),
    )


def _guide_exit_from_doc(doc: Doc, port: AccessPort, annulus: Annulus) -> np.ndarray:
    """The guide exit's frame (4x4, engine frame): at the port's opening, in the gas path, with perpendicular axes."""
    gp = ("guide_exit",)
    pos = _vec(doc, (*gp, "position_mm"))
    xa_ = _vec(doc, (*gp, "x_axis"), unit=True)
    za_ = _vec(doc, (*gp, "z_axis"), unit=True)
    if abs(float(xa_ @ za_)) > 1e-3:
        raise doc.error((*gp, "z_axis"), f"must be perpendicular to x_axis (dot product {float(xa_ @ za_):.4g})", "fix one of them")
    za_ = za_ - (za_ @ xa_) * xa_
    za_ /= np.linalg.norm(za_)
    T = np.eye(4)
    T[:3, 0], T[:3, 1], T[:3, 2], T[:3, 3] = xa_, np.cross(za_, xa_), za_, pos
    off = pos - port.centre_mm
    lateral = np.linalg.norm(off - (off @ port.axis) * port.axis)
    if lateral > 0.5 * port.diameter_mm or abs(off @ port.axis) > port.diameter_mm:
        raise doc.error(
            (*gp, "position_mm"),
            f"the guide exit is {np.linalg.norm(off):.1f} mm from the access port centre, outside its {port.diameter_mm:g} mm opening",
            "place the exit at the port",
        )
    r_exit = math.hypot(pos[1], pos[2])
    if annulus.x_mm[0] <= pos[0] <= annulus.x_mm[-1] and not (annulus.inner_at(pos[0]) < r_exit < annulus.outer_at(pos[0])):
        raise doc.error((*gp, "position_mm"), f"the guide exit (radius {r_exit:.1f} mm) is inside a wall", "place it in the gas path")
    return T
