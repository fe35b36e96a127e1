"""One compile of generated C into the compiled-code cache, run as a child process of codegen.

:mod:`skills.models.codegen` writes the C into a build folder in the cache and starts this
file with ``python cc_job.py BUILD_DIR``; the folder's ``job.json`` names the compiler, the
flag, the source and the library to publish. The child waits for one of the cache's compile
slots (at most as many compiles at once on the machine as it has cores, whichever process asked
for them), compiles, publishes the library atomically and removes the build folder. It runs in
its own session, so a compile that was started finishes and is cached even when the process
that asked for it exits or is stopped; it runs at a lower priority (``COMPILE_NICE``) than the run. A failed compile leaves ``<library>.err`` with the
compiler's message. Standard library only: it starts in milliseconds.
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

#: the longest one compile may take, s
COMPILE_TIMEOUT_S = 1800

#: the compiler's niceness unless the job says (``ONWING_COMPILE_NICE``): a compile in the
#: background yields the cores to the run that is ticking on CasADi's virtual machine meanwhile
#: (and to the simulated pack)
COMPILE_NICE = 10


def _take_slot(slots: Path, n: int) -> int:
    """Lock one of ``n`` slot files (kept locked until this process exits); returns its fd."""
    slots.mkdir(parents=True, exist_ok=True)
    while True:
        for i in range(n):
            fd = os.open(slots / f"slot{i}", os.O_CREAT | os.O_RDWR, 0o644)
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
                return fd
            except BlockingIOError:
                os.close(fd)
        time.sleep(0.05)


def main(build: Path) -> int:
    """Compile the job in ``build``; 0 when the library is published."""
    job = json.loads((build / "job.json").read_text())
    lib = Path(job["lib"])
    err = lib.with_suffix(".err")
    try:
        with contextlib.suppress(OSError):
            os.nice(int(job.get("nice", COMPILE_NICE)))
        _take_slot(Path(job["slots"]), int(job["n_slots"]))
        (build / "started").write_text(str(time.time()))
        tmp = lib.with_suffix(f".{os.getpid()}.tmp")
        cmd = [job["cc"], job["opt"], "-shared", "-fPIC", "-o", str(tmp), str(build / job["source"]), "-lm"]
        try:
            proc = subprocess.run(cmd, capture_output=True, text=True, timeout=COMPILE_TIMEOUT_S)
        except (OSError, subprocess.TimeoutExpired) as exc:
            err.write_text(f"{job['name']}: {exc}")
            return 1
        if proc.returncode != 0:
            err.write_text(f"compiling {job['name']} failed: {proc.stderr[-2000:]}")
            tmp.unlink(missing_ok=True)
            return 1
        os.replace(tmp, lib)  # atomic: a reader sees no library or the whole one
        return 0
    finally:
        shutil.rmtree(build, ignore_errors=True)


if __name__ == "__main__":
    sys.exit(main(Path(sys.argv[1])))
