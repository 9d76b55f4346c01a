"""Wall time of each thesis scenario per controller (no video, no figures), against the bare
MuJoCo stepping of the same model (the floor: mj_step alone, no partition, no controller);
and the whole ``maacc-mj run`` command against a bare process stepping the same model.

    python benchmarks/bench_runs.py [--repeat 3] [--controllers lloyd,cortes,...] [--sections runs,command]

``command`` section: fresh processes, best of ``--repeat``, alternated so that the machine's load
hits them alike: the bare process (``import mujoco``, load the scenario's compiled model from
its XML, 30 000 ``mj_step``), then ``maacc-mj run thesis_one_target_linear`` without figures,
with figures (drawn in background processes: the default) and with the figures drawn in the
same process after the run (the previous behaviour); each with its ratio to the bare process.
The processes run with Python's bytecode cache on (in a temporary folder), as an installed
package would, whatever ``PYTHONDONTWRITEBYTECODE`` says; ``--baseline`` adds the same commands
on another source tree.

``figures`` section: CPU of each figure of ``thesis_one_target_linear``'s run folder as
``maacc-mj run`` draws it — in a process forked from one that has imported the figures module
(from scratch), and forked from one that has prepared them (``PreparedFigures``: axes,
labels and ticks built and drawn while the simulation runs), with what preparing costs; best
of ``--repeat`` forks, on this tree and on ``--baseline``'s (which may predate the preparing).
"""
from __future__ import annotations

import argparse
import resource
import sys
import time
from pathlib import Path

import mujoco
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _machine import load_average, machine  # noqa: E402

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


BARE = """
import sys, mujoco
m = mujoco.MjModel.from_xml_path(sys.argv[1])
d = mujoco.MjData(m)
d.ctrl[:] = 0.01
for _ in range(int(sys.argv[2])):
    mujoco.mj_step(m, d)
"""
INLINE_FIGURES = """
import sys
from maacc_mj.cli import main
main(["run", "thesis_one_target_linear", "--out", sys.argv[1], "--quiet", "--no-figures"])
from maacc_mj.render.plots import plot_run
plot_run(sys.argv[1])
"""


FIGURES = r"""
import os, sys, time
from maacc_mj.render import plots
from maacc_mj.outputs import load_run
from maacc_mj.scenario import scenario_from_summary
run_dir, repeat = sys.argv[1], int(sys.argv[2])
summary, metrics = load_run(run_dir)

def cpu_in_child(fn):
    r, w = os.pipe()
    pid = os.fork()
    if pid == 0:
        os.close(r)
        t0 = time.process_time()
        fn()
        os.write(w, repr(time.process_time() - t0).encode())
        os._exit(0)
    os.close(w)
    out = os.read(r, 64)
    os.close(r)
    os.waitpid(pid, 0)
    return float(out)

def best(fn):
    return min(cpu_in_child(fn) for _ in range(repeat))

def draw(name, prepared=None):
    kw = {"prepared": prepared} if prepared is not None else {}
    return lambda: plots.plot_run(run_dir, run=(summary, metrics), names=[name], **kw)

names = plots.run_figures(metrics)
for name in names:
    print(f"scratch {name} {best(draw(name)):.4f}")
if hasattr(plots, "PreparedFigures"):
    source = {k: summary[k] for k in ("scenario_file", "scenario_definition")}

    def prepare():
        p = plots.PreparedFigures()
        p.prepare_coverage(float(source["scenario_definition"]["sim"]["duration"]))
        p.prepare_snapshots(scenario_from_summary(source), source)
        return p

    print(f"prepare all {best(prepare):.4f}")
    prepared = prepare()
    for name in names:
        print(f"prepared {name} {best(draw(name, prepared)):.4f}")
"""


def figures_table(repeat: int, baseline: str | None = None) -> None:
    import os
    import subprocess
    import tempfile

    tmp = Path(tempfile.mkdtemp(prefix="bench_figures_"))
    py = sys.executable
    subprocess.run([py, "-m", "maacc_mj.cli", "run", "thesis_one_target_linear", "--quiet", "--no-figures",
                    "--out", str(tmp / "run")], check=True, capture_output=True, cwd=tmp)
    trees = {"this tree": None, **({"baseline": {**os.environ, "PYTHONPATH": baseline}} if baseline else {})}
    rows: dict[tuple[str, str, str], float] = {}
    for _ in range(2):  # the trees alternated, each best of ``repeat`` forks
        for label, env in trees.items():
            out = subprocess.run([py, "-c", FIGURES, str(tmp / "run"), str(repeat)], check=True,
                                 capture_output=True, text=True, env=env, cwd=tmp).stdout
            for line in out.splitlines():
                kind, name, cpu = line.split()
                key = (label, kind, name)
                rows[key] = min(rows.get(key, float("inf")), float(cpu))
    print(f"\nCPU (s) of each figure of thesis_one_target_linear's run in a forked process, best of "
          f"{repeat} forks × 2 (load average {load_average()}):\n")
    print("| tree | figure | from scratch | preparing | into the prepared part |")
    print("|---|---|---:|---:|---:|")
    for label in trees:
        names = [n for (lab, kind, n) in rows if lab == label and kind == "scratch"]
        for n in names:
            prep = rows.get((label, "prepare", "all"))
            into = rows.get((label, "prepared", n))
            print(f"| {label} | {n} | {rows[(label, 'scratch', n)]:.3f} | "
                  f"{'—' if prep is None else f'{prep:.3f} (both)'} | {'—' if into is None else f'{into:.3f}'} |")


