"""Coverage state of a configuration: cells, centroids, Jacobians, time derivatives (SPEC §2–3).

One call, :func:`compute_coverage`, runs these stages, each a function of its own:
:func:`partition_cells` (bounded Voronoi, labelled edges) → :func:`fan_triangles` and
:func:`shared_edges` → :func:`area_quadrature` / :func:`edge_quadrature` (subdivided collapsed
Gauss and Gauss–Legendre rules, :mod:`maacc_mj.quadrature`) → :func:`evaluate_density` (every
density value, cells and edges, in one vectorized call) → :func:`area_integrals` →
:func:`centroids`, :func:`centroid_rates` → :func:`edge_integrals` → :func:`jacobian_pairs`,
:func:`centroid_jacobians` → :func:`coverage_metric` → :class:`CoverageState`. These NumPy
stages are the reference (``kernel="numpy"``); by default the same rules, points and formulas
run compiled, cell by cell in one pass (maacc_mj._kernels.coverage: the cells, then every
integral and Jacobian block; ``kernel="compiled"``, :data:`KERNEL_ENV`), and
:func:`compute_coverage_many` runs several configurations on threads.

For a cell density ψ ∈ {φ, φ̃_i} (SPEC §2): m_i = ∫ψ, M_i = ∫qψ, c_i = M_i/m_i. The moments are
computed about the generator, M'_i = ∫(q − p_i)ψ, so c_i = p_i + M'_i/m_i and the differences
below (∂M − c ∂m, translation invariant) are formed from small numbers.
Derivatives w.r.t. generators (SPEC §3 — *not* the thesis's 3.18, which uses area
integrals): with E_ij = V_i ∩ V_j and d_ij = ‖p_j − p_i‖,

* ∂m_i/∂p_j = ∫_{E_ij} ψ (p_j − q)ᵀ/d_ij ds,   ∂M_i/∂p_j = ∫_{E_ij} ψ q (p_j − q)ᵀ/d_ij ds  (j ≠ i)
* ∂m_i/∂p_i = Σ_j ∫_{E_ij} ψ (q − p_i)ᵀ/d_ij ds + ∫_{V_i} ∂ψ/∂p_i,  likewise ∂M_i/∂p_i with q
  (the area term only for ψ = φ̃_i, where ∂φ̃_i/∂p_i = 2λ (q − p_i)ᵀ φ̃_i; ∂Ω contributes nothing)
* ∂c_i/∂p_k = (∂M_i/∂p_k − c_i ∂m_i/∂p_k)/m_i,
* ∂_t m_i = ∫ ∂_tψ, ∂_t c_i = (∫ q ∂_tψ − c_i ∂_t m_i)/m_i (thesis 3.16–3.17)
  = (∫ (q − p_i) ∂_tψ − (c_i − p_i) ∂_t m_i)/m_i.

Accuracy: ``rtol`` (:data:`DEFAULT_RTOL` for runs and controllers, :data:`TIGHT_RTOL` for finite
differences) bounds the errors of :func:`coverage_errors`; it picks each element's rule from
tables measured by benchmarks/quadrature_tables.py and the targets each chunk of points may
leave out (:func:`density_cutoff`). Measured errors and costs: docs/benchmarks.md, "Partition
accuracy".

H = Σ_i ∫_{V_i} f φ (thesis 2.13) = Σ_i m̃_i/(2λ), since φ̃_i = 2λ f φ.
"""
from __future__ import annotations

import math
import numbers
import os
from collections.abc import Sequence
from dataclasses import dataclass
from functools import cache
from typing import Literal, NamedTuple, cast

import numpy as np

from .density import FEW_TARGETS, RiskDensity, Sensing, _scratch
from .geometry import BOUNDARY, VoronoiCell, Workspace, check_generators
from .quadrature import (
    DEFAULT_RTOL,
    RTOL_RANGE,
    TIGHT_RTOL,
    GroupedTriangleQuadrature,
    check_rtol,
    gauss_legendre_01,
    segment_quadrature_rows,
    triangle_quadrature_grouped,
)
from .voronoi import INTERIOR_MARGIN, SMALL_N, FlatCells, _triangulate, bounded_voronoi, cut_at

__all__ = [
    "compute_coverage", "CoverageState", "CentroidSet",
    # the stages of compute_coverage, in order, and their results
    "partition_cells", "Cells", "neighbour_lists", "fan_triangles", "FanTriangles", "triangle_rules",
    "area_quadrature", "shared_edges", "SharedEdges", "edge_rules", "edge_quadrature", "EdgePoints",
    "evaluate_density", "PointValues", "area_integrals", "CellIntegrals", "centroids", "centroid_rates",
    "edge_integrals", "EdgeIntegrals", "jacobian_pairs", "centroid_jacobians", "coverage_metric",
    "local_scale", "local_rule", "triangle_discs", "near_sigmas", "density_cutoff", "check_rtol",
    "DEFAULT_RTOL", "TIGHT_RTOL", "RTOL_RANGE", "coverage_errors", "KERNELS", "KERNEL_ENV", "resolve_kernel",
    "compute_coverage_many",
]

Kind = Literal["generalized", "plain"]
Kernel = Literal["compiled", "numpy"]
#: the implementations of :func:`compute_coverage`: "compiled" (maacc_mj._kernels.coverage, the
#: default) and "numpy" (the stages below, the reference the tests compare it with)
KERNELS: tuple[str, ...] = ("compiled", "numpy")
#: the environment variable that picks the implementation when ``kernel`` is not given
KERNEL_ENV = "MAACC_MJ_PARTITION_KERNEL"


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


def _ro_split(a: np.ndarray, start: np.ndarray) -> tuple[np.ndarray, ...]:
    """Read-only views of ``a`` cut at ``start[1:]`` (``a`` itself becomes read-only)."""
    a.flags.writeable = False
    return tuple(cut_at(a, start))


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
    cells: Sequence[np.ndarray]        # a tuple from compute_coverage (read-only views)
    edge_labels: Sequence[np.ndarray]
    neighbors: Sequence[np.ndarray]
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


