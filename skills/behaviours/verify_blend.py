"""The ``verify_blend`` skill: re-image the blended edge and measure it against the plan."""

from __future__ import annotations

from concurrent.futures import Future
from typing import Any

import numpy as np
import py_trees

from skills.behaviours.inspect import capture_pair, measure
from skills.behaviours.motion import RECORD_KEY, ReplaySkill, Report
from skills.behaviours.registry import Limit, Param, Result, register
from skills.behaviours.retract import reverse_record
from skills.models import blendplan as bp
from skills.pack.link import LinkError
from skills.pack.protocol import CameraFrame
from skills.world.cameras import Intrinsics
from skills.world.measure import Defect, expected_measurement
from skills.world.model import World

#: a stereo pair's geometry: left camera pose, right camera pose (base frame, 4x4), intrinsics
PairGeometry = tuple[np.ndarray, np.ndarray, Intrinsics]
#: what the re-measurement gives the tick: the pair, the measurement, the comparison with the plan
Remeasured = tuple[CameraFrame, CameraFrame, Defect | None, tuple[dict[str, float], str] | None]

__all__ = ["VerifyBlend", "plan_from_record", "measured_profile", "expected_of_plan", "compare_profiles", "compare_with_plan"]

PROBE_MM = 0.02  # the image of a cut this much deeper than the plan tells where the measurement responds to depth
UNBIASED_MM = 0.01  # error_vs_plan_mm counts the rows where the image of a perfect cut reads the plan within this
CLEAN_SIGMAS = 3.0  # a compared row's window must be set back past the notch threshold by this many of the edge's sigmas


def plan_from_record(rec: dict[str, Any]) -> bp.BlendPlan:
    """The :class:`~skills.models.blendplan.BlendPlan` written in ``blend_result`` / ``blend_plan``."""
    return bp.BlendPlan(
        depth_mm=float(rec["depth_mm"]),
        length_mm=float(rec["length_mm"]),
        radius_mm=float(rec["radius_mm"]),
        ratio=float(rec["ratio"]),
        span_position=float(rec["span_position"]),
        cutter_diameter_mm=float(rec["cutter_diameter_mm"]),
        passes_mm=tuple(float(x) for x in rec["passes_mm"]),
    )


def measured_profile(m: Defect, plan: bp.BlendPlan, span_length_mm: float | None) -> tuple[np.ndarray, np.ndarray] | None:
    """(u mm from the blend's centre, depth mm) of a measurement's edge profile (``profile_w_mm``,
    mm from the hub, converted with the span's length); None if the measurement has no profile
    or the span's length is not known."""
    if len(m.profile_depth_mm) == 0 or not span_length_mm:
        return None
    u = np.asarray(m.profile_w_mm, dtype=float) - plan.span_position * float(span_length_mm)
    return u, np.asarray(m.profile_depth_mm, dtype=float)


def expected_of_plan(
    world: World,
    blade: str,
    left_pose: np.ndarray,
    right_pose: np.ndarray,
    K: Intrinsics,
    plan: bp.BlendPlan,
    span_length_mm: float,
    deeper_mm: float = 0.0,
    like: Defect | None = None,
) -> Defect | None:
    """What the measurement would report of a cut exactly to ``plan`` (``deeper_mm`` deeper)
    from this pair's poses (base frame, 4x4) and intrinsics ``K``
    (``skills.world.measure.expected_measurement``), or None (intrinsics not the robot file's
    camera model, or no measurable edge). ``like``: the real measurement, whose notch threshold
    the image of the plan then uses (so both class each row alike), with its rows marked clean
    past that threshold by ``CLEAN_SIGMAS`` of the real edge's scatter."""
    Lp, Rp = np.asarray(left_pose, dtype=float), np.asarray(right_pose, dtype=float)
    w_c = plan.span_position * float(span_length_mm)
    u = np.linspace(-0.5 * plan.length_mm - 0.2, 0.5 * plan.length_mm + 0.2, 2001)
    B = float(np.linalg.norm(Rp[:3, 3] - Lp[:3, 3]))
    thr = (like.notch_threshold_mm or None) if like is not None else None
    margin = CLEAN_SIGMAS * like.edge_noise_mm if like is not None else 0.0
    return expected_measurement(
        world,
        blade,
        Lp,
        K,
        B,
        w_c + u,
        bp.arc_depth_mm(plan, u, plan.depth_mm + deeper_mm),
        right_pose_base=Rp,
        notch_threshold_mm=thr,
        clean_margin_mm=margin,
    )


