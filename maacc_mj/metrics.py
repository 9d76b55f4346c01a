"""The recorder: per-control-step time series and the headline metrics of a run (SPEC §5).

Rows k = 0..N are the control instants t_k = kΔ (the last one, t_N = T, is observed but its
command is not applied). Energies, costs and values use the N applied commands:

- commanded energy E_i = Σ_{k<N} ‖u_i(k)‖² Δ (3.21 with a zero-order hold);
- running cost c_i(k) = e_iᵀQe_i + u_iᵀRu_i, Q = R = I; cost J_i(k) = Σ_{κ≤k} c_i(κ) (4.14) and
  value V_i(k) = Σ_{κ≥k} c_i(κ) (4.13, the infinite sum truncated at the run's horizon);
- physical actuator work ∫|F·v| dt and ∫‖F‖² dt, from MuJoCo (cumulative per row:
  ``physical_work``, ``physical_force_sq``).
"""
from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .controllers.base import centroid_terms
from .learning.status import LearnerStatus, freshly_learned, kept_last_gain


@dataclass
class Recorder:
    n_agents: int
    n_steps: int  # N applied control steps; N + 1 rows
    n_targets: int
    control_period: float
    rows: dict[str, np.ndarray] = field(default_factory=dict)
    info: dict[str, list] = field(default_factory=dict)
    trace_t: list = field(default_factory=list)
    trace_qpos: list = field(default_factory=list)
    trace_targets: list = field(default_factory=list)
    #: the vehicle model's own per-row quantities (``VehicleModel.row_metrics``; none for the
    #: holonomic model, so its metrics are unchanged)
    vehicle_rows: dict[str, np.ndarray] = field(default_factory=dict)

    def __post_init__(self) -> None:
        K, n, L = self.n_steps + 1, self.n_agents, self.n_targets
        z = lambda *s: np.full((K, *s), np.nan)
        self.rows = {
            "t": z(), "positions": z(n, 2), "velocities": z(n, 2), "centroids": z(n, 2),
            "gen_centroids": z(n, 2), "plain_centroids": z(n, 2), "errors": z(n, 2),
            "commands": z(n, 2), "applied_commands": z(n, 2), "forces": z(n, 2),
            "masses": z(n), "gen_masses": z(n), "H": z(), "H_norm": z(),
            "targets": z(L, 2), "target_velocities": z(L, 2), "n_neighbors": z(n),
            "physical_work": z(n), "physical_force_sq": z(n),
        }
        self.rows["physical_work"][0] = 0.0
        self.rows["physical_force_sq"][0] = 0.0

    def log(self, k: int, *, t: float, positions, velocities, coverage, centroid_kind: str,
            targets, target_velocities, commands, applied) -> None:
        r = self.rows
        centroids = centroid_terms(coverage, centroid_kind)[1]  # (not the Jacobian blocks)
        r["t"][k] = t
        r["positions"][k] = positions
        r["velocities"][k] = velocities
        r["centroids"][k] = centroids
        r["gen_centroids"][k] = coverage.gen_centroids
        r["plain_centroids"][k] = coverage.centroids
        r["errors"][k] = centroids - positions
        r["masses"][k] = coverage.masses
        r["gen_masses"][k] = coverage.gen_masses
        r["H"][k] = coverage.H
        r["H_norm"][k] = coverage.H_norm
        r["targets"][k] = targets
        r["target_velocities"][k] = target_velocities
        r["commands"][k] = commands
        r["applied_commands"][k] = applied
        r["n_neighbors"][k] = [len(nb) for nb in coverage.neighbors]

    def log_forces(self, k: int, mean_force: np.ndarray, work: np.ndarray, force_sq: np.ndarray) -> None:
        """After step k: the mean actuator force over the period, and the cumulative
        physical energies at t_{k+1}."""
        self.rows["forces"][k] = mean_force
        self.rows["physical_work"][k + 1] = work
        self.rows["physical_force_sq"][k + 1] = force_sq

    def log_vehicle(self, k: int, values: Mapping[str, Any]) -> None:
        """Row k of the vehicle model's own quantities (arrays of fixed shape per key)."""
        for key, val in values.items():
            v = np.asarray(val, float)
            if key not in self.vehicle_rows:
                self.vehicle_rows[key] = np.full((self.n_steps + 1, *v.shape), np.nan)
            self.vehicle_rows[key][k] = v

    def log_info(self, k: int, info: dict[str, Any]) -> None:
        for key, val in info.items():
            # a copy: a controller that hands out (and later changes) its own array can't rewrite history
            self.info.setdefault(key, [None] * (self.n_steps + 1))[k] = np.array(val, copy=True)

    def log_trace(self, t: float, qpos: np.ndarray, targets: np.ndarray) -> None:
        self.trace_t.append(t)
        self.trace_qpos.append(qpos)
        self.trace_targets.append(targets)

    # ------------------------------------------------------------------ results
    def arrays(self) -> dict[str, np.ndarray]:
        """Everything for ``metrics.npz``: time series, derived costs, info_*, trace_*."""
        out = {k: v.copy() for k, v in self.rows.items()}
        out.update({k: v.copy() for k, v in self.vehicle_rows.items()})
        dt = self.control_period
        N = self.n_steps
        e, u = out["errors"], out["applied_commands"]
        ee = (e ** 2).sum(-1)
        cost = ee + (u ** 2).sum(-1)  # Q = R = I
        cost[N] = ee[N]  # the last row's command is not applied: state cost only
        out["running_cost"] = cost
        out["cost_J"] = np.cumsum(cost, axis=0)
        out["value_V"] = np.cumsum(cost[::-1], axis=0)[::-1]
        out["error_norm"] = np.linalg.norm(e, axis=-1)
        out["command_norm"] = np.linalg.norm(u, axis=-1)
        out["energy_cumulative"] = np.concatenate(
            [np.zeros((1, self.n_agents)), np.cumsum((u[:N] ** 2).sum(-1) * dt, axis=0)])
        for key, vals in self.info.items():
            filled = [v for v in vals if v is not None]
            if not filled:
                continue
            shape = filled[0].shape
            try:
                arr = np.full((N + 1, *shape), np.nan)
                for k, v in enumerate(vals):
                    if v is not None:
                        arr[k] = v
                out[f"info_{key}"] = arr
            except (ValueError, TypeError):
                continue  # a diagnostic whose shape changes between steps is not stored
        if self.trace_t:
            out["trace_t"] = np.asarray(self.trace_t)
            out["trace_qpos"] = np.asarray(self.trace_qpos)
            out["trace_targets"] = np.asarray(self.trace_targets).reshape(len(self.trace_t), -1, 2)
        return out


