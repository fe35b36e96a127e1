"""The layout a recording opens with (Rerun blueprint): engine and arm in 3-D, the tree, cameras, plots, log.

The recorder saves it in the file as the default blueprint, so ``onwing replay`` opens laid out;
``docs/recording.md`` draws it. The plots show the whole run whatever the time cursor, and the
tip's trace is drawn from the start up to the cursor (the recorder logs each new part once).
"""

from __future__ import annotations

from collections.abc import Sequence

import rerun as rr
import rerun.blueprint as rrb

from executive.recording.entities import CABLES_ENTITY, SPOOLS_ENTITY, cable_path, spool_path
from skills.pack.protocol import N_CABLES, N_SPOOLS

DEFAULT_CAMERAS = ("left", "right")


def default_blueprint(
    cameras: Sequence[str] = DEFAULT_CAMERAS,
    *,
    channel_entities: bool = False,
    tree_bounds: tuple[float, float, float, float] | None = None,
) -> rrb.Blueprint:
    """The layout a recording opens with: engine and arm in 3-D beside the tree, cameras, time series, log.

    Args:
        cameras: camera names; each gets a 2-D view of ``world/cameras/<name>/image``.
        channel_entities: spools and cables are one entity each (``pack/spool_07/position``)
            rather than two entities of 24 and 48 series.
        tree_bounds: what the tree's graph view shows (x min, x max, y min, y max: the tree's
            drawing, :attr:`executive.recording.treeview.TreeGraph.bounds`), None before the tree is known.
    """
    return rrb.Blueprint(
        rrb.Horizontal(
            _scene_views(cameras, tree_bounds),
            rrb.Vertical(_series_views(channel_entities), _text_views(), row_shares=[3, 2]),
            column_shares=[3, 2],
        ),
        rrb.TimePanel(timeline="sim_time", expanded=False, play_state="following"),
        rrb.SelectionPanel(expanded=False),
        rrb.BlueprintPanel(expanded=False),
        collapse_panels=False,
    )


#: the timelines the recording holds (the trace and the plots are set up on each)
TIMELINES = ("sim_time", "tick", "wall_time")


def _up_to_cursor() -> rrb.VisibleTimeRanges:
    """Everything from the start up to the time cursor, on every timeline."""
    return rrb.VisibleTimeRanges(
        [rr.VisibleTimeRange(tl, start=rr.TimeRangeBoundary.infinite(), end=rr.TimeRangeBoundary.cursor_relative()) for tl in TIMELINES]
    )


def _whole_run() -> rrb.TimeAxis:
    """A plot's time axis over the whole run, not a window around the cursor."""
    return rrb.TimeAxis(view_range=rr.TimeRange(start=rr.TimeRangeBoundary.infinite(), end=rr.TimeRangeBoundary.infinite()))


def tree_graph_view(bounds: tuple[float, float, float, float] | None = None) -> rrb.GraphView:
    """``tree/graph`` as laid out by the recorder (forces off: the nodes stay where the tree puts them), showing ``bounds``."""
    return rrb.GraphView(
        name="Tree",
        origin="tree/graph",
        visual_bounds=None if bounds is None else rrb.VisualBounds2D(x_range=bounds[:2], y_range=bounds[2:]),
        force_link=rrb.archetypes.ForceLink(enabled=False),
        force_many_body=rrb.archetypes.ForceManyBody(enabled=False),
        force_position=rrb.archetypes.ForcePosition(enabled=False),
        force_collision_radius=rrb.archetypes.ForceCollisionRadius(enabled=False),
        force_center=rrb.archetypes.ForceCenter(enabled=False),
    )


def _scene_views(cameras: Sequence[str], tree_bounds: tuple[float, float, float, float] | None) -> rrb.Vertical:
    """The left column: the engine and the arm in 3-D beside the tree, above one 2-D view per camera."""
    cams = [rrb.Spatial2DView(name=f"camera {c}", origin=f"world/cameras/{c}/image") for c in cameras]
    return rrb.Vertical(
        rrb.Horizontal(
            rrb.Spatial3DView(
                name="Engine and arm",
                origin="world",
                # from above and behind the guide exit, looking along the insertion (+x)
                eye_controls=rrb.EyeControls3D(position=(-350.0, -420.0, 320.0), look_target=(450.0, 0.0, 0.0), eye_up=(0.0, 0.0, 1.0)),
                overrides={"world/arm/tip_trace": _up_to_cursor()},
            ),
            tree_graph_view(tree_bounds),
            column_shares=[3, 2],
        ),
        rrb.Horizontal(*cams) if cams else rrb.TextDocumentView(name="no cameras", origin="mission/file"),
        row_shares=[3, 1],
    )


def _series_views(channel_entities: bool) -> rrb.Vertical:
    """Top right: drift and tip error, clearance, then tabs of tensions, spools, drum, metrics, plans."""
    cables = [cable_path(i) for i in range(N_CABLES)] if channel_entities else [CABLES_ENTITY]
    spools = [spool_path(i) for i in range(N_SPOOLS)] if channel_entities else [SPOOLS_ENTITY]
    return rrb.Vertical(
        rrb.TimeSeriesView(
            name="Drift and tip error (mm)",
            origin="metrics",
            contents=["metrics/drift_mm", "metrics/tip_error_mm"],
            axis_x=_whole_run(),
        ),
        rrb.TimeSeriesView(name="Clearance (mm)", origin="metrics", contents=["metrics/clearance_mm"], axis_x=_whole_run()),
        rrb.Tabs(
            rrb.TimeSeriesView(name="Cable tensions (N)", origin="pack", contents=cables, axis_x=_whole_run()),
            rrb.TimeSeriesView(name="Spool positions (mm)", origin="pack", contents=spools, axis_x=_whole_run()),
            rrb.TimeSeriesView(
                name="Drum and spindle",
                origin="pack",
                contents=["pack/drum/feed_mm", "pack/spindle/rpm"],
                axis_x=_whole_run(),
            ),
            rrb.TimeSeriesView(name="All metrics", origin="metrics", axis_x=_whole_run()),
            rrb.TimeSeriesView(name="Plans (per step)", origin="plan"),
        ),
        row_shares=[1, 1, 1],
    )


def _text_views() -> rrb.Vertical:
    """Bottom right: tabs of the tree's table, its changes, the blackboard, the mission and robot files; the log."""
    return rrb.Vertical(
        rrb.Tabs(
            rrb.TextDocumentView(name="Tree table", origin="tree/status"),
            rrb.TextLogView(name="Tree changes", origin="tree/changes"),
            rrb.TextLogView(name="Blackboard", origin="tree/blackboard"),
            rrb.TextDocumentView(name="Mission", origin="mission/file"),
            rrb.TextDocumentView(name="Robot", origin="robot/description"),
        ),
        rrb.TextLogView(name="Log", origin="log"),
        row_shares=[1, 1],
    )
