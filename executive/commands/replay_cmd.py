"""``onwing replay FILE.rrd``: open a run's recording in the Rerun viewer, with its default layout.

The recording holds its default blueprint (3-D engine and arm, cameras, drift, clearance and
tension plots, the tree and the log), so the viewer opens laid out without any clicking.
``--summary`` prints what the file holds without a viewer; ``--screenshot-to`` renders the
viewer to a PNG and quits (headless machines: run it under ``xvfb-run``).
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import IO

#: how long the viewer has to show it started before we stop watching for an early failure
_START_WATCH_S = 5.0
_SCREENSHOT_TIMEOUT_S = 180.0


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``onwing replay``."""
    parser.add_argument("file", type=Path, help="the recording, e.g. runs/inspect_blade-20260101T120000.rrd")
    parser.add_argument("--summary", action="store_true", help="print what the recording holds and exit (no viewer)")
    parser.add_argument("--screenshot-to", type=Path, metavar="PNG", help="render the viewer to this PNG and quit")
    parser.add_argument("--window-size", default="1400x900", metavar="WxH", help="viewer window size (default 1400x900)")


def _viewer_command() -> list[str]:
    exe = shutil.which("rerun")
    return [exe] if exe else [sys.executable, "-m", "rerun"]


def has_display() -> bool:
    """True when a window can be opened (X11 or Wayland on Linux; always elsewhere)."""
    if not sys.platform.startswith("linux"):
        return True
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def summary_text(contents: object) -> str:
    """A few lines on what a recording holds (ticks, sim time, cameras, the tree's last state, errors)."""
    from executive.recording import RecordingContents

    assert isinstance(contents, RecordingContents)
    ticks = contents.ticks()
    sims = [t for t, _v in contents.rows("exec/sim_time_s", "Scalars:scalars", sort_by="sim_time")]
    lines = [
        f"{contents.path}: {len(ticks)} ticks, {len(contents.entities)} entities"
        + ("" if contents.has_footer else " (no footer: the run was cut short)")
    ]
    if sims:
        lines.append(f"  sim_time {sims[0] / 1e9:.3f} .. {sims[-1] / 1e9:.3f} s")
    cams = sorted(e.split("/")[3] for e in contents.entities if e.startswith("/world/cameras/") and e.endswith("/image"))
    for cam in cams:
        lines.append(f"  camera {cam}: {len(contents.rows(f'world/cameras/{cam}/image', 'Image:buffer'))} images")
    changes = [x for _t, row in contents.rows("tree/changes", "TextLog:text") for x in row]
    if changes:
        lines.append(f"  tree: {len(changes)} status changes, last: {changes[-1]}")
    texts = [x for _t, row in contents.rows("log", "TextLog:text", sort_by="wall_time") for x in row]
    levels = [x for _t, row in contents.rows("log", "TextLog:level", sort_by="wall_time") for x in row]
    errors = [t for t, lv in zip(texts, levels) if lv in ("ERROR", "CRITICAL")]
    lines.append(f"  log: {len(texts)} lines, {len(errors)} errors" + (f"; last error: {errors[-1]}" if errors else ""))
    return "\n".join(lines)


def main(args: argparse.Namespace) -> int:
    """Open the recording in the viewer (or summarise / screenshot it); returns the exit code."""
    from executive.recording import RecordingError, read_recording

    path: Path = args.file
    try:
        contents = read_recording(path)
    except RecordingError as exc:
        print(f"onwing replay: {exc}", file=sys.stderr)
        return 2
    print(summary_text(contents))
    if args.summary:
        return 0
    if not has_display():
        print(
            "onwing replay: no display to open the viewer on (DISPLAY and WAYLAND_DISPLAY are unset); "
            f"use `onwing replay {path} --summary`, render it with `xvfb-run onwing replay {path} --screenshot-to shot.png`, "
            f"or copy the file to a machine with a display and run `rerun {path}`",
            file=sys.stderr,
        )
        return 2
    cmd = [*_viewer_command(), str(path)]
    if args.screenshot_to is not None:
        cmd += ["--screenshot-to", str(args.screenshot_to), "--window-size", args.window_size]
    else:
        cmd += ["--window-size", args.window_size]
    with tempfile.TemporaryFile(mode="w+b") as err:
        try:
            proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=err)
        except OSError as exc:
            print(f"onwing replay: cannot start the Rerun viewer ({cmd[0]}): {exc} (install rerun-sdk==0.41.0)", file=sys.stderr)
            return 2
        try:
            if args.screenshot_to is not None:
                rc = proc.wait(timeout=_SCREENSHOT_TIMEOUT_S)
                ok = rc == 0 and args.screenshot_to.is_file()
                if ok:
                    print(f"screenshot saved to {args.screenshot_to}")
                    return 0
                print(f"onwing replay: the viewer could not render a screenshot (exit {rc}):\n{_tail(err)}", file=sys.stderr)
                return 2
            try:
                rc = proc.wait(timeout=_START_WATCH_S)
            except subprocess.TimeoutExpired:
                print("the Rerun viewer is open; close its window to finish")
                rc = proc.wait()
                return 0
            if rc != 0:
                print(f"onwing replay: the Rerun viewer could not start (exit {rc}):\n{_tail(err)}", file=sys.stderr)
                return 2
            return 0
        except subprocess.TimeoutExpired:
            print(f"onwing replay: the viewer took longer than {_SCREENSHOT_TIMEOUT_S:.0f} s to render", file=sys.stderr)
            return 2
        finally:
            if proc.poll() is None:
                proc.terminate()
                try:
                    proc.wait(timeout=5)
                except subprocess.TimeoutExpired:
                    proc.kill()
                    proc.wait(timeout=5)


def _tail(f: IO[bytes], n: int = 12) -> str:
    f.seek(0)
    text = f.read().decode(errors="replace")
    lines = [ln for ln in text.splitlines() if ln.strip()]
    return "\n".join("  " + ln for ln in lines[-n:]) or "  (no output)"
