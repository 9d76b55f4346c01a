"""A sweep's figures (matplotlib, Agg): each metric against each swept parameter — one line per
controller, the 95 % t interval over seeds as a band, one column per scenario — and the
energy-against-coverage scatter of every run with its cell means.

With several swept parameters, the figure for one of them pools the runs over the others
(its title says so); summary.csv keeps every cell apart.
"""
from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from .spec import _slug, param_label
from .stats import mean_ci

FIG_METRICS = (("team_energy", r"team energy $\sum_i\int\|u_i\|^2dt$ (m²/s)"),
               ("final_max_error", r"final $\max_i\|c_i - p_i\|$ (m)"),
               ("H_norm_final", r"$H_{norm}(T)$"), ("settling_time", "settling time (s)"))


def _legend_row(fig, handles, labels) -> None:
    """The controllers' legend as one row under the title, so it covers neither the title nor
    a panel (the figure's top is kept free for both by the callers' layout rect)."""
    fig.legend(handles, labels, loc="upper center", bbox_to_anchor=(0.5, 1.0 - 0.3 / fig.get_figheight()),
               ncol=min(len(labels), 6), fontsize=8, frameon=False)


def _title(fig, text: str) -> None:
    """The figure's title in the top 0.3 in (the legend row is under it)."""
    fig.suptitle(text, fontsize=10, y=1.0 - 0.05 / fig.get_figheight(), va="top")


def _ok(records: Sequence[Mapping[str, Any]]) -> list[Mapping[str, Any]]:
    return [r for r in records if r["status"] in ("ok", "resumed") and r.get("summary")]


def _numeric(values: Sequence[Any]) -> bool:
    return all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in values)


def _key(v: Any) -> Any:
    return tuple(v) if isinstance(v, list) else v


def plot_sweep(figdir: str | Path, records: Sequence[Mapping[str, Any]], cells: Sequence[Mapping[str, Any]],
               keys: Sequence[str]) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg", force=False)
    figdir = Path(figdir)
    figdir.mkdir(parents=True, exist_ok=True)
    ok = _ok(records)
    if not ok:
        return []
    out = []
    if keys:
        for k in keys:
            out.append(_against(figdir / f"vs_{_slug(param_label(k))}.png", ok, k, [x for x in keys if x != k],
                                failure_notes(records, k)))
    else:
        out.append(_against(figdir / "by_controller.png", ok, None, [], failure_notes(records, None)))
    out.append(_scatter(figdir / "energy_vs_coverage.png", ok))
    return out


def failure_notes(records: Sequence[Mapping[str, Any]], k: str | None) -> dict[tuple, str]:
    """``(scenario, controller, x) → "n=3, 2 failed"`` for every plotted point some of whose runs
    failed (or did not run): a partly failed point says so in the figure."""
    groups: dict[tuple, list[str]] = {}
    for r in records:
        x = _key((r.get("params") or {}).get(k)) if k else r["controller"]
        groups.setdefault((r["scenario"], r["controller"], x), []).append(r["status"])
    out = {}
    for g, st in groups.items():
        n = sum(s in ("ok", "resumed") for s in st)
        bad = len(st) - n
        if bad:
            out[g] = f"n={n}, {bad} failed" if all(s == "failed" for s in st if s not in ("ok", "resumed")) \
                else f"n={n}, {bad} failed or missing"
    return out


def _colors(names: Sequence[str]) -> dict[str, Any]:
    import matplotlib.pyplot as plt

    cyc = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    return {n: cyc[i % len(cyc)] for i, n in enumerate(names)}


