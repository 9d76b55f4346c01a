"""The MuJoCo world: real physics, checked against what the model promises."""
from __future__ import annotations

import mujoco
import numpy as np
import pytest

from maacc_mj.scenario import load_scenario, parse_scenario
from maacc_mj.vehicles import VEHICLES, Holonomic, register_vehicle
from maacc_mj.world import World, build_spec
from tests.vehicles.test_piece import model_differences
from tests.world_reference import AttachPerAgent

pytestmark = pytest.mark.physics


def make(overrides=None) -> World:
    return World(load_scenario("thesis_one_target_linear", overrides or {}))


def test_agents_start_at_the_scenario_positions():
    w = make()
    np.testing.assert_allclose(w.positions(), w.scenario.agents.positions)
    np.testing.assert_allclose(w.velocities(), 0.0)
    assert w.model.opt.integrator == mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    assert w.model.opt.timestep == pytest.approx(0.005)
    assert w.model.nu == 10 and w.model.nmocap == 1


def test_velocity_actuator_tracks_command_with_first_order_lag():
    w = make()
    u = np.tile([0.05, -0.02], (5, 1))
    w.command(u)
    w.advance(1.0)
    np.testing.assert_allclose(w.velocities(), u, rtol=1e-6)
    # First-order lag with τ ≈ m/kv (+ dt for implicit integration): displacement = u (T − τ).
    tau = w.scenario.agents.vehicle_params.mass / w.scenario.agents.vehicle_params.kv
    disp = w.positions() - np.asarray(w.scenario.agents.positions)
    lag = 1.0 - disp[:, 0] / u[:, 0]
    assert np.all(np.abs(lag - tau) < 0.01), lag


def test_speed_limit_scales_the_command_keeping_direction():
    w = make({"agents.max_speed": 0.1})
    applied = w.command(np.tile([0.3, 0.4], (5, 1)))
    np.testing.assert_allclose(np.linalg.norm(applied, axis=1), 0.1)
    np.testing.assert_allclose(applied[0] / np.linalg.norm(applied[0]), [0.6, 0.8])
    w.advance(1.0)
    assert np.all(np.linalg.norm(w.velocities(), axis=1) <= 0.1 + 1e-9)


def test_thrust_limit_bounds_actuator_force():
    w = make({"agents.max_force": 0.2})
    w.command(np.tile([0.5, 0.0], (5, 1)))
    log = w.advance(0.5)
    assert np.abs(log.agent_forces).max() <= 0.2 + 1e-12
    assert np.abs(log.agent_forces).max() == pytest.approx(0.2)


def test_walls_keep_a_fast_agent_inside():
    w = make()
    u = np.zeros((5, 2))
    u[0] = [-2.0, 0.0]  # agent 0 at (0.2, 2.2) driven hard into the west wall x = 0.05
    w.command(u)
    log = w.advance(2.0)
    x = log.qpos[:, w.index.qpos_xy[0, 0]]
    r = w.scenario.agents.radius
    assert x.min() > 0.05 + r - 0.02, x.min()  # ~1 cm overshoot at 2 m/s (measured)
    assert w.positions()[0, 0] == pytest.approx(0.05 + r, abs=0.01)


def test_agent_agent_contact_is_an_option():
    for collide in (False, True):
        w = make({"agents.collide": collide, "agents.positions": [[1.0, 1.5], [1.3, 1.5]]})
        w.command(np.array([[0.3, 0.0], [-0.3, 0.0]]))
        w.advance(1.0)
        x0, x1 = w.positions()[:, 0]
        if collide:  # they meet and stay about two radii apart
            assert x1 - x0 == pytest.approx(2 * w.scenario.agents.radius, abs=0.01)
        else:  # they pass through each other
            assert x0 - x1 == pytest.approx(0.27, abs=0.01)


def test_targets_follow_their_path_every_step():
    w = make()
    log = w.advance(1.0)
    (path,) = w.paths
    np.testing.assert_allclose(log.targets[:, 0], path.positions(log.t))
    np.testing.assert_allclose(w.data.mocap_pos[0, :2], path.state(1.0)[0])


