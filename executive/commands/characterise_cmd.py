"""``onwing characterise``: qualify an arm (payload, navigation, pose) and write a signed-off report.

Examples::

    onwing characterise --report runs/char                     # embedded simulator
    onwing characterise --tests payload --report runs/char      # one test
    onwing characterise --connect tcp/10.0.0.5:7447 --id r1     # a real pack + tip tracker

The report folder gets ``report.md`` (setup, raw data, fitted figures, pass/fail against the
limits file, the paper's figures beside them), PNG plots, ``data.json`` and
``characterise.rrd`` (the same data in Rerun). Exit codes: 0 all tests ran and passed, 1 a
test failed its limits or could not finish (the data gathered so far are in the report),
2 bad arguments or files.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from dataclasses import asdict
from pathlib import Path
from typing import Any

from executive.embedded import DEFAULT_AS_BUILT, as_built_spec

__all__ = ["add_arguments", "main"]

TESTS = ("payload", "navigation", "pose")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``onwing characterise``."""
    parser.add_argument("--robot", metavar="FILE", help="robot file (default: the shipped slender_25dof.yaml)")
    parser.add_argument("--connect", metavar="ENDPOINT", help="router of a real pack (default: start the embedded simulator)")
    parser.add_argument("--id", default="r1", dest="robot_id", help="robot id (default r1)")
    parser.add_argument("--tests", default="payload,navigation,pose", help="comma-separated: payload, navigation, pose")
    parser.add_argument("--report", default=None, metavar="DIR", help="report folder (default runs/characterise-<timestamp>)")
    parser.add_argument("--limits", metavar="FILE", help="pass/fail limits (default missions/limits/characterisation.yaml)")
    parser.add_argument("--path", action="append", default=[], metavar="FILE", help="navigation path file(s) (default: the Trent path)")
    parser.add_argument("--repetitions", type=int, default=30, help="approaches per pose for ISO 9283 (default 30)")
    parser.add_argument("--clock", default="lockstep", help="embedded simulator clock (default lockstep)")
    parser.add_argument(
        "--as-built",
        default=DEFAULT_AS_BUILT,
        metavar="SEED|FILE|nominal|physics",
        help=f"the embedded simulator's arm as built (default {DEFAULT_AS_BUILT}: a typical as-built arm; docs/as-built.md)",
    )
    parser.add_argument("--pack-timeout", type=float, default=20.0, help="seconds to wait for the pack to appear")
    parser.add_argument("--tracker-timeout", type=float, default=2.0, help="seconds without a tracker sample before the test stops")


def _err(text: str) -> None:
    print(f"onwing characterise: {text}", file=sys.stderr, flush=True)


def _load_limits(path: Path) -> dict[str, dict[str, float]]:
    from skills.yamlio import load_yaml

    doc = load_yaml(path)
    out: dict[str, dict[str, float]] = {}
    spec = {
        "payload": ("max_slope_mm_per_g", "min_r2", "paper_tolerance_pct"),
        "navigation": ("max_deviation_mm", "max_rms_mm"),
        "pose": ("max_ap_mm", "max_rp_mm"),
    }
    if not isinstance(doc.data, dict):
        raise doc.error((), "a limits file must be a mapping", "see missions/limits/characterisation.yaml")
    for sect, names in spec.items():
        out[sect] = {n: doc.number((sect, n), minimum=0) for n in names}
    for key in doc.data:
        if key not in spec:
            raise doc.error((key,), f"unknown section {key!r}", f"use {', '.join(spec)}")
    return out


