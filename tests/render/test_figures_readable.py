"""Figures a reader can read: mathtext labels (no literal underscores), units on V and J,
distributions instead of a thousand lines, a control-norm panel not flattened by its t = 0
spike, an unwrapped boat heading, and sweep legends clear of the title."""
from __future__ import annotations

import re

import numpy as np
import pytest

from maacc_mj.render import plots


def synthetic(n: int, T: int = 41, seed: int = 0) -> dict:
    rng = np.random.default_rng(seed)
    t = np.arange(T, dtype=float)
    decay = np.exp(-t / 3.0)[:, None]
    err = 0.5 * decay * rng.uniform(0.5, 1.5, n) + 1e-3
    u = err.copy()
    u[0] *= 40.0  # the first period's big command
    return {"t": t, "error_norm": err, "command_norm": u, "value_V": np.cumsum((err ** 2)[::-1], 0)[::-1],
            "cost_J": np.cumsum(err ** 2, 0), "energy_cumulative": np.cumsum(u ** 2, 0),
            "H_norm": 0.9 - 0.5 * decay[:, 0]}


def texts(fig) -> list[str]:
    out = [fig._suptitle.get_text()] if fig._suptitle is not None else []
    for ax in fig.axes:
        out += [ax.get_title(), ax.get_xlabel(), ax.get_ylabel()]
    return [s for s in out if s]


def no_literal_underscores(strings):
    for s in strings:
        outside = re.sub(r"\$[^$]*\$", "", s)  # mathtext renders its own subscripts
        assert "_" not in outside, f"literal underscore in {s!r}"


@pytest.mark.parametrize("n", [5, 200])
def test_coverage_panels_are_readable(n):
    fig = plots.make_coverage_figure({"scenario": "s", "controller": "c", "team_energy": 1.0}, synthetic(n))
    no_literal_underscores(texts(fig))
    axs = fig.axes
    assert "(m²" in axs[3].get_ylabel() and "(m²" in axs[4].get_ylabel()  # V and J with units
    assert "m²/s" in fig._suptitle.get_text()
    u_ax = axs[1]
    late = synthetic(n)["command_norm"][2:].max()
    assert u_ax.get_yscale() == "log" or u_ax.get_ylim()[1] < 3 * late  # the spike does not set the scale
    lines = [len(ax.lines) for ax in (axs[0], axs[1], axs[3], axs[4], axs[5])]
    if n > plots.LINES_MAX_AGENTS:
        assert max(lines) == 1  # the median; the bands are two collections
        assert all(len(ax.collections) == 2 for ax in (axs[0], axs[1]))
    else:
        assert min(lines) == n


def test_control_norm_clips_a_spike_when_it_cannot_go_log():
    m = synthetic(5)
    m["command_norm"][-5:] = 0.0  # zeros: no log scale
    fig = plots.make_coverage_figure({}, m)
    ax = fig.axes[1]
    assert ax.get_yscale() == "linear" and ax.get_ylim()[1] < m["command_norm"][0].max() / 3
    assert "off scale" in ax.get_title()


def test_boat_heading_is_unwrapped():
    T, n = 50, 2
    t = np.arange(T, dtype=float)
    heading = np.angle(np.exp(1j * (3.0 + 0.05 * t)))[:, None].repeat(n, 1)  # crosses +180°
    m = {"t": t, "boat_thrust": np.zeros((T, n, 2)), "boat_thrust_energy": np.zeros((T, n, 2)),
         "boat_tracking_error": np.zeros((T, n)), "boat_heading": heading, "boat_distance": np.zeros((T, n)),
         "boat_current": np.zeros((T, 2))}
    fig = plots.make_boat_figure({}, m)
    y = fig.axes[3].lines[0].get_ydata()
    assert np.max(np.abs(np.diff(y))) < 10.0  # 2.9° per step, no 360° jump
    no_literal_underscores([fig.axes[3].get_title()])


def _records():
    recs = []
    for c in ("lloyd", "cortes", "tvd_d1"):
        for kp in (0.5, 1.0, 2.0):
            for seed in (0, 1):
                recs.append({"status": "ok", "scenario": "one", "controller": c, "params": {"controller.kp": kp},
                             "seed": seed, "summary": {"team_energy": kp * (1 + seed * 0.01), "final_max_error": 0.01,
                                                       "H_norm_final": 0.9, "settling_time": 10.0}})
    return recs


@pytest.mark.parametrize("which", ["against", "scatter"])
def test_sweep_legend_clears_title_and_panels(tmp_path, monkeypatch, which):
    import matplotlib.pyplot as plt

    from maacc_mj.sweep import figures as sf

    figs = []
    monkeypatch.setattr(plt, "close", lambda fig=None: figs.append(fig))
    if which == "against":
        sf._against(tmp_path / "a.png", _records(), "controller.kp", [])
    else:
        sf._scatter(tmp_path / "a.png", _records())
    (fig,) = figs
    r = fig.canvas.get_renderer()
    (legend,) = fig.legends
    lb = legend.get_window_extent(r)
    assert not lb.overlaps(fig._suptitle.get_window_extent(r))
    for ax in fig.axes:
        assert not lb.overlaps(ax.get_tightbbox(r)), ax.get_title()
    no_literal_underscores(texts(fig))
    plt.close(fig)
