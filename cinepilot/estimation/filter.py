"""Per-target filter: position, velocity, heading, tilt and body points.

Pure: every call carries its timestamp, nothing reads a clock, nothing logs. Each quantity
is a :class:`~cinepilot.estimation.channel.Channel` (a two-mode IMM for position and
heading, random walks for tilt and body points, each gated and re-acquired on its own);
this module decides what of a track feeds which channel and assembles the prediction.

Heading when a track carries none: the direction of the filtered horizontal velocity above
``heading_from_velocity_min_speed_m_s``, held when slower. Body points: offsets in the
target's FRD frame (rotation from heading, roll and pitch), from the configuration, or
filtered as random walks when the track carries the points. The frame of those offsets is
the heading estimate, so when the heading (re)starts the offsets are re-measured.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from filterpy.kalman import KalmanFilter
from numpy.typing import ArrayLike

from cinepilot.core.geometry import FloatArray, rpy_to_rotation, wrap_angle
from cinepilot.estimation.channel import Channel, ChannelConfig, Fusion, Kind
from cinepilot.estimation.localise import LocalTrack
from cinepilot.estimation.settings import TrackerSettings
from cinepilot.estimation.types import EstimationError, TargetPrediction
from cinepilot.messages.errors import MessageError, Reason


@dataclass(frozen=True)
class FilterUpdate:
    """Result of :meth:`TargetFilter.update`.

    ``outcome`` is the position's (it decides whether the detection counts as seen);
    ``outlier_parts`` names the parts whose measurement alone was gated out (``"heading"``,
    ``"tilt"``, ``"body_point"``) while the position was fused, and ``"body_point_limit"``
    for a body point beyond ``max_body_points``.
    """

    outcome: Fusion
    outlier_parts: tuple[str, ...] = ()

    @property
    def accepted(self) -> bool:
        return self.outcome is not Fusion.OUTLIER


@dataclass
class _Pose:
    """Target reference point and FRD-to-NED rotation at one instant."""

    position_ned_m: FloatArray
    rotation: FloatArray


@dataclass
class _TargetState:
    last_stamp_s: float | None = None  # last detection processed (fused or held)
    last_fused_stamp_s: float | None = None  # last detection whose position was fused
    heading_measured: bool = False  # the track has carried a heading at least once
    motion_heading_rad: float | None = None  # heading from velocity, when none is carried
    body: dict[str, Channel] = field(default_factory=dict)


class TargetFilter:
    """Filter of one target. Feed it :class:`LocalTrack` (from
    :func:`~cinepilot.estimation.localise.localise_track`) in timestamp order.

    Times are seconds on the caller's clock; positions NED metres; angles radians.
    """

    def __init__(self, target_id: str, settings: TrackerSettings) -> None:
        self.target_id = target_id
        self.settings = settings
        s = settings
        walk_and_turn = (s.walk_mean_duration_s, s.manoeuvre_mean_duration_s)
        self._position = Channel(
            self._config(
                3,
                Kind.CONSTANT_VELOCITY,
                (
                    [s.walk_accel_psd_m2_s3] * 2 + [s.vertical_accel_psd_m2_s3],
                    [s.manoeuvre_accel_psd_m2_s3] * 2 + [s.vertical_accel_psd_m2_s3],
                ),
                walk_and_turn,
                angular=False,
                tolerance=s.reacquire_tolerance_m,
                max_rate=s.max_speed_m_s,
            )
        )
        self._heading = Channel(
            self._config(
                1,
                Kind.CONSTANT_VELOCITY,
                ([s.steady_yaw_accel_psd_rad2_s3], [s.turning_yaw_accel_psd_rad2_s3]),
                walk_and_turn,
                angular=True,
                tolerance=s.reacquire_tolerance_rad,
            )
        )
        self._tilt = Channel(
            self._config(
                2,
                Kind.RANDOM_WALK,
                ([s.tilt_psd_rad2_s] * 2,),
                (math.inf,),
                angular=True,
                tolerance=s.reacquire_tolerance_rad,
            )
        )
        self._body_config = self._config(
            3,
            Kind.RANDOM_WALK,
            ([s.body_point_offset_psd_m2_s] * 3,),
            (math.inf,),
            angular=False,
            tolerance=s.reacquire_tolerance_m,
        )
        self._body_engines = [KalmanFilter(dim_x=3, dim_z=3)]
        self._state = _TargetState()

    def _config(
        self,
        axes: int,
        kind: Kind,
        psds: tuple[list[float], ...],
        durations_s: tuple[float, ...],
        *,
        angular: bool,
        tolerance: float,
        max_rate: float = math.inf,
    ) -> ChannelConfig:
        s = self.settings
        return ChannelConfig(
            axes=axes,
            kind=kind,
            psd_per_mode=tuple(np.asarray(q, dtype=float) for q in psds),
            mean_durations_s=durations_s,
            angular=angular,
            gate_probability=s.gate_probability,
            reacquire_detections=s.reacquire_detections,
            reacquire_window_s=s.reacquire_window_s,
            reacquire_tolerance=tolerance,
            max_rate=max_rate,
        )

    # --- properties ---

    @property
    def initialised(self) -> bool:
        return self._position.initialised

    @property
    def last_stamp_s(self) -> float | None:
        """Stamp of the last detection processed, fused or not [s]."""
        return self._state.last_stamp_s

    @property
    def last_fused_stamp_s(self) -> float | None:
        """Stamp of the last detection whose position was fused [s]."""
        return self._state.last_fused_stamp_s

    def age_s(self, now_s: float) -> float:
        """Time since the last fused detection [s]; infinite before the first."""
        last = self._state.last_fused_stamp_s
        return math.inf if last is None else now_s - last

    def is_stale(self, now_s: float) -> bool:
        return self.age_s(now_s) > self.settings.stale_after_s

    def copy(self) -> TargetFilter:
        """An independent copy (for re-filtering); engines are shared, state is not."""
        other = TargetFilter.__new__(TargetFilter)
        other.target_id = self.target_id
        other.settings = self.settings
        other._position = self._position.copy()
        other._heading = self._heading.copy()
        other._tilt = self._tilt.copy()
        other._body_config = self._body_config
        other._body_engines = self._body_engines
        st = self._state
        other._state = _TargetState(
            st.last_stamp_s,
            st.last_fused_stamp_s,
            st.heading_measured,
            st.motion_heading_rad,
            {name: ch.copy() for name, ch in st.body.items()},
        )
        return other

    # --- update ---

    def update(self, track: LocalTrack) -> FilterUpdate:
        """Fuse one detection. Raises :class:`MessageError` (out_of_order / duplicate / id)
        when it is not newer than the last one processed: re-ordering is the caller's job
        (see :class:`cinepilot.estimation.tracker.TargetTracker`)."""
        s = self.settings
        st = self._state
        if track.target_id != self.target_id:
            raise MessageError(Reason.ID, f"track of {track.target_id!r} fed to {self.target_id!r}")
        if st.last_stamp_s is not None and track.stamp_s <= st.last_stamp_s:
            reason = Reason.DUPLICATE if track.stamp_s == st.last_stamp_s else Reason.OUT_OF_ORDER
            raise MessageError(reason, f"stamp {track.stamp_s} is not after {st.last_stamp_s}")
        stamp = track.stamp_s
        r_pos = self._position_noise(track)
        if track.velocity_ned_m_s is not None:
            z = np.concatenate([track.position_ned_m, track.velocity_ned_m_s])
            h = np.eye(6)
            r = np.zeros((6, 6))
            r[:3, :3] = r_pos
            r[3:, 3:] = s.velocity_std_m_s**2 * np.eye(3)
        else:
            z = np.asarray(track.position_ned_m, dtype=float)
            h = np.eye(3, 6)
            r = r_pos

        if not self._position.initialised or self.is_stale(stamp):
            self._restart()
            if track.velocity_ned_m_s is None:
                rates, rates_cov = np.zeros(3), s.initial_velocity_std_m_s**2 * np.eye(3)
            else:
                rates, rates_cov = track.velocity_ned_m_s, s.velocity_std_m_s**2 * np.eye(3)
            self._position.initialise(stamp, track.position_ned_m, r_pos, rates, rates_cov)
            outcome = Fusion.INITIALISED
        else:
            outcome = self._position.offer(stamp, z, h, r)
        st.last_stamp_s = stamp
        if outcome is Fusion.OUTLIER:
            return FilterUpdate(outcome)
        if outcome is Fusion.REACQUIRED:
            # A new trajectory (or another object under the same id): nothing else carries over.
            self._restart(keep_position=True)
        st.last_fused_stamp_s = stamp

        outliers: list[str] = []
        frame_restarted = outcome is not Fusion.FUSED
        if track.heading_rad is not None:
            st.heading_measured = True
            result = self._offer_or_start(
                self._heading,
                stamp,
                [track.heading_rad],
                np.array([[s.heading_std_rad**2]]),
                rates_cov=np.array([[s.initial_yaw_rate_std_rad_s**2]]),
            )
            frame_restarted |= result in (Fusion.INITIALISED, Fusion.REACQUIRED)
            if result is Fusion.OUTLIER:
                outliers.append("heading")
        elif not st.heading_measured:
            velocity = self._position.mean()[0][3:5]
            if float(np.hypot(*velocity)) > s.heading_from_velocity_min_speed_m_s:
                frame_restarted |= st.motion_heading_rad is None
                st.motion_heading_rad = math.atan2(velocity[1], velocity[0])

        tilt = track.tilt_rad
        if tilt is not None:
            result = self._offer_or_start(
                self._tilt, stamp, list(tilt), s.tilt_std_rad**2 * np.eye(2)
            )
            frame_restarted |= result in (Fusion.INITIALISED, Fusion.REACQUIRED)
            if result is Fusion.OUTLIER:
                outliers.append("tilt")

        if frame_restarted:
            # Offsets were measured in the old target frame: measure them afresh.
            st.body.clear()
        if track.body_points_ned_m:
            pose = self._pose_now(stamp)
            r_body = s.body_point_std_m**2 * np.eye(3)
            for name, point in track.body_points_ned_m.items():
                channel = st.body.get(name)
                if channel is None:
                    if len(st.body) >= s.max_body_points:
                        outliers.append("body_point_limit")
                        continue
                    channel = Channel(self._body_config, self._body_engines)
                    st.body[name] = channel
                offset = pose.rotation.T @ (np.asarray(point) - pose.position_ned_m)
                if self._offer_or_start(channel, stamp, offset, r_body) is Fusion.OUTLIER:
                    outliers.append("body_point")
        return FilterUpdate(outcome, tuple(outliers))

    def _offer_or_start(
        self,
        channel: Channel,
        stamp_s: float,
        values: ArrayLike,
        r: FloatArray,
        rates_cov: FloatArray | None = None,
    ) -> Fusion:
        v = np.asarray(values, dtype=float)
        if not channel.initialised:
            rates = None if rates_cov is None else np.zeros_like(v)
            channel.initialise(stamp_s, v, r, rates, rates_cov)
            return Fusion.INITIALISED
        return channel.offer(stamp_s, v, channel.config.value_selector, r)

    def _position_noise(self, track: LocalTrack) -> FloatArray:
        if track.position_covariance_ned_m2 is None:
            return self.settings.position_std_m**2 * np.eye(3)
        # A floor keeps a degenerate (e.g. zero) reported covariance invertible.
        return np.asarray(
            track.position_covariance_ned_m2
        ) + self.settings.min_position_std_m**2 * np.eye(3)

    def _restart(self, keep_position: bool = False) -> None:
        if not keep_position:
            self._position.reset()
        self._heading.reset()
        self._tilt.reset()
        st = self._state
        st.heading_measured = False
        st.motion_heading_rad = None
        st.body.clear()

    # --- prediction ---

    def _pose_now(self, stamp_s: float) -> _Pose:
        times = np.array([stamp_s])
        x, _ = self._position.extrapolate(times)
        yaw = self._yaw_at(times, x[:, 3:6])
        return _Pose(x[0, :3], self._rotations(yaw)[0])

    def _rotations(self, yaw_rad: FloatArray) -> FloatArray:
        """FRD-to-NED rotations (K x 3 x 3) for each yaw, with the filtered roll and pitch:
        Rz(yaw) @ Ry(pitch) @ Rx(roll), as :func:`cinepilot.core.geometry.rpy_to_rotation`."""
        roll, pitch = self._tilt_now()
        tilt = np.asarray(rpy_to_rotation(roll, pitch, 0.0), dtype=float)
        c, s = np.cos(yaw_rad), np.sin(yaw_rad)
        rz = np.zeros((yaw_rad.shape[0], 3, 3))
        rz[:, 0, 0], rz[:, 0, 1], rz[:, 1, 0], rz[:, 1, 1] = c, -s, s, c
        rz[:, 2, 2] = 1.0
        return rz @ tilt

    def _tilt_now(self) -> tuple[float, float]:
        if not self._tilt.initialised:
            return 0.0, 0.0
        x, _ = self._tilt.mean()
        return float(wrap_angle(x[0])), float(wrap_angle(x[1]))

    def _yaw_at(self, times_s: FloatArray, velocities: FloatArray) -> FloatArray:
        st = self._state
        if self._heading.initialised:
            x, _ = self._heading.extrapolate(times_s)
            return np.asarray(wrap_angle(x[:, 0]), dtype=float).reshape(-1)
        held = 0.0 if st.motion_heading_rad is None else st.motion_heading_rad
        if st.heading_measured or st.motion_heading_rad is None:
            return np.full(times_s.shape[0], held)
        speed = np.hypot(velocities[:, 0], velocities[:, 1])
        moving = speed > self.settings.heading_from_velocity_min_speed_m_s
        return np.where(moving, np.arctan2(velocities[:, 1], velocities[:, 0]), held)

    def predict(self, times_s: ArrayLike, now_s: float) -> TargetPrediction:
        """Predicted target at each of ``times_s`` (seconds, the caller's clock).

        Positions/velocities are NED [m, m/s]; ``position_std_m`` is the per-axis standard
        deviation (K x 3), growing while the target coasts; ``stale`` and ``age_s`` are
        relative to ``now_s``. Body points: every configured point and every point the
        track carries, from the predicted pose.
        """
        if not self.initialised:
            raise EstimationError(f"target {self.target_id!r} has no detection yet")
        times = np.atleast_1d(np.asarray(times_s, dtype=float))
        if times.ndim != 1 or not np.all(np.isfinite(times)) or not math.isfinite(now_s):
            raise EstimationError("prediction times must be a finite 1-D list of seconds")
        x, p = self._position.extrapolate(times)
        positions = x[:, :3]
        velocities = x[:, 3:6]
        yaw = self._yaw_at(times, velocities)
        rotations = self._rotations(yaw)
        offsets: dict[str, FloatArray] = {
            name: np.asarray(offset, dtype=float)
            for name, offset in self.settings.body_points_for(self.target_id).items()
        }
        for name, channel in self._state.body.items():
            offsets[name] = channel.mean()[0]
        body = {
            name: positions + np.einsum("kij,j->ki", rotations, offset)
            for name, offset in offsets.items()
        }
        age = self.age_s(now_s)
        return TargetPrediction(
            target_id=self.target_id,
            times_s=times,
            positions_ned_m=positions,
            velocities_ned_m_s=velocities,
            heading_rad=yaw,
            body_points_ned_m=body,
            position_std_m=np.sqrt(np.maximum(np.diagonal(p[:, :3, :3], axis1=1, axis2=2), 0.0)),
            stale=age > self.settings.stale_after_s,
            age_s=age,
        )
