"""Loopback-only Zenoh sessions and a bridge from Zenoh callbacks into asyncio.

cinepilot talks Zenoh to processes on the same companion computer. Zenoh's defaults are
made for a LAN: a peer listens on every interface and finds others by UDP multicast and
gossip. Every session opened here is built by :func:`loopback_config`, which turns all of
that off and names explicit ``tcp/127.0.0.1:<port>`` endpoints; :func:`open_session`
refuses any config that would reach beyond loopback, so a hand-written config cannot slip
through either.

Zenoh runs subscriber callbacks on its own threads. :class:`SampleBridge` hands each
sample to the asyncio loop with ``loop.call_soon_threadsafe`` into a bounded queue that
drops the oldest item (and counts it) when the consumer falls behind: fresh data matters
more than complete data for a controller.
"""

from __future__ import annotations

import asyncio
import json
import socket
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Generic, TypeVar

import zenoh

LOOPBACK_HOST = "127.0.0.1"
Mode = str  # "peer" or "client"
_MODES = ("peer", "client")

T = TypeVar("T")


class ZenohConfigError(ValueError):
    """A Zenoh config was asked for, or given, that is not loopback-only."""


class ZenohSessionError(RuntimeError):
    """Zenoh could not open a session."""


def free_tcp_port() -> int:
    """A TCP port on 127.0.0.1 that was free a moment ago (bound to port 0 and released).

    Another process may take it before it is used; tests accept that small race.
    """
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.bind((LOOPBACK_HOST, 0))
        port: int = sock.getsockname()[1]
        return port


def loopback_endpoint(port: int) -> str:
    """The Zenoh locator ``tcp/127.0.0.1:<port>``."""
    return f"tcp/{LOOPBACK_HOST}:{_check_port(port)}"


def loopback_config(
    listen_port: int | None,
    connect_ports: Sequence[int] = (),
    *,
    mode: Mode = "peer",
) -> zenoh.Config:
    """A Zenoh config that only ever touches 127.0.0.1.

    ``mode`` is ``"peer"`` or ``"client"``. Multicast scouting and gossip are off; the
    session listens on ``tcp/127.0.0.1:<listen_port>`` (a peer with ``listen_port=None``
    listens nowhere: an explicit empty list, because the peer default is every interface)
    and connects to ``tcp/127.0.0.1:<p>`` for each of ``connect_ports``.

    Raises :class:`ZenohConfigError` for an unknown mode, a port outside 1-65535, a client
    asked to listen or given nothing to connect to, or a session told to connect to itself.
    """
    if mode not in _MODES:
        raise ZenohConfigError(f"mode {mode!r} is not one of {_MODES}")
    if isinstance(connect_ports, (str, bytes)):
        raise ZenohConfigError("connect_ports must be a sequence of port numbers")
    connect = [loopback_endpoint(p) for p in connect_ports]
    listen = [] if listen_port is None else [loopback_endpoint(listen_port)]
    if mode == "client":
        if listen:
            raise ZenohConfigError("a client does not listen: pass listen_port=None")
        if not connect:
            raise ZenohConfigError("a client needs at least one port to connect to")
    if listen_port is not None and listen_port in connect_ports:
        raise ZenohConfigError(f"port {listen_port} is both listened on and connected to")
    config = zenoh.Config()
    config.insert_json5("mode", json.dumps(mode))
    config.insert_json5("scouting/multicast/enabled", "false")
    config.insert_json5("scouting/gossip/enabled", "false")
    # Set for a client too: the default is a per-mode map naming every interface.
    config.insert_json5("listen/endpoints", json.dumps(listen))
    config.insert_json5("connect/endpoints", json.dumps(connect))
    return config


def check_loopback_config(config: zenoh.Config) -> None:
    """Raise :class:`ZenohConfigError` unless ``config`` is loopback-only.

    Loopback-only: mode peer or client, multicast scouting and gossip explicitly off,
    and every listen and connect endpoint a ``tcp/127.0.0.1:<port>`` locator.
    """
    mode = _json(config, "mode")
    if mode not in _MODES:
        raise ZenohConfigError(f"mode {mode!r} is not one of {_MODES}")
    for key in ("scouting/multicast/enabled", "scouting/gossip/enabled"):
        if _json(config, key) is not False:
            raise ZenohConfigError(f"{key} must be false")
    for key in ("listen/endpoints", "connect/endpoints"):
        endpoints = _json(config, key)
        if key == "listen/endpoints" and not isinstance(endpoints, list):
            # Unset means Zenoh's default: every interface, per mode.
            raise ZenohConfigError("listen/endpoints must be set to an explicit list")
        for endpoint in _endpoint_list(endpoints, key):
            _check_endpoint(endpoint, key)


