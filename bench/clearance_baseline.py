"""``Clearance.check`` as it was before the CPU work of issue 6 (commit 804cd58), kept as the
same-run baseline of ``bench/bench_world.py``: ``BaselineClearance`` is the current
``Clearance`` (the same precomputed fields and walls) with the old ``check``, ``distances``,
wall distance and field lookup copied unchanged. Its results are the same, bit for bit
(``tests/test_world_clearance.py`` holds that). Not used by onwing itself.
"""

from __future__ import annotations

import math

import numpy as np

from skills.world.clearance import Clearance, ClearanceResult, Contact, SectionField
from skills.world.geom2d import signed_distance_polygon


def _field_before(self: SectionField, at: np.ndarray) -> np.ndarray:
    """Signed distance (negative inside) at (N, 2) points (a, t), mm."""
    g = (at - self.lo) / self.res
    ja, it = g[:, 0], g[:, 1]
    ok = (ja >= 0) & (it >= 0) & (ja < self.shape[1] - 1) & (it < self.shape[0] - 1)
    out = np.empty(len(at))
    if ok.any():
        j0 = ja[ok].astype(int)
        i0 = it[ok].astype(int)
        fa = ja[ok] - j0
        ft = it[ok] - i0
        G = self.grid
        out[ok] = (G[i0, j0] * (1 - fa) + G[i0, j0 + 1] * fa) * (1 - ft) + (G[i0 + 1, j0] * (1 - fa) + G[i0 + 1, j0 + 1] * fa) * ft
    if not ok.all():  # far away: the distance to the outline's bounding box (a lower bound)
        lo, hi = self.box
        q = at[~ok]
        out[~ok] = np.hypot(
            np.maximum(np.maximum(lo[0] - q[:, 0], q[:, 0] - hi[0]), 0.0), np.maximum(np.maximum(lo[1] - q[:, 1], q[:, 1] - hi[1]), 0.0)
        )
    return out


