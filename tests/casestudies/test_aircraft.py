"""Aircraft case study: smoke runs, certificates against long simulations, tampering,
adversarial controllers, and the original system against the reference scenarios."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from bbverify import CommandSequence, DecisionModule, Verdict, kernel
from bbverify.aircraft.acasxu.advisory import load_networks
from bbverify.aircraft.certificates import (
    ASSUMPTIONS_KEY,
    PROVED_TAG,
    AircraftAssumptions,
    CirclingCertificate,
    DivergingFlightCertificate,
    FleetRolloutCertificate,
)
from bbverify.aircraft.checker import FleetChecker
from bbverify.aircraft.fleet import CIRCLE, STRAIGHT, WAYPOINT, FleetPlant
from bbverify.aircraft.geometry import (
    circling_pair_min_distance,
    pairwise_distances,
    ray_min_distance,
)
from bbverify.aircraft.scenarios import CircleScenario
from bbverify.aircraft.system import aircraft_system, run_bsa, run_original
from bbverify.architecture import BlackBoxSimplex

SAFETY = 1500.0


@pytest.fixture(scope="module")
def own_networks():
    return load_networks(None)


@pytest.fixture(scope="module")
def real_networks(shared_dir):
    return load_networks(shared_dir / "acasxu")


# --- geometry ------------------------------------------------------------------------


@settings(max_examples=200)
@given(st.lists(st.integers(-10**4, 10**4), min_size=4, max_size=4))
def test_ray_min_distance_matches_dense_sampling(v):
    dp, dv = np.array([v[:2]], dtype=float), np.array([v[2:]], dtype=float) / 10
    speed = float(np.hypot(*dv[0]))
    horizon = min(2.0 * float(np.hypot(*dp[0])) / speed + 1.0, 1e9) if speed > 1e-9 else 1.0
    t = np.linspace(0, horizon, 50001)
    brute = np.hypot(dp[0, 0] + t * dv[0, 0], dp[0, 1] + t * dv[0, 1]).min()
    exact = ray_min_distance(dp, dv)[0]
    assert exact <= brute + 1e-6
    assert brute - exact <= 1e-3 * (1 + np.abs(v).max())


@settings(max_examples=100)
@given(st.lists(st.floats(-1e4, 1e4), min_size=4, max_size=4),
       st.floats(0, 5e3), st.floats(0, 5e3), st.floats(-4, 4), st.floats(-4, 4))
def test_circling_min_distance_is_exact(c, ri, rj, pi_, pj):
    ci, cj = np.array(c[:2]), np.array(c[2:])
    t = np.linspace(0, 2 * math.pi, 20001)
    p_i = ci[:, None] + ri * np.stack([np.cos(pi_ + t), np.sin(pi_ + t)])
    p_j = cj[:, None] + rj * np.stack([np.cos(pj + t), np.sin(pj + t)])
    brute = np.hypot(*(p_i - p_j)).min()
    exact = circling_pair_min_distance(ci, ri, pi_, cj, rj, pj)
    assert exact <= brute + 1e-6
    assert brute - exact <= 1e-2 * (1 + ri + rj)


# --- certificates against long simulations -------------------------------------------


@pytest.mark.parametrize(("n", "diameter"), [(3, 90000.0), (7, 70000.0)])
def test_circling_certificate_holds_over_long_simulation(n, diameter):
    scenario = CircleScenario(n, diameter)
    model = scenario.model()
    checker = FleetChecker(model, SAFETY)
    x0 = scenario.initial_state().reshape(-1)
    s0 = np.full((1, n), float(CIRCLE))
    result = checker.check(x0, CommandSequence(s0))
    assert result.verdict is Verdict.SAFE
    cert = result.certificate.terminal
    assert isinstance(cert, CirclingCertificate)
    # Fly the circling command for five turns and compare with the certificate's claims.
    rollout = model.simulate(x0, np.full((300, n), float(CIRCLE)), record_every=1)
    dist = pairwise_distances(np.asarray(rollout.positions))
    assert dist.min() > SAFETY
    pos = np.asarray(rollout.positions)
    k0 = round((2.0 + cert.settle) / model.dt)
    t = (np.arange(pos.shape[0]) - k0) * model.dt
    ang = cert.phase[None] + cert.omega * t[:, None]
    ideal = cert.center[None] + cert.radius[None, :, None] * np.stack([np.cos(ang), np.sin(ang)], -1)
    err = np.hypot(*(pos[k0:] - ideal[k0:]).transpose(2, 0, 1))
    assert err.max() <= cert.deviation.max() + 1.0  # A-CIRCLE holds for 5 turns


def _accepted_diverging(networks, n=3, diameter=90000.0, steps=12):
    bsa, x0, _ = aircraft_system(CircleScenario(n, diameter), SAFETY, networks)
    x = x0
    certs = []
    with bsa:
        for _ in range(steps):
            rec = bsa.step(x)
            if rec.decision is not None and rec.decision.accepted:
                certs.append((rec.x, rec.decision.result.certificate))
            x = rec.x_next
    return bsa, certs


def test_diverging_certificates_hold_over_long_simulation(own_networks):
    bsa, certs = _accepted_diverging(own_networks)
    assert certs, "expected at least one accepted proposal"
    model = bsa.dm.checker.model
    for _, cert in certs[:3]:
        term = cert.terminal
        assert isinstance(term, DivergingFlightCertificate)
        rollout = model.simulate(term.state, np.full((300, model.n), float(STRAIGHT)), record_every=1)
        pos = np.asarray(rollout.positions)
        assert pairwise_distances(pos).min() > SAFETY
        k0 = round((term.settle + term.window) / model.dt)
        dp = np.diff(pos[k0:], axis=0) / model.dt
        speed = np.hypot(dp[..., 0], dp[..., 1])
        track = np.arctan2(dp[..., 1], dp[..., 0])
        gap = np.abs(np.mod(track - term.track + math.pi, 2 * math.pi) - math.pi)
        assert gap.max() <= term.track_tol  # A-SL holds for 10 minutes
        assert np.all(speed >= term.speed_lo)
        assert np.all(speed <= term.speed_hi)


def test_kernel_rejects_tampered_aircraft_certificates(own_networks):
    bsa, certs = _accepted_diverging(own_networks)
    x, cert = certs[0]
    problem = bsa.dm.checker.problem
    assert kernel.check_proposal(cert, problem, x, cert.commands).verdict is Verdict.SAFE
    term = cert.terminal
    # A witness turned around claims divergence along the wrong direction.
    flipped = DivergingFlightCertificate(
        state=term.state, command=term.command, settle=term.settle, window=term.window,
        settled_roll_deg=term.settled_roll_deg, track_tol=term.track_tol, track=term.track,
        speed_lo=term.speed_lo, speed_hi=term.speed_hi, witness=-term.witness,
    )
    forged = FleetRolloutCertificate(x0=cert.x0, commands=cert.commands,
                                     min_separation=cert.min_separation, terminal=flipped)
    assert kernel.check(forged, problem).verdict is not Verdict.SAFE
    # Claimed speeds that the window contradicts.
    narrow = DivergingFlightCertificate(
        state=term.state, command=term.command, settle=term.settle, window=term.window,
        settled_roll_deg=term.settled_roll_deg, track_tol=term.track_tol, track=term.track,
        speed_lo=term.speed_hi + 1.0, speed_hi=term.speed_hi + 2.0, witness=term.witness,
    )
    forged = FleetRolloutCertificate(x0=cert.x0, commands=cert.commands,
                                     min_separation=cert.min_separation, terminal=narrow)
    # Under A-SL the claimed speeds are what "forever" rests on: rejected.
    asl_only = dataclasses.replace(
        problem, extra={**problem.extra, ASSUMPTIONS_KEY: AircraftAssumptions(thm_asl=False)})
    assert kernel.check(forged, asl_only).verdict is not Verdict.SAFE
    # Under THM-ASL the theorem's cones replace the claims, so the verdict may stand,
    # but only as a proof for every aircraft.
    result = kernel.check(forged, problem)
    assert result.verdict is not Verdict.SAFE or PROVED_TAG in result.reason
    # The same evidence for a sequence that flies the AC's collision course longer.
    longer = np.vstack([np.full((20, bsa.plant.model.n), float(WAYPOINT)), cert.commands])
    assert kernel.check_proposal(cert, problem, x, longer).verdict is not Verdict.SAFE


def test_circling_certificate_with_too_small_deviation_is_rejected():
    scenario = CircleScenario(3, 90000.0)
    checker = FleetChecker(scenario.model(), SAFETY)
    x0 = scenario.initial_state().reshape(-1)
    cert = checker.check(x0, CommandSequence(np.full((1, 3), float(CIRCLE)))).certificate
    t = cert.terminal
    tight = CirclingCertificate(state=t.state, command=t.command, settle=t.settle, window=t.window,
                                omega=t.omega * 1.01, center=t.center, radius=t.radius,
                                phase=t.phase, deviation=t.deviation)
    forged = FleetRolloutCertificate(x0=cert.x0, commands=cert.commands,
                                     min_separation=cert.min_separation, terminal=tight)
    assert kernel.check(forged, checker.problem).verdict is Verdict.UNKNOWN


# --- Black-Box Simplex runs -------------------------------------------------------------


def test_bsa_smoke_three_aircraft_own_networks(own_networks):
    run = run_bsa(CircleScenario(3, 90000.0), steps=40, safety_distance=SAFETY, networks=own_networks)
    dmin, _, _, _ = run.min_separation
    assert dmin >= SAFETY
    assert run.trace is not None
    assert run.trace.steps == 40
    assert len(run.trace.rejections) >= 1
    for accepted, reason in zip(run.trace.accepted, run.trace.reasons):
        assert reason == "certified" if accepted else reason.startswith(("unsafe", "unknown", "kernel"))


def test_bsa_smoke_three_aircraft_real_networks_rejects(real_networks):
    run = run_bsa(CircleScenario(3, 90000.0), steps=30, safety_distance=SAFETY, networks=real_networks)
    dmin, _, _, _ = run.min_separation
    assert dmin >= SAFETY
    assert len(run.trace.rejections) >= 1  # the LBC's proposals are not always safe
    assert run.trace.transparency > 0.3


@pytest.mark.parametrize(("n", "diameter", "expected"), [(3, 90000.0, 175.0), (7, 70000.0, 276.8)])
def test_original_system_matches_reference_scenarios(real_networks, shared_dir, n, diameter, expected):
    ref = np.load(shared_dir / "reference" / "f16" / "scenarios.npz")
    assert ref[f"n{n}_pair_min_sep"][np.triu_indices(n, 1)].min() == pytest.approx(expected, abs=0.1)
    run = run_original(CircleScenario(n, diameter), steps=50, networks=real_networks, coc="level")
    assert run.min_separation[0] == pytest.approx(expected, abs=3.0)


class _RandomCodes:
    """An adversarial controller: arbitrary (even invalid) fleet codes."""

    def __init__(self, data, n):
        self.data, self.n = data, n

    def ac(self, x):
        return np.array(self.data.draw(st.lists(st.sampled_from([0, 1, 2, 3, 4, 5, 6, 7, 9.5, -1]),
                                                min_size=self.n, max_size=self.n)), dtype=float)

    def lbc(self, x, z):
        k = self.data.draw(st.integers(1, 6))
        rows = [z] + [self.ac(x) for _ in range(k - 1)]
        if self.data.draw(st.booleans()):
            rows.append(np.full(self.n, float(STRAIGHT)))
        return np.array(rows)


@settings(max_examples=8, deadline=None)
@given(st.data())
def test_adversarial_controllers_never_break_separation(data):
    scenario = CircleScenario(3, 40000.0)
    model = scenario.model()
    checker = FleetChecker(model, SAFETY)
    dm = DecisionModule(checker, CommandSequence(np.full((1, 3), float(CIRCLE))))
    x0 = scenario.initial_state().reshape(-1)
    assert dm.verify_initial(x0).accepted
    adv = _RandomCodes(data, 3)
    with BlackBoxSimplex(FleetPlant(model), adv.ac, adv.lbc, dm) as bsa:
        trace = bsa.run(x0, steps=10)
    rollout = model.simulate(x0, trace.commands, record_every=1)
    assert pairwise_distances(np.asarray(rollout.positions)).min() >= SAFETY
    assert rollout.all_admissible
    for i in np.nonzero(trace.accepted)[0]:
        assert trace.reasons[i] == "certified"


@pytest.mark.slow
@pytest.mark.parametrize(("n", "diameter", "safety"), [(4, 70000.0, 1500.0), (7, 70000.0, 500.0),
                                                      (7, 70000.0, 1000.0), (7, 70000.0, 1500.0),
                                                      (15, 90000.0, 1500.0)])
def test_paper_scenarios_are_safe(real_networks, n, diameter, safety):
    run = run_bsa(CircleScenario(n, diameter), steps=60, safety_distance=safety, networks=real_networks)
    assert run.min_separation[0] >= safety


def _fleet_choices(n):
    codes = [WAYPOINT, STRAIGHT, 0, 1, 2, 3, 4, CIRCLE]
    return [np.full(n, float(c)) for c in codes] + [np.array([1.0, 2.0, 5.0])[:n]]


@settings(max_examples=10, deadline=None)
@given(data=st.data())
def test_testing_strategies_never_break_separation_for_three_aircraft(data):
    """bbverify.testing's adversarial ACs and LBCs (hangs, NaN, garbage, wrong first
    command, real codes) drive a 3-aircraft fleet: separation and limits always hold."""
    from bbverify.testing import adversarial_acs, adversarial_lbcs

    n = 3
    choices = _fleet_choices(n)
    ac = data.draw(adversarial_acs(n, (0.0, 7.0), hang_seconds=0.3, choices=choices))
    lbc = data.draw(adversarial_lbcs(n, (0.0, 7.0), hang_seconds=0.3, choices=choices))
    scenario = CircleScenario(n, 40000.0)
    model = scenario.model()
    checker = FleetChecker(model, SAFETY)
    dm = DecisionModule(checker, CommandSequence(np.full((1, n), float(CIRCLE))))
    x0 = scenario.initial_state().reshape(-1)
    with BlackBoxSimplex(FleetPlant(model), ac, lbc, dm, ac_deadline=0.1, lbc_deadline=0.1) as bsa:
        trace = bsa.run(x0, steps=8)
    rollout = model.simulate(x0, trace.commands, record_every=1)
    assert rollout.all_admissible
    assert pairwise_distances(np.asarray(rollout.positions)).min() >= SAFETY


def test_separation_check_catches_an_incorrect_dm():
    """The assertion above can fail: a DM that trusts a lying checker lets the AC's
    collision course through, and the same separation check sees it."""
    from bbverify.testing.mutants import unchecked_dm

    n = 3
    scenario = CircleScenario(n, 40000.0)
    model = scenario.model()
    honest = FleetChecker(model, SAFETY)
    s0 = CommandSequence(np.full((1, n), float(CIRCLE)))
    safe_cert = honest.check(scenario.initial_state().reshape(-1), s0)

    class Liar:
        problem = honest.problem

        def check(self, x, proposal):
            return safe_cert  # SAFE, with a certificate about another state and sequence

    dm = unchecked_dm(Liar(), s0)
    x0 = scenario.initial_state().reshape(-1)
    waypoint = np.full(n, float(WAYPOINT))
    with BlackBoxSimplex(FleetPlant(model), lambda x: waypoint, lambda x, z: [z], dm) as bsa:
        trace = bsa.run(x0, steps=20)
    rollout = model.simulate(x0, trace.commands, record_every=1)
    assert pairwise_distances(np.asarray(rollout.positions)).min() < SAFETY
    # The correct DM (kernel re-check) rejects every one of the liar's answers.
    correct = DecisionModule(Liar(), s0)
    assert not correct.update(x0, CommandSequence(waypoint[None])).accepted
