"""The closed loop, once: reset → observe → command → advance (docs/architecture.md).

:class:`ClosedLoop` owns a :class:`~maacc_mj.world.World` and the partition of SPEC §2–3 and
steps them one control period at a time. Everything that runs the loop uses it: the runner
(:func:`maacc_mj.runner.run` = ClosedLoop + controller + Recorder), the Gymnasium and
PettingZoo adapters (:mod:`maacc_mj.envs`) and the plant probe (:mod:`maacc_mj.plant`).

The per-step seams are :class:`LoopHook` methods, called in order for every hook:

* ``observe(loop, obs) -> obs`` — what the agents observe (faults, communication and
  estimation transform the true :class:`Observation` here);
* ``command(loop, u) -> u`` — what is commanded, before the vehicle model turns it into
  actuator controls (actuator faults, saturation studies);
* ``after_advance(loop, log)`` — after each control period's physics (recording, metrics).

The scenario's own effects (faults, communication, estimation: :mod:`maacc_mj.effects`) are
one such hook, added first when the scenario switches any of them on; ``seed`` seeds their
random streams (default ``sim.seed``).

The last-row rule: rows k = 0..N are observed at t_k = kΔ; the command of row N (t = T) is
computed and recorded but never applied (:meth:`ClosedLoop.apply`); its "applied" value is what
the vehicle would have applied.

Guards (:mod:`maacc_mj.guards`, docs/errors.md): every array an observation hands out is
read-only; commands faster than the walls can hold are clamped to the containment speed; a
MuJoCo warning during the physics raises :class:`~maacc_mj.guards.PhysicsError`, and an agent
outside Ω at any physics step of :meth:`ClosedLoop.advance` raises
:class:`~maacc_mj.guards.ContainmentError`.
"""
from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Protocol

import mujoco
import numpy as np

from .controllers.base import ControllerError, Observation
from .density import RiskDensity, Sensing
from .guards import (
    check_containment,
    limit_speed,
    mujoco_warnings,
    raise_mujoco_warnings,
    warn_speed_limited,
    warning_counts,
)
from .harbour import is_harbour
from .partition import CoverageState, compute_coverage
from .scenario import Scenario
from .ties import separate_generators
from .world import StepLog, World

__all__ = ["ClosedLoop", "LoopHook", "StepResult", "check_command", "readonly_observation"]


class LoopHook(Protocol):
    """Optional per-step behaviour plugged into a :class:`ClosedLoop` (implement any subset)."""

    def reset(self, loop: "ClosedLoop") -> None: ...

    def observe(self, loop: "ClosedLoop", obs: Observation) -> Observation: ...

    def command(self, loop: "ClosedLoop", u: np.ndarray) -> np.ndarray: ...

    def after_advance(self, loop: "ClosedLoop", log: StepLog) -> None: ...


@dataclass(frozen=True)
class StepResult:
    """One :meth:`ClosedLoop.step` of an environment."""

    obs: Observation          # after the step (``prev`` again when ``failed``)
    prev: Observation         # before the step
    applied: np.ndarray       # (n, 2) command the world applied (m/s)
    failed: str | None        # why the coverage could not be computed (episode over), or None


_NOT_REAL = {"b": "booleans", "c": "complex numbers", "U": "strings", "S": "bytes", "O": "Python objects",
             "M": "dates", "m": "time differences", "V": "records"}


def check_command(u: Any, n: int, name: str, t: float) -> np.ndarray:
    """A controller's output as an (n, 2) float array, or :class:`ControllerError` naming
    the controller, the time and (for NaN/inf) the agent. Only real numbers are commands:
    integer or floating arrays (any precision); booleans, complex numbers, strings and
    objects are refused, not converted."""
    try:
        raw = np.asarray(u)
    except Exception as exc:
        raise ControllerError(name, t, f"returned {type(u).__name__}, not an array of numbers: {exc}") from None
    if raw.dtype.kind not in "fiu":
        what = _NOT_REAL.get(raw.dtype.kind, f"dtype {raw.dtype}")
        raise ControllerError(name, t, f"returned {what} (dtype {raw.dtype}), not real numbers: commands are "
                              f"velocities in m/s")
    arr = np.asarray(raw, dtype=float)
    if arr.shape != (n, 2):
        raise ControllerError(name, t, f"returned shape {arr.shape}, expected ({n}, 2) velocities in m/s")
    bad = ~np.isfinite(arr).all(axis=1)
    if bad.any():
        i = int(np.argmax(bad))
        raise ControllerError(name, t, f"returned a non-finite command {arr[i].tolist()}", agent=i)
    return arr


