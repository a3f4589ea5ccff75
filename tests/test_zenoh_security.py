"""Zenoh security (issue 7 item 4): ``configs/zenoh-secure.json5`` over real loopback TLS.

A throwaway PKI is made with the ``openssl`` CLI: a CA, the daemon's certificate (SAN
127.0.0.1 and localhost), client certificates for ``perception``, ``lens`` and
``director``, and an ``untrusted`` client signed by a second CA. The shipped config is
copied with only its certificate folder and port changed, named by ``[zenoh] config_file``
of a cinepilot config (the shipped ``sim.toml``), and opened the way the daemon opens it:
``session_config(...)``, ``zenoh.open``, ``ZenohBus.start``. While a test runs the daemon
side publishes status, plan and a lens command every ``PUBLISH_PERIOD_S``, as the daemon
does.

Every "it gets through" check waits for the event that proves it (a publisher matching
the daemon's subscription, a first sample) for at most ``ARRIVAL_TIMEOUT_S``; every "it
does not get through" check runs after a positive control in the same setup has shown
the path works, and watches for ``QUIET_WINDOW_S``.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import re
import socket
import ssl
import subprocess
import sys
from collections.abc import AsyncIterator, Coroutine, Mapping
from contextlib import asynccontextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest
import zenoh

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.10
    import tomli as tomllib

from cinepilot.adapters.zenoh_bus import ZenohBus, session_config
from cinepilot.adapters.zenoh_session import (
    LOOPBACK_HOST,
    ReceivedSample,
    SampleBridge,
    declare_bridged_subscriber,
    free_tcp_port,
)
from cinepilot.config.loader import config_from_mapping
from cinepilot.config.shipped import shipped_config_path
from cinepilot.messages.lens import LensCommand

pytestmark = pytest.mark.timeout(30)

REPO = Path(__file__).resolve().parents[1]
SECURE_CONFIG_NAME = "zenoh-secure.json5"
SHIPPED_TLS_DIR = "/etc/cinepilot/tls/"
SHIPPED_ENDPOINT = "tls/127.0.0.1:7448"
PREFIX = "cinepilot/sim"  # the key prefix of the shipped sim.toml (vehicle "sim")

ARRIVAL_TIMEOUT_S = 3.0
QUIET_WINDOW_S = 1.0
PUBLISH_PERIOD_S = 0.05
CLIENT_OPEN_TIMEOUT_MS = 1000

CLIENT_NAMES = ("perception", "lens", "director")
UNTRUSTED = "untrusted"


# --------------------------------------------------------------------------------- PKI


@dataclass(frozen=True)
class Identity:
    """A certificate and its private key (PEM files)."""

    certificate: Path
    private_key: Path


@dataclass(frozen=True)
class Pki:
    """The throwaway PKI: ``folder`` holds the files under the names the shipped config uses."""

    folder: Path
    ca_certificate: Path
    clients: Mapping[str, Identity]


def _openssl(*args: str) -> None:
    result = subprocess.run(
        ["openssl", *args], capture_output=True, text=True, timeout=30, check=False
    )
    if result.returncode != 0:
        raise RuntimeError(f"openssl {' '.join(args)} failed: {result.stderr.strip()}")


def _make_key(path: Path) -> Path:
    _openssl(
        "genpkey", "-algorithm", "EC", "-pkeyopt", "ec_paramgen_curve:P-256", "-out", str(path)
    )
    return path


def _make_ca(folder: Path, name: str) -> Identity:
    key = _make_key(folder / f"{name}.key")
    cert = folder / f"{name}.pem"
    _openssl(
        "req", "-x509", "-new", "-key", str(key), "-sha256", "-days", "2",
        "-subj", f"/CN={name}",
        "-addext", "basicConstraints=critical,CA:TRUE",
        "-addext", "keyUsage=critical,keyCertSign,cRLSign",
        "-out", str(cert),
    )  # fmt: skip
    return Identity(cert, key)


def _make_leaf(
    folder: Path, name: str, common_name: str, ca: Identity, serial: int, extensions: list[str]
) -> Identity:
    key = _make_key(folder / f"{name}.key")
    csr = folder / f"{name}.csr"
    ext = folder / f"{name}.ext"
    cert = folder / f"{name}.pem"
    _openssl("req", "-new", "-key", str(key), "-subj", f"/CN={common_name}", "-out", str(csr))
    ext.write_text(
        "\n".join(["basicConstraints=critical,CA:FALSE", "keyUsage=critical,digitalSignature"])
        + "\n"
        + "\n".join(extensions)
        + "\n"
    )
    _openssl(
        "x509", "-req", "-in", str(csr), "-CA", str(ca.certificate), "-CAkey", str(ca.private_key),
        "-set_serial", str(serial), "-days", "2", "-sha256", "-extfile", str(ext),
        "-out", str(cert),
    )  # fmt: skip
    return Identity(cert, key)


def make_pki(folder: Path) -> Pki:
    """CA, daemon certificate and client certificates, named as the shipped config expects."""
    ca = _make_ca(folder, "ca")
    _make_leaf(
        folder, "cinepilot", "cinepilot", ca, 1,
        ["extendedKeyUsage=serverAuth", f"subjectAltName=IP:{LOOPBACK_HOST},DNS:localhost"],
    )  # fmt: skip
    clients = {
        name: _make_leaf(folder, name, name, ca, 10 + i, ["extendedKeyUsage=clientAuth"])
        for i, name in enumerate(CLIENT_NAMES)
    }
    # Same CN as a trusted node, but issued by a CA the daemon does not trust.
    rogue = _make_ca(folder, "rogue-ca")
    clients[UNTRUSTED] = _make_leaf(
        folder, UNTRUSTED, "perception", rogue, 99, ["extendedKeyUsage=clientAuth"]
    )
    return Pki(folder, ca.certificate, clients)


def _require_tls_support(pki: Pki) -> None:
    """Skip the module if this zenoh build has no TLS link; any other failure is an error."""
    config = zenoh.Config()
    config.insert_json5("mode", '"peer"')
    config.insert_json5("scouting/multicast/enabled", "false")
    config.insert_json5("scouting/gossip/enabled", "false")
    config.insert_json5("listen/endpoints", json.dumps([f"tls/{LOOPBACK_HOST}:{free_tcp_port()}"]))
    config.insert_json5(
        "transport/link/tls",
        json.dumps(
            {
                "listen_certificate": str(pki.folder / "cinepilot.pem"),
                "listen_private_key": str(pki.folder / "cinepilot.key"),
            }
        ),
    )
    try:
        session = zenoh.open(config)
    except zenoh.ZError as exc:
        if "not supported for tls" in str(exc).lower():
            pytest.skip(f"this eclipse-zenoh build has no TLS link: {exc}")
        raise
    session.close()


@pytest.fixture(scope="module")
def pki(tmp_path_factory: pytest.TempPathFactory) -> Pki:
    made = make_pki(tmp_path_factory.mktemp("tls"))
    _require_tls_support(made)
    return made


# ----------------------------------------------------------------------- daemon side


def shipped_secure_config() -> Path:
    return REPO / "configs" / SECURE_CONFIG_NAME


def write_test_variant(
    pki: Pki, port: int, folder: Path, extra_listen: tuple[str, ...] = ()
) -> Path:
    """The shipped secure config with the PKI's folder and ``port``; nothing else changed."""
    text = shipped_secure_config().read_text(encoding="utf-8")
    if SHIPPED_TLS_DIR not in text or f'"{SHIPPED_ENDPOINT}"' not in text:
        raise AssertionError(
            f"{SECURE_CONFIG_NAME} no longer uses {SHIPPED_TLS_DIR} / {SHIPPED_ENDPOINT}"
        )
    endpoints = [f"tls/{LOOPBACK_HOST}:{port}", *extra_listen]
    text = text.replace(SHIPPED_TLS_DIR, f"{pki.folder}/")
    text = text.replace(f'"{SHIPPED_ENDPOINT}"', ", ".join(json.dumps(e) for e in endpoints))
    path = folder / SECURE_CONFIG_NAME
    path.write_text(text, encoding="utf-8")
    return path


