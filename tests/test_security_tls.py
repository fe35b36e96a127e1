"""TLS endpoints: the shipped secure router on a ``tls/`` endpoint accepts a client that checks
it with the site's CA and refuses one without that CA (or with another CA).

Certificates come from ``deploy/secure/make-certs.sh`` (openssl) in a temporary folder; the
router is ``onwing router --config`` on a copy of ``deploy/secure/router.json5`` that points
at them. Skipped (with the reason) when openssl is missing or this zenoh wheel has no TLS.
"""

from __future__ import annotations

import shutil
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest
import zenoh

from skills.pack import netconfig as nc
from tests.support.packproc import REPO, ProcessError, stop_process, wait_port
from tests.support.ports import free_port

SECURE = REPO / "deploy" / "secure"
PASSWORD = "tls-test-pw"


def _make_certs(out: Path) -> Path:
    subprocess.run(["sh", str(SECURE / "make-certs.sh"), str(out), "localhost"], check=True, capture_output=True, timeout=60, cwd=str(REPO))
    return out


def _tls_compiled(certs: Path) -> bool:
    ep = f"tls/127.0.0.1:{free_port()}"
    tls = {"listen_certificate": str(certs / "router.pem"), "listen_private_key": str(certs / "router-key.pem")}
    try:
        zenoh.open(nc.zenoh_config(nc.router_config([ep], extra={"transport": {"link": {"tls": tls}}}))).close()
    except zenoh.ZError as exc:
        if "tls" in str(exc).lower() and ("unsupported" in str(exc).lower() or "not" in str(exc).lower()):
            return False
        raise
    return True


@pytest.fixture(scope="module")
def tls_site(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[str, Path, Path]]:
    """(tls endpoint, the site's certificate folder, another CA's folder) with the router running."""
    if shutil.which("openssl") is None:
        pytest.skip("openssl is not installed: cannot make the test certificates")
    tmp = tmp_path_factory.mktemp("tls")
    certs = _make_certs(tmp / "site")
    other = _make_certs(tmp / "other")
    if not _tls_compiled(certs):
        pytest.skip("this eclipse-zenoh wheel has no TLS transport compiled in")
    users = tmp / "users.txt"
    users.write_text(f"operator:{PASSWORD}\n")
    text = (SECURE / "router.json5").read_text()
    for name in ("ca.pem", "router.pem", "router-key.pem"):
        assert f"deploy/secure/tls/{name}" in text
        text = text.replace(f"deploy/secure/tls/{name}", str(certs / name))
    cfg = tmp / "router.json5"
    cfg.write_text(text.replace("deploy/secure/users.example.txt", str(users)))
    port = free_port()
    ep = f"tls/127.0.0.1:{port}"
    log = tmp / "router.log"
    with log.open("wb") as f:
        proc = subprocess.Popen(
            [sys.executable, "-m", "executive.cli", "router", "--config", str(cfg), "--listen", ep, "--quiet"],
            stdout=f,
            stderr=subprocess.STDOUT,
            cwd=str(REPO),
        )
        try:
            try:
                wait_port(port, 10.0, proc)
            except ProcessError as exc:
                raise ProcessError(f"TLS router did not start: {exc}\n{log.read_text()}") from None
            yield ep, certs, other
        finally:
            stop_process(proc)


def _site_client_connects(ep: str, certs: Path) -> None:
    """The positive control of every refusal: the site's operator, trusting the site's CA, connects."""
    with zenoh.open(_client(ep, certs / "ca.pem")) as s:
        assert len(s.info.routers_zid()) == 1


def _client(ep: str, ca: Path | None, *, endpoint_host: str = "localhost", password: str = PASSWORD) -> zenoh.Config:
    ep = ep.replace("127.0.0.1", endpoint_host)
    extra = {"transport": {"link": {"tls": {"root_ca_certificate": str(ca)}}}} if ca is not None else None
    cfg = nc.client_config([ep], user="operator", password=password, connect_timeout_ms=800, extra=extra)
    return nc.zenoh_config(cfg, str(SECURE / "clients" / "remote-operator-tls.json5")) if ca is not None else nc.zenoh_config(cfg)


@pytest.mark.parametrize("host", ["localhost", "127.0.0.1"])
def test_a_client_with_the_site_ca_connects_over_tls(tls_site: tuple[str, Path, Path], host: str) -> None:
    ep, certs, _other = tls_site
    with zenoh.open(_client(ep, certs / "ca.pem", endpoint_host=host)) as s:
        assert len(s.info.routers_zid()) == 1


def test_a_client_without_the_ca_is_refused(tls_site: tuple[str, Path, Path]) -> None:
    ep, certs, _other = tls_site
    with pytest.raises(zenoh.ZError, match="Unable to connect"):
        zenoh.open(_client(ep, None)).close()
    _site_client_connects(ep, certs)


def test_a_client_trusting_another_ca_is_refused(tls_site: tuple[str, Path, Path]) -> None:
    ep, certs, other = tls_site
    with pytest.raises(zenoh.ZError, match="Unable to connect"):
        zenoh.open(_client(ep, other / "ca.pem")).close()
    _site_client_connects(ep, certs)


def test_tls_does_not_replace_the_password(tls_site: tuple[str, Path, Path]) -> None:
    ep, certs, _other = tls_site
    with pytest.raises(zenoh.ZError, match="Unable to connect"):
        zenoh.open(_client(ep, certs / "ca.pem", password="wrong")).close()
    _site_client_connects(ep, certs)


def test_a_plain_tcp_client_cannot_talk_to_the_tls_endpoint(tls_site: tuple[str, Path, Path]) -> None:
    ep, certs, _other = tls_site
    cfg = nc.client_config([ep.replace("tls/", "tcp/")], user="operator", password=PASSWORD, connect_timeout_ms=800)
    with pytest.raises(zenoh.ZError, match="Unable to connect"):
        zenoh.open(nc.zenoh_config(cfg)).close()
    _site_client_connects(ep, certs)
