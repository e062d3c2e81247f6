"""Real time (issue 16): the deadline flags reach the systems, and without deadlines
the runs are today's. Deterministic assertions only: nothing here depends on how fast
the machine is (a deadline is only ever set where no call can come near it, or where
it is certain to be missed)."""

from __future__ import annotations

import argparse

import numpy as np
import pytest

from bbverify.aircraft import cli as aircraft_cli
from bbverify.aircraft import system as aircraft_system_module
from bbverify.aircraft.acasxu.advisory import load_networks
from bbverify.aircraft.controllers import AcasXuLBC, LbcBudgetExceeded, WaypointAC
from bbverify.aircraft.scenarios import CircleScenario
from bbverify.aircraft.system import aircraft_system, deadline_misses, run_bsa
from bbverify.cli import build_parser
from bbverify.robots import cli as robots_cli
from bbverify.robots import system as robots_system_module


@pytest.fixture(scope="module")
def networks():
    return load_networks(None)


def _parse(*argv: str) -> argparse.Namespace:
    return build_parser().parse_args(list(argv))


def test_help_defaults_are_the_systems_defaults():
    assert aircraft_cli._LBC_DEADLINE_HELP == aircraft_system_module.DEFAULT_LBC_DEADLINE
    assert aircraft_cli._CHECK_DEADLINE_HELP == aircraft_system_module.DEFAULT_CHECK_DEADLINE
    assert robots_cli._LBC_DEADLINE_HELP == robots_system_module.DEFAULT_LBC_DEADLINE
    assert robots_cli._CHECK_DEADLINE_HELP == robots_system_module.DEFAULT_CHECK_DEADLINE
    # Both budgets fit inside the control periods (2 s and 0.3 s).
    assert aircraft_system_module.DEFAULT_LBC_DEADLINE + aircraft_system_module.DEFAULT_CHECK_DEADLINE < 2.0
    assert robots_system_module.DEFAULT_LBC_DEADLINE + robots_system_module.DEFAULT_CHECK_DEADLINE < 0.3


def test_aircraft_flags_parse_to_run_options():
    opts = aircraft_cli.deadline_options(_parse("run", "aircraft"))
    assert opts["lbc_deadline"] == aircraft_system_module.DEFAULT_LBC_DEADLINE
    assert opts["check_deadline"] == aircraft_system_module.DEFAULT_CHECK_DEADLINE
    opts = aircraft_cli.deadline_options(_parse("run", "aircraft", "--lbc-deadline", "0.7",
                                                "--check-deadline", "0.4"))
    assert (opts["lbc_deadline"], opts["check_deadline"]) == (0.7, 0.4)
    opts = aircraft_cli.deadline_options(_parse("run", "aircraft", "--no-deadlines"))
    assert (opts["lbc_deadline"], opts["check_deadline"]) == (None, None)


def test_robots_flags_parse_to_scenario_fields():
    args = _parse("run", "robots", "--agents", "4", "--lbc-deadline", "0.2", "--check-deadline", "0.03")
    scenario = robots_cli._scenario(args)
    assert (scenario.lbc_deadline, scenario.check_deadline) == (0.2, 0.03)
    system = robots_system_module.make_system(scenario)
    assert system.bsa.lbc_deadline == 0.2
    assert system.bsa.dm.config.deadline == 0.03
    off = robots_cli._scenario(_parse("run", "robots", "--agents", "4", "--no-deadlines"))
    assert (off.lbc_deadline, off.check_deadline) == (None, None)
    # Robots run with deadlines by default (--real-time says the same).
    for argv in ((), ("--real-time",)):
        real = robots_cli._scenario(_parse("run", "robots", "--agents", "4", *argv))
        assert real.lbc_deadline == robots_system_module.DEFAULT_LBC_DEADLINE
        assert real.check_deadline == robots_system_module.DEFAULT_CHECK_DEADLINE
    uncertain = robots_cli._scenario(_parse("run", "robots", "--agents", "4", "--uncertainty", "sensor"))
    assert (uncertain.lbc_deadline, uncertain.check_deadline) == (None, None)


@pytest.mark.parametrize("flag", ["--lbc-deadline", "--check-deadline"])
@pytest.mark.parametrize("command", ["aircraft", "robots"])
def test_nonpositive_deadline_is_a_usage_error(command, flag, capsys):
    args = _parse("run", command, flag, "0")
    run = aircraft_cli.run if command == "aircraft" else robots_cli.run
    assert run(args) == 2
    assert "must be a number > 0" in capsys.readouterr().err


def test_aircraft_deadlines_reach_the_system(networks):
    bsa, _, lbc = aircraft_system(CircleScenario(3, 90000.0), 1500.0, networks,
                                  lbc_deadline=0.9, check_deadline=0.5, numba_threads=1)
    with bsa:
        assert bsa.lbc_deadline == 0.9
        assert bsa.dm.config.deadline == 0.5
        assert lbc.budget == 0.9
        assert lbc.numba_threads == 1
        # The pinned checker is the FleetChecker's own problem and model.
        assert bsa.dm.checker.problem is bsa.dm.checker._checker.problem
    bsa, _, lbc = aircraft_system(CircleScenario(3, 90000.0), 1500.0, networks)
    with bsa:
        assert bsa.lbc_deadline is None
        assert bsa.dm.config.deadline is None
        assert lbc.budget is None


