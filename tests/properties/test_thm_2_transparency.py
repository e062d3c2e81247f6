"""THM-2 (transparency) as hypothesis properties; statement and proof in proofs/THM-2.md.

If (i) the AC only outputs recoverable commands, (ii) the LBC is optimal and (iii) the
DM is optimal, the AC's command actuates at every step. Permanent safety must be
decidable exactly for (ii) and (iii) to exist: the plant is the integer grid cart of
bbverify.testing.finite, whose exact oracle is itself tested here against brute force.

Theorem 2 as stated in the paper needs a deterministic plant: on the fork system
(two disturbances) hypotheses (i)-(iii) hold and the AC's command is still rejected.
With *uniformly* recoverable commands the theorem holds for every disturbance.
"""

from __future__ import annotations

import itertools

import numpy as np
from hypothesis import HealthCheck, find, given, settings
from hypothesis import strategies as st

from bbverify import BlackBoxSimplex, CheckResult, CommandSequence, DecisionModule
from bbverify.testing import (
    ExactChecker,
    OptimalLBC,
    fork_system,
    grid_double_integrator,
    optimal_dm,
    recoverable_acs,
)
from bbverify.testing.properties import (
    NOT_TRANSPARENT,
    TheoremViolation,
    assert_safe_execution,
    assert_transparent_execution,
)

STEPS = 15
GRID = grid_double_integrator(4, 2)
SLIP = grid_double_integrator(4, 2, slip=True)
FORK = fork_system()


def starts(system):
    return sorted(x for x in system.states if system.has_permanently_safe_sequence(x))


def build(system, ac, lbc=None, dm=None, x0=None):
    s0 = CommandSequence(np.array(system.permanently_safe_sequence([x0])))
    dm = dm(s0) if dm is not None else optimal_dm(system, s0)
    lbc = lbc if lbc is not None else OptimalLBC(system)
    return BlackBoxSimplex(system.plant(), ac, lbc, dm, spec=system.spec)


def disturbances(system):
    ws = system.disturbance_arrays()
    if not ws:
        return st.just(None)
    return st.lists(st.sampled_from(ws), min_size=STEPS, max_size=STEPS)


@given(x0=st.sampled_from(starts(GRID)), ac=recoverable_acs(GRID))
def test_thm_2_grid_cart_ac_actuates_every_step(x0, ac):
    bsa = build(GRID, ac, x0=x0)
    records = assert_transparent_execution(bsa, np.array(x0, dtype=float), STEPS)
    assert ac.hypothesis_held
    assert all(r.decision is not None and r.decision.kernel_verdict is not None for r in records)


@given(x0=st.sampled_from(starts(SLIP)), ac=recoverable_acs(SLIP, uniform=True), ws=disturbances(SLIP))
def test_thm_2_uniform_recoverability_slipping_cart_every_disturbance(x0, ac, ws):
    bsa = build(SLIP, ac, x0=x0)
    assert_transparent_execution(bsa, np.array(x0, dtype=float), STEPS, disturbances=ws)
    assert ac.hypothesis_held


@given(x0=st.sampled_from(starts(SLIP)), ac=recoverable_acs(SLIP, uniform=True), ws=disturbances(SLIP))
def test_thm_2_runs_are_also_safe(x0, ac, ws):
    """Theorems 1 and 2 together: the transparent run is safe, stored sequence included."""
    bsa = build(SLIP, ac, x0=x0)
    checker = ExactChecker(SLIP)
    assert_safe_execution(bsa, np.array(x0, dtype=float), STEPS, disturbances=ws,
                          problem=checker.problem, oracle=SLIP.is_permanently_safe)


def test_thm_2_paper_statement_fails_with_disturbances():
    """On the fork system the paper's three hypotheses hold, yet the AC is overridden."""
    assert FORK.is_recoverable((0.0,), (0.0,))
    assert not FORK.is_uniformly_recoverable((0.0,), (0.0,))
    assert OptimalLBC(FORK)(np.zeros(1), np.zeros(1)).commands.tolist() == [[0.0]]
    FIND = settings(max_examples=100, database=None, derandomize=True,
                    suppress_health_check=list(HealthCheck))

    def fails(args):
        ac, ws = args
        try:
            assert_transparent_execution(build(FORK, ac, x0=(0.0,)), np.zeros(1), STEPS,
                                         disturbances=ws)
        except TheoremViolation as exc:
            return exc.clause == NOT_TRANSPARENT and ac.hypothesis_held
        return False

    ac, _ = find(st.tuples(recoverable_acs(FORK), disturbances(FORK)), fails, settings=FIND)
    assert ac.picks[0] % 2 == 0  # it chose command 0 at the start


# --- the property can fail: drop hypothesis (ii) or (iii) -----------------------------

FIND = settings(max_examples=300, database=None, derandomize=True,
                suppress_health_check=list(HealthCheck))


def _not_transparent(x0, ac, lbc=None, dm=None) -> bool:
    try:
        assert_transparent_execution(build(GRID, ac, lbc=lbc, dm=dm, x0=x0),
                                     np.array(x0, dtype=float), STEPS)
    except TheoremViolation:
        return True
    return False


def naive_lbc(x, z):
    """Not optimal: z, then 0 forever (safe only if z already stops the cart)."""
    return np.array([z, [0.0]])


class ShortOnlyChecker(ExactChecker):
    """Correct but not optimal: rejects every proposal longer than two commands."""

    def check(self, x, proposal):
        if len(proposal) > 2:
            return CheckResult.unknown("too long for this conservative checker")
        return super().check(x, proposal)


