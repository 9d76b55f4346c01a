"""Thesis-style tables and the reproduction report (thesis Tables 4.1–4.5).

* :func:`learner_rows` / :func:`write_learner_tables` — for a run with a learner, per agent:
  the final learned P, the gain (PI: K with u = −K e; NN: L with u = L e), the final command
  u(T), and the convergence time, i.e. the first time after which ‖e_i‖ = ‖c̃_i − p_i‖ stays
  below a stated threshold (default: the scenario's ``sim.error_threshold``) — the thesis's
  Tables 4.1–4.4 give no threshold. Written as ``learner_table.md`` / ``learner_table.csv``.
* :func:`energy_rows` / :func:`write_energy_table` — the team energy Σ_i ∫‖u_i‖² dt of several
  runs under the same conditions with percent differences (like Table 4.5): each controller
  against the first one, and against the previous column (the thesis's "Percent Change").
* :func:`write_report` — ``REPORT.md`` of ``maacc-mj reproduce``: every number in it is read
  from the run folders or from the thesis data file ``maacc_mj/data/thesis_tables.json``, or is
  computed from them (:func:`care_gain`); its prose states measured figures only. Stages:
  :func:`collect_report_runs` → :func:`compare_with_thesis` → ``render_*`` → :func:`write_markdown`.
"""
from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from .controllers.base import resolve_controller
from .learning.status import LearnerStatus, freshly_learned
from .metrics import settle_time
from .outputs import atomic_write, load_run, table_csv, table_markdown

__all__ = [
    "thesis_tables", "learner_rows", "write_learner_tables", "energy_rows", "write_energy_table",
    "pct", "write_report", "LEARNER_TABLE", "ENERGY_TABLE", "care_gain", "reference_gains",
    "ReportRuns", "Comparisons", "collect_report_runs", "compare_with_thesis", "write_markdown",
]

LEARNER_TABLE = "learner_table"
ENERGY_TABLE = "energy_table"


def thesis_tables() -> dict[str, Any]:
    """The thesis's published Tables 4.1–4.5 (as printed), from the package data file."""
    with resources.files("maacc_mj").joinpath("data/thesis_tables.json").open() as fh:
        return json.load(fh)


def pct(a: float | None, b: float | None) -> float | None:
    """100 (a − b) / b, or None."""
    if a is None or b is None or not np.isfinite(a) or not np.isfinite(b) or b == 0:
        return None
    return 100.0 * (a - b) / b


def _is_learner(metrics: Mapping[str, np.ndarray]) -> bool:
    return "info_P" in metrics and "info_gain" in metrics


def _gain_name(summary: Mapping[str, Any]) -> str:
    """The gain's symbol: the ``gain_symbol`` of the summary's controller class, resolved
    through the registry ("K" for MAACC-RL PI, u = −K e; "L" for MAACC-RL NN, u = L e); "K"
    for a controller that cannot be resolved here or declares none."""
    try:
        # a results folder is data: never import a module it names (registered names load)
        cls = resolve_controller(str(summary.get("controller", "")), import_code=False)
    except Exception:  # unknown, uninstalled or broken plug-in: a report must still be written
        return "K"
    symbol = getattr(cls, "gain_symbol", None)
    return symbol if isinstance(symbol, str) and symbol else "K"


def learner_rows(summary: Mapping[str, Any], metrics: Mapping[str, np.ndarray], *,
                 threshold: float | None = None) -> list[dict[str, Any]]:
    """Per-agent rows of a learner run (see the module docstring); [] without a learner."""
    if not _is_learner(metrics):
        return []
    thr = float(summary.get("error_threshold", 0.01) if threshold is None else threshold)
    t = np.asarray(metrics["t"])
    N = len(t) - 1
    P = np.asarray(metrics["info_P"], float)
    G = np.asarray(metrics["info_gain"], float)
    st = np.asarray(metrics.get("info_status", np.full(P.shape[:2], LearnerStatus.LEARNED)), float)
    u = np.asarray(metrics["commands"], float)[N]
    err = np.asarray(metrics["error_norm"], float)
    g = _gain_name(summary)
    rows = []
    for i in range(P.shape[1]):
        good = np.nonzero(freshly_learned(st[:, i]) & np.isfinite(P[:, i]).all(axis=(1, 2)))[0]
        k = int(good[-1]) if len(good) else None
        Pi = P[k, i] if k is not None else np.full((2, 2), np.nan)
        Gi = G[N, i]
        rows.append({
            "agent": i + 1,
            "P11": float(Pi[0, 0]), "P12": float(Pi[0, 1]), "P22": float(Pi[1, 1]),
            f"{g}11": float(Gi[0, 0]), f"{g}12": float(Gi[0, 1]),
            f"{g}21": float(Gi[1, 0]), f"{g}22": float(Gi[1, 1]),
            "u_x": float(u[i, 0]), "u_y": float(u[i, 1]),
            "P_learned_at_s": float(t[k]) if k is not None else None,
            "convergence_s": settle_time(t, err[:, i], thr),
            "threshold_m": thr,
            "max_rel_err_P": float(np.nanmax(metrics["info_rel_err"][:, i]))
            if "info_rel_err" in metrics and np.isfinite(metrics["info_rel_err"][:, i]).any() else None,
        })
    return rows


def _learner_markdown(summary: Mapping[str, Any], rows: list[dict[str, Any]]) -> str:
    g = _gain_name(summary)
    law = "u = −K e (CT, K = R⁻¹BᵀP)" if g == "K" else "u = L e (DT, L = −(R + BᵀPB)⁻¹BᵀPA)"
    params = summary.get("parameters", {})
    thr = rows[0]["threshold_m"] if rows else None
    head = (f"# Learned P, gain and final control — {summary.get('scenario')} / {summary.get('controller')}\n\n"
            f"Error model `{params.get('error_model', 'consistent')}`"
            f"{', data source `' + str(params['data_source']) + '`' if 'data_source' in params else ''}; "
            f"control law {law}; P is the last freshly learned one, the gain and u are at t = T. "
            f"Convergence time: first time after which ‖c̃_i − p_i‖ stays below {thr} m.\n\n")
    return head + table_markdown(rows)


