"""The safety layer (issue 20, maacc_mj.safety): exact projection, swaps that end safe and at
their goals (holonomic and Otter), the deadlock broken, a safe law left alone, stale
information, and the [safety] keys. Real MuJoCo runs, short."""
from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import minimize

from maacc_mj.runner import run
from maacc_mj.safety import SafetySpec, project_halfplanes, segment_distances
from maacc_mj.scenario import ScenarioError, load_scenario
from tests.safety_plugins import SwapController, ring

TOL = 0.01  # m: min separation ≥ min_separation − 1 cm


# ----------------------------------------------------------------------------- the projection

def _slsqp(u0, A, b):
    res = minimize(lambda u: ((u - u0) ** 2).sum(), u0, jac=lambda u: 2 * (u - u0), method="SLSQP",
                   constraints=[{"type": "ineq", "fun": lambda u: A @ u - b, "jac": lambda u: A}],
                   options={"ftol": 1e-15, "maxiter": 500})
    return res.x


def test_projection_matches_scipy_slsqp_on_random_instances():
    rng = np.random.default_rng(20)
    worst = 0.0
    for _ in range(300):
        m = int(rng.integers(1, 9))
        A = rng.normal(size=(m, 2))
        A /= np.linalg.norm(A, axis=1, keepdims=True)
        x_feas = rng.normal(size=2)                      # a feasible point: b ≤ A x_feas
        b = A @ x_feas - rng.uniform(0, 1, m)
        u0 = rng.normal(size=2) * 3
        u = project_halfplanes(u0, A, b)
        ref = _slsqp(u0, A, b)
        assert (A @ u >= b - 1e-9).all()
        worst = max(worst, float(np.abs(u - ref).max()))
    assert worst < 1e-6


def test_projection_reports_an_empty_set_and_keeps_a_safe_command():
    A = np.array([[1.0, 0.0], [-1.0, 0.0]])
    assert project_halfplanes(np.zeros(2), A, np.array([1.0, 1.0])) is None  # u_x ≥ 1 and u_x ≤ −1
    u0 = np.array([0.3, -0.2])
    out = project_halfplanes(u0, A, np.array([-1.0, -1.0]))
    assert out is not None and np.array_equal(out, u0)   # feasible: unchanged, bit for bit


def test_segment_distances_and_normals():
    seg = np.array([[[0.0, 0.0], [1.0, 0.0]]])
    d, nrm = segment_distances(np.array([[0.5, 0.2], [2.0, 0.0], [-1.0, -1.0]]), seg)
    assert np.allclose(d[:, 0], [0.2, 1.0, np.sqrt(2)])
    assert np.allclose(nrm[0, 0], [0, 1]) and np.allclose(nrm[1, 0], [1, 0])
    assert np.allclose(nrm[2, 0], [-1 / np.sqrt(2), -1 / np.sqrt(2)])


# ----------------------------------------------------------------------------- keys

def test_safety_keys_are_validated_and_off_by_default():
    sc = load_scenario("static_density")
    assert sc.safety == SafetySpec() and sc.safety.mode == "off" and not sc.agents.collide
    assert load_scenario("harbour_otter_static").safety.mode == "cbf"
    assert load_scenario("harbour_otter_static").agents.collide       # the Otter's default
    with pytest.raises(ScenarioError, match="safety.mode"):
        load_scenario("static_density", {"safety.mode": "magic"})
    with pytest.raises(ScenarioError, match="safety.priority"):
        load_scenario("static_density", {"safety.priority": [1.0, 2.0]})
    with pytest.raises(ScenarioError, match="safety.gama"):
        load_scenario("static_density", {"safety.gama": 1.0})
    sc = load_scenario("static_density", {"safety.priority": [1, 2, 1, 1, 1]})
    assert sc.safety.priority == (1.0, 2.0, 1.0, 1.0, 1.0)


# ----------------------------------------------------------------------------- swaps

def _swap(n, mode, duration=40.0, **extra):
    ov = {"agents.positions": ring(n), "sim.duration": duration, "safety.mode": mode,
          "agents.collide": True, **extra}
    r = run(load_scenario("static_density", ov), SwapController(speed=0.1))
    p0 = np.array(ring(n))
    goals = 2 * p0.mean(0) - p0
    return r, np.linalg.norm(r.metrics["positions"][-1] - goals, axis=1).max()