# ====================================================================== quadrature rules
#: The accuracy setting: DEFAULT_RTOL, TIGHT_RTOL, RTOL_RANGE and check_rtol live in
#: :mod:`maacc_mj.quadrature` (importable without SciPy, for the scenario schema).
#: each element (fan triangle, shared edge) is integrated to ELEMENT_SAFETY · rtol in the
#: units of the measured tables (error / (element size · Gaussian peak)): the errors of many
#: elements add up, and the cell quantities divide by masses smaller than the peak × area.
ELEMENT_SAFETY = 0.1
EDGE_SAFETY = 0.01
#: The measured reach of the rules (benchmarks/quadrature_tables.py --samples 120: 120 random elements per
#: entry, worst case): an element of size ℓ (triangle: longest edge; segment: length) at
#: Gaussian width s, split into m pieces per side with Gauss–Legendre order k, has error
#: ≤ tol · size · peak on Gaussian × (1, ξ, ξη, x, xξ) integrands if ℓ / (m s) ≤ REACH[tol][k].
TABLE_TOLS = tuple(10.0 ** -k for k in range(2, 14))
TABLE_ORDERS = tuple(range(2, 13))
TRIANGLE_REACH = (  # rows: tolerance 1e-2 … 1e-13; columns: order 2 … 12
    (1.471, 3.3274, 5.9611, 7.5268, 10.6792, 10.6792, 12, 12, 12, 12, 12),  # 1e-02
    (0.4583, 1.8574, 3.3274, 5.305, 5.9611, 6.6983, 9.5038, 12, 12, 12, 12),  # 1e-03
    (0.05, 1.0368, 2.0871, 3.3274, 4.2014, 5.9611, 7.5268, 7.5268, 9.5038, 10.6792, 12),  # 1e-04
    (0, 0.6503, 1.6529, 2.3452, 3.739, 4.7211, 5.305, 5.9611, 7.5268, 8.4577, 10.6792),  # 1e-05
    (0, 0.323, 1.0368, 1.8574, 2.6353, 3.739, 4.7211, 5.305, 6.6983, 7.5268, 8.4577),  # 1e-06
    (0, 0.1271, 0.7307, 1.6529, 2.0871, 3.3274, 3.739, 5.305, 5.305, 6.6983, 7.5268),  # 1e-07
    (0, 0.0631, 0.4583, 1.0368, 1.6529, 2.3452, 3.3274, 3.739, 4.7211, 5.9611, 5.9611),  # 1e-08
    (0, 0, 0.323, 0.8211, 1.471, 2.0871, 2.6353, 3.3274, 4.2014, 4.7211, 5.305),  # 1e-09
    (0, 0, 0.1803, 0.6503, 1.165, 1.6529, 2.3452, 2.6353, 3.3274, 4.2014, 5.305),  # 1e-10
    (0, 0, 0.1131, 0.4079, 0.8211, 1.471, 1.8574, 2.3452, 3.3274, 4.2014, 4.7211),  # 1e-11
    (0, 0, 0.0797, 0.323, 0.6503, 1.165, 1.471, 2.0871, 2.9612, 3.3274, 4.2014),  # 1e-12
    (0, 0, 0.05, 0.2277, 0.515, 0.9227, 1.471, 1.8574, 2.3452, 2.6353, 3.739),  # 1e-13
)
SEGMENT_REACH = (  # rows: tolerance 1e-2 … 1e-13; columns: order 2 … 12
    (1.6529, 2.9612, 4.7211, 6.6983, 7.5268, 9.5038, 10.6792, 12, 12, 12, 12),  # 1e-02
    (0.8211, 2.0871, 3.3274, 4.2014, 5.305, 6.6983, 7.5268, 8.4577, 9.5038, 10.6792, 12),  # 1e-03
    (0.2875, 1.165, 2.3452, 3.3274, 4.2014, 5.305, 5.9611, 7.5268, 8.4577, 9.5038, 9.5038),  # 1e-04
    (0.0797, 0.8211, 1.6529, 2.3452, 3.3274, 4.2014, 5.305, 5.9611, 6.6983, 7.5268, 8.4577),  # 1e-05
    (0, 0.4583, 1.165, 1.8574, 2.6353, 3.739, 4.2014, 5.305, 5.9611, 6.6983, 7.5268),  # 1e-06
    (0, 0.2558, 0.8211, 1.471, 2.0871, 2.9612, 3.739, 4.2014, 5.305, 5.9611, 6.6983),  # 1e-07
    (0, 0.1428, 0.6503, 1.165, 1.6529, 2.3452, 2.9612, 3.739, 4.7211, 5.305, 5.9611),  # 1e-08
    (0, 0.0797, 0.4079, 0.8211, 1.471, 2.0871, 2.6353, 3.3274, 3.739, 4.7211, 5.305),  # 1e-09
    (0, 0, 0.2875, 0.6503, 1.165, 1.6529, 2.0871, 2.9612, 3.3274, 4.2014, 4.7211),  # 1e-10
    (0, 0, 0.1803, 0.515, 0.9227, 1.3091, 1.8574, 2.6353, 2.9612, 3.739, 4.2014),  # 1e-11
    (0, 0, 0.1271, 0.4079, 0.7307, 1.165, 1.6529, 2.0871, 2.6353, 3.3274, 3.739),  # 1e-12
    (0, 0, 0.0797, 0.2875, 0.5787, 0.9227, 1.3091, 1.8574, 2.3452, 2.9612, 3.3274),  # 1e-13
)
#: the Gaussian tail beyond this many widths of a target is below the element tolerance:
#: there the element is integrated at the sensing width (visibility check of scenario.py:
#: the tightest setting's reach, rounded up)
NEAR_SIGMAS = 7.0
#: Gauss–Legendre orders of the triangle and segment rules with a fixed ``h_max`` when
#: ``order`` / ``edge_order`` are not given
FIXED_TRIANGLE_ORDER = 8
FIXED_EDGE_ORDER = 9

#: a cell (convex polygon) with fewer vertices is empty: its generator lies far outside Ω
MIN_CELL_VERTICES = 3
#: the weighted area integrands of :func:`area_integrals`, in row order (w: quadrature weight)
AREA_INTEGRANDS = ("w", "w φ", "w φ̃", "w ∂tφ", "w ∂tφ̃",
                   "w 2λ φ̃ (q − p_i)_x", "w 2λ φ̃ (q − p_i)_y")

#: (sub-element size h_max, Gauss–Legendre order), each a scalar or one per element
Rule = tuple[float | np.ndarray, int | np.ndarray]


@cache
def _reach_row(rtol: float, segment: bool) -> tuple[np.ndarray, np.ndarray]:
    """(orders, reaches) of the table row for ELEMENT_SAFETY · rtol (the first tabulated
    tolerance at or below it), orders with reach 0 left out."""
    tol = (EDGE_SAFETY if segment else ELEMENT_SAFETY) * rtol
    k = next((i for i, t in enumerate(TABLE_TOLS) if t <= tol * (1 + 1e-9)), len(TABLE_TOLS) - 1)
    row = np.array((SEGMENT_REACH if segment else TRIANGLE_REACH)[k])
    ok = row > 0
    orders, reach = np.array(TABLE_ORDERS, dtype=np.intp)[ok], row[ok]
    orders.setflags(write=False)
    reach.setflags(write=False)
    return orders, reach


def near_sigmas(rtol: float) -> float:
    """Widths beyond which a target's Gaussian is below ELEMENT_SAFETY · rtol of its peak:
    √(2 ln(1 / (ELEMENT_SAFETY · rtol)))."""
    return math.sqrt(2.0 * math.log(1.0 / (ELEMENT_SAFETY * rtol)))


def local_scale(centers: np.ndarray, radii: np.ndarray, density: RiskDensity, sensing: Sensing,
                rtol: float = DEFAULT_RTOL) -> np.ndarray:
    """Local Gaussian width per element: near a target (within :func:`near_sigmas` · max(β) of
    the element's bounding disc ``centers``, ``radii``) the width of the generalized density's
    Gaussians, 1/√(1/min(β)² + 2λ) (the product of a target's and f's); elsewhere the sensing
    width 1/√(2λ)."""
    far = 1.0 / math.sqrt(2.0 * sensing.lam)
    sc = np.empty(centers.shape[0])
    sc.fill(far)
    if density.n_targets:
        near = 1.0 / math.sqrt(1.0 / density.length_scale ** 2 + 2.0 * sensing.lam)
        reach = near_sigmas(rtol) * max(density.beta) + radii
        tp = density.target_positions
        ddx = centers[:, 0, None] - tp[None, :, 0]
        ddy = centers[:, 1, None] - tp[None, :, 1]
        ddx *= ddx
        ddy *= ddy
        ddx += ddy
        d2 = ddx.min(axis=1)
        sc[d2 <= reach * reach] = near
    return sc


def _candidates(rtol: float, segment: bool, max_order: int | None) -> tuple[np.ndarray, np.ndarray]:
    """(orders, reaches) of :func:`_reach_row`, orders above ``max_order`` left out (the lowest
    kept if none is left)."""
    orders, reach = _reach_row(rtol, segment)
    if max_order is not None:
        keep = orders <= max_order
        if not keep.any():
            keep = orders == orders[0]
        orders, reach = orders[keep], reach[keep]
    return orders, reach


