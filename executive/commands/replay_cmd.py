"""``onwing replay RUN``: open a run's recording in the Rerun viewer, laid out, at a moment worth seeing.

``RUN`` is a run's folder (``runs/<mission>-<time>/``), a file in it, or a recording of the old
flat layout (``runs/<mission>-<time>.rrd``). The recording holds its default blueprint (3-D
engine and arm beside the tree's graph, cameras, drift, clearance and tension plots over the
whole run, the log), so the viewer opens laid out without any clicking.

- ``--summary`` prints what the run holds from its ``index.json`` (written when the run ends)
  or its journal, in well under a second, without reading the recording (a flat ``.rrd`` with
  no journal beside it is read whole);
- the viewer opens at the inspection (the first camera capture), or at ``--at TIME|EVENT``:
  seconds of mission time, ``start``, ``end``, ``inspection``, ``deepest`` (the largest
  insertion) or a node of the tree (the moment it finished);
- ``--screenshot-to PNG`` renders the viewer headless (no display needed, a Vulkan driver is:
  ``mesa-vulkan-drivers`` gives a software one) and saves the PNG once the whole recording is
  loaded and the time cursor is at that moment.

The viewer is driven through rerun-sdk's viewer control (``rerun.experimental.ViewerClient``):
it is started on a free loopback port, told to open the file, asked until nothing is left
loading, then moved to the moment (and shot).
"""

from __future__ import annotations

import argparse
import difflib
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import IO, Any

#: how long the viewer has to start listening, to load the recording, to exit when told
_START_S = 30.0
_LOAD_S = 180.0
_QUIT_S = 5.0
#: the screenshot waits at most this long for the viewer's picture to stop changing, asking this often, s
_SETTLE_S = 90.0
_SETTLE_EVERY_S = 0.5


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``onwing replay``."""
    parser.add_argument("file", type=Path, help="the run's folder (runs/<mission>-<time>/), a file in it, or an old flat .rrd")
    parser.add_argument("--summary", action="store_true", help="print what the run holds and exit (no viewer; from the run's index)")
    parser.add_argument("--screenshot-to", type=Path, metavar="PNG", help="render the viewer headless to this PNG once loaded, and quit")
    parser.add_argument("--window-size", default="1600x1000", metavar="WxH", help="viewer window size (default 1600x1000)")
    parser.add_argument(
        "--at",
        default=None,
        metavar="TIME|EVENT",
        help="open at this mission time (s) or event: start, end, inspection, deepest or a node's name (default: the inspection)",
    )


def _viewer_command() -> list[str]:
    exe = shutil.which("rerun")
    return [exe] if exe else [sys.executable, "-m", "rerun"]


def has_display() -> bool:
    """True when a window can be opened (X11 or Wayland on Linux; always elsewhere)."""
    if not sys.platform.startswith("linux"):
        return True
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def summary_text(contents: object) -> str:
    """A few lines on what a recording holds, read from the recording itself (ticks, sim time, cameras, tree, errors)."""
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


def index_summary(rrd: Path, index: dict[str, Any], complete: bool) -> str:
    """What a run holds, from its index (:func:`executive.journal.run_index`); ``complete``: the run's index.json
    (False: worked out from the journal of a run that may still be going or was killed)."""
    t0, t1 = index.get("sim_time_s") or [None, None]
    size = f", {rrd.stat().st_size / 1e6:.1f} MB" if rrd.is_file() else ", no recording"
    lines = [f"{rrd}: {index.get('ticks', 0)} ticks{size}" + ("" if complete else " (no index: from the journal)")]
    outcome = index.get("outcome")
    state = (
        f"{str(outcome).upper()}" + (f": {index['reason']}" if index.get("reason") else "")
        if outcome
        else "no outcome (running or cut short)"
    )
    lines.append(f"  mission {index.get('mission') or '?'} on {index.get('robot_id') or '?'}: {state}")
    if t0 is not None and t1 is not None:
        lines.append(f"  sim_time {t0:.3f} .. {t1:.3f} s")
    for cam, n in sorted((index.get("cameras") or {}).items()):
        lines.append(f"  camera {cam}: {n} images")
    if index.get("tree_changes"):
        lines.append(f"  tree: {index['tree_changes']} status changes, last: {index.get('last_tree_change')}")
    errors = index.get("errors") or []
    lines.append(f"  log: {index.get('events', 0)} events, {len(errors)} errors" + (f"; last error: {errors[-1]}" if errors else ""))
    moments = {k: v for k, v in (index.get("moments") or {}).items() if v is not None}
    if moments:
        lines.append("  moments: " + ", ".join(f"{k} {v:.1f} s" for k, v in moments.items()))
    return "\n".join(lines)


class _Run:
    """What ``onwing replay`` was pointed at: the recording, and the run's index when there is one."""

    def __init__(self, rrd: Path, index: dict[str, Any] | None, complete: bool) -> None:
        self.rrd, self.index, self.complete = rrd, index, complete


