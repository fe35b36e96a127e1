"""The two tip cameras: a stereo pair rendered from the TCP pose by ray casting the mock-up.

Camera frames (``skills.pack.protocol.CameraFrame``): each camera looks along its +z, image x to the
right, y down. On the end-effector both look along the TCP's +x (the arm's heading); image
right is the TCP's -y and image down its -z; the left camera sits ``baseline/2`` along the
TCP's +y, the right one ``baseline/2`` along -y. The pair is therefore rectified: a point at
depth Z appears ``fx * baseline / Z`` pixels further right in the left image than in the right.

Rendering casts rays (Intel Embree through ``embreex``, two threads) against the world's
meshes in the engine frame: first at every 4th pixel in x and y, then at every other pixel
except in the far field (4x cells beyond ``detail_mm`` on one surface, without a depth step,
whose samples in between are interpolated); where the half-resolution samples disagree (a
change of surface or a depth step) within ``detail_mm``, at every pixel, elsewhere the shading
is interpolated; then 16 more rays (n-rooks pattern) in each pixel that straddles an edge, so
silhouettes are anti-aliased to 1/16 pixel. Shading is Lambertian under a point light at the
TCP with inverse-square fall-off (near surfaces bright, the far engine dim), encoded with
gamma 2.2, plus sensor noise of about 1 grey level (one of a fixed bank of noise frames,
chosen per frame).

Ray directions are rotated without BLAS, shading works on the casts' own arrays, and the far
field and the edges beyond ``detail_mm`` (the dim vanes behind the blade, not measured) take
fewer rays: what a frame costs and why, ``docs/world.md`` (``bench/bench_world.py``).
Blades whose leading edge has been cut are meshed from their
:class:`~skills.world.material.BladeMaterial`, so the cameras see notches and blends.
"""

from __future__ import annotations

import math
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np
from numpy.lib.stride_tricks import as_strided

from skills.models.arm import Cameras
from skills.world.material import BladeMaterial
from skills.world.meshes import aerofoil_triangles, world_meshes
from skills.world.model import World

__all__ = ["Intrinsics", "StereoPair", "Renderer", "camera_poses", "intrinsics", "render_stereo", "CAMERA_NAMES"]

CAMERA_NAMES = ("left", "right")
_N_EDGE = 16
_EDGE_SAMPLES = np.column_stack(
    [(np.arange(_N_EDGE) + 0.5) / _N_EDGE, ((5 * np.arange(_N_EDGE)) % _N_EDGE + 0.5) / _N_EDGE]
)  # n-rooks (a rank-1 lattice): 16 distinct columns and rows within the pixel (0..1), so an edge is placed to 1/16 px


@dataclass(frozen=True)
class Intrinsics:
    """Pinhole intrinsics in pixels (no distortion)."""

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float

    def matrix(self) -> np.ndarray:
        """The 3x3 camera matrix K."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])


@dataclass(frozen=True)
class StereoPair:
    """Two rendered images with their poses (base frame, 4x4) and intrinsics."""

    left: np.ndarray
    right: np.ndarray
    left_pose: np.ndarray
    right_pose: np.ndarray
    intrinsics: Intrinsics
    baseline_mm: float


def intrinsics(cameras: Cameras) -> Intrinsics:
    """Intrinsics from the robot file's camera block (horizontal field of view, square pixels)."""
    fx = 0.5 * cameras.width_px / math.tan(0.5 * cameras.fov_rad)
    return Intrinsics(cameras.width_px, cameras.height_px, fx, fx, 0.5 * (cameras.width_px - 1), 0.5 * (cameras.height_px - 1))


_R_TCP_CAM = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])  # columns: camera x, y, z in the TCP frame


def camera_poses(tcp_pose_base: np.ndarray, cameras: Cameras) -> dict[str, np.ndarray]:
    """Poses (base frame, 4x4) of the left and right cameras for a TCP pose."""
    T = np.asarray(tcp_pose_base, dtype=float)
    out = {}
    for name, sign in (("left", 1.0), ("right", -1.0)):
        C = np.eye(4)
        C[:3, :3] = T[:3, :3] @ _R_TCP_CAM
        C[:3, 3] = T[:3, 3] + sign * 0.5 * cameras.baseline_mm * T[:3, 1]
        out[name] = C
    return out


