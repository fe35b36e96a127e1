"""The simulated arm's true shape from its true spool positions and drum feed.

This is the one place where the simulator enters the robot models (``skills.models.cables``,
``skills.models.statics``, ``skills.models.insertion``). The pack calls
:meth:`ShapeModel.compute` once per advance (and at the shape rate in real time), never
per motor substep; when no spool and not the drum has moved since the last call, the last
shape is returned as it is:

1. the cable lengths the spools produce set the configuration through the inverse cable map
   (``cables.q_from_spools``, warm-started from the previous shape; coupling included);
2. the payload sags it (``statics.payload_sag_q``: the paper's Table IV);
3. the insertion model (``skills.models.insertion``) places it: the sections wholly behind the
   guide exit are held straight, and the arm leaves the guide with the drum's coil exit error
   (``drum.exit_transform``), which the uncoil S-bend has to correct;
5. each cable's tension comes from the statics (``statics.cable_tensions_n``: pretension,
   holding pull and the stretch from pair mismatch and spool error), corrected for the
   sections the guide holds (no holding pull there; the stretch of cables whose section the
   spools try to bend inside the guide);
6. joint limits and tension limits are checked.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from hw_sim.arm_physics import ArmPhysics, TrueState
from hw_sim.as_built import AsBuilt
from skills.models import cables, drum, insertion, statics
from skills.models.arm import Arm

__all__ = ["ArmShape", "ShapeModel", "TrueShapeModel"]


@dataclass(frozen=True)
class ArmShape:
    """The true state of the arm at one instant (base frame, mm, rad, N)."""

    q_spools: np.ndarray  # (12, 2) the configuration the spools set (before payload sag)
    q_true: np.ndarray  # (12, 2) the configuration the arm takes
    backbone_mm: np.ndarray  # (N, 3) centreline, base frame (exit at the origin)
    tip_pose: np.ndarray  # 4x4
    tcp_pose: np.ndarray  # 4x4
    tension_n: np.ndarray  # (48,)
    feed_mm: float
    faults: tuple[str, ...]  # joint limit and tension limit violations


class ShapeModel:
    """Computes :class:`ArmShape` for one arm and payload (keeps the warm start)."""

    def __init__(self, arm: Arm, payload_g: float) -> None:
        self.arm = arm
        self.payload_g = float(payload_g)
        self._q_prev: np.ndarray | None = None
        self._limits = np.asarray(arm.joint_limits_rad)
        self._last_key: tuple[bytes, float] | None = None
        self._last: ArmShape | None = None

    def rest_spools(self, feed_mm: float) -> np.ndarray:
        """Spool positions (24,) mm of the arm at rest at this feed: coiled behind the exit, straight out of it."""
        return insertion.spools_for(self.arm, self.arm.zero_q(), feed_mm)

    def compute(self, spools_mm: np.ndarray, feed_mm: float) -> ArmShape:
        """The arm's true shape for true spool positions (24,) mm and true drum feed mm."""
        arm = self.arm
        spools = np.array(spools_mm, dtype=float)
        key = (spools.tobytes(), float(feed_mm))
        if key == self._last_key and self._last is not None:
            return self._last  # nothing moved: the same shape, exactly
        q_sp = insertion.config_from_spools(arm, spools, float(feed_mm), self._q_prev)
        self._q_prev = q_sp
        q_free = np.array(statics.payload_sag_q(arm, q_sp, self.payload_g), dtype=float).reshape(arm.n_sections, 2)
        placed = insertion.placed_shape(arm, q_free, float(feed_mm))
        q = placed.q
        coil = drum.coil_bend_q(arm, float(feed_mm))  # the joints' real bend adds the coil's behind the exit
        tension = np.asarray(statics.cable_tensions_n(arm, q + coil, spools, self.payload_g), dtype=float).reshape(-1)
        held = insertion.held_sections(arm, float(feed_mm))
        if held.any():
            tension = self._guide_held_tensions(tension, q + coil, q_free + coil, spools, held)
        faults: list[str] = []
        over = np.abs(q + coil) > self._limits[:, None] + 1e-9
        for k, j in zip(*np.nonzero(over)):
            faults.append(
                f"section {int(k)} beta{int(j) + 1} = {math.degrees((q + coil)[k, j]):.1f} deg beyond the joint limit of "
                f"+-{math.degrees(self._limits[k]):.1f} deg"
            )
        lim = arm.cable.tension_limit_n
        for i in np.flatnonzero(tension > lim):
            faults.append(f"cable {int(i)}: tension {tension[i]:.1f} N exceeds the limit of {lim:g} N")
        self._last_key = key
        self._last = ArmShape(
            q_spools=q_sp,
            q_true=q,
            backbone_mm=placed.backbone_mm,
            tip_pose=placed.tip_pose,
            tcp_pose=placed.tcp_pose,
            tension_n=tension,
            feed_mm=float(feed_mm),
            faults=tuple(faults),
        )
        return self._last

    def _guide_held_tensions(
        self, tension: np.ndarray, q: np.ndarray, q_free: np.ndarray, spools: np.ndarray, held: np.ndarray
    ) -> np.ndarray:
        """Tensions when the guide holds sections straight (``held``, (12,) bool).

        Two corrections to the free arm's statics: (1) the guide, not the cables, carries the
        weight of the arm at the sections inside it, so their cables hold no load: pretension
        plus their stretch at the held shape; (2) where the spools bend a held section, the
        guide keeps it straight, so every cable's path differs from the free shape's (coupling
        included): pulling a coiled section's cables raises their tension until the tension
        limit faults.
        """
        arm = self.arm
        kc = statics.cable_stiffness_n_per_mm(arm)
        stretch = cables.cable_stretch_mm(arm, q, spools)
        t = tension.copy()
        if np.any(q != q_free):
            t += kc * (stretch - cables.cable_stretch_mm(arm, q_free, spools))
        cab = np.repeat(held, 4)
        t[cab] = arm.cable.pretension_n + kc[cab] * stretch[cab]
        return np.maximum(t, 0.0)


