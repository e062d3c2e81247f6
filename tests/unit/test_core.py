"""Unit tests of the core architecture: sequences, decisions, the loop, traces."""

from __future__ import annotations

import time

import numpy as np
import pytest

from bbverify import (
    AtRest,
    BlackBoxSimplex,
    CheckResult,
    CommandSequence,
    DecisionModule,
    DimensionMismatch,
    FunctionPlant,
    InvalidArgument,
    MalformedCertificate,
    RolloutCertificate,
    SafetySpec,
    SimulationChecker,
    Trace,
    Verdict,
    from_dict,
    kernel,
    to_dict,
)
from bbverify.demo import braking_lbc, cart_plant, cart_spec, demo_system


def line_system():
    plant = FunctionPlant(lambda x, u, w: x + u, state_dim=1, command_dim=1)
    spec = SafetySpec({"below_one": lambda x: 1.0 - x[0]})
    checker = SimulationChecker(plant, spec, AtRest())
    return plant, spec, checker


# --- CommandSequence -------------------------------------------------------------


def test_sequence_step_semantics_repeats_last_command():
    s = CommandSequence([[1.0, 0.0], [2.0, 0.0], [3.0, 0.0]])
    seen = []
    for _ in range(6):
        u, s = s.step()
        seen.append(float(u[0]))
    assert seen == [1.0, 2.0, 3.0, 3.0, 3.0, 3.0]
    assert len(s) == 1


@pytest.mark.parametrize(
    ("value", "exc", "fragment"),
    [
        ([], InvalidArgument, "k >= 1"),
        ([[np.nan]], InvalidArgument, "NaN or inf"),
        ([[np.inf, 0.0]], InvalidArgument, "NaN or inf"),
        (np.zeros((2, 2, 2)), DimensionMismatch, "(k, m)"),
        ("abc", InvalidArgument, "numeric"),
    ],
)
def test_sequence_rejects_bad_input(value, exc, fragment):
    with pytest.raises(exc, match=None) as info:
        CommandSequence(value)
    assert fragment in str(info.value)


def test_sequence_is_immutable():
    s = CommandSequence([[1.0]])
    with pytest.raises(ValueError):
        s.commands[0, 0] = 5.0  # type: ignore[index]


# --- Checker, kernel, certificates ----------------------------------------------


def test_simulation_checker_three_verdicts():
    _, _, checker = line_system()
    x = np.zeros(1)
    safe = checker.check(x, CommandSequence([[0.5], [0.0]]))
    assert safe.verdict is Verdict.SAFE
    unsafe = checker.check(x, CommandSequence([[0.7], [0.7], [0.0]]))
    assert unsafe.verdict is Verdict.UNSAFE
    assert unsafe.counterexample is not None
    assert unsafe.counterexample.step == 2
    assert unsafe.counterexample.constraint == "below_one"
    unknown = checker.check(x, CommandSequence([[0.1]]))  # never comes to rest
    assert unknown.verdict is Verdict.UNKNOWN
    assert "at_rest" in unknown.reason


def test_kernel_rechecks_and_catches_tampering():
    _, _, checker = line_system()
    result = checker.check(np.zeros(1), CommandSequence([[0.5], [0.0]]))
    cert = result.certificate
    assert isinstance(cert, RolloutCertificate)
    assert kernel.check(cert, checker.problem).verdict is Verdict.SAFE
    # Same terminal evidence, but commands that drive past the wall.
    forged = RolloutCertificate(
        x0=cert.x0, commands=np.array([[0.9], [0.6], [0.0]]), margins=cert.margins,
        terminal=cert.terminal,
    )
    assert kernel.check(forged, checker.problem).verdict is Verdict.UNSAFE
    # A start state different from the one the terminal evidence is about.
    shifted = RolloutCertificate(
        x0=np.array([0.2]), commands=cert.commands, margins=cert.margins, terminal=cert.terminal,
    )
    assert kernel.check(shifted, checker.problem).verdict is not Verdict.SAFE


