"""The tip's stereo pair for the skills that look at a blade: capture both cameras and measure
the leading edge (``inspect``, ``verify_blend``, ``survey`` and ``tip_follow``'s arrival
correction all use these, so they see a blade the same way)."""

from __future__ import annotations

from skills.pack.link import PackLinkLike
from skills.pack.protocol import CameraFrame
from skills.world.measure import Defect, measure_defect
from skills.world.model import World

__all__ = ["capture_pair", "measure"]


def capture_pair(link: PackLinkLike, left: str, right: str, timeout_s: float) -> tuple[CameraFrame, CameraFrame]:
    """Capture both cameras (blocking: run it off the tick)."""
    return link.capture(left, timeout_s), link.capture(right, timeout_s)


def measure(left: CameraFrame, right: CameraFrame, world: World | None, blade: str) -> Defect | None:
    """The world's stereo measurement of the blade's leading edge (``skills.world.measure_defect``).

    Returns the measured defect, or None when the edge shows none.

    Raises:
        ValueError: no world model, or no blade named.
    """
    if world is None:
        raise ValueError("no world model: the measurement needs the blade's nominal geometry (give the mission a world)")
    if not blade:
        raise ValueError("name the blade in view (blade: <row>/<index>)")
    d = measure_defect(left, right, world=world, blade=blade)
    return d if d.found else None
