"""The as-built arm's true shape: a quasi-static equilibrium with the physics the controller's model leaves out.

The controller's model (``skills.models``) gives every joint of a section the same share of the
section's bend, takes the cables as inextensible through the paper's bisector-plane gap model,
holds the sections behind the exit straight and sags the arm only under a payload, with one
fitted compliance. The arm simulated here is the as-built arm (:mod:`hw_sim.as_built`) and:

- **sags under its own weight** and the end-effector's: each section is split into lumps
  (``LUMPS_PER_SECTION`` per axis; the joints of a lump share one angle), and the lumps take
  the shape where the joints' elastic moments, gravity on every disk, the end-effector and the
  payload, and the cables' tensions balance (the principle of virtual work, solved by Newton's
  method warm-started from the last shape);
- **stretches its cables**: each cable is a spring between its spool and its tip disk, of the
  as-built effective stiffness, rest length set at assembly for its pretension;
- **routes each cable through every gap of its own**: the path the paper gives (III.A: along the
  holes' axes to the gap's bisector plane), joint by joint at each joint's own angle and the
  as-built holes, not a section's uniform bend;
- **has cable friction** against the disks (:mod:`hw_sim.friction`: the capstan law along the
  route, hysteresis when a spool reverses);
- **coils on the drum**: behind the tangent point the drum bends the arm to the coil's curvature,
  in the guide the guide levels the helix's climb, and every cable of a section further out runs
  through those bends; the arm in the guide tilts within the guide's play under the moment of the
  part out of it, against the guide's friction, and the guide's exit sits where the pack was built
  (its offset and angle); the drum's feed has its scale error and gear backlash (``hw_sim.motors``).

Units: mm, rad, N, g; gravity is -z in the base frame. Nothing here is used by the executive or
the skills (``lint-imports`` forbids it).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import casadi as ca
import numpy as np

from hw_sim.as_built import AsBuilt
from hw_sim.friction import CableSlip
from skills.models import kinematics
from skills.models.arm import Arm
from skills.models.kinematics import FastEval

__all__ = ["ArmPhysics", "TrueState", "LUMPS_PER_SECTION", "chord_length_mm"]

#: lumps per section and axis: the joints of a lump share one angle (10 segments: 5 joints each)
LUMPS_PER_SECTION = 1
#: wrap of every cable in the pack's own cable guide, from the spool to the arm's base, rad (CHOICE)
PACK_WRAP_RAD = 0.5 * math.pi
#: stiffness of the guide's walls against the arm's tilt beyond the play, N mm/rad (CHOICE: rigid)
WALL_STIFFNESS_NMM_PER_RAD = 1.0e8
_G = 9.80665e-3  # N per g
_SLACK_MM = 1.0e-3  # smoothing of a slack cable's zero tension, mm
_WALL_SMOOTH_RAD = 1.0e-4


# ----------------------------------------------------------------------------- the chord model
def chord_length_mm(
    axis: np.ndarray,
    phi: np.ndarray,
    lj: np.ndarray,
    ya: np.ndarray,
    za: np.ndarray,
    yb: np.ndarray,
    zb: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Length of a cable across one gap, and its derivative in the joint's angle.

    The gap's joint is an arc flexure of free length ``lj`` bent by ``phi``. The disks' faces are
    chamfered, so a cable leaves its hole along the hole's axis and bends once, where the axes of the
    two holes meet the gap's bisector plane (the paper's cable path, III.A). The holes are at
    (ya, za) on the proximal face and (yb, zb) on the distal one (each in its face's frame); with
    taper they differ, and the cable crosses between the two axes in the bisector plane. Gap 1
    (``axis`` 0) turns about the local y axis toward +z, gap 2 (``axis`` 1) about z toward +y.

    Returns:
        (length_mm, d length / d phi in mm/rad), arrays of the broadcast shape.
    """
    h = kinematics.half_tan_ratio(kinematics._NP, phi)
    dh = kinematics.half_tan_ratio_dphi(kinematics._NP, phi)
    t = np.tan(0.5 * phi)
    dt = 0.5 / np.cos(0.5 * phi) ** 2
    g1 = axis == 0
    wa = np.where(g1, za, ya)  # the holes' offsets toward the bend
    wb = np.where(g1, zb, yb)
    across = np.where(g1, yb - ya, zb - za)
    along = lj * h - (wa + wb) * t
    dalong = lj * dh - (wa + wb) * dt
    # in the bisector plane, between the two holes' axes: the offset across the bend, and the taper's
    # offset along it, stretched by the plane's slant
    cross_bend = (wa - wb) * np.sqrt(1.0 + t * t)
    dcross = (wa - wb) * t * dt / np.sqrt(1.0 + t * t)
    L = along + np.sqrt(cross_bend * cross_bend + across * across + 1e-12) - np.sqrt(1e-12)
    dL = dalong + cross_bend * dcross / np.sqrt(cross_bend * cross_bend + across * across + 1e-12)
    return L, dL


