"""Bounded Voronoi cells of a convex workspace, from the Delaunay triangulation (SPEC §2).

V_i = Ω ∩ ⋂_j {q : (p_j − p_i)·q ≤ (‖p_j‖² − ‖p_i‖²)/2}, each edge labelled with the
neighbour j across it or −1 on ∂Ω — the same cells as :func:`maacc_mj.geometry.voronoi_cells_clipped`
(the reference, which clips Ω once per Delaunay neighbour in Python), built in a fixed number
of vectorized NumPy passes:

* **interior cells** — a generator that is not on the convex hull, whose incident Delaunay
  triangles all have their circumcentres strictly inside Ω, has the unbounded Voronoi cell
  itself as V_i: the circumcentres of its triangles taken counter-clockwise around p_i (by
  the angle of each triangle's centroid, which never ties, unlike the circumcentres of a
  cocircular set). The edge from the circumcentre of triangle (p_i, p_a, p_b) to the next is
  dual to the Delaunay edge (i, b), so it is labelled b.
* **boundary cells** — every other cell is Ω clipped by the bisectors of its Delaunay
  neighbours, nearest first, by Sutherland–Hodgman on all these cells at once (one pass per
  neighbour rank; a cell with fewer neighbours gets a half-plane that keeps everything). The
  arithmetic is the reference's, so these cells equal the reference's bit for bit.
* Vertices closer than ``rel_tol`` × (workspace size) to the next are merged (the zero-length
  edges of cocircular generators), so a label j ≥ 0 appears iff the shared edge has positive
  length (j ∈ N_i).

Up to :data:`SMALL_N` generators the reference itself is used (plain Python beats NumPy's
per-call overhead there); when Qhull cannot triangulate (collinear generators) every cell is
a boundary cell with all other generators as candidates.
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np

from .geometry import BOUNDARY, VoronoiCell, Workspace, check_generators, voronoi_cells_clipped

__all__ = ["FlatCells", "bounded_voronoi", "voronoi_cells", "clip_cells", "cut_at", "SMALL_N"]

#: up to this many generators the reference clips every cell against all the others in Python
#: (no Qhull call; 0.09 ms at n = 5 against 0.25 ms for the vectorized passes)
SMALL_N = 8
#: a circumcentre must be this far inside Ω (× the workspace size) for its cells to be
#: interior; anything closer to ∂Ω is clipped, which is exact there
INTERIOR_MARGIN = 1e-9


class FlatCells(NamedTuple):
    """Bounded Voronoi cells with their vertices concatenated, cell after cell."""

    vertices: np.ndarray  # (K, 2) counter-clockwise within each cell
    labels: np.ndarray    # (K,) the edge from vertex k to the next: neighbour j, or −1 on ∂Ω
    size: np.ndarray      # (n,) vertices of each cell (0: empty — a generator far outside Ω)
    start: np.ndarray     # (n,) index of each cell's first vertex

    def polygons(self) -> list[VoronoiCell]:
        """The cells as a list of :class:`~maacc_mj.geometry.VoronoiCell` (views)."""
        return [VoronoiCell(v, lab) for v, lab in zip(cut_at(self.vertices, self.start),
                                                      cut_at(self.labels, self.start))]


def cut_at(a: np.ndarray, start: np.ndarray) -> list[np.ndarray]:
    """Views of ``a`` cut at ``start[1:]``: each cell's run of a flat per-vertex array
    (slicing; ``np.split`` costs ≈ 20× more per piece)."""
    b = start.tolist()
    e = b[1:] + [len(a)]
    return [a[i:j] for i, j in zip(b, e)]


def _starts(size: np.ndarray) -> np.ndarray:
    start = np.cumsum(size)
    start -= size
    return start


def _next_in_cell(size: np.ndarray, start: np.ndarray, K: int) -> np.ndarray:
    """Index of the next vertex of the same cell (wrapping at each cell's end)."""
    nxt = np.arange(1, K + 1)
    has = size > 0
    nxt[(start + size - 1)[has]] = start[has]
    return nxt


def _clip_pass(V: np.ndarray, L: np.ndarray, own: np.ndarray, size: np.ndarray, start: np.ndarray,
               a: np.ndarray, b: np.ndarray, lab: np.ndarray):
    """Clip every cell c (vertices V[own == c], contiguous) by {q : a_c · q ≤ b_c}; the new
    edge is labelled lab_c (Sutherland–Hodgman, the arithmetic of
    :func:`maacc_mj.geometry.clip_halfplane`)."""
    K = own.size
    ao = a[own]
    s = ao[:, 0] * V[:, 0] + ao[:, 1] * V[:, 1] - b[own]
    nxt = _next_in_cell(size, start, K)
    inn = s <= 0.0
    cross = np.flatnonzero(inn != inn[nxt])
    cnt = inn.astype(np.intp)
    cnt[cross] += 1
    pos = np.cumsum(cnt)
    total = int(pos[-1]) if K else 0
    pos -= cnt
    oV = np.empty((total, 2))
    oL = np.empty(total, dtype=np.intp)
    oO = np.empty(total, dtype=np.intp)
    pk = pos[inn]
    oV[pk] = V[inn]
    oL[pk] = L[inn]
    oO[pk] = own[inn]
    sa = s[cross]
    nc = nxt[cross]
    t = sa / (sa - s[nc])
    A = V[cross]
    pc = pos[cross] + inn[cross]
    oV[pc] = A + t[:, None] * (V[nc] - A)
    oc = own[cross]
    oL[pc] = np.where(inn[cross], lab[oc], L[cross])  # leaving: the new edge; entering: the old one
    oO[pc] = oc
    nsize = np.bincount(oO, minlength=size.size)
    return oV, oL, oO, nsize, _starts(nsize)


def clip_cells(p: np.ndarray, cells: np.ndarray, workspace: Workspace, indptr: np.ndarray,
               indices: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """V_c for the generators ``cells`` (C,): Ω clipped by the bisector with each candidate
    neighbour ``indices[indptr[c]:indptr[c+1]]`` (CSR over ``cells``, in clipping order).

    Returns ``(vertices (K, 2), labels (K,), owner (K,))``, owner an index into ``cells``,
    non-decreasing."""
    C = cells.size
    W = workspace.vertices
    k = W.shape[0]
    V = np.tile(W, (C, 1))
    L = np.full(C * k, BOUNDARY, dtype=np.intp)
    own = np.repeat(np.arange(C), k)
    size = np.full(C, k, dtype=np.intp)
    start = _starts(size)
    deg = np.diff(indptr)
    xi, yi = p[cells, 0], p[cells, 1]
    ni2 = xi * xi + yi * yi
    for r in range(int(deg.max(initial=0))):
        act = deg > r
        j = np.zeros(C, dtype=np.intp)
        j[act] = indices[indptr[:-1][act] + r]
        xj, yj = p[j, 0], p[j, 1]
        a = np.empty((C, 2))
        a[:, 0] = xj - xi
        a[:, 1] = yj - yi
        a[~act] = 0.0
        b = 0.5 * (xj * xj + yj * yj - ni2)
        b[~act] = 1.0  # inactive: 0·q ≤ 1 keeps everything
        V, L, own, size, start = _clip_pass(V, L, own, size, start, a, b, j)
        if own.size == 0:
            break
    return V, L, own


def _nearest_first(p: np.ndarray, rows: np.ndarray, indptr: np.ndarray, indices: np.ndarray) -> np.ndarray:
    """``indices`` re-ordered within each CSR row by distance to the row's generator (ties by
    the order given)."""
    r = np.repeat(np.arange(rows.size), np.diff(indptr))
    d = p[indices] - p[rows[r]]
    dd = np.einsum("ij,ij->i", d, d)
    if dd.size == 0:
        return indices
    # one float key (row + distance rank within [0, 1)) sorts ~10× faster than np.lexsort
    dd /= 2.0 * dd.max()
    dd += r
    return indices[np.argsort(dd, kind="stable")]


def _all_pairs(n: int) -> tuple[np.ndarray, np.ndarray]:
    indptr = np.arange(0, n * (n - 1) + 1, max(n - 1, 1)) if n > 1 else np.zeros(n + 1, dtype=np.intp)
    full = np.tile(np.arange(n), (n, 1))
    return indptr, full[~np.eye(n, dtype=bool)]


def _triangulate(p: np.ndarray):
    """scipy's Delaunay triangulation, or None when Qhull fails or drops a point."""
    from scipy.spatial import Delaunay, QhullError

    try:
        tri = Delaunay(p)
    except (QhullError, ValueError):
        return None
    return None if len(tri.coplanar) else tri


def _ccw_simplices(p: np.ndarray, S: np.ndarray) -> np.ndarray:
    """The triangles ``S`` (T, 3), each made counter-clockwise."""
    S = S.astype(np.intp, copy=True)
    a, b, c = p[S[:, 0]], p[S[:, 1]], p[S[:, 2]]
    cw = np.flatnonzero((b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0]) < 0)
    if cw.size:
        S[cw, 1], S[cw, 2] = S[cw, 2], S[cw, 1].copy()
    return S


def _circumcentres(p: np.ndarray, S: np.ndarray) -> np.ndarray:
    """(T, 2) circumcentres, computed relative to each triangle's first vertex."""
    a = p[S[:, 0]]
    b = p[S[:, 1]] - a
    c = p[S[:, 2]] - a
    b2 = np.einsum("ij,ij->i", b, b)
    c2 = np.einsum("ij,ij->i", c, c)
    d = 2.0 * (b[:, 0] * c[:, 1] - b[:, 1] * c[:, 0])
    out = np.empty_like(a)
    out[:, 0] = a[:, 0] + (c[:, 1] * b2 - b[:, 1] * c2) / d
    out[:, 1] = a[:, 1] + (b[:, 0] * c2 - c[:, 0] * b2) / d
    return out


def _merge_short_edges(V: np.ndarray, L: np.ndarray, size: np.ndarray, tol2: float):
    """Drop every vertex whose edge to the next is no longer than √tol2, then empty every cell
    left with fewer than 3 vertices."""
    K = V.shape[0]
    start = _starts(size)
    nxt = _next_in_cell(size, start, K)
    e = V[nxt] - V
    keep = np.einsum("ij,ij->i", e, e) > tol2
    own = np.repeat(np.arange(size.size), size)
    nsize = np.bincount(own[keep], minlength=size.size)
    small = nsize < 3
    if small.any():
        keep &= ~small[own]
        nsize[small] = 0
    if keep.all():
        return V, L, nsize
    return V[keep], L[keep], nsize


def bounded_voronoi(positions: np.ndarray, workspace: Workspace, *, rel_tol: float = 1e-10) -> FlatCells:
    """Bounded Voronoi partition of Ω by generators ``positions`` (n, 2), as :class:`FlatCells`
    (see the module docstring; SPEC §2). Raises ValueError for coincident generators or
    non-finite positions; a generator far outside Ω may get an empty cell (size 0)."""
    p = np.asarray(positions, dtype=np.float64)
    n = p.shape[0] if p.ndim == 2 else 0
    if n <= SMALL_N:
        return _flatten(voronoi_cells_clipped(p, workspace, rel_tol=rel_tol))
    tri = _triangulate(p) if p.shape[1] == 2 and np.isfinite(p).all() else None
    if tri is None:
        p = check_generators(p, workspace)
        indptr, cand = _all_pairs(n)
        rows = np.arange(n)
        V, L, own = clip_cells(p, rows, workspace, indptr, _nearest_first(p, rows, indptr, cand))
        size = np.bincount(own, minlength=n)
    else:
        _check_edges(p, tri.simplices, workspace)
        V, L, size = _delaunay_cells(p, tri, workspace)
    V, L, size = _merge_short_edges(V, L, size, (rel_tol * workspace.diameter_scale) ** 2)
    return FlatCells(V, L, size, _starts(size))


def _flatten(cells: list[VoronoiCell]) -> FlatCells:
    size = np.array([len(c.labels) for c in cells], dtype=np.intp)
    return FlatCells(np.concatenate([c.vertices for c in cells]).reshape(-1, 2),
                     np.concatenate([c.labels for c in cells]).astype(np.intp), size, _starts(size))


def _check_edges(p: np.ndarray, S: np.ndarray, workspace: Workspace) -> None:
    """ValueError for coincident generators, read off the Delaunay edges (each generator's
    nearest neighbour is a Delaunay neighbour); the tolerance of
    :func:`~maacc_mj.geometry.check_generators`."""
    d = p[S] - p[S[:, (1, 2, 0)]]
    d2 = np.einsum("tkj,tkj->tk", d, d)
    eps = 1e-12 * workspace.diameter_scale
    k = int(np.argmin(d2))
    if d2.flat[k] <= eps * eps:
        t, e = divmod(k, 3)
        i, j = sorted((int(S[t, e]), int(S[t, (e + 1) % 3])))
        raise ValueError(f"coincident generators {i} and {j} at {p[i].tolist()}")


def _delaunay_cells(p: np.ndarray, tri, workspace: Workspace) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    n = p.shape[0]
    S = _ccw_simplices(p, tri.simplices)
    T = S.shape[0]
    C = _circumcentres(p, S)
    A, b = workspace.halfplanes()
    margin = INTERIOR_MARGIN * max(1.0, workspace.diameter_scale)
    tri_in = np.all(C @ A.T - b < -margin, axis=1)
    # incidences (i, t): i = S[t, k], labelled by b = S[t, k + 2] (the vertex before i)
    inc_i = S.reshape(-1)
    inc_t = np.repeat(np.arange(T), 3)
    inc_b = S[:, (2, 0, 1)].reshape(-1)
    interior = np.ones(n, dtype=bool)
    interior[np.unique(tri.convex_hull)] = False
    interior[inc_i[~tri_in[inc_t]]] = False
    sel = np.flatnonzero(interior[inc_i])
    ii, tt = inc_i[sel], inc_t[sel]
    g = (p[S[tt, 0]] + p[S[tt, 1]] + p[S[tt, 2]]) / 3.0 - p[ii]
    key = np.arctan2(g[:, 1], g[:, 0])   # (−π, π]: one float key, 8 i + angle, sorts by (i, angle)
    key += 8.0 * ii
    order = sel[np.argsort(key)]
    Vi, Li, Oi = C[inc_t[order]], inc_b[order], inc_i[order]
    # boundary cells: Ω clipped by the Delaunay neighbours
    bnd = np.flatnonzero(~interior)
    nptr, nidx = tri.vertex_neighbor_vertices
    deg = (nptr[bnd + 1] - nptr[bnd]).astype(np.intp)
    indptr = np.concatenate([[0], np.cumsum(deg)])
    gather = np.repeat(nptr[bnd] - indptr[:-1], deg) + np.arange(indptr[-1])
    cand = _nearest_first(p, bnd, indptr, nidx[gather].astype(np.intp))
    Vb, Lb, ob = clip_cells(p, bnd, workspace, indptr, cand)
    Ob = bnd[ob]
    own = np.concatenate([Oi, Ob])
    perm = np.argsort(own, kind="stable")
    return (np.concatenate([Vi, Vb])[perm], np.concatenate([Li, Lb])[perm],
            np.bincount(own, minlength=n))


def voronoi_cells(positions: np.ndarray, workspace: Workspace, *, rel_tol: float = 1e-10) -> list[VoronoiCell]:
    """Bounded Voronoi partition of Ω as one :class:`~maacc_mj.geometry.VoronoiCell` per
    generator (:func:`bounded_voronoi`; SPEC §2)."""
    return bounded_voronoi(positions, workspace, rel_tol=rel_tol).polygons()
