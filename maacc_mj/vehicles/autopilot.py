"""The Otter's low-level controller: a commanded world velocity → two propeller thrusts.

It runs every ``1/autopilot_rate`` seconds inside :meth:`maacc_mj.world.World.advance` (the
vehicle's per-step hook), under whatever coverage law set the velocity command. MuJoCo-free,
vectorised over the agents. Per agent, with ψ the heading, v the ground velocity, r the yaw
rate, v_d the commanded ground velocity and V̂_c the current as the boat estimates it:

1. **Current compensation.** The velocity through the water to ask for is
   w = v_d − V̂_c + K_i z, where z = ∫(v_d − v) dt is integrated only while the error is
   small (|v_d − v| < ``integral_band``) and the boat is within 20° of its heading command
   or holding it (no wind-up in turns), clamped to |K_i z| ≤ ``max_correction``. With ``current_feedforward`` V̂_c is
   the true current (a current estimate); without it, the integral alone takes it out.
2. **Guidance.** Heading command ψ_d = atan2(w), surge command u_d = |w| cos(ψ_d − ψ) ≥ 0
   (slow down while the bow is off the course). Below ``deadband`` the heading is held and
   the surge command is w's projection on the bow (either sign); a slow command more than
   100° behind the bow is met going astern (ψ_d = atan2(w) + π, u_d < 0) until it is less
   than 80° off the stern (hysteresis).
3. **Heading and speed loops.** r_d = sat(K_ψ ssa(ψ_d − ψ), r_max min(1, |w| / turn_speed))
   (slow commands turn the boat gently: no pirouettes for centimetres near a centroid);
   N = N_r r_d + N_rr' |r_d| r_d + K_r (r_d − r) (steady yaw damping as feed-forward);
   X = X_u u_d + K_u (u_d − u_r), u_r the surge speed through the water.
4. **Thrust allocation** with saturation, yaw first: the differential ΔT = N / (2 l) is
   limited to half the thrust range, then the common part X/2 to what is left inside
   [T_min, T_max] for both propellers: T_port = X/2 − ΔT, T_starboard = X/2 + ΔT (l the
   propellers' lever arm; z up, so more starboard thrust turns the bow to port).

**The current estimate** (:func:`observe_current`, every autopilot period, whatever
``current_feedforward`` says; the autopilot uses it with ``"estimated"``): the boat predicts its
velocity through the water ŵ = (û_r, v̂_r) from what it commands and measures — the thrusts
(shaft speeds), the gyro's yaw rate r — with the hull's surge/sway model
(m + X_u̇) u̇ = T_p + T_s − X_u u + (m + Y_v̇) v r + m x_g r²,
(m + Y_v̇) v̇ = −Y_v v − Y_cf(v, r) − (m + X_u̇) u r (damping implicit), and the current is
what the GNSS velocity shows beyond it: V̂_c ← V̂_c + α (v_GNSS − R(ψ) ŵ − V̂_c),
α = Δ/(τ + Δ) (a first-order low-pass, τ = ``current_filter``). GNSS velocity noise is the
``[localization] velocity_sigma``. Why not a disturbance observer on the full model: the
propellers and damping are what the boat knows best, a speed-through-water prediction needs
no tuning beyond τ, and what it misses (wind, unmodelled forces) lands in V̂_c, which the
feed-forward then cancels like a current.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

__all__ = ["AutopilotGains", "AutopilotHull", "AutopilotState", "CurrentObserver", "autopilot", "allocate",
           "observe_current", "ssa"]

_FORWARD_LIMIT = np.deg2rad(100.0)  # go astern when the command is more than this behind the bow ...
_ASTERN_LIMIT = np.deg2rad(80.0)    # ... and back ahead when it is less than this from the bow
_ALIGNED = np.deg2rad(20.0)         # integrate the velocity error only this close to the course


def ssa(angle: np.ndarray) -> np.ndarray:
    """Smallest signed angle, in [−π, π)."""
    return (np.asarray(angle) + np.pi) % (2 * np.pi) - np.pi


@dataclass(frozen=True)
class AutopilotGains:
    heading_gain: float = 1.0       # K_ψ, 1/s
    max_yaw_rate: float = 0.3       # r_max, rad/s
    yaw_rate_gain: float = 150.0    # K_r, N m s
    surge_gain: float = 200.0       # K_u, N s/m
    integral_gain: float = 0.2      # K_i, 1/s
    integral_band: float = 0.5      # m/s
    max_correction: float = 0.5     # m/s
    deadband: float = 0.05          # m/s
    reverse_speed: float = 0.3      # m/s
    turn_speed: float = 0.3         # m/s: the yaw-rate limit scales with |w| / turn_speed below it
    current_feedforward: bool = True


@dataclass(frozen=True)
class AutopilotHull:
    """What the autopilot knows of the hull: feed-forward damping, lever arm, thrust range."""

    X_u: float      # N s/m
    N_r: float      # N m s
    N_rr: float     # N m s² (quadratic yaw damping including the cross-flow's pure-yaw part)
    lever: float    # m, propellers' distance from the centre line
    T_max: float    # N
    T_min: float    # N (negative)


@dataclass
class AutopilotState:
    """Per-agent memory (views into MuJoCo's ``userdata``, so snapshots carry it)."""

    integral: np.ndarray   # (n,) complex: ∫(v_d − v) dt, m (x + iy)
    held: np.ndarray       # (n,) last heading command, rad
    astern: np.ndarray     # (n,) 1.0 while going astern, else 0.0


@dataclass(frozen=True)
class CurrentObserver:
    """The current estimator's hull model and filter (module docstring)."""

    M11: float           # m + X_u̇, kg
    M22: float           # m + Y_v̇, kg
    mxg: float           # m x_g, kg m
    X_u: float           # N s/m
    Y_v: float           # N s/m
    tau: float = 2.0     # s, the low-pass time constant
    velocity_sigma: float = 0.0  # m/s per axis, GNSS velocity noise
    seed: int = 0


def observe_current(obs: CurrentObserver, dt: float, k: int, rot: np.ndarray, v: np.ndarray, r: np.ndarray,
                    thrust: np.ndarray, w_hat: np.ndarray, c_hat: np.ndarray, hull: Any) -> None:
    """One estimator period (tick ``k``): update the predicted water velocity ``w_hat`` (body,
    complex u + iv) and the current estimate ``c_hat`` (world, complex), in place. ``v`` the
    true ground velocity (noise is added here, seeded by (seed, k)), ``thrust`` (n,) T_p + T_s,
    ``hull`` the :class:`~maacc_mj.vehicles.otter.OtterHull` (cross-flow drag)."""
    u_, s_ = w_hat.real.copy(), w_hat.imag.copy()
    Ycf, _ = hull.crossflow(s_, r)
    u_new = (u_ + dt / obs.M11 * (thrust + obs.M22 * s_ * r + obs.mxg * r * r)) / (1.0 + dt * obs.X_u / obs.M11)
    s_new = (s_ + dt / obs.M22 * (Ycf - obs.M11 * u_ * r)) / (1.0 + dt * obs.Y_v / obs.M22)
    w_hat[:] = u_new + 1j * s_new
    meas = v
    if obs.velocity_sigma > 0:
        z = np.random.default_rng((obs.seed, 21, k)).standard_normal((len(v), 2)) * obs.velocity_sigma
        meas = v + (z[:, 0] + 1j * z[:, 1])
    alpha = dt / (obs.tau + dt)
    c_hat += alpha * (meas - w_hat / rot - c_hat)


def allocate(X: np.ndarray, N: np.ndarray, hull: AutopilotHull) -> np.ndarray:
    """(n, 2) thrusts (port, starboard) giving surge force X and yaw moment N (z up) as closely
    as the limits allow, yaw first (see the module docstring)."""
    half_range = 0.5 * (hull.T_max - hull.T_min)
    dT = np.clip(N * (0.5 / hull.lever), -half_range, half_range)
    a = np.abs(dT)
    common = np.clip(0.5 * X, hull.T_min + a, hull.T_max - a)
    return np.stack([common - dT, common + dT], axis=-1)


def autopilot(g: AutopilotGains, hull: AutopilotHull, dt: float, psi: np.ndarray, rot: np.ndarray,
              v: np.ndarray, r: np.ndarray, v_d: np.ndarray, current: Any,
              state: AutopilotState) -> np.ndarray:
    """One autopilot period: thrust commands (n, 2) (port, starboard) in N; updates ``state``.

    Planar vectors are complex numbers x + iy: ``v`` and ``v_d`` (n,) the ground and the
    commanded velocities, ``current`` the current (one complex number or one per agent); ``psi`` (n,) the headings and
    ``rot`` = exp(−iψ) (world → body)."""
    cur = current if g.current_feedforward else 0.0
    err = v_d - v
    # 1. current compensation: the water-relative velocity to ask for, in the body frame
    w = (v_d - cur + g.integral_gain * state.integral) * rot
    speed = np.abs(w)
    off = np.angle(w)  # course − heading, in (−π, π]
    # 2. guidance: ahead, astern (with hysteresis) or hold the heading
    astern = (speed < g.reverse_speed) & (np.abs(off) > np.where(state.astern > 0, _ASTERN_LIMIT, _FORWARD_LIMIT))
    moving = speed >= g.deadband
    e_psi = np.where(moving, np.where(astern, off - np.copysign(np.pi, off), off), ssa(state.held - psi))
    state.held[:] = psi + e_psi
    along = w.real
    u_d = np.where(moving, np.where(astern, np.minimum(along, 0.0), np.maximum(speed * np.cos(e_psi), 0.0)), along)
    state.astern[:] = np.where(moving, astern, state.astern)
    if g.integral_gain > 0:  # no wind-up: only small errors, only on course (or holding)
        gate = (~moving | (np.abs(e_psi) < _ALIGNED)) & (np.abs(err) < g.integral_band)
        state.integral += np.where(gate, err * dt, 0.0)
        mag = np.abs(state.integral)
        state.integral *= np.minimum(1.0, (g.max_correction / g.integral_gain) / np.maximum(mag, 1e-300))
    # 3. heading (yaw-rate) and surge loops with damping feed-forward
    r_max = g.max_yaw_rate * np.minimum(1.0, speed / g.turn_speed) if g.turn_speed > 0 else g.max_yaw_rate
    r_d = np.clip(g.heading_gain * e_psi, -r_max, r_max)
    N = (hull.N_r + hull.N_rr * np.abs(r_d)) * r_d + g.yaw_rate_gain * (r_d - r)
    u_r = ((v - cur) * rot).real
    X = hull.X_u * u_d + g.surge_gain * (u_d - u_r)
    # 4. allocation with saturation
    return allocate(X, N, hull)
