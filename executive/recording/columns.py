"""Buffered rows as Rerun columns, built with rerun-sdk's public column API.

A flush sends each entity's buffered rows in one ``rr.send_columns`` call: the times as
``rr.TimeColumn`` (:class:`TimeIndex`), the data as ``rr.ComponentColumn`` of an
``rr.components`` batch under the archetype's descriptor (``rr.ComponentColumn(
rr.LineStrips3D.descriptor_strips(), rr.components.LineStrip3DBatch(strips), offsets=...)``:
the column ``rr.LineStrips3D.columns(strips=...).partition(lengths)`` makes, without the
archetype's conversion of its other fields, at a third to a half of the cost), one batch per row. A row's
batch may be empty (a section still on the drum has no strip at that tick), which clears what
the entity showed at that time, as a ``log`` of an empty batch would.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence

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


_STRIPS = rr.LineStrips3D.descriptor_strips()
_POSITIONS = rr.Points3D.descriptor_positions()
_ORIGINS = rr.Arrows3D.descriptor_origins()
_VECTORS = rr.Arrows3D.descriptor_vectors()
_SCALARS = rr.Scalars.descriptor_scalars()
_NO_STRIPS = rr.components.LineStrip3DBatch([])


def _column(descriptor: rr.ComponentDescriptor, batch: rr.ComponentBatchLike, counts: Sequence[int] | None = None) -> rr.ComponentColumn:
    """``batch`` as a column: ``counts[i]`` values in row i (None: one each)."""
    if counts is None:
        return rr.ComponentColumn(descriptor, batch)
    offsets = np.zeros(len(counts) + 1, dtype=np.int32)
    np.cumsum(counts, out=offsets[1:])
    return rr.ComponentColumn(descriptor, batch, offsets=offsets)


def strips_column(segments: Sequence[np.ndarray]) -> list[rr.ComponentColumn]:
    """``LineStrips3D:strips``, one strip per row from that row's (N, 3) points; fewer than 2 points: no strip.

    Strips of one length go to Rerun as one (rows, N, 3) array (its fast path), others one by one.
    """
    keep = [s for s in segments if len(s) >= 2]
    per_row = [1 if len(s) >= 2 else 0 for s in segments]
    if not keep:
        batch = _NO_STRIPS
    elif all(len(s) == len(keep[0]) for s in keep):
        batch = rr.components.LineStrip3DBatch(np.stack(keep).astype(np.float32, copy=False))
    else:
        batch = rr.components.LineStrip3DBatch(keep)
    return [_column(_STRIPS, batch, per_row)]


def strips_columns(entities: Sequence[Sequence[np.ndarray]]) -> list[list[rr.ComponentColumn]]:
    """:func:`strips_column` of several entities at the same rows (the arm's sections), converted together.

    The strips of the most common length (every section fully out of the guide has as many
    points) go to Arrow as one array, and each entity whose strips all have that length gets
    its slice of it: one conversion per flush instead of one per section. An entity with
    strips of other lengths (the section at the guide exit) converts its own.
    """
    lengths = [len(s) for rows in entities for s in rows if len(s) >= 2]
    if not lengths:
        return [strips_column(rows) for rows in entities]
    common = max(set(lengths), key=lengths.count)
    shared = [any(len(s) >= 2 for s in rows) and all(len(s) == common for s in rows if len(s) >= 2) for rows in entities]
    if not any(shared):
        return [strips_column(rows) for rows in entities]
    stacked = [s for rows, sh in zip(entities, shared) if sh for s in rows if len(s) >= 2]
    together = rr.components.LineStrip3DBatch(np.stack(stacked).astype(np.float32, copy=False)).as_arrow_array()
    out = []
    at = 0
    for rows, sh in zip(entities, shared):
        if not sh:
            out.append(strips_column(rows))
            continue
        per_row = [1 if len(s) >= 2 else 0 for s in rows]
        n = sum(per_row)
        out.append([_column(_STRIPS, rr.components.LineStrip3DBatch(together.slice(at, n)), per_row)])
        at += n
    return out


def points_column(points: np.ndarray) -> list[rr.ComponentColumn]:
    """``Points3D:positions``, one point per row from ``points`` (rows, 3)."""
    pts = np.asarray(points, dtype=np.float32).reshape(-1, 3)
    return [_column(_POSITIONS, rr.components.Position3DBatch(pts))]


def arrows_columns(origins: Sequence[np.ndarray], vectors: Sequence[np.ndarray]) -> list[rr.ComponentColumn]:
    """``Arrows3D:origins`` and ``Arrows3D:vectors``: row i holds the arrows ``origins[i]`` (k_i, 3), ``vectors[i]`` (k_i, 3)."""
    if len(origins) != len(vectors):
        raise ValueError(f"recording: {len(origins)} rows of arrow origins but {len(vectors)} rows of vectors")
    counts = [len(o) for o in origins]
    o = np.concatenate([np.asarray(a, dtype=np.float32).reshape(-1, 3) for a in origins])
    v = np.concatenate([np.asarray(a, dtype=np.float32).reshape(-1, 3) for a in vectors])
    return [
        _column(_ORIGINS, rr.components.Position3DBatch(o), counts),
        _column(_VECTORS, rr.components.Vector3DBatch(v), counts),
    ]


def scalars_column(values: np.ndarray) -> list[rr.ComponentColumn]:
    """``Scalars:scalars``: ``values`` (rows,) is one value per row, (rows, series) one value per series."""
    vals = np.asarray(values, dtype=np.float64)
    batch = rr.components.ScalarBatch(vals.reshape(-1))
    return [_column(_SCALARS, batch, None if vals.ndim == 1 else [vals.shape[1]] * len(vals))]


def text_log_columns(texts: Sequence[str], level: str) -> rr.ComponentColumnList:
    """``TextLog:text`` and ``TextLog:level``: one line per row, all at ``level``."""
    return rr.TextLog.columns(text=list(texts), level=[level] * len(texts))


def send(rec: rr.RecordingStream, entity: str, index: list[rr.TimeColumn], columns: Iterable[rr.ComponentColumn]) -> None:
    """One columnar send of ``entity``'s rows (one chunk in the file)."""
    rr.send_columns(entity, indexes=index, columns=columns, recording=rec)
