"""Blend planning maths: radius formula, plan sizing, limits, passes, cutter path, profile error."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from skills.models import blendplan as bp


def test_radius_formula_matches_known_values() -> None:
    # semicircle: L = 2h -> R = h
    assert bp.blend_radius_mm(2.0, 1.0) == pytest.approx(1.0)
    # L = 4h (ratio 4): R = (4h^2 + h^2)/(2h) = 2.5 h
    assert bp.blend_radius_mm(2.0, 0.5) == pytest.approx(1.25)
    with pytest.raises(ValueError, match="positive"):
        bp.blend_radius_mm(1.0, 0.0)


@given(st.floats(0.05, 5.0), st.floats(4.0, 10.0))
def test_arc_passes_through_its_chord_ends_and_depth(h: float, ratio: float) -> None:
    p = bp.plan_blend(h, 0.0, 0.5, ratio=ratio, cleanup_margin_mm=0.0, cutter_diameter_mm=0.01)
    d = bp.arc_depth_mm(p, np.array([0.0, 0.5 * p.length_mm, -0.5 * p.length_mm]))
    assert d[0] == pytest.approx(h)
    assert d[1] == pytest.approx(0.0, abs=1e-6 * p.length_mm)
    assert p.ratio == pytest.approx(ratio)


def test_plan_adds_margin_and_covers_long_defects() -> None:
    p = bp.plan_blend(0.4, 1.0, 0.6, ratio=4, cleanup_margin_mm=0.1, cutter_diameter_mm=1.0, depth_per_pass_mm=0.25)
    assert p.depth_mm == pytest.approx(0.5)
    assert p.length_mm == pytest.approx(2.0)  # 4 x 0.5 > 1.0 + 0.2
    assert p.radius_mm == pytest.approx((4.0 / 4 + 0.25) / 1.0)
    assert p.passes_mm == pytest.approx((0.25, 0.5))
    long = bp.plan_blend(0.4, 5.0, 0.6, ratio=4, cleanup_margin_mm=0.1)
    assert long.length_mm == pytest.approx(5.2)
    assert long.ratio > 4


def test_plan_refuses_a_cutter_too_big_for_the_arc() -> None:
    with pytest.raises(ValueError, match="tighter than"):
        bp.plan_blend(0.5, 0.0, 0.5, ratio=4, cleanup_margin_mm=0.0, cutter_diameter_mm=3.0)


def test_limits_give_reasons() -> None:
    p = bp.plan_blend(1.0, 0.0, 0.9, ratio=4, cleanup_margin_mm=0.1)
    lim = bp.BlendLimits(max_depth_mm=0.8, max_length_mm=3.0, span_min=0.1, span_max=0.85)
    why = bp.check_limits(p, lim, span_length_mm=130.0)
    assert any("depth 1.100 mm" in w and "beyond on-wing repair" in w for w in why)
    assert any("length 4.400 mm" in w for w in why)
    assert any("allowed zone" in w for w in why)
    ok = bp.check_limits(bp.plan_blend(0.3, 0.0, 0.5), bp.BlendLimits(1.0, 5.0))
    assert ok == []


def test_passes_are_even_and_bounded() -> None:
    d = bp.pass_depths_mm(0.5, 0.12)
    assert len(d) == 5 and d[-1] == pytest.approx(0.5)
    assert all(b - a <= 0.12 + 1e-12 for a, b in zip((0.0, *d[:-1]), d, strict=True))


def test_cutter_envelope_is_the_arc() -> None:
    p = bp.plan_blend(0.5, 0.0, 0.5, ratio=5, cleanup_margin_mm=0.0, cutter_diameter_mm=1.0)
    path = bp.cutter_centre_path(p, p.depth_mm, step_mm=0.01)
    rc = 0.5 * p.cutter_diameter_mm
    # sample the edge: the cut depth at u is the max over cutter positions of the disc's reach
    u = np.linspace(-0.4 * p.length_mm, 0.4 * p.length_mm, 41)
    du = u[:, None] - path[None, :, 0]
    reach = np.where(np.abs(du) <= rc, path[None, :, 1] + np.sqrt(np.clip(rc * rc - du * du, 0, None)), -np.inf).max(axis=1)
    assert np.max(np.abs(reach - bp.arc_depth_mm(p, u))) < 2e-3
    # the path starts and ends where the cutter just touches the original edge
    assert path[0, 1] + rc == pytest.approx(0.0, abs=1e-9)
    assert np.max(np.hypot(*np.diff(path, axis=0).T)) <= 0.01 + 1e-12


def test_profile_error() -> None:
    p = bp.plan_blend(0.5, 0.0, 0.5, ratio=4, cleanup_margin_mm=0.0)
    u = np.linspace(-1.0, 1.0, 21)
    assert bp.profile_error_mm(p, u, bp.arc_depth_mm(p, u)) == pytest.approx(0.0)
    assert bp.profile_error_mm(p, u, bp.arc_depth_mm(p, u) + 0.03) == pytest.approx(0.03)
    with pytest.raises(ValueError, match="within the blend"):
        bp.profile_error_mm(p, np.array([50.0]), np.array([0.0]))
    assert math.isfinite(p.radius_mm)
