"""``onwing robot show [FILE]``: an operator's check of a robot file.

Loads the robot file (the shipped ``missions/robots/slender_25dof.yaml`` by default) and
prints one row per section, base first: stage, length, outer diameter, joint limit, cable
pitch radius, the largest actuation force the paper's design case asks of a cable (the
section bent 90 deg with a 200 g payload, eq. 21) and the compliant joints' buckling margin
in that case (eq. 22, K = 2: P_cr over the load of every cable passing), then the totals.

Exit codes: 0 the file loads and the design case is within the cable limit with no joint
near buckling; 1 it loads but the design case exceeds the cable tension limit or a buckling
margin is below 1; 2 the file is bad (one line on stderr: file:line:col: field: what (do)).

Examples::

    onwing robot show
    onwing robot show missions/robots/slender_25dof.yaml
"""

from __future__ import annotations

import argparse
import math
import sys
from dataclasses import dataclass

__all__ = ["add_arguments", "main", "design_case", "DesignCase"]

#: the paper's design case (section III.B): every section bent 90 deg, 200 g at the tip
DESIGN_BEND_DEG = 90.0
DESIGN_PAYLOAD_G = 200.0


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``onwing robot``."""
    sub = parser.add_subparsers(dest="robot_command", metavar="ACTION")
    show = sub.add_parser("show", help="print the sections, forces and buckling margins of a robot file")
    show.add_argument("file", nargs="?", default=None, metavar="FILE", help="robot file (default: the shipped slender_25dof.yaml)")


@dataclass(frozen=True)
class DesignCase:
    """Per section (base first) in the design case: eq. (21) actuation force (N), the largest
    cable tension (pull + pretension, N), the buckling margin, and the spool travel (mm) to
    bend that section alone by 90 deg."""

    actuation_force_n: list[float]
    cable_force_n: list[float]
    buckling_margin: list[float]
    spool_mm: list[float]


def design_case(arm: object) -> DesignCase:
    """Cable force and buckling margin of every section in the paper's design case.

    Each section is bent 90 deg about its first axis (toward +z), as the paper's eq. (21)
    assumes; the largest force is on the pair's pulling cable.
    """
    import numpy as np

    from skills.models import cables, statics

    q = arm.zero_q()  # type: ignore[attr-defined]
    q[:, 0] = math.radians(DESIGN_BEND_DEG)
    fa = statics.actuation_force_n(arm, q, DESIGN_PAYLOAD_G)  # type: ignore[arg-type]
    pulls = np.abs(statics.pull_forces_n(arm, q, DESIGN_PAYLOAD_G)).reshape(-1, 2).max(axis=1)  # type: ignore[arg-type]
    force = pulls + arm.cable.pretension_n  # type: ignore[attr-defined]
    margin = statics.buckling_margin(arm, q, DESIGN_PAYLOAD_G)  # type: ignore[arg-type]
    spool = []
    for k in range(arm.n_sections):  # type: ignore[attr-defined]
        qk = arm.zero_q()  # type: ignore[attr-defined]
        qk[k, 0] = math.radians(DESIGN_BEND_DEG)
        spool.append(float(np.abs(cables.spool_positions(arm, qk)[2 * k : 2 * k + 2]).max()))  # type: ignore[arg-type]
    return DesignCase([float(f) for f in fa], [float(f) for f in force], [float(m) for m in margin], spool)


def _show(path: str | None) -> int:
    from rich.console import Console
    from rich.table import Table

    from skills.models.arm import DEFAULT_ROBOT, Arm
    from skills.yamlio import FileError

    file = str(DEFAULT_ROBOT) if path is None else path
    try:
        arm = Arm.load(file)
    except FileError as exc:
        print(f"onwing robot show: {exc}", file=sys.stderr)
        return 2
    case = design_case(arm)
    limit = arm.cable.tension_limit_n
    out = Console(width=120) if not sys.stdout.isatty() else Console()
    table = Table(
        title=f"{arm.name}: {arm.n_sections} sections, {arm.n_dof} DoF ({file})",
        caption=f"design case: section bent {DESIGN_BEND_DEG:g} deg, {DESIGN_PAYLOAD_G:g} g payload. F_a: eq. (21); "
        "max cable: largest pull + pretension;\nbuckling margin: P_cr / load of the cables through the joints "
        "(eq. 22, K = 2); spool: travel to bend the section alone",
    )
    for name, just in (
        ("#", "right"),
        ("stage", "left"),
        ("length mm", "right"),
        ("diameter mm", "right"),
        ("joint limit deg", "right"),
        ("cable radius mm", "right"),
        ("mass g", "right"),
        ("F_a N", "right"),
        ("max cable N", "right"),
        ("buckling margin", "right"),
        ("spool mm", "right"),
    ):
        table.add_column(name, justify=just)  # type: ignore[arg-type]
    bad = False
    stroke = arm.spool.stroke_mm
    for s, fa, f, m, sp in zip(arm.sections, case.actuation_force_n, case.cable_force_n, case.buckling_margin, case.spool_mm):
        over = f > limit
        weak = m < 1.0
        long_ = sp > stroke
        bad = bad or over or weak or long_
        table.add_row(
            str(s.index + 1),
            s.stage,
            f"{s.length_mm:.1f}",
            f"{s.outer_diameter_mm:.1f}",
            f"±{math.degrees(s.joint_limit_rad):.0f}",
            f"{s.cable_radius_mm:.2f}",
            f"{s.mass_g:.0f}",
            f"{fa:.1f}",
            f"[red]{f:.1f} > {limit:g}[/red]" if over else f"{f:.1f}",
            f"[red]{m:.1f}[/red]" if weak else f"{m:.1f}",
            f"[red]{sp:.1f} > {stroke:g}[/red]" if long_ else f"{sp:.1f}",
        )
    total_mass = sum(s.mass_g for s in arm.sections)
    table.add_section()
    table.add_row(
        "total",
        "",
        f"{arm.total_length_mm:.1f}",
        f"{arm.sections[0].outer_diameter_mm:g}→{arm.sections[-1].outer_diameter_mm:g}",
        "",
        "",
        f"{total_mass:.0f}",
        "",
        "",
        "",
        "",
    )
    table.add_row(
        "worst",
        "",
        "",
        "",
        "",
        "",
        "",
        f"{max(case.actuation_force_n):.1f}",
        f"{max(case.cable_force_n):.1f}",
        f"{min(case.buckling_margin):.1f}",
        f"{max(case.spool_mm):.1f}",
    )
    out.print(table)
    out.print(f"cables: pretension {arm.cable.pretension_n:g} N, tension limit {limit:g} N; spool stroke ±{stroke:g} mm", highlight=False)
    out.print(
        f"end-effector {arm.end_effector.mass_g:g} g; payload up to {arm.payload_max_g:g} g; "
        f"payload compliance scale {arm.compliance_scale:g}",
        highlight=False,
    )
    if bad:
        print(
            f"onwing robot show: {file}: the design case exceeds the cable tension limit ({limit:g} N) or the spool stroke "
            f"(±{stroke:g} mm), or a buckling margin is below 1",
            file=sys.stderr,
        )
        return 1
    return 0


def main(args: argparse.Namespace) -> int:
    """Run ``onwing robot ACTION``."""
    if getattr(args, "robot_command", None) != "show":
        print("onwing robot: say what to do: onwing robot show [FILE]", file=sys.stderr)
        return 2
    return _show(args.file)
