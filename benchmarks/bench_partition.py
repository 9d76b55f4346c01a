"""Benchmark one :func:`maacc_mj.partition.compute_coverage` call (SPEC §2–3) at each
accuracy setting, with the cell construction (:func:`~maacc_mj.partition.partition_cells`)
timed apart so that the quadrature / density / integral stages show on their own.

* harbour: n = 5, 32, 128, 1024 agents uniform in the thesis harbour (fixed seed), 3 moving
  targets, thesis sensing (μ = 1, λ = 0.5);
* square: a 1000 m square, n = 32, 128 agents, 32 moving targets β = 50 m, φ0 = 0.05,
  λ = 1e-6 (benchmarks/partition_accuracy.py's configuration).

Prints Markdown tables (best of R and median; "stages" = compute_coverage − partition_cells,
both best-of) and the machine; then the two implementations (``kernel="numpy"``, the
reference, and ``kernel="compiled"``, the default) alternated call by call in this process,
each against ``scipy.spatial.Delaunay`` of the same points (also alternated), plus the compiled
module's import time and first-call time (docs/benchmarks.md, "Compiled partition kernel").

    python3 benchmarks/bench_partition.py [--repeats R] [--rtols 1e-6,1e-10] [--kernels-only]
"""
from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _machine import load_average, machine  # noqa: E402
from partition_accuracy import SQUARE, square_case  # noqa: E402

from maacc_mj.density import RiskDensity, Sensing  # noqa: E402
from maacc_mj.geometry import Workspace  # noqa: E402
from maacc_mj.partition import (  # noqa: E402
    DEFAULT_RTOL,
    TIGHT_RTOL,
    area_quadrature,
    compute_coverage,
    edge_quadrature,
    fan_triangles,
    partition_cells,
    shared_edges,
)

HARBOUR = [(1.0, 0.05), (2.2, 0.05), (3.0, 0.5), (3.0, 2.4), (2.5, 3.0), (1.2, 3.0), (0.05, 2.4), (0.05, 0.4)]


def agents(n: int, ws: Workspace, seed: int = 2016) -> np.ndarray:
    rng = np.random.default_rng(seed)
    out = np.zeros((0, 2))
    while len(out) < n:
        pts = rng.uniform(0.05, 3.0, size=(2 * n + 16, 2))
        out = np.concatenate([out, pts[ws.contains(pts)]])
    return out[:n]


def fmt(sec: float) -> str:
    return f"{sec * 1e6:.0f} µs" if sec < 1e-3 else f"{sec * 1e3:.2f} ms"


def times(fn, reps: int) -> np.ndarray:
    fn()  # warm caches
    ts = []
    for _ in range(reps):
        t0 = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
    return np.array(ts)


def alternated(fns, reps: int) -> list[float]:
    """Best of ``reps`` for each of ``fns``, the calls alternated (one of each per round)."""
    for fn in fns:
        fn()
    best = [math.inf] * len(fns)
    for _ in range(reps):
        for k, fn in enumerate(fns):
            t0 = time.perf_counter()
            fn()
            best[k] = min(best[k], time.perf_counter() - t0)
    return best


FRESH = """
import time
import numpy as np
import maacc_mj
t0 = time.perf_counter()
import maacc_mj._kernels.coverage
t1 = time.perf_counter()
from maacc_mj.density import RiskDensity, Sensing
from maacc_mj.geometry import Workspace
from maacc_mj.partition import compute_coverage
ws = Workspace({harbour!r})
d = RiskDensity(0.05, (0.4, 0.5), [(1.1, 0.1)])
p = np.array([(0.20, 2.20), (0.80, 1.78), (0.70, 1.35), (0.50, 0.93), (0.30, 0.50)])
t2 = time.perf_counter()
compute_coverage(p, ws, d, Sensing(), kernel="{kernel}")
t3 = time.perf_counter()
compute_coverage(p, ws, d, Sensing(), kernel="{kernel}")
t4 = time.perf_counter()
print(t1 - t0, t3 - t2, t4 - t3)
"""


