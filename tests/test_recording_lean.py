"""Lean recordings: what the default and light policies keep, the tree as a graph, the trace, the layout."""

from __future__ import annotations

import numpy as np
import pytest

from executive.recording import Recorder, read_recording, section_path
from executive.recording.blueprint import default_blueprint
from executive.recording.thinning import DEFAULT, FULL, LIGHT, record_policy
from executive.recording.treeview import STATUS_RGB, TreeGraph
from skills.models import insertion, kinematics
from skills.models.arm import Arm
from tests.support.recordings import frame, telemetry, truth

TICK_S = 0.04  # 25 Hz, the demo's rate


def _feed_run(
    arm: Arm, path, policy, *, n: int = 400, spindle_from: int = 10**9, capture_at: int = -1, rest_from: int = 10**9, flush_every: int = 0
):
    """A run at 25 Hz: the drum feeds 2 mm/s (0.08 mm a tick) until ``rest_from``; spindle on from ``spindle_from``
    (``flush_every``: a flush every this many ticks, as a slower loop would have)."""
    rec = Recorder(path, recording_name="lean", policy=policy, flush_interval_s=0.05)
    rec.log_static(arm)
    feed = 600.0
    for i in range(n):
        rec.begin_tick(i, TICK_S * i)
        if i < rest_from:
            feed = 600.0 + 0.08 * i
        q = np.full((12, 2), 0.0002 * min(i, rest_from))
        from skills.models import cables

        spools = cables.spool_positions(arm, q).tolist()
        tel = telemetry(i, feed_mm=feed, spools=spools)
        tel.spindle_rpm = 8000.0 if i >= spindle_from else 0.0
        tel.tension_n = [5.0 + (3.0 if i == 123 else 0.0)] * 48  # one tension spike
        rec.log_telemetry(tel)
        bb = kinematics.forward_kinematics(arm, q).backbone_mm
        rec.log_truth(truth(i, bb))
        rec.log_metrics(drift_mm=0.001 * i)
        rec.log_tree({"m": "RUNNING"}, ["m"], {"q_cmd": f"{i}"})
        if i == capture_at:
            rec.image("left", frame("left", 1))
        if flush_every and i % flush_every == flush_every - 1:
            rec.flush()
    rec.close()
    return rec, read_recording(path)


def _ticks(c, entity: str, comp: str = "LineStrips3D:strips") -> list[int]:
    return [t for t, _v in c.rows(entity, comp)]


def test_policies_are_named_and_full_keeps_every_tick(arm: Arm, tmp_path) -> None:
    assert record_policy("default") is DEFAULT and record_policy("light") is LIGHT and record_policy("full") is FULL
    with pytest.raises(ValueError, match="not one of full, default, light"):
        record_policy("tiny")
    _rec, c = _feed_run(arm, tmp_path / "full.rrd", FULL, n=60)
    assert _ticks(c, section_path(11)) == list(range(60))


def test_a_long_feed_is_logged_at_a_bounded_rate_and_every_metric_kept(arm: Arm, tmp_path) -> None:
    _rec, c = _feed_run(arm, tmp_path / "d.rrd", DEFAULT, n=400)
    arm_ticks = _ticks(c, section_path(11))
    assert arm_ticks[0] == 0
    gaps = np.diff(arm_ticks) * TICK_S
    assert gaps.min() >= 1.0 / DEFAULT.arm_max_hz - 1e-6, "at most arm_max_hz arm rows a second"
    assert gaps.max() <= np.ceil(DEFAULT.arm_step_mm / 0.08) * TICK_S + 1e-6, "logged again once the drum fed 1 mm"
    assert len(arm_ticks) <= 400 * TICK_S * DEFAULT.arm_max_hz + 2
    # the truth goes with the arm; metrics and the tick count are whole
    assert set(arm_ticks) <= set(_ticks(c, "world/truth/backbone"))
    assert c.ticks() == list(range(400))
    assert _ticks(c, "metrics/drift_mm", "Scalars:scalars") == list(range(400))
    # the tension spike at tick 123 and its end are kept, between the arm's rows
    tension_ticks = _ticks(c, "pack/cables/tension", "Scalars:scalars")
    assert 123 in tension_ticks and 124 in tension_ticks and 123 not in arm_ticks
    # the blackboard's q_cmd changes every tick: at most once a second of mission time
    bb = [t for t, _v in c.rows("tree/blackboard", "TextLog:text", sort_by="sim_time")]
    assert len(bb) <= 400 * TICK_S / DEFAULT.blackboard_every_s + 2
    last_bb = c.rows("tree/blackboard", "TextLog:text")[-1][1]
    assert last_bb == ["q_cmd = 399"], "the newest value is logged at the end"


