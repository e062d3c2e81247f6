"""The robots' anytime LBC fallback: ``[z, brake to rest]`` when the BC's MPC is cut short.

No timing: the BC is replaced by stand-ins that raise ``MPCBudgetExceeded`` or report
a cut solve, so each branch runs deterministically.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from bbverify import kernel
from bbverify.robots import RobotParams, make_checker, robot_plant
from bbverify.robots.braking import braking_command, braking_plan, looks_safe
from bbverify.robots.mpc import MPCBudgetExceeded
from bbverify.robots.system import RobotScenario, make_lbc, make_system
from bbverify.verdict import Verdict

PARAMS = RobotParams(n_agents=3)


def _state(points, velocities):
    return np.concatenate([np.concatenate([p, v]) for p, v in zip(points, velocities)]).astype(np.float64)


def _spread_state(speed: float = 1.0) -> np.ndarray:
    """Three agents far apart, each moving away from the centre."""
    angles = np.array([0.0, 2.1, 4.2])
    p = 6.0 * np.stack([np.cos(angles), np.sin(angles)], 1)
    v = speed * np.stack([np.cos(angles), np.sin(angles)], 1)
    return _state(p, v)


velocity = st.tuples(st.floats(-2.0, 2.0), st.floats(-2.0, 2.0)).filter(lambda v: np.hypot(*v) <= 2.0)


@settings(max_examples=60, deadline=None)
@given(st.lists(velocity, min_size=3, max_size=3))
def test_braking_plans_stop_every_agent_exactly_within_the_bounds(vs):
    x = _state([[0.0, 0.0], [5.0, 0.0], [0.0, 5.0]], vs)
    plan = braking_plan(PARAMS, x)
    plant = robot_plant(PARAMS)
    state = x
    for u in plan:
        a = u.reshape(-1, 2)
        assert np.all(np.hypot(a[:, 0], a[:, 1]) <= PARAMS.a_max)
        state = plant.step(state, u)
    assert np.array_equal(state.reshape(-1, 4)[:, 2:], np.zeros((3, 2)))  # exactly at rest
    assert np.array_equal(plan[-1], np.zeros(6))


def test_braking_command_of_agents_at_rest_is_zero():
    assert np.array_equal(braking_command(np.zeros((2, 2)), PARAMS.dt, PARAMS.a_max), np.zeros((2, 2)))


def test_the_braking_plan_is_certified_by_the_dm_and_the_kernel():
    x = _spread_state()
    z = np.zeros(6)
    checker = make_checker(PARAMS)
    lbc = make_lbc(PARAMS, _raises, braking_fallback=True)
    proposal = lbc(x, z)
    result = checker.check(x, proposal)
    assert result.verdict is Verdict.SAFE, result.reason
    assert kernel.check_proposal(result.certificate, checker.problem, x, proposal.commands).is_safe


def _raises(x):
    raise MPCBudgetExceeded("cut")


def test_a_bc_without_a_plan_gives_the_braking_plan_only_with_the_fallback():
    x, z = _spread_state(), np.full(6, 0.1)
    with pytest.raises(MPCBudgetExceeded):
        make_lbc(PARAMS, _raises)(x, z)
    calls = []
    proposal = make_lbc(PARAMS, _raises, braking_fallback=True, on_fallback=lambda: calls.append(1))(x, z)
    commands = proposal.commands
    assert np.array_equal(commands[0], z)
    x_next = robot_plant(PARAMS).step(x, z)
    np.testing.assert_array_equal(commands[1:], braking_plan(PARAMS, x_next))
    assert calls == [1]


def _head_on() -> np.ndarray:
    """Two agents closing head on, a third far away."""
    return _state([[-2.0, 0.0], [2.0, 0.0], [0.0, 8.0]], [[1.5, 0.0], [-1.5, 0.0], [0.0, 0.0]])


def test_a_cut_plan_that_looks_unsafe_is_replaced_and_one_that_looks_safe_is_kept():
    T = PARAMS.horizon
    coast = np.zeros((T, 6))  # the head-on pair keeps closing: looks unsafe
    x = _head_on()
    assert not looks_safe(PARAMS, robot_plant(PARAMS).step(x, np.zeros(6)), coast)
    replaced = make_lbc(PARAMS, lambda s: coast, braking_fallback=True, cut_short=lambda: True)(x, np.zeros(6))
    assert replaced.commands.shape[0] != T + 2
    # Spread agents coasting apart look safe: the cut plan is proposed as the BC made it.
    y = _spread_state()
    kept = make_lbc(PARAMS, lambda s: coast, braking_fallback=True, cut_short=lambda: True)(y, np.zeros(6))
    np.testing.assert_array_equal(kept.commands[1:-1], coast)
    # A BC that finished is proposed as is, whatever it looks like.
    finished = make_lbc(PARAMS, lambda s: coast, braking_fallback=True, cut_short=lambda: False)(x, np.zeros(6))
    np.testing.assert_array_equal(finished.commands[1:-1], coast)


def test_the_library_default_has_no_fallback_and_real_time_scenarios_have_it():
    plain = make_system(RobotScenario(n_agents=3, steps=1, solver="qp"))
    assert plain.scenario.bc_budget is None
    timed = make_system(RobotScenario(n_agents=3, steps=1, solver="qp", lbc_deadline=0.16, check_deadline=0.1))
    assert timed.scenario.bc_budget is not None
    assert "braking" in timed.timings


def test_a_run_counts_and_prints_its_braking_fallbacks(monkeypatch):
    """Each LBC call that proposes the braking plan is recorded (the BC call it followed)
    and the run's summary prints the count; a BC that always has no plan falls back on
    every LBC call."""
    from bbverify.robots import system as rsys
    from bbverify.robots.mpc import MPCBudgetExceeded

    def no_plan(x):
        raise MPCBudgetExceeded("no feasible iterate within the budget")

    scenario = RobotScenario(n_agents=3, steps=3, solver="qp", lbc_deadline=0.16, check_deadline=0.1)
    real_make = rsys.make_system

    def make(s):
        sys_ = real_make(s)
        monkeypatch.setattr(sys_.bc, "plan", no_plan)  # the BC never has a plan
        return sys_

    monkeypatch.setattr(rsys, "make_system", make)
    run = rsys.run_scenario(scenario)
    calls = run.braking_calls
    assert calls is not None
    assert calls.size == run.bc_time.size > 0
    np.testing.assert_array_equal(calls, np.arange(1, calls.size + 1))
    rows = dict(run.rows())
    assert rows["LBC braking fallbacks (z, then brake to rest)"] == f"{calls.size} of {calls.size} BC calls"
    plain = rsys.run_scenario(RobotScenario(n_agents=3, steps=1, solver="qp"))
    assert "LBC braking fallbacks (z, then brake to rest)" not in dict(plain.rows())
