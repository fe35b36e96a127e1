"""The Rerun recorder: what a run's recording holds, read back from the .rrd file."""

from __future__ import annotations

import numpy as np
import pytest

from executive.recording import (
    CABLES_ENTITY,
    SPOOLS_ENTITY,
    Recorder,
    RecordingError,
    cable_path,
    normalise_viewer_url,
    read_recording,
    section_path,
    spool_path,
)
from skills.models import insertion
from skills.models.arm import Arm
from tests.support.recordings import frame, lifted, run_fake_mission, telemetry


def test_recording_holds_every_entity_tick_and_capture(arm: Arm, tmp_path) -> None:
    n = 23
    rec = run_fake_mission(arm, tmp_path / "runs" / "fake-20260101T000000.rrd", n)
    assert rec.ticks_logged == n
    c = read_recording(rec.path)
    assert c.n_blueprints == 1  # the default blueprint is saved in the file
    want = (
        {f"/{section_path(k)}" for k in range(12)}
        | {f"/{SPOOLS_ENTITY}", f"/{CABLES_ENTITY}"}
        | {
            "/world/arm/frames",
            "/world/arm/tip",
            "/world/arm/tip_trace",
            "/world/truth/backbone",
            "/world/truth/tip",
            "/world/plan/desired_path",
            "/world/plan/cutter_path",
            "/world/engine",
            "/world/engine/annulus/inner",
            "/world/engine/ipc_r1/00",
            "/world/guide/exit",
            "/world/cameras/left",
            "/world/cameras/left/image",
            "/world/cameras/right/image",
            "/pack/drum/feed_mm",
            "/pack/spindle/rpm",
            "/metrics/drift_mm",
            "/metrics/tip_error_mm",
            "/metrics/clearance_mm",
            "/metrics/insertion_mm",
            "/metrics/depth_mm",
            "/tree/status",
            "/tree/changes",
            "/tree/blackboard",
            "/log",
            "/robot/description",
            "/mission/file",
        }
    )
    assert want <= c.entities, sorted(want - c.entities)
    assert "/metrics/unused" not in c.entities
    # every tick, in order, on both timelines
    assert c.ticks() == list(range(n))
    for entity in (section_path(0), section_path(11), SPOOLS_ENTITY, CABLES_ENTITY, "metrics/drift_mm", "world/truth/backbone"):
        ticks = [t for t, _v in c.rows(entity, entity_component(entity))]
        assert ticks == list(range(n)), entity
    sims = [t for t, _v in c.rows("exec/sim_time_s", "Scalars:scalars", sort_by="sim_time")]
    assert len(sims) == n and sims[-1] == round(0.02 * (n - 1) * 1e9)
    # values survive: spool 7 (index 6) at the last tick, tension of cable 13; series named spool_01..
    assert c.rows(SPOOLS_ENTITY, "Scalars:scalars")[-1][1][6] == pytest.approx(0.01 * (n - 1) + 6)
    assert c.rows(CABLES_ENTITY, "Scalars:scalars")[0][1][12] == pytest.approx(5.0 + 1.2)
    assert len(c.rows(CABLES_ENTITY, "Scalars:scalars")[0][1]) == 48
    assert c.column(SPOOLS_ENTITY, "SeriesLines:names")[0][6] == "spool_07"
    # the tapered tube: section radii static, 41 points per section strip
    assert c.column(section_path(0), "LineStrips3D:radii")[0] == [pytest.approx(20.0)]
    assert c.column(section_path(11), "LineStrips3D:radii")[0] == [pytest.approx(6.5)]
    strip = c.rows(section_path(11), "LineStrips3D:strips")[-1][1][0]
    assert len(strip) == 41
    bb_last = insertion.placed_shape(arm, np.full((12, 2), 0.001 * (n - 1)), arm.total_length_mm).backbone_mm
    assert np.allclose(strip[-1], bb_last[-1], atol=1e-3)
    assert len(c.rows("world/arm/frames", "Arrows3D:vectors")[-1][1]) == 36
    # images for each capture, with their pinhole models
    assert len(c.rows("world/cameras/left/image", "Image:buffer")) == 2
    assert len(c.rows("world/cameras/right/image", "Image:buffer")) == 2
    assert len(c.rows("world/cameras/left/image", "Pinhole:image_from_camera")) == 2
    assert rec.images_logged == {"left": 2, "right": 2}


