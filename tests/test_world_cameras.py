"""Tip cameras: the stereo pair's geometry and content, and measuring the notch from it at
several stand-offs and viewing angles (goal: 0.05 mm at 15 mm, growing at most as the square of
the distance)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from skills.pack.protocol import CameraFrame
from skills.world.cameras import Renderer, camera_poses, intrinsics
from skills.world.design import load_paper_path, path_frames
from skills.world.material import BladeMaterial
from skills.world.measure import MeasurementError, measure_defect


@pytest.fixture(scope="module")
def renderer(world, arm):
    return Renderer(world, arm.end_effector.cameras)


def _rot(ax: np.ndarray, a: float) -> np.ndarray:
    ax = ax / np.linalg.norm(ax)
    K = np.array([[0, -ax[2], ax[1]], [ax[2], 0, -ax[0]], [-ax[1], ax[0], 0]])
    return np.eye(3) + math.sin(a) * K + (1 - math.cos(a)) * K @ K


def tcp_looking_at_notch(world, standoff_mm: float, yaw_deg: float = 0.0, pitch_deg: float = 0.0) -> np.ndarray:
    """TCP pose (base frame) looking at the notch from ``standoff_mm``: the view turned from the
    engine axis by yaw (about the radial) and pitch (toward the radial), image y along the span."""
    (d,) = world.defects_on("ipc_r1/00")  # the demo's notch
    E = world.edge_frame(d.blade, d.span_position, base=False)
    e_r = E[:3, 0]
    v = _rot(e_r, math.radians(yaw_deg)) @ np.array([1.0, 0.0, 0.0])
    v = _rot(np.cross(v, e_r), math.radians(pitch_deg)) @ v
    z = e_r - (e_r @ v) * v
    z /= np.linalg.norm(z)
    T = np.eye(4)
    T[:3, 0], T[:3, 1], T[:3, 2], T[:3, 3] = v, np.cross(z, v), z, E[:3, 3] - standoff_mm * v
    return world.base_from_engine @ T


def test_camera_poses_and_intrinsics_follow_the_robot_file(arm):
    cams = arm.end_effector.cameras
    K = intrinsics(cams)
    assert (K.width, K.height) == (640, 480)
    assert math.isclose(2 * math.degrees(math.atan(0.5 * K.width / K.fx)), 70.0, rel_tol=1e-9)
    tcp = np.eye(4)
    tcp[:3, 3] = [100.0, 5.0, -2.0]
    P = camera_poses(tcp, cams)
    assert np.allclose(P["left"][:3, 2], [1, 0, 0]) and np.allclose(P["right"][:3, 2], [1, 0, 0])  # look along the TCP's +x
    assert np.allclose(P["left"][:3, 1], [0, 0, -1])  # image down = TCP -z
    assert math.isclose(np.linalg.norm(P["left"][:3, 3] - P["right"][:3, 3]), cams.baseline_mm)
    # the right camera is to the right (+x of the camera frame)
    assert (P["right"][:3, 3] - P["left"][:3, 3]) @ P["left"][:3, 0] > 0


def test_at_the_end_of_the_path_the_cameras_see_the_notched_edge_and_the_vanes(world, arm, renderer):
    path = load_paper_path(1.0)
    F = path_frames(path)[-1]
    tcp = np.eye(4)
    tcp[:3, :3] = F
    tcp[:3, 3] = path[-1] + arm.end_effector.length_mm * F[:, 0]
    sp = renderer.render_stereo(tcp)
    assert sp.left.shape == (480, 640) and sp.left.dtype == np.uint8
    names = {renderer.surface_name(int(i)) for i in np.unique(renderer.last_surfaces)}
    assert "ipc_r1/00" in names and any(n.startswith("ipc_s1/") for n in names)  # the blade and the stator behind it
    # the notched blade fills the image centre and is the brightest thing (lit from the tip)
    centre = renderer.surface_name(int(renderer.last_surfaces[240, 340]))
    assert centre == "ipc_r1/00"
    vane_px = np.array([renderer.surface_name(int(i)).startswith("ipc_s1/") for i in renderer.last_surfaces.ravel()]).reshape(480, 640)
    assert sp.right[vane_px].mean() > 15  # visible, though dimmer than the blade at 15 mm
    assert sp.right[renderer.last_surfaces == renderer.last_surfaces[240, 340]].mean() > 2 * sp.right[vane_px].mean()
    m = measure_defect(
        sp.left, sp.right, world=world, blade="ipc_r1/00", left_pose=sp.left_pose, intrinsics=sp.intrinsics, baseline_mm=sp.baseline_mm
    )
    assert m.found and abs(m.depth_mm - 0.8) < 0.05 and abs(m.length_mm - 3.0) < 0.05 and abs(m.standoff_mm - 15.0) < 1.0
    assert m.blade == "ipc_r1/00" and math.isclose(m.span_length_mm, world.row("ipc_r1").span_mm)
    E = world.edge_frame("ipc_r1/00", m.span_position, base=True)
    assert np.allclose(m.span_dir, E[:3, 0]) and np.allclose(m.chord_dir, E[:3, 1])
    assert np.linalg.norm(np.array(m.edge_point_mm) - E[:3, 3]) < 0.1  # the camera pose is exact here


def test_the_pair_is_rectified_a_point_appears_on_the_same_row(world, arm):
    tcp = tcp_looking_at_notch(world, 15.0)
    poses = camera_poses(tcp, arm.end_effector.cameras)
    K = intrinsics(arm.end_effector.cameras)
    (d,) = world.defects_on("ipc_r1/00")  # the demo's notch
    p = world.edge_frame(d.blade, 0.45, base=True)[:3, 3]  # an undamaged point on the edge
    rows, cols = [], []
    for name in ("left", "right"):
        c = np.linalg.inv(poses[name]) @ np.append(p, 1.0)
        rows.append(K.fy * c[1] / c[2] + K.cy)
        cols.append((K.fx * c[0] / c[2] + K.cx, c[2]))
    assert abs(rows[0] - rows[1]) < 1e-6
    assert math.isclose(cols[0][0] - cols[1][0], K.fx * arm.end_effector.cameras.baseline_mm / cols[0][1], rel_tol=1e-9)


@pytest.mark.parametrize(
    ("standoff_mm", "yaw_deg", "pitch_deg"),
    [
        (10.0, 0.0, 0.0),
        (15.0, 0.0, 0.0),
        (15.0, -12.0, 0.0),
        (15.0, 12.0, 10.0),
        (22.0, 12.0, 0.0),
        (22.0, -12.0, 10.0),
        (30.0, 0.0, 10.0),
        (30.0, -12.0, 0.0),
    ],
)
def test_notch_measured_within_the_stereo_error_budget(world, renderer, standoff_mm, yaw_deg, pitch_deg):
    (d,) = world.defects_on("ipc_r1/00")  # the demo's notch
    row = world.row("ipc_r1")
    sp = renderer.render_stereo(tcp_looking_at_notch(world, standoff_mm, yaw_deg, pitch_deg), seed=int(standoff_mm * 10 + yaw_deg))
    m = measure_defect(
        sp.left, sp.right, world=world, blade=d.blade, left_pose=sp.left_pose, intrinsics=sp.intrinsics, baseline_mm=sp.baseline_mm
    )
    budget = 0.05 * max(1.0, (standoff_mm / 15.0) ** 2)
    assert m.found and m.shape == "u"
    assert abs(m.depth_mm - d.depth_mm) <= budget
    assert abs(m.length_mm - d.width_mm) <= budget
    assert abs(m.span_position - d.span_position) * row.span_mm <= budget
    assert abs(m.standoff_mm - standoff_mm) < 0.5
    assert 0.0 < m.uncertainty_mm < 4 * budget


def test_an_undamaged_blade_shows_no_notch_and_a_blend_is_seen_after_cutting(world, arm, renderer):
    (d,) = world.defects_on("ipc_r1/00")  # the demo's notch
    tcp = tcp_looking_at_notch(world, 15.0)
    # an undamaged part of the edge: look 10 mm further toward the tip
    E = world.edge_frame(d.blade, d.span_position + 10.0 / world.row("ipc_r1").span_mm, base=True)
    tcp2 = tcp.copy()
    tcp2[:3, 3] += E[:3, 3] - world.edge_frame(d.blade, d.span_position, base=True)[:3, 3]
    sp = renderer.render_stereo(tcp2)
    m = measure_defect(
        sp.left, sp.right, world=world, blade=d.blade, left_pose=sp.left_pose, intrinsics=sp.intrinsics, baseline_mm=sp.baseline_mm
    )
    assert not m.found
    # blend: cut the notch out with a wider, deeper circular scallop (depth 1.0 mm, 6 mm long)
    mat = BladeMaterial(world, d.blade)
    Eb = world.edge_frame(d.blade, d.span_position, base=False)
    h, L, rc = 1.0, 6.0, 0.5
    R = (L * L / 4 + h * h) / (2 * h)
    th = np.linspace(-math.asin(0.5 * L / R), math.asin(0.5 * L / R), 400)
    uv = np.column_stack([(R - rc) * np.sin(th), h - R + (R - rc) * np.cos(th)])
    path_e = Eb[:3, 3] + uv[:, :1] * Eb[:3, 0] + uv[:, 1:2] * Eb[:3, 1]
    mat.remove(path_e, rc)
    sp2 = renderer.render_stereo(tcp, blade_state={d.blade: mat})
    m2 = measure_defect(
        sp2.left, sp2.right, world=world, blade=d.blade, left_pose=sp2.left_pose, intrinsics=sp2.intrinsics, baseline_mm=sp2.baseline_mm
    )
    assert m2.found and m2.shape == "arc"
    assert abs(m2.depth_mm - h) < 0.06 and abs(m2.length_mm - L) < 0.1  # the cameras see the blended edge
    # and the measured edge profile follows the material's
    w_true, dep_true = mat.profile()
    seen = m2.profile_depth_mm
    true_at = np.interp(m2.profile_w_mm, w_true, dep_true)
    deep = true_at > 0.3
    assert deep.sum() > 50 and np.max(np.abs(seen[deep] - true_at[deep])) < 0.06
    renderer.set_blade_state({d.blade: BladeMaterial(world, d.blade)})  # back to as-built for other tests


def test_camera_frames_are_accepted_and_a_blade_out_of_view_is_an_error(world, arm, renderer):
    from hw_sim.environment import SimEnvironment

    env = SimEnvironment(world, arm)
    env._renderer = renderer
    tcp = tcp_looking_at_notch(world, 15.0)
    fl = env.capture("left", tcp, 1.0)
    fr = env.capture("right", tcp, 1.0)
    assert isinstance(fl, CameraFrame) and fl.width == 640 and len(fl.pixels) == 640 * 480 and len(fl.pose) == 16
    m = measure_defect(fl, fr, world=world, blade="ipc_r1/00")
    assert m.found and abs(m.depth_mm - 0.8) < 0.05
    with pytest.raises(MeasurementError):
        measure_defect(fl, fr, world=world, blade="ipc_r1/18")  # the blade at the bottom of the engine
    with pytest.raises(KeyError, match="left, right"):
        env.capture("middle", tcp, 1.0)


def _bench_view(world, arm) -> tuple[np.ndarray, np.ndarray]:
    """Left camera pose and light (engine frame) at the end of the paper's insertion."""
    path = load_paper_path(1.0)
    F = path_frames(path)[-1]
    tcp = np.eye(4)
    tcp[:3, :3] = F
    tcp[:3, 3] = path[-1] + arm.end_effector.length_mm * F[:, 0]
    E = world.engine_from_base
    return E @ camera_poses(tcp, arm.end_effector.cameras)["left"], (E @ np.append(tcp[:3, 3], 1.0))[:3]


