"""The ground tools' Zenoh session: status, plan, tracks and verdicts in; shot scripts out.

The console, ``cinepilot shot push`` and ``cinepilot status`` join the drone's network as
a Zenoh *client* with the same config file as the daemon: by default they connect to the
endpoints the daemon listens on (a peer) or to its router (a client), without scouting;
with
``[console] zenoh_config_file`` they use that file as it is (TLS with the director's
certificate, see docs/zenoh-security.md). The only thing they ever put is a
``cinepilot/shot/1`` message: nothing here can command the vehicle.

A shot is validated here first by the daemon's own code (:func:`parse_shot_message` and
``CinepilotConfig.replace_shots``, which is also what ``cinepilot check`` runs), so an
invalid one is refused with the same messages and never sent. A valid one is put and the
daemon's ``cinepilot/shot_verdict/1`` answer is awaited, matched by the SHA-256 of the
bytes sent.
"""

from __future__ import annotations

import asyncio
import contextlib
import hashlib
import json
import time
from collections import OrderedDict
from collections.abc import Mapping
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import Any

import zenoh

from cinepilot.adapters.zenoh_session import QueueBridge, ReceivedSample, SampleBridge
from cinepilot.config.errors import ConfigError
from cinepilot.config.model import CinepilotConfig
from cinepilot.messages import strict_json
from cinepilot.messages.errors import MessageError
from cinepilot.messages.plan import PLAN_SCHEMA
from cinepilot.messages.shots import SHOT_VERDICT_SCHEMA, encode_shot_message, parse_shot_message
from cinepilot.messages.status import STATUS_SCHEMA
from cinepilot.messages.targets import TargetTrack, parse_track
from cinepilot.shots.script import ShotScript

#: How often a ground tool retries to reach the drone's network, seconds.
RETRY_S = 1.0
#: How long a push waits for the daemon's verdict by default, seconds.
VERDICT_TIMEOUT_S = 5.0
_MAX_STATUS_BYTES = 1024 * 1024


class GroundLinkError(RuntimeError):
    """The ground session could not be opened or used."""


@dataclass(frozen=True)
class Issue:
    """One problem with a shot script: key path, value found, what is allowed."""

    path: str
    value: str
    message: str

    def as_dict(self) -> dict[str, str]:
        # ``text`` is the line ``cinepilot check`` prints for the same issue.
        text = f"{self.path or '(top level)'} = {self.value}: {self.message}"
        return {"path": self.path, "value": self.value, "message": self.message, "text": text}


@dataclass(frozen=True)
class Verdict:
    """What became of a shot: accepted or not, why, and who said so.

    ``source`` is ``"validator"`` (refused here, nothing sent), ``"daemon"`` (its
    ``shot/verdict`` answer) or ``"timeout"`` (sent, no answer in time).
    """

    accepted: bool
    source: str
    issues: tuple[Issue, ...] = ()
    shot: str | None = None

    def as_dict(self) -> dict[str, Any]:
        return {
            "accepted": self.accepted,
            "source": self.source,
            "shot": self.shot,
            "issues": [i.as_dict() for i in self.issues],
        }


def validate_payload(
    config: CinepilotConfig, payload: bytes
) -> tuple[CinepilotConfig | None, tuple[Issue, ...]]:
    """The daemon's checks of a shot message, run here: (new config, ()) or (None, issues)."""
    try:
        shots = parse_shot_message(payload)
        return config.replace_shots(dict(shots)), ()
    except ConfigError as exc:
        return None, tuple(Issue(i.path, i.value, i.message) for i in exc.issues)
    except MessageError as exc:
        return None, (Issue("(message)", "(the shot message)", exc.detail),)


async def cancel_and_wait(task: asyncio.Task[None] | None) -> None:
    """Cancel ``task`` (if any) and wait until it has finished unwinding."""
    if task is not None:
        task.cancel()
        with contextlib.suppress(asyncio.CancelledError):
            await task


