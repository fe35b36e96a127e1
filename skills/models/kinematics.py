"""Forward kinematics of the real twin-pivot chain, for numpy and for CasADi from one definition.

Frames and conventions are in ``docs/frames.md``. In short: the base frame has its origin
where the arm leaves the guide, +x along the exit direction, +z up; all positions are in mm.
A configuration ``q`` has shape (12, 2): per section (base first) the total bending
(beta1, beta2) in rad about its first and second joint axes. Each section is ``n`` segments
of [gap 1, disk, gap 2, disk]; gap 1 bends by beta1/n toward the section's local +z, gap 2
by beta2/n toward its local +y.

A compliant joint of free length ``l_j`` bent by ``phi`` is a circular arc of radius
``l_j/phi``. Its end frame is exactly that of two straight pieces of length
``a = (l_j/phi) tan(phi/2)`` meeting at a pivot (the tangent construction), which is also
the geometry behind the paper's cable equations (1)-(2). So the backbone polyline through
every pivot and every disk face is the exact centreline of the chain at the disks.

:func:`chain` is written once against an array namespace: with numpy it evaluates, with
CasADi SX it builds the symbolic expressions that the solvers differentiate. The fast
numerical path (:func:`forward_kinematics`) evaluates a CasADi Function built from the same
definition, once per arm.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass
from functools import lru_cache
from typing import Any

import casadi as ca
import numpy as np

from skills.models.arm import Arm
from skills.models.codegen import Compiled, evaluator

__all__ = [
    "FK",
    "forward_kinematics",
    "forward_kinematics_reference",
    "tip_jacobian",
    "chain",
    "fk_function",
    "jacobian_function",
    "jacobian_function_ad",
    "jacobian_generic",
    "half_tan_ratio_dphi",
    "half_tan_ratio",
    "q_from_bend",
    "bend_from_q",
    "backbone_layout",
    "FlatEval",
    "FastEval",
]


@dataclass(frozen=True)
class FK:
    """Result of forward kinematics (all positions in mm, base frame).

    Attributes:
        tip_pose: 4x4 pose of the tip disk's distal face.
        section_frames: (12, 4, 4) pose of each section's tip disk (distal face).
        backbone_mm: (N, 3) centreline points from the base to the tip: the base, then for
            every gap its pivot and for every disk its distal face.
        tcp_pose: 4x4 pose of the tool centre point (``end_effector.length_mm`` beyond the tip).
    """

    tip_pose: np.ndarray
    section_frames: np.ndarray
    backbone_mm: np.ndarray
    tcp_pose: np.ndarray


class _NP:
    """numpy namespace adapter for :func:`chain`."""

    sin = staticmethod(np.sin)
    cos = staticmethod(np.cos)

    @staticmethod
    def where(c: Any, a: Any, b: Any) -> Any:
        return np.where(c, a, b)

    @staticmethod
    def fabs(x: Any) -> Any:
        return np.abs(x)

    @staticmethod
    def tan(x: Any) -> Any:
        return np.tan(x)


class _CA:
    """CasADi namespace adapter for :func:`chain`."""

    sin = staticmethod(ca.sin)
    cos = staticmethod(ca.cos)

    @staticmethod
    def where(c: Any, a: Any, b: Any) -> Any:
        return ca.if_else(c, a, b)

    @staticmethod
    def fabs(x: Any) -> Any:
        return ca.fabs(x)

    @staticmethod
    def tan(x: Any) -> Any:
        return ca.tan(x)


def half_tan_ratio(xp: Any, phi: Any) -> Any:
    """tan(phi/2) / (phi/2), smooth through phi = 0.

    Below |phi/2| = 0.2 it uses the Taylor series to order u^12 (error < 3e-13), where the
    closed form's derivatives are poor; above, the closed form.
    """
    u = 0.5 * phi
    u2 = u * u
    series = 1.0 + u2 * (
        1.0 / 3.0 + u2 * (2.0 / 15.0 + u2 * (17.0 / 315.0 + u2 * (62.0 / 2835.0 + u2 * (1382.0 / 155925.0 + u2 * (21844.0 / 6081075.0)))))
    )
    safe_u = xp.where(xp.fabs(u) < 0.2, 0.2 + 0.0 * u, u)
    closed = xp.tan(safe_u) / safe_u
    return xp.where(xp.fabs(u) < 0.2, series, closed)


def half_tan_ratio_dphi(xp: Any, phi: Any) -> Any:
    """d/dphi of :func:`half_tan_ratio`, smooth through phi = 0 (series below |phi/2| = 0.2)."""
    u = 0.5 * phi
    u2 = u * u
    series = u * (
        2.0 / 3.0
        + u2 * (8.0 / 15.0 + u2 * (102.0 / 315.0 + u2 * (496.0 / 2835.0 + u2 * (13820.0 / 155925.0 + u2 * (262128.0 / 6081075.0)))))
    )
    safe_u = xp.where(xp.fabs(u) < 0.2, 0.2 + 0.0 * u, u)
    c = xp.cos(safe_u)
    closed = (safe_u / (c * c) - xp.tan(safe_u)) / (safe_u * safe_u)
    return 0.5 * xp.where(xp.fabs(u) < 0.2, series, closed)


def backbone_layout(arm: Arm) -> tuple[np.ndarray, np.ndarray]:
    """Which section each backbone point belongs to, and its arc length from the base.

    Returns:
        section_index: (N,) int, -1 for the base point.
        arc_length_mm: (N,) arc length at straight configuration (pivots at gap centres).
    """
    idx = [-1]
    s = [0.0]
    acc = 0.0
    for k, sec in enumerate(arm.sections):
        for _ in range(sec.n_segments):
            for _gap in range(2):
                idx += [k, k]
                s += [acc + 0.5 * sec.joint_length_mm, acc + sec.joint_length_mm + sec.disk_thickness_mm]
                acc += sec.joint_length_mm + sec.disk_thickness_mm
    return np.array(idx), np.array(s)


def chain(
    arm: Arm, q: Any, xp: Any = _NP, base: tuple[Any, Any] | None = None, joints: list[Any] | None = None
) -> tuple[list[Any], list[Any], Any, Any]:
    """The twin-pivot chain, written once for numpy and CasADi.

    Args:
        arm: the robot.
        q: configuration indexable as ``q[k, 0]``, ``q[k, 1]`` (numpy (12, 2) or CasADi 12x2).
        xp: namespace adapter (``_NP`` or ``_CA``).
        base: optional (R, p) of the base, R as three column vectors and p a 3-vector.
        joints: if given, one record per joint is appended: (dof index 2k or 2k+1, pivot,
            rotation axis (world, signed so that the joint turns by +phi about it), x before
            the joint, x after it, da/dphi of its two pieces).

    Returns:
        (points, section_ends, R_tip_columns, p_tip): points are 3-vectors (list), section_ends
        a list of (columns, p) per section.
    """
    if base is None:
        cx, cy, cz = [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]
        p: Any = [0.0, 0.0, 0.0]
    else:
        (cx, cy, cz), p = base
    points = [p]
    ends = []

    def add(v: list[Any], w: list[Any], s: Any) -> list[Any]:
        return [v[0] + s * w[0], v[1] + s * w[1], v[2] + s * w[2]]

    def lin(a: Any, v: list[Any], b: Any, w: list[Any]) -> list[Any]:
        return [a * v[0] + b * w[0], a * v[1] + b * w[1], a * v[2] + b * w[2]]

    for k, sec in enumerate(arm.sections):
        n = sec.n_segments
        lj = sec.joint_length_mm
        ld = sec.disk_thickness_mm
        phi_a = q[k, 0] / n
        phi_b = q[k, 1] / n
        a_a = 0.5 * lj * half_tan_ratio(xp, phi_a)
        a_b = 0.5 * lj * half_tan_ratio(xp, phi_b)
        ca_, sa_ = xp.cos(phi_a), xp.sin(phi_a)
        cb_, sb_ = xp.cos(phi_b), xp.sin(phi_b)
        if joints is not None:
            da_a = 0.5 * lj * half_tan_ratio_dphi(xp, phi_a)
            da_b = 0.5 * lj * half_tan_ratio_dphi(xp, phi_b)
        for _ in range(n):
            # gap 1: bend toward local +z by phi_a (rotation about local y by -phi_a)
            p = add(p, cx, a_a)
            points.append(p)
            x_before = cx
            cx, cz = lin(ca_, cx, sa_, cz), lin(-sa_, cx, ca_, cz)
            if joints is not None:
                joints.append((2 * k, p, [-cy[0], -cy[1], -cy[2]], x_before, cx, da_a))
            p = add(p, cx, a_a + ld)
            points.append(p)
            # gap 2: bend toward local +y by phi_b (rotation about local z by +phi_b)
            p = add(p, cx, a_b)
            points.append(p)
            x_before = cx
            cx, cy = lin(cb_, cx, sb_, cy), lin(-sb_, cx, cb_, cy)
            if joints is not None:
                joints.append((2 * k + 1, p, cz, x_before, cx, da_b))
            p = add(p, cx, a_b + ld)
            points.append(p)
        ends.append(((cx, cy, cz), p))
    return points, ends, (cx, cy, cz), p


def _pose_np(cols: tuple[Any, Any, Any], p: Any) -> np.ndarray:
    T = np.eye(4)
    T[:3, 0], T[:3, 1], T[:3, 2] = cols
    T[:3, 3] = p
    return T


def _check_q(arm: Arm, q: Any) -> np.ndarray:
    qa = np.asarray(q, dtype=float)
    if qa.shape != (arm.n_sections, 2):
        if qa.size == arm.n_dof:
            qa = qa.reshape(arm.n_sections, 2)
        else:
            raise ValueError(f"q must have shape ({arm.n_sections}, 2), got {qa.shape}")
    return qa


def forward_kinematics_reference(arm: Arm, q: Any) -> FK:
    """Forward kinematics evaluated directly with numpy (slow; the reference)."""
    qa = _check_q(arm, q)
    points, ends, cols, p = chain(arm, qa, _NP)
    frames = np.array([_pose_np(c, e) for c, e in ends])
    tip = frames[-1]
    tcp = tip.copy()
    tcp[:3, 3] = tip[:3, 3] + arm.end_effector.length_mm * tip[:3, 0]
    return FK(tip_pose=tip, section_frames=frames, backbone_mm=np.array(points, dtype=float), tcp_pose=tcp)


def _sx_outputs(arm: Arm, qs: ca.SX) -> tuple[ca.SX, ca.SX, ca.SX]:
    Q = ca.reshape(qs, 2, arm.n_sections).T  # row k = (beta1, beta2) of section k
    points, ends, _cols, _p = chain(arm, Q, _CA)
    bb = ca.vertcat(*[ca.horzcat(*pt) for pt in points])
    frames = []
    for cols, e in ends:
        frames.append(ca.vertcat(*[cols[0][i] for i in range(3)], *[cols[1][i] for i in range(3)], *[cols[2][i] for i in range(3)], *e))
    F = ca.horzcat(*frames)  # 12 x n_sections: [x-col, y-col, z-col, p] per section
    tipcols, tipp = ends[-1]
    tip = ca.vertcat(*tipcols[0], *tipcols[1], *tipcols[2], *tipp)
    return F, bb, tip


@lru_cache(maxsize=8)
def fk_function(arm: Arm) -> ca.Function:
    """CasADi Function ``fk(q[24]) -> (frames 12x12, backbone Nx3, tip 12x1)``.

    ``q`` is section-major: ``q[2k], q[2k+1]`` are (beta1, beta2) of section k. A frame is
    12 numbers: the x, y and z axes (columns of R) then the position (mm).
    """
    qs = ca.SX.sym("q", arm.n_dof)
    F, bb, tip = _sx_outputs(arm, qs)
    return ca.Function("fk", [qs], [F, bb, tip], ["q"], ["frames", "backbone", "tip"])


def jacobian_generic(arm: Arm, q: Any, xp: Any = _NP, tcp: bool = False) -> list[list[Any]]:
    """The 6x24 tip (or TCP) Jacobian in closed form, for numpy and CasADi alike.

    Each joint of DoF i turns by dq_i / n about its axis at its pivot, and lengthens its two
    pieces by da/dphi dq_i / n (tangent construction), which carries everything distal along:
    ``v_i = sum_j (w_j x (p_end - p_j) + da/dphi (x_before_j + x_after_j)) / n`` and
    ``w_i = sum_j w_j / n``.

    Returns:
        6 rows of 24 expressions (rows v_x, v_y, v_z in mm/rad, w_x, w_y, w_z in rad/rad).
    """
    recs: list[Any] = []
    _points, _ends, (cx, _cy, _cz), p_end = chain(arm, q, xp, joints=recs)
    if tcp:
        p_end = [p_end[i] + arm.end_effector.length_mm * cx[i] for i in range(3)]
    cols: list[list[Any]] = [[0.0] * 6 for _ in range(arm.n_dof)]
    for dof, pv, w, xb, xa, da in recs:
        r = [p_end[0] - pv[0], p_end[1] - pv[1], p_end[2] - pv[2]]
        inv_n = 1.0 / arm.sections[dof // 2].n_segments
        v = [w[1] * r[2] - w[2] * r[1], w[2] * r[0] - w[0] * r[2], w[0] * r[1] - w[1] * r[0]]
        c = cols[dof]
        for i in range(3):
            c[i] = c[i] + inv_n * (v[i] + da * (xb[i] + xa[i]))
            c[3 + i] = c[3 + i] + inv_n * w[i]
    return [[cols[j][i] for j in range(arm.n_dof)] for i in range(6)]


@lru_cache(maxsize=8)
def jacobian_function(arm: Arm, tcp: bool = False) -> ca.Function:
    """CasADi Function ``jac(q[24]) -> J (6x24)``: rows (v_x, v_y, v_z) in mm/rad and
    (w_x, w_y, w_z) in rad/rad, base frame, of the tip (or the TCP).

    Built from the closed form (:func:`jacobian_generic`), which is equal to automatic
    differentiation of the chain and a fraction of its size (quick to compile).
    """
    qs = ca.SX.sym("q", arm.n_dof)
    Q = ca.reshape(qs, 2, arm.n_sections).T
    rows = jacobian_generic(arm, Q, _CA, tcp)
    J = ca.vertcat(*[ca.horzcat(*row) for row in rows])
    return ca.Function("tip_jac" if not tcp else "tcp_jac", [qs], [J], ["q"], ["J"])


def jacobian_function_ad(arm: Arm, tcp: bool = False) -> ca.Function:
    """The same Jacobian by CasADi's automatic differentiation of the chain (reference for tests)."""
    qs = ca.SX.sym("q", arm.n_dof)
    _F, _bb, tip = _sx_outputs(arm, qs)
    R = ca.horzcat(tip[0:3], tip[3:6], tip[6:9])
    p = tip[9:12]
    if tcp:
        p = p + arm.end_effector.length_mm * tip[0:3]
    Jv = ca.jacobian(p, qs)
    cols = []
    for i in range(arm.n_dof):
        dR = ca.horzcat(*[ca.jacobian(R[:, c], qs[i]) for c in range(3)])
        W = dR @ R.T
        cols.append(ca.vertcat(W[2, 1], W[0, 2], W[1, 0]))
    Jw = ca.horzcat(*cols)
    return ca.Function("tip_jac_ad" if not tcp else "tcp_jac_ad", [qs], [ca.vertcat(Jv, Jw)], ["q"], ["J"])


