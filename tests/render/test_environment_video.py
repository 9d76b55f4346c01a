"""harbour_otter_tide's video and figures (issue 21): the current field drawn as arrows on the
water where it flows (the channel) and not where it is slack, the wind as a yellow arrow, the
status line with both; the station-energy figure."""
from __future__ import annotations

import numpy as np
import pytest

from . import require_backend
from .test_boats_video import _project

pytestmark = [pytest.mark.render, pytest.mark.physics]

W, H = 480, 360


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    require_backend()
    from maacc_mj.cli import main

    out = tmp_path_factory.mktemp("tide") / "run"
    rc = main(["run", "harbour_otter_tide", "--set", "sim.duration=10", "--set", f"render.width={W}",
               "--set", f"render.height={H}", "--set", "render.frames_per_sim_second=0.2",
               "--video", "--quiet", "--out", str(out)])
    assert rc == 0
    assert (out / "figures" / "station_energy.png").exists()
    return out


def test_field_and_wind_are_drawn(run_dir):
    from maacc_mj.render.boats import field_arrows
    from maacc_mj.render.video import FrameRenderer, Recording

    rec = Recording.from_run_dir(run_dir)
    with FrameRenderer(rec) as fr:
        rgb = fr.frame(5.0).astype(float)
        light_blue = (np.abs(rgb - np.array([0.55, 0.85, 1.0]) * 255).max(axis=-1) < 40)
        q, V, _ = field_arrows(fr._field_cache(), 5.0, rec.scenario.workspace)
        uv = np.round(_project(fr, q)).astype(int)
        fast = np.hypot(*V.T) > 0.2
        near = [light_blue[r - 3:r + 4, c - 3:c + 4].any() for c, r in uv]
        assert np.mean(np.asarray(near)[fast]) > 0.9  # an arrow where the channel flows (the legend may hide one)
        assert not np.any(np.asarray(near)[np.hypot(*V.T) == 0])  # none in the slack basin
        yellow = (np.abs(rgb - np.array([1.0, 0.85, 0.2]) * 255).max(axis=-1) < 40)
        assert yellow[: H // 3, : W // 3].sum() > 20  # the wind arrow, upper left
        st = fr.status(5.0)
        assert "wind " in st and " m/s" in st and "current 0.00-0.00 m/s" in st and "kJ" in st


def test_station_energy_figure(run_dir):
    from maacc_mj.outputs import load_run
    from maacc_mj.render.plots import make_station_energy_figure

    summary, m = load_run(run_dir)
    fig = make_station_energy_figure(summary, m)
    assert len(fig.axes) >= 3
    sk = summary["boat"]["station_keeping"]
    assert sk["density_weighted_power_W"] > sk["mean_power_W"] > 0  # the risk sits in the channel
    assert len(summary["boat"]["hold_thrust_energy"]) == 5
