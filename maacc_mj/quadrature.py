"""Gauss quadrature on triangles and segments, vectorized over many elements (SPEC §2).

* Segments: Gauss–Legendre, each segment split into ``ceil(length / h_max)`` equal pieces.
* Triangles: collapsed (Duffy) Gauss–Legendre, the tensor rule on the square mapped to the
  triangle by (u, v) ↦ (u, v (1 − u)) with Jacobian (1 − u). An ``order``-point rule is exact
  for polynomials of total degree 2·order − 2. A triangle whose longest edge exceeds
  ``h_max`` is split uniformly into m² congruent sub-triangles, m = ceil(longest / h_max).

Every function returns plain arrays (points, weights, owner): ``owner[k]`` is the index of the
input element that quadrature point ``k`` belongs to, so integrals over many elements are one
``np.bincount(owner, weights * f(points))``. The weights include the element's area/length.
"""
from __future__ import annotations

from functools import cache
from typing import NamedTuple

import numpy as np

__all__ = [
    "DEFAULT_RTOL",
    "TIGHT_RTOL",
    "RTOL_RANGE",
    "check_rtol",
    "triangle_point_count",
    "segment_point_count",
    "gauss_legendre_01",
    "triangle_rule",
    "subdivision_template",
    "triangle_quadrature",
    "triangle_quadrature_grouped",
    "segment_quadrature",
    "segment_quadrature_rows",
    "RuleGroup",
    "GroupedTriangleQuadrature",
]

_MAX_SPLIT = 256

#: The accuracy setting ``rtol`` of :func:`maacc_mj.partition.compute_coverage`: the relative error allowed in
#: masses, centroids, Jacobian blocks and ∂t c (each against its natural scale, see
#: docs/benchmarks.md "Partition accuracy" for the definitions and the measured errors).
#: DEFAULT_RTOL serves the controllers (runs: ``[sim] partition_rtol``); TIGHT_RTOL is what
#: the finite-difference tests use (a centroid error ε shows up as ε / h in a difference
#: quotient of step h).
DEFAULT_RTOL = 1e-6
TIGHT_RTOL = 1e-10
#: rtol outside this range is refused (the measured rule tables of :mod:`maacc_mj.partition`
#: end at 1e-13; 1e-2 is already coarse)
RTOL_RANGE = (1e-12, 1e-2)


def check_rtol(rtol: float) -> float:
    """``rtol`` as a float; ValueError unless RTOL_RANGE[0] ≤ rtol ≤ RTOL_RANGE[1]."""
    try:
        r = float(rtol)
    except (TypeError, ValueError):
        raise ValueError(f"rtol must be a number, got {rtol!r}") from None
    if not (RTOL_RANGE[0] <= r <= RTOL_RANGE[1]):
        raise ValueError(f"rtol must be in [{RTOL_RANGE[0]:g}, {RTOL_RANGE[1]:g}], got {rtol!r}")
    return r


@cache
def gauss_legendre_01(order: int) -> tuple[np.ndarray, np.ndarray]:
    """Gauss–Legendre nodes and weights on [0, 1] (weights sum to 1)."""
    if order < 1:
        raise ValueError(f"order must be >= 1, got {order}")
    x, w = np.polynomial.legendre.leggauss(order)
    x = 0.5 * (x + 1.0)
    w = 0.5 * w
    x.setflags(write=False)
    w.setflags(write=False)
    return x, w


@cache
def triangle_rule(order: int) -> tuple[np.ndarray, np.ndarray]:
    """Collapsed Gauss–Legendre rule on the reference triangle (0,0), (1,0), (0,1).

    Returns ``(st (order², 2), w (order²,))`` with weights normalized to sum to 1 (i.e. as a
    fraction of the triangle's area). Exact for total degree ≤ 2·order − 2.
    """
    x, w = gauss_legendre_01(order)
    u = np.repeat(x, order)
    v = np.tile(x, order)
    wu = np.repeat(w, order)
    wv = np.tile(w, order)
    st = np.stack([u, v * (1.0 - u)], axis=1)
    ww = wu * wv * (1.0 - u) * 2.0  # reference area 1/2 -> fraction of area
    st.setflags(write=False)
    ww.setflags(write=False)
    return st, ww


