"""Benchmarks of refusing bad input and of the secured router (prints figures; asserts nothing).

1. Validator: median time of ``check_mission`` to refuse each class of broken mission, against
   the valid base mission (the baseline, measured in the same run).
2. Pack: median round trip of a refused command frame (NaN, oversized, random bytes, wrong
   schema) against an accepted ``heartbeat`` (baseline), pack and router as subprocesses.
3. Secured router: median round trip of an operator's ``status`` query to an executive through
   ``deploy/secure/router.json5`` (user/password + ACL) against the same through a plain router
   (baseline); and how long a denied query (a viewer's abort) takes to come back empty.

Run: ``python bench/bench_fuzz.py [--n 300]``.
"""

from __future__ import annotations

import argparse
import json
import secrets
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import yaml
import zenoh

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from executive.mission import check_mission  # noqa: E402
from skills.pack import netconfig as nc  # noqa: E402
from skills.pack import protocol as P  # noqa: E402
from tests.support.fuzz import BASE, ROBOT  # noqa: E402
from tests.support.packproc import PackClient, start_pack, start_router, stop_process, wait_port  # noqa: E402
from tests.support.ports import free_port  # noqa: E402


def median_ms(fn: Callable[[], object], n: int) -> float:
    fn()
    times = []
    for _ in range(n):
        t = time.perf_counter()
        fn()
        times.append((time.perf_counter() - t) * 1e3)
    return statistics.median(times)


def bench_validator(n: int, tmp: Path) -> None:
    deep = "{hold: {duration_s: 1}}"
    for _ in range(1500):
        deep = f"{{invert: {{child: {deep}}}}}"
    bomb = "\n".join(
        ["a0: &a0 [" + ", ".join(["x"] * 12) + "]"] + [f"a{k}: &a{k} [" + ", ".join([f"*a{k - 1}"] * 12) + "]" for k in range(1, 8)]
    )
    for i in range(5):
        (tmp / f"c{i}.yaml").write_text(yaml.safe_dump({"tree": {"include": {"file": f"c{(i + 1) % 5}.yaml"}}}))
    base = yaml.safe_dump(BASE, sort_keys=False)
    cases = {
        "valid base mission (baseline)": base,
        "NaN parameter": base.replace("feed_mm: 20.0", "feed_mm: .nan"),
        "unknown node": base.replace("uncoil:", "uncoill:"),
        "YAML syntax error": base.replace("tick_hz: 50", "tick_hz: [50"),
        "nested 1500 deep": f"robot: {ROBOT}\ntree: {deep}\n",
        "alias bomb (12^8 values)": f"robot: {ROBOT}\n{bomb}\ntree: {{sequence: {{children: *a7}}}}\n",
        "include cycle of 5 files": f"robot: {ROBOT}\ntree: {{include: {{file: c0.yaml}}}}\n",
    }
    print("1. validator: median time to check (ms), ratio to the valid mission")
    ref = None
    for name, text in cases.items():
        p = tmp / "m.yaml"
        p.write_text(text)
        ms = median_ms(lambda p=p: check_mission(p), max(20, n // 10))
        ref = ref or ms
        print(f"   {name:<32} {ms:8.2f} ms   x{ms / ref:6.3f}")


def bench_pack(n: int) -> None:
    port = free_port()
    good = P.encode(P.Heartbeat(schema=P.SCHEMA, seq=1))
    frames = {
        "heartbeat, accepted (baseline)": ("heartbeat", good),
        "setpoint with NaN": (
            "setpoint",
            json.dumps({"type": "setpoint", "schema": 1, "seq": 1, "spools_mm": [0.0] * 24, "drum_feed_mm": 1})
            .replace("1}", "NaN}")
            .encode(),
        ),
        "wrong schema version": ("hold", b'{"type": "hold", "schema": 2, "seq": 1}'),
        "random bytes (64)": ("state", secrets.token_bytes(64)),
        "oversized (100 kB)": ("hold", b'{"type": "hold", "schema": 1, "seq": 1}' + b" " * 100_000),
    }
    print("2. pack: median round trip of a command (ms), ratio to an accepted heartbeat")
    with start_router(port), start_pack(port, "bz"), PackClient(port, "bz") as c:
        ref = None
        for name, (key, raw) in frames.items():

            def rt(key: str = key, raw: bytes = raw) -> None:
                list(c.session.get(c.keys.pack_cmd(key), payload=raw, timeout=5.0))

            ms = median_ms(rt, n)
            ref = ref or ms
            print(f"   {name:<32} {ms:8.3f} ms   x{ms / ref:6.3f}")


def _router(cfg_file: Path | None, port: int) -> subprocess.Popen[bytes]:
    cmd = [sys.executable, "-m", "executive.cli", "router", "--listen", f"tcp/127.0.0.1:{port}", "--quiet"]
    if cfg_file is not None:
        cmd += ["--config", str(cfg_file)]
    proc = subprocess.Popen(cmd, cwd=str(REPO), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    wait_port(port, 10.0, proc)
    return proc


def bench_secure(n: int, tmp: Path) -> None:
    pw = {r: secrets.token_urlsafe(12) for r in ("executive", "operator-r1", "viewer")}  # operator-r1 operates r1
    users = tmp / "users.txt"
    users.write_text("".join(f"{r}:{p}\n" for r, p in pw.items()))
    cfg = tmp / "router.json5"
    cfg.write_text((REPO / "deploy/secure/router.json5").read_text().replace("deploy/secure/users.example.txt", str(users)))
    keys = P.Keys("r1")
    status = json.dumps({"schema": 1}).encode()
    print("3. router: median round trip of an operator's status query (ms), ratio to a plain router")
    ref = None
    for name, file in (("plain router (baseline)", None), ("secure router (auth + ACL)", cfg)):
        port = free_port()
        proc = _router(file, port)
        ep = nc.loopback_endpoint(port)

        def sess(role: str, ep: str = ep, file: Path | None = file) -> zenoh.Session:
            creds = {"user": role, "password": pw[role]} if file is not None else {}
            return zenoh.open(nc.zenoh_config(nc.client_config([ep], **creds)))

        try:
            with sess("executive") as ex, sess("operator-r1") as op, sess("viewer") as vw:
                q = ex.declare_queryable(keys.exec_cmd_prefix + "/*", lambda query: query.reply(query.key_expr, b"{}"), complete=True)
                time.sleep(0.3)
                ms = median_ms(lambda op=op: list(op.get(keys.exec_cmd("status"), payload=status, timeout=2.0)), n)
                ref = ref or ms
                print(f"   {name:<32} {ms:8.3f} ms   x{ms / ref:6.3f}")
                if file is not None:
                    denied = median_ms(lambda vw=vw: list(vw.get(keys.exec_cmd("abort"), payload=status, timeout=2.0)), max(20, n // 10))
                    print(f"   {'denied query (viewer abort)':<32} {denied:8.3f} ms   (comes back empty, no timeout)")
                q.undeclare()
        finally:
            stop_process(proc)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--n", type=int, default=300, help="repetitions per figure")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as d:
        bench_validator(args.n, Path(d))
        bench_pack(args.n)
        bench_secure(args.n, Path(d))


if __name__ == "__main__":
    main()
