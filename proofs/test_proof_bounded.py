"""THM-1 and THM-2: exhaustive bounded checks on small finite plants (proofs/bounded.py).

Every AC output, every LBC output up to K commands, every disturbance, at every step,
to the fixpoint of the reachable configurations. The incorrect decision modules
must be caught; the paper's Theorem 2 must fail on the fork system.
"""

from __future__ import annotations

import ast
import itertools

import bounded as B  # proofs/ is on sys.path for its own tests
import pytest

from bbverify.testing import fork_system, grid_double_integrator

GRID = grid_double_integrator(3, 2)
SLIP = grid_double_integrator(3, 2, slip=True)
K = 3


@pytest.mark.parametrize("system", [GRID, SLIP], ids=["grid", "slip"])
@pytest.mark.parametrize("dm", ["optimal", "conservative"])
def test_thm_1_holds_for_correct_dms(system, dm):
    accept = B.optimal_accept(system) if dm == "optimal" else B.conservative_accept(system, 2)
    result = B.explore_definitions(system, accept, K)
    assert result.holds, (result.reason, result.violation)
    assert result.configs >= len(B.initial_configs(system, K))
    assert result.transitions > 0


@pytest.mark.parametrize(("name", "system", "make"), [
    ("horizon-only", GRID, lambda: B.horizon_only_accept(GRID)),
    ("nominal-only", SLIP, lambda: B.nominal_only_accept(SLIP, GRID)),
    ("accept-all", GRID, lambda: (lambda x, s, t: True)),
])
def test_thm_1_catches_incorrect_dms(name, system, make):
    """The conclusion itself (an inadmissible state) is reached, with a replayable path."""
    result = B.explore_definitions(system, make(), K, invariant=False)
    assert not result.holds
    assert result.reason.startswith("inadmissible state")
    # Replay the path on the plant: each step's state follows by f from the previous one.
    path = result.violation
    assert path[0][1] == "initial"
    for (prev, _), (cur, label) in itertools.pairwise(path):
        (x, _), (y, _) = prev, cur
        u = ast.literal_eval(label.split(" u=")[1].split(" ->")[0])  # the actuated command
        assert y in system.successors(x, u)
    assert path[-1][0][0] not in system.states


def test_thm_1_implementation_every_behaviour():
    """The real BlackBoxSimplex + DecisionModule + kernel, every controller output."""
    small = grid_double_integrator(2, 1, slip=True)
    result = B.explore_implementation(small, 2)
    assert result.holds, (result.reason, result.violation)
    assert result.stats["accepted"] > 0
    assert result.stats["rejected"] > 0
    assert result.stats["no proposal"] > 0


@pytest.mark.slow
def test_thm_1_implementation_larger():
    result = B.explore_implementation(grid_double_integrator(3, 1, slip=True), 3)
    assert result.holds, (result.reason, result.violation)


def test_thm_2_holds_on_the_deterministic_grid():
    k = B.shortest_needed(GRID, uniform=False)
    result = B.explore_transparency(GRID, k)
    assert result.holds, (result.reason, result.violation)
    impl = B.explore_transparency(GRID, k, implementation=True)
    assert impl.holds, (impl.reason, impl.violation)


def test_thm_2_uniform_recoverability_holds_with_disturbances():
    k = B.shortest_needed(SLIP, uniform=True)
    for implementation in (False, True):
        result = B.explore_transparency(SLIP, k, uniform=True, implementation=implementation)
        assert result.holds, (result.reason, result.violation)


def test_thm_2_paper_statement_fails_on_the_fork_system():
    fork = fork_system()
    for implementation in (False, True):
        result = B.explore_transparency(fork, 3, implementation=implementation)
        assert not result.holds
        assert "VIOLATION" in result.reason
    # Hypothesis (i) held at the failing state: command 0 is recoverable there.
    assert fork.is_recoverable((0.0,), (0.0,))


def test_thm_2_bound_is_large_enough():
    """An optimal LBC's sequences must fit in K, or the check would be vacuous or wrong."""
    assert B.shortest_needed(GRID, uniform=False) <= 6
    assert B.shortest_needed(SLIP, uniform=True) <= 6