def daemon_zenoh_config(folder: Path) -> tuple[zenoh.Config, str]:
    """The shipped sim config with ``[zenoh] config_file`` naming the file in ``folder``.

    Validated as ``cinepilot run -c`` validates it (relative path, file must exist), then
    turned into a Zenoh config exactly as the daemon does. Returns it and the key prefix.
    """
    data: dict[str, Any] = tomllib.loads(shipped_config_path("sim").read_text(encoding="utf-8"))
    data["zenoh"] = {"config_file": SECURE_CONFIG_NAME}
    config = config_from_mapping(data, base_dir=folder, check_files=True)
    z = config.zenoh
    return (
        session_config(z.mode, z.listen, z.connect, z.multicast_scouting, z.config_file),
        config.key_prefix(),
    )


@dataclass(frozen=True)
class SecureDaemon:
    """The daemon side: its bus and the loopback port its TLS endpoint listens on."""

    bus: ZenohBus
    port: int

    def endpoint(self, protocol: str = "tls") -> str:
        return f"{protocol}/{LOOPBACK_HOST}:{self.port}"

    async def next_sample(self, timeout_s: float = ARRIVAL_TIMEOUT_S) -> ReceivedSample:
        return await asyncio.wait_for(self.bus.next_sample(), timeout_s)


