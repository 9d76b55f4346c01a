"""The native vector env (maacc_mj.envs.vector_env.CoverageVectorEnv) and its batched physics
(maacc_mj.envs.batch): the same numbers as N sequential CoverageEnvs, bit for bit, through
autoresets, in every autoreset and physics mode; Gymnasium's vector API."""
from __future__ import annotations

import numpy as np
import pytest

gym = pytest.importorskip("gymnasium")

from gymnasium.utils.env_checker import check_returned_data_not_reused, data_equivalence  # noqa: E402
from gymnasium.vector import AutoresetMode, SyncVectorEnv  # noqa: E402
from gymnasium.vector.utils import batch_space  # noqa: E402

import maacc_mj.envs  # noqa: E402  (registers the ids)
from maacc_mj.envs.batch import BatchPhysics, RolloutAdvance, coverages  # noqa: E402
from maacc_mj.envs.gym_env import ENV_ID, CoverageEnv  # noqa: E402
from maacc_mj.envs.vector_env import CoverageVectorEnv  # noqa: E402
from maacc_mj.guards import PhysicsError  # noqa: E402
from maacc_mj.loop import ClosedLoop  # noqa: E402
from maacc_mj.scenario import load_scenario  # noqa: E402
from maacc_mj.world import World  # noqa: E402

#: 3 s episodes (3 steps of Δ = 1 s): 8 steps cross two autoresets
KW = dict(scenario="static_density", overrides={"sim.duration": 3.0}, init_noise=0.05)
#: a moving target (the mocap positions change at every physics step)
MOVING = dict(scenario="thesis_one_target_linear", overrides={"sim.duration": 3.0}, init_noise=0.05)


def actions(n_envs: int, steps: int, seed: int = 0, u: float = 0.6) -> list[np.ndarray]:
    """Random actions, some beyond the box (clipped) and into the walls (contacts)."""
    rng = np.random.default_rng(seed)
    return [rng.uniform(-u, u, (n_envs, 5, 2)).astype(np.float32) for _ in range(steps)]


def assert_same(a, b, what: str) -> None:
    assert data_equivalence(a, b, exact=True), what


def make_native(n_envs: int, **kw) -> CoverageVectorEnv:
    vec = gym.make_vec(ENV_ID, num_envs=n_envs, vectorization_mode="vector_entry_point", **kw)
    assert isinstance(vec, CoverageVectorEnv)
    return vec


# ------------------------------------------------------------------ registration and spaces

def test_make_vec_returns_the_native_env_with_batched_spaces():
    vec = make_native(3, **KW)
    single = CoverageEnv(**KW)
    assert vec.num_envs == 3 and vec.spec is not None and vec.spec.id == ENV_ID
    assert vec.metadata["autoreset_mode"] is AutoresetMode.NEXT_STEP
    assert vec.metadata["render_modes"] == ["rgb_array"]
    assert vec.single_observation_space == single.observation_space
    assert vec.single_action_space == single.action_space
    assert vec.observation_space == batch_space(single.observation_space, 3)
    assert vec.action_space == batch_space(single.action_space, 3)
    assert vec.physics == "rollout" and vec.threads >= 0
    assert gym.spec(ENV_ID).vector_entry_point == maacc_mj.envs.GYM_VECTOR_ENTRY_POINTS[ENV_ID]
    vec.close()
    # no mode: Gymnasium takes the vector entry point when the spec has one
    default = gym.make_vec(ENV_ID, num_envs=2, **KW)
    assert isinstance(default, CoverageVectorEnv)
    default.close()
    assert isinstance(gym.make_vec(ENV_ID, num_envs=2, vectorization_mode="sync", **KW), SyncVectorEnv)


# ------------------------------------------------------------------ identity with sequential envs

