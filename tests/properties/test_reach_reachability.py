"""Soundness of linear reachability: simulated trajectories stay in the reach sets.

Concrete initial states and disturbance sequences are sampled from the sets
(vertices of the coefficient cube included), simulated with plain numpy, and every
state must satisfy every support-function bound, the box bounds, and every pairwise
separation lower bound / speed upper bound of the block sequence.
"""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from reach import BlockLinearSystem, BlockReachPlan, Box, Zonotope, reach_sequence

SEEDS = st.integers(0, 2**32 - 1)


@st.composite
def block_problems(draw):
    N = draw(st.integers(2, 3))
    K = draw(st.integers(0, 5))
    if draw(st.booleans()):
        system = BlockLinearSystem.double_integrator(draw(st.floats(0.05, 0.5)), N)
    else:
        A = draw(hnp.arrays(np.float64, (4, 4), elements=st.floats(-1.2, 1.2)))
        B = draw(hnp.arrays(np.float64, (4, 2), elements=st.floats(-1.0, 1.0)))
        system = BlockLinearSystem(A, B, N)
    p = draw(st.integers(1, 4))
    G0 = draw(hnp.arrays(np.float64, (4, p), elements=st.floats(-0.5, 0.5)))
    if draw(st.booleans()):
        G0 = draw(hnp.arrays(np.float64, (N, 4, p), elements=st.floats(-0.5, 0.5)))
    W = None
    if draw(st.booleans()):
        r = draw(hnp.arrays(np.float64, (4,), elements=st.floats(0.0, 0.1)))
        c = draw(hnp.arrays(np.float64, (4,), elements=st.floats(-0.05, 0.05)))
        W = Box(c - r, c + r)
    x0 = draw(hnp.arrays(np.float64, (N * 4,), elements=st.floats(-10, 10)))
    U = draw(hnp.arrays(np.float64, (K, N * 2), elements=st.floats(-2, 2)))
    return system, G0, W, x0, U


def _simulate(system, G0, W, x0, U, rng, n):
    """Sample n trajectories: (n, K+1, N, s) states."""
    N, s, K = system.n_agents, system.agent_states, U.shape[0]
    G0 = np.broadcast_to(G0 if G0.ndim == 3 else G0[None], (N, s, G0.shape[-1]))
    out = np.empty((n, K + 1, N, s))
    for t in range(n):
        a = rng.uniform(-1, 1, size=(N, G0.shape[2]))
        if t % 2 == 0:
            a = np.sign(a)
        x = x0.reshape(N, s) + np.einsum("isp,ip->is", G0, a)
        out[t, 0] = x
        for k in range(K):
            x = x @ system.A.T + U[k].reshape(N, -1) @ system.B.T
            if W is not None:
                x = x + rng.uniform(W.lo, W.hi, size=(N, s)) if t % 3 else x + np.where(rng.random((N, s)) < 0.5, W.lo, W.hi)
            out[t, k + 1] = x
    return out


@settings(max_examples=40)
@given(block_problems(), SEEDS)
def test_block_reach_contains_simulated_states(problem, seed):
    system, G0, W, x0, U = problem
    rng = np.random.default_rng(seed)
    seq = BlockReachPlan(system, U.shape[0], G0, W).propagate(x0, U)
    traj = _simulate(system, G0, W, x0, U, rng, 40)
    lo, hi = seq.box_bounds()
    assert np.all(traj >= lo)
    assert np.all(traj <= hi)
    for k in range(seq.horizon + 1):
        for i in range(system.n_agents):
            Z = seq.agent(k, i)
            for d in np.vstack([rng.normal(size=(8, 4)), np.eye(4)]):
                assert np.all(traj[:, k, i] @ d <= Z.support(d))
    ia, ja = np.triu_indices(system.n_agents, 1)
    lower, method, _ = seq.separation_lower_bounds(ia, ja, (0, 1), threshold=np.inf)
    assert np.all(method == 2)  # threshold inf: every pair goes to the exact tier
    dist = np.hypot(*(traj[:, :, ia, :2] - traj[:, :, ja, :2]).transpose(3, 0, 1, 2))
    assert np.all(dist >= lower[None])
    lower0, _, _ = seq.separation_lower_bounds(ia, ja, (0, 1), threshold=-np.inf)
    assert np.all(dist >= lower0[None])
    speed = np.hypot(traj[..., 2], traj[..., 3])
    assert np.all(speed <= seq.max_norm_upper((2, 3), threshold=0.0)[None])
    assert np.all(speed <= seq.max_norm_upper((2, 3), threshold=np.inf)[None])