def write_learner_tables(run_dir: str | Path, summary: Mapping[str, Any] | None = None,
                         metrics: Mapping[str, Any] | None = None, *,
                         threshold: float | None = None) -> list[Path]:
    """Write ``learner_table.md`` and ``.csv`` into a run folder (nothing without a learner).

    Reads the finished run unless ``summary`` and ``metrics`` are given. With them it is an
    extra writer of :func:`maacc_mj.outputs.write_run` (``(out_dir, summary, metrics)``, called
    before ``summary.json`` is written), which is how the runner uses it."""
    d = Path(run_dir)
    if summary is None or metrics is None:
        summary, metrics = load_run(d)
    rows = learner_rows(summary, metrics, threshold=threshold)
    if not rows:
        return []
    md, csv_ = d / f"{LEARNER_TABLE}.md", d / f"{LEARNER_TABLE}.csv"
    atomic_write(md, lambda fh: fh.write(_learner_markdown(summary, rows)))
    atomic_write(csv_, lambda fh: fh.write(table_csv(rows)))
    return [md, csv_]


def energy_rows(runs: Sequence[tuple[str, Mapping[str, Any]]]) -> list[dict[str, Any]]:
    """Rows (label, team energy, % vs the first, % vs the previous, physical work, ...)."""
    rows = []
    base = runs[0][1]["team_energy"] if runs else None
    prev = None
    for label, s in runs:
        E = float(s["team_energy"])
        rows.append({
            "controller": label,
            "team_energy": E,
            f"pct_vs_{runs[0][0]}": pct(E, base),
            "pct_vs_previous": pct(E, prev),
            "team_physical_work": s.get("team_physical_work"),
            "final_max_error": s.get("final_max_error"),
            "H_norm_mean": s.get("H_norm_mean"),
            "max_are_rel_error": s.get("max_are_rel_error"),
            "skipped_steps": s.get("skipped_steps"),
        })
        prev = E
    return rows


def write_energy_table(out_dir: str | Path, runs: Sequence[tuple[str, Mapping[str, Any]]], *,
                       title: str = "Team energy") -> list[Path]:
    """``energy_table.md`` / ``.csv`` in ``out_dir`` from (label, summary) pairs."""
    d = Path(out_dir)
    rows = energy_rows(runs)
    s0 = runs[0][1] if runs else {}
    head = (f"# {title}\n\nScenario `{s0.get('scenario')}`, seed {s0.get('seed')}, duration "
            f"{s0.get('duration')} s, control period {s0.get('control_period')} s. Team energy = "
            f"Σ_i Σ_k ‖u_i(k)‖² Δt (SPEC §5); percentages are 100 (E − E_ref)/E_ref.\n\n")
    md, csv_ = d / f"{ENERGY_TABLE}.md", d / f"{ENERGY_TABLE}.csv"
    atomic_write(md, lambda fh: fh.write(head + table_markdown(rows)))
    atomic_write(csv_, lambda fh: fh.write(table_csv(rows)))
    return [md, csv_]


# --------------------------------------------------------------------------- REPORT.md
# write_report runs four named stages: collect_report_runs (load every run folder) →
# compare_with_thesis (every number the report states, paired with the thesis's) → one render_*
# function per section (formatting; what they print was measured in stage 2) → write_markdown.

#: Analysis settings of the report's "differences" section: choices of this report, not results.
GAIN_TOLERANCE = 0.05     # a learned gain's σ_max "differs" from the ideal CARE gain by more than this
EARLY_WINDOW_S = 5.0      # the start-up window whose gains and energy the PI bullet counts
ENERGY_WINDOW_S = 10.0    # the window whose share of the team energy the CORTES bullet states

_LEARNER_TABLES = [  # (thesis table number, key in thesis_tables.json, scenario, method, gain symbol)
    ("4.1", "table_4_1_pi_linear_1_target", "linear_1_target", "pi", "K"),
    ("4.2", "table_4_2_pi_linear_3_targets", "linear_3_targets", "pi", "K"),
    ("4.3", "table_4_3_nn_linear_1_target", "linear_1_target", "nn", "L"),
    ("4.4", "table_4_4_nn_linear_3_targets", "linear_3_targets", "nn", "L"),
]
_ENERGY_SECTIONS = [  # (title, PI method key, NN method key)
    ("thesis error model", "pi_thesis", "nn_thesis"),
    ("consistent error model", "pi_consistent", "nn_consistent"),
    ("thesis error model at J_ii = 0 (diagnostic)", "pi_thesis_j0", "nn_thesis_j0"),
]


def care_gain(s: float, q: float = 1.0, r: float = 1.0) -> float:
    """The gain k of the CARE law u = k e for the thesis model A = s B, Q = q I, R = r I.

    For any symmetric negative definite B the CARE decouples along B's eigenvectors; along one
    (eigenvalue b < 0) it reads 2 s b P − b² P² / r + q = 0, and y = b P / r (the gain K = R⁻¹BᵀP)
    solves y² − 2 s y − q / r = 0, whose root with P > 0 is y = s − √(s² + q/r). So
    u = −K e = (√(s² + q/r) − s) e, independent of B: √2 − 1 ≈ 0.4142 at the thesis's s = k_p = 1,
    Q = R = I (SPEC §4.1).
    """
    return float(np.sqrt(s * s + q / r) - s)


