"""Bad input to reach/ and the reachability checker: each raises with its own message.

Table-driven: (callable, expected exception, a fragment of the message that names
the argument and says what arrived).
"""

from __future__ import annotations

import numpy as np
import pytest

from bbverify import (
    CommandSequence,
    DimensionMismatch,
    InvalidArgument,
    UnsupportedOperation,
)
from bbverify.reachability_checker import ReachabilityChecker, robot_scene
from reach import (
    BlockLinearSystem,
    BlockReachPlan,
    Box,
    Polygon,
    Zonotope,
    reach_sequence,
)

NAN, INF = float("nan"), float("inf")
Z2 = Zonotope([0.0, 0.0], [[1.0, 0.0], [0.0, 1.0]])
DI = BlockLinearSystem.double_integrator(0.3, 2)
PLAN = BlockReachPlan(DI, 2, np.eye(4) * 0.1)

CASES = [
    # constructors
    (lambda: Box([0.0, NAN], [1.0, 1.0]), InvalidArgument, "Box: lo must be finite, but entry 1 is nan"),
    (lambda: Box([0.0, 0.0], [1.0, INF]), InvalidArgument, "Box: hi must be finite, but entry 1 is inf"),
    (lambda: Box([0.0, 2.0], [1.0, 1.0]), InvalidArgument, "lo[1] = 2.0 > hi[1] = 1.0"),
    (lambda: Box([0.0, 0.0], [1.0, 1.0, 1.0]), DimensionMismatch, "lo has shape (2,) but hi has shape (3,)"),
    (lambda: Box([[0.0]], [[1.0]]), DimensionMismatch, "lo must be a 1-D array"),
    (lambda: Box("ab", "cd"), InvalidArgument, "lo must be numeric"),
    (lambda: Zonotope([0.0, NAN], np.eye(2)), InvalidArgument, "Zonotope: center must be finite"),
    (lambda: Zonotope([0.0, 0.0], [[1.0, INF], [0.0, 1.0]]), InvalidArgument, "generators must be finite"),
    (lambda: Zonotope([0.0, 0.0], np.zeros((2, 0))), InvalidArgument, "at least one column"),
    (lambda: Zonotope([0.0, 0.0], np.zeros((0, 0))), DimensionMismatch, "must have 2 rows, got shape (0, 0)"),
    (lambda: Zonotope([0.0, 0.0], np.eye(3)), DimensionMismatch, "must have 2 rows, got shape (3, 3)"),
    (lambda: Zonotope([0.0, 0.0], [1.0, 2.0]), DimensionMismatch, "generators must be a 2-D array"),
    (lambda: Zonotope([], np.zeros((0, 1))), InvalidArgument, "center must not be empty"),
    (lambda: Polygon([[0.0, 0.0], [1.0, 0.0], [NAN, 1.0]]), InvalidArgument, "vertices must be finite"),
    (lambda: Polygon([[0.0, 0.0], [0.0, 1.0], [1.0, 0.0]]), InvalidArgument, "clockwise"),
    (lambda: Polygon([[0.0, 0.0], [2.0, 0.0], [1.0, 0.2], [1.0, 1.0]]), InvalidArgument, "clockwise turn"),
    (lambda: Polygon([[0.0, 0.0], [0.0, 0.0]]), InvalidArgument, "distinct"),
    (lambda: Polygon(np.zeros((3, 3))), DimensionMismatch, "must have 2 columns"),
    (lambda: Polygon.outer_regular([0.0, 0.0], -1.0, 8), InvalidArgument, "radius must be finite and > 0, got -1.0"),
    (lambda: Polygon.outer_regular([0.0, 0.0], 1.0, 2), InvalidArgument, "sides must be an int >= 3, got 2"),
    (lambda: Polygon.outer_regular([0.0, 0.0], NAN, 8), InvalidArgument, "radius must be finite"),
    (lambda: Polygon([[0, 0], [1, 0], [0.5, 1]]).to_zonotope(), InvalidArgument, "odd number of vertices (3)"),
    # queries
    (lambda: Z2.support([1.0, 0.0, 0.0]), DimensionMismatch, "support: direction has shape (3,) but the set has dim 2"),
    (lambda: Z2.support([NAN, 0.0]), InvalidArgument, "support: direction must be finite, but entry 0 is nan"),
    (lambda: Z2.support_vector([INF, 0.0]), InvalidArgument, "support_vector: direction must be finite"),
    (lambda: Z2.contains([0.0]), DimensionMismatch, "contains: point has shape (1,) but the set has dim 2"),
    (lambda: Z2.distance([NAN, 0.0]), InvalidArgument, "point must be finite"),
    (lambda: Zonotope(np.zeros(3), np.eye(3)).vertices(), UnsupportedOperation, "2-D zonotopes only, got dim 3"),
    (lambda: Zonotope(np.zeros(3), np.ones((3, 5))).contains(np.zeros(3)), UnsupportedOperation, "dim <= 2"),
    (lambda: Z2.project([2]), DimensionMismatch, "dims must lie in [0, 2), got [2]"),
    (lambda: Z2.project([0, 0]), InvalidArgument, "dims must not repeat"),
    (lambda: Z2.linear_map(np.eye(3)), DimensionMismatch, "M must have 2 columns"),
    (lambda: Z2.linear_map([[NAN, 0.0], [0.0, 1.0]]), InvalidArgument, "M must be finite"),
    (lambda: Z2.minkowski_sum(Zonotope([0.0], [[1.0]])), DimensionMismatch, "other has dim 1 but the set has dim 2"),
    (lambda: Z2.overapproximate_order(0.5), InvalidArgument, "order must be a finite number >= 1, got 0.5"),
    (lambda: Z2.translate([1.0]), DimensionMismatch, "v has shape (1,) but the set has dim 2"),
    # reachability
    (lambda: BlockLinearSystem(np.eye(3)[:2], np.ones((2, 1)), 2), DimensionMismatch, "A must be square"),
    (lambda: BlockLinearSystem(np.eye(2), np.ones((3, 1)), 2), DimensionMismatch, "B must have 2 rows"),
    (lambda: BlockLinearSystem(np.eye(2), np.ones((2, 1)), 0), InvalidArgument, "n_agents must be an int >= 1, got 0"),
    (lambda: BlockLinearSystem.double_integrator(-0.1, 2), InvalidArgument, "dt must be finite and > 0"),
    (lambda: BlockReachPlan(DI, -1, np.eye(4)), InvalidArgument, "horizon must be an int >= 0, got -1"),
    (lambda: BlockReachPlan(DI, 2, np.zeros((4, 0))), InvalidArgument, "at least one column"),
    (lambda: BlockReachPlan(DI, 2, np.full((4, 2), NAN)), InvalidArgument, "initial generators must be finite"),
    (lambda: BlockReachPlan(DI, 2, np.eye(3)), DimensionMismatch, "initial generators must have shape (4, p)"),
    (lambda: BlockReachPlan(DI, 2, Z2), DimensionMismatch, "initial has dim 2 but each agent has 4 states"),
    (lambda: PLAN.propagate(np.zeros(7), np.zeros((2, 4))), DimensionMismatch, "center0 must have shape (8,)"),
    (lambda: PLAN.propagate(np.zeros(8), np.zeros((3, 4))), DimensionMismatch, "commands must have shape (2, 4), got (3, 4)"),
    (lambda: PLAN.propagate(np.full(8, NAN), np.zeros((2, 4))), InvalidArgument, "must be finite, got NaN or inf"),
    (lambda: reach_sequence(np.eye(2), np.ones((2, 1)), Z2, [[NAN]]), InvalidArgument, "commands must be finite"),
    (lambda: reach_sequence(np.eye(2), np.ones((2, 1)), None, [[0.0]]), InvalidArgument, "X0 must be a Zonotope or Box, got None"),
    # checker
    (lambda: ReachabilityChecker(DI, Box(-np.ones(4), np.ones(4)), d_min=-1.0, v_max=1.0, a_max=1.0),
     InvalidArgument, "d_min: expected a finite number > 0, got -1.0"),
    (lambda: ReachabilityChecker(DI, Z2, d_min=1.0, v_max=1.0, a_max=1.0), InvalidArgument, "initial: expected a Zonotope or Box of dim 4"),
    (lambda: robot_scene("C"), InvalidArgument, "case: expected 'A' or 'B', got 'C'"),
]


@pytest.mark.parametrize(("fn", "exc", "fragment"), CASES, ids=[c[2][:40] for c in CASES])
def test_bad_input_raises_with_message(fn, exc, fragment):
    with pytest.raises(exc) as info:
        fn()
    assert fragment in str(info.value)


def test_checker_rejects_bad_state_and_proposal():
    checker, x, proposal = robot_scene("A")
    with pytest.raises(DimensionMismatch, match="x: expected shape"):
        checker.check(x[:5], proposal)
    bad = x.copy()
    bad[3] = NAN
    with pytest.raises(InvalidArgument, match="x: expected finite values"):
        checker.check(bad, proposal)
    with pytest.raises(DimensionMismatch, match="proposal: commands have 2 entries"):
        checker.check(x, CommandSequence(np.zeros((3, 2))))
    with pytest.raises(InvalidArgument, match="proposal: expected a CommandSequence"):
        checker.check(x, np.zeros((3, 14)))