def test_full_rate_while_machining_and_after_a_capture_and_the_rest_exactly(arm: Arm, tmp_path) -> None:
    _rec, c = _feed_run(arm, tmp_path / "m.rrd", DEFAULT, n=400, spindle_from=200, capture_at=100, rest_from=300)
    arm_ticks = set(_ticks(c, section_path(11)))
    after_capture = range(100, 100 + int(DEFAULT.full_rate_after_capture_s / TICK_S))
    assert set(after_capture) <= arm_ticks, "every tick for 2 s after the capture"
    assert set(range(200, 300)) <= arm_ticks, "every tick while the spindle turns and the arm moves"
    assert not arm_ticks & set(range(302, 400)), "the arm at rest is not logged again"
    # where it came to rest is logged exactly: the last row is the last position
    last = c.rows("pack/drum/feed_mm", "Scalars:scalars")[-1][1][0]
    assert last == pytest.approx(600.0 + 0.08 * 299)


def test_the_default_recording_is_a_fraction_of_the_full_one(arm: Arm, tmp_path) -> None:
    full, _c = _feed_run(arm, tmp_path / "f.rrd", FULL, n=400)
    lean, _c = _feed_run(arm, tmp_path / "d.rrd", DEFAULT, n=400)
    light, _c = _feed_run(arm, tmp_path / "l.rrd", LIGHT, n=400)
    sizes = [p.stat().st_size for p in (full.path, lean.path, light.path)]
    assert sizes[1] < 0.3 * sizes[0] and sizes[2] < sizes[1], sizes


def test_the_tip_trace_is_logged_once_in_parts_that_join(arm: Arm, tmp_path) -> None:
    rec = Recorder(tmp_path / "t.rrd", recording_name="t", flush_interval_s=0.01)
    rec.log_static(arm)
    for i in range(30):
        rec.begin_tick(i, 0.02 * i)
        q = np.zeros((12, 2))
        est = insertion.placed_shape(arm, q, arm.total_length_mm)
        est.backbone_mm[-1] = est.backbone_mm[-1] + [2.0 * i, 0.0, 0.0]  # the tip moves 2 mm a tick
        rec.log_estimate(est)
        if i % 10 == 9:
            rec.flush()
    rec.close()
    parts = [np.asarray(v[0]) for _t, v in read_recording(rec.path).rows("world/arm/tip_trace", "LineStrips3D:strips")]
    assert len(parts) >= 2
    for a, b in zip(parts, parts[1:]):
        np.testing.assert_allclose(a[-1], b[0])  # each part starts where the last ended
    pts = np.vstack([parts[0]] + [p[1:] for p in parts[1:]])
    assert len(pts) == 30 and np.allclose(np.diff(pts[:, 0]), 2.0), "every point once"
    # the blueprint shows the parts from the start up to the time cursor
    bp = default_blueprint()
    view3d = bp.root_container.contents[0].contents[0].contents[0]  # type: ignore[union-attr]
    assert list(view3d.visualizer_overrides) == ["world/arm/tip_trace"]


def test_the_tree_is_laid_out_as_a_tree() -> None:
    paths = ["m/a/x", "m/a/y", "m/a", "m/b", "m/c/z", "m/c", "m"]  # py_trees order: children first
    g = TreeGraph(paths)
    pos = g.positions
    assert {(p, c) for p, c in g.edge_list} == {
        ("m/a", "m/a/x"),
        ("m/a", "m/a/y"),
        ("m", "m/a"),
        ("m", "m/b"),
        ("m", "m/c"),
        ("m/c", "m/c/z"),
    }
    # one column per depth, left to right; one row per leaf, in tree order; a parent level with its children's middle
    assert pos["m"][0] < pos["m/a"][0] == pos["m/b"][0] == pos["m/c"][0] < pos["m/a/x"][0] == pos["m/c/z"][0]
    assert pos["m/a/x"][1] < pos["m/a/y"][1] < pos["m/b"][1] < pos["m/c/z"][1]
    assert pos["m/a"][1] == pytest.approx(0.5 * (pos["m/a/x"][1] + pos["m/a/y"][1]))
    assert pos["m"][1] == pytest.approx(0.5 * (pos["m/a"][1] + pos["m/c"][1]))
    x0, x1, y0, y1 = g.bounds
    assert all(x0 < x < x1 and y0 < y < y1 for x, y in pos.values())


