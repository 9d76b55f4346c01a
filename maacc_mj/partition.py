"""Coverage state of a configuration: cells, centroids, Jacobians, time derivatives (SPEC §2–3).

One call, :func:`compute_coverage`, partitions Ω (bounded Voronoi), fan-triangulates each
convex cell, integrates with a subdivided collapsed Gauss rule (:mod:`maacc_mj.quadrature`)
and evaluates every density value in one vectorized call.

For a cell density ψ ∈ {φ, φ̃_i} (SPEC §2): m_i = ∫ψ, M_i = ∫qψ, c_i = M_i/m_i.
Derivatives w.r.t. generators (SPEC §3 — *not* the thesis's 3.18, which uses area
integrals): with E_ij = V_i ∩ V_j and d_ij = ‖p_j − p_i‖,

* ∂m_i/∂p_j = ∫_{E_ij} ψ (p_j − q)ᵀ/d_ij ds,   ∂M_i/∂p_j = ∫_{E_ij} ψ q (p_j − q)ᵀ/d_ij ds  (j ≠ i)
* ∂m_i/∂p_i = Σ_j ∫_{E_ij} ψ (q − p_i)ᵀ/d_ij ds + ∫_{V_i} ∂ψ/∂p_i,  likewise ∂M_i/∂p_i with q
  (the area term only for ψ = φ̃_i, where ∂φ̃_i/∂p_i = 2λ (q − p_i)ᵀ φ̃_i; ∂Ω contributes nothing)
* ∂c_i/∂p_k = (∂M_i/∂p_k − c_i ∂m_i/∂p_k)/m_i,
* ∂_t m_i = ∫ ∂_tψ, ∂_t c_i = (∫ q ∂_tψ − c_i ∂_t m_i)/m_i (thesis 3.16–3.17).

H = Σ_i ∫_{V_i} f φ (thesis 2.13) = Σ_i m̃_i/(2λ), since φ̃_i = 2λ f φ.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import List, Literal, NamedTuple, Optional

import numpy as np

from .density import RiskDensity, Sensing
from .geometry import Workspace, voronoi_cells
from .quadrature import segment_quadrature, triangle_quadrature

__all__ = ["compute_coverage", "CoverageState", "CentroidSet"]

Kind = Literal["generalized", "plain"]


class CentroidSet(NamedTuple):
    """Everything a controller needs for one centroid kind (see :meth:`CoverageState.centroid_set`)."""

    kind: str
    masses: np.ndarray          # (n,)
    centroids: np.ndarray       # (n, 2)
    jac_pairs: np.ndarray       # (E, 2) int, (i, j) incl. diagonal
    jacobian_blocks: np.ndarray  # (E, 2, 2) ∂c_i/∂p_j
    jac_diag: np.ndarray        # (n, 2, 2) J_ii
    dcdt: np.ndarray            # (n, 2)
    dmdt: np.ndarray            # (n,)


def _ro(a: np.ndarray) -> np.ndarray:
    a = np.ascontiguousarray(a)
    a.setflags(write=False)
    return a


@dataclass(frozen=True, eq=False)
class CoverageState:
    """Frozen result of :func:`compute_coverage` (SPEC §2–3). All arrays are read-only.

    ``gen_*`` / ``jac_blocks`` / ``dcdt`` / ``dmdt`` are for the generalized density
    ψ = φ̃_i (the thesis's controllers); ``masses`` / ``centroids`` / ``plain_*`` for ψ = φ.
    """

    t: float
    positions: np.ndarray
    cells: List[np.ndarray]
    edge_labels: List[np.ndarray]
    neighbors: List[np.ndarray]
    masses: np.ndarray
    centroids: np.ndarray
    gen_masses: np.ndarray
    gen_centroids: np.ndarray
    jac_pairs: np.ndarray
    jac_blocks: np.ndarray
    plain_jac_blocks: np.ndarray
    dcdt: np.ndarray
    dmdt: np.ndarray
    plain_dcdt: np.ndarray
    plain_dmdt: np.ndarray
    H: float
    H_norm: float
    total_mass: float
    areas: np.ndarray
    mu: float
    lam: float

    @property
    def n(self) -> int:
        return int(self.positions.shape[0])

    # ------------------------------------------------------------ Jacobians
    def _blocks(self, kind: Kind) -> np.ndarray:
        if kind == "generalized":
            return self.jac_blocks
        if kind == "plain":
            return self.plain_jac_blocks
        raise ValueError(f"kind must be 'generalized' or 'plain', got {kind!r}")

    def jacobian_sparse(self, kind: Kind = "generalized"):
        """J = ∂c/∂p as a (2n × 2n) ``scipy.sparse.csr_matrix`` (rows: c, columns: p)."""
        import scipy.sparse as sp

        blocks = self._blocks(kind)
        n = self.n
        rows = self.jac_pairs[:, 0]
        indptr = np.concatenate([[0], np.cumsum(np.bincount(rows, minlength=n))])
        return sp.bsr_matrix((blocks, self.jac_pairs[:, 1], indptr), shape=(2 * n, 2 * n)).tocsr()

    def _dense(self, kind: Kind) -> np.ndarray:
        n = self.n
        J = np.zeros((n, 2, n, 2))
        blocks = self._blocks(kind)
        J[self.jac_pairs[:, 0], :, self.jac_pairs[:, 1], :] = blocks
        return J.reshape(2 * n, 2 * n)

    @property
    def jacobian(self) -> np.ndarray:
        """Dense generalized Jacobian ∂c̃/∂p (2n × 2n); entry [2i+a, 2j+b] = ∂c̃_i^a/∂p_j^b."""
        return self._dense("generalized")

    @property
    def plain_jacobian(self) -> np.ndarray:
        """Dense plain Jacobian ∂c/∂p (2n × 2n)."""
        return self._dense("plain")

    def jac_diag(self, kind: Kind = "generalized") -> np.ndarray:
        """(n, 2, 2) diagonal blocks J_ii."""
        blocks = self._blocks(kind)
        d = self.jac_pairs[:, 0] == self.jac_pairs[:, 1]
        out = np.empty((self.n, 2, 2))
        out[self.jac_pairs[d, 0]] = blocks[d]
        return out

    def jac_block(self, i: int, j: int, kind: Kind = "generalized") -> np.ndarray:
        """∂c_i/∂p_j (2 × 2); exactly zero unless j = i or j ∈ N_i."""
        hit = np.flatnonzero((self.jac_pairs[:, 0] == i) & (self.jac_pairs[:, 1] == j))
        if hit.size == 0:
            return np.zeros((2, 2))
        return self._blocks(kind)[hit[0]].copy()

    # ------------------------------------------------------------ convenience
    @property
    def grad_H(self) -> np.ndarray:
        """∂H/∂p_i = m̃_i (c̃_i − p_i) (SPEC §2), shape (n, 2)."""
        return self.gen_masses[:, None] * (self.gen_centroids - self.positions)

    def centroid_set(self, kind: Kind = "generalized") -> CentroidSet:
        """Masses, centroids, Jacobian blocks/diagonal and time derivatives for one kind."""
        if kind == "generalized":
            return CentroidSet(kind, self.gen_masses, self.gen_centroids, self.jac_pairs,
                               self.jac_blocks, self.jac_diag(kind), self.dcdt, self.dmdt)
        if kind == "plain":
            return CentroidSet(kind, self.masses, self.centroids, self.jac_pairs,
                               self.plain_jac_blocks, self.jac_diag(kind), self.plain_dcdt,
                               self.plain_dmdt)
        raise ValueError(f"kind must be 'generalized' or 'plain', got {kind!r}")


def _segment_sums(F: np.ndarray, owner: np.ndarray, nseg: int) -> np.ndarray:
    """Σ of the columns F[:, k] over runs of equal ``owner`` (each owner one contiguous run,
    runs in any order): (K, P) -> (K, nseg); owners without points get 0."""
    out = np.zeros((F.shape[0], nseg))
    if owner.size == 0:
        return out
    starts = np.flatnonzero(np.concatenate([[True], owner[1:] != owner[:-1]]))
    out[:, owner[starts]] = np.add.reduceat(F, starts, axis=1)
    return out


#: Quadrature defaults (from a convergence study on Gaussians; see
#: tests/test_partition.py::test_quadrature_converged). Each element (fan triangle or edge) is
#: measured against the local Gaussian width s — min(β) near a target, 1/√(2λ) elsewhere —
#: by r = (longest edge) / s. It is split into m = ceil(r / H_FACTOR) pieces per side and each
#: piece gets the Gauss–Legendre order ORDER_TABLE[k][1] of the first row with r/m ≤
#: ORDER_TABLE[k][0]. (High order on large pieces needs the fewest points.) Per-element
#: relative error ≲ 1e-9; measured against a converged reference: ≲ 1e-9 in Jacobian
#: blocks, ≲ 1e-11 in centroids and ∂t c.
ORDER_TABLE = ((0.25, 4), (0.6, 5), (1.0, 6), (1.5, 7), (2.2, 8), (3.0, 9))
H_FACTOR = 3.0
#: a triangle farther than NEAR_SIGMAS × max(β) from every target sees < e^{-24} of its Gaussian
NEAR_SIGMAS = 7.0


def local_scale(centers: np.ndarray, radii: np.ndarray, density: RiskDensity, sensing: Sensing) -> np.ndarray:
    """Local Gaussian width per element: min(β) if a target is within NEAR_SIGMAS·max(β) of the
    element's bounding disc (``centers``, ``radii``), else the sensing width 1/√(2λ)."""
    far = 1.0 / np.sqrt(2.0 * sensing.lam)
    sc = np.full(centers.shape[0], far)
    if density.n_targets:
        near = min(far, density.length_scale)
        reach = NEAR_SIGMAS * max(density.beta) + radii
        tp = density.target_positions
        d2 = np.min(np.sum((centers[:, None, :] - tp[None, :, :]) ** 2, axis=-1), axis=1)
        sc[d2 <= reach * reach] = near
    return sc


def local_rule(size: np.ndarray, scale: np.ndarray, max_order: Optional[int] = None):
    """(h_max, order) per element from r = size/scale and :data:`ORDER_TABLE` (see above)."""
    m = np.maximum(np.ceil(size / (H_FACTOR * scale)), 1.0)
    r = size / (scale * m)
    order = np.full(r.shape, ORDER_TABLE[-1][1], dtype=np.intp)
    for lim, o in reversed(ORDER_TABLE):
        order[r <= lim] = o
    if max_order is not None:
        order = np.minimum(order, max_order)
    return H_FACTOR * scale, order


def compute_coverage(
    positions: np.ndarray,
    workspace: Workspace,
    density: RiskDensity,
    sensing: Sensing = Sensing(),
    t: float = 0.0,
    *,
    h_max: Optional[float] = None,
    order: Optional[int] = None,
    edge_order: Optional[int] = None,
) -> CoverageState:
    """Partition, integrals, Jacobians and time derivatives at one instant (SPEC §2–3).

    Parameters
    ----------
    positions: (n, 2) generator (agent) positions.
    workspace, density, sensing: Ω, the density snapshot φ(·, t) and f.
    t: time stamp stored in the result (the density is already a snapshot at t).
    h_max: fixed quadrature sub-element size (then ``order``/``edge_order`` are used for every
        element, default 8 and 9); default None: adaptive, :func:`local_scale`/:func:`local_rule`.
    order, edge_order: with ``h_max``, the Gauss–Legendre orders of the triangle and segment rules;
        without it, caps on the adaptive orders.

    Raises ValueError for bad shapes, coincident generators or an empty cell (a generator far
    outside Ω).
    """
    p = np.array(positions, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 2:
        raise ValueError(f"positions must have shape (n, 2), got {p.shape}")
    n = p.shape[0]
    cells = voronoi_cells(p, workspace)
    k = np.fromiter((len(c.vertices) for c in cells), dtype=np.intp, count=n)
    if np.any(k < 3):
        bad = int(np.flatnonzero(k < 3)[0])
        raise ValueError(f"agent {bad} at {p[bad].tolist()} has an empty Voronoi cell (outside the workspace?)")
    V = np.concatenate([c.vertices for c in cells], axis=0)
    lab = np.concatenate([c.labels for c in cells])
    offs = np.concatenate([[0], np.cumsum(k)[:-1]])
    lam2 = 2.0 * sensing.lam

    # ---- fan triangulation of every cell from its first vertex (triangles grouped by cell)
    ntri = k - 2
    cell_of_tri = np.repeat(np.arange(n), ntri)
    tri_start = np.concatenate([[0], np.cumsum(ntri)[:-1]])
    local = np.arange(cell_of_tri.size) - np.repeat(tri_start, ntri) + 1
    i0 = offs[cell_of_tri]
    tri = np.stack([V[i0], V[i0 + local], V[i0 + local + 1]], axis=1)
    if h_max is None:
        ctr = tri.mean(axis=1)
        rad = np.sqrt(np.max(np.sum((tri - ctr[:, None, :]) ** 2, axis=-1), axis=1))
        longest = np.sqrt(np.max(np.sum((tri - np.roll(tri, 1, axis=1)) ** 2, axis=-1), axis=1))
        h_tri, o_tri = local_rule(longest, local_scale(ctr, rad, density, sensing), order)
    else:
        h_tri, o_tri = float(h_max), (8 if order is None else order)
    q, w, towner = triangle_quadrature(tri, h_tri, o_tri, sort=False)
    own = cell_of_tri[towner]  # each triangle's points contiguous

    # ---- shared Voronoi edges (each directed (i, j) once, from cell i's polygon)
    cell_of_edge = np.repeat(np.arange(n), k)
    e_local = np.arange(V.shape[0]) - np.repeat(offs, k)
    nxt = np.repeat(offs, k) + (e_local + 1) % np.repeat(k, k)
    sh = lab >= 0
    ei_e, ej_e = cell_of_edge[sh], lab[sh]
    E = ei_e.size
    ea, eb = V[sh], V[nxt[sh]]
    if h_max is None:
        ectr = 0.5 * (ea + eb)
        elen = np.linalg.norm(eb - ea, axis=1)
        # one order for all edges (few points; fewer rule groups = less overhead)
        h_edge = H_FACTOR * local_scale(ectr, 0.5 * elen, density, sensing)
        o_edge = ORDER_TABLE[-1][1] if edge_order is None else edge_order
    else:
        h_edge, o_edge = float(h_max), (9 if edge_order is None else edge_order)
    qe, we, eo = segment_quadrature(ea, eb, h_edge, o_edge)
    ei, ej = ei_e[eo], ej_e[eo]

    # ---- every density value (cells and edges) in one call
    NP = q.shape[0]
    Q = np.concatenate([q, qe])
    D = Q - p[np.concatenate([own, ei])]
    phi_all, dphi_all = density.phi_and_dphi(Q)
    f_all = sensing.f(D[:, 0] * D[:, 0] + D[:, 1] * D[:, 1])
    phi, dphi, d, fw = phi_all[:NP], dphi_all[:NP], D[:NP], f_all[:NP]
    phie, de_i, fe = phi_all[NP:], D[NP:], f_all[NP:]

    G = np.empty((7, q.shape[0]))
    G[0] = w
    np.multiply(w, phi, out=G[1])                      # w φ
    np.multiply(w, dphi, out=G[3])                     # w ∂tφ
    lf = lam2 * fw
    np.multiply(lf, G[1], out=G[2])                    # w φ̃
    np.multiply(lf, G[3], out=G[4])                    # w ∂tφ̃
    np.multiply(lam2 * G[2], d[:, 0], out=G[5])        # w 2λ φ̃ (q − p_i)_x  (area term)
    np.multiply(lam2 * G[2], d[:, 1], out=G[6])
    B = np.empty((3, q.shape[0]))
    B[0] = 1.0
    B[1:] = q.T
    S_tri = _segment_sums((G[:, None, :] * B[None, :, :]).reshape(21, -1), towner, tri.shape[0])
    S = _segment_sums(S_tri, cell_of_tri, n).reshape(7, 3, n)
    areas, m, gm, dm, gdm = S[0, 0], S[1, 0], S[2, 0], S[3, 0], S[4, 0]
    M, gM, dM, gdM = S[1, 1:].T, S[2, 1:].T, S[3, 1:].T, S[4, 1:].T
    area_dm = S[5:7, 0].T                              # ∫ 2λ (q − p_i)ᵀ φ̃_i
    area_dM = S[5:7, 1:].transpose(2, 1, 0)            # [i, a, b] = ∫ q_a 2λ (q − p_i)_b φ̃_i
    c = M / m[:, None]
    gc = gM / gm[:, None]
    dcdt = (gdM - gc * gdm[:, None]) / gm[:, None]
    plain_dcdt = (dM - c * dm[:, None]) / m[:, None]

    inv_d = (1.0 / np.linalg.norm(p[ej_e] - p[ei_e], axis=1))[eo]
    wpe = we * phie * inv_d
    wge = lam2 * fe * wpe
    uj = p[ej] - qe                      # (p_j − q), 1/d_ij folded into the weights
    qex, qey = qe[:, 0], qe[:, 1]
    cols = []
    for psi in (wpe, wge):
        a0, a1 = psi * uj[:, 0], psi * uj[:, 1]
        b0, b1 = psi * de_i[:, 0], psi * de_i[:, 1]
        cols += [a0, a1, a0 * qex, a1 * qex, a0 * qey, a1 * qey,
                 b0, b1, b0 * qex, b1 * qex, b0 * qey, b1 * qey]
    Fe = np.stack(cols)
    Se = _segment_sums(Fe, eo, E)                          # per directed edge
    Sd = _segment_sums(Se[[6, 7, 8, 9, 10, 11, 18, 19, 20, 21, 22, 23]], ei_e, n)  # per cell

    # pair ordering: diagonal + directed edges, sorted by (i, j)
    pi = np.concatenate([np.arange(n), ei_e])
    pj = np.concatenate([np.arange(n), ej_e])
    order_idx = np.lexsort((pj, pi))
    pairs = np.stack([pi, pj], axis=1)[order_idx]
    rows = pairs[:, 0]

    def blocks(mass, cen, off, dia, extra_dm=None, extra_dM=None):
        off_dm, off_dM = off[0:2].T, off[2:6].T.reshape(-1, 2, 2)
        dia_dm, dia_dM = dia[0:2].T, dia[2:6].T.reshape(-1, 2, 2)
        if extra_dm is not None:
            dia_dm = dia_dm + extra_dm
            dia_dM = dia_dM + extra_dM
        all_dm = np.concatenate([dia_dm, off_dm], axis=0)[order_idx]
        all_dM = np.concatenate([dia_dM, off_dM], axis=0)[order_idx]
        return (all_dM - cen[rows, :, None] * all_dm[:, None, :]) / mass[rows, None, None]

    plain_blocks = blocks(m, c, Se[0:6], Sd[0:6])
    gen_blocks = blocks(gm, gc, Se[12:18], Sd[6:12], area_dm, area_dM)

    neighbors = [np.array(sorted({x for x in cl.labels.tolist() if x >= 0}), dtype=np.intp) for cl in cells]
    total = float(m.sum())
    H = float(gm.sum()) / lam2
    return CoverageState(
        t=float(t),
        positions=_ro(p),
        cells=[_ro(cl.vertices) for cl in cells],
        edge_labels=[_ro(cl.labels) for cl in cells],
        neighbors=[_ro(x) for x in neighbors],
        masses=_ro(m), centroids=_ro(c), gen_masses=_ro(gm), gen_centroids=_ro(gc),
        jac_pairs=_ro(pairs), jac_blocks=_ro(gen_blocks), plain_jac_blocks=_ro(plain_blocks),
        dcdt=_ro(dcdt), dmdt=_ro(gdm), plain_dcdt=_ro(plain_dcdt), plain_dmdt=_ro(dm),
        H=H, H_norm=H / (sensing.mu * total), total_mass=total, areas=_ro(areas),
        mu=sensing.mu, lam=sensing.lam,
    )
