"""Convex workspace and bounded Voronoi partition (SPEC §1–2).

* :class:`Workspace` — a strictly convex polygon Ω, stored counter-clockwise.
  Consecutive collinear vertices (and exact repeats) are **removed** (documented choice): the
  polygon is the same set, so the integrals are unchanged.
* :func:`voronoi_cells_clipped` — the reference bounded Voronoi partition,
  V_i = Ω ∩ ⋂_j {q : (p_j − p_i)·q ≤ (‖p_j‖² − ‖p_i‖²)/2}, by Sutherland–Hodgman
  clipping of Ω with the bisectors of the Delaunay neighbours only (SPEC §2); all pairs
  are used for n ≤ 8 or when Qhull fails (collinear generators).
  Each cell edge carries a label: the neighbour index j, or −1 for ∂Ω. The package builds
  the same cells vectorized in :mod:`maacc_mj.voronoi`.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

__all__ = ["Workspace", "VoronoiCell", "voronoi_cells_clipped", "check_generators", "clip_halfplane", "delaunay_pairs",
           "BOUNDARY", "BOUNDARY_REL_TOL"]

BOUNDARY = -1
_ALL_PAIRS_MAX = 8  # use all pairs (no Delaunay) up to this many generators


#: a point within this distance of Ω (relative to the polygon's size and coordinates, see
#: :attr:`Workspace.boundary_tol`) is on the boundary, hence inside: agents' and targets' start
#: positions, the targets' exit from Ω and the run's containment check all use it
BOUNDARY_REL_TOL = 1e-9
#: largest vertex coordinate (m): the partition squares coordinates
MAX_COORDINATE = 1e150


def _turns(w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(cross, dot) of the incoming and outgoing edge at every vertex of a closed polygon."""
    a = w - np.roll(w, 1, axis=0)   # incoming edge
    b = np.roll(w, -1, axis=0) - w  # outgoing edge
    return a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0], np.einsum("ij,ij->i", a, b)


def _self_intersection(v: np.ndarray) -> str | None:
    """Two non-adjacent edges of the closed polygon ``v`` that cross or touch, as a message,
    or None (an edge folding back onto its neighbour is left to the convexity check).

    GEOS decides whether the ring is simple (O(k log k)); only a ring that is not is searched
    for the pair, through an R-tree of its edges."""
    import shapely

    if shapely.is_simple(shapely.linearrings(v)):
        return None
    k = len(v)
    segs = shapely.linestrings(np.stack([v, np.roll(v, -1, axis=0)], axis=1))
    a, b = shapely.STRtree(segs).query(segs, predicate="intersects")
    crossing = (a < b) & ~((b == a + 1) | ((a == 0) & (b == k - 1)))
    if not crossing.any():
        return None
    a, b = a[crossing], b[crossing]
    first = np.lexsort((b, a))[0]
    i, j = int(a[first]), int(b[first])
    return f"self-intersecting polygon: edge {i}-{(i + 1) % k} crosses edge {j}-{(j + 1) % k}"


