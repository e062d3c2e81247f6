"""Batched exact 2-D geometry: zonotope vertices and point-to-convex-polygon distance.

These are the only implementations of the two algorithms in the library: the set
classes (:meth:`Zonotope.vertices`, :meth:`Zonotope.distance`, :meth:`Polygon.distance`)
call them with a batch of one, and the reachability checker calls them on all the
pair/step problems at once. Everything is plain numpy, so it runs without JIT.

Conventions: a batch of ``B`` planar zonotopes has centres ``c`` of shape ``(B, 2)``
and generators ``G`` of shape ``(B, 2, m)``, one generator per column.
"""

from __future__ import annotations

import functools
import math
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from reach import _tolerance as tol

__all__ = [
    "closest_point_coefficients",
    "origin_distance_lower",
    "point_polygon_distance",
    "segment_distance_lower",
    "segment_distance_lower_xy",
    "segment_origin_distance",
    "zonotope_vertices",
]


@functools.lru_cache(maxsize=64)
def _gather_base(B: int, m: int) -> NDArray[np.intp]:
    """Flat offsets ``(2 b + i) m`` of a (B, 2, m) array, shape (B, 2, 1) (read-only)."""
    out = np.arange(0, 2 * B * m, m, dtype=np.intp).reshape(B, 2, 1)
    out.flags.writeable = False
    return out


#: Multipliers (+1, -1) per row: [Wy, Wx] times them is [Wy, -Wx] (exact).
_PLUS_MINUS = np.array([[1.0], [-1.0]])
_PLUS_MINUS.flags.writeable = False


def _canonical_generators(
    G: NDArray[np.float64],
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.intp]]:
    """Flip generators into the upper half plane and sort them by angle.

    Returns the sorted flipped generators ``(B, 2, m)`` (contiguous), the flip signs
    ``(B, m)`` (+1 or -1, in original column order) and the sort order ``(B, m)``.
    """
    gx = G[:, 0, :]
    gy = G[:, 1, :]
    # Flip when gy < 0, or gy == 0 (either zero) and gx < 0: one comparison on
    # gy, or gx where gy is zero (a NaN gy compares false, as before).
    sign = np.where(np.where(gy == 0.0, gx, gy) < 0.0, -1.0, 1.0)
    H = G * sign[:, None, :]  # exact (a sign change)
    # Angles lie in [0, pi). arctan2 is monotone in the true angle up to one ulp, so
    # two generators can only be mis-ordered when they are parallel to within ~1e-16
    # rad; swapping such a pair moves the polygon by at most |g| * 1e-16, far below
    # the rounding margin applied to every distance.
    order = np.argsort(np.arctan2(H[:, 1, :], H[:, 0, :]), axis=1, kind="stable")
    B, m = order.shape
    # One gather for both coordinates: flat index (2 b + i) m + order[b, t].
    return np.take(H, order[:, None, :] + _gather_base(B, m)), sign, order


def _vertices(c: NDArray[np.float64], Hs: NDArray[np.float64]) -> NDArray[np.float64]:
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


