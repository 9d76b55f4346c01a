"""Benchmark non-convex water: a pier-harbour run against the same run on convex water.

``thesis_pier_harbour`` (a pier cut into the thesis harbour and a moored hull; geodesic cells)
and ``thesis_one_target_linear`` (the same harbour, convex; today's exact partition), same
agents, target, controller and seed, ``sim.duration`` seconds each (the issue's aim: the
150 s pier-harbour run ≤ 3× the convex one). Reports the wall time of each run (the runner's
``wall_time_s``: world, loop, partition, controller; no files), its share spent in the
partition (timed around ``ClosedLoop.partition``), and the ratio; plus the containment check
and land walls' physics cost (a pier-harbour advance with the partition out of the loop).

Wall times are best of ``--repeats``; the machine is usually shared, so compare within one run.

    python3 benchmarks/bench_harbours.py [--duration 150] [--controller cortes] [--repeats 1]
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _machine import load_average, machine  # noqa: E402

from maacc_mj import loop as loop_mod  # noqa: E402
from maacc_mj.runner import run  # noqa: E402
from maacc_mj.scenario import load_scenario  # noqa: E402


def timed_run(name: str, duration: float, controller: str, repeats: int) -> tuple[float, float, float]:
    """(best wall time, its partition time, final H_norm) of the scenario's run."""
    sc = load_scenario(name, {"sim.duration": duration})
    orig = loop_mod.ClosedLoop.partition
    best = (np.inf, 0.0, np.nan)
    for _ in range(repeats):
        spent = [0.0]

        def timed(self, *a, spent=spent, **k):
            t0 = time.perf_counter()
            try:
                return orig(self, *a, **k)
            finally:
                spent[0] += time.perf_counter() - t0

        loop_mod.ClosedLoop.partition = timed  # type: ignore[method-assign]
        try:
            t0 = time.perf_counter()
            r = run(sc, controller, progress=False)
            wall = time.perf_counter() - t0
        finally:
            loop_mod.ClosedLoop.partition = orig  # type: ignore[method-assign]
        if wall < best[0]:
            best = (wall, spent[0], float(r.summary["H_norm_final"]))
    return best


def physics_only(name: str, seconds: float) -> float:
    """Wall time (s) of ``seconds`` of physics with the containment check, no partition."""
    from maacc_mj.guards import check_containment
    from maacc_mj.world import World

    sc = load_scenario(name)
    w = World(sc)
    rng = np.random.default_rng(0)
    t0 = time.perf_counter()
    for _ in range(int(seconds)):
        w.command(rng.normal(0.0, 0.2, (sc.agents.n, 2)))
        log = w.advance(1.0)
        check_containment(sc.workspace, log.qpos[:, w.index.qpos_xy], log.t, "bench")
    return time.perf_counter() - t0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=150.0)
    ap.add_argument("--controller", default="cortes")
    ap.add_argument("--repeats", type=int, default=1)
    a = ap.parse_args(argv)
    print(f"machine: {machine()}; load average {load_average()}")
    rows = []
    for name in ("thesis_one_target_linear", "thesis_pier_harbour"):
        wall, part, hn = timed_run(name, a.duration, a.controller, a.repeats)
        rows.append((name, wall, part, hn))
        print(f"{name:28s} {a.controller}, {a.duration:g} s: wall {wall:7.2f} s, partition {part:7.2f} s "
              f"({100 * part / wall:4.1f} %), H_norm(T) {hn:.4f}")
    ratio = rows[1][1] / rows[0][1]
    print(f"pier harbour / convex: {ratio:.2f}x (aim <= 3x)")
    for name in ("thesis_one_target_linear", "thesis_pier_harbour"):
        print(f"{name:28s} physics + containment check, 30 s: {physics_only(name, 30):.3f} s")
    print(f"load average after: {load_average()}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
