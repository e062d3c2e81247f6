"""Binary operations and queries on sets, with witnesses (STYLE.md 1.7)."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from bbverify.errors import DimensionMismatch, InvalidArgument, UnsupportedOperation
from reach.sets.base import ConvexSet
from reach.sets.box import Box
from reach.sets.polygon import Polygon
from reach.sets.zonotope import Zonotope

__all__ = [
    "distance",
    "is_disjoint",
    "is_equivalent",
    "is_subset",
    "minkowski_sum",
    "overapproximate",
]


def _check_pair(X: object, Y: object, where: str) -> None:
    for name, S in (("X", X), ("Y", Y)):
        if not isinstance(S, ConvexSet):
            raise InvalidArgument(f"{where}: {name} must be a ConvexSet, got {type(S).__name__}")
    if not (isinstance(X, ConvexSet) and isinstance(Y, ConvexSet)):  # checked above
        return
    if X.dim != Y.dim:
        raise DimensionMismatch(f"{where}: X has dim {X.dim} but Y has dim {Y.dim}")


def minkowski_sum(X: ConvexSet, Y: ConvexSet) -> ConvexSet:
    """Return ``X ⊕ Y`` (exact).

    Box ⊕ Box is a Box (outward-rounded by one ulp), anything with a Polygon in 2-D is
    a Polygon, zonotopes and boxes otherwise give a Zonotope.
    """
    _check_pair(X, Y, "minkowski_sum")
    if isinstance(X, Box) and isinstance(Y, Box):
        return X.minkowski_sum(Y)
    if isinstance(X, Polygon):
        return X.minkowski_sum(Y)
    if isinstance(Y, Polygon):
        return Y.minkowski_sum(X)
    Zx = X.to_zonotope() if isinstance(X, Box) else X
    if isinstance(Zx, Zonotope) and isinstance(Y, (Zonotope, Box)):
        return Zx.minkowski_sum(Y)
    raise UnsupportedOperation(
        f"minkowski_sum: unsupported pair {type(X).__name__}, {type(Y).__name__}"
    )


def overapproximate(X: ConvexSet, target: type, *, order: float | None = None) -> ConvexSet:
    """Return a set of type ``target`` that contains ``X``.

    Parameters
    ----------
    X : ConvexSet
    target : type
        ``Box`` (interval hull, outward-rounded), ``Zonotope`` (with ``order``:
        Girard's box method; a Box or centrally symmetric Polygon is converted).
    order : float, optional
        Target order for ``Zonotope``.

    Notes
    -----
    Soundness: result ⊇ X.
    """
    if not isinstance(X, ConvexSet):
        raise InvalidArgument(f"overapproximate: X must be a ConvexSet, got {type(X).__name__}")
    if target is Box:
        return X.box()
    if target is Zonotope:
        if isinstance(X, Zonotope):
            Z = X
        elif isinstance(X, (Box, Polygon)):
            Z = X.to_zonotope()
        else:
            raise UnsupportedOperation(f"overapproximate: {type(X).__name__} -> Zonotope")
        return Z if order is None else Z.overapproximate_order(order)
    raise UnsupportedOperation(f"overapproximate: unsupported target {target!r}")


def is_subset(
    X: ConvexSet, Y: ConvexSet, witness: bool = False
) -> bool | tuple[bool, NDArray[np.float64] | None]:
    """Decide ``X ⊆ Y`` for a polytope-like ``Y`` (Box or Polygon), erring towards False.

    Notes
    -----
    ``X ⊆ {y : N y <= b}`` iff ``rho_X(N_t) <= b_t`` for every facet t. The support is
    rounded up, so a True answer is sound; a point within rounding of the boundary may
    give False. The witness of a False answer is ``support_vector(N_t)`` for a violated
    facet: a point of X (up to rounding) outside Y.
    """
    _check_pair(X, Y, "is_subset")
    if isinstance(Y, Box):
        eye = np.eye(Y.dim)
        N = np.vstack([eye, -eye])
        b = np.concatenate([Y.hi, -Y.lo])
    elif isinstance(Y, Polygon) and Y.n_vertices >= 3:
        N, b = Y.halfspaces()
    else:
        raise UnsupportedOperation(f"is_subset: Y of type {type(Y).__name__} is not supported")
    for t in range(N.shape[0]):
        if X.support(N[t]) > b[t]:
            return (False, X.support_vector(N[t])) if witness else False
    return (True, None) if witness else True


def distance(X: ConvexSet, point: NDArray[np.float64]) -> float:
    """Return a sound lower bound of the distance from a point to a 2-D set.

    Soundness: result <= exact distance.
    """
    if isinstance(X, (Zonotope, Polygon)):
        return X.distance(point)
    if isinstance(X, Box) and X.dim == 2:
        return X.to_zonotope().distance(point)
    raise UnsupportedOperation(f"distance: unsupported set {type(X).__name__} of dim {X.dim}")


def is_disjoint(
    X: ConvexSet, Y: ConvexSet, witness: bool = False
) -> bool | tuple[bool, NDArray[np.float64] | None]:
    """Decide whether two 2-D zonotopes/boxes are disjoint, erring towards False.

    Notes
    -----
    ``X ∩ Y = ∅`` iff ``0 ∉ X ⊕ (-Y)``, a zonotope with generators ``[G_X, -G_Y]``; True
    only if its sound distance lower bound to the origin is positive. The witness of a
    False answer is a point of ``X`` that also lies (to rounding) in ``Y``.
    """
    _check_pair(X, Y, "is_disjoint")
    if X.dim != 2:
        raise UnsupportedOperation(f"is_disjoint: only 2-D sets are supported, got dim {X.dim}")
    Zx = X.to_zonotope() if isinstance(X, Box) else X
    Zy = Y.to_zonotope() if isinstance(Y, Box) else Y
    if not (isinstance(Zx, Zonotope) and isinstance(Zy, Zonotope)):
        raise UnsupportedOperation("is_disjoint: only zonotopes and boxes are supported")
    D = Zonotope._trusted(Zx.center - Zy.center, np.hstack([Zx.generators, -Zy.generators]))
    disjoint = D.distance(np.zeros(2)) > 0.0
    if not witness:
        return disjoint
    if disjoint:
        return True, None
    a = D.closest_point_coefficients(np.zeros(2))
    px = Zx.center + Zx.generators @ a[: Zx.n_generators]
    return False, px


def is_equivalent(X: ConvexSet, Y: object) -> bool:
    """Return whether ``Y`` is the same point set as ``X`` (not necessarily the same form).

    Decided up to rounding by mutual containment: of the end points in 1-D, of the
    vertices in 2-D (both sets' ``contains`` err towards True by the rounding
    margin), of the corners for two boxes. ``__eq__`` on sets means the same
    representation; this means the same points.

    Raises
    ------
    UnsupportedOperation
        In dimension > 2 unless both sets are boxes.
    """
    if not isinstance(Y, ConvexSet) or Y.dim != X.dim:
        return False
    if X.dim == 1:
        e = np.ones(1)
        pts_a = [np.array([-X._support_impl(-e)]), np.array([X._support_impl(e)])]
        pts_b = [np.array([-Y._support_impl(-e)]), np.array([Y._support_impl(e)])]
    elif X.dim == 2:
        pts_a = list(Polygon._from_set(X).vertices)
        pts_b = list(Polygon._from_set(Y).vertices)
    elif isinstance(X, Box) and isinstance(Y, Box):
        return X == Y
    else:
        raise UnsupportedOperation(
            f"is_equivalent: not decidable for {type(X).__name__} and "
            f"{type(Y).__name__} in dimension {X.dim}"
        )
    return all(Y._contains_1d_2d(p) for p in pts_a) and all(X._contains_1d_2d(p) for p in pts_b)