def test_mocap_rows_write_each_target_where_fancy_indexing_would():
    from maacc_mj.world import _mocap_rows

    sc = load_scenario("thesis_three_targets_linear")
    w = World(sc)
    xy = np.array([[0.1, 0.2], [0.3, 0.4], [0.5, 0.6]])
    for ids in (w.index.mocap, w.index.mocap[::-1].copy()):  # consecutive: a view; reversed: scattered
        want = w.data.mocap_pos.copy()
        want[ids, :2] = xy
        rows = _mocap_rows(w.data, ids)
        rows[...] = xy
        np.testing.assert_array_equal(w.data.mocap_pos, want)
        w.data.mocap_pos[:] = 0.0
    assert _mocap_rows(w.data, np.zeros(0, int)) is None


def test_positions_of_steps_are_the_gathered_positions():
    import dataclasses

    from maacc_mj.vehicles.index import VIEW_MIN_SIZE

    w = make()
    w.command(np.tile([0.05, -0.02], (5, 1)))
    log = w.advance(2.0)
    assert log.qpos.size >= VIEW_MIN_SIZE
    view = w.index.positions_of_steps(log.qpos)
    np.testing.assert_array_equal(view, log.qpos[:, w.index.qpos_xy])
    assert not view.flags.writeable and np.shares_memory(view, log.qpos)
    small = log.qpos[:10]  # a small block: the gathered copy
    np.testing.assert_array_equal(w.index.positions_of_steps(small), small[:, w.index.qpos_xy])
    odd = dataclasses.replace(w.index, qpos_xy=w.index.qpos_xy[::-1].copy())  # not strided
    np.testing.assert_array_equal(odd.positions_of_steps(log.qpos), log.qpos[:, odd.qpos_xy])


@pytest.mark.parametrize("overrides", [{}, {"agents.max_force": 0.02}])
def test_holonomic_energy_account_is_the_reference_formula(overrides):
    """The accounting on (steps, 2n) rows gives, bit for bit, the (steps, n, 2) formula:
    F = kv (u − v_{k+1}) clipped to the force range, ∫|F·v_mid| dt and ∫‖F‖² dt."""
    sc = load_scenario("thesis_one_target_linear").with_overrides(overrides)
    w = World(sc)
    w.command(np.random.default_rng(1).normal(0.0, 0.2, (5, 2)))
    v0 = w.velocities().copy()
    work0, fsq0 = w.energy.work.copy(), w.energy.force_sq.copy()
    log = w.advance(0.5)
    veh = w.vehicle
    ctrl = w.data.ctrl[w.index.actuators]
    v = log.qvel[:, w.index.dof_xy]
    f = veh._kv * (ctrl[None] - v)
    if veh._flim is not None:
        f = np.clip(f, -veh._flim, veh._flim)
    assert (veh._flim is not None) == bool(overrides)
    v_mid = 0.5 * (v + np.concatenate([v0[None], v[:-1]], axis=0))
    dt = w.model.opt.timestep
    np.testing.assert_array_equal(log.agent_forces, f)
    np.testing.assert_array_equal(w.energy.work, work0 + np.abs((f * v_mid).sum(axis=2)).sum(axis=0) * dt)
    np.testing.assert_array_equal(w.energy.force_sq, fsq0 + (f * f).sum(axis=2).sum(axis=0) * dt)


def test_energy_accumulates_physical_work():
    w = make()
    u = np.tile([0.1, 0.0], (5, 1))
    w.command(u)
    w.advance(1.0)
    # From rest to v: work ≈ ½ m v² (no drag); the velocity servo does exactly that.
    body_mass = w.model.body_mass[w.index.bodies[0]]
    half_mv2 = 0.5 * body_mass * np.sum(w.velocities() ** 2, axis=1)
    np.testing.assert_allclose(w.energy.work, half_mv2, rtol=1e-9)


