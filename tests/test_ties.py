"""The tie rule for coincident generators (maacc_mj.ties) and runs that used to die of them (issue 23)."""
from __future__ import annotations

import warnings

import numpy as np
import pytest

from maacc_mj import runner
from maacc_mj.loop import ClosedLoop
from maacc_mj.scenario import ScenarioError, load_scenario
from maacc_mj.ties import SEPARATION_REL, close_pairs, separate_generators

pytestmark = pytest.mark.physics


@pytest.fixture(scope="module")
def ws():
    return load_scenario("static_density").workspace


def test_separated_generators_are_returned_untouched(ws):
    p = np.array(load_scenario("static_density").agents.positions)
    assert separate_generators(p, ws) is p


@pytest.mark.parametrize("k", [2, 3, 5])
def test_a_cluster_on_a_vertex_is_spread_inside_deterministically(ws, k):
    v = ws.vertices[2]
    p = np.vstack([np.repeat(v[None], k, axis=0), [[1.0, 1.0]]])
    q = separate_generators(p, ws)
    eps = SEPARATION_REL * ws.diameter_scale
    assert len(close_pairs(q, eps)) == 0
    assert np.array_equal(q[0], v) and np.array_equal(q[-1], p[-1])   # the lowest index and the others stay
    assert ws.inside(q).all()
    assert np.allclose(np.linalg.norm(q[:k] - v, axis=1), 2 * eps * np.arange(k))
    assert np.array_equal(q, separate_generators(p.copy(), ws))


def test_near_coincident_chain(ws):
    eps = SEPARATION_REL * ws.diameter_scale
    p = np.array([[1.5, 1.5], [1.5 + 0.4 * eps, 1.5], [1.5 + 0.8 * eps, 1.5], [2.0, 2.0]])
    q = separate_generators(p, ws)
    assert len(close_pairs(q, eps)) == 0 and ws.inside(q).all()


def test_a_true_partition_of_agents_on_top_of_each_other_is_computed():
    loop = ClosedLoop(load_scenario("static_density"))
    p = np.array(loop.scenario.agents.positions)
    p[3] = p[1]
    cs = loop.coverage(p, 0.0)
    assert np.isfinite(cs.gen_centroids).all() and (cs.masses > 0).all()


def _lossy_velocity_prediction(seed: int):
    sc = load_scenario("static_density", {
        "sim.duration": 6.0, "execution.mode": "distributed", "execution.predict": "velocity",
        "execution.reference": "none", "comms.drop": 0.3, "comms.latency": 2.0,
        "comms.latency_distribution": "exponential"})
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return runner.run(sc, seed=seed, progress=False)


def test_the_issues_example_runs_for_every_seed():
    """Distributed, predict = "velocity", 30 % drops, exponential latency on static_density: 4 of 10
    seeds (2, 4, 5, 6, 9 here) died at 4-5 s with "coincident generators 0 and 2 at [3.0, 2.4]"."""
    for seed in range(10):
        r = _lossy_velocity_prediction(seed)
        assert np.isfinite(r.metrics["H_norm_true"]).all()
        assert np.isfinite(r.summary["effects"]["true_final_max_error"])


def test_losing_every_agent_is_refused_naming_faults():
    faults = [{"at": 1.0 + i, "agent": i, "kind": "loss"} for i in range(5)]
    with pytest.raises(ScenarioError) as e:
        load_scenario("static_density", {"sim.duration": 10.0, "faults": faults})
    assert e.value.key == "faults[4]" and "last agent" in e.value.reason
    load_scenario("static_density", {"sim.duration": 10.0, "faults": faults[:4]})  # one left: fine


@pytest.mark.parametrize("case", ["random", "near pairs", "columns", "one column"])
def test_close_pairs_above_the_all_pairs_size_are_the_kd_trees(case):
    """n > 256: the sorted-x pre-check that skips the k-d tree finds what the tree finds,
    with pairs within, at and just beyond ε, generators sharing x (a grid), and one column."""
    from scipy.spatial import cKDTree

    from maacc_mj import ties

    rng = np.random.default_rng(3)
    n, eps = 600, 1e-3
    p = rng.uniform(0.0, 10.0, (n, 2))
    if case == "near pairs":
        for k, f in enumerate((0.3, 0.999, 1.0, 1.001, 1.9, 2.5)):
            d = rng.normal(size=2)
            p[k + 1] = p[k * 7] + f * eps * d / np.linalg.norm(d)
    elif case == "columns":
        p[:, 0] = np.round(p[:, 0], 1)  # ≈ 6 generators per x
    elif case == "one column":
        p[:, 0] = 5.0
    got = close_pairs(p, eps)
    tree = np.sort(cKDTree(p).query_pairs(eps, output_type="ndarray"), axis=1)
    want = tree[np.lexsort((tree[:, 1], tree[:, 0]))] if len(tree) else np.zeros((0, 2), dtype=np.intp)
    np.testing.assert_array_equal(got, want)
    if case == "random":
        assert len(got) == 0 and ties._apart(p, eps)
    if case == "near pairs":
        assert len(got) >= 3 and not ties._apart(p, eps)
    if case == "one column":  # more than _APART_ROUNDS share x: the tree decides
        assert not ties._apart(p, eps)