def sequential_next_step(kw, n_envs, seed, acts, max_episode_steps=None):
    """N CoverageEnvs stepped one after the other by hand, Gymnasium's NEXT_STEP autoreset
    written out: the reference the vector env must equal."""
    envs = [CoverageEnv(**kw) for _ in range(n_envs)]
    first = [e.reset(seed=seed + i) for i, e in enumerate(envs)]
    done = [False] * n_envs
    elapsed = [0] * n_envs
    out = []
    for a in acts:
        row = []
        for i, e in enumerate(envs):
            if done[i]:
                obs, info = e.reset()
                row.append((obs, 0.0, False, False, info))
                done[i], elapsed[i] = False, 0
                continue
            obs, r, te, tr, info = e.step(a[i])
            elapsed[i] += 1
            tr = tr or (max_episode_steps is not None and elapsed[i] >= max_episode_steps)
            row.append((obs, r, te, tr, info))
            done[i] = te or tr
        out.append(row)
    return first, out


@pytest.mark.parametrize("n_envs, seed, physics, kw", [
    (1, 0, "rollout", KW),
    (3, 7, "rollout", KW),
    (4, 3, "rollout", MOVING),
    (3, 11, "threads", KW),
    (2, 5, "loop", MOVING),
])
def test_identical_to_sequential_envs_through_autoresets(n_envs, seed, physics, kw):
    acts = actions(n_envs, 8, seed)
    vec = make_native(n_envs, physics=physics, **kw)
    first, ref = sequential_next_step(kw, n_envs, seed, acts)
    obs, infos = vec.reset(seed=seed)
    assert obs in vec.observation_space
    for key in obs:
        assert_same(obs[key], np.stack([o[key] for o, _ in first]), f"reset {key}")
    np.testing.assert_array_equal(infos["H_norm"], [i["H_norm"] for _, i in first])
    resets = 0
    for k, (a, row) in enumerate(zip(acts, ref)):
        obs, rew, term, trunc, infos = vec.step(a)
        assert obs in vec.observation_space
        for key in obs:
            assert_same(obs[key], np.stack([r[0][key] for r in row]), f"step {k} obs {key}")
        assert rew.dtype == np.float64 and term.dtype == trunc.dtype == np.bool_
        assert_same(rew, np.array([r[1] for r in row]), f"step {k} rewards")
        assert_same(term, np.array([r[2] for r in row]), f"step {k} terminations")
        assert_same(trunc, np.array([r[3] for r in row]), f"step {k} truncations")
        for i, r in enumerate(row):
            for key, value in r[4].items():
                assert infos[f"_{key}"][i], (k, i, key)
                assert np.array_equal(infos[key][i], value), f"step {k} env {i} info {key}"
            # a sub-env reset by this step has the reset's info: no "applied" (masked out)
            assert infos.get("_applied", np.zeros(n_envs, bool))[i] == ("applied" in r[4])
        resets += int((obs["time"] == 0).sum())
    assert resets >= n_envs  # every sub-env went through an autoreset
    vec.close()


@pytest.mark.parametrize("mode", [AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP])
def test_batched_infos_and_final_obs_equal_syncvectorenvs(mode):
    """Against SyncVectorEnv over the same CoverageEnvs: every returned structure, the
    infos' ``_key`` masks and SAME_STEP's final_obs/final_info included."""
    n_envs = 3
    acts = actions(n_envs, 7, 1)
    vec = make_native(n_envs, autoreset_mode=mode, **MOVING)
    sync = SyncVectorEnv([lambda: CoverageEnv(**MOVING) for _ in range(n_envs)], autoreset_mode=mode)
    assert vec.metadata["autoreset_mode"] == sync.metadata["autoreset_mode"] == mode
    assert_same(vec.reset(seed=[4, 9, 2]), sync.reset(seed=[4, 9, 2]), "reset")
    finals = 0
    for k, a in enumerate(acts):
        got, want = vec.step(a), sync.step(a)
        assert got[4].keys() == want[4].keys(), k
        assert_same(got, want, f"step {k}")
        finals += int(got[4].get("_final_obs", np.zeros(1, bool)).sum())
    if mode == AutoresetMode.SAME_STEP:
        assert finals >= n_envs
    vec.close()
    sync.close()


