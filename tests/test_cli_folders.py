"""Results folders named by what differs: ``--set`` runs do not replace each other, ``run``
refuses to replace another run's folder without ``--force``, and ``render`` writes beside the
run's own video unless ``--overwrite``."""
from __future__ import annotations

import argparse
import json

import pytest

from maacc_mj.cli import main as cli
from maacc_mj.commands.render import default_video
from maacc_mj.commands.run import override_suffix

pytestmark = pytest.mark.physics

SHORT = ["--set", "sim.duration=2", "--no-figures", "--quiet"]


def test_override_suffix_names_the_overrides_or_hashes_them():
    assert override_suffix({}) == ""
    assert override_suffix({"controller.kp": 0.5, "agents.kv": 20.0}) == "-agents.kv=20.0-controller.kp=0.5"
    assert override_suffix({"targets.0.velocity": [0.01, 0]}) == "-targets.0.velocity=[0.01,0]"
    long = {f"controller.k{i}": i for i in range(10)}
    s = override_suffix(long)
    assert s.startswith("-set-") and len(s) == 13 and s == override_suffix(dict(reversed(long.items())))


def test_runs_that_differ_by_set_get_their_own_folders(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert cli(["run", "static_density", *SHORT]) == 0
    assert cli(["run", "static_density", *SHORT, "--set", "controller.kp=0.5"]) == 0
    names = sorted(p.name for p in (tmp_path / "runs").iterdir())
    assert names == ["static-density-lloyd-s0-controller.kp=0.5-sim.duration=2",
                     "static-density-lloyd-s0-sim.duration=2"]
    kp = json.loads((tmp_path / "runs" / names[0] / "summary.json").read_text())["parameters"]["kp"]
    assert kp == 0.5


def test_run_refuses_to_replace_another_runs_folder_without_force(tmp_path, capsys):
    out = str(tmp_path / "r")
    assert cli(["run", "static_density", *SHORT, "--out", out]) == 0
    assert cli(["run", "static_density", *SHORT, "--out", out]) == 0  # the same run again: replaced
    capsys.readouterr()
    assert cli(["run", "static_density", *SHORT, "--set", "controller.kp=0.5", "--out", out]) == 2
    err = capsys.readouterr().err
    assert "holds a run of scenario 'static-density' with another controller.kp" in err and "--force" in err
    assert cli(["run", "static_density", *SHORT, "--set", "controller.kp=0.5", "--out", out, "--force"]) == 0
    assert json.loads((tmp_path / "r" / "summary.json").read_text())["parameters"]["kp"] == 0.5


def test_the_same_plug_in_run_again_replaces_its_folder(tmp_path, capsys):
    """A module:Class run records its class's name; rerunning it is the same run, another
    controller is not."""
    out = str(tmp_path / "p")
    plug = ["--controller", "tests.sweep_plugins:Fast"]
    assert cli(["run", "static_density", *plug, *SHORT, "--out", out]) == 0
    assert cli(["run", "static_density", *plug, *SHORT, "--out", out]) == 0
    capsys.readouterr()
    assert cli(["run", "static_density", "--controller", "lloyd", *SHORT, "--out", out]) == 2
    assert "holds a run of controller" in capsys.readouterr().err


def _ns(**kw):
    base = dict(width=None, height=None, camera=None, fps=None, frames_per_sim_second=None,
                trail_seconds=None, believed_cells=None, overwrite=False)
    return argparse.Namespace(**{**base, **kw})


def test_render_writes_beside_the_runs_video(tmp_path):
    assert default_video(tmp_path, _ns()) == tmp_path / "video.mp4"  # the run has none yet
    (tmp_path / "video.mp4").write_bytes(b"the run's own")
    assert default_video(tmp_path, _ns()) == tmp_path / "video-render.mp4"
    assert default_video(tmp_path, _ns(width=1280, height=960, camera="oblique")) == \
        tmp_path / "video-1280x960-oblique.mp4"
    assert default_video(tmp_path, _ns(overwrite=True)) == tmp_path / "video.mp4"


def test_a_folder_from_an_old_version_without_a_definition_is_replaced(tmp_path):
    out = tmp_path / "r"
    assert cli(["run", "static_density", *SHORT, "--out", str(out)]) == 0
    s = json.loads((out / "summary.json").read_text())
    s.pop("scenario_definition")
    (out / "summary.json").write_text(json.dumps(s))
    assert cli(["run", "static_density", *SHORT, "--out", str(out)]) == 0
