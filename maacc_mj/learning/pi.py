"""Off-policy policy iteration for the CARE (Jiang & Jiang 2012), SPEC §4.2.

Conventions (documented once, used everywhere here):

* state e ∈ ℝⁿ, input u ∈ ℝᵐ, control ``u = −K e`` with ``K ∈ ℝ^{m×n}``;
* quadratic basis ē(e) = [e_i e_j for i ≤ j, row-major] — for n = 2, ē = [e₁², e₁e₂, e₂²];
  its weights P̂ = [p_ii on the diagonal, 2 p_ij off it] — for n = 2, P̂ = [p₁₁, 2p₁₂, p₂₂] —
  so that ē(e)ᵀP̂ = eᵀPe;
* Kronecker products ``e⊗e = np.kron(e, e)`` (entry i·n + j is e_i e_j) and
  ``e⊗u = np.kron(e, u)`` (entry i·m + k is e_i u_k);
* ``vec`` is column-stacked: vec(K)[j·m + i] = K[i, j], so (eᵀ⊗uᵀ) vec(M) = uᵀ M e.

Along a trajectory of ė = Ae + Bu driven by any input u, for K_{k+1} = R⁻¹BᵀP_k and
(A − BK_k)ᵀP_k + P_k(A − BK_k) + Q + K_kᵀRK_k = 0 (Jiang & Jiang 2012, eq. (8)–(12)):

    ē(t_k)ᵀP̂_k − ē(t_{k−1})ᵀP̂_k − 2[∫e⊗e (I⊗K_kᵀR) + ∫e⊗u (I⊗R)] vec K_{k+1}
        = −∫e⊗e vec(Q + K_kᵀRK_k),

i.e. Θ_k [P̂_k; vec K_{k+1}] = Ξ_k with Θ_k = [δ_ee, −2 I_ee(I⊗K_kᵀR) − 2 I_eu(I⊗R)] and
Ξ_k = −I_ee vec(Q + K_kᵀRK_k), solved in the least-squares sense.  The data (δ_ee, I_ee, I_eu)
are collected once and reused by every iteration (off-policy).
"""
from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
import scipy.integrate as sint
import scipy.linalg as sla

from .error_model import LearningError

__all__ = [
    "PIData",
    "PIResult",
    "quad_basis",
    "P_from_phat",
    "collect_model_data",
    "data_from_trajectory",
    "data_from_displacement",
    "policy_iteration",
    "kleinman",
]


# --------------------------------------------------------------------------- bases
def _triu_pairs(n: int) -> list[tuple[int, int]]:
    return [(i, j) for i in range(n) for j in range(i, n)]


def quad_basis(e: np.ndarray) -> np.ndarray:
    """ē(e) = [e_i e_j, i ≤ j] (row-major); for n = 2: [e₁², e₁e₂, e₂²].  Works row-wise on (N, n)."""
    e = np.asarray(e, dtype=float)
    n = e.shape[-1]
    return np.stack([e[..., i] * e[..., j] for i, j in _triu_pairs(n)], axis=-1)


def P_from_phat(phat: np.ndarray, n: int) -> np.ndarray:
    """Symmetric P from P̂ = [p_ii, 2p_ij (i<j)] in the :func:`quad_basis` order."""
    P = np.zeros((n, n))
    for w, (i, j) in zip(np.asarray(phat, dtype=float), _triu_pairs(n)):
        if i == j:
            P[i, i] = w
        else:
            P[i, j] = P[j, i] = 0.5 * w
    return P


def _full_from_reduced(I_red: np.ndarray, n: int) -> np.ndarray:
    """∫ e⊗e (l, n²) from ∫ ē (l, n(n+1)/2): column i·n + j holds ∫ e_i e_j."""
    idx = {p: k for k, p in enumerate(_triu_pairs(n))}
    cols = [idx[(min(i, j), max(i, j))] for i in range(n) for j in range(n)]
    return I_red[:, cols]