def settle_time(t: np.ndarray, err: np.ndarray, threshold: float) -> float | None:
    """First time after which ``err`` stays below ``threshold`` to the end (None if never)."""
    above = np.nonzero(err >= threshold)[0]
    if len(above) == 0:
        return float(t[0])
    k = above[-1] + 1
    return float(t[k]) if k < len(t) else None


def first_time_below(t: np.ndarray, err: np.ndarray, threshold: float) -> float | None:
    below = np.nonzero(err < threshold)[0]
    return float(t[below[0]]) if len(below) else None


def _versions() -> dict[str, str]:
    import platform
    import sys

    import mujoco

    from . import __version__

    return {"maacc_mj": __version__, "mujoco": mujoco.__version__, "numpy": np.__version__,
            "scipy": _scipy_version(sys.modules.get("scipy")), "python": platform.python_version()}


def _scipy_version(imported: Any = None) -> str:
    """SciPy's version: the module's when it is imported, else its installed distribution's
    (a run on convex water never imports SciPy, ≈ 20 ms for one string)."""
    if imported is not None:
        return str(imported.__version__)
    from importlib import metadata

    try:
        return metadata.version("scipy")
    except metadata.PackageNotFoundError:  # not installed as a distribution: import it
        import scipy

        return str(scipy.__version__)


#: A summary metric: ``(scenario, metrics arrays, world) -> {key: JSON value}``, merged into
#: ``summary.json`` after the built-in keys. Extensions (vehicle models, faults, studies)
#: register theirs with :func:`register_summary_metric`; each decides itself whether it
#: applies to a run (return ``{}`` when not), so runs without the feature are unchanged.
SummaryMetric = Callable[[Any, Mapping[str, np.ndarray], Any], Mapping[str, Any]]
SUMMARY_METRICS: list[SummaryMetric] = []


