"""A PettingZoo ``ParallelEnv``: one agent per vehicle, each seeing its local view (docs/envs.md).

    from maacc_mj.envs import coverage_v0   # the versioned id (PettingZoo has no registry)

    env = coverage_v0.parallel_env(scenario="thesis_one_target_linear", max_neighbors=4)
    obs, infos = env.reset(seed=0)
    while env.agents:
        actions = {a: env.action_space(a).sample() for a in env.agents}
        obs, rewards, terminations, truncations, infos = env.step(actions)

The sections of :class:`CoverageParallelEnv`'s docstring follow Gymnasium's environment pages.
"""
from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from ..loop import ClosedLoop
from ..scenario import as_scenario
from . import checks
from .gym_env import DEFAULT_U_MAX
from .rendering import Renderer, RenderingMixin
from .rewards import as_reward_fn
from .starts import random_start

__all__ = ["CoverageParallelEnv", "parallel_env"]


class CoverageParallelEnv(RenderingMixin, ParallelEnv):
    """Distributed coverage control: every vehicle is an agent that sees only its neighbours.

    ## Description

    The coverage task of :class:`maacc_mj.envs.gym_env.CoverageEnv` (SPEC §2–3, MuJoCo in the
    loop through :class:`maacc_mj.loop.ClosedLoop`, ``env.loop``) as a multi-agent problem:
    agents ``"agent_0" … "agent_{n-1}"`` (vehicle i = ``agent_i``) all act every step, each
    observing its own Voronoi cell and its Voronoi neighbours (``Observation.local_view``),
    as the distributed controllers of the thesis do. One step = one control period Δ.

    ## Action Space

    Per agent ``Box(-u_max, u_max, (2,), float32)``: its world-frame velocity command (m/s),
    held for Δ (u_max as in ``CoverageEnv``). Clipped to the box, then limited by the
    scenario's ``agents.max_speed``. An agent missing from the action dict commands zero.

    ## Observation Space

    Per agent a float32 vector, everything relative to p_i (no absolute position unless
    ``include_position=True``). With K = ``max_neighbors`` (default min(n − 1, 6)):

    ====================  ======  ===================================================
    slice                 size    content
    ====================  ======  ===================================================
    [0:2]                 2       e_i = c_i − p_i (m)
    [2:4]                 2       v_i, own measured velocity (m/s)
    [4:6]                 2       ∂_t c_i (m/s)
    [6]                   1       m_i, own cell mass
    [7]                   1       ∂_t m_i / m_i (1/s)
    [8 : 8+2K]            2K      p_j − p_i of the K nearest Voronoi neighbours (m), 0-padded
    [8+2K : 8+4K]         2K      e_j = c_j − p_j of the same neighbours (m), 0-padded
    [8+4K : 8+5K]         K       mask: 1 for a real neighbour, 0 for padding
    [8+5K : 10+5K]        2       p_i (m), only with ``include_position=True``
    ====================  ======  ===================================================

    Neighbours are sorted by distance; beyond K the farthest are dropped. Centroids are
    generalized (c̃) unless ``centroid="plain"``. :attr:`obs_layout` names the slices.
    ``state()`` is the centralized state (positions (m), velocities (m/s) and errors (m) of
    all agents, flattened, float32 (6n,)) with :attr:`state_space`.

    ## Rewards

    Per agent r_i = w_H · ΔH_norm − w_E · ‖u_i‖² Δ − w_e · ‖e_i(k+1)‖² (:mod:`maacc_mj.envs.rewards`;
    the ΔH_norm term is shared in full). ``infos[agent]`` has ``team_reward``, ``energy``
    (m²/s), ``error`` (m), ``H_norm``.

    ## Starting State

    As ``CoverageEnv``: the scenario's start positions at rest, jittered by N(0, σ²),
    σ = ``init_noise`` (m), from the generator seeded by ``reset(seed=...)``; or
    ``reset(options={"positions": ...})``.

    ## Episode End

    * Truncation (all agents): after ``max_cycles`` steps (default and upper bound: the
      scenario's ``sim.n_control_steps``, i.e. ``sim.duration``); ``agents`` is then empty.
    * Termination (all agents): only if the coverage cannot be computed (coincident agents);
      every agent then gets ``-failure``.

    ## Arguments

    ``coverage_v0.parallel_env(**kwargs)`` / ``coverage_v0.env(**kwargs)`` (AEC) /
    ``CoverageParallelEnv(scenario, **kwargs)``: ``scenario``, ``overrides``, ``reward``,
    ``max_speed``, ``init_noise``, ``centroid``, ``render_mode``, ``render_backend``,
    ``render_size`` as ``CoverageEnv``; ``max_neighbors`` (K), ``include_position``,
    ``max_cycles`` (steps per episode).

    ## Version History

    * v0: initial version (local-view observation, per-agent reward, ``max_cycles``).
    """

    metadata = {"name": "maacc_coverage_v0", "render_modes": ["rgb_array"], "render_fps": 4,
                "is_parallelizable": True}

    def __init__(self, scenario: str | Path | Any = "static_density", *,
                 overrides: Mapping[str, Any] | None = None, reward: Any = None,
                 max_speed: float | None = None, max_neighbors: int | None = None,
                 include_position: bool = False, init_noise: float = 0.0,
                 centroid: str = "generalized", max_cycles: int | None = None,
                 render_mode: str | None = None,
                 render_backend: str = "auto", render_size: tuple[int, int] = (480, 480)):
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        max_speed = checks.positive_number("max_speed", max_speed, none_ok=True)
        init_noise = checks.nonneg_number("init_noise", init_noise)
        centroid = checks.choice("centroid", centroid, ("generalized", "plain"))
        render_size = checks.render_size(render_size)
        max_neighbors = checks.optional_int("max_neighbors", max_neighbors, 0)
        max_cycles = checks.optional_int("max_cycles", max_cycles, 1)
        self.scenario = as_scenario(scenario, overrides)
        self.loop = ClosedLoop(self.scenario)
        n = self.loop.n
        self.reward_fn, self.reward_config = as_reward_fn(reward)
        self.centroid = centroid
        self.init_noise = float(init_noise)
        self.include_position = bool(include_position)
        K = min(n - 1, 6) if max_neighbors is None else int(max_neighbors)
        if K < 0:
            raise ValueError(f"max_neighbors must be ≥ 0, got {max_neighbors!r}")
        self.max_neighbors = K
        if max_cycles is not None and int(max_cycles) < 1:
            raise ValueError(f"max_cycles must be ≥ 1, got {max_cycles!r}")
        #: steps per episode (PettingZoo's ``max_cycles``); never beyond ``sim.duration``
        self.max_cycles = self.loop.n_steps if max_cycles is None else int(max_cycles)
        u_max = max_speed if max_speed is not None else (self.scenario.agents.max_speed or DEFAULT_U_MAX)
        self.u_max = float(u_max)
        self.possible_agents = [f"agent_{i}" for i in range(n)]
        self.agents: list[str] = []
        self._index = {a: i for i, a in enumerate(self.possible_agents)}
        self.obs_layout = {"error": slice(0, 2), "velocity": slice(2, 4), "dcdt": slice(4, 6),
                           "mass": slice(6, 7), "dmdt_over_m": slice(7, 8),
                           "neighbor_rel_positions": slice(8, 8 + 2 * K),
                           "neighbor_errors": slice(8 + 2 * K, 8 + 4 * K),
                           "neighbor_mask": slice(8 + 4 * K, 8 + 5 * K)}
        dim = 8 + 5 * K
        if self.include_position:
            self.obs_layout["position"] = slice(dim, dim + 2)
            dim += 2
        self.obs_dim = dim
        self.observation_spaces = {a: spaces.Box(-np.inf, np.inf, (dim,), np.float32)
                                   for a in self.possible_agents}
        self.action_spaces = {a: spaces.Box(-self.u_max, self.u_max, (2,), np.float32)
                              for a in self.possible_agents}
        self.state_space = spaces.Box(-np.inf, np.inf, (6 * n,), np.float32)
        self.render_mode = render_mode
        self._renderer = Renderer(self.loop, render_backend, render_size) if render_mode else None
        self._rng = np.random.default_rng()
        self._energy = 0.0

    # the same space object every call (parallel_api_test checks identity)
    def observation_space(self, agent: str) -> spaces.Box:
        return self.observation_spaces[agent]

    def action_space(self, agent: str) -> spaces.Box:
        return self.action_spaces[agent]

    # ------------------------------------------------------------------ encoding
    def local_observation(self, obs, i: int) -> np.ndarray:
        """Agent i's observation vector (module docstring) from an ``Observation``."""
        v = obs.local_view(i, self.centroid)
        K = self.max_neighbors
        out = np.zeros(self.obs_dim, np.float64)
        out[0:2] = v.error
        out[2:4] = obs.velocities[i]
        out[4:6] = v.dcdt
        out[6] = v.mass
        out[7] = v.dmdt / v.mass if v.mass > 0 else 0.0
        if K and len(v.neighbors):
            rel = v.neighbor_positions - v.position
            order = np.argsort(np.linalg.norm(rel, axis=1), kind="stable")[:K]
            d = len(order)
            L = self.obs_layout
            out[L["neighbor_rel_positions"]][: 2 * d] = rel[order].reshape(-1)
            out[L["neighbor_errors"]][: 2 * d] = v.neighbor_errors[order].reshape(-1)
            out[L["neighbor_mask"]][:d] = 1.0
        if self.include_position:
            out[self.obs_layout["position"]] = v.position
        return out.astype(np.float32)

    def _observations(self, obs) -> dict[str, np.ndarray]:
        return {a: self.local_observation(obs, self._index[a]) for a in self.agents}

    def state(self) -> np.ndarray:
        o = self.loop.obs
        if o is None:
            raise RuntimeError("call reset() before state()")
        return np.concatenate([o.positions.ravel(), o.velocities.ravel(),
                               o.errors(self.centroid).ravel()]).astype(np.float32)

    # ------------------------------------------------------------------ the ParallelEnv API
    def reset(self, seed: int | None = None, options: dict[str, Any] | None = None):
        if seed is not None:
            self._rng = np.random.default_rng(seed)
            for i, a in enumerate(self.possible_agents):
                self.action_spaces[a].seed(int(seed) + i)
                self.observation_spaces[a].seed(int(seed) + i)
        options = options or {}
        if "positions" in options:
            p0 = checks.positions(self.loop, options["positions"])
        else:
            p0 = random_start(self.loop, self._rng, self.init_noise)
        obs = self.loop.reset(p0)
        self.agents = list(self.possible_agents)
        self._energy = 0.0
        if self._renderer is not None:
            self._renderer.reset()
            self._renderer.record(obs, 0.0)
        infos = {a: {"t": obs.t} for a in self.agents}
        return self._observations(obs), infos

    def step(self, actions: Mapping[str, Any]):
        if not self.agents:
            raise RuntimeError("step() after the episode ended; call reset()")
        n = self.loop.n
        u = np.zeros((n, 2))
        for a, act in actions.items():
            if a not in self._index:
                raise KeyError(f"unknown agent {a!r}; agents are "
                               f"{self.possible_agents[0]} … {self.possible_agents[-1]}")
            u[self._index[a]] = np.clip(checks.action(f"actions[{a!r}]", act, (2,)), -self.u_max, self.u_max)
        res = self.loop.step(u, name="CoverageParallelEnv actions")
        dt = self.loop.dt
        self._energy += float((res.applied ** 2).sum() * dt)
        agents = list(self.agents)
        failed = res.failed is not None
        if failed:
            pen = self.reward_config.failure if self.reward_config is not None else 0.0
            team, per = -pen, np.full(n, -pen)
        else:
            team, per = self.reward_fn(res.prev, res.obs, res.applied, dt)
        truncated = bool((self.loop.truncated or self.loop.k >= self.max_cycles) and not failed)
        err = np.linalg.norm(res.obs.errors(self.centroid), axis=1)
        observations = self._observations(res.obs)
        rewards = {a: float(per[self._index[a]]) for a in agents}
        terminations = {a: failed for a in agents}
        truncations = {a: truncated for a in agents}
        infos: dict[str, dict[str, Any]] = {a: {"t": res.obs.t, "team_reward": float(team),
                     "energy": float((res.applied[self._index[a]] ** 2).sum() * dt),
                     "error": float(err[self._index[a]]), "H_norm": float(res.obs.coverage.H_norm)}
                 for a in agents}
        if failed:
            for a in agents:
                infos[a]["failure"] = res.failed
        if self._renderer is not None:
            self._renderer.record(res.obs, self._energy)
        if failed or truncated:
            self.agents = []
        return observations, rewards, terminations, truncations, infos


def parallel_env(scenario: str | Path | Any = "static_density", **kwargs) -> CoverageParallelEnv:
    """PettingZoo-style constructor."""
    return CoverageParallelEnv(scenario, **kwargs)