def ground_session_config(config: CinepilotConfig) -> zenoh.Config:
    """The Zenoh config of a ground tool's session (see the module docstring)."""
    if config.console.zenoh_config_file is not None:
        return zenoh.Config.from_file(str(config.console.zenoh_config_file))
    z = config.zenoh
    if z.config_file is not None:
        raise GroundLinkError(
            "[zenoh] config_file is the daemon's own session file: give the ground tools "
            "theirs in [console] zenoh_config_file (a client with its own certificate)"
        )
    endpoints = list(z.connect) if z.mode == "client" else list(z.listen or z.connect)
    if not endpoints:
        raise GroundLinkError(
            "[zenoh] names no endpoint to connect to: list the daemon's in listen or connect"
        )
    zc = zenoh.Config()
    # A client: the daemon's session routes every other node's samples (tracks) to it.
    zc.insert_json5("mode", json.dumps("client"))
    zc.insert_json5("connect/endpoints", json.dumps(endpoints))
    zc.insert_json5("listen/endpoints", "[]")
    zc.insert_json5("scouting/multicast/enabled", "false")
    zc.insert_json5("scouting/gossip/enabled", "false")
    return zc


@dataclass
class _Received:
    body: dict[str, Any]
    received_s: float  # monotonic


@dataclass
class TrackSeen:
    track: TargetTrack
    received_s: float  # monotonic


@dataclass
class _Pending:
    futures: list[asyncio.Future[Verdict]] = field(default_factory=list)


