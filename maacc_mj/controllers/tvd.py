"""TVD-C and TVD-D1 (Lee, Diaz-Mercado, Egerstedt 2015), SPEC §4."""
from __future__ import annotations

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from .base import BaseController, Observation


def _saturate(u: np.ndarray, umax: float | None) -> np.ndarray:
    if umax is None:
        return u
    norm = np.linalg.norm(u, axis=1, keepdims=True)
    return u * np.minimum(1.0, umax / np.maximum(norm, 1e-300))


class TVDC(BaseController):
    """Centralized TVD: u = (I − J)⁻¹ (κ(c − p) + ∂_t c), which gives ė = −κe exactly.

    I − J turns singular where the CVT branch folds, so |u_i| is saturated at ``u_max`` and,
    when σ_min(I − J) < ``sigma_min``, the step falls back to Lloyd (SPEC §4). ``info()``
    reports σ_min and whether the fallback was taken.
    """

    name = "tvd_c"

    def __init__(self, *, kp: float = 1.0, centroid: str = "generalized", u_max: float | None = 0.5,
                 sigma_min: float = 0.05):
        super().__init__(centroid=centroid, kp=kp)
        self.u_max = None if u_max is None else float(u_max)
        self.sigma_min = float(sigma_min)
        self._sigma = np.nan
        self._fallback = False

    def act(self, obs: Observation) -> np.ndarray:
        cs = obs.coverage.centroid_set(self.centroid)
        e = cs.centroids - obs.positions
        rhs = (self.kp * e + cs.dcdt).reshape(-1)
        n2 = rhs.size
        M = sp.identity(n2, format="csc") - obs.coverage.jacobian_sparse(self.centroid).tocsc()
        self._sigma = _sigma_min(M)
        self._fallback = bool(self._sigma < self.sigma_min)
        if self._fallback:
            u = self.kp * e
        else:
            u = spla.spsolve(M, rhs).reshape(-1, 2)
        return _saturate(u, self.u_max)

    def info(self) -> dict[str, np.ndarray]:
        return {"sigma_min": np.array(self._sigma), "fallback": np.array(self._fallback)}


def _sigma_min(M: sp.spmatrix) -> float:
    """Smallest singular value of I − J: dense SVD up to 400×400, else sparse ARPACK."""
    if M.shape[0] <= 400:
        return float(np.linalg.svd(M.toarray(), compute_uv=False)[-1])
    s = spla.svds(M, k=1, which="SM", return_singular_vectors=False, random_state=0)
    return float(s[0])


class TVDD1(BaseController):
    """Distributed one-hop TVD: u_i = v_i + Σ_{j∈N_i∪{i}} J_ij v_j, v_j = κ(c_j − p_j) + ∂_t c_j.

    Row i of J is non-zero only on agent i and its Voronoi neighbours, so ``v + J v`` is
    exactly the one-hop sum each agent computes from its neighbours' v_j.
    """

    name = "tvd_d1"

    def __init__(self, *, kp: float = 1.0, centroid: str = "generalized", u_max: float | None = 0.5):
        super().__init__(centroid=centroid, kp=kp)
        self.u_max = None if u_max is None else float(u_max)

    def act(self, obs: Observation) -> np.ndarray:
        cs = obs.coverage.centroid_set(self.centroid)
        v = self.kp * (cs.centroids - obs.positions) + cs.dcdt
        Jv = obs.coverage.jacobian_sparse(self.centroid) @ v.reshape(-1)
        return _saturate(v + Jv.reshape(-1, 2), self.u_max)
