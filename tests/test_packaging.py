"""What the wheel ships (issue 14 item 1), checked from pyproject.toml without building.

The end-to-end check — build the sdist and wheel, install into a fresh venv, run a scenario from
a temporary folder — is ``scripts/check_wheel.sh`` (about a minute; CI runs it).
"""
from __future__ import annotations

import fnmatch
import tomllib
from pathlib import Path

import maacc_mj

ROOT = Path(__file__).resolve().parents[1]
PKG = ROOT / "maacc_mj"
PYPROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text())


def test_package_data_ships_every_non_python_file():
    """Before: assets/xml/*.xml and assets/scenarios/*.toml were not in the wheel."""
    patterns = PYPROJECT["tool"]["setuptools"]["package-data"]["maacc_mj"]
    # the compiled kernels' sources (MANIFEST.in, built by setup.py) and build products are not data
    kernel = {".pyx", ".pxd", ".c", ".so", ".pyd"}
    data = [p.relative_to(PKG).as_posix() for p in PKG.rglob("*")
            if p.is_file() and p.suffix not in (".py", ".pyc") and "__pycache__" not in p.parts
            and not (p.parent.name == "_kernels" and p.suffix in kernel)]
    assert any(d.startswith("assets/xml/") for d in data) and any(d.startswith("assets/scenarios/") for d in data)
    missing = [d for d in data if not any(fnmatch.fnmatch(d, pat) for pat in patterns)]
    assert missing == []
    for sub in ("assets", "data"):  # package data lives in packages setuptools finds
        assert (PKG / sub).is_dir()
    assert (PKG / "assets" / "__init__.py").is_file()


def test_top_level_asset_folders_are_links_into_the_package():
    assert (ROOT / "scenarios").resolve() == PKG / "assets" / "scenarios"
    assert (ROOT / "models" / "xml").resolve() == PKG / "assets" / "xml"


def test_license_is_an_spdx_expression_with_its_file():
    """Before: the table form ``license = {text = ...}`` that setuptools deprecates."""
    project = PYPROJECT["project"]
    assert project["license"] == "MIT"
    assert project["license-files"] == ["LICENSE"]
    text = (ROOT / "LICENSE").read_text()
    assert text.startswith("MIT License") and "maacc-mj developers" in text and "2026" in text
    requires = PYPROJECT["build-system"]["requires"]
    assert any(r.replace(" ", "").startswith("setuptools>=") and int(r.split(">=")[1].split(".")[0]) >= 77
               for r in requires)  # the first setuptools with SPDX license expressions


def test_the_version_is_written_once():
    project = PYPROJECT["project"]
    assert "version" not in project and "version" in project["dynamic"]
    assert PYPROJECT["tool"]["setuptools"]["dynamic"]["version"] == {"attr": "maacc_mj.__version__"}
    assert maacc_mj.__version__.count(".") == 2


def test_the_check_script_exists_and_is_executable():
    script = ROOT / "scripts" / "check_wheel.sh"
    assert script.is_file() and script.stat().st_mode & 0o111
    body = script.read_text()
    assert "maacc-mj run thesis_one_target_linear" in body.replace('"$WORK/venv/bin/maacc-mj"', "maacc-mj")
    assert "summary.json" in body and "venv" in body
