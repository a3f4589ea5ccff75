"""Per-target Kalman filter: position, velocity, heading, tilt and body points.

Pure: every call carries its timestamp, nothing reads a clock, nothing logs. The algebra of
every predict and update is filterpy's ``KalmanFilter`` (Joseph-form covariance update);
this module adds what a tracker of walking people needs around it:

- *Two-mode IMM on position and heading.* Two constant-velocity models that differ only in
  process noise (walk / manoeuvre) are mixed as an interacting multiple model (Bar-Shalom,
  Li, Kirubarajan 2001, sec. 11.6). The calm mode gives smooth 1.5 s predictions while
  walking straight, the agile one follows turns; both share the transition matrix, so the
  mixture's prediction over the MPC horizon is exact in the mean. Mode-switch probabilities
  are computed from mean mode durations for the actual time step, because measurement
  intervals vary (late frames, gaps).
- *Mahalanobis gating.* A detection is fused when its squared Mahalanobis distance under
  at least one mode is below the chi-square quantile of ``gate_probability`` (the most
  permissive mode gates, so a real manoeuvre is not mistaken for an outlier).
- *Re-acquisition.* A gated-out detection is kept as a candidate. When the last
  ``reacquire_detections`` candidates, all within ``reacquire_window_s``, fit one
  constant-velocity (or constant, for random-walk quantities) trajectory to within the
  tolerance, the target really moved: the channel restarts from a least-squares fit of the
  candidates, with that fit's covariance. A lone jump is never believed; an accepted
  detection in between clears the candidates.
- *Coasting.* Without detections the state is only predicted, and its covariance grows
  with the process noise; the gate widens accordingly, so a target reappearing near its
  coasted prediction is re-captured normally.
- *Angles* (heading, roll, pitch) are kept unwrapped inside the filter so that the modes
  always agree on the branch; innovations are wrapped to [-pi, pi) and outputs wrapped.

Heading when a track carries none: the direction of the filtered horizontal velocity above
``heading_from_velocity_min_speed_m_s``, held when slower. Body points: offsets in the
target's FRD frame (rotation from heading, roll and pitch), from the configuration, or
filtered as random walks when the track carries the points. The frame of those offsets is
the heading estimate, so when the heading (re)starts the offsets are re-measured.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from enum import Enum

import numpy as np
from filterpy.kalman import KalmanFilter
from numpy.typing import ArrayLike

from cinepilot.core.geometry import FloatArray, rpy_to_rotation, wrap_angle
from cinepilot.estimation.settings import TrackerSettings
from cinepilot.estimation.tracks import LocalTrack, RejectReason, TrackError
from cinepilot.estimation.types import TargetPrediction


class EstimationError(ValueError):
    """A filter was asked something it cannot answer (e.g. predict before any detection)."""


class Fusion(str, Enum):
    """What a filter did with a detection; the ``value`` is a counter key."""

    INITIALISED = "initialised"  # first detection, or first after the track went stale
    FUSED = "fused"
    OUTLIER = "outlier"  # outside the gate, kept as a re-acquisition candidate
    REACQUIRED = "reacquired"  # consistent candidates restarted the filter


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


# --------------------------------------------------------------------------- chi-square


def chi2_cdf(x: float, dof: int) -> float:
    """Chi-square cumulative distribution for an integer number of degrees of freedom.

    Closed forms (no scipy): the regularised lower incomplete gamma P(k/2, x/2) starts from
    P(1, y) = 1 - exp(-y) or P(1/2, y) = erf(sqrt(y)) and climbs with
    P(a + 1, y) = P(a, y) - y^a exp(-y) / Gamma(a + 1).
    """
    if dof < 1:
        raise EstimationError(f"chi-square needs dof >= 1, got {dof}")
    if x <= 0.0:
        return 0.0
    y = 0.5 * x
    if dof % 2 == 0:
        a, p = 1.0, 1.0 - math.exp(-y)
    else:
        a, p = 0.5, math.erf(math.sqrt(y))
    while a < 0.5 * dof:
        p -= math.exp(a * math.log(y) - y - math.lgamma(a + 1.0))
        a += 1.0
    return min(max(p, 0.0), 1.0)


@functools.lru_cache(maxsize=64)
def chi2_quantile(probability: float, dof: int) -> float:
    """The x with ``chi2_cdf(x, dof) == probability`` (bisection to 1e-10 relative)."""
    if not 0.0 < probability < 1.0:
        raise EstimationError(f"probability must be in (0, 1), got {probability}")
    lo, hi = 0.0, 10.0 * dof + 100.0
    while chi2_cdf(hi, dof) < probability:
        hi *= 2.0
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if chi2_cdf(mid, dof) < probability:
            lo = mid
        else:
            hi = mid
        if hi - lo < 1e-10 * hi:
            break
    return 0.5 * (lo + hi)


# ----------------------------------------------------------------------------- channel


class _Kind(Enum):
    CONSTANT_VELOCITY = "cv"  # state [values, rates]
    RANDOM_WALK = "rw"  # state [values]


@dataclass(frozen=True)
class _Candidate:
    stamp_s: float
    values: FloatArray
    covariance: FloatArray


@dataclass
class _ChannelState:
    """Everything that evolves; copied for out-of-order re-filtering."""

    stamp_s: float
    xs: FloatArray  # (modes, n) state of every mode
    ps: FloatArray  # (modes, n, n)
    mu: FloatArray  # (modes,) mode probabilities
    candidates: tuple[_Candidate, ...] = ()

    def copy(self) -> _ChannelState:
        return _ChannelState(
            self.stamp_s, self.xs.copy(), self.ps.copy(), self.mu.copy(), self.candidates
        )


@dataclass(frozen=True)
class _ChannelConfig:
    axes: int
    kind: _Kind
    psd_per_mode: tuple[FloatArray, ...]  # per mode, per axis: acceleration (cv) or rate (rw) PSD
    mean_durations_s: tuple[float, ...]  # per mode
    angular: bool
    gate_probability: float
    reacquire_detections: int
    reacquire_window_s: float
    reacquire_tolerance: float
    max_rate: float = math.inf  # re-acquisition refuses fits faster than this
    # Derived in __post_init__: F = f_identity + dt f_rate; Q = dt^3/3 q3 + dt^2/2 q2 + dt q1.
    f_identity: FloatArray = field(init=False, repr=False, compare=False)
    f_rate: FloatArray = field(init=False, repr=False, compare=False)
    q_terms: tuple[tuple[FloatArray, FloatArray, FloatArray], ...] = field(
        init=False, repr=False, compare=False
    )
    value_selector: FloatArray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        a, n = self.axes, self.n
        f_rate = np.zeros((n, n))
        terms = []
        for q in self.psd_per_mode:
            q3, q2, q1 = np.zeros((n, n)), np.zeros((n, n)), np.zeros((n, n))
            if self.kind is _Kind.CONSTANT_VELOCITY:
                f_rate[:a, a:] = np.eye(a)
                q3[:a, :a] = np.diag(q)
                q2[:a, a:] = q2[a:, :a] = np.diag(q)
                q1[a:, a:] = np.diag(q)
            else:
                q1[:, :] = np.diag(q)
            terms.append((q3, q2, q1))
        object.__setattr__(self, "f_identity", np.eye(n))
        object.__setattr__(self, "f_rate", f_rate)
        object.__setattr__(self, "q_terms", tuple(terms))
        object.__setattr__(self, "value_selector", np.eye(a, n))

    @property
    def n(self) -> int:
        return 2 * self.axes if self.kind is _Kind.CONSTANT_VELOCITY else self.axes

    @property
    def modes(self) -> int:
        return len(self.psd_per_mode)


class _Channel:
    """A gated IMM over identical linear models (one mode: a plain Kalman filter).

    The filterpy ``KalmanFilter`` objects are computation engines: the channel's state is
    loaded into them for each predict/update and read back, so copying a channel for
    re-filtering copies a few arrays, not the engines.
    """

    def __init__(self, config: _ChannelConfig, engines: list[KalmanFilter] | None = None) -> None:
        self.config = config
        self._engines = engines or [
            KalmanFilter(dim_x=config.n, dim_z=config.axes) for _ in range(config.modes)
        ]
        self.state: _ChannelState | None = None

    @property
    def initialised(self) -> bool:
        return self.state is not None

    def copy(self) -> _Channel:
        other = _Channel(self.config, self._engines)
        other.state = None if self.state is None else self.state.copy()
        return other

    def reset(self) -> None:
        self.state = None

    # --- model ---

    def transition(self, dt_s: float) -> tuple[FloatArray, list[FloatArray]]:
        """F(dt) and each mode's Q(dt). For dt < 0 (looking back) Q uses |dt|: the
        uncertainty of a past state given a later one is never smaller."""
        cfg = self.config
        span = abs(dt_s)
        f = cfg.f_identity + dt_s * cfg.f_rate
        # Continuous white-noise acceleration (cv) or rate (rw), exactly discretised:
        # splitting an interval gives the same Q, so irregular measurement times agree.
        qs = [span**3 / 3.0 * q3 + span**2 / 2.0 * q2 + span * q1 for q3, q2, q1 in cfg.q_terms]
        return f, qs

    def _mode_transition(self, dt_s: float) -> FloatArray:
        # Row i: probabilities of going from mode i to each mode within dt (a continuous-time
        # Markov chain left at rate 1/duration, its exits split evenly among other modes).
        m = self.config.modes
        pi = np.zeros((m, m))
        for i, duration in enumerate(self.config.mean_durations_s):
            stay = math.exp(-dt_s / duration)
            pi[i, :] = (1.0 - stay) / (m - 1)
            pi[i, i] = stay
        return pi

    # --- state ---

    def initialise(
        self,
        stamp_s: float,
        values: ArrayLike,
        values_cov: ArrayLike,
        rates: ArrayLike | None = None,
        rates_cov: ArrayLike | None = None,
        cross_cov: ArrayLike | None = None,
    ) -> None:
        cfg = self.config
        a = cfg.axes
        x = np.zeros(cfg.n)
        p = np.zeros((cfg.n, cfg.n))
        x[:a] = np.asarray(values, dtype=float).reshape(a)
        if cfg.angular:
            x[:a] = wrap_angle(x[:a])
        p[:a, :a] = np.asarray(values_cov, dtype=float).reshape(a, a)
        if cfg.kind is _Kind.CONSTANT_VELOCITY:
            if rates is not None:
                x[a:] = np.asarray(rates, dtype=float).reshape(a)
            if rates_cov is None:
                raise EstimationError(
                    "a constant-velocity channel needs an initial rate covariance"
                )
            p[a:, a:] = np.asarray(rates_cov, dtype=float).reshape(a, a)
            if cross_cov is not None:
                p[:a, a:] = np.asarray(cross_cov, dtype=float).reshape(a, a)
                p[a:, :a] = p[:a, a:].T
        m = cfg.modes
        if m == 1:
            mu = np.ones(1)
        else:
            # Stationary distribution of the mode chain: time spent in each mode.
            durations = np.asarray(cfg.mean_durations_s)
            mu = durations / durations.sum()
        self.state = _ChannelState(
            stamp_s, np.tile(x, (m, 1)), np.tile(p, (m, 1, 1)), mu, candidates=()
        )

    def mean(self) -> tuple[FloatArray, FloatArray]:
        """Mixture mean and covariance at the channel's stamp."""
        st = self._require()
        x = st.mu @ st.xs
        d = st.xs - x
        p = np.einsum("m,mij->ij", st.mu, st.ps) + np.einsum("m,mi,mj->ij", st.mu, d, d)
        return x, p

    def advance(self, stamp_s: float) -> None:
        """Predict forward to ``stamp_s`` (IMM interaction, then each mode's predict)."""
        st = self._require()
        dt = stamp_s - st.stamp_s
        if dt <= 0.0:
            return
        f, qs = self.transition(dt)
        m = self.config.modes
        if m > 1:
            pi = self._mode_transition(dt)
            c = st.mu @ pi
            omega = pi * st.mu[:, None] / c[None, :]  # omega[i, j] = P(was i | now j)
            mixed_x = omega.T @ st.xs
            mixed_p = np.empty_like(st.ps)
            for j in range(m):
                d = st.xs - mixed_x[j]
                mixed_p[j] = np.einsum("i,ikl->kl", omega[:, j], st.ps) + np.einsum(
                    "i,ik,il->kl", omega[:, j], d, d
                )
            st.mu = c
        else:
            mixed_x, mixed_p = st.xs, st.ps
        for j, kf in enumerate(self._engines):
            kf.x = mixed_x[j].copy()
            kf.P = mixed_p[j].copy()
            kf.predict(F=f, Q=qs[j])
            st.xs[j] = kf.x
            st.ps[j] = kf.P
        st.stamp_s = stamp_s

    def offer(self, stamp_s: float, z: ArrayLike, h: FloatArray, r: FloatArray) -> Fusion:
        """Gate a measurement ``z = h x + noise(r)`` taken at ``stamp_s``; fuse or hold it.

        The first ``axes`` rows of ``h`` must select the values (re-acquisition fits them).
        """
        cfg = self.config
        st = self._require()
        self.advance(stamp_s)
        z = np.asarray(z, dtype=float)
        gate = chi2_quantile(cfg.gate_probability, z.shape[0])
        innovations, d2, log_lik = [], [], []
        for j in range(cfg.modes):
            y = z - h @ st.xs[j]
            if cfg.angular:
                y[: cfg.axes] = wrap_angle(y[: cfg.axes])
            s = h @ st.ps[j] @ h.T + r
            sign, logdet = np.linalg.slogdet(s)
            if sign <= 0.0:
                raise EstimationError("innovation covariance is not positive definite")
            dist = float(y @ np.linalg.solve(s, y))
            innovations.append(y)
            d2.append(dist)
            log_lik.append(-0.5 * (dist + logdet + z.shape[0] * math.log(2.0 * math.pi)))
        if min(d2) > gate:
            return self._hold(stamp_s, z[: cfg.axes], r[: cfg.axes, : cfg.axes])
        for j, kf in enumerate(self._engines):
            kf.x = st.xs[j].copy()
            kf.P = st.ps[j].copy()
            # The measurement on the mode's own branch, so filterpy's z - Hx is wrapped.
            kf.update(h @ st.xs[j] + innovations[j], R=r, H=h)
            st.xs[j] = kf.x
            st.ps[j] = kf.P
        if cfg.modes > 1:
            ll = np.asarray(log_lik)
            weights = st.mu * np.exp(ll - ll.max())
            st.mu = weights / weights.sum()
        st.candidates = ()
        self._recentre()
        return Fusion.FUSED

    def extrapolate(self, times_s: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Mixture mean (K x n) and covariance (K x n x n) at each time, without mutating.

        The modes share F, so the mixture mean is F x and the covariance F P F^T plus the
        probability-weighted Q: exact for the mixture if no mode switch happens in between.
        """
        st = self._require()
        x, p = self.mean()
        k = times_s.shape[0]
        means = np.empty((k, self.config.n))
        covs = np.empty((k, self.config.n, self.config.n))
        for i, t in enumerate(times_s):
            f, qs = self.transition(float(t) - st.stamp_s)
            q = np.einsum("m,mij->ij", st.mu, np.asarray(qs))
            means[i] = f @ x
            covs[i] = f @ p @ f.T + q
        return means, covs

    # --- re-acquisition ---

    def _hold(self, stamp_s: float, values: FloatArray, cov: FloatArray) -> Fusion:
        cfg = self.config
        st = self._require()
        recent = (
            *(c for c in st.candidates if stamp_s - c.stamp_s <= cfg.reacquire_window_s),
            _Candidate(stamp_s, values.copy(), cov.copy()),
        )
        st.candidates = recent[-cfg.reacquire_detections :]
        if len(st.candidates) < cfg.reacquire_detections:
            return Fusion.OUTLIER
        fit = self._fit(st.candidates)
        if fit is None:
            return Fusion.OUTLIER
        self.initialise(stamp_s, *fit)
        return Fusion.REACQUIRED

    def _fit(
        self, candidates: Sequence[_Candidate]
    ) -> (
        tuple[FloatArray, FloatArray, FloatArray | None, FloatArray | None, FloatArray | None]
        | None
    ):
        """Least-squares trajectory through the candidates, or None if they disagree."""
        cfg = self.config
        last = candidates[-1]
        t = np.array([c.stamp_s - last.stamp_s for c in candidates])
        v = np.array([c.values for c in candidates])
        if cfg.angular:
            v = np.unwrap(v, axis=0)
        if cfg.kind is _Kind.CONSTANT_VELOCITY:
            design = np.column_stack([np.ones_like(t), t])
        else:
            design = np.ones((t.shape[0], 1))
        coef, *_ = np.linalg.lstsq(design, v, rcond=None)
        residuals = np.linalg.norm(v - design @ coef, axis=1)
        if float(residuals.max()) > cfg.reacquire_tolerance:
            return None
        # Parameter covariance of the fit with the last candidate's noise on every sample.
        m = np.linalg.inv(design.T @ design)
        r = last.covariance
        values = coef[0]
        if cfg.kind is _Kind.RANDOM_WALK:
            return values, m[0, 0] * r, None, None, None
        rates = coef[1]
        if float(np.linalg.norm(rates)) > cfg.max_rate:
            return None
        return values, m[0, 0] * r, rates, m[1, 1] * r, m[0, 1] * r

    def _recentre(self) -> None:
        # Keep unwrapped angles near [-pi, pi): shift every mode by the same 2 pi multiple.
        if not self.config.angular:
            return
        st = self._require()
        a = self.config.axes
        turns = np.round((st.mu @ st.xs)[:a] / (2.0 * math.pi))
        st.xs[:, :a] -= 2.0 * math.pi * turns

    def _require(self) -> _ChannelState:
        if self.state is None:
            raise EstimationError("channel used before initialisation")
        return self.state


# ----------------------------------------------------------------------- target filter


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
    body: dict[str, _Channel] = field(default_factory=dict)


class TargetFilter:
    """Filter of one target. Feed it :class:`LocalTrack` (from
    :func:`~cinepilot.estimation.tracks.localise_track`) in timestamp order.

    Times are seconds on the caller's clock; positions NED metres; angles radians.
    """

    def __init__(self, target_id: str, settings: TrackerSettings) -> None:
        self.target_id = target_id
        self.settings = settings
        s = settings
        walk_and_turn = (s.walk_mean_duration_s, s.manoeuvre_mean_duration_s)
        self._position = _Channel(
            self._config(
                3,
                _Kind.CONSTANT_VELOCITY,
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
        self._heading = _Channel(
            self._config(
                1,
                _Kind.CONSTANT_VELOCITY,
                ([s.steady_yaw_accel_psd_rad2_s3], [s.turning_yaw_accel_psd_rad2_s3]),
                walk_and_turn,
                angular=True,
                tolerance=s.reacquire_tolerance_rad,
            )
        )
        self._tilt = _Channel(
            self._config(
                2,
                _Kind.RANDOM_WALK,
                ([s.tilt_psd_rad2_s] * 2,),
                (math.inf,),
                angular=True,
                tolerance=s.reacquire_tolerance_rad,
            )
        )
        self._body_config = self._config(
            3,
            _Kind.RANDOM_WALK,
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
        kind: _Kind,
        psds: tuple[list[float], ...],
        durations_s: tuple[float, ...],
        *,
        angular: bool,
        tolerance: float,
        max_rate: float = math.inf,
    ) -> _ChannelConfig:
        s = self.settings
        return _ChannelConfig(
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
        """Fuse one detection. Raises :class:`TrackError` (out_of_order / duplicate / id)
        when it is not newer than the last one processed: re-ordering is the caller's job
        (see :class:`cinepilot.estimation.tracker.TargetTracker`)."""
        s = self.settings
        st = self._state
        if track.target_id != self.target_id:
            raise TrackError(
                RejectReason.ID, f"track of {track.target_id!r} fed to {self.target_id!r}"
            )
        if st.last_stamp_s is not None and track.stamp_s <= st.last_stamp_s:
            reason = (
                RejectReason.DUPLICATE
                if track.stamp_s == st.last_stamp_s
                else RejectReason.OUT_OF_ORDER
            )
            raise TrackError(reason, f"stamp {track.stamp_s} is not after {st.last_stamp_s}")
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
                    channel = _Channel(self._body_config, self._body_engines)
                    st.body[name] = channel
                offset = pose.rotation.T @ (np.asarray(point) - pose.position_ned_m)
                if self._offer_or_start(channel, stamp, offset, r_body) is Fusion.OUTLIER:
                    outliers.append("body_point")
        return FilterUpdate(outcome, tuple(outliers))

    def _offer_or_start(
        self,
        channel: _Channel,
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