def test_the_tree_graph_is_coloured_by_status_over_time(tmp_path) -> None:
    paths = ["m/a", "m/b", "m"]
    rec = Recorder(tmp_path / "g.rrd", recording_name="g", tree_paths=paths)
    states = [
        {"m": "RUNNING", "m/a": "RUNNING", "m/b": "INVALID"},
        {"m": "RUNNING", "m/a": "SUCCESS", "m/b": "RUNNING"},
        {"m": "FAILURE", "m/a": "SUCCESS", "m/b": "FAILURE"},
    ]
    for i, st in enumerate(states):
        rec.begin_tick(i, 0.1 * i)
        rec.log_tree(st, [] if i == 2 else ["m", "m/b" if i else "m/a"], {})
    rec.close()
    c = read_recording(rec.path)
    assert c.n_blueprints == 1, "the layout fitted to the given tree from the start"
    edges = c.column("tree/graph", "GraphEdges:edges")
    assert edges and sorted((e["first"], e["second"]) for e in edges[0]) == [("m", "m/a"), ("m", "m/b")]
    ids = c.rows("tree/graph", "GraphNodes:node_ids")
    colors = c.rows("tree/graph", "GraphNodes:colors")
    assert [t for t, _v in colors] == [0, 1, 2]
    last = dict(zip(ids[-1][1], colors[-1][1]))

    def rgb(packed: int) -> tuple[int, int, int]:
        return ((packed >> 24) & 255, (packed >> 16) & 255, (packed >> 8) & 255)

    assert (
        rgb(last["m/a"]) == STATUS_RGB["SUCCESS"] and rgb(last["m/b"]) == STATUS_RGB["FAILURE"] and rgb(last["m"]) == STATUS_RGB["FAILURE"]
    )
    first = dict(zip(ids[0][1], colors[0][1]))
    assert rgb(first["m/b"]) == STATUS_RGB["INVALID"]


def test_the_default_layout_has_the_tree_beside_the_3d_view_and_plots_over_the_whole_run() -> None:
    bp = default_blueprint(tree_bounds=(0.0, 100.0, 0.0, 50.0))
    top_left = bp.root_container.contents[0].contents[0]  # type: ignore[union-attr]
    kinds = [type(v).__name__ for v in top_left.contents]
    assert kinds == ["Spatial3DView", "GraphView"], kinds
    assert top_left.contents[1].origin == "tree/graph"
    assert set(top_left.contents[1].properties) >= {"VisualBounds2D", "ForceLink", "ForceManyBody", "ForceCenter"}
    series = bp.root_container.contents[1].contents[0]  # type: ignore[union-attr]
    for view in series.contents[:2]:  # drift and clearance: a time axis over the whole run, not a window at the cursor
        assert type(view).__name__ == "TimeSeriesView" and "TimeAxis" in view.properties, view


def test_a_finished_recording_is_compacted_in_place_with_the_same_data(arm: Arm, tmp_path) -> None:
    import shutil

    from executive.recording import RecordingError
    from executive.recording.compaction import compact_recording

    if shutil.which("rerun") is None:
        pytest.skip("the rerun CLI is not on PATH")
    rec, before = _feed_run(arm, tmp_path / "c.rrd", DEFAULT, n=300, capture_at=50, flush_every=5)
    n_chunks = sum(len(v) for v in before.temporal.values())
    c = compact_recording(rec.path)
    after = read_recording(rec.path)
    assert c.bytes_after < 0.7 * c.bytes_before and c.bytes_after == rec.path.stat().st_size
    assert sum(len(v) for v in after.temporal.values()) < n_chunks / 5, "few large chunks"
    assert after.ticks() == before.ticks() and after.n_blueprints == 1 and after.has_footer
    for entity, comp in (
        (section_path(11), "LineStrips3D:strips"),
        ("pack/cables/tension", "Scalars:scalars"),
        ("world/cameras/left/image", "Image:buffer"),
    ):
        assert [t for t, _v in after.rows(entity, comp)] == [t for t, _v in before.rows(entity, comp)], entity
    assert not list(tmp_path.glob(".*compacting")), "no temporary file left"
    (tmp_path / "junk.rrd").write_bytes(b"not a recording")
    with pytest.raises(RecordingError, match="could not compact"):
        compact_recording(tmp_path / "junk.rrd")
    assert (tmp_path / "junk.rrd").read_bytes() == b"not a recording", "a file that cannot be compacted is left as it was"
