"""Scenario validation as a whole (issue 14, items 5–8): every problem in one pass, each with
its file and key; names that cannot climb out of the results root; binary files; values whose
integrals overflow; one boundary tolerance; warnings for valid-but-suspicious inputs."""
from __future__ import annotations

import copy
import math
import pickle
import warnings
from pathlib import Path

import numpy as np
import pytest

from maacc_mj.geometry import Workspace
from maacc_mj.outputs import safe_component
from maacc_mj.scenario import ScenarioError, load_scenario, parse_scenario
from maacc_mj.schema import ScenarioWarning

ROOT = Path(__file__).resolve().parents[1]
BASE_FILE = ROOT / "scenarios" / "thesis_one_target_linear.toml"



def errors_of(raw: dict, source: str = "bad.toml") -> ScenarioError:
    with pytest.raises(ScenarioError) as info:
        parse_scenario(raw, source)
    return info.value


# --------------------------------------------------------------------------- one pass, every problem

@pytest.mark.parametrize("raw_, missing", [
    ({}, ["name", "workspace", "agents", "sim"]),
    ({"name": "x"}, ["workspace", "agents", "sim"]),
    ({"name": "x", "sim": {"duration": 3.0}}, ["workspace", "agents"]),
])
def test_an_empty_or_nearly_empty_file_lists_every_missing_section(raw_, missing):
    err = errors_of(raw_)
    assert [e.key for e in err.errors] == missing
    for k in missing:
        assert f"\n  {k}: " in str(err)
    assert str(err).startswith(f"bad.toml: {len(missing)} problems:") or len(missing) == 1


def test_problems_in_different_sections_are_reported_together(raw):
    raw["density"]["beta"] = [0.4, -1.0]
    raw["sim"]["durration"] = 3.0          # unknown key
    raw["sim"]["physics_step"] = "fast"    # wrong type, same table
    raw["sensing"]["lambda"] = float("nan")
    raw["agents"]["positions"][2] = [9.0, 9.0]   # outside Ω
    raw["targets"][0]["path"] = "teleport"
    raw["render"] = {"width": 0}
    err = errors_of(raw)
    keys = [e.key for e in err.errors]
    for k in ("density.beta", "sim.durration", "sim.physics_step", "sensing.lambda",
              "agents.positions[2]", "targets[0].path", "render.width"):
        assert k in keys, (k, keys)
    assert all(e.source == "bad.toml" for e in err.errors)
    assert (err.source, err.key, err.reason) == (err.errors[0].source, err.errors[0].key, err.errors[0].reason)
    assert len(str(err).splitlines()) == len(keys) + 1


@pytest.mark.parametrize("section, table", [
    ("comms", {"rnage": 1.0, "latency": "soon"}),
    ("tracking", {"sigmaa": 0.1, "rate": -1.0}),
    ("localization", {"sgima": 0.1, "foo": 1}),
    ("execution", {"mdoe": "distributed", "predict": "guess"}),
])
def test_every_bad_key_of_an_effect_section_is_reported(raw, section, table):
    """The effect sections ([comms], [tracking], [localization], [execution]) report all their
    problems together, like every other table."""
    raw[section] = table
    err = errors_of(raw)
    keys = [e.key for e in err.errors if e.key.startswith(section + ".")]
    assert len(keys) == 2, [e.key for e in err.errors]


def test_every_bad_key_of_one_table_and_every_bad_target(raw):
    raw["render"] = ({"width": -1, "height": "tall", "fps": 0, "colour": "red", "flavour": 1})
    raw["targets"] = [{"path": "linear", "start": [1, 1], "velocity": "fast"},
                      {"path": "static"},
                      {"path": "static", "start": [1, 1], "speed": 3}]
    keys = [e.key for e in errors_of(raw).errors]
    for k in ("render.width", "render.height", "render.fps", "render.colour", "render.flavour",
              "targets[0].velocity", "targets[1].start", "targets[2].speed"):
        assert k in keys, (k, keys)


def test_a_combined_error_pickles_with_every_problem():
    err = errors_of({"name": "x"})
    back = pickle.loads(pickle.dumps(err))
    assert type(back) is ScenarioError and str(back) == str(err)
    assert [(e.source, e.key, e.reason) for e in back.errors] == [(e.source, e.key, e.reason) for e in err.errors]
    single = ScenarioError("f.toml", "sim.duration", "must be positive")
    assert single.errors == [single] and str(pickle.loads(pickle.dumps(single))) == str(single)


def test_a_valid_scenario_still_parses(raw):
    assert parse_scenario(raw, "ok.toml").name == raw["name"]


# --------------------------------------------------------------------------- names and folders

@pytest.mark.parametrize("name", ["../../etc", "/etc/passwd", "a/b", "a\\b", "x\x00y", "tab\there",
                                  "line\nbreak", "\x1b[31mred", ".hidden", "..", "", "  ", "é" * 100])
