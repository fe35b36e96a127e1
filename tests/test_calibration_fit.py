"""Calibration's fit recovers an arm's parameters from tracked poses, and its report lists them.

The data here are made by the controller's own measurement model (``identification``) with
known "true" parameters and the tracker's noise, so the fit's only error is the noise and the
prior: the identification must cut the parameter error against that truth by well over the
issue's 70 %, and ``report.json`` must list every parameter as {name, nominal, identified, true}
with the fit's residual. (On the simulated as-built arm the model differs from the physics; the
figures of that are in docs/as-built.md, Calibration.)
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from executive.characterisation import calibration as CAL
from executive.characterisation import identification as I
from executive.characterisation.calibration_report import group_errors, write_report
from skills.models import insertion
from skills.models.arm import Arm

GROUPS = ["section_length_mm", "spool_zero_mm", "exit_angle_rad"]


def _measurements(arm: Arm, rng: np.random.Generator) -> list[I.Measurement]:
    runs = CAL.calibration_plan(arm, quick=True, seed=3)
    full = float(arm.total_length_mm)
    poses = [q for st in runs[0].stages for q in st.poses]
    return [
        I.Measurement(
            encoder_mm=insertion.spools_for(arm, q, full),
            drum_mm=full,
            payload_g=0.0,
            fed_inward=False,
            tcp_mm=np.zeros(3),
            q_rad=q,
            feed_mm=full,
            label="sweep",
        )
        for q in poses
    ]


def test_the_fit_recovers_the_parameters_that_made_the_measurements(arm: Arm, tmp_path: Path) -> None:
    rng = np.random.default_rng(7)
    ms = _measurements(arm, rng)
    truth = I.nominal_values(arm)
    dl = rng.normal(0.0, 0.15, arm.n_sections)
    truth["section_length_mm"] = truth["section_length_mm"] + dl - dl.mean()  # the pack's full travel keeps the sum
    truth["spool_zero_mm"] = truth["spool_zero_mm"] + rng.normal(0.0, 0.1, arm.n_dof)
    truth["exit_angle_rad"] = truth["exit_angle_rad"] + rng.normal(0.0, 2e-3, 2)
    model = I.MeasurementModel(arm, ms)
    y = model.tcp(truth) + rng.normal(0.0, 0.01, (len(ms), 3))
    ms = [I.Measurement(**{**m.__dict__, "tcp_mm": yi}) for m, yi in zip(ms, y, strict=True)]
    model = I.MeasurementModel(arm, ms)
    result = I.fit(model, GROUPS, noise_mm=0.01)
    rows, average = group_errors(result, truth)
    assert {r.group for r in rows} == set(GROUPS)
    assert average >= 0.8, [(r.group, r.before, r.after) for r in rows]
    assert all(r.reduction > 0.5 for r in rows), [(r.group, r.reduction) for r in rows]
    assert float(np.sqrt(np.mean(result.residual_after_mm**2))) < 0.05 < float(np.sqrt(np.mean(result.residual_before_mm**2)))

    summary = write_report(tmp_path, arm, {"robot": arm.name}, result, truth, [[0.0, 0.0, 0.0]] * len(ms), [m.label for m in ms], {})
    doc = json.loads((tmp_path / "report.json").read_text())
    assert summary["average_reduction"] == doc["average_reduction"] == average
    names = {p["name"] for p in doc["parameters"]}
    assert "section_length_mm[11]" in names and "spool_zero_mm[23]" in names and "exit_angle_deg[1]" in names
    p = next(p for p in doc["parameters"] if p["name"] == "spool_zero_mm[5]")
    assert set(p) >= {"name", "nominal", "identified", "true"}
    assert p["true"] == truth["spool_zero_mm"][5] and p["identified"] == result.values["spool_zero_mm"][5]
    assert doc["residual_mm"]["after_rms"] < doc["residual_mm"]["before_rms"]
    assert "falls by" in (tmp_path / "report.md").read_text()
