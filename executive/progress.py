"""Where a run is, on stderr: the phase, the insertion, mission and wall time, what is left, the compiles.

:class:`RunProgress` is what ``onwing run`` shows while it works. On a terminal it is one live
line (rich), redrawn four times a second; anywhere else (a file, a pipe, a CI log, ``nohup``)
it is a plain line every ``every_s`` seconds and one at each change of phase, so a log never
goes quiet for long. It writes to stderr only: stdout stays for the run's results.

Before the tree ticks it names the start-up phase (``starting the simulated pack``, ``setting
up the skills``); while CasADi functions compile (:mod:`skills.models.codegen`: on a first run
they compile in the background while the solvers run on CasADi's virtual machine) it adds which
function, n of N and the time so far, as a bar on a terminal. While the tree ticks it shows the
running skill, the insertion (the drum feed), the mission time, the wall time since the first
tick and an estimate of the wall time left.

The estimate comes from the last run of the same mission file on this machine: the mission
time at which each skill started then (kept in ``$ONWING_CACHE/timings/``, written when a run
ends with the tree done, succeeded or failed), lined up with the skill running now, converted to
wall time at this run's own recent rate. A mission run for the first time has no estimate yet.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import sys
import threading
import time
from collections import deque
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import IO, Any

from skills.models import codegen

__all__ = ["RunProgress", "Timeline", "format_duration", "timings_path"]

#: the wall-time window of this run's own mission-time rate, s
RATE_WINDOW_S = 30.0


def format_duration(seconds: float) -> str:
    """``42 s``, ``3 min 05 s``, ``1 h 02 min``: a duration as an operator reads it."""
    s = max(0.0, float(seconds))
    if s < 60:
        return f"{s:.0f} s"
    if s < 3600:
        m, r = divmod(int(round(s)), 60)
        return f"{m} min {r:02d} s"
    h, r = divmod(int(round(s)), 3600)
    return f"{h} h {r // 60:02d} min"


def timings_path(mission_name: str, mission_text: str) -> Path:
    """Where the timeline of runs of this mission file is kept (one file per name and text)."""
    digest = hashlib.sha256(mission_text.encode("utf-8")).hexdigest()[:12]
    safe = "".join(c if c.isalnum() or c in "-_" else "_" for c in mission_name) or "mission"
    return codegen.cache_dir() / "timings" / f"{safe}-{digest}.json"


class Timeline:
    """The mission time at which each skill started in one run, and the time it ended.

    Attributes:
        starts: (node path, mission time it started, s) in the order they ran.
        end_s: mission time at the end, s.
    """

    def __init__(self, starts: list[tuple[str, float]] | None = None, end_s: float = 0.0) -> None:
        self.starts = list(starts or [])
        self.end_s = float(end_s)

    @classmethod
    def load(cls, path: Path) -> Timeline | None:
        """The timeline in ``path``; None if there is none or it cannot be read."""
        try:
            d = json.loads(path.read_text(encoding="utf-8"))
            return cls([(str(p), float(t)) for p, t in d["starts"]], float(d["end_s"]))
        except (OSError, ValueError, KeyError, TypeError):
            return None

    def save(self, path: Path) -> None:
        """Write it (atomically: a reader sees the old file or the new one)."""
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(".tmp")
        tmp.write_text(json.dumps({"starts": self.starts, "end_s": self.end_s}), encoding="utf-8")
        tmp.replace(path)

    def remaining_s(self, index: int, elapsed_in_s: float) -> float:
        """Mission time left after ``elapsed_in_s`` in the skill at ``index``, as it went in this timeline."""
        start = self.starts[index][1]
        end = self.starts[index + 1][1] if index + 1 < len(self.starts) else self.end_s
        return max(0.0, end - start - elapsed_in_s) + max(0.0, self.end_s - end)

    def match(self, path: str, after: int) -> int | None:
        """Index of ``path``'s first start at or after ``after`` (None: it did not run then)."""
        for i in range(max(after, 0), len(self.starts)):
            if self.starts[i][0] == path:
                return i
        return None


