"""``sweep.toml``: a study as a file — the same things the ``maacc-mj sweep`` options name.

.. code-block:: toml

    scenarios = ["thesis_one_target_linear", "harbour.toml"]  # files relative to this file, or bundled
    controllers = ["lloyd", "cortes"]        # registered names only (see below)
    seeds = "0-19"                           # or [0, 3, 7]
    out = "runs/gain-study"                  # relative to this file
    backend = "process"                      # serial | process | ray; also workers, address,
                                             # cpus_per_run, max_retries, act_timeout, run_timeout
    [set]                                    # fixed overrides, dotted keys or nested tables
    "sim.duration" = 60.0
    [grid]                                   # swept keys: every combination of these values
    "controller.kp" = [0.25, 0.5, 1, 2]

Every problem is a :class:`~maacc_mj.schema.ScenarioError` naming the file and the key. A sweep
file is data: it may name only registered controllers (entry points) and no ``module:attr``
anywhere, unless the user opts in on the command line (``--allow-code``); code named on the
command line itself (``--controllers my_pkg.ctrl:MyController``) is the user's own statement.
"""
from __future__ import annotations

import re
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..schema import ScenarioError, TableReader, read_toml_file
from .spec import seed_ranges

TOP_KEYS = ("scenarios", "controllers", "seeds", "out", "set", "grid", "backend", "workers", "address",
            "cpus_per_run", "max_retries", "runtime_env", "act_timeout", "run_timeout")
_CODE = re.compile(r"^\s*[A-Za-z_][\w.]*\s*:\s*[A-Za-z_][\w.]*\s*$")


@dataclass
class SweepFile:
    """A parsed sweep file (paths already resolved against the file's folder)."""

    source: str
    scenarios: list[str] = field(default_factory=list)
    controllers: list[str] | None = None
    seeds: list[range] | None = None
    out: str | None = None
    overrides: dict[str, Any] = field(default_factory=dict)
    grid: dict[str, list[Any]] = field(default_factory=dict)
    execution: dict[str, Any] = field(default_factory=dict)


def looks_like_code(value: Any) -> bool:
    """A ``module:attr`` reference (what a file must not name without the user's consent)."""
    return isinstance(value, str) and bool(_CODE.match(value))


def load_sweep_file(path: str | Path, *, allow_code: bool = False) -> SweepFile:
    source = str(path)
    p = Path(path)
    raw = read_toml_file(p, source, kind="sweep", missing="no such sweep file")
    return parse_sweep(raw, source, base=p.parent, allow_code=allow_code)


