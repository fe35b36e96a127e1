"""Triangle meshes of the mock-up (trimesh, engine frame, mm): walls and aerofoils.

Used by the tip-camera renderer, the Rerun recording and the path planner. Aerofoils are
lofted through section outlines at span stations; an aerofoil whose leading edge has been cut
(a notch, a blend) is lofted at the fine span stations of its
:class:`~skills.world.material.BladeMaterial`, each outline cut flat at that station's depth.
"""

from __future__ import annotations

import math
import weakref

import numpy as np
import trimesh

from skills.world.material import BladeMaterial, as_built_materials
from skills.world.model import DENT_REACH_MM, Annulus, Row, World

__all__ = [
    "RING_POINTS",
    "MERGE_FLAT_MM",
    "section_rings_un",
    "aerofoil_mesh",
    "aerofoil_triangles",
    "flat_stations_merged",
    "wall_mesh",
    "world_meshes",
    "loft",
]

RING_POINTS = 32  # chordwise stations per side of an outline (clustered at the leading edge)


def section_rings_un(row: Row, u_start_mm: np.ndarray, m: int = RING_POINTS, bend_mm: np.ndarray | None = None) -> np.ndarray:
    """Outlines (S, 2m, 2) in (u, n), one per station, each cut flat at ``u_start_mm[s]``; with
    ``bend_mm``, each bent back into the chord by ``bend_mm[s]`` at the nose, less linearly to
    nothing at ``DENT_REACH_MM`` (a dent: the nose keeps its round)."""
    foil = row.aerofoil
    us = np.asarray(u_start_mm, dtype=float)[:, None]
    s = np.power(0.5 * (1.0 - np.cos(np.linspace(0.0, math.pi, m))), 1.4)[None, :]  # first stations ~0.02, 0.1, 0.3 mm
    u = us + (foil.chord_mm - us) * s
    c = foil.camber_n(u)
    h = foil.half_thickness(u)
    if bend_mm is not None:
        b = np.asarray(bend_mm, dtype=float)[:, None]
        u = u + b * np.clip(1.0 - u / DENT_REACH_MM, 0.0, 1.0)
    upper = np.stack([u, c + h], axis=-1)
    lower = np.stack([u, c - h], axis=-1)[:, ::-1]
    return np.concatenate([upper, lower], axis=1)


