"""Gauss rules on triangles and segments (SPEC §2 numerics)."""
from __future__ import annotations

from math import factorial

import numpy as np
import pytest

from maacc_mj.quadrature import (
    gauss_legendre_01,
    segment_quadrature,
    subdivision_template,
    triangle_quadrature,
    triangle_rule,
)


def _ref_monomial(a: int, b: int) -> float:
    """∫ over the reference triangle (0,0),(1,0),(0,1) of s^a t^b = a! b! / (a+b+2)!."""
    return factorial(a) * factorial(b) / factorial(a + b + 2)


@pytest.mark.parametrize("order", [1, 2, 3, 5, 8])
def test_triangle_rule_exact_to_degree(order):
    st, w = triangle_rule(order)
    assert np.isclose(w.sum(), 1.0, rtol=0, atol=1e-14)
    deg = 2 * order - 2
    for a in range(deg + 1):
        for b in range(deg + 1 - a):
            val = 0.5 * np.sum(w * st[:, 0] ** a * st[:, 1] ** b)
            assert abs(val - _ref_monomial(a, b)) < 1e-14, (a, b)
    # and not exact one degree higher (so the claimed degree is tight)
    if order >= 2:
        errs = [abs(0.5 * np.sum(w * st[:, 0] ** a * st[:, 1] ** (deg + 1 - a)) - _ref_monomial(a, deg + 1 - a))
                for a in range(deg + 2)]
        assert max(errs) > 1e-12


def test_subdivision_template_tiles_triangle():
    for m in (1, 2, 3, 5):
        sub = subdivision_template(m)
        assert sub.shape == (m * m, 3, 2)
        e1, e2 = sub[:, 1] - sub[:, 0], sub[:, 2] - sub[:, 0]
        areas = 0.5 * (e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0])
        np.testing.assert_allclose(areas, 0.5 / m**2, rtol=1e-12)  # congruent, CCW
        assert np.all(sub >= -1e-15) and np.all(sub.sum(-1) <= 1 + 1e-15)


def test_triangle_quadrature_affine_polynomials_and_subdivision():
    rng = np.random.default_rng(3)
    tri = rng.uniform(-2, 2, size=(6, 3, 2))
    tri[3] = tri[3][::-1]  # clockwise triangle too
    for h in (10.0, 0.7, np.array([10, 0.5, 1, 10, 0.3, 2.0])):
        pts, w, own = triangle_quadrature(tri, h, order=4)
        assert np.all(np.diff(own) >= 0)
        e1, e2 = tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]
        area = 0.5 * np.abs(e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0])
        np.testing.assert_allclose(np.bincount(own, w), area, rtol=1e-13)
        cen = tri.mean(1)
        np.testing.assert_allclose(np.bincount(own, w * pts[:, 0]) / area, cen[:, 0], rtol=1e-12, atol=1e-13)
        # degree-6 polynomial is integrated exactly by order 4 (degree 6) whatever the split
        f = lambda x: x[:, 0] ** 4 * x[:, 1] ** 2 - 3 * x[:, 0] * x[:, 1] ** 5 + 1.0
        ref_pts, ref_w, ref_own = triangle_quadrature(tri, 100.0, order=8)
        np.testing.assert_allclose(np.bincount(own, w * f(pts)), np.bincount(ref_own, ref_w * f(ref_pts)),
                                   rtol=1e-11)


def test_triangle_quadrature_gaussian_converges_with_subdivision():
    tri = np.array([[[0.0, 0.0], [1.5, 0.1], [0.3, 1.4]]])
    g = lambda x: np.exp(-0.5 * (((x[:, 0] - 0.7) / 0.4) ** 2 + ((x[:, 1] - 0.5) / 0.5) ** 2))
    ref = None
    errs = []
    for h in (2.0, 1.0, 0.5, 0.25):
        p, w, _ = triangle_quadrature(tri, h, order=6)
        errs.append(np.sum(w * g(p)))
    pr, wr, _ = triangle_quadrature(tri, 0.05, order=10)
    ref = np.sum(wr * g(pr))
    errs = np.abs(np.array(errs) - ref)
    assert errs[-1] < 1e-12 and errs[0] > errs[-1]
    assert np.all(np.diff(errs) <= 1e-15)


