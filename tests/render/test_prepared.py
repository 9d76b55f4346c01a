"""Figures drawn into parts prepared before the data (PreparedFigures), and the PNG writer:
the same pixels as drawn from scratch (maacc_mj.render.plots)."""
from __future__ import annotations

import io
import os
import threading

import numpy as np
import pytest
from PIL import Image

from maacc_mj.render import plots
from maacc_mj.render.background import FigureWorker, _message, _read_message, _write_all, scenario_source


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    from maacc_mj.runner import run
    from maacc_mj.scenario import load_scenario

    sc = load_scenario("thesis_one_target_linear", {"sim.duration": 12.0})
    return run(sc, "cortes", out_dir=tmp_path_factory.mktemp("prep") / "r", progress=False).out_dir


def _pixels(path) -> np.ndarray:
    return np.asarray(Image.open(path).convert("RGBA"))


def _prepared(summary, duration: float = 12.0) -> plots.PreparedFigures:
    from maacc_mj.scenario import scenario_from_summary

    p = plots.PreparedFigures()
    p.prepare_coverage(duration)
    source = {k: summary[k] for k in ("scenario_file", "scenario_definition")}
    p.prepare_snapshots(scenario_from_summary(source), source)
    return p


@pytest.mark.parametrize("duration", [12.0, 150.0])  # the time axis laid out for this run, and for another
def test_prepared_figures_are_the_figures_drawn_from_scratch(run_dir, tmp_path, duration):
    from maacc_mj.outputs import load_run

    summary, metrics = load_run(run_dir)
    prepared = _prepared(summary, duration)
    for name in ("coverage_panels", "snapshots"):
        fig = prepared.take(name, summary, metrics)
        assert fig is not None, name
        assert prepared.take(name, summary, metrics) is None  # used once
        a = plots.save_figure(fig, tmp_path / f"{name}_prepared.png")
        b = plots.save_figure(plots.RUN_FIGURES[name](summary, metrics, None), tmp_path / f"{name}.png")
        pa, pb = _pixels(a), _pixels(b)
        assert pa.shape == pb.shape
        assert np.array_equal(pa, pb), f"{name}: {(pa != pb).any(-1).sum()} pixels differ"


def test_prepared_figures_log_panels_and_a_large_team(tmp_path):
    """A log panel (positive errors) and above LINES_MAX_AGENTS the team's bands, which set a
    log scale of their own: the prepared coverage panels still match."""
    rng = np.random.default_rng(3)
    T, n = 61, plots.LINES_MAX_AGENTS + 10
    t = np.linspace(0.0, 60.0, T)
    decay = np.exp(-t / 8.0)[:, None]
    m = {"t": t, "error_norm": decay * rng.uniform(0.5, 2.0, n) + 1e-4,
         "command_norm": decay * rng.uniform(0.1, 1.0, n), "value_V": decay * rng.uniform(0, 3, n),
         "cost_J": np.cumsum(decay * rng.uniform(0, 1, n), axis=0),
         "energy_cumulative": np.cumsum(decay ** 2, axis=0) * rng.uniform(0.5, 1.5, n),
         "H_norm": 1 - 0.5 * decay[:, 0]}
    s = {"scenario": "s", "controller": "c", "team_energy": 1.0}
    for team in (m, {k: (v[:, :4] if v.ndim == 2 else v) for k, v in m.items()}):
        p = plots.PreparedFigures()
        p.prepare_coverage(60.0)
        a = plots.save_figure(p.take("coverage_panels", s, team), tmp_path / "a.png")
        b = plots.save_figure(plots.make_coverage_figure(s, team), tmp_path / "b.png")
        assert np.array_equal(_pixels(a), _pixels(b))


def test_prepared_snapshots_only_for_their_scenario(run_dir):
    from maacc_mj.outputs import load_run

    summary, metrics = load_run(run_dir)
    prepared = _prepared(summary)
    other = dict(summary, scenario_definition={**summary["scenario_definition"], "name": "another"})
    assert prepared.take("snapshots", other, metrics) is None  # drawn from scratch instead
    assert prepared.take("snapshots", summary, metrics) is not None
    assert plots.PreparedFigures().take("coverage_panels", summary, metrics) is None  # nothing prepared


def test_plot_run_uses_what_was_prepared(run_dir, tmp_path, monkeypatch):
    from maacc_mj.outputs import load_run

    summary, metrics = load_run(run_dir)
    prepared = _prepared(summary)
    made = []
    monkeypatch.setitem(plots.RUN_FIGURES, "snapshots", lambda s, m, sc: made.append(1))
    paths = plots.plot_run(tmp_path, run=(summary, metrics), prepared=prepared)
    assert sorted(p.name for p in paths) == ["coverage_panels.png", "snapshots.png"] and not made