def main(args: argparse.Namespace) -> int:  # noqa: C901 - the steps, in order
    """Run the requested tests and write the report."""
    from importlib import resources

    from skills.models.arm import DEFAULT_ROBOT, Arm
    from skills.yamlio import FileError

    tests = [t.strip() for t in args.tests.split(",") if t.strip()]
    bad = [t for t in tests if t not in TESTS]
    if bad or not tests:
        _err(f"unknown test(s) {', '.join(bad) or '(none given)'}: choose from {', '.join(TESTS)}")
        return 2
    if args.repetitions < 2:
        _err("--repetitions must be at least 2 (repeatability needs two approaches)")
        return 2
    try:
        args.as_built = as_built_spec(args.as_built)
    except ValueError as exc:
        _err(str(exc))
        return 2
    robot_file = Path(args.robot) if args.robot else DEFAULT_ROBOT
    limits_file = Path(args.limits) if args.limits else Path(str(resources.files("missions") / "limits" / "characterisation.yaml"))
    paths = [Path(p) for p in args.path] or [Path(str(resources.files("missions") / "paths" / "trent_xwb_ipc_stage1.yaml"))]
    try:
        arm = Arm.load(robot_file)
        limits = _load_limits(limits_file)
        from skills.models.paths import load_path

        for p in paths:
            load_path(p)
    except FileError as exc:
        _err(str(exc))
        return 2
    out = Path(args.report) if args.report else Path("runs") / f"characterise-{time.strftime('%Y%m%d-%H%M%S')}"
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        _err(f"cannot create the report folder {out}: {exc}")
        return 2
    results: dict[str, Any] = {}
    setup = {
        "robot_file": str(robot_file),
        "robot": arm.name,
        "pack": args.connect or f"embedded simulator ({args.clock})",
        "robot_id": args.robot_id,
        "tests": tests,
        "repetitions": args.repetitions,
        "limits_file": str(limits_file),
        "started": time.strftime("%Y-%m-%d %H:%M:%S"),
    }
    try:
        _gather(args, arm, robot_file, tests, paths, results, out)
    except KeyboardInterrupt:
        results["interrupted"] = "stopped by the operator (Ctrl-C)"
    verdicts = _write_report(out, arm, setup, results, limits)
    print(f"onwing characterise: report {out / 'report.md'}")
    for name, ok in verdicts.items():
        print(f"  {name:<12} {'PASS' if ok else 'FAIL'}")
    return 0 if verdicts and all(verdicts.values()) and len(verdicts) == len(tests) else 1


def _gather(
    args: argparse.Namespace, arm: Any, robot_file: Path, tests: list[str], paths: list[Path], results: dict[str, Any], out: Path
) -> None:
    from executive.characterisation import procedures as C
    from executive.embedded import EmbeddedPack
    from executive.packlink import PackLink
    from skills.pack.link import LinkError

    emb: EmbeddedPack | None = None
    link: PackLink | None = None
    tracker: C.Tracker | None = None
    try:
        if args.connect is None:
            emb = EmbeddedPack(
                robot_file,
                args.robot_id,
                clock=args.clock,
                log_path=out / "pack.log",
                extra_args=["--tracker", "--as-built", args.as_built],
            )
            try:
                endpoint = emb.start()
            except LinkError as exc:
                results["error"] = f"cannot start the embedded router: {exc}"
                return
        else:
            endpoint = args.connect
        try:
            link = PackLink(endpoint, args.robot_id)
        except (LinkError, ValueError) as exc:
            results["error"] = f"cannot connect to {endpoint}: {exc}"
            return

        def wait_pack() -> None:
            assert link is not None
            if not EmbeddedPack.wait(link, args.pack_timeout, emb.pack_exited if emb else None):
                raise C.CharacterisationError(f"no pack {args.robot_id!r} answered within {args.pack_timeout:.0f} s at {endpoint}")

        fixture: C.LoadFixture = _SimFixture(emb, arm, link, wait_pack) if emb is not None else _OperatorFixture()
        if emb is not None:
            emb.start_pack("--feed-mm", f"{arm.total_length_mm}")
        wait_pack()
        # a lockstep pack (a simulator) accepts advance; a pack on its own clock refuses it
        lockstep = bool(link.advance(0.001).ok)
        tracker = C.Tracker(link.session, link.keys, timeout_s=args.tracker_timeout)
        mover = C.Mover(link, arm, lockstep=lockstep)
        for test in tests:
            print(f"onwing characterise: {test} ...", flush=True)
            if test == "payload":
                r = C.run_payload(arm, mover, lambda: tracker, fixture)  # type: ignore[arg-type,return-value]
                results["payload"] = r
                if emb is not None:  # back to the unloaded pack, fully uncoiled
                    fixture.mount(0.0)
            elif test == "navigation":
                navs = []
                for p in paths:
                    if emb is not None:
                        emb.start_pack("--feed-mm", "0")
                        wait_pack()
                    navs.append(C.run_navigation(arm, mover, tracker, p, truth_body=_truth_body(link)))
                results["navigation"] = navs
                if emb is not None:
                    fixture.mount(0.0)
            elif test == "pose":
                results["pose"] = C.run_pose(arm, mover, tracker, repetitions=args.repetitions)
    except (C.CharacterisationError, LinkError) as exc:
        results["error"] = str(exc)
    finally:
        if tracker is not None:
            tracker.close()
        if link is not None:
            link.close()
        if emb is not None:
            emb.close()


