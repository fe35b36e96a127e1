"""Smoothing a rounded centreline so its curvature varies gently (CasADi + IPOPT).

A path of lines and arcs has curvature jumps where they meet. A section takes one constant
curvature, so while it straddles a jump the body leaves the path (drift), the more so the
longer the section: the long base sections need the gentlest changes. The smoother moves the
points ``X_0..X_N`` (about evenly spaced by ``h``) of a feasible path to

    minimise   sum_i w_i |X_{i+2} - 3 X_{i+1} + 3 X_i - X_{i-1}|^2     (change of curvature)
             + eps sum_i |X_i - C_i|^2                                   (stay near the input)
    s.t.       ends fixed (lead-out along +x, approach along the tip's heading)
               0.9 h <= |X_{i+1} - X_i| <= 1.1 h                          (near-even spacing)
               |X_{i+1} - 2 X_i + X_{i-1}| <= 0.9 kappa_i h^2               (passing section's limit)
               |X_i - C_i| <= c_i                                         (the room the input has)

with ``w_i`` growing with the square of the passing section's length. Since the signed
distance to a surface changes by at most the distance moved, a point inside its room ``c_i``
(the input's clearance beyond the requirement) keeps the required clearance. The solve starts
from the input (feasible), so IPOPT only improves it; on failure the caller keeps the input.
"""

from __future__ import annotations

import os
from functools import lru_cache

import casadi as ca
import numpy as np

from skills.planning.curves import arc_lengths, resample
from skills.planning.profile import ArmProfile

__all__ = ["smooth_centreline"]


@lru_cache(maxsize=64)
def _solver(n: int, max_cpu_s: float) -> ca.Function:
    """The smoothing NLP for n+1 points (built once per size; data are parameters)."""
    Y = ca.SX.sym("Y", n + 1, 3)
    Cp = ca.reshape(ca.SX.sym("C", 3 * (n + 1)), n + 1, 3)
    room2 = ca.SX.sym("room2", n + 1)
    k2max = ca.SX.sym("k2max", n - 1)
    wd3 = ca.SX.sym("w", n - 2)
    D1 = Y[1:, :] - Y[:-1, :]
    D2 = Y[2:, :] - 2 * Y[1:-1, :] + Y[:-2, :]
    D3 = Y[3:, :] - 3 * Y[2:-1, :] + 3 * Y[1:-2, :] - Y[:-3, :]
    g = ca.vertcat(ca.sum2(D1**2), ca.sum2(D2**2) - k2max, ca.sum2((Y - Cp) ** 2) - room2)
    J = 1e4 * ca.sum1(wd3 * ca.sum2(D3**2)) + 1e-3 * ca.sum1(ca.sum2((Y - Cp) ** 2))
    p = ca.vertcat(ca.vec(Cp), room2, k2max, wd3)
    return ca.nlpsol(
        "plan_smooth",
        "ipopt",
        {"x": ca.vec(Y), "f": J, "g": g, "p": p},
        {
            "print_time": False,
            "ipopt": {
                "print_level": int(os.environ.get("ONWING_PLAN_IPOPT_PRINT", "0")),
                "sb": "yes",
                "max_iter": 200,
                "max_cpu_time": max_cpu_s,
                "tol": 1e-6,
                "acceptable_tol": 1e-4,
                "acceptable_iter": 5,
            },
        },
    )


def smooth_centreline(
    points_mm: np.ndarray,
    room_mm: np.ndarray,
    profile: ArmProfile,
    heading_end: np.ndarray,
    *,
    step_mm: float = 6.0,
    fixed_end_points: int = 2,
    max_cpu_s: float = 2.0,
) -> np.ndarray | None:
    """Smooth a feasible centreline inside its room; None when IPOPT does not succeed.

    Args:
        points_mm: (K, 3) centreline from the exit (origin) to the tip disk.
        room_mm: (K,) distance each point may move and keep its clearance (>= 0).
        profile: the arm's curvature limits along the path.
        heading_end: (3,) tip heading at the goal (kept by the fixed end points).
        step_mm: spacing of the optimised points.
        fixed_end_points: points held at each end (keep the lead-out and approach straight).
        max_cpu_s: IPOPT's time limit.

    Returns:
        (n+1, 3) smoothed centreline at about ``step_mm`` spacing (resampling it linearly more
        finely would concentrate its turning at these points), or None.
    """
    P = np.asarray(points_mm, dtype=float)
    s = arc_lengths(P)
    length = float(s[-1])
    # a multiple of 16 points: paths of similar length share one NLP (building it costs ~0.3 s)
    n = max(16, 16 * int(np.ceil(length / (16.0 * step_mm))))
    h0 = length / n
    C = resample(P, h0)
    if len(C) != n + 1:
        t = np.linspace(0.0, length, n + 1)
        C = np.stack([np.interp(t, s, P[:, i]) for i in range(3)], axis=1)
    room = np.interp(np.linspace(0.0, length, n + 1), s, np.maximum(np.asarray(room_mm, dtype=float), 0.0))
    u = np.arange(n + 1) * h0
    kmax = profile.curvature_limit_on_path(u, length)
    sec = profile.section_on_path(u, length)
    seg = profile.arm.section_lengths_mm[sec]
    w = (seg / seg.min()) ** 2
    _ = heading_end

    Cs = C / h0  # work in units of the spacing: every term of order one
    solver = _solver(n, float(max_cpu_s))
    wd3 = 0.5 * (w[1:-2] + w[2:-1])
    par = np.concatenate([Cs.reshape(-1, order="F"), (room / h0) ** 2, (0.9 * kmax[1:-1] * h0) ** 2, wd3])
    lbg = np.concatenate([np.full(n, 0.81), np.full(n - 1, -np.inf), np.full(n + 1, -np.inf)])
    ubg = np.concatenate([np.full(n, 1.21), np.zeros(n - 1), np.zeros(n + 1)])
    x0 = Cs.reshape(-1, order="F")
    lbx = np.full(x0.size, -np.inf)
    ubx = np.full(x0.size, np.inf)
    fixed = list(range(fixed_end_points)) + list(range(n + 1 - fixed_end_points, n + 1))
    for i in fixed:
        for k in range(3):
            lbx[k * (n + 1) + i] = ubx[k * (n + 1) + i] = Cs[i, k]
    try:
        res = solver(x0=x0, p=par, lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg)
    except RuntimeError:
        return None
    st = solver.stats()
    if not (st.get("success", False) or st.get("return_status") in ("Solved_To_Acceptable_Level",)):
        return None
    Yv = np.asarray(res["x"], dtype=float).reshape(n + 1, 3, order="F") * h0
    return Yv
