"""Soundness properties of the set operations (hypothesis tries to break them).

For every operation: points sampled from the operands map into the result (checked
through the result's support function, so no containment oracle is trusted), the
support-function identities hold, order reduction contains the original, the exact
2-D distance matches a dense brute force, and the outer polygon contains its disc.
"""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from reach import Box, Polygon, Zonotope, minkowski_sum, overapproximate
from tests.strategies import boxes, directions, points, polygons, zonotopes

SEEDS = st.integers(0, 2**32 - 1)


def _dirs(rng: np.random.Generator, n: int, k: int = 24) -> np.ndarray:
    D = rng.normal(size=(k, n))
    return np.vstack([D, np.eye(n), -np.eye(n)])


def _assert_points_in(Y, pts: np.ndarray, rng: np.random.Generator) -> None:
    """Every point satisfies d.x <= rho_Y(d) in many directions (and Y.box())."""
    B = Y.box()
    for d in _dirs(rng, Y.dim):
        rho = Y.support(d)
        assert np.all(pts @ d <= rho), (d, float((pts @ d).max()), rho)
    assert all(B.contains(x) for x in pts)


@given(zonotopes(max_gens=5), SEEDS, st.data())
def test_outer_linear_map_is_sound_in_exact_arithmetic(Z, seed, data):
    """Exact (rational) images of exact points of Z satisfy the float support bounds."""
    from fractions import Fraction as F

    rng = np.random.default_rng(seed)
    m = data.draw(st.integers(1, 4))
    M = data.draw(hnp.arrays(np.float64, (m, Z.dim), elements=st.floats(-3, 3)))
    Y = Z.outer_linear_map(M)
    c = [F(v) for v in Z.center]
    G = [[F(v) for v in row] for row in Z.generators]
    for _ in range(6):
        a = [F(int(v)) for v in rng.choice([-1, 0, 1], size=Z.n_generators)]
        x = [c[i] + sum(G[i][j] * a[j] for j in range(Z.n_generators)) for i in range(Z.dim)]
        y = [sum(F(M[r, i]) * x[i] for i in range(Z.dim)) for r in range(m)]
        for d in _dirs(rng, m, 6):
            assert F(Y.support(d)) >= sum(F(d[r]) * y[r] for r in range(m))
        B = Y.box()
        assert all(F(B.lo[r]) <= y[r] <= F(B.hi[r]) for r in range(m))


@given(zonotopes(max_gens=5), SEEDS, st.data())
def test_linear_map_matches_sampled_images(Z, seed, data):
    """linear_map is exact in real arithmetic: sampled images are inside up to the
    rounding of one matrix product (gamma |M| |x|)."""
    rng = np.random.default_rng(seed)
    m = data.draw(st.integers(1, 4))
    M = data.draw(hnp.arrays(np.float64, (m, Z.dim), elements=st.floats(-3, 3)))
    Y = Z.linear_map(M)
    pts = Z.sample(rng, 30) @ M.T
    slack = 1e-12 * (1.0 + np.abs(M) @ (np.abs(Z.center) + np.abs(Z.generators).sum(axis=1)))
    for d in _dirs(rng, m):
        assert np.all(pts @ d <= Y.support(d) + np.abs(d) @ slack)


@given(zonotopes(dim=2, max_gens=4), zonotopes(dim=2, max_gens=4), SEEDS)
def test_minkowski_sum_is_sound_and_adds_supports(X, Y, seed):
    rng = np.random.default_rng(seed)
    S = minkowski_sum(X, Y)
    pts = X.sample(rng, 20) + Y.sample(rng, 20)
    _assert_points_in(S, pts, rng)
    for d in _dirs(rng, 2):
        exact = X._support_impl(d) + Y._support_impl(d)
        assert abs(S._support_impl(d) - exact) <= 1e-9 * (1 + abs(exact) + np.abs(d).sum() * 20)


@given(polygons(), zonotopes(dim=2, max_gens=3), SEEDS)
def test_polygon_minkowski_sum_adds_supports(P, Z, seed):
    rng = np.random.default_rng(seed)
    S = P.minkowski_sum(Z)
    for d in _dirs(rng, 2):
        exact = P._support_impl(d) + Z._support_impl(d)
        assert S.support(d) >= exact - 1e-9 * (1 + abs(exact))
        assert S._support_impl(d) <= exact + 1e-9 * (1 + abs(exact))


@given(zonotopes(max_gens=4), st.data(), SEEDS)
def test_translate_project_product_are_sound(Z, data, seed):
    rng = np.random.default_rng(seed)
    v = data.draw(points(Z.dim))
    pts = Z.sample(rng, 25)
    _assert_points_in(Z.translate(v), pts + v, rng)
    dims = data.draw(st.lists(st.integers(0, Z.dim - 1), min_size=1, max_size=Z.dim, unique=True))
    _assert_points_in(Z.project(dims), pts[:, dims], rng)
    B = data.draw(boxes(dim=2))
    prod = Z.cartesian_product(B)
    other = B.sample(rng, 25)
    _assert_points_in(prod, np.hstack([pts, other]), rng)