def register_summary_metric(fn: SummaryMetric) -> SummaryMetric:
    """Add ``fn`` to the metrics every run's ``summary.json`` gets (usable as a decorator)."""
    if fn not in SUMMARY_METRICS:
        SUMMARY_METRICS.append(fn)
    return fn


def make_summary(scenario: Any, cname: str, params: Mapping[str, Any], seed: int,
                 m: Mapping[str, np.ndarray], world: Any, wall: float) -> dict[str, Any]:
    """The headline metrics of ``summary.json`` (SPEC §5), then every registered
    :data:`SUMMARY_METRICS` contribution."""
    N = scenario.sim.n_control_steps
    dt = scenario.sim.control_period
    thr = scenario.sim.error_threshold
    u = m["applied_commands"][:N]
    agent_energy = ((u ** 2).sum(-1) * dt).sum(0)
    err = m["error_norm"]
    max_err = err.max(axis=1)
    t = m["t"]
    summary: dict[str, Any] = {
        "scenario": scenario.name,
        "scenario_file": scenario.source,
        "controller": cname,
        "parameters": {k: v for k, v in params.items()},
        "seed": seed,
        "versions": _versions(),
        "n_agents": scenario.agents.n,
        "duration": scenario.sim.duration,
        "control_period": dt,
        "physics_step": scenario.sim.physics_step,
        "team_energy": float(agent_energy.sum()),
        "agent_energy": agent_energy.tolist(),
        "physical_work": world.energy.work.tolist(),
        "physical_force_sq": world.energy.force_sq.tolist(),
        "team_physical_work": float(world.energy.work.sum()),
        "final_positions": m["positions"][N].tolist(),
        "alive": [True] * scenario.agents.n,  # faults may say otherwise (maacc_mj.effects)
        "final_max_error": float(max_err[N]),
        "H_final": float(m["H"][N]),
        "H_norm_final": float(m["H_norm"][N]),
        "H_norm_mean": float(np.mean(m["H_norm"])),
        "error_threshold": thr,
        "time_to_threshold": first_time_below(t, max_err, thr),
        "settling_time": settle_time(t, max_err, thr),
        "agent_settling_time": [settle_time(t, err[:, i], thr) for i in range(err.shape[1])],
        "final_cost_J": m["cost_J"][N].tolist(),
        "wall_time_s": wall,
        "scenario_definition": scenario.to_dict(),
    }
    vehicle = getattr(world, "vehicle", None)
    if vehicle is not None:
        summary.update(vehicle.summarize(m))
    if "info_rel_err" in m:
        re_ = np.asarray(m["info_rel_err"], float)
        st_ = m["info_status"] if "info_status" in m else np.full_like(re_, LearnerStatus.LEARNED)
        ok_ = np.isfinite(re_) & freshly_learned(st_)  # only freshly learned steps
        summary["max_are_rel_error"] = float(re_[ok_].max()) if ok_.any() else None
    if "info_status" in m:
        # a (step, agent) is skipped when the learner tried and kept its last gain
        summary["skipped_steps"] = int(np.sum(kept_last_gain(m["info_status"])))
    for metric in SUMMARY_METRICS:
        extra = dict(metric(scenario, m, world))
        clash = sorted(set(extra) & set(summary))
        if clash:
            raise ValueError(f"summary metric {getattr(metric, '__name__', metric)!r} would overwrite {clash}")
        summary.update(extra)
    return summary


@register_summary_metric
def _water_summary(scenario: Any, metrics: Mapping[str, np.ndarray], world: Any) -> Mapping[str, Any]:
    """Non-convex water (docs/harbours.md): what the water is and, for a chart, its projection
    (``load_run(...).to_lonlat`` reads it); convex runs: nothing (unchanged summaries)."""
    from .harbour import is_harbour

    ws = scenario.workspace
    if not is_harbour(ws):
        return {}
    out: dict[str, Any] = {"water": {"kind": "non-convex (geodesic cells)", "area_m2": ws.area,
                                     "obstacles": [name for name, _ in ws.obstacles],
                                     "merged": list(ws.notes)}}
    if ws.projection is not None:
        out["projection"] = ws.projection.as_dict()
    return out
