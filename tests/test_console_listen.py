"""Where the console listens: only the address it is given, loopback unless secured.

Every socket here is on loopback: a non-loopback address is only ever *refused* (before
anything binds), and the secured console (TLS + credentials) is exercised on 127.0.0.1.
"""

from __future__ import annotations

import asyncio
import base64
import errno
import os
import socket
import ssl
import subprocess
import sys
from pathlib import Path

import aiohttp
import pytest

from cinepilot.adapters.zenoh_session import free_tcp_port
from cinepilot.cli import build_parser
from cinepilot.config.errors import ConfigError
from cinepilot.config.ground import parse_listen
from cinepilot.config.loader import parse_config
from cinepilot.console.link import GroundLink
from cinepilot.console.server import ConsoleError, ConsoleServer
from sitl.system import sim_config_text
from tests.console_serving import serving_console

pytestmark = pytest.mark.timeout(120)


def config_text(extra: str = "") -> str:
    return sim_config_text(14550, free_tcp_port()) + extra


def connect_refused(host: str, port: int) -> bool:
    with socket.socket() as s:
        s.settimeout(2.0)
        try:
            s.connect((host, port))
        except OSError as exc:
            return exc.errno == errno.ECONNREFUSED
        return False


def test_default_listen_address_is_loopback_8765() -> None:
    args = build_parser().parse_args(["console"])
    config = parse_config(config_text())
    assert args.listen is None
    assert parse_listen(config.console.listen) == ("127.0.0.1", 8765)


def test_binds_only_the_given_address(tmp_path: Path) -> None:
    async def scenario() -> None:
        config = parse_config(config_text())
        port = free_tcp_port()
        async with serving_console(config, port) as (server, _):
            async with aiohttp.ClientSession() as http, http.get(server.url) as r:
                assert r.status == 200
            # Another loopback address reaches the same interface: nothing listens there.
            assert await asyncio.to_thread(connect_refused, "127.0.0.2", port)
            # A Host header naming another server (DNS rebinding) and cross-origin posts.
            async with aiohttp.ClientSession() as http:
                async with http.get(f"{server.url}api/config",
                                    headers={"Host": f"evil.example:{port}"}) as r:  # fmt: skip
                    assert r.status == 421
                async with http.post(f"{server.url}api/shot", json={},
                                     headers={"Origin": "http://evil.example"}) as r:  # fmt: skip
                    assert r.status == 403

    asyncio.run(scenario())


@pytest.mark.parametrize("host", ["0.0.0.0", "192.168.1.10", "::", "drone.local"])
def test_refuses_a_network_address_without_tls_and_credentials(host: str) -> None:
    config = parse_config(config_text())
    with pytest.raises(ConsoleError, match="not loopback"):
        ConsoleServer(config, GroundLink(config), host, free_tcp_port())


def test_command_line_refuses_a_network_address_before_binding(tmp_path: Path) -> None:
    cfg = tmp_path / "ground.toml"
    cfg.write_text(config_text())
    port = free_tcp_port()
    command = ["console", "-c", str(cfg), "--listen", f"0.0.0.0:{port}"]
    result = subprocess.run(
        [sys.executable, "-m", "cinepilot", *command],
        capture_output=True, text=True, timeout=60, check=False,
    )  # fmt: skip
    assert result.returncode == 2
    assert "not loopback" in result.stderr and "tls_certificate" in result.stderr
    assert connect_refused("127.0.0.1", port)


def make_tls(folder: Path) -> tuple[Path, Path]:
    key, cert = folder / "console.key", folder / "console.pem"
    subprocess.run(
        ["openssl", "req", "-x509", "-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:P-256",
         "-nodes", "-keyout", str(key), "-out", str(cert), "-days", "2", "-subj", "/CN=console",
         "-addext", "subjectAltName=IP:127.0.0.1"],
        capture_output=True, check=True, timeout=30,
    )  # fmt: skip
    return cert, key


def test_secured_console_serves_https_with_basic_auth(tmp_path: Path) -> None:
    cert, key = make_tls(tmp_path)
    users = tmp_path / "console-users"
    users.write_text("# user:password\ndirector:take-two\n")
    users.chmod(0o600)
    extra = (
        f'\n[console]\ntls_certificate = "{cert}"\ntls_private_key = "{key}"\n'
        f'credentials_file = "{users}"\n'
    )
    config = parse_config(config_text(extra))
    assert config.console.secured
    # A network address is allowed now (not bound here: tests stay on loopback).
    ConsoleServer(config, GroundLink(config), "0.0.0.0", free_tcp_port())

    async def scenario() -> None:
        async with serving_console(config) as (server, _):
            assert server.url.startswith("https://127.0.0.1:")
            ctx = ssl.create_default_context(cafile=str(cert))
            good = base64.b64encode(b"director:take-two").decode()
            bad = base64.b64encode(b"director:wrong").decode()
            async with aiohttp.ClientSession() as http:
                async with http.get(server.url, ssl=ctx) as r:
                    assert r.status == 401 and "Basic" in r.headers["WWW-Authenticate"]
                async with http.get(server.url, ssl=ctx,
                                    headers={"Authorization": f"Basic {bad}"}) as r:  # fmt: skip
                    assert r.status == 401
                async with http.get(f"{server.url}api/status", ssl=ctx,
                                    headers={"Authorization": f"Basic {good}"}) as r:  # fmt: skip
                    assert r.status == 503  # authorised; no daemon here
            # Plain HTTP on the TLS port gets no page.
            with pytest.raises(aiohttp.ClientError):
                async with aiohttp.ClientSession() as http:
                    await http.get(server.url.replace("https", "http"))

    asyncio.run(scenario())

    users.chmod(0o644)
    with pytest.raises(ConsoleError, match="readable by others"):
        ConsoleServer(config, GroundLink(config), "127.0.0.1", free_tcp_port())


def test_tls_needs_both_files_and_foxglove_needs_tls_off_loopback(tmp_path: Path) -> None:
    cert, _ = make_tls(tmp_path)
    with pytest.raises(ConfigError, match="tls_private_key"):
        parse_config(config_text(f'\n[console]\ntls_certificate = "{cert}"\n'))
    with pytest.raises(ConfigError, match="not loopback"):
        parse_config(config_text('\n[foxglove]\nlisten = "0.0.0.0:8766"\n'))
    with pytest.raises(ConfigError, match="HOST:PORT"):
        parse_config(config_text('\n[console]\nlisten = "8765"\n'))
    assert os.path.exists(cert)
