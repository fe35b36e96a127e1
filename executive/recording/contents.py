"""A recording read back from its ``.rrd`` file: entities, columns, rows by timeline (tests, ``onwing replay``).

rerun-sdk 0.41 has no ``rerun.dataframe``; the chunks are read with ``rerun.chunk.RrdReader``.
"""

from __future__ import annotations

import warnings
from pathlib import Path
from typing import Any

import pyarrow as pa

from executive.recording.entities import RecordingError


class RecordingContents:
    """What a recording holds, read back from the file (for tests, ``onwing replay --summary``)."""

    def __init__(self, path: Path) -> None:
        from rerun.chunk import RrdReader

        self.path = path
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            reader = RrdReader(path)
        #: False for a file whose writer was killed before it wrote the footer (still readable)
        self.has_footer = not any("no footer" in str(w.message) for w in caught)
        self.n_blueprints = len(reader.blueprints())
        self.recordings = reader.recordings()
        self.static: dict[str, list[pa.RecordBatch]] = {}
        self.temporal: dict[str, list[pa.RecordBatch]] = {}
        for chunk in reader.stream():
            target = self.static if chunk.is_static else self.temporal
            target.setdefault(chunk.entity_path, []).append(chunk.to_record_batch())

    @property
    def entities(self) -> set[str]:
        """Every entity path (with its leading ``/``) that has data."""
        return set(self.static) | set(self.temporal)

    def column(self, entity: str, column: str) -> list[Any]:
        """All values of ``column`` (e.g. ``tick``, ``Scalars:scalars``, ``TextLog:text``) of an entity, in row order."""
        entity = entity if entity.startswith("/") else f"/{entity}"
        out: list[Any] = []
        for rb in self.static.get(entity, []) + self.temporal.get(entity, []):
            if column in rb.schema.names:
                out.extend(rb.column(column).to_pylist())
        return out

    def rows(self, entity: str, column: str, *, sort_by: str = "tick") -> list[tuple[Any, Any]]:
        """(time on ``sort_by``, value) pairs of an entity's ``column``, sorted by that timeline.

        Times: ``tick`` as int, ``sim_time`` and ``wall_time`` as int nanoseconds.
        """
        entity = entity if entity.startswith("/") else f"/{entity}"
        pairs: list[tuple[Any, Any]] = []
        for rb in self.temporal.get(entity, []):
            if column in rb.schema.names and sort_by in rb.schema.names:
                times = rb.column(sort_by)
                if pa.types.is_timestamp(times.type) or pa.types.is_duration(times.type):
                    times = times.cast(pa.int64())
                pairs.extend(zip(times.to_pylist(), rb.column(column).to_pylist()))
        return sorted(pairs, key=lambda p: (p[0] is None, p[0]))

    def ticks(self) -> list[int]:
        """The distinct ticks logged, sorted."""
        return sorted({t for t, _v in self.rows("exec/sim_time_s", "Scalars:scalars")})


def read_recording(path: str | Path) -> RecordingContents:
    """Read a ``.rrd`` file back (also one left by a killed run, without its footer).

    Raises:
        RecordingError: the file is missing or is not a Rerun recording.
    """
    p = Path(path)
    if not p.is_file():
        raise RecordingError(f"recording {p} does not exist (runs are saved as runs/<mission>-<timestamp>.rrd)")
    try:
        return RecordingContents(p)
    except (ValueError, OSError, RuntimeError) as exc:
        raise RecordingError(f"{p} is not a readable Rerun recording: {exc}") from None
