"""Frame fuzz: malformed and hostile frames over Zenoh are refused with a reason and change nothing.

One router and one simulated pack subprocess (lockstep) for the module. Hypothesis generates
batches of broken frames (truncated, wrong schema version, wrong or missing fields, unknown
fields, wrong types, NaN / inf, out of range, wrong motor counts, oversized, random bytes,
a command sent to another command's key) and sends them:

- as commands to the pack's queryables (and its fault-injection key, with unknown motors and
  cables): each gets exactly one reply, an Ack with ``ok`` false and the reason; the pack's
  state (mode, time, last command, faults, motors, spindle, watchdog) is the same before and
  after each batch and the process is still alive;
- as remote commands to a real executive (``executive.remote.RemoteServer`` on a real
  :class:`~executive.runner.Executive`, paused mid-mission): each gets one error reply with
  the reason, the mission's state, tick and time do not change;
- as telemetry to a real :class:`~executive.packlink.PackLink`: each is counted as a bad frame
  and the newest good frame stays the newest.

Run with ``-s`` for the totals (frames tried, all refused, seconds) for the README.
"""

from __future__ import annotations

import json
import math
import threading
import time
from collections.abc import Iterator
from typing import Any

import msgspec
import pytest
import zenoh
from hypothesis import HealthCheck, Phase, given, settings
from hypothesis import strategies as st

from executive import tree as T
from executive.clock import MissionClock
from executive.mission import load_mission
from executive.packlink import PackLink
from executive.remote import RemoteServer
from executive.runner import Executive
from executive.safety import SafetyLimits, SafetyMonitor
from skills.pack import protocol as P
from tests.support.packproc import REPO, PackClient, PackProcess, ProcessError, rest_spools, start_pack, start_router
from tests.support.ports import free_port

RID = "fz"
ROBOT = REPO / "missions" / "robots" / "slender_25dof.yaml"
BATCH = 50
# no shrinking: a failing batch is reported as generated (shrinking 50-frame batches over Zenoh takes minutes)
SETTINGS = settings(
    deadline=None, database=None, derandomize=True, suppress_health_check=list(HealthCheck), phases=[Phase.explicit, Phase.generate]
)
STATS = {"pack": 0, "exec": 0, "telemetry": 0, "t0": time.monotonic(), "cpu0": time.process_time()}


# ----------------------------------------------------------------------------- fixtures
@pytest.fixture(scope="module")
def pack() -> Iterator[tuple[int, PackProcess, PackClient]]:
    STATS["t0"], STATS["cpu0"] = time.monotonic(), time.process_time()
    port = free_port()
    with (
        start_router(port),
        start_pack(port, RID, fault_injection=True, timeout_s=60.0) as proc,
        PackClient(port, RID, timeout_s=15.0) as client,
    ):
        yield port, proc, client


def _snapshot(tel: P.Telemetry) -> tuple[Any, ...]:
    return (
        tel.state,
        tel.sim_time_s,
        tel.last_cmd_seq,
        tuple(tel.faults),
        tuple(tel.spool_pos_mm),
        tel.drum_feed_mm,
        tel.spindle_on,
        tel.spindle_rpm,
        tel.watchdog_ok,
    )


def _state(proc: PackProcess, client: PackClient) -> tuple[Any, ...]:
    try:
        return _snapshot(client.state())
    except ProcessError as exc:
        raise AssertionError(f"{exc} (pack exit code {proc.proc.poll()}):\n{proc.log()[-2000:]}") from None


# ----------------------------------------------------------------------------- hostile pack commands
def _valid(name: str, seq: int = 7) -> dict[str, Any]:
    base: dict[str, Any] = {"type": name, "schema": P.SCHEMA, "seq": seq}
    extra: dict[str, dict[str, Any]] = {
        "setpoint": {"spools_mm": [0.0] * P.N_SPOOLS, "drum_feed_mm": 1.0},
        "spindle": {"on": False, "rpm": 0.0},
        "estop": {"reason": "fuzz"},
        "advance": {"dt_s": 0.01},
        "fault": {"kind": "stall", "index": 0, "value": 0.0, "duration_s": 0.0},
    }
    return {**base, **extra.get(name, {})}


