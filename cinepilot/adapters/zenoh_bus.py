"""The Zenoh bus of SPEC section 3: targets, lens state and shots in; lens commands,
status and plans out. JSON payloads, one versioned schema per key:

- in  ``<prefix>/targets/<id>``: ``cinepilot/target/1`` (:mod:`cinepilot.estimation.tracks`)
- in  ``<prefix>/lens/state``: ``cinepilot/lens_state/1`` (:mod:`cinepilot.messages.lens`)
- in  ``<prefix>/shot``: ``cinepilot/shot/1``: ``{"schema", "shots": {...}}`` where
  ``shots`` is the TOML ``[shots]`` table as JSON (validated like the config file)
- out ``<prefix>/lens/command``: ``cinepilot/lens_command/1``
- out ``<prefix>/status``: ``cinepilot/status/1`` (see :mod:`cinepilot.daemon.service`)
- out ``<prefix>/plan``: ``cinepilot/plan/1``
- out ``<prefix>/shot/verdict``: ``cinepilot/shot_verdict/1``, the daemon's answer to every
  shot message (see :func:`shot_verdict_body`)

Zenoh callbacks run on Zenoh's threads: they only copy the bytes into a bounded asyncio
queue (oldest dropped and counted), and all parsing happens on the event loop.
"""

from __future__ import annotations

import asyncio
import hashlib
import json
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import zenoh

from cinepilot.adapters.zenoh_session import (
    ReceivedSample,
    SampleBridge,
    ZenohSessionError,
    declare_bridged_subscriber,
)
from cinepilot.messages import strict_json
from cinepilot.messages.lens import LensCommand, encode

SHOT_SCHEMA = "cinepilot/shot/1"
STATUS_SCHEMA = "cinepilot/status/1"
PLAN_SCHEMA = "cinepilot/plan/1"
SHOT_VERDICT_SCHEMA = "cinepilot/shot_verdict/1"


class BusError(RuntimeError):
    """The bus could not be opened or used."""


def session_config(
    mode: str,
    listen: tuple[str, ...],
    connect: tuple[str, ...],
    multicast_scouting: bool,
    config_file: Path | None = None,
) -> zenoh.Config:
    """A Zenoh config from the daemon's ``[zenoh]`` section.

    With a config file (TLS, access control, ...) the file is used as it is. Otherwise
    the endpoints are explicit: listen endpoints are always set, because Zenoh's default
    listens on every interface; gossip is off and multicast scouting only if asked.
    """
    if config_file is not None:
        return zenoh.Config.from_file(str(config_file))
    config = zenoh.Config()
    config.insert_json5("mode", json.dumps(mode))
    config.insert_json5("listen/endpoints", json.dumps(list(listen)))
    config.insert_json5("connect/endpoints", json.dumps(list(connect)))
    config.insert_json5("scouting/multicast/enabled", json.dumps(bool(multicast_scouting)))
    config.insert_json5("scouting/gossip/enabled", "false")
    return config


