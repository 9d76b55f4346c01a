"""``maacc-mj compare SCENARIO --controllers a,b,c``: several controllers under the same conditions.

Each controller runs on the same scenario, seed and ``--set`` overrides, into its own subfolder
``OUT/<controller>/`` (with the learner tables for learners); then ``OUT/energy_table.md/.csv``
(team energy with percent differences, like the thesis's Table 4.5) and, when
``maacc_mj.render.plots`` provides them, ``OUT/compare.png`` (overlay, like Fig. 4.8) and
``OUT/energy_bars.png`` (like Fig. 4.13).
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from . import add_act_timeout_argument, add_scenario_arguments, parse_overrides

NAME = "compare"
HELP = "run several controllers under the same conditions and tabulate their energies"
ORDER = 20


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("scenario", help="a scenario file, or the name of a bundled one")
    p.add_argument("--controllers", default="maacc_pi,maacc_nn,cortes",
                   help="comma-separated registered names or module:Class (default: maacc_pi,maacc_nn,cortes)")
    p.add_argument("--out", default=None, help="results folder (default: runs/compare-<scenario>-s<seed>)")
    p.add_argument("--no-figures", action="store_true", help="skip the figures")
    add_scenario_arguments(p)
    add_act_timeout_argument(p)


def figures(out: Path, run_dirs: list[Path], labels: list[str], summaries: list[dict]) -> list[Path]:
    """Overlay and energy bars via maacc_mj.render.plots, if available (else [] and a note)."""
    try:
        from ..render import plots
    except Exception as exc:  # pragma: no cover - depends on the other module
        print(f"  (figures: maacc_mj.render.plots not available: {exc})", file=sys.stderr)
        return []
    written = []
    if hasattr(plots, "plot_compare"):
        try:
            written.append(plots.plot_compare(run_dirs, out / "compare.png", labels=labels))
        except Exception as exc:  # pragma: no cover
            print(f"  (compare figure failed: {exc})", file=sys.stderr)
    if hasattr(plots, "plot_energy_bars"):
        try:
            table = {lab: s["agent_energy"] for lab, s in zip(labels, summaries)}
            written.append(plots.plot_energy_bars(table, out / "energy_bars.png"))
        except Exception as exc:  # pragma: no cover
            print(f"  (energy bars failed: {exc})", file=sys.stderr)
    return [Path(p) for p in written if p]


def main(args: argparse.Namespace) -> int:
    from ..controllers.base import accepted_params, make_controller
    from ..outputs import check_out_dir, safe_component, staged_folder
    from ..reports import write_energy_table
    from ..runner import run
    from ..scenario import load_scenario

    overrides = parse_overrides(args.overrides)
    scenario = load_scenario(args.scenario, overrides)
    seed = scenario.sim.seed if args.seed is None else args.seed
    names = [c.strip() for c in args.controllers.split(",") if c.strip()]
    if not names:
        print("compare: --controllers is empty", file=sys.stderr)
        return 2
    out = Path(args.out) if args.out else Path("runs") / safe_component(f"compare-{scenario.name}-s{seed}")
    explicit = {k.split(".", 1)[1]: v for k, v in overrides.items()
                if k.startswith("controller.") and k != "controller.name"}
    # every controller found and constructible, and the folder writable, before anything runs
    plan = []
    for name in names:
        # shared scenario parameters the controller accepts + explicit --set controller.* it accepts
        params = accepted_params(name, explicit)
        shared = dict(scenario.controller.params)  # as runner.run combines them
        make_controller(name, {**(shared if name == scenario.controller.name else accepted_params(name, shared)),
                               **params})
        plan.append((name, safe_component(name.replace(":", ".")), params))
    check_out_dir(out)
    runs, subs = [], []
    with staged_folder(out) as stage:  # the whole comparison is replaced at once
        for name, folder, params in plan:
            sub = stage / folder
            r = run(scenario, name, params=params, seed=seed, out_dir=sub,
                    progress=False if args.quiet else None, act_timeout=args.act_timeout)
            tables = sorted(p.name for p in sub.glob("learner_table.*"))
            s = r.summary
            print(f"{name}: team energy {s['team_energy']:.4f} m²/s, final max error {s['final_max_error']:.2e} m, "
                  f"{r.wall_time:.2f} s wall" + (f"; wrote {', '.join(tables)}" if tables else ""))
            runs.append((name, s))
            subs.append(sub)
        written = write_energy_table(stage, runs, title=f"Team energy — {scenario.name}")
        if not args.no_figures:
            written += figures(stage, subs, names, [s for _, s in runs])
        written = [Path(p).relative_to(stage) for p in written]
    for p in written:
        print(f"  wrote {out / p}")
    return 0
