"""Geodesic coverage: time of compute_geodesic_coverage and its accuracy vs rtol.

    PYTHONPATH=. python benchmarks/bench_geodesic.py [--repeat 3] [--skip-accuracy]

Cases: n = 5 in the thesis harbour with a pier (a notch in the south quay) and a moored hull;
n = 100 in a harbour_otter_piers-size water (260 m × 190 m, a breakwater with an entrance,
two piers, three moored ships). Accuracy: the errors of masses (relative), centroids
(/ √cell area) and H (relative) at each rtol against the same configuration at rtol = 1e-10.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _machine import best_of, load_average, machine  # noqa: E402

from maacc_mj.density import RiskDensity, Sensing  # noqa: E402
from maacc_mj.geodesic import compute_geodesic_coverage  # noqa: E402
from maacc_mj.water import Water  # noqa: E402

PIER_OUTER = [(1.0, 0.05), (1.6, 0.05), (1.6, 1.2), (1.7, 1.2), (1.7, 0.05), (2.2, 0.05), (3.0, 0.5),
              (3.0, 2.4), (2.5, 3.0), (1.2, 3.0), (0.05, 2.4), (0.05, 0.4)]
HULL = [(0.6, 1.9), (1.2, 1.9), (1.25, 2.0), (1.2, 2.1), (0.6, 2.1)]


def pier_harbour() -> tuple[Water, np.ndarray, RiskDensity, Sensing]:
    w = Water.from_polygons(PIER_OUTER, [HULL], names=["moored hull"])
    p = np.array([[1.3, 0.4], [2.0, 0.6], [2.6, 2.5], [0.6, 2.4], [0.9, 1.6]])
    return w, p, RiskDensity(0.1, (0.3, 0.3), [[1.5, 1.5]], [[0.1, 0.05]]), Sensing(1.0, 0.5)


def piers_harbour(n: int = 100, seed: int = 0) -> tuple[Water, np.ndarray, RiskDensity, Sensing]:
    # south quay y = 0 with two piers (notches), a breakwater from the west side with an
    # entrance at the east, three moored ships
    outer = [(0, 0), (60, 0), (60, 70), (66, 70), (66, 0), (150, 0), (150, 60), (156, 60), (156, 0),
             (220, 0), (260, 40), (260, 150), (210, 190), (40, 190), (0, 150), (0, 125), (190, 125),
             (190, 119), (0, 119)]
    ships = [[(80, 20), (120, 20), (124, 25), (120, 30), (80, 30)],
             [(170, 70), (174, 64), (178, 70), (178, 105), (170, 105)],
             [(90, 150), (140, 150), (146, 157), (140, 164), (90, 164)]]
    w = Water.from_polygons(outer, ships, names=["ship A", "ship B", "ship C"])
    rng = np.random.default_rng(seed)
    pts = np.zeros((0, 2))
    while pts.shape[0] < n:
        q = rng.uniform([0, 0], [260, 190], (4 * n, 2))
        q = q[w.contains(q) & (w.clearance(q) > 2.0)]
        pts = np.vstack([pts, q])
    return w, pts[:n], RiskDensity(0.05, (30.0, 30.0), [[230.0, 150.0]], [[-1.0, -0.5]]), Sensing(1.0, 1e-4)


def accuracy() -> None:
    w, p, dens, sens = pier_harbour()
    ref = compute_geodesic_coverage(p, w, dens, sens, rtol=1e-10)
    print("\naccuracy, pier harbour n = 5 (against rtol = 1e-10)")
    print("| rtol | masses (rel) | centroids (/√area) | H (rel) | ∂t c | elements | fallback |")
    print("|---|---|---|---|---|---|---|")
    for rtol in (1e-3, 1e-4, 1e-6, 1e-8):
        s = compute_geodesic_coverage(p, w, dens, sens, rtol=rtol)
        size = np.sqrt(ref.areas)[:, None]
        em = max(np.max(np.abs(s.masses / ref.masses - 1)), np.max(np.abs(s.gen_masses / ref.gen_masses - 1)))
        ec = max(np.max(np.abs(s.centroids - ref.centroids) / size),
                 np.max(np.abs(s.gen_centroids - ref.gen_centroids) / size))
        eh = abs(s.H / ref.H - 1)
        ed = max(np.max(np.abs(s.dcdt - ref.dcdt)), np.max(np.abs(s.plain_dcdt - ref.plain_dcdt)))
        part = s.partition
        print(f"| {rtol:g} | {em:.1e} | {ec:.1e} | {eh:.1e} | {ed:.1e} | {part.n_leaves} | {part.n_fallback} |")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--skip-accuracy", action="store_true")
    a = ap.parse_args()
    print(machine())
    print(f"load average before: {load_average()}")
    for name, case in (("pier harbour, n = 5", pier_harbour), ("piers harbour 260 m, n = 100", piers_harbour)):
        w, p, dens, sens = case()
        def run(p=p, w=w, dens=dens, sens=sens):
            return compute_geodesic_coverage(p, w, dens, sens)

        run()                                                # the water's caches (corners, graph)
        t, s = best_of(run, a.repeat)
        tj, _ = best_of(lambda run=run: run().jac_blocks, 1)
        print(f"{name}: {1e3 * t:.1f} ms (partition and integrals, default rtol); "
              f"with the Jacobian blocks {1e3 * tj:.1f} ms; {s.partition.n_leaves} elements, "
              f"{s.partition.Q.shape[0] + 2 * int((s.partition.border ** 2).sum())} points")
    if not a.skip_accuracy:
        accuracy()
    print(f"load average after: {load_average()}")


if __name__ == "__main__":
    main()
