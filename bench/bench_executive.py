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


#: the parts of a demo tick, timed by wrapping these methods (nested parts are taken out of
#: the part they run inside, so the parts add up to the whole iteration)
_PARTS = {
    "skills (the tree's tick)": ("executive.runner", "Executive", "_tick"),
    "journal": ("executive.journal", "Journal", "write"),
    "journal flush": ("executive.journal", "Journal", "flush"),
    "recorder": ("executive.runner", "Executive", "_rec"),
    "record (statuses, blackboard diff)": ("executive.runner", "Executive", "_record"),
    "advance (pack's step + round trip, not overlapped)": ("executive.runner", "Executive", "_advance"),
    "safety": ("executive.runner", "Executive", "_check_safety"),
    "status publish": ("executive.runner", "Executive", "_publish"),
}


def bench_demo_parts(ticks: int, record: bool) -> None:
    """Where a lockstep tick of the demo goes: ``onwing run`` in-process for ``ticks`` ticks, parts timed."""
    import importlib

    from executive import cli

    per_tick: dict[str, list[float]] = {k: [] for k in _PARTS}
    per_tick["whole iteration"] = []
    acc: dict[str, float] = dict.fromkeys(per_tick, 0.0)
    stack: list[str] = []
    child: list[float] = [0.0]  # time spent in nested parts of the part on top of the stack

    def wrap(part: str, fn):  # type: ignore[no-untyped-def]
        def timed(*a, **k):  # type: ignore[no-untyped-def]
            stack.append(part)
            outer_child, child[0] = child[0], 0.0
            t0 = time.perf_counter()
            try:
                return fn(*a, **k)
            finally:
                dt = time.perf_counter() - t0
                acc[part] += dt - child[0]
                stack.pop()
                child[0] = outer_child + dt

        return timed

    originals = []
    for part, (mod, cls, meth) in _PARTS.items():
        c = getattr(importlib.import_module(mod), cls)
        originals.append((c, meth, getattr(c, meth)))
        setattr(c, meth, wrap(part, getattr(c, meth)))
    ex_cls = importlib.import_module("executive.runner").Executive
    iterate = ex_cls.iterate

    def timed_iterate(self):  # type: ignore[no-untyped-def]
        for k in acc:
            acc[k] = 0.0
        t0 = time.perf_counter()
        iterate(self)
        acc["whole iteration"] = time.perf_counter() - t0
        if self.tick_count > 50:  # after the start-up ticks (plan_path's)
            for k, v in acc.items():
                per_tick[k].append(v)

    ex_cls.iterate = timed_iterate
    import tempfile

    with tempfile.TemporaryDirectory() as out:
        argv = ["run", str(REPO / "missions" / "ipc_stage1_inspect_and_blend.yaml"), "--headless", "--out", out, "--max-ticks", str(ticks)]
        if not record:
            argv.append("--no-record")
        t0 = time.perf_counter()
        cli.main(argv)
        wall = time.perf_counter() - t0
    ex_cls.iterate = iterate
    for c, meth, fn in originals:
        setattr(c, meth, fn)
    whole = per_tick["whole iteration"]
    total = sum(whole)
    print(
        f"demo tick by part ({len(whole)} lockstep ticks after the first 50, recording {'on' if record else 'off'}; whole command {wall:.1f} s):"
    )
    for k, v in sorted(per_tick.items(), key=lambda kv: -sum(kv[1])):
        if k == "whole iteration" or not v:
            continue
        print(
            f"  {k:<52} median {statistics.median(v) * 1e3:6.3f} ms, mean {sum(v) / len(v) * 1e3:6.3f} ms ({100 * sum(v) / total:4.1f} %)"
        )
    rest = total - sum(sum(v) for k, v in per_tick.items() if k != "whole iteration")
    print(f"  {'the loop itself (operators, heartbeat, pacing)':<52} mean {rest / len(whole) * 1e3:6.3f} ms ({100 * rest / total:4.1f} %)")
    print(f"  whole iteration: median {statistics.median(whole) * 1e3:.3f} ms, mean {total / len(whole) * 1e3:.3f} ms")


def main() -> None:
    import argparse
    import tempfile

    from tests.support.missions import register_test_skills

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--demo-ticks", type=int, default=3000, help="ticks of the demo for its tick's cost by part (0: skip)")
    ap.add_argument("--only-demo", action="store_true", help="only the demo's tick by part")
    args = ap.parse_args()
    if not args.only_demo:
        register_test_skills()
        bench_validation()
        with tempfile.TemporaryDirectory() as d:
            bench_loop(Path(d))
            bench_pack(Path(d))
    if args.demo_ticks:
        bench_demo_parts(args.demo_ticks, record=True)


if __name__ == "__main__":
    main()
