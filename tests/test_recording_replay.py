"""``onwing replay``: summary, clear errors, and a real render of a recording under Xvfb."""

from __future__ import annotations

import argparse
import glob
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from executive.commands import replay_cmd as replay
from skills.models.arm import Arm
from tests.support.recording_run import run_fake_mission


@pytest.fixture(scope="module")
def recording(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("runs") / "fake-20260101T000000.rrd"
    run_fake_mission(Arm.default(), path, 30, captures=2)
    return path


def _args(file: Path, **kw: object) -> argparse.Namespace:
    p = argparse.ArgumentParser()
    replay.add_arguments(p)
    ns = p.parse_args([str(file)])
    for k, v in kw.items():
        setattr(ns, k, v)
    return ns


def test_summary_says_what_the_recording_holds(recording: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert replay.main(_args(recording, summary=True)) == 0
    out = capsys.readouterr().out
    assert "30 ticks" in out
    assert "camera left: 2 images" in out and "camera right: 2 images" in out
    assert "last: mission" in out and "SUCCESS" in out
    assert "0.000 .. 0.580 s" in out


def test_missing_file_and_no_display_are_clear_errors(
    recording: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    assert replay.main(_args(tmp_path / "nope.rrd")) == 2
    assert "does not exist" in capsys.readouterr().err
    monkeypatch.setattr(sys, "platform", "linux")
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    assert replay.main(_args(recording)) == 2
    err = capsys.readouterr().err
    assert "no display" in err and "--summary" in err and "xvfb-run" in err


def test_a_viewer_that_cannot_start_is_reported(
    recording: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("DISPLAY", ":99999")  # no such X server
    monkeypatch.setattr(
        replay, "_viewer_command", lambda: [sys.executable, "-c", "import sys; sys.stderr.write('cannot open display'); sys.exit(3)"]
    )
    assert replay.main(_args(recording)) == 2
    err = capsys.readouterr().err
    assert "could not start (exit 3)" in err and "cannot open display" in err


def _display_stack() -> str | None:
    """Why the Xvfb + viewer stack is missing (None when it is there)."""
    if shutil.which("xvfb-run") is None or shutil.which("Xvfb") is None:
        return "Xvfb is not installed (apt-get install xvfb)"
    if not glob.glob("/usr/share/vulkan/icd.d/*.json"):
        return "no Vulkan driver (apt-get install mesa-vulkan-drivers)"
    if shutil.which("rerun") is None:
        return "the rerun viewer is not on PATH"
    return None


@pytest.mark.timeout(400)
def test_the_viewer_renders_the_recording_to_a_png(recording: Path, tmp_path: Path) -> None:
    why = _display_stack()
    if why:
        pytest.skip(why)
    import cv2

    subprocess.run([shutil.which("rerun") or "rerun", "analytics", "disable"], capture_output=True, timeout=30, check=False)
    png = tmp_path / "shot.png"
    cmd = [
        "xvfb-run",
        "-a",
        "-s",
        "-screen 0 1400x900x24",
        sys.executable,
        "-m",
        "executive.cli",
        "replay",
        str(recording),
        "--screenshot-to",
        str(png),
        "--window-size",
        "1400x900",
    ]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=300, check=False)
    if proc.returncode != 0 and ("adapter" in proc.stderr.lower() or "vulkan" in proc.stderr.lower()):
        pytest.skip(f"the viewer cannot start on this display stack: {proc.stderr[-400:]}")
    assert proc.returncode == 0, proc.stderr[-2000:]
    img = cv2.imread(str(png))
    assert img is not None and img.shape[1] >= 1400 and img.shape[0] >= 900
    h, w = img.shape[:2]
    view3d = img[: int(h * 0.7), : int(w * 0.58)].astype(int)  # the 3-D view: top left of the default blueprint
    b, g, r = view3d[..., 0], view3d[..., 1], view3d[..., 2]
    orange = (r > 120) & (r > g + 30) & (g > b + 20)  # the arm's tube
    assert orange.sum() > 500, f"the arm is not drawn in the 3-D view ({orange.sum()} orange pixels)"
    cams = img[int(h * 0.75) : int(h * 0.95), : int(w * 0.58)]
    assert float(np.std(cams)) > 10.0, "the camera views are empty"