async def _publish_outputs(bus: ZenohBus) -> None:
    """What the daemon sends every cycle: status, plan and a lens command."""
    command = LensCommand(stamp_s=1.0, focal_length_mm=35.0, focus_distance_m=5.0, f_number=2.8)
    while True:
        bus.publish_status({"engaged": False, "reason": "test"})
        bus.publish_plan({"horizon": []})
        bus.publish_lens_command(command)
        await asyncio.sleep(PUBLISH_PERIOD_S)


@asynccontextmanager
async def secure_daemon(pki: Pki, folder: Path) -> AsyncIterator[SecureDaemon]:
    port = free_tcp_port()
    write_test_variant(pki, port, folder)
    config, prefix = daemon_zenoh_config(folder)
    if prefix != PREFIX:
        raise AssertionError(f"sim.toml key prefix is {prefix!r}, the tests use {PREFIX!r}")
    session = await asyncio.to_thread(zenoh.open, config)
    bus = ZenohBus(session, prefix)
    publisher: asyncio.Task[None] | None = None
    try:
        bus.start(asyncio.get_running_loop())
        publisher = asyncio.create_task(_publish_outputs(bus))
        yield SecureDaemon(bus, port)
    finally:
        if publisher is not None:
            publisher.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await publisher
        bus.close()
        await asyncio.to_thread(session.close)


# ----------------------------------------------------------------------- client side


def client_config(endpoint: str, ca: Path, identity: Identity | None, *, mode: str) -> zenoh.Config:
    """A node connecting to the daemon: trusts ``ca``; mutual TLS with ``identity`` if given."""
    config = zenoh.Config()
    config.insert_json5("mode", json.dumps(mode))
    config.insert_json5("connect/endpoints", json.dumps([endpoint]))
    config.insert_json5("listen/endpoints", "[]")
    config.insert_json5("scouting/multicast/enabled", "false")
    config.insert_json5("scouting/gossip/enabled", "false")
    # A refused client fails within this instead of Zenoh's default 10 s.
    config.insert_json5("transport/unicast/open_timeout", str(CLIENT_OPEN_TIMEOUT_MS))
    tls: dict[str, Any] = {"root_ca_certificate": str(ca), "verify_name_on_connect": True}
    if identity is not None:
        tls |= {
            "enable_mtls": True,
            "connect_certificate": str(identity.certificate),
            "connect_private_key": str(identity.private_key),
        }
    config.insert_json5("transport/link/tls", json.dumps(tls))
    return config


@asynccontextmanager
async def node(
    daemon: SecureDaemon,
    pki: Pki,
    name: str | None,
    *,
    mode: str = "peer",
    protocol: str = "tls",
) -> AsyncIterator[zenoh.Session]:
    """A session of node ``name`` (None: no client certificate) connected to ``daemon``."""
    identity = None if name is None else pki.clients[name]
    config = client_config(daemon.endpoint(protocol), pki.ca_certificate, identity, mode=mode)
    session = await asyncio.to_thread(zenoh.open, config)
    try:
        yield session
    finally:
        await asyncio.to_thread(session.close)


async def wait_matched(publisher: zenoh.Publisher, timeout_s: float = ARRIVAL_TIMEOUT_S) -> None:
    """Return once ``publisher`` matches a subscriber (the daemon's declaration arrived)."""
    loop = asyncio.get_running_loop()
    matched = asyncio.Event()

    def on_status(status: zenoh.MatchingStatus) -> None:
        if status.matching:
            loop.call_soon_threadsafe(matched.set)

    listener = publisher.declare_matching_listener(on_status)
    try:
        if not is_matching(publisher):
            await asyncio.wait_for(matched.wait(), timeout_s)
    finally:
        listener.undeclare()


