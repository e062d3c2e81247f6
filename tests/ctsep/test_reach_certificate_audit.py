"""Audit of the reachability kernel against issue #14's classes 1 and 2.

Class 1: every assumption parameter comes from the trusted problem (``ReachSpec``),
never from the certificate. Class 2: every certificate field is validated (real,
finite, exact shape), raw numpy errors become ``MalformedCertificate``, and every
acceptance test fails on NaN. The attacks run against an *unsafe* subject (agents on
a circle of radius 3.337: a replayed collision exists), so a SAFE verdict for any
mutant would be a soundness bug.
"""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from bbverify import Verdict, kernel
from bbverify.certificates import from_dict, to_dict
from bbverify.errors import InvalidArgument, MalformedCertificate
from bbverify.kernel.reach_certificate import ReachSpec
from bbverify.reachability_checker import ReachabilityChecker, robot_scene
from reach.reachability import BlockReachSequence

FIELDS = ("x0", "commands", "separation_method", "separation_directions", "terminal_directions",
          "margins", "segment_directions")


@pytest.fixture(scope="module")
def honest():
    checker, x, proposal = robot_scene("A", radius=3.338)
    result = checker.check(x, proposal)
    assert result.verdict is Verdict.SAFE
    return checker, result.certificate


@pytest.fixture(scope="module")
def unsafe(honest):
    """The honest certificate's claims, transplanted onto the unsafe subject."""
    checker, cert = honest
    bad_checker, x, proposal = robot_scene("A", radius=3.337)
    assert bad_checker.check(x, proposal).verdict is Verdict.UNSAFE
    forged = dataclasses.replace(cert, x0=x, commands=proposal.commands)
    return checker, forged


def verdict(cert, problem):
    """The kernel's verdict, or "malformed"; any other exception fails the test."""
    try:
        return kernel.check(cert, problem).verdict
    except MalformedCertificate:
        return "malformed"


def test_the_honest_certificate_passes_and_the_transplant_does_not(honest, unsafe):
    checker, cert = honest
    assert kernel.check(cert, checker.problem).verdict is Verdict.SAFE
    assert verdict(unsafe[1], checker.problem) is not Verdict.SAFE


@pytest.mark.parametrize("name", FIELDS)
@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_nonfinite_entry_in_any_field_is_malformed(honest, name, bad):
    checker, cert = honest
    arr = np.array(getattr(cert, name), dtype=np.float64)
    arr.flat[arr.size // 2] = bad
    with pytest.raises(MalformedCertificate):
        kernel.check(dataclasses.replace(cert, **{name: arr}), checker.problem)


@pytest.mark.parametrize("name", FIELDS)
@pytest.mark.parametrize("bad", [
    None, "1.0", {"a": 1}, [[1.0, 2.0], [3.0]], 1 + 2j, object(), True,
])
def test_wrong_types_are_malformed_never_raw_errors(honest, name, bad):
    """Strings, dicts, ragged lists, complex numbers, objects and bools: only
    MalformedCertificate, never ValueError/TypeError/OverflowError."""
    checker, cert = honest
    with pytest.raises(MalformedCertificate):
        kernel.check(dataclasses.replace(cert, **{name: bad}), checker.problem)


@pytest.mark.parametrize("name", FIELDS)
def test_typed_arrays_of_the_right_shape_but_wrong_kind_are_malformed(honest, name):
    checker, cert = honest
    arr = np.asarray(getattr(cert, name))
    for dtype in (np.bool_, np.complex128, np.str_, object):
        with pytest.raises(MalformedCertificate):
            kernel.check(dataclasses.replace(cert, **{name: arr.astype(dtype)}), checker.problem)


@pytest.mark.parametrize("code", [1.5, 3, -1, 2**40])
def test_tier_codes_must_be_integers_in_range(honest, code):
    checker, cert = honest
    method = np.array(cert.separation_method, dtype=np.float64)
    method[0, 0] = code
    with pytest.raises(MalformedCertificate):
        kernel.check(dataclasses.replace(cert, separation_method=method), checker.problem)


def test_json_null_loads_as_nan_and_is_malformed(honest):
    checker, cert = honest
    data = json.loads(json.dumps(to_dict(cert)))
    data["terminal_directions"]["__array__"][0][0] = None
    with pytest.raises(MalformedCertificate):
        kernel.check(from_dict(data), checker.problem)
    data = json.loads(json.dumps(to_dict(cert)))
    data["segment_directions"]["dtype"] = "object"
    with pytest.raises(MalformedCertificate):
        kernel.check(from_dict(data), checker.problem)


def test_round_trip_keeps_the_verdict(honest):
    checker, cert = honest
    again = from_dict(json.loads(json.dumps(to_dict(cert))))
    assert kernel.check(again, checker.problem).verdict is Verdict.SAFE


mutation = st.sampled_from(FIELDS).flatmap(lambda name: st.tuples(st.just(name), st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([0.0, -0.0, 1e308, -1e308, 1e-308, 5e-324, 2.0, -1.0]),
    st.integers(-3, 3),
)))


