"""A run: :class:`~maacc_mj.loop.ClosedLoop` + controller + :class:`~maacc_mj.metrics.Recorder`.

:func:`run` is a pure function of its scenario and seed: no global state, every random
number from one ``numpy.random.Generator`` seeded by the run, MuJoCo stepped
deterministically. It is where a controller meets the loop: it resolves the controller,
calls ``reset``/``act``/``info`` (reporting any failure with the controller, agent and
time), records every row and writes the results folder.
"""
from __future__ import annotations

import math
import os
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .controllers.base import (
    CENTROID_KINDS,
    ControllerContext,
    ControllerError,
    Observation,
    accepted_params,
    available_controllers,
    controller_name,
    make_controller,
)
from .errors import RunError
from .guards import MAX_ACT_TIMEOUT, ActTimeLimit, ActTimeout, RunTimeout
from .loop import ClosedLoop
from .metrics import Recorder, make_summary
from .plant import PlantProbe
from .scenario import Scenario, ScenarioError
from .world import World


@dataclass
class RunResult:
    """What a run produced; :mod:`maacc_mj.outputs` writes it to a folder."""

    scenario: Scenario
    controller: str
    params: dict[str, Any]
    seed: int
    metrics: dict[str, np.ndarray]
    summary: dict[str, Any]
    wall_time: float
    out_dir: Path | None = None
    world: World | None = field(default=None, repr=False)

    def _repr_html_(self) -> str:
        """Jupyter's view: summary table, figure panels (the folder's, else drawn in memory)
        and the video if the folder has one (:mod:`maacc_mj.results`)."""
        from .results import folder_figures, folder_video, rendered_figures, run_html

        d = self.out_dir
        figures: list = folder_figures(Path(d)) if d is not None else []
        if not figures:
            figures = rendered_figures(self.summary, self.metrics, self.scenario)
        return run_html(self.summary, self.metrics, figures=figures,
                        video=folder_video(Path(d)) if d is not None else None,
                        source=str(d) if d is not None else None)


def _progress(total: int, enabled: bool | None, desc: str):
    if enabled is None:
        enabled = sys.stderr.isatty() and not os.environ.get("CI")
    if not enabled:
        return None
    from tqdm import tqdm

    return tqdm(total=total, desc=desc, unit="step", leave=False)


def _describe(exc: BaseException) -> str:
    """``SystemExit(3)`` / ``RuntimeError: boom`` — what a plug-in raised, on one line."""
    if isinstance(exc, SystemExit):
        return f"SystemExit({exc.code!r}) (a controller may not end the program)"
    return f"{type(exc).__name__}: {exc}"


def check_scenario_controller(scenario: Scenario, trust_code: bool = False) -> None:
    """Refuse a scenario file whose ``[controller] name`` names code (``module:Class``)
    unless the caller trusts it (``trust_code``; ``--allow-code``): a scenario is data."""
    name = scenario.controller.name
    if ":" in name and not trust_code:
        raise ScenarioError(scenario.source, "controller.name", (
            f"{name!r} names Python code (module:Class); a scenario file may name only registered "
            f"controllers ({', '.join(sorted(available_controllers()))}). To run code a file names, "
            f"trust it explicitly: `maacc-mj run ... --allow-code` or run(..., trust_code=True); or give "
            f"the class yourself: --controller {name} / run(scenario, {name!r})"))


def resolve_controller(scenario: Scenario, controller: str | Any | None = None,
                       params: Mapping[str, Any] | None = None, *,
                       trust_code: bool = False) -> tuple[Any, str, dict[str, Any]]:
    """(instance, name, parameters) of :func:`run`'s ``controller``/``params`` arguments: a
    registered name, ``module:Class``, an instance, or None for the scenario's — which must
    be a registered name unless ``trust_code`` (:func:`check_scenario_controller`)."""
    if controller is None or isinstance(controller, str):
        if controller is None:
            check_scenario_controller(scenario, trust_code)
        cname = controller or scenario.controller.name
        cparams = dict(scenario.controller.params)
        if cname != scenario.controller.name:
            # Switching controllers keeps the scenario's shared parameters (kp, centroid)
            # that the new one accepts; explicit ``params`` stay strict.
            cparams = accepted_params(cname, cparams)
        cparams.update(params or {})
        try:
            ctrl = make_controller(cname, cparams)
        except ValueError as exc:
            raise ScenarioError(scenario.source, "controller", str(exc)) from None
    else:
        ctrl, cparams = controller, dict(params or {})
        cname = controller_name(ctrl, type(controller).__name__)
    return ctrl, controller_name(ctrl, cname), cparams