def test_runs_of_one_cut_depth_are_lofted_through_their_ends_and_image_the_same(world, arm):
    """The notched blade's 0.02 mm material stations are merged where the depth does not change:
    every station where it changes is kept, no gap exceeds 4 mm, and the depth the cameras see
    of the blade is the same surface (within 0.001 mm) as with every station lofted."""
    from skills.world.meshes import MERGE_FLAT_MM, aerofoil_mesh, flat_stations_merged

    (d,) = world.defects_on("ipc_r1/00")  # the demo's notch
    mat = BladeMaterial(world, d.blade)
    w, u0 = mat.mesh_stations()
    keep = flat_stations_merged(w, u0)
    changes = np.flatnonzero(np.diff(u0) != 0)
    assert set(changes) <= set(keep) and set(changes + 1) <= set(keep) and keep[0] == 0 and keep[-1] == len(w) - 1
    assert np.max(np.diff(w[keep])) <= MERGE_FLAT_MM + 1e-9
    row, k = world.blade(d.blade)
    merged, full = aerofoil_mesh(world, row, k, mat), aerofoil_mesh(world, row, k, mat, merge_flat=False)
    assert len(merged.faces) * 3 < len(full.faces)

    class EveryStation(Renderer):
        _merge_flat = False

    r1, r2 = Renderer(world, arm.end_effector.cameras, noise_dn=0.0), EveryStation(world, arm.end_effector.cameras, noise_dn=0.0)
    for r in (r1, r2):
        r.set_blade_state({d.blade: BladeMaterial(world, d.blade)})
    C, light = _bench_view(world, arm)
    img1, t1 = r1.render(C, light)
    blade = np.array([r1.surface_name(int(i)) == d.blade for i in r1.last_surfaces.ravel()]).reshape(t1.shape)
    img2, t2 = r2.render(C, light)
    both = blade & np.isfinite(t2) & (r2.last_surfaces == r1.last_surfaces)
    assert both.sum() > 0.95 * blade.sum() > 50_000
    assert np.max(np.abs(t1[both] - t2[both])) < 1e-3
    diff = np.abs(img1.astype(int) - img2)
    assert np.mean(diff > 0) < 0.002 and np.mean(diff[blade]) < 0.01  # a few pixels a grey level apart (rounding)


