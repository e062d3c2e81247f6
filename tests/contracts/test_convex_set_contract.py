"""The ConvexSet contract, run on every subclass automatically (STYLE.md 1.5, 6).

Subclasses are discovered from ``reach.ConvexSet.__subclasses__()`` after importing
``reach``; each needs a strategy in ``STRATEGIES``. A subclass without one fails
``test_every_subclass_has_a_strategy[<Name>]``.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

import reach
from bbverify.errors import UnsupportedOperation
from reach import Box, ConvexSet, Polygon, Zonotope, is_equivalent
from tests.strategies import boxes, directions, polygons, zonotopes


def _all_subclasses(cls: type) -> list[type]:
    out = []
    for sub in cls.__subclasses__():
        out.append(sub)
        out.extend(_all_subclasses(sub))
    return out


SUBCLASSES = sorted({c for c in _all_subclasses(ConvexSet) if c.__module__.startswith("reach")},
                    key=lambda c: c.__name__)
STRATEGIES = {
    Box: boxes(),
    Zonotope: zonotopes(max_gens=5),
    Polygon: polygons(),
}


def _set_with_direction(cls: type) -> st.SearchStrategy:
    return STRATEGIES[cls].flatmap(lambda X: st.tuples(st.just(X), directions(X.dim)))


def test_discovery_finds_the_library_classes():
    assert {Box, Zonotope, Polygon} <= set(SUBCLASSES)


@pytest.mark.parametrize("cls", SUBCLASSES, ids=lambda c: c.__name__)
def test_every_subclass_has_a_strategy(cls):
    assert cls in STRATEGIES, f"add a hypothesis strategy for {cls.__name__} to STRATEGIES"


@pytest.mark.parametrize("cls", SUBCLASSES, ids=lambda c: c.__name__)
def test_support_agrees_with_support_vector(cls):
    @given(_set_with_direction(cls))
    def prop(args):
        X, d = args
        x = X.support_vector(d)
        assert x.shape == (X.dim,)
        rho = X.support(d)
        # The maximiser attains the support up to rounding, never beyond the bound.
        assert float(d @ x) <= rho
        scale = 1.0 + float(np.abs(d) @ (np.abs(x) + 1.0))
        assert float(d @ x) >= rho - 1e-9 * scale

    prop()


@pytest.mark.parametrize("cls", SUBCLASSES, ids=lambda c: c.__name__)
def test_samples_respect_support_box_and_contains(cls):
    @given(_set_with_direction(cls), st.integers(0, 2**32 - 1))
    def prop(args, seed):
        X, d = args
        pts = X.sample(np.random.default_rng(seed), 40)
        B = X.box()
        rho = X.support(d)
        for x in pts:
            assert float(d @ x) <= rho
            assert B.contains(x)
            try:
                assert X.contains(x)
            except UnsupportedOperation:
                pass

    prop()


@pytest.mark.parametrize("cls", SUBCLASSES, ids=lambda c: c.__name__)
def test_linear_map_matches_support_identity(cls):
    """rho_{MX}(d) = rho_X(M^T d), up to the two computations' rounding."""

    @given(_set_with_direction(cls), st.data())
    def prop(args, data):
        X, d = args
        M = data.draw(hnp.arrays(np.float64, (X.dim, X.dim), elements=st.floats(-2.0, 2.0)))
        try:
            Y = X.linear_map(M)
        except UnsupportedOperation:
            return
        lhs, rhs = Y.support(d), X.support(M.T @ d)
        scale = 1.0 + float(np.abs(d) @ np.abs(M) @ (np.abs(X.box().lo) + np.abs(X.box().hi)))
        assert abs(lhs - rhs) <= 1e-9 * scale

    prop()


@pytest.mark.parametrize("cls", SUBCLASSES, ids=lambda c: c.__name__)
def test_translate_shifts_support(cls):
    @given(_set_with_direction(cls), st.data())
    def prop(args, data):
        X, d = args
        v = data.draw(hnp.arrays(np.float64, (X.dim,), elements=st.floats(-5.0, 5.0)))
        Y = X.translate(v)
        scale = 1.0 + float(np.abs(d) @ (np.abs(X.box().lo) + np.abs(X.box().hi) + np.abs(v)))
        assert abs(Y.support(d) - (X.support(d) + float(d @ v))) <= 1e-9 * scale

    prop()


@pytest.mark.parametrize("cls", SUBCLASSES, ids=lambda c: c.__name__)
def test_sets_are_immutable_and_non_empty(cls):
    @given(STRATEGIES[cls])
    def prop(X):
        assert not X.is_empty()
        for name in ("lo", "hi", "center", "generators", "vertices"):
            arr = getattr(X, name, None)
            if isinstance(arr, np.ndarray):
                with pytest.raises(ValueError):
                    arr[...] = 0.0
        assert X == X
        assert is_equivalent(X, X) if X.dim <= 2 or isinstance(X, Box) else True

    prop()


def test_reach_all_is_the_documented_api():
    assert reach.__all__ == [
        "BlockLinearSystem", "BlockReachPlan", "BlockReachSequence", "Box", "ConvexSet",
        "Polygon", "Zonotope", "block_reach", "distance", "is_disjoint", "is_equivalent", "is_subset",
        "minkowski_sum", "overapproximate", "reach_sequence",
    ]
