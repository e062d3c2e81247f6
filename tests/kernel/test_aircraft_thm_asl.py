"""Diverging straight flight proved by THM-ASL: the kernel's use of the theorem.

The theorem itself (the invariant set S, its cones, the stored proof) is tested in
``tests/asl``; here: the kernel gives the theorem's cones only to aircraft whose
re-flown end state lies in S, falls back on A-SL (and says so) for the rest, the
producer's ``proved_after`` can only lengthen the checked flight, and a proved
certificate's fleet really stays separated when flown for 30 minutes.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from bbverify import Verdict, kernel
from bbverify.aircraft import f16
from bbverify.aircraft.certificates import (
    ASSUMED_TAG,
    ASSUMPTIONS_KEY,
    PROVED_TAG,
    AircraftAssumptions,
    forever_velocity_sets,
    proved_straight_level,
)
from bbverify.aircraft.checker import FleetChecker, TerminalSettings
from bbverify.aircraft.f16.asl import ProvedCone
from bbverify.aircraft.fleet import CIRCLE, STRAIGHT
from bbverify.aircraft.geometry import pairwise_distances
from bbverify.errors import MalformedCertificate
from bbverify.sequence import CommandSequence

from .aircraft_scenes import SAFETY, diverging, model_for, pair_state


def _turned_trio(extension: float = 20.0) -> tuple[FleetChecker, np.ndarray, np.ndarray]:
    """Three aircraft flying apart; aircraft 0 has just circled (54 deg bank) for 4 s
    starting 400 ft above the altitude set point, so after 16 s of STRAIGHT it is still
    settling (outside THM-ASL's set) while the others are inside."""
    x = np.stack([
        f16.initial_state(807.0, 1400.0, 0.0, 0.0, 0.0),
        f16.initial_state(807.0, 1000.0, math.pi, -30000.0, 0.0),
        f16.initial_state(807.0, 1000.0, math.pi / 2, -15000.0, 40000.0),
    ])
    model = model_for(x.reshape(-1))
    turn = np.array([float(CIRCLE), float(STRAIGHT), float(STRAIGHT)])
    x = np.asarray(model.simulate(x, np.tile(turn, (2, 1))).states[-1]).reshape(-1)
    checker = FleetChecker(model, SAFETY, TerminalSettings(proved_extension=extension))
    return checker, x, np.full(3, float(STRAIGHT))


def test_the_default_scene_rests_on_the_theorem():
    checker, _, cert = diverging()
    result = kernel.check(cert.terminal, checker.problem)
    assert result.is_safe
    assert PROVED_TAG in result.reason
    assert ASSUMED_TAG not in result.reason


def test_a_problem_without_the_theorem_rests_on_a_sl_and_says_so():
    checker, _, cert = diverging(thm_asl=False)
    result = kernel.check(cert.terminal, checker.problem)
    assert result.is_safe
    assert ASSUMED_TAG in result.reason
    assert PROVED_TAG not in result.reason


def test_set_points_the_theorem_does_not_cover_fall_back_on_a_sl():
    x = pair_state(20000.0, 0.0, math.pi, speed=800.0)
    model = model_for(x, v_set=800.0)
    assert proved_straight_level(model) is None
    checker = FleetChecker(model, SAFETY)
    result = checker.check(x, CommandSequence(np.full((1, 2), float(STRAIGHT))))
    assert result.is_safe, result.reason
    verdict = kernel.check(result.certificate, checker.problem)
    assert verdict.is_safe
    assert ASSUMED_TAG in verdict.reason


def test_the_producer_flies_on_until_every_aircraft_is_in_the_set():
    checker, x, u = _turned_trio()
    cert = checker.certify_terminal(x, u)
    assert not isinstance(cert, str), cert
    ts = checker.terminal
    assert cert.proved_after > ts.settle + ts.window  # 16 s was not enough for aircraft 0
    result = kernel.check(cert, checker.problem)
    assert result.is_safe
    assert PROVED_TAG in result.reason


def test_without_the_extension_the_turning_aircraft_rests_on_a_sl():
    checker, x, u = _turned_trio(extension=0.0)
    cert = checker.certify_terminal(x, u)
    assert not isinstance(cert, str), cert
    assert cert.proved_after == 0.0
    result = kernel.check(cert, checker.problem)
    assert result.is_safe
    assert "THM-ASL covers 2 of 3 aircraft" in result.reason
    assert ASSUMED_TAG in result.reason


@pytest.mark.parametrize("value", [math.nan, math.inf, -1.0, 1e9])
def test_a_malformed_proved_after_is_malformed(value):
    checker, _, cert = diverging()
    bad = dataclasses.replace(cert.terminal, proved_after=value)
    with pytest.raises(MalformedCertificate):
        kernel.check(bad, checker.problem)


@settings(max_examples=12, deadline=None, derandomize=True)
@given(st.floats(0.0, 60.0))
def test_proved_after_only_lengthens_the_checked_flight(seconds):
    checker, _, cert = diverging()
    term = dataclasses.replace(cert.terminal, proved_after=seconds)
    result = kernel.check(term, checker.problem)
    flown = float(result.reason.split("checked for ")[1].split(" s")[0]) if result.is_safe else math.inf
    assert flown >= max(seconds, term.settle + term.window) - 1e-9


def test_a_turned_witness_is_rejected_under_the_theorem():
    checker, _, cert = diverging()
    term = cert.terminal
    for w in (-term.witness, term.witness[:, ::-1] * np.array([1.0, -1.0])):
        forged = dataclasses.replace(term, witness=w)
        assert kernel.check(forged, checker.problem).verdict is not Verdict.SAFE


def test_the_theorem_is_not_used_when_the_problem_withholds_it():
    checker, _, cert = diverging()
    problem = checker.problem
    withheld = dataclasses.replace(
        problem, extra={**problem.extra, ASSUMPTIONS_KEY: AircraftAssumptions(thm_asl=False)})
    result = kernel.check(cert.terminal, withheld)
    assert PROVED_TAG not in result.reason


def test_a_proved_fleet_stays_separated_for_30_minutes():
    checker, x, u = _turned_trio()
    cert = checker.certify_terminal(x, u)
    assert not isinstance(cert, str), cert
    assert PROVED_TAG in kernel.check(cert, checker.problem).reason
    model = checker.model
    periods = 30 * 60 // int(model.period)
    rollout = model.simulate(x.reshape(3, -1), np.tile(u, (periods, 1)), record_every=900)
    assert rollout.completed
    assert pairwise_distances(np.asarray(rollout.positions)).min() > SAFETY


def test_the_thm_asl_benchmark_runs_in_its_smoke_mode():
    import subprocess
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parents[2]
    out = subprocess.run([sys.executable, str(root / "benchmarks" / "bench_thm_asl.py"), "--quick"],
                         capture_output=True, text=True, cwd=root, timeout=600)
    assert out.returncode == 0, out.stderr
    assert "ratio THM-ASL / A-SL" in out.stdout
    assert "proved by THM-ASL" in out.stdout


@settings(max_examples=50, deadline=None)
@given(st.lists(st.booleans(), min_size=1, max_size=8), st.floats(0.0, 0.5))
def test_forever_velocity_sets_take_the_cone_exactly_where_the_theorem_covers(covered, half):
    """Kernel and producer share this: proved aircraft get the theorem's set, the
    others the claimed one, and the caller's arrays are left alone."""
    n = len(covered)
    track = np.linspace(-1.0, 1.0, n)
    lo, hi = np.full(n, 700.0), np.full(n, 900.0)
    cone = ProvedCone(0.25, 1e-4, 806.0, 806.3, 999.0, 1001.0)
    cones = [cone if c else None for c in covered]
    before = track.copy(), lo.copy(), hi.copy()
    center, width, s_lo, s_hi = forever_velocity_sets(cones, track, half, lo, hi)
    mask = np.array(covered)
    np.testing.assert_array_equal(center, np.where(mask, 0.25, track))
    np.testing.assert_array_equal(width, np.where(mask, 1e-4, half))
    np.testing.assert_array_equal(s_lo, np.where(mask, 806.0, 700.0))
    np.testing.assert_array_equal(s_hi, np.where(mask, 806.3, 900.0))
    for a, b in zip(before, (track, lo, hi)):
        np.testing.assert_array_equal(a, b)