def reference_gains(th: Mapping[str, Any] | None = None) -> dict[str, float]:
    """Gains of the plain proportional laws the thesis's energy columns behave like (SPEC §6).

    ``pi``: the thesis model's CARE gain :func:`care_gain` at the thesis's k_p, Q, R;
    ``nn``: the mean |diagonal| of the thesis's printed L (Table 4.3)."""
    th = thesis_tables() if th is None else th
    c = th["conditions"]
    return {"pi": care_gain(c["kp"], c["Q"], c["R"]),
            "nn": abs(_thesis_gain_diagonal(th, "table_4_3_nn_linear_1_target", "L"))}


def _thesis_gain_diagonal(th: Mapping[str, Any], key: str, g: str) -> float:
    """Mean diagonal entry of the gain ``g`` printed in a thesis table (rows without it skipped)."""
    return float(np.mean([0.5 * (r[g][0][0] + r[g][1][1]) for r in th[key] if g in r]))


def _isotropic(x: Any) -> float | None:
    """x for a scalar or for x I; None for any other matrix (or for None)."""
    if x is None:
        return None
    a = np.asarray(x, float)
    if a.ndim == 0:
        return float(a)
    if a.shape == (2, 2) and np.allclose(a, a[0, 0] * np.eye(2)):
        return float(a[0, 0])
    return None


def _run_param(summary: Mapping[str, Any], name: str) -> Any:
    """A controller parameter of a run: as recorded, else the controller's constructor default."""
    params = summary.get("parameters", {})
    if name in params:
        return params[name]
    import inspect

    from .controllers.base import resolve_controller

    # a results folder is data: never import a module it names
    p = inspect.signature(resolve_controller(str(summary["controller"]), import_code=False)).parameters.get(name)
    return None if p is None or p.default is inspect.Parameter.empty else p.default


def _run_care_gain(summary: Mapping[str, Any]) -> tuple[float, float, float, float] | None:
    """(ideal gain, k_p, q, r) of a thesis-model learner run, None if Q or R is not a multiple of I."""
    kp, q, r = (_run_param(summary, n) for n in ("kp", "Q", "R"))
    q, r = _isotropic(q), _isotropic(r)
    if kp is None or q is None or r is None:
        return None
    return care_gain(float(kp), q, r), float(kp), q, r


def _steps(window_s: float, dt: float) -> int:
    return max(1, round(window_s / dt))


def _times(x: float, sym: str) -> str:
    """``sym`` scaled by x, without a visible factor 1 (``I``, ``2 I``)."""
    return sym if x == 1 else f"{x:g} {sym}"


def _f(x: Any, fmt: str = "{:.4f}") -> str:
    if x is None:
        return "—"
    try:
        if not np.isfinite(float(x)):
            return "—"
    except (TypeError, ValueError):
        return str(x)
    return fmt.format(float(x))


def _pctf(x: float | None) -> str:
    return "—" if x is None else f"{x:+.1f} %"


def _mat(M: Any) -> str:
    M = np.asarray(M, float)
    return "[" + "; ".join(" ".join(f"{v:.4f}" for v in r) for r in M) + "]"


# ---- stage 1: collect
@dataclass
class ReportRuns:
    """Stage 1 of :func:`write_report`: every finished run loaded, and what it is compared with."""

    out: Path
    runs: dict[tuple[str, str], tuple[dict[str, Any], dict[str, np.ndarray]]]  # (scenario, method) → run
    scenarios: Mapping[str, str]                    # scenario key → thesis table key
    methods: Mapping[str, tuple[str, dict[str, Any]]]
    thesis: dict[str, Any]
    duration: float | None
    figures: Sequence[Path] = ()
    notes: Sequence[str] = ()

    def get(self, table_key: str | None, method: str):
        """(summary, metrics) of ``method`` on the scenario of thesis table key ``table_key``."""
        sk = {v: k for k, v in self.scenarios.items()}.get(table_key) if table_key else None
        return self.runs.get((sk, method)) if sk is not None else None

    @property
    def first(self) -> dict[str, Any]:
        return next(iter(self.runs.values()))[0] if self.runs else {}


def collect_report_runs(out_dir: str | Path, runs: Mapping[tuple[str, str], Path], *,
                        scenarios: Mapping[str, str], methods: Mapping[str, tuple[str, dict[str, Any]]],
                        duration: float | None, figures: Sequence[Path] = (),
                        notes: Sequence[str] = ()) -> ReportRuns:
    """Load every run folder (refusing unfinished ones) and the thesis's tables."""
    return ReportRuns(Path(out_dir), {k: load_run(p) for k, p in runs.items()}, scenarios, methods,
                      thesis_tables(), duration, figures, notes)


# ---- stage 2: compare
@dataclass
class Comparisons:
    """Stage 2 of :func:`write_report`: every number the report states, beside the thesis's.

    ``energy``: Table 4.5 sections (title, one row per scenario); ``learners``: Tables 4.1–4.4
    sections (one per table × error model, with per-agent rows); ``diagnostics``: one row per run;
    ``findings``: the measured figures of each "differences" bullet, by bullet name."""

    energy: list[tuple[str, list[dict[str, Any]]]]
    learners: list[dict[str, Any]]
    diagnostics: list[dict[str, Any]]
    findings: dict[str, dict[str, Any]]


def compare_with_thesis(R: ReportRuns) -> Comparisons:
    """Stage 2: pair our runs with the thesis's tables and measure what the prose states."""
    findings = {name: f for name, measure in _MEASURES if (f := measure(R)) is not None}
    return Comparisons(_energy_comparison(R), _learner_comparison(R), _diagnostics(R), findings)


