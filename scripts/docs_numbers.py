"""The figures README.md and docs/ publish, computed by the code (``make docs``).

Every number in the documentation that a run can produce is a *figure* here: a function that
runs what it needs and returns its values (plain floats), and a function that renders them
as the markdown text the documents show between marker comments::

    <!-- docs-numbers:NAME -->text written by this script<!-- /docs-numbers -->

``python scripts/docs_numbers.py`` computes every figure, writes the values to
``docs/numbers.json`` (with the versions and machine they were computed on) and rewrites
every marked block from them. ``--only NAME`` recomputes some, ``--from-cache`` only
re-renders the documents from ``docs/numbers.json``, ``--check`` recomputes and reports the
figures that moved without writing anything (exit 1).

``tests/test_docs_numbers.py`` checks that every block is exactly the rendering of the cached
values (so a hand edit fails), and recomputes the cheap figures — and a representative subset
of the expensive one, the gains study of docs/sweeps.md — against the cache within each
figure's tolerance (:attr:`Figure.rtol`, :attr:`Figure.atol`). Timings are machine-dependent
and are not figures: the documents say beside them which machine measured them.
"""
from __future__ import annotations

import argparse
import copy
import csv
import functools
import json
import math
import platform
import re
import sys
import tempfile
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
CACHE = ROOT / "docs" / "numbers.json"
DOCUMENTS = ("README.md", "docs/*.md")
MARKER = re.compile(r"<!-- docs-numbers:([A-Za-z0-9_.-]+) -->(.*?)<!-- /docs-numbers -->", re.S)

Values = dict[str, Any]


@dataclass(frozen=True)
class Figure:
    """One published figure: ``compute() -> values``, ``render(values) -> markdown``.

    ``rtol``/``atol``: how far a recomputation may be from the cached values (on every number
    in them) and still be the published figure. ``why``: the reason for that tolerance.
    ``cheap``: the test recomputes it (seconds); otherwise ``subset`` recomputes part of it
    for real and the test compares that part."""

    name: str
    compute: Callable[[], Values]
    render: Callable[[Values], str]
    rtol: float = 1e-3
    atol: float = 0.0
    why: str = ("team energies of deterministic runs: the spread across BLAS kernels and CPUs is "
                "≈ 1e-12 relative; published at 4 significant figures")
    cheap: bool = True
    subset: Callable[[], Values] | None = None


FIGURES: dict[str, Figure] = {}


Compute = Callable[[], Values]


def figure(name: str, render: Callable[[Values], str], **kw: Any) -> Callable[[Compute], Compute]:
    def deco(fn: Callable[[], Values]) -> Callable[[], Values]:
        FIGURES[name] = Figure(name, fn, render, **kw)
        return fn
    return deco


# ------------------------------------------------------------------------------------ runs
def _key(d: Mapping[str, Any] | None) -> str:
    return json.dumps(dict(d or {}), sort_keys=True)


@functools.cache
def _run_full(scenario: str, controller: str, params: str = "{}", overrides: str = "{}",
              seed: int | None = None) -> tuple[dict[str, Any], dict[str, Any]]:
    """One run's (summary, metrics) (memoised: figures that share a run share it)."""
    import warnings

    from maacc_mj.runner import run
    from maacc_mj.scenario import load_scenario

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # a clamp is recorded in summary["clamped"] / ["clamping"]
        r = run(load_scenario(scenario, json.loads(overrides)), controller,
                params=json.loads(params) or None, progress=False,
                **({} if seed is None else {"seed": seed}))
    return dict(r.summary), dict(r.metrics)


def _run(scenario: str, controller: str, params: str = "{}", overrides: str = "{}") -> dict[str, Any]:
    """One run's summary (memoised with :func:`_run_full`)."""
    return _run_full(scenario, controller, params, overrides)[0]


def energy(scenario: str, controller: str, params: Mapping[str, Any] | None = None,
           overrides: Mapping[str, Any] | None = None) -> float:
    return float(_run(scenario, controller, _key(params), _key(overrides))["team_energy"])


THESIS = {"thesis_one_target_linear": ("linear_1_target", "one target, linear"),
          "thesis_three_targets_linear": ("linear_3_targets", "three targets, linear"),
          "thesis_one_target_oscillating": ("oscillating_1_target", "one target, oscillating")}


def _f4(x: float) -> str:
    return f"{x:.4f}"


def sci(x: float, digits: int = 1) -> str:
    """``6.0e-4``, not ``6.0e-04``."""
    m, e = f"{x:.{digits}e}".split("e")
    return f"{m}e{int(e)}"


# ------------------------------------------------------------------ README: against the thesis
def _thesis_table(v: Values) -> str:
    head = ("| scenario | CORTES-CVT ours | thesis | PI, thesis model at J_ii = 0 | thesis PI | "
            "NN (consistent model) | thesis NN |\n|---|---|---|---|---|---|---|\n")
    rows = []
    for sname, (_, label) in THESIS.items():
        r = v[sname]
        rows.append(f"| {label} | {_f4(r['cortes'])} | {r['cortes_thesis']} | {_f4(r['pi_thesis_j0'])} | "
                    f"{r['pi_thesis']} | {_f4(r['nn_consistent'])} | {r['nn_thesis']} |")
    return "\n" + head + "\n".join(rows) + "\n"


@figure("thesis-energy-table", _thesis_table,
        why="deterministic runs; the learners' gains are Riccati solutions to 1e-7, so their "
            "energies move like the fixed laws' (≈ 1e-12 across machines); 4 significant figures")
def thesis_energy_table() -> Values:
    from maacc_mj.reports import thesis_tables

    T = thesis_tables()["table_4_5_team_energy"]
    out: Values = {}
    for sname, (tk, _) in THESIS.items():
        out[sname] = {"cortes": energy(sname, "cortes"),
                      "pi_thesis_j0": energy(sname, "maacc_pi", {"error_model": "thesis_j0"}),
                      "nn_consistent": energy(sname, "maacc_nn", {"error_model": "consistent"}),
                      "cortes_thesis": T[tk]["cortes_cvt"], "pi_thesis": T[tk]["maacc_rl_pi"],
                      "nn_thesis": T[tk]["maacc_rl_nn"]}
    return out


def _j0_render(v: Values) -> str:
    lin = max(abs(v["thesis_one_target_linear"]), abs(v["thesis_three_targets_linear"]))
    return (f"PI team energy within {100 * lin:.1f} % of Table 4.5 on the linear scenarios, "
            f"{100 * v['thesis_one_target_oscillating']:+.0f} % on the oscillating one")


@figure("pi-j0-vs-thesis", _j0_render, atol=1e-4, why="ratios of deterministic energies (≈ 1e-12)")
def pi_j0_vs_thesis() -> Values:
    t = thesis_energy_table()
    return {s: t[s]["pi_thesis_j0"] / t[s]["pi_thesis"] - 1.0 for s in THESIS}


@figure("cortes-one-target", lambda v: _f4(v["energy"]))
def cortes_one_target() -> Values:
    return {"energy": energy("thesis_one_target_linear", "cortes")}


@figure("cortes-one-target-short", lambda v: f"{v['energy']:.2f}")
def cortes_one_target_short() -> Values:
    return cortes_one_target()


KV = {"agents.kv": 2000.0}
KV_FINE = {"agents.kv": 2000.0, "sim.physics_step": 0.0005}


def _kv_render(v: Values) -> str:
    return (f"with a near-ideal actuator (`--set agents.kv=2000 --set sim.physics_step=0.0005`, "
            f"τ = 0.5 ms; the finer step lets the walls hold the same speeds) the same run gives "
            f"{_f4(v['fine'])} — at the default 5 ms step such a stiff actuator is held to "
            f"{v['bound']:.2g} m/s, {v['clamped']} commands are clamped (a warning; "
            f"`summary.json` says `clamped = true` and counts them in `clamping`) and the run gives "
            f"{_f4(v['default_step'])} —")


@figure("kv2000", _kv_render)
def kv2000() -> Values:
    s = _run("thesis_one_target_linear", "cortes", "{}", _key(KV))
    return {"fine": energy("thesis_one_target_linear", "cortes", overrides=KV_FINE),
            "default_step": float(s["team_energy"]), "clamped": int(s["clamping"]["commands"]),
            "bound": float(s["clamping"]["speed_bound"])}


def _learner_energy(name: str, scenario: str, controller: str, params: Mapping[str, Any], fmt: str = "{:.2f}") -> None:
    def compute() -> Values:
        return {"energy": energy(scenario, controller, params)}
    FIGURES[name] = Figure(name, compute, lambda v: fmt.format(v["energy"]),
                           why="a learner whose gains are Riccati solutions to ≤ 1e-7; 3 significant "
                               "figures published")


_learner_energy("pi-thesis-noguard", "thesis_one_target_linear", "maacc_pi",
                {"error_model": "thesis", "require_ascent": False})
_learner_energy("pi-thesis-j0", "thesis_one_target_linear", "maacc_pi", {"error_model": "thesis_j0"}, "{:.4f}")
_learner_energy("pi-thesis-guard", "thesis_one_target_linear", "maacc_pi", {"error_model": "thesis"})
_learner_energy("pi-consistent-noguard", "thesis_one_target_linear", "maacc_pi",
                {"error_model": "consistent", "require_ascent": False})
_learner_energy("pi-consistent-guard", "thesis_one_target_linear", "maacc_pi", {"error_model": "consistent"})
_learner_energy("pi-consistent-noguard-osc", "thesis_one_target_oscillating", "maacc_pi",
                {"error_model": "consistent", "require_ascent": False})
