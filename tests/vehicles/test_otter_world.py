"""The Otter inside the project's world and loop: scenario keys, the [environment] current,
other bodies untouched by the fluid, snapshots, thrust-commanding controllers."""
from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from maacc_mj.loop import ClosedLoop
from maacc_mj.runner import run
from maacc_mj.scenario import EnvironmentSpec, ScenarioError, load_scenario, parse_scenario
from maacc_mj.vehicles import OTTER
from maacc_mj.world import World

pytestmark = pytest.mark.physics


def _raw(**agents) -> dict:
    raw = {
        "name": "t",
        "workspace": {"vertices": [[0, 0], [100, 0], [100, 80], [0, 80]]},
        "agents": {"vehicle": "otter", "positions": [[20, 20], [60, 40]], "radius": 1.0, **agents},
        "targets": [{"start": [50, 50], "path": "linear", "velocity": [0.5, 0.0]}],
        "density": {"beta": [15.0, 15.0]},  # harbour-scale risk and sensing
        "sensing": {"lambda": 1e-3},
        "sim": {"duration": 10.0, "control_period": 1.0, "physics_step": 0.05},
    }
    return raw


def test_vehicle_keys_are_validated_like_every_other_key():
    with pytest.raises(ScenarioError, match="agents.heding.*did you mean 'heading'"):
        parse_scenario(_raw(heding=10.0), "x.toml")
    with pytest.raises(ScenarioError, match="agents.autopilot_rate.*positive"):
        parse_scenario(_raw(autopilot_rate=0.0), "x.toml")
    with pytest.raises(ScenarioError, match="agents.current_feedforward.*estimated"):
        parse_scenario(_raw(current_feedforward="yes"), "x.toml")
    # the boolean spelling from before issue 21: true = the oracle, false = off
    assert parse_scenario(_raw(current_feedforward=True), "x.toml").agents.vehicle_params.current_feedforward == "true"
    assert parse_scenario(_raw(current_feedforward=False), "x.toml").agents.vehicle_params.current_feedforward == "off"
    assert parse_scenario(_raw(), "x.toml").agents.vehicle_params.current_feedforward == "estimated"
    raw = _raw(heading=10.0)
    raw["agents"]["vehicle"] = "holonomic"
    with pytest.raises(ScenarioError, match="agents.heading.*unknown key"):
        parse_scenario(raw, "x.toml")


def test_environment_section_is_validated():
    raw = _raw()
    raw["environment"] = {"current": [0.3]}
    with pytest.raises(ScenarioError, match="environment.current.*pair"):
        parse_scenario(raw, "x.toml")
    raw["environment"] = {"curent": [0.3, 0.0]}
    with pytest.raises(ScenarioError, match="did you mean 'current'"):
        parse_scenario(raw, "x.toml")
    raw["environment"] = {"current": [0.3, 0.0], "current_period": -1.0}
    with pytest.raises(ScenarioError, match="environment.current_period.*positive"):
        parse_scenario(raw, "x.toml")


def test_tidal_current_formula():
    env = EnvironmentSpec(current=(0.1, 0.0), current_amplitude=(0.0, 0.2), current_period=100.0,
                          current_phase=30.0)
    t = np.array([0.0, 10.0, 37.0])
    want = np.stack([np.full(3, 0.1), 0.2 * np.sin(2 * np.pi * t / 100 + np.radians(30))], axis=1)
    np.testing.assert_allclose(env.current_at(t), want)
    h = 1e-5
    np.testing.assert_allclose(env.current_rate(t), (env.current_at(t + h) - env.current_at(t - h)) / (2 * h),
                               atol=1e-9)
    assert EnvironmentSpec().steady and not EnvironmentSpec().has_current


def test_walls_and_targets_feel_no_fluid_forces():
    raw = _raw()
    raw["environment"] = {"current": [0.3, 0.2]}
    w = World(parse_scenario(raw, "x.toml"))
    m, d = w.model, w.data
    assert m.opt.density > 0 and m.opt.viscosity > 0
    fluid = [g for g in range(m.ngeom) if m.geom_fluid[g, 0] > 0]
    assert fluid and all(mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, m.geom_bodyid[g]).startswith("agent")
                         for g in fluid)
    for g in range(m.ngeom):  # walls are geoms of the world body, which the fluid loop skips
        if (mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, g) or "").startswith(("wall", "boundary")):
            assert m.geom_bodyid[g] == 0
    tb = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "target0/target")
    assert m.body_mass[tb] == 0.0  # massless: skipped by MuJoCo's fluid forces
    log = w.advance(5.0)
    np.testing.assert_allclose(log.targets[-1, 0], [52.5, 50.0], atol=1e-12)
    np.testing.assert_allclose(d.mocap_pos[0, :2], [52.5, 50.0], atol=1e-12)
    agent_dofs = np.concatenate([w.index.dof_xy.ravel(), w.index.dof_yaw])
    assert m.nv == len(agent_dofs)  # nothing else has a degree of freedom to push