def open_session(config: zenoh.Config) -> zenoh.Session:
    """Open a Zenoh session from a loopback-only config (see :func:`check_loopback_config`).

    Raises :class:`ZenohConfigError` for any other config, :class:`ZenohSessionError` when
    Zenoh fails to open.
    """
    check_loopback_config(config)
    try:
        return zenoh.open(config)
    except zenoh.ZError as exc:
        raise ZenohSessionError(f"cannot open the Zenoh session: {exc}") from exc


# ------------------------------------------------------------------ callbacks -> asyncio


@dataclass(frozen=True)
class ReceivedSample:
    """A Zenoh sample copied out of Zenoh's buffers: the key it arrived on and its bytes."""

    key: str
    payload: bytes


class QueueBridge(Generic[T]):
    """Hands items from foreign threads to an asyncio loop through a bounded queue.

    ``push`` may be called from any thread; the item is enqueued on the loop's thread.
    When the queue is full the oldest item is dropped and ``dropped`` counts it. Items
    pushed after the loop has closed are dropped and counted too.
    """

    def __init__(self, loop: asyncio.AbstractEventLoop, maxsize: int = 64) -> None:
        if maxsize < 1:
            raise ValueError(f"maxsize must be >= 1, got {maxsize}")
        self._loop = loop
        self.queue: asyncio.Queue[T] = asyncio.Queue(maxsize)
        self.dropped = 0

    def push(self, item: T) -> None:
        """Thread-safe: schedule ``item`` into the queue."""
        try:
            self._loop.call_soon_threadsafe(self._put, item)
        except RuntimeError:
            # The loop is closed (shutdown raced a late callback): nobody can consume it.
            self.dropped += 1

    def _put(self, item: T) -> None:
        if self.queue.full():
            self.queue.get_nowait()
            self.dropped += 1
        self.queue.put_nowait(item)

    async def get(self) -> T:
        """The next item (oldest first)."""
        return await self.queue.get()


class SampleBridge(QueueBridge[ReceivedSample]):
    """A :class:`QueueBridge` whose ``on_sample`` is a Zenoh subscriber callback."""

    def on_sample(self, sample: zenoh.Sample) -> None:
        """Zenoh callback (runs on a Zenoh thread): copy the sample out and hand it over."""
        if sample.kind != zenoh.SampleKind.PUT:
            return
        self.push(ReceivedSample(str(sample.key_expr), sample.payload.to_bytes()))


def declare_bridged_subscriber(
    session: zenoh.Session, key: str, bridge: SampleBridge
) -> zenoh.Subscriber[None]:
    """Subscribe ``key`` with ``bridge.on_sample``; undeclare the result when done."""
    return session.declare_subscriber(key, bridge.on_sample)


# ---------------------------------------------------------------------------- helpers


def _check_port(port: Any) -> int:
    if isinstance(port, bool) or not isinstance(port, int) or not 1 <= port <= 65535:
        raise ZenohConfigError(f"port {port!r} must be an integer in 1-65535")
    return port


def _json(config: zenoh.Config, key: str) -> Any:
    try:
        return json.loads(config.get_json(key))
    except (zenoh.ZError, ValueError, TypeError):
        # An absent key reads as an error or as nothing, depending on the key.
        return None


def _endpoint_list(value: Any, key: str) -> list[str]:
    if value is None:
        return []
    if not isinstance(value, list):
        # Zenoh also allows a per-mode map ({"peer": [...], "router": [...]}): flatten it.
        if isinstance(value, dict):
            out: list[str] = []
            for item in value.values():
                out.extend(_endpoint_list(item, key))
            return out
        raise ZenohConfigError(f"{key} must be a list of endpoints, got {value!r}")
    if not all(isinstance(v, str) for v in value):
        raise ZenohConfigError(f"{key} must be a list of strings, got {value!r}")
    return list(value)


def _check_endpoint(endpoint: str, key: str) -> None:
    prefix = f"tcp/{LOOPBACK_HOST}:"
    if not endpoint.startswith(prefix):
        raise ZenohConfigError(f"{key}: {endpoint!r} is not a tcp/{LOOPBACK_HOST} endpoint")
    port_text = endpoint[len(prefix) :]
    if not port_text.isdigit():
        raise ZenohConfigError(f"{key}: {endpoint!r} has no plain port number")
    _check_port(int(port_text))
