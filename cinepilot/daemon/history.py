"""A short, bounded history of the camera: vehicle pose, gimbal attitude and lens. Pure.

A detection is made at its image's exposure, which is already past when it arrives: to
fuse it, the camera must be known *as it was then*. Each stream of telemetry keeps its
own samples (they arrive at their own rates), stamped on the daemon's clock, for the last
``span_s`` seconds and at most ``max_samples`` of them. A query between two samples
interpolates them: positions, velocities and the lens linearly, rotations along the
geodesic of SO(3) (``R0 exp(s log(R0^T R1))``), so an interpolated attitude is a rotation
and turns at a constant rate between its samples. A stamp before the oldest sample or
after the newest is refused with :class:`OutsideHistory`, which says the span there is:
the history never extrapolates.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Generic, Protocol, TypeVar

import numpy as np

from cinepilot.core.geometry import FloatArray, so3_exp, so3_log

#: Seconds of history kept: a detector's latency is tens to a few hundred milliseconds.
HISTORY_SPAN_S = 3.0
#: At most this many samples per stream (bounds memory whatever the telemetry rate).
HISTORY_MAX_SAMPLES = 512


class OutsideHistory(LookupError):
    """The stamp is not inside the history; ``first_s``/``last_s`` are its span (NaN when
    the history is empty)."""

    def __init__(self, what: str, stamp_s: float, first_s: float, last_s: float) -> None:
        super().__init__(
            f"{what} at {stamp_s:.3f} s is outside its history [{first_s:.3f}, {last_s:.3f}] s"
        )
        self.what = what
        self.stamp_s = stamp_s
        self.first_s = first_s
        self.last_s = last_s


class _Stamped(Protocol):
    @property
    def stamp_s(self) -> float: ...


@dataclass(frozen=True)
class PoseSample:
    """The vehicle at ``stamp_s``: position (NED, m), velocity (NED, m/s) and its body
    attitude (FRD-to-NED rotation)."""

    stamp_s: float
    position_ned_m: FloatArray
    velocity_ned_m_s: FloatArray
    rotation_ned_frd: FloatArray


@dataclass(frozen=True)
class GimbalSample:
    """The camera's orientation at ``stamp_s`` (optical-to-NED rotation, earth frame)."""

    stamp_s: float
    rotation_ned_optical: FloatArray


@dataclass(frozen=True)
class LensSample:
    """The lens at ``stamp_s``: focal length mm, focus distance m, f-number."""

    stamp_s: float
    focal_length_mm: float
    focus_distance_m: float
    f_number: float


@dataclass(frozen=True)
class CameraAt:
    """The camera as it was at ``stamp_s``: every part interpolated to that stamp."""

    stamp_s: float
    pose: PoseSample
    gimbal: GimbalSample
    lens: LensSample


S = TypeVar("S", bound=_Stamped)


def _lerp(a: float, b: float, s: float) -> float:
    return a + s * (b - a)


def slerp_rotation(r0: FloatArray, r1: FloatArray, s: float) -> FloatArray:
    """The rotation a fraction ``s`` (0..1) of the way from ``r0`` to ``r1`` along the
    shortest geodesic of SO(3)."""
    return np.asarray(r0 @ so3_exp(s * so3_log(r0.T @ r1)), dtype=float)


def interpolate_pose(a: PoseSample, b: PoseSample, stamp_s: float) -> PoseSample:
    s = _fraction(a.stamp_s, b.stamp_s, stamp_s)
    return PoseSample(
        stamp_s,
        a.position_ned_m + s * (b.position_ned_m - a.position_ned_m),
        a.velocity_ned_m_s + s * (b.velocity_ned_m_s - a.velocity_ned_m_s),
        slerp_rotation(a.rotation_ned_frd, b.rotation_ned_frd, s),
    )


def interpolate_gimbal(a: GimbalSample, b: GimbalSample, stamp_s: float) -> GimbalSample:
    s = _fraction(a.stamp_s, b.stamp_s, stamp_s)
    return GimbalSample(stamp_s, slerp_rotation(a.rotation_ned_optical, b.rotation_ned_optical, s))


