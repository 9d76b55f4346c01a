"""Faults, communication and estimation in the closed loop: one :class:`Effects` hook (docs/faults.md).

:func:`effect_hooks` gives the hook a scenario needs — none when every effect is off
(``[execution] mode = "centralized"`` and no ``[comms]``, ``[[faults]]``, ``[localization]``,
``[tracking]``), so such runs are exactly today's. The hook plugs into
:class:`~maacc_mj.loop.ClosedLoop`'s seams:

* ``observe`` turns the true observation into what the agents believe: faults take effect,
  own positions are measured (:mod:`maacc_mj.estimation`), targets are detected and tracked,
  messages are broadcast and delivered (:mod:`maacc_mj.comms`), and each agent's partition is
  computed from its knowledge (:mod:`maacc_mj.distributed`); it also records the truth
  (positions, the partition of the live agents, H_true) next to the beliefs;
* ``command`` applies the actuator-side faults (:mod:`maacc_mj.faults`);
* ``finish`` (called by the runner) adds the recorded arrays to ``metrics.npz`` and the
  answers (coverage loss, recovery times, comms statistics, tracking RMSE and NEES) to
  ``summary.json`` (:mod:`maacc_mj.resilience`).

Every random number comes from a generator of its own, derived from the run's seed and the
effect's name (:func:`effect_rng`), so a run is a pure function of (scenario, seed) and
switching one effect on does not shift another's random stream.
"""
from __future__ import annotations

import copy
import dataclasses
import zlib
from collections.abc import Callable
from typing import Any

import numpy as np

from .comms import Network
from .controllers.base import Observation
from .distributed import Belief, PartitionCache, believed_coverage
from .estimation import TargetTracker, monte_carlo_nees, nees, nees_bounds
from .faults import FaultState
from .resilience import RECOVERY_TOL, coverage_loss, cvt_optimum, recovery_time, stays_below

__all__ = ["Effects", "effect_hooks", "effect_rng", "has_effects", "random_elements", "strip_effects",
           "EFFECT_SECTIONS"]

#: the scenario sections that switch an effect on
EFFECT_SECTIONS = ("execution", "comms", "faults", "localization", "tracking")
#: per-pair arrays (n × n per row) are recorded up to this many agents
PAIR_RECORD_MAX = 64


def effect_rng(seed: int, name: str) -> np.random.Generator:
    """The generator of one effect's random stream: ``SeedSequence(seed)`` spawned with a key
    fixed by the effect's name (independent of every other stream, and of the controller's
    ``default_rng(seed)``)."""
    return np.random.default_rng(np.random.SeedSequence(int(seed), spawn_key=(zlib.crc32(name.encode()),)))


def has_effects(scenario: Any) -> bool:
    ex = getattr(scenario, "execution", None)
    return bool((ex is not None and ex.mode != "centralized") or getattr(scenario, "comms", None) is not None
                or getattr(scenario, "faults", ()) or getattr(scenario, "localization", None) is not None
                or getattr(scenario, "tracking", None) is not None)


def random_elements(scenario: Any) -> list[str]:
    """The scenario's elements that draw from the run's seed (``comms.drop``, a random
    ``comms.latency_distribution``, ``localization`` noise, ``tracking``); empty when a run of a
    deterministic law is the same for every seed (a sweep over seeds then only replicates it)."""
    out = []
    c = getattr(scenario, "comms", None)
    if c is not None and c.drop > 0:
        out.append("comms.drop")
    if c is not None and c.latency_distribution != "fixed" and c.latency > 0:
        out.append("comms.latency_distribution")
    loc = getattr(scenario, "localization", None)
    if loc is not None and (loc.sigma > 0 or loc.velocity_sigma > 0):
        out.append("localization")
    if getattr(scenario, "tracking", None) is not None:
        out.append("tracking")
    return out


def effect_hooks(scenario: Any) -> tuple:
    """The hooks a scenario's effects need (empty when every effect is off)."""
    return (Effects(scenario),) if has_effects(scenario) else ()


def strip_effects(scenario: Any, only_faults: bool = False) -> Any:
    """The same scenario with every effect off (or only the ``[[faults]]`` removed)."""
    from .scenario import parse_scenario

    raw = copy.deepcopy(dict(scenario.raw))
    for s in (("faults",) if only_faults else EFFECT_SECTIONS):
        raw.pop(s, None)
    if only_faults:
        raw.setdefault("execution", {})["reference"] = "none"
    return parse_scenario(raw, scenario.source)


