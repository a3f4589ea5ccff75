"""The target tracker: validated tracks of several targets in, predictions out.

Pure: ``update`` and ``predict`` take the caller's time ``now_s`` (seconds, the time base
of the tracks' ``stamp_s``); nothing here reads a clock or logs. What was dropped and why
is counted (``rejects``, keyed by :class:`~cinepilot.messages.errors.Reason`
values) and returned (:class:`UpdateResult`) so the daemon can log it, rate-limited.

Late and out-of-order tracks are re-filtered, not dropped: each target keeps the tracks of
the last ``reorder_window_s`` with a snapshot of its filter after each. A track older than
the newest one but inside the window rewinds the filter to the snapshot just before it,
fuses it and replays the later tracks. Older than the window, it is dropped as
``out_of_order``; a track with a stamp already processed is dropped as ``duplicate``.
A window of 0.5 s at 10-30 Hz is 5-15 snapshots of a few small arrays each.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Iterable
from dataclasses import dataclass, field
from enum import Enum

from numpy.typing import ArrayLike

from cinepilot.core.geodesy import GeodeticPosition, LocalTangentPlane
from cinepilot.estimation.filter import FilterUpdate, Fusion, TargetFilter
from cinepilot.estimation.localise import LocalTrack, localise_track
from cinepilot.estimation.settings import TrackerSettings
from cinepilot.estimation.types import TargetPrediction
from cinepilot.messages.errors import MessageError, Reason
from cinepilot.messages.strict_json import Payload
from cinepilot.messages.targets import TargetTrack, parse_track


class UnknownTargetError(LookupError):
    """A prediction was asked for a target the tracker has no detection of."""

    def __init__(self, target_id: str) -> None:
        super().__init__(f"no track of target {target_id!r}")
        self.target_id = target_id


class Outcome(str, Enum):
    """What became of one track; the ``value`` is the ``outcomes`` counter key."""

    INITIALISED = "initialised"
    FUSED = "fused"
    OUTLIER = "outlier"
    REACQUIRED = "reacquired"
    REJECTED = "rejected"


@dataclass(frozen=True)
class UpdateResult:
    """Result of one :meth:`TargetTracker.update`.

    ``reason`` and ``detail`` are set when ``outcome`` is REJECTED. ``replayed`` says the
    track arrived late and the filter was re-run from before it. ``outlier_parts`` names
    parts gated out on their own (heading, tilt, body_point) while the position was fused.
    """

    target_id: str | None
    outcome: Outcome
    reason: Reason | None = None
    detail: str = ""
    replayed: bool = False
    outlier_parts: tuple[str, ...] = ()

    @property
    def accepted(self) -> bool:
        """The track's position was fused (it counts as a sighting)."""
        return self.outcome in (Outcome.INITIALISED, Outcome.FUSED, Outcome.REACQUIRED)


@dataclass(frozen=True)
class TargetHealth:
    """Per-target health for the daemon's status: ages in seconds of the caller's clock."""

    target_id: str
    age_s: float
    stale: bool


@dataclass
class _Entry:
    stamp_s: float
    track: LocalTrack
    after: TargetFilter  # snapshot of the filter after this track


@dataclass
class _Slot:
    filter: TargetFilter
    history: list[_Entry] = field(default_factory=list)


_FUSION_TO_OUTCOME = {
    Fusion.INITIALISED: Outcome.INITIALISED,
    Fusion.FUSED: Outcome.FUSED,
    Fusion.OUTLIER: Outcome.OUTLIER,
    Fusion.REACQUIRED: Outcome.REACQUIRED,
}


