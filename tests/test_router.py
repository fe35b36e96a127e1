"""skills.pack.netconfig and ``onwing router``: configs zenoh accepts, nodes meeting through a router subprocess."""

from __future__ import annotations

import contextlib
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest
import zenoh

from skills.pack import netconfig as nc
from tests.support.packproc import REPO, open_client_session, start_router, status_mb, stop_process, wait_port
from tests.support.ports import free_port


def _get(conf: zenoh.Config, key: str) -> object:
    return json.loads(conf.get_json(key))


def test_client_config_is_explicit_and_quiet() -> None:
    cfg = nc.client_config(["tcp/127.0.0.1:7447"])
    assert cfg["mode"] == "client"
    assert cfg["connect"]["endpoints"] == ["tcp/127.0.0.1:7447"]
    assert cfg["listen"]["endpoints"] == []
    assert cfg["scouting"]["multicast"]["enabled"] is False
    assert cfg["scouting"]["gossip"]["enabled"] is False
    z = nc.zenoh_config(cfg)
    assert _get(z, "scouting/multicast/enabled") is False
    assert _get(z, "connect/endpoints") == ["tcp/127.0.0.1:7447"]


def test_every_config_turns_shared_memory_off_with_or_without_credentials() -> None:
    assert _get(nc.zenoh_config({"mode": "client"}), "transport/shared_memory/enabled") is True  # zenoh's default
    configs = [
        nc.client_config(["tcp/127.0.0.1:7447"]),
        nc.client_config(["tcp/127.0.0.1:7447"], user="pack", password="s3cret"),
        nc.router_config(["tcp/127.0.0.1:7447"]),
        nc.peer_config(listen_endpoints=["tcp/127.0.0.1:7447"]),
    ]
    for cfg in configs:
        assert _get(nc.zenoh_config(cfg), "transport/shared_memory/enabled") is False, cfg
    assert _get(nc.zenoh_config(configs[1]), "transport/auth/usrpwd/user") == "pack"


@pytest.mark.parametrize("path", sorted(str(p.relative_to(REPO)) for p in (REPO / "deploy").rglob("*.json5")))
def test_shipped_configs_turn_shared_memory_off(path: str) -> None:
    assert _get(zenoh.Config.from_file(str(REPO / path)), "transport/shared_memory/enabled") is False


def _router_state(pid: int) -> tuple[list[str], list[str], float]:
    """The router's thread names, the Zenoh shared-memory files it holds open, its private memory (MB)."""
    threads = [Path(f"/proc/{pid}/task/{t}/comm").read_text().strip() for t in os.listdir(f"/proc/{pid}/task")]
    fds = []
    for fd in os.listdir(f"/proc/{pid}/fd"):
        with contextlib.suppress(OSError):
            fds.append(os.readlink(f"/proc/{pid}/fd/{fd}"))
    return threads, [f for f in fds if f.startswith("/dev/shm/") and f.endswith(".zenoh")], status_mb(pid)["private_mb"]


#: a bare zenoh router with zenoh's shared memory on (its default): the positive control below
_SHM_ROUTER = """
import json, sys, time, zenoh
c = zenoh.Config()
c.insert_json5("mode", '"router"')
c.insert_json5("listen/endpoints", json.dumps([sys.argv[1]]))
c.insert_json5("scouting/multicast/enabled", "false")
c.insert_json5("scouting/gossip/enabled", "false")
c.insert_json5("transport/shared_memory/enabled", "true")
with zenoh.open(c):
    time.sleep(300)
"""


def _shm_client(port: int) -> zenoh.Session:
    c = zenoh.Config()
    c.insert_json5("mode", '"client"')
    c.insert_json5("connect/endpoints", json.dumps([f"tcp/127.0.0.1:{port}"]))
    c.insert_json5("scouting/multicast/enabled", "false")
    c.insert_json5("transport/shared_memory/enabled", "true")
    return zenoh.open(c)