class Effects:
    """The loop hook of every effect (see the module docstring)."""

    def __init__(self, scenario: Any):
        self.scenario = scenario
        self.n = scenario.agents.n
        self.L = len(scenario.targets)
        self.distributed = scenario.execution.mode == "distributed"
        self.faults = FaultState(scenario.faults, self.n)

    # ------------------------------------------------------------------ hook: reset
    def reset(self, loop: Any) -> None:
        sc, n, L = self.scenario, self.n, self.L
        seed = getattr(loop, "seed", sc.sim.seed)
        self.faults.reset()
        self.rng_pos = effect_rng(seed, "localization.position")
        self.rng_vel = effect_rng(seed, "localization.velocity")
        self.network = None
        if self.distributed:
            from .comms import CommsSpec

            self.network = Network(sc.comms or CommsSpec(), n, loop.dt, sc.workspace,
                                   effect_rng(seed, "comms.drop"), effect_rng(seed, "comms.latency"))
            self.network.start(loop.world.positions())
        self.tracker = None
        if sc.tracking is not None:
            self.tracker = TargetTracker(sc.tracking, n, L, effect_rng(seed, "tracking.detect"),
                                         effect_rng(seed, "tracking.noise"))
        self.known_dead = np.zeros((n, n), dtype=bool)  # [i, j]: i knows j is lost
        self.last_mass = np.ones(n)
        self.last_gmass = np.ones(n)
        self._k = -1
        self._obs: Observation | None = None
        K = loop.n_steps + 1
        z = lambda *s: np.full((K, *s), np.nan)
        self.rows: dict[str, np.ndarray] = {
            "alive": np.ones((K, n), dtype=bool), "true_positions": z(n, 2), "true_errors": z(n, 2),
            "H_true": z(), "H_norm_true": z(), "H_believed": z(), "H_norm_believed": z(),
            "true_targets": z(L, 2), "true_target_velocities": z(L, 2),
        }
        if self.network is not None:
            for name in ("msgs_sent", "msgs_delivered", "msgs_dropped", "msgs_out_of_range"):
                self.rows[name] = np.zeros(K, dtype=np.int64)
            self.rows["comms_age_max"] = z(n)
            self.rows["comms_age_mean"] = z(n)
            if n <= PAIR_RECORD_MAX:
                self.rows["comms_age"] = z(n, n)
                self.rows["belief_positions"] = z(n, n, 2)
        if self.tracker is not None:
            self.rows.update({"target_estimates": z(L, 2), "target_velocity_estimates": z(L, 2),
                              "target_covariances": z(L, 4, 4), "target_nees": z(L),
                              "target_nees_position": z(L), "target_detections": np.zeros((K, L), dtype=np.int64)})

    # ------------------------------------------------------------------ hook: observe
    def observe(self, loop: Any, obs: Observation) -> Observation:
        k = loop.k
        if k == self._k and self._obs is not None:   # idempotent per control instant
            return self._obs
        sc, n, t = self.scenario, self.n, obs.t
        ws = sc.workspace
        for f in self.faults.activate(t):
            if f.kind == "loss" and (f.params.announce or not self.distributed):
                self.known_dead[:, f.agent] = True
        alive = self.faults.alive.copy()
        p_true, v_true = np.asarray(obs.positions, float), np.asarray(obs.velocities, float)

        # own position and velocity, measured
        p_meas, v_meas = p_true + self.faults.bias, v_true
        loc = sc.localization
        if loc is not None:
            p_meas = p_meas + self.rng_pos.standard_normal((n, 2)) * loc.sigma
            v_meas = v_true + self.rng_vel.standard_normal((n, 2)) * loc.velocity_sigma

        # the targets, as known
        tp, tv = np.asarray(obs.target_positions, float), np.asarray(obs.target_velocities, float)
        est = None
        if self.tracker is not None:
            det = self.tracker.measure_until(t, p_true, alive, lambda tm: loop.world.targets(tm)[0])
            est = self.tracker.estimates(t)
            ok, ep, ev, _ = est
            density = loop.density(ep[ok], ev[ok])
            obs_tp, obs_tv = ep, ev
        else:
            density = loop.density(tp, tv)
            obs_tp, obs_tv = tp, tv

        cache = PartitionCache(lambda g: loop.partition(g, density, t))
        everyone = np.arange(n)
        if self.tracker is None:   # the loop's partition is the one of the true positions
            cache._memo[everyone.tobytes() + b"|" + np.ascontiguousarray(p_true).tobytes()] = obs.coverage

        beliefs: list[Belief | None] = [None] * n
        if self.network is not None:
            cnt = self.network.step(k, t, alive, p_meas, v_meas, p_true)
            bel = self.network.believed(t, sc.execution.predict)
            ages_now = self.network.ages(t)
            member = self.network.known & ~self.known_dead
            for i in np.flatnonzero(alive):
                m = member[i].copy()
                m[i] = True
                members = np.flatnonzero(m)
                g = bel[i, members]
                g[np.searchsorted(members, i)] = p_meas[i]
                g = _inside(ws, g)
                beliefs[i] = Belief(int(i), members, g, cache(members, g), _ro(ages_now[i, members]))
        else:
            members = np.flatnonzero(alive & ~self.known_dead.any(axis=0))
            g = _inside(ws, p_meas[members])
            shared = cache(members, g)
            for i in members:
                beliefs[i] = Belief(int(i), members, g, shared)
        cov = believed_coverage(beliefs, obs.coverage, p_meas, (self.last_mass, self.last_gmass))
        self.last_mass = np.where(alive, cov.masses, self.last_mass)
        self.last_gmass = np.where(alive, cov.gen_masses, self.last_gmass)

        # the truth: the partition of the live agents' true positions and the true density
        if alive.all():
            true_cov = obs.coverage
        else:
            true_cov = loop.partition(p_true[alive], loop.density(tp, tv), t)
        # team-level numbers of the observation are the truth (what the team achieves; the
        # environments' rewards use them); what the agents' own cells add up to is H_believed
        H_bel, Hn_bel = cov.H, cov.H_norm
        cov = dataclasses.replace(cov, H=true_cov.H, H_norm=true_cov.H_norm, total_mass=true_cov.total_mass)
        r = self.rows
        r["alive"][k] = alive
        r["true_positions"][k] = p_true
        te = np.full((n, 2), np.nan)
        te[alive] = np.asarray(true_cov.gen_centroids) - p_true[alive]
        r["true_errors"][k] = te
        r["H_true"][k], r["H_norm_true"][k] = true_cov.H, true_cov.H_norm
        r["H_believed"][k], r["H_norm_believed"][k] = H_bel, Hn_bel
        r["true_targets"][k], r["true_target_velocities"][k] = tp, tv
        if self.network is not None:
            r["msgs_sent"][k], r["msgs_delivered"][k] = cnt.sent, cnt.delivered
            r["msgs_dropped"][k], r["msgs_out_of_range"][k] = cnt.dropped, cnt.out_of_range
            age = ages_now.copy()  # the network has not changed since the beliefs were built
            age[~alive] = np.nan
            off = age.copy()
            np.fill_diagonal(off, np.nan)
            with np.errstate(all="ignore"):
                okrow = np.isfinite(off).any(axis=1)
                r["comms_age_max"][k] = np.where(okrow, np.nanmax(np.where(np.isfinite(off), off, -np.inf), axis=1),
                                                 np.nan)
                r["comms_age_mean"][k] = np.where(okrow, np.nansum(off, axis=1) / np.maximum(
                    np.isfinite(off).sum(axis=1), 1), np.nan)
            if "comms_age" in r:
                r["comms_age"][k] = age
                bp = np.full((n, n, 2), np.nan)
                for j, b in enumerate(beliefs):
                    if b is not None:
                        bp[j, b.members] = b.positions
                r["belief_positions"][k] = bp
        if est is not None:
            ok, ep, ev, P = est
            r["target_estimates"][k], r["target_velocity_estimates"][k] = ep, ev
            r["target_covariances"][k] = P
            r["target_detections"][k] = det
            for h in np.flatnonzero(ok):
                x = np.concatenate([ep[h], ev[h]])
                xt = np.concatenate([tp[h], tv[h]])
                r["target_nees"][k, h] = nees(xt, x, P[h])
                r["target_nees_position"][k, h] = nees(tp[h], ep[h], P[h][:2, :2])

        self._k = k
        self._obs = Observation(t=t, positions=p_meas, velocities=v_meas, target_positions=obs_tp,
                                target_velocities=obs_tv, coverage=cov, control_period=obs.control_period,
                                beliefs=tuple(beliefs) if self.distributed else None)
        return self._obs

    # ------------------------------------------------------------------ hook: command
    def command(self, loop: Any, u: np.ndarray) -> np.ndarray:
        return self.faults.command(u) if self.faults.modifies_commands else u

    # ------------------------------------------------------------------ results
    def finish(self, loop: Any, metrics: dict[str, np.ndarray], summary: dict[str, Any],
               rerun: Callable[[Any], Any] | None = None) -> None:
        """Add the recorded arrays to ``metrics`` and the answers to ``summary`` (in place);
        ``rerun(scenario)`` runs the reference (same controller and seed) and returns its
        metrics, or None when it cannot."""
        sc, r = self.scenario, self.rows
        N = loop.n_steps
        t = metrics["t"]
        alive = r["alive"]
        ten = np.linalg.norm(r["true_errors"], axis=-1)
        r["true_error_norm"] = ten
        with np.errstate(all="ignore"):
            r["true_max_error"] = np.nanmax(np.where(alive, ten, -np.inf), axis=1)
        thr = sc.sim.error_threshold
        eff: dict[str, Any] = {
            "mode": sc.execution.mode,
            "H_norm_true_final": float(r["H_norm_true"][N]),
            "H_norm_true_mean": float(np.mean(r["H_norm_true"])),
            "H_norm_believed_final": float(r["H_norm_believed"][N]),
            "true_final_max_error": float(r["true_max_error"][N]),
            "true_time_to_threshold": _first_below(t, r["true_max_error"], thr),
            "true_settling_time": stays_below(t, r["true_max_error"], thr),
        }
        self._fault_metrics(loop, t, eff)
        self._reference(rerun, t, metrics, summary, eff)
        if self.network is not None:
            sent = int(r["msgs_sent"].sum())
            eff["comms"] = {
                "sent": sent, "delivered": int(r["msgs_delivered"].sum()), "dropped": int(r["msgs_dropped"].sum()),
                "out_of_range": int(r["msgs_out_of_range"].sum()),
                "delivered_fraction": float(r["msgs_delivered"].sum() / sent) if sent else None,
                "mean_age": _nanmean(r["comms_age_mean"]), "max_age": _nanmax(r["comms_age_max"]),
            }
        if self.tracker is not None:
            eff["tracking"] = self._tracking_metrics(t)
            if self.scenario.tracking.consistency_runs > 0:
                eff["tracking"]["monte_carlo"] = self._tracking_monte_carlo(loop, t)
        metrics.update({k: v.copy() for k, v in r.items()})
        summary["alive"] = alive[N].tolist()
        summary["final_positions"] = r["true_positions"][N].tolist()
        summary["effects"] = eff

    def _fault_metrics(self, loop: Any, t: np.ndarray, eff: dict[str, Any]) -> None:
        """Per fault: when it took effect, the new optimum (the generalized CVT of the live
        agents nearest where they end the segment, traced back row by row; stuck agents held
        where they are), and what recovered and when (:func:`_recovery`)."""
        sc, r = self.scenario, self.rows
        out = []
        starts = sorted({tt for _, tt in self.faults.activated})
        kk = [int(np.argmin(np.abs(t - s))) for s in starts]
        optimum = np.full(len(t), np.nan)
        thr = sc.sim.error_threshold
        for seg, k0 in enumerate(kk):
            k1 = kk[seg + 1] - 1 if seg + 1 < len(kk) else len(t) - 1
            live = r["alive"][k0]
            stuck = np.zeros(self.n, dtype=bool)
            for f, tt in self.faults.activated:
                if f.kind == "stuck" and tt <= starts[seg]:
                    stuck[f.agent] = True
            fixed = stuck[live]
            tp, tv = r["true_targets"], r["true_target_velocities"]
            static = bool(np.all(tv[k0:k1 + 1] == 0) and np.all(tp[k0:k1 + 1] == tp[k0]))
            p = r["true_positions"][k1][live]
            for k in range(k1, k0 - 1, -1):
                dens = loop.density(tp[k], tv[k])
                cov = lambda q, dens=dens, k=k: loop.partition(q, dens, float(t[k]))
                p = p.copy()
                p[fixed] = r["true_positions"][k][live][fixed]   # a stuck agent is where it is
                p, cs, _ = cvt_optimum(p, cov, tol=1e-9 if k == k1 else 1e-7,
                                       max_iter=2000 if k == k1 else 200, fixed=fixed)
                optimum[k] = cs.H_norm
                if static:
                    optimum[k0:k1 + 1] = cs.H_norm
                    break
            seg_t = t[k0:k1 + 1]
            rec, why = _recovery(seg_t, r["H_norm_true"][k0:k1 + 1], optimum[k0:k1 + 1])
            err_t = stays_below(seg_t, r["true_max_error"][k0:k1 + 1], thr)
            free = r["alive"][k0:k1 + 1] & ~stuck[None, :]
            ten = np.where(free, r["true_error_norm"][k0:k1 + 1], -np.inf)
            with np.errstate(all="ignore"):
                free_max = np.where(free.any(axis=1), ten.max(axis=1), 0.0)
            true_t = stays_below(seg_t, free_max, thr)
            for f, tt in self.faults.activated:
                if tt == starts[seg]:
                    entry = {"kind": f.kind, "agent": f.agent, "at": f.at, "took_effect": float(tt),
                             "optimum_H_norm": float(optimum[k1]), "H_norm_at_fault": float(r["H_norm_true"][k0]),
                             "recovery_time": rec, "error_recovery_time": None if err_t is None else err_t - tt,
                             "true_error_recovery_time": None if true_t is None else true_t - tt,
                             "segment_end": float(t[k1])}
                    if why is not None:
                        entry["recovery_time_reason"] = why
                    if true_t is None:
                        j = int(np.argmax(ten[-1]))
                        entry["true_error_recovery_reason"] = (
                            f"the largest true error of the free live agents is {free_max[-1]:.3g} m (agent {j}) at "
                            f"the end of the segment, above sim.error_threshold = {thr:g} m"
                            + (f" (agent {f.agent} believes its position {np.hypot(*f.params.offset):.3g} m from "
                               "where it is)" if f.kind == "sensor_bias" else ""))
                    if stuck.any():
                        entry["held_fixed"] = np.flatnonzero(stuck).tolist()
                    out.append(entry)
        r["H_norm_optimum"] = optimum
        eff["faults"] = out
        if kk:
            k0 = kk[0]
            eff["coverage_loss_vs_optimum"] = coverage_loss(t[k0:], optimum[k0:], r["H_norm_true"][k0:])

    def _reference(self, rerun, t, metrics, summary, eff) -> None:
        ref = self.scenario.execution.reference
        if ref == "none" or rerun is None:
            eff["reference"] = None
            return
        if ref == "faults_off" and not self.scenario.faults:
            m = {"H_norm": self.rows["H_norm_true"], "applied_commands": metrics["applied_commands"]}
        else:
            m = rerun(strip_effects(self.scenario, only_faults=ref == "faults_off"))
            if m is None:
                eff["reference"] = None
                return
            m = {"H_norm": m.get("H_norm_true", m["H_norm"]), "applied_commands": m["applied_commands"]}
        N, dt = len(t) - 1, self.scenario.sim.control_period
        e_ref = float(((np.asarray(m["applied_commands"])[:N] ** 2).sum(-1) * dt).sum())
        self.rows["reference_H_norm"] = np.asarray(m["H_norm"], float)
        eff["reference"] = ref
        eff["coverage_loss"] = coverage_loss(t, m["H_norm"], self.rows["H_norm_true"])
        eff["reference_H_norm_mean"] = float(np.mean(m["H_norm"]))
        eff["reference_team_energy"] = e_ref
        eff["team_energy_ratio"] = float(summary["team_energy"] / e_ref) if e_ref > 0 else None

    def _tracking_metrics(self, t: np.ndarray) -> dict[str, Any]:
        r, sp = self.rows, self.scenario.tracking
        ok = np.isfinite(r["target_nees"])
        ep = r["target_estimates"] - r["true_targets"]
        ev = r["target_velocity_estimates"] - r["true_target_velocities"]
        samples = int(ok.sum())
        out: dict[str, Any] = {"measurement_sigma": sp.sigma, "samples": samples,
                               "detections": int(r["target_detections"].sum())}
        if samples == 0:
            return out
        out["rmse_position"] = float(np.sqrt(np.mean((ep[ok] ** 2).sum(-1) / 2.0)))
        out["rmse_velocity"] = float(np.sqrt(np.mean((ev[ok] ** 2).sum(-1) / 2.0)))
        # time averages along this one run (its samples are correlated in time, so no χ² interval
        # applies to them; the Monte Carlo replay below is the consistency test)
        out["nees_time_average"] = float(np.mean(r["target_nees"][ok]))
        out["nees_position_time_average"] = float(np.mean(r["target_nees_position"][ok]))
        first = np.flatnonzero(ok.any(axis=1))
        out["first_track_time"] = float(t[first[0]]) if first.size else None
        return out


    def _tracking_monte_carlo(self, loop: Any, t: np.ndarray) -> dict[str, Any]:
        """The filter's Monte Carlo NEES test on this run's agent trajectory (estimation.monte_carlo_nees)."""
        M = self.scenario.tracking.consistency_runs
        seed = getattr(loop, "seed", self.scenario.sim.seed)
        rngs = [(effect_rng(seed, f"tracking.mc.{m}.detect"), effect_rng(seed, f"tracking.mc.{m}.noise"))
                for m in range(M)]
        res = monte_carlo_nees(self.scenario.tracking, loop.world.targets, t, self.rows["true_positions"],
                               self.rows["alive"], rngs)
        self.rows["target_anees_monte_carlo"] = res.pop("per_instant_anees")
        lo, hi = res["bounds_95"]
        res["bounds_95"] = [lo, hi]
        # the time average of the M-run averages is an average of M·N NEES values: its interval is
        # χ²(M·N·dof)/(M·N) (the per-instant one, χ²(M·dof)/M, is for each instant)
        if res["anees_mean"] is not None:
            a_lo, a_hi = nees_bounds(4, res["runs"] * res["instants"])
            res["bounds_95_time_average"] = [a_lo, a_hi]
            res["consistent"] = bool(a_lo <= res["anees_mean"] <= a_hi)
        else:
            res["bounds_95_time_average"] = None
            res["consistent"] = False
        return res