_FLOATS = {"setpoint": ["drum_feed_mm"], "spindle": ["rpm"], "advance": ["dt_s"]}
_REQUIRED = {"setpoint": ["spools_mm", "drum_feed_mm"], "spindle": ["on", "rpm"], "advance": ["dt_s"], "fault": ["kind"]}
_MOTOR_RANGE = {"stall": 26, "encoder_jump": 25, "snap_cable": P.N_CABLES, "over_tension": P.N_CABLES}
_not_number = st.one_of(
    st.text(max_size=8),
    st.lists(st.integers(0, 3), max_size=3),
    st.dictionaries(st.text(max_size=3), st.integers(-(2**31), 2**31), max_size=2),
    st.none(),
)
_OUT_OF_RANGE = {
    "setpoint": st.one_of(
        st.tuples(st.just("spools_mm"), st.floats(1e4, 1e300).map(lambda v: [0.0] * 23 + [v])),
        st.tuples(st.just("spools_mm"), st.floats(1e4, 1e300).map(lambda v: [-v] + [0.0] * 23)),
        st.tuples(st.just("drum_feed_mm"), st.one_of(st.floats(-1e300, -1e-3), st.floats(1e5, 1e300))),
    ),
    "spindle": st.tuples(st.just("rpm"), st.one_of(st.floats(-1e300, -1e-3), st.floats(1e7, 1e300))),
    "advance": st.tuples(st.just("dt_s"), st.one_of(st.floats(-1e300, 0.0), st.floats(1.0001, 1e300))),
}


