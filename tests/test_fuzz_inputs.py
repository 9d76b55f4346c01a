"""Hostile inputs, round two (issue 23): a few hundred generated bad values for every key of the
effects (``[execution]``, ``[comms]``, ``[[faults]]``, ``[localization]``, ``[tracking]``), the
Otter's ``[agents]`` keys, the new ``[sim]`` limits, ``maacc-mj maneuver``'s options, the
environments' constructors and damaged results folders.

Each case ends in exactly one of two ways: a clear error (one of the package's error classes,
whose message names the culprit key/option/argument/file), or a run that completes and is
checked (the value read back unchanged, finite coverage numbers). Never a traceback of another
kind, never a hang (each accepted case simulates half a second at most), never a wrong exit 0.
The cases are a fixed list: the suite is deterministic.
"""
from __future__ import annotations

import copy
import math
import warnings
from typing import Any

import numpy as np
import pytest

from maacc_mj import runner
from maacc_mj.comms import CommsSpec
from maacc_mj.controllers.base import ControllerError
from maacc_mj.distributed import ExecutionSpec
from maacc_mj.errors import RunError
from maacc_mj.estimation import LocalizationSpec, TrackingSpec
from maacc_mj.faults import FAULT_KINDS, FaultSpec
from maacc_mj.scenario import ScenarioError, load_scenario, parse_scenario
from maacc_mj.schema import spec_keys
from maacc_mj.vehicles.otter import OtterParams

pytestmark = pytest.mark.physics

#: the bad values every key is tried with (name → value); TOML has no None
BAD: dict[str, Any] = {
    "string": "1", "bool": True, "list": [1.0], "table": {"a": 1}, "nan": math.nan, "inf": math.inf,
    "-inf": -math.inf, "negative": -1.0, "zero": 0.0, "huge": 1e300, "empty": "", "int_for_float": 3,
    "float_for_int": 2.5, "pair": [1.0, 2.0], "triple": [1.0, 2.0, 3.0], "tiny": 1e-300,
}
#: what an accepted value may do at most: half a simulated second
SHORT = {"duration": 0.25, "control_period": 0.25}
OUR_ERRORS = (ScenarioError, RunError, ControllerError)


def _base(kind: str) -> dict[str, Any]:
    name = "harbour_otter_static" if kind == "otter" else "static_density"
    raw = copy.deepcopy(dict(load_scenario(name).raw))
    raw["sim"].update(SHORT)
    if kind == "otter":
        raw["sim"]["control_period"] = 0.25
    raw["execution"] = {"reference": "none"}
    if kind in ("comms", "execution"):
        raw["execution"]["mode"] = "distributed"
        raw["comms"] = {"drop": 0.3, "latency": 0.25}
    if kind == "tracking":
        raw["tracking"] = {}
    if kind == "localization":
        raw["localization"] = {"sigma": 0.01}
    return raw


def _cases() -> list[tuple[str, str, str, str]]:
    """(section kind, dotted key, bad-value name, fault kind) for every key × bad value."""
    out = []
    for section, cls in (("execution", ExecutionSpec), ("comms", CommsSpec), ("localization", LocalizationSpec),
                         ("tracking", TrackingSpec)):
        for k in spec_keys(cls):
            out += [(section, f"{section}.{k}", b, "") for b in BAD]
    for fk, pcls in FAULT_KINDS.items():
        for k in (*spec_keys(FaultSpec), *spec_keys(pcls)):
            if k == "kind" and fk != "loss":
                continue
            out += [("faults", f"faults[0].{k}", b, fk) for b in BAD]
    for k in spec_keys(OtterParams):
        out += [("otter", f"agents.{k}", b, "") for b in BAD]
    for k in ("act_timeout", "max_time"):
        out += [("sim", f"sim.{k}", b, "") for b in BAD]
    return out


CASES = _cases()


