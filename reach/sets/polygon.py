"""Convex polygons in the plane, vertex form with an H-form view."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from bbverify.errors import DimensionMismatch, InvalidArgument, UnsupportedOperation
from reach import _tolerance as tol
from reach import geometry2d
from reach._validate import as_matrix, as_vector, frozen
from reach.sets.base import ConvexSet
from reach.sets.box import Box, _check_dims
from reach.sets.zonotope import Zonotope

__all__ = ["Polygon"]


def _cross(o: NDArray[np.float64], a: NDArray[np.float64], b: NDArray[np.float64]) -> float:
    return float((a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0]))


def _hull_ccw(points: NDArray[np.float64]) -> NDArray[np.float64]:
    """Convex hull of the rows of ``points`` (Andrew's monotone chain), CCW, no repeats.

    Collinear points are dropped. Starts at the lexicographically smallest point.
    """
    P = np.unique(np.asarray(points, dtype=np.float64), axis=0)  # sorted by x then y
    if P.shape[0] <= 2:
        return frozen(P.copy())
    lower: list[NDArray[np.float64]] = []
    for p in P:
        while len(lower) >= 2 and _cross(lower[-2], lower[-1], p) <= 0.0:
            lower.pop()
        lower.append(p)
    upper: list[NDArray[np.float64]] = []
    for p in P[::-1]:
        while len(upper) >= 2 and _cross(upper[-2], upper[-1], p) <= 0.0:
            upper.pop()
        upper.append(p)
    return frozen(np.array(lower[:-1] + upper[:-1]))


class Polygon(ConvexSet, role="polygon"):
    """A convex polygon in R^2 given by its vertices in counter-clockwise order.

    Parameters
    ----------
    vertices : array_like, shape (k, 2), k >= 1
        Distinct vertices, counter-clockwise, in convex position (``k = 1`` is a point,
        ``k = 2`` a segment). Use :meth:`convex_hull` for an arbitrary point cloud.

    Raises
    ------
    InvalidArgument
        NaN or inf entries, repeated vertices, a clockwise order or a reflex vertex
        (beyond the rounding margin of the orientation test).
    DimensionMismatch
        ``vertices`` not of shape ``(k, 2)``.

    Notes
    -----
    The H-form view :meth:`halfspaces` gives ``N x <= b`` with one row per edge.

    Examples
    --------
    >>> P = Polygon([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]])
    >>> P.contains([0.2, 0.2]), P.contains([1.0, 1.0])
    (True, False)
    """

    __slots__ = ("_V",)

    def __init__(self, vertices: ArrayLike) -> None:
        V = as_matrix(vertices, "Polygon", "vertices", cols=2)
        k = V.shape[0]
        if np.unique(V, axis=0).shape[0] != k:
            raise InvalidArgument("Polygon: vertices must be distinct, got a repeated vertex")
        if k >= 3:
            scale = float(np.abs(V).max())
            m = float(tol.margin(4.0 * scale * scale, 4))
            for i in range(k):
                cr = _cross(V[i - 1], V[i], V[(i + 1) % k])
                if cr < -m:
                    raise InvalidArgument(
                        f"Polygon: vertices must be convex and counter-clockwise, but vertex {i} "
                        f"({V[i].tolist()}) makes a clockwise turn (cross product {cr:.3g}); "
                        "use Polygon.convex_hull(points) for an arbitrary point set"
                    )
            area2 = float(np.sum(V[:, 0] * np.roll(V[:, 1], -1) - np.roll(V[:, 0], -1) * V[:, 1]))
            if area2 <= 0.0:
                raise InvalidArgument(
                    f"Polygon: vertices must be counter-clockwise, got signed area {area2 / 2:.3g}"
                )
        self._V = V

    @classmethod
    def _trusted(cls, V: NDArray[np.float64]) -> Polygon:
        p = object.__new__(cls)
        p._V = frozen(np.array(V, dtype=np.float64))
        return p

    @classmethod
    def convex_hull(cls, points: ArrayLike) -> Polygon:
        """Return the convex hull of a point cloud, shape (k, 2) (exact up to the
        orientation test on nearly collinear points, which only drops points within
        rounding of an edge)."""
        P = as_matrix(points, "Polygon.convex_hull", "points", cols=2)
        return cls._trusted(_hull_ccw(P))

    @classmethod
    def outer_regular(cls, center: ArrayLike, radius: float, sides: int) -> Polygon:
        """Return a regular polygon that contains the disc ``|x - center| <= radius``.

        Parameters
        ----------
        center : array_like, shape (2,)
        radius : float, > 0
        sides : int, >= 3

        Returns
        -------
        Polygon
            Vertices ``center + R (cos(2 pi k / s), sin(2 pi k / s))`` with circumradius
            ``R = (radius + margin) / cos(pi / s)``, so its apothem is at least
            ``radius`` plus the rounding margin.

        Notes
        -----
        Soundness: result ⊇ the disc. The margin (``2 gamma_20 (|c|_1 + radius)``)
        covers the rounding of the vertex coordinates (a few ulps of ``|c| + R`` with a
        libm whose sin/cos are accurate to a few ulps). It is large enough that the
        polygon's :meth:`to_zonotope` also contains the disc. Even ``sides`` gives a
        centrally symmetric polygon (``sides / 2`` zonotope generators).
        """
        c = as_vector(center, "Polygon.outer_regular", "center", 2)
        if isinstance(sides, bool) or not isinstance(sides, (int, np.integer)) or sides < 3:
            raise InvalidArgument(f"Polygon.outer_regular: sides must be an int >= 3, got {sides!r}")
        r = float(radius)
        if not np.isfinite(r) or r <= 0.0:
            raise InvalidArgument(f"Polygon.outer_regular: radius must be finite and > 0, got {radius!r}")
        slack = float(tol.margin(np.abs(c).sum() + r, 16)) * 8.0
        R = (r + slack) / np.cos(np.pi / sides)
        theta = 2.0 * np.pi * np.arange(sides) / sides
        V = c + R * np.stack([np.cos(theta), np.sin(theta)], axis=1)
        return cls._trusted(V)

    # ------------------------------------------------------------------ data
    @property
    def dim(self) -> int:
        """Always 2."""
        return 2

    @property
    def vertices(self) -> NDArray[np.float64]:
        """Vertices, counter-clockwise, shape (k, 2), read-only."""
        return self._V

    @property
    def n_vertices(self) -> int:
        """Number of vertices k."""
        return int(self._V.shape[0])

    def halfspaces(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Return the H-form ``(N, b)``: the polygon is ``{x : N x <= b}``.

        Row t of ``N`` is the outward (unnormalised) normal of edge ``V[t] -> V[t+1]``,
        ``(ey, -ex)``, and ``b_t = N_t . V[t]`` rounded up by the margin of that dot
        product (Soundness: the H-form set ⊇ the polygon).

        Raises
        ------
        UnsupportedOperation
            For a point or segment (fewer than 3 vertices), which have no H-form with
            one row per edge.
        """
        if self.n_vertices < 3:
            raise UnsupportedOperation(
                f"Polygon.halfspaces: needs >= 3 vertices, got {self.n_vertices}"
            )
        E = np.roll(self._V, -1, axis=0) - self._V
        N = np.stack([E[:, 1], -E[:, 0]], axis=1)
        b = np.einsum("ij,ij->i", N, self._V)
        mag = np.einsum("ij,ij->i", np.abs(N), np.abs(self._V))
        return frozen(N), frozen(b + tol.margin(mag, 2))

    def __repr__(self) -> str:
        return f"Polygon(vertices={self._V.tolist()})"

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Polygon):
            return NotImplemented
        return bool(self._V.shape == other._V.shape and np.array_equal(self._V, other._V))

    def __hash__(self) -> int:
        return hash((self._V.shape, self._V.tobytes()))

    @staticmethod
    def _from_set(X: ConvexSet) -> Polygon:
        """The exact polygon of a 2-D Box, Zonotope or Polygon (canonical hull order)."""
        if isinstance(X, Polygon):
            return Polygon._trusted(_hull_ccw(X._V))
        if isinstance(X, Zonotope):
            return Polygon._trusted(X.vertices())
        if isinstance(X, Box):
            return Polygon._trusted(_hull_ccw(X.vertices()))
        raise UnsupportedOperation(f"Polygon._from_set: unsupported set {type(X).__name__}")

    # ------------------------------------------------------------------ hooks
    def _support_impl(self, d: NDArray[np.float64]) -> float:
        return float(np.max(self._V @ d))

    def _support_margin(self, d: NDArray[np.float64]) -> float:
        return float(tol.margin(np.max(np.abs(self._V) @ np.abs(d)), 2))

    def _support_vector_impl(self, d: NDArray[np.float64]) -> NDArray[np.float64]:
        out: NDArray[np.float64] = self._V[int(np.argmax(self._V @ d))].copy()
        return out

    def _box_impl(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        # The interval hull of a polygon is that of its vertices (exact); the margin
        # covers points computed from the vertices (convex combinations, maps).
        m = tol.margin(np.abs(self._V).max(axis=0), self.n_vertices + 2)
        return self._V.min(axis=0) - m, self._V.max(axis=0) + m

    def _contains_impl(self, x: NDArray[np.float64]) -> bool:
        return self._distance_computed(x) <= self._distance_margin(x)

    def _distance_computed(self, x: NDArray[np.float64]) -> float:
        dist, _, _ = geometry2d.point_polygon_distance(self._V[None, :, :], x[None, :])
        return float(dist[0])

    def _distance_margin(self, x: NDArray[np.float64]) -> float:
        M = np.abs(x).sum() + 2.0 * np.abs(self._V).sum(axis=1).max()
        return float(tol.margin(M, 16))

    def distance(self, point: ArrayLike) -> float:
        """Return a sound lower bound of the Euclidean distance from ``point``.

        Returns ``max(0, computed - margin)``; the computed value is exact in real
        arithmetic (inside test by edge orientation, else nearest edge).

        Soundness: result <= exact distance.
        """
        x = self._point(point, "Polygon.distance")
        return max(0.0, self._distance_computed(x) - self._distance_margin(x))

    # ------------------------------------------------------------------ operations
    def linear_map(self, M: ArrayLike) -> Polygon:
        """Return ``{M x}`` for a 2x2 matrix ``M`` (exact in real arithmetic: the image
        of the vertices, re-hulled so a singular or reflecting ``M`` stays valid)."""
        A = as_matrix(M, "Polygon.linear_map", "M", cols=2)
        if A.shape[0] != 2:
            raise UnsupportedOperation(
                f"Polygon.linear_map: M must be 2x2 to stay a polygon, got shape {A.shape}; "
                "convert with to_zonotope() or box() first"
            )
        return Polygon._trusted(_hull_ccw(self._V @ A.T))

    def translate(self, v: ArrayLike) -> Polygon:
        """Return ``X + v`` (exact up to one rounding per coordinate)."""
        t = as_vector(v, "Polygon.translate", "v", 2)
        return Polygon._trusted(self._V + t)

    def minkowski_sum(self, other: ConvexSet) -> Polygon:
        """Return ``X ⊕ Y`` for a 2-D polygon, zonotope or box ``Y`` (exact: the hull of
        all vertex sums)."""
        if not isinstance(other, ConvexSet):
            raise InvalidArgument(
                f"Polygon.minkowski_sum: other must be a ConvexSet, got {type(other).__name__}"
            )
        if other.dim != 2:
            raise DimensionMismatch(f"Polygon.minkowski_sum: other has dim {other.dim} but the set has dim 2")
        W = Polygon._from_set(other)._V
        S = (self._V[:, None, :] + W[None, :, :]).reshape(-1, 2)
        return Polygon._trusted(_hull_ccw(S))

    def project(self, dims: Sequence[int]) -> Box | Polygon:
        """Return the projection on ``dims``: a 1-D Box or the (possibly swapped) polygon
        (exact)."""
        idx = _check_dims(dims, 2, "Polygon.project")
        if idx.size == 1:
            col = self._V[:, int(idx[0])]
            return Box([col.min()], [col.max()])
        return Polygon._trusted(_hull_ccw(self._V[:, idx]))

    def cartesian_product(self, other: ConvexSet) -> ConvexSet:
        """Not closed for polygons; convert with :meth:`to_zonotope` first."""
        raise UnsupportedOperation(
            "Polygon.cartesian_product: the product of polygons is not a polygon; "
            "use to_zonotope() (centrally symmetric polygons) or box() first"
        )

    def is_centrally_symmetric(self) -> bool:
        """Return whether ``V[t + k/2] = 2c - V[t]`` for all t, to rounding."""
        try:
            self._symmetric_parts()
        except InvalidArgument:
            return False
        return True

    def _symmetric_parts(self) -> tuple[NDArray[np.float64], NDArray[np.float64], float]:
        V = self._V
        k = V.shape[0]
        if k % 2 == 1 and k > 1:
            raise InvalidArgument(
                f"Polygon.to_zonotope: polygon must be centrally symmetric, but it has an odd "
                f"number of vertices ({k})"
            )
        if k == 1:
            return V[0].copy(), np.zeros((2, 1)), 0.0
        h = k // 2
        c = (V[0] + V[h]) / 2.0
        defect = float(np.abs(V[:h] + V[h:] - 2.0 * c).max())
        scale = float(np.abs(V).sum(axis=1).max())
        allowed = float(tol.margin(4.0 * scale, 8))
        if defect > allowed:
            raise InvalidArgument(
                f"Polygon.to_zonotope: polygon must be centrally symmetric, but opposite "
                f"vertices miss the centre by {defect:.3g} (allowed {allowed:.3g})"
            )
        G = ((np.roll(V, -1, axis=0) - V)[:h] / 2.0).T
        return c, G, defect

    def to_zonotope(self) -> Zonotope:
        """Return a zonotope of a centrally symmetric polygon with ``k/2`` generators.

        Generators are the half edges ``(V[t+1] - V[t]) / 2`` for ``t < k/2``; centre
        the midpoint of opposite vertices.

        Raises
        ------
        InvalidArgument
            If the polygon is not centrally symmetric.

        Notes
        -----
        Soundness: result ⊇ the polygon. In real arithmetic the zonotope equals the
        polygon; the rounding of the centre and half edges (and the measured symmetry
        defect) is absorbed by scaling the generators about the centre by
        ``1 + 4 eps / r_in`` (``r_in`` the inradius about the centre, ``eps`` the
        rounding bound), since ``(1 + delta) K ⊇ K ⊕ delta r_in B_2``. A thin polygon
        (extent > 16 r_in) or one without interior gets two axis-aligned generators
        of size ``2 eps`` instead. Either way the result exceeds the polygon by a few
        dozen ulps of its magnitude at most.
        """
        c, G, defect = self._symmetric_parts()
        if self.n_vertices <= 2:
            return Zonotope._trusted(c, G if G.shape[1] else np.zeros((2, 1)))
        eps = defect + float(tol.margin(np.abs(c).sum() + 2.0 * np.abs(G).sum(), G.shape[1] + 4))
        N, _ = self.halfspaces()
        norms = np.hypot(N[:, 0], N[:, 1])
        good = norms > 0.0
        r_in = float(np.min(np.einsum("ij,ij->i", N[good], self._V[good] - c) / norms[good])) if good.any() else 0.0
        extent = float(np.hypot(*(self._V - c).T).max())
        if r_in > 4.0 * eps and extent <= 16.0 * r_in:
            # Rounding of the scaled entries is at most eps / 2 more; covered by the 4x.
            # Scaling moves a vertex by 4 eps extent / r_in <= 64 eps: a fat polygon
            # keeps k/2 generators at the price of a few more ulps.
            return Zonotope._trusted(c, G * (1.0 + 4.0 * eps / r_in))
        return Zonotope._trusted(c, np.hstack([G, 2.0 * eps * np.eye(2)]))

    def sample(self, rng: np.random.Generator, n: int) -> NDArray[np.float64]:
        """Return ``n`` points of the polygon (random convex combinations of vertices,
        a share of them the vertices themselves), shape (n, 2)."""
        w = rng.exponential(size=(n, self.n_vertices)) ** 3
        w /= w.sum(axis=1, keepdims=True)
        P = w @ self._V
        k = min(n, self.n_vertices)
        P[:k] = self._V[:k]
        return P