#: what each coverage-state requirement of a controller (``requires``) is, for messages
REQUIREMENTS = {"centroids": "the centroid error (c_i − p_i, geodesically p_i + G_i)",
                "dcdt": "∂_t of the centroid (∂_t c_i)", "dmdt": "∂_t of the cell mass (∂_t m_i)",
                "jacobian": "the Jacobian blocks ∂c_i/∂p_j of the centroid term"}


def check_supported(ctrl: Any, cname: str, scenario: Scenario) -> None:
    """Refuse, before the run, a controller whose law cannot be posed on the geodesic
    partition of non-convex water (naming it and what is missing); convex water: nothing."""
    from .harbour import is_harbour

    if not is_harbour(scenario.workspace):
        return
    from .geodesic import PROVIDES  # (with SciPy and Shapely: not imported for convex water)

    need = tuple(getattr(ctrl, "requires", ("centroids",)))
    missing = [r for r in need if r not in PROVIDES]
    if missing:
        what = "; ".join(REQUIREMENTS.get(m, m) for m in missing)
        raise ScenarioError(scenario.source, "controller.name",
                            f"controller {cname!r} cannot run in non-convex water: its law needs {what}, "
                            f"which the geodesic partition does not provide (docs/controllers.md, "
                            f"'Non-convex water'); use lloyd, energy_efficient or cortes")


def start_controller(ctrl: Any, cname: str, loop: ClosedLoop, seed: int) -> ControllerContext:
    """``ctrl.reset`` with the run's context: the run's seeded generator and a plant probe on
    ``loop`` (failures name the controller)."""
    sc = loop.scenario
    ctx = ControllerContext(n_agents=loop.n, workspace=sc.workspace, control_period=loop.dt,
                            duration=sc.sim.duration, sensing_mu=loop.sensing.mu,
                            sensing_lam=loop.sensing.lam, seed=seed, rng=np.random.default_rng(seed),
                            plant=PlantProbe(loop))
    loop.commander = cname
    try:
        ctrl.reset(ctx)
    except (Exception, SystemExit) as exc:
        raise ControllerError(cname, 0.0, f"reset() raised {_describe(exc)}") from exc
    return ctx


def controller_act(ctrl: Any, cname: str, obs: Observation, limit: ActTimeLimit | None = None,
                   run_left: float | None = None, run_timeout: RunTimeout | None = None) -> Any:
    """``ctrl.act(obs)``, within ``limit`` (an entered :class:`~maacc_mj.guards.ActTimeLimit`)
    if given; an exception, ``SystemExit`` or the time limit becomes a :class:`ControllerError`
    naming the time. ``KeyboardInterrupt`` stays an interruption. ``run_left`` (s) is what is
    left of the run's wall-time budget: when it is shorter than the act limit and runs out, the
    run stops with ``run_timeout`` (a :class:`~maacc_mj.guards.RunTimeout`)."""
    run_binds = run_left is not None and (limit is None or limit.seconds is None or run_left < limit.seconds)
    try:
        if limit is None:
            return ctrl.act(obs)
        with limit.call(run_left if run_binds else None):
            return ctrl.act(obs)
    except ControllerError:
        raise
    except ActTimeout:
        if run_binds and run_timeout is not None:
            raise run_timeout from None
        seconds = limit.seconds if limit is not None else None
        raise ControllerError(cname, obs.t, f"act() did not return within its time limit of {seconds:g} s "
                              f"(sim.act_timeout / --act-timeout; 0 = no limit)") from None
    except (Exception, SystemExit) as exc:
        raise ControllerError(cname, obs.t, f"act() raised {_describe(exc)}") from exc