def _route_big_samples(a: zenoh.Session, b: zenoh.Session, router_pid: int) -> tuple[list[int], tuple, tuple]:
    """50 samples of 10 kB from ``a`` to ``b`` through the router; (sizes received, router state before, after)."""
    got: list[int] = []
    sub = b.declare_subscriber("onwing/@v1/t/big", lambda sample: got.append(len(sample.payload.to_bytes())))
    pub = a.declare_publisher("onwing/@v1/t/big", congestion_control=zenoh.CongestionControl.BLOCK)
    try:
        time.sleep(0.3)  # the subscription reaches the router
        before = _router_state(router_pid)
        for _ in range(50):
            pub.put(b"x" * 10_000)
        deadline = time.monotonic() + 5.0
        while len(got) < 50 and time.monotonic() < deadline:
            time.sleep(0.02)
        after = _router_state(router_pid)
    finally:
        pub.undeclare()
        sub.undeclare()
    return got, before, after


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads the router's threads and files in /proc")
def test_large_samples_routed_between_clients_leave_the_router_as_it_was() -> None:
    """50 samples of 10 kB through the router: no shared memory mapped, no watchdog thread, no memory step.

    With zenoh's shared-memory transport on (its default) the first routed put over 3 kB
    maps the sender's pool in the router and starts its ``Watchdog Validator`` thread, and
    the router's private memory steps up ~9 MB for good (9.5 -> 18.8 MB when measured): the
    step every demo soak saw once. onwing's configs turn shared memory off. The same samples
    through a bare zenoh router and clients with shared memory on show the mapping (the
    check can see it).
    """
    port = free_port()
    with start_router(port) as proc:
        a, b = open_client_session(port), open_client_session(port)
        try:
            got, (_threads0, shm0, private0), (threads1, shm1, private1) = _route_big_samples(a, b, proc.pid)
        finally:
            a.close()
            b.close()
    assert got == [10_000] * 50
    assert shm0 == [] and shm1 == [], f"the router maps shared memory: {shm1}"
    assert not any(t.startswith("Watchdog") for t in threads1), f"shared-memory watchdog threads in the router: {threads1}"
    assert private1 - private0 < 3.0, f"router private memory {private0:.1f} -> {private1:.1f} MB"
    # the positive control: zenoh's default (shared memory on) does map the pool in the router
    port2 = free_port()
    shm_router = subprocess.Popen([sys.executable, "-c", _SHM_ROUTER, f"tcp/127.0.0.1:{port2}"], cwd=str(REPO))
    try:
        wait_port(port2, 10.0, shm_router)
        a, b = _shm_client(port2), _shm_client(port2)
        try:
            got_on, _before_on, (_threads_on, shm_on, _private_on) = _route_big_samples(a, b, shm_router.pid)
        finally:
            a.close()
            b.close()
    finally:
        stop_process(shm_router)
    assert got_on == [10_000] * 50 and shm_on, f"with shared memory on, the router holds no zenoh pool: {shm_on}"


def test_router_and_peer_configs_zenoh_accepts() -> None:
    r = nc.zenoh_config(nc.router_config(["tcp/127.0.0.1:7500"]))
    assert _get(r, "mode") == "router" and _get(r, "listen/endpoints") == ["tcp/127.0.0.1:7500"]
    p = nc.zenoh_config(nc.peer_config(listen_endpoints=["tcp/127.0.0.1:7501"]))
    assert _get(p, "mode") == "peer" and _get(p, "listen/endpoints") == ["tcp/127.0.0.1:7501"]


def test_credentials_and_extra_settings() -> None:
    cfg = nc.client_config("tcp/127.0.0.1:7447", user="pack", password="s3cret", extra={"transport": {"link": {"tx": {"lease": 2000}}}})
    z = nc.zenoh_config(cfg)
    assert _get(z, "transport/auth/usrpwd/user") == "pack"
    assert _get(z, "transport/link/tx/lease") == 2000
    with pytest.raises(ValueError, match="both"):
        nc.client_config("tcp/127.0.0.1:7447", user="x")


@pytest.mark.parametrize("bad", ["127.0.0.1:7447", "tcp/127.0.0.1", "tcp/:7447", "tcp/h:99999", "carrier-pigeon/x:1"])
def test_malformed_endpoints_are_refused(bad: str) -> None:
    with pytest.raises(ValueError, match="endpoint"):
        nc.client_config([bad])


def test_no_endpoint_is_refused() -> None:
    with pytest.raises(ValueError, match="connect endpoint"):
        nc.client_config([])
    with pytest.raises(ValueError, match="listen endpoint"):
        nc.router_config([])


def test_unknown_config_key_is_a_clear_error() -> None:
    with pytest.raises(ValueError, match="invalid zenoh configuration"):
        nc.zenoh_config({"mode": "client", "no_such_key": 1})


def test_json5_text_round_trips_through_zenoh(tmp_path: Path) -> None:
    f = tmp_path / "r.json5"
    f.write_text(nc.to_json5(nc.router_config(["tcp/127.0.0.1:7502"]), comment="test router"))
    z = zenoh.Config.from_file(str(f))
    assert _get(z, "listen/endpoints") == ["tcp/127.0.0.1:7502"]


