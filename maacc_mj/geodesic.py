"""Geodesic coverage in non-convex water (docs/spec.md "Geodesic coverage").

:func:`compute_geodesic_coverage` is the non-convex counterpart of
:func:`maacc_mj.partition.compute_coverage`; on convex water without obstacles it *is* that
function (dispatch; today's numbers bit for bit). Its result, :class:`GeodesicCoverageState`,
is a duck type of :class:`~maacc_mj.partition.CoverageState`.

Definitions (d_g the shortest-path length through water, u_i(q) the unit direction in which
the shortest path from p_i to q leaves p_i, w_i = 2λ f(d_g(q, p_i)) φ = 2λμ e^{−λ d_g²} φ):

* cells V_i = {q : d_g(q, p_i) ≤ d_g(q, p_j) ∀ j};
* generalized: m̃_i = ∫_{V_i} w_i, G_i = ∫_{V_i} w_i d_g u_i / m̃_i, c̃_i = p_i + G_i
  (``gen_masses``, ``gen_centroids``); on convex water d_g u_i = q − p_i, so these are
  today's m̃_i = ∫ φ̃_i and c̃_i = ∫ q φ̃_i / m̃_i;
* plain: m_i = ∫_{V_i} φ, c_i = p_i + ∫_{V_i} φ d_g u_i / m_i (today's ∫ q φ / m on convex water);
* H = Σ_i ∫_{V_i} f(d_g) φ = Σ_i m̃_i / (2λ), ∂H/∂p_i = ∫_{V_i} 2λ f φ d_g u_i = m̃_i (c̃_i − p_i)
  (``grad_H``);
* ∂_t m and ∂_t c as today with ∂_tφ (the cells do not move with t);
* Jacobian blocks ∂c_i/∂p_j by central differences of the integrals on the *frozen
  partition* (:data:`FD_STEP`): the quadrature's triangles, labels and first hops are kept,
  the cell boundaries inside the boundary elements are re-solved, so the integrals are
  smooth in p and the difference quotient is accurate to ≈ 1e-9 relative (tests). The 4n
  perturbed configurations are integrated in a few batched calls (:func:`_fd_sums`).

Quadrature. The water is triangulated (constrained Delaunay, shapely); the triangles are
split in four until on each the *label* — the owning agent and the anchor (the last corner
of the shortest path, or "direct") — is one (checked at 7 points), or two labels are
separated by one curve. The integrand is smooth where the label is one (anchored: smooth in
collapsed coordinates with the apex at the anchor corner, which is always a triangle
vertex); in a two-label triangle the curve is found exactly on each Gauss ray from the lone
vertex (a cell boundary or a cut locus: Newton on d_A − d_B; a shadow boundary: the line
through the anchor and its predecessor), and each side gets its own Gauss rule. Triangles
that are neither (triple junctions, corners on a boundary) are split down to
:func:`min_size` and integrated with per-point labels (the only approximate elements).
The rule sizes and orders come from the measured tables of :mod:`maacc_mj.partition` for
``rtol``.

Compiled kernels (``maacc_mj/_kernels/_geodesic.pyx``, Cython): each level's check points and
their labels, the level's classification (the ray checks of the candidate boundary elements
included), the boundary solver on rays, the fan splitting's error estimate, the boundary
elements' quadrature points, the collapsed Gauss points, the splitting in four, d_g u and the
per-agent sums, and the stars' ray casting. They compute what the NumPy code computes, in the
same order, so the results are the same bit for bit; ``build_partition(..., compiled=False)``
and ``integrate(..., compiled=False)`` run that NumPy code, the reference the tests compare the
kernels with (docs/benchmarks.md "Geodesic partition").
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cached_property, lru_cache
from typing import Any, Literal, NamedTuple

import numpy as np

from ._kernels import _geodesic as _kgeo
from .density import RiskDensity, Sensing
from .partition import CentroidSet, CoverageState, compute_coverage, local_rule, local_scale, triangle_discs
from .quadrature import DEFAULT_RTOL, TIGHT_RTOL, check_rtol, gauss_legendre_01
from .water import Sources, StarSet, Water, labeller_args, nearest_labels, nearest_labels_compiled

#: what :class:`GeodesicCoverageState` provides of a controller's ``requires``
#: (:data:`maacc_mj.runner.REQUIREMENTS`): the centroid term, its ∂t terms (analytic) and the
#: Jacobian blocks (central differences, computed when read)
PROVIDES = frozenset({"centroids", "dcdt", "dmdt", "jacobian"})

__all__ = ["compute_geodesic_coverage", "GeodesicCoverageState", "GeodesicPartition", "build_partition",
           "DEFAULT_RTOL", "TIGHT_RTOL", "FD_STEP", "min_size", "grid_reference",
           "brute_force_distance", "integrate"]

Kind = Literal["generalized", "plain"]

#: relative step (of the length scale min(1/√(2λ), diameter)) of the frozen-partition central
#: differences that give the Jacobian blocks
FD_STEP = 1e-6
#: the 7-point label check is trusted on triangles up to this fraction of the water's diameter
CHECK_FRACTION = 1.0 / 8.0
#: refinement levels at most
MAX_LEVELS = 40
#: check points are the vertices moved this fraction of the way to the centroid
NUDGE = 1e-4
#: Newton iterations for the boundary on a ray
#: :func:`min_size` factor (measured: the errors stay below rtol, docs/spec.md §8)
MIN_SIZE_FACTOR = 0.5


def min_size(rtol: float, scale: float) -> float:
    """Size (m) below which a triangle of mixed labels is integrated with per-point labels:
    MIN_SIZE_FACTOR · √rtol · scale (its misassigned area is O(size²), a relative O(rtol) of a cell)."""
    return MIN_SIZE_FACTOR * math.sqrt(rtol) * scale


# ====================================================================== helpers
def _longest(tri: np.ndarray) -> np.ndarray:
    e0 = tri[:, 1] - tri[:, 0]
    e1 = tri[:, 2] - tri[:, 1]
    e2 = tri[:, 0] - tri[:, 2]
    return np.sqrt(np.maximum(np.maximum((e0 * e0).sum(1), (e1 * e1).sum(1)), (e2 * e2).sum(1)))


def _split4(tri: np.ndarray, vc: np.ndarray, compiled: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """Each triangle (T, 3, 2) into 4 (orientation kept); ``vc`` the corner index of each
    vertex (−1: none), midpoints −1. The compiled kernel, or the NumPy reference."""
    if compiled:
        out = np.empty((4 * tri.shape[0], 3, 2))
        ovc = np.empty((4 * tri.shape[0], 3), dtype=np.intp)
        if tri.shape[0]:
            _kgeo.split4(_c(tri), _c(vc, np.intp), out, ovc)
        return out, ovc
    a, b, c = tri[:, 0], tri[:, 1], tri[:, 2]
    ab, bc, ca = 0.5 * (a + b), 0.5 * (b + c), 0.5 * (c + a)
    out = np.stack([np.stack([a, ab, ca], 1), np.stack([ab, b, bc], 1),
                    np.stack([ca, bc, c], 1), np.stack([ab, bc, ca], 1)], 1).reshape(-1, 3, 2)
    m = np.full(vc.shape[0], -1, dtype=np.intp)
    ov = np.stack([np.stack([vc[:, 0], m, m], 1), np.stack([m, vc[:, 1], m], 1),
                   np.stack([m, m, vc[:, 2]], 1), np.stack([m, m, m], 1)], 1).reshape(-1, 3)
    return out, ov


def _triangulate(water: Water) -> tuple[np.ndarray, np.ndarray]:
    """Constrained Delaunay triangles of the water (T, 3, 2), CCW, and the reflex-corner index
    of each vertex (T, 3) (−1 if the vertex is not a reflex corner)."""
    import shapely

    tris = shapely.constrained_delaunay_triangles(water.polygon)
    coords = np.array([np.asarray(g.exterior.coords)[:3] for g in tris.geoms])
    ar = ((coords[:, 1, 0] - coords[:, 0, 0]) * (coords[:, 2, 1] - coords[:, 0, 1])
          - (coords[:, 1, 1] - coords[:, 0, 1]) * (coords[:, 2, 0] - coords[:, 0, 0]))
    cw = ar < 0
    coords[cw] = coords[cw][:, ::-1]
    coords = coords[np.abs(ar) > 1e-14 * water.diameter ** 2]
    C = water.reflex_vertices
    vc = np.full(coords.shape[:2], -1, dtype=np.intp)
    if C.shape[0]:
        d = np.hypot(coords[:, :, None, 0] - C[None, None, :, 0], coords[:, :, None, 1] - C[None, None, :, 1])
        hit = d <= water.tol * 10
        k = np.argmax(hit, axis=2)
        vc = np.where(hit.any(axis=2), k, -1)
    return coords, vc


class _Agents(NamedTuple):
    """Positions and the fixed first hops: offsets and first-hop directions per (i, corner)."""

    p: np.ndarray         # (n, 2)
    off: np.ndarray       # (n, k) D_i(v) through the fixed first hop
    hop_u: np.ndarray     # (n, k, 2) unit vector p_i -> first hop


def _agents(p: np.ndarray, first: np.ndarray, C: np.ndarray, G: np.ndarray) -> _Agents:
    n, k = first.shape
    if k == 0:
        return _Agents(p, np.zeros((n, 0)), np.zeros((n, 0, 2)))
    H = C[first]                                              # (n, k, 2)
    rel = H - p[:, None, :]
    r = np.hypot(rel[..., 0], rel[..., 1])
    off = r + G[first, np.arange(k)[None, :]]
    hop_u = rel / np.maximum(r, 1e-300)[..., None]
    return _Agents(p, off, hop_u)


def _g(Q: np.ndarray, ag: _Agents, C: np.ndarray, i: np.ndarray, a: np.ndarray) -> np.ndarray:
    """d_g(q) of the label (agent i, anchor a) by its own formula (a = −1: |q − p_i|)."""
    direct = a < 0
    x = np.where(direct[:, None], ag.p[i], C[np.maximum(a, 0)] if C.shape[0] else ag.p[i])
    off = np.where(direct, 0.0, ag.off[i, np.maximum(a, 0)] if C.shape[0] else 0.0)
    return np.hypot(Q[:, 0] - x[:, 0], Q[:, 1] - x[:, 1]) + off


def _anchor_pos(ag: _Agents, C: np.ndarray, i: np.ndarray, a: np.ndarray) -> np.ndarray:
    direct = a < 0
    if C.shape[0] == 0:
        return ag.p[i]
    return np.where(direct[:, None], ag.p[i], C[np.maximum(a, 0)])


# ====================================================================== the partition
@dataclass(frozen=True, eq=False)
class GeodesicPartition:
    """The frozen quadrature of one configuration: fixed points (uniform and per-point
    labelled elements) and two-label boundary elements (apex X = tri[:, 0], lone label A,
    the others B), with the label data (first hops) that define d_g per label."""

    water: Water
    first: np.ndarray        # (n, k) first corner on the path p_i -> v
    pred: np.ndarray         # (n, k) corner before v (−1: p_i)
    # fixed points
    Q: np.ndarray            # (N, 2)
    W: np.ndarray            # (N,)
    qi: np.ndarray           # (N,) agent
    qa: np.ndarray           # (N,) anchor
    # boundary elements
    btri: np.ndarray         # (B, 3, 2)
    bA: np.ndarray           # (B, 2) (agent, anchor) of the apex side
    bB: np.ndarray           # (B, 2) of the other side
    bshadow: np.ndarray      # (B,) bool: a shadow line (same agent, anchor and predecessor)
    border: np.ndarray       # (B,) Gauss order
    n_leaves: int
    n_fallback: int
    #: the one-label and per-point-labelled elements as triangles, with their (majority)
    #: agent — for drawing the cells
    leaf_tri: np.ndarray = field(default_factory=lambda: np.zeros((0, 3, 2)))
    leaf_agent: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.intp))


def _label_codes(water: Water, S: Sources, stars: StarSet, Q: np.ndarray, compiled: bool = True
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(agent, anchor, code) of the nearest source at each point; code −1 where no source
    reaches the point."""
    i, a, d = (nearest_labels_compiled if compiled else nearest_labels)(water, S, Q, stars)
    k = water.reflex_vertices.shape[0]
    ok = np.isfinite(d)
    code = np.where(ok, i * (k + 1) + a + 1, -1)
    return i, a, code


