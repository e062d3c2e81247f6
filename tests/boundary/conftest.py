"""Shared scene for the trust-boundary tests: a 1-D plant that must stay in [-1, 1].

``x' = x + u``; the at-rest terminal condition certifies a sequence that ends with
the command 0. From ``x = 0`` the AC's honest command 0.3 is accepted with the LBC's
``[z, 0]``; any command of 5 actuated from there leaves the admissible set.
"""

from __future__ import annotations

import numpy as np
import pytest

from bbverify import (
    AtRest,
    BlackBoxSimplex,
    CommandSequence,
    DecisionModule,
    FunctionPlant,
    SafetySpec,
    SimulationChecker,
)

UNSAFE = 5.0


def line_plant() -> FunctionPlant:
    return FunctionPlant(lambda x, u, w: x + u, state_dim=1, command_dim=1)


def line_spec() -> SafetySpec:
    return SafetySpec({"below_one": lambda x: 1.0 - x[0], "above_minus_one": lambda x: 1.0 + x[0]})


def line_checker() -> SimulationChecker:
    return SimulationChecker(line_plant(), line_spec(), AtRest())


def line_dm(**kwargs) -> DecisionModule:
    return DecisionModule(line_checker(), CommandSequence([[0.0]]), **kwargs)


def honest_ac(x):
    return np.array([0.3]) if x[0] < 0.5 else np.array([-0.3])


def honest_lbc(x, z):
    return CommandSequence([z, [0.0]])


def system(ac=honest_ac, lbc=honest_lbc, *, dm=None, **kwargs) -> BlackBoxSimplex:
    return BlackBoxSimplex(line_plant(), ac, lbc, dm if dm is not None else line_dm(), **kwargs)


def assert_admissible(trace) -> None:
    assert np.all(np.abs(trace.states) <= 1.0), trace.states.ravel()


def assert_consistent(trace) -> None:
    """Every state is the plant's step from the previous one with the actuated command."""
    for i in range(len(trace.commands)):
        assert trace.states[i + 1][0] == trace.states[i][0] + trace.commands[i][0]


def assert_trusted_store(dm: DecisionModule) -> None:
    stored = dm._stored
    assert type(stored) is CommandSequence
    arr = CommandSequence.__dict__["_commands"].__get__(stored)
    assert type(arr) is np.ndarray
    assert arr.dtype == np.float64
    assert np.all(np.isfinite(arr))


@pytest.fixture(params=[None, "process"])
def isolation(request):
    return request.param
