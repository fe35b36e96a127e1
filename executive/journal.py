"""The run journal, and the run's folder it lives in with its reach file and index.

The journal is an append-only JSON-lines file: one line per record (commands sent and their
acks, telemetry summaries, tree transitions, blackboard changes, operator commands, events,
where the run can be reached, the outcome and the results). Each line has ``kind``, ``tick``,
``sim_time_s`` and ``wall_time`` (UNIX s). The file is flushed after every tick
(:meth:`Journal.flush`), so a crash loses at most one tick; ``onwing recover`` reads it.

Each ``onwing run`` writes one folder, ``runs/<mission>-<time>/`` (:class:`RunFolder`): the
recording, this journal, the pack's log, ``reach.json`` (where the run can be reached, written
when it starts: :func:`write_reach`), ``index.json`` (what ``onwing replay --summary`` prints
and where the replay opens, written when it ends: :func:`run_index`) and the report.
``docs/recording.md`` gives the formats.
"""

from __future__ import annotations

import json
import os
import threading
import time
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

__all__ = [
    "Journal",
    "read_journal",
    "RunFolder",
    "REACH_SCHEMA",
    "INDEX_SCHEMA",
    "write_reach",
    "read_reach",
    "run_index",
    "write_index",
    "read_index",
]

#: the ``schema`` of reach.json and index.json
REACH_SCHEMA = "onwing.reach/1"
INDEX_SCHEMA = "onwing.index/1"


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


@dataclass(frozen=True)
class RunFolder:
    """One run's folder, ``runs/<mission>-<time>/``, and the files in it."""

    path: Path

    @property
    def recording(self) -> Path:
        """The Rerun recording."""
        return self.path / "recording.rrd"

    @property
    def journal(self) -> Path:
        """The journal (JSON lines)."""
        return self.path / "journal.jsonl"

    @property
    def pack_log(self) -> Path:
        """The embedded simulated pack's log (absent with ``--connect``)."""
        return self.path / "pack.log"

    @property
    def reach(self) -> Path:
        """Where the run can be reached (:func:`write_reach`)."""
        return self.path / "reach.json"

    @property
    def index(self) -> Path:
        """What the run holds, written when it ends (:func:`run_index`)."""
        return self.path / "index.json"

    @property
    def report(self) -> Path:
        """The repair record (Markdown)."""
        return self.path / "report.md"

    @property
    def report_html(self) -> Path:
        """The repair record (HTML, the figures inlined)."""
        return self.path / "report.html"

    @property
    def figures(self) -> Path:
        """The report's figures (PNG)."""
        return self.path / "figures"

    @classmethod
    def create(cls, out: Path, mission: str, stamp: str | None = None) -> RunFolder:
        """Make a new folder ``out/<mission>-<stamp>`` (``-2``, ``-3`` ... when taken).

        Raises:
            OSError: the folder cannot be made.
        """
        stamp = stamp or time.strftime("%Y%m%d-%H%M%S")
        out.mkdir(parents=True, exist_ok=True)
        for n in range(1, 1000):
            path = out / (f"{mission}-{stamp}" if n == 1 else f"{mission}-{stamp}-{n}")
            try:
                path.mkdir()
            except FileExistsError:
                continue
            return cls(path)
        raise OSError(f"{out}: 999 runs of {mission} at {stamp} already")

    @classmethod
    def of(cls, path: str | Path) -> RunFolder | None:
        """The run folder ``path`` names (the folder, or a file in it), or None when it is not one."""
        p = Path(path)
        folder = p if p.is_dir() else p.parent
        return cls(folder) if (folder / "journal.jsonl").is_file() or (folder / "recording.rrd").is_file() else None


def _write_json(path: Path, data: Mapping[str, Any]) -> None:
    """Write ``data`` to ``path`` whole or not at all (a reader never sees half a file)."""
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_text(json.dumps(data, indent=1, default=_default) + "\n", encoding="utf-8")
    os.replace(tmp, path)


def _read_json(path: Path, schema: str) -> dict[str, Any] | None:
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    return data if isinstance(data, dict) and data.get("schema") == schema else None


def write_reach(
    folder: RunFolder, *, endpoint: str, robot_id: str, mission: str, embedded: bool, zenoh_config: str | None
) -> dict[str, Any]:
    """Write ``reach.json``: the router endpoint and robot id a remote client uses; returns what was written.

    ``embedded`` says the router lives in the ``onwing run`` process (it goes when the run
    ends); ``zenoh_config`` is the client config file the run used (credentials, TLS), or None.
    """
    data = {
        "schema": REACH_SCHEMA,
        "endpoint": endpoint,
        "robot_id": robot_id,
        "mission": mission,
        "embedded_router": bool(embedded),
        "zenoh_config": zenoh_config,
        "pid": os.getpid(),
        "started_wall_time": round(time.time(), 3),
    }
    _write_json(folder.reach, data)
    return data