# ----------------------------------------------------------------------------- layout
@dataclass(frozen=True)
class _Layout:
    """Index arrays of one as-built arm (fixed for its life)."""

    n_sections: int
    n_vars: int  # lump angles
    gap_var: np.ndarray  # (G,) the lump variable of each gap
    gap_axis: np.ndarray  # (G,) 0 gap 1, 1 gap 2
    gap_s: np.ndarray  # (G,) arc length of each gap's pivot from the arm's base
    gap_seg_mm: np.ndarray  # (G,) the segment length of the gap's section
    gap_lj: np.ndarray  # (G,) the joint's free length
    gap_k: np.ndarray  # (G,) joint stiffness of each gap, N mm/rad
    node_mass_g: np.ndarray  # (481,) the arm's mass at each backbone node
    node_gap: np.ndarray  # (481,) the gap each node belongs to (-1 the base point)
    var_section: np.ndarray  # (V,) the section of each lump variable
    var_lump: np.ndarray  # (V,) lump index (section * LUMPS + lump)
    # cable passes: one per (cable, lump variable) the cable crosses
    p_cable: np.ndarray
    p_var: np.ndarray
    p_axis: np.ndarray
    p_lj: np.ndarray
    p_ya: np.ndarray
    p_za: np.ndarray
    p_yb: np.ndarray
    p_zb: np.ndarray
    cable_disk_mm: np.ndarray  # (C,) length of each cable inside its disks (constant)
    cable_sections: np.ndarray  # (C,) the section each cable ends on


