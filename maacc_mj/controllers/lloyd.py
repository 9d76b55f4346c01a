"""Proportional laws on the centroid error: Lloyd (2.9) and the energy-efficient law (3.20)."""
from __future__ import annotations

import numpy as np

from .base import BaseController, Observation


class Lloyd(BaseController):
    """Continuous-time Lloyd: u_i = k_p (c_i − p_i) (thesis 2.9, SPEC §4)."""

    name = "lloyd"

    def act(self, obs: Observation) -> np.ndarray:
        return self.kp * obs.errors(self.centroid)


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