def is_matching(publisher: zenoh.Publisher) -> bool:
    """``publisher.matching_status.matching`` (the stub says a bool; 1.10.2 returns a status)."""
    status: Any = publisher.matching_status
    return bool(status.matching)


async def is_matched(publisher: zenoh.Publisher, window_s: float = QUIET_WINDOW_S) -> bool:
    try:
        await wait_matched(publisher, window_s)
    except asyncio.TimeoutError:
        return False
    return True


async def assert_quiet(bridge: SampleBridge | SecureDaemon, what: str) -> None:
    """Fail if any sample reaches ``bridge`` (or the daemon's bus) within QUIET_WINDOW_S."""
    get = bridge.bus.next_sample if isinstance(bridge, SecureDaemon) else bridge.get
    try:
        sample = await asyncio.wait_for(get(), QUIET_WINDOW_S)
    except asyncio.TimeoutError:
        return
    pytest.fail(f"{what}: {sample.key} = {sample.payload!r} got through")


def subscribe(session: zenoh.Session, key: str) -> SampleBridge:
    bridge = SampleBridge(asyncio.get_running_loop())
    declare_bridged_subscriber(session, key, bridge)
    return bridge


async def publish_target(daemon: SecureDaemon, session: zenoh.Session) -> ReceivedSample:
    """Publish a target from ``session`` once the daemon's subscription is seen; return it."""
    publisher = session.declare_publisher(f"{PREFIX}/targets/man")
    try:
        await wait_matched(publisher)
        publisher.put(b'{"track": "man"}')
        sample = await daemon.next_sample()
    finally:
        publisher.undeclare()
    assert sample == ReceivedSample(f"{PREFIX}/targets/man", b'{"track": "man"}')
    return sample


async def perception_gets_a_target_in(daemon: SecureDaemon, pki: Pki) -> None:
    """Positive control: the daemon is up and lets an authenticated node in."""
    async with node(daemon, pki, "perception") as session:
        await publish_target(daemon, session)


def run(coro: Coroutine[Any, Any, None]) -> None:
    asyncio.run(asyncio.wait_for(coro, 20.0))


# ---------------------------------------------------------------------- the config


def test_shipped_secure_config_is_tls_mtls_deny_by_default() -> None:
    config = zenoh.Config.from_file(str(shipped_secure_config()))

    def get(key: str) -> Any:
        return json.loads(config.get_json(key))

    assert get("mode") == "peer"
    assert get("listen/endpoints") == [SHIPPED_ENDPOINT]
    assert get("connect/endpoints") == []
    assert get("scouting/multicast/enabled") is False
    assert get("scouting/gossip/enabled") is False
    assert get("transport/link/protocols") == ["tls"]
    tls = get("transport/link/tls")
    assert tls["enable_mtls"] is True
    for key in ("root_ca_certificate", "listen_private_key", "listen_certificate"):
        assert tls[key].startswith(SHIPPED_TLS_DIR), key
    acl = get("access_control")
    assert acl["enabled"] is True
    assert acl["default_permission"] == "deny"
    subjects = {s["id"]: s["cert_common_names"] for s in acl["subjects"]}
    assert subjects == {"perception": ["perception"], "lens": ["lens"], "director": ["director"]}
    rules = {r["id"]: r for r in acl["rules"]}
    assert all(r["permission"] == "allow" for r in rules.values())
    granted = {
        (common_name, message, flow, key)
        for policy in acl["policies"]
        for subject in policy["subjects"]
        for common_name in subjects[subject]
        for rule in (rules[r] for r in policy["rules"])
        for message in rule["messages"]
        for flow in rule["flows"]
        for key in rule["key_exprs"]
    }
    ins = {"perception": ["targets/**"], "lens": ["lens/state"], "director": ["shot"]}
    outs = {"lens": ["lens/command"],
            "director": ["status", "plan", "shot/verdict", "targets/**"]}  # fmt: skip
    expected: set[tuple[str, str, str, str]] = set()
    for who, suffixes in ins.items():
        for s in suffixes:
            expected |= {
                (who, "put", "ingress", f"cinepilot/*/{s}"),
                (who, "declare_subscriber", "egress", f"cinepilot/*/{s}"),
            }
    for who, suffixes in outs.items():
        for s in suffixes:
            expected |= {
                (who, "declare_subscriber", "ingress", f"cinepilot/*/{s}"),
                (who, "put", "egress", f"cinepilot/*/{s}"),
            }
    assert granted == expected


