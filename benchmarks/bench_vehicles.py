"""Cost of the Otter model against the holonomic one (docs/vehicles.md's speed aims).

1. The 5-Otter harbour run (``harbour_otter_static``, 300 s, Lloyd) against the same
   scenario with holonomic vehicles (same harbour, starts, physics step, speed limit): whole
   runs, and physics alone (``World.advance`` over the duration with fixed commands).
2. 100 Otters: physics with the autopilot (``World.advance``, fixed velocity commands, in a
   1 km harbour), as a real-time factor (simulated / wall seconds); also a whole closed-loop
   run (partition of 100 cells every second included) and 100 holonomic vehicles.

    python benchmarks/bench_vehicles.py [--repeat 3]
"""
from __future__ import annotations

import argparse
import copy
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _machine import machine  # noqa: E402

from maacc_mj.runner import run  # noqa: E402
from maacc_mj.scenario import load_scenario, parse_scenario  # noqa: E402
from maacc_mj.schema import spec_keys  # noqa: E402
from maacc_mj.vehicles import get_vehicle  # noqa: E402
from maacc_mj.world import World  # noqa: E402


def as_holonomic(sc):
    """The same scenario with holonomic vehicles (the Otter's own keys dropped)."""
    raw = copy.deepcopy(dict(sc.raw))
    own = set(spec_keys(get_vehicle("otter").Params))
    raw["agents"] = {k: v for k, v in raw["agents"].items() if k not in own}
    raw["agents"]["vehicle"] = "holonomic"
    return parse_scenario(raw, sc.source + " (holonomic)")


def fleet(n: int, vehicle: str, duration: float, step: float = 0.05):
    side = int(np.ceil(np.sqrt(n)))
    g = (np.arange(side) + 0.5) * (1000.0 / side)
    pos = np.array([[x, y] for y in g for x in g][:n])
    raw = {"name": f"fleet-{n}-{vehicle}",
           "workspace": {"vertices": [[0, 0], [1000, 0], [1000, 1000], [0, 1000]]},
           "density": {"beta": [80.0, 80.0]}, "sensing": {"lambda": 1e-5},
           "agents": {"vehicle": vehicle, "positions": pos.tolist(), "radius": 1.0, "max_speed": 1.5},
           "targets": [{"start": [500.0, 500.0], "path": "static"}],
           "sim": {"duration": duration, "control_period": 1.0, "physics_step": step},
           "controller": {"name": "lloyd", "kp": 0.2}}
    return parse_scenario(raw, raw["name"])


def physics(sc, repeat: int) -> float:
    """Best wall time of World.advance over the scenario's duration, fixed commands."""
    best = np.inf
    rng = np.random.default_rng(0)
    u = rng.normal(0.0, 0.7, size=(sc.agents.n, 2))
    for _ in range(repeat):
        w = World(sc)
        w.command(u)
        t0 = time.perf_counter()
        for _k in range(sc.sim.n_control_steps):  # as the loop calls it: one period at a time
            w.advance(sc.sim.control_period)
        best = min(best, time.perf_counter() - t0)
    return best


def whole(sc, repeat: int) -> float:
    return min(run(sc, progress=False).wall_time for _ in range(repeat))


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    print(f"Machine: {machine()}\n")

    sc = load_scenario("harbour_otter_static")
    hol = as_holonomic(sc)
    T = sc.sim.duration
    print(f"harbour_otter_static: {T:.0f} s, {sc.sim.n_control_steps} control steps, "
          f"{int(round(T / sc.sim.physics_step))} physics steps of {sc.sim.physics_step} s; best of {args.repeat}\n")
    print("| 5 vehicles | whole run (s) | physics only (s) | real-time factor, physics |")
    print("|---|---|---|---|")
    rows = {}
    for label, s in (("holonomic", hol), ("otter", sc)):
        w_, p_ = whole(s, args.repeat), physics(s, args.repeat)
        rows[label] = (w_, p_)
        print(f"| {label} | {w_:.2f} | {p_:.3f} | {T / p_:.0f}× |")
    print(f"| ratio otter / holonomic | {rows['otter'][0] / rows['holonomic'][0]:.2f} | "
          f"{rows['otter'][1] / rows['holonomic'][1]:.1f} | |\n")

    D = 60.0
    print(f"100 vehicles, 1 km harbour, {D:.0f} s, physics step 0.05 s, best of {args.repeat}:\n")
    print("| 100 vehicles | physics (s) | real-time factor | whole closed-loop run (s) | real-time factor |")
    print("|---|---|---|---|---|")
    for vehicle in ("holonomic", "otter"):
        s = fleet(100, vehicle, D)
        p_ = physics(s, args.repeat)
        w_ = whole(s, max(1, args.repeat - 1))
        print(f"| {vehicle} | {p_:.3f} | {D / p_:.0f}× | {w_:.2f} | {D / w_:.0f}× |")


if __name__ == "__main__":
    main()