_learner_energy("pi-consistent-guard-osc", "thesis_one_target_oscillating", "maacc_pi",
                {"error_model": "consistent"})


@figure("learner-are-error", lambda v: f"≈ {sci(v['pi'], 0)} for PI, ≈ {sci(v['nn'], 0)} for NN",
        rtol=0.0, atol=1e-6, why="differences of nearly equal matrices at round-off: the order of magnitude "
                                 "is published, and checked only to stay below 1e-6")
def learner_are_error() -> Values:
    """The worst relative error of the learned P against SciPy's Riccati solution over the
    thesis runs (consistent model), per learner."""
    out: Values = {}
    for key, c in (("pi", "maacc_pi"), ("nn", "maacc_nn")):
        out[key] = max(float(_run(sname, c, _key({"error_model": "consistent"}))["max_are_rel_error"])
                       for sname in THESIS)
    return out


@figure("nn-p-lambda-min", lambda v: f"{v['lambda_min']:.2f}",
        why="the smallest eigenvalue of Riccati solutions learned to ≤ 1e-7 in deterministic runs; "
            "3 significant figures published")
def nn_p_lambda_min() -> Values:
    """The smallest eigenvalue of every freshly learned NN (DARE) P (status 0) over the three
    thesis runs, with either error model (the consistent runs are those of learner-are-error)."""
    import numpy as np

    per: Values = {}
    for sname in THESIS:
        for model in ("thesis", "consistent"):
            m = _run_full(sname, "maacc_nn", _key({"error_model": model}), "{}")[1]
            ok = np.asarray(m["info_status"]) == 0
            per[f"{sname}|{model}"] = float(np.linalg.eigvalsh(np.asarray(m["info_P"])[ok]).min())
    return {"lambda_min": min(per.values()), "per_run": per}


def _plant_turns(v: Values) -> str:
    return f"{100 * v['lo']:.1f}–{100 * v['hi']:.1f} %"


@figure("plant-turns-gain-error", _plant_turns, rtol=1e-2, atol=1e-4,
        why="plant learning from deterministic MuJoCo rollouts (no random streams: turns use fixed "
            "sinusoids); a least-squares fit on them moves like the physics (≈ 1e-9); 2 significant "
            "figures of a percentage published")
def plant_turns_gain_error() -> Values:
    """PI learning from the MuJoCo vehicles in turns (`data_source = "plant"`, K₀ = −0.5 I) at
    the Lloyd CVT of static_density: each agent's relative gain error against the consistent
    model's CARE gain (step 0; tests/controllers/test_learned_physics.py runs the same set-up
    for 20 s — the gains are learned once at t = 0, so a 1 s run gives the same errors)."""
    import warnings

    from maacc_mj.runner import run
    from maacc_mj.scenario import load_scenario

    cvt = _run_full("static_density", "lloyd", "{}", "{}")[1]["positions"][-1].tolist()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        m = run(load_scenario("static_density", {"agents.positions": cvt, "sim.duration": 1.0}), "maacc_pi",
                params={"data_source": "plant", "learning": "turns", "K0": -0.5, "relearn_period": 10_000},
                progress=False).metrics
    err = [float(x) for x in m["info_gain_rel_err"][0]]
    return {"lo": min(err), "hi": max(err), "per_agent": err,
            "status": [int(x) for x in m["info_status"][0]]}


def _random_team(n: int, seed: int) -> list[list[float]]:
    """n positions uniform in the thesis harbour, 5 cm inside its edges (as in
    tests/controllers/test_learned_physics.py)."""
    import numpy as np

    from maacc_mj.scenario import load_scenario

    ws = load_scenario("static_density").workspace
    rng = np.random.default_rng(seed)
    v = np.asarray(ws.vertices)
    pts = rng.uniform(v.min(axis=0), v.max(axis=0), (20 * n, 2))
    return ws.project_inside(pts[ws.contains(pts, 0.0)][:n], margin=0.05).tolist()


ASCENT_N, ASCENT_SEED, ASCENT_LONG = 128, 1, 20.0


def _ascent_runs(long: float) -> Values:
    """maacc_pi on static_density from 128 random positions (seed 1), Δ = 0.1 s: with the ascent
    guard for 3 s, without it for ``long`` s (its first 3 s are the 3-s run's)."""
    import warnings

    import numpy as np
    from scipy.spatial.distance import pdist

    from maacc_mj.loop import ClosedLoop
    from maacc_mj.partition import compute_coverage
    from maacc_mj.runner import run
    from maacc_mj.scenario import load_scenario

    pos = _random_team(ASCENT_N, ASCENT_SEED)

    def go(guard: bool, duration: float) -> tuple[Any, Any]:
        sc = load_scenario("static_density", {"agents.positions": pos, "sim.control_period": 0.1,
                                              "sim.duration": duration})
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            return sc, run(sc, "maacc_pi", params={"require_ascent": guard}, progress=False).metrics

    _, g = go(True, 3.0)
    sc, u = go(False, long)
    t, H = np.asarray(u["t"]), np.asarray(u["H_norm"])
    d = np.array([pdist(p).min() for p in u["positions"]])
    first3, i1, i3 = t <= 3.0 + 1e-9, int(np.searchsorted(t, 1.0 - 1e-9)), int(np.searchsorted(t, 3.0 - 1e-9))
    loop = ClosedLoop(sc)
    cs = compute_coverage(np.asarray(u["positions"][i1]), sc.workspace, loop.density(*loop.world.targets(t[i1])),
                          sensing=loop.sensing)
    diag = [k for k, (i, j) in enumerate(cs.jac_pairs) if i == j]
    over = int(sum(np.linalg.eigvals(cs.jac_blocks[k]).real.max() > 1.0 for k in diag))
    gH = np.asarray(g["H_norm"])
    gd = np.array([pdist(p).min() for p in g["positions"]])
    return {"over": over, "h_max3": float(H[first3].max()), "h3": float(H[i3]),
            "g_h0": float(gH[0]), "g_h3": float(gH[-1]),
            "g_fall": float(np.max(np.maximum.accumulate(gH) - gH)),
            "g_closer": bool(gd.min() < gd[0]),
            "g_refused": float(np.mean(np.asarray(g["info_status"]) == 6)),
            **({"long": long, "h_low": float(H.min()), "closest": float(d.min())} if long > 3.0 else {})}


def _ascent(v: Values) -> str:
    mono = "rises monotonically" if v["g_fall"] <= 1e-9 else f"rises (falling by at most {sci(v['g_fall'])})"
    closer = "some pair gets closer than at the start" if v["g_closer"] else "no pair gets closer than at the start"
    return (f"On the static density from {ASCENT_N} random positions (Δ = 0.1 s) {v['over']} of {ASCENT_N} agents had "
            f"such a J_ii at t = 1 s; H_norm rose to {v['h_max3']:.4f} and fell ({v['h3']:.4f} at 3 s, "
            f"{v['h_low']:.3f} within {v['long']:.0f} s) while agents closed in on each other "
            f"({1e3 * v['closest']:.1f} mm). With the guard H_norm {mono} ({v['g_h0']:.4f} → {v['g_h3']:.4f} in "
            f"3 s), {closer}, and {100 * v['g_refused']:.0f} % of the (step, agent) learns are refused.")


def ascent_study_subset() -> Values:
    """The 3-s runs for real (with and without the guard), ≈ 2 s: every value but the long
    run's lowest H and closest pair."""
    return _ascent_runs(3.0)


FIGURES["ascent-128"] = Figure(
    "ascent-128", lambda: _ascent_runs(ASCENT_LONG), _ascent, rtol=1e-3, cheap=False, subset=ascent_study_subset,
    why="deterministic runs (the learner's exploration is seeded) of learned gains to ≤ 1e-7; H_norm at 4 "
        "significant figures, counts exact")


# ------------------------------------------------------------------------ docs/faults.md
def _fault_scenario(agent: int, *, silent: bool, announce: bool = False, duration: float | None = None,
                    reference: str | None = None) -> Any:
    from maacc_mj.scenario import load_scenario, parse_scenario

    raw = copy.deepcopy(dict(load_scenario("static_density").raw))
    raw["faults"] = [{"at": 40.0, "agent": agent, "kind": "loss", **({"announce": True} if announce else {})}]
    if silent or announce:
        raw["execution"] = {"mode": "distributed", **({"reference": reference} if reference else {})}
    if silent:
        raw["comms"] = {"timeout": 3.0}
    if duration is not None:
        raw["sim"] = {**raw["sim"], "duration": duration}
    return parse_scenario(raw, "static_density+loss")


def _fault_run(agent: int, **kw: Any) -> Any:
    from maacc_mj.runner import run

    return run(_fault_scenario(agent, **kw), "lloyd", progress=False)


def _row(label: str, r: Values) -> str:
    return (f"| {label} | {sci(r['final'])} m | {r['recovery']:.0f} s | {r['error_recovery']:.0f} s | "
            f"{r['loss']:.3f} s |")


def _faults_table(v: Values) -> str:
    return ("\n| who knows | final true max error | recovery (H within 1 %) | error < 0.01 m after | "
            "coverage loss vs ideal |\n|---|---|---|---|---|\n"
            + _row("centralized / announced", v["centralized"]) + "\n"
            + _row("silent, 3 s timeout", v["silent"]) + "\n")


