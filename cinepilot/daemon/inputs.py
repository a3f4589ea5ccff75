"""The daemon's Zenoh inputs: a registry of key kind -> parser -> sink, one set of rejects.

SPEC section 3: every input is validated, and a malformed, non-finite, out-of-range, stale
or future-stamped message is dropped with a counted, rate-limited log line and never
reaches the controller. The :class:`InputRegistry` is that rule, once: a :class:`Route`
per key kind (``targets``, ``lens_state``, ``shot``, as :meth:`ZenohBus.classify` names
them) parses a payload and hands the value to its sink; either may raise
:class:`Rejected`, which is counted as ``<route>:<reason>`` (``rejects``) and logged at 1,
2, 4, 8... occurrences. A key of no route is ``unknown_key``. Handling never raises.

The routes' own parts are here too: :class:`TargetInput` (the tracker, given the
autopilot's origin and pruned on a schedule), :func:`lens_route` and :class:`ShotInput`.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Generic, TypeVar

from cinepilot.adapters.vehicle import GeoPoint
from cinepilot.config.errors import ConfigError
from cinepilot.config.model import CinepilotConfig
from cinepilot.control.settings import LensLimits
from cinepilot.core.geodesy import GeodesyError, GeodeticPosition
from cinepilot.daemon.host import Host
from cinepilot.estimation.tracker import TargetTracker
from cinepilot.messages.errors import MessageError, Reason
from cinepilot.messages.lens import LensState, parse_lens_state
from cinepilot.messages.shots import parse_shot_message, shot_verdict_body
from cinepilot.messages.status import TargetHealth
from cinepilot.recorder import channels as ch

T = TypeVar("T")

#: Seconds between two looks at the link's origin (a wgs84 track waits at most this long
#: after the origin arrives; GPS_GLOBAL_ORIGIN itself comes at about 1 Hz).
ORIGIN_CHECK_S = 0.2


class Rejected(ValueError):
    """An input dropped; ``reason`` is its counter key within its route, ``issues`` what
    its sender is told (path, value, message), where the route answers."""

    def __init__(
        self, reason: str, detail: str = "", issues: tuple[tuple[str, str, str], ...] = ()
    ) -> None:
        super().__init__(f"{reason}: {detail}" if detail else reason)
        self.reason = reason
        self.issues = issues


@dataclass(frozen=True)
class Route(Generic[T]):
    """``parse(payload, key_id, now_s)`` into a value, ``sink(value, now_s)`` to use it.

    ``rejected(payload, key_id, now_s, reason)`` is told of every drop (to answer or log).
    """

    name: str
    parse: Callable[[bytes, str | None, float], T]
    sink: Callable[[T, float], None]
    rejected: Callable[[bytes, str | None, float, Rejected], None] | None = None


class InputRegistry:
    """Routes by key kind; the one place inputs are counted and rejects logged."""

    def __init__(self, host: Host) -> None:
        self.host = host
        self.rejects: Counter[str] = Counter()
        self._routes: dict[str, Route[Any]] = {}

    def register(self, kind: str, route: Route[Any]) -> None:
        if kind in self._routes:
            raise ValueError(f"input kind {kind!r} already has a route")
        self._routes[kind] = route

    def handle(self, kind: str, key_id: str | None, payload: bytes, now_s: float) -> None:
        route = self._routes.get(kind)
        if route is None:
            self.reject("unknown_key")
            return
        try:
            route.sink(route.parse(payload, key_id, now_s), now_s)
        except Rejected as exc:
            self.reject(f"{route.name}:{exc.reason}")
            if route.rejected is not None:
                route.rejected(payload, key_id, now_s, exc)

    def reject(self, reason: str) -> None:
        """Count a drop; log it at its 1st, 2nd, 4th, 8th... occurrence."""
        self.rejects[reason] += 1
        n = self.rejects[reason]
        if n & (n - 1) == 0:
            self.host.event("reject", f"{reason} (x{n})")


# ------------------------------------------------------------------------------ targets
class TargetInput:
    """``targets/<id>`` into the tracker.

    The tracker is given the autopilot's WGS84 origin (GPS_GLOBAL_ORIGIN, from the link's
    telemetry) once the link knows it, so ``wgs84`` tracks are localised (looked for
    every ``ORIGIN_CHECK_S``, before a track and from the status loop). Targets unseen for
    the tracker's ``forget_after_s`` are forgotten (``prune``) every ``stale_after_s``:
    the tracker holds ``max_targets`` ids, and a detector that hands out new ids would
    otherwise fill it within minutes.
    """

    def __init__(
        self,
        host: Host,
        tracker: TargetTracker,
        counters: Counter[str],
        origin: Callable[[], GeoPoint | None],
    ) -> None:
        self.host = host
        self.tracker = tracker
        self.counters = counters
        self._origin = origin
        self._origin_seen: tuple[float, float, float] | None = None
        self.prune_period_s = tracker.settings.stale_after_s
        self._next_prune_s = -math.inf
        self._next_origin_check_s = -math.inf
        self._logged_s: dict[str, float] = {}
        self._last_fused: dict[str | None, bytes] = {}

    def route(self) -> Route[str | None]:
        return Route("target", self._parse, self._keep, self._rejected)

    def _parse(self, payload: bytes, target_id: str | None, now_s: float) -> str | None:
        # A byte-for-byte copy of the payload last fused for this key carries the same
        # stamp, so it is a duplicate whatever else it says: refused before parsing, a
        # flood of copies costs a comparison each and real tracks do not queue behind it.
        if self._last_fused.get(target_id) == payload:
            raise Rejected(Reason.DUPLICATE.value)
        # The tracker parses, localises and fuses in one call (its own reject counters
        # then count every drop): its outcome is this route's verdict.
        self.maintain(now_s)
        result = self.tracker.update_payload(payload, now_s, expected_id=target_id)
        if result.reason is not None:
            raise Rejected(result.reason.value)
        self._last_fused[target_id] = bytes(payload)
        return target_id

    def _keep(self, target_id: str | None, now_s: float) -> None:
        self.counters["tracks_accepted"] += 1
        self._log(target_id, now_s, None)

    def _rejected(self, _p: bytes, target_id: str | None, now_s: float, exc: Rejected) -> None:
        self.counters["tracks_rejected"] += 1
        self._log(target_id, now_s, exc.reason)

    def maintain(self, now_s: float) -> None:
        """Give the tracker a new origin, and forget long-unseen targets, when due (every
        ``ORIGIN_CHECK_S`` and ``prune_period_s``: this runs before every track)."""
        if self._next_origin_check_s - ORIGIN_CHECK_S <= now_s < self._next_origin_check_s:
            return
        self._next_origin_check_s = now_s + ORIGIN_CHECK_S
        heard = self._origin()
        # GPS_GLOBAL_ORIGIN repeats (a new receipt time each): only a new point counts.
        origin = (
            None if heard is None
            else (heard.latitude_deg, heard.longitude_deg, heard.altitude_amsl_m)
        )  # fmt: skip
        if origin is not None and origin != self._origin_seen:
            self._origin_seen = origin
            try:
                geo = GeodeticPosition(*origin)
            except GeodesyError as exc:
                self.host.event("targets", f"autopilot origin not usable: {exc}")
            else:
                moved = self.tracker.set_origin(geo)
                if moved:
                    self._last_fused.clear()
                self.host.event(
                    "targets",
                    f"autopilot origin {geo.lat_deg:.7f}, "
                    f"{geo.lon_deg:.7f}, {geo.alt_m:.1f} m"
                    + ("; it moved: every target forgotten" if moved else ""),
                )
        if now_s >= self._next_prune_s or now_s < self._next_prune_s - self.prune_period_s:
            self._next_prune_s = now_s + self.prune_period_s
            gone = self.tracker.prune(now_s)
            for tid in gone:
                self._logged_s.pop(tid, None)
                self._last_fused.pop(tid, None)
            if gone:
                self.host.event("targets", f"forgot {', '.join(gone)}: unseen for more than "
                                f"{self.tracker.settings.forget_after_s:g} s")  # fmt: skip

    def health(self, now_s: float) -> dict[str, TargetHealth]:
        def age(v: float) -> float | None:
            return float(v) if math.isfinite(v) else None

        return {h.target_id: TargetHealth(age(h.age_s), h.stale)
                for h in self.tracker.health(now_s)}  # fmt: skip

    def _log(self, target_id: str | None, now_s: float, reason: str | None) -> None:
        """What validation made of a track, with the filter's estimate it led to."""
        position: list[float | None] = [None, None, None]
        yaw: float | None = None
        # The estimate is logged at most at 10 Hz per target: a flood must stay cheap.
        ok = reason is None
        if ok and target_id is not None and now_s - self._logged_s.get(target_id, -1.0) >= 0.1:
            self._logged_s[target_id] = now_s
            p = self.tracker.predict(target_id, [now_s], now_s)
            position = [float(v) for v in p.positions_ned_m[0]]
            yaw = float(p.heading_rad[0])
        self.host.log(ch.INPUTS_TARGETS, {"stamp_s": now_s, "target_id": target_id or "?",
                                          "position_ned_m": position, "velocity_ned_m_s": None,
                                          "yaw_rad": yaw, "accepted": ok,
                                          "reject_reason": reason})  # fmt: skip


