"""SPEC §4.1, §4.3 (discretization) and §7 check 9."""
from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg as sla

from maacc_mj.learning import (
    LearningError,
    care_reference,
    consistent_model,
    dare_reference,
    discretize,
    is_stabilizable,
    thesis_model,
)

I2 = np.eye(2)


def test_consistent_and_thesis_models():
    J = np.array([[0.3, 0.1], [-0.2, 0.4]])
    A, B = consistent_model(J)
    np.testing.assert_array_equal(A, np.zeros((2, 2)))
    np.testing.assert_allclose(B, J - I2)
    A, B = thesis_model(J, 0.7)
    np.testing.assert_allclose(B, (2 * I2 + J) @ (J - I2))
    np.testing.assert_allclose(A, 0.7 * B)
    A, B = thesis_model(np.zeros((2, 2)), 1.0)
    np.testing.assert_allclose(A, -2 * I2)
    np.testing.assert_allclose(B, -2 * I2)


def test_check9_thesis_model_J0_s1():
    # Convention: u = −K e, K = R⁻¹BᵀP.  A = B = −2I: P = (√2 − 1)/2 I, K = −(√2 − 1) I,
    # so u = −K e = +0.41421356 e (SPEC §7.9 "K = −0.41421356 I" is this K).
    A, B = thesis_model(np.zeros((2, 2)), 1.0)
    P, K = care_reference(A, B, I2, I2)
    np.testing.assert_allclose(P, 0.20710678 * I2, atol=1e-8)
    np.testing.assert_allclose(K, -0.41421356 * I2, atol=1e-8)
    np.testing.assert_allclose(P, (np.sqrt(2) - 1) / 2 * I2, atol=1e-14)
    # closed loop ė = (A − BK) e is stable
    assert np.all(np.linalg.eigvals(A - B @ K).real < 0)


@pytest.mark.parametrize("s", [0.0, 0.3, 1.0, 2.5, -0.5])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_check9_gain_independent_of_B(s, seed):
    # A = sB, B ≺ 0 symmetric: u = −K e = (√(1+s²) − s) e, i.e. K = −(√(1+s²) − s) I.
    rng = np.random.default_rng(seed)
    M = rng.standard_normal((2, 2))
    B = -(M @ M.T + 0.2 * I2)
    A = s * B
    P, K = care_reference(A, B, I2, I2)
    gain = np.sqrt(1 + s * s) - s
    np.testing.assert_allclose(-K, gain * I2, atol=1e-9)
    # and the raw SciPy solution agrees
    P2 = sla.solve_continuous_are(A, B, I2, I2)
    np.testing.assert_allclose(-B.T @ P2, gain * I2, atol=1e-9)


def test_zoh_against_expm_and_known_cases():
    rng = np.random.default_rng(5)
    A = rng.standard_normal((2, 2))
    B = rng.standard_normal((2, 2))
    dt = 0.37
    Ad, Bd = discretize(A, B, dt)
    np.testing.assert_allclose(Ad, sla.expm(A * dt), rtol=1e-12, atol=1e-14)
    # Bd = ∫₀^dt e^{Aτ} dτ B = A⁻¹(e^{A dt} − I) B for invertible A
    np.testing.assert_allclose(Bd, np.linalg.solve(A, sla.expm(A * dt) - I2) @ B, rtol=1e-10, atol=1e-12)
    # scalar case: a = −2, b = 3
    Ad, Bd = discretize(np.array([[-2.0]]), np.array([[3.0]]), 0.5)
    np.testing.assert_allclose(Ad, [[np.exp(-1.0)]], rtol=1e-14)
    np.testing.assert_allclose(Bd, [[3.0 * (1 - np.exp(-1.0)) / 2.0]], rtol=1e-13)


def test_zoh_singular_A():
    J = np.array([[0.2, 0.05], [0.05, 0.3]])
    A, B = consistent_model(J)  # A = 0
    Ad, Bd = discretize(A, B, 0.8)
    np.testing.assert_allclose(Ad, I2, atol=1e-15)
    np.testing.assert_allclose(Bd, 0.8 * B, atol=1e-14)
    # nilpotent A: expm exact = I + A dt, Bd = (I dt + A dt²/2) B
    N = np.array([[0.0, 1.0], [0.0, 0.0]])
    Ad, Bd = discretize(N, I2, 2.0)
    np.testing.assert_allclose(Ad, I2 + 2.0 * N, atol=1e-14)
    np.testing.assert_allclose(Bd, 2.0 * I2 + 2.0 * N, atol=1e-14)


def test_euler_and_thesis_sign_flip():
    A, B = thesis_model(np.zeros((2, 2)), 1.0)
    Ad, Bd = discretize(A, B, 1.0, method="euler")
    np.testing.assert_allclose(Ad, -I2)
    np.testing.assert_allclose(Bd, -2 * I2)
    Ad, _ = discretize(A, B, 1.0)
    np.testing.assert_allclose(Ad, np.exp(-2.0) * I2, rtol=1e-13)
    with pytest.raises(ValueError):
        discretize(A, B, 1.0, method="tustin")


def test_stabilizability_and_references_refuse():
    assert is_stabilizable(np.zeros((2, 2)), -I2)
    # A = 0, B singular: λ = 0 uncontrollable direction
    Bs = np.array([[1.0, 2.0], [2.0, 4.0]])
    assert not is_stabilizable(np.zeros((2, 2)), Bs)
    with pytest.raises(LearningError):
        care_reference(np.zeros((2, 2)), Bs, I2, I2)
    # stable uncontrollable mode is fine
    assert is_stabilizable(np.diag([-1.0, 1.0]), np.array([[0.0], [1.0]]))
    assert not is_stabilizable(np.diag([1.0, -1.0]), np.array([[0.0], [1.0]]))
    # discrete: A = I, B singular → not stabilizable
    assert not is_stabilizable(I2, Bs, discrete=True)
    with pytest.raises(LearningError):
        dare_reference(I2, Bs, I2, I2)


def test_dare_reference_gain():
    rng = np.random.default_rng(2)
    Ad = rng.standard_normal((2, 2))
    Bd = rng.standard_normal((2, 2))
    P, L = dare_reference(Ad, Bd, I2, I2)
    # DARE residual
    res = Ad.T @ P @ Ad - P + I2 - Ad.T @ P @ Bd @ np.linalg.solve(I2 + Bd.T @ P @ Bd, Bd.T @ P @ Ad)
    assert np.linalg.norm(res) < 1e-9 * np.linalg.norm(P)
    assert np.max(np.abs(np.linalg.eigvals(Ad + Bd @ L))) < 1
    # Q = I ⇒ P ⪰ I (SPEC §4.3)
    assert np.min(np.linalg.eigvalsh(P - I2)) >= -1e-12
