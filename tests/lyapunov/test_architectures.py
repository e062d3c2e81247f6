"""Use 1 (BSA with the Lyapunov terminal certificate) and use 2 (classical Simplex):
certificates re-check, forgeries fail, adversarial ACs never cause a violation."""

from __future__ import annotations

import time
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings

from bbverify import CommandSequence, InvalidArgument, kernel
from bbverify.kernel.lyapunov import LyapunovRolloutCertificate
from bbverify.lyapunov import EllipsoidLBC, LyapunovChecker
from bbverify.lyapunov.scene import Scene, TrackingAC
from bbverify.plant import FeedbackModePlant
from bbverify.simplex import SOURCE_BASELINE, ClassicalSimplex
from bbverify.testing import adversarial_acs, adversarial_lbcs, assert_safe_execution


@pytest.fixture(scope="module")
def scene():
    return Scene.build()


def _choices(plant):
    return [plant.engage, plant.open_loop([1.0]), plant.open_loop([-1.0]), plant.open_loop([0.0]),
            plant.open_loop([0.7])]


def test_checker_certificate_rechecks_for_its_own_proposal(scene):
    x = np.array([0.3, 0.8])
    proposal = scene.lbc(x, scene.plant.open_loop([1.0]))
    result = scene.checker.check(x, proposal)
    assert result.is_safe, result.reason
    assert isinstance(result.certificate, LyapunovRolloutCertificate)
    again = kernel.check_proposal(result.certificate, scene.checker.problem, x, proposal.commands)
    assert again.is_safe, again.reason


def test_rollout_may_leave_the_ellipsoid_but_not_the_box(scene):
    """BSA's recoverable set is larger than E: a state outside E is certified."""
    x = np.array([0.6, 0.8])  # outside E; braking at a = -1 stops before p = 1
    assert not scene.checker.contains(x)
    proposal = scene.lbc(x, scene.plant.open_loop([-1.0]))
    assert scene.checker.check(x, proposal).is_safe


def test_forged_rollouts_are_rejected(scene):
    x = np.array([0.3, 0.8])
    plant, problem = scene.plant, scene.checker.problem
    cert = scene.checker.check(x, scene.lbc(x, plant.open_loop([1.0]))).certificate
    # Not engaging at the end: the last command would repeat open loop forever.
    no_engage = np.array(cert.commands)
    no_engage[-1] = plant.open_loop([0.0])
    assert kernel.check(replace(cert, commands=no_engage), problem).verdict.name == "UNKNOWN"
    # Engaging too early: the final state is outside E.
    early = np.array([plant.open_loop([1.0]), plant.engage])
    r = kernel.check(replace(cert, commands=early), problem)
    assert not r.is_safe
    # A mode that is neither 0 nor 1.
    odd = np.array(cert.commands)
    odd[0, 1] = 0.5
    assert kernel.check(replace(cert, commands=odd), problem).verdict.name == "UNKNOWN"
    # An input beyond its bound is a replayed violation.
    big = np.array(cert.commands)
    big[0] = plant.open_loop([1.5])
    assert kernel.check(replace(cert, commands=big), problem).verdict.name == "UNSAFE"
    # A forged ellipsoid (level too large) inside the rollout certificate.
    forged = replace(cert, lyapunov=replace(cert.lyapunov, level=cert.lyapunov.level * 2))
    assert not kernel.check(forged, problem).is_safe
    # The certificate is about another state.
    assert not kernel.check_proposal(cert, problem, x + 1e-9, cert.commands).is_safe


def test_rollout_against_another_feedback_is_unknown(scene):
    x = np.array([0.1, 0.1])
    cert = scene.checker.check(x, CommandSequence([scene.plant.engage])).certificate
    problem = scene.checker.problem
    other = kernel.Problem(FeedbackModePlant(scene.system.A, scene.system.B, [[-1.0, -1.0]]),
                           problem.spec, extra=problem.extra)
    assert kernel.check(cert, other).verdict.name == "UNKNOWN"


def test_checker_refuses_an_unchecked_certificate(scene):
    with pytest.raises(InvalidArgument, match="re-check"):
        LyapunovChecker(scene.system, replace(scene.certificate, level=5.0))


def test_classical_simplex_refuses_a_forged_certificate(scene):
    with pytest.raises(InvalidArgument, match="re-check"):
        ClassicalSimplex(scene.plant, lambda x: scene.plant.engage,
                         replace(scene.certificate, state_margin=1.0), scene.system)


def test_classical_simplex_needs_x0_in_the_ellipsoid(scene):
    cs = scene.classical(lambda x: scene.plant.engage)
    with pytest.raises(InvalidArgument, match="ellipsoid"):
        cs.run(np.array([0.99, 0.99]), 3)