def _polygon_distance(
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
    if B == 1 and vertex_error is not None:
        # One problem (the early exit's lead entry): the same arithmetic with the
        # per-problem scalars as Python floats, far fewer numpy calls.
        return _polygon_distance_one(V[0], q[0], float(vertex_error[0]))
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


def _polygon_distance_one(
    V: NDArray[np.float64], q: NDArray[np.float64], vertex_error: float
) -> tuple[NDArray[np.float64], NDArray[np.intp], NDArray[np.float64]]:
    """:func:`_polygon_distance` for one zonotope problem (vertices ``(2, N)``, ``q``
    ``(2,)``, its vertex error), bit for bit: the same operations element by element,
    with the per-problem scalars (the scale, the box test, the chosen edge) as Python
    floats (the same IEEE operations; ``math.frexp`` and ``math.ldexp`` are exact like
    their numpy counterparts). The early exit's lead entry is one such problem.

    The box test comes first and an inside point returns before the edge
    projections: the result of an inside point does not depend on them (a
    counterexample's exact tier is usually such a point)."""
    n = V.shape[1]
    lo = np.minimum.reduce(V, axis=1).tolist()
    hi = np.maximum.reduce(V, axis=1).tolist()
    q0, q1 = q.tolist()
    in_box = (
        lo[0] - vertex_error <= q0 and lo[1] - vertex_error <= q1
        and q0 <= hi[0] + vertex_error and q1 <= hi[1] + vertex_error
    )
    with np.errstate(over="ignore", divide="ignore", invalid="ignore"):
        Y = np.empty((3, 2, n))
        np.subtract(V[:, 1:], V[:, :-1], out=Y[2, :, :-1])
        np.subtract(V[:, 0], V[:, -1], out=Y[2, :, -1])
        np.subtract(q[:, None], V, out=Y[1])
        WE = Y[1:]
        aWE = np.abs(WE)
        ex = math.frexp(float(np.maximum.reduce(aWE, axis=None)))[1]
        sc = math.ldexp(1.0, min(max(-ex, -1020), 1020))  # 2^1020 stays finite
        WE *= sc
        np.multiply(Y[1, ::-1], _PLUS_MINUS, out=Y[0])
        P = Y * Y[2:3]
        S3 = P[:, 0] + P[:, 1]  # (3, N): cross, num, den
        if in_box:
            e = vertex_error * sc
            aWE *= sc
            w1e1 = aWE[:, 0] + aWE[:, 1]  # (2, N): |W|_1, |E|_1
            t1 = w1e1[1] + w1e1[0]
            neg_slack = -8.0 * (e + tol.UNIT_ROUNDOFF * t1) * (t1 + 2.0 * e) * (1.0 + 2.0**-40)
            if np.logical_and.reduce(S3[0] >= neg_slack):
                return np.zeros(1), np.full(1, -1, dtype=np.intp), np.zeros(1)
        num, den = S3[1], S3[2]
        pos = den > 0.0
        # The quotient where den <= 0 (a zero-length edge) is discarded by the
        # final where, so num / den takes the place of num / where(pos, den, 1).
        s = np.where(pos, np.minimum(np.maximum(num / den, 0.0), 1.0), 0.0)
        T = WE[0] - s * WE[1]  # W - s E
        d = np.hypot(T[0], T[1])  # hypot: no underflow of tiny distances
    edge = int(d.argmin())
    return np.array([d[edge] / sc]), np.array([edge], dtype=np.intp), np.array([s[edge]])


def merged_generators(G: NDArray[np.float64]) -> NDArray[np.float64]:
    """Return one zonotope's generators flipped, sorted by angle, zeros dropped and
    parallel ones merged, shape (2, r) (r >= 0).

    Two consecutive sorted generators whose computed cross product is <= 0 are parallel
    (or ordered wrongly by rounding, which only happens when they are parallel to within
    ~1e-16 rad); their sum spans the same segment set. The vertex list built from the
    result has exactly ``2 r`` vertices and is centrally symmetric by construction.
    """
    Hs, _, _ = _canonical_generators(G[None, :, :])
    H = Hs[0]
    keep = np.any(H != 0.0, axis=0)
    H = H[:, keep]
    out: list[NDArray[np.float64]] = []
    for g in H.T:
        if out and out[-1][0] * g[1] - out[-1][1] * g[0] <= 0.0:
            out[-1] = out[-1] + g
        else:
            out.append(g.copy())
    return np.array(out).T if out else np.zeros((2, 0))


def zonotope_vertices(
    c: NDArray[np.float64], G: NDArray[np.float64]
) -> NDArray[np.float64]:
    """Return the 2m boundary vertices of each planar zonotope, counter-clockwise.

    Parameters
    ----------
    c : numpy.ndarray, shape (B, 2)
        Centres.
    G : numpy.ndarray, shape (B, 2, m)
        Generators, one per column (zero or parallel generators allowed).

    Returns
    -------
    numpy.ndarray, shape (B, 2m, 2)
        Vertex ``t`` for ``t < m`` is ``c - sum g + 2 (g_(1) + ... + g_(t))`` with the
        generators flipped into the upper half plane and sorted by angle; vertices
        ``m .. 2m-1`` walk back along the upper chain. Zero or parallel generators
        produce repeated or collinear points; the polygon is still the zonotope.

    Notes
    -----
    Exact in real arithmetic (the boundary of a planar zonotope is the Minkowski sum
    of its generator segments, traversed by angle). In floats each coordinate is a
    sum of at most ``m + 1`` terms of magnitude ``|c| + sum |g|``.
    """
    Hs, _, _ = _canonical_generators(G)
    return np.transpose(_vertices(c, Hs), (0, 2, 1))


def point_polygon_distance(
    V: NDArray[np.float64], q: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.intp], NDArray[np.float64]]:
    """Return the computed Euclidean distance from ``q`` to each convex polygon.

    Parameters
    ----------
    V : numpy.ndarray, shape (B, N, 2)
        Vertices of convex polygons in counter-clockwise order (repeated and collinear
        vertices allowed; ``N = 1`` is a point, a back-and-forth list a segment).
    q : numpy.ndarray, shape (B, 2)
        Query points.

    Returns
    -------
    dist : numpy.ndarray, shape (B,)
        Computed distance (0 when ``q`` is inside), *without* rounding margin.
    edge : numpy.ndarray of intp, shape (B,)
        Index ``t`` of the closest edge ``V[t] -> V[t+1]``, or -1 when inside.
    s : numpy.ndarray, shape (B,)
        Position in [0, 1] of the closest point on that edge.

    Notes
    -----
    Inside test: every edge cross product ``(V[t+1]-V[t]) x (q - V[t]) >= 0`` *and* ``q``
    within the bounding box of the vertices (the box test makes the test exact for
    degenerate polygons: a segment or a point). Outside: the minimum over edges of
    the point-to-segment distance. The computed value overestimates the exact one by
    at most a few ulps of ``|q| + max |V|`` (see :func:`reach._tolerance.margin`).
    """
    return _polygon_distance(np.transpose(V, (0, 2, 1)), q)


