"""Machining mode (paper V.C, eq. 26): the last three sections (6 DoF) move the tool.

With the other nine sections held, each update runs a closed-loop damped-least-squares inverse
of the Jacobian of the TCP pose over the last 6 DoF (eq. 26's 6x6 ``J^-1``)::

    dq = Jw# W e + (I - Jw# Jw) k_null (q_ref - q),   Jw = W J,   Jw# = Jw^T (Jw Jw^T + lambda^2 I)^-1

a few times (``inner`` iterations, unrolled in one compiled CasADi Function), so the tool reaches
each pose of a tool path sampled at the update rate, not just the velocity of eq. 26. The task
``e`` is the TCP position error (mm) and the orientation error as a rotation vector (the log map
between the planned and the current tool frame), taken in the current tool frame; ``W`` weighs
its rotation rows by ``rad_weight_mm`` (mm per rad: the position tolerance over the axis
tolerance, docs/solvers.md says why) so that all rows are in mm. Which rotation rows the task
holds is the ``orientation`` mode:

- ``"axis"`` (default): the tool axis (the TCP frame's x, the cutter's axis): the two rows
  across it, so the task is 5-D and the roll about the axis, which a spinning cutter does not
  care about, is the one redundant DoF (pulled toward the held pose by the null-space term);
- ``"frame"``: the whole frame (the paper's square 6x6);
- ``"position"``: the TCP position only (3-D; the tool axis swings with the cut).

The damping grows smoothly as the arm nears a singular pose: ``lambda^2 = lambda_max^2
(1 - (s / eps)^2)`` when the smallest singular value ``s`` of the weighted task Jacobian is below
``eps``, else 0 (Maciejewski & Klein). ``s`` is estimated as ``tr((A + mu I)^-4)^(-1/8)`` with
``A = (WJ)(WJ)^T`` (a power mean of A's eigenvalues dominated by the smallest: within a factor
``m^(1/8)`` of the true value for an ``m``-row task, exactly 0 at a singular pose), with Cholesky
factorisations only, so it stays finite at and near singular poses. Each iteration's joint change
is also capped (a trust region) and the joints are clipped to their limits. Each update reports
the remaining position and axis errors, ``s`` and the damping it used.

:meth:`MachiningIK.cut_frame` chooses the frame to hold along a cut: the arrival frame turned to
the mean axis the cut takes when the axis is free (the arrival axis itself leaves a tool stage
bent as one arc no room to plunge along it).

Tool paths (:mod:`skills.solvers.tool_path`, re-exported here): :func:`line_path`,
:func:`arc_path`, :func:`spline_path` sample a path at a feed speed and update rate (mm, mm/s,
Hz); with a ``frame`` they give a :class:`ToolPath`, the TCP targets and the planned tool frame
at each (held constant, or turning with an arc).
"""

from __future__ import annotations

import math
from functools import lru_cache
from types import SimpleNamespace
from typing import Any, NamedTuple

import casadi as ca
import numpy as np

from skills.models import kinematics
from skills.models.arm import Arm
from skills.models.codegen import evaluator
from skills.solvers.tool_path import (
    AXIS_TOLERANCE_RAD,
    ToolPath,
    arc_path,
    as_frame,
    frame_from_axis,
    line_path,
    rotation_vector,
    spline_path,
    turn_axis,
)

__all__ = [
    "MachiningIK",
    "IKUpdate",
    "TrackResult",
    "ToolPath",
    "frame_from_axis",
    "rotation_vector",
    "line_path",
    "arc_path",
    "spline_path",
    "ORIENTATIONS",
    "AXIS_TOLERANCE_RAD",
    "RAD_WEIGHT_MM",
]