def test_disabled_autoreset_and_reset_mask_equal_syncvectorenv():
    n_envs = 2
    vec = make_native(n_envs, autoreset_mode="Disabled", **KW)
    sync = SyncVectorEnv([lambda: CoverageEnv(**KW) for _ in range(n_envs)], autoreset_mode="Disabled")
    assert_same(vec.reset(seed=3), sync.reset(seed=3), "reset")
    for a in actions(n_envs, 3, 2):
        assert_same(vec.step(a), sync.step(a), "step")
    with pytest.raises(RuntimeError, match="DISABLED"):
        vec.step(actions(n_envs, 1)[0])
    mask = np.array([True, False])
    got = vec.reset(options={"reset_mask": mask.copy()})
    want = sync.reset(options={"reset_mask": mask.copy()})
    assert_same(got, want, "masked reset")
    assert got[0]["time"].tolist() == [[0.0], [3.0]]
    with pytest.raises(ValueError, match="at least one True"):
        vec.reset(options={"reset_mask": np.zeros(n_envs, bool)})
    vec.close()
    sync.close()


def test_max_episode_steps_truncates_as_make_vec_sync():
    kw = dict(KW, overrides={"sim.duration": 10.0})
    acts = actions(2, 5, 4)
    vec = make_native(2, max_episode_steps=2, **kw)
    sync = gym.make_vec(ENV_ID, num_envs=2, vectorization_mode="sync", max_episode_steps=2, **kw)
    assert_same(vec.reset(seed=0), sync.reset(seed=0), "reset")
    truncs = []
    for a in acts:
        got, want = vec.step(a), sync.step(a)
        assert_same(got[:4], want[:4], "step")
        truncs.append(got[3].tolist())
    assert truncs == [[False, False], [True, True], [False, False], [False, False], [True, True]]
    vec.close()
    sync.close()


def test_physics_modes_and_thread_counts_agree():
    acts = actions(3, 4, 8)
    runs = []
    for physics, threads in (("rollout", 0), ("rollout", 1), ("rollout", 3), ("threads", 2), ("loop", None)):
        vec = make_native(3, physics=physics, threads=threads, **MOVING)
        out = [vec.reset(seed=1)] + [vec.step(a) for a in acts]
        runs.append(out)
        vec.close()
    for other in runs[1:]:
        assert_same(other, runs[0], "physics modes")


# ------------------------------------------------------------------ Gymnasium's checks

def test_gymnasium_vector_checks():
    vec = make_native(1, **KW)
    check_returned_data_not_reused(vec)  # the checker's tests that apply to a vector env
    with pytest.raises(ValueError, match="shape"):
        vec.step(np.zeros((5, 2), np.float32))
    vec.close()
    vec = make_native(3, **KW)
    with pytest.raises(RuntimeError, match="reset"):
        vec.step(vec.action_space.sample())
    vec.action_space.seed(0)
    a = vec.action_space.sample()
    assert a in vec.action_space
    one = vec.reset(seed=42), vec.step(a)
    two = vec.reset(seed=42), vec.step(a)
    assert_same(one, two, "seeded determinism")
    other = vec.reset(seed=43)[0]
    assert not np.array_equal(other["positions"], one[0][0]["positions"])
    assert vec.np_random_seed == (43, 44, 45)
    with pytest.raises(ValueError, match="length must match"):
        vec.reset(seed=[1, 2])
    assert vec.get_attr("u_max") == (0.5, 0.5, 0.5)
    # Gymnasium's vector wrappers run over it
    wrapped = gym.wrappers.vector.RecordEpisodeStatistics(gym.wrappers.vector.FlattenObservation(vec))
    flat, _ = wrapped.reset(seed=0)
    assert flat.shape == (3, gym.spaces.flatdim(vec.single_observation_space))
    for _ in range(3):
        *_, infos = wrapped.step(vec.action_space.sample())
    assert infos["_episode"].all() and np.all(infos["episode"]["l"] == 3)
    wrapped.close()
    assert vec.closed
    vec.close()  # idempotent