def distance_margin(
    c: NDArray[np.float64], G: NDArray[np.float64], q: NDArray[np.float64]
) -> NDArray[np.float64]:
    """Return the rounding margin of the zonotope-to-point distance, shape (B,).

    Magnitude ``M = |q|_1 + |c|_1 + 2 sum_j |g_j|_1``, chain length ``m + 16`` (the
    vertex sums, the edge projection and the norm).
    """
    M = np.abs(q).sum(axis=1) + np.abs(c).sum(axis=1) + 2.0 * np.abs(G).sum(axis=(1, 2))
    return _distance_margin_of(M, G.shape[2])


def _distance_margin_of(M: Any, m: int) -> NDArray[np.float64]:
    """:func:`distance_margin` from its magnitude ``M`` and ``m`` generators (arrays or
    floats: one definition for the batched and the one-problem path)."""
    return tol.margin(M, m + 16)


def closest_point_coefficients(
    c: NDArray[np.float64], G: NDArray[np.float64], q: NDArray[np.float64]
) -> NDArray[np.float64]:
    """Return generator coefficients ``alpha`` in [-1, 1]^m of a closest point to ``q``.

    For each planar zonotope ``Z = {c + G alpha}`` returns ``alpha`` such that
    ``c + G alpha`` is (up to rounding) a point of ``Z`` closest to ``q``; when ``q``
    is inside, ``c + G alpha`` is ``q`` itself. Used to turn a suspected violation into
    a concrete initial state and disturbance sequence that can be replayed.

    Parameters
    ----------
    c : numpy.ndarray, shape (B, 2)
    G : numpy.ndarray, shape (B, 2, m)
    q : numpy.ndarray, shape (B, 2)

    Returns
    -------
    numpy.ndarray, shape (B, m)
        Coefficients in the original column order and orientation.
    """
    data = zonotope_distance_data(c, G, q)
    out = np.empty((c.shape[0], G.shape[2]))
    for b in range(c.shape[0]):
        out[b] = data.coefficients(b, c[b], q[b])
    return out


