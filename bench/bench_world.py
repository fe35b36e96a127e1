"""Benchmarks of the engine mock-up: clearance check, tip-camera render, notch measurement.

Run: ``python bench/bench_world.py [--hog] [--no-table]`` (about a minute; ``--hog`` measures
the check and the frame again with one core taken by a busy loop). Prints medians, and ratios
measured in the same run: the clearance check against a python-fcl baseline (capsules vs the
world's BVH meshes) and against the check before issue 6's CPU work
(``bench/clearance_baseline.py``), the frame against the renderer before it
(``bench/render_baseline.py``). Wall times depend on what else the machine runs; CPU times
(``time.process_time``: every thread of the process) much less.
"""

from __future__ import annotations

import argparse
import math
import statistics
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from skills.models.arm import Arm  # noqa: E402
from skills.world import load_world  # noqa: E402
from skills.world.cameras import Renderer  # noqa: E402
from skills.world.clearance import Clearance  # noqa: E402
from skills.world.design import follow_the_leader_body, load_paper_path, path_frames  # noqa: E402
from skills.world.measure import measure_defect  # noqa: E402
from skills.world.meshes import world_meshes  # noqa: E402


def _median_s(f, n: int) -> float:
    ts = []
    for _ in range(n):
        t = time.perf_counter()
        f()
        ts.append(time.perf_counter() - t)
    return statistics.median(ts)


def _fcl_baseline(world, pts: np.ndarray, rad: np.ndarray, sec: np.ndarray, n_sections: int):
    """Per-section minimum distance with python-fcl: one capsule per backbone segment against a
    broad-phase manager of the world's meshes (BVH)."""
    import fcl

    meshes = world_meshes(world)
    objs = []
    for m in meshes.values():
        bvh = fcl.BVHModel()
        bvh.beginModel(len(m.vertices), len(m.faces))
        bvh.addSubModel(np.asarray(m.vertices), np.asarray(m.faces))
        bvh.endModel()
        objs.append(fcl.CollisionObject(bvh, fcl.Transform()))
    mgr = fcl.DynamicAABBTreeCollisionManager()
    mgr.registerObjects(objs)
    mgr.setup()
    P = world.to_engine(pts)
    caps = []
    for i in range(len(P) - 1):
        a, b = P[i], P[i + 1]
        L = float(np.linalg.norm(b - a))
        if L < 1e-9:
            continue
        z = (b - a) / L
        x = np.cross(z, [1.0, 0.0, 0.0] if abs(z[0]) < 0.9 else [0.0, 1.0, 0.0])
        x /= np.linalg.norm(x)
        R = np.column_stack([x, np.cross(z, x), z])
        caps.append((int(sec[i + 1]), fcl.CollisionObject(fcl.Capsule(float(rad[i + 1]), L), fcl.Transform(R, 0.5 * (a + b)))))

    def run() -> np.ndarray:
        mins = np.full(n_sections, np.inf)
        for s, co in caps:
            data = fcl.DistanceData()
            mgr.distance(co, data, fcl.defaultDistanceCallback)
            mins[s] = min(mins[s], data.result.min_distance)
        return mins

    return run, len(caps)


