"""Unit tests of reach/ with hand-computed values."""

from __future__ import annotations

import math

import numpy as np
import pytest

from reach import (
    Box,
    Polygon,
    Zonotope,
    is_disjoint,
    is_equivalent,
    is_subset,
    overapproximate,
)
from reach import _tolerance as tol
from reach.geometry2d import zonotope_vertices


def test_square_zonotope_vertices_and_distance():
    Z = Zonotope([1.0, 2.0], np.eye(2))
    V = Z.vertices()
    assert {tuple(v) for v in V} == {(0.0, 1.0), (2.0, 1.0), (2.0, 3.0), (0.0, 3.0)}
    assert Z.distance([4.0, 2.0]) == pytest.approx(2.0, abs=1e-12)
    assert Z.distance([5.0, 7.0]) == pytest.approx(5.0, abs=1e-12)  # to the corner (2, 3)
    assert Z.distance([1.5, 2.5]) == 0.0
    assert Z.distance([4.0, 2.0]) <= 2.0  # sound: never above the exact value


def test_hexagon_vertices_ccw():
    Z = Zonotope([0.0, 0.0], [[1.0, 0.5, -0.5], [0.0, 0.8, 0.8]])
    V = Z.vertices()
    assert V.shape == (6, 2)
    area2 = np.sum(V[:, 0] * np.roll(V[:, 1], -1) - np.roll(V[:, 0], -1) * V[:, 1])
    assert area2 > 0  # counter-clockwise
    # Area of a zonotope = 4 * sum_{i<j} |det(g_i, g_j)|.
    G = Z.generators
    dets = [abs(np.linalg.det(G[:, [i, j]])) for i in range(3) for j in range(i + 1, 3)]
    assert area2 / 2 == pytest.approx(4 * sum(dets))


def test_batched_vertices_match_single():
    rng = np.random.default_rng(1)
    c = rng.normal(size=(5, 2))
    G = rng.normal(size=(5, 2, 4))
    V = zonotope_vertices(c, G)
    for b in range(5):
        Vb = Zonotope(c[b], G[b]).vertices()
        assert {tuple(np.round(v, 12)) for v in Vb} == {tuple(np.round(v, 12)) for v in V[b]}


def test_girard_reduction_known_example():
    Z = Zonotope([0.0, 0.0], [[1.0, 0.1, 0.0, 2.0], [0.0, 0.1, 0.05, 2.0]])
    R = Z.overapproximate_order(1.5)  # floor(3) generators: 1 kept + 2 box
    assert R.n_generators == 3
    # The kept generator is the least box-like one: (2, 2) (score |g|_1 - |g|_inf = 2).
    assert np.allclose(R.generators[:, 0], [2.0, 2.0])
    assert np.all(np.diag(R.generators[:, 1:]) >= [1.1, 0.15])
    assert overapproximate(Z, Zonotope, order=10) is Z


def test_outer_regular_apothem_and_generator_count():
    P = Polygon.outer_regular([3.0, -1.0], 0.1, 16)
    N, b = P.halfspaces()
    apothem = (b - N @ np.array([3.0, -1.0])) / np.hypot(N[:, 0], N[:, 1])
    assert np.all(apothem >= 0.1)
    assert np.all(apothem <= 0.1 * (1 + 1e-10))  # outward by rounding slack only
    Z = P.to_zonotope()
    assert Z.n_generators == 8
    # 7 agents x (position 16-gon + velocity 16-gon) = 112 generators, as in the paper.
    assert 7 * 2 * Z.n_generators == 112


def test_box_support_and_vertices():
    B = Box([0.0, -1.0], [2.0, 1.0])
    assert B.support([1.0, 1.0]) >= 3.0
    assert B.support([1.0, 1.0]) - 3.0 <= 1e-14
    assert B.vertices().shape == (4, 2)
    assert B.contains([2.0, 1.0])
    assert not B.contains([2.0 + 1e-9, 1.0])


def test_subset_and_disjoint_witnesses():
    Z = Zonotope([0.0, 0.0], [[1.0, 0.5], [0.0, 0.5]])
    ok, w = is_subset(Z, Box([-2, -2], [2, 2]), witness=True)
    assert ok
    assert w is None
    ok, w = is_subset(Z, Box([-1, -1], [1, 1]), witness=True)
    assert not ok
    assert not Box([-1, -1], [1, 1]).contains(w)
    assert Z.contains(w)
    Y = Zonotope([5.0, 0.0], np.eye(2))
    assert is_disjoint(Z, Y)
    Y2 = Zonotope([1.2, 0.2], np.eye(2))
    ok, x = is_disjoint(Z, Y2, witness=True)
    assert not ok
    assert Z.contains(x)
    assert Y2.contains(x)


def test_tolerance_margin_bound():
    # 2 gamma_(m+4) M + TINY, with gamma_m = m u / (1 - m u).
    u = 2.0**-53
    assert tol.gamma(10) >= 10 * u / (1 - 10 * u)
    assert float(tol.margin(1.0, 6)) == pytest.approx(2 * 10 * u, rel=1e-6)
    assert float(tol.margin(0.0, 6)) == tol.TINY > 0


def test_sets_are_immutable():
    Z = Zonotope([0.0, 0.0], np.eye(2))
    with pytest.raises(ValueError):
        Z.generators[0, 0] = 5.0
    c = np.zeros(2)
    Z2 = Zonotope(c, np.eye(2))
    c[0] = 9.0  # constructor copied
    assert Z2.center[0] == 0.0


def test_support_is_rounded_outward():
    # 0.1 + 0.2 is not representable: the sound support is >= the exact 0.3 (as a Fraction).
    from fractions import Fraction

    Z = Zonotope([0.1], [[0.2]])
    assert Fraction(Z.support([1.0])) >= Fraction(0.1) + Fraction(0.2)
    assert Fraction(-Z.support([-1.0])) <= Fraction(0.1) - Fraction(0.2)
    assert math.isfinite(Z.support([1e300]))


def test_zero_generators_and_symmetry_helpers():
    Z = Zonotope([1.0, 0.0], [[1.0, 0.0, 0.0], [0.0, 0.0, 2.0]])
    R = Z.remove_zero_generators()
    assert R.n_generators == 2
    assert is_equivalent(R, Z)
    assert Zonotope([0.0, 0.0], np.zeros((2, 2))).remove_zero_generators().n_generators == 1
    assert Z.to_polygon().is_centrally_symmetric()
    assert not Polygon([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]]).is_centrally_symmetric()
