"""The as-built arm in the controller model's terms: what a perfect calibration would identify.

``onwing calibrate`` identifies the parameters of the controller's model (``skills.models``, the
``calibration:`` block of a robot file). Some of them are fields of the as-built arm
(:mod:`hw_sim.as_built`) as they are: the section lengths, the spools' radii, the end-effector's
mass, the coil. Others mean something slightly different in the model than in the simulated
physics, and the simulator is the one that knows how its arm is built, so it says here what they
are in the model's terms:

- **the spool map's lever per section and axis** (``cable_lever_scale``): every cable's lever
  across the section's joints in the simulated arm (its holes' offsets toward the bend, as the
  simulated cable path takes them: each section's gaps between that section's own pitch circles,
  the first gap included) over the design's as the model takes it (whose first gap starts at the
  previous section's tip disk);
- **each spool's zero** (``spool_zero_mm``): the encoder reading at which the pair's two cables
  pull alike on the straight, fully fed arm (its homing error, and the pair's pretension and
  stiffness mismatch, as the pack was homed: ``ArmPhysics.home``);
- **the exit's offset and angle** (``exit_offset_mm``, ``exit_angle_deg``): the pose of the exit's
  axis as built with the arm resting on the guide's wall (its tilt in the play as built), less
  the tilt the model gives with the design's play: the rigid transform the model's exit misses;
- **the drum's backlash** (``drum_backlash_mm``): how far the arm lags the drum after it moved
  inward, half the gear's dead band at the coil.

The block is written into the as-built file (``onwing sim --write-as-built``) for comparison
only: the pack never reads it.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from hw_sim.arm_physics import ArmPhysics
from hw_sim.as_built import AsBuilt
from skills.models import cables, drum, insertion
from skills.models.arm import Arm

__all__ = ["model_equivalent"]


def _pose(dy: float, dz: float, yaw: float, pitch: float) -> np.ndarray:
    cy, sy, cp, sp = math.cos(yaw), math.sin(yaw), math.cos(pitch), math.sin(pitch)
    T = np.eye(4)
    T[:3, :3] = np.array([[cy, -sy, 0.0], [sy, cy, 0.0], [0.0, 0.0, 1.0]]) @ np.array([[cp, 0.0, -sp], [0.0, 1.0, 0.0], [sp, 0.0, cp]])
    T[:3, 3] = (0.0, dy, dz)
    return T


def _tilt(lg: float, psi: float) -> np.ndarray:
    """The arm tilted down by ``psi`` about the guide's middle (``lg / 2`` behind the exit)."""
    T = _pose(0.0, 0.0, 0.0, -psi)
    piv = np.array([-0.5 * lg, 0.0, 0.0])
    T[:3, 3] = piv - T[:3, :3] @ piv
    return T


def model_equivalent(arm: Arm, ab: AsBuilt) -> dict[str, Any]:
    """The as-built arm's parameters in the controller model's terms (module docstring), internal units.

    Returns:
        group name (``executive.characterisation.identification.GROUPS``) -> value(s): every
        group with a counterpart in the as-built arm.
    """
    design = arm.as_designed()
    ph = ArmPhysics(design, ab)
    lay = ph.lay
    n = design.n_sections
    # the levers: per section and axis, every passing cable's hole offsets toward the bend
    sim = np.zeros((n, 2))
    geo = cables.geometry(design)
    model = np.zeros((n, 2))
    var_section = lay.var_section
    wa = np.where(lay.p_axis == 0, lay.p_za + lay.p_zb, lay.p_ya + lay.p_yb)
    joints = np.array([s.n_segments for s in ph.true.sections])[var_section[lay.p_var]]
    np.add.at(sim, (var_section[lay.p_var], lay.p_axis), np.abs(wa) * joints)
    model[:, 0] = np.abs(geo.d1).sum(axis=0)
    model[:, 1] = np.abs(geo.d2).sum(axis=0)
    lever = (sim / model).reshape(-1)
    # the spools' zeros: where each pair's cables pull alike on the straight arm, the pack homed as it is
    full = design.total_length_mm
    ph.home(full, insertion.spools_for(design, design.zero_q(), full, weight=False))
    n_free = ph._counts(ph._true_feed(full))[0]
    _nf, _w, imposed, *_ = ph._at_feed(ph._true_feed(full))
    e0 = ph._free_lengths(np.zeros(lay.n_vars), n_free)[0] + imposed - ph.rest0  # stretch at zero pull
    kc = ph.k_cable / ph.length_ref
    k1, k2, e1, e2 = kc[0::2], kc[1::2], e0[0::2], e0[1::2]
    u = (k2 * e2 - k1 * e1) / (k1 + k2)  # the pull that balances the pair's tensions
    zero = ph.spool_zero_mm + u / np.asarray(ab.spool_radius_scale)
    # the exit: the as-built axis and tilt against the wall, less the model's tilt with the design's play
    lg = float(ab.guide_length_mm)
    true_exit = _pose(float(ab.exit_offset_mm[0]), float(ab.exit_offset_mm[1]), float(ab.exit_angle_rad[0]), float(ab.exit_angle_rad[1]))
    T = true_exit @ _tilt(lg, float(ab.guide_play_mm) / lg) @ np.linalg.inv(_tilt(lg, drum.play_mm(design) / lg))
    yaw = math.atan2(T[1, 0], T[0, 0])
    pitch = math.asin(max(-1.0, min(1.0, T[2, 0])))
    return {
        "section_length_mm": [float(x) for x in ab.section_length_mm],
        "cable_lever_scale": [float(x) for x in lever],
        "spool_zero_mm": [float(x) for x in zero],
        "spool_scale": [float(x) for x in ab.spool_radius_scale],
        "end_effector_mass_g": float(ab.end_effector_mass_g),
        "exit_offset_mm": [float(T[1, 3]), float(T[2, 3])],
        "exit_angle_rad": [yaw, pitch],
        "coil_radius_mm": float(ab.coil_radius_mm),
        "helix_pitch_mm": float(ab.helix_pitch_mm),
        "guide_length_mm": float(ab.guide_length_mm),
        "drum_feed_scale": float(ab.drum_feed_scale),
        "drum_backlash_mm": 0.5 * float(ab.drum_backlash_rad) * float(ab.coil_radius_mm),
    }