def _rotate(d: np.ndarray, R32: np.ndarray) -> np.ndarray:
    """``d @ R32`` for (N, 3) float32 directions, without BLAS: a BLAS product this size runs
    on two threads whose workers then spin for ~0.1 s, doubling a frame's CPU time."""
    out = d[:, 0:1] * R32[0]
    out += d[:, 1:2] * R32[1]
    out += d[:, 2:3] * R32[2]
    return out


def _steps(ob: np.ndarray, f: np.ndarray, rel: float) -> np.ndarray:
    """Pixels next to a change of surface or a depth step larger than ``rel`` (``f``: finite depths)."""
    e = np.zeros(ob.shape, dtype=bool)
    for a, b in (
        ((slice(1, None), slice(None)), (slice(None, -1), slice(None))),
        ((slice(None), slice(1, None)), (slice(None), slice(None, -1))),
    ):
        fa, fb = f[a], f[b]
        d = (ob[a] != ob[b]) | (np.abs(fa - fb) > rel * np.minimum(fa, fb))
        e[a] |= d
        e[b] |= d
    return e


class Renderer:
    """Renders camera images of one world; the scene is built once and rebuilt only when a
    blade's material changes.

    Args:
        world: the mock-up.
        cameras: the robot file's camera block.
        gain: brightness of a surface facing the light at 15 mm is about ``gain`` grey levels.
        noise_dn: standard deviation of the sensor noise, grey levels.
        threads: ray-casting threads.
        range_mm: rays end here (the light has fallen off to darkness); only surfaces within
            it are put in the scene.
        gamma: the sensor's encoding, grey = 255 (E / E_max)^(1 / gamma).
        detail_mm: edges nearer than this are rendered at full resolution and anti-aliased;
            farther ones (dim) keep the half-resolution samples. 50 mm: beyond the farthest
            stand-off measured (40 mm in ``bench/bench_world.py``); it was 80 mm, which spent
            two thirds of the anti-aliasing rays on the vanes behind the blade.
        quarter_far: cast the half-resolution samples of the far field (beyond ``detail_mm``,
            one surface, no depth step) only at every 4th pixel and interpolate the others;
            False casts every half-resolution sample.
    """

    _merge_flat = True  # a blade's runs of one cut depth are lofted through their ends (skills.world.meshes)

    def __init__(
        self,
        world: World,
        cameras: Cameras,
        gain: float = 200.0,
        noise_dn: float = 1.0,
        threads: int = 2,
        range_mm: float = 250.0,
        gamma: float = 2.2,
        detail_mm: float = 50.0,
        quarter_far: bool = True,
    ) -> None:
        try:
            from embreex import rtcore_scene  # noqa: F401
        except ImportError as exc:  # pragma: no cover - depends on the install
            raise ImportError("the tip-camera renderer needs embreex (pip install embreex): Intel Embree ray casting") from exc
        self.world = world
        self.cameras = cameras
        self.K = intrinsics(cameras)
        self.gain = float(gain) * 15.0**2
        self.noise_dn = float(noise_dn)
        self._pool = ThreadPoolExecutor(max(1, threads)) if threads > 1 else None
        self._threads = max(1, threads)
        self.range_mm = float(range_mm)
        self.detail_mm = float(detail_mm)
        self.quarter_far = bool(quarter_far)
        self.gamma = float(gamma)
        meshes = world_meshes(world)
        self._tris: dict[str, np.ndarray] = {}
        for n, m in meshes.items():
            tri = np.asarray(m.triangles, dtype=np.float64)
            if n.startswith("annulus/"):  # walls in angular sectors, so that only nearby ones are in the scene
                c = tri.mean(axis=1)
                sector = ((np.arctan2(-c[:, 1], c[:, 2]) + math.pi) / (2 * math.pi) * 36).astype(int) % 36
                for k in range(36):
                    self._tris[f"{n}#{k:02d}"] = tri[sector == k]
            else:
                self._tris[n] = tri
        self._names = list(self._tris)
        self._boxes: dict[str, tuple[np.ndarray, np.ndarray]] = {}
        self._versions: dict[str, tuple[int, int]] = {d.blade: (0, -1) for d in world.defects}  # (material id, version)
        self._materials: dict[str, BladeMaterial] = {}
        self._scene: Any = None
        self._origin = np.zeros(3)
        self._albedo = {
            n: 0.55 if n.startswith("annulus") else (0.85 if world.row(n.split("/")[0]).kind == "blade" else 0.7) for n in self._names
        }
        self._selected: tuple[str, ...] = ()
        H, W = self.K.height, self.K.width
        yc, xc = np.arange(0, H, 2), np.arange(0, W, 2)
        self._coarse_shape = (len(yc), len(xc))
        v, u = np.meshgrid(yc, xc, indexing="ij")
        self._coarse_pix = np.column_stack([u.ravel(), v.ravel()]).astype(np.float64)
        dc = np.column_stack([(u.ravel() - self.K.cx) / self.K.fx, (v.ravel() - self.K.cy) / self.K.fy, np.ones(u.size)])
        self._coarse_dirs = (dc / np.linalg.norm(dc, axis=1)[:, None]).astype(np.float32)
        my, mx = np.meshgrid(np.arange(H) / 2.0, np.arange(W) / 2.0, indexing="ij")
        self._map_x, self._map_y = mx.astype(np.float32), my.astype(np.float32)
        # the far field first at every 4th pixel: those samples' places in the half-resolution grid,
        # the 4x cell each half-resolution sample lies in, and the half-resolution samples past the
        # last 4x row or column (always cast)
        hc, wc = self._coarse_shape
        r4, c4 = np.arange(0, hc, 2), np.arange(0, wc, 2)
        self._quarter_shape = (len(r4), len(c4))
        self._quarter_idx = (r4[:, None] * wc + c4[None, :]).ravel()
        self._cell_r = np.minimum(np.arange(hc) // 2, len(r4) - 2)
        self._cell_c = np.minimum(np.arange(wc) // 2, len(c4) - 2)
        corner = np.zeros((hc, wc), dtype=bool)
        corner[::2, ::2] = True
        self._corner2 = corner
        self._edge2 = np.zeros((hc, wc), dtype=bool)
        self._edge2[2 * (len(r4) - 1) + 1 :, :] = True
        self._edge2[:, 2 * (len(c4) - 1) + 1 :] = True
        qy, qx = np.meshgrid(np.arange(hc) / 2.0, np.arange(wc) / 2.0, indexing="ij")
        self._qmap_x, self._qmap_y = qx.astype(np.float32), qy.astype(np.float32)
        self.last_stats: dict[str, int] = {}
        self.last_surfaces = np.zeros((H, W), dtype=int)
        # ray directions in the camera frame of every pixel centre (rotated per frame), float32 as cast
        fy_, fx_ = np.divmod(np.arange(H * W), W)
        full = np.empty((H * W, 3), dtype=np.float32)
        full[:, 0] = (fx_ - self.K.cx) / self.K.fx
        full[:, 1] = (fy_ - self.K.cy) / self.K.fy
        full[:, 2] = 1.0
        full /= np.sqrt((full * full).sum(axis=1))[:, None]
        self._full_dirs = full
        self._kernel = np.ones((3, 3), np.uint8)
        self._gamma_lut = (255.0 * np.power(np.arange(4096) / 16.0 / 255.0, 1.0 / self.gamma)).astype(np.float32)
        self._gamma_lut64 = self._gamma_lut.astype(np.float64)
        bank = np.random.default_rng(12345)
        self._noise_bank = [bank.normal(0.0, self.noise_dn, (H, W)).astype(np.float32) for _ in range(4)]
        self._noise_bank64 = [b.astype(np.float64) for b in self._noise_bank]  # the sum is taken in float64
        self._zero64 = np.zeros((H, W))

    # ------------------------------------------------------------------ scene
    def set_blade_state(self, blade_state: dict[str, BladeMaterial] | None) -> None:
        """Use these blades' current material (re-meshed when it is another material or its version changed)."""
        for name, mat in (blade_state or {}).items():
            self._materials[name] = mat
        for name, mat in self._materials.items():
            if self._versions.get(name) != (id(mat), mat.version):
                row, k = self.world.blade(name)
                # plain arrays, no trimesh.Trimesh: a dropped Trimesh is cyclic garbage (meshes.aerofoil_triangles)
                self._tris[name] = np.asarray(aerofoil_triangles(self.world, row, k, mat, merge_flat=self._merge_flat), dtype=np.float64)
                self._boxes.pop(name, None)
                self._versions[name] = (id(mat), mat.version)
                if name in self._selected:
                    self._scene = None

    def turn_row(self, world: World, row_name: str, delta_rad: float) -> None:
        """Turn the aerofoils of one row by ``delta_rad`` about the engine's +X axis (a turning
        tool's rotor stage), ``world`` being the world with the row where it now is: their
        triangles are rotated, not meshed again (a few ms, where a new renderer takes about a second)."""
        c, s = math.cos(float(delta_rad)), math.sin(float(delta_rad))
        prefix = f"{row_name}/"
        for name, tri in self._tris.items():
            if name.startswith(prefix):
                y, z = tri[..., 1], tri[..., 2]
                rot = tri.copy()
                rot[..., 1] = y * c - z * s  # phi -> phi + delta, with y = -r sin(phi), z = r cos(phi)
                rot[..., 2] = z * c + y * s
                self._tris[name] = rot
                self._boxes.pop(name, None)
        self.world = world
        self._selected = ()
        self._scene = None

    def _select(self, eye: np.ndarray) -> None:
        """Put the surfaces within range of the eye in the scene (rebuilt when that set changes)."""
        if len(self._boxes) != len(self._names):
            for n in self._names:
                if n not in self._boxes:
                    t = self._tris[n].reshape(-1, 3)
                    self._boxes[n] = (t.min(axis=0), t.max(axis=0)) if len(t) else (np.full(3, np.inf), np.full(3, -np.inf))
            self._box_lo = np.array([self._boxes[n][0] for n in self._names])
            self._box_hi = np.array([self._boxes[n][1] for n in self._names])
        gap = np.maximum(np.maximum(self._box_lo - eye, eye - self._box_hi), 0.0)
        near = np.einsum("ij,ij->i", gap, gap) < self.range_mm**2
        sel = [n for n, f in zip(self._names, near) if f]
        key = tuple(sel)
        if key != self._selected:
            self._selected = key
            self._scene = None

    def _build(self) -> None:
        from embreex import rtcore_scene as rtcs
        from embreex.mesh_construction import TriangleMesh

        allt = [self._tris[n] for n in self._selected] or [np.full((1, 3, 3), 1e9)]
        albedo_of = np.array([self._albedo[n] for n in self._selected] or [0.0], dtype=np.float32)
        offsets = np.cumsum([0] + [len(t) for t in allt])
        T = np.concatenate(allt)
        self._origin = T.reshape(-1, 3).mean(axis=0)
        sc = rtcs.EmbreeScene()
        TriangleMesh(sc, (T - self._origin).astype(np.float32))
        self._prim_obj = np.repeat(np.arange(len(allt), dtype=np.int32), np.diff(offsets))
        self._prim_albedo = albedo_of[self._prim_obj]  # per triangle: one gather per ray instead of two
        self._scene = sc

    def _origins(self, o: np.ndarray, n: int) -> np.ndarray:
        """(n, 3) float32 ray origins, all ``o`` in the scene's frame: one row seen n times
        (a zero-stride view; Embree's ``run`` reads it row by row)."""
        o32 = (o - self._origin).astype(np.float32)
        return as_strided(o32, shape=(n, 3), strides=(0, o32.strides[0]), writeable=True)

    def _cast(self, o: np.ndarray, d32: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Rays from one origin ``o`` (engine frame) along unit ``d32`` (N, 3) float32: hit
        distance (``range_mm`` on a miss), primitive (-1 on a miss), geometric normal (N, 3)
        (undefined on a miss)."""
        if self._scene is None:
            self._build()
        return self._run(self._origins(o, len(d32)), d32)

    def _run(self, org: np.ndarray, d32: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        r = self._scene.run(org, d32, np.full(len(d32), self.range_mm, dtype=np.float32), output=1)
        return r["tfar"], r["primID"], r["Ng"]

    def _shade_part(self, org: np.ndarray, d32: np.ndarray, l0: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Cast and shade one run of rays from the origins ``org`` (scene frame; ``l0``: the
        light less the origin, float32)."""
        t, prim, ng = self._run(org, d32)
        hit = (prim >= 0) & (t < self.range_mm)
        # every ray is shaded (misses are few; their garbage is masked out below): no gathers
        with np.errstate(invalid="ignore", over="ignore", divide="ignore", under="ignore"):
            lx = l0[0] - t * d32[:, 0]  # light minus the hit point, by component (the same float32
            ly = l0[1] - t * d32[:, 1]  # operations, in the same order, as the sums over axis 1)
            lz = l0[2] - t * d32[:, 2]
            gx, gy, gz = ng[:, 0], ng[:, 1], ng[:, 2]
            dl2 = lx * lx + ly * ly + lz * lz
            gl = gx * lx + gy * ly + gz * lz
            gg = gx * gx + gy * gy + gz * gz
            cosl = np.abs(gl) / np.sqrt(np.maximum(gg * dl2, 1e-30))
            val = self._prim_albedo[prim] * cosl * (self.gain / dl2)
        return (
            np.where(hit, val, np.float32(0.0)),
            np.where(hit, t, np.float32(np.inf)),
            np.where(hit, self._prim_obj[prim], np.int32(-1)),
        )

    def _shade(self, o: np.ndarray, d32: np.ndarray, light: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Shade rays from ``o``: (linear value (N,), distance (N,) inf on a miss, surface (N,)).

        Large batches are split over the pool's threads (Embree's ``run`` and numpy's loops
        release the GIL), each casting and shading its own part."""
        if self._scene is None:
            self._build()
        l0 = (light - o).astype(np.float32)
        n = len(d32)
        org = self._origins(o, n)
        if self._pool is None or n <= 8000:
            return self._shade_part(org, d32, l0)
        cuts = np.linspace(0, n, self._threads + 1).astype(int)
        parts = list(
            self._pool.map(lambda k: self._shade_part(org[cuts[k] : cuts[k + 1]], d32[cuts[k] : cuts[k + 1]], l0), range(self._threads))
        )
        return tuple(np.concatenate([p[i] for p in parts]) for i in range(3))  # type: ignore[return-value]

    def surface_name(self, index: int) -> str:
        """Name of a surface index of :attr:`last_surfaces` (-1: nothing hit); walls are split
        into angular sectors (``annulus/outer#07``)."""
        return "" if index < 0 else self._selected[index]

    def _half_resolution(self, o: np.ndarray, R32: np.ndarray, light: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Linear value, finite depth (1e6 on a miss) and surface at every other pixel (rays
        along ``D2``): every 4th pixel first; in 4x cells whose corners see one surface, beyond
        ``detail_mm`` and without a depth step (and not next to a cell that is otherwise), the
        samples in between are interpolated, elsewhere they are cast. ``R32``: the camera's
        rotation, transposed (float32)."""
        hc, wc = self._coarse_shape
        if not self.quarter_far:
            cv_, t_c, o_c = self._shade(o, _rotate(self._coarse_dirs, R32), light)
            self._n_coarse = hc * wc
            return cv_.reshape(hc, wc), np.where(np.isfinite(t_c), t_c, np.float32(1e6)).reshape(hc, wc), o_c.reshape(hc, wc)
        h4, w4 = self._quarter_shape
        i4 = self._quarter_idx
        v4, t4, o4 = self._shade(o, _rotate(self._coarse_dirs[i4], R32), light)
        v4, o4 = v4.reshape(h4, w4), o4.reshape(h4, w4)
        f4 = np.where(np.isfinite(t4), t4, np.float32(1e6)).reshape(h4, w4)
        a, b, c, d = (
            (slice(None, -1), slice(None, -1)),
            (slice(1, None), slice(None, -1)),
            (slice(None, -1), slice(1, None)),
            (slice(1, None), slice(1, None)),
        )
        fmin = np.minimum(np.minimum(f4[a], f4[b]), np.minimum(f4[c], f4[d]))
        fmax = np.maximum(np.maximum(f4[a], f4[b]), np.maximum(f4[c], f4[d]))
        far = (o4[a] == o4[b]) & (o4[a] == o4[c]) & (o4[a] == o4[d]) & (fmin > self.detail_mm) & (fmax - fmin <= 0.05 * fmin)
        need_cell = cv2.dilate((~far).astype(np.uint8), self._kernel).astype(bool)
        need = need_cell[self._cell_r][:, self._cell_c] | self._edge2
        idx = np.flatnonzero(need & ~self._corner2)
        cv_ = cv2.remap(v4, self._qmap_x, self._qmap_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        f_c = cv2.remap(f4, self._qmap_x, self._qmap_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        o_c = cv2.remap(o4.astype(np.float32), self._qmap_x, self._qmap_y, cv2.INTER_NEAREST, borderMode=cv2.BORDER_REPLICATE).astype(
            np.int32
        )
        cf, ff, of = cv_.reshape(-1), f_c.reshape(-1), o_c.reshape(-1)
        cf[i4], ff[i4], of[i4] = v4.reshape(-1), f4.reshape(-1), o4.reshape(-1)
        if idx.size:
            v2, t2, o2 = self._shade(o, _rotate(self._coarse_dirs[idx], R32), light)
            cf[idx], ff[idx], of[idx] = v2, np.where(np.isfinite(t2), t2, np.float32(1e6)), o2
        self._n_coarse = int(i4.size + idx.size)
        return cv_, f_c, o_c

    # ------------------------------------------------------------------ render
    def render(self, camera_pose_engine: np.ndarray, light_engine: np.ndarray, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
        """Render one camera (pose in the engine frame) lit from ``light_engine``.

        Returns:
            (image (H, W) uint8, depth along the ray (H, W) mm, inf where nothing is hit).
        """
        K = self.K
        C = np.asarray(camera_pose_engine, dtype=float)
        R, o = C[:3, :3], C[:3, 3]
        self._select(o)
        H, W = K.height, K.width
        R32 = R.T.astype(np.float32)

        # 1. every other pixel in x and y (the far field, beyond detail_mm and on one surface, from
        # every 4th pixel: the samples in between interpolated)
        hc, wc = self._coarse_shape
        cv_, f_c, o_c = self._half_resolution(o, R32, light_engine)
        val = cv2.remap(cv_, self._map_x, self._map_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        tt = cv2.remap(f_c, self._map_x, self._map_y, cv2.INTER_NEAREST, borderMode=cv2.BORDER_REPLICATE)
        ob = cv2.remap(o_c.astype(np.float32), self._map_x, self._map_y, cv2.INTER_NEAREST, borderMode=cv2.BORDER_REPLICATE).astype(int)
        # 2. full resolution where the coarse samples disagree (surface change, depth step)
        # (only near surfaces: beyond ``detail_mm`` the dim far engine keeps the coarse samples)
        near_c = cv2.erode(f_c, self._kernel) < self.detail_mm
        unsafe_c = cv2.dilate((_steps(o_c, f_c, 0.05) & near_c).astype(np.uint8), self._kernel)
        unsafe = cv2.resize(unsafe_c, (W, H), interpolation=cv2.INTER_NEAREST)
        flat = np.flatnonzero(unsafe.view(bool))  # 0 or 1
        val_f, tt_f, ob_f = val.reshape(-1), tt.reshape(-1), ob.reshape(-1)
        n_edge = 0
        if flat.size:
            fv, ft, fo = self._shade(o, _rotate(self._full_dirs[flat], R32), light_engine)
            val_f[flat], tt_f[flat], ob_f[flat] = fv, ft, fo
            # 3. anti-aliasing: 16 rays in each pixel on an edge (among the full-resolution pixels)
            iy, ix = np.divmod(flat, W)
            o0 = ob_f[flat]
            t0 = np.where(np.isfinite(ft), ft, np.float32(1e6)).astype(np.float64)
            e = np.zeros(flat.size, dtype=bool)
            for nb in (flat + (ix < W - 1), flat - (ix > 0), flat + W * (iy < H - 1), flat - W * (iy > 0)):
                t1 = tt_f[nb]
                t1 = np.where(np.isfinite(t1), t1, np.float32(1e6)).astype(np.float64)
                e |= (ob_f[nb] != o0) | (np.abs(t1 - t0) > 0.05 * np.minimum(t0, t1))
            ex, ey = ix[e], iy[e]
            n_edge = int(ex.size)
            if n_edge:
                ns = len(_EDGE_SAMPLES)
                sub = np.empty((n_edge, ns, 3), dtype=np.float32)
                sub[:, :, 0] = ((ex[:, None] - 0.5 + _EDGE_SAMPLES[None, :, 0]) - K.cx) / K.fx
                sub[:, :, 1] = ((ey[:, None] - 0.5 + _EDGE_SAMPLES[None, :, 1]) - K.cy) / K.fy
                sub[:, :, 2] = 1.0
                dc = sub.reshape(-1, 3)
                dc /= np.sqrt((dc * dc).sum(axis=1))[:, None]
                sv, _st, _so = self._shade(o, _rotate(dc, R32), light_engine)
                val_f[flat[e]] = sv.reshape(-1, ns).mean(axis=1)
        self.last_stats = {"coarse_rays": self._n_coarse, "full_rays": int(flat.size), "edge_pixels": n_edge}
        self.last_surfaces = ob
        # gamma by table at 1/16 grey level, then the noise, rounded and saturated to uint8 in one pass
        q = np.multiply(val, 16.0, out=val)
        np.clip(q, 0, 4095, out=q)
        g = np.take(self._gamma_lut64, q.astype(np.int32))
        if self.noise_dn > 0:
            rng = np.random.default_rng(seed)
            k = int(rng.integers(2 * len(self._noise_bank)))
            noise = self._noise_bank64[k // 2]
            img = cv2.add(g, noise, dtype=cv2.CV_8U) if k % 2 else cv2.subtract(g, noise, dtype=cv2.CV_8U)
        else:
            img = cv2.add(g, self._zero64, dtype=cv2.CV_8U)
        return img, tt.astype(np.float64)

    def render_stereo(self, tcp_pose_base: np.ndarray, blade_state: dict[str, BladeMaterial] | None = None, seed: int = 0) -> StereoPair:
        """Both cameras for a TCP pose (base frame)."""
        self.set_blade_state(blade_state)
        poses = camera_poses(tcp_pose_base, self.cameras)
        E = self.world.engine_from_base
        light = (E @ np.append(np.asarray(tcp_pose_base, dtype=float)[:3, 3], 1.0))[:3]
        imgs = {}
        for i, name in enumerate(CAMERA_NAMES):
            imgs[name], _ = self.render(E @ poses[name], light, seed=seed * 2 + i)
        return StereoPair(imgs["left"], imgs["right"], poses["left"], poses["right"], self.K, self.cameras.baseline_mm)

    def capture(
        self, camera: str, tcp_pose_base: np.ndarray, blade_state: dict[str, BladeMaterial] | None = None, seed: int = 0
    ) -> tuple[np.ndarray, np.ndarray]:
        """One camera's image and its pose (base frame)."""
        if camera not in CAMERA_NAMES:
            raise KeyError(f"no camera {camera!r}: the end-effector has {', '.join(CAMERA_NAMES)}")
        self.set_blade_state(blade_state)
        pose = camera_poses(tcp_pose_base, self.cameras)[camera]
        E = self.world.engine_from_base
        light = (E @ np.append(np.asarray(tcp_pose_base, dtype=float)[:3, 3], 1.0))[:3]
        img, _ = self.render(E @ pose, light, seed=seed)
        return img, pose


_RENDERERS: dict[tuple[int, Cameras], Renderer] = {}


def render_stereo(
    world: World, tcp_pose_base: np.ndarray, cameras: Cameras, blade_state: dict[str, BladeMaterial] | None = None, seed: int = 0
) -> StereoPair:
    """Render the stereo pair for a TCP pose (base frame): two images, poses, intrinsics.

    A renderer per (world, cameras) is kept, so the scene is built once.
    """
    key = (id(world), cameras)
    r = _RENDERERS.get(key)
    if r is None or r.world is not world:
        r = Renderer(world, cameras)
        _RENDERERS[key] = r
    return r.render_stereo(tcp_pose_base, blade_state, seed=seed)