N_TOOL_SECTIONS = 3
#: rotation rows of the task (in the current tool frame: x is the tool axis) per orientation mode
_ROT_ROWS = {"axis": (1, 2), "frame": (0, 1, 2), "position": ()}
ORIENTATIONS = tuple(_ROT_ROWS)
#: default (lam_max mm, w0 mm/rad) per mode: the weighted tool axis rows have singular values of
#: 0.3-0.85 mm/rad over the workspace (0.27-0.74 rad/rad times RAD_WEIGHT_MM), the position rows
#: 160-180 mm/rad across the arm and a few mm/rad along it; damping starts below the smallest
#: usual value, so it acts near singular poses only
_DAMPING = {"axis": (0.1, 0.25), "frame": (0.1, 0.25), "position": (0.5, 5.0)}
#: mm per rad of orientation error in the task: the position tolerance (0.02 mm) over the axis
#: tolerance (1 deg), so an error at its tolerance weighs the same in either (docs/solvers.md)
RAD_WEIGHT_MM = 0.02 / AXIS_TOLERANCE_RAD


# ------------------------------------------------------------------------------ symbolic model
def _tool_pose_jacobian(arm: Arm, q: Any, B: Any) -> tuple[Any, Any, Any]:
    """TCP position, frame columns, and the 6x6 pose Jacobian (v mm/rad over w rad/rad) of the
    last three sections on the base pose ``B`` (x, y, z columns then position): closed form,
    as :func:`skills.models.kinematics.jacobian_generic` for the whole arm."""
    n_tool = N_TOOL_SECTIONS
    sub: Any = SimpleNamespace(sections=arm.sections[-n_tool:])
    Q = ca.reshape(q, 2, n_tool).T
    recs: list[Any] = []
    _pts, _ends, cols, p_tip = kinematics.chain(sub, Q, kinematics._CA, base=((B[0:3], B[3:6], B[6:9]), B[9:12]), joints=recs)
    ee = arm.end_effector.length_mm
    p = [p_tip[i] + ee * cols[0][i] for i in range(3)]
    Jc: list[list[Any]] = [[0.0] * 6 for _ in range(2 * n_tool)]
    for dof, pv, w, xb, xa, da in recs:
        r = [p[0] - pv[0], p[1] - pv[1], p[2] - pv[2]]
        inv_n = 1.0 / sub.sections[dof // 2].n_segments
        v = [w[1] * r[2] - w[2] * r[1], w[2] * r[0] - w[0] * r[2], w[0] * r[1] - w[1] * r[0]]
        c = Jc[dof]
        for i in range(3):
            c[i] = c[i] + inv_n * (v[i] + da * (xb[i] + xa[i]))
            c[3 + i] = c[3 + i] + inv_n * w[i]
    J = ca.horzcat(*[ca.vertcat(*c) for c in Jc])
    R = ca.horzcat(ca.vertcat(*cols[0]), ca.vertcat(*cols[1]), ca.vertcat(*cols[2]))
    return ca.vertcat(*p), R, J


def _chol(M: Any, m: int) -> list[list[Any]]:
    """Lower Cholesky factor of a symmetric positive definite m x m SX matrix."""
    L: list[list[Any]] = [[0.0] * m for _ in range(m)]
    for j in range(m):
        d = M[j, j] - sum(L[j][k] * L[j][k] for k in range(j))
        L[j][j] = ca.sqrt(ca.fmax(d, 1e-300))
        for i in range(j + 1, m):
            L[i][j] = (M[i, j] - sum(L[i][k] * L[j][k] for k in range(j))) / L[j][j]
    return L


def _chol_solve(L: list[list[Any]], b: Any, m: int) -> Any:
    """Solve (L L^T) x = b for an m-vector b."""
    y: list[Any] = []
    for i in range(m):
        y.append((b[i] - sum(L[i][k] * y[k] for k in range(i))) / L[i][i])
    x: list[Any] = [0.0] * m
    for i in reversed(range(m)):
        x[i] = (y[i] - sum(L[k][i] * x[k] for k in range(i + 1, m))) / L[i][i]
    return ca.vertcat(*x)


def _sigma_min(A: Any, m: int, mu: float) -> Any:
    """Smallest singular value of J from A = J J^T: tr((A + mu I)^-4)^(-1/8), minus the shift."""
    L = _chol(A + mu * ca.SX.eye(m), m)
    inv = ca.horzcat(*[_chol_solve(L, ca.SX.eye(m)[:, k], m) for k in range(m)])
    inv2 = inv @ inv
    lam = ca.sumsqr(inv2) ** -0.25 - mu
    return ca.sqrt(ca.fmax(lam, 0.0))


def _rot_error(R: Any, Rp: Any, orientation: str) -> tuple[Any, Any, Any]:
    """Orientation error (rotation vector, base frame), the axis angle and the frame angle, rad."""
    a, ap = R[:, 0], Rp[:, 0]

    def logmap(v: Any, c: Any) -> tuple[Any, Any]:
        s = ca.norm_2(v)
        th = ca.atan2(s, c)
        return ca.if_else(s > 1e-12, th / ca.fmax(s, 1e-12), 1.0) * v, th

    r_axis, th_axis = logmap(ca.cross(a, ap), ca.dot(a, ap))
    Re = Rp @ R.T
    r_frame, th_frame = logmap(0.5 * ca.vertcat(Re[2, 1] - Re[1, 2], Re[0, 2] - Re[2, 0], Re[1, 0] - Re[0, 1]), 0.5 * (ca.trace(Re) - 1))
    return (r_frame if orientation == "frame" else r_axis), th_axis, th_frame


@lru_cache(maxsize=16)
def _update_function(arm: Arm, orientation: str, inner: int, w_mm: float, lam_max: float, w0: float, k_null: float, max_step: float) -> Any:
    n_q = 2 * N_TOOL_SECTIONS
    rows = _ROT_ROWS[orientation]
    m = 3 + len(rows)
    q = ca.SX.sym("q", n_q)
    B = ca.SX.sym("B", 12)  # base pose of the tool sections: x, y, z columns, position
    tgt = ca.SX.sym("tgt", 3)
    Rp_v = ca.SX.sym("Rp", 9)  # planned tool frame, columns x (tool axis), y, z
    Rp = ca.reshape(Rp_v, 3, 3)
    qref = ca.SX.sym("qref", n_q)
    lim = ca.DM(np.repeat(arm.joint_limits_rad[-N_TOOL_SECTIONS:], 2) * (1 - 1e-9))
    qs, Bs = ca.SX.sym("qs", n_q), ca.SX.sym("Bs", 12)
    p_s, R_s, J_s = _tool_pose_jacobian(arm, qs, Bs)
    pose = ca.Function("tool_pose", [qs, Bs], [p_s, R_s, J_s])
    qi = q
    sig_min = ca.SX(np.inf)
    lam_hi = ca.SX(0.0)
    for _ in range(inner):
        p, R, J = pose(qi, B)
        r, _tha, _thf = _rot_error(R, Rp, orientation)
        # the task in the current tool frame (x = tool axis), rotation rows weighted to mm
        Jr = R.T @ J[3:6, :]
        er = R.T @ r
        Jt = ca.vertcat(J[0:3, :], *[w_mm * Jr[k, :] for k in rows])
        e = ca.vertcat(tgt - p, *[w_mm * er[k] for k in rows])
        A = Jt @ Jt.T
        s = _sigma_min(A, m, 1e-8)
        lam2 = ca.if_else(s < w0, lam_max**2 * (1 - (s / w0) ** 2), 0)
        L = _chol(A + (lam2 + 1e-9) * ca.SX.eye(m), m)
        y = _chol_solve(L, e, m)
        Y = ca.horzcat(*[_chol_solve(L, Jt[:, k], m) for k in range(n_q)])  # (A + lam^2)^-1 J
        z = k_null * (qref - qi)
        dq = Jt.T @ y + z - Jt.T @ (Y @ z)
        big = ca.mmax(ca.fabs(dq))
        dq = dq * ca.fmin(1, max_step / ca.fmax(big, 1e-300))  # trust region
        qi = ca.fmin(ca.fmax(qi + dq, -lim), lim)
        sig_min = ca.fmin(sig_min, s)
        lam_hi = ca.fmax(lam_hi, ca.sqrt(lam2))
    pf, Rf, _Jf = pose(qi, B)
    _r, th_axis, th_frame = _rot_error(Rf, Rp, "frame")
    # one packed output (one copy out of the compiled call): q (6), error mm, axis and frame rad, s, lambda
    out = ca.vertcat(qi, ca.norm_2(tgt - pf), th_axis, th_frame, sig_min, lam_hi)
    f = ca.Function(f"mach_{orientation}_dls{inner}", [q, B, tgt, Rp_v, qref], [out])
    return evaluator(f)


@lru_cache(maxsize=8)
def _pose_function(arm: Arm) -> Any:
    q, B = ca.SX.sym("q", 2 * N_TOOL_SECTIONS), ca.SX.sym("B", 12)
    p, R, J = _tool_pose_jacobian(arm, q, B)
    f = ca.Function("mach_pose_jac", [q, B], [p, R, J])
    return evaluator(f)


# ------------------------------------------------------------------------------------ the solver
class IKUpdate(NamedTuple):
    """What one update of :class:`MachiningIK` did.

    Attributes:
        q6: the tool sections' angles after it (6,), rad.
        error_mm: TCP distance from the target left.
        axis_error_rad: angle left between the tool axis and the planned one.
        frame_error_rad: rotation angle left between the tool frame and the planned one (roll included).
        sigma_min_mm_rad: smallest singular value of the weighted task Jacobian met (0: singular pose).
        damping_mm: largest damping lambda used (0: undamped, ``lam_max`` at a singular pose).
    """

    q6: np.ndarray
    error_mm: float
    axis_error_rad: float
    frame_error_rad: float
    sigma_min_mm_rad: float
    damping_mm: float


class TrackResult(list):  # type: ignore[type-arg]
    """List of q (12, 2) per target, with the figures of each update attached.

    Attributes:
        errors_mm: (M,) TCP distance from each target.
        axis_errors_rad: (M,) angle between the tool axis and the planned one.
        frame_errors_rad: (M,) rotation between the tool frame and the planned one.
        sigma_min_mm_rad, damping_mm: (M,) see :class:`IKUpdate`.
        tcp_mm: (M, 3) the TCP (forward kinematics of each q).
        ok: every target within the tolerances (``reason`` says which was not, otherwise "").
    """

    errors_mm: np.ndarray
    axis_errors_rad: np.ndarray
    frame_errors_rad: np.ndarray
    sigma_min_mm_rad: np.ndarray
    damping_mm: np.ndarray
    tcp_mm: np.ndarray
    ok: bool
    reason: str


class MachiningIK:
    """Closed-loop DLS inverse kinematics of the tool pose with the last 3 sections (6 DoF).

    Args:
        arm: the robot.
        q_hold: (12, 2) configuration; the first nine sections stay there, the last three
            start there (and the null space pulls toward it).
        orientation: what of the tool frame the task holds: ``"axis"`` (the tool axis; the roll
            about it is free), ``"frame"`` (all of it, the paper's 6x6) or ``"position"`` (none).
        frame: the planned tool frame ((3,) axis or (3, 3)) for targets given without one;
            default the TCP frame at ``q_hold``.
        rad_weight_mm: weight of the orientation rows, mm per rad (docs/solvers.md says why).
        inner: DLS iterations per update (unrolled in one compiled call).
        lam_max: largest damping (mm), reached at a singular pose (default 0.1, 0.5 for ``"position"``).
        w0: smallest singular value of the weighted task Jacobian (mm/rad) below which damping
            starts (default 0.25, 5 for ``"position"``).
        k_null: gain of the null-space pull toward the held pose.
        max_step_rad: largest joint change per inner iteration (a trust region).
        tolerance_mm: a target left further than this fails :meth:`track`.
        axis_tolerance_rad: a tool axis further than this from the planned one fails
            :meth:`track` (not checked in the ``"position"`` mode).
    """

    def __init__(
        self,
        arm: Arm,
        q_hold: Any,
        *,
        orientation: str = "axis",
        frame: Any = None,
        rad_weight_mm: float = RAD_WEIGHT_MM,
        inner: int = 3,
        lam_max: float | None = None,
        w0: float | None = None,
        k_null: float = 0.05,
        max_step_rad: float = 0.05,
        tolerance_mm: float = 0.02,
        axis_tolerance_rad: float = AXIS_TOLERANCE_RAD,
    ) -> None:
        if orientation not in _ROT_ROWS:
            raise ValueError(f"orientation must be one of {', '.join(ORIENTATIONS)}, got {orientation!r}")
        if not rad_weight_mm > 0:
            raise ValueError(f"rad_weight_mm must be > 0, got {rad_weight_mm}")
        self.arm = arm
        self.orientation = orientation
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
        self.axis_tolerance_rad = float(axis_tolerance_rad)
        lam_d, w0_d = _DAMPING[orientation]
        self._fn = _update_function(
            arm,
            orientation,
            int(inner),
            float(rad_weight_mm),
            float(lam_d if lam_max is None else lam_max),
            float(w0_d if w0 is None else w0),
            float(k_null),
            float(max_step_rad),
        )
        self.tcp_start_mm = fk.tcp_pose[:3, 3].copy()
        self.frame_start = fk.tcp_pose[:3, :3].copy()
        self.frame = self.frame_start if frame is None else as_frame(frame)

    @property
    def q(self) -> np.ndarray:
        """Current full configuration (12, 2)."""
        q = self.q_hold.copy()
        q[self._n0 :] = self._q6.reshape(-1, 2)
        return q

    def pose_jacobian(self, q6: Any = None) -> tuple[np.ndarray, np.ndarray]:
        """The TCP pose (4x4, the IK's frame) and its 6x6 Jacobian over the tool sections' angles.

        Rows: TCP velocity (mm/rad) then angular velocity (rad/rad), both in the IK's frame;
        columns: (beta1, beta2) of each of the last three sections, base first. ``q6`` defaults
        to the current angles.
        """
        qv = self._q6 if q6 is None else np.asarray(q6, dtype=float).reshape(2 * N_TOOL_SECTIONS)
        p, R, J = _pose_function(self.arm)(qv, self._B)
        T = np.eye(4)
        T[:3, :3] = np.asarray(R).reshape(3, 3)
        T[:3, 3] = np.asarray(p).reshape(3)
        return T, np.asarray(J).reshape(6, 6)

    def update(self, target_mm: Any, frame: Any = None) -> IKUpdate:
        """One update toward a TCP target and a planned tool frame ((3,) axis or (3, 3); default ``self.frame``)."""
        t = np.asarray(target_mm, dtype=float).reshape(3)
        if not np.isfinite(t).all():
            raise ValueError(f"the TCP target must be finite, got {t.tolist()}")
        Rp = self.frame if frame is None else as_frame(frame)
        return self._step(t, Rp)

    def _step(self, t: np.ndarray, Rp: np.ndarray) -> IKUpdate:
        out = np.asarray(self._fn(self._q6, self._B, t, Rp.T.reshape(-1), self._qref)[0], dtype=float).reshape(-1)
        self._q6 = out[:6].copy()
        err, th_a, th_f, sig, lam = out[6:].tolist()
        return IKUpdate(out[:6], err, th_a, th_f, sig, lam)

    def cut_frame(self, targets_mm: Any) -> np.ndarray:
        """The tool frame to hold along a cut through ``targets_mm`` (M, 3), starting from here.

        The TCP frame here (the holding pose's, for a new IK) turned by the smallest rotation to
        the mean tool axis that a position-only solve of the same targets from here takes: the
        axis the cut asks for when the axis is free. The holding pose's own axis is where the arm
        arrived, but from a tool stage bent as one arc it leaves no room to plunge along that
        axis (docs/solvers.md). The IK's state is not changed.
        """
        T = np.asarray(targets_mm, dtype=float)
        if T.ndim != 2 or T.shape[1] != 3 or len(T) == 0 or not np.isfinite(T).all():
            raise ValueError(f"cut targets must be a finite (M >= 1, 3) array, got shape {T.shape}")
        free = MachiningIK(self.arm, self.q, orientation="position", tolerance_mm=self.tolerance_mm)
        axes = []
        for t in T:
            free.update(t)
            axes.append(free.pose_jacobian()[0][:3, 0])
        return turn_axis(self.pose_jacobian()[0][:3, :3], np.mean(axes, axis=0))

    def track(self, path: Any) -> TrackResult:
        """Track a sampled tool path: a :class:`ToolPath`, or (M, 3) targets with ``self.frame`` planned.

        Returns q (12, 2) per target with the errors attached (it does not raise on a reachable
        path). A path that leaves a target out of tolerance is reported in ``ok`` and ``reason``,
        and the IK is put back where it was before the path, so nothing of it is half done.
        """
        if isinstance(path, ToolPath):
            T, frames = path.positions_mm, path.frames
        else:
            T = np.asarray(path, dtype=float)
            if T.ndim != 2 or T.shape[1] != 3 or len(T) == 0 or not np.isfinite(T).all():
                raise ValueError(f"tcp targets must be a finite (M >= 1, 3) array, got shape {T.shape}")
            frames = np.repeat(self.frame[None], len(T), axis=0)
        q6_before = self._q6.copy()
        out = TrackResult()
        figs = np.zeros((len(T), 5))
        for i, t in enumerate(T):
            u = self._step(t, frames[i])
            figs[i] = u[1:]
            out.append(self.q)
        out.errors_mm, out.axis_errors_rad, out.frame_errors_rad, out.sigma_min_mm_rad, out.damping_mm = figs.T.copy()
        out.tcp_mm = np.array([kinematics.forward_kinematics(self.arm, q).tcp_pose[:3, 3] for q in out])
        out.reason = self._why(out, T)
        out.ok = not out.reason
        if not out.ok:
            self._q6 = q6_before
        return out

    def _why(self, r: TrackResult, T: np.ndarray) -> str:
        """Why the path failed ("" when every target was met): what, where, and what to do about it."""
        pos_bad = r.errors_mm > self.tolerance_mm
        axis_bad = r.axis_errors_rad > self.axis_tolerance_rad if self.orientation != "position" else np.zeros(len(T), dtype=bool)
        bad = np.flatnonzero(pos_bad | axis_bad)
        if bad.size == 0:
            return ""
        i = int(bad[0])
        what = []
        if pos_bad.any():
            what.append(f"the TCP is {r.errors_mm.max():.3f} mm from its target (limit {self.tolerance_mm:g} mm)")
        if axis_bad.any():
            what.append(
                f"the tool axis {math.degrees(r.axis_errors_rad.max()):.2f} deg from the planned one "
                f"(limit {math.degrees(self.axis_tolerance_rad):g} deg)"
            )
        near = " (near a singular pose: the update was damped)" if float(r.damping_mm[bad].max()) > 1e-3 else ""
        return (
            f"target {i + 1} of {len(T)} at ({T[i, 0]:.2f}, {T[i, 1]:.2f}, {T[i, 2]:.2f}) mm (model frame) is out of reach of "
            f"the last {N_TOOL_SECTIONS} sections{near}: at worst {' and '.join(what)}; the IK is back where the path "
            "started: machine from a stand-off planned for this cut (plan_path ... for=blend checks it), or plan the "
            "tool frame with cut_frame"
        )
