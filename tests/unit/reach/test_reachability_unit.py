"""Unit tests of the block reachability on the paper's robot scene."""

from __future__ import annotations

import numpy as np

from reach import BlockLinearSystem, BlockReachPlan, Box, Polygon


def _case_a_plan(K=12):
    disc = Polygon.outer_regular([0.0, 0.0], 0.1, 16).to_zonotope()
    system = BlockLinearSystem.double_integrator(0.3, 7)
    return BlockReachPlan(system, K, disc.cartesian_product(disc))


def test_generator_counts_match_the_paper():
    plan = _case_a_plan()
    assert plan.gens0.shape == (13, 1, 4, 16)  # 16 per agent, 112 for 7 agents, constant
    disturbed = BlockReachPlan(
        BlockLinearSystem.double_integrator(0.3, 7), 12, 1e-6 * np.eye(4),
        Box(-0.02 * np.ones(4), 0.02 * np.ones(4)),
    )
    seq = disturbed.propagate(np.zeros(28), np.zeros((12, 14)))
    # 4 new generators per agent per step: 28 a step, 28 x 12 = 336 + 28 initial = 364.
    assert sum(seq.agent(12, i).n_generators - 4 - 4 for i in range(7)) + 28 == 364


def test_commands_fold_into_the_centre_only():
    plan = _case_a_plan(3)
    U = np.zeros((3, 14))
    U[:, 0] = 1.0  # agent 0 accelerates in x
    a = plan.propagate(np.zeros(28), U)
    b = plan.propagate(np.zeros(28), np.zeros((3, 14)))
    assert np.array_equal(a.gens0, b.gens0)
    # p_3 = 0.3^2 (2 + 1 + 0) a = 0.27 for x+ = A x + B u (p uses the old v).
    assert np.isclose(a.centers[3, 0, 0], 0.27)
    assert np.isclose(a.centers[3, 0, 2], 0.9)


def test_pair_difference_is_g_i_minus_g_j():
    plan = _case_a_plan(2)
    seq = plan.propagate(np.arange(28.0), np.zeros((2, 14)))
    c, G = seq.pair_difference(np.array([2]), np.array([0]), np.array([3]), (0, 1))
    p0 = seq.gens0.shape[3]
    assert np.allclose(c[0], seq.centers[2, 0, :2] - seq.centers[2, 3, :2])
    assert np.array_equal(G[0, :, :p0], seq.gens0[2, 0, :2])
    assert np.array_equal(G[0, :, p0 : 2 * p0], -seq.gens0[2, 0, :2])
