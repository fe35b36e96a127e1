"""Vectorised 2-D distance helpers (numpy): points to polylines and closed outlines.

Used by the clearance check (aerofoil sections in their (a, t) plane, annulus walls in the
meridional (x, r) plane) and by the world loader (throat of a row).
"""

from __future__ import annotations

import numpy as np

__all__ = ["points_to_polyline", "inside_polygon", "signed_distance_polygon"]


def points_to_polyline(points: np.ndarray, poly: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Distance from each point (N, 2) to an open polyline (M, 2).

    Returns:
        (distance (N,), index of the nearest segment (N,)).
    """
    p = np.asarray(points, dtype=float)
    px, py = p[:, 0:1], p[:, 1:2]
    ax, ay = poly[:-1, 0][None, :], poly[:-1, 1][None, :]
    bx, by = poly[1:, 0][None, :] - ax, poly[1:, 1][None, :] - ay
    L2 = np.maximum(bx * bx + by * by, 1e-300)
    dx, dy = px - ax, py - ay
    t = np.clip((dx * bx + dy * by) / L2, 0.0, 1.0)
    ex, ey = dx - t * bx, dy - t * by
    d2 = ex * ex + ey * ey
    j = d2.argmin(axis=1)
    return np.sqrt(d2[np.arange(len(j)), j]), j


def inside_polygon(points: np.ndarray, poly: np.ndarray) -> np.ndarray:
    """Whether each point (N, 2) lies inside the closed outline (M, 2) (even-odd rule)."""
    x, y = points[:, 0][:, None], points[:, 1][:, None]
    x0, y0 = poly[:, 0][None, :], poly[:, 1][None, :]
    x1, y1 = np.roll(poly[:, 0], -1)[None, :], np.roll(poly[:, 1], -1)[None, :]
    cond = (y0 > y) != (y1 > y)
    with np.errstate(divide="ignore", invalid="ignore"):
        xc = x0 + (y - y0) * (x1 - x0) / (y1 - y0)
    return (cond & (x < xc)).sum(axis=1) % 2 == 1


def signed_distance_polygon(points: np.ndarray, poly: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Signed distance from points (N, 2) to a closed outline (M, 2): negative inside.

    Returns:
        (signed distance (N,), nearest edge index (N,)).
    """
    closed = np.vstack([poly, poly[:1]])
    d, j = points_to_polyline(points, closed)
    return np.where(inside_polygon(points, poly), -d, d), j
