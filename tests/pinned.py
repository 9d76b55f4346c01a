"""Pinned results: what every bundled thesis scenario × built-in controller records, to a
tolerance that holds on any CPU.

``tests/data/pinned_metrics.npz`` holds, for each case, every floating-point array of its
``metrics.npz`` sampled every :data:`STRIDE` control steps (and the last), and the physics
trace every :data:`TRACE_STRIDE` samples. ``test_pinned_results.py`` reruns the cases and
compares each array with :func:`compare`: a refactor that moves a number by more than the
spread between machines fails it.

Why not bits: floating-point results legitimately differ in the last bits between OpenBLAS
kernels (``OPENBLAS_CORETYPE``), NumPy's SIMD loops (``NPY_DISABLE_CPU_FEATURES``), thread
counts and MuJoCo versions. ``scripts/pin_spread.py`` measures that spread — the numbers and
the configurations are in ``docs/testing.md`` — and :data:`TOLERANCES` sets each quantity's
tolerance a few hundred times above it and far below what a real change moves (a change of
the partition's accuracy setting from 1e-10 to 1e-6 moved the centroids by ≈ 1e-8 of the
workspace, 10× the state tolerance; a change of one gain, algorithm or step moves them by
1e-3 or more). Bit-identical determinism on one machine is tested where it belongs
(``tests/controllers/test_builtin_physics.py``, the sweep back-end tests).

Regenerate only on purpose (a change of algorithm or tolerance), in its own commit that
states the size of every difference (``python -m tests.pinned`` prints them)::

    python -m tests.pinned --write
"""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

PIN_FILE = Path(__file__).parent / "data" / "pinned_metrics.npz"
CONTROLLERS = ("lloyd", "energy_efficient", "cortes", "tvd_c", "tvd_d1", "maacc_pi", "maacc_nn")
#: the scenarios as shipped (full duration): these are the numbers users reproduce
OVERRIDES: dict = {}
#: the bundled scenarios of the first release; pinned forever
THESIS_SET = ("static_density", "thesis_one_target_linear", "thesis_one_target_oscillating",
              "thesis_three_targets_linear")
#: control steps between pinned samples (150 s runs at Δ = 1 s: 31 samples, the last included)
STRIDE = 5
#: physics-trace samples (10 Hz) between pinned samples
TRACE_STRIDE = 50

#: Tolerance of every other array, relative to the array's largest magnitude. Measured spread
#: over OpenBLAS Prescott/Haswell/Zen/SkylakeX, 1 or all threads, NumPy's AVX-512/AVX2/SSE
#: loops and MuJoCo 4.0.1/4.2.0 (docs/testing.md): ≤ 4.3e-13 for the trajectories (positions,
#: velocities, centroids, H, energies, the physics trace) and ≤ 8e-12 for the learners' P and
#: K. 1e-9 is 125× the largest of those, and 10× below the smallest real change measured (the
#: partition's accuracy setting from 1e-10 to 1e-6 moved the centroids by ≈ 1e-8).
STATE_TOL = 1e-9

#: Per-array tolerances where the default cannot hold, each with its reason:
TOLERANCES: dict[str, tuple[str, float]] = {
    # the learners' policy-iteration count per step: an integer decided by a convergence test,
    # so it can differ by one iteration between kernels where the test's quantity reaches its
    # threshold within rounding. Compared only at steps where the pinned run learned its gain
    # (status LEARNED, see below), to ±1 iteration.
    "info_iterations": ("abs", 1.0),
    # the learners' per-agent status: which branch kept the last gain is not reproducible at
    # ill-conditioned steps (measured: at t = 6 s of static_density/maacc_pi agent 3 is refused
    # as KEPT_NOT_ASCENT after 14 iterations natively, KEPT_NOT_CONVERGED after 20 with
    # OpenBLAS Prescott and NumPy's SSE loops), but every KEPT_* keeps the same gain, so the
    # trajectory agrees to 1e-14. Pinned: LEARNED / NOT_RELEARNED / kept (any KEPT_*), exactly.
    "info_status": ("status", 0.0),
    # TVD-C's ‖u‖/‖κe + ∂tc‖: a 0/0 ratio at the CVT (both norms ≈ 1e-16 at the end of
    # static_density), so only its order of magnitude is reproducible there; measured spread
    # 1.2e-2 of its largest value. Pinned to 0.1 of its largest value.
    "info_amplification": ("scale", 0.1),
    # the learners' ‖P − P_ref‖/‖P_ref‖ and ‖K − K_ref‖/‖K_ref‖ against SciPy's Riccati
    # solution: already relative, and tiny (1e-11 to 2e-8), so they are a difference of two
    # nearly equal matrices whose rounding (≈ 1e-16 × the condition of the CARE) is most of
    # their value. Measured spread 8e-12 absolute; pinned to 1e-10 absolute (a learner that
    # got worse by any visible amount moves them by orders of magnitude more).
    "info_rel_err": ("abs", 1e-10),
    "info_gain_rel_err": ("abs", 1e-10),
}

#: arrays not pinned: the time grids (exact by construction; checked equal instead)
TIME_ARRAYS = ("t", "trace_t")


