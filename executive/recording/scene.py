"""What a recording shows at every time (static data): the engine, the guide exit, the arm's look, texts, plans.

The recorder calls :func:`log_frame_and_series` when it opens the stream and
:func:`log_static_scene` from ``log_static``; :func:`log_plan_points` draws a named point set
(a plan, a cutter path) static or at the current time.
"""

from __future__ import annotations

import numpy as np
import rerun as rr

from executive.recording.arm_display import ArmDisplay
from executive.recording.entities import CABLES_ENTITY, SPOOLS_ENTITY, clean_name, section_path
from skills.models.arm import Arm
from skills.pack.protocol import N_CABLES, N_SPOOLS
from skills.world.meshes import world_meshes
from skills.world.model import World

ARM_RGBA = (235, 140, 40, 150)
TRUTH_RGB = (60, 200, 90)
PATH_RGB = (70, 130, 230)
TRACE_RGB = (220, 60, 200)
ENGINE_RGBA = (150, 155, 165, 110)
AXES_RGB = [(230, 40, 40), (40, 200, 40), (40, 80, 240)]  # x red, y green, z blue
#: colours of the named point sets, in the order they first appear
PLAN_PALETTE = [(240, 200, 40), (40, 210, 220), (230, 80, 80), (160, 110, 240), (120, 220, 120), (250, 150, 180)]


def log_frame_and_series(rec: rr.RecordingStream, *, channel_entities: bool) -> None:
    """The world's axes (right-handed, z up) and, with spools and cables as two entities, their series names."""
    rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    if not channel_entities:
        rec.log(SPOOLS_ENTITY, rr.SeriesLines(names=[f"spool_{i + 1:02d}" for i in range(N_SPOOLS)]), static=True)
        rec.log(CABLES_ENTITY, rr.SeriesLines(names=[f"cable_{i + 1:02d}" for i in range(N_CABLES)]), static=True)


def log_static_scene(
    rec: rr.RecordingStream,
    arm: Arm,
    display: ArmDisplay,
    world: World | None,
    *,
    mission_text: str,
    robot_text: str,
    path_points_mm: np.ndarray | None,
) -> None:
    """The arm's look (tube radii, colours), the guide exit, the robot and mission texts, the path, the engine."""
    for k in range(display.n_sections):
        rec.log(section_path(k), rr.LineStrips3D.from_fields(radii=[display.section_radii_mm[k]], colors=[ARM_RGBA]), static=True)
    rec.log("world/arm/frames", rr.Arrows3D.from_fields(colors=AXES_RGB * display.n_sections), static=True)
    rec.log("world/arm/tip", rr.Points3D.from_fields(radii=[1.5], colors=[ARM_RGBA]), static=True)
    rec.log("world/truth/backbone", rr.LineStrips3D.from_fields(radii=[1.0], colors=[TRUTH_RGB]), static=True)
    rec.log("world/truth/tip", rr.Points3D.from_fields(radii=[1.5], colors=[TRUTH_RGB]), static=True)
    scale = float(display.section_radii_mm.max()) * 2.5
    rec.log("world/guide/exit", rr.Arrows3D(origins=np.zeros((3, 3)), vectors=np.eye(3) * scale, colors=AXES_RGB), static=True)
    doc = robot_text.strip() or robot_summary(arm)
    rec.log("robot/description", rr.TextDocument(as_markdown(doc, "yaml"), media_type=rr.MediaType.MARKDOWN), static=True)
    if mission_text:
        rec.log("mission/file", rr.TextDocument(as_markdown(mission_text, "yaml"), media_type=rr.MediaType.MARKDOWN), static=True)
    if path_points_mm is not None:
        log_plan_points(rec, "desired_path", np.asarray(path_points_mm, dtype=float), static=True, rgb=PATH_RGB)
    if world is not None:
        log_world(rec, world)


def log_world(rec: rr.RecordingStream, world: World) -> None:
    """The engine: its frame in the base frame (``world/engine``) and every surface's mesh under it."""
    base_from_engine = np.linalg.inv(np.asarray(world.engine_from_base, dtype=float))
    rec.log("world/engine", rr.Transform3D(translation=base_from_engine[:3, 3], mat3x3=base_from_engine[:3, :3]), static=True)
    for name, mesh in world_meshes(world).items():
        rec.log(
            f"world/engine/{clean_name(name, 'mesh')}",
            rr.Mesh3D(
                vertex_positions=np.asarray(mesh.vertices, dtype=np.float32),
                triangle_indices=np.asarray(mesh.faces, dtype=np.uint32),
                vertex_normals=np.asarray(mesh.vertex_normals, dtype=np.float32),
                albedo_factor=ENGINE_RGBA,
            ),
            static=True,
        )


def log_plan_points(rec: rr.RecordingStream, name: str, pts: np.ndarray, *, static: bool, rgb: tuple[int, int, int]) -> None:
    """``world/plan/<name>``: the points and, with two or more, the polyline through them.

    Logged at the stream's current time unless ``static``; ``name`` is already clean.
    """
    comps: list[rr.Points3D | rr.LineStrips3D] = [rr.Points3D(pts, radii=0.4, colors=[rgb])]
    if len(pts) >= 2:
        comps.append(rr.LineStrips3D([pts], radii=0.25, colors=[rgb]))
    rec.log(f"world/plan/{name}", *comps, static=static)


def robot_summary(arm: Arm) -> str:
    """A short YAML description of the robot, shown when the robot file's text is not given."""
    lines = [f"name: {arm.name}", f"total_length_mm: {arm.total_length_mm:g}", "sections:"]
    for sec in arm.sections:
        lines.append(
            f"  - {{index: {sec.index + 1}, stage: {sec.stage}, length_mm: {sec.length_mm:g}, outer_diameter_mm: {sec.outer_diameter_mm:g}}}"
        )
    return "\n".join(lines)


def as_markdown(text: str, lang: str) -> str:
    """``text`` as a fenced code block of ``lang`` (the viewer shows it as is)."""
    return f"```{lang}\n{text.rstrip()}\n```\n"
