"""Uncoil S-bend (paper V.B, eq. 23-25): two sections undo the error coiling leaves at the exit.

Coiling leaves the arm's centreline at the guide exit offset and tilted (``skills.models.drum``). The
two sections just out of the guide (the first two wholly out) make an "S-bend" so that the arm
beyond them lies on the target line (the exit line, the base frame's x axis) and parallel to
it. The paper's objective (eq. 25) is ``f = dx + dz + 100 wx + 100 wz`` with (in this base
frame, where the arm leaves along +x) ``dx = |y|`` the horizontal and ``dz = |z|`` the vertical
offset of the S-bend's distal end from the line, and ``wx = |atan(h_y / h_x)|``,
``wz = |atan(h_z / h_x)|`` the horizontal and vertical angles of its heading ``h``. Four
equations in the four bends of the two sections: f's minimum is f = 0, which Newton's method
on the four signed residuals reaches to machine precision (the absolute values of eq. 25 are
not smooth at the solution). Each iteration is one call of a compiled CasADi Function.
"""

from __future__ import annotations

import math
from functools import lru_cache
from typing import Any

import casadi as ca
import numpy as np

from skills.models import drum, kinematics
from skills.models.arm import Arm
from skills.models.codegen import evaluator

__all__ = ["solve_sbend", "sbend_sections", "exit_residuals"]


@lru_cache(maxsize=8)
def _ends_function(arm: Arm) -> Any:
    """Compiled ``(q[24], T[12], shift) -> (r 4x12, J 48x24)``: per section end, the signed
    residuals (y, z, h_y/h_x, h_z/h_x) in the true (exit-transformed) base frame, and their Jacobian."""
    q = ca.SX.sym("q", arm.n_dof)
    Tp = ca.SX.sym("T", 12)
    shift = ca.SX.sym("shift")
    R = ca.reshape(Tp[0:9], 3, 3)
    pT = Tp[9:12]
    Q = ca.reshape(q, 2, arm.n_sections).T
    _pts, ends, _c, _p = kinematics.chain(arm, Q, kinematics._CA)
    rows = []
    for cols, e in ends:
        p = R @ (ca.vertcat(*e) - ca.vertcat(shift, 0, 0)) + pT
        h = R @ ca.vertcat(*cols[0])
        rows.append(ca.vertcat(p[1], p[2], h[1] / h[0], h[2] / h[0]))
    r = ca.horzcat(*rows)
    J = ca.jacobian(ca.reshape(r, -1, 1), q)
    f = ca.Function(f"sbend_ends_{arm.n_sections}", [q, Tp, shift], [r, J])
    return evaluator(f)


def sbend_sections(arm: Arm, feed_mm: float) -> tuple[int, int] | None:
    """The two sections that make the S-bend at a feed (the first two wholly out of the guide), or None."""
    s_exit = arm.total_length_mm - float(feed_mm)
    out = [k for k in range(arm.n_sections) if arm.section_starts_mm[k] >= s_exit - 1e-9]
    if len(out) < 2:
        return None
    return out[0], out[0] + 1


def _pack_T(T: np.ndarray) -> np.ndarray:
    return np.concatenate([T[:3, :3].reshape(-1, order="F"), T[:3, 3]])


def exit_residuals(arm: Arm, feed_mm: float, q: Any, section: int, exit_T: np.ndarray | None = None) -> dict[str, float]:
    """Eq. 23-25 at the distal end of ``section``: dx_mm, dz_mm, wx_rad, wz_rad and objective f."""
    T = drum.exit_transform(arm, feed_mm) if exit_T is None else np.asarray(exit_T, dtype=float)
    r, _J = _ends_function(arm)(np.asarray(q, dtype=float).reshape(-1), _pack_T(T), arm.total_length_mm - float(feed_mm))
    y, z, ty, tz = (float(v) for v in np.asarray(r)[:, section])
    res = {"dx_mm": abs(y), "dz_mm": abs(z), "wx_rad": abs(math.atan(ty)), "wz_rad": abs(math.atan(tz))}
    res["objective"] = res["dx_mm"] + res["dz_mm"] + 100.0 * res["wx_rad"] + 100.0 * res["wz_rad"]
    return res