def read_reach(folder: RunFolder) -> dict[str, Any] | None:
    """``reach.json`` of a run folder, or None when it is missing or not one."""
    return _read_json(folder.reach, REACH_SCHEMA)


def write_index(folder: RunFolder, index: Mapping[str, Any]) -> None:
    """Write ``index.json`` (from :func:`run_index`)."""
    _write_json(folder.index, index)


def read_index(folder: RunFolder) -> dict[str, Any] | None:
    """``index.json`` of a run folder, or None when it is missing (a run still going or killed) or not one."""
    return _read_json(folder.index, INDEX_SCHEMA)


_ERROR_LEVELS = ("error", "critical", "fault", "fatal")


def run_index(records: Iterable[Mapping[str, Any]]) -> dict[str, Any]:
    """What a run holds, from its journal's records: the summary ``onwing replay`` prints and its moments.

    Keys: ``mission``, ``robot_id``, ``outcome`` and ``reason`` (None while running),
    ``ticks``, ``sim_time_s`` ([first, last]), ``cameras`` (name -> images), ``captures``
    ([{camera, tick, sim_time_s}]), ``nodes`` ([{path, start_s, end_s, status}] in the order
    they first ran), ``tree_changes`` (count), ``last_tree_change``, ``events`` (count),
    ``errors`` (their texts), ``moments`` (name -> mission time, s: ``start``, ``end``,
    ``inspection``: the first capture, ``deepest``: the largest drum feed recorded).
    """
    idx: dict[str, Any] = {
        "schema": INDEX_SCHEMA,
        "mission": None,
        "robot_id": None,
        "outcome": None,
        "reason": None,
        "ticks": 0,
        "sim_time_s": [None, None],
        "cameras": {},
        "captures": [],
        "nodes": [],
        "tree_changes": 0,
        "last_tree_change": None,
        "events": 0,
        "errors": [],
        "moments": {},
    }
    nodes: dict[str, dict[str, Any]] = {}
    status: dict[str, str] = {}
    deepest = (-1.0, None)
    t_first = t_last = None
    for r in records:
        kind, t = r.get("kind"), r.get("sim_time_s")
        if isinstance(t, int | float):
            t_first = t if t_first is None else min(t_first, t)
            t_last = t if t_last is None else max(t_last, t)
        idx["ticks"] = max(idx["ticks"], int(r.get("tick") or 0))
        if kind == "start":
            idx["mission"], idx["robot_id"] = r.get("mission"), r.get("robot_id")
        elif kind == "image":
            cam = str(r.get("camera"))
            idx["cameras"][cam] = idx["cameras"].get(cam, 0) + 1
            idx["captures"].append({"camera": cam, "tick": r.get("tick"), "sim_time_s": t})
        elif kind == "tree":
            for path, st in (r.get("changes") or {}).items():
                idx["tree_changes"] += 1
                idx["last_tree_change"] = f"{path}: {status.get(path, '-')} -> {st}"
                status[path] = st
                n = nodes.setdefault(path, {"path": path, "start_s": None, "end_s": None, "status": st})
                n["status"] = st
                if st == "RUNNING" and n["start_s"] is None:
                    n["start_s"] = t
                elif st in ("SUCCESS", "FAILURE"):
                    n["end_s"] = t
                    if n["start_s"] is None:  # done within the tick it started
                        n["start_s"] = t
        elif kind == "event":
            idx["events"] += 1
            if str(r.get("level", "")).lower() in _ERROR_LEVELS:
                idx["errors"].append(str(r.get("text")))
        elif kind in ("safety", "failure"):
            idx["errors"].append(str(r.get("reason")))
        elif kind == "telemetry":
            feed = r.get("drum_feed_mm")
            if isinstance(feed, int | float) and feed > deepest[0]:
                deepest = (float(feed), t)
        elif kind == "outcome":
            idx["outcome"], idx["reason"] = r.get("outcome"), r.get("reason")
    idx["sim_time_s"] = [t_first, t_last]
    idx["nodes"] = list(nodes.values())
    moments = {"start": t_first, "end": t_last}
    if idx["captures"]:
        moments["inspection"] = idx["captures"][0]["sim_time_s"]
    if deepest[1] is not None:
        moments["deepest"] = deepest[1]
    idx["moments"] = moments
    return idx
