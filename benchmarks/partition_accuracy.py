"""Measured error of :func:`maacc_mj.partition.compute_coverage` at each accuracy setting
``rtol`` against a converged reference (fixed fine sub-elements, high order, rtol = 1e-12),
on random configurations of two workspaces (SPEC §2–3):

* harbour: the thesis harbour, 3 moving targets (β = (0.4, 0.5), |q̄̇| = 0.3 m/s), μ = 1, λ = 0.5;
* square: a 1000 m square, 32 moving targets (β = 50 m, |q̄̇| ≤ 2 m/s), φ0 = 0.05, λ = 1e-6.

Errors: :func:`maacc_mj.partition.coverage_errors` (masses relative, centroids against
√(cell area), Jacobian blocks against max(1, |block|), ∂t c against the targets' speed), the
worst over cells, configurations and both densities φ and φ̃.

    python3 benchmarks/partition_accuracy.py [--configs 3]
"""
from __future__ import annotations

import argparse

import numpy as np

from maacc_mj.density import RiskDensity, Sensing
from maacc_mj.geometry import Workspace
from maacc_mj.partition import compute_coverage, coverage_errors

HARBOUR = Workspace([(1.0, 0.05), (2.2, 0.05), (3.0, 0.5), (3.0, 2.4), (2.5, 3.0), (1.2, 3.0), (0.05, 2.4),
                     (0.05, 0.4)])
SQUARE = Workspace([(0.0, 0.0), (1000.0, 0.0), (1000.0, 1000.0), (0.0, 1000.0)])
RTOLS = (1e-3, 1e-4, 1e-6, 1e-8, 1e-10)


def harbour_case(seed: int, n: int):
    rng = np.random.default_rng(seed)
    pts = rng.uniform(0.05, 3.0, (20 * n + 50, 2))
    p = pts[HARBOUR.contains(pts, tol=-0.05)][:n]
    tp = rng.uniform(0.3, 2.7, (3, 2))
    ang = rng.uniform(0, 2 * np.pi, 3)
    tv = 0.3 * np.c_[np.cos(ang), np.sin(ang)]
    dens = RiskDensity(0.05, (0.4, 0.5), tp[HARBOUR.contains(tp)] if HARBOUR.contains(tp).all() else tp, tv)
    return p, HARBOUR, dens, Sensing(1.0, 0.5), dict(h_max=0.04, order=9, edge_order=10)


def square_case(seed: int, n: int):
    rng = np.random.default_rng(1000 + seed)
    p = rng.uniform(5.0, 995.0, (n, 2))
    tp = rng.uniform(0.0, 1000.0, (32, 2))
    tv = rng.uniform(-2.0, 2.0, (32, 2)) / np.sqrt(2)
    return p, SQUARE, RiskDensity(0.05, (50.0, 50.0), tp, tv), Sensing(1.0, 1e-6), dict(h_max=20.0, order=10,
                                                                                      edge_order=11)


CASES = {"harbour": (harbour_case, (5, 12, 32)), "square": (square_case, (32, 128))}


def table(configs: int, rtols=RTOLS) -> dict[str, dict[float, dict[str, float]]]:
    out: dict[str, dict[float, dict[str, float]]] = {}
    for name, (make, sizes) in CASES.items():
        worst: dict[float, dict[str, float]] = {rt: {} for rt in rtols}
        for seed in range(configs):
            for n in sizes:
                p, ws, dens, sens, fine = make(seed, n)
                ref = compute_coverage(p, ws, dens, sens, rtol=1e-12, **fine)
                for rt in rtols:
                    e = coverage_errors(compute_coverage(p, ws, dens, sens, rtol=rt), ref, dens)
                    for k, v in e.items():
                        worst[rt][k] = max(worst[rt].get(k, 0.0), float(v))
        out[name] = worst
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--configs", type=int, default=3, help="random configurations per workspace and n")
    args = ap.parse_args()
    res = table(args.configs)
    print("| workspace | rtol | masses | centroids | Jacobian blocks | ∂t c |")
    print("|---|---:|---:|---:|---:|---:|")
    for name, worst in res.items():
        for rt, e in worst.items():
            print(f"| {name} | {rt:.0e} | {e['masses']:.1e} | {e['centroids']:.1e} | {e['jacobian']:.1e} | "
                  f"{e['dcdt']:.1e} |")


if __name__ == "__main__":
    main()