def _frames_to_np(Fm: np.ndarray) -> np.ndarray:
    n = Fm.shape[1]
    T = np.zeros((n, 4, 4))
    T[:, :3, 0] = Fm[0:3].T
    T[:, :3, 1] = Fm[3:6].T
    T[:, :3, 2] = Fm[6:9].T
    T[:, :3, 3] = Fm[9:12].T
    T[:, 3, 3] = 1.0
    return T


class FastEval:
    """Evaluate a Function of one vector input with the least Python overhead, thread-safely.

    With compiled code, the input is written straight into the library's buffer and the
    outputs come back as views of its output buffers, shaped like the Function's outputs
    (filled column-major): copy what you keep, the next call in the same thread overwrites
    them. Each thread gets its own buffers (the library is compiled and loaded once), since
    ctypes releases the GIL during the call. Until the library is there (compiling in the
    background on a first run, or no compiler) CasADi's VM is called, with the same results.
    """

    def __init__(self, f: ca.Function) -> None:
        self.function = f
        self.shapes = [f.size_out(i) for i in range(f.n_out())]
        self._ev = evaluator(f)
        self._tls = threading.local()

    @property
    def compiled(self) -> Compiled | None:
        """The compiled library in use (None while on CasADi's VM)."""
        return self._ev.compiled

    @compiled.setter
    def compiled(self, c: Compiled | None) -> None:
        """Use ``c`` from the next call on (None: CasADi's VM), in every thread."""
        self._ev.compiled = c
        self._tls = threading.local()

    def _state(self, c: Compiled) -> tuple[Any, ...]:
        c = Compiled(c.function, c.path)  # this thread's own buffers
        outs = [o.reshape(r, cc, order="F") for o, (r, cc) in zip(c._outs, self.shapes)]
        return (c, c._ins[0], outs, c._fn, (c._arg, c._res, c._iw, c._w, 0))

    def __call__(self, x: np.ndarray) -> list[np.ndarray]:
        st = getattr(self._tls, "state", None)
        if st is None:
            c = self._ev.compiled
            if c is None:
                return [np.asarray(o).reshape(sh) for o, sh in zip(self.function.call([ca.DM(np.asarray(x, dtype=float))]), self.shapes)]
            st = self._tls.state = self._state(c)
        _c, inp, outs, fn, args = st
        inp[:] = x
        if fn(*args) != 0:
            raise RuntimeError(f"{self.function.name()} failed")
        return outs


