"""skills.netconfig and ``onwing router``: configs zenoh accepts, nodes meeting through a router subprocess."""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path

import pytest
import zenoh

from skills import netconfig as nc
from tests.conftest import free_port
from tests.packproc import REPO, start_router, stop_process, wait_port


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


def _client(port: int) -> zenoh.Session:
    return zenoh.open(nc.zenoh_config(nc.client_config([nc.loopback_endpoint(port)])))


def test_two_clients_meet_through_the_router_subprocess() -> None:
    port = free_port()
    with start_router(port):
        a, b = _client(port), _client(port)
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
        s = _client(port)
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
