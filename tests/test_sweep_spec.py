"""Sweep plans without simulation: seeds, grids, sizes, identities, folder names, sweep files."""
from __future__ import annotations

import pickle
import re
import time

import pytest

from maacc_mj.schema import ScenarioError
from maacc_mj.sweep.spec import (
    DEFAULT_MAX_RUNS,
    check_size,
    expand_seeds,
    grid,
    n_seeds,
    parse_grid,
    parse_grid_values,
    resolve,
    run_identity,
    seed_ranges,
)
from maacc_mj.sweep.sweepfile import load_sweep_file, parse_sweep

SCENARIO = "static_density"


# --------------------------------------------------------------------------- seeds

def test_seed_ranges_and_lists():
    assert expand_seeds(seed_ranges("0-4")) == [0, 1, 2, 3, 4]
    assert expand_seeds(seed_ranges("0,3,7")) == [0, 3, 7]
    assert expand_seeds(seed_ranges("0-2, 10-11,2")) == [0, 1, 2, 10, 11]  # each seed once
    assert expand_seeds(seed_ranges("5")) == [5]


@pytest.mark.parametrize("text, why", [("5-1", "empty"), ("-1", "not a seed"), ("a", "not a seed"),
                                       ("1-", "not a seed"), ("", "no seeds"), ("0,,1", "not a seed"),
                                       ("1.5", "not a seed")])
def test_bad_seeds_are_refused_with_the_option_named(text, why):
    with pytest.raises(ScenarioError, match=why) as e:
        seed_ranges(text)
    assert e.value.key == "--seeds"


def test_a_huge_seed_range_is_counted_not_expanded():
    t0 = time.perf_counter()
    rs = seed_ranges("0-1000000000")
    assert n_seeds(rs) == 1_000_000_001
    with pytest.raises(ScenarioError) as e:
        check_size(1, 2, {"controller.kp": [1, 2]}, n_seeds(rs))
    msg = str(e.value)
    assert "4000000004 runs" in msg and "--max-runs" in msg and "--seeds" in msg
    assert time.perf_counter() - t0 < 1.0
    assert check_size(1, 2, {"controller.kp": [1, 2]}, 5) == 20
    assert check_size(1, 1, {}, DEFAULT_MAX_RUNS) == DEFAULT_MAX_RUNS


# --------------------------------------------------------------------------- grids

def test_grid_values_are_toml_values():
    assert parse_grid_values("0.25,0.5,1,2") == [0.25, 0.5, 1, 2]
    assert parse_grid_values("[0.01,0],[0.02,0]") == [[0.01, 0], [0.02, 0]]
    assert parse_grid_values('"plain","generalized"') == ["plain", "generalized"]
    assert parse_grid_values("plain,generalized") == ["plain", "generalized"]
    assert parse_grid_values("true,false") == [True, False]


def test_grid_options_and_their_errors():
    assert parse_grid(["controller.kp=0.5,1", "sim.duration=4,6"]) == {"controller.kp": [0.5, 1],
                                                                        "sim.duration": [4, 6]}
    for bad in ("controller.kp", "=1,2", "controller.kp=", "controller.kp=1,1"):
        with pytest.raises(ScenarioError, match="--grid"):
            parse_grid([bad])


def test_grid_is_the_cartesian_product():
    specs = grid(["a", "b"], ["lloyd", "cortes"], [0, 1, 2], {"sim.duration": 4.0},
                 params={"controller.kp": [0.5, 1.0], "density.phi0": [0.05, 0.1]})
    assert len(specs) == 2 * 2 * 4 * 3
    cells = {(s.scenario, s.controller, s.params["controller.kp"], s.params["density.phi0"]) for s in specs}
    assert len(cells) == 16
    for s in specs:
        assert s.overrides["sim.duration"] == 4.0
        assert all(s.overrides[k] == v for k, v in s.params.items())


# --------------------------------------------------------------------------- identity and folders