@st.composite
def pack_frame(draw: st.DrawFn) -> tuple[str, bytes, str]:
    """(command key, payload, what was broken)."""
    name = draw(st.sampled_from([*P.PACK_COMMANDS, "fault"]))  # the pack runs with --fault-injection
    msg = _valid(name, draw(st.integers(0, 2**31)))
    kinds = ["schema", "drop", "extra", "wrong_type", "tag", "truncate", "oversized", "random", "not_object", "bad_seq"]
    if name in _FLOATS:
        kinds += ["nonfinite", "range"]
    if name == "setpoint":
        kinds += ["motors", "motor_values"]
    if name == "fault":
        kinds += ["unknown_motor", "unknown_fault", "fault_nonfinite"]
    kind = draw(st.sampled_from(kinds))
    raw: bytes | None = None
    if kind == "schema":
        msg["schema"] = draw(st.one_of(st.integers().filter(lambda v: v != P.SCHEMA), st.text(max_size=5), st.none(), st.floats(1.1, 9.9)))
    elif kind == "drop":
        msg.pop(draw(st.sampled_from(["type", "schema", "seq", *_REQUIRED.get(name, [])])))
    elif kind == "extra":
        msg[draw(st.text(min_size=1, max_size=10).filter(lambda k: k not in msg))] = draw(st.integers())
    elif kind == "wrong_type":
        msg[draw(st.sampled_from(["schema", "seq", *_REQUIRED.get(name, [])]))] = draw(_not_number)
    elif kind == "bad_seq":
        msg["seq"] = draw(st.one_of(st.floats(0.5, 1e6).filter(lambda v: not float(v).is_integer()), st.booleans(), st.text(max_size=4)))
    elif kind == "tag":
        msg["type"] = draw(st.one_of(st.sampled_from([c for c in (*P.PACK_COMMANDS, "fault") if c != name]), st.text(max_size=8)))
        if msg["type"] in _REQUIRED or msg["type"] == "fault":
            msg.update({k: v for k, v in _valid(msg["type"]).items() if k != "type"})
            if msg["type"] == "fault":
                msg["kind"] = "stall"
    elif kind == "nonfinite":
        field = draw(st.sampled_from(_FLOATS[name]))
        msg[field] = "@@NUM@@"
        raw = json.dumps(msg).replace('"@@NUM@@"', draw(st.sampled_from(["NaN", "Infinity", "-Infinity", "1e999", "-1e999"]))).encode()
    elif kind == "range":
        field, value = draw(_OUT_OF_RANGE[name])
        msg[field] = value
    elif kind == "motors":  # unknown motors: not 24 spools
        msg["spools_mm"] = [0.0] * draw(st.integers(0, 80).filter(lambda n: n != P.N_SPOOLS))
    elif kind == "unknown_motor":  # a motor or cable the pack does not have
        msg["kind"] = draw(st.sampled_from(sorted(_MOTOR_RANGE)))
        n = _MOTOR_RANGE[msg["kind"]]
        msg["index"] = draw(st.one_of(st.integers(-(2**31), -1), st.integers(n, 2**31)))
    elif kind == "unknown_fault":
        msg["kind"] = draw(st.text(max_size=12).filter(lambda k: k not in P.FAULT_KINDS))
    elif kind == "fault_nonfinite":
        msg[draw(st.sampled_from(["value", "duration_s"]))] = "@@NUM@@"
        raw = json.dumps(msg).replace('"@@NUM@@"', draw(st.sampled_from(["NaN", "1e999", "-1e999"]))).encode()
    elif kind == "motor_values":
        i = draw(st.integers(0, P.N_SPOOLS - 1))
        msg["spools_mm"][i] = "@@NUM@@"
        raw = json.dumps(msg).replace('"@@NUM@@"', draw(st.sampled_from(["NaN", "1e999", '"x"', "null", "[]", "true"]))).encode()
    if raw is None:
        raw = json.dumps(msg).encode()
    if kind == "truncate":
        raw = raw[: draw(st.integers(0, len(raw) - 1))]
    elif kind == "oversized":
        raw = raw + b" " * (P.MAX_FRAME_BYTES + draw(st.integers(1, 100_000)))
    elif kind == "random":
        raw = draw(st.binary(min_size=1, max_size=400))
    elif kind == "not_object":
        raw = json.dumps(draw(st.one_of(st.integers(), st.text(max_size=10), st.lists(st.integers(), max_size=4), st.none()))).encode()
    return name, raw, kind


@settings(SETTINGS, max_examples=12)
@given(frames=st.lists(pack_frame(), min_size=BATCH, max_size=BATCH))
def test_hostile_commands_are_refused_by_the_pack_and_change_nothing(pack: tuple[int, PackProcess, PackClient], frames: list[Any]) -> None:
    _port, proc, client = pack
    before = _state(proc, client)
    for name, raw, kind in frames:
        key = client.keys.fault if name == "fault" else client.keys.pack_cmd(name)
        replies = list(client.session.get(key, payload=raw, timeout=15.0))
        assert len(replies) == 1, (name, kind, proc.proc.poll(), proc.log()[-2000:])
        assert replies[0].ok is not None
        ack = P.decode_ack(replies[0].ok.payload.to_bytes())
        assert not ack.ok and ack.error.strip(), (name, kind, raw[:200], ack)
        STATS["pack"] += 1
    assert proc.proc.poll() is None, proc.log()
    assert _state(proc, client) == before


def test_the_pack_still_obeys_good_commands_after_the_fuzz(pack: tuple[int, PackProcess, PackClient]) -> None:
    _port, proc, client = pack
    ack = client.setpoint(rest_spools(2.0), 2.0)
    assert ack.ok
    client.advance(0.05)
    tel = client.state()
    assert tel.last_cmd_seq == ack.seq and tel.state == "ok" and tel.sim_time_s == pytest.approx(0.05)
    assert proc.proc.poll() is None