@cache
def _triangle_lookup(rtol: float, max_order: int | None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The cheapest triangle rule as a function of r = size / s, piecewise constant between
    the breakpoints m R_k (m ≤ quadrature._MAX_SPLIT): ``(breaks, reach, order)``, interval i
    = (breaks[i − 1], breaks[i]] taking order[i] with reach[i] (the last entry beyond)."""
    from .quadrature import _MAX_SPLIT

    orders, reach = _candidates(rtol, False, max_order)
    breaks = np.unique((np.arange(1, _MAX_SPLIT + 1)[:, None] * reach[None, :]).ravel())
    mid = np.concatenate([[0.5 * breaks[0]], 0.5 * (breaks[1:] + breaks[:-1]), [2.0 * breaks[-1]]])
    m = np.maximum(np.ceil(mid[:, None] / reach[None, :]), 1.0)
    best = np.argmin((m * orders[None, :]) ** 2, axis=1)
    out = breaks, reach[best], orders[best]
    for x in out:
        x.setflags(write=False)
    return out


def local_rule(size: np.ndarray, scale: np.ndarray, rtol: float = DEFAULT_RTOL, max_order: int | None = None,
               segment: bool = False) -> Rule:
    """(h_max, order) per element of ``size`` at Gaussian width ``scale``: triangles: of the
    measured (order k, reach R_k) pairs for ``rtol`` (TRIANGLE_REACH), the one with the fewest
    points m² k², m = ⌈size / (R_k s)⌉ pieces per side (looked up by r = size / s,
    :func:`_triangle_lookup`); segments (``segment``, SEGMENT_REACH): one order k for all,
    the one with the fewest points Σ m k in total (one order keeps the rule groups few).
    h_max = R_k s. ``max_order`` caps k."""
    r = size / scale
    if segment:
        orders, reach = _candidates(rtol, True, max_order)
        if size.size == 0:
            return scale * reach[-1], int(orders[-1])
        m = np.ceil(np.multiply.outer(r, 1.0 / reach))
        np.maximum(m, 1.0, out=m)
        k = int(np.argmin(m.sum(axis=0) * orders))
        return scale * reach[k], int(orders[k])
    breaks, reach_of, order_of = _triangle_lookup(rtol, max_order)
    i = np.searchsorted(breaks, r, side="left")
    h = reach_of[i]
    h *= scale
    return h, order_of[i]


# ====================================================================== stages
# compute_coverage runs these in order; each is usable on its own (``out`` buffers, where a
# stage takes one, are only there so that compute_coverage can hand in re-used work memory).

def _as_positions(positions: np.ndarray) -> np.ndarray:
    """A fresh float64 (n, 2) copy of ``positions``; ValueError for any other shape."""
    p = np.array(positions, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 2:
        raise ValueError(f"positions must have shape (n, 2), got {p.shape}")
    return p


def _leading_rows(a: np.ndarray) -> np.ndarray:
    """``a`` (…, P) as a 2-D (rows, P) array (a copy only if ``a`` is not contiguous)."""
    return a.reshape(math.prod(a.shape[:-1]), a.shape[-1])


def _segment_sums(F: np.ndarray, owner: np.ndarray, nseg: int) -> np.ndarray:
    """Σ of the columns F[:, k] over runs of equal ``owner`` (each owner one contiguous run,
    runs in any order): (K, P) -> (K, nseg); owners without points get 0."""
    out = np.zeros((F.shape[0], nseg))
    if owner.size == 0:
        return out
    starts = np.flatnonzero(np.concatenate([[True], owner[1:] != owner[:-1]]))
    out[:, owner[starts]] = np.add.reduceat(F, starts, axis=1)
    return out


class Cells(NamedTuple):
    """Bounded Voronoi cells, vertices concatenated cell after cell (see :func:`partition_cells`)."""

    size: np.ndarray      # (n,) vertices (= edges) per cell, ≥ MIN_CELL_VERTICES
    start: np.ndarray     # (n,) index of each cell's first vertex in ``vertices``
    end: np.ndarray       # (n,) one past its last
    vertices: np.ndarray  # (K, 2) counter-clockwise within each cell
    labels: np.ndarray    # (K,) edge from vertex k to the next: neighbour j, or < 0 on ∂Ω

    @property
    def polygons(self) -> list[VoronoiCell]:
        """One :class:`~maacc_mj.geometry.VoronoiCell` per cell (views of the flat arrays)."""
        return FlatCells(self.vertices, self.labels, self.size, self.start).polygons()


def partition_cells(p: np.ndarray, workspace: Workspace) -> Cells:
    """Voronoi cells V_i of generators ``p`` (n, 2) bounded by Ω, each edge labelled with its
    neighbour j or "boundary" (SPEC §2; :func:`maacc_mj.voronoi.bounded_voronoi`).

    Raises ValueError for coincident generators or an empty cell (a generator far outside Ω).
    """
    fc = bounded_voronoi(p, workspace)
    if fc.size.min() < MIN_CELL_VERTICES:
        bad = int(np.argmax(fc.size < MIN_CELL_VERTICES))
        raise ValueError(f"agent {bad} at {p[bad].tolist()} has an empty Voronoi cell (outside the workspace?)")
    return Cells(fc.size, fc.start, fc.start + fc.size, fc.vertices, fc.labels)


def neighbour_lists(cells: Cells) -> list[np.ndarray]:
    """N_i for every cell: the sorted neighbour labels j ≥ 0 of its edges (SPEC §2; a label
    exists iff the shared edge has positive length, and a neighbour shares one edge), as
    read-only views of one array."""
    own = np.repeat(np.arange(cells.size.size), cells.size)
    shared = cells.labels >= 0
    o, j = own[shared], cells.labels[shared]
    key = o * (int(j.max(initial=0)) + 1) + j
    counts = np.bincount(o, minlength=cells.size.size)
    nb = j[np.argsort(key)]
    nb.flags.writeable = False  # the views below inherit it
    return cut_at(nb, np.cumsum(counts) - counts)


class FanTriangles(NamedTuple):
    """Fan triangulation of every cell, triangles grouped by cell (see :func:`fan_triangles`)."""

    vertices: np.ndarray  # (T, 3, 2)
    cell: np.ndarray      # (T,) cell of each triangle
    first: np.ndarray     # (n,) index of each cell's first triangle


def fan_triangles(cells: Cells) -> FanTriangles:
    """Fan-triangulate every convex cell from its first vertex (SPEC §2, numerics): a cell
    v_0 … v_{k−1} gives the k − 2 triangles (v_0, v_l, v_{l+1}), l = 1 … k − 2."""
    ntri = cells.size - 2
    cell = np.repeat(np.arange(cells.size.size), ntri)
    T = cell.size
    first = np.cumsum(ntri) - ntri
    i1 = np.arange(T) + (cells.start - first + 1)[cell]  # start[c] + l, l = 1 … k − 2
    V = cells.vertices
    tri = np.empty((T, 3, 2))
    tri[:, 0] = V[cells.start[cell]]
    tri[:, 1] = V[i1]
    tri[:, 2] = V[i1 + 1]
    return FanTriangles(tri, cell, first)


def triangle_discs(tri: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(centres (T, 2), radii (T,), longest edges (T,)) of triangles ``tri`` (T, 3, 2): the
    bounding disc about the vertex mean, and the size the rules are chosen by."""
    # column by column: reductions over the short (3, 2) axes are slow in NumPy
    x0, x1, x2 = tri[:, 0, 0], tri[:, 1, 0], tri[:, 2, 0]
    y0, y1, y2 = tri[:, 0, 1], tri[:, 1, 1], tri[:, 2, 1]
    ctr = np.empty((tri.shape[0], 2))
    cx, cy = ctr[:, 0], ctr[:, 1]
    np.add(x0, x1, out=cx)
    cx += x2
    cx /= 3.0
    np.add(y0, y1, out=cy)
    cy += y2
    cy /= 3.0

    def d2(ax, ay, bx, by):
        u = ax - bx
        u *= u
        v = ay - by
        v *= v
        u += v
        return u

    rad = np.maximum(np.maximum(d2(x0, y0, cx, cy), d2(x1, y1, cx, cy)), d2(x2, y2, cx, cy))
    np.sqrt(rad, out=rad)
    longest = np.maximum(np.maximum(d2(x0, y0, x2, y2), d2(x1, y1, x0, y0)), d2(x2, y2, x1, y1))
    np.sqrt(longest, out=longest)
    return ctr, rad, longest


def triangle_rules(tri: np.ndarray, density: RiskDensity, sensing: Sensing,
                   h_max: float | None = None, order: int | None = None, rtol: float = DEFAULT_RTOL) -> Rule:
    """Quadrature rule for triangles ``tri`` (T, 3, 2) (SPEC §2, numerics: subdivided where a
    cell is large against β). With ``h_max``: that size and ``order`` (default
    FIXED_TRIANGLE_ORDER) everywhere; without: per triangle from its bounding disc and longest
    edge by :func:`local_scale` / :func:`local_rule` for ``rtol``, ``order`` capping the order."""
    if h_max is not None:
        return float(h_max), (FIXED_TRIANGLE_ORDER if order is None else order)
    ctr, rad, longest = triangle_discs(tri)
    return local_rule(longest, local_scale(ctr, rad, density, sensing, rtol), rtol, order)


def area_quadrature(tris: FanTriangles, density: RiskDensity, sensing: Sensing,
                    h_max: float | None = None, order: int | None = None,
                    rtol: float = DEFAULT_RTOL) -> GroupedTriangleQuadrature:
    """Collapsed Gauss points of every fan triangle, grouped by rule (SPEC §2, numerics; the
    rule from :func:`triangle_rules`)."""
    return triangle_quadrature_grouped(tris.vertices,
                                       *triangle_rules(tris.vertices, density, sensing, h_max, order, rtol))


class SharedEdges(NamedTuple):
    """Directed shared Voronoi edges E_ij, each (i, j) once (see :func:`shared_edges`)."""

    i: np.ndarray  # (E,) the cell whose polygon the edge is taken from
    j: np.ndarray  # (E,) the neighbour across it
    a: np.ndarray  # (E, 2) first vertex
    b: np.ndarray  # (E, 2) second vertex


def shared_edges(cells: Cells) -> SharedEdges:
    """E_ij = V_i ∩ V_j for every directed neighbour pair (i, j), from cell i's polygon, in
    cell order (SPEC §3; edges on ∂Ω contribute nothing and are left out)."""
    eidx = np.flatnonzero(cells.labels >= 0)
    cell_of_vertex = np.repeat(np.arange(cells.size.size), cells.size)
    i, j = cell_of_vertex[eidx], cells.labels[eidx]
    nxt = eidx + 1
    wrap = nxt == cells.end[i]
    nxt[wrap] = cells.start[i[wrap]]
    return SharedEdges(i, j, cells.vertices[eidx], cells.vertices[nxt])


def edge_rules(edges: SharedEdges, density: RiskDensity, sensing: Sensing,
               h_max: float | None = None, edge_order: int | None = None, rtol: float = DEFAULT_RTOL) -> Rule:
    """Gauss–Legendre rule for the shared edges (SPEC §2, numerics). With ``h_max``: that
    size and ``edge_order`` (default FIXED_EDGE_ORDER); without: per edge from its length and
    the local width of its bounding disc by :func:`local_scale` / :func:`local_rule` for
    ``rtol`` (SEGMENT_REACH), ``edge_order`` capping the order."""
    if h_max is not None:
        return float(h_max), (FIXED_EDGE_ORDER if edge_order is None else edge_order)
    ectr = edges.a + edges.b
    ectr *= 0.5
    ed = edges.b - edges.a
    ed *= ed
    elen = np.sqrt(np.add.reduce(ed, axis=1))     # = ‖b − a‖
    return local_rule(elen, local_scale(ectr, 0.5 * elen, density, sensing, rtol), rtol, edge_order, segment=True)


class EdgePoints(NamedTuple):
    """Gauss–Legendre points on the shared edges (see :func:`edge_quadrature`)."""

    xy: np.ndarray       # (2, P) point coordinates as rows (x, y)
    weights: np.ndarray  # (P,) including the edge length (ds)
    owner: np.ndarray    # (P,) edge of each point (index into SharedEdges)


def edge_quadrature(edges: SharedEdges, density: RiskDensity, sensing: Sensing,
                    h_max: float | None = None, edge_order: int | None = None,
                    rtol: float = DEFAULT_RTOL) -> EdgePoints:
    """Gauss–Legendre points on every shared edge (SPEC §2–3, numerics; the rule from
    :func:`edge_rules`), each edge's points contiguous, edges grouped by rule."""
    return EdgePoints(*segment_quadrature_rows(edges.a, edges.b, *edge_rules(edges, density, sensing, h_max,
                                                                             edge_order, rtol), sort=False))


class PointValues(NamedTuple):
    """Density and sensing at every quadrature point (see :func:`evaluate_density`): area
    points ``[0, n_area)``, then edge points."""

    xy: np.ndarray     # (3, P) rows (1, (q − p_i)_x, (q − p_i)_y), i the cell owning the point
    n_area: int        # number of area points (the first columns)
    dx: np.ndarray     # (P,) (q − p_i)_x (a view of xy[1])
    dy: np.ndarray     # (P,) (q − p_i)_y (a view of xy[2])
    phi: np.ndarray    # (P,) φ(q)
    dphi: np.ndarray   # (P,) ∂_tφ(q)
    f: np.ndarray      # (P,) f(‖q − p_i‖²)


def density_cutoff(density: RiskDensity, rtol: float = DEFAULT_RTOL) -> float:
    """Terms of φ left out per point (see :func:`evaluate_density`): with φ0 > 0, up to
    ELEMENT_SAFETY · rtol · φ0 over all targets together (so φ, ≥ φ0, changes by less than
    ELEMENT_SAFETY · rtol relatively); with φ0 = 0 nothing can be bounded relatively, and only
    terms below the smallest normal double are left out (exact)."""
    if density.phi0 > 0.0:
        return ELEMENT_SAFETY * rtol * density.phi0 / max(density.n_targets, 1)
    return float(np.finfo(np.float64).tiny)


def _point_runs(tris: FanTriangles, area_q: GroupedTriangleQuadrature, edges: SharedEdges,
                edge_q: EdgePoints) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Every element's run of points (start, count) and bounding disc (centre, radius):
    the fan triangles in grouped order, then the shared edges (offset by the area points)."""
    T = area_q.perm.size
    start = np.empty(T, dtype=np.intp)
    count = np.empty(T, dtype=np.intp)
    for p0, _, t0, t1, K in area_q.groups:
        start[t0:t1] = np.arange(p0, p0 + (t1 - t0) * K, K)
        count[t0:t1] = K
    ctr, rad, _ = triangle_discs(tris.vertices[area_q.perm] if len(area_q.groups) > 1 else tris.vertices)
    eo = edge_q.owner
    if eo.size:
        es = np.flatnonzero(np.concatenate(([True], eo[1:] != eo[:-1])))
        ec = np.diff(np.append(es, eo.size))
        k = eo[es]
        a, b = edges.a[k], edges.b[k]
        ectr = a + b
        ectr *= 0.5
        d = b - a
        erad = 0.5 * np.hypot(d[:, 0], d[:, 1])
        start = np.concatenate([start, es + area_q.weights.size])
        count = np.concatenate([count, ec])
        ctr = np.concatenate([ctr, ectr])
        rad = np.concatenate([rad, erad])
    return start, count, ctr, rad


def evaluate_density(p: np.ndarray, tris: FanTriangles, area_q: GroupedTriangleQuadrature,
                     edges: SharedEdges, edge_q: EdgePoints, density: RiskDensity, sensing: Sensing,
                     out: np.ndarray | None = None, rtol: float = DEFAULT_RTOL) -> PointValues:
    """φ, ∂_tφ (SPEC §1, the corrected ∂_tφ) and f(‖q − p_i‖²) at every area and edge point;
    i is the cell owning the point (cell i for an edge point of E_ij). A target is left out
    of an element whose bounding disc is so far from it that its term is below
    :func:`density_cutoff` (``rtol``) everywhere in the element (:meth:`RiskDensity.skip_bound`).
    ``out``: optional (3, P) buffer for :attr:`PointValues.xy`."""
    NP = area_q.weights.size
    XY = np.empty((3, NP + edge_q.weights.size)) if out is None else out
    XY[0] = 1.0
    own = np.concatenate([tris.cell[area_q.owner], edges.i[edge_q.owner]])
    Qx = np.concatenate([area_q.xy[0], edge_q.xy[0]])
    Qy = np.concatenate([area_q.xy[1], edge_q.xy[1]])
    dx = np.subtract(Qx, np.ascontiguousarray(p[:, 0])[own], out=XY[1])
    dy = np.subtract(Qy, np.ascontiguousarray(p[:, 1])[own], out=XY[2])
    phi, dphi = density._phi_and_dphi_runs(Qx, Qy, *_point_runs(tris, area_q, edges, edge_q),
                                           density_cutoff(density, rtol))
    r2 = dx * dx
    r2 += dy * dy
    return PointValues(XY, NP, dx, dy, phi, dphi, sensing.f(r2))


class CellIntegrals(NamedTuple):
    """Area integrals over every cell V_i (see :func:`area_integrals`)."""

    areas: np.ndarray        # (n,) ∫ 1
    masses: np.ndarray       # (n,) m = ∫ φ
    gen_masses: np.ndarray   # (n,) m̃ = ∫ φ̃_i
    dmdt: np.ndarray         # (n,) ∂_t m = ∫ ∂_tφ
    gen_dmdt: np.ndarray     # (n,) ∂_t m̃ = ∫ ∂_tφ̃_i
    moments: np.ndarray      # (n, 2) M' = ∫ (q − p_i) φ  (moments about the generator)
    gen_moments: np.ndarray  # (n, 2) M̃' = ∫ (q − p_i) φ̃_i
    dMdt: np.ndarray         # (n, 2) ∫ (q − p_i) ∂_tφ
    gen_dMdt: np.ndarray     # (n, 2) ∫ (q − p_i) ∂_tφ̃_i
    area_dm: np.ndarray      # (n, 2) ∫ ∂φ̃_i/∂p_i = ∫ 2λ (q − p_i)ᵀ φ̃_i
    area_dM: np.ndarray      # (n, 2, 2) [i, a, b] = ∫ (q − p_i)_a 2λ (q − p_i)_b φ̃_i


def _cell_sums(G: np.ndarray, XY: np.ndarray, q: GroupedTriangleQuadrature, first: np.ndarray) -> np.ndarray:
    """S[k, r, i] = Σ over cell i's area points of G[k] · XY[r]: one batched matmul per rule
    group (its triangles have K contiguous points each), then triangles -> cells."""
    nk, nr, T = G.shape[0], XY.shape[0], q.perm.size
    S_grp = np.empty((T, nk, nr))
    for p0, p1, t0, t1, K in q.groups:
        nt = t1 - t0
        np.matmul(G[:, p0:p1].reshape(nk, nt, K).transpose(1, 0, 2),
                  XY[:, p0:p1].reshape(nr, nt, K).transpose(1, 2, 0), out=S_grp[t0:t1])
    if len(q.groups) > 1:
        S_tri = np.empty_like(S_grp)
        S_tri[q.perm] = S_grp
    else:
        S_tri = S_grp
    return np.add.reduceat(S_tri, first, axis=0).transpose(1, 2, 0)


def area_integrals(tris: FanTriangles, area_q: GroupedTriangleQuadrature, vals: PointValues,
                   sensing: Sensing, out: np.ndarray | None = None) -> CellIntegrals:
    """m_i = ∫ψ, M'_i = ∫(q − p_i)ψ for ψ ∈ {φ, φ̃_i} (SPEC §2; moments about the generator,
    so that c_i − p_i = M'_i/m_i and the differences below lose no digits to |q| ≫ |q − p_i|),
    the time derivatives ∂_t m_i = ∫∂_tψ and ∫(q − p_i) ∂_tψ (SPEC §3; ∂_tφ̃_i = 2λ f ∂_tφ),
    and the area terms ∫ ∂φ̃_i/∂p_i, ∫ (q − p_i) ∂φ̃_i/∂p_i of ∂m̃_i/∂p_i, ∂M̃'_i/∂p_i (SPEC
    §3: ∂φ̃_i/∂p_i = 2λ (q − p_i)ᵀ φ̃_i). ``out``: optional (len(AREA_INTEGRANDS), n_area)
    work buffer."""
    NP = vals.n_area
    w = area_q.weights
    lam2 = 2.0 * sensing.lam
    G = np.empty((len(AREA_INTEGRANDS), NP)) if out is None else out   # rows: AREA_INTEGRANDS
    G[0] = w
    np.multiply(w, vals.phi[:NP], out=G[1])            # w φ
    np.multiply(w, vals.dphi[:NP], out=G[3])           # w ∂tφ
    lf = lam2 * vals.f[:NP]
    np.multiply(lf, G[1], out=G[2])                    # w φ̃
    np.multiply(lf, G[3], out=G[4])                    # w ∂tφ̃
    lg = lam2 * G[2]
    np.multiply(lg, vals.dx[:NP], out=G[5])            # w 2λ φ̃ (q − p_i)_x  (area term)
    np.multiply(lg, vals.dy[:NP], out=G[6])
    S = _cell_sums(G, vals.xy, area_q, tris.first)     # (7, 3, n): rows (1, (q − p_i)_x, (q − p_i)_y)
    return CellIntegrals(
        areas=S[0, 0], masses=S[1, 0], gen_masses=S[2, 0], dmdt=S[3, 0], gen_dmdt=S[4, 0],
        moments=S[1, 1:].T, gen_moments=S[2, 1:].T, dMdt=S[3, 1:].T, gen_dMdt=S[4, 1:].T,
        area_dm=S[5:7, 0].T, area_dM=S[5:7, 1:].transpose(2, 1, 0))


def centroids(masses: np.ndarray, moments: np.ndarray) -> np.ndarray:
    """c_i − p_i = M'_i / m_i (SPEC §2; M' the moments about the generators, as
    :func:`area_integrals` gives them), (n, 2)."""
    return moments / masses[:, None]


def centroid_rates(masses: np.ndarray, offset: np.ndarray, dmdt: np.ndarray, dMdt: np.ndarray) -> np.ndarray:
    """∂_t c_i = (∫ (q − p_i) ∂_tψ − (c_i − p_i) ∂_t m_i) / m_i (SPEC §3; thesis 3.16–3.17 about
    p_i, the same quantity), ``offset`` = c − p, (n, 2)."""
    return (dMdt - offset * dmdt[:, None]) / masses[:, None]


class EdgeIntegrals(NamedTuple):
    """Shared-edge integrals of SPEC §3 (see :func:`edge_integrals`) of ψ r u / d_ij, indexed
    [s, r, u, ·] by the density s: ψ ∈ (φ, φ̃_i), the moment r ∈ (1, q_x, q_y) and the factor u."""

    #: (2, 3, 4, E) per directed edge, u = ((p_j − q)_x, (p_j − q)_y, (q − p_i)_x, (q − p_i)_y)
    per_edge: np.ndarray
    #: (2, 3, 2, n) per cell, u = ((q − p_i)_x, (q − p_i)_y), summed over the cell's edges
    per_cell: np.ndarray


def edge_integrals(p: np.ndarray, edges: SharedEdges, edge_q: EdgePoints, vals: PointValues,
                   sensing: Sensing) -> EdgeIntegrals:
    """∫_{E_ij} ψ r (p_j − q)ᵀ/d_ij ds per directed edge and Σ_j ∫_{E_ij} ψ r (q − p_i)ᵀ/d_ij ds
    per cell, r ∈ (1, q − p_i), ψ ∈ {φ, φ̃_i}: the edge terms of ∂m_i/∂p_j, ∂M'_i/∂p_j (SPEC §3;
    moments about p_i as in :func:`area_integrals`)."""
    n, NP = p.shape[0], vals.n_area
    we, eo = edge_q.weights, edge_q.owner
    NE, E = we.size, edges.i.size
    px, py = np.ascontiguousarray(p[:, 0]), np.ascontiguousarray(p[:, 1])
    ddx, ddy = px[edges.j] - px[edges.i], py[edges.j] - py[edges.i]
    inv_d = (1.0 / np.sqrt(ddx * ddx + ddy * ddy))[eo]
    wpe = we * vals.phi[NP:] * inv_d                   # w φ / d_ij
    wge = (2.0 * sensing.lam) * vals.f[NP:] * wpe      # w φ̃ / d_ij
    G = np.empty((2, 4, NE))                           # [s, u, point]: w ψ u / d_ij
    U = G[0]
    U[2] = vals.dx[NP:]
    U[3] = vals.dy[NP:]
    np.subtract(ddx[eo], U[2], out=U[0])               # p_j − q = (p_j − p_i) − (q − p_i)
    np.subtract(ddy[eo], U[3], out=U[1])
    np.multiply(wge, U, out=G[1])
    U *= wpe
    # Σ over each edge's (contiguous) points of G[s, u] · (1, (q − p_i)_x, (q − p_i)_y): one
    # batched matmul per run of edges with equal point counts (segment_quadrature_rows groups
    # the edges by rule)
    Gr = G.reshape(8, NE)
    R = vals.xy[:, NP:]
    S = np.empty((E, 8, 3))
    if NE:
        starts = np.flatnonzero(np.concatenate(([True], eo[1:] != eo[:-1])))
        cnt = np.diff(np.append(starts, NE))
        cut = np.flatnonzero(np.concatenate(([True], cnt[1:] != cnt[:-1], [True])))
        for a, b in zip(cut[:-1], cut[1:]):
            K, p0 = int(cnt[a]), int(starts[a])
            p1 = p0 + (b - a) * K
            S[eo[starts[a:b]]] = np.matmul(Gr[:, p0:p1].reshape(8, b - a, K).transpose(1, 0, 2),
                                           R[:, p0:p1].reshape(3, b - a, K).transpose(1, 2, 0))
    Se = np.ascontiguousarray(S.reshape(E, 2, 4, 3).transpose(1, 3, 2, 0))   # [s, r, u, edge]
    Sd = _segment_sums(_leading_rows(Se[:, :, 2:]), edges.i, n).reshape(2, 3, 2, n)
    return EdgeIntegrals(Se, Sd)


def jacobian_pairs(n: int, edges: SharedEdges) -> tuple[np.ndarray, np.ndarray]:
    """The blocks of J = ∂c/∂p that can be non-zero (SPEC §3): (i, i) and every directed edge
    (i, j), sorted by (i, j). Returns ``(pairs (n + E, 2), perm)``, ``perm`` taking
    [diagonal, edges in :func:`shared_edges` order] to the sorted order."""
    ar_n = np.arange(n)
    pi = np.concatenate([ar_n, edges.i])
    pj = np.concatenate([ar_n, edges.j])
    perm = np.argsort(pi * n + pj)  # keys unique: np.lexsort's order at a tenth of the cost
    pairs = np.empty((n + edges.i.size, 2), dtype=pi.dtype)
    pairs[:, 0] = pi[perm]
    pairs[:, 1] = pj[perm]
    return pairs, perm


def centroid_jacobians(cint: CellIntegrals, eint: EdgeIntegrals, plain_c: np.ndarray, gen_c: np.ndarray,
                       pairs: np.ndarray, perm: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Blocks ∂c_i/∂p_k = (∂M_i/∂p_k − c_i ∂m_i/∂p_k) / m_i at ``pairs`` (SPEC §3), for ψ = φ
    and ψ = φ̃_i: ``(plain (n + E, 2, 2), generalized (n + E, 2, 2))``. Off the diagonal ∂m, ∂M
    are the edge terms; on it the edge terms summed over N_i, plus the area term for φ̃_i.
    Computed about p_i (a fixed translation, not differentiated: ∂M − c ∂m is invariant):
    ``plain_c``, ``gen_c`` are the offsets c_i − p_i and the moments those of
    :func:`area_integrals` / :func:`edge_integrals`."""
    Se, Sd = eint
    n, E = Sd.shape[-1], Se.shape[-1]
    # ∂m [s, pair, b], ∂M [s, pair, a, b] for s = (plain, generalized), diagonal first
    # (Se/Sd rows: r = 0 -> ∂m, r = 1 + a -> ∂M_a)
    all_dm = np.empty((2, n + E, 2))
    all_dM = np.empty((2, n + E, 2, 2))
    all_dm[:, :n] = Sd[:, 0].transpose(0, 2, 1)
    all_dm[:, n:] = Se[:, 0, 0:2].transpose(0, 2, 1)
    all_dM[:, :n] = Sd[:, 1:].transpose(0, 3, 1, 2)
    all_dM[:, n:] = Se[:, 1:, 0:2].transpose(0, 3, 1, 2)
    all_dm[1, :n] += cint.area_dm
    all_dM[1, :n] += cint.area_dM
    all_dm = all_dm[:, perm]
    all_dM = all_dM[:, perm]
    rows = pairs[:, 0]
    cen2 = np.empty((2, n, 2))
    cen2[0], cen2[1] = plain_c, gen_c
    mass2 = np.empty((2, n))
    mass2[0], mass2[1] = cint.masses, cint.gen_masses
    all_dM -= cen2[:, rows, :, None] * all_dm[:, :, None, :]
    all_dM /= mass2[:, rows, None, None]
    return all_dM[0], all_dM[1]


