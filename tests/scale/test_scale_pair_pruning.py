"""Spatial pruning of ACAS Xu pair selection (issue 16) against the brute force.

The k-d tree only shortens the list of pairs the exact range test looks at; the
advisories must be the same, bit for bit, as with every pair enumerated."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from bbverify.aircraft.acasxu.advisory import (
    RANGE_CUTOFF_FT,
    fleet_advisories,
    load_networks,
    pairs_in_range,
)


@pytest.fixture(scope="module")
def networks():
    return load_networks(None)


@st.composite
def fleets(draw, max_n: int = 40):
    """Positions spread over a few cut-off ranges, with some pairs placed at the cut-off
    range to within a few ulps (the boundary the tree's rounding could get wrong)."""
    n = draw(st.integers(2, max_n))
    span = draw(st.sampled_from([5e3, 6e4, 2e5, 1e6]))
    coord = st.floats(-span, span, allow_nan=False, allow_infinity=False)
    pn = np.array(draw(st.lists(coord, min_size=n, max_size=n)))
    pe = np.array(draw(st.lists(coord, min_size=n, max_size=n)))
    for _ in range(draw(st.integers(0, 3))):
        i, j = draw(st.integers(0, n - 1)), draw(st.integers(0, n - 1))
        if i == j:
            continue
        angle = draw(st.floats(0, 2 * math.pi))
        r = RANGE_CUTOFF_FT + draw(st.sampled_from([-1e-6, -1e-9, 0.0, 1e-9, 1e-6])) * RANGE_CUTOFF_FT
        pn[j] = pn[i] + r * math.cos(angle)
        pe[j] = pe[i] + r * math.sin(angle)
    psi = np.array(draw(st.lists(st.floats(-10, 10), min_size=n, max_size=n)))
    vt = np.array(draw(st.lists(st.floats(300, 1100), min_size=n, max_size=n)))
    prev = np.array(draw(st.lists(st.integers(0, 4), min_size=n * n, max_size=n * n))).reshape(n, n)
    return pn, pe, psi, vt, prev


@settings(max_examples=60, deadline=None)
@given(fleets())
def test_pruned_pairs_keep_every_pair_in_range(fleet):
    pn, pe, *_ = fleet
    n = pn.shape[0]
    ii, jj = pairs_in_range(pn, pe, prune=True)
    bi, bj = pairs_in_range(pn, pe, prune=False)
    assert bi.shape[0] == n * (n - 1)
    rho = lambda i, j: np.sqrt((pe[j] - pe[i]) ** 2 + (pn[j] - pn[i]) ** 2)  # noqa: E731
    # The brute-force pairs the exact test keeps, in order, are the pruned ones it keeps.
    keep_b = rho(bi, bj) <= RANGE_CUTOFF_FT
    keep_p = rho(ii, jj) <= RANGE_CUTOFF_FT
    np.testing.assert_array_equal(bi[keep_b], ii[keep_p])
    np.testing.assert_array_equal(bj[keep_b], jj[keep_p])
    # Row-major order, no self pairs, no duplicates.
    key = ii * n + jj
    assert np.all(np.diff(key) > 0)
    assert not np.any(ii == jj)


@settings(max_examples=40, deadline=None)
@given(fleets(), st.sampled_from(["pair", "ownship"]))
def test_pruned_advisories_equal_brute_force(networks, fleet, index_by):
    pn, pe, psi, vt, prev = fleet
    prev_own = prev[:, 0]
    kwargs = {"index_by": index_by, "prev_own": prev_own, "check_ranges": False}
    brute = fleet_advisories(pn, pe, psi, vt, prev, networks, prune=False, **kwargs)
    pruned = fleet_advisories(pn, pe, psi, vt, prev, networks, prune=True, **kwargs)
    np.testing.assert_array_equal(brute.command, pruned.command)
    np.testing.assert_array_equal(brute.pair_advisory, pruned.pair_advisory)
    np.testing.assert_array_equal(brute.closest, pruned.closest)


def test_default_prunes_only_large_fleets_and_agrees_on_a_circle(networks):
    from bbverify.aircraft import f16
    from bbverify.aircraft.scenarios import CircleScenario

    x = CircleScenario(60, 180000.0).initial_state()
    args = (x[:, f16.PN], x[:, f16.PE], x[:, f16.PSI], x[:, f16.VT], np.zeros((60, 60), int), networks)
    a = fleet_advisories(*args, prune=False)
    b = fleet_advisories(*args)
    np.testing.assert_array_equal(a.command, b.command)
    np.testing.assert_array_equal(a.pair_advisory, b.pair_advisory)
    np.testing.assert_array_equal(a.closest, b.closest)
    ii, _ = pairs_in_range(x[:, f16.PN], x[:, f16.PE])
    assert 0 < ii.shape[0] < 60 * 59  # neighbours only


@settings(max_examples=60, deadline=None)
@given(st.integers(2, 40), st.integers(1, 6), st.sampled_from([500.0, 1500.0, 6000.0]),
       st.sampled_from([2e3, 2e4, 2e5]), st.integers(0, 2**32 - 1))
def test_lbc_closeness_pruned_equals_brute_force(n, samples, bound, span, seed):
    from bbverify.aircraft.controllers import closer_than

    rng = np.random.default_rng(seed)
    start = rng.uniform(-span, span, (n, 2))
    velocity = rng.normal(0.0, 900.0, (n, 2))
    t = np.linspace(0.0, 2.0, samples)[:, None, None]
    pos = start[None] + t * velocity[None]
    if n > 2 and seed % 3 == 0:  # a pair exactly at the bound at the last sample
        pos[-1, 1] = pos[-1, 0] + np.array([bound, 0.0])
    assert closer_than(pos, bound, prune=True) == closer_than(pos, bound, prune=False)
