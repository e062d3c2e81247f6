"""Fast paths of the reach check's fixed costs (issue 16, "Reach at scale").

Each fast path must give what the general path gives:

* the 2-D geometry on coordinate arrays: bit for bit the vertices, distances, closest
  edges and closest-point coefficients of a plain reference (the library's former
  (B, 2, m) implementation, restated here), including zero, parallel and degenerate
  generators, points at the centre, on the boundary and inside, and extreme scales;
* the counterexample witness that reuses the exact tier's vertices: the same
  coefficients as a fresh computation, so the same replayed counterexample;
* the kernel's full-grid path of the tier-0 bounds: the same bits as the gather path;
* the terminal search restricted to the pairs whose first guess failed: the same
  verdict, reason and margin as searching every pair;
* the pairs-contiguous terminal bound: within the arithmetic's tolerance of a per-pair
  reference, and never above the exact minimum (``Fraction``) over the sets.
"""

from __future__ import annotations

from fractions import Fraction

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from bbverify import CommandSequence, Verdict
from bbverify.kernel import check_proposal
from bbverify.kernel.reach_certificate import terminal_lower_bounds
from bbverify.reachability_checker import grid_scene, robot_scene
from reach import BlockLinearSystem, Box, Polygon, geometry2d
from reach.reachability import BlockReachPlan, BlockReachSequence
from tests.reach._scenes import D_MIN, disc_checker
from tests.reach.test_reach_small_batch import zonotope_batches

SEEDS = st.integers(0, 2**32 - 1)


# ----------------------------------------------------------------- reference geometry
def _ref_vertices(c, G):
    gx, gy = G[:, 0, :], G[:, 1, :]
    flip = (gy < 0.0) | ((gy == 0.0) & (gx < 0.0))
    sign = np.where(flip, -1.0, 1.0)
    H = G * sign[:, None, :]
    order = np.argsort(np.arctan2(H[:, 1, :], H[:, 0, :]), axis=1, kind="stable")
    Hs = np.take_along_axis(H, order[:, None, :], axis=2)
    B = Hs.shape[0]
    start = c - Hs.sum(axis=2)
    steps = 2.0 * np.cumsum(Hs, axis=2)
    lower = start[:, :, None] + np.concatenate([np.zeros((B, 2, 1)), steps[:, :, :-1]], axis=2)
    top = start + steps[:, :, -1]
    upper = top[:, :, None] - np.concatenate([np.zeros((B, 2, 1)), steps[:, :, :-1]], axis=2)
    return np.transpose(np.concatenate([lower, upper], axis=2), (0, 2, 1)), sign, order


def _ref_distance(V, q):
    E = np.roll(V, -1, axis=1) - V
    W = q[:, None, :] - V
    _, ex = np.frexp(np.maximum(np.abs(W).max(axis=(1, 2)), np.abs(E).max(axis=(1, 2))))
    sc = np.ldexp(1.0, -np.clip(ex, -1020, 1020))[:, None, None]
    E, W = E * sc, W * sc
    cross = E[..., 0] * W[..., 1] - E[..., 1] * W[..., 0]
    in_box = np.all((V.min(axis=1) <= q) & (q <= V.max(axis=1)), axis=1)
    inside = np.all(cross >= 0.0, axis=1) & in_box
    den = (E * E).sum(axis=2)
    num = (W * E).sum(axis=2)
    with np.errstate(divide="ignore", invalid="ignore"):
        s = np.where(den > 0.0, np.clip(num / np.where(den > 0.0, den, 1.0), 0.0, 1.0), 0.0)
    D = W - s[..., None] * E
    d = np.hypot(D[..., 0], D[..., 1])
    edge = np.argmin(d, axis=1)
    idx = np.arange(V.shape[0])
    return (np.where(inside, 0.0, d[idx, edge] / sc[:, 0, 0]), np.where(inside, -1, edge),
            np.where(inside, 0.0, s[idx, edge]))


def _ref_edge(t, s, m):
    a = np.empty(m)
    if t < m:
        a[:t], a[t:] = 1.0, -1.0
        a[t] = -1.0 + 2.0 * s
    else:
        u = t - m
        a[:u], a[u:] = -1.0, 1.0
        a[u] = 1.0 - 2.0 * s
    return a