def coverage_metric(cint: CellIntegrals, sensing: Sensing) -> tuple[float, float, float]:
    """``(H, H_norm, ∫_Ω φ)``: H = Σ_i ∫_{V_i} f φ = Σ_i m̃_i / (2λ) (thesis 2.13, SPEC §2;
    φ̃_i = 2λ f φ) and H_norm = H / (μ ∫_Ω φ) ∈ (0, 1]."""
    total = float(cint.masses.sum())
    H = float(cint.gen_masses.sum()) / (2.0 * sensing.lam)
    return H, H / (sensing.mu * total), total


def coverage_errors(s: CoverageState, ref: CoverageState, density: RiskDensity) -> dict[str, float]:
    """The errors ``rtol`` bounds (docs/benchmarks.md, "Partition accuracy"): the worst over
    cells and both densities (φ and φ̃) of ``s`` against a converged ``ref`` of the same
    configuration, each against the natural scale of the quantity —

    * ``masses``: |m − m_ref| / m_ref;
    * ``centroids``: |c − c_ref| / √(area of the cell);
    * ``jacobian``: |∂c_i/∂p_j − ref| / max(1, |ref|) entry-wise, |ref| the largest entry of the
      reference block (blocks are dimensionless; ≈ 1 at a centroidal configuration);
    * ``dcdt``: |∂_t c − ref| / max_h ‖q̄̇_h‖₁ (the targets' speed; 1 without moving targets).
    """
    tv = cast(np.ndarray, density.target_velocities)
    speed = float(np.abs(tv).sum(axis=1).max()) if tv.size else 0.0
    size = np.sqrt(ref.areas)[:, None]

    def block(a: np.ndarray, b: np.ndarray) -> float:
        if a.size == 0:
            return 0.0
        return float((np.abs(a - b).max(axis=(1, 2)) / np.maximum(1.0, np.abs(b).max(axis=(1, 2)))).max())

    return {
        "masses": float(max(np.max(np.abs(s.masses - ref.masses) / ref.masses),
                            np.max(np.abs(s.gen_masses - ref.gen_masses) / ref.gen_masses))),
        "centroids": float(max(np.max(np.abs(s.centroids - ref.centroids) / size),
                               np.max(np.abs(s.gen_centroids - ref.gen_centroids) / size))),
        "jacobian": max(block(s.jac_blocks, ref.jac_blocks), block(s.plain_jac_blocks, ref.plain_jac_blocks)),
        "dcdt": float(max(np.max(np.abs(s.dcdt - ref.dcdt)), np.max(np.abs(s.plain_dcdt - ref.plain_dcdt)))
                      / (speed or 1.0)),
    }


