"""Calibration's identification: a model of the tracked TCP with the arm's parameters as inputs, and its fit.

``onwing calibrate`` moves the pack through poses, at several feeds and payloads, and the tip
tracker measures the TCP at each (:mod:`executive.characterisation.calibration`). Here the
controller's own model of the arm (``skills.models``: the spool map, the coil's bend, the
deflection, the kinematics, the exit) predicts each measurement from the spools' encoder readings,
the drum's feed and the payload, with the parameters calibration identifies as inputs
(:data:`GROUPS`), and :func:`fit` finds the parameters that make it predict best (scipy's least
squares, the documented tolerances as a prior).

The model is evaluated with numpy on a trial :class:`~skills.models.arm.Arm` that carries the
trial values (:func:`calibrated_arm`: the very fields and ``calibration:`` block the calibrated
robot file will hold, so the fit's model and the controller's are one model), through the
models' generic numpy paths (``cables.cable_lengths_generic``, ``kinematics.chain``,
``drum.coil_bend_q``, ``drum.exit_transform``, ``insertion.cable_pulls_mm``). Nothing is compiled
per trial: the compiled functions of the design's arm serve the Newton steps of the inverse spool
map and the deflection's stiffness and gravity terms, where the trial values enter as factors
(the levers' gains on the cables' Jacobian, the masses on gravity's). The Jacobian of the fit is
built by the chain rule through the configuration (the spool parameters, the levers, the coil's and
the deflection's parameters) and by finite differences of the cheap last stage (the kinematics
and the exit) for the rest.

One measurement's model, at drum reading ``d``, encoder readings ``e``, payload ``m``:

1. the arm's feed ``f = s_f (d + b)``: the drum's feed scale, and the gear's backlash ``b`` when
   the feed was last moved inward (the arm lags the motor by half the dead band);
2. the sections not wholly out of the guide take the coil's and the guide's bend (or are held
   straight) as the pack imposes it (``drum.coil_bend_q``); the cable pulls ``scale (e - zero)``
   set the free sections' bends through the spool map (with each section's lever gain),
   coupling included;
3. the free sections deflect under gravity, the end-effector and the payload (the compliance
   scale) and give up part of their bend to their cables' stretch (each section's bend
   compliance): ``statics.deflection_q``'s model;
4. the kinematics of the trial arm (its section lengths) and the placement at the exit (its tilt
   in the guide's play, the exit's offset and angle) give the TCP.

Units: mm, rad, g; angles in degrees only in the names of the report and the robot file.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from skills.models import cables, drum, insertion, kinematics, statics
from skills.models.arm import Arm, Calibration
from skills.models.kinematics import _NP

__all__ = [
    "Group",
    "GROUPS",
    "GROUP_NAMES",
    "Measurement",
    "MeasurementModel",
    "FitResult",
    "nominal_values",
    "calibrated_arm",
    "fit",
]

_G = statics.G_N_PER_G


@dataclass(frozen=True)
class Group:
    """One group of parameters calibration can identify.

    Attributes:
        name: the group's name (the report's and ``--groups``'), unit in the name.
        size: "sections" (n), "spools" (2n), or a count.
        prior_sd: the design's tolerance on each value (one standard deviation), in the
            group's internal unit: the fit's prior (``docs/as-built.md`` lists the tolerances).
        what: one line for the report.
        truth: how a simulator's as-built arm gives the true value: "as-built" (a field of the
            as-built file), "equivalent" (its ``model_equivalent`` block: the value in the
            controller model's terms) or "" (a lumped parameter with no counterpart in the truth).
        needs: what in the measurements informs it ("" anything; "feeds": poses at partial
            feeds; "payloads": poses with a payload).
        lower: the smallest value the model takes (a compliance is not negative).
        default: identified when all groups are asked for (``--groups all``).
    """

    name: str
    size: str | int
    prior_sd: float
    what: str
    truth: str
    needs: str = ""
    lower: float = -math.inf
    default: bool = True

    def count(self, arm: Arm) -> int:
        """The group's number of values for ``arm``."""
        if self.size == "sections":
            return arm.n_sections
        if self.size == "spools":
            return arm.n_dof
        return int(self.size)


#: every parameter group, in the fit's order
GROUPS: tuple[Group, ...] = (
    Group("section_length_mm", "sections", 0.15, "each section's length", "as-built"),
    Group("cable_lever_scale", "spools", 0.006, "the spool map's gain per section and axis (the cable holes' radii)", "equivalent"),
    Group("spool_zero_mm", "spools", 0.1, "each spool's encoder reading at the straight, weightless arm", "equivalent"),
    Group("spool_scale", "spools", 0.003, "mm of cable per mm of each spool's encoder (its radius)", "as-built"),
    Group("end_effector_mass_g", 1, 2.0, "the end-effector's mass", "as-built"),
    Group("compliance_scale", 1, 1.0, "the deflection under gravity and payloads (statics' linear model)", "", "payloads", 0.05),
    # not by default: on the as-built arm it took up the gain errors the levers carry, at values (up to 7) where
    # the command's inverse (I - B)^-1 in insertion.spools_for is near singular and drove the arm into a fault
    Group("bend_compliance_scale", "sections", 3.0, "per section, the bend its cables' stretch gives up", "", lower=0.0, default=False),
    Group("exit_offset_mm", 2, 0.2, "(dy, dz) of the guide exit's axis, the arm on the guide's wall", "equivalent"),
    Group("exit_angle_rad", 2, 2.0e-3, "(yaw, pitch) of the guide exit's axis, the arm on the guide's wall", "equivalent"),
    Group("coil_radius_mm", 1, 0.5, "the coil's radius on the drum", "as-built", "feeds"),
    Group("helix_pitch_mm", 1, 0.3, "the coil's helix pitch", "as-built", "feeds"),
    Group("guide_length_mm", 1, 1.0, "the guide's length, tangent point to exit", "as-built", "feeds"),
    Group("drum_feed_scale", 1, 1.0e-3, "mm of arm fed per mm of the drum's encoder", "as-built", "feeds"),
    Group(
        "drum_backlash_mm", 1, 0.2, "how far the arm lags the drum after it fed inward (half the gear's dead band)", "equivalent", "feeds"
    ),
)
GROUP_NAMES = tuple(g.name for g in GROUPS)
_BY_NAME = {g.name: g for g in GROUPS}


def nominal_values(arm: Arm) -> dict[str, np.ndarray]:
    """Every group's value for the arm as its robot file has it (the fit's prior mean)."""
    cal = arm.calibration
    n, m = arm.n_sections, arm.n_dof
    return {
        "section_length_mm": np.array(arm.section_lengths_mm, dtype=float),
        "cable_lever_scale": cal.lever_scales(m).copy(),
        "spool_zero_mm": cal.spool_zeros(m).copy(),
        "spool_scale": cal.spool_scales(m).copy(),
        "end_effector_mass_g": np.array([arm.end_effector.mass_g]),
        "compliance_scale": np.array([arm.compliance_scale]),
        "bend_compliance_scale": cal.bend_compliances(n).copy(),
        "exit_offset_mm": np.array(cal.exit_offset_mm, dtype=float),
        "exit_angle_rad": np.array(cal.exit_angle_rad, dtype=float),
        "coil_radius_mm": np.array([arm.drum.coil_radius_mm]),
        "helix_pitch_mm": np.array([arm.drum.helix_pitch_mm]),
        "guide_length_mm": np.array([drum.guide_length_mm(arm)]),
        "drum_feed_scale": np.array([cal.drum_feed_scale]),
        "drum_backlash_mm": np.array([0.5 * arm.drum.backlash_rad * arm.drum.coil_radius_mm]),
    }


def calibrated_arm(arm: Arm, values: dict[str, np.ndarray], identified: str = "") -> Arm:
    """``arm`` with these values: the identified fields replaced, the ``calibration:`` block filled in.

    ``calibration.design`` keeps the design's values the fields replace (from ``arm``'s own
    record when it is already calibrated), so :meth:`Arm.as_designed` still gives the design.
    The guide's play is written as the design's (its own default follows the helix pitch).
    """
    design = arm.as_designed()
    v = values
    secs = []
    for k, s in enumerate(arm.sections):
        length = float(v["section_length_mm"][k])
        secs.append(dataclasses.replace(s, length_mm=length, disk_thickness_mm=(length / s.n_segments - 2.0 * s.joint_length_mm) / 2.0))
    ee = dataclasses.replace(arm.end_effector, mass_g=float(v["end_effector_mass_g"][0]))
    dr = dataclasses.replace(arm.drum, coil_radius_mm=float(v["coil_radius_mm"][0]), helix_pitch_mm=float(v["helix_pitch_mm"][0]))
    cal = Calibration(
        spool_zero_mm=tuple(float(x) for x in v["spool_zero_mm"]),
        spool_scale=tuple(float(x) for x in v["spool_scale"]),
        cable_lever_scale=tuple(float(x) for x in v["cable_lever_scale"]),
        exit_offset_mm=(float(v["exit_offset_mm"][0]), float(v["exit_offset_mm"][1])),
        exit_angle_rad=(float(v["exit_angle_rad"][0]), float(v["exit_angle_rad"][1])),
        guide_length_mm=float(v["guide_length_mm"][0]),
        guide_play_mm=float(drum.play_mm(design)),
        drum_feed_scale=float(v["drum_feed_scale"][0]),
        bend_compliance_scale=tuple(float(x) for x in v["bend_compliance_scale"]),
        identified=identified,
        design=(
            ("section_length_mm", tuple(float(s.length_mm) for s in design.sections)),
            ("cable_radius_mm", tuple(float(s.cable_radius_mm) for s in design.sections)),
            ("end_effector_mass_g", float(design.end_effector.mass_g)),
            ("coil_radius_mm", float(design.drum.coil_radius_mm)),
            ("helix_pitch_mm", float(design.drum.helix_pitch_mm)),
            ("compliance_scale", float(design.compliance_scale)),
        ),
    )
    return dataclasses.replace(
        arm, sections=tuple(secs), end_effector=ee, drum=dr, compliance_scale=float(v["compliance_scale"][0]), calibration=cal
    )


@dataclass(frozen=True)
class Measurement:
    """One tracked pose: what the pack read and what the tracker saw (base frame, mm).

    Attributes:
        encoder_mm: (2n,) the spools' encoder readings (telemetry), settled.
        drum_mm: the drum's encoder reading (telemetry).
        payload_g: the load mounted at the TCP besides the end-effector, g.
        fed_inward: True when the drum last moved inward before this pose (its backlash shows).
        tcp_mm: (3,) the tracked TCP (mean of the tracker's samples).
        q_rad: (n, 2) the commanded configuration (for the report; the model uses the encoders).
        feed_mm: the commanded feed.
        label: which part of the plan it belongs to ("sweep", "random", "feed 823", "payload 100 g", ...).
    """

    encoder_mm: np.ndarray
    drum_mm: float
    payload_g: float
    fed_inward: bool
    tcp_mm: np.ndarray
    q_rad: np.ndarray
    feed_mm: float
    label: str = ""


def _spool_map(arm: Arm, Q: np.ndarray) -> np.ndarray:
    """Spool positions (N, 2n) of configurations Q (n, 2, N): ``cables.cable_lengths_generic`` in numpy."""
    dl = np.array(cables.cable_lengths_generic(arm, Q, _NP), dtype=float)  # (4n, N)
    return (0.5 * (dl[1::2] - dl[0::2])).T


def _tcp_fk(arm: Arm, q: np.ndarray) -> np.ndarray:
    """The TCP (N, 3) in the kinematic model's frame for configurations q (N, 2n): ``kinematics.chain`` in numpy."""
    Q = q.reshape(len(q), arm.n_sections, 2).transpose(1, 2, 0)
    _pts, _ends, (cx, _cy, _cz), p = kinematics.chain(arm, Q, _NP)
    return (np.array(p, dtype=float) + arm.end_effector.length_mm * np.array(cx, dtype=float)).T


@dataclass
class _State:
    """What one evaluation of the model leaves for its Jacobian."""

    arm: Arm
    feed: np.ndarray  # (N,) the arm's feed
    groups: np.ndarray  # (N,) index of each measurement's feed group
    feeds: np.ndarray  # (F,) the feed groups' feeds
    free: np.ndarray  # (N, 2n) bool: the DoFs out of the guide
    coil: np.ndarray  # (N, 2n) the imposed bend of the DoFs not out
    qc: np.ndarray  # (N, 2n) the spools' bend of the free DoFs (0 elsewhere)
    q: np.ndarray  # (N, 2n) after the deflection, the held sections straight
    K: list[np.ndarray] = field(default_factory=list)  # per measurement, the free block of the stiffness
    C: list[np.ndarray] = field(default_factory=list)  # per measurement, the cables' part J^T K_c J (design's levers), (2n, 2n)
    tau: np.ndarray | None = None  # (N, 2n) gravity's generalised force (compliance 1)
    dz_com: np.ndarray | None = None  # (N, 2n) the end-effector's centre of mass's height, d/dq
    tcp_fk: np.ndarray | None = None  # (N, 3)
    tcp: np.ndarray | None = None  # (N, 3)


class MeasurementModel:
    """The tracked TCP of each measurement as a function of the parameters (module docstring).

    Args:
        arm: the robot file the pack was driven with (the design's compiled functions serve the
            Newton steps and the deflection's stiffness; its values are the prior).
        measurements: the tracked poses.
    """

    def __init__(self, arm: Arm, measurements: Sequence[Measurement]) -> None:
        if not measurements:
            raise ValueError("no measurements to fit")
        self.arm = arm
        self.ms = list(measurements)
        self.N = len(self.ms)
        self.encoder = np.array([m.encoder_mm for m in self.ms], dtype=float)
        self.drum = np.array([m.drum_mm for m in self.ms], dtype=float)
        self.payload = np.array([m.payload_g for m in self.ms], dtype=float)
        self.inward = np.array([m.fed_inward for m in self.ms], dtype=float)
        self.y = np.array([m.tcp_mm for m in self.ms], dtype=float)
        self.nominal = nominal_values(arm)
        self._base = arm.as_designed() if arm.is_calibrated else arm
        # the Newton steps' matrices: the design's spool Jacobian at the commanded shapes
        self._J = np.array([cables.spool_jacobian(self._base, self._q_guess(m)) for m in self.ms])
        self._Jinv: dict[bytes, np.ndarray] = {}
        self._warm = np.array([self._q_guess(m).reshape(-1) for m in self.ms])
        # which sections are out of the guide, in the guide or behind it: as commanded (the plan's
        # feeds keep clear of the sections' ends, and at full feed a length's change must not
        # push the base section into the guide)
        self.free = np.array([np.repeat(~insertion.unfed_sections(self._base, m.feed_mm), 2) for m in self.ms])
        self.held = np.array([np.repeat(insertion.held_sections(self._base, m.feed_mm), 2) for m in self.ms])
        self.kj = np.repeat([s.section_stiffness_nmm_per_rad for s in arm.sections], 2)
        self.kc = np.asarray(statics.cable_stiffness_n_per_mm(self._base))

    def _q_guess(self, m: Measurement) -> np.ndarray:
        """The commanded shape with the coil's bend: near the spools' configuration."""
        return np.asarray(m.q_rad, dtype=float).reshape(self.arm.n_sections, 2) + drum.coil_bend_q(self._base, m.feed_mm)

    # ------------------------------------------------------------------ evaluation
    def tcp(self, values: dict[str, np.ndarray]) -> np.ndarray:
        """The model's TCP (N, 3), mm, for these parameter values."""
        return self._evaluate(values).tcp  # type: ignore[return-value]

    def _chord_inverse(self, free: np.ndarray) -> np.ndarray:
        key = free.tobytes()
        if key not in self._Jinv:
            inv = np.zeros_like(self._J)
            for i in range(self.N):
                idx = np.flatnonzero(free[i])
                if idx.size:
                    inv[i][np.ix_(idx, idx)] = np.linalg.inv(self._J[i][np.ix_(idx, idx)])
            self._Jinv = {key: inv}
        return self._Jinv[key]

    def _evaluate(self, v: dict[str, np.ndarray]) -> _State:
        arm = self.arm
        at = calibrated_arm(arm, v)
        feed = insertion.arm_feed_mm(at, 1.0) * (self.drum + float(v["drum_backlash_mm"][0]) * self.inward)
        feeds, groups = np.unique(np.round(feed, 9), return_inverse=True)
        coil = np.array([drum.coil_bend_q(at, f).reshape(-1) for f in feeds])[groups]
        free = self.free
        pulls = insertion.cable_pulls_mm(at, self.encoder)
        qc = self._solve_spools(at, pulls, free, coil)
        st = _State(arm=at, feed=feed, groups=groups, feeds=feeds, free=free, coil=coil, qc=qc, q=qc.copy())
        self._deflect(st, v)
        st.q[self.held] = 0.0
        st.tcp_fk = _tcp_fk(at, st.q)
        st.tcp = self._place(at, st.tcp_fk, feed, feeds, groups)
        return st

    def _solve_spools(self, at: Arm, pulls: np.ndarray, free: np.ndarray, coil: np.ndarray) -> np.ndarray:
        """The free DoFs' bends that the pulls give, the others at the pack's imposed bend (chord Newton)."""
        inv = self._chord_inverse(free)
        q = np.where(free, self._warm, coil)
        n = self.arm.n_sections
        for _ in range(60):
            r = np.where(free, _spool_map(at, q.reshape(self.N, n, 2).transpose(1, 2, 0)) - pulls, 0.0)
            dq = np.einsum("nij,nj->ni", inv, r)
            q -= dq
            if float(np.abs(dq).max()) < 1e-12:
                break
        self._warm = np.where(free, q, self._warm)
        return np.where(free, q, 0.0)

    def _deflect(self, st: _State, v: dict[str, np.ndarray]) -> None:
        """Step 3: the free DoFs deflect under gravity and give up bend to the cables' stretch."""
        n = self.arm.n_sections
        lever = v["cable_lever_scale"]
        s_g = float(v["compliance_scale"][0])
        bend = np.repeat(v["bend_compliance_scale"], 2) * self.kj
        dm = float(v["end_effector_mass_g"][0]) - self._base.end_effector.mass_g
        st.tau = np.zeros((self.N, 2 * n))
        st.dz_com = np.zeros((self.N, 2 * n))
        cev = cables._cables_eval(self._base)
        for i in range(self.N):
            dofs = st.free[i]
            qi = st.qc[i]
            if not dofs.any():
                st.K.append(np.zeros((0, 0)))
                st.C.append(np.zeros((2 * n, 2 * n)))
                continue
            dv, dz_tcp = statics._gravity_grads(self._base, qi.reshape(n, 2))
            dz_tip = kinematics.tip_jacobian(self._base, qi.reshape(n, 2))[2]
            st.dz_com[i] = 0.5 * (dz_tip + dz_tcp)
            st.tau[i] = -(dv + dm * _G * st.dz_com[i] + self.payload[i] * _G * dz_tcp)
            jl = np.asarray(cev(qi)[1])
            C = jl.T @ (self.kc[:, None] * jl)
            st.C.append(C)
            K = (np.diag(self.kj) + lever[:, None] * C * lever[None, :])[np.ix_(dofs, dofs)]  # the levers' gain on the cables' Jacobian
            st.K.append(K)
            st.q[i, dofs] = qi[dofs] + np.linalg.solve(K, (s_g * st.tau[i] - bend * qi)[dofs])

    def _place(self, at: Arm, tcp_fk: np.ndarray, feed: np.ndarray, feeds: np.ndarray, groups: np.ndarray) -> np.ndarray:
        """Step 4's placement: the shift to the exit, the exit's transform (tilt, misalignment)."""
        out = np.empty_like(tcp_fk)
        for j, f in enumerate(feeds):
            sel = groups == j
            T = drum.exit_transform(at, float(f))
            p = tcp_fk[sel] - np.array([insertion.behind_mm(at, float(f)), 0.0, 0.0])
            out[sel] = p @ T[:3, :3].T + T[:3, 3]
        return out

    # ------------------------------------------------------------------ Jacobian
    def jacobian(self, values: dict[str, np.ndarray], groups: Sequence[str], state: _State | None = None) -> np.ndarray:
        """d TCP / d parameters (3N, P) for the parameters of ``groups`` (in their order).

        By the chain rule through the free DoFs' bends (the spools' zeros and scales, the levers,
        the coil's parameters through the imposed bends, the deflection's parameters), plus
        finite differences of the kinematics and the placement at the configuration for the
        parameters they take directly (section lengths, the exit, the feed's scale and lag).
        Accurate to the first order of the trial values' effect on the design's Jacobians.
        """
        st = self._evaluate(values) if state is None else state
        v = values
        at, N, n = st.arm, self.N, self.arm.n_sections
        m = 2 * n
        # d TCP / d q at the configuration (design's compiled Jacobian, placed), (N, 3, m)
        A = np.zeros((N, 3, m))
        for i in range(N):
            R = drum.exit_transform(at, float(st.feed[i]))[:3, :3]
            A[i] = R @ kinematics.tip_jacobian(self._base, st.q[i].reshape(n, 2), tcp=True)[:3]
            A[i][:, self.held[i]] = 0.0
        # d q / d qc on the free DoFs: I - K^-1 diag(bend) (gravity's own change left out), and d qc / d pulls
        bend = np.repeat(v["bend_compliance_scale"], 2) * self.kj
        E = np.zeros((N, m, m))
        inv = self._chord_inverse(st.free)
        for i in range(N):
            dofs = st.free[i]
            E[i] = np.eye(m)
            if dofs.any():
                idx = np.flatnonzero(dofs)
                E[i][np.ix_(idx, idx)] -= np.linalg.solve(st.K[i], np.diag(bend[idx]))
        AE = np.einsum("nij,njk->nik", A, E)  # d TCP / d qc
        AEJ = np.einsum("nij,njk->nik", AE, inv)  # d TCP / d pulls (free pairs)
        cols: list[np.ndarray] = []
        for name in groups:
            cols.append(self._group_jacobian(name, v, st, A, AE, AEJ))
        return np.concatenate(cols, axis=1) if cols else np.zeros((3 * N, 0))

    def _group_jacobian(
        self, name: str, v: dict[str, np.ndarray], st: _State, A: np.ndarray, AE: np.ndarray, AEJ: np.ndarray
    ) -> np.ndarray:
        N, n = self.N, self.arm.n_sections
        m = 2 * n
        at = st.arm
        scale = v["spool_scale"]
        zero = v["spool_zero_mm"]
        if name == "spool_zero_mm":  # pulls = scale (e - zero)
            return (AEJ * (-scale)[None, None, :]).reshape(3 * N, m)
        if name == "spool_scale":
            return (AEJ * (self.encoder - zero)[:, None, :]).reshape(3 * N, m)
        if name == "cable_lever_scale":  # the spool map is affine in the levers: d S / d lever exactly
            Q = st.qc + np.where(st.free, 0.0, st.coil)
            Qr = Q.reshape(N, n, 2).transpose(1, 2, 0)
            base = _spool_map(at, Qr)
            out = np.zeros((3 * N, m))
            lever = v["cable_lever_scale"]
            dq_def = st.q - st.qc  # the deflection: K^-1 (its load), whose K the levers stiffen
            for k in range(m):
                lev = lever.copy()
                lev[k] += 1.0
                vk = dict(v, cable_lever_scale=lev)
                dS = np.where(st.free, _spool_map(calibrated_arm(self.arm, vk), Qr) - base, 0.0)
                col = -np.einsum("nij,nj->ni", AEJ, dS)
                for i in range(N):
                    idx = np.flatnonzero(st.free[i])
                    if idx.size == 0 or not st.free[i][k]:
                        continue
                    CL = st.C[i] * lever[None, :]  # C L
                    dK_D = np.zeros(m)
                    dK_D[k] += CL[k, idx] @ dq_def[i, idx]
                    dK_D += lever * st.C[i][:, k] * dq_def[i, k]
                    col[i] -= A[i][:, idx] @ np.linalg.solve(st.K[i], dK_D[idx])
                out[:, k] = col.reshape(-1)
            return out
        if name == "compliance_scale":
            return self._deflection_column(st, A, lambda i, idx: st.tau[i][idx]).reshape(3 * N, 1)  # type: ignore[index]
        if name == "bend_compliance_scale":
            out = np.zeros((3 * N, n))
            for k in range(n):
                sel = np.zeros(m, dtype=bool)
                sel[2 * k : 2 * k + 2] = True
                out[:, k] = self._deflection_column(st, A, lambda i, idx, s=sel: -(np.where(s, self.kj, 0.0) * st.qc[i])[idx]).reshape(-1)
            return out
        if name in _BY_NAME:
            return self._numeric_column(name, v, st, A, AEJ)
        raise KeyError(name)

    def _deflection_column(self, st: _State, A: np.ndarray, rhs: object) -> np.ndarray:
        """d TCP of a parameter that enters the deflection linearly: A K^-1 (its right-hand side)."""
        out = np.zeros((self.N, 3))
        for i in range(self.N):
            idx = np.flatnonzero(st.free[i])
            if idx.size:
                dq = np.linalg.solve(st.K[i], rhs(i, idx))  # type: ignore[operator]
                out[i] = A[i][:, idx] @ dq
        return out

    def _numeric_column(self, name: str, v: dict[str, np.ndarray], st: _State, A: np.ndarray, AEJ: np.ndarray) -> np.ndarray:
        """Finite differences of the imposed bends (through the coupling), the deflection's mass term
        and the last stage (kinematics, placement) at the configuration, for one group."""
        N, n = self.N, self.arm.n_sections
        m = 2 * n
        g = _BY_NAME[name]
        size = g.count(self.arm)
        out = np.zeros((3 * N, size))
        for k in range(size):
            h = 1e-3 * g.prior_sd
            vk = {key: val.copy() for key, val in v.items()}
            vk[name][k] += h
            at = calibrated_arm(self.arm, vk)
            feed = insertion.arm_feed_mm(at, 1.0) * (self.drum + float(vk["drum_backlash_mm"][0]) * self.inward)
            d = np.zeros((N, 3))
            # the imposed bends of the DoFs not out move the free ones through the coupling
            cache: dict[float, np.ndarray] = {}
            dcoil = np.zeros((N, m))
            for i in range(N):
                f = float(feed[i])
                if f not in cache:
                    cache[f] = drum.coil_bend_q(at, f).reshape(-1)
                dcoil[i] = np.where(st.free[i], 0.0, cache[f] - st.coil[i]) / h
            if np.any(dcoil):
                dS = np.einsum("nij,nj->ni", self._J, dcoil)  # the free pairs' spool change at fixed bends
                d -= np.einsum("nij,nj->ni", AEJ, np.where(st.free, dS, 0.0))
            if name == "end_effector_mass_g":  # the deflection's mass term
                d += self._deflection_column(st, A, lambda i, idx: (float(v["compliance_scale"][0]) * -_G * st.dz_com[i])[idx])  # type: ignore[index]
            tcp_fk = _tcp_fk(at, st.q) if name == "section_length_mm" else st.tcp_fk
            feeds, groups = np.unique(np.round(feed, 9), return_inverse=True)
            d += (self._place(at, tcp_fk, feed, feeds, groups) - st.tcp) / h  # type: ignore[operator]
            out[:, k] = d.reshape(-1)
        return out


# --------------------------------------------------------------------------- the fit
@dataclass
class FitResult:
    """What :func:`fit` found.

    Attributes:
        values: every group's value (the fitted groups identified, the others as given).
        fitted: the groups that were fitted.
        nominal: every group's value before (the robot file's).
        posterior_sd: the fitted parameters' standard deviation after the fit, per group (from
            the Jacobian and the residual's own scatter, so model error counts as noise).
        identifiable: per group, which values the data inform on their own (posterior sd below
            :data:`IDENTIFIED_RATIO` of the prior's); the others stay near the robot file's, moved
            only as far as a combination with others that the data do inform (``weak_directions``).
        weak_directions: the combinations of parameters the data inform least: (what share of
            the prior's spread is left, {parameter: weight}) for the weakest few.
        residual_before_mm, residual_after_mm: (N,) each measurement's TCP error, the robot
            file's model and the calibrated one.
        noise_mm: the per-coordinate scatter the fit weighted the measurements by (the tracker's
            noise at first, then the residual's RMS: the model's own error counts as noise).
        scatter_mm: per part of the plan (the measurements' labels), the residual's RMS per
            coordinate after the fit.
        iterations: Jacobian evaluations of the least-squares solver.
        message: the solver's.
    """

    values: dict[str, np.ndarray]
    fitted: list[str]
    nominal: dict[str, np.ndarray]
    posterior_sd: dict[str, np.ndarray]
    identifiable: dict[str, np.ndarray]
    weak_directions: list[tuple[float, dict[str, float]]]
    residual_before_mm: np.ndarray
    residual_after_mm: np.ndarray
    noise_mm: float
    scatter_mm: dict[str, float]
    iterations: int
    message: str


#: a parameter counts as identified when its posterior sd is below this share of its prior sd
IDENTIFIED_RATIO = 0.6
#: how tightly the fit keeps the sum of the section lengths, mm (one sd of a pseudo-measurement)
TOTAL_LENGTH_SD_MM = 1e-3


def fit(
    model: MeasurementModel,
    groups: Sequence[str],
    *,
    noise_mm: float = 0.02,
    max_iterations: int = 30,
    log: object = None,
) -> FitResult:
    """Fit the parameters of ``groups`` to the measurements (MAP: least squares with the tolerances as a prior).

    The measurements are weighted by their scatter: first the tracker's ``noise_mm``, then
    (second pass) the RMS of the residual the first pass leaves per coordinate, so that the
    model's own error counts as noise and the prior keeps what the data cannot tell apart.
    Values whose posterior spread stays above :data:`IDENTIFIED_RATIO` of their prior's are
    reported as not identifiable on their own: the prior keeps them near the robot file's, and
    they move only within combinations the data inform.

    Raises:
        ValueError: an unknown group.
    """
    from scipy.optimize import least_squares

    bad = [g for g in groups if g not in _BY_NAME]
    if bad:
        raise ValueError(f"unknown parameter group(s) {', '.join(bad)}: choose from {', '.join(GROUP_NAMES)}")
    order = [g for g in GROUP_NAMES if g in groups]
    nom = {k: v.copy() for k, v in model.nominal.items()}
    arm = model.arm
    sizes = [_BY_NAME[g].count(arm) for g in order]
    sd = np.concatenate([np.full(s, _BY_NAME[g].prior_sd) for g, s in zip(order, sizes, strict=True)])
    x0 = np.concatenate([nom[g] for g in order])
    lo = np.concatenate([np.full(s, _BY_NAME[g].lower) for g, s in zip(order, sizes, strict=True)])
    mask = np.ones(x0.size, dtype=bool)  # the parameters fitted (all of them)
    # the sections' lengths keep their sum: at the drum's full travel the arm's base is at the exit (the pack is
    # built so), and the TCP cannot tell the sum from the drum's feed (a straight arm's TCP is the feed ahead)
    total = np.zeros(x0.size)
    if "section_length_mm" in order:
        i0 = sum(s for g, s in zip(order, sizes, strict=True) if GROUP_NAMES.index(g) < GROUP_NAMES.index("section_length_mm"))
        total[i0 : i0 + arm.n_sections] = 1.0 / TOTAL_LENGTH_SD_MM
    total_ref = float(total @ x0)

    def unpack(x: np.ndarray) -> dict[str, np.ndarray]:
        out = {k: v.copy() for k, v in nom.items()}
        i = 0
        for g, s in zip(order, sizes, strict=True):
            out[g] = np.asarray(x[i : i + s], dtype=float).copy()
            i += s
        return out

    def say(text: str) -> None:
        if callable(log):
            log(text)

    state: dict[str, object] = {}
    r_before = np.linalg.norm(model.tcp(nom) - model.y, axis=1)
    labels = np.array([m.label for m in model.ms])
    sigma = np.full(model.N, float(noise_mm))  # per measurement: the scatter it is weighted by
    x = x0.copy()
    njev = 0
    message = ""
    for stage in ("first", "weighted"):
        free = np.flatnonzero(mask)
        w = np.repeat(1.0 / sigma, 3)

        def fun(xf: np.ndarray, free: np.ndarray = free, w: np.ndarray = w) -> np.ndarray:
            xx = x.copy()
            xx[free] = xf
            st = model._evaluate(unpack(xx))
            state["st"], state["x"] = st, xx
            return np.concatenate([((st.tcp - model.y).reshape(-1) * w), (xf - x0[free]) / sd[free], [total @ xx - total_ref]])  # type: ignore[operator]

        def jac(xf: np.ndarray, free: np.ndarray = free, w: np.ndarray = w) -> np.ndarray:
            xx = x.copy()
            xx[free] = xf
            st = state["st"] if np.array_equal(state.get("x"), xx) else None  # type: ignore[arg-type]
            J = model.jacobian(unpack(xx), order, st)[:, free]  # type: ignore[arg-type]
            return np.vstack([J * w[:, None], np.diag(1.0 / sd[free]), total[free][None, :]])

        start = np.maximum(x[free], lo[free] + 1e-9)
        sol = least_squares(
            fun, start, jac=jac, bounds=(lo[free], np.inf), x_scale=sd[free], method="trf", max_nfev=max_iterations, xtol=1e-8, ftol=1e-10
        )
        x[free] = sol.x
        njev += int(sol.njev or 0)
        message = str(sol.message)
        resid = model.tcp(unpack(x)) - model.y
        sigma[:] = max(float(noise_mm), float(np.sqrt(np.mean(resid**2))))
        say(f"fit ({stage} pass): residual RMS {np.sqrt(np.mean(np.sum(resid**2, axis=1))):.3f} mm, {sol.njev} Jacobians")
    vals = unpack(x)
    post = _posterior_sd(model, vals, order, sd, sigma, mask)
    mask = post / sd <= IDENTIFIED_RATIO
    post_g, ident_g = {}, {}
    i = 0
    for g, s in zip(order, sizes, strict=True):
        post_g[g] = post[i : i + s]
        ident_g[g] = mask[i : i + s].copy()
        i += s
    weak_dirs = _weak_directions(model, vals, order, sizes, sd, sigma)
    return FitResult(
        values=vals,
        fitted=order,
        nominal=nom,
        posterior_sd=post_g,
        identifiable=ident_g,
        weak_directions=weak_dirs,
        residual_before_mm=r_before,
        residual_after_mm=np.linalg.norm(model.tcp(vals) - model.y, axis=1),
        noise_mm=float(sigma[0]),
        scatter_mm={str(lab): float(np.sqrt(np.mean((model.tcp(vals) - model.y)[labels == lab] ** 2))) for lab in np.unique(labels)},
        iterations=njev,
        message=message,
    )


def _posterior_sd(
    model: MeasurementModel, values: dict[str, np.ndarray], order: list[str], sd: np.ndarray, sigma: np.ndarray, mask: np.ndarray
) -> np.ndarray:
    """Each parameter's sd after the fit (the fixed ones keep their prior's); sigma (N,) each measurement's scatter."""
    J = model.jacobian(values, order) / np.repeat(sigma, 3)[:, None]
    free = np.flatnonzero(mask)
    H = J[:, free].T @ J[:, free] + np.diag(1.0 / sd[free] ** 2)
    out = sd.copy()
    out[free] = np.sqrt(np.clip(np.diag(np.linalg.inv(H)), 0.0, None))
    return out


def _weak_directions(
    model: MeasurementModel,
    values: dict[str, np.ndarray],
    order: list[str],
    sizes: list[int],
    sd: np.ndarray,
    sigma: np.ndarray,
    count: int = 3,
) -> list[tuple[float, dict[str, float]]]:
    """The parameter combinations the data inform least (in units of the prior's spread)."""
    J = model.jacobian(values, order) * sd[None, :] / np.repeat(sigma, 3)[:, None]
    H = J.T @ J + np.eye(sd.size)
    w, V = np.linalg.eigh(H)
    names = [f"{g}[{k}]" if s > 1 else g for g, s in zip(order, sizes, strict=True) for k in range(s)]
    out = []
    for j in range(min(count, len(w))):
        vec = V[:, j]
        top = np.argsort(-np.abs(vec))[:4]
        out.append((float(1.0 / math.sqrt(w[j])), {names[t]: round(float(vec[t]), 3) for t in top if abs(vec[t]) > 0.15}))
    return out
