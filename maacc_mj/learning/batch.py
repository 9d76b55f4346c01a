"""The learners for a whole team at once: stacked 2×2 systems, one set of NumPy calls per step.

SPEC §4.1–4.3. The MAACC-RL controllers learn one gain per agent every control step; the
per-agent functions of :mod:`.error_model`, :mod:`.pi` and :mod:`.hdp` cost ≈ 5 ms per agent
per step in Python. The functions here take the team's systems stacked — ``A``, ``B`` of shape
(n, 2, 2) — and never raise for one agent: each returns per-agent results with NaN where an
agent failed and an integer code (:class:`Code`) saying why. Every function is the batched
form of a per-agent reference and is tested against it (``tests/learning/test_batch.py``);
the results agree to rounding, not bit for bit (batched LAPACK, closed-form 2×2 inverses and
regrouped RK4 sums round differently, ≈ 1e-15 relative).

* :func:`care` — :func:`~.error_model.care_reference`: PBH test, the stable invariant subspace
  of the Hamiltonian (batched ``eig`` of (n, 4, 4)), the same residual check;
* :func:`dare` — :func:`~.error_model.dare_reference`: PBH test, structure-preserving doubling
  (SDA, Chu, Fan & Lin 2005), the same residual check;
* :func:`discretize` — :func:`~.error_model.discretize` (ZOH through a batched ``expm``);
* :class:`ModelDataPlan` / :func:`collect_model_data` — :func:`~.pi.collect_model_data`: the
  same RK4 on the augmented ODE, with the interval integrals written as quadratic forms of the
  stage vector z_k = [e_k, ε(t_k), ε(t_k + h/2), ε(t_k + h)] (every RK4 stage state and input is
  linear in z_k), so one Gram matrix Σ z zᵀ per interval gives all of them; the exploration part
  of that Gram matrix is the same every step and is computed once per run;
* :func:`policy_iteration` — :func:`~.pi.policy_iteration` (least squares by batched QR);
* :func:`hdp` — :func:`~.hdp.hdp` with the LS actor (the controller's): the same sampled
  least-squares sweeps for every agent, converged agents dropped from the working set.
"""
from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum
from typing import Literal

import numpy as np
import scipy.linalg as sla

from .excitation import Excitation
from .pi import sample_grid

__all__ = ["Code", "REASONS", "inv2", "stabilizable", "care", "dare", "discretize", "ModelDataPlan",
           "collect_model_data", "policy_iteration", "hdp"]

I2 = np.eye(2)
#: :func:`dare` polishes its doubling solution with Hewer steps where ‖Ad‖_F exceeds this
HEWER_ABOVE = 10.0


class Code(IntEnum):
    """Per-agent outcome of a batched learner function."""

    OK = 0
    NOT_STABILIZABLE = 1
    NO_SOLUTION = 2  # Riccati: no stable subspace / SDA did not converge
    NON_FINITE = 3
    BAD_RESIDUAL = 4
    RANK = 5  # data or sample basis rank-deficient: refused before iterating
    ITERATION = 6  # a PI least-squares step lost rank / was not finite; HDP: R + BᵀPB singular
    DIVERGED = 7
    NOT_CONVERGED = 8


#: the per-agent reference functions' messages, by code and kind
REASONS = {
    ("care", Code.NOT_STABILIZABLE): "CARE: (A, B) is not stabilizable (PBH test failed)",
    ("care", Code.NO_SOLUTION): "CARE: the Hamiltonian has no stable invariant subspace",
    ("care", Code.NON_FINITE): "CARE: non-finite solution",
    ("care", Code.BAD_RESIDUAL): "CARE: the solution does not satisfy the CARE (ill-conditioned model)",
    ("dare", Code.NOT_STABILIZABLE): "DARE: (Ad, Bd) is not stabilizable (PBH test failed)",
    ("dare", Code.NO_SOLUTION): "DARE: the doubling iteration did not converge",
    ("dare", Code.NON_FINITE): "DARE: non-finite solution",
    ("dare", Code.BAD_RESIDUAL): "DARE: the solution does not satisfy the DARE (ill-conditioned model)",
}


