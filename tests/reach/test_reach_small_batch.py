"""Fast paths of the counterexample and UNKNOWN paths (issue 16, "Reach at scale").

With the early exit the sample tiers take their first entry alone through tier 1
and the exact tier, so a counterexample usually costs one single-problem exact tier:
:mod:`reach.geometry2d` computes one problem on a scalar path (a stacked buffer for
edges and offsets, one product and one pairwise sum for the cross products,
projections and squared lengths, the per-problem scale, box test and closest edge as
Python floats), takes the absolute values of ``c`` and ``G`` once for the vertex error
and the margin, and flips generators with one comparison. The terminal search caches
its pair-independent grid spread per plan. These tests hold the new code to the
implementation it replaced, restated below as the oracle operation by operation: the
same bits (compared as integers, so that ``-0.0`` and ``0.0`` and NaN payloads count)
for vertices, distances, closest edges, edge positions, the vertex rounding bound and
the distance margin, on degenerate generators (zero, parallel, a tiny generator tied
in angle with a large one, signed zeros), tiny and huge coordinates (``2**-1060`` to
``2**900``), and query points far, near, inside, at the centre, on a vertex, on an edge
and at the origin; the sample tiers' bounds, tiers and directions up to the first
failure, and entry by entry independent of the batch; the segments' tier 0 on both
paths; the terminal search's directions. The checker's verdicts on the same scenes
are the subject of ``test_reach_fast_paths.py`` and ``test_reach_pruning.py``.
"""
from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.typing import NDArray

from bbverify import reachability_checker as rc
from reach import _tolerance as tol
from reach import geometry2d

SEEDS = st.integers(0, 2**32 - 1)


# ----------------------------------------------------------------- the oracle
# The former implementation (reach/geometry2d.py before the small-batch rewrite),
# copied verbatim apart from the names.
def _old_canonical_generators(
    G: NDArray[np.float64],
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.intp]]:
    """Flip generators into the upper half plane and sort them by angle.

    Returns the sorted flipped generators ``(B, 2, m)`` (contiguous), the flip signs
    ``(B, m)`` (+1 or -1, in original column order) and the sort order ``(B, m)``.
    """
    gx = G[:, 0, :]
    gy = G[:, 1, :]
    flip = (gy < 0.0) | ((gy == 0.0) & (gx < 0.0))
    sign = np.where(flip, -1.0, 1.0)
    H = G * sign[:, None, :]  # exact (a sign change)
    # Angles lie in [0, pi). arctan2 is monotone in the true angle up to one ulp, so
    # two generators can only be mis-ordered when they are parallel to within ~1e-16
    # rad; swapping such a pair moves the polygon by at most |g| * 1e-16, far below
    # the rounding margin applied to every distance.
    order = np.argsort(np.arctan2(H[:, 1, :], H[:, 0, :]), axis=1, kind="stable")
    B, m = order.shape
    # One gather for both coordinates: flat index (2 b + i) m + order[b, t].
    base = np.arange(0, 2 * B * m, m, dtype=np.intp).reshape(B, 2, 1)
    return np.take(H, order[:, None, :] + base), sign, order


def _old_vertices(c: NDArray[np.float64], Hs: NDArray[np.float64]) -> NDArray[np.float64]:
    """Vertices ``(B, 2, 2m)`` (coordinate-major) from centres ``(B, 2)`` and sorted
    flipped generators ``(B, 2, m)`` (:func:`_canonical_generators`); see
    :func:`zonotope_vertices`."""
    B, _, m = Hs.shape
    start = c - Hs.sum(axis=2)  # (B, 2): the lowest vertex
    steps = 2.0 * np.cumsum(Hs, axis=2)  # (B, 2, m)
    top = start + steps[:, :, -1]
    V = np.empty((B, 2, 2 * m))
    V[:, :, 0] = start
    V[:, :, 1:m] = start[:, :, None] + steps[:, :, :-1]
    V[:, :, m] = top
    V[:, :, m + 1 :] = top[:, :, None] - steps[:, :, :-1]
    return V


