"""Figures of a run, of a comparison, and of energies: files exist, panels hold data."""
from __future__ import annotations

import numpy as np
import pytest
from PIL import Image

from maacc_mj.render import plots


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    from maacc_mj.runner import run
    from maacc_mj.scenario import load_scenario

    base = tmp_path_factory.mktemp("plots")
    sc = load_scenario("thesis_one_target_linear", {"sim.duration": 12.0})
    out = []
    for ctrl in ("cortes", "lloyd"):
        r = run(sc, ctrl, out_dir=base / ctrl, progress=False)
        out.append(r.out_dir)
    return out


def panel_std(png, fig, ax) -> float:
    """Pixel standard deviation inside one Axes' box of the saved PNG."""
    img = np.asarray(Image.open(png).convert("L"), float)
    h, w = img.shape
    b = ax.get_position()  # figure fraction, after the layout ran at save time
    r0, r1 = int((1 - b.y1) * h) + 2, int((1 - b.y0) * h) - 2
    c0, c1 = int(b.x0 * w) + 2, int(b.x1 * w) - 2
    return float(img[r0:r1, c0:c1].std())


def test_plot_run_writes_pngs(runs):
    paths = plots.plot_run(runs[0])
    names = sorted(p.name for p in paths)
    assert names == ["coverage_panels.png", "snapshots.png"]
    for p in paths:
        assert p.parent == runs[0] / "figures"
        assert p.stat().st_size > 20_000
        w, h = Image.open(p).size
        assert w >= 1000 and h >= 400
    svg = plots.plot_run(runs[0], svg=True)
    assert {p.suffix for p in svg} == {".png", ".svg"}


def test_coverage_panels_every_axes_has_data(runs, tmp_path):
    from maacc_mj.outputs import load_run

    s, m = load_run(runs[0])
    n = m["error_norm"].shape[1]
    fig = plots.make_coverage_figure(s, m)
    png = plots.save_figure(fig, tmp_path / "c.png")
    axes = fig.axes
    assert len(axes) == 6
    titles = [a.get_title() for a in axes]
    for want in ("error norm", "control norm", "normalized coverage $H_{norm}$", "value function V",
                 "cost J", "cumulative energy"):
        assert want in titles
    for ax in axes:
        lines = ax.get_lines()
        assert len(lines) >= (1 if "H_{norm}" in ax.get_title() else n), ax.get_title()
        assert all(np.isfinite(np.asarray(ln.get_ydata(), float)).any() for ln in lines)
        assert panel_std(png, fig, ax) > 5.0, ax.get_title()


def test_snapshots_have_cells_centroids_density_targets(runs, tmp_path):
    from maacc_mj.outputs import load_run

    s, m = load_run(runs[0])
    n = m["positions"].shape[1]
    fig = plots.make_snapshot_figure(s, m)
    png = plots.save_figure(fig, tmp_path / "s.png")
    assert len(fig.axes) == 3
    assert [a.get_title().split(",")[0] for a in fig.axes] == ["t = 0 s", "t = 6 s", "t = 12 s"]
    for ax in fig.axes:
        assert len(ax.images) + len(ax.collections) >= 1  # the density image
        assert len(ax.patches) >= 1 + n + 1  # harbour, cells, risk ellipse
        markers = [ln.get_marker() for ln in ax.get_lines()]
        assert markers.count("o") == n and markers.count("x") == n and markers.count("*") == 1
        assert panel_std(png, fig, ax) > 10.0


def test_plot_compare_overlays_runs(runs, tmp_path):
    out = plots.plot_compare(runs, tmp_path / "sub" / "compare.png")
    assert out.exists() and out.stat().st_size > 20_000
    from maacc_mj.outputs import load_run

    loaded = [("cortes",) + load_run(runs[0]), ("lloyd",) + load_run(runs[1])]
    fig = plots.make_compare_figure(loaded)
    png = plots.save_figure(fig, tmp_path / "cmp.png")
    assert len(fig.axes) == 3
    for ax in fig.axes:
        assert len(ax.get_lines()) == 2
        assert panel_std(png, fig, ax) > 5.0
    assert [t.get_text() for t in fig.axes[2].get_legend().get_texts()] == ["cortes", "lloyd"]


def test_plot_energy_bars_from_mapping_and_rows(runs, tmp_path):
    from maacc_mj.outputs import load_run

    summaries = [load_run(d)[0] for d in runs]
    table = {s["controller"]: s["agent_energy"] for s in summaries}
    out = plots.plot_energy_bars(table, tmp_path / "e.png")
    assert out.exists() and out.stat().st_size > 10_000
    fig = plots.make_energy_figure(table)
    png = plots.save_figure(fig, tmp_path / "e2.png")
    ax, axt = fig.axes
    n = len(summaries[0]["agent_energy"])
    assert len(ax.patches) == 2 * n and len(axt.patches) == 2
    heights = sorted(p.get_height() for p in axt.patches)
    assert np.allclose(heights, sorted(s["team_energy"] for s in summaries))
    for a in (ax, axt):
        assert panel_std(png, fig, a) > 5.0
    rows = [{"controller": s["controller"], "agent_energy": s["agent_energy"]} for s in summaries]
    rows += [{"controller": "x", "agent": i + 1, "energy": 0.1 * (i + 1)} for i in range(n)]
    fig = plots.make_energy_figure(rows)
    assert len(fig.axes[0].patches) == 3 * n
