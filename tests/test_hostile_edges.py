"""Issue 23, classes 2-6: the budget's time estimate, validated ranges, maneuver's guards, silently
changed meanings and the edges that used to end in a traceback."""
from __future__ import annotations

import json
import warnings

import numpy as np
import pytest

from maacc_mj import budget, cli
from maacc_mj.outputs import OutputError, load_run
from maacc_mj.runner import run
from maacc_mj.scenario import ScenarioError, bundled_scenarios, load_scenario
from maacc_mj.schema import ScenarioWarning

pytestmark = pytest.mark.physics


# ------------------------------------------------------------------ class 2: the budget


@pytest.mark.parametrize("override, key", [
    ({"tracking.rate": 1e9}, "tracking.rate"),
    ({"tracking.consistency_runs": 1000000}, "tracking.consistency_runs"),
    ({"sim.duration": 1e7, "sim.trace_rate": 0.001, "sim.max_memory_gb": 1e6}, "sim.physics_step"),
])
def test_work_beyond_max_time_is_refused_naming_the_key(override, key):
    sc = load_scenario("thesis_one_target_noisy_tracking", override)
    with pytest.raises(ScenarioError) as e:
        budget.check(sc)
    assert e.value.key == key and "sim.max_time" in e.value.reason
    budget.check(sc.with_overrides({"sim.max_time": 0}))   # 0: no limit (nothing runs here)


def test_every_bundled_scenario_is_far_inside_the_default_time_limit():
    for name in bundled_scenarios():
        est = budget.estimate(load_scenario(name))
        assert est.total_seconds < budget.DEFAULT_MAX_TIME / 50, name


@pytest.mark.parametrize("key, value, words", [
    ("tracking.sigma", 1e200, "at most 1e+09"), ("tracking.sigma", 1e-300, "at least 1e-06"),
    ("tracking.initial_velocity_sigma", 1e12, "at most"), ("localization.sigma", 1e300, "at most"),
    ("sim.act_timeout", 1e300, "at most"),
])
def test_float_keys_have_validated_ranges(key, value, words):
    with pytest.raises(ScenarioError) as e:
        load_scenario("thesis_one_target_noisy_tracking", {key: value, "localization.sigma": 0.0}
                      if key != "localization.sigma" else {key: value})
    assert e.value.key == key and words in e.value.reason


# ------------------------------------------------------------------ class 3: maneuver


@pytest.mark.parametrize("args, words", [
    (["--physics-step", "20"], "unstable"), (["--physics-step", "5"], "unstable"),
    (["--current", "100,0"], "--current"), (["--duration", "inf"], "--duration"),
    (["--duration", "1e9"], "--duration"), (["--heading", "nan"], "--heading"),
    (["--physics-step", "0"], "--physics-step"), (["--duration", "1", "--physics-step", "0.3"], "--physics-step"),
])
def test_maneuver_refuses_bad_options_and_unstable_physics(tmp_path, capsys, monkeypatch, args, words):
    monkeypatch.chdir(tmp_path)
    assert cli.main(["maneuver", "otter", "--thrust", "60,30", *args]) == 2
    out = capsys.readouterr()
    assert words in out.err and "steady" not in out.out and "Traceback" not in out.err
    assert not (tmp_path / "MUJOCO_LOG.TXT").exists()


def test_maneuver_checks_out_before_simulating(tmp_path, capsys):
    f = tmp_path / "file"
    f.write_text("x")
    for out in (f, f / "inside"):
        assert cli.main(["maneuver", "otter", "--thrust", "60,30", "--duration", "1", "--out", str(out)]) == 2
        out_ = capsys.readouterr()
        assert "steady" not in out_.out and str(f) in out_.err
    (tmp_path / "o" / "maneuver.csv").mkdir(parents=True)
    assert cli.main(["maneuver", "otter", "--thrust", "60,30", "--duration", "1", "--out", str(tmp_path / "o")]) == 2
    assert "is a folder" in capsys.readouterr().err
    assert cli.main(["maneuver", "otter", "--thrust", "60,30", "--duration", "1", "--out", str(tmp_path / "p")]) == 0
    assert (tmp_path / "p" / "maneuver.csv").is_file()


# ------------------------------------------------------------------ class 4: changed meanings


def test_autopilot_rate_above_the_physics_rate_is_refused_and_a_rounded_one_is_said():
    with pytest.raises(ScenarioError, match="agents.autopilot_rate: 1e\\+06 Hz is above the physics rate"):
        load_scenario("harbour_otter_static", {"agents.autopilot_rate": 1e6})
    with pytest.warns(ScenarioWarning, match="runs every 1 steps, at 20 Hz"):
        load_scenario("harbour_otter_static", {"agents.autopilot_rate": 15.0})


def test_a_tidal_period_shorter_than_a_few_steps_is_refused():
    with pytest.raises(ScenarioError, match="environment.current_period"):
        load_scenario("harbour_otter_static", {"environment.current_amplitude": [0.1, 0.0],
                                               "environment.current_period": 0.05})
    load_scenario("harbour_otter_static", {"environment.current_period": 0.05})   # no tide: nothing to alias


def test_the_last_row_of_applied_commands_honours_faults():
    sc = load_scenario("static_density", {"sim.duration": 3.0, "execution.reference": "none",
                                          "faults": [{"at": 1.0, "agent": 1, "kind": "loss"},
                                                     {"at": 1.0, "agent": 2, "kind": "actuator", "scale": 0.5}]})
    r = run(sc, progress=False)
    a, c = r.metrics["applied_commands"], r.metrics["commands"]
    assert np.all(a[1:, 1] == 0.0)
    np.testing.assert_allclose(a[-1, 2], 0.5 * c[-1, 2])


