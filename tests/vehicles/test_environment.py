"""Water and air that vary (issue 21): current fields felt per boat, wind on the hull, the
autopilot's current estimate, and every old uniform-current result unchanged.

Measured (this commit, physics step 0.05 s): zero thrust in a shear field, drift = local
current to 1e-12; in a Rankine vortex (0.3 m/s at R = 40 m) to ≤ 0.35 % (the centripetal
slip the drag must supply, Froude–Krylov not modelled); wind (8, 3) m/s, zero thrust: beam-on
drift 0.1329 m/s, equal to the independent force balance to < 1e-6; "estimated" station
keeping in 0.3 m/s from broadside: ≤ 1.48 m (oracle 1.01 m, integral only 5.94 m), estimate
error < 1e-4 m/s after 30 s (0.022 m/s with 0.05 m/s GNSS velocity noise).
"""
from __future__ import annotations

import math
import warnings
from pathlib import Path

import numpy as np
import pytest
from scipy.optimize import root

from maacc_mj.environment import OTTER_WINDAGE, CurrentField, GridField, Wind, davenport_psd
from maacc_mj.scenario import ScenarioError, ScenarioWarning, load_scenario, parse_scenario
from maacc_mj.world import World

from .otter_reference import OtterReference

DATA = Path(__file__).resolve().parents[1] / "data"


def _raw(env, positions=((0.0, 0.0),), heading=30.0, duration=30.0, control_period=None, **agents):
    return {"name": "t", "workspace": {"vertices": [[-900, -900], [900, -900], [900, 900], [-900, 900]]},
            "agents": {"positions": [list(p) for p in positions], "vehicle": "otter", "heading": heading,
                       **agents},
            "sim": {"duration": duration, "control_period": control_period or duration, "physics_step": 0.05},
            "environment": env, "render": {"trail_seconds": 0.0}}


def _world(env, **kw):
    return World(parse_scenario(_raw(env, **kw), "<test>"))


def _coast(w, duration):
    w.set_command_kind("thrust")
    w.command(np.zeros((w.n_agents, 2)))
    return w.advance(duration)


# ----------------------------------------------------------------------------- unchanged
@pytest.mark.physics
def test_uniform_tidal_current_with_no_new_keys_is_bit_for_bit_mains():
    """harbour_otter_static, 30 s, a tidal uniform current, the oracle feed-forward: the arrays
    written by main's code before issue 21 (tests/data/otter_uniform_current_main.npz)."""
    from maacc_mj.runner import run

    ov = {"sim.duration": 30.0, "environment.current": [0.25, -0.1], "environment.current_amplitude": [0.1, 0.05],
          "environment.current_period": 200.0, "agents.current_feedforward": True}
    m = run(load_scenario("harbour_otter_static", ov), "lloyd").metrics
    ref = np.load(DATA / "otter_uniform_current_main.npz")
    for k in ref.files:
        a, b = np.asarray(m[k]), ref[k]
        scale = max(1.0, float(np.abs(b).max()))
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-9 * scale, err_msg=k)


@pytest.mark.physics
@pytest.mark.parametrize("kind", ["thrust", "velocity"])
def test_per_boat_current_path_equals_opt_wind_for_a_uniform_field(kind):
    """A shear field with no shear is uniform: carried per boat by the remainder (opt.wind = 0)
    it must move the boats exactly as MuJoCo's opt.wind does."""
    V = (0.3, 0.1)
    env_field = {"kind": "shear", "speed": math.hypot(*V), "direction": math.degrees(math.atan2(V[1], V[0]))}
    out = []
    for env in ({"current": list(V)}, env_field):
        w = _world(env, positions=((0.0, 0.0), (30.0, 10.0)), duration=20.0)
        if kind == "thrust":
            w.set_command_kind("thrust")
            w.command(np.array([[60.0, 30.0], [20.0, -10.0]]))
        else:
            w.command(np.array([[0.5, 0.2], [0.0, 0.0]]))
        out.append(w.advance(20.0).qpos)
    assert (w.field is not None) and float(w.model.opt.wind[:2] @ w.model.opt.wind[:2]) == 0.0
    np.testing.assert_allclose(out[1], out[0], rtol=0, atol=1e-10)