def interpolate_lens(a: LensSample, b: LensSample, stamp_s: float) -> LensSample:
    s = _fraction(a.stamp_s, b.stamp_s, stamp_s)
    return LensSample(
        stamp_s,
        _lerp(a.focal_length_mm, b.focal_length_mm, s),
        _lerp(a.focus_distance_m, b.focus_distance_m, s),
        _lerp(a.f_number, b.f_number, s),
    )


def _fraction(t0: float, t1: float, t: float) -> float:
    return 0.0 if t1 <= t0 else (t - t0) / (t1 - t0)


class Series(Generic[S]):
    """One telemetry stream's samples in stamp order, bounded in span and count.

    ``interpolate(a, b, t)`` gives the sample at ``t`` between ``a`` and ``b``. A sample
    not newer than the newest is ignored (telemetry is sampled repeatedly between its
    updates): :meth:`add` returns whether it was kept.
    """

    def __init__(
        self,
        what: str,
        interpolate: Callable[[S, S, float], S],
        span_s: float = HISTORY_SPAN_S,
        max_samples: int = HISTORY_MAX_SAMPLES,
    ) -> None:
        if not (math.isfinite(span_s) and span_s > 0.0) or max_samples < 2:
            raise ValueError(f"history span {span_s!r} s / {max_samples!r} samples is empty")
        self.what = what
        self.span_s = span_s
        self._interpolate = interpolate
        self._samples: deque[S] = deque(maxlen=max_samples)

    def __len__(self) -> int:
        return len(self._samples)

    @property
    def span(self) -> tuple[float, float]:
        """(oldest, newest) stamp, s; NaN when empty."""
        if not self._samples:
            return math.nan, math.nan
        return self._samples[0].stamp_s, self._samples[-1].stamp_s

    def add(self, sample: S) -> bool:
        if not math.isfinite(sample.stamp_s):
            return False
        if self._samples and sample.stamp_s <= self._samples[-1].stamp_s:
            return False
        self._samples.append(sample)
        while self._samples[0].stamp_s < sample.stamp_s - self.span_s:
            self._samples.popleft()
        return True

    def at(self, stamp_s: float) -> S:
        """The sample at ``stamp_s``, interpolated; :class:`OutsideHistory` outside it."""
        first, last = self.span
        if not self._samples or not (first <= stamp_s <= last):
            raise OutsideHistory(self.what, stamp_s, first, last)
        samples = self._samples
        lo, hi = 0, len(samples) - 1
        while hi - lo > 1:  # the last sample at or before the stamp (bisection)
            mid = (lo + hi) // 2
            if samples[mid].stamp_s <= stamp_s:
                lo = mid
            else:
                hi = mid
        return self._interpolate(samples[lo], samples[hi], stamp_s)


class CameraHistory:
    """The three streams the camera's state is made of; :meth:`camera_at` joins them."""

    def __init__(
        self, span_s: float = HISTORY_SPAN_S, max_samples: int = HISTORY_MAX_SAMPLES
    ) -> None:
        self.poses: Series[PoseSample] = Series("vehicle pose", interpolate_pose, span_s,
                                                max_samples)  # fmt: skip
        self.gimbal: Series[GimbalSample] = Series("gimbal attitude", interpolate_gimbal,
                                                   span_s, max_samples)  # fmt: skip
        self.lens: Series[LensSample] = Series("lens state", interpolate_lens, span_s,
                                               max_samples)  # fmt: skip

    def camera_at(self, stamp_s: float) -> CameraAt:
        """The camera at ``stamp_s`` (daemon clock, s); :class:`OutsideHistory` names the
        first stream whose history does not cover it."""
        return CameraAt(stamp_s, self.poses.at(stamp_s), self.gimbal.at(stamp_s),
                        self.lens.at(stamp_s))  # fmt: skip
