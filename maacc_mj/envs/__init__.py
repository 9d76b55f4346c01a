"""Reinforcement-learning adapters (optional extra ``maacc-mj[rl]``; docs/envs.md).

* :class:`maacc_mj.envs.gym_env.CoverageEnv` — a centralized Gymnasium ``Env`` (one action
  for the whole team), registered as ``"maacc_mj/Coverage-v0"`` when this package is imported
  (``gymnasium.make("maacc_mj/Coverage-v0", scenario=..., reward=..., render_mode=...)``, or
  ``gymnasium.make("maacc_mj.envs:maacc_mj/Coverage-v0", ...)`` without importing it first);
* :class:`maacc_mj.envs.vector_env.CoverageVectorEnv` — the id's native vector env
  (``gymnasium.make_vec("maacc_mj/Coverage-v0", num_envs=N)``): N episodes stepped together,
  one ``mujoco.rollout`` per world on a thread pool (:mod:`maacc_mj.envs.batch`), with the
  results of N sequential ``CoverageEnv`` s bit for bit;
* :class:`maacc_mj.envs.pettingzoo_env.CoverageParallelEnv` — a PettingZoo ``ParallelEnv``,
  one agent per vehicle, each observing its own local (Voronoi-neighbour) view. PettingZoo
  has no registry: its id is the versioned module :mod:`maacc_mj.envs.coverage_v0`
  (``coverage_v0.parallel_env(...)``, ``coverage_v0.env(...)`` for the AEC API).

Both are thin layers over :class:`maacc_mj.loop.ClosedLoop` (``env.loop``), the same loop the
runner steps: one env step = one control period (the command is held for
``sim.control_period`` s of physics), the same :class:`~maacc_mj.controllers.base.Observation`
a controller sees, and the same command check. Episodes are truncated at ``sim.duration``.

``make_gym_env`` / ``make_parallel_env`` import lazily so ``import maacc_mj.envs`` does not need
gymnasium or pettingzoo (without gymnasium nothing is registered). Ids and their versioning:
docs/envs.md.
"""
from __future__ import annotations

from pathlib import Path

from ..loop import ClosedLoop, StepResult
from ..scenario import Scenario
from ..scenario import as_scenario as resolve_scenario
from .rendering import Renderer, RenderingMixin, raster_frame
from .rewards import RewardConfig, RewardTerms, as_reward_fn, step_reward

__all__ = ["ClosedLoop", "StepResult", "RewardConfig", "RewardTerms", "step_reward", "as_reward_fn",
           "make_gym_env", "make_parallel_env", "Renderer", "RenderingMixin", "raster_frame",
           "resolve_scenario", "GYM_ENV_IDS", "GYM_VECTOR_ENTRY_POINTS", "register_envs"]

#: Every Gymnasium id this package registers → its entry point (docs/envs.md, "Versioning").
GYM_ENV_IDS: dict[str, str] = {
    "maacc_mj/Coverage-v0": "maacc_mj.envs.gym_env:CoverageEnv",
}
#: the ids with a native vector env → its ``vector_entry_point`` (docs/envs.md, "Native vector env")
GYM_VECTOR_ENTRY_POINTS: dict[str, str] = {
    "maacc_mj/Coverage-v0": "maacc_mj.envs.vector_env:CoverageVectorEnv",
}


def register_envs() -> list[str]:
    """Register :data:`GYM_ENV_IDS` with Gymnasium (idempotent; called on import). Returns
    the ids registered, [] if gymnasium is not installed.

    Gymnasium ≥ 1.0 has no plug-in discovery (its ``gymnasium.envs`` entry-point group was
    removed in 1.0), so registration happens when this package is imported — explicitly, or
    through the ``"maacc_mj.envs:maacc_mj/Coverage-v0"`` form of ``gymnasium.make``, which
    imports the module before looking the id up. The entry points are strings, so
    registering imports neither the env module nor MuJoCo. Ids of
    :data:`GYM_VECTOR_ENTRY_POINTS` also get a ``vector_entry_point``: ``gymnasium.make_vec``
    then returns the native :class:`~maacc_mj.envs.vector_env.CoverageVectorEnv` for
    ``vectorization_mode="vector_entry_point"`` and when no mode is given.
    """
    try:
        import gymnasium
    except ImportError:
        return []
    for env_id, entry_point in GYM_ENV_IDS.items():
        if env_id not in gymnasium.registry:
            gymnasium.register(env_id, entry_point=entry_point,
                               vector_entry_point=GYM_VECTOR_ENTRY_POINTS.get(env_id))
    return list(GYM_ENV_IDS)


# --------------------------------------------------------------------------- lazy factories

def make_gym_env(scenario: str | Path | Scenario = "static_density", **kwargs):
    """``CoverageEnv(scenario, **kwargs)`` (needs gymnasium)."""
    from .gym_env import CoverageEnv

    return CoverageEnv(scenario, **kwargs)


def make_parallel_env(scenario: str | Path | Scenario = "static_density", **kwargs):
    """``CoverageParallelEnv(scenario, **kwargs)`` (needs pettingzoo)."""
    from .pettingzoo_env import CoverageParallelEnv

    return CoverageParallelEnv(scenario, **kwargs)


register_envs()


def __getattr__(name: str):
    if name == "CoverageEnv":
        from .gym_env import CoverageEnv

        return CoverageEnv
    if name == "CoverageParallelEnv":
        from .pettingzoo_env import CoverageParallelEnv

        return CoverageParallelEnv
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
