"""Sweeps on a process pool give exactly the numbers of serial runs."""
from __future__ import annotations

import json

import pytest

from maacc_mj.sweep import RunSpec, grid, sweep

pytestmark = pytest.mark.physics

SHORT = {"sim.duration": 4.0}


def test_pool_equals_serial(tmp_path):
    specs = grid(["static_density", "thesis_one_target_linear"], ["lloyd", "cortes"], [0, 1], SHORT)
    serial = sweep(specs, workers=1)
    pooled = sweep(specs, workers=2)
    assert len(pooled) == 8
    for a, b, s in zip(serial, pooled, specs):
        assert a["controller"] == (s.controller or a["controller"]) and a["seed"] == s.seed
        for key in ("team_energy", "final_positions", "H_norm_final", "agent_energy"):
            assert a[key] == b[key], (s.label, key)


def test_a_failing_run_is_named():
    specs = [RunSpec("static_density", "lloyd", 0, SHORT), RunSpec("static_density", "no_such", 0, SHORT)]
    with pytest.raises(RuntimeError, match="static_density-no_such-s0"):
        sweep(specs, workers=1)


def test_cli_sweep_writes_its_table(tmp_path):
    import subprocess
    import sys

    out = tmp_path / "sw"
    p = subprocess.run([sys.executable, "-m", "maacc_mj.cli", "sweep", "static_density", "--controllers",
                        "lloyd,tvd_d1", "--seeds", "0-1", "--set", "sim.duration=3", "--workers", "2",
                        "--out", str(out)], capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr
    assert (out / "sweep.csv").read_text().count("\n") == 5  # header + 4 runs
    s = json.loads((out / "static_density-tvd_d1-s1" / "summary.json").read_text())
    assert s["controller"] == "tvd_d1" and s["seed"] == 1