@dataclass(frozen=True, eq=False)
class Workspace:
    """Strictly convex polygonal workspace Ω (SPEC §1).

    ``vertices`` may be given clockwise or counter-clockwise; they are stored CCW (read-only).
    Consecutive collinear or repeated vertices are removed. Raises :class:`ValueError` for
    fewer than 3 (distinct, non-collinear) vertices, non-finite coordinates, self-intersection
    or non-convexity (naming the offending vertex, 0-based in the input order).
    """

    vertices: np.ndarray
    # derived in __post_init__ (read-only caches)
    _area: float = field(init=False, repr=False, compare=False)
    _centroid: np.ndarray = field(init=False, repr=False, compare=False)
    _A: np.ndarray = field(init=False, repr=False, compare=False)
    _b: np.ndarray = field(init=False, repr=False, compare=False)
    _scale: float = field(init=False, repr=False, compare=False)
    _boundary_tol: float = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        try:
            v = np.array(self.vertices, dtype=np.float64)
        except (TypeError, ValueError):
            raise ValueError("vertices must be an array of shape (k, 2) of numbers") from None
        if v.ndim != 2 or v.shape[1] != 2:
            raise ValueError(f"vertices must have shape (k, 2), got {v.shape}")
        if v.shape[0] < 3:
            raise ValueError(f"fewer than 3 vertices ({v.shape[0]} given)")
        if not np.all(np.isfinite(v)):
            bad = int(np.flatnonzero(~np.all(np.isfinite(v), axis=1))[0])
            raise ValueError(f"vertex {bad} is not finite: {v[bad].tolist()}")
        big = np.abs(v).max(axis=1) > MAX_COORDINATE
        if big.any():
            bad = int(np.argmax(big))
            raise ValueError(f"vertex {bad} {v[bad].tolist()} is too far out: coordinates up to "
                             f"{MAX_COORDINATE:g} m are supported (their squares must not overflow)")
        scale = float(np.max(np.ptp(v, axis=0)))
        if scale <= 0:
            raise ValueError("degenerate polygon: all vertices coincide")
        tol = 1e-12 * scale * scale
        # drop consecutive repeats (to 1e-12 relative; also a closing vertex equal to the first)
        nxt = np.roll(v, -1, axis=0)
        keep = np.sum((nxt - v) ** 2, axis=1) > tol
        v = v[keep]
        if v.shape[0] < 3:
            raise ValueError("fewer than 3 distinct vertices")
        # self-intersection (GEOS, O(k log k))
        why = _self_intersection(v)
        if why is not None:
            raise ValueError(why)
        # drop collinear consecutive vertices (a straight run, not a fold back), all at once,
        # until none is left (keep the input index for messages)
        idx = np.arange(v.shape[0])
        while len(idx) >= 3:
            cr, dot = _turns(v[idx])
            drop = (np.abs(cr) <= tol) & (dot >= -tol)
            if not drop.any():
                break
            idx = idx[~drop]
        if len(idx) < 3:
            raise ValueError("fewer than 3 vertices after removing repeated/collinear vertices")
        w = v[idx]
        signed = 0.5 * float(np.sum(w[:, 0] * np.roll(w[:, 1], -1) - np.roll(w[:, 0], -1) * w[:, 1]))
        if abs(signed) <= tol:
            raise ValueError("degenerate polygon: zero area")
        sgn = 1.0 if signed > 0 else -1.0
        cr, dot = _turns(w)
        concave = sgn * cr <= tol
        if concave.any():
            raise ValueError(f"polygon is not convex at vertex {int(idx[int(np.argmax(concave))])}")
        turn = float(np.sum(np.arctan2(np.abs(cr), dot)))
        if turn > 2.0 * math.pi + 1e-6:
            raise ValueError("self-intersecting polygon (winds more than once)")
        if sgn < 0:
            w = w[::-1].copy()
            signed = -signed
        w = np.ascontiguousarray(w)
        w.setflags(write=False)
        object.__setattr__(self, "vertices", w)
        # cached derived quantities
        x, y = w[:, 0], w[:, 1]
        xn, yn = np.roll(x, -1), np.roll(y, -1)
        cross = x * yn - xn * y
        area = 0.5 * float(cross.sum())
        cx = float(((x + xn) * cross).sum()) / (6.0 * area)
        cy = float(((y + yn) * cross).sum()) / (6.0 * area)
        d = np.stack([xn - x, yn - y], axis=1)
        L = np.hypot(d[:, 0], d[:, 1])
        A = np.stack([d[:, 1], -d[:, 0]], axis=1) / L[:, None]  # outward unit normals (CCW)
        b = np.einsum("ij,ij->i", A, w)
        for arr in (A, b):
            arr.setflags(write=False)
        object.__setattr__(self, "_area", area)
        object.__setattr__(self, "_centroid", np.array([cx, cy]))
        object.__setattr__(self, "_A", A)
        object.__setattr__(self, "_b", b)
        object.__setattr__(self, "_scale", float(np.max(np.ptp(w, axis=0))))
        object.__setattr__(self, "_boundary_tol", BOUNDARY_REL_TOL * max(1.0, self._scale, float(np.abs(w).max())))

    # ------------------------------------------------------------------ properties
    @property
    def n_vertices(self) -> int:
        return int(self.vertices.shape[0])

    @property
    def area(self) -> float:
        """Area of Ω (shoelace)."""
        return self._area

    @property
    def centroid(self) -> np.ndarray:
        """Area centroid of Ω (a fresh (2,) array)."""
        return self._centroid.copy()

    @property
    def diameter_scale(self) -> float:
        """Largest bounding-box side (used for relative tolerances)."""
        return self._scale

    @property
    def edges(self) -> np.ndarray:
        """(k, 2, 2): edge e runs from vertices[e] to vertices[(e + 1) % k] (CCW)."""
        return np.stack([self.vertices, np.roll(self.vertices, -1, axis=0)], axis=1)

    def halfplanes(self) -> tuple[np.ndarray, np.ndarray]:
        """(A (k, 2), b (k,)) with unit outward normals: q ∈ Ω ⇔ A q ≤ b."""
        return self._A.copy(), self._b.copy()

    def contains(self, points: np.ndarray, tol: float = 0.0) -> np.ndarray:
        """Boolean array (...,): A q ≤ b + tol for every edge (tol in metres)."""
        q = np.asarray(points, dtype=np.float64)
        s = q @ self._A.T - self._b
        return np.all(s <= tol, axis=-1)

    @property
    def boundary_tol(self) -> float:
        """Distance (m) within which a point counts as on ∂Ω, hence inside:
        :data:`BOUNDARY_REL_TOL` × max(1, size, largest coordinate), so that Ω's own
        vertices and edge points are inside whatever the rounding of A q − b."""
        return self._boundary_tol

    def inside(self, points: np.ndarray) -> np.ndarray:
        """Boolean array (...,): in Ω or on its boundary, to :attr:`boundary_tol` — the one
        rule for start positions, targets leaving Ω and containment during a run."""
        return self.contains(points, tol=self._boundary_tol)

    def distance_outside(self, points: np.ndarray) -> np.ndarray:
        """(...,) Euclidean distance (m) from each point to Ω (0 inside)."""
        import shapely

        q = np.asarray(points, dtype=np.float64)
        flat = q.reshape(-1, 2)
        out = np.zeros(len(flat))
        far = ~self.contains(flat)
        if far.any():
            poly = shapely.polygons(self.vertices)
            out[far] = shapely.distance(poly, shapely.points(flat[far]))
        return out.reshape(q.shape[:-1])

    def shrunk(self, margin: float) -> np.ndarray:
        """Vertices (CCW) of {q : A q ≤ b − margin}; ValueError if empty."""
        if margin <= 0:
            return self.vertices.copy()
        poly = self.vertices.copy()
        for a, bb in zip(self._A, self._b):
            poly, _ = clip_halfplane(poly, np.zeros(len(poly), dtype=np.intp), a, bb - margin, -1)
            if len(poly) == 0:
                raise ValueError(f"margin {margin} is too large: nothing of the workspace is left")
        return poly

    def project_inside(self, points: np.ndarray, margin: float = 0.0) -> np.ndarray:
        """Nearest point of {q ∈ Ω : dist(q, ∂Ω) ≥ margin} to each point ((..., 2) -> (..., 2)).

        Points already at least ``margin`` inside are returned unchanged.
        """
        q = np.asarray(points, dtype=np.float64)
        shape = q.shape
        q2 = q.reshape(-1, 2)
        poly = self.shrunk(float(margin))
        out = q2.copy()
        A = self._A
        inside = np.all(q2 @ A.T - self._b <= -margin, axis=1)
        if np.all(inside):
            return out.reshape(shape)
        qq = q2[~inside]
        a = poly
        b = np.roll(poly, -1, axis=0)
        d = b - a
        dd = np.einsum("ij,ij->i", d, d)
        dd = np.where(dd > 0, dd, 1.0)
        t = np.einsum("pkj,kj->pk", qq[:, None, :] - a[None], d) / dd
        t = np.clip(t, 0.0, 1.0)
        proj = a[None] + t[..., None] * d[None]
        dist = np.einsum("pkj,pkj->pk", proj - qq[:, None, :], proj - qq[:, None, :])
        best = np.argmin(dist, axis=1)
        out[~inside] = proj[np.arange(len(qq)), best]
        return out.reshape(shape)


