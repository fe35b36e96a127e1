"""Blade material: the leading-edge profile along the span that the cutter removes.

A blade keeps, at fine span stations (default every 0.02 mm over a working window around its
defects), the depth into the chord by which its leading edge has been cut back: the world's
notches as built, then every blend. The renderer lofts the blade through these stations, so
the cameras see the cut edge.

The cutter is a ball of the cutter's radius at the TCP; wherever it is beside the blade (its
centre within the blade's half thickness plus its radius of the camber line) it cuts the
edge back, through the full thickness, to its own edge in the section plane: the envelope of
its path in the edge frame, as ``skills.models.blendplan`` plans it.
"""

from __future__ import annotations

import numpy as np

from skills.world.model import World

__all__ = ["BladeMaterial", "as_built_materials"]

_COARSE_MM = 4.0


class BladeMaterial:
    """The cut-back leading edge of one blade.

    Args:
        world: the mock-up.
        blade: ``<row>/<kk>``.
        window_mm: (w0, w1) span range (mm from the hub) kept at fine resolution; default the
            blade's defects +- 6 mm (or the mid-span +- 6 mm).
        resolution_mm: spacing of the fine stations.
        as_built: start from the world's defects on the blade (the notch as built); False: the
            undamaged nominal edge (a reference for the measurement).
    """

    def __init__(
        self,
        world: World,
        blade: str,
        window_mm: tuple[float, float] | None = None,
        resolution_mm: float = 0.02,
        as_built: bool = True,
    ) -> None:
        self.world = world
        self.blade = blade
        self.row, self.index = world.blade(blade)
        span = self.row.span_mm
        defects = world.defects_on(blade)
        if window_mm is None:
            if defects:
                lo = min(d.span_position * span - 0.5 * d.width_mm for d in defects) - 6.0
                hi = max(d.span_position * span + 0.5 * d.width_mm for d in defects) + 6.0
            else:
                lo, hi = 0.5 * span - 6.0, 0.5 * span + 6.0
            window_mm = (max(0.0, lo), min(span, hi))
        w0, w1 = float(window_mm[0]), float(window_mm[1])
        if not (0.0 <= w0 < w1 <= span + 1e-9):
            raise ValueError(f"window {window_mm} mm must lie within the {span:.1f} mm span of {blade}")
        n = int(round((w1 - w0) / resolution_mm)) + 1
        self.w_mm = np.linspace(w0, w1, n)
        self.as_built = bool(as_built)
        self._depth = self._initial_depth()
        self._bend = self._initial_bend()
        self.version = 0
        self.outside_window_cuts = 0

    def _initial_depth(self) -> np.ndarray:
        depth = np.zeros(len(self.w_mm))
        for d in self.world.defects_on(self.blade) if self.as_built else ():
            depth = np.maximum(depth, d.depth_at(self.w_mm, self.span_mm))
        return depth

    def _initial_bend(self) -> np.ndarray:
        bend = np.zeros(len(self.w_mm))
        for d in self.world.defects_on(self.blade) if self.as_built else ():
            bend = np.maximum(bend, d.bend_at(self.w_mm, self.span_mm))
        return bend

    def bend_at(self, w_mm: np.ndarray | float) -> np.ndarray:
        """How far the nose is bent back into the chord (a dent, no material gone) at span
        positions, mm (0 outside the window)."""
        return np.asarray(np.interp(w_mm, self.w_mm, self._bend, left=0.0, right=0.0))

    def mesh_bend(self) -> np.ndarray:
        """The bend at :meth:`mesh_stations`' stations, mm (0 outside the window)."""
        return self.bend_at(self.mesh_stations()[0])

    def restore(self) -> None:
        """Forget every cut: the edge is again as it was made (the world's defects, or the
        nominal edge when ``as_built`` is False). The version moves on, so images re-mesh it."""
        self._depth = self._initial_depth()
        self._bend = self._initial_bend()
        self.outside_window_cuts = 0
        self.version += 1

    # ------------------------------------------------------------------ queries
    @property
    def span_mm(self) -> float:
        """The blade's span, mm."""
        return self.row.span_mm

    def profile(self) -> tuple[np.ndarray, np.ndarray]:
        """(span stations mm from the hub, depth into the chord mm): copies."""
        return self.w_mm.copy(), self._depth.copy()

    def depth_at(self, w_mm: np.ndarray | float) -> np.ndarray:
        """Cut-back depth at span positions (0 outside the window)."""
        return np.asarray(np.interp(w_mm, self.w_mm, self._depth, left=0.0, right=0.0))

    def edge_profile(self, span_position: float) -> tuple[np.ndarray, np.ndarray]:
        """The profile in the leading-edge frame of ``skills.models.blendplan`` centred at
        ``span_position``: (u along the edge mm, v depth into the chord mm)."""
        return self.w_mm - span_position * self.span_mm, self._depth.copy()

    def mesh_stations(self) -> tuple[np.ndarray, np.ndarray]:
        """Span stations and cut depths for lofting the blade: coarse outside the window."""
        span = self.span_mm
        w0, w1 = self.w_mm[0], self.w_mm[-1]
        below = np.arange(-2.0, w0 - 1e-6, _COARSE_MM)
        above = np.arange(span, w1 + 1e-6, -_COARSE_MM)[::-1]
        w = np.concatenate([below, self.w_mm, above])
        u = np.concatenate([np.zeros(len(below)), self._depth, np.zeros(len(above))])
        return w, u

    def set_profile(self, w_mm: np.ndarray, depth_mm: np.ndarray) -> None:
        """Make the cut-back depth this profile (span stations mm from the hub, depth mm;
        interpolated, 0 outside it): an expected edge, e.g. a planned blend, for imaging it."""
        w = np.asarray(w_mm, dtype=float)
        d = np.asarray(depth_mm, dtype=float)
        if w.ndim != 1 or w.shape != d.shape or len(w) < 2 or not (np.all(np.isfinite(w)) and np.all(np.isfinite(d))):
            raise ValueError("set_profile needs two finite 1-D arrays of the same length (>= 2)")
        order = np.argsort(w)
        self._depth = np.clip(np.interp(self.w_mm, w[order], d[order], left=0.0, right=0.0), 0.0, self.row.aerofoil.chord_mm)
        self.version += 1

    # ------------------------------------------------------------------ removal
    def cut_sphere(self, centre_engine_mm: np.ndarray, radius_mm: float) -> float:
        """Remove what a ball cutter at one position takes off; returns the largest depth
        increase (mm)."""
        unw = self.world.point_to_blade_local(self.blade, np.asarray(centre_engine_mm, dtype=float).reshape(1, 3))[0]
        return self._cut_local(unw, radius_mm)

    def _cut_local(self, unw: np.ndarray, radius_mm: float) -> float:
        u_c, n_c, w_c = (float(v) for v in unw)
        lo, hi = np.searchsorted(self.w_mm, [w_c - radius_mm, w_c + radius_mm])
        if hi <= lo:
            if -radius_mm < w_c < self.span_mm + radius_mm and u_c < radius_mm + 1.0:
                self.outside_window_cuts += 1
            return 0.0
        w = self.w_mm[lo:hi]
        rho = np.sqrt(np.clip(radius_mm**2 - (w - w_c) ** 2, 0.0, None))
        foil = self.row.aerofoil
        reach = u_c + rho
        # the cutter must be beside the blade (not above or below it) to cut through the edge
        uu = np.clip(reach, 0.0, foil.chord_mm)
        ok = (rho > 0.0) & (np.abs(n_c - foil.camber_n(uu)) <= foil.half_thickness(uu) + radius_mm)
        if not ok.any():
            return 0.0
        new = np.where(ok, reach, 0.0)
        old = self._depth[lo:hi]
        upd = np.maximum(old, np.minimum(new, foil.chord_mm))
        inc = float((upd - old).max())
        if inc > 0.0:
            self._depth[lo:hi] = upd
            self.version += 1
        return inc

    def remove(self, cutter_path_mm: np.ndarray, radius_mm: float, frame: str = "engine") -> float:
        """Sweep the ball cutter along a path (M, 3) and remove what it passes through.

        Consecutive positions are joined by straight moves sampled at a quarter of the radius.

        Args:
            cutter_path_mm: TCP positions, engine frame (``frame="engine"``) or base frame.
            radius_mm: the cutter's radius.
            frame: ``engine`` or ``base``.

        Returns:
            The largest depth increase, mm.
        """
        P = np.atleast_2d(np.asarray(cutter_path_mm, dtype=float))
        if frame == "base":
            P = self.world.to_engine(P)
        elif frame != "engine":
            raise ValueError(f"frame must be 'engine' or 'base', not {frame!r}")
        if len(P) > 1:
            seg = np.linalg.norm(np.diff(P, axis=0), axis=1)
            pts = [P[:1]]
            for i, L in enumerate(seg):
                n = max(1, int(np.ceil(L / (0.25 * radius_mm))))
                t = np.linspace(0.0, 1.0, n + 1)[1:, None]
                pts.append(P[i] + t * (P[i + 1] - P[i]))
            P = np.vstack(pts)
        local = self.world.point_to_blade_local(self.blade, P)
        before = self._depth.copy()
        for q in local:
            self._cut_local(q, radius_mm)
        return float((self._depth - before).max())


def as_built_materials(world: World) -> dict[str, BladeMaterial]:
    """A fresh :class:`BladeMaterial` as built (its defects cut in) for every blade of ``world`` with a defect."""
    return {d.blade: BladeMaterial(world, d.blade) for d in world.defects}
