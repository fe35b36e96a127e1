"""Navigation paths: centrelines in the base frame that the tip (and then the body) follows.

A path starts at the guide exit (the base frame's origin) heading +x. Path files
(``missions/paths/*.yaml``) give it either as segments::

    segments:
      - arc: {angle_deg: 19, length_mm: 132, toward: [0, 0, 1]}   # bend toward +z
      - line: {length_mm: 280}

(``toward`` is a world direction: the arc turns the current heading toward it, in the plane
the two span) or as ``points_mm: [[x, y, z], ...]``, which are resampled smoothly (a cubic
spline in chord length, leaving the exit along +x). Internally a path is a dense polyline
(0.2 mm) parameterised by arc length; :meth:`PathSpec.points_mm` resamples it at any step.
Bad files raise :class:`skills.yamlio.FileError` naming the file, line and what to fix.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from skills.yamlio import Doc, FileError, load_yaml, parse_yaml

__all__ = ["PathSpec", "load_path", "parse_path", "path_from_points", "path_from_segments", "arc_lengths"]

_DENSE_MM = 0.2


def arc_lengths(points_mm: np.ndarray) -> np.ndarray:
    """Cumulative arc length along a polyline (N,3) -> (N,), starting at 0."""
    p = np.asarray(points_mm, dtype=float)
    return np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(p, axis=0), axis=1))])


@dataclass(frozen=True)
class PathSpec:
    """A path from the guide exit, as a dense polyline parameterised by arc length.

    Attributes:
        dense_mm: (N, 3) points every ~0.2 mm, the first at the exit.
        sigma_mm: (N,) arc length of each dense point.
        source: where it came from (file name, or a description).
    """

    dense_mm: np.ndarray
    sigma_mm: np.ndarray
    source: str = ""

    @property
    def length_mm(self) -> float:
        """Arc length of the path, mm."""
        return float(self.sigma_mm[-1])

    def at(self, sigma_mm: Any) -> np.ndarray:
        """Points at arc lengths ``sigma_mm`` (clipped to the path), shape (..., 3)."""
        s = np.clip(np.asarray(sigma_mm, dtype=float), 0.0, self.length_mm)
        return np.stack([np.interp(s, self.sigma_mm, self.dense_mm[:, i]) for i in range(3)], axis=-1)

    def points_mm(self, step_mm: float = 2.0) -> np.ndarray:
        """The path resampled every ``step_mm`` of arc length from the exit, end included, (N, 3)."""
        if not (step_mm > 0 and math.isfinite(step_mm)):
            raise ValueError(f"step_mm must be a positive number, got {step_mm!r}")
        n = max(int(math.floor(self.length_mm / step_mm + 1e-9)), 1)
        s = np.arange(n + 1) * step_mm
        if self.length_mm - s[-1] > 1e-6 * step_mm:
            s = np.append(s, self.length_mm)
        else:
            s[-1] = self.length_mm
        return self.at(s)

    def heading_at(self, sigma_mm: float) -> np.ndarray:
        """Unit tangent at arc length ``sigma_mm``."""
        s = float(np.clip(sigma_mm, 0.0, self.length_mm))
        a, b = self.at(max(s - 0.2, 0.0)), self.at(min(s + 0.2, self.length_mm))
        d = b - a
        return d / np.linalg.norm(d)


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v)


def path_from_segments(segments: Sequence[dict[str, Any]], source: str = "<segments>") -> PathSpec:
    """Build a path from segment dicts: ``{"arc": {angle_deg, length_mm, toward}}`` or ``{"line": {length_mm}}``.

    Raises:
        ValueError: a segment is malformed (see :func:`load_path` for the checked file version).
    """
    pts = [np.zeros(3)]
    p = np.zeros(3)
    h = np.array([1.0, 0.0, 0.0])
    for i, seg in enumerate(segments):
        kind, spec = _segment_kind(seg, i)
        length = float(spec["length_mm"])
        if not (math.isfinite(length) and length > 0):
            raise ValueError(f"segment {i}: length_mm must be > 0, got {length}")
        n = max(int(math.ceil(length / _DENSE_MM)), 1)
        u = np.arange(1, n + 1) * (length / n)
        if kind == "line":
            new = p + u[:, None] * h
            h_end = h
        else:
            ang = math.radians(float(spec["angle_deg"]))
            t = np.asarray(spec["toward"], dtype=float)
            if not (math.isfinite(ang) and 0 < ang <= 2 * math.pi):
                raise ValueError(f"segment {i}: angle_deg must be in (0, 360]")
            if t.shape != (3,) or not np.isfinite(t).all():
                raise ValueError(f"segment {i}: toward must be three finite numbers")
            perp = t - (t @ h) * h
            if float(np.linalg.norm(perp)) < 1e-6 * max(float(np.linalg.norm(t)), 1e-12):
                raise ValueError(f"segment {i}: toward is parallel to the heading")
            nrm = _unit(perp)
            r = length / ang
            th = u / r
            new = p + r * np.sin(th)[:, None] * h + r * (1 - np.cos(th))[:, None] * nrm
            h_end = _unit(math.cos(ang) * h + math.sin(ang) * nrm)
        pts.append(new)
        p = new[-1]
        h = h_end
    if len(pts) == 1:
        raise ValueError("a path needs at least one segment")
    dense = np.vstack([pts[0][None, :], *pts[1:]])
    return PathSpec(dense, arc_lengths(dense), source)


def _segment_kind(seg: Any, i: int) -> tuple[str, dict[str, Any]]:
    if not isinstance(seg, dict) or len(seg) != 1:
        raise ValueError(f"segment {i}: must be one of 'arc: {{...}}' or 'line: {{...}}'")
    kind, spec = next(iter(seg.items()))
    if kind not in ("arc", "line"):
        raise ValueError(f"segment {i}: unknown segment type {kind!r}")
    if not isinstance(spec, dict):
        raise ValueError(f"segment {i}: {kind} needs a mapping")
    return str(kind), spec


def path_from_points(points_mm: Any, source: str = "<points>") -> PathSpec:
    """A smooth path through points (N >= 2, the first at the exit), leaving the exit along +x.

    A cubic spline in chord length with its start tangent clamped to +x, sampled densely.

    Raises:
        ValueError: fewer than 2 points, non-finite values, repeated consecutive points, a
            first point away from the exit, or a path that leaves the exit backwards.
    """
    from scipy.interpolate import CubicSpline

    P = np.asarray(points_mm, dtype=float)
    if P.ndim != 2 or P.shape[1] != 3:
        raise ValueError(f"points must be an (N, 3) array, got shape {P.shape}")
    if P.shape[0] < 2:
        raise ValueError(f"a path needs at least 2 points, got {P.shape[0]}")
    if not np.isfinite(P).all():
        raise ValueError("points must be finite (no NaN or inf)")
    if np.linalg.norm(P[0]) > 1e-6:
        raise ValueError(f"the first point must be the guide exit [0, 0, 0], got {P[0].tolist()}")
    d = np.linalg.norm(np.diff(P, axis=0), axis=1)
    if (d < 1e-9).any():
        j = int(np.argmax(d < 1e-9))
        raise ValueError(f"points {j} and {j + 1} are the same point")
    if P[1, 0] <= 0:
        raise ValueError("the path must leave the exit heading +x (the second point has x <= 0)")
    t = np.concatenate([[0.0], np.cumsum(d)])
    cs = CubicSpline(
        t,
        P,
        axis=0,
        bc_type=((1, np.array([1.0, 0.0, 0.0])), "not-a-knot") if len(t) > 2 else ((1, np.array([1.0, 0.0, 0.0])), (2, np.zeros(3))),
    )
    n = max(int(math.ceil(t[-1] / (0.5 * _DENSE_MM))), 2)
    tt = np.linspace(0.0, t[-1], n + 1)
    fine = cs(tt)
    s = arc_lengths(fine)
    m = max(int(math.ceil(s[-1] / _DENSE_MM)), 1)
    ss = np.linspace(0.0, s[-1], m + 1)
    dense = np.stack([np.interp(ss, s, fine[:, i]) for i in range(3)], axis=-1)
    return PathSpec(dense, arc_lengths(dense), source)


_ARC_KEYS = {"angle_deg", "length_mm", "toward"}
_LINE_KEYS = {"length_mm"}
_TOP_KEYS = {"segments", "points_mm", "name", "description"}


def parse_path(doc: Doc) -> PathSpec:
    """Check a parsed path document and build its :class:`PathSpec`.

    Raises:
        FileError: naming the file, line and field, what is wrong and what to do.
    """
    data = doc.data
    if not isinstance(data, dict):
        raise doc.error((), "a path file must be a mapping", "write 'segments: [...]' or 'points_mm: [...]'")
    for k in data:
        if k not in _TOP_KEYS:
            raise doc.error((k,), f"unknown key {k!r}", "use 'segments' or 'points_mm' (and optionally 'name', 'description')")
    has_s, has_p = "segments" in data, "points_mm" in data
    if has_s == has_p:
        raise doc.error((), "give exactly one of 'segments' and 'points_mm'", "see missions/paths/trent_xwb_ipc_stage1.yaml")
    if has_s:
        return _parse_segments(doc)
    return _parse_points(doc)


def _parse_segments(doc: Doc) -> PathSpec:
    segs = doc.get(("segments",))
    if not isinstance(segs, list) or not segs:
        raise doc.error(("segments",), "must be a non-empty list", "list arcs and lines, e.g. '- line: {length_mm: 100}'")
    heading = np.array([1.0, 0.0, 0.0])
    out: list[dict[str, Any]] = []
    for i, seg in enumerate(segs):
        sp: tuple[Any, ...] = ("segments", i)
        if not isinstance(seg, dict) or len(seg) != 1:
            raise doc.error(sp, "a segment must be one 'arc: {...}' or 'line: {...}'", "write one segment per list item")
        kind, spec = next(iter(seg.items()))
        if kind not in ("arc", "line"):
            raise doc.error((*sp, kind), f"unknown segment type {kind!r}", "use 'arc' or 'line'")
        kp = (*sp, kind)
        if not isinstance(spec, dict):
            raise doc.error(
                kp,
                f"'{kind}' needs a mapping",
                "e.g. {length_mm: 100}" if kind == "line" else "e.g. {angle_deg: 20, length_mm: 100, toward: [0, 0, 1]}",
            )
        allowed = _ARC_KEYS if kind == "arc" else _LINE_KEYS
        for k in spec:
            if k not in allowed:
                raise doc.error((*kp, k), f"unknown key {k!r} in a {kind}", f"use {', '.join(sorted(allowed))}")
        length = doc.number((*kp, "length_mm"), minimum=0, exclusive_min=True, unit="mm")
        if kind == "line":
            out.append({"line": {"length_mm": length}})
            continue
        ang = doc.number((*kp, "angle_deg"), minimum=0, exclusive_min=True, maximum=360, unit="deg")
        tw = spec.get("toward")
        tp = (*kp, "toward")
        if not isinstance(tw, list) or len(tw) != 3:
            raise doc.error(tp, "must be a direction [x, y, z]", "e.g. toward: [0, 0, 1] to bend toward +z")
        t = np.array([doc.number((*tp, j), unit="") for j in range(3)])
        if np.linalg.norm(t) < 1e-9:
            raise doc.error(tp, "is the zero vector", "give the world direction to bend toward")
        perp = t - (t @ heading) * heading
        if np.linalg.norm(perp) < 1e-6 * np.linalg.norm(t):
            hd = ", ".join(f"{v:.3g}" for v in heading)
            raise doc.error(
                tp, f"is parallel to the heading [{hd}] there, so it names no bend direction", "give a direction across the heading"
            )
        nrm = _unit(perp)
        a = math.radians(ang)
        heading = _unit(math.cos(a) * heading + math.sin(a) * nrm)
        out.append({"arc": {"angle_deg": ang, "length_mm": length, "toward": t.tolist()}})
    return path_from_segments(out, doc.file)


def _parse_points(doc: Doc) -> PathSpec:
    pts = doc.get(("points_mm",))
    pp: tuple[Any, ...] = ("points_mm",)
    if not isinstance(pts, list):
        raise doc.error(pp, "must be a list of [x, y, z] points", "e.g. points_mm: [[0, 0, 0], [50, 0, 2], ...]")
    if len(pts) < 2:
        raise doc.error(pp, f"too few points ({len(pts)})", "give at least 2 points, the first the guide exit [0, 0, 0]")
    P = np.zeros((len(pts), 3))
    for i, p in enumerate(pts):
        if not isinstance(p, list) or len(p) != 3:
            raise doc.error((*pp, i), "a point must be [x, y, z] in mm", "write three numbers")
        for j in range(3):
            P[i, j] = doc.number((*pp, i, j), unit="mm")
    if np.linalg.norm(P[0]) > 1e-6:
        raise doc.error((*pp, 0), f"the path must start at the guide exit, got {P[0].tolist()}", "make the first point [0, 0, 0]")
    d = np.linalg.norm(np.diff(P, axis=0), axis=1)
    for i, di in enumerate(d):
        if di < 1e-9:
            raise doc.error((*pp, i + 1), f"repeats point {i}", "remove the duplicate")
    if P[1, 0] <= 0:
        raise doc.error((*pp, 1), "the path must leave the exit heading +x", "make the second point's x positive")
    return path_from_points(P, doc.file)


def load_path(file: str | Path) -> PathSpec:
    """Load and check a path file.

    Raises:
        FileError: the file is missing or wrong (file, line, field, what to do).
    """
    return parse_path(load_yaml(file))


def parse_path_text(text: str, file: str = "<string>") -> PathSpec:
    """Like :func:`load_path` for YAML text (for tests and tools)."""
    return parse_path(parse_yaml(text, file))


_ = FileError  # re-exported for callers that catch it from here
