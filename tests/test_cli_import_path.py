"""``--controller my_pkg.ctrl:MyController`` from the command line finds ``my_pkg`` in the
current folder, as ``python -m`` would, although the ``maacc-mj`` script's path lacks it."""
from __future__ import annotations

import os
import sys

import pytest

from maacc_mj.cli import main as cli

pytestmark = pytest.mark.physics

CTRL = '''
class MyController:
    def __init__(self, *, kp=1.0): self.kp = kp
    def reset(self, context): pass
    def act(self, obs): return self.kp * obs.errors()
'''


def test_module_class_from_the_current_folder(tmp_path, monkeypatch, capsys):
    pkg = tmp_path / "my_pkg_here"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    (pkg / "ctrl.py").write_text(CTRL)
    monkeypatch.chdir(tmp_path)
    # as under the console script: neither "" nor the current folder is on the path
    monkeypatch.setattr(sys, "path", [p for p in sys.path if p not in ("", os.getcwd(), str(tmp_path))])
    monkeypatch.delitem(sys.modules, "my_pkg_here", raising=False)
    monkeypatch.delitem(sys.modules, "my_pkg_here.ctrl", raising=False)
    try:
        rc = cli(["run", "static_density", "--controller", "my_pkg_here.ctrl:MyController",
                  "--set", "sim.duration=2", "--set", "controller.kp=2", "--no-figures", "--quiet"])
        assert rc == 0, capsys.readouterr().err
        assert "static-density / my_pkg_here.ctrl:MyController" in capsys.readouterr().out
    finally:
        sys.modules.pop("my_pkg_here.ctrl", None)
        sys.modules.pop("my_pkg_here", None)


def test_a_registered_name_does_not_touch_the_path(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    path = [p for p in sys.path if p not in ("", str(tmp_path))]
    monkeypatch.setattr(sys, "path", list(path))
    assert cli(["run", "static_density", "--set", "sim.duration=1", "--no-figures", "--quiet"]) == 0
    assert sys.path == path
