"""The insertion model: where the arm is in the base frame at a drum feed, and its shape from the spools.

This is the one place that places the kinematic model (``skills.models.kinematics``, whose frame
has the arm's base at the origin and the arm straight along +x) in the base frame at the guide
exit (``docs/frames.md``). Every caller that draws, checks or estimates the arm's shape (the
skills, the tip-following solver, the executive's runner, recorder and recovery, the simulator)
uses it, so they agree for the same spools and feed.

At drum feed ``f`` (mm of arm out of the guide):

1. the arm's arc length ``s >= L - f`` is out of the guide; the rest lies behind the exit, in the
   guide and on the drum;
2. behind the exit the drum and the guide bend the arm (:func:`skills.models.drum.coil_bend_q`):
   a configuration ``q`` says how the arm is bent out of the guide, and the spools must add
   the coil's bend for every cable that runs through it (:func:`spools_for`,
   :func:`config_from_spools`); sections wholly behind the exit count as straight in ``q``;
   out of the guide the arm sags under its weight, so the spools command the shape that sags
   to ``q`` (:func:`sag_q`, the statics' linear model with the robot file's compliance, and in a
   calibrated file the bend its cables' stretch gives up: ``statics.deflection_q``); a spool's
   encoder reads the cable it pulls through the calibration's zero and scale
   (:func:`cable_pulls_mm`, :func:`encoder_mm`: the identity in an uncalibrated file);
3. the kinematic model's points shift by ``-(L - f)`` along x, so the exit is the origin;
4. the whole arm then takes the coil's exit error, a rigid transform ``T(f)``
   (:func:`skills.models.drum.exit_transform`): the arm leaves the guide offset and tilted
   within its play, and the part of it still in the guide lies along that tilted line.

The feed ``f`` is the arm's, mm out of the guide; the drum's encoder reads ``f / s_f`` with the
calibration's ``drum_feed_scale`` s_f (:func:`drum_feed_mm`, :func:`arm_feed_mm`; 1 uncalibrated).

Units: mm, rad. Pure functions of arrays, no I/O.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from skills.models import cables, drum, kinematics, statics
from skills.models.arm import Arm

__all__ = [
    "ShapeEstimate",
    "SpoolShapeEstimator",
    "behind_mm",
    "held_sections",
    "unfed_sections",
    "hold_behind",
    "exit_pose",
    "fk_to_base",
    "base_to_fk",
    "backbone_base",
    "tcp_pose_base",
    "exposed_backbone",
    "shape_from_spools",
    "placed_shape",
    "spools_for",
    "config_from_spools",
    "sag_q",
    "cable_pulls_mm",
    "encoder_mm",
    "drum_feed_mm",
    "arm_feed_mm",
]


def cable_pulls_mm(arm: Arm, encoder_mm: np.ndarray) -> np.ndarray:
    """What the spools (24,) have pulled in of their pairs' first cables, mm, from their encoder
    readings (..., 24): ``scale (encoder - zero)`` with the calibration's zeros and scales."""
    e = np.asarray(encoder_mm, dtype=float)
    cal = arm.calibration
    if not (cal.spool_zero_mm or cal.spool_scale):
        return e
    return cal.spool_scales(arm.n_dof) * (e - cal.spool_zeros(arm.n_dof))


def encoder_mm(arm: Arm, pulls_mm: np.ndarray) -> np.ndarray:
    """The encoder readings (..., 24) at which the spools have pulled ``pulls_mm`` in (the inverse of :func:`cable_pulls_mm`)."""
    p = np.asarray(pulls_mm, dtype=float)
    cal = arm.calibration
    if not (cal.spool_zero_mm or cal.spool_scale):
        return p
    return p / cal.spool_scales(arm.n_dof) + cal.spool_zeros(arm.n_dof)


def drum_feed_mm(arm: Arm, feed_mm: float) -> float:
    """What the drum's encoder reads (what to command the pack) for the arm fed ``feed_mm`` out of the guide."""
    return float(feed_mm) / arm.calibration.drum_feed_scale