def compute_coverage(
    positions: np.ndarray,
    workspace: Workspace,
    density: RiskDensity,
    sensing: Sensing = Sensing(),  # noqa: B008 - a frozen value object, safe to share
    t: float = 0.0,
    *,
    h_max: float | None = None,
    order: int | None = None,
    edge_order: int | None = None,
    rtol: float = DEFAULT_RTOL,
    kernel: Kernel | None = None,
) -> CoverageState:
    """Partition, integrals, Jacobians and time derivatives at one instant (SPEC §2–3).

    Parameters
    ----------
    positions: (n, 2) generator (agent) positions.
    workspace, density, sensing: Ω, the density snapshot φ(·, t) and f.
    t: time stamp stored in the result (the density is already a snapshot at t).
    h_max: fixed quadrature sub-element size (then ``order``/``edge_order`` are used for every
        element, default FIXED_TRIANGLE_ORDER and FIXED_EDGE_ORDER); default None: adaptive,
        :func:`local_scale`/:func:`local_rule`.
    order, edge_order: with ``h_max``, the Gauss–Legendre orders of the triangle and segment rules;
        without it, caps on the adaptive orders.
    rtol: the accuracy setting (:data:`RTOL_RANGE`; DEFAULT_RTOL for controllers, TIGHT_RTOL for
        finite differences): the adaptive rules (:func:`local_rule`) and the targets left out of
        far elements (:func:`density_cutoff`) follow it. Measured errors: docs/benchmarks.md,
        "Partition accuracy". With ``h_max`` it only sets the density cut-off.
    kernel: "compiled" (maacc_mj._kernels.coverage: the same rules, points and formulas, cell
        by cell in one compiled pass) or "numpy" (the stages of this module, the reference);
        default: the environment variable :data:`KERNEL_ENV`, else "compiled"
        (:func:`resolve_kernel`; if the extension is not built, the default falls back to
        "numpy" with one RuntimeWarning, and an explicit "compiled" raises ImportError). The
        two agree to round-off where no target is left out of an element, and within the
        ``rtol`` cut-off otherwise (the compiled pass leaves targets out
        per sub-element, the NumPy one per chunk of elements; docs/benchmarks.md, "Compiled
        partition kernel").

    Raises ValueError for bad shapes, a bad ``rtol``, coincident generators or an empty cell (a
    generator far outside Ω).
    """
    rtol = check_rtol(rtol)
    p = _as_positions(positions)
    if resolve_kernel(kernel) == "compiled" and _compiled_available(explicit=kernel == "compiled"):
        return _coverage_compiled(p, workspace, density, sensing, t, h_max, order, edge_order, rtol)
    cells = partition_cells(p, workspace)
    tris, edges = fan_triangles(cells), shared_edges(cells)
    area_q = area_quadrature(tris, density, sensing, h_max, order, rtol)
    edge_q = edge_quadrature(edges, density, sensing, h_max, edge_order, rtol)
    n_area = area_q.weights.size
    vals = evaluate_density(p, tris, area_q, edges, edge_q, density, sensing,
                            out=_scratch("cov.XY", (3, n_area + edge_q.weights.size)), rtol=rtol)
    cint = area_integrals(tris, area_q, vals, sensing, out=_scratch("cov.G", (len(AREA_INTEGRANDS), n_area)))
    # offsets c − p from the moments about the generators (see area_integrals)
    dc, gdc = centroids(cint.masses, cint.moments), centroids(cint.gen_masses, cint.gen_moments)
    plain_dcdt = centroid_rates(cint.masses, dc, cint.dmdt, cint.dMdt)
    gen_dcdt = centroid_rates(cint.gen_masses, gdc, cint.gen_dmdt, cint.gen_dMdt)
    eint = edge_integrals(p, edges, edge_q, vals, sensing)
    pairs, perm = jacobian_pairs(p.shape[0], edges)
    plain_blocks, gen_blocks = centroid_jacobians(cint, eint, dc, gdc, pairs, perm)
    H, H_norm, total = coverage_metric(cint, sensing)
    c, gc = p + dc, p + gdc
    return CoverageState(
        t=float(t),
        positions=_ro(p),
        cells=_ro_split(cells.vertices, cells.start),
        edge_labels=_ro_split(cells.labels, cells.start),
        neighbors=tuple(neighbour_lists(cells)),
        masses=_ro(cint.masses), centroids=_ro(c), gen_masses=_ro(cint.gen_masses), gen_centroids=_ro(gc),
        jac_pairs=_ro(pairs), jac_blocks=_ro(gen_blocks), plain_jac_blocks=_ro(plain_blocks),
        dcdt=_ro(gen_dcdt), dmdt=_ro(cint.gen_dmdt), plain_dcdt=_ro(plain_dcdt), plain_dmdt=_ro(cint.dmdt),
        H=H, H_norm=H_norm, total_mass=total, areas=_ro(cint.areas),
        mu=sensing.mu, lam=sensing.lam,
    )


