"""What a sweep runs: run specs, parameter grids, seeds, run identities and folder names.

A :class:`RunSpec` names a run as the user wrote it (a scenario file or bundled name, a
controller, dotted-key overrides, a seed). :func:`resolve` turns specs into :class:`RunTask`
s — the scenario read, overridden and validated once in the driver, carried as plain TOML data
so a worker on another machine needs no scenario file — each with its identity
(:func:`run_identity`) and a unique, portable folder name (:func:`assign_labels`).
"""
from __future__ import annotations

import copy
import hashlib
import itertools
import json
import math
import re
import tomllib
import warnings
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..schema import MaaccWarning, ScenarioError, read_toml_file

#: version of the identity recipe; bump it if :func:`run_identity` ever changes what it hashes
IDENTITY_VERSION = 2  # 2: integral floats hash as integers (kp = 1 and kp = 1.0 are one run)
#: refuse sweeps larger than this unless told otherwise (``--max-runs``)
DEFAULT_MAX_RUNS = 10_000
_MAX_LABEL = 120


@dataclass(frozen=True)
class RunSpec:
    """One run of a sweep as the user states it.

    ``overrides`` are dotted scenario keys applied to the file (``sim.duration``,
    ``controller.kp``); ``params`` are the swept ones among them (the run's cell coordinates,
    shown as columns of the tables). ``out_dir`` fixes the run's folder; otherwise
    :func:`maacc_mj.sweep.sweep` puts it under its results root.
    """

    scenario: str
    controller: str | None = None
    seed: int | None = None
    overrides: Mapping[str, Any] = field(default_factory=dict)
    out_dir: str | None = None
    params: Mapping[str, Any] = field(default_factory=dict)

    @property
    def label(self) -> str:
        """A readable name (not necessarily unique: :func:`assign_labels` makes folder names)."""
        return "-".join([_slug(_scenario_stem(self.scenario)), _slug(self.controller or "default"),
                         *([_params_slug(self.params)] if self.params else []), f"s{self.seed}"])


@dataclass(frozen=True)
class RunTask:
    """A resolved run, picklable and self-contained: what a worker needs and nothing else."""

    label: str
    run_id: str
    source: str            # the scenario as named by the user (for messages)
    scenario: str          # the scenario's column in the tables (its file stem, made unique)
    raw: dict[str, Any]    # the resolved scenario (TOML data after overrides)
    controller: str
    seed: int
    params: dict[str, Any]
    folder: str | None = None
    act_timeout: float | None = None  # execution limits (not part of the identity)
    run_timeout: float | None = None


# --------------------------------------------------------------------------- grids

def grid(scenarios: Sequence[str], controllers: Sequence[str | None] = (None,),
         seeds: Iterable[int | None] = (None,), overrides: Mapping[str, Any] | None = None,
         params: Mapping[str, Sequence[Any]] | None = None) -> list[RunSpec]:
    """The Cartesian product scenarios × controllers × parameter grid × seeds.

    ``overrides`` are fixed dotted keys applied to every run; ``params`` maps dotted keys to the
    values to sweep (``{"controller.kp": [0.5, 1, 2]}``): every combination is a cell, and every
    seed a run of that cell. (:func:`maacc_mj.sweep.sweep` names the runs' folders.)
    """
    axes = {k: list(v) for k, v in (params or {}).items()}
    for k, v in axes.items():
        if not v:
            raise ValueError(f"grid {k}: no values")
    seeds = list(seeds)
    points = [dict(zip(axes, vals)) for vals in itertools.product(*axes.values())]
    specs = []
    for sc, c, point, s in itertools.product(scenarios, controllers, points, seeds):
        specs.append(RunSpec(str(sc), c, s, {**dict(overrides or {}), **point}, None, point))
    return specs


def count_runs(n_scenarios: int, n_controllers: int, axes: Mapping[str, Sequence[Any]], n_seeds: int) -> int:
    return n_scenarios * n_controllers * math.prod(len(v) for v in axes.values()) * n_seeds


