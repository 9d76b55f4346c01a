"""Sweeps on real MuJoCo runs: the same numbers on every back-end, failed runs as rows, lost
workers retried, interrupted sweeps resumed, tables and figures from the command line."""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pytest

from maacc_mj.sweep import grid, records_of, sweep, write_outputs
from maacc_mj.sweep.worker import MARKER, commit_files, read_complete
from tests.sweep_plugins import KILL_MARKER

pytestmark = pytest.mark.physics

ROOT = Path(__file__).resolve().parents[1]
SHORT = {"sim.duration": 3.0}
BOOM = "tests.sweep_plugins:Boom"


def small_specs():
    """2 scenarios × (a fixed law, a learner with seeded exploration) × 2 gains × 2 seeds."""
    return grid(["static_density", "thesis_one_target_linear"], ["cortes", "maacc_pi"], [0, 1], SHORT,
                params={"controller.kp": [0.5, 1.0]})


def load_npz(folder) -> dict[str, np.ndarray]:
    with np.load(Path(folder) / "metrics.npz") as z:
        return {k: z[k] for k in z.files}


def assert_same_runs(res_a, res_b) -> None:
    """Every run of two sweeps has bit-identical metrics.npz arrays and the same summary (but wall time)."""
    assert [o.task.run_id for o in res_a.outcomes] == [o.task.run_id for o in res_b.outcomes]
    for a, b in zip(res_a.outcomes, res_b.outcomes):
        assert a.status == b.status == "ok", (a.error, b.error)
        za, zb = load_npz(a.task.folder), load_npz(b.task.folder)
        assert za.keys() == zb.keys()
        for k in za:
            assert za[k].dtype == zb[k].dtype and za[k].shape == zb[k].shape, (a.task.label, k)
            assert za[k].tobytes() == zb[k].tobytes(), (a.task.label, k)
        sa, sb = (json.loads((Path(o.task.folder) / MARKER).read_text()) for o in (a, b))
        for s in (sa, sb):
            s.pop("wall_time_s")
            for k in ("worker", "attempts", "started", "ended", "task_time_s"):  # where and when it ran
                s["sweep"].pop(k)
            s["files"] = sorted(s["files"])  # the zip container of metrics.npz holds its write time
        assert sa == sb, a.task.label


def test_serial_equals_process_equals_any_executor(tmp_path):
    specs = small_specs()
    serial = sweep(specs, "serial", out=tmp_path / "serial")
    pooled = sweep(specs, "process", workers=2, out=tmp_path / "process")
    with ThreadPoolExecutor(2) as pool:  # any concurrent.futures.Executor
        threaded = sweep(specs, pool, out=tmp_path / "threads")
    assert len(serial.outcomes) == 16 and serial.ok and pooled.ok and threaded.ok
    assert_same_runs(serial, pooled)
    assert_same_runs(serial, threaded)
    # the learner's exploration follows the seed: its runs differ (if only in round-off), not copies
    pi = [load_npz(o.task.folder)["applied_commands"] for o in serial.outcomes
          if o.task.controller == "maacc_pi" and o.task.params["controller.kp"] == 1.0][:2]
    assert pi[0].tobytes() != pi[1].tobytes()


@pytest.mark.parametrize("backend", ["serial", "process"])
def test_a_failing_controller_is_a_row_and_the_rest_complete(tmp_path, backend):
    specs = grid(["static_density"], ["lloyd", BOOM], [0, 1], SHORT)
    res = sweep(specs, backend, workers=2, out=tmp_path)
    assert [o.status for o in res.outcomes] == ["ok", "ok", "failed", "failed"]
    assert not res.ok and len(res.failures) == 2
    for o in res.failures:
        assert o.error_type == "ControllerError"
        assert "controller 'boom' at t = 1.000 s" in o.error and "boom at t >= 1" in o.error
        d = Path(o.task.folder)
        assert not (d / MARKER).exists()
        assert json.loads((d / "failed.json").read_text())["error"] == o.error
    for o in res.outcomes[:2]:
        assert read_complete(o.task.folder)["run_id"] == o.task.run_id
    rows = write_outputs(tmp_path, records_of(res.outcomes), figures=False)
    assert (tmp_path / "summary.csv") in rows
    text = (tmp_path / "sweep.csv").read_text()
    assert text.count(",failed,") == 2 and "boom at t >= 1" in text


