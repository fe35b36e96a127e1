"""Every step of a run streamed to Rerun: the recording file, the live viewer and the default layout.

The executive's tick loop owns one :class:`Recorder` per run and passes it to the skills as
their ``events`` sink (:class:`skills.pack.link.EventSinkLike`). Entity paths read like the robot
(``docs/recording.md`` lists them all)::

    world                          base frame of the arm (mm, +x along the guide exit, +z up)
    world/engine/<surface>         engine mock-up meshes (static)
    world/arm/section_01..12       the executive's estimate of the backbone, a tapered tube
    world/arm/frames               section tip frames (x red, y green, z blue)
    world/arm/tip, tip_trace       the tip now and where it has been
    world/truth/backbone, tip      the simulator's true shape (simulation only)
    world/plan/desired_path        the path to follow (static); world/plan/<name>: points()
    world/cameras/<cam>/image      pinhole model and image of each capture
    pack/spools/position           24 spool positions (mm, series spool_01..24), pack/cables/tension
                                   48 tensions (N); or pack/spool_07/position, pack/cable_13/tension
                                   with channel_entities=True
    pack/drum/feed_mm, pack/spindle/rpm, pack/state, pack/faults
    metrics/<name>                 drift_mm, tip_error_mm, clearance_mm, ... and scalar()
    plan/<name>/<series>           log_plan(): a whole plan's predicted values on ``plan_step``
    tree/status, tree/changes, tree/blackboard   behaviour tree state, on change only
    log                            log lines and faults (TextLog with levels)
    robot/description, mission/file   the robot and mission text (static)

Timelines: ``tick`` (sequence), ``sim_time`` (duration) and ``wall_time`` (timestamp).

Cost: a tick's data is copied into small buffers (a few microseconds); every
``flush_interval_s`` of wall time (0.1 s) the buffered ticks go out with one columnar
``rr.send_columns`` per entity and the file is flushed, so a run killed by SIGKILL leaves a
recording with every tick up to the last flush. Tree and blackboard are logged on change.
``bench/bench_recording.py`` measures the cost per tick.
"""

from __future__ import annotations

import math
import re
import socket
import threading
import time
import uuid
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any
from urllib.parse import urlparse

import numpy as np
import pyarrow as pa
import rerun as rr
import rerun.blueprint as rrb

from skills.models.insertion import ShapeEstimate, SpoolShapeEstimator
from skills.pack.protocol import N_CABLES, N_SPOOLS, CameraFrame, Telemetry, Truth
from skills.world.meshes import world_meshes

__all__ = [
    "Recorder",
    "RecordingError",
    "default_blueprint",
    "read_recording",
    "RecordingContents",
    "APPLICATION_ID",
    "DEFAULT_CAMERAS",
    "normalise_viewer_url",
]

APPLICATION_ID = "onwing"
DEFAULT_CAMERAS = ("left", "right")
FLUSH_INTERVAL_S = 0.1
FLUSH_CONFIRM_S = 0.002  # longest a periodic flush waits, on the tick thread, to confirm the previous batch
_TRACE_MIN_STEP_MM = 0.5
_TRACE_MAX_POINTS = 4000

_LEVELS = {
    "trace": "TRACE",
    "debug": "DEBUG",
    "info": "INFO",
    "warn": "WARN",
    "warning": "WARN",
    "error": "ERROR",
    "fault": "ERROR",
    "critical": "CRITICAL",
    "fatal": "CRITICAL",
}

_ARM_RGB = (235, 140, 40, 150)
_TRUTH_RGB = (60, 200, 90)
_PATH_RGB = (70, 130, 230)
_TRACE_RGB = (220, 60, 200)
_ENGINE_RGBA = (150, 155, 165, 110)
_PLAN_PALETTE = [(240, 200, 40), (40, 210, 220), (230, 80, 80), (160, 110, 240), (120, 220, 120), (250, 150, 180)]


class RecordingError(RuntimeError):
    """The recording could not be opened, written or streamed; the message says why and what to do."""


# ------------------------------------------------------------------ entity paths
def section_path(k: int) -> str:
    """Entity of section ``k`` (0-based) of the estimated arm: ``world/arm/section_01`` for k = 0."""
    return f"world/arm/section_{k + 1:02d}"


SPOOLS_ENTITY = "pack/spools/position"
CABLES_ENTITY = "pack/cables/tension"


def spool_path(i: int) -> str:
    """Entity of spool ``i`` (0-based, 2k first pair of section k): ``pack/spool_01/position`` for i = 0."""
    return f"pack/spool_{i + 1:02d}/position"


def cable_path(i: int) -> str:
    """Entity of cable ``i`` (0-based, 4k + j): ``pack/cable_01/tension`` for i = 0."""
    return f"pack/cable_{i + 1:02d}/tension"


_NAME_RE = re.compile(r"[^A-Za-z0-9_\-/]+")


def _clean_name(name: str, what: str) -> str:
    cleaned = _NAME_RE.sub("_", str(name).strip()).strip("/")
    cleaned = re.sub(r"/+", "/", cleaned)
    if not cleaned:
        raise ValueError(f"recording: {what} name {name!r} is empty; give a name such as 'cutter_path'")
    return cleaned


