"""The engine mock-up: world geometry, clearance, tip cameras, defect measurement, material.

``load_world(file) -> World`` (immutable geometry, ``skills.world.meshes.world_meshes(world)`` for viewers and
planners); ``Clearance(world, arm).check(backbone_mm, radii_mm)`` (per-section distance of the
arm's tapered body to the walls and aerofoils); ``render_stereo(...)`` / ``Renderer`` (the two
tip cameras); ``measure_defect(left, right, world=, blade=)`` (a leading-edge notch from the
stereo pair); ``BladeMaterial`` (the leading-edge profile the cutter removes).
``docs/world.md`` describes the world file and the frames.
"""

from skills.world.cameras import Intrinsics, Renderer, StereoPair, camera_poses, intrinsics, render_stereo
from skills.world.clearance import Clearance, ClearanceResult, Contact, body_radii
from skills.world.material import BladeMaterial
from skills.world.measure import Defect, MeasurementError, measure_defect
from skills.world.model import DEFAULT_WORLD, AccessPort, Aerofoil, Annulus, NotchSpec, Row, World, load_world, world_from_doc

__all__ = [
    "DEFAULT_WORLD",
    "AccessPort",
    "Aerofoil",
    "Annulus",
    "BladeMaterial",
    "Clearance",
    "ClearanceResult",
    "Contact",
    "Defect",
    "Intrinsics",
    "MeasurementError",
    "NotchSpec",
    "Renderer",
    "Row",
    "StereoPair",
    "World",
    "body_radii",
    "camera_poses",
    "intrinsics",
    "load_world",
    "measure_defect",
    "render_stereo",
    "world_from_doc",
]