@figure("faults-loss-table", _faults_table, rtol=1e-2, atol=1e-6,
        why="final errors ~1e-3 m are differences of nearby positions (relative spread ≈ 1e-9); "
            "times are whole control periods; published at 2–3 significant figures")
def faults_loss_table() -> Values:
    out: Values = {}
    for label, kw in (("centralized", {"silent": False}), ("silent", {"silent": True})):
        s = _fault_run(2, **kw).summary
        e, (f,) = s["effects"], s["effects"]["faults"]
        out[label] = {"final": e["true_final_max_error"], "recovery": f["recovery_time"],
                      "error_recovery": f["error_recovery_time"], "loss": e["coverage_loss"]}
    return out


def _below_from(t: Any, err: Any, thr: float) -> float | None:
    import numpy as np

    above = np.flatnonzero(np.asarray(err) >= thr)
    if len(above) == 0:
        return float(t[0])
    return float(t[above[-1] + 1]) if above[-1] + 1 < len(t) else None


def _survivor_error(sc: Any, summary: Mapping[str, Any]) -> float:
    """max ‖c̃ − p‖ of the survivors at their final positions, computed afresh (TIGHT_RTOL)."""
    import numpy as np

    from maacc_mj.loop import ClosedLoop
    from maacc_mj.partition import TIGHT_RTOL, compute_coverage

    live = np.array(summary["alive"])
    p = np.array(summary["final_positions"])[live]
    loop = ClosedLoop(sc)
    cs = compute_coverage(p, sc.workspace, loop.density(*loop.world.targets(sc.sim.duration)),
                          sensing=loop.sensing, rtol=TIGHT_RTOL)
    return float(np.max(np.linalg.norm(cs.gen_centroids - p, axis=1)))


def _faults_cvt(v: Values) -> str:
    a2, a1 = v["agent2"], v["agent1"]
    return (f"After a silent loss of agent 2 (`agent = 2`), the survivors end the 60 s run at "
            f"max ‖c̃ − p‖ = {sci(a2['final'])} m, computed afresh on their final positions "
            f"(below 5e-3 m from {a2['below_5e3']:.0f} s; tests/test_effects.py checks it); after "
            f"the loss of agent 1 instead they are slower — {sci(a1['final'])} m at 60 s, below "
            f"5e-3 m only from {a1['below_5e3']:.0f} s of a {a1['duration']:.0f} s run.")


@figure("faults-survivor-cvt", _faults_cvt, rtol=1e-2, atol=1e-6,
        why="errors of ~1e-3 m near a CVT, relative spread ≈ 1e-9; times are whole control periods")
def faults_survivor_cvt() -> Values:
    out: Values = {}
    for agent in (2, 1):
        sc = _fault_scenario(agent, silent=True, reference="none")
        from maacc_mj.runner import run

        s = run(sc, "lloyd", progress=False).summary
        long = _fault_scenario(agent, silent=True, reference="none", duration=100.0)
        r = run(long, "lloyd", progress=False)
        out[f"agent{agent}"] = {"final": _survivor_error(sc, s), "duration": 100.0,
                                "below_5e3": _below_from(r.metrics["t"], r.metrics["true_max_error"], 5e-3)}
    return out


@figure("faults-readme", lambda v: sci(v["silent"], 0), rtol=1e-2, atol=1e-6,
        why="as faults-loss-table")
def faults_readme() -> Values:
    return {"silent": faults_loss_table()["silent"]["final"]}


@functools.cache
def _effects(scenario: str, overrides: str = "{}") -> dict[str, Any]:
    return dict(_run(scenario, "cortes", "{}", overrides)["effects"])


def _tracking(v: Values) -> str:
    return (f"Measured on `thesis_one_target_noisy_tracking` (seed 0, {v['runs']} replays): average NEES "
            f"{v['anees']:.2f}, inside its 95 % interval [{v['lo']:.2f}, {v['hi']:.2f}] at "
            f"{100 * v['inside']:.0f} % of the {v['instants']} instants; position RMSE {1e3 * v['rmse_p']:.1f} mm "
            f"and velocity RMSE {1e3 * v['rmse_v']:.1f} mm/s against a raw σ of {1e3 * v['sigma']:.0f} mm; "
            f"coverage loss {v['loss']:.2g} s (of H_norm ≈ {v['h']:.2f} over 150 s) against the run that knows "
            f"the threat exactly. The scenario sets `process_noise = 0` because its threat does move at constant "
            f"velocity; with the default 1e-6 the same filter is conservative (average NEES "
            f"{v['anees_default_q']:.1f}, {_where(v['anees_default_q'], v['lo'], v['hi'])})")


def _where(x: float, lo: float, hi: float) -> str:
    return "outside the interval from below" if x < lo else "outside the interval from above" if x > hi \
        else "inside the interval"


@figure("faults-tracking", _tracking, rtol=1e-2, atol=1e-6,
        why="a seeded Kalman filter and Monte Carlo: the same random streams on every machine, the linear "
            "algebra to ≈ 1e-12; 2–3 significant figures published")
def faults_tracking() -> Values:
    e = _effects("thesis_one_target_noisy_tracking")
    tr, mc = e["tracking"], e["tracking"]["monte_carlo"]
    d = _effects("thesis_one_target_noisy_tracking", _key({"tracking.process_noise": 1e-6}))
    return {"runs": mc["runs"], "anees": mc["anees_mean"], "lo": mc["bounds_95"][0], "hi": mc["bounds_95"][1],
            "inside": mc["fraction_inside"], "instants": mc["instants"], "rmse_p": tr["rmse_position"],
            "rmse_v": tr["rmse_velocity"], "sigma": tr["measurement_sigma"], "loss": e["coverage_loss"],
            "h": e["H_norm_true_mean"], "anees_default_q": d["tracking"]["monte_carlo"]["anees_mean"]}


@figure("faults-tracking-readme", lambda v: f"{1e3 * v['rmse_p']:.1f} mm from {1e3 * v['sigma']:.0f} mm detections",
        rtol=1e-2, why="as faults-tracking")
def faults_tracking_readme() -> Values:
    tr = _effects("thesis_one_target_noisy_tracking")["tracking"]
    return {"rmse_p": tr["rmse_position"], "sigma": tr["measurement_sigma"]}


def _bundled(v: Values) -> str:
    a, c = v["loss"], v["comms"]
    settled = (f"largest true error {sci(c['final'])} m at the end (not settled below 0.01 m)" if c["settling"] is None
               else f"settled below 0.01 m from {c['settling']:.0f} s")
    return (f"Bundled scenarios (CORTES, 150 s): `thesis_one_target_agent_loss` — coverage loss {a['loss']:.2f} s "
            f"against five agents with perfect comms, {a['loss_opt']:.2f} s against the four survivors' optimum, "
            f"H_norm back within 1 % of it {a['recovery']:.0f} s after the loss, {100 * (a['ratio'] - 1):.0f} % more "
            f"energy; `thesis_one_target_lossy_comms` — {100 * c['delivered']:.0f} % of {c['sent']} messages "
            f"delivered, information {c['age']:.1f} s old on average, coverage loss {c['loss']:.2f} s and "
            f"{c['ratio']:.1f} × the energy of the ideal run (stale positions make the team jitter); {settled}.")


def _agent_loss() -> Values:
    a = _effects("thesis_one_target_agent_loss")
    return {"loss": a["coverage_loss"], "loss_opt": a["coverage_loss_vs_optimum"],
            "recovery": a["faults"][0]["recovery_time"], "ratio": a["team_energy_ratio"]}


def faults_bundled() -> Values:
    """The two bundled fault/comms scenarios (≈ 35 s CPU: the lossy radio makes every agent
    partition Ω itself); the test recomputes the agent-loss half (:func:`_agent_loss`)."""
    c = _effects("thesis_one_target_lossy_comms")
    return {"loss": _agent_loss(),
            "comms": {"delivered": c["comms"]["delivered_fraction"], "sent": c["comms"]["sent"],
                      "age": c["comms"]["mean_age"], "loss": c["coverage_loss"], "ratio": c["team_energy_ratio"],
                      "final": c["true_final_max_error"], "settling": c["true_settling_time"]}}


DROPS = {"execution.mode": "distributed", "comms.drop": 0.5, "comms.latency": 2.0, "sim.duration": 120.0}


def _static(seed: int = 0, **ov: Any) -> dict[str, Any]:
    from maacc_mj.runner import run
    from maacc_mj.scenario import load_scenario

    return dict(run(load_scenario("static_density", ov), "lloyd", seed=seed, progress=False).summary["effects"])


def _drops_stats(effects: list[dict[str, Any]]) -> Values:
    from maacc_mj.sweep.stats import mean_ci

    st = [e["true_settling_time"] for e in effects]
    conv = [x for x in st if x is not None]
    ci = mean_ci(conv)
    return {"n": len(st), "converged": len(conv), "mean": ci["mean"], "lo": ci["ci_low"], "hi": ci["ci_high"],
            "final": sum(e["true_final_max_error"] for e in effects) / len(effects), "settling": st}


FIGURES["faults-bundled"] = Figure(
    "faults-bundled", faults_bundled, _bundled, rtol=1e-2, atol=1e-6, cheap=False,
    subset=lambda: {"loss": _agent_loss()},
    why="seeded drops and a scripted fault: the same random streams on every machine; 2–3 significant "
        "figures published")