def arm_feed_mm(arm: Arm, drum_mm: float) -> float:
    """How far the arm is fed out of the guide, mm, when the drum's encoder reads ``drum_mm``."""
    return float(drum_mm) * arm.calibration.drum_feed_scale


def sag_q(arm: Arm, q: np.ndarray, feed_mm: float) -> np.ndarray:
    """How much the arm commanded to ``q`` (n, 2) sags at this feed under its own weight and the
    end-effector's, and in a calibrated file gives up of its bend to its cables' stretch
    (:func:`skills.models.statics.deflection_q` over the sections out of the guide)."""
    return statics.deflection_q(arm, q, ~unfed_sections(arm, feed_mm))


def spools_for(arm: Arm, q: np.ndarray, feed_mm: float, *, weight: bool = True) -> np.ndarray:
    """Spool positions (24,) mm that put the arm out of the guide at ``q`` (n, 2) at this feed.

    The spool map of the configuration that sags to ``q`` under gravity (its weight compensated,
    :func:`sag_q`; ``weight=False``: the cables' kinematic positions, as if it weighed nothing),
    plus the coil's and the guide's bend behind the exit, so that the cables running through the
    coil do not bend the arm beyond it. ``q``'s rows of sections not wholly out of the guide
    should be zero (a command keeps them straight). In a calibrated file the commanded shape also
    makes up for the bend the cables' stretch gives up, and the positions are the encoders'
    readings (:func:`encoder_mm`).
    """
    qd = np.asarray(q, dtype=float).reshape(arm.n_sections, 2)
    qc = qd
    if weight and not arm.calibration.bend_compliance_scale:
        # the commanded shape qc with qc + sag(qc) = q (the sag changes little with the shape)
        for _ in range(8):
            nxt = qd - sag_q(arm, qc, feed_mm)
            done = float(np.abs(nxt - qc).max()) < 1e-11
            qc = nxt
            if done:
                break
    elif weight:
        # qc + sag(qc) - B(qc) qc = q: the bend term is linear in qc, solved exactly at each step
        free = ~unfed_sections(arm, feed_mm)
        eye = np.eye(arm.n_dof)
        for _ in range(12):
            sag = statics.gravity_sag_q(arm, qc, free)
            B = statics.bend_matrix(arm, qc, free)
            nxt = np.linalg.solve(eye - B, (qd - sag).reshape(-1)).reshape(qd.shape)
            done = float(np.abs(nxt - qc).max()) < 1e-11
            qc = nxt
            if done:
                break
    return encoder_mm(arm, np.asarray(cables.spool_positions(arm, qc + drum.coil_bend_q(arm, feed_mm)), dtype=float))


def config_from_spools(arm: Arm, spools_mm: np.ndarray, feed_mm: float, q0: np.ndarray | None = None) -> np.ndarray:
    """The configuration ``q`` (n, 2) out of the guide that spool positions (24,) mm give at this feed.

    The inverse of :func:`spools_for`: the inverse cable map less the coil's bend, sagged under
    gravity. ``q0`` (n, 2) is a warm start (a configuration, as returned).

    Raises:
        skills.models.cables.ConvergenceError: the inverse cable map did not converge.
    """
    coil = drum.coil_bend_q(arm, feed_mm)
    warm = None if q0 is None else np.asarray(q0, dtype=float).reshape(arm.n_sections, 2) + coil
    pulls = cable_pulls_mm(arm, np.asarray(spools_mm, dtype=float))
    qc = np.asarray(cables.q_from_spools(arm, pulls, q0=warm), dtype=float).reshape(arm.n_sections, 2) - coil
    return qc + sag_q(arm, qc, feed_mm)


def behind_mm(arm: Arm, feed_mm: float) -> float:
    """Arc length of the arm behind the guide exit at this feed, mm (``L - feed``)."""
    return float(arm.total_length_mm) - float(feed_mm)


