"""Several closed loops stepped at once: their physics and their partitions (docs/envs.md, "Native vector env").

The native vector env (:class:`maacc_mj.envs.vector_env.CoverageVectorEnv`) steps N
:class:`~maacc_mj.loop.ClosedLoop` s — N MuJoCo worlds and N partitions — per env step. One
control period of one world is :meth:`ClosedLoop.simulate <maacc_mj.loop.ClosedLoop.simulate>`
(``World.advance`` under the MuJoCo-warning guard); here it can run three ways
(:data:`PHYSICS_MODES`), all bit-identical to it (``tests/envs/test_vector_env.py``):

* ``"rollout"`` — :class:`RolloutAdvance`: the period's ``mj_step`` s in one
  ``mujoco.rollout`` call on the world's own ``MjData`` (a C loop, the GIL released for the
  whole period), the per-step inputs World.advance sets (the targets' mocap positions) given
  as rollout controls. The worlds run on a thread pool. Worlds whose advance needs Python at
  every physics step (a vehicle model with a ``substep`` hook, e.g. the Otter; hull–hull
  contact counting with ``agents.collide``) fall back to ``World.advance`` on the same pool.
* ``"threads"`` — ``World.advance`` itself on a thread pool (MuJoCo releases the GIL in each
  ``mj_step``, but the Python between two steps holds it).
* ``"loop"`` — ``World.advance`` one world after the other in the calling thread.

:func:`coverages` is the partitions' batched call: the coverage of each loop's current
instant, for loops handed to it as soon as their physics is done (a generator), so that the
partitions of the first worlds overlap the physics of the others.
"""
from __future__ import annotations

import os
import threading
from collections.abc import Iterable, Iterator, Sequence
from concurrent.futures import Executor, Future, ThreadPoolExecutor
from typing import Any

import mujoco
import numpy as np
from mujoco import rollout as mj_rollout

from ..guards import mujoco_warnings, raise_mujoco_warnings
from ..loop import ClosedLoop
from ..targets import targets_positions
from ..world import StepArrays, StepLog, World

__all__ = ["PHYSICS_MODES", "RolloutAdvance", "BatchPhysics", "coverages", "default_threads"]

#: how :class:`BatchPhysics` steps the worlds (module docstring)
PHYSICS_MODES = ("rollout", "threads", "loop")

_USER = int(mujoco.mjtState.mjSTATE_USER)
_FULL = int(mujoco.mjtState.mjSTATE_FULLPHYSICS)
_LOCAL = threading.local()


def _rollout_runner() -> mj_rollout.Rollout:
    """This thread's ``mujoco.rollout.Rollout`` without a pool of its own (it runs in the
    calling thread, with the GIL released)."""
    r = getattr(_LOCAL, "rollout", None)
    if r is None:
        r = _LOCAL.rollout = mj_rollout.Rollout(nthread=0)
    return r


def default_threads(num_envs: int) -> int:
    """Physics worker threads for ``num_envs`` worlds: one per CPU this process may use but
    one (the calling thread partitions the worlds meanwhile), at most one per world; 0 (the
    physics in the calling thread) for a single world or a single CPU."""
    try:
        cpus = len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        cpus = os.cpu_count() or 1
    return 0 if num_envs < 2 else max(0, min(cpus - 1, num_envs))


