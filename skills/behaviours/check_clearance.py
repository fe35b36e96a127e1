"""The ``check_clearance`` skill: is the arm, as commanded, clear of the engine by a margin?"""

from __future__ import annotations

import math

import numpy as np
import py_trees

from skills.behaviours.base import Skill
from skills.behaviours.motion import FEED_KEY, Q_KEY, ClearanceGuard, clearance_guard
from skills.behaviours.registry import Limit, Param, Result, register

__all__ = ["CheckClearance"]


@register(
    "check_clearance",
    params=(
        Param(
            "min_mm",
            float,
            "smallest clearance allowed between any section and the engine, mm",
            unit="mm",
            default=1.0,
            minimum=0.0,
            maximum=100.0,
        ),
    ),
    writes=("clearance_mm",),
    example={"check_clearance": {"min_mm": 1.0}},
    results=(
        Result(
            "clearance_mm",
            "clearance",
            "{clearance_mm:.2f} mm between the arm and the engine",
            ("clearance_mm",),
            limits=(Limit("clearance_mm", ">=", "min_mm", "clearance to the engine"),),
        ),
    ),
)
class CheckClearance(Skill):
    """Succeed when every exposed section of the arm, as commanded, is at least ``min_mm`` from the engine.

    The check runs on the engine model (``skills.world.Clearance``) for the commanded
    configuration and feed; it is a condition (one tick), usable in a ``guard`` around a
    motion or a blend.

    Reads: ``q_cmd``, ``feed_cmd_mm`` (a straight arm at the pack's feed when unset).
    Writes: ``clearance_mm`` (the smallest clearance; a large number with no world).
    Fails: a section closer than ``min_mm`` (naming it and the surface), or the check
    itself fails.
    """

    def __init__(self, name: str, **params: object) -> None:
        super().__init__(name, **params)
        for k in (Q_KEY, FEED_KEY):
            self.bb.register_key(key=k, access=py_trees.common.Access.READ)

    def setup(self, **kwargs: object) -> None:
        super().setup(**kwargs)
        self._guard: ClearanceGuard | None = None

    def update(self) -> py_trees.common.Status:
        try:
            if self._guard is None:
                self._guard = clearance_guard(self.world, self.arm)
            if self.bb.exists(Q_KEY) and self.bb.exists(FEED_KEY) and self.bb.get(Q_KEY) is not None:
                q = np.asarray(self.bb.get(Q_KEY), dtype=float)
                feed = float(self.bb.get(FEED_KEY))
            else:
                tel = self.link.latest() if self.link is not None else None
                q, feed = self.arm.zero_q(), float(tel.drum_feed_mm) if tel is not None else 0.0
            clear, where = self._guard.check(q, feed)
        except Exception as exc:  # noqa: BLE001 - never raise out of update
            return self.fail(f"clearance check failed: {type(exc).__name__}: {exc}")
        self.bb.set("clearance_mm", float(clear) if math.isfinite(clear) else 1e9)
        if self.events is not None and math.isfinite(clear):
            self.events.scalar("clearance_mm", float(clear))
        if clear < float(self.params["min_mm"]):
            return self.fail(f"{where} is {clear:.2f} mm from the engine (< {self.params['min_mm']:g} mm)")
        self.feedback_message = f"clearance {clear:.2f} mm" if math.isfinite(clear) else "no world: nothing to hit"
        return py_trees.common.Status.SUCCESS