def faults_drops() -> Values:
    """Lloyd on static_density over a lossy radio: 8 seeds of 120 s, the perfect-comms run, and
    seed 0 for 200 s (k_p = 1 and 0.5) and with 3 s latency and no drops."""
    import numpy as np

    from maacc_mj.runner import run
    from maacc_mj.scenario import load_scenario

    out = _drops_stats([_static(seed, **DROPS) for seed in range(8)])
    out["perfect"] = _static(0, **{**DROPS, "comms.drop": 0.0, "comms.latency": 0.0})["true_settling_time"]
    long = {**DROPS, "sim.duration": 200.0}
    r = run(load_scenario("static_density", long), "lloyd", progress=False)
    out["s0_settle"] = r.summary["effects"]["true_settling_time"]
    out["s0_at60"] = float(r.metrics["true_max_error"][int(np.searchsorted(r.metrics["t"], 60.0))])
    half = _static(0, **{**long, "controller.kp": 0.5})
    out["half_settle"], out["half_final"] = half["true_settling_time"], half["true_final_max_error"]
    out["lat3"] = _static(0, **{**long, "comms.drop": 0.0, "comms.latency": 3.0})["true_settling_time"]
    return out


def faults_drops_subset() -> Values:
    """Seed 0 of the 8 and the perfect-comms run, for real."""
    e0 = _static(0, **DROPS)
    return {"settling0": e0["true_settling_time"],
            "perfect": _static(0, **{**DROPS, "comms.drop": 0.0, "comms.latency": 0.0})["true_settling_time"]}


def _drops(v: Values) -> str:
    def s(x: float | None) -> str:
        return "never" if x is None else f"{x:.0f} s"
    return (f"Lloyd on `static_density` with 50 % drops and 2 s latency (distributed) converges: over {v['n']} "
            f"seeds of a 120 s run, {v['converged']} reach and keep a largest true error below 0.01 m, at "
            f"{v['mean']:.1f} s on average (95 % interval [{v['lo']:.1f}, {v['hi']:.1f}] s; {s(v['perfect'])} with "
            f"perfect communication), ending at {sci(v['final'])} m; seed 0 alone, run for 200 s, stays below "
            f"0.01 m from {s(v['s0_settle'])} on ({sci(v['s0_at60'])} m at 60 s), and with k_p = 0.5 from "
            f"{s(v['half_settle'])} ({sci(v['half_final'], 0)} m at 200 s). The full-step law (k_p Δ = 1) is "
            f"sensitive to late information: with 3 s latency and no drops it takes {s(v['lat3'])}")


FIGURES["faults-drops"] = Figure(
    "faults-drops", faults_drops, _drops, rtol=1e-2, atol=1.0, cheap=False, subset=faults_drops_subset,
    why="seeded drops (the same streams everywhere); settling times are whole control periods (±1 s), "
        "2–3 significant figures otherwise")


def _cortes_latency(v: Values) -> str:
    how = "does not settle at all" if v["settling"] is None else f"settles from {v['settling']:.0f} s"
    return f"{how} with {v['latency']:.0f} s"


def faults_cortes_latency() -> Values:
    """CORTES on the moving threat with 2 s latency (and 50 % drops): the bundled
    thesis_one_target_lossy_comms run of faults-bundled (the same memoised run)."""
    from maacc_mj.scenario import load_scenario

    raw = load_scenario("thesis_one_target_lossy_comms").raw
    return {"settling": faults_bundled()["comms"]["settling"], "latency": float(raw["comms"]["latency"])}


FIGURES["faults-cortes-latency"] = Figure(
    "faults-cortes-latency", faults_cortes_latency, _cortes_latency, rtol=1e-2, atol=1.0, cheap=False,
    why="as faults-bundled (whose run it is; recomputed with it by `make docs`)")


@figure("faults-kinematic-lag", lambda v: f"{sci(v['final'])} m", rtol=1e-2, atol=1e-6,
        why="a deterministic kinematic iteration (no MuJoCo): 60 partitions × 5 agents, errors of "
            "~1e-2 m to ≈ 1e-9 relative; 2 significant figures published")
def faults_kinematic_lag() -> Values:
    """A kinematic full-step Lloyd on static_density, written out here: each agent moves to its
    generalized centroid of the partition of its own current position and the others'
    positions 2 control periods old (the start positions before that); no drops, no MuJoCo.
    The largest ‖c̃ − p‖ of the true positions after 60 periods."""
    import numpy as np

    from maacc_mj.loop import ClosedLoop
    from maacc_mj.partition import compute_coverage
    from maacc_mj.scenario import load_scenario

    sc = load_scenario("static_density")
    loop = ClosedLoop(sc)
    rho = loop.density(*loop.world.targets(0.0))

    def centroids(p: Any) -> Any:
        return compute_coverage(p, sc.workspace, rho, sensing=loop.sensing).gen_centroids

    lag, steps = 2, 60
    hist = [np.array(sc.agents.positions, dtype=float)]
    for k in range(steps):
        p, old = hist[-1], hist[max(0, k - lag)]
        new = p.copy()
        for i in range(len(p)):
            g = old.copy()
            g[i] = p[i]
            new[i] = centroids(g)[i]
        hist.append(new)
    p = hist[-1]
    return {"final": float(np.max(np.linalg.norm(centroids(p) - p, axis=1))), "lag": lag, "steps": steps}


# ----------------------------------------------------------- docs/vehicles.md: the Otter
OTTER_TURNS = ("60/30", "100/0", "60/-60", "full", "80/60", "30/90")


def _pct(x: float, digits: int) -> str:
    return f"{x:+.{digits}f} %".replace("-", "−")


@functools.cache
def otter_calibration() -> Values:
    """The MuJoCo Otter from rest under constant thrusts against the independent SciPy
    reference of Fossen's model (tests/vehicles/otter_reference.py; ≈ 4 s): the reference's
    own figures, and per turn the steady yaw rate (40 s) and MuJoCo's relative error at
    dt = 0.05 s and 0.01 s (60/30 also surge and sway)."""
    import math

    import numpy as np

    sys.path.insert(0, str(ROOT))
    from maacc_mj.vehicles import OTTER, open_loop
    from tests.vehicles.otter_reference import rise_time, simulate

    thrusts = {"60/30": (60.0, 30.0), "100/0": (100.0, 0.0), "60/-60": (60.0, -60.0),
               "full": (OTTER.thrust_max, OTTER.thrust_min), "80/60": (80.0, 60.0), "30/90": (30.0, 90.0)}
    s10, sfull, s60 = simulate((10.0, 10.0), 20.0), simulate((119.682, 119.682), 20.0), simulate((60.0, 60.0), 20.0)
    out: Values = {"ref": {"surge10": float(s10.surge[-1]), "surge_full": float(sfull.surge[-1]),
                           "t63": float(rise_time(s60.t, s60.surge))},
                   "thrust_full": [float(OTTER.thrust_max), float(OTTER.thrust_min)], "turns": {}}
    for key, th in thrusts.items():
        r = simulate(th, 40.0)
        row: Values = {"yaw": math.degrees(float(r.yaw_rate[-1])), "surge": float(r.surge[-1]),
                       "sway": float(r.sway[-1])}
        for dt in (0.05, 0.01):
            m = open_loop("otter", th, 40.0, physics_step=dt)
            row[f"err_{dt}"] = {q: 100 * (float(getattr(m, a)[-1]) / float(getattr(r, a)[-1]) - 1)
                                for q, a in (("yaw", "yaw_rate"), ("surge", "surge"), ("sway", "sway"))}
        out["turns"][key] = row
        ry, rs = rise_time(r.t, r.yaw_rate), rise_time(r.t, r.sway)
        row.update(rise_yaw=float(ry), sailed=_track(r.x, r.y))
        for dt in (0.05, 0.01):
            m = open_loop("otter", th, 40.0, physics_step=dt)
            row[f"err_{dt}"].update(rise_yaw=100 * (float(rise_time(m.t, m.yaw_rate)) / ry - 1),
                                    rise_sway=100 * (float(rise_time(m.t, m.sway)) / rs - 1),
                                    position=math.hypot(m.x[-1] - r.x[-1], m.y[-1] - r.y[-1]))
    straight: Values = {}
    for T in (10.0, 30.0, 60.0, 90.0, 120.0):
        r = simulate((T, T), 20.0)
        row = {"surge": float(r.surge[-1]), "rise": float(rise_time(r.t, r.surge))}
        for dt in (0.05, 0.01):
            m = open_loop("otter", (T, T), 20.0, physics_step=dt)
            row[f"err_{dt}"] = {"surge": 100 * (float(m.surge[-1]) / row["surge"] - 1),
                                "rise": 100 * (float(rise_time(m.t, m.surge)) / row["rise"] - 1)}
        straight[f"{T:g}"] = row
    out["straight"] = straight
    drift: Values = {}
    for key, cur in (("head", (0.3, 0.0)), ("beam", (0.0, 0.3))):
        r = simulate((0.0, 0.0), 30.0, cur)
        vr = np.hypot(np.gradient(r.x, r.t), np.gradient(r.y, r.t))
        row = {"speed": float(vr[-1]), "rise": float(rise_time(r.t, vr))}
        for dt in (0.05, 0.01):
            m = open_loop("otter", (0.0, 0.0), 30.0, cur, physics_step=dt)
            vm = np.hypot(np.gradient(m.x, m.t), np.gradient(m.y, m.t))
            row[f"err_{dt}"] = {"speed": float(np.hypot(m.x[-1] - m.x[-2], m.y[-1] - m.y[-2]) / dt),
                                "rise": 100 * (float(rise_time(m.t, vm)) / row["rise"] - 1)}
        drift[key] = row
    out["drift"] = drift
    r = simulate((60.0, 30.0), 60.0, (0.3, 0.1))
    cur_turn: Values = {"sailed": _track(r.x, r.y)}
    for dt in (0.05, 0.01):
        m = open_loop("otter", (60.0, 30.0), 60.0, (0.3, 0.1), physics_step=dt)
        cur_turn[f"err_{dt}"] = {"position": math.hypot(m.x[-1] - r.x[-1], m.y[-1] - r.y[-1]),
                                 "heading": math.degrees(float(m.heading[-1] - r.heading[-1]))}
    out["current_turn"] = cur_turn
    return out


