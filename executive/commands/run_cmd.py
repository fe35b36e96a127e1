"""``onwing run MISSION.yaml``: validate, bring up the pack, run the mission, report, summarise.

Steps: check the mission (exit 2 on any problem, nothing started); make the run's folder
``<--out>/<mission>-<time>/`` (:class:`executive.journal.RunFolder`); unless ``--connect``
(or the file's ``pack: {connect: ...}``) names a router, start an embedded Zenoh router on a
loopback port and the simulated pack (``python -m hw_sim``, its log ``pack.log``) as a
subprocess; connect the pack link, wait for the pack; open the journal and the Rerun
recording (what it keeps: ``--record``); serve remote control and write where the run can be
reached (``reach.json``, the journal, stderr); tick the tree with the progress on stderr
(:mod:`executive.progress`: a live line on a terminal, plain lines otherwise); then, with
everything closed, write the run's ``index.json`` and its report
(``report.md``, :mod:`executive.run_report`) and print the results in words
(:mod:`executive.run_results`) — or, with ``--json``, one JSON object on stdout and everything
else on stderr. Exit 0 on success, 1 on a mission failure (or a pack that cannot be reached),
2 on a bad mission file or argument.

Ctrl-C pauses the mission (the pack holds) and asks whether to resume or abort (without a
terminal it aborts; a second Ctrl-C aborts). SIGTERM aborts. The router, the pack process
and every Zenoh session are closed on every way out.
"""

from __future__ import annotations

import argparse
import contextlib
import gc
import json
import os
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from executive.embedded import DEFAULT_AS_BUILT, as_built_spec, die_with_parent, free_port, stop_process
from executive.schema import TOP_LEVEL

if TYPE_CHECKING:
    from executive.packlink import PackLink
    from executive.turninglink import TurningLink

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
    parser.add_argument("--out", type=Path, default=Path("runs"), help="where each run writes its folder <mission>-<time>/ (default runs/)")
    parser.add_argument(
        "--record",
        choices=("full", "default", "light"),
        default="default",
        help="what the recording keeps: default (what changes, full rate at captures and machining), full (every tick), "
        "light (the arm at most once a second); docs/recording.md",
    )
    parser.add_argument("--json", action="store_true", help="print the results as one JSON object on stdout (everything else on stderr)")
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
        self.progress: Any = None  # the run's RunProgress: stopped by _main once the run is written up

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


def main(args: argparse.Namespace) -> int:
    """Validate and run one mission; returns the exit code."""
    if not args.json:
        code, _doc = _main(args)
        return code
    out = sys.stdout
    with contextlib.redirect_stdout(sys.stderr):  # stdout holds the JSON object alone
        code, doc = _main(args)
    if doc is not None:
        print(json.dumps(doc, indent=1), file=out, flush=True)
    return code


@dataclass
class _Done:
    """What a run that ticked leaves for the report and the summary (once everything is closed)."""

    mission: Any
    robot_id: str
    result: Any
    wall_s: float
    folder: Any
    recorded: bool
    results: Any
    reach: dict[str, Any]
    #: the measured drum feed when the run ended (None: no telemetry), and whether the pack was the embedded one
    feed_mm: float | None = None
    embedded: bool = False
    progress: Any = None


def _main(args: argparse.Namespace) -> tuple[int, dict[str, Any] | None]:  # noqa: C901 - the checks before a run, in order
    """Validate and run one mission; (exit code, the results as JSON when the run ticked)."""
    from executive.clock import parse_clock_mode

    try:
        parse_clock_mode(args.clock)
        args.as_built = as_built_spec(args.as_built)
    except ValueError as exc:
        _say(f"onwing run: {exc}")
        return 2, None
    assert _TICK_HZ.minimum is not None and _TICK_HZ.maximum is not None
    if args.tick_hz is not None and not _TICK_HZ.minimum <= args.tick_hz <= _TICK_HZ.maximum:
        _say(
            f"onwing run: --tick-hz {args.tick_hz:g} is out of range [{_TICK_HZ.minimum:g}, {_TICK_HZ.maximum:g}] Hz (the mission's tick_hz range)"
        )
        return 2, None
    why = _viewer_options_problem(args)
    if why:
        _say(f"onwing run: {why}")
        return 2, None
    from executive.progress import RunProgress

    progress = RunProgress().start()  # stderr: a live line on a terminal, plain lines otherwise
    progress.phase(f"checking {args.mission}", announce=False)  # a refused mission prints its problems alone
    checked = None
    try:
        checked = _check(args)
    finally:
        if checked is None:
            progress.stop()
    if checked is None:
        return 2, None
    mission, robot_id, connect = checked
    progress.for_mission(mission.name, mission.text)
    stack = _Stack()
    stack.progress = progress
    done: _Done | None = None
    try:
        code, done = _run(args, mission, robot_id, connect, stack)
    finally:
        if done is not None and stack.progress is not None:
            stack.progress.phase("closing the run: the pack, the link, the recording")
        stack.close()
        if done is None and stack.progress is not None:
            stack.progress.stop()
    if done is None:
        return code, None
    try:
        return code, _after(args, done)
    finally:
        if stack.progress is not None:
            stack.progress.stop()