def _truth_body(link: Any) -> Any:
    """Body points from the tracker's markers (the simulator publishes them with the tip)."""
    import numpy as np

    def body() -> Any:
        t = link.take_new_truth()
        if t is None:
            return None
        return np.asarray(t.backbone_mm, dtype=float).reshape(-1, 3)

    return body


class _SimFixture:
    """Embedded simulator: 'mounting' a load restarts the pack with it, fully uncoiled."""

    def __init__(self, emb: Any, arm: Any, link: Any, wait: Any) -> None:
        self.emb, self.arm, self.link, self.wait = emb, arm, link, wait

    def mount(self, load_g: float) -> None:
        self.emb.start_pack("--payload-g", f"{load_g}", "--feed-mm", f"{self.arm.total_length_mm}")
        self.wait()


class _OperatorFixture:
    """Real pack: the operator mounts each load and confirms at the terminal."""

    def mount(self, load_g: float) -> None:
        from executive.characterisation.procedures import CharacterisationError

        if not sys.stdin.isatty():
            raise CharacterisationError("a real pack needs an operator to mount the loads: run the payload test at a terminal")
        what = "remove every test load" if load_g == 0 else f"mount {load_g:g} g at the tip"
        ans = input(f"onwing characterise: {what}, then press Enter (or type abort): ").strip().lower()
        if ans == "abort":
            raise CharacterisationError("the operator aborted the payload test")


# --------------------------------------------------------------------------- report
def _fmt(v: float, nd: int = 3) -> str:
    return "—" if v is None or (isinstance(v, float) and not math.isfinite(v)) else f"{v:.{nd}f}"