def compare_with_plan(
    world: World,
    blade: str,
    m: Defect,
    pair: PairGeometry | None,
    plan: bp.BlendPlan,
    span_length_mm: float | None,
) -> tuple[dict[str, float], str] | None:
    """The profile comparison of measurement ``m`` with the plan (:func:`compare_profiles`),
    against the image of the plan and of a ``PROBE_MM`` deeper cut from the ``pair``'s (left
    pose, right pose, intrinsics) when they can be rendered, else directly; with how it was
    compared. None if ``m`` gives no profile. Renders two pairs: call it off the tick."""
    prof = measured_profile(m, plan, span_length_mm)
    if prof is None:
        return None
    exp = probe = clean = None
    if span_length_mm and pair is not None:
        left_pose, right_pose, K = pair
        m_exp = expected_of_plan(world, blade, left_pose, right_pose, K, plan, float(span_length_mm), like=m)
        if m_exp is not None:
            exp = measured_profile(m_exp, plan, span_length_mm)
            m_pr = expected_of_plan(world, blade, left_pose, right_pose, K, plan, float(span_length_mm), PROBE_MM, like=m)
            probe = measured_profile(m_pr, plan, span_length_mm) if m_pr is not None else None
            clean = m_exp.profile_clean
    got = compare_profiles(plan, prof, exp, probe, expected_clean=clean)
    return got, ("profile against the image of the plan" if exp is not None else "profile")


def _pair_geometry(left: CameraFrame, right: CameraFrame) -> PairGeometry:
    """(left pose, right pose, intrinsics) of two camera frames."""
    Lp = np.array(left.pose, dtype=float).reshape(4, 4)
    Rp = np.array(right.pose, dtype=float).reshape(4, 4)
    return Lp, Rp, Intrinsics(int(left.width), int(left.height), float(left.fx), float(left.fy), float(left.cx), float(left.cy))