def test_holonomic_ignores_the_current():
    sc = load_scenario("static_density", {"sim.duration": 5.0})
    with_current = load_scenario("static_density", {"sim.duration": 5.0, "environment.current": [0.3, 0.1]})
    a, b = run(sc, progress=False), run(with_current, progress=False)
    for k in a.metrics:
        np.testing.assert_array_equal(a.metrics[k], b.metrics[k])
    assert "boat" not in a.summary and not any(k.startswith("boat_") for k in a.metrics)


def test_otter_holds_no_holonomic_state_and_starts_at_its_heading():
    w = World(parse_scenario(_raw(heading=30.0), "x.toml"))
    np.testing.assert_allclose(w.headings(), math.radians(30.0))
    np.testing.assert_allclose(w.positions(), [[20, 20], [60, 40]])
    assert w.model.opt.integrator == mujoco.mjtIntegrator.mjINT_EULER


def test_snapshot_restore_is_exact_with_autopilot_state_and_tidal_current():
    raw = _raw()
    raw["environment"] = {"current": [0.1, 0.0], "current_amplitude": [0.0, 0.3], "current_period": 60.0}
    loop = ClosedLoop(parse_scenario(raw, "x.toml"))
    loop.reset()
    loop.actuate(np.array([[0.5, 0.8], [-0.7, 0.2]]))
    loop.advance()
    snap = loop.snapshot()
    a = loop.advance().qpos.copy()
    e_a = loop.world.energy.work.copy()
    loop.restore(snap)
    loop.actuate(np.array([[0.1, 0.1], [0.1, 0.1]]))  # the probe changes the command ...
    loop.simulate(3.0)
    loop.restore(snap)  # ... and everything comes back
    b = loop.advance().qpos
    np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(e_a, loop.world.energy.work)


def test_boat_metrics_are_recorded_and_consistent():
    raw = _raw()
    raw["environment"] = {"current": [0.2, 0.0]}
    r = run(parse_scenario(raw, "x.toml"), "lloyd", params={"kp": 0.2}, progress=False)
    m, b = r.metrics, r.summary["boat"]
    N = len(m["t"]) - 1
    assert m["boat_thrust"].shape == (N + 1, 2, 2) and m["boat_heading"].shape == (N + 1, 2)
    np.testing.assert_allclose(m["boat_current"], np.tile([0.2, 0.0], (N + 1, 1)))
    # thrust energy is the team's physical work; distance at least the displacement
    np.testing.assert_allclose(np.sum(b["thrust_energy"], axis=1), r.summary["physical_work"], rtol=1e-12)
    disp = np.linalg.norm(m["positions"][N] - m["positions"][0], axis=1)
    assert np.all(np.asarray(b["distance"]) >= disp - 1e-9)
    assert np.all(np.diff(m["boat_thrust_impulse"], axis=0) >= 0)
    assert b["team_thrust_energy"] > 0 and len(b["mean_tracking_error"]) == 2
    assert np.all(np.abs(b["final_heading_deg"]) <= 180)


class ThrustController:
    """Outputs propeller thrusts directly (port, starboard), for low-level studies."""

    name = "const_thrust"
    command_kind = "thrust"

    def reset(self, ctx):
        self.n = ctx.n_agents

    def act(self, obs):
        assert obs.headings is not None and obs.yaw_rates is not None
        return np.tile([60.0, 30.0], (self.n, 1))


def test_a_controller_may_command_thrusts():
    sc = parse_scenario(_raw(heading=0.0), "x.toml")
    r = run(sc, ThrustController(), progress=False)
    assert r.summary["boat"]["command_kind"] == "thrust"
    np.testing.assert_allclose(r.metrics["applied_commands"][:-1], np.tile([60.0, 30.0], (10, 2, 1)))
    assert np.all(np.diff(r.metrics["boat_heading"][5:], axis=0) < 0)  # turning clockwise
    with pytest.raises(ScenarioError, match="thrust"):
        run(load_scenario("static_density", {"sim.duration": 2.0}), ThrustController(), progress=False)


def test_bundled_harbour_scenarios_are_at_harbour_scale():
    for name in ("harbour_otter_static", "harbour_otter_threat"):
        sc = load_scenario(name)
        ext = np.ptp(np.asarray(sc.workspace.vertices), axis=0)
        assert 150 <= ext.min() and ext.max() <= 500
        assert sc.agents.vehicle == "otter" and sc.agents.n == 5
        assert np.all(np.asarray(sc.agents.positions)[:, 1] < 15)  # near the quay (y = 0)
        w = World(sc)
        cam = mujoco.mj_name2id(w.model, mujoco.mjtObj.mjOBJ_CAMERA, "top")
        assert w.model.cam_fovy[cam] == pytest.approx(ext.max() * 1.08)  # beyond the compiler's 180
    threat = load_scenario("harbour_otter_threat")
    assert np.linalg.norm(threat.targets[0].path.velocity) == pytest.approx(1.0)
    assert np.linalg.norm(threat.environment.current) == pytest.approx(0.3, abs=1e-3)