@given(zonotopes(max_gens=6), st.floats(1.0, 3.0), SEEDS)
def test_girard_reduction_contains_the_original(Z, order, seed):
    rng = np.random.default_rng(seed)
    R = overapproximate(Z, Zonotope, order=order)
    assert R.n_generators <= max(int(np.floor(order * Z.dim)), Z.n_generators if Z.n_generators <= order * Z.dim else 0)
    for d in _dirs(rng, Z.dim, 60):
        assert R.support(d) >= Z._support_impl(d)
    _assert_points_in(R, Z.sample(rng, 30), rng)


@given(st.one_of(zonotopes(max_gens=5), boxes(), polygons()), SEEDS)
def test_box_contains_samples(X, seed):
    pts = X.sample(np.random.default_rng(seed), 50)
    B = overapproximate(X, Box)
    assert all(B.contains(x) for x in pts)


@settings(max_examples=30)
@given(zonotopes(dim=2, max_gens=5), points(2), SEEDS)
def test_exact_2d_distance_matches_brute_force(Z, q, seed):
    """Distance to a 2-D zonotope: exact algorithm vs dense samples of the set.

    The sound value is a lower bound of every sampled distance, and within the
    sampling resolution of the best sampled one; the closest-point coefficients
    realise it.
    """
    rng = np.random.default_rng(seed)
    d = Z.distance(q)
    # Dense samples: the boundary (vertex chain, finely subdivided) plus the interior.
    V = Z.vertices()
    cloud = np.vstack([_boundary_samples(V), Z.sample(rng, 2000)])
    brute = np.hypot(*(cloud - q).T).min()
    scale = 1.0 + np.abs(q).sum() + np.abs(Z.center).sum() + np.abs(Z.generators).sum()
    assert d <= brute + 1e-12 * scale
    if d == 0.0:
        # Inside (or within rounding): an independent LP finds coefficients for q
        # (or q is within rounding of the set).
        assert _lp_member(Z, q) or brute <= 1e-9 * scale
    else:
        assert brute - d <= _longest_edge(V) / 399 + 1e-9 * scale
    a = Z.closest_point_coefficients(q)
    assert np.all(np.abs(a) <= 1.0)
    x = Z.center + Z.generators @ a
    assert abs(np.hypot(*(x - q)) - d) <= 1e-7 * scale


def _boundary_samples(V: np.ndarray) -> np.ndarray:
    """400 points on each edge of the closed vertex chain V (V itself for a point)."""
    if V.shape[0] < 2:
        return V
    t = np.linspace(0.0, 1.0, 400)[:, None]
    E = np.roll(V, -1, axis=0)
    return np.vstack([(1 - t) * V[i] + t * E[i] for i in range(V.shape[0])])


def _longest_edge(V: np.ndarray) -> float:
    return 0.0 if V.shape[0] < 2 else float(np.hypot(*(np.roll(V, -1, axis=0) - V).T).max())


def _lp_member(Z: Zonotope, q: np.ndarray) -> bool:
    """Independent membership oracle: is c + G a = q feasible with |a| <= 1 (scipy LP)?"""
    from scipy.optimize import linprog

    p = Z.n_generators
    res = linprog(np.zeros(p), A_eq=Z.generators, b_eq=q - Z.center, bounds=[(-1.0, 1.0)] * p, method="highs")
    return bool(res.status == 0)


@given(polygons(), points(2))
def test_polygon_distance_matches_brute_force(P, q):
    V = P.vertices
    brute = np.hypot(*(_boundary_samples(V) - q).T).min()
    d = P.distance(q)
    scale = 1.0 + np.abs(q).sum() + np.abs(V).sum()
    inside = P.contains(q)
    assert d <= brute + 1e-12 * scale
    if not inside:
        assert brute - d <= _longest_edge(V) / 399 + 1e-9 * scale
    else:
        assert d == 0.0


@given(points(2), st.floats(1e-3, 50.0), st.integers(3, 40), directions(2))
def test_outer_polygon_contains_the_disc(c, r, sides, d):
    """Apothem >= radius: rho_P(d) >= c.d + r |d| in every direction (edge normals too)."""
    P = Polygon.outer_regular(c, r, sides)
    u = d / np.hypot(*d)
    assert P._support_impl(u) >= float(c @ u) + r
    N, _ = P.halfspaces()
    for n in N:
        nu = n / np.hypot(*n)
        assert P._support_impl(nu) >= float(c @ nu) + r
    if sides % 2 == 0:
        Z = P.to_zonotope()
        assert Z.n_generators == sides // 2
        assert Z._support_impl(u) >= float(c @ u) + r
        for n in N:
            nu = n / np.hypot(*n)
            assert Z._support_impl(nu) >= float(c @ nu) + r


@given(zonotopes(dim=2, max_gens=5))
def test_polygon_to_zonotope_round_trip_contains(Z):
    """A 2-D zonotope's polygon is centrally symmetric; converting back contains it."""
    P = Z.to_polygon()
    if P.n_vertices < 3:
        return
    Z2 = P.to_zonotope()
    rng = np.random.default_rng(0)
    for d in _dirs(rng, 2, 40):
        assert Z2._support_impl(d) >= Z._support_impl(d) - 1e-12 * (1 + np.abs(Z.generators).sum() + np.abs(Z.center).sum())
    # ... and exceeds it by rounding only: its vertices are within ulps of Z.
    scale = 1 + np.abs(Z.generators).sum() + np.abs(Z.center).sum()
    assert all(Z.distance(v) <= 1e-12 * scale for v in Z2.vertices())
