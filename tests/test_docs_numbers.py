"""The figures README.md and docs/ publish are the code's (scripts/docs_numbers.py, ``make docs``).

Three layers: every marked block is exactly the rendering of the cached values in
docs/numbers.json (a hand edit, or a cache updated without re-rendering, fails); every figure
is published and every marker names a figure; and the figures are recomputed — the cheap ones
whole, the 240-run gains study of docs/sweeps.md through a subset of its cells — and must match
the cache within each figure's tolerance (its ``why`` says where the tolerance comes from).
"""
from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


def _load():
    spec = importlib.util.spec_from_file_location("docs_numbers", ROOT / "scripts" / "docs_numbers.py")
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    sys.modules["docs_numbers"] = mod
    spec.loader.exec_module(mod)
    return mod


dn = _load()
CACHE = dn.load_cache()


def test_every_marked_block_is_the_rendering_of_the_cache():
    found = dn.markers()
    assert found, "no docs-numbers markers in README.md or docs/"
    for name, places in found.items():
        assert name in dn.FIGURES, f"{places[0][0].name}: unknown figure {name!r}"
        want = dn.FIGURES[name].render(CACHE["figures"][name]["values"])
        for doc, text in places:
            assert text == want, (f"{doc.relative_to(ROOT)}: figure {name!r} is not what docs/numbers.json "
                                  f"renders to; run `make docs`\n  published: {text!r}\n  rendered:  {want!r}")


def test_every_figure_is_published_and_cached():
    assert sorted(dn.FIGURES) == sorted(dn.markers())
    assert sorted(CACHE["figures"]) == sorted(dn.FIGURES)
    assert CACHE["computed_on"]["processor"]  # the cache says where it was computed


def test_differences_honours_the_tolerance():
    assert dn.differences({"a": 1.0}, {"a": 1.0005}, 1e-3, 0.0) == []
    assert dn.differences({"a": 1.0}, {"a": 1.002}, 1e-3, 0.0) == ["/a: 1.0 → 1.002"]
    assert dn.differences({"a": None}, {"a": 3.0}, 1e-3, 1.0) == ["/a: None → 3.0"]
    assert dn.differences({"a": {"b": 2}}, {"a": {}}, 0, 0) == ["/a/b: missing"]
    # lists element by element, with the figure's tolerance (round-off in a list is no move)
    assert dn.differences({"a": [1.0, 2.0]}, {"a": [1.0005, 2.0]}, 1e-3, 0.0) == []
    assert dn.differences({"a": [1.0, 2.0]}, {"a": [1.0, 2.01]}, 1e-3, 0.0) == ["/a[1]: 2.0 → 2.01"]
    assert dn.differences({"a": [1.0, 2.0]}, {"a": [1.0]}, 1e-3, 0.0) == ["/a: 2 values → 1"]


def test_a_stale_number_is_caught(tmp_path, monkeypatch):
    """The known stale figure of the README (NN column 2.8399) fails the block check."""
    doc = tmp_path / "README.md"
    good = dn.FIGURES["thesis-energy-table"].render(CACHE["figures"]["thesis-energy-table"]["values"])
    doc.write_text(f"x <!-- docs-numbers:thesis-energy-table -->{good.replace('2.2988', '2.8399')}"
                   "<!-- /docs-numbers --> y\n", encoding="utf-8")
    monkeypatch.setattr(dn, "ROOT", tmp_path)
    (_, text), = dn.markers()["thesis-energy-table"]
    assert text != good
    dn.rewrite(CACHE)  # make docs puts it right
    (_, text), = dn.markers()["thesis-energy-table"]
    assert text == good


CHEAP = [n for n, f in dn.FIGURES.items() if f.cheap]


@pytest.mark.physics
@pytest.mark.parametrize("name", CHEAP)
def test_cheap_figures_recompute(name):
    f = dn.FIGURES[name]
    got = f.compute()
    d = dn.differences(CACHE["figures"][name]["values"], got, f.rtol, f.atol)
    assert not d, f"{name} moved ({f.why}): {d}; run `make docs` if on purpose"


@pytest.mark.physics
def test_the_gains_study_subset_recomputes():
    f = dn.FIGURES["gains-tables"]
    cached = CACHE["figures"]["gains-tables"]["values"]["cells"]
    got = f.subset()["cells"]
    assert len(got) == 4
    for key, cell in got.items():
        d = dn.differences({k: cached[key][k] for k in cell}, cell, f.rtol, f.atol)
        assert not d, f"gains study cell {key} moved ({f.why}): {d}; run `make docs`"


