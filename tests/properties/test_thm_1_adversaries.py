"""The public adversarial strategies (bbverify.testing.strategies) do what THM-1's tests need.

THM-1's property tests (test_thm_1_safety.py, proofs/THM-1.md) are only as strong as
the adversaries they draw; these tests check that every advertised behaviour is drawn,
that reprs are legible, and that hangs, boundary seeking and checker faults work.
"""

from __future__ import annotations

import time

import numpy as np
import pytest
from hypothesis import HealthCheck, Phase, find, given, settings
from hypothesis import strategies as st

from bbverify import (
    AtRest,
    CommandSequence,
    DecisionModule,
    InvalidArgument,
    SimulationChecker,
)
from bbverify.demo import cart_plant, cart_spec
from bbverify.testing import (
    adversarial_acs,
    adversarial_lbcs,
    commands,
    extreme_values,
    faulty_checkers,
)
from bbverify.testing.strategies import (
    SUBNORMAL,
    Crash,
    Delegate,
    Hang,
    Prefix,
    Raise,
    Raw,
    Return,
    ScriptedAC,
    SeekBoundary,
    SeekBoundaryTail,
    WrongStart,
    malformed_command_values,
)

FIND = settings(max_examples=2000, database=None, derandomize=True, phases=[Phase.generate],
                suppress_health_check=list(HealthCheck))
PLANT = cart_plant()
SPEC = cart_spec()


def margin(x):
    return SPEC.min_margin(x)[1]


def behaviours(script_strategy):
    return script_strategy.map(lambda c: c.script)


@given(commands(3, bounds=(-1.0, 1.0)))
def test_commands_have_shape_and_are_finite_and_read_only(u):
    assert u.shape == (3,)
    assert np.all(np.isfinite(u))
    assert not u.flags.writeable


def test_commands_reach_the_extremes():
    find(commands(1, bounds=(-1.0, 1.0)), lambda u: abs(u[0]) == 1e308, settings=FIND)
    find(commands(1, bounds=(-1.0, 1.0)), lambda u: u[0] == SUBNORMAL, settings=FIND)
    find(commands(1, bounds=(-1.0, 1.0)), lambda u: u[0] > 1.0 and u[0] < 1.1, settings=FIND)
    find(extreme_values((-2.0, 3.0)), lambda v: v == -2.0, settings=FIND)


def test_malformed_commands_are_all_malformed():
    from bbverify.architecture import _validate_command

    for value in malformed_command_values(2):
        z, fault = _validate_command(value, 2)
        assert z is None, value
        assert fault, value


@pytest.mark.parametrize("kind", [Return, Raise, Delegate, SeekBoundary])
def test_every_ac_behaviour_is_drawn(kind):
    acs = adversarial_acs(1, (-1.0, 1.0), plant=PLANT, margin=margin, good=lambda x: np.zeros(1))
    find(behaviours(acs), lambda script: any(isinstance(b, kind) for b in script), settings=FIND)


@pytest.mark.parametrize("kind", [Prefix, WrongStart, Raw, Raise, Delegate, SeekBoundaryTail])
def test_every_lbc_behaviour_is_drawn(kind):
    lbcs = adversarial_lbcs(1, (-1.0, 1.0), plant=PLANT, margin=margin, good=lambda x, z: [z])
    find(behaviours(lbcs), lambda script: any(isinstance(b, kind) for b in script), settings=FIND)


def test_hangs_and_crashes_only_when_asked():
    find(behaviours(adversarial_acs(1, hang_seconds=0.2)),
         lambda s: any(isinstance(b, Hang) for b in s), settings=FIND)
    find(behaviours(adversarial_lbcs(1, crash=True)),
         lambda s: any(isinstance(b, Crash) for b in s), settings=FIND)

    @settings(max_examples=200, database=None)
    @given(behaviours(adversarial_acs(1)), behaviours(adversarial_lbcs(1)))
    def never(ac_script, lbc_script):
        assert not any(isinstance(b, Hang | Crash) for b in (*ac_script, *lbc_script))

    never()


