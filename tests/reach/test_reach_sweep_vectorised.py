"""The reach check's pair terms after issue 16's sweep rework: the same bits as before.

Three trusted changes, each held to the implementation it replaced (copied below
verbatim apart from the names and the sweep loop, which the two sweep oracles share; commit 91d02ec, as the frozen oracle):

* the box sweep of :func:`reach.reachability._box_candidates` tests a block of
  partner offsets per numpy pass (:func:`reach.reachability._sweep_windows`) instead
  of one offset per Python iteration;
* :meth:`~reach.reachability.BlockReachSequence.pair_differences_at` gathers with
  ``np.take`` and reuses its last result for the same step and read-only pairs;
* :meth:`~reach.reachability.BlockReachSequence.min_projection_at` writes its
  generator product into the plan's per-thread scratch memory.

Compared as integers (so that ``-0.0`` and ``0.0``, and NaN payloads, count): every
field of :class:`~reach.reachability.PairCandidates` (the same pairs in the same
order and the same floors) on hypothesis boxes with ties, equal lower bounds,
zero-width boxes, infinities, NaN, rows of 1 and 2 agents, long windows that run
past the first block, and thresholds that are negative, zero, tiny and infinite;
the projections on random scenes and directions; and whole checks (verdict, reason,
margin, counterexample, certificate arrays, the kernel's re-check) on
``grid_scene`` and ``robot_scene`` at 7 to 56 agents x 12 and 48 steps, all kinds.
"""
from __future__ import annotations

import contextlib
import copy
import pickle
import threading
from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.typing import NDArray

from bbverify import reachability_checker as rc
from bbverify.kernel import check_proposal
from reach import reachability as rr
from reach.reachability import (
    _DOWN8,
    AUTO_ALL,
    PRUNE_SLACK,
    BlockReachSequence,
    PairCandidates,
    _all_pairs,
    _box_gap_lower,
)
from tests.reach.test_reach_cx_fixed_cost import (
    _directions,
    _same_result,
    _scene,
    _separate_plan_seq,
)
from tests.reach.test_reach_cx_fixed_cost import (
    _old_min_projection_at as _cx_old_min_projection_at,
)
from tests.reach.test_reach_small_batch import _same_bits

FloatArray = NDArray[np.float64]
SEEDS = st.integers(0, 2**32 - 1)