class RolloutAdvance:
    """``World.advance(duration)`` of one world through ``mujoco.rollout`` (bit-identical).

    What World.advance does around the physics (the wall-contact filter's update, the
    targets' mocap positions at every step, the vehicle's energy account, the per-step log)
    is done the same way; the physics steps are one rollout on the world's own ``MjData``,
    whose user inputs (``mjSTATE_USER``: ctrl, applied forces, mocap, equality flags, user
    data) are given for every step as they are at the start, with the targets' mocap xy
    replaced per step as World.advance sets them. The rollout starts from the data's full
    physics state and its ``qacc_warmstart``, and leaves the data in the state after the
    last step, as ``mj_step`` would. MuJoCo's rollout clears the data's warning counters;
    they are put back (plus the period's) so the loop's warning guard sees what it would.
    After a MuJoCo warning the rollout stops stepping (World.advance steps on to the period's
    end): the world's state then differs, but the same :class:`~maacc_mj.guards.PhysicsError`
    ends the step either way (tested).

    Only for worlds whose advance is plain ``mj_step`` s (:meth:`supports`).
    """

    def __init__(self, world: World):
        m = world.model
        self.nuser = mujoco.mj_stateSize(m, _USER)
        self.nfull = mujoco.mj_stateSize(m, _FULL)
        # mjSTATE_USER is ctrl (nu), qfrc_applied (nv), xfrc_applied (6 nbody), eq_active (neq),
        # mocap_pos (3 nmocap), mocap_quat, userdata; FULLPHYSICS starts with time, qpos, qvel
        self._mocap0 = m.nu + m.nv + 6 * m.nbody + m.neq
        self._qpos = slice(1, 1 + m.nq)
        self._qvel = slice(1 + m.nq, 1 + m.nq + m.nv)
        self._user = np.empty(self.nuser)

    @staticmethod
    def supports(world: World) -> bool:
        """Whether the world's advance is plain ``mj_step`` s with nothing read per step."""
        return world.vehicle.substep is None and not world.scenario.agents.collide

    def advance(self, world: World, duration: float) -> StepLog:
        """``World.advance(duration)``: :meth:`prepare`, :meth:`roll`, :meth:`finish`."""
        period = self.prepare(world, duration)
        self.roll(world, period)
        return self.finish(world, period)

    def prepare(self, world: World, duration: float) -> "_Period":
        """Everything before the physics (in the thread that owns the loop)."""
        m, d = world.model, world.data
        dt = m.opt.timestep
        steps = int(round(duration / dt))
        ts = d.time + dt * np.arange(1, steps + 1)
        tpos = targets_positions(world.paths, ts)
        mocap = world.index.mocap
        v0 = d.qvel[world.index.dof_xy]
        world.contacts.update(world.positions(), world.vehicle.reach(world, steps * dt))
        mujoco.mj_getState(m, d, self._user, _USER)
        control = np.empty((1, steps, self.nuser))
        control[0] = self._user
        if len(mocap):
            pos = control[0, :, self._mocap0:self._mocap0 + 3 * m.nmocap].reshape(steps, m.nmocap, 3)
            pos[:, mocap, :2] = tpos
        state0 = np.empty((1, self.nfull))
        mujoco.mj_getState(m, d, state0[0], _FULL)
        return _Period(steps, ts, tpos, v0, state0, d.qacc_warmstart[None].copy(), control,
                       np.empty((1, steps, self.nfull)), d.warning.number.copy(), world.time)

    def roll(self, world: World, period: "_Period") -> None:
        """The physics: one rollout, the GIL released (any thread; MuJoCo's warning messages
        are collected into ``period.caught``)."""
        m, d = world.model, world.data
        with mujoco_warnings() as caught:
            _rollout_runner().rollout([m], [d], period.state0, period.control, control_spec=_USER,
                                      skip_checks=True, nstep=period.steps,
                                      initial_warmstart=period.warm, state=period.out)
        period.caught = caught
        d.warning.number[:] += period.counts

    def finish(self, world: World, period: "_Period") -> StepLog:
        """Everything after the physics: the energy account and the period's log."""
        out = period.out[0]
        qpos, qvel = out[:, self._qpos], out[:, self._qvel]
        f = world.vehicle.account(world, StepArrays(t=period.ts, qpos=qpos, qvel=qvel, v0=period.v0))
        return StepLog(t=period.ts, qpos=qpos, agent_forces=f, targets=period.tpos, qvel=qvel)


class _Period:
    """One world's control period in :class:`RolloutAdvance`: its inputs and outputs."""

    __slots__ = ("steps", "ts", "tpos", "v0", "state0", "warm", "control", "out", "counts", "t0", "caught")

    def __init__(self, steps: int, ts: np.ndarray, tpos: np.ndarray, v0: np.ndarray, state0: np.ndarray,
                 warm: np.ndarray, control: np.ndarray, out: np.ndarray, counts: np.ndarray, t0: float):
        self.steps, self.ts, self.tpos, self.v0 = steps, ts, tpos, v0
        self.state0, self.warm, self.control, self.out = state0, warm, control, out
        self.counts, self.t0 = counts, t0
        self.caught: list[str] = []


def check_warnings(loop: ClosedLoop, period: _Period) -> None:
    """The warning guard of :meth:`ClosedLoop.simulate <maacc_mj.loop.ClosedLoop.simulate>`
    for a rolled-out period: :class:`~maacc_mj.guards.PhysicsError` if MuJoCo warned."""
    w = loop.world
    if period.caught or (w.data.warning.number > period.counts).any():  # the guard's own test, cheaper
        raise_mujoco_warnings(w, period.counts, period.caught, loop.commander, period.t0, loop.scenario.source)


