"""What a control period costs beyond MuJoCo: ``World.advance`` (the per-substep Python, the
copies of qpos/qvel for the traces, the vehicle's energy account) plus the containment check,
less the time spent inside its own ``mj_step`` calls.

    python benchmarks/bench_period_overhead.py [--scenario harbour_1000] [--periods 15] [--repeat 3]
    PYTHONPATH=<old tree> python benchmarks/bench_period_overhead.py   # the same on another tree

Each period is timed (wall, ``perf_counter``) around ``advance`` + ``check_containment``, and
every ``mj_step`` inside it too (a wrapper: two clock reads per step, ≈ 0.1 µs, counted as
overhead); the overhead of a period is the difference. Median and minimum over
``--periods`` × ``--repeat`` periods, so a period the scheduler interrupted does not count
(on a loaded machine a difference of two separately timed loops is noise).
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import mujoco
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _machine import load_average, machine  # noqa: E402

from maacc_mj.guards import check_containment  # noqa: E402
from maacc_mj.scenario import load_scenario  # noqa: E402
from maacc_mj.world import World  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--scenario", default="harbour_1000")
    ap.add_argument("--periods", type=int, default=15)
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    sc = load_scenario(args.scenario)
    w = World(sc)
    n, dt = sc.agents.n, sc.sim.control_period
    steps = int(round(dt / w.model.opt.timestep))
    start = w.get_state()
    idx = w.index
    positions = getattr(idx, "positions_of_steps", None)  # older trees: the gather

    spent = [0.0]
    raw_step = mujoco.mj_step

    def timed_step(m, d, *a):
        t0 = time.perf_counter()
        raw_step(m, d, *a)
        spent[0] += time.perf_counter() - t0

    over, mj = [], []
    mujoco.mj_step = timed_step
    try:
        for _ in range(args.repeat):
            w.set_state(start)
            rng = np.random.default_rng(0)
            for _ in range(args.periods):
                w.command(rng.normal(0.0, 0.01, (n, 2)))
                spent[0] = 0.0
                t0 = time.perf_counter()
                log = w.advance(dt)
                q = positions(log.qpos) if positions is not None else log.qpos[:, idx.qpos_xy]
                check_containment(sc.workspace, q, log.t, "bench")
                total = time.perf_counter() - t0
                over.append(total - spent[0])
                mj.append(spent[0])
    finally:
        mujoco.mj_step = raw_step
    o, m_ = np.array(over) * 1e3, np.array(mj) * 1e3
    print(f"{machine()}; load average {load_average()}")
    print(f"{args.scenario}: n = {n}, {len(o)} periods of {steps} physics steps: MuJoCo median {np.median(m_):.1f} ms "
          f"a period; overhead median {np.median(o):.2f} ms (min {o.min():.2f}), "
          f"{np.median(o) / np.median(m_):.1%} of MuJoCo's")


if __name__ == "__main__":
    main()