# ----------------------------------------------------------------- the oracle
def _old_box_candidates(lo: FloatArray, hi: FloatArray, thr: FloatArray, method: str) -> PairCandidates:
    """The candidate pairs of boxes ``lo, hi`` (R, N, 2) for per-row thresholds ``thr`` (R,)."""
    R, N = lo.shape[:2]
    lox, loy = np.ascontiguousarray(lo[..., 0]).ravel(), np.ascontiguousarray(lo[..., 1]).ravel()
    hix, hiy = np.ascontiguousarray(hi[..., 0]).ravel(), np.ascontiguousarray(hi[..., 1]).ravel()
    diam = np.hypot(hix - lox, hiy - loy)  # (R N,)
    floor = np.full(R, np.inf)
    brute = method == "all" or (method == "auto" and R * N * (N - 1) <= 2 * AUTO_ALL)
    if brute:
        r, a, b, pp = _all_pairs(R, N)
        fa, fb = r * N + a, r * N + b
    else:
        base = (np.arange(R, dtype=np.intp) * N)[:, None]
        order = (np.argsort(lo[:, :, 0], axis=1, kind="stable") + base).ravel()  # flat agent index by rank
        slo, shi = lox[order], hix[order]
        row_rhs = thr + PRUNE_SLACK * diam.reshape(R, N).max(axis=1)  # (R,)
        stop_rhs = (row_rhs[:, None] + PRUNE_SLACK * diam[order].reshape(R, N)).ravel()
        # The former loop (one partner offset per iteration), shared with the
        # sweep-array test below: the same frozen code.
        flat_t, flat_u, stop_at, stop_xg = _former_sweep_arrays(
            slo, shi, stop_rhs, _DOWN8 * (1.0 - PRUNE_SLACK), R, N
        )
        if stop_at.size:
            np.minimum.at(floor, stop_at // N, stop_xg * _DOWN8)
        oa, ob = order[flat_t], order[flat_u]
        fa, fb = np.minimum(oa, ob), np.maximum(oa, ob)  # same row: smaller flat = smaller agent
        r = flat_t // N
    gap = _box_gap_lower(lox[fa], loy[fa], hix[fa], hiy[fa], lox[fb], loy[fb], hix[fb], hiy[fb])
    pruned = gap * (1.0 - PRUNE_SLACK) > thr[r] + PRUNE_SLACK * (diam[fa] + diam[fb])
    if pruned.any():
        np.minimum.at(floor, r[pruned], gap[pruned])
    keep = ~pruned
    if brute:
        # Already in (row, pair) order.
        return PairCandidates(r[keep], pp[keep], a[keep], b[keep], floor)
    r, fa, fb = r[keep], fa[keep], fb[keep]
    a, b = fa - r * N, fb - r * N
    p = a * (2 * N - a - 1) // 2 + (b - a - 1)
    srt = np.lexsort((p, r))
    return PairCandidates(r[srt], p[srt], a[srt], b[srt], floor)


def _old_pair_differences_at(self: BlockReachSequence, k: int, ia: NDArray[np.intp], ja: NDArray[np.intp]) -> FloatArray:
    """Centre differences ``c_i - c_j`` at step k only, shape (s, P)."""
    ck = self.centers_t[k]
    out: FloatArray = ck[:, ia] - ck[:, ja]
    return out


def _old_min_projection_at(
    self: BlockReachSequence, k: int, ia: NDArray[np.intp], ja: NDArray[np.intp], W: FloatArray,
    dims_list: tuple[tuple[int, ...], ...],
) -> FloatArray:
    """:meth:`pair_min_projection` at one step for many pairs (the former fast path):
    the one-pair path the counterexample work added, in front of
    ``test_reach_cx_fixed_cost``'s frozen copy of the batched path (unchanged since)."""
    W = np.asarray(W, dtype=np.float64)
    if self.plan.gens_cat is not None and W.shape[0] == 1:
        return self._min_projection_one(k, int(ia[0]), int(ja[0]), W, dims_list)
    return _cx_old_min_projection_at(self, k, ia, ja, W, dims_list)


@contextlib.contextmanager
def former_code() -> Iterator[None]:
    """Run the former implementations in place of the changed ones."""
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(rr, "_box_candidates", _old_box_candidates)
        mp.setattr(BlockReachSequence, "pair_differences_at", _old_pair_differences_at)
        mp.setattr(BlockReachSequence, "min_projection_at", _old_min_projection_at)
        yield


def _same_candidates(got: PairCandidates, want: PairCandidates) -> None:
    for g, w in zip(got, want, strict=True):
        _same_bits(g, w)


# ----------------------------------------------------------------- boxes
@st.composite
def box_rows(draw: Any) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Rows of boxes ``lo, hi`` (R, N, 2) and thresholds (R,), adversarial: lower x
    bounds on a coarse lattice (ties, equal lower bounds), zero-width boxes, every box
    on one x (a window as long as the row), huge and infinite bounds, signed zeros,
    and thresholds that are negative, zero, tiny, huge or infinite."""
    rng = np.random.default_rng(draw(SEEDS))
    R = draw(st.sampled_from([0, 1, 2, 3, 7]))
    N = draw(st.sampled_from([1, 2, 3, 5, 9, 10, 17, 30, 41]))
    layout = draw(st.sampled_from(["lattice", "column", "random", "spread"]))
    if layout == "lattice":
        lox = rng.integers(-4, 5, size=(R, N)).astype(np.float64) * draw(st.sampled_from([0.5, 1.0, 3.0]))
    elif layout == "column":
        lox = np.full((R, N), float(rng.normal()))
    elif layout == "random":
        lox = rng.normal(size=(R, N)) * 5.0
    else:
        lox = np.sort(rng.normal(size=(R, N)), axis=1) * 40.0
    loy = rng.integers(-6, 7, size=(R, N)).astype(np.float64) * draw(st.sampled_from([0.25, 1.0, 3.0]))
    w = rng.choice([0.0, 0.1, 0.5, 2.0], size=(R, N, 2))
    lo = np.stack([lox, loy], axis=2)
    hi = lo + w
    special = draw(st.sampled_from(["none", "none", "inf", "nan", "huge", "signed_zero"]))
    if special != "none" and R * N:
        m = rng.random(size=(R, N)) < 0.2
        if special == "inf":
            lo[..., 0][m] = -np.inf
            hi[..., 0][m & (rng.random(size=(R, N)) < 0.5)] = np.inf
        elif special == "nan":
            lo[..., rng.integers(0, 2)][m] = np.nan
        elif special == "huge":
            with np.errstate(over="ignore"):  # some bounds overflow to infinities
                lo[m] *= 1e307
                hi[m] *= 1e307
            hi = np.maximum(hi, lo)
        else:
            lo[m] = -0.0
            hi[m] = np.where(rng.random(size=(int(m.sum()), 2)) < 0.5, 0.0, -0.0)
    thr_kind = draw(st.sampled_from(["positive", "positive", "zero", "negative", "tiny", "huge", "inf", "mixed"]))
    base = {"positive": 1.7, "zero": 0.0, "negative": -1.0, "tiny": 5e-324, "huge": 1e300, "inf": np.inf}
    if thr_kind == "mixed":
        thr = rng.choice([-2.0, -0.0, 0.0, 0.5, 1.7, 4.0], size=R)
    else:
        thr = np.full(R, base[thr_kind]) * rng.uniform(0.5, 2.0, size=R) if thr_kind != "inf" else np.full(R, np.inf)
    return lo, hi, thr


@settings(max_examples=1500, deadline=None)
@given(box_rows(), st.sampled_from(["sweep", "auto", "all"]))
def test_box_candidates_have_the_former_bits(rows, method):
    """The same candidates (rows, pairs, agents, in the same order) and the same
    floors, bit for bit, as the former per-offset sweep, on adversarial boxes."""
    lo, hi, thr = rows
    with np.errstate(all="ignore"):
        want = _old_box_candidates(lo, hi, thr, method)
        got = rr._box_candidates(lo, hi, thr, method)
    _same_candidates(got, want)


def _former_sweep_arrays(
    slo: FloatArray, shi: FloatArray, stop_rhs: FloatArray, c_stop: float, R: int, N: int
) -> tuple[NDArray[np.intp], NDArray[np.intp], NDArray[np.intp], FloatArray]:
    """The former loop's (flat_t, flat_u, stop anchors, stop x gaps), in its order."""
    base = (np.arange(R, dtype=np.intp) * N)[:, None]
    at = (base + np.arange(max(N - 1, 0), dtype=np.intp)[None]).ravel()
    t_of = np.tile(np.arange(N, dtype=np.intp), R)
    got_at, got_d, stop_at, stop_xg = [], [], [], []
    d = 1
    while at.size:
        xg = slo[at + d] - shi[at]
        stop = xg * c_stop > stop_rhs[at]
        if stop.any():
            stop_at.append(at[stop])
            stop_xg.append(xg[stop])
            at = at[~stop]
        got_at.append(at)
        got_d.append(d)
        d += 1
        at = at[t_of[at] + d < N]
    empty = np.zeros(0, dtype=np.intp)
    flat_t = np.concatenate(got_at) if got_at else empty
    flat_u = flat_t + np.repeat(np.array(got_d, dtype=np.intp), [g.size for g in got_at])
    return (flat_t, flat_u, np.concatenate(stop_at) if stop_at else empty,
            np.concatenate(stop_xg) if stop_xg else np.zeros(0))


@settings(max_examples=800, deadline=None)
@given(SEEDS, st.integers(1, 6), st.integers(1, 70), st.sampled_from(["ties", "column", "random", "steps"]))
def test_sweep_windows_are_the_former_loop(seed, R, N, how):
    """The block sweep returns the loop's four arrays element for element and in
    its order, with stops in every block (windows from 0 to N - 1 partners, so that
    the doubling blocks 8, 16, 32, ... are all reached), ties and NaN thresholds."""
    rng = np.random.default_rng(seed)
    if how == "ties":
        slo = np.sort(rng.integers(0, 6, size=(R, N)).astype(np.float64), axis=1)
    elif how == "column":
        slo = np.zeros((R, N))
    elif how == "random":
        slo = np.sort(rng.normal(size=(R, N)) * 10.0, axis=1)
    else:  # a staircase: groups of random length share a lower bound
        slo = np.sort(np.cumsum(rng.random(size=(R, N)) < rng.uniform(0.02, 0.5), axis=1).astype(np.float64), axis=1)
    shi = slo + rng.choice([0.0, 0.3, 1.0], size=(R, N))
    rhs = rng.choice([-1.0, 0.0, 0.5, 1.0, 2.5, 7.0, np.nan, np.inf], size=(R, N))
    args = (slo.ravel(), shi.ravel(), rhs.ravel(), _DOWN8 * (1.0 - PRUNE_SLACK), R, N)
    want = _former_sweep_arrays(*args)
    got = rr._sweep_windows(*args)
    for g, w in zip(got, want, strict=True):
        _same_bits(g, w)


def test_sweep_reaches_the_later_blocks():
    """A row with every box on one x never stops: the block sweep runs past the first
    block (8, 16, 32 offsets) and lists every pair, as the loop."""
    N = 60
    slo = np.zeros(N)
    args = (slo, slo + 1.0, np.full(N, 5.0), 0.5, 1, N)
    got = rr._sweep_windows(*args)
    want = _former_sweep_arrays(*args)
    assert got[0].size == N * (N - 1) // 2
    for g, w in zip(got, want, strict=True):
        _same_bits(g, w)


def test_the_comparisons_can_fail():
    """The oracle sees a sweep that records its stop partner too, and one sign of zero
    in a floor."""
    N = 12
    slo = np.repeat(np.arange(4.0), 3) * 3.0
    args = (slo, slo + 0.5, np.full(N, 1.0), _DOWN8 * (1.0 - PRUNE_SLACK), 1, N)
    t, _, st_t, _ = _former_sweep_arrays(*args)
    assert st_t.size
    with pytest.raises(AssertionError):
        _same_bits(np.concatenate([t, st_t]), rr._sweep_windows(*args)[0])
    cand = rr._box_candidates(np.zeros((1, 2, 2)), np.zeros((1, 2, 2)), np.array([-1.0]), "sweep")
    assert cand.floor[0] == 0.0
    with pytest.raises(AssertionError):
        _same_bits(-cand.floor, cand.floor)


# ----------------------------------------------------------------- projections
@settings(max_examples=200, deadline=None)
@given(st.data(), SEEDS, st.sampled_from(["generic", "zero", "signed_zero", "tiny", "huge", "axis"]),
       st.sampled_from([((0, 1), (2, 3)), ((0, 1),), ((2, 3), (0, 1)), ((1, 0), (3, 2))]),
       st.booleans())
def test_min_projection_at_has_the_former_bits(data, seed, how, dims_list, subset):
    """The terminal projections of many pairs (all, or a subset as in the checker's
    redo): the former bounds, for any directions and coordinate groups, with the
    scratch buffer reused across sizes."""
    rng = np.random.default_rng(seed)
    checker, x, proposal = _scene(data.draw, rng)
    seq = checker.spec.plan(proposal.commands.shape[0]).propagate(x, proposal.commands)
    ia, ja = checker.spec.pairs
    if subset:
        pick = np.sort(rng.choice(ia.size, size=int(rng.integers(1, ia.size + 1)), replace=False))
        ia, ja = ia[pick], ja[pick]
    k = int(rng.integers(0, seq.horizon + 1))
    W = _directions(rng, ia.size, 2, how)
    with np.errstate(all="ignore"):
        want = _old_min_projection_at(seq, k, ia, ja, W, dims_list)
        got = seq.min_projection_at(k, ia, ja, W, dims_list)
        again = seq.min_projection_at(k, ia, ja, W, dims_list)
    _same_bits(got, want)
    _same_bits(again, want)


@settings(max_examples=60, deadline=None)
@given(SEEDS, st.integers(2, 9), st.sampled_from([0, 1, 5]))
def test_min_projection_at_separate_generators_unchanged(seed, N, K):
    """Agents with their own generator shapes (no shared generators) keep the former path."""
    rng = np.random.default_rng(seed)
    seq = _separate_plan_seq(rng, N, K)
    ia, ja = (v.astype(np.intp) for v in np.triu_indices(N, 1))
    W = rng.normal(size=(ia.size, 2))
    _same_bits(seq.min_projection_at(K, ia, ja, W, ((0, 1), (2, 3))),
               _old_min_projection_at(seq, K, ia, ja, W, ((0, 1), (2, 3))))


@settings(max_examples=100, deadline=None)
@given(st.data(), SEEDS)
def test_pair_differences_at_has_the_former_bits_and_reuse_is_safe(data, seed):
    """The gathered differences are the former ones; a read-only pair list reuses its
    (read-only) result for the same step only; writeable pair lists are never
    cached, so that changing them in place changes the answer."""
    rng = np.random.default_rng(seed)
    checker, x, proposal = _scene(data.draw, rng)
    seq = checker.spec.plan(proposal.commands.shape[0]).propagate(x, proposal.commands)
    ia, ja = checker.spec.pairs
    K = seq.horizon
    first = seq.pair_differences_at(K, ia, ja)
    _same_bits(first, _old_pair_differences_at(seq, K, ia, ja))
    assert not first.flags.writeable
    assert seq.pair_differences_at(K, ia, ja) is first
    _same_bits(seq.pair_differences_at(0, ia, ja), _old_pair_differences_at(seq, 0, ia, ja))
    wi, wj = ia.copy(), ja.copy()
    a = seq.pair_differences_at(K, wi, wj)
    _same_bits(a, _old_pair_differences_at(seq, K, wi, wj))
    wi[:] = wj
    _same_bits(seq.pair_differences_at(K, wi, wj), np.zeros_like(a))


def test_scratch_is_per_thread():
    """Two threads projecting on one plan at once get the former bits each (their
    scratch buffers are their own)."""
    checker, x, proposal = rc.grid_scene(28, 12, "safe")
    plan = checker.spec.plan(12)
    rng = np.random.default_rng(7)
    ia, ja = checker.spec.pairs
    jobs = []
    for _ in range(4):
        seq = plan.propagate(x + rng.normal(size=x.shape) * 0.1, proposal.commands)
        W = rng.normal(size=(ia.size, 2))
        jobs.append((seq, W, _old_min_projection_at(seq, 12, ia, ja, W, ((0, 1), (2, 3)))))
    bad: list[int] = []
    barrier = threading.Barrier(2)

    def run(which: int) -> None:
        barrier.wait()
        for rep in range(200):
            seq, W, want = jobs[(which + rep) % len(jobs)]
            got = seq.min_projection_at(12, ia, ja, W, ((0, 1), (2, 3)))
            if not np.array_equal(got.view(np.int64), want.view(np.int64)):
                bad.append(rep)

    threads = [threading.Thread(target=run, args=(t,)) for t in range(2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert not bad


# ----------------------------------------------------------------- whole checks
def _check_both(checker: rc.ReachabilityChecker, x: FloatArray, proposal: Any) -> None:
    with np.errstate(all="ignore"):
        with former_code():
            want = checker.check(x, proposal)
            want_k = None if want.certificate is None else check_proposal(
                want.certificate, checker.problem, x, proposal.commands)
        got = checker.check(x, proposal)
        got_k = None if got.certificate is None else check_proposal(got.certificate, checker.problem, x, proposal.commands)
    _same_result(got, want)
    assert (got_k is None) == (want_k is None)
    if want_k is not None:
        assert got_k is not None
        assert (got_k.verdict, got_k.reason) == (want_k.verdict, want_k.reason)
        _same_bits(np.float64(got_k.min_margin), np.float64(want_k.min_margin))


@pytest.mark.parametrize("kind", rc.GRID_KINDS)
@pytest.mark.parametrize("K", [12, 48])
@pytest.mark.parametrize("N", [7, 14, 28, 56])
def test_benchmark_scenes_have_the_former_results(N, K, kind):
    """The benchmark's grid scenes (pruned: the sweep runs above 8192 pair-steps):
    the former results and kernel re-checks."""
    checker, x, proposal = rc.grid_scene(N, K, kind)
    _check_both(checker, x, proposal)


@pytest.mark.parametrize("case", ["A", "B"])
@pytest.mark.parametrize("K", [12, 48])
@pytest.mark.parametrize(("N", "radius"), [(7, 4.0), (7, 3.337), (14, 8.0), (28, 16.0), (56, 30.0)])
def test_robot_scenes_have_the_former_results(N, radius, K, case):
    """The paper's robot scene, scaled (its close call at 3.337 included)."""
    checker, x, proposal = rc.robot_scene(case, N, K, radius=radius)
    _check_both(checker, x, proposal)


@settings(max_examples=60, deadline=None)
@given(st.data(), SEEDS, st.sampled_from([7, 14, 28]), st.sampled_from([12, 48]), st.sampled_from(rc.GRID_KINDS),
       st.sampled_from([0, 8192]))
def test_perturbed_scenes_have_the_former_results(data, seed, N, K, kind, prune_above):
    """Grid scenes with other spacings, spreads and perturbed states, pruned always
    (``prune_above`` 0) or by the default rule."""
    rng = np.random.default_rng(seed)
    checker, x, proposal = rc.grid_scene(
        N, K, kind, spacing=float(rng.uniform(1.6, 3.2)), spread=float(rng.choice([0.0, 0.05, 0.1])))
    if prune_above == 0:
        spec = checker.spec
        checker = rc.ReachabilityChecker(
            spec.system, spec.initial, spec.disturbance, d_min=spec.d_min, v_max=spec.v_max, a_max=spec.a_max,
            persistent_disturbance=spec.persistent_disturbance, prune_above=0,
        )
    x = x + rng.normal(size=x.shape) * float(rng.choice([0.0, 0.02, 0.3]))
    _check_both(checker, x, proposal)


def test_plans_still_pickle_and_copy():
    """The scratch memory stays out of a plan's pickled or copied state; the copy
    gets its own and projects to the same bits."""
    checker, x, proposal = rc.grid_scene(14, 12, "safe")
    checker.check(x, proposal)
    plan = checker.spec.plan(12)
    ia, ja = checker.spec.pairs
    W = np.random.default_rng(3).normal(size=(ia.size, 2))
    want = plan.propagate(x, proposal.commands).min_projection_at(12, ia, ja, W, ((0, 1), (2, 3)))
    for other in (pickle.loads(pickle.dumps(plan)), copy.deepcopy(plan), copy.deepcopy(checker.spec).plan(12)):
        assert other._scratch is not plan._scratch
        _same_bits(other.propagate(x, proposal.commands).min_projection_at(12, ia, ja, W, ((0, 1), (2, 3))), want)


@settings(max_examples=60, deadline=None)
@given(st.data(), SEEDS, st.permutations([((0, 1), False), ((0, 1), True), ((1, 0), False), ((1, 0), True)]))
def test_prune_pairs_reuses_boxes_per_coordinates(data, seed, calls):
    """The sequence's shared boxes: any order of sample and segment pruning, on either
    coordinate order, gives what a fresh sequence gives for that call alone."""
    rng = np.random.default_rng(seed)
    checker, x, proposal = _scene(data.draw, rng)
    plan = checker.spec.plan(proposal.commands.shape[0])
    seq = plan.propagate(x, proposal.commands)
    for dims, segments in calls:
        thr = float(rng.choice([0.5, 1.7, 3.0]))
        with np.errstate(all="ignore"):
            got = seq.prune_pairs(dims, thr, segments=segments, method="sweep")
            fresh = plan.propagate(x, proposal.commands)
            lo, hi = fresh.position_boxes(dims)
            alw = fresh.pruning_allowance(dims)
            if segments:
                lo, hi, alw = np.minimum(lo[:-1], lo[1:]), np.maximum(hi[:-1], hi[1:]), np.maximum(alw[:-1], alw[1:])
            want = _old_box_candidates(lo, hi, thr + alw, "sweep")
        _same_candidates(got, want)
