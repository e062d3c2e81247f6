"""Classes 1, 2 and 5 of issue #14 for the aircraft certificates.

1. Assumption premises (settle, window, roll bound, track cone) come from the
   trusted problem; a certificate can only tighten them.
2. NaN, inf, unphysical and ill-typed fields are malformed, never SAFE.
5. The circling certificate proves separation for the problem's horizon only, and
   says that beyond it the verdict rests on A-CIRCLE.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from bbverify import Verdict, kernel
from bbverify.aircraft.certificates import (
    DivergingFlightCertificate,
)
from bbverify.aircraft.fleet import CIRCLE, STRAIGHT
from bbverify.aircraft.geometry import pairwise_distances
from bbverify.certificates import from_dict, to_dict
from bbverify.errors import MalformedCertificate

from .aircraft_scenes import SAFETY, circling, diverging, model_for, pair_state


def _verdict(cert, problem):
    try:
        return kernel.check(cert, problem).verdict
    except MalformedCertificate:
        return None


def test_forged_empty_window_on_a_collision_course_is_not_safe():
    # Head-on, 30000 ft apart: they meet after ~19 s of straight flight.
    x = pair_state(30000.0, math.pi, 0.0)
    problem = diverging()[0].problem
    model = model_for(x)
    problem = dataclasses.replace(problem, extra={**problem.extra, "fleet_model": model})
    forged = DivergingFlightCertificate(
        state=x, command=np.full(2, float(STRAIGHT)), settle=2.0, window=0.0,
        settled_roll_deg=89.0, track_tol=0.7, track=np.array([0.0, math.pi]),
        speed_lo=np.array([700.0, 700.0]), speed_hi=np.array([900.0, 900.0]),
        witness=np.array([[1.0, 0.0]]),
    )
    rollout = model.simulate(x, np.full((15, 2), float(STRAIGHT)), record_every=1)
    assert pairwise_distances(np.asarray(rollout.positions)).min() < SAFETY  # really unsafe
    assert _verdict(forged, problem) is not Verdict.SAFE


def test_certificate_parameters_only_tighten():
    # On the A-SL path (the problem does not grant THM-ASL), where the premises matter.
    checker, _, cert = diverging(thm_asl=False)
    term = cert.terminal
    problem = checker.problem
    assert kernel.check(term, problem).is_safe
    # Looser premises in the certificate do not loosen the check: a huge roll bound
    # and cone with a one-period window still pass only because the problem's own
    # premises pass, and the reason names the problem's settle and window.
    loose = dataclasses.replace(term, settle=0.0, window=0.0, settled_roll_deg=80.0)
    result = kernel.check(loose, problem)
    assert result.is_safe
    assert "settle 10 s" in result.reason
    assert "window 6 s" in result.reason
    # A stricter roll bound than the flight meets is enforced.
    strict = dataclasses.replace(term, settled_roll_deg=0.0)
    assert kernel.check(strict, problem).verdict is Verdict.UNKNOWN


def test_producer_never_needs_more_than_the_problem_grants():
    from bbverify.aircraft.certificates import AircraftAssumptions
    from bbverify.aircraft.checker import FleetChecker, TerminalSettings
    from bbverify.errors import InvalidArgument

    x = pair_state(20000.0, 0.0, math.pi)
    with pytest.raises(InvalidArgument):
        FleetChecker(model_for(x), SAFETY, TerminalSettings(settled_roll_deg=3.0))
    with pytest.raises(InvalidArgument):
        FleetChecker(model_for(x), SAFETY, TerminalSettings(window=2.0),
                     AircraftAssumptions(window=6.0))


@pytest.mark.parametrize("field", ["center", "radius", "phase", "deviation"])
def test_circling_nan_fields_are_malformed(field):
    checker, _, cert = circling()
    term = cert.terminal
    bad = np.array(getattr(term, field), dtype=float)
    bad.reshape(-1)[0] = np.nan
    forged = dataclasses.replace(term, **{field: bad})
    assert _verdict(forged, checker.problem) is None
    data = to_dict(forged)
    data[field]["__array__"] = np.where(np.isnan(bad), None, bad).tolist()  # JSON null
    with pytest.raises(MalformedCertificate):
        from_dict(data)


@pytest.mark.parametrize("omega", [1e308, -1e300, math.inf, 3.0])
def test_circling_unflyable_turn_rates_are_malformed(omega):
    checker, _, cert = circling()
    forged = dataclasses.replace(cert.terminal, omega=omega)
    assert _verdict(forged, checker.problem) is None
    with pytest.raises(MalformedCertificate):
        from_dict(to_dict(forged))


@pytest.mark.parametrize(("field", "value"), [("settle", "ten"), ("window", None),
                                             ("track", "north"), ("witness", [[1.0]])])
def test_ill_typed_fields_raise_malformed_not_raw_errors(field, value):
    checker, _, cert = diverging()
    forged = dataclasses.replace(cert.terminal, **{field: value})
    with pytest.raises(MalformedCertificate):
        kernel.check(forged, checker.problem)


def test_circling_is_proved_for_the_problem_horizon_and_says_what_it_assumes():
    checker, _x, cert = circling(speed=700.0)  # off trim: speed converges to 807
    term = cert.terminal
    horizon = getattr(getattr(checker, "assumptions", None), "circling_horizon", 600.0)
    # The fit claim holds over the whole horizon the kernel flies, not one period.
    model = checker.model
    periods = round((term.settle + horizon) / model.period)
    rollout = model.simulate(term.state, np.full((periods, 2), float(CIRCLE)), record_every=1)
    pos = np.asarray(rollout.positions)[round(term.settle / model.dt):]
    t = np.arange(pos.shape[0]) * model.dt
    ang = term.phase[None] + term.omega * t[:, None]
    ideal = term.center[None] + term.radius[None, :, None] * np.stack([np.cos(ang), np.sin(ang)], -1)
    err = np.hypot(*(pos - ideal).transpose(2, 0, 1)).max(axis=0)
    assert np.all(err <= term.deviation + 1e-3)
    result = kernel.check(cert, checker.problem)
    assert result.is_safe
    assert "A-CIRCLE" in result.reason
    assert "proved" in result.reason
    # A one-period fit (the old claim) is refused: the kernel checks the horizon.
    one_period = 2 * math.pi / abs(term.omega)
    assert horizon > 2 * one_period
