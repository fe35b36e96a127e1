"""Statics of the arm: actuation force, buckling of the compliant joints, cable tensions, payload sag.

Units: forces in N, moments in N*mm, stiffness in N*mm/rad (joints) or N/mm (cables), masses
in g (converted with g = 9.80665 m/s^2, i.e. 9.80665e-3 N per gram), lengths in mm, angles
in rad. Gravity is -z in the base frame.

- Actuation force, paper eq. (11) for one gap and eq. (21) for a section of n segments:

      F_a = ((G_L sin(beta) + G_r sin(beta/2)) S / beta + k beta) / r

  G_L: weight at the section's tip (payload + end-effector + all distal sections), N; G_r:
  the section's own weight, N; S: section length, mm; k: the section's bending stiffness
  (``Section.section_stiffness_nmm_per_rad``, its n joints in series), N*mm/rad; r: cable
  pitch radius at the section's tip disk, mm; beta: the section's total bend
  ``hypot(beta1, beta2)``. As in the paper this is the design (worst) case: the section
  bends in a vertical plane from a horizontal base, gravity opposing the bend.
- The moment ``F_a r`` acts along the bend direction; it is shared between the section's two
  cable pairs according to their holes' angles (:func:`pull_forces_n`), and added on each
  pair's pulling cable (the other keeps its pretension: the spool pays it out). This is the
  design case the paper sizes the actuators with (``onwing robot show``, buckling).
- Cable tensions in a given pose (:func:`cable_tensions_n`, for the simulator) come instead
  from the static balance in that pose (:func:`holding_pulls_n`): the pairs' pulls, through
  the spool map's Jacobian (coupling included), balance the joints' elastic moments and
  gravity on every section, the end-effector and the payload, with the true directions.
- Buckling, eq. (22) with K = 2 (one end fixed, one free to move laterally): each twin joint
  of section j carries the tension of every cable passing it (pretension of 4 (12 - j)
  cables plus the pulls of sections j..11). ``buckling_margin`` is P_cr / load.
- Payload sag: the configuration under a tip load. The arm is held by its joints and by its
  position-held cables, so its stiffness in q is ``K(q) = K_joints + J_L^T K_c J_L`` (J_L:
  the 48x24 cable Jacobian of :mod:`skills.models.cables`, K_c: each cable's axial stiffness
  ``stiffness_n_per_mm * L_total / L_cable``). Under a TCP force F the arm sags by
  ``dq = s K^-1 J^T F``, with s = ``payload.compliance_scale`` calibrated (robot file) so
  that the paper's Table IV pose sags 5.4 / 10.3 / 15.7 / 21.1 mm under 50..200 g.
- Deflection of a commanded bend (:func:`deflection_q`): the cables that hold the joints bent
  stretch under the joints' own elastic moment, so a commanded bend ``q`` comes out short by
  ``K^-1 S_b K_joints q`` besides the sag; ``S_b`` holds the calibration's
  ``bend_compliance_scale`` of each section (0 in an uncalibrated robot file: the cables
  inextensible, as the spool map takes them).
"""

from __future__ import annotations

import math
from functools import lru_cache
from typing import Any

import casadi as ca
import numpy as np

from skills.models import cables
from skills.models.arm import Arm
from skills.models.kinematics import _CA, FlatEval, backbone_layout, bend_from_q, chain, q_from_bend

__all__ = [
    "G_N_PER_G",
    "BUCKLING_K",
    "TABLE_IV_BEND_DEG",
    "TABLE_IV_DEFLECTION_MM",
    "gap_actuation_force_n",
    "section_actuation_force_n",
    "section_loads_n",
    "actuation_force_n",
    "pull_forces_n",
    "critical_load_n",
    "joint_load_n",
    "buckling_margin",
    "cable_stiffness_n_per_mm",
    "holding_pulls_n",
    "cable_tensions_n",
    "q_stiffness_nmm_per_rad",
    "payload_sag_q",
    "gravity_sag_q",
    "deflection_q",
    "bend_matrix",
    "table_iv_q",
    "tcp_deflection_mm",
    "calibrate_compliance_scale",
]