def _is_ancestor(pred: np.ndarray, i: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Anchor y (−1: the agent) lies on agent i's shortest path to the corner x (x ≥ 0), before
    x: its regions meet x's only along the line through x and its predecessor (a shadow
    line; collinear chains of corners included)."""
    k = pred.shape[1] if pred.ndim == 2 else 0
    hit = np.zeros(x.shape, dtype=bool)
    if k == 0:
        return hit
    cur = np.where(x >= 0, pred[i, np.maximum(x, 0)], -2)
    live = x >= 0
    for _ in range(k + 1):
        hit |= live & (cur == y)
        live &= cur >= 0
        if not live.any():
            break
        cur = np.where(live, pred[i, np.maximum(cur, 0)], -2)
    return hit


def _c(a: np.ndarray, dtype: Any = np.float64) -> np.ndarray:
    return np.ascontiguousarray(a, dtype=dtype)


class _Curves(NamedTuple):
    """Per row, the curve the compiled kernels solve on its rays: a shadow line through xa and
    xb (``shadow``: the shallower anchor and the deeper corner), else
    |q − xa| + oa = |q − xb| + ob (the two labels' anchors and offsets)."""

    shadow: np.ndarray    # (R,) uint8
    xa: np.ndarray        # (R, 2)
    xb: np.ndarray
    oa: np.ndarray        # (R,)
    ob: np.ndarray


def _offset(ag: _Agents, C: np.ndarray, i: np.ndarray, a: np.ndarray) -> np.ndarray:
    return np.where(a < 0, 0.0, ag.off[i, np.maximum(a, 0)] if C.shape[0] else 0.0)


def _curves(ag: _Agents, C: np.ndarray, A: np.ndarray, B: np.ndarray, shadow: np.ndarray, pred: np.ndarray
            ) -> _Curves:
    xa, xb = _anchor_pos(ag, C, A[:, 0], A[:, 1]), _anchor_pos(ag, C, B[:, 0], B[:, 1])
    oa, ob = _offset(ag, C, A[:, 0], A[:, 1]), _offset(ag, C, B[:, 0], B[:, 1])
    sh = np.flatnonzero(shadow)
    if sh.size:
        i = A[sh, 0]
        a, b = A[sh, 1], B[sh, 1]
        deep = np.where(_is_ancestor(pred, i, b, a), b, a)     # the deeper anchor v, its predecessor
        shallow = np.where(deep == b, a, b)
        xa, xb = np.array(xa), np.array(xb)
        xa[sh] = _anchor_pos(ag, C, i, shallow)
        xb[sh] = C[deep]
    return _Curves(_c(shadow, np.uint8), _c(xa), _c(xb), _c(np.broadcast_to(oa, A.shape[:1])),
                   _c(np.broadcast_to(ob, A.shape[:1])))


def _roots(X: np.ndarray, D: np.ndarray, ag: _Agents, C: np.ndarray, A: np.ndarray, B: np.ndarray,
           shadow: np.ndarray, pred: np.ndarray, compiled: bool = True) -> np.ndarray:
    """r* on each ray X + r D (R, 2) where label A's region ends and B's begins (see module
    doc); NaN where the ray has no such crossing in [0, 1]. The compiled kernel
    (:func:`maacc_mj._kernels._geodesic.element_roots`), or the NumPy reference."""
    if not compiled:
        return _roots_reference(X, D, ag, C, A, B, shadow, pred)
    out = np.empty(X.shape[0])
    if X.shape[0]:
        _kgeo.element_roots(_c(X), _c(D), *_curves(ag, C, A, B, shadow, pred), out)
    return out


def _roots_reference(X: np.ndarray, D: np.ndarray, ag: _Agents, C: np.ndarray, A: np.ndarray,
                     B: np.ndarray, shadow: np.ndarray, pred: np.ndarray) -> np.ndarray:
    """:func:`_roots` in NumPy (the reference of the compiled kernel, tests)."""
    R = X.shape[0]
    r = np.full(R, np.nan)
    sh = np.flatnonzero(shadow)
    if sh.size:
        i = A[sh, 0]
        a, b = A[sh, 1], B[sh, 1]
        # the deeper anchor v and its predecessor
        deep = np.where(_is_ancestor(pred, i, b, a), b, a)
        shallow = np.where(deep == b, a, b)
        xs = _anchor_pos(ag, C, i, shallow)
        xv = C[deep]
        e = xv - xs
        den = e[:, 0] * D[sh, 1] - e[:, 1] * D[sh, 0]
        num = e[:, 0] * (xs[:, 1] - X[sh, 1]) - e[:, 1] * (xs[:, 0] - X[sh, 0])
        with np.errstate(divide="ignore", invalid="ignore"):
            rs = num / den
        r[sh] = np.where((rs >= 0) & (rs <= 1), rs, np.nan)
    rt = np.flatnonzero(~shadow)
    if rt.size:
        Xr, Dr = X[rt], D[rt]
        ia, aa, ib, ab = A[rt, 0], A[rt, 1], B[rt, 0], B[rt, 1]
        xa, xb = _anchor_pos(ag, C, ia, aa), _anchor_pos(ag, C, ib, ab)
        oa = np.where(aa < 0, 0.0, ag.off[ia, np.maximum(aa, 0)] if C.shape[0] else 0.0)
        ob = np.where(ab < 0, 0.0, ag.off[ib, np.maximum(ab, 0)] if C.shape[0] else 0.0)

        r[rt] = _roots_numpy(Xr, Dr, xa, xb, oa, ob)
    return r


def _roots_numpy(Xr: np.ndarray, Dr: np.ndarray, xa: np.ndarray, xb: np.ndarray, oa: np.ndarray,
                 ob: np.ndarray) -> np.ndarray:
    """The non-shadow branch of :func:`_roots` in NumPy: the reference of the compiled
    :func:`maacc_mj._kernels._geodesic.roots` (tests)."""
    R = Xr.shape[0]

    def h(t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        # t (R, c): c parameters per ray at once
        q = Xr[:, None, :] + t[..., None] * Dr[:, None, :]
        va, vb = q - xa[:, None, :], q - xb[:, None, :]
        la, lb = np.hypot(va[..., 0], va[..., 1]), np.hypot(vb[..., 0], vb[..., 1])
        val = la + oa[:, None] - lb - ob[:, None]
        da = (va[..., 0] * Dr[:, None, 0] + va[..., 1] * Dr[:, None, 1]) / np.maximum(la, 1e-300)
        db = (vb[..., 0] * Dr[:, None, 0] + vb[..., 1] * Dr[:, None, 1]) / np.maximum(lb, 1e-300)
        return val, da - db

    # |q − x_a| − |q − x_b| = c on q = X + r D: squaring once leaves
    # L(r) = |q − x_a|² − |q − x_b|² − c² = α + β r = 2c |q − x_b|, squaring again a
    # quadratic in r (a line if c = 0); then two Newton steps polish the root
    c = ob - oa
    wv = Xr - xb
    al = (2.0 * (Xr * (xb - xa)).sum(1) + (xa * xa).sum(1) - (xb * xb).sum(1)) - c * c
    be = 2.0 * (Dr * (xb - xa)).sum(1)
    c4 = 4.0 * c * c
    qa_ = be * be - c4 * (Dr * Dr).sum(1)
    qb_ = 2.0 * (al * be - c4 * (wv * Dr).sum(1))
    qc_ = al * al - c4 * (wv * wv).sum(1)
    with np.errstate(divide="ignore", invalid="ignore"):
        disc = np.sqrt(np.maximum(qb_ * qb_ - 4.0 * qa_ * qc_, 0.0))
        sq = -0.5 * (qb_ + np.copysign(disc, qb_))
        r1 = sq / qa_
        r2 = qc_ / sq
        lin = -al / be
    cands = np.stack([r1, r2, lin], 1)
    cands = np.where(np.isfinite(cands), cands, np.nan)
    inb = (cands >= -1e-9) & (cands <= 1 + 1e-9)
    tk = np.clip(np.nan_to_num(cands, nan=0.5), 0.0, 1.0)
    # the three candidates and the ends r = 0, 1 in one evaluation
    v5, _ = h(np.concatenate([tk, np.zeros((R, 1)), np.ones((R, 1))], axis=1))
    v3 = np.where(inb, np.abs(v5[:, :3]), np.inf)
    h0, h1 = v5[:, 3], v5[:, 4]
    best = np.full(R, np.nan)
    bestv = np.full(R, np.inf)
    for kk in range(3):                      # the first smallest |h| (as a strict running min)
        take = v3[:, kk] < bestv
        best = np.where(take, tk[:, kk], best)
        bestv = np.where(take, v3[:, kk], bestv)
    t = np.nan_to_num(best, nan=0.5)
    for _ in range(2):
        v, dv = h(t[:, None])
        v, dv = v[:, 0], dv[:, 0]
        with np.errstate(divide="ignore", invalid="ignore"):
            tn = t - v / dv
        t = np.where(np.isfinite(tn) & (np.abs(tn - t) < 1e-3), tn, t)
    v = h(t[:, None])[0][:, 0]
    scl = np.hypot(Dr[:, 0], Dr[:, 1])
    good = (h0 <= 0) & (h1 >= 0) & (np.abs(v) <= 1e-9 * np.maximum(scl, 1e-300)) & (t >= 0) & (t <= 1)
    return np.asarray(np.where(good, t, np.nan))


def _duffy(tri: np.ndarray, order: int, compiled: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """Collapsed Gauss points of triangles (T, 3, 2) with the apex at vertex 0:
    (points (T, K, 2), weights (T, K)), K = order². The compiled kernel, or the NumPy reference."""
    if compiled:
        Qc, Wc = np.empty((tri.shape[0], order * order, 2)), np.empty((tri.shape[0], order * order))
        gx, gw = _gauss_table(order)
        _kgeo.duffy(_c(tri), order, gx, gw, Qc, Wc)
        return Qc, Wc
    x, w = gauss_legendre_01(order)
    r = np.repeat(x, order)
    s = np.tile(x, order)
    wt = np.repeat(w, order) * np.tile(w, order) * r
    X, Y, Z = tri[:, 0], tri[:, 1], tri[:, 2]
    P = Y[:, None, :] + s[None, :, None] * (Z - Y)[:, None, :]
    Q = X[:, None, :] + r[None, :, None] * (P - X[:, None, :])
    A2 = np.abs((Y[:, 0] - X[:, 0]) * (Z[:, 1] - X[:, 1]) - (Y[:, 1] - X[:, 1]) * (Z[:, 0] - X[:, 0]))
    return Q, A2[:, None] * wt[None, :]


def _boundary_points(part: GeodesicPartition, ag: _Agents, idx: np.ndarray | None = None, compiled: bool = True
                     ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Points of the boundary elements at positions ``ag`` (with r* re-solved):
    (Q, W, agent, anchor, ok) — ok False if some ray lost its crossing. The compiled kernel
    (:func:`maacc_mj._kernels._geodesic.boundary_points`: the same points in the same order),
    or the NumPy reference."""
    water = part.water
    C = water.reflex_vertices
    sel = np.arange(part.btri.shape[0]) if idx is None else idx
    if compiled and sel.size:
        orders = part.border[sel]
        uo = np.unique(orders)
        groups_e = [sel[orders == o] for o in uo.tolist()]
        es = _c(np.concatenate(groups_e), np.intp)
        gstart = _c(np.concatenate([[0], np.cumsum([g_.size for g_ in groups_e])]), np.intp)
        N = int(sum(2 * g_.size * o * o for g_, o in zip(groups_e, uo.tolist())))
        cv = _curves(ag, C, part.bA[es], part.bB[es], part.bshadow[es], part.pred)
        gx, gw = _gauss_table(int(uo.max()))
        Q, W = np.empty((N, 2)), np.empty(N)
        qi, qa = np.empty(N, dtype=np.intp), np.empty(N, dtype=np.intp)
        okk = _kgeo.boundary_points(_c(part.btri), es, gstart, _c(uo, np.intp), cv.shadow, cv.xa, cv.xb, cv.oa,
                                    cv.ob, _c(part.bA, np.intp), _c(part.bB, np.intp), gx, gw,
                                    np.empty((es.size, int(uo.max()))), Q, W, qi, qa)
        return Q, W, qi, qa, np.array(bool(okk))
    outs_Q, outs_W, outs_i, outs_a = [], [], [], []
    ok = True
    orders = part.border[sel]
    groups = []
    Xs, Ds, reps = [], [], []
    for o in np.unique(orders).tolist():
        e = sel[orders == o]
        tri = part.btri[e]
        x, w = gauss_legendre_01(o)
        X, Y, Z = tri[:, 0], tri[:, 1], tri[:, 2]
        P = Y[:, None, :] + x[None, :, None] * (Z - Y)[:, None, :]       # (T, o, 2) ray ends
        Dv = P - X[:, None, :]
        Xs.append(np.repeat(X, o, axis=0))
        Ds.append(Dv.reshape(-1, 2))
        reps.append(np.repeat(e, o))
        groups.append((o, e, tri, x, w, X, Y, Z, Dv))
    rs_all = np.zeros(0)
    if groups:
        rep = np.concatenate(reps)
        rs_all = _roots(np.concatenate(Xs), np.concatenate(Ds), ag, C, part.bA[rep], part.bB[rep],
                        part.bshadow[rep], part.pred, compiled)
    at = 0
    for o, e, tri, x, w, X, Y, Z, Dv in groups:
        T = tri.shape[0]
        rs = rs_all[at:at + T * o].reshape(T, o)
        at += T * o
        if not np.all(np.isfinite(rs)):
            ok = False
            rs = np.nan_to_num(rs, nan=0.5)
        A2 = np.abs((Y[:, 0] - X[:, 0]) * (Z[:, 1] - X[:, 1]) - (Y[:, 1] - X[:, 1]) * (Z[:, 0] - X[:, 0]))
        for side in (0, 1):
            if side == 0:
                r0, L = np.zeros_like(rs), rs
                lab = part.bA[e]
            else:
                r0, L = rs, 1.0 - rs
                lab = part.bB[e]
            rr = r0[:, :, None] + L[:, :, None] * x[None, None, :]         # (T, o_s, o_r)
            Q = X[:, None, None, :] + rr[..., None] * Dv[:, :, None, :]
            W = A2[:, None, None] * w[None, :, None] * (L[:, :, None] * w[None, None, :]) * rr
            outs_Q.append(Q.reshape(-1, 2))
            outs_W.append(W.reshape(-1))
            outs_i.append(np.repeat(lab[:, 0], o * o))
            outs_a.append(np.repeat(lab[:, 1], o * o))
    if not outs_Q:
        z = np.zeros(0)
        return np.zeros((0, 2)), z, z.astype(np.intp), z.astype(np.intp), np.array(ok)
    return (np.concatenate(outs_Q), np.concatenate(outs_W), np.concatenate(outs_i), np.concatenate(outs_a),
            np.array(ok))


def build_partition(p: np.ndarray, water: Water, density: RiskDensity, sensing: Sensing,
                    rtol: float = DEFAULT_RTOL, compiled: bool = True) -> GeodesicPartition:
    """Triangulate, refine and classify (see the module docstring); ``compiled=False`` runs
    the NumPy reference of every compiled stage (tests: the same partition)."""
    C = water.reflex_vertices
    G, _ = water.corner_graph
    S = water.sources(p)
    stars = StarSet.of([water.star(q) for q in p])
    ag = _agents(p, S.first, C, G)
    n = p.shape[0]
    scale = min(1.0 / math.sqrt(2.0 * sensing.lam), water.diameter)
    if density.n_targets:
        scale = min(scale, density.length_scale)
    hmin = min_size(rtol, scale)
    hcheck = CHECK_FRACTION * water.diameter
    if n > 1:
        dd = np.hypot(p[:, None, 0] - p[None, :, 0], p[:, None, 1] - p[None, :, 1])
        dd[np.arange(n), np.arange(n)] = np.inf
        spacing = dd.min(axis=1)
    else:
        spacing = np.full(n, np.inf)
    cached = water._cache.get("geodesic_triangulation")
    if cached is None:                   # the water's own (it does not depend on the agents)
        cached = water._cache["geodesic_triangulation"] = _triangulate(water)
        for arr_ in cached:
            arr_.setflags(write=False)
    tri, vc = cached
    if compiled:
        lab = labeller_args(water, S, stars)
        offs = _c(ag.off)
        preds = _c(S.pred, np.intp).reshape(n, C.shape[0])
        dtol = 1e-9 * max(water.diameter, 1.0)

    fixQ: list[np.ndarray] = []
    fixW: list[np.ndarray] = []
    fixi: list[np.ndarray] = []
    fixa: list[np.ndarray] = []
    b_tri: list[np.ndarray] = []
    b_A: list[np.ndarray] = []
    b_B: list[np.ndarray] = []
    b_sh: list[np.ndarray] = []
    b_o: list[np.ndarray] = []
    n_leaves = 0
    n_fb = 0
    # per-point-labelled fallback triangles, and uniform leaves (tri, vc, agent, anchor)
    fb_tri: list[np.ndarray] = []
    fb_o: list[np.ndarray] = []
    uni: list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]] = []
    leaf_t: list[np.ndarray] = []
    leaf_a: list[np.ndarray] = []

    def rule(t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        ctr, rad, longest = triangle_discs(t)
        h, o = local_rule(longest, local_scale(ctr, rad, density, sensing, rtol), rtol)
        return np.broadcast_to(np.asarray(h, dtype=float), longest.shape), \
            np.broadcast_to(np.asarray(o, dtype=np.intp), longest.shape)

    for _level in range(MAX_LEVELS):
        if tri.shape[0] == 0:
            break
        T = tri.shape[0]
        size = _longest(tri)
        hq, order = rule(tri)
        if compiled:
            ci, ca, code = (np.empty((T, 7), dtype=np.intp) for _ in range(3))
            _kgeo.check_labels(_c(tri), NUDGE, *lab, ci, ca, code)
        else:
            ctr = tri.mean(axis=1)
            chk = np.concatenate([tri + NUDGE * (ctr[:, None, :] - tri),
                                  0.5 * (tri + np.roll(tri, -1, axis=1)) * (1 - NUDGE) + NUDGE * ctr[:, None, :],
                                  ctr[:, None, :]], axis=1)   # (T, 7, 2)
            ci, ca, code = _label_codes(water, S, stars, chk.reshape(-1, 2), compiled)
            ci, ca, code = ci.reshape(T, 7), ca.reshape(T, 7), code.reshape(T, 7)
        if compiled:
            status = np.empty(T, dtype=np.int8)
            rolled = np.empty((T, 3, 2))
            LA, LB = np.empty((T, 2), dtype=np.intp), np.empty((T, 2), dtype=np.intp)
            lsh = np.empty(T, dtype=np.uint8)
            sv, sl = _ray_table(int(order.max()))
            _kgeo.classify(_c(tri), _c(vc, np.intp), _c(size), _c(hq), _c(order, np.intp), _c(ci, np.intp),
                           _c(ca, np.intp), _c(code, np.intp), _c(spacing), float(hcheck), float(hmin), offs, preds,
                           sv, sl, *lab[:18], dtol, *lab[18:], status, rolled, LA, LB, lsh)
            u = np.flatnonzero(status == 0)
            if u.size:
                uni.append((tri[u], vc[u], ci[u, 0], ca[u, 0]))
            g_ = np.flatnonzero(status == 1)
            if g_.size:
                b_tri.append(rolled[g_])
                b_A.append(LA[g_])
                b_B.append(LB[g_])
                b_sh.append(lsh[g_].astype(bool))
                b_o.append(order[g_])
            small = np.flatnonzero(status == 2)
            if small.size:
                fb_tri.append(tri[small])
                fb_o.append(order[small])
                n_fb += small.size
            split = np.flatnonzero(status == 3)
            tri, vc = _split4(tri[split], vc[split])
            continue
        # a triangle holding an agent must be small against that agent's spacing
        holds = np.zeros(T, dtype=bool)
        step = max(1, (1 << 20) // max(T, 1))
        for j0 in range(0, n, step):                 # agents in blocks: (T, block) at once
            x0, x1, x2 = tri[:, None, 0], tri[:, None, 1], tri[:, None, 2]
            px, py = p[None, j0:j0 + step, 0], p[None, j0:j0 + step, 1]
            c0 = (x1[..., 0] - x0[..., 0]) * (py - x0[..., 1]) - (x1[..., 1] - x0[..., 1]) * (px - x0[..., 0])
            c1 = (x2[..., 0] - x1[..., 0]) * (py - x1[..., 1]) - (x2[..., 1] - x1[..., 1]) * (px - x1[..., 0])
            c2 = (x0[..., 0] - x2[..., 0]) * (py - x2[..., 1]) - (x0[..., 1] - x2[..., 1]) * (px - x2[..., 0])
            inside = (c0 >= 0) & (c1 >= 0) & (c2 >= 0)
            holds |= (inside & (size[:, None] > 0.25 * spacing[None, j0:j0 + step])).any(axis=1)
        trusted = (size <= hcheck) & ~holds
        valid: np.ndarray = np.asarray((code >= 0).all(axis=1))
        uniform = valid & (code == code[:, :1]).all(axis=1) & trusted
        # ---- uniform: a leaf (children inherit the label until the rule's size is met)
        u = np.flatnonzero(uniform)
        if u.size:
            uni.append((tri[u], vc[u], ci[u, 0], ca[u, 0]))
        # ---- two labels, one lone vertex
        rest = np.flatnonzero(~uniform)
        cand = rest[valid[rest] & trusted[rest] & (size[rest] <= hq[rest])]
        built = np.zeros(T, dtype=bool)
        if cand.size:
            cv = code[cand, :3]
            lone = np.full(cand.size, -1)
            for x in range(3):
                y, z = (x + 1) % 3, (x + 2) % 3
                m = (cv[:, y] == cv[:, z]) & (cv[:, x] != cv[:, y])
                lone = np.where(m & (lone < 0), x, lone)
            okc = lone >= 0
            cand, lone = cand[okc], lone[okc]
            if cand.size:
                rolled = _roll_rows(tri[cand], lone)
                rvc = _roll_rows(vc[cand][..., None], lone)[..., 0]
                cA = code[cand, lone]
                cB = code[cand, (lone + 1) % 3]
                # edge midpoints: 3 + x is the midpoint of edge (x, x+1); the one opposite the
                # lone vertex is edge (lone+1, lone+2)
                mid_opp = code[cand, 3 + (lone + 1) % 3]
                others = np.stack([code[cand, 3 + lone], code[cand, 3 + (lone + 2) % 3], code[cand, 6]], 1)
                good = (mid_opp == cB) & ((others == cA[:, None]) | (others == cB[:, None])).all(axis=1)
                Ai = np.stack([ci[cand, lone], ca[cand, lone]], 1)
                Bi = np.stack([ci[cand, (lone + 1) % 3], ca[cand, (lone + 1) % 3]], 1)
                same = Ai[:, 0] == Bi[:, 0]
                shadow = same & (_is_ancestor(S.pred, Ai[:, 0], Bi[:, 1], Ai[:, 1])
                                 | _is_ancestor(S.pred, Ai[:, 0], Ai[:, 1], Bi[:, 1]))
                # corners of the labels on the element other than an apex anchor: not smooth
                anc = np.stack([Ai[:, 1], Bi[:, 1]], 1)
                bad_corner = np.zeros(cand.size, dtype=bool)
                for s_ in range(2):
                    for vtx in range(3):
                        if s_ == 0 and vtx == 0:
                            continue
                        bad_corner |= (anc[:, s_] >= 0) & (rvc[:, vtx] == anc[:, s_])
                good &= ~bad_corner | (size[cand] <= hmin)
                g_idx = np.flatnonzero(good)
                if g_idx.size:
                    trial = GeodesicPartition(water, S.first, S.pred, np.zeros((0, 2)), np.zeros(0),
                                              np.zeros(0, np.intp), np.zeros(0, np.intp), rolled[g_idx],
                                              Ai[g_idx], Bi[g_idx], shadow[g_idx], order[cand][g_idx], 0, 0)
                    okr = _rays_ok(trial, ag, S, stars, compiled)
                    g_idx = g_idx[okr]
                    if g_idx.size:
                        b_tri.append(rolled[g_idx])
                        b_A.append(Ai[g_idx])
                        b_B.append(Bi[g_idx])
                        b_sh.append(shadow[g_idx])
                        b_o.append(order[cand][g_idx])
                        built[cand[g_idx]] = True
        # ---- the rest: split, or per-point labels at the minimum size
        left = np.flatnonzero(~uniform & ~built)
        small = left[size[left] <= hmin]
        if small.size:
            fb_tri.append(tri[small])
            fb_o.append(order[small])
            n_fb += small.size
        split = left[size[left] > hmin]
        tri, vc = _split4(tri[split], vc[split], compiled)
    else:
        if tri.shape[0]:
            fb_tri.append(tri)
            fb_o.append(rule(tri)[1])
            n_fb += tri.shape[0]

    # uniform leaves: split to the rule's size (label inherited), apex at the anchor corner
    if compiled and uni:
        lt, li_, la_, lo_, draw = _uniform_leaves(uni, rule)
        gx, gw = _gauss_table(int(lo_.max()) if lo_.size else 1)
        npts = lo_ * lo_
        Qu, Wu = np.empty((int(npts.sum()), 2)), np.empty(int(npts.sum()))
        _kgeo.duffy_var(_c(lt), _c(lo_, np.intp), gx, gw, Qu, Wu)
        fixQ.append(Qu)
        fixW.append(Wu)
        fixi.append(np.repeat(li_, npts))
        fixa.append(np.repeat(la_, npts))
        n_leaves += lt.shape[0]
        uni = []
        leaf_t.append(lt[draw])
        leaf_a.append(li_[draw])
    for t_, v_, i_, a_ in uni:
        while t_.shape[0]:
            hq, order = rule(t_)
            size = _longest(t_)
            done = size <= hq * (1 + 1e-12)
            if done.any():
                td, vd, idn, adn = t_[done], v_[done], i_[done], a_[done]
                # roll the anchor corner to vertex 0
                shift = np.zeros(td.shape[0], dtype=np.intp)
                for x in range(3):
                    shift = np.where((adn >= 0) & (vd[:, x] == adn), x, shift)
                td = _roll_rows(td, shift)
                od = order[done]
                leaf_t.append(td)
                leaf_a.append(idn)
                for o in np.unique(od).tolist():
                    m = od == o
                    Qp, Wp = _duffy(td[m], o, compiled)
                    fixQ.append(Qp.reshape(-1, 2))
                    fixW.append(Wp.reshape(-1))
                    fixi.append(np.repeat(idn[m], o * o))
                    fixa.append(np.repeat(adn[m], o * o))
                n_leaves += int(done.sum())
            nd = ~done
            t4, v4 = _split4(t_[nd], v_[nd], compiled)
            t_, v_, i_, a_ = t4, v4, np.repeat(i_[nd], 4), np.repeat(a_[nd], 4)
    # fallback: per-point labels
    if fb_tri:
        ft, fo = np.concatenate(fb_tri), np.concatenate(fb_o)
        for o in np.unique(fo).tolist():
            m = fo == o
            Qp, Wp = _duffy(ft[m], o, compiled)
            Qp = Qp.reshape(-1, 2)
            li, la, lc = _label_codes(water, S, stars, Qp, compiled)
            leaf_t.append(ft[m])
            leaf_a.append(np.array([np.bincount(r).argmax() for r in li.reshape(-1, o * o)], dtype=np.intp))
            keep = lc >= 0
            fixQ.append(Qp[keep])
            fixW.append(Wp.reshape(-1)[keep])
            fixi.append(li[keep])
            fixa.append(la[keep])

    def cat(xs: list[np.ndarray], shape: tuple[int, ...], dtype: Any = float) -> np.ndarray:
        return np.concatenate(xs) if xs else np.zeros(shape, dtype=dtype)

    if b_tri:
        ft, fA, fB, fs, fo = _fan_split(water, ag, S.pred, np.concatenate(b_tri), np.concatenate(b_A),
                                        np.concatenate(b_B), np.concatenate(b_sh), np.concatenate(b_o), rtol,
                                        compiled)
        b_tri, b_A, b_B, b_sh, b_o = [ft], [fA], [fB], [fs], [fo]
        n_leaves += ft.shape[0]

    return GeodesicPartition(
        water, S.first, S.pred, cat(fixQ, (0, 2)), cat(fixW, (0,)), cat(fixi, (0,), np.intp),
        cat(fixa, (0,), np.intp), cat(b_tri, (0, 3, 2)), cat(b_A, (0, 2), np.intp), cat(b_B, (0, 2), np.intp),
        cat(b_sh, (0,), bool), cat(b_o, (0,), np.intp), n_leaves, n_fb, cat(leaf_t, (0, 3, 2)),
        cat(leaf_a, (0,), np.intp))


def _uniform_leaves(uni: list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]], rule: Any
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The one-label triangles of every level (``uni``: batches of (tri, vc, agent, anchor))
    split to their rule's size, all batches in one pass per round (fewer, larger calls than one
    loop per batch; the rule is per triangle): (leaves (L, 3, 2) with the anchor corner rolled to
    vertex 0, agent, anchor, order) in the reference loop's point order (batch, round, order),
    and the permutation of them into its drawing order (batch, round)."""
    t_ = np.concatenate([u[0] for u in uni])
    v_ = np.concatenate([u[1] for u in uni])
    i_ = np.concatenate([u[2] for u in uni])
    a_ = np.concatenate([u[3] for u in uni])
    b_ = np.repeat(np.arange(len(uni)), [u[0].shape[0] for u in uni])
    out: list[tuple[np.ndarray, ...]] = []
    rnd = 0
    while t_.shape[0]:
        hq, order = rule(t_)
        size = _longest(t_)
        done = size <= hq * (1 + 1e-12)
        if done.any():
            td, vd, idn, adn = t_[done], v_[done], i_[done], a_[done]
            shift = np.zeros(td.shape[0], dtype=np.intp)
            for x in range(3):
                shift = np.where((adn >= 0) & (vd[:, x] == adn), x, shift)
            out.append((_roll_rows(td, shift), idn, adn, np.asarray(order[done], dtype=np.intp), b_[done],
                        np.full(td.shape[0], rnd)))
        nd = ~done
        t_, v_ = _split4(t_[nd], v_[nd])
        i_, a_, b_ = np.repeat(i_[nd], 4), np.repeat(a_[nd], 4), np.repeat(b_[nd], 4)
        rnd += 1
    lt, li, la, lo, lb, lr = (np.concatenate([o_[k] for o_ in out]) for k in range(6))
    pts = np.lexsort((lo, lr, lb))            # stable: within a key the reference's order
    draw_ref = np.lexsort((lr, lb))           # the reference's leaf order, as positions in lt
    inv = np.empty(pts.size, dtype=np.intp)
    inv[pts] = np.arange(pts.size)
    return lt[pts], li[pts], la[pts], lo[pts], inv[draw_ref]


#: a boundary element's fan is halved (in s) until Gauss orders o and 2o agree on ∫ r*² ds to
#: FAN_SAFETY · rtol (the area on the apex side, relative to the element's area)
FAN_SAFETY = 0.05
MAX_FAN_SPLITS = 16


def _fan_split(water: Water, ag: _Agents, pred: np.ndarray, tri: np.ndarray, A: np.ndarray, B: np.ndarray,
               shadow: np.ndarray, order: np.ndarray, rtol: float, compiled: bool = True
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Split boundary elements (apex X = vertex 0) into fans (X, Y, M), (X, M, Z) until the
    boundary's polar description r*(s) is resolved by the element's Gauss order."""
    C = water.reflex_vertices
    done: list[tuple[np.ndarray, ...]] = []
    cv = _curves(ag, C, A, B, shadow, pred) if compiled and tri.shape[0] else None
    for _ in range(MAX_FAN_SPLITS):
        if tri.shape[0] == 0:
            break
        if cv is not None:               # the halves keep their element's curve
            err = np.empty(tri.shape[0])
            gx, gw = _gauss_table(2 * int(order.max()))
            _kgeo.fan_errors(_c(tri), _c(order, np.intp), cv.shadow, cv.xa, cv.xb, cv.oa, cv.ob, gx, gw, err)
        else:
            err = _fan_errors_reference(ag, C, pred, tri, A, B, shadow, order)
        ok = err <= FAN_SAFETY * rtol
        done.append((tri[ok], A[ok], B[ok], shadow[ok], order[ok]))
        bad = ~ok
        t = tri[bad]
        M = 0.5 * (t[:, 1] + t[:, 2])
        t1 = np.stack([t[:, 0], t[:, 1], M], 1)
        t2 = np.stack([t[:, 0], M, t[:, 2]], 1)
        tri = np.concatenate([t1, t2])
        A, B = np.tile(A[bad], (2, 1)), np.tile(B[bad], (2, 1))
        shadow, order = np.tile(shadow[bad], 2), np.tile(order[bad], 2)
        if cv is not None:
            cv = _Curves(*(np.ascontiguousarray(np.concatenate([x[bad], x[bad]])) for x in cv))
    done.append((tri, A, B, shadow, order))
    return tuple(np.concatenate([d[k] for d in done]) for k in range(5))  # type: ignore[return-value]


@lru_cache(maxsize=8)
def _gauss_table(omax: int) -> tuple[np.ndarray, np.ndarray]:
    """Gauss–Legendre nodes and weights on [0, 1] of every order m ≤ omax: gx[m, :m], gw[m, :m]."""
    gx, gw = np.zeros((omax + 1, max(omax, 1))), np.zeros((omax + 1, max(omax, 1)))
    for m in range(1, omax + 1):
        x, w = gauss_legendre_01(m)
        gx[m, :m], gw[m, :m] = x, w
    gx.setflags(write=False)
    gw.setflags(write=False)
    return gx, gw


def _fan_errors_reference(ag: _Agents, C: np.ndarray, pred: np.ndarray, tri: np.ndarray, A: np.ndarray,
                          B: np.ndarray, shadow: np.ndarray, order: np.ndarray) -> np.ndarray:
    """:func:`_fan_errors` in NumPy (the reference, tests)."""
    err = np.zeros(tri.shape[0])
    groups = []
    Xs, Ds, reps = [], [], []
    for o in np.unique(order).tolist():
        e = np.flatnonzero(order == o)
        X, Y, Z = tri[e, 0], tri[e, 1], tri[e, 2]
        for oo in (o, 2 * o):
            x, w = gauss_legendre_01(oo)
            P = Y[:, None, :] + x[None, :, None] * (Z - Y)[:, None, :]
            Ds.append((P - X[:, None, :]).reshape(-1, 2))
            Xs.append(np.repeat(X, oo, axis=0))
            reps.append(np.repeat(e, oo))
            groups.append((e, oo, w))
    rep = np.concatenate(reps)
    rs_all = _roots_reference(np.concatenate(Xs), np.concatenate(Ds), ag, C, A[rep], B[rep], shadow[rep],
                              pred)
    at = 0
    for g_ in range(0, len(groups), 2):
        vals = []
        for e, oo, w in groups[g_:g_ + 2]:
            rs = rs_all[at:at + e.size * oo].reshape(e.size, oo)
            at += e.size * oo
            vals.append((np.nan_to_num(rs) ** 2) @ w)
        err[groups[g_][0]] = np.abs(vals[0] - vals[1])
    return err


def _roll_rows(a: np.ndarray, shift: np.ndarray) -> np.ndarray:
    """Row t of (T, 3, ...) rolled so that element shift[t] comes first."""
    idx = (np.arange(3)[None, :] + shift[:, None]) % 3
    return np.take_along_axis(a, idx.reshape(idx.shape + (1,) * (a.ndim - 2)), axis=1)


def _ray_fractions(order: int) -> np.ndarray:
    """The s of the rays :func:`_rays_ok` checks: the edges, the Gauss rays, and half-way between."""
    x, _ = gauss_legendre_01(order)
    s0 = np.concatenate([[0.0], x, [1.0]])
    return np.sort(np.concatenate([s0, 0.5 * (s0[1:] + s0[:-1])]))


@lru_cache(maxsize=8)
def _ray_table(omax: int) -> tuple[np.ndarray, np.ndarray]:
    sv = np.zeros((omax + 1, 2 * omax + 3))
    sl = np.zeros(omax + 1, dtype=np.intp)
    for o in range(1, omax + 1):
        s = _ray_fractions(o)
        sv[o, :s.size], sl[o] = s, s.size
    sv.setflags(write=False)
    sl.setflags(write=False)
    return sv, sl


def _rays_ok(part: GeodesicPartition, ag: _Agents, S: Sources | None = None,
             stars: StarSet | None = None, compiled: bool = True) -> np.ndarray:
    """Per boundary element: every Gauss ray, the two edges and the rays half-way between
    cross the boundary once in (0, 1), as the element's labels require, and (given the
    sources) no third label is nearer than the two at those crossing points. The compiled
    kernel (:func:`maacc_mj._kernels._geodesic.rays_ok`, given the sources), or the NumPy
    reference."""
    if not compiled or S is None or stars is None:
        return _rays_ok_reference(part, ag, S, stars)
    water = part.water
    C = water.reflex_vertices
    Bn = part.btri.shape[0]
    if Bn == 0:
        return np.ones(0, dtype=bool)
    cv = _curves(ag, C, part.bA, part.bB, part.bshadow, part.pred)
    ga = _c(_anchor_pos(ag, C, part.bA[:, 0], part.bA[:, 1]))
    go = _c(np.broadcast_to(_offset(ag, C, part.bA[:, 0], part.bA[:, 1]), (Bn,)))
    sv, sl = _ray_table(int(part.border.max()))
    lab = labeller_args(water, S, stars)
    out = np.empty(Bn, dtype=np.uint8)
    _kgeo.rays_ok(_c(part.btri), _c(part.border, np.intp), cv.shadow, cv.xa, cv.xb, cv.oa, cv.ob, ga, go, sv, sl,
                  *lab[:18], 1e-9 * max(water.diameter, 1.0), *lab[18:], out)
    return out.astype(bool)


def _rays_ok_reference(part: GeodesicPartition, ag: _Agents, S: Sources | None = None,
                       stars: StarSet | None = None) -> np.ndarray:
    """:func:`_rays_ok` in NumPy (the reference, tests)."""
    water = part.water
    C = water.reflex_vertices
    B = part.btri.shape[0]
    out = np.ones(B, dtype=bool)
    if B == 0:
        return out
    # every element's rays (its order's s), all orders in one evaluation
    Xs, Ds, es = [], [], []
    for o in np.unique(part.border).tolist():
        e = np.flatnonzero(part.border == o)
        x, _ = gauss_legendre_01(o)
        s0 = np.concatenate([[0.0], x, [1.0]])
        s = np.sort(np.concatenate([s0, 0.5 * (s0[1:] + s0[:-1])]))
        tri = part.btri[e]
        X, Y, Z = tri[:, 0], tri[:, 1], tri[:, 2]
        P = Y[:, None, :] + s[None, :, None] * (Z - Y)[:, None, :]
        Ds.append((P - X[:, None, :]).reshape(-1, 2))
        Xs.append(np.repeat(X, s.size, axis=0))
        es.append(np.repeat(e, s.size))
    Xr, Dv, rep = np.concatenate(Xs), np.concatenate(Ds), np.concatenate(es)
    rs = _roots_reference(Xr, Dv, ag, C, part.bA[rep], part.bB[rep], part.bshadow[rep], part.pred)
    good = np.isfinite(rs) & (rs > 0) & (rs < 1)
    if S is not None and stars is not None:
        q = Xr + np.nan_to_num(rs)[:, None] * Dv
        _, _, dmin = nearest_labels(water, S, q, stars)
        A = part.bA[rep]
        dA = _g(q, ag, C, A[:, 0], A[:, 1])
        good &= dmin >= dA - 1e-9 * max(water.diameter, 1.0)
    out[rep[~good]] = False
    return out


# ====================================================================== integrals
#: rows of :func:`integrate`: area, φ, φ·du (2), ∂tφ, ∂tφ·du (2), w, w·du (2), ∂t w, ∂t w·du (2)
N_ROWS = 13


def integrate(part: GeodesicPartition, p: np.ndarray, density: RiskDensity, sensing: Sensing,
              fixed: np.ndarray | None = None, boundary: np.ndarray | None = None, compiled: bool = True
              ) -> tuple[np.ndarray, bool]:
    """Per-agent sums (N_ROWS, n) on the frozen partition at positions ``p`` (the fixed
    points ``fixed`` and boundary elements ``boundary`` only, if given); du = d_g u_i.
    ``compiled``: d_g u_i and the sums by the compiled kernels (the density stays NumPy), else
    the NumPy reference (the same sums, bit for bit: tests)."""
    water = part.water
    C = water.reflex_vertices
    G, _ = water.corner_graph
    n = p.shape[0]
    if p.shape != (part.first.shape[0], 2):  # the kernels index p by the partition's labels
        raise ValueError(f"positions must have shape ({part.first.shape[0]}, 2) (the partition's agents), "
                         f"got {p.shape}")
    ag = _agents(p, part.first, C, G)
    Qb, Wb, ib, ab, ok = _boundary_points(part, ag, boundary, compiled)
    if fixed is None:
        Qf, Wf, i_f, a_f = part.Q, part.W, part.qi, part.qa
    else:
        Qf, Wf, i_f, a_f = part.Q[fixed], part.W[fixed], part.qi[fixed], part.qa[fixed]
    Q = np.concatenate([Qf, Qb])
    W = np.concatenate([Wf, Wb])
    ii = np.concatenate([i_f, ib]).astype(np.intp)
    aa = np.concatenate([a_f, ab]).astype(np.intp)
    if compiled:
        du = np.empty((Q.shape[0], 2))
        d2 = np.empty(Q.shape[0])
        _kgeo.geodesic_du(_c(Q), ii, aa, _c(p), _c(C).reshape(-1, 2), _c(ag.off), _c(ag.hop_u), du, d2)
        phi, dphi = density.phi_and_dphi(Q)
        lf = (2.0 * sensing.lam) * sensing.f(d2)
        out = np.zeros((N_ROWS, n))
        _kgeo.accumulate(_c(W), _c(phi), _c(dphi), _c(lf), du, ii, out)
        return out, bool(ok)
    direct = aa < 0
    du = Q - p[ii]
    if C.shape[0]:
        dist = _g(Q, ag, C, ii, aa)
        uu = ag.hop_u[ii, np.maximum(aa, 0)]
        du = np.where(direct[:, None], du, dist[:, None] * uu)
    d2 = du[:, 0] ** 2 + du[:, 1] ** 2
    phi, dphi = density.phi_and_dphi(Q)
    lf = (2.0 * sensing.lam) * sensing.f(d2)
    rows = np.empty((N_ROWS, Q.shape[0]))
    rows[0] = W
    rows[1] = W * phi
    rows[4] = W * dphi
    rows[7] = lf * rows[1]
    rows[10] = lf * rows[4]
    for base in (1, 4, 7, 10):
        rows[base + 1] = rows[base] * du[:, 0]
        rows[base + 2] = rows[base] * du[:, 1]
    out = np.empty((N_ROWS, n))
    for r in range(N_ROWS):
        out[r] = np.bincount(ii, weights=rows[r], minlength=n)
    return out, bool(ok)


#: at most this many quadrature points per batch of :func:`_fd_sums`
FD_BATCH_POINTS = 1 << 18


def _fd_sums(part: GeodesicPartition, p: np.ndarray, density: RiskDensity, sensing: Sensing, h: float
             ) -> np.ndarray:
    """Central differences (step h) of the per-agent sums on the frozen partition: (n, 2, N_ROWS, n),
    [j, b, row, i] = ∂S_i/∂p_jb. Perturbing p_jb moves only agent j's fixed points and the
    boundary elements with a side of j; the 4n perturbed configurations are evaluated in a few
    batched :func:`integrate` calls, each configuration as its own set of n virtual agents (the
    same points in the same order per configuration as one call per configuration: the same
    sums, bit for bit)."""
    n = p.shape[0]
    fixed = [np.flatnonzero(part.qi == j) for j in range(n)]
    bnd = [np.flatnonzero((part.bA[:, 0] == j) | (part.bB[:, 0] == j)) for j in range(n)]
    bpts = part.border.astype(np.intp) ** 2 * 2
    cost = np.array([fixed[j].size + int(bpts[bnd[j]].sum()) for j in range(n)]) * 4
    dS = np.zeros((n, 2, N_ROWS, n))
    j0 = 0
    while j0 < n:
        j1 = j0 + 1
        while j1 < n and cost[j0:j1 + 1].sum() <= FD_BATCH_POINTS:
            j1 += 1
        js = list(range(j0, j1))
        ncfg = 4 * len(js)
        # configuration c = 4 (j − j0) + 2 b + (0: +h, 1: −h)
        P = np.tile(p, (ncfg, 1)).reshape(ncfg, n, 2)
        fQ, fW, fi, fa, bt, bA, bB, bs, bo = [], [], [], [], [], [], [], [], []
        for jj, j in enumerate(js):
            for b in range(2):
                for sgn in range(2):
                    c = 4 * jj + 2 * b + sgn
                    P[c, j, b] += h if sgn == 0 else -h
                    f, e = fixed[j], bnd[j]
                    fQ.append(part.Q[f])
                    fW.append(part.W[f])
                    fi.append(part.qi[f] + c * n)
                    fa.append(part.qa[f])
                    bt.append(part.btri[e])
                    bA.append(part.bA[e] + np.array([c * n, 0]))
                    bB.append(part.bB[e] + np.array([c * n, 0]))
                    bs.append(part.bshadow[e])
                    bo.append(part.border[e])
        virt = GeodesicPartition(part.water, np.tile(part.first, (ncfg, 1)), np.tile(part.pred, (ncfg, 1)),
                                 np.concatenate(fQ), np.concatenate(fW), np.concatenate(fi), np.concatenate(fa),
                                 np.concatenate(bt), np.concatenate(bA).astype(np.intp),
                                 np.concatenate(bB).astype(np.intp), np.concatenate(bs), np.concatenate(bo), 0, 0)
        Sv, _ = integrate(virt, P.reshape(-1, 2), density, sensing)
        Sv = Sv.reshape(N_ROWS, len(js), 2, 2, n)
        dS[j0:j1] = ((Sv[:, :, :, 0] - Sv[:, :, :, 1]) / (2.0 * h)).transpose(1, 2, 0, 3)
        j0 = j1
    return dS


class _Sums(NamedTuple):
    areas: np.ndarray
    masses: np.ndarray
    moments: np.ndarray
    dmdt: np.ndarray
    dMdt: np.ndarray
    gen_masses: np.ndarray
    gen_moments: np.ndarray
    gen_dmdt: np.ndarray
    gen_dMdt: np.ndarray


def _sums(S: np.ndarray) -> _Sums:
    return _Sums(S[0], S[1], S[2:4].T, S[4], S[5:7].T, S[7], S[8:10].T, S[10], S[11:13].T)


# ====================================================================== the state
def _ro(a: np.ndarray) -> np.ndarray:
    a = np.ascontiguousarray(a)
    a.flags.writeable = False
    return a


@dataclass(frozen=True, eq=False)
class GeodesicCoverageState:
    """Result of :func:`compute_geodesic_coverage` on non-convex water: a duck type of
    :class:`~maacc_mj.partition.CoverageState` (the same names and meanings, with d_g u_i in
    place of q − p_i; see the module docstring). The Jacobian blocks, ``cells`` (polygons
    sampled from the quadrature's elements) and :meth:`boundary_segments` are computed when
    first read."""

    t: float
    positions: np.ndarray
    masses: np.ndarray
    centroids: np.ndarray
    gen_masses: np.ndarray
    gen_centroids: np.ndarray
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
    partition: GeodesicPartition = field(repr=False)
    density: RiskDensity = field(repr=False)
    sensing: Sensing = field(repr=False)
    rtol: float = DEFAULT_RTOL
    geodesic: bool = True

    @property
    def n(self) -> int:
        return int(self.positions.shape[0])

    @property
    def water(self) -> Water:
        return self.partition.water

    # ------------------------------------------------------------ neighbours
    @cached_property
    def _pairs(self) -> np.ndarray:
        n = self.n
        part = self.partition
        pa = [np.stack([np.arange(n), np.arange(n)], 1)]
        if part.bA.shape[0]:
            d = part.bA[:, 0] != part.bB[:, 0]
            e = np.stack([part.bA[d, 0], part.bB[d, 0]], 1)
            pa += [e, e[:, ::-1]]
        allp = np.concatenate(pa)
        key = np.unique(allp[:, 0] * n + allp[:, 1])
        return _ro(np.stack([key // n, key % n], 1).astype(np.intp))

    @cached_property
    def neighbors(self) -> tuple[np.ndarray, ...]:
        """Agents whose geodesic cells share a boundary curve with agent i's."""
        pr = self._pairs
        off = pr[:, 0] != pr[:, 1]
        return tuple(_ro(pr[off & (pr[:, 0] == i), 1]) for i in range(self.n))

    @property
    def jac_pairs(self) -> np.ndarray:
        return self._pairs

    # ------------------------------------------------------------ Jacobians (frozen-partition FD)
    @cached_property
    def _jac(self) -> tuple[np.ndarray, np.ndarray]:
        part, p = self.partition, np.array(self.positions)
        h = FD_STEP * min(1.0 / math.sqrt(2.0 * self.lam), part.water.diameter)
        pairs = self._pairs
        dS = _fd_sums(part, p, self.density, self.sensing, h)     # [j, b, row, i] ∂S_i/∂p_jb
        out = []
        for mrow, Mrow, mass, cen in ((1, 2, self.masses, self.centroids), (7, 8, self.gen_masses, self.gen_centroids)):
            off = np.asarray(cen) - p                    # M/m
            ii, jj = pairs[:, 0], pairs[:, 1]
            dm = dS[jj, :, mrow, ii]                       # (P, 2) over b
            dM = np.stack([dS[jj, :, Mrow, ii], dS[jj, :, Mrow + 1, ii]], 1)   # (P, a, b)
            blk = (dM - off[ii][:, :, None] * dm[:, None, :]) / np.asarray(mass)[ii][:, None, None]
            blk[ii == jj] += np.eye(2)
            out.append(_ro(blk))
        return out[0], out[1]

    @property
    def jac_blocks(self) -> np.ndarray:
        """(E, 2, 2) ∂c̃_i/∂p_j at ``jac_pairs`` (frozen-partition central differences)."""
        return self._jac[1]

    @property
    def plain_jac_blocks(self) -> np.ndarray:
        return self._jac[0]

    def _blocks(self, kind: Kind) -> np.ndarray:
        return CoverageState._blocks(self, kind)  # type: ignore[arg-type]

    jacobian_sparse = CoverageState.jacobian_sparse
    _dense = CoverageState._dense
    jacobian = CoverageState.jacobian
    plain_jacobian = CoverageState.plain_jacobian
    jac_diag = CoverageState.jac_diag
    jac_block = CoverageState.jac_block
    grad_H = CoverageState.grad_H

    def centroid_set(self, kind: Kind = "generalized") -> CentroidSet:
        return CoverageState.centroid_set(self, kind)  # type: ignore[arg-type]

    # ------------------------------------------------------------ drawing
    def boundary_segments(self, samples: int = 8, cells_only: bool = True) -> np.ndarray:
        """(S, 2, 2) short segments along the geodesic cells' boundary curves (exact points
        on the curves, ``samples`` + 1 per boundary element); ``cells_only=False`` adds the
        shadow/cut curves inside cells."""
        part = self.partition
        water = part.water
        sel = part.bA[:, 0] != part.bB[:, 0] if cells_only else np.ones(part.bA.shape[0], bool)
        e = np.flatnonzero(sel)
        if e.size == 0:
            return np.zeros((0, 2, 2))
        ag = _agents(np.array(self.positions), part.first, water.reflex_vertices, water.corner_graph[0])
        s = np.linspace(0.0, 1.0, samples + 1)
        tri = part.btri[e]
        X, Y, Z = tri[:, 0], tri[:, 1], tri[:, 2]
        P = Y[:, None, :] + s[None, :, None] * (Z - Y)[:, None, :]
        Dv = (P - X[:, None, :])
        rep = np.repeat(np.arange(e.size), s.size)
        rs = _roots(np.repeat(X, s.size, axis=0), Dv.reshape(-1, 2), ag, water.reflex_vertices,
                    part.bA[e][rep], part.bB[e][rep], part.bshadow[e][rep], part.pred).reshape(e.size, s.size)
        pts = X[:, None, :] + rs[..., None] * Dv
        seg = np.stack([pts[:, :-1], pts[:, 1:]], 2).reshape(-1, 2, 2)
        return seg[np.isfinite(seg).all(axis=(1, 2))]     # a ray without a crossing: left out

    @cached_property
    def cell_polygons(self) -> tuple[Any, ...]:
        """Each agent's cell as a shapely (Multi)Polygon: the union of its quadrature
        elements, boundary curves sampled at 9 points per element."""
        import shapely

        part = self.partition
        water = part.water
        n = self.n
        geoms: list[list[Any]] = [[] for _ in range(n)]
        ag = _agents(np.array(self.positions), part.first, water.reflex_vertices, water.corner_graph[0])
        s = np.linspace(0.0, 1.0, 9)
        if part.btri.shape[0]:
            tri = part.btri
            X, Y, Z = tri[:, 0], tri[:, 1], tri[:, 2]
            P = Y[:, None, :] + s[None, :, None] * (Z - Y)[:, None, :]
            Dv = P - X[:, None, :]
            rep = np.repeat(np.arange(tri.shape[0]), s.size)
            rs = _roots(np.repeat(X, s.size, axis=0), Dv.reshape(-1, 2), ag, water.reflex_vertices,
                        part.bA[rep], part.bB[rep], part.bshadow[rep], part.pred).reshape(-1, s.size)
            cur = X[:, None, :] + np.nan_to_num(rs)[..., None] * Dv
            for t in range(tri.shape[0]):
                if not np.isfinite(rs[t]).all():              # drawn by its apex label
                    geoms[int(part.bA[t, 0])].append(shapely.Polygon(tri[t]))
                    continue
                a_poly = np.vstack([X[t:t + 1], cur[t]])
                b_poly = np.vstack([cur[t], P[t, ::-1]])
                geoms[int(part.bA[t, 0])].append(shapely.Polygon(a_poly))
                geoms[int(part.bB[t, 0])].append(shapely.Polygon(b_poly))
        # every other element: small triangles around the fixed points, by label
        cells = []
        others = self._leaf_triangles()
        for i in range(n):
            g = geoms[i] + others[i]
            u = shapely.union_all(np.array(g, dtype=object), grid_size=None) if g else shapely.Polygon()
            cells.append(u)
        return tuple(cells)

    def _leaf_triangles(self) -> list[list[Any]]:
        """Per agent, its one-label (and per-point-labelled, by majority) elements."""
        import shapely

        part = self.partition
        out: list[list[Any]] = [[] for _ in range(self.n)]
        polys = shapely.polygons(part.leaf_tri) if part.leaf_tri.shape[0] else []
        for g, i in zip(polys, part.leaf_agent.tolist()):
            out[i].append(g)
        return out

    @cached_property
    def cells(self) -> tuple[np.ndarray, ...]:
        """Each cell's outline (largest part's exterior ring, (k, 2)) for drawing."""
        res = []
        for g in self.cell_polygons:
            if g.is_empty:
                res.append(np.zeros((0, 2)))
                continue
            parts = list(g.geoms) if hasattr(g, "geoms") else [g]
            big = max(parts, key=lambda x: x.area)
            res.append(_ro(np.asarray(big.exterior.coords)[:-1]))
        return tuple(res)

    @property
    def edge_labels(self) -> tuple[np.ndarray, ...]:
        """−1 for every outline vertex (geodesic cells' edges are curves, not labelled)."""
        return tuple(np.full(c.shape[0], -1, dtype=np.intp) for c in self.cells)


def compute_geodesic_coverage(positions: Any, water: Water, density: RiskDensity,
                              sensing: Sensing = Sensing(),  # noqa: B008 - frozen value object
                              t: float = 0.0, *, rtol: float = DEFAULT_RTOL,
                              force_geodesic: bool = False) -> CoverageState | GeodesicCoverageState:
    """Geodesic coverage state (module docstring). Convex water without obstacles goes to
    :func:`~maacc_mj.partition.compute_coverage` unchanged (``force_geodesic`` runs the
    geodesic integrator there too, for tests). ValueError for bad shapes/rtol, agents not in
    the water, coincident agents."""
    rtol = check_rtol(rtol)
    p = np.array(positions, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 2:
        raise ValueError(f"positions must have shape (n, 2), got {p.shape}")
    if p.shape[0] == 0:  # the refinement would never stop: no label to settle on
        raise ValueError("need at least one agent (positions has shape (0, 2))")
    if water.is_convex and not force_geodesic:
        return compute_coverage(p, water.as_workspace(), density, sensing, t, rtol=rtol)
    inside = water.contains(p, water.tol * 1e3)
    if not inside.all():
        bad = int(np.flatnonzero(~inside)[0])
        raise ValueError(f"agent {bad} at {p[bad].tolist()} is not in the water")
    n = p.shape[0]
    if n > 1:
        dd = np.hypot(p[:, None, 0] - p[None, :, 0], p[:, None, 1] - p[None, :, 1])
        dd[np.arange(n), np.arange(n)] = np.inf
        if dd.min() <= water.tol:
            i, j = np.unravel_index(int(np.argmin(dd)), dd.shape)
            raise ValueError(f"agents {min(i, j)} and {max(i, j)} coincide")
    part = build_partition(p, water, density, sensing, rtol)
    S, _ = integrate(part, p, density, sensing)
    s = _sums(S)
    off, goff = s.moments / s.masses[:, None], s.gen_moments / s.gen_masses[:, None]
    dcdt = (s.dMdt - off * s.dmdt[:, None]) / s.masses[:, None]
    gdcdt = (s.gen_dMdt - goff * s.gen_dmdt[:, None]) / s.gen_masses[:, None]
    total = float(s.masses.sum())
    H = float(s.gen_masses.sum()) / (2.0 * sensing.lam)
    return GeodesicCoverageState(
        t=float(t), positions=_ro(p), masses=_ro(s.masses), centroids=_ro(p + off), gen_masses=_ro(s.gen_masses),
        gen_centroids=_ro(p + goff), dcdt=_ro(gdcdt), dmdt=_ro(s.gen_dmdt), plain_dcdt=_ro(dcdt),
        plain_dmdt=_ro(s.dmdt), H=H, H_norm=H / (sensing.mu * total), total_mass=total, areas=_ro(s.areas),
        mu=sensing.mu, lam=sensing.lam, partition=part, density=density, sensing=sensing, rtol=rtol)


# ====================================================================== independent reference
def brute_force_distance(water: Water, sources: Any, points: Any) -> tuple[np.ndarray, np.ndarray]:
    """Independent reference for tests: (d_g (n, m), d_g·u (n, m, 2)) by Dijkstra over the
    visibility graph of *all* water vertices plus the sources, every visibility by the
    segment test :meth:`Water.visible` (no reflex-corner shortcut, no visibility stars)."""
    from scipy.sparse import csr_matrix
    from scipy.sparse.csgraph import dijkstra

    p = np.asarray(sources, dtype=np.float64).reshape(-1, 2)
    Q = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    n, m = p.shape[0], Q.shape[0]
    V = water.vertices
    nv = V.shape[0]
    nodes = np.vstack([V, p])
    N = nodes.shape[0]
    ia, ib = np.triu_indices(N, 1)
    vis = np.asarray(water.visible(nodes[ia], nodes[ib]))
    ia, ib = ia[vis], ib[vis]
    wgt = np.hypot(*(nodes[ia] - nodes[ib]).T)
    M = csr_matrix((np.concatenate([wgt, wgt]), (np.concatenate([ia, ib]), np.concatenate([ib, ia]))), shape=(N, N))
    Dall, Pred = dijkstra(M, directed=False, indices=np.arange(nv, N), return_predecessors=True)
    Dv = Dall[:, :nv]
    visQV = np.stack([np.asarray(water.visible(Q, np.broadcast_to(V[v], Q.shape))) for v in range(nv)], 1)
    dist = np.full((n, m), np.inf)
    du = np.zeros((n, m, 2))
    for i in range(n):
        visQP = np.asarray(water.visible(Q, np.broadcast_to(p[i], Q.shape)))
        via = np.where(visQV, np.hypot(Q[:, None, 0] - V[None, :, 0], Q[:, None, 1] - V[None, :, 1])
                       + Dv[i][None, :], np.inf)
        a = np.argmin(via, axis=1)
        dv = via[np.arange(m), a]
        dd = np.where(visQP, np.hypot(*(Q - p[i]).T), np.inf)
        better = dv < dd
        dist[i] = np.where(better, dv, dd)
        first = np.empty(m, dtype=np.intp)
        src = nv + i
        memo: dict[int, int] = {}
        for k, v in enumerate(a.tolist()):
            if v not in memo:
                x = v
                while Pred[i, x] != src and Pred[i, x] >= 0:
                    x = int(Pred[i, x])
                memo[v] = x
            first[k] = memo[v]
        hv = V[first] - p[i]
        hv /= np.maximum(np.hypot(hv[:, 0], hv[:, 1]), 1e-300)[:, None]
        du[i] = np.where(better[:, None], hv * dist[i][:, None], Q - p[i])
    return dist, du


def grid_reference(positions: Any, water: Water, density: RiskDensity, sensing: Sensing,
                   spacing: float) -> dict[str, Any]:
    """Midpoint-rule reference on a square grid of ``spacing`` with d_g from
    :func:`brute_force_distance`: masses, gen_masses, G (n, 2) = ∫ w d_g u / ∫ w, H.
    O(spacing) accurate (the cell boundaries cut grid squares; the error is not smooth in
    the spacing, so no extrapolation)."""
    p = np.asarray(positions, dtype=np.float64)
    n = p.shape[0]
    x0, y0, x1, y1 = water.bounds
    xs = np.arange(x0 + spacing / 2, x1, spacing)
    ys = np.arange(y0 + spacing / 2, y1, spacing)
    X, Y = np.meshgrid(xs, ys)
    Q = np.stack([X.ravel(), Y.ravel()], 1)
    Q = Q[water.contains(Q)]
    dist, duall = brute_force_distance(water, p, Q)
    m = Q.shape[0]
    own = np.argmin(dist, axis=0)
    dg = dist[own, np.arange(m)]
    du = duall[own, np.arange(m)]
    phi = density.phi(Q)
    A = spacing * spacing
    w = 2.0 * sensing.lam * sensing.f(dg * dg) * phi * A
    gm = np.bincount(own, weights=w, minlength=n)
    G = np.stack([np.bincount(own, weights=w * du[:, 0], minlength=n),
                  np.bincount(own, weights=w * du[:, 1], minlength=n)], 1) / gm[:, None]
    masses = np.bincount(own, weights=phi * A, minlength=n)
    return {"masses": masses, "gen_masses": gm, "G": G, "H": float(gm.sum() / (2 * sensing.lam))}
