"""Benchmarks of the executive: validation, tick-loop overhead, lockstep ticks against the pack.

Run: ``python bench/bench_executive.py`` (about 20 s). Prints medians and ratios against a
baseline measured in the same run:

- validating each shipped mission file (baseline: parsing its YAML alone);
- one tick-loop iteration with a fake in-process link (baseline: py_trees ``tick_once`` of
  the same tree): the cost of safety checks, status, journal and change tracking;
- one lockstep tick against the simulated pack subprocess, a skill sending a setpoint each
  tick (baseline: a bare ``advance`` round trip on the same link), with the setpoint and the
  heartbeat riding on the advance (one round trip per tick, the default) and, for the ratio,
  sent as their own commands (``batch_setpoints`` off: three round trips every few ticks).
"""

from __future__ import annotations

import statistics
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from executive import tree as T  # noqa: E402
from executive.clock import MissionClock  # noqa: E402
from executive.mission import check_mission, load_mission  # noqa: E402
from executive.runner import Executive  # noqa: E402
from executive.safety import SafetyLimits, SafetyMonitor  # noqa: E402
from skills.behaviours import registry  # noqa: E402
from skills.yamlio import load_yaml  # noqa: E402


def median_s(fn, n: int) -> float:  # type: ignore[no-untyped-def]
    out = []
    for _ in range(n):
        t = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t)
    return statistics.median(out)


def bench_validation() -> None:
    for f in sorted((REPO / "missions").glob("*.yaml")):
        _m, errors = check_mission(f)
        if errors:
            continue
        v = median_s(lambda f=f: check_mission(f), 20)
        y = median_s(lambda f=f: load_yaml(f), 20)
        print(f"validate {f.name:<36} median {v * 1e3:7.2f} ms   (YAML parse alone {y * 1e3:.2f} ms, ratio {v / y:.1f})")


def _tree_yaml(n: int) -> str:
    kids = ", ".join("{t_ok: {ticks: 1000000}}" if i == n - 1 else "{t_ok: {}}" for i in range(n))
    return f"sequence: {{name: main, children: [{kids}]}}"


def bench_loop(tmp: Path) -> None:
    from tests.support.missions import FakeLink, write_mission

    registry.all_skills = lambda: dict(sorted(registry._REGISTRY.items()))  # type: ignore[assignment]
    m = load_mission(write_mission(tmp, _tree_yaml(20)), load_models=False)
    link = FakeLink()
    ex = Executive(
        T.build_tree(m.root),
        link,
        MissionClock("lockstep", 50, source=link.pack_time_s),
        safety=SafetyMonitor(SafetyLimits(120.0), lockstep=True),
    )
    ex.setup()
    for _ in range(30):
        ex.iterate()
    it = median_s(ex.iterate, 500)
    bare = T.build_tree(m.root)
    for _ in range(30):
        bare.tick_once()
    b = median_s(bare.tick_once, 500)
    print(
        f"tick loop iteration, 21-node tree, fake link: median {it * 1e6:7.1f} us   (py_trees tick_once {b * 1e6:.1f} us, ratio {it / b:.1f})"
    )


def bench_pack(tmp: Path) -> None:
    from executive.packlink import PackLink
    from tests.support.missions import write_mission
    from tests.support.packproc import start_pack, start_router
    from tests.support.ports import free_port

    m = load_mission(write_mission(tmp, "sequence: {children: [{t_move: {duration_s: 100000}}]}"), load_models=False)
    port = free_port()
    with start_router(port), start_pack(port, "bx"):
        link = PackLink(f"tcp/127.0.0.1:{port}", "bx")
        try:
            link.wait_alive(10)
            link.state()
            adv = median_s(lambda: link.advance(0.02), 300)
            ticks = {}
            for batch in (True, False):
                ex = Executive(
                    T.build_tree(m.root),
                    link,
                    MissionClock("lockstep", 50, source=link.pack_time_s),
                    safety=SafetyMonitor(SafetyLimits(120.0), lockstep=True),
                )
                link.batch_setpoints = batch  # the Executive turns it on in lockstep
                ex.setup()
                for _ in range(20):
                    ex.iterate()
                ticks[batch] = median_s(ex.iterate, 300)
                ex.post("abort")
                ex.iterate()
            tick, old = ticks[True], ticks[False]
        finally:
            link.close()
    print(
        f"lockstep tick vs simulated pack (setpoint + heartbeat on the advance): median {tick * 1e3:6.2f} ms "
        f"= {1 / tick:5.0f} ticks/s = x{0.02 / tick:.0f} real time   (bare advance {adv * 1e3:.2f} ms, ratio {tick / adv:.1f})"
    )
    print(
        f"  the same tick with setpoint, heartbeat/5 and advance as separate commands: median {old * 1e3:6.2f} ms (ratio {old / tick:.2f})"
    )


def main() -> None:
    import tempfile

    from tests.support.missions import register_test_skills

    register_test_skills()

    bench_validation()
    with tempfile.TemporaryDirectory() as d:
        bench_loop(Path(d))
        bench_pack(Path(d))


if __name__ == "__main__":
    main()
