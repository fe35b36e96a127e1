"""The ticks buffered between two flushes, and how a flush sends them: one columnar send per entity.

A tick's data is copied into a :class:`TickBatch` (tens of microseconds); :func:`send_batch`
turns each entity's rows into columns (:mod:`executive.recording.columns`) and sends them on
the ``tick``, ``sim_time`` and ``wall_time`` timelines. The recorder decides when (every
``flush_interval_s``) and under its lock.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
import rerun as rr

from executive.recording.arm_display import ArmDisplay
from executive.recording.columns import (
    TimeIndex,
    arrows_columns,
    points_column,
    scalars_column,
    send,
    strips_column,
    strips_columns,
    text_log_columns,
)
from executive.recording.entities import CABLES_ENTITY, SPOOLS_ENTITY, RecordingError, cable_path, section_path, spool_path
from skills.models.insertion import ShapeEstimate


@dataclass
class TelemetryRow:
    """What the recording keeps of one telemetry frame."""

    row: int
    spools_mm: Sequence[float]
    tensions_n: Sequence[float]
    feed_mm: float
    spindle_rpm: float


@dataclass
class TruthRow:
    """What the recording keeps of one truth frame: the backbone (N, 3), the tip (3,), the length behind the exit."""

    row: int
    backbone_mm: np.ndarray
    tip_mm: np.ndarray
    behind_mm: float | None


@dataclass
class TickBatch:
    """The ticks not yet sent: their times, and every entity's rows (``row`` indexes ``ticks``)."""

    ticks: list[int] = field(default_factory=list)
    sim_ns: list[int] = field(default_factory=list)
    wall_ns: list[int] = field(default_factory=list)
    estimates: list[tuple[int, ShapeEstimate]] = field(default_factory=list)
    truths: list[TruthRow] = field(default_factory=list)
    telemetry: list[TelemetryRow] = field(default_factory=list)
    #: telemetry rows whose shape is estimated at the flush unless log_estimate() gave one: (row, spools, feed)
    auto_pending: list[tuple[int, Sequence[float], float]] = field(default_factory=list)
    #: entity -> (row, value): metrics, scalar(), exec/sim_time_s
    scalars: dict[str, list[tuple[int, float]]] = field(default_factory=dict)
    #: (row, "key = value") for tree/blackboard
    blackboard: list[tuple[int, str]] = field(default_factory=list)

    def add_tick(self, tick: int, sim_ns: int, wall_ns: int) -> int:
        """Start a row for tick ``tick``; returns its index."""
        self.ticks.append(tick)
        self.sim_ns.append(sim_ns)
        self.wall_ns.append(wall_ns)
        return len(self.ticks) - 1

    @property
    def current_row(self) -> int:
        """The row of the tick being logged; -1 before the first tick."""
        return len(self.ticks) - 1

    def has_data(self) -> bool:
        """True when any entity has rows to send."""
        return bool(self.estimates or self.truths or self.telemetry or self.blackboard or any(self.scalars.values()))

    def set_estimate(self, row: int, estimate: ShapeEstimate) -> None:
        """The shape at ``row``, replacing one already given for that row."""
        if self.estimates and self.estimates[-1][0] == row:
            self.estimates.pop()
        self.estimates.append((row, estimate))

    def keep_current_row(self) -> None:
        """After a send: drop the rows sent, keeping the current tick's (data logged later in it needs its times)."""
        del self.ticks[:-1], self.sim_ns[:-1], self.wall_ns[:-1]


#: which rows of a section's strips to send (section index, its strips row by row) -> a mask; None: all
SectionFilter = Callable[[int, Sequence[np.ndarray]], Sequence[bool]]
#: the points of the true backbone to draw (all of them when None)
TruthPoints = Callable[[np.ndarray], np.ndarray]