def test_a_tcp_listen_endpoint_makes_the_secure_config_refuse_to_open(
    pki: Pki, tmp_path: Path
) -> None:
    clear = f"tcp/{LOOPBACK_HOST}:{free_tcp_port()}"
    write_test_variant(pki, free_tcp_port(), tmp_path, extra_listen=(clear,))
    config, _ = daemon_zenoh_config(tmp_path)
    with pytest.raises(zenoh.ZError, match="Unsupported protocol: tcp"):
        zenoh.open(config).close()


# -------------------------------------------------------------- (a) allowed traffic


@pytest.mark.parametrize("mode", ["peer", "client"])
def test_perception_with_its_certificate_publishes_targets(
    pki: Pki, tmp_path: Path, mode: str
) -> None:
    async def body() -> None:
        async with (
            secure_daemon(pki, tmp_path) as daemon,
            node(daemon, pki, "perception", mode=mode) as s,
        ):
            sample = await publish_target(daemon, s)
            assert daemon.bus.classify(sample.key) == ("targets", "man")

    run(body())


def test_lens_controller_sends_state_and_receives_commands(pki: Pki, tmp_path: Path) -> None:
    async def body() -> None:
        async with secure_daemon(pki, tmp_path) as daemon, node(daemon, pki, "lens") as s:
            commands = subscribe(s, f"{PREFIX}/lens/command")
            publisher = s.declare_publisher(f"{PREFIX}/lens/state")
            await wait_matched(publisher)
            publisher.put(b"{}")
            assert (await daemon.next_sample()).key == f"{PREFIX}/lens/state"
            command = await asyncio.wait_for(commands.get(), ARRIVAL_TIMEOUT_S)
            assert json.loads(command.payload)["schema"] == "cinepilot/lens_command/1"

    run(body())


# ------------------------------------------------------- (b) unauthenticated clients

#: who -> (the client certificate it presents, the TLS alert the daemon answers with)
UNAUTHENTICATED: dict[str, tuple[str | None, str]] = {
    "no certificate": (None, "certificate required"),
    "certificate from another CA": (UNTRUSTED, "unknown ca"),
}


@pytest.mark.parametrize("who", list(UNAUTHENTICATED))
def test_unauthenticated_client_cannot_connect(pki: Pki, tmp_path: Path, who: str) -> None:
    async def body() -> None:
        async with secure_daemon(pki, tmp_path) as daemon:
            with pytest.raises(zenoh.ZError, match="Unable to connect"):
                async with node(daemon, pki, UNAUTHENTICATED[who][0], mode="client"):
                    pass
            # Positive control: the same daemon lets perception in at once.
            async with node(daemon, pki, "perception", mode="client"):
                pass

    run(body())


@pytest.mark.parametrize("who", list(UNAUTHENTICATED))
def test_unauthenticated_peer_gets_no_target_through(pki: Pki, tmp_path: Path, who: str) -> None:
    async def body() -> None:
        async with secure_daemon(pki, tmp_path) as daemon:
            await perception_gets_a_target_in(daemon, pki)
            async with node(daemon, pki, UNAUTHENTICATED[who][0]) as s:
                # A peer's open returns while it keeps retrying in the background.
                publisher = s.declare_publisher(f"{PREFIX}/targets/man")
                publisher.put(b"spoofed")
                await assert_quiet(daemon, f"{who}: a target")
                assert s.info.peers_zid() == []
                assert not is_matching(publisher)

    run(body())


@pytest.mark.parametrize("who", list(UNAUTHENTICATED))
def test_daemon_refuses_the_tls_handshake_without_a_trusted_client_certificate(
    pki: Pki, tmp_path: Path, who: str
) -> None:
    """Seen with the standard library's TLS: the refusal is the daemon's, in the handshake."""

    async def body() -> None:
        async with secure_daemon(pki, tmp_path) as daemon:
            name, alert = UNAUTHENTICATED[who]
            await asyncio.to_thread(_expect_handshake_refused, daemon.port, pki, name, alert)

    run(body())