def _energy_comparison(R: ReportRuns) -> list[tuple[str, list[dict[str, Any]]]]:
    """Table 4.5: per scenario, our team energies, the thesis's, and the percent differences."""
    T45 = R.thesis["table_4_5_team_energy"]

    def energy(sk: str, mk: str) -> float | None:
        return R.runs[(sk, mk)][0]["team_energy"] if (sk, mk) in R.runs else None

    sections = []
    for title, pi_k, nn_k in _ENERGY_SECTIONS:
        if not any((sk, pi_k) in R.runs for sk in R.scenarios):
            continue
        rows = []
        for sk, tk in R.scenarios.items():
            ref = T45.get(tk, {})
            ep, en, ec = energy(sk, pi_k), energy(sk, nn_k), energy(sk, "cortes")
            rp, rn, rc = ref.get("maacc_rl_pi"), ref.get("maacc_rl_nn"), ref.get("cortes_cvt")
            rows.append({"table_key": tk, "pi": ep, "pi_thesis": rp, "pi_pct": pct(ep, rp),
                         "nn": en, "nn_thesis": rn, "nn_pct": pct(en, rn),
                         "cortes": ec, "cortes_thesis": rc, "cortes_pct": pct(ec, rc),
                         "nn_vs_pi": pct(en, ep), "nn_vs_pi_thesis": pct(rn, rp),
                         "cortes_vs_nn": pct(ec, en), "cortes_vs_nn_thesis": pct(rc, rn)})
        sections.append((title, rows))
    return sections


def _learner_comparison(R: ReportRuns) -> list[dict[str, Any]]:
    """Tables 4.1–4.4: per table and error model, our per-agent P, gain, u(T) and convergence time
    beside the thesis's printed row for the same agent (None where it prints none)."""
    sections = []
    for num, key, tk, meth, g in _LEARNER_TABLES:
        for model in ("thesis", "consistent", "thesis_j0"):
            mk = f"{meth}_{model}"
            if (run := R.get(tk, mk)) is None:
                continue
            s, m = run
            rows = learner_rows(s, m)
            ref = {r["agent"]: r for r in R.thesis.get(key, [])}
            G = np.asarray(m["info_gain"])[-1]
            agents = []
            for r in rows:
                a = r["agent"]
                tr = ref.get(a, {})
                agents.append({"agent": a, "P": [[r["P11"], r["P12"]], [r["P12"], r["P22"]]],
                               "P_thesis": tr.get("P"), "gain": G[a - 1], "gain_thesis": tr.get(g),
                               "u": (r["u_x"], r["u_y"]), "u_thesis": tr.get("u"),
                               "conv": r["convergence_s"], "conv_thesis": tr.get("convergence_s")})
            sections.append({"num": num, "method": meth, "table_key": tk, "model": model, "g": g,
                             "threshold": rows[0]["threshold_m"] if rows else None, "agents": agents})
    return sections


def _diagnostics(R: ReportRuns) -> list[dict[str, Any]]:
    """One row per run: energy, ARE accuracy, skipped learning steps, final error, coverage, wall."""
    return [{"scenario": sk, "method": mk, "team_energy": s["team_energy"],
             "max_are_rel_error": s.get("max_are_rel_error"), "skipped_steps": s.get("skipped_steps", "—"),
             "final_max_error": s["final_max_error"], "H_norm_mean": s["H_norm_mean"],
             "wall_time_s": s["wall_time_s"]} for (sk, mk), (s, m) in R.runs.items()]


def _step_energy(s: Mapping[str, Any], m: Mapping[str, np.ndarray]) -> np.ndarray:
    """Team energy of each control step, Σ_i ‖u_i(k)‖² Δt (the last row is not applied)."""
    u = np.asarray(m["applied_commands"])
    return (u ** 2).sum(axis=(1, 2)) * s["control_period"]


def _law(R: ReportRuns, key: str, ref: float) -> dict[str, Any] | None:
    """A reference proportional-law run (``p_*``) on one linear target against a thesis energy."""
    if (run := R.get("linear_1_target", key)) is None:
        return None
    s = run[0]
    return {"key": key, "gain": float(_run_param(s, "kp")), "E": s["team_energy"], "pct": pct(s["team_energy"], ref)}


def _measure_pi_thesis(R: ReportRuns) -> dict[str, Any] | None:
    """PI, thesis model, one linear target: how many learned gains leave the ideal CARE gain."""
    if (run := R.get("linear_1_target", "pi_thesis")) is None:
        return None
    s, m = run
    Ek = _step_energy(s, m)
    N = len(Ek) - 1
    g_eff = np.linalg.norm(np.asarray(m["info_gain"]), 2, axis=(-2, -1))  # σ_max of each (step, agent) gain
    w = min(_steps(EARLY_WINDOW_S, s["control_period"]), N)  # a run shorter than the window: all of it
    ref = R.thesis["table_4_5_team_energy"]["linear_1_target"]["maacc_rl_pi"]
    f = {"E": s["team_energy"], "ref": ref, "pct": pct(s["team_energy"], ref), "ideal": _run_care_gain(s),
         "window_s": w * s["control_period"], "tol": GAIN_TOLERANCE, "gmax_early": float(g_eff[:w].max()),
         "E_early": float(Ek[:w].sum()), "law": _law(R, "p_care_gain", ref)}
    if f["ideal"] is not None:
        far = np.abs(g_eff - f["ideal"][0]) > GAIN_TOLERANCE
        f.update(n_far_early=int(far[:w].sum()), n_early=far.shape[1] * w,
                 n_far=int(far[:N].sum()), n=int(far[:N].size))
    return f


