"""Run problems name the scenario file, the controller, the time and the agents; plug-in
mistakes are refused before the world is built; suspicious inputs warn on stderr."""
from __future__ import annotations

import pickle
import warnings

import numpy as np
import pytest

import maacc_mj.world as world_mod
from maacc_mj.cli import main as cli_main
from maacc_mj.controllers.base import ControllerError, ControllerNotFound, resolve_controller
from maacc_mj.errors import RunError
from maacc_mj.runner import run
from maacc_mj.scenario import load_scenario, parse_scenario
from maacc_mj.schema import ScenarioWarning


def square(**over) -> dict:
    raw = {"name": "square", "workspace": {"vertices": [[0, 0], [3, 0], [3, 3], [0, 3]]},
           "density": {"phi0": 0.05, "beta": [0.4, 0.5]},
           "agents": {"positions": [[0.5, 0.5], [1.0, 2.0], [2.0, 1.0], [2.5, 2.5]]},
           "targets": [{"path": "linear", "start": [2.2, 2.5], "velocity": [-0.01, -0.01]}],
           "sim": {"duration": 3.0}}
    for k, v in over.items():
        raw[k] = v
    return raw


@pytest.fixture()
def no_world(monkeypatch):
    def never(*a, **k):
        raise AssertionError("a World was built")

    monkeypatch.setattr(world_mod.World, "__init__", never)


def test_agents_that_meet_during_a_run_do_not_end_it(monkeypatch):
    """Issue 23: coincident generators (believed or true) never end a run; the partition
    separates them by the tie rule of maacc_mj.ties (this test asserted a RunError before)."""
    sc = parse_scenario(square(), "meet.toml")
    real = world_mod.World.positions
    calls = [0]

    def positions(self):
        p = real(self).copy()
        calls[0] += 1
        if self.time > 1.5:  # agents 1 and 3 end up on the same point
            p[3] = p[1]
        return p

    monkeypatch.setattr(world_mod.World, "positions", positions)
    r = run(sc, "lloyd", progress=False)
    m = r.metrics
    assert np.array_equal(m["positions"][2, 3], m["positions"][2, 1])   # recorded where they are
    assert np.isfinite(m["H_norm"]).all() and (m["masses"] > 0).all()


def test_cells_without_risk_are_named_not_blamed_on_the_controller():
    """φ0 = 0 and a narrow target in one corner: the far cells have no mass, hence no centroid."""
    raw = square(workspace={"vertices": [[0, 0], [16, 0], [16, 16], [0, 16]]},
                 density={"phi0": 0.0, "beta": [0.1, 0.1]},  # exp(-x²/2) = 0 beyond 3.9 m
                 agents={"positions": [[0.5, 0.5], [8, 8], [15, 15], [15, 1]]},
                 targets=[{"path": "static", "start": [0.3, 0.3]}])
    with pytest.raises(RunError) as info:
        run(parse_scenario(raw, "empty.toml"), "cortes", progress=False)
    e = info.value
    assert e.t == 0.0 and 0 not in e.agents and set(e.agents) <= {1, 2, 3} and e.agents
    assert "mass 0" in str(e) and "returned" not in str(e)


def test_a_density_that_vanishes_everywhere_during_the_run_is_named():
    raw = square(density={"phi0": 0.0, "beta": [0.05, 0.05]},
                 targets=[{"path": "static", "start": [80.0, 80.0]}])
    with pytest.warns(ScenarioWarning, match="outside the workspace"):
        sc = parse_scenario(raw, "gone.toml")
    with pytest.raises(RunError, match=r"gone.toml: run with controller 'cortes' at t = 0.000 s.*integrates to zero"):
        run(sc, "cortes", progress=False)


class WeirdCentroid:
    centroid = "weird"

    def reset(self, ctx):
        pass

    def act(self, obs):
        return np.zeros((obs.n_agents, 2))


def test_a_plugins_bad_centroid_kind_names_the_controller_before_any_physics(no_world):
    sc = parse_scenario(square(), "c.toml")
    with pytest.raises(ControllerError, match=r"'WeirdCentroid'.*centroid is 'weird'.*generalized, plain"):
        run(sc, WeirdCentroid(), progress=False)