def _old_polygon_distance(
    V: NDArray[np.float64], q: NDArray[np.float64], vertex_error: NDArray[np.float64] | None = None
) -> tuple[NDArray[np.float64], NDArray[np.intp], NDArray[np.float64]]:
    """:func:`point_polygon_distance` on coordinate-major vertices ``(B, 2, N)`` and
    query points ``(B, 2)`` (the same arithmetic, operation by operation, in fewer
    numpy calls: the batch is often one small problem, where call overhead dominates).

    ``vertex_error`` (B,): a bound on how far each computed vertex coordinate lies
    from the exact polygon's (a zonotope's vertices are rounded sums). Then the inside
    test allows each edge's cross product the rounding it can carry and the box test
    that error, so that no point of the exact polygon is ever called outside: a
    nearly degenerate edge (a tiny generator, or the closing edge, computed along two
    rounding paths) can otherwise get a cross product of the wrong sign, and an
    interior point would get the distance to its nearest edge instead of 0. Calling
    a point within the rounding of an edge inside gives 0, which is a lower bound.
    ``None``: the vertices are exact (a polygon given by its vertices).
    """
    B, _, n = V.shape
    E = np.empty((B, 2, n))
    E[:, :, :-1] = V[:, :, 1:] - V[:, :, :-1]
    E[:, :, -1] = V[:, :, 0] - V[:, :, -1]
    W = q[:, :, None] - V
    # Scale each problem by a power of two (exact) so that the products below neither
    # underflow (tiny polygons) nor overflow; distances are scaled back exactly.
    _, ex = np.frexp(np.maximum(np.abs(W).max(axis=(1, 2)), np.abs(E).max(axis=(1, 2))))
    sc = np.ldexp(1.0, np.minimum(np.maximum(-ex, -1020), 1020))  # 2^1020 stays finite
    sc3 = sc[:, None, None]
    E *= sc3
    W *= sc3
    Ex, Ey, Wx, Wy = E[:, 0], E[:, 1], W[:, 0], W[:, 1]
    cross = Ex * Wy - Ey * Wx
    if vertex_error is None:
        in_box = ((V.min(axis=2) <= q) & (q <= V.max(axis=2))).all(axis=1)
        inside = (cross >= 0.0).all(axis=1) & in_box
    else:
        # Exact vertex v, computed v' with |v' - v| <= e per coordinate: the exact edge
        # and offset differ from the computed ones by at most 2e + u|E'| and
        # e + u|W'| per coordinate, so the exact cross product differs from the
        # computed one by at most (in the scaled units of E, W)
        # 2 (2e + u|E|)(|W| + e + u|W|) + 2 |E| (e + u|W|) + 3 u |E| |W| (the products
        # and the subtraction, |.| the 1-norms); 8 (e + u (|E| + |W|)) (|E| + |W| + 2e)
        # bounds it, rounded up by the 1 + 2^-40 factor. An exact cross product >= 0
        # (a point of the exact polygon) then never fails the test below.
        # (An overflow to inf calls the point inside: distance 0, still a lower bound.)
        with np.errstate(over="ignore"):
            e = (vertex_error * sc)[:, None]
            e1 = np.abs(Ex) + np.abs(Ey)
            w1 = np.abs(Wx) + np.abs(Wy)
            slack = 8.0 * (e + tol.UNIT_ROUNDOFF * (e1 + w1)) * (e1 + w1 + 2.0 * e) * (1.0 + 2.0**-40)
        eb = vertex_error[:, None]
        in_box = ((V.min(axis=2) - eb <= q) & (q <= V.max(axis=2) + eb)).all(axis=1)
        inside = (cross >= -slack).all(axis=1) & in_box
    den = Ex * Ex + Ey * Ey
    num = Wx * Ex + Wy * Ey
    pos = den > 0.0
    with np.errstate(divide="ignore", invalid="ignore"):
        s = np.where(pos, np.minimum(np.maximum(num / np.where(pos, den, 1.0), 0.0), 1.0), 0.0)
    d = np.hypot(Wx - s * Ex, Wy - s * Ey)  # hypot: no underflow of tiny distances
    edge = np.argmin(d, axis=1)
    flat = edge + np.arange(B, dtype=np.intp) * n
    dist = np.where(inside, 0.0, np.take(d, flat) / sc)
    return dist, np.where(inside, -1, edge), np.where(inside, 0.0, np.take(s, flat))


