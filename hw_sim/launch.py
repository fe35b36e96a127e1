"""``onwing sim`` / ``python -m hw_sim``: run the simulated actuation pack as a Zenoh node.

Examples::

    onwing router --listen tcp/127.0.0.1:7447 &
    onwing sim --id r1 --connect tcp/127.0.0.1:7447 --clock lockstep
    onwing sim --id r1 --listen tcp/127.0.0.1:7450 --clock realtime   # peer, no router

With ``--connect`` the pack is a Zenoh client of a router (the normal set-up: the executive
and operators meet it there); with only ``--listen`` it is a peer that others connect to
directly (two-node set-ups). Exit codes: 0 stopped by SIGTERM/SIGINT, 2 bad arguments or
files, or the Zenoh session could not be opened.
"""

from __future__ import annotations

import argparse
import logging
import os
import signal
import sys
import threading
from pathlib import Path
from typing import Any

__all__ = ["add_arguments", "main"]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``onwing sim``."""
    parser.add_argument("--robot", metavar="FILE", help="robot file (default: the shipped slender_25dof.yaml)")
    parser.add_argument("--id", default="r1", dest="robot_id", help="robot id in the key expressions (default r1)")
    parser.add_argument(
        "--connect", action="append", default=[], metavar="ENDPOINT", help="router endpoint, e.g. tcp/127.0.0.1:7447 (repeatable)"
    )
    parser.add_argument("--listen", action="append", default=[], metavar="ENDPOINT", help="listen as a peer on this endpoint (repeatable)")
    parser.add_argument("--clock", default="lockstep", help="lockstep (default), realtime or xN (N times real time)")
    parser.add_argument("--world", metavar="FILE", help="world file: enables cameras and material removal")
    parser.add_argument(
        "--turning-tool",
        metavar="STAGE",
        help="also simulate a turning tool on this rotor stage of the world (e.g. ipc_r1), with its own keys and liveliness",
    )
    parser.add_argument("--fault-injection", action="store_true", help="serve the fault-injection key (tests only)")
    parser.add_argument(
        "--tracker",
        action="store_true",
        help="publish the true TCP position on tracker/tip, as an external tip tracker would (characterise)",
    )
    parser.add_argument(
        "--tracker-noise-mm",
        type=float,
        default=0.02,
        help="the tracker's measurement noise, a normal error of this sd on each coordinate, mm (default 0.02; 0: exact)",
    )
    parser.add_argument("--tracker-seed", type=int, default=0, help="seed of the tracker's noise (default 0)")
    parser.add_argument("--telemetry-hz", type=float, default=500.0, help="telemetry rate (default 500; lockstep: per second of sim time)")
    parser.add_argument(
        "--watchdog-ms", type=float, default=200.0, help="hold the arm after this long without a command (sim time; 0 = off)"
    )
    parser.add_argument("--payload-g", type=float, default=0.0, help="payload at the TCP besides the end-effector, g (default 0)")
    parser.add_argument("--feed-mm", type=float, default=0.0, help="initial drum feed, mm (default 0: tip at the guide exit)")
    parser.add_argument(
        "--as-built",
        default="nominal",
        metavar="SEED|FILE|nominal|physics",
        help="the arm as built: a seed draws one (docs/as-built.md), a file reads one, 'physics' is the robot file's "
        "values with the physics the controller leaves out, 'nominal' (default) the robot file's perfect arm",
    )
    parser.add_argument(
        "--write-as-built",
        metavar="FILE",
        help="write the --as-built arm to FILE (YAML, to read and edit) and exit without starting the pack",
    )
    parser.add_argument(
        "--zenoh-config", metavar="FILE", help="zenoh JSON5 config to start from (TLS, credentials); endpoints still come from the options"
    )
    parser.add_argument("--log-level", default="info", choices=["debug", "info", "warning", "error"], help="log level (stderr)")


def main(args: argparse.Namespace) -> int:
    """Run the pack until SIGTERM or SIGINT.

    The signal handlers are installed first thing, so a stop asked for during start-up is
    honoured as soon as the node exists. Once the node has closed its Zenoh session the
    process leaves at once (``os._exit`` after flushing): the interpreter's teardown of the
    numerical libraries would otherwise take a few hundred ms more than the 1 s budget allows
    on a busy machine.
    """
    logging.basicConfig(level=args.log_level.upper(), format="%(asctime)s hw_sim %(levelname)s %(message)s", stream=sys.stderr)
    log = logging.getLogger("hw_sim")
    stop_requested = threading.Event()
    holder: list[Any] = []

    def on_signal(signum: int, _frame: object) -> None:
        log.info("signal %d: stopping", signum)
        stop_requested.set()
        if holder:
            holder[0].stop()

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    code = _run(args, log, stop_requested, holder)
    if holder:  # the node ran and closed its session: nothing is left that needs a teardown
        logging.shutdown()
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(code)
    return code


def _run(args: argparse.Namespace, log: logging.Logger, stop_requested: threading.Event, holder: list[Any]) -> int:
    from hw_sim.as_built import resolve as resolve_as_built
    from hw_sim.node import PackNode, parse_clock
    from skills.models.arm import Arm
    from skills.pack import netconfig
    from skills.pack.protocol import Keys
    from skills.yamlio import FileError

    try:
        clock = parse_clock(args.clock)
        Keys(args.robot_id)
        if not args.connect and not args.listen:
            args.connect = [netconfig.DEFAULT_ENDPOINT]
        if args.connect and not args.listen:
            cfg = netconfig.client_config(args.connect)
        else:
            cfg = netconfig.peer_config(args.listen, args.connect)
        zconf = netconfig.zenoh_config(cfg, args.zenoh_config)
        # the pack is built to the design: a calibrated robot file's identified values are the
        # controller's knowledge of the arm, not the arm (docs/as-built.md, Calibration)
        arm = (Arm.load(args.robot) if args.robot else Arm.default()).as_designed()
        robot_sha256 = arm.design_sha256()
        if args.telemetry_hz <= 0 or args.telemetry_hz > 5000:
            raise ValueError(f"--telemetry-hz {args.telemetry_hz:g} out of range (0, 5000]")
        if args.watchdog_ms < 0:
            raise ValueError("--watchdog-ms must be >= 0")
        as_built = resolve_as_built(args.as_built, arm)
        if args.write_as_built:
            if as_built is None:
                raise ValueError("--write-as-built needs --as-built SEED, FILE or physics (the nominal arm is the robot file itself)")
            from hw_sim.equivalent import model_equivalent

            as_built.write(Path(args.write_as_built), equivalent=model_equivalent(arm, as_built))
            print(f"onwing sim: wrote the as-built arm ({as_built.source}) to {args.write_as_built}")
            return 0
    except (ValueError, FileError, OSError) as exc:
        print(f"onwing sim: {exc}", file=sys.stderr)
        return 2
    env: Any = None
    if args.world:
        try:
            from hw_sim.environment import SimEnvironment
            from skills.world import load_world

            env = SimEnvironment(load_world(args.world), arm)
        except FileError as exc:
            print(f"onwing sim: {exc}", file=sys.stderr)
            return 2
        except (ImportError, OSError, ValueError) as exc:
            print(f"onwing sim: cannot load the world {args.world}: {exc}", file=sys.stderr)
            return 2
    try:
        from hw_sim.sim import PackSim

        sim = PackSim(
            arm,
            lockstep=clock.lockstep,
            payload_g=args.payload_g,
            telemetry_hz=args.telemetry_hz,
            watchdog_s=args.watchdog_ms / 1000.0,
            feed0_mm=args.feed_mm,
            fault_injection=args.fault_injection,
            tracker=args.tracker,
            tracker_noise_mm=args.tracker_noise_mm,
            tracker_seed=args.tracker_seed,
            env=env,
            as_built=as_built,
        )
    except ImportError as exc:
        print(f"onwing sim: the arm models are not available ({exc})", file=sys.stderr)
        return 2
    except ValueError as exc:
        print(f"onwing sim: {exc}", file=sys.stderr)
        return 2
    if args.turning_tool:
        if env is None:
            print("onwing sim: --turning-tool needs --world (the stage it turns)", file=sys.stderr)
            return 2
        from hw_sim.turning_tool import TurningToolSim

        try:
            sim.turning = TurningToolSim(args.turning_tool, env, fault_injection=args.fault_injection)
        except KeyError as exc:
            print(f"onwing sim: --turning-tool {args.turning_tool}: {exc.args[0]}", file=sys.stderr)
            return 2
    node = PackNode(sim, args.robot_id, zconf, clock, robot_sha256=robot_sha256)
    holder.append(node)
    if stop_requested.is_set():
        return 0
    return node.run()