def _ref_coefficients(c, G, q):
    """The former scalar loop over the edges (ray exit for a point inside)."""
    V, sign, order = _ref_vertices(c, G)
    B, m = sign.shape
    _, edge, s = _ref_distance(V, q)
    out = np.empty((B, m))
    for b in range(B):
        if edge[b] >= 0:
            out[b] = _ref_edge(int(edge[b]), float(s[b]), m)
            continue
        d = q[b] - c[b]
        if float(np.hypot(d[0], d[1])) == 0.0:
            out[b] = 0.0
            continue
        Vb = V[b]
        E = np.roll(Vb, -1, axis=0) - Vb
        best_key, best_t, best_s, best_mu = (np.inf, np.inf), -1, 0.0, 1.0
        with np.errstate(all="ignore"):
            for t in range(2 * m):
                den = d[1] * E[t, 0] - d[0] * E[t, 1]
                if den == 0.0:
                    continue
                r = Vb[t] - c[b]
                mu = (r[1] * E[t, 0] - r[0] * E[t, 1]) / den
                st_ = (d[0] * r[1] - d[1] * r[0]) / den
                if not mu > 0.0:
                    continue
                key = (max(-st_, st_ - 1.0, 0.0), mu)
                if key < best_key:
                    best_key, best_t, best_s, best_mu = key, t, min(max(st_, 0.0), 1.0), mu
            if best_t < 0:
                W = q[b] - Vb
                den = (E * E).sum(axis=1)
                st_all = np.clip((W * E).sum(axis=1) / np.where(den > 0.0, den, 1.0), 0.0, 1.0)
                t = int(np.argmin(np.hypot(*(W - st_all[:, None] * E).T)))
                out[b] = _ref_edge(t, float(st_all[t]), m)
                continue
        out[b] = _ref_edge(best_t, best_s, m) / max(best_mu, 1.0)
    coef = np.empty((B, m))
    np.put_along_axis(coef, order, out, axis=1)
    return np.clip(coef * sign, -1.0, 1.0)


@settings(max_examples=400, deadline=None)
@given(zonotope_batches())
def test_geometry_on_coordinate_arrays_is_bit_identical(batch):
    c, G, q = batch
    V_ref, _, _ = _ref_vertices(c, G)
    V = geometry2d.zonotope_vertices(c, G)
    np.testing.assert_array_equal(V + 0.0, V_ref + 0.0)  # + 0.0: -0.0 and 0.0 alike
    for got, want in zip(geometry2d.point_polygon_distance(V_ref, q), _ref_distance(V_ref, q), strict=True):
        np.testing.assert_array_equal(got, want)
    # The zonotope path's inside test allows for the vertices' rounding: it may call
    # a point inside (distance 0) that the exact-vertex test calls outside, never the
    # reverse, and agrees bit for bit wherever both call it outside.
    ref_dist, ref_edge, _ = _ref_distance(V_ref, q)
    data = geometry2d.zonotope_distance_data(c, G, q)
    assert np.all((data.edge == ref_edge) | (data.edge == -1))
    same = data.edge == ref_edge
    np.testing.assert_array_equal(data.dist[same], ref_dist[same])
    np.testing.assert_array_equal(data.dist[~same], 0.0)
    with np.errstate(all="ignore"):
        want = _ref_coefficients(c, G, q)
    got = geometry2d.closest_point_coefficients(c, G, q)
    np.testing.assert_array_equal(got[same], want[same])


# ----------------------------------------------------------------- reach scenes
def _checker(N, r_pos, r_vel, w, separation="continuous", prune_above=8192):
    return disc_checker(N, r_pos, r_vel, w, separation=separation, prune_above=prune_above)


