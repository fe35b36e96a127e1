"""The measurement of every defect kind and size the world holds: error against the world's truth,
and what a frame and a measurement cost.

Run: ``python bench/bench_defects.py [--quick] [--standoff-mm 15]`` (``--quick``: a third of
the sweep). For each kind (notch U and V, erosion, dent), depth, length and span, one defect is
put on its own blade of IPC stage 1 (36 to a world file, written to a temporary folder), the
stereo pair is rendered ``--standoff-mm`` in front of it looking downstream (as the planned
stand-off sees it) and ``measure_defect`` measures it. Prints each case's signed errors
(measured - true: depth, length, span position in mm) and the kind it reported, then the
worst errors by kind and size, then the median cost of a stereo pair (two 640x480 frames) and
of a measurement, wall and CPU (``time.process_time``: every thread of the process).
"""

from __future__ import annotations

import argparse
import itertools
import re
import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from skills.models.arm import Arm  # noqa: E402
from skills.world import load_world  # noqa: E402
from skills.world.cameras import Renderer  # noqa: E402
from skills.world.measure import Defect, measure_defect  # noqa: E402
from tests.support.defects import view_pose_base  # noqa: E402

REPO = Path(__file__).resolve().parents[1]


def _cases(quick: bool) -> list[tuple[str, str, float, float, float]]:
    """(kind, shape, depth mm, length mm, span position) of the sweep."""
    spans = (0.15, 0.5, 0.85) if not quick else (0.3,)
    out = []
    for shape, d, w, s in itertools.product(("u", "v"), (0.2, 0.5, 1.0, 1.5), (1.0, 2.5, 5.0), spans):
        out.append(("notch", shape, d, w, s))
    for d, w, s in itertools.product((0.1, 0.2, 0.35, 0.5), (4.0, 8.0), spans):
        out.append(("erosion", "", d, w, s))
    for d, w, s in itertools.product((0.2, 0.5, 1.0), (2.0, 4.0), spans):
        out.append(("dent", "", d, w, s))
    return out


def _world_file(folder: Path, i: int, cases: list[tuple[str, str, float, float, float]]) -> Path:
    """The shipped mock-up with one case on each of the first len(cases) blades of stage 1."""
    src = (REPO / "missions" / "worlds" / "trent_ipc_mockup.yaml").read_text()
    lines = []
    for k, (kind, shape, d, w, s) in enumerate(cases):
        sh = f", shape: {shape}" if kind == "notch" else ""
        lines.append(f"  - {{blade: ipc_r1/{k:02d}, kind: {kind}, span_position: {s}, width_mm: {w}, depth_mm: {d}{sh}}}\n")
    txt, n = re.subn(r"defects:.*?\n\naccess_port", "defects:\n" + "".join(lines) + "\naccess_port", src, flags=re.S)
    assert n == 1
    p = folder / f"sweep_{i}.yaml"
    p.write_text(txt)
    return p


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="one span (0.3) instead of three")
    ap.add_argument("--standoff-mm", type=float, default=15.0, help="camera stand-off, mm (default 15: the planned one)")
    args = ap.parse_args()
    arm = Arm.default()
    cases = _cases(args.quick)
    rows: list[tuple[tuple[str, str, float, float, float], Defect]] = []
    t_render: list[tuple[float, float]] = []
    t_meas: list[tuple[float, float]] = []
    print(f"measurement sweep at {args.standoff_mm:g} mm stand-off: {len(cases)} defects (signed errors, measured - true, mm)")
    print("  kind     shape depth length span  | found kind/shape      depth err  length err  span err  uncertainty")
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(0, len(cases), 36):
            chunk = cases[i : i + 36]
            world = load_world(_world_file(Path(tmp), i // 36, chunk))
            r = Renderer(world, arm.end_effector.cameras)
            span_mm = world.row("ipc_r1").span_mm
            for k, case in enumerate(chunk):
                kind, shape, d, w, s = case
                blade = f"ipc_r1/{k:02d}"
                w0, c0 = time.perf_counter(), time.process_time()
                sp = r.render_stereo(view_pose_base(world, blade, s, args.standoff_mm), seed=k)
                t_render.append((time.perf_counter() - w0, time.process_time() - c0))
                w0, c0 = time.perf_counter(), time.process_time()
                m = measure_defect(
                    sp.left,
                    sp.right,
                    world=world,
                    blade=blade,
                    left_pose=sp.left_pose,
                    intrinsics=sp.intrinsics,
                    baseline_mm=sp.baseline_mm,
                )
                t_meas.append((time.perf_counter() - w0, time.process_time() - c0))
                rows.append((case, m))
                got = f"{m.kind}/{m.shape}" if m.found else "none"
                print(
                    f"  {kind:8s} {shape or '-':5s} {d:5.2f} {w:6.2f} {s:5.2f} | {str(m.found):5s} {got:15s} "
                    f"{m.depth_mm - d if m.found else float('nan'):+9.3f}  {m.length_mm - w if m.found else float('nan'):+10.3f}"
                    f"  {(m.span_position - s) * span_mm if m.found else float('nan'):+8.3f}  {m.uncertainty_mm:10.3f}",
                    flush=True,
                )
    print("worst |error| by kind and depth (over lengths and spans): found / kind right / depth / length / uncertainty reported")
    groups: dict[tuple[str, float], list] = {}
    for case, m in rows:
        key = (case[0] if case[0] != "notch" else f"notch {case[1]}", case[2])
        groups.setdefault(key, []).append((case, m))
    for (kind, d), items in sorted(groups.items()):
        found = [(c, m) for c, m in items if m.found]
        right = sum(1 for c, m in found if m.kind == c[0] and (c[0] != "notch" or m.shape == c[1]))
        de = max((abs(m.depth_mm - c[2]) for c, m in found), default=float("nan"))
        le = max((abs(m.length_mm - c[3]) for c, m in found), default=float("nan"))
        un = max((m.uncertainty_mm for c, m in found), default=float("nan"))
        print(f"  {kind:8s} {d:4.2f} mm: {len(found)}/{len(items)} found, {right} of the kind, depth {de:.3f}, length {le:.3f}, +-{un:.3f}")
    rw, rc = (statistics.median(x) for x in zip(*t_render, strict=True))
    mw, mc = (statistics.median(x) for x in zip(*t_meas, strict=True))
    print(
        f"cost: a stereo pair (two 640x480 frames) median {rw * 1e3:.0f} ms wall, {rc * 1e3:.0f} ms CPU; a measurement {mw * 1e3:.0f} ms wall, {mc * 1e3:.0f} ms CPU"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
