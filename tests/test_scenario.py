"""Scenario files: every kind of bad input is refused before anything runs, naming the key."""
from __future__ import annotations

import copy
import math
from pathlib import Path

import numpy as np
import pytest

from maacc_mj.scenario import (
    ScenarioError,
    bundled_scenarios,
    load_scenario,
    parse_scenario,
    parse_value,
)

ROOT = Path(__file__).resolve().parents[1]
BASE_FILE = ROOT / "scenarios" / "thesis_one_target_linear.toml"



def bad(raw: dict, key_fragment: str, reason_fragment: str = "") -> ScenarioError:
    with pytest.raises(ScenarioError) as info:
        parse_scenario(raw, "bad.toml")
    msg = str(info.value)
    assert msg.startswith("bad.toml: "), msg
    assert key_fragment in info.value.key, (info.value.key, msg)
    assert reason_fragment in msg, msg
    return info.value


def test_every_bundled_scenario_loads():
    names = set(bundled_scenarios())
    assert {"thesis_one_target_linear", "thesis_three_targets_linear",
            "thesis_one_target_oscillating", "static_density"} <= names
    for name, path in bundled_scenarios().items():
        sc = load_scenario(path)
        n = {"harbour_1000": 1000, "harbour_otter_piers": 6, "harbour_otter_piers_tide": 6}.get(name, 5)
        assert sc.agents.n == n, name
        assert sc.sim.substeps * sc.sim.physics_step == pytest.approx(sc.sim.control_period)


def test_thesis_parameters(raw):
    sc = parse_scenario(raw, "x.toml")
    assert sc.workspace.area == pytest.approx(7.86125)
    assert sc.density.phi0 == 0.05 and sc.density.beta == (0.4, 0.5)
    assert sc.sensing.mu == 1.0 and sc.sensing.lam == 0.5
    assert sc.sim.duration == 150.0 and sc.sim.control_period == 1.0
    speed = np.linalg.norm(sc.targets[0].path.velocity)
    assert speed == pytest.approx(0.01, rel=1e-5)


def test_scenario_is_immutable(raw):
    sc = parse_scenario(raw, "x.toml")
    from dataclasses import FrozenInstanceError

    with pytest.raises(FrozenInstanceError):
        sc.sim.duration = 3.0  # type: ignore[misc]
    with pytest.raises(TypeError):
        sc.controller.params["kp"] = 3.0  # type: ignore[index]


def test_overrides_are_revalidated(raw):
    sc = parse_scenario(raw, "x.toml").with_overrides({"controller.kp": 0.5, "sim.duration": 30.0})
    assert sc.controller.params["kp"] == 0.5 and sc.sim.duration == 30.0
    with pytest.raises(ScenarioError, match="sim.duration"):
        load_scenario(BASE_FILE, {"sim.duration": -1.0})


def test_parse_value():
    assert parse_value("0.5") == 0.5 and parse_value("true") is True
    assert parse_value("[1, 2]") == [1, 2] and parse_value("cortes") == "cortes"


def test_unknown_and_misspelt_keys(raw):
    raw["sim"]["durration"] = 3.0
    e = bad(raw, "sim.durration", "unknown key")
    assert "did you mean 'duration'" in str(e)


def test_unknown_top_level_section(raw):
    raw["simulation"] = {}
    bad(raw, "simulation", "unknown key")


def test_wrong_types(raw):
    raw["sim"]["duration"] = "long"
    bad(raw, "sim.duration", "must be a number")


def test_bool_is_not_a_number(raw):
    raw["density"]["phi0"] = True
    bad(raw, "density.phi0", "must be a number")


def test_a_non_convex_polygon_is_non_convex_water(raw):  # issue 19 (it was an error before)
    from maacc_mj.harbour import is_harbour

    raw["workspace"]["vertices"] = [[0, 0], [2, 0], [1, 0.2], [2, 2], [0, 2]]
    raw["agents"]["positions"] = [[0.5, 0.1]]
    raw["targets"] = []
    assert is_harbour(parse_scenario(raw, "x.toml").workspace)


@pytest.mark.parametrize("verts, reason", [
    ([[0, 0], [2, 2], [2, 0], [0, 2]], ""),  # self-intersecting bow-tie
    ([[0, 0], [1, 0]], "at least 3"),
])
def test_bad_polygons(raw, verts, reason):
    raw["workspace"]["vertices"] = verts
    raw["agents"]["positions"] = [[0.5, 0.1]]
    bad(raw, "workspace.vertices", reason)


