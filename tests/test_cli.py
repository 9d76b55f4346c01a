"""The command line, run as a user would (subprocess of the installed console script)."""
from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

pytestmark = pytest.mark.physics


def cli(*args: str, cwd=None) -> subprocess.CompletedProcess:
    env = dict(os.environ, CI="1")
    return subprocess.run([sys.executable, "-m", "maacc_mj.cli", *args], capture_output=True,
                          text=True, cwd=cwd, env=env, timeout=300)


def test_list_shows_controllers_and_scenarios():
    p = cli("list")
    assert p.returncode == 0, p.stderr
    for name in ("lloyd", "energy_efficient", "cortes", "tvd_c", "tvd_d1",
                 "thesis_one_target_linear", "static_density"):
        assert name in p.stdout


def test_run_with_overrides_writes_a_results_folder(tmp_path):
    out = tmp_path / "r"
    p = cli("run", "thesis_one_target_linear", "--set", "controller.kp=0.5", "--set", "sim.duration=5",
            "--out", str(out), "--no-figures", "--seed", "3")
    assert p.returncode == 0, p.stderr
    s = json.loads((out / "summary.json").read_text())
    assert s["parameters"]["kp"] == 0.5 and s["duration"] == 5.0 and s["seed"] == 3
    assert "team energy" in p.stdout


def test_bad_override_fails_before_running(tmp_path):
    out = tmp_path / "r"
    p = cli("run", "thesis_one_target_linear", "--set", "sim.duratoin=5", "--out", str(out))
    assert p.returncode == 2
    assert "sim.duratoin" in p.stderr and "did you mean 'duration'" in p.stderr
    assert not out.exists()


def test_unknown_controller_is_named(tmp_path):
    p = cli("run", "thesis_one_target_linear", "--controller", "no_such_ctrl", "--out", str(tmp_path / "r"))
    assert p.returncode == 2 and "no_such_ctrl" in p.stderr


def test_module_class_controller(tmp_path):
    p = cli("run", "static_density", "--controller", "maacc_mj.controllers.lloyd:Lloyd",
            "--set", "sim.duration=3", "--out", str(tmp_path / "r"), "--no-figures")
    assert p.returncode == 0, p.stderr
    assert json.loads((tmp_path / "r" / "summary.json").read_text())["controller"] == "lloyd"


def test_unknown_gl_backend_is_one_clear_line(tmp_path):
    env = dict(os.environ, CI="1", MUJOCO_GL="nonsense")
    p = subprocess.run([sys.executable, "-m", "maacc_mj.cli", "run", "static_density", "--out",
                        str(tmp_path / "r")], capture_output=True, text=True, env=env, timeout=120)
    assert p.returncode == 3
    assert "MUJOCO_GL='nonsense'" in p.stderr and "egl" in p.stderr
    assert "Traceback" not in p.stderr
