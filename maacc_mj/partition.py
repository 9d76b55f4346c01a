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

from .density import RiskDensity, Sensing, _scratch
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
    if not a.flags.c_contiguous:
        a = np.ascontiguousarray(a)
    a.flags.writeable = False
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
_LIMS = np.array([lim for lim, _ in ORDER_TABLE])
_ORDERS = np.array([o for _, o in ORDER_TABLE], dtype=np.intp)


def local_scale(centers: np.ndarray, radii: np.ndarray, density: RiskDensity, sensing: Sensing) -> np.ndarray:
    """Local Gaussian width per element: min(β) if a target is within NEAR_SIGMAS·max(β) of the
    element's bounding disc (``centers``, ``radii``), else the sensing width 1/√(2λ)."""
    far = 1.0 / np.sqrt(2.0 * sensing.lam)
    sc = np.empty(centers.shape[0])
    sc.fill(far)
    if density.n_targets:
        near = min(far, density.length_scale)
        reach = NEAR_SIGMAS * max(density.beta) + radii
        tp = density.target_positions
        ddx = centers[:, 0, None] - tp[None, :, 0]
        ddy = centers[:, 1, None] - tp[None, :, 1]
        ddx *= ddx
        ddy *= ddy
        ddx += ddy
        d2 = ddx.min(axis=1)
        sc[d2 <= reach * reach] = near
    return sc


