"""Noisy sensing and state estimation: ``[localization]`` and ``[tracking]`` (docs/faults.md).

``[localization]``: each agent's own position (and velocity) comes from a GNSS-like sensor,
p̂_i = p_i + b_i + w_i, w_i ~ N(0, σ² I) white per control instant (b_i a ``sensor_bias``
fault). The agent acts on p̂_i and broadcasts it.

``[tracking]``: the targets are not known; they are seen. At ``rate`` Hz every live agent
within ``range`` of a target detects it with probability ``detection_probability`` and
measures its position z = q̄ + v, v ~ N(0, σ² I). One fused constant-velocity Kalman filter
per target (:class:`ConstantVelocityKF`) processes every detection; the risk density and its
∂tφ (SPEC §1) are built from the *estimated* positions and velocities, and a target is in
the density only once it has been detected.

The filter is the textbook one (Bar-Shalom, Li & Kirubarajan, *Estimation with Applications to
Tracking and Navigation*, 2001, §6.2 and §5.4): state x = (q̄_x, q̄_y, q̄̇_x, q̄̇_y),
continuous white-noise-acceleration model with power spectral density ``process_noise`` (q),

    F(Δ) = [[I, Δ I], [0, I]],   Q(Δ) = q [[Δ³/3 I, Δ²/2 I], [Δ²/2 I, Δ I]],

position measurements H = [I 0], R = σ² I, Joseph-form covariance update. It is a dozen lines
of NumPy, written here rather than taken from a library: the well-known Python one (filterpy)
has been unmaintained since 2018, and these few lines are easy to check against the book (the
tests check consistency by Monte Carlo NEES). A track starts at its first detections
(mean = their average, velocity 0, covariance diag(σ²/m, σ²/m, σ_v0², σ_v0²)) and is restarted
at the second detection instant by two-point differencing (:meth:`ConstantVelocityKF.two_point`),
so its velocity covariance is the measured one, not a guess.
"""
from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from .schema import ScenarioError, key, read_section

__all__ = ["LocalizationSpec", "TrackingSpec", "ConstantVelocityKF", "TargetTracker",
           "parse_localization", "parse_tracking", "check_tracking", "nees", "nees_bounds",
           "monte_carlo_nees"]


#: validated range of the noise keys: squares, covariances and Δ³ q products stay far from
#: overflow (above) and from a singular measurement covariance (below)
MAX_NOISE = 1e9
MIN_SIGMA = 1e-6


@dataclass(frozen=True)
class LocalizationSpec:
    """``[localization]``: the agents' own-position sensor."""

    sigma: float = key("number", 0.0, nonneg=True, maximum=MAX_NOISE, doc="m, std of the position noise per axis")
    velocity_sigma: float = key("number", 0.0, nonneg=True, maximum=MAX_NOISE,
                                doc="m/s, std of the velocity noise per axis")


@dataclass(frozen=True)
class TrackingSpec:
    """``[tracking]``: noisy detections of the targets and the Kalman filter tracking them."""

    sigma: float = key("number", 0.05, positive=True, maximum=MAX_NOISE, smallest=MIN_SIGMA,
                       doc="m, std of a position measurement per axis")
    range: float | None = key("number_or_none", None, positive=True, doc="m, detection range; none = unlimited")
    detection_probability: float = key("number", 1.0, positive=True)
    rate: float = key("number", 1.0, positive=True, doc="Hz, measurement instants")
    process_noise: float = key("number", 1e-6, nonneg=True, maximum=MAX_NOISE, doc="m²/s³, white-acceleration PSD q")
    initial_velocity_sigma: float = key("number", 0.05, positive=True, maximum=MAX_NOISE, smallest=MIN_SIGMA,
                                        doc="m/s, std of a new track's velocity")
    consistency_runs: int = key("integer", 0, nonneg=True,  # its cost: maacc_mj.budget (sim.max_time)
                                doc="Monte Carlo replays of the filter for its NEES test (0: none)")


def parse_localization(source: str, raw: Mapping[str, Any]) -> LocalizationSpec | None:
    return read_section(source, raw, "localization", LocalizationSpec, optional=True)


def parse_tracking(source: str, raw: Mapping[str, Any]) -> TrackingSpec | None:
    spec = read_section(source, raw, "tracking", TrackingSpec, optional=True)
    if spec is not None and spec.detection_probability > 1.0:
        raise ScenarioError(source, "tracking.detection_probability",
                            f"is a probability, must be in (0, 1], got {spec.detection_probability}")
    return spec


def check_tracking(source: str, parts: Mapping[str, Any]) -> None:
    """Across sections: there is something to track."""
    if not parts["targets"]:
        raise ScenarioError(source, "tracking", "there are no [[targets]] to track")


# --------------------------------------------------------------------------- the filter

def cv_transition(dt: float) -> np.ndarray:
    F = np.eye(4)
    F[0, 2] = F[1, 3] = dt
    return F


