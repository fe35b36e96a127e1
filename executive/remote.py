"""Remote control of a running mission over Zenoh: the executive's side and the operator's.

The executive (:class:`RemoteServer`) serves ``onwing/@v1/<id>/exec/cmd/<command>``
(status, pause, resume, abort, step, nudge) as queryables (a command must name its robot: a
query with wildcards, ``onwing/@v1/*/exec/cmd/abort``, is refused; only ``status`` may go to
every robot at once, which is how :func:`list_robots` sees the fleet), publishes its status
(:class:`skills.pack.protocol.ExecStatus`, JSON) at ``onwing/@v1/<id>/exec/status`` (at most
every ``min_period_s`` of wall time, and at once on every state change), and holds the
liveliness token ``onwing/@v1/<id>/alive/exec``.

Requests are JSON :class:`skills.pack.protocol.ExecCommand` (an empty payload is the same as
``{"schema": 1}``; one larger than ``MAX_FRAME_BYTES`` is refused unread). ``status``
replies with the ExecStatus; the others reply with an :class:`skills.pack.protocol.Ack` whose
``state`` is the executive's state. A malformed payload, an unknown command or a command
that cannot be carried out gets an error reply (an Ack with ``ok: false`` and the reason)
and changes nothing.

A nudge is clipped, per axis, to the ``max_nudge_deg`` of the running skill that consumes it
(the endoscope skill's parameter, the one place that limit is set) before it is handed to the
executive, and the accepted nudge's Ack says in ``error`` (empty on every other accepted
command) the angles the heading will turn by and what was clipped: the operator learns what
happens, not only that something did. A consumer that declares no limit gets the executive's
own bound (:data:`executive.operator_queue.MAX_NUDGE_RAD`), beyond which a nudge is refused.

:func:`send_command` and :func:`list_robots` are the operator's side (used by ``onwing remote``).
"""

from __future__ import annotations

import contextlib
import math
import threading
import time
from typing import Any

import msgspec
import zenoh

from skills.pack import protocol as P

__all__ = ["RemoteServer", "send_command", "RemoteReply", "clip_nudge", "RobotEntry", "list_robots", "executives_present"]

#: the blackboard entry nudges go to (executive.schema.NUDGE_KEY; not imported: the client stays light)
_NUDGE_KEY = "endoscope_nudge"


def clip_nudge(yaw_rad: float, pitch_rad: float, limit_deg: float | None, skill: str = "") -> tuple[float, float, str]:
    """(yaw, pitch) clipped per axis to ``limit_deg`` (None: not clipped), and the sentence the
    operator's reply gives: the angles the heading turns by and, when clipped, from what and why."""
    yaw, pitch = yaw_rad, pitch_rad
    clipped = []
    if limit_deg is not None and math.isfinite(yaw) and math.isfinite(pitch):
        lim = math.radians(limit_deg)
        for name, v in (("yaw", yaw_rad), ("pitch", pitch_rad)):
            if abs(v) > lim:
                clipped.append(f"{name} {math.degrees(v):+.1f}")
        yaw, pitch = max(-lim, min(lim, yaw)), max(-lim, min(lim, pitch))
    note = f"the heading turns by yaw {math.degrees(yaw):+.1f} deg, pitch {math.degrees(pitch):+.1f} deg; the arm follows from its next advance"
    if clipped:
        note += f" (asked {' and '.join(clipped)} deg: clipped to {skill or 'the skill'}'s max_nudge_deg of {limit_deg:g} deg)"
    return yaw, pitch, note


_exec_cmd_decoder = msgspec.json.Decoder(P.ExecCommand)
_status_decoder = msgspec.json.Decoder(P.ExecStatus)