def _frozen(a: Any) -> Any:
    """``a`` if it is not a writable array, else a read-only view of it (no copy)."""
    if isinstance(a, np.ndarray) and a.flags.writeable:
        a = a.view()
        a.flags.writeable = False
    return a


def readonly_observation(obs: Observation) -> Observation:
    """``obs`` with every array read-only and the coverage's lists (cells, neighbours) as
    tuples, so a controller cannot change what the loop records (views: nothing is copied)."""
    cov = obs.coverage
    if dataclasses.is_dataclass(cov) and not isinstance(cov, type):
        changes: dict[str, Any] = {}
        for f in dataclasses.fields(cov):
            v = getattr(cov, f.name)
            if isinstance(v, np.ndarray) and v.flags.writeable:
                changes[f.name] = _frozen(v)
            elif isinstance(v, list):
                changes[f.name] = tuple(_frozen(x) for x in v)
        if changes:
            cov = dataclasses.replace(cov, **changes)
    arrays = ("positions", "velocities", "target_positions", "target_velocities", "headings", "yaw_rates")
    if cov is obs.coverage and not any(_frozen(getattr(obs, k)) is not getattr(obs, k) for k in arrays):
        return obs
    return dataclasses.replace(obs, coverage=cov, **{k: _frozen(getattr(obs, k)) for k in arrays})