@given(st.lists(mutation, min_size=1, max_size=4), st.integers(0, 10**6))
@settings(max_examples=150, deadline=None)
def test_mutants_of_an_unsafe_subject_are_never_safe(unsafe_mutable, mutations, pos):
    """Any value in any entry of any claim field (the subject kept): never SAFE, and
    nothing but MalformedCertificate escapes."""
    checker, cert = unsafe_mutable
    changes = {}
    for name, value in mutations:
        if name in ("x0", "commands"):
            continue  # the subject: changing it changes the question
        arr = np.array(changes.get(name, getattr(cert, name)), dtype=np.float64)
        arr.flat[pos % arr.size] = value
        changes[name] = arr
    assert verdict(dataclasses.replace(cert, **changes), checker.problem) is not Verdict.SAFE


@pytest.fixture(scope="module")
def unsafe_mutable(unsafe):
    return unsafe


def test_certificate_claims_cannot_loosen_the_problem(unsafe, honest):
    """Class 1: margins are informative; separation, horizon cap and the limits
    come from the problem."""
    checker, cert = unsafe
    huge = dataclasses.replace(cert, margins=np.full_like(np.asarray(cert.margins), 1e300))
    assert verdict(huge, checker.problem) is not Verdict.SAFE
    # A continuous problem demands segment claims; dropping them is malformed.
    h_checker, h_cert = honest
    with pytest.raises(MalformedCertificate, match="segment_directions"):
        kernel.check(dataclasses.replace(h_cert, segment_directions=None), h_checker.problem)
    # The horizon cap is the problem's.
    spec = h_checker.spec
    capped = ReachabilityChecker(spec.system, spec.initial, spec.disturbance, d_min=spec.d_min,
                                 v_max=spec.v_max, a_max=spec.a_max, persistent_disturbance=False)
    object.__setattr__(capped.spec, "max_horizon", 5)
    result = kernel.check(h_cert, capped.problem)
    assert result.verdict is Verdict.UNKNOWN
    assert "max_horizon" in result.reason


@pytest.mark.parametrize("method", ["radius_separation_at", "segment_radius_separation_at", "max_norm_upper",
                                    "min_projection_at", "pair_min_projection", "exact_pair_distance",
                                    "segment_direction_bound"])
def test_every_acceptance_test_fails_on_nan(honest, monkeypatch, method):
    """NaN from any bound the kernel computes must fail its comparison, not pass it.

    Box pruning (larger scenes) could prove pairs without the tiers, so the boxes are
    made useless (infinite) first: every tier then has to carry its proof. NaN boxes
    never prune (tests/reach/test_reach_pruning.py)."""
    checker, cert = honest
    if method not in ("max_norm_upper", "min_projection_at"):
        def no_boxes(self, dims):
            shape = (self.horizon + 1, self.n_agents, 2)
            return np.full(shape, -np.inf), np.full(shape, np.inf)

        monkeypatch.setattr(BlockReachSequence, "position_boxes", no_boxes)
    original = getattr(BlockReachSequence, method)

    def poisoned(self, *args, **kwargs):
        out = original(self, *args, **kwargs)
        if isinstance(out, tuple):
            return tuple(np.full_like(np.asarray(o, dtype=np.float64), np.nan) for o in out)
        return np.full_like(np.array(out, dtype=np.float64), np.nan)

    monkeypatch.setattr(BlockReachSequence, method, poisoned)
    if method in ("pair_min_projection", "exact_pair_distance", "segment_direction_bound"):
        # Only consulted for tier-1/2 claims: force every claim onto that tier, and
        # make the radius bounds useless so that the claim has to carry the proof.
        tier = 1 if method == "pair_min_projection" else 2
        cert = dataclasses.replace(cert, separation_method=np.full_like(np.asarray(cert.separation_method), tier),
                                   separation_directions=np.ones_like(np.asarray(cert.separation_directions)),
                                   segment_directions=np.ones_like(np.asarray(cert.segment_directions)))
        monkeypatch.setattr(BlockReachSequence, "radius_separation_at",
                            lambda self, ks, ia, ja, dims: np.zeros(len(ks)))
        monkeypatch.setattr(BlockReachSequence, "segment_radius_separation_at",
                            lambda self, ks, ia, ja, dims: np.zeros(len(ks)))
    assert kernel.check(cert, checker.problem).verdict is not Verdict.SAFE


@pytest.mark.parametrize(("name", "value"), [
    ("d_min", float("nan")), ("d_min", "1.7"), ("d_min", True), ("v_max", float("inf")), ("a_max", -1.0),
    ("separation", "between"), ("max_horizon", 0), ("max_horizon", 2.5), ("persistent_disturbance", "no"),
])
def test_reach_spec_rejects_bad_parameters(honest, name, value):
    spec = honest[0].spec
    kwargs = {"system": spec.system, "initial": spec.initial, "disturbance": spec.disturbance,
              "d_min": 1.7, "v_max": 2.0, "a_max": 1.5, name: value}
    with pytest.raises(InvalidArgument, match=name):
        ReachSpec(**kwargs)


def test_producer_respects_the_horizon_cap_and_plans_are_bounded():
    from bbverify import CommandSequence
    from bbverify.kernel.reach_certificate import PLAN_CACHE

    checker, x, _ = robot_scene("A")
    spec = checker.spec
    long = CommandSequence(np.zeros((spec.max_horizon + 1, 14)))
    result = checker.check(x, long)
    assert result.verdict is Verdict.UNKNOWN
    assert "max_horizon" in result.reason
    for k in range(1, 2 * PLAN_CACHE + 2):
        spec.plan(k)
    assert len(spec._plans) <= PLAN_CACHE