class RemoteServer:
    """Serve remote commands for ``executive`` on ``session`` (borrowed, not closed).

    Args:
        session: an open Zenoh session (usually the pack link's).
        robot_id: robot id of the keys.
        executive: the :class:`executive.runner.Executive` to steer.
        min_period_s: least wall time between status publications (state changes go at once).
        command_wait_s: how long a command waits for the tick loop to apply it.
    """

    def __init__(
        self, session: zenoh.Session, robot_id: str, executive: Any, *, min_period_s: float = 0.05, command_wait_s: float = 2.0
    ) -> None:
        self.keys = P.Keys(robot_id)
        self.session = session
        self.executive = executive
        self.min_period_s = min_period_s
        self.command_wait_s = command_wait_s
        self._last_pub = 0.0
        self._last_state = ""
        self._lock = threading.Lock()
        self._closed = False
        self._pub = session.declare_publisher(self.keys.exec_status)
        self._q = session.declare_queryable(f"{self.keys.exec_cmd_prefix}/*", self._on_query, complete=True)
        self._token = session.liveliness().declare_token(self.keys.alive_exec)
        executive.listeners.append(self._on_status)

    def _ack(self, ok: bool, error: str, seq: int = 0) -> bytes:
        st = self.executive.status()
        return P.encode(P.Ack(schema=P.SCHEMA, seq=seq, ok=ok, error=error, sim_time_s=st.sim_time_s, state=st.state))

    def _on_query(self, query: zenoh.Query) -> None:
        try:
            key = str(query.key_expr)
            cmd = key.rsplit("/", 1)[-1]
            if key != self.keys.exec_cmd(cmd) and cmd != "status":
                query.reply_err(
                    self._ack(False, f"{cmd!r} sent to {key}: a command must name one robot ({self.keys.exec_cmd_prefix}/<command>)")
                )
                return
            own = self.keys.exec_cmd(cmd)  # replies on this robot's own key (the query's may have wildcards)
            payload = query.payload.to_bytes() if query.payload is not None else b""
            if len(payload) > P.MAX_FRAME_BYTES:
                query.reply_err(self._ack(False, f"{cmd!r} request of {len(payload)} bytes exceeds {P.MAX_FRAME_BYTES}: refused unread"))
                return
            try:
                req = _exec_cmd_decoder.decode(payload) if payload.strip() else P.ExecCommand(schema=P.SCHEMA)
            except (msgspec.ValidationError, msgspec.DecodeError) as exc:
                query.reply_err(self._ack(False, f'malformed {cmd!r} request: {exc} (send JSON like {{"schema": 1}})'))
                return
            if req.schema != P.SCHEMA:
                query.reply_err(self._ack(False, f"schema {req.schema} is not supported (the executive speaks {P.SCHEMA})", req.seq))
                return
            if cmd == "status":
                query.reply(own, msgspec.json.encode(self.executive.status()))
                return
            if cmd not in P.EXEC_COMMANDS:
                query.reply_err(self._ack(False, f"unknown command {cmd!r}: use one of {', '.join(P.EXEC_COMMANDS)}", req.seq))
                return
            yaw, pitch, note = req.yaw_rad, req.pitch_rad, ""
            if cmd == "nudge":
                limit, skill = self._nudge_limit_deg()
                yaw, pitch, note = clip_nudge(yaw, pitch, limit, skill)
            ok, err = self.executive.request(
                cmd, yaw_rad=yaw, pitch_rad=pitch, operator=req.operator or "remote", wait_s=self.command_wait_s
            )
            if ok:
                query.reply(own, self._ack(True, note, req.seq))
            else:
                query.reply_err(self._ack(False, err, req.seq))
        except Exception as exc:  # noqa: BLE001 - never let a query kill the callback thread
            with contextlib.suppress(Exception):
                query.reply_err(self._ack(False, f"internal error: {type(exc).__name__}: {exc}"))

    def _nudge_limit_deg(self) -> tuple[float | None, str]:
        """The smallest ``max_nudge_deg`` of the running skills that consume nudges, and the name of
        that skill; (None, "") when none runs or none declares one. Reads the skills' parameters
        (fixed when the tree was built) and their status, never changes the tree."""
        best: tuple[float | None, str] = (None, "")
        root = getattr(self.executive, "root", None)
        if root is None:
            return best
        for b in root.iterate():
            spec = getattr(type(b), "spec", None)
            if spec is None or _NUDGE_KEY not in spec.reads or getattr(b.status, "value", "") != "RUNNING":
                continue
            lim = (getattr(b, "params", None) or {}).get("max_nudge_deg")
            if isinstance(lim, int | float) and (best[0] is None or lim < best[0]):
                best = (float(lim), b.name)
        return best

    def _on_status(self, st: P.ExecStatus) -> None:
        now = time.monotonic()
        with self._lock:
            if self._closed:
                return
            if st.state == self._last_state and now - self._last_pub < self.min_period_s:
                return
            self._last_pub, self._last_state = now, st.state
            self._pub.put(msgspec.json.encode(st))

    def close(self) -> None:
        """Undeclare everything (idempotent); the session stays open."""
        with self._lock:
            if self._closed:
                return
            self._closed = True
        if self._on_status in self.executive.listeners:
            self.executive.listeners.remove(self._on_status)
        for ent in (self._q, self._pub, self._token):
            with contextlib.suppress(Exception):
                ent.undeclare()


def executives_present(session: zenoh.Session, timeout_s: float = 1.0) -> list[str]:
    """The robot ids whose executive holds its liveliness token on this router, sorted (for an
    operator who asked for an id nobody answers to)."""
    ids = set()
    for r in session.liveliness().get(P.Keys("any").alive_exec.replace("/any/", "/*/"), timeout=timeout_s):
        if r.ok is not None:
            parts = str(r.ok.key_expr).split("/")
            if len(parts) > 2:
                ids.add(parts[2])
    return sorted(ids)