def _measure_pi_j0(R: ReportRuns) -> dict[str, Any] | None:
    """The diagnostic thesis model at J_ii = 0: its energy and the gains it learns."""
    if (run := R.get("linear_1_target", "pi_thesis_j0")) is None:
        return None
    s, m = run
    g = np.linalg.norm(np.asarray(m["info_gain"]), 2, axis=(-2, -1))
    ref = R.thesis["table_4_5_team_energy"]["linear_1_target"]["maacc_rl_pi"]
    return {"E": s["team_energy"], "ref": ref, "pct": pct(s["team_energy"], ref), "ideal": _run_care_gain(s),
            "g_median": float(np.median(g)), "g_min": float(g.min()), "g_max": float(g.max())}


def _measure_cortes(R: ReportRuns) -> dict[str, Any] | None:
    """CORTES-CVT, one linear target: energy, and the share of it spent in the first seconds."""
    if (run := R.get("linear_1_target", "cortes")) is None:
        return None
    s, m = run
    Ek = _step_energy(s, m)
    N = len(Ek) - 1
    w = min(_steps(ENERGY_WINDOW_S, s["control_period"]), N)
    ref = R.thesis["table_4_5_team_energy"]["linear_1_target"]["cortes_cvt"]
    total = float(Ek[:N].sum())
    return {"E": s["team_energy"], "ref": ref, "pct": pct(s["team_energy"], ref),
            "window_s": w * s["control_period"], "share": float(Ek[:w].sum()) / total if total > 0 else None}


def _measure_nn(R: ReportRuns) -> dict[str, Any] | None:
    """NN, one linear target: energies and final mean L diagonals against the thesis's L."""
    runs = []
    for mk in ("nn_thesis", "nn_thesis_j0", "nn_consistent"):
        if (run := R.get("linear_1_target", mk)) is not None:
            s, m = run
            Gf = np.asarray(m["info_gain"])[-1]
            runs.append({"key": mk, "E": s["team_energy"], "control_period": s["control_period"],
                         "L_diag": float(np.mean([0.5 * (g[0, 0] + g[1, 1]) for g in Gf]))})
    if not runs:
        return None
    ref = R.thesis["table_4_5_team_energy"]["linear_1_target"]["maacc_rl_nn"]
    L_th = _thesis_gain_diagonal(R.thesis, "table_4_3_nn_linear_1_target", "L")
    models = [r for r in runs if r["key"] != "nn_thesis_j0"]  # the two error models, not the diagnostic
    return {"runs": runs, "ref": ref, "L_thesis": L_th, "law": _law(R, "p_thesis_nn_gain", ref),
            "none_matches": all(abs(abs(r["L_diag"]) - abs(L_th)) > GAIN_TOLERANCE for r in models),
            "control_period": runs[0]["control_period"]}


def _measure_nn_P(R: ReportRuns) -> dict[str, Any] | None:
    """NN: the smallest eigenvalue of our final P_DARE (bounded below by Q) vs the thesis's P."""
    for model in ("thesis", "consistent"):
        if (run := R.get("linear_1_target", f"nn_{model}")) is None:
            continue
        s, m = run
        P = np.asarray(m["info_P"])[-1]
        mins = [float(np.min(np.linalg.eigvalsh(p))) for p in P if np.isfinite(p).all()]
        if not mins:
            continue
        q = _isotropic(_run_param(s, "Q"))
        P_th = [0.5 * (r["P"][0][0] + r["P"][1][1]) for k in ("table_4_3_nn_linear_1_target",
                                                              "table_4_4_nn_linear_3_targets")
                for r in R.thesis[k]]
        return {"model": model, "min_eig": min(mins), "q": q, "P_thesis": float(np.mean(P_th))}
    return None


def _measure_pi_consistent(R: ReportRuns) -> dict[str, Any] | None:
    """PI with the consistent model: the norms of the final gains (the CARE fixes ‖K‖₂ = √(q/r))."""
    if (run := R.get("linear_1_target", "pi_consistent")) is None:
        return None
    s, m = run
    G = np.asarray(m["info_gain"])[-1]
    q, r = _isotropic(_run_param(s, "Q")), _isotropic(_run_param(s, "R"))
    c = R.thesis["conditions"]
    return {"norms": [float(np.linalg.norm(g, 2)) for g in G],
            "K_norm": float(np.sqrt(q / r)) if q is not None and r is not None else None,
            "thesis_gain": care_gain(c["kp"], c["Q"], c["R"])}


