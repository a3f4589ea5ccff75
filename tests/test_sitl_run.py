"""The simulator's actors do not outlive ``cinepilot sim``: their stdin pipe is its life."""

from __future__ import annotations

import socket
import subprocess
import sys
import time

import pytest

from cinepilot.adapters.zenoh_session import free_tcp_port


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@pytest.mark.parametrize("what", ["vehicle", "world"])
def test_actor_stops_when_the_simulator_is_gone(what: str) -> None:
    epoch = repr(time.time())
    if what == "vehicle":
        args = ["vehicle", "--gcs-port", str(_free_udp_port()), "--epoch-s", epoch]
    else:
        args = ["world", "--zenoh-port", str(free_tcp_port()), "--epoch-s", epoch]
    proc = subprocess.Popen(
        [sys.executable, "-m", "sitl.run", *args, "--wait-for-action"],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
    )
    try:
        assert proc.stdout is not None and proc.stdin is not None
        # Up and running (its first line), then the simulator's end of the pipe closes.
        assert proc.stdout.readline().startswith(f"sitl {what}:".encode())
        proc.stdin.write(b"action 1.0\n")
        proc.stdin.close()
        assert proc.wait(timeout=30) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
