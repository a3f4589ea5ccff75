"""sd_notify client against fake NOTIFY_SOCKETs (a path and an abstract socket)."""

from __future__ import annotations

import os
import socket
import time
import uuid
from collections.abc import Iterator
from pathlib import Path

import pytest

from cinepilot.daemon.sdnotify import NotifyConfigError, SdNotifier, parse_watchdog_usec


@pytest.fixture
def path_socket(tmp_path: Path) -> Iterator[tuple[socket.socket, str]]:
    server = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    address = str(tmp_path / "notify.sock")
    server.bind(address)
    server.settimeout(2.0)
    yield server, address
    server.close()


@pytest.fixture
def abstract_socket() -> Iterator[tuple[socket.socket, str]]:
    server = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    name = f"cinepilot-test-{os.getpid()}-{uuid.uuid4().hex}"
    server.bind("\0" + name)
    server.settimeout(2.0)
    yield server, "@" + name
    server.close()


def _recv(server: socket.socket) -> str:
    return server.recv(4096).decode()


@pytest.mark.parametrize("kind", ["path_socket", "abstract_socket"])
def test_messages_arrive(kind: str, request: pytest.FixtureRequest) -> None:
    server, address = request.getfixturevalue(kind)
    with SdNotifier(env={"NOTIFY_SOCKET": address}) as notifier:
        assert notifier.enabled
        assert notifier.ready("solver built")
        assert _recv(server) == "READY=1\nSTATUS=solver built"
        assert notifier.status("engaged\nREADY=1  (seq 2)")  # a newline cannot inject a state
        assert _recv(server) == "STATUS=engaged READY=1 (seq 2)"
        assert notifier.watchdog()
        assert _recv(server) == "WATCHDOG=1"
        assert notifier.stopping("SIGTERM")
        assert _recv(server) == "STOPPING=1\nSTATUS=SIGTERM"
        assert notifier.stats.sent == 4 and notifier.stats.errors == 0


def test_unset_is_a_no_op() -> None:
    notifier = SdNotifier(env={})
    assert not notifier.enabled
    assert not notifier.ready() and not notifier.watchdog() and not notifier.stopping()
    assert notifier.watchdog_interval_s() is None and notifier.watchdog_timeout_s() is None
    assert notifier.stats.sent == 0 and notifier.stats.errors == 0
    notifier.close()


def test_watchdog_usec() -> None:
    env = {"WATCHDOG_USEC": "3000000", "WATCHDOG_PID": "4242"}
    notifier = SdNotifier(env=env, pid=4242)
    assert notifier.watchdog_timeout_s() == pytest.approx(3.0)
    assert notifier.watchdog_interval_s() == pytest.approx(1.5)
    # Meant for another process (we are a child that inherited the environment).
    assert SdNotifier(env=env, pid=1).watchdog_interval_s() is None
    assert parse_watchdog_usec({"WATCHDOG_USEC": "250000"}, pid=1) == pytest.approx(0.25)
    for bad in ("abc", "0", "-5"):
        with pytest.raises(NotifyConfigError):
            parse_watchdog_usec({"WATCHDOG_USEC": bad}, pid=1)
    broken = SdNotifier(env={"WATCHDOG_USEC": "abc"})
    assert broken.watchdog_interval_s() is None and broken.stats.errors == 1


def test_errors_are_counted_not_raised(tmp_path: Path) -> None:
    gone = SdNotifier(env={"NOTIFY_SOCKET": str(tmp_path / "missing.sock")})
    assert gone.enabled
    assert not gone.watchdog()
    assert gone.stats.errors == 1 and gone.stats.last_error is not None
    unsupported = SdNotifier(env={"NOTIFY_SOCKET": "vsock:2:1234"})
    assert not unsupported.enabled and unsupported.stats.errors == 1
    with pytest.raises(NotifyConfigError):
        gone.notify("no equals sign")


def test_never_blocks_when_nobody_reads(path_socket: tuple[socket.socket, str]) -> None:
    _server, address = path_socket
    notifier = SdNotifier(env={"NOTIFY_SOCKET": address})
    start = time.monotonic()
    for _ in range(2000):  # the receive queue holds a few datagrams, then EAGAIN
        notifier.watchdog()
    assert time.monotonic() - start < 1.0
    assert notifier.stats.sent >= 1
    assert notifier.stats.errors >= 1
    notifier.close()
