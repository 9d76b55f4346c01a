"""``maacc-mj list``: registered controllers and bundled scenarios."""
from __future__ import annotations

import argparse

NAME = "list"
HELP = "list registered controllers and bundled scenarios"
ORDER = 90


def add_arguments(p: argparse.ArgumentParser) -> None:
    pass


def main(args: argparse.Namespace) -> int:
    from ..controllers.base import available_controllers
    from ..scenario import bundled_scenarios, load_scenario

    print("controllers (entry-point group maacc_mj.controllers; or give module:Class):")
    for name, target in sorted(available_controllers().items()):
        print(f"  {name:18s} {target}")
    print("scenarios (scenarios/):")
    for name, path in bundled_scenarios().items():
        try:
            desc = load_scenario(path).description
        except Exception as exc:  # a broken bundled file must not hide the others
            desc = f"(invalid: {exc})"
        print(f"  {name:32s} {desc}")
    return 0
