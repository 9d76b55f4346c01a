"""Benchmark the native vector env against SyncVectorEnv and against bare MuJoCo stepping the same worlds.

``maacc_mj/Coverage-v0`` on ``static_density`` (n = 5 agents, Δ = 1 s = 200 physics steps of
5 ms), 10 s episodes (so the runs cross autoresets), start jitter σ = 0.05 m, actions drawn
uniformly from the action box (seeded): the random-exploration regime of RL, in which the
hulls often push against the walls (MuJoCo finds contacts). For N = 1, 4, 16, 64 worlds, K
env steps each (N·K ≈ ``--world-steps``), timed in one process, alternated, best of
``--repeat``:

* ``vector/<physics>[:threads]``: ``gymnasium.make_vec(..., vectorization_mode="vector_entry_point",
  physics=<physics>, threads=<threads>)``, for the modes of :data:`maacc_mj.envs.batch.PHYSICS_MODES`
  (default threads: one physics worker per CPU but one; ``rollout:0``: in the calling thread);
* ``sync``: ``gymnasium.make_vec(..., vectorization_mode="sync")`` (SyncVectorEnv);
* ``bare loop``: bare MuJoCo, one thread: N ``MjData`` of the scenario's compiled model, and
  for every (world, period) the vector env stepped, the world's integration state at the
  period's start and its controls (both recorded from the same seeded run beforehand, so the
  physics is the same, contacts included) set with ``mj_setState`` and 200 ``mj_step`` in a
  Python loop: exactly the MuJoCo work of the env step, nothing else;
* ``bare rollout``: the same work as one ``mujoco.rollout`` call per env step over the N
  worlds with a thread per CPU (bare MuJoCo on every core).

Printed: env-steps/s (an env step of N worlds counts N; the bare columns do the MuJoCo work
of the same env-steps), and the ratios = bare time / vector time.

    python3 benchmarks/bench_vector_env.py [--sizes 1,4,16,64] [--world-steps 64] [--repeat 3]
"""
from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import mujoco
import numpy as np
from mujoco import rollout as mj_rollout

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
import gymnasium as gym  # noqa: E402
from _machine import load_average, machine  # noqa: E402

import maacc_mj.envs  # noqa: E402,F401  (registers the ids)
from maacc_mj.envs.batch import PHYSICS_MODES  # noqa: E402

ENV_ID = "maacc_mj/Coverage-v0"
KW = dict(scenario="static_density", overrides={"sim.duration": 10.0}, init_noise=0.05)
INTEGRATION = mujoco.mjtState.mjSTATE_INTEGRATION
FULL = mujoco.mjtState.mjSTATE_FULLPHYSICS


def actions(space, steps: int, seed: int = 0) -> list[np.ndarray]:
    space.seed(seed)
    return [space.sample() for _ in range(steps)]


def record(N: int, acts: list[np.ndarray]):
    """The (world, period) physics the vector env runs for ``acts``: per env step, the list
    of (world, integration state at the period's start, ctrl) of the worlds it stepped."""
    vec = gym.make_vec(ENV_ID, num_envs=N, vectorization_mode="vector_entry_point", physics="loop", **KW)
    vec.reset(seed=0)
    worlds = [e.loop.world for e in vec.unwrapped.envs]
    work = []
    for a in acts:
        before = []
        for w in worlds:
            s = np.empty(mujoco.mj_stateSize(w.model, INTEGRATION))
            mujoco.mj_getState(w.model, w.data, s, INTEGRATION)
            before.append(s)
        t0 = [w.time for w in worlds]
        vec.step(a)
        # a world was stepped iff its clock moved forward by one period
        work.append([(i, before[i], w.data.ctrl.copy()) for i, w in enumerate(worlds) if w.time > t0[i]])
    steps = int(round(vec.unwrapped.envs[0].loop.dt / worlds[0].model.opt.timestep))
    model = worlds[0].model
    vec.close()
    return model, work, steps


def bare_loop(model, datas, work, steps: int) -> None:
    step = mujoco.mj_step
    for period in work:
        for i, state, ctrl in period:
            d = datas[i]
            mujoco.mj_setState(model, d, state, INTEGRATION)
            d.ctrl[:] = ctrl
            for _ in range(steps):
                step(model, d)


def bare_rollout(runner, model, datas, work, steps: int) -> None:
    nfull = mujoco.mj_stateSize(model, FULL)
    for period in work:
        k = len(period)
        if k == 0:  # every world was reset in this env step
            continue
        state0 = np.empty((k, nfull))
        warm = np.empty((k, model.nv))
        ctrl = np.empty((k, 1, model.nu))
        d = datas[0]
        for j, (_, state, c) in enumerate(period):
            mujoco.mj_setState(model, d, state, INTEGRATION)
            mujoco.mj_getState(model, d, state0[j], FULL)
            warm[j] = d.qacc_warmstart
            ctrl[j, 0] = c
        runner.rollout([model] * k, datas, state0, np.repeat(ctrl, steps, axis=1), nstep=steps,
                       initial_warmstart=warm, skip_checks=False)


