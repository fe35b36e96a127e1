"""The paper's section VI.C tests for ``onwing characterise``: end positioning accuracy and a machined arc.

- **positioning** (the paper's "max 1 mm positioning error at the target"): the arm is sent to
  poses across the workspace at full feed (the ISO 9283 poses of the tip stage and of the whole
  arm, :func:`executive.characterisation.procedures.iso_poses`, and as many random ones), each
  from the straight arm; the tip tracker measures the TCP and the error is its distance from
  where the robot file's model puts the TCP for that command (``insertion.tcp_pose_base``).
  This is the figure a calibration improves: the model's prediction against the tracked TCP.
- **arc** (the paper's 0.2 mm on a machined circular arc): the tool stage (the last three
  sections) traces a half circle of ``ARC_RADIUS_MM`` across the tool's axis at a holding pose
  (the tip stage's ISO pose P1) with the machining IK (``skills.solvers.machining_ik``, the
  TCP's position: the paper's arc is a position figure), followed in fine steps as a cut would
  be and sent to the pack as one settled setpoint per ``ARC_STEP_DEG``; the tracker measures
  each point. Reported: each point's distance from its
  planned point, the **profile error** (the same less the arc's mean offset: what a part
  registered in the tip cameras sees, the blend's case) and the **form error** (the radial
  spread about the best-fit circle of the tracked points). The verdict is on the profile error.

The payload test's companion (:func:`end_effector_sag_mm`): the end-effector's own sag,
estimated from the payload test's measured slope at the end-effector's mass (the paper measured
4.8 mm for its 45 g end-effector at the Table IV pose); the unloaded pose already sags under the
arm's own weight and the end-effector's, and the payload test's deflections are measured from it.

Units: mm, rad (degrees only in the report).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from executive.characterisation.procedures import CharacterisationError, Mover, Tracker, iso_poses, measure_tip
from skills.models import insertion
from skills.models.arm import Arm
from skills.pack.link import LinkError

__all__ = [
    "PositioningResult",
    "ArcResult",
    "run_positioning",
    "run_arc",
    "fit_circle",
    "end_effector_sag_mm",
    "PAPER_POSITIONING_MM",
    "PAPER_ARC_MM",
    "PAPER_END_EFFECTOR_SAG_MM",
    "report_lines",
    "payload_self_weight_lines",
]

#: the paper's figures (section VI.C and VI.A)
PAPER_POSITIONING_MM = 1.0
PAPER_ARC_MM = 0.2
PAPER_END_EFFECTOR_SAG_MM = 4.8
#: the arc the tool stage traces, mm and degrees
ARC_RADIUS_MM = 5.0
ARC_ANGLE_DEG = 180.0
ARC_STEP_DEG = 10.0


@dataclass
class PositioningResult:
    """Per pose: the model's TCP for the command and the tracked one (base frame, mm)."""

    labels: list[str] = field(default_factory=list)
    commanded_mm: list[list[float]] = field(default_factory=list)
    attained_mm: list[list[float]] = field(default_factory=list)
    errors_mm: list[float] = field(default_factory=list)
    error: str = ""

    @property
    def max_mm(self) -> float:
        """The largest positioning error (nan before any pose)."""
        return float(max(self.errors_mm)) if self.errors_mm else float("nan")

    @property
    def mean_mm(self) -> float:
        """The mean positioning error (nan before any pose)."""
        return float(np.mean(self.errors_mm)) if self.errors_mm else float("nan")


@dataclass
class ArcResult:
    """The arc: planned and tracked points (base frame, mm) and the figures of module docstring."""

    radius_mm: float = ARC_RADIUS_MM
    angle_deg: float = ARC_ANGLE_DEG
    planned_mm: list[list[float]] = field(default_factory=list)
    attained_mm: list[list[float]] = field(default_factory=list)
    errors_mm: list[float] = field(default_factory=list)
    profile_errors_mm: list[float] = field(default_factory=list)
    form_error_mm: float = float("nan")
    fitted_radius_mm: float = float("nan")
    ik_error_mm: float = float("nan")
    error: str = ""

    @property
    def max_profile_mm(self) -> float:
        """The largest profile error (nan before any point)."""
        return float(max(self.profile_errors_mm)) if self.profile_errors_mm else float("nan")


def _random_poses(arm: Arm, count: int, rng: np.random.Generator) -> list[np.ndarray]:
    """Random poses inside the ISO poses' range: every section up to 4 deg, the tip stage up to 20 deg."""
    out = []
    for _ in range(count):
        q = arm.zero_q()
        q[: arm.n_sections - 3] = np.radians(rng.uniform(-4.0, 4.0, (arm.n_sections - 3, 2)))
        q[arm.n_sections - 3 :] = np.radians(rng.uniform(-20.0, 20.0, (3, 2)))
        out.append(q)
    return out


