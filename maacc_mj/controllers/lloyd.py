"""Proportional laws on the centroid error: Lloyd (2.9) and the energy-efficient law (3.20)."""
from __future__ import annotations

import numpy as np

from .base import BaseController, Observation


class Lloyd(BaseController):
    """Continuous-time Lloyd: u_i = k_p (c_i − p_i) (thesis 2.9, SPEC §4).

    ``age_scaled = true`` (distributed execution): agent i's gain is divided by
    1 + d_i, d_i the mean age of the information on its partition's other members, in control
    periods. The scalar model of a delayed step, x_{k+1} = x_k − g x_{k−d}, is stable only for
    g < 2 sin(π / (2(2d + 1))) (≈ 1.57 / d for large d); the scaled step k_p Δ / (1 + d) stays
    below it for k_p Δ ≤ 1 at every delay, and is the plain law with fresh information
    (d = 0). Measured against latency in docs/faults_study.md."""

    name = "lloyd"

    def __init__(self, *, centroid: str = "generalized", kp: float = 1.0, age_scaled: bool = False):
        super().__init__(centroid=centroid, kp=kp)
        if not isinstance(age_scaled, bool):
            raise TypeError(f"age_scaled must be true or false, got {age_scaled!r}")
        self.age_scaled = age_scaled

    def act(self, obs: Observation) -> np.ndarray:
        e = obs.errors(self.centroid)
        if not self.age_scaled or obs.beliefs is None:
            return self.kp * e
        d = np.array([0.0 if b is None else b.mean_age for b in obs.beliefs]) / obs.control_period
        return (self.kp / (1.0 + d))[:, None] * e


class EnergyEfficient(BaseController):
    """u_i = √(s_i / z_i) (c_i − p_i) (thesis 3.20; Moarref & Rodrigues): s_i weighs coverage,
    z_i energy. ``s`` and ``z`` are scalars or one value per agent."""

    name = "energy_efficient"

    def __init__(self, *, s: float | list[float] = 1.0, z: float | list[float] = 1.0,
                 centroid: str = "generalized"):
        super().__init__(centroid=centroid, kp=1.0)
        self.s = np.atleast_1d(np.asarray(s, float))
        self.z = np.atleast_1d(np.asarray(z, float))
        if np.any(self.s <= 0) or np.any(self.z <= 0):
            raise ValueError("s and z must be positive")

    def act(self, obs: Observation) -> np.ndarray:
        gain = np.sqrt(np.broadcast_to(self.s / self.z, (obs.n_agents,)))
        return gain[:, None] * obs.errors(self.centroid)