class GroundLink:
    """One Zenoh client session of a ground tool; start it, then read its latest state.

    Every task it starts is owned and cancelled by :meth:`close`.
    """

    def __init__(self, config: CinepilotConfig) -> None:
        self.config = config
        #: The script the daemon flies as far as this link knows: the config's, then
        #: every shot seen on the bus that the daemon accepted.
        self.script: ShotScript = config.shot_script()
        self.shots_table: dict[str, Any] = config.shots.model_dump(mode="json", exclude_none=True)
        self.prefix = config.key_prefix()
        self._status: _Received | None = None
        self._plan: _Received | None = None
        self.tracks: dict[str, TrackSeen] = {}
        self.last_verdict: dict[str, Any] | None = None
        self.counters: dict[str, int] = {"status": 0, "plan": 0, "tracks": 0, "verdicts": 0,
                                         "rejected": 0}  # fmt: skip
        self._session: Any = None
        self._subscribers: list[Any] = []
        self._shot_pub: Any = None
        self._bridge: SampleBridge | None = None
        self._task: asyncio.Task[None] | None = None
        self._pending: dict[str, _Pending] = {}
        self._seen_shots: OrderedDict[str, bytes] = OrderedDict()
        self._status_queues: set[QueueBridge[dict[str, Any]]] = set()
        self._status_event = asyncio.Event()
        self._executor = ThreadPoolExecutor(max_workers=1, thread_name_prefix="cinepilot-ground")

    # ------------------------------------------------------------------------- life
    async def start(self) -> None:
        """Start joining the network; returns at once (see :attr:`connected`).

        Raises :class:`GroundLinkError` for a config that names nothing to connect to.
        """
        zc = ground_session_config(self.config)
        self._task = asyncio.create_task(self._run(zc))

    @property
    def connected(self) -> bool:
        """The session is open (the drone's endpoint answered)."""
        return self._session is not None

    async def _run(self, zc: zenoh.Config) -> None:
        loop = asyncio.get_running_loop()
        while self._session is None:
            # A Zenoh client fails to open until its router answers: retry, off the loop.
            opening = self._executor.submit(zenoh.open, zc)
            try:
                self._session = await asyncio.wrap_future(opening)
            except zenoh.ZError as exc:
                self.last_error = f"cannot reach the drone's Zenoh network: {exc}"
                await asyncio.sleep(RETRY_S)
            except asyncio.CancelledError:
                # Closed while opening: the session that open() may still return is closed.
                opening.add_done_callback(_close_opened)
                raise
        self.last_error = None
        self._bridge = SampleBridge(loop, 256)
        for suffix in ("status", "plan", "targets/*", "shot", "shot/verdict"):
            key = f"{self.prefix}/{suffix}"
            self._subscribers.append(self._session.declare_subscriber(key, self._bridge.on_sample))
        self._shot_pub = self._session.declare_publisher(f"{self.prefix}/shot")
        await self._consume()

    async def close(self) -> None:
        await cancel_and_wait(self._task)
        self._task = None
        for pending in self._pending.values():
            for fut in pending.futures:
                fut.cancel()
        self._pending.clear()
        for sub in self._subscribers:
            sub.undeclare()
        self._subscribers.clear()
        if self._shot_pub is not None:
            self._shot_pub.undeclare()
            self._shot_pub = None
        if self._session is not None:
            session, self._session = self._session, None
            await asyncio.get_running_loop().run_in_executor(self._executor, session.close)
        self._executor.shutdown(wait=False)

    async def __aenter__(self) -> GroundLink:
        await self.start()
        return self

    async def __aexit__(self, *exc: object) -> None:
        await self.close()

    # ------------------------------------------------------------------------ state
    @property
    def status(self) -> dict[str, Any] | None:
        """The latest ``cinepilot/status/1`` object, or None before one arrived."""
        return None if self._status is None else self._status.body

    @property
    def plan(self) -> dict[str, Any] | None:
        """The latest ``cinepilot/plan/1`` object, or None."""
        return None if self._plan is None else self._plan.body

    def status_age_s(self) -> float | None:
        return None if self._status is None else time.monotonic() - self._status.received_s

    def daemon_now_s(self) -> float | None:
        """The daemon's clock now, estimated from the latest status (None before one)."""
        if self._status is None:
            return None
        stamp = self._status.body.get("stamp_s")
        if not isinstance(stamp, int | float):
            return None
        return float(stamp) + time.monotonic() - self._status.received_s

    async def wait_status(self, timeout_s: float) -> dict[str, Any]:
        """The latest status, waiting for the first one up to ``timeout_s``."""
        if self._status is None:
            try:
                await asyncio.wait_for(self._status_event.wait(), timeout_s)
            except asyncio.TimeoutError:
                why = f" ({self.last_error})" if self.last_error else ""
                raise GroundLinkError(
                    f"no status from the daemon on {self.prefix}/status within {timeout_s:g} s{why}"
                ) from None
        if self._status is None:  # the event is only set with a status
            raise GroundLinkError("no status received")
        return self._status.body

    def status_stream(self) -> QueueBridge[dict[str, Any]]:
        """A queue that receives every status from now on; pass it to :meth:`unsubscribe`."""
        q: QueueBridge[dict[str, Any]] = QueueBridge(asyncio.get_running_loop(), 16)
        self._status_queues.add(q)
        return q

    def unsubscribe(self, q: QueueBridge[dict[str, Any]]) -> None:
        self._status_queues.discard(q)

    # ------------------------------------------------------------------------ shots
    async def validate(self, shots: Mapping[str, Any]) -> tuple[Issue, ...]:
        """The issues ``cinepilot check`` and the daemon would find in a ``[shots]`` table."""
        try:
            payload = encode_shot_message(shots)
        except (TypeError, ValueError) as exc:
            return (Issue("shots", "(the table)", f"not JSON: {exc}"),)
        loop = asyncio.get_running_loop()
        _, issues = await loop.run_in_executor(None, validate_payload, self.config, payload)
        return issues

    async def push_shot(
        self, shots: Mapping[str, Any], timeout_s: float = VERDICT_TIMEOUT_S
    ) -> Verdict:
        """Validate, then put a ``[shots]`` table and wait for the daemon's verdict.

        An invalid table is refused here (``source="validator"``) and not sent.
        """
        issues = await self.validate(shots)
        if issues:
            return Verdict(False, "validator", issues)
        if self._task is None:
            raise GroundLinkError("link not started")
        payload = encode_shot_message(shots)
        digest = hashlib.sha256(payload).hexdigest()
        fut: asyncio.Future[Verdict] = asyncio.get_running_loop().create_future()
        self._pending.setdefault(digest, _Pending()).futures.append(fut)
        try:
            # The put reaches the daemon only once its subscription is known here.
            pub = await self._wait_matching(timeout_s)
            pub.put(payload)
            return await asyncio.wait_for(asyncio.shield(fut), timeout_s)
        except asyncio.TimeoutError:
            why = f"no verdict from the daemon within {timeout_s:g} s"
            return Verdict(False, "timeout", (Issue("(daemon)", "-", why),))
        finally:
            pending = self._pending.get(digest)
            if pending is not None and fut in pending.futures:
                pending.futures.remove(fut)
                if not pending.futures:
                    del self._pending[digest]

    async def _wait_matching(self, timeout_s: float) -> Any:
        """The shot publisher, once the daemon's subscription to it is known here."""
        deadline = time.monotonic() + timeout_s
        # The status proves the daemon is there; then its subscription reaches this session
        # (Zenoh's matching listener calls back on Zenoh's thread: a short poll instead).
        await self.wait_status(timeout_s)
        while True:
            pub = self._shot_pub
            if pub is not None and pub.matching_status.matching:
                return pub
            if time.monotonic() > deadline:
                raise asyncio.TimeoutError
            await asyncio.sleep(0.02)

    # --------------------------------------------------------------------- consume
    async def _consume(self) -> None:
        bridge = self._bridge
        if bridge is None:
            return
        while True:
            sample = await bridge.get()
            try:
                await self._handle(sample)
            except (ValueError, TypeError, KeyError) as exc:
                # A ground tool shows what it can: a bad message is counted, not fatal.
                self.counters["rejected"] += 1
                self.last_error = f"{sample.key}: {exc}"

    async def _handle(self, sample: ReceivedSample) -> None:
        rest = sample.key[len(self.prefix) + 1 :]
        now = time.monotonic()
        if rest == "status":
            body = self._object(sample.payload, STATUS_SCHEMA)
            self._status = _Received(body, now)
            self.counters["status"] += 1
            self._status_event.set()
            for q in list(self._status_queues):
                q.push(body)
        elif rest == "plan":
            self._plan = _Received(self._object(sample.payload, PLAN_SCHEMA), now)
            self.counters["plan"] += 1
        elif rest.startswith("targets/"):
            try:
                track = parse_track(sample.payload, expected_id=rest.split("/", 1)[1])
            except MessageError:
                self.counters["rejected"] += 1
                return
            self.tracks[track.target_id] = TrackSeen(track, now)
            self.counters["tracks"] += 1
        elif rest == "shot":
            digest = hashlib.sha256(sample.payload).hexdigest()
            self._seen_shots[digest] = sample.payload
            while len(self._seen_shots) > 16:
                self._seen_shots.popitem(last=False)
        elif rest == "shot/verdict":
            await self._on_verdict(self._object(sample.payload, SHOT_VERDICT_SCHEMA))

    async def _on_verdict(self, body: dict[str, Any]) -> None:
        self.counters["verdicts"] += 1
        self.last_verdict = body
        digest = str(body.get("payload_sha256", ""))
        raw = body.get("issues")
        issues = tuple(
            Issue(str(i.get("path", "")), str(i.get("value", "")), str(i.get("message", "")))
            for i in (raw if isinstance(raw, list) else [])
            if isinstance(i, dict)
        )
        accepted = body.get("accepted") is True
        shot = body.get("shot")
        verdict = Verdict(accepted, "daemon", issues, shot if isinstance(shot, str) else None)
        payload = self._seen_shots.get(digest)
        if accepted and payload is not None:
            loop = asyncio.get_running_loop()
            new, _ = await loop.run_in_executor(None, validate_payload, self.config, payload)
            if new is not None:
                self.script = new.shot_script()
                self.shots_table = new.shots.model_dump(mode="json", exclude_none=True)
        pending = self._pending.get(digest)
        for fut in pending.futures if pending else []:
            if not fut.done():
                fut.set_result(verdict)

    @staticmethod
    def _object(payload: bytes, schema: str) -> dict[str, Any]:
        body = strict_json.decode(payload, _MAX_STATUS_BYTES)
        if not isinstance(body, dict) or body.get("schema") != schema:
            raise ValueError(f"not a {schema} object")
        return body

    last_error: str | None = None


def _close_opened(opening: Future[Any]) -> None:
    if not opening.cancelled() and opening.exception() is None:
        opening.result().close()


__all__ = [
    "VERDICT_TIMEOUT_S",
    "GroundLink",
    "GroundLinkError",
    "Issue",
    "TrackSeen",
    "Verdict",
    "cancel_and_wait",
    "ground_session_config",
    "validate_payload",
]