def test_a_name_that_could_leave_or_hide_in_the_results_root_is_refused(raw, name):
    raw["name"] = name
    err = errors_of(raw)
    assert [e.key for e in err.errors] == ["name"], str(err)


CHARS = ["/", "\\", ":", ".", "..", "\x00", "\n", "\x7f", "\u202e", " ", "a", "é", "-", "~", "$"]


def test_safe_component_stays_one_component_inside_its_root(tmp_path):
    rng = np.random.default_rng(7)
    root = tmp_path.resolve()
    for _ in range(2000):
        text = "".join(rng.choice(CHARS, size=rng.integers(0, 12)))
        c = safe_component(text)
        assert c and c not in (".", "..") and "/" not in c and "\\" not in c and ":" not in c
        assert not any(ord(ch) < 32 or ord(ch) == 127 for ch in c)
        assert (root / c).resolve().parent == root, (text, c)
    assert len(safe_component("x" * 1000).encode()) <= 200


# --------------------------------------------------------------------------- files

def test_a_binary_file_is_named_not_a_decoding_traceback(tmp_path):
    f = tmp_path / "photo.toml"
    f.write_bytes(b"\x89PNG\r\n\x1a\n" + bytes(range(256)))
    with pytest.raises(ScenarioError, match=r"photo.toml: <file>: not a text file.*UTF-8"):
        load_scenario(f)
    with pytest.raises(ScenarioError, match="is a folder"):
        load_scenario(tmp_path)


def test_a_negative_seed_is_a_scenario_error(raw):
    raw["sim"]["seed"] = -1
    assert [e.key for e in errors_of(raw).errors] == ["sim.seed"]


def test_seed_option_refuses_negative():
    from maacc_mj.commands import seed_value

    assert seed_value("7") == 7
    for bad in ("-1", "x", "1.5"):
        with pytest.raises(Exception, match="non-negative integer"):
            seed_value(bad)


# --------------------------------------------------------------------------- values that cannot be integrated

def test_non_finite_target_positions_are_named_with_the_target(raw):
    raw["targets"][0].update(velocity=[1e307, 0.0], on_boundary="leave")
    err = errors_of(raw)
    msgs = {e.key: e.reason for e in err.errors}
    assert "targets[0]" in msgs, str(err)
    assert "targets[0]" in str(err) and ("not finite" in str(err) or "too large" in str(err))


def test_a_path_whose_position_overflows_is_named(raw):
    raw["targets"][0].update(path="oscillating", start=[1e308, 0.0], velocity=[0.0, 0.0], amplitude=1e308,
                             period=7.0, axis="x", on_boundary="leave")
    err = errors_of(raw)
    assert any(e.key == "targets[0]" and "not finite" in e.reason for e in err.errors), str(err)


def test_zero_density_everywhere_is_refused(raw):
    raw["density"]["phi0"] = 0.0
    raw.pop("targets")
    assert [e.key for e in errors_of(raw).errors] == ["density.phi0"]


@pytest.mark.parametrize("edit, key", [
    (lambda r: r["density"].update(phi0=1e308), "density.phi0"),
    (lambda r: r["sensing"].update(mu=1e300), "sensing.mu"),
    (lambda r: r.update(workspace={"vertices": [[0, 0], [1e100, 0], [1e100, 1e100], [0, 1e100]]},
                        agents={"positions": [[1e99, 1e99]]}, targets=[]), "workspace.vertices"),
    (lambda r: r.update(workspace={"vertices": [[0, 0], [1e200, 0], [1e200, 1e200], [0, 1e200]]},
                        agents={"positions": [[1e199, 1e199]]}, targets=[]), "workspace.vertices"),
    (lambda r: r["targets"][0].update(velocity=[1e200, 0.0], on_boundary="leave"), "targets[0]"),
])
def test_values_whose_integrals_overflow_are_blamed_on_their_key(raw, edit, key):
    edit(raw)
    err = errors_of(raw)
    assert key in [e.key for e in err.errors], str(err)
    assert "controller" not in str(err)


# --------------------------------------------------------------------------- the boundary

POLYGONS = {
    "harbour": [(1.0, 0.05), (2.2, 0.05), (3.0, 0.5), (3.0, 2.4), (2.5, 3.0), (1.2, 3.0), (0.05, 2.4), (0.05, 0.4)],
    "rotated 12-gon": (np.c_[np.cos(np.linspace(0, 2 * np.pi, 13)[:-1] + 0.3),
                             np.sin(np.linspace(0, 2 * np.pi, 13)[:-1] + 0.3)] * 123.4 + [17.1, -3.3]).tolist(),
    "km triangle": [(1000.1, 2000.3), (2700.7, 2100.9), (1800.2, 3900.4)],
}


def boundary_points(ws: Workspace) -> np.ndarray:
    v = ws.vertices
    w = np.roll(v, -1, axis=0)
    return np.vstack([v, 0.5 * (v + w), v + 0.37 * (w - v), v + 0.999 * (w - v)])