def _raw_with(kind: str, dotted: str, value: Any, fault_kind: str) -> dict[str, Any]:
    raw = _base(kind)
    if kind == "faults":
        base = {"at": 0.25, "agent": 1, "kind": fault_kind}
        if fault_kind == "sensor_bias":
            base["offset"] = [0.01, 0.0]
        raw["faults"] = [base]
        raw["faults"][0][dotted.split(".", 1)[1]] = value
        return raw
    section, k = dotted.split(".", 1)
    raw.setdefault(section, {})[k] = value
    return raw


def _read_back(sc: Any, kind: str, dotted: str) -> Any:
    k = dotted.rsplit(".", 1)[1]
    if kind == "faults":
        f = sc.faults[0]
        return getattr(f, k) if k in ("at", "agent", "kind") else getattr(f.params, k)
    if kind == "otter":
        return getattr(sc.agents.vehicle_params, k)
    spec = getattr(sc, dotted.split(".")[0])
    name = {f_.name: f_.name for f_ in ()}.get(k, k)
    for toml, (fld, _) in spec_keys(type(spec)).items():
        if toml == k:
            name = fld.name
    return getattr(spec, name)


def _same(given: Any, read: Any) -> bool:
    """The value was not converted to another kind: numbers stay the number given (an int
    for a number key is a number), strings, booleans and pairs are what was written."""
    if isinstance(given, bool) or isinstance(read, bool):
        return type(given) is type(read) and given == read
    if isinstance(given, (int, float)) and isinstance(read, (int, float)):
        return float(given) == float(read) and (not isinstance(read, int) or isinstance(given, int))
    if isinstance(given, list) and isinstance(read, tuple):
        return [float(x) for x in given] == [float(x) for x in read]
    return given == read


def check_case(kind: str, dotted: str, bad: str, fault_kind: str = "") -> str:
    """One case: 'refused' (a clear error naming ``dotted``) or 'ran' (checked); anything else
    raises AssertionError."""
    value = BAD[bad]
    raw = _raw_with(kind, dotted, value, fault_kind)
    with warnings.catch_warnings():
        warnings.simplefilter("error")            # a raw warning (MuJoCo, NumPy) is a failure ...
        warnings.simplefilter("ignore", category=UserWarning)  # ... our own MaaccWarnings are fine
        warnings.simplefilter("error", category=RuntimeWarning)
        try:
            sc = parse_scenario(raw, "fuzz.toml")
            got = _read_back(sc, kind, dotted)
            assert _same(value, got), f"{dotted} = {value!r} was accepted as {got!r}"
            r = runner.run(sc, progress=False)
        except OUR_ERRORS as exc:
            msg = str(exc)
            short = dotted.rsplit(".", 1)[1]
            assert dotted in msg or (kind == "faults" and "faults[0]" in msg and short in msg) \
                or (kind == "faults" and "faults[0]" in msg), f"{dotted} = {value!r}: message names no key: {msg}"
            return "refused"
    H = np.asarray(r.metrics.get("H_norm_true", r.metrics["H_norm"]))
    assert np.isfinite(H).all() and (H > 0).all(), f"{dotted} = {value!r}: non-finite coverage"
    assert np.isfinite(r.metrics["applied_commands"]).all()
    return "ran"


@pytest.fixture(autouse=True)
def _quick_optimum(monkeypatch):
    """The faults' optimum (Lloyd's iteration to 1e-9 m, up to 2000 partitions) is a metric,
    not input handling: a few iterations here keep every case a fraction of a second."""
    from maacc_mj import effects, resilience

    def quick(p, cov, *, tol=1e-9, max_iter=2000, **kw):
        return resilience.cvt_optimum(p, cov, tol=tol, max_iter=min(max_iter, 3), **kw)

    monkeypatch.setattr(effects, "cvt_optimum", quick)


@pytest.mark.parametrize("kind,dotted,bad,fault_kind", CASES,
                         ids=[f"{d}={b}" + (f"[{f}]" if f else "") for _, d, b, f in CASES])
def test_scenario_key(kind, dotted, bad, fault_kind):
    check_case(kind, dotted, bad, fault_kind)


# ------------------------------------------------------------------ controller parameters

