"""The recording's names: its application id, entity paths, log levels, and the error it raises.

Every module of :mod:`executive.recording` names entities through these, so a path is spelt
in one place (``docs/recording.md`` lists the entity tree).
"""

from __future__ import annotations

import re

APPLICATION_ID = "onwing"

SPOOLS_ENTITY = "pack/spools/position"
CABLES_ENTITY = "pack/cables/tension"

#: log levels the skills may give to ``event`` -> Rerun's TextLog levels
LEVELS = {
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


class RecordingError(RuntimeError):
    """The recording could not be opened, written or streamed; the message says why and what to do."""


def section_path(k: int) -> str:
    """Entity of section ``k`` (0-based) of the estimated arm: ``world/arm/section_01`` for k = 0."""
    return f"world/arm/section_{k + 1:02d}"


def spool_path(i: int) -> str:
    """Entity of spool ``i`` (0-based, 2k first pair of section k): ``pack/spool_01/position`` for i = 0."""
    return f"pack/spool_{i + 1:02d}/position"


def cable_path(i: int) -> str:
    """Entity of cable ``i`` (0-based, 4k + j): ``pack/cable_01/tension`` for i = 0."""
    return f"pack/cable_{i + 1:02d}/tension"


_NAME_RE = re.compile(r"[^A-Za-z0-9_\-/]+")


def clean_name(name: str, what: str) -> str:
    """``name`` as an entity path part: runs of other characters become ``_``, no empty or doubled ``/``.

    Raises:
        ValueError: nothing is left of the name (``what`` says whose name it was).
    """
    cleaned = _NAME_RE.sub("_", str(name).strip()).strip("/")
    cleaned = re.sub(r"/+", "/", cleaned)
    if not cleaned:
        raise ValueError(f"recording: {what} name {name!r} is empty; give a name such as 'cutter_path'")
    return cleaned