def positioning_poses(arm: Arm, seed: int = 0) -> list[tuple[str, np.ndarray]]:
    """The positioning test's poses: the ISO poses of both stages and as many random ones (seeded)."""
    out = [(f"{stage.replace('_', ' ')} P{j + 1}", q) for stage in ("tip_stage", "whole_arm") for j, q in enumerate(iso_poses(arm, stage))]
    rng = np.random.default_rng([int(seed), 0x905])
    out += [(f"random {j + 1}", q) for j, q in enumerate(_random_poses(arm, len(out), rng))]
    return out


def run_positioning(
    arm: Arm, mover: Mover, tracker: Tracker, *, samples: int = 5, result: PositioningResult | None = None
) -> PositioningResult:
    """The positioning test (module docstring); fills ``result`` as it goes (kept on failure)."""
    res = result or PositioningResult()
    feed = float(arm.total_length_mm)
    try:
        for label, q in positioning_poses(arm):
            mover.move(arm.zero_q(), feed)  # every pose from the straight arm
            mover.move(q, feed)
            tip = measure_tip(tracker, mover, samples=samples)
            c = insertion.tcp_pose_base(arm, q, feed)[:3, 3]
            res.labels.append(label)
            res.commanded_mm.append([float(v) for v in c])
            res.attained_mm.append([float(v) for v in tip])
            res.errors_mm.append(float(np.linalg.norm(tip - c)))
    except (CharacterisationError, LinkError) as exc:
        res.error = str(exc)
    return res


def fit_circle(points_mm: np.ndarray) -> tuple[np.ndarray, np.ndarray, float, np.ndarray]:
    """The best-fit circle of points (M >= 3, 3): (centre (3,), plane normal (3,), radius, each point's radial error (M,)).

    The plane is the points' least-squares plane; in it, the algebraic (Kasa) circle fit.

    Raises:
        ValueError: fewer than three points, or points on a line.
    """
    P = np.asarray(points_mm, dtype=float)
    if P.ndim != 2 or P.shape[1] != 3 or len(P) < 3:
        raise ValueError(f"a circle needs at least three 3-D points, got shape {P.shape}")
    c0 = P.mean(axis=0)
    _u, s, Vt = np.linalg.svd(P - c0)
    if s[1] < 1e-9 * max(s[0], 1e-12):
        raise ValueError("the points lie on a line: no circle")
    e1, e2, nrm = Vt[0], Vt[1], Vt[2]
    xy = np.stack([(P - c0) @ e1, (P - c0) @ e2], axis=1)
    A = np.column_stack([2.0 * xy, np.ones(len(P))])
    b = (xy**2).sum(axis=1)
    (cx, cy, k), *_ = np.linalg.lstsq(A, b, rcond=None)
    r = math.sqrt(max(k + cx * cx + cy * cy, 0.0))
    centre = c0 + cx * e1 + cy * e2
    radial = np.hypot(xy[:, 0] - cx, xy[:, 1] - cy) - r
    out_of_plane = (P - c0) @ nrm
    return centre, nrm, r, np.hypot(radial, out_of_plane)


def arc_plan(arm: Arm) -> tuple[np.ndarray, list[np.ndarray], float]:
    """The arc's holding pose, the IK's configuration per point (starting at the arc's start), and the IK's worst miss (mm)."""
    from skills.solvers.machining_ik import MachiningIK, arc_path

    q_hold = iso_poses(arm, "tip_stage")[0]
    ik = MachiningIK(arm, q_hold, orientation="position", tolerance_mm=0.02)
    T0 = ik.pose_jacobian()[0]
    tcp0, axis = T0[:3, 3], T0[:3, 0]
    side = np.cross(axis, [0.0, 0.0, 1.0])
    side = side / np.linalg.norm(side) if np.linalg.norm(side) > 1e-6 else np.array([0.0, 1.0, 0.0])
    centre = tcp0 + ARC_RADIUS_MM * side  # the arc starts at the holding pose's TCP, in the plane across the tool axis
    # the IK follows the arc in fine steps (as it would cut it); the pack is sent every ARC_STEP_DEG
    every = 20
    rate_hz = every / (math.radians(ARC_STEP_DEG) * ARC_RADIUS_MM)  # at 1 mm/s: ``every`` updates per step
    pts = np.asarray(arc_path(centre, tcp0, axis, math.radians(ARC_ANGLE_DEG), speed_mm_s=1.0, rate_hz=rate_hz), dtype=float)
    track = ik.track(pts)
    if not track.ok:
        raise CharacterisationError(f"the machining IK cannot trace the test arc: {track.reason}")
    picks = list(range(every - 1, len(pts), every))
    return q_hold, [q_hold, *[track[i] for i in picks]], float(np.max(track.errors_mm))