@pytest.mark.parametrize("order", [1, 3, 6, 9])
def test_segment_rule_exact(order):
    x, w = gauss_legendre_01(order)
    for k in range(2 * order):
        assert abs(np.sum(w * x**k) - 1.0 / (k + 1)) < 1e-14
    a = np.array([[0.0, 0.0], [1.0, 2.0], [-1.0, 0.5]])
    b = np.array([[3.0, 4.0], [1.0, 2.5], [2.0, -1.0]])
    for h in (100.0, 0.3):
        pts, ww, own = segment_quadrature(a, b, h, order=order)
        assert np.all(np.diff(own) >= 0)
        L = np.linalg.norm(b - a, axis=1)
        np.testing.assert_allclose(np.bincount(own, ww), L, rtol=1e-13)
        # ∫ x ds along the segment = L (a_x + b_x)/2 (degree 1)
        np.testing.assert_allclose(np.bincount(own, ww * pts[:, 0]), L * (a[:, 0] + b[:, 0]) / 2,
                                   rtol=1e-12, atol=1e-14)
        if order >= 2:  # ∫ x² ds = L (a² + ab + b²)/3
            np.testing.assert_allclose(np.bincount(own, ww * pts[:, 0] ** 2),
                                       L * (a[:, 0] ** 2 + a[:, 0] * b[:, 0] + b[:, 0] ** 2) / 3,
                                       rtol=1e-12, atol=1e-14)


def test_empty_and_bad_inputs():
    p, w, o = triangle_quadrature(np.zeros((0, 3, 2)), 1.0)
    assert p.shape == (0, 2) and w.shape == (0,) and o.shape == (0,)
    p, w, o = segment_quadrature(np.zeros((0, 2)), np.zeros((0, 2)), 1.0)
    assert p.shape == (0, 2)
    with pytest.raises(ValueError):
        triangle_quadrature(np.zeros((2, 4, 2)), 1.0)
    with pytest.raises(ValueError):
        triangle_quadrature(np.ones((1, 3, 2)), 0.0)
    with pytest.raises(ValueError):
        segment_quadrature(np.zeros((1, 2)), np.zeros((2, 2)), 1.0)


def test_point_counts_are_the_rules_own():
    """triangle_point_count / segment_point_count (the resource estimate's counts) equal the
    points the rules place, per element, for per-element sizes and orders."""
    from maacc_mj.quadrature import segment_point_count, triangle_point_count

    rng = np.random.default_rng(5)
    tri = rng.uniform(0, 3, (60, 3, 2))
    h = rng.uniform(0.2, 2.0, 60)
    order = rng.integers(2, 12, 60)
    _, _, own = triangle_quadrature(tri, h, order)
    np.testing.assert_array_equal(triangle_point_count(tri, h, order), np.bincount(own, minlength=60))
    a, b = rng.uniform(0, 3, (40, 2)), rng.uniform(0, 3, (40, 2))
    _, _, own = segment_quadrature(a, b, h[:40], order[:40])
    np.testing.assert_array_equal(segment_point_count(a, b, h[:40], order[:40]), np.bincount(own, minlength=40))


@pytest.mark.parametrize("bad", [0.0, 1e-13, 0.5, float("nan"), None])
def test_rtol_range(bad):
    from maacc_mj.quadrature import RTOL_RANGE, check_rtol

    assert check_rtol(RTOL_RANGE[0]) == RTOL_RANGE[0] and check_rtol(1e-6) == 1e-6
    with pytest.raises(ValueError, match="rtol"):
        check_rtol(bad)