def _check(args: argparse.Namespace) -> tuple[Any, str, str | None] | None:
    """The mission, robot id and router to connect to (None: a problem, said on stderr)."""
    from executive.mission import check_mission

    mission, errors = check_mission(args.mission)
    if errors or mission is None:
        for e in errors:
            _say(str(e))
        _say(f"{args.mission}: {len(errors)} problem{'s' if len(errors) != 1 else ''}; nothing was started")
        return None
    if args.connect_viewer:
        why = _viewer_unreachable(args.connect_viewer)
        if why:
            _say(f"onwing run: {why}; nothing was started")
            return None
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
        return None
    return mission, robot_id, connect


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


def _run(args: argparse.Namespace, mission: Any, robot_id: str, connect: str | None, stack: _Stack) -> tuple[int, _Done | None]:  # noqa: C901
    from executive import tree as T
    from executive.journal import RunFolder
    from executive.packlink import PackLink, open_session
    from skills.pack import netconfig
    from skills.pack.link import LinkError

    try:
        folder = RunFolder.create(args.out, mission.name)
    except OSError as exc:
        _say(f"onwing run: cannot create the run's folder in {args.out}: {exc}")
        return 2, None
    try:
        root = T.build_tree(mission.root)
    except Exception as exc:  # noqa: BLE001 - a skill's constructor rejected its parameters
        _say(f"onwing run: cannot build the tree: {type(exc).__name__}: {exc}")
        return 2, None
    progress = stack.progress
    progress.phase("starting the simulated pack" if connect is None else f"connecting to the pack at {connect}")
    pack_proc: subprocess.Popen[Any] | None = None
    pack_log = folder.pack_log
    if connect is None:
        endpoint = args.listen or f"tcp/127.0.0.1:{free_port()}"
        try:
            router = open_session(netconfig.router_config([endpoint]))
        except LinkError as exc:
            _say(f"onwing run: cannot start the embedded router on {endpoint}: {exc}")
            return 1, None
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
        if mission.turning_tool:
            cmd += ["--turning-tool", mission.turning_tool]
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
        return 1, None
    stack.push("pack link", link.close)
    if not _pack_up(link, pack_proc, folder, robot_id, connect, args.pack_timeout):
        return 1, None
    code = _pack_fits(link, mission, robot_id, connect)
    if code:
        return code, None
    turning = None
    if mission.turning_tool:
        from executive.turninglink import TurningLink

        turning = TurningLink(link.session, robot_id)
        stack.push("turning link", turning.close)
        if not turning.wait_alive(args.pack_timeout):
            _say(
                f"onwing run: no turning tool of {robot_id!r} answered at {connect} within {args.pack_timeout:g} s (its token {turning.keys.alive})"
            )
            return 1, None
    progress.phase("opening the journal and the recording")
    return _tick(args, mission, robot_id, connect, pack_proc is not None, root, link, folder, stack, progress, turning)


