"""Sweeps: many runs (scenarios × controllers × seeds) on a process pool.

A run is a pure function of its scenario and seed, so runs are independent and may go to any
worker: :func:`sweep` gives the same numbers with 1 worker or many (tested). Each run writes
its own folder; the sweep writes a table of headline metrics. Workers are started with the
``spawn`` method, so no MuJoCo or OpenGL state is inherited from the parent.
"""
from __future__ import annotations

import itertools
import multiprocessing as mp
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Mapping, Sequence

#: the summary.json keys a sweep table shows
SWEEP_COLUMNS = ("scenario", "controller", "seed", "team_energy", "team_physical_work",
                 "final_max_error", "H_norm_final", "H_norm_mean", "settling_time", "wall_time_s")


@dataclass(frozen=True)
class RunSpec:
    """One run of a sweep: a scenario (file or bundled name), a controller, overrides, a seed."""

    scenario: str
    controller: str | None = None
    seed: int | None = None
    overrides: Mapping[str, Any] = field(default_factory=dict)
    out_dir: str | None = None

    @property
    def label(self) -> str:
        return f"{Path(self.scenario).stem}-{self.controller or 'default'}-s{self.seed}"


def grid(scenarios: Sequence[str], controllers: Sequence[str | None], seeds: Sequence[int | None],
         overrides: Mapping[str, Any] | None = None, out: str | Path | None = None) -> list[RunSpec]:
    """The full product scenarios × controllers × seeds, each with its own results folder."""
    specs = []
    for sc, c, s in itertools.product(scenarios, controllers, seeds):
        spec = RunSpec(str(sc), c, s, dict(overrides or {}))
        if out is not None:
            spec = RunSpec(spec.scenario, c, s, spec.overrides, str(Path(out) / spec.label))
        specs.append(spec)
    return specs


def run_spec(spec: RunSpec) -> dict[str, Any]:
    """Run one spec (in whatever process) and return its ``summary`` dict."""
    from .runner import run
    from .scenario import load_scenario

    scenario = load_scenario(spec.scenario, dict(spec.overrides))
    result = run(scenario, spec.controller, seed=spec.seed, out_dir=spec.out_dir, progress=False)
    return result.summary


def sweep(specs: Iterable[RunSpec], workers: int | None = None, progress: bool = False) -> list[dict[str, Any]]:
    """Run every spec; ``workers`` processes (None: one per core, 1: in this process).

    Returns the summaries in the order of ``specs``. A failing run raises its error, naming
    the run, after the others have finished.
    """
    specs = list(specs)
    workers = mp.cpu_count() if workers is None else int(workers)
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(specs), desc="sweep", unit="run")
    out: list[dict[str, Any] | BaseException] = []
    if workers <= 1 or len(specs) <= 1:
        for s in specs:
            out.append(_guarded(s))
            if bar is not None:
                bar.update(1)
    else:
        with ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context("spawn")) as pool:
            for res in pool.map(_guarded, specs):
                out.append(res)
                if bar is not None:
                    bar.update(1)
    if bar is not None:
        bar.close()
    for s, r in zip(specs, out):
        if isinstance(r, BaseException):
            raise RuntimeError(f"sweep run {s.label} failed: {r}") from r
    return out  # type: ignore[return-value]


def _guarded(spec: RunSpec) -> dict[str, Any] | BaseException:
    try:
        return run_spec(spec)
    except Exception as exc:  # reported after the pool is done, naming the run
        return exc


def table(summaries: Sequence[Mapping[str, Any]]) -> list[dict[str, Any]]:
    return [{k: s.get(k) for k in SWEEP_COLUMNS} for s in summaries]
