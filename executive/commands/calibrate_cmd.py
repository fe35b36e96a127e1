"""``onwing calibrate``: identify an arm's parameters on its pack and write a calibrated robot file.

Examples::

    onwing calibrate --out runs/cal/calibrated.yaml --report runs/cal           # embedded simulator, as-built arm 0
    onwing calibrate --as-built 11 --out cal11.yaml --report runs/cal11
    onwing calibrate --connect tcp/10.0.0.5:7447 --id r1 --out r1.yaml           # a real pack and its tip tracker

The pack moves through the identification poses (``executive.characterisation.calibration``:
sweeps, random poses, partial feeds, payloads), the tip tracker measures the TCP at each, the
controller's model is fitted to the measurements (``executive.characterisation.identification``)
and the robot file is written with the identified values (``executive.characterisation.robot_file``),
then read back and checked against the fit with the controller's own compiled models. The report
folder gets ``report.json``, ``report.md``, ``report.png``, ``pack.log`` and, on the simulator, the
as-built arm it simulated (``as_built.yaml``, with its values in the model's terms: the truth the
report compares with). Exit codes: 0 done, 1 the moves or the fit did not finish (the report says
why; no robot file is written without a fit), 2 bad arguments or files.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

from executive.embedded import DEFAULT_AS_BUILT, as_built_spec

__all__ = ["add_arguments", "main"]

#: fewer measurements than this and no fit is attempted
MIN_MEASUREMENTS = 12


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``onwing calibrate``."""
    from executive.characterisation.identification import GROUP_NAMES

    parser.add_argument("--robot", metavar="FILE", help="robot file to calibrate (default: the shipped slender_25dof.yaml)")
    parser.add_argument("--out", required=True, metavar="FILE", help="the calibrated robot file to write")
    parser.add_argument("--report", default=None, metavar="DIR", help="report folder (default runs/calibrate-<timestamp>)")
    parser.add_argument(
        "--connect", metavar="ENDPOINT", help="router of a real pack with a tip tracker (default: start the embedded simulator)"
    )
    parser.add_argument("--id", default="r1", dest="robot_id", help="robot id (default r1)")
    parser.add_argument(
        "--as-built",
        default=DEFAULT_AS_BUILT,
        metavar="SEED|FILE|nominal|physics",
        help=f"the embedded simulator's arm as built (default {DEFAULT_AS_BUILT}; docs/as-built.md)",
    )
    parser.add_argument(
        "--groups",
        default="all",
        help=f"comma-separated parameter groups to identify (default all but bend_compliance_scale: {', '.join(GROUP_NAMES)})",
    )
    parser.add_argument(
        "--measurements",
        metavar="FILE",
        help="fit the measurements of an earlier run (its report's measurements.json) instead of moving the arm",
    )
    parser.add_argument("--quick", action="store_true", help="a short plan: full feed, unloaded, fewer poses (for the groups it informs)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the plan's random poses (default 0)")
    parser.add_argument("--tracker-noise-mm", type=float, default=0.02, help="the embedded simulator's tracker noise, mm (default 0.02)")
    parser.add_argument("--samples", type=int, default=5, help="tracker samples averaged per approach (default 5)")
    parser.add_argument("--clock", default="lockstep", help="embedded simulator clock (default lockstep)")
    parser.add_argument("--pack-timeout", type=float, default=20.0, help="seconds to wait for the pack to appear")
    parser.add_argument("--tracker-timeout", type=float, default=2.0, help="seconds without a tracker sample before the moves stop")
    parser.add_argument(
        "--no-check",
        action="store_true",
        help="do not check the written file with the controller's compiled models (compiling them takes tens of seconds once)",
    )


def _err(text: str) -> None:
    print(f"onwing calibrate: {text}", file=sys.stderr, flush=True)


def _say(text: str) -> None:
    print(f"onwing calibrate: {text}", flush=True)


def _groups(spec: str, quick: bool) -> list[str]:
    from executive.characterisation.identification import GROUPS

    names = [g.name for g in GROUPS]
    if spec.strip() == "all":
        return [g.name for g in GROUPS if g.default and not (quick and g.needs)]
    asked = [s.strip() for s in spec.split(",") if s.strip()]
    aliases = {n.replace("_rad", "_deg"): n for n in names}
    out = [aliases.get(a, a) for a in asked]
    bad = [a for a, o in zip(asked, out, strict=True) if o not in names]
    if bad or not out:
        raise ValueError(f"unknown parameter group(s) {', '.join(bad) or '(none given)'}: choose from {', '.join(aliases)}")
    if quick:
        need = [o for o in out if next(g for g in GROUPS if g.name == o).needs]
        if need:
            raise ValueError(f"--quick measures no partial feeds or payloads, which {', '.join(need)} need: leave --quick out")
    return out