def test_shipped_router_config_loads_and_cli_overrides_its_endpoint() -> None:
    base = REPO / "deploy" / "router.json5"
    z = zenoh.Config.from_file(str(base))
    assert _get(z, "mode") == "router"
    assert _get(z, "scouting/multicast/enabled") is False and _get(z, "scouting/gossip/enabled") is False
    z2 = nc.zenoh_config({"listen": {"endpoints": ["tcp/127.0.0.1:7600"]}}, str(base))
    assert _get(z2, "listen/endpoints") == ["tcp/127.0.0.1:7600"]


def test_two_clients_meet_through_the_router_subprocess() -> None:
    port = free_port()
    with start_router(port):
        a, b = open_client_session(port), open_client_session(port)
        try:
            q = a.declare_queryable("onwing/@v1/t/echo", lambda query: query.reply(query.key_expr, b"pong"), complete=True)
            time.sleep(0.1)
            replies = list(b.get("onwing/@v1/t/echo", timeout=2.0))
            assert [r.ok.payload.to_bytes() for r in replies if r.ok] == [b"pong"]
            q.undeclare()
        finally:
            a.close()
            b.close()


def test_router_from_the_shipped_config_file_with_listen_override() -> None:
    port = free_port()
    cmd = [
        sys.executable,
        "-m",
        "executive.cli",
        "router",
        "--config",
        str(REPO / "deploy" / "router.json5"),
        "--listen",
        f"tcp/127.0.0.1:{port}",
    ]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, cwd=str(REPO))
    try:
        wait_port(port, 10.0, proc)
        s = open_client_session(port)
        s.close()
    finally:
        code = stop_process(proc)
    out = proc.stdout.read().decode() if proc.stdout else ""
    assert code == 0 and f"tcp/127.0.0.1:{port}" in out and "stopped" in out


def test_router_with_a_bad_config_exits_2(tmp_path: Path) -> None:
    bad = tmp_path / "bad.json5"
    bad.write_text("{ mode: 'router', bogus_section: {} }")
    proc = subprocess.run(
        [sys.executable, "-m", "executive.cli", "router", "--config", str(bad)], capture_output=True, text=True, cwd=str(REPO), timeout=30
    )
    assert proc.returncode == 2 and "invalid zenoh configuration" in proc.stderr


def test_credentials_are_checked_by_a_router_with_a_user_dictionary(tmp_path: Path) -> None:
    users = tmp_path / "users.txt"
    users.write_text("pack:pack-pw\n")
    port = free_port()
    ep = nc.loopback_endpoint(port)
    router = nc.router_config([ep], extra={"transport": {"auth": {"usrpwd": {"dictionary_file": str(users)}}}})
    with zenoh.open(nc.zenoh_config(router)):
        good = zenoh.open(nc.zenoh_config(nc.client_config([ep], user="pack", password="pack-pw")))
        try:
            assert len(good.info.routers_zid()) == 1
        finally:
            good.close()
        for creds in ({"user": "pack", "password": "wrong"}, {}):
            with pytest.raises(zenoh.ZError, match="Unable to connect"):
                zenoh.open(nc.zenoh_config(nc.client_config([ep], connect_timeout_ms=500, **creds))).close()


def test_a_busy_port_is_reported_without_rust_source_paths() -> None:
    port = free_port()
    with start_router(port):
        proc = subprocess.run(
            [sys.executable, "-m", "executive.cli", "router", "--listen", f"tcp/127.0.0.1:{port}"],
            capture_output=True,
            text=True,
            cwd=str(REPO),
            timeout=30,
        )
    assert proc.returncode == 2 and "Address already in use" in proc.stderr and ".rs:" not in proc.stderr


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's mallopt")
def test_the_router_bounds_glibcs_allocator() -> None:
    """``bound_allocator`` sets glibc's arena cap and mmap threshold (mallopt returns 1 for each);
    run in a fresh interpreter, as ``onwing router`` runs it, before zenoh starts its threads."""
    code = "from executive.commands.router_cmd import bound_allocator; print(bound_allocator())"
    out = subprocess.run([sys.executable, "-c", code], cwd=str(REPO), capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "True"


def test_router_with_the_system_allocator_starts_and_stops() -> None:
    port = free_port()
    with start_router(port, extra_args=("--malloc", "system")) as proc:
        assert proc.poll() is None
