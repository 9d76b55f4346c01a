"""The Ray back-end on a real local Ray instance (``ray.init(num_cpus=2)``, started and stopped
here): the numbers of serial runs bit for bit, failed runs as rows, and a worker killed with
SIGKILL in the middle of a run retried until the sweep completes."""
from __future__ import annotations

import os
from pathlib import Path

import pytest

ray = pytest.importorskip("ray", reason="Ray is not installed (pip install 'maacc-mj[ray]')")

from maacc_mj.sweep import grid, sweep  # noqa: E402
from maacc_mj.sweep.ray_backend import RayExecutor  # noqa: E402
from tests.ray_cluster import reset_ray_auth_cache  # noqa: E402
from tests.sweep_plugins import KILL_MARKER  # noqa: E402
from tests.test_sweep import BOOM, SHORT, assert_same_runs, load_npz, small_specs  # noqa: E402

pytestmark = [pytest.mark.ray, pytest.mark.physics]

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def ray_instance(tmp_path_factory):
    """A local Ray instance whose workers can import the test plug-ins and see the kill marker."""
    marker = tmp_path_factory.mktemp("ray") / "killed.pid"
    saved = {k: os.environ.get(k) for k in ("PYTHONPATH", KILL_MARKER)}
    os.environ["PYTHONPATH"] = os.pathsep.join(p for p in (str(ROOT), saved["PYTHONPATH"]) if p)
    os.environ[KILL_MARKER] = str(marker)  # workers inherit the environment of ray.init
    reset_ray_auth_cache()  # a token cached by an earlier test's cluster is not this instance's
    ray.init(num_cpus=2, include_dashboard=False, logging_level="WARNING")
    try:
        yield marker
    finally:
        ray.shutdown()
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def test_cli_ray_backend_starts_and_stops_its_own_instance(tmp_path):
    """``--backend ray`` without an address: a local instance with --workers CPUs, shut down after."""
    import json

    from tests.test_sweep import cli

    assert not ray.is_initialized()
    out = tmp_path / "sw"
    p = cli("sweep", "static_density", "--controllers", f"lloyd,{BOOM}", "--seeds", "0-1", "--set",
            "sim.duration=3", "--backend", "ray", "--workers", "2", "--out", str(out), "--no-figures")
    assert p.returncode == 1, p.stderr  # the failing controller's runs
    rows = (out / "sweep.csv").read_text().splitlines()
    assert len(rows) == 5 and sum(",failed," in r for r in rows) == 2 and sum(",ok," in r for r in rows) == 2
    s = json.loads((out / "static_density-lloyd-s1" / "summary.json").read_text())
    assert s["seed"] == 1 and s["sweep"]["label"] == "static_density-lloyd-s1"


def test_ray_equals_serial_bit_for_bit(ray_instance, tmp_path):
    specs = small_specs()
    serial = sweep(specs, "serial", out=tmp_path / "serial")
    ex = RayExecutor(cpus_per_run=1)
    assert ex.capacity == 2
    on_ray = sweep(specs, ex, out=tmp_path / "ray")
    assert on_ray.ok, [(o.task.label, o.error) for o in on_ray.outcomes if not o.ok]
    assert_same_runs(serial, on_ray)
    assert {o.host for o in on_ray.outcomes} and all(o.task_time for o in on_ray.outcomes)


def test_ray_failing_controller_is_a_row(ray_instance, tmp_path):
    res = sweep(grid(["static_density"], ["lloyd", BOOM], [0, 1], SHORT), RayExecutor(), out=tmp_path)
    assert [o.status for o in res.outcomes] == ["ok", "ok", "failed", "failed"]
    assert all(o.error_type == "ControllerError" and "boom at t >= 1" in o.error for o in res.failures)


def test_ray_worker_killed_mid_run_is_retried(ray_instance, tmp_path):
    marker = ray_instance
    assert not marker.exists()
    specs = grid(["static_density"], ["lloyd", "tests.sweep_plugins:KillOnce"], [0, 1], SHORT)
    res = sweep(specs, RayExecutor(max_retries=2), out=tmp_path)
    assert marker.exists(), "no worker was killed"
    assert res.ok, [(o.task.label, o.error) for o in res.outcomes]
    by = {(o.task.controller, o.task.seed): o for o in res.outcomes}
    killed_pid = int(marker.read_text())
    assert killed_pid != os.getpid()
    for seed in (0, 1):  # the retried run gives the numbers of the same law run undisturbed
        a = load_npz(by[("lloyd", seed)].task.folder)
        b = load_npz(by[("tests.sweep_plugins:KillOnce", seed)].task.folder)
        assert all(a[k].tobytes() == b[k].tobytes() for k in a)
