"""TVD-C and TVD-D1 (Lee, Diaz-Mercado, Egerstedt 2015), SPEC §4."""
from __future__ import annotations

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from .base import BaseController, Observation, real_param

#: I − J of at most this many rows (n ≤ 32 agents) gets its σ_min from a dense SVD (exact,
#: and cheaper than Lanczos there); larger ones from Lanczos through the LU (:func:`sigma_min_lu`)
DENSE_SVD_MAX = 64
#: Lanczos on (I − J)⁻ᵀ(I − J)⁻¹: relative tolerance of the Ritz value and Krylov basis size
#: (σ_min only decides a threshold, so 1e-3 is plenty; it converges in one pass, ≈ NCV solves)
LANCZOS_TOL = 1e-3
LANCZOS_NCV = 8


def _saturate(u: np.ndarray, umax: float | None) -> np.ndarray:
    if umax is None:
        return u
    norm = np.linalg.norm(u, axis=1, keepdims=True)
    return u * np.minimum(1.0, umax / np.maximum(norm, 1e-300))


class TVDC(BaseController):
    """Centralized TVD: u = (I − J)⁻¹ (κ(c − p) + ∂_t c), which gives ė = −κe exactly.

    I − J turns singular where the CVT branch folds (SPEC §4), so |u_i| is saturated at
    ``u_max`` and the step falls back to Lloyd (u = κe) when the slowest mode of I − J is
    too slow for the team size:

        n · σ_min(I − J) < ``fold_threshold``   (default 0.25).

    Why n · σ_min: σ_min(I − J) is the decay rate, in units of κ, of the slowest mode of the
    Lloyd dynamics ė = −κ(I − J)e, the mode TVD-C has to amplify by 1/σ_min to make it decay at
    κ. In a healthy CVT that mode is a team-wide, elastic-like deformation whose rate scales
    like (cell size / domain size)² ∝ 1/n, while at a fold one mode's rate goes to 0 whatever
    n is. Measured at Lloyd CVTs (200 iterations, 6 random starts each, in a square with a
    uniform and with a Gaussian density and in the thesis harbour): the medians of n·σ_min are
    0.42–1.15, 0.20–0.74 and 0.18–0.33 at n = 5, 16, 64 and 256, with no trend in n, while
    σ_min itself falls ≈ 50× from n = 5 to 256. So n·σ_min compares the slowest mode with a
    healthy team's, and one threshold means the same at every n; the unscaled σ_min < 0.05
    fell back at every step for n ≳ 32. At n = 5 the default is the thesis's rule
    σ_min < 0.05 exactly (0.25 / 5 is 0.05 in floating point, and the comparison is
    σ_min < fold_threshold / n), so the thesis runs are unchanged.

    What the fallback protects (harbour, one moving threat, Δ = 1 s, u_max = 0.5, measured):
    with ``fold_threshold = 0`` (never fall back) teams of 16 and 64 saturate 50–80 % of their
    commands, keep max ‖e‖ ≈ 0.2 m and drive agents into each other; with the default they
    fall back in ≈ 80–90 % of the steps (their configurations are soft: median n·σ_min
    0.06–0.13) and converge like Lloyd, acting in the others.

    One sparse LU of I − J (:func:`scipy.sparse.linalg.splu`, the same SuperLU factorization and
    ordering ``spsolve`` used, so u is bit for bit what it was) serves both the solve and σ_min:
    1/σ_min² is the largest eigenvalue of (I − J)⁻ᵀ(I − J)⁻¹, which Lanczos (ARPACK ``eigsh``,
    ``which="LM"``) finds in ≈ ``LANCZOS_NCV`` pairs of triangular solves with the LU's factors
    — unlike ARPACK's smallest-singular-value mode on I − J itself, which did not converge at
    n ≥ 512. An exactly singular factorization falls back (σ_min = 0).

    ``info()``: ``sigma_min``, ``sigma_min_scaled`` (n·σ_min), ``amplification``
    (‖u‖/‖κe + ∂_t c‖ of the TVD-C solution before saturation, NaN when it was not computed)
    and ``fallback``.
    """

    name = "tvd_c"

    def __init__(self, *, kp: float = 1.0, centroid: str = "generalized", u_max: float | None = 0.5,
                 fold_threshold: float = 0.25):
        super().__init__(centroid=centroid, kp=kp)
        self.u_max = real_param("u_max", u_max, positive=True, none_ok=True)
        self.fold_threshold = float(real_param("fold_threshold", fold_threshold, nonneg=True))  # type: ignore[arg-type]
        self._sigma = np.nan
        self._amp = np.nan
        self._n = 0
        self._fallback = False

    def act(self, obs: Observation) -> np.ndarray:
        cs = obs.coverage.centroid_set(self.centroid)
        e = cs.centroids - obs.positions
        rhs = (self.kp * e + cs.dcdt).reshape(-1)
        n = obs.n_agents
        M = sp.identity(rhs.size, format="csc") - obs.coverage.jacobian_sparse(self.centroid).tocsc()
        self._n = n
        self._amp = np.nan
        try:
            lu = spla.splu(M)
        except RuntimeError:  # SuperLU: "Factor is exactly singular"
            lu = None
        if lu is None:
            self._sigma = 0.0
        else:
            self._sigma = sigma_min_lu(M, lu)
        self._fallback = bool(not self._sigma >= self.fold_threshold / n)
        if lu is not None:
            u = lu.solve(rhs)
            nr = float(np.linalg.norm(rhs))
            self._amp = float(np.linalg.norm(u)) / nr if nr > 0 else np.nan
            if not np.all(np.isfinite(u)):
                self._fallback = True
            elif not self._fallback:
                return _saturate(u.reshape(-1, 2), self.u_max)
        return _saturate(self.kp * e, self.u_max)

    def info(self) -> dict[str, np.ndarray]:
        return {"sigma_min": np.array(self._sigma), "fallback": np.array(self._fallback),
                "sigma_min_scaled": np.array(self._n * self._sigma), "amplification": np.array(self._amp)}