def _locate(path: Path) -> _Run:
    """The recording and index of ``path`` (a run folder, a file in one, or a flat ``.rrd``).

    Raises:
        FileNotFoundError, ValueError: nothing there, or not a recording (the message says what to give).
    """
    from executive.journal import RunFolder, read_index, read_journal, run_index

    if not path.exists():
        raise FileNotFoundError(f"{path} does not exist (give a run's folder, runs/<mission>-<time>/, or its recording)")
    folder = RunFolder.of(path)
    if folder is not None:
        index = read_index(folder)
        if index is not None:
            return _Run(folder.recording, index, True)
        if folder.journal.is_file():
            return _Run(folder.recording, run_index(read_journal(folder.journal)), False)
        return _Run(folder.recording, None, False)
    if path.is_dir():
        raise ValueError(f"{path} is a folder but not a run's (no journal.jsonl or recording.rrd in it)")
    flat_journal = path.with_suffix(".jsonl")  # the old layout: runs/<mission>-<time>.rrd beside .jsonl
    if flat_journal.is_file():
        return _Run(path, run_index(read_journal(flat_journal)), False)
    return _Run(path, None, False)


def _is_recording(path: Path) -> bool:
    try:
        with path.open("rb") as f:
            return f.read(3) == b"RRF"
    except OSError:
        return False


def moment_s(index: dict[str, Any] | None, at: str | None) -> tuple[float | None, str]:
    """(mission time to open at, s, and what it is) for ``--at`` (None: the default moment).

    Raises:
        ValueError: ``at`` is neither a time nor an event of this run (the message lists the events).
    """
    moments = {k: v for k, v in ((index or {}).get("moments") or {}).items() if v is not None}
    nodes = (index or {}).get("nodes") or []
    if at is None:
        for name in ("inspection", "deepest", "end"):
            if name in moments:
                return float(moments[name]), name
        return None, "the viewer's default (the end)"
    text = at.strip()
    try:
        return float(text.removesuffix("s")), f"{float(text.removesuffix('s')):g} s"
    except ValueError:
        pass
    if text in moments:
        return float(moments[text]), text
    for n in nodes:
        path = str(n.get("path", ""))
        if text in (path, path.rsplit("/", 1)[-1]):
            t = n.get("end_s") if n.get("end_s") is not None else n.get("start_s")
            if t is not None:
                return float(t), f"{path} {'finished' if n.get('end_s') is not None else 'started'}"
    names = list(moments) + sorted({str(n.get("path", "")).rsplit("/", 1)[-1] for n in nodes if n.get("start_s") is not None})
    near = difflib.get_close_matches(text, names, n=1)
    hint = f"; did you mean {near[0]!r}?" if near else ""
    raise ValueError(f"--at {at!r} is not a mission time in seconds nor an event of this run ({', '.join(names) or 'none known'}){hint}")


def main(args: argparse.Namespace) -> int:
    """Summarise the run, or open its recording in the viewer (or render it to a PNG); returns the exit code."""
    path: Path = args.file
    try:
        run = _locate(path)
    except (FileNotFoundError, ValueError) as exc:
        print(f"onwing replay: {exc}", file=sys.stderr)
        return 2
    if run.index is not None:
        print(index_summary(run.rrd, run.index, run.complete))
    elif args.summary:  # an old recording with nothing beside it: read it whole
        from executive.recording import RecordingError, read_recording

        try:
            print(summary_text(read_recording(run.rrd)))
        except RecordingError as exc:
            print(f"onwing replay: {exc}", file=sys.stderr)
            return 2
    if args.summary:
        return 0
    if not run.rrd.is_file() or not _is_recording(run.rrd):
        what = "does not exist" if not run.rrd.is_file() else "is not a Rerun recording"
        print(f"onwing replay: the recording {run.rrd} {what} (was the run made with --no-record?)", file=sys.stderr)
        return 2
    shot: Path | None = args.screenshot_to
    if shot is None and not has_display():
        print(
            "onwing replay: no display to open the viewer on (DISPLAY and WAYLAND_DISPLAY are unset); "
            f"use `onwing replay {path} --summary`, render it with `onwing replay {path} --screenshot-to shot.png` "
            f"(headless; or under xvfb-run), or copy the run's folder to a machine with a display and run `onwing replay` there",
            file=sys.stderr,
        )
        return 2
    try:
        at_s, what = moment_s(run.index, args.at)
    except ValueError as exc:
        print(f"onwing replay: {exc}", file=sys.stderr)
        return 2
    return _view(run, at_s, what, shot, args.window_size)


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _view(run: _Run, at_s: float | None, what: str, shot: Path | None, window: str) -> int:
    """Start the viewer, load the recording, move to ``at_s``; wait for its window to close, or shoot and quit."""
    port = _free_port()
    cmd = [*_viewer_command(), "--port", str(port), "--bind", "127.0.0.1", "--hide-welcome-screen", "--window-size", window]
    if shot is not None:
        cmd.append("--headless")
    t0 = time.monotonic()
    with tempfile.TemporaryFile(mode="w+b") as err:
        try:
            # its own process group: the `rerun` launcher starts the viewer as a child, and both must go
            proc = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=err, start_new_session=True)
        except OSError as exc:
            print(f"onwing replay: cannot start the Rerun viewer ({cmd[0]}): {exc} (install rerun-sdk==0.41.0)", file=sys.stderr)
            return 2
        try:
            if not _wait_listening(proc, port):
                rc = proc.poll()
                why = f"could not start (exit {rc})" if rc is not None else f"did not listen on 127.0.0.1:{port} within {_START_S:g} s"
                hint = " (headless rendering needs a Vulkan driver: apt-get install mesa-vulkan-drivers)" if shot is not None else ""
                print(f"onwing replay: the Rerun viewer {why}{hint}:\n{_tail(err)}", file=sys.stderr)
                return 2
            client = _load(port, run, proc)
            if client is None:
                print(f"onwing replay: the viewer did not finish loading {run.rrd} within {_LOAD_S:g} s:\n{_tail(err)}", file=sys.stderr)
                return 2
            loaded_s = time.monotonic() - t0
            if at_s is not None:
                client.set_time("sim_time", duration=at_s, play_state="paused")
            print(f"viewer: {run.rrd} loaded in {loaded_s:.1f} s, at {what}" + (f" ({at_s:.1f} s)" if at_s is not None else ""))
            if shot is not None:
                return _shoot(client, shot, err)
            print("the Rerun viewer is open; close its window to finish")
            proc.wait()
            return 0
        finally:
            _stop(proc)