def parse_sweep(raw: Mapping[str, Any], source: str = "<sweep>", *, base: Path | None = None,
                allow_code: bool = False) -> SweepFile:
    r = TableReader(source, "", raw)
    r.check_keys(TOP_KEYS)
    base = base or Path(".")
    sf = SweepFile(source)
    sf.scenarios = [_scenario_path(s, base) for s in _strings(r, "scenarios")]
    if r.has("controllers"):
        sf.controllers = _strings(r, "controllers")
        for i, c in enumerate(sf.controllers):
            if ":" in c and not allow_code:
                raise r.err(f"controllers[{i}]", f"{c!r} names code (module:Class); a sweep file may name "
                            "only registered controllers (see `maacc-mj list`). Give it with --controllers on "
                            "the command line, or pass --allow-code to trust this file")
    if r.has("seeds"):
        sf.seeds = _seeds(r)
    if r.has("out"):
        out = r.string("out")
        if not out.strip():
            raise r.err("out", "is empty")
        sf.out = str(base / out) if not Path(out).is_absolute() else out
    sf.overrides = _flat(r, "set")
    sf.grid = {}
    for k, v in _flat(r, "grid").items():
        if not isinstance(v, list) or not v:
            raise ScenarioError(source, f"grid.{k}", f"must be a non-empty array of values, got {v!r}")
        if len({repr(x) for x in v}) != len(v):
            raise ScenarioError(source, f"grid.{k}", f"a value is repeated in {v!r}")
        sf.grid[k] = list(v)
    if not allow_code:
        for table, items in (("set", sf.overrides), ("grid", sf.grid)):
            for k, v in items.items():
                for x in (v if table == "grid" else [v]):
                    if looks_like_code(x):
                        raise ScenarioError(source, f"{table}.{k}", f"{x!r} names code (module:attr); a sweep "
                                            "file may not, unless you pass --allow-code to trust it")
    if r.has("backend"):
        sf.execution["backend"] = r.string("backend", choices=("serial", "process", "ray"))
    if r.has("workers"):
        sf.execution["workers"] = r.integer("workers", positive=True)
    if r.has("address"):
        sf.execution["address"] = r.string("address")
    if r.has("cpus_per_run"):
        sf.execution["cpus_per_run"] = r.number("cpus_per_run", positive=True)
    if r.has("max_retries"):
        sf.execution["max_retries"] = r.integer("max_retries", nonneg=True)
    if r.has("act_timeout"):  # 0: no limit, as for a run (runner.act_time_limit)
        from ..guards import MAX_ACT_TIMEOUT

        v = r.number("act_timeout", nonneg=True)
        if v is not None and v > MAX_ACT_TIMEOUT:
            raise r.err("act_timeout", f"must be at most {MAX_ACT_TIMEOUT:g} s (0: no limit), got {v:g}")
        sf.execution["act_timeout"] = v
    if r.has("run_timeout"):
        sf.execution["run_timeout"] = r.number("run_timeout", positive=True)
    if r.has("runtime_env"):
        env = r.table["runtime_env"]
        if not isinstance(env, Mapping) or not env:
            raise r.err("runtime_env", "must be a non-empty table (working_dir, py_modules, pip, env_vars, ...)")
        if not allow_code:
            raise r.err("runtime_env", "ships code to the Ray workers and installs packages there; a sweep file "
                        "may not, unless you pass --allow-code to trust it (or give --runtime-env yourself)")
        from .ray_backend import load_runtime_env

        sf.execution["runtime_env"] = load_runtime_env(env, base)
    return sf


def _strings(r: TableReader, k: str) -> list[str]:
    v = r.table.get(k)
    if isinstance(v, str):
        v = [x.strip() for x in v.split(",")]
    if not isinstance(v, list) or not v:
        raise r.err(k, f"must be a non-empty array of strings, got {v!r}")
    for i, x in enumerate(v):
        if not isinstance(x, str) or not x.strip():
            raise r.err(f"{k}[{i}]", f"must be a non-empty string, got {x!r}")
    return [x.strip() for x in v]


def _seeds(r: TableReader) -> list[range]:
    v = r.table["seeds"]
    if isinstance(v, str):
        return seed_ranges(v, r.source, "seeds")
    if isinstance(v, int) and not isinstance(v, bool):
        v = [v]
    if not isinstance(v, list) or not v:
        raise r.err("seeds", f"must be a range string like \"0-19\" or an array of integers, got {v!r}")
    out = []
    for i, s in enumerate(v):
        if isinstance(s, bool) or not isinstance(s, int) or s < 0:
            raise r.err(f"seeds[{i}]", f"must be a non-negative integer, got {s!r}")
        out.append(range(s, s + 1))
    return out


def _flat(r: TableReader, k: str) -> dict[str, Any]:
    """A table of dotted keys (``"sim.duration" = 30``) or nested tables (``[set.sim]``) as dotted keys."""
    if not r.has(k):
        return {}
    t = r.table[k]
    if not isinstance(t, Mapping):
        raise r.err(k, f"must be a table of dotted scenario keys, got {type(t).__name__}")
    out: dict[str, Any] = {}

    def walk(prefix: str, node: Mapping[str, Any]) -> None:
        for key, val in node.items():
            dotted = f"{prefix}.{key}" if prefix else key
            if isinstance(val, Mapping):
                walk(dotted, val)
            else:
                out[dotted] = val

    walk("", t)
    if not out:
        raise r.err(k, "is empty")
    return out


def _scenario_path(s: str, base: Path) -> str:
    """A scenario relative to the sweep file's folder when it is there, else as given (bundled names)."""
    cand = base / s
    if not Path(s).is_absolute() and cand.exists():
        return str(cand)
    return s
