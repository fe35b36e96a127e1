"""Writing a calibrated robot file: the nominal file with the identified values, a header, a ``calibration:`` block.

The nominal file's text is kept as it is, comments and all: the identified values replace the
design's in their own fields (each section's ``length_mm``, ``end_effector.mass_g``,
``drum.coil_radius_mm`` and ``helix_pitch_mm``, ``payload.compliance_scale``), found by the
positions the YAML loader keeps (``skills.yamlio``); a header says when and how; the
``calibration:`` block (``skills.models.arm.Calibration``, units in the names, angles in degrees)
holds what the design has no field for and the design's values it replaced. A file that was
calibrated before has its old header and block replaced.
"""

from __future__ import annotations

import math
import re
from pathlib import Path

from skills.models.arm import Arm
from skills.yamlio import FileError, load_yaml

__all__ = ["calibrated_text", "write_calibrated", "HEADER_PREFIX"]

#: every header line this module writes starts so (a later calibration replaces them)
HEADER_PREFIX = "# calibrated: "
_NUMBER = re.compile(r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?")


def _fmt(v: float) -> str:
    return f"{float(v):.10g}"


def _exact(v: float) -> str:
    return repr(float(v))


def _replace_value(lines: list[str], line: int, col: int, key: str, value: str, where: str) -> None:
    """Replace the number after ``key:`` at (1-based) line/col of the key."""
    text = lines[line - 1]
    start = col - 1
    if not text[start:].startswith(key):
        raise ValueError(f"{where}: expected {key!r} at line {line} col {col}")
    i = start + len(key)
    m = re.match(r"\s*:\s*", text[i:])
    if m is None:
        raise ValueError(f"{where}: no ':' after {key!r} at line {line}")
    j = i + m.end()
    num = _NUMBER.match(text, j)
    if num is None:
        raise ValueError(f"{where}: {key!r} at line {line} is not followed by a number")
    lines[line - 1] = text[:j] + value + text[num.end() :]


def _strip_previous(lines: list[str]) -> list[str]:
    """The text without an earlier calibration's header lines and ``calibration:`` block."""
    out = [ln for ln in lines if not ln.startswith(HEADER_PREFIX)]
    start = next((i for i, ln in enumerate(out) if re.match(r"calibration\s*:", ln)), None)
    if start is None:
        return out
    end = next((i for i in range(start + 1, len(out)) if out[i] and not out[i][0].isspace() and not out[i].startswith("#")), len(out))
    # the block's own comment lines just above it go with it
    while start > 0 and out[start - 1].startswith("# Calibration (onwing calibrate)"):
        start -= 1
    return out[:start] + out[end:]


def _list(values: object, exact: bool = False) -> str:
    f = _exact if exact else _fmt
    return "[" + ", ".join(f(v) for v in values) + "]"  # type: ignore[attr-defined]


def calibrated_text(source: Path, calibrated: Arm, header: list[str]) -> str:
    """The calibrated robot file's text: ``source``'s with ``calibrated``'s values, ``header`` on top.

    Raises:
        skills.yamlio.FileError: the source is not a readable robot file.
        ValueError: a field to replace is not where the loader says (a file the writer cannot edit).
    """
    doc = load_yaml(Path(source))
    lines = Path(source).read_text(encoding="utf-8").splitlines()
    cal = calibrated.calibration
    design = dict(cal.design)
    if len(doc.get(("sections",)) or []) != calibrated.n_sections:
        raise FileError(str(source), 0, 0, "sections", f"the file has not the calibrated arm's {calibrated.n_sections} sections")
    edits: list[tuple[tuple[object, ...], str, str]] = []
    for k, s in enumerate(calibrated.sections):
        edits.append((("sections", k, "length_mm"), "length_mm", _exact(s.length_mm)))
    edits.append((("end_effector", "mass_g"), "mass_g", _fmt(calibrated.end_effector.mass_g)))
    edits.append((("drum", "coil_radius_mm"), "coil_radius_mm", _fmt(calibrated.drum.coil_radius_mm)))
    edits.append((("drum", "helix_pitch_mm"), "helix_pitch_mm", _fmt(calibrated.drum.helix_pitch_mm)))
    edits.append((("payload", "compliance_scale"), "compliance_scale", _fmt(calibrated.compliance_scale)))
    for path, key, value in edits:
        if path not in doc.marks:
            raise doc.error(path[:-1], f"has no {key}", "calibrate a complete robot file")
        line, col = doc.marks[path]
        _replace_value(lines, line, col, key, value, str(source))
    lines = _strip_previous(lines)
    while lines and not lines[-1].strip():
        lines.pop()
    yaw, pitch = cal.exit_angle_rad
    block = [
        "",
        "# Calibration (onwing calibrate): what the design has no field for, and the design's values the fields above",
        "# replaced (the simulated pack builds its arm from those). Units in the names; docs/as-built.md, Calibration.",
        "calibration:",
        f"  identified: {_quote(cal.identified)}",
        f"  spool_zero_mm: {_list(cal.spool_zeros(calibrated.n_dof))}",
        f"  spool_scale: {_list(cal.spool_scales(calibrated.n_dof))}",
        f"  cable_lever_scale: {_list(cal.lever_scales(calibrated.n_dof))}",
        f"  bend_compliance_scale: {_list(cal.bend_compliances(calibrated.n_sections))}",
        f"  exit_offset_mm: {_list(cal.exit_offset_mm)}",
        f"  exit_angle_deg: {_list((math.degrees(yaw), math.degrees(pitch)))}",
        f"  guide_length_mm: {_fmt(cal.guide_length_mm)}",
        f"  guide_play_mm: {_fmt(cal.guide_play_mm)}",
        f"  drum_feed_scale: {_fmt(cal.drum_feed_scale)}",
        "  design:",
    ]
    for name in ("section_length_mm", "cable_radius_mm"):
        if name in design:
            block.append(f"    {name}: {_list(design[name], exact=True)}")
    for name in ("end_effector_mass_g", "coil_radius_mm", "helix_pitch_mm", "compliance_scale"):
        if name in design:
            block.append(f"    {name}: {_exact(design[name])}")
    return "\n".join([*(HEADER_PREFIX + h for h in header), *lines, *block]) + "\n"


def _quote(text: str) -> str:
    return '"' + text.replace("\\", "\\\\").replace('"', '\\"') + '"'


def write_calibrated(source: Path, calibrated: Arm, out: Path, header: list[str]) -> Arm:
    """Write the calibrated robot file (:func:`calibrated_text`) and read it back.

    Returns:
        the arm the written file gives (its values as written, to the digits the file keeps).
    """
    text = calibrated_text(source, calibrated, header)
    Path(out).write_text(text, encoding="utf-8")
    return Arm.load(out)