@st.composite
def scenes(draw):
    """Random scenes with close pairs on purpose (UNSAFE, UNKNOWN and SAFE alike)."""
    N = draw(st.integers(2, 9))
    K = draw(st.integers(1, 6))
    checker = _checker(N, draw(st.floats(1e-3, 0.3)), draw(st.floats(1e-3, 0.3)),
                       draw(st.sampled_from([0.0, 0.0, 0.01])),
                       draw(st.sampled_from(["continuous", "samples"])),
                       draw(st.sampled_from([8192, 0])))
    rng = np.random.default_rng(draw(SEEDS))
    spread = draw(st.floats(0.6, 4.0)) * np.sqrt(N)
    X = np.zeros((N, 4))
    X[:, :2] = rng.uniform(-spread, spread, size=(N, 2))
    X[:, 2:] = 0.5 * X[:, :2] / (np.hypot(*X[:, :2].T)[:, None] + 1e-9)
    X[:, 2:] += rng.uniform(-1.0, 1.0, size=(N, 2)) * draw(st.sampled_from([0.0, 0.2, 0.6]))
    if draw(st.booleans()):  # a pair right at d_min (exactly, or a hair either side)
        X[1, :2] = X[0, :2] + np.array([D_MIN * (1.0 + draw(st.sampled_from([-1e-3, 0.0, 1e-12, 0.3]))), 0.0])
    U = rng.uniform(-1.0, 1.0, size=(K, N, 2)) * draw(st.sampled_from([0.0, 0.3]))
    U[-1] = 0.0
    return checker, X.reshape(-1), CommandSequence(U.reshape(K, 2 * N))


def _report(result):
    ce = result.counterexample
    where = None if ce is None else (ce.step, ce.constraint, ce.margin, np.asarray(ce.state).tobytes())
    return result.verdict, result.reason, result.min_margin if result.is_safe else None, where


def _fresh_coefficients(self, k, i, j, dims):
    """The general path: the closest point computed afresh, no reuse."""
    c, G = self.pair_difference(np.array([k]), np.array([i]), np.array([j]), dims)
    return geometry2d.closest_point_coefficients(c, G, np.zeros((1, 2)))[0]


@settings(max_examples=120, deadline=None, suppress_health_check=[HealthCheck.too_slow,
                                                                  HealthCheck.function_scoped_fixture])
@given(scenes())
def test_witness_reuse_gives_the_same_result(monkeypatch, scene):
    checker, x, proposal = scene
    fast = _report(checker.check(x, proposal))
    with monkeypatch.context() as mp:
        mp.setattr(BlockReachSequence, "closest_point_coefficients_at", _fresh_coefficients)
        general = _report(checker.check(x, proposal))
    assert fast == general


@pytest.mark.parametrize("kind", ["unsafe", "unknown", "safe"])
def test_witness_reuse_on_the_grid_scenes(monkeypatch, kind):
    checker, x, proposal = grid_scene(7, 12, kind)
    fast = _report(checker.check(x, proposal))
    monkeypatch.setattr(BlockReachSequence, "closest_point_coefficients_at", _fresh_coefficients)
    assert _report(checker.check(x, proposal)) == fast
    assert fast[0] is {"unsafe": Verdict.UNSAFE, "unknown": Verdict.UNKNOWN, "safe": Verdict.SAFE}[kind]


def test_closest_point_coefficients_at_hits_and_misses():
    checker, x, proposal = grid_scene(7, 12, "unsafe")
    seq = checker.spec.plan(12).propagate(x, proposal.commands)
    ks = np.array([3, 7, 7])
    ia = np.array([0, 0, 2])
    ja = np.array([1, 1, 5])
    seq.exact_pair_distance(ks, ia, ja, (0, 1))
    for k, i, j in [(7, 0, 1), (7, 2, 5), (2, 0, 1), (7, 0, 3)]:  # two cached, two not
        np.testing.assert_array_equal(seq.closest_point_coefficients_at(k, i, j, (0, 1)),
                                      _fresh_coefficients(seq, k, i, j, (0, 1)))
    # Other coordinates never read the cached position data.
    np.testing.assert_array_equal(seq.closest_point_coefficients_at(7, 0, 1, (2, 3)),
                                  _fresh_coefficients(seq, 7, 0, 1, (2, 3)))
    # The cache holds copies: changing the caller's arrays afterwards changes nothing.
    ks[:] = 0
    np.testing.assert_array_equal(seq.closest_point_coefficients_at(7, 0, 1, (0, 1)),
                                  _fresh_coefficients(seq, 7, 0, 1, (0, 1)))