def test_a_killed_pool_worker_is_retried_and_the_sweep_completes(tmp_path, monkeypatch):
    marker = tmp_path / "killed.pid"
    monkeypatch.setenv(KILL_MARKER, str(marker))
    specs = grid(["static_density"], ["lloyd", "tests.sweep_plugins:KillOnce"], [0, 1], SHORT)
    res = sweep(specs, "process", workers=2, out=tmp_path / "out")
    assert marker.exists(), "no worker was killed"
    assert res.ok, [(o.task.label, o.error) for o in res.outcomes]
    # the retried run gives the numbers of the same law run undisturbed
    by = {(o.task.controller, o.task.seed): o for o in res.outcomes}
    for seed in (0, 1):
        a = load_npz(by[("lloyd", seed)].task.folder)
        b = load_npz(by[("tests.sweep_plugins:KillOnce", seed)].task.folder)
        assert all(a[k].tobytes() == b[k].tobytes() for k in a)


def test_a_run_that_always_kills_its_worker_fails_alone(tmp_path, monkeypatch):
    from maacc_mj.sweep.execute import _Driver

    # each KillOnce run kills its worker while its marker is absent; delete it before every attempt
    marker = tmp_path / "killed.pid"
    monkeypatch.setenv(KILL_MARKER, str(marker))
    orig = _Driver.submit

    def submit(self, i):
        if marker.exists() and "KillOnce" in self.tasks[i].controller:
            marker.unlink()
        orig(self, i)

    monkeypatch.setattr(_Driver, "submit", submit)
    specs = grid(["static_density"], ["lloyd", "tests.sweep_plugins:KillOnce"], [0], SHORT)
    res = sweep(specs, "process", workers=2, out=tmp_path / "out", max_retries=1)
    assert [o.status for o in res.outcomes] == ["ok", "failed"]
    assert res.outcomes[1].error_type == "WorkerLost" and "2 time(s)" in res.outcomes[1].error


def test_nothing_half_written_looks_finished(tmp_path, monkeypatch):
    import maacc_mj.outputs as outputs

    d = tmp_path / "run"
    commit_files(d, {"metrics.npz": b"old", "agents.md": b"old", MARKER: b'{"run_id": "old"}'})
    assert read_complete(d) == {"run_id": "old"}
    calls = []
    real = outputs.atomic_write

    def interrupted(path, write, mode="w"):
        calls.append(Path(path).name)
        if len(calls) == 2:
            raise KeyboardInterrupt
        real(path, write, mode)

    monkeypatch.setattr(outputs, "atomic_write", interrupted)
    with pytest.raises(KeyboardInterrupt):
        commit_files(d, {"metrics.npz": b"new", "extra.md": b"new", MARKER: b'{"run_id": "new"}'})
    # the folder is the earlier run, whole: no file of the new one, no staged leftovers
    assert read_complete(d) == {"run_id": "old"}
    assert sorted(p.name for p in d.iterdir()) == ["agents.md", "metrics.npz", MARKER]
    assert (d / "metrics.npz").read_bytes() == b"old"
    assert [p.name for p in tmp_path.iterdir()] == ["run"]
    monkeypatch.setattr(outputs, "atomic_write", real)
    commit_files(d, {"metrics.npz": b"new", "extra.md": b"new", MARKER: b'{"run_id": "new"}'})
    assert sorted(p.name for p in d.iterdir()) == ["extra.md", "metrics.npz", MARKER]  # no stale agents.md


def test_resume_skips_complete_runs_and_reruns_the_rest(tmp_path):
    specs = grid(["static_density"], ["lloyd"], [0, 1, 2], SHORT)
    first = sweep(specs, "serial", out=tmp_path)
    tasks = [o.task for o in first.outcomes]
    (Path(tasks[1].folder) / MARKER).unlink()           # incomplete: no summary
    (Path(tasks[2].folder) / MARKER).write_text("{")     # half-written: unreadable summary
    stamp = (Path(tasks[0].folder) / MARKER).stat().st_mtime_ns
    again = sweep(specs, "serial", out=tmp_path, resume=True)
    assert [o.status for o in again.outcomes] == ["resumed", "ok", "ok"]
    assert (Path(tasks[0].folder) / MARKER).stat().st_mtime_ns == stamp
    # a different identity in the same folder is not "complete"
    changed = sweep(grid(["static_density"], ["lloyd"], [0], {"sim.duration": 2.0}), "serial",
                    out=tmp_path, resume=True)
    assert changed.outcomes[0].status == "ok"


# --------------------------------------------------------------------------- command line

def cli(*args: str, **kw) -> subprocess.CompletedProcess:
    env = dict(os.environ, CI="1", PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]))
    return subprocess.run([sys.executable, "-m", "maacc_mj.cli", *args], capture_output=True, text=True,
                          env=env, timeout=600, **kw)