# ------------------------------------------------------------------ blueprint
def default_blueprint(cameras: Sequence[str] = DEFAULT_CAMERAS, *, channel_entities: bool = False) -> rrb.Blueprint:
    """The layout a recording opens with: engine and arm in 3-D, cameras, time series, tree and log.

    Args:
        cameras: camera names; each gets a 2-D view of ``world/cameras/<name>/image``.
        channel_entities: spools and cables are one entity each (``pack/spool_07/position``)
            rather than two entities of 24 and 48 series.
    """
    cables = [cable_path(i) for i in range(N_CABLES)] if channel_entities else [CABLES_ENTITY]
    spools = [spool_path(i) for i in range(N_SPOOLS)] if channel_entities else [SPOOLS_ENTITY]
    cams = [rrb.Spatial2DView(name=f"camera {c}", origin=f"world/cameras/{c}/image") for c in cameras]
    left = rrb.Vertical(
        rrb.Spatial3DView(
            name="Engine and arm",
            origin="world",
            # from above and behind the guide exit, looking along the insertion (+x)
            eye_controls=rrb.EyeControls3D(position=(-350.0, -420.0, 320.0), look_target=(450.0, 0.0, 0.0), eye_up=(0.0, 0.0, 1.0)),
        ),
        rrb.Horizontal(*cams) if cams else rrb.TextDocumentView(name="no cameras", origin="mission/file"),
        row_shares=[3, 1],
    )
    series = rrb.Vertical(
        rrb.TimeSeriesView(
            name="Drift and tip error (mm)",
            origin="metrics",
            contents=["metrics/drift_mm", "metrics/tip_error_mm"],
        ),
        rrb.TimeSeriesView(name="Clearance (mm)", origin="metrics", contents=["metrics/clearance_mm"]),
        rrb.Tabs(
            rrb.TimeSeriesView(name="Cable tensions (N)", origin="pack", contents=cables),
            rrb.TimeSeriesView(name="Spool positions (mm)", origin="pack", contents=spools),
            rrb.TimeSeriesView(
                name="Drum and spindle",
                origin="pack",
                contents=["pack/drum/feed_mm", "pack/spindle/rpm"],
            ),
            rrb.TimeSeriesView(name="All metrics", origin="metrics"),
            rrb.TimeSeriesView(name="Plans (per step)", origin="plan"),
        ),
        row_shares=[1, 1, 1],
    )
    text = rrb.Vertical(
        rrb.Tabs(
            rrb.TextDocumentView(name="Tree", origin="tree/status"),
            rrb.TextLogView(name="Tree changes", origin="tree/changes"),
            rrb.TextLogView(name="Blackboard", origin="tree/blackboard"),
            rrb.TextDocumentView(name="Mission", origin="mission/file"),
            rrb.TextDocumentView(name="Robot", origin="robot/description"),
        ),
        rrb.TextLogView(name="Log", origin="log"),
        row_shares=[1, 1],
    )
    return rrb.Blueprint(
        rrb.Horizontal(left, rrb.Vertical(series, text, row_shares=[3, 2]), column_shares=[3, 2]),
        rrb.TimePanel(timeline="sim_time", expanded=False, play_state="following"),
        rrb.SelectionPanel(expanded=False),
        rrb.BlueprintPanel(expanded=False),
        collapse_panels=False,
    )


# ------------------------------------------------------------------ arrow helpers
class _Column:
    """A ready-made component column (list array, one list per row) for ``rr.send_columns``."""

    __slots__ = ("_descriptor", "_array")

    def __init__(self, descriptor: Any, array: pa.Array) -> None:
        self._descriptor = descriptor
        self._array = array

    def component_descriptor(self) -> Any:
        return self._descriptor

    def as_arrow_array(self) -> pa.Array:
        return self._array


class _Index:
    """A ready-made time column (TimeColumnLike) for ``rr.send_columns``."""

    __slots__ = ("_name", "_array")

    def __init__(self, name: str, array: pa.Array) -> None:
        self._name = name
        self._array = array

    def timeline_name(self) -> str:
        return self._name

    def as_arrow_array(self) -> pa.Array:
        return self._array


def _descriptors() -> dict[str, Any]:
    zeros = np.zeros((2, 3))
    out: dict[str, Any] = {}
    for c in rr.LineStrips3D.columns(strips=[zeros], radii=[1.0]):
        out[c.component_descriptor().component] = (c.component_descriptor(), c.as_arrow_array().type.value_type)
    for c in rr.Arrows3D.columns(origins=zeros, vectors=zeros):
        out[c.component_descriptor().component] = (c.component_descriptor(), c.as_arrow_array().type.value_type)
    for c in rr.Points3D.columns(positions=zeros):
        out[c.component_descriptor().component] = (c.component_descriptor(), c.as_arrow_array().type.value_type)
    for c in rr.Scalars.columns(scalars=[1.0]):
        out[c.component_descriptor().component] = (c.component_descriptor(), c.as_arrow_array().type.value_type)
    return out


_DESC: dict[str, Any] | None = None


def _desc(name: str) -> tuple[Any, pa.DataType]:
    global _DESC
    if _DESC is None:
        _DESC = _descriptors()
    return _DESC[name]


def _vec3_array(values: np.ndarray, vec_type: pa.DataType) -> pa.Array:
    flat = pa.array(np.ascontiguousarray(values, dtype=np.float32).reshape(-1))
    return pa.FixedSizeListArray.from_arrays(flat, type=vec_type)


def _unit_offsets(n: int, per_row: int = 1) -> np.ndarray:
    return np.arange(n + 1, dtype=np.int32) * np.int32(per_row)


