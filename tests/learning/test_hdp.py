"""SPEC §4.3 and §7 check 8: HDP actor–critic against the DARE."""
from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg as sla

from maacc_mj.learning import P_from_critic, consistent_model, discretize, hdp, hdp_basis, thesis_model

I2 = np.eye(2)


def _ct_systems():
    J = np.array([[0.3, 0.1], [0.1, 0.2]])
    Jn = np.array([[0.4, 0.2], [-0.1, 0.1]])
    return [
        ("unstable", np.array([[0.5, 1.0], [-0.3, 0.2]]), np.array([[1.0, 0.3], [-0.2, 0.8]])),
        ("unstable_real", np.array([[1.0, 0.4], [0.0, 2.0]]), np.array([[0.7, -0.5], [0.3, 1.2]])),
        ("stable", np.array([[-1.0, 2.0], [-2.0, -0.5]]), np.array([[1.0, 0.0], [0.5, 2.0]])),
        ("consistent", *consistent_model(J)),
        ("consistent_nonsym", *consistent_model(Jn)),
        ("thesis", *thesis_model(np.zeros((2, 2)), 1.0)),
    ]


CASES = [(name, A, B, dt) for name, A, B in _ct_systems() for dt in (0.1, 0.5, 1.0)]


def test_basis_and_critic_layout():
    e = np.array([1.5, -2.0])
    np.testing.assert_allclose(hdp_basis(e), [1.5, -2.0, 2.25, -6.0, 4.0])
    w = np.array([0.1, 0.2, 3.0, 0.4, 5.0])
    g, P = P_from_critic(w, 2)
    np.testing.assert_allclose(P, [[3.0, 0.4], [0.4, 5.0]])
    np.testing.assert_allclose(w @ hdp_basis(e), g @ e + e @ P @ e)


@pytest.mark.parametrize("name,A,B,dt", CASES, ids=[f"{c[0]}-dt{c[3]}" for c in CASES])
def test_check8_hdp_matches_dare(name, A, B, dt):
    Ad, Bd = discretize(A, B, dt)
    P_ref = sla.solve_discrete_are(Ad, Bd, I2, I2)
    L_ref = -np.linalg.solve(I2 + Bd.T @ P_ref @ Bd, Bd.T @ P_ref @ Ad)
    res = hdp(Ad, Bd, I2, I2, center=np.array([0.3, -0.2]), n_samples=30, seed=1)
    assert res.converged, res.reason
    assert np.linalg.norm(res.P - P_ref) / np.linalg.norm(P_ref) < 1e-6
    assert np.linalg.norm(res.L - L_ref) / np.linalg.norm(L_ref) < 1e-6
    # the thesis's 4.34 (−R⁻¹BᵀP, a CT formula) is not the DT gain
    assert np.linalg.norm(-Bd.T @ P_ref - L_ref) > 1e-3
    # linear critic weights vanish; quadratic actor weights vanish
    assert np.linalg.norm(res.w_c[:2]) < 1e-8 * np.linalg.norm(P_ref)
    assert np.linalg.norm(res.W_a[2:]) < 1e-8 * np.linalg.norm(L_ref)


def test_relaxation_alpha_converges_to_same_answer():
    A, B = _ct_systems()[0][1:]
    Ad, Bd = discretize(A, B, 0.5)
    P_ref = sla.solve_discrete_are(Ad, Bd, I2, I2)
    r1 = hdp(Ad, Bd, I2, I2, alpha=1.0)
    r5 = hdp(Ad, Bd, I2, I2, alpha=0.5, max_sweeps=20000, tol=1e-12)
    assert r1.converged and r5.converged
    assert np.linalg.norm(r5.P - P_ref) / np.linalg.norm(P_ref) < 1e-6
    np.testing.assert_allclose(r5.L, r1.L, atol=1e-6)


@pytest.mark.parametrize("alpha", [0.1, 0.5, 1.0])
@pytest.mark.parametrize("name,A,B,dt", CASES[::4], ids=[f"{c[0]}-dt{c[3]}" for c in CASES[::4]])
def test_check8_thesis_rule_432_fails(name, A, B, dt, alpha):
    Ad, Bd = discretize(A, B, dt)
    P_ref = sla.solve_discrete_are(Ad, Bd, I2, I2)
    res = hdp(Ad, Bd, I2, I2, actor_update="thesis", alpha=alpha, max_sweeps=2000)
    assert not res.converged
    far = res.P is None or not np.all(np.isfinite(res.P)) or \
        np.linalg.norm(res.P - P_ref) / np.linalg.norm(P_ref) > 0.5
    assert far, (res.reason, res.P)
    # the LS rule on the same system converges
    assert hdp(Ad, Bd, I2, I2).converged


def test_refuses_degenerate_samples():
    Ad, Bd = discretize(*_ct_systems()[0][1:], 0.5)
    res = hdp(Ad, Bd, I2, I2, n_samples=4)
    assert not res.converged and res.L is None and "rank" in res.reason
    res = hdp(Ad, Bd, I2, I2, spread=0.0, center=np.array([1.0, 1.0]))
    assert not res.converged and res.L is None


def test_deterministic_given_seed():
    Ad, Bd = discretize(*_ct_systems()[0][1:], 0.5)
    a = hdp(Ad, Bd, I2, I2, seed=3)
    b = hdp(Ad, Bd, I2, I2, seed=3)
    np.testing.assert_array_equal(a.w_c, b.w_c)
    assert a.sweeps == b.sweeps
