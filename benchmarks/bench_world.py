"""Benchmark the MuJoCo world at scale: construction and the physics step.

1. **World build** at n = 512 / 1000 / 2000 agents in the thesis harbour: ``build_spec``
   (assembling the MjSpec), ``MjSpec.compile`` and the whole ``World(...)``, for the current
   build (:class:`~maacc_mj.vehicles.piece.PieceCopier`) and the previous one (one
   ``attach_body`` per agent, kept as ``tests.world_reference.AttachPerAgent``). Both compile to the same
   model (``tests/test_world.py``).
2. **Physics step** at n = 1000 (hull radius 0.012 m, agents spread over the harbour, random
   commands of a few cm/s, ``physics_step`` 0.005 s): CPU time per ``mj_step`` inside
   ``World.advance`` and per ``mj_collision`` alone, with the wall-contact filter of
   :mod:`maacc_mj.contacts` off (every hull collidable, as before) and on, for
   ``collide = false`` and ``true``; and with contacts disabled (``mjDSBL_CONTACT``), the floor.

CPU times (``time.process_time``), medians; the machine is shared, so compare within one run.

    python3 benchmarks/bench_world.py [--skip-old-2000] [--repeats R]
"""
from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import mujoco
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # tests.world_reference
from _machine import load_average, machine  # noqa: E402

from maacc_mj.scenario import load_scenario  # noqa: E402
from maacc_mj.world import World, build_spec  # noqa: E402
from tests.world_reference import AttachPerAgent  # noqa: E402


def spread_positions(n: int, ws, seed: int = 7) -> np.ndarray:
    """n points of a jittered grid over the harbour, 2 cm inside its edges."""
    lo, hi = ws.vertices.min(axis=0), ws.vertices.max(axis=0)
    k = int(np.ceil(np.sqrt(1.6 * n)))
    while True:
        g = np.stack(np.meshgrid(np.linspace(lo[0], hi[0], k), np.linspace(lo[1], hi[1], k)), -1).reshape(-1, 2)
        g += np.random.default_rng(seed).uniform(-0.2, 0.2, g.shape) * (hi - lo) / k
        g = g[ws.contains(g, tol=-0.02)]
        if len(g) >= n:
            return g[:n]
        k += 1


def scenario(n: int, collide: bool = False):
    base = load_scenario("thesis_three_targets_linear")
    return base.with_overrides({"agents.positions": spread_positions(n, base.workspace).tolist(),
                                "agents.radius": 0.012, "agents.collide": collide})


def cpu(fn, repeats: int) -> tuple[float, object]:
    ts, out = [], None
    for _ in range(repeats):
        t0 = time.process_time()
        out = fn()
        ts.append(time.process_time() - t0)
    return statistics.median(ts), out


def bench_build(sizes, repeats: int, skip_old_2000: bool) -> None:
    print("## World build (CPU s, median)\n")
    print("| n | build | build_spec | compile | World(...) | old build_spec (attach per agent) "
          "| old World(...) | World ratio |")
    print("|---:|---|---:|---:|---:|---:|---:|---:|")
    for n in sizes:
        sc = scenario(n)
        t_spec, spec = cpu(lambda sc=sc: build_spec(sc), repeats)
        t_comp, _ = cpu(lambda spec=spec: spec.compile(), repeats)
        t_world, _ = cpu(lambda sc=sc: World(sc), repeats)
        if skip_old_2000 and n >= 2000:
            print(f"| {n} | PieceCopier | {t_spec:.3f} | {t_comp:.3f} | {t_world:.3f} | (skipped) | | |")
            continue
        old = AttachPerAgent(sc.agents.vehicle_params, sc.agents)
        o_spec, ospec = cpu(lambda sc=sc, old=old: build_spec(sc, old), 1)
        o_comp, _ = cpu(lambda ospec=ospec: ospec.compile(), 1)
        o_world = o_spec + o_comp + (t_world - t_spec - t_comp)
        print(f"| {n} | PieceCopier | {t_spec:.3f} | {t_comp:.3f} | {t_world:.3f} | {o_spec:.3f} | "
              f"{o_world:.3f} | {o_world / t_world:.1f}× |")
    print()


def _step_cost(w: World, seconds: float = 0.5, periods: int = 5, seed: int = 0) -> float:
    rng = np.random.default_rng(seed)
    steps = int(round(seconds / w.model.opt.timestep))
    ts = []
    for _ in range(periods):
        w.command(rng.normal(size=(w.n_agents, 2)) * 0.03)
        t0 = time.process_time()
        w.advance(seconds)
        ts.append((time.process_time() - t0) / steps)
    return statistics.median(ts[1:])


def _collision_cost(w: World, calls: int = 200) -> float:
    t0 = time.process_time()
    for _ in range(calls):
        mujoco.mj_collision(w.model, w.data)
    return (time.process_time() - t0) / calls


def bench_step(n: int) -> None:
    print(f"## Physics step, n = {n} (CPU µs per step, median of 0.5 s advances)\n")
    print("| hulls collide | wall-contact filter | mj_step in advance | mj_collision | hulls near a wall |")
    print("|---|---|---:|---:|---:|")
    floor = None
    for collide in (False, True):
        sc = scenario(n, collide)
        res = {}
        for filt in (False, True):
            w = World(sc)
            if not filt:
                w.vehicle.reach = lambda world, duration: None  # every hull collidable (as before)
            step = _step_cost(w)
            col = _collision_cost(w)
            res[filt] = step
            print(f"| {collide} | {'on' if filt else 'off'} | {step * 1e6:.0f} | {col * 1e6:.0f} | "
                  f"{int(w.contacts.near.sum())} |")
        print(f"| {collide} | ratio off/on | {res[False] / res[True]:.2f}× | | |")
        if floor is None:
            w = World(sc)
            w.model.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_CONTACT
            floor = _step_cost(w)
    print(f"\nContacts disabled (mjDSBL_CONTACT), the floor: {floor * 1e6:.0f} µs per step.\n")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--skip-old-2000", action="store_true", help="skip the O(n²) build at n = 2000")
    args = ap.parse_args()
    print(f"Machine: {machine()}")
    print(f"Load average at start: {load_average()}")
    print()
    bench_build((512, 1000, 2000), args.repeats, args.skip_old_2000)
    bench_step(1000)


if __name__ == "__main__":
    main()
