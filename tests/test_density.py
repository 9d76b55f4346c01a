"""Risk density and sensing (SPEC §1, §7 check 1)."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from maacc_mj.density import RiskDensity, Sensing

BETA = (0.4, 0.5)


def _density() -> RiskDensity:
    pos = np.array([(2.2, 3.0), (1.1, 0.1), (0.2, 2.4)])
    vel = np.array([(-1.0, -1.0), (1.0, 1.0), (1.0, -1.0)]) / np.sqrt(2) * 0.01
    vel = vel + np.array([(0.3, -0.1), (-0.2, 0.25), (0.05, 0.4)])  # make every component matter
    return RiskDensity(0.05, BETA, pos, vel)


def test_phi_value_matches_definition():
    d = _density()
    q = np.array([[1.0, 2.0], [2.2, 3.0]])
    bx, by = BETA
    expect = 0.05 + sum(
        np.exp(-0.5 * ((q[:, 0] - t[0]) ** 2 / bx**2 + (q[:, 1] - t[1]) ** 2 / by**2))
        for t in d.target_positions)
    np.testing.assert_allclose(d.phi(q), expect, rtol=1e-15)
    # a single target at its own position: φ = φ0 + 1 (+ the others' tails)
    assert d.phi(np.array([2.2, 3.0])).shape == ()


def test_dphi_dt_central_difference():
    """SPEC §7 check 1: ∂tφ against a central difference in t, relative error < 1e-6."""
    d = _density()
    rng = np.random.default_rng(0)
    q = rng.uniform(-0.5, 3.5, size=(400, 2))
    h = 1e-4
    fd = (d.advanced(h).phi(q) - d.advanced(-h).phi(q)) / (2 * h)
    an = d.dphi_dt(q)
    scale = np.abs(an).max()
    big = np.abs(an) > 1e-3 * scale
    rel = np.abs(an - fd)[big] / np.abs(an)[big]
    assert rel.max() < 1e-6
    assert np.abs(an - fd).max() < 1e-6 * scale
    phi2, dphi2 = d.phi_and_dphi(q)
    np.testing.assert_array_equal(phi2, d.phi(q))
    np.testing.assert_array_equal(dphi2, an)


def test_thesis_squared_offset_formula_is_wrong():
    """The thesis's ∂tφ (offsets squared) disagrees with the finite difference."""
    d = _density()
    q = np.array([[1.0, 2.0], [2.5, 2.5], [0.5, 0.5]])
    bx, by = BETA
    dx = q[:, 0, None] - d.target_positions[:, 0]
    dy = q[:, 1, None] - d.target_positions[:, 1]
    g = np.exp(-0.5 * (dx**2 / bx**2 + dy**2 / by**2))
    vx, vy = d.target_velocities[:, 0], d.target_velocities[:, 1]
    thesis = (g * (dx**2 * vx / bx**2 + dy**2 * vy / by**2)).sum(-1)
    h = 1e-5
    fd = (d.advanced(h).phi(q) - d.advanced(-h).phi(q)) / (2 * h)
    assert np.abs(thesis - fd).max() > 1e-2 * np.abs(fd).max()


def test_no_targets_static():
    d = RiskDensity(0.05, BETA)
    q = np.zeros((3, 4, 2))
    assert d.phi(q).shape == (3, 4)
    np.testing.assert_array_equal(d.phi(q), 0.05)
    np.testing.assert_array_equal(d.dphi_dt(q), 0.0)
    assert d.n_targets == 0


def test_frozen_and_readonly():
    d = _density()
    with pytest.raises(dataclasses.FrozenInstanceError):
        d.phi0 = 1.0  # type: ignore[misc]
    with pytest.raises(ValueError):
        d.target_positions[0, 0] = 5.0
    assert d.target_positions.dtype == np.float64
    assert d.target_velocities.flags.writeable is False


@pytest.mark.parametrize(
    "kwargs, word",
    [
        (dict(phi0=-0.1, beta=BETA), "phi0"),
        (dict(phi0=float("nan"), beta=BETA), "phi0"),
        (dict(phi0=0.05, beta=(0.0, 0.5)), "beta"),
        (dict(phi0=0.05, beta=(0.4, -1.0)), "beta"),
        (dict(phi0=0.05, beta=(0.4, float("inf"))), "beta"),
        (dict(phi0=0.05, beta=(0.4, 0.5, 0.6)), "beta"),
        (dict(phi0=0.05, beta=BETA, target_positions=[[np.nan, 1.0]]), "target_positions"),
        (dict(phi0=0.05, beta=BETA, target_positions=[[1.0, 1.0, 1.0]]), "target_positions"),
        (dict(phi0=0.05, beta=BETA, target_positions=[[1.0, 1.0]], target_velocities=[[np.inf, 0.0]]),
         "target_velocities"),
        (dict(phi0=0.05, beta=BETA, target_positions=[[1.0, 1.0]], target_velocities=[[1.0, 0.0], [0, 0]]),
         "target_velocities"),
    ],
)
def test_density_validation(kwargs, word):
    with pytest.raises(ValueError, match=word):
        RiskDensity(**kwargs)


@pytest.mark.parametrize("kwargs, word", [(dict(mu=0.0), "mu"), (dict(mu=np.nan), "mu"),
                                          (dict(lam=-0.5), "lam"), (dict(lam=np.inf), "lam")])
def test_sensing_validation(kwargs, word):
    with pytest.raises(ValueError, match=word):
        Sensing(**kwargs)


def test_sensing_and_generalized_density():
    s = Sensing(mu=1.3, lam=0.7)
    r2 = np.linspace(0, 4, 9)
    np.testing.assert_allclose(s.f(r2), 1.3 * np.exp(-0.7 * r2), rtol=1e-15)
    phi = np.linspace(0.1, 2, 9)
    # φ̃ = −2 φ ∂f/∂(r²), checked by a central difference in r²
    h = 1e-6
    dfdr2 = (s.f(r2 + h) - s.f(r2 - h)) / (2 * h)
    np.testing.assert_allclose(s.generalized(phi, r2), -2 * phi * dfdr2, rtol=1e-8)
    np.testing.assert_allclose(s.generalized(phi, r2), 2 * 0.7 * 1.3 * np.exp(-0.7 * r2) * phi, rtol=1e-15)
    assert Sensing().mu == 1.0 and Sensing().lam == 0.5