# --------------------------------------------------------------------------- data
@dataclass(frozen=True)
class PIData:
    """Learning data on l intervals [t_{k−1}, t_k] (SPEC §4.2).

    delta_ee : (l, n(n+1)/2)  ē(e(t_k)) − ē(e(t_{k−1}))
    I_ee     : (l, n(n+1)/2)  ∫ ē(e) dτ  (the reduced form of ∫ e⊗e; see :meth:`I_ee_full`)
    I_eu     : (l, n·m)       ∫ e⊗u dτ  (``np.kron(e, u)`` order)
    """

    delta_ee: np.ndarray
    I_ee: np.ndarray
    I_eu: np.ndarray

    @property
    def n(self) -> int:
        q = self.delta_ee.shape[1]
        return int(round((np.sqrt(8 * q + 1) - 1) / 2))

    @property
    def m(self) -> int:
        return self.I_eu.shape[1] // self.n

    @property
    def n_intervals(self) -> int:
        return self.delta_ee.shape[0]

    def I_ee_full(self) -> np.ndarray:
        """∫ e⊗e dτ, shape (l, n²), ``np.kron(e, e)`` order."""
        return _full_from_reduced(self.I_ee, self.n)

    def rank(self, rtol: float = 1e-9) -> int:
        """rank [I_ee, I_eu] after scaling every column to unit norm (Jiang & Jiang 2012, Lemma 6)."""
        M = np.hstack([self.I_ee, self.I_eu])
        norms = np.linalg.norm(M, axis=0)
        norms[norms == 0] = 1.0
        sv = np.linalg.svd(M / norms, compute_uv=False)
        if sv.size == 0 or sv[0] == 0:
            return 0
        return int(np.sum(sv > rtol * sv[0]))


def sample_grid(n_intervals: int, interval_length: float, dt: float,
                t0: float = 0.0) -> tuple[int, float, int, np.ndarray]:
    """The RK4 grid of :func:`collect_model_data`: ``(steps per interval, h, steps N, the
    N step start times)``, h = interval_length / ⌈interval_length / dt⌉ (SPEC §4.2)."""
    if n_intervals < 1 or not interval_length > 0 or not dt > 0:
        raise ValueError("n_intervals ≥ 1, interval_length > 0 and dt > 0 are required")
    spi = max(1, int(np.ceil(interval_length / dt - 1e-9)))
    h = interval_length / spi
    N = spi * n_intervals
    return spi, h, N, t0 + h * np.arange(N)