def act_time_limit(scenario: Scenario, act_timeout: Any = None, *, armed: bool = False) -> ActTimeLimit:
    """The run's :class:`~maacc_mj.guards.ActTimeLimit`: ``act_timeout`` (s; 0 = off) or, when
    None, the scenario's ``sim.act_timeout``; a bad value is a :class:`ScenarioError` naming it."""
    if act_timeout is None:
        return ActTimeLimit(getattr(scenario.sim, "act_timeout", None), armed=armed)
    if isinstance(act_timeout, bool) or not isinstance(act_timeout, (int, float)):
        raise ScenarioError(scenario.source, "act_timeout (--act-timeout)",
                            f"must be a number of seconds (0: no limit), got {type(act_timeout).__name__} "
                            f"{act_timeout!r}")
    if not (math.isfinite(act_timeout) and 0 <= act_timeout <= MAX_ACT_TIMEOUT):
        raise ScenarioError(scenario.source, "act_timeout (--act-timeout)",
                            f"must be a number of seconds in [0, {MAX_ACT_TIMEOUT:g}] (0: no limit), "
                            f"got {act_timeout!r}")
    return ActTimeLimit(float(act_timeout), armed=armed)


def _reference_runner(controller: Any, ctrl: Any, params: Mapping[str, Any] | None, seed: int,
                      trust_code: bool, act_timeout: Any = None, deadline: float | None = None):
    """How to run a reference (the same controller and seed on another scenario) for the
    effects' coverage loss: by name, or on a copy of the instance taken before its reset; under
    the run's own act time limit and within what is left of its wall-time budget."""
    if controller is None or isinstance(controller, str):
        same: Any = controller
    else:
        import copy

        try:
            same = copy.deepcopy(ctrl)
        except Exception:  # an instance that cannot be copied: no reference
            return None

    def rerun(sc: Scenario) -> dict[str, np.ndarray]:
        left = None if deadline is None else max(deadline - time.monotonic(), 1e-3)
        return run(sc, same, params=params, seed=seed, progress=False, trust_code=trust_code,
                   act_timeout=act_timeout, run_timeout=left).metrics

    return rerun