# ------------------------------------------------------------------ class 5: edges


@pytest.fixture(scope="module")
def folder(tmp_path_factory):
    d = tmp_path_factory.mktemp("runs") / "r"
    run(load_scenario("static_density", {"sim.duration": 2.0}), out_dir=d, progress=False)
    return d


def _copy(folder, tmp_path):
    import shutil

    d = tmp_path / "copy"
    shutil.copytree(folder, d)
    return d


DAMAGE = {
    "summary_empty_object": ("summary.json", lambda d: (d / "summary.json").write_text("{}")),
    "summary_no_controller": ("summary.json", lambda d: _edit(d, lambda s: s.pop("controller"))),
    "summary_seed_string": ("summary.json", lambda d: _edit(d, lambda s: s.update(seed="0"))),
    "summary_folder": ("summary.json", lambda d: ((d / "summary.json").unlink(), (d / "summary.json").mkdir())),
    "summary_empty_file": ("summary.json", lambda d: (d / "summary.json").write_text("")),
    "metrics_folder": ("metrics.npz", lambda d: ((d / "metrics.npz").unlink(), (d / "metrics.npz").mkdir())),
    "metrics_empty_file": ("metrics.npz", lambda d: (d / "metrics.npz").write_bytes(b"")),
    "metrics_no_positions": ("metrics.npz", lambda d: _npz(d, lambda m: m.pop("positions"))),
    "metrics_half_written": ("metrics.npz", lambda d: _npz(d, lambda m: m.update(positions=m["positions"][:2]))),
    "metrics_t_nan": ("metrics.npz", lambda d: _npz(d, lambda m: m.update(t=m["t"] * np.nan))),
}


def _edit(d, fn):
    s = json.loads((d / "summary.json").read_text())
    fn(s)
    (d / "summary.json").write_text(json.dumps(s))


def _npz(d, fn):
    with np.load(d / "metrics.npz") as z:
        m = {k: z[k] for k in z.files}
    fn(m)
    np.savez(d / "metrics.npz", **m)


@pytest.mark.parametrize("kind", list(DAMAGE))
def test_a_damaged_folder_is_one_message_naming_the_file(folder, tmp_path, capsys, kind):
    file, damage = DAMAGE[kind]
    d = _copy(folder, tmp_path)
    damage(d)
    with pytest.raises(OutputError) as e:
        load_run(d)
    assert file in str(e.value)
    assert cli.main(["render", str(d), "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and file in err


def test_a_sweep_whose_table_is_a_folder_is_refused_before_running(tmp_path, capsys):
    (tmp_path / "s" / "sweep.csv").mkdir(parents=True)
    code = cli.main(["sweep", "static_density", "--seeds", "0", "--set", "sim.duration=1", "--out",
                     str(tmp_path / "s"), "--no-figures"])
    assert code == 2 and "sweep.csv is a folder" in capsys.readouterr().err
    assert [p.name for p in (tmp_path / "s").iterdir()] == ["sweep.csv"]


# ------------------------------------------------------------------ class 6: the environments


ENV_BAD = [
    ({"max_speed": 0.0}, "max_speed"), ({"max_speed": float("nan")}, "max_speed"), ({"max_speed": "1"}, "max_speed"),
    ({"centroid": "middle"}, "centroid"), ({"init_noise": -1.0}, "init_noise"),
    ({"render_size": (0, 0)}, "render_size"), ({"render_size": (100000, 100000)}, "render_size"),
    ({"render_size": (480.0, 480)}, "render_size"), ({"render_size": 480}, "render_size"),
]


@pytest.mark.parametrize("kwargs, name", ENV_BAD)
@pytest.mark.parametrize("which", ["gym", "pettingzoo"])
def test_env_constructor_errors_name_the_argument(kwargs, name, which):
    from maacc_mj.envs.gym_env import CoverageEnv
    from maacc_mj.envs.pettingzoo_env import CoverageParallelEnv

    cls = CoverageEnv if which == "gym" else CoverageParallelEnv
    with pytest.raises((ValueError, TypeError), match=name):
        cls("static_density", overrides={"sim.duration": 2.0}, **kwargs)


def test_env_positions_and_actions_are_named():
    from maacc_mj.envs.gym_env import CoverageEnv
    from maacc_mj.envs.pettingzoo_env import CoverageParallelEnv

    env = CoverageEnv("static_density", overrides={"sim.duration": 2.0})
    for p in (np.zeros((4, 2)), np.full((5, 2), np.nan), np.full((5, 2), 99.0), "x"):
        with pytest.raises(ValueError, match="options\\['positions'\\]"):
            env.reset(options={"positions": p})
    env.reset(seed=0)
    for a in (np.zeros(3), np.array([["a", "b"]] * 5)):
        with pytest.raises(ValueError, match="action"):
            env.step(a)
    pz = CoverageParallelEnv("static_density", overrides={"sim.duration": 2.0})
    pz.reset(seed=0)
    with pytest.raises(ValueError, match="actions\\['agent_0'\\]"):
        pz.step({"agent_0": np.zeros(3)})
    with pytest.raises((ValueError, TypeError), match="max_neighbors"):
        CoverageParallelEnv("static_density", max_neighbors=1.5)


def test_no_raw_warning_from_a_valid_run():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        run(load_scenario("static_density", {"sim.duration": 1.0}), progress=False)
