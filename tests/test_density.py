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


# ---------------------------------------------------------------------- far targets left out
def _runs(rng, n_el: int, k: int, lo: float, hi: float):
    """n_el groups of k points (within 0.05·(hi − lo) of a centre), their runs in shuffled
    order; (qx, qy, start, count, centres, radii), the discs still to be fitted to the runs."""
    ctr = rng.uniform(lo, hi, (n_el, 2))
    rad = rng.uniform(0.001, 0.05, n_el) * (hi - lo)
    r = rad[:, None] * np.sqrt(rng.uniform(0, 1, (n_el, k)))
    a = rng.uniform(0, 2 * np.pi, (n_el, k))
    qx = (ctr[:, 0, None] + r * np.cos(a)).ravel()
    qy = (ctr[:, 1, None] + r * np.sin(a)).ravel()
    return qx, qy, rng.permutation(n_el) * k, np.full(n_el, k), ctr, rad


@pytest.mark.parametrize("phi0, beta, L, span", [(0.05, (0.4, 0.5), 3, 3.0), (0.05, (50.0, 50.0), 32, 1000.0),
                                                  (0.0, (50.0, 30.0), 32, 1000.0), (1.0, (0.05, 0.08), 40, 3.0)])
def test_far_targets_left_out_within_the_cutoff(phi0, beta, L, span):
    """_phi_and_dphi_runs (chunked, far targets left out per chunk) against the full sum: each
    left-out term is below the cut-off, so φ changes by < L · cutoff; cut-off 0 leaves nothing
    out (equal to round-off); with φ0 = 0 only underflowing terms may go."""
    rng = np.random.default_rng(L)
    tp = rng.uniform(-0.1 * span, 1.1 * span, (L, 2))
    d = RiskDensity(phi0, beta, tp, rng.normal(0, 1, (L, 2)))
    qx, qy, start, count, ctr, rad = _runs(rng, 400, 25, 0.0, span)
    # the element discs must be the real ones: recompute from the points
    for e in range(len(start)):
        s = slice(start[e], start[e] + count[e])
        ctr[e] = (qx[s].mean(), qy[s].mean())
        rad[e] = np.hypot(qx[s] - ctr[e, 0], qy[s] - ctr[e, 1]).max()
    full_phi, full_dphi = d._phi_and_dphi_xy(qx, qy)
    scale_d = np.abs(d.target_velocities).max() / min(beta)
    for cutoff in (0.0, 1e-12, 1e-6, 1e-3):
        phi, dphi = d._phi_and_dphi_runs(qx, qy, start, count, ctr, rad, cutoff)
        tol = L * cutoff + 1e-12 * (phi0 + 1.0)
        assert np.abs(phi - full_phi).max() <= tol
        assert np.abs(dphi - full_dphi).max() <= tol * scale_d * 2 + 1e-12 * scale_d
    if span > 100:   # the cut-off really leaves targets out (the check has teeth)
        phi, _ = d._phi_and_dphi_runs(qx, qy, start, count, ctr, rad, 1e-3)
        assert np.abs(phi - full_phi).max() > 0.0


def test_phi_one_target_at_a_time_is_the_definition():
    """The public φ / ∂tφ (now one target at a time, (P,) work memory) against a direct
    (targets × points) evaluation of the definition."""
    d = RiskDensity(0.05, (0.4, 0.5), [(1.0, 1.0), (2.0, 0.5)], [(0.1, 0.0), (0.0, -0.2)])
    q = np.random.default_rng(0).uniform(0, 3, (1000, 2))
    dx = q[None, :, :] - d.target_positions[:, None, :]
    g = np.exp(-0.5 * (dx[..., 0] ** 2 / 0.16 + dx[..., 1] ** 2 / 0.25))
    np.testing.assert_allclose(d.phi(q), 0.05 + g.sum(0), rtol=1e-14)
    v = d.target_velocities[:, None, :]
    dd = (g * (dx[..., 0] * v[..., 0] / 0.16 + dx[..., 1] * v[..., 1] / 0.25)).sum(0)
    np.testing.assert_allclose(d.dphi_dt(q), dd, rtol=1e-12, atol=1e-15)
