"""Scripted target paths: analytic states, vectorized positions, stopping at the boundary."""
from __future__ import annotations

import numpy as np
import pytest

from maacc_mj.scenario import load_scenario
from maacc_mj.targets import BoundedPath, LinearPath, OscillatingPath, StaticPath, WaypointPath

PATHS = [
    StaticPath((1.0, 2.0)),
    LinearPath((2.2, 3.0), (-0.007, -0.007)),
    OscillatingPath((0.05, 1.5), (0.01, 0.0), 0.5, 50.0, 1),
    WaypointPath((0.5, 0.5), ((1.5, 0.5), (1.5, 1.5)), 0.02),
]


@pytest.mark.parametrize("path", PATHS, ids=lambda p: type(p).__name__)
def test_velocity_is_the_derivative_of_position(path):
    for t in (0.3, 17.0, 44.4, 70.0):
        h = 1e-5
        fd = (path.state(t + h)[0] - path.state(t - h)[0]) / (2 * h)
        np.testing.assert_allclose(path.state(t)[1], fd, atol=1e-8)


@pytest.mark.parametrize("path", PATHS, ids=lambda p: type(p).__name__)
def test_vectorized_positions_match_states(path):
    ts = np.linspace(0.0, 150.0, 37)
    np.testing.assert_allclose(path.positions(ts), [path.state(t)[0] for t in ts], atol=1e-14)


@pytest.mark.parametrize("path", [p for p in PATHS if getattr(p, "positions_are_states", False)],
                         ids=lambda p: type(p).__name__)
def test_positions_are_states_bit_for_bit_where_declared(path):
    """The paths whose bounded exit is sampled with one positions() call say so only when
    it is state() exactly, at every sample of a bound's grid."""
    ts = np.arange(0.0, 150.05, 0.05)
    np.testing.assert_array_equal(path.positions(ts), [path.state(float(t))[0] for t in ts])


def test_waypoints_hold_at_the_end():
    p = WaypointPath((0.0, 0.0), ((1.0, 0.0),), 0.1)
    np.testing.assert_allclose(p.state(5.0)[0], [0.5, 0.0])
    np.testing.assert_allclose(p.state(50.0)[0], [1.0, 0.0])
    np.testing.assert_allclose(p.state(50.0)[1], [0.0, 0.0])


def test_target_stops_at_the_boundary():
    # (+1, -1)/√2 from (2.2, 3.0) leaves the harbour at t ≈ 113 s (SPEC §6).
    sc = load_scenario("thesis_one_target_linear", {"targets.0.velocity": [0.00707107, -0.00707107]})
    (path,) = sc.target_paths()
    assert isinstance(path, BoundedPath)
    assert 100.0 < path.exit_time < 125.0
    p_end, v_end = path.state(150.0)
    assert sc.workspace.contains(p_end[None], tol=1e-6)[0]
    np.testing.assert_allclose(v_end, 0.0)
    ts = np.linspace(0, 150, 301)
    assert sc.workspace.contains(path.positions(ts), tol=1e-6).all()


def test_target_may_leave_when_asked():
    sc = load_scenario("thesis_one_target_linear", {"targets.0.velocity": [0.00707107, -0.00707107],
                                                     "targets.0.on_boundary": "leave"})
    (path,) = sc.target_paths()
    assert not sc.workspace.contains(path.state(150.0)[0][None])[0]