def _expect_handshake_refused(port: int, pki: Pki, name: str | None, alert: str) -> None:
    context = ssl.create_default_context(cafile=str(pki.ca_certificate))
    if name is not None:
        identity = pki.clients[name]
        context.load_cert_chain(str(identity.certificate), str(identity.private_key))
    # TLS 1.3 finishes the client's side of the handshake before the server has checked the
    # client certificate: the server's verdict is the alert that the first read raises.
    with (
        socket.create_connection((LOOPBACK_HOST, port), timeout=ARRIVAL_TIMEOUT_S) as raw,
        pytest.raises(ssl.SSLError, match=re.escape(alert)),
        context.wrap_socket(raw, server_hostname=LOOPBACK_HOST) as tls,
    ):
        tls.recv(1)


# ------------------------------------------------ (c) reading status is the director's


def test_perception_cannot_read_status_but_director_can(pki: Pki, tmp_path: Path) -> None:
    async def body() -> None:
        async with (
            secure_daemon(pki, tmp_path) as daemon,
            node(daemon, pki, "perception") as perception,
        ):
            snooped = subscribe(perception, f"{PREFIX}/status")
            snooped_plan = subscribe(perception, f"{PREFIX}/plan")
            # Perception is connected and allowed its own traffic meanwhile.
            await publish_target(daemon, perception)
            async with node(daemon, pki, "director") as director:
                status = subscribe(director, f"{PREFIX}/status")
                plan = subscribe(director, f"{PREFIX}/plan")
                first = await asyncio.wait_for(status.get(), ARRIVAL_TIMEOUT_S)
                assert json.loads(first.payload)["schema"] == "cinepilot/status/1"
                await asyncio.wait_for(plan.get(), ARRIVAL_TIMEOUT_S)
                await assert_quiet(snooped, "perception reading status")
                await assert_quiet(snooped_plan, "perception reading the plan")

    run(body())


def test_director_may_change_the_shot_and_perception_may_not(pki: Pki, tmp_path: Path) -> None:
    async def body() -> None:
        async with secure_daemon(pki, tmp_path) as daemon:
            async with node(daemon, pki, "director") as director:
                publisher = director.declare_publisher(f"{PREFIX}/shot")
                await wait_matched(publisher)
                publisher.put(b'{"schema": "cinepilot/shot/1", "shots": {}}')
                assert (await daemon.next_sample()).key == f"{PREFIX}/shot"
            # A peer never even learns that the daemon subscribes to shots ...
            async with node(daemon, pki, "perception") as perception:
                assert not await is_matched(perception.declare_publisher(f"{PREFIX}/shot"))
            # ... and a client, which sends every put to the daemon, is stopped on arrival.
            async with node(daemon, pki, "perception", mode="client") as perception:
                perception.put(f"{PREFIX}/shot", b'{"schema": "cinepilot/shot/1", "shots": {}}')
                perception.put(f"{PREFIX}/lens/state", b"{}")
                await assert_quiet(daemon, "perception writing shot or lens state")

    run(body())


# ---------------------------------------------------------- (d) clear text on the port


def test_plain_tcp_to_the_tls_port_gets_nothing_through(pki: Pki, tmp_path: Path) -> None:
    async def body() -> None:
        async with secure_daemon(pki, tmp_path) as daemon:
            await perception_gets_a_target_in(daemon, pki)
            with pytest.raises(zenoh.ZError, match="Unable to connect"):
                async with node(daemon, pki, "perception", mode="client", protocol="tcp"):
                    pass
            async with node(daemon, pki, "perception", protocol="tcp") as s:
                s.put(f"{PREFIX}/targets/man", b"clear text")
                await assert_quiet(daemon, "a target over tcp/")
                assert s.info.peers_zid() == []
            reply = await asyncio.to_thread(_raw_tcp_exchange, daemon.port)
            # A TLS record of type alert (21), level fatal (2), then the connection closes.
            assert reply[:1] == b"\x15" and reply[5:6] == b"\x02", reply

    run(body())


def _raw_tcp_exchange(port: int) -> bytes:
    """Send a Zenoh-looking clear-text frame and read everything until the peer closes."""
    with socket.create_connection((LOOPBACK_HOST, port), timeout=ARRIVAL_TIMEOUT_S) as raw:
        raw.sendall(b"\x10\x00" + b"\x01" * 30)
        chunks = []
        while chunk := raw.recv(4096):
            chunks.append(chunk)
        return b"".join(chunks)
