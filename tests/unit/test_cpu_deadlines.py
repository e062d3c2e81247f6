"""Deadlines on the CPU clock (``clock="cpu"``): outcomes follow the CPU a call used.

The property that matters for offline studies: the same calls get the same outcomes
whether other threads hold the GIL or the machine is loaded. The tests starve the
calls with GIL-holding threads in this process and check that nothing changes; the
margins are the CPU budgets (10x the work) and the wall backstop (20x the deadline),
so only a slowdown of more than ~200x could flip them.
"""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest

from bbverify import (
    AtRest,
    BlackBoxSimplex,
    CommandSequence,
    DecisionModule,
    FunctionPlant,
    SafetySpec,
    SimulationChecker,
)
from bbverify.decision import Config, decide
from bbverify.errors import InvalidArgument
from bbverify.isolation import CPU_WALL_BACKSTOP, InProcessRunner, run_with_deadline
from bbverify.testing.strategies import hold


@pytest.fixture
def gil_hogs():
    """Two threads that hold the GIL in turn with the caller until the test ends."""
    stop = threading.Event()

    def hog() -> None:
        while not stop.is_set():
            pass

    threads = [threading.Thread(target=hog, daemon=True) for _ in range(2)]
    for t in threads:
        t.start()
    yield
    stop.set()
    for t in threads:
        t.join()


def test_a_call_within_its_cpu_budget_is_on_time_however_starved(gil_hogs):
    used: list[float] = []
    status, value = run_with_deadline(lambda: hold(0.01) or "done", 0.1, "cpu-ok", clock="cpu", used=used)
    assert (status, value) == ("ok", "done")
    assert 0.01 <= used[0] <= 0.1


def test_a_call_past_its_cpu_budget_is_late_however_idle():
    used: list[float] = []
    assert run_with_deadline(lambda: hold(0.2), 0.02, "cpu-late", clock="cpu", used=used) == ("timeout", None)
    assert used == [0.02]


def test_a_call_that_returns_over_its_budget_is_late():
    # The waiter may wake only after the call returned; the verdict still follows the
    # CPU the call used, not when the waiter looked.
    def work() -> str:
        hold(0.03)
        return "late"

    for _ in range(3):
        assert run_with_deadline(work, 0.02, "cpu-over", clock="cpu")[0] == "timeout"


def test_a_sleeping_call_ends_at_the_wall_backstop():
    deadline = 0.01
    start = time.monotonic()
    assert run_with_deadline(lambda: time.sleep(10), deadline, "cpu-sleep", clock="cpu") == ("timeout", None)
    waited = time.monotonic() - start
    assert waited >= CPU_WALL_BACKSTOP * deadline
    assert waited < 5.0


@pytest.mark.parametrize("bad", ["CPU", "", None, 1, "process"])
def test_an_unknown_clock_is_a_one_line_error(bad):
    with pytest.raises(InvalidArgument, match="clock"):
        Config(deadline=0.1, clock=bad)
    with pytest.raises(InvalidArgument, match="clock"):
        run_with_deadline(lambda: 1, 0.1, clock=bad)
    with pytest.raises(InvalidArgument, match="clock"):
        InProcessRunner({"ac": lambda x: x}, clock=bad)


def _cart():
    plant = FunctionPlant(lambda x, u, w: x + u, state_dim=1, command_dim=1)
    spec = SafetySpec({"below_one": lambda x: 1.0 - x[0]})
    return plant, SimulationChecker(plant, spec, AtRest())


def test_process_isolation_keeps_the_wall_clock():
    plant, checker = _cart()
    dm = DecisionModule(checker, CommandSequence([[0.0]]))
    with pytest.raises(InvalidArgument, match="deadline_clock"):
        BlackBoxSimplex(plant, lambda x: np.zeros(1), lambda x, z: [z, [0.0]], dm,
                        ac_deadline=0.1, isolation="process", deadline_clock="cpu")


class _Slow:
    """The cart's honest checker after ``seconds`` of CPU work."""

    def __init__(self, seconds: float) -> None:
        _, self.inner = _cart()
        self.problem = self.inner.problem
        self.seconds = seconds

    def check(self, x, proposal):
        hold(self.seconds)
        return self.inner.check(x, proposal)


def test_decisions_on_the_cpu_clock_do_not_change_when_starved(gil_hogs):
    """The same honest check, with a CPU budget 10x its work, is accepted every time."""
    config = Config(deadline=0.05, clock="cpu")
    for _ in range(5):
        decision = decide(_Slow(0.005), np.zeros(1), CommandSequence([[0.3], [0.0]]), config)
        assert decision.accepted, decision.reason


def test_a_check_over_its_cpu_budget_is_a_rejection():
    decision = decide(_Slow(0.03), np.zeros(1), CommandSequence([[0.3], [0.0]]), Config(deadline=0.02, clock="cpu"))
    assert not decision.accepted
    assert "deadline" in decision.reason


def test_a_bsa_loop_on_the_cpu_clock_decides_alike_starved_or_not(gil_hogs):
    plant, checker = _cart()

    def run() -> tuple[str, ...]:
        dm = DecisionModule(checker, CommandSequence([[0.0]]), 0.05, deadline_clock="cpu")

        def ac(x):
            hold(0.002)
            return np.array([0.1])

        bsa = BlackBoxSimplex(plant, ac, lambda x, z: [z, [0.0]], dm, ac_deadline=0.05,
                              lbc_deadline=0.05, deadline_clock="cpu")
        return bsa.run(np.zeros(1), steps=6).sources

    first = run()
    assert first == run()
    assert first[:3] == ("advanced",) * 3