# ------------------------------------------------------------------ recorder
class Recorder:
    """Streams one run to a ``.rrd`` file (and optionally a live viewer) with the default blueprint.

    Args:
        path: the recording file (``runs/<mission>-<timestamp>.rrd``); parent folders are made.
        recording_name: shown in the viewer's recording list (e.g. the mission name).
        spawn_viewer: start a Rerun viewer on a free loopback port and stream to it too.
        connect_url: stream to a running viewer as well (``rerun+http://HOST:PORT/proxy``,
            or ``HOST:PORT``).
        cameras: camera names given their own 2-D view in the blueprint.
        flush_interval_s: wall time between flushes of buffered ticks to the file (<= 0.1 s).
        channel_entities: one entity per spool and per cable (``pack/spool_07/position``,
            ``pack/cable_13/tension``) instead of ``pack/spools/position`` (24 series) and
            ``pack/cables/tension`` (48 series); 72 more chunks per flush (see docs/recording.md).

    Raises:
        RecordingError: the file cannot be written, the viewer cannot be started or reached.
    """

    def __init__(
        self,
        path: str | Path,
        *,
        recording_name: str,
        spawn_viewer: bool = False,
        connect_url: str | None = None,
        cameras: Sequence[str] = DEFAULT_CAMERAS,
        flush_interval_s: float = FLUSH_INTERVAL_S,
        channel_entities: bool = False,
    ) -> None:
        if not 0.0 < flush_interval_s <= FLUSH_INTERVAL_S:
            raise ValueError(f"flush_interval_s = {flush_interval_s} out of range (0, {FLUSH_INTERVAL_S}] s")
        self.path = Path(path)
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            with open(self.path, "wb"):
                pass
        except OSError as exc:
            raise RecordingError(f"cannot write the recording {self.path}: {exc.strerror or exc} (choose a writable folder)") from None
        self.recording_name = recording_name
        self.flush_interval_s = float(flush_interval_s)
        self._cameras = list(dict.fromkeys(str(c) for c in cameras))
        self.channel_entities = bool(channel_entities)
        self._lock = threading.RLock()
        # Rerun's own batcher pushes whatever is logged directly (events, images) at least every 50 ms
        batcher = rr.ChunkBatcherConfig(flush_tick=0.05)
        self.rec = rr.RecordingStream(APPLICATION_ID, recording_id=uuid.uuid4(), send_properties=True, batcher_config=batcher)
        self.rec.set_log_time_enabled(False)  # we log our own wall_time timeline
        sinks: list[Any] = [rr.FileSink(self.path)]
        self.viewer_url: str | None = None
        try:
            if spawn_viewer:
                self.viewer_url = self._spawn_viewer()
                sinks.append(rr.GrpcSink(self.viewer_url))
            if connect_url:
                url = normalise_viewer_url(connect_url)
                _check_reachable(url)
                if url != self.viewer_url:
                    sinks.append(rr.GrpcSink(url))
                self.viewer_url = self.viewer_url or url
        except RecordingError:
            self.path.unlink(missing_ok=True)  # no half-made recording left behind
            raise
        self._network = len(sinks) > 1
        self._blocking_flush = True
        self.rec.set_sinks(*sinks, default_blueprint=default_blueprint(self._cameras, channel_entities=self.channel_entities))
        self.rec.send_recording_name(recording_name)
        self.rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        if not self.channel_entities:
            self.rec.log(SPOOLS_ENTITY, rr.SeriesLines(names=[f"spool_{i + 1:02d}" for i in range(N_SPOOLS)]), static=True)
            self.rec.log(CABLES_ENTITY, rr.SeriesLines(names=[f"cable_{i + 1:02d}" for i in range(N_CABLES)]), static=True)

        # per-run state
        self._arm: Any = None
        self._layout: list[tuple[int, int]] | None = None
        self._n_backbone = 0
        self._arc_mm: np.ndarray | None = None  # arc length of each backbone point from the base
        self._estimator: SpoolShapeEstimator | None = None  # the shape from telemetry (log_static sets it)
        self._feed_mm: float | None = None
        self.auto_estimate = True
        self._tick: int | None = None
        self._sim_ns = 0
        self._wall_ns = time.time_ns()
        self._last_flush = time.monotonic()
        self.ticks_logged = 0
        #: the last tick the file is known to hold (a SIGKILL after this keeps every tick up to it)
        self.last_flushed_tick: int | None = None
        self._sent_tick: int | None = None
        self._pending_tick: int | None = None  # sent, flush started, not yet confirmed
        self._flush_timeouts = 0
        self.images_logged: dict[str, int] = {}
        self.events_logged = 0
        self._closed = False
        # buffers of the ticks not yet sent: row index -> values
        self._rows_tick: list[int] = []
        self._rows_sim: list[int] = []
        self._rows_wall: list[int] = []
        # (row, backbone (N, 3) base frame, q or None, length behind the exit mm or None, exit rotation or None)
        self._est: list[tuple[int, ShapeEstimate]] = []
        self._truth: list[tuple[int, np.ndarray, np.ndarray, float | None]] = []
        self._contacts: str = ""
        # ticks whose shape is estimated from telemetry at the flush unless log_estimate() gave one
        self._auto_pending: list[tuple[int, Sequence[float], float]] = []
        self._tel: list[tuple[int, Sequence[float], Sequence[float], float, float]] = []
        self._scalars: dict[str, list[tuple[int, float]]] = {}
        self._bb_texts: list[tuple[int, str]] = []  # (row, "key = value") for tree/blackboard, sent with the batch
        self._trace: list[np.ndarray] = []
        self._trace_dirty = False
        # on-change state
        self._tree_nodes: dict[str, str] = {}
        self._tree_active: list[str] = []
        self._bb: dict[str, str] = {}
        self._pack_state: str | None = None
        self._pack_faults: set[str] = set()
        self._plan_colors: dict[str, tuple[int, int, int]] = {}
        # flushes buffered ticks when the tick loop stops ticking (paused, blocked) for longer than the interval
        self._stop = threading.Event()
        self._watchdog = threading.Thread(target=self._watch, name="recorder-flush", daemon=True)
        self._watchdog.start()

    # -------------------------------------------------------------- setup
    def _spawn_viewer(self) -> str:
        import os
        import sys

        if sys.platform.startswith("linux") and not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
            raise RecordingError(
                "no display for the live viewer (DISPLAY and WAYLAND_DISPLAY are unset); run headless and use `onwing replay` later"
            )
        with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
            s.bind(("127.0.0.1", 0))
            port = int(s.getsockname()[1])
        try:
            rr.spawn(port=port, connect=False, hide_welcome_screen=True, recording=self.rec)
        except Exception as exc:  # the bindings raise plain RuntimeError/OSError
            raise RecordingError(f"cannot start the Rerun viewer: {exc} (is a display available? run without --viewer)") from None
        url = f"rerun+http://127.0.0.1:{port}/proxy"
        _check_reachable(url, timeout_s=2.0)
        return url

    def __enter__(self) -> Recorder:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def log_static(
        self,
        arm: Any,
        world: Any = None,
        mission_text: str = "",
        robot_text: str = "",
        path_points_mm: np.ndarray | None = None,
    ) -> None:
        """Log what does not change during the run.

        Args:
            arm: the :class:`skills.models.arm.Arm` (radii of the tube, backbone layout, frames).
            world: a ``skills.world.World`` (its ``meshes()`` in the engine frame and
                ``engine_from_base``), or None.
            mission_text: the mission file's text.
            robot_text: the robot file's text (a summary of ``arm`` when empty).
            path_points_mm: the desired path (N, 3) in the base frame, or None.
        """
        from skills.models.kinematics import backbone_layout

        with self._lock:
            self._arm = arm
            idx, arc = backbone_layout(arm)
            self._n_backbone = len(idx)
            self._arc_mm = np.asarray(arc, dtype=float)
            self._estimator = SpoolShapeEstimator(arm)
            layout = []
            for k in range(arm.n_sections):
                members = np.flatnonzero(idx == k)
                start = max(int(members[0]) - 1, 0)
                layout.append((start, int(members[-1]) + 1))
            self._layout = layout
            radii = np.asarray(arm.section_outer_radii_mm, dtype=float)
            rec = self.rec
            for k in range(arm.n_sections):
                rec.log(section_path(k), rr.LineStrips3D.from_fields(radii=[radii[k]], colors=[_ARM_RGB]), static=True)
            rec.log(
                "world/arm/frames",
                rr.Arrows3D.from_fields(colors=[(230, 40, 40), (40, 200, 40), (40, 80, 240)] * arm.n_sections),
                static=True,
            )
            rec.log("world/arm/tip", rr.Points3D.from_fields(radii=[1.5], colors=[_ARM_RGB]), static=True)
            rec.log("world/truth/backbone", rr.LineStrips3D.from_fields(radii=[1.0], colors=[_TRUTH_RGB]), static=True)
            rec.log("world/truth/tip", rr.Points3D.from_fields(radii=[1.5], colors=[_TRUTH_RGB]), static=True)
            scale = float(radii.max()) * 2.5
            rec.log(
                "world/guide/exit",
                rr.Arrows3D(origins=np.zeros((3, 3)), vectors=np.eye(3) * scale, colors=[(230, 40, 40), (40, 200, 40), (40, 80, 240)]),
                static=True,
            )
            doc = robot_text.strip() or _robot_summary(arm)
            rec.log("robot/description", rr.TextDocument(_as_markdown(doc, "yaml"), media_type=rr.MediaType.MARKDOWN), static=True)
            if mission_text:
                rec.log("mission/file", rr.TextDocument(_as_markdown(mission_text, "yaml"), media_type=rr.MediaType.MARKDOWN), static=True)
            if path_points_mm is not None:
                self._log_plan_points("desired_path", np.asarray(path_points_mm, dtype=float), static=True, rgb=_PATH_RGB)
            if world is not None:
                self._log_world(world)

    def _log_world(self, world: Any) -> None:
        meshes = world_meshes(world)
        items: Iterable[tuple[str, Any]]
        if isinstance(meshes, Mapping):
            items = meshes.items()
        else:
            items = ((str(getattr(m, "metadata", {}).get("name", f"mesh_{i:02d}")), m) for i, m in enumerate(meshes))
        engine_from_base = getattr(world, "engine_from_base", None)
        if engine_from_base is not None:
            base_from_engine = np.linalg.inv(np.asarray(engine_from_base, dtype=float))
            self.rec.log(
                "world/engine",
                rr.Transform3D(translation=base_from_engine[:3, 3], mat3x3=base_from_engine[:3, :3]),
                static=True,
            )
        for name, mesh in items:
            v = np.asarray(mesh.vertices, dtype=np.float32)
            f = np.asarray(mesh.faces, dtype=np.uint32)
            normals = np.asarray(mesh.vertex_normals, dtype=np.float32)
            self.rec.log(
                f"world/engine/{_clean_name(name, 'mesh')}",
                rr.Mesh3D(vertex_positions=v, triangle_indices=f, vertex_normals=normals, albedo_factor=_ENGINE_RGBA),
                static=True,
            )

    # -------------------------------------------------------------- per tick
    def begin_tick(self, tick: int, sim_time_s: float) -> None:
        """Start tick ``tick`` at mission time ``sim_time_s``; flushes buffered ticks every ``flush_interval_s``."""
        if not math.isfinite(sim_time_s):
            raise ValueError(f"recording: sim_time_s = {sim_time_s} must be finite")
        with self._lock:
            if self._closed:
                raise RecordingError(f"recording {self.path} is closed; cannot begin tick {tick}")
            now = time.monotonic()
            if now - self._last_flush >= self.flush_interval_s:
                self._periodic_flush(between_ticks=True)
                self._last_flush = now
            self._tick = int(tick)
            self._sim_ns = int(round(sim_time_s * 1e9))
            self._wall_ns = time.time_ns()
            self._rows_tick.append(self._tick)
            self._rows_sim.append(self._sim_ns)
            self._rows_wall.append(self._wall_ns)
            self._scalars.setdefault("exec/sim_time_s", []).append((len(self._rows_tick) - 1, float(sim_time_s)))
            self.ticks_logged += 1

    def _row(self) -> int:
        if not self._rows_tick:
            raise RecordingError("recording: call begin_tick() before logging per-tick data")
        return len(self._rows_tick) - 1

    def log_telemetry(self, telemetry: Telemetry) -> None:
        """The pack's telemetry at this tick: spools, tensions, drum feed, spindle rpm; state and faults on change."""
        with self._lock:
            row = self._row()
            self._tel.append((row, telemetry.spool_pos_mm, telemetry.tension_n, telemetry.drum_feed_mm, telemetry.spindle_rpm))
            self._feed_mm = float(telemetry.drum_feed_mm)
            if self.auto_estimate and self._arm is not None:
                self._auto_pending.append((row, telemetry.spool_pos_mm, float(telemetry.drum_feed_mm)))
            if telemetry.state != self._pack_state:
                if self._pack_state is not None or telemetry.state != "ok":
                    level = "INFO" if telemetry.state == "ok" else ("WARN" if telemetry.state == "hold" else "ERROR")
                    self._text("log", f"pack state: {self._pack_state or '-'} -> {telemetry.state}", level)
                self._set_times()
                self.rec.log("pack/state", rr.TextLog(telemetry.state, level="INFO" if telemetry.state == "ok" else "WARN"))
                self._pack_state = telemetry.state
            faults = set(telemetry.faults)
            if faults != self._pack_faults:
                for f in sorted(faults - self._pack_faults):
                    self._text("log", f"pack fault: {f}", "ERROR")
                    self._text("pack/faults", f, "ERROR")
                for f in sorted(self._pack_faults - faults):
                    self._text("pack/faults", f"cleared: {f}", "INFO")
                self._pack_faults = faults

    def log_truth(self, truth: Truth) -> None:
        """The simulator's true shape (backbone, tip) at this tick; contacts on change."""
        with self._lock:
            row = self._row()
            bb = np.asarray(truth.backbone_mm, dtype=np.float32).reshape(-1, 3)
            tip = np.asarray(truth.tip_pose, dtype=np.float32).reshape(4, 4)[:3, 3]
            feed = getattr(truth, "feed_mm", None)
            behind = None if feed is None or self._arm is None else self._arm.total_length_mm - float(feed)
            self._truth.append((row, bb, tip, behind))
            contacts = getattr(truth, "contacts", None)
            text = ", ".join(str(c) for c in contacts) if contacts else ""
            if text != self._contacts:
                self._text("log", f"contact: {text}" if text else "contact cleared", "WARN" if text else "INFO")
                self._contacts = text

    def log_estimate(self, estimate: ShapeEstimate) -> None:
        """The executive's estimate of the arm's shape at this tick (:mod:`skills.models.insertion`).

        Replaces the estimate the recorder makes from this tick's telemetry.
        """
        with self._lock:
            row = self._row()
            if self._est and self._est[-1][0] == row:
                self._est.pop()
            self._est.append((row, estimate))

    def _estimate_from(self, spools_mm: Sequence[float], feed: float, row: int) -> None:
        """The shape the executive believes in, from the measured spools and feed (the insertion model)."""
        assert self._estimator is not None
        try:
            est = self._estimator.estimate(np.asarray(spools_mm, dtype=float), feed)
        except Exception as exc:  # noqa: BLE001 - a failed estimate must not stop the recording
            self.auto_estimate = False
            self._text("log", f"recording: no shape estimate from telemetry ({type(exc).__name__}: {exc})", "WARN")
            return
        self._est.append((row, est))

    def log_metrics(self, **scalars: float | None) -> None:
        """Named scalars at this tick (``drift_mm``, ``tip_error_mm``, ``clearance_mm``, ...) -> ``metrics/<name>``.

        None values are skipped.
        """
        with self._lock:
            row = self._row()
            for name, value in scalars.items():
                if value is None:
                    continue
                self._scalars.setdefault(f"metrics/{name}", []).append((row, float(value)))

    def log_tree(self, nodes: Mapping[str, str], active_path: Sequence[str], blackboard_changes: Mapping[str, Any]) -> None:
        """The behaviour tree's state; logs only what changed since the last call.

        Args:
            nodes: node path (``root/insert/uncoil``) -> status (SUCCESS, FAILURE, RUNNING, INVALID).
            active_path: the node paths from the root to the running leaf.
            blackboard_changes: blackboard key -> new value (shown as text).
        """
        with self._lock:
            known = self._tree_nodes
            changes = [(p, str(st)) for p, st in nodes.items() if known.get(p) != str(st)]
            active = list(active_path)
            bb = [(k, str(v)) for k, v in blackboard_changes.items() if self._bb.get(k) != str(v)]
            if not changes and active == self._tree_active and not bb:
                return
            self._set_times()
            for path, status in changes:
                level = "WARN" if status == "FAILURE" else "INFO"
                self.rec.log("tree/changes", rr.TextLog(f"{path}: {known.get(path) or '-'} -> {status}", level=level))
                known[path] = status
            if changes or active != self._tree_active:
                self._tree_active = active
                self.rec.log("tree/status", rr.TextDocument(self._tree_markdown(), media_type=rr.MediaType.MARKDOWN))
            row = len(self._rows_tick) - 1
            for key, text in bb:
                self._bb[key] = text
                if row >= 0:  # buffered with the tick's other data (one chunk per flush, not one log call each)
                    self._bb_texts.append((row, f"{key} = {text}"))
                else:
                    self.rec.log("tree/blackboard", rr.TextLog(f"{key} = {text}", level="DEBUG"))

    def _tree_markdown(self) -> str:
        """Every node in tree order (parents first, siblings as given), the active path marked."""
        paths = list(self._tree_nodes)
        known = set(paths)
        children: dict[str, list[str]] = {}
        roots = []
        for p in paths:
            parent = p.rsplit("/", 1)[0] if "/" in p else None
            if parent in known:
                children.setdefault(parent, []).append(p)
            else:
                roots.append(p)
        active = set(_active_paths(self._tree_active))
        lines = ["| node | status |", "|---|---|"]
        stack = list(reversed(roots))
        while stack:
            p = stack.pop()
            depth = p.count("/")
            name = p.rsplit("/", 1)[-1]
            shown = f"**{name}**" if p in active else name
            lines.append(f"| {'&nbsp;' * 4 * depth}{shown} | {self._tree_nodes[p]} |")
            stack.extend(reversed(children.get(p, [])))
        lines.append("")
        names = [a.rsplit("/", 1)[-1] for a in self._tree_active]
        lines.append("active: " + (" → ".join(names) or "-"))
        return "\n".join(lines)

    # -------------------------------------------------------------- EventSinkLike
    def event(self, level: str, text: str) -> None:
        """A log line (level: debug, info, warn, error; critical/fault also accepted)."""
        lv = _LEVELS.get(str(level).lower())
        if lv is None:
            lv, text = "INFO", f"[{level}] {text}"
        with self._lock:
            self._text("log", str(text), lv)
            self.events_logged += 1

    def image(self, camera: str, frame: CameraFrame) -> None:
        """A captured image with its camera's pose (base frame) and pinhole model."""
        cam = _clean_name(camera, "camera")
        n = frame.width * frame.height
        if len(frame.pixels) != n:
            raise ValueError(
                f"recording: camera {camera!r} frame has {len(frame.pixels)} bytes, expected {frame.width}x{frame.height} = {n}"
            )
        pose = np.asarray(frame.pose, dtype=float).reshape(4, 4)
        pixels = np.frombuffer(frame.pixels, dtype=np.uint8).reshape(frame.height, frame.width)
        with self._lock:
            self._set_times()
            base = f"world/cameras/{cam}"
            self.rec.log(base, rr.Transform3D(translation=pose[:3, 3], mat3x3=pose[:3, :3]))
            self.rec.log(
                f"{base}/image",
                rr.Pinhole(
                    image_from_camera=[[frame.fx, 0.0, frame.cx], [0.0, frame.fy, frame.cy], [0.0, 0.0, 1.0]],
                    width=frame.width,
                    height=frame.height,
                    camera_xyz=rr.ViewCoordinates.RDF,
                    image_plane_distance=8.0,
                ),
            )
            self.rec.log(f"{base}/image", rr.Image(pixels, color_model="L"))
            self.images_logged[cam] = self.images_logged.get(cam, 0) + 1
            if cam not in self._cameras:
                self._cameras.append(cam)
                self.rec.send_blueprint(
                    default_blueprint(self._cameras, channel_entities=self.channel_entities), make_active=False, make_default=True
                )

    def points(self, name: str, points_mm: np.ndarray, *, static: bool = False) -> None:
        """A named polyline / point set in the base frame -> ``world/plan/<name>`` (a plan, a cutter path, a profile)."""
        pts = np.asarray(points_mm, dtype=float)
        if pts.ndim != 2 or pts.shape[1] != 3:
            raise ValueError(f"recording: points {name!r} have shape {pts.shape}, expected (N, 3) mm")
        with self._lock:
            self._log_plan_points(_clean_name(name, "points"), pts, static=static)

    def scalar(self, name: str, value: float) -> None:
        """A named time series value at the current tick -> ``metrics/<name>``."""
        path = f"metrics/{_clean_name(name, 'scalar')}"
        with self._lock:
            if not self._rows_tick:
                self._set_times()
                self.rec.log(path, rr.Scalars(float(value)))
                return
            self._scalars.setdefault(path, []).append((self._row(), float(value)))

    def log_plan(self, name: str, **series: Sequence[float] | np.ndarray) -> None:
        """A whole plan known in advance, in one columnar send per series: ``plan/<name>/<series>``.

        Each series is one value per planned step, on the ``plan_step`` timeline (e.g. the drift,
        tip error and insertion a tip-following plan predicts, step by step). All series of one
        plan must have the same length.
        """
        plan = _clean_name(name, "plan")
        arrays = {k: np.asarray(v, dtype=np.float64).reshape(-1) for k, v in series.items()}
        lengths = {len(a) for a in arrays.values()}
        if len(lengths) > 1:
            raise ValueError(f"recording: plan {name!r} series have different lengths {sorted(lengths)}; give one value per step")
        if not arrays:
            return
        n = lengths.pop()
        steps = [_Index("plan_step", pa.array(np.arange(n, dtype=np.int64)))]
        desc, _t = _desc("Scalars:scalars")
        send: Any = rr.send_columns
        with self._lock:
            for key, values in arrays.items():
                col = _Column(desc, pa.ListArray.from_arrays(pa.array(_unit_offsets(n)), pa.array(values)))
                send(f"plan/{plan}/{_clean_name(key, 'series')}", indexes=steps, columns=[col], recording=self.rec)

    # -------------------------------------------------------------- flush / close
    def flush(self, timeout_s: float = 2.0) -> None:
        """Send every buffered tick and wait (at most ``timeout_s``) until the file holds it."""
        with self._lock:
            if self._closed:
                return
            self._send_buffered(between_ticks=False)
            if self._flush_sinks(wait_s=timeout_s):
                self.last_flushed_tick = self._sent_tick
            self._pending_tick = None
            self._last_flush = time.monotonic()

    def _watch(self) -> None:
        while not self._stop.wait(self.flush_interval_s / 2):
            with self._lock:
                if self._closed:
                    return
                if time.monotonic() - self._last_flush < self.flush_interval_s:
                    continue
                if self._has_buffered():
                    self._periodic_flush(between_ticks=False)
                    self._last_flush = time.monotonic()
                elif self._pending_tick is not None and self._flush_sinks(wait_s=FLUSH_CONFIRM_S):
                    self.last_flushed_tick = self._pending_tick
                    self._pending_tick = None

    def close(self) -> None:
        """Flush and finalise the file (and stop streaming). Safe to call twice."""
        self._stop.set()
        with self._lock:
            if self._closed:
                return
            self._send_buffered()
            if self._flush_sinks(final=True):
                self.last_flushed_tick = self._sent_tick
            self._closed = True
            self.rec.disconnect()

    # -------------------------------------------------------------- internals
    def _set_times(self) -> None:
        rec = self.rec
        if self._tick is not None:
            rec.set_time("tick", sequence=self._tick)
            rec.set_time("sim_time", duration=np.timedelta64(self._sim_ns, "ns"))
        rec.set_time("wall_time", timestamp=np.datetime64(time.time_ns() if self._tick is None else self._wall_ns, "ns"))

    def _text(self, entity: str, text: str, level: str) -> None:
        self._set_times()
        self.rec.log(entity, rr.TextLog(text, level=level))

    def _log_plan_points(self, name: str, pts: np.ndarray, *, static: bool, rgb: tuple[int, int, int] | None = None) -> None:
        if rgb is None:
            rgb = self._plan_colors.setdefault(name, _PLAN_PALETTE[len(self._plan_colors) % len(_PLAN_PALETTE)])
        if not static:
            self._set_times()
        path = f"world/plan/{name}"
        comps: list[Any] = [rr.Points3D(pts, radii=0.4, colors=[rgb])]
        if len(pts) >= 2:
            comps.append(rr.LineStrips3D([pts], radii=0.25, colors=[rgb]))
        self.rec.log(path, *comps, static=static)

    def _periodic_flush(self, between_ticks: bool) -> None:
        """Confirm the previous batch (it had a whole interval to reach the file), send the new one, start its flush.

        The tick thread never waits for the batch it has just sent: ``last_flushed_tick`` lags
        one interval (<= 0.1 s) behind what is already on its way to the file.
        """
        if self._pending_tick is not None and self._flush_sinks(wait_s=FLUSH_CONFIRM_S):
            self.last_flushed_tick = self._pending_tick
        self._send_buffered(between_ticks)
        self._flush_sinks(wait_s=0.0)
        self._pending_tick = self._sent_tick

    def _flush_sinks(self, final: bool = False, wait_s: float = 2.0) -> bool:
        """Push what was sent to the file (and viewer), waiting at most ``wait_s`` (0: only start it).

        Returns:
            True when the wait confirmed that everything sent so far is written.
        """
        wait = 10.0 if final else wait_s
        if self._network and not self._blocking_flush and not final:
            wait = 0.0  # a viewer that does not keep up: start flushes, never wait
        try:
            self.rec.flush(timeout_sec=wait)
        except RuntimeError:
            self._flush_timeouts += 1
            if self._network and self._blocking_flush and self._flush_timeouts >= 20:
                self._blocking_flush = False
                self._text("log", f"recording: the viewer at {self.viewer_url} is not keeping up; streaming without waiting", "WARN")
            return False
        if wait <= 0.0:
            return False
        self._flush_timeouts = 0
        return True

    def _has_buffered(self) -> bool:
        return bool(self._est or self._truth or self._tel or self._trace_dirty or self._bb_texts or any(self._scalars.values()))

    def _send_buffered(self, between_ticks: bool = True) -> None:
        n = len(self._rows_tick)
        if n == 0 or not (self._has_buffered() or self._auto_pending):
            return
        ticks = np.asarray(self._rows_tick, dtype=np.int64)
        sims = np.asarray(self._rows_sim, dtype=np.int64)
        walls = np.asarray(self._rows_wall, dtype=np.int64)
        cache: dict[tuple[int, ...] | None, list[_Index]] = {}

        def indexes(rows: list[int]) -> list[_Index]:
            key = None if len(rows) == n else tuple(rows)
            if key not in cache:
                r = slice(None) if key is None else np.asarray(rows, dtype=np.int64)
                cache[key] = [
                    _Index("tick", pa.array(ticks[r])),
                    _Index("sim_time", pa.array(sims[r], type=pa.duration("ns"))),
                    _Index("wall_time", pa.array(walls[r], type=pa.timestamp("ns"))),
                ]
            return cache[key]

        if self._auto_pending:
            given = {e[0] for e in self._est}
            keep = []
            for row, sp, feed in self._auto_pending:
                if row in given or not self.auto_estimate:
                    continue
                if not between_ticks and row == n - 1:
                    keep.append((0, sp, feed))  # the current tick may still get its log_estimate(): decide later
                else:
                    self._estimate_from(sp, feed, row)
            self._auto_pending = keep
            self._est.sort(key=lambda e: e[0])
        rec = self.rec
        send: Any = rr.send_columns  # our _Column/_Index are ComponentColumn/TimeColumn look-alikes
        scal_desc, _t = _desc("Scalars:scalars")
        strip_desc, strip_t = _desc("LineStrips3D:strips")

        def strips_column(bbs: list[np.ndarray]) -> _Column:
            """One strip per row; a row with fewer than 2 points gets none (nothing drawn at that tick)."""
            keep = [b for b in bbs if len(b) >= 2]
            per_row = np.zeros(len(bbs) + 1, dtype=np.int32)
            np.cumsum([1 if len(b) >= 2 else 0 for b in bbs], out=per_row[1:])
            offs = np.zeros(len(keep) + 1, dtype=np.int32)
            np.cumsum([len(b) for b in keep], out=offs[1:])
            values = np.concatenate(keep) if keep else np.zeros((0, 3), dtype=np.float32)
            strips = pa.ListArray.from_arrays(pa.array(offs), _vec3_array(values, strip_t.value_type), type=strip_t)
            return _Column(strip_desc, pa.ListArray.from_arrays(pa.array(per_row), strips))

        def send_scalars(path: str, rows: list[int], values: np.ndarray) -> None:
            col = _Column(
                scal_desc, pa.ListArray.from_arrays(pa.array(_unit_offsets(len(rows))), pa.array(np.asarray(values, dtype=np.float64)))
            )
            send(path, indexes=indexes(rows), columns=[col], recording=rec)

        # estimated arm: one tapered strip per section (only the part out of the guide), frames, tip, trace
        if self._est:
            rows = [e[0] for e in self._est]
            ests = [e[1] for e in self._est]
            bbs = [np.asarray(s.backbone_mm, dtype=np.float32) for s in ests]
            idx = indexes(rows)
            shown = [self._joined(s.exposed) for s in ests]
            assert self._layout is not None
            for k, (a, b) in enumerate(self._layout):
                segs = [bb[a:b][m[a:b]] for bb, m in zip(bbs, shown)]
                send(section_path(k), indexes=idx, columns=[strips_column(segs)], recording=rec)
            self._send_frames(idx, ests, shown)
            tips = np.stack([b[-1] for b in bbs])
            self._send_points("world/arm/tip", idx, tips)
            self._extend_trace(tips)
            self._est.clear()
        # the simulator's truth
        if self._truth:
            rows = [e[0] for e in self._truth]
            idx = indexes(rows)
            segs = []
            for _r, bb, _tip, behind in self._truth:
                mask = self._exposed(behind) if len(bb) == self._n_backbone else None
                segs.append(bb if mask is None else bb[mask])
            send("world/truth/backbone", indexes=idx, columns=[strips_column(segs)], recording=rec)
            self._send_points("world/truth/tip", idx, np.stack([e[2] for e in self._truth]))
            self._truth.clear()
        # telemetry: one entity per spool and per cable
        if self._tel:
            rows = [e[0] for e in self._tel]
            spools = np.asarray([e[1] for e in self._tel], dtype=np.float64)
            tensions = np.asarray([e[2] for e in self._tel], dtype=np.float64)
            idx = indexes(rows)
            m = len(rows)
            row_offs = pa.array(_unit_offsets(m))
            if not self.channel_entities:  # one chunk each: (rows, 24) and (rows, 48) series
                for path, series in ((SPOOLS_ENTITY, spools), (CABLES_ENTITY, tensions)):
                    offs = pa.array(_unit_offsets(m, series.shape[1]))
                    col = _Column(scal_desc, pa.ListArray.from_arrays(offs, pa.array(series.reshape(-1))))
                    send(path, indexes=idx, columns=[col], recording=rec)
            flat_s = pa.array(np.ascontiguousarray(spools.T).reshape(-1))
            flat_t = pa.array(np.ascontiguousarray(tensions.T).reshape(-1))
            for i in range(spools.shape[1] if self.channel_entities else 0):
                send(
                    spool_path(i),
                    indexes=idx,
                    columns=[_Column(scal_desc, pa.ListArray.from_arrays(row_offs, flat_s.slice(i * m, m)))],
                    recording=rec,
                )
            for i in range(tensions.shape[1] if self.channel_entities else 0):
                send(
                    cable_path(i),
                    indexes=idx,
                    columns=[_Column(scal_desc, pa.ListArray.from_arrays(row_offs, flat_t.slice(i * m, m)))],
                    recording=rec,
                )
            send_scalars("pack/drum/feed_mm", rows, np.array([e[3] for e in self._tel]))
            send_scalars("pack/spindle/rpm", rows, np.array([e[4] for e in self._tel]))
            self._tel.clear()
        for path, vals in self._scalars.items():
            if vals:
                send_scalars(path, [v[0] for v in vals], np.array([v[1] for v in vals]))
        self._scalars = {}
        if self._bb_texts:
            texts = [t for _r, t in self._bb_texts]
            cols = rr.TextLog.columns(text=texts, level=["DEBUG"] * len(texts))
            send("tree/blackboard", indexes=indexes([r for r, _t in self._bb_texts]), columns=cols, recording=rec)
            self._bb_texts = []
        if self._trace_dirty:
            self._set_times()
            rec.log("world/arm/tip_trace", rr.LineStrips3D([np.asarray(self._trace)], radii=0.3, colors=[_TRACE_RGB]))
            self._trace_dirty = False
        # every tick before the current one is complete; the current one is too when the flush
        # comes from begin_tick (before the next tick's row) rather than from the watchdog
        self._sent_tick = int(ticks[-1]) if between_ticks else int(ticks[-1]) - 1
        # keep the current tick's row: data logged later in this tick still needs its times
        del self._rows_tick[:-1], self._rows_sim[:-1], self._rows_wall[:-1]

    def _send_points(self, path: str, idx: list[_Index], pts: np.ndarray) -> None:
        desc, t = _desc("Points3D:positions")
        col = _Column(desc, pa.ListArray.from_arrays(pa.array(_unit_offsets(len(pts))), _vec3_array(pts, t)))
        send: Any = rr.send_columns
        send(path, indexes=idx, columns=[col], recording=self.rec)

    def _exposed(self, behind_mm: float | None) -> np.ndarray | None:
        """Mask of the backbone points out of the guide (None: all), with the base point of the exposed part."""
        if behind_mm is None or self._arc_mm is None:
            return None
        return self._joined(self._arc_mm >= behind_mm - 1e-6)

    @staticmethod
    def _joined(m: np.ndarray) -> np.ndarray:
        """A mask of the points out of the guide with the last point behind it, which joins the strip to the exit."""
        first = int(np.argmax(m)) if m.any() else len(m)
        if 0 < first < len(m):
            m = m.copy()
            m[first - 1] = True
        return m

    def _send_frames(self, idx: list[_Index], ests: list[ShapeEstimate], shown: list[np.ndarray]) -> None:
        """Section tip frames (x, y, z arrows) of the sections whose tip is out of the guide."""
        assert self._arm is not None and self._layout is not None
        arm = self._arm
        n_sec = arm.n_sections
        length = 1.2 * float(np.max(arm.section_outer_radii_mm))
        ends = np.array([b - 1 for (_a, b) in self._layout])
        all_o, all_v, counts = [], [], []
        for est, m in zip(ests, shown):
            frames = np.asarray(est.section_frames, dtype=float)
            axes = frames[:, :3, :3].transpose(0, 2, 1) * length  # (sections, axis, xyz)
            vis = m[ends] if len(m) else np.ones(n_sec, dtype=bool)
            all_o.append(np.repeat(frames[vis, :3, 3], 3, axis=0))
            all_v.append(axes[vis].reshape(-1, 3))
            counts.append(3 * int(vis.sum()))
        o_desc, vt = _desc("Arrows3D:origins")
        v_desc, _ = _desc("Arrows3D:vectors")
        per_row = np.zeros(len(counts) + 1, dtype=np.int32)
        np.cumsum(counts, out=per_row[1:])
        offs = pa.array(per_row)
        cols = [
            _Column(o_desc, pa.ListArray.from_arrays(offs, _vec3_array(np.concatenate(all_o), vt))),
            _Column(v_desc, pa.ListArray.from_arrays(offs, _vec3_array(np.concatenate(all_v), vt))),
        ]
        send: Any = rr.send_columns
        send("world/arm/frames", indexes=idx, columns=cols, recording=self.rec)

    def _extend_trace(self, tips: np.ndarray) -> None:
        for p in tips:
            if not self._trace or float(np.linalg.norm(p - self._trace[-1])) >= _TRACE_MIN_STEP_MM:
                self._trace.append(np.array(p, dtype=np.float32))
                self._trace_dirty = True
        if len(self._trace) > _TRACE_MAX_POINTS:
            self._trace = self._trace[::2] + ([self._trace[-1]] if len(self._trace) % 2 == 0 else [])


