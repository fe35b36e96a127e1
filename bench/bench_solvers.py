"""Solver speed: tip-following steps, a 1000-step plan, machining IK rate, and an SLSQP baseline.

Run: ``python bench/bench_solvers.py [--slsqp-every 20] [--repeats 5] [--only-baseline | --only-machining]``. Prints
the load average, then medians (and p95), wall and CPU (thread) time, measured in this run. The
baseline is a straightforward ``scipy.optimize.minimize(method="SLSQP")`` of the same
tip-following objective (same residuals: tip, body-to-path correspondence, closeness to the
previous q; same weights and bounds; the sections out of the guide are the variables), its cost
in units of 100 mm^2 (see ``SCALE``), written two ways: with the exact gradient from the same
CasADi expression (CasADi's virtual machine) and with scipy's finite differences over the
compiled forward kinematics. It runs on every ``--slsqp-every``-th step of the same path, each
warm-started from onwing's previous step, interleaved with onwing's plan ``--repeats`` times (so
a change of load hits both); the ratio is of per-step medians over the repeats, with both drifts
and tip errors side by side.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np
from scipy.optimize import minimize

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from skills.models import kinematics  # noqa: E402
from skills.models.arm import Arm  # noqa: E402
from skills.models.paths import load_path  # noqa: E402
from skills.solvers.machining_ik import MachiningIK  # noqa: E402
from skills.solvers.tip_follower import FollowStep, TipFollower, drift_mm  # noqa: E402

TRENT = ROOT / "missions" / "paths" / "trent_xwb_ipc_stage1.yaml"


def bench_steps(arm: Arm) -> None:
    path = load_path(TRENT).points_mm(2.0)
    steps, solve_w, solve_c = _timed_plan(arm, path)
    tf = TipFollower(arm, 2.0)
    tf.start(path)
    wall, cpu = [], []
    while True:
        t0, c0 = time.perf_counter(), time.thread_time()
        st = tf.next()
        if st is None:
            break
        wall.append(1e3 * (time.perf_counter() - t0))
        cpu.append(1e3 * (time.thread_time() - c0))
    w, c = np.array(wall), np.array(cpu)
    print(f"tip-following, Trent path, 2 mm steps: {len(steps)} steps, all ok: {all(s.ok for s in steps)}")
    print(f"  solve  median {np.median(solve_w):.3f} ms, p95 {np.percentile(solve_w, 95):.3f} ms wall;", end="")
    print(f" CPU median {np.median(solve_c):.3f} ms, p95 {np.percentile(solve_c, 95):.3f} ms")
    print(f"  step (solve + drift + record) median {np.median(w):.3f} ms, p95 {np.percentile(w, 95):.3f} ms wall;", end="")
    print(f" CPU median {np.median(c):.3f} ms, p95 {np.percentile(c, 95):.3f} ms")
    print(f"  max drift {max(s.drift_mm for s in steps):.3f} mm, max tip error {max(s.tip_error_mm for s in steps):.4f} mm")
    print(f"  fallbacks {sum(s.fallback for s in steps)}, mean GN iterations {np.mean([s.iterations for s in steps]):.2f}")


def bench_1000(arm: Arm) -> None:
    step = load_path(TRENT).length_mm / 1000.0
    code = (
        "import time; t=time.perf_counter();"
        "from skills.models.arm import Arm; from skills.models.paths import load_path; from skills.solvers.tip_follower import TipFollower;"
        f"p=load_path({str(TRENT)!r}); tf=TipFollower(Arm.default(), {step!r}); s=tf.plan(p);"
        "print(len(s), 'steps, all ok:', all(x.ok for x in s), '%.2f s wall, %.2f s CPU' % (time.perf_counter()-t, time.process_time()))"
    )
    t0 = time.perf_counter()
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, timeout=600)
    wall = time.perf_counter() - t0
    print(f"1000-step plan in a fresh process (start-up included, compiled code cached): {wall:.2f} s wall  [{out.stdout.strip()}]")
    if out.returncode != 0:
        print(out.stderr[-2000:])


def bench_machining(arm: Arm) -> None:
    """One machining IK update, each orientation mode, interleaved target by target (same load)."""
    q = arm.zero_q()
    q[9:] = [[0.4, 0.2], [0.3, 0.3], [0.2, -0.1]]
    iks = {mode: MachiningIK(arm, q, orientation=mode) for mode in ("axis", "frame", "position")}
    p0 = iks["axis"].tcp_start_mm
    n = 5000
    targets = p0 + np.stack([np.zeros(n), 2 * np.sin(np.linspace(0, 6, n)), np.cos(np.linspace(0, 6, n)) - 1], axis=1)
    wall: dict[str, list[float]] = {m: [] for m in iks}
    cpu: dict[str, list[float]] = {m: [] for m in iks}
    worst = {m: np.zeros(2) for m in iks}
    for t in targets:
        for m, ik in iks.items():
            t0, c0 = time.perf_counter(), time.thread_time()
            u = ik.update(t)
            wall[m].append(time.perf_counter() - t0)
            cpu[m].append(time.thread_time() - c0)
            worst[m] = np.maximum(worst[m], [u.error_mm, u.axis_error_rad])
    print("machining IK update (3 DLS iterations, from Python), the arm's arrival frame held, 5000 targets:")
    for m in iks:
        med, medc = float(np.median(wall[m])), float(np.median(cpu[m]))
        print(
            f"  {m:8s} median {1e6 * med:.1f} us wall ({1 / med:.0f} Hz), {1e6 * medc:.1f} us CPU; "
            f"worst TCP error {worst[m][0]:.2e} mm, tool axis {np.degrees(worst[m][1]):.3f} deg"
        )


#: the baseline's cost is in units of 100 mm^2: unscaled (costs of 10^2-10^3 mm^2 and gradients
#: of 10^5-10^6 at the warm start) scipy 1.17's SLSQP reports "Optimization terminated
#: successfully" after one function evaluation far from the minimum (cost 573 against 36 at
#: step 400); scaled, it converges to onwing's minimum (same cost to 1e-5).
SCALE = 1e-2


def _slsqp_functions(tf: TipFollower) -> tuple[Callable[..., float], Callable[..., tuple[float, np.ndarray]]]:
    """The SLSQP baseline's objective, written the two ways a careful engineer would.

    ``cost_fd``: the cost from the compiled forward kinematics in numpy (scipy then differences
    it, 2-point, one FK per variable). ``cost_grad``: cost and exact gradient J^T r from the
    same CasADi residual expression onwing builds, evaluated by CasADi's virtual machine.
    """
    arm, pb = tf.arm, tf.problem
    L = arm.total_length_mm
    wt = pb.wt

    def cost_fd(x: np.ndarray, feed: float, tgt: np.ndarray, target: np.ndarray, qprev: np.ndarray, act: np.ndarray) -> float:
        q = np.zeros(arm.n_dof)
        q[act] = x
        bb = kinematics.forward_kinematics(arm, q.reshape(arm.n_sections, 2)).backbone_mm
        bb = bb - [L - feed, 0.0, 0.0]
        e_body = bb[pb.sel] - tgt
        e_tip = bb[-1] - target
        e_reg = q - qprev
        return SCALE * float(0.5 * (wt.w_tip**2 * e_tip @ e_tip + (pb.sel_w[:, None] * e_body**2).sum() + wt.w_reg**2 * e_reg @ e_reg))

    cost = 0.5 * ca.sumsqr(pb._r)
    fg = ca.Function("slsqp_fg", [pb._q_sym, pb._P_sym], [cost, ca.gradient(cost, pb._q_sym)])

    def cost_grad(x: np.ndarray, P: np.ndarray, act: np.ndarray) -> tuple[float, np.ndarray]:
        q = np.zeros(arm.n_dof)
        q[act] = x
        f, g = fg(q, P)
        return SCALE * float(f), SCALE * np.asarray(g).reshape(-1)[act]

    return cost_fd, cost_grad


def slsqp_step(
    tf: TipFollower, fns: tuple[Callable[..., Any], Callable[..., Any]], feed: float, q_prev: np.ndarray, analytic: bool
) -> tuple[np.ndarray, float, float]:
    """One tip-following step of the same objective by scipy SLSQP, warm-started from q_prev: (q, wall ms, CPU ms)."""
    pb = tf.problem
    target = tf._at(np.array([feed]))[0]
    mask = tf._mask(feed)
    qprev = q_prev * mask
    P = tf._params(feed, np.eye(4), qprev, mask, target)
    tgt = P[13 : 13 + 3 * pb.m_sel].reshape(3, pb.m_sel, order="F").T
    act = mask > 0  # the sections out of the guide are the variables; the others stay 0
    lim = pb.lim[act]
    bounds = list(zip(-lim, lim, strict=True))
    opts = {"maxiter": 500, "ftol": 1e-12 * SCALE}
    t0, c0 = time.perf_counter(), time.thread_time()
    if analytic:
        res = minimize(fns[1], qprev[act], args=(P, act), jac=True, method="SLSQP", bounds=bounds, options=opts)
    else:
        res = minimize(fns[0], qprev[act], args=(feed, tgt, target, qprev, act), method="SLSQP", bounds=bounds, options=opts)
    wall, cpu = 1e3 * (time.perf_counter() - t0), 1e3 * (time.thread_time() - c0)
    q = np.zeros(tf.arm.n_dof)
    q[act] = res.x
    return q, wall, cpu


def _timed_plan(arm: Arm, path: np.ndarray) -> tuple[list[FollowStep], np.ndarray, np.ndarray]:
    """onwing's plan, with the wall and CPU (thread) time of every step's solve (ms)."""
    tf = TipFollower(arm, 2.0)
    wall: list[float] = []
    cpu: list[float] = []
    solve = tf.solve_at

    def timed(*a: Any) -> Any:
        t0, c0 = time.perf_counter(), time.thread_time()
        out = solve(*a)
        wall.append(1e3 * (time.perf_counter() - t0))
        cpu.append(1e3 * (time.thread_time() - c0))
        return out

    tf.solve_at = timed  # type: ignore[method-assign]
    steps = tf.plan(path)
    return steps, np.array(wall), np.array(cpu)


def bench_baseline(arm: Arm, every: int, repeats: int) -> None:
    path = load_path(TRENT).points_mm(2.0)
    tf = TipFollower(arm, 2.0)
    ours = tf.plan(path)
    fns = _slsqp_functions(tf)
    L = arm.total_length_mm
    ks = list(range(every, len(ours), every))
    names = ["onwing", "SLSQP, exact gradient", "SLSQP, finite differences"]
    wall = {n: np.zeros((repeats, len(ks))) for n in names}
    cpu = {n: np.zeros((repeats, len(ks))) for n in names}
    sol: dict[str, list[np.ndarray]] = {n: [] for n in names[1:]}
    for r in range(repeats):  # interleaved, so a change of load hits both
        _steps, w, c = _timed_plan(arm, path)
        wall["onwing"][r], cpu["onwing"][r] = w[ks], c[ks]
        for name, analytic in ((names[1], True), (names[2], False)):
            for j, k in enumerate(ks):
                q, wall[name][r, j], cpu[name][r, j] = slsqp_step(tf, fns, ours[k].insertion_mm, ours[k - 1].q.reshape(-1), analytic)
                if r == 0:
                    sol[name].append(q)
    print(
        f"baseline: scipy SLSQP (same residuals, weights, bounds and active set) on every {every}th step of the Trent path"
        f" ({len(ks)} steps, each warm-started from onwing's previous step), {repeats} interleaved repeats:"
    )
    print(
        "                              median solve ms (wall / CPU)   max drift mm   max tip error mm   ratio (wall, CPU: per-step medians of the repeats [range of the repeats])"
    )
    on_w = np.median(wall["onwing"], axis=1)
    on_c = np.median(cpu["onwing"], axis=1)
    for name in names:
        if name == "onwing":
            d = max(ours[k].drift_mm for k in ks)
            e = max(ours[k].tip_error_mm for k in ks)
            ratio = ""
        else:
            ds, es = [], []
            for k, q in zip(ks, sol[name], strict=True):
                bb = kinematics.forward_kinematics(arm, q.reshape(arm.n_sections, 2)).backbone_mm - [L - ours[k].insertion_mm, 0.0, 0.0]
                pts = np.vstack([np.zeros(3), [s.target_mm for s in ours[: k + 1]]])
                ds.append(drift_mm(pts, bb)[0])
                es.append(float(np.linalg.norm(bb[-1] - ours[k].target_mm)))
            d, e = max(ds), max(es)
            # headline: each step's median over the repeats, then the median over the steps (robust to
            # a repeat that a load change slowed); in brackets the range of the repeats' own ratios
            pw = np.median(np.median(wall[name], axis=0)) / np.median(np.median(wall["onwing"], axis=0))
            pc = np.median(np.median(cpu[name], axis=0)) / np.median(np.median(cpu["onwing"], axis=0))
            rw = np.median(wall[name], axis=1) / on_w
            rc = np.median(cpu[name], axis=1) / on_c
            ratio = f"{pw:5.0f}x [{rw.min():.0f}-{rw.max():.0f}], {pc:5.0f}x [{rc.min():.0f}-{rc.max():.0f}]"
            ratio += f"; total time {wall[name].sum() / wall['onwing'].sum():.0f}x wall, {cpu[name].sum() / cpu['onwing'].sum():.0f}x CPU"
        mw, mc = np.median(wall[name]), np.median(cpu[name])
        print(f"  {name:26s}  {mw:12.3f} / {mc:8.3f}            {d:8.3f}       {e:12.4f}       {ratio}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--slsqp-every", type=int, default=20, help="run SLSQP on every Nth step")
    ap.add_argument("--repeats", type=int, default=5, help="interleaved repeats of the onwing plan and the SLSQP steps")
    ap.add_argument("--only-baseline", action="store_true", help="skip the other figures")
    ap.add_argument("--only-machining", action="store_true", help="only the machining IK figure")
    a = ap.parse_args()
    arm = Arm.default()
    print(f"load average {' '.join(f'{x:.2f}' for x in os.getloadavg())} on {os.cpu_count()} cores")
    if a.only_machining:
        bench_machining(arm)
        return
    if not a.only_baseline:
        bench_steps(arm)
        bench_1000(arm)
        bench_machining(arm)
    bench_baseline(arm, a.slsqp_every, a.repeats)


if __name__ == "__main__":
    main()
