"""Shared hypothesis strategies for sets: boxes(), zonotopes(), polygons(), directions().

Values stay moderate (coordinates in [-10, 10], generators of length <= 5) so that the
properties test the geometry, not overflow; degenerate cases (zero and parallel
generators, flat boxes) are drawn on purpose.
"""

from __future__ import annotations

import numpy as np
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from reach import Box, Polygon, Zonotope

__all__ = ["boxes", "directions", "points", "polygons", "zonotopes"]

_coord = st.floats(-10.0, 10.0, allow_nan=False, allow_infinity=False, width=64)
_gen_entry = st.one_of(
    st.floats(-5.0, 5.0, allow_nan=False, allow_infinity=False), st.just(0.0), st.just(1.0)
)


def points(dim: int) -> st.SearchStrategy[np.ndarray]:
    """Finite points of shape (dim,)."""
    return hnp.arrays(np.float64, (dim,), elements=_coord)


def directions(dim: int) -> st.SearchStrategy[np.ndarray]:
    """Non-zero directions of shape (dim,), including axis directions."""
    axis = st.integers(0, dim - 1).flatmap(
        lambda i: st.sampled_from([1.0, -1.0]).map(lambda s: s * np.eye(dim)[i])
    )
    generic = hnp.arrays(np.float64, (dim,), elements=st.floats(-3.0, 3.0)).filter(
        lambda d: float(np.abs(d).max()) > 1e-3
    )
    return st.one_of(axis, generic)


@st.composite
def boxes(draw: st.DrawFn, dim: int | None = None) -> Box:
    """Boxes (some sides degenerate)."""
    n = draw(st.integers(1, 4)) if dim is None else dim
    lo = draw(points(n))
    width = draw(hnp.arrays(np.float64, (n,), elements=st.one_of(st.just(0.0), st.floats(0.0, 5.0))))
    return Box(lo, lo + width)


@st.composite
def zonotopes(draw: st.DrawFn, dim: int | None = None, max_gens: int = 6) -> Zonotope:
    """Zonotopes with 1..max_gens generators (zero and parallel ones included)."""
    n = draw(st.integers(1, 4)) if dim is None else dim
    p = draw(st.integers(1, max_gens))
    c = draw(points(n))
    G = draw(hnp.arrays(np.float64, (n, p), elements=_gen_entry))
    if p >= 2 and draw(st.booleans()):
        G[:, 1] = draw(st.floats(-2.0, 2.0)) * G[:, 0]  # a parallel pair
    return Zonotope(c, G)


@st.composite
def polygons(draw: st.DrawFn) -> Polygon:
    """Convex polygons: hulls of 1..8 random points (points and segments included)."""
    k = draw(st.integers(1, 8))
    pts = draw(hnp.arrays(np.float64, (k, 2), elements=_coord))
    return Polygon.convex_hull(pts)