def run_arc(arm: Arm, mover: Mover, tracker: Tracker, *, samples: int = 5, result: ArcResult | None = None) -> ArcResult:
    """The arc test (module docstring); fills ``result`` as it goes (kept on failure)."""
    res = result or ArcResult()
    feed = float(arm.total_length_mm)
    try:
        _q_hold, qs, res.ik_error_mm = arc_plan(arm)
        for q in qs:
            mover.move(q, feed)
            tip = measure_tip(tracker, mover, samples=samples)
            c = insertion.tcp_pose_base(arm, q, feed)[:3, 3]
            res.planned_mm.append([float(v) for v in c])
            res.attained_mm.append([float(v) for v in tip])
        planned, attained = np.asarray(res.planned_mm), np.asarray(res.attained_mm)
        d = attained - planned
        res.errors_mm = [float(v) for v in np.linalg.norm(d, axis=1)]
        res.profile_errors_mm = [float(v) for v in np.linalg.norm(d - d.mean(axis=0), axis=1)]
        _c, _n, r, radial = fit_circle(attained)
        res.fitted_radius_mm = float(r)
        res.form_error_mm = float(np.max(np.abs(radial)))
    except (CharacterisationError, LinkError) as exc:
        res.error = str(exc)
    return res


def end_effector_sag_mm(arm: Arm, slope_mm_per_g: float) -> float:
    """The end-effector's own sag at the Table IV pose: the payload test's measured slope at its mass."""
    return float(slope_mm_per_g) * float(arm.end_effector.mass_g)


def payload_self_weight_lines(arm: Arm, pr: Any) -> list[str]:
    """The payload section's lines on self-weight: the unloaded pose's sag and the end-effector's own."""
    out: list[str] = []
    if pr.unloaded_tip_mm and pr.unloaded_model_mm:
        d = np.asarray(pr.unloaded_tip_mm) - np.asarray(pr.unloaded_model_mm)
        out.append(
            f"Self-weight: the deflections are measured from the unloaded pose, which already sags under the arm's "
            f"and the end-effector's weight; its tracked TCP is {np.linalg.norm(d):.3f} mm from where the robot file's "
            f"model puts it (dz {d[2]:+.3f} mm; the model's own sag compensated in the command)."
        )
    if pr.fit is not None:
        out.append(
            f"The end-effector's own sag ({arm.end_effector.mass_g:g} g at the measured slope): "
            f"{end_effector_sag_mm(arm, pr.fit.slope):.2f} mm (paper: {PAPER_END_EFFECTOR_SAG_MM:g} mm)."
        )
    return ["", *out] if out else []


def _f(v: float, nd: int = 3) -> str:
    return "—" if not math.isfinite(v) else f"{v:.{nd}f}"


def report_lines(results: dict[str, Any], limits: dict[str, dict[str, float]], verdicts: dict[str, bool]) -> list[str]:
    """The report's sections for the positioning and arc tests (their verdicts go into ``verdicts``)."""
    lines: list[str] = []
    po = results.get("positioning")
    if po is not None:
        lim = limits["positioning"]["max_error_mm"]
        lines += [
            "## End positioning accuracy (paper VI.C)",
            "",
            "Each pose commanded from the straight arm, fully fed; the error is the tracked TCP's distance from "
            "where the robot file's model puts the TCP for the command.",
            "",
            "| pose | commanded (mm) | error (mm) |",
            "|---|---|---:|",
        ]
        lines += [
            f"| {lab} | ({c[0]:.1f}, {c[1]:.1f}, {c[2]:.1f}) | {e:.3f} |"
            for lab, c, e in zip(po.labels, po.commanded_mm, po.errors_mm, strict=False)
        ]
        ok = not po.error and bool(po.errors_mm) and po.max_mm <= lim
        if po.error:
            lines += ["", f"**Stopped: {po.error}**"]
        lines += [
            "",
            f"Mean {_f(po.mean_mm)} mm, max {_f(po.max_mm)} mm over {len(po.errors_mm)} poses (paper: {PAPER_POSITIONING_MM:g} mm). "
            f"Limit: max <= {lim:g} mm. **{'PASS' if ok else 'FAIL'}**",
            "",
        ]
        verdicts["positioning"] = ok
    ar = results.get("arc")
    if ar is not None:
        lim = limits["arc"]["max_profile_error_mm"]
        lines += [
            "## Machining a circular arc (paper VI.C)",
            "",
            f"The tool stage traces a {ar.radius_mm:g} mm radius arc of {ar.angle_deg:g} deg across its axis with the machining IK "
            f"(IK's own worst miss {_f(ar.ik_error_mm, 4)} mm), one settled point per {ARC_STEP_DEG:g} deg, each tracked.",
            "",
        ]
        ok = not ar.error and bool(ar.profile_errors_mm) and ar.max_profile_mm <= lim
        if ar.errors_mm:
            lines += [
                f"- distance of each point from its plan: max {_f(max(ar.errors_mm))} mm (the arm's offset included)",
                f"- **profile error** (less the arc's mean offset, as a part registered in the tip cameras sees it): "
                f"max {_f(ar.max_profile_mm)} mm (paper: {PAPER_ARC_MM:g} mm)",
                f"- form error about the best-fit circle: max {_f(ar.form_error_mm)} mm, fitted radius {_f(ar.fitted_radius_mm)} mm",
            ]
        if ar.error:
            lines += ["", f"**Stopped: {ar.error}**"]
        lines += ["", f"Limit: profile error <= {lim:g} mm. **{'PASS' if ok else 'FAIL'}**", ""]
        verdicts["arc"] = ok
    return lines