def compare_profiles(
    plan: bp.BlendPlan,
    measured: tuple[np.ndarray, np.ndarray],
    expected: tuple[np.ndarray, np.ndarray] | None,
    probe: tuple[np.ndarray, np.ndarray] | None = None,
    expected_clean: np.ndarray | None = None,
) -> dict[str, float]:
    """The blend's profile error from a measured profile (u mm from the blend's centre, depth mm).

    ``expected`` is the measurement of a cut exactly to the plan imaged from the same pose,
    ``probe`` that of a cut ``PROBE_MM`` deeper. The edge is resolved in a row where the probe
    reads between half and one and a half times ``PROBE_MM`` deeper than the expected (the
    measurement responds to the depth there: not where the cut is shallower than the
    silhouette's tangent point, or hidden behind the undamaged edge, near the blend's ends)
    and, given ``expected_clean`` (per row of ``expected``: its whole averaging window set back
    clearly past the notch threshold), where the image of the plan is clean on both sides: toward
    the ends a row's side of the threshold flips with the noise and moves the averaged profile
    by a share of the silhouette offset, ~0.02 mm, whatever the cut.
    ``error_mm`` is the largest |measured - expected| over the resolved rows (over all rows of
    the blend's length without a probe), ``error_all_mm`` over all of them, ``error_vs_plan_mm``
    the largest |measured - planned| over the resolved rows where the image of a perfect cut
    reads the plan within ``UNBIASED_MM``, ``error_vs_plan_all_mm`` over all of them, ``resolved_fraction`` the share of the blend's rows resolved. Without ``expected``,
    every error is |measured - planned| over the whole length.
    """
    u, d = measured
    sel = np.abs(u) <= 0.5 * plan.length_mm
    if not sel.any():
        raise ValueError("no measured point lies within the blend's length")
    planned = bp.arc_depth_mm(plan, u[sel])
    direct = float(np.max(np.abs(d[sel] - planned)))
    if expected is None:
        return {
            "error_mm": direct,
            "error_all_mm": direct,
            "error_vs_plan_mm": direct,
            "error_vs_plan_all_mm": direct,
            "resolved_fraction": 1.0,
        }

    def at(p: tuple[np.ndarray, np.ndarray]) -> np.ndarray:
        o = np.argsort(p[0])
        return np.interp(u[sel], p[0][o], p[1][o])

    exp_at = at(expected)
    diff = np.abs(d[sel] - exp_at)
    if probe is not None:
        resp = (at(probe) - exp_at) / PROBE_MM
        seen = (resp > 0.5) & (resp < 1.5)
    else:
        seen = np.ones(len(exp_at), dtype=bool)
    if expected is not None and expected_clean is not None and len(expected_clean) == len(expected[0]):
        o = np.argsort(expected[0])
        seen &= np.interp(u[sel], expected[0][o], np.asarray(expected_clean, dtype=float)[o], left=0.0, right=0.0) > 0.999
    err = float(np.max(diff[seen])) if seen.any() else float(np.max(diff))
    true_to_plan = seen & (np.abs(exp_at - planned) <= UNBIASED_MM)  # where the image of the plan reads the plan
    vs_plan = float(np.max(np.abs(d[sel][true_to_plan] - planned[true_to_plan]))) if true_to_plan.any() else direct
    return {
        "error_mm": err,
        "error_all_mm": float(np.max(diff)),
        "error_vs_plan_mm": vs_plan,
        "error_vs_plan_all_mm": direct,
        "resolved_fraction": float(seen.mean()),
    }