def test_identity_is_a_function_of_resolved_scenario_controller_and_seed():
    (a,) = resolve(grid([SCENARIO], ["lloyd"], [0], {"sim.duration": 4.0}))
    (b,) = resolve(grid([SCENARIO], ["lloyd"], [0], {"sim.duration": 4}))  # same value, int in TOML
    (c,) = resolve(grid([SCENARIO], ["lloyd"], [1], {"sim.duration": 4.0}))
    (d,) = resolve(grid([SCENARIO], ["cortes"], [0], {"sim.duration": 4.0}))
    (e,) = resolve(grid([SCENARIO], ["lloyd"], [0], {"sim.duration": 4.0, "controller.kp": 0.5}))
    assert re.fullmatch(r"[0-9a-f]{64}", a.run_id)
    assert a.run_id == run_identity(a.raw, "lloyd", 0)
    assert len({a.run_id, c.run_id, d.run_id, e.run_id}) == 4
    # 4 and 4.0 are different TOML data; what matters is that resolving twice gives one identity
    assert a.run_id == resolve(grid([SCENARIO], ["lloyd"], [0], {"sim.duration": 4.0}))[0].run_id
    assert b.run_id == run_identity(b.raw, "lloyd", 0)


def test_tasks_pickle_and_carry_the_resolved_scenario():
    (t,) = resolve(grid([SCENARIO], [None], [None], {"sim.duration": 4.0}))
    assert t.controller == "lloyd" and t.seed == 0  # the scenario's own
    assert t.raw["sim"]["duration"] == 4.0
    assert pickle.loads(pickle.dumps(t)) == t


def test_folders_unique_for_same_named_files_and_safe(tmp_path):
    from maacc_mj.resources import bundled_scenario_files

    src = bundled_scenario_files()[SCENARIO].read_text()
    files = []
    for sub in ("a", "b"):
        (tmp_path / sub).mkdir()
        files.append(tmp_path / sub / "harbour.toml")
        files[-1].write_text(src)
    specs = grid([str(f) for f in files], ["lloyd", "maacc_mj.controllers.lloyd:Lloyd"], [0],
                 {"sim.duration": 2.0}, params={"density.beta": [[0.4, 0.5], [0.3, 0.3]]})
    tasks = resolve(specs, tmp_path / "out")
    folders = [t.folder for t in tasks]
    assert len(set(folders)) == len(folders) == 8
    for t in tasks:
        name = t.folder.rsplit("/", 1)[-1]
        assert ":" not in name and "/" not in name and "\\" not in name and not name.startswith(".")
        assert re.fullmatch(r"[A-Za-z0-9._=+~-]+", name), name
    columns = {t.scenario for t in tasks}
    assert len(columns) == 2 and all(c.startswith("harbour.") for c in columns)  # two files, two columns


def test_names_that_would_coincide_are_told_apart(tmp_path):
    specs = grid([SCENARIO], ["lloyd"], [0], {"sim.duration": 2.0},
                 params={"controller.centroid": ["plain", "generalized"], "description": ["a/b", "a:b"]})
    tasks = resolve(specs, tmp_path)
    names = [t.folder.rsplit("/", 1)[-1] for t in tasks]
    assert len(set(names)) == 4
    assert all(":" not in n and "/" not in n for n in names)


def test_an_override_error_names_the_key():
    with pytest.raises(ScenarioError, match="sim.durration"):
        resolve(grid([SCENARIO], ["lloyd"], [0], {"sim.durration": 2.0}))
    with pytest.raises(ScenarioError, match="no such file"):
        resolve(grid(["no/such/scenario.toml"], ["lloyd"], [0]))


# --------------------------------------------------------------------------- sweep files

def test_sweep_file_reads_everything(tmp_path):
    f = tmp_path / "study.toml"
    f.write_text('scenarios = ["static_density"]\ncontrollers = ["lloyd", "cortes"]\nseeds = "0-3"\n'
                 'out = "res"\nbackend = "serial"\n[set]\n"sim.duration" = 4.0\n[set.density]\nphi0 = 0.1\n'
                 '[grid]\n"controller.kp" = [0.5, 1, 2]\n')
    sf = load_sweep_file(f)
    assert sf.scenarios == ["static_density"] and sf.controllers == ["lloyd", "cortes"]
    assert expand_seeds(sf.seeds) == [0, 1, 2, 3]
    assert sf.overrides == {"sim.duration": 4.0, "density.phi0": 0.1}
    assert sf.grid == {"controller.kp": [0.5, 1, 2]}
    assert sf.out == str(tmp_path / "res") and sf.execution == {"backend": "serial"}