class DistanceData(NamedTuple):
    """Everything :func:`zonotope_distance_data` computed for a batch of planar
    zonotopes and query points: the computed distances (no margin) with the closest
    edges and edge positions (:func:`point_polygon_distance`), and the canonical
    generators and vertices they came from, so that a closest point's coefficients
    (:meth:`coefficients`) need no second pass."""

    dist: NDArray[np.float64]
    edge: NDArray[np.intp]
    s: NDArray[np.float64]
    sign: NDArray[np.float64]
    order: NDArray[np.intp]
    V: NDArray[np.float64]  # (B, 2, 2m), coordinate-major

    def coefficients(self, b: int, c: NDArray[np.float64], q: NDArray[np.float64]) -> NDArray[np.float64]:
        """Row ``b`` of :func:`closest_point_coefficients` (``c``, ``q``: that row's
        centre and query point, shape (2,)), from the stored data."""
        m = self.order.shape[1]
        e = int(self.edge[b])
        if e >= 0:
            # Outside: the closest point lies on edge e between vertices e and e+1.
            coef_sorted = _edge_coefficients(e, float(self.s[b]), m)
        else:
            coef_sorted = _inside_coefficients(self.V[b].T, c, q, m)
        coef = np.empty(m)
        coef[self.order[b]] = coef_sorted
        out: NDArray[np.float64] = np.minimum(np.maximum(coef * self.sign[b], -1.0), 1.0)
        return out


def zonotope_distance_data(
    c: NDArray[np.float64], G: NDArray[np.float64], q: NDArray[np.float64]
) -> DistanceData:
    """Distances from ``q`` to planar zonotopes ``(c, G)`` with the data behind them.

    ``c`` (B, 2), ``G`` (B, 2, m), ``q`` (B, 2). ``dist`` equals
    ``point_polygon_distance(zonotope_vertices(c, G), q)[0]`` bit for bit (the same
    operations), without rounding margin.
    """
    Hs, sign, order = _canonical_generators(G)
    V = _vertices(c, Hs)
    dist, edge, s = _polygon_distance(V, q, vertex_error(c, G))
    return DistanceData(dist, edge, s, sign, order, V)


def origin_distance_lower(
    c: NDArray[np.float64], G: NDArray[np.float64]
) -> tuple[NDArray[np.float64], DistanceData]:
    """Sound lower bounds of the distance from the origin to planar zonotopes, with
    the data behind them.

    ``c`` (B, 2), ``G`` (B, 2, m). Returns ``max(0, dist - margin)`` (B,) with
    ``dist`` and the data of :func:`zonotope_distance_data` at the origin and the
    margin of :func:`distance_margin` there (one definition of each rounding bound).

    Soundness: result <= the exact distance from the origin to each ``Z(c, G)``.
    """
    q = np.zeros((c.shape[0], 2))
    data = zonotope_distance_data(c, G, q)
    lower: NDArray[np.float64] = np.maximum(data.dist - distance_margin(c, G, q), 0.0)
    return lower, data


def origin_distance_lower_one(
    c: NDArray[np.float64], G: NDArray[np.float64]
) -> tuple[NDArray[np.float64], DistanceData]:
    """:func:`origin_distance_lower` for one zonotope, bit for bit, in fewer numpy calls.

    ``c`` (2,), ``G`` (2, m) C-contiguous (one problem of a batch, e.g. ``G[0]`` of a
    fresh (1, 2, m) array); returns the bound (1,) and the data with a batch axis of
    one. The batched path's angular sort and vertex sums on a batch of one, then
    :func:`vertex_error`, the polygon distance and :func:`distance_margin` at the
    origin with the per-problem scalars as Python floats (the same IEEE
    operations; a numpy sum of two terms is ``(0 + a) + b``, which keeps the signs
    of zeros the same). The absolute generators are taken once for the vertex error
    and the margin.

    Soundness: as :func:`origin_distance_lower` (result <= the exact distance).
    """
    if G.ndim != 2 or G.shape[1] == 0 or not G.flags.c_contiguous:
        lower_b, data_b = origin_distance_lower(c[None, :], G[None, :, :])
        return lower_b, data_b
    m = G.shape[1]
    # The angular sort and the vertex sums of the batched path, on a batch of one.
    Hs, sign, order = _canonical_generators(G[None, :, :])
    V = _vertices(c[None, :], Hs)
    aG = np.abs(G)
    r0, r1 = aG.sum(axis=1).tolist()
    total = float(aG.sum())  # the same pairwise sum as np.abs(G).sum(axis=(1, 2))
    c0, c1 = abs(float(c[0])), abs(float(c[1]))
    ve = float(_vertex_error_of(max(c0, c1), max(r0, r1), m))
    dist, edge, s = _polygon_distance_one(V[0], np.zeros(2), ve)
    # distance_margin at q = 0: M = |q|_1 + |c|_1 + 2 sum |g|, each numpy sum of two
    # terms as (0 + a) + b.
    mg = float(_distance_margin_of((0.0 + ((0.0 + c0) + c1)) + 2.0 * total, m))
    lower: NDArray[np.float64] = np.maximum(dist - mg, 0.0)
    return lower, DistanceData(dist, edge, s, sign, order, V)