class TargetTracker:
    """One :class:`~cinepilot.estimation.filter.TargetFilter` per target id.

    ``origin`` is the autopilot's WGS84 origin (GPS_GLOBAL_ORIGIN); without it wgs84 tracks
    are rejected as ``no_origin`` while ned tracks are used as they are.
    """

    def __init__(
        self, settings: TrackerSettings | None = None, origin: GeodeticPosition | None = None
    ) -> None:
        self.settings = settings if settings is not None else TrackerSettings()
        self._plane = None if origin is None else LocalTangentPlane(origin)
        self._slots: dict[str, _Slot] = {}
        self._rejects: Counter[str] = Counter()
        self._outcomes: Counter[str] = Counter()

    # --- origin ---

    @property
    def origin(self) -> GeodeticPosition | None:
        return None if self._plane is None else self._plane.origin

    def set_origin(self, origin: GeodeticPosition) -> bool:
        """Set the autopilot's origin. A *changed* origin moves the local frame under every
        filter, so all targets are forgotten; returns True when that happened."""
        if self._plane is not None and self._plane.origin == origin:
            return False
        changed = self._plane is not None
        self._plane = LocalTangentPlane(origin)
        if changed:
            self._slots.clear()
        return changed

    # --- counters ---

    @property
    def rejects(self) -> Counter[str]:
        """Dropped tracks by reason (a copy)."""
        return Counter(self._rejects)

    @property
    def outcomes(self) -> Counter[str]:
        """Processed tracks by outcome, plus ``replayed`` and ``outlier.<part>`` (a copy)."""
        return Counter(self._outcomes)

    # --- input ---

    def update_payload(
        self,
        payload: Payload,
        now_s: float,
        *,
        expected_id: str | None = None,
    ) -> UpdateResult:
        """Parse a ``targets/<id>`` payload and :meth:`update` with it; never raises on bad
        input (parse errors are counted and returned like any other rejection)."""
        try:
            track = parse_track(payload, expected_id=expected_id)
        except MessageError as exc:
            return self._reject(expected_id, exc)
        return self.update(track, now_s)

    def update(self, track: TargetTrack, now_s: float) -> UpdateResult:
        """Validate, localise and fuse one track observed at ``track.stamp_s``.

        ``now_s`` is the caller's present (same time base); it bounds how far in the
        future and how old a track may be.
        """
        try:
            local = localise_track(track, now_s=now_s, settings=self.settings, plane=self._plane)
            slot = self._slots.get(track.target_id)
            if slot is None:
                if len(self._slots) >= self.settings.max_targets:
                    raise MessageError(
                        Reason.TOO_MANY_TARGETS,
                        f"already tracking {len(self._slots)} targets",
                    )
                slot = _Slot(TargetFilter(track.target_id, self.settings))
                self._slots[track.target_id] = slot
            last = slot.filter.last_stamp_s
            if last is None or local.stamp_s > last:
                fusion = slot.filter.update(local)
                slot.history.append(_Entry(local.stamp_s, local, slot.filter.copy()))
                self._trim(slot)
                replayed = False
            else:
                fusion = self._refilter(slot, local)
                replayed = True
        except MessageError as exc:
            return self._reject(track.target_id, exc)
        outcome = _FUSION_TO_OUTCOME[fusion.outcome]
        self._outcomes[outcome.value] += 1
        if replayed:
            self._outcomes["replayed"] += 1
        for part in fusion.outlier_parts:
            self._outcomes[f"outlier.{part}"] += 1
        return UpdateResult(
            track.target_id, outcome, replayed=replayed, outlier_parts=fusion.outlier_parts
        )

    def _reject(self, target_id: str | None, exc: MessageError) -> UpdateResult:
        self._rejects[exc.reason.value] += 1
        return UpdateResult(target_id, Outcome.REJECTED, exc.reason, exc.detail)

    def _trim(self, slot: _Slot) -> None:
        # Keep the window plus one older entry: the anchor a late track rewinds to.
        newest = slot.history[-1].stamp_s
        bound = newest - self.settings.reorder_window_s
        keep_from = 0
        for i, entry in enumerate(slot.history):
            if entry.stamp_s < bound:
                keep_from = i
        del slot.history[:keep_from]

    def _refilter(self, slot: _Slot, track: LocalTrack) -> FilterUpdate:
        history = slot.history
        newest = history[-1].stamp_s if history else -math.inf
        if any(e.stamp_s == track.stamp_s for e in history):
            raise MessageError(Reason.DUPLICATE, f"stamp {track.stamp_s} already fused")
        before = [i for i, e in enumerate(history) if e.stamp_s < track.stamp_s]
        if track.stamp_s < newest - self.settings.reorder_window_s or not before:
            raise MessageError(
                Reason.OUT_OF_ORDER,
                f"stamp {track.stamp_s:.3f} s is {newest - track.stamp_s:.3f} s behind the newest",
            )
        k = before[-1]
        replay = history[k + 1 :]
        base = history[k].after.copy()
        fusion = base.update(track)
        rebuilt = [*history[: k + 1], _Entry(track.stamp_s, track, base.copy())]
        for entry in replay:
            base.update(entry.track)
            rebuilt.append(_Entry(entry.stamp_s, entry.track, base.copy()))
        slot.history = rebuilt
        slot.filter = base
        self._trim(slot)
        return fusion

    # --- output ---

    @property
    def target_ids(self) -> tuple[str, ...]:
        return tuple(self._slots)

    def has_target(self, target_id: str) -> bool:
        return target_id in self._slots and self._slots[target_id].filter.initialised

    def age_s(self, target_id: str, now_s: float) -> float:
        """Seconds since the target's last fused detection."""
        return self._filter(target_id).age_s(now_s)

    def is_stale(self, target_id: str, now_s: float) -> bool:
        """No fused detection for longer than ``stale_after_s``: the daemon holds the shot."""
        return self._filter(target_id).is_stale(now_s)

    def predict(self, target_id: str, times_s: ArrayLike, now_s: float) -> TargetPrediction:
        """Predicted position, velocity, heading and body points at each of ``times_s``
        (seconds, e.g. the MPC's step times), with ``stale``/``age_s`` relative to ``now_s``.
        Raises :class:`UnknownTargetError` for a target never seen."""
        return self._filter(target_id).predict(times_s, now_s)

    def predict_all(self, times_s: ArrayLike, now_s: float) -> dict[str, TargetPrediction]:
        """:meth:`predict` for every tracked target."""
        return {
            tid: slot.filter.predict(times_s, now_s)
            for tid, slot in self._slots.items()
            if slot.filter.initialised
        }

    def health(self, now_s: float) -> tuple[TargetHealth, ...]:
        return tuple(
            TargetHealth(tid, slot.filter.age_s(now_s), slot.filter.is_stale(now_s))
            for tid, slot in self._slots.items()
        )

    def prune(self, now_s: float) -> tuple[str, ...]:
        """Forget targets unseen for longer than ``forget_after_s``; returns their ids."""
        gone = [
            tid
            for tid, slot in self._slots.items()
            if slot.filter.age_s(now_s) > self.settings.forget_after_s
        ]
        for tid in gone:
            del self._slots[tid]
        return tuple(gone)

    def forget(self, target_ids: Iterable[str]) -> None:
        """Drop targets explicitly (e.g. the shot no longer uses them)."""
        for tid in target_ids:
            self._slots.pop(tid, None)

    def _filter(self, target_id: str) -> TargetFilter:
        slot = self._slots.get(target_id)
        if slot is None or not slot.filter.initialised:
            raise UnknownTargetError(target_id)
        return slot.filter