@pytest.mark.parametrize("name", POLYGONS)
def test_points_on_the_boundary_are_inside_everywhere(raw, name):
    ws = Workspace(POLYGONS[name])
    q = boundary_points(ws)
    assert ws.inside(q).all()
    # a little outside is outside, by a distance far above the tolerance
    out = q + 1e-6 * max(1.0, ws.diameter_scale) * (q - ws.centroid) / np.linalg.norm(q - ws.centroid, axis=1)[:, None]
    assert not ws.inside(out).any()
    assert np.all(ws.distance_outside(out) > 10 * ws.boundary_tol)
    # agents may start exactly there (each vertex / edge point is one scenario), and targets too
    raw["workspace"]["vertices"] = [list(map(float, p)) for p in POLYGONS[name]]
    for p in q[:: max(1, len(q) // 12)]:
        r = copy.deepcopy(raw)
        r["agents"]["positions"] = [list(p), list(ws.centroid)]
        r["targets"] = [{"path": "linear", "start": list(p), "velocity": list(ws.centroid - p)}]
        sc = parse_scenario(r, "edge.toml")
        # a target on ∂Ω moving inward does not stop at once (it counts as inside)
        (path,) = sc.target_paths()
        assert path.exit_time == math.inf or path.exit_time > 0.5


def test_an_agent_outside_names_its_distance(raw):
    raw["agents"]["positions"][1] = [3.5, 1.0]
    err = errors_of(raw)
    assert err.errors[0].key == "agents.positions[1]" and "0.5 m" in err.errors[0].reason


def test_a_target_far_outside_is_a_warning_not_an_error(raw):
    raw["targets"][0]["start"] = [40.0, 40.0]
    with pytest.warns(ScenarioWarning, match=r"targets\[0\]\.start.*outside the workspace"):
        parse_scenario(raw, "far.toml")
    raw["targets"][0]["start"] = [3.5, 3.0]  # outside, but its risk reaches Ω: no warning
    with warnings.catch_warnings():
        warnings.simplefilter("error", ScenarioWarning)
        parse_scenario(raw, "near.toml")


# --------------------------------------------------------------------------- big polygons

def test_a_polygon_with_many_vertices_validates_and_is_exact():
    """(O(k²) pure Python before: 85 s for 5000 vertices; see benchmarks/bench_validation.py)"""
    k = 20000
    a = np.linspace(0.0, 2 * np.pi, k, endpoint=False)
    ws = Workspace(np.c_[np.cos(a), np.sin(a)] * 100.0)
    assert ws.n_vertices == k
    assert ws.area == pytest.approx(0.5 * k * 100.0 ** 2 * np.sin(2 * np.pi / k), rel=1e-12)
    bow = np.c_[np.cos(a), np.sin(a)] * 100.0
    bow[[10, 5000]] = bow[[5000, 10]]
    with pytest.raises(ValueError, match="self-intersecting polygon: edge"):
        Workspace(bow)


def _reference_crossing(v):
    """The old O(k²) check (kept here as the reference)."""
    def orient(a, b, c):
        return (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0])

    def on_seg(a, b, c):
        return min(a[0], b[0]) <= c[0] <= max(a[0], b[0]) and min(a[1], b[1]) <= c[1] <= max(a[1], b[1])

    k = len(v)
    for i in range(k):
        for j in range(i + 2, k):
            if i == 0 and j == k - 1:
                continue
            p1, p2, p3, p4 = v[i], v[(i + 1) % k], v[j], v[(j + 1) % k]
            d1, d2, d3, d4 = orient(p3, p4, p1), orient(p3, p4, p2), orient(p1, p2, p3), orient(p1, p2, p4)
            if (((d1 > 0 > d2) or (d1 < 0 < d2)) and ((d3 > 0 > d4) or (d3 < 0 < d4))) or \
               (d1 == 0 and on_seg(p3, p4, p1)) or (d2 == 0 and on_seg(p3, p4, p2)) or \
               (d3 == 0 and on_seg(p1, p2, p3)) or (d4 == 0 and on_seg(p1, p2, p4)):
                return i, j
    return None


def test_self_intersection_agrees_with_the_reference_on_random_polygons():
    rng = np.random.default_rng(3)
    crossing = 0
    for _ in range(300):
        k = int(rng.integers(4, 9))
        v = rng.integers(0, 5, size=(k, 2)).astype(float)
        if (np.sum((np.roll(v, -1, 0) - v) ** 2, axis=1) == 0).any():
            continue
        ref = _reference_crossing(v)
        try:
            Workspace(v)
            msg = ""
        except ValueError as exc:
            msg = str(exc)
        if ref is not None:
            crossing += 1
            i, j = ref
            assert msg == f"self-intersecting polygon: edge {i}-{(i + 1) % k} crosses edge {j}-{(j + 1) % k}", (v, msg)
        else:
            assert "crosses" not in msg, (v, msg)
    assert crossing > 30
