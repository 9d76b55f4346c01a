"""Sweeps on a real multi-node Ray cluster started here (``ray start --head`` + ``ray start
--address``, own temp dir, ports and token; tests/ray_cluster.py): fail fast on a wrong address
or a CPU request no node fits, connect through $RAY_ADDRESS, ship a plug-in from another folder
with --runtime-env (refused with a hint without it), follow a node that joins mid-sweep, and
leave a trace of every lost worker (node, host, pid, attempts, one line per retry)."""
from __future__ import annotations

import csv
import json
import os
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

ray = pytest.importorskip("ray", reason="Ray is not installed (pip install 'maacc-mj[ray]')")

from tests.ray_cluster import ROOT, LocalCluster, free_ports, reset_ray_auth_cache  # noqa: E402

pytestmark = [pytest.mark.ray, pytest.mark.slow, pytest.mark.physics]

PLUGIN = '''from maacc_mj.controllers.lloyd import Lloyd


class Mine(Lloyd):
    name = "mine"
'''


def cli(*args: str, env: dict, cwd: Path, timeout: float = 240) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "maacc_mj.cli", *args], capture_output=True, text=True,
                          env={**env, "CI": "1"}, cwd=cwd, timeout=timeout)


def rows(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


@pytest.fixture(scope="module")
def cluster():
    with LocalCluster(head_cpus=1) as c:
        yield c


def test_a_wrong_address_fails_fast_also_through_RAY_ADDRESS(tmp_path):
    port = free_ports(1)[0]  # nothing listens there
    env = {k: v for k, v in os.environ.items() if not k.startswith("RAY_")}
    env["PYTHONPATH"] = str(ROOT)
    t0 = time.monotonic()
    p = cli("sweep", "static_density", "--address", f"127.0.0.1:{port}", "--out", str(tmp_path / "a"),
            env=env, cwd=tmp_path)
    assert p.returncode == 2 and f"cannot reach the Ray cluster at '127.0.0.1:{port}'" in p.stderr, p.stderr
    assert time.monotonic() - t0 < 15
    # $RAY_ADDRESS with --backend ray and no --address: that cluster is the one joined
    p = cli("sweep", "static_density", "--backend", "ray", "--out", str(tmp_path / "b"),
            env={**env, "RAY_ADDRESS": f"127.0.0.1:{port}"}, cwd=tmp_path)
    assert p.returncode == 2 and f"cannot reach the Ray cluster at '127.0.0.1:{port}'" in p.stderr, p.stderr
    assert "num_cpus" not in p.stderr and not (tmp_path / "b").exists()


def test_cpus_per_run_no_node_fits_is_refused_before_submitting(cluster, tmp_path):
    t0 = time.monotonic()
    p = cli("sweep", "static_density", "--address", cluster.address, "--cpus-per-run", "2",
            "--out", str(tmp_path / "o"), env=cluster.env, cwd=tmp_path)
    assert p.returncode == 2, p.stderr
    assert "--cpus-per-run 2: no node of the Ray cluster can run a run (the largest node has 1" in p.stderr
    assert not (tmp_path / "o" / "sweep.json").exists()  # nothing planned, nothing submitted
    assert time.monotonic() - t0 < 60


def test_plugin_from_another_folder_needs_runtime_env(cluster, tmp_path):
    """The driver imports the plug-in (its folder on the driver's PYTHONPATH); the workers do not
    until --runtime-env ships it. The cluster is joined through $RAY_ADDRESS."""
    plug = tmp_path / "plug"
    (plug / "myplug").mkdir(parents=True)
    (plug / "myplug" / "__init__.py").write_text(PLUGIN)
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    env = {**cluster.env, "PYTHONPATH": os.pathsep.join([str(ROOT), str(plug)]), "RAY_ADDRESS": cluster.address}
    args = ("sweep", "static_density", "--controllers", "myplug:Mine", "--seeds", "0-1", "--set", "sim.duration=2",
            "--backend", "ray", "--no-figures")
    p = cli(*args, "--out", str(tmp_path / "no"), env=env, cwd=elsewhere)
    assert p.returncode == 2, p.stderr
    assert "controller 'myplug:Mine' does not import on the Ray worker on node" in p.stderr, p.stderr
    assert "--runtime-env" in p.stderr and not (tmp_path / "no" / "sweep.json").exists()
    (plug / "runtime_env.yaml").write_text("py_modules:\n  - myplug\n")  # relative to the file
    p = cli(*args, "--out", str(tmp_path / "yes"), "--runtime-env", str(plug / "runtime_env.yaml"),
            env=env, cwd=elsewhere)
    assert p.returncode == 0, p.stderr
    got = rows(tmp_path / "yes" / "sweep.csv")
    assert [r["status"] for r in got] == ["ok", "ok"] and all(r["node"] and r["host"] and r["pid"] for r in got)


def test_a_node_joining_mid_sweep_gets_runs_and_lost_workers_are_traced(cluster, tmp_path, monkeypatch):
    from maacc_mj.sweep import grid, sweep
    from maacc_mj.sweep.ray_backend import PreflightError, RayExecutor

    marker = tmp_path / "killed.pid"
    for k, v in cluster.env.items():
        monkeypatch.setenv(k, v)
    specs = grid(["static_density"], ["tests.sweep_plugins:Slow"], range(6), {"sim.duration": 3.0})
    specs += grid(["static_density"], ["tests.sweep_plugins:KillOnce", "tests.sweep_plugins:KillAlways"], [0],
                  {"sim.duration": 3.0})
    gate = tmp_path / "joined"  # the runs on the head wait for the second node (a slow machine cannot outrun it)
    ex = RayExecutor(cluster.address, runtime_env={"env_vars": {
        "MAACC_TEST_SLOW": "0.5", "MAACC_TEST_WAIT_FOR": str(gate), "MAACC_TEST_KILL_MARKER": str(marker)}})
    try:
        assert ex.capacity == 1
        reports = ex.preflight(["tests.sweep_plugins:Slow"])
        assert len(reports) == 1 and reports[0]["versions"]["maacc_mj"]
        lines: list[str] = []
        out = tmp_path / "sw"
        joined: list[float] = []

        def join() -> None:  # while the sweep runs
            cluster.add_node(2)
            joined.append(time.time())
            gate.touch()

        th = threading.Thread(target=join, daemon=True)
        th.start()
        res = sweep(specs, ex, out=out, max_retries=1, say=lines.append)
        th.join(120)
        assert joined
        assert ex.capacity == 3  # the driver sees the grown cluster
        # a second node in the cluster: the versions check covers it, and refuses a mismatch
        with monkeypatch.context() as m:
            m.setattr("maacc_mj.metrics._versions", lambda: {"maacc_mj": "0.0.1", "mujoco": "0", "numpy": "0",
                                                            "scipy": "0", "python": "0"})
            with pytest.raises(PreflightError, match="pass --allow-mixed-versions"):
                ex.preflight(["lloyd"])
            warned: list[str] = []
            assert len(ex.preflight(["lloyd"], allow_mixed_versions=True, warn=warned.append)) == 2
            assert "maacc_mj 0.2" in warned[0] or "maacc_mj" in warned[0]
    finally:
        ex.shutdown()
        monkeypatch.undo()  # the cluster's token leaves the environment, then Ray's cache of it
        reset_ray_auth_cache()
    by = {o.task.controller.rsplit(":", 1)[-1]: o for o in res.outcomes if "Kill" in o.task.controller}
    slow = [o for o in res.outcomes if o.task.controller.endswith("Slow")]
    assert all(o.status == "ok" for o in slow)
    assert min(o.started for o in slow) < joined[0] < max(o.ended for o in slow), "the node joined after the sweep"
    assert len({o.node for o in res.outcomes if o.ok}) == 2, "the joined node got no runs"
    spans = [(o.started, o.ended) for o in slow]
    most = max(sum(1 for a, b in spans if a <= t < b) for t, _ in spans)
    assert most >= 2, f"at most {most} run(s) at once after a node joined"
    once, always = by["KillOnce"], by["KillAlways"]
    assert once.status == "ok" and once.attempts == 2 and marker.exists()
    assert always.status == "failed" and always.error_type == "WorkerLost" and always.attempts == 2
    assert always.error.startswith("WorkerLost: the worker process died while running it, 2 time(s)")
    assert always.node and always.host and always.pid
    retry = [ln for ln in lines if "lost its worker" in ln]
    assert any(once.task.label in ln and "retrying (2/2)" in ln and "on node" in ln for ln in retry), lines
    failed = json.loads((Path(always.task.folder) / "failed.json").read_text())
    assert failed["attempts"] == 2 and failed["node"] == always.node and failed["pid"] == always.pid
    table = {r["run"]: r for r in rows(out / "sweep.csv")} if (out / "sweep.csv").exists() else None
    assert table is None  # sweep() writes folders; the tables are write_outputs' (below)
    from maacc_mj.sweep import records_of, write_outputs

    write_outputs(out, records_of(res.outcomes), figures=False)
    table = {r["run"]: r for r in rows(out / "sweep.csv")}
    assert table[once.task.label]["attempts"] == "2" and table[once.task.label]["node"] == once.node
    assert table[always.task.label]["status"] == "failed" and table[always.task.label]["pid"] == str(always.pid)
    s = json.loads((Path(slow[0].task.folder) / "summary.json").read_text())
    assert s["sweep"]["worker"]["node"] == slow[0].node and s["versions"]["mujoco"]