def _pack_up(link: PackLink, pack_proc: Any, folder: Any, robot_id: str, connect: str, timeout_s: float) -> bool:
    """Wait for the pack to come up and answer; False (said why) when it does not."""
    from skills.pack.link import LinkError

    deadline = time.monotonic() + timeout_s
    while not link.wait_alive(0.2):
        if pack_proc is not None and pack_proc.poll() is not None:
            _say(f"onwing run: the simulated pack exited with code {pack_proc.returncode} before coming up:\n{_tail(folder.pack_log)}")
            return False
        if time.monotonic() > deadline:
            _say(f"onwing run: no pack {robot_id!r} answered at {connect} within {timeout_s:g} s")
            return False
    try:
        link.state()
    except LinkError as exc:
        _say(f"onwing run: the pack does not answer: {exc}")
        return False
    return True


#: the executive's nice value off lockstep, where the process may raise it (the pack's loop and
#: the heartbeat process take -10)
EXEC_NICE = -5


def _raise_all_threads(nice: int) -> bool:
    """Set every thread of this process to ``nice`` where allowed (Linux: nice is per thread);
    True if any was."""
    try:
        tids = [int(t) for t in os.listdir("/proc/self/task")]
    except OSError:
        return False
    done = False
    for tid in tids:
        with contextlib.suppress(OSError, AttributeError):
            os.setpriority(os.PRIO_PROCESS, tid, nice)
            done = True
    return done


def _pack_fits(link: PackLink, mission: Any, robot_id: str, connect: str) -> int:
    """Check, before anything moves, that the pack drives the mission's robot (its description)
    and that the robot has no other executive; 0 when it may run, else the exit code (said why).
    A watchdog hold left by the pack's last run is then taken as it is (a hold)."""
    from executive.packlink import run_problems
    from skills.pack.link import LinkError

    try:
        problems = run_problems(link, mission.arm.name, mission.arm.n_sections, mission.robot_file)
        if not problems and link.take_arm_as_it_is():
            _say("onwing run: the pack's watchdog held the arm after its last run: taking it as it is (hold)")
    except LinkError as exc:
        _say(f"onwing run: the pack does not answer: {exc}")
        return 1
    if problems:
        _say(f"onwing run: the mission cannot run on pack {robot_id!r} at {connect} ({mission.robot_file}):")
        for d in problems:
            _say(f"  {d}")
        _say("onwing run: nothing was moved; run the mission on the pack of its robot, or give it that pack's robot file")
        return 2
    return 0


