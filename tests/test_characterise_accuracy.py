"""The section VI.C tests' maths: the circle fit, the end-effector's own sag, the report's verdicts and the limits' defaults."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from executive.characterisation import accuracy as ACC
from executive.characterisation.iso9283 import LinearFit
from executive.characterisation.procedures import PayloadResult
from executive.commands.characterise_cmd import _load_limits
from skills.models.arm import Arm


def test_the_circle_fit_gives_a_known_circle_and_its_form_error() -> None:
    rng = np.random.default_rng(1)
    R = np.linalg.qr(rng.normal(size=(3, 3)))[0]
    th = np.linspace(0.0, math.pi, 19)
    radial = 0.05 * np.sin(5 * th)  # a known form error in the plane
    pts = np.stack([(5.0 + radial) * np.cos(th), (5.0 + radial) * np.sin(th), np.zeros_like(th)], axis=1) @ R.T + [100.0, -20.0, 7.0]
    centre, normal, r, err = ACC.fit_circle(pts)
    assert abs(abs(normal @ R[:, 2]) - 1.0) < 1e-9
    assert r == pytest.approx(5.0, abs=0.03) and np.linalg.norm(centre - [100.0, -20.0, 7.0]) < 0.05
    assert float(np.max(err)) == pytest.approx(0.05, abs=0.02)
    exact = np.stack([5.0 * np.cos(th), 5.0 * np.sin(th), np.zeros_like(th)], axis=1)
    assert float(np.max(ACC.fit_circle(exact)[3])) < 1e-9
    with pytest.raises(ValueError, match="on a line"):
        ACC.fit_circle(np.outer(np.arange(5.0), [1.0, 2.0, 3.0]))


def test_the_arc_plan_traces_the_circle_in_the_models_frame(arm: Arm) -> None:
    from skills.models import insertion

    _q_hold, qs, ik_miss = ACC.arc_plan(arm)
    pts = np.array([insertion.tcp_pose_base(arm, q, arm.total_length_mm)[:3, 3] for q in qs])
    _c, _n, r, err = ACC.fit_circle(pts)
    assert len(qs) == round(ACC.ARC_ANGLE_DEG / ACC.ARC_STEP_DEG) + 1 and ik_miss < 0.02
    assert r == pytest.approx(ACC.ARC_RADIUS_MM, abs=0.02) and float(np.max(err)) < 0.02
    assert np.linalg.norm(pts[-1] - pts[0]) == pytest.approx(2 * ACC.ARC_RADIUS_MM, abs=0.05)  # a half circle


def test_the_end_effectors_sag_is_the_measured_slope_at_its_mass(arm: Arm) -> None:
    assert ACC.end_effector_sag_mm(arm, 0.105) == pytest.approx(0.105 * arm.end_effector.mass_g)
    pr = PayloadResult(loads_g=[50.0, 100.0], deflections_mm=[5.0, 10.0], fit=LinearFit(0.1, 0.0, 1.0, 2))
    pr.unloaded_tip_mm, pr.unloaded_model_mm = [0.0, 0.0, -1.0], [0.0, 0.0, 0.0]
    text = "\n".join(ACC.payload_self_weight_lines(arm, pr))
    assert "1.000 mm from where" in text and f"{0.1 * arm.end_effector.mass_g:.2f} mm (paper: 4.8 mm)" in text


def test_the_verdicts_follow_the_limits() -> None:
    po = ACC.PositioningResult(labels=["a", "b"], commanded_mm=[[0, 0, 0]] * 2, attained_mm=[[0, 0, 0]] * 2, errors_mm=[0.4, 0.9])
    ar = ACC.ArcResult(errors_mm=[0.5], profile_errors_mm=[0.15, 0.25])
    limits = {"positioning": {"max_error_mm": 1.0}, "arc": {"max_profile_error_mm": 0.2}}
    verdicts: dict[str, bool] = {}
    text = "\n".join(ACC.report_lines({"positioning": po, "arc": ar}, limits, verdicts))
    assert verdicts == {"positioning": True, "arc": False}
    assert "max 0.900 mm over 2 poses (paper: 1 mm)" in text and "max 0.250 mm (paper: 0.2 mm)" in text


def test_a_limits_file_without_the_new_sections_takes_the_papers_figures(tmp_path: Path) -> None:
    p = tmp_path / "limits.yaml"
    p.write_text(
        "payload: {max_slope_mm_per_g: 0.12, min_r2: 0.98, paper_tolerance_pct: 5}\n"
        "navigation: {max_deviation_mm: 10, max_rms_mm: 5}\npose: {max_ap_mm: 1, max_rp_mm: 0.5}\n"
    )
    lim = _load_limits(p)
    assert lim["positioning"] == {"max_error_mm": 1.0} and lim["arc"] == {"max_profile_error_mm": 0.2}
