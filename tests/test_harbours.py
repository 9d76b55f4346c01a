"""Non-convex water (issue 19), the scenario/world/loop side: schema errors naming the
culprit, the chart projection against pyproj's geodesic area, land walls that hold
(holonomic and Otter), line of sight blocked by a pier, containment naming the land, and
controllers refused before a run. Closed-loop runs are in tests/test_harbour_runs.py."""
from __future__ import annotations

import copy
import json
import tomllib
import warnings

import numpy as np
import pytest

from maacc_mj.geometry import Workspace
from maacc_mj.harbour import Harbour, Projection, geodesic_area, is_harbour
from maacc_mj.resources import bundled_scenario_files
from maacc_mj.scenario import ScenarioError, load_scenario, parse_scenario


@pytest.fixture(scope="module")
def pier_raw() -> dict:
    with bundled_scenario_files()["thesis_pier_harbour"].open("rb") as fh:
        return tomllib.load(fh)


def _err(raw: dict) -> ScenarioError:
    with pytest.raises(ScenarioError) as ei:
        parse_scenario(raw, "pier.toml")
    return ei.value


# --------------------------------------------------------------------------- the schema

def test_pier_harbour_is_non_convex_water_with_named_obstacles(pier_raw):
    sc = parse_scenario(pier_raw, "pier.toml")
    assert is_harbour(sc.workspace)
    assert [n for n, _ in sc.workspace.obstacles] == ["moored hull"]
    assert sc.workspace.area == pytest.approx(7.86125 - 0.12 * 1.25 - 0.0627, abs=1e-3)


def test_a_convex_outline_without_obstacles_is_todays_workspace(pier_raw):
    raw = copy.deepcopy(pier_raw)
    raw["workspace"] = {"vertices": [[0.0, 0.0], [3.0, 0.0], [3.0, 3.0], [0.0, 3.0]]}
    assert type(parse_scenario(raw, "x.toml").workspace) is Workspace


def test_agent_on_land_names_agent_and_obstacle(pier_raw):
    raw = copy.deepcopy(pier_raw)
    raw["agents"]["positions"][2] = [2.3, 1.95]  # on the moored hull
    e = _err(raw)
    assert e.key == "agents.positions[2]" and "moored hull" in e.reason and "agent 2" in e.reason
    raw["agents"]["positions"][2] = [1.66, 0.8]  # on the pier (cut into the outline)
    assert "outline" in _err(raw).reason


def test_target_path_through_an_obstacle_names_target_obstacle_and_point(pier_raw):
    raw = copy.deepcopy(pier_raw)
    raw["targets"][0].update(start=[2.8, 1.95], velocity=[-0.01, 0.0])  # west, through the hull
    e = _err(raw)
    assert e.key == "targets[0]" and "moored hull" in e.reason and "crosses land" in e.reason
    assert "(2.55" in e.reason  # where it first meets the hull's east end
    raw["targets"][0].update(start=[2.3, 1.95])
    assert "starts on land" in _err(raw).reason


def test_obstacle_outside_or_overlapping_is_named(pier_raw):
    raw = copy.deepcopy(pier_raw)
    raw["workspace"]["obstacles"].append({"name": "buoy", "vertices": [[5.0, 5.0], [5.1, 5.0], [5.1, 5.1]]})
    e = _err(raw)
    assert e.key == "workspace.obstacles[1]" and "buoy" in e.reason and "outside the water" in e.reason
    raw["workspace"]["obstacles"][1] = {"name": "fender", "vertices": [[2.5, 1.9], [2.7, 1.9], [2.7, 2.1]]}
    e = _err(raw)
    assert "overlaps" in e.reason and "fender" in e.reason and "near (" in e.reason
    raw["workspace"]["obstacles"][1] = {"vertices": [[0.5, 0.5], [0.6, 0.6], [0.5, 0.6], [0.6, 0.5]]}
    e = _err(raw)
    assert e.key == "workspace.obstacles[1].vertices" and "not a simple polygon" in e.reason