class VoronoiCell(NamedTuple):
    """One bounded Voronoi cell: CCW ``vertices`` (k, 2) and ``labels`` (k,) int, where
    ``labels[e]`` labels the edge vertices[e] → vertices[(e+1) % k]: neighbour j or −1 (∂Ω)."""

    vertices: np.ndarray
    labels: np.ndarray


def clip_halfplane(poly: np.ndarray, labels: np.ndarray, a: np.ndarray, b: float, label: int):
    """Sutherland–Hodgman: clip a convex CCW polygon by {q : a·q ≤ b}; new edge gets ``label``.

    Returns (vertices, labels) as NumPy arrays (possibly empty).
    """
    pv = [tuple(map(float, p)) for p in poly]
    lv = [int(x) for x in labels]
    ov, ol = _clip_py(pv, lv, float(a[0]), float(a[1]), float(b), int(label))
    return np.asarray(ov, dtype=np.float64).reshape(-1, 2), np.asarray(ol, dtype=np.intp)


def _clip_py(pv: list, lv: list, ax: float, ay: float, b: float, label: int):
    """Pure-Python clipping on lists of float tuples (fast for the small polygons here)."""
    s = [ax * x + ay * y - b for (x, y) in pv]
    k = len(pv)
    if max(s) <= 0.0:
        return pv, lv
    if min(s) > 0.0:
        return [], []
    ov, ol = [], []
    for e in range(k):
        e1 = e + 1 if e + 1 < k else 0
        sa, sb = s[e], s[e1]
        if sa <= 0.0:
            ov.append(pv[e])
            ol.append(lv[e])
            if sb > 0.0:
                t = sa / (sa - sb)
                (xa, ya), (xb, yb) = pv[e], pv[e1]
                ov.append((xa + t * (xb - xa), ya + t * (yb - ya)))
                ol.append(label)
        elif sb <= 0.0:
            t = sa / (sa - sb)
            (xa, ya), (xb, yb) = pv[e], pv[e1]
            ov.append((xa + t * (xb - xa), ya + t * (yb - ya)))
            ol.append(lv[e])
    return ov, ol


