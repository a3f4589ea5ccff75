"""The mock's UDP link: outgoing datagrams with loss and latency faults, and signing."""

from __future__ import annotations

import random
import socket
import time
from collections.abc import Callable, Iterable

from pymavlink.dialects.v20 import ardupilotmega as mav

from sitl.vehicle.config import SitlError


class Link:
    """Outgoing datagrams with the loss and latency faults applied.

    It sends to the ground side's port and to every address heard from, like a real
    autopilot's UDP link; a send nobody listens to is dropped, as on a real link.
    """

    def __init__(self, sock: socket.socket, first_peer: tuple[str, int]) -> None:
        self.sock = sock
        self.peers: list[tuple[str, int]] = [first_peer]
        self.loss_rate = 0.0
        self.latency_s = 0.0
        self.rng = random.Random(0)
        self.queue: list[tuple[float, bytes]] = []
        self.now_s: Callable[[], float] = lambda: 0.0

    def lost(self) -> bool:
        """Whether the loss fault takes this packet (either direction)."""
        return self.loss_rate > 0.0 and self.rng.random() < self.loss_rate

    def write(self, buf: bytes) -> None:
        # pymavlink's encoder calls this with one packed message.
        if self.lost():
            return
        if self.latency_s > 0.0:
            self.queue.append((self.now_s() + self.latency_s, bytes(buf)))
            return
        self._send(bytes(buf))

    def flush_due(self, now_s: float) -> None:
        if not self.queue:
            return
        due = [b for t, b in self.queue if t <= now_s]
        self.queue = [(t, b) for t, b in self.queue if t > now_s]
        for buf in due:
            self._send(buf)

    def _send(self, buf: bytes) -> None:
        for peer in self.peers:
            try:
                self.sock.sendto(buf, peer)
            except OSError:
                # Nobody listening yet (ICMP port unreachable): a real link drops it too.
                continue


def setup_signing(
    encoders: Iterable[mav.MAVLink], parser: mav.MAVLink, key: bytes, allow_unsigned: bool
) -> None:
    """Sign everything the encoders send; the parser drops what is not signed with key."""
    if len(key) != 32:
        raise SitlError(f"signing key must be 32 bytes, got {len(key)}")
    # MAVLink 2 signing timestamps: 10 us units since 2015-01-01 (as mavutil does).
    stamp = int((time.time() - 1420070400) * 100000)
    for encoder in encoders:
        encoder.signing.secret_key = key
        encoder.signing.sign_outgoing = True
        encoder.signing.timestamp = stamp
    parser.signing.secret_key = key
    parser.signing.allow_unsigned_callback = lambda _mav, _msg_id: allow_unsigned