@pytest.mark.parametrize("vertices, says", [
    ([[0.5, 0.5, 1.0], [0.6, 0.5, 1.0], [0.6, 0.6, 1.0]], "must be [x, y] pairs, got 3 vertices of 3 coordinates"),
    ([[0.5, 0.5], [0.6, 0.5, 1.0], [0.6, 0.6]], "must be a list of [x, y] pairs of numbers"),
    ([[0.5, 0.5], [0.6, 0.5]], "at least 3 [x, y] vertices, got 2"),
])
def test_malformed_rings_are_named(vertices, says):
    """A chart's rings (GeoJSON may carry an altitude, or be ragged) get a message, not NumPy's."""
    from maacc_mj.harbour import LandError, _simple_polygon

    with pytest.raises(LandError, match="^chart feature 3: ") as ei:
        _simple_polygon(vertices, "chart feature 3")
    assert says in ei.value.reason


def test_obstacle_crossing_the_outline_is_cut_into_it_with_a_warning(pier_raw):
    raw = copy.deepcopy(pier_raw)
    raw["workspace"]["obstacles"].append({"name": "jetty", "vertices": [[0.0, 1.0], [0.6, 1.0], [0.6, 1.1],
                                                                         [0.0, 1.1]]})
    with pytest.warns(UserWarning, match="jetty.*cut out of the outline"):
        sc = parse_scenario(raw, "pier.toml")
    assert not sc.workspace.inside(np.array([[0.3, 1.05]]))[0]


def test_water_split_into_parts_names_the_unreachable_part(pier_raw):
    raw = copy.deepcopy(pier_raw)  # a wall across the harbour at y = 2.7 ... 2.75
    raw["workspace"]["obstacles"].append({"name": "boom", "vertices": [[-1.0, 2.7], [4.0, 2.7], [4.0, 2.75],
                                                                        [-1.0, 2.75]]})
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        e = _err(raw)
    assert e.key == "workspace.obstacles" and "no agent can reach it" in e.reason and "part 1" in e.reason


def test_workspace_keys_are_checked(pier_raw):
    raw = copy.deepcopy(pier_raw)
    raw["workspace"]["obstackles"] = []
    assert "did you mean 'obstacles'" in _err(raw).reason
    raw = copy.deepcopy(pier_raw)
    raw["workspace"]["geojson"] = "x.geojson"
    assert any("not both" in x.reason for x in _err(raw).errors)
    raw = copy.deepcopy(pier_raw)
    raw["workspace"]["positions_crs"] = "EPSG:4326"
    e = _err(raw)
    assert e.key == "workspace.origin" and "positions_crs" in e.reason


# --------------------------------------------------------------------------- charts

def test_projection_area_matches_pyproj_geodesic_area_for_a_1km_harbour():
    """The local frame (azimuthal equidistant about the origin) keeps a 1 km harbour's area
    to 1e-6 of the ellipsoidal geodesic area (Karney, pyproj.Geod); measured ≈ 1e-9."""
    import shapely

    P = Projection.make("EPSG:4326", (10.0, 54.0))
    xy = np.array([(-500, -500), (500, -480), (520, 300), (100, 520), (-480, 450)], float)
    hole = np.array([(-100, -100), (50, -120), (0, 60)], float)

    def dense(r: np.ndarray, k: int = 50) -> np.ndarray:
        return np.concatenate([a + np.linspace(0, 1, k, endpoint=False)[:, None] * (b - a)
                               for a, b in zip(r, np.roll(r, -1, axis=0))])

    rings = [dense(P.inverse(xy)), dense(P.inverse(hole))]
    area = shapely.Polygon(P.forward(rings[0]), [P.forward(rings[1])]).area
    ref = geodesic_area([np.vstack([r, r[:1]]) for r in rings])
    assert abs(area - ref) <= 1e-6 * ref
    back = P.to_lonlat(P.forward(rings[0]))
    assert np.abs(back - rings[0]).max() < 1e-10