def test_certificate_round_trip_json(tmp_path):
    _, _, checker = line_system()
    cert = checker.check(np.zeros(1), CommandSequence([[0.5], [0.0]])).certificate
    again = from_dict(to_dict(cert))
    assert isinstance(again, RolloutCertificate)
    assert np.array_equal(again.commands, cert.commands)
    assert kernel.check(again, checker.problem).verdict is Verdict.SAFE
    with pytest.raises(MalformedCertificate, match="unknown kind"):
        from_dict({"kind": "nope"})
    bad = to_dict(cert)
    del bad["x0"]
    with pytest.raises(MalformedCertificate, match="expected fields"):
        from_dict(bad)


# --- Decision module ---------------------------------------------------------------


class _Raises:
    problem = None

    def check(self, x, proposal):
        raise RuntimeError("boom")


class _Garbage:
    def check(self, x, proposal):
        return "yes, safe"


class _Slow:
    def __init__(self, inner):
        self.inner = inner
        self.problem = inner.problem

    def check(self, x, proposal):
        time.sleep(0.5)
        return self.inner.check(x, proposal)


class _Liar:
    """Claims SAFE with a certificate for a different, safe sequence."""

    def __init__(self, inner):
        self.inner = inner
        self.problem = inner.problem

    def check(self, x, proposal):
        return self.inner.check(x, CommandSequence([[0.0]]))


@pytest.mark.parametrize(
    ("make", "fragment"),
    [
        (lambda c: _Raises(), "raised RuntimeError"),
        (lambda c: _Garbage(), "not a CheckResult"),
        (lambda c: _Slow(c), "deadline"),
        (lambda c: _Liar(c), "kernel"),
    ],
)
def test_failed_checks_are_rejections_that_keep_the_stored_sequence(make, fragment):
    _, _, checker = line_system()
    initial = CommandSequence([[0.0]])
    dm = DecisionModule(make(checker), initial, deadline=0.1, problem=checker.problem)
    # The liar's certificate is about a different sequence: re-simulating the
    # proposal's own commands must not be skipped.
    decision = dm.update(np.zeros(1), CommandSequence([[0.9], [0.9], [0.0]]))
    assert not decision.accepted
    assert fragment in decision.reason
    # The DM stores its own trusted copy of initial (bbverify.boundary), never the object.
    assert dm.stored == initial


def test_liar_certificate_for_other_sequence_is_not_accepted():
    """A SAFE certificate must be about the proposal itself."""
    _, _, checker = line_system()
    dm = DecisionModule(_Liar(checker), CommandSequence([[0.0]]), problem=checker.problem)
    decision = dm.update(np.zeros(1), CommandSequence([[0.9], [0.9], [0.0]]))
    assert not decision.accepted


def test_reverse_switching_accepts_safe_after_reject():
    _, _, checker = line_system()
    dm = DecisionModule(checker, CommandSequence([[0.0]]))
    assert not dm.update(np.zeros(1), CommandSequence([[2.0], [0.0]])).accepted
    assert dm.update(np.zeros(1), CommandSequence([[0.3], [0.0]])).accepted
    assert float(dm.step()[0]) == 0.3


# --- The execution loop -----------------------------------------------------------


def _hang(*_):
    time.sleep(30)


FAULTY_ACS = {
    "raises": lambda x: 1 / 0,
    "nan": lambda x: np.array([np.nan]),
    "wrong_shape": lambda x: np.zeros(3),
    "string": lambda x: "left",
    "hangs": _hang,
}


@pytest.mark.parametrize("name", sorted(FAULTY_ACS))
def test_faulty_ac_is_logged_not_raised(name):
    plant = cart_plant()
    dm = DecisionModule(SimulationChecker(plant, cart_spec(), AtRest()), CommandSequence([[0.0]]))
    bsa = BlackBoxSimplex(plant, FAULTY_ACS[name], braking_lbc, dm, ac_deadline=0.2)
    record = bsa.step(np.array([1.0, 0.0]))
    assert record.fault
    assert record.decision is None
    assert record.source == "stored"
    assert np.array_equal(record.x_next, [1.0, 0.0])


