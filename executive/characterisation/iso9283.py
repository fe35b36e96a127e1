"""The maths of arm characterisation: payload fit, navigation deviation, ISO 9283 AP and RP.

Pure functions over measured arrays (no I/O): ``onwing characterise`` gathers the data from a
pack and a tip tracker, and calls these. Each returns a small dataclass that the report
writes as a table row. Positions in mm, masses in g.

ISO 9283 (section 7.2): for a commanded position c and n attained positions x_j,

* pose accuracy  AP = | mean(x_j) - c |
* repeatability  RP = mean(l_j) + 3 S_l,  l_j = | x_j - mean(x) |,
  S_l = sqrt( sum (l_j - mean(l))^2 / (n - 1) ).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = [
    "LinearFit",
    "linear_fit",
    "PoseStats",
    "pose_stats",
    "NavigationStats",
    "navigation_stats",
    "point_to_polyline_mm",
    "PAPER_TABLE_IV",
]

#: The paper's Table IV: end load (g) -> TCP deflection (mm).
PAPER_TABLE_IV: dict[float, float] = {50.0: 5.4, 100.0: 10.3, 150.0: 15.7, 200.0: 21.1}


@dataclass(frozen=True)
class LinearFit:
    """Least-squares line y = slope * x + intercept, with its coefficient of determination."""

    slope: float
    intercept: float
    r2: float
    n: int


def linear_fit(x: np.ndarray, y: np.ndarray) -> LinearFit:
    """Ordinary least-squares fit of y on x.

    Raises:
        ValueError: fewer than two points, different lengths, non-finite values, or all x equal.
    """
    xa = np.asarray(x, dtype=float).ravel()
    ya = np.asarray(y, dtype=float).ravel()
    if xa.shape != ya.shape:
        raise ValueError(f"x has {xa.size} values and y {ya.size}: they must match")
    if xa.size < 2:
        raise ValueError("a line needs at least two points")
    if not (np.all(np.isfinite(xa)) and np.all(np.isfinite(ya))):
        raise ValueError("the data contain NaN or infinite values")
    xm, ym = xa.mean(), ya.mean()
    sxx = float(np.sum((xa - xm) ** 2))
    if sxx == 0.0:
        raise ValueError("all x values are equal: no slope can be fitted")
    slope = float(np.sum((xa - xm) * (ya - ym)) / sxx)
    intercept = float(ym - slope * xm)
    resid = ya - (slope * xa + intercept)
    syy = float(np.sum((ya - ym) ** 2))
    r2 = 1.0 - float(np.sum(resid**2)) / syy if syy > 0 else 1.0
    return LinearFit(slope=slope, intercept=intercept, r2=r2, n=int(xa.size))


@dataclass(frozen=True)
class PoseStats:
    """ISO 9283 statistics of one commanded pose (positions only), mm."""

    ap_mm: float
    rp_mm: float
    mean_mm: tuple[float, float, float]
    n: int


def pose_stats(commanded_mm: np.ndarray, attained_mm: np.ndarray) -> PoseStats:
    """Accuracy AP and repeatability RP of ``attained_mm`` (n, 3) against ``commanded_mm`` (3,).

    Raises:
        ValueError: wrong shapes, fewer than two attained positions, or non-finite values.
    """
    c = np.asarray(commanded_mm, dtype=float).reshape(-1)
    x = np.asarray(attained_mm, dtype=float)
    if c.shape != (3,) or x.ndim != 2 or x.shape[1] != 3:
        raise ValueError(f"commanded must be (3,) and attained (n, 3); got {c.shape} and {x.shape}")
    if x.shape[0] < 2:
        raise ValueError("repeatability needs at least two attained positions")
    if not (np.all(np.isfinite(c)) and np.all(np.isfinite(x))):
        raise ValueError("the positions contain NaN or infinite values")
    mean = x.mean(axis=0)
    ap = float(np.linalg.norm(mean - c))
    lj = np.linalg.norm(x - mean, axis=1)
    lbar = float(lj.mean())
    sl = float(np.sqrt(np.sum((lj - lbar) ** 2) / (x.shape[0] - 1)))
    return PoseStats(ap_mm=ap, rp_mm=lbar + 3.0 * sl, mean_mm=(float(mean[0]), float(mean[1]), float(mean[2])), n=int(x.shape[0]))


def point_to_polyline_mm(points_mm: np.ndarray, polyline_mm: np.ndarray) -> np.ndarray:
    """Distance of each point (n, 3) to the polyline (m, 3), mm."""
    p = np.asarray(points_mm, dtype=float).reshape(-1, 3)
    a = np.asarray(polyline_mm, dtype=float).reshape(-1, 3)
    if a.shape[0] == 1:
        return np.linalg.norm(p - a[0], axis=1)
    s0, s1 = a[:-1], a[1:]
    d = s1 - s0
    dd = np.maximum(np.einsum("ij,ij->i", d, d), 1e-300)
    t = np.clip(np.einsum("pij,ij->pi", p[:, None, :] - s0[None], d) / dd[None], 0.0, 1.0)
    closest = s0[None] + t[..., None] * d[None]
    return np.min(np.linalg.norm(p[:, None, :] - closest, axis=2), axis=1)


@dataclass(frozen=True)
class NavigationStats:
    """Deviation of the body from the path along an insertion, mm."""

    max_mm: float
    rms_mm: float
    per_step_max_mm: np.ndarray


def navigation_stats(
    body_per_step_mm: list[np.ndarray], path_mm: np.ndarray, insertion_mm: np.ndarray, arc_mm: np.ndarray
) -> NavigationStats:
    """Body deviation from the path at each insertion step.

    Args:
        body_per_step_mm: for each step, the body points outside the guide (k, 3).
        path_mm: the desired path from the guide exit (m, 3).
        insertion_mm: insertion at each step (steps,).
        arc_mm: arc length of each path point from the exit (m,).

    Returns:
        Max and RMS over all body points of every step of the distance to the path travelled
        so far, and each step's max.
    """
    path = np.asarray(path_mm, dtype=float)
    arc = np.asarray(arc_mm, dtype=float)
    per_step = []
    sq: list[np.ndarray] = []
    for body, ins in zip(body_per_step_mm, np.asarray(insertion_mm, dtype=float), strict=True):
        b = np.asarray(body, dtype=float).reshape(-1, 3)
        if b.size == 0:
            per_step.append(0.0)
            continue
        upto = path[arc <= ins + 1e-9]
        if upto.shape[0] == 0:
            upto = path[:1]
        d = point_to_polyline_mm(b, upto)
        per_step.append(float(d.max()))
        sq.append(d**2)
    allsq = np.concatenate(sq) if sq else np.zeros(1)
    return NavigationStats(
        max_mm=float(max(per_step) if per_step else 0.0), rms_mm=float(np.sqrt(allsq.mean())), per_step_max_mm=np.array(per_step)
    )