def test_snapshots_restore_exactly():
    w = make()
    w.command(np.tile([0.05, 0.01], (5, 1)))
    w.advance(0.5)
    s = w.get_state()
    w.advance(0.5)
    p1 = w.positions()
    w.set_state(s)
    w.advance(0.5)
    np.testing.assert_array_equal(w.positions(), p1)


# ----------------------------------------------------------------- construction at scale (issue 11)

@pytest.mark.parametrize("overrides", [
    {},
    {"agents.collide": True, "agents.max_speed": 0.2, "agents.max_force": 0.5, "agents.kv": 12.0},
])
def test_build_is_the_model_one_attach_per_agent_built(overrides):
    sc = load_scenario("thesis_three_targets_linear", overrides)
    ag = sc.agents
    new = build_spec(sc).compile()
    old = build_spec(sc, AttachPerAgent(ag.vehicle_params, ag)).compile()
    assert model_differences(old, new) == []
    assert new.nbody == 1 + ag.n + 3 and new.nq == 3 * ag.n


def _grid_positions(n: int, ws) -> list[list[float]]:
    lo, hi = ws.vertices.min(axis=0), ws.vertices.max(axis=0)
    k = int(np.ceil(np.sqrt(2.0 * n)))
    g = np.stack(np.meshgrid(np.linspace(lo[0], hi[0], k), np.linspace(lo[1], hi[1], k)), -1).reshape(-1, 2)
    inside = g[ws.contains(g, tol=-0.05)]
    return inside[:n].tolist()


def test_a_thousand_agent_world_builds_and_steps():
    base = load_scenario("thesis_one_target_linear")
    pos = _grid_positions(1000, base.workspace)
    assert len(pos) == 1000
    w = World(base.with_overrides({"agents.positions": pos, "agents.radius": 0.01}))
    assert w.model.nu == 2000 and w.model.nq == 3000
    u = np.tile([0.02, -0.01], (1000, 1))
    w.command(u)
    w.advance(0.05)
    np.testing.assert_allclose(w.positions(), np.asarray(pos) + u * 0.05, atol=2e-3)
    assert w.contacts.near.sum() < 1000  # only hulls near ∂Ω can touch a wall


def test_physics_step_defaults_to_the_vehicle_models():
    assert load_scenario("thesis_one_target_linear").sim.physics_step == Holonomic.physics_step == 0.005
    raw = load_scenario("thesis_one_target_linear").to_dict()
    del raw["sim"]["physics_step"]
    sc = parse_scenario(raw)
    assert sc.sim.physics_step == 0.005 and World(sc).model.opt.timestep == 0.005

    class Coarse(Holonomic):
        name = "coarse-holonomic-test"
        physics_step = 0.02

    register_vehicle(Coarse)
    try:
        raw["agents"]["vehicle"] = Coarse.name
        sc = parse_scenario(raw)
        assert sc.sim.physics_step == 0.02 and sc.sim.substeps == 50
        assert World(sc).model.opt.timestep == 0.02
        raw["sim"]["physics_step"] = 0.01  # the scenario's own step wins
        assert parse_scenario(raw).sim.physics_step == 0.01
    finally:
        VEHICLES.pop(Coarse.name)


def test_a_plug_in_named_like_a_lazy_built_in_keeps_the_name():
    """The Otter registers when first asked for; a plug-in that took the name "otter" before
    must not be replaced by that later import (in a fresh process: the test process may have
    imported the Otter already)."""
    import subprocess
    import sys

    code = (
        "from maacc_mj.vehicles import Holonomic, register_vehicle, get_vehicle\n"
        "@register_vehicle\n"
        "class MyOtter(Holonomic):\n"
        "    name = 'otter'\n"
        "import maacc_mj.vehicles.otter\n"
        "from maacc_mj.vehicles import Otter\n"
        "assert get_vehicle('otter') is MyOtter, get_vehicle('otter')\n"
        "assert Otter.__name__ == 'Otter'\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True, timeout=120)