@cache
def subdivision_template(m: int) -> np.ndarray:
    """Uniform split of the reference triangle into m² congruent triangles: (m², 3, 2) in (s, t)."""
    if m < 1:
        raise ValueError(f"m must be >= 1, got {m}")
    tris = []
    h = 1.0 / m
    for i in range(m):
        for j in range(m - i):
            a = (i * h, j * h)
            tris.append((a, ((i + 1) * h, j * h), (i * h, (j + 1) * h)))
            if j < m - i - 1:
                tris.append((((i + 1) * h, j * h), ((i + 1) * h, (j + 1) * h), (i * h, (j + 1) * h)))
    out = np.asarray(tris, dtype=np.float64)
    out.setflags(write=False)
    return out


@cache
def _sub_rule(m: int, order: int) -> tuple[np.ndarray, np.ndarray]:
    """Composite rule: ``order``-point collapsed rule on each of the m² sub-triangles."""
    st, w = triangle_rule(order)
    sub = subdivision_template(m)  # (m², 3, 2)
    a = sub[:, 0, :]
    e1 = sub[:, 1, :] - a
    e2 = sub[:, 2, :] - a
    pts = a[:, None, :] + st[None, :, 0, None] * e1[:, None, :] + st[None, :, 1, None] * e2[:, None, :]
    ww = np.broadcast_to(w / (m * m), (sub.shape[0], w.size))
    pts = np.ascontiguousarray(pts.reshape(-1, 2))
    ww = np.ascontiguousarray(ww.reshape(-1))
    pts.setflags(write=False)
    ww.setflags(write=False)
    return pts, ww


@cache
def _sub_rule_rows(m: int, order: int) -> tuple[np.ndarray, np.ndarray]:
    """:func:`_sub_rule` with the points as (2, K) rows (for ``Emat^T @ st^T``)."""
    pts, ww = _sub_rule(m, order)
    st = np.ascontiguousarray(pts.T)
    st.setflags(write=False)
    return st, ww


@cache
def _segment_rule(m: int, order: int) -> tuple[np.ndarray, np.ndarray]:
    """Composite Gauss–Legendre rule on [0, 1] split into m pieces: (s (m·order,), w (m·order,))."""
    x, w = gauss_legendre_01(order)
    s = ((np.arange(m)[:, None] + x[None, :]) / m).reshape(-1)
    ws = np.tile(w, m) / m
    s.setflags(write=False)
    ws.setflags(write=False)
    return s, ws


def _levels(length: np.ndarray, h_max, order) -> np.ndarray:
    m = np.ceil(length / h_max)
    np.maximum(m, 1, out=m)
    np.minimum(m, _MAX_SPLIT, out=m)
    m = m.astype(np.intp)
    m *= 1024
    if isinstance(order, (int, np.integer)):
        if order < 1:
            raise ValueError(f"order must be >= 1, got {order}")
        m += int(order)
        return m
    o = np.asarray(order, dtype=np.intp)
    if o.shape != m.shape:
        o = np.broadcast_to(o, m.shape)
    if (o < 1).any():
        raise ValueError(f"order must be >= 1, got {order}")
    m += o
    return m


def _longest_edge(e1: np.ndarray, e2: np.ndarray) -> np.ndarray:
    """Longest edge of triangles with edge vectors e1 = v1 − v0, e2 = v2 − v0 (T, 2)."""
    e3 = e2 - e1
    return np.sqrt(np.maximum(np.maximum(np.einsum("ij,ij->i", e1, e1), np.einsum("ij,ij->i", e2, e2)),
                              np.einsum("ij,ij->i", e3, e3)))


def triangle_point_count(triangles: np.ndarray, h_max, order=5) -> np.ndarray:
    """Points per triangle that :func:`triangle_quadrature_grouped` places (the same split
    and order, nothing allocated per point): (T,) m² · order²."""
    tri = np.asarray(triangles, dtype=np.float64).reshape(-1, 3, 2)
    key = _levels(_longest_edge(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]),
                  np.asarray(h_max, dtype=np.float64), order)
    m, o = key // 1024, key % 1024
    return m * m * o * o


