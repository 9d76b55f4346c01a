"""The safety layer in the video (issue 20): an amber ring around a vehicle while the layer
changes its command, and every vehicle's safety radius in its colour (toggle)."""
from __future__ import annotations

import numpy as np
import pytest

from . import require_backend

pytestmark = [pytest.mark.render, pytest.mark.physics]


def _amber(img: np.ndarray) -> int:
    r, g, b = (img[..., c].astype(int) for c in range(3))
    return int(((r > 220) & (g > 140) & (g < 210) & (b < 60)).sum())


def test_modified_vehicles_are_ringed_and_radii_toggle(tmp_path):
    require_backend()
    from maacc_mj.render.video import FrameRenderer, Recording, RenderOptions
    from maacc_mj.runner import run
    from maacc_mj.scenario import load_scenario
    from tests.safety_plugins import SwapController, ring

    sc = load_scenario("static_density", {"agents.positions": ring(2), "sim.duration": 20.0, "safety.mode": "cbf",
                                          "agents.collide": True})
    r = run(sc, SwapController(speed=0.1), out_dir=tmp_path / "run")
    mod = r.metrics["safety_modified"].any(axis=1)
    k_on, k_off = int(np.argmax(mod)), int(np.argmax(~mod))
    rec = Recording.from_run_dir(r.out_dir)
    opts = RenderOptions.from_scenario(rec.scenario, width=320, height=240, heatmap=False)
    with FrameRenderer(rec, opts) as fr:
        on, off = fr.frame(k_on + 0.5), fr.frame(k_off + 0.5)
    assert _amber(on) > _amber(off) + 100   # (an agent colour is orange too)
    with FrameRenderer(rec, opts.with_(safety_radii=False)) as fr:
        bare = fr.frame(k_off + 0.5)
    assert np.abs(bare.astype(int) - off.astype(int)).sum() > 0   # the radii were drawn