class FlatEval(FastEval):
    """:class:`FastEval` of a Function with one output, returned flat (column-major)."""

    def __call__(self, x: np.ndarray) -> np.ndarray:  # type: ignore[override]
        return super().__call__(x)[0].reshape(-1, order="F")


@lru_cache(maxsize=8)
def _fk_flat(arm: Arm) -> tuple[FlatEval, int, int]:
    """FK with outputs laid out for numpy: 12 row-major 4x4 frames, then the backbone row-major."""
    qs = ca.SX.sym("q", arm.n_dof)
    Q = ca.reshape(qs, 2, arm.n_sections).T
    points, ends, _cols, _p = chain(arm, Q, _CA)
    out: list[Any] = []
    for (cx, cy, cz), e in ends:
        for i in range(3):
            out += [cx[i], cy[i], cz[i], e[i]]
        out += [0.0, 0.0, 0.0, 1.0]
    for pt in points:
        out += list(pt)
    f = ca.Function("fk_flat", [qs], [ca.vertcat(*out)], ["q"], ["out"])
    return FlatEval(f), 16 * arm.n_sections, len(points)


@lru_cache(maxsize=8)
def _jac_flat(arm: Arm, tcp: bool) -> FlatEval:
    return FlatEval(jacobian_function(arm, tcp))


