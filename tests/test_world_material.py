"""Blade material: the cutter removes what it passes through, the leading-edge profile can be
queried after blending; the simulated pack's environment drives it."""

from __future__ import annotations

import math

import numpy as np
import pytest

from skills.world.material import BladeMaterial


def _edge_to_engine(world, blade, span_position, uv):
    E = world.edge_frame(blade, span_position, base=False)
    uv = np.atleast_2d(uv)
    return E[:3, 3] + uv[:, :1] * E[:3, 0] + uv[:, 1:2] * E[:3, 1]


def test_the_as_built_profile_is_the_notch(world):
    (d,) = world.defects_on("ipc_r1/00")  # the demo's notch
    mat = BladeMaterial(world, d.blade)
    w, dep = mat.profile()
    span = mat.span_mm
    assert math.isclose(dep.max(), d.depth_mm, abs_tol=1e-3)
    assert math.isclose(w[np.argmax(dep)], d.span_position * span, abs_tol=0.02)
    assert np.all(dep[np.abs(w - d.span_position * span) > 0.5 * d.width_mm + 0.02] == 0.0)
    assert mat.version == 0 and mat.depth_at(0.0) == 0.0


def test_a_ball_cutter_cuts_back_to_its_edge_only_where_it_passes(world):
    blade = "ipc_r1/05"
    mat = BladeMaterial(world, blade)
    sp = 0.5
    w0 = sp * mat.span_mm
    # straight along the chord into the edge, 0.3 mm deep at the cutter centre: cut to 0.8 mm
    path = _edge_to_engine(world, blade, sp, np.array([[0.0, -2.0], [0.0, 0.3]]))
    inc = mat.remove(path, 0.5)
    assert math.isclose(inc, 0.8, abs_tol=1e-6)
    assert math.isclose(float(mat.depth_at(w0)), 0.8, abs_tol=1e-6)
    # the ball's section narrows off its centre plane: at 0.3 mm along the span, sqrt(0.25-0.09)=0.4
    assert math.isclose(float(mat.depth_at(w0 + 0.3)), 0.3 + 0.4, abs_tol=2e-3)
    assert float(mat.depth_at(w0 + 0.6)) == 0.0
    v = mat.version
    # passing in front of the edge without reaching it removes nothing
    assert mat.remove(_edge_to_engine(world, blade, sp, np.array([[-2.0, -0.6], [2.0, -0.6]])), 0.5) == 0.0
    # nor does a cutter well off the blade's side (above its surface)
    E = world.edge_frame(blade, sp, base=False)
    off = E[:3, 3] + 0.2 * E[:3, 1] + 3.0 * E[:3, 2]
    assert mat.remove(off.reshape(1, 3), 0.5) == 0.0 and mat.version == v
    # the same cut in the base frame
    mat2 = BladeMaterial(world, blade)
    mat2.remove(world.to_base(path), 0.5, frame="base")
    assert np.allclose(mat2.profile()[1], mat.profile()[1])


def test_a_planned_circular_blend_leaves_the_planned_arc(world):
    from skills.models import blendplan

    (d,) = world.defects_on("ipc_r1/00")  # the demo's notch
    mat = BladeMaterial(world, d.blade)
    plan = blendplan.plan_blend(d.depth_mm, d.width_mm, d.span_position, ratio=6.0, cleanup_margin_mm=0.1, cutter_diameter_mm=1.0)
    for h in plan.passes_mm:
        mat.remove(_edge_to_engine(world, d.blade, d.span_position, blendplan.cutter_centre_path(plan, h, 0.02)), 0.5)
    u, dep = mat.edge_profile(d.span_position)
    inside = np.abs(u) < 0.5 * plan.length_mm - 0.3
    err = blendplan.profile_error_mm(plan, u[inside], dep[inside])
    assert err < 0.01
    assert math.isclose(dep.max(), plan.depth_mm, abs_tol=0.01)


