"""Sub-commands of ``maacc-mj`` (discovered by :mod:`maacc_mj.cli`)."""
from __future__ import annotations

import argparse
from typing import Any


def add_scenario_arguments(p: argparse.ArgumentParser) -> None:
    """The options every simulating command shares."""
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a scenario key, e.g. --set controller.kp=0.5 --set sim.duration=30 "
                        "(TOML value syntax; repeatable)")
    p.add_argument("--seed", type=seed_value, default=None,
                   help="random seed, a non-negative integer (default: the scenario's sim.seed)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def add_act_timeout_argument(p: argparse.ArgumentParser) -> None:
    """``--act-timeout``: the per-step time limit of a controller's act() (runner.run's act_timeout)."""
    p.add_argument("--act-timeout", type=float, default=None, metavar="SECONDS",
                   help="stop a controller whose act() takes longer than this (wall clock; 0: no limit; "
                        "default: the scenario's sim.act_timeout, 60 s)")


def integer_at_least(minimum: int):
    """An argparse ``type``: an integer ≥ ``minimum``, refused in one line otherwise."""
    what = {0: "a non-negative integer", 1: "a positive integer"}.get(minimum, f"an integer ≥ {minimum}")

    def parse(text: str) -> int:
        try:
            v = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"must be {what}, got {text!r}") from None
        if v < minimum:
            raise argparse.ArgumentTypeError(f"must be {what}, got {v}")
        return v

    parse.__name__ = f"integer_at_least_{minimum}"  # argparse names the type in its messages
    return parse


#: ``--seed``: a non-negative integer (what ``numpy.random.default_rng`` takes)
seed_value = integer_at_least(0)


def parse_overrides(items: list[str]) -> dict[str, Any]:
    from ..scenario import ScenarioError, parse_value

    out: dict[str, Any] = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise ScenarioError("<command line>", f"--set {item}", "expected KEY=VALUE, e.g. controller.kp=0.5")
        out[key.strip()] = parse_value(value.strip())
    return out