def forward_kinematics(arm: Arm, q: Any) -> FK:
    """Forward kinematics of the whole arm (fast path).

    Args:
        arm: the robot.
        q: (12, 2) bending angles, rad, base first.

    Returns:
        :class:`FK` with the tip pose, section frames and backbone (mm, base frame).
    """
    qa = _check_q(arm, q)
    ev, nf, npts = _fk_flat(arm)
    buf = ev(qa.reshape(-1)).copy()
    frames = buf[:nf].reshape(-1, 4, 4)
    tip = frames[-1]
    tcp = tip.copy()
    tcp[:3, 3] += arm.end_effector.length_mm * tip[:3, 0]
    return FK(tip_pose=tip, section_frames=frames, backbone_mm=buf[nf:].reshape(npts, 3), tcp_pose=tcp)


def tip_jacobian(arm: Arm, q: Any, tcp: bool = False) -> np.ndarray:
    """The 6x24 Jacobian of the tip (or TCP): linear rows in mm/rad, angular in rad/rad."""
    qa = _check_q(arm, q)
    return _jac_flat(arm, tcp)(qa.reshape(-1)).reshape(arm.n_dof, 6).T.copy()


def q_from_bend(beta_rad: Any, gamma_rad: Any) -> np.ndarray:
    """(beta1, beta2) from a section's bend angle beta and bending direction gamma.

    gamma is measured in the section's local y-z plane from +y toward +z, so gamma = 90 deg
    bends toward +z (pure beta1) and gamma = 0 toward +y (pure beta2).
    """
    b = np.asarray(beta_rad, dtype=float)
    g = np.asarray(gamma_rad, dtype=float)
    return np.stack([b * np.sin(g), b * np.cos(g)], axis=-1)


def bend_from_q(q: Any) -> tuple[np.ndarray, np.ndarray]:
    """Inverse of :func:`q_from_bend`: (beta, gamma) per section, rad."""
    qa = np.asarray(q, dtype=float)
    return np.hypot(qa[..., 0], qa[..., 1]), np.arctan2(qa[..., 0], qa[..., 1])