def sample(metrics: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """The pinned samples of one run's metrics (every float array; see the module docstring)."""
    out: dict[str, np.ndarray] = {}
    for k, v in sorted(metrics.items()):
        a = np.asarray(v)
        if a.dtype.kind not in "fiub" or a.ndim == 0:
            continue
        stride = TRACE_STRIDE if k.startswith("trace_") else STRIDE
        idx = np.unique(np.r_[np.arange(0, a.shape[0], stride), a.shape[0] - 1]) if a.shape[0] else []
        out[k] = np.ascontiguousarray(a[idx], dtype=np.float64)
    return out


def deviation(name: str, got: np.ndarray, want: np.ndarray) -> tuple[float, float]:
    """(deviation, tolerance) of one array in the units its tolerance is stated in."""
    kind, tol = TOLERANCES.get(name, ("scale", STATE_TOL))
    if name in TIME_ARRAYS or kind == "status":
        kind, tol = "abs", 0.0
    if got.shape != want.shape:
        return float("inf"), tol
    nan_g, nan_w = np.isnan(got), np.isnan(want)
    if np.any(nan_g != nan_w):
        return float("inf"), tol
    ok = ~nan_w
    if not ok.any():
        return 0.0, tol
    d = float(np.max(np.abs(got[ok] - want[ok])))
    if kind == "scale":
        d /= max(float(np.max(np.abs(want[ok]))), 1e-300)
    return d, tol


def _status_class(a: np.ndarray) -> np.ndarray:
    """LearnerStatus codes → LEARNED (0), NOT_RELEARNED (5) or kept (1): what the step applied."""
    from maacc_mj.learning.status import LearnerStatus

    keep = (a != LearnerStatus.LEARNED) & (a != LearnerStatus.NOT_RELEARNED)
    return np.where(np.isnan(a), np.nan, np.where(keep, 1.0, a))


def comparable(name: str, got: dict[str, np.ndarray], want: dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """The parts of array ``name`` that are pinned (see :data:`TOLERANCES`)."""
    g, w = got[name], want[name]
    if name == "info_status" and g.shape == w.shape:
        return _status_class(g), _status_class(w)
    if name == "info_iterations" and "info_status" in want and want["info_status"].shape == w.shape == g.shape:
        learned = want["info_status"] == 0
        return np.where(learned, g, 0.0), np.where(learned, w, 0.0)
    return g, w


def compare(got: dict[str, np.ndarray], want: dict[str, np.ndarray]) -> list[str]:
    """One line per pinned array beyond its tolerance or missing; empty when the run matches.
    Arrays the pins do not hold (a metric added since) are not compared: a new metric moves no
    old number."""
    bad = [f"{k}: missing" for k in sorted(set(want) - set(got))]
    for k in sorted(set(want) & set(got)):
        d, tol = deviation(k, *comparable(k, got, want))
        if not d <= tol:
            bad.append(f"{k}: deviation {d:.3g} > tolerance {tol:.3g}")
    return bad


def cases() -> list[tuple[str, str]]:
    from maacc_mj.scenario import bundled_scenarios

    names = sorted(bundled_scenarios())
    return [(s, c) for s in names if s in THESIS_SET for c in CONTROLLERS]


def run_metrics(scenario: str, controller: str) -> dict[str, np.ndarray]:
    import maacc_mj.runner as runner
    from maacc_mj.scenario import load_scenario

    sc = load_scenario(scenario, OVERRIDES)
    return runner.run(sc, controller, progress=False).metrics


def run_case(scenario: str, controller: str) -> dict[str, np.ndarray]:
    return sample(run_metrics(scenario, controller))


def load_pins(path: Path = PIN_FILE) -> dict[str, dict[str, np.ndarray]]:
    """{"scenario/controller": {array: samples}} from the pin file."""
    out: dict[str, dict[str, np.ndarray]] = {}
    with np.load(path) as z:
        for key in z.files:
            case, arr = key.rsplit("/", 1)
            out.setdefault(case, {})[arr] = z[key]
    return out


def main(argv: list[str]) -> int:
    got = {f"{s}/{c}": run_case(s, c) for s, c in cases()}
    if "--write" in argv or "--dump" in argv:
        # --dump FILE: the same samples to another file (scripts/pin_spread.py compares them)
        path = PIN_FILE if "--write" in argv else Path(argv[argv.index("--dump") + 1])
        flat = {f"{case}/{k}": v for case, arrs in got.items() for k, v in arrs.items()}
        tmp = path.with_name(path.name + ".tmp.npz")
        np.savez_compressed(tmp, **flat)
        tmp.replace(path)
        print(f"wrote {len(got)} cases to {path}")
        return 0
    pins = load_pins()
    worst = 0
    for case, arrs in got.items():
        want = pins.get(case, {})
        for k in sorted(arrs):
            if k in want:
                d, tol = deviation(k, *comparable(k, arrs, want))
                if d > 0:
                    print(f"{case}/{k}: {d:.3g} (tolerance {tol:.3g})")
                worst += not d <= tol
            else:
                print(f"{case}/{k}: not pinned")
    print(f"{worst} arrays beyond tolerance")
    return int(worst > 0)


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