def test_reset_options_and_bad_actions_as_the_single_env():
    p0 = np.asarray(load_scenario("static_density").agents.positions) + 0.03
    vec = make_native(2, **KW)
    single = CoverageEnv(**KW)
    obs, _ = vec.reset(seed=0, options={"positions": p0})
    want, _ = single.reset(seed=0, options={"positions": p0})
    for key in obs:
        assert_same(obs[key], np.stack([want[key]] * 2), key)
    bad = np.zeros((2, 5, 2), np.float32)
    bad[1, 3, 0] = np.nan
    with pytest.raises(Exception) as got:
        vec.step(bad)
    with pytest.raises(Exception) as ref:
        single.step(bad[1])
    assert type(got.value) is type(ref.value) and str(got.value) == str(ref.value)
    vec.close()


def test_render_returns_every_sub_envs_frame_and_close():
    kw = dict(KW, render_mode="rgb_array", render_backend="raster", render_size=(64, 48))
    vec = make_native(2, **kw)
    assert vec.render_mode == "rgb_array"
    singles = [CoverageEnv(**kw) for _ in range(2)]
    vec.reset(seed=0)
    for i, e in enumerate(singles):
        e.reset(seed=i)
    a = actions(2, 1)[0]
    vec.step(a)
    for e, ai in zip(singles, a):
        e.step(ai)
    frames = vec.render()
    assert isinstance(frames, tuple) and len(frames) == 2
    for f, e in zip(frames, singles):
        assert f.shape == (48, 64, 3) and f.dtype == np.uint8
        np.testing.assert_array_equal(f, e.render())
    vec.close()
    assert vec.closed


# ------------------------------------------------------------------ the batched physics itself

@pytest.mark.parametrize("name", ["static_density", "thesis_one_target_linear"])
def test_rollout_advance_is_world_advance_bit_for_bit(name):
    sc = load_scenario(name)
    a, b = World(sc), World(sc)
    stepper = RolloutAdvance(b)
    assert RolloutAdvance.supports(b)
    rng = np.random.default_rng(3)
    contacts = 0
    for _ in range(12):
        u = rng.uniform(-0.6, 0.6, (sc.agents.n, 2))
        a.command(u)
        b.command(u)
        la, lb = a.advance(sc.sim.control_period), stepper.advance(b, sc.sim.control_period)
        for f in ("t", "qpos", "qvel", "agent_forces", "targets"):
            np.testing.assert_array_equal(getattr(la, f), getattr(lb, f), err_msg=f)
        for f in ("time", "qpos", "qvel", "act", "ctrl", "mocap_pos", "qacc_warmstart", "qacc"):
            np.testing.assert_array_equal(getattr(a.data, f), getattr(b.data, f), err_msg=f)
        np.testing.assert_array_equal(a.energy.work, b.energy.work)
        np.testing.assert_array_equal(a.data.warning.number, b.data.warning.number)
        contacts += a.data.ncon
    assert contacts > 0  # the walls were touched: the solver's warm start mattered


def test_worlds_rollout_cannot_step_fall_back_to_world_advance():
    sc = load_scenario("static_density", {"agents.collide": True, "sim.duration": 3.0})
    loops = [ClosedLoop(sc) for _ in range(2)]
    assert not RolloutAdvance.supports(loops[0].world)
    batch = BatchPhysics(loops, "rollout", threads=2)
    ref = ClosedLoop(sc)
    for lp in (*loops, ref):
        lp.reset()
        lp.apply(np.full((5, 2), 0.3), "test")
    logs = dict(batch.run([0, 1]))
    want = ref.simulate(ref.dt)
    for log in logs.values():
        np.testing.assert_array_equal(log.qpos, want.qpos)
        np.testing.assert_array_equal(log.hull_contacts, want.hull_contacts)
    batch.close()


class Kick:
    """A command hook giving agent 1 an absurd velocity at step ``k`` (MuJoCo: BADQVEL)."""

    def __init__(self, k: int):
        self.k = k

    def command(self, loop, u):
        if loop.k == self.k:
            w = loop.world
            w.data.qvel[w.index.dof_xy[1, 0]] = 1e12
        return u