CONTROLLER_PARAMS = [(c, p) for c in ("lloyd", "cortes", "tvd_d1", "tvd_c") for p in ("kp", "u_max")
                     if not (p == "u_max" and c in ("lloyd", "cortes"))] + [("tvd_c", "fold_threshold")]


@pytest.mark.parametrize("bad", ["string", "bool", "list", "table", "nan", "inf", "negative", "empty", "huge"])
@pytest.mark.parametrize("controller,param", CONTROLLER_PARAMS)
def test_controller_parameter(controller, param, bad):
    raw = _base("execution")
    raw.pop("comms")
    raw["execution"] = {"reference": "none"}
    raw["controller"] = {"name": controller, param: BAD[bad]}
    try:
        sc = parse_scenario(raw, "fuzz.toml")
        with warnings.catch_warnings():
            warnings.simplefilter("error", RuntimeWarning)   # no raw NumPy overflow
            r = runner.run(sc, progress=False)
    except OUR_ERRORS as exc:
        assert param in str(exc), str(exc)
        return
    raise AssertionError(f"{controller}: {param} = {BAD[bad]!r} was accepted ({r.params})")


# ------------------------------------------------------------------ maneuver's options

MANEUVER_OPTIONS = ("--thrust", "--duration", "--current", "--heading", "--physics-step")
MANEUVER_BAD = ("x", "nan", "inf", "-inf", "-1", "0", "1e300", "", "1,2,3", "1e-300", "1e9,1e9", "100,0")


@pytest.mark.parametrize("value", MANEUVER_BAD)
@pytest.mark.parametrize("option", MANEUVER_OPTIONS)
def test_maneuver_option(option, value, capsys, tmp_path, monkeypatch):
    from maacc_mj import cli

    monkeypatch.chdir(tmp_path)
    args = {"--thrust": "60,30", "--duration": "1", "--physics-step": "0.05"}
    args[option] = value
    argv = ["maneuver", "otter", *[x for kv in args.items() for x in kv]]
    try:
        code = cli.main(argv)
    except SystemExit as exc:          # argparse: exit 2 with the option named
        code = exc.code
    out = capsys.readouterr()
    assert "Traceback" not in out.err and not (tmp_path / "MUJOCO_LOG.TXT").exists()
    if code == 0:
        assert "steady" in out.out and "nan" not in out.out.lower().replace("turning radius inf", "")
        return
    assert code == 2 and option in out.err, (argv, out.err)


# ------------------------------------------------------------------ the environments' arguments

ENV_ARGS = {"max_speed": ("string", "bool", "nan", "inf", "negative", "zero", "huge", "list"),
            "init_noise": ("string", "bool", "nan", "inf", "negative", "list"),
            "centroid": ("string", "empty", "int_for_float", "list"),
            "render_size": ("pair", "triple", "int_for_float", "list", "string", "zero"),
            "render_backend": ("string", "empty", "int_for_float"),
            "render_mode": ("string", "empty", "int_for_float"),
            "reward": ("string", "int_for_float", "table", "list"),
            "max_neighbors": ("string", "bool", "negative", "float_for_int", "huge"),
            "max_cycles": ("string", "bool", "zero", "negative", "float_for_int")}
ENV_CASES = [(w, a, b) for w in ("gym", "pettingzoo") for a, bs in ENV_ARGS.items() for b in bs
             if not (w == "gym" and a in ("max_neighbors", "max_cycles"))]


@pytest.mark.parametrize("which,arg,bad", ENV_CASES, ids=[f"{w}-{a}={b}" for w, a, b in ENV_CASES])
def test_env_argument(which, arg, bad):
    from maacc_mj.envs.gym_env import CoverageEnv
    from maacc_mj.envs.pettingzoo_env import CoverageParallelEnv

    cls = CoverageEnv if which == "gym" else CoverageParallelEnv
    value = BAD[bad]
    if arg == "render_size" and bad == "pair":
        value = (0, 0)
    if arg == "max_neighbors" and bad == "huge":
        value = 10 ** 6
    try:
        env = cls("static_density", overrides={"sim.duration": 1.0}, **{arg: value})
    except (ValueError, TypeError, ScenarioError) as exc:
        assert arg in str(exc) or (arg == "reward" and "reward" in str(exc).lower()), str(exc)
        return
    # accepted: the value means what it says, and an episode step works
    if which == "gym":
        env.reset(seed=0)
        _, r, *_ = env.step(np.zeros((5, 2)))
    else:
        env.reset(seed=0)
        _, rew, *_ = env.step({})
        r = sum(rew.values())
    assert np.isfinite(r)


