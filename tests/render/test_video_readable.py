"""Video frames a viewer can read: a scale bar and a small legend, Otters at true size when
their hull is a few pixels (a symbol only below), "thrust energy" in the header, the units in
the CLI's line, a target stopped at the wall with its whole marker on the water, and a sky
above the oblique view's horizon instead of a black void."""
from __future__ import annotations

import numpy as np
import pytest

from maacc_mj.render.overlays import draw_legend, draw_scale_bar, nice_length

from . import require_backend

pytestmark = [pytest.mark.render, pytest.mark.physics]


def test_nice_lengths():
    assert [nice_length(x) for x in (0.37, 1.0, 7.3, 48.0, 130.0)] == [0.2, 1.0, 5.0, 20.0, 100.0]


def test_scale_bar_and_legend_draw_where_they_say():
    rgb = np.zeros((240, 320, 3), np.uint8)
    length = draw_scale_bar(rgb, 0.01, 10)  # 1 cm per pixel: a fifth of 3.2 m → 0.5 m
    assert length == 0.5
    bottom = rgb[-12:, :80]
    assert (bottom == 255).all(axis=2).sum() > 40  # the white bar, 50 px long
    x0, y0, x1, y1 = draw_legend(rgb, [("dot", "agent", (255, 200, 0)), ("ring", "centroid", (255, 255, 255))], 10)
    assert x1 <= 320 and y1 <= 240 and x0 > 160 and y0 > 160
    assert rgb[y0:y1, x0:x1].max() > 200  # text and symbols


@pytest.fixture(scope="module")
def otter_run(tmp_path_factory):
    require_backend()
    from maacc_mj.cli import main

    out = tmp_path_factory.mktemp("otter") / "run"
    assert main(["run", "harbour_otter_threat", "--set", "sim.duration=6", "--no-figures", "--quiet",
                 "--out", str(out)]) == 0
    return out


def test_cli_line_has_units_and_thrust_energy(tmp_path, capsys):
    from maacc_mj.cli import main

    assert main(["run", "harbour_otter_static", "--set", "sim.duration=2", "--no-figures", "--quiet",
                 "--out", str(tmp_path / "r")]) == 0
    out = capsys.readouterr().out
    assert "m²/s (thrust energy " in out and " J)" in out


def test_otter_true_hull_when_big_enough_symbol_below(otter_run):
    from maacc_mj.palette import agent_color
    from maacc_mj.render.boats import boat_style, hull_outline
    from maacc_mj.render.video import FrameRenderer, Recording, RenderOptions

    rec = Recording.from_run_dir(otter_run)
    L = 2.0 * rec.scenario.agents.radius
    small = RenderOptions.from_scenario(rec.scenario, width=320, height=240)
    with FrameRenderer(rec, small) as fr:
        assert boat_style(fr._mpp, L) == "symbol"
        assert "symbol" in fr._legend_items()[0][1]
    big = RenderOptions.from_scenario(rec.scenario, width=1280, height=960)
    with FrameRenderer(rec, big) as fr:
        assert boat_style(fr._mpp, L) == "hull" and L / fr._mpp >= 5
        rgb = fr.frame(5.0)
        assert "thrust energy" in fr.status(5.0) and "kJ" in fr.status(5.0)
        pos, _ = fr.set_state(5.0)
        heads = fr.index.headings(fr._qpos)
        from tests.render.test_boats_video import _project

        for i in range(len(pos)):
            want = np.asarray(agent_color(i)[:3]) * 255
            stern = hull_outline(pos[i], float(heads[i]), L, 0.52 * L)[2]  # a corner of the true outline
            c, r = np.round(_project(fr, [stern])[0]).astype(int)
            patch = rgb[r - 2:r + 3, c - 2:c + 3].reshape(-1, 3).astype(float)
            assert np.linalg.norm(patch - want, axis=1).min() < 70, (i, patch, want)


def test_target_at_the_wall_keeps_its_marker_inside(tmp_path):
    require_backend()
    from maacc_mj.render.video import FrameRenderer, Recording
    from maacc_mj.runner import run
    from maacc_mj.scenario import load_scenario

    sc = load_scenario("thesis_one_target_linear", {"sim.duration": 2.0})  # the threat enters on ∂Ω
    run(sc, "lloyd", out_dir=tmp_path / "r", progress=False)
    rec = Recording.from_run_dir(tmp_path / "r")
    with FrameRenderer(rec) as fr:
        _, targets = fr.set_state(0.0)
        assert not sc.workspace.contains(targets, tol=-1e-6).all()  # on the boundary
        r = fr._marker_r
        assert r > 0
        shown = fr.data.mocap_pos[fr.index.mocap, :2]
        assert sc.workspace.contains(shown, tol=-r + 1e-9).all()  # the whole marker on the water


def test_oblique_view_has_a_sky(otter_run):
    from maacc_mj.render.video import SKY_HORIZON, SKY_TOP, FrameRenderer, Recording, RenderOptions

    rec = Recording.from_run_dir(otter_run)
    with FrameRenderer(rec, RenderOptions.from_scenario(rec.scenario, camera="oblique", width=320,
                                                       height=240)) as fr:
        rgb = fr.frame(2.0)
        strip = fr.text.strip
        top = rgb[strip + 2: strip + 20].reshape(-1, 3).astype(float)
    assert top.mean() > 80  # not black
    lo, hi = np.minimum(SKY_TOP, SKY_HORIZON), np.maximum(SKY_TOP, SKY_HORIZON)
    mean = top.mean(axis=0) / 255
    assert np.all(mean > lo - 0.15) and np.all(mean < hi + 0.15), mean
