"""The sweep's tables: one row per run (``sweep.csv``/``.md``) and one per cell with statistics
over seeds (``summary.csv``/``.md``).

A *cell* is a (scenario, controller, swept-parameter values) combination; its runs differ only
in the seed. Per cell and metric: n, mean, sample standard deviation (ddof = 1) and the 95 %
confidence interval of the mean from Student's t distribution, mean ± t_{0.975, n−1}·s/√n
(``scipy.stats.t.interval``). Failed runs are counted per cell and left out of the statistics;
a metric that can be undefined for a run (``settling_time`` when the team never settles) has its
own count ``<metric>_n``.
"""
from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

import numpy as np

#: headline metrics of summary.json shown per run and summarised per cell
METRICS = ("team_energy", "team_physical_work", "final_max_error", "H_norm_final", "H_norm_mean",
           "time_to_threshold", "settling_time", "wall_time_s")
#: what the physics did when effects (faults, comms, estimation) make agents believe otherwise:
#: ``summary["effects"]``, shown beside the believed metrics when any run has them
TRUE_METRICS = ("true_final_max_error", "H_norm_true_final", "true_settling_time")
#: learner diagnostics, shown when any run has them
OPTIONAL_METRICS = (*TRUE_METRICS, "max_are_rel_error", "skipped_steps")
#: metrics that may be undefined (None) for a run: their cells carry their own n
NULLABLE = ("time_to_threshold", "settling_time", "max_are_rel_error", "true_settling_time")
#: the metrics summary.md shows (all of them are in summary.csv)
MD_METRICS = ("team_energy", "final_max_error", "H_norm_final", "settling_time")
#: where and how a run ran (sweep.csv)
TRACE_COLUMNS = ("attempts", "host", "node", "pid", "started", "ended", "task_time_s")


def metric(summary: Mapping[str, Any] | None, m: str) -> Any:
    """A run's metric: a key of its summary, or of its ``effects`` (the true error and H_norm)."""
    if not summary:
        return None
    if m in summary:
        return summary[m]
    eff = summary.get("effects")
    return eff.get(m) if isinstance(eff, Mapping) else None
LEVEL = 0.95


def mean_ci(values: Iterable[float | None], level: float = LEVEL) -> dict[str, Any]:
    """n, mean, std (ddof = 1) and the t confidence interval of the mean of the finite values.

    n = 0 gives Nones; n = 1 gives the value as mean and no spread; zero spread gives a
    zero-width interval."""
    from scipy import stats

    x = np.array([float(v) for v in values if v is not None and math.isfinite(float(v))], dtype=float)
    n = int(x.size)
    out: dict[str, Any] = {"n": n, "mean": None, "std": None, "ci_low": None, "ci_high": None}
    if n == 0:
        return out
    mean = float(x.mean())
    out["mean"] = mean
    if n == 1:
        return out
    std = float(x.std(ddof=1))
    out["std"] = std
    if std == 0.0:
        out["ci_low"] = out["ci_high"] = mean
    else:
        lo, hi = stats.t.interval(level, n - 1, loc=mean, scale=std / math.sqrt(n))
        out["ci_low"], out["ci_high"] = float(lo), float(hi)
    return out


def metrics_present(records: Sequence[Mapping[str, Any]]) -> list[str]:
    extra = [m for m in OPTIONAL_METRICS if any(metric(r.get("summary"), m) is not None for r in records)]
    return [*METRICS, *extra]


def param_keys(records: Sequence[Mapping[str, Any]]) -> list[str]:
    """The swept keys, in the order they first appear."""
    keys: dict[str, None] = {}
    for r in records:
        for k in r.get("params") or {}:
            keys.setdefault(k, None)
    return list(keys)


def _cell(r: Mapping[str, Any], keys: Sequence[str]) -> tuple:
    p = r.get("params") or {}
    return (r["scenario"], r["controller"], *(_hashable(p.get(k)) for k in keys))


def _hashable(v: Any) -> Any:
    return tuple(_hashable(x) for x in v) if isinstance(v, list) else v