def test_clockwise_polygon_is_reoriented(raw):
    raw["workspace"]["vertices"] = raw["workspace"]["vertices"][::-1]
    sc = parse_scenario(raw, "x.toml")
    v = np.asarray(sc.workspace.vertices)
    signed = 0.5 * np.sum(v[:, 0] * np.roll(v[:, 1], -1) - np.roll(v[:, 0], -1) * v[:, 1])
    assert signed == pytest.approx(7.86125)


def test_agent_outside_polygon(raw):
    raw["agents"]["positions"][2] = [2.9, 2.9]
    bad(raw, "agents.positions[2]", "outside")


def test_two_agents_at_the_same_point(raw):
    raw["agents"]["positions"][3] = list(raw["agents"]["positions"][1])
    bad(raw, "agents.positions", "same point")


@pytest.mark.parametrize("section, key, value", [
    ("density", "beta", [0.4, 0.0]),
    ("density", "beta", [-0.4, 0.5]),
    ("sensing", "mu", 0.0),
    ("sensing", "lambda", -0.5),
    ("agents", "mass", 0.0),
    ("agents", "kv", -1.0),
    ("sim", "duration", 0.0),
    ("sim", "physics_step", -0.005),
    ("sim", "control_period", 0.0),
])
def test_non_positive_parameters(raw, section, key, value):
    raw[section][key] = value
    bad(raw, f"{section}.{key}", "positive")


def test_control_period_not_a_whole_number_of_steps(raw):
    raw["sim"]["control_period"] = 1.0
    raw["sim"]["physics_step"] = 0.003
    bad(raw, "sim.control_period", "whole number of physics steps")


def test_unknown_target_path(raw):
    raw["targets"][0]["path"] = "spiral"
    bad(raw, "targets[0].path", "unknown path kind")


def test_target_key_of_another_path_kind(raw):
    raw["targets"][0]["amplitude"] = 0.2  # only for oscillating paths
    bad(raw, "targets[0].amplitude", "unknown key")


@pytest.mark.parametrize("where", ["nan", "inf"])
def test_nan_and_infinite_numbers(raw, where):
    raw["density"]["phi0"] = float(where)
    bad(raw, "density.phi0", "finite")


def test_nan_in_a_point(raw):
    raw["agents"]["positions"][0] = [math.nan, 1.0]
    bad(raw, "agents.positions[0]", "finite")


def test_missing_required_section(raw):
    del raw["sim"]
    bad(raw, "sim", "required")


def test_syntax_error_names_the_file(tmp_path):
    p = tmp_path / "broken.toml"
    p.write_text("name = \n")
    with pytest.raises(ScenarioError, match="broken.toml.*not valid TOML"):
        load_scenario(p)


def test_missing_file():
    with pytest.raises(ScenarioError, match="no such file"):
        load_scenario("/nonexistent/x.toml")


def test_bundled_name_resolves():
    assert load_scenario("thesis-one-target-linear").name == "thesis-one-target-linear"


def test_bad_override_path(raw):
    with pytest.raises(ScenarioError, match="targets.5"):
        load_scenario(BASE_FILE, {"targets.5.start": [1.0, 1.0]})


def test_raw_is_not_shared(raw):
    original = copy.deepcopy(raw)
    sc = parse_scenario(raw, "x.toml")
    raw["sim"]["duration"] = 1.0
    assert sc.sim.duration == original["sim"]["duration"]


def test_partition_rtol_key():
    """[sim] partition_rtol: default the partition's DEFAULT_RTOL, validated against RTOL_RANGE."""
    from maacc_mj.partition import DEFAULT_RTOL

    assert load_scenario("thesis_one_target_linear").sim.partition_rtol == DEFAULT_RTOL
    assert load_scenario("thesis_one_target_linear", {"sim.partition_rtol": 1e-9}).sim.partition_rtol == 1e-9
    for bad in (1e-20, 0.5, -1.0):
        with pytest.raises(ScenarioError) as info:
            load_scenario("thesis_one_target_linear", {"sim.partition_rtol": bad})
        assert info.value.key == "sim.partition_rtol"


def test_every_partition_of_a_run_uses_its_rtol(monkeypatch):
    """ClosedLoop.partition is the one call: observe() and coverage() pass [sim] partition_rtol."""
    import maacc_mj.loop as loop_mod
    from maacc_mj.loop import ClosedLoop

    seen = []
    real = loop_mod.compute_coverage

    def spy(*a, **kw):
        seen.append(kw.get("rtol"))
        return real(*a, **kw)

    monkeypatch.setattr(loop_mod, "compute_coverage", spy)
    loop = ClosedLoop(load_scenario("static_density", {"sim.partition_rtol": 3e-8}))
    loop.reset()
    loop.coverage(loop.world.positions(), 0.0)
    assert seen and set(seen) == {3e-8}
