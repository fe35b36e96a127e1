"""``onwing replay``: the summary from the run's index, the moment it opens at, clear errors, a real render."""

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
from executive.journal import Journal, RunFolder, read_journal, run_index, write_index
from skills.models.arm import Arm
from tests.support.recordings import run_fake_mission


@pytest.fixture(scope="module")
def recording(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("runs") / "fake-20260101T000000.rrd"
    run_fake_mission(Arm.default(), path, 30, captures=2)
    return path


@pytest.fixture(scope="module")
def run_folder(tmp_path_factory: pytest.TempPathFactory) -> RunFolder:
    """A run's folder as ``onwing run`` leaves it: the recording, a journal that says when it captured, the index."""
    folder = RunFolder.create(tmp_path_factory.mktemp("runs"), "fake")
    run_fake_mission(Arm.default(), folder.recording, 30, captures=2)
    j = Journal(folder.journal)
    j.write("start", mission="fake", robot_id="r1", clock="lockstep", tick_hz=50.0)
    for tick, nodes in (
        (1, {"mission": "RUNNING", "mission/uncoil": "RUNNING"}),
        (15, {"mission/uncoil": "SUCCESS", "mission/inspect": "RUNNING"}),
    ):
        j.tick, j.sim_time_s = tick, 0.02 * (tick - 1)
        j.write("tree", changes=nodes)
    for tick in (16, 17):  # the two captures of run_fake_mission, at ticks 15 and 16 (sim time 0.30, 0.32 s)
        j.tick, j.sim_time_s = tick, 0.02 * (tick - 1)
        j.write("image", camera="left", width=64, height=48, frame_time_s=j.sim_time_s)
        j.write("image", camera="right", width=64, height=48, frame_time_s=j.sim_time_s)
    j.tick, j.sim_time_s = 30, 0.58
    j.write("tree", changes={"mission/inspect": "SUCCESS", "mission": "SUCCESS"})
    j.write("outcome", outcome="succeeded", reason="", results={})
    j.close()
    write_index(folder, run_index(read_journal(folder.journal)))
    return folder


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


def test_the_summary_comes_from_the_index_without_reading_the_recording(
    run_folder: RunFolder, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    import time

    import executive.recording as recording

    def no(*_a: object, **_k: object) -> None:
        raise AssertionError("the summary read the recording")

    monkeypatch.setattr(recording, "read_recording", no)
    t0 = time.monotonic()
    assert replay.main(_args(run_folder.path, summary=True)) == 0
    took = time.monotonic() - t0
    out = capsys.readouterr().out
    assert took < 0.5, f"{took:.2f} s"
    assert "30 ticks" in out and "mission fake on r1: SUCCEEDED" in out and "sim_time 0.000 .. 0.580 s" in out
    assert "camera left: 2 images" in out and "last: mission: RUNNING -> SUCCESS" in out and "inspection 0.3 s" in out
    # the same from a file in the folder, and from the journal alone when the run left no index (killed)
    assert replay.main(_args(run_folder.recording, summary=True)) == 0
    assert "mission fake on r1: SUCCEEDED" in capsys.readouterr().out
    saved = run_folder.index.read_bytes()
    run_folder.index.unlink()
    try:
        assert replay.main(_args(run_folder.path, summary=True)) == 0
        assert "(no index: from the journal)" in capsys.readouterr().out
    finally:
        run_folder.index.write_bytes(saved)


def test_the_replay_opens_at_the_inspection_or_where_asked(run_folder: RunFolder) -> None:
    from executive.journal import read_index

    idx = read_index(run_folder)
    assert replay.moment_s(idx, None) == (pytest.approx(0.3), "inspection")
    assert replay.moment_s(idx, "0.5") == (0.5, "0.5 s") and replay.moment_s(idx, "0.5s")[0] == 0.5
    assert replay.moment_s(idx, "end") == (pytest.approx(0.58), "end")
    t, what = replay.moment_s(idx, "uncoil")
    assert t == pytest.approx(0.28) and what == "mission/uncoil finished"
    with pytest.raises(ValueError, match="did you mean 'uncoil'"):
        replay.moment_s(idx, "uncoill")
    assert replay.moment_s(None, None)[0] is None, "an old recording alone: the viewer's own default"


def test_no_display_is_said_before_anything_is_loaded(
    run_folder: RunFolder, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    import executive.recording as recording

    monkeypatch.setattr(recording, "read_recording", lambda *_a: (_ for _ in ()).throw(AssertionError("loaded")))
    monkeypatch.setattr(replay, "_viewer_command", lambda: ["false"])
    monkeypatch.setattr(sys, "platform", "linux")
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    assert replay.main(_args(run_folder.path)) == 2
    err = capsys.readouterr().err
    assert "no display" in err and "--screenshot-to" in err
    assert replay.main(_args(run_folder.path, at="nowhere", screenshot_to=Path("x.png"))) == 2
    assert "is not a mission time" in capsys.readouterr().err, "a bad --at is refused before a viewer starts"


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


@pytest.mark.timeout(400)
def test_the_viewer_renders_the_recording_to_a_png(run_folder: RunFolder, tmp_path: Path) -> None:
    if not glob.glob("/usr/share/vulkan/icd.d/*.json"):
        pytest.skip("no Vulkan driver (apt-get install mesa-vulkan-drivers)")
    if shutil.which("rerun") is None:
        pytest.skip("the rerun viewer is not on PATH")
    import cv2

    subprocess.run([shutil.which("rerun") or "rerun", "analytics", "disable"], capture_output=True, timeout=30, check=False)
    png = tmp_path / "shot.png"
    # headless: no display needed; the shot is taken once the viewer has loaded the whole recording
    cmd = [sys.executable, "-m", "executive.cli", "replay", str(run_folder.path), "--screenshot-to", str(png), "--window-size", "1400x900"]
    env = {k: v for k, v in __import__("os").environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=300, check=False, env=env)
    if proc.returncode != 0 and ("adapter" in proc.stderr.lower() or "vulkan" in proc.stderr.lower()):
        pytest.skip(f"the viewer cannot start on this display stack: {proc.stderr[-400:]}")
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "loaded in" in proc.stdout and "at inspection (0.3 s)" in proc.stdout, proc.stdout
    img = cv2.imread(str(png))
    assert img is not None and img.shape[1] >= 1400 and img.shape[0] >= 900
    h, w = img.shape[:2]
    view3d = img[: int(h * 0.7), : int(w * 0.36)].astype(int)  # the 3-D view: top left of the default blueprint
    b, g, r = view3d[..., 0], view3d[..., 1], view3d[..., 2]
    orange = (r > 120) & (r > g + 30) & (g > b + 20)  # the arm's tube
    assert orange.sum() > 500, f"the arm is not drawn in the 3-D view ({orange.sum()} orange pixels)"
    cams = img[int(h * 0.75) : int(h * 0.95), : int(w * 0.58)]
    assert float(np.std(cams)) > 10.0, "the camera views are empty"