def _write_report(
    out: Path, arm: Any, setup: dict[str, Any], results: dict[str, Any], limits: dict[str, dict[str, float]]
) -> dict[str, bool]:  # noqa: C901
    import numpy as np

    from executive.characterisation.iso9283 import PAPER_TABLE_IV

    lines = [f"# Characterisation of {arm.name}", ""]
    lines += ["## Setup", ""] + [f"- {k.replace('_', ' ')}: {v}" for k, v in setup.items()] + [""]
    verdicts: dict[str, bool] = {}
    plots: list[str] = []
    if "error" in results:
        lines += [f"**INCOMPLETE: {results['error']}** — the data gathered before it are below.", ""]
    if "interrupted" in results:
        lines += [f"**INCOMPLETE: {results['interrupted']}**", ""]

    pr = results.get("payload")
    if pr is not None:
        lim = limits["payload"]
        lines += [
            "## Payload (paper VI.A, Table IV)",
            "",
            "Pose: beta2 = 30 deg, gamma2 = 90 deg, beta5 = 45, gamma5 = 210, beta9 = 70, gamma9 = 90; fully uncoiled.",
            "",
        ]
        lines += ["| load (g) | deflection (mm) | paper (mm) | error vs paper (%) |", "|---:|---:|---:|---:|"]
        errs = pr.paper_errors_pct()
        for g, d in zip(pr.loads_g, pr.deflections_mm, strict=False):
            lines.append(f"| {g:g} | {d:.3f} | {PAPER_TABLE_IV.get(g, float('nan')):.1f} | {errs.get(g, float('nan')):+.1f} |")
        ok = pr.fit is not None and not pr.error
        if pr.fit is not None:
            lines += [
                "",
                f"Linear fit: slope {pr.fit.slope:.5f} mm/g, intercept {pr.fit.intercept:.3f} mm, R² {pr.fit.r2:.5f} (n = {pr.fit.n}).",
            ]
            ok = ok and pr.fit.slope <= lim["max_slope_mm_per_g"] and pr.fit.r2 >= lim["min_r2"]
            ok = ok and all(abs(e) <= lim["paper_tolerance_pct"] for e in errs.values())
        if pr.error:
            lines += ["", f"**Stopped: {pr.error}**"]
        lines += [
            "",
            f"Limits: slope <= {lim['max_slope_mm_per_g']} mm/g, R² >= {lim['min_r2']}, each load within {lim['paper_tolerance_pct']} % of Table IV. **{'PASS' if ok else 'FAIL'}**",
            "",
        ]
        verdicts["payload"] = ok
        plots.append(_plot_payload(out, pr))
        lines += ["![payload](payload.png)", ""]

    navs = results.get("navigation")
    if navs is not None:
        lim = limits["navigation"]
        lines += ["## Navigation (paper VI.B)", ""]
        ok_all = True
        for i, nr in enumerate(navs):
            lines += [f"Path: `{nr.path_file}` (body from {nr.body_source or 'n/a'})", ""]
            if nr.stats is not None:
                lines += [
                    f"Deviation of the body from the path: max {nr.stats.max_mm:.2f} mm, RMS {nr.stats.rms_mm:.2f} mm (paper: ±10 mm).",
                    "",
                ]
                lines += ["| insertion (mm) | max deviation (mm) |", "|---:|---:|"] + [
                    f"| {a:.0f} | {b:.3f} |" for a, b in zip(nr.insertion_mm, nr.deviation_mm, strict=False)
                ]
            ok = (
                nr.stats is not None
                and not nr.error
                and nr.stats.max_mm <= lim["max_deviation_mm"]
                and nr.stats.rms_mm <= lim["max_rms_mm"]
            )
            if nr.error:
                lines += ["", f"**Stopped: {nr.error}**"]
            lines += ["", f"Limits: max <= {lim['max_deviation_mm']} mm, RMS <= {lim['max_rms_mm']} mm. **{'PASS' if ok else 'FAIL'}**", ""]
            ok_all = ok_all and ok
            plots.append(_plot_nav(out, nr, i))
            lines += [f"![navigation](navigation_{i}.png)", ""]
        verdicts["navigation"] = ok_all

    po = results.get("pose")
    if po is not None:
        lim = limits["pose"]
        lines += [
            "## Pose accuracy and repeatability (ISO 9283)",
            "",
            f"Each pose approached {po.repetitions} times from different directions.",
            "",
        ]
        ok = not po.error and bool(po.poses)
        for stage, stats in po.poses.items():
            lines += [f"### {stage.replace('_', ' ')}", "", "| pose | commanded (mm) | AP (mm) | RP (mm) |", "|---|---|---:|---:|"]
            for j, s in enumerate(stats):
                c = po.commanded_mm[stage][j]
                lines.append(f"| P{j + 1} | ({c[0]:.1f}, {c[1]:.1f}, {c[2]:.1f}) | {s.ap_mm:.4f} | {s.rp_mm:.4f} |")
                ok = ok and s.ap_mm <= lim["max_ap_mm"] and s.rp_mm <= lim["max_rp_mm"]
            lines.append("")
        if po.error:
            lines += [f"**Stopped: {po.error}**", ""]
        lines += [
            f"Limits: AP <= {lim['max_ap_mm']} mm, RP <= {lim['max_rp_mm']} mm (paper: max 1 mm positioning error). **{'PASS' if ok else 'FAIL'}**",
            "",
        ]
        verdicts["pose"] = ok

    lines += ["## Sign-off", "", "Engineer: ____________________  Date: ____________  Signature: ____________________", ""]
    (out / "report.md").write_text("\n".join(lines), encoding="utf-8")
    data = {
        k: ([asdict(x) for x in v] if isinstance(v, list) else (asdict(v) if hasattr(v, "__dataclass_fields__") else v))
        for k, v in results.items()
    }
    (out / "data.json").write_text(
        json.dumps(data, indent=1, default=lambda o: o.tolist() if isinstance(o, np.ndarray) else str(o)), encoding="utf-8"
    )
    _write_rrd(out, results)
    return verdicts


