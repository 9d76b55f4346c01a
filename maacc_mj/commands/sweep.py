"""``maacc-mj sweep``: scenarios × controllers × parameter grid × seeds on a process pool or
a Ray cluster, resumable, with per-run and per-cell tables and figures (docs/sweeps.md)."""
from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path
from typing import Any

from . import add_act_timeout_argument, integer_at_least, parse_overrides

NAME = "sweep"
HELP = "run scenarios × controllers × parameter grid × seeds on a process pool or Ray, with statistics"
DESCRIPTION = """\
Run every combination of scenarios, controllers, swept parameters (--grid, Cartesian product)
and seeds, on this machine's cores (--backend process, the default), in this process (serial)
or on a Ray cluster (--backend ray [--address auto|HOST:PORT]). Each run writes its own folder
under --out; the sweep writes sweep.csv/.md (one row per run), summary.csv/.md (per cell: mean,
std, 95 % t interval over seeds, n, failures) and figures/. A failed run is a row with its
error; the sweep finishes the others and exits 1. --resume skips runs already complete.

example:
  maacc-mj sweep thesis_one_target_lossy_comms --controllers lloyd,cortes --seeds 0-7 \\
      --grid comms.drop=0.1,0.3,0.5 --set sim.duration=60 --out runs/drops
"""
ORDER = 40


