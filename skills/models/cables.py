"""The 48 actuation cables: lengths, coupling, pair mismatch, the spool map and its inverse.

Numbering and signs are in ``docs/frames.md``. Section k (0-based, base first) has four
cables, attached to its tip disk and running back through every disk of sections 0..k to
the guide exit (so a proximal bend changes distal cables: coupling). Cable ``4k + j``:

- j = 0: hole at ``cable_angle + 90 deg`` (the +z side, shortened by beta1 > 0),
- j = 1: ``cable_angle + 270 deg`` (-z side),
- j = 2: ``cable_angle + 0 deg`` (+y side, shortened by beta2 > 0),
- j = 3: ``cable_angle + 180 deg`` (-y side).

Spool ``2k`` drives section k's (+z, -z) pair and spool ``2k + 1`` its (+y, -y) pair: turning
a spool by s mm pulls in the pair's first cable by s and pays out the second by s.

Geometry. A hole at angle theta on a disk of pitch radius rho sits at
``rho (cos theta, sin theta)`` in the disk's local (y, z). Its pitch radius is that of the
section the disk belongs to, ``r + dr * m`` with m the number of disks from that section's
tip disk (taper, paper eq. 7-9); the guide exit face continues section 1's taper by one
disk. Disks are rigid: inside a disk a cable runs along the hole (length = disk thickness).
A gap of free length ``l_j`` bent by ``phi`` relates its two faces by the tangent
construction of :mod:`skills.models.kinematics`: two pieces of ``a = (l_j/phi) tan(phi/2)`` along
the faces' normals meeting at the pivot. In the gap the cable follows each hole's axis out
of its face to the gap's bisector plane (where the two axes meet: the paper's model, which
its controller used), so a single gap with no taper has exactly the paper's eq. (1)-(2):

    l = 2 (eta - d) tan(phi / 2),  eta = l_j / phi,  d = the hole's offset toward the bend.

With taper the two holes' axes meet the bisector plane at two points a distance
``|drho| sqrt(1 + w^2 tan^2(phi/2))`` apart (w = the hole direction's component across the
pivot axis), crossed straight; to first order this is the paper's ``+- dr sin(beta/2)``
(eq. 4-8). A taut cable left free in the gap would take the chord instead, shorter by the
factor cos(phi/2) (0.3 % at the 9 deg per-joint limit); the paper's path is kept because it
is smooth through every bend (the chord's length passes through zero where the inner rim
of a 40 mm disk closes its 1.5 mm gap) and it is the model the paper validated.

Spools. A pair's two cables are not exactly complementary (their length changes do not
cancel): spool ``s = (dL_second - dL_first) / 2`` leaves both cables stretched by half the
pair mismatch ``dL_first + dL_second``, which the simulator turns into tension
(:mod:`skills.models.statics`). The spool map includes all coupling, so spools from
:func:`spool_positions` put every section where q asks, whatever the proximal sections do.

Calibration. A calibrated robot file's ``calibration.cable_lever_scale`` (per section and axis)
scales every cable's lever across that section's joints (``d1``, ``d2`` of :class:`CableGeometry`):
the gain of the spool map that calibration identifies where the holes' radii alone cannot say it
(``skills.models.arm.Calibration``). Uncalibrated, the geometry is the design's exactly.

Everything is written once (:func:`cable_lengths_generic`) for numpy and CasADi SX; the
fast path evaluates compiled C (via :mod:`skills.models.codegen`), with the Jacobian, so the
Newton inverses (:func:`q_from_spools`, :func:`q_from_cable_lengths`) cost tens of
microseconds warm-started.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache
from typing import Any

import casadi as ca
import numpy as np
from scipy.linalg.lapack import dgesv as _dgesv

from skills.models.arm import Arm
from skills.models.kinematics import _CA, _NP, FastEval, half_tan_ratio

__all__ = [
    "CableGeometry",
    "geometry",
    "hole_angles_rad",
    "cable_lengths",
    "cable_lengths_reference",
    "cable_lengths_generic",
    "straight_lengths_mm",
    "spool_positions",
    "spool_jacobian",
    "pair_mismatch_mm",
    "cable_stretch_mm",
    "q_from_spools",
    "q_from_cable_lengths",
    "ConvergenceError",
    "cable_function",
    "spool_function",
    "TOL_RAD",
]

#: convergence tolerance of the inverse maps, rad (largest Newton step at exit)
TOL_RAD = 1e-9

#: hole angle offsets of a section's cables j = 0..3, rad (added to the section's cable_angle)
_OFFSETS = (0.5 * math.pi, 1.5 * math.pi, 0.0, math.pi)


class ConvergenceError(ValueError):
    """The Newton inverse did not converge (spools or lengths out of the arm's reach)."""


@dataclass(frozen=True)
class CableGeometry:
    """Constant coefficients of the cable model of one arm (see the module docstring).

    For cable c and section j (zero where the cable does not pass section j):

    - ``d1[c, j]``: sum over the gap-1 joints of section j of the two holes' offsets toward
      +z (mm); ``d2`` likewise for gap 2 toward +y.
    - ``t1[c, j]``: sum over the gap-1 joints of |pitch radius change| across the gap (mm);
      ``t2`` for gap 2. ``w1[c] = sin(theta)``, ``w2[c] = cos(theta)``.
    - ``straight_mm[c]``: the cable's length in the model at straight q, from the guide exit
      face to its section's tip disk (mm).
    """

    section: np.ndarray  # (48,) section index of each cable
    angle_rad: np.ndarray  # (48,) hole angle theta in the disks' local (y, z)
    d1: np.ndarray
    d2: np.ndarray
    t1: np.ndarray
    t2: np.ndarray
    w1: np.ndarray
    w2: np.ndarray
    straight_mm: np.ndarray


def hole_angles_rad(arm: Arm) -> np.ndarray:
    """Angle of each cable's hole in the disks' local (y, z) plane, rad, shape (48,)."""
    return np.array([sec.cable_angle_rad + off for sec in arm.sections for off in _OFFSETS])


def _disk_radii(arm: Arm, j: int) -> tuple[list[float], list[float]]:
    """Pitch radii of the faces before and after each gap of section j (2n gaps)."""
    sec = arm.sections[j]
    n2 = 2 * sec.n_segments
    after = [sec.cable_radius_mm + sec.cable_radius_step_mm * (n2 - 1 - i) for i in range(n2)]
    # the face before the first gap: the guide exit face (continuing section 1's taper by one
    # disk), else the previous section's tip disk
    first = sec.cable_radius_mm + sec.cable_radius_step_mm * n2 if j == 0 else arm.sections[j - 1].cable_radius_mm
    before = [first, *after[:-1]]
    return before, after


@lru_cache(maxsize=16)
def geometry(arm: Arm) -> CableGeometry:
    """The constant coefficients of ``arm``'s cable model (cached per arm)."""
    ns = arm.n_sections
    nc = 4 * ns
    theta = hole_angles_rad(arm)
    sect = np.repeat(np.arange(ns), 4)
    w1, w2 = np.sin(theta), np.cos(theta)
    d1 = np.zeros((nc, ns))
    d2 = np.zeros((nc, ns))
    t1 = np.zeros((nc, ns))
    t2 = np.zeros((nc, ns))
    straight = np.zeros(nc)
    for j, sec in enumerate(arm.sections):
        before, after = _disk_radii(arm, j)
        b = np.array(before)
        a = np.array(after)
        s_sum1, s_sum2 = (b[0::2] + a[0::2]).sum(), (b[1::2] + a[1::2]).sum()
        s_dr1, s_dr2 = np.abs(b[0::2] - a[0::2]).sum(), np.abs(b[1::2] - a[1::2]).sum()
        passing = sect >= j
        d1[passing, j] = s_sum1 * w1[passing]
        d2[passing, j] = s_sum2 * w2[passing]
        t1[passing, j] = s_dr1
        t2[passing, j] = s_dr2
        n2 = 2 * sec.n_segments
        straight[passing] += n2 * (sec.joint_length_mm + sec.disk_thickness_mm) + s_dr1 + s_dr2
    if arm.calibration.cable_lever_scale:
        lever = arm.calibration.lever_scales(arm.n_dof)
        d1 = d1 * lever[0::2][None, :]
        d2 = d2 * lever[1::2][None, :]
    ro = [x.copy() for x in (sect, theta, d1, d2, t1, t2, w1, w2, straight)]
    for x in ro:
        x.setflags(write=False)
    return CableGeometry(*ro)


def straight_lengths_mm(arm: Arm) -> np.ndarray:
    """Model length of each cable at straight q, mm, shape (48,)."""
    return geometry(arm).straight_mm


def cable_lengths_generic(arm: Arm, q: Any, xp: Any = _NP) -> list[Any]:
    """Change of each of the 48 cable lengths from straight, written once for numpy and CasADi.

    Args:
        arm: the robot.
        q: indexable as ``q[k, 0]``, ``q[k, 1]`` (numpy (12, 2) or CasADi 12x2).
        xp: namespace adapter (``kinematics._NP`` or ``kinematics._CA``).

    Returns:
        48 expressions: length minus straight length, mm.
    """
    g = geometry(arm)
    out: list[Any] = [0.0] * (4 * arm.n_sections)
    for j, sec in enumerate(arm.sections):
        n = sec.n_segments
        lj = sec.joint_length_mm
        phi1 = q[j, 0] / n
        phi2 = q[j, 1] / n
        h1 = half_tan_ratio(xp, phi1)
        h2 = half_tan_ratio(xp, phi2)
        tan1 = 0.5 * phi1 * h1  # tan(phi/2), smooth
        tan2 = 0.5 * phi2 * h2
        axial = n * lj * (h1 - 1.0) + n * lj * (h2 - 1.0)  # n * (2a - l_j) for both gap types
        for c in range(4 * j, 4 * arm.n_sections):
            term = axial - g.d1[c, j] * tan1 - g.d2[c, j] * tan2
            if g.t1[c, j] > 0.0:
                term = term + g.t1[c, j] * ((1.0 + (g.w1[c] * tan1) ** 2) ** 0.5 - 1.0)
            if g.t2[c, j] > 0.0:
                term = term + g.t2[c, j] * ((1.0 + (g.w2[c] * tan2) ** 2) ** 0.5 - 1.0)
            out[c] = out[c] + term
    return out


def _check_q(arm: Arm, q: Any) -> np.ndarray:
    qa = np.asarray(q, dtype=float)
    if qa.shape != (arm.n_sections, 2):
        if qa.size == arm.n_dof:
            return qa.reshape(arm.n_sections, 2)
        raise ValueError(f"q must have shape ({arm.n_sections}, 2), got {qa.shape}")
    return qa


@lru_cache(maxsize=8)
def cable_function(arm: Arm) -> ca.Function:
    """CasADi Function ``cables(q[24]) -> (dL 48x1 mm, dL/dq 48x24 mm/rad)`` (section-major q)."""
    qs = ca.SX.sym("q", arm.n_dof)
    Q = ca.reshape(qs, 2, arm.n_sections).T
    dl = ca.vertcat(*cable_lengths_generic(arm, Q, _CA))
    return ca.Function("cables", [qs], [dl, ca.jacobian(dl, qs)], ["q"], ["dL", "J"])


@lru_cache(maxsize=8)
def spool_function(arm: Arm) -> ca.Function:
    """CasADi Function ``spools(q[24]) -> (s 24x1 mm, ds/dq 24x24 mm/rad, mismatch 24x1 mm)``."""
    qs = ca.SX.sym("q", arm.n_dof)
    Q = ca.reshape(qs, 2, arm.n_sections).T
    dl = cable_lengths_generic(arm, Q, _CA)
    s = ca.vertcat(*[0.5 * (dl[2 * p + 1] - dl[2 * p]) for p in range(arm.n_dof)])
    mm = ca.vertcat(*[dl[2 * p + 1] + dl[2 * p] for p in range(arm.n_dof)])
    return ca.Function("spools", [qs], [s, ca.jacobian(s, qs), mm], ["q"], ["s", "J", "mismatch"])


@lru_cache(maxsize=8)
def _cables_eval(arm: Arm) -> FastEval:
    return FastEval(cable_function(arm))


@lru_cache(maxsize=8)
def _spools_eval(arm: Arm) -> FastEval:
    return FastEval(spool_function(arm))


def cable_lengths(arm: Arm, q: Any) -> np.ndarray:
    """Length of each of the 48 cables, mm, from the guide exit face to its section's tip disk.

    Args:
        arm: the robot.
        q: (12, 2) bending angles, rad, base first.

    Returns:
        (48,) lengths (cable ``4k + j``, see the module docstring).
    """
    qa = _check_q(arm, q)
    dl = _cables_eval(arm)(qa.reshape(-1))[0]
    return geometry(arm).straight_mm + dl[:, 0]


def cable_lengths_reference(arm: Arm, q: Any) -> np.ndarray:
    """:func:`cable_lengths` evaluated directly with numpy from the generic definition (slow)."""
    qa = _check_q(arm, q)
    return geometry(arm).straight_mm + np.array(cable_lengths_generic(arm, qa, _NP), dtype=float)


def spool_positions(arm: Arm, q: Any) -> np.ndarray:
    """The 24 spool positions that put every section where q asks, mm (0 at straight q).

    Spool ``2k`` pulls section k's +z cable in by s and pays its -z cable out by s; spool
    ``2k + 1`` likewise for the +y/-y pair. All coupling is included: a proximal bend changes
    the distal spools so that the distal sections keep their shape.
    """
    qa = _check_q(arm, q)
    return _spools_eval(arm)(qa.reshape(-1))[0][:, 0].copy()


def spool_jacobian(arm: Arm, q: Any) -> np.ndarray:
    """d(spool_positions)/dq, mm/rad, shape (24, 24) (block lower triangular: coupling)."""
    qa = _check_q(arm, q)
    return _spools_eval(arm)(qa.reshape(-1))[1].copy()


def pair_mismatch_mm(arm: Arm, q: Any) -> np.ndarray:
    """Per spool pair: the sum of its two cables' lengths minus their straight sum, mm, (24,).

    With the spools at :func:`spool_positions`, each cable of the pair is stretched by half of
    this (positive: both tighter than at straight).
    """
    qa = _check_q(arm, q)
    return _spools_eval(arm)(qa.reshape(-1))[2][:, 0].copy()


def cable_stretch_mm(arm: Arm, q: Any, spools_mm: Any) -> np.ndarray:
    """How much longer each cable's path is than the cable the spools leave for it, mm, (48,).

    Positive = stretched (tighter than at straight), negative = slack. With ``spools_mm =
    spool_positions(arm, q)`` both cables of pair p are stretched by ``pair_mismatch_mm[p]/2``.
    """
    qa = _check_q(arm, q)
    s = np.asarray(spools_mm, dtype=float).reshape(-1)
    if s.shape != (arm.n_dof,):
        raise ValueError(f"spools_mm must have {arm.n_dof} values, got {s.size}")
    dl = _cables_eval(arm)(qa.reshape(-1))[0][:, 0]
    given = np.empty_like(dl)  # change of the cable length the spools leave in the arm
    given[0::2] = -s
    given[1::2] = s
    return dl - given


def _newton(
    f: FastEval, target: np.ndarray, q0: np.ndarray, least_squares: bool, tol: float, max_iter: int, max_step: float, what: str
) -> np.ndarray:
    x = q0.reshape(-1).copy()
    step = np.inf
    for _ in range(max_iter):
        out = f(x)
        r = out[0][:, 0] - target
        J = out[1]
        if least_squares:
            A = J.T @ J
            r = J.T @ r
        else:
            A = J if f.compiled is not None else np.asfortranarray(J)  # the buffer: free to overwrite
        _lu, _piv, dx, info = _dgesv(A, r, overwrite_a=1, overwrite_b=1)
        if info != 0:
            raise ConvergenceError(f"{what}: singular Jacobian at q = {np.round(x, 4).tolist()} (the cables cannot set this configuration)")
        step = float(np.max(np.abs(dx)))
        if step > max_step:
            dx *= max_step / step
        x -= dx
        if step <= tol:
            return x.reshape(-1, 2)
    raise ConvergenceError(
        f"{what}: Newton did not converge in {max_iter} iterations (last step {step:.3g} rad); "
        "the target is probably outside the arm's reach (check the values, or give a closer q0)"
    )


def q_from_spools(arm: Arm, spools_mm: Any, q0: Any = None, tol_rad: float = TOL_RAD, max_iter: int = 40) -> np.ndarray:
    """The configuration that the 24 spool positions put the arm in (Newton, to ``tol_rad``).

    Args:
        arm: the robot.
        spools_mm: (24,) spool positions, mm (0 at straight).
        q0: warm start (12, 2), e.g. the previous step's answer; straight if None.
        tol_rad: convergence tolerance on the largest Newton step, rad.
        max_iter: iteration limit.

    Returns:
        (12, 2) q, rad.

    Raises:
        ConvergenceError: no convergence (spools outside the reachable set).
    """
    s = np.asarray(spools_mm, dtype=float).reshape(-1)
    if s.shape != (arm.n_dof,):
        raise ValueError(f"spools_mm must have {arm.n_dof} values, got {s.size}")
    x0 = arm.zero_q() if q0 is None else _check_q(arm, q0)
    return _newton(_spools_eval(arm), s, x0, False, tol_rad, max_iter, 0.5, "q_from_spools")


def q_from_cable_lengths(arm: Arm, lengths_mm: Any, q0: Any = None, tol_rad: float = TOL_RAD, max_iter: int = 40) -> np.ndarray:
    """The configuration whose 48 cable lengths best match ``lengths_mm`` (Gauss-Newton).

    Exact (to ``tol_rad``) for lengths that come from :func:`cable_lengths`; for others, the
    least-squares fit over all 48 cables.

    Raises:
        ConvergenceError: no convergence.
    """
    lens = np.asarray(lengths_mm, dtype=float).reshape(-1)
    if lens.shape != (4 * arm.n_sections,):
        raise ValueError(f"lengths_mm must have {4 * arm.n_sections} values, got {lens.size}")
    x0 = arm.zero_q() if q0 is None else _check_q(arm, q0)
    target = lens - geometry(arm).straight_mm
    return _newton(_cables_eval(arm), target, x0, True, tol_rad, max_iter, 0.5, "q_from_cable_lengths")