def test_the_far_field_from_every_4th_pixel_keeps_the_near_image_and_saves_rays(world, arm):
    """Casting the far field's half-resolution samples only at every 4th pixel leaves the image
    of the near blade as it was with every half-resolution sample cast, and the far field
    within a grey level on average."""
    cams = arm.end_effector.cameras
    r4, r2 = Renderer(world, cams, noise_dn=0.0), Renderer(world, cams, noise_dn=0.0, quarter_far=False)
    tcp = tcp_looking_at_notch(world, 22.0, 12.0, 0.0)
    E = world.engine_from_base
    for C, light in (_bench_view(world, arm), (E @ camera_poses(tcp, cams)["left"], (E @ np.append(tcp[:3, 3], 1.0))[:3])):
        a, ta = r4.render(C, light)
        n4 = r4.last_stats["coarse_rays"]
        b, tb = r2.render(C, light)
        assert n4 < 0.8 * r2.last_stats["coarse_rays"] and r2.last_stats["coarse_rays"] == 320 * 240
        assert r4.last_stats["edge_pixels"] == r2.last_stats["edge_pixels"]  # the same edges anti-aliased
        near = _min_around(np.where(np.isfinite(tb), tb, 1e6), 9) < r2.detail_mm - 5.0  # 4 px from the far field
        assert near.sum() > 20_000 and np.array_equal(a[near], b[near])
        assert np.mean(np.abs(a.astype(int) - b)) < 1.0