def vertex_error(c: NDArray[np.float64], G: NDArray[np.float64]) -> NDArray[np.float64]:
    """A bound on the rounding of every computed vertex coordinate of
    :func:`zonotope_vertices`, per zonotope (B,).

    A vertex coordinate is ``c - sum h + 2 (h_1 + ... + h_t)`` (lower chain) or that
    top vertex minus ``2 (h_1 + ... + h_t)`` (upper chain), summed along at most
    ``m + 3`` roundings of terms no larger than ``|c| + 5 sum |h|``:
    ``gamma_(m+4) (|c| + 5 sum_j |g_j|)`` (the largest coordinate), rounded up.
    """
    return _vertex_error_of(np.abs(c).max(axis=1), np.abs(G).sum(axis=2).max(axis=1), G.shape[2])


def _vertex_error_of(c_max: Any, row_max: Any, m: int) -> NDArray[np.float64]:
    """:func:`vertex_error` from ``max |c|`` and ``max_i sum_j |g_ij|`` (arrays or
    floats: one definition for the batched and the one-problem path)."""
    return tol.round_up(tol.gamma(m + 4) * (c_max + 5.0 * row_max), 2)


def _inside_coefficients(
    Vb: NDArray[np.float64], c: NDArray[np.float64], q: NDArray[np.float64], m: int
) -> NDArray[np.float64]:
    """Sorted-order coefficients of ``q`` inside the zonotope with vertices ``Vb`` (2m, 2).

    ``q = c + lam (p - c)`` with ``p`` the exit point of the ray from ``c`` through
    ``q``, so ``alpha(q) = lam alpha(p)`` (``alpha(c) = 0``).
    """
    d = q - c
    nd = float(np.hypot(d[0], d[1]))
    if nd == 0.0:
        return np.zeros(m)
    E = np.empty_like(Vb)  # E[t] = Vb[t+1] - Vb[t], cyclic
    E[:-1] = Vb[1:] - Vb[:-1]
    E[-1] = Vb[0] - Vb[-1]
    # Solve c + mu d = Vb[t] + s E[t] for (mu, s) by Cramer's rule, every edge t
    # at once (the same operations per edge as a scalar loop).
    r = Vb - c
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        den = d[1] * E[:, 0] - d[0] * E[:, 1]
        mu = (r[:, 1] * E[:, 0] - r[:, 0] * E[:, 1]) / den
        st = (d[0] * r[:, 1] - d[1] * r[:, 0]) / den
        # The exit edge has st in [0, 1]; rounding at a vertex may push it a hair
        # outside, so rank by the violation first, then by the exit distance:
        # the lexicographically smallest (violation, mu) over the edges with
        # den != 0 and mu > 0, the first edge among ties.
        viol = np.maximum(np.maximum(-st, st - 1.0), 0.0)
    ok = (den != 0.0) & (mu > 0.0) & ~np.isnan(viol) & ((viol < np.inf) | (mu < np.inf))
    cand = np.nonzero(ok)[0]
    best_t = -1
    if cand.size:
        best_t = int(cand[np.lexsort((mu[cand], viol[cand]))[0]])
        best_s, best_mu = min(max(float(st[best_t]), 0.0), 1.0), float(mu[best_t])
    if best_t < 0:
        # Degenerate polygon (a segment) with the ray along it: q lies on the
        # boundary, so the nearest edge point is q itself.
        W = q - Vb
        den = np.einsum("ni,ni->n", E, E)
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            st_all = np.clip(np.einsum("ni,ni->n", W, E) / np.where(den > 0.0, den, 1.0), 0.0, 1.0)
        dd = np.hypot(*(W - st_all[:, None] * E).T)
        t = int(np.argmin(dd))
        return _edge_coefficients(t, float(st_all[t]), m)
    return _edge_coefficients(best_t, best_s, m) / max(best_mu, 1.0)


