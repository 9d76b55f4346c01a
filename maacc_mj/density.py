"""Risk density and sensing function (SPEC §1; thesis eqs. 2.5, 2.7, 2.10–2.12).

φ(q, t) = φ0 + Σ_h g_h(q, t),  g_h = exp(−½[(q_x−q̄_hx)²/β_x² + (q_y−q̄_hy)²/β_y²])

and its **correct** time derivative (SPEC §1; the thesis's formula after 3.16 is wrong):

∂_tφ = Σ_h g_h [ (q_x−q̄_hx) q̄̇_hx/β_x² + (q_y−q̄_hy) q̄̇_hy/β_y² ].

A :class:`RiskDensity` is a frozen snapshot at one instant: the targets' positions and
velocities at that instant. Use :meth:`RiskDensity.advanced` to move the snapshot along
straight lines q̄(t + dt) = q̄ + v dt (used by tests and by simple target models).
"""
from __future__ import annotations

import math
import threading
from dataclasses import dataclass, field
from typing import Any, cast

import numpy as np

__all__ = ["RiskDensity", "Sensing"]


#: per-thread scratch buffers for the large temporaries of the hot paths (re-used across calls:
#: fresh multi-100-kB arrays are mmap-backed and cost a page fault per page on every call)
_TLS = threading.local()
_SCRATCH_MAX = 1 << 20  # elements per slot; larger requests get a fresh array


def _scratch(slot: str, shape: tuple[int, ...], dtype=np.float64) -> np.ndarray:
    """An uninitialized array of ``shape`` for temporaries; the same memory is handed out again
    for ``slot`` on this thread's next call, so callers must not return (views of) it."""
    size = math.prod(shape)
    if size > _SCRATCH_MAX:
        return np.empty(shape, dtype=dtype)
    pool: dict[Any, np.ndarray] = _TLS.__dict__
    key = (slot, np.dtype(dtype).char)
    buf = pool.get(key)
    if buf is None or buf.size < size:
        buf = np.empty(max(size, 1024), dtype=dtype)
        pool[key] = buf
    return buf[:size].reshape(shape)


#: points per chunk of :meth:`RiskDensity._phi_and_dphi_runs` (at least), and the (points ×
#: targets) evaluations per chunk it aims at: the size of its one work block
CHUNK_POINTS = 1024
CHUNK_EVALUATIONS = 1 << 16
#: up to this many targets that some element may leave out are still evaluated at every point
#: (one pass each beats the chunked product for so few; see _phi_and_dphi_runs)
FEW_TARGETS = 4


def _finite_positive(name: str, value: float) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a real number, got {value!r}") from None
    if not math.isfinite(v) or v <= 0.0:
        raise ValueError(f"{name} must be finite and > 0, got {value!r}")
    return v


def _readonly(a: np.ndarray) -> np.ndarray:
    a = np.array(a, dtype=np.float64, copy=True)
    a.setflags(write=False)
    return a