# ----------------------------------------------------------------- kernel grid path
@settings(max_examples=60, deadline=None)
@given(st.integers(2, 9), st.integers(1, 6), SEEDS, st.booleans(), st.sampled_from([0.0, 0.02]))
def test_tier0_grid_path_is_bit_identical(N, K, seed, per_agent, w):
    rng = np.random.default_rng(seed)
    system = BlockLinearSystem.double_integrator(0.3, N)
    G0 = rng.normal(size=(N, 4, 3)) * 0.1 if per_agent else rng.normal(size=(4, 3)) * 0.1
    W = None if w == 0 else Box(-w * np.ones(4), w * np.ones(4))
    seq = BlockReachPlan(system, K, G0, W).propagate(rng.normal(size=4 * N) * 3, rng.normal(size=(K, 2 * N)))
    for rows, fn in ((K + 1, seq.radius_separation_at), (K, seq.segment_radius_separation_at)):
        cand = seq.all_pairs(rows)
        assert seq._grid_pairs(cand.rows, cand.ia, cand.ja, rows) is not None
        copies = (np.array(cand.rows), np.array(cand.ia), np.array(cand.ja))
        assert seq._grid_pairs(*copies, rows) is None
        for dims in ((0, 1), (2, 3)):
            np.testing.assert_array_equal(fn(cand.rows, cand.ia, cand.ja, dims), fn(*copies, dims))


@pytest.mark.parametrize(("N", "K"), [(7, 12), (14, 48)])
def test_kernel_grid_path_gives_the_same_verdict_and_margin(monkeypatch, N, K):
    checker, x, proposal = grid_scene(N, K, "safe")
    result = checker.check(x, proposal)
    fast = check_proposal(result.certificate, checker.problem, x, proposal.commands)
    monkeypatch.setattr(BlockReachSequence, "_grid_pairs", lambda self, *a: None)
    general = check_proposal(result.certificate, checker.problem, x, proposal.commands)
    assert fast.verdict is general.verdict is Verdict.SAFE
    assert fast.min_margin == general.min_margin
    assert fast.reason == general.reason


# ----------------------------------------------------------------- terminal
def _terminal_all_pairs(checker, x, proposal):
    """The general path: every failing pair's direction from a search over all pairs,
    every pair's bound recomputed."""
    spec = checker.spec
    U = proposal.commands
    prefix = checker.check_prefix(x, U)
    if not isinstance(prefix, tuple):
        return None
    seq = prefix[0]
    W = checker._terminal_guess(seq)
    dp, dv = terminal_lower_bounds(seq, spec, W)
    bad = ~((dp > spec.d_min) & (dv >= 0.0))
    if bad.any():
        W[bad] = checker._terminal_directions(seq, np.arange(W.shape[0]))[bad]
        dp, dv = terminal_lower_bounds(seq, spec, W)
    return W, dp, dv


