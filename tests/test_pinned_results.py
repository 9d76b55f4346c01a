"""Every bundled thesis scenario × built-in controller records what it recorded when pinned
(``tests/pinned.py``), to tolerances that hold on any CPU: a refactor that moves a number
beyond the spread between machines fails, a different BLAS kernel does not."""
from __future__ import annotations

import numpy as np
import pytest

from tests.pinned import PIN_FILE, STATE_TOL, cases, compare, deviation, load_pins, run_case

PINS = load_pins(PIN_FILE)


@pytest.mark.physics
@pytest.mark.parametrize("scenario,controller", cases())
def test_metrics_match_pins(scenario: str, controller: str) -> None:
    got = run_case(scenario, controller)
    bad = compare(got, PINS[f"{scenario}/{controller}"])
    assert not bad, f"{scenario}/{controller}: " + "; ".join(bad)


def test_every_pin_is_run() -> None:
    assert sorted(PINS) == sorted(f"{s}/{c}" for s, c in cases())


def test_tolerance_catches_a_real_change() -> None:
    """The state tolerance is above the machines' spread and below a real change: a relative
    perturbation of 1e-8 of the positions (what a change of the partition's accuracy setting
    moves) fails, one of 1e-12 (the largest spread measured between kernels) passes."""
    want = PINS["static_density/lloyd"]["positions"]
    scale = float(np.max(np.abs(want)))
    rng = np.random.default_rng(0)
    small = want + 1e-12 * scale * rng.uniform(-1, 1, want.shape)
    big = want.copy()
    big[-1, 2, 0] += 1e-8 * scale
    assert deviation("positions", small, want)[0] <= STATE_TOL
    assert compare({"positions": big}, {"positions": want})
    assert not compare({"positions": small}, {"positions": want})


def test_nan_pattern_and_shape_are_pinned() -> None:
    want = np.array([1.0, np.nan, 2.0])
    assert compare({"a": np.array([1.0, 3.0, 2.0])}, {"a": want})
    assert compare({"a": np.array([1.0, np.nan])}, {"a": want})
    assert not compare({"a": want.copy()}, {"a": want})
    assert not compare({"a": want.copy(), "new_metric": np.ones(2)}, {"a": want})
    assert compare({}, {"a": want}) == ["a: missing"]
