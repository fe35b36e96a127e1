"""Buffered rows as Rerun columns, built with rerun-sdk's public column API.

A flush sends each entity's buffered rows in one ``rr.send_columns`` call: the times as
``rr.TimeColumn`` (:class:`TimeIndex`), the data with the archetypes' column builders
(``rr.LineStrips3D.columns``, ``rr.Points3D.columns``, ``rr.Arrows3D.columns``,
``rr.Scalars.columns``, ``rr.TextLog.columns``), partitioned into one batch per row. A row's
batch may be empty (a section still on the drum has no strip at that tick), which clears what
the entity showed at that time, as a ``log`` of an empty batch would.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import rerun as rr


class TimeIndex:
    """The times of a batch of rows on ``tick`` (sequence), ``sim_time`` (duration) and ``wall_time`` (timestamp).

    Args:
        ticks: the tick of each row.
        sim_ns: mission time of each row, int nanoseconds.
        wall_ns: wall-clock time of each row, int nanoseconds since the epoch.
    """

    def __init__(self, ticks: Sequence[int], sim_ns: Sequence[int], wall_ns: Sequence[int]) -> None:
        self._ticks = np.asarray(ticks, dtype=np.int64)
        self._sim = np.asarray(sim_ns, dtype=np.int64).astype("timedelta64[ns]")
        self._wall = np.asarray(wall_ns, dtype=np.int64).astype("datetime64[ns]")
        if not len(self._ticks) == len(self._sim) == len(self._wall):
            raise ValueError(f"recording: {len(self._ticks)} ticks, {len(self._sim)} sim times, {len(self._wall)} wall times")
        self._cache: dict[tuple[int, ...] | None, list[rr.TimeColumn]] = {}

    def __len__(self) -> int:
        return len(self._ticks)

    def columns(self, rows: Sequence[int] | None = None) -> list[rr.TimeColumn]:
        """The three time columns of ``rows`` (indexes into the batch; None or every row: all of them).

        Entities that have a value at the same rows share one set of columns.
        """
        key = None if rows is None or len(rows) == len(self._ticks) else tuple(rows)
        hit = self._cache.get(key)
        if hit is None:
            r = slice(None) if key is None else np.asarray(key, dtype=np.int64)
            hit = [
                rr.TimeColumn("tick", sequence=self._ticks[r]),
                rr.TimeColumn("sim_time", duration=self._sim[r]),
                rr.TimeColumn("wall_time", timestamp=self._wall[r]),
            ]
            self._cache[key] = hit
        return hit


def strips_column(segments: Sequence[np.ndarray]) -> rr.ComponentColumnList:
    """``LineStrips3D:strips``, one strip per row from that row's (N, 3) points; fewer than 2 points: no strip.

    Strips of one length go to Rerun as one (rows, N, 3) array (its fast path), others one by one.
    """
    keep = [s for s in segments if len(s) >= 2]
    per_row = [1 if len(s) >= 2 else 0 for s in segments]
    strips: np.ndarray | list[np.ndarray] = keep
    if keep and all(len(s) == len(keep[0]) for s in keep):
        strips = np.stack(keep).astype(np.float32, copy=False)
    return rr.LineStrips3D.columns(strips=strips).partition(per_row)


def points_column(points: np.ndarray) -> rr.ComponentColumnList:
    """``Points3D:positions``, one point per row from ``points`` (rows, 3)."""
    pts = np.asarray(points, dtype=np.float32).reshape(-1, 3)
    return rr.Points3D.columns(positions=pts)


def arrows_columns(origins: Sequence[np.ndarray], vectors: Sequence[np.ndarray]) -> rr.ComponentColumnList:
    """``Arrows3D:origins`` and ``Arrows3D:vectors``: row i holds the arrows ``origins[i]`` (k_i, 3), ``vectors[i]`` (k_i, 3)."""
    if len(origins) != len(vectors):
        raise ValueError(f"recording: {len(origins)} rows of arrow origins but {len(vectors)} rows of vectors")
    counts = [len(o) for o in origins]
    o = np.concatenate([np.asarray(a, dtype=np.float32).reshape(-1, 3) for a in origins])
    v = np.concatenate([np.asarray(a, dtype=np.float32).reshape(-1, 3) for a in vectors])
    return rr.Arrows3D.columns(origins=o, vectors=v).partition(counts)


def scalars_column(values: np.ndarray) -> rr.ComponentColumnList:
    """``Scalars:scalars``: ``values`` (rows,) is one value per row, (rows, series) one value per series."""
    return rr.Scalars.columns(scalars=np.asarray(values, dtype=np.float64))


def text_log_columns(texts: Sequence[str], level: str) -> rr.ComponentColumnList:
    """``TextLog:text`` and ``TextLog:level``: one line per row, all at ``level``."""
    return rr.TextLog.columns(text=list(texts), level=[level] * len(texts))


def send(rec: rr.RecordingStream, entity: str, index: list[rr.TimeColumn], columns: rr.ComponentColumnList) -> None:
    """One columnar send of ``entity``'s rows (one chunk in the file)."""
    rr.send_columns(entity, indexes=index, columns=columns, recording=rec)