#: weight of one gram, N
G_N_PER_G = 9.80665e-3
#: effective length factor of a compliant joint (one end fixed, one free laterally), eq. (22)
BUCKLING_K = 2.0
#: the paper's Table IV pose: (section index, beta deg, gamma deg); "section 2" is index 1
TABLE_IV_BEND_DEG = ((1, 30.0, 90.0), (4, 45.0, 210.0), (8, 70.0, 90.0))
#: Table IV: end load (g) -> TCP deflection (mm)
TABLE_IV_DEFLECTION_MM = {50.0: 5.4, 100.0: 10.3, 150.0: 15.7, 200.0: 21.1}


def _sinc(x: np.ndarray) -> np.ndarray:
    """sin(x)/x, exact at 0."""
    return np.sinc(np.asarray(x, dtype=float) / math.pi)


def gap_actuation_force_n(g_l_n: Any, g_r_n: Any, k_nmm_per_rad: Any, r_mm: Any, beta_rad: Any) -> np.ndarray:
    """Actuation force on the pulling cable to bend one gap (joint) by beta, paper eq. (11), N.

    ``F = ((G_L sin(beta) + G_r sin(beta/2)) r + k beta) / (r cos(beta/2))``.
    """
    b = np.asarray(beta_rad, dtype=float)
    return ((g_l_n * np.sin(b) + g_r_n * np.sin(0.5 * b)) * r_mm + k_nmm_per_rad * b) / (r_mm * np.cos(0.5 * b))


def section_actuation_force_n(g_l_n: Any, g_r_n: Any, k_nmm_per_rad: Any, r_mm: Any, s_mm: Any, beta_rad: Any) -> np.ndarray:
    """Actuation force on the pulling cable to bend a section of length S by beta, eq. (21), N.

    ``F = ((G_L sin(beta) + G_r sin(beta/2)) S / beta + k beta) / r``, continuous at beta = 0
    (``sin(beta) S / beta -> S``).
    """
    b = np.asarray(beta_rad, dtype=float)
    grav = (g_l_n * _sinc(b) + 0.5 * g_r_n * _sinc(0.5 * b)) * s_mm  # (G_L sin b + G_r sin b/2) S / b
    return (grav + k_nmm_per_rad * b) / r_mm


def section_loads_n(arm: Arm, payload_g: float) -> tuple[np.ndarray, np.ndarray]:
    """(G_L, G_r) of every section, N: the weight at its tip (payload + end-effector + distal
    sections) and its own weight."""
    m = np.array([s.mass_g for s in arm.sections])
    distal = np.concatenate([np.cumsum(m[::-1])[::-1][1:], [0.0]])
    g_l = (float(payload_g) + arm.end_effector.mass_g + distal) * G_N_PER_G
    return g_l, m * G_N_PER_G


@lru_cache(maxsize=8)
def _section_constants(arm: Arm) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    k = np.array([s.section_stiffness_nmm_per_rad for s in arm.sections])
    r = np.array([s.cable_radius_mm for s in arm.sections])
    ang = np.array([s.cable_angle_rad for s in arm.sections])
    return k, r, arm.section_lengths_mm, ang


def _q(arm: Arm, q: Any) -> np.ndarray:
    qa = np.asarray(q, dtype=float)
    if qa.shape != (arm.n_sections, 2):
        if qa.size != arm.n_dof:
            raise ValueError(f"q must have shape ({arm.n_sections}, 2), got {qa.shape}")
        qa = qa.reshape(arm.n_sections, 2)
    return qa


def _payload(payload_g: float) -> float:
    p = float(payload_g)
    if not math.isfinite(p) or p < 0:
        raise ValueError(f"payload_g must be a finite mass >= 0 g, got {payload_g!r}")
    return p