def segment_point_count(a: np.ndarray, b: np.ndarray, h_max, order=6) -> np.ndarray:
    """Points per segment that :func:`segment_quadrature_rows` places: (S,) m · order."""
    d = np.asarray(b, dtype=np.float64) - np.asarray(a, dtype=np.float64)
    key = _levels(np.hypot(d[:, 0], d[:, 1]), np.asarray(h_max, dtype=np.float64), order)
    return (key // 1024) * (key % 1024)


def _group_by_rule(key: np.ndarray) -> tuple[np.ndarray, list[int], list[int]]:
    """Elements grouped by their rule key (stable: input order within a group).

    Returns the permutation, each group's key, and the group boundaries in the permuted order.
    """
    N = key.shape[0]
    if N == 1 or (key == key[0]).all():
        return np.arange(N), [int(key[0])], [0, N]
    order = np.argsort(key, kind="stable")
    ks = key[order]
    cut = np.flatnonzero(ks[1:] != ks[:-1]) + 1
    return order, ks[np.concatenate(([0], cut))].tolist(), [0] + cut.tolist() + [N]


class RuleGroup(NamedTuple):
    """Triangles sharing one composite rule in :func:`triangle_quadrature_grouped`'s output:
    points ``[start, stop)`` belong to triangles ``perm[first:last]``, ``points_per_triangle``
    contiguous points each."""

    start: int
    stop: int
    first: int
    last: int
    points_per_triangle: int


class GroupedTriangleQuadrature(NamedTuple):
    """Quadrature points of many triangles, grouped by rule (see :func:`triangle_quadrature_grouped`)."""

    xy: np.ndarray       # (2, P) point coordinates as rows (x, y)
    weights: np.ndarray  # (P,) including the triangle's area
    owner: np.ndarray    # (P,) input triangle of each point
    groups: list[RuleGroup]
    perm: np.ndarray     # (T,) input triangle at each grouped position


def triangle_quadrature_grouped(triangles: np.ndarray, h_max, order=5) -> GroupedTriangleQuadrature:
    """:func:`triangle_quadrature` in the layout batched integrators want: points as (2, P)
    rows, triangles grouped by rule (stable within a group) and each :class:`RuleGroup`'s
    triangles holding the same number of contiguous points, so that per-triangle sums are one
    reshape and one batched matmul per group. Parameters as for :func:`triangle_quadrature`.
    """
    tri = np.asarray(triangles, dtype=np.float64)
    if tri.ndim != 3 or tri.shape[1:] != (3, 2):
        raise ValueError(f"triangles must have shape (T, 3, 2), got {tri.shape}")
    if tri.shape[0] == 0:
        return GroupedTriangleQuadrature(np.zeros((2, 0)), np.zeros(0), np.zeros(0, dtype=np.intp), [],
                                         np.zeros(0, dtype=np.intp))
    h_max = np.asarray(h_max, dtype=np.float64)
    if not (h_max > 0).all():
        raise ValueError(f"h_max must be > 0, got {h_max}")
    T = tri.shape[0]
    a = tri[:, 0, :]
    e1 = tri[:, 1, :] - a
    e2 = tri[:, 2, :] - a
    area = 0.5 * np.abs(e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0])
    key = _levels(_longest_edge(e1, e2), h_max, order)
    # (T, 2, 2) with EmatT[t] = [[e1x, e2x], [e1y, e2y]]; pts (2, K) = a + EmatT @ st^T
    EmatT = np.empty((T, 2, 2))
    EmatT[:, :, 0] = e1
    EmatT[:, :, 1] = e2
    tord, levels, bounds = _group_by_rule(key)
    if len(levels) > 1:
        EmatT, a, area = EmatT[tord], a[tord], area[tord]
    rules = [_sub_rule_rows(lv // 1024, lv % 1024) for lv in levels]
    total = sum((bounds[g + 1] - bounds[g]) * r[1].size for g, r in enumerate(rules))
    XY = np.empty((2, total))
    ww = np.empty(total)
    own = np.empty(total, dtype=np.intp)
    pos = 0
    groups = []
    for g, (stT, w) in enumerate(rules):
        K = w.size
        t0, t1 = bounds[g], bounds[g + 1]
        nt = t1 - t0
        end = pos + nt * K
        pts = EmatT[t0:t1] @ stT               # (nt, 2, K)
        pts += a[t0:t1, :, None]
        XY[:, pos:end].reshape(2, nt, K)[...] = pts.transpose(1, 0, 2)
        np.multiply(area[t0:t1, None], w[None, :], out=ww[pos:end].reshape(nt, K))
        own[pos:end].reshape(nt, K)[...] = tord[t0:t1, None]
        groups.append(RuleGroup(pos, end, t0, t1, K))
        pos = end
    return GroupedTriangleQuadrature(XY, ww, own, groups, tord)


def triangle_quadrature(
    triangles: np.ndarray, h_max, order=5, sort: bool = True
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Quadrature points for many triangles at once.

    Parameters
    ----------
    triangles: (T, 3, 2) vertex coordinates (any orientation).
    h_max: longest sub-triangle edge allowed (scalar, or (T,) per triangle), e.g. a multiple
        of the density's β where the Gaussian matters.
    order: Gauss–Legendre order of the collapsed rule (exact degree 2·order − 2); scalar or
        (T,) per triangle.

    sort: if True, ``owner`` is non-decreasing (triangles in input order); if False, each
        triangle's points are still contiguous but triangles come grouped by rule (cheaper).

    Returns ``(points (P, 2), weights (P,), owner (P,))`` with ``weights`` including the
    triangle's area, so ``Σ weights[owner == k] == area(triangle k)``.
    """
    XY, ww, own, groups, _ = triangle_quadrature_grouped(triangles, h_max, order)
    if sort and len(groups) > 1:
        perm = np.argsort(own, kind="stable")  # keep points grouped by triangle, in order
        XY, ww, own = XY[:, perm], ww[perm], own[perm]
    return np.ascontiguousarray(XY.T), ww, own


def segment_quadrature_rows(
    a: np.ndarray, b: np.ndarray, h_max, order=6, sort: bool = True
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`segment_quadrature` with the points as (2, P) rows (x, y).

    sort: if True, ``owner`` is non-decreasing; if False, each segment's points are still
    contiguous but segments come grouped by rule (cheaper).
    """
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    if a.shape != b.shape or a.ndim != 2 or a.shape[1] != 2:
        raise ValueError(f"a and b must both have shape (S, 2), got {a.shape} and {b.shape}")
    if a.shape[0] == 0:
        return np.zeros((2, 0)), np.zeros(0), np.zeros(0, dtype=np.intp)
    h_max = np.asarray(h_max, dtype=np.float64)
    if not (h_max > 0).all():
        raise ValueError(f"h_max must be > 0, got {h_max}")
    d = b - a
    length = np.hypot(d[:, 0], d[:, 1])
    key = _levels(length, h_max, order)
    sord, levels, bounds = _group_by_rule(key)
    if len(levels) > 1:
        a, d, length = a[sord], d[sord], length[sord]
    rules = [_segment_rule(lv // 1024, lv % 1024) for lv in levels]
    total = sum((bounds[g + 1] - bounds[g]) * r[0].size for g, r in enumerate(rules))
    XY = np.empty((2, total))
    ww = np.empty(total)
    own = np.empty(total, dtype=np.intp)
    pos = 0
    for g, (s, ws) in enumerate(rules):
        K = s.size
        t0, t1 = bounds[g], bounds[g + 1]
        nt = t1 - t0
        end = pos + nt * K
        pts = XY[:, pos:end].reshape(2, nt, K)
        np.multiply(d[t0:t1].T[:, :, None], s, out=pts)
        pts += a[t0:t1].T[:, :, None]
        np.multiply(length[t0:t1, None], ws[None, :], out=ww[pos:end].reshape(nt, K))
        own[pos:end].reshape(nt, K)[...] = sord[t0:t1, None]
        pos = end
    if sort and len(levels) > 1:
        perm = np.argsort(own, kind="stable")
        XY, ww, own = XY[:, perm], ww[perm], own[perm]
    return XY, ww, own


def segment_quadrature(
    a: np.ndarray, b: np.ndarray, h_max, order=6
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Gauss–Legendre points on many segments [a_k, b_k] at once.

    Each segment is split into ``ceil(length / h_max)`` equal pieces with an ``order``-point
    rule on each (exact for degree 2·order − 1 per piece); ``h_max`` and ``order`` may be
    scalars or per-segment (S,) arrays. Returns
    ``(points (P, 2), weights (P,), owner (P,))``; weights include the length (ds) and
    ``owner`` is non-decreasing.
    """
    XY, ww, own = segment_quadrature_rows(a, b, h_max, order)
    return np.ascontiguousarray(XY.T), ww, own
