"""What the safety layer (maacc_mj.safety) costs: wall time of whole runs with
``[safety] mode = "cbf"`` against the same runs with it off, and the layer's own time
(``summary.json``'s ``safety.solve_seconds``: neighbour search, constraints, projections).

* five agents: ``static_density`` (Lloyd, 60 s), ``thesis_one_target_linear`` (CORTES, 150 s),
  a six-agent ring swap (``tests/safety_plugins.py``, 40 s, where the layer works every step of
  the crossing), best of ``--repeat``;
* ``harbour_1000`` (Lloyd) for ``--duration`` s, once each way (a few hundred agents with
  ``--agents N``: the first N of its starts).

    python benchmarks/bench_safety.py [--repeat 3] [--duration 20] [--agents 1000] [--skip-1000]
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from _machine import best_of, load_average, machine  # noqa: E402

from maacc_mj.runner import run  # noqa: E402
from maacc_mj.scenario import load_scenario  # noqa: E402


def case(name: str, overrides: dict, controller=None, repeat: int = 3) -> dict:
    out = {}
    for mode in ("off", "cbf"):
        sc = load_scenario(name, {**overrides, "safety.mode": mode})
        ctrl = controller() if callable(controller) else controller
        wall, res = best_of(lambda sc=sc, ctrl=ctrl: run(sc, ctrl, progress=False), repeat)
        out[mode] = (wall, res.summary.get("safety", {}), res.summary["H_norm_final"])
    return out


def report(label: str, r: dict) -> None:
    (off, _, h_off), (on, s, h_on) = r["off"], r["cbf"]
    layer = s["solve_seconds"] + s["metrics_seconds"]
    print(f"{label:44s} off {off:7.2f} s   on {on:7.2f} s   ratio {on / off:5.3f}   layer {layer:6.3f} s "
          f"({100 * layer / on:4.1f} %: solve {s['solve_seconds']:.3f}, metrics {s['metrics_seconds']:.3f})   "
          f"steps modified {s['steps_modified']}, min separation {s['min_separation']:.4g} m, "
          f"H_norm(T) off {h_off:.6f} on {h_on:.6f}")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--duration", type=float, default=20.0, help="s of harbour_1000")
    ap.add_argument("--agents", type=int, default=1000, help="harbour_1000's first N agents")
    ap.add_argument("--skip-1000", action="store_true")
    a = ap.parse_args(argv)
    print(machine())
    print(f"load average before: {load_average()}")
    from tests.safety_plugins import SwapController, ring

    report("static_density / lloyd (5 agents, 60 s)", case("static_density", {}, None, a.repeat))
    report("thesis_one_target_linear / cortes (150 s)", case("thesis_one_target_linear", {}, None, a.repeat))
    report("ring swap, 6 agents (40 s)", case("static_density", {"agents.positions": ring(6), "sim.duration": 40.0,
                                                                 "agents.collide": True},
                                              lambda: SwapController(speed=0.1), a.repeat))
    if not a.skip_1000:
        base = load_scenario("harbour_1000")
        # its starts are packed 0.030-0.036 m apart (radius 0.012): a 5 mm gap is what they allow
        ov: dict = {"sim.duration": a.duration, "safety.min_separation": 0.005}
        if a.agents < base.agents.n:
            ov["agents.positions"] = [list(p) for p in base.agents.positions[: a.agents]]
        report(f"harbour_1000 / lloyd ({a.agents} agents, {a.duration:g} s)", case("harbour_1000", ov, "lloyd", 1))
    print(f"load average after: {load_average()}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
