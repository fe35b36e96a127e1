"""Stress-relief blend planning: the circular-arc scallop that removes a leading-edge defect.

Pure maths (numbers in, numbers out; no I/O). The blend is planned in the blade's local
edge frame, a 2-D frame in the blade's plane:

* ``u`` (mm) runs along the leading edge (spanwise), 0 at the defect's centre;
* ``v`` (mm) runs into the blade (chordwise, from the original edge toward the trailing
  edge), 0 on the original edge.

A circular blend of depth ``h`` and length ``L`` (the chord of the arc on the original
edge) has radius ``R = (L^2/4 + h^2) / (2 h)``; its centre is at ``(0, h - R)``, outside
the blade, and the blended edge is ``v(u) = sqrt(R^2 - u^2) - (R - h)`` for ``|u| <= L/2``.
The blend is cut in passes of at most ``depth_per_pass_mm``: pass ``k`` is the same circle
moved out so that it reaches depth ``h_k``; the cutter's centre runs on the concentric circle
of radius ``R - r_cutter`` so that its envelope is the arc.

Blend limits are engine-manual figures (not public): the mission gives them, and
:func:`check_limits` says in words why a plan is outside them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = [
    "BlendLimits",
    "BlendPlan",
    "blend_radius_mm",
    "plan_blend",
    "check_limits",
    "pass_depths_mm",
    "arc_depth_mm",
    "cutter_centre_path",
    "profile_error_mm",
]


def blend_radius_mm(length_mm: float, depth_mm: float) -> float:
    """Radius of the circular arc of chord ``length_mm`` and depth (sagitta) ``depth_mm``.

    R = (L^2/4 + h^2) / (2 h).

    Raises:
        ValueError: a non-positive length or depth.
    """
    if not (length_mm > 0.0 and depth_mm > 0.0):
        raise ValueError(f"a blend needs a positive length and depth (got L = {length_mm} mm, h = {depth_mm} mm)")
    return (length_mm * length_mm / 4.0 + depth_mm * depth_mm) / (2.0 * depth_mm)


@dataclass(frozen=True)
class BlendLimits:
    """What the engine manual allows (given in the mission).

    Attributes:
        max_depth_mm: deepest blend allowed.
        max_length_mm: longest blend allowed along the edge.
        span_min: lowest span position (0 root .. 1 tip) where blending is allowed.
        span_max: highest span position where blending is allowed.
        min_ratio: smallest length-to-depth ratio allowed.
    """

    max_depth_mm: float
    max_length_mm: float
    span_min: float = 0.0
    span_max: float = 1.0
    min_ratio: float = 4.0


@dataclass(frozen=True)
class BlendPlan:
    """A planned circular blend (see the module docstring for the frame).

    Attributes:
        depth_mm: h, the blend's depth below the original edge (defect depth + cleanup margin).
        length_mm: L, the arc's chord on the original edge.
        radius_mm: R = (L^2/4 + h^2)/(2h).
        ratio: achieved length-to-depth ratio L/h.
        span_position: where along the span (0 root .. 1 tip) the blend is centred.
        cutter_diameter_mm: the cutter the plan is for.
        passes_mm: depth reached after each pass, increasing, the last = depth_mm.
    """

    depth_mm: float
    length_mm: float
    radius_mm: float
    ratio: float
    span_position: float
    cutter_diameter_mm: float
    passes_mm: tuple[float, ...]

    def as_dict(self) -> dict[str, float | int | list[float]]:
        """The plan as plain numbers (for the blackboard and the summary)."""
        return {
            "depth_mm": self.depth_mm,
            "length_mm": self.length_mm,
            "radius_mm": self.radius_mm,
            "ratio": self.ratio,
            "span_position": self.span_position,
            "cutter_diameter_mm": self.cutter_diameter_mm,
            "n_passes": len(self.passes_mm),
            "passes_mm": list(self.passes_mm),
        }


def pass_depths_mm(depth_mm: float, depth_per_pass_mm: float) -> tuple[float, ...]:
    """Depths after each pass: equal passes of at most ``depth_per_pass_mm`` ending at ``depth_mm``."""
    if depth_per_pass_mm <= 0.0:
        raise ValueError(f"depth per pass must be positive (got {depth_per_pass_mm} mm)")
    n = max(1, math.ceil(depth_mm / depth_per_pass_mm - 1e-9))
    return tuple(depth_mm * (k + 1) / n for k in range(n))


def plan_blend(
    defect_depth_mm: float,
    defect_length_mm: float,
    span_position: float,
    *,
    ratio: float = 4.0,
    cleanup_margin_mm: float = 0.1,
    cutter_diameter_mm: float = 1.0,
    depth_per_pass_mm: float = 0.1,
) -> BlendPlan:
    """Plan the circular blend that removes a defect.

    The blend's depth is the defect's depth plus the cleanup margin; its length is
    ``ratio`` times that depth, lengthened if needed so that it covers the defect's length
    plus the margin at each end (a longer blend is gentler: the ratio only grows).

    Args:
        defect_depth_mm: measured depth of the nick or notch.
        defect_length_mm: measured length along the edge.
        span_position: where it is (0 root .. 1 tip).
        ratio: requested length-to-depth ratio (4..10 in practice).
        cleanup_margin_mm: extra depth (and length at each end) beyond the defect.
        cutter_diameter_mm: cutter diameter; the arc's radius must be at least its radius.
        depth_per_pass_mm: largest depth removed in one pass.

    Raises:
        ValueError: a non-positive defect, ratio or cutter, or an arc tighter than the cutter.
    """
    if defect_depth_mm <= 0.0:
        raise ValueError(f"nothing to blend: the defect's depth is {defect_depth_mm} mm")
    if ratio <= 0.0 or cutter_diameter_mm <= 0.0 or cleanup_margin_mm < 0.0:
        raise ValueError("ratio and cutter diameter must be positive and the cleanup margin not negative")
    h = defect_depth_mm + cleanup_margin_mm
    length = max(ratio * h, max(defect_length_mm, 0.0) + 2.0 * cleanup_margin_mm)
    r = blend_radius_mm(length, h)
    if r < 0.5 * cutter_diameter_mm:
        raise ValueError(f"the blend's radius {r:.3f} mm is tighter than the {cutter_diameter_mm:g} mm cutter can cut")
    return BlendPlan(
        depth_mm=h,
        length_mm=length,
        radius_mm=r,
        ratio=length / h,
        span_position=float(span_position),
        cutter_diameter_mm=cutter_diameter_mm,
        passes_mm=pass_depths_mm(h, depth_per_pass_mm),
    )


def check_limits(plan: BlendPlan, limits: BlendLimits, *, span_length_mm: float | None = None) -> list[str]:
    """Reasons (operator's words) why ``plan`` is outside ``limits``; empty if it is inside.

    Args:
        plan: the planned blend.
        limits: the mission's blend limits.
        span_length_mm: the blade's span, to check that the blend's ends stay inside the
            allowed zone (only its centre is checked without it).
    """
    out = []
    if plan.depth_mm > limits.max_depth_mm + 1e-9:
        out.append(
            f"blend depth {plan.depth_mm:.3f} mm (defect + cleanup) exceeds the limit of {limits.max_depth_mm:.3f} mm: "
            "the blade is beyond on-wing repair"
        )
    if plan.length_mm > limits.max_length_mm + 1e-9:
        out.append(f"blend length {plan.length_mm:.3f} mm exceeds the limit of {limits.max_length_mm:.3f} mm")
    if plan.ratio < limits.min_ratio - 1e-9:
        out.append(f"length-to-depth ratio {plan.ratio:.2f} is below the minimum of {limits.min_ratio:.2f}")
    half = 0.0 if not span_length_mm else 0.5 * plan.length_mm / span_length_mm
    lo, hi = plan.span_position - half, plan.span_position + half
    if lo < limits.span_min - 1e-9 or hi > limits.span_max + 1e-9:
        out.append(f"the blend spans {lo:.3f}..{hi:.3f} of the span, outside the allowed zone {limits.span_min:.3f}..{limits.span_max:.3f}")
    return out


def arc_depth_mm(plan: BlendPlan, u_mm: np.ndarray, depth_mm: float | None = None) -> np.ndarray:
    """Depth below the original edge of the blended edge at ``u_mm`` (0 outside the blend).

    Args:
        plan: the blend.
        u_mm: positions along the edge from the blend's centre, mm.
        depth_mm: depth of the pass (default: the full blend).
    """
    h = plan.depth_mm if depth_mm is None else depth_mm
    r = plan.radius_mm
    u = np.asarray(u_mm, dtype=float)
    inside = np.clip(r * r - u * u, 0.0, None)
    return np.clip(np.sqrt(inside) - (r - h), 0.0, None)


def cutter_centre_path(plan: BlendPlan, depth_mm: float, step_mm: float = 0.05) -> np.ndarray:
    """The cutter centre's path for one pass, (M, 2) points (u, v) mm in the edge frame.

    The centre runs on the circle of radius ``R - r_c`` concentric with the pass's arc,
    from where the cutter first touches the original edge to where it leaves it, with
    points at most ``step_mm`` apart.
    """
    r = plan.radius_mm
    rc = 0.5 * plan.cutter_diameter_mm
    rho = r - rc
    cv = depth_mm - r  # circle centre's v
    # the cutter touches material (v >= 0) while its centre's v + rc >= 0
    s = (-rc - cv) / rho if rho > 0 else 1.0
    s = min(max(s, -1.0), 1.0)
    half_angle = math.acos(s) if rho > 0 else 0.0
    if rho <= 0:
        return np.array([[0.0, depth_mm - rc]])
    n = max(2, math.ceil(2.0 * half_angle * rho / step_mm) + 1)
    th = np.linspace(-half_angle, half_angle, n)
    return np.column_stack([rho * np.sin(th), cv + rho * np.cos(th)])


def profile_error_mm(plan: BlendPlan, u_mm: np.ndarray, measured_depth_mm: np.ndarray) -> float:
    """Largest |measured - planned| depth over the blend's length, mm."""
    u = np.asarray(u_mm, dtype=float)
    m = np.asarray(measured_depth_mm, dtype=float)
    sel = np.abs(u) <= 0.5 * plan.length_mm
    if not sel.any():
        raise ValueError("no measured point lies within the blend's length")
    return float(np.max(np.abs(m[sel] - arc_depth_mm(plan, u[sel]))))
