"""The ``[console]`` and ``[foxglove]`` tables: the director's side of a config file.

``[console]`` is read by ``cinepilot console`` (the ground computer's web page) and by
``cinepilot shot push`` / ``cinepilot status``; ``[foxglove]`` by the daemon, which then
serves a live Foxglove WebSocket. Both are optional: without them the console listens on
127.0.0.1:8765 only and the daemon serves no Foxglove socket.

A listener on anything but loopback needs TLS, and the console also needs credentials:
the page shows where the drone is and takes shot scripts, so on a network it must be
private and authenticated.
"""

from __future__ import annotations

import ipaddress
import re
from pathlib import Path

from pydantic import Field, StrictBool, StrictStr, ValidationInfo, field_validator, model_validator

from cinepilot.config.types import PositiveReal, Section, resolve_file

_LISTEN = re.compile(r"^(\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9.-]+):(\d{1,5})$")


class ListenAddressError(ValueError):
    """A HOST:PORT that cannot be parsed, or that may not be listened on."""


def parse_listen(text: str) -> tuple[str, int]:
    """``"127.0.0.1:8765"`` -> ``("127.0.0.1", 8765)``; ``[::1]:8765`` for IPv6."""
    m = _LISTEN.match(text.strip())
    if m is None or not 1 <= int(m.group(2)) <= 65535:
        raise ListenAddressError(
            f"{text!r} is not HOST:PORT with a port in 1..65535; write e.g. 127.0.0.1:8765"
        )
    return m.group(1).strip("[]"), int(m.group(2))


def is_loopback(host: str) -> bool:
    """True for 127.0.0.0/8, ::1 and ``localhost``; every other name counts as a network."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def _check_listen(v: str) -> str:
    try:
        parse_listen(v)
    except ListenAddressError as exc:
        raise ValueError(str(exc)) from None
    return v


def _resolve_named_file(v: Path | None, info: ValidationInfo) -> Path | None:
    """A file field resolved against the config's folder; an error names it by its key."""
    return resolve_file(v, info, str(info.field_name).replace("_", " "))


def _check_tls_pair(certificate: Path | None, private_key: Path | None) -> None:
    """A certificate without its key (or the reverse) cannot serve TLS: both or neither."""
    if (certificate is None) != (private_key is None):
        raise ValueError("give both tls_certificate and tls_private_key, or neither")


class ConsoleConfig(Section):
    """``cinepilot console``: where it serves and how a network listener is secured."""

    listen: StrictStr = "127.0.0.1:8765"
    """HOST:PORT the page is served on when --listen is not given."""
    tls_certificate: Path | None = None
    """PEM certificate of the page (HTTPS), relative to this file; needed off loopback."""
    tls_private_key: Path | None = None
    """PEM private key of that certificate, relative to this file."""
    credentials_file: Path | None = None
    """A file with one ``user:password`` line (HTTP basic auth), readable by its owner
    only; needed off loopback."""
    zenoh_config_file: Path | None = None
    """The console's own Zenoh session config (JSON5: a client with its TLS certificate,
    e.g. CN director); default: a client of the endpoints in [zenoh]."""

    @field_validator("listen")
    @classmethod
    def _listen(cls, v: str) -> str:
        return _check_listen(v)

    @field_validator("tls_certificate", "tls_private_key", "credentials_file", "zenoh_config_file")
    @classmethod
    def _files(cls, v: Path | None, info: ValidationInfo) -> Path | None:
        return _resolve_named_file(v, info)

    @model_validator(mode="after")
    def _tls_pair(self) -> ConsoleConfig:
        _check_tls_pair(self.tls_certificate, self.tls_private_key)
        return self

    @property
    def secured(self) -> bool:
        """TLS and credentials are both configured: a network address may be served."""
        return self.tls_certificate is not None and self.credentials_file is not None


class FoxgloveConfig(Section):
    """The daemon's live Foxglove WebSocket (3D scene, predicted frame, plan)."""

    listen: StrictStr | None = None
    """HOST:PORT of the Foxglove WebSocket server; omitted: no server (the flight log still
    carries the Foxglove channels)."""
    scene_hz: PositiveReal = Field(default=5.0, le=50.0)
    """Rate of the 3D scene (vehicle, camera frustum, targets, planned path), Hz."""
    image_hz: PositiveReal = Field(default=1.0, le=10.0)
    """Rate of the predicted camera frame image, Hz (a rendered PNG: keep it low)."""
    log_scene: StrictBool = True
    """Also write the Foxglove channels into the flight log."""
    tls_certificate: Path | None = None
    """PEM certificate for wss://, relative to this file; needed off loopback."""
    tls_private_key: Path | None = None
    """PEM private key of that certificate."""

    @field_validator("listen")
    @classmethod
    def _listen(cls, v: str | None) -> str | None:
        return None if v is None else _check_listen(v)

    @field_validator("tls_certificate", "tls_private_key")
    @classmethod
    def _files(cls, v: Path | None, info: ValidationInfo) -> Path | None:
        return _resolve_named_file(v, info)

    @model_validator(mode="after")
    def _network_needs_tls(self) -> FoxgloveConfig:
        _check_tls_pair(self.tls_certificate, self.tls_private_key)
        if self.listen is not None and self.tls_certificate is None:
            host, _ = parse_listen(self.listen)
            if not is_loopback(host):
                raise ValueError(
                    f"listen {self.listen!r} is not loopback: give tls_certificate and "
                    "tls_private_key, or listen on 127.0.0.1"
                )
        return self


__all__ = [
    "ConsoleConfig",
    "FoxgloveConfig",
    "ListenAddressError",
    "is_loopback",
    "parse_listen",
]