def _min_around(a: np.ndarray, k: int) -> np.ndarray:
    """Minimum over a k x k neighbourhood."""
    import cv2

    return cv2.erode(a.astype(np.float32), np.ones((k, k), np.uint8))


def test_rays_are_rotated_as_the_matrix_product_does():
    from skills.world.cameras import _rotate

    rng = np.random.default_rng(4)
    d = rng.normal(size=(5000, 3)).astype(np.float32)
    R = _rot(rng.normal(size=3), 0.7).T.astype(np.float32)
    assert np.allclose(_rotate(d, R), d @ R, rtol=0, atol=2e-6)


def test_re_meshing_a_cut_blade_leaves_no_garbage_for_the_full_collection(world, arm):
    """The cameras re-mesh a blade after every cut. What they drop must be freed when dropped:
    a ``trimesh.Trimesh`` is a nest of reference cycles, freed only by Python's full collection,
    which the pack, serving mission after mission, reaches every few demos (its memory grew
    ~5 MB a demo in a soak until it came). Here nothing the re-meshing drops is cyclic garbage,
    and the triangles are the mesh's."""
    import gc

    from skills.world.meshes import aerofoil_mesh, aerofoil_triangles

    (d,) = world.defects_on("ipc_r1/00")  # the demo's notch
    row, k = world.blade(d.blade)
    r = Renderer(world, arm.end_effector.cameras, noise_dn=0.0)
    mat = BladeMaterial(world, d.blade)
    C, light = _bench_view(world, arm)
    r.set_blade_state({d.blade: mat})
    r.render(C, light)
    gc.collect()
    flags = gc.get_debug()
    gc.set_debug(gc.DEBUG_SAVEALL)  # what a collection finds unreachable is kept in gc.garbage
    try:
        w, dep = mat.profile()
        for extra in (0.2, 0.4):  # two cuts (a new version each), two re-meshes, two frames
            mat.set_profile(w, dep + extra * (np.abs(w - w.mean()) < 3.0))
            r.set_blade_state({d.blade: mat})
            r.render(C, light)
        gc.collect()
        kinds = {type(o).__module__.split(".")[0] for o in gc.garbage}
        held = sum(o.nbytes for o in gc.garbage if isinstance(o, np.ndarray))
        assert "trimesh" not in kinds and held < 100_000, (kinds, held)
    finally:
        gc.set_debug(flags)
        gc.garbage.clear()
    assert np.array_equal(aerofoil_triangles(world, row, k, mat), aerofoil_mesh(world, row, k, mat).triangles)