@pytest.mark.parametrize("n", [4, 6, 8])
def test_holonomic_swaps_end_safe_and_at_their_goals(n):
    r, goal_err = _swap(n, "cbf")
    s = r.summary["safety"]
    assert s["min_separation"] >= s["min_separation_required"] - TOL
    assert s["contacts"] == 0 and r.summary["hull_contacts"] == 0
    assert s["steps_modified"] > 0 and s["infeasible_steps"] == 0
    assert goal_err < 1e-3


def test_holonomic_swap_without_the_layer_collides():
    r, goal_err = _swap(4, "off")
    assert "safety" not in r.summary
    assert r.summary["hull_contacts"] > 0


def test_the_right_hand_rule_breaks_the_symmetric_deadlock():
    stuck, err_stuck = _swap(2, "cbf", **{"safety.deadlock_bias": 0.0})
    assert err_stuck > 0.5                       # face to face, forever: the classic deadlock
    assert stuck.summary["safety"]["contacts"] == 0
    free, err = _swap(2, "cbf")
    assert err < 1e-3 and free.summary["safety"]["contacts"] == 0
    # both went to their right: agent 0 (from +x, heading −x) passes below... to its right (+y)
    y0 = free.metrics["positions"][:, 0, 1]
    assert y0.max() - 1.5 > 0.02


def _otter_swap(mode, **extra):
    pos = ring(5, centre=(130.0, 95.0), radius=40.0, phase=np.pi / 2)
    ov = {"agents.positions": pos, "sim.duration": 150.0, "safety.mode": mode, **extra}
    r = run(load_scenario("harbour_otter_static", ov), SwapController(speed=1.5, k=0.2))
    p0 = np.array(pos)
    return r, np.linalg.norm(r.metrics["positions"][-1] - (2 * p0.mean(0) - p0), axis=1).max()


@pytest.mark.parametrize("colregs", [False, True])
def test_five_otters_swap_safely_and_reach_their_goals(colregs):
    r, goal_err = _otter_swap("cbf", **{"safety.colregs": colregs})
    s = r.summary["safety"]
    assert s["min_separation"] >= s["min_separation_required"] - TOL
    assert s["contacts"] == 0 and r.summary["hull_contacts"] == 0
    assert goal_err < 1.0


def test_five_otters_swap_without_the_layer_collide():
    r, _ = _otter_swap("off")
    assert r.summary["hull_contacts"] > 0


# ----------------------------------------------------------------------------- a safe law

def test_layer_leaves_lloyds_cvt_alone():
    off = run(load_scenario("static_density"))
    on = run(load_scenario("static_density", {"safety.mode": "cbf"}))
    dp = np.abs(on.metrics["positions"][-1] - off.metrics["positions"][-1]).max()
    assert dp < 1e-3
    assert abs(on.summary["H_norm_final"] - off.summary["H_norm_final"]) < 1e-4
    assert on.summary["safety"]["min_separation"] > on.summary["safety"]["min_separation_required"]


# ----------------------------------------------------------------------------- stale information

def test_distributed_lossy_swap_keeps_apart_and_completes():
    r, goal_err = _swap(4, "cbf", duration=60.0, **{
        "execution.mode": "distributed", "comms.drop": 0.5, "comms.latency": 2.0, "agents.max_speed": 0.1})
    s = r.summary["safety"]
    assert s["execution"] == "distributed"
    assert s["contacts"] == 0 and r.summary["hull_contacts"] == 0
    assert s["min_separation"] >= s["min_separation_required"] - TOL
    assert r.summary["effects"]["comms"]["dropped"] > 0


def test_colregs_crossing_the_give_way_boat_manoeuvres():
    """Rule 15: boat 0 heads north, boat 1 west, on collision courses; boat 1 is on boat 0's
    starboard side, so boat 0 gives way and boat 1 stands on (it acts only under rule 17)."""
    dev = {}
    for colregs in (False, True):
        sc = load_scenario("harbour_otter_static", {"agents.positions": [[100.0, 40.0], [140.0, 80.0]],
                                                    "sim.duration": 80.0, "safety.colregs": colregs})
        r = run(sc, SwapController(speed=1.5, k=0.2, goals=[[100.0, 160.0], [20.0, 80.0]]))
        assert r.summary["safety"]["contacts"] == 0 and r.summary["hull_contacts"] == 0
        assert r.summary["safety"]["min_separation"] >= 2.0 - TOL
        dev[colregs] = r.metrics["safety_deviation"].sum(axis=0)
    assert dev[True][1] < 0.25 * dev[True][0]   # the stand-on vessel keeps (nearly) its course
    assert dev[True][1] < dev[False][1]