FAULTY_LBCS = {
    "raises": lambda x, z: 1 / 0,
    "nan": lambda x, z: [z, [np.nan]],
    "not_starting_with_z": lambda x, z: [[0.0], [0.0]],
    "wrong_width": lambda x, z: np.zeros((2, 2)),
    "empty": lambda x, z: np.zeros((0, 1)),
    "hangs": _hang,
}


@pytest.mark.parametrize("name", sorted(FAULTY_LBCS))
def test_faulty_lbc_is_logged_not_raised(name):
    plant = cart_plant()
    dm = DecisionModule(SimulationChecker(plant, cart_spec(), AtRest()), CommandSequence([[0.0]]))
    bsa = BlackBoxSimplex(plant, lambda x: np.array([0.5]), FAULTY_LBCS[name], dm, lbc_deadline=0.2)
    record = bsa.step(np.array([1.0, 0.0]))
    assert record.fault, name
    assert record.source == "stored"


def test_process_isolation_survives_crash_and_hang():
    import os

    calls = {"n": 0}

    def ac(x):
        calls["n"] += 1
        if x[0] > 2.0 and x[0] < 2.5:
            os._exit(3)  # crash the worker process
        return np.array([0.5])

    def lbc(x, z):
        if 3.0 < x[0] < 3.6:
            time.sleep(30)
        return braking_lbc(x, z)

    plant = cart_plant()
    dm = DecisionModule(SimulationChecker(plant, cart_spec(), AtRest()), CommandSequence([[0.0]]))
    with BlackBoxSimplex(plant, ac, lbc, dm, ac_deadline=2.0, lbc_deadline=0.5, isolation="process") as bsa:
        trace = bsa.run(np.array([1.0, 0.0]), steps=40)
        restarts = bsa._runner.restarts  # type: ignore[union-attr]
    assert np.all(trace.margins >= 0)
    assert any("died" in f for f in trace.faults)
    assert any("deadline" in f for f in trace.faults)
    assert restarts >= 2
    assert trace.transparency > 0.5


def test_demo_is_safe_rejects_and_round_trips(tmp_path):
    bsa, x0 = demo_system()
    trace = bsa.run(x0, 80)
    assert np.all(trace.margins >= 0)
    assert len(trace.rejections) >= 1
    assert 0.5 < trace.transparency < 1.0
    for suffix in (".npz", ".json"):
        path = tmp_path / f"trace{suffix}"
        trace.save(path)
        again = Trace.load(path)
        assert np.array_equal(again.states, trace.states)
        assert again.sources == trace.sources
        assert again.reasons == trace.reasons
    assert "rejections" in trace.summary()


def test_check_result_requires_evidence():
    with pytest.raises(InvalidArgument, match="certificate"):
        CheckResult(Verdict.SAFE, "trust me")
    with pytest.raises(InvalidArgument, match="counterexample"):
        CheckResult(Verdict.UNSAFE, "it is bad")


def test_command_spec_rejects_out_of_bound_commands_in_checker_and_kernel():
    plant = FunctionPlant(lambda x, u, w: x + u, state_dim=1, command_dim=1)
    spec = SafetySpec({"below_one": lambda x: 1.0 - x[0]})
    bound = SafetySpec({"accel": lambda u: 0.5 - abs(u[0])})
    checker = SimulationChecker(plant, spec, AtRest(), command_spec=bound)
    result = checker.check(np.zeros(1), CommandSequence([[0.6], [-0.6], [0.0]]))
    assert result.verdict is Verdict.UNSAFE
    assert result.counterexample.constraint == "command:accel"
    ok = checker.check(np.zeros(1), CommandSequence([[0.5], [0.0]]))
    forged = RolloutCertificate(
        x0=ok.certificate.x0, commands=np.array([[0.6], [-0.6], [0.0]]),
        margins=np.zeros(4), terminal=ok.certificate.terminal,
    )
    assert kernel.check(forged, checker.problem).verdict is Verdict.UNSAFE


def test_linear_plant_refuses_to_overflow_silently():
    from bbverify import LinearPlant

    plant = LinearPlant([[1.0]], [[1e10]])
    with pytest.raises(InvalidArgument, match="overflowed"):
        plant.step(np.zeros(1), np.array([1e300]))
