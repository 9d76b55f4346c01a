"""CORTES-CVT: the feed-forward law for time-varying densities (thesis 3.2, SPEC §4)."""
from __future__ import annotations

import numpy as np

from .base import BaseController, Observation, centroid_terms


class Cortes(BaseController):
    """u_i = ∂_t c_i + (k_p + ∂_t m_i / m_i)(c_i − p_i) (thesis 3.2; Cortés et al.)."""

    name = "cortes"
    requires = ("centroids", "dcdt", "dmdt")

    def act(self, obs: Observation) -> np.ndarray:
        masses, centroids, dcdt, dmdt = centroid_terms(obs.coverage, self.centroid)  # no Jacobian needed
        e = centroids - obs.positions
        return dcdt + (self.kp + dmdt / masses)[:, None] * e
