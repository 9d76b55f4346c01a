"""README.md's code blocks are real: the scenario block is a file that loads, the shell lines
parse with the CLI's own parser, and the pure-Python geometry example runs."""
from __future__ import annotations

import re
import shlex
from pathlib import Path

import pytest

from maacc_mj.scenario import load_scenario

ROOT = Path(__file__).resolve().parent.parent
README = (ROOT / "README.md").read_text(encoding="utf-8")
EXAMPLE = ROOT / "examples" / "scenario_example.toml"


def blocks(lang: str) -> list[str]:
    return re.findall(rf"```{lang}\n(.*?)```", README, re.S)


def test_the_scenario_block_is_the_example_file_and_it_loads(tmp_path):
    text = EXAMPLE.read_text(encoding="utf-8")
    assert text in blocks("toml"), "README's scenario block is not examples/scenario_example.toml"
    assert load_scenario(EXAMPLE).name == "example-one-target"
    # with its optional sections switched on, as the file says
    full = tmp_path / "full.toml"
    full.write_text(re.sub(r"(?m)^#~ ?", "", text), encoding="utf-8")
    sc = load_scenario(full)
    assert {"execution", "comms", "faults", "localization", "tracking"} <= set(sc.raw)


def test_every_cli_line_of_the_readme_parses():
    from maacc_mj.cli import build_parser

    parser = build_parser()
    lines = [ln.split("#", 1)[0].strip() for b in blocks("bash") + blocks("sh") for ln in b.splitlines()]
    cmds = [ln for ln in lines if ln.startswith("maacc-mj ")]
    assert len(cmds) >= 8
    for cmd in cmds:
        try:
            parser.parse_args(shlex.split(cmd)[1:])
        except SystemExit as exc:  # argparse's way of failing
            pytest.fail(f"README: `{cmd}` does not parse ({exc})")


def test_the_geometry_example_runs():
    (code,) = [b for b in blocks("python") if "compute_coverage(" in b and "mm.Workspace" in b]
    ns: dict = {}
    exec(compile(code, "README.md", "exec"), ns)  # noqa: S102 - the README's own example
    assert ns["cov"].gen_centroids.shape == (5, 2)


def test_no_references_to_documents_outside_the_repository():
    """DESIGN.md and the internal tracker's issue numbers mean nothing to a reader of a clone."""
    bad = re.compile(r"DESIGN\.md|\b[Ii]ssues? #?\d+")
    paths = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md")), *sorted((ROOT / "maacc_mj").rglob("*.py")),
             *sorted((ROOT / "benchmarks").glob("*.py")), *sorted((ROOT / "scripts").glob("*")),
             *sorted((ROOT / "maacc_mj" / "assets" / "scenarios").glob("*.toml")),
             *sorted((ROOT / "examples").glob("*.py"))]
    hits = [f"{p.relative_to(ROOT)}:{i}" for p in paths if p.is_file()
            for i, line in enumerate(p.read_text(encoding="utf-8").splitlines(), 1) if bad.search(line)]
    assert not hits, hits


def test_make_install_says_what_it_is_doing(tmp_path):
    """``make demo`` on a fresh clone prints each installation step before it (it used to be
    silent for over a minute)."""
    import shutil
    import subprocess

    if shutil.which("make") is None:
        pytest.skip("no make")
    shutil.copy(ROOT / "Makefile", tmp_path / "Makefile")
    (tmp_path / "pyproject.toml").write_text("")
    (tmp_path / "setup.py").write_text("")   # the install stamp depends on it (the compiled kernels)
    out = subprocess.run(["make", "-n", "demo"], cwd=tmp_path, capture_output=True, text=True, check=True).stdout
    steps = [ln for ln in out.splitlines() if ln.startswith("echo")]
    assert len(steps) >= 5, out
    pip = out.index("pip install -q -e")
    assert out.index("[4/4] installing maacc-mj") < pip < out.index("running the thesis's one-target scenario")
