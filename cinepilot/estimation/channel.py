"""One Kalman channel: a quantity of a target (position, heading, tilt, a body point).

Pure: every call carries its timestamp, nothing reads a clock, nothing logs. The algebra of
every predict and update is filterpy's ``KalmanFilter`` (Joseph-form covariance update);
a :class:`Channel` adds what a tracker of walking people needs around it:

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
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from enum import Enum

import numpy as np
from filterpy.kalman import KalmanFilter
from numpy.typing import ArrayLike

from cinepilot.core.geometry import FloatArray, wrap_angle
from cinepilot.estimation.chi2 import chi2_quantile
from cinepilot.estimation.types import EstimationError


class Fusion(str, Enum):
    """What a filter did with a detection; the ``value`` is a counter key."""

    INITIALISED = "initialised"  # first detection, or first after the track went stale
    FUSED = "fused"
    OUTLIER = "outlier"  # outside the gate, kept as a re-acquisition candidate
    REACQUIRED = "reacquired"  # consistent candidates restarted the filter


class Kind(Enum):
    CONSTANT_VELOCITY = "cv"  # state [values, rates]
    RANDOM_WALK = "rw"  # state [values]


@dataclass(frozen=True)
class Candidate:
    stamp_s: float
    values: FloatArray
    covariance: FloatArray


@dataclass
class ChannelState:
    """Everything that evolves; copied for out-of-order re-filtering."""

    stamp_s: float
    xs: FloatArray  # (modes, n) state of every mode
    ps: FloatArray  # (modes, n, n)
    mu: FloatArray  # (modes,) mode probabilities
    candidates: tuple[Candidate, ...] = ()

    def copy(self) -> ChannelState:
        return ChannelState(
            self.stamp_s, self.xs.copy(), self.ps.copy(), self.mu.copy(), self.candidates
        )


@dataclass(frozen=True)
class ChannelConfig:
    axes: int
    kind: Kind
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
            if self.kind is Kind.CONSTANT_VELOCITY:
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
        return 2 * self.axes if self.kind is Kind.CONSTANT_VELOCITY else self.axes

    @property
    def modes(self) -> int:
        return len(self.psd_per_mode)


class Channel:
    """A gated IMM over identical linear models (one mode: a plain Kalman filter).

    The filterpy ``KalmanFilter`` objects are computation engines: the channel's state is
    loaded into them for each predict/update and read back, so copying a channel for
    re-filtering copies a few arrays, not the engines.
    """

    def __init__(self, config: ChannelConfig, engines: list[KalmanFilter] | None = None) -> None:
        self.config = config
        self._engines = engines or [
            KalmanFilter(dim_x=config.n, dim_z=config.axes) for _ in range(config.modes)
        ]
        self.state: ChannelState | None = None

    @property
    def initialised(self) -> bool:
        return self.state is not None

    def copy(self) -> Channel:
        other = Channel(self.config, self._engines)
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
        if cfg.kind is Kind.CONSTANT_VELOCITY:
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
        self.state = ChannelState(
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
            Candidate(stamp_s, values.copy(), cov.copy()),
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
        self, candidates: Sequence[Candidate]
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
        if cfg.kind is Kind.CONSTANT_VELOCITY:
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
        if cfg.kind is Kind.RANDOM_WALK:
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

    def _require(self) -> ChannelState:
        if self.state is None:
            raise EstimationError("channel used before initialisation")
        return self.state