def main(args: argparse.Namespace) -> int:
    """Run the identification moves, fit, write the calibrated robot file and the report."""
    from skills.models.arm import DEFAULT_ROBOT, Arm
    from skills.yamlio import FileError

    try:
        groups = _groups(args.groups, args.quick)
        if args.connect is None:
            args.as_built = as_built_spec(args.as_built)
        if args.samples < 1:
            raise ValueError("--samples must be at least 1")
        if not args.tracker_noise_mm >= 0.0:
            raise ValueError("--tracker-noise-mm must be >= 0")
    except ValueError as exc:
        _err(str(exc))
        return 2
    robot_file = Path(args.robot) if args.robot else DEFAULT_ROBOT
    try:
        arm = Arm.load(robot_file)
    except FileError as exc:
        _err(str(exc))
        return 2
    out_file = Path(args.out)
    report = Path(args.report) if args.report else Path("runs") / f"calibrate-{time.strftime('%Y%m%d-%H%M%S')}"
    try:
        report.mkdir(parents=True, exist_ok=True)
        out_file.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        _err(f"cannot create {report} or {out_file.parent}: {exc}")
        return 2
    started = time.strftime("%Y-%m-%d %H:%M:%S")
    setup: dict[str, Any] = {
        "robot_file": str(robot_file),
        "robot": arm.name,
        "pack": args.connect or f"embedded simulator ({args.clock}), as built: {args.as_built}, tracker noise {args.tracker_noise_mm:g} mm",
        "robot_id": args.robot_id,
        "plan": "quick" if args.quick else "full",
        "plan_seed": args.seed,
        "groups": ", ".join(groups),
        "started": started,
    }
    try:
        if args.measurements:  # an earlier run's: its truth, if it was on a simulator, is beside it
            beside = Path(args.measurements).parent / "as_built.yaml"
            truth_file = beside if beside.is_file() else None
        else:
            truth_file = _write_truth(args, robot_file, report) if args.connect is None else None
    except RuntimeError as exc:
        _err(str(exc))
        return 2
    return _calibrate(args, arm, robot_file, groups, out_file, report, setup, truth_file)


def _write_truth(args: argparse.Namespace, robot_file: Path, report: Path) -> Path | None:
    """Have the simulator write the as-built arm it will simulate into the report (with its model equivalent)."""
    if args.as_built == "nominal":
        return None
    path = report / "as_built.yaml"
    env = dict(os.environ)
    repo = str(Path(__file__).resolve().parents[2])
    env["PYTHONPATH"] = os.pathsep.join([repo, *([env["PYTHONPATH"]] if env.get("PYTHONPATH") else [])])
    cmd = [sys.executable, "-m", "hw_sim", "--robot", str(robot_file), "--as-built", args.as_built, "--write-as-built", str(path)]
    proc = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=600, stdin=subprocess.DEVNULL)
    if proc.returncode != 0:
        raise RuntimeError(f"the simulator could not write its as-built arm: {(proc.stderr or proc.stdout).strip()}")
    return path