def loft(rings: np.ndarray, cap: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """Vertices and faces of a loft through closed rings (S, M, 3) of equal size.

    Rings of 2m points (+n side, then -n side reversed) are capped by pairing the two sides.
    """
    S, M, _ = rings.shape
    V = rings.reshape(-1, 3)
    i = np.arange(S - 1)[:, None] * M
    j = np.arange(M)[None, :]
    jn = (j + 1) % M
    a, b, c, d = i + j, i + jn, i + M + jn, i + M + j
    F = np.concatenate([np.stack([a, b, c], -1).reshape(-1, 3), np.stack([a, c, d], -1).reshape(-1, 3)])
    if cap and M % 2 == 0:
        m = M // 2
        k = np.arange(m - 1)
        caps = []
        for base, flip in ((0, False), ((S - 1) * M, True)):
            up0, up1 = base + k, base + k + 1
            lo0, lo1 = base + M - 1 - k, base + M - 2 - k
            t1 = np.stack([up0, lo0, up1], -1)
            t2 = np.stack([up1, lo0, lo1], -1)
            t = np.concatenate([t1, t2])
            caps.append(t[:, ::-1] if flip else t)
        F = np.concatenate([F, *caps])
    return V, F


def _rings_engine(
    world: World, row: Row, k: int, w_mm: np.ndarray, u_start_mm: np.ndarray, m: int, bend_mm: np.ndarray | None = None
) -> np.ndarray:
    un = section_rings_un(row, u_start_mm, m, bend_mm)
    at = row.aerofoil.to_at(un)
    r = (row.hub_radius_mm + np.asarray(w_mm, dtype=float))[:, None]
    phi = row.angle_of(k) + at[..., 1] / r
    x = row.axial_position_mm + at[..., 0]
    return np.stack([x, -r * np.sin(phi), r * np.cos(phi)], axis=-1)


MERGE_FLAT_MM = 4.0  # longest run of uncut-depth stations lofted as one (the material's coarse spacing)


def flat_stations_merged(w_mm: np.ndarray, u_start_mm: np.ndarray, max_gap_mm: float = MERGE_FLAT_MM) -> np.ndarray:
    """Indices of the span stations to loft through: every station where the cut depth changes
    on either side, the two ends, and, along a run of one depth, stations at most
    ``max_gap_mm`` apart.

    Along a run of one depth the outlines differ only in radius, so the loft through the run's
    ends is the same surface to within the sagitta of ``t / r`` over the gap (t^2 L^2 / (8 r^3),
    under 0.0001 mm here), while the 0.02 mm material stations made long sliver triangles (most
    of a frame's ray-casting time went on the notched blade).
    """
    w = np.asarray(w_mm, dtype=float)
    u = np.asarray(u_start_mm, dtype=float)
    n = len(w)
    keep = np.zeros(n, dtype=bool)
    keep[[0, -1]] = True
    change = u[1:] != u[:-1] if u.ndim == 1 else np.any(u[1:] != u[:-1], axis=1)
    keep[1:] |= change
    keep[:-1] |= change
    idx = np.flatnonzero(keep)
    out = [int(idx[0])]
    for b in idx[1:]:
        while w[b] - w[out[-1]] > max_gap_mm:  # fill a long run: the farthest station within the gap
            out.append(max(int(np.searchsorted(w, w[out[-1]] + max_gap_mm, side="right")) - 1, out[-1] + 1))
        if b != out[-1]:
            out.append(int(b))
    return np.asarray(out)


def _aerofoil_loft(
    world: World, row: Row, k: int, material: BladeMaterial | None, n_span: int, merge_flat: bool
) -> tuple[np.ndarray, np.ndarray]:
    bend = None
    if material is None:
        w = np.linspace(-2.0, row.span_mm, n_span)  # 2 mm into the hub
        u0 = np.zeros_like(w)
    else:
        w, u0 = material.mesh_stations()
        b = material.mesh_bend()
        bend = b if np.any(b > 0.0) else None
        if merge_flat:
            keep = flat_stations_merged(w, u0 if bend is None else np.column_stack([u0, bend]))
            w, u0 = w[keep], u0[keep]
            bend = None if bend is None else bend[keep]
    rings = _rings_engine(world, row, k, w, u0, RING_POINTS, bend)
    return loft(rings)


def aerofoil_mesh(
    world: World, row: Row, k: int, material: BladeMaterial | None = None, n_span: int = 6, merge_flat: bool = True
) -> trimesh.Trimesh:
    """Mesh of aerofoil k of a row; cut to ``material``'s leading-edge profile if given.

    ``merge_flat``: loft a run of material stations of one depth through its ends only
    (:func:`flat_stations_merged`); False lofts through every material station.
    """
    V, F = _aerofoil_loft(world, row, k, material, n_span, merge_flat)
    return trimesh.Trimesh(vertices=V, faces=F, process=False)


def aerofoil_triangles(
    world: World, row: Row, k: int, material: BladeMaterial | None = None, n_span: int = 6, merge_flat: bool = True
) -> np.ndarray:
    """The triangles (T, 3, 3) of :func:`aerofoil_mesh`, mm, without making a ``trimesh.Trimesh``.

    For code that re-meshes a blade again and again (the tip cameras after every cut): a
    ``Trimesh`` holds reference cycles (its caches, ray and proximity helpers), so each one
    dropped is freed only by Python's full garbage collection, which a long-running process
    reaches rarely; the simulated pack grew by about 5 MB a demo that way until it came.
    """
    V, F = _aerofoil_loft(world, row, k, material, n_span, merge_flat)
    return V[F]


def wall_mesh(annulus: Annulus, which: str, n_theta: int = 360, dx_mm: float = 20.0) -> trimesh.Trimesh:
    """Surface of revolution of the hub (``inner``) or casing (``outer``), normals into the gas path."""
    xs = [annulus.x_mm[0]]
    for x0, x1 in zip(annulus.x_mm[:-1], annulus.x_mm[1:]):
        n = max(1, int(math.ceil((x1 - x0) / dx_mm)))
        xs.extend(np.linspace(x0, x1, n + 1)[1:])
    x = np.array(xs)
    r = annulus.inner_at(x) if which == "inner" else annulus.outer_at(x)
    th = np.linspace(0.0, 2.0 * math.pi, n_theta, endpoint=False)
    rings = np.stack(
        [np.broadcast_to(x[:, None], (len(x), n_theta)), -r[:, None] * np.sin(th)[None, :], r[:, None] * np.cos(th)[None, :]], -1
    )
    V, F = loft(rings, cap=False)
    mesh = trimesh.Trimesh(vertices=V, faces=F, process=False)
    # orient normals toward the gas path: outward on the hub, inward on the casing
    c = mesh.triangles_center
    radial = np.column_stack([np.zeros(len(c)), c[:, 1], c[:, 2]])
    s = np.einsum("ij,ij->i", mesh.face_normals, radial)
    want_out = which == "inner"
    if (np.median(s) > 0) != want_out:
        mesh.faces = mesh.faces[:, ::-1]
    return mesh


def world_meshes(world: World, blade_state: dict[str, BladeMaterial] | None = None) -> dict[str, trimesh.Trimesh]:
    """Triangle meshes (trimesh, engine frame, mm) of every surface of ``world``, by surface name.

    Names: ``annulus/inner``, ``annulus/outer`` and ``<row>/<kk>`` for every aerofoil.
    ``blade_state`` maps blade names to :class:`~skills.world.material.BladeMaterial` for
    blades whose leading edge has changed; blades it does not name are as built (their
    defects cut in, :func:`skills.world.material.as_built_materials`). Without a
    ``blade_state`` the set is built once per world and shared: do not modify its meshes.
    """
    if blade_state:
        return _build_meshes(world, blade_state)
    key = id(world)
    hit = _DEFAULT_MESHES.get(key)
    if hit is None or hit[0]() is not world:
        hit = (weakref.ref(world), _build_meshes(world, {}))
        _DEFAULT_MESHES[key] = hit
        weakref.finalize(world, _DEFAULT_MESHES.pop, key, None)
    return dict(hit[1])


#: the as-built meshes of each world by id, built once (a World is immutable); dropped with the world
_DEFAULT_MESHES: dict[int, tuple[weakref.ref[World], dict[str, trimesh.Trimesh]]] = {}


def _build_meshes(world: World, blade_state: dict[str, BladeMaterial]) -> dict[str, trimesh.Trimesh]:
    state = {**as_built_materials(world), **blade_state}
    out: dict[str, trimesh.Trimesh] = {
        "annulus/inner": wall_mesh(world.annulus, "inner"),
        "annulus/outer": wall_mesh(world.annulus, "outer"),
    }
    for row in world.rows:
        for k in range(row.count):
            name = row.blade_name(k)
            out[name] = aerofoil_mesh(world, row, k, state.get(name))
    return out