# ------------------------------------------------------------------ helpers
def _active_paths(active: Sequence[str]) -> list[str]:
    """Node paths of an active path given as names from the root (``[main, t_fail]``) or as paths."""
    if all(b.startswith(a + "/") for a, b in zip(active, active[1:], strict=False)):
        return list(active)
    out, acc = [], ""
    for name in active:
        acc = f"{acc}/{name}" if acc else name
        out.append(acc)
    return out


def _as_markdown(text: str, lang: str) -> str:
    return f"```{lang}\n{text.rstrip()}\n```\n"


def _robot_summary(arm: Any) -> str:
    lines = [f"name: {getattr(arm, 'name', 'arm')}", f"total_length_mm: {arm.total_length_mm:g}", "sections:"]
    for sec in arm.sections:
        lines.append(
            f"  - {{index: {sec.index + 1}, stage: {sec.stage}, length_mm: {sec.length_mm:g}, outer_diameter_mm: {sec.outer_diameter_mm:g}}}"
        )
    return "\n".join(lines)


def normalise_viewer_url(url: str) -> str:
    """``HOST:PORT`` -> ``rerun+http://HOST:PORT/proxy``; a ``rerun://``/``rerun+http(s)://`` URL is checked.

    Raises:
        RecordingError: the URL is not one the viewer accepts.
    """
    u = url.strip()
    if "://" not in u:
        u = f"rerun+http://{u}/proxy"
    p = urlparse(u)
    if p.scheme not in ("rerun", "rerun+http", "rerun+https") or not p.hostname or not p.port:
        raise RecordingError(f"viewer URL {url!r} is not valid (use rerun+http://HOST:PORT/proxy or HOST:PORT)")
    if p.path in ("", "/"):
        u = u.rstrip("/") + "/proxy"
    return u


def _check_reachable(url: str, timeout_s: float = 1.0) -> None:
    p = urlparse(url)
    try:
        with socket.create_connection((p.hostname, p.port), timeout=timeout_s):
            pass
    except OSError as exc:
        raise RecordingError(
            f"no Rerun viewer at {url}: {exc.strerror or exc} (start one with `rerun --port {p.port}` or drop --connect-viewer)"
        ) from None


class RecordingContents:
    """What a recording holds, read back from the file (for tests, ``onwing replay --summary``)."""

    def __init__(self, path: Path) -> None:
        import warnings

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