def _finite_json(value: Any) -> Any:
    """Replace non-finite floats by None: NaN is not JSON."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, Mapping):
        return {str(k): _finite_json(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_finite_json(v) for v in value]
    return value


class ZenohBus:
    """Subscriptions and publishers under one key prefix."""

    def __init__(self, session: zenoh.Session, prefix: str, queue_size: int = 512) -> None:
        if not prefix or prefix.startswith("/") or prefix.endswith("/"):
            raise BusError(f"key prefix {prefix!r} must be non-empty without edge '/'")
        self.session = session
        self.prefix = prefix
        self._queue_size = queue_size
        self._bridge: SampleBridge | None = None
        self._subscribers: list[Any] = []
        self._publishers: dict[str, Any] = {}
        self.published = {"lens_command": 0, "status": 0, "plan": 0, "shot_verdict": 0}

    def key(self, suffix: str) -> str:
        return f"{self.prefix}/{suffix}"

    def start(self, loop: asyncio.AbstractEventLoop) -> None:
        self._bridge = SampleBridge(loop, self._queue_size)
        for suffix in ("targets/*", "lens/state", "shot"):
            self._subscribers.append(
                declare_bridged_subscriber(self.session, self.key(suffix), self._bridge)
            )
        for name, suffix in (
            ("lens_command", "lens/command"),
            ("status", "status"),
            ("plan", "plan"),
            ("shot_verdict", "shot/verdict"),
        ):
            self._publishers[name] = self.session.declare_publisher(self.key(suffix))

    @property
    def dropped(self) -> int:
        return 0 if self._bridge is None else self._bridge.dropped

    async def next_sample(self) -> ReceivedSample:
        if self._bridge is None:
            raise BusError("bus not started")
        return await self._bridge.get()

    def classify(self, key: str) -> tuple[str, str | None]:
        """("targets", id) / ("lens_state", None) / ("shot", None) / ("unknown", None)."""
        rest = key[len(self.prefix) + 1 :] if key.startswith(self.prefix + "/") else ""
        if rest.startswith("targets/") and rest.count("/") == 1:
            return "targets", rest.split("/", 1)[1]
        if rest == "lens/state":
            return "lens_state", None
        if rest == "shot":
            return "shot", None
        return "unknown", None

    def publish_lens_command(self, command: LensCommand) -> None:
        self._put("lens_command", encode(command))

    def publish_status(self, status: Mapping[str, Any]) -> None:
        body = {"schema": STATUS_SCHEMA, **status}
        self._put("status", json.dumps(_finite_json(body)).encode())

    def publish_plan(self, plan: Mapping[str, Any]) -> None:
        body = {"schema": PLAN_SCHEMA, **plan}
        self._put("plan", json.dumps(_finite_json(body)).encode())

    def publish_shot_verdict(self, verdict: Mapping[str, Any]) -> None:
        """A :func:`shot_verdict_body` on ``<prefix>/shot/verdict``."""
        self._put("shot_verdict", json.dumps(_finite_json(verdict)).encode())

    def _put(self, name: str, payload: bytes) -> None:
        pub = self._publishers.get(name)
        if pub is None:
            raise BusError("bus not started")
        pub.put(payload)
        self.published[name] += 1

    def close(self) -> None:
        for sub in self._subscribers:
            sub.undeclare()
        for pub in self._publishers.values():
            pub.undeclare()
        self._subscribers.clear()
        self._publishers.clear()


#: A shot script is a small document; anything larger is refused before decoding.
MAX_SHOT_BYTES = 256 * 1024


def parse_shot_message(payload: bytes) -> Mapping[str, Any]:
    """The ``shots`` table of a ``cinepilot/shot/1`` message (validated by the config).

    Decoded with the same strict decoder as every input: bounded size and nesting, no
    NaN/Infinity literals, no duplicate keys.
    """
    try:
        body = strict_json.decode(payload, MAX_SHOT_BYTES)
    except strict_json.StrictJsonError as exc:
        raise BusError(f"shot message: {exc.detail}") from None
    if not isinstance(body, dict) or body.get("schema") != SHOT_SCHEMA:
        raise BusError(f"shot message must be an object with schema {SHOT_SCHEMA!r}")
    extra = set(body) - {"schema", "shots"}
    if extra:
        raise BusError(f"shot message: unknown fields {sorted(extra)}")
    shots = body.get("shots")
    if not isinstance(shots, dict):
        raise BusError("shot message: 'shots' must be an object (the [shots] table)")
    return shots


def shot_verdict_body(
    payload: bytes,
    stamp_s: float,
    shot_name: str | None,
    issues: Sequence[tuple[str, str, str]] = (),
) -> dict[str, Any]:
    """The daemon's verdict on one shot message, schema ``cinepilot/shot_verdict/1``::

        {"schema": "cinepilot/shot_verdict/1", "stamp_s": 12.3,
         "payload_sha256": "<hex digest of the shot message's bytes>",
         "accepted": false, "shot": null,
         "issues": [{"path": "shots.sequences[0].duration_s", "value": "-1.0",
                     "message": "Input should be greater than 0"}]}

    ``payload_sha256`` names the message answered (a sender hashes what it put and waits
    for that digest: shot/1 needs no request id). ``shot`` is the accepted script's name;
    ``issues`` (path, value found, what is allowed) are those of ``cinepilot check``,
    empty when accepted. ``stamp_s`` is the daemon's clock.
    """
    return {
        "schema": SHOT_VERDICT_SCHEMA,
        "stamp_s": stamp_s,
        "payload_sha256": hashlib.sha256(payload).hexdigest(),
        "accepted": not issues,
        "shot": shot_name if not issues else None,
        "issues": [{"path": p, "value": v, "message": m} for p, v, m in issues],
    }


__all__ = [
    "PLAN_SCHEMA",
    "SHOT_SCHEMA",
    "SHOT_VERDICT_SCHEMA",
    "STATUS_SCHEMA",
    "BusError",
    "ZenohBus",
    "ZenohSessionError",
    "parse_shot_message",
    "session_config",
    "shot_verdict_body",
]