def _all_pairs_py(pl: list) -> tuple[list[int], list[int]]:
    """:func:`delaunay_pairs` for all pairs, in pure Python (small n): same result."""
    n = len(pl)
    indptr = list(range(0, n * (n - 1) + 1, max(n - 1, 1))) if n > 1 else [0] * (n + 1)
    indices: list[int] = []
    for i, (xi, yi) in enumerate(pl):
        row = []
        for j, (xj, yj) in enumerate(pl):
            if j != i:
                dx, dy = xj - xi, yj - yi
                row.append((dx * dx + dy * dy, j))
        row.sort()  # by distance, ties by index (as the stable lexsort)
        indices.extend(j for _, j in row)
    return indptr, indices


def delaunay_pairs(positions: np.ndarray) -> tuple[list[int], list[int]]:
    """Candidate neighbours in CSR form ``(indptr, indices)`` as Python lists, each row sorted
    by distance (nearest first): the Delaunay neighbours, or all other generators for n ≤ 8 or
    when Qhull fails (e.g. all generators collinear)."""
    p = np.asarray(positions, dtype=np.float64)
    n = p.shape[0]
    if n <= _ALL_PAIRS_MAX:
        return _all_pairs_py(p.tolist())
    indptr = indices = None
    if n > _ALL_PAIRS_MAX:
        from scipy.spatial import Delaunay, QhullError

        try:
            tri = Delaunay(p)
            if len(tri.coplanar) == 0:  # Qhull dropped no point
                indptr, indices = tri.vertex_neighbor_vertices
        except (QhullError, ValueError):
            pass
    if indptr is None:
        indptr = np.arange(0, n * (n - 1) + 1, max(n - 1, 1)) if n > 1 else np.zeros(n + 1, dtype=np.intp)
        full = np.tile(np.arange(n), (n, 1))
        indices = full[~np.eye(n, dtype=bool)]
    assert indices is not None
    rows = np.repeat(np.arange(n), np.diff(indptr))
    dd = np.sum((p[indices] - p[rows]) ** 2, axis=1)
    order = np.lexsort((dd, rows))
    return indptr.tolist(), indices[order].tolist()