def _calibrate(
    args: argparse.Namespace,
    arm: Any,
    robot_file: Path,
    groups: list[str],
    out_file: Path,
    report: Path,
    setup: dict[str, Any],
    truth_file: Path | None,
) -> int:
    import numpy as np

    from executive.characterisation import calibration as CAL
    from executive.characterisation import identification as I
    from executive.characterisation.calibration_report import read_truth, write_report
    from skills.yamlio import FileError

    if args.measurements:
        try:
            data = CAL.load_measurements(Path(args.measurements), arm)
        except ValueError as exc:
            _err(str(exc))
            return 2
        error = data.error
        setup["measurements"] = f"{args.measurements} (an earlier run's: the arm did not move)"
    else:
        runs = CAL.calibration_plan(arm, quick=args.quick, seed=args.seed)
        setup["poses"] = f"{CAL.plan_size(runs)} (each approached from below and above)"
        _say(f"{CAL.plan_size(runs)} poses in {len(runs)} run(s); report {report}")
        t0 = time.monotonic()
        data, error = _measure(args, arm, robot_file, runs, report)
        setup["moves_wall_s"] = round(time.monotonic() - t0, 1)
        setup["moves_pack_s"] = round(data.sim_time_s, 1)
        CAL.save_measurements(report / "measurements.json", data, setup)
    extra: dict[str, Any] = {"error": error}
    labels = [m.label for m in data.measurements]
    truth = None
    if truth_file is not None:
        try:
            truth = read_truth(truth_file, arm.as_designed())
        except FileError as exc:
            extra["truth_error"] = str(exc)
    elif args.connect is None and not args.measurements and args.as_built == "nominal":  # the design itself is the truth
        truth = dict(I.nominal_values(arm.as_designed()))
    if len(data.measurements) < MIN_MEASUREMENTS:
        extra["error"] = error or f"only {len(data.measurements)} measurements"
        write_report(report, arm, setup, None, truth, data.hysteresis_mm, labels, extra)
        _err(f"{extra['error']}: no fit (report {report / 'report.md'})")
        return 1
    if error:
        _err(f"the moves stopped early: {error}")
    _say(f"{len(data.measurements)} poses measured; fitting {len(groups)} groups ...")
    t1 = time.monotonic()
    model = I.MeasurementModel(arm, data.measurements)
    result = I.fit(model, groups, noise_mm=args.tracker_noise_mm / max(1.0, np.sqrt(args.samples)), log=_say)
    setup["fit_s"] = round(time.monotonic() - t1, 1)
    identified = (
        f"{setup['started']} by onwing calibrate: {len(data.measurements)} tracked poses on {setup['pack']}; groups {setup['groups']}"
    )
    calibrated = I.calibrated_arm(arm, result.values, identified=identified)
    header = [
        f"identified {setup['started']} by onwing calibrate from {robot_file}",
        f"on {setup['pack']}, robot id {args.robot_id}: {len(data.measurements)} tracked poses ({setup['plan']} plan, seed {args.seed})",
        f"fit residual {np.sqrt(np.mean(result.residual_after_mm**2)):.3f} mm RMS (before {np.sqrt(np.mean(result.residual_before_mm**2)):.3f}); report {report}",
        "the fields below hold the identified values where calibration has them; calibration: holds the rest (docs/as-built.md)",
    ]
    from executive.characterisation.robot_file import write_calibrated

    try:
        written = write_calibrated(robot_file, calibrated, out_file, header)
    except (FileError, ValueError, OSError) as exc:
        extra["error"] = "; ".join(filter(None, [error, f"cannot write {out_file}: {exc}"]))
        write_report(report, arm, setup, result, truth, data.hysteresis_mm, labels, extra)
        _err(extra["error"])
        return 1
    if not args.no_check:
        extra.update(_check(written, model, result))
    summary = write_report(report, arm, setup, result, truth, data.hysteresis_mm, labels, extra)
    r = summary["residual_mm"]
    _say(f"wrote {out_file}: residual {r['before_rms']:.3f} -> {r['after_rms']:.3f} mm RMS")
    if "average_reduction" in summary:
        _say(f"parameter error against the truth: {100 * summary['average_reduction']:.0f} % lower on average over the groups")
    _say(f"report {report / 'report.md'}")
    return 1 if error else 0