def inv2(M: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(inverse, determinant) of a stack of 2×2 matrices (..., 2, 2), by the adjugate (inf/NaN
    where the determinant is 0)."""
    a, b, c, d = M[..., 0, 0], M[..., 0, 1], M[..., 1, 0], M[..., 1, 1]
    det = a * d - b * c
    adj = np.stack([np.stack([d, -b], -1), np.stack([-c, a], -1)], -2)
    with np.errstate(divide="ignore", invalid="ignore"):
        return adj / det[..., None, None], det


def solve(M: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(x, ok): M x = b for stacked M (n, k, k), b (n, k, r) by LAPACK (pivoted LU: unlike
    :func:`inv2`, accurate for the ill-conditioned 2×2 blocks of a fast ZOH mode); agents whose M
    is not finite or exactly singular get NaN and ok False, the others their solution."""
    ok = _finite(M, b)
    Ms = np.where(ok[:, None, None], M, np.eye(M.shape[-1]))
    bs = np.where(ok[:, None, None], b, 0.0)
    try:
        x = np.linalg.solve(Ms, bs)
    except np.linalg.LinAlgError:  # one of them exactly singular: find it
        x = np.empty(np.broadcast_shapes(bs.shape), dtype=np.result_type(Ms, bs))
        for i in range(len(Ms)):
            try:
                x[i] = np.linalg.solve(Ms[i], bs[i])
            except np.linalg.LinAlgError:
                ok[i] = False
    x[~ok] = np.nan
    return x, ok


def _t(M: np.ndarray) -> np.ndarray:
    return np.swapaxes(M, -1, -2)


def _finite(*arrays: np.ndarray) -> np.ndarray:
    """(n,) True where every array's agent slice is finite."""
    ok = np.ones(len(arrays[0]), dtype=bool)
    for a in arrays:
        ok &= np.isfinite(a.reshape(len(a), -1)).all(axis=1)
    return ok


def _clean(M: np.ndarray, ok: np.ndarray, fill: np.ndarray) -> np.ndarray:
    """M with the agents not ``ok`` replaced by ``fill`` (so LAPACK never sees NaN)."""
    return np.where(ok[:, None, None], M, fill)


def stabilizable(A: np.ndarray, B: np.ndarray, *, discrete: bool = False, tol: float = 1e-9) -> np.ndarray:
    """(n,) PBH test of :func:`~.error_model.is_stabilizable` for stacked 2×2 (A, B)."""
    ok = _finite(A, B)
    A_ = _clean(A, ok, np.zeros((2, 2)))
    B_ = _clean(B, ok, I2).astype(complex)
    lam = np.linalg.eigvals(A_)
    for j in range(2):
        lj = lam[:, j]
        unstable = np.abs(lj) >= 1.0 - tol if discrete else lj.real >= -tol
        M = np.concatenate([A_ - lj[:, None, None] * I2, B_], axis=2)
        sv = np.linalg.svd(M, compute_uv=False)
        scale = np.maximum(sv[:, 0], 1.0)
        full = np.sum(sv > tol * scale[:, None], axis=1) >= 2
        ok &= ~unstable | full
    return ok


def care(A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(P, K, code) of the CARE AᵀP + PA − PBR⁻¹BᵀP + Q = 0 for stacked (A, B) (n, 2, 2);
    K = R⁻¹BᵀP (u = −K e). P, K are NaN where code ≠ OK (see :func:`~.error_model.care_reference`)."""
    n = len(A)
    code = np.full(n, Code.OK, dtype=int)
    stab = stabilizable(A, B)
    code[~stab] = Code.NOT_STABILIZABLE
    A_ = _clean(A, stab, -I2)
    B_ = _clean(B, stab, I2)
    Rinv = np.linalg.inv(R)
    G = B_ @ Rinv @ _t(B_)
    Z = np.empty((n, 4, 4))
    Z[:, :2, :2], Z[:, :2, 2:] = A_, -G
    Z[:, 2:, :2], Z[:, 2:, 2:] = -Q, -_t(A_)
    w, V = np.linalg.eig(Z)
    order = np.argsort(w.real, axis=1)
    wr = np.take_along_axis(w.real, order, axis=1)
    split = (wr[:, 1] < 0) & (wr[:, 2] > 0)
    X = np.take_along_axis(V, order[:, None, :2], axis=2)  # (n, 4, 2): the stable subspace
    X1, X2 = X[:, :2], X[:, 2:]
    Pt, solved = solve(_t(X1), _t(X2))  # P = X2 X1⁻¹
    split &= solved
    P = np.where(split[:, None, None], _t(Pt).real, 0.0)
    P = 0.5 * (P + _t(P))
    code[stab & ~split] = Code.NO_SOLUTION
    fin = np.isfinite(P).all(axis=(1, 2))
    code[(code == Code.OK) & ~fin] = Code.NON_FINITE
    P = np.where(fin[:, None, None], P, 0.0)
    K = Rinv @ _t(B_) @ P
    res = _t(A_) @ P + P @ A_ - P @ B_ @ K + Q
    nP, nA, nB = (np.linalg.norm(M, axis=(1, 2)) for M in (P, A_, B_))
    bad = ~np.isfinite(K).all(axis=(1, 2)) | (
        np.linalg.norm(res, axis=(1, 2)) > 1e-6 * np.maximum(1.0, nP) * np.maximum.reduce(
            [np.ones(n), nA, nB ** 2 * nP]))
    code[(code == Code.OK) & bad] = Code.BAD_RESIDUAL
    fail = code != Code.OK
    P[fail], K[fail] = np.nan, np.nan
    return P, K, code


def dare(Ad: np.ndarray, Bd: np.ndarray, Q: np.ndarray, R: np.ndarray, *, max_iter: int = 64,
         rtol: float = 1e-15) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(P, L, code) of the DARE AᵀPA − P − AᵀPB(R + BᵀPB)⁻¹BᵀPA + Q = 0 for stacked (Ad, Bd);
    L = −(R + BᵀPB)⁻¹BᵀPA (u = L e). Structure-preserving doubling: H_k is the 2^k-th iterate
    of the Riccati difference equation from 0, so it converges quadratically whenever the
    stabilizing solution exists (stabilizable (A, B), Q ≻ 0). NaN where code ≠ OK (see
    :func:`~.error_model.dare_reference`)."""
    n = len(Ad)
    code = np.full(n, Code.OK, dtype=int)
    stab = stabilizable(Ad, Bd, discrete=True)
    code[~stab] = Code.NOT_STABILIZABLE
    A = _clean(Ad, stab, 0.5 * I2)
    B = _clean(Bd, stab, I2)
    Rinv = np.linalg.inv(R)
    Ak, Gk, Hk = A.copy(), B @ Rinv @ _t(B), np.broadcast_to(Q, (n, 2, 2)).copy()
    done = ~stab
    with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
        for _ in range(max_iter):
            live = ~done
            if not live.any():
                break
            a, g, h = Ak[live], Gk[live], Hk[live]
            Winv, _ = solve(I2 + g @ h, np.broadcast_to(I2, (len(a), 2, 2)))
            aW = a @ Winv
            h_new = h + _t(a) @ h @ Winv @ a
            Gk[live] = g + aW @ g @ _t(a)
            Ak[live] = aW @ a
            Hk[live] = h_new
            change = np.linalg.norm(h_new - h, axis=(1, 2))
            fin = np.isfinite(h_new).all(axis=(1, 2))
            idx = np.flatnonzero(live)
            stop = ~fin | (change <= rtol * np.linalg.norm(h_new, axis=(1, 2)))
            done[idx[stop]] = True
        code[~done] = Code.NO_SOLUTION
        P = 0.5 * (Hk + _t(Hk))
        fin = np.isfinite(P).all(axis=(1, 2))
        code[(code == Code.OK) & ~fin] = Code.NON_FINITE
        P = np.where(fin[:, None, None], P, 0.0)

        def gain_residual(P: np.ndarray, idx: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
            a, b = (A, B) if idx is None else (A[idx], B[idx])
            BtP = _t(b) @ P
            L = -solve(R + BtP @ b, BtP @ a)[0]
            res = _t(a) @ P @ a - P + Q + _t(a) @ P @ b @ L
            return L, np.linalg.norm(res, axis=(1, 2))

        L, r = gain_residual(P)
        # Hewer's (Newton's) steps polish SDA's P where A is large (ZOH of a fast mode: SDA's
        # products of ‖A‖² ≈ 1e12 leave P with ≈ 1e-5 relative error; with ‖A‖ ≤ 10 SDA alone is
        # at rounding): from a stabilizing L, P⁺ = A_clᵀP⁺A_cl + Q + LᵀRL (A_cl = A + BL) is
        # monotone and quadratically convergent, solved as (I − A_clᵀ⊗A_clᵀ) vec P⁺ = vec(·)
        big = np.flatnonzero((code == Code.OK) & (np.linalg.norm(A, axis=(1, 2)) > HEWER_ABOVE))
        for _ in range(2 if big.size else 0):
            a, b, l_ = A[big], B[big], L[big]
            Acl = a + b @ l_
            fin = _finite(Acl)
            rho = np.full(big.size, np.inf)
            rho[fin] = np.abs(np.linalg.eigvals(Acl[fin])).max(axis=1)
            Kr = np.eye(4) - np.einsum("nca,ndb->nabcd", Acl, Acl).reshape(big.size, 4, 4)
            Pn, ok = solve(Kr, (Q + _t(l_) @ R @ l_).reshape(big.size, 4, 1))
            Pn = Pn.reshape(big.size, 2, 2)
            Pn = 0.5 * (Pn + _t(Pn))
            Ln, rn = gain_residual(Pn, big)
            take = ok & (rho < 1.0) & _finite(Ln)
            P[big[take]], L[big[take]], r[big[take]] = Pn[take], Ln[take], rn[take]
        scale = np.maximum(1.0, np.linalg.norm(P, axis=(1, 2))) * np.maximum(1.0, np.linalg.norm(A, axis=(1, 2))) ** 2
        bad = ~np.isfinite(L).all(axis=(1, 2)) | ~(r <= 1e-6 * scale)
    code[(code == Code.OK) & bad] = Code.BAD_RESIDUAL
    fail = code != Code.OK
    P[fail], L[fail] = np.nan, np.nan
    return P, L, code


def discretize(A: np.ndarray, B: np.ndarray, dt: float,
               method: Literal["zoh", "euler"] = "zoh") -> tuple[np.ndarray, np.ndarray]:
    """Stacked :func:`~.error_model.discretize` (ZOH: one batched ``scipy.linalg.expm``)."""
    if not dt > 0:
        raise ValueError(f"dt must be positive, got {dt}")
    if method == "euler":
        return I2 + A * dt, B * dt
    if method != "zoh":
        raise ValueError(f"unknown discretization method {method!r} (use 'zoh' or 'euler')")
    n = len(A)
    # A = 0 (the consistent model): [[0, B], [0, 0]] is nilpotent, its exponential is exactly
    # Ad = I, Bd = B dt; the other agents through one batched expm
    Ad = np.broadcast_to(I2, (n, 2, 2)).copy()
    Bd = B * dt
    rest = np.flatnonzero(np.any(A != 0, axis=(1, 2)) | ~_finite(A, B))
    if rest.size:
        M = np.zeros((rest.size, 4, 4))
        M[:, :2, :2], M[:, :2, 2:] = A[rest], B[rest]
        ok = _finite(M)
        E = sla.expm(np.where(ok[:, None, None], M, 0.0) * dt)
        E[~ok] = np.nan
        Ad[rest], Bd[rest] = E[:, :2, :2], E[:, :2, 2:]
    return Ad, Bd


# --------------------------------------------------------------------------- PI data (SPEC §4.2)
#: (a, b) of the quadratic basis ē = [e₁², e₁e₂, e₂²] and the full e⊗e order [11, 12, 21, 22]
_PAIRS = ((0, 0), (0, 1), (1, 1))
_FULL_COLS = [0, 1, 1, 2]
#: RK4 stage weights and which input sample each stage uses (0: t_k, 1: t_k + h/2, 2: t_k + h)
_W_STAGE = (1.0, 2.0, 2.0, 1.0)
_EPS_STAGE = (0, 1, 1, 2)
#: rows of the (a, b) quadratic forms (a ∈ e, b ∈ [e, u], row a·4 + b) that the data use
_W_ROWS = [0, 1, 5, 2, 3, 6, 7]


def _quad(E: np.ndarray) -> np.ndarray:
    return np.stack([E[..., 0] * E[..., 0], E[..., 0] * E[..., 1], E[..., 1] * E[..., 1]], axis=-1)


@dataclass(frozen=True, eq=False)
class ModelDataPlan:
    """What :func:`collect_model_data` reuses every control step for one team: the RK4 grid and
    the exploration inputs ε_i of every agent at the three RK4 sample times, and their per-interval
    Gram matrices Σ ε εᵀ (they depend on the seeds and options only)."""

    n_intervals: int
    spi: int  # RK4 steps per interval
    h: float  # RK4 step, s
    eps: np.ndarray  # (n, N, 6): [ε(t_k), ε(t_k + h/2), ε(t_k + h)]
    gram_eps: np.ndarray  # (n, l, 6, 6)

    def subset(self, idx: np.ndarray) -> ModelDataPlan:
        """The plan of the agents ``idx`` only (the plan itself when that is all of them)."""
        idx = np.asarray(idx)
        if idx.size == len(self.eps) and np.array_equal(idx, np.arange(len(self.eps))):
            return self
        return ModelDataPlan(self.n_intervals, self.spi, self.h, self.eps[idx], self.gram_eps[idx])

    @classmethod
    def build(cls, excitations: list[Excitation], *, n_intervals: int, interval_length: float,
              dt: float, t0: float = 0.0) -> ModelDataPlan:
        """The plan for agents excited by ``excitations`` (one per agent, m = 2), on the grid of
        :func:`~.pi.collect_model_data` (h = interval_length / ⌈interval_length / dt⌉)."""
        spi, h, N, tk = sample_grid(n_intervals, interval_length, dt, t0)
        n = len(excitations)
        eps = np.empty((n, N, 6))
        for i, exc in enumerate(excitations):
            for j, tt in enumerate((tk, tk + 0.5 * h, tk + h)):
                eps[i, :, 2 * j:2 * j + 2] = np.asarray(exc(tt), dtype=float).reshape(N, 2)
        er = eps.reshape(n, n_intervals, spi, 6)
        gram = np.einsum("nlki,nlkj->nlij", er, er)
        return cls(n_intervals, spi, h, eps, gram)


def _stage_maps(Ac: np.ndarray, B: np.ndarray, K0: np.ndarray, h: float):
    """RK4 of ė = Ac e + B ε as maps of z = [e, ε₀, ε½, ε₁] (8): the stage states Y_s = C_s z,
    the stage inputs u_s = −K0 Y_s + ε_s = D_s z, and the step e_{k+1} = T e_k + F ε-part."""
    n = len(Ac)
    sel = np.zeros((4, 2, 8))
    for j in range(4):
        sel[j, :, 2 * j:2 * j + 2] = I2
    C1 = np.broadcast_to(sel[0], (n, 2, 8))
    Kc1 = Ac @ C1 + B @ sel[1]
    C2 = C1 + 0.5 * h * Kc1
    Kc2 = Ac @ C2 + B @ sel[2]
    C3 = C1 + 0.5 * h * Kc2
    Kc3 = Ac @ C3 + B @ sel[2]
    C4 = C1 + h * Kc3
    Kc4 = Ac @ C4 + B @ sel[3]
    step = C1 + (h / 6.0) * (Kc1 + 2.0 * Kc2 + 2.0 * Kc3 + Kc4)
    C = np.stack([C1, C2, C3, C4], axis=1)  # (n, 4, 2, 8)
    D = -K0[:, None] @ C + sel[1 + np.array(_EPS_STAGE)][None]
    return C, D, step[:, :, :2], step[:, :, 2:]


def collect_model_data(A: np.ndarray, B: np.ndarray, K0: np.ndarray, e0: np.ndarray,
                       plan: ModelDataPlan) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Stacked :func:`~.pi.collect_model_data`: (δ_ee, I_ee, I_eu) of shapes (n, l, 3), (n, l, 3),
    (n, l, 4) for ė = A e + B u, u = −K0 e + ε_i(t), from e0 (n, 2), on the plan's grid."""
    n = len(A)
    l, spi, h = plan.n_intervals, plan.spi, plan.h
    N = l * spi
    Ac = A - B @ K0
    C, D, T, F = _stage_maps(Ac, B, K0, h)
    # e_{k+1} = T e_k + b_k, b_k = F ε_k: all N steps by doubling (log₂ N batched products)
    y = plan.eps @ _t(F)  # (n, N, 2)
    y[:, 0] += (T @ e0[:, :, None])[:, :, 0]
    Tp, s = T, 1
    while s < N:
        y[:, s:] += y[:, :-s] @ _t(Tp)
        Tp, s = Tp @ Tp, 2 * s
    E = np.concatenate([e0[:, None, :], y], axis=1)  # (n, N + 1, 2)
    # per-interval Gram matrices of z_k = [e_k, ε_k] (k = 0 … N − 1): the e rows by one
    # batched product, the ε block from the plan
    z = np.concatenate([E[:, :N], plan.eps], axis=2).reshape(n, l, spi, 8)
    top = _t(z[..., :2]) @ z  # (n, l, 2, 8)
    G = np.empty((n, l, 8, 8))
    G[..., :2, :] = top
    G[..., 2:, :2] = _t(top[..., 2:])
    G[..., 2:, 2:] = plan.gram_eps
    # the integrands' quadratic forms: (h/6) Σ_s w_s C_s[a]ᵀ C_s[b] and C_s[a]ᵀ D_s[c]
    w = (h / 6.0) * np.asarray(_W_STAGE)
    CY = np.concatenate([C, D], axis=2)  # (n, 4, 4, 8): the stage rows of [e₁, e₂, u₁, u₂]
    W = (_t(w[:, None] * C.reshape(n, 4, 16)) @ CY.reshape(n, 4, 32)).reshape(n, 2, 8, 4, 8)
    Wq = W.transpose(0, 1, 3, 2, 4).reshape(n, 8, 64)[:, _W_ROWS]  # ē's pairs (11, 12, 22), then e⊗u
    Iq = G.reshape(n, l, 64) @ _t(Wq)
    qb = _quad(E[:, ::spi])
    return np.diff(qb, axis=1), Iq[..., :3], Iq[..., 3:]


def data_rank(I_ee: np.ndarray, I_eu: np.ndarray, rtol: float = 1e-9) -> np.ndarray:
    """(n,) :meth:`~.pi.PIData.rank` for stacked data: rank of the column-normalized [I_ee, I_eu]."""
    M = np.concatenate([I_ee, I_eu], axis=2)
    norms = np.linalg.norm(M, axis=1, keepdims=True)
    norms[norms == 0] = 1.0
    M = M / norms
    ok = _finite(M)
    sv = np.linalg.svd(np.where(ok[:, None, None], M, 0.0), compute_uv=False)
    top = sv[:, :1]
    r = np.sum(sv > rtol * top, axis=1)
    r[(top[:, 0] == 0) | ~ok] = 0
    return r


def policy_iteration(delta_ee: np.ndarray, I_ee: np.ndarray, I_eu: np.ndarray, K0: np.ndarray,
                     Q: np.ndarray, R: np.ndarray, *, tol: float = 1e-10, max_iter: int = 20,
                     rank_rtol: float = 1e-9):
    """Stacked :func:`~.pi.policy_iteration` (Jiang & Jiang 2012, n = m = 2).

    Returns (P, K, iterations, converged, rank, code): P, K (n, 2, 2) the last iterate (NaN where
    the learner refused: code RANK — rank [I_ee, I_eu] < 7 — or ITERATION — a Θ_k least-squares
    step not of full rank or not finite), ``converged`` where ‖P_k − P_{k−1}‖_F < tol.

    Θ_k = [δ_ee, −2 I_ee(I⊗K_kᵀR) − 2 I_eu(I⊗R)] and Ξ_k = −I_ee vec(Q + K_kᵀRK_k) are the data
    D = [δ_ee, I_ee, I_eu] (l × 11) times a small matrix of K_k: Θ_k = D M_k, Ξ_k = D m_k. With
    D = Q_D R_D once, every iteration's least squares min ‖Θ_k x − Ξ_k‖ is the 11 × 7 problem
    min ‖R_D M_k x − R_D m_k‖ (Q_D has orthonormal columns), solved by QR."""
    n = len(K0)
    need = 7
    rank = data_rank(I_ee, I_eu, rank_rtol)
    code = np.full(n, Code.OK, dtype=int)
    code[rank < need] = Code.RANK
    D = np.concatenate([delta_ee, I_ee[..., _FULL_COLS], I_eu], axis=2)  # (n, l, 11)
    finD = _finite(D)
    code[(code == Code.OK) & ~finD] = Code.ITERATION
    Rd: np.ndarray = np.asarray(np.linalg.qr(np.where(finD[:, None, None], D, 0.0), mode="r"))  # (n, ≤11, 11)
    Mk = np.zeros((n, 11, need))
    Mk[:, :3, :3] = np.eye(3)
    Mk[:, 7:, 3:] = -2.0 * np.kron(I2, R)
    mk = np.zeros((n, 11, 1))
    K = np.array(K0, dtype=float, copy=True)
    P = np.full((n, 2, 2), np.nan)
    iters = np.zeros(n, dtype=int)
    converged = np.zeros(n, dtype=bool)
    live = code == Code.OK
    ws = np.arange(n)  # the working set: agents still iterating, and a few finished ones
    if not live.all():
        ws, Rd, Mk, mk, live = ws[live], Rd[live], Mk[live], mk[live], live[live]
    k = K[ws]
    P_prev = np.full((ws.size, 2, 2), np.nan)
    eps_rank = np.finfo(float).eps * 11
    for it in range(1, max_iter + 1):
        if not live.any():
            break
        KtR = _t(k) @ R
        Mk[:, 3:5, 3:5] = Mk[:, 5:7, 5:7] = -2.0 * KtR
        mk[:, 3:7, 0] = -_t(Q + KtR @ k).reshape(-1, 4)  # −vec(Q + KᵀRK), column-stacked
        C = Rd @ Mk
        Qc, Rc = np.linalg.qr(C)
        dg = np.abs(np.diagonal(Rc, axis1=1, axis2=2))
        ok = np.all(dg > eps_rank * dg.max(axis=1, keepdims=True), axis=1) & np.isfinite(dg).all(axis=1)
        Rs = np.where(ok[:, None, None], Rc, np.eye(need))
        sol = np.linalg.solve(Rs, _t(Qc) @ (Rd @ mk))[:, :, 0]
        ok &= np.isfinite(sol).all(axis=1)
        Pn = np.empty((ws.size, 2, 2))
        Pn[:, 0, 0], Pn[:, 1, 1] = sol[:, 0], sol[:, 2]
        Pn[:, 0, 1] = Pn[:, 1, 0] = 0.5 * sol[:, 1]
        done = np.linalg.norm(Pn - P_prev, axis=(1, 2)) < tol  # NaN (first step) is False
        step = live.copy()
        bad, good = step & ~ok, step & ok
        iters[ws[step]] = it
        code[ws[bad]] = Code.ITERATION
        P[ws[good]] = Pn[good]
        k = np.where(good[:, None, None], _t(sol[:, 3:].reshape(-1, 2, 2)), k)
        K[ws[good]] = k[good]
        P_prev = np.where(good[:, None, None], Pn, P_prev)
        converged[ws[good & done]] = True
        live &= ~(bad | (good & done))
        if live.sum() <= 0.75 * live.size and live.any():  # drop the finished agents
            ws, Rd, Mk, mk, k, P_prev, live = ws[live], Rd[live], Mk[live], mk[live], k[live], P_prev[live], live[live]
    fail = code != Code.OK
    P[fail] = K[fail] = np.nan
    return P, K, iters, converged, rank, code


# --------------------------------------------------------------------------- HDP (SPEC §4.3)
def hdp_basis(X: np.ndarray) -> np.ndarray:
    """ρ(e) = σ(e) = [e₁, e₂, e₁², 2e₁e₂, e₂²] (:func:`~.hdp.hdp_basis` for n = 2)."""
    return np.stack([X[..., 0], X[..., 1], X[..., 0] * X[..., 0], 2.0 * X[..., 0] * X[..., 1],
                     X[..., 1] * X[..., 1]], axis=-1)


def hdp(Ad: np.ndarray, Bd: np.ndarray, Q: np.ndarray, R: np.ndarray, states: np.ndarray, *,
        alpha: float = 1.0, tol: float = 1e-10, max_sweeps: int = 5000, diverge_at: float = 1e10):
    """Stacked :func:`~.hdp.hdp` (LS actor, n = m = 2) on each agent's sampled ``states`` (n, N_t, 2).

    Returns (P, L, sweeps, code): P (n, 2, 2) the critic's quadratic part, L (n, 2, 2) the gain
    u = L e (NaN where code is RANK: the sample basis has rank < 5); code OK (converged,
    ‖Δw_c‖ < tol), ITERATION (R + BᵀPB singular), DIVERGED or NOT_CONVERGED — for these P, L
    are the last iterate, as the reference returns them.

    Every sweep is the reference's sampled least-squares sweep, with the algebra done in the
    5-dimensional feature space instead of over the N_t samples. With S the (N_t × 5) basis
    matrix (full column rank, checked) and S⁺ its pseudo-inverse, the samples X are S's first
    two columns, so S⁺X = [I; 0]; the greedy targets are U = −(X AᵀPB + 1·½gᵀB)(R + BᵀPB)⁻ᵀ, so
    the actor's fit is W = S⁺U = −[F; 0]ᵀ-blocks − ½ c fᵀ with [F, f] = (R + BᵀPB)⁻¹[BᵀPA, Bᵀg]
    and c = S⁺1; the next states are Xn = S Z with Z = [Aᵀ; 0] + W Bᵀ, and the critic's target
    d = xᵀQx + σᵀ(W R Wᵀ + Z P Zᵀ)σ + σᵀZg has the fit S⁺d = S⁺(xᵀQx) + Z g + Σ_ab M_ab T_ab
    with the moment tensor T_ab = S⁺(S_a ∘ S_b). So a sweep costs O(5³) per agent, not O(N_t)."""
    if not 0.0 < alpha <= 1.0:
        raise ValueError(f"alpha must be in (0, 1], got {alpha}")
    n = len(Ad)
    X = np.asarray(states, dtype=float)
    S = hdp_basis(X)  # (n, N, 5)
    code = np.full(n, Code.OK, dtype=int)
    rank = np.linalg.matrix_rank(S)
    code[rank < 5] = Code.RANK
    sweeps = np.zeros(n, dtype=int)
    W_out = np.full((n, 5, 2), np.nan)
    w_out = np.full((n, 5), np.nan)
    pidx = np.array([[2, 3], [3, 4]])
    ws = np.flatnonzero(code == Code.OK)  # the working set
    if ws.size:
        A, B, Sw = Ad[ws], Bd[ws], S[ws]
        Spinv = np.linalg.pinv(Sw)  # (k, 5, N)
        Xw = X[ws]
        s0 = (Spinv @ np.sum((Xw @ Q) * Xw, axis=2)[:, :, None])[:, :, 0]  # S⁺(xᵀQx)
        c1 = Spinv.sum(axis=2)  # S⁺1
        T = np.einsum("kcj,kja,kjb->kabc", Spinv, Sw, Sw).reshape(ws.size, 25, 5)  # T_ab, (a, b) flat
        At = _t(A)
        Bt = _t(B)
        Zc = np.zeros((ws.size, 5, 2))
        Zc[:, :2] = At
        BA = np.concatenate([B, A], axis=2)  # for BᵀP[B, A] in one product
        RP = np.zeros((ws.size, 4, 4))  # diag(R, P), P filled every sweep
        RP[:, :2, :2] = R
        w_c = np.zeros((ws.size, 5))
        W_a = np.zeros((ws.size, 5, 2))
        alive = np.ones(ws.size, dtype=bool)
        tol2, diverge2 = tol * tol, diverge_at * diverge_at
        with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
            for sweep in range(1, max_sweeps + 1):
                P = w_c[:, pidx]
                g = w_c[:, :2, None]
                BtX = Bt @ np.concatenate([P @ BA, g], axis=2)  # [BᵀPB, BᵀPA, Bᵀg] (k, 2, 5)
                H = R + BtX[:, :, :2]
                rhs = BtX[:, :, 2:]
                try:
                    Ff = np.linalg.solve(H, rhs)
                    singular = None
                except np.linalg.LinAlgError:  # some R + BᵀPB exactly singular: find which
                    Ff, solved = solve(H, rhs)
                    singular = alive & ~solved
                    Ff = np.where(solved[:, None, None], Ff, 0.0)
                W_ls = -0.5 * c1[:, :, None] * Ff[:, None, :, 2]
                W_ls[:, :2] -= _t(Ff[:, :, :2])
                W_new = W_ls if alpha == 1.0 else (1.0 - alpha) * W_a + alpha * W_ls
                W_a = W_new if singular is None else np.where(singular[:, None, None], W_a, W_new)
                Z = Zc + W_a @ Bt
                Y = np.concatenate([W_a, Z], axis=2)  # M = W R Wᵀ + Z P Zᵀ = Y diag(R, P) Yᵀ
                RP[:, 2:, 2:] = P
                M = Y @ RP @ _t(Y)
                w_new = s0 + (Z @ g)[:, :, 0] + (M.reshape(-1, 1, 25) @ T)[:, 0]  # Σ_ab M_ab T_ab
                dw = w_new - w_c
                dw2 = np.einsum("ki,ki->k", dw, dw)  # ‖Δw_c‖²
                w_c = w_new if singular is None else np.where(singular[:, None], w_c, w_new)
                bad = ~(np.einsum("ki,ki->k", w_c, w_c) <= diverge2)  # NaN / inf / too large
                finish = alive & (bad | (dw2 < tol2))
                if singular is not None:
                    finish |= singular
                if finish.any():
                    if singular is not None:
                        bad &= ~singular
                        code[ws[singular]] = Code.ITERATION
                    fi = ws[finish]
                    sweeps[fi] = sweep
                    code[ws[alive & bad]] = Code.DIVERGED
                    w_out[fi], W_out[fi] = w_c[finish], W_a[finish]
                    alive &= ~finish
                    if not alive.any():
                        break
                    if alive.sum() <= 0.75 * alive.size:  # drop the finished agents
                        keep = alive
                        ws, A, B, Bt, s0, c1, T, Zc, BA, RP = (  # type: ignore[assignment]
                            x[keep] for x in (ws, A, B, Bt, s0, c1, T, Zc, BA, RP))
                        w_c, W_a, alive = w_c[keep], W_a[keep], alive[keep]
            else:
                rest = ws[alive]
                sweeps[rest] = max_sweeps
                code[rest] = Code.NOT_CONVERGED
                w_out[rest], W_out[rest] = w_c[alive], W_a[alive]
    P = w_out[:, pidx]
    L = _t(W_out[:, :2, :])
    return P, L, sweeps, code