# ====================================================================== compiled path
def resolve_kernel(kernel: str | None = None) -> str:
    """The implementation :func:`compute_coverage` runs: ``kernel`` if given, else the
    environment variable :data:`KERNEL_ENV`, else "compiled" (ValueError for anything not in
    :data:`KERNELS`)."""
    k = kernel if kernel is not None else (os.environ.get(KERNEL_ENV) or "compiled")
    if k not in KERNELS:
        src = "kernel" if kernel is not None else KERNEL_ENV
        raise ValueError(f"{src} must be one of {', '.join(KERNELS)}, got {k!r}")
    return k


_BUILD_HINT = "build it with `python setup.py build_ext --inplace` (or `pip install -e .`)"


@cache
def _kernel_import_error() -> str | None:
    try:
        from ._kernels import coverage  # noqa: F401
    except ImportError as e:
        return str(e)
    return None


def _compiled_available(explicit: bool) -> bool:
    """Whether maacc_mj._kernels.coverage is built. Asked for by name (``kernel="compiled"``)
    and missing: ImportError; by default and missing (a source tree never built): one
    RuntimeWarning, and the NumPy path."""
    err = _kernel_import_error()
    if err is None:
        return True
    if explicit:
        raise ImportError(f"maacc_mj._kernels.coverage is not built ({err}); {_BUILD_HINT}")
    _warn_not_built(err)
    return False


