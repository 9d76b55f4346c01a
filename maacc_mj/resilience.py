"""Metrics that answer "how much coverage is lost, and for how long".

* :func:`coverage_loss` — ∫ (H_norm,ref − H_norm) dt (trapezoidal on the control instants),
  the normalized coverage (thesis 2.13 over μ∫φ) the team did not achieve compared to a
  reference: the same scenario and seed with every effect (or only the faults) off, or the
  optimum of the surviving agents.
* :func:`cvt_optimum` — the generalized CVT of a set of agents nearest a configuration:
  Lloyd's iteration p ← c̃(p) (thesis 2.9 in discrete form; c̃ is the generalized centroid,
  at which ∂H/∂p_i = m̃_i (c̃_i − p_i) = 0, SPEC §2), and its H_norm.
* :func:`recovery_time` — after a fault, the time until H_norm is back within ``tol`` (1 %)
  of the new optimum and stays there until the segment ends.
* :func:`stays_below` — the first time from which a signal stays below a threshold.
"""
from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

__all__ = ["coverage_loss", "cvt_optimum", "recovery_time", "stays_below", "RECOVERY_TOL"]

#: "recovered": H_norm within 1 % of the new optimum
RECOVERY_TOL = 0.01


def coverage_loss(t: np.ndarray, reference: np.ndarray, actual: np.ndarray) -> float:
    """∫ (reference − actual) dt by the trapezoidal rule over the rows (s)."""
    t, d = np.asarray(t, float), np.asarray(reference, float) - np.asarray(actual, float)
    if len(t) < 2:
        return 0.0
    return float(np.sum(0.5 * (d[1:] + d[:-1]) * np.diff(t)))


def cvt_optimum(positions: np.ndarray, coverage: Callable[[np.ndarray], Any], *,
                tol: float = 1e-9, max_iter: int = 2000, project: Callable | None = None,
                fixed: np.ndarray | None = None):
    """Lloyd's iteration from ``positions`` to a generalized CVT: (positions, CoverageState,
    iterations). ``coverage(p)`` returns the CoverageState of p (a fixed density);
    stops when max ‖c̃_i − p_i‖ < ``tol`` over the free agents. ``fixed`` (bool per agent):
    agents held where they are (a stuck vehicle): the optimum of the others given them."""
    p = np.array(positions, float)
    free = np.ones(len(p), dtype=bool) if fixed is None else ~np.asarray(fixed, dtype=bool)
    cs = coverage(p)
    it = 0
    while it < max_iter:
        e = np.asarray(cs.gen_centroids) - p
        if not free.any() or np.max(np.linalg.norm(e[free], axis=1)) < tol:
            break
        p = np.where(free[:, None], np.asarray(cs.gen_centroids, float), p)
        if project is not None:
            p = project(p)
        cs = coverage(p)
        it += 1
    return p, cs, it


def stays_below(t: np.ndarray, x: np.ndarray, threshold: float) -> float | None:
    """First t after which ``x`` < threshold to the end (None if it is not below at the end)."""
    above = np.flatnonzero(~(np.asarray(x) < threshold))
    if above.size == 0:
        return float(t[0])
    k = above[-1] + 1
    return float(t[k]) if k < len(t) else None


def recovery_time(t: np.ndarray, h: np.ndarray, optimum: np.ndarray, tol: float = RECOVERY_TOL) -> float | None:
    """Time from ``t[0]`` (the fault) until |H_norm − H*| ≤ tol·H* holds to the end of the
    rows given (None if it does not hold at the end)."""
    off = np.abs(np.asarray(h, float) - np.asarray(optimum, float)) / np.abs(np.asarray(optimum, float))
    s = stays_below(t, off, tol + 1e-15)
    return None if s is None else float(s - t[0])
