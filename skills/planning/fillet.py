"""Rounding a searched polyline into lines and circular arcs the arm's sections can hold.

Each corner of the polyline becomes a circular arc tangent to both of its legs. The radius is
as large as the legs allow (up to a preferred radius, so the long proximal sections see gentle
bends), and never below the smallest radius the section that will pass there can hold (its
curvature limit, :class:`skills.planning.profile.ArmProfile`). A corner that cannot be rounded
at that smallest radius within its legs is reported: it is a bend too tight for that section.
"""

from __future__ import annotations

import math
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
    end_straight_mm: float = 4.0,
) -> FilletResult:
    """Round every corner of ``vertices_mm`` with a circular arc.

    Args:
        vertices_mm: (K, 3) polyline; its first and last legs (the lead-out from the guide and
            the approach to the goal) belong wholly to their one corner.
        profile: the arm's curvature limits along the path.
        preferred_radius_mm: largest radius used.
        radius_scale: optional (K,) factor (0..1] on the radius of each corner (to tighten
            a corner that cuts too close to a surface).
        step_mm: spacing of the sampled arc points.
        end_straight_mm: straight length kept at the start of the lead-out and the end of the
            approach (at most 40 % of those legs), so the path leaves the guide and reaches the
            goal along their headings.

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
    theta = np.zeros(K)
    rmin = np.zeros(K)
    secs = np.zeros(K, dtype=int)
    for i in range(1, K - 1):
        a = _unit(V[i] - V[i - 1])
        b = _unit(V[i + 1] - V[i])
        theta[i] = float(np.arccos(np.clip(a @ b, -1.0, 1.0)))
        # the arc starts before the vertex, where a longer (stiffer) section may pass: take the
        # limit at the arc's start (two fixed-point passes on its tangent length)
        r_i = 0.0
        for _ in range(3):
            arm_arc = profile.arm_arc_on_path(s_v[i] - r_i * math.tan(0.5 * theta[i]), total)
            r_i = 1.0 / float(profile.curvature_limit_at(arm_arc))
        rmin[i] = r_i
        secs[i] = int(profile.section_at(arm_arc))
    half = np.tan(0.5 * theta)
    t_min = rmin * half
    t_pref = np.maximum(preferred_radius_mm * scale * half, t_min)
    # share each leg between its two corners: each gets its minimum first, the rest in
    # proportion to what it would like beyond that (an end leg belongs to its one corner)
    avail_left = np.full(K, np.inf)  # room corner i has on its incoming leg
    avail_right = np.full(K, np.inf)  # ... on its outgoing leg
    for j in range(K - 1):
        i0, i1 = j, j + 1  # corners at the leg's ends (0 and K-1 are the path's ends)
        leg = legs[j]
        if j == 0 or j == K - 2:  # keep the lead-out and the approach partly straight
            leg = leg - min(0.4 * leg, end_straight_mm)
        w0 = t_pref[i0] if 0 < i0 < K - 1 else 0.0
        w1 = t_pref[i1] if 0 < i1 < K - 1 else 0.0
        m0 = t_min[i0] if 0 < i0 < K - 1 else 0.0
        m1 = t_min[i1] if 0 < i1 < K - 1 else 0.0
        if w0 + w1 <= leg:
            a0, a1 = w0, w1
        elif m0 + m1 <= leg:
            rest = leg - m0 - m1
            e0, e1 = w0 - m0, w1 - m1
            f = rest / max(e0 + e1, 1e-12)
            a0, a1 = m0 + f * e0, m1 + f * e1
        else:
            f = leg / max(m0 + m1, 1e-12)
            a0, a1 = f * m0, f * m1
        avail_right[i0] = a0
        avail_left[i1] = a1
    tans = np.zeros(K)
    radii = np.zeros(K)
    corners: list[Corner] = []
    for i in range(1, K - 1):
        th = float(theta[i])
        if th < 1e-6:
            corners.append(Corner(i, th, 0.0, float(rmin[i]), int(secs[i]), float(s_v[i]), True))
            continue
        t_use = min(avail_left[i], avail_right[i], t_pref[i])
        r = t_use / half[i]
        ok = r >= rmin[i] * (1.0 - 1e-6)
        radii[i] = r
        tans[i] = t_use
        corners.append(Corner(i, th, float(r), float(rmin[i]), int(secs[i]), float(s_v[i]), bool(ok)))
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
    return FilletResult(np.array(out), corners)
