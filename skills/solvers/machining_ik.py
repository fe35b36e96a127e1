"""Machining mode (paper V.C, eq. 26): the last three sections (6 DoF) move the tool centre point.

With the other nine sections held, each update runs a closed-loop damped-least-squares inverse
Jacobian of the TCP position::

    dq = J# (p_target - p(q)) + (I - J# J) k_null (q_ref - q),   J# = J^T (J J^T + lambda^2 I)^-1

a few times (``inner`` iterations, unrolled in one compiled CasADi Function), so the TCP reaches
each target of a tool path sampled at the update rate, not just the velocity of eq. 26. The
damping grows smoothly as the arm nears a singular pose (the straight arm: its TCP cannot move
along the arm's axis to first order): ``lambda^2 = lambda_max^2 (1 - (s3 / eps)^2)`` when the
smallest singular value ``s3`` of J is below ``eps``, else 0 (Maciejewski & Klein), with ``s3``
estimated from ``det(J J^T)`` over the sum of its 2x2 principal minors; each iteration's joint
change is also capped (a trust region). The null-space
term keeps the redundant (6 - 3) DoF near the held pose. Joint limits are enforced by clipping.

Tool paths (:mod:`skills.solvers.tool_path`, re-exported here): :func:`line_path`,
:func:`arc_path`, :func:`spline_path` sample a path at a feed speed and update rate (mm, mm/s,
Hz) into (M, 3) targets, or with a ``frame`` into a :class:`ToolPath` that carries the planned
tool frame along.
"""

from __future__ import annotations

from functools import lru_cache
from types import SimpleNamespace
from typing import Any

import casadi as ca
import numpy as np

from skills.models import kinematics
from skills.models.arm import Arm
from skills.models.codegen import compiled_or_none
from skills.solvers.tool_path import ToolPath, arc_path, line_path, spline_path

__all__ = ["MachiningIK", "TrackResult", "ToolPath", "line_path", "arc_path", "spline_path"]

N_TOOL_SECTIONS = 3


class TrackResult(list):  # type: ignore[type-arg]
    """List of q (12, 2) per target, with ``errors_mm`` (M,) and ``tcp_mm`` (M, 3) attached."""

    errors_mm: np.ndarray
    tcp_mm: np.ndarray
    ok: bool
    reason: str


@lru_cache(maxsize=8)
def _update_function(arm: Arm, inner: int, lam_max: float, w0: float, k_null: float, max_step: float) -> Any:
    n_tool = N_TOOL_SECTIONS
    sub: Any = SimpleNamespace(sections=arm.sections[-n_tool:])
    q = ca.SX.sym("q", 2 * n_tool)
    B = ca.SX.sym("B", 12)  # base pose of the tool sections: x, y, z columns, position
    tgt = ca.SX.sym("tgt", 3)
    qref = ca.SX.sym("qref", 2 * n_tool)
    ee = arm.end_effector.length_mm
    lim = ca.DM(np.repeat(arm.joint_limits_rad[-n_tool:], 2) * (1 - 1e-9))

    def tcp(qv: Any) -> ca.SX:
        Q = ca.reshape(qv, 2, n_tool).T
        base = ((B[0:3], B[3:6], B[6:9]), B[9:12])
        _pts, _ends, cols, p = kinematics.chain(sub, Q, kinematics._CA, base=base)
        return ca.vertcat(*p) + ee * ca.vertcat(*cols[0])

    qs = ca.SX.sym("qs", 2 * n_tool)
    ps = tcp(qs)
    Js = ca.jacobian(ps, qs)
    pj = ca.Function("tcp_pj", [qs, B], [ps, Js])
    qi = q
    for _ in range(inner):
        p, J = pj(qi, B)
        e = tgt - p
        JJt = J @ J.T
        # smallest singular value of J: sigma_3^2 ~ det(JJ^T) / (sum of its 2x2 principal minors)
        m2 = JJt[0, 0] * JJt[1, 1] - JJt[0, 1] ** 2 + JJt[0, 0] * JJt[2, 2] - JJt[0, 2] ** 2 + JJt[1, 1] * JJt[2, 2] - JJt[1, 2] ** 2
        s3 = ca.sqrt(ca.fmax(ca.det(JJt), 0) / ca.fmax(m2, 1e-12))
        lam2 = ca.if_else(s3 < w0, lam_max**2 * (1 - (s3 / w0) ** 2), 0) + 1e-9
        Jp = J.T @ ca.inv(JJt + lam2 * ca.SX.eye(3))
        dq = Jp @ e + (ca.SX.eye(2 * n_tool) - Jp @ J) @ (k_null * (qref - qi))
        big = ca.mmax(ca.fabs(dq))
        dq = dq * ca.fmin(1, max_step / ca.fmax(big, 1e-300))  # trust region
        qi = ca.fmin(ca.fmax(qi + dq, -lim), lim)
    pf, _Jf = pj(qi, B)
    f = ca.Function(f"mach_dls{inner}", [q, B, tgt, qref], [qi, pf, ca.norm_2(tgt - pf)])
    comp = compiled_or_none(f)
    if comp is not None:
        return comp
    return lambda *a: [np.asarray(v) for v in f(*a)]


