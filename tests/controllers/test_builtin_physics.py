"""Physics-in-the-loop properties of every built-in controller, written with the project's own
pytest plugin (``maacc_mj.testing``: the ``maacc_run`` fixture and the ``assert_*`` helpers).

Measured on static_density from the thesis positions (kp = 1, Δ = 1 s, 5 agents):
max_i ‖c̃_i − p_i‖ first ≤ 1e-3 m at t = 64 s for lloyd / energy_efficient / cortes, 14 s for
tvd_c and 36 s for tvd_d1. The proportional laws are slow because they follow ė = −k_p(I − J)e:
the slowest mode of I − J near this CVT has σ_min ≈ 0.06 (tvd_c's info_sigma_min), so the error
decays like e^{−0.05 t} (measured: ×0.6 per 10 s), while TVD inverts I − J (tvd_c: ė = −k_p e
exactly). Hence 80 s runs, with the tolerance required from t = 70 s on (≈ 1.7× margin for
the slow laws, measured 7e-4 m at 70 s).
"""
from __future__ import annotations

import numpy as np
import pytest

from maacc_mj.controllers.base import available_controllers
from maacc_mj.runner import run
from maacc_mj.scenario import bundled_scenarios, load_scenario
from maacc_mj.testing import assert_reaches_cvt, assert_same_metrics, assert_stays_inside

pytestmark = pytest.mark.physics

LEARNERS = {"maacc_pi", "maacc_nn"}  # tested in tests/controllers/test_learned.py
BUILTINS = sorted(name for name, ref in available_controllers().items()
                  if ref.startswith("maacc_mj.") and name not in LEARNERS)

CVT_TOL = 1e-3  # m, max_i ‖c̃_i − p_i‖
CVT_DURATION = 80.0  # s
CVT_BY = 70.0  # s


def test_builtins_are_discovered():
    assert {"lloyd", "energy_efficient", "cortes", "tvd_c", "tvd_d1"} <= set(BUILTINS)


@pytest.mark.parametrize("controller", BUILTINS)
def test_static_density_ends_at_generalized_cvt(maacc_run, controller):
    r = maacc_run("static_density", controller, overrides={"sim.duration": CVT_DURATION})
    assert_reaches_cvt(r, CVT_TOL, by=CVT_BY, kind="generalized")


@pytest.mark.parametrize("scenario", sorted(bundled_scenarios()))
def test_cortes_never_leaves_the_polygon(maacc_run, scenario):
    r = maacc_run(scenario, "cortes")
    assert "trace_qpos" in r.metrics and len(r.metrics["trace_t"]) > len(r.metrics["t"])
    assert_stays_inside(r, margin=0.0)  # control instants and the physics trace


@pytest.mark.parametrize("scenario, controller, duration", [
    ("static_density", "tvd_c", 20.0),  # with info_* arrays (sigma_min, fallback)
    ("thesis_three_targets_linear", "cortes", 30.0),  # moving targets, mocap, traces
])
def test_same_seed_writes_bit_identical_metrics(tmp_path, scenario, controller, duration):
    sc = load_scenario(scenario, {"sim.duration": duration})
    a = run(sc, controller, seed=3, out_dir=tmp_path / "a", progress=False)
    b = run(sc, controller, seed=3, out_dir=tmp_path / "b", progress=False)
    assert (tmp_path / "a" / "metrics.npz").exists()
    with np.load(tmp_path / "a" / "metrics.npz") as z:
        assert len(z.files) > 20
    assert_same_metrics(tmp_path / "a", tmp_path / "b")
    assert_same_metrics(a, b)
    # the files themselves, byte for byte (this is where bit-identity belongs: one machine, one
    # seed; across machines the pins hold to a tolerance, tests/pinned.py)
    assert (tmp_path / "a" / "metrics.npz").read_bytes() == (tmp_path / "b" / "metrics.npz").read_bytes()
