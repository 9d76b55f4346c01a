"""What it costs an Otter to hold station at a point: the steady thrust against the current
and the wind there, and its power (MuJoCo-free; the map of docs/vehicles.md).

A boat at rest over ground at p sees the water at ν_r = −R(ψ)ᵀ V_c(p) and the air at
R(ψ)ᵀ W. Its hull forces there are the model's (surge X_u u_r, sway Y_v v_r and the cross-flow
drag, the Munk moment −(Y_v̇ − X_u̇) u_r v_r) plus the wind's (Fossen's C_X, C_Y, C_N). The
propellers give surge force and yaw moment but no sway force, so the boat must head where the
sway forces cancel: the headings ψ* where Y_hull + Y_wind = 0 (found on a 1° grid and
interpolated); among them the cheapest feasible one. There the thrusts are
T_p,s = X/2 ∓ N/(2 l) for the surge force X and moment N that cancel the rest, and the power is
the boats' thrust-energy rate |T_p u_r| + |T_s u_r| (W, the metric of ``boat_thrust_energy``:
zero in still water whatever the wind holds against, so the map shows the thrust too).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from ..environment import OTTER_WINDAGE, Windage, wind_force

__all__ = ["StationCost", "station_keeping", "station_map"]


@dataclass(frozen=True)
class StationCost:
    power: np.ndarray    # W, |T_p u_r| + |T_s u_r|; inf where the boat cannot hold station
    thrust: np.ndarray   # N, |T_p| + |T_s|
    heading: np.ndarray  # rad, the heading it holds


def station_keeping(current: np.ndarray, wind: np.ndarray, hull: Any = None, windage: Windage = OTTER_WINDAGE,
                    n_headings: int = 360) -> StationCost:
    """The cost of holding station in currents ``current`` (m, 2) and winds ``wind`` (m, 2) or (2,)."""
    if hull is None:  # the Otter's (through the registry: otter.py imports this module)
        from .base import get_vehicle

        hull = get_vehicle("otter").hull  # type: ignore[attr-defined]
    V = np.asarray(current, float) @ np.array([1.0, 1j])
    one_wind = np.ndim(wind) == 1  # the same wind everywhere: its force depends on the heading only
    W = np.asarray(wind, float) @ np.array([1.0, 1j])
    psi = 2 * np.pi * np.arange(n_headings) / n_headings
    e = np.exp(-1j * psi)[None, :]
    c = V[:, None] * e            # water velocity over the hull, body frame
    ur, vr = -c.real, -c.imag     # the hull's velocity through the water
    xs, k_strip = hull.strips  # the cross-flow drag at r = 0: every strip sees v_r (its moment cancels)
    Ycf = -k_strip * len(xs) * np.abs(vr) * vr
    a = hull.added_mass[1] - hull.added_mass[0]  # Y_v̇ − X_u̇
    fw = wind_force(windage, (np.atleast_1d(W)[:, None] if not one_wind else W) * e)
    X = -hull.X_u * ur + fw[..., 0]
    Y = -hull.Y_v * vr + Ycf + fw[..., 1]
    N = -a * ur * vr + fw[..., 2]
    Yn = np.roll(Y, -1, axis=1)
    root = (np.sign(Y) != np.sign(Yn)) | (Y == 0)
    f = np.where(root, Y / np.where(Y - Yn == 0, 1.0, Y - Yn), 0.0)
    f = np.clip(np.where(Y == 0, 0.0, f), 0.0, 1.0)

    def at_root(q: np.ndarray) -> np.ndarray:
        return q + f * (np.roll(q, -1, axis=1) - q)

    XT, NT, u = -at_root(X), -at_root(N), at_root(ur)
    Tp, Ts = 0.5 * XT - NT / (2 * hull.lever), 0.5 * XT + NT / (2 * hull.lever)
    ok = root & (np.minimum(Tp, Ts) >= hull.thrust_min) & (np.maximum(Tp, Ts) <= hull.thrust_max)
    P = np.where(ok, (np.abs(Tp) + np.abs(Ts)) * np.abs(u), np.inf)
    T = np.where(ok, np.abs(Tp) + np.abs(Ts), np.inf)
    # ties (bow or stern into the flow: the same power) go to the bow, ahead thrust
    k = np.argmin(np.where(ok, P + 1e-9 * T + 1e-6 * (XT < 0), np.inf), axis=1)
    rows = np.arange(len(V))
    still = (np.abs(V) == 0) & (np.abs(W) == 0)  # (m,), W broadcast
    power = np.where(still, 0.0, P[rows, k])
    thrust = np.where(still, 0.0, T[rows, k])
    heading = psi[k] + f[rows, k] * (2 * np.pi / n_headings)
    return StationCost(power=power, thrust=thrust, heading=heading)


def station_map(scenario: Any, res: int = 60, samples: int = 8) -> dict[str, Any]:
    """The station-keeping cost over Ω on a res × res grid, averaged over ``samples`` instants
    of the run (the tide), the mean wind (gusts add to it), the density φ(·, 0) weighting it:
    arrays X, Y, power, thrust, phi (masked outside Ω) and the means."""
    from ..density import RiskDensity
    from ..targets import targets_state

    env = scenario.environment
    field = env.field()
    v = np.asarray(scenario.workspace.vertices, float)
    lo, hi = v.min(0), v.max(0)
    X, Y = np.meshgrid(np.linspace(lo[0], hi[0], res), np.linspace(lo[1], hi[1], res))
    q = np.stack([X.ravel(), Y.ravel()], -1)
    inside = scenario.workspace.contains(q, tol=1e-9)
    qi = q[inside]
    wind = np.asarray(env.wind, float)
    P = np.zeros(len(qi))
    T = np.zeros(len(qi))
    ts = np.linspace(0.0, scenario.sim.duration, samples if not field.steady else 1)
    for t in ts:
        Vc = field.at(qi, float(t))
        uniq, inv = np.unique(np.round(Vc, 12), axis=0, return_inverse=True)  # fields repeat themselves
        cost = station_keeping(uniq, wind)
        P += cost.power[inv.ravel()] / len(ts)
        T += cost.thrust[inv.ravel()] / len(ts)
    tp, _ = targets_state(scenario.target_paths(), 0.0)
    phi = RiskDensity(scenario.density.phi0, scenario.density.beta, tp).phi(qi)
    finite = np.isfinite(P)
    wmean = float(np.sum(phi[finite] * P[finite]) / np.sum(phi[finite])) if finite.any() else float("nan")

    def grid(a: np.ndarray) -> np.ndarray:
        out = np.full(len(q), np.nan)
        out[inside] = a
        return out.reshape(X.shape)

    return {"X": X, "Y": Y, "power": grid(P), "thrust": grid(T), "phi": grid(phi),
            "mean_power": float(np.mean(P[finite])) if finite.any() else float("nan"),
            "density_weighted_power": wmean, "holdable_fraction": float(np.mean(finite))}
