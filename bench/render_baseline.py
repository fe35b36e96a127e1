"""The tip-camera render path as it was before the CPU work of issue 6 (commit 804cd58), kept as
the same-run baseline of ``bench/bench_world.py``: ``BaselineRenderer`` is the current
``Renderer`` (scene selection, meshes, poses) with the old ``_build``, ``_cast``, ``_shade`` and
``render`` copied unchanged, and the notched blade meshed at every 0.02 mm material station
(``aerofoil_mesh(..., merge_flat=False)``), as it was. Not used by onwing itself.
"""

from __future__ import annotations

import cv2
import numpy as np

from skills.world.cameras import _EDGE_SAMPLES, Renderer
from skills.world.material import BladeMaterial


def _use_unmerged_defect_blades(r: Renderer) -> None:
    """Mesh the world's notched blades (as built) at every material station, as before."""
    from skills.world.meshes import aerofoil_mesh

    for d in r.world.defects:
        row, k = r.world.blade(d.blade)
        r._tris[d.blade] = np.asarray(
            aerofoil_mesh(r.world, row, k, BladeMaterial(r.world, d.blade), merge_flat=False).triangles, dtype=np.float64
        )
        r._boxes.pop(d.blade, None)
    r._scene = None
    r._selected = ()


class BaselineRenderer(Renderer):
    """The pre-change renderer (same arguments as :class:`~skills.world.cameras.Renderer`)."""

    _merge_flat = False

    def __init__(self, *args: object, **kwargs: object) -> None:
        kwargs.setdefault("detail_mm", 80.0)  # the default then
        super().__init__(*args, **kwargs)  # type: ignore[arg-type]
        _use_unmerged_defect_blades(self)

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