def _wait_listening(proc: subprocess.Popen[bytes], port: int) -> bool:
    end = time.monotonic() + _START_S
    while time.monotonic() < end:
        if proc.poll() is not None:
            return False
        try:
            socket.create_connection(("127.0.0.1", port), timeout=0.2).close()
            return True
        except OSError:
            time.sleep(0.1)
    return False


def _load(port: int, run: _Run, proc: subprocess.Popen[bytes]) -> Any:
    """Open the recording and wait until the viewer has all of it; the client, or None past the time allowed."""
    from rerun.experimental import ViewerClient

    client = ViewerClient.connect(f"rerun+http://127.0.0.1:{port}/proxy")
    client.open(str(run.rrd.resolve()))
    t_end = (run.index or {}).get("sim_time_s", [None, None])[1]
    end = time.monotonic() + _LOAD_S
    while time.monotonic() < end and proc.poll() is None:
        st = client.get_state()
        ends = [int(t.end) for r in st.recordings for t in r.timelines if t.name == "sim_time" and t.end is not None]
        # everything arrived: nothing loading, and the mission time reaches the end the index gives
        if not st.loading and ends and (t_end is None or max(ends) >= int(float(t_end) * 1e9) - 1):
            return client
        time.sleep(0.2)
    return None


def _settled(client: Any) -> tuple[bytes | None, float]:
    """The viewer's picture once it stops changing (two shots alike), and how long that took, s.

    The viewer has the recording's index when ``get_state`` says nothing is loading; it fetches
    the chunks a view shows as it draws it (the views show "Loading…" and a busy mark until
    then), so the picture is taken when it no longer changes: every view drawn from its data.
    """
    t0 = time.monotonic()
    last: bytes | None = None
    while time.monotonic() - t0 < _SETTLE_S:
        png = client.take_screenshot()
        if png == last:
            return png, time.monotonic() - t0
        last = png
        time.sleep(_SETTLE_EVERY_S)
    return None, time.monotonic() - t0


def _shoot(client: Any, shot: Path, err: IO[bytes]) -> int:
    shot.parent.mkdir(parents=True, exist_ok=True)
    try:
        png, took = _settled(client)
    except RuntimeError as exc:
        print(f"onwing replay: the viewer could not render a screenshot: {exc}\n{_tail(err)}", file=sys.stderr)
        return 2
    if png is None:
        print(
            f"onwing replay: the viewer's picture was still changing after {_SETTLE_S:g} s (still loading?):\n{_tail(err)}", file=sys.stderr
        )
        return 2
    shot.write_bytes(png)
    print(f"screenshot saved to {shot} (drawn {took:.1f} s after the load)")
    return 0


def _stop(proc: subprocess.Popen[bytes]) -> None:
    """End the viewer and its launcher (the process group this command started)."""
    if proc.poll() is not None:
        return
    try:
        os.killpg(proc.pid, signal.SIGTERM)
        proc.wait(timeout=_QUIT_S)
    except (ProcessLookupError, PermissionError):
        pass
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(timeout=_QUIT_S)


def _tail(f: IO[bytes], n: int = 12) -> str:
    f.seek(0)
    text = f.read().decode(errors="replace")
    lines = [ln for ln in text.splitlines() if ln.strip()]
    return "\n".join("  " + ln for ln in lines[-n:]) or "  (no output)"