# ----------------------------------------------------------------------------- drift in fields
@pytest.mark.physics
@pytest.mark.parametrize("env", [
    {"kind": "shear", "speed": 0.2, "direction": 20.0, "shear_rate": 0.002, "center": [0.0, -20.0]},
    {"kind": "vortex", "speed": 0.3, "radius": 40.0, "center": [0.0, -60.0]},
], ids=["shear", "vortex"])
def test_zero_thrust_boats_drift_with_their_local_current(env):
    pos = ((-40.0, 0.0), (0.0, 0.0), (30.0, 20.0), (60.0, -30.0))
    w = _world(env, positions=pos)
    _coast(w, 30.0)
    v = w.velocities() @ np.array([1.0, 1j])
    V = w.field.at(w.positions(), w.time) @ np.array([1.0, 1j])
    assert len(set(np.round(np.abs(V), 3))) >= 3  # several different local currents
    np.testing.assert_allclose(np.abs(v), np.abs(V), rtol=0.01)  # speed
    assert np.all(np.abs(np.angle(v / V)) < 0.01)  # direction (rad)
    assert np.all(np.abs(v - V) < 0.01 * np.abs(V))  # the vector


# ----------------------------------------------------------------------------- wind
def _wind_balance(wind_en, psi0):
    """Fossen's force balance (NED, OtterReference's hull, the documented coefficients) for a
    boat drifting steadily at zero thrust, r = 0: unknowns u, v (body) and heading ψ."""
    b, c = OtterReference(), OTTER_WINDAGE
    Xa, Ya, _ = b.added
    Xu, Yv, _, _ = b.damping
    Vn, Ve = wind_en[0], -wind_en[1]  # the project's (x, y) wind → (north, east)

    def f(z):
        u, v, psi = z
        uw, vw = math.cos(psi) * Vn + math.sin(psi) * Ve, -math.sin(psi) * Vn + math.cos(psi) * Ve
        urw, vrw = u - uw, v - vw
        gam = -math.atan2(vrw, urw)
        q = 0.5 * c.rho_a * (urw ** 2 + vrw ** 2)
        Xw, Yw = -c.c_x * math.cos(gam) * q * c.A_F, c.c_y * math.sin(gam) * q * c.A_L
        Nw = c.c_n * math.sin(2 * gam) * q * c.A_L * c.L_oa
        Ycf, Ncf = b.crossflow(v, 0.0)
        return [Xw - Xu * u, Yw - Yv * v + Ycf, Nw - (Ya - Xa) * u * v + Ncf]

    sol = root(f, [0.0, 0.0, psi0], tol=1e-12)
    assert sol.success
    return sol.x


@pytest.mark.physics
def test_wind_drift_settles_at_the_force_balance():
    wind = (8.0, 3.0)
    w = _world({"wind": list(wind)}, heading=30.0, duration=90.0)
    _coast(w, 90.0)
    psi = float(w.headings()[0])
    v = w.velocities()[0]
    u_b = math.cos(psi) * v[0] + math.sin(psi) * v[1]
    v_b = -math.sin(psi) * v[0] + math.cos(psi) * v[1]
    u, v_ned, psi_ned = _wind_balance(wind, -psi + 0.2)  # an independent start near the drift
    speed = math.hypot(u, v_ned)
    assert math.hypot(u_b, v_b) == pytest.approx(speed, rel=0.01)
    assert abs(math.remainder(psi + psi_ned, 2 * math.pi)) < 0.01  # heading (NED ψ = −ψ)
    assert u_b == pytest.approx(u, abs=0.01 * speed) and -v_b == pytest.approx(v_ned, abs=0.01 * speed)
    assert 0.05 < speed < 0.5  # a noticeable push on a 2 m boat
    assert np.allclose(w.vehicle.row_metrics(w)["boat_wind"], [wind])