def held_sections(arm: Arm, feed_mm: float) -> np.ndarray:
    """(n,) bool: the sections wholly behind the exit at this feed, which the guide holds straight."""
    ends = np.asarray(arm.section_starts_mm) + np.asarray(arm.section_lengths_mm)
    return ends <= behind_mm(arm, feed_mm) + 1e-9


def unfed_sections(arm: Arm, feed_mm: float) -> np.ndarray:
    """(n,) bool: the sections not wholly out of the guide (wholly behind, or straddling the exit).

    A command keeps these straight: a section still partly in the guide cannot bend there.
    """
    return np.asarray(arm.section_starts_mm) < behind_mm(arm, feed_mm) - 1e-9


def hold_behind(arm: Arm, q: np.ndarray, feed_mm: float) -> np.ndarray:
    """``q`` (n, 2) with the sections wholly behind the exit straight (a copy)."""
    out = np.array(q, dtype=float).reshape(arm.n_sections, 2)
    out[held_sections(arm, feed_mm)] = 0.0
    return out


#: how a caller gives the exit error: True for the coil's (``drum.exit_transform``), False for
#: none, or a 4x4 transform of its own
ExitError = bool | np.ndarray


def exit_pose(arm: Arm, feed_mm: float, *, exit_error: ExitError = True) -> np.ndarray:
    """The rigid transform (4x4) the arm takes at the exit at this feed: the coil's exit error, a given one, or I."""
    if isinstance(exit_error, np.ndarray):
        return np.asarray(exit_error, dtype=float).reshape(4, 4)
    if not exit_error:
        return np.eye(4)
    return np.asarray(drum.exit_transform(arm, float(feed_mm)), dtype=float)


def fk_to_base(arm: Arm, points_fk_mm: np.ndarray, feed_mm: float, *, exit_error: ExitError = True) -> np.ndarray:
    """Points (N, 3) of the kinematic model's frame -> the base frame at the guide exit at this feed."""
    p = np.asarray(points_fk_mm, dtype=float).reshape(-1, 3) - np.array([behind_mm(arm, feed_mm), 0.0, 0.0])
    T = exit_pose(arm, feed_mm, exit_error=exit_error)
    return p @ T[:3, :3].T + T[:3, 3]


def base_to_fk(arm: Arm, points_mm: np.ndarray, feed_mm: float, *, exit_error: ExitError = True) -> np.ndarray:
    """Inverse of :func:`fk_to_base`: base-frame points (N, 3) -> the kinematic model's frame."""
    T = exit_pose(arm, feed_mm, exit_error=exit_error)
    p = (np.asarray(points_mm, dtype=float).reshape(-1, 3) - T[:3, 3]) @ T[:3, :3]
    return p + np.array([behind_mm(arm, feed_mm), 0.0, 0.0])


def _placement(arm: Arm, feed_mm: float, exit_error: ExitError) -> np.ndarray:
    """The 4x4 that takes the kinematic model's frame to the base frame at this feed."""
    shift = np.eye(4)
    shift[0, 3] = -behind_mm(arm, feed_mm)
    return exit_pose(arm, feed_mm, exit_error=exit_error) @ shift


def backbone_base(arm: Arm, q: np.ndarray, feed_mm: float, *, exit_error: ExitError = True) -> np.ndarray:
    """The whole backbone (481, 3) in the base frame for configuration ``q`` at this feed.

    ``q`` is taken as it is (hold the sections behind the exit straight first with
    :func:`hold_behind` where that applies).
    """
    bb = kinematics.forward_kinematics(arm, np.asarray(q, dtype=float).reshape(arm.n_sections, 2)).backbone_mm
    return fk_to_base(arm, bb, feed_mm, exit_error=exit_error)


def tcp_pose_base(arm: Arm, q: np.ndarray, feed_mm: float, *, exit_error: ExitError = True) -> np.ndarray:
    """The TCP pose (4x4) in the base frame for configuration ``q`` at this feed."""
    fk = kinematics.forward_kinematics(arm, np.asarray(q, dtype=float).reshape(arm.n_sections, 2))
    return _placement(arm, feed_mm, exit_error) @ fk.tcp_pose


