"""CORTES-CVT: the feed-forward law for time-varying densities (thesis 3.2, SPEC §4)."""
from __future__ import annotations

import numpy as np

from .base import BaseController, Observation


class Cortes(BaseController):
    """u_i = ∂_t c_i + (k_p + ∂_t m_i / m_i)(c_i − p_i) (thesis 3.2; Cortés et al.)."""

    name = "cortes"
    requires = ("centroids", "dcdt", "dmdt")

    def act(self, obs: Observation) -> np.ndarray:
        cs = obs.coverage.centroid_set(self.centroid)
        e = cs.centroids - obs.positions
        return cs.dcdt + (self.kp + cs.dmdt / cs.masses)[:, None] * e