# ----------------------------------------------------------------------------- hostile remote commands
@st.composite
def exec_frame(draw: st.DrawFn) -> tuple[str, bytes, str]:
    cmd = draw(st.sampled_from([*P.EXEC_COMMANDS, "unknown"]))
    msg: dict[str, Any] = {"schema": P.SCHEMA, "seq": draw(st.integers(0, 2**31)), "yaw_rad": 0.0, "pitch_rad": 0.0, "operator": "fuzz"}
    kinds = ["schema", "extra", "wrong_type", "truncate", "random", "not_object", "oversized"]
    if cmd == "nudge":
        kinds.append("nonfinite")
    if cmd == "unknown":
        cmd = draw(st.from_regex(r"[a-z_]{1,12}", fullmatch=True).filter(lambda c: c not in P.EXEC_COMMANDS))
        kinds.append("valid_to_unknown_key")
    kind = draw(st.sampled_from(kinds))
    raw: bytes | None = None
    if kind == "schema":
        msg["schema"] = draw(st.one_of(st.integers().filter(lambda v: v != P.SCHEMA), st.text(max_size=5), st.none()))
    elif kind == "extra":
        msg[draw(st.text(min_size=1, max_size=10).filter(lambda k: k not in msg))] = draw(st.integers())
    elif kind == "wrong_type":
        field = draw(st.sampled_from(["schema", "seq", "yaw_rad", "pitch_rad", "operator"]))
        msg[field] = draw(
            st.one_of(
                st.lists(st.integers(0, 3), max_size=3), st.dictionaries(st.text(max_size=3), st.integers(-(2**31), 2**31), max_size=2)
            )
        )
    elif kind == "nonfinite":
        msg[draw(st.sampled_from(["yaw_rad", "pitch_rad"]))] = "@@NUM@@"
        raw = json.dumps(msg).replace('"@@NUM@@"', draw(st.sampled_from(["1e999", "-1e999", "NaN"]))).encode()
    if raw is None:
        raw = json.dumps(msg).encode()
    if kind == "truncate":
        raw = raw[1 : draw(st.integers(2, len(raw) - 1))]  # never empty (an empty payload means {"schema": 1})
    elif kind == "random":
        raw = draw(st.binary(min_size=1, max_size=400).filter(lambda b: b.strip() != b""))
    elif kind == "not_object":
        raw = json.dumps(draw(st.one_of(st.integers(), st.text(min_size=1, max_size=10), st.lists(st.integers(), max_size=4)))).encode()
    elif kind == "oversized":
        raw = raw + b" " * (P.MAX_FRAME_BYTES + draw(st.integers(1, 100_000)))
    return cmd, raw, kind


@pytest.fixture(scope="module")
def paused_executive(pack: tuple[int, PackProcess, PackClient], tmp_path_factory: pytest.TempPathFactory) -> Iterator[dict[str, Any]]:
    """A real executive running a one-hour hold on the module's pack, paused, with remote control."""
    port, _proc, _client = pack
    tmp = tmp_path_factory.mktemp("fuzz_exec")
    mfile = tmp / "hold.yaml"
    mfile.write_text(f"robot: {ROBOT}\ntree:\n  sequence:\n    children:\n      - hold: {{duration_s: 3600}}\n")
    mission = load_mission(mfile)
    link = PackLink(f"tcp/127.0.0.1:{port}", RID)
    server = ex = thread = None
    out: dict[str, Any] = {}
    try:
        assert link.wait_alive(10.0)
        link.state()
        clock = MissionClock("lockstep", 50, source=link.pack_time_s)
        ex = Executive(
            T.build_tree(mission.root),
            link,
            clock,
            robot_id=RID,
            mission_name="fuzz_hold",
            safety=SafetyMonitor(SafetyLimits(tension_limit_n=mission.arm.cable.tension_limit_n), lockstep=True),
            arm=mission.arm,
        )
        server = RemoteServer(link.session, RID, ex)
        assert ex.setup()
        thread = threading.Thread(target=lambda: out.__setitem__("result", ex.run(max_wall_s=120)), daemon=True)
        thread.start()
        end = time.monotonic() + 10
        while ex.status().tick < 3 and time.monotonic() < end:
            time.sleep(0.01)
        ok, err = ex.request("pause", operator="fuzz-test")
        assert ok, err
        with zenoh.open(zenoh.Config.from_json5(json.dumps(_client_cfg(port)))) as op:
            out.update(ex=ex, op=op, link=link)
            yield out
    finally:
        if ex is not None and not ex.finished:
            ex.post("abort", operator="test cleanup")
        if thread is not None:
            thread.join(15)
        if server is not None:
            server.close()
        link.close()