def run_env(env, acts: list[np.ndarray]) -> None:
    for a in acts:
        env.step(a)


def timed(best: dict[str, float], cpu: dict[str, float], name: str, fn, *args) -> None:
    """``fn(*args)``, keeping the least wall and the least process (CPU) time under ``name``."""
    t0, c0 = time.perf_counter(), time.process_time()
    fn(*args)
    best[name] = min(best[name], time.perf_counter() - t0)
    cpu[name] = min(cpu[name], time.process_time() - c0)


def vector_env(N: int, mode: str):
    """The native vector env for a ``--modes`` entry ``physics[:threads]``."""
    physics, _, threads = mode.partition(":")
    if physics not in PHYSICS_MODES:
        raise SystemExit(f"unknown physics mode {physics!r}; known: {', '.join(PHYSICS_MODES)}")
    return gym.make_vec(ENV_ID, num_envs=N, vectorization_mode="vector_entry_point", physics=physics,
                        threads=int(threads) if threads else None, **KW)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--sizes", default="1,4,16,64")
    ap.add_argument("--world-steps", type=int, default=64, help="N × K, the world-periods timed per repeat")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--modes", default="rollout,rollout:0,rollout:2,threads,loop",
                    help="physics modes of the vector env, each optionally :threads (physics worker "
                         "threads; default one per CPU but one)")
    args = ap.parse_args()
    print(machine())
    print(f"load average at start: {load_average()}")
    ncpu = len(os.sched_getaffinity(0))
    modes = [m for m in args.modes.split(",") if m]
    header = (f"{'N':>3} {'K':>3} | " + " ".join(f"{'vector/' + m:>17}" for m in modes)
              + f" {'sync':>9} {'bare loop':>10} {'bare rollout':>13} | {'vec/bare loop':>13} {'vec/bare rollout':>16}")
    print("env-steps/s (N world-steps per env step), best of", args.repeat)
    print(header)
    cpu_rows: list[tuple[int, dict[str, float]]] = []
    for N in (int(x) for x in args.sizes.split(",")):
        K = max(2, args.world_steps // N)
        probe = gym.make_vec(ENV_ID, num_envs=N, vectorization_mode="vector_entry_point", **KW)
        acts = actions(probe.action_space, K)
        probe.close()
        model, work, steps = record(N, acts)
        datas = [mujoco.MjData(model) for _ in range(max(N, ncpu))]
        runner = mj_rollout.Rollout(nthread=ncpu)
        envs = {f"vector/{m}": vector_env(N, m) for m in modes}
        envs["sync"] = gym.make_vec(ENV_ID, num_envs=N, vectorization_mode="sync", **KW)
        best = {k: np.inf for k in [*envs, "bare loop", "bare rollout"]}
        cpu = dict(best)
        for _ in range(args.repeat):
            for name, env in envs.items():
                env.reset(seed=0)
                timed(best, cpu, name, run_env, env, acts)
            timed(best, cpu, "bare loop", bare_loop, model, datas, work, steps)
            timed(best, cpu, "bare rollout", bare_rollout, runner, model, datas[:ncpu], work, steps)
        for env in envs.values():
            env.close()
        runner.close()
        rate = {k: N * K / v for k, v in best.items()}  # env-steps/s, autoreset steps included
        bare = {k: rate[k] for k in ("bare loop", "bare rollout")}
        vec_best = max(rate[f"vector/{m}"] for m in modes)
        print(f"{N:>3} {K:>3} | " + " ".join(f"{rate['vector/' + m]:>17.1f}" for m in modes)
              + f" {rate['sync']:>9.1f} {bare['bare loop']:>10.1f} {bare['bare rollout']:>13.1f} | "
              f"{vec_best / bare['bare loop']:>13.2f} {vec_best / bare['bare rollout']:>16.2f}", flush=True)
        cpu_rows.append((N, {k: v / (N * K) * 1e3 for k, v in cpu.items()}))
    print("\nCPU ms per env-step (process time of every thread, best of the repeats; on a loaded machine the "
          "single-thread columns' CPU is their uncontended cost)")
    names = list(cpu_rows[0][1]) if cpu_rows else []
    print(f"{'N':>3} | " + " ".join(f"{n:>17}" for n in names) + f" | {'bare loop / vector/rollout:0':>29}")
    for N, row in cpu_rows:
        ratio = row["bare loop"] / row["vector/rollout:0"] if "vector/rollout:0" in row else float("nan")
        print(f"{N:>3} | " + " ".join(f"{row[n]:>17.3f}" for n in names) + f" | {ratio:>29.2f}")
    print(f"load average at end: {load_average()}")
    print("bare columns: the same N·K env-steps' MuJoCo work alone (an autoreset step has none); "
          "ratios: the fastest vector mode's time against theirs")


if __name__ == "__main__":
    main()