class TrueShapeModel:
    """The as-built arm's true shape (:mod:`hw_sim.arm_physics`) behind :class:`ShapeModel`'s interface.

    Args:
        arm: the robot file's arm (what the pack was told it drives).
        as_built: the arm as built (:mod:`hw_sim.as_built`).
        payload_g: payload at the TCP besides the end-effector, g.
    """

    def __init__(self, arm: Arm, as_built: AsBuilt, payload_g: float) -> None:
        self.arm = arm
        self.as_built = as_built
        self.payload_g = float(payload_g)
        self.physics = ArmPhysics(arm, as_built, payload_g)
        self._last_key: tuple[bytes, float] | None = None
        self._last: ArmShape | None = None
        self.last_state: TrueState | None = None

    def rest_spools(self, feed_mm: float) -> np.ndarray:
        """The spool positions (24,) mm the pack starts at with the arm at this feed: those the robot file's
        model gives there (where the controller left them).

        The pack was homed first, as an installer does: the arm fully fed, each pair's two cables
        tensioned alike, the encoders set to the kinematic reading of the straight arm (the arm
        sags under its weight while so homed). Behind the exit the arm then rests where the model's
        coil compensation puts it, not exactly at rest (the truth's coil is not the model's).
        """
        full = self.arm.total_length_mm
        self.physics.home(full, insertion.spools_for(self.arm, self.arm.zero_q(), full, weight=False))
        return insertion.spools_for(self.arm, self.arm.zero_q(), feed_mm)

    def compute(self, spools_mm: np.ndarray, feed_mm: float) -> ArmShape:
        """The arm's true shape for the motors' true spool positions (24,) mm and drum feed mm."""
        spools = np.array(spools_mm, dtype=float)
        key = (spools.tobytes(), float(feed_mm))
        if key == self._last_key and self._last is not None:
            return self._last
        st = self.physics.solve(spools, float(feed_mm))
        self.last_state = st
        self._last_key = key
        self._last = ArmShape(
            q_spools=st.q_equiv,
            q_true=st.q_equiv,
            backbone_mm=st.backbone_mm,
            tip_pose=st.tip_pose,
            tcp_pose=st.tcp_pose,
            tension_n=st.tension_n,
            feed_mm=st.feed_mm,
            faults=st.faults,
        )
        return self._last
