"""Class 2 of issue #14 at load time, and the float-plant check of the Lyapunov kernel."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from bbverify import kernel
from bbverify.certificates import (
    AtRestCertificate,
    RolloutCertificate,
    from_dict,
    load_certificate,
    to_dict,
)
from bbverify.errors import MalformedCertificate
from bbverify.kernel.divergence import DivergenceCertificate


def _rollout() -> RolloutCertificate:
    term = AtRestCertificate(state=np.zeros(2), command=np.zeros(1))
    return RolloutCertificate(x0=np.zeros(2), commands=np.zeros((1, 1)), margins=np.ones(2),
                              terminal=term)


@pytest.mark.parametrize("value", [None, math.nan, math.inf, "1.0", [1.0, 2.0], {"__float__": "nan"}])
def test_bad_scalar_fields_are_malformed_at_load(value):
    data = to_dict(_rollout())
    data["tolerance"] = value
    with pytest.raises(MalformedCertificate):
        from_dict(data)


@pytest.mark.parametrize("entry", [None, math.nan, math.inf, -math.inf])
def test_non_finite_array_entries_are_malformed_at_load(entry, tmp_path):
    data = to_dict(DivergenceCertificate(state=np.zeros(8), command=np.zeros(4),
                                         witnesses=np.array([[1.0, 0.0]])))
    data["witnesses"]["__array__"][0][0] = entry
    with pytest.raises(MalformedCertificate):
        from_dict(data)
    path = tmp_path / "c.json"
    path.write_text(json.dumps(data))
    with pytest.raises(MalformedCertificate):
        load_certificate(path)


@pytest.mark.parametrize("dtype", ["object", "<U3", "complex128", "datetime64[s]"])
def test_non_numeric_dtypes_are_malformed(dtype):
    data = to_dict(_rollout())
    data["x0"]["dtype"] = dtype
    with pytest.raises(MalformedCertificate):
        from_dict(data)


def test_bad_shapes_and_nested_kinds_are_malformed():
    data = to_dict(_rollout())
    data["x0"]["shape"] = [3, 5]
    with pytest.raises(MalformedCertificate):
        from_dict(data)
    data = to_dict(_rollout())
    data["terminal"]["kind"] = 7
    with pytest.raises(MalformedCertificate):
        from_dict(data)


def test_informative_infinite_margins_still_load():
    cert = RolloutCertificate(x0=np.zeros(2), commands=np.zeros((1, 1)), margins=np.array([np.inf, 1.0]),
                              terminal=AtRestCertificate(state=np.zeros(2), command=np.zeros(1)))
    assert isinstance(from_dict(to_dict(cert)), RolloutCertificate)


def test_lyapunov_kernel_requires_contraction_beyond_float_rounding():
    pytest.importorskip("cvxpy")
    from bbverify.kernel.lyapunov import (
        LyapunovBounds,
        float_step_factor,
        linear_problem,
    )
    from bbverify.lyapunov import synthesize_lyapunov
    from bbverify.lyapunov.scene import double_integrator

    system = double_integrator()
    cert = synthesize_lyapunov(system)
    problem = linear_problem(system, np.asarray(cert.K))
    result = kernel.check(cert, problem)
    assert result.is_safe
    assert "iterated float plant" in result.reason
    P, K = np.asarray(cert.P), np.asarray(cert.K)
    # Without strict contraction the float iteration is not covered.
    flat = LyapunovBounds(p_min=1.0, invariance=0.0, state=np.ones(1), inputs=np.ones(1))
    assert float_step_factor(system, P, K, cert.level, flat) == math.inf


def test_optional_arrays_left_out_round_trip():
    # A hold certificate whose proposal has no open-loop prefix carries no segment
    # directions (None): serialising and loading it must give back the same
    # certificate, not a "malformed" refusal of an honest one.
    from .test_certificate_mutation import case

    cert = case("reach_hold").cert
    assert cert.segment_directions is None
    again = from_dict(to_dict(cert))
    assert again.segment_directions is None
    assert np.array_equal(again.commands, cert.commands)