def test_a_mujoco_warning_in_a_rollout_is_the_sequential_physics_error():
    sc = load_scenario("static_density", {"sim.duration": 4.0})
    errors = []
    for physics in ("rollout", "loop"):
        loop = ClosedLoop(sc, hooks=[Kick(2)])
        loop.reset()
        batch = BatchPhysics([loop], physics, threads=2)
        with pytest.raises(PhysicsError) as ei:
            for _ in range(4):
                loop.apply(np.zeros((5, 2)), "tester")
                [(_, log)] = batch.run([0])
                loop.advance(log)
        batch.close()
        errors.append(ei.value)
    assert str(errors[0]) == str(errors[1])
    assert errors[0].warning == "BADQVEL" and errors[0].agent == 1 and errors[0].t == pytest.approx(2.0)


def test_coverages_is_each_loops_observed_partition():
    sc = load_scenario("thesis_one_target_linear", {"sim.duration": 3.0})
    loops = [ClosedLoop(sc) for _ in range(2)]
    for lp, p in zip(loops, (None, np.asarray(sc.agents.positions) + 0.05)):
        lp.reset(p)
    covs = coverages(iter(loops))
    for lp, cov in zip(loops, covs):
        want = lp.observe().coverage
        np.testing.assert_array_equal(cov.H, want.H)
        np.testing.assert_array_equal(cov.centroids, want.centroids)
        np.testing.assert_array_equal(cov.masses, want.masses)
    bad = ClosedLoop(sc)
    bad.reset()
    bad.world.set_positions(np.full((5, 2), np.nan))
    [err] = coverages([bad])
    assert isinstance(err, ValueError)


@pytest.mark.parametrize("name", [
    "thesis_one_target_lossy_comms",   # the effects hook (communication), its random streams
    "harbour_otter_static",            # the Otter (per-step hook: World.advance on the pool) and the safety layer
    "thesis_pier_harbour",             # non-convex water: land walls, the geodesic partition
])
def test_hooks_vehicles_and_harbours_identical_to_syncvectorenv(name):
    kw = dict(scenario=name, overrides={"sim.duration": 3.0}, init_noise=0.02)
    vec = make_native(2, **kw)
    sync = SyncVectorEnv([lambda: CoverageEnv(**kw) for _ in range(2)])
    assert_same(vec.reset(seed=1), sync.reset(seed=1), "reset")
    rng = np.random.default_rng(0)
    for k in range(4):  # through the autoreset
        a = rng.uniform(-0.3, 0.3, vec.action_space.shape).astype(np.float32)
        assert_same(vec.step(a), sync.step(a), f"{name} step {k}")
    vec.close()
    sync.close()


def test_a_step_that_raises_asks_for_a_full_reset():
    """The worlds step in parallel: when one raises, the others have run their period without
    its bookkeeping, so stepping on (or resetting only some) is refused until every sub-env
    is reset; then the env steps as a fresh one."""
    vec = CoverageVectorEnv(2, "static_density", overrides={"sim.duration": 3.0}, threads=1)
    try:
        vec.reset(seed=0)
        w = vec.envs[0].loop.world
        w.data.qvel[w.index.dof_xy[1, 0]] = 1e12  # MuJoCo's instability warning in world 0
        zero = np.zeros(vec.action_space.shape)
        with pytest.raises(PhysicsError):
            vec.step(zero)
        with pytest.raises(RuntimeError, match="after a step\\(\\) that raised"):
            vec.step(zero)
        with pytest.raises(RuntimeError, match="reset\\(\\) every sub-env"):
            vec.reset(options={"reset_mask": np.array([True, False])})
        obs, _ = vec.reset(seed=0)
        fresh = CoverageVectorEnv(2, "static_density", overrides={"sim.duration": 3.0}, threads=1)
        obs2, _ = fresh.reset(seed=0)
        assert_same(obs, obs2, "reset after the failure")
        assert_same(vec.step(zero)[:4], fresh.step(zero)[:4], "the step after")
        fresh.close()
    finally:
        vec.close()