def _frame_costs(renderers: dict, C: np.ndarray, light: np.ndarray, n: int = 12) -> dict[str, tuple[float, float, float]]:
    """Median wall, CPU over all threads (``process_time``) and the calling thread's CPU of a
    frame, per renderer, in blocks (A, B, A, B...) a second apart: the pre-change renderer's
    BLAS threads spin on after it, which must not be billed to the next one."""
    out: dict[str, list[tuple[float, float, float]]] = {k: [] for k in renderers}
    for _ in range(2):
        for k, rr in renderers.items():
            time.sleep(1.0)
            for _ in range(n // 2):
                w, c, m = time.perf_counter(), time.process_time(), time.thread_time()
                rr.render(C, light)
                out[k].append((time.perf_counter() - w, time.process_time() - c, time.thread_time() - m))
    return {k: tuple(float(np.median([v[i] for v in vals])) for i in range(3)) for k, vals in out.items()}  # type: ignore[misc]


def _check_costs(checks: dict, pts: np.ndarray, rad: np.ndarray, sec: np.ndarray, n: int = 100) -> dict[str, tuple[float, float]]:
    """Median wall and CPU of ``check`` per implementation, in interleaved blocks of ``n``."""
    out: dict[str, list[tuple[float, float]]] = {k: [] for k in checks}
    for _ in range(5):
        for k, c in checks.items():
            w, c0 = time.perf_counter(), time.process_time()
            for _ in range(n):
                c.check(pts, rad, sec)
            out[k].append(((time.perf_counter() - w) / n, (time.process_time() - c0) / n))
    return {k: (float(np.median([v[0] for v in vals])), float(np.median([v[1] for v in vals]))) for k, vals in out.items()}


def _speed(cl, cl0, pts, rad, sec, r, r0, C, light, label: str) -> None:
    """The clearance check and the frame, this implementation and the pre-change one, same run."""
    chk = _check_costs({"this": cl, "before": cl0}, pts, rad, sec)
    (tw, tc), (bw, bc) = chk["this"], chk["before"]
    print(f"{label}:")
    print(
        f"  Clearance.check median {tw * 1e3:.3f} ms wall, {tc * 1e3:.3f} ms CPU; before (same run) {bw * 1e3:.3f} ms wall, "
        f"{bc * 1e3:.3f} ms CPU: ratio {bc / tc:.2f}x CPU"
    )
    frames = _frame_costs({"this": r, "before": r0}, C, light)
    (w1, c1, m1), (w0, c0_, m0) = frames["this"], frames["before"]
    print(
        f"  640x480 frame median {w1 * 1e3:.1f} ms wall, {c1 * 1e3:.1f} ms CPU over all threads ({m1 * 1e3:.1f} ms of it the calling "
        f"thread's); before (same run) {w0 * 1e3:.1f} ms wall, {c0_ * 1e3:.1f} ms CPU ({m0 * 1e3:.1f} ms): ratio {c0_ / c1:.1f}x CPU, "
        f"{w0 / w1:.1f}x wall"
    )


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--hog", action="store_true", help="measure the check and the frame again with one core taken by a busy loop")
    ap.add_argument("--no-table", action="store_true", help="skip the measurement table")
    args = ap.parse_args()
    from clearance_baseline import BaselineClearance
    from render_baseline import BaselineRenderer

    from skills.world.cameras import camera_poses

    arm = Arm.default()
    world = load_world()
    path = load_paper_path(1.0)
    t0 = time.perf_counter()
    cl = Clearance(world, arm)
    t_build = time.perf_counter() - t0
    cl0 = BaselineClearance(world, arm)
    feed = float(np.sum(np.linalg.norm(np.diff(path, axis=0), axis=1)))
    # the arm at the end of the insertion, sampled like the FK backbone
    pts, rad, sec = follow_the_leader_body(
        path, feed, arm.total_length_mm, arm.section_starts_mm, arm.section_outer_radii_mm, arm.end_effector.length_mm, step_mm=2.64
    )
    n = len(pts)
    res = cl.check(pts, rad, sec)
    print(f"clearance: {n}-point arm, world fields built in {t_build * 1e3:.0f} ms")
    print(f"  min clearance {res.min_mm:.2f} mm to {res.nearest_surface[int(np.argmin(res.min_distance_mm))]}")
    t_check = _median_s(lambda: cl.check(pts, rad, sec), 300)
    try:
        run, ncap = _fcl_baseline(world, pts, rad, sec, arm.n_sections)
        t_fcl = _median_s(run, 3)
        print(
            f"  python-fcl baseline ({ncap} capsules vs BVH meshes, broad phase) median {t_fcl * 1e3:.1f} ms, "
            f"Clearance.check {t_check * 1e3:.3f} ms (wall): ratio {t_fcl / t_check:.0f}x"
        )
    except Exception as exc:  # pragma: no cover - only if fcl is missing
        print(f"  python-fcl baseline not run: {exc}")

    # render: this renderer against the pre-change one (bench/render_baseline.py) in the same run
    r = Renderer(world, arm.end_effector.cameras)
    r0 = BaselineRenderer(world, arm.end_effector.cameras)
    F = path_frames(path)[-1]
    tcp = np.eye(4)
    tcp[:3, :3] = F
    tcp[:3, 3] = path[-1] + arm.end_effector.length_mm * F[:, 0]
    r.render_stereo(tcp)
    r0.render_stereo(tcp)
    E = world.engine_from_base
    C = E @ camera_poses(tcp, arm.end_effector.cameras)["left"]
    light = (E @ np.append(tcp[:3, 3], 1.0))[:3]
    a, b = r.render(C, light, seed=3)[0], r0.render(C, light, seed=3)[0]
    print(f"render: 640x480 frame at the end of the insertion ({r.last_stats}; before: {r0.last_stats})")
    print(
        f"  images: {np.mean(a != b) * 100:.2f} % of pixels differ from before's, by at most {np.max(np.abs(a.astype(int) - b))} grey levels"
    )
    _speed(cl, cl0, pts, rad, sec, r, r0, C, light, "speed, as the machine is")
    if args.hog:
        hog = subprocess.Popen([sys.executable, "-c", "while True: pass"])
        try:
            time.sleep(0.5)
            _speed(cl, cl0, pts, rad, sec, r, r0, C, light, "speed with one core taken by a busy loop")
        finally:
            hog.kill()
            hog.wait(timeout=10)

    # the anti-aliasing's cost: 16 rays per edge pixel against the earlier 8 (interleaved, same run)
    import skills.world.cameras as cameras_mod

    s16 = cameras_mod._EDGE_SAMPLES
    s8 = np.column_stack([(np.arange(8) + 0.5) / 8, ((3 * np.arange(8)) % 8 + 0.5) / 8])
    cpu_aa: dict[int, list[float]] = {8: [], 16: []}
    for _ in range(12):
        for n_aa, pattern in ((8, s8), (16, s16)):
            cameras_mod._EDGE_SAMPLES = pattern
            c0 = time.process_time()
            r.render(C, light)
            cpu_aa[n_aa].append(time.process_time() - c0)
    cameras_mod._EDGE_SAMPLES = s16
    m8, m16 = statistics.median(cpu_aa[8]), statistics.median(cpu_aa[16])
    print(f"  anti-aliasing: 16 rays per edge pixel {m16 * 1e3:.1f} ms CPU, 8 rays {m8 * 1e3:.1f} ms: ratio {m16 / m8:.2f}")

    if args.no_table:
        return 0
    # measurement error vs stand-off
    from skills.behaviours.blend import edge_frame
    from skills.behaviours.inspect import defect_record

    (d,) = world.defects_on("ipc_r1/00")  # the demo's notch
    span = world.row(d.blade.split("/")[0]).span_mm
    Eb = world.edge_frame(d.blade, d.span_position, base=False)
    print(f"measurement of the notch (true depth {d.depth_mm:.3f} mm, length {d.width_mm:.3f} mm):")
    print("  signed errors, measured - true; 'edge' = where the measured edge line (less its silhouette offset) puts the")
    print("  leading edge along the chord (+ into the chord); 'replay' = the same with the old section-plane silhouette model")
    print("  stand-off  yaw   depth err  length err  span err   edge   | replay: depth err  edge  | uncertainty  budget   (mm)")
    t_meas = []
    for so in (10.0, 15.0, 20.0, 25.0, 30.0, 40.0):
        for yaw in (0.0, 12.0):
            a = math.radians(yaw)
            e_r = Eb[:3, 0]
            v = math.cos(a) * np.array([1.0, 0.0, 0.0]) + math.sin(a) * np.cross(e_r, [1.0, 0.0, 0.0])
            z = e_r - (e_r @ v) * v
            z /= np.linalg.norm(z)
            T = np.eye(4)
            T[:3, 0], T[:3, 1], T[:3, 2], T[:3, 3] = v, np.cross(z, v), z, Eb[:3, 3] - so * v
            sp = r.render_stereo(world.base_from_engine @ T, seed=int(so))
            res = {}
            for ref in (True, False):
                t = time.perf_counter()
                m = measure_defect(
                    sp.left,
                    sp.right,
                    world=world,
                    blade=d.blade,
                    left_pose=sp.left_pose,
                    intrinsics=sp.intrinsics,
                    baseline_mm=sp.baseline_mm,
                    reference=ref,
                )
                if ref:
                    t_meas.append(time.perf_counter() - t)
                fr = edge_frame(defect_record(m), world, arm)
                true_edge = world.to_base(world.blade_local_to_engine(d.blade, np.array([[0.0, 0.0, m.span_position * span]])))
                res[ref] = (m, -float(fr.to_edge(true_edge)[0, 1]))
            (m, edge), (m0, edge0) = res[True], res[False]
            budget = 0.05 * max(1.0, (so / 15.0) ** 2)
            print(
                f"  {so:7.1f}  {yaw:5.1f}   {m.depth_mm - d.depth_mm:+9.3f}  {m.length_mm - d.width_mm:+10.3f}"
                f"  {(m.span_position - d.span_position) * span:+8.3f}  {edge:+6.3f}   |  {m0.depth_mm - d.depth_mm:+9.3f}     {edge0:+6.3f}"
                f"  |  {m.uncertainty_mm:9.3f}  {budget:6.3f}"
            )
    # cost at one pose (an inspection measures from where the arm stands: the reference scene is built once)
    T = np.eye(4)
    T[:3, 0], T[:3, 1], T[:3, 2], T[:3, 3] = [1.0, 0.0, 0.0], np.cross(Eb[:3, 0], [1.0, 0.0, 0.0]), Eb[:3, 0], Eb[:3, 3] - [15.0, 0.0, 0.0]
    sp = r.render_stereo(world.base_from_engine @ T, seed=1)
    cost = {}
    for ref in (True, False):

        def once(ref: bool = ref) -> None:
            measure_defect(
                sp.left,
                sp.right,
                world=world,
                blade=d.blade,
                left_pose=sp.left_pose,
                intrinsics=sp.intrinsics,
                baseline_mm=sp.baseline_mm,
                reference=ref,
            )

        once()
        c0 = time.process_time()
        wall = _median_s(once, 7)
        cost[ref] = (wall, (time.process_time() - c0) / 7)
    print(
        f"  measure_defect at 15 mm, one pose: median {cost[True][0] * 1e3:.0f} ms wall, {cost[True][1] * 1e3:.0f} ms CPU "
        f"(the nominal blade imaged for the silhouette: two more frames); section-plane replay {cost[False][0] * 1e3:.0f} ms wall, "
        f"{cost[False][1] * 1e3:.0f} ms CPU: ratio {cost[True][0] / cost[False][0]:.1f} (wall)"
    )
    print(f"  (in the table above, a new pose each time: median {statistics.median(t_meas) * 1e3:.0f} ms with the reference scene rebuilt)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