def _tick(
    args: argparse.Namespace,
    mission: Any,
    robot_id: str,
    connect: str,
    embedded: bool,
    root: Any,
    link: PackLink,
    folder: Any,
    stack: _Stack,
    progress: Any,
    turning: TurningLink | None = None,
) -> tuple[int, _Done]:
    """Journal, record, serve remote control and tick the mission to its end."""
    import py_trees

    from executive import tree as T
    from executive.clock import MissionClock
    from executive.journal import Journal, write_reach
    from executive.remote import RemoteServer
    from executive.run_results import collect_results
    from executive.runner import Executive
    from executive.safety import SafetyLimits, SafetyMonitor
    from executive.truth import truth_result_lines

    tick_hz = args.tick_hz or mission.tick_hz
    clock = MissionClock(args.clock, tick_hz, source=link.pack_time_s)
    safety = SafetyMonitor(
        SafetyLimits(tension_limit_n=mission.arm.cable.tension_limit_n), lockstep=clock.lockstep, factor=clock.factor or 1.0
    )
    journal = Journal(folder.journal)
    stack.push("journal", journal.close)
    recorder = None
    if not args.no_record:
        recorder = _recorder(
            folder.recording,
            mission,
            spawn_viewer=args.viewer and not args.headless,
            connect_url=args.connect_viewer,
            policy=args.record,
            tree_paths=list(T.node_paths(root)),
        )
        if recorder is not None:
            stack.push("recorder", recorder.close)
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
        say=lambda text: _say(f"onwing run: {text}"),
        turning=turning,
    )
    journal.write(
        "mission",
        file=str(mission.file),
        connect=connect,
        embedded=embedded,
        tree=T.render(root),
        robot=str(mission.robot_file),
        world=None if mission.world_file is None else str(mission.world_file),
        # the embedded simulator's arm as built (its --as-built; None: the robot file's nominal arm)
        as_built=vars(args).get("as_built") if embedded else None,
        record=None if recorder is None else args.record,
    )
    remote = RemoteServer(link.session, robot_id, ex)
    stack.push("remote control", remote.close)
    link.on_link_event = lambda level, text: (ex.events.event(level, text), _say(f"onwing run: {text}"))
    reach = write_reach(
        folder, endpoint=connect, robot_id=robot_id, mission=mission.name, embedded=embedded, zenoh_config=args.zenoh_config
    )
    journal.write("reach", **{k: v for k, v in reach.items() if k != "schema"})
    _say(f"onwing run: mission {mission.name!r} on {robot_id} ({args.clock}, {tick_hz:g} Hz), its record in {folder.path}/")
    _say(f"onwing run: reach it at {connect} as robot {robot_id} (written to {folder.reach}): onwing remote --run {folder.path} status")

    prompt = _Prompt(ex)
    old_int = signal.signal(signal.SIGINT, lambda *_: prompt.interrupt())
    old_term = signal.signal(signal.SIGTERM, lambda *_: ex.post("abort", operator="SIGTERM"))
    stack.push("signal handlers", lambda: (signal.signal(signal.SIGINT, old_int), signal.signal(signal.SIGTERM, old_term)))
    progress.attach(ex)
    prompt.progress = progress
    progress.phase("setting up the skills")
    if not clock.lockstep:
        # open the heartbeat process's session while the skills are set up: it sends from the first tick
        link.start_heartbeat_process()
        # on a shared machine the ticks before other work, where the process may (root): a tick
        # loop starved for over a second (load 25) ends the heartbeats' lease and the pack holds
        if _raise_all_threads(EXEC_NICE):
            journal.write("priority", nice=EXEC_NICE)
    t_setup = time.monotonic()
    if ex.setup():
        took = time.monotonic() - t_setup
        if took > 2.0:
            _say(f"onwing run: skills set up in {took:.1f} s (solvers compiled on a first run are cached for the next)")
    gc.collect()
    gc.freeze()  # the models, solvers and tree are there for good: no full collection pauses the ticks for them
    t0 = time.monotonic()
    result = ex.run(max_ticks=args.max_ticks)
    wall = time.monotonic() - t0
    link.stop_heartbeats()
    hb = link.heartbeat_timing()
    if hb["sent"]:
        journal.write("heartbeats", **hb)
    progress.closing(result.outcome, result.sim_time_s)  # lines go on while the run is closed and written up
    results = collect_results(root, py_trees.blackboard.Blackboard.storage, result.results)
    results.results.extend(truth_result_lines(ex.truth.results()))  # simulator only, labelled as truth
    journal.write("results", **results.as_json())
    tel = link.latest()
    feed = None if tel is None else float(tel.drum_feed_mm)
    return result.exit_code, _Done(
        mission, robot_id, result, wall, folder, ex.recorder is not None, results, reach, feed, embedded, progress
    )


def _after(args: argparse.Namespace, done: _Done) -> dict[str, Any]:
    """With the run closed: its index and report, the summary (stdout, or stderr with --json); returns the JSON."""
    from executive.journal import read_journal, run_index, write_index

    folder = done.folder
    progress = done.progress
    if done.recorded and folder.recording.is_file():
        from executive.recording import RecordingError
        from executive.recording.compaction import compact_recording

        if progress is not None:
            progress.phase("compacting the recording")
        try:
            c = compact_recording(folder.recording)
            _say(f"onwing run: recording compacted, {c.bytes_before / 1e6:.1f} -> {c.bytes_after / 1e6:.1f} MB in {c.wall_s:.1f} s")
        except RecordingError as exc:
            _say(f"onwing run: {exc} (the recording reads the same, only larger)")
    try:
        write_index(folder, run_index(read_journal(folder.journal)))
    except OSError as exc:
        _say(f"onwing run: could not write {folder.index}: {exc}")
    report = None
    if progress is not None:
        progress.phase("writing the report")
    try:
        from executive.run_report import write_report

        t0 = time.monotonic()
        report = write_report(folder.path)
        took = time.monotonic() - t0
        if took > 2.0:
            _say(f"onwing run: report written in {took:.1f} s")
    except Exception as exc:  # noqa: BLE001 - the run is over and journalled: say how to make the report later
        _say(f"onwing run: the report could not be written ({type(exc).__name__}: {exc}); try `onwing report {folder.path}`")
    if progress is not None:
        progress.stop()  # before the summary: a live line must not cut through it
    print("\n".join(_summary(done, report)), flush=True)
    return _json(done, report)


