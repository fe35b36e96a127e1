"""A finished recording rewritten as few large chunks: a third of the size, and it opens at once.

While a run goes, the recorder sends every entity's rows every 0.1 s (so a killed run loses at
most that): tens of thousands of small chunks, each with its own schema and times. When the run
has ended, :func:`compact_recording` has the Rerun CLI merge them (``rerun rrd optimize``, its
default profile) and puts the result in place of the file; the viewer then loads a few hundred
chunks instead. Measured on the demo's default recording (21 Dec 2026): 37,835 chunks, 88.8 MiB
-> 267 chunks, 34.7 MiB. If the CLI is missing or fails, the file is left as it was (it reads
the same).
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from executive.recording.entities import RecordingError

__all__ = ["Compacted", "compact_recording"]

#: the longest a compaction may take, s (wall)
COMPACT_TIMEOUT_S = 300.0


@dataclass(frozen=True)
class Compacted:
    """What :func:`compact_recording` did: the file's size before and after (bytes) and how long it took (s)."""

    bytes_before: int
    bytes_after: int
    wall_s: float


def _cli() -> list[str]:
    exe = shutil.which("rerun")
    return [exe] if exe else [sys.executable, "-m", "rerun"]


def compact_recording(path: str | Path, timeout_s: float = COMPACT_TIMEOUT_S) -> Compacted:
    """Rewrite the finished recording at ``path`` as large chunks, in place.

    Raises:
        RecordingError: the CLI could not compact it (the file is unchanged; the message says why).
    """
    p = Path(path)
    if not p.is_file():
        raise RecordingError(f"recording {p} does not exist")
    tmp = p.with_name(f".{p.name}.compacting")
    before = p.stat().st_size
    t0 = time.monotonic()
    try:
        proc = subprocess.run(
            [*_cli(), "rrd", "optimize", str(p), "-o", str(tmp)],
            stdin=subprocess.DEVNULL,
            capture_output=True,
            text=True,
            timeout=timeout_s,
            check=False,
        )
    except (OSError, subprocess.TimeoutExpired) as exc:
        tmp.unlink(missing_ok=True)
        raise RecordingError(f"could not compact {p}: {exc}") from None
    if proc.returncode != 0 or not tmp.is_file() or tmp.stat().st_size == 0:
        tmp.unlink(missing_ok=True)
        tail = " ".join((proc.stderr or "").strip().splitlines()[-2:])
        raise RecordingError(f"could not compact {p}: rerun rrd optimize exited {proc.returncode}: {tail}")
    os.replace(tmp, p)
    return Compacted(before, p.stat().st_size, time.monotonic() - t0)
