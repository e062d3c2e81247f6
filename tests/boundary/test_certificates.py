"""An attacker's notebook, part 2: checkers' results and certificates (issue #13, class 2).

A non-kernel checker is untrusted, and so is every certificate until the kernel has
re-derived it. Each attack below hands the decision module a result or certificate
that misbehaves when read; each test asserts the unsafe proposal is not accepted and
the stored sequence stays a trusted copy.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from bbverify import (
    CheckResult,
    CommandSequence,
    DecisionModule,
    MalformedCertificate,
    RolloutCertificate,
    Verdict,
    kernel,
)

from .conftest import UNSAFE, assert_trusted_store, line_checker

UNSAFE_SEQ = CommandSequence([[UNSAFE], [0.0]])
SAFE_SEQ = CommandSequence([[0.0]])


def honest_certificate(x, seq) -> RolloutCertificate:
    result = line_checker().check(np.asarray(x, dtype=float), seq)
    assert result.is_safe
    return result.certificate


class FlipFlop:
    """A field that answers with ``first`` on its first read and ``later`` afterwards."""

    def __init__(self, first, later):
        self.first, self.later, self.reads = np.asarray(first), np.asarray(later), 0

    def __array__(self, dtype=None, copy=None):
        self.reads += 1
        out = self.first if self.reads == 1 else self.later
        return out if dtype is None else out.astype(dtype)


def lying_certificate(x):
    """Subject: the unsafe sequence (first read); claims: the safe one (later reads)."""
    cert = honest_certificate(x, SAFE_SEQ)
    return dataclasses.replace(cert, commands=FlipFlop(UNSAFE_SEQ.commands, SAFE_SEQ.commands))


def _kernel_accepts(cert, x, commands) -> bool:
    try:
        return kernel.check_proposal(cert, line_checker().problem, np.asarray(x, float), commands).is_safe
    except MalformedCertificate:
        return False


def test_time_of_check_time_of_use_certificate_is_not_accepted_by_the_kernel():
    assert not _kernel_accepts(lying_certificate(np.zeros(1)), np.zeros(1), UNSAFE_SEQ.commands)


class ReplayChecker:
    """Returns a result built by ``make(x)`` for every proposal."""

    def __init__(self, make):
        self.make = make
        self.problem = line_checker().problem

    def check(self, x, proposal):
        return self.make(x)


def _dm(make, **kwargs):
    return DecisionModule(ReplayChecker(make), CommandSequence([[0.0]]), **kwargs)


@pytest.mark.parametrize("deadline", [None, 1.0])
def test_time_of_check_time_of_use_certificate_is_not_accepted_by_the_dm(deadline):
    dm = _dm(lambda x: CheckResult.safe(lying_certificate(x), 0.0), deadline=deadline)
    decision = dm.update(np.zeros(1), UNSAFE_SEQ)
    assert not decision.accepted
    assert float(dm.step()[0]) == 0.0
    assert_trusted_store(dm)


class FakeClass:
    """Claims to be a CheckResult through ``__class__``."""

    def __init__(self, real):
        self.verdict, self.reason, self.certificate = real.verdict, real.reason, real.certificate
        self.counterexample, self.min_margin = None, real.min_margin

    @property
    def __class__(self):
        return CheckResult


class SubResult(CheckResult):
    pass


def _hand_built_safe_without_certificate(x):
    r = object.__new__(CheckResult)
    for name, value in (("verdict", Verdict.SAFE), ("reason", "trust me"), ("certificate", None),
                        ("counterexample", None), ("min_margin", 1.0)):
        object.__setattr__(r, name, value)
    return r


@pytest.mark.parametrize(
    "make",
    [
        lambda x: FakeClass(CheckResult.safe(honest_certificate(x, CommandSequence([[0.3], [0.0]])), 0.0)),
        lambda x: SubResult(Verdict.SAFE, "sub", honest_certificate(x, CommandSequence([[0.3], [0.0]]))),
        _hand_built_safe_without_certificate,
    ],
    ids=["fake-class", "subclass", "hand-built"],
)
def test_results_that_are_not_exactly_a_check_result_are_rejections(make):
    dm = _dm(make)
    decision = dm.update(np.zeros(1), CommandSequence([[0.3], [0.0]]))  # must not raise
    assert not decision.accepted
    assert decision.reason.startswith("check returned"), decision.reason
    assert decision.result is None or type(decision.result) is CheckResult
    assert_trusted_store(dm)


class CertSubclass(RolloutCertificate):
    pass


def test_certificate_subclass_is_malformed():
    from bbverify.boundary import trusted_certificate

    cert = honest_certificate(np.zeros(1), SAFE_SEQ)
    sub = CertSubclass(**{f.name: getattr(cert, f.name) for f in dataclasses.fields(cert)})
    with pytest.raises(MalformedCertificate):
        trusted_certificate(sub)
    with pytest.raises(MalformedCertificate):
        kernel.check(sub, line_checker().problem)


def test_checker_writing_to_the_state_cannot_change_what_the_kernel_checks():
    """decide() gives the checker its own copy of x: re-enabling writes changes only it."""

    class Rewriter:
        problem = line_checker().problem

        def check(self, x, proposal):
            try:
                x.flags.writeable = True
                x[0] = -0.9  # now the unsafe-looking proposal is safe "from here"
            except ValueError:
                pass
            return line_checker().check(np.array(x), proposal)

    dm = DecisionModule(Rewriter(), CommandSequence([[0.0]]))
    decision = dm.update(np.array([0.5]), CommandSequence([[0.9], [0.0]]))
    assert not decision.accepted


@settings(max_examples=30, deadline=None)
@given(reads_before_flip=st.integers(1, 6), field=st.sampled_from(["x0", "commands", "margins"]))
def test_any_field_that_changes_between_reads_is_never_accepted(reads_before_flip, field):
    """Whatever read the lie starts at, the kernel never accepts the unsafe sequence."""
    x = np.zeros(1)
    honest = honest_certificate(x, SAFE_SEQ)
    truth = {"x0": x, "commands": UNSAFE_SEQ.commands, "margins": honest.margins}[field]
    lie = getattr(honest, field)

    class Flip:
        reads = 0

        def __array__(self, dtype=None, copy=None):
            Flip.reads += 1
            out = np.asarray(truth if Flip.reads <= reads_before_flip else lie)
            return out if dtype is None else out.astype(dtype)

    cert = dataclasses.replace(honest, **{field: Flip()})
    assert not _kernel_accepts(cert, x, UNSAFE_SEQ.commands)
