"""The Recorder: one run streamed to a ``.rrd`` file (and a live viewer), tick by tick.

It owns the Rerun stream and its sinks, the public ``log_*`` API the tick loop calls and the
``EventSinkLike`` methods the skills call (``event``, ``image``, ``points``, ``scalar``), the
buffer of ticks not yet sent (:class:`executive.recording.batch.TickBatch`), and when they go
out: every ``flush_interval_s`` of wall time (0.1 s), from ``begin_tick`` or from a watchdog
thread when the loop stops ticking, followed by a flush of the file so a run killed by SIGKILL
leaves every tick up to :attr:`Recorder.last_flushed_tick`. What it keeps of the per-tick data
is its :class:`~executive.recording.thinning.RecordPolicy` (every tick, or what changes:
:mod:`executive.recording.thinning`). ``docs/recording.md`` says what every entity holds and
what it costs.
"""

from __future__ import annotations

import math
import threading
import time
import uuid
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import rerun as rr

from executive.recording.arm_display import ArmDisplay, TipTrace
from executive.recording.batch import TelemetryRow, TickBatch, TruthRow, send_batch
from executive.recording.blueprint import DEFAULT_CAMERAS, default_blueprint
from executive.recording.columns import scalars_column, send
from executive.recording.entities import APPLICATION_ID, LEVELS, RecordingError, clean_name
from executive.recording.scene import PLAN_PALETTE, TRACE_RGB, log_frame_and_series, log_plan_points, log_static_scene
from executive.recording.thinning import FULL, RecordPolicy, Thinner
from executive.recording.treeview import TreeGraph, tree_markdown
from executive.recording.viewer import check_reachable, normalise_viewer_url, start_viewer
from skills.models.arm import Arm
from skills.models.insertion import ShapeEstimate, SpoolShapeEstimator
from skills.pack.protocol import CameraFrame, Telemetry, Truth
from skills.world.model import World