def _layout(arm: Arm, ab: AsBuilt) -> _Layout:
    n = arm.n_sections
    m = LUMPS_PER_SECTION
    gap_var, gap_axis, gap_s, gap_seg, gap_k, gap_lj, node_gap = [], [], [], [], [], [], [-1]
    node_mass = [0.0]
    acc = 0.0
    for k, sec in enumerate(arm.sections):
        ns = sec.n_segments
        if ns % m:
            raise ValueError(f"section {k + 1} has {ns} segments, not a multiple of the {m} lumps the simulated arm uses")
        kj = sec.joint_stiffness_nmm_per_rad * float(ab.joint_stiffness_scale[k])
        for i in range(ns):
            lump = i // (ns // m)
            for axis in (0, 1):
                g = len(gap_var)
                gap_var.append((k * m + lump) * 2 + axis)
                gap_axis.append(axis)
                gap_s.append(acc + 0.5 * sec.joint_length_mm)
                gap_seg.append(sec.segment_length_mm)
                gap_lj.append(sec.joint_length_mm)
                gap_k.append(kj)
                node_gap += [g, g]
                node_mass += [sec.mass_g / (4 * ns)] * 2
                acc += sec.joint_length_mm + sec.disk_thickness_mm
    n_vars = 2 * m * n
    var_section = np.repeat(np.arange(n), 2 * m)
    var_lump = np.repeat(np.arange(n * m), 2)
    # the cables: 4 a section, holes at the section's cable angle + 90, 270, 0, 180 deg
    pc, pv, pax, plj, pya, pza, pyb, pzb = [], [], [], [], [], [], [], []
    disk = np.zeros(4 * n)
    for c in range(4 * n):
        kc, j = divmod(c, 4)
        theta = arm.sections[kc].cable_angle_rad + (0.5 * math.pi, 1.5 * math.pi, 0.0, math.pi)[j] + float(ab.cable_angle_error_rad[c])
        ct, st = math.cos(theta), math.sin(theta)
        for k in range(kc + 1):
            sec = arm.sections[k]
            ns = sec.n_segments
            disk[c] += 2 * ns * sec.disk_thickness_mm
            for lump in range(m):
                segs = np.arange(lump * ns // m, (lump + 1) * ns // m)
                # disks counted from the section's tip disk (0): each segment's two disks
                idx = np.concatenate([2 * (ns - 1 - segs) + 1, 2 * (ns - 1 - segs)])
                rho = float(np.mean(sec.cable_radius_mm + sec.cable_radius_step_mm * idx))
                ra, rb = rho + 0.5 * sec.cable_radius_step_mm, rho - 0.5 * sec.cable_radius_step_mm
                for axis in (0, 1):
                    pc.append(c)
                    pv.append((k * m + lump) * 2 + axis)
                    pax.append(axis)
                    plj.append(sec.joint_length_mm)
                    pya.append(ra * ct)
                    pza.append(ra * st)
                    pyb.append(rb * ct)
                    pzb.append(rb * st)
    a = np.asarray
    return _Layout(
        n_sections=n,
        n_vars=n_vars,
        gap_var=a(gap_var),
        gap_axis=a(gap_axis),
        gap_s=a(gap_s),
        gap_seg_mm=a(gap_seg),
        gap_lj=a(gap_lj),
        gap_k=a(gap_k),
        node_mass_g=a(node_mass),
        node_gap=a(node_gap),
        var_section=var_section,
        var_lump=var_lump,
        p_cable=a(pc),
        p_var=a(pv),
        p_axis=a(pax),
        p_lj=a(plj, dtype=float),
        p_ya=a(pya),
        p_za=a(pza),
        p_yb=a(pyb),
        p_zb=a(pzb),
        cable_disk_mm=disk,
        cable_sections=np.repeat(np.arange(n), 4),
    )


# ----------------------------------------------------------------------------- compiled functions
def _chord_sx(axis: int, phi: ca.SX, lj: ca.SX, ya: ca.SX, za: ca.SX, yb: ca.SX, zb: ca.SX) -> ca.SX:
    """:func:`chord_length_mm`'s length for one gap, in CasADi (the joint's angle is small: series of tan)."""
    u = 0.5 * phi
    u2 = u * u
    h = 1.0 + u2 * (1.0 / 3.0 + u2 * (2.0 / 15.0 + u2 * (17.0 / 315.0 + u2 * 62.0 / 2835.0)))
    t = u * h
    wa, wb, across = (za, zb, yb - ya) if axis == 0 else (ya, yb, zb - za)
    cross_bend = (wa - wb) * ca.sqrt(1.0 + t * t)
    return lj * h - (wa + wb) * t + ca.sqrt(cross_bend * cross_bend + across * across + 1e-12) - math.sqrt(1e-12)


@lru_cache(maxsize=4)
def _cable_function(n_cables: int, n_vars: int, pass_var: tuple[int, ...], pass_cable: tuple[int, ...]) -> FastEval:
    """Compiled: lump angles, joints out of the guide per lump, the passes' hole geometry ->
    each cable's length across the gaps out of the guide (C,) and its Jacobian (C, V).
    The geometry is an input, so one function serves every as-built arm of this layout."""
    P = len(pass_var)
    x = ca.SX.sym("x", n_vars)
    nf = ca.SX.sym("nf", n_vars)
    geo = ca.SX.sym("geo", 5 * P)  # lj, ya, za, yb, zb per pass
    L = [ca.SX(0.0)] * n_cables
    for i, (v, c) in enumerate(zip(pass_var, pass_cable, strict=True)):
        g = geo[5 * i : 5 * i + 5]
        L[c] = L[c] + nf[v] * _chord_sx(v % 2, x[v], g[0], g[1], g[2], g[3], g[4])
    Lv = ca.vertcat(*L)
    f = ca.Function(f"true_cables_{n_cables}_{n_vars}_{P}", [ca.vertcat(x, nf, geo)], [Lv, ca.jacobian(Lv, x)], ["in"], ["L", "J"])
    return FastEval(f)


@lru_cache(maxsize=4)
def _fk_function(n_segments: tuple[int, ...]) -> FastEval:
    """Compiled: per-gap angles, the tilt in the guide, the placement, the geometry -> the placed
    backbone (3, N), each gap's pivot and joint axis (3, G each), the section frames (12, n),
    the TCP and the end-effector's centre of mass (3 each). Every dimension is an input."""
    n = len(n_segments)
    G = 2 * sum(n_segments)
    phi = ca.SX.sym("phi", G)
    psi = ca.SX.sym("psi", 2)  # tilt in the guide's play: pitch (up), yaw (toward +y)
    place = ca.SX.sym("place", 6)  # behind_mm, dy, dz, yaw, pitch (the exit's as-built axis), pivot distance
    lj = ca.SX.sym("lj", n)
    ld = ca.SX.sym("ld", n)
    ee = ca.SX.sym("ee", 4)  # centre of mass (3) in the tip frame, TCP offset mm
    mass = ca.SX.sym("mass", 2 * G + 3)  # g: the free mass at each node, the end-effector's, the payload's
    cx, cy, cz = [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]
    p = [ca.SX(0.0), ca.SX(0.0), ca.SX(0.0)]
    pts, pivots, axes, frames = [p], [], [], []
    g = 0

    def add(v: list, w: list, s: ca.SX) -> list:
        return [v[i] + s * w[i] for i in range(3)]

    def lin(a: ca.SX, v: list, b: ca.SX, w: list) -> list:
        return [a * v[i] + b * w[i] for i in range(3)]

    for k, ns in enumerate(n_segments):
        for _ in range(ns):
            for axis in (0, 1):
                f = phi[g]
                a = 0.5 * lj[k] * kinematics.half_tan_ratio(kinematics._CA, f)
                p = add(p, cx, a)
                pts.append(p)
                pivots.append(p)
                c, s = ca.cos(f), ca.sin(f)
                if axis == 0:
                    axes.append([-cy[0], -cy[1], -cy[2]])
                    cx, cz = lin(c, cx, s, cz), lin(-s, cx, c, cz)
                else:
                    axes.append(list(cz))
                    cx, cy = lin(c, cx, s, cy), lin(-s, cx, c, cy)
                p = add(p, cx, a + ld[k])
                pts.append(p)
                g += 1
        frames.append((cx, cy, cz, p))
    behind, dy, dz, yaw, pitch, dpiv = (place[i] for i in range(6))

    def rot(yaw_: ca.SX, pitch_: ca.SX) -> ca.SX:
        cy_, sy_ = ca.cos(yaw_), ca.sin(yaw_)
        cp_, sp_ = ca.cos(pitch_), ca.sin(pitch_)
        Rz = ca.vertcat(ca.horzcat(cy_, -sy_, 0), ca.horzcat(sy_, cy_, 0), ca.horzcat(0, 0, 1))
        Ry = ca.vertcat(ca.horzcat(cp_, 0, -sp_), ca.horzcat(0, 1, 0), ca.horzcat(sp_, 0, cp_))
        return Rz @ Ry

    Rm, Rt = rot(yaw, pitch), rot(psi[1], psi[0])
    R = Rm @ Rt
    piv = ca.vertcat(-dpiv, 0, 0)
    tmis = ca.vertcat(0, dy, dz)

    def placed(v: list) -> ca.SX:
        return Rm @ (Rt @ (ca.vertcat(v[0] - behind, v[1], v[2]) - piv) + piv) + tmis

    tcx, tcy, tcz, tp = frames[-1]
    com = [tp[i] + ee[0] * tcx[i] + ee[1] * tcy[i] + ee[2] * tcz[i] for i in range(3)]
    tcp = [tp[i] + ee[3] * tcx[i] for i in range(3)]
    out_frames = []
    for fcx, fcy, fcz, fp in frames:
        Rf = R @ ca.horzcat(ca.vertcat(*fcx), ca.vertcat(*fcy), ca.vertcat(*fcz))
        out_frames.append(ca.vertcat(ca.reshape(Rf, 9, 1), placed(fp)))
    P = [placed(v) for v in pts]
    tcp_p, com_p = placed(tcp), placed(com)
    # gravity: for a joint turning about axis a through pivot c, dV/dphi = g (a x (S - M c))_z, with S and M the
    # first moment and the mass of everything beyond it; the tilt turns all of it about the pivot in the guide
    S = mass[2 * G + 1] * com_p + mass[2 * G + 2] * tcp_p
    M = mass[2 * G + 1] + mass[2 * G + 2]
    dphi = [ca.SX(0.0)] * G
    for gi in range(G - 1, -1, -1):
        face = 2 + 2 * gi  # the disk face after the pivot (every node after it is already in)
        S = S + mass[face] * P[face]
        M = M + mass[face]
        c = placed(pivots[gi])
        a = R @ ca.vertcat(*axes[gi])
        lever = S - M * c
        dphi[gi] = _G * (a[0] * lever[1] - a[1] * lever[0])
        S = S + mass[1 + 2 * gi] * P[1 + 2 * gi]  # the pivot's own node counts for the joints before it
        M = M + mass[1 + 2 * gi]
    cp = Rm @ piv + tmis
    lv = S - M * cp
    a_pitch = Rm @ (rot(psi[1], 0) @ ca.vertcat(0, -1, 0))
    a_yaw = Rm @ ca.vertcat(0, 0, 1)
    dpsi = _G * ca.vertcat(a_pitch[0] * lv[1] - a_pitch[1] * lv[0], a_yaw[0] * lv[1] - a_yaw[1] * lv[0])
    inputs = ca.vertcat(phi, psi, place, lj, ld, ee, mass)
    f = ca.Function(
        f"true_fk_{n}_{G}",
        [inputs],
        [ca.horzcat(*P), ca.horzcat(*out_frames), tcp_p, ca.vertcat(*dphi), dpsi],
        ["in"],
        ["points", "frames", "tcp", "dV_dphi", "dV_dpsi"],
    )
    return FastEval(f)


# ----------------------------------------------------------------------------- the arm
@dataclass(frozen=True)
class TrueState:
    """The as-built arm's equilibrium at one instant (base frame, mm, rad, N)."""

    q_equiv: np.ndarray  # (n, 2) each section's total bend out of the guide (its lumps' sum)
    lump_rad: np.ndarray  # (V,) the lumps' joint angles
    tilt_rad: np.ndarray  # (2,) pitch, yaw of the arm in the guide's play
    backbone_mm: np.ndarray  # (481, 3)
    section_frames: np.ndarray  # (n, 4, 4)
    tip_pose: np.ndarray  # 4x4
    tcp_pose: np.ndarray  # 4x4
    tension_n: np.ndarray  # (4n,) at the spools (the load cells)
    feed_mm: float  # true feed out of the guide
    iterations: int
    residual: float  # largest residual moment left, N mm
    faults: tuple[str, ...]


class ArmPhysics:
    """The as-built arm's physics for one payload; keeps the last shape and the cables' slip.

    Args:
        arm: the robot file's arm (nominal).
        as_built: how this arm was built.
        payload_g: payload at the TCP besides the end-effector, g.
    """

    def __init__(self, arm: Arm, as_built: AsBuilt, payload_g: float = 0.0) -> None:
        self.arm = arm
        self.ab = as_built
        self.true = as_built.true_arm(arm)
        self.payload_g = float(payload_g)
        t = self.true
        self.lay = lay = _layout(t, as_built)
        self.n_cables = 4 * t.n_sections
        self.cables = _cable_function(self.n_cables, lay.n_vars, tuple(lay.p_var.tolist()), tuple(lay.p_cable.tolist()))
        self.fk = _fk_function(tuple(s.n_segments for s in t.sections))
        self._geo = np.column_stack([lay.p_lj, lay.p_ya, lay.p_za, lay.p_yb, lay.p_zb]).reshape(-1)
        self._lj = np.array([s.joint_length_mm for s in t.sections])
        self._ld = np.array([s.disk_thickness_mm for s in t.sections])
        self._ee = np.array([*as_built.end_effector_com_mm, t.end_effector.length_mm], dtype=float)
        self.total_mm = float(t.total_length_mm)
        self.k_cable = np.asarray(as_built.cable_stiffness_n_per_mm) * self.total_mm  # EA, N
        # rest lengths: set at assembly for the pretension, straight arm fully fed, spools at zero
        self.length_ref = self._free_lengths(np.zeros(lay.n_vars), self._counts(self.total_mm)[0])[0] + lay.cable_disk_mm
        self.rest0 = self.length_ref * (1.0 - np.asarray(as_built.pretension_n) / self.k_cable)
        self.slip = CableSlip(self.n_cables)
        self.mu = np.asarray(as_built.friction_per_rad, dtype=float)
        self.spool_zero_mm = np.asarray(as_built.spool_zero_mm, dtype=float)  # until homed (:meth:`home`)
        self._x = np.zeros(lay.n_vars)
        self._psi = np.zeros(2)
        self._last_rest: np.ndarray | None = None
        self._limits = np.asarray(t.joint_limits_rad)
        self.psi_max = float(as_built.guide_play_mm) / float(as_built.guide_length_mm)
        self.tilts = self.psi_max > 0.0  # a guide without play holds the arm on its axis
        self.k_tilt = float(as_built.guide_settle_moment_nmm) / self.psi_max if self.tilts else 0.0
        self._feed_key: float | None = None
        self._feed_cache: tuple[np.ndarray, ...] = ()

    # ------------------------------------------------------------------ geometry at a feed
    def _counts(self, feed_mm: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Per lump variable: the number of its joints out of the guide, in the guide and on the drum,
        and per gap the fraction out of the guide (smooth over a joint's length)."""
        lay = self.lay
        s_exit = self.total_mm - feed_mm
        s_t = s_exit - self.ab.guide_length_mm
        # a joint leaves the guide over its own length; it takes the coil's bend over a segment (the
        # segment beyond it laid on the drum)
        w_out = np.clip((lay.gap_s - s_exit) / lay.gap_lj + 0.5, 0.0, 1.0)
        w_drum = np.clip((s_t - lay.gap_s) / lay.gap_seg_mm + 0.5, 0.0, 1.0)
        w_guide = np.clip(1.0 - w_out - w_drum, 0.0, 1.0)
        V = lay.n_vars
        return (
            np.bincount(lay.gap_var, weights=w_out, minlength=V),
            np.bincount(lay.gap_var, weights=w_guide, minlength=V),
            np.bincount(lay.gap_var, weights=w_drum, minlength=V),
            w_out,
        )

    def helix_angle_rad(self) -> float:
        """The angle the coil climbs the drum at, rad: atan(p / (2 pi R)) of the as-built drum."""
        return math.atan2(self.ab.helix_pitch_mm, 2.0 * math.pi * self.ab.coil_radius_mm)

    def coil_curvature_per_mm(self) -> float:
        """The coil's curvature on the as-built drum, 1/mm: a helix's, R / (R^2 + (p / 2 pi)^2)."""
        c = self.ab.helix_pitch_mm / (2.0 * math.pi)
        return self.ab.coil_radius_mm / (self.ab.coil_radius_mm**2 + c * c)

    def helix_turn_mm(self) -> float:
        """Arc length of one turn of the coil, mm: sqrt((2 pi R)^2 + p^2)."""
        return math.hypot(2.0 * math.pi * self.ab.coil_radius_mm, self.ab.helix_pitch_mm)

    def _imposed(self) -> tuple[np.ndarray, np.ndarray]:
        """Per lump variable, the joint angle the guide and the drum impose (rad): the guide levels the
        helix's climb over its length (gap-1 joints, down), the drum bends the coil toward itself (gap-2, -y)."""
        ab = self.ab
        lay = self.lay
        seg = np.bincount(lay.gap_var, weights=lay.gap_seg_mm, minlength=lay.n_vars) / np.bincount(lay.gap_var, minlength=lay.n_vars)
        axis = np.arange(lay.n_vars) % 2
        guide = np.where(axis == 0, -self.helix_angle_rad() / ab.guide_length_mm * seg, 0.0)
        drum = np.where(axis == 1, -self.coil_curvature_per_mm() * seg, 0.0)
        return guide, drum

    def _free_lengths(self, x: np.ndarray, n_free: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Each cable's length across the joints counted in ``n_free`` (C,), and dL_c / dx_v (C, V)."""
        L, J = self.cables(np.concatenate([x, n_free, self._geo]))
        return np.array(L).reshape(-1), np.array(J)

    def _at_feed(self, feed: float) -> tuple[np.ndarray, ...]:
        """What depends on the feed only (cached): the joint counts, the cables' length behind the exit,
        the wrap there per lump, the joints' stiffness out of the guide."""
        if self._feed_key == feed:
            return self._feed_cache
        lay = self.lay
        n_free, n_guide, n_drum, w_out = self._counts(feed)
        guide, drum = self._imposed()
        imposed = self._free_lengths(guide, n_guide)[0] + self._free_lengths(drum, n_drum)[0] + lay.cable_disk_mm
        wrap_behind = n_guide * np.abs(guide) + n_drum * np.abs(drum)
        kj = np.bincount(lay.gap_var, weights=lay.gap_k * w_out, minlength=lay.n_vars)
        node_w = np.where(lay.node_gap >= 0, w_out[np.maximum(lay.node_gap, 0)], 0.0)
        self._feed_key = feed
        self._feed_cache = (n_free, w_out, imposed, wrap_behind, kj, lay.node_mass_g * node_w)
        return self._feed_cache

    def _wrap_before(self, x: np.ndarray, n_free: np.ndarray, wrap_behind: np.ndarray) -> np.ndarray:
        """Wrap from the spool to the middle of each lump (V,), rad, the same for every cable crossing it."""
        per_var = n_free * np.sqrt(x * x + 1e-8) + wrap_behind
        per_lump = np.bincount(self.lay.var_lump, weights=per_var)
        before = np.concatenate([[0.0], np.cumsum(per_lump)[:-1]]) + 0.5 * per_lump
        return PACK_WRAP_RAD + before[self.lay.var_lump]

    # ------------------------------------------------------------------ spools
    def cable_pulls_mm(self, motor_spools_mm: np.ndarray) -> np.ndarray:
        """What each cable's spool has taken in (C,), mm, from the motors' true positions (2n,)."""
        s = np.asarray(self.ab.spool_radius_scale) * (np.asarray(motor_spools_mm, dtype=float) - self.spool_zero_mm)
        out = np.empty(self.n_cables)
        out[0::2] = s
        out[1::2] = -s
        return out

    def rest_pulls_mm(self, motor_feed_mm: float) -> np.ndarray:
        """What each pair's spool must take in (2n,) mm for the arm to rest at this feed: straight out of
        the guide, each pair's two cables equally stretched."""
        n_free, _w, imposed, *_ = self._at_feed(self._true_feed(motor_feed_mm))
        e0 = self._free_lengths(np.zeros(self.lay.n_vars), n_free)[0] + imposed - self.rest0  # stretch with the spools at zero
        return 0.5 * (e0[1::2] - e0[0::2])  # pull the first in by s, pay the second out by s

    def home(self, motor_feed_mm: float, encoder_mm: np.ndarray) -> None:
        """Home the spools: with the arm at rest at this feed, the encoders are set to read ``encoder_mm``
        (2n,) (the installer's procedure: tension each pair, then set the reading the controller expects).
        The homing's own error is the as-built ``spool_zero_mm``."""
        s = self.rest_pulls_mm(motor_feed_mm)
        self.spool_zero_mm = (
            np.asarray(encoder_mm, dtype=float) - s / np.asarray(self.ab.spool_radius_scale) + np.asarray(self.ab.spool_zero_mm)
        )

    def _true_feed(self, motor_feed_mm: float) -> float:
        return float(self.ab.drum_feed_scale) * float(motor_feed_mm)

    # ------------------------------------------------------------------ equilibrium
    def solve(self, motor_spools_mm: np.ndarray, motor_feed_mm: float, *, max_iter: int = 6, tol_rad: float = 1e-6) -> TrueState:
        """The arm's equilibrium for the motors' true spool positions (2n,) mm and drum feed mm.

        Newton's method on the lumps' angles and the tilt in the guide, warm-started from the last
        shape; the Jacobian has the joints', the cables' and the guide's stiffness (gravity's own is
        left out, so convergence is linear, with a rate of gravity against the cables, ~1e-2).
        """
        feed = self._true_feed(motor_feed_mm)
        n_free, w_out, imposed, wrap_behind, kj, node_m = self._at_feed(feed)
        rest = self.rest0 - self.cable_pulls_mm(motor_spools_mm)
        x, psi = self._x.copy(), self._psi.copy()
        f = np.exp(-(self.mu * self.slip.slip)[:, None] * self._wrap_before(x, n_free, wrap_behind)[None, :])  # (C, V)
        kc = self.k_cable / (self.length_ref * f.mean(axis=1))
        place = self._placement(feed)
        it, res = 0, math.inf
        for it in range(1, max_iter + 1):  # noqa: B007 - the count is reported
            L, J = self._free_lengths(x, n_free)
            e = L + imposed - rest
            root = np.sqrt(e * e + _SLACK_MM**2)
            T = kc * 0.5 * (e + root)
            dT = kc * 0.5 * (1.0 + e / root)
            out = self._fk(x, psi, w_out, place, node_m)
            gx, gpsi = out[3], out[4]
            r_x = kj * x + gx + ((T[:, None] * f) * J).sum(axis=0)
            r_p, h_p = self._tilt_terms(psi, gpsi)
            H = (J * f).T @ (dT[:, None] * J)
            H[np.diag_indices_from(H)] += kj + 1e-6
            dx = np.linalg.solve(H, -r_x)
            dpsi = -r_p / h_p if self.tilts else np.zeros(2)
            x += dx
            psi += dpsi
            res = float(max(np.abs(r_x).max(), np.abs(r_p).max() if self.tilts else 0.0))
            if max(np.abs(dx).max(), np.abs(dpsi).max()) < tol_rad:
                break
        out = self._fk(x, psi, w_out, place, node_m)
        L, _J = self._free_lengths(x, n_free)
        e = L + imposed - rest
        T = kc * 0.5 * (e + np.sqrt(e * e + _SLACK_MM**2))
        self._update_slip(rest, T, self._wrap_before(x, n_free, wrap_behind))
        self._x, self._psi = x, psi
        return self._state(x, psi, out, T, feed, it, res, n_free)

    def _placement(self, feed: float) -> np.ndarray:
        ab = self.ab
        return np.array(
            [
                self.total_mm - feed,
                ab.exit_offset_mm[0],
                ab.exit_offset_mm[1],
                ab.exit_angle_rad[0],
                ab.exit_angle_rad[1],
                0.5 * ab.guide_length_mm,
            ]
        )

    def _fk(self, x: np.ndarray, psi: np.ndarray, w_out: np.ndarray, place: np.ndarray, node_m: np.ndarray) -> list[np.ndarray]:
        """The compiled chain at these lump angles: points, frames, TCP, and gravity's gradient in the
        lump angles (V,) and the tilt (2,), N mm/rad."""
        phi = w_out * x[self.lay.gap_var]
        inp = np.concatenate([phi, psi, place, self._lj, self._ld, self._ee, node_m, [self.ab.end_effector_mass_g, self.payload_g]])
        pts, fr, tcp, dphi, dpsi = (np.array(o) for o in self.fk(inp))
        gx = np.bincount(self.lay.gap_var, weights=dphi.reshape(-1) * w_out, minlength=self.lay.n_vars)
        return [pts, fr, tcp, gx, dpsi.reshape(-1)]

    def _tilt_terms(self, psi: np.ndarray, g_psi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Residual and curvature of the tilt in the guide: its friction, its walls, gravity's moment."""
        a = np.sqrt(psi * psi + 1e-12)
        u = (a - self.psi_max) / _WALL_SMOOTH_RAD
        sp = _WALL_SMOOTH_RAD * np.logaddexp(0.0, u)
        sig = 0.5 * (1.0 + np.tanh(0.5 * u))
        da = psi / a
        r = self.k_tilt * psi + WALL_STIFFNESS_NMM_PER_RAD * sp * sig * da + g_psi
        h = self.k_tilt + WALL_STIFFNESS_NMM_PER_RAD * (sig * sig + sp * sig * (1 - sig) / _WALL_SMOOTH_RAD)
        return r, h

    def _update_slip(self, rest: np.ndarray, T: np.ndarray, wrap: np.ndarray) -> None:
        """Advance each cable's slip by what its spool took in since the last shape."""
        if self._last_rest is not None:
            pulled = self._last_rest - rest  # the rest length shortens when the spool takes cable in
            theta = float(wrap.max()) if wrap.size else 0.0
            band = 2.0 * (1.0 - np.exp(-self.mu * theta)) * np.maximum(T, 1e-3) * self.length_ref / self.k_cable
            self.slip.update(pulled, band)
        self._last_rest = rest

    def _state(
        self, x: np.ndarray, psi: np.ndarray, out: list[np.ndarray], T: np.ndarray, feed: float, it: int, res: float, n_free: np.ndarray
    ) -> TrueState:
        lay = self.lay
        t = self.true
        n = t.n_sections
        pts, fr, tcp_p, _gx, _gpsi = out
        frames = np.tile(np.eye(4), (n, 1, 1))
        for k in range(n):
            frames[k, :3, :3] = fr[:9, k].reshape(3, 3, order="F")
            frames[k, :3, 3] = fr[9:12, k]
        tip = frames[-1].copy()
        tcp = tip.copy()
        tcp[:3, 3] = tcp_p.reshape(-1)
        q_equiv = np.zeros((n, 2))
        np.add.at(q_equiv, (lay.var_section, np.arange(lay.n_vars) % 2), n_free * x)
        faults: list[str] = []
        over = np.abs(q_equiv) > self._limits[:, None] + 1e-9
        for k, j in zip(*np.nonzero(over), strict=True):
            faults.append(
                f"section {int(k)} beta{int(j) + 1} = {math.degrees(q_equiv[k, j]):.1f} deg beyond the joint limit of "
                f"+-{math.degrees(self._limits[k]):.1f} deg"
            )
        lim = t.cable.tension_limit_n
        for i in np.flatnonzero(lim < T):
            faults.append(f"cable {int(i)}: tension {T[i]:.1f} N exceeds the limit of {lim:g} N")
        return TrueState(
            q_equiv=q_equiv,
            lump_rad=x.copy(),
            tilt_rad=psi.copy(),
            backbone_mm=pts.T.copy(),
            section_frames=frames,
            tip_pose=tip,
            tcp_pose=tcp,
            tension_n=T.copy(),
            feed_mm=feed,
            iterations=it,
            residual=res,
            faults=tuple(faults),
        )


def _rot(yaw: float, pitch: float) -> np.ndarray:
    """Rz(yaw) @ Ry(-pitch): the heading (cos yaw cos pitch, sin yaw cos pitch, sin pitch)."""
    cy, sy, cp, sp = math.cos(yaw), math.sin(yaw), math.cos(pitch), math.sin(pitch)
    return np.array([[cy, -sy, 0.0], [sy, cy, 0.0], [0.0, 0.0, 1.0]]) @ np.array([[cp, 0.0, -sp], [0.0, 1.0, 0.0], [sp, 0.0, cp]])