def test_thm_2_fails_without_an_optimal_lbc():
    find(st.tuples(st.sampled_from(starts(GRID)), recoverable_acs(GRID)),
         lambda a: _not_transparent(a[0], a[1], lbc=naive_lbc), settings=FIND)


def test_thm_2_fails_without_an_optimal_dm():
    find(st.tuples(st.sampled_from(starts(GRID)), recoverable_acs(GRID)),
         lambda a: _not_transparent(a[0], a[1], dm=lambda s0: DecisionModule(ShortOnlyChecker(GRID), s0)),
         settings=FIND)


# --- the exact oracle, the optimal checker and the optimal LBC against brute force ------

def brute_force_ps(system, x, seq):
    """Deterministic plant: simulate the sequence, then its last command |X| + 1 more times."""
    state = tuple(float(v) for v in x)
    for i in range(len(seq) + len(system.states) + 1):
        if state not in system.states:
            return False
        (state,) = system.successors(state, seq[min(i, len(seq) - 1)])
    return state in system.states


ALL_SEQS = [s for k in range(1, 5) for s in itertools.product(GRID.commands, repeat=k)]


@given(x=st.sampled_from(sorted(GRID.states)), seq=st.sampled_from(ALL_SEQS))
def test_oracle_and_exact_checker_match_brute_force(x, seq):
    expected = brute_force_ps(GRID, x, seq)
    assert GRID.is_permanently_safe(x, np.array(seq)) == expected
    assert ExactChecker(GRID).check(np.array(x), CommandSequence(np.array(seq))).is_safe == expected


@given(x=st.sampled_from(sorted(SLIP.states)), seq=st.sampled_from(ALL_SEQS))
def test_slip_oracle_backward_fixpoint_matches_forward_closure(x, seq):
    """Two algorithms (greatest fixpoint vs forward closure in ExactChecker) agree."""
    verdict = ExactChecker(SLIP).check(np.array(x), CommandSequence(np.array(seq)))
    assert verdict.is_safe == SLIP.is_permanently_safe(x, np.array(seq))


def test_optimal_lbc_is_optimal_on_every_state_and_command():
    """Whenever some sequence of length <= 4 starting with z is safe, the LBC's is too."""
    lbc = OptimalLBC(GRID)
    for x in GRID.states:
        for z in GRID.commands:
            exists = any(s[0] == z and brute_force_ps(GRID, x, s) for s in ALL_SEQS)
            proposal = lbc(np.array(x), np.array(z))
            assert proposal.first.tolist() == list(z)
            if exists:
                assert GRID.is_permanently_safe(x, proposal)
            # Deterministic plant: recoverable == some safe sequence from x starts with z.
            assert GRID.is_recoverable(x, z) == GRID.is_uniformly_recoverable(x, z)


# --- the optimal DM's certificate: the kernel re-derives every claim ---------------------

def test_finite_invariant_certificate_round_trip_and_tampering():
    from bbverify import from_dict, kernel, to_dict
    from bbverify.testing import FiniteInvariantCertificate

    checker = ExactChecker(SLIP)
    x = np.array([-2.0, 2.0])
    seq = SLIP.permanently_safe_sequence([tuple(x)])
    assert seq is not None
    assert len(seq) >= 2
    result = checker.check(x, CommandSequence(np.array(seq)))
    cert = result.certificate
    assert isinstance(cert, FiniteInvariantCertificate)
    again = from_dict(to_dict(cert))
    assert kernel.check_proposal(again, checker.problem, x, cert.commands).is_safe
    # Drop a state of the invariant: no longer closed (or no longer covering the rollout).
    for i in range(len(cert.invariant)):
        smaller = FiniteInvariantCertificate(x0=cert.x0, commands=cert.commands,
                                             invariant=np.delete(cert.invariant, i, axis=0))
        assert not kernel.check(smaller, checker.problem).is_safe
    # Add an inadmissible state: replayed as UNSAFE.
    bigger = FiniteInvariantCertificate(x0=cert.x0, commands=cert.commands,
                                        invariant=np.vstack([cert.invariant, [[9.0, 0.0]]]))
    assert kernel.check(bigger, checker.problem).verdict.name == "UNSAFE"
    # The same invariant for a sequence that is not safe: rejected on replay.
    bad = FiniteInvariantCertificate(x0=cert.x0, commands=np.array([[1.0], [0.0]]),
                                     invariant=cert.invariant)
    assert not kernel.check(bad, checker.problem).is_safe
    # Without the disturbance set the kernel cannot check it.
    import pytest

    from bbverify import MalformedCertificate, Problem

    with pytest.raises(MalformedCertificate, match="disturbances"):
        kernel.check(cert, Problem(SLIP.plant(), SLIP.spec))


def test_exact_checker_counterexamples_replay():
    """An UNSAFE answer names an inadmissible state that some disturbance sequence reaches."""
    checker = ExactChecker(SLIP)
    x = (3.0, 1.0)
    result = checker.check(np.array(x), CommandSequence([[0.0]]))
    assert result.verdict.name == "UNSAFE"
    cex = result.counterexample
    reach = {x}
    for _ in range(cex.step):
        reach = set(SLIP.post(reach & SLIP.states, (0.0,)))
    assert tuple(cex.state) in reach
    assert tuple(cex.state) not in SLIP.states