def actuation_force_n(arm: Arm, q: Any, payload_g: float) -> np.ndarray:
    """Actuation force per section from eq. (21) at the section's bend ``hypot(beta1, beta2)``, N, (12,)."""
    qa = _q(arm, q)
    g_l, g_r = section_loads_n(arm, _payload(payload_g))
    k, r, s, _ang = _section_constants(arm)
    beta, _gamma = bend_from_q(qa)
    return section_actuation_force_n(g_l, g_r, k, r, s, beta)


def pull_forces_n(arm: Arm, q: Any, payload_g: float) -> np.ndarray:
    """Signed pull of each spool pair, N, (24,): + on the pair's first cable, - on its second.

    The section's moment ``F_a r`` (eq. 21) points along its bend direction; with the holes
    at ``cable_angle + (90, 270 | 0, 180) deg`` the two pairs share it as
    ``(f_z, f_y) = R(-cable_angle) (M_1, M_2) / r`` (exactly F_a on one pair at cable_angle 0).
    """
    qa = _q(arm, q)
    fa = actuation_force_n(arm, qa, payload_g)
    _k, _r, _s, ang = _section_constants(arm)
    beta, _ = bend_from_q(qa)
    with np.errstate(invalid="ignore", divide="ignore"):
        u1 = np.where(beta > 0, qa[:, 0] / np.where(beta > 0, beta, 1.0), 0.0)
        u2 = np.where(beta > 0, qa[:, 1] / np.where(beta > 0, beta, 1.0), 0.0)
    c, s = np.cos(ang), np.sin(ang)
    out = np.empty(arm.n_dof)
    out[0::2] = fa * (u1 * c - u2 * s)
    out[1::2] = fa * (u1 * s + u2 * c)
    return out


def critical_load_n(arm: Arm) -> np.ndarray:
    """Euler critical load of each section's twin joint, eq. (22) with K = 2, N, (12,).

    ``P_cr = pi^2 E I / (K l_j)^2`` with I of both rods / lamellae about their weak axis.
    """
    return np.array(
        [math.pi**2 * s.youngs_modulus_mpa * s.joint_second_moment_mm4 / (BUCKLING_K * s.joint_length_mm) ** 2 for s in arm.sections]
    )


def joint_load_n(arm: Arm, q: Any, payload_g: float) -> np.ndarray:
    """Compressive cable load on each section's joints, N, (12,): pretension of every cable
    passing it plus the pulls of its own and all distal sections."""
    pulls = np.abs(pull_forces_n(arm, q, payload_g)).reshape(arm.n_sections, 2).sum(axis=1)
    distal_pull = np.cumsum(pulls[::-1])[::-1]
    n_cables = 4 * (arm.n_sections - np.arange(arm.n_sections))
    return n_cables * arm.cable.pretension_n + distal_pull


def buckling_margin(arm: Arm, q: Any, payload_g: float) -> np.ndarray:
    """Buckling safety factor of each section's joints: P_cr / cable load (> 1 is safe), (12,)."""
    return critical_load_n(arm) / joint_load_n(arm, q, payload_g)


@lru_cache(maxsize=8)
def cable_stiffness_n_per_mm(arm: Arm) -> np.ndarray:
    """Axial stiffness of each cable, N/mm, (48,): the file's figure (over the arm's length)
    scaled by L_total / L_cable (EA / L)."""
    k = arm.cable.stiffness_n_per_mm * arm.total_length_mm / cables.straight_lengths_mm(arm)
    k.setflags(write=False)
    return k