def _client_cfg(port: int) -> dict[str, Any]:
    from skills.pack import netconfig

    return netconfig.client_config([netconfig.loopback_endpoint(port)])


def _exec_state(ex: Executive) -> tuple[Any, ...]:
    st_ = ex.status()
    return st_.state, st_.tick, st_.sim_time_s, tuple(st_.active_path)


@settings(SETTINGS, max_examples=8)
@given(frames=st.lists(exec_frame(), min_size=BATCH, max_size=BATCH))
def test_hostile_remote_commands_are_refused_by_the_executive_and_change_nothing(
    paused_executive: dict[str, Any], frames: list[Any]
) -> None:
    ex, op = paused_executive["ex"], paused_executive["op"]
    keys = P.Keys(RID)
    before = _exec_state(ex)
    assert before[0] == "paused"
    for cmd, raw, kind in frames:
        replies = list(op.get(keys.exec_cmd(cmd), payload=raw, timeout=5.0))
        assert len(replies) == 1, (cmd, kind)
        r = replies[0]
        assert r.err is not None, (cmd, kind, raw[:200])
        ack = P.decode_ack(r.err.payload.to_bytes())
        assert not ack.ok and ack.error.strip() and ack.state == "paused", (cmd, kind, ack)
        STATS["exec"] += 1
    assert not ex.finished and paused_executive["link"].alive()
    assert _exec_state(ex) == before


def test_the_executive_still_obeys_a_good_command_after_the_fuzz(paused_executive: dict[str, Any]) -> None:
    from executive.remote import send_command

    r = send_command(paused_executive["op"], RID, "status")
    assert r is not None and r.ok and r.state == "paused"


# ----------------------------------------------------------------------------- hostile telemetry
def _good_telemetry(seq: int, t: float) -> P.Telemetry:
    return P.Telemetry(
        schema=P.SCHEMA,
        seq=seq,
        sim_time_s=t,
        state="ok",
        faults=[],
        spool_pos_mm=[0.0] * P.N_SPOOLS,
        spool_vel_mm_s=[0.0] * P.N_SPOOLS,
        spool_err_mm=[0.0] * P.N_SPOOLS,
        tension_n=[5.0] * P.N_CABLES,
        drum_feed_mm=3.0,
        drum_vel_mm_s=0.0,
        spindle_rpm=0.0,
        spindle_on=False,
        watchdog_ok=True,
        last_cmd_seq=1,
    )


_TEL_FLOATS = ["sim_time_s", "drum_feed_mm", "drum_vel_mm_s", "spindle_rpm"]
_TEL_ARRAYS = {"spool_pos_mm": P.N_SPOOLS, "spool_vel_mm_s": P.N_SPOOLS, "spool_err_mm": P.N_SPOOLS, "tension_n": P.N_CABLES}