def local_rule(size: np.ndarray, scale: np.ndarray, max_order: Optional[int] = None):
    """(h_max, order) per element from r = size/scale and :data:`ORDER_TABLE` (see above)."""
    m = np.maximum(np.ceil(size / (H_FACTOR * scale)), 1.0)
    r = size / (scale * m)
    # first row with r <= lim (the last row beyond the table)
    order = _ORDERS[np.minimum(np.searchsorted(_LIMS, r, side="left"), _ORDERS.size - 1)]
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
    kl = [len(c.labels) for c in cells]
    if min(kl) < 3:
        bad = next(i for i, x in enumerate(kl) if x < 3)
        raise ValueError(f"agent {bad} at {p[bad].tolist()} has an empty Voronoi cell (outside the workspace?)")
    k = np.array(kl, dtype=np.intp)
    V = np.concatenate([c.vertices for c in cells], axis=0)
    lab = np.concatenate([c.labels for c in cells])
    ck = np.cumsum(k)
    offs = ck - k
    lam2 = 2.0 * sensing.lam
    px = np.ascontiguousarray(p[:, 0])
    py = np.ascontiguousarray(p[:, 1])

    # ---- fan triangulation of every cell from its first vertex (triangles grouped by cell)
    ntri = k - 2
    cell_of_tri = np.repeat(np.arange(n), ntri)
    T = cell_of_tri.size
    tri_start = np.cumsum(ntri) - ntri
    i1 = np.arange(T) + (offs - tri_start + 1)[cell_of_tri]  # offs[c] + local, local = 1..k-2
    tri = np.empty((T, 3, 2))
    tri[:, 0] = V[offs[cell_of_tri]]
    tri[:, 1] = V[i1]
    tri[:, 2] = V[i1 + 1]
    if h_max is None:
        ctr = np.add.reduce(tri, axis=1)
        ctr /= 3.0                                      # = tri.mean(axis=1)
        dc = tri - ctr[:, None, :]
        dc *= dc
        rad = np.sqrt(np.maximum.reduce(np.add.reduce(dc, axis=-1), axis=1))
        dl = tri - tri[:, (2, 0, 1)]                     # edges (v0 − v2, v1 − v0, v2 − v1)
        dl *= dl
        longest = np.sqrt(np.maximum.reduce(np.add.reduce(dl, axis=-1), axis=1))
        h_tri, o_tri = local_rule(longest, local_scale(ctr, rad, density, sensing), order)
    else:
        h_tri, o_tri = float(h_max), (8 if order is None else order)
    q, w, towner, tgroups, tord = triangle_quadrature(tri, h_tri, o_tri, sort=False, _grouped=True)
    NP = w.size

    # ---- shared Voronoi edges (each directed (i, j) once, from cell i's polygon)
    sh = lab >= 0
    eidx = np.flatnonzero(sh)
    cell_of_edge = np.repeat(np.arange(n), k)
    ei_e, ej_e = cell_of_edge[eidx], lab[eidx]
    E = ei_e.size
    nxt = eidx + 1
    wrap = nxt == ck[ei_e]
    nxt[wrap] = offs[ei_e[wrap]]
    ea, eb = V[eidx], V[nxt]
    if h_max is None:
        ectr = ea + eb
        ectr *= 0.5
        ed = eb - ea
        ed *= ed
        elen = np.sqrt(np.add.reduce(ed, axis=1))     # = ‖eb − ea‖
        # one order for all edges (few points; fewer rule groups = less overhead)
        h_edge = H_FACTOR * local_scale(ectr, 0.5 * elen, density, sensing)
        o_edge = ORDER_TABLE[-1][1] if edge_order is None else edge_order
    else:
        h_edge, o_edge = float(h_max), (9 if edge_order is None else edge_order)
    qe, we, eo = segment_quadrature(ea, eb, h_edge, o_edge, _xy_rows=True, _sort=False)
    NE = we.size

    # ---- every density value (cells and edges) in one call; coordinates as rows
    XY = _scratch("cov.XY", (3, NP + NE))     # rows 1, q_x, q_y (area points, then edge points)
    XY[0, :NP] = 1.0
    XY[1:, :NP] = q.T
    XY[1:, NP:] = qe.T
    Qx, Qy = XY[1], XY[2]
    ei = ei_e[eo]
    own = np.concatenate([cell_of_tri[towner], ei])
    dx = Qx - px[own]
    dy = Qy - py[own]
    phi_all, dphi_all = density._phi_and_dphi_xy(Qx, Qy)
    f_all = sensing.f(dx * dx + dy * dy)
    phi, dphi, fw = phi_all[:NP], dphi_all[:NP], f_all[:NP]
    phie, fe = phi_all[NP:], f_all[NP:]

    G0 = _scratch("cov.G", (7, NP))
    G0[0] = w
    np.multiply(w, phi, out=G0[1])                     # w φ
    np.multiply(w, dphi, out=G0[3])                    # w ∂tφ
    lf = lam2 * fw
    np.multiply(lf, G0[1], out=G0[2])                  # w φ̃
    np.multiply(lf, G0[3], out=G0[4])                  # w ∂tφ̃
    lg = lam2 * G0[2]
    np.multiply(lg, dx[:NP], out=G0[5])                # w 2λ φ̃ (q − p_i)_x  (area term)
    np.multiply(lg, dy[:NP], out=G0[6])
    # per-triangle moments Σ G_k (1, q_x, q_y)_b: one batched matmul per rule group (each group's
    # triangles have K points each, contiguous), then triangles -> cells
    S_grp = np.empty((T, 7, 3))
    for p0, p1, t0, t1, K in tgroups:
        nt = t1 - t0
        np.matmul(G0[:, p0:p1].reshape(7, nt, K).transpose(1, 0, 2),
                  XY[:, p0:p1].reshape(3, nt, K).transpose(1, 2, 0), out=S_grp[t0:t1])
    if len(tgroups) > 1:
        S_tri = np.empty_like(S_grp)
        S_tri[tord] = S_grp
    else:
        S_tri = S_grp
    S = np.add.reduceat(S_tri, tri_start, axis=0).transpose(1, 2, 0)   # (7, 3, n)
    areas, m, gm, dm, gdm = S[0, 0], S[1, 0], S[2, 0], S[3, 0], S[4, 0]
    M, gM, dM, gdM = S[1, 1:].T, S[2, 1:].T, S[3, 1:].T, S[4, 1:].T
    area_dm = S[5:7, 0].T                              # ∫ 2λ (q − p_i)ᵀ φ̃_i
    area_dM = S[5:7, 1:].transpose(2, 1, 0)            # [i, a, b] = ∫ q_a 2λ (q − p_i)_b φ̃_i
    c = M / m[:, None]
    gc = gM / gm[:, None]
    dcdt = (gdM - gc * gdm[:, None]) / gm[:, None]
    plain_dcdt = (dM - c * dm[:, None]) / m[:, None]

    ddx, ddy = px[ej_e] - px[ei_e], py[ej_e] - py[ei_e]
    inv_d = (1.0 / np.sqrt(ddx * ddx + ddy * ddy))[eo]
    wpe = we * phie * inv_d
    wge = lam2 * fe * wpe
    ej = ej_e[eo]
    # Fe[s, r, u]: s = ψ ∈ (φ, φ̃); r = (1, q_x, q_y); u = ((p_j − q)_x, (p_j − q)_y, (q − p_i)_x, (q − p_i)_y)
    # (1/d_ij folded into the weights)
    Fe = np.empty((2, 3, 4, NE))
    U = np.empty((4, NE))
    np.subtract(px[ej], Qx[NP:], out=U[0])
    np.subtract(py[ej], Qy[NP:], out=U[1])
    U[2] = dx[NP:]
    U[3] = dy[NP:]
    np.multiply(wpe, U, out=Fe[0, 0])
    np.multiply(wge, U, out=Fe[1, 0])
    np.multiply(Fe[:, 0], Qx[NP:], out=Fe[:, 1])
    np.multiply(Fe[:, 0], Qy[NP:], out=Fe[:, 2])
    Se = _segment_sums(Fe.reshape(24, NE), eo, E).reshape(2, 3, 4, E)   # per directed edge
    Sd = _segment_sums(Se[:, :, 2:].reshape(12, E), ei_e, n).reshape(2, 3, 2, n)  # per cell

    # pair ordering: diagonal + directed edges, sorted by (i, j)
    ar_n = np.arange(n)
    pi = np.concatenate([ar_n, ei_e])
    pj = np.concatenate([ar_n, ej_e])
    order_idx = np.lexsort((pj, pi))
    pairs = np.empty((n + E, 2), dtype=pi.dtype)
    pairs[:, 0] = pi[order_idx]
    pairs[:, 1] = pj[order_idx]
    rows = pairs[:, 0]

    # ∂m, ∂M per pair for both kinds s = (plain, generalized): dm [s, pair, b], dM [s, pair, a, b]
    # (Se/Sd rows: r = 0 -> ∂m, r = 1 + a -> ∂M_a; the diagonal gets the area term for φ̃)
    all_dm = np.empty((2, n + E, 2))
    all_dM = np.empty((2, n + E, 2, 2))
    all_dm[:, :n] = Sd[:, 0].transpose(0, 2, 1)
    all_dm[:, n:] = Se[:, 0, 0:2].transpose(0, 2, 1)
    all_dM[:, :n] = Sd[:, 1:].transpose(0, 3, 1, 2)
    all_dM[:, n:] = Se[:, 1:, 0:2].transpose(0, 3, 1, 2)
    all_dm[1, :n] += area_dm
    all_dM[1, :n] += area_dM
    all_dm = all_dm[:, order_idx]
    all_dM = all_dM[:, order_idx]
    cen2 = np.empty((2, n, 2))
    cen2[0], cen2[1] = c, gc
    mass2 = np.empty((2, n))
    mass2[0], mass2[1] = m, gm
    all_dM -= cen2[:, rows, :, None] * all_dm[:, :, None, :]
    all_dM /= mass2[:, rows, None, None]
    plain_blocks, gen_blocks = all_dM[0], all_dM[1]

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
