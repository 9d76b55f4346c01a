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


def default_h_max(density: RiskDensity, sensing: Sensing) -> float:
    """Largest quadrature sub-element size: ½ of the smallest Gaussian width in play
    (β of the targets, 1/√(2λ) of the sensing function)."""
    scales = [1.0 / np.sqrt(2.0 * sensing.lam)]
    if density.n_targets:
        scales.append(density.length_scale)
    return 0.5 * float(min(scales))


def compute_coverage(
    positions: np.ndarray,
    workspace: Workspace,
    density: RiskDensity,
    sensing: Sensing = Sensing(),
    t: float = 0.0,
    *,
    h_max: Optional[float] = None,
    order: int = 5,
    edge_order: int = 6,
) -> CoverageState:
    """Partition, integrals, Jacobians and time derivatives at one instant (SPEC §2–3).

    Parameters
    ----------
    positions: (n, 2) generator (agent) positions.
    workspace, density, sensing: Ω, the density snapshot φ(·, t) and f.
    t: time stamp stored in the result (the density is already a snapshot at t).
    h_max: quadrature sub-element size (default :func:`default_h_max`).
    order, edge_order: Gauss–Legendre orders of the triangle and segment rules.

    Raises ValueError for bad shapes, coincident generators or an empty cell (a generator far
    outside Ω).
    """
    p = np.array(positions, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 2:
        raise ValueError(f"positions must have shape (n, 2), got {p.shape}")
    n = p.shape[0]
    if h_max is None:
        h_max = default_h_max(density, sensing)
    cells = voronoi_cells(p, workspace)
    k = np.fromiter((len(c.vertices) for c in cells), dtype=np.intp, count=n)
    if np.any(k < 3):
        bad = int(np.flatnonzero(k < 3)[0])
        raise ValueError(f"agent {bad} at {p[bad].tolist()} has an empty Voronoi cell (outside the workspace?)")
    V = np.concatenate([c.vertices for c in cells], axis=0)
    lab = np.concatenate([c.labels for c in cells])
    offs = np.concatenate([[0], np.cumsum(k)[:-1]])

    # ---- fan triangulation of every cell from its first vertex
    ntri = k - 2
    cell_of_tri = np.repeat(np.arange(n), ntri)
    tri_start = np.concatenate([[0], np.cumsum(ntri)[:-1]])
    local = np.arange(cell_of_tri.size) - np.repeat(tri_start, ntri) + 1
    i0 = offs[cell_of_tri]
    tri = np.stack([V[i0], V[i0 + local], V[i0 + local + 1]], axis=1)
    q, w, towner = triangle_quadrature(tri, h_max, order)
    own = cell_of_tri[towner]

    lam2 = 2.0 * sensing.lam
    phi, dphi = density.phi_and_dphi(q)
    d = q - p[own]
    r2 = d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1]
    fw = sensing.f(r2)
    gen = lam2 * fw * phi
    dgen = lam2 * fw * dphi

    def bc(vals: np.ndarray) -> np.ndarray:
        return np.bincount(own, weights=vals, minlength=n)

    qx, qy = q[:, 0], q[:, 1]
    wp, wg = w * phi, w * gen
    areas = bc(w)
    m = bc(wp)
    M = np.stack([bc(wp * qx), bc(wp * qy)], axis=1)
    gm = bc(wg)
    gM = np.stack([bc(wg * qx), bc(wg * qy)], axis=1)
    c = M / m[:, None]
    gc = gM / gm[:, None]
    wd, wdg = w * dphi, w * dgen
    dm = bc(wd)
    dM = np.stack([bc(wd * qx), bc(wd * qy)], axis=1)
    gdm = bc(wdg)
    gdM = np.stack([bc(wdg * qx), bc(wdg * qy)], axis=1)
    dcdt = (gdM - gc * gdm[:, None]) / gm[:, None]
    plain_dcdt = (dM - c * dm[:, None]) / m[:, None]

    # area term of the generalized density: ∫ ∂φ̃_i/∂p_i = ∫ 2λ (q − p_i)ᵀ φ̃_i
    wa = lam2 * wg
    wax, way = wa * d[:, 0], wa * d[:, 1]
    area_dm = np.stack([bc(wax), bc(way)], axis=1)  # (n, 2)
    area_dM = np.stack([np.stack([bc(wax * qx), bc(way * qx)], axis=1),
                        np.stack([bc(wax * qy), bc(way * qy)], axis=1)], axis=1)  # (n, a, b)

    # ---- shared Voronoi edges (each directed (i, j) once, from cell i's polygon)
    cell_of_edge = np.repeat(np.arange(n), k)
    e_local = np.arange(V.shape[0]) - np.repeat(offs, k)
    nxt = np.repeat(offs, k) + (e_local + 1) % np.repeat(k, k)
    sh = lab >= 0
    ei_e, ej_e = cell_of_edge[sh], lab[sh]
    E = ei_e.size
    qe, we, eo = segment_quadrature(V[sh], V[nxt[sh]], h_max, edge_order)
    ei, ej = ei_e[eo], ej_e[eo]
    phie = density.phi(qe)
    de_i = qe - p[ei]
    gene = lam2 * sensing.f(de_i[:, 0] ** 2 + de_i[:, 1] ** 2) * phie
    dist = np.linalg.norm(p[ej_e] - p[ei_e], axis=1)[eo]
    ui = de_i / dist[:, None]              # (q − p_i)/d_ij
    uj = (p[ej] - qe) / dist[:, None]      # (p_j − q)/d_ij

    def edge_terms(psi_w: np.ndarray):
        """Per directed edge: ∫ψ u_j, ∫ψ q u_jᵀ; per cell: Σ ∫ψ u_i, Σ ∫ψ q u_iᵀ."""
        def be(v):
            return np.bincount(eo, weights=v, minlength=E)

        def bi(v):
            return np.bincount(ei, weights=v, minlength=n)

        a0, a1 = psi_w * uj[:, 0], psi_w * uj[:, 1]
        off_dm = np.stack([be(a0), be(a1)], axis=1)
        off_dM = np.stack([np.stack([be(a0 * qe[:, 0]), be(a1 * qe[:, 0])], axis=1),
                           np.stack([be(a0 * qe[:, 1]), be(a1 * qe[:, 1])], axis=1)], axis=1)
        b0, b1 = psi_w * ui[:, 0], psi_w * ui[:, 1]
        dia_dm = np.stack([bi(b0), bi(b1)], axis=1)
        dia_dM = np.stack([np.stack([bi(b0 * qe[:, 0]), bi(b1 * qe[:, 0])], axis=1),
                           np.stack([bi(b0 * qe[:, 1]), bi(b1 * qe[:, 1])], axis=1)], axis=1)
        return off_dm, off_dM, dia_dm, dia_dM

    # pair ordering: diagonal + directed edges, sorted by (i, j)
    pi = np.concatenate([np.arange(n), ei_e])
    pj = np.concatenate([np.arange(n), ej_e])
    order_idx = np.lexsort((pj, pi))
    pairs = np.stack([pi, pj], axis=1)[order_idx]

    def blocks(mass, cen, off_dm, off_dM, dia_dm, dia_dM):
        all_dm = np.concatenate([dia_dm, off_dm], axis=0)[order_idx]
        all_dM = np.concatenate([dia_dM, off_dM], axis=0)[order_idx]
        rows = pairs[:, 0]
        return (all_dM - cen[rows, :, None] * all_dm[:, None, :]) / mass[rows, None, None]

    o_dm, o_dM, d_dm, d_dM = edge_terms(we * phie)
    plain_blocks = blocks(m, c, o_dm, o_dM, d_dm, d_dM)
    o_dm, o_dM, d_dm, d_dM = edge_terms(we * gene)
    gen_blocks = blocks(gm, gc, o_dm, o_dM, d_dm + area_dm, d_dM + area_dM)

    neighbors = [np.unique(cl.labels[cl.labels >= 0]) for cl in cells]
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
