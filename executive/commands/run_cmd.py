"""``onwing run MISSION.yaml``: validate, bring up the pack, run the mission, summarise.

Steps: check the mission (exit 2 on any problem, nothing started); unless ``--connect`` (or
the file's ``pack: {connect: ...}``) names a router, start an embedded Zenoh router on a
loopback port and the simulated pack (``python -m hw_sim``) as a subprocess; connect the
pack link, wait for the pack; open the Rerun recording and the journal in ``--out``
(``runs/<mission>-<timestamp>.rrd`` / ``.jsonl``); serve remote control; tick the tree
with the progress on stderr (``executive.progress``); print a one-screen summary. Exit 0 on
success, 1 on a mission failure (or a pack that cannot be reached), 2 on a bad mission file or
argument.

Ctrl-C pauses the mission (the pack holds) and asks whether to resume or abort (without a
terminal it aborts; a second Ctrl-C aborts). SIGTERM aborts. The router, the pack process
and every Zenoh session are closed on every way out.
"""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

from executive.embedded import DEFAULT_AS_BUILT, as_built_spec, die_with_parent, free_port, stop_process
from executive.schema import TOP_LEVEL

#: the mission's tick_hz parameter: its range and default bound --tick-hz too
_TICK_HZ = next(p for p in TOP_LEVEL if p.name == "tick_hz")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``onwing run``."""
    parser.add_argument("mission", help="mission file")
    parser.add_argument(
        "--headless",
        action="store_true",
        help="no live viewer: the default, display or not (--viewer or --connect-viewer opens one); the recording is written either way",
    )
    parser.add_argument("--viewer", action="store_true", help="spawn the live Rerun viewer as well as writing the recording")
    parser.add_argument(
        "--connect-viewer",
        default=None,
        metavar="URL",
        help="stream live to a running Rerun viewer (e.g. rerun+http://127.0.0.1:9876/proxy); one that does not answer is an error before the run",
    )
    parser.add_argument("--clock", default="lockstep", help="lockstep (default), realtime or xN (N times real time)")
    parser.add_argument(
        "--connect", default=None, metavar="ENDPOINT", help="use the pack behind this Zenoh router instead of an embedded one"
    )
    parser.add_argument("--id", default=None, dest="robot_id", help="robot id (default: the mission's pack.robot_id, r1)")
    parser.add_argument(
        "--tick-hz",
        type=float,
        default=None,
        help=f"tick rate on the mission clock, {_TICK_HZ.minimum:g}..{_TICK_HZ.maximum:g} (default: the mission's tick_hz, {_TICK_HZ.default:g})",
    )
    parser.add_argument("--out", type=Path, default=Path("runs"), help="folder for the recording, journal and pack log (default runs/)")
    parser.add_argument(
        "--zenoh-config",
        default=None,
        metavar="FILE",
        help="zenoh JSON5 client config (credentials, TLS), e.g. deploy/secure/clients/executive.json5",
    )
    parser.add_argument("--listen", default=None, metavar="ENDPOINT", help="embedded router endpoint (default tcp/127.0.0.1:<free port>)")
    parser.add_argument("--no-record", action="store_true", help="do not write a Rerun recording")
    parser.add_argument("--fault-injection", action="store_true", help="start the embedded pack with fault injection (tests)")
    parser.add_argument(
        "--as-built",
        default=DEFAULT_AS_BUILT,
        metavar="SEED|FILE|nominal|physics",
        help=f"the embedded simulator's arm as built (default {DEFAULT_AS_BUILT}: a typical as-built arm; docs/as-built.md)",
    )
    parser.add_argument("--pack-timeout", type=float, default=60.0, help="seconds to wait for the pack to come up")
    parser.add_argument("--max-ticks", type=int, default=None, help=argparse.SUPPRESS)


def _say(text: str) -> None:
    print(text, file=sys.stderr, flush=True)


class _Stack:
    """Cleanup actions, run in reverse order whatever happens (each guarded)."""

    def __init__(self) -> None:
        self._fns: list[tuple[str, Any]] = []

    def push(self, what: str, fn: Any) -> None:
        self._fns.append((what, fn))

    def close(self) -> None:
        while self._fns:
            what, fn = self._fns.pop()
            try:
                fn()
            except Exception as exc:  # noqa: BLE001 - keep cleaning up
                _say(f"onwing run: cleanup of {what} failed: {exc}")


def _tail(path: Path, n: int = 3000) -> str:
    try:
        return path.read_text(encoding="utf-8", errors="replace")[-n:]
    except OSError:
        return ""


def main(args: argparse.Namespace) -> int:  # noqa: C901 - the steps of a run, in order
    """Validate and run one mission; returns the exit code."""
    from executive.clock import parse_clock_mode
    from executive.mission import check_mission

    try:
        parse_clock_mode(args.clock)
        args.as_built = as_built_spec(args.as_built)
    except ValueError as exc:
        _say(f"onwing run: {exc}")
        return 2
    assert _TICK_HZ.minimum is not None and _TICK_HZ.maximum is not None
    if args.tick_hz is not None and not _TICK_HZ.minimum <= args.tick_hz <= _TICK_HZ.maximum:
        _say(
            f"onwing run: --tick-hz {args.tick_hz:g} is out of range [{_TICK_HZ.minimum:g}, {_TICK_HZ.maximum:g}] Hz (the mission's tick_hz range)"
        )
        return 2
    why = _viewer_options_problem(args)
    if why:
        _say(f"onwing run: {why}")
        return 2
    _say(f"onwing run: checking {args.mission}")
    mission, errors = check_mission(args.mission)
    if errors or mission is None:
        for e in errors:
            _say(str(e))
        _say(f"{args.mission}: {len(errors)} problem{'s' if len(errors) != 1 else ''}; nothing was started")
        return 2
    if args.connect_viewer:
        why = _viewer_unreachable(args.connect_viewer)
        if why:
            _say(f"onwing run: {why}; nothing was started")
            return 2
    from skills.pack import netconfig
    from skills.pack.protocol import Keys

    robot_id = args.robot_id or mission.pack.robot_id
    connect = args.connect or mission.pack.connect
    try:
        Keys(robot_id)
        if connect:
            netconfig.check_endpoint(connect)
        if args.listen:
            netconfig.check_endpoint(args.listen)
    except ValueError as exc:
        _say(f"onwing run: {exc}")
        return 2
    stack = _Stack()
    try:
        return _run(args, mission, robot_id, connect, stack)
    finally:
        stack.close()


def _viewer_options_problem(args: argparse.Namespace) -> str:
    """Why the viewer options contradict each other ("" when they do not)."""
    live = [o for o, on in (("--viewer", args.viewer), ("--connect-viewer", bool(args.connect_viewer))) if on]
    if args.headless and live:
        return f"--headless (no live viewer) contradicts {' and '.join(live)}: give one or the other"
    if args.no_record and live:
        return f"{' and '.join(live)} show the recording, which --no-record turns off: drop one"
    return ""


def _viewer_unreachable(url: str) -> str:
    """Why ``--connect-viewer URL`` cannot be streamed to ("" when a viewer answers there)."""
    from executive.recording import RecordingError, normalise_viewer_url
    from executive.recording.viewer import check_reachable

    try:
        check_reachable(normalise_viewer_url(url))
    except RecordingError as exc:
        return str(exc)
    except ValueError:  # urllib on a port that is not a number
        return f"viewer URL {url!r} is not valid (use rerun+http://HOST:PORT/proxy or HOST:PORT)"
    return ""


def _run(args: argparse.Namespace, mission: Any, robot_id: str, connect: str | None, stack: _Stack) -> int:  # noqa: C901
    from executive import tree as T
    from executive.clock import MissionClock
    from executive.journal import Journal
    from executive.packlink import PackLink, open_session
    from executive.progress import RunProgress
    from executive.remote import RemoteServer
    from executive.runner import Executive
    from executive.safety import SafetyLimits, SafetyMonitor
    from skills.pack import netconfig
    from skills.pack.link import LinkError

    stamp = time.strftime("%Y%m%d-%H%M%S")
    out: Path = args.out
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        _say(f"onwing run: cannot create {out}: {exc}")
        return 2
    base = out / f"{mission.name}-{stamp}"
    progress = RunProgress(mission.name, mission.text).start()  # stderr: live on a terminal, plain lines otherwise
    stack.push("progress", progress.stop)
    progress.phase("starting the simulated pack" if connect is None else f"connecting to the pack at {connect}")
    pack_proc: subprocess.Popen[Any] | None = None
    pack_log = base.with_suffix(".pack.log")
    if connect is None:
        endpoint = args.listen or f"tcp/127.0.0.1:{free_port()}"
        try:
            router = open_session(netconfig.router_config([endpoint]))
        except LinkError as exc:
            _say(f"onwing run: cannot start the embedded router on {endpoint}: {exc}")
            return 1
        stack.push("router", router.close)
        cmd = [
            sys.executable,
            "-m",
            "hw_sim",
            "--robot",
            str(mission.robot_file),
            "--id",
            robot_id,
            "--connect",
            endpoint,
            "--clock",
            args.clock,
        ]
        if args.clock == "lockstep":
            # one telemetry frame per tick: in lockstep nothing reads the frames in between,
            # and ten per tick cost the pack and the link's subscriber most of a tick
            cmd += ["--telemetry-hz", f"{args.tick_hz or mission.tick_hz:g}"]
        if mission.world_file is not None:
            cmd += ["--world", str(mission.world_file)]
        if args.fault_injection:
            cmd.append("--fault-injection")
        cmd += ["--as-built", args.as_built]
        logf = pack_log.open("wb")
        stack.push("pack log", logf.close)
        env = dict(os.environ)
        repo = str(Path(__file__).resolve().parents[2])
        env["PYTHONPATH"] = os.pathsep.join([repo, *([env["PYTHONPATH"]] if env.get("PYTHONPATH") else [])])
        pack_proc = subprocess.Popen(
            cmd,
            stdout=logf,
            stderr=subprocess.STDOUT,
            stdin=subprocess.DEVNULL,
            env=env,
            start_new_session=True,
            preexec_fn=die_with_parent,
        )
        stack.push("pack process", lambda: stop_process(pack_proc))  # type: ignore[arg-type]
        connect = endpoint
        _say(f"onwing run: embedded router on {endpoint}; simulated pack {robot_id!r} starting (log {pack_log})")
    try:
        link = PackLink(connect, robot_id, zenoh_config_file=args.zenoh_config)
    except (LinkError, ValueError) as exc:
        _say(f"onwing run: cannot connect to the router at {connect}: {exc}")
        return 1
    stack.push("pack link", link.close)
    deadline = time.monotonic() + args.pack_timeout
    while not link.wait_alive(0.2):
        if pack_proc is not None and pack_proc.poll() is not None:
            _say(f"onwing run: the simulated pack exited with code {pack_proc.returncode} before coming up:\n{_tail(pack_log)}")
            return 1
        if time.monotonic() > deadline:
            _say(f"onwing run: no pack {robot_id!r} answered at {connect} within {args.pack_timeout:g} s")
            return 1
    try:
        link.state()
    except LinkError as exc:
        _say(f"onwing run: the pack does not answer: {exc}")
        return 1

    tick_hz = args.tick_hz or mission.tick_hz
    clock = MissionClock(args.clock, tick_hz, source=link.pack_time_s)
    safety = SafetyMonitor(
        SafetyLimits(tension_limit_n=mission.arm.cable.tension_limit_n), lockstep=clock.lockstep, factor=clock.factor or 1.0
    )
    journal = Journal(base.with_suffix(".jsonl"))
    stack.push("journal", journal.close)
    recorder = None
    rrd = base.with_suffix(".rrd")
    if not args.no_record:
        recorder = _recorder(rrd, mission, spawn_viewer=args.viewer and not args.headless, connect_url=args.connect_viewer)
        if recorder is not None:
            stack.push("recorder", recorder.close)
    try:
        root = T.build_tree(mission.root)
    except Exception as exc:  # noqa: BLE001 - a skill's constructor rejected its parameters
        _say(f"onwing run: cannot build the tree: {type(exc).__name__}: {exc}")
        return 2
    ex = Executive(
        root,
        link,
        clock,
        mission_name=mission.name,
        robot_id=robot_id,
        safety=safety,
        journal=journal,
        recorder=recorder,
        arm=mission.arm,
        world=mission.world,
        blackboard=mission.blackboard,
    )
    journal.write("mission", file=str(mission.file), connect=connect, embedded=pack_proc is not None, tree=T.render(root))
    remote = RemoteServer(link.session, robot_id, ex)
    stack.push("remote control", remote.close)
    _say(
        f"onwing run: mission {mission.name!r} on {robot_id} ({args.clock}, {tick_hz:g} Hz); remote: onwing remote --connect {connect} --id {robot_id} status"
    )

    prompt = _Prompt(ex)
    old_int = signal.signal(signal.SIGINT, lambda *_: prompt.interrupt())
    old_term = signal.signal(signal.SIGTERM, lambda *_: ex.post("abort", operator="SIGTERM"))
    stack.push("signal handlers", lambda: (signal.signal(signal.SIGINT, old_int), signal.signal(signal.SIGTERM, old_term)))
    progress.attach(ex)
    prompt.progress = progress
    progress.phase("setting up the skills")
    t_setup = time.monotonic()
    if ex.setup():
        took = time.monotonic() - t_setup
        if took > 2.0:
            _say(f"onwing run: skills set up in {took:.1f} s (solvers compiled on a first run are cached for the next)")
    t0 = time.monotonic()
    result = ex.run(max_ticks=args.max_ticks)
    wall = time.monotonic() - t0
    progress.stop(result.outcome, result.sim_time_s)
    _summary(mission, result, wall, rrd if recorder is not None else None, journal.path, robot_id)
    return result.exit_code


def _recorder(path: Path, mission: Any, spawn_viewer: bool, connect_url: str | None = None) -> Any:
    try:
        from executive.recording import Recorder
    except ImportError as exc:
        _say(f"onwing run: no recording ({exc})")
        return None
    rec = None
    try:
        rec = Recorder(path, recording_name=mission.name, spawn_viewer=spawn_viewer, connect_url=connect_url)
    except Exception as exc:  # noqa: BLE001 - RecordingError and friends: fall back to the file alone
        if spawn_viewer or connect_url:
            _say(f"onwing run: no live viewer ({exc}); writing the recording only")
            try:
                rec = Recorder(path, recording_name=mission.name)
            except Exception as exc2:  # noqa: BLE001
                _say(f"onwing run: no recording ({exc2})")
                return None
        else:
            _say(f"onwing run: no recording ({exc})")
            return None
    try:
        robot_text = Path(mission.robot_file).read_text(encoding="utf-8")
    except OSError:
        robot_text = ""
    try:
        rec.log_static(mission.arm, mission.world, mission_text=mission.text, robot_text=robot_text)
    except Exception as exc:  # noqa: BLE001
        _say(f"onwing run: recording the static scene failed ({exc})")
    return rec


class _Prompt:
    """Ctrl-C: pause and ask (on a terminal) whether to resume or abort."""

    def __init__(self, ex: Any) -> None:
        self.ex = ex
        self._asking = False
        self.progress: Any = None

    def interrupt(self) -> None:
        if self._asking or not sys.stdin.isatty():  # a second Ctrl-C, or nobody to ask: abort (the arm is held)
            self.ex.post("abort", operator="Ctrl-C")
            return
        self._asking = True
        self.ex.post("pause", operator="Ctrl-C")
        threading.Thread(target=self._ask, daemon=True).start()

    def _ask(self) -> None:
        if self.progress is not None:
            self.progress.suspend()
        try:
            while not self.ex.finished:
                sys.stderr.write("\nonwing: paused (the pack holds). Resume or abort? (r/a) ")
                sys.stderr.flush()
                line = sys.stdin.readline()
                if not line:
                    self.ex.post("abort", operator="Ctrl-C")
                    return
                ans = line.strip().lower()
                if ans in ("r", "resume"):
                    self.ex.post("resume", operator="console")
                    return
                if ans in ("a", "abort"):
                    self.ex.post("abort", operator="console")
                    return
        finally:
            self._asking = False
            if self.progress is not None:
                self.progress.unsuspend()


def _summary(mission: Any, result: Any, wall_s: float, rrd: Path | None, journal: Path | None, robot_id: str) -> None:
    lines = [
        "",
        f"mission   {mission.name} ({mission.file.name}) on {robot_id}",
        f"outcome   {result.outcome.upper()}" + (f": {result.reason}" if result.reason else ""),
        f"time      {result.sim_time_s:.2f} s mission time, {result.ticks} ticks, {wall_s:.1f} s wall",
    ]
    if result.results:
        lines.append("results")
        for k, v in sorted(result.results.items()):
            lines.append(f"  {k:<22} {v}")
    if rrd is not None:
        lines.append(f"recording {rrd}   (onwing replay {rrd})")
    if journal is not None:
        lines.append(f"journal   {journal}")
    if result.outcome != "succeeded" and result.tree_text:
        lines.append("tree")
        lines += ["  " + ln for ln in result.tree_text.rstrip().splitlines()[:30]]
    print("\n".join(lines), flush=True)