def collect_model_data(
    A: np.ndarray,
    B: np.ndarray,
    K0: np.ndarray,
    *,
    e0: np.ndarray,
    n_intervals: int,
    interval_length: float,
    dt: float = 0.002,
    excitation: Callable[[np.ndarray], np.ndarray],
    method: Literal["rk4"] = "rk4",
    t0: float = 0.0,
) -> PIData:
    """Simulate ė = Ae + Bu, u = −K₀e + ε(t), and return the PI data (SPEC §4.2, ``model`` source).

    Fixed-step classical RK4 with step h = interval_length / ceil(interval_length/dt) ≤ dt on the
    augmented ODE ż = [ė, ē(e), e⊗u]: the integrals use the same four RK4 stages as the state, so
    they are as accurate as the state.  The linear state recursion is evaluated as
    e_{k+1} = T e_k + b_k (T the RK4 transition matrix, b_k the RK4 response to ε from rest),
    which is algebraically identical to stepping RK4; the stage integrands are then vectorized.

    ``excitation`` must accept an array of times and return (len(t), m).
    """
    if method != "rk4":
        raise ValueError(f"unknown integration method {method!r} (only 'rk4')")
    A = np.atleast_2d(np.asarray(A, dtype=float))
    B = np.atleast_2d(np.asarray(B, dtype=float))
    K0 = np.atleast_2d(np.asarray(K0, dtype=float))
    e0 = np.asarray(e0, dtype=float).ravel()
    n, m = B.shape
    if A.shape != (n, n) or K0.shape != (m, n) or e0.shape != (n,):
        raise ValueError("shape mismatch among A, B, K0, e0")
    spi, h, N, tk = sample_grid(n_intervals, interval_length, dt, t0)
    eps0 = np.asarray(excitation(tk), dtype=float).reshape(N, m)
    eps1 = np.asarray(excitation(tk + 0.5 * h), dtype=float).reshape(N, m)
    eps2 = np.asarray(excitation(tk + h), dtype=float).reshape(N, m)

    Ac = A - B @ K0
    I = np.eye(n)
    hA = h * Ac
    T = I + hA + hA @ hA / 2 + hA @ hA @ hA / 6 + hA @ hA @ hA @ hA / 24
    # RK4 response to the input from rest (row-vector form: x @ M.T == (M x)ᵀ)
    k1 = eps0 @ B.T
    k2 = (0.5 * h * k1) @ Ac.T + eps1 @ B.T
    k3 = (0.5 * h * k2) @ Ac.T + eps1 @ B.T
    k4 = (h * k3) @ Ac.T + eps2 @ B.T
    b = (h / 6.0) * (k1 + 2 * k2 + 2 * k3 + k4)

    E = np.empty((N + 1, n))
    E[0] = e0
    if n == 2:  # plain floats: ~10× faster than per-step NumPy for 2×2
        t00, t01, t10, t11 = T.ravel().tolist()
        x0, x1 = e0.tolist()
        bl = b.tolist()
        out = [(x0, x1)]
        for b0, b1 in bl:
            x0, x1 = t00 * x0 + t01 * x1 + b0, t10 * x0 + t11 * x1 + b1
            out.append((x0, x1))
        E[:] = out
    else:
        for k in range(N):
            E[k + 1] = T @ E[k] + b[k]

    # the four RK4 stage states, vectorized
    Y1 = E[:-1]
    K1 = Y1 @ Ac.T + eps0 @ B.T
    Y2 = Y1 + 0.5 * h * K1
    K2 = Y2 @ Ac.T + eps1 @ B.T
    Y3 = Y1 + 0.5 * h * K2
    K3 = Y3 @ Ac.T + eps1 @ B.T
    Y4 = Y1 + h * K3

    def integrand(Y: np.ndarray, eps: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        U = -Y @ K0.T + eps
        eu = (Y[:, :, None] * U[:, None, :]).reshape(len(Y), n * m)
        return quad_basis(Y), eu

    f1, g1 = integrand(Y1, eps0)
    f2, g2 = integrand(Y2, eps1)
    f3, g3 = integrand(Y3, eps1)
    f4, g4 = integrand(Y4, eps2)
    dI_ee = (h / 6.0) * (f1 + 2 * f2 + 2 * f3 + f4)
    dI_eu = (h / 6.0) * (g1 + 2 * g2 + 2 * g3 + g4)
    I_ee = dI_ee.reshape(n_intervals, spi, -1).sum(axis=1)
    I_eu = dI_eu.reshape(n_intervals, spi, -1).sum(axis=1)
    Eb = E[::spi]
    qb = quad_basis(Eb)
    return PIData(delta_ee=np.diff(qb, axis=0), I_ee=I_ee, I_eu=I_eu)


def _segment_integrals(
    t: np.ndarray, F: np.ndarray, bounds: np.ndarray, method: str
) -> np.ndarray:
    out = np.empty((len(bounds) - 1, F.shape[1]))
    for k in range(len(bounds) - 1):
        a, c = bounds[k], bounds[k + 1]
        if method == "trapezoid":
            out[k] = np.trapezoid(F[a : c + 1], t[a : c + 1], axis=0)
        elif method == "simpson":
            out[k] = sint.simpson(F[a : c + 1], x=t[a : c + 1], axis=0)
        else:
            raise ValueError(f"unknown quadrature {method!r} (use 'trapezoid' or 'simpson')")
    return out


def data_from_trajectory(
    t: np.ndarray,
    e: np.ndarray,
    u: np.ndarray,
    *,
    n_intervals: int | None = None,
    boundaries: Sequence[int] | None = None,
    v: np.ndarray | None = None,
    method: Literal["trapezoid", "simpson"] = "simpson",
) -> PIData:
    """PI data from sampled signals (``plant`` data source, SPEC §4.2).

    t (N,), e (N, n), u (N, m).  Intervals are given either by ``boundaries`` (indices into t,
    increasing, first/last included) or by ``n_intervals`` equal index segments (then
    N − 1 must be divisible by n_intervals).  If ``v`` (N, m) is given, the input integrals are
    ∫ e⊗v instead of ∫ e⊗u (e.g. v = the measured velocity, SPEC §4.2 "learning in turns").
    Quadrature per segment: composite Simpson (default) or trapezoid.
    """
    t = np.asarray(t, dtype=float).ravel()
    e = np.asarray(e, dtype=float)
    u = np.asarray(u if v is None else v, dtype=float)
    if e.ndim != 2 or u.ndim != 2 or len(e) != len(t) or len(u) != len(t):
        raise ValueError("t (N,), e (N, n) and u/v (N, m) must have the same length N")
    N, n = e.shape
    m = u.shape[1]
    if boundaries is None:
        if n_intervals is None:
            raise ValueError("give n_intervals or boundaries")
        if (N - 1) % n_intervals:
            raise ValueError(f"N − 1 = {N - 1} samples steps not divisible by n_intervals = {n_intervals}")
        bounds = np.arange(0, N, (N - 1) // n_intervals)
    else:
        bounds = np.asarray(boundaries, dtype=int)
        if np.any(np.diff(bounds) <= 0) or bounds[0] < 0 or bounds[-1] >= N:
            raise ValueError("boundaries must be strictly increasing indices into t")
    eu = (e[:, :, None] * u[:, None, :]).reshape(N, n * m)
    qb = quad_basis(e)
    return PIData(
        delta_ee=np.diff(qb[bounds], axis=0),
        I_ee=_segment_integrals(t, qb, bounds, method),
        I_eu=_segment_integrals(t, eu, bounds, method),
    )


def data_from_displacement(
    t: np.ndarray,
    e: np.ndarray,
    p: np.ndarray,
    *,
    boundaries: Sequence[int],
) -> PIData:
    """PI data whose input integrals come from the measured displacement (SPEC §4.2, turns).

    t (N,), e (N, n) sampled errors, p (N, m) sampled positions of the excited agent.  With
    ṗ = v the agent's real velocity, ∫ e⊗v dτ over one sample is approximated by the
    trapezoid ½(e_k + e_{k+1}) ⊗ (p_{k+1} − p_k) — no commanded input and no actuator model is
    used, so actuator lag cannot bias it.  I_ee by the trapezoid rule, δ_ee exact.
    """
    t = np.asarray(t, dtype=float).ravel()
    e = np.asarray(e, dtype=float)
    p = np.asarray(p, dtype=float)
    if e.ndim != 2 or p.ndim != 2 or len(e) != len(t) or len(p) != len(t):
        raise ValueError("t (N,), e (N, n) and p (N, m) must have the same length N")
    N, n = e.shape
    m = p.shape[1]
    bounds = np.asarray(boundaries, dtype=int)
    if len(bounds) < 2 or np.any(np.diff(bounds) <= 0) or bounds[0] < 0 or bounds[-1] >= N:
        raise ValueError("boundaries must be strictly increasing indices into t")
    em = 0.5 * (e[1:] + e[:-1])
    dp = np.diff(p, axis=0)
    deu = (em[:, :, None] * dp[:, None, :]).reshape(N - 1, n * m)
    qb = quad_basis(e)
    dq = 0.5 * (qb[1:] + qb[:-1]) * np.diff(t)[:, None]
    c_eu = np.vstack([np.zeros((1, n * m)), np.cumsum(deu, axis=0)])
    c_ee = np.vstack([np.zeros((1, dq.shape[1])), np.cumsum(dq, axis=0)])
    return PIData(delta_ee=np.diff(qb[bounds], axis=0), I_ee=np.diff(c_ee[bounds], axis=0),
                  I_eu=np.diff(c_eu[bounds], axis=0))


# --------------------------------------------------------------------------- iteration
@dataclass
class PIResult:
    """Result of :func:`policy_iteration` / :func:`kleinman`.

    P, K : the last iterate (u = −K e), or None when the learner refused (see ``reason``).
    iterations : number of policy-evaluation steps performed.
    rank : rank [I_ee, I_eu] (data-driven) or None (model-based).
    history : [(P_k, K_{k+1})] — P_k is the cost of policy K_k (K_0 = the initial gain) and
        K_{k+1} = R⁻¹BᵀP_k the improved gain.
    """

    P: np.ndarray | None
    K: np.ndarray | None
    iterations: int
    converged: bool
    rank: int | None
    history: list[tuple[np.ndarray, np.ndarray]] = field(default_factory=list)
    reason: str = ""


def policy_iteration(
    data: PIData,
    K0: np.ndarray,
    Q: np.ndarray,
    R: np.ndarray,
    *,
    tol: float = 1e-10,
    max_iter: int = 20,
    rank_rtol: float = 1e-9,
) -> PIResult:
    """Jiang & Jiang (2012) Algorithm 1 (off-policy PI), exactly as SPEC §4.2.

    Refuses (``converged=False``, ``P=K=None``, ``reason`` set) when rank [I_ee, I_eu] <
    n(n+1)/2 + mn, or when Θ_k loses rank / the solution is not finite.  Stops when
    ‖P_k − P_{k−1}‖_F < tol.  K0 need not be known to be stabilizing here, but the theory
    (and the monotonicity P_{k−1} ⪰ P_k) requires it.
    """
    n, m = data.n, data.m
    K = np.atleast_2d(np.asarray(K0, dtype=float)).copy()
    Q = np.atleast_2d(np.asarray(Q, dtype=float))
    R = np.atleast_2d(np.asarray(R, dtype=float))
    q = n * (n + 1) // 2
    need = q + m * n
    rank = data.rank(rank_rtol)
    if rank < need:
        return PIResult(None, None, 0, False, rank,
                        reason=f"rank [I_ee, I_eu] = {rank} < n(n+1)/2 + mn = {need} "
                               f"(l = {data.n_intervals} intervals); gain not updated")
    Iee = data.I_ee_full()
    IR = np.kron(np.eye(n), R)
    right = -2.0 * data.I_eu @ IR
    history: list[tuple[np.ndarray, np.ndarray]] = []
    P_prev: np.ndarray | None = None
    for it in range(1, max_iter + 1):
        Theta = np.hstack([data.delta_ee, -2.0 * Iee @ np.kron(np.eye(n), K.T @ R) + right])
        Xi = -Iee @ (Q + K.T @ R @ K).reshape(-1, order="F")
        sol, _, rk, _ = np.linalg.lstsq(Theta, Xi, rcond=None)
        if rk < need or not np.all(np.isfinite(sol)):
            return PIResult(None, None, it, False, rank, history,
                            reason=f"Θ_{it - 1} rank {rk} < {need} or non-finite LS solution")
        P = P_from_phat(sol[:q], n)
        K = sol[q:].reshape(n, m).T.copy()  # inverse of column-stacked vec
        history.append((P, K))
        if P_prev is not None and np.linalg.norm(P - P_prev) < tol:
            return PIResult(P, K, it, True, rank, history, reason="‖P_k − P_{k−1}‖_F < tol")
        P_prev = P
    return PIResult(P, K, max_iter, False, rank, history,
                    reason=f"no convergence within max_iter = {max_iter}")


def kleinman(
    A: np.ndarray,
    B: np.ndarray,
    Q: np.ndarray,
    R: np.ndarray,
    K0: np.ndarray,
    *,
    tol: float = 1e-10,
    max_iter: int = 50,
) -> PIResult:
    """Model-based Kleinman (1968) iteration, the reference sequence for :func:`policy_iteration`.

    P_k solves (A − BK_k)ᵀP_k + P_k(A − BK_k) + Q + K_kᵀRK_k = 0 (scipy Lyapunov solver),
    K_{k+1} = R⁻¹BᵀP_k.  Raises :class:`LearningError` if K0 is not stabilizing.
    """
    A = np.atleast_2d(np.asarray(A, dtype=float))
    B = np.atleast_2d(np.asarray(B, dtype=float))
    Q = np.atleast_2d(np.asarray(Q, dtype=float))
    R = np.atleast_2d(np.asarray(R, dtype=float))
    K = np.atleast_2d(np.asarray(K0, dtype=float)).copy()
    if np.max(np.linalg.eigvals(A - B @ K).real) >= 0:
        raise LearningError("Kleinman: K0 does not stabilize A − B K0")
    history: list[tuple[np.ndarray, np.ndarray]] = []
    P_prev = None
    for it in range(1, max_iter + 1):
        Ak = A - B @ K
        P = sla.solve_continuous_lyapunov(Ak.T, -(Q + K.T @ R @ K))
        P = 0.5 * (P + P.T)
        K = np.linalg.solve(R, B.T @ P)
        history.append((P, K))
        if P_prev is not None and np.linalg.norm(P - P_prev) < tol:
            return PIResult(P, K, it, True, None, history, reason="‖P_k − P_{k−1}‖_F < tol")
        P_prev = P
    return PIResult(P, K, max_iter, False, None, history,
                    reason=f"no convergence within max_iter = {max_iter}")