def test_the_kv2000_run_records_its_clamp():
    v = CACHE["figures"]["kv2000"]["values"]
    assert v["clamped"] > 0 and v["bound"] < 1.0  # the default-step stiff actuator run is clamped


@pytest.mark.physics
def test_summary_records_clamped_commands():
    import warnings

    from maacc_mj.guards import SpeedLimitWarning
    from maacc_mj.runner import run
    from maacc_mj.scenario import load_scenario

    with pytest.warns(SpeedLimitWarning):
        s = run(load_scenario("thesis_one_target_linear", {"agents.kv": 2000.0, "sim.duration": 3.0}),
                "cortes", progress=False).summary
    assert s["clamped"] is True and s["clamping"]["commands"] > 0 and s["clamping"]["first_t"] == 0.0
    assert s["clamping"]["speed_bound"] == pytest.approx(0.4)
    with warnings.catch_warnings():
        warnings.simplefilter("error", SpeedLimitWarning)
        s = run(load_scenario("thesis_one_target_linear", {"sim.duration": 3.0}), "cortes", progress=False).summary
    assert s["clamped"] is False and s["clamping"] == {"commands": 0, "first_t": None, "speed_bound": 4.0}


@pytest.mark.physics
def test_the_lossy_radio_study_subset_recomputes():
    f = dn.FIGURES["faults-drops"]
    cached = CACHE["figures"]["faults-drops"]["values"]
    got = f.subset()
    d = dn.differences({"settling0": cached["settling"][0], "perfect": cached["perfect"]}, got, f.rtol, f.atol)
    assert not d, f"faults-drops moved ({f.why}): {d}; run `make docs`"


@pytest.mark.physics
def test_the_bundled_fault_scenarios_subset_recomputes():
    f = dn.FIGURES["faults-bundled"]
    cached = CACHE["figures"]["faults-bundled"]["values"]
    got = f.subset()
    d = dn.differences({"loss": cached["loss"]}, got, f.rtol, f.atol)
    assert not d, f"faults-bundled moved ({f.why}): {d}; run `make docs`"


@pytest.mark.physics
def test_the_128_agent_ascent_study_subset_recomputes():
    f = dn.FIGURES["ascent-128"]
    cached = CACHE["figures"]["ascent-128"]["values"]
    got = f.subset()
    d = dn.differences({k: cached[k] for k in got}, got, f.rtol, f.atol)
    assert not d, f"ascent-128 moved ({f.why}): {d}; run `make docs`"


@pytest.mark.physics
def test_the_partition_accuracy_subset_recomputes():
    """Configuration 0 of the three (both workspaces, every n and rtol), ≈ 5 s."""
    f = dn.FIGURES["partition-accuracy"]
    cached = CACHE["figures"]["partition-accuracy"]["values"]["cases"]
    got = f.subset()["cases"]
    assert len(got) == 25
    d = dn.differences({k: cached[k] for k in got}, got, f.rtol, f.atol)
    assert not d, f"partition-accuracy moved ({f.why}): {d}; run `make docs`"


@pytest.mark.physics
def test_the_geodesic_accuracy_subset_recomputes():
    """The geodesic partition's element counts at rtol 1e-3 and 1e-4 (the errors need the slow
    rtol = 1e-10 reference: `make docs`)."""
    f = dn.FIGURES["geodesic-accuracy"]
    cached = CACHE["figures"]["geodesic-accuracy"]["values"]
    got = f.subset()
    d = dn.differences({rt: {k: cached[rt][k] for k in e} for rt, e in got.items()}, got, 0.0, 0.0)
    assert not d, f"geodesic-accuracy moved ({f.why}): {d}; run `make docs`"


@pytest.mark.physics
def test_the_otter_coverage_subset_recomputes():
    """One of the seven 300-s five-Otter runs (harbour_otter_static in a 0.3 m/s current, the
    estimated feed-forward), ≈ 2 s."""
    f = dn.FIGURES["otter-coverage"]
    cached = CACHE["figures"]["otter-coverage"]["values"]
    got = f.subset()
    assert len(got) == 1
    d = dn.differences({k: cached[k] for k in got}, got, f.rtol, f.atol)
    assert not d, f"otter-coverage moved ({f.why}): {d}; run `make docs`"