def _measure_convergence(R: ReportRuns) -> dict[str, Any] | None:
    """How fast the targets, and the generalized centroids over the second half of the run (after
    the start-up transient), move on one linear target."""
    sk = {v: k for k, v in R.scenarios.items()}.get("linear_1_target")
    run = next((r for (k, _), r in R.runs.items() if k == sk), None)
    if run is None:
        return None
    s, m = run
    tv = np.linalg.norm(np.asarray(m["target_velocities"]), axis=-1)
    c = np.asarray(m["gen_centroids"])
    vc = np.linalg.norm(np.diff(c, axis=0), axis=-1) / s["control_period"]
    return {"target_speed": float(tv.mean()), "centroid_speed": float(np.median(vc[len(vc) // 2:]))}


def _measure_shared_offdiagonals(R: ReportRuns) -> dict[str, Any] | None:
    """In the thesis's data: how many agents' off-diagonal P entries the PI and NN tables share."""
    pairs = []
    for (na, ka), (nb, kb) in ((("4.1", "table_4_1_pi_linear_1_target"), ("4.3", "table_4_3_nn_linear_1_target")),
                               (("4.2", "table_4_2_pi_linear_3_targets"), ("4.4", "table_4_4_nn_linear_3_targets"))):
        a = {r["agent"]: r["P"][0][1] for r in R.thesis[ka]}
        b = {r["agent"]: r["P"][0][1] for r in R.thesis[kb]}
        common = sorted(set(a) & set(b))
        pairs.append({"tables": (na, nb), "equal": sum(a[i] == b[i] for i in common), "of": len(common)})
    return {"pairs": pairs}


_MEASURES = [("pi_thesis", _measure_pi_thesis), ("pi_thesis_j0", _measure_pi_j0), ("cortes", _measure_cortes),
             ("nn", _measure_nn), ("nn_P", _measure_nn_P), ("pi_consistent", _measure_pi_consistent),
             ("convergence", _measure_convergence), ("shared_offdiagonals", _measure_shared_offdiagonals)]


# ---- stage 3: render, one function per section
def render_header(R: ReportRuns) -> list[str]:
    """Title, run conditions against the thesis's, and the shortened-run warning."""
    first, cond = R.first, R.thesis["conditions"]
    T = R.duration if R.duration is not None else first.get("duration")
    L = ["# maacc-mj reproduction of Adepegba (2016), chapter 4\n",
         (f"Generated by `maacc-mj reproduce`. Every figure below is read from the run folders in "
          f"this directory or from the thesis's published tables (`maacc_mj/data/thesis_tables.json`); "
          f"none is typed in. Duration {T} s (thesis: {cond['duration_s']:g} s), control period "
          f"{first.get('control_period')} s (thesis: {cond['control_period_s']:g} s), physics step "
          f"{first.get('physics_step')} s, seed {first.get('seed')}; versions "
          f"{json.dumps(first.get('versions', {}))}.\n")]
    if T is not None and T < cond["duration_s"]:
        L.append(f"**Shortened run ({T} s instead of {cond['duration_s']:g} s): energies are not comparable "
                 f"with the thesis's {cond['duration_s']:g} s totals except for their dominant first seconds.**\n")
    return L


def render_methods(R: ReportRuns) -> list[str]:
    """The methods run, with their parameters, and what the error models are."""
    L = ["## Methods and options\n", "| key | controller | parameters |\n|---|---|---|"]
    L += [f"| {mk} | `{cname}` | `{json.dumps(params)}` |" for mk, (cname, params) in R.methods.items()]
    L.append("\nError models (SPEC §4.1): `consistent` — A = 0, B = J_ii − I (what the cells really do "
             "with frozen neighbours); `thesis` — B = (2I + J_ii)(J_ii − I), A = s_i B, "
             "s_i = k_p + ṁ_i/m_i (eqs. 3.13–3.15, kept to reproduce the tables). All learners use "
             "`data_source = model` (the local linear model is excited, as in the thesis's MATLAB).\n")
    return L


def render_energy_tables(C: Comparisons) -> list[str]:
    """Table 4.5 sections: team energies, ours beside the thesis's."""
    L: list[str] = []
    for title, rows in C.energy:
        L.append(f"\n## Table 4.5 — team energy, learners with the {title}\n")
        L.append("| scenario | PI (ours) | PI (thesis) | Δ | NN (ours) | NN (thesis) | Δ | CORTES (ours) | "
                 "CORTES (thesis) | Δ | NN vs PI ours / thesis | CORTES vs NN ours / thesis |")
        L.append("|---|" + "---|" * 11)
        for r in rows:
            L.append(f"| {r['table_key']} | {_f(r['pi'])} | {_f(r['pi_thesis'])} | {_pctf(r['pi_pct'])} | "
                     f"{_f(r['nn'])} | {_f(r['nn_thesis'])} | {_pctf(r['nn_pct'])} | {_f(r['cortes'])} | "
                     f"{_f(r['cortes_thesis'])} | {_pctf(r['cortes_pct'])} | {_pctf(r['nn_vs_pi'])} / "
                     f"{_pctf(r['nn_vs_pi_thesis'])} | {_pctf(r['cortes_vs_nn'])} / "
                     f"{_pctf(r['cortes_vs_nn_thesis'])} |")
    return L


def render_learner_tables(C: Comparisons) -> list[str]:
    """Tables 4.1–4.4 sections: per agent P, gain, u(T) and convergence time, ours and the thesis's."""
    L: list[str] = []
    for sec in C.learners:
        g = sec["g"]
        L.append(f"\n## Table {sec['num']} — {sec['method'].upper()}, {sec['table_key']}, "
                 f"{sec['model']} error model\n")
        conv = ("u = −K e" if g == "K" else "u = L e")
        L.append(f"Ours: {conv}; P = the last freshly learned P; gain and u at t = T; convergence = "
                 f"first time after which ‖c̃_i − p_i‖ < {sec['threshold']} m for good. Thesis: as printed "
                 f"(its gain sign convention differs, its convergence time has no stated threshold).\n")
        L.append(f"| agent | P ours | P thesis | {g} ours | {g} thesis | u(T) ours | u thesis | "
                 f"conv. ours (s) | conv. thesis (s) |")
        L.append("|---|---|---|---|---|---|---|---|---|")
        for a in sec["agents"]:
            P_th, g_th = a["P_thesis"], a["gain_thesis"]
            L.append(f"| {a['agent']} | {_mat(a['P'])} | {_mat(P_th) if P_th is not None else '—'} | "
                     f"{_mat(a['gain'])} | {_mat(g_th) if g_th is not None else '—'} | "
                     f"({_f(a['u'][0])}, {_f(a['u'][1])}) | "
                     f"{tuple(a['u_thesis']) if a['u_thesis'] is not None else '—'} | {_f(a['conv'], '{:.0f}')} | "
                     f"{a['conv_thesis'] if a['conv_thesis'] is not None else '—'} |")
    return L


def render_diagnostics(C: Comparisons) -> list[str]:
    """The learner diagnostics table (every run)."""
    L = ["\n## Learner diagnostics (every run)\n",
         ("| scenario | method | team energy | max rel. error of P vs SciPy ARE | skipped (step, agent) pairs "
          "| final max ‖e‖ (m) | H_norm mean | wall (s) |"),
         "|---|---|---|---|---|---|---|---|"]
    for r in C.diagnostics:
        L.append(f"| {r['scenario']} | {r['method']} | {_f(r['team_energy'])} | "
                 f"{_f(r['max_are_rel_error'], '{:.2e}')} | {r['skipped_steps']} | "
                 f"{_f(r['final_max_error'], '{:.2e}')} | {_f(r['H_norm_mean'])} | {_f(r['wall_time_s'], '{:.2f}')} |")
    return L


def _say_law(law: dict[str, Any] | None, fallback: str) -> str:
    if law is None:
        return fallback
    return (f"a plain proportional law u = {law['gain']:.4f} e on the same centroid (`{law['key']}`) gives "
            f"{law['E']:.4f}, {_pctf(law['pct'])} from the thesis's column")


def _say_pi_thesis(f: dict[str, Any]) -> str:
    text = f"- **PI, thesis model, one linear target: {f['E']:.4f} vs the thesis's {f['ref']} ({_pctf(f['pct'])}).** "
    W, tol = f"{f['window_s']:g}", f"{f['tol']:g}"
    if f["ideal"] is not None:
        k, kp, q, r = f["ideal"]
        text += (f"The thesis model's CARE gain is u = (√(s² + q/r) − s) e — {k:.4f} e at this run's "
                 f"s = k_p = {kp:g} (ṁ_i = 0), Q = {_times(q, 'I')}, R = {_times(r, 'I')} — only where "
                 f"B_i = (2I + J_ii)(J_ii − I) is negative definite (SPEC §4.1). At the thesis's initial "
                 f"configuration some J_ii have eigenvalues above 1, B_i is indefinite, and the CARE gain along "
                 f"that direction is large: {f['n_far_early']} of the {f['n_early']} (step, agent) gains in the "
                 f"first {W} s differ from {k:.4f} by more than {tol} (largest σ_max(K) {f['gmax_early']:.3f}), "
                 f"and the first {W} s carry {f['E_early']:.4f} of the energy. Over the whole run "
                 f"{f['n_far']} of {f['n']} gains are off {k:.4f} by > {tol}. ")
    else:
        text += (f"(Q or R is not a multiple of I here, so there is no closed-form CARE gain to compare the "
                 f"learned ones with.) The first {W} s carry {f['E_early']:.4f} of the energy (largest "
                 f"σ_max(K) {f['gmax_early']:.3f}). ")
    law = _say_law(f["law"], "a plain proportional law at the thesis model's ideal CARE gain reproduces the "
                             "thesis's column (SPEC §6)")
    return (text + law[0].upper() + law[1:] + ", so the thesis's tables behave as if J_ii ≈ 0 (its Jacobian "
            "3.18 is wrong, SPEC §3) — with the correct Jacobians the thesis model does not give that energy.")


def _say_pi_j0(f: dict[str, Any]) -> str:
    gains = f"its learned gains have σ_max(K) {f['g_min']:.4f}–{f['g_max']:.4f} (median {f['g_median']:.4f})"
    if f["ideal"] is not None:
        k, kp = f["ideal"][0], f["ideal"][1]
        gains += f", the CARE gain √(s² + q/r) − s = {k:.4f} at s = k_p = {kp:g} being the ṁ_i = 0 value"
    return (f"- **Diagnostic `pi_thesis_j0` (the thesis model evaluated with J_ii = 0, i.e. A = sB, "
            f"B = −2I):** team energy {f['E']:.4f} vs the thesis's {f['ref']} ({_pctf(f['pct'])}) on one "
            f"linear target — the thesis's PI column is what its model gives when the Jacobian "
            f"blocks vanish; {gains}.")


def _say_cortes(f: dict[str, Any]) -> str:
    share = ("" if f["share"] is None else
             f" Energies are dominated by the first seconds (this run spends {100 * f['share']:.0f} % of its "
             f"energy in the first {f['window_s']:g} s), so the initial gain k_p + ṁ/m decides them.")
    return (f"- **CORTES-CVT, one linear target: {f['E']:.4f} vs {f['ref']} ({_pctf(f['pct'])}).** We use the "
            f"corrected ∂tφ (SPEC §1: the thesis squares the offsets) and the edge-integral Jacobians "
            f"(SPEC §6 gives the value expected with them).{share}")


def _say_nn(f: dict[str, Any]) -> str:
    bits = "; ".join(f"`{r['key']}` {r['E']:.4f} (final mean L diagonal {r['L_diag']:+.4f})" for r in f["runs"])
    Lm = abs(f["L_thesis"])
    verdict = (f"neither error model gives a |L| ≈ {Lm:.2f} law" if f["none_matches"] else
               f"an error model gives a final mean |L| within {GAIN_TOLERANCE:g} of the thesis's {Lm:.4f}")
    law = _say_law(f["law"], "a plain proportional law at the thesis's |L| reproduces the NN column (SPEC §6)")
    tail = ("; so the thesis's NN numbers cannot be reproduced by a correct DARE learner on its model. "
            "The NN column is therefore not matched." if f["none_matches"] else ".")
    return (f"- **NN, one linear target:** thesis {f['ref']} with L ≈ {f['L_thesis']:+.4f} (as printed); ours "
            f"{bits}. Our NN is the exact ZOH discretization of the model over the {f['control_period']:g} s "
            f"control period and the DARE gain −(R + BᵀPB)⁻¹BᵀPA of it; {verdict}, while {law}{tail}")


def _say_nn_P(f: dict[str, Any]) -> str:
    q = f["q"]
    if q is None:
        bound = f"{f['min_eig']:.4f} (Q is not a multiple of I here: P ⪰ Q is the bound)"
    elif f["min_eig"] >= q - 1e-9:
        bound = (f"{f['min_eig']:.4f} ≥ {q:g}, as it must be: a DARE solution with Q = {_times(q, 'I')} has "
                 f"P ⪰ {_times(q, 'I')}")
    else:
        bound = (f"{f['min_eig']:.4f} < {q:g}, which a DARE solution with Q = {_times(q, 'I')} cannot have "
                 f"(P ⪰ {_times(q, 'I')}): a learner failure")
    return (f"- **NN P ({f['model']} model):** smallest eigenvalue of our final P_DARE over agents is {bound} "
            f"(P = Q + AᵀPA − …). The thesis's P_DARE ≈ {f['P_thesis']:.2f} I (Tables 4.3–4.4) cannot be a "
            f"DARE solution; it behaves like P − Q. Our NN gain is L = −(R + BᵀPB)⁻¹BᵀPA (the thesis's "
            f"4.34 is the CT formula) and its actor update is a relaxation, not 4.32 (which diverges).")


def _say_pi_consistent(f: dict[str, Any]) -> str:
    k = f["K_norm"]
    fixed = "K*ᵀRK* = Q" + ("" if k is None else f", so ‖K*‖₂ = √(q/r) = {k:g}")
    near = "" if k is None else f"u ≈ {_times(k, 'e')} near a CVT, "
    return (f"- **PI gain with the consistent model:** the CARE of (0, J_ii − I) has {fixed}; our "
            f"final gains have ‖K‖₂ = {', '.join(f'{n:.4f}' for n in f['norms'])} ({near}not "
            f"{f['thesis_gain']:.3f} e). The gain is fixed by the error model, not by the learner: the "
            f"learner reproduces SciPy's CARE to the relative error listed above.")


def _say_convergence(f: dict[str, Any]) -> str:
    return ("- **Convergence time:** the thesis does not state its threshold; ours is the first time after "
            "which ‖c̃_i − p_i‖ stays below the scenario's `sim.error_threshold` (given in each table), on "
            "the generalized centroid. With a moving target the error never settles to 0 (on one linear "
            f"target the target moves at {f['target_speed']:.2g} m/s and the generalized centroids still at a "
            f"median {f['centroid_speed']:.2g} m/s over the second half of the run), so a tight threshold "
            "may give '—'.")


def _say_shared_offdiagonals(f: dict[str, Any]) -> str:
    counts = ", ".join(f"{p['tables'][0]} and {p['tables'][1]}: {p['equal']} of {p['of']} agents"
                       for p in f["pairs"])
    return (f"- **The thesis's PI and NN tables share off-diagonal P entries agent by agent** ({counts} "
            f"equal as printed) though they come from two different learners; ours are independent results "
            f"of two different learners.")


_SAYINGS = {"pi_thesis": _say_pi_thesis, "pi_thesis_j0": _say_pi_j0, "cortes": _say_cortes, "nn": _say_nn,
            "nn_P": _say_nn_P, "pi_consistent": _say_pi_consistent, "convergence": _say_convergence,
            "shared_offdiagonals": _say_shared_offdiagonals}


def render_differences(C: Comparisons, notes: Sequence[str] = ()) -> list[str]:
    """"Differences from the thesis, and why": one bullet per measured finding, then the notes."""
    L = ["\n## Differences from the thesis, and why\n"]
    L += [_SAYINGS[name](f) for name, f in C.findings.items()]
    L += [f"- {n_}" for n_ in notes]
    return L


def render_figures(R: ReportRuns) -> list[str]:
    """Links to the figures (paths relative to the report)."""
    if not R.figures:
        return []
    L = ["\n## Figures\n"]
    for f in R.figures:
        rel = Path(f).relative_to(R.out) if Path(f).is_relative_to(R.out) else Path(f)
        L.append(f"![{rel}]({rel})")
    return L


# ---- stage 4: write
def write_markdown(path: Path, sections: Sequence[Sequence[str]]) -> Path:
    """Join the rendered sections' lines and write them atomically."""
    text = "\n".join(line for sec in sections for line in sec) + "\n"
    atomic_write(path, lambda fh: fh.write(text))
    return path


def write_report(out_dir: str | Path, runs: Mapping[tuple[str, str], Path], *,
                 scenarios: Mapping[str, str], methods: Mapping[str, tuple[str, dict[str, Any]]],
                 duration: float | None, figures: Sequence[Path] = (), notes: Sequence[str] = ()) -> Path:
    """``REPORT.md`` from finished run folders ``runs[(scenario_key, method_key)]``.

    ``scenarios``: key → thesis-table key (``linear_1_target`` ...) ; ``methods``: key →
    (controller name, parameters). The method keys ``pi_thesis``, ``nn_thesis``, ``pi_consistent``,
    ``nn_consistent``, ``cortes``, the diagnostics ``pi_thesis_j0``, ``nn_thesis_j0`` and the
    reference proportional laws ``p_care_gain``, ``p_thesis_nn_gain`` are recognised for the
    thesis comparison. Stages: :func:`collect_report_runs` → :func:`compare_with_thesis` →
    ``render_*`` (one per section) → :func:`write_markdown`.
    """
    R = collect_report_runs(out_dir, runs, scenarios=scenarios, methods=methods, duration=duration,
                            figures=figures, notes=notes)
    C = compare_with_thesis(R)
    return write_markdown(R.out / "REPORT.md", [
        render_header(R), render_methods(R), render_energy_tables(C), render_learner_tables(C),
        render_diagnostics(C), render_differences(C, R.notes), render_figures(R)])
