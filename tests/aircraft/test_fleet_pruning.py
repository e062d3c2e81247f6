"""Box pruning of the fleet separation checks (issue 16) against the brute force.

The DM's check and the kernel's re-check skip a pair of aircraft over a chunk of
integration steps only when their bounding boxes are provably farther apart than the
bound plus the rounding allowance. These tests try to break that: random fleets,
pairs placed so that their closest approach lies within a few ulps of the bound,
huge coordinates, single steps, chunks cut at awkward places. The pruned answers must
be the brute force's, bit for bit (failing entries, their distances, the first
failure, the minimum separation, the checker's and the kernel's verdicts).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from bbverify import kernel
from bbverify.aircraft import certificates as aircraft_certificates
from bbverify.aircraft import f16
from bbverify.aircraft.checker import FleetChecker
from bbverify.aircraft.fleet import STRAIGHT, WAYPOINT, FleetModel
from bbverify.aircraft.geometry import (
    ROUNDING,
    chunk_boxes,
    min_pairwise_distance,
    near_box_pairs,
    pair_index,
    pair_indices,
    pairwise_distances,
    swept_low_pairs,
    swept_pairwise_distances,
)
from bbverify.sequence import CommandSequence

BOUND = 1500.0
CURVE = 0.2


def _brute_low(pos: np.ndarray, bound: float, curve: float, slack: float):
    dist = swept_pairwise_distances(pos, curve)
    ks, ps = np.nonzero(~(dist - slack >= bound))
    return ks, ps, dist[ks, ps]


@st.composite
def flights(draw, max_n: int = 12, max_steps: int = 150):
    """Straight(ish) flights with some pairs aimed to pass within ulps of the bound.

    A pair (i, j) is set up so that its relative path crosses at distance
    ``BOUND + CURVE + slack + e`` from the origin at some step, with e among
    {-1e-6, 0, 1e-9, 1e-6, ..} ft (and scaled by the coordinates' magnitude), so that
    both the box test and the exact test are exercised at their thresholds.
    """
    n = draw(st.integers(2, max_n))
    steps = draw(st.integers(1, max_steps))
    offset = draw(st.sampled_from([0.0, 1e5, -3e6, 5e7]))
    span = draw(st.sampled_from([3e3, 2e4, 1e5]))
    coord = st.floats(-span, span, allow_nan=False, allow_infinity=False)
    p0 = np.array(draw(st.lists(st.tuples(coord, coord), min_size=n, max_size=n))) + offset
    vel = st.floats(-1200.0, 1200.0, allow_nan=False)
    v = np.array(draw(st.lists(st.tuples(vel, vel), min_size=n, max_size=n)))
    dt = 1.0 / 30.0
    t = (np.arange(steps + 1) * dt)[:, None, None]
    pos = p0[None] + v[None] * t
    slack = ROUNDING * (1.0 + np.abs(pos).max())
    for _ in range(draw(st.integers(0, 3))):
        i, j = draw(st.integers(0, n - 1)), draw(st.integers(0, n - 1))
        if i == j:
            continue
        if draw(st.booleans()):
            pos[:, i, :] = pos[0, i, :]  # at rest: the box is a point, its gap exact
        k = draw(st.integers(0, steps))
        angle = draw(st.floats(0, 2 * math.pi))
        eps = draw(st.sampled_from([-1e-6, -1e-9, 0.0, 1e-9, 1e-6, 1e-3, 1.0]))
        eps_scaled = draw(st.sampled_from([0.0, 0.5, 1.0, 2.0, 3.0])) * slack
        r = BOUND + CURVE + slack + eps + eps_scaled
        # Aircraft j flies tangent to the circle of radius r around i at step k.
        u = np.array([math.cos(angle), math.sin(angle)])
        tangent = np.array([-u[1], u[0]])
        rel_speed = draw(st.sampled_from([0.0, 1e-3, 50.0, 1500.0]))
        rel = r * u[None] + rel_speed * tangent[None] * (np.arange(steps + 1) - k)[:, None] * dt
        pos[:, j, :] = pos[:, i, :] + rel
    return pos, slack


@settings(max_examples=120, deadline=None)
@given(flights(), st.sampled_from([1, 2, 7, 60, 1000]))
def test_pruned_swept_check_equals_brute_force(flight, chunk):
    pos, slack = flight
    ks, ps, ds = _brute_low(pos, BOUND, CURVE, slack)
    k2, p2, d2 = swept_low_pairs(pos, BOUND, CURVE, slack, chunk=chunk)
    np.testing.assert_array_equal(k2, ks)
    np.testing.assert_array_equal(p2, ps)
    np.testing.assert_array_equal(d2, ds)  # bit for bit


@settings(max_examples=120, deadline=None)
@given(flights(), st.sampled_from([1, 3, 60]))
def test_pruned_min_separation_equals_brute_force(flight, chunk):
    pos, _ = flight
    assert min_pairwise_distance(pos, chunk=chunk) == pairwise_distances(pos).min()
    assert min_pairwise_distance(pos[:1], chunk=chunk) == pairwise_distances(pos[:1]).min()


@settings(max_examples=100, deadline=None)
@given(st.integers(2, 30), st.floats(0.0, 5e4), st.integers(0, 2**32 - 1))
def test_near_box_pairs_keeps_every_pair_within_reach(n, reach, seed):
    rng = np.random.default_rng(seed)
    lo = rng.uniform(-5e4, 5e4, (n, 2))
    hi = lo + rng.uniform(0, 5e3, (n, 2)) * (rng.random((n, 2)) < 0.8)
    i, j = near_box_pairs(lo, hi, reach)
    bi, bj = pair_indices(n)
    gap = np.hypot(np.maximum(np.maximum(lo[bj] - hi[bi], lo[bi] - hi[bj]), 0.0)[:, 0],
                   np.maximum(np.maximum(lo[bj] - hi[bi], lo[bi] - hi[bj]), 0.0)[:, 1])
    keep = gap <= reach
    np.testing.assert_array_equal(i, bi[keep])
    np.testing.assert_array_equal(j, bj[keep])
    np.testing.assert_array_equal(pair_index(i, j, n), np.flatnonzero(keep))


def test_chunk_boxes_cover_every_chord():
    rng = np.random.default_rng(3)
    pos = rng.normal(0, 1e4, (101, 5, 2))
    for chunk in (1, 7, 100, 500):
        lo, hi, starts = chunk_boxes(pos, chunk)
        for c, s in enumerate(starts):
            e = min(int(s) + chunk, 100)
            seg = pos[s:e + 1]
            assert np.all(seg >= lo[c]) and np.all(seg <= hi[c])
        assert starts[-1] + chunk >= 100


def test_non_finite_positions_fail_like_the_brute_force():
    pos = np.zeros((4, 3, 2))
    pos[:, 1, 0] = 5000.0
    pos[:, 2, 0] = -5000.0
    pos[2, 1, 1] = np.nan
    ks, ps, _ = _brute_low(pos, BOUND, CURVE, 1e-6)
    k2, p2, _ = swept_low_pairs(pos, BOUND, CURVE, 1e-6)
    assert ks.size > 0
    np.testing.assert_array_equal(k2, ks)
    np.testing.assert_array_equal(p2, ps)


# --- the checker and the kernel, pruned against the brute force ------------------------

def _brute_swept_low_pairs(positions, bound, curvature_allowance, slack, chunk=60):
    return _brute_low(np.asarray(positions), bound, curvature_allowance, slack)


def _fleet(n: int, seed: int, spread: float) -> tuple[FleetModel, np.ndarray]:
    rng = np.random.default_rng(seed)
    x = np.empty((n, f16.NUM_STATES))
    pn = rng.uniform(-spread, spread, n)
    pe = rng.uniform(-spread, spread, n)
    psi = rng.uniform(-math.pi, math.pi, n)
    for k in range(n):
        x[k] = f16.initial_state(807.0, 1000.0, psi[k], pn[k], pe[k])
    wp = np.stack([pn + 1e5 * np.cos(psi + 0.5), pe + 1e5 * np.sin(psi + 0.5)], 1)
    return FleetModel(wp), x.reshape(-1)


def _outcome(result):
    ce = result.counterexample
    return (result.verdict, result.reason, repr(result.min_margin),
            None if ce is None else (ce.step, ce.constraint, repr(ce.margin)))


@pytest.mark.parametrize(("n", "seed", "spread", "bound"), [
    (6, 1, 8000.0, 1500.0),    # SAFE, pairs within 2,400 ft
    (8, 2, 40000.0, 1500.0),   # SAFE, spread fleet: pruning skips most pairs
    (6, 1, 8000.0, 3000.0),    # UNKNOWN (tail too close by 0.4 ft), then UNSAFE by 0.1 ft
    (3, 6, 4000.0, 1000.0),    # UNSAFE at integration step 38
    (6, 4, 6000.0, 1500.0),    # UNSAFE at step 0
])
def test_checker_and_kernel_verdicts_equal_brute_force(monkeypatch, n, seed, spread, bound):
    model, x = _fleet(n, seed, spread)
    checker = FleetChecker(model, bound)
    proposals = [CommandSequence(np.array([[float(WAYPOINT)] * n] * k + [[float(STRAIGHT)] * n]))
                 for k in (1, 3)]
    pruned = []
    for p in proposals:
        r = checker.check(x, p)
        k = kernel.check(r.certificate, checker.problem) if r.certificate is not None else None
        pruned.append((r, k))
    monkeypatch.setattr(aircraft_certificates, "swept_low_pairs", _brute_swept_low_pairs)
    monkeypatch.setattr(aircraft_certificates, "min_pairwise_distance",
                        lambda pos: float(pairwise_distances(pos).min()))
    import bbverify.aircraft.checker as checker_module
    monkeypatch.setattr(checker_module, "min_pairwise_distance",
                        lambda pos: float(pairwise_distances(pos).min()))
    for p, (r, k) in zip(proposals, pruned, strict=True):
        rb = checker.check(x, p)
        assert _outcome(r) == _outcome(rb)
        if rb.certificate is not None:
            assert _outcome(k) == _outcome(kernel.check(rb.certificate, checker.problem))
