"""Axis-aligned boxes (interval hulls)."""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from bbverify.errors import DimensionMismatch, InvalidArgument, UnsupportedOperation
from reach import _tolerance as tol
from reach._validate import as_vector, frozen
from reach.sets.base import ConvexSet

if TYPE_CHECKING:
    from reach.sets.zonotope import Zonotope

__all__ = ["Box"]


class Box(ConvexSet, role="interval_hull"):
    """The box ``{x : lo <= x <= hi}`` in R^n.

    Parameters
    ----------
    lo, hi : array_like, shape (n,)
        Finite bounds with ``lo <= hi`` componentwise (degenerate sides allowed).

    Raises
    ------
    InvalidArgument
        NaN or inf bounds, or ``lo_i > hi_i`` for some i.
    DimensionMismatch
        ``lo`` and ``hi`` of different shapes, or not 1-D.

    Examples
    --------
    >>> b = Box([0.0, -1.0], [2.0, 1.0])
    >>> b.dim, b.support([1.0, 1.0]) >= 3.0
    (2, True)
    """

    __slots__ = ("_hi", "_lo")

    def __init__(self, lo: ArrayLike, hi: ArrayLike) -> None:
        lo_a = as_vector(lo, "Box", "lo")
        hi_a = as_vector(hi, "Box", "hi")
        if lo_a.shape != hi_a.shape:
            raise DimensionMismatch(
                f"Box: lo has shape {lo_a.shape} but hi has shape {hi_a.shape}"
            )
        bad = np.nonzero(lo_a > hi_a)[0]
        if bad.size:
            i = int(bad[0])
            raise InvalidArgument(
                f"Box: lo must be <= hi componentwise, but lo[{i}] = {float(lo_a[i])!r} > "
                f"hi[{i}] = {float(hi_a[i])!r}"
            )
        self._lo = lo_a
        self._hi = hi_a

    @classmethod
    def from_center_radius(cls, center: ArrayLike, radius: ArrayLike) -> Box:
        """Return the box ``center ± radius``, outward-rounded.

        Parameters
        ----------
        center : array_like, shape (n,)
        radius : array_like, shape (n,) or scalar, non-negative

        Notes
        -----
        Soundness: result ⊇ exact box (the sums ``c ± r`` are rounded outward by one
        ulp).
        """
        c = as_vector(center, "Box.from_center_radius", "center")
        r_in = np.broadcast_to(np.asarray(radius, dtype=np.float64), c.shape)
        r = as_vector(r_in, "Box.from_center_radius", "radius", c.shape[0])
        if np.any(r < 0):
            i = int(np.nonzero(r < 0)[0][0])
            raise InvalidArgument(
                f"Box.from_center_radius: radius must be >= 0, but radius[{i}] = {float(r[i])!r}"
            )
        return cls(np.nextafter(c - r, -np.inf), np.nextafter(c + r, np.inf))

    # ------------------------------------------------------------------ data
    @property
    def dim(self) -> int:
        """The ambient dimension n."""
        return int(self._lo.shape[0])

    @property
    def lo(self) -> NDArray[np.float64]:
        """Lower bounds, shape (n,), read-only."""
        return self._lo

    @property
    def hi(self) -> NDArray[np.float64]:
        """Upper bounds, shape (n,), read-only."""
        return self._hi

    @property
    def center(self) -> NDArray[np.float64]:
        """Midpoint ``(lo + hi) / 2`` (computed; may be off by one ulp)."""
        return frozen((self._lo + self._hi) / 2.0)

    @property
    def radius(self) -> NDArray[np.float64]:
        """Half-widths, rounded up so that ``center ± radius`` covers the box."""
        c = (self._lo + self._hi) / 2.0
        r = np.maximum(self._hi - c, c - self._lo)
        return frozen(np.nextafter(r, np.inf))

    def __repr__(self) -> str:
        return f"Box(lo={self._lo.tolist()}, hi={self._hi.tolist()})"

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Box):
            return NotImplemented
        return bool(np.array_equal(self._lo, other._lo) and np.array_equal(self._hi, other._hi))

    def __hash__(self) -> int:
        return hash((self._lo.tobytes(), self._hi.tobytes()))

    # ------------------------------------------------------------------ hooks
    def _support_impl(self, d: NDArray[np.float64]) -> float:
        return float(np.sum(np.where(d >= 0.0, d * self._hi, d * self._lo)))

    def _support_margin(self, d: NDArray[np.float64]) -> float:
        mag = np.abs(d) @ np.maximum(np.abs(self._lo), np.abs(self._hi))
        return float(tol.margin(mag, self.dim))

    def _support_vector_impl(self, d: NDArray[np.float64]) -> NDArray[np.float64]:
        return np.where(d > 0.0, self._hi, np.where(d < 0.0, self._lo, self.center))

    def _box_impl(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        # Exact: a box is its own interval hull.
        return self._lo, self._hi

    def _contains_impl(self, x: NDArray[np.float64]) -> bool:
        # Exact comparison, no rounding involved.
        return bool(np.all(self._lo <= x) and np.all(x <= self._hi))

    # ------------------------------------------------------------------ operations
    def translate(self, v: ArrayLike) -> Box:
        """Return ``X + v``, outward-rounded by one ulp per side.

        Soundness: result ⊇ exact set (the exact translate is a box whose bounds
        ``lo + v``, ``hi + v`` are rounded outward).
        """
        t = as_vector(v, "Box.translate", "v", self.dim)
        return Box(np.nextafter(self._lo + t, -np.inf), np.nextafter(self._hi + t, np.inf))

    def minkowski_sum(self, other: Box) -> Box:
        """Return the Minkowski sum of two boxes, outward-rounded by one ulp per side.

        Soundness: result ⊇ exact set.
        """
        if not isinstance(other, Box):
            raise InvalidArgument(
                f"Box.minkowski_sum: other must be a Box, got {type(other).__name__}; "
                "use reach.minkowski_sum for mixed types"
            )
        if other.dim != self.dim:
            raise DimensionMismatch(
                f"Box.minkowski_sum: other has dim {other.dim} but the set has dim {self.dim}"
            )
        return Box(
            np.nextafter(self._lo + other._lo, -np.inf),
            np.nextafter(self._hi + other._hi, np.inf),
        )

    def linear_map(self, M: ArrayLike) -> Zonotope:
        """Return the image ``{M x : x in X}`` as a zonotope (exact in real arithmetic).

        See :meth:`Zonotope.linear_map` for the floating-point treatment.
        """
        return self.to_zonotope().linear_map(M)

    def project(self, dims: Sequence[int]) -> Box:
        """Return the projection on coordinates ``dims`` (exact)."""
        idx = _check_dims(dims, self.dim, "Box.project")
        return Box(self._lo[idx], self._hi[idx])

    def cartesian_product(self, other: Box) -> Box:
        """Return ``X × Y`` (exact)."""
        if not isinstance(other, Box):
            raise InvalidArgument(
                f"Box.cartesian_product: other must be a Box, got {type(other).__name__}"
            )
        return Box(np.concatenate([self._lo, other._lo]), np.concatenate([self._hi, other._hi]))

    def to_zonotope(self) -> Zonotope:
        """Return the box as a zonotope with diagonal generators.

        Soundness: result ⊇ exact set (centre and radius rounded so that the zonotope
        covers the box; exact whenever the midpoint is representable).
        """
        r = self.radius
        zonotope: Zonotope = ConvexSet._set_type("zonotope")(self.center, np.diag(r))
        return zonotope

    def vertices(self) -> NDArray[np.float64]:
        """Return the 2^n vertices (n <= 16), shape (2^n, n); exact."""
        if self.dim > 16:
            raise UnsupportedOperation(f"Box.vertices: dim {self.dim} > 16 has too many vertices")
        grid = np.array(np.meshgrid(*[[lo, hi] for lo, hi in zip(self._lo, self._hi)], indexing="ij"))
        return grid.reshape(self.dim, -1).T.copy()

    def sample(self, rng: np.random.Generator, n: int) -> NDArray[np.float64]:
        """Return ``n`` points of the box (uniform), shape (n, dim)."""
        return rng.uniform(self._lo, self._hi, size=(n, self.dim))


def _check_dims(dims: Sequence[int] | Any, n: int, where: str) -> NDArray[np.intp]:
    try:
        idx = np.array(dims, dtype=np.intp).reshape(-1)
    except (TypeError, ValueError):
        raise InvalidArgument(f"{where}: dims must be a sequence of ints, got {dims!r}") from None
    if idx.size == 0:
        raise InvalidArgument(f"{where}: dims must not be empty")
    if np.any(idx < 0) or np.any(idx >= n):
        raise DimensionMismatch(f"{where}: dims must lie in [0, {n}), got {idx.tolist()}")
    if np.unique(idx).size != idx.size:
        raise InvalidArgument(f"{where}: dims must not repeat, got {idx.tolist()}")
    return idx
