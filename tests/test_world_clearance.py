"""Clearance of the arm's tapered body to the mock-up: the paper's insertion clears everything,
distances are right, contacts name the section and the surface."""

from __future__ import annotations

import math

import numpy as np
import pytest

from skills.models.kinematics import forward_kinematics
from skills.world.clearance import Clearance, body_radii
from skills.world.design import follow_the_leader_body, load_paper_path, path_frames, place_exit


@pytest.fixture(scope="module")
def clearance(world, arm):
    return Clearance(world, arm)


@pytest.fixture(scope="module")
def path():
    return load_paper_path(1.0)


def test_guide_exit_places_the_tcp_15mm_in_front_of_the_notch(world, arm, path):
    F = path_frames(path)[-1]
    tcp_b = path[-1] + arm.end_effector.length_mm * F[:, 0]
    tcp_e = world.to_engine(tcp_b.reshape(1, 3))[0]
    (d,) = world.defects_on("ipc_r1/00")  # the demo's notch
    notch = world.edge_frame(d.blade, d.span_position, base=False)[:3, 3]
    assert math.isclose(np.linalg.norm(notch - tcp_e), 15.0, abs_tol=0.5)
    # looking at it: the heading points at the notch within 2 degrees
    head_e = world.engine_from_base[:3, :3] @ F[:, 0]
    cosang = head_e @ (notch - tcp_e) / np.linalg.norm(notch - tcp_e)
    assert cosang > math.cos(math.radians(2.0))
    # the shipped exit is what place_exit gives for the path (within the file's rounding)
    T = place_exit(world, path, d.blade, d.span_position, 15.0, arm.end_effector.length_mm)
    assert np.allclose(T[:3, 3], world.engine_from_base[:3, 3], atol=1.0)
    assert np.allclose(T[:3, :3], world.engine_from_base[:3, :3], atol=2e-3)


def test_the_insertion_along_the_paper_path_clears_every_vane_and_wall(world, arm, clearance, path):
    """Follow-the-leader: at every feed the arm's centreline is the path behind the tip, with the
    tapered radii (base 20, middle 11/10, tip 6.5 mm) and the end-effector."""
    radii = np.asarray(arm.section_outer_radii_mm)
    assert radii[0] == 20.0 and radii[3] == 11.0 and radii[6] == 10.0 and radii[-1] == 6.5
    feed_end = float(np.sum(np.linalg.norm(np.diff(path, axis=0), axis=1)))
    worst = np.inf
    worst_vane = np.inf
    for feed in np.append(np.arange(0.0, feed_end, 5.0), feed_end):
        pts, rad, sec = follow_the_leader_body(path, feed, arm.total_length_mm, arm.section_starts_mm, radii, arm.end_effector.length_mm)
        res = clearance.check(pts, rad, sec)
        assert not res.contacts, (feed, res.contacts)
        worst = min(worst, res.min_mm)
        for s, name in zip(res.min_distance_mm, res.nearest_surface):
            if name.startswith("igv/"):
                worst_vane = min(worst_vane, s)
    assert worst > 5.0
    # the tip goes through an IGV passage: it passes close to vanes, but clear of them
    assert 5.0 < worst_vane < 25.0


def test_centreline_distance_to_the_walls_is_exact(world, arm, clearance):
    x = 650.0
    r_in, r_out = float(world.annulus.inner_at(x)), float(world.annulus.outer_at(x))
    phi = math.radians(200.0)  # between aerofoils? no rows at this x
    pts_e = np.array([[x, -r * math.sin(phi), r * math.cos(phi)] for r in (r_in + 7.0, r_out - 3.0)])
    d, code = clearance.distances(world.to_base(pts_e))
    slope_in = (world.annulus.inner_at(700.0) - world.annulus.inner_at(300.0)) / 400.0
    slope_out = (world.annulus.outer_at(700.0) - world.annulus.outer_at(300.0)) / 400.0
    assert math.isclose(d[0], 7.0 / math.hypot(1.0, slope_in), rel_tol=1e-6) and code[0] == -1
    assert math.isclose(d[1], 3.0 / math.hypot(1.0, slope_out), rel_tol=1e-6) and code[1] == -2
    assert clearance.surface_name(-1) == "annulus/inner"
    # outside the casing: negative
    d2, _ = clearance.distances(world.to_base(np.array([[x, 0.0, r_out + 2.0]])))
    assert d2[0] < 0


def test_distance_to_an_aerofoil_matches_the_exact_outline(world, arm, clearance):
    exact = Clearance(world, arm, exact=True)
    row = world.row("ipc_s1")
    rng = np.random.default_rng(3)
    k = 7
    r = 0.5 * (row.hub_radius_mm + row.tip_radius_mm)
    a = rng.uniform(-5.0, 40.0, 200)
    t = rng.uniform(-20.0, 25.0, 200)
    phi = row.angle_of(k) + t / r
    pe = np.column_stack([row.axial_position_mm + a, -r * np.sin(phi), r * np.cos(phi)])
    d1, c1 = clearance.distances(world.to_base(pe))
    d2, c2 = exact.distances(world.to_base(pe))
    near = np.abs(d2) < 5.0
    far = (np.abs(d2) >= 5.0) & (np.abs(d2) < 20.0)
    assert near.sum() > 20 and far.sum() > 20
    assert np.max(np.abs(d1[near] - d2[near])) < 0.05  # exact nodes near the surface
    assert np.max(np.abs(d1[far] - d2[far])) < 0.25  # raster farther out
    # a point on the vane's pressure side, 2 mm off its surface at mid-chord
    foil = row.aerofoil
    u = 0.5 * foil.chord_mm
    n = float(foil.camber_n(np.array([u]))[0] + foil.half_thickness(np.array([u]))[0]) + 2.0
    p = world.blade_local_to_engine(row.blade_name(k), np.array([[u, n, 0.5 * row.span_mm]]))
    d, c = exact.distances(world.to_base(p))
    assert math.isclose(d[0], 2.0, abs_tol=0.05) and exact.surface_name(int(c[0])) == "ipc_s1/07"


