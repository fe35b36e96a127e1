"""Tool paths for the machining mode: TCP targets and the planned tool frame at each.

:func:`line_path`, :func:`arc_path` and :func:`spline_path` sample a path at a feed speed and
update rate (mm, mm/s, Hz), one target per update of :class:`skills.solvers.machining_ik
.MachiningIK`. Given a ``frame`` (a tool axis, or a whole 3x3 tool frame whose x is the axis)
they return a :class:`ToolPath` that carries it along: held constant, or for an arc turned with
it. A :class:`ToolPath` can also be made with one frame per sample (:func:`frames_between`
turns a frame evenly into another, :func:`turn_axis` points a frame's axis elsewhere). Pure
numpy.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

__all__ = [
    "AXIS_TOLERANCE_RAD",
    "TURN_STEP_RAD",
    "ToolPath",
    "arc_path",
    "as_frame",
    "exp_map",
    "frame_from_axis",
    "frames_between",
    "line_path",
    "rotation_vector",
    "spline_path",
    "turn_axis",
]

#: how far the cutter's axis may leave the planned one along a cut
AXIS_TOLERANCE_RAD = math.radians(1.0)
#: largest turn of the planned tool frame from one target to the next where a path turns the
#: tool in place of cutting (into a cut's frame and back out of it)
TURN_STEP_RAD = math.radians(0.1)


def frame_from_axis(axis: Any, ref: Any = None) -> np.ndarray:
    """A tool frame (3x3, columns x y z) whose x is ``axis``; y is ``ref`` made square to it.

    The roll about the axis (the choice of y) is arbitrary unless ``ref`` is given: right for the
    ``"axis"`` and ``"position"`` modes, not for ``"frame"``.

    Raises:
        ValueError: a zero or non-finite axis.
    """
    x = np.asarray(axis, dtype=float).reshape(3)
    n = float(np.linalg.norm(x))
    if not (np.isfinite(x).all() and n > 1e-12):
        raise ValueError(f"the tool axis must be a finite non-zero 3-vector, got {x.tolist()}")
    x = x / n
    r = np.asarray(ref, dtype=float).reshape(3) if ref is not None else np.eye(3)[int(np.argmin(np.abs(x)))]
    y = r - (r @ x) * x
    if np.linalg.norm(y) < 1e-9:
        y = np.eye(3)[int(np.argmin(np.abs(x)))]
        y = y - (y @ x) * x
    y = y / np.linalg.norm(y)
    return np.column_stack([x, y, np.cross(x, y)])


def as_frame(frame: Any) -> np.ndarray:
    """A (3,) tool axis or a (3, 3) rotation -> a proper rotation (3, 3) (see :func:`frame_from_axis`).

    Raises:
        ValueError: anything else.
    """
    f = np.asarray(frame, dtype=float)
    if f.shape == (3,):
        return frame_from_axis(f)
    if f.shape != (3, 3) or not np.isfinite(f).all():
        raise ValueError(f"a tool frame must be a (3,) tool axis or a (3, 3) rotation, got shape {f.shape}")
    if np.abs(f.T @ f - np.eye(3)).max() > 1e-6 or np.linalg.det(f) < 0:
        raise ValueError("a tool frame must be a rotation (orthonormal columns x = tool axis, y, z; det +1)")
    return f


class ToolPath:
    """A sampled tool path: TCP targets (M, 3) mm and the planned tool frame at each (M, 3, 3).

    A frame's columns are the TCP frame's x (the tool axis), y and z, in the same frame as the
    targets (the IK's: the kinematic model's). ``np.asarray(path)`` gives the targets, so code
    that only wants the points takes a path as it took the (M, 3) arrays.

    Args:
        positions_mm: (M, 3) targets.
        frame: one (3,) tool axis or (3, 3) frame held along the path, or (M, 3, 3) one per sample.
    """

    def __init__(self, positions_mm: Any, frame: Any) -> None:
        P = np.asarray(positions_mm, dtype=float)
        if P.ndim != 2 or P.shape[1] != 3 or len(P) == 0 or not np.isfinite(P).all():
            raise ValueError(f"tool path targets must be a finite (M >= 1, 3) array, got shape {P.shape}")
        F = np.asarray(frame, dtype=float)
        if F.ndim == 3:
            if F.shape != (len(P), 3, 3):
                raise ValueError(f"one frame per target: expected ({len(P)}, 3, 3), got {F.shape}")
            frames = np.array([as_frame(f) for f in F])
        else:
            frames = np.repeat(as_frame(F)[None], len(P), axis=0)
        self.positions_mm = P
        self.frames = frames

    @property
    def axes(self) -> np.ndarray:
        """(M, 3) the planned tool axis at each target."""
        return self.frames[:, :, 0]

    def __len__(self) -> int:
        return len(self.positions_mm)

    def __array__(self, dtype: Any = None, copy: Any = None) -> np.ndarray:
        return self.positions_mm if dtype is None else self.positions_mm.astype(dtype)


def _n_samples(length_mm: float, speed_mm_s: float, rate_hz: float) -> int:
    if not (speed_mm_s > 0 and rate_hz > 0):
        raise ValueError("speed_mm_s and rate_hz must be > 0")
    return max(int(math.ceil(length_mm / (speed_mm_s / rate_hz))), 1)


def _path(points: np.ndarray, frame: Any) -> np.ndarray | ToolPath:
    return points if frame is None else ToolPath(points, frame)


def line_path(p0_mm: Any, p1_mm: Any, speed_mm_s: float = 1.0, rate_hz: float = 100.0, *, frame: Any = None) -> np.ndarray | ToolPath:
    """A straight tool path from p0 to p1 at a feed speed, one target per update, p1 last.

    Returns (M, 3) targets, or with ``frame`` (a (3,) tool axis or (3, 3) frame held along the
    path) a :class:`ToolPath`.
    """
    a, b = np.asarray(p0_mm, dtype=float), np.asarray(p1_mm, dtype=float)
    n = _n_samples(float(np.linalg.norm(b - a)), speed_mm_s, rate_hz)
    u = np.arange(1, n + 1) / n
    return _path(a + u[:, None] * (b - a), frame)


def arc_path(
    center_mm: Any,
    start_mm: Any,
    normal: Any,
    angle_rad: float,
    speed_mm_s: float = 1.0,
    rate_hz: float = 100.0,
    *,
    frame: Any = None,
    frame_turns: bool = False,
) -> np.ndarray | ToolPath:
    """A circular tool path about ``center`` from ``start``, turning ``angle_rad`` right-handed about ``normal``.

    Returns (M, 3) targets, or with ``frame`` a :class:`ToolPath`: the frame held along the arc,
    or with ``frame_turns`` turned with it about ``normal`` (e.g. a cutter kept square to the arc).
    """
    c, s = np.asarray(center_mm, dtype=float), np.asarray(start_mm, dtype=float)
    nrm = np.asarray(normal, dtype=float)
    nrm = nrm / np.linalg.norm(nrm)
    r0 = s - c
    r0 = r0 - (r0 @ nrm) * nrm
    rad = float(np.linalg.norm(r0))
    if rad < 1e-9:
        raise ValueError("start must be away from the centre, off the normal")
    n = _n_samples(rad * abs(angle_rad), speed_mm_s, rate_hz)
    th = np.arange(1, n + 1) / n * angle_rad
    e1 = r0 / rad
    e2 = np.cross(nrm, e1)
    pts = c + (s - c - r0) + rad * (np.cos(th)[:, None] * e1 + np.sin(th)[:, None] * e2)
    if frame is None or not frame_turns:
        return _path(pts, frame)
    F0 = as_frame(frame)
    K = np.array([[0.0, -nrm[2], nrm[1]], [nrm[2], 0.0, -nrm[0]], [-nrm[1], nrm[0], 0.0]])
    rots = np.eye(3) + np.sin(th)[:, None, None] * K + (1 - np.cos(th))[:, None, None] * (K @ K)  # Rodrigues
    return ToolPath(pts, rots @ F0)


def spline_path(points_mm: Any, speed_mm_s: float = 1.0, rate_hz: float = 100.0, *, frame: Any = None) -> np.ndarray | ToolPath:
    """A smooth tool path through points (cubic spline in chord length), at constant speed.

    Returns (M, 3) targets, or with ``frame`` (held along the path) a :class:`ToolPath`.
    """
    from scipy.interpolate import CubicSpline

    P = np.asarray(points_mm, dtype=float)
    if P.ndim != 2 or P.shape[1] != 3 or len(P) < 2:
        raise ValueError("points_mm must be (K >= 2, 3)")
    t = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(P, axis=0), axis=1))])
    cs = CubicSpline(t, P, axis=0, bc_type="natural" if len(P) > 2 else "not-a-knot")
    fine_t = np.linspace(0, t[-1], max(200 * len(P), 400))
    fine = cs(fine_t)
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(fine, axis=0), axis=1))])
    n = _n_samples(float(s[-1]), speed_mm_s, rate_hz)
    ss = np.arange(1, n + 1) / n * s[-1]
    return _path(cs(np.interp(ss, s, fine_t)), frame)


def rotation_vector(R: Any) -> np.ndarray:
    """The log map of a rotation (3x3 -> rotation vector, rad); for angles below pi."""
    Rm = np.asarray(R, dtype=float).reshape(3, 3)
    v = 0.5 * np.array([Rm[2, 1] - Rm[1, 2], Rm[0, 2] - Rm[2, 0], Rm[1, 0] - Rm[0, 1]])
    s = float(np.linalg.norm(v))
    th = math.atan2(s, 0.5 * (np.trace(Rm) - 1.0))
    return v * (th / s if s > 1e-12 else 1.0)


def exp_map(r: Any) -> np.ndarray:
    """The rotation (3x3) of a rotation vector (rad): the inverse of :func:`rotation_vector`."""
    v = np.asarray(r, dtype=float).reshape(3)
    th = float(np.linalg.norm(v))
    K = np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])
    if th < 1e-12:
        return np.eye(3) + K
    return np.eye(3) + math.sin(th) / th * K + (1 - math.cos(th)) / th**2 * (K @ K)


def frames_between(frame0: Any, frame1: Any, n: int) -> np.ndarray:
    """``n`` tool frames (n, 3, 3) turning evenly from ``frame0`` (excluded) to ``frame1`` (last)."""
    F0, F1 = as_frame(frame0), as_frame(frame1)
    r = rotation_vector(F0.T @ F1)
    return np.array([F0 @ exp_map(r * k / n) for k in range(1, n + 1)])


def turn_axis(frame: Any, axis: Any) -> np.ndarray:
    """``frame`` turned by the smallest rotation that takes its x (the tool axis) onto ``axis``."""
    F = as_frame(frame)
    a = frame_from_axis(axis)[:, 0]
    c = np.cross(F[:, 0], a)
    s = float(np.linalg.norm(c))
    th = math.atan2(s, float(F[:, 0] @ a))
    return exp_map(c / s * th) @ F if s > 1e-12 else F.copy()
