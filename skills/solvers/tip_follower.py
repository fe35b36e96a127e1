"""Tip-following (paper V.A): the body follows the path the tip has taken as the drum feeds it.

For every step of the tip along the path the drum feeds the same distance, and a least-squares
problem finds the configuration that puts the tip on the path, keeps the body on the path it has
taken (follow-the-leader) and stays close to the previous configuration, within the joint limits,
warm-started from it.

Insertion model (``docs/solvers.md``): at feed f the arm's arc length ``s < L - f`` is behind the
guide exit, straight along -x (world point = FK point - (L - f) e_x); sections wholly behind stay
at q = 0. An optional exit transform T (``skills.models.drum.exit_transform``) maps the arm's ideal
centreline to its true one: world = T (FK - (L - f) e_x).

Objective, with r the stacked residuals (all in mm)::

    w_tip (tip(q) - path(f))                       tip error
    sqrt(w_i) (P_i(q) - path(s_i - (L - f)))       body drift, i over the backbone's segment ends
    w_reg (q - q_prev)                             closeness to the previous step

where ``path(sigma)`` for sigma < 0 is the guide line behind the exit (so the section straddling
the exit stays straight inside the guide). The body term pairs each body point with the path
point at the same arc length behind the tip, which is smooth and bounds the paper's drift (the
distance to the *closest* body point), which is what each step reports.

Solver: one symbolic problem per robot; two Gauss-Newton (Levenberg-damped) iterations with a
Cholesky solve and projection onto the joint limits, unrolled into one CasADi Function and
compiled to C once per robot file (``skills.models.codegen``). The changing set of sections that are
out of the guide is a 0/1 mask parameter, so nothing is rebuilt per step. If the fast step has
not converged after a few calls it falls back to IPOPT on the same residuals.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from functools import lru_cache
from typing import Any

import casadi as ca
import numpy as np

from skills.models import insertion, kinematics
from skills.models.arm import Arm
from skills.models.codegen import evaluator
from skills.models.paths import PathSpec, arc_lengths

__all__ = ["FollowStep", "TipFollower", "path_from_configuration", "drift_mm", "body_world"]

ExitTransform = np.ndarray | Callable[[float], np.ndarray] | None


@dataclass
class FollowStep:
    """One tip-following step.

    Attributes:
        insertion_mm: feed (length out of the guide exit), mm; the tip's target is the path
            point at this arc length.
        q: (12, 2) configuration, rad.
        tip_mm: (3,) tip position (base frame, with the exit transform), mm.
        drift_mm: the paper's drift: max over path points up to the insertion of the distance
            to the closest point of the body, mm.
        tip_error_mm: distance of the tip from its target, mm.
        solve_ms: wall time of the optimisation, ms.
        ok: the step reached the target within the follower's tolerances.
        reason: why not, naming the step, when ``ok`` is False.
        backbone_mm: (481, 3) body in the base frame, mm.
        target_mm: (3,) the tip's target, mm.
        iterations: Gauss-Newton iterations used.
        fallback: True when IPOPT had to finish the step.
    """

    insertion_mm: float
    q: np.ndarray
    tip_mm: np.ndarray
    drift_mm: float
    tip_error_mm: float
    solve_ms: float
    ok: bool
    reason: str = ""
    backbone_mm: np.ndarray | None = field(default=None, repr=False)
    target_mm: np.ndarray | None = field(default=None, repr=False)
    iterations: int = 0
    fallback: bool = False

    def as_dict(self, backbone: bool = True) -> dict[str, Any]:
        """A JSON-ready dict (lists of floats)."""
        d: dict[str, Any] = {
            "insertion_mm": float(self.insertion_mm),
            "q": np.asarray(self.q).tolist(),
            "tip_mm": np.asarray(self.tip_mm).tolist(),
            "drift_mm": float(self.drift_mm),
            "tip_error_mm": float(self.tip_error_mm),
            "solve_ms": float(self.solve_ms),
            "ok": bool(self.ok),
            "reason": self.reason,
        }
        if backbone and self.backbone_mm is not None:
            d["backbone_mm"] = np.asarray(self.backbone_mm).tolist()
        return d


# ----------------------------------------------------------------------------- symbolic problem


def _chol(A: ca.SX) -> ca.SX:
    """Lower Cholesky factor of a symmetric positive definite SX matrix (unrolled)."""
    n = A.shape[0]
    L: list[list[Any]] = [[0.0] * n for _ in range(n)]
    for j in range(n):
        s = A[j, j]
        for k in range(j):
            s = s - L[j][k] * L[j][k]
        d = ca.sqrt(s)
        L[j][j] = d
        for i in range(j + 1, n):
            t = A[i, j]
            for k in range(j):
                t = t - L[i][k] * L[j][k]
            L[i][j] = t / d
    return ca.vertcat(*[ca.horzcat(*row) for row in L])


def _chol_back(L: ca.SX, b: ca.SX) -> ca.SX:
    """Solve (L L^T) x = b by forward and back substitution (unrolled)."""
    n = L.shape[0]
    y: list[Any] = [None] * n
    for i in range(n):
        t = b[i]
        for k in range(i):
            t = t - L[i, k] * y[k]
        y[i] = t / L[i, i]
    x: list[Any] = [None] * n
    for i in reversed(range(n)):
        t = y[i]
        for k in range(i + 1, n):
            t = t - L[k, i] * x[k]
        x[i] = t / L[i, i]
    return ca.vertcat(*x)


@dataclass(frozen=True)
class _Weights:
    w_tip: float
    w_reg: float
    damping: float
    n_iter: int


class _Problem:
    """The symbolic tip-following problem of one arm, its compiled GN step and its IPOPT fallback."""

    def __init__(self, arm: Arm, wt: _Weights) -> None:
        self.arm = arm
        self.wt = wt
        idx, s = kinematics.backbone_layout(arm)
        self.layout_s = s
        self.n_bb = len(s)
        sel = np.arange(4, self.n_bb, 4)  # every segment end (the last one is the tip disk)
        self.sel = sel
        self.sel_s = s[sel]
        ds = np.diff(np.concatenate([[0.0], self.sel_s]))
        self.sel_w = ds / 10.0  # weight by the arc each point stands for
        n = arm.n_dof
        self.n = n
        self.m_sel = len(sel)
        self.lim = np.repeat(arm.joint_limits_rad, 2) * (1.0 - 1e-9)
        q = ca.SX.sym("q", n)
        npar = 1 + 12 + 3 * self.m_sel + self.m_sel + 3 + n + n
        P = ca.SX.sym("p", npar)
        self.npar = npar
        shift = P[0]
        R = ca.reshape(P[1:10], 3, 3)
        pT = P[10:13]
        o = 13
        tgt = ca.reshape(P[o : o + 3 * self.m_sel], 3, self.m_sel)
        o += 3 * self.m_sel
        w = P[o : o + self.m_sel]
        o += self.m_sel
        ptip = P[o : o + 3]
        o += 3
        qp = P[o : o + n]
        o += n
        m = P[o : o + n]
        Q = ca.reshape(q, 2, arm.n_sections).T
        points, _ends, _cols, ptip_fk = kinematics.chain(arm, Q, kinematics._CA)
        ex = ca.DM([1.0, 0.0, 0.0])

        def world(pt: Any) -> ca.SX:
            return R @ (ca.vertcat(*pt) - shift * ex) + pT

        Psel = ca.horzcat(*[world(points[int(i)]) for i in sel])
        tipw = world(ptip_fk)
        r_tip = wt.w_tip * (tipw - ptip)
        r_body = ca.reshape((Psel - tgt) * ca.repmat(ca.sqrt(w).T, 3, 1), -1, 1)
        r_reg = wt.w_reg * m * (q - qp)
        r = ca.vertcat(r_tip, r_body, r_reg)
        self.residual = ca.Function("tf_res", [q, P], [r])
        J = ca.jacobian(r, q)
        A = J.T @ J + wt.damping * ca.SX.eye(n)
        g = J.T @ r
        Am = A * (m @ m.T) + ca.diag(1 - m)
        Lf = _chol(Am)
        dq = -_chol_back(Lf, m * g)
        lim = ca.DM(self.lim)
        qn = m * ca.fmin(ca.fmax(q + dq, -lim), lim)
        cost = 0.5 * ca.sumsqr(r)
        # chord iterations: fresh residuals, the first iteration's Jacobian and factor
        Js = ca.SX.sym("J", J.shape[0], n)
        Ls = ca.SX.sym("L", n, n)
        dqc = -_chol_back(Ls, m * (Js.T @ r))
        qc = m * ca.fmin(ca.fmax(q + dqc, -lim), lim)
        chord = ca.Function("tf_gn_chord", [q, P, Js, Ls], [qc, cost, ca.mmax(ca.fabs(qc - q))])
        bb = ca.vertcat(*[world(pt).T for pt in points])
        body = ca.Function("tf_body", [q, P], [bb, tipw])
        self.n_chord = wt.n_iter
        tag = _arm_tag(arm)
        self.full = ca.Function(f"tf_full_{tag}", [q, P], [qn, J, Lf], ["q", "p"], ["q_next", "J", "L"])
        qm = ca.MX.sym("q", n)
        Pm = ca.MX.sym("p", npar)
        Jm = ca.MX.sym("J", J.shape[0], n)
        Lm = ca.MX.sym("L", n, n)
        qi: Any = qm
        cst: Any = None
        dqn: Any = None
        for _ in range(self.n_chord):
            qi, cst, dqn = chord(qi, Pm, Jm, Lm)
        bbm, tipm = body(qi, Pm)
        self.chords = ca.Function(
            f"tf_chord{self.n_chord}_{tag}",
            [qm, Pm, Jm, Lm],
            [qi, cst, dqn, tipm, bbm],
            ["q", "p", "J", "L"],
            ["q_next", "cost", "dq", "tip", "backbone"],
        )
        self.fast_full = evaluator(self.full)  # compiled C, or CasADi's VM until it is (same results)
        self.fast_chords = evaluator(self.chords)
        self._q_sym, self._P_sym, self._r = q, P, r
        self._ipopt: Any = None

    def gn(self, q: np.ndarray, P: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """One Gauss-Newton iteration: (q_next, J, Cholesky factor L of the masked normal matrix)."""
        qn, J, L = self.fast_full(q, P)
        return qn.reshape(-1), J, L

    def chord(self, q: np.ndarray, P: np.ndarray, J: np.ndarray, L: np.ndarray) -> tuple[np.ndarray, float, float, np.ndarray, np.ndarray]:
        """``n_chord`` chord iterations with a given J and L: (q_next, cost, last |dq|_inf, tip, backbone)."""
        qn, c, d, tip, bb = self.fast_chords(q, P, J, L)
        return qn.reshape(-1), float(c.reshape(-1)[0]), float(d.reshape(-1)[0]), tip.reshape(-1), bb

    def ipopt(self, q0: np.ndarray, P: np.ndarray, mask: np.ndarray) -> tuple[np.ndarray, bool]:
        """The robust fallback: IPOPT (exact Hessian) on the same residuals, box-bounded."""
        if self._ipopt is None:
            nlp = {"x": self._q_sym, "p": self._P_sym, "f": 0.5 * ca.sumsqr(self._r)}
            opts: dict[str, Any] = {
                "ipopt.print_level": 0,
                "print_time": False,
                "ipopt.sb": "yes",
                "ipopt.tol": 1e-10,
                "ipopt.max_iter": 200,
            }
            self._ipopt = ca.nlpsol("tf_fallback", "ipopt", nlp, opts)
        ub = self.lim * mask
        sol = self._ipopt(x0=np.clip(q0, -ub, ub), p=P, lbx=-ub, ubx=ub)
        ok = bool(self._ipopt.stats().get("success", False))
        return np.asarray(sol["x"]).reshape(-1), ok


def _arm_tag(arm: Arm) -> str:
    import hashlib

    key = repr((arm.sections, arm.end_effector.length_mm)).encode()
    return hashlib.sha1(key).hexdigest()[:8]


@lru_cache(maxsize=8)
def _problem(arm: Arm, wt: _Weights) -> _Problem:
    return _Problem(arm, wt)


# ----------------------------------------------------------------------------- geometry helpers


def body_world(arm: Arm, q: np.ndarray, feed_mm: float, exit_T: np.ndarray | None = None) -> np.ndarray:
    """The backbone (481, 3) in the base frame at a feed, with the exit transform ``exit_T`` (None: none).

    The insertion model (:func:`skills.models.insertion.backbone_base`) with this solver's own exit transform.
    """
    return insertion.backbone_base(arm, q, feed_mm, exit_error=False if exit_T is None else np.asarray(exit_T, dtype=float))


def drift_mm(path_pts: np.ndarray, backbone: np.ndarray, corr_idx: np.ndarray | None = None, window: int = 16) -> tuple[float, np.ndarray]:
    """The paper's drift: for each path point the distance to the closest point of the body polyline.

    Args:
        path_pts: (M, 3) path points (up to the current insertion).
        backbone: (N, 3) body polyline.
        corr_idx: optional (M,) backbone index where each path point's closest point is expected
            (its arc-length correspondent); the search then covers ``window`` segments either
            side, which holds the closest point unless the path returns close to itself.
            None searches every segment.
        window: half width of the search, in segments.

    Returns:
        (max distance, (M,) distances), mm.
    """
    P = np.asarray(path_pts, dtype=float)
    if P.size == 0:
        return 0.0, np.zeros(0)
    a = backbone[:-1]
    d = backbone[1:] - backbone[:-1]
    nseg = len(a)
    if corr_idx is None:
        cand = np.broadcast_to(np.arange(nseg), (len(P), nseg))
    else:
        cand = np.clip(np.asarray(corr_idx)[:, None] + np.arange(-window, window + 1)[None, :], 0, nseg - 1)
    A = a[cand]
    D = d[cand]
    rel = P[:, None, :] - A
    dd = np.einsum("ijk,ijk->ij", D, D)
    t = np.clip(np.einsum("ijk,ijk->ij", rel, D) / np.maximum(dd, 1e-300), 0.0, 1.0)
    diff = rel - t[..., None] * D
    dist = np.sqrt(np.einsum("ijk,ijk->ij", diff, diff)).min(axis=1)
    return float(dist.max()), dist


def path_from_configuration(arm: Arm, q_final: np.ndarray, feed_mm: float | None = None) -> PathSpec:
    """The path traced by a desired final configuration's shape (paper V.A, first trajectory kind).

    The body of ``q_final`` at ``feed_mm`` (default the whole arm out) from the guide exit to the
    tip, as a dense polyline. Following it with tip-following ends in that shape.
    """
    f = arm.total_length_mm if feed_mm is None else float(feed_mm)
    bb = body_world(arm, np.asarray(q_final, dtype=float).reshape(arm.n_sections, 2), f)
    _idx, s = kinematics.backbone_layout(arm)
    sig = s - (arm.total_length_mm - f)
    keep = sig > 1e-9
    pts = np.vstack([np.zeros(3), bb[keep]])
    # densify to ~0.5 mm so interpolation along it is exact enough
    sg = arc_lengths(pts)
    n = max(int(math.ceil(sg[-1] / 0.5)), 1)
    ss = np.linspace(0.0, sg[-1], n + 1)
    dense = np.stack([np.interp(ss, sg, pts[:, i]) for i in range(3)], axis=-1)
    return PathSpec(dense, arc_lengths(dense), "configuration")


# ----------------------------------------------------------------------------- the follower


class TipFollower:
    """Tip-following over a path, as a whole plan or one step at a time (a FIFO of poses).

    Args:
        arm: the robot.
        step_mm: feed per step, mm.
        w_tip: weight of the tip error (against the body's drift, weight ~ arc/10 mm per point).
        w_reg: weight of the change from the previous configuration, mm/rad.
        tip_tolerance_mm: a step whose tip error exceeds this is not ok.
        drift_limit_mm: a step whose drift exceeds this is not ok.
        exit_transform: the coil's exit error: a 4x4, or a function of feed -> 4x4
            (e.g. ``lambda f: skills.models.drum.exit_transform(arm, f)``), or None for none.
        n_iter: chord iterations per compiled call (fresh residuals with a Gauss-Newton
            iteration's Jacobian and Cholesky factor, kept across steps while they converge).
        max_calls: fresh Gauss-Newton iterations per step before the IPOPT fallback.
        tol_dq_rad: convergence test on the last Gauss-Newton step (1e-5 rad moves the tip
            by at most ~0.01 mm).
        predict: warm start by extrapolating the last change of q (0 = previous q only).
        refresh_rad: a step reuses the last Gauss-Newton Jacobian while q is within this of
            where it was computed (chord iterations converge to within O(|dJ| |r|) of the
            Gauss-Newton point, so it is kept close).

    Use :meth:`plan` for a whole path, or :meth:`start` then :meth:`next` (or iterate) to
    consume poses as they are produced; :meth:`extend_straight` appends a straight length from
    the current tip (endoscope mode).
    """

    def __init__(
        self,
        arm: Arm,
        step_mm: float = 2.0,
        *,
        w_tip: float = 30.0,
        w_reg: float = 30.0,
        tip_tolerance_mm: float = 0.5,
        drift_limit_mm: float = 15.0,
        exit_transform: ExitTransform = None,
        n_iter: int = 3,
        max_calls: int = 4,
        tol_dq_rad: float = 1e-5,
        predict: float = 1.0,
        refresh_rad: float = 2e-2,
    ) -> None:
        if not (step_mm > 0 and math.isfinite(step_mm)):
            raise ValueError(f"step_mm must be a positive number, got {step_mm!r}")
        self.arm = arm
        self.step_mm = float(step_mm)
        self.tip_tolerance_mm = float(tip_tolerance_mm)
        self.drift_limit_mm = float(drift_limit_mm)
        self.exit_transform = exit_transform
        self.max_calls = int(max_calls)
        self.tol_dq_rad = float(tol_dq_rad)
        self.problem = _problem(arm, _Weights(float(w_tip), float(w_reg), 1e-3, int(n_iter)))
        self._L = arm.total_length_mm
        self._sec_end = arm.section_starts_mm + arm.section_lengths_mm
        self._pts = np.zeros((1, 3))
        self._sig = np.zeros(1)
        self._drift_pts = np.zeros((0, 3))
        self._drift_sig = np.zeros(0)
        self._q = arm.zero_q().reshape(-1)
        self._q_before: np.ndarray | None = None
        self._JL: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None = None
        self.refresh_rad = float(refresh_rad)
        self.predict = float(predict)
        self._feed = 0.0
        self._done = True
        self._failed = False
        self.steps_taken = 0

    # ---------------------------------------------------------------- state
    @property
    def q(self) -> np.ndarray:
        """The current configuration (12, 2)."""
        return self._q.reshape(self.arm.n_sections, 2).copy()

    @property
    def feed_mm(self) -> float:
        """The current insertion (feed), mm."""
        return self._feed

    @property
    def path_length_mm(self) -> float:
        """Length of the path known so far, mm."""
        return float(self._sig[-1])

    @property
    def done(self) -> bool:
        """True when the path is consumed, or a step failed."""
        return self._done

    def _exit_T(self, feed: float) -> np.ndarray:
        et = self.exit_transform
        if et is None:
            return np.eye(4)
        if callable(et):
            return np.asarray(et(feed), dtype=float)
        return np.asarray(et, dtype=float)

    def start(self, path: Any = None, q0: Any = None, feed0_mm: float = 0.0) -> None:
        """Begin following ``path`` from configuration ``q0`` at insertion ``feed0_mm``.

        Args:
            path: a :class:`PathSpec`, an (N, 3) array of points from the exit (a polyline), or
                None: the path so far is the current body's shape (then extend it with
                :meth:`extend_straight`).
            q0: (12, 2) current configuration (default straight).
            feed0_mm: current insertion; the path must already contain it.
        """
        arm = self.arm
        q = arm.zero_q() if q0 is None else np.asarray(q0, dtype=float).reshape(arm.n_sections, 2)
        f0 = float(feed0_mm)
        if not (math.isfinite(f0) and 0.0 <= f0 <= self._L):
            raise ValueError(f"feed0_mm must be within [0, {self._L:g}] mm, got {feed0_mm!r}")
        if path is None:
            spec = path_from_configuration(arm, q, f0) if f0 > 0 else PathSpec(np.zeros((1, 3)), np.zeros(1), "exit")
            pts, sig = spec.dense_mm, spec.sigma_mm
        elif isinstance(path, PathSpec):
            pts, sig = path.dense_mm, path.sigma_mm
        else:
            pts = np.asarray(path, dtype=float)
            if pts.ndim != 2 or pts.shape[1] != 3 or len(pts) < 1 or not np.isfinite(pts).all():
                raise ValueError("path points must be a finite (N, 3) array")
            if np.linalg.norm(pts[0]) > 1e-6:
                pts = np.vstack([np.zeros(3), pts])
            sig = arc_lengths(pts)
        self._pts, self._sig = np.array(pts, dtype=float), np.array(sig, dtype=float)
        mask = self._mask(f0)
        self._q = q.reshape(-1) * mask
        self._q_before = None
        self._feed = f0
        self._drift_sig = np.unique(np.append(np.arange(0.0, f0, self.step_mm), f0))
        self._drift_pts = self._at(self._drift_sig)
        self._done = self.path_length_mm <= f0 + 1e-9
        self._failed = False
        self.steps_taken = 0

    def extend_straight(self, heading: Any, length_mm: float) -> None:
        """Endoscope mode: append a straight path of ``length_mm`` along ``heading`` from the path's end.

        Once the path so far is consumed its end is the current tip's target.
        """
        h = np.asarray(heading, dtype=float).reshape(-1)
        if h.shape != (3,) or not np.isfinite(h).all() or np.linalg.norm(h) < 1e-12:
            raise ValueError(f"heading must be a non-zero 3-vector, got {heading!r}")
        if not (math.isfinite(length_mm) and length_mm > 0):
            raise ValueError(f"length_mm must be > 0, got {length_mm!r}")
        h = h / np.linalg.norm(h)
        n = max(int(math.ceil(length_mm / 0.5)), 1)
        u = np.arange(1, n + 1) * (length_mm / n)
        new = self._pts[-1] + u[:, None] * h
        self._pts = np.vstack([self._pts, new])
        self._sig = np.concatenate([self._sig, self._sig[-1] + u])
        if not self._failed:
            self._done = False

    # ---------------------------------------------------------------- stepping
    def _at(self, sigma: np.ndarray) -> np.ndarray:
        s = np.asarray(sigma, dtype=float)
        return np.stack([np.interp(s, self._sig, self._pts[:, i]) for i in range(3)], axis=-1)

    def _mask(self, feed: float) -> np.ndarray:
        active = self._sec_end > self._L - feed + 1e-9
        return np.repeat(active.astype(float), 2)

    def _params(self, feed: float, T: np.ndarray, qprev: np.ndarray, mask: np.ndarray, tip_target: np.ndarray) -> np.ndarray:
        pb = self.problem
        shift = self._L - feed
        sig = pb.sel_s - shift
        tgt = np.empty((pb.m_sel, 3))
        behind = sig < 0
        tgt[behind] = sig[behind, None] * T[:3, 0] + T[:3, 3]
        tgt[~behind] = self._at(sig[~behind])
        return np.concatenate(
            [[shift], T[:3, :3].reshape(-1, order="F"), T[:3, 3], tgt.T.reshape(-1, order="F"), pb.sel_w, tip_target, qprev, mask]
        )

    def solve_at(
        self, feed_mm: float, tip_target: np.ndarray, q_warm: np.ndarray, q_prev: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, int, bool, bool]:
        """Solve one step: (q, tip, backbone, iterations, converged, used_fallback)."""
        pb = self.problem
        T = self._exit_T(feed_mm)
        mask = self._mask(feed_mm)
        P = self._params(feed_mm, T, q_prev * mask, mask, tip_target)
        q = q_warm * mask
        iters = 0
        converged = False
        tip = bb = None
        # the Jacobian and factor of an earlier step are reused while the active set is the
        # same and the chord iterations converge with them; otherwise a fresh GN iteration
        fresh = self._JL is None or not np.array_equal(self._JL[2], mask) or np.abs(q - self._JL[3]).max() > self.refresh_rad
        for _ in range(self.max_calls):
            if fresh:
                q0 = q
                q, J, L = pb.gn(q, P)
                self._JL = (J, L, mask, q0)
                iters += 1
            assert self._JL is not None
            J, L, _m, _q = self._JL
            q, _cost, dq, tip, bb = pb.chord(q, P, J, L)
            iters += pb.n_chord
            if dq < self.tol_dq_rad:
                converged = True
                break
            fresh = True
        used_fb = False
        if not converged:
            qf, ok = pb.ipopt(q, P, mask)
            used_fb = True
            if ok:
                q, J, L = pb.gn(qf, P)
                self._JL = (J, L, mask, qf)
                q, _cost, dq, tip, bb = pb.chord(q, P, J, L)
                converged = True
        assert tip is not None and bb is not None
        return q, tip, bb, iters, converged, used_fb

    def _one(self, feed: float) -> FollowStep:
        t0 = time.perf_counter()
        target = self._at(np.array([feed]))[0]
        warm = self._q + self.predict * (self._q - self._q_before) if self._q_before is not None else self._q
        lim = self.problem.lim
        warm = np.clip(warm, -lim, lim)
        q, tip, bb, iters, conv, fb = self.solve_at(feed, target, warm, self._q)
        solve_ms = 1e3 * (time.perf_counter() - t0)
        tip_err = float(np.linalg.norm(tip - target))
        # drift over the path points up to this insertion
        self._drift_sig = np.append(self._drift_sig, feed)
        self._drift_pts = np.vstack([self._drift_pts, target[None, :]])
        corr = np.searchsorted(self.problem.layout_s, self._drift_sig + (self._L - feed)) - 1
        drift, _ = drift_mm(self._drift_pts, bb, corr)
        ok, reason = True, ""
        k = self.steps_taken + 1
        qq = q.reshape(self.arm.n_sections, 2)
        at_lim = np.abs(qq) >= np.repeat(self.arm.joint_limits_rad[:, None], 2, 1) * 0.9
        if tip_err > self.tip_tolerance_mm:
            ok = False
            if at_lim.any():
                sec = int(np.argwhere(at_lim)[0][0])
                lim_deg = math.degrees(self.arm.joint_limits_rad[sec])
                reason = f"step {k} (insertion {feed:.1f} mm): the path needs section {sec + 1} to bend to its {lim_deg:.0f} deg limit and beyond (tip error {tip_err:.2f} mm)"
            elif not conv:
                reason = f"step {k} (insertion {feed:.1f} mm): the solver did not converge (tip error {tip_err:.2f} mm)"
            else:
                reason = f"step {k} (insertion {feed:.1f} mm): tip error {tip_err:.2f} mm exceeds {self.tip_tolerance_mm:g} mm: a bend the sections cannot take"
        elif drift > self.drift_limit_mm:
            ok = False
            reason = f"step {k} (insertion {feed:.1f} mm): drift {drift:.2f} mm exceeds the {self.drift_limit_mm:g} mm limit"
        return FollowStep(feed, qq.copy(), tip, drift, tip_err, solve_ms, ok, reason, bb, target, iters, fb)

    def next(self) -> FollowStep | None:
        """The next step's pose, or None when the path is consumed (or a step has failed)."""
        if self._done:
            return None
        end = self.path_length_mm
        feed = min(self._feed + self.step_mm, end)
        if end - feed < 1e-6 * self.step_mm:
            feed = end
        k = self.steps_taken + 1
        if feed > self._L + 1e-9:
            self._done = self._failed = True
            self.steps_taken = k
            return FollowStep(
                feed,
                self.q,
                self._at(np.array([self._feed]))[0],
                float("nan"),
                float("nan"),
                0.0,
                False,
                f"step {k} (insertion {feed:.1f} mm): beyond the arm's length ({self._L:g} mm; the path is {end:.1f} mm)",
            )
        st = self._one(feed)
        self.steps_taken = k
        if st.ok:
            self._q_before = self._q
            self._q = st.q.reshape(-1).copy()
            self._feed = feed
            if feed >= end:
                self._done = True
        else:
            self._done = self._failed = True
            self._drift_pts = self._drift_pts[:-1]
            self._drift_sig = self._drift_sig[:-1]
        return st

    def __iter__(self) -> Iterator[FollowStep]:
        while True:
            st = self.next()
            if st is None:
                return
            yield st

    def plan(self, path_points_mm: Any, q0: Any = None, feed0_mm: float = 0.0) -> list[FollowStep]:
        """Follow a whole path; the list ends early with a failed step if the path cannot be followed."""
        self.start(path_points_mm, q0, feed0_mm)
        return list(self)

    def follow_feeds(self, feeds_mm: np.ndarray, q0: Any, path: Any) -> Iterator[FollowStep]:
        """Follow-the-leader at an arbitrary sequence of feeds (e.g. decreasing, for retract).

        The tip's target at feed f is the path point at arc length f; drift is measured over
        the path points up to f.
        """
        self.start(path, q0, float(feeds_mm[0]))
        self._done = False
        for f in feeds_mm[1:]:
            f = float(f)
            k = self.steps_taken + 1
            keep = self._drift_sig <= f + 1e-9
            self._drift_sig = self._drift_sig[keep]
            self._drift_pts = self._drift_pts[keep]
            if self._drift_sig.size and self._drift_sig[-1] >= f - 1e-9:
                self._drift_sig = self._drift_sig[:-1]
                self._drift_pts = self._drift_pts[:-1]
            st = self._one(f)
            self.steps_taken = k
            yield st
            if not st.ok:
                return
            self._q_before = self._q
            self._q = st.q.reshape(-1).copy()
            self._feed = f