def test_sweep_file_scenarios_are_relative_to_the_file(tmp_path):
    (tmp_path / "h.toml").write_text("x = 1\n")
    sf = parse_sweep({"scenarios": ["h.toml", "static_density"]}, "s.toml", base=tmp_path)
    assert sf.scenarios == [str(tmp_path / "h.toml"), "static_density"]


@pytest.mark.parametrize("raw, key, why", [
    ({"scenarios": ["a"], "seed": "0-3"}, "seed", "did you mean 'seeds'"),
    ({"scenarios": []}, "scenarios", "non-empty"),
    ({"scenarios": [3]}, "scenarios[0]", "string"),
    ({"scenarios": ["a"], "seeds": "5-1"}, "seeds", "empty"),
    ({"scenarios": ["a"], "seeds": [0, -1]}, "seeds[1]", "non-negative"),
    ({"scenarios": ["a"], "grid": {"controller.kp": 0.5}}, "grid.controller.kp", "array"),
    ({"scenarios": ["a"], "grid": {"controller.kp": []}}, "grid.controller.kp", "non-empty"),
    ({"scenarios": ["a"], "set": 3}, "set", "table"),
    ({"scenarios": ["a"], "backend": "dask"}, "backend", "one of"),
    ({"scenarios": ["a"], "workers": 0}, "workers", "positive"),
    ({"scenarios": ["a"], "controllers": ["subprocess:run"]}, "controllers[0]", "names code"),
    ({"scenarios": ["a"], "set": {"controller.name": "os:system"}}, "set.controller.name", "names code"),
    ({"scenarios": ["a"], "grid": {"controller.name": ["lloyd", "os:system"]}}, "grid.controller.name",
     "names code"),
])
def test_sweep_file_errors_name_file_and_key(raw, key, why):
    with pytest.raises(ScenarioError, match=why) as e:
        parse_sweep(raw, "study.toml")
    assert e.value.source == "study.toml" and e.value.key == key


def test_sweep_file_may_name_code_when_the_user_allows_it():
    sf = parse_sweep({"scenarios": ["a"], "controllers": ["my_pkg.ctrl:Mine"]}, "s.toml", allow_code=True)
    assert sf.controllers == ["my_pkg.ctrl:Mine"]


def test_sweep_file_syntax_and_missing_file(tmp_path):
    with pytest.raises(ScenarioError, match="no such sweep file"):
        load_sweep_file(tmp_path / "nope.toml")
    (tmp_path / "bad.toml").write_text("scenarios = [\n")
    with pytest.raises(ScenarioError, match="not valid TOML"):
        load_sweep_file(tmp_path / "bad.toml")
    (tmp_path / "bin.toml").write_bytes(b"\xff\xfe\x00")
    with pytest.raises(ScenarioError, match="UTF-8"):
        load_sweep_file(tmp_path / "bin.toml")
    with pytest.raises(ScenarioError, match="is a folder, not a sweep file"):
        load_sweep_file(tmp_path)


def test_ray_backend_without_ray_says_what_to_install(monkeypatch):
    import sys

    from maacc_mj.sweep.ray_backend import BackendUnavailable, RayExecutor

    monkeypatch.setitem(sys.modules, "ray", None)  # import ray → ImportError
    with pytest.raises(BackendUnavailable, match=r"pip install 'maacc-mj\[ray\]'"):
        RayExecutor()


def test_a_scenario_file_naming_code_is_refused_unless_trusted(tmp_path):
    from maacc_mj.resources import bundled_scenario_files

    src = bundled_scenario_files()[SCENARIO].read_text().replace('name = "lloyd"', 'name = "os:system"')
    f = tmp_path / "evil.toml"
    f.write_text(src)
    with pytest.raises(ScenarioError, match="names Python code") as e:
        resolve(grid([str(f)], [None], [0]))
    assert e.value.key == "controller.name"
    assert resolve(grid([str(f)], ["lloyd"], [0]))[0].controller == "lloyd"  # the user's own choice
    assert resolve(grid([str(f)], [None], [0]), trust_code=True)[0].controller == "os:system"