def _old_distance_margin(
    c: NDArray[np.float64], G: NDArray[np.float64], q: NDArray[np.float64]
) -> NDArray[np.float64]:
    """Return the rounding margin of the zonotope-to-point distance, shape (B,).

    Magnitude ``M = |q|_1 + |c|_1 + 2 sum_j |g_j|_1``, chain length ``m + 16`` (the
    vertex sums, the edge projection and the norm).
    """
    M = np.abs(q).sum(axis=1) + np.abs(c).sum(axis=1) + 2.0 * np.abs(G).sum(axis=(1, 2))
    return tol.margin(M, G.shape[2] + 16)


def _old_vertex_error(c: NDArray[np.float64], G: NDArray[np.float64]) -> NDArray[np.float64]:
    """A bound on the rounding of every computed vertex coordinate of
    :func:`zonotope_vertices`, per zonotope (B,).

    A vertex coordinate is ``c - sum h + 2 (h_1 + ... + h_t)`` (lower chain) or that
    top vertex minus ``2 (h_1 + ... + h_t)`` (upper chain), summed along at most
    ``m + 3`` roundings of terms no larger than ``|c| + 5 sum |h|``:
    ``gamma_(m+4) (|c| + 5 sum_j |g_j|)`` (the largest coordinate), rounded up.
    """
    m = G.shape[2]
    mag = np.abs(c).max(axis=1) + 5.0 * np.abs(G).sum(axis=2).max(axis=1)
    return tol.round_up(tol.gamma(m + 4) * mag, 2)