@register(
    "verify_blend",
    params=(
        Param(
            "max_error_mm",
            float,
            "largest allowed |measured - planned| depth over the blend, mm",
            unit="mm",
            default=0.02,
            minimum=0.001,
            maximum=5.0,
        ),
        Param("left_camera", str, "name of the left camera", default="left"),
        Param("right_camera", str, "name of the right camera", default="right"),
        Param("capture_timeout_s", float, "time allowed for each capture, s", unit="s", default=5.0, minimum=0.1, maximum=60.0),
        Param("defect_key", str, "blackboard entry of the original measurement (for the blade and span)", default="defect"),
    ),
    reads=("blend_result", "{defect_key}"),
    writes=("blend_verified", "blend_error_mm", "blend_check", "q_cmd", "feed_cmd_mm", "insertion_record"),
    fields={
        "blend_check": (
            "error_mm",
            "error_all_mm",
            "error_vs_plan_mm",
            "error_vs_plan_all_mm",
            "resolved_fraction",
            "measured_depth_mm",
            "measured_length_mm",
            "planned_depth_mm",
            "planned_length_mm",
            "uncertainty_mm",
            "compared",
        )
    },
    example={"verify_blend": {"max_error_mm": 0.02}},
    results=(
        Result(
            "blend_check",
            "verified",
            "{error_mm:.3f} mm from the plan ({compared}; {resolved_fraction:.0%} of the blend's rows resolved), "
            "measured {measured_depth_mm:.2f} mm deep, {measured_length_mm:.2f} mm long",
            (
                "error_mm",
                "error_vs_plan_mm",
                "resolved_fraction",
                "measured_depth_mm",
                "measured_length_mm",
                "planned_depth_mm",
                "planned_length_mm",
                "uncertainty_mm",
                "compared",
            ),
            limits=(Limit("error_mm", "<=", "max_error_mm", "blend against its plan"),),
        ),
    ),
)
class VerifyBlend(ReplaySkill):
    """Re-image the blended edge with the stereo pair and measure its profile against the plan.

    First the arm backs off along the recorded insertion to the feed where ``inspect``
    measured (the blend's approach brought the cutter to the edge, too close for the
    cameras). The pair is then captured and measured off the tick
    (``skills.world.measure_defect`` on the blended edge: the blend is the new recess). The error is the largest
    difference between the measured depth and the measurement of a cut exactly to the plan,
    imaged from the same pose with the camera model (``skills.world.measure.expected_measurement``),
    over the rows where the measurement responds to depth (a cut ``PROBE_MM`` deeper, imaged the
    same way, reads about that much deeper): so the ends of the blend, where it is shallower
    than the depth at which the cameras see an edge cut back at all or hidden behind the
    undamaged edge, are not counted as errors, nor are the measurement's own small biases, nor
    rows whose averaging window reaches a row at the notch threshold (the image of the plan is
    measured with the real measurement's threshold; :func:`compare_profiles`,
    ``resolved_fraction`` says how much of the blend was compared). When the pair cannot be
    rendered (intrinsics that are not the robot file's camera model), the largest
    |measured - planned| over the length (``skills.models.blendplan.profile_error_mm``); without a
    measured profile, the larger of the depth and length differences.

    Reads: ``blend_result`` (the plan and what was cut), ``{defect_key}`` (blade, span, feed).
    Writes: ``q_cmd``, ``feed_cmd_mm``, ``insertion_record`` (trimmed), ``blend_verified`` (bool), ``blend_error_mm``, ``blend_check`` {measured_depth_mm,
    measured_length_mm, planned_depth_mm, planned_length_mm, error_mm, uncertainty_mm,
    error_all_mm (against the expected image over the whole length), error_vs_plan_mm
    (|measured - planned| where the edge is resolved), error_vs_plan_all_mm (over the whole
    length), resolved_fraction, compared}.
    Fails: a camera that does not answer, no recess found where the blend should be, or an
    error over ``max_error_mm`` (saying by how much).
    """

    def __init__(self, name: str, **params: Any) -> None:
        super().__init__(name, **params)
        self.bb.register_key(key=RECORD_KEY, access=py_trees.common.Access.WRITE)
        self._mfuture: Future[Remeasured] | None = None
        self._measuring = False
        self._plan_for_work: tuple[bp.BlendPlan | None, float | None] = (None, None)

    def start_motion(self, q0: np.ndarray, feed0_mm: float) -> str:
        key = str(self.params["defect_key"])
        self._defect = self.bb.get(key) if self.bb.exists(key) else None
        self._measuring = False
        self._mfuture = None
        # back off along the recorded insertion to where the cameras measured the defect
        back_to = (self._defect or {}).get("feed_mm") if isinstance(self._defect, dict) else None
        rec = self.bb.get(RECORD_KEY) if self.bb.exists(RECORD_KEY) else None
        self._queue: list[tuple[float, Any]] = []
        if back_to is not None and rec and feed0_mm > float(back_to) + 1e-6:
            self._queue = reverse_record(list(rec), feed0_mm, float(back_to))
            self.log("info", f"{self.name}: backing off {feed0_mm - float(back_to):.2f} mm to the inspection stand-off")
        self._i = 0
        return ""

    def motion_update(self) -> py_trees.common.Status:
        if not self._measuring:
            status = super().motion_update()
            if status != py_trees.common.Status.SUCCESS:
                self.feedback_message = "backing off to the stand-off"
                return status
            # trim the record to where the arm now is, then image
            if self._queue and self.bb.exists(RECORD_KEY) and self.bb.get(RECORD_KEY):
                f_now = self._queue[-1][0]
                rec = self.bb.get(RECORD_KEY)
                rec[:] = [(f, q) for f, q in rec if f <= f_now + 1e-9]
            self._measuring = True
            res = self.bb.get("blend_result") if self.bb.exists("blend_result") else None
            d = self._defect if isinstance(self._defect, dict) else {}
            try:
                span = d.get("span_length_mm")
                self._plan_for_work = (plan_from_record(res) if res else None, float(span) if span else None)
            except (KeyError, TypeError, ValueError):
                self._plan_for_work = (None, None)
            self._mfuture = self.submit(self._work)
        return self.measure_update()

    def _work(self) -> Remeasured:
        p = self.params
        if self.link is None:
            raise LinkError("no pack link: the executive passes it to skills in setup()")
        key = str(p["defect_key"])
        d = self._defect
        blade = str(d.get("blade", "")) if isinstance(d, dict) else ""
        left, right = capture_pair(self.link, str(p["left_camera"]), str(p["right_camera"]), float(p["capture_timeout_s"]))
        if not blade:
            raise ValueError(f"{key!r} names no blade to re-measure")
        m = measure(left, right, self.world, blade)  # raises without a world
        cmp = None
        plan, span_len = self._plan_for_work
        if m is not None and plan is not None and self.world is not None:
            cmp = compare_with_plan(self.world, blade, m, _pair_geometry(left, right), plan, span_len)
        return left, right, m, cmp

    def measure_update(self) -> py_trees.common.Status:
        """Wait for the re-measurement and compare it with the plan."""
        if self._mfuture is None:
            return self.fail("internal: no measurement under way")
        if not self._mfuture.done():
            self.feedback_message = "re-imaging the blended edge"
            return py_trees.common.Status.RUNNING
        fut, self._mfuture = self._mfuture, None
        self.bb.set("blend_verified", False)
        try:
            left, right, m, cmp = fut.result()
        except LinkError as exc:
            return self.fail(f"camera: {exc}")
        except Exception as exc:  # noqa: BLE001
            return self.fail(f"measurement failed: {type(exc).__name__}: {exc}")
        if self.events is not None:
            self.events.image(str(self.params["left_camera"]), left)
            self.events.image(str(self.params["right_camera"]), right)
        res = self.bb.get("blend_result")
        if not res:
            return self.fail("no blend_result: run blend first")
        plan = plan_from_record(res)
        if m is None:
            return self.fail("no recess found on the edge where the blend should be")
        extra: dict[str, float] = {}
        if cmp is not None:
            extra, how = dict(cmp[0]), cmp[1]
            err = extra.pop("error_mm")
        else:
            err = max(abs(float(m.depth_mm) - plan.depth_mm), abs(float(m.length_mm) - plan.length_mm))
            how = "depth and length"
        check = {
            "error_mm": float(err),
            **extra,
            "measured_depth_mm": float(m.depth_mm),
            "measured_length_mm": float(m.length_mm),
            "planned_depth_mm": plan.depth_mm,
            "planned_length_mm": plan.length_mm,
            "uncertainty_mm": float(m.uncertainty_mm),
            "compared": how,
        }
        self.bb.set("blend_check", Report(check))
        self.bb.set("blend_error_mm", float(err))
        lim = float(self.params["max_error_mm"])
        msg = (
            f"blend measured: depth {check['measured_depth_mm']:.3f} mm (plan {plan.depth_mm:.3f}), length {check['measured_length_mm']:.3f} mm "
            f"(plan {plan.length_mm:.3f}); {how} error {err:.3f} mm"
        )
        self.log("info", f"{self.name}: {msg}")
        if err > lim:
            return self.fail(f"{msg} exceeds {lim:g} mm")
        self.bb.set("blend_verified", True)
        self.feedback_message = msg
        return py_trees.common.Status.SUCCESS

    def on_terminate(self, new_status: py_trees.common.Status) -> None:
        super().on_terminate(new_status)
        if self._mfuture is not None:
            self._mfuture.cancel()
            self._mfuture = None
