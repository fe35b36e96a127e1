"""Solver speed: tip-following steps, a 1000-step plan, machining IK rate, and an SLSQP baseline.

Run: ``python bench/bench_solvers.py [--slsqp-every 20]``. Prints medians (and p95) measured
in this run; the baseline is a straightforward ``scipy.optimize.minimize(method="SLSQP")`` of the
same tip-following objective (same residuals: tip, body-to-path correspondence, closeness to
the previous q; same bounds and active set), with finite-difference gradients and the compiled
forward kinematics, run on every ``--slsqp-every``-th step of the same path (it is slow), each
warm-started from onwing's previous step, with both drifts side by side.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from skills import kinematics  # noqa: E402
from skills.arm import Arm  # noqa: E402
from skills.paths import load_path  # noqa: E402
from skills.solvers.machining import MachiningIK  # noqa: E402
from skills.solvers.tip_follow import TipFollower, drift_mm  # noqa: E402

TRENT = ROOT / "missions" / "paths" / "trent_xwb_ipc_stage1.yaml"


def bench_steps(arm: Arm) -> None:
    tf = TipFollower(arm, 2.0)
    path = load_path(TRENT).points_mm(2.0)
    tf.start(path)
    wall = []
    steps = []
    while True:
        t0 = time.perf_counter()
        st = tf.next()
        if st is None:
            break
        wall.append(1e3 * (time.perf_counter() - t0))
        steps.append(st)
    ms = np.array([s.solve_ms for s in steps])
    w = np.array(wall)
    print(f"tip-following, Trent path, 2 mm steps: {len(steps)} steps, all ok: {all(s.ok for s in steps)}")
    print(f"  solve  median {np.median(ms):.3f} ms, p95 {np.percentile(ms, 95):.3f} ms")
    print(f"  step (solve + drift + record) median {np.median(w):.3f} ms, p95 {np.percentile(w, 95):.3f} ms")
    print(f"  max drift {max(s.drift_mm for s in steps):.3f} mm, max tip error {max(s.tip_error_mm for s in steps):.4f} mm")
    print(f"  fallbacks {sum(s.fallback for s in steps)}, mean GN iterations {np.mean([s.iterations for s in steps]):.2f}")


def bench_1000(arm: Arm) -> None:
    step = load_path(TRENT).length_mm / 1000.0
    code = (
        "import time; t=time.perf_counter();"
        "from skills.arm import Arm; from skills.paths import load_path; from skills.solvers.tip_follow import TipFollower;"
        f"p=load_path({str(TRENT)!r}); tf=TipFollower(Arm.default(), {step!r}); s=tf.plan(p);"
        "print(len(s), all(x.ok for x in s), time.perf_counter()-t)"
    )
    t0 = time.perf_counter()
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, timeout=600)
    wall = time.perf_counter() - t0
    print(f"1000-step plan in a fresh process (start-up included, compiled code cached): {wall:.2f} s wall  [{out.stdout.strip()}]")
    if out.returncode != 0:
        print(out.stderr[-2000:])


def bench_machining(arm: Arm) -> None:
    q = arm.zero_q()
    q[9:] = [[0.4, 0.2], [0.3, 0.3], [0.2, -0.1]]
    ik = MachiningIK(arm, q)
    p0 = ik.tcp_start_mm
    n = 5000
    targets = p0 + np.stack([np.zeros(n), 2 * np.sin(np.linspace(0, 6, n)), np.cos(np.linspace(0, 6, n)) - 1], axis=1)
    ts = []
    for t in targets:
        t0 = time.perf_counter()
        ik.update(t)
        ts.append(time.perf_counter() - t0)
    med = float(np.median(ts))
    print(f"machining IK update (3 DLS iterations, from Python): median {1e6 * med:.1f} us = {1 / med:.0f} Hz")


def slsqp_step(arm: Arm, tf: TipFollower, feed: float, q_prev: np.ndarray) -> tuple[np.ndarray, float]:
    """One tip-following step of the same objective by scipy SLSQP, warm-started from q_prev: (q, ms)."""
    from scipy.optimize import minimize

    pb = tf.problem
    L = arm.total_length_mm
    target = tf._at(np.array([feed]))[0]
    mask = tf._mask(feed)
    P = tf._params(feed, np.eye(4), q_prev * mask, mask, target)
    tgt = P[13 : 13 + 3 * pb.m_sel].reshape(3, pb.m_sel, order="F").T
    w = pb.sel_w
    wt = pb.wt
    qprev = q_prev * mask

    def cost(x: np.ndarray) -> float:
        bb = kinematics.forward_kinematics(arm, x.reshape(arm.n_sections, 2)).backbone_mm
        bb = bb - [L - feed, 0.0, 0.0]
        e_body = bb[pb.sel] - tgt
        e_tip = bb[-1] - target
        e_reg = mask * (x - qprev)
        return 0.5 * (wt.w_tip**2 * e_tip @ e_tip + (w[:, None] * e_body**2).sum() + wt.w_reg**2 * e_reg @ e_reg)

    lim = pb.lim * mask
    t0 = time.perf_counter()
    res = minimize(cost, qprev, method="SLSQP", bounds=list(zip(-lim, lim, strict=True)), options={"maxiter": 500, "ftol": 1e-12})
    return res.x, 1e3 * (time.perf_counter() - t0)


def bench_baseline(arm: Arm, every: int) -> None:
    tf = TipFollower(arm, 2.0)
    path = load_path(TRENT).points_mm(2.0)
    ours = tf.plan(path)
    L = arm.total_length_mm
    rows = []
    for k in range(every, len(ours), every):
        st, prev = ours[k], ours[k - 1]
        q, ms = slsqp_step(arm, tf, st.insertion_mm, prev.q.reshape(-1))
        bb = kinematics.forward_kinematics(arm, q.reshape(arm.n_sections, 2)).backbone_mm - [L - st.insertion_mm, 0.0, 0.0]
        pts = np.vstack([np.zeros(3), [s.target_mm for s in ours[: k + 1]]])
        d = drift_mm(pts, bb)[0]
        e = float(np.linalg.norm(bb[-1] - st.target_mm))
        rows.append((st.insertion_mm, ms, d, e, st.solve_ms, st.drift_mm, st.tip_error_mm))
    R = np.array(rows)
    print(
        f"baseline: scipy SLSQP on every {every}th step of the Trent path ({len(R)} steps; each warm-started from onwing's previous step):"
    )
    print("                 median step ms   max drift mm   max tip error mm")
    print(f"  scipy SLSQP    {np.median(R[:, 1]):14.2f}   {R[:, 2].max():12.3f}   {R[:, 3].max():16.4f}")
    print(f"  onwing         {np.median(R[:, 4]):14.3f}   {R[:, 5].max():12.3f}   {R[:, 6].max():16.4f}")
    print(f"  speed ratio    {np.median(R[:, 1]) / np.median(R[:, 4]):.0f}x (medians, same steps, same run)")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--slsqp-every", type=int, default=20, help="run SLSQP on every Nth step")
    a = ap.parse_args()
    arm = Arm.default()
    bench_steps(arm)
    bench_1000(arm)
    bench_machining(arm)
    bench_baseline(arm, a.slsqp_every)


if __name__ == "__main__":
    main()