def exposed_backbone(arm: Arm, q: np.ndarray, feed_mm: float, *, exit_error: ExitError = True) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The part of the arm out of the guide, in the base frame.

    Returns:
        (points_mm (N, 3), radii_mm (N,), section (N,)) of the backbone points beyond the exit.
    """
    fk = kinematics.forward_kinematics(arm, np.asarray(q, dtype=float).reshape(arm.n_sections, 2))
    sec, s = kinematics.backbone_layout(arm)
    keep = np.asarray(s) >= behind_mm(arm, feed_mm) - 1e-9
    sec_k = np.asarray(sec)[keep]
    pts = fk_to_base(arm, fk.backbone_mm[keep], feed_mm, exit_error=exit_error)
    radii = np.asarray(arm.section_outer_radii_mm)[np.clip(sec_k, 0, arm.n_sections - 1)]
    return pts, radii, sec_k


@dataclass(frozen=True)
class ShapeEstimate:
    """The arm's shape the insertion model gives for spools and a feed (base frame, mm, rad)."""

    q: np.ndarray  # (n, 2) the configuration, sections behind the exit straight
    backbone_mm: np.ndarray  # (481, 3) the whole backbone
    section_frames: np.ndarray  # (n, 4, 4) each section's tip disk
    tip_pose: np.ndarray  # 4x4
    tcp_pose: np.ndarray  # 4x4
    feed_mm: float
    exposed: np.ndarray  # (481,) bool: the backbone points out of the guide


def placed_shape(arm: Arm, q: np.ndarray, feed_mm: float) -> ShapeEstimate:
    """The shape of configuration ``q`` (n, 2) at this feed: sections behind the exit straight, placed in the base frame."""
    qh = hold_behind(arm, q, feed_mm)
    fk = kinematics.forward_kinematics(arm, qh)
    T = _placement(arm, feed_mm, True)
    bb = np.asarray(fk.backbone_mm, dtype=float) @ T[:3, :3].T + T[:3, 3]
    _sec, s = kinematics.backbone_layout(arm)
    return ShapeEstimate(
        q=qh,
        backbone_mm=bb,
        section_frames=T @ np.asarray(fk.section_frames, dtype=float),
        tip_pose=T @ fk.tip_pose,
        tcp_pose=T @ fk.tcp_pose,
        feed_mm=float(feed_mm),
        exposed=np.asarray(s) >= behind_mm(arm, feed_mm) - 1e-9,
    )


def shape_from_spools(arm: Arm, spools_mm: np.ndarray, feed_mm: float, q0: np.ndarray | None = None) -> ShapeEstimate:
    """The shape for spool positions (24,) mm at a feed: the inverse cable map, then the placement.

    Raises:
        skills.models.cables.ConvergenceError: the inverse cable map did not converge.
    """
    return placed_shape(arm, config_from_spools(arm, spools_mm, feed_mm, q0), feed_mm)


class SpoolShapeEstimator:
    """:func:`shape_from_spools` frame after frame, warm-started from the last configuration.

    The last estimate is returned as it is when neither the spools nor the feed moved.
    """

    def __init__(self, arm: Arm) -> None:
        self.arm = arm
        self._q: np.ndarray | None = None
        self._key: tuple[bytes, float] | None = None
        self._last: ShapeEstimate | None = None

    def estimate(self, spools_mm: np.ndarray, feed_mm: float) -> ShapeEstimate:
        """The shape for these spools (24,) mm and this feed, mm."""
        sp = np.asarray(spools_mm, dtype=float)
        key = (sp.tobytes(), float(feed_mm))
        if key == self._key and self._last is not None:
            return self._last
        q = config_from_spools(self.arm, sp, feed_mm, self._q)
        self._q = q
        self._last = placed_shape(self.arm, q, feed_mm)
        self._key = key
        return self._last