def _compile_text(jobs: list[codegen.CompileJob], others: list[tuple[str, str, float | None]], now: float) -> tuple[str, int, int]:
    """(what is compiling, done, total) for this process's compiles, plus the other processes' ones."""
    total = len(jobs)
    done = sum(1 for j in jobs if j.finished)
    parts = []
    active = [j for j in jobs if not j.finished and j.state in ("compiling", "elsewhere")]
    if active:
        j = min(active, key=lambda j: j.queued_s)
        t0 = j.started_s if j.started_s is not None else j.queued_s
        parts.append(f"{j.name} {now - t0:.0f} s")
    wall = time.time()
    for name, owner, started in others:
        if started is not None:
            parts.append(f"{name} for {owner} {wall - started:.0f} s")
    return ", ".join(parts), done, total


class RunProgress:
    """The progress of one ``onwing run`` on stderr (see the module docstring).

    Args:
        mission_name: the mission's name (for the timings file; or later, :meth:`for_mission`).
        mission_text: the mission file's text (a changed file starts a new timeline).
        stream: where to write (default ``sys.stderr``).
        live: a live line (True), plain lines (False), or None: live when ``stream`` is a terminal.
        every_s: seconds between plain lines.
        metrics: returns the running skills' latest metrics (``insertion_mm``, ``drift_mm``...).
    """

    def __init__(
        self,
        mission_name: str = "",
        mission_text: str = "",
        *,
        stream: IO[str] | None = None,
        live: bool | None = None,
        every_s: float = 3.0,
        metrics: Callable[[], Mapping[str, float]] | None = None,
    ) -> None:
        self.stream = stream if stream is not None else sys.stderr
        self.live = bool(self.stream.isatty()) if live is None else live
        self.every_s = float(every_s)
        self.metrics = metrics
        self._path = timings_path(mission_name, mission_text) if mission_text else None
        self._history = Timeline.load(self._path) if self._path is not None else None
        self._lock = threading.Lock()
        self._write_lock = threading.Lock()
        self._phase = "starting"
        self._t_start = time.monotonic()
        self._t_first_tick: float | None = None
        self._status: Any = None
        self._leaf = ""
        self._leaf_start_s = 0.0
        self._hist_index: int | None = None
        self._hist_after = 0
        self._seen: list[tuple[str, float]] = []
        self._rate: deque[tuple[float, float]] = deque()  # (wall, mission time) samples, one a second
        self._events: list[str] = []  # lines to print (plain mode): phase changes, compiles done
        #: compiles that had ended before this progress began (an earlier run in this process): not this run's
        self._jobs_before: set[Path] = {j.lib for j in codegen.jobs() if j.finished}
        self._jobs_done: set[Path] = set()
        self._others: list[tuple[str, str, float | None]] = []
        self._others_at = 0.0
        self._stopped = False
        self._suspended = False
        self._kept = False  # the timeline was saved
        self._closing = False  # the tree has stopped ticking
        self._wake = threading.Event()
        self._live: Any = None
        self._thread: threading.Thread | None = None

    # ------------------------------------------------------------------ control
    def start(self) -> RunProgress:
        """Start showing (a live line, or the thread that prints the plain lines)."""
        if self.live:
            from rich.console import Console
            from rich.live import Live

            self._console = Console(file=self.stream, stderr=self.stream is sys.stderr)
            self._live = Live(self, console=self._console, refresh_per_second=4, transient=True)
            self._live.start()
        else:
            self._thread = threading.Thread(target=self._plain_loop, name="progress", daemon=True)
            self._thread.start()
        return self

    def for_mission(self, mission_name: str, mission_text: str) -> None:
        """The mission being run, once it is read (its last run's timeline gives the estimate)."""
        self._path = timings_path(mission_name, mission_text) if mission_text else None
        self._history = Timeline.load(self._path) if self._path is not None else None

    def phase(self, text: str, announce: bool = True) -> None:
        """Name the phase shown while the tree does not tick (``starting the simulated pack``...).

        Without a live line it is written at once (``announce``), in order with the run's other
        stderr lines; unannounced, it shows only in the periodic lines (the first ``every_s``
        after the start), so a mission refused at once prints its problems alone."""
        with self._lock:
            self._phase = text
            lines, self._events = self._events, []  # the lines queued before it go first
        if not self.live and not self._stopped:
            self._write([*lines, f"onwing run: {text}"] if announce else lines)
        self._wake.set()

    def _write(self, lines: list[str]) -> None:
        if not lines or self._suspended:
            return
        with self._write_lock, contextlib.suppress(OSError, ValueError):
            self.stream.write("\n".join(lines) + "\n")
            self.stream.flush()

    def attach(self, ex: Any) -> None:
        """Follow an :class:`~executive.runner.Executive`: its status every tick, its skills' metrics."""
        self.metrics = lambda: ex.metrics
        ex.listeners.append(self.update)

    def update(self, st: Any) -> None:
        """The executive's status listener: called every tick with a :class:`~skills.pack.protocol.ExecStatus` (cheap)."""
        if st.tick <= 0 or self._closing:
            return
        now = time.monotonic()
        leaf = st.active_path[-1] if st.active_path else ""
        if self._t_first_tick is None:
            self._t_first_tick = now
        if leaf != self._leaf and leaf:
            with self._lock:
                self._leaf, self._leaf_start_s = leaf, float(st.sim_time_s)
                path = "/".join(st.active_path)
                self._seen.append((path, float(st.sim_time_s)))
                if self._history is not None:
                    i = self._history.match(path, self._hist_after)
                    self._hist_index = i
                    if i is not None:
                        self._hist_after = i + 1
                if not self.live:
                    self._events.append(self._line(st, now))
            self._wake.set()
        if not self._rate or now - self._rate[-1][0] >= 1.0:
            self._rate.append((now, float(st.sim_time_s)))
            while len(self._rate) > 2 and now - self._rate[0][0] > RATE_WINDOW_S:
                self._rate.popleft()
        self._status = st

    def suspend(self) -> None:
        """Take the live line off the terminal (while a prompt is shown)."""
        self._suspended = True
        if self._live is not None:
            self._live.stop()

    def unsuspend(self) -> None:
        """Show the live line again."""
        if self._suspended and not self._stopped:
            self._suspended = False
            if self._live is not None:
                self._live.start()

    def closing(self, outcome: str, end_sim_s: float) -> None:
        """The tree has stopped ticking: keep its timeline (as :meth:`stop` does) and go on showing
        the phases of closing the run until :meth:`stop`."""
        self._keep_timeline(outcome, end_sim_s)
        with self._lock:
            self._closing = True
            self._status = None
        self.phase("closing the run")

    def _keep_timeline(self, outcome: str | None, end_sim_s: float | None) -> None:
        if self._kept:
            return
        if outcome in ("succeeded", "failed") and end_sim_s is not None and self._seen and self._path is not None:
            self._kept = True
            with contextlib.suppress(OSError):
                Timeline(self._seen, end_sim_s).save(self._path)

    def stop(self, outcome: str | None = None, end_sim_s: float | None = None) -> None:
        """Stop showing; with the run's outcome, keep its timeline for the next run's estimate.

        Args:
            outcome: how the run ended; a run whose tree finished (``succeeded`` or ``failed``)
                keeps its timeline, an aborted or halted one does not.
            end_sim_s: the mission time at the end, s.
        """
        if self._stopped:
            return
        self._stopped = True
        self._wake.set()
        if self._live is not None:
            self._live.stop()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            with self._lock:
                lines, self._events = self._events, []
            self._write(lines)  # the skill changes the thread had not written yet
        self._keep_timeline(outcome, end_sim_s)

    # ------------------------------------------------------------------ what is shown
    def left_s(self) -> float | None:
        """Estimated wall time left, s (None without a timeline of this mission or a rate yet)."""
        h, i, st = self._history, self._hist_index, self._status
        if h is None or i is None or st is None or len(self._rate) < 2:
            return None
        (w0, s0), (w1, s1) = self._rate[0], self._rate[-1]
        if s1 - s0 <= 0.0:
            return None
        return h.remaining_s(i, float(st.sim_time_s) - self._leaf_start_s) * (w1 - w0) / (s1 - s0)

    def _line(self, st: Any, now: float) -> str:
        """The one-line state of the run (plain text)."""
        if st is None:
            return f"onwing run: {self._phase} ({now - self._t_start:.0f} s)"
        m = dict(self.metrics()) if self.metrics is not None else {}
        leaf = st.active_path[-1] if st.active_path else "-"
        parts = [f"{leaf}" + (f" ({st.state})" if st.state != "running" else "")]
        if "insertion_mm" in m:
            parts.append(f"insertion {m['insertion_mm']:.1f} mm")
        if "drift_mm" in m:
            parts.append(f"drift {m['drift_mm']:.2f} mm")
        parts.append(f"mission {format_duration(st.sim_time_s)}")
        parts.append(f"wall {format_duration(now - (self._t_first_tick or now))}")
        left = self.left_s()
        parts.append(f"left ~{format_duration(left)}" if left is not None else "left: not known (first run of this mission)")
        return "onwing run: " + ", ".join(parts)

    def _compiles(self, now: float) -> tuple[str, int, int]:
        if now - self._others_at >= 1.0:
            self._others_at = now
            try:
                self._others = codegen.builds_elsewhere()
            except OSError:
                self._others = []
        return _compile_text(self._run_jobs(), self._others, now)

    def _run_jobs(self) -> list[Any]:
        """This run's compiles: the process's, less those that had ended before it began."""
        return [j for j in codegen.jobs() if j.lib not in self._jobs_before]

    def __rich__(self) -> Any:
        """The live line (rich calls this at every refresh)."""
        from rich.progress_bar import ProgressBar
        from rich.table import Table
        from rich.text import Text

        now = time.monotonic()
        grid = Table.grid(padding=(0, 1))
        text = self._line(self._status, now).removeprefix("onwing run: ")
        what, done, total = self._compiles(now)
        if what or (total and done < total):
            grid.add_row(Text(text, overflow="ellipsis", no_wrap=True))
            row = Table.grid(padding=(0, 1))
            row.add_row(
                Text("compiling", style="bold"),
                ProgressBar(total=max(total, 1), completed=done, width=24),
                Text(f"{min(done + 1, total)} of {total}" if total else "", no_wrap=True),
                Text(what, overflow="ellipsis", no_wrap=True),
            )
            grid.add_row(row)
        else:
            grid.add_row(Text(text, overflow="ellipsis", no_wrap=True))
        return grid

    def _plain_loop(self) -> None:
        last = time.monotonic()
        while not self._stopped:
            self._wake.wait(0.5)
            self._wake.clear()
            now = time.monotonic()
            with self._lock:
                lines, self._events = self._events, []
            lines += self._compile_events(now)
            if now - last >= self.every_s:
                last = now
                lines.append(self._line(self._status, now))
                what, done, total = self._compiles(now)
                if what:
                    n_of = f" {min(done + 1, total)} of {total}" if total else ""
                    lines.append(f"onwing run: compiling{n_of}: {what}")
            self._write(lines)

    def _compile_events(self, now: float) -> list[str]:
        """One line per compile of this process that ended since the last call."""
        out = []
        jobs = self._run_jobs()
        for j in jobs:
            if j.finished and j.lib not in self._jobs_done:
                self._jobs_done.add(j.lib)
                took = (j.finished_s or now) - (j.started_s or j.queued_s)
                n = len(self._jobs_done)
                if j.state == "done":
                    out.append(f"onwing run: compiled {j.name} ({n} of {len(jobs)}) in {took:.0f} s")
                else:
                    out.append(f"onwing run: compiling {j.name} failed ({j.error.strip()[:200]}); it runs on CasADi's virtual machine")
        return out
