"""How the arm is drawn: the backbone cut into one strip per section, only the part out of the guide.

:class:`ArmDisplay` is worked out once from the robot (:class:`skills.models.arm.Arm`) when the
recorder logs the static scene; the flush asks it for each buffered shape's strips and tip
frames. :class:`TipTrace` is where the estimated tip has been. Pure numpy: nothing here logs.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from skills.models.arm import Arm
from skills.models.insertion import ShapeEstimate
from skills.models.kinematics import backbone_layout

TRACE_MIN_STEP_MM = 0.5
TRACE_MAX_POINTS = 4000


class ArmDisplay:
    """The arm's drawing: each section's span of backbone points, which points are out of the guide, tip frames.

    Args:
        arm: the robot (sections, radii, backbone layout).
    """

    def __init__(self, arm: Arm) -> None:
        idx, arc = backbone_layout(arm)
        self.n_sections = arm.n_sections
        self.n_backbone = len(idx)
        self.total_length_mm = float(arm.total_length_mm)
        self.section_radii_mm = np.asarray(arm.section_outer_radii_mm, dtype=float)
        #: arc length of each backbone point from the base (straight arm)
        self.arc_mm = np.asarray(arc, dtype=float)
        #: length of each tip frame's axis arrows
        self.frame_axis_mm = 1.2 * float(np.max(self.section_radii_mm))
        spans = []
        for k in range(arm.n_sections):
            members = np.flatnonzero(idx == k)
            start = max(int(members[0]) - 1, 0)  # from the previous section's last point: the strips join
            spans.append((start, int(members[-1]) + 1))
        #: backbone points [a, b) drawn as section k's strip
        self.spans: list[tuple[int, int]] = spans
        self._ends = np.array([b - 1 for (_a, b) in spans])

    def behind_mm(self, feed_mm: float) -> float:
        """Length of the arm still behind the guide exit at drum feed ``feed_mm``."""
        return self.total_length_mm - float(feed_mm)

    def exposed(self, behind_mm: float | None) -> np.ndarray | None:
        """Mask of the backbone points out of the guide (None: all), with the base point of the exposed part."""
        if behind_mm is None:
            return None
        return joined(self.arc_mm >= behind_mm - 1e-6)

    @staticmethod
    def shown(estimates: Sequence[ShapeEstimate]) -> list[np.ndarray]:
        """Each estimate's drawn points: those out of the guide and the one behind them that joins them to the exit."""
        return [joined(e.exposed) for e in estimates]

    def section_strips(self, estimates: Sequence[ShapeEstimate], shown: Sequence[np.ndarray]) -> list[list[np.ndarray]]:
        """For each section, the points each estimate draws of it (``shown``: :meth:`shown`; maybe none)."""
        bbs = [np.asarray(e.backbone_mm, dtype=np.float32) for e in estimates]
        return [[bb[a:b][m[a:b]] for bb, m in zip(bbs, shown)] for (a, b) in self.spans]

    def truth_strip(self, backbone_mm: np.ndarray, behind_mm: float | None) -> np.ndarray:
        """The simulator's backbone as drawn: only the part out of the guide when its points match the model's."""
        mask = self.exposed(behind_mm) if len(backbone_mm) == self.n_backbone else None
        return backbone_mm if mask is None else backbone_mm[mask]

    def frame_arrows(self, estimates: Sequence[ShapeEstimate], shown: Sequence[np.ndarray]) -> tuple[list[np.ndarray], list[np.ndarray]]:
        """Tip frames (x, y, z axis arrows) of the sections whose tip is drawn (``shown``: :meth:`shown`), per estimate.

        Returns:
            origins, vectors: one (3 x sections shown, 3) array each per estimate.
        """
        origins, vectors = [], []
        for est, m in zip(estimates, shown):
            frames = np.asarray(est.section_frames, dtype=float)
            axes = frames[:, :3, :3].transpose(0, 2, 1) * self.frame_axis_mm  # (sections, axis, xyz)
            vis = m[self._ends] if len(m) else np.ones(self.n_sections, dtype=bool)
            origins.append(np.repeat(frames[vis, :3, 3], 3, axis=0))
            vectors.append(axes[vis].reshape(-1, 3))
        return origins, vectors


def joined(m: np.ndarray) -> np.ndarray:
    """A mask of the points out of the guide with the last point behind it, which joins the strip to the exit."""
    first = int(np.argmax(m)) if m.any() else len(m)
    if 0 < first < len(m):
        m = m.copy()
        m[first - 1] = True
    return m


class TipTrace:
    """Where the tip has been: points at least 0.5 mm apart (the whole trace thinned to at most 4000).

    The recording logs each new part once (:meth:`take_new`); the blueprint shows the parts from
    the start up to the time cursor.
    """

    def __init__(self) -> None:
        self._points: list[np.ndarray] = []
        self._new: list[np.ndarray] = []
        self._last_taken: np.ndarray | None = None
        #: True when points were added since the trace was last logged
        self.dirty = False

    def extend(self, tips: np.ndarray) -> None:
        """Add the tips (rows, 3) that moved far enough from the last point."""
        for p in tips:
            if not self._points or float(np.linalg.norm(p - self._points[-1])) >= TRACE_MIN_STEP_MM:
                pt = np.array(p, dtype=np.float32)
                self._points.append(pt)
                self._new.append(pt)
                self.dirty = True
        if len(self._points) > TRACE_MAX_POINTS:
            self._points = self._points[::2] + ([self._points[-1]] if len(self._points) % 2 == 0 else [])

    def points(self) -> np.ndarray:
        """The trace (N, 3) mm."""
        return np.asarray(self._points)

    def take_new(self) -> np.ndarray:
        """The points added since the last call (M, 3) mm, after the last point it returned (so the parts join)."""
        pts = ([self._last_taken] if self._last_taken is not None else []) + self._new
        if self._new:
            self._last_taken = self._new[-1]
        self._new = []
        self.dirty = False
        return np.asarray(pts, dtype=np.float32).reshape(-1, 3)
