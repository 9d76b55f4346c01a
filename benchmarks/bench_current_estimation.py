"""Station keeping and coverage with each ``current_feedforward`` setting.

    PYTHONPATH=. python benchmarks/bench_current_estimation.py

1. One Otter commanded to hold station (command 0) in a 0.3 m/s current from broadside,
   120 s: the largest distance from the start, the estimate's error after 30 s, with and
   without GNSS velocity noise (0.05 m/s).
2. Five Otters under Lloyd: harbour_otter_static in a uniform 0.3 m/s current and
   harbour_otter_tide (channel, tide, gusts): max ‖c − p‖ at the end, time below 1 m,
   thrust energy holding station / moving, the estimate's RMS error.
The numbers are in docs/vehicles.md ("The current estimate").
"""
from __future__ import annotations

import sys

import numpy as np

from maacc_mj.runner import run
from maacc_mj.scenario import load_scenario, parse_scenario
from maacc_mj.world import World

MODES = ("estimated", "true", "off")


def station(mode: str, noise: float) -> tuple[float, float]:
    raw = {"name": "sk", "workspace": {"vertices": [[-900, -900], [900, -900], [900, 900], [-900, 900]]},
           "agents": {"positions": [[0.0, 0.0]], "vehicle": "otter", "heading": 90.0, "current_feedforward": mode},
           "sim": {"duration": 120.0, "control_period": 1.0, "physics_step": 0.05},
           "environment": {"current": [0.3, 0.0]}, "render": {"trail_seconds": 0.0}}
    if noise:
        raw["localization"] = {"velocity_sigma": noise}
    w = World(parse_scenario(raw, "<station>"))
    w.command(np.zeros((1, 2)))
    d, e = [], []
    for _ in range(120):
        w.advance(1.0)
        d.append(float(np.hypot(*w.positions()[0])))
        e.append(abs(complex(w.vehicle._chat[0]) - 0.3))
    return max(d), max(e[29:])


def main() -> None:
    print("| setting | GNSS velocity noise | max drift (m) | estimate error after 30 s (m/s) |")
    print("|---|---|---|---|")
    for mode in MODES:
        for noise in (0.0, 0.05):
            d, e = station(mode, noise)
            print(f"| {mode} | {noise:g} | {d:.2f} | {e:.4f} |")
    sys.stdout.flush()
    print()
    print("| scenario | setting | final max error (m) | first < 1 m (s) | hold / move thrust energy (kJ) | "
          "estimate RMS (m/s) |")
    print("|---|---|---|---|---|---|")
    cases = [("harbour_otter_static", {"environment.current": [0.3, 0.0]}), ("harbour_otter_tide", {})]
    for name, ov in cases:
        for mode in MODES:
            r = run(load_scenario(name, {**ov, "agents.current_feedforward": mode}), "lloyd")
            s, m = r.summary, r.metrics
            b = s["boat"]
            err = np.asarray(m["error_norm"]).max(axis=1)
            below = np.nonzero(err < 1.0)[0]
            first = f"{m['t'][below[0]]:.0f}" if len(below) else "—"
            print(f"| {name} | {mode} | {err[-1]:.2f} | {first} | {b['team_hold_thrust_energy'] / 1e3:.1f} / "
                  f"{b['team_move_thrust_energy'] / 1e3:.1f} | {np.mean(b['current_estimate_rms_error']):.3f} |")
            sys.stdout.flush()


if __name__ == "__main__":
    main()