def test_at_most_one_hang_and_never_last():
    @settings(max_examples=200, database=None)
    @given(behaviours(adversarial_acs(1, hang_seconds=0.2)))
    def check(script):
        hangs = [i for i, b in enumerate(script) if isinstance(b, Hang)]
        assert len(hangs) <= 1
        assert not hangs or hangs[0] < len(script) - 1

    check()


def test_hang_sleeps_past_the_deadline():
    ac = ScriptedAC([Hang(0.2, Return(np.zeros(1))), Return(np.ones(1))])
    start = time.perf_counter()
    assert ac(np.zeros(2))[0] == 0.0
    assert time.perf_counter() - start >= 0.2
    assert ac(np.zeros(2))[0] == 1.0
    assert ac(np.zeros(2))[0] == 1.0  # the last behaviour repeats


def test_boundary_seeker_picks_the_least_margin():
    seeker = SeekBoundary(PLANT, margin, [np.array([-1.0]), np.array([0.0]), np.array([1.0])])
    assert seeker.choose(np.array([9.0, 1.0]))[0] == 1.0  # toward the far wall
    assert seeker.choose(np.array([1.0, -1.0]))[0] == -1.0  # toward the near wall
    tail = SeekBoundaryTail(seeker, 3).act(np.array([5.0, 0.0]), np.array([0.5]))
    assert tail.shape == (4, 1)
    assert tail[0, 0] == 0.5


def test_lbc_behaviours_relative_to_z():
    z = np.array([0.25])
    assert Prefix(np.array([[1.0]])).act(np.zeros(2), z)[0, 0] == 0.25
    assert WrongStart(1e-12, np.zeros((0, 1))).act(np.zeros(2), z)[0, 0] != 0.25


def test_reprs_are_legible():
    ac = ScriptedAC([Return(np.array([0.5])), Raise(RuntimeError), Hang(0.2, Return(None))])
    text = repr(ac)
    assert text.startswith("ScriptedAC([Return(array([0.5]")
    assert "Raise('RuntimeError')" in text
    assert "Hang(0.2, then=Return(None))" in text


def test_strategy_arguments_are_validated():
    with pytest.raises(InvalidArgument, match="m: expected an integer >= 1"):
        commands(0)
    with pytest.raises(InvalidArgument, match="bounds: expected finite lo <= hi"):
        commands(1, bounds=(1.0, -1.0))
    with pytest.raises(InvalidArgument, match="hang_seconds"):
        adversarial_acs(1, hang_seconds=-1)
    with pytest.raises(InvalidArgument, match="max_len"):
        adversarial_lbcs(1, max_len=-1)
    with pytest.raises(InvalidArgument, match="choices"):
        adversarial_acs(1, choices=[np.zeros(2)])


CHECKER = SimulationChecker(PLANT, SPEC, AtRest())


@given(faulty_checkers(CHECKER, safe_sequence=CommandSequence([[0.0]]), hang_seconds=0.2,
                       include_honest=False))
@settings(max_examples=30)
def test_faulty_checkers_never_get_an_unsafe_proposal_accepted(fault):
    """Fault injection in the DM's own check: the kernel re-check rejects every lie."""
    x = np.array([9.0, 2.0])  # moving fast toward the far wall: [0.0] is not safe
    dm = DecisionModule(fault, CommandSequence([[-1.0]]), deadline=0.05, problem=CHECKER.problem)
    decision = dm.update(x, CommandSequence([[1.0], [0.0]]))
    assert not decision.accepted, (fault, decision.reason)


def test_faulty_checker_kinds_are_drawn():
    kinds = {"raise", "hang", "garbage", "other_sequence", "forge", "flip", "honest"}
    strategy = faulty_checkers(CHECKER, safe_sequence=CommandSequence([[0.0]]), hang_seconds=0.2)
    for kind in kinds:
        find(strategy, lambda f, kind=kind: f.fault == kind, settings=FIND)


@given(st.data())
@settings(max_examples=20)
def test_scripted_controllers_are_fresh_per_example(data):
    ac = data.draw(adversarial_acs(1))
    assert ac.calls == 0