def entity_component(entity: str) -> str:
    if entity.startswith("world/arm/section") or entity.startswith("world/truth"):
        return "LineStrips3D:strips"
    return "Scalars:scalars"


@pytest.mark.parametrize("outcome", ["SUCCESS", "FAILURE"])
def test_tree_state_matches_the_outcome(arm: Arm, tmp_path, outcome: str) -> None:
    n = 12
    rec = run_fake_mission(arm, tmp_path / "r.rrd", n, outcome=outcome, captures=1)
    c = read_recording(rec.path)
    changes = [t for _tick, t in c.rows("tree/changes", "TextLog:text")]
    flat = [x for row in changes for x in row]
    # logged on change only: mission RUNNING then outcome; uncoil RUNNING, SUCCESS; inspect INVALID, RUNNING, outcome
    assert flat.count("mission: - -> RUNNING") == 1
    assert set(flat[-2:]) == {f"mission: RUNNING -> {outcome}", f"mission/inspect: RUNNING -> {outcome}"}
    assert len(flat) == 7
    levels = [x for _t, row in c.rows("tree/changes", "TextLog:level") for x in row]
    assert levels.count("WARN") == (2 if outcome == "FAILURE" else 0)
    status_docs = c.rows("tree/status", "TextDocument:text")
    last_doc = status_docs[-1][1][0]
    assert f"| mission | {outcome} |" in last_doc
    assert last_doc.index("mission |") < last_doc.index("uncoil |") < last_doc.index("inspect |")  # tree order
    # the blackboard: one row per distinct value, not per tick
    bb_rows = [x for _t, row in c.rows("tree/blackboard", "TextLog:text") for x in row]
    assert bb_rows == [f"insertion_mm = {0.5 * k:.1f}" for k in range((n - 1) // 5 + 1)]
    log = [x for _t, row in c.rows("log", "TextLog:text") for x in row]
    assert log[-1] == f"mission {outcome.lower()}"


def test_faults_and_levels_reach_the_log(arm: Arm, tmp_path) -> None:
    rec = Recorder(tmp_path / "f.rrd", recording_name="faults")
    rec.log_static(arm)
    rec.event("info", "before the first tick")
    rec.begin_tick(0, 0.0)
    rec.log_telemetry(telemetry(0))
    rec.begin_tick(1, 0.02)
    rec.log_telemetry(telemetry(1, state="fault", faults=["cable 13 over tension: 61.0 N > 60.0 N"]))
    rec.begin_tick(2, 0.04)
    rec.log_telemetry(telemetry(2, state="fault", faults=["cable 13 over tension: 61.0 N > 60.0 N"]))  # unchanged: not repeated
    rec.event("warn", "clearance low")
    rec.event("banana", "odd level")
    rec.close()
    c = read_recording(rec.path)
    rows = c.rows("log", "TextLog:text", sort_by="wall_time")
    texts = [x for _t, r in rows for x in r]
    levels = [x for _t, r in c.rows("log", "TextLog:level", sort_by="wall_time") for x in r]
    assert texts == [
        "before the first tick",
        "pack state: ok -> fault",
        "pack fault: cable 13 over tension: 61.0 N > 60.0 N",
        "clearance low",
        "[banana] odd level",
    ]
    assert levels == ["INFO", "ERROR", "ERROR", "WARN", "INFO"]
    assert [x for _t, r in c.rows("pack/faults", "TextLog:level") for x in r] == ["ERROR"]


def test_static_points_and_bad_input(arm: Arm, tmp_path) -> None:
    rec = Recorder(tmp_path / "p.rrd", recording_name="p")
    with pytest.raises(RecordingError, match="begin_tick"):
        rec.log_metrics(drift_mm=1.0)
    rec.points("blade profile/before", np.zeros((5, 3)), static=True)
    with pytest.raises(ValueError, match=r"expected \(N, 3\)"):
        rec.points("x", np.zeros((5, 2)))
    bad = frame("left", 1)
    bad.width = 10
    with pytest.raises(ValueError, match="expected 10x48"):
        rec.image("left", bad)
    rec.close()
    rec.close()  # twice is fine
    with pytest.raises(RecordingError, match="closed"):
        rec.begin_tick(0, 0.0)
    c = read_recording(rec.path)
    assert "/world/plan/blade_profile/before" in c.static


def test_errors_say_what_to_do(tmp_path) -> None:
    with pytest.raises(RecordingError, match="does not exist"):
        read_recording(tmp_path / "missing.rrd")
    (tmp_path / "junk.rrd").write_bytes(b"not a recording")
    with pytest.raises(RecordingError, match="not a readable Rerun recording"):
        read_recording(tmp_path / "junk.rrd")
    assert normalise_viewer_url("127.0.0.1:9876") == "rerun+http://127.0.0.1:9876/proxy"
    assert normalise_viewer_url("rerun+http://localhost:9877/proxy") == "rerun+http://localhost:9877/proxy"
    with pytest.raises(RecordingError, match="not valid"):
        normalise_viewer_url("http://127.0.0.1:9876")
    from tests.support.ports import free_port

    with pytest.raises(RecordingError, match="no Rerun viewer at"):
        Recorder(tmp_path / "c.rrd", recording_name="c", connect_url=f"127.0.0.1:{free_port()}")
    assert not (tmp_path / "c.rrd").exists()
    (tmp_path / "blocker").write_text("a file, not a folder")
    with pytest.raises(RecordingError, match="cannot write the recording"):
        Recorder(tmp_path / "blocker" / "x.rrd", recording_name="c")


_CHILD = r"""
import sys, time
import numpy as np
from executive.recording import Recorder
from skills.models.arm import Arm
from skills.models import insertion
arm = Arm.default()
rec = Recorder(sys.argv[1], recording_name="killed")
rec.log_static(arm)
est = insertion.placed_shape(arm, np.zeros((12, 2)), arm.total_length_mm)
i = 0
while True:
    rec.begin_tick(i, 0.02 * i)
    rec.log_estimate(est)
    rec.log_metrics(drift_mm=0.01 * i)
    print(i, rec.last_flushed_tick, flush=True)
    i += 1
    time.sleep(0.01)
"""


def test_a_killed_run_leaves_every_flushed_tick(tmp_path) -> None:
    import os
    import signal
    import subprocess
    import sys
    import threading

    path = tmp_path / "killed.rrd"
    proc = subprocess.Popen([sys.executable, "-c", _CHILD, str(path)], stdout=subprocess.PIPE, text=True, cwd=os.getcwd())
    seen: list[tuple[int, int | None]] = []
    done = threading.Event()

    def reader() -> None:
        assert proc.stdout is not None
        for line in proc.stdout:
            tick, flushed = line.split()
            seen.append((int(tick), None if flushed == "None" else int(flushed)))
            if seen[-1][1] is not None and seen[-1][1] >= 20:
                done.set()
                return

    t = threading.Thread(target=reader, daemon=True)
    t.start()
    try:
        assert done.wait(timeout=60), f"the child did not reach 20 flushed ticks: {seen[-3:]}"
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=10)
        if proc.stdout is not None:
            proc.stdout.close()
    assert proc.returncode == -signal.SIGKILL
    flushed = seen[-1][1]
    assert flushed is not None
    c = read_recording(path)
    ticks = c.ticks()
    # every tick up to the last flushed one, in order, none missing (later ones may be there too)
    assert ticks[: flushed + 1] == list(range(flushed + 1))
    drift = [t for t, _v in c.rows("metrics/drift_mm", "Scalars:scalars")]
    assert drift[: flushed + 1] == list(range(flushed + 1))
    assert len(c.rows(section_path(5), "LineStrips3D:strips")) >= flushed + 1


def test_the_estimate_from_telemetry_shows_only_the_arm_out_of_the_guide(arm: Arm, tmp_path) -> None:
    from skills.models.insertion import exposed_backbone

    feed = 500.0
    behind = arm.total_length_mm - feed
    ends = np.cumsum(arm.section_lengths_mm)
    q = np.zeros((12, 2))
    q[ends > behind] = [0.05, -0.03]  # only the sections out of the guide are bent
    spools = insertion.spools_for(arm, q, feed).tolist()
    rec = Recorder(tmp_path / "e.rrd", recording_name="e")
    rec.log_static(arm)
    rec.begin_tick(0, 0.0)
    rec.log_telemetry(telemetry(0, feed_mm=feed, spools=spools))
    rec.close()
    c = read_recording(rec.path)
    hidden = [k for k in range(12) if ends[k] <= behind]
    assert hidden, "the test needs sections behind the exit"
    for k in range(12):
        strips = c.rows(section_path(k), "LineStrips3D:strips")[0][1]
        assert (len(strips) == 0) == (k in hidden), k
    pts, _radii, _sec = exposed_backbone(arm, q, feed)
    tip = c.rows("world/arm/tip", "Points3D:positions")[0][1][0]
    assert np.allclose(tip, pts[-1], atol=1e-2)
    last = c.rows(section_path(11), "LineStrips3D:strips")[0][1][0]
    assert np.allclose(last[-1], pts[-1], atol=1e-2)
    assert np.all(np.asarray(last)[:, 0] >= -1e-3)  # nothing drawn behind the exit
    n_frames = len(c.rows("world/arm/frames", "Arrows3D:vectors")[0][1])
    assert n_frames == 3 * (12 - len(hidden))


def test_no_live_viewer_without_a_display(tmp_path, monkeypatch: pytest.MonkeyPatch) -> None:
    import sys

    monkeypatch.setattr(sys, "platform", "linux")
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    with pytest.raises(RecordingError, match="no display for the live viewer"):
        Recorder(tmp_path / "v.rrd", recording_name="v", spawn_viewer=True)


def test_streams_to_a_running_viewer_and_still_writes_the_file(arm: Arm, tmp_path) -> None:
    import shutil
    import socket
    import subprocess
    import time

    from tests.support.ports import free_port

    exe = shutil.which("rerun")
    if exe is None:
        pytest.skip("the rerun CLI is not on PATH")
    port = free_port()
    srv = subprocess.Popen(
        [exe, "--serve-grpc", "--port", str(port), "--bind", "127.0.0.1"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
    )
    try:
        deadline = time.monotonic() + 30
        while True:
            try:
                socket.create_connection(("127.0.0.1", port), timeout=0.2).close()
                break
            except OSError:
                assert time.monotonic() < deadline, "the rerun gRPC server did not start"
                time.sleep(0.1)
        rec = Recorder(tmp_path / "g.rrd", recording_name="g", connect_url=f"127.0.0.1:{port}")
        assert rec.viewer_url == f"rerun+http://127.0.0.1:{port}/proxy"
        rec.log_static(arm)
        for i in range(10):
            rec.begin_tick(i, 0.02 * i)
            rec.log_metrics(drift_mm=0.1 * i)
            time.sleep(0.012)
        rec.close()
        assert rec._blocking_flush, "the viewer did not keep up with 10 ticks"
    finally:
        srv.terminate()
        try:
            srv.wait(timeout=10)
        except subprocess.TimeoutExpired:
            srv.kill()
            srv.wait(timeout=10)
    assert read_recording(rec.path).ticks() == list(range(10))


def test_one_entity_per_spool_and_cable_on_request(arm: Arm, tmp_path) -> None:
    n = 8
    rec = run_fake_mission(arm, tmp_path / "ch.rrd", n, captures=0, channel_entities=True)
    c = read_recording(rec.path)
    assert {f"/{spool_path(i)}" for i in range(24)} | {f"/{cable_path(i)}" for i in range(48)} <= c.entities
    assert f"/{SPOOLS_ENTITY}" not in c.entities
    assert [t for t, _v in c.rows(spool_path(6), "Scalars:scalars")] == list(range(n))
    assert c.rows(spool_path(6), "Scalars:scalars")[-1][1] == [pytest.approx(0.01 * (n - 1) + 6)]
    assert c.rows(cable_path(12), "Scalars:scalars")[0][1] == [pytest.approx(5.0 + 1.2)]


def test_a_plan_known_in_advance_is_sent_as_columns(tmp_path) -> None:
    rec = Recorder(tmp_path / "plan.rrd", recording_name="plan")
    drift = np.linspace(0.0, 1.5, 40)
    rec.log_plan("tip_follow", drift_mm=drift, insertion_mm=np.arange(40) * 2.0)
    with pytest.raises(ValueError, match="different lengths"):
        rec.log_plan("bad", a=[1.0, 2.0], b=[1.0])
    rec.close()
    c = read_recording(rec.path)
    rows = c.rows("plan/tip_follow/drift_mm", "Scalars:scalars", sort_by="plan_step")
    assert [s for s, _v in rows] == list(range(40))
    assert np.allclose([v[0] for _s, v in rows], drift)
    assert len(c.temporal["/plan/tip_follow/drift_mm"]) == 1  # one chunk for the whole plan
    assert c.rows("plan/tip_follow/insertion_mm", "Scalars:scalars", sort_by="plan_step")[-1][1] == [78.0]


def test_buffered_ticks_are_flushed_while_the_loop_does_not_tick(arm: Arm, tmp_path) -> None:
    import time

    rec = Recorder(tmp_path / "w.rrd", recording_name="w", flush_interval_s=0.05)
    rec.log_static(arm)
    for i in range(3):
        rec.begin_tick(i, 0.02 * i)
        rec.log_metrics(drift_mm=0.1 * i)
    deadline = time.monotonic() + 5.0
    while rec.last_flushed_tick is None or rec.last_flushed_tick < 1:
        assert time.monotonic() < deadline, "the watchdog did not flush the paused run"
        time.sleep(0.01)
    # the current tick's row survives a flush in the middle of the tick
    rec.log_metrics(tip_error_mm=0.5)
    rec.close()
    c = read_recording(rec.path)
    assert c.ticks() == [0, 1, 2]
    assert [t for t, _v in c.rows("metrics/tip_error_mm", "Scalars:scalars")] == [2]
    assert [t for t, _v in c.rows("metrics/drift_mm", "Scalars:scalars")] == [0, 1, 2]


def test_a_flush_in_the_middle_of_a_tick_does_not_double_the_estimate(arm: Arm, tmp_path) -> None:
    rec = Recorder(tmp_path / "m.rrd", recording_name="m")
    rec.log_static(arm)
    for i in range(3):
        rec.begin_tick(i, 0.02 * i)
        rec.log_telemetry(telemetry(i, feed_mm=arm.total_length_mm))
        with rec._lock:  # what the watchdog does when a tick takes longer than the flush interval
            rec._send_buffered(between_ticks=False)
        rec.log_estimate(lifted(arm, 5.0 * i))
    rec.begin_tick(3, 0.06)
    rec.log_telemetry(telemetry(3, feed_mm=arm.total_length_mm))  # no explicit estimate: made from telemetry
    rec.close()
    c = read_recording(rec.path)
    rows = c.rows(section_path(11), "LineStrips3D:strips")
    assert [t for t, _v in rows] == [0, 1, 2, 3]
    z0 = lifted(arm, 0.0).backbone_mm[-1][2]
    assert [round(v[0][-1][2] - z0, 3) for _t, v in rows[:3]] == [0.0, 5.0, 10.0]  # the explicit estimates


def test_the_column_builders_round_trip_through_a_file(tmp_path) -> None:
    import uuid

    import rerun as rr

    from executive.recording.columns import (
        TimeIndex,
        arrows_columns,
        points_column,
        scalars_column,
        send,
        strips_column,
        strips_columns,
    )

    path = tmp_path / "cols.rrd"
    stream = rr.RecordingStream("onwing-test", recording_id=uuid.uuid4())
    stream.set_sinks(rr.FileSink(path))
    index = TimeIndex([10, 11, 12, 13], [0, 20_000_000, 40_000_000, 60_000_000], [1_700_000_000_000_000_000 + k for k in range(4)])
    assert len(index) == 4
    assert index.columns([0, 2]) is index.columns([0, 2])  # entities at the same rows share the time columns
    a, b = np.arange(9.0).reshape(3, 3), np.arange(12.0).reshape(4, 3) + 100.0
    # rows of different lengths, and a row with one point: no strip at that tick (an empty batch)
    send(stream, "strips", index.columns(), strips_column([a, b, a[:1], a + 1.0]))
    send(stream, "same_length", index.columns([1, 3]), strips_column([a, a + 2.0]))
    # several entities converted together: two of the common length (one with an empty row), one of mixed
    # lengths, one of another length, one with no strip at all
    sections = [[a, a + 1.0, a + 2.0, a + 3.0], [b, a, b + 1.0, b], [a + 10.0, a[:1], a + 11.0, a + 12.0], [b] * 4, [a[:1]] * 4]
    for k, cols in enumerate(strips_columns(sections)):
        send(stream, f"section_{k}", index.columns(), cols)
    send(stream, "arrows", index.columns([0, 1]), arrows_columns([a[:2], np.zeros((0, 3))], [a[1:], np.zeros((0, 3))]))
    send(stream, "tips", index.columns([1, 2]), points_column(np.array([[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]])))
    send(stream, "one", index.columns([0, 3]), scalars_column(np.array([0.5, 1.5])))
    send(stream, "many", index.columns([2]), scalars_column(np.arange(5.0).reshape(1, 5)))
    stream.flush(timeout_sec=5.0)
    stream.disconnect()
    c = read_recording(path)
    strips = c.rows("strips", "LineStrips3D:strips")
    assert [t for t, _v in strips] == [10, 11, 12, 13]
    assert [len(v) for _t, v in strips] == [1, 1, 0, 1]
    np.testing.assert_allclose(strips[1][1][0], b)
    np.testing.assert_allclose(strips[3][1][0], a + 1.0)
    same = c.rows("same_length", "LineStrips3D:strips")
    assert [t for t, _v in same] == [11, 13]
    np.testing.assert_allclose(same[1][1][0], a + 2.0)
    sims = [t for t, _v in c.rows("same_length", "LineStrips3D:strips", sort_by="sim_time")]
    walls = [t for t, _v in c.rows("same_length", "LineStrips3D:strips", sort_by="wall_time")]
    assert sims == [20_000_000, 60_000_000] and walls == [1_700_000_000_000_000_001, 1_700_000_000_000_000_003]
    for k, rows in enumerate(sections):
        got = c.rows(f"section_{k}", "LineStrips3D:strips")
        assert [t for t, _v in got] == [10, 11, 12, 13], k
        for (_t, strips_at), want in zip(got, rows):
            if len(want) < 2:
                assert strips_at == [], k
            else:
                np.testing.assert_allclose(strips_at[0], want)
    arrows = c.rows("arrows", "Arrows3D:vectors")
    assert [len(v) for _t, v in arrows] == [2, 0]
    np.testing.assert_allclose(c.rows("arrows", "Arrows3D:origins")[0][1], a[:2])
    assert c.rows("tips", "Points3D:positions") == [(11, [[1.0, 2.0, 3.0]]), (12, [[4.0, 5.0, 6.0]])]
    assert c.rows("one", "Scalars:scalars") == [(10, [0.5]), (13, [1.5])]
    assert c.rows("many", "Scalars:scalars") == [(12, [0.0, 1.0, 2.0, 3.0, 4.0])]


def test_the_tip_trace_keeps_points_apart_and_thins_itself() -> None:
    from executive.recording.arm_display import TRACE_MAX_POINTS, TRACE_MIN_STEP_MM, TipTrace

    trace = TipTrace()
    trace.extend(np.array([[0.0, 0.0, 0.0], [0.1, 0.0, 0.0], [TRACE_MIN_STEP_MM, 0.0, 0.0]]))
    assert trace.dirty
    np.testing.assert_allclose(trace.points(), [[0.0, 0.0, 0.0], [TRACE_MIN_STEP_MM, 0.0, 0.0]])  # 0.1 mm step dropped
    trace.dirty = False
    trace.extend(np.array([[TRACE_MIN_STEP_MM + 0.2, 0.0, 0.0]]))
    assert not trace.dirty  # nothing new
    far = np.column_stack([np.arange(1, TRACE_MAX_POINTS + 1) * 1.0 + 10.0, np.zeros(TRACE_MAX_POINTS), np.zeros(TRACE_MAX_POINTS)])
    trace.extend(far)
    pts = trace.points()
    assert len(pts) <= TRACE_MAX_POINTS
    np.testing.assert_allclose(pts[0], [0.0, 0.0, 0.0])
    np.testing.assert_allclose(pts[-1], far[-1])  # the newest point survives the thinning


def test_an_estimate_before_the_arm_is_known_is_a_clear_error(arm: Arm, tmp_path) -> None:
    rec = Recorder(tmp_path / "n.rrd", recording_name="n")
    rec.begin_tick(0, 0.0)
    with pytest.raises(RecordingError, match=r"log_static\(\)"):
        rec.log_estimate(lifted(arm, 0.0))
    rec.close()
    assert read_recording(rec.path).ticks() == [0]