def run_rows(records: Sequence[Mapping[str, Any]]) -> list[dict[str, Any]]:
    """``sweep.csv``: one row per run — its cell, seed, status, error and headline metrics."""
    keys, mets = param_keys(records), metrics_present(records)
    rows = []
    for r in records:
        s = r.get("summary") or {}
        row: dict[str, Any] = {"run": r["label"], "scenario": r["scenario"], "controller": r["controller"]}
        row.update({k: (r.get("params") or {}).get(k) for k in keys})
        row.update({"seed": r["seed"], "status": "ok" if r["status"] == "resumed" else r["status"],
                    "error": r.get("error") or "", "clamped": s.get("clamped") if s else None})
        row.update({m: metric(s, m) for m in mets})
        row.update({c: _trace(r, c) for c in TRACE_COLUMNS})
        row["run_id"] = r.get("run_id")
        rows.append(row)
    return rows


def cell_rows(records: Sequence[Mapping[str, Any]], level: float = LEVEL) -> list[dict[str, Any]]:
    """``summary.csv``: one row per cell — n, failures and mean/std/CI of every metric."""
    keys, mets = param_keys(records), metrics_present(records)
    cells: dict[tuple, list[Mapping[str, Any]]] = {}
    for r in records:
        cells.setdefault(_cell(r, keys), []).append(r)
    rows = []
    for cell, rs in cells.items():
        ok = [r for r in rs if r["status"] in ("ok", "resumed")]
        row: dict[str, Any] = {"scenario": cell[0], "controller": cell[1]}
        row.update({k: (rs[0].get("params") or {}).get(k) for k in keys})
        row.update({"n": len(ok), "failures": sum(r["status"] == "failed" for r in rs),
                    "not_run": sum(r["status"] in ("not run", "missing") for r in rs),
                    "clamped": sum(bool((r.get("summary") or {}).get("clamped")) for r in ok)})
        for m in mets:
            st = mean_ci((metric(r.get("summary"), m) for r in ok), level)
            if m in NULLABLE:
                row[f"{m}_n"] = st["n"]
            for stat in ("mean", "std", "ci_low", "ci_high"):
                row[f"{m}_{stat}"] = st[stat]
        rows.append(row)
    return rows


def _trace(r: Mapping[str, Any], c: str) -> Any:
    v = r.get(c)
    if c in ("started", "ended") and isinstance(v, (int, float)):
        import datetime

        return datetime.datetime.fromtimestamp(float(v), datetime.UTC).isoformat(timespec="milliseconds")
    return v


def _fmt(v: Any) -> str:
    if v is None:
        return "—"
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v)


def summary_markdown(cells: Sequence[Mapping[str, Any]], keys: Sequence[str], level: float = LEVEL) -> str:
    """``summary.md``: per scenario, a table of cells with mean [CI] of the main metrics."""
    lines = [f"# Sweep summary\n\nPer cell: n finished runs (seeds), failures, and for each metric the mean "
             f"with its {100 * level:g} % confidence interval over seeds [low, high] (Student's t, "
             "mean ± t·s/√n; no interval with n < 2). All metrics, with standard deviations: summary.csv.\n"]
    true = [m for m in TRUE_METRICS if any(c.get(f"{m}_mean") is not None for c in cells)]
    shown = [*MD_METRICS, *true]
    clamped = any(c.get("clamped") for c in cells)
    if true:
        lines.append("Effects are on: final_max_error, H_norm_final and settling_time are what the agents "
                     "believed; the true_ columns are what the physics did.\n")
    if clamped:
        lines.append("clamped: runs of the cell in which a command was clamped to the containment speed bound "
                     "(their numbers are of the clamped commands).\n")
    for scenario in dict.fromkeys(c["scenario"] for c in cells):
        lines.append(f"## {scenario}\n")
        head = ["controller", *keys, "n", "failures", *(["clamped"] if clamped else []), *shown]
        lines.append("| " + " | ".join(head) + " |")
        lines.append("|" + "---|" * len(head))
        for c in cells:
            if c["scenario"] != scenario:
                continue
            vals = [c["controller"], *[_fmt(c.get(k)) for k in keys], str(c["n"]), str(c["failures"]),
                    *([str(c.get("clamped", 0))] if clamped else [])]
            for m in shown:
                mean, lo, hi = c.get(f"{m}_mean"), c.get(f"{m}_ci_low"), c.get(f"{m}_ci_high")
                cell = _fmt(mean) + (f" [{_fmt(lo)}, {_fmt(hi)}]" if lo is not None else "")
                if m in NULLABLE and c.get(f"{m}_n") != c["n"]:
                    cell += f" ({c.get(f'{m}_n')}/{c['n']})"
                vals.append(cell)
            lines.append("| " + " | ".join(vals) + " |")
        lines.append("")
    return "\n".join(lines)
