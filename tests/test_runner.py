"""The closed loop and its result files (real MuJoCo, short runs)."""
from __future__ import annotations

import json

import numpy as np
import pytest

from maacc_mj.controllers.base import BaseController, ControllerError
from maacc_mj.outputs import load_run
from maacc_mj.runner import run
from maacc_mj.scenario import ScenarioError, load_scenario

pytestmark = pytest.mark.physics


@pytest.fixture(scope="module")
def short():
    return load_scenario("thesis_one_target_linear", {"sim.duration": 10.0})


@pytest.fixture(scope="module")
def result(short, tmp_path_factory):
    return run(short, out_dir=tmp_path_factory.mktemp("run") / "r", progress=False)


def test_result_folder_has_every_file(result):
    out = result.out_dir
    for name in ("summary.json", "metrics.npz", "agents.md", "agents.csv"):
        assert (out / name).stat().st_size > 0, name
    summary, metrics = load_run(out)
    for key in ("scenario", "controller", "parameters", "seed", "versions", "team_energy",
                "agent_energy", "final_positions", "final_max_error", "H_norm_final",
                "time_to_threshold", "settling_time", "error_threshold"):
        assert key in summary, key
    for key in ("t", "positions", "commands", "centroids", "H", "H_norm", "value_V", "cost_J"):
        assert key in metrics, key
    assert summary["controller"] == "cortes" and summary["parameters"]["kp"] == 1.0
    assert not list(out.glob(".*.tmp"))


def test_energy_is_the_zero_order_hold_sum(result):
    m, s = result.metrics, result.summary
    u = m["applied_commands"][:-1]
    np.testing.assert_allclose(s["agent_energy"], (u ** 2).sum(-1).sum(0) * 1.0)
    assert s["team_energy"] == pytest.approx(sum(s["agent_energy"]))
    np.testing.assert_allclose(m["energy_cumulative"][-1], s["agent_energy"])


def test_physical_energy_is_recorded_cumulatively(result):
    m, s = result.metrics, result.summary
    np.testing.assert_allclose(m["physical_work"][-1], s["physical_work"])
    np.testing.assert_allclose(m["physical_force_sq"][-1], s["physical_force_sq"])
    assert np.all(np.diff(m["physical_work"], axis=0) >= 0) and np.all(m["physical_work"][0] == 0)


def test_value_and_cost_are_tail_and_head_sums(result):
    m = result.metrics
    c = m["running_cost"]
    np.testing.assert_allclose(m["cost_J"][3], c[:4].sum(0))
    np.testing.assert_allclose(m["value_V"][3], c[3:].sum(0))
    e, u = m["errors"][2], m["applied_commands"][2]
    np.testing.assert_allclose(c[2], (e ** 2).sum(-1) + (u ** 2).sum(-1))


def test_recorded_positions_are_the_simulated_ones(result, short):
    m = result.metrics
    np.testing.assert_allclose(m["positions"][0], short.agents.positions)
    # the 10 Hz trace ends where the last control row is
    assert m["trace_t"][-1] == pytest.approx(short.sim.duration)
    world = result.world
    np.testing.assert_allclose(world.index.positions(m["trace_qpos"][-1]), m["positions"][-1])


def test_cortes_commands_follow_the_law(result):
    m = result.metrics
    # u = ∂t c + (kp + ṁ/m) e: at t = 0 the agents are at rest, so the command must be
    # dominated by kp·e towards the centroids — check direction agent by agent.
    u0, e0 = m["commands"][0], m["errors"][0]
    cos = (u0 * e0).sum(1) / np.linalg.norm(u0, axis=1) / np.linalg.norm(e0, axis=1)
    assert np.all(cos > 0.99)


class Raises(BaseController):
    name = "raises"

    def act(self, obs):
        if obs.t >= 3.0:
            raise RuntimeError("boom")
        return np.zeros((obs.n_agents, 2))


class NaNAgent(BaseController):
    name = "nan_agent"

    def act(self, obs):
        u = np.zeros((obs.n_agents, 2))
        if obs.t >= 2.0:
            u[3, 1] = np.nan
        return u


class WrongShape(BaseController):
    name = "wrong_shape"

    def act(self, obs):
        return np.zeros((obs.n_agents, 3))


@pytest.mark.parametrize("ctrl, fragments", [
    (Raises(), ["'raises'", "t = 3.000 s", "RuntimeError: boom"]),
    (NaNAgent(), ["'nan_agent'", "t = 2.000 s", "agent 3", "non-finite"]),
    (WrongShape(), ["'wrong_shape'", "t = 0.000 s", "shape (5, 3)", "expected (5, 2)"]),
])
def test_misbehaving_controller_stops_the_run_naming_it(short, tmp_path, ctrl, fragments):
    out = tmp_path / "bad"
    with pytest.raises(ControllerError) as info:
        run(short, ctrl, out_dir=out, progress=False)
    for f in fragments:
        assert f in str(info.value), str(info.value)
    assert not (out / "summary.json").exists()


def test_a_failed_rewrite_leaves_the_earlier_run_whole(short, tmp_path, monkeypatch):
    """A results folder is replaced whole or not at all (outputs.staged_folder): a rerun that
    fails while writing leaves the earlier, complete run exactly as it was, and no debris."""
    out = tmp_path / "r"
    run(short, out_dir=out, progress=False)
    before = {f.name: f.read_bytes() for f in out.iterdir()}
    import maacc_mj.outputs as outputs

    def fail(*a, **k):
        raise OSError("disk full")

    monkeypatch.setattr(outputs, "table_csv", fail)
    with pytest.raises(OSError):
        run(short, seed=5, out_dir=out, progress=False)
    assert {f.name: f.read_bytes() for f in out.iterdir()} == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r"]  # no staged folder left


def test_unknown_controller_parameter_names_the_key(short):
    with pytest.raises(ScenarioError, match="controller.*kpp"):
        run(short, params={"kpp": 2.0})


def test_same_seed_same_numbers(short):
    a = run(short, progress=False).metrics
    b = run(short, progress=False).metrics
    assert a.keys() == b.keys()
    for k in a:
        np.testing.assert_array_equal(a[k], b[k], err_msg=k)


def test_summary_is_valid_json(result):
    with open(result.out_dir / "summary.json") as fh:
        s = json.load(fh)
    assert s["scenario_definition"]["name"] == "thesis-one-target-linear"


def test_same_seed_writes_identical_metrics_files(short, tmp_path):
    run(short, out_dir=tmp_path / "a", progress=False)
    run(short, out_dir=tmp_path / "b", progress=False)
    assert (tmp_path / "a" / "metrics.npz").read_bytes() == (tmp_path / "b" / "metrics.npz").read_bytes()


def test_summary_scipy_version_without_importing_scipy_is_scipys_own():
    import scipy

    from maacc_mj.metrics import _scipy_version

    assert _scipy_version() == _scipy_version(scipy) == scipy.__version__