@lru_cache(maxsize=8)
def _gravity_eval(arm: Arm) -> FlatEval:
    """Compiled ``q[24] -> (dV_arm/dq [24], dz_tcp/dq [24])``.

    V_arm: the potential energy of the sections (each section's mass spread evenly over its
    disks' faces) and the end-effector (at the middle of tip..TCP), N*mm; z_tcp: the TCP's
    height, mm. The payload's potential is ``m g z_tcp``.
    """
    qs = ca.SX.sym("q", arm.n_dof)
    Q = ca.reshape(qs, 2, arm.n_sections).T
    points, _ends, (cx, _cy, _cz), p = chain(arm, Q, _CA)
    idx, _s = backbone_layout(arm)
    v = 0.0
    for k, sec in enumerate(arm.sections):
        disks = [i for i in range(len(points)) if idx[i] == k][1::2]  # every disk's distal face
        w = sec.mass_g * G_N_PER_G / len(disks)
        for i in disks:
            v = v + w * points[i][2]
    ee = arm.end_effector
    v = v + ee.mass_g * G_N_PER_G * (p[2] + 0.5 * ee.length_mm * cx[2])
    z_tcp = p[2] + ee.length_mm * cx[2]
    f = ca.Function("gravity", [qs], [ca.vertcat(ca.gradient(v, qs), ca.gradient(z_tcp, qs))], ["q"], ["grad"])
    return FlatEval(f)