@pytest.mark.parametrize("ref", [":Foo", "mod:", "a..b:C", "my pkg:X", ".rel:C", "a:b:c"])
def test_a_malformed_module_class_reference_is_named(ref):
    with pytest.raises(ControllerNotFound, match="is not a module:Class reference"):
        resolve_controller(ref)


def test_a_malformed_reference_on_the_command_line_is_one_line(capsys, tmp_path):
    assert cli_main(["run", "thesis_one_target_linear", "--controller", ":Foo", "--quiet",
                     "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("maacc-mj: error: controller ':Foo'") and len(err.splitlines()) == 1


def test_compare_refuses_an_unknown_controller_before_anything_runs(monkeypatch, tmp_path, capsys, no_world):
    for bad in ("cortes,no_such_controller", "cortes,:Foo"):
        assert cli_main(["compare", "thesis_one_target_linear", "--controllers", bad, "--quiet",
                         "--no-figures", "--out", str(tmp_path / "c")]) == 2
        assert "maacc-mj: error: controller" in capsys.readouterr().err
    assert cli_main(["compare", "thesis_one_target_linear", "--controllers", "cortes,lloyd", "--quiet",
                     "--no-figures", "--set", "controller.kp=-x", "--out", str(tmp_path / "c")]) == 2
    assert not (tmp_path / "c").exists()


def test_huge_phi0_is_a_scenario_error_not_the_controllers(capsys, tmp_path):
    assert cli_main(["run", "thesis_one_target_linear", "--set", "density.phi0=1e308", "--quiet",
                     "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "density.phi0" in err and "controller" not in err


def test_warnings_are_one_line_on_stderr(capsys, tmp_path):
    assert cli_main(["run", "thesis_one_target_linear", "--set", "targets.0.start=[60, 60]",
                     "--set", "sim.duration=1", "--quiet", "--no-figures", "--out", str(tmp_path / "o")]) == 0
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("maacc-mj: warning: thesis_one_target_linear: targets[0].start")


def test_a_trace_too_sparse_for_the_video_warns():
    from maacc_mj.render.video import RenderWarning, warn_trace_rate

    with pytest.warns(RenderWarning, match="single MuJoCo state"):
        warn_trace_rate(np.array([0.0]), 2.0)
    with pytest.warns(RenderWarning, match=r"0.2 Hz.*2 frames per simulated second"):
        warn_trace_rate(np.arange(0.0, 30.0, 5.0), 2.0)
    with warnings.catch_warnings():
        warnings.simplefilter("error", RenderWarning)
        warn_trace_rate(np.arange(0.0, 30.0, 0.1), 2.0)


def test_run_errors_cross_process_boundaries():
    e = RunError("f.toml", "lloyd", 2.5, "agents meet", agents=(1, 3))
    back = pickle.loads(pickle.dumps(e))
    assert type(back) is RunError and str(back) == str(e) and back.agents == (1, 3) and back.t == 2.5


def test_a_negative_seed_from_python_is_refused(no_world):
    from maacc_mj.scenario import ScenarioError

    with pytest.raises(ScenarioError, match="non-negative"):
        run(load_scenario("thesis_one_target_linear"), seed=-4, progress=False)


def test_the_run_time_limit_covers_the_effects_reference_run(monkeypatch):
    """The reference run (the same law with effects off, for the coverage loss) is part of the
    run: it shares the run's wall-time budget, so a run whose reference would overrun it stops
    with RunTimeout instead of finishing late."""
    import time

    from maacc_mj.guards import RunTimeout
    from maacc_mj.runner import run
    from maacc_mj.scenario import load_scenario

    monkeypatch.setenv("MAACC_TEST_SLOW", "0.2")
    sc = load_scenario("static_density", {"sim.duration": 5.0, "execution.mode": "distributed"})
    t0 = time.monotonic()
    with pytest.raises(RunTimeout):  # 6 acts of 0.2 s each, twice (run and reference) > 1.8 s
        run(sc, "tests.sweep_plugins:Slow", progress=False, run_timeout=1.8)
    assert time.monotonic() - t0 < 2.3