def _chart(tmp_path, features, **ws) -> dict:
    (tmp_path / "port.geojson").write_text(json.dumps({"type": "FeatureCollection", "features": features}))
    P = Projection.make("EPSG:4326", (10.0, 54.0))
    pos = P.inverse(np.array([[-300.0, -300.0], [300.0, -300.0]])).tolist()
    return {"name": "chart", "workspace": {"geojson": "port.geojson", "origin": [10.0, 54.0],
                                           "positions_crs": "EPSG:4326", **ws},
            "agents": {"positions": pos}, "sim": {"duration": 2.0}}


def _poly(P: Projection, pts, kind: str, name: str) -> dict:
    ring = P.inverse(np.asarray(pts, float)).tolist()
    return {"type": "Feature", "properties": {"kind": kind, "name": name},
            "geometry": {"type": "Polygon", "coordinates": [ring + ring[:1]]}}


def test_geojson_chart_water_land_and_lonlat_positions(tmp_path):
    P = Projection.make("EPSG:4326", (10.0, 54.0))
    feats = [_poly(P, [(-400, -400), (400, -400), (400, 400), (-400, 400)], "water", "basin"),
             _poly(P, [(-50, -450), (50, -450), (50, 0), (-50, 0)], "land", "pier"),
             _poly(P, [(100, 100), (200, 100), (150, 200)], "land", "rock")]
    raw = _chart(tmp_path, feats)
    (tmp_path / "port.toml").write_text("")  # the scenario's folder holds the chart
    sc = parse_scenario(raw, str(tmp_path / "port.toml"), base=tmp_path)
    ws = sc.workspace
    assert isinstance(ws, Harbour) and [n for n, _ in ws.obstacles] == ["rock"]
    assert ws.area == pytest.approx(800 * 800 - 100 * 400 - 0.5 * 100 * 100, rel=1e-6)
    assert np.allclose(sc.agents.positions, [[-300, -300], [300, -300]], atol=1e-6)
    assert any("pier" in note for note in ws.notes)  # merged into the outline, and said so
    assert ws.projection.as_dict()["origin"] == [10.0, 54.0]


def test_geojson_errors_name_file_and_key(tmp_path):
    P = Projection.make("EPSG:4326", (10.0, 54.0))
    raw = _chart(tmp_path, [_poly(P, [(-400, -400), (400, -400), (400, 400), (-400, 400)], "water", "basin")])
    raw["workspace"]["geojson"] = "missing.geojson"
    with pytest.raises(ScenarioError, match="no such file") as ei:
        parse_scenario(raw, str(tmp_path / "p.toml"), base=tmp_path)
    assert ei.value.key == "workspace.geojson"
    raw["workspace"]["geojson"] = "port.geojson"
    raw["workspace"]["crs"] = "EPSG:999999"
    with pytest.raises(ScenarioError) as ei:
        parse_scenario(raw, str(tmp_path / "p.toml"), base=tmp_path)
    assert ei.value.key == "workspace.crs"


def test_bundled_synthetic_port_loads_in_metres():
    sc = load_scenario("synthetic_port_geojson")
    ws = sc.workspace
    assert is_harbour(ws) and ws.projection is not None
    assert {"moored ship"} <= {n for n, _ in ws.obstacles}
    assert ws.inside(np.asarray(sc.agents.positions)).all()


# --------------------------------------------------------------------------- the world

def _pier_world(positions, **over):
    from maacc_mj.world import World

    return World(load_scenario("thesis_pier_harbour", {"agents.positions": positions, **over}))


@pytest.mark.physics
def test_walls_stop_an_agent_driven_into_the_pier_at_the_containment_speed():
    from maacc_mj.guards import check_containment, containment_speed

    start = [[1.45, 0.8], [0.8, 1.78], [0.7, 1.35], [0.5, 0.93], [0.3, 0.5]]
    w = _pier_world(start)
    sc = w.scenario
    v = containment_speed(sc.agents.radius, sc.sim.physics_step)
    for direction in ([1.0, 0.0], [1.0, -1.0], [1.0, 1.0]):  # into the face, the corner, the tip
        w.reset()
        u = np.zeros((5, 2))
        u[0] = v * np.asarray(direction) / np.linalg.norm(direction)
        w.command(u)
        log = w.advance(0.5)
        q = log.qpos[:, w.index.qpos_xy]
        check_containment(sc.workspace, q, log.t, "test")  # every physics step in the water
        assert (sc.workspace.clearance(q[:, 0]) > 0.4 * sc.agents.radius).all()
    # pushed straight at the pier's face: stopped by it, in front of it
    w.reset()
    u = np.zeros((5, 2))
    u[0] = [v, 0.0]
    w.command(u)
    q = w.advance(0.5).qpos[:, w.index.qpos_xy]
    assert q[:, 0, 0].max() < 1.60 - 0.5 * sc.agents.radius


