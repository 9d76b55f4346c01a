"""Sweep back-ends against serial: 200 short runs (static_density, Lloyd, 5 s = 5 control steps,
seeds 0-199), each writing its results folder, on the serial, process and Ray back-ends.

Reported per back-end: wall time of the sweep, the sum of the runs' own times inside their
workers (Σ task), the speed-up over serial, and the scheduling overhead per run,

    overhead/run = (wall × slots − Σ task) / runs,

the time a worker slot spends not running a run (start-up, dispatch, moving results back,
writing folders in the driver, the idle tail; for the process back-end also starting the
pool). The Ray instance is started once, timed separately and not included in the wall times.

    python benchmarks/bench_sweep.py [--runs 200] [--duration 5] [--workers 2] [--repeat 3]
                                     [--backends serial,process,ray]

``--cold`` measures what a user of the command line sees instead: each repeat runs
``maacc-mj sweep`` afresh in a new process (default 40 runs), so the Ray figures include
starting the local instance, the pre-flight check and each worker's first run (imports,
first-touch caches); reported with the time of the first run on each worker against the
median run, and how many worker processes served the runs (Ray reuses its workers).

    python benchmarks/bench_sweep.py --cold [--runs 40] [--repeat 2]
"""
from __future__ import annotations

import argparse
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _machine import machine  # noqa: E402

from maacc_mj.sweep import grid, sweep  # noqa: E402
from maacc_mj.sweep.spec import resolve  # noqa: E402


def one(backend: str, tasks, workers: int, out: Path) -> dict:
    executor: object = backend
    if backend == "ray":
        from maacc_mj.sweep.ray_backend import RayExecutor

        executor = RayExecutor()  # joins the instance main() started
    t0 = time.perf_counter()
    res = sweep(tasks, executor, workers=workers)  # type: ignore[arg-type]
    wall = time.perf_counter() - t0
    assert res.ok, [o.error for o in res.outcomes if not o.ok][:3]
    task = sum(o.task_time or 0.0 for o in res.outcomes)
    slots = 1 if backend == "serial" else workers
    size = sum(f.stat().st_size for f in out.rglob("*") if f.is_file()) / len(tasks)
    return {"wall": wall, "task": task, "slots": slots, "overhead": (wall * slots - task) / len(tasks),
            "bytes": size}


def cold(args) -> None:
    import csv
    import statistics
    import subprocess

    print(f"Machine: {machine()}; load average before: {os.getloadavg()[0]:.2f}\n")
    print(f"Fresh `maacc-mj sweep` processes: {args.runs} runs of static_density / lloyd, sim.duration = "
          f"{args.duration:g} s, --workers {args.workers}.\n")
    backends = args.backends.split(",")
    best: dict[str, dict] = {}
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(Path(__file__).resolve().parents[1]),
                                                       os.environ.get("PYTHONPATH", "")]))
    for _ in range(args.repeat):
        for backend in backends:
            tmp = Path(tempfile.mkdtemp(prefix=f"bench-cold-{backend}-"))
            try:
                t0 = time.perf_counter()
                p = subprocess.run([sys.executable, "-m", "maacc_mj.cli", "sweep", "static_density", "--controllers",
                                    "lloyd", "--seeds", f"0-{args.runs - 1}", "--set", f"sim.duration={args.duration}",
                                    "--backend", backend, "--workers", str(args.workers), "--out", str(tmp / "o"),
                                    "--no-figures", "--quiet"], env=env, capture_output=True, text=True)
                wall = time.perf_counter() - t0
                assert p.returncode == 0, p.stderr[-2000:]
                with open(tmp / "o" / "sweep.csv", newline="") as fh:
                    rows = list(csv.DictReader(fh))
            finally:
                shutil.rmtree(tmp, ignore_errors=True)
            times = [float(r["task_time_s"]) for r in rows]
            firsts: dict[str, float] = {}
            for r in sorted(rows, key=lambda r: r["started"]):
                firsts.setdefault(r["pid"], float(r["task_time_s"]))
            r_ = {"wall": wall, "median": statistics.median(times), "first": max(firsts.values()),
                  "workers": len(firsts)}
            if backend not in best or wall < best[backend]["wall"]:
                best[backend] = r_
    print(f"Best of {args.repeat} (back-ends interleaved):\n")
    print("| back-end | whole command (s) | median run (s) | slowest first run of a worker (s) | worker processes |")
    print("|---|---:|---:|---:|---:|")
    for backend in backends:
        r_ = best[backend]
        print(f"| {backend} | {r_['wall']:.1f} | {r_['median']:.2f} | {r_['first']:.2f} | {r_['workers']} |")
    print(f"\nload average after: {os.getloadavg()[0]:.2f}")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--runs", type=int, default=200)
    ap.add_argument("--duration", type=float, default=5.0)
    ap.add_argument("--workers", type=int, default=os.cpu_count() or 2)
    ap.add_argument("--backends", default="serial,process,ray")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--cold", action="store_true", help="fresh `maacc-mj sweep` commands (default 40 runs)")
    args = ap.parse_args()
    if args.cold:
        if args.runs == 200:
            args.runs = 40
        return cold(args)
    print(f"Machine: {machine()}; load average before: {os.getloadavg()[0]:.2f}\n")
    print(f"{args.runs} runs of static_density / lloyd, sim.duration = {args.duration:g} s, "
          f"{args.workers} worker slots; each run writes its folder.\n")
    backends = args.backends.split(",")
    startup = None
    if "ray" in backends:
        import ray

        t0 = time.perf_counter()
        ray.init(num_cpus=args.workers, include_dashboard=False, logging_level="WARNING")
        startup = time.perf_counter() - t0
    best: dict[str, dict] = {}
    try:
        for _ in range(args.repeat):  # back-ends interleaved, so load changes hit them alike
            for backend in backends:
                tmp = Path(tempfile.mkdtemp(prefix=f"bench-sweep-{backend}-"))
                try:
                    specs = grid(["static_density"], ["lloyd"], range(args.runs), {"sim.duration": args.duration})
                    r = one(backend, resolve(specs, tmp), args.workers, tmp)
                finally:
                    shutil.rmtree(tmp, ignore_errors=True)
                if backend not in best or r["wall"] < best[backend]["wall"]:
                    best[backend] = r
    finally:
        if startup is not None:
            import ray

            ray.shutdown()
    print(f"Best of {args.repeat} (back-ends interleaved):\n")
    print("| back-end | wall (s) | Σ task (s) | speed-up vs serial | overhead per run (ms) | notes |")
    print("|---|---:|---:|---:|---:|---|")
    base = best.get("serial", {}).get("wall")
    for backend in backends:
        r = best[backend]
        speed = f"{base / r['wall']:.2f}×" if base else "—"
        notes = f"{r['bytes'] / 1024:.0f} kB written per run"
        if backend == "ray" and startup is not None:
            notes += f"; ray.init {startup:.1f} s (not in wall)"
        if backend == "process":
            notes += "; includes starting the pool"
        print(f"| {backend} | {r['wall']:.1f} | {r['task']:.1f} | {speed} | {1000 * r['overhead']:.0f} | {notes} |")
    print(f"\nload average after: {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
