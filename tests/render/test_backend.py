"""GL back-end choice: MUJOCO_GL honoured, egl→osmesa probing, one clear error otherwise."""
from __future__ import annotations

import os
import subprocess
import sys

import pytest

from maacc_mj.render import backend
from maacc_mj.render.backend import RenderUnavailable, ensure_backend

from . import require_backend

PACKAGES = ("libegl1", "libgl1-mesa-dri", "libosmesa6")


def _clean_env(**extra):
    env = {k: v for k, v in os.environ.items() if k not in ("MUJOCO_GL", "PYOPENGL_PLATFORM")}
    env.update(extra)
    return env


def test_invalid_mujoco_gl_gives_clear_error_in_subprocess():
    code = ("from maacc_mj.render.backend import ensure_backend, RenderUnavailable\n"
            "try:\n    ensure_backend()\nexcept RenderUnavailable as e:\n    print('RU:', e); raise SystemExit(7)\n")
    cp = subprocess.run([sys.executable, "-c", code], env=_clean_env(MUJOCO_GL="nonsense"),
                        capture_output=True, text=True, timeout=60)
    assert cp.returncode == 7, cp.stderr
    assert "MUJOCO_GL='nonsense'" in cp.stdout
    for pkg in PACKAGES:
        assert pkg in cp.stdout


def test_no_working_backend_names_packages(monkeypatch):
    monkeypatch.setattr(backend, "_chosen", None)
    monkeypatch.delenv("MUJOCO_GL", raising=False)
    tried = []

    def broken(name, timeout=backend.PROBE_TIMEOUT):
        tried.append(name)
        return False, f"{name} library not found"

    monkeypatch.setattr(backend, "probe", broken)
    with pytest.raises(RenderUnavailable) as err:
        ensure_backend()
    assert tried == ["egl", "osmesa"]
    msg = str(err.value)
    assert "egl: egl library not found" in msg and "osmesa: osmesa library not found" in msg
    for pkg in PACKAGES:
        assert pkg in msg


def test_requested_backend_that_fails_is_an_error_not_a_fallback(monkeypatch):
    monkeypatch.setattr(backend, "_chosen", None)
    monkeypatch.setenv("MUJOCO_GL", "osmesa")
    monkeypatch.setattr(backend, "probe", lambda name, timeout=0: (False, "no libOSMesa"))
    with pytest.raises(RenderUnavailable, match="MUJOCO_GL=osmesa was requested.*libosmesa6"):
        ensure_backend()


def test_probe_timeout_is_reported_not_hung(monkeypatch):
    monkeypatch.setattr(backend, "_PROBE_CODE", "import time; time.sleep(30)")
    ok, why = backend.probe("egl", timeout=0.5)
    assert not ok and "timed out" in why


@pytest.mark.render
def test_egl_probe_works_here_and_is_chosen():
    name = require_backend()
    assert name in ("egl", "osmesa", "glx", "glfw")
    assert os.environ["MUJOCO_GL"] == name
    ok, why = backend.probe(name)
    assert ok, why


@pytest.mark.render
def test_cli_render_with_bad_backend_exits_cleanly(tmp_path):
    require_backend()
    from maacc_mj.runner import run
    from maacc_mj.scenario import load_scenario

    out = tmp_path / "run"
    run(load_scenario("thesis_one_target_linear", {"sim.duration": 2.0}), out_dir=out, progress=False)
    cp = subprocess.run([sys.executable, "-m", "maacc_mj.cli", "render", str(out)],
                        env=_clean_env(MUJOCO_GL="nonsense"), capture_output=True, text=True, timeout=60)
    assert cp.returncode == 3
    assert "libegl1" in cp.stderr and "libosmesa6" in cp.stderr
    assert "Traceback" not in cp.stderr
    assert not (out / "video.mp4").exists()