def _recorder(path: Path, mission: Any, spawn_viewer: bool, connect_url: str | None, policy: str, tree_paths: list[str]) -> Any:
    try:
        from executive.recording import Recorder
        from executive.recording.thinning import record_policy
    except ImportError as exc:
        _say(f"onwing run: no recording ({exc})")
        return None
    rec = None
    keep = record_policy(policy)
    try:
        rec = Recorder(
            path, recording_name=mission.name, spawn_viewer=spawn_viewer, connect_url=connect_url, policy=keep, tree_paths=tree_paths
        )
    except Exception as exc:  # noqa: BLE001 - RecordingError and friends: fall back to the file alone
        if spawn_viewer or connect_url:
            _say(f"onwing run: no live viewer ({exc}); writing the recording only")
            try:
                rec = Recorder(path, recording_name=mission.name, policy=keep, tree_paths=tree_paths)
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


def _summary(done: _Done, report: Path | None) -> list[str]:
    """The end-of-run summary: outcome, results in words, limits, where the record is."""
    from executive.run_results import results_lines

    m, r, folder = done.mission, done.result, done.folder
    lines = [
        "",
        f"mission   {m.name} ({m.file.name}) on {done.robot_id}",
        f"outcome   {r.outcome.upper()}" + (f": {r.reason}" if r.reason else ""),
        f"time      {r.sim_time_s:.2f} s mission time, {r.ticks} ticks, {done.wall_s:.1f} s wall",
        *results_lines(done.results),
    ]
    if report is not None:
        lines.append(f"report    {report}   (onwing report {folder.path} writes it again)")
    if done.recorded and folder.recording.is_file():
        size = folder.recording.stat().st_size / 1e6
        lines.append(f"recording {folder.recording}, {size:.1f} MB   (onwing replay {folder.path})")
    lines.append(f"journal   {folder.journal}")
    lines.append(f"reach     {done.reach['endpoint']}, robot {done.robot_id}   ({folder.reach})")
    if r.outcome != "succeeded":
        lines += _where_the_arm_is(done)
    if r.outcome != "succeeded" and r.tree_text:
        lines.append("tree      as it stood when the run stopped ([✓] succeeded, [*] was running, [-] not reached)")
        lines += ["  " + ln for ln in r.tree_text.rstrip().splitlines()[:30]]
    return lines


def _where_the_arm_is(done: _Done) -> list[str]:
    """After an abort, a halt or a failure: where the arm was left and the command that retracts it."""
    from executive.recovery import HOME_FEED_MM

    cmd = f"onwing recover --journal {done.folder.journal}"
    if done.feed_mm is None:
        return [f"arm       where is unknown (no telemetry at the end); to retract along the way in: {cmd}"]
    if done.feed_mm <= HOME_FEED_MM:
        return [f"arm       at feed {done.feed_mm:.1f} mm: out of the engine, nothing to recover"]
    lines = [f"arm       held by the pack at feed {done.feed_mm:.1f} mm (measured), in the engine; to retract it: {cmd}"]
    if done.embedded:
        lines.append("          (the embedded simulated pack stopped with this run: the command is for a pack that still runs)")
    return lines


def _json(done: _Done, report: Path | None) -> dict[str, Any]:
    """The run's outcome and results as one JSON object (``--json``)."""
    m, r, folder = done.mission, done.result, done.folder
    files = {"journal": str(folder.journal), "reach": str(folder.reach), "index": str(folder.index)}
    if done.recorded and folder.recording.is_file():
        files["recording"] = str(folder.recording)
    if folder.pack_log.is_file():
        files["pack_log"] = str(folder.pack_log)
    if report is not None:
        files["report"] = str(report)
    return {
        "mission": m.name,
        "file": str(m.file),
        "robot_id": done.robot_id,
        "outcome": r.outcome,
        "reason": r.reason,
        "sim_time_s": r.sim_time_s,
        "ticks": r.ticks,
        "wall_s": round(done.wall_s, 3),
        **done.results.as_json(),
        "limits_met": done.results.limits_met,
        "run_dir": str(folder.path),
        "files": files,
        "reach": {"endpoint": done.reach["endpoint"], "robot_id": done.robot_id},
    }
