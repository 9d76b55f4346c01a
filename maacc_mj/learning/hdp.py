"""Least-squares actor–critic (HDP) for the DARE — Al-Tamimi, Lewis & Abu-Khalaf (2008), SPEC §4.3.

Discrete model e_{k+1} = A e_k + B u_k (A, B from :func:`~maacc_mj.learning.error_model.discretize`),
stage cost eᵀQe + uᵀRu.

Bases (thesis 4.20–4.33, n = 2): ρ(e) = σ(e) = [e₁, e₂, e₁², 2e₁e₂, e₂²]; in general
[e_1..e_n, then e_i e_j for i ≤ j row-major with a factor 2 when i < j].

* critic V(e) = w_cᵀρ(e) = gᵀe + eᵀPe, g = w_c[:n], P = [[w₃, w₄], [w₄, w₅]] (thesis 4.33);
* actor û(e) = W_aᵀσ(e), W_a ∈ ℝ^{5×m}; the gain is L = W_aᵀ[:, :n] (u = L e), which at the
  fixed point equals −(R + BᵀPB)⁻¹BᵀPA (the thesis's 4.34 −R⁻¹BᵀP is the CT formula).

One sweep over N_t sampled states (Al-Tamimi et al. 2008, eqs. (15)–(20); thesis 4.21–4.31):
  1. greedy target u_j: (R + BᵀPB) u_j = −BᵀPA e_j − ½Bᵀg, solved exactly;
  2. actor LS (4.31): W_a^LS = argmin Σ_j ‖W_aᵀσ(e_j) − u_j‖²; W_a ← (1−α)W_a + αW_a^LS;
  3. critic target d_j = e_jᵀQe_j + û_jᵀRû_j + w_cᵀρ(Ae_j + Bû_j), û_j = W_aᵀσ(e_j);
  4. critic LS (4.26): w_c ← argmin Σ_j (w_cᵀρ(e_j) − d_j)²;
starting from w_c = 0, until ‖Δw_c‖ < tol.  With α = 1 this is exact value iteration of the
Riccati difference equation, which converges to the stabilizing DARE solution.

``actor_update="thesis"`` replaces step 2 by the thesis's synchronization rule 4.32,
W_a ← −[α(W_a^LS − w_c1ᵀ) + (1−α)W_a^LS] = −W_a^LS + α w_c 1ᵀ, which flips the gain's sign
every sweep and mixes value weights into policy weights; it does not converge (SPEC §4.3).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np

__all__ = ["HDPResult", "hdp_basis", "P_from_critic", "hdp", "sample_states"]


def hdp_basis(e: np.ndarray) -> np.ndarray:
    """ρ(e) = σ(e) = [e, e_i e_j (i ≤ j, ×2 if i < j)]; for n = 2: [e₁, e₂, e₁², 2e₁e₂, e₂²]."""
    e = np.asarray(e, dtype=float)
    n = e.shape[-1]
    quad = [(1.0 if i == j else 2.0) * e[..., i] * e[..., j] for i in range(n) for j in range(i, n)]
    return np.concatenate([e, np.stack(quad, axis=-1)], axis=-1)


def P_from_critic(w_c: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """(g, P) from critic weights: g = w[:n], P_ij = P_ji = w (thesis 4.33)."""
    w = np.asarray(w_c, dtype=float)
    P = np.zeros((n, n))
    k = n
    for i in range(n):
        for j in range(i, n):
            P[i, j] = P[j, i] = w[k]
            k += 1
    return w[:n].copy(), P


def sample_states(
    n: int, n_samples: int = 40, *, center: np.ndarray | None = None, spread: float = 1.0,
    seed: int = 0,
) -> np.ndarray:
    """N_t states center + spread·N(0, I) from ``numpy.random.default_rng(seed)``."""
    rng = np.random.default_rng(seed)
    c = np.zeros(n) if center is None else np.asarray(center, dtype=float).ravel()
    return c + spread * rng.standard_normal((n_samples, n))


@dataclass
class HDPResult:
    """Result of :func:`hdp`.

    P : critic's quadratic part (thesis 4.33); L : m×n gain, u = L e (None on refusal);
    w_c (5,), W_a (5, m) for n = m = 2; sweeps performed; history: [(w_c, W_a)] per sweep.
    """

    P: np.ndarray | None
    L: np.ndarray | None
    w_c: np.ndarray | None
    W_a: np.ndarray | None
    sweeps: int
    converged: bool
    history: list[tuple[np.ndarray, np.ndarray]] = field(default_factory=list)
    reason: str = ""


def hdp(
    A: np.ndarray,
    B: np.ndarray,
    Q: np.ndarray,
    R: np.ndarray,
    *,
    states: np.ndarray | None = None,
    center: np.ndarray | None = None,
    n_samples: int = 40,
    spread: float = 1.0,
    seed: int = 0,
    alpha: float = 1.0,
    actor_update: Literal["ls", "thesis"] = "ls",
    tol: float = 1e-10,
    max_sweeps: int = 5000,
    diverge_at: float = 1e10,
    keep_history: bool = True,
) -> HDPResult:
    """HDP value iteration with LS actor and critic (SPEC §4.3).  See the module docstring.

    ``states`` (N_t, n) overrides the sampled states (otherwise :func:`sample_states` with
    ``center``, ``spread``, ``n_samples``, ``seed``).  Refuses (``converged=False``, reason set,
    P = L = None) if the sampled basis matrix has rank < dim ρ.  Stops with
    ``converged=False`` if ‖w_c‖ exceeds ``diverge_at`` or becomes non-finite.
    """
    A = np.atleast_2d(np.asarray(A, dtype=float))
    B = np.atleast_2d(np.asarray(B, dtype=float))
    Q = np.atleast_2d(np.asarray(Q, dtype=float))
    R = np.atleast_2d(np.asarray(R, dtype=float))
    n, m = B.shape
    if not 0.0 < alpha <= 1.0 and actor_update == "ls":
        raise ValueError(f"alpha must be in (0, 1], got {alpha}")
    if actor_update not in ("ls", "thesis"):
        raise ValueError(f"unknown actor_update {actor_update!r}")
    X = sample_states(n, n_samples, center=center, spread=spread, seed=seed) if states is None \
        else np.asarray(states, dtype=float)
    S = hdp_basis(X)  # (N, p) — also ρ
    p = S.shape[1]
    if np.linalg.matrix_rank(S) < p:
        return HDPResult(None, None, None, None, 0, False,
                         reason=f"sample basis rank {np.linalg.matrix_rank(S)} < {p} "
                                f"(N_t = {len(X)}); need more / more spread states")
    S_pinv = np.linalg.pinv(S)  # same for actor (σ) and critic (ρ)
    cost_x = ((X @ Q) * X).sum(axis=1)
    AX = X @ A.T
    # P = w_c[P_idx] (thesis 4.33 layout), g = w_c[:n]
    P_idx = np.empty((n, n), dtype=int)
    k = n
    for i in range(n):
        for j in range(i, n):
            P_idx[i, j] = P_idx[j, i] = k
            k += 1
    w_c = np.zeros(p)
    W_a = np.zeros((p, m))
    history: list[tuple[np.ndarray, np.ndarray]] = []
    ones = np.ones(m)
    for sweep in range(1, max_sweeps + 1):
        g, P = w_c[:n], w_c[P_idx]
        # 1. greedy targets, exact solve of (R + BᵀPB) u = −BᵀPAe − ½Bᵀg (rows)
        H = R + B.T @ P @ B
        rhs = -(AX @ P @ B) - 0.5 * (B.T @ g)
        try:
            U = np.linalg.solve(H, rhs.T).T
        except np.linalg.LinAlgError:
            return HDPResult(P, W_a.T[:, :n].copy(), w_c, W_a, sweep, False, history,
                             reason="R + BᵀPB singular in the greedy step")
        # 2. actor LS (4.31) and update
        W_ls = S_pinv @ U
        if actor_update == "ls":
            W_a = (1.0 - alpha) * W_a + alpha * W_ls
        else:  # thesis 4.32
            W_a = -(alpha * (W_ls - np.outer(w_c, ones)) + (1.0 - alpha) * W_ls)
        # 3. critic targets
        Uh = S @ W_a
        Xn = AX + Uh @ B.T
        # w_cᵀρ(x) evaluated as gᵀx + xᵀPx (identical, cheaper)
        d = cost_x + ((Uh @ R) * Uh).sum(axis=1) + Xn @ g + ((Xn @ P) * Xn).sum(axis=1)
        # 4. critic LS (4.26)
        w_new = S_pinv @ d
        diff = w_new - w_c
        dw = float(np.sqrt(diff @ diff))
        w_c = w_new
        if keep_history:
            history.append((w_c.copy(), W_a.copy()))
        if not np.all(np.isfinite(w_c)) or np.linalg.norm(w_c) > diverge_at:
            _, P = P_from_critic(w_c, n)
            return HDPResult(P, W_a.T[:, :n].copy(), w_c, W_a, sweep, False, history,
                             reason=f"diverged: ‖w_c‖ = {np.linalg.norm(w_c):.3g} at sweep {sweep}")
        if dw < tol:
            _, P = P_from_critic(w_c, n)
            return HDPResult(P, W_a.T[:, :n].copy(), w_c, W_a, sweep, True, history,
                             reason="‖Δw_c‖ < tol")
    _, P = P_from_critic(w_c, n)
    return HDPResult(P, W_a.T[:, :n].copy(), w_c, W_a, max_sweeps, False, history,
                     reason=f"no convergence within max_sweeps = {max_sweeps}")
