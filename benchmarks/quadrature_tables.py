"""Measure the collapsed Gauss (triangles) and Gauss–Legendre (segments) rules' error on
Gaussians and print the tables :mod:`maacc_mj.partition` holds (TRIANGLE_REACH, SEGMENT_REACH).

Error of one element, in the Gaussian's units (width s = 1, peak 1):

    e = max over integrands g·(1, ξ, ξη, x, xξ) of |Q − I| / (element size),

element size = area (triangles) or length (segments), ξ, η the element-centred coordinates
over its longest edge (so the moment and Jacobian integrands of SPEC §2–3 are covered), I
from a much finer rule (sub-elements ≤ 0.5 s, order 16 for triangles, 24 for segments), x
the offset from the Gaussian's centre (∂_tφ's factor, SPEC §1).
Elements: random triangles (any shape, skinny ones included) of longest edge r, and
segments of length r; the Gaussian's centre uniform within 4 s of the element (farther
away it is below e^{-8}·peak and the element is integrated at the other scale anyway).
For every tolerance 1e-2 … 1e-13 and order k the table holds the largest r (on a geometric
grid, the worst of all samples) with e ≤ tolerance: an element of size ℓ at width s split
into m pieces per side with order k is within tolerance if ℓ / (m s) ≤ reach[tol][k].

    python3 benchmarks/quadrature_tables.py [--samples N]
"""
from __future__ import annotations

import argparse

import numpy as np

from maacc_mj.quadrature import segment_quadrature, triangle_quadrature

TOLS = [10.0 ** -k for k in range(2, 14)]
ORDERS = list(range(2, 13))
R_GRID = np.round(np.geomspace(0.05, 12.0, 48), 4)


def _integrands(q: np.ndarray, ctr: np.ndarray, g0: np.ndarray, ell: np.ndarray, own: np.ndarray) -> np.ndarray:
    xi = (q[:, 0] - ctr[own, 0]) / ell[own]
    eta = (q[:, 1] - ctr[own, 1]) / ell[own]
    d = q - g0[own]
    g = np.exp(-0.5 * (d * d).sum(1))
    gx = g * d[:, 0]
    return np.stack([g, g * xi, g * xi * eta, gx, gx * xi])


def triangle_errors(r: float, k: int, rng: np.random.Generator, n: int) -> float:
    V = rng.uniform(0, 1, (n, 3, 2))
    e = V - V[:, (1, 2, 0)]
    longest = np.sqrt((e * e).sum(-1)).max(1)
    e1, e2 = V[:, 1] - V[:, 0], V[:, 2] - V[:, 0]
    area = 0.5 * np.abs(e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0])
    keep = area > 1e-3 * longest ** 2
    V, longest, area = V[keep], longest[keep], area[keep]
    V = V * (r / longest)[:, None, None]
    area = area * (r / longest) ** 2
    ctr = V.mean(1)
    rad = np.sqrt(((V - ctr[:, None]) ** 2).sum(-1)).max(1)
    ang = rng.uniform(0, 2 * np.pi, len(V))
    dist = (rad + 4.0) * np.sqrt(rng.uniform(0, 1, len(V)))
    g0 = ctr + dist[:, None] * np.c_[np.cos(ang), np.sin(ang)]
    ell = np.full(len(V), r)
    out = []
    for h, o in ((r + 1.0, k), (0.5, 16)):
        q, w, own = triangle_quadrature(V, h, o)
        F = _integrands(q, ctr, g0, ell, own) * w
        out.append(np.stack([np.bincount(own, f, len(V)) for f in F]))
    return float((np.abs(out[0] - out[1]) / area).max())


def segment_errors(r: float, k: int, rng: np.random.Generator, n: int) -> float:
    a = rng.uniform(-1, 1, (n, 2))
    ang = rng.uniform(0, 2 * np.pi, n)
    b = a + r * np.c_[np.cos(ang), np.sin(ang)]
    ctr = 0.5 * (a + b)
    t = rng.uniform(-0.5, 0.5, n) * (r + 8.0)
    off = rng.uniform(-4.0, 4.0, n) * np.sqrt(rng.uniform(0, 1, n))
    u = (b - a) / r
    g0 = ctr + t[:, None] * u + off[:, None] * np.c_[-u[:, 1], u[:, 0]]
    ell = np.full(n, r)
    out = []
    for h, o in ((r + 1.0, k), (0.5, 24)):
        q, w, own = segment_quadrature(a, b, h, o)
        F = _integrands(q, ctr, g0, ell, own) * w
        out.append(np.stack([np.bincount(own, f, n) for f in F]))
    return float((np.abs(out[0] - out[1]) / r).max())


def reach_table(errfn, samples: int, seed: int) -> list[list[float]]:
    """reach[tol][k]: largest grid r with the worst error ≤ tol (monotone: all smaller r too)."""
    rng = np.random.default_rng(seed)
    err = np.array([[errfn(r, k, rng, samples) for r in R_GRID] for k in ORDERS])  # (K, R)
    table = []
    for tol in TOLS:
        row = []
        for ki in range(len(ORDERS)):
            ok = err[ki] <= tol
            bad = np.flatnonzero(~ok)
            last = (bad[0] if bad.size else len(R_GRID)) - 1   # all grid r up to here pass
            row.append(float(R_GRID[last]) if last >= 0 else 0.0)
        table.append(row)
    return table


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--samples", type=int, default=300, help="elements per (r, order)")
    args = ap.parse_args()
    print(f"# orders {ORDERS}; tolerances {TOLS[0]:g} ... {TOLS[-1]:g}")
    for name, fn, seed in (("TRIANGLE_REACH", triangle_errors, 1), ("SEGMENT_REACH", segment_errors, 2)):
        tab = reach_table(fn, args.samples, seed)
        print(f"{name} = (  # rows: tolerance 1e-2 … 1e-13; columns: order {ORDERS[0]} … {ORDERS[-1]}")
        for tol, row in zip(TOLS, tab):
            print("    (" + ", ".join(f"{x:g}" for x in row) + f"),  # {tol:.0e}")
        print(")")


if __name__ == "__main__":
    main()