# --------------------------------------------------------------------------------- lens
def _within(bounds: Any, value: float, relative_tolerance: float) -> bool:
    """``value`` in the (positive) ``bounds``, each widened by a fraction of itself."""
    low = bounds.low * (1.0 - relative_tolerance)
    high = bounds.high * (1.0 + relative_tolerance)
    return bool(low <= value <= high)


def lens_route(
    limits: LensLimits,
    max_age_s: float,
    latest: Callable[[], LensState | None],
    sink: Callable[[LensState, float], None],
) -> Route[LensState]:
    """``lens/state``: a lens report newer than ``latest()``, at most ``max_age_s`` old, not
    in the future and inside the lens's own range (widened by 10 %)."""

    def parse(payload: bytes, _key_id: str | None, now_s: float) -> LensState:
        try:
            state = parse_lens_state(payload)
        except MessageError as exc:
            raise Rejected(exc.reason.value) from None
        if state.stamp_s > now_s + 0.2:
            raise Rejected("future")
        previous = latest()
        if state.stamp_s < now_s - max_age_s or (
            previous is not None and state.stamp_s <= previous.stamp_s
        ):
            raise Rejected("stale")
        # The lens cannot be outside its own range: a report that is, is not believed.
        tol = 0.1
        if not (
            _within(limits.focal_length_mm, state.focal_length_mm, tol)
            and _within(limits.focus_distance_m, state.focus_distance_m, tol)
            and _within(limits.f_number, state.f_number, tol)
        ):
            raise Rejected("out_of_range")
        return state

    return Route("lens", parse, sink)