@dataclass(frozen=True)
class RiskDensity:
    """Frozen snapshot of the risk density φ(·, t) (SPEC §1, thesis 2.10–2.12).

    Parameters
    ----------
    phi0:
        Constant background density φ0 ≥ 0.
    beta:
        Gaussian widths (β_x, β_y) > 0 (metres).
    target_positions:
        (L, 2) target positions q̄_h at this instant; L = 0 allowed (static φ ≡ φ0).
    target_velocities:
        (L, 2) target velocities q̄̇_h at this instant (default zeros).
    """

    phi0: float
    beta: tuple[float, float]
    target_positions: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    target_velocities: np.ndarray | None = None

    def __post_init__(self) -> None:
        try:
            phi0 = float(self.phi0)
        except (TypeError, ValueError):
            raise ValueError(f"phi0 must be a real number, got {self.phi0!r}") from None
        if not math.isfinite(phi0) or phi0 < 0.0:
            raise ValueError(f"phi0 must be finite and >= 0, got {self.phi0!r}")
        b = np.asarray(self.beta, dtype=np.float64).reshape(-1)
        if b.shape != (2,):
            raise ValueError(f"beta must be a pair (beta_x, beta_y), got {self.beta!r}")
        bx = _finite_positive("beta[0] (beta_x)", b[0])
        by = _finite_positive("beta[1] (beta_y)", b[1])
        pos = np.asarray(self.target_positions, dtype=np.float64)
        if pos.size == 0:
            pos = np.zeros((0, 2))
        if pos.ndim == 1 and pos.shape == (2,):
            pos = pos[None, :]
        if pos.ndim != 2 or pos.shape[1] != 2:
            raise ValueError(f"target_positions must have shape (L, 2), got {pos.shape}")
        if not np.all(np.isfinite(pos)):
            raise ValueError("target_positions must be finite")
        if self.target_velocities is None:
            vel = np.zeros_like(pos)
        else:
            vel = np.asarray(self.target_velocities, dtype=np.float64)
            if vel.size == 0:
                vel = np.zeros((0, 2))
            if vel.ndim == 1 and vel.shape == (2,):
                vel = vel[None, :]
        if vel.shape != pos.shape:
            raise ValueError(
                f"target_velocities must have the same shape as target_positions {pos.shape}, got {vel.shape}"
            )
        if not np.all(np.isfinite(vel)):
            raise ValueError("target_velocities must be finite")
        object.__setattr__(self, "phi0", phi0)
        object.__setattr__(self, "beta", (bx, by))
        object.__setattr__(self, "target_positions", _readonly(pos))
        object.__setattr__(self, "target_velocities", _readonly(vel))

    # ------------------------------------------------------------------ helpers
    @property
    def n_targets(self) -> int:
        return int(self.target_positions.shape[0])

    @property
    def length_scale(self) -> float:
        """Smallest Gaussian width min(β_x, β_y): the scale the quadrature must resolve."""
        return min(self.beta)

    def advanced(self, dt: float) -> "RiskDensity":
        """Snapshot at t + dt with targets moved in straight lines: q̄ + v dt (same v)."""
        return RiskDensity(
            self.phi0, self.beta, self.target_positions + dt * cast(np.ndarray, self.target_velocities),
            self.target_velocities,
        )

    def _check_q(self, q: np.ndarray) -> np.ndarray:
        q = np.asarray(q, dtype=np.float64)
        if q.ndim == 0 or q.shape[-1] != 2:
            raise ValueError(f"q must have shape (..., 2), got {q.shape}")
        return q

    # ------------------------------------------------------------------ values
    def phi(self, q: np.ndarray) -> np.ndarray:
        """φ(q) (thesis 2.10–2.12), vectorized over q of shape (..., 2)."""
        return self.phi_and_dphi(q)[0]

    def dphi_dt(self, q: np.ndarray) -> np.ndarray:
        """∂_tφ(q) — the corrected formula of SPEC §1 (not the thesis's)."""
        return self.phi_and_dphi(q)[1]

    def phi_and_dphi(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(φ(q), ∂_tφ(q)) sharing the Gaussian evaluations (SPEC §1):
        ∂_tφ = Σ_h g_h [(q_x−q̄_hx) q̄̇_hx/β_x² + (q_y−q̄_hy) q̄̇_hy/β_y²]."""
        q = self._check_q(q)
        if self.n_targets == 0:
            return np.full(q.shape[:-1], self.phi0), np.zeros(q.shape[:-1])
        P = q.reshape(-1, 2)
        phi, dphi = self._phi_and_dphi_xy(np.ascontiguousarray(P[:, 0]), np.ascontiguousarray(P[:, 1]))
        return phi.reshape(q.shape[:-1]), dphi.reshape(q.shape[:-1])

    def _add_target(self, h: int, qx: np.ndarray, qy: np.ndarray, phi: np.ndarray, dphi: np.ndarray) -> None:
        """phi += g_h, dphi += ∂_t g_h at the points (qx, qy) (P,), with (P,) work buffers."""
        bx, by = self.beta
        tx, ty = self.target_positions[h]
        tv = cast(np.ndarray, self.target_velocities)
        shape = qx.shape
        dx = np.subtract(qx, tx, out=_scratch("phi.dx", shape))
        dy = np.subtract(qy, ty, out=_scratch("phi.dy", shape))
        e = np.multiply(dx, dx, out=_scratch("phi.e", shape))
        e *= -0.5 / (bx * bx)
        t = np.multiply(dy, dy, out=_scratch("phi.t", shape))
        t *= -0.5 / (by * by)
        e += t
        g = np.exp(e, out=e)
        phi += g
        dx *= tv[h, 0] / (bx * bx)
        dy *= tv[h, 1] / (by * by)
        dx += dy
        dx *= g
        dphi += dx

    def _phi_and_dphi_xy(self, qx: np.ndarray, qy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`phi_and_dphi` on 1-D coordinate arrays (P,), (P,): one target at a time, so
        the work memory is (P,), never (targets × P)."""
        phi = np.full(qx.shape, self.phi0)
        dphi = np.zeros(qx.shape)
        for h in range(self.n_targets):
            self._add_target(h, qx, qy, phi, dphi)
        return phi, dphi

    def skip_bound(self, dist: np.ndarray) -> np.ndarray:
        """Upper bound of a target's term in φ (and, in units of |q̄̇|/min(β), in ∂_tφ) at
        every point at least ``dist`` from it: e^{−d²/(2 max(β)²)} · max(1, d / min(β))."""
        d = np.maximum(dist, 0.0)
        out = d / max(self.beta)
        out *= out
        out *= -0.5
        np.exp(out, out=out)
        out *= np.maximum(1.0, d / min(self.beta))
        return out

    def _phi_and_dphi_runs(self, qx: np.ndarray, qy: np.ndarray, start: np.ndarray, count: np.ndarray,
                           centers: np.ndarray, radii: np.ndarray, cutoff: float) -> tuple[np.ndarray, np.ndarray]:
        """(φ, ∂_tφ) at points (qx, qy) (P,) that come in runs ``[start[e], start[e] + count[e])``,
        one per element e with bounding disc (``centers`` (E, 2), ``radii`` (E,)), the runs
        covering every point once.

        A target whose :meth:`skip_bound` reaches ``cutoff`` at every element is added over
        all points (one (P,) pass), and so are all when at most :data:`FEW_TARGETS` are left
        (gathering their share would cost more). For the others the elements are taken in
        spatial order (row-major over a grid holding about B = max(:data:`CHUNK_POINTS`,
        :data:`CHUNK_EVALUATIONS` / L) points per square) and their points in chunks of ≈ B;
        a target is left out of a chunk when its :meth:`skip_bound` at the chunk's bounding
        box is below ``cutoff`` (every left-out term then is below ``cutoff`` in φ; 0 leaves
        nothing out). Per chunk the exponents of all its targets are one matrix product
        (B × 5)(5 × L_c) on coordinates about the chunk's corner, and Σ_h g_h (1, q̄̇_h …)
        another: the work memory is one (B × L_c) block, never (targets × points)."""
        P = qx.shape[0]
        phi = np.full(P, self.phi0)
        dphi = np.zeros(P)
        L = self.n_targets
        if L == 0 or P == 0:
            return phi, dphi
        # a target near every element is added over all points at once (contiguous, no gathers)
        tp_all = self.target_positions
        ddx = centers[None, :, 0] - tp_all[:, 0, None]           # (L, E): targets × elements
        ddy = centers[None, :, 1] - tp_all[:, 1, None]
        ddx *= ddx
        ddy *= ddy
        ddx += ddy
        dist = np.sqrt(ddx, out=ddx)
        dist -= radii[None, :]
        whole = np.asarray((self.skip_bound(dist) >= cutoff).all(axis=1))
        if L - int(whole.sum()) <= FEW_TARGETS:   # too few to chunk: a (P,) pass each is cheaper
            whole = np.ones(L, dtype=bool)
        for h in np.flatnonzero(whole):
            self._add_target(int(h), qx, qy, phi, dphi)
        rest = np.flatnonzero(~whole)
        if rest.size == 0:
            return phi, dphi
        L = rest.size
        bx, by = self.beta
        tp = tp_all[rest]
        tv = cast(np.ndarray, self.target_velocities)[rest]
        B = max(CHUNK_POINTS, CHUNK_EVALUATIONS // L)
        lo = centers.min(axis=0)
        span = np.maximum(centers.max(axis=0) - lo, 1e-300)
        g = max(math.sqrt(span[0] * span[1] * B / P), 1e-3 * max(span))     # grid spacing
        nx = int(span[0] // g) + 1
        cell = ((centers[:, 1] - lo[1]) // g) * nx + (centers[:, 0] - lo[0]) // g
        order = np.argsort(cell, kind="stable")
        cnt = count[order]
        ends = np.cumsum(cnt)
        pidx = np.repeat(start[order] - (ends - cnt), cnt)
        pidx += np.arange(P)
        # chunk boundaries on element boundaries, ≈ B points each
        cuts = np.searchsorted(ends, np.arange(B, ends[-1], B), side="left")
        e_bounds = np.unique(np.concatenate(([0], cuts + 1, [order.size])))
        e_bounds = e_bounds[e_bounds <= order.size]
        p_bounds = np.concatenate(([0], ends))[e_bounds]
        c_lo = centers[order] - radii[order, None]
        c_hi = centers[order] + radii[order, None]
        ivx, ivy = 1.0 / (bx * bx), 1.0 / (by * by)
        for k in range(e_bounds.size - 1):
            e0, e1, p0, p1 = e_bounds[k], e_bounds[k + 1], p_bounds[k], p_bounds[k + 1]
            if p1 == p0:
                continue
            blo, bhi = c_lo[e0:e1].min(axis=0), c_hi[e0:e1].max(axis=0)
            gap = np.maximum(np.maximum(blo - tp, tp - bhi), 0.0)          # target to box, per axis
            near = np.flatnonzero(self.skip_bound(np.hypot(gap[:, 0], gap[:, 1])) >= cutoff)
            if near.size == 0:
                continue
            idx = pidx[p0:p1]
            x = qx[idx] - blo[0]
            y = qy[idx] - blo[1]
            t = tp[near] - blo
            A = np.empty((p1 - p0, 5))
            np.multiply(x, x, out=A[:, 0])
            np.multiply(y, y, out=A[:, 1])
            A[:, 2] = x
            A[:, 3] = y
            A[:, 4] = 1.0
            C = np.empty((5, near.size))
            C[0] = -0.5 * ivx
            C[1] = -0.5 * ivy
            C[2] = t[:, 0] * ivx
            C[3] = t[:, 1] * ivy
            C[4] = -0.5 * (t[:, 0] * t[:, 0] * ivx + t[:, 1] * t[:, 1] * ivy)
            E = np.matmul(A, C, out=_scratch("phi.E", (p1 - p0, near.size)))
            np.exp(E, out=E)
            V = np.empty((near.size, 4))
            V[:, 0] = 1.0
            V[:, 1] = tv[near, 0] * ivx
            V[:, 2] = tv[near, 1] * ivy
            V[:, 3] = t[:, 0] * V[:, 1] + t[:, 1] * V[:, 2]
            R = E @ V
            phi[idx] += R[:, 0]
            R[:, 1] *= x
            R[:, 2] *= y
            R[:, 1] += R[:, 2]
            R[:, 1] -= R[:, 3]
            dphi[idx] += R[:, 1]
        return phi, dphi


@dataclass(frozen=True)
class Sensing:
    """Sensing function f(r) = μ exp(−λ r²) (thesis 2.5, 4.12; SPEC §1).

    All methods take the *squared* distance r² = ‖q − p_i‖².
    """

    mu: float = 1.0
    lam: float = 0.5

    def __post_init__(self) -> None:
        object.__setattr__(self, "mu", _finite_positive("mu", self.mu))
        object.__setattr__(self, "lam", _finite_positive("lam", self.lam))

    def f(self, r2: np.ndarray) -> np.ndarray:
        """f = μ exp(−λ r²)."""
        return self.mu * np.exp(-self.lam * np.asarray(r2, dtype=np.float64))

    def generalized(self, phi_vals: np.ndarray, r2: np.ndarray) -> np.ndarray:
        """Generalized density φ̃_i = −2 φ ∂f/∂(r²) = 2λμ e^{−λ r²} φ (thesis 2.7, SPEC §1)."""
        return (2.0 * self.lam) * self.f(r2) * np.asarray(phi_vals, dtype=np.float64)
