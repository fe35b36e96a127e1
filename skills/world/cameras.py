"""The two tip cameras: a stereo pair rendered from the TCP pose by ray casting the mock-up.

Camera frames (``skills.protocol.CameraFrame``): each camera looks along its +z, image x to the
right, y down. On the end-effector both look along the TCP's +x (the arm's heading); image
right is the TCP's -y and image down its -z; the left camera sits ``baseline/2`` along the
TCP's +y, the right one ``baseline/2`` along -y. The pair is therefore rectified: a point at
depth Z appears ``fx * baseline / Z`` pixels further right in the left image than in the right.

Rendering casts rays (Intel Embree through ``embreex``, two threads) against the world's
meshes in the engine frame: first at every other pixel in x and y; where those samples
disagree (a change of surface or a depth step) at every pixel, elsewhere the shading is
interpolated; then 16 more rays (n-rooks pattern) in each pixel that straddles an edge, so
silhouettes are anti-aliased to 1/16 pixel (8 rays left a stereo depth error of ~0.015 mm at 15 mm). Shading is Lambertian under a point light at the TCP with inverse-square
fall-off (near surfaces bright, the far engine dim), encoded with gamma 2.2, plus sensor noise
of about 1 grey level (one of a fixed bank of noise frames, chosen per frame).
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

from skills.arm import Cameras
from skills.world.material import BladeMaterial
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
            farther ones (dim) keep the half-resolution samples.
    """

    def __init__(
        self,
        world: World,
        cameras: Cameras,
        gain: float = 200.0,
        noise_dn: float = 1.0,
        threads: int = 2,
        range_mm: float = 250.0,
        gamma: float = 2.2,
        detail_mm: float = 80.0,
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
        self.gamma = float(gamma)
        meshes = world.meshes()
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
        self.last_stats: dict[str, int] = {}
        self.last_surfaces = np.zeros((H, W), dtype=int)
        self._gamma_lut = (255.0 * np.power(np.arange(4096) / 16.0 / 255.0, 1.0 / self.gamma)).astype(np.float32)
        bank = np.random.default_rng(12345)
        self._noise_bank = [bank.normal(0.0, self.noise_dn, (H, W)).astype(np.float32) for _ in range(4)]

    # ------------------------------------------------------------------ scene
    def set_blade_state(self, blade_state: dict[str, BladeMaterial] | None) -> None:
        """Use these blades' current material (re-meshed when it is another material or its version changed)."""
        from skills.world.meshes import aerofoil_mesh

        for name, mat in (blade_state or {}).items():
            self._materials[name] = mat
        for name, mat in self._materials.items():
            if self._versions.get(name) != (id(mat), mat.version):
                row, k = self.world.blade(name)
                self._tris[name] = np.asarray(aerofoil_mesh(self.world, row, k, mat).triangles, dtype=np.float64)
                self._boxes.pop(name, None)
                self._versions[name] = (id(mat), mat.version)
                if name in self._selected:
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
        self._albedo_of = np.array([self._albedo[n] for n in self._selected] or [0.0])
        self._offsets = np.cumsum([0] + [len(t) for t in allt])
        T = np.concatenate(allt)
        self._origin = T.reshape(-1, 3).mean(axis=0)
        sc = rtcs.EmbreeScene()
        TriangleMesh(sc, (T - self._origin).astype(np.float32))
        self._prim_obj = np.repeat(np.arange(len(allt)), np.diff(self._offsets))
        self._albedo_of = self._albedo_of.astype(np.float32)
        self._scene = sc

    def _cast(self, o: np.ndarray, d32: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Rays from one origin ``o`` (engine frame) along unit ``d32`` (N, 3) float32: hit
        distance (inf on a miss), primitive (-1 on a miss), geometric normal."""
        if self._scene is None:
            self._build()
        sc = self._scene
        n = len(d32)
        o32 = np.empty((n, 3), dtype=np.float32)
        o32[:] = (o - self._origin).astype(np.float32)
        far = np.full(n, self.range_mm, dtype=np.float32)
        if self._pool is not None and n > 20000:
            cuts = np.linspace(0, n, self._threads + 1).astype(int)
            res = list(
                self._pool.map(
                    lambda k: sc.run(o32[cuts[k] : cuts[k + 1]], d32[cuts[k] : cuts[k + 1]], far[cuts[k] : cuts[k + 1]], output=1),
                    range(self._threads),
                )
            )
            t = np.concatenate([r["tfar"] for r in res])
            prim = np.concatenate([r["primID"] for r in res])
            ng = np.concatenate([r["Ng"] for r in res])
        else:
            r = sc.run(o32, d32, far, output=1)
            t, prim, ng = r["tfar"], r["primID"], r["Ng"]
        return t, prim, ng

    def _shade(self, o: np.ndarray, d32: np.ndarray, light: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Shade rays from ``o``: (linear value (N,), distance (N,) inf on a miss, surface (N,))."""
        t, prim, ng = self._cast(o, d32)
        hit = (prim >= 0) & (t < self.range_mm)
        n = len(d32)
        val = np.zeros(n, dtype=np.float32)
        obj = np.full(n, -1)
        h = np.nonzero(hit)[0]
        if h.size:
            th = t[h]
            L = (light - o).astype(np.float32) - th[:, None] * d32[h]  # light minus the hit point
            dl2 = (L * L).sum(axis=1)
            g = ng[h]
            cosl = np.abs((g * L).sum(axis=1)) / np.sqrt(np.maximum((g * g).sum(axis=1) * dl2, 1e-30))
            pobj = self._prim_obj[prim[h]]
            val[h] = self._albedo_of[pobj] * cosl * (self.gain / dl2)
            obj[h] = pobj
        t = np.where(hit, t, np.float32(np.inf))
        return val, t, obj

    def surface_name(self, index: int) -> str:
        """Name of a surface index of :attr:`last_surfaces` (-1: nothing hit); walls are split
        into angular sectors (``annulus/outer#07``)."""
        return "" if index < 0 else self._selected[index]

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

        def rays(pix: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            dc = np.empty((len(pix), 3), dtype=np.float32)
            dc[:, 0] = (pix[:, 0] - K.cx) / K.fx
            dc[:, 1] = (pix[:, 1] - K.cy) / K.fy
            dc[:, 2] = 1.0
            dc /= np.sqrt((dc * dc).sum(axis=1))[:, None]
            return o, dc @ R32

        def steps(ob: np.ndarray, tt: np.ndarray, rel: float) -> np.ndarray:
            """Pixels next to a change of surface or a depth step larger than ``rel``."""
            f = np.where(np.isfinite(tt), tt, 1e6)
            e = np.zeros(ob.shape, dtype=bool)
            for axis in (0, 1):
                a = [slice(None), slice(None)]
                b = [slice(None), slice(None)]
                a[axis], b[axis] = slice(1, None), slice(None, -1)
                fa, fb = f[tuple(a)], f[tuple(b)]
                d = (ob[tuple(a)] != ob[tuple(b)]) | (np.abs(fa - fb) > rel * np.minimum(fa, fb))
                e[tuple(a)] |= d
                e[tuple(b)] |= d
            return e

        # 1. every other pixel in x and y
        cv_, t_c, o_c = self._shade(o, self._coarse_dirs @ R32, light_engine)
        hc, wc = self._coarse_shape
        cv_, t_c, o_c = cv_.reshape(hc, wc), t_c.reshape(hc, wc), o_c.reshape(hc, wc)
        val = cv2.remap(cv_.astype(np.float32), self._map_x, self._map_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE).astype(
            np.float64
        )
        tt = cv2.remap(
            np.where(np.isfinite(t_c), t_c, 1e6).astype(np.float32),
            self._map_x,
            self._map_y,
            cv2.INTER_NEAREST,
            borderMode=cv2.BORDER_REPLICATE,
        )
        tt = tt.astype(np.float64)
        ob = cv2.remap(o_c.astype(np.float32), self._map_x, self._map_y, cv2.INTER_NEAREST, borderMode=cv2.BORDER_REPLICATE).astype(int)
        # 2. full resolution where the coarse samples disagree (surface change, depth step)
        # (only near surfaces: beyond ``detail_mm`` the dim far engine keeps the coarse samples)
        near_c = cv2.erode(np.where(np.isfinite(t_c), t_c, 1e6).astype(np.float32), np.ones((3, 3), np.uint8)) < self.detail_mm
        unsafe_c = cv2.dilate((steps(o_c, t_c, 0.05) & near_c).astype(np.uint8), np.ones((3, 3), np.uint8))
        unsafe = cv2.resize(unsafe_c, (W, H), interpolation=cv2.INTER_NEAREST).astype(bool)
        iy, ix = np.nonzero(unsafe)
        if iy.size:
            fv, ft, fo = self._shade(*rays(np.column_stack([ix, iy]).astype(np.float64)), light_engine)
            val[iy, ix], tt[iy, ix], ob[iy, ix] = fv, ft, fo
        # 3. anti-aliasing: 16 rays in each pixel on an edge (among the full-resolution pixels)
        uy, ux = np.nonzero(unsafe)
        e = np.zeros(uy.size, dtype=bool)
        fin = np.where(np.isfinite(tt), tt, 1e6)
        o0, t0 = ob[uy, ux], fin[uy, ux]
        for dy, dx in ((0, 1), (0, -1), (1, 0), (-1, 0)):
            ny, nx = np.clip(uy + dy, 0, H - 1), np.clip(ux + dx, 0, W - 1)
            t1 = fin[ny, nx]
            e |= (ob[ny, nx] != o0) | (np.abs(t1 - t0) > 0.05 * np.minimum(t0, t1))
        iy, ix = uy[e], ux[e]
        if iy.size:
            base = np.column_stack([ix, iy]).astype(np.float64) - 0.5
            sub = (base[:, None, :] + _EDGE_SAMPLES[None, :, :]).reshape(-1, 2)
            sv, _st, _so = self._shade(*rays(sub), light_engine)
            val[iy, ix] = sv.reshape(-1, len(_EDGE_SAMPLES)).mean(axis=1)
        self.last_stats = {"coarse_rays": hc * wc, "full_rays": int(unsafe.sum()), "edge_pixels": int(iy.size)}
        self.last_surfaces = ob
        q = np.clip(val * 16.0, 0, 4095).astype(np.int32)  # gamma by table at 1/16 grey level
        val = self._gamma_lut[q].astype(np.float64)
        if self.noise_dn > 0:
            rng = np.random.default_rng(seed)
            k = int(rng.integers(2 * len(self._noise_bank)))
            val = val + (1.0 if k % 2 else -1.0) * self._noise_bank[k // 2]
        img = np.clip(np.rint(val), 0, 255).astype(np.uint8)
        return img, tt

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
