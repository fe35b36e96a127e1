"""``onwing characterise`` against the simulator: a short run, and the runs that cannot finish.

The maths (fit, ISO 9283) have known-answer tests in test_characterisation_maths.py; here the
command runs for real (embedded simulator, reduced repetitions) and against packs that fail.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from tests.support.packproc import REPO, start_pack, start_router, warm_models
from tests.support.ports import free_port

SHORT_PATH = """\
segments:
  - line: {length_mm: 20}
  - arc: {angle_deg: 15, length_mm: 60, toward: [0, 0, 1]}
"""


def _characterise(*args: str, timeout_s: float = 420.0) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "executive.cli", "characterise", *args],
        capture_output=True,
        text=True,
        timeout=timeout_s,
        cwd=str(REPO),
        stdin=subprocess.DEVNULL,
    )


@pytest.fixture(scope="module", autouse=True)
def _warm() -> None:
    warm_models()


def test_short_run_against_the_embedded_simulator(tmp_path: Path) -> None:
    path = tmp_path / "short.yaml"
    path.write_text(SHORT_PATH)
    out = tmp_path / "report"
    r = _characterise(
        "--tests", "navigation,pose", "--path", str(path), "--repetitions", "2", "--report", str(out), "--as-built", "nominal"
    )
    assert r.returncode == 0, r.stdout + r.stderr
    report = (out / "report.md").read_text()
    assert "## Navigation" in report and "## Pose accuracy and repeatability (ISO 9283)" in report
    assert "INCOMPLETE" not in report
    data = json.loads((out / "data.json").read_text())
    nav = data["navigation"][0]
    assert nav["error"] == ""
    assert len(nav["insertion_mm"]) >= 3 and max(nav["insertion_mm"]) == pytest.approx(80.0, abs=2.5)
    # the body follows an 80 mm path within a few mm (paper: +-10 mm)
    assert 0.0 <= nav["stats"]["max_mm"] < 10.0
    pose = data["pose"]
    assert set(pose["poses"]) == {"tip_stage", "whole_arm"}
    for stage in ("tip_stage", "whole_arm"):
        assert len(pose["poses"][stage]) == 5
        assert all(len(x) == 2 for x in pose["attained_mm"][stage])  # 2 approaches per pose
        for s in pose["poses"][stage]:
            assert 0.0 <= s["ap_mm"] < 1.0 and 0.0 <= s["rp_mm"] < 0.5
    assert (out / "navigation_0.png").stat().st_size > 1000
    assert (out / "characterise.rrd").stat().st_size > 0


def test_a_tracker_that_does_not_publish_ends_the_run_with_the_reason_and_keeps_the_report(tmp_path: Path) -> None:
    port = free_port()
    out = tmp_path / "report"
    with start_router(port), start_pack(port, "r9", extra_args=["--feed-mm", "1270"]):  # no --tracker
        r = _characterise(
            "--connect",
            f"tcp/127.0.0.1:{port}",
            "--id",
            "r9",
            "--tests",
            "pose",
            "--repetitions",
            "2",
            "--report",
            str(out),
            "--tracker-timeout",
            "1",
        )
    assert r.returncode == 1, r.stdout + r.stderr
    report = (out / "report.md").read_text()
    assert "tracker stopped publishing" in report
    assert "FAIL" in r.stdout


def test_no_pack_answering_ends_the_run_with_the_reason(tmp_path: Path) -> None:
    port = free_port()
    out = tmp_path / "report"
    with start_router(port):
        r = _characterise("--connect", f"tcp/127.0.0.1:{port}", "--tests", "pose", "--report", str(out), "--pack-timeout", "2")
    assert r.returncode == 1
    report = (out / "report.md").read_text()
    assert "INCOMPLETE" in report and "no pack 'r1' answered" in report


def test_bad_arguments_exit_2(tmp_path: Path) -> None:
    r = _characterise("--tests", "payload,warp", "--report", str(tmp_path / "x"))
    assert r.returncode == 2 and "unknown test(s) warp" in r.stderr
    bad = tmp_path / "limits.yaml"
    bad.write_text("payload: {max_slope_mm_per_g: -1, min_r2: 0.9, paper_tolerance_pct: 5}\n")
    r = _characterise("--limits", str(bad), "--report", str(tmp_path / "y"))
    assert r.returncode == 2 and "limits.yaml:1" in r.stderr and "max_slope_mm_per_g" in r.stderr


def test_positioning_and_arc_on_the_nominal_arm_meet_the_papers_figures(tmp_path: Path) -> None:
    """On the nominal arm (the simulator is the robot file) the model's TCP is the tracked one to
    the tracker's noise: positioning well under 1 mm, the arc's profile well under 0.2 mm."""
    out = tmp_path / "report"
    r = _characterise("--tests", "positioning,arc", "--report", str(out), "--as-built", "nominal", "--pack-timeout", "120", timeout_s=900.0)
    assert r.returncode == 0, r.stdout + r.stderr
    report = (out / "report.md").read_text()
    assert "## End positioning accuracy (paper VI.C)" in report and "## Machining a circular arc (paper VI.C)" in report
    data = json.loads((out / "data.json").read_text())
    pos, arc = data["positioning"], data["arc"]
    assert pos["error"] == "" and arc["error"] == ""
    assert len(pos["errors_mm"]) == 20 and max(pos["errors_mm"]) < 0.1
    assert len(arc["attained_mm"]) == 19 and max(arc["profile_errors_mm"]) < 0.1
    assert arc["fitted_radius_mm"] == pytest.approx(5.0, abs=0.05)
