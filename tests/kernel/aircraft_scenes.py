"""Small, fast aircraft scenes with honest SAFE certificates (shared by tests/kernel)."""

from __future__ import annotations

import functools
import math

import numpy as np

from bbverify.aircraft import f16
from bbverify.aircraft.certificates import AircraftAssumptions
from bbverify.aircraft.checker import FleetChecker
from bbverify.aircraft.fleet import CIRCLE, STRAIGHT, FleetModel
from bbverify.sequence import CommandSequence

SAFETY = 1500.0


def pair_state(north_gap: float, psi0: float, psi1: float, speed: float = 807.0) -> np.ndarray:
    """Two trimmed aircraft, the second ``north_gap`` ft south of the first."""
    x = np.stack([
        f16.initial_state(speed, 1000.0, psi0, 0.0, 0.0),
        f16.initial_state(speed, 1000.0, psi1, -north_gap, 0.0),
    ])
    return x.reshape(-1)


def model_for(x: np.ndarray, v_set: float = 807.0) -> FleetModel:
    n = x.size // f16.NUM_STATES
    return FleetModel(np.zeros((n, 2)), h_set=1000.0, v_set=v_set)


@functools.cache
def diverging(thm_asl: bool = True):
    """(checker, x0, rollout certificate): two aircraft flying apart, STRAIGHT.

    ``thm_asl=False``: the problem does not use THM-ASL, so the terminal rests on A-SL.
    """
    x = pair_state(20000.0, 0.0, math.pi)
    checker = FleetChecker(model_for(x), SAFETY, assumptions=AircraftAssumptions(thm_asl=thm_asl))
    result = checker.check(x, CommandSequence(np.full((1, 2), float(STRAIGHT))))
    assert result.is_safe, result.reason
    return checker, x, result.certificate


@functools.cache
def circling(speed: float = 807.0):
    """(checker, x0, rollout certificate): two aircraft circling, 60000 ft apart."""
    x = pair_state(60000.0, 0.0, math.pi, speed=speed)
    checker = FleetChecker(model_for(x), SAFETY)
    result = checker.check(x, CommandSequence(np.full((1, 2), float(CIRCLE))))
    assert result.is_safe, result.reason
    return checker, x, result.certificate
