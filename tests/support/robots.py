"""Robot files of other sizes for the tests, made from the shipped one."""

from __future__ import annotations

from pathlib import Path

from tests.support import REPO

__all__ = ["SHIPPED", "ten_section_robot"]

SHIPPED = REPO / "missions" / "robots" / "slender_25dof.yaml"


def ten_section_robot(tmp: Path) -> Path:
    """The shipped robot file with two middle sections removed (the 2nd and 3rd 122 mm ones):
    10 sections, 20 spools, 40 cables, 1026 mm."""
    out, n = [], 0
    for line in SHIPPED.read_text().splitlines(keepends=True):
        if line.strip().startswith("- {stage: middle, length_mm: 122.0"):
            n += 1
            if n in (2, 3):
                continue
        out.append(line)
    p = tmp / "slender_21dof.yaml"
    p.write_text("".join(out).replace("name: slender_25dof", "name: slender_21dof"))
    return p
