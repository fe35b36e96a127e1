"""Benchmark of the path planner on the shipped Trent mock-up.

For each target (the notched blade, the same ready to blend (``for=blend``), three other
stage-1 blades, three stage-2 blades, and the three kinds of impossible target) it plans
``--repeat`` times without tip-following and prints the median and largest planning time (wall
and CPU: the machine is shared, so the load average is printed before and after), the path
length and the smallest clearance of the tapered body beyond its radius over the insertion.
Each run starts with an empty distance grid (nothing carried over from the run before). Then, once per
reachable target, it runs tip-following (``skills.solvers.tip_follower.TipFollower``, 2 mm steps)
on the plan (replanning when the actual body comes within the margin or the drift is over the
limit) and prints the largest drift, the actual body's smallest clearance and how many plans
were refused before the one shown.

Baseline, measured in the same run: the same search answering every validity question with
an exact distance query instead of the Lipschitz grid cache (``--no-baseline`` skips it).

    python bench/bench_planning.py [--repeat 3] [--no-follow] [--no-baseline] [--only TEXT]
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

import numpy as np

from skills.models.arm import Arm
from skills.planning import PlanOptions, PlanResult, PoseTarget, parse_target, plan_path
from skills.planning import field as field_mod
from skills.planning.field import WorldDistance
from skills.world import load_world

REACHABLE = [
    ("notched blade (stage 1)", "blade=ipc_r1/00 look=notch"),
    ("notched blade, for=blend", "blade=ipc_r1/00 look=notch for=blend"),
    ("stage 1 blade 01", "blade=ipc_r1/01 span=60%"),
    ("stage 1 blade 35", "blade=ipc_r1/35 span=60%"),
    ("stage 1 blade 34", "blade=ipc_r1/34 span=50%"),
    ("stage 2 blade 36", "blade=ipc_r2/36 span=80%"),
    ("stage 2 blade 00", "blade=ipc_r2/00 span=80%"),
    ("stage 2 blade 35", "blade=ipc_r2/35 span=80%"),
]


def _impossible(world: object) -> list[tuple[str, object]]:
    row = world.row("igv")  # type: ignore[attr-defined]
    mid = np.array([[21.0, float(row.aerofoil.camber_n(np.array([21.0]))[0]), 0.5 * row.span_mm]])
    in_vane = world.to_base(world.blade_local_to_engine("igv/00", mid))[0]  # type: ignore[attr-defined]
    behind = world.to_base(np.array([[1090.0, 0.0, 520.0]]))[0]  # type: ignore[attr-defined]
    return [
        ("inside a vane", PoseTarget(tuple(in_vane), (1.0, 0.0, 0.0))),
        ("behind the annulus wall", PoseTarget(tuple(behind), (1.0, 0.0, 0.0))),
        ("past the arm's length", parse_target("blade=ipc_r2/06 span=50%")),
    ]


class _Uncached:
    """LipschitzCache stand-in that asks the exact distance every time (the baseline)."""

    def __init__(self, distance, cell_mm: float = 3.0, block: int = 8) -> None:  # noqa: ANN001
        self._f = distance
        self.exact_calls = 0

    def clear(self, x: float, y: float, z: float, r: float) -> bool:
        self.exact_calls += 1
        return float(self._f(np.array([[x, y, z]]))[0]) >= r


def _run(world, arm, dist, target, repeat: int) -> tuple[list[float], list[float], PlanResult]:  # noqa: ANN001
    walls: list[float] = []
    cpus: list[float] = []
    last = None
    for _ in range(repeat):
        w0 = time.perf_counter()
        last = plan_path(world, arm, target, PlanOptions(follow=False), distance=dist)
        walls.append(time.perf_counter() - w0)
        cpus.append(last.report.plan_cpu_s)  # the planning thread's CPU time (== process CPU here, no other threads work)
    assert last is not None
    return walls, cpus, last


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--no-follow", action="store_true")
    ap.add_argument("--no-baseline", action="store_true")
    ap.add_argument("--only", default="", help="only the targets whose label or text contains this")
    args = ap.parse_args()
    reachable = [(lb, t) for lb, t in REACHABLE if args.only in lb or args.only in t]
    print("load average (1, 5, 15 min) at the start: " + ", ".join(f"{v:.2f}" for v in os.getloadavg()))
    arm, world = Arm.default(), load_world()
    dist = WorldDistance(world, arm)
    plan_path(world, arm, parse_target(REACHABLE[0][1]), PlanOptions(follow=False), distance=dist)  # warm-up (imports, NLP build)

    print(f"planning, median of {args.repeat} (wall s | CPU s), planner rrtconnect, margin 2 mm beyond each section's radius")
    print(f"{'target':28s} {'ok':>3s} {'wall':>6s} {'max':>6s} {'cpu':>6s} {'max':>6s} {'length':>8s} {'clear':>6s}  where / why")
    for label, text in reachable:
        walls, cpus, res = _run(world, arm, dist, parse_target(text), args.repeat)
        rep = res.report
        where = rep.min_clearance_at if rep.ok else rep.reason
        if rep.blend_error_mm is not None:
            where += f"; blend: tool stage bent {rep.tool_bend_deg:.0f} deg, missed by {rep.blend_error_mm:.3f} mm, margin {rep.blend_margin_mm_rad:.1f} mm/rad"
        print(
            f"{label:28s} {'yes' if rep.ok else 'no':>3s} {statistics.median(walls):6.2f} {max(walls):6.2f} {statistics.median(cpus):6.2f} {max(cpus):6.2f} "
            f"{rep.length_mm:8.1f} {rep.min_clearance_mm:6.2f}  {where}"
        )
    for label, target in _impossible(world) if not args.only else []:
        walls, cpus, res = _run(world, arm, dist, target, args.repeat)
        rep = res.report
        print(
            f"{label:28s} {'no' if not rep.ok else 'YES':>3s} {statistics.median(walls):6.2f} {max(walls):6.2f} {statistics.median(cpus):6.2f} {max(cpus):6.2f} "
            f"{'':8s} {'':6s}  {rep.failure}: {rep.reason}"
        )

    if not args.no_baseline:
        print("\nbaseline: the same search with an exact distance query per validity check (no grid cache)")
        text = REACHABLE[0][1]
        walls_c, cpus_c, _ = _run(world, arm, dist, parse_target(text), args.repeat)
        orig = field_mod.LipschitzCache
        import skills.planning.planner as planner_mod

        planner_mod.LipschitzCache = _Uncached  # type: ignore[misc,assignment]
        try:
            walls_b, cpus_b, _ = _run(world, arm, dist, parse_target(text), args.repeat)
        finally:
            planner_mod.LipschitzCache = orig  # type: ignore[misc]
        mc, mb = statistics.median(cpus_c), statistics.median(cpus_b)
        print(f"  {REACHABLE[0][0]}: cached {mc:.2f} s CPU, exact {mb:.2f} s CPU: ratio {mb / max(mc, 1e-9):.1f}x")

    if not args.no_follow:
        print(
            "\nwith the tip-following check (TipFollower, 2 mm steps; a plan whose actual body comes within the margin, "
            "or whose drift is over 5 mm, is replanned: 'refused' counts those)"
        )
        print(
            f"{'target':28s} {'ok':>3s} {'plan s':>6s} {'follow s':>8s} {'length':>8s} {'drift':>6s} {'tip err':>7s} {'clear':>6s} {'refused':>7s}  why"
        )
        for label, text in reachable:
            res = plan_path(world, arm, parse_target(text), PlanOptions(follow=True), distance=dist)
            rep = res.report
            drift = float("nan") if rep.max_drift_mm is None else rep.max_drift_mm
            terr = float("nan") if rep.max_tip_error_mm is None else rep.max_tip_error_mm
            clear = float("nan") if rep.follow_min_clearance_mm is None else rep.follow_min_clearance_mm
            print(
                f"{label:28s} {'yes' if rep.ok else 'no':>3s} {rep.plan_s:6.2f} {rep.follow_s:8.1f} {rep.length_mm:8.1f} "
                f"{drift:6.2f} {terr:7.3f} {clear:6.2f} {rep.plans_refused:7d}  {rep.reason}"
            )

    print("load average (1, 5, 15 min) at the end: " + ", ".join(f"{v:.2f}" for v in os.getloadavg()))


if __name__ == "__main__":
    main()