def test_priority_decides_who_yields():
    dev = []
    for pr in ([1.0, 1.0], [10.0, 1.0]):
        r, err = _swap(2, "cbf", **{"safety.priority": pr})
        assert err < 1e-3 and r.summary["safety"]["contacts"] == 0
        dev.append(r.metrics["safety_deviation"].sum(axis=0))
    assert abs(dev[0][0] - dev[0][1]) < 1e-9 * max(1.0, dev[0].max())   # equal: symmetric
    assert dev[1][0] < 0.5 * dev[1][1]                                  # agent 0 has right of way


def test_safety_figure_and_video_inputs(tmp_path):
    from maacc_mj.render.plots import run_figures
    from maacc_mj.render.video import _safety_extras

    r, _ = _swap(4, "cbf")
    assert "safety" in run_figures(r.metrics)
    ex = _safety_extras(r.summary, r.metrics)
    assert ex["modified"].shape == r.metrics["safety_modified"].shape and ex["modified"].any()
    assert ex["radius"] == pytest.approx(0.04 + 0.02)
    for k in ("safety_min_separation", "safety_min_clearance", "safety_deviation", "safety_contacts"):
        assert len(r.metrics[k]) == len(r.metrics["t"])


def test_batched_projection_equals_the_single_one():
    from maacc_mj.safety import project_batch

    rng = np.random.default_rng(7)
    k, M = 200, 6
    A = rng.normal(size=(k, M, 2))
    A /= np.linalg.norm(A, axis=-1, keepdims=True)
    b = rng.normal(size=(k, M))
    b[:, 4:] = -np.inf                                  # padding rows
    u0 = rng.normal(size=(k, 2)) * 2
    sol, ok = project_batch(u0, A, b)
    for i in range(k):
        one = project_halfplanes(u0[i], A[i, :4], b[i, :4])
        assert ok[i] == (one is not None)
        if one is not None:
            assert np.allclose(sol[i], one, atol=1e-12)


def test_cutting_planes_equal_the_full_projection():
    from maacc_mj.safety import project_many

    rng = np.random.default_rng(11)
    k, M = 60, 40
    A = rng.normal(size=(k, M, 2))
    A /= np.linalg.norm(A, axis=-1, keepdims=True)
    b = rng.normal(size=(k, M)) - 1.5
    u0 = rng.normal(size=(k, 2)) * 3
    sol, ok = project_many(u0, A, b)
    for i in range(k):
        one = project_halfplanes(u0[i], A[i], b[i])
        assert ok[i] == (one is not None)
        if one is not None:
            assert np.allclose(sol[i], one, atol=1e-10)
            assert np.abs(sol[i] - _slsqp(u0[i], A[i], b[i])).max() < 1e-6


def test_lossy_comms_scenario_collides_without_the_layer_and_not_with_it():
    """thesis_one_target_lossy_comms (50 % drops, 2 s latency) with colliding hulls: stale
    beliefs bring two agents together; the layer on beliefs plus 0.3 m of direct sensing keeps
    them apart, and the run completes."""
    ov = {"agents.collide": True, "execution.reference": "none", "sim.duration": 40.0}
    off = run(load_scenario("thesis_one_target_lossy_comms", ov))
    assert off.summary["hull_contacts"] > 0
    on = run(load_scenario("thesis_one_target_lossy_comms", {**ov, "safety.mode": "cbf",
                                                             "safety.sensing_range": 0.3}))
    assert on.summary["hull_contacts"] == 0 and on.summary["safety"]["contacts"] == 0
    assert on.summary["safety"]["min_separation"] > 0


def test_starting_inside_the_margin_is_recorded_and_never_made_worse():
    """Two agents start 2 cm apart hull to hull (min_separation 4 cm) and are commanded through
    each other: no safe command exists at first; the layer moves them apart as fast as it can,
    records the infeasible period, and nothing touches."""
    pos = [[1.45, 1.5], [1.55, 1.5]]
    sc = load_scenario("static_density", {"agents.positions": pos, "sim.duration": 20.0, "safety.mode": "cbf",
                                          "agents.collide": True, "agents.max_speed": 0.005})
    r = run(sc, SwapController(speed=0.005, goals=[[1.6, 1.5], [1.4, 1.5]]))
    s = r.summary["safety"]
    assert s["infeasible_steps"] > 0 and s["infeasible_periods"][0][0] == 0.0
    assert s["contacts"] == 0 and r.summary["hull_contacts"] == 0
    assert s["min_separation"] >= 0.02 - 1e-3
    sep = r.metrics["safety_min_separation"]
    assert sep[-1] > 0.02
