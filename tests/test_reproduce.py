"""``maacc-mj reproduce`` end to end on shortened runs (the full 150 s run is the command line's)."""
from __future__ import annotations

import re
import subprocess
import sys

import pytest

from maacc_mj.commands.reproduce import METHODS, SCENARIOS
from maacc_mj.outputs import load_run
from maacc_mj.reports import thesis_tables


@pytest.fixture(scope="module")
def report_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("reproduce")
    cmd = [sys.executable, "-m", "maacc_mj.cli", "reproduce", "--duration", "10", "--out", str(out),
           "--quiet", "--no-figures"]
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    return out


def test_every_run_and_table_written(report_dir):
    for s in SCENARIOS:
        assert (report_dir / s / "energy_table.md").exists()
        for mk in METHODS:
            d = report_dir / s / mk
            summ, _ = load_run(d)
            assert summ["duration"] == 10.0
            assert (d / "learner_table.md").exists() == mk.startswith(("pi", "nn"))
            if mk.startswith(("pi", "nn")):
                assert "max_are_rel_error" in summ and "skipped_steps" in summ


def test_report_numbers_come_from_the_runs(report_dir):
    text = (report_dir / "REPORT.md").read_text()
    th = thesis_tables()["table_4_5_team_energy"]
    for tk, ref in th.items():
        if not isinstance(ref, dict):
            continue
        line = next(l for l in text.splitlines() if l.startswith(f"| {tk} |"))
        assert f"{ref['maacc_rl_pi']:.4f}" in line and f"{ref['cortes_cvt']:.4f}" in line
    s, _ = load_run(report_dir / "thesis_one_target_linear" / "pi_thesis")
    assert f"{s['team_energy']:.4f}" in text
    s, _ = load_run(report_dir / "thesis_three_targets_linear" / "cortes")
    assert f"{s['team_energy']:.4f}" in text
    for num in ("4.1", "4.2", "4.3", "4.4", "4.5"):
        assert f"Table {num}" in text
    assert "Shortened run" in text
    assert re.search(r"P ⪰ I", text) and "threshold" in text
