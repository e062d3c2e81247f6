"""Continuous-time separation over zonotope reach sets (issue #14, class 4).

One execution's positions move on the segment from step k to step k+1, so the pair's
relative position lies in ``conv(D_k ∪ D_{k+1})``. These tests replay random
executions from the sets (initial states, vertices included, and disturbances),
sample every segment densely, and check that nothing comes below the bounds.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from bbverify import CommandSequence, Verdict, kernel
from bbverify.errors import MalformedCertificate
from bbverify.reachability_checker import ReachabilityChecker
from reach import geometry2d
from reach.reachability import BlockLinearSystem
from reach.sets import Box

DT = 0.3


def scene(n, rng, *, sensor=0.1, dist=0.0, separation="continuous", K=4):
    system = BlockLinearSystem.double_integrator(DT, n)
    initial = Box(-sensor * np.ones(4), sensor * np.ones(4))
    disturbance = Box(-dist * np.ones(4), dist * np.ones(4)) if dist > 0 else None
    checker = ReachabilityChecker(system, initial, disturbance, d_min=1.0, v_max=10.0, a_max=5.0,
                                  persistent_disturbance=False, separation=separation)
    x = np.concatenate([rng.uniform(-3, 3, (n, 2)), rng.uniform(-3, 3, (n, 2))], axis=1).reshape(-1)
    U = rng.uniform(-2, 2, (K, 2 * n))
    return checker, x, U


def executions(checker, x, U, rng, count):
    """Random executions from the sets: (count, K+1, N, 2) positions."""
    spec = checker.spec
    N, K = spec.system.n_agents, U.shape[0]
    init = spec.initial
    out = np.empty((count, K + 1, N, 2))
    for r in range(count):
        # Half the draws at vertices of the coefficient cube (the extremes).
        coef = rng.uniform(-1, 1, (N, init.n_generators))
        if r % 2:
            coef = np.sign(coef)
        xs = x.reshape(N, 4) + init.center + coef @ init.generators.T
        states = [xs.reshape(-1)]
        for k in range(K):
            w = None
            if spec.disturbance is not None:
                cw = rng.uniform(-1, 1, (N, spec.disturbance.n_generators))
                if r % 2:
                    cw = np.sign(cw)
                w = (spec.disturbance.center + cw @ spec.disturbance.generators.T).reshape(-1)
            states.append(checker.problem.plant.step(states[-1], U[k], w))
        out[r] = np.array(states).reshape(K + 1, N, 4)[:, :, :2]
    return out


def dense_segment_minimum(traj, I, J, samples=201):
    """(K, P): min over s in [0, 1] of |r_k + s (r_{k+1} - r_k)| by dense sampling."""
    r = traj[:, I] - traj[:, J]  # (K+1, P, 2)
    s = np.linspace(0, 1, samples)[:, None, None, None]
    pts = r[None, :-1] + s * (r[None, 1:] - r[None, :-1])
    return np.hypot(pts[..., 0], pts[..., 1]).min(axis=0)


@given(st.integers(0, 2**32 - 1), st.sampled_from([2, 3]), st.booleans())
@settings(max_examples=25, deadline=None)
def test_segment_bounds_are_sound_under_replay(seed, n, with_disturbance):
    rng = np.random.default_rng(seed)
    checker, x, U = scene(n, rng, sensor=rng.uniform(0.01, 0.3), dist=0.05 if with_disturbance else 0.0)
    spec = checker.spec
    I, J = spec.pairs
    seq = spec.plan(U.shape[0]).propagate(x, U)
    lower, _dirs = seq.segment_separation_lower_bounds(I, J, spec.position_dims, threshold=np.inf)
    radius = seq.segment_radius_separation(I, J, spec.position_dims)
    # Arbitrary (random, unnormalised) directions are sound too.
    K, P = lower.shape
    ks, ps = np.meshgrid(np.arange(K), np.arange(P), indexing="ij")
    W = rng.normal(size=(K * P, 2)) * rng.uniform(0.01, 10, (K * P, 1))
    rand = seq.segment_direction_bound(ks.ravel(), I[ps.ravel()], J[ps.ravel()], W, spec.position_dims).reshape(K, P)
    for traj in executions(checker, x, U, rng, 30):
        true = dense_segment_minimum(traj, I, J)
        assert np.all(lower <= true + 1e-12)
        assert np.all(radius <= true + 1e-12)
        assert np.all(rand <= true + 1e-12)
    assert np.all(lower >= radius)


def hull(points):
    """Convex hull, counter-clockwise (Andrew's monotone chain)."""
    pts = sorted(map(tuple, points))

    def cross(o, a, b):
        return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])

    lower, upper = [], []
    for p in pts:
        while len(lower) >= 2 and cross(lower[-2], lower[-1], p) <= 0:
            lower.pop()
        lower.append(p)
    for p in reversed(pts):
        while len(upper) >= 2 and cross(upper[-2], upper[-1], p) <= 0:
            upper.pop()
        upper.append(p)
    return np.array(lower[:-1] + upper[:-1])


