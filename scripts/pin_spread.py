"""Measure how much the pinned results (tests/pinned.py) move between floating-point kernels.

Runs every pinned case in a fresh process per configuration — OpenBLAS core types
(``OPENBLAS_CORETYPE``), one thread or all (``OPENBLAS_NUM_THREADS``), NumPy's SIMD loops
limited to AVX2 or to the x86-64-v2 baseline (``NPY_DISABLE_CPU_FEATURES``), and, with
``--python``, other interpreters/venvs (e.g. one with another MuJoCo version) — and prints,
per array, the largest deviation from the first configuration in the units of its
tolerance in tests/pinned.py, with the tolerance beside it. docs/testing.md records a run.

    python scripts/pin_spread.py [--python /path/to/other/venv/bin/python ...] [--out DIR]
"""
from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402

from tests.pinned import TOLERANCES, comparable, deviation  # noqa: E402

#: NumPy dispatch targets above AVX2 / above the x86-64-v2 baseline (names of NumPy ≥ 2.3)
NO_AVX512 = "X86_V4 AVX512_ICL AVX512_SPR"
NO_AVX2 = "X86_V3 " + NO_AVX512
#: the configuration every other interpreter (``--python``) is also run in
HASWELL_AVX2 = {"OPENBLAS_CORETYPE": "Haswell", "NPY_DISABLE_CPU_FEATURES": NO_AVX512}

CONFIGS: list[tuple[str, dict[str, str]]] = [
    ("native", {}),
    ("native, 1 thread", {"OPENBLAS_NUM_THREADS": "1"}),
    ("Prescott, 1 thread", {"OPENBLAS_CORETYPE": "Prescott", "OPENBLAS_NUM_THREADS": "1"}),
    ("Prescott", {"OPENBLAS_CORETYPE": "Prescott"}),
    ("Haswell, 1 thread", {"OPENBLAS_CORETYPE": "Haswell", "OPENBLAS_NUM_THREADS": "1"}),
    ("Haswell", {"OPENBLAS_CORETYPE": "Haswell"}),
    ("Zen, 1 thread", {"OPENBLAS_CORETYPE": "Zen", "OPENBLAS_NUM_THREADS": "1"}),
    ("Zen", {"OPENBLAS_CORETYPE": "Zen"}),
    ("SkylakeX, 1 thread", {"OPENBLAS_CORETYPE": "SkylakeX", "OPENBLAS_NUM_THREADS": "1"}),
    ("SkylakeX", {"OPENBLAS_CORETYPE": "SkylakeX"}),
    ("Haswell + NumPy AVX2", HASWELL_AVX2),
    ("Prescott + NumPy SSE4", {"OPENBLAS_CORETYPE": "Prescott", "NPY_DISABLE_CPU_FEATURES": NO_AVX2}),
]


def dump(python: str, env: dict[str, str], out: Path) -> None:
    e = {**os.environ, **env}
    subprocess.run([python, "-m", "tests.pinned", "--dump", str(out)], cwd=ROOT, env=e, check=True,
                   stdout=subprocess.DEVNULL)


def by_case(z: np.lib.npyio.NpzFile) -> dict[str, dict[str, np.ndarray]]:
    out: dict[str, dict[str, np.ndarray]] = {}
    for key in z.files:
        case, arr = key.rsplit("/", 1)
        out.setdefault(case, {})[arr] = z[key]
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--python", action="append", default=[], help="another interpreter (its own MuJoCo)")
    ap.add_argument("--out", type=Path, default=None, help="keep the dumps in this folder")
    a = ap.parse_args()
    out = a.out or Path(tempfile.mkdtemp(prefix="pin-spread-"))
    out.mkdir(parents=True, exist_ok=True)
    runs = [(name, sys.executable, env) for name, env in CONFIGS]
    for py in a.python:
        runs += [(f"{py}: native", py, {}), (f"{py}: Haswell + NumPy AVX2", py, HASWELL_AVX2)]
    files = []
    for i, (name, py, env) in enumerate(runs):
        f = out / f"run{i:02d}.npz"
        print(f"[{i + 1}/{len(runs)}] {name}", flush=True)
        dump(py, env, f)
        files.append(f)
    ref = by_case(np.load(files[0]))
    worst: dict[str, tuple[float, float, str]] = {}
    for f, (name, _, _) in zip(files[1:], runs[1:]):
        z = by_case(np.load(f))
        for case, arrs in ref.items():
            for arr in arrs:
                d, tol = deviation(arr, *comparable(arr, z[case], arrs))
                key = f"{case}/{arr}"
                if key not in worst or d > worst[key][0]:
                    worst[key] = (d, tol, name)
    by_array: dict[str, tuple[float, float, str, str]] = {}
    for key, (d, tol, name) in worst.items():
        case, arr = key.rsplit("/", 1)
        if arr not in by_array or d > by_array[arr][0]:
            by_array[arr] = (d, tol, case, name)
    print(f"\n{'array':24s} {'max deviation':>14s} {'tolerance':>10s}  where (case; configuration)")
    for arr, (d, tol, case, name) in sorted(by_array.items()):
        mark = "" if d <= tol else "   <-- beyond tolerance"
        print(f"{arr:24s} {d:14.3g} {tol:10.3g}  {case}; {name}{mark}")
    special = ", ".join(sorted(k for k, (kind, _) in TOLERANCES.items() if kind != "scale"))
    print(f"\n(deviations relative to each array's largest magnitude, except the absolute ones: {special}, t, "
          "trace_t; the learners' status by class and their iterations at LEARNED steps, tests/pinned.py)")
    return int(any(d > tol for d, tol, _, _ in by_array.values()))


if __name__ == "__main__":
    sys.exit(main())
