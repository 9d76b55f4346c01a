"""A centralized Gymnasium environment: the whole team is one agent (docs/envs.md).

    import gymnasium as gym
    import maacc_mj.envs  # registers the ids

    env = gym.make("maacc_mj/Coverage-v0", scenario="static_density", reward={"w_E": 0.1},
                   render_mode="rgb_array")
    obs, info = env.reset(seed=0)
    obs, r, terminated, truncated, info = env.step(env.action_space.sample())

The sections of :class:`CoverageEnv`'s docstring follow Gymnasium's environment pages.
"""
from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from ..loop import ClosedLoop
from ..scenario import as_scenario
from . import checks
from .rendering import Renderer, RenderingMixin
from .rewards import as_reward_fn
from .starts import random_start

__all__ = ["CoverageEnv", "ENV_ID"]

ENV_ID = "maacc_mj/Coverage-v0"
#: who commands, in the loop's error messages
ACTION_NAME = "CoverageEnv action"
DEFAULT_U_MAX = 0.5


def _box(shape, low=-np.inf, high=np.inf):
    return spaces.Box(low=low, high=high, shape=shape, dtype=np.float32)


class CoverageEnv(RenderingMixin, gym.Env):
    """Centralized coverage control of a team of surface vehicles with MuJoCo in the loop.

    ## Description

    n vehicles in a harbour Ω (a polygon) must cover a risk density φ(·, t) that moves with
    zero or more targets (SPEC §2). Every step the policy commands all n velocities; MuJoCo
    simulates the vehicles (the scenario's vehicle model) for one control period Δ
    (``sim.control_period``, s) with the command held, and the coverage partition of SPEC
    §2–3 is recomputed. The environment is :class:`maacc_mj.loop.ClosedLoop` (``env.loop``),
    the same loop as ``maacc-mj run``: driving it with Lloyd's law reproduces the runner's
    trajectory.

    ## Action Space

    ``Box(-u_max, u_max, (n, 2), float32)``: the world-frame velocity command (m/s) of every
    agent, row i = agent i. ``u_max`` (m/s) is the ``max_speed`` argument, else the
    scenario's ``agents.max_speed``, else 0.5. Actions are clipped to the box; the scenario's
    speed limit (if any) then scales ‖u_i‖ keeping the direction. The command as applied is
    ``info["applied"]``.

    ## Observation Space

    A ``Dict`` of float32 arrays at t = kΔ (wrap with
    ``gymnasium.wrappers.FlattenObservation`` for a vector):

    ============  =======  ====  ====================================================
    key           shape    unit  content
    ============  =======  ====  ====================================================
    positions     (n, 2)   m     p_i, measured agent positions
    velocities    (n, 2)   m/s   measured agent velocities
    errors        (n, 2)   m     e_i = c_i − p_i, centroid errors
    dcdt          (n, 2)   m/s   ∂_t c_i, how the centroids move (SPEC §3)
    masses        (n,)     —     m_i, cell masses ∫_{V_i} φ
    targets       (L, 2)   m     target positions (only if the scenario has targets)
    time          (1,)     s     t = kΔ
    ============  =======  ====  ====================================================

    Centroids are the generalized ones c̃ (SPEC §3) unless ``centroid="plain"``. Bounds are
    infinite except masses and time (≥ 0).

    ## Rewards

    The team reward of :mod:`maacc_mj.envs.rewards` for the step k → k+1::

        r = w_H · ΔH_norm − w_E · Σ_i ‖u_i(k)‖² Δ − w_e · Σ_i ‖e_i(k+1)‖²

    (ΔH_norm dimensionless, ‖u‖²Δ in m²/s, ‖e‖² in m²; weights from ``reward``), or any
    callable ``reward(prev_obs, obs, applied, dt) -> (team, per_agent)``. ``info`` has
    ``agent_rewards``, ``dH_norm``, ``H_norm``, ``max_error`` (m), ``team_energy`` (m²/s).

    ## Starting State

    The scenario's ``agents.positions`` at rest, each coordinate jittered by N(0, σ²) with
    σ = ``init_noise`` (m, default 0) drawn from the env's ``np_random`` (seeded by
    ``reset(seed=...)``), projected one agent radius inside Ω and redrawn until no two agents
    are closer than two radii (:func:`maacc_mj.envs.starts.random_start`); targets at their
    paths' t = 0 positions. ``reset(options={"positions": (n, 2) array})`` starts at given positions.

    ## Episode End

    * Truncation: at the scenario's ``sim.duration`` (``sim.n_control_steps`` steps), or
      earlier with ``gymnasium.make(..., max_episode_steps=K)``.
    * Termination: only if the coverage can no longer be computed (e.g. coincident agents,
      when ``agents.collide`` is off); the reward is then ``-failure`` and
      ``info["failure"]`` says why.

    ## Arguments

    ``gymnasium.make("maacc_mj/Coverage-v0", **kwargs)`` or ``CoverageEnv(scenario, **kwargs)``:

    ==================  ===================  ===============================================
    argument            default              meaning
    ==================  ===================  ===============================================
    scenario            "static_density"     bundled name, TOML path or ``Scenario``
    overrides           None                 dotted scenario keys, ``{"sim.duration": 30}``
    reward              RewardConfig()       ``RewardConfig``, dict of its fields, or callable
    max_speed           scenario / 0.5       u_max of the action box (m/s)
    init_noise          0.0                  σ of the start jitter (m)
    centroid            "generalized"        centroids of observations and error reward
    render_mode         None                 None or "rgb_array"
    render_backend      "auto"               "auto", "mujoco" or "raster"
    render_size         (480, 480)           (width, height) of frames
    ==================  ===================  ===============================================

    ## Version History

    * v0: initial version (one step = one control period; Dict observation; reward of
      :mod:`maacc_mj.envs.rewards`).
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 4}

    def __init__(self, scenario: str | Path | Any = "static_density", *,
                 overrides: Mapping[str, Any] | None = None, reward: Any = None,
                 max_speed: float | None = None, init_noise: float = 0.0,
                 centroid: str = "generalized", render_mode: str | None = None,
                 render_backend: str = "auto", render_size: tuple[int, int] = (480, 480)):
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        max_speed = checks.positive_number("max_speed", max_speed, none_ok=True)
        init_noise = checks.nonneg_number("init_noise", init_noise)
        centroid = checks.choice("centroid", centroid, ("generalized", "plain"))
        render_size = checks.render_size(render_size)
        self.scenario = as_scenario(scenario, overrides)
        self.loop = ClosedLoop(self.scenario)
        self.reward_fn, self.reward_config = as_reward_fn(reward)
        self.centroid = centroid
        self.init_noise = float(init_noise)
        n, L = self.loop.n, self.loop.n_targets
        u_max = max_speed if max_speed is not None else (self.scenario.agents.max_speed or DEFAULT_U_MAX)
        self.u_max = float(u_max)
        self.action_space = spaces.Box(-self.u_max, self.u_max, shape=(n, 2), dtype=np.float32)
        obs_spaces = {"positions": _box((n, 2)), "velocities": _box((n, 2)), "errors": _box((n, 2)),
                      "dcdt": _box((n, 2)), "masses": _box((n,), 0.0), "time": _box((1,), 0.0)}
        if L:
            obs_spaces["targets"] = _box((L, 2))
        self.observation_space = spaces.Dict(obs_spaces)
        self.render_mode = render_mode
        self._renderer = Renderer(self.loop, render_backend, render_size) if render_mode else None
        self._energy = 0.0
        self._done = True

    # ------------------------------------------------------------------ helpers
    def _encode(self, obs) -> dict[str, np.ndarray]:
        cs = obs.coverage.centroid_set(self.centroid)
        out = {"positions": obs.positions, "velocities": obs.velocities,
               "errors": cs.centroids - obs.positions, "dcdt": cs.dcdt, "masses": cs.masses,
               "time": np.array([obs.t])}
        if self.loop.n_targets:
            out["targets"] = obs.target_positions
        return {k: np.asarray(v, np.float32) for k, v in out.items()}

    def _info(self, obs) -> dict[str, Any]:
        err = np.linalg.norm(obs.errors(self.centroid), axis=1)
        return {"t": obs.t, "H": float(obs.coverage.H), "H_norm": float(obs.coverage.H_norm),
                "max_error": float(err.max()), "team_energy": self._energy}

    # ------------------------------------------------------------------ the Env API
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        options = options or {}
        if "positions" in options:
            p0 = checks.positions(self.loop, options["positions"])
        else:
            p0 = random_start(self.loop, self.np_random, self.init_noise)
        obs = self.loop.reset(p0)
        self._energy = 0.0
        self._done = False
        if self._renderer is not None:
            self._renderer.reset()
            self._renderer.record(obs, 0.0)
        return self._encode(obs), self._info(obs)

    def step(self, action):
        return self._conclude(self.loop.step(self._command(action), name=ACTION_NAME))

    def _command(self, action) -> np.ndarray:
        """The first part of :meth:`step`: the action checked and clipped to the box."""
        if self._done:
            raise RuntimeError("step() after the episode ended; call reset()")
        return np.clip(checks.action("action", action, (self.loop.n, 2)), -self.u_max, self.u_max)

    def _conclude(self, res):
        """The last part of :meth:`step`: the Gymnasium tuple of the loop's step ``res``
        (also used by :class:`maacc_mj.envs.vector_env.CoverageVectorEnv`)."""
        dt = self.loop.dt
        self._energy += float((res.applied ** 2).sum() * dt)
        info = self._info(res.obs)
        info["applied"] = res.applied
        if res.failed:
            cfg = self.reward_config
            reward = -(cfg.failure if cfg is not None else 0.0)
            info["failure"] = res.failed
            terminated = True
        else:
            team, per = self.reward_fn(res.prev, res.obs, res.applied, dt)
            reward = float(team)
            info["agent_rewards"] = np.asarray(per, float)
            info["dH_norm"] = float(res.obs.coverage.H_norm - res.prev.coverage.H_norm)
            terminated = False
        truncated = bool(self.loop.truncated and not terminated)
        self._done = terminated or truncated
        if self._renderer is not None:
            self._renderer.record(res.obs, self._energy)
        return self._encode(res.obs), reward, terminated, truncated, info

    def _warn_no_render_mode(self) -> None:
        gym.logger.warn("render() without render_mode; use CoverageEnv(..., render_mode='rgb_array')")

