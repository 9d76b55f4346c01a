"""The native vector env: N coverage episodes stepped together (docs/envs.md, "Native vector env").

    import gymnasium as gym
    import maacc_mj.envs  # registers the ids

    vec = gym.make_vec("maacc_mj/Coverage-v0", num_envs=16, vectorization_mode="vector_entry_point",
                       scenario="static_density", init_noise=0.05)
    obs, infos = vec.reset(seed=0)          # sub-env i seeded 0 + i
    obs, rewards, terminations, truncations, infos = vec.step(vec.action_space.sample())

:class:`CoverageVectorEnv` is a ``gymnasium.vector.VectorEnv`` over N
:class:`~maacc_mj.envs.gym_env.CoverageEnv` s whose results are those of N sequential
``CoverageEnv`` s — of ``gymnasium.vector.SyncVectorEnv`` over them — bit for bit; what it
changes is how a step runs: the N control periods of physics at once
(:class:`maacc_mj.envs.batch.BatchPhysics`: one ``mujoco.rollout`` per world, the GIL
released, on a thread pool) and the N partitions in one call
(:func:`maacc_mj.envs.batch.coverages`), each world's partition computed as soon as its
physics is done, while the other worlds still step.
"""
from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space, concatenate, create_empty_array

from ..scenario import as_scenario
from . import checks
from .batch import BatchPhysics, coverages
from .gym_env import ACTION_NAME, CoverageEnv

__all__ = ["CoverageVectorEnv", "VECTOR_ENTRY_POINT"]

#: the Gymnasium ``vector_entry_point`` of ``maacc_mj/Coverage-v0``
VECTOR_ENTRY_POINT = "maacc_mj.envs.vector_env:CoverageVectorEnv"