def fresh_process_costs(runs: int = 3) -> str:
    """The compiled module's import time (NumPy and the package already imported) and
    compute_coverage's first and second call (n = 5, the partition module's own import not
    counted) in fresh processes, best of ``runs``, both kernels."""
    import subprocess

    out = []
    for kernel in ("compiled", "numpy"):
        best = [math.inf] * 3
        for _ in range(runs):
            r = subprocess.run([sys.executable, "-c", FRESH.format(harbour=HARBOUR, kernel=kernel)],
                               capture_output=True, text=True, check=True)
            best = [min(b, float(x)) for b, x in zip(best, r.stdout.split())]
        out.append(f"{kernel}: first call {fmt(best[1])}, second {fmt(best[2])}")
    return (f"fresh process (best of {runs}): import maacc_mj._kernels.coverage {fmt(best[0])}; "
            + "; ".join(out))


def kernel_table(reps_scale: float = 1.0) -> None:
    """compute_coverage, numpy against compiled, and the ratio to Qhull's triangulation."""
    from scipy.spatial import Delaunay

    print(fresh_process_costs())
    print()
    print("| workspace | n | numpy | compiled | speed-up | Delaunay | numpy / Delaunay | compiled / Delaunay |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|")
    extra = [("harbour", 4096, agents(4096, Workspace(HARBOUR)), *list(cases())[0][3:])]
    for name, n, p, ws, dens, sens in list(cases()) + extra:
        reps = max(3, int(reps_scale * (200 if n <= 32 else 50 if n <= 128 else 15 if n <= 1024 else 5)))
        tn, tc, td = alternated([lambda a=(p, ws, dens, sens): compute_coverage(*a, kernel="numpy"),
                                 lambda a=(p, ws, dens, sens): compute_coverage(*a, kernel="compiled"),
                                 lambda p=p: Delaunay(p)], reps)
        print(f"| {name} | {n} | {fmt(tn)} | {fmt(tc)} | {tn / tc:.1f}× | {fmt(td)} | {tn / td:.1f}× | "
              f"{tc / td:.1f}× |")


def cases():
    ws = Workspace(HARBOUR)
    dens = RiskDensity(0.05, (0.4, 0.5), [(1.1, 0.1), (0.2, 2.4), (2.2, 3.0)],
                       np.array([(1.0, 1.0), (1.0, -1.0), (-1.0, -1.0)]) / np.sqrt(2) * 0.01)
    sens = Sensing(1.0, 0.5)
    for n in (5, 32, 128, 1024):
        yield "harbour", n, agents(n, ws), ws, dens, sens
    for n in (32, 128):
        p, _, d, s, _ = square_case(0, n)
        yield "square", n, p, SQUARE, d, s


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeats", type=int, default=0, help="repeats per case (default: adaptive)")
    ap.add_argument("--rtols", default=f"{DEFAULT_RTOL:g},{TIGHT_RTOL:g}")
    ap.add_argument("--kernels-only", action="store_true", help="only the numpy / compiled / Delaunay table")
    args = ap.parse_args()
    rtols = [float(x) for x in args.rtols.split(",")]
    print(f"Machine: {machine()}")
    print(f"Load average at start: {load_average()}")
    print()
    kernel_table(args.repeats / 50 if args.repeats else 1.0)
    print()
    print(f"Load average: {load_average()}")
    print()
    if args.kernels_only:
        return
    print("| workspace | n | rtol | best | median | cells (best) | stages (best) | area points | edge points |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|---:|")
    for name, n, p, ws, dens, sens in cases():
        reps = args.repeats or (200 if n <= 32 else 50 if n <= 128 else 15)
        t_cells = times(lambda p=p, ws=ws: partition_cells(p, ws), reps).min()
        for rt in rtols:
            ts = times(lambda p=p, ws=ws, dens=dens, sens=sens, rt=rt: compute_coverage(p, ws, dens, sens, rtol=rt),
                       reps)
            cells = partition_cells(p, ws)
            na = area_quadrature(fan_triangles(cells), dens, sens, rtol=rt).weights.size
            ne = edge_quadrature(shared_edges(cells), dens, sens, rtol=rt).weights.size
            print(f"| {name} | {n} | {rt:g} | {fmt(float(ts.min()))} | {fmt(float(np.median(ts)))} | "
                  f"{fmt(float(t_cells))} | {fmt(float(ts.min() - t_cells))} | {na} | {ne} |")


if __name__ == "__main__":
    main()
