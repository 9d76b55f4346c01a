"""Sweep behaviours that need no Ray cluster: the trace of a lost worker on the process pool
(the same failure row as on Ray), verified resume, a changed plan refused, duplicate runs run
once, hung runs as failed rows, progress lines off a terminal, a run's warnings named, speed
clamps and the true error in the tables, runtime environments from files and sweep files."""
from __future__ import annotations

import csv
import io
import json
import warnings
from pathlib import Path

import pytest

from maacc_mj.schema import ScenarioError
from maacc_mj.sweep import grid, records_of, resolve, sweep, write_outputs
from maacc_mj.sweep.execute import _Progress
from maacc_mj.sweep.ray_backend import compare_versions, load_runtime_env
from maacc_mj.sweep.spec import DuplicateRunsWarning
from maacc_mj.sweep.sweepfile import parse_sweep
from tests.test_sweep import SHORT, cli

physics = pytest.mark.physics


def rows(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


@physics
def test_process_pool_lost_worker_is_traced_like_on_ray(tmp_path):
    lines: list[str] = []
    specs = grid(["static_density"], ["lloyd", "tests.sweep_plugins:KillAlways"], [0], SHORT)
    res = sweep(specs, "process", workers=2, out=tmp_path, max_retries=1, say=lines.append)
    ok, lost = res.outcomes
    assert ok.status == "ok" and ok.pid and ok.host and ok.started < ok.ended
    # started 2 times (alone in the pool both times) or 3 (first beside lloyd, when it is not charged)
    assert lost.status == "failed" and lost.error_type == "WorkerLost" and lost.attempts in (2, 3)
    # the same words as the Ray back-end's (tests/test_sweep_cluster.py)
    assert lost.error.startswith("WorkerLost: the worker process died while running it, 2 time(s)")
    assert lost.host and lost.pid, "the dead worker is named"
    assert any(f"run {lost.task.label} lost its worker (on host" in ln and "retrying (2/2)" in ln for ln in lines)
    failed = json.loads((Path(lost.task.folder) / "failed.json").read_text())
    assert failed["attempts"] == lost.attempts and failed["pid"] == lost.pid and failed["error_type"] == "WorkerLost"
    write_outputs(tmp_path, records_of(res.outcomes), figures=False)
    table = {r["run"]: r for r in rows(tmp_path / "sweep.csv")}
    assert table[lost.task.label]["pid"] == str(lost.pid) and table[lost.task.label]["attempts"] == str(lost.attempts)


@physics
def test_resume_verifies_files_and_says_ok(tmp_path):
    specs = grid(["static_density"], ["lloyd"], [0, 1], SHORT)
    first = sweep(specs, "serial", out=tmp_path)
    s = json.loads((Path(first.outcomes[0].task.folder) / "summary.json").read_text())
    assert s["files"]["metrics.npz"]["size"] > 0 and len(s["files"]["metrics.npz"]["sha256"]) == 64
    npz = Path(first.outcomes[0].task.folder) / "metrics.npz"
    npz.write_bytes(npz.read_bytes()[:100])  # truncated beside an intact summary.json
    from maacc_mj.sweep.report import collect

    assert sorted(r["status"] for r in collect(tmp_path)) == ["missing", "ok"]  # sweep-report does not trust it
    lines: list[str] = []
    again = sweep(specs, "serial", out=tmp_path, resume=True, say=lines.append)
    assert [o.status for o in again.outcomes] == ["ok", "resumed"]
    assert any("metrics.npz has 100 bytes" in ln and "running it again" in ln for ln in lines), lines
    write_outputs(tmp_path, records_of(again.outcomes), figures=False)
    assert [r["status"] for r in rows(tmp_path / "sweep.csv")] == ["ok", "ok"]  # as sweep-report says
    r = cli("sweep-report", str(tmp_path), "--no-figures")
    assert r.returncode == 0 and [r["status"] for r in rows(tmp_path / "sweep.csv")] == ["ok", "ok"]


@physics
def test_resume_with_a_changed_set_is_refused_unless_forced(tmp_path):
    out = tmp_path / "sw"
    base = ("sweep", "static_density", "--controllers", "lloyd", "--out", str(out), "--no-figures", "--backend",
            "serial")
    assert cli(*base, "--set", "sim.duration=2").returncode == 0
    p = cli(*base, "--set", "sim.duration=3", "--resume")
    assert p.returncode == 2 and "--set sim.duration: was 2, now 3" in p.stderr and "--force" in p.stderr, p.stderr
    p = cli(*base, "--set", "sim.duration=3", "--resume", "--force")
    assert p.returncode == 0, p.stderr
    assert json.loads((out / "static_density-lloyd-s0" / "summary.json").read_text())["duration"] == 3.0


def test_duplicate_runs_are_run_once_with_a_warning():
    specs = grid(["static_density"], ["lloyd", "lloyd"], [0], SHORT, params={"controller.kp": [1, 1.0, 2]})
    with pytest.warns(DuplicateRunsWarning, match="named twice and run once"):
        tasks = resolve(specs)
    assert len(tasks) == 2 and len({t.run_id for t in tasks}) == 2
    assert sorted(t.params["controller.kp"] for t in tasks) == [1, 2]
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert len(resolve(grid(["static_density"], ["lloyd", "cortes"], [0], SHORT))) == 2


@physics
@pytest.mark.parametrize("backend", ["serial", "process"])
def test_hung_runs_are_failed_rows_and_the_sweep_goes_on(tmp_path, backend):
    specs = grid(["static_density"], ["lloyd", "tests.sweep_plugins:Hang"], [0], SHORT)
    res = sweep(specs, backend, workers=2, out=tmp_path / "act", act_timeout=1.0)
    assert [o.status for o in res.outcomes] == ["ok", "failed"]
    assert res.outcomes[1].error_type == "ControllerError" and "time limit of 1 s" in res.outcomes[1].error
    res = sweep(specs, backend, workers=2, out=tmp_path / "run", run_timeout=4.0)
    assert [o.status for o in res.outcomes] == ["ok", "failed"]
    assert res.outcomes[1].error_type == "RunTimeout" and "wall-time limit of 4 s" in res.outcomes[1].error
    assert res.outcomes[1].task_time < 30


def test_progress_lines_off_a_terminal():
    buf = io.StringIO()
    bar = _Progress(5, enabled=False, every=0.001, stream=buf)
    import time

    time.sleep(0.01)
    bar.update(ok=True, running=2)
    assert "maacc-mj sweep: 1/5 runs finished (1 ok, 0 failed), 2 running" in buf.getvalue()
    quiet = io.StringIO()
    _Progress(5, enabled=False, every=None, stream=quiet).update(ok=True, running=1)
    assert quiet.getvalue() == ""


@physics
def test_warnings_are_named_and_clamps_are_in_the_tables(tmp_path):
    lines: list[str] = []
    specs = grid(["static_density"], ["tests.sweep_plugins:Warns", "tests.sweep_plugins:Fast", "lloyd"], [0], SHORT)
    res = sweep(specs, "process", workers=2, out=tmp_path, say=lines.append)
    warns, fast, plain = res.outcomes
    assert any(ln.startswith(f"maacc-mj sweep: run {warns.task.label}: warning: UserWarning: the gain looks large")
               for ln in lines), lines
    assert any(f"run {fast.task.label}: warning: SpeedLimitWarning" in ln for ln in lines), lines
    assert fast.summary["clamped"] is True and plain.summary["clamped"] is False
    write_outputs(tmp_path, records_of(res.outcomes), figures=False)
    table = {r["run"]: r for r in rows(tmp_path / "sweep.csv")}
    assert table[fast.task.label]["clamped"] == "True" and table[plain.task.label]["clamped"] == "False"
    cells = {r["controller"]: r for r in rows(tmp_path / "summary.csv")}
    assert cells["tests.sweep_plugins:Fast"]["clamped"] == "1" and cells["lloyd"]["clamped"] == "0"
    assert "| clamped |" in (tmp_path / "summary.md").read_text().replace("| n | failures | clamped |", "| clamped |")


@physics
def test_true_error_beside_the_believed_when_nobody_hears_anybody(tmp_path):
    specs = grid(["thesis_one_target_lossy_comms"], ["lloyd"], [0], {"sim.duration": 4.0, "comms.range": 1e-9})
    res = sweep(specs, "serial", out=tmp_path)
    assert res.ok, res.outcomes[0].error
    write_outputs(tmp_path, records_of(res.outcomes), figures=False)
    (row,) = rows(tmp_path / "sweep.csv")
    believed, true = float(row["final_max_error"]), float(row["true_final_max_error"])
    eff = res.outcomes[0].summary["effects"]
    assert true == eff["true_final_max_error"] != believed  # what the physics did, beside the belief
    assert float(row["H_norm_true_final"]) == eff["H_norm_true_final"]
    md = (tmp_path / "summary.md").read_text()
    assert "true_final_max_error" in md and "H_norm_true_final" in md and "what the physics did" in md


def test_runtime_env_inline_file_and_sweep_file(tmp_path):
    assert load_runtime_env('{"env_vars": {"A": "1"}}') == {"env_vars": {"A": "1"}}
    (tmp_path / "env.yaml").write_text("working_dir: plug\npy_modules: [mods/a, /abs/b]\n")
    env = load_runtime_env(str(tmp_path / "env.yaml"))
    assert env["working_dir"] == str((tmp_path / "plug").resolve())  # relative to the file
    assert env["py_modules"] == [str((tmp_path / "mods" / "a").resolve()), "/abs/b"]
    with pytest.raises(ValueError, match="neither inline JSON nor a file"):
        load_runtime_env("nope.yaml")
    with pytest.raises(ValueError, match="not valid JSON"):
        load_runtime_env("{oops")
    raw = {"scenarios": ["static_density"], "runtime_env": {"working_dir": "plug"}}
    with pytest.raises(ScenarioError, match="runtime_env.*--allow-code"):
        parse_sweep(raw, "s.toml", base=tmp_path)
    sf = parse_sweep(raw, "s.toml", base=tmp_path, allow_code=True)
    assert sf.execution["runtime_env"]["working_dir"] == str((tmp_path / "plug").resolve())


def test_versions_compared_per_node():
    driver = {"maacc_mj": "0.2.0", "mujoco": "3.1", "numpy": "2.0", "scipy": "1.1", "python": "3.11.7"}
    same = {"node": "a" * 56, "host": "h1", "versions": dict(driver)}
    other = {"node": "b" * 56, "host": "h2", "versions": {**driver, "numpy": "1.26"}}
    assert compare_versions(driver, [same]) == []
    (line,) = compare_versions(driver, [same, other])
    assert "host h2" in line and "numpy 1.26 (driver: 2.0)" in line and "mujoco" not in line


def test_partly_failed_points_say_so_in_the_figures():
    from maacc_mj.sweep.figures import failure_notes

    def rec(status, kp, seed):
        return {"scenario": "s", "controller": "lloyd", "params": {"controller.kp": kp}, "status": status,
                "seed": seed}

    recs = [rec("ok", 1, 0), rec("failed", 1, 1), rec("ok", 2, 0), rec("ok", 2, 1)]
    assert failure_notes(recs, "controller.kp") == {("s", "lloyd", 1): "n=1, 1 failed"}
    assert failure_notes(recs, None) == {("s", "lloyd", "lloyd"): "n=3, 1 failed"}


@physics
def test_sweep_act_timeout_takes_the_runs_range(tmp_path, capsys):
    """--act-timeout 0 is "no limit" as for a run; above the runs' maximum it is refused before
    any run starts (not a failure in every worker)."""
    from maacc_mj.cli import main as cli

    base = ["sweep", "static_density", "--controllers", "lloyd", "--seeds", "0", "--backend", "serial",
            "--set", "sim.duration=1", "--no-figures"]
    assert cli([*base, "--act-timeout", "0", "--out", str(tmp_path / "a")]) == 0
    capsys.readouterr()
    assert cli([*base, "--act-timeout", "1e7", "--out", str(tmp_path / "b")]) == 2
    assert "--act-timeout" in capsys.readouterr().err and not (tmp_path / "b" / "sweep.csv").exists()