class BaselineClearance(Clearance):
    """The pre-change clearance check (same arguments as :class:`~skills.world.clearance.Clearance`)."""

    def _wall_distances(self, xr: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Unsigned distance of (x, r) points to the hub and casing profiles (one pass over both)."""
        a, ab, L2, k = self._wall_segs
        px, py = xr[:, 0:1], xr[:, 1:2]
        dx, dy = px - a[:, 0], py - a[:, 1]
        t = np.clip((dx * ab[:, 0] + dy * ab[:, 1]) / L2, 0.0, 1.0)
        ex, ey = dx - t * ab[:, 0], dy - t * ab[:, 1]
        d2 = ex * ex + ey * ey
        return np.sqrt(d2[:, :k].min(axis=1)), np.sqrt(d2[:, k:].min(axis=1))

    def distances(self, points_base_mm: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Centreline distance of points (N, 3, base frame) to the world and the surface code.

        Returns:
            (distance (N,) mm, negative inside material; code (N,): -1 inner wall, -2 outer
            wall, else ``1000 * row_index + aerofoil index``).
        """
        P = np.asarray(points_base_mm, dtype=float) @ self._R + self._t
        x = P[:, 0]
        rho = np.hypot(P[:, 1], P[:, 2])
        xr = np.column_stack([x, rho])
        d_in, d_out = self._wall_distances(xr)
        within = (x >= self._x_range[0]) & (x <= self._x_range[1])
        r_in = np.interp(x, self._inner[:, 0], self._inner[:, 1])
        r_out = np.interp(x, self._outer[:, 0], self._outer[:, 1])
        d_in = np.where(within & (rho < r_in), -d_in, d_in)
        d_out = np.where(within & (rho > r_out), -d_out, d_out)
        best = np.where(d_in <= d_out, d_in, d_out)
        code = np.where(d_in <= d_out, -1, -2)
        phi = None
        for ri, (row, poly, x0, x1, tan_st, (a0, a1), fld) in enumerate(self._rows):
            gap = np.maximum(x0 - x, x - x1)
            sel = np.nonzero(gap < best)[0]
            if sel.size == 0:
                continue
            if phi is None:
                phi = np.arctan2(-P[:, 1], P[:, 2])
            xs, rs, ps = x[sel], rho[sel], phi[sel]
            a = xs - row.axial_position_mm
            t_mid = np.clip(a, a0, a1) * tan_st
            rel = ps - row.phase_rad - t_mid / rs
            kf = np.floor(rel / row.pitch_rad)
            n_s = sel.size
            k = (np.concatenate([kf, kf + 1.0]).astype(int)) % row.count  # the aerofoils either side
            ps2 = np.concatenate([ps, ps])
            rs2 = np.concatenate([rs, rs])
            dphi = (ps2 - (row.phase_rad + k * row.pitch_rad) + math.pi) % (2.0 * math.pi) - math.pi
            at = np.empty((2 * n_s, 2))
            at[:n_s, 0] = a
            at[n_s:, 0] = a
            at[:, 1] = rs2 * dphi
            d2 = _field_before(fld, at) if fld is not None else signed_distance_polygon(at, poly)[0]
            excess = np.maximum(np.maximum(rs2 - row.tip_radius_mm, row.hub_radius_mm - rs2), 0.0)
            if excess.any():
                d2 = np.where(excess > 0.0, np.where(d2 > 0.0, np.hypot(d2, excess), excess), d2)
            second = d2[n_s:] < d2[:n_s]
            best_s = np.where(second, d2[n_s:], d2[:n_s])
            best_k = np.where(second, k[n_s:], k[:n_s])
            upd = best_s < best[sel]
            best[sel[upd]] = best_s[upd]
            code[sel[upd]] = 1000 * ri + best_k[upd]
        return best, code

    def check(
        self, backbone_mm: np.ndarray, radii_mm: np.ndarray | None = None, section_index: np.ndarray | None = None
    ) -> ClearanceResult:
        """Clearance of the tapered body along a backbone.

        Args:
            backbone_mm: (N, 3) centreline points, base frame, base to tip (the FK backbone, or
                any resampling of it whose last point is the tip disk).
            radii_mm: (N,) tube radius at each point (default: the section radii).
            section_index: (N,) section of each point (default: the FK layout when N matches,
                else by arc length back from the tip).

        Returns:
            :class:`ClearanceResult`.
        """
        B = np.asarray(backbone_mm, dtype=float)
        if B.ndim != 2 or B.shape[1] != 3 or len(B) < 1:
            raise ValueError(f"backbone_mm must have shape (N, 3), got {B.shape}")
        if not np.isfinite(B).all():
            raise ValueError("backbone_mm has non-finite values: the arm's shape is unknown")
        n = len(B)
        if section_index is None:
            section_index = self._layout_idx if n == len(self._layout_idx) else self._sections_for(B)
        sec = np.asarray(section_index, dtype=int)
        rad = self._section_radii[sec] if radii_mm is None else np.asarray(radii_mm, dtype=float)
        if sec.shape != (n,) or rad.shape != (n,):
            raise ValueError(f"radii_mm and section_index must have {n} entries")
        active = B[:, 0] >= -1e-6
        dist = np.full(n, np.nan)
        idx = np.nonzero(active)[0]
        n_sec = self.arm.n_sections
        mins = np.full(n_sec, np.inf)
        nearest = [""] * n_sec
        contacts: list[Contact] = []
        if idx.size == 0:
            return ClearanceResult(mins, tuple(nearest), tuple(contacts), dist)
        pair = idx[:-1][np.diff(idx) == 1]  # segments with both ends outside the guide
        Q = np.vstack([B[idx], 0.5 * (B[pair] + B[pair + 1])]) if self.refine_within_mm > 0 else B[idx]
        d, c = self.distances(Q)
        m = idx.size
        dist[idx] = d[:m] - rad[idx]
        all_d = d - np.concatenate([rad[idx], np.maximum(rad[pair], rad[pair + 1])])[: len(d)]
        all_s = np.concatenate([sec[idx], np.where(rad[pair] >= rad[pair + 1], sec[pair], sec[pair + 1])])[: len(d)]
        order = np.argsort(all_d, kind="stable")
        secs, first = np.unique(all_s[order], return_index=True)
        for s_, j in zip(secs, order[first]):
            mins[s_] = all_d[j]
            nearest[s_] = self.surface_name(int(c[j]))
        hit = np.nonzero(all_d <= self.contact_margin_mm)[0]
        if hit.size:
            seen: dict[tuple[int, int], int] = {}
            for j in hit:
                key = (int(all_s[j]), int(c[j]))
                if key not in seen or all_d[j] < all_d[seen[key]]:
                    seen[key] = int(j)
            for (s_, cc), j in sorted(seen.items()):
                contacts.append(Contact(s_, self.surface_name(cc), float(all_d[j]), tuple(float(v) for v in Q[j])))  # type: ignore[arg-type]
        return ClearanceResult(mins, tuple(nearest), tuple(contacts), dist)