class MachiningIK:
    """Closed-loop DLS inverse kinematics of the TCP with the last 3 sections (6 DoF).

    Args:
        arm: the robot.
        q_hold: (12, 2) configuration; the first nine sections stay there, the last three
            start there (and the null space pulls toward it).
        inner: DLS iterations per update (unrolled in one compiled call).
        lam_max: largest damping (mm), reached at a singular pose.
        w0: smallest singular value of J (mm/rad) below which damping starts.
        k_null: gain of the null-space pull toward the held pose.
        max_step_rad: largest joint change per inner iteration (a trust region).
        tolerance_mm: a target left further than this is reported in ``reason``.
    """

    def __init__(
        self,
        arm: Arm,
        q_hold: Any,
        *,
        inner: int = 3,
        lam_max: float = 0.5,
        w0: float = 5.0,
        k_null: float = 0.05,
        max_step_rad: float = 0.05,
        tolerance_mm: float = 0.02,
    ) -> None:
        self.arm = arm
        qh = np.asarray(q_hold, dtype=float).reshape(arm.n_sections, 2)
        self.q_hold = qh.copy()
        n0 = arm.n_sections - N_TOOL_SECTIONS
        fk = kinematics.forward_kinematics(arm, qh)
        Tb = fk.section_frames[n0 - 1] if n0 > 0 else np.eye(4)
        self._B = np.concatenate([Tb[:3, 0], Tb[:3, 1], Tb[:3, 2], Tb[:3, 3]])
        self._q6 = qh[n0:].reshape(-1).copy()
        self._qref = self._q6.copy()
        self._n0 = n0
        self.tolerance_mm = float(tolerance_mm)
        self._fn = _update_function(arm, int(inner), float(lam_max), float(w0), float(k_null), float(max_step_rad))
        self.tcp_start_mm = fk.tcp_pose[:3, 3].copy()

    @property
    def q(self) -> np.ndarray:
        """Current full configuration (12, 2)."""
        q = self.q_hold.copy()
        q[self._n0 :] = self._q6.reshape(-1, 2)
        return q

    def update(self, target_mm: Any) -> tuple[np.ndarray, float]:
        """One update toward a TCP target: returns (q6 of the tool sections (6,), error mm)."""
        t = np.asarray(target_mm, dtype=float).reshape(3)
        qn, _p, err = self._fn(self._q6, self._B, t, self._qref)
        self._q6 = np.asarray(qn).reshape(-1)
        return self._q6, float(np.asarray(err).reshape(-1)[0])

    def track(self, tcp_targets_mm: Any) -> TrackResult:
        """Track a sampled tool path (M, 3): q (12, 2) per target, errors attached (never raises on a reachable path)."""
        T = np.asarray(tcp_targets_mm, dtype=float)
        if T.ndim != 2 or T.shape[1] != 3 or not np.isfinite(T).all():
            raise ValueError("tcp_targets_mm must be a finite (M, 3) array")
        out = TrackResult()
        errs = np.zeros(len(T))
        tcps = np.zeros((len(T), 3))
        for i, t in enumerate(T):
            _q6, e = self.update(t)
            errs[i] = e
            out.append(self.q)
        for i in range(len(T)):
            tcps[i] = kinematics.forward_kinematics(self.arm, out[i]).tcp_pose[:3, 3]
        out.errors_mm = errs
        out.tcp_mm = tcps
        bad = np.flatnonzero(errs > self.tolerance_mm)
        out.ok = bad.size == 0
        out.reason = (
            ""
            if out.ok
            else f"target {int(bad[0])}: TCP {errs[bad[0]]:.3f} mm from the tool path (limit {self.tolerance_mm:g} mm): out of reach of the last 3 sections?"
        )
        return out
