"""``onwing calibrate`` as an operator runs it: fitting an earlier run's measurements, and bad input.

The moves themselves need a pack (minutes on the simulator); here the command fits measurements
written in its own format (made by the controller's model with known spool zeros, the truth
beside them as the simulator writes it) and must write a calibrated robot file that loads, with
its header, and a report whose ``true`` column is the truth file's.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np

from executive.characterisation import calibration as CAL
from executive.characterisation import identification as I
from skills.models import insertion
from skills.models.arm import Arm
from tests.support.packproc import REPO


def _calibrate(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "executive.cli", "calibrate", *args],
        capture_output=True,
        text=True,
        timeout=900,
        cwd=str(REPO),
        stdin=subprocess.DEVNULL,
    )


def test_calibrate_fits_earlier_measurements_and_writes_the_file_and_report(arm: Arm, tmp_path: Path) -> None:
    rng = np.random.default_rng(11)
    full = float(arm.total_length_mm)
    poses = [q for st in CAL.calibration_plan(arm, quick=True, seed=1)[0].stages for q in st.poses][::3]
    ms = [I.Measurement(insertion.spools_for(arm, q, full), full, 0.0, False, np.zeros(3), q, full, "sweep") for q in poses]
    truth = I.nominal_values(arm)
    truth["spool_zero_mm"] = rng.normal(0.0, 0.1, arm.n_dof)
    y = I.MeasurementModel(arm, ms).tcp(truth)
    data = CAL.CalibrationData(
        measurements=[I.Measurement(**{**m.__dict__, "tcp_mm": t}) for m, t in zip(ms, y, strict=True)], hysteresis_mm=[[0.0] * 3] * len(ms)
    )
    run = tmp_path / "run"
    run.mkdir()
    CAL.save_measurements(run / "measurements.json", data, {"pack": "test"})
    (run / "as_built.yaml").write_text(
        "format: 1\nmodel_equivalent:\n  spool_zero_mm: " + json.dumps([float(v) for v in truth["spool_zero_mm"]]) + "\n"
    )
    out, report = tmp_path / "cal.yaml", tmp_path / "report"
    r = _calibrate(
        "--measurements",
        str(run / "measurements.json"),
        "--groups",
        "spool_zero_mm",
        "--no-check",
        "--out",
        str(out),
        "--report",
        str(report),
    )
    assert r.returncode == 0, r.stdout + r.stderr
    cal = Arm.load(out)
    assert cal.is_calibrated and out.read_text().startswith("# calibrated: identified ")
    assert cal.as_designed() == arm
    doc = json.loads((report / "report.json").read_text())
    zero = [p for p in doc["parameters"] if p["group"] == "spool_zero_mm"]
    assert len(zero) == arm.n_dof and all(p["true"] is not None for p in zero)
    err_before = np.sqrt(np.mean([(p["nominal"] - p["true"]) ** 2 for p in zero]))
    err_after = np.sqrt(np.mean([(p["identified"] - p["true"]) ** 2 for p in zero]))
    assert err_after < 0.3 * err_before, (err_before, err_after)
    np.testing.assert_allclose(cal.calibration.spool_zeros(arm.n_dof), [p["identified"] for p in zero], atol=1e-9)
    assert doc["average_reduction"] >= 0.7 and "residual_mm" in doc
    assert (report / "report.md").is_file() and (report / "report.png").stat().st_size > 1000


def test_bad_arguments_exit_2_with_the_reason(tmp_path: Path) -> None:
    r = _calibrate("--groups", "spool_zero_mm,warp", "--out", str(tmp_path / "x.yaml"), "--report", str(tmp_path / "r"))
    assert r.returncode == 2 and "unknown parameter group(s) warp" in r.stderr and "Traceback" not in r.stderr
    r = _calibrate("--quick", "--groups", "coil_radius_mm", "--out", str(tmp_path / "x.yaml"), "--report", str(tmp_path / "r"))
    assert r.returncode == 2 and "leave --quick out" in r.stderr
    r = _calibrate("--measurements", str(tmp_path / "none.json"), "--out", str(tmp_path / "x.yaml"), "--report", str(tmp_path / "r"))
    assert r.returncode == 2 and "not a measurements file" in r.stderr