def check_size(n_scenarios: int, n_controllers: int, axes: Mapping[str, Sequence[Any]], n_seeds: int,
               max_runs: int = DEFAULT_MAX_RUNS, source: str = "<command line>") -> int:
    """The number of runs, or a ScenarioError saying how it is made up and what to change."""
    n = count_runs(n_scenarios, n_controllers, axes, n_seeds)
    if n > max_runs:
        parts = [f"{n_scenarios} scenario(s)", f"{n_controllers} controller(s)",
                 *[f"{len(v)} value(s) of {k}" for k, v in axes.items()], f"{n_seeds} seed(s)"]
        raise ScenarioError(source, "sweep", f"{n} runs ({' × '.join(parts)}) is more than the limit of "
                            f"{max_runs}; narrow --seeds or --grid, split the study, or raise --max-runs")
    return n


# --------------------------------------------------------------------------- text forms

_SEED_PART = re.compile(r"^\s*(\d+)\s*(?:-\s*(\d+)\s*)?$")


def seed_ranges(text: str, source: str = "<command line>", key: str = "--seeds") -> list[range]:
    """``0-19``, ``0,3,7`` or ``0-4,10-14`` as ranges (not expanded: ``0-1000000000`` stays cheap
    so its size can be refused). Seeds are non-negative integers; a range runs upwards."""
    out: list[range] = []
    if not str(text).strip():
        raise ScenarioError(source, key, "no seeds given (e.g. 0-19 or 0,3,7)")
    for part in str(text).split(","):
        m = _SEED_PART.match(part)
        if not m:
            raise ScenarioError(source, key, f"{part.strip()!r} is not a seed or a range A-B of non-negative "
                                "integers (e.g. 0-19 or 0,3,7)")
        a = int(m.group(1))
        b = a if m.group(2) is None else int(m.group(2))
        if b < a:
            raise ScenarioError(source, key, f"range {a}-{b} is empty (write the smaller seed first: {b}-{a})")
        out.append(range(a, b + 1))
    return out


def expand_seeds(ranges: Sequence[range]) -> list[int]:
    """The seeds in order, each once."""
    seen: dict[int, None] = {}
    for r in ranges:
        for s in r:
            seen.setdefault(s, None)
    return list(seen)


def n_seeds(ranges: Sequence[range]) -> int:
    """An upper bound of the number of seeds without expanding the ranges (overlaps counted twice)."""
    return sum(len(r) for r in ranges)


def parse_grid_values(text: str) -> list[Any]:
    """``0.25,0.5,1,2``, ``[0.01,0],[0.02,0]``, ``"plain","generalized"`` or ``plain,generalized``:
    TOML values separated by commas (a bare word is a string, as in ``--set``)."""
    try:
        return list(tomllib.loads(f"v = [{text}]")["v"])
    except tomllib.TOMLDecodeError:
        pass
    from ..scenario import parse_value

    return [parse_value(part.strip()) for part in _split_top(text)]


def _split_top(text: str) -> list[str]:
    parts: list[str] = []
    cur: list[str] = []
    depth = 0
    for ch in text:
        if ch in "[{":
            depth += 1
        elif ch in "]}":
            depth -= 1
        if ch == "," and depth == 0:
            parts.append("".join(cur))
            cur = []
        else:
            cur.append(ch)
    parts.append("".join(cur))
    return parts


def parse_grid(items: Sequence[str], source: str = "<command line>") -> dict[str, list[Any]]:
    """``--grid KEY=V1,V2,...`` options as an ordered mapping key → values."""
    out: dict[str, list[Any]] = {}
    for item in items:
        key, sep, values = item.partition("=")
        key = key.strip()
        if not sep or not key or not values.strip():
            raise ScenarioError(source, f"--grid {item}", "expected KEY=V1,V2,..., e.g. controller.kp=0.25,0.5,1,2")
        vals = parse_grid_values(values.strip())
        if any(v == "" for v in vals):
            raise ScenarioError(source, f"--grid {key}", f"an empty value in {values!r}")
        if len({_canon(v) for v in vals}) != len(vals):
            raise ScenarioError(source, f"--grid {key}", f"a value is repeated in {values!r}")
        out[key] = vals
    return out


# --------------------------------------------------------------------------- identity