@settings(max_examples=120, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(scenes())
def test_terminal_search_on_failing_pairs_only_matches_all_pairs(scene):
    checker, x, proposal = scene
    result = checker.check(x, proposal)
    ref = _terminal_all_pairs(checker, x, proposal)
    if ref is None or ("terminal" not in result.reason and not result.is_safe):
        return  # the prefix decided: no terminal stage
    W, dp, dv = ref
    ok = (dp > checker.spec.d_min) & (dv >= 0.0)
    assert result.is_safe == bool(ok.all())
    if result.is_safe:
        np.testing.assert_array_equal(result.certificate.terminal_directions, W)
        again = check_proposal(result.certificate, checker.problem, x, proposal.commands)
        assert again.verdict is Verdict.SAFE
    else:
        p = int(np.argmax(~ok))
        ia, ja = checker.spec.pairs
        assert f"agents ({int(ia[p])}, {int(ja[p])})" in result.reason


def test_terminal_search_on_the_unknown_grid_scene():
    checker, x, proposal = grid_scene(14, 12, "unknown")
    result = checker.check(x, proposal)
    assert result.verdict is Verdict.UNKNOWN
    assert "agents (0, 1)" in result.reason
    _, dp, dv = _terminal_all_pairs(checker, x, proposal)
    assert not (dp[0] > checker.spec.d_min and dv[0] >= 0.0)


def _exact_min_projection(seq, k, i, j, w, dims_list):
    """min over Z(c_i - c_j, [G, -G]) of w . z in rationals, per coordinate group (the
    float data taken as exact; the rounding radius left out, which only raises it)."""
    gens = seq.plan.gens_cat[k]
    out = []
    for dims in dims_list:
        wq = [Fraction(float(v)) for v in w]
        val = sum(wq[t] * (Fraction(float(seq.centers_t[k, d, i])) - Fraction(float(seq.centers_t[k, d, j])))
                  for t, d in enumerate(dims))
        rad = sum(abs(sum(wq[t] * Fraction(float(gens[d, g])) for t, d in enumerate(dims)))
                  for g in range(gens.shape[1]))
        out.append(val - 2 * rad)
    return out


@settings(max_examples=40, deadline=None)
@given(st.integers(2, 6), st.integers(1, 5), SEEDS, st.sampled_from([1.0, 1e-8, 1e6]))
def test_terminal_bound_layout_is_sound_and_tight(N, K, seed, scale):
    rng = np.random.default_rng(seed)
    system = BlockLinearSystem.double_integrator(0.3, N)
    seq = BlockReachPlan(system, K, rng.normal(size=(4, 5)) * 0.1 * scale, None).propagate(
        rng.normal(size=4 * N) * 3 * scale, rng.normal(size=(K, 2 * N)) * scale)
    ia, ja = np.triu_indices(N, 1)
    W = rng.normal(size=(ia.size, 2))
    dims_list = ((0, 1), (2, 3))
    got = seq.min_projection_at(K, ia, ja, W, dims_list)
    steps = np.full(ia.size, K)
    for r, dims in enumerate(dims_list):
        general = seq.pair_min_projection(steps, ia, ja, W, dims)  # the general per-pair path
        # Both are the exact minimum over the same sets minus margins of the same order.
        tol = 4.0 * seq.margin[K] * np.maximum(np.abs(W).sum(axis=1), 1.0) + 1e-300
        assert np.all(np.abs(got[r] - general) <= tol + np.abs(general) * 1e-12)
    for p in range(ia.size):
        exact = _exact_min_projection(seq, K, ia[p], ja[p], W[p], dims_list)
        for r in range(2):
            assert Fraction(float(got[r, p])) <= exact[r]


def test_robot_scenes_unchanged_verdicts():
    """The paper's scenes: SAFE for both cases and the close call, UNSAFE just past it."""
    for case, radius, verdict in (("A", 4.0, Verdict.SAFE), ("B", 4.0, Verdict.SAFE),
                                  ("A", 3.338, Verdict.SAFE), ("A", 3.337, Verdict.UNSAFE)):
        checker, x, proposal = robot_scene(case, radius=radius)
        result = checker.check(x, proposal)
        assert result.verdict is verdict
        if result.is_safe:
            assert check_proposal(result.certificate, checker.problem, x, proposal.commands).is_safe


# ----------------------------------------------------------------- early exit
@settings(max_examples=80, deadline=None)
@given(st.integers(2, 12), st.integers(1, 8), SEEDS, st.sampled_from([0.0, 0.02]),
       st.sampled_from(["grid", "entries"]), st.integers(0, 10**6))
def test_early_exit_keeps_the_first_violation(N, K, seed, w, form, pick):
    """With ``first_failure`` the tiers stop at the first failing chunk: the same first
    failing entry and bound as the full evaluation, and without a failure the same
    arrays, also with the threshold set exactly at an entry's bound."""
    rng = np.random.default_rng(seed)
    system = BlockLinearSystem.double_integrator(0.3, N)
    W = None if w == 0 else Box(-w * np.ones(4), w * np.ones(4))
    G0 = Polygon.outer_regular([0, 0], 0.2, 8).to_zonotope().cartesian_product(
        Polygon.outer_regular([0, 0], 0.1, 8).to_zonotope())
    X = rng.uniform(-1.5, 1.5, size=(N, 4)) * np.array([np.sqrt(N), np.sqrt(N), 1.0, 1.0])
    seq = BlockReachPlan(system, K, G0, W).propagate(X.reshape(-1), rng.normal(size=(K, 2 * N)) * 0.3)
    ia, ja = (v.astype(np.intp) for v in np.triu_indices(N, 1))
    pos = (0, 1)
    full, _, _ = seq.separation_lower_bounds(ia, ja, pos, 0.0)
    flat = full.ravel()
    thr = float(np.sort(flat)[pick % flat.size])  # exactly at an entry's bound
    for threshold in (thr, 0.5 * thr, np.nextafter(thr, -np.inf)):
        if form == "grid":
            got = seq.separation_lower_bounds(ia, ja, pos, threshold, first_failure=True)[0].ravel()
            ref = seq.separation_lower_bounds(ia, ja, pos, threshold)[0].ravel()
            sgot = seq.segment_separation_lower_bounds(ia, ja, pos, threshold, first_failure=True)[0].ravel()
            sref = seq.segment_separation_lower_bounds(ia, ja, pos, threshold)[0].ravel()
        else:
            cand = seq.all_pairs(K + 1)
            ks, ci, cj = (np.array(v) for v in (cand.rows, cand.ia, cand.ja))  # the gather path
            got = seq.separation_bounds_at(ks, ci, cj, pos, threshold, first_failure=True)[0]
            ref = seq.separation_bounds_at(ks, ci, cj, pos, threshold)[0]
            sc = seq.all_pairs(K)
            sks, sci, scj = (np.array(v) for v in (sc.rows, sc.ia, sc.ja))
            sgot = seq.segment_bounds_at(sks, sci, scj, pos, threshold, first_failure=True)[0]
            sref = seq.segment_bounds_at(sks, sci, scj, pos, threshold)[0]
        for a, b in ((got, ref), (sgot, sref)):
            fa, fb = np.nonzero(~(a > threshold))[0], np.nonzero(~(b > threshold))[0]
            if fb.size == 0:
                assert fa.size == 0
                np.testing.assert_array_equal(a, b)
            else:
                assert fa[0] == fb[0]
                assert a[fa[0]] == b[fb[0]]
                np.testing.assert_array_equal(a[: fa[0]] > threshold, True)


# ----------------------------------------------------------------- folded tier 0
def _exact_segment_distance_sq(a, b):
    """Squared distance from the origin to the segment [a, b], in rationals."""
    a = [Fraction(float(v)) for v in a]
    e = [Fraction(float(b[0])) - a[0], Fraction(float(b[1])) - a[1]]
    ee = e[0] * e[0] + e[1] * e[1]
    t = Fraction(0) if ee == 0 else min(max(-(a[0] * e[0] + a[1] * e[1]) / ee, Fraction(0)), Fraction(1))
    q = (a[0] + t * e[0], a[1] + t * e[1])
    return q[0] * q[0] + q[1] * q[1]


COORD = st.one_of(
    st.floats(-1e3, 1e3, allow_nan=False),
    st.floats(-1e-150, 1e-150, allow_nan=False),
    st.floats(-1e150, 1e150, allow_nan=False),
    st.sampled_from([0.0, 1.0, -1.0, 1.7, 5e-324]),
)


@settings(max_examples=400, deadline=None)
@given(st.lists(st.tuples(COORD, COORD, COORD, COORD, st.floats(0.0, 1e3)), min_size=1, max_size=6))
def test_segment_tier0_is_a_lower_bound_of_the_stadium_distance(entries):
    """``_segment_tier0(a, b, r)`` never exceeds the exact distance from the origin to
    the points within ``r`` of the segment [a, b] (which contains conv(D_k ∪ D_{k+1}))."""
    from reach.reachability import _segment_tier0

    arr = np.array(entries, dtype=np.float64)
    with np.errstate(all="ignore"):
        out = _segment_tier0(arr[:, 0], arr[:, 1], arr[:, 2], arr[:, 3], arr[:, 4])
    for (ax, ay, bx, by, r), bound in zip(entries, out, strict=True):
        if not np.isfinite(bound) or bound <= 0.0:
            continue  # says nothing (or -inf on overflow)
        # bound > 0 claims dist(0, [a, b]) - r >= bound, i.e. (bound + r)^2 <= dist^2.
        lhs = Fraction(float(bound)) + Fraction(float(r))
        assert lhs * lhs <= _exact_segment_distance_sq((ax, ay), (bx, by))


# ----------------------------------------------------------------- pair differences
@settings(max_examples=60, deadline=None)
@given(st.integers(2, 7), st.integers(1, 6), SEEDS, st.booleans(), st.sampled_from([0.0, 0.02]),
       st.sampled_from([(0, 1), (2, 3), (1, 3), (3, 0), (0, 1, 2)]))
def test_pair_difference_written_in_place_is_bit_identical(N, K, seed, per_agent, w, dims):
    """The in-place pair difference equals the former concatenation
    ``[gi, gw, -gj, -gw, 2 diag(err)]`` (and centre difference) bit for bit."""
    rng = np.random.default_rng(seed)
    system = BlockLinearSystem.double_integrator(0.3, N)
    G0 = rng.normal(size=(N, 4, 3)) if per_agent else rng.normal(size=(4, 3))
    W = None if w == 0 else Box(-w * np.ones(4), w * np.ones(4))
    seq = BlockReachPlan(system, K, G0, W).propagate(rng.normal(size=4 * N), rng.normal(size=(K, 2 * N)))
    B = 7
    steps = rng.integers(0, K + 1, B)
    ia, ja = rng.integers(0, N, B), rng.integers(0, N, B)
    d = list(dims)
    g = (lambda i: np.zeros_like(i)) if seq.shared_generators else (lambda i: i)
    ref_c = seq.centers[steps, ia][:, d] - seq.centers[steps, ja][:, d]
    e = 2.0 * seq.err[steps][:, d]
    ref_G = np.concatenate([
        seq.gens0[steps, g(ia)][:, d, :], seq.gens_w[steps][:, d, :], -seq.gens0[steps, g(ja)][:, d, :],
        -seq.gens_w[steps][:, d, :], e[:, :, None] * np.eye(len(d))[None],
    ], axis=2)
    c, G = seq.pair_difference(steps, ia, ja, dims)
    np.testing.assert_array_equal(c, ref_c)
    np.testing.assert_array_equal(G, ref_G)


# ----------------------------------------------------------------- inside test
@settings(max_examples=300, deadline=None)
@given(SEEDS, st.integers(1, 8), st.sampled_from([1e-15, 1e-300, 2e-168, 0.0]),
       st.sampled_from([1.0, 10.0, 1e3, 1e-3]), st.booleans())
def test_points_of_the_zonotope_are_never_called_outside(seed, m, tiny, scale, axis):
    """Regression: a nearly degenerate edge (a tiny generator tied in angle with a
    large one, e.g. the rounding radius's diagonal columns beside a box's generators,
    or the closing edge) used to get a cross product of the wrong sign, and a point
    inside the zonotope got the distance to its nearest edge: an unsound lower bound.
    Every point ``c + G a`` (``|a| < 1``) must now be at computed distance 0 (or
    within the margin), and ``Zonotope.contains`` it."""
    from reach.sets import Zonotope

    rng = np.random.default_rng(seed)
    G = np.zeros((1, 2, m + 2))
    if axis:
        ax = rng.integers(0, 2, m)
        G[0, ax, np.arange(m)] = rng.uniform(0.01, 1, m) * rng.choice([-1, 1], m)
    else:
        G[0, :, :m] = rng.normal(size=(2, m))
    G[0, 0, m], G[0, 1, m + 1] = tiny, tiny
    G *= scale
    c = rng.normal(size=(1, 2)) * scale * rng.choice([1.0, 100.0])
    for _ in range(20):
        a = rng.uniform(-0.999, 0.999, size=m + 2)
        q = (c[0] + G[0] @ a)[None]
        data = geometry2d.zonotope_distance_data(c, G, q)
        assert data.dist[0] <= geometry2d.distance_margin(c, G, q)[0]
        assert Zonotope(c[0], G[0]).contains(q[0])


def test_contract_example_is_contained():
    """The example that exposed the wrong-sign edge (tests/contracts)."""
    from reach.sets import Zonotope

    Z = Zonotope(np.array([0.0, 1.00001]),
                 np.array([[0.0, 1.0, 0.0, 1.0, 1.0], [1.0, 1.0, 2.3449251044860072e-168, 1.0, 1.0]]))
    x = np.array([-0.8449168733699428, -0.03580319372688634])
    assert Z.contains(x)
    assert Z.distance(x) == 0.0