def test_contact_reports_the_section_and_the_surface(world, arm, clearance):
    """The straight arm pushed out of the guide far enough hits something; a backbone pushed
    into the tip of IGV 10 reports the tip section against igv/10."""
    fk = forward_kinematics(arm, arm.zero_q())
    idx, rad = body_radii(arm)
    res = clearance.check(fk.backbone_mm, rad, idx)
    assert res.min_distance_mm.shape == (12,)
    assert res.in_contact  # 1270 mm straight from the exit heading inward leaves the duct
    assert all(0 <= c.section < 12 and c.distance_mm <= 0 for c in res.contacts)
    assert {c.surface for c in res.contacts} <= {"annulus/inner", "annulus/outer"} | {
        f"{r.name}/{k:02d}" for r in world.rows for k in range(r.count)
    }
    # place the tip disk 3 mm from the leading edge of igv/10 at mid-span: 6.5 mm tip -> contact
    row = world.row("igv")
    le = world.blade_local_to_engine("igv/10", np.array([[-3.0, 0.0, 0.5 * row.span_mm]]))[0]
    back = le - np.outer(np.linspace(40.0, 0.0, 21), [1.0, 0.0, 0.0])
    pts_b = world.to_base(back)
    res2 = clearance.check(pts_b, np.full(21, 6.5), np.full(21, 11))
    assert res2.contacts and res2.contacts[0].section == 11 and res2.contacts[0].surface == "igv/10"
    assert math.isclose(res2.min_distance_mm[11], 3.0 - 6.5, abs_tol=0.1)
    assert np.isinf(res2.min_distance_mm[0])


def test_points_inside_the_guide_are_not_checked(world, arm, clearance):
    pts = np.column_stack([np.linspace(-300.0, -1.0, 50), np.zeros(50), np.zeros(50)])
    res = clearance.check(pts, np.full(50, 20.0), np.zeros(50, dtype=int))
    assert not res.contacts and np.isinf(res.min_mm) and np.all(np.isnan(res.point_distance_mm))


def test_a_bad_backbone_is_refused(clearance):
    with pytest.raises(ValueError, match="shape"):
        clearance.check(np.zeros((5, 2)))
    bad = np.zeros((5, 3))
    bad[2, 1] = np.nan
    with pytest.raises(ValueError, match="non-finite"):
        clearance.check(bad)


def test_the_check_gives_what_the_pre_change_check_gave_bit_for_bit(world, arm, path):
    """The faster check (issue 6) keeps every figure of the one it replaced (kept as the bench's
    baseline, bench/clearance_baseline.py): distances, nearest surfaces and contacts, along the
    insertion, off it, and pushed into the walls and a vane, with and without a contact margin."""
    import importlib.util
    from pathlib import Path

    spec = importlib.util.spec_from_file_location(
        "clearance_baseline", Path(__file__).resolve().parents[1] / "bench" / "clearance_baseline.py"
    )
    assert spec is not None and spec.loader is not None
    baseline = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(baseline)
    BaselineClearance = baseline.BaselineClearance

    rng = np.random.default_rng(7)
    feed_end = float(np.sum(np.linalg.norm(np.diff(path, axis=0), axis=1)))
    cases = []
    for feed in np.linspace(0.0, feed_end, 12):
        pts, rad, sec = follow_the_leader_body(
            path, feed, arm.total_length_mm, arm.section_starts_mm, arm.section_outer_radii_mm, arm.end_effector.length_mm, step_mm=2.64
        )
        cases += [(pts, rad, sec), (pts + rng.normal(0.0, 4.0, pts.shape), rad, sec), (pts, None, None)]
    fk = forward_kinematics(arm, arm.zero_q())
    cases.append((fk.backbone_mm, None, None))
    row = world.row("igv")
    le = world.blade_local_to_engine("igv/10", np.array([[-3.0, 0.0, 0.5 * row.span_mm]]))[0]
    cases.append((world.to_base(le - np.outer(np.linspace(40.0, 0.0, 21), [1.0, 0.0, 0.0])), np.full(21, 6.5), np.full(21, 11)))
    cases.append((np.vstack([np.column_stack([np.linspace(-30.0, -1.0, 5), np.zeros(5), np.zeros(5)]), fk.backbone_mm[:40]]), None, None))
    n_contacts = 0
    for margin in (0.0, 12.0):
        new, old = Clearance(world, arm, contact_margin_mm=margin), BaselineClearance(world, arm, contact_margin_mm=margin)
        for pts, rad, sec in cases:
            a, b = new.check(pts, rad, sec), old.check(pts, rad, sec)
            assert np.array_equal(a.min_distance_mm, b.min_distance_mm) and a.nearest_surface == b.nearest_surface
            assert np.array_equal(a.point_distance_mm, b.point_distance_mm, equal_nan=True)
            assert [tuple(vars(c).values()) for c in a.contacts] == [tuple(vars(c).values()) for c in b.contacts]
            n_contacts += len(a.contacts)
    assert n_contacts > 10