def test_otter_hull_geometry_is_true_size():
    w = World(parse_scenario(_raw(), "x.toml"))
    m = w.model
    gid = lambda nm: mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, nm)
    for side, y in (("port", OTTER.lever), ("starboard", -OTTER.lever)):
        g = gid(f"agent0/pontoon_{side}")
        assert m.geom_pos[g][1] == pytest.approx(y)
        half_len = m.geom_size[g][1] + m.geom_size[g][0]  # capsule: half-length + radius
        assert 2 * half_len == pytest.approx(OTTER.length)
        assert 2 * m.geom_size[g][0] == pytest.approx(OTTER.pontoon_beam)
    b = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "agent0/agent")
    assert m.body_mass[b] == pytest.approx(OTTER.M[0, 0])  # hull + payload + surge added mass


def test_thrust_energy_is_thrust_times_speed_through_the_water():
    """Straight at 60/60 N: power 2 T u_ss; station keeping in a current: the propellers still
    work against the water (u_rel = the current's speed) though the boat stands still."""
    from maacc_mj.vehicles.maneuver import _scenario

    w = World(_scenario("otter", 40.0, (0.0, 0.0), 0.0, 0.05, None))
    w.set_command_kind("thrust")
    w.command(np.array([[60.0, 60.0]]))
    w.advance(30.0)
    e0, i0 = w.vehicle.row_metrics(w)["boat_thrust_energy"], w.vehicle.row_metrics(w)["boat_thrust_impulse"]
    w.advance(10.0)
    rm = w.vehicle.row_metrics(w)
    u_ss = 120.0 / OTTER.X_u
    np.testing.assert_allclose(rm["boat_thrust_energy"] - e0, [[60 * u_ss * 10, 60 * u_ss * 10]], rtol=1e-6)
    np.testing.assert_allclose(rm["boat_thrust_impulse"] - i0, [[600.0, 600.0]], rtol=1e-9)
    np.testing.assert_allclose(rm["boat_distance"], [w.positions()[0, 0]], rtol=1e-9)  # straight along +x

    w = World(_scenario("otter", 200.0, (0.3, 0.0), math.pi, 0.05, None))  # bow into the current
    w.command(np.zeros((1, 2)))
    w.advance(60.0)
    e0 = w.vehicle.row_metrics(w)["boat_thrust_energy"].sum()
    w.advance(20.0)
    T = OTTER.X_u * 0.3  # total thrust holding station
    assert w.vehicle.row_metrics(w)["boat_thrust_energy"].sum() - e0 == pytest.approx(T * 0.3 * 20.0, rel=0.02)
    assert np.linalg.norm(w.velocities()) < 1e-3


def test_environments_step_otters_at_harbour_scale():
    pytest.importorskip("gymnasium")
    from maacc_mj.envs.gym_env import CoverageEnv

    env = CoverageEnv("harbour_otter_threat")
    obs, _ = env.reset(seed=0)
    p0 = env.loop.world.positions().copy()
    for _ in range(3):
        obs, reward, terminated, truncated, _ = env.step(np.tile([0.0, 1.0], (5, 1)).ravel())
        assert np.isfinite(reward) and not terminated
    moved = env.loop.world.positions() - p0
    assert np.all(moved[:, 1] > 0.5)  # under way north (bows were north), 3 s after the start
    env.close()


@pytest.mark.parametrize("heading, current", [(0.0, (0.0, 0.0)), (math.pi / 2, (1.0, 0.0))])
def test_walls_hold_an_otter_at_full_thrust(heading, current):
    """Full ahead into the east wall (bow first), or broadside pushed by a current while
    driving north: the hull stops at the wall, its centre stays inside Ω at every step."""
    raw = _raw(heading=math.degrees(heading))
    raw["agents"]["positions"] = [[80.0, 40.0], [20.0, 20.0]]
    raw["agents"]["collide"] = False  # the wall-contact pruning below is for hulls that do not collide
    raw["environment"] = {"current": list(current)}
    raw["sim"]["duration"] = 30.0
    sc = parse_scenario(raw, "x.toml")
    loop = ClosedLoop(sc)
    loop.reset()
    loop.world.set_command_kind("thrust")
    loop.world.command(np.array([[OTTER.thrust_max, OTTER.thrust_max], [0.0, 0.0]]))
    xs = []
    for _ in range(30):
        xs.append(loop.advance().qpos[:, loop.world.index.qpos_xy[0, 0]])  # checks containment
    x = np.concatenate(xs)
    assert x.max() < 100.0 and x.max() > 98.0  # at the wall, not through it
    m, v = loop.world.model, loop.world.vehicle
    # contacts are tested only for the boat that can reach a wall within a period
    assert np.all(m.geom_contype[v._hull_geoms[0]] > 0) and np.all(m.geom_contype[v._hull_geoms[1]] == 0)
    assert m.body_contype[v._bodies[0]] > 0 and m.body_contype[v._bodies[1]] == 0