def _against(path: Path, ok: Sequence[Mapping[str, Any]], k: str | None, others: Sequence[str],
             notes: Mapping[tuple, str] | None = None) -> Path:
    import matplotlib.pyplot as plt

    scenarios = list(dict.fromkeys(r["scenario"] for r in ok))
    ctrls = list(dict.fromkeys(r["controller"] for r in ok))
    colors = _colors(ctrls)
    xs_all = list(dict.fromkeys(_key((r["params"] or {}).get(k)) for r in ok)) if k else ctrls
    numeric = bool(k) and _numeric(xs_all)
    if numeric:
        xs_all = sorted(xs_all)
    pos = {x: (float(x) if numeric else i) for i, x in enumerate(xs_all)}
    nrow, ncol = len(FIG_METRICS), len(scenarios)
    fig, axes = plt.subplots(nrow, ncol, figsize=(3.6 * ncol + 1.0, 2.4 * nrow + 0.6), squeeze=False,
                             sharex=True)
    for j, sc in enumerate(scenarios):
        for row, (m, mlabel) in enumerate(FIG_METRICS):
            ax = axes[row, j]
            for c in ctrls:
                pts = []
                for x in xs_all:
                    rs = [r for r in ok if r["scenario"] == sc and r["controller"] == c
                          and (_key((r["params"] or {}).get(k)) == x if k else x == c)]
                    if not rs:
                        continue
                    st = mean_ci(r["summary"].get(m) for r in rs)
                    if st["mean"] is not None:
                        pts.append((pos[x], st["mean"], st["ci_low"], st["ci_high"]))
                        note = (notes or {}).get((sc, c, x))
                        if note:
                            ax.annotate(note, (pos[x], st["mean"]), xytext=(3, 3), textcoords="offset points",
                                        fontsize=6, color=colors[c])
                if not pts:
                    continue
                px, mean = np.array([p[0] for p in pts]), np.array([p[1] for p in pts])
                lo = np.array([p[2] if p[2] is not None else p[1] for p in pts])
                hi = np.array([p[3] if p[3] is not None else p[1] for p in pts])
                if k:
                    ax.plot(px, mean, "o-", color=colors[c], label=c, ms=3.5, lw=1.4)
                    ax.fill_between(px, lo, hi, color=colors[c], alpha=0.2, lw=0)
                else:
                    ax.errorbar(px, mean, yerr=[mean - lo, hi - mean], fmt="o", color=colors[c], label=c,
                                capsize=3)
            vals = [r["summary"].get(m) for r in ok if r["scenario"] == sc]
            vals = [v for v in vals if v is not None and math.isfinite(v)]
            if not vals:
                ax.text(0.5, 0.5, "no run settled" if m == "settling_time" else "no value", ha="center",
                        va="center", transform=ax.transAxes, fontsize=8, color="0.4")
            if vals and min(vals) > 0 and max(vals) / min(vals) > 300:
                ax.set_yscale("log")
            if j == 0:
                ax.set_ylabel(mlabel, fontsize=8)
            if row == 0:
                ax.set_title(sc, fontsize=9)
            ax.tick_params(labelsize=7)
            ax.grid(alpha=0.3)
        ax = axes[-1, j]
        if numeric and len(xs_all) > 2 and min(xs_all) > 0 and max(xs_all) / min(xs_all) >= 8:
            for a_ in axes[:, j]:
                a_.set_xscale("log")
                a_.minorticks_off()
        ax.set_xticks([pos[x] for x in xs_all], [f"{x:g}" if numeric else str(x) for x in xs_all],
                      rotation=0 if numeric else 30, fontsize=7)
        ax.set_xlabel(param_label(k) if k else "controller", fontsize=8)
    handles, labels = axes[0, 0].get_legend_handles_labels()
    what = f"against {param_label(k)}" if k else "by controller"
    note = f" (pooled over {', '.join(param_label(o) for o in others)})" if others else ""
    _title(fig, f"Sweep metrics {what}{note}: mean and 95 % t interval over seeds")
    top = 1.0 - 0.55 / fig.get_figheight()  # title and legend row above the panels
    if handles:
        _legend_row(fig, handles, labels)
    fig.tight_layout(rect=(0, 0, 1, top))
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _scatter(path: Path, ok: Sequence[Mapping[str, Any]]) -> Path:
    """Team energy against H_norm(T): every run a dot, each cell's mean a ringed marker; one
    panel per scenario."""
    import matplotlib.pyplot as plt

    ctrls = list(dict.fromkeys(r["controller"] for r in ok))
    scenarios = list(dict.fromkeys(r["scenario"] for r in ok))
    colors = _colors(ctrls)
    fig, axes = plt.subplots(1, len(scenarios), figsize=(3.8 * len(scenarios) + 1.2, 3.8), squeeze=False)
    for ax, sc in zip(axes[0], scenarios):
        for c in ctrls:
            rs = [r for r in ok if r["scenario"] == sc and r["controller"] == c]
            pts = [(r["summary"].get("H_norm_final"), r["summary"].get("team_energy")) for r in rs]
            pts = [p for p in pts if None not in p]
            if not pts:
                continue
            a = np.array(pts, float)
            ax.scatter(a[:, 0], a[:, 1], s=12, color=colors[c], alpha=0.5, lw=0, label=c)
            cells: dict[str, list[tuple[float, float]]] = {}
            for r, p in zip(rs, pts):
                cells.setdefault(repr(r.get("params")), []).append(p)
            means = np.array([np.mean(v, axis=0) for v in cells.values()])
            ax.scatter(means[:, 0], means[:, 1], s=40, facecolors="none", edgecolors=colors[c], lw=1.2)
        ax.set_title(sc, fontsize=9)
        ax.set_xlabel(r"coverage: $H_{norm}(T)$", fontsize=8)
        ax.tick_params(labelsize=7)
        ax.grid(alpha=0.3)
    axes[0, 0].set_ylabel(FIG_METRICS[0][1], fontsize=8)
    handles, labels = axes[0, 0].get_legend_handles_labels()
    _title(fig, "Energy against coverage: every run (dots) and each cell's mean (rings)")
    _legend_row(fig, handles, labels)
    fig.tight_layout(rect=(0, 0, 1, 1.0 - 0.55 / fig.get_figheight()))
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