def _canon(obj: Any) -> str:
    return json.dumps(_numbers(obj), sort_keys=True, separators=(",", ":"), ensure_ascii=True, default=str)


def _numbers(obj: Any) -> Any:
    """``obj`` with integral floats as integers: 1 and 1.0 run the same (TOML and Python compare
    them equal), so they are one identity."""
    if isinstance(obj, float) and obj.is_integer() and abs(obj) < 2 ** 53:
        return int(obj)
    if isinstance(obj, Mapping):
        return {k: _numbers(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_numbers(v) for v in obj]
    return obj


def run_identity(raw: Mapping[str, Any], controller: str, seed: int) -> str:
    """The run's identity: SHA-256 of the resolved scenario (its TOML data after overrides, which
    holds the controller's parameters and every swept key), the controller and the seed.

    A run is a pure function of these, so two runs with the same identity give the same
    numbers; ``--resume`` skips a folder whose ``summary.json`` holds this identity."""
    blob = _canon({"v": IDENTITY_VERSION, "scenario": raw, "controller": controller, "seed": int(seed)})
    return hashlib.sha256(blob.encode()).hexdigest()


# --------------------------------------------------------------------------- resolving

def resolve(specs: Sequence[RunSpec], out: str | Path | None = None, *, trust_code: bool = False) -> list[RunTask]:
    """Read, override and validate every spec's scenario (each file read once) and name the runs.

    A spec without a controller runs its scenario's ``[controller]``, which — a scenario being
    data — must be a registered name unless ``trust_code`` (``--allow-code``;
    :func:`maacc_mj.runner.check_scenario_controller`). Raises :class:`ScenarioError` for the
    first invalid scenario or override, before anything runs.
    """
    from ..runner import check_scenario_controller
    from ..scenario import apply_overrides, parse_scenario, resolve_scenario_path

    files: dict[str, dict[str, Any]] = {}
    tasks: list[RunTask] = []
    for spec in specs:
        if spec.scenario not in files:
            files[spec.scenario] = read_toml_file(resolve_scenario_path(spec.scenario), spec.scenario,
                                                  missing="no such file (nor a bundled scenario of that name)")
        raw = copy.deepcopy(files[spec.scenario])
        apply_overrides(raw, dict(spec.overrides), spec.scenario)
        sc = parse_scenario(raw, spec.scenario)
        raw = sc.to_dict()
        if spec.controller is None:
            check_scenario_controller(sc, trust_code)
        cname = spec.controller or sc.controller.name
        seed = sc.sim.seed if spec.seed is None else int(spec.seed)
        if seed < 0:
            raise ScenarioError(spec.scenario, "seed", f"must be a non-negative integer, got {seed}")
        tasks.append(RunTask(label="", run_id=run_identity(raw, cname, seed), source=spec.scenario,
                             scenario="", raw=raw, controller=cname, seed=seed, params=dict(spec.params),
                             folder=spec.out_dir))
    return assign_labels(dedupe(tasks), out)


class DuplicateRunsWarning(MaaccWarning):
    """Two runs of a sweep are the same run (same resolved scenario, controller and seed)."""


def dedupe(tasks: Sequence[RunTask]) -> list[RunTask]:
    """``tasks`` with each identity once per scenario file (the first), warning when some were
    named twice (``--controllers lloyd,lloyd``, ``--grid kp=1,1.0``): a run pooled with itself
    would fake a sample of two. (Two files with the same content stay two table columns.)"""
    first: dict[tuple[str, str], RunTask] = {}
    dups: list[tuple[RunTask, RunTask]] = []
    for t in tasks:
        key = (t.source, t.run_id)
        if key in first:
            dups.append((first[key], t))
        else:
            first[key] = t
    if dups:
        def name(t: RunTask) -> str:
            p = "".join(f", {k}={v!r}" for k, v in t.params.items())
            return f"{t.source} / {t.controller}{p} / seed {t.seed}"
        a, b = dups[0]
        more = f" (and {len(dups) - 1} more)" if len(dups) > 1 else ""
        warnings.warn(DuplicateRunsWarning(
            f"{len(dups)} run(s) of the sweep are named twice and run once: {name(b)} is the same run as "
            f"{name(a)}{more} (same resolved scenario, controller and seed)"), stacklevel=2)
    return list(first.values())


def assign_labels(tasks: Sequence[RunTask], out: str | Path | None = None) -> list[RunTask]:
    """Give every task its scenario column and a unique folder name.

    The scenario column is the file's stem (or the bundled name); different files with the same
    stem get a short hash of their path appended. Folder names are made only of letters, digits
    and ``._=+-`` (never ``:``, a path separator or a leading dot), at most 120 characters, and a
    short hash of the run's identity is appended where two would otherwise coincide.
    """
    import dataclasses

    stems: dict[str, set[str]] = {}
    for t in tasks:
        stems.setdefault(_slug(_scenario_stem(t.source)), set()).add(_source_key(t.source))
    col = {}
    for t in tasks:
        stem = _slug(_scenario_stem(t.source))
        many = len(stems[stem]) > 1
        col[t.source] = f"{stem}.{_short(_source_key(t.source))}" if many else stem
    pairs = []
    for t in tasks:
        name = "-".join([col[t.source], _slug(t.controller),
                         *([_params_slug(t.params)] if t.params else []), f"s{t.seed}"])
        pairs.append((t, name))
    labels = _dedupe([n for _, n in pairs], [t.run_id for t, _ in pairs])
    outp = None if out is None else Path(out)
    res = []
    seen_folders: dict[str, str] = {}
    for t, lab in zip(tasks, labels):
        folder = t.folder if t.folder is not None else (str(outp / lab) if outp is not None else None)
        if folder is not None:
            key = str(Path(folder).resolve())
            if key in seen_folders and seen_folders[key] != t.run_id:
                raise ValueError(f"two different runs would share the folder {folder}")
            seen_folders[key] = t.run_id
        res.append(dataclasses.replace(t, label=lab, scenario=col[t.source], folder=folder))
    return res


def _dedupe(names: Sequence[str], keys: Sequence[str]) -> list[str]:
    """Names made unique: a long name is shortened with a hash; names that coincide for different
    keys all get a short hash of their key."""
    names = [n if len(n) <= _MAX_LABEL else f"{n[:_MAX_LABEL - 9]}~{_short(n)}" for n in names]
    owners: dict[str, set[str]] = {}
    for n, k in zip(names, keys):
        owners.setdefault(n, set()).add(k)
    return [f"{n}~{_short(k)}" if len(owners[n]) > 1 else n for n, k in zip(names, keys)]


def _short(text: str) -> str:
    return hashlib.sha256(text.encode()).hexdigest()[:8]


def _source_key(source: str) -> str:
    from ..scenario import resolve_scenario_path

    p = resolve_scenario_path(source)
    try:
        return str(Path(str(p)).resolve())
    except (OSError, RuntimeError):
        return str(p)


def _scenario_stem(source: str) -> str:
    name = str(source).replace("\\", "/").rstrip("/").rsplit("/", 1)[-1]
    return name[:-5] if name.endswith(".toml") else name


_UNSAFE = re.compile(r"[^A-Za-z0-9._=+-]+")


def _slug(text: str) -> str:
    """A file-name-safe piece: letters, digits and ``._=+-``; other runs of characters become ``_``."""
    s = _UNSAFE.sub("_", str(text)).strip("_")
    s = s.lstrip(".")
    return s or "_"


def _fmt(v: Any) -> str:
    if isinstance(v, float) and v.is_integer() and abs(v) < 1e15:
        return f"{v:g}" if "e" in f"{v:g}" else f"{v:.1f}"
    if isinstance(v, (list, tuple)):
        return "_".join(_fmt(x) for x in v)
    return str(v)


def _params_slug(params: Mapping[str, Any]) -> str:
    parts = []
    for k, v in params.items():
        short = k[len("controller."):] if k.startswith("controller.") else k
        parts.append(f"{short}={_fmt(v)}")
    return _slug("_".join(parts))


def param_label(key: str) -> str:
    """A swept key as a column name (``controller.kp`` → ``kp``, others unchanged)."""
    return key[len("controller."):] if key.startswith("controller.") else key