def run(
    scenario: Scenario,
    controller: str | Any | None = None,
    *,
    params: Mapping[str, Any] | None = None,
    seed: int | None = None,
    out_dir: str | Path | None = None,
    progress: bool | None = None,
    on_step: Callable[[int, Observation, np.ndarray], None] | None = None,
    extra_writers: Sequence[Callable[[Path, dict, dict], Any]] = (),
    trust_code: bool = False,
    act_timeout: float | None = None,
    run_timeout: float | None = None,
) -> RunResult:
    """Run one scenario closed loop and (optionally) write its results folder.

    ``controller`` is a registered name, ``module:Class``, an instance following the
    controller protocol, or None for the scenario's ``[controller]``. ``params`` (with a
    name) override the scenario's controller parameters. ``seed`` overrides ``sim.seed``.
    ``extra_writers`` add files to the results folder before ``summary.json``
    (:func:`maacc_mj.outputs.write_run`; ``maacc-mj run`` adds figures and video).

    Before the world is built: the seed, the controller, the results folder
    (:func:`maacc_mj.outputs.check_out_dir`) and the memory the run needs
    (:func:`maacc_mj.budget.check`) are checked.

    A scenario file is data: its ``[controller] name`` may only be a registered controller,
    unless ``trust_code=True`` lets it name ``module:Class`` code (``controller`` given here
    is the caller's own choice and may always be ``module:Class``; docs/errors.md).
    ``act_timeout`` (s) bounds each ``act()`` call's wall-clock time: None takes the
    scenario's ``sim.act_timeout`` (60 s by default), 0 switches the limit off;
    ``run_timeout`` (s) bounds the whole run's (checked at every control step and inside
    ``act()``; a :class:`~maacc_mj.guards.RunTimeout`).
    """
    seed = scenario.sim.seed if seed is None else int(seed)
    if seed < 0:
        raise ScenarioError(scenario.source, "seed", f"must be a non-negative integer, got {seed}")
    if run_timeout is not None and not (float(run_timeout) > 0 and np.isfinite(float(run_timeout))):
        raise ValueError(f"run time limit must be a positive number of seconds, got {run_timeout!r}")
    deadline = None if run_timeout is None else time.monotonic() + float(run_timeout)
    limit = act_time_limit(scenario, act_timeout, armed=run_timeout is not None)
    ctrl, cname, cparams = resolve_controller(scenario, controller, params, trust_code=trust_code)
    kind = getattr(ctrl, "centroid", "generalized")
    if kind not in CENTROID_KINDS:
        raise ControllerError(cname, 0.0, f"its centroid is {kind!r}, not one of {', '.join(CENTROID_KINDS)}")
    check_supported(ctrl, cname, scenario)
    from . import budget
    from .outputs import check_out_dir

    if out_dir is not None:
        check_out_dir(out_dir)
    budget.check(scenario)

    t0 = time.perf_counter()
    loop = ClosedLoop(scenario)
    loop.seed = seed  # the effects' random streams (maacc_mj.effects) are drawn from it at reset
    finishers = [h for h in loop.hooks if callable(getattr(h, "finish", None))]
    rerun = (_reference_runner(controller, ctrl, params, seed, trust_code, act_timeout, deadline)
             if finishers else None)
    world = loop.world
    try:  # what the controller's output means: velocities (default) or e.g. thrusts
        world.set_command_kind(getattr(ctrl, "command_kind", "velocity"))
    except ValueError as exc:
        raise ScenarioError(scenario.source, "agents.vehicle", f"controller {cname!r}: {exc}") from None
    sim = scenario.sim
    n, L = scenario.agents.n, len(scenario.targets)
    N = sim.n_control_steps
    start_controller(ctrl, cname, loop, seed)

    rec = Recorder(n, N, L, loop.dt)
    trace_every = max(1, int(round(1.0 / (sim.trace_rate * sim.physics_step))))
    obs = _observed(loop.reset, loop, cname)
    rec.log_trace(0.0, world.data.qpos.copy(), obs.target_positions)
    bar = _progress(N, progress, f"{scenario.name} / {cname}")
    has_info = callable(getattr(ctrl, "info", None))
    try:
        limit.__enter__()
        for k in range(N + 1):
            t = loop.t
            left = None
            if deadline is not None:
                left = deadline - time.monotonic()
                if left <= 0:
                    raise RunTimeout(scenario.source, cname, t, float(run_timeout or 0.0))
            u_raw = controller_act(ctrl, cname, obs, limit, left,
                                   None if left is None else RunTimeout(scenario.source, cname, t,
                                                                        float(run_timeout or 0.0)))
            u, applied = loop.apply(u_raw, cname)
            if has_info:
                try:
                    rec.log_info(k, ctrl.info() or {})
                except (Exception, SystemExit) as exc:
                    raise ControllerError(cname, t, f"info() raised {_describe(exc)}") from exc
            rec.log(k, t=t, positions=obs.positions, velocities=obs.velocities, coverage=obs.coverage,
                    centroid_kind=kind, targets=obs.target_positions,
                    target_velocities=obs.target_velocities, commands=u,
                    applied=applied)
            rec.log_vehicle(k, world.vehicle.row_metrics(world))
            if on_step is not None:
                on_step(k, obs, applied)
            if k < N:
                log = loop.advance()
                rec.log_forces(k, log.agent_forces.mean(axis=0), world.energy.work, world.energy.force_sq)
                s_ = slice(trace_every - 1, len(log.t), trace_every)
                # copies of the traced rows: views would keep every substep's qpos alive all run
                for tt, q, g in zip(log.t[s_].tolist(), log.qpos[s_].copy(), log.targets[s_].copy()):
                    rec.log_trace(tt, q, g)
                obs = _observed(loop.observe, loop, cname)
                if bar is not None:
                    bar.update(1)
    finally:
        limit.__exit__(None, None, None)
        if bar is not None:
            bar.close()
    wall = time.perf_counter() - t0
    metrics = rec.arrays()
    summary = make_summary(scenario, cname, cparams, seed, metrics, world, wall)
    # a run whose commands were clamped to the walls' speed bound is not the law's own run
    summary["clamped"] = bool(loop.speed_clamped)
    summary["clamping"] = {"commands": loop.clamped_commands, "first_t": loop.first_clamp_t,
                           "speed_bound": loop.speed_bound if math.isfinite(loop.speed_bound) else None}
    for h in finishers:  # faults, comms, estimation: their arrays and answers (maacc_mj.effects)
        h.finish(loop, metrics, summary, rerun)
    result = RunResult(scenario, cname, cparams, seed, metrics, summary, wall, world=world)
    if out_dir is not None:
        from .outputs import write_run
        from .reports import write_learner_tables  # Tables 4.1–4.4 for a learner's run

        result.out_dir = write_run(result, out_dir, extra_writers=(write_learner_tables, *extra_writers))
    return result


