"""Which firmware SITL instance is free: ArduPilot's ports are TCP, PX4's UDP."""

from __future__ import annotations

import socket

from sitl import firmware as fw


def _taken(kind: str, instance: int, sock_type: socket.SocketKind) -> socket.socket:
    sock = socket.socket(socket.AF_INET, sock_type)
    sock.bind(("127.0.0.1", fw.ports(kind, instance)[0]))
    return sock


def test_an_instance_with_a_port_taken_is_skipped() -> None:
    for kind, sock_type in (("ardupilot", socket.SOCK_STREAM), ("px4", socket.SOCK_DGRAM)):
        first = fw.free_instance(kind, first=20)
        with _taken(kind, first, sock_type):
            assert fw.free_instance(kind, first=first) > first


def test_only_the_firmwares_own_protocol_counts() -> None:
    # A UDP socket on ArduPilot's TCP port does not stop its instance, nor TCP on PX4's.
    for kind, other in (("ardupilot", socket.SOCK_DGRAM), ("px4", socket.SOCK_STREAM)):
        first = fw.free_instance(kind, first=20)
        with _taken(kind, first, other):
            assert fw.free_instance(kind, first=first) == first
