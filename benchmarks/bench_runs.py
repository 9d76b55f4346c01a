"""Wall time of each thesis scenario per controller (no video, no figures), against the bare
MuJoCo stepping of the same model (the floor: mj_step alone, no partition, no controller).

    python benchmarks/bench_runs.py [--repeat 3] [--controllers lloyd,cortes,...]
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import mujoco
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _machine import machine  # noqa: E402

from maacc_mj.runner import run  # noqa: E402
from maacc_mj.scenario import load_scenario  # noqa: E402
from maacc_mj.world import World  # noqa: E402

SCENARIOS = ["thesis_one_target_linear", "thesis_three_targets_linear", "thesis_one_target_oscillating"]
CONTROLLERS = ["lloyd", "energy_efficient", "cortes", "tvd_c", "tvd_d1", "maacc_pi", "maacc_nn"]


def bare_stepping(scenario) -> float:
    w = World(scenario)
    steps = int(round(scenario.sim.duration / scenario.sim.physics_step))
    w.command(np.full((scenario.agents.n, 2), 0.01))
    t0 = time.perf_counter()
    for _ in range(steps):
        mujoco.mj_step(w.model, w.data)
    return time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--controllers", default=",".join(CONTROLLERS))
    args = ap.parse_args()
    ctrls = args.controllers.split(",")
    print(f"Machine: {machine()}\n")
    print("Whole 150 s runs (151 control steps, 30 000 physics steps), best of "
          f"{args.repeat}, seconds of wall time:\n")
    print("| scenario | bare mj_step | " + " | ".join(ctrls) + " |")
    print("|---|---|" + "---|" * len(ctrls))
    for name in SCENARIOS:
        sc = load_scenario(name)
        bare = min(bare_stepping(sc) for _ in range(args.repeat))
        cells = []
        for c in ctrls:
            best = min(run(sc, c, progress=False).wall_time for _ in range(args.repeat))
            cells.append(f"{best:.2f}")
        print(f"| {name} | {bare:.3f} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