def _gravity_grads(arm: Arm, qa: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    g = _gravity_eval(arm)(qa.reshape(-1))
    n = arm.n_dof
    return g[:n].copy(), g[n : 2 * n].copy()


@lru_cache(maxsize=8)
def _joint_stiffness_diag(arm: Arm) -> np.ndarray:
    return np.repeat([s.section_stiffness_nmm_per_rad for s in arm.sections], 2)


def holding_pulls_n(arm: Arm, q: Any, payload_g: float) -> np.ndarray:
    """Signed pair pulls that hold the arm at q in its actual pose, N, (24,) (+ first cable, - second).

    Static balance of the 24 generalised forces: the cables' pulls (through the spool map's
    Jacobian J_s, coupling included) balance the joints' elastic moments, gravity on the
    sections, end-effector and payload (at the TCP, -z) and the pretension acting through
    the pairs' mismatch: ``J_s^T f = K_j q + dV/dq + J_m^T (T_0 + |f| / 2)`` (J_m: the
    pairs' mismatch Jacobian), so that ``-J_L^T T = K_j q + dV/dq`` for the tensions
    ``T = T_0 + f`` on the pulling cables.
    """
    qa = _q(arm, q)
    p = _payload(payload_g)
    dv_arm, dz_tcp = _gravity_grads(arm, qa)
    tau = _joint_stiffness_diag(arm) * qa.reshape(-1) + dv_arm + p * G_N_PER_G * dz_tcp
    jl = cables._cables_eval(arm)(qa.reshape(-1))[1]
    js = 0.5 * (jl[1::2] - jl[0::2])  # d spool / dq
    jm = jl[0::2] + jl[1::2]  # d mismatch / dq
    tau = tau + arm.cable.pretension_n * jm.sum(axis=0)
    # the pulling cable of a pair also changes the pair's sum: + 1/2 dm/dq |f| (fixed point)
    # with the pulls' signs known the balance is linear: (J_s^T - J_m^T diag(sign f) / 2) f = tau
    f = np.linalg.solve(js.T, tau)
    for _ in range(5):
        sign = np.sign(f)
        f_new = np.linalg.solve(js.T - 0.5 * jm.T * sign[None, :], tau)
        if np.array_equal(np.sign(f_new), sign):
            return f_new
        f = f_new
    return f


def cable_tensions_n(arm: Arm, q: Any, spools_mm: Any, payload_g: float) -> np.ndarray:
    """Tension in each of the 48 cables, N, (48,).

    ``pretension + holding pull + k_cable * stretch``: the pull that holds the arm at q in
    its actual pose (:func:`holding_pulls_n`: joints, gravity, payload) on each pair's
    pulling cable, and the stretch of each cable at the configuration the spools set
    (``q_from_spools``, warm-started at q): the pair mismatch (both cables of a pair tighten
    by half of it) and the stretch of any pair the spools cannot bring to q. The payload
    counts once, through the statics, whether q is the spools' configuration or the sagged
    one. A cable cannot push: tensions are clipped at 0 (slack).

    Args:
        arm: the robot.
        q: the arm's configuration, (12, 2) rad (true, i.e. after payload sag, or the spools').
        spools_mm: the 24 spool positions, mm.
        payload_g: mass at the TCP, g.
    """
    qa = _q(arm, q)
    spools = np.asarray(spools_mm, dtype=float).reshape(-1)
    t = np.full(4 * arm.n_sections, arm.cable.pretension_n)
    pulls = holding_pulls_n(arm, qa, payload_g)
    t[0::2] += np.maximum(pulls, 0.0)
    t[1::2] += np.maximum(-pulls, 0.0)
    try:
        q_sp = cables.q_from_spools(arm, spools, q0=qa)
    except cables.ConvergenceError:
        q_sp = qa  # spools out of reach: the spool error shows as stretch at q
    t += cable_stiffness_n_per_mm(arm) * cables.cable_stretch_mm(arm, q_sp, spools)
    return np.maximum(t, 0.0)


def q_stiffness_nmm_per_rad(arm: Arm, q: Any) -> np.ndarray:
    """Stiffness of the arm in q at configuration q (unscaled), N*mm/rad, (24, 24).

    ``K_joints + J_L^T diag(k_cable) J_L``: the joints' bending stiffness (both axes of a
    section alike) and the position-held cables (each cable's stretch resists the bend).
    """
    qa = _q(arm, q)
    jl = cables._cables_eval(arm)(qa.reshape(-1))[1]
    kc = cable_stiffness_n_per_mm(arm)
    return np.diag(_joint_stiffness_diag(arm)) + jl.T @ (kc[:, None] * jl)


def payload_sag_q(arm: Arm, q: Any, payload_g: float, compliance_scale: float | None = None, iterations: int = 3) -> np.ndarray:
    """The configuration the arm takes, holding q's spools, under a payload at the TCP, (12, 2) rad.

    ``q_s = q + s K(q)^-1 J(q_s)^T F`` (F = payload weight, -z; ``J^T F = -m g dz_tcp/dq``),
    solved by a few fixed-point iterations (the lever arms at the sagged shape); s =
    ``arm.compliance_scale`` unless given.
    """
    qa = _q(arm, q)
    p = _payload(payload_g)
    if p == 0.0:
        return qa.copy()
    s = arm.compliance_scale if compliance_scale is None else float(compliance_scale)
    compliance = s * np.linalg.inv(q_stiffness_nmm_per_rad(arm, qa))
    weight = p * G_N_PER_G
    qs = qa.copy()
    for _ in range(max(1, iterations)):
        _dv, dz = _gravity_grads(arm, qs)
        qs = qa + (compliance @ (-weight * dz)).reshape(qa.shape)
    return qs


def gravity_sag_q(
    arm: Arm, q: Any, free: np.ndarray | None = None, payload_g: float = 0.0, compliance_scale: float | None = None
) -> np.ndarray:
    """How much the arm at q sags under its own weight, the end-effector's and a payload, (12, 2) rad.

    ``dq = s K(q)^-1 tau_g(q)`` over the sections in ``free`` (the others are held: in the guide
    or on the drum, their weight on the guide; default all), ``tau_g`` gravity's generalised
    force on the sections (each section's mass over its disks), the end-effector (at the middle of
    tip..TCP) and the payload (at the TCP), s = ``arm.compliance_scale`` unless given. The linear
    model of :func:`payload_sag_q`, with the arm's own weight as well.
    """
    qa = _q(arm, q)
    fr = np.ones(arm.n_sections, dtype=bool) if free is None else np.asarray(free, dtype=bool)
    out = np.zeros_like(qa)
    if not fr.any():
        return out
    dofs = np.repeat(fr, 2)
    s = arm.compliance_scale if compliance_scale is None else float(compliance_scale)
    dv, dz = _gravity_grads(arm, qa)
    tau = -(dv + _payload(payload_g) * G_N_PER_G * dz)
    K = q_stiffness_nmm_per_rad(arm, qa)[np.ix_(dofs, dofs)]
    out.reshape(-1)[dofs] = s * np.linalg.solve(K, tau[dofs])
    return out


def bend_matrix(arm: Arm, q: Any, free: np.ndarray | None = None) -> np.ndarray:
    """The bend deflection's matrix B (24, 24): a commanded bend q comes out ``-B q`` short.

    ``B = K(q)^-1 S_b K_joints`` over the DoFs of the sections in ``free`` (zero elsewhere), S_b
    each section's ``bend_compliance_scale`` of the calibration: the cables that hold the joints
    bent stretch under the joints' elastic moment (and the proximal sections give under it
    through the coupling). Zero for an uncalibrated arm.
    """
    qa = _q(arm, q)
    out = np.zeros((arm.n_dof, arm.n_dof))
    fr = np.ones(arm.n_sections, dtype=bool) if free is None else np.asarray(free, dtype=bool)
    if not arm.calibration.bend_compliance_scale or not fr.any():
        return out
    dofs = np.repeat(fr, 2)
    moment = np.repeat(arm.calibration.bend_compliances(arm.n_sections), 2) * _joint_stiffness_diag(arm)
    K = q_stiffness_nmm_per_rad(arm, qa)[np.ix_(dofs, dofs)]
    out[np.ix_(dofs, dofs)] = np.linalg.solve(K, np.diag(moment[dofs]))
    return out


def deflection_q(arm: Arm, q: Any, free: np.ndarray | None = None, payload_g: float = 0.0) -> np.ndarray:
    """How far the arm commanded to q comes out from it, (12, 2) rad: its sag under gravity and
    a payload (:func:`gravity_sag_q`) less the bend its cables' stretch gives up (:func:`bend_matrix`).

    For an uncalibrated arm (no bend compliance) this is :func:`gravity_sag_q` exactly.
    """
    sag = gravity_sag_q(arm, q, free, payload_g)
    if not arm.calibration.bend_compliance_scale:
        return sag
    return sag - (bend_matrix(arm, q, free) @ _q(arm, q).reshape(-1)).reshape(sag.shape)


def table_iv_q(arm: Arm) -> np.ndarray:
    """The paper's Table IV pose (VI.A), (12, 2) rad."""
    q = arm.zero_q()
    for idx, beta, gamma in TABLE_IV_BEND_DEG:
        q[idx] = q_from_bend(math.radians(beta), math.radians(gamma))
    return q


def tcp_deflection_mm(arm: Arm, q: Any, payload_g: float, compliance_scale: float | None = None) -> float:
    """How far the TCP moves under the payload (from :func:`payload_sag_q`), mm."""
    from skills.models.kinematics import forward_kinematics

    qa = _q(arm, q)
    qs = payload_sag_q(arm, qa, payload_g, compliance_scale)
    a = forward_kinematics(arm, qa).tcp_pose[:3, 3]
    b = forward_kinematics(arm, qs).tcp_pose[:3, 3]
    return float(np.linalg.norm(b - a))


def calibrate_compliance_scale(arm: Arm, q: Any = None, table: dict[float, float] | None = None) -> float:
    """The compliance scale that fits measured TCP deflections best (least squares, relative).

    Args:
        arm: the robot (its own scale is ignored).
        q: the pose of the measurements; the paper's Table IV pose if None.
        table: payload g -> measured TCP deflection mm; Table IV if None.
    """
    from scipy.optimize import minimize_scalar

    qa = table_iv_q(arm) if q is None else _q(arm, q)
    tab = TABLE_IV_DEFLECTION_MM if table is None else table
    if not tab or any(m <= 0 or d <= 0 for m, d in tab.items()):
        raise ValueError("the table needs positive payloads (g) and deflections (mm)")

    def cost(s: float) -> float:
        return sum(((tcp_deflection_mm(arm, qa, m, s) - d) / d) ** 2 for m, d in tab.items())

    # deflection is nearly proportional to s: bracket around the one-point estimate
    m0, d0 = max(tab.items())
    s0 = d0 / max(tcp_deflection_mm(arm, qa, m0, 1.0), 1e-12)
    res = minimize_scalar(cost, bounds=(0.5 * s0, 2.0 * s0), method="bounded", options={"xatol": 1e-6 * s0})
    return float(res.x)