def test_classical_simplex_switches_and_switches_back(scene):
    plant = scene.plant
    trace = scene.classical(TrackingAC(plant, 0)).run(scene.x0, 120)
    src = trace.sources
    assert "advanced" in src
    assert SOURCE_BASELINE in src
    # reverse switching: the AC gets control back after the baseline acted
    first = src.index(SOURCE_BASELINE)
    assert "advanced" in src[first:]


def test_hanging_or_garbage_ac_gets_the_baseline(scene):
    plant = scene.plant
    calls = {"n": 0}

    def ac(x):
        calls["n"] += 1
        if calls["n"] == 1:
            time.sleep(0.3)
        if calls["n"] == 2:
            return np.array([np.nan, 0.0])
        if calls["n"] == 3:
            raise RuntimeError("boom")
        return [1.0, 2.0, 3.0]

    cs = ClassicalSimplex(plant, ac, scene.certificate, scene.system, ac_deadline=0.05)
    trace = cs.run(scene.x0, 4)
    assert trace.sources == (SOURCE_BASELINE,) * 4
    assert all(trace.faults)


@settings(max_examples=25, deadline=None)
@given(ac=adversarial_acs(2, bounds=(-1.0, 1.0), choices=None, max_script=6))
def test_classical_simplex_never_violates_with_adversarial_acs(scene, ac):
    _run_classical(scene, ac)


@settings(max_examples=25, deadline=None)
@given(data=adversarial_acs(2, bounds=(-1.0, 1.0), choices=[
    np.array([0.0, 1.0]), np.array([1.0, 0.0]), np.array([-1.0, 0.0]), np.array([0.5, 0.0])]))
def test_classical_simplex_never_violates_with_adversarial_choices(scene, data):
    _run_classical(scene, data)


def _run_classical(scene, ac):
    trace = scene.classical(ac).run(scene.x0, 30)
    P, level = np.asarray(scene.certificate.P), scene.certificate.level
    for x in trace.states:
        assert np.all(scene.system.state_margins(x) >= 0)
        assert float(x @ P @ x) <= level * (1 + 1e-9)
    for x, u in zip(trace.states, trace.commands):
        assert np.all(np.abs(scene.plant.applied_input(x, u)) <= scene.system.umax + 1e-12)


@settings(max_examples=25, deadline=None)
@given(
    ac=adversarial_acs(2, bounds=(-1.0, 1.0), choices=[
        np.array([0.0, 1.0]), np.array([1.0, 0.0]), np.array([-1.0, 0.0])]),
    lbc=adversarial_lbcs(2, bounds=(-1.0, 1.0), choices=[np.array([0.0, 1.0]), np.array([0.3, 0.0])],
                         good=None),
)
def test_bsa_never_violates_with_adversarial_controllers(scene, ac, lbc):
    bsa = scene.bsa(ac)
    bsa = type(bsa)(scene.plant, ac, lbc, bsa.dm)
    records = assert_safe_execution(bsa, scene.x0, 25, problem=scene.checker.problem)
    for r in records:
        assert np.all(np.abs(scene.plant.applied_input(r.x, r.u)) <= scene.system.umax + 1e-12)


@settings(max_examples=20, deadline=None)
@given(ac=adversarial_acs(2, bounds=(-1.0, 1.0), choices=[np.array([1.0, 0.0]), np.array([-1.0, 0.0])]))
def test_bsa_with_the_ellipsoid_lbc_never_violates(scene, ac):
    records = assert_safe_execution(scene.bsa(ac), scene.x0, 25, problem=scene.checker.problem)
    for r in records:
        assert np.all(np.abs(scene.plant.applied_input(r.x, r.u)) <= scene.system.umax + 1e-12)


def test_bsa_is_at_least_as_transparent_as_classical_simplex(scene):
    for seed in range(3):
        ct = scene.classical(TrackingAC(scene.plant, seed)).run(scene.x0, 100)
        bt = scene.bsa(TrackingAC(scene.plant, seed)).run(scene.x0, 100)
        assert bt.transparency >= ct.transparency
        assert np.all(bt.margins >= 0)
        assert np.all(ct.margins >= 0)


def test_lbc_validates_its_arguments(scene):
    with pytest.raises(InvalidArgument):
        EllipsoidLBC(scene.plant, scene.certificate, [1.0, 2.0])
    with pytest.raises(InvalidArgument):
        EllipsoidLBC("plant", scene.certificate, [1.0])  # type: ignore[arg-type]


def test_feedback_mode_plant_rejects_bad_commands(scene):
    plant = scene.plant
    with pytest.raises(InvalidArgument, match="mode"):
        plant.step(np.zeros(2), np.array([0.0, 0.5]))
    with pytest.raises(InvalidArgument, match="engage"):
        plant.step(np.zeros(2), np.array([1.0, 1.0]))
    with pytest.raises(InvalidArgument):
        plant.step(np.zeros(2), np.array([np.nan, 0.0]))
