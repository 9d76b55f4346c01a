"""``harbour_1000`` end to end: every controller for the scenario's 150 s, no video.

For each controller: wall time of ``maacc_mj.runner.run``, the time inside its ``mj_step``
calls (MuJoCo alone: the floor of the run, and the wall time's ratio to it), and where the
rest went — the physics (``World.advance``: MuJoCo steps plus the per-substep Python), the partition
(``compute_coverage``, every call the loop makes), the controller's ``act`` — with H_norm at
the start, a quarter, half way and the end, in how many control periods it fell (the threats
move) and by how much at most, and whether every agent stayed inside Ω at every recorded instant.

    python benchmarks/bench_harbour_1000.py [--controllers lloyd,cortes,...] [--duration 150]
"""
from __future__ import annotations

import argparse
import sys
import time
from collections import defaultdict
from pathlib import Path

import mujoco
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _machine import machine  # noqa: E402

from maacc_mj import loop as loop_mod  # noqa: E402
from maacc_mj import runner as runner_mod  # noqa: E402
from maacc_mj.runner import run  # noqa: E402
from maacc_mj.scenario import load_scenario  # noqa: E402
from maacc_mj.world import World  # noqa: E402

CONTROLLERS = ["lloyd", "cortes", "tvd_d1", "tvd_c", "maacc_pi", "maacc_nn"]


def timed(spent: dict[str, float], key: str, fn):
    def wrapper(*a, **k):
        t0 = time.perf_counter()
        try:
            return fn(*a, **k)
        finally:
            spent[key] += time.perf_counter() - t0
    return wrapper


def one(controller: str, duration: float) -> dict:
    sc = load_scenario("harbour_1000").with_overrides({"sim.duration": duration})
    spent: dict[str, float] = defaultdict(float)
    saved = (World.advance, loop_mod.compute_coverage, runner_mod.controller_act, mujoco.mj_step)
    World.advance = timed(spent, "physics", World.advance)  # type: ignore[method-assign]
    mujoco.mj_step = timed(spent, "mujoco", mujoco.mj_step)  # MuJoCo alone: the floor
    loop_mod.compute_coverage = timed(spent, "partition", loop_mod.compute_coverage)
    runner_mod.controller_act = timed(spent, "act", runner_mod.controller_act)
    try:
        t0 = time.perf_counter()
        res = run(sc, controller, progress=False)
        wall = time.perf_counter() - t0
    finally:
        World.advance, loop_mod.compute_coverage, runner_mod.controller_act, mujoco.mj_step = saved  # type: ignore[method-assign]
    H = np.asarray(res.metrics["H_norm"])
    pos = np.asarray(res.metrics["positions"])
    dH = np.diff(H)
    return dict(controller=controller, wall=wall, **spent, H=H[[0, len(H) // 4, len(H) // 2, -1]],
                falls=int((dH < 0).sum()), steps=int(dH.size), worst_fall=float(-dH.min(initial=0.0)),
                inside=bool(sc.workspace.inside(pos.reshape(-1, 2)).all()))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--controllers", default=",".join(CONTROLLERS))
    ap.add_argument("--duration", type=float, default=150.0)
    args = ap.parse_args()
    print(machine())
    print()
    print(f"`harbour_1000`, {args.duration:g} s, no video:")
    print()
    print("| controller | wall | MuJoCo alone (`mj_step`) | wall / MuJoCo | physics (`World.advance`) "
          "| partition (`compute_coverage`) | `act` | rest "
          "| H_norm 0, ¼, ½, end | periods where H_norm fell (largest fall) | inside Ω |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|---|---|---|")
    for c in args.controllers.split(","):
        r = one(c, args.duration)
        rest = r["wall"] - r.get("physics", 0) - r.get("partition", 0) - r.get("act", 0)
        mj = r.get("mujoco", 0.0)
        print(f"| {c} | {r['wall']:.1f} s | {mj:.1f} s | {r['wall'] / mj if mj else float('nan'):.2f} "
              f"| {r.get('physics', 0):.1f} s | {r.get('partition', 0):.1f} s "
              f"| {r.get('act', 0):.1f} s | {rest:.1f} s | {', '.join(f'{h:.3f}' for h in r['H'])} "
              f"| {r['falls']} of {r['steps']} ({r['worst_fall']:.1e}) | {'yes' if r['inside'] else 'no'} |",
              flush=True)


if __name__ == "__main__":
    main()