def send_batch(
    rec: rr.RecordingStream,
    batch: TickBatch,
    display: ArmDisplay | None,
    *,
    channel_entities: bool,
    sections: SectionFilter | None = None,
    truth_points: TruthPoints | None = None,
) -> np.ndarray | None:
    """Send every entity's buffered rows as columns and clear them (the times stay: see ``keep_current_row``).

    Args:
        rec: the recording stream.
        batch: the buffered ticks.
        display: how the arm is drawn (from ``log_static``); needed when there are shape estimates.
        channel_entities: one entity per spool and per cable instead of two entities of many series.
        sections: which rows of each section to send (a section that has not moved since it was
            last sent is not sent again: :meth:`executive.recording.thinning.Thinner.section_rows`).
        truth_points: the points of each true backbone to draw (:meth:`~executive.recording.thinning.Thinner.truth_points`).

    Returns:
        The estimated tips (rows, 3) sent, for the tip trace; None when no estimate was buffered.

    Raises:
        RecordingError: shape estimates were buffered before ``log_static`` gave the arm.
    """
    index = TimeIndex(batch.ticks, batch.sim_ns, batch.wall_ns)
    tips = None
    if batch.estimates:
        if display is None:
            raise RecordingError("recording: shape estimates need the arm; call log_static() first")
        tips = _send_estimates(rec, index, batch.estimates, display, sections)
        batch.estimates.clear()
    if batch.truths:
        _send_truth(rec, index, batch.truths, display, truth_points)
        batch.truths.clear()
    if batch.telemetry:
        _send_telemetry(rec, index, batch.telemetry, channel_entities)
        batch.telemetry.clear()
    for path, values in batch.scalars.items():
        if values:
            send(rec, path, index.columns([r for r, _v in values]), scalars_column(np.array([v for _r, v in values])))
    batch.scalars = {}
    if batch.blackboard:
        rows = [r for r, _t in batch.blackboard]
        send(rec, "tree/blackboard", index.columns(rows), text_log_columns([t for _r, t in batch.blackboard], "DEBUG"))
        batch.blackboard = []
    return tips


def _send_estimates(
    rec: rr.RecordingStream,
    index: TimeIndex,
    estimates: list[tuple[int, ShapeEstimate]],
    display: ArmDisplay,
    sections: SectionFilter | None = None,
) -> np.ndarray:
    """The estimated arm: one tapered strip per section (only the part out of the guide), tip frames, tip."""
    rows = [r for r, _e in estimates]
    at = index.columns(rows)
    shapes = [e for _r, e in estimates]
    shown = display.shown(shapes)
    per_section = display.section_strips(shapes, shown)
    if sections is None:
        for k, cols in enumerate(strips_columns(per_section)):
            send(rec, section_path(k), at, cols)
    else:  # only the rows where the section moved
        for k, strips in enumerate(per_section):
            keep = sections(k, strips)
            if any(keep):
                send(
                    rec,
                    section_path(k),
                    index.columns([r for r, m in zip(rows, keep) if m]),
                    strips_column([s for s, m in zip(strips, keep) if m]),
                )
    send(rec, "world/arm/frames", at, arrows_columns(*display.frame_arrows(shapes, shown)))
    tips = np.stack([np.asarray(e.backbone_mm[-1], dtype=np.float32) for e in shapes])
    send(rec, "world/arm/tip", at, points_column(tips))
    return tips


def _send_truth(
    rec: rr.RecordingStream, index: TimeIndex, truths: list[TruthRow], display: ArmDisplay | None, points: TruthPoints | None = None
) -> None:
    """The simulator's true backbone (the part out of the guide when the arm is known) and tip."""
    at = index.columns([t.row for t in truths])
    strips = [t.backbone_mm if display is None else display.truth_strip(t.backbone_mm, t.behind_mm) for t in truths]
    if points is not None:
        strips = [points(s) for s in strips]
    send(rec, "world/truth/backbone", at, strips_column(strips))
    send(rec, "world/truth/tip", at, points_column(np.stack([t.tip_mm for t in truths])))


def _send_telemetry(rec: rr.RecordingStream, index: TimeIndex, telemetry: list[TelemetryRow], channel_entities: bool) -> None:
    """Spools and tensions (two entities of 24 and 48 series, or one entity each), drum feed, spindle speed."""
    at = index.columns([t.row for t in telemetry])
    spools = np.asarray([t.spools_mm for t in telemetry], dtype=np.float64)
    tensions = np.asarray([t.tensions_n for t in telemetry], dtype=np.float64)
    if channel_entities:
        for i in range(spools.shape[1]):
            send(rec, spool_path(i), at, scalars_column(spools[:, i]))
        for i in range(tensions.shape[1]):
            send(rec, cable_path(i), at, scalars_column(tensions[:, i]))
    else:  # one chunk each: (rows, 24) and (rows, 48) series
        send(rec, SPOOLS_ENTITY, at, scalars_column(spools))
        send(rec, CABLES_ENTITY, at, scalars_column(tensions))
    send(rec, "pack/drum/feed_mm", at, scalars_column(np.array([t.feed_mm for t in telemetry])))
    send(rec, "pack/spindle/rpm", at, scalars_column(np.array([t.spindle_rpm for t in telemetry])))