def sigma_min_lu(M: sp.spmatrix, lu: spla.SuperLU) -> float:
    """σ_min(M) given M's sparse LU: a dense SVD up to :data:`DENSE_SVD_MAX` rows, else
    1/√λ_max of M⁻ᵀM⁻¹ by Lanczos through ``lu`` (deterministic start vector).

    If Lanczos does not converge (not seen), the Rayleigh quotient of its start vector after
    30 inverse-power steps is used: a lower bound of λ_max, so σ_min may be overestimated then.
    """
    N = M.shape[0]
    if N <= DENSE_SVD_MAX:
        return float(np.linalg.svd(M.toarray(), compute_uv=False)[-1])

    def inv_gram(x: np.ndarray) -> np.ndarray:  # (MᵀM)⁻¹ x = M⁻¹ M⁻ᵀ x
        return lu.solve(lu.solve(np.asarray(x, dtype=float).reshape(-1), trans="T"))

    op = spla.LinearOperator((N, N), matvec=inv_gram, dtype=float)
    v0 = np.random.default_rng(0).standard_normal(N)  # fixed: a run stays a pure function of its inputs
    with np.errstate(over="ignore", invalid="ignore"):
        try:
            lam = float(spla.eigsh(op, k=1, which="LM", v0=v0, tol=LANCZOS_TOL,
                                   ncv=min(LANCZOS_NCV, N - 1), return_eigenvectors=False)[0])
        except spla.ArpackNoConvergence:
            v = v0 / np.linalg.norm(v0)
            lam = 0.0
            for _ in range(30):
                w = inv_gram(v)
                lam = float(v @ w)
                nw = float(np.linalg.norm(w))
                if not np.isfinite(nw) or nw == 0:
                    break
                v = w / nw
    if not np.isfinite(lam):
        return 0.0
    return float(1.0 / np.sqrt(lam)) if lam > 0 else float("inf")


class TVDD1(BaseController):
    """Distributed one-hop TVD: u_i = v_i + Σ_{j∈N_i∪{i}} J_ij v_j, v_j = κ(c_j − p_j) + ∂_t c_j.

    Row i of J is non-zero only on agent i and its Voronoi neighbours, so ``v + J v`` is
    exactly the one-hop sum each agent computes from its neighbours' v_j.
    """

    name = "tvd_d1"

    def __init__(self, *, kp: float = 1.0, centroid: str = "generalized", u_max: float | None = 0.5):
        super().__init__(centroid=centroid, kp=kp)
        self.u_max = real_param("u_max", u_max, positive=True, none_ok=True)

    def act(self, obs: Observation) -> np.ndarray:
        cs = obs.coverage.centroid_set(self.centroid)
        v = self.kp * (cs.centroids - obs.positions) + cs.dcdt
        Jv = obs.coverage.jacobian_sparse(self.centroid) @ v.reshape(-1)
        return _saturate(v + Jv.reshape(-1, 2), self.u_max)
