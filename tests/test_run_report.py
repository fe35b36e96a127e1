"""The record of a repair: report.md and report.html from a run's journal and recording, and ``onwing report``."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from executive.journal import Journal, RunFolder
from executive.recording import Recorder
from executive.run_report import ReportError, write_report
from executive.run_results import LimitCheck, ResultLine, RunResults
from tests.support import REPO
from tests.support.recordings import notch_frames

WORLD_FILE = REPO / "missions" / "worlds" / "trent_ipc_mockup.yaml"
INSPECT, BLEND, VERIFY, NAV = "mission/inspect", "mission/blend", "mission/verify_blend", "mission/tip_follow"


def _results(depth_mm: float) -> RunResults:
    blend = {"radius_mm": 2.25, "depth_mm": depth_mm, "length_mm": 3.6, "ratio": 4.0, "span_position": 0.6, "cutter_diameter_mm": 1.0}
    return RunResults(
        [
            ResultLine(
                "navigation",
                "navigation",
                "40 steps to 80 mm of insertion",
                NAV,
                "tip_follow",
                {"max_drift_mm": 1.0, "min_clearance_mm": 5.0},
            ),
            ResultLine(
                "defect", "defect", "notch on ipc_r1/00", INSPECT, "inspect", {"blade": "ipc_r1/00", "depth_mm": 0.8, "length_mm": 3.0}
            ),
            ResultLine("blend_result", "blend", f"{depth_mm:.2f} mm deep", BLEND, "blend", blend),
            ResultLine("blend_check", "verified", "0.004 mm from the plan", VERIFY, "verify_blend", {"error_mm": 0.004}),
        ],
        [
            LimitCheck("blend", "blend depth", "depth_mm", "<=", depth_mm, 1.5, "limit_depth_mm", BLEND, depth_mm <= 1.5),
            LimitCheck("navigation", "body drift from the path", "max_drift_mm", "<=", 1.0, 10.0, "drift_limit_mm", NAV, True),
            LimitCheck("navigation", "clearance to the engine", "min_clearance_mm", ">=", 5.0, 0.5, "clearance_mm", NAV, True),
        ],
        {"use_planned": True},
    )


def make_run(tmp: Path, world, arm, depth_mm: float = 0.9, record: bool = True) -> RunFolder:
    """A run's folder as ``onwing run`` leaves it: navigate (drift, clearance), inspect, blend, verify, each capture recorded."""
    folder = RunFolder.create(tmp, "repair")
    frames = notch_frames(world, arm, 15.0)
    j = Journal(folder.journal)
    j.write(
        "mission",
        file="m.yaml",
        connect="tcp/127.0.0.1:1",
        embedded=True,
        robot="r.yaml",
        world=str(WORLD_FILE),
        as_built=None,
        record="default",
    )
    j.write("reach", endpoint="tcp/127.0.0.1:1", robot_id="r1")
    j.write("start", mission="repair", robot_id="r1", clock="lockstep", tick_hz=25.0)
    rec = Recorder(folder.recording, recording_name="repair") if record else None
    if rec is not None:
        rec.log_static(arm)
    plan = [
        (1, {"mission": "RUNNING", NAV: "RUNNING"}),
        (40, {NAV: "SUCCESS", INSPECT: "RUNNING"}),
        (45, {INSPECT: "SUCCESS", BLEND: "RUNNING"}),
    ]
    plan += [(70, {BLEND: "SUCCESS", VERIFY: "RUNNING"}), (75, {VERIFY: "SUCCESS"}), (80, {"mission": "SUCCESS"})]
    changes = dict(plan)
    for tick in range(1, 81):
        t = 0.04 * tick
        j.tick, j.sim_time_s = tick, t
        if rec is not None:
            rec.begin_tick(tick, t)
            if tick < 40:
                rec.log_metrics(drift_mm=0.5 + 0.01 * (tick // 4), clearance_mm=20.0 - 0.2 * tick, insertion_mm=2.0 * tick)
        if tick in changes:
            j.write("tree", changes=changes[tick])
        if tick in (45, 75):  # inspect's and verify_blend's captures, the tick they finish
            for cam, f in frames.items():
                j.write("image", camera=cam, width=f.width, height=f.height, frame_time_s=t)
                if rec is not None:
                    rec.image(cam, f)
            j.write("event", level="info", text=f"capture at tick {tick}")
    j.write("operator", command="pause", operator="alice")
    j.write("outcome", outcome="succeeded", reason="", results={})
    j.write("results", **_results(depth_mm).as_json())
    j.close()
    if rec is not None:
        rec.close()
    return folder


@pytest.fixture(scope="module")
def reported(tmp_path_factory: pytest.TempPathFactory, world, arm) -> RunFolder:
    folder = make_run(tmp_path_factory.mktemp("runs"), world, arm, depth_mm=1.62)
    assert write_report(folder.path) == folder.report
    return folder


def test_the_report_says_what_was_done_and_whether_the_repair_is_within_limits(reported: RunFolder) -> None:
    md = reported.report.read_text()
    assert md.startswith("# Repair record: repair")
    for needle in (
        "| pack | simulated (hw_sim, started by onwing run), arm nominal (the robot file's arm) |",
        "| outcome | **SUCCEEDED** |",
        "| reached at | tcp/127.0.0.1:1, robot r1 |",
        "- **defect**: notch on ipc_r1/00",
        "- **values set by the mission**: `use_planned` = True",
        "| blend depth | `blend.depth_mm` | 1.62 | <= 1.5 (`limit_depth_mm`) | **FAIL** |",
        "| clearance to the engine | `tip_follow.min_clearance_mm` | 5 | >= 0.5 (`clearance_mm`) | pass |",
        "**Limits not met**",
        "| inspect | `mission/inspect` | 1.6 s | 1.8 s | 0.2 s | SUCCESS |",
        "OPER   pause by alice",
        "## Sign-off",
        "signature ______________",
    ):
        assert needle in md, needle
    assert md.index("| tip_follow |") < md.index("| inspect |") < md.index("| blend |") < md.index("| verify_blend |"), "in the order done"


def test_the_images_show_the_measured_and_the_planned_profile(reported: RunFolder) -> None:
    import cv2

    md = reported.report.read_text()
    assert "![before: the inspection](figures/before_left.png)" in md and "![after: the verification](figures/after_left.png)" in md
    import re

    assert re.search(r"the inspection at 1\.8 s, left camera \(measured 0\.(79|80)\d mm deep", md), (
        "measured again from the recorded images"
    )
    img = cv2.imread(str(reported.path / "figures" / "before_left.png"))
    assert img is not None and img.shape[0] == 480 and img.shape[1] > 640 + 300, "the image beside its magnified crop"
    crop = img[:, 646:].astype(int)
    b, g, r = crop[..., 0], crop[..., 1], crop[..., 2]
    red = (r > 180) & (g < 110) & (b < 110)
    yellow = (r > 200) & (g > 160) & (b < 90)
    assert red.sum() > 100 and yellow.sum() > 100, (red.sum(), yellow.sum())
    ys, xs = np.nonzero(red)
    assert np.ptp(ys) > 150, "the measured edge runs along the notch, across the crop"
    nav = cv2.imread(str(reported.path / "figures" / "navigation.png"))
    assert nav is not None and "![navigation](figures/navigation.png)" in md
    html = reported.report_html.read_text()
    assert html.count("data:image/png;base64,") == 3 and "<b>FAIL</b>" in html, "the HTML stands alone"


def test_a_run_without_a_recording_has_a_report_without_figures(tmp_path: Path, world, arm) -> None:
    folder = make_run(tmp_path, world, arm, record=False)
    md = write_report(folder.path).read_text()
    assert "--no-record" in md and "figures/" not in md and "All limits met." in md
    # the pack's arm as built, as the run was told (--as-built of the embedded simulator)
    recs = folder.journal.read_text().splitlines()
    folder.journal.write_text("\n".join(ln.replace('"as_built":null', '"as_built":"7"') for ln in recs) + "\n")
    assert "arm as built, drawn with seed 7 (`--as-built 7`)" in write_report(folder.path).read_text()


def test_onwing_report_writes_it_again_and_refuses_what_is_not_a_run(reported: RunFolder, tmp_path: Path) -> None:
    reported.report.unlink()
    p = subprocess.run(
        [sys.executable, "-m", "executive.cli", "report", str(reported.path)], capture_output=True, text=True, timeout=300, cwd=REPO
    )
    assert p.returncode == 0 and reported.report.is_file() and "report written to" in p.stdout, p.stderr
    p = subprocess.run(
        [sys.executable, "-m", "executive.cli", "report", str(tmp_path)], capture_output=True, text=True, timeout=120, cwd=REPO
    )
    assert p.returncode == 2 and "is not a run's folder" in p.stderr and "Traceback" not in p.stderr
    with pytest.raises(ReportError, match="old flat layout"):
        write_report(tmp_path / "nothing.rrd")