def _old_segment_xy(
    ax: NDArray[np.float64], ay: NDArray[np.float64], ex: NDArray[np.float64], ey: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """(computed distance, magnitude ``|a| + |e|``) from coordinate arrays.

    Each problem is first scaled by a power of two (exact) so that its largest
    coordinate is near 1: the products below then neither overflow nor lose
    accuracy to gradual underflow (an underflowed product is off by up to
    ``2**-1074`` absolutely, which the relative margin would not cover for tiny
    inputs); the results are scaled back exactly.
    """
    with np.errstate(invalid="ignore", divide="ignore", over="ignore", under="ignore"):
        big = np.maximum(np.maximum(np.abs(ax), np.abs(ay)), np.maximum(np.abs(ex), np.abs(ey)))
        _, expo = np.frexp(big)
        sc = np.ldexp(1.0, np.minimum(np.maximum(-expo, -1020), 1020))  # -clip(expo, -1020, 1020)
        ax, ay, ex, ey = ax * sc, ay * sc, ex * sc, ey * sc
        bx, by = ax + ex, ay + ey
        ae = ax * ex + ay * ey
        be = bx * ex + by * ey
        na = np.hypot(ax, ay)
        ne = np.hypot(ex, ey)
        line = np.abs(ax * ey - ay * ex) / ne
        # e == 0 gives a.e == 0: the first branch (|a|), never the line (0 / 0).
        out: NDArray[np.float64] = np.where(ae >= 0, na, np.where(be <= 0, np.hypot(bx, by), line)) / sc
        return out, (na + ne) / sc


def _old_segment_distance_lower_xy(
    ax: NDArray[np.float64], ay: NDArray[np.float64], ex: NDArray[np.float64], ey: NDArray[np.float64]
) -> NDArray[np.float64]:
    """:func:`segment_distance_lower` from coordinate arrays (same shapes, broadcast)."""
    dist, mag = _old_segment_xy(ax, ay, ex, ey)
    with np.errstate(invalid="ignore", over="ignore"):
        out = dist - tol.margin(mag, 8)
    res: NDArray[np.float64] = np.where(np.isfinite(out), out, -np.inf)
    return res


def _old_segment_tier0(ax, ay, bx, by, r):
    seg = _old_segment_distance_lower_xy(ax, ay, bx - ax, by - ay)
    return seg - r - tol.margin(np.abs(seg) + r, 2)


def _old_zonotope_distance_data(c, G, q):
    Hs, sign, order = _old_canonical_generators(G)
    V = _old_vertices(c, Hs)
    dist, edge, s = _old_polygon_distance(V, q, _old_vertex_error(c, G))
    return dist, edge, s, sign, order, V


def _bits(a: NDArray[np.float64]) -> NDArray[np.int64]:
    return np.ascontiguousarray(a, dtype=np.float64).view(np.int64)


def _same_bits(got, want) -> None:
    got, want = np.asarray(got), np.asarray(want)
    assert got.shape == want.shape
    if got.dtype.kind == "f":
        np.testing.assert_array_equal(_bits(got), _bits(want))
    else:
        np.testing.assert_array_equal(got, want)


# ----------------------------------------------------------------- inputs
@st.composite
def zonotope_batches(draw, one=False):
    rng = np.random.default_rng(draw(SEEDS))
    B = 1 if one else draw(st.integers(1, 9))
    m = draw(st.integers(1, 20))
    scale = 2.0 ** draw(st.sampled_from([0, 0, 0, -30, 30, -500, 500, -900, 900, -1060]))
    G = rng.normal(size=(B, 2, m)) * scale
    shape = draw(st.sampled_from(["generic", "zero", "parallel", "flat", "axis", "point", "tiny", "signed_zero"]))
    if shape == "zero":
        G[:, :, rng.integers(0, m)] = 0.0
    elif shape == "parallel":
        G[:, :, 1:] = G[:, :, :1] * rng.normal(size=(1, 1, m - 1))
    elif shape == "flat":
        G[:, 1, :] = 0.0
    elif shape == "axis":
        G = np.round(G / scale) * scale
    elif shape == "point":
        G[:] = 0.0
    elif shape == "tiny":
        # A tiny generator tied in angle with a large one, beside diagonal columns
        # (the rounding radius of a difference zonotope).
        G[:, :, 0] = G[:, :, -1] * 1e-12
        if m >= 3:
            G[:, :, 1] = 0.0
            G[:, 0, 1] = 1e-13 * scale
    elif shape == "signed_zero":
        G[:, 1, :] = rng.choice([0.0, -0.0], size=(B, m))
        G[:, 0, rng.integers(0, m)] = -0.0
    c = rng.normal(size=(B, 2)) * scale * draw(st.sampled_from([0.0, 1.0, 1e3]))
    where = draw(st.sampled_from(["far", "near", "centre", "inside", "vertex", "edge", "origin"]))
    if where == "far":
        q = c + rng.normal(size=(B, 2)) * scale * 10.0
    elif where == "near":
        q = c + rng.normal(size=(B, 2)) * scale
    elif where == "centre":
        q = c.copy()
    elif where == "inside":
        q = c + 0.3 * (G * rng.uniform(-1, 1, size=(B, 1, m))).sum(axis=2)
    elif where == "vertex":
        q = c + G.sum(axis=2)
    elif where == "edge":
        # The midpoint of an edge of the computed vertices (on the boundary).
        V = np.transpose(_old_vertices(c, _old_canonical_generators(G)[0]), (0, 2, 1))
        t = rng.integers(0, 2 * m)
        q = 0.5 * (V[:, t] + V[:, (t + 1) % (2 * m)])
    else:
        q = np.zeros((B, 2))
    return c, G, q


# ----------------------------------------------------------------- the properties
@settings(max_examples=600, deadline=None)
@given(zonotope_batches())
def test_small_batch_zonotope_geometry_has_the_former_bits(batch):
    c, G, q = batch
    with np.errstate(all="ignore"):
        want_H = _old_canonical_generators(G)
        want_V = _old_vertices(c, want_H[0])
        want = _old_zonotope_distance_data(c, G, q)
        want_ve = _old_vertex_error(c, G)
        want_margin = _old_distance_margin(c, G, q)
    for got_a, want_a in zip(geometry2d._canonical_generators(G), want_H, strict=True):
        _same_bits(got_a, want_a)
    _same_bits(geometry2d._vertices(c, want_H[0]), want_V)
    _same_bits(geometry2d.vertex_error(c, G), want_ve)
    _same_bits(geometry2d.distance_margin(c, G, q), want_margin)
    data = geometry2d.zonotope_distance_data(c, G, q)
    for got_a, want_a in zip(data, want, strict=True):
        _same_bits(got_a, want_a)


@settings(max_examples=600, deadline=None)
@given(zonotope_batches())
def test_origin_distance_lower_has_the_former_bits(batch):
    c, G, _ = batch
    q = np.zeros_like(c)
    with np.errstate(all="ignore"):
        want = _old_zonotope_distance_data(c, G, q)
        want_lower = np.maximum(want[0] - _old_distance_margin(c, G, q), 0.0)
    lower, data = geometry2d.origin_distance_lower(c, G)
    _same_bits(lower, want_lower)
    for got_a, want_a in zip(data, want, strict=True):
        _same_bits(got_a, want_a)


@settings(max_examples=600, deadline=None)
@given(zonotope_batches(one=True))
def test_single_problem_path_has_the_former_bits(batch):
    """One problem (the early exit's lead entry) takes a scalar path: the former bits."""
    test_origin_distance_lower_has_the_former_bits.hypothesis.inner_test(batch)
    test_small_batch_zonotope_geometry_has_the_former_bits.hypothesis.inner_test(batch)


@settings(max_examples=400, deadline=None)
@given(zonotope_batches())
def test_exact_vertex_polygon_distance_has_the_former_bits(batch):
    """The polygon path (exact vertices, no vertex error): the same bits too."""
    c, G, q = batch
    with np.errstate(all="ignore"):
        V = _old_vertices(c, _old_canonical_generators(G)[0])
        want = _old_polygon_distance(V, q)
    for got_a, want_a in zip(geometry2d._polygon_distance(V, q), want, strict=True):
        _same_bits(got_a, want_a)


def test_the_comparison_can_fail():
    """The bit comparison is not vacuous: it tells ``-0.0`` from ``0.0`` and one ulp
    apart, and a moved polygon gets another distance."""
    np.testing.assert_raises(AssertionError, _same_bits, np.array([-0.0]), np.array([0.0]))
    np.testing.assert_raises(AssertionError, _same_bits, np.array([1.0]), np.array([np.nextafter(1.0, 2.0)]))
    c = np.array([[3.0, 0.5]])
    G = np.array([[[1.0, 0.2, -0.3], [0.1, 1.0, 0.4]]])
    q = np.zeros((1, 2))
    V = _old_vertices(c, _old_canonical_generators(G)[0])
    d1 = geometry2d._polygon_distance(V, q)[0]
    d2 = geometry2d._polygon_distance(V + 1e-3, q)[0]
    np.testing.assert_raises(AssertionError, _same_bits, d2, d1)


@settings(max_examples=60, deadline=None)
@given(SEEDS, st.sampled_from([2, 3, 7]), st.sampled_from([1, 4, 12]), st.sampled_from(["safe", "unsafe", "unknown"]))
def test_segment_radius_separation_paths_have_the_former_bits(seed, N, K, kind):
    """The grid path and the entry path of the segments' tier 0 (the gathers now take
    both coordinates at once): the former formula's bits on the same centres."""
    from bbverify.reachability_checker import grid_scene

    rng = np.random.default_rng(seed)
    checker, x, proposal = grid_scene(N, K, kind)
    x = x + rng.normal(size=x.shape) * 0.3
    U = proposal.commands + rng.normal(size=proposal.commands.shape) * 0.1
    seq = checker.spec.plan(K).propagate(x, U)
    ia, ja = checker.spec.pairs
    dims = checker.spec.position_dims
    pd = seq.pair_differences(ia, ja)
    xs, ys = pd[:, dims[0]], pd[:, dims[1]]
    R = seq._radius(dims)
    rho = 2.0 * R[:, 0] + seq.margin
    r = np.maximum(rho[:-1], rho[1:])[:, None]
    with np.errstate(all="ignore"):
        want = _old_segment_tier0(xs[:-1], ys[:-1], xs[1:], ys[1:], r)
    _same_bits(seq.segment_radius_separation(ia, ja, dims), want)
    n = int(rng.integers(1, 3 * K * ia.size + 1))
    ks = rng.integers(0, K, size=n).astype(np.intp)
    ps = rng.integers(0, ia.size, size=n)
    _same_bits(seq.segment_radius_separation_at(ks, ia[ps], ja[ps], dims), want[ks, ps])


_SPECIAL = (0.0, -0.0, 1.0, -1.0, 2.0**-1074, -(2.0**-1060), 2.0**900, -(2.0**1000), 1e308, np.inf, -np.inf, np.nan)


@st.composite
def segment_problems(draw):
    """Coordinate arrays ``(ax, ay, ex, ey)`` of one shape: random scales from
    ``2**-1070`` to ``2**1000``, special values, and batches where every ``a . e >= 0``
    (segments leading away from the origin: the branch that skips the other two)."""
    rng = np.random.default_rng(draw(SEEDS))
    shape = draw(st.sampled_from([(), (1,), (5,), (3, 4), (0,)]))
    out = []
    for _ in range(4):
        v = rng.normal(size=shape) * 2.0 ** float(rng.integers(-1070, 1000))
        if rng.random() < 0.3:
            v = np.where(rng.random(shape) < 0.4, rng.choice(_SPECIAL, size=shape), v)
        out.append(np.asarray(v, dtype=np.float64))
    if draw(st.booleans()):  # e a positive multiple of a: a . e >= 0 everywhere
        f = np.abs(rng.normal(size=shape)) * 2.0 ** float(rng.integers(-40, 40))
        out[2], out[3] = out[0] * f, out[1] * f
    return out


@given(segment_problems())
@settings(max_examples=300, deadline=None)
def test_segment_distance_has_the_former_bits(problem):
    """``_segment_xy`` (which skips the line and far-end branches when every ``a . e >= 0``)
    gives the former formula's distance and magnitude bit for bit, NaN and inf included."""
    with np.errstate(all="ignore"):
        want = _old_segment_xy(*problem)
        got = geometry2d._segment_xy(*problem)
        _same_bits(geometry2d.segment_distance_lower_xy(*problem), _old_segment_distance_lower_xy(*problem))
    for g, w in zip(got, want, strict=True):
        _same_bits(g, w)


def _old_sample_tiers(seq, ks, ia, ja, lower, dims, threshold, first_failure):
    """The former BlockReachSequence._sample_tiers (tier 1 through the public
    pair_min_projection, which regathers the centres), restated."""
    from reach.reachability import _chunks, _dims_index, direction_distance_bound

    lower = np.array(lower, dtype=np.float64)
    method = np.zeros(lower.shape, dtype=np.int8)
    directions = np.zeros((lower.shape[0], 2))
    d = _dims_index(tuple(dims))
    for chunk in _chunks(np.arange(lower.shape[0], dtype=np.intp), first_failure, 256, 4):
        kc = ks[chunk]
        dc = seq.centers[kc, ia[chunk]][:, d] - seq.centers[kc, ja[chunk]][:, d]
        nrm = np.hypot.reduce(dc, axis=1)
        ok = nrm > 0.0
        e1 = chunk[ok]
        if e1.size:
            w = dc[ok] / nrm[ok][:, None]
            lb1 = direction_distance_bound(seq.pair_min_projection(ks[e1], ia[e1], ja[e1], w, dims), w)
            better = lb1 > lower[e1]
            lower[e1[better]] = lb1[better]
            method[e1[better]] = 1
            directions[e1[better]] = w[better]
        for sub in _chunks(chunk[lower[chunk] <= threshold], first_failure, 8):
            lower[sub] = seq.exact_pair_distance(ks[sub], ia[sub], ja[sub], dims)
            method[sub] = 2
            directions[sub] = 0.0
            if first_failure and not (lower[sub] > threshold).all():
                return lower, method, directions
    return lower, method, directions


@settings(max_examples=80, deadline=None)
@given(SEEDS, st.sampled_from([2, 3, 7, 14]), st.sampled_from([1, 3, 12]), st.booleans(), st.booleans(),
       st.sampled_from(["A", "B"]))
def test_sample_tiers_have_the_former_bits(seed, N, K, first_failure, coincide, case):
    """Tiers 1 and 2 on (step, pair) entries, with tier 1 on the centres it gathered
    itself: the former bounds, tiers and directions, bit for bit, including entries
    with coincident centres (no tier-1 direction) and shared or disturbance
    generators."""
    from bbverify.reachability_checker import robot_scene

    rng = np.random.default_rng(seed)
    checker, x, proposal = robot_scene(case, N, K, radius=float(rng.uniform(0.5, 4.0)))
    x = x + rng.normal(size=x.shape) * 0.2
    if coincide:
        x[4:6] = x[0:2]  # agents 0 and 1 at the same position: a zero centre difference
        x[6:8] = x[2:4]
    seq = checker.spec.plan(K).propagate(x, proposal.commands)
    ia, ja = checker.spec.pairs
    n = int(rng.integers(1, 40))
    ks = np.sort(rng.integers(0, K + 1, size=n)).astype(np.intp)
    ps = rng.integers(0, ia.size, size=n)
    if coincide:
        ps[: max(1, n // 3)] = 0
    lower0 = seq.radius_separation_at(ks, ia[ps], ja[ps], checker.spec.position_dims)
    thr = float(rng.choice([checker.spec.d_min, 3.0, 10.0]))
    args = (ks, ia[ps], ja[ps], lower0, checker.spec.position_dims, thr, first_failure)
    with np.errstate(all="ignore"):
        want = _old_sample_tiers(seq, *args)
        got = seq._sample_tiers(*args)
    # With the early exit, entries after the first failure keep cheaper bounds (the
    # new code stops after the lead entry when it fails, the former after its
    # chunk): the first failing entry and everything up to it have the former bits,
    # and without a failure every entry has.
    bad_w = np.nonzero(~(want[0] > thr))[0]
    bad_g = np.nonzero(~(got[0] > thr))[0]
    upto = n
    if first_failure and bad_w.size:
        assert bad_g.size
        assert bad_g[0] == bad_w[0]
        upto = int(bad_w[0]) + 1
    else:
        assert np.array_equal(bad_g, bad_w)
    for g_arr, w_arr in zip(got, want, strict=True):
        _same_bits(g_arr[:upto], w_arr[:upto])


@settings(max_examples=80, deadline=None)
@given(SEEDS, st.sampled_from([2, 3, 7]), st.sampled_from([1, 3, 12]), st.integers(1, 40))
def test_sample_tiers_each_entry_is_independent_of_its_batch(seed, N, K, n):
    """The lead entry alone and the rest in one batch, or all in one batch: the same
    bits entry by entry (tier 1's projections and the exact tier are per-entry
    arithmetic), so the chunking cannot change a bound."""
    from bbverify.reachability_checker import robot_scene

    rng = np.random.default_rng(seed)
    checker, x, proposal = robot_scene("A", N, K, radius=float(rng.uniform(0.5, 4.0)))
    seq = checker.spec.plan(K).propagate(x + rng.normal(size=x.shape) * 0.2, proposal.commands)
    ia, ja = checker.spec.pairs
    ks = np.sort(rng.integers(0, K + 1, size=n)).astype(np.intp)
    ps = rng.integers(0, ia.size, size=n)
    pos = checker.spec.position_dims
    lower0 = seq.radius_separation_at(ks, ia[ps], ja[ps], pos)
    thr = 1e9  # every entry goes through both tiers
    with np.errstate(all="ignore"):
        whole = seq._sample_tiers(ks, ia[ps], ja[ps], lower0, pos, thr, False)
        for b in range(n):
            one = seq._sample_tiers(ks[b : b + 1], ia[ps[b : b + 1]], ja[ps[b : b + 1]], lower0[b : b + 1], pos, thr, False)
            for g_arr, w_arr in zip(one, whole, strict=True):
                _same_bits(g_arr, w_arr[b : b + 1])


# The former terminal search (bbverify/reachability_checker.py before the spread cache
# and the shared rounding-radius length), restated.
def _old_terminal_directions(self, seq, ps):
    """Pick a direction per pair for the terminal certificate (untrusted search).

    Tier 0 (closed form): with ``R_p, R_v`` the pair's radius bounds, the unit
    directions with ``w . dp_c >= d_min + R_p`` and ``w . dv_c >= R_v`` form two
    arcs; the midpoint of their intersection works for the exact supports too.
    Tier 1, for pairs where the arcs miss: a grid of 256 directions scored with
    the exact supports.
    """
    spec = self.spec
    ia, ja = self._I[ps], self._J[ps]
    K = seq.horizon
    C = seq.pair_differences_at(K, ia, ja).T  # (len(ps), s)
    dp = C[:, list(spec.position_dims)]
    dv = C[:, list(spec.velocity_dims)]
    Rp = 2.0 * seq._radius(spec.position_dims)[K].max() + seq.margin[K]
    Rv = 2.0 * seq._radius(spec.velocity_dims)[K].max() + seq.margin[K]
    na, nb = np.hypot(dv[:, 0], dv[:, 1]), np.hypot(dp[:, 0], dp[:, 1])
    with np.errstate(invalid="ignore", divide="ignore"):  # clip by min/max: fewer calls
        ha = np.arccos(np.minimum(np.maximum(Rv / na, -1.0), 1.0))
        hb = np.arccos(np.minimum(np.maximum((spec.d_min + Rp) / nb, -1.0), 1.0))
    ta = np.arctan2(dv[:, 1], dv[:, 0])
    # Signed angle from dv to dp in (-pi, pi].
    delta = np.arctan2(dv[:, 0] * dp[:, 1] - dv[:, 1] * dp[:, 0], (dv * dp).sum(axis=1))
    lo = np.maximum(-ha, delta - hb)
    hi = np.minimum(ha, delta + hb)
    ok = (na > Rv) & (nb > spec.d_min + Rp) & (lo < hi)
    theta = ta + 0.5 * (lo + hi)
    W = np.stack([np.cos(theta), np.sin(theta)], axis=1)
    if not ok.all():
        W[~ok] = _old_grid_directions(self, seq, ps[~ok])
    return W

def _old_grid_directions(self, seq, ps):
    spec = self.spec
    grid = rc._TERMINAL_GRID  # (G, 2)
    steps = np.full(ps.shape[0], seq.horizon, dtype=np.intp)
    ia, ja = self._I[ps], self._J[ps]
    scores = []
    K = seq.horizon
    gens = seq.plan.gens_cat
    C = seq.pair_differences_at(K, ia, ja)  # (s, B)
    for dims in (spec.position_dims, spec.velocity_dims):
        d = list(dims)
        if gens is not None:
            # Shared generator shape: the support part, 2 sum_g |w . g| plus the
            # rounding box, is the same for every pair; one row per direction.
            spread = 2.0 * np.abs(grid @ gens[K][d]).sum(axis=1) + 2.0 * (np.abs(grid) @ seq.err[K][d])
            scores.append(C[d].T @ grid.T - spread)
        else:
            c, G = seq.pair_difference(steps, ia, ja, dims)
            scores.append(c @ grid.T - np.abs(np.einsum("gd,bdn->bgn", grid, G)).sum(axis=2))
    score = np.minimum(scores[0] - spec.d_min, scores[1])
    out = grid[np.argmax(score, axis=1)]
    return out


@settings(max_examples=60, deadline=None)
@given(SEEDS, st.sampled_from([2, 3, 7]), st.sampled_from([1, 4, 12]), st.sampled_from(["safe", "unsafe", "unknown"]),
       st.sampled_from(["A", "B"]))
def test_terminal_search_has_the_former_directions(seed, N, K, kind, case):
    """The terminal search's directions (closed form, then the grid for the pairs it
    misses): the former bits, also on pairs that need the grid."""
    rng = np.random.default_rng(seed)
    if case == "A":
        checker, x, proposal = rc.grid_scene(N, K, kind)
    else:
        checker, x, proposal = rc.robot_scene("B", N, K, radius=float(rng.uniform(1.0, 4.0)))
    x = x + rng.normal(size=x.shape) * float(rng.choice([0.0, 0.05, 0.5]))
    seq = checker.spec.plan(K).propagate(x, proposal.commands)
    ps = np.arange(checker.spec.pairs[0].size, dtype=np.intp)
    with np.errstate(all="ignore"):
        want = _old_terminal_directions(checker, seq, ps)
        got = checker._terminal_directions(seq, ps)
        want_grid = _old_grid_directions(checker, seq, ps)
        got_grid = checker._grid_directions(seq, ps)
    _same_bits(got, want)
    _same_bits(got_grid, want_grid)
    for p in ps[:3]:  # one pair at a time, as the checker's redo of a failed guess
        with np.errstate(all="ignore"):
            _same_bits(checker._terminal_directions(seq, ps[p : p + 1]), _old_terminal_directions(checker, seq, ps[p : p + 1]))