def _edge_coefficients(t: int, s: float, m: int) -> NDArray[np.float64]:
    """Coefficients (in sorted, flipped order) of the point at ``s`` on edge ``t``."""
    a = np.empty(m)
    if t < m:
        # Lower chain: vertex t has +1 on the first t generators, -1 on the rest;
        # walking the edge turns generator t from -1 to +1.
        a[:t] = 1.0
        a[t:] = -1.0
        a[t] = -1.0 + 2.0 * s
    else:
        u = t - m
        a[:u] = -1.0
        a[u:] = 1.0
        a[u] = 1.0 - 2.0 * s
    return a


def segment_origin_distance(a: NDArray[np.float64], e: NDArray[np.float64]) -> NDArray[np.float64]:
    """Return the computed distance from the origin to each segment ``[a, a + e]``.

    Parameters
    ----------
    a, e : numpy.ndarray, shape (..., 2)
        Start points and displacements (any leading batch axes).

    Returns
    -------
    numpy.ndarray, shape (...)
        ``|a|`` when ``a.e >= 0``, ``|a + e|`` when ``(a + e).e <= 0``, else the
        distance to the line, ``|a x e| / |e|``; computed in floats *without* a
        rounding margin (see :func:`segment_distance_lower`).
    """
    a = np.asarray(a, dtype=np.float64)
    e = np.asarray(e, dtype=np.float64)
    return _segment_xy(a[..., 0], a[..., 1], e[..., 0], e[..., 1])[0]


def _segment_xy(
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
        ae = ax * ex + ay * ey
        na = np.hypot(ax, ay)
        ne = np.hypot(ex, ey)
        first = ae >= 0
        if first.all():
            # a.e >= 0 everywhere (no NaN): |a| throughout, and the other branches'
            # values are not needed (the same result as the selection below).
            out: NDArray[np.float64] = na / sc
        else:
            bx, by = ax + ex, ay + ey
            be = bx * ex + by * ey
            line = np.abs(ax * ey - ay * ex) / ne
            # e == 0 gives a.e == 0: the first branch (|a|), never the line (0 / 0).
            out = np.where(first, na, np.where(be <= 0, np.hypot(bx, by), line)) / sc
        return out, (na + ne) / sc


def segment_distance_lower(a: NDArray[np.float64], e: NDArray[np.float64]) -> NDArray[np.float64]:
    """Return a sound lower bound of the distance from the origin to ``[a, a + e]``.

    ``a``, ``e`` have shape ``(..., 2)``; :func:`segment_distance_lower_xy` takes
    the coordinates as separate arrays.

    Soundness: result <= the exact distance for the exact (float-valued) ``a``, ``e``.
    The computed value of :func:`segment_origin_distance` is off by at most a few
    units of roundoff times ``|a| + |e|`` (``hypot``, one addition, the 2-term cross
    and dot products, the quotient); a branch chosen wrongly by a rounded sign of
    ``a.e`` or ``(a + e).e`` costs only a second-order ``O(u^2 (|a| + |e|))``
    term, because the branches agree to first order where the sign changes (the
    line distance is ``|a| sqrt(1 - cos^2)`` with ``cos ~ 0``). The margin
    ``margin(|a| + |e|, 8) = 24 u (|a| + |e|) + TINY`` dominates both. A
    non-finite result (overflow) becomes ``-inf``.

    Examples
    --------
    >>> a, e = np.array([[-1.0, 1.5]]), np.array([[2.0, 0.0]])
    >>> float(segment_distance_lower(a, e)[0]) <= 1.5
    True
    """
    a = np.asarray(a, dtype=np.float64)
    e = np.asarray(e, dtype=np.float64)
    return segment_distance_lower_xy(a[..., 0], a[..., 1], e[..., 0], e[..., 1])


def segment_distance_lower_xy(
    ax: NDArray[np.float64], ay: NDArray[np.float64], ex: NDArray[np.float64], ey: NDArray[np.float64]
) -> NDArray[np.float64]:
    """:func:`segment_distance_lower` from coordinate arrays (same shapes, broadcast)."""
    dist, mag = _segment_xy(ax, ay, ex, ey)
    with np.errstate(invalid="ignore", over="ignore"):
        out = dist - tol.margin(mag, 8)
    res: NDArray[np.float64] = np.where(np.isfinite(out), out, -np.inf)
    return res