def test_sim_environment_cuts_only_with_the_spindle_running(world, arm):
    from hw_sim.environment import SimEnvironment

    env = SimEnvironment(world, arm)
    (d,) = world.defects_on("ipc_r1/00")  # the demo's notch
    E = world.edge_frame(d.blade, d.span_position, base=True)
    pose = np.eye(4)
    pose[:3, :3] = E[:3, :3]

    def at(v: float) -> np.ndarray:
        p = pose.copy()
        p[:3, 3] = E[:3, 3] + v * E[:3, 1]
        return p

    before = env.profile(d.blade)[1].copy()
    env.step(at(-3.0), 0.0, 0.01)
    assert env.step(at(1.0), 0.0, 0.01) == 0.0  # spindle off: the cutter passes, nothing is cut
    assert np.array_equal(env.profile(d.blade)[1], before)
    env.step(at(-3.0), 0.0, 0.01)  # back out, spindle still off
    inc = env.step(at(1.0), 10000.0, 0.01)  # in again with the spindle running
    w, after = env.profile(d.blade)
    assert inc > 0.0 and math.isclose(after.max(), 1.0 + env.cutter_radius_mm, abs_tol=1e-3)
    # a blade without a defect gets its material on first cut
    E2 = world.edge_frame("ipc_r1/07", 0.3, base=True)
    p0, p1 = np.eye(4), np.eye(4)
    p0[:3, 3] = E2[:3, 3] - 2.0 * E2[:3, 1]
    p1[:3, 3] = E2[:3, 3] + 0.2 * E2[:3, 1]
    env.step(p0, 10000.0, 0.01)
    env.step(p1, 10000.0, 0.01)
    assert math.isclose(env.profile("ipc_r1/07")[1].max(), 0.7, abs_tol=1e-3)
    with pytest.raises(KeyError):
        env.profile("ipc_r9/00")
    with pytest.raises(ValueError):
        env.step(p1, 0.0, -1.0)


def test_sim_environment_reports_contacts(world, arm):
    from hw_sim.environment import SimEnvironment
    from skills.models.kinematics import forward_kinematics

    env = SimEnvironment(world, arm)
    res = env.clearance(forward_kinematics(arm, arm.zero_q()).backbone_mm)
    assert res.contacts and all(isinstance(c.surface, str) and 0 <= c.section < 12 for c in res.contacts)


def test_restore_blades_gives_back_the_blades_as_built_and_the_cameras_see_it(world, arm):
    """The simulator's reset between missions (bench_soak): cuts on the notched blade and on a
    blade first cut in this run are forgotten, and the next image is the image of a fresh pack."""
    from hw_sim.environment import SimEnvironment

    env = SimEnvironment(world, arm, noise_dn=0.0)
    (d,) = world.defects_on("ipc_r1/00")  # the demo's notch
    as_built = env.profile(d.blade)[1].copy()
    E = world.edge_frame(d.blade, d.span_position, base=True)
    eye = np.eye(4)
    eye[:3, :3] = E[:3, :3]
    eye[:3, 3] = E[:3, 3] - 15.0 * E[:3, 1]  # 15 mm in front of the notch, looking along the chord
    for blade, v in ((d.blade, 1.0), ("ipc_r1/07", 0.2)):
        Eb = world.edge_frame(blade, d.span_position if blade == d.blade else 0.3, base=True)
        p0, p1 = np.eye(4), np.eye(4)
        p0[:3, 3] = Eb[:3, 3] - 3.0 * Eb[:3, 1]
        p1[:3, 3] = Eb[:3, 3] + v * Eb[:3, 1]
        env.step(p0, 10000.0, 0.01)
        assert env.step(p1, 10000.0, 0.01) > 0.0
    cut_img = env.capture("left", eye, 1.0).pixels
    v_notch = env.materials[d.blade].version
    assert env.restore_blades() == len({x.blade for x in world.defects} | {"ipc_r1/07"})  # every blade with a defect, and 07
    assert env.removed_mm == 0.0 and env.materials[d.blade].version > v_notch
    assert np.array_equal(env.profile(d.blade)[1], as_built)
    assert not env.profile("ipc_r1/07")[1].any()
    img = env.capture("left", eye, 1.0).pixels
    fresh = SimEnvironment(world, arm, noise_dn=0.0).capture("left", eye, 1.0).pixels
    assert img == fresh and img != cut_img
