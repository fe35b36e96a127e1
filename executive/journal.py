"""The run journal: an append-only JSON-lines file beside the recording.

One line per record: commands sent and their acks, telemetry summaries, tree transitions,
blackboard changes, operator commands, events and the outcome. Each line has ``kind``,
``tick``, ``sim_time_s`` and ``wall_time`` (UNIX s). The file is flushed after every tick
(:meth:`Journal.flush`), so a crash loses at most one tick; ``onwing recover`` reads it.
"""

from __future__ import annotations

import json
import threading
import time
from pathlib import Path
from typing import IO, Any

__all__ = ["Journal", "read_journal"]


def _default(o: Any) -> Any:
    if hasattr(o, "tolist"):
        return o.tolist()
    if hasattr(o, "__struct_fields__"):
        return {f: getattr(o, f) for f in o.__struct_fields__}
    if isinstance(o, bytes):
        return f"<{len(o)} bytes>"
    return repr(o)


class Journal:
    """Append-only JSON lines (thread-safe).

    Args:
        path: the file (its folder is created); None keeps records in memory only.
    """

    def __init__(self, path: str | Path | None) -> None:
        self.path = Path(path) if path is not None else None
        self._fh: IO[str] | None = None
        self._lock = threading.Lock()
        self.tick = 0
        self.sim_time_s = 0.0
        self.records: list[dict[str, Any]] = []  # in-memory copy when path is None
        if self.path is not None:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._fh = self.path.open("a", encoding="utf-8")

    def write(self, kind: str, **fields: Any) -> None:
        """Append one record."""
        rec = {"kind": kind, "tick": self.tick, "sim_time_s": round(self.sim_time_s, 6), "wall_time": round(time.time(), 6), **fields}
        with self._lock:
            if self._fh is not None:
                self._fh.write(json.dumps(rec, default=_default, separators=(",", ":")) + "\n")
            else:
                self.records.append(rec)

    def flush(self) -> None:
        """Flush to the OS (called every tick)."""
        with self._lock:
            if self._fh is not None:
                self._fh.flush()

    def close(self) -> None:
        """Flush and close (idempotent)."""
        with self._lock:
            if self._fh is not None:
                self._fh.flush()
                self._fh.close()
                self._fh = None


def read_journal(path: str | Path) -> list[dict[str, Any]]:
    """Every record of a journal file (a torn last line is skipped)."""
    out = []
    for line in Path(path).read_text(encoding="utf-8").splitlines():
        try:
            out.append(json.loads(line))
        except json.JSONDecodeError:
            continue
    return out