def test_wall_boxes_cover_every_edge_and_a_sharp_bow_is_solid_behind(pier_raw):
    """Every edge has a box spanning it; the moored hull's bow is a 70° land corner, where
    that box comes out thin, so each of its two edges gets a second box, set back from the
    tip and thicker than a hull radius; no box meets the water in any area."""
    import shapely

    sc = load_scenario("thesis_pier_harbour")
    h, r = sc.workspace, sc.agents.radius
    edges, _ = h.wall_edges()
    boxes = h.wall_boxes(4 * r, 0.5 * r)
    bow = np.array([2.05, 1.95])
    spans = {(tuple(a), tuple(b)) for a, b, _ in boxes}
    assert all((tuple(e[0]), tuple(e[1])) in spans for e in edges)
    behind = []
    for a, b, th in boxes:
        d = (b - a) / np.linalg.norm(b - a)
        n = np.array([d[1], -d[0]])
        rect = shapely.Polygon([a, b, b + n * th, a + n * th])
        assert shapely.intersection(h.polygon, rect).area <= 1e-9 * rect.area
        if not any(np.allclose([a, b], e) for e in edges):
            behind.append((a, b, th))
    assert len(behind) == 2
    for a, b, th in behind:
        assert th > r
        assert 0 < min(np.linalg.norm(a - bow), np.linalg.norm(b - bow)) <= 0.5 * r + 1e-12


@pytest.mark.physics
def test_walls_hold_an_agent_driven_into_the_hulls_bow_at_the_containment_speed():
    from maacc_mj.guards import check_containment, containment_speed

    start = [[1.85, 1.95], [0.8, 1.78], [0.7, 1.35], [0.5, 0.93], [0.3, 0.5]]
    w = _pier_world(start)
    sc = w.scenario
    v = containment_speed(sc.agents.radius, sc.sim.physics_step)
    for direction in ([1.0, 0.0], [1.0, 0.3], [1.0, -0.3]):  # at the tip; glancing off either side
        w.reset()
        u = np.zeros((5, 2))
        u[0] = v * np.asarray(direction) / np.linalg.norm(direction)
        w.command(u)
        q = w.advance(0.5).qpos[:, w.index.qpos_xy]
        check_containment(sc.workspace, q, np.arange(len(q)) * sc.sim.physics_step, "test")
        assert (sc.workspace.clearance(q[:, 0]) > 0.4 * sc.agents.radius).all()
        if direction[1] == 0.0:
            assert q[-1, 0, 0] < 2.05  # head-on: held west of the bow


@pytest.mark.physics
def test_otters_are_held_by_piers_and_ships():
    from maacc_mj.guards import check_containment
    from maacc_mj.world import World

    sc = load_scenario("harbour_otter_piers")
    w = World(sc)
    u = np.zeros((6, 2))
    u[1] = [3.0, 0.0]   # east into pier A's west face (x = 80)
    u[2] = [-3.0, 0.5]  # west into pier A's east face (x = 90)
    u[3] = [0.0, 3.0]   # north into the west ship's south side (y = 40)
    for _ in range(30):
        w.command(u)
        log = w.advance(1.0)
        check_containment(sc.workspace, log.qpos[:, w.index.qpos_xy], log.t, "test")
    p = w.positions()
    assert 78.0 < p[1, 0] < 80.0 and 90.0 < p[2, 0] < 92.0 and 37.0 < p[3, 1] < 40.0