def _suspects(loop: ClosedLoop) -> list[int]:
    """The agents a failed coverage computation is probably about: non-finite, on top of
    another one, or outside Ω."""
    p = np.asarray(loop.world.positions(), float)
    ws = loop.scenario.workspace
    bad = ~np.isfinite(p).all(axis=1)
    if bad.any():
        return np.flatnonzero(bad).tolist()
    if len(p) > 1:
        from scipy.spatial import cKDTree

        pairs = cKDTree(p).query_pairs(1e-9 * max(1.0, ws.diameter_scale))
        if pairs:
            return sorted(min(pairs))
    return np.flatnonzero(~ws.inside(p)).tolist()


def _observed(fn: Callable[[], Observation], loop: ClosedLoop, cname: str) -> Observation:
    """``fn()`` (``loop.reset`` or ``loop.observe``) with its coverage checked: a failure, a
    non-finite or a zero-mass result is a :class:`RunError` naming the time and the agents
    (never blamed on the controller, whose commands it would otherwise poison)."""
    src = loop.scenario.source
    try:
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):  # checked below, named
            obs = fn()
    except ZeroDivisionError:
        raise RunError(src, cname, loop.t, "the risk density integrates to zero over the workspace, so no "
                       "centroid is defined (density.phi0 = 0 and every target far from Ω?)") from None
    except (ValueError, FloatingPointError) as exc:
        raise RunError(src, cname, loop.t, f"the coverage cannot be computed: {exc}", _suspects(loop)) from exc
    cov = obs.coverage
    masses = np.stack([cov.masses, cov.gen_masses])
    ok = (np.isfinite(masses).all(axis=0) & (masses > 0).all(axis=0)
          & np.isfinite(cov.centroids).all(axis=1) & np.isfinite(cov.gen_centroids).all(axis=1)
          & np.isfinite(cov.dcdt).all(axis=1) & np.isfinite(cov.plain_dcdt).all(axis=1))
    if not getattr(cov, "geodesic", False):  # geodesic: the blocks are differences computed when a law reads them
        blocks_ok = np.isfinite(cov.jac_blocks).all(axis=(1, 2)) & np.isfinite(cov.plain_jac_blocks).all(axis=(1, 2))
        ok[cov.jac_pairs[~blocks_ok, 0]] = False
    if not ok.all():
        agents = np.flatnonzero(~ok).tolist()
        if (masses[:, agents] == 0).any():
            why = ("the risk density vanishes on their cells (mass 0), so they have no centroid "
                   "(density.phi0 = 0 and every target far away?)")
        else:
            why = ("their coverage quantities (masses, centroids, Jacobians) are not finite: the scenario's "
                   "numbers overflow double precision (density.phi0, density.beta, sensing.mu, "
                   "sensing.lambda, the targets' speeds)")
        raise RunError(src, cname, loop.t, why, agents)
    return obs
