"""scripts/make_potential_flow.py: potential flow round the land, as a current_field grid
(issue 21). Against the exact flow past a circular island, U (1 + a²/r²) at its flanks, and
deterministic to the byte."""
from __future__ import annotations

import importlib.util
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
    # along the flank (x = 0) the speed is U (1 + a²/r²); measured −3.7 %, −1.4 %, −0.8 % (the
    # staircase shore is first order in the spacing, a/10 here; the box's edges impose U at 10 a)
    for r, tol in ((15.0, 0.05), (20.0, 0.02), (40.0, 0.01)):
        v = g.at(np.array([[0.0, r]]), 0.0)[0]
        assert v[0] == pytest.approx(U * (1 + a * a / r ** 2), rel=tol)
        assert abs(v[1]) < 0.01 * U
    v = g.at(np.array([[-20.0, 0.0]]), 0.0)[0]  # upstream: slowed, U (1 − a²/r²)
    assert v[0] == pytest.approx(U * (1 - a * a / 400.0), rel=0.03)  # measured −2.3 %
    assert np.isnan(f["u"][len(f["y"]) // 2, len(f["x"]) // 2])  # the island is land


def test_the_script_is_deterministic_and_its_example_loads(tmp_path):
    mod = _script()
    example = ROOT / "scripts" / "pier_harbour_flow.json"
    for name in ("a.npz", "b.npz"):
        assert mod.main([str(example), "-o", str(tmp_path / name)]) == 0
    assert (tmp_path / "a.npz").read_bytes() == (tmp_path / "b.npz").read_bytes()
    g = GridField.load(tmp_path / "a.npz")
    assert g.land.any() and 0.2 < g.at(np.array([[30.0, 170.0]]), 0.0)[0, 0] < 0.4
