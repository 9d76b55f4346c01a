"""harbour_otter_piers_tide (issue 21 §5): the pier harbour with a field that respects the land
(potential flow round the quay, piers, breakwater and ships; scripts/make_potential_flow.py),
tidal, felt by the Otters. Real MuJoCo, a few simulated seconds.

Measured (this commit, physics step 0.05 s, zero thrust from rest, bow north): 4 m off pier
B's west face the boat drifts north along the face at 97 % of the local current's speed
within 0.1° of its direction after 8 s; 6 m above its head, east across it at 99.8 %, within
3.1° (the flow speeds up along the face and curves round the head; the boat lags it).
"""
from __future__ import annotations

import numpy as np
import pytest

from maacc_mj.runner import run
from maacc_mj.scenario import load_scenario
from maacc_mj.world import World

pytestmark = pytest.mark.physics

#: pier B: x 180 … 190, from the quay (y = 0) to y = 90
FACE, HEAD = (176.0, 80.0), (185.0, 96.0)


def test_the_scenario_loads_and_runs_with_the_boats_in_its_field():
    sc = load_scenario("harbour_otter_piers_tide", {"sim.duration": 3.0})
    assert sc.environment.grid is not None and sc.environment.has_field
    r = run(sc, "cortes")
    m = r.metrics
    local = np.asarray(m["boat_local_current"])  # (steps, boats, 2)
    assert np.all(np.isfinite(local)) and np.all(np.isfinite(m["positions"]))
    # alongside the quay between the piers the water is slack; the boats feel different currents
    speeds = np.hypot(*local[-1].T)
    assert speeds.max() < 0.3 and np.ptp(speeds) > 0.01
    assert np.asarray(m["boat_current_estimate"]).shape == local.shape


def test_a_zero_thrust_otter_near_a_pier_drifts_along_the_field_not_into_the_pier():
    sc = load_scenario("harbour_otter_piers_tide", {"agents.positions": [list(FACE), list(HEAD)]})
    w = World(sc)
    w.set_command_kind("thrust")
    w.command(np.zeros((2, 2)))
    track = [w.positions()]
    for _ in range(8):
        w.advance(1.0)
        track.append(w.positions())
    p = np.asarray(track)
    v = w.velocities() @ np.array([1.0, 1j])
    V = w.field.at(w.positions(), w.time) @ np.array([1.0, 1j])
    assert np.all(np.abs(np.abs(v) / np.abs(V) - 1) < 0.05)   # measured 2.8 %, 0.2 %
    assert np.all(np.abs(np.degrees(np.angle(v / V))) < 5.0)   # measured 0.1°, 3.1°
    # along the west face (northwards), never closer to it; across the head (eastwards), above it
    assert p[-1, 0, 1] - p[0, 0, 1] > 1.5 and p[:, 0, 0].max() < FACE[0] + 1.0
    assert p[-1, 1, 0] - p[0, 1, 0] > 4.0 and p[:, 1, 1].min() > 94.0