class CoverageVectorEnv(VectorEnv):
    """N centralized coverage episodes (:class:`~maacc_mj.envs.gym_env.CoverageEnv`) as one
    Gymnasium vector env.

    ## Results

    Observations, rewards, terminations, truncations and infos equal those of N sequential
    ``CoverageEnv(scenario, **kwargs)`` stepped with the same actions, sub-env i reset with
    seed ``seed + i`` (or ``seed[i]``), exactly as ``gymnasium.vector.SyncVectorEnv`` over
    them returns them (``tests/envs/test_vector_env.py``): the same arrays bit for bit, the
    same info keys with their ``_key`` masks. Observations are the single env's ``Dict``
    with a leading axis N (float32), rewards float64 (N,), terminations and truncations
    bool (N,).

    ## Autoreset

    ``autoreset_mode`` (``metadata["autoreset_mode"]``) is Gymnasium's: ``NEXT_STEP`` (the
    default, as SyncVectorEnv): a sub-env that ended is reset by the *next* ``step``, whose
    action for it is ignored and which returns its first observation with reward 0,
    ``terminated = truncated = False`` and the reset's info; ``SAME_STEP``: reset in the step
    that ended it, its last observation and info in ``infos["final_obs"]`` /
    ``infos["final_info"]``; ``DISABLED``: the caller resets with
    ``reset(options={"reset_mask": mask})``. Resets after an autoreset draw from each
    sub-env's own generator (seeded once by ``reset(seed=...)``), as SyncVectorEnv's do.

    ## Arguments

    ``num_envs``; ``scenario`` and every other keyword of
    :class:`~maacc_mj.envs.gym_env.CoverageEnv` (``overrides``, ``reward``, ``max_speed``,
    ``init_noise``, ``centroid``, ``render_mode``, ``render_backend``, ``render_size``), the
    same for every sub-env; ``max_episode_steps`` truncates as ``gymnasium.make(...,
    max_episode_steps=K)`` does (its ``TimeLimit``); ``autoreset_mode``; ``physics``
    (``"auto"`` = ``"rollout"``, ``"threads"``, ``"loop"``: how the worlds step,
    :mod:`maacc_mj.envs.batch`; every mode gives the same numbers) and ``threads`` (physics
    worker threads, default one per CPU but one — the calling thread partitions meanwhile —
    at most one per world; 0: every world in the calling thread).

    ## Rendering

    ``render_mode="rgb_array"``: ``render()`` returns a tuple of the N sub-envs' frames
    ((H, W, 3) uint8 each), as SyncVectorEnv does.
    """

    metadata: dict[str, Any] = {**CoverageEnv.metadata, "autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(self, num_envs: int = 1, scenario: str | Path | Any = "static_density", *,
                 overrides: Any = None, max_episode_steps: int | None = None,
                 autoreset_mode: str | AutoresetMode = AutoresetMode.NEXT_STEP, physics: str = "auto",
                 threads: int | None = None, **env_kwargs: Any):
        checks.optional_int("num_envs", num_envs, 1)
        num_envs = int(num_envs)
        self.max_episode_steps = checks.optional_int("max_episode_steps", max_episode_steps, 1)
        self.autoreset_mode = (autoreset_mode if isinstance(autoreset_mode, AutoresetMode)
                               else AutoresetMode(autoreset_mode))
        sc = as_scenario(scenario, overrides)  # parsed once, shared (a Scenario is immutable)
        self.envs = [CoverageEnv(sc, **env_kwargs) for _ in range(num_envs)]
        self.num_envs = num_envs
        first = self.envs[0]
        self.metadata = {**first.metadata, "autoreset_mode": self.autoreset_mode}
        self.render_mode = first.render_mode
        self.single_action_space = first.action_space
        self.action_space = batch_space(self.single_action_space, num_envs)
        self.single_observation_space = first.observation_space
        self.observation_space = batch_space(self.single_observation_space, num_envs)
        self._physics = BatchPhysics([e.loop for e in self.envs], physics, threads)
        self._elapsed = np.zeros(num_envs, dtype=np.int64)
        self._autoreset = np.zeros(num_envs, dtype=np.bool_)
        self._obs: list[dict[str, np.ndarray] | None] = [None] * num_envs
        self._failed_step = False  # a step() raised: every sub-env must be reset

    # ------------------------------------------------------------------ properties
    @property
    def physics(self) -> str:
        """How the worlds are stepped (:data:`maacc_mj.envs.batch.PHYSICS_MODES`)."""
        return self._physics.physics

    @property
    def threads(self) -> int:
        return self._physics.threads

    @property
    def np_random_seed(self) -> tuple[int | None, ...]:  # type: ignore[override]
        """The sub-envs' seeds (as SyncVectorEnv)."""
        return tuple(e.np_random_seed for e in self.envs)

    @property  # type: ignore[misc]
    def np_random(self) -> tuple[np.random.Generator, ...]:  # type: ignore[override]
        """The sub-envs' generators (as SyncVectorEnv)."""
        return tuple(e.np_random for e in self.envs)

    # ------------------------------------------------------------------ helpers
    def _batch(self, obs: Sequence[dict[str, np.ndarray]]) -> dict[str, np.ndarray]:
        out = create_empty_array(self.single_observation_space, n=self.num_envs, fn=np.empty)
        return concatenate(self.single_observation_space, obs, out)  # type: ignore[return-value,arg-type]

    def _seeds(self, seed: int | Sequence[int | None] | None) -> list[int | None]:
        if seed is None:
            return [None] * self.num_envs
        if isinstance(seed, (int, np.integer)) and not isinstance(seed, (bool, np.bool_)):
            return [int(seed) + i for i in range(self.num_envs)]
        seeds = list(seed)  # type: ignore[arg-type]
        if len(seeds) != self.num_envs:
            raise ValueError(f"If seeds are passed as a list the length must match num_envs={self.num_envs} "
                             f"but got length={len(seeds)}.")
        return seeds

    def _reset_one(self, i: int, seed: int | None = None, options: dict[str, Any] | None = None):
        self._elapsed[i] = 0
        return self.envs[i].reset(seed=seed, options=options)

    # ------------------------------------------------------------------ the VectorEnv API
    def reset(self, *, seed: int | Sequence[int | None] | None = None,
              options: dict[str, Any] | None = None) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        """Reset every sub-env (or those of ``options["reset_mask"]``), sub-env i with seed
        ``seed + i`` / ``seed[i]``; ``options`` go to every sub-env's reset (SyncVectorEnv's rules)."""
        seeds = self._seeds(seed)
        options = dict(options) if options is not None else None
        mask = np.ones(self.num_envs, dtype=np.bool_)
        if options is not None and "reset_mask" in options:
            mask = options.pop("reset_mask")
            if not isinstance(mask, np.ndarray):
                raise TypeError(f"`options['reset_mask']` must be a numpy array, got {type(mask)}")
            if mask.shape != (self.num_envs,):
                raise ValueError(f"`options['reset_mask']` must have shape `({self.num_envs},)`, got {mask.shape}")
            if mask.dtype != np.bool_:
                raise TypeError(f"`options['reset_mask']` must have `dtype=np.bool_`, got {mask.dtype}")
            if not np.any(mask):
                raise ValueError(f"`options['reset_mask']` must contain a boolean array with at least one True "
                                 f"value, got reset_mask={mask}")
        infos: dict[str, Any] = {}
        for i in np.flatnonzero(mask):
            self._obs[i], info = self._reset_one(int(i), seeds[i], options)
            self._autoreset[i] = False
            infos = self._add_info(infos, info, int(i))
        if any(o is None for o in self._obs):
            raise RuntimeError(self._needs_reset("reset(options={'reset_mask': ...})"))
        self._failed_step = False
        return self._batch(self._obs), infos  # type: ignore[arg-type]

    def _needs_reset(self, what: str) -> str:
        if self._failed_step:
            return (f"{what} after a step() that raised: the sub-envs were left at different instants; "
                    f"reset() every sub-env first")
        return f"{what} before every sub-env was reset once: call reset() first"

    def step(self, actions: Any) -> tuple[dict[str, np.ndarray], np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        """One control period of every sub-env (autoreset per :attr:`autoreset_mode`)."""
        if any(o is None for o in self._obs):
            raise RuntimeError(self._needs_reset("step()"))
        actions = np.asarray(actions)
        shape = (self.num_envs, *self.single_action_space.shape)  # type: ignore[misc]
        if actions.shape != shape:
            raise ValueError(f"actions must have shape {shape} (num_envs, n, 2), got {actions.shape}")
        N = self.num_envs
        rewards = np.zeros(N, dtype=np.float64)
        terms = np.zeros(N, dtype=np.bool_)
        truncs = np.zeros(N, dtype=np.bool_)
        env_infos: list[dict[str, Any]] = [{}] * N
        final: dict[int, tuple[Any, dict[str, Any]]] = {}
        stepping: list[int] = []
        pending: dict[int, tuple[Any, np.ndarray]] = {}
        if self.autoreset_mode == AutoresetMode.DISABLED and self._autoreset.any():  # before any world moves
            i = int(np.flatnonzero(self._autoreset)[0])
            raise RuntimeError(f"sub-env {i} ended and autoreset_mode is DISABLED: reset it with "
                               f"reset(options={{'reset_mask': mask}})")
        try:
            for i, env in enumerate(self.envs):
                if self.autoreset_mode == AutoresetMode.NEXT_STEP and self._autoreset[i]:
                    self._obs[i], env_infos[i] = self._reset_one(i)
                    continue
                pending[i] = env.loop.start_step(env._command(actions[i]), ACTION_NAME)
                stepping.append(i)

            def advanced():  # each loop once its period of physics is done, in sub-env order
                for i, log in self._physics.run(stepping):
                    self.envs[i].loop.advance(log)
                    yield self.envs[i].loop

            covs = coverages(advanced())
            for i, cov in zip(stepping, covs):
                env = self.envs[i]
                prev, applied = pending[i]
                res = env.loop.finish_step(prev, applied, None if isinstance(cov, BaseException) else cov)
                self._obs[i], rewards[i], terms[i], truncs[i], env_infos[i] = env._conclude(res)
                self._elapsed[i] += 1
                if self.max_episode_steps is not None and self._elapsed[i] >= self.max_episode_steps:
                    truncs[i] = True  # gymnasium.wrappers.TimeLimit's rule
                if self.autoreset_mode == AutoresetMode.SAME_STEP and (terms[i] or truncs[i]):
                    final[i] = (self._obs[i], env_infos[i])
                    self._obs[i], env_infos[i] = self._reset_one(i)
        except BaseException:
            # the worlds stepped in parallel: those after the failing one have run their period
            # but not its bookkeeping, so no sub-env is where its loop says; only a reset of
            # every sub-env is consistent again
            self._obs = [None] * N
            self._failed_step = True
            raise
        infos: dict[str, Any] = {}
        for i in range(N):
            if i in final:
                infos = self._add_info(infos, {"final_obs": final[i][0], "final_info": final[i][1]}, i)
            infos = self._add_info(infos, env_infos[i], i)
        self._autoreset = np.logical_or(terms, truncs)
        return self._batch(self._obs), rewards, terms, truncs, infos  # type: ignore[arg-type]

    def render(self) -> tuple[Any, ...]:  # type: ignore[override]
        """The sub-envs' frames, a tuple of N (H, W, 3) uint8 arrays (``render_mode="rgb_array"``)."""
        return tuple(e.render() for e in self.envs)

    def call(self, name: str, *args: Any, **kwargs: Any) -> tuple[Any, ...]:
        """Call a method (or read an attribute) of every sub-env (as SyncVectorEnv.call)."""
        out = []
        for e in self.envs:
            f = getattr(e, name)
            out.append(f(*args, **kwargs) if callable(f) else f)
        return tuple(out)

    def get_attr(self, name: str) -> tuple[Any, ...]:
        return tuple(getattr(e, name) for e in self.envs)

    def close_extras(self, **kwargs: Any) -> None:
        self._physics.close()
        for e in self.envs:
            e.close()