def _track(x: Any, y: Any) -> float:
    """Length of a sampled track (m)."""
    import numpy as np

    return float(np.sum(np.hypot(np.diff(x), np.diff(y))))


def _otter_fossen(v: Values) -> str:
    r, t = v["ref"], v["turns"]
    return (f"{r['surge10']:.3f} m/s at 10 N each, {r['surge_full']:.3f} m/s at full thrust, t63 = {r['t63']:.2f} s; "
            f"{abs(t['60/30']['yaw']):.2f}, {abs(t['100/0']['yaw']):.2f}, {abs(t['60/-60']['yaw']):.2f} °/s")


def _otter_turns(v: Values) -> str:
    t = v["turns"]

    def yaw(k: str) -> str:
        return f"{t[k]['yaw']:+.3f}".replace("-", "−")

    def e(k: str, dt: float, q: str = "yaw") -> str:
        return _pct(t[k][f"err_{dt}"][q], 2 if dt == 0.05 else 3)

    a, full = t["60/30"], v["thrust_full"]
    rows = [f"| turn 60/30: yaw rate; surge; sway | {yaw('60/30')} °/s; {a['surge']:.3f}; {a['sway']:.3f} m/s | "
            f"{e('60/30', 0.05)}; {e('60/30', 0.05, 'surge')}; {e('60/30', 0.05, 'sway')} | "
            f"{e('60/30', 0.01)}; {e('60/30', 0.01, 'surge')}; {e('60/30', 0.01, 'sway')} |",
            f"| turn 100/0 | {yaw('100/0')} °/s | {e('100/0', 0.05)} | {e('100/0', 0.01)} |",
            f"| turn 60/−60 (spin on the spot) | {yaw('60/-60')} °/s | {e('60/-60', 0.05)} | {e('60/-60', 0.01)} |",
            f"| turn {full[0]:.1f}/{full[1]:.1f} (full differential) | {yaw('full')} °/s | {e('full', 0.05)} | "
            f"{e('full', 0.01)} |".replace("-", "−"),
            f"| turn 80/60; 30/90 | {yaw('80/60')}; {yaw('30/90')} °/s | {e('80/60', 0.05)}; {e('30/90', 0.05)} | "
            f"{e('80/60', 0.01)}; {e('30/90', 0.01)} |"]
    st, dr, ct = v["straight"], v["drift"], v["current_turn"]
    lows = ("10", "30", "60", "90")

    def worst(dt: float, q: str, keys: Any = lows) -> float:
        return max((st[k][f"err_{dt}"][q] for k in keys), key=abs)

    def span(xs: list[float], digits: int, unit: str = " %") -> str:
        lo, hi = f"{min(xs):+.{digits}f}", f"{max(xs):+.{digits}f}"
        return (lo if lo == hi else f"{lo} … {hi}").replace("-", "−") + unit

    moving = [k for k in OTTER_TURNS if k != "60/-60"]
    head = ["| manoeuvre (port / starboard N) | reference | MuJoCo, dt = 0.05 s | dt = 0.01 s |",
            "|---|---|---|---|",
            f"| straight 10/10 … 90/90: steady surge | {st['10']['surge']:.3f} … {st['90']['surge']:.3f} m/s | "
            f"{_pct(worst(0.05, 'surge'), 4)} | {_pct(worst(0.01, 'surge'), 4)} |",
            f"| straight 120/120 (saturates at {full[0]:.1f}): surge | {st['120']['surge']:.3f} m/s | "
            f"{_pct(st['120']['err_0.05']['surge'], 4)} | {_pct(st['120']['err_0.01']['surge'], 4)} |",
            f"| straight: 63 % rise time | {st['60']['rise']:.3f} s | {_pct(st['60']['err_0.05']['rise'], 2)} "
            f"({_pct(st['120']['err_0.05']['rise'], 2)} at full thrust) | {_pct(st['60']['err_0.01']['rise'], 2)} "
            f"({_pct(st['120']['err_0.01']['rise'], 2)}) |"]
    tail = [f"| yaw-rate 63 % rise, the six turns | {min(t[k]['rise_yaw'] for k in t):.2f} … "
            f"{max(t[k]['rise_yaw'] for k in t):.2f} s | {span([t[k]['err_0.05']['rise_yaw'] for k in t], 1)} | "
            f"{span([t[k]['err_0.01']['rise_yaw'] for k in t], 1)} |",
            f"| sway 63 % rise, five turns (not 60/−60: v ≈ 1 mm/s) | | "
            f"{span([t[k]['err_0.05']['rise_sway'] for k in moving], 1)} | "
            f"{span([t[k]['err_0.01']['rise_sway'] for k in moving], 1)} |",
            f"| position after 40 s of turning | {min(t[k]['sailed'] for k in moving):.0f} … "
            f"{max(t[k]['sailed'] for k in moving):.0f} m sailed (the five moving turns) | "
            f"≤ {max(t[k]['err_0.05']['position'] for k in t):.2f} m | "
            f"≤ {max(t[k]['err_0.01']['position'] for k in t):.2f} m |",
            f"| zero thrust in 0.3 m/s current (head, beam): drift | {dr['head']['speed']:.3f} m/s | "
            f"{max(dr[k]['err_0.05']['speed'] for k in dr):.3f} m/s | "
            f"{max(dr[k]['err_0.01']['speed'] for k in dr):.3f} m/s |",
            f"| drift 63 % rise (head; beam) | {dr['head']['rise']:.2f}; {dr['beam']['rise']:.2f} s | "
            f"{_pct(dr['head']['err_0.05']['rise'], 1)}; {_pct(dr['beam']['err_0.05']['rise'], 1)} | "
            f"{_pct(dr['head']['err_0.01']['rise'], 1)}; {_pct(dr['beam']['err_0.01']['rise'], 1)} |",
            f"| 60/30 turn in a (0.3, 0.1) m/s current, 60 s | {ct['sailed']:.1f} m sailed | "
            f"{ct['err_0.05']['position']:.2f} m, heading {ct['err_0.05']['heading']:+.2f}° | "
            f"{ct['err_0.01']['position']:.2f} m, {ct['err_0.01']['heading']:+.2f}° |".replace("-", "−")]
    return "\n" + "\n".join(head + rows + tail) + "\n"


OTTER_WHY = ("a deterministic MuJoCo hull and a SciPy DOP853 reference at rtol 1e-9: relative errors of "
             "1e-4 and more are the Euler integrator's O(dt), identical across machines to ≈ 1e-9; "
             "checked to 1e-4 absolute (the last printed digit of a per-cent figure is 1e-3 %)")


@figure("otter-fossen", _otter_fossen, rtol=1e-3, atol=1e-4, why=OTTER_WHY)
def otter_fossen() -> Values:
    return otter_calibration()


FIGURES["otter-turns"] = Figure("otter-turns", otter_fossen, _otter_turns, rtol=1e-3, atol=1e-4, why=OTTER_WHY)


@functools.cache
def station_keeping() -> Values:
    """benchmarks/bench_current_estimation.py's station keeping (one Otter, command 0, 0.3 m/s
    current from broadside, 120 s) for each ``current_feedforward``, without and with 0.05 m/s
    GNSS velocity noise: the largest drift and the estimate's worst error after 30 s (≈ 4 s)."""
    bench = _bench("bench_current_estimation")
    out: Values = {}
    for mode in bench.MODES:
        for noise in (0.0, 0.05):
            d, e = bench.station(mode, noise)
            out[f"{mode}|{noise:g}"] = {"drift": float(d), "error": float(e)}
    return out


def _station(v: Values) -> str:
    def est(e: float) -> str:
        return "< 1e-4 m/s" if e < 1e-4 else f"{sci(e)} m/s"
    lines = ["| `current_feedforward` | max drift | estimate error after 30 s | with 0.05 m/s GNSS velocity noise |",
             "|---|---|---|---|"]
    for mode, label in (("estimated", '`"estimated"` (default)'), ("true", '`"true"` (oracle)'),
                        ("off", '`"off"` (integral only)')):
        a, b = v[f"{mode}|0"], v[f"{mode}|0.05"]
        if mode == "estimated":
            lines.append(f"| {label} | {a['drift']:.2f} m | {est(a['error'])} | {b['drift']:.2f} m, "
                         f"{b['error']:.3f} m/s |")
        else:
            lines.append(f"| {label} | {a['drift']:.2f} m | (not used) | {b['drift']:.2f} m |")
    return "\n" + "\n".join(lines) + "\n"


STATION_WHY = ("a deterministic MuJoCo hull, its autopilot and a seeded GNSS noise stream: the same on every "
               "machine to round-off; 2–3 significant figures published")
FIGURES["station-keeping"] = Figure("station-keeping", station_keeping, _station, rtol=1e-2, atol=1e-4,
                                    why=STATION_WHY)