# ------------------------------------------------------------------ damaged results folders

@pytest.fixture(scope="module")
def run_folder(tmp_path_factory):
    d = tmp_path_factory.mktemp("fuzz") / "run"
    runner.run(load_scenario("static_density", {"sim.duration": 1.0}), out_dir=d, progress=False)
    return d


def _damages() -> list[tuple[str, str]]:
    from maacc_mj.outputs import METRIC_KEYS, SUMMARY_KEYS

    out = [(f, d) for f in ("summary.json", "metrics.npz")
           for d in ("delete", "empty", "truncate", "folder", "garbage")]
    out += [("summary.json", f"drop:{k}") for k in SUMMARY_KEYS] + [("summary.json", f"null:{k}") for k in SUMMARY_KEYS]
    out += [("summary.json", "json_list"), ("summary.json", "json_string")]
    out += [("metrics.npz", f"drop:{k}") for k in METRIC_KEYS] + [("metrics.npz", f"half:{k}") for k in METRIC_KEYS]
    out += [("metrics.npz", "strings:t")]
    return out


DAMAGES = _damages()


@pytest.mark.parametrize("file,damage", DAMAGES, ids=[f"{f}-{d}" for f, d in DAMAGES])
def test_load_run_damage(run_folder, tmp_path, file, damage):
    import json
    import shutil

    from maacc_mj.outputs import OutputError, load_run

    d = tmp_path / "run"
    shutil.copytree(run_folder, d)
    p = d / file
    what, _, k = damage.partition(":")
    if what == "delete":
        p.unlink()
    elif what == "empty":
        p.write_bytes(b"")
    elif what == "truncate":
        p.write_bytes(p.read_bytes()[: len(p.read_bytes()) // 2])
    elif what == "folder":
        p.unlink()
        p.mkdir()
    elif what == "garbage":
        p.write_bytes(bytes(range(256)) * 4)
    elif file == "summary.json":
        s = json.loads(p.read_text())
        if what == "drop":
            s.pop(k)
        elif what == "null":
            s[k] = None
        else:
            s = [1, 2] if what == "json_list" else "x"
        p.write_text(json.dumps(s))
    else:
        with np.load(p) as z:
            m = {n: z[n] for n in z.files}
        if what == "drop":
            m.pop(k)
        elif what == "half":
            m[k] = m[k][: len(m[k]) // 2]
        else:
            m[k] = np.array(["a"] * len(m[k]))
        np.savez(p, **m)
    with pytest.raises(OutputError) as e:
        load_run(d)
    assert file in str(e.value) or (what == "delete" and file.split(".")[0] in str(e.value)), str(e.value)


if __name__ == "__main__":  # a dry run listing every failure: python tests/test_fuzz_inputs.py
    import collections
    import time
    import traceback

    tally: collections.Counter = collections.Counter()
    t0 = time.perf_counter()
    for c in CASES:
        t1 = time.perf_counter()
        try:
            tally[check_case(*c)] += 1
        except Exception as exc:  # noqa: BLE001
            tally["FAIL"] += 1
            print("FAIL", c, type(exc).__name__, str(exc)[:300].replace("\n", " | "))
            if not isinstance(exc, AssertionError):
                traceback.print_exc(limit=-3)
        if time.perf_counter() - t1 > 2:
            print("SLOW", c, round(time.perf_counter() - t1, 2))
    print(dict(tally), len(CASES), f"{time.perf_counter() - t0:.1f} s")
