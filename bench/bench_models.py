"""Benchmark of the models: FK, Jacobian, cable/spool maps and their Newton inverses.

Run: ``python bench/bench_models.py`` (after one warm-up run the compiled code is cached).
Prints the median of each (microseconds) with its target, and the speed-up over a
baseline measured in the same run (the numpy reference / CasADi's VM).
"""

from __future__ import annotations

import statistics
import time
from collections.abc import Callable

import casadi as ca
import numpy as np

from skills.models import cables, kinematics, statics
from skills.models.arm import Arm


def median_us(fn: Callable[[], object], n: int, warmup: int = 20) -> float:
    """Median wall time of ``fn`` over ``n`` calls, us."""
    for _ in range(warmup):
        fn()
    ts = []
    for _ in range(n):
        t = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t)
    return statistics.median(ts) * 1e6


def main() -> None:
    arm = Arm.default()
    rng = np.random.default_rng(0)
    q = rng.uniform(-1, 1, (12, 2)) * arm.joint_limits_rad[:, None]
    # compile / load once
    kinematics.forward_kinematics(arm, q)
    kinematics.tip_jacobian(arm, q)
    s = cables.spool_positions(arm, q)
    cables.q_from_spools(arm, s)
    fk_vm = kinematics.fk_function(arm)
    sp_vm = cables.spool_function(arm)

    # a simulator-like trajectory: small steps, warm-started from the previous answer
    steps = [q + 1e-3 * i * np.sin(np.arange(24).reshape(12, 2) + i) for i in range(400)]
    spools = [cables.spool_positions(arm, qq) for qq in steps]
    state = {"i": 0, "q": steps[0]}

    def warm() -> None:
        i = state["i"] = (state["i"] + 1) % len(steps)
        state["q"] = cables.q_from_spools(arm, spools[i], q0=steps[i - 1])

    rows = [
        ("forward_kinematics (compiled)", median_us(lambda: kinematics.forward_kinematics(arm, q), 3000), 50.0),
        ("forward_kinematics_reference (numpy)", median_us(lambda: kinematics.forward_kinematics_reference(arm, q), 100), None),
        ("fk_function (CasADi VM)", median_us(lambda: fk_vm(q.reshape(-1)), 500), None),
        ("tip_jacobian (compiled)", median_us(lambda: kinematics.tip_jacobian(arm, q), 2000), None),
        ("spool_positions (compiled)", median_us(lambda: cables.spool_positions(arm, q), 3000), 200.0),
        ("spool_function (CasADi VM)", median_us(lambda: sp_vm(ca.DM(q.reshape(-1))), 500), None),
        ("cable_lengths (compiled)", median_us(lambda: cables.cable_lengths(arm, q), 3000), None),
        ("cable_lengths_reference (numpy)", median_us(lambda: cables.cable_lengths_reference(arm, q), 50), None),
        ("q_from_spools warm (sim step)", median_us(warm, 2000), 300.0),
        ("q_from_spools cold (from straight)", median_us(lambda: cables.q_from_spools(arm, s), 300), None),
        ("q_from_cable_lengths cold", median_us(lambda: cables.q_from_cable_lengths(arm, cables.cable_lengths(arm, q)), 300), None),
        ("cable_tensions_n", median_us(lambda: statics.cable_tensions_n(arm, q, s, 100.0), 1000), None),
        ("payload_sag_q", median_us(lambda: statics.payload_sag_q(arm, q, 100.0), 300), None),
    ]
    med = {name: t for name, t, _ in rows}
    print(f"{'benchmark':<40} {'median us':>10} {'target us':>10}  verdict")
    for name, t, target in rows:
        verdict = "" if target is None else ("ok" if t <= target else "OVER")
        print(f"{name:<40} {t:>10.1f} {'' if target is None else f'{target:>10.0f}':>10}  {verdict}")
    print()
    print(
        f"FK compiled vs numpy reference: {med['forward_kinematics_reference (numpy)'] / med['forward_kinematics (compiled)']:.0f}x faster"
    )
    print(f"FK compiled vs CasADi VM: {med['fk_function (CasADi VM)'] / med['forward_kinematics (compiled)']:.1f}x faster")
    print(f"spool map compiled vs CasADi VM: {med['spool_function (CasADi VM)'] / med['spool_positions (compiled)']:.1f}x faster")
    print(
        f"cable lengths compiled vs numpy reference: {med['cable_lengths_reference (numpy)'] / med['cable_lengths (compiled)']:.0f}x faster"
    )


if __name__ == "__main__":
    main()