def _recovery(t: np.ndarray, h: np.ndarray, optimum: np.ndarray) -> tuple[float | None, str | None]:
    """(H-based recovery time, None) or (None, why it is undefined): H_norm never left its
    1 % band around the optimum (the fault does not show in the coverage; a 0.0 would say
    "recovered at once"), or it is not back in the band by the end of the segment."""
    with np.errstate(all="ignore"):
        off = np.abs(np.asarray(h, float) - optimum) / np.abs(optimum)
    if not np.isfinite(off).all():
        return None, "the optimum could not be computed for every row of the segment"
    if np.all(off <= RECOVERY_TOL + 1e-15):
        return None, (f"H_norm never left its {RECOVERY_TOL:.0%} band around the optimum: the fault does not "
                      f"show in the coverage (see true_error_recovery_time)")
    rec = recovery_time(t, h, optimum, RECOVERY_TOL)
    if rec is None:
        return None, (f"H_norm is not back within {RECOVERY_TOL:.0%} of the optimum by the end of the segment "
                      f"(t = {float(t[-1]):g} s)")
    return rec, None


def _ro(a: np.ndarray) -> np.ndarray:
    a = np.array(a, dtype=float)
    a.flags.writeable = False
    return a


def _inside(ws: Any, g: np.ndarray) -> np.ndarray:
    """Generators outside Ω (noise, bias) projected onto it, so every cell is non-empty."""
    return g if ws.contains(g, tol=0.0).all() else ws.project_inside(g)


def _first_below(t: np.ndarray, x: np.ndarray, thr: float) -> float | None:
    b = np.flatnonzero(np.asarray(x) < thr)
    return float(t[b[0]]) if b.size else None


def _nanmean(x: np.ndarray) -> float | None:
    x = np.asarray(x, float)
    return float(np.nanmean(x)) if np.isfinite(x).any() else None


def _nanmax(x: np.ndarray) -> float | None:
    x = np.asarray(x, float)
    return float(np.nanmax(x)) if np.isfinite(x).any() else None
