"""Targets the way an operator gives them, and the tip poses that satisfy them.

Two kinds:

* :class:`BladeTarget`: "camera 15 mm from the leading edge of blade ipc_r1/07 at 60 % span"
  (or "looking at the notch": the span position of the blade's defect). The camera (the TCP)
  sits ``standoff_mm`` in front of the edge point, looking at it; the nominal view direction
  is downstream along the engine axis, and the planner may tilt it by up to ``cone_deg`` to
  find a way in.
* :class:`PoseTarget`: a tool pose: TCP position and heading, in the base or engine frame.

:func:`parse_target` reads either from a one-line text (``key=value`` words), as given on the
command line or in a mission::

    blade=ipc_r1/07 span=60% standoff_mm=15
    blade=ipc_r1/00 look=notch
    blade=ipc_r1/00 look=notch for=blend
    tcp_mm=1062,-223,343 heading=1,0,0 frame=base

``for=blend`` asks for a stand-off from which the tip stage can also machine a blend there
(see :mod:`skills.planning.reach`); ``blend_depth_mm`` / ``blend_length_mm`` give the largest
defect to allow for (default: the world's defect on that blade with a margin, else 1 x 3 mm).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from skills.world.model import World

__all__ = ["BladeTarget", "PoseTarget", "Target", "TargetError", "parse_target", "goal_candidates", "GoalCandidate"]


class TargetError(ValueError):
    """A target that cannot be understood or does not exist in the world; the message says what to do."""


@dataclass(frozen=True)
class BladeTarget:
    """A camera stand-off in front of a blade's leading edge.

    Attributes:
        blade: ``<row>/<kk>`` (e.g. ``ipc_r1/07``).
        span_position: 0 hub .. 1 tip; None with ``look="notch"`` takes the defect's.
        standoff_mm: distance of the camera (TCP) from the edge point.
        look: ``edge`` or ``notch``.
        cone_deg: largest tilt of the view direction from downstream along the engine axis.
        purpose: ``inspect`` (a camera stand-off) or ``blend`` (a stand-off from which the
            tip stage can also machine the blend there).
        blend_depth_mm, blend_length_mm: for ``blend``, the largest defect to allow for (None:
            the world's defect on the blade with a margin).
    """

    blade: str
    span_position: float | None = None
    standoff_mm: float = 15.0
    look: str = "edge"
    cone_deg: float = 55.0
    purpose: str = "inspect"
    blend_depth_mm: float | None = None
    blend_length_mm: float | None = None

    def describe(self) -> str:
        """One line for reports."""
        sp = "the notch" if self.look == "notch" else f"{100 * (self.span_position or 0):.0f} % span"
        extra = ", ready to blend" if self.purpose == "blend" else ""
        return f"camera {self.standoff_mm:g} mm from the leading edge of {self.blade} at {sp}{extra}"


@dataclass(frozen=True)
class PoseTarget:
    """A tool pose: the TCP at ``tcp_mm`` heading along ``heading``.

    Attributes:
        tcp_mm: (3,) TCP position.
        heading: (3,) direction the tool points (the tip's x axis).
        frame: ``base`` (the arm's) or ``engine``.
    """

    tcp_mm: tuple[float, float, float]
    heading: tuple[float, float, float]
    frame: str = "base"

    def describe(self) -> str:
        """One line for reports."""
        p = ", ".join(f"{v:.1f}" for v in self.tcp_mm)
        h = ", ".join(f"{v:.3f}" for v in self.heading)
        return f"tool at [{p}] mm heading [{h}] ({self.frame} frame)"


Target = BladeTarget | PoseTarget


@dataclass(frozen=True)
class GoalCandidate:
    """One acceptable final pose: TCP position and heading in the base frame, and its tilt."""

    tcp_mm: np.ndarray
    heading: np.ndarray
    tilt_deg: float


def _vec3(text: str, key: str) -> tuple[float, float, float]:
    try:
        vals = [float(v) for v in text.replace("[", "").replace("]", "").split(",")]
    except ValueError:
        raise TargetError(f"{key}={text!r}: expected three numbers separated by commas, e.g. {key}=1,0,0") from None
    if len(vals) != 3 or not all(math.isfinite(v) for v in vals):
        raise TargetError(f"{key}={text!r}: expected three finite numbers, e.g. {key}=1,0,0")
    return (vals[0], vals[1], vals[2])


def _number(text: str, key: str, pct: bool = False) -> float:
    t = text.strip()
    scale = 1.0
    if pct and t.endswith("%"):
        t, scale = t[:-1], 0.01
    try:
        v = float(t) * scale
    except ValueError:
        raise TargetError(f"{key}={text!r}: expected a number") from None
    if not math.isfinite(v):
        raise TargetError(f"{key}={text!r}: expected a finite number")
    return v


def parse_target(text: str) -> Target:
    """Read a target from ``key=value`` words (see the module docstring).

    Raises:
        TargetError: unknown keys, missing or malformed values.
    """
    words = text.replace(";", " ").split()
    kv: dict[str, str] = {}
    for w in words:
        if "=" not in w:
            raise TargetError(f"{w!r} in the target is not key=value (e.g. 'blade=ipc_r1/07 span=60% standoff_mm=15')")
        k, v = w.split("=", 1)
        kv[k.strip().lower()] = v.strip()
    known = {
        "blade",
        "row",
        "span",
        "standoff_mm",
        "look",
        "cone_deg",
        "tcp_mm",
        "heading",
        "frame",
        "for",
        "blend_depth_mm",
        "blend_length_mm",
    }
    bad = sorted(set(kv) - known)
    if bad:
        raise TargetError(f"unknown target key(s) {', '.join(bad)}; use {', '.join(sorted(known))}")
    purpose = kv.get("for", "inspect")
    if purpose not in ("inspect", "blend"):
        raise TargetError(f"for={purpose!r}: use inspect or blend")
    blend_size: list[float | None] = []
    for key in ("blend_depth_mm", "blend_length_mm"):
        size = _number(kv[key], key) if key in kv else None
        if size is not None and size <= 0:
            raise TargetError(f"{key} must be > 0")
        if size is not None and purpose != "blend":
            raise TargetError(f"{key} needs for=blend")
        blend_size.append(size)
    if "tcp_mm" in kv:
        if purpose == "blend":
            raise TargetError(
                "for=blend needs a blade target (blade=<row>/<index> look=notch or span=...): the blend is planned on its edge"
            )
        if "heading" not in kv:
            raise TargetError("a tool pose needs heading=dx,dy,dz with tcp_mm=x,y,z")
        h = np.array(_vec3(kv["heading"], "heading"))
        if np.linalg.norm(h) < 1e-9:
            raise TargetError("heading must not be zero")
        h = h / np.linalg.norm(h)
        frame = kv.get("frame", "base")
        if frame not in ("base", "engine"):
            raise TargetError(f"frame={frame!r}: use base or engine")
        return PoseTarget(_vec3(kv["tcp_mm"], "tcp_mm"), (float(h[0]), float(h[1]), float(h[2])), frame)
    if "blade" not in kv:
        raise TargetError("give blade=<row>/<index> (e.g. blade=ipc_r1/07) or a tool pose tcp_mm=x,y,z heading=dx,dy,dz")
    blade = kv["blade"]
    if "/" not in blade:
        if "row" not in kv:
            raise TargetError(f"blade={blade!r}: name it <row>/<index> (e.g. ipc_r1/07) or add row=<row>")
        try:
            blade = f"{kv['row']}/{int(blade):02d}"
        except ValueError:
            raise TargetError(f"blade={blade!r}: expected a blade index with row=") from None
    look = kv.get("look", "edge")
    if look not in ("edge", "notch"):
        raise TargetError(f"look={look!r}: use edge or notch")
    span = _number(kv["span"], "span", pct=True) if "span" in kv else None
    if span is None and look != "notch":
        raise TargetError("give span=<0..1 or %> (the position along the leading edge) or look=notch")
    if span is not None and not 0.0 <= span <= 1.0:
        raise TargetError(f"span={kv['span']}: must be within 0..1 (or 0..100 %)")
    standoff = _number(kv.get("standoff_mm", "15"), "standoff_mm")
    if standoff <= 0:
        raise TargetError("standoff_mm must be > 0")
    cone = _number(kv.get("cone_deg", "55"), "cone_deg")
    if not 0.0 <= cone <= 80.0:
        raise TargetError("cone_deg must be within 0..80")
    return BladeTarget(blade, span, standoff, look, cone, purpose, blend_size[0], blend_size[1])


def _perp_basis(v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    ref = np.array([0.0, 0.0, 1.0]) if abs(v[2]) < 0.9 else np.array([0.0, 1.0, 0.0])
    a = np.cross(v, ref)
    a /= np.linalg.norm(a)
    return a, np.cross(v, a)


def goal_candidates(world: World, target: Target, tilt_step_deg: float = 7.5, azimuths: int = 8) -> list[GoalCandidate]:
    """The final TCP poses that satisfy ``target``, nominal first, then by increasing tilt.

    Raises:
        TargetError: a blade or row the world does not have, a blade without a defect for
            ``look=notch``.
    """
    if isinstance(target, PoseTarget):
        p = np.asarray(target.tcp_mm, dtype=float)
        h = np.asarray(target.heading, dtype=float)
        if target.frame == "engine":
            p = world.to_base(p[None])[0]
            h = world.base_from_engine[:3, :3] @ h
        return [GoalCandidate(p, h / np.linalg.norm(h), 0.0)]
    try:
        world.blade(target.blade)
    except KeyError as exc:
        raise TargetError(str(exc.args[0])) from None
    span = target.span_position
    if target.look == "notch":
        defects = world.defects_on(target.blade)
        if not defects:
            raise TargetError(f"blade {target.blade} has no defect to look at; give span=... instead of look=notch")
        if span is None:
            span = defects[0].span_position
    if span is None:
        raise TargetError("give span=<0..1 or %> (the position along the leading edge) or look=notch")
    edge = world.edge_frame(target.blade, float(span), base=True)
    point = edge[:3, 3]
    nominal = world.base_from_engine[:3, :3] @ np.array([1.0, 0.0, 0.0])
    a, b = _perp_basis(nominal)
    out = [GoalCandidate(point - target.standoff_mm * nominal, nominal, 0.0)]
    n_rings = int(target.cone_deg // tilt_step_deg)
    for ring in range(1, n_rings + 1):
        tilt = math.radians(ring * tilt_step_deg)
        for j in range(azimuths):
            az = 2 * math.pi * (j + 0.5 * (ring % 2)) / azimuths
            v = math.cos(tilt) * nominal + math.sin(tilt) * (math.cos(az) * a + math.sin(az) * b)
            out.append(GoalCandidate(point - target.standoff_mm * v, v, math.degrees(tilt)))
    return out