def test_segment_bound_is_tight_to_the_hull_distance():
    """With threshold inf, the refined direction bound is within 1e-6 of the exact
    distance from the origin to conv(D_k ∪ D_{k+1}) (and never above it)."""
    rng = np.random.default_rng(7)
    checker, x, U = scene(3, rng, sensor=0.05)
    spec = checker.spec
    I, J = spec.pairs
    seq = spec.plan(U.shape[0]).propagate(x, U)
    lower, _ = seq.segment_separation_lower_bounds(I, J, spec.position_dims, threshold=np.inf)
    checked = 0
    for k in range(U.shape[0]):
        for p in range(len(I)):
            c0, G0 = seq.pair_difference(np.array([k]), I[p:p + 1], J[p:p + 1], spec.position_dims)
            c1, G1 = seq.pair_difference(np.array([k + 1]), I[p:p + 1], J[p:p + 1], spec.position_dims)
            V = np.concatenate([geometry2d.zonotope_vertices(c0, G0)[0], geometry2d.zonotope_vertices(c1, G1)[0]])
            H = hull(V)
            exact, edge, _ = geometry2d.point_polygon_distance(H[None], np.zeros((1, 2)))
            assert lower[k, p] <= exact[0] + 1e-12
            if edge[0] >= 0:
                checked += 1
                assert lower[k, p] >= exact[0] - 1e-6
    assert checked > 0


def passing_scene(separation):
    """Two agents passing each other fast: ~1.2 apart at both samples, ~0.55 between."""
    system = BlockLinearSystem.double_integrator(DT, 2)
    initial = Box(-0.01 * np.ones(4), 0.01 * np.ones(4))
    checker = ReachabilityChecker(system, initial, None, d_min=1.0, v_max=5.0, a_max=2.0,
                                  persistent_disturbance=False, separation=separation)
    v, h = 3.0, 3.0 * DT
    y = 0.55
    x = np.array([-h / 2, y / 2, v, 0.0, h / 2, -y / 2, -v, 0.0])
    return checker, x, CommandSequence(np.zeros((1, 4)))


def test_passing_agents_rejected_by_default_accepted_samples_only():
    checker, x, seq = passing_scene("samples")
    sampled = checker.check(x, seq)
    assert sampled.verdict is Verdict.SAFE
    assert kernel.check_proposal(sampled.certificate, checker.problem, x, seq.commands).is_safe

    strict, _, _ = passing_scene("continuous")
    result = strict.check(x, seq)
    assert result.verdict is Verdict.UNSAFE
    assert result.counterexample.constraint.startswith("separation_between_samples")
    # The sampled certificate has no segment claims: malformed for the continuous problem.
    with pytest.raises(MalformedCertificate, match="segment_directions"):
        kernel.check_proposal(sampled.certificate, strict.problem, x, seq.commands)
    # Forged segment directions do not help: the kernel evaluates them.
    import dataclasses

    for w in ([0.0, 1.0], [1.0, 0.0], [0.0, -1.0], [1e300, 1e300], [1e-300, 0.0]):
        forged = dataclasses.replace(sampled.certificate, segment_directions=np.tile(w, (1, 1, 1)))
        assert kernel.check_proposal(forged, strict.problem, x, seq.commands).verdict is not Verdict.SAFE