@cache
def _warn_not_built(err: str) -> None:
    import warnings

    warnings.warn(f"maacc_mj._kernels.coverage is not built ({err}): compute_coverage runs the NumPy path; "
                  f"{_BUILD_HINT}", RuntimeWarning, stacklevel=4)


@cache
def _gl_tables(max_order: int) -> tuple[np.ndarray, np.ndarray]:
    """Gauss–Legendre nodes and weights on [0, 1] for orders 0 … max_order as [order, k] rows."""
    x = np.zeros((max_order + 1, max_order))
    w = np.zeros((max_order + 1, max_order))
    for o in range(1, max_order + 1):
        x[o, :o], w[o, :o] = gauss_legendre_01(o)
    x.setflags(write=False)
    w.setflags(write=False)
    return x, w


_EMPTY_F = np.zeros(1)
_EMPTY_I = np.zeros(1, dtype=np.intp)


def _compiled_rules(density: RiskDensity, sensing: Sensing, h_max: float | None, order: int | None,
                    edge_order: int | None, rtol: float) -> tuple:
    """The rule arguments of maacc_mj._kernels.coverage.integrate: what :func:`triangle_rules`
    and :func:`edge_rules` choose by, as tables."""
    return _rule_args(density.beta, sensing.lam, None if h_max is None else float(h_max),
                      None if order is None else int(order), None if edge_order is None else int(edge_order), rtol)


@cache
def _rule_args(beta: tuple[float, float], lam: float, h_max: float | None, order: int | None,
               edge_order: int | None, rtol: float) -> tuple:
    far = 1.0 / math.sqrt(2.0 * lam)
    if h_max is not None:
        h = float(h_max)
        if not h > 0.0:
            raise ValueError(f"h_max must be > 0, got {h_max}")
        o_tri = FIXED_TRIANGLE_ORDER if order is None else int(order)
        o_edge = FIXED_EDGE_ORDER if edge_order is None else int(edge_order)
        if o_tri < 1 or o_edge < 1:
            raise ValueError(f"order must be >= 1, got {o_tri if o_tri < 1 else o_edge}")
        return (True, h, o_tri, h, o_edge, _EMPTY_F, _EMPTY_F, _EMPTY_I, _EMPTY_F, _EMPTY_I, far, far, 0.0,
                *_gl_tables(max(o_tri, o_edge)))
    breaks, reach_of, order_of = _triangle_lookup(rtol, order)
    seg_orders, seg_reach = _candidates(rtol, True, edge_order)
    near = 1.0 / math.sqrt(1.0 / min(beta) ** 2 + 2.0 * lam)
    reach_base = near_sigmas(rtol) * max(beta)
    return (False, 1.0, 1, 1.0, 1, breaks, reach_of, order_of, seg_reach, seg_orders, far, near, reach_base,
            *_gl_tables(max(TABLE_ORDERS)))


