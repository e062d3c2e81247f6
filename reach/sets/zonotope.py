"""Zonotopes ``{c + G a : a in [-1, 1]^p}``."""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike, NDArray

from bbverify.errors import DimensionMismatch, InvalidArgument, UnsupportedOperation
from reach import _tolerance as tol
from reach import geometry2d
from reach._validate import as_matrix, as_vector, frozen
from reach.sets.base import ConvexSet
from reach.sets.box import Box, _check_dims

if TYPE_CHECKING:
    from reach.sets.polygon import Polygon

__all__ = ["Zonotope"]


class Zonotope(ConvexSet, role="zonotope"):
    """The zonotope ``Z = {c + G a : a in [-1, 1]^p}`` in R^n.

    Parameters
    ----------
    center : array_like, shape (n,)
        The centre ``c``.
    generators : array_like, shape (n, p), p >= 1
        The generator matrix ``G``, **one generator per column**. A point is a
        zonotope with one zero column.

    Raises
    ------
    InvalidArgument
        NaN or inf entries, or an empty generator matrix (p = 0).
    DimensionMismatch
        ``generators`` does not have ``n`` rows, or is not 2-D.

    Examples
    --------
    >>> Z = Zonotope([0.0, 0.0], [[1.0, 1.0], [0.0, 1.0]])
    >>> Z.vertices().shape
    (4, 2)
    """

    __slots__ = ("_G", "_c")

    def __init__(self, center: ArrayLike, generators: ArrayLike) -> None:
        c = as_vector(center, "Zonotope", "center")
        G = as_matrix(generators, "Zonotope", "generators", rows=c.shape[0], allow_empty_cols=True)
        if G.shape[1] == 0:
            raise InvalidArgument(
                f"Zonotope: generators must have at least one column (one generator per "
                f"column), got shape {G.shape}; use a zero column for a point"
            )
        self._c = c
        self._G = G

    @classmethod
    def _trusted(cls, c: NDArray[np.float64], G: NDArray[np.float64]) -> Zonotope:
        """Build from arrays already validated by this library (no copy, frozen)."""
        z = object.__new__(cls)
        z._c = frozen(np.ascontiguousarray(c, dtype=np.float64))
        z._G = frozen(np.ascontiguousarray(G, dtype=np.float64))
        return z

    # ------------------------------------------------------------------ data
    @property
    def dim(self) -> int:
        """The ambient dimension n."""
        return int(self._c.shape[0])

    @property
    def center(self) -> NDArray[np.float64]:
        """The centre ``c``, shape (n,), read-only."""
        return self._c

    @property
    def generators(self) -> NDArray[np.float64]:
        """The generator matrix ``G``, shape (n, p), one generator per column, read-only."""
        return self._G

    @property
    def n_generators(self) -> int:
        """The number p of generators (columns of ``G``)."""
        return int(self._G.shape[1])

    @property
    def order(self) -> float:
        """The order ``p / n``."""
        return self.n_generators / self.dim

    def __repr__(self) -> str:
        return f"Zonotope(center={self._c.tolist()}, generators=<{self.dim}x{self.n_generators}>)"

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Zonotope):
            return NotImplemented
        return bool(
            self._G.shape == other._G.shape
            and np.array_equal(self._c, other._c)
            and np.array_equal(self._G, other._G)
        )

    def __hash__(self) -> int:
        return hash((self._c.tobytes(), self._G.shape, self._G.tobytes()))

    # ------------------------------------------------------------------ hooks
    def _support_impl(self, d: NDArray[np.float64]) -> float:
        return float(d @ self._c + np.abs(d @ self._G).sum())

    def _support_margin(self, d: NDArray[np.float64]) -> float:
        ad = np.abs(d)
        mag = ad @ np.abs(self._c) + (ad @ np.abs(self._G)).sum()
        return float(tol.margin(mag, self.dim + self.n_generators))

    def _support_vector_impl(self, d: NDArray[np.float64]) -> NDArray[np.float64]:
        return self._c + self._G @ np.sign(d @ self._G)

    def _box_impl(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        # Override for speed: r = |G| 1 in one pass instead of 2n support calls.
        r = np.abs(self._G).sum(axis=1)
        m = tol.margin(np.abs(self._c) + r, self.n_generators + 1)
        return self._c - r - m, self._c + r + m

    def _contains_impl(self, x: NDArray[np.float64]) -> bool:
        if self.dim == 1:
            r = float(np.abs(self._G).sum())
            m = float(tol.margin(abs(self._c[0]) + r + abs(x[0]), self.n_generators + 2))
            return bool(abs(x[0] - self._c[0]) <= r + m)
        if self.dim == 2:
            return self._distance_computed(x) <= self._distance_margin(x)
        raise UnsupportedOperation(
            f"contains: zonotope containment is decided here only for dim <= 2, got dim {self.dim}"
        )

    # ------------------------------------------------------------------ 2-D queries
    def _require_2d(self, where: str) -> None:
        if self.dim != 2:
            raise UnsupportedOperation(f"{where}: defined for 2-D zonotopes only, got dim {self.dim}")

    def vertices(self) -> NDArray[np.float64]:
        """Return the vertices of a 2-D zonotope, counter-clockwise, shape (k, 2).

        Notes
        -----
        Exact angular sort: generators are flipped into the upper half plane, sorted
        by angle and summed (see :func:`reach.geometry2d.zonotope_vertices`). Zero
        generators are dropped and parallel ones merged first
        (:func:`reach.geometry2d.merged_generators`), so ``k = 2r`` for ``r``
        distinct directions (``k = 1`` for a point, 2 for a segment), and the list is
        centrally symmetric.

        Raises
        ------
        UnsupportedOperation
            If ``dim != 2``.
        """
        self._require_2d("Zonotope.vertices")
        H = geometry2d.merged_generators(self._G)
        if H.shape[1] == 0:
            return frozen(self._c[None, :].copy())
        V = geometry2d.zonotope_vertices(self._c[None, :], H[None, :, :])[0]
        return frozen(V if H.shape[1] > 1 else V[[0, 1]])

    def _distance_computed(self, x: NDArray[np.float64]) -> float:
        # The vertices are rounded sums: the inside test allows for their rounding
        # (geometry2d.zonotope_distance_data), so no point of Z is called outside.
        data = geometry2d.zonotope_distance_data(self._c[None, :], self._G[None, :, :], x[None, :])
        return float(data.dist[0])

    def _distance_margin(self, x: NDArray[np.float64]) -> float:
        return float(geometry2d.distance_margin(self._c[None, :], self._G[None, :, :], x[None, :])[0])

    def distance(self, point: ArrayLike) -> float:
        """Return a sound lower bound of the Euclidean distance from ``point`` to Z (2-D).

        Parameters
        ----------
        point : array_like, shape (2,)

        Returns
        -------
        float
            ``max(0, computed - margin)``, where the computed distance is exact in real
            arithmetic (vertices by angular sort, then point-to-convex-polygon) and
            ``margin`` is :func:`reach.geometry2d.distance_margin`.

        Raises
        ------
        UnsupportedOperation
            If ``dim != 2``.

        Notes
        -----
        Soundness: result <= exact distance (rounded outward, i.e. towards the set).
        """
        self._require_2d("Zonotope.distance")
        x = self._point(point, "Zonotope.distance")
        return max(0.0, self._distance_computed(x) - self._distance_margin(x))

    def closest_point_coefficients(self, point: ArrayLike) -> NDArray[np.float64]:
        """Return ``a`` in [-1, 1]^p with ``c + G a`` a closest point of Z to ``point`` (2-D).

        When ``point`` is inside Z, ``c + G a`` equals ``point`` up to rounding.
        """
        self._require_2d("Zonotope.closest_point_coefficients")
        x = self._point(point, "Zonotope.closest_point_coefficients")
        out: NDArray[np.float64] = geometry2d.closest_point_coefficients(
            self._c[None, :], self._G[None, :, :], x[None, :]
        )[0]
        return out

    def to_polygon(self) -> Polygon:
        """Return the 2-D zonotope as a :class:`Polygon` (same vertices; exact)."""
        polygon: Polygon = ConvexSet._set_type("polygon")._trusted(self.vertices())
        return polygon

    # ------------------------------------------------------------------ operations
    def linear_map(self, M: ArrayLike) -> Zonotope:
        """Return ``{M x : x in Z} = Z(M c, M G)``.

        Parameters
        ----------
        M : array_like, shape (m, n)

        Notes
        -----
        Exact in real arithmetic. Each computed entry carries the rounding of one
        matrix product (at most ``gamma_n |M| |.|``), so in floats the result may miss
        the exact image by that much; use :meth:`outer_linear_map` for a sound float
        result (:mod:`reach.reachability` tracks the same bound for every step).
        """
        A = as_matrix(M, "Zonotope.linear_map", "M", cols=self.dim)
        return Zonotope._trusted(A @ self._c, A @ self._G)

    def outer_linear_map(self, M: ArrayLike) -> Zonotope:
        """Return a zonotope that contains ``{M x : x in Z}`` in floating point.

        Parameters
        ----------
        M : array_like, shape (m, n)

        Notes
        -----
        :meth:`linear_map` rounds each entry of ``M c`` and ``M G``; here the exact
        image is covered by appending the diagonal box
        ``round_up(gamma_(n+2) |M| (|c| + |G| 1))`` (one generator per output
        coordinate; Higham's dot-product bound, see :mod:`reach._tolerance`).

        Soundness: result ⊇ exact image.
        """
        A = as_matrix(M, "Zonotope.outer_linear_map", "M", cols=self.dim)
        n = self.dim
        e = tol.round_up(
            tol.gamma(n + 2) * (np.abs(A) @ (np.abs(self._c) + np.abs(self._G).sum(axis=1))), n + self.n_generators + 4
        )
        return Zonotope._trusted(A @ self._c, np.hstack([A @ self._G, np.diag(e)]))

    def translate(self, v: ArrayLike) -> Zonotope:
        """Return ``Z + v = Z(c + v, G)`` (exact up to one rounding of ``c + v``)."""
        t = as_vector(v, "Zonotope.translate", "v", self.dim)
        return Zonotope._trusted(self._c + t, self._G.copy())

    def minkowski_sum(self, other: Zonotope | Box) -> Zonotope:
        """Return ``Z ⊕ Y = Z(c_Z + c_Y, [G_Z, G_Y])`` for a zonotope or box ``Y`` (exact).

        Raises
        ------
        DimensionMismatch
            If the dimensions differ.
        """
        if isinstance(other, Box):
            other = other.to_zonotope()
        if not isinstance(other, Zonotope):
            raise InvalidArgument(
                f"Zonotope.minkowski_sum: other must be a Zonotope or Box, got {type(other).__name__}"
            )
        if other.dim != self.dim:
            raise DimensionMismatch(
                f"Zonotope.minkowski_sum: other has dim {other.dim} but the set has dim {self.dim}"
            )
        return Zonotope._trusted(self._c + other._c, np.hstack([self._G, other._G]))

    def project(self, dims: Sequence[int]) -> Zonotope:
        """Return the projection on coordinates ``dims`` (exact: rows of c and G)."""
        idx = _check_dims(dims, self.dim, "Zonotope.project")
        return Zonotope._trusted(self._c[idx], self._G[idx, :])

    def cartesian_product(self, other: Zonotope | Box) -> Zonotope:
        """Return ``Z × Y`` with block-diagonal generators (exact)."""
        if isinstance(other, Box):
            other = other.to_zonotope()
        if not isinstance(other, Zonotope):
            raise InvalidArgument(
                f"Zonotope.cartesian_product: other must be a Zonotope or Box, got {type(other).__name__}"
            )
        n1, p1 = self._G.shape
        n2, p2 = other._G.shape
        G = np.zeros((n1 + n2, p1 + p2))
        G[:n1, :p1] = self._G
        G[n1:, p1:] = other._G
        return Zonotope._trusted(np.concatenate([self._c, other._c]), G)

    def remove_zero_generators(self) -> Zonotope:
        """Return the same set without all-zero columns (exact; keeps one if all are zero)."""
        keep = np.any(self._G != 0.0, axis=0)
        if not keep.any():
            keep[0] = True
        return Zonotope._trusted(self._c, self._G[:, keep])

    def overapproximate_order(self, order: float) -> Zonotope:
        """Reduce the number of generators to at most ``order * n`` (Girard's box method).

        Parameters
        ----------
        order : float
            Target order ``>= 1``; the result has at most ``floor(order * n)``
            generators (``n`` of them axis-aligned).

        Returns
        -------
        Zonotope

        Notes
        -----
        Girard (HSCC 2005, "Reachability of uncertain linear systems using
        zonotopes", section 3.4): sort generators by ``|g|_1 - |g|_inf``, keep the
        ``floor(order n) - n`` largest and replace the rest by the box
        ``diag(sum |g_j|)`` (their interval hull), rounded up.

        Soundness: result ⊇ exact set (the box of a set of generators contains their
        zonotope; the box radii are rounded up).
        """
        if not np.isfinite(order) or order < 1.0:
            raise InvalidArgument(
                f"Zonotope.overapproximate_order: order must be a finite number >= 1, got {order!r}"
            )
        n, p = self._G.shape
        target = int(np.floor(order * n))
        if p <= target:
            return self
        n_keep = target - n
        score = np.abs(self._G).sum(axis=0) - np.abs(self._G).max(axis=0)
        idx = np.argsort(score, kind="stable")
        small, large = idx[: p - n_keep], idx[p - n_keep :]
        r = tol.round_up(np.abs(self._G[:, small]).sum(axis=1), small.size)
        G = np.hstack([self._G[:, np.sort(large)], np.diag(r)])
        return Zonotope._trusted(self._c, G)

    def sample(self, rng: np.random.Generator, n: int, vertices_share: float = 0.3) -> NDArray[np.float64]:
        """Return ``n`` points of Z, shape (n, dim): coefficients uniform in the cube,
        a share pushed to random cube vertices (the extreme points)."""
        p = self.n_generators
        a = rng.uniform(-1.0, 1.0, size=(n, p))
        k = int(n * vertices_share)
        a[:k] = np.sign(a[:k])
        return self._c + a @ self._G.T