def test_no_deadlines_is_todays_run(networks):
    """--no-deadlines passes None everywhere: the run equals the plain library run."""
    scenario = CircleScenario(3, 90000.0)
    opts = aircraft_cli.deadline_options(_parse("run", "aircraft", "--no-deadlines"))
    a = run_bsa(scenario, steps=12, networks=networks)
    b = run_bsa(scenario, steps=12, networks=networks, **opts)
    np.testing.assert_array_equal(a.commands, b.commands)
    np.testing.assert_array_equal(a.trace.states, b.trace.states)
    assert a.trace.sources == b.trace.sources
    assert b.deadlines == (None, None)
    assert b.misses == {"lbc": 0, "check": 0}


def test_cpu_timings_count_the_calling_threads_work_per_step(networks):
    """``timings["cpu"]``: one entry per step, each positive (every step runs the AC,
    the LBC and the check in this thread), together no more than the thread's CPU
    clock advanced over the whole call."""
    import time

    scenario = CircleScenario(3, 90000.0)
    before = time.thread_time()
    run = run_bsa(scenario, steps=4, networks=networks)
    spent = time.thread_time() - before
    cpu = run.timings["cpu"]
    assert cpu.shape == (4,)
    assert (cpu > 0.0).all()
    assert float(cpu.sum()) <= spent


def test_lbc_past_its_budget_gives_no_proposal(networks):
    """A budget no call can meet (1 ns) makes the LBC give up: no proposal, counted as a miss."""
    scenario = CircleScenario(3, 90000.0)
    bsa, x0, lbc = aircraft_system(scenario, 1500.0, networks)
    lbc.budget = 1e-9
    with pytest.raises(LbcBudgetExceeded):
        lbc(x0, WaypointAC(3)(x0))
    with bsa:
        trace = bsa.run(x0, 3)
    assert trace.sources == ("stored",) * 3
    assert deadline_misses(trace) == {"lbc": 3, "check": 0}
    assert lbc.stats.over_budget == 4


def test_lbc_budget_is_keyword_and_optional(networks):
    scenario = CircleScenario(3, 90000.0)
    model = scenario.model()
    from bbverify.aircraft.checker import FleetChecker

    lbc = AcasXuLBC(model, networks, FleetChecker(model, 1500.0))
    assert lbc.budget is None
    assert lbc.numba_threads is None


def test_mpc_past_its_budget_stops():
    from bbverify.robots.model import RobotParams, initial_state
    from bbverify.robots.mpc import MPCBudgetExceeded, MPCController

    params = RobotParams(n_agents=3, horizon=4)
    x = initial_state(params)
    for solver in ("slsqp", "scp"):
        bc = MPCController(params, "bc", solver=solver, budget=1e-9, anytime=False)
        with pytest.raises(MPCBudgetExceeded):
            bc(x)
        assert MPCController(params, "bc", solver=solver)(x).shape == (4, 6)


def test_robot_lbc_deadline_is_the_bc_budget():
    scenario = robots_system_module.paper_stress_scenario(n_agents=4, steps=2, lbc_deadline=0.2)
    system = robots_system_module.make_system(scenario)
    # The BC's anytime budget sits inside the LBC deadline (robots.system.LBC_MARGIN).
    assert system.bc.budget == pytest.approx(0.2 - robots_system_module.LBC_MARGIN)
    assert system.ac.budget is None
    assert robots_system_module.make_system(robots_system_module.paper_stress_scenario(n_agents=4)).bc.budget is None


def test_generous_deadlines_and_pinned_threads_change_no_decision(networks):
    """The real-time path (worker threads, LBC budget, pinned BLAS and numba threads)
    with deadlines no call can reach (1000 s) decides exactly as the plain run."""
    scenario = CircleScenario(3, 90000.0)
    plain = run_bsa(scenario, steps=12, networks=networks)
    timed = run_bsa(scenario, steps=12, networks=networks, lbc_deadline=1000.0, check_deadline=1000.0,
                    blas_threads=1, numba_threads=1)
    np.testing.assert_array_equal(plain.commands, timed.commands)
    np.testing.assert_array_equal(plain.trace.states, timed.trace.states)
    assert plain.trace.sources == timed.trace.sources
    assert timed.deadlines == (1000.0, 1000.0)
    assert timed.misses == {"lbc": 0, "check": 0}


def test_missed_deadlines_are_counted(networks):
    """Deadlines no call can meet (1 ns): every LBC, then every check, is a counted miss.

    This pins the coupling of :func:`deadline_misses` to the architecture's and the
    DM's wording ("lbc exceeded its deadline", "check exceeded its deadline", and, when
    earlier abandoned checks are still running on a loaded machine, "abandoned checks
    still running past their deadline": a miss either way).
    """
    scenario = CircleScenario(3, 90000.0)
    late_lbc = run_bsa(scenario, steps=3, networks=networks, lbc_deadline=1e-9)
    assert late_lbc.misses == {"lbc": 3, "check": 0}
    assert late_lbc.trace.sources == ("stored",) * 3
    late_check = run_bsa(scenario, steps=3, networks=networks, check_deadline=1e-9)
    assert late_check.misses == {"lbc": 0, "check": 3}
    assert late_check.trace.sources == ("stored",) * 3