def command_table(repeat: int, baseline: str | None = None) -> None:
    import subprocess
    import tempfile

    name = "thesis_one_target_linear"
    sc = load_scenario(name)
    steps = int(round(sc.sim.duration / sc.sim.physics_step))
    tmp = Path(tempfile.mkdtemp(prefix="bench_runs_"))
    xml = tmp / "model.xml"
    xml.write_text(World(sc).spec.to_xml())
    py = sys.executable
    cases = {
        "bare process: import mujoco, load the model, 30 000 mj_step": [py, "-c", BARE, str(xml), str(steps)],
        f"maacc-mj run {name} --no-figures": [py, "-m", "maacc_mj.cli", "run", name, "--quiet", "--no-figures",
                                               "--out", str(tmp / "a")],
        f"maacc-mj run {name} (figures in background processes)": [py, "-m", "maacc_mj.cli", "run", name,
                                                                    "--quiet", "--out", str(tmp / "b")],
        f"maacc-mj run {name}, then the figures in the same process": [py, "-c", INLINE_FIGURES, str(tmp / "c")],
    }
    import os

    # bytecode cached, as for an installed package: with PYTHONDONTWRITEBYTECODE set, every
    # process would compile the package's sources again (≈ 0.13 s); the cache goes to a
    # temporary folder, not into the source trees, and a first untimed round fills it
    cached = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
    cached["PYTHONPYCACHEPREFIX"] = str(tmp / "pycache")
    envs: dict[str, dict[str, str]] = {k: cached for k in cases}
    if baseline:  # the same commands on another source tree (e.g. before a change), interleaved
        env = {**cached, "PYTHONPATH": baseline}
        for label, cmd in list(cases.items())[1:]:
            cases[f"{label} [baseline]"] = cmd
            envs[f"{label} [baseline]"] = env
    best = {k: float("inf") for k in cases}
    cpu = {k: float("inf") for k in cases}
    for label, cmd in cases.items():  # untimed: fills the bytecode cache
        subprocess.run(cmd, check=True, capture_output=True, env=envs[label], cwd=tmp)
    for _ in range(repeat):
        for label, cmd in cases.items():
            r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
            t0 = time.perf_counter()
            # cwd: not the source tree (``-m`` would import maacc_mj from there, not from PYTHONPATH)
            subprocess.run(cmd, check=True, capture_output=True, env=envs[label], cwd=tmp)
            best[label] = min(best[label], time.perf_counter() - t0)
            r1 = resource.getrusage(resource.RUSAGE_CHILDREN)  # the process and all it waited for
            cpu[label] = min(cpu[label], r1.ru_utime + r1.ru_stime - r0.ru_utime - r0.ru_stime)
    bare, bare_cpu = next(iter(best.values())), next(iter(cpu.values()))
    print(f"\nThe run command against a bare MuJoCo process ({sc.sim.duration:.0f} s simulated, {steps} physics "
          f"steps), fresh processes, best of {repeat}; CPU = user + system of the process and its children:\n")
    print("| process | wall (s) | wall ratio to bare | CPU (s) | CPU ratio to bare |")
    print("|---|---:|---:|---:|---:|")
    for label, t in best.items():
        print(f"| {label} | {t:.2f} | {t / bare:.2f} | {cpu[label]:.2f} | {cpu[label] / bare_cpu:.2f} |")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--controllers", default=",".join(CONTROLLERS))
    ap.add_argument("--sections", default="runs,command")
    ap.add_argument("--baseline", default=None, help="a source tree (PYTHONPATH) to time the command of too")
    args = ap.parse_args()
    ctrls = args.controllers.split(",")
    sections = set(args.sections.split(","))
    print(f"Machine: {machine()}\n")
    if "command" in sections:
        command_table(args.repeat, args.baseline)
    if "figures" in sections:
        figures_table(args.repeat, args.baseline)
    if "runs" not in sections:
        return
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
