"""Box pruning of the reachability check's pairwise stage (issue 16, "Reach at scale").

The pruned check must give the same verdict and the same first violation as the
unpruned one (every pair and step through the tiers) on random scenes, including
pairs placed at the pruning threshold on purpose; the sweep must return exactly the
candidates of the brute force; a pruned pair must be separated (its boxes contain
every sampled execution); NaN never prunes.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from bbverify import CommandSequence, Verdict
from bbverify.errors import InvalidArgument
from bbverify.kernel import check_proposal
from bbverify.reachability_checker import ReachabilityChecker, grid_scene, robot_scene
from reach import BlockLinearSystem
from reach.reachability import PRUNE_SLACK, BlockReachPlan, BlockReachSequence
from tests.reach._scenes import D_MIN, disc_checker

SEEDS = st.integers(0, 2**32 - 1)
#: Relative offsets of the adversarial pair's box gap from the pruning threshold:
#: below, at, and just past the rounding allowance and the relative slack.
NEAR = [-1e-6, -1e-12, 0.0, 1e-15, 1e-12, 1e-9, 0.5 * PRUNE_SLACK, 2 * PRUNE_SLACK, 1e-3]


def _checker(N, r_pos, r_vel, w, prune, separation="continuous"):
    return disc_checker(N, r_pos, r_vel, w, separation=separation, prune=prune, prune_above=0)


def _seq(checker, x, U):
    spec = checker.spec
    return spec.plan(U.shape[0]).propagate(x, U)


def _place_near_threshold(checker, X, U, rel, axis):
    """Move agent 1 so that its smallest box gap to agent 0 along ``axis`` (over the
    steps and the segments between them) is ``threshold * (1 + rel)``; agent 1 moves
    with agent 0, so the pair is at the threshold where it is closest."""
    X = X.copy()
    # Agent 1 drifts away along the axis faster than the velocity uncertainty can
    # close the gap, so that a divergence certificate can exist.
    spec = checker.spec
    v_unc = np.abs(spec.initial.generators[2:]).sum(axis=1).max()
    if spec.disturbance is not None:
        v_unc += U.shape[0] * np.abs(spec.disturbance.generators[2:]).sum(axis=1).max()
    X[1, 2:] = X[0, 2:]
    X[1, 2 + axis] += 2.2 * v_unc + 0.05
    U = U.copy()
    U[:, 2:4] = U[:, 0:2]
    X[1, :2] = X[0, :2]
    X[1, axis] += 3.0 * D_MIN
    other = 1 - axis
    X[1, other] = X[0, other]
    target = D_MIN * (1.0 + rel)
    for _ in range(3):  # the box widths depend on the centres only through the margin
        lo, hi = _seq(checker, X.reshape(-1), U).position_boxes((0, 1))
        lo1, hi0 = lo[:, 1, axis], hi[:, 0, axis]
        gap = (lo1 - hi0).min()
        if checker.spec.separation == "continuous":
            gap = min(gap, (np.minimum(lo1[:-1], lo1[1:]) - np.maximum(hi0[:-1], hi0[1:])).min())
        X[1, axis] += target - gap
    return X, U


@st.composite
def scenes(draw):
    N = draw(st.integers(2, 12))
    K = draw(st.integers(1, 6))
    r_pos = draw(st.floats(1e-3, 0.3))
    r_vel = draw(st.floats(1e-3, 0.3))
    w = draw(st.sampled_from([0.0, 0.0, 0.01, 0.05]))
    separation = draw(st.sampled_from(["continuous", "continuous", "samples"]))
    rng = np.random.default_rng(draw(SEEDS))
    spread = draw(st.floats(0.5, 8.0)) * np.sqrt(N)
    X = np.zeros((N, 4))
    X[:, :2] = rng.uniform(-spread, spread, size=(N, 2))
    if draw(st.booleans()):  # ties in x: the sweep's sort must not matter
        X[:, 0] = np.round(X[:, 0])
    X[:, 2:] = rng.uniform(-1.0, 1.0, size=(N, 2)) * draw(st.sampled_from([0.0, 0.3, 1.0]))
    if draw(st.booleans()):  # diverging, so that terminal certificates exist
        X[:, 2:] += 0.6 * X[:, :2] / (np.hypot(*X[:, :2].T)[:, None] + 1e-9)
    U = rng.uniform(-1.0, 1.0, size=(K, N, 2)) * draw(st.sampled_from([0.0, 0.1, 0.3, 1.0]))
    U[-1] = 0.0
    U = U.reshape(K, 2 * N)
    near = draw(st.one_of(st.none(), st.sampled_from(NEAR)))
    pruned = _checker(N, r_pos, r_vel, w, True, separation)
    full = _checker(N, r_pos, r_vel, w, False, separation)
    if near is not None:
        X, U = _place_near_threshold(pruned, X, U, near, draw(st.integers(0, 1)))
    return pruned, full, X.reshape(-1), CommandSequence(U)


def _report(result):
    ce = result.counterexample
    where = None if ce is None else (ce.step, ce.constraint, ce.margin, np.asarray(ce.state).tobytes())
    return result.verdict, result.reason, where


def _assert_sampled_executions_separated(checker, x, U, margin, n=20, seed=0):
    """Try to break a pruned SAFE verdict: executions from vertices of the initial set
    with extreme disturbances stay more than d_min + margin apart at every sample and,
    if checked, between samples."""
    spec = checker.spec
    N = spec.system.n_agents
    A, B = spec.system.dense()
    G0 = spec.initial.generators
    W = spec.disturbance
    ia, ja = spec.pairs
    rng = np.random.default_rng(seed)
    X = np.asarray(x).reshape(N, 4)
    for _ in range(n):
        xs = (X + (G0 @ rng.choice([-1.0, 1.0], size=(G0.shape[1], N))).T).reshape(-1)
        traj = [xs]
        for k in range(U.shape[0]):
            w = 0.0 if W is None else (W.center[None] + (W.generators @ rng.choice(
                [-1.0, 1.0], size=(W.n_generators, N))).T).reshape(-1)
            traj.append(A @ traj[-1] + B @ U[k] + w)
        P = np.array(traj).reshape(len(traj), N, 4)[:, :, :2]
        ts = np.linspace(0.0, 1.0, 6) if spec.separation == "continuous" else [0.0]
        for t in ts:
            Q = P if t == 0.0 else (1 - t) * P[:-1] + t * P[1:]
            d = np.hypot(*(Q[:, ia] - Q[:, ja]).transpose(2, 0, 1))
            # The sampled states are off by a few ulps per step (4-term sums, K <= 6
            # steps): 2**-40 of the coordinates' magnitude is far above that.
            slack = 2.0**-40 * (1.0 + float(np.abs(P).max()))
            assert d.min() - spec.d_min >= margin - slack


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(scenes())
def test_pruned_and_unpruned_give_the_same_verdict_and_first_violation(scene):
    pruned, full, x, proposal = scene
    a = pruned.check(x, proposal)
    b = full.check(x, proposal)
    event(a.verdict.name)
    if a.verdict is Verdict.SAFE:
        assert b.verdict is Verdict.SAFE
        # Both certificates re-check in the (pruning) kernel; margins are sound
        # lower bounds, the pruned one from the boxes where they decided.
        for r in (a, b):
            assert check_proposal(r.certificate, pruned.problem, x, proposal.commands).is_safe
        assert a.min_margin > 0.0
        _assert_sampled_executions_separated(pruned, x, proposal.commands, a.min_margin)
    else:
        assert _report(a) == _report(b)


@pytest.mark.parametrize("rel", NEAR)
@pytest.mark.parametrize("axis", [0, 1])
@pytest.mark.parametrize("w", [0.0, 0.02])
def test_pairs_at_the_threshold_get_the_same_verdict(rel, axis, w):
    """Deterministic sweep over the adversarial offsets (hypothesis draws them too)."""
    rng = np.random.default_rng(7)
    N, K = 5, 4
    X = np.zeros((N, 4))
    X[:, :2] = rng.uniform(-6, 6, size=(N, 2))
    X[2:, :2] += 20.0
    U = np.zeros((K, 2 * N))
    pruned = _checker(N, 0.05, 0.05, w, True)
    full = _checker(N, 0.05, 0.05, w, False)
    X, U = _place_near_threshold(pruned, X, U, rel, axis)
    proposal = CommandSequence(U)
    a, b = pruned.check(X.reshape(-1), proposal), full.check(X.reshape(-1), proposal)
    assert _report(a) == _report(b) or (a.verdict is b.verdict is Verdict.SAFE)
    if rel < 0:  # the boxes touch: the pair must go through the tiers somewhere
        seq = _seq(pruned, X.reshape(-1), U)
        cand = seq.prune_pairs((0, 1), D_MIN)
        scand = seq.prune_pairs((0, 1), D_MIN, segments=True)
        assert (cand.pairs == 0).any() or (scand.pairs == 0).any()


@settings(max_examples=80, deadline=None)
@given(st.integers(2, 40), st.integers(1, 10), SEEDS, st.floats(0.3, 10.0), st.booleans(), st.booleans())
def test_sweep_returns_exactly_the_brute_force_candidates(N, K, seed, spread, ties, segments):
    rng = np.random.default_rng(seed)
    checker = _checker(N, 0.1, 0.1, 0.01, True)
    X = np.zeros((N, 4))
    X[:, :2] = rng.uniform(-spread, spread, size=(N, 2))
    if ties:
        X[:, 0] = np.round(X[:, 0] / 2.0) * 2.0
    X[:, 2:] = rng.uniform(-1, 1, size=(N, 2))
    seq = _seq(checker, X.reshape(-1), rng.uniform(-1, 1, size=(K, 2 * N)))
    thr = float(rng.uniform(0.1, 3.0))
    sweep = seq.prune_pairs((0, 1), thr, segments=segments, method="sweep")
    brute = seq.prune_pairs((0, 1), thr, segments=segments, method="all")
    auto = seq.prune_pairs((0, 1), thr, segments=segments)
    for name in ("rows", "pairs", "ia", "ja"):
        assert np.array_equal(getattr(sweep, name), getattr(brute, name)), name
        assert np.array_equal(getattr(auto, name), getattr(brute, name)), name
    # The sweep's floor is a lower bound of every pruned pair's box gap (the brute
    # force's floor is their minimum).
    assert (sweep.floor <= brute.floor).all()
    assert (sweep.floor > thr).all()


@settings(max_examples=40, deadline=None)
@given(st.integers(2, 10), st.integers(1, 6), SEEDS, st.sampled_from([0.0, 0.02]))
def test_pruned_pairs_are_separated_for_every_sampled_execution(N, K, seed, w):
    """Soundness: the boxes contain every sampled execution's positions at the samples
    and on the segments between them, so a pruned pair is never within d_min."""
    rng = np.random.default_rng(seed)
    checker = _checker(N, 0.2, 0.2, w, True)
    spec = checker.spec
    X = np.zeros((N, 4))
    X[:, :2] = rng.uniform(-4, 4, size=(N, 2))
    X[:, 2:] = rng.uniform(-1, 1, size=(N, 2))
    U = rng.uniform(-1, 1, size=(K, 2 * N))
    x = X.reshape(-1)
    seq = _seq(checker, x, U)
    lo, hi = seq.position_boxes((0, 1))
    cand = seq.prune_pairs((0, 1), D_MIN)
    scand = seq.prune_pairs((0, 1), D_MIN, segments=True)
    ia, ja = spec.pairs
    P = ia.size
    is_cand = np.zeros((K + 1, P), bool)
    is_cand[cand.rows, cand.pairs] = True
    is_scand = np.zeros((K, P), bool)
    is_scand[scand.rows, scand.pairs] = True
    A, B = spec.system.dense()
    G0 = spec.initial.generators
    for _ in range(25):
        x0 = (X + (G0 @ rng.choice([-1.0, 1.0], size=(G0.shape[1], N))).T).reshape(-1)
        traj = [x0]
        for k in range(K):
            dist = np.zeros(4 * N) if w == 0 else rng.uniform(-w, w, size=4 * N)
            traj.append(A @ traj[-1] + B @ U[k] + dist)
        Pk = np.array(traj).reshape(K + 1, N, 4)[:, :, :2]
        assert (Pk >= lo).all()
        assert (Pk <= hi).all()
        d = np.hypot(*(Pk[:, ia] - Pk[:, ja]).transpose(2, 0, 1))
        assert (d[~is_cand] > D_MIN).all()
        for t in np.linspace(0.0, 1.0, 5):
            Q = (1 - t) * Pk[:-1] + t * Pk[1:]
            dq = np.hypot(*(Q[:, ia] - Q[:, ja]).transpose(2, 0, 1))
            assert (dq[~is_scand] > D_MIN).all()


def test_pruned_pairs_pass_the_exact_tier():
    """Every pruned (step, pair) of a crowded scene has an exact distance bound above d_min."""
    checker, x, proposal = robot_scene("B", 28, 12)
    seq = _seq(checker, x, proposal.commands)
    spec = checker.spec
    cand = seq.prune_pairs(spec.position_dims, spec.d_min)
    ia, ja = spec.pairs
    K1, P = seq.horizon + 1, ia.size
    mask = np.ones((K1, P), bool)
    mask[cand.rows, cand.pairs] = False
    ks, ps = np.nonzero(mask)
    assert ks.size > 0
    assert cand.rows.size > 0
    exact = seq.exact_pair_distance(ks, ia[ps], ja[ps], spec.position_dims)
    assert (exact > spec.d_min).all()


def test_nan_boxes_prune_nothing(monkeypatch):
    checker, x, proposal = grid_scene(9, 3)
    seq = _seq(checker, x, proposal.commands)
    assert seq.prune_pairs((0, 1), 1.7).rows.size == 0  # the grid scene prunes every pair
    shape = (4, 9, 2)
    monkeypatch.setattr(BlockReachSequence, "position_boxes",
                        lambda self, dims: (np.full(shape, np.nan), np.full(shape, np.nan)))
    seq = _seq(checker, x, proposal.commands)  # a fresh sequence: prune_pairs keeps its boxes
    for method in ("sweep", "all"):
        assert seq.prune_pairs((0, 1), 1.7, method=method).rows.size == 4 * 36
    monkeypatch.undo()
    monkeypatch.setattr(BlockReachSequence, "pruning_allowance", lambda self, dims: np.full(4, np.nan))
    seq = _seq(checker, x, proposal.commands)
    for method in ("sweep", "all"):
        assert seq.prune_pairs((0, 1), 1.7, method=method).rows.size == 4 * 36


def test_per_agent_generators_prune_like_the_brute_force():
    """Per-agent initial generator shapes (N0 = N): boxes and tiers per agent."""
    rng = np.random.default_rng(3)
    N, K = 12, 5
    system = BlockLinearSystem.double_integrator(0.3, N)
    G = rng.uniform(-0.2, 0.2, size=(N, 4, 3))
    plan = BlockReachPlan(system, K, G)
    X = np.hstack([rng.uniform(-5, 5, size=(N, 2)), rng.uniform(-1, 1, size=(N, 2))])
    seq = plan.propagate(X.reshape(-1), rng.uniform(-1, 1, size=(K, 2 * N)))
    for segments in (False, True):
        a = seq.prune_pairs((0, 1), 1.0, segments=segments, method="sweep")
        b = seq.prune_pairs((0, 1), 1.0, segments=segments, method="all")
        assert np.array_equal(a.rows, b.rows)
        assert np.array_equal(a.pairs, b.pairs)
    ia, ja = np.triu_indices(N, 1)
    lower, method, _ = seq.separation_lower_bounds(ia, ja, (0, 1), 1.0)
    cand = seq.prune_pairs((0, 1), 1.0)
    lo_c, m_c, _, _ = seq.separation_bounds_at(cand.rows, cand.ia, cand.ja, (0, 1), 1.0)
    assert np.array_equal(lo_c, lower[cand.rows, cand.pairs])
    assert np.array_equal(m_c, method[cand.rows, cand.pairs])
    slow, _ = seq.segment_separation_lower_bounds(ia, ja, (0, 1), 1.0)
    sc = seq.prune_pairs((0, 1), 1.0, segments=True)
    s_c, _, _ = seq.segment_bounds_at(sc.rows, sc.ia, sc.ja, (0, 1), 1.0)
    assert np.array_equal(s_c, slow[sc.rows, sc.pairs])


def test_first_violation_stops_the_exact_tier_early(monkeypatch):
    """The counterexample path evaluates far fewer exact distances than the full check
    (work counted, not timed), and reports the same violation."""
    sizes = []
    original = BlockReachSequence.exact_pair_distance

    def counting(self, steps, ia, ja, dims):
        sizes.append(len(steps))
        return original(self, steps, ia, ja, dims)

    monkeypatch.setattr(BlockReachSequence, "exact_pair_distance", counting)
    checker, x, proposal = robot_scene("B", 28, 12)
    pruned = checker.check(x, proposal)
    n_pruned = sum(sizes)
    sizes.clear()
    checker.prune = False
    full = checker.check(x, proposal)
    n_full = sum(sizes)
    assert pruned.verdict is Verdict.UNSAFE
    assert _report(pruned) == _report(full)
    assert n_pruned * 10 <= n_full


@pytest.mark.parametrize(("kind", "verdict"), [("safe", Verdict.SAFE), ("unsafe", Verdict.UNSAFE),
                                               ("unknown", Verdict.UNKNOWN)])
@pytest.mark.parametrize(("N", "K"), [(7, 12), (14, 48)])
def test_grid_scene_verdicts_and_kernel(kind, verdict, N, K):
    checker, x, proposal = grid_scene(N, K, kind)
    result = checker.check(x, proposal)
    assert result.verdict is verdict, result.reason
    assert checker.spec.prunes(K) == (N * (N - 1) // 2 * (K + 1) > 8192)
    checker.prune = False
    assert _report(checker.check(x, proposal))[:2] == _report(result)[:2] or verdict is Verdict.SAFE
    if verdict is Verdict.SAFE:
        assert check_proposal(result.certificate, checker.problem, x, proposal.commands).is_safe
    if verdict is Verdict.UNSAFE:
        assert "step 7" in result.reason
        assert result.counterexample is not None


@pytest.mark.parametrize(("args", "match"), [
    ((1,), "n_agents"), ((7, 0), "horizon"), ((7, 12, "maybe"), "kind"), ((True,), "n_agents"),
])
def test_grid_scene_rejects_bad_input(args, match):
    with pytest.raises(InvalidArgument, match=match):
        grid_scene(*args)


def test_small_scenes_skip_the_boxes_large_ones_prune(monkeypatch):
    """Below ``prune_above`` neither the checker nor the kernel computes boxes."""
    calls = []
    original = BlockReachSequence.position_boxes

    def spy(self, dims):
        calls.append(self.n_agents)
        return original(self, dims)

    monkeypatch.setattr(BlockReachSequence, "position_boxes", spy)
    for N, K, pruned in ((7, 12, False), (56, 12, True)):
        checker, x, proposal = grid_scene(N, K)
        calls.clear()
        result = checker.check(x, proposal)
        assert bool(calls) is pruned
        calls.clear()
        assert check_proposal(result.certificate, checker.problem, x, proposal.commands).is_safe
        assert bool(calls) is pruned


def test_bad_prune_arguments():
    checker, x, proposal = grid_scene(4, 2)
    seq = _seq(checker, x, proposal.commands)
    with pytest.raises(InvalidArgument, match="method"):
        seq.prune_pairs((0, 1), 1.0, method="grid")
    spec = checker.spec
    with pytest.raises(InvalidArgument, match="prune"):
        ReachabilityChecker(spec.system, spec.initial, d_min=1.0, v_max=2.0, a_max=1.0, prune="yes")
    for bad in (-1, 2.5, True, None):
        with pytest.raises(InvalidArgument, match="prune_above"):
            ReachabilityChecker(spec.system, spec.initial, d_min=1.0, v_max=2.0, a_max=1.0, prune_above=bad)
