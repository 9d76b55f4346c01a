"""FigureWorker: a run's figures drawn in forked processes (maacc_mj.render.background)."""
from __future__ import annotations

import os
import subprocess
import sys

import pytest
from PIL import Image

from maacc_mj.render.background import FigureWorker

pytestmark = pytest.mark.skipif(not hasattr(os, "fork"), reason="needs os.fork")


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    from maacc_mj.runner import run
    from maacc_mj.scenario import load_scenario

    sc = load_scenario("thesis_one_target_linear", {"sim.duration": 6.0})
    return run(sc, "cortes", out_dir=tmp_path_factory.mktemp("bg") / "r", progress=False).out_dir


def _pngs(paths):
    return {p.name: Image.open(p).size for p in paths}


def test_worker_draws_every_run_figure_like_plot_run(run_dir, tmp_path):
    w = FigureWorker()  # forks here, before the "run"
    w.submit(run_dir)
    paths = w.result()
    assert sorted(p.name for p in paths) == ["coverage_panels.png", "snapshots.png"]
    assert all(p.parent == run_dir / "figures" and p.stat().st_size > 20_000 for p in paths)
    sizes = _pngs(paths)
    inline = FigureWorker(parallel=False)
    inline.submit(run_dir)
    assert _pngs(inline.result()) == sizes  # same figures as drawn in-process


def test_worker_draws_a_folder_being_written_from_its_summary(run_dir, tmp_path):
    """As an extra writer: no summary.json yet, the summary is handed over, metrics.npz read."""
    import shutil

    from maacc_mj.outputs import load_run

    summary, metrics = load_run(run_dir)
    stage = tmp_path / "stage"
    stage.mkdir()
    shutil.copy(run_dir / "metrics.npz", stage / "metrics.npz")
    w = FigureWorker()
    w.submit(stage, summary, metrics)
    paths = w.result()
    assert sorted(p.name for p in paths) == ["coverage_panels.png", "snapshots.png"]
    assert all(p.parent == stage / "figures" for p in paths) and not (stage / "summary.json").exists()


def test_worker_reports_a_failed_figure_and_cancel_reaps_the_child(tmp_path):
    w = FigureWorker()
    w.submit(tmp_path / "not_a_run")
    with pytest.raises(RuntimeError, match="OutputError.*not_a_run"):
        w.result()
    w = FigureWorker()
    pid = w._pid
    w.cancel()
    with pytest.raises(ChildProcessError):
        os.waitpid(pid, os.WNOHANG)  # already reaped
    with pytest.raises(RuntimeError, match="submit"):
        FigureWorker(parallel=False).result()


def test_run_command_writes_figures_from_the_background(tmp_path):
    out = tmp_path / "run"
    res = subprocess.run([sys.executable, "-m", "maacc_mj.cli", "run", "thesis_one_target_linear", "--set",
                          "sim.duration=4", "--out", str(out), "--quiet"], capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    for name in ("coverage_panels", "snapshots"):
        assert f"wrote {out / 'figures' / name}.png" in res.stdout
        assert Image.open(out / "figures" / f"{name}.png").size[0] >= 1000
    assert (out / "summary.json").exists()


def test_the_worker_reads_its_pipe_above_selects_descriptor_limit():
    """A sweep's driver may hold over 1024 files: the worker's "has the job arrived" test on
    such a descriptor (``select`` refuses it) says no, then yes once something is written."""
    import os
    import resource

    from maacc_mj.render.background import _pending

    soft, hard = resource.getrlimit(resource.RLIMIT_NOFILE)
    if hard != resource.RLIM_INFINITY and hard < 1600:
        pytest.skip(f"the descriptor limit {hard} is below 1600")
    resource.setrlimit(resource.RLIMIT_NOFILE, (max(soft, 1600), hard))
    r, w = os.pipe()
    try:
        os.dup2(r, 1500)
        assert not _pending(1500)
        os.write(w, b"x")
        assert _pending(1500)
    finally:
        for fd in (r, w, 1500):
            os.close(fd)
        resource.setrlimit(resource.RLIMIT_NOFILE, (soft, hard))