class RemoteReply(msgspec.Struct):
    """What an operator's command got back: ``error`` why it was refused, ``note`` what an
    accepted one does (a nudge: the angles applied)."""

    ok: bool
    error: str = ""
    state: str = ""
    status: P.ExecStatus | None = None
    note: str = ""


def send_command(
    session: zenoh.Session,
    robot_id: str,
    command: str,
    *,
    yaw_rad: float = 0.0,
    pitch_rad: float = 0.0,
    operator: str = "",
    timeout_s: float = 5.0,
) -> RemoteReply | None:
    """Send one command to the executive of ``robot_id``; None if no executive answered."""
    keys = P.Keys(robot_id)
    body = P.encode(
        P.ExecCommand(schema=P.SCHEMA, seq=int(time.time() * 1000) % 2**31, yaw_rad=yaw_rad, pitch_rad=pitch_rad, operator=operator)
    )
    replies = list(session.get(keys.exec_cmd(command), payload=body, timeout=timeout_s))
    if not replies:
        return None
    r = replies[0]
    sample = r.ok if r.ok is not None else r.err
    raw = sample.payload.to_bytes() if sample is not None else b""
    if r.ok is not None and command == "status":
        try:
            st = _status_decoder.decode(raw)
        except (msgspec.ValidationError, msgspec.DecodeError) as exc:
            return RemoteReply(False, f"unreadable status: {exc}")
        return RemoteReply(True, "", st.state, st)
    try:
        ack = P.decode_ack(raw)
    except P.ProtocolError:
        text = raw.decode("utf-8", "replace")
        return RemoteReply(False, "no answer in time" if text.strip().lower() == "timeout" else text)
    ok = ack.ok and r.ok is not None
    return RemoteReply(ok, "" if ok else ack.error, ack.state, note=ack.error if ok else "")


class RobotEntry(msgspec.Struct):
    """One robot present on the network: who holds its tokens, what arm its pack drives (from
    the pack's describe token), and its executive's status (None if none answered)."""

    robot_id: str
    pack: bool = False
    executive: bool = False
    sections: int | None = None
    spools: int | None = None
    cables: int | None = None
    robot_sha256_prefix: str = ""
    status: P.ExecStatus | None = None


#: how long list_robots listens to the executives' status publications, s (they publish every 50 ms while they run)
LIST_LISTEN_S = 0.4


def list_robots(session: zenoh.Session, timeout_s: float = 2.0) -> list[RobotEntry]:
    """Every robot with a pack or an executive reachable from ``session`` (any router of a mesh),
    sorted by robot id: the liveliness tokens ``onwing/@v1/*/alive/**`` say who is up; what each
    executive does comes from one ``status`` query to all of them (``onwing/@v1/*/exec/cmd/status``,
    which operators may send) and from their status publications, heard for :data:`LIST_LISTEN_S`
    (what viewers may see)."""
    robots: dict[str, RobotEntry] = {}
    heard: dict[str, P.ExecStatus] = {}
    lock = threading.Lock()

    def on_status(sample: zenoh.Sample) -> None:
        try:
            st = _status_decoder.decode(sample.payload.to_bytes())
        except (msgspec.ValidationError, msgspec.DecodeError):
            return
        with lock:
            heard[st.robot_id] = st

    sub = session.declare_subscriber("onwing/@v1/*/exec/status", on_status)
    t_listen = time.monotonic()

    def entry(rid: str) -> RobotEntry:
        return robots.setdefault(rid, RobotEntry(robot_id=rid))

    for r in session.liveliness().get("onwing/@v1/*/alive/**", timeout=timeout_s):
        if r.ok is None:
            continue
        key = str(r.ok.key_expr)
        parts = key.split("/")
        if len(parts) < 5 or parts[:2] != ["onwing", "@v1"] or parts[3] != "alive":
            continue
        e = entry(parts[2])
        fields = P.describe_token_fields(key)
        if fields is not None:
            _rid, e.sections, e.spools, e.cables, e.robot_sha256_prefix = fields
        elif parts[4:] == ["pack"]:
            e.pack = True
        elif parts[4:] == ["exec"]:
            e.executive = True
    body = P.encode(P.ExecCommand(schema=P.SCHEMA))
    for r in session.get("onwing/@v1/*/exec/cmd/status", payload=body, timeout=timeout_s):
        if r.ok is None:
            continue
        try:
            st = _status_decoder.decode(r.ok.payload.to_bytes())
        except (msgspec.ValidationError, msgspec.DecodeError):
            continue
        e = entry(st.robot_id)
        e.status = st
    time.sleep(max(0.0, LIST_LISTEN_S - (time.monotonic() - t_listen)))
    sub.undeclare()
    with lock:
        for rid, st in heard.items():
            e = entry(rid)
            if e.status is None:
                e.status = st
    return [robots[k] for k in sorted(robots)]