def test_gusts_are_seeded_and_follow_davenport():
    g = Wind(mean=(10.0, 0.0), kappa=0.0026, seed=3)
    t = np.arange(0.0, 3600.0, 0.5)
    a, b = g.gust(t), Wind(mean=(10.0, 0.0), kappa=0.0026, seed=3).gust(t)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, Wind(mean=(10.0, 0.0), kappa=0.0026, seed=4).gust(t))
    # the sampled band holds most of Davenport's variance 6 κ U²
    f = np.geomspace(1 / 1800, 1.0, 20001)
    band = np.trapezoid(davenport_psd(f, 10.0, 0.0026), f)
    assert g.gust_std() ** 2 == pytest.approx(band, rel=0.02)
    assert band > 0.6 * 6 * 0.0026 * 100
    assert Wind(mean=(10.0, 0.0)).gust(t).max() == 0.0


# ----------------------------------------------------------------------------- the estimator
@pytest.mark.physics
@pytest.mark.parametrize("loc", [None, {"velocity_sigma": 0.05}], ids=["exact", "gnss-noise"])
def test_estimated_current_station_keeping(loc):
    raw = _raw({"current": [0.3, 0.0]}, heading=90.0, duration=40.0, control_period=1.0)
    if loc:
        raw["localization"] = loc
    w = World(parse_scenario(raw, "<test>"))
    assert w.vehicle.params.current_feedforward == "estimated"  # the default
    w.command(np.zeros((1, 2)))
    drift, err = [], []
    for _ in range(40):
        w.advance(1.0)
        drift.append(float(np.hypot(*w.positions()[0])))
        err.append(abs(complex(w.vehicle._chat[0]) - 0.3))
    assert max(drift) < 2.0, f"drifted {max(drift):.2f} m"
    assert max(err[29:]) < 0.05, f"estimate off by {max(err[29:]):.3f} m/s after 30 s"


# ----------------------------------------------------------------------------- fields and files
def test_analytic_fields_formulas():
    f = CurrentField(kind="channel", speed=0.5, direction=90.0, center=(10.0, 0.0), width=20.0)
    np.testing.assert_allclose(f.at(np.array([[10.0, 5.0], [15.0, 0.0], [25.0, 0.0]]), 0.0),
                               [[0.0, 0.5], [0.0, 0.375], [0.0, 0.0]], atol=1e-15)
    v = CurrentField(kind="vortex", speed=0.2, radius=10.0)
    np.testing.assert_allclose(v.at(np.array([[5.0, 0.0], [0.0, 20.0]]), 0.0), [[0.0, 0.1], [-0.1, 0.0]],
                               atol=1e-15)
    tidal = CurrentField(kind="shear", speed=0.4, tide=(0.0, 1.0), current_period=100.0, current_phase=90.0)
    np.testing.assert_allclose(tidal.at(np.zeros((1, 2)), 50.0), [[-0.4, 0.0]], atol=1e-12)  # the tide turned


_AXIS = np.linspace(-1000.0, 1000.0, 21)


def _npz(tmp_path, name="f.npz", **a):
    base = {"x": _AXIS, "y": _AXIS, "u": np.full((21, 21), 0.2), "v": np.zeros((21, 21))}
    base.update(a)
    np.savez(tmp_path / name, **base)
    return name


def _land_at_centre(value):
    g = np.full((21, 21), value)
    g[10, 10] = np.nan
    return g


def test_grid_is_bilinear_in_space_and_linear_in_time():
    x, y, t = np.array([0.0, 1.0, 3.0]), np.array([0.0, 2.0]), np.array([0.0, 10.0])
    X, Y = np.meshgrid(x, y)
    u = np.stack([1 + 2 * X + 3 * Y + 0.5 * X * Y, 2 * (1 + 2 * X + 3 * Y + 0.5 * X * Y)])
    g = GridField.from_arrays({"x": x, "y": y, "t": t, "u": u, "v": -u})
    p = np.array([[0.3, 1.1], [2.5, 0.4]])
    exact = 1 + 2 * p[:, 0] + 3 * p[:, 1] + 0.5 * p[:, 0] * p[:, 1]
    np.testing.assert_allclose(g.at(p, 5.0)[:, 0], 1.5 * exact, rtol=1e-13)
    np.testing.assert_allclose(g.at(np.array([[9.0, 9.0]]), 0.0), [[0.0, 0.0]])  # outside: zero
    with pytest.raises(ValueError, match=r"outside the grid"):
        GridField.from_arrays({"x": x, "y": y, "u": u[0], "v": u[0]}, outside="error").at(np.array([[9.0, 0.0]]), 0.0)


