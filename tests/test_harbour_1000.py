"""The bundled ``harbour_1000`` scenario (issue 11): a thousand agents, runnable by every controller
(the full 150 s of each: ``benchmarks/bench_harbour_1000.py``)."""
from __future__ import annotations

import runpy
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial import cKDTree

from maacc_mj.render.video import RenderOptions
from maacc_mj.resources import bundled_scenario_files
from maacc_mj.runner import run
from maacc_mj.scenario import load_scenario

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def scenario():
    return load_scenario("harbour_1000")


def test_the_file_is_what_its_generator_writes(scenario):
    gen = runpy.run_path(str(ROOT / "scripts" / "make_harbour_1000.py"))
    assert bundled_scenario_files()["harbour_1000"].read_text() == gen["toml_text"]()
    np.testing.assert_array_equal(np.asarray(scenario.agents.positions), gen["positions"]())


def test_a_thousand_hulls_that_fit(scenario):
    p, r = np.asarray(scenario.agents.positions), scenario.agents.radius
    assert p.shape == (1000, 2) and len(scenario.targets) == 3
    A, b = scenario.workspace.halfplanes()
    assert (b[None] - p @ A.T).min() > r  # every hull starts inside Ω, clear of the walls
    d, _ = cKDTree(p).query(p, 2)
    assert d[:, 1].min() > 2 * r  # and clear of each other
    moving = [np.linalg.norm(t.path.state(10.0)[0] - np.asarray(t.start)) > 0 for t in scenario.targets]
    assert all(moving)


def test_its_video_stays_readable_at_this_n(scenario):
    o = RenderOptions.from_scenario(scenario)
    assert o.trail_seconds == 0 and o.line_scale < 1 and o.width >= 1280
    # without a [render] table a team this large gets no trails either; five agents get 30 s
    raw = scenario.to_dict()
    raw.pop("render")
    from maacc_mj.scenario import parse_scenario

    assert RenderOptions.from_scenario(parse_scenario(raw)).trail_seconds == 0
    assert RenderOptions.from_scenario(load_scenario("thesis_one_target_linear")).trail_seconds == 30


@pytest.mark.slow
@pytest.mark.parametrize("controller", [
    "lloyd", "cortes", "tvd_d1", "tvd_c",  # tvd_c: σ_min through the LU (issue 11 item 3)
    "maacc_pi", "maacc_nn",  # the learners, batched over 1000 agents
])
def test_every_controller_runs_it_keeping_agents_inside(scenario, controller):
    sc = scenario.with_overrides({"sim.duration": 3.0})
    res = run(sc, controller, progress=False)
    pos = res.metrics["positions"]
    assert pos.shape == (4, 1000, 2)
    assert sc.workspace.inside(pos.reshape(-1, 2)).all()
    H = res.metrics["H_norm"]
    assert np.all(np.diff(H) > 0), H  # leaving the quay covers the harbour better at every step
