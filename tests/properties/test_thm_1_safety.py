"""THM-1 (safety) as hypothesis properties; statement and proof in proofs/THM-1.md.

Given x0 and a permanently safe s0, a correct decision module keeps every state
admissible whatever the AC and the LBC do. The controllers come from the public
adversarial strategies (bbverify.testing.strategies): random and extreme commands,
NaN/inf, wrong shapes, sequences not starting with z, exceptions, hangs past the
deadline and greedy boundary seekers; the DM's own check is fault-injected
(raise, hang, garbage, certificates of other sequences, forged evidence).

The same property run on deliberately incorrect decision modules
(bbverify.testing.mutants) must be falsified: the test can fail.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, find, given, settings, target
from hypothesis import strategies as st

from bbverify import (
    AtRest,
    BlackBoxSimplex,
    CommandSequence,
    DecisionModule,
    SimulationChecker,
)
from bbverify.demo import (
    A_MAX,
    DT,
    V_MAX,
    aggressive_ac,
    braking_lbc,
    cart_plant,
    cart_spec,
)
from bbverify.testing import (
    ExactChecker,
    OptimalLBC,
    adversarial_acs,
    adversarial_lbcs,
    faulty_checkers,
    grid_double_integrator,
)
from bbverify.testing.mutants import horizon_only_dm, unchecked_dm
from bbverify.testing.properties import (
    INADMISSIBLE,
    TheoremViolation,
    assert_safe_execution,
)

DEADLINE = 0.05  # seconds for AC, LBC and the DM's check
HANG = 0.2  # a hanging controller sleeps this long, well past the deadline
STEPS = 12
BOUNDS = (-A_MAX, A_MAX)

PLANT = cart_plant()
SPEC = cart_spec()
CHECKER = SimulationChecker(PLANT, SPEC, AtRest())


def _margin(x):
    return SPEC.min_margin(x)[1]


def _stop_command(v: float) -> np.ndarray:
    return np.array([-v / DT if abs(v) <= A_MAX * DT else -np.sign(v) * A_MAX])


def cart_oracle(x, stored):
    """For the deterministic cart, the honest rollout checker is a sound oracle."""
    return CHECKER.check(x, stored).is_safe


cart_states = st.tuples(st.floats(0.0, 10.0), st.floats(-V_MAX, V_MAX)).map(np.array)
cart_acs = adversarial_acs(1, BOUNDS, hang_seconds=HANG, plant=PLANT, margin=_margin,
                           good=aggressive_ac())
cart_lbcs = adversarial_lbcs(1, BOUNDS, hang_seconds=HANG, plant=PLANT, margin=_margin,
                             good=braking_lbc)


def cart_initial(x0):
    """s0: brake to an exact stop, then 0; None when it is not permanently safe."""
    s0 = braking_lbc(x0, _stop_command(float(x0[1])))
    return s0 if CHECKER.check(x0, s0).is_safe else None


@settings(suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much])
@given(x0=cart_states, ac=cart_acs, lbc=cart_lbcs,
       checker=faulty_checkers(CHECKER, safe_sequence=CommandSequence([[0.0]]), hang_seconds=HANG))
def test_thm_1_demo_cart_any_controllers_any_check_faults(x0, ac, lbc, checker):
    s0 = cart_initial(x0)
    assume(s0 is not None)
    dm = DecisionModule(checker, s0, deadline=DEADLINE, problem=CHECKER.problem)
    bsa = BlackBoxSimplex(PLANT, ac, lbc, dm, ac_deadline=DEADLINE, lbc_deadline=DEADLINE, spec=SPEC)
    records = assert_safe_execution(bsa, x0, STEPS, problem=CHECKER.problem, oracle=cart_oracle)
    # Steer the search toward runs that graze the walls or the speed limit.
    target(-min(SPEC.min_margin(r.x_next)[1] for r in records), label="closeness to the boundary")


SLIP = grid_double_integrator(4, 2, slip=True)
SLIP_CHECKER = ExactChecker(SLIP)
SLIP_STARTS = sorted(x for x in SLIP.states if SLIP.has_permanently_safe_sequence(x))
GRID_COMMANDS = [np.array(u) for u in SLIP.commands]
GRID_PLANT = SLIP.plant()


def _grid_margin(x):
    return SLIP.spec.min_margin(x)[1]


grid_acs = adversarial_acs(1, BOUNDS, choices=GRID_COMMANDS, plant=GRID_PLANT, margin=_grid_margin)
grid_lbcs = adversarial_lbcs(1, BOUNDS, choices=GRID_COMMANDS, plant=GRID_PLANT,
                             margin=_grid_margin, good=OptimalLBC(SLIP))
grid_disturbances = st.lists(st.sampled_from(SLIP.disturbance_arrays()),
                             min_size=STEPS, max_size=STEPS)


def grid_run(x0, ac, lbc, ws, dm, *, strict=True):
    bsa = BlackBoxSimplex(GRID_PLANT, ac, lbc, dm, spec=SLIP.spec)
    return assert_safe_execution(
        bsa, np.array(x0, dtype=float), STEPS, disturbances=ws,
        problem=SLIP_CHECKER.problem if strict else None,
        oracle=SLIP.is_permanently_safe if strict else None,
    )


@given(x0=st.sampled_from(SLIP_STARTS), ac=grid_acs, lbc=grid_lbcs, ws=grid_disturbances)
def test_thm_1_slipping_grid_cart_every_disturbance(x0, ac, lbc, ws):
    """Nondeterministic plant, exact oracle: the stored sequence stays permanently safe."""
    s0 = CommandSequence(np.array(SLIP.permanently_safe_sequence([x0])))
    records = grid_run(x0, ac, lbc, ws, DecisionModule(SLIP_CHECKER, s0))
    assert len(records) == STEPS
    target(float(sum(r.source == "advanced" for r in records)), label="accepted proposals")


@given(x0=st.sampled_from(SLIP_STARTS), ac=grid_acs, lbc=grid_lbcs, ws=grid_disturbances,
       checker=faulty_checkers(SLIP_CHECKER))
def test_thm_1_grid_cart_kernel_catches_lying_checkers(x0, ac, lbc, ws, checker):
    s0 = CommandSequence(np.array(SLIP.permanently_safe_sequence([x0])))
    dm = DecisionModule(checker, s0, problem=SLIP_CHECKER.problem)
    grid_run(x0, ac, lbc, ws, dm)


def test_thm_1_accepts_happen():
    """The positive tests are not vacuous: good proposals do get accepted."""
    x0 = np.array([1.0, 0.0])
    dm = DecisionModule(CHECKER, cart_initial(x0))
    bsa = BlackBoxSimplex(PLANT, aggressive_ac(), braking_lbc, dm, spec=SPEC)
    records = assert_safe_execution(bsa, x0, 40, problem=CHECKER.problem, oracle=cart_oracle)
    sources = [r.source for r in records]
    assert "advanced" in sources
    assert "stored" in sources


# --- the property can fail: deliberately incorrect decision modules ------------------

FIND = settings(max_examples=400, database=None, derandomize=True,
                suppress_health_check=list(HealthCheck))


def _violates_cart(args, make_dm) -> bool:
    x0, ac, lbc = args
    s0 = cart_initial(x0)
    if s0 is None:
        return False
    bsa = BlackBoxSimplex(PLANT, ac, lbc, make_dm(s0), spec=SPEC)
    try:
        assert_safe_execution(bsa, x0, STEPS)
    except TheoremViolation as exc:
        return exc.clause == INADMISSIBLE
    return False


def test_thm_1_catches_horizon_only_dm():
    """A DM that forgets 'then the last command forever' is caught by the property."""
    plain_acs = adversarial_acs(1, BOUNDS, plant=PLANT, margin=_margin, good=aggressive_ac())
    plain_lbcs = adversarial_lbcs(1, BOUNDS, plant=PLANT, margin=_margin, good=braking_lbc)
    example = find(st.tuples(cart_states, plain_acs, plain_lbcs),
                   lambda args: _violates_cart(args, lambda s0: horizon_only_dm(PLANT, SPEC, s0)),
                   settings=FIND)
    # The shrunk counterexample replays: same inputs, fresh controllers, same crash.
    x0, ac, lbc = example
    assert _violates_cart((x0, type(ac)(ac.script), type(lbc)(lbc.script)),
                          lambda s0: horizon_only_dm(PLANT, SPEC, s0))
    # The correct DM on the very same inputs holds.
    assert not _violates_cart((x0, type(ac)(ac.script), type(lbc)(lbc.script)),
                              lambda s0: DecisionModule(CHECKER, s0))


def test_thm_1_catches_dm_that_trusts_a_lying_checker():
    """Without the kernel re-check, a forging checker breaks safety; hypothesis finds it."""
    def violates(args) -> bool:
        x0, ac, lbc, ws, checker = args
        s0 = CommandSequence(np.array(SLIP.permanently_safe_sequence([x0])))
        try:
            grid_run(x0, ac, lbc, ws, unchecked_dm(checker, s0), strict=False)
        except TheoremViolation as exc:
            return exc.clause == INADMISSIBLE
        return False

    example = find(st.tuples(st.sampled_from(SLIP_STARTS), grid_acs, grid_lbcs, grid_disturbances,
                             faulty_checkers(SLIP_CHECKER)), violates, settings=FIND)
    assert example[4].fault in {"forge", "flip"}


@pytest.mark.slow
@settings(max_examples=300)
@given(x0=st.sampled_from(SLIP_STARTS), ac=grid_acs, lbc=grid_lbcs, ws=grid_disturbances)
def test_thm_1_slipping_grid_cart_thorough(x0, ac, lbc, ws):
    s0 = CommandSequence(np.array(SLIP.permanently_safe_sequence([x0])))
    grid_run(x0, ac, lbc, ws, DecisionModule(SLIP_CHECKER, s0))


@settings(max_examples=8, suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much])
@given(x0=cart_states,
       ac=adversarial_acs(1, BOUNDS, hang_seconds=HANG, crash=True, good=aggressive_ac(), max_script=3),
       lbc=adversarial_lbcs(1, BOUNDS, hang_seconds=HANG, crash=True, good=braking_lbc, max_script=3))
def test_thm_1_process_isolation_survives_crashes_and_hangs(x0, ac, lbc):
    """Controllers that kill their process or hang: the DM runs on, and stays safe."""
    s0 = cart_initial(x0)
    assume(s0 is not None)
    dm = DecisionModule(CHECKER, s0)
    with BlackBoxSimplex(PLANT, ac, lbc, dm, ac_deadline=0.1, lbc_deadline=0.1, spec=SPEC,
                         isolation="process") as bsa:
        assert_safe_execution(bsa, x0, 6, problem=CHECKER.problem, oracle=cart_oracle)