def cv_process_noise(dt: float, q: float) -> np.ndarray:
    """Q(Δ) of the continuous white-noise-acceleration model (Bar-Shalom et al. 6.2.2-12)."""
    Q = np.zeros((4, 4))
    a, b, c = dt ** 3 / 3.0, dt ** 2 / 2.0, dt
    Q[0, 0] = Q[1, 1] = a
    Q[0, 2] = Q[2, 0] = Q[1, 3] = Q[3, 1] = b
    Q[2, 2] = Q[3, 3] = c
    return q * Q


_H = np.hstack([np.eye(2), np.zeros((2, 2))])


def _two_point_q(d: float, q: float) -> np.ndarray:
    """The process noise's share in a two-point start: the velocity estimate (z2 − z1)/d
    averages the true velocity over [t1, t2], which differs from the end velocity by
    ∫ a dt / d terms; to first order Q(d)'s velocity-velocity part over 3 (white acceleration)."""
    Q = np.zeros((4, 4))
    Q[2, 2] = Q[3, 3] = q * d / 3.0
    return Q


@dataclass
class ConstantVelocityKF:
    """One target's track: mean ``x`` (4,), covariance ``P`` (4, 4) at time ``t``."""

    x: np.ndarray
    P: np.ndarray
    t: float
    q: float

    @classmethod
    def start(cls, z: np.ndarray, sigma: float, v_sigma: float, t: float, q: float) -> "ConstantVelocityKF":
        """A new track from m simultaneous position measurements z (m, 2)."""
        z = np.atleast_2d(np.asarray(z, float))
        m = len(z)
        x = np.concatenate([z.mean(axis=0), [0.0, 0.0]])
        P = np.diag([sigma ** 2 / m, sigma ** 2 / m, v_sigma ** 2, v_sigma ** 2])
        return cls(x, P, float(t), float(q))

    @classmethod
    def two_point(cls, z1: np.ndarray, r1: float, t1: float, z2: np.ndarray, r2: float, t2: float,
                  q: float) -> "ConstantVelocityKF":
        """Two-point differencing start (Bar-Shalom et al. 5.5.3): position z2, velocity
        (z2 − z1)/Δ with their exact covariance from the measurement variances r1, r2 (per
        axis); consistent for a constant-velocity target (q's contribution over Δ added)."""
        d = float(t2 - t1)
        x = np.concatenate([z2, (np.asarray(z2) - np.asarray(z1)) / d])
        P = np.zeros((4, 4))
        P[0, 0] = P[1, 1] = r2
        P[0, 2] = P[2, 0] = P[1, 3] = P[3, 1] = r2 / d
        P[2, 2] = P[3, 3] = (r1 + r2) / d ** 2
        return cls(x, P + _two_point_q(d, q), float(t2), float(q))

    def predicted(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """Mean and covariance predicted to ``t`` ≥ the track's time (no state change)."""
        dt = float(t) - self.t
        if dt <= 0.0:
            return self.x.copy(), self.P.copy()
        F = cv_transition(dt)
        return F @ self.x, F @ self.P @ F.T + cv_process_noise(dt, self.q)

    def predict(self, t: float) -> None:
        self.x, self.P = self.predicted(t)
        self.t = max(self.t, float(t))

    def update(self, z: np.ndarray, sigma: float) -> None:
        """One position measurement z (2,) with noise σ² I (Joseph form)."""
        R = sigma ** 2 * np.eye(2)
        S = _H @ self.P @ _H.T + R
        K = np.linalg.solve(S, _H @ self.P).T   # P Hᵀ S⁻¹ (S symmetric)
        self.x = self.x + K @ (np.asarray(z, float) - _H @ self.x)
        IKH = np.eye(4) - K @ _H
        self.P = IKH @ self.P @ IKH.T + K @ R @ K.T
        self.P = 0.5 * (self.P + self.P.T)


def nees(x_true: np.ndarray, x: np.ndarray, P: np.ndarray) -> float:
    """Normalized estimation error squared (x − x̂)ᵀ P⁻¹ (x − x̂)."""
    e = np.asarray(x_true, float) - x
    return float(e @ np.linalg.solve(P, e))


def nees_bounds(dof: int, samples: int, confidence: float = 0.95) -> tuple[float, float]:
    """Two-sided ``confidence`` interval of the average of ``samples`` NEES values of a
    consistent filter with ``dof`` degrees of freedom: χ²(samples·dof) / samples."""
    from scipy.stats import chi2

    a = (1.0 - confidence) / 2.0
    k = samples * dof
    return float(chi2.ppf(a, k) / samples), float(chi2.ppf(1.0 - a, k) / samples)


class TargetTracker:
    """Detections at ``rate`` Hz and one :class:`ConstantVelocityKF` per target.

    Random numbers: ``rng_detect`` draws (n, L) uniforms and ``rng_noise`` (n, L, 2) normals at
    every measurement instant, whether or not a pair is in range, so the streams do not depend
    on where the agents are.
    """

    def __init__(self, spec: TrackingSpec, n_agents: int, n_targets: int,
                 rng_detect: np.random.Generator, rng_noise: np.random.Generator):
        self.spec, self.n, self.L = spec, n_agents, n_targets
        self.rng_detect, self.rng_noise = rng_detect, rng_noise
        self.tracks: list[ConstantVelocityKF | None] = [None] * n_targets
        self._first: list[tuple[np.ndarray, float, float] | None] = [None] * n_targets
        self._m = 0  # next measurement instant index: t_m = m / rate

    def measure_until(self, t: float, agent_positions: np.ndarray, alive: np.ndarray,
                      truth: Any) -> np.ndarray:
        """Process every measurement instant t_m ≤ t (not yet processed). ``truth(t)`` gives
        the targets' true positions (L, 2). Returns the detections per target (L,) counted."""
        sp = self.spec
        counts = np.zeros(self.L, dtype=int)
        while self._m / sp.rate <= t + 1e-9:
            tm = self._m / sp.rate
            self._m += 1
            u = self.rng_detect.random(size=(self.n, self.L))
            w = self.rng_noise.standard_normal(size=(self.n, self.L, 2)) * sp.sigma
            q = np.asarray(truth(tm), float)
            seen = alive[:, None] & (u < sp.detection_probability)
            if sp.range is not None:
                d = np.linalg.norm(np.asarray(agent_positions)[:, None, :] - q[None, :, :], axis=-1)
                seen &= d <= sp.range
            for h in range(self.L):
                who = np.flatnonzero(seen[:, h])
                if who.size == 0:
                    continue
                counts[h] += who.size
                z = q[h][None, :] + w[who, h]
                tr = self.tracks[h]
                if tr is None:
                    self.tracks[h] = ConstantVelocityKF.start(z, sp.sigma, sp.initial_velocity_sigma, tm,
                                                              sp.process_noise)
                    self._first[h] = (z.mean(axis=0), sp.sigma ** 2 / len(z), tm)
                    continue
                first = self._first[h]
                if first is not None:   # second detection instant: two-point start
                    z1, r1, t1 = first
                    self._first[h] = None
                    self.tracks[h] = ConstantVelocityKF.two_point(z1, r1, t1, z.mean(axis=0), sp.sigma ** 2 / len(z),
                                                                  tm, sp.process_noise)
                    continue
                tr.predict(tm)
                for zz in z:
                    tr.update(zz, sp.sigma)
        return counts

    def estimates(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(tracked (L,) bool, positions (L, 2), velocities (L, 2), covariances (L, 4, 4)) at
        ``t``; NaN for targets not detected yet."""
        ok = np.zeros(self.L, dtype=bool)
        x = np.full((self.L, 4), np.nan)
        P = np.full((self.L, 4, 4), np.nan)
        for h, tr in enumerate(self.tracks):
            if tr is not None:
                ok[h] = True
                x[h], P[h] = tr.predicted(t)
        return ok, x[:, :2], x[:, 2:], P


def monte_carlo_nees(spec: TrackingSpec, truth: Any, t: np.ndarray, agent_positions: np.ndarray,
                     alive: np.ndarray, rngs: Any) -> dict[str, Any]:
    """The filter's consistency test of Bar-Shalom et al. §5.4.2: replay the detections and
    the filter ``len(rngs)`` times (fresh noise each, the agents where they were, rows ``t``)
    and average the NEES over the runs at every instant; for a consistent filter M·ε̄_k is
    χ²(M·4). ``truth(t)`` → (positions (L, 2), velocities (L, 2)); ``rngs`` is a sequence of
    (detect, noise) generator pairs. Returns the per-instant averages, the 95 % interval, the
    fraction of instants inside it and the time average."""
    M = len(rngs)
    L = len(truth(float(t[0]))[0])
    eps = np.full((M, len(t), L), np.nan)
    for m, (rd, rn) in enumerate(rngs):
        tr = TargetTracker(spec, agent_positions.shape[1], L, rd, rn)
        for k, tk in enumerate(t):
            tr.measure_until(float(tk), agent_positions[k], alive[k], lambda s: truth(s)[0])
            ok, ep, ev, P = tr.estimates(float(tk))
            qp, qv = truth(float(tk))
            for h in np.flatnonzero(ok):
                eps[m, k, h] = nees(np.concatenate([qp[h], qv[h]]), np.concatenate([ep[h], ev[h]]), P[h])
    full = np.all(np.isfinite(eps), axis=0)           # instants every replay has a track
    avg = np.where(full, np.nanmean(np.where(np.isfinite(eps), eps, 0.0), axis=0), np.nan)
    lo, hi = nees_bounds(4, M)
    inside = (avg >= lo) & (avg <= hi)
    n_ok = int(full.sum())
    return {"runs": M, "per_instant_anees": avg, "bounds_95": (lo, hi),
            "fraction_inside": float(inside[full].mean()) if n_ok else None,
            "anees_mean": float(np.mean(avg[full])) if n_ok else None, "instants": n_ok}
