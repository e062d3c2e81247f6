"""The set interface: :class:`ConvexSet`.

Public methods validate their input and then call a private hook (``_support_impl``,
``_support_vector_impl``, ...). Subclasses override hooks, never validators, so no
implementation can skip a dimension or finiteness check (STYLE.md 1.8).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np
from numpy.typing import ArrayLike, NDArray

from bbverify.errors import UnsupportedOperation
from reach._validate import as_vector

if TYPE_CHECKING:
    from reach.sets.box import Box

__all__ = ["ConvexSet"]


class ConvexSet(ABC):
    """A non-empty, compact, convex subset of R^n with a support function.

    Subclasses implement :attr:`dim`, :meth:`_support_impl` (the computed support value
    *without* rounding margin), :meth:`_support_margin` (a bound on the rounding error
    of that computation) and :meth:`_support_vector_impl`. Everything else has a sound
    default built on those.

    Notes
    -----
    Conventions: points and directions are 1-D arrays of shape ``(n,)``; a zonotope
    generator matrix is ``(n, p)`` with one generator per column.

    Every set is immutable: constructors copy their arrays and mark them read-only,
    and operations return new sets.

    The concrete sets convert into each other (:meth:`box` returns a Box,
    ``Box.to_zonotope`` a Zonotope, ``Zonotope.to_polygon`` a Polygon). Each concrete
    type registers itself under its role when its class is defined
    (``class Box(ConvexSet, role="interval_hull")``, ``role="zonotope"``,
    ``role="polygon"``), and a conversion looks its target up with :meth:`_set_type`;
    so the modules import one way only (base <- box <- zonotope <- polygon), never a
    set that imports them back.
    """

    _ROLES: ClassVar[tuple[str, ...]] = ("interval_hull", "zonotope", "polygon")
    _registered: ClassVar[dict[str, Any]] = {}

    def __init_subclass__(cls, *, role: str | None = None, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        if role is None:
            return
        if role not in ConvexSet._ROLES:
            raise TypeError(f"{cls.__name__}: role must be one of {ConvexSet._ROLES}, got {role!r}")
        if role in ConvexSet._registered:
            raise TypeError(
                f"{cls.__name__}: the {role} type is already {ConvexSet._registered[role].__name__}"
            )
        ConvexSet._registered[role] = cls

    @staticmethod
    def _set_type(role: str) -> Any:
        """Return the concrete set class registered under ``role`` (see the class notes)."""
        try:
            return ConvexSet._registered[role]
        except KeyError:
            raise UnsupportedOperation(
                f"the {role} set type is not defined: import reach.sets"
            ) from None

    __slots__ = ()

    # ------------------------------------------------------------------ interface
    @property
    @abstractmethod
    def dim(self) -> int:
        """The ambient dimension n."""

    @abstractmethod
    def _support_impl(self, d: NDArray[np.float64]) -> float:
        """Computed (unmargined) support value for a validated direction."""

    @abstractmethod
    def _support_margin(self, d: NDArray[np.float64]) -> float:
        """Bound on the rounding error of :meth:`_support_impl` for ``d``."""

    @abstractmethod
    def _support_vector_impl(self, d: NDArray[np.float64]) -> NDArray[np.float64]:
        """A point of the set maximising ``d . x`` (computed in floats)."""

    # ------------------------------------------------------------------ public API
    def _direction(self, direction: ArrayLike, where: str) -> NDArray[np.float64]:
        return as_vector(direction, where, "direction", self.dim)

    def _point(self, point: ArrayLike, where: str) -> NDArray[np.float64]:
        return as_vector(point, where, "point", self.dim)

    def support(self, direction: ArrayLike) -> float:
        """Return a sound upper bound of the support function ``rho(d) = max_{x in X} d.x``.

        Parameters
        ----------
        direction : array_like, shape (n,)
            Any finite direction ``d`` (need not be a unit vector; ``d = 0`` gives 0).

        Returns
        -------
        float
            The computed support value plus the outward rounding margin of
            :mod:`reach._tolerance` (``2 gamma_(m+4) M``, ``M`` the magnitude of the
            terms summed).

        Raises
        ------
        DimensionMismatch
            If ``direction`` does not have shape ``(dim,)``.
        InvalidArgument
            If ``direction`` has NaN or inf entries.

        Notes
        -----
        Soundness: result >= exact support value, and exceeds the computed value by
        the stated margin only.
        """
        d = self._direction(direction, "support")
        return float(self._support_impl(d) + self._support_margin(d))

    def support_vector(self, direction: ArrayLike) -> NDArray[np.float64]:
        """Return a point of the set that maximises ``d . x`` (computed in floats).

        Parameters
        ----------
        direction : array_like, shape (n,)
            Any finite direction.

        Returns
        -------
        numpy.ndarray, shape (n,)
            A maximiser (a vertex where the set has vertices). Its coordinates carry the
            rounding of one affine evaluation; ``d . x <= support(d)`` always holds.

        Raises
        ------
        DimensionMismatch, InvalidArgument
            As for :meth:`support`.
        """
        d = self._direction(direction, "support_vector")
        return self._support_vector_impl(d)

    def box(self) -> Box:
        """Return the interval hull, outward-rounded.

        Returns
        -------
        Box
            ``[lo, hi]`` with ``hi_i = support(e_i)`` and ``lo_i = -support(-e_i)``.

        Notes
        -----
        The interval hull of a compact convex set is exact; the only slack is the
        outward rounding margin. Subclasses override :meth:`_box_impl` for speed.
        Soundness: result ⊇ exact set.
        """
        lo, hi = self._box_impl()
        hull: Box = ConvexSet._set_type("interval_hull")(lo, hi)
        return hull

    def _box_impl(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        eye = np.eye(self.dim)
        hi = np.array([self.support(e) for e in eye])
        lo = np.array([-self.support(-e) for e in eye])
        return lo, hi

    def contains(self, point: ArrayLike) -> bool:
        """Return whether ``point`` belongs to the set, erring towards True.

        Parameters
        ----------
        point : array_like, shape (n,)
            A finite point.

        Returns
        -------
        bool
            True for every point of the set. Points outside the set by less than the
            rounding margin of the test may also return True (never a false negative).

        Raises
        ------
        DimensionMismatch, InvalidArgument
            Wrong shape or non-finite entries.
        UnsupportedOperation
            If the test is not decidable by this library for this set (for example a
            zonotope in dimension > 2 with more generators than dimensions).
        """
        x = self._point(point, "contains")
        return self._contains_impl(x)

    def _contains_impl(self, x: NDArray[np.float64]) -> bool:
        raise UnsupportedOperation(
            f"contains: not decidable for {type(self).__name__} in dimension {self.dim}"
        )

    def sample(self, rng: np.random.Generator, n: int) -> NDArray[np.float64]:
        """Return ``n`` points of the set, shape (n, dim) (for tests and demos).

        Raises
        ------
        UnsupportedOperation
            If the subclass has no sampler.
        """
        raise UnsupportedOperation(f"sample: not implemented for {type(self).__name__}")

    def is_empty(self) -> bool:
        """Return False: every set of this library is non-empty by construction."""
        return False

    # ------------------------------------------------------------------ helpers
    def _contains_1d_2d(self, x: NDArray[np.float64]) -> bool:
        if self.dim == 1:
            e = np.ones(1)
            hi = self._support_impl(e) + self._support_margin(e)
            lo = -self._support_impl(-e) - self._support_margin(-e)
            return bool(lo <= x[0] <= hi)
        return self._contains_impl(x)