def test_cli_grid_sweep_tables_figures_and_report(tmp_path):
    out = tmp_path / "sw"
    p = cli("sweep", "static_density", "--controllers", "lloyd,tvd_d1", "--seeds", "0-1", "--grid",
            "controller.kp=0.5,1", "--set", "sim.duration=3", "--workers", "2", "--out", str(out))
    assert p.returncode == 0, p.stderr
    lines = (out / "sweep.csv").read_text().splitlines()
    assert len(lines) == 9 and lines[0].startswith("run,scenario,controller,controller.kp,seed,status")
    cells = (out / "summary.csv").read_text().splitlines()
    assert len(cells) == 5 and "team_energy_ci_low" in cells[0]
    assert (out / "figures" / "vs_kp.png").stat().st_size > 10_000
    assert (out / "figures" / "energy_vs_coverage.png").exists()
    s = json.loads((out / "static_density-tvd_d1-kp=1-s1" / "summary.json").read_text())
    assert s["controller"] == "tvd_d1" and s["seed"] == 1 and s["parameters"]["kp"] == 1
    assert s["sweep"]["params"] == {"controller.kp": 1}
    assert "| tvd_d1 | 1 | 2 | 0 |" in p.stdout
    before = {f: (out / f).read_text() for f in ("sweep.csv", "summary.csv", "summary.md")}
    for f in before:
        (out / f).unlink()
    r = cli("sweep-report", str(out), "--no-figures")
    assert r.returncode == 0, r.stderr
    assert {f: (out / f).read_text() for f in before} == before
    again = cli("sweep", "static_density", "--out", str(out), "--set", "sim.duration=3")
    assert again.returncode == 2 and "already holds a sweep" in again.stderr


def test_cli_failed_run_is_reported_and_exits_nonzero(tmp_path):
    out = tmp_path / "sw"
    p = cli("sweep", "static_density", "--controllers", f"lloyd,{BOOM}", "--set", "sim.duration=3",
            "--backend", "serial", "--out", str(out), "--no-figures")
    assert p.returncode == 1
    assert "1 run(s) failed" in p.stderr and "boom at t >= 1" in p.stderr
    assert "static_density-tests.sweep_plugins_Boom-s0" in p.stderr  # the run's folder: no ":"
    rows = (out / "sweep.csv").read_text().splitlines()
    assert len(rows) == 3 and sum(",failed," in r for r in rows) == 1


@pytest.mark.slow
def test_cli_interrupt_then_resume_runs_only_the_missing(tmp_path):
    out = tmp_path / "sw"
    args = ["sweep", "static_density", "--controllers", "tests.sweep_plugins:Slow", "--seeds", "0-5",
            "--set", "sim.duration=3", "--workers", "2", "--out", str(out), "--no-figures"]
    env = dict(os.environ, CI="1", MAACC_TEST_SLOW="0.4",
               PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]))
    proc = subprocess.Popen([sys.executable, "-m", "maacc_mj.cli", *args], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=env)
    deadline = time.time() + 240
    while time.time() < deadline and len(list(out.glob(f"*/{MARKER}"))) < 2:
        time.sleep(0.1)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    assert "--resume" in err
    done = sorted(d.name for d in out.iterdir() if d.is_dir() and read_complete(d) is not None)
    assert 2 <= len(done) < 6
    for d in out.iterdir():  # nothing else looks finished
        if d.is_dir() and d.name not in done:
            assert not (d / MARKER).exists()
    p = cli(*args[:-1], "--resume", "--no-figures")
    assert p.returncode == 0, p.stderr
    assert f"({6 - len(done)} ran, {len(done)} already complete)" in p.stdout
    assert all(read_complete(d) is not None for d in out.iterdir() if d.is_dir())


def _main(*argv: str) -> int:
    from maacc_mj.cli import main

    try:
        return main(list(argv))
    except SystemExit as e:  # argparse
        return int(e.code)


@pytest.mark.parametrize("extra, message", [
    (["--seeds", "5-1"], "range 5-1 is empty"),
    (["--seeds", "0-1000000000"], "1000000001 runs"),
    (["--workers", "0"], "positive integer"),
    (["--workers", "-2"], "positive integer"),
    (["--grid", "controller.kp"], "expected KEY=V1,V2"),
    (["--controllers", "energy_efficient", "--grid", "controller.kp=1,2"], "does not take 'kp'"),
    (["--controllers", "no_such_controller"], "not registered"),
    (["--set", "sim.durration=3"], "sim.durration"),
    (["--address", "auto", "--backend", "process"], "needs --backend ray"),
    (["--grid", "sim.duration=10,10000000"], "of memory"),
])
def test_cli_refuses_bad_sweeps_before_anything_runs(tmp_path, capsys, extra, message):
    out = tmp_path / "never"
    t0 = time.perf_counter()
    rc = _main("sweep", "static_density", "--out", str(out), *extra)
    err = capsys.readouterr().err
    assert rc == 2 and message in err, err
    assert not out.exists()
    assert time.perf_counter() - t0 < 10


def test_sweep_help_shows_a_parameter_sweep(capsys):
    assert _main("sweep", "--help") == 0
    text = capsys.readouterr().out
    assert "--grid comms.drop=0.1,0.3,0.5" in text and "--backend" in text and "--resume" in text