def _measure(args: argparse.Namespace, arm: Any, robot_file: Path, runs: list[Any], report: Path) -> tuple[Any, str]:
    """Start (or connect to) the pack and carry out the plan; returns (the data, why it stopped early or "")."""
    from executive.characterisation import calibration as CAL
    from executive.characterisation import procedures as C
    from executive.embedded import EmbeddedPack
    from executive.packlink import PackLink
    from skills.pack.link import LinkError

    data = CAL.CalibrationData()
    emb: EmbeddedPack | None = None
    link: PackLink | None = None
    holder: dict[str, Any] = {}
    try:
        if args.connect is None:
            emb = EmbeddedPack(
                robot_file,
                args.robot_id,
                clock=args.clock,
                log_path=report / "pack.log",
                extra_args=["--tracker", "--as-built", args.as_built, "--tracker-noise-mm", f"{args.tracker_noise_mm}"],
            )
            try:
                endpoint = emb.start()
            except LinkError as exc:
                return data, f"cannot start the embedded router: {exc}"
        else:
            endpoint = args.connect
        try:
            link = PackLink(endpoint, args.robot_id)
        except (LinkError, ValueError) as exc:
            return data, f"cannot connect to {endpoint}: {exc}"

        def wait_pack() -> None:
            assert link is not None
            if not EmbeddedPack.wait(link, args.pack_timeout, emb.pack_exited if emb else None):
                raise C.CharacterisationError(f"no pack {args.robot_id!r} answered within {args.pack_timeout:.0f} s at {endpoint}")

        def mount_tracker() -> None:
            assert link is not None
            if "tracker" in holder:
                holder["tracker"].close()
            holder["tracker"] = C.Tracker(link.session, link.keys, timeout_s=args.tracker_timeout)
            lockstep = bool(link.advance(0.001).ok)  # a lockstep pack (a simulator) accepts advance
            holder["mover"] = C.Mover(link, arm, lockstep=lockstep, settle_tol_mm=0.002)

        fixture: C.LoadFixture = (
            _SimFixture(emb, arm, wait_pack, mount_tracker) if emb is not None else _OperatorFixture(wait_pack, mount_tracker)
        )
        last = [0]

        def progress(done: int, total: int, label: str) -> None:
            if done * 10 // total > last[0] or done == total:
                last[0] = done * 10 // total
                _say(f"  {done}/{total} poses ({label})")

        CAL.run_calibration(
            arm,
            runs,
            lambda: holder["mover"],
            lambda: holder["tracker"],
            fixture,
            samples=args.samples,
            data=data,
            progress=progress,
        )
        return data, data.error
    except (C.CharacterisationError, LinkError) as exc:
        return data, str(exc)
    except KeyboardInterrupt:
        return data, "stopped by the operator (Ctrl-C)"
    finally:
        if "tracker" in holder:
            holder["tracker"].close()
        if link is not None:
            link.close()
        if emb is not None:
            emb.close()


def _check(written: Any, model: Any, result: Any) -> dict[str, str]:
    """The written file's own compiled models against the fit's at the unloaded full-feed poses."""
    import numpy as np

    from skills.models import insertion

    t0 = time.monotonic()
    ms = [(i, m) for i, m in enumerate(model.ms) if m.payload_g == 0.0 and m.feed_mm >= written.total_length_mm - 1.0]
    if not ms:
        return {}
    insertion.shape_from_spools(written, ms[0][1].encoder_mm, insertion.arm_feed_mm(written, ms[0][1].drum_mm))
    compile_s = time.monotonic() - t0
    fit_tcp = model.tcp(result.values)
    worst = 0.0
    for i, m in ms:
        tcp = insertion.shape_from_spools(written, m.encoder_mm, insertion.arm_feed_mm(written, m.drum_mm)).tcp_pose[:3, 3]
        worst = max(worst, float(np.linalg.norm(tcp - fit_tcp[i])))
    return {
        "compile": f"The calibrated file's models (kinematics, cables, spools, statics) compiled or loaded from the cache in {compile_s:.1f} s "
        "(a new file compiles them once; the solvers compile theirs when first used).",
        "check": f"The controller's own compiled models with the written file reproduce the fit's model within {worst:.4f} mm "
        f"at the {len(ms)} unloaded full-feed poses.",
    }


class _SimFixture:
    """Embedded simulator: each run restarts the pack fully fed, with its payload and a fresh tracker seed."""

    def __init__(self, emb: Any, arm: Any, wait: Any, remount: Any) -> None:
        self.emb, self.arm, self.wait, self.remount = emb, arm, wait, remount
        self.count = 0

    def mount(self, load_g: float) -> None:
        self.emb.start_pack(
            "--payload-g", f"{load_g}", "--feed-mm", f"{self.arm.as_designed().total_length_mm}", "--tracker-seed", f"{self.count}"
        )
        self.count += 1
        self.wait()
        self.remount()


class _OperatorFixture:
    """Real pack: the operator mounts each load (and leaves the arm fully fed) and confirms at the terminal."""

    def __init__(self, wait: Any, remount: Any) -> None:
        self.wait, self.remount = wait, remount
        self.first = True

    def mount(self, load_g: float) -> None:
        from executive.characterisation.procedures import CharacterisationError

        if not (self.first and load_g == 0.0):
            if not sys.stdin.isatty():
                raise CharacterisationError("a real pack needs an operator to mount the loads: run the calibration at a terminal")
            what = "remove every test load" if load_g == 0 else f"mount {load_g:g} g at the tip"
            ans = input(f"onwing calibrate: feed the arm fully out, {what}, then press Enter (or type abort): ").strip().lower()
            if ans == "abort":
                raise CharacterisationError("the operator aborted the calibration")
        self.first = False
        self.wait()
        self.remount()
