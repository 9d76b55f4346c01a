"""The tie rule for coincident or near-coincident generators.

A Voronoi partition is not defined for two generators at one point, and two generators a
hair apart give cells of no area and Jacobians ∝ 1/distance. Such generators do occur in
valid runs: in distributed execution with ``predict = "velocity"`` two extrapolated beliefs
beyond Ω are projected onto the same vertex; hulls that do not collide can sit on each other.

Rule (:func:`separate_generators`, applied by :meth:`maacc_mj.loop.ClosedLoop.partition` to
every partition of a run — believed and true): generators closer than
ε = :data:`SEPARATION_REL` × the workspace's size (``Workspace.diameter_scale``; 2.95 µm on the
thesis harbour) are separated deterministically before partitioning. The lowest index of a
cluster stays; the one of rank r among those within ε of it (r = number of lower indices
within ε) is moved 2 r ε towards the centroid of Ω (convex, so it stays inside). This is
repeated (at most :data:`MAX_PASSES` times) until no two are closer than ε. When no two
generators are closer than ε the positions are returned untouched (the same array): a normal
run — every pinned thesis result — is bit for bit what it was.

The partition's ``positions`` are then the separated ones; what is recorded as the agents'
positions is what they are (or believe).
"""
from __future__ import annotations

from typing import Any

import numpy as np

__all__ = ["SEPARATION_REL", "MAX_PASSES", "close_pairs", "separate_generators"]

#: generators closer than this × the workspace's size are separated
SEPARATION_REL = 1e-6
#: passes of the rule (a cluster of k generators needs one; chains rarely two)
MAX_PASSES = 8
#: all pairs with NumPy up to this many generators, a k-d tree above
_ALL_PAIRS_MAX = 256
#: :func:`_apart` gives up (the k-d tree decides) when more than this many points share one
#: column of width 2 ε (e.g. a grid's column of identical x)
_APART_ROUNDS = 16
#: up to this many generators the no-tie check is a Python loop (cheaper than NumPy's set-up)
_SMALL = 12


def close_pairs(p: np.ndarray, eps: float) -> np.ndarray:
    """(m, 2) index pairs i < j with ‖p_i − p_j‖ < eps, sorted."""
    n = len(p)
    if n < 2:
        return np.zeros((0, 2), dtype=np.intp)
    if n <= _ALL_PAIRS_MAX:
        d2 = ((p[:, None, :] - p[None, :, :]) ** 2).sum(axis=-1)
        i, j = np.nonzero(np.triu(d2 < eps * eps, k=1))
        return np.stack([i, j], axis=1).astype(np.intp)
    if _apart(p, eps):  # the common case: no k-d tree (≈ 0.1 ms instead of ≈ 0.5 ms at n = 1000)
        return np.zeros((0, 2), dtype=np.intp)
    from scipy.spatial import cKDTree

    pairs = cKDTree(p).query_pairs(eps, output_type="ndarray")
    if len(pairs) == 0:
        return np.zeros((0, 2), dtype=np.intp)
    pairs = np.sort(pairs, axis=1)
    return pairs[np.lexsort((pairs[:, 1], pairs[:, 0]))].astype(np.intp)


def _apart(p: np.ndarray, eps: float) -> bool:
    """True when no two points of ``p`` can be within ``eps``: every pair is more than 2 eps
    apart in x or in y (a margin no rounding of a distance can cross). Pairs closer than
    2 eps in x are found by sorting x; each is then tested in y."""
    order = np.argsort(p[:, 0], kind="stable")
    xs, ys = p[order, 0], p[order, 1]
    if not (np.isfinite(xs).all() and np.isfinite(ys).all()):
        return False
    span = 2.0 * eps
    for j in range(1, min(len(xs), _APART_ROUNDS + 1)):
        near = np.flatnonzero(xs[j:] - xs[:-j] <= span)  # sorted: pairs (i, i + j) close in x
        if near.size == 0:
            return True  # pairs further apart in the sorted order are further apart in x
        if (np.abs(ys[near + j] - ys[near]) <= span).any():
            return False
    return len(xs) <= _APART_ROUNDS  # many points in one column of width 2 eps: not decided here


def separate_generators(positions: np.ndarray, workspace: Any, rel: float = SEPARATION_REL) -> np.ndarray:
    """``positions`` with the tie rule of the module docstring applied (the same object when
    no two are closer than ``rel`` × the workspace's size; non-finite input is returned as is,
    for the partition to report)."""
    p = np.asarray(positions)
    if p.ndim != 2 or p.shape[1:] != (2,) or len(p) < 2:
        return positions
    eps = rel * float(workspace.diameter_scale)
    if len(p) <= _SMALL:  # the common case, a few µs: no two within ε, nothing to do (NaN fails it)
        pl = p.tolist()
        e2 = eps * eps
        if all((a[0] - b[0]) ** 2 + (a[1] - b[1]) ** 2 >= e2 for i, a in enumerate(pl) for b in pl[i + 1:]):
            return positions
    if not np.isfinite(p).all():
        return positions
    pairs = close_pairs(np.asarray(p, float), eps)
    if len(pairs) == 0:
        return positions
    q = np.array(p, dtype=float)
    centre = np.asarray(workspace.centroid, float)
    for _ in range(MAX_PASSES):
        rank = np.bincount(pairs[:, 1], minlength=len(q))  # lower indices within ε
        for j in np.flatnonzero(rank):
            d = centre - q[j]
            norm = float(np.hypot(*d))
            u = d / norm if norm > 4.0 * eps * rank[j] else np.array([1.0, 0.0])
            q[j] = q[j] + 2.0 * eps * rank[j] * u
        pairs = close_pairs(q, eps)
        if len(pairs) == 0:
            break
    return q