# -------------------------------------------------------------------------------- shots
class ShotInput:
    """``shot``: a new shot script (a whole ``[shots]`` table), answered on
    ``shot/verdict`` either way; an accepted one replaces the config's shots."""

    def __init__(
        self,
        host: Host,
        counters: Counter[str],
        config: Callable[[], CinepilotConfig],
        adopt: Callable[[CinepilotConfig], str],
    ) -> None:
        self.host = host
        self.counters = counters
        self._config = config
        self._adopt = adopt

    def route(self) -> Route[tuple[bytes, CinepilotConfig]]:
        return Route("shot", self._parse, self._keep, self._rejected)

    def _parse(self, payload: bytes, _key_id: str | None, _now_s: float) -> tuple[bytes, Any]:
        try:
            shots = parse_shot_message(payload)
            return payload, self._config().replace_shots(dict(shots))
        except (MessageError, ConfigError) as exc:
            why = exc.detail if isinstance(exc, MessageError) else str(exc)
            self.host.event("shot", f"rejected: {why[:300]}")
            issues = (
                tuple((i.path, i.value, i.message) for i in exc.issues)
                if isinstance(exc, ConfigError)
                else (("(message)", "(the shot message)", exc.detail),)
            )
            raise Rejected("invalid", issues=issues) from None

    def _keep(self, value: tuple[bytes, CinepilotConfig], _now_s: float) -> None:
        payload, config = value
        name = self._adopt(config)
        self.counters["shots_accepted"] += 1
        self.host.event("shot", f"new shot script {name!r}")
        self._verdict(payload, name, [])

    def _rejected(self, payload: bytes, _k: str | None, _now_s: float, exc: Rejected) -> None:
        self._verdict(payload, None, list(exc.issues))

    def _verdict(
        self, payload: bytes, name: str | None, issues: list[tuple[str, str, str]]
    ) -> None:
        """Answer a shot message on ``shot/verdict`` (ground tools wait for it)."""
        bus = self.host.bus
        if bus is not None:
            bus.publish_shot_verdict(shot_verdict_body(payload, self.host.now(), name, issues))
