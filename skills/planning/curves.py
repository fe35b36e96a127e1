"""Polyline centrelines: arc length, even resampling, tangents and discrete curvature (numpy)."""

from __future__ import annotations

import numpy as np

__all__ = ["arc_lengths", "resample", "curvature", "tangents", "point_at"]


def arc_lengths(points_mm: np.ndarray) -> np.ndarray:
    """Cumulative arc length at each point of a polyline, mm (first 0)."""
    p = np.asarray(points_mm, dtype=float)
    if len(p) < 2:
        return np.zeros(len(p))
    return np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(p, axis=0), axis=1))])


def resample(points_mm: np.ndarray, step_mm: float) -> np.ndarray:
    """Points evenly spaced by arc length (about ``step_mm``), keeping both ends."""
    p = np.asarray(points_mm, dtype=float)
    s = arc_lengths(p)
    keep = np.concatenate([[True], np.diff(s) > 1e-9])
    p, s = p[keep], s[keep]
    if len(p) < 2:
        return p.copy()
    n = max(2, int(np.ceil(s[-1] / step_mm)) + 1)
    t = np.linspace(0.0, s[-1], n)
    return np.stack([np.interp(t, s, p[:, i]) for i in range(3)], axis=1)


def point_at(points_mm: np.ndarray, arc_mm: float) -> np.ndarray:
    """The point at arc length ``arc_mm`` along the polyline (clipped to its ends)."""
    p = np.asarray(points_mm, dtype=float)
    s = arc_lengths(p)
    return np.array([np.interp(arc_mm, s, p[:, i]) for i in range(3)])


def tangents(points_mm: np.ndarray) -> np.ndarray:
    """Unit tangent at each point (central differences, one-sided at the ends)."""
    p = np.asarray(points_mm, dtype=float)
    d = np.gradient(p, axis=0)
    n = np.linalg.norm(d, axis=1, keepdims=True)
    return d / np.maximum(n, 1e-12)


def curvature(points_mm: np.ndarray) -> np.ndarray:
    """Discrete curvature (1/mm) at each point: turning angle between neighbouring chords over their mean length.

    The two end points get the value of their neighbour.
    """
    p = np.asarray(points_mm, dtype=float)
    if len(p) < 3:
        return np.zeros(len(p))
    d = np.diff(p, axis=0)
    ln = np.linalg.norm(d, axis=1)
    t = d / np.maximum(ln, 1e-12)[:, None]
    cosang = np.clip(np.sum(t[1:] * t[:-1], axis=1), -1.0, 1.0)
    k = np.arccos(cosang) / np.maximum(0.5 * (ln[1:] + ln[:-1]), 1e-12)
    return np.concatenate([[k[0]], k, [k[-1]]])
