"""The Zenoh bus of SPEC section 3: targets, lens state and shots in; lens commands,
status and plans out. JSON payloads, one versioned schema per key:

- in  ``<prefix>/targets/<id>``: ``cinepilot/target/1`` (:mod:`cinepilot.messages.targets`)
- in  ``<prefix>/lens/state``: ``cinepilot/lens_state/1`` (:mod:`cinepilot.messages.lens`)
- in  ``<prefix>/shot``: ``cinepilot/shot/1`` (:mod:`cinepilot.messages.shots`)
- out ``<prefix>/lens/command``: ``cinepilot/lens_command/1``
- out ``<prefix>/status``: ``cinepilot/status/1`` (see :mod:`cinepilot.daemon.service`)
- out ``<prefix>/plan``: ``cinepilot/plan/1``
- out ``<prefix>/shot/verdict``: ``cinepilot/shot_verdict/1``, the daemon's answer to every
  shot message (:mod:`cinepilot.messages.shots`)

Zenoh callbacks run on Zenoh's threads: they only copy the bytes into a bounded asyncio
queue (oldest dropped and counted), and all parsing happens on the event loop.
"""

from __future__ import annotations

import asyncio
import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import zenoh

from cinepilot.adapters.zenoh_session import (
    ReceivedSample,
    SampleBridge,
    ZenohSessionError,
    declare_bridged_subscriber,
)
from cinepilot.messages.lens import LensCommand, encode
from cinepilot.messages.plan import PLAN_SCHEMA
from cinepilot.messages.status import STATUS_SCHEMA
from cinepilot.messages.strict_json import finite_or_null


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
        self._put("status", json.dumps(finite_or_null(body)).encode())

    def publish_plan(self, plan: Mapping[str, Any]) -> None:
        body = {"schema": PLAN_SCHEMA, **plan}
        self._put("plan", json.dumps(finite_or_null(body)).encode())

    def publish_shot_verdict(self, verdict: Mapping[str, Any]) -> None:
        """A :func:`~cinepilot.messages.shots.shot_verdict_body` on ``<prefix>/shot/verdict``."""
        self._put("shot_verdict", json.dumps(finite_or_null(verdict)).encode())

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


__all__ = [
    "BusError",
    "ZenohBus",
    "ZenohSessionError",
    "session_config",
]