FIGURES["station-oracle-drift"] = Figure(
    "station-oracle-drift", lambda: {"drift": station_keeping()["true|0"]["drift"]},
    lambda v: f"{v['drift']:.2f} m", rtol=1e-2, why=STATION_WHY)
FIGURES["station-off-drift"] = Figure(
    "station-off-drift", lambda: {"drift": station_keeping()["off|0"]["drift"]},
    lambda v: f"{v['drift']:.1f} m", rtol=1e-2, why=STATION_WHY)


# ------------------------------------------------------------------ docs/safety.md: swaps
def safety_swaps() -> Values:
    """tests/test_safety.py's holonomic ring swaps (SwapController, 0.8 m ring, 0.1 m/s, 40 s,
    hulls colliding) of 2–8 agents with the layer off and on (≈ 3 s): contacts, distance from
    the goals, the smallest separation, arrival (every agent within 1 mm from then on)."""
    import warnings

    import numpy as np

    sys.path.insert(0, str(ROOT))
    from tests.test_safety import _swap

    out: Values = {}
    for n in (2, 4, 6, 8):
        row: Values = {}
        for mode in ("off", "cbf"):
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                r, goal_err = _swap(n, mode)
            row[mode] = {"contacts": int(r.summary["hull_contacts"]), "goal_err": float(goal_err)}
            if mode == "cbf":
                sf = r.summary["safety"]
                p0 = np.asarray(r.metrics["positions"][0])
                err = np.linalg.norm(np.asarray(r.metrics["positions"]) - (2 * p0.mean(0) - p0), axis=2).max(axis=1)
                row[mode].update(arrival=_below_from(r.metrics["t"], err, 1e-3), min_sep=float(sf["min_separation"]),
                                 required=float(sf["min_separation_required"]), layer_contacts=int(sf["contacts"]),
                                 deviation=float(sf["deviation_integral"]),
                                 agent_steps=int(sf["agent_steps_modified"]))
        out[str(n)] = row
    return out


def _swaps(v: Values) -> str:
    lines = ["| holonomic agents on a 0.8 m ring, 0.1 m/s, 40 s | without the layer | with it |", "|---|---|---|"]
    for n, r in v.items():
        a, b = r["off"], r["cbf"]
        arr = "never" if b["arrival"] is None else f"{b['arrival']:.0f} s"
        if n == "2":
            lines.append(f"| 2 | stuck in contact ({a['contacts']} contact × steps), {a['goal_err']:.2f} m "
                         f"from the goals | {b['contacts']} contacts, min separation {b['min_sep']:.3f} m "
                         f"({b['required']:.2g} required), all at their goals (< 1 mm) at {arr} |")
        else:
            extra = (f" (∫‖u − u_cmd‖ dt {b['deviation']:.1f} m, {b['agent_steps']} agent-steps changed)"
                     if n == max(v, key=int) else "")
            lines.append(f"| {n} | {a['contacts']}, {a['goal_err']:.2f} m short | {b['contacts']}, "
                         f"{b['min_sep']:.3f} m, {arr}{extra} |")
    return "\n" + "\n".join(lines) + "\n"


FIGURES["safety-swaps"] = Figure(
    "safety-swaps", safety_swaps, _swaps, rtol=1e-2, atol=1.0,
    why="deterministic runs; contact counts are physics steps in contact and arrival times whole control "
        "periods (±1); separations and distances at 2–3 significant figures")


def autopilot_steps() -> Values:
    """tests/vehicles/test_autopilot.py's velocity steps: one Otter from rest, heading 0, a
    1 m/s command at 90°, 180° and 0° to the heading, 20 s at dt = 0.05 s: when the velocity
    error stays within 10 %, and the overshoot along the command (≈ 1 s)."""
    import numpy as np

    sys.path.insert(0, str(ROOT))
    from tests.vehicles.test_autopilot import _run, _settling

    out: Values = {}
    for key, vd in (("90", (0.0, 1.0)), ("180", (-1.0, 0.0)), ("0", (1.0, 0.0))):
        cmd = np.array(vd)
        t, _, v, _, _ = _run(cmd, 20.0)
        out[key] = {"settle": float(_settling(t, v, cmd)), "overshoot": float(100 * ((v @ cmd).max() - 1))}
    return out


FIGURES["autopilot-steps"] = Figure(
    "autopilot-steps", autopilot_steps,
    lambda v: (f"a 1 m/s command at 90° to the heading from rest is within 10 % after {v['90']['settle']:.2f} s, "
               f"overshoot {v['90']['overshoot']:.1f} %; 180°: {v['180']['settle']:.2f} s; straight ahead: "
               f"{v['0']['settle']:.2f} s"),
    rtol=1e-2, atol=0.05,
    why="a deterministic MuJoCo hull and autopilot; settling times are whole physics steps (0.05 s) that "
        "may move by one where the error grazes 10 %")


# ------------------------------------------------------- docs/vehicles.md: Otter coverage
OTTER_COVERAGE = (("harbour_otter_static", {"environment.current": [0.3, 0.0]}), ("harbour_otter_tide", {}))


def _otter_coverage_run(name: str, ov: Mapping[str, Any], mode: str | None) -> Values:
    """Five Otters under Lloyd (the scenario's k_p = 0.2), 300 s, as benchmarks/bench_current_estimation.py
    runs them: the final max ‖c − p‖, its first time below 1 m (and from when it stays below),
    the thrust energy holding / moving, the current estimate's RMS error."""
    import numpy as np

    ovr = {**ov, **({"agents.current_feedforward": mode} if mode else {})}
    s, m = _run_full(name, "lloyd", "{}", _key(ovr))
    b = s["boat"]
    err = np.asarray(m["error_norm"]).max(axis=1)
    below = np.nonzero(err < 1.0)[0]
    return {"final": float(err[-1]), "first": float(m["t"][below[0]]) if len(below) else None,
            "stays": _below_from(m["t"], err, 1.0), "hold": float(b["team_hold_thrust_energy"]),
            "move": float(b["team_move_thrust_energy"]), "est_rms": float(np.mean(b["current_estimate_rms_error"]))}


def otter_coverage(subset: bool = False) -> Values:
    out: Values = {}
    for name, ov in OTTER_COVERAGE[:1] if subset else OTTER_COVERAGE:
        for mode in ("estimated",) if subset else ("estimated", "true", "off"):
            out[f"{name}|{mode}"] = _otter_coverage_run(name, ov, mode)
    if not subset:
        out["harbour_otter_static|still"] = _otter_coverage_run("harbour_otter_static", {}, None)
    return out


def _otter_cov_table(v: Values) -> str:
    lines = ["| scenario | setting | final max ‖c − p‖ | first < 1 m | thrust energy holding / moving | estimate RMS |",
             "|---|---|---|---|---|---|"]
    for name, ov in OTTER_COVERAGE:
        for mode in ("estimated", "true", "off"):
            r = v[f"{name}|{mode}"]
            label = (f"`{name}`" + (", 0.3 m/s" if ov else "")) if mode == "estimated" else ""
            first = "—" if r["first"] is None else f"{r['first']:.0f} s"
            lines.append(f"|{' ' + label if label else ''} | {mode} | {r['final']:.2f} m | {first} | "
                         f"{r['hold'] / 1e3:.1f} / {r['move'] / 1e3:.1f} kJ | {r['est_rms']:.3f} m/s |")
    return "\n" + "\n".join(lines) + "\n"


def _otter_cov_text(v: Values) -> str:
    still, cur = v["harbour_otter_static|still"], v["harbour_otter_static|estimated"]

    def t(x: float | None) -> str:
        return "never" if x is None else f"{x:.0f} s"
    return (f"reach max ‖c − p‖ < 1 m at t = {t(still['stays'])} and stay ({still['final']:.2f} m at 300 s); "
            f"with a 0.3 m/s current {t(cur['stays'])}")


OTTER_COV_WHY = ("deterministic runs of five MuJoCo Otters under Lloyd: the same on every machine to round-off "
                 "(≈ 1e-9); times are whole control periods (±1 s); 2–3 significant figures published")
FIGURES["otter-coverage"] = Figure("otter-coverage", otter_coverage, _otter_cov_table, rtol=1e-2, atol=1.0,
                                   cheap=False, subset=lambda: otter_coverage(subset=True), why=OTTER_COV_WHY)
FIGURES["otter-coverage-text"] = Figure("otter-coverage-text", otter_coverage, _otter_cov_text, rtol=1e-2,
                                        atol=1.0, cheap=False, why=OTTER_COV_WHY + "; recomputed with otter-coverage")


# ------------------------------------------------------- docs/benchmarks.md: partition accuracy
def _bench(name: str) -> Any:
    import importlib.util

    spec = importlib.util.spec_from_file_location(name, ROOT / "benchmarks" / f"{name}.py")
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


PA_CONFIGS = 3


@functools.cache
def _partition_accuracy(seeds: range) -> Values:
    """benchmarks/partition_accuracy.py's errors of compute_coverage at each rtol against its
    converged reference, per (workspace, configuration, n): ≈ 5 s a configuration."""
    from maacc_mj.partition import compute_coverage, coverage_errors

    pa = _bench("partition_accuracy")
    cases: Values = {}
    for name, (make, sizes) in pa.CASES.items():
        for seed in seeds:
            for n in sizes:
                p, ws, dens, sens, fine = make(seed, n)
                ref = compute_coverage(p, ws, dens, sens, rtol=1e-12, **fine)
                for rt in pa.RTOLS:
                    e = coverage_errors(compute_coverage(p, ws, dens, sens, rtol=rt), ref, dens)
                    cases[f"{name}|{seed}|{n}|{rt:.0e}"] = {k: float(v) for k, v in e.items()}
    return {"cases": cases}


