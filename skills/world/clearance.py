"""Clearance of the arm's tapered body to the mock-up, per section, fast enough for every tick.

The body is a tube of the section's radius around the backbone. The distance of the tube to
the world is the centreline's distance minus the radius, evaluated at every backbone point
and at the midpoint of every segment between two of them. Distances come from the world's own (analytic) geometry:

* the hub and casing are surfaces of revolution, so a point's distance to them is its 2-D
  distance to the wall's (x, r) polyline in its meridional plane;
* aerofoils are radially stacked sections, so a point's distance to one is its 2-D distance to
  the section outline in the row's (a, t) plane at the point's radius (t is arc length; the
  metric error is of order (t/r)^2, under 1 % within a pitch), combined with the radial
  distance beyond the blade's tip. The 2-D distance is a signed distance field per row,
  precomputed on a 0.25 mm grid (:class:`SectionField`, within 0.1 mm of
  the exact polygon distance, which ``exact=True`` uses instead).

Only the two aerofoils of a row either side of a point are examined, and a row only for points
whose axial distance to it is smaller than their distance to the walls, so the check costs a
few hundred microseconds for the whole arm (bench/bench_world.py measures it against a
python-fcl capsule-vs-mesh version, which takes tens of milliseconds). Points behind the
guide exit (base x < 0) are inside the guide and are not checked.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import cv2
import numpy as np

from skills.models.arm import Arm
from skills.models.kinematics import backbone_layout
from skills.world.geom2d import signed_distance_polygon
from skills.world.model import Aerofoil, World

__all__ = ["Clearance", "ClearanceResult", "Contact", "body_radii", "SectionField"]


class SectionField:
    """Signed distance to one aerofoil outline in its (a, t) plane, sampled on a grid.

    Built once per row: the exact polygon distance at the grid's nodes within 6 mm of the
    outline (within 0.1 mm after bilinear interpolation), OpenCV's distance
    transform of the rasterised outline farther out (within about 0.2 mm). Farther than
    ``margin_mm`` it is the distance to the outline's bounding box (a lower bound).
    """

    def __init__(self, outline_at: np.ndarray, resolution_mm: float = 0.25, margin_mm: float = 25.0) -> None:
        self.outline = np.ascontiguousarray(outline_at, dtype=float)
        self.res = float(resolution_mm)
        lo = self.outline.min(axis=0) - margin_mm
        hi = self.outline.max(axis=0) + margin_mm
        self.lo = lo
        n = np.ceil((hi - lo) / self.res).astype(int) + 1
        self.shape = (int(n[1]), int(n[0]))  # rows: t, cols: a
        # a raster distance transform everywhere, then the exact polygon distance near the outline
        mask = np.zeros(self.shape, dtype=np.uint8)
        pts = np.round((self.outline - lo) / self.res * 16.0).astype(np.int32)
        cv2.fillPoly(mask, [pts.reshape(-1, 1, 2)], 1, lineType=cv2.LINE_8, shift=4)
        d_out = cv2.distanceTransform((mask == 0).astype(np.uint8), cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
        d_in = cv2.distanceTransform(mask, cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
        vals = (np.where(mask == 0, d_out, -d_in) * self.res).astype(np.float64).ravel()
        near = np.nonzero(np.abs(vals) < 6.0)[0]
        ii, jj = np.divmod(near, self.shape[1])
        nodes = lo + np.column_stack([jj, ii]) * self.res
        exact = np.empty(len(near))
        for c in range(0, len(nodes), 8192):
            exact[c : c + 8192] = signed_distance_polygon(nodes[c : c + 8192], self.outline)[0]
        ring = (vals[near] > 4.0) & (vals[near] < 6.0)
        if ring.any():  # the raster's bias, measured where both are known, taken off farther out
            far = np.abs(vals) >= 6.0
            vals[far] += float(np.median(exact[ring] - vals[near][ring])) * np.sign(vals[far])
        vals[near] = exact
        self.grid = vals.reshape(self.shape)
        self._flat = self.grid.reshape(-1)
        self.box = (self.outline.min(axis=0), self.outline.max(axis=0))

    def __call__(self, at: np.ndarray) -> np.ndarray:
        """Signed distance (negative inside) at (N, 2) points (a, t), mm."""
        return self.lookup(at[:, 0], at[:, 1])

    def lookup(self, a: np.ndarray, t: np.ndarray) -> np.ndarray:
        """:meth:`__call__` with the coordinates apart: (N,) a and (N,) t, mm."""
        ja = (a - self.lo[0]) / self.res
        it = (t - self.lo[1]) / self.res
        if ja.min() >= 0 and it.min() >= 0 and ja.max() < self.shape[1] - 1 and it.max() < self.shape[0] - 1:
            return self._bilinear(ja, it)
        ok = (ja >= 0) & (it >= 0) & (ja < self.shape[1] - 1) & (it < self.shape[0] - 1)
        out = np.empty(len(a))
        if ok.any():
            out[ok] = self._bilinear(ja[ok], it[ok])
        # far away: the distance to the outline's bounding box (a lower bound)
        lo, hi = self.box
        qa, qt = a[~ok], t[~ok]
        out[~ok] = np.hypot(np.maximum(np.maximum(lo[0] - qa, qa - hi[0]), 0.0), np.maximum(np.maximum(lo[1] - qt, qt - hi[1]), 0.0))
        return out

    def _bilinear(self, ja: np.ndarray, it: np.ndarray) -> np.ndarray:
        j0 = ja.astype(np.intp)
        i0 = it.astype(np.intp)
        fa = ja - j0
        ft = it - i0
        k = i0 * self.shape[1] + j0
        G = self._flat
        g00, g01 = G.take(k), G.take(k + 1)
        k += self.shape[1]
        g10, g11 = G.take(k), G.take(k + 1)
        ga = 1 - fa
        return (g00 * ga + g01 * fa) * (1 - ft) + (g10 * ga + g11 * fa) * ft


@dataclass(frozen=True)
class Contact:
    """The arm's body touching (or within the margin of) a surface.

    Attributes:
        section: 0-based section index (base first).
        surface: ``annulus/inner``, ``annulus/outer`` or ``<row>/<kk>``.
        distance_mm: tube-to-surface distance (negative = penetration).
        point_mm: the backbone point, base frame.
    """

    section: int
    surface: str
    distance_mm: float
    point_mm: tuple[float, float, float]


@dataclass(frozen=True)
class ClearanceResult:
    """Per-section clearance of the arm's body.

    Attributes:
        min_distance_mm: (n_sections,) smallest tube-to-world distance per section (inf for a
            section wholly inside the guide).
        nearest_surface: the surface that distance is to, per section ("" if none).
        contacts: every section/surface pair within the margin.
        point_distance_mm: (N,) tube distance at each backbone point (nan inside the guide).
    """

    min_distance_mm: np.ndarray
    nearest_surface: tuple[str, ...]
    contacts: tuple[Contact, ...]
    point_distance_mm: np.ndarray = field(repr=False)

    @property
    def min_mm(self) -> float:
        """Smallest clearance of the whole arm, mm."""
        return float(np.min(self.min_distance_mm))

    @property
    def in_contact(self) -> bool:
        """Whether any section touches anything."""
        return bool(self.contacts)


_FIELDS: dict[Aerofoil, SectionField] = {}


def _field_for(aerofoil: Aerofoil) -> SectionField:
    """The section field of an aerofoil, built once per process (aerofoils are immutable)."""
    f = _FIELDS.get(aerofoil)
    if f is None:
        f = SectionField(aerofoil.outline_at)
        _FIELDS[aerofoil] = f
    return f


def body_radii(arm: Arm) -> tuple[np.ndarray, np.ndarray]:
    """Section index and tube radius of each point of the FK backbone (the base point belongs to
    section 0)."""
    idx, _s = backbone_layout(arm)
    idx = np.maximum(idx, 0)
    return idx, np.asarray(arm.section_outer_radii_mm)[idx]


class Clearance:
    """Distance from the arm's body to a world; precomputes everything per world.

    Args:
        world: the mock-up.
        arm: the robot (section radii and backbone layout).
        contact_margin_mm: a section closer than this to a surface is reported as a contact.
        midpoints: also check the midpoint of every segment (the tube between two points).
        exact: use the exact polygon distance for aerofoils instead of the precomputed field
            (slower; the field agrees within about 0.05 mm).
    """

    def __init__(self, world: World, arm: Arm, contact_margin_mm: float = 0.0, midpoints: bool = True, exact: bool = False) -> None:
        self.world = world
        self.arm = arm
        self.contact_margin_mm = float(contact_margin_mm)
        self.refine_within_mm = 1.0 if midpoints else 0.0
        self._layout_idx, self._layout_r = body_radii(arm)
        an = world.annulus
        self._inner = np.column_stack([an.x_mm, an.inner_radius_mm])
        self._outer = np.column_stack([an.x_mm, an.outer_radius_mm])
        self._x_range = (float(an.x_mm[0]), float(an.x_mm[-1]))
        segs_a = np.vstack([self._inner[:-1], self._outer[:-1]])
        segs_ab = np.vstack([np.diff(self._inner, axis=0), np.diff(self._outer, axis=0)])
        self._wall_segs = (segs_a, segs_ab, np.maximum((segs_ab**2).sum(axis=1), 1e-300), len(self._inner) - 1)
        a, ab, L2, k = self._wall_segs
        self._wall_cols = (a[:, 0:1], a[:, 1:2], ab[:, 0:1], ab[:, 1:2], L2[:, None], k)
        self._rows = []
        for row in world.rows:
            a0, a1 = row.aerofoil.axial_extent_mm
            self._rows.append(
                (
                    row,
                    np.ascontiguousarray(row.aerofoil.outline_at),
                    row.axial_position_mm + a0,
                    row.axial_position_mm + a1,
                    math.tan(row.aerofoil.stagger_rad),
                    (a0, a1),
                    None if exact else _field_for(row.aerofoil),
                )
            )
        R = world.engine_from_base[:3, :3]
        self._R = R.T.copy()  # for row-vector points: p_e = p_b @ R^T + t
        self._t = world.engine_from_base[:3, 3].copy()
        starts = np.asarray(arm.section_starts_mm)
        self._section_starts = starts
        self._section_radii = np.asarray(arm.section_outer_radii_mm)

    # ------------------------------------------------------------------ core
    def _wall_distances(self, x: np.ndarray, rho: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Unsigned distance of (x, r) points to the hub and casing profiles (one pass over both;
        segments along the first axis, so that the minimum over them is elementwise)."""
        ax, ay, abx, aby, L2, k = self._wall_cols
        dx = x - ax  # (segments, N)
        dy = rho - ay
        t = dx * abx
        t += dy * aby
        t /= L2
        np.maximum(t, 0.0, out=t)
        np.minimum(t, 1.0, out=t)
        ex = dx - t * abx
        ey = dy - t * aby
        ex *= ex
        ey *= ey
        ex += ey
        return np.sqrt(ex[:k].min(axis=0)), np.sqrt(ex[k:].min(axis=0))

    def distances(self, points_base_mm: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Centreline distance of points (N, 3, base frame) to the world and the surface code.

        Returns:
            (distance (N,) mm, negative inside material; code (N,): -1 inner wall, -2 outer
            wall, else ``1000 * row_index + aerofoil index``).
        """
        P = np.asarray(points_base_mm, dtype=float) @ self._R + self._t
        x = P[:, 0]
        rho = np.hypot(P[:, 1], P[:, 2])
        d_in, d_out = self._wall_distances(x, rho)
        within = (x >= self._x_range[0]) & (x <= self._x_range[1])
        r_in = np.interp(x, self._inner[:, 0], self._inner[:, 1])
        r_out = np.interp(x, self._outer[:, 0], self._outer[:, 1])
        d_in = np.where(within & (rho < r_in), -d_in, d_in)
        d_out = np.where(within & (rho > r_out), -d_out, d_out)
        inner = d_in <= d_out
        best = np.where(inner, d_in, d_out)
        code = np.where(inner, -1, -2)
        phi = None
        x_lo, x_hi = float(x.min()), float(x.max())
        for ri, (row, poly, x0, x1, tan_st, (a0, a1), fld) in enumerate(self._rows):
            if max(x0 - x_hi, x_lo - x1) >= float(best.max()):
                continue  # every point is axially farther from the row than from the walls
            gap = np.maximum(x0 - x, x - x1)
            sel = np.nonzero(gap < best)[0]
            if sel.size == 0:
                continue
            if phi is None:
                phi = np.arctan2(-P[:, 1], P[:, 2])
            xs, rs, ps = x[sel], rho[sel], phi[sel]
            a = xs - row.axial_position_mm
            t_mid = np.minimum(np.maximum(a, a0), a1) * tan_st
            rel = ps - row.phase_rad - t_mid / rs
            kf = np.floor(rel / row.pitch_rad)
            n_s = sel.size
            k = (np.concatenate([kf, kf + 1.0]).astype(int)) % row.count  # the aerofoils either side
            ps2 = np.concatenate([ps, ps])
            rs2 = np.concatenate([rs, rs])
            dphi = (ps2 - (row.phase_rad + k * row.pitch_rad) + math.pi) % (2.0 * math.pi) - math.pi
            a2, t2 = np.concatenate([a, a]), rs2 * dphi
            d2 = fld.lookup(a2, t2) if fld is not None else signed_distance_polygon(np.column_stack([a2, t2]), poly)[0]
            if rs.max() > row.tip_radius_mm or rs.min() < row.hub_radius_mm:  # beyond the tip or the hub
                excess = np.maximum(np.maximum(rs2 - row.tip_radius_mm, row.hub_radius_mm - rs2), 0.0)
                d2 = np.where(excess > 0.0, np.where(d2 > 0.0, np.hypot(d2, excess), excess), d2)
            second = d2[n_s:] < d2[:n_s]
            best_s = np.where(second, d2[n_s:], d2[:n_s])
            best_k = np.where(second, k[n_s:], k[:n_s])
            upd = best_s < best[sel]
            best[sel[upd]] = best_s[upd]
            code[sel[upd]] = 1000 * ri + best_k[upd]
        return best, code

    def surface_name(self, code: int) -> str:
        """Name of a surface code from :meth:`distances`."""
        if code == -1:
            return "annulus/inner"
        if code == -2:
            return "annulus/outer"
        return self._rows[code // 1000][0].blade_name(code % 1000)

    def _sections_for(self, pts: np.ndarray) -> np.ndarray:
        seg = np.linalg.norm(np.diff(pts, axis=0), axis=1)
        from_tip = np.concatenate([np.cumsum(seg[::-1])[::-1], [0.0]])
        s = self.arm.total_length_mm - from_tip
        return np.clip(np.searchsorted(self._section_starts, s, side="right") - 1, 0, len(self._section_starts) - 1)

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
        if idx.size == n:  # the whole arm out of the guide (the usual case): slices, not gathers
            pair = idx[:-1]
            Q = np.concatenate([B, 0.5 * (B[:-1] + B[1:])]) if self.refine_within_mm > 0 else B
        else:
            pair = idx[:-1][np.diff(idx) == 1]  # segments with both ends outside the guide
            Q = np.vstack([B[idx], 0.5 * (B[pair] + B[pair + 1])]) if self.refine_within_mm > 0 else B[idx]
        d, c = self.distances(Q)
        m = idx.size
        dist[idx] = d[:m] - rad[idx]
        all_d = d - np.concatenate([rad[idx], np.maximum(rad[pair], rad[pair + 1])])[: len(d)]
        all_s = np.concatenate([sec[idx], np.where(rad[pair] >= rad[pair + 1], sec[pair], sec[pair + 1])])[: len(d)]
        # each section's nearest: its smallest distance, the first such on a tie
        np.minimum.at(mins, all_s, all_d)
        cand = np.flatnonzero(all_d == mins[all_s])
        first = np.full(n_sec, len(all_d))
        np.minimum.at(first, all_s[cand], cand)
        for s_, j in enumerate(first.tolist()):
            if j < len(all_d):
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