def test_containment_error_names_the_land(pier_raw):
    from maacc_mj.guards import ContainmentError, check_containment

    ws = parse_scenario(pier_raw, "pier.toml").workspace
    q = np.array([[[0.2, 2.2], [1.0, 1.0]], [[0.2, 2.2], [2.3, 1.95]]])
    with pytest.raises(ContainmentError) as ei:
        check_containment(ws, q, np.array([0.005, 0.01]), "lloyd")
    e = ei.value
    assert e.agent == 1 and e.t == 0.01 and "moored hull" in str(e) and e.land == "obstacle 'moored hull'"
    import pickle

    assert pickle.loads(pickle.dumps(e)).land == e.land


def test_line_of_sight_is_blocked_by_the_pier(pier_raw):
    from maacc_mj.comms import _line_of_sight

    ws = parse_scenario(pier_raw, "pier.toml").workspace
    p = np.array([[1.3, 0.6], [2.0, 0.6], [1.3, 1.6], [2.0, 1.6]])
    los = _line_of_sight(p, ws)
    assert not los[0, 1] and not los[1, 0]  # across the pier
    assert los[2, 3] and los[0, 2] and los[1, 3]  # past its tip, along either side
    assert los.diagonal().all()


def test_a_controller_the_geodesic_partition_cannot_serve_is_refused_before_the_run(pier_raw, monkeypatch):
    from maacc_mj import runner
    from maacc_mj.controllers.lloyd import Lloyd

    class NeedsHessian(Lloyd):
        name = "needs_hessian"
        requires = ("centroids", "hessian")

    sc = parse_scenario(pier_raw, "pier.toml")
    monkeypatch.setattr(runner, "ClosedLoop", None)  # nothing may be built
    with pytest.raises(ScenarioError, match="'needs_hessian' cannot run in non-convex water") as ei:
        runner.run(sc, NeedsHessian())
    assert ei.value.key == "controller.name"
    for name in ("lloyd", "energy_efficient", "cortes", "tvd_c", "tvd_d1", "maacc_pi", "maacc_nn"):
        ctrl, cname, _ = runner.resolve_controller(sc, name, None)
        runner.check_supported(ctrl, cname, sc)  # the geodesic state provides what they read


def test_geojson_feature_kinds_follow_kind_and_openstreetmap_tags():
    from maacc_mj.harbour import read_geojson

    sq = {"type": "Polygon", "coordinates": [[[0, 0], [1, 0], [1, 1], [0, 0]]]}
    props = [{"kind": "water"}, {"kind": "land"}, {"man_made": "pier"}, {"natural": "coastline"},
             {"landuse": "harbour"}, {"landuse": "industrial"}, {"building": "yes"}, {"name": "basin"}]
    feats = read_geojson({"type": "FeatureCollection",
                          "features": [{"type": "Feature", "properties": p, "geometry": sq} for p in props]
                          + [{"type": "Feature", "properties": {}, "geometry": {"type": "Point",
                                                                              "coordinates": [0, 0]}}]})
    assert [f.kind for f in feats] == ["water", "land", "land", "land", "water", "land", "land", "water"]
    assert feats[-1].name == "basin"


def test_a_passage_narrower_than_a_hull_is_warned_about(pier_raw):
    raw = copy.deepcopy(pier_raw)  # a second hull 5 cm off the moored one: hulls are 8 cm wide
    raw["workspace"]["obstacles"].append({"name": "tender", "vertices": [[2.2, 2.07], [2.5, 2.07], [2.5, 2.2],
                                                                          [2.2, 2.2]]})
    pattern = r"narrows below .* between obstacle .moored hull. and obstacle .tender. near \[2\.\d+, 2\.04"
    with pytest.warns(UserWarning, match=pattern):
        parse_scenario(raw, "pier.toml")


def test_an_obstacle_touching_the_shore_at_a_point_is_named(pier_raw):
    raw = copy.deepcopy(pier_raw)
    raw["workspace"]["obstacles"].append({"name": "block", "vertices": [[0.05, 1.5], [0.3, 1.6], [0.3, 1.4]]})
    e = _err(raw)
    assert e.key == "workspace.obstacles" and "'block' touches the water boundary at (0.05, 1.5)" in e.reason
