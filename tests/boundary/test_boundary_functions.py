"""The boundary's functions on their own: what comes out is plain, fresh and exact."""

from __future__ import annotations

import dataclasses
from fractions import Fraction

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from bbverify import (
    AtRestCertificate,
    CheckResult,
    CommandSequence,
    Counterexample,
    InvalidArgument,
    MalformedCertificate,
    RolloutCertificate,
)

from .conftest import line_checker

SLOT = CommandSequence.__dict__["_commands"]


def _b():
    from bbverify import boundary

    return boundary


finite = st.floats(-1e6, 1e6, allow_nan=False)


@settings(max_examples=50, deadline=None)
@given(arr=hnp.arrays(np.float64, hnp.array_shapes(min_dims=2, max_dims=2, min_side=1, max_side=5), elements=finite),
       fortran=st.booleans())
def test_trusted_sequence_is_exact_fresh_c_contiguous_and_read_only(arr, fortran):
    src = np.asfortranarray(arr) if fortran else arr
    for value in (src, CommandSequence(src), src.tolist()):
        t = _b().trusted_sequence(value, arr.shape[1])
        inner = SLOT.__get__(t)
        assert type(t) is CommandSequence
        assert type(inner) is np.ndarray
        assert inner.dtype == np.float64
        assert inner.flags.c_contiguous
        assert not inner.flags.writeable
        assert not np.shares_memory(inner, src)
        assert np.array_equal(inner, arr)


@pytest.mark.parametrize(
    "value",
    [np.array([[0.1]], dtype=object), np.array([["a"]]), np.array([[1 + 2j]]), None, "0.1", {"a": 1}],
    ids=["object", "str-array", "complex", "none", "str", "dict"],
)
def test_trusted_sequence_refuses_non_numeric_data(value):
    with pytest.raises(InvalidArgument):
        _b().trusted_sequence(value, 1)


def test_trusted_command_and_state_are_fresh_copies():
    src = np.array([1.0, 2.0])
    for fn in (lambda v: _b().trusted_command(v, 2), lambda v: _b().trusted_state(v, 2)):
        out = fn(src)
        assert not np.shares_memory(out, src)
        assert not out.flags.writeable
        out.flags.writeable = True  # it owns its data: writing changes only the copy
        out[0] = 9.0
        assert src[0] == 1.0


def _honest():
    result = line_checker().check(np.zeros(1), CommandSequence([[0.3], [-0.3], [0.0]]))
    assert result.is_safe
    return result


def test_honest_certificate_round_trips_field_by_field():
    cert = _honest().certificate
    canon = _b().trusted_certificate(cert)
    assert type(canon) is RolloutCertificate
    assert type(canon.terminal) is AtRestCertificate
    for f in dataclasses.fields(cert):
        a, b = getattr(cert, f.name), getattr(canon, f.name)
        if isinstance(a, np.ndarray):
            assert np.array_equal(a, b)
            assert not np.shares_memory(a, b)
            assert not b.flags.writeable


@pytest.mark.parametrize(
    "field_value",
    [np.array([0.0], dtype=object), {"x": 1}, object(), np.zeros(1).view(np.matrix), set()],
    ids=["object-dtype", "dict", "object", "ndarray-subclass", "set"],
)
def test_certificate_fields_that_are_not_plain_data_are_malformed(field_value):
    cert = dataclasses.replace(_honest().certificate, margins=field_value)
    with pytest.raises(MalformedCertificate):
        _b().trusted_certificate(cert)


def test_forged_fraction_is_malformed_and_honest_fraction_survives():
    cert = dataclasses.replace(_honest().certificate, tolerance=Fraction(1, 3))
    assert _b().trusted_certificate(cert).tolerance == Fraction(1, 3)
    forged = Fraction.__new__(Fraction)
    Fraction.__dict__["_numerator"].__set__(forged, 1.5)
    Fraction.__dict__["_denominator"].__set__(forged, 1)
    with pytest.raises(MalformedCertificate):
        _b().trusted_certificate(dataclasses.replace(cert, tolerance=forged))


def test_nested_certificate_must_be_exact_too():
    class Sub(AtRestCertificate):
        pass

    cert = _honest().certificate
    fake_terminal = Sub(state=cert.terminal.state, command=cert.terminal.command)
    with pytest.raises(MalformedCertificate):
        _b().trusted_certificate(dataclasses.replace(cert, terminal=fake_terminal))


def test_trusted_result_rebuilds_every_field():
    honest = _honest()
    canon = _b().trusted_result(honest)
    assert type(canon) is CheckResult
    assert canon.verdict is honest.verdict
    assert canon.certificate is not honest.certificate
    cex = Counterexample(2, "below_one", -0.5, np.array([1.5]))
    unsafe = _b().trusted_result(CheckResult.unsafe(cex))
    assert type(unsafe.counterexample) is Counterexample
    assert not np.shares_memory(unsafe.counterexample.state, cex.state)


def test_hand_built_result_without_fields_is_malformed():
    with pytest.raises(MalformedCertificate):
        _b().trusted_result(object.__new__(CheckResult))
