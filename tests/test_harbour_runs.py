"""Closed-loop runs in non-convex water (issue 19): real MuJoCo, geodesic partition, short.

* no agent is ever on land or an obstacle at any physics step (holonomic in the pier
  harbour, Otters in harbour_otter_piers): the loop checks every step
  (``ContainmentError`` otherwise) and the tests re-check the recorded trace;
* Lloyd and CORTES on a static density in water with a pier and a moored hull (an island)
  reach a geodesic CVT, max_i ‖G_i‖ < 1e-3 × the water's diameter, G_i computed by
  geo19's independent reference (``geodesic.grid_reference``: Dijkstra over the visibility
  graph of all water vertices, midpoint rule on a grid); the runs start a few millimetres
  from the CVT (found once by iterating p ← p + G_i, below) to stay short;
* the whole command line on the synthetic lon/lat GeoJSON port, with a video whose frame
  is read back (land pixels, water pixels) and positions mapped back to lon/lat.
"""
from __future__ import annotations

import numpy as np
import pytest

from maacc_mj.runner import run
from maacc_mj.scenario import load_scenario

pytestmark = pytest.mark.physics

#: the generalized geodesic CVT of thesis_pier_harbour with a static threat at (2.0, 2.0)
#: (p ← p + G_i from the thesis's starts until max ‖G_i‖ < 1e-7 m, default partition_rtol)
CVT = np.array([[1.81128613, 1.75623739], [2.26013248, 2.37678431], [2.33273089, 1.28075367],
                [1.43387013, 2.38166427], [0.85044103, 1.00974979]])
STATIC = {"targets": [{"start": [2.0, 2.0], "path": "static"}]}


def _on_land(r) -> int:
    """How many recorded (trace) positions are not in the water."""
    ws = r.scenario.workspace
    q = r.metrics["trace_qpos"][:, r.world.index.qpos_xy]
    return int((~ws.inside(q.reshape(-1, 2))).sum())


def test_holonomic_agents_never_enter_the_land():
    # agent 0 starts west of the pier, its cell's mass behind it; agent 1 beside the hull
    start = [[1.45, 0.6], [1.95, 1.75], [0.7, 1.35], [0.5, 0.93], [0.3, 0.5]]
    sc = load_scenario("thesis_pier_harbour", {"sim.duration": 4.0, "agents.positions": start,
                                               "controller.name": "lloyd", "controller.kp": 2.0})
    r = run(sc, progress=False)  # ClosedLoop.advance checks every physics step
    assert _on_land(r) == 0
    moved = np.linalg.norm(r.metrics["positions"][-1] - r.metrics["positions"][0], axis=1)
    assert moved.max() > 0.1  # the agents did go somewhere


def test_otters_never_enter_the_land():
    sc = load_scenario("harbour_otter_piers", {"sim.duration": 8.0, "controller.kp": 1.0, "sim.partition_rtol": 1e-2})
    r = run(sc, progress=False)
    assert _on_land(r) == 0
    assert r.summary["water"]["obstacles"] == ["ship at anchor (west)", "ship at anchor (east)"]


@pytest.mark.slow  # ≈ 20 s each: the independent reference (13 s at 1 cm spacing) dominates
@pytest.mark.parametrize("controller", ["lloyd", "cortes"])
def test_lloyd_and_cortes_reach_a_geodesic_cvt(controller):
    from maacc_mj.density import RiskDensity, Sensing
    from maacc_mj.geodesic import grid_reference

    start = CVT + np.array([[0.004, -0.003], [-0.003, 0.004], [0.003, 0.003], [-0.004, -0.002],
                            [0.002, -0.004]])
    sc = load_scenario("thesis_pier_harbour", {**STATIC, "sim.duration": 6.0, "agents.positions": start.tolist(),
                                               "controller.name": controller, "controller.kp": 1.0})
    r = run(sc, progress=False)
    e = np.linalg.norm(r.metrics["errors"], axis=2).max(axis=1)  # the run's own max ‖G_i‖
    assert e[-1] < 0.25 * e[0] and e[-1] < 1e-3  # measured 2.6 mm → 0.37 mm in 6 s
    p = r.metrics["positions"][-1]
    water = sc.workspace.water
    ref = grid_reference(p, water, RiskDensity(0.05, (0.4, 0.5), np.array([[2.0, 2.0]])), Sensing(1.0, 0.5),
                         spacing=0.01)
    G = np.linalg.norm(ref["G"], axis=1)
    # the reference's own error is O(spacing): 1.5e-3 m at the exact CVT (bound: 3.6e-3 m)
    assert G.max() < 1e-3 * water.diameter, G
    assert _on_land(r) == 0


@pytest.mark.render
def test_cli_run_of_the_synthetic_geojson_port_with_video(tmp_path):
    from tests.render import require_backend

    require_backend()
    import imageio.v3 as iio

    from maacc_mj.cli import main
    from maacc_mj.results import load_run

    out = tmp_path / "port"
    rc = main(["run", "synthetic_port_geojson", "--set", "sim.duration=3", "--set", "render.width=320",
               "--set", "render.height=200", "--set", "render.frames_per_sim_second=1", "--video",
               "--quiet", "--out", str(out)])
    assert rc == 0
    frame = next(iter(iio.imiter(out / "video.mp4")))
    assert frame.shape == (200, 320, 3)
    land = np.array([0.36, 0.34, 0.30]) * 255  # the heat texture's land (render.overlays.LAND)
    is_land = (np.abs(frame.astype(float) - land) < 18).all(axis=-1)
    assert is_land.mean() > 0.02  # the shore, the pier, the mole, the island, the ship
    water = (frame[..., 2].astype(int) - frame[..., 0].astype(int)) > 25  # bluish: the risk map's low end
    assert water.mean() > 0.2
    r = load_run(out)
    assert r.summary["projection"]["origin"] == [10.0, 54.0]
    lonlat = r.to_lonlat(r.metrics["positions"][0])
    sc = load_scenario("synthetic_port_geojson")
    assert np.allclose(lonlat, np.asarray(sc.raw["agents"]["positions"]), atol=1e-7)
    assert (out / "figures" / "snapshots.png").exists()


@pytest.mark.slow  # ≈ 5 s each: every step differences the geodesic integrals for the Jacobian blocks
@pytest.mark.parametrize("controller", ["tvd_c", "tvd_d1", "maacc_pi", "maacc_nn"])
def test_jacobian_laws_run_on_the_geodesic_partition(controller):
    sc = load_scenario("thesis_pier_harbour", {"sim.duration": 2.0, "controller.name": controller})
    r = run(sc, progress=False)
    assert np.isfinite(r.metrics["commands"]).all() and _on_land(r) == 0
    assert r.metrics["H_norm"][-1] > r.metrics["H_norm"][0]
