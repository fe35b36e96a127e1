"""The ``uncoil`` skill: feed a length of arm out of the drum, correcting the coil's exit error."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from skills.behaviours.motion import SteppedMotionSkill, StepResult
from skills.behaviours.registry import Param, register

__all__ = ["Uncoil", "residual_problem"]


def residual_problem(residuals: dict[str, Any], tol_mm: float, tol_rad: float) -> str:
    """Which exit residual is out of tolerance ("" when all are inside).

    Residuals named ``*_mm`` are compared with ``tol_mm``, ``*_rad`` with ``tol_rad``; other
    entries are ignored.
    """
    for k, v in residuals.items():
        try:
            x = abs(float(v))
        except (TypeError, ValueError):
            continue
        if k.endswith("_mm") and x > tol_mm:
            return f"exit residual {k} = {x:.3f} mm exceeds {tol_mm:g} mm"
        if k.endswith("_rad") and x > tol_rad:
            return f"exit residual {k} = {math.degrees(x):.3f} deg exceeds {math.degrees(tol_rad):g} deg"
    return ""


@register(
    "uncoil",
    params=(
        Param(
            "feed_mm",
            float,
            "drum feed to reach: length of arm out of the guide at the end, mm",
            unit="mm",
            minimum=0.0,
            maximum=1300.0,
            robot_max="total_length_mm",
        ),
        Param("step_mm", float, "feed between S-bend solves, mm", unit="mm", default=5.0, minimum=0.5, maximum=50.0),
        Param(
            "exit_tolerance_mm",
            float,
            "largest exit position residual after correction, mm",
            unit="mm",
            default=0.5,
            minimum=0.001,
            maximum=10.0,
        ),
        Param(
            "exit_tolerance_deg",
            float,
            "largest exit angle residual after correction, deg",
            unit="deg",
            default=0.5,
            minimum=0.001,
            maximum=10.0,
        ),
        Param("feed_speed_mm_s", float, "drum speed (0: the drum's feed speed), mm/s", unit="mm/s", default=0.0, minimum=0.0, maximum=20.0),
    ),
    writes=("q_cmd", "feed_cmd_mm", "insertion_record"),
    example={"uncoil": {"feed_mm": 60.0}},
)
class Uncoil(SteppedMotionSkill):
    """Feed the arm out of the drum to ``feed_mm`` of the drum with the S-bend correction of the coil's exit error.

    Every ``step_mm`` of feed, the uncoil solver (``skills.solvers.sbend.solve_sbend``)
    gives the configuration whose S-bend (the first two sections wholly out of the guide)
    cancels the exit error the drum model predicts (``skills.models.drum``); the step is sent only if
    its residuals are inside the tolerances. Until two sections are out (100 mm with the
    shipped arm) nothing can bend and the arm feeds straight. Steps are solved off the tick
    while the drum moves.

    Reads: ``q_cmd``, ``feed_cmd_mm`` (else the pack's telemetry).
    Writes: ``q_cmd``, ``feed_cmd_mm``, appends each step to ``insertion_record``.
    Fails: a residual outside the exit tolerances (the arm stops at the last good step), the
    solver fails, the feed would pass the arm's length or is behind the present feed, or the
    pack faults / over-tensions.
    """

    records = True

    def streamer_options(self) -> dict[str, Any]:
        v = float(self.params["feed_speed_mm_s"])
        return {"feed_speed_mm_s": v} if v > 0 else {}

    def start_motion(self, q0: np.ndarray, feed0_mm: float) -> str:
        self._q = q0
        self._feed0 = feed0_mm
        self._target = float(self.params["feed_mm"])
        self._k = 0
        if self._target > self.arm.total_length_mm:
            return f"a feed of {self._target:g} mm would pass the arm's length of {self.arm.total_length_mm:g} mm"
        if self._target < feed0_mm - 1e-6:
            return f"the arm is already out {feed0_mm:.1f} mm, past the {self._target:g} mm asked (uncoil only feeds out; use retract)"
        from skills.solvers.sbend import sbend_sections, solve_sbend

        self._solve = solve_sbend
        if sbend_sections(self.arm, self._target) is None:
            self.log(
                "info", f"{self.name}: fewer than two sections out of the guide up to {self._target:g} mm: feeding straight (no S-bend yet)"
            )
        return ""

    def _behind(self, feed_mm: float) -> np.ndarray:
        """Sections not wholly out of the guide at a feed (held straight)."""
        starts = np.asarray(self.arm.section_starts_mm)
        return starts < self.arm.total_length_mm - feed_mm - 1e-9

    def produce(self) -> StepResult | None:
        from skills.solvers.sbend import sbend_sections

        step = float(self.params["step_mm"])
        if self._feed0 + self._k * step >= self._target - 1e-9:
            return None
        self._k += 1
        feed = min(self._feed0 + self._k * step, self._target)
        metrics: dict[str, float] = {"insertion_mm": feed}
        if sbend_sections(self.arm, feed) is None:
            # fewer than two sections out of the guide: nothing can bend yet; feed straight
            # (tip-following, given the same exit model, corrects the error from there on)
            q = self._q.copy()
            q[self._behind(feed)] = 0.0
            self._q = q
            return self.step_result(feed, q, **metrics)
        q, residuals = self._solve(self.arm, feed, self._q)
        q = np.asarray(q, dtype=float).reshape(self.arm.n_sections, 2)
        residuals = dict(residuals)
        metrics.update({f"uncoil/{k}": float(v) for k, v in residuals.items() if isinstance(v, int | float) and not isinstance(v, bool)})
        if residuals.get("ok") is False:
            return self.step_result(feed, q, f"uncoil at {feed:.1f} mm: {residuals.get('reason') or 'the S-bend solver failed'}", **metrics)
        why = residual_problem(residuals, float(self.params["exit_tolerance_mm"]), math.radians(float(self.params["exit_tolerance_deg"])))
        if why:
            return self.step_result(feed, q, f"uncoil at {feed:.1f} mm: {why}", **metrics)
        self._q = q
        return self.step_result(feed, q, **metrics)
