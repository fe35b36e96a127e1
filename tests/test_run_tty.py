"""``onwing run`` on a terminal: the progress line, and Ctrl-C pausing with a resume/abort prompt."""

from __future__ import annotations

import contextlib
import os
import pty
import select
import sys
import time
from pathlib import Path

import pytest

from executive.journal import read_journal
from tests.support.missions import ROBOT

REPO = Path(__file__).resolve().parents[1]


def _read_until(fd: int, buf: bytearray, needle: bytes, timeout_s: float) -> bool:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if needle in buf:
            return True
        r, _, _ = select.select([fd], [], [], 0.1)
        if r:
            try:
                data = os.read(fd, 65536)
            except OSError:
                return needle in buf
            if not data:
                return needle in buf
            buf += data
    return needle in buf


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="pty")
def test_ctrl_c_pauses_and_prompts_resume_then_abort(tmp_path: Path) -> None:
    m = tmp_path / "tty.yaml"
    m.write_text(
        f"mission: tty\nrobot: {ROBOT}\npack: {{robot_id: ttyr}}\ntree:\n  sequence: {{children: [{{wait: {{duration_s: 600}}}}]}}\n"
    )
    out = tmp_path / "runs"
    pid, fd = pty.fork()
    if pid == 0:  # the child: onwing run on a terminal
        os.chdir(REPO)
        os.execvp(
            sys.executable,
            [sys.executable, "-m", "executive.cli", "run", str(m), "--headless", "--no-record", "--out", str(out), "--clock", "realtime"],
        )
    buf = bytearray()
    try:
        assert _read_until(fd, buf, b"insertion", 60), "the progress line shows on a terminal:\n" + buf.decode(errors="replace")
        os.write(fd, b"\x03")
        assert _read_until(fd, buf, b"Resume or abort? (r/a)", 10), buf.decode(errors="replace")[-2000:]
        os.write(fd, b"r\n")
        time.sleep(1.0)
        os.write(fd, b"\x03")
        n = buf.count(b"Resume or abort?")
        end = time.monotonic() + 10
        while buf.count(b"Resume or abort?") < n + 1 and time.monotonic() < end:
            _read_until(fd, buf, b"\x00never", 0.2)
        os.write(fd, b"a\n")
        assert _read_until(fd, buf, b"ABORTED", 20), buf.decode(errors="replace")[-2000:]
        _read_until(fd, buf, b"\x00never", 1.0)
    finally:
        with contextlib.suppress(ChildProcessError, ProcessLookupError):
            done, _status = os.waitpid(pid, os.WNOHANG)
            if done == 0:  # still running: SIGTERM aborts it cleanly, SIGKILL if it does not end
                os.kill(pid, 15)
                end = time.monotonic() + 10
                while done == 0 and time.monotonic() < end:
                    time.sleep(0.1)
                    done, _status = os.waitpid(pid, os.WNOHANG)
                if done == 0:
                    os.kill(pid, 9)
                    os.waitpid(pid, 0)
        os.close(fd)
    text = buf.decode(errors="replace")
    assert "outcome   ABORTED: aborted by console" in text
    recs = read_journal(next(out.glob("tty-*/journal.jsonl")))
    ops = [(r["kind"], r.get("operator")) for r in recs if r["kind"] in ("pause", "resume")]
    assert ops == [("pause", "Ctrl-C"), ("resume", "console"), ("pause", "Ctrl-C")]
    outcome = [r for r in recs if r["kind"] == "outcome"]
    assert len(outcome) == 1 and outcome[0]["outcome"] == "aborted"
    assert recs[-1]["kind"] == "results", "the run's results close its journal"
