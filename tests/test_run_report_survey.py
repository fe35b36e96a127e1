"""The report of a survey: the stage drawn as a disk with each blade coloured by its decision
(figures/survey.png: the damaged blades' spokes in their decision's colour), a row per damaged
blade, and the count of clean ones."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from PIL import Image

from executive.journal import Journal, RunFolder
from executive.run_report import write_report
from executive.run_results import ResultLine, RunResults


def _blade(k: int, kind: str | None = None, depth: float = 0.0, decision: str = "serviceable") -> dict:
    e = {"blade": f"ipc_r1/{k:02d}", "kind": kind, "depth_mm": None, "length_mm": None, "span_position": None, "uncertainty_mm": None}
    if kind:
        e.update(depth_mm=depth, length_mm=3.0, span_position=0.6, uncertainty_mm=0.02)
    return {**e, "decision": decision, "repair": None}


def test_the_report_draws_the_stage_coloured_by_decision(tmp_path: Path) -> None:
    blades = [_blade(k) for k in range(36)]
    blades[0] = _blade(0, "notch", 0.8, "blend")
    blades[9] = _blade(9, "notch", 1.8, "reject")  # at 3 o'clock on the disk
    folder = RunFolder.create(tmp_path, "survey")
    j = Journal(folder.journal)
    j.write("mission", file="m.yaml", connect="tcp/127.0.0.1:1", embedded=True, robot="r.yaml", world="w.yaml", as_built=None, record=None)
    j.write("start", mission="survey", robot_id="r1", clock="lockstep", tick_hz=25.0)
    fields = {"n_blades": 36, "defects": 2, "serviceable": 34, "blend": 1, "reject": 1, "stage": "ipc_r1", "blades": blades}
    res = RunResults([ResultLine("survey", "survey", "36 blades, 2 defects", "mission/classify", "classify", fields)])
    j.write("outcome", outcome="succeeded", reason="", results={})
    j.write("results", **res.as_json())
    j.close()
    md = write_report(folder.path).read_text()
    assert "## Survey" in md and "figures/survey.png" in md
    assert "| ipc_r1/09 | notch | 1.800 ± 0.020 | 3.00 | 60% | reject |" in md
    assert "34 of 36 blades showed no defect" in md
    img = np.asarray(Image.open(folder.path / "figures" / "survey.png").convert("RGB")).astype(int)
    red = (img[..., 0] > 180) & (img[..., 1] < 80) & (img[..., 2] < 80)  # tab:red
    orange = (img[..., 0] > 230) & (img[..., 1] > 100) & (img[..., 1] < 160) & (img[..., 2] < 60)  # tab:orange
    h, w = red.shape
    ys, xs = np.nonzero(red)
    assert red.sum() > 50 and np.median(xs) > 0.6 * w and abs(np.median(ys) - h / 2) < 0.15 * h  # blade 09: right of centre
    ys, xs = np.nonzero(orange)
    assert orange.sum() > 50 and np.median(ys) < 0.45 * h  # blade 00: at the top
