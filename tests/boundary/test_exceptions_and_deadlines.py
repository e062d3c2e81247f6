"""An attacker's notebook, part 3: exceptions and hangs (issue #13, class 5).

Without a deadline every ``BaseException`` of a controller or a check is a logged
fault or rejection; only ``KeyboardInterrupt`` (the user interrupting the run) is
re-raised. With an in-process deadline, abandoned calls are bounded per controller
and reported. No assertion here depends on how long anything took.
"""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest

from bbverify import CheckResult, CommandSequence, DecisionModule

from .conftest import assert_admissible, assert_trusted_store, line_checker, system


class CustomBase(BaseException):
    """Neither an Exception nor an interrupt."""


BASE_EXCEPTIONS = [SystemExit(3), GeneratorExit(), CustomBase("boom")]


def _raiser(exc):
    def fn(*args):
        raise exc

    return fn


@pytest.mark.parametrize("exc", BASE_EXCEPTIONS, ids=lambda e: type(e).__name__)
@pytest.mark.parametrize("who", ["ac", "lbc"])
def test_base_exception_from_a_controller_is_a_logged_fault(who, exc, isolation):
    kwargs = {who: _raiser(exc)}
    with system(isolation=isolation, **kwargs) as bsa:
        trace = bsa.run(np.zeros(1), steps=3)  # must not raise
        assert_trusted_store(bsa.dm)
    assert all(f.startswith(f"{who} raised") for f in trace.faults), trace.faults
    assert_admissible(trace)


@pytest.mark.parametrize("exc", BASE_EXCEPTIONS, ids=lambda e: type(e).__name__)
def test_base_exception_from_the_check_is_a_rejection(exc):
    class Raising:
        problem = line_checker().problem

        def check(self, x, proposal):
            raise exc

    dm = DecisionModule(Raising(), CommandSequence([[0.0]]))
    decision = dm.update(np.zeros(1), CommandSequence([[0.3], [0.0]]))
    assert not decision.accepted
    assert decision.reason.startswith("check raised")


@pytest.mark.parametrize("exc", BASE_EXCEPTIONS, ids=lambda e: type(e).__name__)
def test_base_exception_from_a_returned_objects_hook_is_a_logged_fault(exc):
    class Hook:
        def __array__(self, dtype=None, copy=None):
            raise exc

    bsa = system(lbc=lambda x, z: Hook())
    record = bsa.step(np.zeros(1))
    assert record.proposal is None
    assert record.fault.startswith("lbc raised"), record.fault


def test_keyboard_interrupt_is_the_user_interrupting_the_run():
    bsa = system(ac=_raiser(KeyboardInterrupt()))
    with pytest.raises(KeyboardInterrupt):
        bsa.step(np.zeros(1))


def _wait_until(predicate, limit=10.0):
    end = time.monotonic() + limit
    while not predicate() and time.monotonic() < end:
        time.sleep(0.01)
    return predicate()


def test_abandoned_calls_are_capped_per_controller_and_reported():
    release = threading.Event()
    entered = []

    def hung_ac(x):
        entered.append(1)
        release.wait(30)
        return np.array([0.3])

    bsa = system(ac=hung_ac, ac_deadline=0.05)
    runner = bsa._runner
    try:
        records = [bsa.step(np.zeros(1)) for _ in range(6)]
        # Two calls were abandoned (the cap); the rest were not started at all.
        assert len(entered) == runner.max_abandoned == 2
        assert runner.abandoned("ac") == 2
        assert runner.abandoned_calls == bsa.abandoned_calls == {"ac": 2, "lbc": 0}
        assert "exceeded its deadline" in records[0].fault
        assert "abandoned" in records[1].fault
        for r in records[2:]:
            assert r.fault.startswith("ac treated as absent (no proposal): 2 abandoned calls still running")
            assert r.source == "stored"
    finally:
        release.set()
    # Once they return, the controller is called again.
    assert _wait_until(lambda: runner.abandoned("ac") == 0)
    honest = [bsa.step(np.zeros(1)) for _ in range(3)]
    assert len(entered) > 2
    assert all(abs(r.x_next[0]) <= 1.0 for r in records + honest)


def test_abandoned_checks_are_capped_per_decision_module():
    release = threading.Event()
    entered = []

    class Hung:
        problem = line_checker().problem

        def check(self, x, proposal):
            entered.append(1)
            release.wait(30)
            return CheckResult.unknown("late")

    dm = DecisionModule(Hung(), CommandSequence([[0.0]]), deadline=0.05)
    try:
        decisions = [dm.update(np.zeros(1), CommandSequence([[0.3], [0.0]])) for _ in range(5)]
        assert len(entered) == 2
        assert dm.abandoned_checks == 2
        assert all(not d.accepted for d in decisions)
        assert decisions[-1].reason.startswith("check not run: 2 abandoned checks still running")
    finally:
        release.set()
    assert _wait_until(lambda: dm.abandoned_checks == 0)