@pytest.mark.parametrize("transparent", [False, True])
def test_write_png_holds_savefig_pixels(transparent):
    from matplotlib.figure import Figure

    fig = Figure(figsize=(3, 2))
    if transparent:
        fig.patch.set_alpha(0.0)
    ax = fig.subplots()
    ax.plot([0, 1, 2], [1, 0, 2])
    ax.set_title(r"$H_{norm}$ and text")
    ref, ours = io.BytesIO(), io.BytesIO()
    fig.savefig(ref, format="png", dpi=90)
    plots.write_png(fig, ours, dpi=90)
    a, b = Image.open(ref), Image.open(ours)
    assert b.mode == ("RGBA" if transparent else "RGB")  # no alpha channel when all is opaque
    assert a.size == b.size == (270, 180) and fig.dpi == 100  # the figure's own dpi is kept
    assert np.array_equal(np.asarray(a.convert("RGBA")), np.asarray(b.convert("RGBA")))
    assert b.info["Software"] == a.info["Software"]


def test_messages_larger_than_a_pipe_buffer_arrive_whole():
    r, w = os.pipe()
    obj = {"prepare": {"scenario_definition": {"vertices": list(range(200_000))}}}
    data = _message(obj)
    assert len(data) > 1 << 20
    sender = threading.Thread(target=lambda: (os.write(w, data[:5]), _write_all(w, data[5:])))
    sender.start()
    assert _read_message(r) == obj
    sender.join()
    os.close(w)
    assert _read_message(r) is None  # the end of the pipe
    os.close(r)


@pytest.mark.skipif(not hasattr(os, "fork"), reason="needs os.fork")
def test_worker_prepares_and_draws_the_same_figures(run_dir, tmp_path, monkeypatch):
    import shutil

    from maacc_mj.render import background

    monkeypatch.setattr(background, "PREPARE_MIN_CPU_SHARE", 0.0)  # prepares however loaded the machine

    from maacc_mj.outputs import load_run
    from maacc_mj.scenario import scenario_from_summary

    summary, metrics = load_run(run_dir)
    sc = scenario_from_summary(summary)
    assert scenario_source(sc) == {k: summary[k] for k in ("scenario_file", "scenario_definition")}
    stage = tmp_path / "stage"
    stage.mkdir()
    shutil.copy(run_dir / "metrics.npz", stage / "metrics.npz")
    w = FigureWorker()
    w.prepare(sc)
    w.submit(stage, summary, metrics)
    paths = {p.name: p for p in w.result()}
    assert sorted(paths) == ["coverage_panels.png", "snapshots.png"]
    fresh = {p.name: p for p in plots.plot_run(tmp_path / "fresh", run=(summary, metrics))}
    for name, p in paths.items():
        assert np.array_equal(_pixels(p), _pixels(fresh[name])), name
    w = FigureWorker()
    w.prepare(sc)
    pid = w._pid
    w.cancel()  # prepared, never submitted: the child is reaped
    with pytest.raises(ChildProcessError):
        os.waitpid(pid, os.WNOHANG)


def test_worker_preparation_stops_once_the_job_is_there(run_dir):
    """The coverage panels first; the snapshots only while no job has arrived (then they are
    drawn from scratch, in a process of their own); nothing once the job was there before the
    preparing began."""
    from maacc_mj.outputs import load_run
    from maacc_mj.render.background import _prepare

    summary, _ = load_run(run_dir)
    source = {k: summary[k] for k in ("scenario_file", "scenario_definition")}
    idle = _prepare(source, {}, lambda: False)
    assert idle._coverage is not None and idle._snapshots is not None
    assert _prepare({"scenario_definition": {"sim": {"duration": "?"}}}, {}, lambda: False) is None  # from scratch
    assert _prepare(source, {}, lambda: True) is None  # the job was there first
    asked = []
    part = _prepare(source, {}, lambda: asked.append(1) or len(asked) > 3)  # stopped in the coverage's layout
    assert part._coverage is not None and part._snapshots is None


@pytest.mark.parametrize("steps", [1, 2])
def test_coverage_preparation_stopped_early_still_gives_the_figure(run_dir, tmp_path, steps):
    from maacc_mj.outputs import load_run

    summary, metrics = load_run(run_dir)
    asked = []
    p = plots.PreparedFigures()
    p.prepare_coverage(12.0, stop=lambda: asked.append(1) or len(asked) >= steps)
    assert len(asked) == steps  # 1: the axes only; 2: and the first one's layout
    a = plots.save_figure(p.take("coverage_panels", summary, metrics), tmp_path / "a.png")
    b = plots.save_figure(plots.make_coverage_figure(summary, metrics), tmp_path / "b.png")
    assert np.array_equal(_pixels(a), _pixels(b))