def simulate_rollout(loop: ClosedLoop, stepper: RolloutAdvance) -> StepLog:
    """:meth:`ClosedLoop.simulate(loop.dt) <maacc_mj.loop.ClosedLoop.simulate>` with the
    world's physics through ``stepper`` (the same warning guard)."""
    period = stepper.prepare(loop.world, loop.dt)
    stepper.roll(loop.world, period)
    check_warnings(loop, period)
    return stepper.finish(loop.world, period)


class BatchPhysics:
    """One control period of physics for several of a fixed list of loops (module docstring).

    ``physics``: one of :data:`PHYSICS_MODES` or ``"auto"`` (``"rollout"``); ``threads``:
    physics worker threads (default :func:`default_threads`; 0 steps every world in the
    calling thread).
    """

    def __init__(self, loops: Sequence[ClosedLoop], physics: str = "auto", threads: int | None = None):
        if physics == "auto":
            physics = "rollout"
        if physics not in PHYSICS_MODES:
            raise ValueError(f"physics must be 'auto' or one of {', '.join(PHYSICS_MODES)}, got {physics!r}")
        threads = default_threads(len(loops)) if threads is None else int(threads)
        if threads < 0:
            raise ValueError(f"threads must be a number of worker threads ≥ 0, got {threads}")
        self.loops = list(loops)
        self.physics = physics
        self.threads = 0 if physics == "loop" else threads
        self._steppers: list[RolloutAdvance | None] = [
            RolloutAdvance(lp.world) if physics == "rollout" and RolloutAdvance.supports(lp.world) else None
            for lp in self.loops]
        self._pool: ThreadPoolExecutor | None = None
        if self.threads > 0:
            self._pool = ThreadPoolExecutor(max_workers=self.threads, thread_name_prefix="maacc-physics")

    def _simulate(self, i: int) -> StepLog:
        stepper = self._steppers[i]
        loop = self.loops[i]
        return loop.simulate(loop.dt) if stepper is None else simulate_rollout(loop, stepper)

    def run(self, which: Iterable[int]) -> Iterator[tuple[int, StepLog]]:
        """Simulate one period of the loops ``which`` (indices); yields (index, log) in the
        order given, each as soon as its world is done (the others may still be running).
        An exception of a world (:class:`~maacc_mj.guards.PhysicsError`) is raised when its
        turn comes, after every submitted world has finished.

        On the pool, a rollout world's job is the rollout alone: what comes before and after
        it (:meth:`RolloutAdvance.prepare` / :meth:`~RolloutAdvance.finish`, Python) runs in
        the calling thread, so a worker hardly needs the GIL the caller's partitions hold."""
        idx = list(which)
        if self._pool is None:
            for i in idx:
                yield i, self._simulate(i)
            return
        futures: list[Future] = []
        periods: dict[int, _Period] = {}
        for i in idx:
            stepper = self._steppers[i]
            if stepper is None:
                futures.append(self._pool.submit(self._simulate, i))
            else:
                periods[i] = p = stepper.prepare(self.loops[i].world, self.loops[i].dt)
                futures.append(self._pool.submit(stepper.roll, self.loops[i].world, p))
        try:
            for i, fut in zip(idx, futures):
                log = fut.result()
                stepper = self._steppers[i]
                if stepper is not None:
                    check_warnings(self.loops[i], periods[i])
                    log = stepper.finish(self.loops[i].world, periods[i])
                yield i, log
        finally:  # never leave a world stepping behind the caller's back
            for fut in futures:
                fut.cancel()
            for fut in futures:
                if not fut.cancelled():
                    fut.exception()

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True)
            self._pool = None


def coverages(loops: Iterable[ClosedLoop], executor: Executor | None = None) -> list[Any]:
    """The partitions of several loops in one call: for each loop, the coverage of its current
    instant — ``loop.coverage(loop.world.positions(), loop.t)``, what :meth:`ClosedLoop.observe
    <maacc_mj.loop.ClosedLoop.observe>` would compute — or the ``ValueError`` that partition
    raised (coincident agents). ``loops`` may be a generator: each loop is partitioned as soon
    as it is yielded. With an ``executor`` the partitions run on it (worth it for a partition
    that releases the GIL); without, in the calling thread."""
    def one(loop: ClosedLoop) -> Any:
        try:
            return loop.coverage(loop.world.positions(), loop.t)
        except ValueError as exc:
            return exc

    if executor is None:
        return [one(lp) for lp in loops]
    return [f.result() for f in [executor.submit(one, lp) for lp in loops]]