def check_generators(positions: np.ndarray, workspace: Workspace) -> np.ndarray:
    """``positions`` as a float64 (n, 2) array, n ≥ 1, finite, no two closer than 1e-12 ×
    the workspace size (ValueError naming the first coincident pair otherwise)."""
    p = np.asarray(positions, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 2:
        raise ValueError(f"positions must have shape (n, 2), got {p.shape}")
    n = p.shape[0]
    if n == 0:
        raise ValueError("need at least one generator")
    if not np.isfinite(p).all():
        raise ValueError("positions must be finite")
    eps = 1e-12 * workspace.diameter_scale
    if 1 < n <= _ALL_PAIRS_MAX:
        pl = p.tolist()
        best, bi, bj = math.inf, 0, 0
        for i in range(n):
            xi, yi = pl[i]
            for j in range(i + 1, n):
                dx, dy = pl[j][0] - xi, pl[j][1] - yi
                d2 = dx * dx + dy * dy
                if d2 < best:
                    best, bi, bj = d2, i, j
        if best <= eps * eps:
            raise ValueError(f"coincident generators {bi} and {bj} at {pl[bi]}")
    elif 1 < n <= 64:
        d2 = np.sum((p[:, None, :] - p[None, :, :]) ** 2, axis=-1)
        d2[np.diag_indices(n)] = np.inf
        if d2.min() <= eps * eps:
            gi, gj = (int(x) for x in np.unravel_index(int(np.argmin(d2)), d2.shape))
            raise ValueError(f"coincident generators {gi} and {gj} at {p[gi].tolist()}")
    elif n > 64:
        from scipy.spatial import cKDTree

        pairs = cKDTree(p).query_pairs(eps, output_type="ndarray")
        if len(pairs):
            i, j = pairs[0]
            raise ValueError(f"coincident generators {int(i)} and {int(j)} at {p[i].tolist()}")
    return p


def voronoi_cells_clipped(positions: np.ndarray, workspace: Workspace, *, rel_tol: float = 1e-10) -> list[VoronoiCell]:
    """Bounded Voronoi partition of Ω by generators ``positions`` (n, 2) (SPEC §2) — the
    reference implementation: Ω clipped in Python once per candidate neighbour. The package
    uses :func:`maacc_mj.voronoi.voronoi_cells` (same cells, vectorized); this one is kept as
    the plain statement of the algorithm the tests compare it with.

    Each cell is Ω clipped by the bisector half-planes of its Delaunay neighbours, nearest
    first. Edges shorter than ``rel_tol`` × (workspace size) are merged away, so a label j ≥ 0
    appears iff the shared edge has positive length (j ∈ N_i). Raises ValueError for
    coincident generators or non-finite positions. A generator far outside Ω may get an empty
    cell (vertices of shape (0, 2)).
    """
    p = check_generators(positions, workspace)
    n = p.shape[0]
    scale = workspace.diameter_scale
    pl = p.tolist()
    indptr, cand = delaunay_pairs(p)
    base_v = [tuple(q) for q in workspace.vertices.tolist()]
    base_l = [BOUNDARY] * len(base_v)
    tol2 = (rel_tol * scale) ** 2
    cells: list[VoronoiCell] = []
    for i in range(n):
        xi, yi = pl[i]
        pv, lv = base_v, base_l
        ni2 = xi * xi + yi * yi
        for j in cand[indptr[i]:indptr[i + 1]]:
            xj, yj = pl[j]
            pv, lv = _clip_py(pv, lv, xj - xi, yj - yi, 0.5 * (xj * xj + yj * yj - ni2), j)
            if not pv:
                break
        # merge vertices closer than tol (drops zero-length edges)
        if pv:
            k = len(pv)
            keep_v, keep_l = [], []
            for e in range(k):
                x0, y0 = pv[e]
                x1, y1 = pv[(e + 1) % k]
                if (x1 - x0) ** 2 + (y1 - y0) ** 2 > tol2:
                    keep_v.append(pv[e])
                    keep_l.append(lv[e])
            if len(keep_v) < 3:
                keep_v, keep_l = [], []
            pv, lv = keep_v, keep_l
        cells.append(VoronoiCell(np.asarray(pv, dtype=np.float64).reshape(-1, 2),
                                 np.asarray(lv, dtype=np.intp)))
    return cells
