"""``maacc-mj sweep``: scenarios × controllers × seeds on a process pool."""
from __future__ import annotations

import argparse
from pathlib import Path

from . import parse_overrides

NAME = "sweep"
HELP = "run scenarios × controllers × seeds on a process pool and tabulate the headline metrics"
ORDER = 40


def _seeds(text: str) -> list[int]:
    out: list[int] = []
    for part in text.split(","):
        a, sep, b = part.partition("-")
        out += list(range(int(a), int(b) + 1)) if sep else [int(a)]
    return out


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("scenarios", nargs="+", help="scenario files or bundled names")
    p.add_argument("--controllers", default=None, help="comma-separated (default: each scenario's own)")
    p.add_argument("--seeds", default="0", help="e.g. 0-4 or 0,3,7 (default 0)")
    p.add_argument("--workers", type=int, default=None, help="processes (default: one per core)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a scenario key in every run (repeatable)")
    p.add_argument("--out", default="runs/sweep", help="folder for the runs and sweep.md/.csv")
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def main(args: argparse.Namespace) -> int:
    import sys

    from ..outputs import atomic_write, table_csv, table_markdown
    from ..scenario import load_scenario
    from ..sweep import grid, sweep, table

    overrides = parse_overrides(args.overrides)
    for sc in args.scenarios:  # validate every scenario before starting any run
        load_scenario(sc, overrides)
    ctrls = args.controllers.split(",") if args.controllers else [None]
    specs = grid(args.scenarios, ctrls, _seeds(args.seeds), overrides, args.out)
    summaries = sweep(specs, args.workers, progress=not args.quiet and sys.stderr.isatty())
    rows = table(summaries)
    out = Path(args.out)
    atomic_write(out / "sweep.md", lambda fh: fh.write(table_markdown(rows)))
    atomic_write(out / "sweep.csv", lambda fh: fh.write(table_csv(rows)))
    print(table_markdown(rows), end="")
    print(f"  {len(rows)} runs in {out}/ (sweep.md, sweep.csv)")
    return 0