def _pa_table(v: Values) -> str:
    worst: dict[tuple[str, str], dict[str, float]] = {}
    for key, e in v["cases"].items():
        name, _, _, rt = key.split("|")
        w = worst.setdefault((name, rt), {})
        for k, x in e.items():
            w[k] = max(w.get(k, 0.0), x)
    lines = ["| workspace | rtol | masses | centroids | Jacobian blocks | ∂t c |", "|---|---:|---:|---:|---:|---:|"]
    for (name, rt), e in worst.items():
        lines.append(f"| {name} | {rt} | {e['masses']:.1e} | {e['centroids']:.1e} | {e['jacobian']:.1e} | "
                     f"{e['dcdt']:.1e} |")
    return "\n" + "\n".join(lines) + "\n"


FIGURES["partition-accuracy"] = Figure(
    "partition-accuracy", lambda: _partition_accuracy(range(PA_CONFIGS)), _pa_table, rtol=0.05, atol=1e-14,
    cheap=False, subset=lambda: _partition_accuracy(range(1)),
    why="quadrature errors against a fixed fine rule: deterministic, but the smallest (1e-12 at rtol "
        "1e-10) are differences near round-off that move by ~1e-3 relative across BLAS kernels; "
        "2 significant figures published")


# ----------------------------------------------------------- docs/spec.md §8: geodesic accuracy
def geodesic_accuracy() -> Values:
    """benchmarks/bench_geodesic.py's accuracy table: compute_geodesic_coverage on its pier
    harbour (n = 5, one moving target) at each rtol against rtol = 1e-10 (the same error
    measures as the benchmark's accuracy())."""
    import numpy as np

    from maacc_mj.geodesic import compute_geodesic_coverage

    w, p, dens, sens = _bench("bench_geodesic").pier_harbour()
    ref = compute_geodesic_coverage(p, w, dens, sens, rtol=1e-10)
    size = np.sqrt(ref.areas)[:, None]
    out: Values = {}
    for rtol in (1e-3, 1e-4, 1e-6, 1e-8):
        s = compute_geodesic_coverage(p, w, dens, sens, rtol=rtol)
        out[f"{rtol:g}"] = {
            "masses": float(max(np.max(np.abs(s.masses / ref.masses - 1)),
                                np.max(np.abs(s.gen_masses / ref.gen_masses - 1)))),
            "centroids": float(max(np.max(np.abs(s.centroids - ref.centroids) / size),
                                   np.max(np.abs(s.gen_centroids - ref.gen_centroids) / size))),
            "H": float(abs(s.H / ref.H - 1)),
            "dcdt": float(max(np.max(np.abs(s.dcdt - ref.dcdt)), np.max(np.abs(s.plain_dcdt - ref.plain_dcdt)))),
            "elements": int(s.partition.n_leaves), "fallback": int(s.partition.n_fallback)}
    return out


def _geodesic_table(v: Values) -> str:
    lines = ["| rtol | masses | centroids | H | ∂t c | elements | per-point labelled |",
             "|---|---|---|---|---|---|---|"]
    for rt, e in v.items():
        lines.append(f"| {sci(float(rt), 0)} | {sci(e['masses'])} | {sci(e['centroids'])} | {sci(e['H'])} | "
                     f"{sci(e['dcdt'])} | {e['elements']} | {e['fallback']} |")
    return "\n" + "\n".join(lines) + "\n"


def geodesic_subset() -> Values:
    """The partition's element and per-point-labelled counts at rtol 1e-3 and 1e-4 for real
    (≈ 1 s; the rtol = 1e-10 reference the errors need takes ≈ 25 s of CPU)."""
    from maacc_mj.geodesic import compute_geodesic_coverage

    w, p, dens, sens = _bench("bench_geodesic").pier_harbour()
    out: Values = {}
    for rtol in (1e-3, 1e-4):
        part = compute_geodesic_coverage(p, w, dens, sens, rtol=rtol).partition
        out[f"{rtol:g}"] = {"elements": int(part.n_leaves), "fallback": int(part.n_fallback)}
    return out


FIGURES["geodesic-accuracy"] = Figure(
    "geodesic-accuracy", geodesic_accuracy, _geodesic_table, rtol=0.05, atol=1e-13, cheap=False,
    subset=geodesic_subset,
    why="self-convergence of a deterministic adaptive quadrature; the smallest errors (1e-11) are near "
        "round-off and move by ~1e-3 relative across BLAS kernels, element counts are exact; 2 "
        "significant figures published")


# --------------------------------------------------------------- docs/errors.md: hostile inputs
@functools.cache
def fuzz_cases() -> Values:
    """How many cases tests/test_fuzz_inputs.py holds, per test function (pytest's own
    collection, ≈ 1 s)."""
    import subprocess
    from collections import Counter

    out = subprocess.run([sys.executable, "-m", "pytest", "--collect-only", "-q", "-p", "no:cacheprovider",
                          "tests/test_fuzz_inputs.py"], cwd=ROOT, capture_output=True, text=True, check=True).stdout
    per = Counter(line.split("::", 1)[1].split("[", 1)[0] for line in out.splitlines() if "::" in line)
    return {"total": sum(per.values()), "per_test": dict(sorted(per.items()))}


COUNT_WHY = "a count of deterministic test cases: exact"
FIGURES["fuzz-cases"] = Figure("fuzz-cases", fuzz_cases, lambda v: f"{v['total']} deterministic cases",
                               rtol=0.0, why=COUNT_WHY)
FIGURES["fuzz-damages"] = Figure("fuzz-damages", fuzz_cases,
                                 lambda v: f"{v['per_test']['test_load_run_damage']} kinds of damage",
                                 rtol=0.0, why=COUNT_WHY)


QUANTITY = {"masses": "masses", "centroids": "centroids", "jacobian": "Jacobian blocks", "dcdt": "∂t c"}


def partition_margin() -> Values:
    """The smallest rtol / error over the partition-accuracy table, and where."""
    worst: Values = {"margin": math.inf}
    for key, e in _partition_accuracy(range(PA_CONFIGS))["cases"].items():
        name, _, _, rt = key.split("|")
        for q, x in e.items():
            if x > 0 and float(rt) / x < worst["margin"]:
                worst = {"margin": float(rt) / x, "workspace": name, "rtol": rt, "quantity": q}
    return worst


FIGURES["partition-margin"] = Figure(
    "partition-margin", partition_margin,
    lambda v: (f"Every setting is within its rtol by a factor ≥ {v['margin']:.1f} (the worst: "
               f"{QUANTITY[v['quantity']]} in the {v['workspace']} at {sci(float(v['rtol']), 0)})"),
    rtol=0.05, cheap=False, why="as partition-accuracy (derived from its cases; recomputed with it by make docs)")


# ------------------------------------------------------------- docs/sweeps.md: the gains study
GAINS = ROOT / "docs" / "study" / "gains.toml"
GAIN_LABELS = {"thesis_one_target_linear": "one target, linear",
               "thesis_three_targets_linear": "three targets, linear",
               "thesis_one_target_oscillating": "one target, oscillating"}
GAIN_KPS = ("0.25", "0.5", "1", "2")
GAIN_CONTROLLERS = ("lloyd", "cortes", "tvd_d1", "maacc_pi")


def _cells_from_csv(path: Path) -> Values:
    cells: Values = {}
    for r in csv.DictReader(open(path, newline="")):
        st = r.get("settling_time_mean") or ""
        n_st = int(r.get("settling_time_n") or 0)
        cells[f"{r['scenario']}|{r['controller']}|{r['controller.kp']}"] = {
            "energy": float(r["team_energy_mean"]), "energy_std": float(r["team_energy_std"] or 0.0),
            # settled only when every seed settled; else "—"
            "settling": float(st) if st and n_st == int(r["n"]) else None,
            "final_error": float(r["final_max_error_mean"]), "n": int(r["n"])}
    return cells


def gains_study(out: Path | None = None, images: bool = False) -> Values:
    """The whole study of docs/study/gains.toml (240 runs, ≈ 70 s serial on an idle core);
    with ``images`` its two figures are copied to docs/images/ (the ones sweeps.md shows)."""
    import shutil

    from maacc_mj.cli import main as cli

    with tempfile.TemporaryDirectory() as tmp:
        d = Path(out) if out else Path(tmp) / "gains"
        code = cli(["sweep", "--file", str(GAINS), "--out", str(d), "--backend", "serial", "--quiet"]
                   + (["--overwrite"] if d.exists() else []))
        if code != 0:
            raise RuntimeError(f"the gains study failed (exit {code})")
        if images:
            for src, dst in (("vs_kp.png", "sweep_gains_vs_kp.png"),
                             ("energy_vs_coverage.png", "sweep_gains_energy_coverage.png")):
                shutil.copyfile(d / "figures" / src, ROOT / "docs" / "images" / dst)
        return {"cells": _cells_from_csv(d / "summary.csv")}


def gains_subset() -> Values:
    """Four of the study's cells for real, seed 0 only: a fixed law and the learner on two
    scenarios at k_p = 1 (the fixed laws are deterministic and the learner's seed spread is
    ≈ 1e-15, so seed 0 is the cell mean to well within the tolerance)."""
    from maacc_mj.sweep.sweepfile import load_sweep_file

    study = load_sweep_file(GAINS)
    ov = dict(study.overrides)
    cells: Values = {}
    for sname in ("thesis_one_target_linear", "thesis_three_targets_linear"):
        for c in ("lloyd", "maacc_pi"):
            s = _run(sname, c, _key({"kp": 1.0}), _key(ov))
            cells[f"{sname}|{c}|1"] = {"energy": float(s["team_energy"]), "settling": s["settling_time"]}
    return {"cells": cells}


