"""Shared test configuration and the test lanes.

* Every test that runs MuJoCo is marked ``physics`` here, at collection, from what its module
  uses (the world, the loop, the runner, the envs, the CLI in a subprocess, the plant probe,
  the ``maacc_run`` fixture); ``make test-fast`` runs ``-m "not physics"``. A guard fixture
  makes the marking trustworthy: a test that builds a :class:`~maacc_mj.world.World` without
  the mark fails, naming itself.
* ``pytester`` tests the ``maacc_mj.testing`` plugin (itself loaded through its ``pytest11``
  entry point, so its fixtures ``maacc_run`` / ``maacc_scenario`` are available everywhere).
"""
from __future__ import annotations

import re
from pathlib import Path

import pytest

pytest_plugins = ["pytester"]

#: a module mentioning any of these runs MuJoCo in its tests
_PHYSICS_USES = re.compile(
    r"maacc_mj\.(world|loop|runner|plant|envs|cli|sweep|viewer|vehicles)\b|\bimport mujoco\b|"
    r"\bmaacc_run\b|\brun_case\b|maacc-mj\b|from maacc_mj import .*\b(run|World|ClosedLoop)\b|"
    r"\bmm\.run\(|\bpytester\b|render_run|FrameRenderer")
_module_uses: dict[Path, bool] = {}


def _uses_physics(path: Path) -> bool:
    if path not in _module_uses:
        _module_uses[path] = bool(_PHYSICS_USES.search(path.read_text(encoding="utf-8")))
    return _module_uses[path]


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    for item in items:
        path = Path(str(item.fspath))
        if path.suffix == ".py" and _uses_physics(path):
            item.add_marker(pytest.mark.physics)


@pytest.fixture(autouse=True)
def _physics_mark_is_true(request: pytest.FixtureRequest, monkeypatch: pytest.MonkeyPatch):
    """Fail a test that builds a MuJoCo world but is not marked ``physics``."""
    if request.node.get_closest_marker("physics") is not None:
        yield
        return
    import maacc_mj.world as world_mod

    original = world_mod.World.__init__

    def guarded(self, *args, **kwargs):
        raise AssertionError(f"{request.node.nodeid} builds a MuJoCo World but is not marked "
                             "'physics': extend tests/conftest.py::_PHYSICS_USES or mark it")

    monkeypatch.setattr(world_mod.World, "__init__", guarded)
    yield
    monkeypatch.setattr(world_mod.World, "__init__", original)


@pytest.fixture()
def raw() -> dict:
    """The thesis scenario ``thesis_one_target_linear`` as its raw TOML table (a fresh copy)."""
    import tomllib

    from maacc_mj.resources import bundled_scenario_files

    with bundled_scenario_files()["thesis_one_target_linear"].open("rb") as fh:
        return tomllib.load(fh)