def _scenario_with_field(tmp_path, **env):
    raw = _raw({"current_field": "f.npz", **env})
    raw["workspace"] = {"vertices": [[-500, -500], [500, -500], [500, 500], [-500, 500]]}
    return raw


def test_current_field_files_are_validated(tmp_path):
    src = str(tmp_path / "s.toml")
    _npz(tmp_path)
    sc = parse_scenario(_scenario_with_field(tmp_path), src)  # relative to the scenario file
    assert sc.environment.grid is not None and sc.environment.has_field
    cases = [
        (dict(x=_AXIS[[0, 2, 1, *range(3, 21)]]), r"environment.current_field.*f.npz: x is not strictly increasing"),
        (dict(u=np.full((3, 2), 0.2)), r"u has shape \(3, 2\), expected \(21, 21\)"),
        (dict(u=_land_at_centre(0.2), v=_land_at_centre(0.0)),
         r"environment.current_field.*f.npz: NaN \(land\) at \(0, 0\), inside the water"),
    ]
    for arrays, match in cases:
        _npz(tmp_path, **arrays)
        with pytest.raises(ScenarioError, match=match):
            parse_scenario(_scenario_with_field(tmp_path), src)
    # not covering the water: an error with outside = "error", a warning with "zero"
    _npz(tmp_path, x=np.linspace(-100.0, 100.0, 21))
    with pytest.raises(ScenarioError, match=r"environment.current_field.*does not cover the water"):
        parse_scenario(_scenario_with_field(tmp_path, outside="error"), src)
    with pytest.warns(ScenarioWarning, match="does not cover the water"):
        parse_scenario(_scenario_with_field(tmp_path), src)
    # faster than the Otter's top speed: a warning
    _npz(tmp_path, u=np.full((21, 21), 3.5))
    with pytest.warns(ScenarioWarning, match=r"3.50 m/s, faster than the Otter's top speed"):
        parse_scenario(_scenario_with_field(tmp_path), src)
    with pytest.raises(ScenarioError, match="environment.current_field.*no such file"):
        parse_scenario(_scenario_with_field(tmp_path, current_field="nope.npz"), src)
    with pytest.raises(ScenarioError, match="either kind"):
        parse_scenario(_scenario_with_field(tmp_path, kind="vortex"), src)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with pytest.raises(ScenarioError, match="environment.kind.*must be one of"):
            parse_scenario(_raw({"kind": "whirlpool"}), src)


@pytest.mark.physics
def test_holonomic_agents_ignore_current_fields_and_wind():
    raw = _raw({}, positions=((0.0, 0.0), (30.0, 10.0)), duration=5.0)
    raw["agents"] = {"positions": [[0.0, 0.0], [30.0, 10.0]], "radius": 1.0}
    still = World(parse_scenario(raw, "<test>"))
    raw["environment"] = {"kind": "vortex", "speed": 0.5, "radius": 20.0, "wind": [10.0, 0.0], "wind_gusts": 0.0026}
    windy = World(parse_scenario(raw, "<test>"))
    assert windy.field is None and windy.wind is None
    out = []
    for w in (still, windy):
        w.command(np.array([[0.5, 0.0], [0.0, -0.3]]))
        out.append(w.advance(5.0).qpos)
    np.testing.assert_array_equal(out[0], out[1])


@pytest.mark.physics
def test_gusty_runs_are_seeded():
    def track(seed):
        w = _world({"wind": [8.0, 0.0], "wind_gusts": 0.0026, "wind_seed": seed}, duration=20.0)
        return _coast(w, 20.0).qpos

    a, b, c = track(0), track(0), track(1)
    np.testing.assert_array_equal(a, b)
    assert np.abs(a - c).max() > 1e-3