PLANT_SEEDS = (0, 1)


def plant_seeds() -> Values:
    """MAACC-RL PI learning from the MuJoCo vehicles (`data_source = "plant"`, relearning every
    step) on the one-target scenario for 60 s, per seed (≈ 200 s a run on an idle core, ≈ 470 s
    on a shared one). Not recomputed by the test: plant learning itself is checked there by
    plant-turns-gain-error."""
    return {"energy": {str(seed): float(_run_full("thesis_one_target_linear", "maacc_pi",
                                                  _key({"data_source": "plant"}), _key({"sim.duration": 60.0}),
                                                  seed)[0]["team_energy"]) for seed in PLANT_SEEDS}}


def _plant_seeds(v: Values) -> str:
    e = [v["energy"][str(s)] for s in PLANT_SEEDS]
    return (f"seeds {' and '.join(map(str, PLANT_SEEDS))} gave team energies "
            f"{' and '.join(f'{x:.1f}' for x in e)}")


FIGURES["plant-seeds"] = Figure(
    "plant-seeds", plant_seeds, _plant_seeds, rtol=1e-2, cheap=False,
    why="seeded exploration of the MuJoCo vehicles: the same streams everywhere, but a 60-s run of "
        "per-step least squares on simulated data amplifies round-off; 2–3 significant figures published")


def _gain_tables(v: Values) -> str:
    out = []
    for sname, label in GAIN_LABELS.items():
        lines = [f"| {label} | k_p = 0.25 | 0.5 | 1 | 2 |", "|---|---|---|---|---|"]
        for c in GAIN_CONTROLLERS:
            cells = []
            for kp in GAIN_KPS:
                x = v["cells"][f"{sname}|{c}|{kp}"]
                st = "—" if x["settling"] is None else f"{x['settling']:.0f}"
                cells.append(f"{x['energy']:.2f} / {st}")
            lines.append(f"| {c} | " + " | ".join(cells) + " |")
        out.append("\n".join(lines))
    return "\n" + "\n\n".join(out) + "\n"


FIGURES["gains-tables"] = Figure(
    "gains-tables", lambda: gains_study(), _gain_tables, rtol=1e-3, atol=1.0, cheap=False, subset=gains_subset,
    why="energies of deterministic runs (≈ 1e-12 across machines) at 3 significant figures; "
        "settling times are whole control periods and may move by one where the error grazes "
        "the threshold (atol 1 s)")


def _derived(name: str, fn: Callable[[Values], Values], render: Callable[[Values], str], **kw: Any) -> None:
    """A figure derived from the gains study's cached cells (recomputed with it)."""
    def compute() -> Values:
        return fn(_GAINS_CACHE.get("v") or gains_study())
    FIGURES[name] = Figure(name, compute, render, cheap=False, **kw)


_GAINS_CACHE: dict[str, Values] = {}


_derived("gains-lloyd-ratio",
         lambda v: {"ratio": v["cells"]["thesis_one_target_linear|lloyd|2"]["energy"]
                    / v["cells"]["thesis_one_target_linear|lloyd|0.25"]["energy"]},
         lambda v: f"×{v['ratio']:.0f}")
_derived("gains-pi-std",
         lambda v: {"std": max(x["energy_std"] for k, x in v["cells"].items() if "|maacc_pi|" in k),
                    "mean": v["cells"]["thesis_one_target_linear|maacc_pi|1"]["energy"]},
         lambda v: (f"standard deviation at most {sci(v['std'], 0)} of {v['mean']:.2f}" if v["std"] > 0
                    else f"standard deviation 0 of {v['mean']:.2f}"),
         rtol=10.0, atol=1e-8, why="a round-off spread: only its order of magnitude matters (below 1e-8)")


# ------------------------------------------------------------------------------- machinery
def documents() -> list[Path]:
    out: list[Path] = []
    for pat in DOCUMENTS:
        out += sorted(ROOT.glob(pat))
    return out


def markers() -> dict[str, list[tuple[Path, str]]]:
    """{figure name: [(document, current text)]} of every marked block."""
    found: dict[str, list[tuple[Path, str]]] = {}
    for doc in documents():
        for m in MARKER.finditer(doc.read_text(encoding="utf-8")):
            found.setdefault(m.group(1), []).append((doc, m.group(2)))
    return found


def load_cache() -> dict[str, Any]:
    return json.loads(CACHE.read_text(encoding="utf-8")) if CACHE.exists() else {"figures": {}}


def rewrite(cache: Mapping[str, Any]) -> list[Path]:
    """Rewrite every marked block from the cached values; returns the documents changed."""
    changed = []
    for doc in documents():
        text = doc.read_text(encoding="utf-8")
        where = doc.relative_to(ROOT)

        def sub(m: re.Match[str], where: Path = where) -> str:
            name = m.group(1)
            if name not in FIGURES:
                raise SystemExit(f"{where}: unknown figure {name!r}")
            if name not in cache["figures"]:
                raise SystemExit(f"{where}: figure {name!r} not computed yet (run without --from-cache)")
            body = FIGURES[name].render(cache["figures"][name]["values"])
            return f"<!-- docs-numbers:{name} -->{body}<!-- /docs-numbers -->"

        new = MARKER.sub(sub, text)
        if new != text:
            doc.write_text(new, encoding="utf-8")
            changed.append(doc)
    return changed


def differences(a: Any, b: Any, rtol: float, atol: float, path: str = "") -> list[str]:
    """Where ``b`` is not ``a`` within |a − b| ≤ atol + rtol |a| (numbers), or equal (others)."""
    if isinstance(a, Mapping) and isinstance(b, Mapping):
        out = [f"{path}/{k}: missing" for k in a if k not in b] + [f"{path}/{k}: extra" for k in b if k not in a]
        for k in a:
            if k in b:
                out += differences(a[k], b[k], rtol, atol, f"{path}/{k}")
        return out
    if isinstance(a, (list, tuple)) and isinstance(b, (list, tuple)):
        if len(a) != len(b):
            return [f"{path}: {len(a)} values → {len(b)}"]
        out = []
        for k, (x, y) in enumerate(zip(a, b)):
            out += differences(x, y, rtol, atol, f"{path}[{k}]")
        return out
    if isinstance(a, bool) or isinstance(b, bool) or a is None or b is None:
        return [] if a == b else [f"{path}: {a!r} → {b!r}"]
    if isinstance(a, (int, float)) and isinstance(b, (int, float)):
        ok = math.isclose(a, b, rel_tol=rtol, abs_tol=atol) or (math.isnan(a) and math.isnan(b))
        return [] if ok else [f"{path}: {a!r} → {b!r}"]
    return [] if a == b else [f"{path}: {a!r} → {b!r}"]


def machine() -> dict[str, str]:
    import mujoco
    import numpy as np

    from maacc_mj import __version__

    return {"maacc_mj": __version__, "mujoco": mujoco.__version__, "numpy": np.__version__,
            "python": platform.python_version(), "machine": platform.machine(), "processor": _cpu()}


def _cpu() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor()


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], prog="docs_numbers.py")
    ap.add_argument("--only", action="append", default=[], help="recompute only this figure (repeatable)")
    ap.add_argument("--from-cache", action="store_true", help="only re-render the documents from docs/numbers.json")
    ap.add_argument("--check", action="store_true", help="recompute and compare with docs/numbers.json; write nothing")
    ap.add_argument("--gains-dir", default=None, help="run the gains study into this folder (kept)")
    args = ap.parse_args(argv)
    sys.path.insert(0, str(ROOT))
    cache = load_cache()
    names = args.only or list(FIGURES)
    unknown = [n for n in names if n not in FIGURES]
    if unknown:
        ap.error(f"unknown figure(s) {unknown}; known: {', '.join(FIGURES)}")
    if not args.from_cache:
        if any(n.startswith("gains-") for n in names):
            print("gains study (240 runs) …", flush=True)
            _GAINS_CACHE["v"] = gains_study(Path(args.gains_dir) if args.gains_dir else None,
                                            images=not args.check)
        moved = []
        for n in names:
            f = FIGURES[n]
            print(f"{n} …", flush=True)
            v = _GAINS_CACHE["v"] if n == "gains-tables" else f.compute()
            old = cache["figures"].get(n, {}).get("values")
            if old is not None:
                d = differences(old, v, f.rtol, f.atol)
                if d:
                    moved.append(n)
                    print(f"  moved: {'; '.join(d[:5])}{' …' if len(d) > 5 else ''}")
            cache["figures"][n] = {"values": v, "rtol": f.rtol, "atol": f.atol, "why": f.why}
        if args.check:
            print(f"{len(moved)} figure(s) moved" + (f": {', '.join(moved)}" if moved else ""))
            return 1 if moved else 0
        cache["computed_on"] = machine()
        CACHE.write_text(json.dumps(cache, indent=1, sort_keys=True) + "\n", encoding="utf-8")
        print(f"wrote {CACHE.relative_to(ROOT)}")
    for doc in rewrite(cache):
        print(f"updated {doc.relative_to(ROOT)}")
    missing = sorted(set(FIGURES) - set(markers()))
    if missing:
        print(f"note: figures not published anywhere: {', '.join(missing)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