FLUSH_INTERVAL_S = 0.1
FLUSH_CONFIRM_S = 0.002  # longest a periodic flush waits, on the tick thread, to confirm the previous batch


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
        policy: what to keep of the per-tick data (default every tick; ``onwing run`` records
            :data:`~executive.recording.thinning.DEFAULT`, what changes).
        tree_paths: the mission tree's node paths, parents first, when known before the run:
            the default layout then fits the tree's graph view to it from the start (otherwise
            the layout is sent again when the tree is first logged, which a viewer opening the
            file may not use).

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
        policy: RecordPolicy = FULL,
        tree_paths: Sequence[str] = (),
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
        self.policy = policy
        self._thinner = Thinner(policy)
        self._lock = threading.RLock()
        self._graph: TreeGraph | None = TreeGraph(list(tree_paths)) if tree_paths else None
        self._graph_logged = False
        # Rerun's own batcher pushes whatever is logged directly (events, images) at least every 50 ms
        batcher = rr.ChunkBatcherConfig(flush_tick=0.05)
        self.rec = rr.RecordingStream(APPLICATION_ID, recording_id=uuid.uuid4(), send_properties=True, batcher_config=batcher)
        self.rec.set_log_time_enabled(False)  # we log our own wall_time timeline
        self.viewer_url: str | None = None
        self._open_sinks(spawn_viewer, connect_url)
        self._blocking_flush = True
        self.rec.send_recording_name(recording_name)
        log_frame_and_series(self.rec, channel_entities=self.channel_entities)

        # the arm (log_static sets them)
        self._display: ArmDisplay | None = None
        self._estimator: SpoolShapeEstimator | None = None  # the shape from telemetry
        self.auto_estimate = True
        # the current tick
        self._tick: int | None = None
        self._sim_ns = 0
        self._wall_ns = time.time_ns()
        # flushing
        self._last_flush = time.monotonic()
        self.ticks_logged = 0
        #: the last tick the file is known to hold (a SIGKILL after this keeps every tick up to it)
        self.last_flushed_tick: int | None = None
        self._sent_tick: int | None = None
        self._pending_tick: int | None = None  # sent, flush started, not yet confirmed
        self._flush_timeouts = 0
        self._closed = False
        self.images_logged: dict[str, int] = {}
        self.events_logged = 0
        # the ticks not yet sent, and where the tip has been
        self._batch = TickBatch()
        self._trace = TipTrace()
        # on-change state
        self._contacts = ""
        self._tree_nodes: dict[str, str] = {}
        self._tree_active: list[str] = []
        self._bb: dict[str, str] = {}
        self._bb_logged_ns: dict[str, int] = {}  # when each entry was last logged (mission time, ns)
        self._bb_waiting: dict[str, str] = {}  # changes not logged yet (the policy's blackboard_every_s)
        self._pack_state: str | None = None
        self._pack_faults: set[str] = set()
        self._plan_colors: dict[str, tuple[int, int, int]] = {}
        # flushes buffered ticks when the tick loop stops ticking (paused, blocked) for longer than the interval
        self._stop = threading.Event()
        self._watchdog = threading.Thread(target=self._watch, name="recorder-flush", daemon=True)
        self._watchdog.start()

    # -------------------------------------------------------------- setup
    def _open_sinks(self, spawn_viewer: bool, connect_url: str | None) -> None:
        """The file, and the viewers asked for; the default blueprint goes to each. No file is left on error."""
        sinks: list[Any] = [rr.FileSink(self.path)]
        try:
            if spawn_viewer:
                self.viewer_url = start_viewer(self.rec)
                sinks.append(rr.GrpcSink(self.viewer_url))
            if connect_url:
                url = normalise_viewer_url(connect_url)
                check_reachable(url)
                if url != self.viewer_url:
                    sinks.append(rr.GrpcSink(url))
                self.viewer_url = self.viewer_url or url
        except RecordingError:
            self.path.unlink(missing_ok=True)  # no half-made recording left behind
            raise
        self._network = len(sinks) > 1
        bounds = self._graph.bounds if self._graph is not None else None
        self.rec.set_sinks(
            *sinks, default_blueprint=default_blueprint(self._cameras, channel_entities=self.channel_entities, tree_bounds=bounds)
        )

    def __enter__(self) -> Recorder:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def log_static(
        self,
        arm: Arm,
        world: World | None = None,
        mission_text: str = "",
        robot_text: str = "",
        path_points_mm: np.ndarray | None = None,
    ) -> None:
        """Log what does not change during the run.

        Args:
            arm: the robot (radii of the tube, backbone layout, frames; the shape estimate from telemetry).
            world: the engine mock-up (its meshes, ``skills.world.meshes.world_meshes``, in the
                engine frame placed by ``engine_from_base``), or None.
            mission_text: the mission file's text.
            robot_text: the robot file's text (a summary of ``arm`` when empty).
            path_points_mm: the desired path (N, 3) in the base frame, or None.
        """
        with self._lock:
            self._display = ArmDisplay(arm)
            self._estimator = SpoolShapeEstimator(arm)
            log_static_scene(
                self.rec, arm, self._display, world, mission_text=mission_text, robot_text=robot_text, path_points_mm=path_points_mm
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
            row = self._batch.add_tick(self._tick, self._sim_ns, self._wall_ns)
            self._batch.scalars.setdefault("exec/sim_time_s", []).append((row, float(sim_time_s)))
            self.ticks_logged += 1

    def _row(self) -> int:
        if not self._batch.ticks:
            raise RecordingError("recording: call begin_tick() before logging per-tick data")
        return self._batch.current_row

    def log_telemetry(self, telemetry: Telemetry) -> None:
        """The pack's telemetry at this tick: spools, tensions, drum feed, spindle rpm; state and faults on change."""
        with self._lock:
            row = self._row()
            self._batch.telemetry.append(
                TelemetryRow(row, telemetry.spool_pos_mm, telemetry.tension_n, telemetry.drum_feed_mm, telemetry.spindle_rpm)
            )
            if self.auto_estimate and self._display is not None:
                self._batch.auto_pending.append((row, telemetry.spool_pos_mm, float(telemetry.drum_feed_mm)))
            self._log_pack_state(telemetry)

    def _log_pack_state(self, telemetry: Telemetry) -> None:
        """``pack/state`` and ``pack/faults`` (and a ``log`` line each) when they change."""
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
            behind = None if self._display is None else self._display.behind_mm(truth.feed_mm)
            self._batch.truths.append(TruthRow(row, bb, tip, behind))
            text = ", ".join(str(c) for c in truth.contacts)
            if text != self._contacts:
                self._text("log", f"contact: {text}" if text else "contact cleared", "WARN" if text else "INFO")
                self._contacts = text

    def log_estimate(self, estimate: ShapeEstimate) -> None:
        """The executive's estimate of the arm's shape at this tick (:mod:`skills.models.insertion`).

        Replaces the estimate the recorder makes from this tick's telemetry.

        Raises:
            RecordingError: before ``log_static`` (the arm is needed to draw it) or ``begin_tick``.
        """
        with self._lock:
            if self._display is None:
                raise RecordingError("recording: call log_static() with the arm before log_estimate()")
            self._batch.set_estimate(self._row(), estimate)

    def _estimate_from(self, spools_mm: Sequence[float], feed: float, row: int) -> None:
        """The shape the executive believes in, from the measured spools and feed (the insertion model)."""
        assert self._estimator is not None
        try:
            est = self._estimator.estimate(np.asarray(spools_mm, dtype=float), feed)
        except Exception as exc:  # noqa: BLE001 - a failed estimate must not stop the recording
            self.auto_estimate = False
            self._text("log", f"recording: no shape estimate from telemetry ({type(exc).__name__}: {exc})", "WARN")
            return
        self._batch.estimates.append((row, est))

    def log_metrics(self, **scalars: float | None) -> None:
        """Named scalars at this tick (``drift_mm``, ``tip_error_mm``, ``clearance_mm``, ...) -> ``metrics/<name>``.

        None values are skipped.
        """
        with self._lock:
            row = self._row()
            for name, value in scalars.items():
                if value is None:
                    continue
                self._batch.scalars.setdefault(f"metrics/{name}", []).append((row, float(value)))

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
            if not changes and active == self._tree_active and not bb and not self._bb_waiting:
                return
            self._set_times()
            for path, status in changes:
                level = "WARN" if status == "FAILURE" else "INFO"
                self.rec.log("tree/changes", rr.TextLog(f"{path}: {known.get(path) or '-'} -> {status}", level=level))
                known[path] = status
            if changes or active != self._tree_active:
                self._tree_active = active
                self.rec.log("tree/status", rr.TextDocument(tree_markdown(known, active), media_type=rr.MediaType.MARKDOWN))
                self._log_graph(known, active)
            self._log_blackboard(bb, transition=bool(changes))

    def _log_graph(self, nodes: Mapping[str, str], active: Sequence[str]) -> None:
        """``tree/graph``: the tree's nodes laid out as a tree (static edges), coloured by status now."""
        if self._graph is None or not self._graph.covers(nodes):
            known = self._graph is not None
            self._graph, self._graph_logged = TreeGraph(list(nodes)), False
            if known:  # a tree other than the one given: fit the view to it
                self._send_blueprint()
        if not self._graph_logged:
            self.rec.log("tree/graph", self._graph.edges(), static=True)
            self._graph_logged = True
        self.rec.log("tree/graph", self._graph.nodes(nodes, active))

    def _log_blackboard(self, bb: Sequence[tuple[str, str]], transition: bool) -> None:
        """``tree/blackboard``: ``key = value`` for each change, each entry at most every ``blackboard_every_s``
        (its newest value waits; a tree transition logs every waiting one)."""
        every_ns = int(self.policy.blackboard_every_s * 1e9)
        due: list[tuple[str, str]] = []
        for key, text in bb:
            self._bb[key] = text
            last = self._bb_logged_ns.get(key)
            if every_ns > 0 and not transition and last is not None and self._sim_ns - last < every_ns:
                self._bb_waiting[key] = text
            else:
                self._bb_waiting.pop(key, None)
                due.append((key, text))
        for key, text in list(self._bb_waiting.items()):
            if transition or self._sim_ns - self._bb_logged_ns.get(key, 0) >= every_ns:
                del self._bb_waiting[key]
                due.append((key, text))
        row = self._batch.current_row
        for key, text in due:
            self._bb_logged_ns[key] = self._sim_ns
            if row >= 0:  # buffered with the tick's other data (one chunk per flush, not one log call each)
                self._batch.blackboard.append((row, f"{key} = {text}"))
            else:
                self.rec.log("tree/blackboard", rr.TextLog(f"{key} = {text}", level="DEBUG"))

    # -------------------------------------------------------------- EventSinkLike
    def event(self, level: str, text: str) -> None:
        """A log line (level: debug, info, warn, error; critical/fault also accepted)."""
        lv = LEVELS.get(str(level).lower())
        if lv is None:
            lv, text = "INFO", f"[{level}] {text}"
        with self._lock:
            self._text("log", str(text), lv)
            self.events_logged += 1

    def image(self, camera: str, frame: CameraFrame) -> None:
        """A captured image with its camera's pose (base frame) and pinhole model."""
        cam = clean_name(camera, "camera")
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
            self._thinner.note_capture(self._sim_ns)
            if cam not in self._cameras:
                self._cameras.append(cam)
                self._send_blueprint()

    def _send_blueprint(self) -> None:
        """The default layout again, for the cameras and the tree known now."""
        bounds = self._graph.bounds if self._graph is not None else None
        bp = default_blueprint(self._cameras, channel_entities=self.channel_entities, tree_bounds=bounds)
        self.rec.send_blueprint(bp, make_active=True, make_default=True)

    def points(self, name: str, points_mm: np.ndarray, *, static: bool = False) -> None:
        """A named polyline / point set in the base frame -> ``world/plan/<name>`` (a plan, a cutter path, a profile)."""
        pts = np.asarray(points_mm, dtype=float)
        if pts.ndim != 2 or pts.shape[1] != 3:
            raise ValueError(f"recording: points {name!r} have shape {pts.shape}, expected (N, 3) mm")
        clean = clean_name(name, "points")
        with self._lock:
            rgb = self._plan_colors.setdefault(clean, PLAN_PALETTE[len(self._plan_colors) % len(PLAN_PALETTE)])
            if not static:
                self._set_times()
            log_plan_points(self.rec, clean, pts, static=static, rgb=rgb)

    def scalar(self, name: str, value: float) -> None:
        """A named time series value at the current tick -> ``metrics/<name>``."""
        path = f"metrics/{clean_name(name, 'scalar')}"
        with self._lock:
            if not self._batch.ticks:
                self._set_times()
                self.rec.log(path, rr.Scalars(float(value)))
                return
            self._batch.scalars.setdefault(path, []).append((self._row(), float(value)))

    def log_plan(self, name: str, **series: Sequence[float] | np.ndarray) -> None:
        """A whole plan known in advance, in one columnar send per series: ``plan/<name>/<series>``.

        Each series is one value per planned step, on the ``plan_step`` timeline (e.g. the drift,
        tip error and insertion a tip-following plan predicts, step by step). All series of one
        plan must have the same length.
        """
        plan = clean_name(name, "plan")
        arrays = {k: np.asarray(v, dtype=np.float64).reshape(-1) for k, v in series.items()}
        lengths = {len(a) for a in arrays.values()}
        if len(lengths) > 1:
            raise ValueError(f"recording: plan {name!r} series have different lengths {sorted(lengths)}; give one value per step")
        if not arrays:
            return
        steps = [rr.TimeColumn("plan_step", sequence=np.arange(lengths.pop(), dtype=np.int64))]
        with self._lock:
            for key, values in arrays.items():
                send(self.rec, f"plan/{plan}/{clean_name(key, 'series')}", steps, scalars_column(values))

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
        """The watchdog thread: flushes what is buffered when no tick has flushed it for an interval."""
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
            if self._bb_waiting:
                self._log_blackboard([], transition=True)  # the newest value of every entry that waited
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
        return self._batch.has_data() or self._trace.dirty

    def _send_buffered(self, between_ticks: bool = True) -> None:
        """Send the buffered ticks (the estimates from telemetry made first) and the tip trace if it grew.

        Args:
            between_ticks: called before the next tick's row (from ``begin_tick``): the current
                tick is complete. False (watchdog, ``flush``): the current tick may still get
                data, and its estimate from telemetry waits for a ``log_estimate``.
        """
        batch = self._batch
        if not batch.ticks or not (self._has_buffered() or batch.auto_pending):
            return
        self._thin(batch)
        self._estimate_pending(between_ticks)
        thin = not self.policy.every_tick
        tips = send_batch(
            self.rec,
            batch,
            self._display,
            channel_entities=self.channel_entities,
            sections=self._thinner.section_rows if thin else None,
            truth_points=self._thinner.truth_points if thin else None,
        )
        if tips is not None:
            self._trace.extend(tips)
        if self._trace.dirty:
            # only the new part, joined to the last: the blueprint shows the trace from the start up to the cursor
            new = self._trace.take_new()
            if len(new) >= 2:
                self._set_times()
                self.rec.log("world/arm/tip_trace", rr.LineStrips3D([new], radii=0.3, colors=[TRACE_RGB]))
        # every tick before the current one is complete; the current one is too when the flush
        # comes from begin_tick (before the next tick's row) rather than from the watchdog
        self._sent_tick = batch.ticks[-1] if between_ticks else batch.ticks[-1] - 1
        batch.keep_current_row()

    def _thin(self, batch: TickBatch) -> None:
        """Drop the buffered rows the policy does not keep (before any shape is estimated for them)."""
        if self.policy.every_tick:
            return
        arm_keep, scalar_keep = self._thinner.telemetry(batch.telemetry, batch.sim_ns)
        no_arm = {t.row for t, k in zip(batch.telemetry, arm_keep) if not k}
        rpm_at = {t.row: float(t.spindle_rpm) for t in batch.telemetry}
        batch.telemetry = [t for t, k in zip(batch.telemetry, scalar_keep) if k]
        if no_arm:
            batch.auto_pending = [a for a in batch.auto_pending if a[0] not in no_arm]
            batch.estimates = [e for e in batch.estimates if e[0] not in no_arm]
        arm_rows = {a[0] for a in batch.auto_pending} | {e[0] for e in batch.estimates}
        if batch.truths:
            keep = self._thinner.truth(batch.truths, batch.sim_ns, arm_rows, rpm_at)
            batch.truths = [t for t, k in zip(batch.truths, keep) if k]

    def _estimate_pending(self, between_ticks: bool) -> None:
        """Estimate the shape of each buffered telemetry row that no ``log_estimate`` gave a shape."""
        batch = self._batch
        if not batch.auto_pending:
            return
        given = {row for row, _e in batch.estimates}
        current = batch.current_row
        keep = []
        for row, spools, feed in batch.auto_pending:
            if row in given or not self.auto_estimate:
                continue
            if not between_ticks and row == current:
                keep.append((0, spools, feed))  # the current tick may still get its log_estimate(): decide later (row 0 after the send)
            else:
                self._estimate_from(spools, feed, row)
        batch.auto_pending = keep
        batch.estimates.sort(key=lambda e: e[0])