@settings(max_examples=25)
@given(block_problems(), SEEDS)
def test_block_reach_agrees_with_dense_reach(problem, seed):
    """The block fast path and the dense 4N-dimensional recursion give the same sets."""
    system, G0, W, x0, U = problem
    rng = np.random.default_rng(seed)
    N = system.n_agents
    seq = BlockReachPlan(system, U.shape[0], G0, W).propagate(x0, U)
    Gb = np.broadcast_to(G0 if G0.ndim == 3 else G0[None], (N, 4, G0.shape[-1]))
    Gfull = np.zeros((4 * N, N * Gb.shape[2]))
    for i in range(N):
        Gfull[4 * i : 4 * i + 4, i * Gb.shape[2] : (i + 1) * Gb.shape[2]] = Gb[i]
    Wfull = None if W is None else Box(np.tile(W.lo, N), np.tile(W.hi, N))
    A, B = system.dense()
    dense = reach_sequence(A, B, Zonotope(x0, Gfull), U, Wfull)
    for k in range(seq.horizon + 1):
        Zb = seq.joint(k)
        for d in rng.normal(size=(6, 4 * N)):
            a, b = Zb.support(d), dense[k].support(d)
            assert abs(a - b) <= 1e-9 * (1 + abs(a))


@settings(max_examples=30)
@given(block_problems(), SEEDS)
def test_exact_pair_distance_matches_zonotope_distance(problem, seed):
    """Tier 2 equals the distance from the origin to the explicit difference zonotope."""
    system, G0, W, x0, U = problem
    seq = BlockReachPlan(system, U.shape[0], G0, W).propagate(x0, U)
    k = seq.horizon
    D = seq.agent(k, 0, (0, 1)).minkowski_sum(seq.agent(k, 1, (0, 1)).linear_map(-np.eye(2)))
    exact = seq.exact_pair_distance(np.array([k]), np.array([0]), np.array([1]), (0, 1))[0]
    ref = D.distance(np.zeros(2))
    assert abs(exact - ref) <= 1e-9 * (1 + ref)


@settings(max_examples=40)
@given(block_problems(), SEEDS)
def test_pair_min_projections_bound_sampled_differences(problem, seed):
    """min_projection_at / pair_min_projection are lower bounds of w . (x_i - x_j)."""
    system, G0, W, x0, U = problem
    rng = np.random.default_rng(seed)
    seq = BlockReachPlan(system, U.shape[0], G0, W).propagate(x0, U)
    traj = _simulate(system, G0, W, x0, U, rng, 40)
    ia, ja = np.triu_indices(system.n_agents, 1)
    k = seq.horizon
    Wd = rng.normal(size=(ia.size, 2)) * rng.choice([1e-3, 1.0, 50.0])
    m = seq.min_projection_at(k, ia, ja, Wd, ((0, 1), (2, 3)))
    for r, dims in enumerate(((0, 1), (2, 3))):
        diff = traj[:, k, ia][..., list(dims)] - traj[:, k, ja][..., list(dims)]  # (n, P, 2)
        vals = (diff * Wd[None]).sum(axis=2)
        assert np.all(vals >= m[r][None])
        steps = np.full(ia.size, k, dtype=np.intp)
        assert np.all(vals >= seq.pair_min_projection(steps, ia, ja, Wd, dims)[None])


@settings(max_examples=60)
@given(block_problems())
def test_plan_radius_covers_the_generator_set_and_never_exceeds_the_length_sum(problem):
    """plan.radius(dims) >= max |z| over the centred projected set (sampled support
    values in 4096 directions are lower bounds of that maximum), and it is never looser
    than the sum of the generators' lengths."""
    system, G0, W, _x0, U = problem
    plan = BlockReachPlan(system, U.shape[0], G0, W)
    theta = np.linspace(0.0, 2.0 * np.pi, 4096, endpoint=False)
    dirs = np.stack([np.cos(theta), np.sin(theta)])  # (2, 4096)
    for dims in ((0, 1), (2, 3)):
        R = plan.radius(dims)
        for k in range(plan.horizon + 1):
            for a in range(plan.gens0.shape[1]):
                G = np.hstack([plan.gens0[k, a][list(dims)], plan.gens_w[k][list(dims)]])
                sampled = np.abs(dirs.T @ G).sum(axis=1).max()
                lengths = np.hypot(G[0], G[1]).sum()
                assert R[k, a] >= sampled
                assert R[k, a] <= lengths * (1 + 1e-12) + 1e-300