@st.composite
def telemetry_frame(draw: st.DrawFn) -> tuple[bytes, str]:
    d = msgspec.to_builtins(_good_telemetry(draw(st.integers(2, 10**6)), draw(st.floats(1.0, 1e6))))
    kind = draw(st.sampled_from(["schema", "drop", "extra", "wrong_type", "nan", "array_len", "array_nan", "state", "truncate", "random"]))
    if kind == "schema":
        d["schema"] = draw(st.integers(-(2**63), 2**63 - 1).filter(lambda v: v != P.SCHEMA))
    elif kind == "drop":
        d.pop(draw(st.sampled_from(sorted(d))))
    elif kind == "extra":
        d[draw(st.text(min_size=1, max_size=10).filter(lambda k: k not in d))] = 1
    elif kind == "wrong_type":
        d[draw(st.sampled_from(sorted(d)))] = draw(
            st.one_of(st.dictionaries(st.text(max_size=3), st.integers(-(2**31), 2**31), max_size=2), st.binary(max_size=4))
        )
    elif kind == "nan":
        d[draw(st.sampled_from(_TEL_FLOATS))] = draw(st.sampled_from([math.nan, math.inf, -math.inf]))
    elif kind == "array_len":
        name = draw(st.sampled_from(sorted(_TEL_ARRAYS)))
        d[name] = [0.0] * draw(st.integers(0, 100).filter(lambda n, name=name: n != _TEL_ARRAYS[name]))
    elif kind == "array_nan":
        name = draw(st.sampled_from(sorted(_TEL_ARRAYS)))
        d[name][draw(st.integers(0, _TEL_ARRAYS[name] - 1))] = draw(st.sampled_from([math.nan, math.inf, -math.inf]))
    elif kind == "state":
        d["state"] = draw(st.text(max_size=10).filter(lambda s: s not in ("ok", "hold", "fault", "estop")))
    raw = msgspec.msgpack.encode(d)
    if kind == "truncate":
        raw = raw[: draw(st.integers(0, len(raw) - 1))]
    elif kind == "random":
        raw = draw(st.binary(max_size=600))
    return raw, kind


@pytest.fixture(scope="module")
def listening_link(pack: tuple[int, PackProcess, PackClient]) -> Iterator[tuple[PackLink, Any]]:
    """A PackLink for robot ``tm`` (no real pack publishes there) and a blocking publisher to it."""
    port, _proc, client = pack
    link = PackLink(f"tcp/127.0.0.1:{port}", "tm")
    pub = client.session.declare_publisher(P.Keys("tm").telemetry, congestion_control=zenoh.CongestionControl.BLOCK)
    try:
        time.sleep(0.2)
        pub.put(P.encode_msgpack(_good_telemetry(1, 0.5)))
        end = time.monotonic() + 5
        while link.latest() is None and time.monotonic() < end:
            time.sleep(0.01)
        assert link.latest() is not None and link.health.frames == 1
        yield link, pub
    finally:
        pub.undeclare()
        link.close()


@settings(SETTINGS, max_examples=8)
@given(frames=st.lists(telemetry_frame(), min_size=BATCH, max_size=BATCH))
def test_hostile_telemetry_is_counted_as_bad_and_changes_nothing(listening_link: tuple[PackLink, Any], frames: list[Any]) -> None:
    link, pub = listening_link
    good = link.latest()
    bad0 = link.health.bad_frames
    for raw, _kind in frames:
        pub.put(raw)
    end = time.monotonic() + 5.0
    while link.health.bad_frames < bad0 + len(frames) and time.monotonic() < end:
        time.sleep(0.005)
    assert link.health.bad_frames == bad0 + len(frames), [k for _r, k in frames]
    assert link.health.frames == 1 and link.latest() is good
    assert link.health.last_error
    STATS["telemetry"] += len(frames)


def test_figures() -> None:
    """Print the totals for the README (run with -s)."""
    total = STATS["pack"] + STATS["exec"] + STATS["telemetry"]
    took, cpu = time.monotonic() - STATS["t0"], time.process_time() - STATS["cpu0"]
    print(
        f"\nframe fuzz: {total} hostile frames ({STATS['pack']} pack commands, {STATS['exec']} remote commands, "
        f"{STATS['telemetry']} telemetry), all refused, {took:.1f} s wall with the router and pack start-up ({cpu:.1f} s CPU in the test process)"
    )
    if STATS["pack"] and STATS["exec"] and STATS["telemetry"]:
        assert total >= 1000
