"""Rounding a searched polyline into lines and circular arcs the arm's sections can hold.

Each corner of the polyline becomes a circular arc tangent to both of its legs. The radius is
as large as the legs allow (up to a preferred radius, so the long proximal sections see gentle
bends), and never below the smallest radius the section that will pass there can hold (its
curvature limit, :class:`skills.planning.profile.ArmProfile`). A corner that cannot be rounded
at that smallest radius within its legs is reported: it is a bend too tight for that section.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from skills.planning.curves import arc_lengths
from skills.planning.profile import ArmProfile

__all__ = ["Corner", "FilletResult", "fillet_path"]


@dataclass(frozen=True)
class Corner:
    """One rounded corner.

    Attributes:
        index: vertex index in the polyline.
        angle_rad: turning angle.
        radius_mm: arc radius used (0 for a corner that could not be rounded).
        min_radius_mm: smallest radius the passing section can hold.
        section: index of the most proximal section that passes the corner.
        path_arc_mm: arc length of the corner along the polyline.
        ok: rounded at or above the minimum radius.
    """

    index: int
    angle_rad: float
    radius_mm: float
    min_radius_mm: float
    section: int
    path_arc_mm: float
    ok: bool


@dataclass
class FilletResult:
    """Rounded path and its corners."""

    points_mm: np.ndarray
    corners: list[Corner]

    @property
    def ok(self) -> bool:
        """Every corner rounded at a radius its section can hold."""
        return all(c.ok for c in self.corners)


def _unit(v: np.ndarray) -> np.ndarray:
    return v / max(float(np.linalg.norm(v)), 1e-12)


def fillet_path(
    vertices_mm: np.ndarray,
    profile: ArmProfile,
    *,
    preferred_radius_mm: float = 250.0,
    radius_scale: np.ndarray | None = None,
    step_mm: float = 2.0,
    end_legs_full: bool = True,
) -> FilletResult:
    """Round every corner of ``vertices_mm`` with a circular arc.

    Args:
        vertices_mm: (K, 3) polyline; the first leg and the last leg are kept straight where
            they meet the path's ends (the lead-out from the guide and the approach to the goal).
        profile: the arm's curvature limits along the path.
        preferred_radius_mm: largest radius used.
        radius_scale: optional (K,) factor (0..1] on the radius of each corner (to tighten
            a corner that cuts too close to a surface).
        step_mm: spacing of the sampled arc points.
        end_legs_full: the first and last legs may be used in full by their one corner.

    Returns:
        :class:`FilletResult` with densely sampled points (lines and arcs).
    """
    V = np.asarray(vertices_mm, dtype=float)
    keep = [0]
    for i in range(1, len(V)):
        if np.linalg.norm(V[i] - V[keep[-1]]) > 1e-6:
            keep.append(i)
    V = V[keep]
    K = len(V)
    if K < 3:
        return FilletResult(V.copy(), [])
    total = float(arc_lengths(V)[-1])
    legs = np.linalg.norm(np.diff(V, axis=0), axis=1)
    s_v = arc_lengths(V)
    scale = np.ones(K) if radius_scale is None else np.asarray(radius_scale, dtype=float)
    tans = np.zeros(K)
    radii = np.zeros(K)
    corners: list[Corner] = []
    for i in range(1, K - 1):
        a = _unit(V[i] - V[i - 1])
        b = _unit(V[i + 1] - V[i])
        th = float(np.arccos(np.clip(a @ b, -1.0, 1.0)))
        arm_arc = profile.arm_arc_on_path(s_v[i], total)
        kmax = float(profile.curvature_limit_at(arm_arc))
        rmin = 1.0 / kmax
        sec = int(profile.section_at(arm_arc))
        if th < 1e-6:
            corners.append(Corner(i, th, 0.0, rmin, sec, float(s_v[i]), True))
            continue
        share_prev = 1.0 if (i == 1 and end_legs_full) else 0.5
        share_next = 1.0 if (i == K - 2 and end_legs_full) else 0.5
        t_max = min(share_prev * legs[i - 1], share_next * legs[i])
        half = np.tan(0.5 * th)
        r_fit = t_max / half
        r = min(preferred_radius_mm * scale[i], r_fit)
        ok = r >= rmin * (1.0 - 1e-9)
        if not ok:
            r = min(rmin, r_fit)
        radii[i] = r
        tans[i] = r * half
        corners.append(Corner(i, th, float(r), rmin, sec, float(s_v[i]), bool(ok)))
    # legs shared by two corners: shrink both if their tangents overlap
    for j in range(K - 1):
        need = tans[j] + tans[j + 1]
        if need > legs[j] + 1e-9:
            f = legs[j] / need
            for i in (j, j + 1):
                if 0 < i < K - 1 and tans[i] > 0:
                    tans[i] *= f
                    radii[i] *= f
    out: list[np.ndarray] = [V[0]]
    for i in range(1, K - 1):
        a = _unit(V[i] - V[i - 1])
        b = _unit(V[i + 1] - V[i])
        if tans[i] <= 0:
            out.append(V[i])
            continue
        p1 = V[i] - tans[i] * a
        th = float(np.arccos(np.clip(a @ b, -1.0, 1.0)))
        nrm = _unit(b - a * (a @ b))
        centre = p1 + radii[i] * nrm
        m = max(2, int(np.ceil(radii[i] * th / step_mm)) + 1)
        for phi in np.linspace(0.0, th, m):
            out.append(centre - radii[i] * np.cos(phi) * nrm + radii[i] * np.sin(phi) * a)
    out.append(V[-1])
    pts = np.array(out)
    # refresh corners with the radii actually used after overlap shrinking
    fixed = []
    for c in corners:
        r = float(radii[c.index])
        fixed.append(
            Corner(
                c.index,
                c.angle_rad,
                r,
                c.min_radius_mm,
                c.section,
                c.path_arc_mm,
                bool(c.ok and (r >= c.min_radius_mm * 0.999 or c.angle_rad < 1e-6)),
            )
        )
    return FilletResult(pts, fixed)
