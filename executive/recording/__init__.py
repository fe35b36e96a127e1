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

One module per job:

- :mod:`~executive.recording.recorder`: :class:`Recorder`, the public ``log_*`` API, the
  buffer of ticks and when it goes out (every 0.1 s, from the tick or a watchdog thread);
- :mod:`~executive.recording.batch`: the buffered ticks and how a flush sends each entity's rows;
- :mod:`~executive.recording.columns`: rows as columns on rerun-sdk's public column API;
- :mod:`~executive.recording.arm_display`: the arm cut into section strips, out of the guide only;
- :mod:`~executive.recording.scene`: the static scene (engine, guide exit, texts, plans);
- :mod:`~executive.recording.blueprint`: the default layout;
- :mod:`~executive.recording.treeview`: the tree's status table;
- :mod:`~executive.recording.viewer`: viewer URLs, spawning a viewer;
- :mod:`~executive.recording.contents`: reading a recording back (:func:`read_recording`);
- :mod:`~executive.recording.entities`: entity paths, levels, :class:`RecordingError`.
"""

from executive.recording.blueprint import DEFAULT_CAMERAS, default_blueprint
from executive.recording.contents import RecordingContents, read_recording
from executive.recording.entities import (
    APPLICATION_ID,
    CABLES_ENTITY,
    SPOOLS_ENTITY,
    RecordingError,
    cable_path,
    section_path,
    spool_path,
)
from executive.recording.recorder import FLUSH_INTERVAL_S, Recorder
from executive.recording.viewer import normalise_viewer_url

__all__ = [
    "Recorder",
    "RecordingError",
    "default_blueprint",
    "read_recording",
    "RecordingContents",
    "APPLICATION_ID",
    "DEFAULT_CAMERAS",
    "FLUSH_INTERVAL_S",
    "CABLES_ENTITY",
    "SPOOLS_ENTITY",
    "cable_path",
    "section_path",
    "spool_path",
    "normalise_viewer_url",
]