class ClosedLoop:
    """One episode of a scenario, stepped one control period at a time.

    ``k`` counts control periods (t = kΔ); :attr:`truncated` is True once k reaches
    ``sim.n_control_steps``. :attr:`obs` is the observation at the current k.
    """

    def __init__(self, scenario: Scenario, *, hooks: Sequence[Any] = (), world: World | None = None,
                 seed: int | None = None):
        from .effects import effect_hooks
        from .safety import safety_hooks

        self.scenario = scenario
        self.seed = scenario.sim.seed if seed is None else int(seed)
        self.world = World(scenario) if world is None else world
        self.n = scenario.agents.n
        self.n_targets = len(scenario.targets)
        self.dt = scenario.sim.control_period
        self.n_steps = scenario.sim.n_control_steps
        self.sensing = Sensing(scenario.sensing.mu, scenario.sensing.lam)
        # the safety layer last: below every controller and every other command hook
        self.hooks = (*effect_hooks(scenario), *hooks, *safety_hooks(scenario))
        self._observe_hooks = [h for h in self.hooks if callable(getattr(h, "observe", None))]
        self._command_hooks = [h for h in self.hooks if callable(getattr(h, "command", None))]
        self._advance_hooks = [h for h in self.hooks if callable(getattr(h, "after_advance", None))]
        self.k = 0
        self.obs: Observation | None = None
        #: commands faster than this (m/s) are clamped to it: the walls hold them (guards.py)
        self.speed_bound = float(self.world.vehicle.containment_speed(scenario.sim.physics_step))
        #: who commands (the controller's name, for errors); set by :meth:`apply`
        self.commander = "command"
        self._speed_warned = False
        #: how many (period, agent) commands this episode clamped to :attr:`speed_bound`, and
        #: the time of the first (None: none was): ``summary.json``'s ``clamped``
        self.clamped_commands = 0
        self.first_clamp_t: float | None = None

    # ------------------------------------------------------------------ clock
    @property
    def t(self) -> float:
        return self.k * self.dt

    @property
    def truncated(self) -> bool:
        return self.k >= self.n_steps

    # ------------------------------------------------------------------ the partition
    def density(self, target_positions: np.ndarray, target_velocities: np.ndarray) -> RiskDensity:
        """φ(·, t) for the targets' states of an instant (SPEC §2)."""
        sc = self.scenario.density
        return RiskDensity(sc.phi0, sc.beta, target_positions, target_velocities)

    def partition(self, positions: np.ndarray, density: RiskDensity, t: float) -> Any:
        """The coverage quantities of SPEC §2–3 for ``positions`` and ``density`` at ``t`` in
        this run's workspace, sensing and accuracy (``[sim] partition_rtol``): every partition
        of a run goes through here: a ``CoverageState`` on convex water, a geodesic one
        (:class:`maacc_mj.geodesic.GeodesicCoverageState`, the same names) on non-convex water.
        Coincident or near-coincident generators go through the tie rule first
        (:func:`maacc_mj.ties.separate_generators`; positions are untouched otherwise)."""
        ws = self.scenario.workspace
        p = separate_generators(positions, ws)
        if is_harbour(ws):  # non-convex water: geodesic cells (maacc_mj.geodesic); convex: untouched
            from .geodesic import compute_geodesic_coverage

            return compute_geodesic_coverage(p, ws.water, density, self.sensing, t,
                                             rtol=self.scenario.sim.partition_rtol)
        return compute_coverage(p, ws, density, sensing=self.sensing, t=t,
                                rtol=self.scenario.sim.partition_rtol)

    def coverage(self, positions: np.ndarray, t: float) -> CoverageState:
        """The coverage quantities of SPEC §2–3 for ``positions`` and the true density at ``t``."""
        return self.partition(positions, self.density(*self.world.targets(t)), t)

    # ------------------------------------------------------------------ verbs
    def reset(self, positions: np.ndarray | None = None) -> Observation:
        """Back to t = 0 (the scenario's start, or ``positions`` at rest); the observation."""
        self.world.reset()
        if positions is not None:
            self.world.set_positions(np.asarray(positions, float).reshape(self.n, 2))
        self.k = 0
        self._speed_warned = False
        self.clamped_commands = 0
        self.first_clamp_t = None
        for h in self.hooks:
            if callable(getattr(h, "reset", None)):
                h.reset(self)
        self.obs = self.observe()
        return self.obs

    def observe(self, coverage: Any = None) -> Observation:
        """What the agents observe at t = kΔ: the measured state, the targets, and the
        coverage quantities of that instant, through the observe hooks. ``coverage``: that
        instant's partition computed elsewhere (a batched partition of several loops, which
        must equal ``self.coverage(self.world.positions(), self.t)``); None computes it here."""
        t = self.t
        p, v = self.world.positions(), self.world.velocities()
        tp, tv = self.world.targets(t)
        for a in (p, v, tp, tv):  # fresh arrays the loop owns: read-only at no cost
            a.flags.writeable = False
        cov = self.partition(p, self.density(tp, tv), t) if coverage is None else coverage
        w = self.world
        obs = Observation(t=t, positions=p, velocities=v, target_positions=tp,
                          target_velocities=tv, coverage=cov, control_period=self.dt,
                          headings=w.headings(), yaw_rates=w.data.qvel[w.index.dof_yaw])
        for h in self._observe_hooks:
            obs = h.observe(self, obs)
        return readonly_observation(obs)

    def actuate(self, u: np.ndarray) -> np.ndarray:
        """Send velocities (n, 2) through the command hooks and the vehicle model; the
        command as applied (no checks: see :meth:`apply`)."""
        for h in self._command_hooks:
            u = h.command(self, u)
        return self.world.command(self._bounded(u, count=True))

    @property
    def speed_clamped(self) -> bool:
        """Whether an applied command of this episode was clamped to :attr:`speed_bound`."""
        return self.clamped_commands > 0

    def _bounded(self, u: np.ndarray, count: bool = False) -> np.ndarray:
        """``u`` with every agent's speed at most :attr:`speed_bound` (the first clamp of an
        episode is reported with a :class:`~maacc_mj.guards.SpeedLimitWarning`)."""
        u = np.asarray(u, dtype=float).reshape(self.n, 2)
        if not np.isfinite(u).all():
            i = int(np.argmax(~np.isfinite(u).all(axis=1)))
            raise ControllerError(self.commander, self.t, f"non-finite command {u[i].tolist()} after the "
                                  f"command hooks", agent=i)
        out, over = limit_speed(u, self.speed_bound)
        if count and over.any():  # applied, not previewed
            self.clamped_commands += int(over.sum())
            if self.first_clamp_t is None:
                self.first_clamp_t = self.t
        if over.any() and not self._speed_warned:
            self._speed_warned = True
            i = int(np.argmax(over))
            warn_speed_limited(self.commander, self.t, i, float(np.hypot(*u[i])), self.speed_bound)
        return out

    def preview(self, u: np.ndarray) -> np.ndarray:
        """The command the vehicle would apply for ``u`` (speed bound and vehicle limits),
        without applying it (the last row's "applied" command)."""
        ctrl = self.world.data.ctrl.copy()
        for h in self._command_hooks:   # faults too: the last row is what would have been applied
            u = h.command(self, u)
        try:
            return np.array(self.world.command(self._bounded(u)), dtype=float)
        finally:
            self.world.data.ctrl[:] = ctrl

    def apply(self, u: Any, name: str = "command") -> tuple[np.ndarray, np.ndarray]:
        """Check a controller's output (:func:`check_command`) and apply it for the coming
        period. Returns (the checked command, the command as applied); at the last row
        (k = N) the command is checked and recorded, with what would have been applied
        (:meth:`preview`), but not applied."""
        self.commander = name
        u = check_command(u, self.n, name, self.t)
        return u, (self.preview(u) if self.truncated else self.actuate(u))

    def simulate(self, duration: float) -> StepLog:
        """Physics only, for ``duration`` s with the current commands (the clock k is not
        moved; the plant probe's rollouts use this). A MuJoCo warning raises
        :class:`~maacc_mj.guards.PhysicsError`."""
        before, t0 = warning_counts(self.world.data), self.world.time
        with mujoco_warnings() as caught:
            log = self.world.advance(duration)
        raise_mujoco_warnings(self.world, before, caught, self.commander, t0, self.scenario.source)
        return log

    def advance(self, log: StepLog | None = None) -> StepLog:
        """One control period of physics; k += 1; the observation at the new instant is
        *not* computed (call :meth:`observe`). An agent outside Ω at any of its physics steps
        raises :class:`~maacc_mj.guards.ContainmentError`. ``log``: this period's physics
        already run on this loop's world by an equivalent of :meth:`simulate` (a batched
        stepper of several worlds, :mod:`maacc_mj.envs.batch`); None runs it here."""
        if self.truncated:
            raise RuntimeError(f"episode is over (t = {self.t:.3f} s = sim.duration); call reset()")
        if log is None:
            log = self.simulate(self.dt)
        check_containment(self.scenario.workspace, self.world.index.positions_of_steps(log.qpos), log.t,
                          self.commander, self.speed_bound, self.scenario.source)
        self.k += 1
        for h in self._advance_hooks:
            h.after_advance(self, log)
        return log

    def step(self, u: Any, name: str = "env action") -> StepResult:
        """apply → advance → observe, for environments: a partition that cannot be computed
        (coincident agents) ends the episode with ``failed`` instead of raising."""
        prev, applied = self.start_step(u, name)
        self.advance()
        return self.finish_step(prev, applied)

    def start_step(self, u: Any, name: str = "env action") -> tuple[Observation, np.ndarray]:
        """The first part of :meth:`step`: check and apply ``u``; (the observation before the
        step, the command as applied). Then :meth:`advance` and :meth:`finish_step`."""
        if self.obs is None:
            raise RuntimeError("call reset() before step()")
        if self.truncated:
            raise RuntimeError(f"episode is over (t = {self.t:.3f} s = sim.duration); call reset()")
        _, applied = self.apply(u, name)
        return self.obs, applied

    def finish_step(self, prev: Observation, applied: np.ndarray, coverage: Any = None) -> StepResult:
        """The last part of :meth:`step`, after :meth:`advance`: observe (``coverage`` as in
        :meth:`observe`); a partition that cannot be computed ends the episode with ``failed``."""
        obs = prev
        try:
            obs = self.obs = self.observe(coverage)
            failed = None
        except ValueError as exc:  # e.g. coincident agents: no Voronoi partition
            failed = f"coverage failed at t = {self.t:.3f} s: {exc}"
        return StepResult(obs, prev, applied, failed)

    # ------------------------------------------------------------------ snapshots
    def snapshot(self) -> tuple[np.ndarray, tuple[np.ndarray, np.ndarray], int]:
        """The complete integration state (``mjSTATE_INTEGRATION``), energy counters and k."""
        w = self.world
        spec = mujoco.mjtState.mjSTATE_INTEGRATION
        snap = np.empty(mujoco.mj_stateSize(w.model, spec))
        mujoco.mj_getState(w.model, w.data, snap, spec)
        return snap, (w.energy.work.copy(), w.energy.force_sq.copy()), self.k

    def restore(self, snap: tuple[np.ndarray, tuple[np.ndarray, np.ndarray], int]) -> None:
        """Put a :meth:`snapshot` back exactly."""
        w = self.world
        state, (work, fsq), k = snap
        mujoco.mj_setState(w.model, w.data, state, mujoco.mjtState.mjSTATE_INTEGRATION)
        mujoco.mj_forward(w.model, w.data)
        w.energy.work[:], w.energy.force_sq[:] = work, fsq
        self.k = k

    def random_start(self, rng: np.random.Generator, noise: float) -> np.ndarray:
        """The scenario's start positions plus N(0, noise²) per coordinate, projected at least
        one agent radius inside Ω."""
        p0 = np.asarray(self.scenario.agents.positions, float)
        if noise <= 0:
            return p0.copy()
        p = p0 + rng.normal(0.0, noise, size=p0.shape)
        return self.scenario.workspace.project_inside(p, margin=self.scenario.agents.radius)