def solve_sbend(
    arm: Arm,
    feed_mm: float,
    q_prev: Any,
    exit_T: np.ndarray | None = None,
    *,
    max_iter: int = 30,
    tol: float = 1e-11,
) -> tuple[np.ndarray, dict[str, Any]]:
    """The S-bend that puts the arm back on the exit line at a feed.

    Args:
        arm: the robot.
        feed_mm: length out of the guide, mm.
        q_prev: (12, 2) current configuration (warm start; every other section is held).
        exit_T: the exit error as a 4x4 (default ``skills.models.drum.exit_transform(arm, feed_mm)``).

    Returns:
        (q, residuals): q (12, 2) with the two S-bend sections solved; residuals holds dx_mm,
        dz_mm, wx_rad, wz_rad, objective (eq. 25, after), before (the same, uncorrected),
        sections (the two, 0-based), iterations, ok and reason. Never raises for a reachable
        feed: when no correction is possible ok is False and q is ``q_prev``.
    """
    qa = np.asarray(q_prev, dtype=float).reshape(arm.n_sections, 2).copy()
    f = float(feed_mm)
    if not (math.isfinite(f) and 0.0 <= f <= arm.total_length_mm):
        return qa, {"ok": False, "reason": f"feed {feed_mm!r} mm is outside the arm's 0..{arm.total_length_mm:g} mm"}
    T = drum.exit_transform(arm, f) if exit_T is None else np.asarray(exit_T, dtype=float)
    secs = sbend_sections(arm, f)
    if secs is None:
        return qa, {"ok": False, "reason": f"at feed {f:.1f} mm fewer than two sections are wholly out of the guide to make the S-bend"}
    k1, k2 = secs
    # sections behind and the straddling one are straight in the guide
    s_exit = arm.total_length_mm - f
    for k in range(k1):
        if arm.section_starts_mm[k] < s_exit:
            qa[k] = 0.0
    before = exit_residuals(arm, f, np.concatenate([qa[:k1].reshape(-1), np.zeros(4), qa[k2 + 1 :].reshape(-1)]), k2, T)
    fn = _ends_function(arm)
    Tp = _pack_T(T)
    cols = [2 * k1, 2 * k1 + 1, 2 * k2, 2 * k2 + 1]
    lim = np.repeat(arm.joint_limits_rad, 2)[cols]
    x = qa.reshape(-1)
    it = 0
    for _ in range(max_iter):
        it += 1
        r, J = fn(x, Tp, s_exit)
        r4 = np.asarray(r)[:, k2]
        J4 = np.asarray(J)[4 * k2 : 4 * k2 + 4][:, cols]
        try:
            dx = np.linalg.solve(J4, -r4)
        except np.linalg.LinAlgError:
            dx = np.linalg.lstsq(J4, -r4, rcond=None)[0]
        x[cols] = np.clip(x[cols] + dx, -lim, lim)
        if np.abs(dx).max() < tol:
            break
    q = x.reshape(arm.n_sections, 2)
    res: dict[str, Any] = exit_residuals(arm, f, q, k2, T)
    res.update({"before": before, "sections": (k1, k2), "iterations": it})
    ok = res["dx_mm"] <= 0.05 and res["dz_mm"] <= 0.05 and res["wx_rad"] <= 1e-3 and res["wz_rad"] <= 1e-3
    res["ok"] = bool(ok)
    if ok:
        res["reason"] = ""
    elif np.any(np.abs(x[cols]) >= lim * (1 - 1e-9)):
        res["reason"] = f"at feed {f:.1f} mm the S-bend needs sections {k1 + 1} and {k2 + 1} beyond their joint limits"
    else:
        res["reason"] = f"at feed {f:.1f} mm the S-bend did not converge (objective {res['objective']:.3g})"
    return q, res