@cache
def _skip_reach(beta: tuple[float, float], cutoff: float) -> float:
    """A distance beyond which :meth:`RiskDensity.skip_bound` is below ``cutoff`` (so a
    target that far from an element may be left out of it): the bound is decreasing beyond
    max(β) and ≥ e^{−1/2} below it, so for cutoff < 1/2 the set where it reaches the cut-off
    is [0, d*], d* found by bisection (and widened by 1e-9: evaluating a term is always
    allowed); infinite (nothing left out) otherwise."""
    if not cutoff < 0.5:
        return math.inf
    d = RiskDensity(0.0, beta)
    lo, hi = max(beta), 2.0 * max(beta)
    while d.skip_bound(np.array([hi]))[0] >= cutoff:
        lo, hi = hi, 2.0 * hi
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if mid in (lo, hi):
            break
        if d.skip_bound(np.array([mid]))[0] >= cutoff:
            lo = mid
        else:
            hi = mid
    return hi * (1.0 + 1e-9)


def _compiled_cells(p: np.ndarray, workspace: Workspace) -> Cells:
    """:func:`partition_cells` by maacc_mj._kernels.coverage: the all-pairs clipping for
    n ≤ SMALL_N, the cells from Qhull's triangulation otherwise (the arithmetic of
    maacc_mj.geometry.voronoi_cells_clipped and of maacc_mj.voronoi's passes); the NumPy
    fallback where Qhull cannot triangulate (collinear generators)."""
    from ._kernels import coverage as kc

    tol2 = (1e-10 * workspace.diameter_scale) ** 2
    W = np.ascontiguousarray(workspace.vertices, dtype=np.float64)
    n = p.shape[0]
    if n <= SMALL_N:
        if n == 0 or not np.isfinite(p).all():
            check_generators(p, workspace)   # raises its message
        V, L, size, (d2, i, j) = kc.cells_all_pairs(p, W, tol2, BOUNDARY)
        eps = 1e-12 * workspace.diameter_scale
        if n > 1 and d2 <= eps * eps:
            raise ValueError(f"coincident generators {i} and {j} at {p[i].tolist()}")
    else:
        tri = _triangulate(p) if np.isfinite(p).all() else None
        if tri is None:
            return partition_cells(p, workspace)
        nptr, nidx = tri.vertex_neighbor_vertices
        A, b = workspace.halfplanes()
        V, L, size, (d2, i, j) = kc.cells_delaunay(
            p, np.ascontiguousarray(tri.simplices, dtype=np.intc), np.ascontiguousarray(tri.neighbors, dtype=np.intc),
            np.ascontiguousarray(nptr, dtype=np.intc), np.ascontiguousarray(nidx, dtype=np.intc), W,
            np.ascontiguousarray(A), np.ascontiguousarray(b), INTERIOR_MARGIN * max(1.0, workspace.diameter_scale),
            tol2, BOUNDARY)
        eps = 1e-12 * workspace.diameter_scale
        if d2 <= eps * eps:
            i, j = sorted((i, j))
            raise ValueError(f"coincident generators {i} and {j} at {p[i].tolist()}")
    if size.min() < MIN_CELL_VERTICES:
        bad = int(np.argmax(size < MIN_CELL_VERTICES))
        raise ValueError(f"agent {bad} at {p[bad].tolist()} has an empty Voronoi cell (outside the workspace?)")
    start = np.cumsum(size)
    start -= size
    return Cells(size, start, start + size, V, L)


def _coverage_compiled(p: np.ndarray, workspace: Workspace, density: RiskDensity, sensing: Sensing, t: float,
                       h_max: float | None, order: int | None, edge_order: int | None,
                       rtol: float) -> CoverageState:
    """:func:`compute_coverage` by maacc_mj._kernels.coverage.integrate (one compiled pass
    over the cells: rules, points, density, area and edge integrals, Jacobian blocks)."""
    from ._kernels.coverage import integrate

    cells = _compiled_cells(p, workspace)
    n = p.shape[0]
    cutoff = density_cutoff(density, rtol)
    sca, vec, pairs, blocks, _, _ = integrate(
        cells.vertices, cells.labels, cells.size, cells.start, p,
        density.phi0, density.beta[0], density.beta[1], density.target_positions,
        cast(np.ndarray, density.target_velocities), cutoff, _skip_reach(density.beta, cutoff), sensing.mu, sensing.lam,
        FEW_TARGETS, *_compiled_rules(density, sensing, h_max, order, edge_order, rtol))
    masses, gen_masses = sca[1], sca[2]
    total = float(masses.sum())
    H = float(gen_masses.sum()) / (2.0 * sensing.lam)
    nb = pairs[:, 1][pairs[:, 0] != pairs[:, 1]]
    nb.flags.writeable = False
    counts = np.bincount(pairs[:, 0], minlength=n) - 1
    return CoverageState(
        t=float(t),
        positions=_ro(p),
        cells=_ro_split(cells.vertices, cells.start),
        edge_labels=_ro_split(cells.labels, cells.start),
        neighbors=tuple(cut_at(nb, np.cumsum(counts) - counts)),
        masses=_ro(masses), centroids=_ro(vec[0]), gen_masses=_ro(gen_masses), gen_centroids=_ro(vec[1]),
        jac_pairs=_ro(pairs), jac_blocks=_ro(blocks[1]), plain_jac_blocks=_ro(blocks[0]),
        dcdt=_ro(vec[3]), dmdt=_ro(sca[4]), plain_dcdt=_ro(vec[2]), plain_dmdt=_ro(sca[3]),
        H=H, H_norm=H / (sensing.mu * total), total_mass=total, areas=_ro(sca[0]),
        mu=sensing.mu, lam=sensing.lam,
    )


def compute_coverage_many(
    positions: Sequence[np.ndarray],
    workspace: Workspace | Sequence[Workspace],
    density: RiskDensity | Sequence[RiskDensity],
    sensing: Sensing | Sequence[Sensing] = Sensing(),  # noqa: B008 - a frozen value object, safe to share
    t: float | Sequence[float] = 0.0,
    *,
    threads: int | None = None,
    **kwargs,
) -> list[CoverageState]:
    """:func:`compute_coverage` of several independent configurations (e.g. the worlds of a
    vector env), on up to ``threads`` threads (default: one per configuration, at most
    ``os.cpu_count()``): the compiled kernel's loops run with the GIL released, so the
    configurations overlap there. ``workspace``, ``density``, ``sensing`` and ``t`` are one
    value for all or one per configuration; ``kwargs`` go to every call (``rtol``, ``kernel``,
    …). Returns the states in input order, each bit for bit what its own call gives."""
    from concurrent.futures import ThreadPoolExecutor

    k = len(positions)

    if k == 0:
        return []

    def each(x, name: str) -> list:
        if isinstance(x, (Workspace, RiskDensity, Sensing, numbers.Real)) or np.ndim(x) == 0:
            return [x] * k
        out = list(x)
        if len(out) != k:
            raise ValueError(f"{name}: {len(out)} values for {k} configurations")
        return out

    args = list(zip(positions, each(workspace, "workspace"), each(density, "density"), each(sensing, "sensing"),
                    each(t, "t")))
    workers = min(k, os.cpu_count() or 1) if threads is None else int(threads)
    if workers < 1:
        raise ValueError(f"threads must be >= 1, got {threads}")
    if workers == 1 or k <= 1:
        return [compute_coverage(*a, **kwargs) for a in args]
    with ThreadPoolExecutor(max_workers=workers) as pool:
        return list(pool.map(lambda a: compute_coverage(*a, **kwargs), args))
