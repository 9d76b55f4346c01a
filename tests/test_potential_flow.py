"""scripts/make_potential_flow.py: potential flow round the land, as a current_field grid
(issue 21). Against the exact flow past a circular island, U (1 + a²/r²) at its flanks, and
deterministic to the byte."""
from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import numpy as np
import pytest

from maacc_mj.environment import GridField

ROOT = Path(__file__).resolve().parents[1]


def _script():
    spec = importlib.util.spec_from_file_location("make_potential_flow", ROOT / "scripts" / "make_potential_flow.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_flow_past_a_circular_island_is_the_exact_potential_flow():
    mod = _script()
    a, U = 10.0, 0.3
    th = np.linspace(0, 2 * np.pi, 64, endpoint=False)
    island = np.stack([a * np.cos(th), a * np.sin(th)], -1)
    f = mod.potential_flow([-100, -100, 100, 100], 1.0, [U, 0.0], [island])
    g = GridField.from_arrays(f)
    # along the flank (x = 0) the speed is U (1 + a²/r²); measured −3.5 %, −0.8 %, −0.5 % (the
    # staircase shore is first order in the spacing, a/10 here; the box's edges impose U at 10 a)
    for r, tol in ((15.0, 0.05), (20.0, 0.02), (40.0, 0.01)):
        v = g.at(np.array([[0.0, r]]), 0.0)[0]
        assert v[0] == pytest.approx(U * (1 + a * a / r ** 2), rel=tol)
        assert abs(v[1]) < 0.01 * U
    v = g.at(np.array([[-20.0, 0.0]]), 0.0)[0]  # upstream: slowed, U (1 − a²/r²)
    assert v[0] == pytest.approx(U * (1 - a * a / 400.0), rel=0.06)  # measured −4.9 %
    assert np.isnan(f["u"][len(f["y"]) // 2, len(f["x"]) // 2])  # the island is land


def test_the_script_is_deterministic_and_its_example_loads(tmp_path):
    mod = _script()
    example = ROOT / "scripts" / "pier_harbour_flow.json"
    for name in ("a.npz", "b.npz"):
        assert mod.main([str(example), "-o", str(tmp_path / name)]) == 0
    assert (tmp_path / "a.npz").read_bytes() == (tmp_path / "b.npz").read_bytes()
    g = GridField.load(tmp_path / "a.npz")
    assert g.land.any() and 0.2 < g.at(np.array([[30.0, 170.0]]), 0.0)[0, 0] < 0.4


def _harbour():
    """harbour_otter_piers_tide's field, generated from the scenario's own water."""
    mod = _script()
    cfg = mod.read_input(ROOT / "scripts" / "harbour_otter_piers_flow.json")
    return mod, cfg, mod.field_of(cfg)


def test_a_scenarios_non_convex_water_is_the_land_and_the_field_is_tangent_to_every_shore():
    mod, cfg, f = _harbour()
    assert len(cfg["outline"]) == 16 and len(cfg["obstacles"]) == 2  # the outline (piers, breakwater) and the ships
    g = GridField.from_arrays(f)
    h, U = 2.0, 0.3
    assert g.land[np.searchsorted(g.y, 30.0), np.searchsorted(g.x, 84.0)]      # inside pier A
    assert g.land[np.searchsorted(g.y, 166.0), np.searchsorted(g.x, 100.0)]    # inside the breakwater
    assert g.land[np.searchsorted(g.y, 46.0), np.searchsorted(g.x, 140.0)]     # inside the west ship
    aligned, slanted = [], []
    for poly in [np.asarray(cfg["outline"])] + [np.asarray(o) for o in cfg["obstacles"]]:
        for a, b in zip(poly, np.roll(poly, -1, axis=0)):
            if a[0] == b[0] and a[0] in (0.0, 300.0):
                continue  # the open west and east edges: the stream enters and leaves there
            L = float(np.hypot(*(b - a)))
            t = (b - a) / L
            s = np.linspace(0.0, L, int(L / 0.5) + 1)
            s = s[(s > h) & (s < L - h)]  # a cell away from the corners (singular in potential flow)
            vel = g.at(a + s[:, None] * t, 0.0)
            vn = np.abs(vel @ np.array([-t[1], t[0]])) / U
            (aligned if t[0] == 0 or t[1] == 0 else slanted).append(vn.max(initial=0.0))
    # on the shores along the grid the wall passes through the nodes (the mirror condition):
    # no flow through them to rounding; the ships' slanted bows are staircases (measured 0.15 U)
    assert max(aligned) < 1e-12 and len(aligned) > 10
    assert max(slanted) < 0.2


def test_the_harbour_field_is_divergence_free_and_its_bytes_are_fixed(tmp_path):
    mod, cfg, f = _harbour()
    # incompressible: the same discharge through every cross-section x = const (the trapezoid
    # rule over the water nodes, half weight at a shore node); measured spread 1.3 %
    u, water = np.nan_to_num(f["u"]), ~np.isnan(f["u"])
    wet = np.pad(water, ((1, 1), (0, 0)))
    w = np.where(water & (~wet[:-2] | ~wet[2:]), 1.0, 2.0) * water
    Q = (u * w).sum(axis=0)
    assert (Q.max() - Q.min()) / Q.mean() < 0.02 and Q.mean() > 0
    # the same bytes twice, and no clock in them (np.savez stamps its members with the time)
    import zipfile
    for name in ("a.npz", "b.npz"):
        mod.write_npz(tmp_path / name, f)
    assert (tmp_path / "a.npz").read_bytes() == (tmp_path / "b.npz").read_bytes()
    assert {i.date_time for i in zipfile.ZipFile(tmp_path / "a.npz").infolist()} == {(1980, 1, 1, 0, 0, 0)}
    shipped = ROOT / "maacc_mj" / "assets" / "scenarios" / "harbour_otter_piers_tide.npz"
    assert shipped.read_bytes() == (tmp_path / "a.npz").read_bytes(), \
        "regenerate: python scripts/make_potential_flow.py scripts/harbour_otter_piers_flow.json -o " + str(shipped)


def test_a_chart_scenarios_water_is_read_too(tmp_path):
    mod = _script()
    cfg = tmp_path / "flow.json"
    chart = ROOT / "maacc_mj" / "assets" / "scenarios" / "synthetic_port_geojson.toml"
    cfg.write_text(json.dumps({"scenario": chart.as_posix(), "resolution": 10.0, "flow": [0.2, 0.0],
                               "open": ["west", "east"]}))
    c = mod.read_input(cfg)
    assert len(c["outline"]) == 12 and len(c["obstacles"]) == 2  # island, ship; pier, mole in the outline
    g = GridField.from_arrays(mod.field_of(c))
    assert g.land.any() and np.isfinite(g.u).all() and g.max_speed() > 0.1