def _positive_float(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive number, got {text!r}") from None
    if not v > 0 or v == float("inf"):
        raise argparse.ArgumentTypeError(f"must be a positive number, got {text}")
    return v


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.formatter_class = argparse.RawDescriptionHelpFormatter
    p.add_argument("scenarios", nargs="*", help="scenario files or bundled names (or name them in --file)")
    p.add_argument("--file", metavar="SWEEP.toml", help="a sweep file naming scenarios, controllers, seeds, "
                   "[set] and [grid] (options given here replace or extend it)")
    p.add_argument("--controllers", default=None, help="comma-separated (default: each scenario's own)")
    p.add_argument("--seeds", default=None, help="e.g. 0-19 or 0,3,7 (default 0)")
    p.add_argument("--grid", action="append", default=[], metavar="KEY=V1,V2,...",
                   help="sweep a scenario key over TOML values, e.g. --grid controller.kp=0.25,0.5,1,2 "
                        "(repeatable: the Cartesian product)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a scenario key in every run (repeatable)")
    p.add_argument("--backend", choices=("serial", "process", "ray"), default=None,
                   help="where runs go (default: process; ray when --address is given)")
    p.add_argument("--workers", type=integer_at_least(1), default=None,
                   help="processes (process back-end) or CPUs of a local Ray instance (default: all cores)")
    p.add_argument("--address", default=None, metavar="auto|HOST:PORT",
                   help="join a running Ray cluster (ray start --head); without it a local instance is started")
    p.add_argument("--cpus-per-run", type=_positive_float, default=None, help="CPUs each Ray task requests (default 1)")
    p.add_argument("--max-retries", type=integer_at_least(0), default=None,
                   help="retries of a run whose worker died (default 3)")
    p.add_argument("--runtime-env", default=None, metavar="FILE|JSON",
                   help="Ray runtime environment for the workers: a .json/.yaml file or inline JSON, e.g. "
                        "'{\"working_dir\": \".\"}' or '{\"py_modules\": [\"my_pkg\"]}' (ship plug-in controllers)")
    p.add_argument("--allow-mixed-versions", action="store_true",
                   help="run on Ray nodes whose maacc-mj/MuJoCo/NumPy/SciPy/Python versions differ from this "
                        "machine's (warned; refused otherwise)")
    add_act_timeout_argument(p)
    p.add_argument("--run-timeout", type=_positive_float, default=None, metavar="SECONDS",
                   help="wall-time limit of each run: a run past it is a failed row (RunTimeout), the sweep goes on")
    p.add_argument("--progress-every", type=float, default=None, metavar="SECONDS",
                   help="off a terminal (nohup, CI, ray job submit): a progress line this often (default 30; 0: none)")
    p.add_argument("--force", action="store_true",
                   help="with --resume: go on although the plan changed (--set values, inputs of runs), "
                        "replacing the runs it changes")
    p.add_argument("--out", default=None, help="results root (default runs/sweep)")
    p.add_argument("--resume", action="store_true", help="keep runs already complete under --out, run the rest")
    p.add_argument("--overwrite", action="store_true", help="rerun every run even if --out holds results")
    p.add_argument("--max-runs", type=integer_at_least(1), default=None,
                   help="refuse larger sweeps (default 10000)")
    p.add_argument("--allow-code", action="store_true",
                   help="trust the sweep file and the scenario files to name code (module:Class "
                        "controllers or values); code you give on the command line needs no trust")
    p.add_argument("--no-figures", action="store_true", help="skip figures/")
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def _plan(args: argparse.Namespace) -> dict[str, Any]:
    """Merge the sweep file and the options; validate everything that needs no simulation."""
    from ..schema import ScenarioError
    from ..sweep.spec import DEFAULT_MAX_RUNS, check_size, n_seeds, parse_grid, seed_ranges
    from ..sweep.sweepfile import SweepFile, load_sweep_file

    sf = load_sweep_file(args.file, allow_code=args.allow_code) if args.file else SweepFile("<command line>")
    scenarios = list(args.scenarios) or sf.scenarios
    if not scenarios:
        raise ScenarioError("<command line>", "scenarios", "name at least one scenario (or a --file that does)")
    controllers: list[str | None] = ([c.strip() for c in args.controllers.split(",")] if args.controllers
                                     else (list(sf.controllers) if sf.controllers else [None]))
    if any(c == "" for c in controllers):
        raise ScenarioError("<command line>", "--controllers", f"an empty name in {args.controllers!r}")
    seeds = seed_ranges(args.seeds) if args.seeds is not None else (sf.seeds or [range(0, 1)])
    overrides = {**sf.overrides, **parse_overrides(args.overrides)}
    axes = {**sf.grid, **parse_grid(args.grid)}
    for k in axes:
        overrides.pop(k, None)  # a swept key is not also fixed
    ex = dict(sf.execution)
    for opt, key in (("backend", "backend"), ("workers", "workers"), ("address", "address"),
                     ("cpus_per_run", "cpus_per_run"), ("max_retries", "max_retries"),
                     ("act_timeout", "act_timeout"), ("run_timeout", "run_timeout")):
        if getattr(args, opt) is not None:
            ex[key] = getattr(args, opt)
    backend = ex.get("backend") or ("ray" if ex.get("address") else "process")
    if ex.get("address") and backend != "ray":
        raise ScenarioError("<command line>", "--address",
                            f"joins a Ray cluster; it needs --backend ray, not {backend}")
    if ex.get("act_timeout") is not None:
        from ..guards import MAX_ACT_TIMEOUT

        if not 0 <= ex["act_timeout"] <= MAX_ACT_TIMEOUT:  # the runs' own range (runner.act_time_limit)
            raise ScenarioError("<command line>", "--act-timeout",
                                f"must be a number of seconds in [0, {MAX_ACT_TIMEOUT:g}] (0: no limit), "
                                f"got {ex['act_timeout']}")
    if getattr(args, "runtime_env", None):
        from ..sweep.ray_backend import load_runtime_env

        try:
            ex["runtime_env"] = load_runtime_env(args.runtime_env)
        except ValueError as e:
            raise ScenarioError("<command line>", "--runtime-env", str(e).removeprefix("--runtime-env: ")) from None
    if ex.get("runtime_env") and backend != "ray":
        raise ScenarioError("<command line>", "--runtime-env", f"is for Ray workers; it needs --backend ray, "
                            f"not {backend}")
    max_runs = args.max_runs or DEFAULT_MAX_RUNS
    check_size(len(scenarios), len(controllers), axes, n_seeds(seeds), max_runs)
    out = args.out or sf.out or "runs/sweep"
    return {"scenarios": scenarios, "controllers": controllers, "seeds": seeds, "overrides": overrides,
            "axes": axes, "backend": backend, "execution": ex, "out": Path(out)}


def _check_out(out: Path, resume: bool, overwrite: bool) -> None:
    from ..schema import ScenarioError
    from ..sweep.report import MANIFEST

    if out.exists() and not out.is_dir():
        raise ScenarioError("<command line>", "--out", f"{out} exists and is not a folder")
    for parent in out.parents:
        if parent.exists():
            if not parent.is_dir():
                raise ScenarioError("<command line>", "--out", f"{parent} is a file, not a folder")
            break
    if out.is_dir():  # the sweep's own files must be writable files, checked before any run
        for name in (MANIFEST, "sweep.csv", "sweep.md", "summary.csv", "summary.md"):
            if (out / name).is_dir():
                raise ScenarioError("<command line>", "--out", f"{out / name} is a folder; the sweep writes its "
                                    f"table there (move it away or choose another --out)")
        if (out / "figures").exists() and not (out / "figures").is_dir():
            raise ScenarioError("<command line>", "--out", f"{out / 'figures'} is a file; the sweep writes its "
                                "figures into that folder")
    if out.is_dir() and not (resume or overwrite):
        held = (out / MANIFEST).exists() or any((d / "summary.json").exists() for d in out.iterdir() if d.is_dir())
        if held:
            raise ScenarioError("<command line>", "--out", f"{out} already holds a sweep; pass --resume to keep "
                                "its finished runs and run the rest, --overwrite to run everything again, or "
                                "choose another --out")


def check_controllers(tasks, axes, parallel: int = 1) -> None:
    """Before anything runs: every controller exists and accepts its parameters (built as the
    runner builds it), every distinct scenario fits in memory (:func:`maacc_mj.budget.check`),
    also with ``parallel`` runs of it at once on this machine, and a swept ``controller.*`` key
    is a parameter of every controller (else it would silently not be swept for that one)."""
    from .. import budget
    from ..controllers.base import _keyword_names
    from ..controllers.base import resolve_controller as controller_class
    from ..runner import resolve_controller
    from ..scenario import parse_scenario
    from ..schema import ScenarioError

    swept = [k.split(".", 1)[1] for k in axes if k.startswith("controller.") and k != "controller.name"]
    for name in dict.fromkeys(t.controller for t in tasks):
        accepted = _keyword_names(controller_class(name))
        missing = [k for k in swept if accepted is not None and k not in accepted]
        if missing:
            raise ScenarioError("<command line>", f"--grid controller.{missing[0]}",
                                f"controller {name!r} does not take {missing[0]!r} (it takes "
                                f"{', '.join(sorted(accepted or ())) or 'nothing'}), so it would not be swept; "
                                "sweep it without that controller")
    seen: set[str] = set()
    checked: set[str] = set()
    for t in tasks:
        key = repr((t.controller, t.raw.get("controller")))
        scen = repr(t.raw)
        if key in seen and scen in checked:
            continue
        sc = parse_scenario(t.raw, t.source)
        if key not in seen:
            seen.add(key)
            resolve_controller(sc, t.controller)
        if scen not in checked:
            checked.add(scen)
            est = budget.check(sc)
            limit, why = budget.memory_limit(sc)
            if parallel > 1 and limit is not None and est.total_bytes * parallel > limit:
                raise ScenarioError(t.source, "--workers", f"{parallel} runs at once would need about "
                                    f"{est.total_bytes * parallel / 1e9:.1f} GB of memory ({est.total_bytes / 1e9:.2f} "
                                    f"GB each), more than the limit of {limit / 1e9:.1f} GB ({why}); use fewer "
                                    "--workers")


#: built-in laws that do not use the seed: their runs of a scenario without random elements
#: are identical for every seed (the learners' exploration and plug-ins' ``context.rng`` may)
SEEDLESS = frozenset({"lloyd", "energy_efficient", "cortes", "tvd_c", "tvd_d1"})


def warn_idle_seeds(tasks) -> list[str]:
    """Warn (stderr) for every scenario swept over several seeds that has no random elements
    (:func:`maacc_mj.effects.random_elements`) with a law that ignores the seed: those runs are
    identical replicates and their intervals have zero width. Returns the messages."""
    import json

    from ..effects import random_elements
    from ..scenario import parse_scenario

    cells: dict[tuple[str, str, str], set[int]] = {}
    raws: dict[str, Any] = {}
    for t in tasks:
        key = json.dumps(t.raw, sort_keys=True, default=str)
        cells.setdefault((t.scenario, t.controller, key), set()).add(t.seed)
        raws[key] = t.raw
    idle: dict[str, set[str]] = {}
    for (sname, cname, key), ss in cells.items():
        if len(ss) > 1 and cname in SEEDLESS and not random_elements(parse_scenario(raws[key], sname)):
            idle.setdefault(sname, set()).add(cname)
    msgs = []
    for sname, cnames in idle.items():
        msgs.append(f"maacc-mj sweep: warning: {sname} has no random elements (no comms drops or random "
                    f"latency, localization noise or tracking) and {', '.join(sorted(cnames))} ignore the seed: "
                    f"their seeds are identical replicates (zero-width intervals). Sweep a parameter "
                    f"(--grid) or add noise (docs/faults.md) for the seeds to matter.")
    for m in msgs:
        print(m, file=sys.stderr)
    return msgs


def main(args: argparse.Namespace) -> int:
    from ..schema import ScenarioError
    from ..sweep import report
    from ..sweep.execute import sweep
    from ..sweep.ray_backend import BackendUnavailable, PreflightError
    from ..sweep.spec import expand_seeds, grid, resolve

    if args.resume and args.overwrite:
        raise ScenarioError("<command line>", "--resume", "and --overwrite exclude each other")
    if args.force and not args.resume:
        raise ScenarioError("<command line>", "--force", "goes with --resume (a changed plan resumed anyway)")
    plan = _plan(args)
    out: Path = plan["out"]
    _check_out(out, args.resume, args.overwrite)
    specs = grid(plan["scenarios"], plan["controllers"], expand_seeds(plan["seeds"]), plan["overrides"],
                 params=plan["axes"])
    tasks = resolve(specs, out, trust_code=args.allow_code)  # every scenario and override validated first
    if args.resume and not args.force:
        old = report.read_manifest(out)
        changes = report.plan_changes(old, tasks, plan["overrides"]) if old else []
        if changes:
            raise ScenarioError("<command line>", "--resume", f"the sweep in {out} was planned differently, so "
                                "resuming would replace its runs: " + "; ".join(changes) + ". Pass --force to "
                                "resume anyway, or choose another --out")
    ex = plan["execution"]
    address = ex.get("address") or (os.environ.get("RAY_ADDRESS") if plan["backend"] == "ray" else None)
    local = plan["backend"] == "process" or (plan["backend"] == "ray" and not address)
    parallel = (ex.get("workers") or os.cpu_count() or 1) if local else 1
    check_controllers(tasks, plan["axes"], parallel)
    warn_idle_seeds(tasks)
    backend: Any = plan["backend"]
    show = not args.quiet and sys.stderr.isatty()
    say = _printer(show)
    if backend == "ray":  # reach the cluster (or start the local instance) before writing anything
        from ..sweep.ray_backend import RayExecutor

        try:
            backend = RayExecutor(address, workers=ex.get("workers"), cpus_per_run=ex.get("cpus_per_run", 1.0),
                                  max_retries=ex.get("max_retries", 3), runtime_env=ex.get("runtime_env"))
        except BackendUnavailable as exc:
            print(f"maacc-mj: error: {exc}", file=sys.stderr)
            return 2
        try:  # a local instance runs this Python with this environment: only a cluster needs checking
            backend.check_fit()
            if address:
                backend.preflight(list(dict.fromkeys(t.controller for t in tasks)),
                                  allow_mixed_versions=args.allow_mixed_versions,
                                  warn=lambda m: say(f"maacc-mj: warning: {m}"))
        except PreflightError as exc:
            backend.shutdown(wait=False, cancel_futures=True)
            print(f"maacc-mj: error: {exc}", file=sys.stderr)
            return 2
    out.mkdir(parents=True, exist_ok=True)
    cmd = ["maacc-mj", *sys.argv[1:]] if sys.argv and Path(sys.argv[0]).name in ("maacc-mj", "cli.py") else None
    report.write_manifest(out, tasks, cmd, plan["overrides"])

    every = 30.0 if args.progress_every is None else args.progress_every
    every = None if args.quiet or not every or every <= 0 else every

    def on_outcome(o) -> None:
        if o.failed:
            say(f"maacc-mj sweep: run {o.task.label} failed: {(o.error or '').splitlines()[0] if o.error else ''}")

    try:
        result = sweep(tasks, backend, workers=ex.get("workers"), resume=args.resume,
                       max_retries=ex.get("max_retries", 3), progress=show, on_outcome=on_outcome,
                       act_timeout=ex.get("act_timeout"), run_timeout=ex.get("run_timeout"),
                       progress_every=every)
    finally:
        if not isinstance(backend, str):
            backend.shutdown(wait=False, cancel_futures=True)
    records = report.records_of(result.outcomes)
    written = report.write_outputs(out, records, figures=not args.no_figures)
    return _finish(result, out, written, records)


def _printer(bar: bool):
    if bar:
        from tqdm import tqdm

        return lambda msg: tqdm.write(msg, file=sys.stderr)
    return lambda msg: print(msg, file=sys.stderr)


def _finish(result, out: Path, written, records) -> int:
    c = result.counts
    total = len(result.outcomes)
    cells = len({(r["scenario"], r["controller"], repr(r["params"])) for r in records})
    if cells <= 40:
        print((out / "summary.md").read_text(), end="")
    parts = [f"{c.get('ok', 0)} ran", f"{c.get('resumed', 0)} already complete" if c.get("resumed") else "",
             f"{c.get('failed', 0)} failed" if c.get("failed") else "",
             f"{c.get('not run', 0)} not run" if c.get("not run") else ""]
    print(f"  {total} runs in {cells} cells ({', '.join(p for p in parts if p)}) in {result.wall_time:.1f} s; "
          f"results in {out}/ (sweep.csv, summary.csv, summary.md"
          f"{', figures/' if any('figures' in str(p) for p in written) else ''})")
    if result.failures:
        print(f"maacc-mj sweep: {len(result.failures)} run(s) failed (errors in sweep.csv and each run's "
              "failed.json):", file=sys.stderr)
        for o in result.failures[:20]:
            print(f"  {o.task.label}: {(o.error or '').splitlines()[0] if o.error else ''}", file=sys.stderr)
        if len(result.failures) > 20:
            print(f"  … and {len(result.failures) - 20} more", file=sys.stderr)
    if result.interrupted:
        print(f"maacc-mj sweep: interrupted; {c.get('ok', 0) + c.get('resumed', 0)} of {total} runs are complete. "
              f"Run the same command with --resume to run the rest.", file=sys.stderr)
        return 130
    return 1 if result.failures else 0
