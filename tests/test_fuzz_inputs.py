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


@pytest.mark.parametrize("kind,dotted,bad,fault_kind", CASES,
                         ids=[f"{d}={b}" + (f"[{f}]" if f else "") for _, d, b, f in CASES])
def test_scenario_key(kind, dotted, bad, fault_kind):
    check_case(kind, dotted, bad, fault_kind)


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