def _plot_payload(out: Path, pr: Any) -> str:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from executive.characterisation.iso9283 import PAPER_TABLE_IV

    fig, ax = plt.subplots(figsize=(6, 4))
    ax.plot(list(PAPER_TABLE_IV), list(PAPER_TABLE_IV.values()), "s--", label="paper, Table IV")
    ax.plot(pr.loads_g, pr.deflections_mm, "o", label="measured")
    if pr.fit is not None:
        xs = [0.0, max(pr.loads_g)]
        ax.plot(xs, [pr.fit.slope * x + pr.fit.intercept for x in xs], "-", label=f"fit {pr.fit.slope:.4f} mm/g, R² {pr.fit.r2:.4f}")
    ax.set_xlabel("end load (g)")
    ax.set_ylabel("tip deflection (mm)")
    ax.grid(True, alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(out / "payload.png", dpi=100)
    plt.close(fig)
    return "payload.png"


def _plot_nav(out: Path, nr: Any, i: int) -> str:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4))
    ax.plot(nr.insertion_mm, nr.deviation_mm, "-o", ms=3, label="max body deviation")
    ax.axhline(10.0, color="r", ls="--", label="paper: ±10 mm")
    ax.set_xlabel("insertion (mm)")
    ax.set_ylabel("deviation from path (mm)")
    ax.grid(True, alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(out / f"navigation_{i}.png", dpi=100)
    plt.close(fig)
    return f"navigation_{i}.png"


def _write_rrd(out: Path, results: dict[str, Any]) -> None:
    import numpy as np
    import rerun as rr

    rec = rr.RecordingStream("onwing_characterise")
    rec.save(str(out / "characterise.rrd"))
    pr = results.get("payload")
    if pr is not None and pr.loads_g:
        rec.send_columns(
            "characterise/payload/deflection_mm",
            indexes=[rr.TimeColumn("load_g", sequence=np.asarray(pr.loads_g, dtype=np.int64))],
            columns=rr.Scalars.columns(scalars=np.asarray(pr.deflections_mm)),
        )
    for i, nr in enumerate(results.get("navigation") or []):
        if nr.insertion_mm:
            rec.send_columns(
                f"characterise/navigation_{i}/deviation_mm",
                indexes=[rr.TimeColumn("insertion_mm", sequence=np.round(nr.insertion_mm).astype(np.int64))],
                columns=rr.Scalars.columns(scalars=np.asarray(nr.deviation_mm)),
            )
    po = results.get("pose")
    if po is not None:
        for stage, pts in po.attained_mm.items():
            for j, x in enumerate(pts):
                rec.log(f"characterise/pose/{stage}/P{j + 1}/attained", rr.Points3D(np.asarray(x), radii=0.01), static=True)
                rec.log(f"characterise/pose/{stage}/P{j + 1}/commanded", rr.Points3D([po.commanded_mm[stage][j]], radii=0.05), static=True)
    rec.flush()
    rec.disconnect()
