"""What a path must respect for a given arm: body radius and curvature limit along the path.

Follow-the-leader puts the arm's part at arc length ``a`` (from the base) onto path arc length
``u = a - (L_total - feed_mm)``. Over an insertion that ends at feed ``P`` (the path's length),
path point ``u`` is visited by every part of the arm from arc ``u + L_total - P`` up to the tip.
The arm tapers toward the tip and its proximal sections are the longest, so the widest part and
the one with the tightest curvature limit that ever lies at ``u`` are both the part at
``u + L_total - P``: the path's needs at ``u`` follow from that one section.

A section of length S whose joints bend at most ``beta_max`` per axis holds a constant
curvature of up to ``beta_max / S`` (1/mm); the planner uses a fraction of it (``bend_use``) so
the tip-following optimiser keeps some room.
"""

from __future__ import annotations

import bisect
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from skills.models.arm import Arm

__all__ = ["ArmProfile"]


@dataclass(frozen=True)
class ArmProfile:
    """Radius, section and curvature limit of the arm as functions of arc length.

    Attributes:
        arm: the robot.
        bend_use: fraction of each section's bend limit a planned path may use (0..1].
        tail_mm: length by which the path will go on beyond the polyline being worked on (a
            fixed ending appended afterwards): the parts of the arm passing each point are that
            much more proximal.
    """

    arm: Arm
    bend_use: float = 0.8
    tail_mm: float = 0.0

    @property
    def length_mm(self) -> float:
        """Arm length from the base to the tip disk, mm."""
        return self.arm.total_length_mm

    def section_at1(self, arc_mm: float) -> int:
        """:meth:`section_at` for one arc length, without numpy (the planner's inner loop)."""
        starts = self._starts
        a = min(max(arc_mm, 0.0), self.length_mm)
        return max(0, min(bisect.bisect_right(starts, a) - 1, len(starts) - 1))

    def radius_at1(self, arc_mm: float) -> float:
        """:meth:`radius_at` for one arc length, without numpy."""
        return self._radii[self.section_at1(arc_mm)]

    @cached_property
    def _starts(self) -> list[float]:
        return [float(v) for v in self.arm.section_starts_mm]

    @cached_property
    def _radii(self) -> list[float]:
        return [float(v) for v in self.arm.section_outer_radii_mm]

    def section_at(self, arc_mm: np.ndarray | float) -> np.ndarray:
        """Index of the section holding arm arc length ``arc_mm`` (clipped to the arm)."""
        a = np.clip(np.asarray(arc_mm, dtype=float), 0.0, self.length_mm)
        idx = np.searchsorted(self.arm.section_starts_mm, a, side="right") - 1
        return np.clip(idx, 0, self.arm.n_sections - 1)

    def radius_at(self, arc_mm: np.ndarray | float) -> np.ndarray:
        """Outer radius of the arm at arm arc length ``arc_mm``, mm."""
        return self.arm.section_outer_radii_mm[self.section_at(arc_mm)]

    def curvature_limit_at(self, arc_mm: np.ndarray | float) -> np.ndarray:
        """Largest planned curvature (1/mm) the section at ``arc_mm`` may be asked to hold."""
        k = self.section_at(arc_mm)
        return self.bend_use * self.arm.joint_limits_rad[k] / self.arm.section_lengths_mm[k]

    def arm_arc_on_path(self, path_arc_mm: np.ndarray | float, path_length_mm: float) -> np.ndarray:
        """Arm arc length of the widest part that ever lies at ``path_arc_mm`` (insertion to the path's end)."""
        return np.asarray(path_arc_mm, dtype=float) + self.length_mm - float(path_length_mm) - self.tail_mm

    def required_distance(self, path_arc_mm: np.ndarray, path_length_mm: float, margin_mm: float) -> np.ndarray:
        """Distance each path point must keep from every surface: passing radius plus margin, mm."""
        return self.radius_at(self.arm_arc_on_path(path_arc_mm, path_length_mm)) + margin_mm

    def curvature_limit_on_path(self, path_arc_mm: np.ndarray, path_length_mm: float) -> np.ndarray:
        """Curvature limit (1/mm) at each path point: that of the most proximal section passing it."""
        return self.curvature_limit_at(self.arm_arc_on_path(path_arc_mm, path_length_mm))

    def section_on_path(self, path_arc_mm: np.ndarray, path_length_mm: float) -> np.ndarray:
        """Index of the most proximal section that passes each path point."""
        return self.section_at(self.arm_arc_on_path(path_arc_mm, path_length_mm))
