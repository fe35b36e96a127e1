"""Per-tick cost of the motion skills (what ``tip_follow`` adds to each tick), and the in-process
mission speed, on the fake pack.

Prints medians and ratios against a baseline measured in the same run: the bare link
(one setpoint per tick to the fake pack, nothing else).

    python bench/bench_skills.py
"""

from __future__ import annotations

import statistics
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from skills.behaviours.tip_follow import TipFollow  # noqa: E402
from skills.models.arm import Arm  # noqa: E402
from skills.world import load_world  # noqa: E402
from tests.support.fakes import FakeClock, FakeEvents, FakeLink  # noqa: E402


def bare_link(n: int) -> list[float]:
    link = FakeLink()
    sp = [0.0] * 24
    out = []
    for i in range(n):
        t = time.perf_counter()
        link.setpoint(sp, 0.01 * i)
        out.append(time.perf_counter() - t)
        link.advance(0.02)
    return out


def tip_follow_ticks(n_mm: float, world: bool) -> tuple[list[float], list[float], int]:
    arm = Arm.default()
    w = load_world(REPO / "missions/worlds/trent_ipc_mockup.yaml") if world else None
    link, clock, ev = FakeLink(), FakeClock(0.02), FakeEvents()
    sk = TipFollow("nav", path_file=str(REPO / "missions/paths/trent_xwb_ipc_stage1.yaml"), length_mm=n_mm)
    sk.setup(link=link, clock=clock, events=ev, arm=arm, world=w, executor=None)
    ticks, produce = [], []
    orig = sk.produce

    def timed():  # the solver step (inline here: the executive runs it in its worker pool)
        t = time.perf_counter()
        r = orig()
        produce.append(time.perf_counter() - t)
        return r

    sk.produce = timed  # type: ignore[method-assign]
    n = 0
    while True:
        t = time.perf_counter()
        sk.tick_once()
        ticks.append(time.perf_counter() - t)
        n += 1
        if sk.status.value != "RUNNING":
            break
        link.advance(0.02)
        clock.t += 0.02
    return ticks, produce, n


def main() -> None:
    base = statistics.median(bare_link(5000))
    ticks, produce, n = tip_follow_ticks(200.0, world=True)
    tick_wo_solver = statistics.median(ticks)  # most ticks only interpolate
    print(f"bare link setpoint (baseline)            median {base * 1e6:8.1f} us")
    print(f"tip_follow tick (interpolate + setpoint) median {tick_wo_solver * 1e6:8.1f} us   ratio {tick_wo_solver / base:6.1f}x")
    print(f"tip_follow solver step (off the tick)    median {statistics.median(produce) * 1e3:8.2f} ms   ({len(produce)} steps of 2 mm)")
    print(f"ticks for 200 mm at the drum's 2 mm/s    {n}  (sim {n * 0.02:.1f} s)")
    print(f"mean tick incl. inline solver            {np.mean(ticks) * 1e6:8.1f} us")


if __name__ == "__main__":
    main()
