"""Robot MPC in real time (issue 16): the QP's model, its anytime budget, the budgets'
wiring, the CLI flags. No test here depends on the machine's speed: budgets are
either measured on an injected fake clock or so small that every call is past them
(``1e-9`` s: the anytime rule then cuts after the first iteration, every time).

Tolerances: the closed-form divergence Hessian is compared with the complex-step
derivative of the analytic gradient, exact to rounding (no subtraction), so the two
agree to a few ulps of the entries' scale times the number of operations (1e-9
relative leaves room); the bounds follow ``test_qp_mpc``'s (clarabel's feasibility
tolerance 1e-7 on data of order 10, checked at 1e-6).
"""

from __future__ import annotations

import argparse
import re

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

pytest.importorskip("clarabel")

import bbverify.robots.qp_mpc as qp_mpc
from bbverify.errors import InvalidArgument
from bbverify.robots import (
    MPCController,
    RobotParams,
    initial_state,
    min_pair_distance,
    robot_plant,
    targets,
)
from bbverify.robots import cli as robots_cli
from bbverify.robots import system as robots_system
from bbverify.robots.mpc import CUT_SHORT, MPCBudgetExceeded
from bbverify.robots.qp_mpc import _divergence_hessian, _predict, is_feasible, solve_qp
from bbverify.robots.system import RobotScenario, make_system, run_scenario
from tests.robots.test_qp_mpc import TOL, _controller, scenes


def _divergence_grad(U: np.ndarray, V: np.ndarray, eps: float) -> np.ndarray:
    """The analytic gradient of ``1 - U.V / (|U| |V|_eps)`` in ``(U, V)``, written with
    operations that extend to complex arguments (for the complex step)."""
    nu = np.sqrt(np.sum(U * U, axis=-1) + 1e-12)[..., None]
    nv = np.sqrt(np.sum(V * V, axis=-1) + eps * eps)[..., None]
    c = np.sum(U * V, axis=-1)[..., None] / (nu * nv)
    return np.concatenate([-(V / nv - c * U / nu) / nu, -(U / nu - c * V / nv) / nv], axis=-1)


finite = st.floats(-20.0, 20.0, allow_nan=False)


@given(st.lists(st.tuples(finite, finite, finite, finite), min_size=1, max_size=8),
       st.floats(0.01, 1.0))
def test_closed_form_divergence_hessian_is_the_gradients_derivative(rows, eps) -> None:  # type: ignore[no-untyped-def]
    X = np.array(rows, dtype=float)
    U, V = X[:, :2], X[:, 2:]
    # |U| -> 0 makes the term's curvature blow up like 1/|U|^2 (the cost regularises
    # |U| by 1e-12 only); the model is used away from the centre.
    keep = np.hypot(*U.T) > 1e-2
    U, V = U[keep], V[keep]
    if U.size == 0:
        return
    H = _divergence_hessian(U, V, eps)
    h = 1e-30
    ref = np.empty_like(H)
    for c in range(4):
        e = np.zeros(4, dtype=complex)
        e[c] = 1j * h
        ref[:, :, c] = np.imag(_divergence_grad(U + e[:2], V + e[2:], eps)) / h
    scale = np.max(np.abs(ref), axis=(1, 2), keepdims=True) + 1e-300
    assert np.all(np.abs(H - ref) <= 1e-9 * scale)
    np.testing.assert_array_equal(H, np.swapaxes(H, 1, 2))


@settings(max_examples=30, deadline=None)
@given(scenes())
def test_every_qp_iterate_meets_the_acceleration_and_speed_bounds(scene) -> None:  # type: ignore[no-untyped-def]
    """Not only the returned plan: every accepted iterate of the sequential QP (the
    anytime rule may return any of them) meets |a| <= a_bound and |v| <= v_bound."""
    params, x, role, separation = scene
    ctrl = _controller(params, role, separation, max_iter=12)
    seen: list[np.ndarray] = []
    original = qp_mpc._iterate

    def watched(*args):  # type: ignore[no-untyped-def]
        step = original(*args)
        if step.a is not None:
            seen.append(step.a.copy())
        return step

    qp_mpc._iterate = watched
    try:
        a, _, _, _ = solve_qp(ctrl, x, np.zeros(params.horizon * params.n_agents * 2))
    finally:
        qp_mpc._iterate = original
    for it in [*seen, a]:
        _, V = _predict(ctrl, x, it)
        assert np.max(np.hypot(*it.reshape(-1, 2).T)) <= ctrl.a_bound + TOL
        assert np.max(np.hypot(*V.reshape(-1, 2).T)) <= ctrl.v_bound + TOL


class FakeClock:
    """A clock that advances ``tick`` seconds at every reading."""

    def __init__(self, tick: float = 1.0) -> None:
        self.now = 0.0
        self.tick = tick

    def __call__(self) -> float:
        self.now += self.tick
        return self.now


def _fleet(n: int = 5, horizon: int = 8, steps: int = 10) -> tuple[RobotParams, np.ndarray]:
    """A fleet ``steps`` QP-AC steps into the crossing (both MPCs need several
    iterations from a cold start there: measured 4 QP / 24 SLSQP for the AC)."""
    params = RobotParams(n_agents=n, horizon=horizon)
    x = initial_state(params, jitter=0.01, seed=0)
    ac = MPCController(params, "ac", goals=targets(params, x), solver="qp")
    plant = robot_plant(params)
    for _ in range(steps):
        x = plant.step(x, ac(x))
    return params, x


# (SLSQP's AC: its intermediate iterates here violate the nonlinear bounds until
# late, so its anytime return has nothing feasible to give and it raises instead.)
@pytest.mark.parametrize(("solver", "role"), [("qp", "ac"), ("qp", "bc"), ("slsqp", "bc")])
def test_anytime_cut_returns_a_feasible_plan_no_worse_than_its_start(solver, role) -> None:  # type: ignore[no-untyped-def]
    """On a fake clock (no sleeping, no machine speed) the budget runs out after a few
    iterations: the solve returns instead of raising, marks itself cut short, and the
    plan is feasible, with a cost no higher than the start's when that is feasible."""
    params, x = _fleet()
    goals = targets(params, initial_state(params, jitter=0.01, seed=0)) if role == "ac" else None
    free = MPCController(params, role, goals=goals, solver=solver)
    free.plan(x)
    assert free.last_info is not None
    assert not free.last_info.cut_short
    full_iterations = free.last_info.iterations
    ctrl = MPCController(params, role, goals=goals, solver=solver, budget=6.0 if solver == "qp" else 15.0,
                         clock=FakeClock())
    guess = ctrl._initial_guess()
    plan = ctrl.plan(x)
    info = ctrl.last_info
    assert info is not None
    assert info.cut_short, info
    assert info.status == CUT_SHORT
    assert info.iterations < full_iterations
    a = ctrl._warm
    assert a is not None
    assert is_feasible(ctrl, x, a, tol=TOL)
    assert np.max(np.hypot(*plan.reshape(-1, 2).T)) <= params.a_max
    if is_feasible(ctrl, x, guess):  # else the first step lands inside the bounds
        assert ctrl.cost(x, a)[0] <= ctrl.cost(x, guess)[0] * (1 + 1e-12)


def test_anytime_cut_of_the_qp_follows_the_forecast_exactly() -> None:
    """With a clock that advances one unit per reading, every QP iteration costs the
    same number of readings, so the cut comes at a predictable iteration: the budget
    left must cover FORECAST_MARGIN mean iterations. Larger budgets never cut earlier."""
    params, x = _fleet()
    done = []
    for budget in (6.0, 12.0, 24.0, 48.0):
        ctrl = MPCController(params, "bc", solver="qp", budget=budget, clock=FakeClock())
        ctrl.plan(x)
        assert ctrl.last_info is not None
        done.append(ctrl.last_info.iterations)
    assert done == sorted(done)
    assert done[0] >= 1  # the first iteration always runs


def test_anytime_solve_without_a_feasible_iterate_still_raises() -> None:
    """Adversarial start: every agent at 1.5 v_max, so no plan meets the speed bound at
    the first steps and no iterate is feasible; past its budget the solve raises
    (the architecture counts a missed deadline) instead of returning an infeasible plan."""
    params = RobotParams(n_agents=3, horizon=4)
    angle = np.array([0.3, 2.0, 4.0])
    V = 1.5 * params.v_max * np.stack([np.cos(angle), np.sin(angle)], axis=1)
    P = np.array([[0.0, 0.0], [4.0, 0.0], [0.0, 4.0]])
    x = np.concatenate([P, V], axis=1).reshape(-1)
    ctrl = MPCController(params, "bc", solver="qp", budget=1e-9)
    with pytest.raises(MPCBudgetExceeded):
        ctrl.plan(x)


def test_no_budget_means_no_cut_and_budgets_are_validated() -> None:
    params, x = _fleet(3, 4, 0)
    ctrl = MPCController(params, "bc", solver="qp", clock=FakeClock(1e6))
    ctrl.plan(x)
    assert ctrl.last_info is not None
    assert not ctrl.last_info.cut_short
    for bad in (0.0, -1.0, float("nan"), float("inf")):
        with pytest.raises(InvalidArgument, match="budget: expected None or a finite number > 0"):
            MPCController(params, "bc", solver="qp", budget=bad)


def test_scenario_budgets_reach_the_controllers_and_the_library_default_has_none() -> None:
    default = make_system(RobotScenario(n_agents=3, steps=1, solver="qp"))
    assert default.ac.budget is None
    assert default.bc.budget is None
    assert default.bsa.lbc_deadline is None
    assert default.bsa.dm.config.deadline is None
    system = make_system(RobotScenario(n_agents=3, steps=1, solver="qp", ac_budget=0.05, lbc_deadline=0.16))
    assert system.ac.budget == 0.05
    assert system.bc.budget == pytest.approx(0.16 - robots_system.LBC_MARGIN)
    assert system.bsa.lbc_deadline == 0.16
    # A tiny LBC deadline keeps a positive BC budget (half the deadline).
    assert RobotScenario(lbc_deadline=0.01).bc_budget == pytest.approx(0.005)


def test_cut_short_solves_are_counted_in_the_summary() -> None:
    """An AC budget of 1e-9 s: every AC call needing more than one iteration is cut
    after its first (deterministic: the budget is always gone). The run stays safe
    (the DM gates every proposal) and the summary counts the cuts."""
    run = run_scenario(RobotScenario(n_agents=4, steps=4, solver="qp", ac_budget=1e-9))
    assert run.ac_cut is not None
    assert run.bc_cut is not None
    calls = run.ac_time.size
    assert calls >= 1
    assert run.ac_cut.size == calls
    assert np.sum(run.bc_cut) == 0
    assert np.sum(run.ac_cut) >= 1
    rows = dict(run.rows())
    assert rows["MPC solves cut short (anytime)"] == (
        f"AC {int(np.sum(run.ac_cut))} of {calls}, BC 0 of {run.bc_cut.size}")
    for xs in run.trace.states:
        assert min_pair_distance(xs, 4) >= run.params.d_min
    # Without budgets the row is not shown (the library's summary is unchanged).
    plain = run_scenario(RobotScenario(n_agents=4, steps=1, solver="qp"))
    assert "MPC solves cut short (anytime)" not in dict(plain.rows())


def test_default_budgets_fit_the_period_with_margin() -> None:
    total = ((robots_system.DEFAULT_AC_BUDGET or 0.0) + robots_system.DEFAULT_LBC_DEADLINE
             + robots_system.DEFAULT_CHECK_DEADLINE)
    assert total <= 0.3 - 0.01
    assert robots_cli._AC_BUDGET_HELP == robots_system.DEFAULT_AC_BUDGET
    assert robots_cli._LBC_DEADLINE_HELP == robots_system.DEFAULT_LBC_DEADLINE
    assert robots_cli._CHECK_DEADLINE_HELP == robots_system.DEFAULT_CHECK_DEADLINE


def _args(*argv: str) -> argparse.Namespace:
    from bbverify.cli import build_parser

    return build_parser().parse_args(["run", "robots", *argv])


def test_cli_budget_flags_parse_to_the_scenario() -> None:
    off = robots_cli._scenario(_args("--agents", "4", "--no-deadlines"))
    assert (off.ac_budget, off.lbc_deadline, off.check_deadline) == (None, None, None)
    assert off.solver == "slsqp"
    for argv in ((), ("--real-time",)):  # on by default; --real-time says the same
        on = robots_cli._scenario(_args("--agents", "4", *argv))
        assert (on.ac_budget, on.lbc_deadline, on.check_deadline) == (
            robots_system.DEFAULT_AC_BUDGET, robots_system.DEFAULT_LBC_DEADLINE, robots_system.DEFAULT_CHECK_DEADLINE)
        assert on.solver == "qp"
    some = robots_cli._scenario(_args("--agents", "4", "--ac-budget", "0.05"))
    assert (some.ac_budget, some.lbc_deadline) == (0.05, robots_system.DEFAULT_LBC_DEADLINE)


@pytest.mark.parametrize(("argv", "message"), [
    (["--ac-budget", "0"], "--ac-budget must be a number > 0"),
    (["--ac-budget", "nan"], "--ac-budget must be a number > 0"),
    (["--ac-budget", "-0.1"], "--ac-budget must be a number > 0"),
    (["--lbc-deadline", "inf"], "--lbc-deadline must be a number > 0"),
    (["--no-deadlines", "--ac-budget", "0.1"], "--no-deadlines contradicts --ac-budget"),
    (["--no-deadlines", "--real-time"], "--no-deadlines contradicts --real-time"),
    (["--uncertainty", "sensor", "--real-time"], "--uncertainty runs have no deadlines"),
])
def test_cli_bad_budget_flags_are_one_line_usage_errors_before_any_work(argv, message, capsys, monkeypatch) -> None:  # type: ignore[no-untyped-def]
    def no_work(*args, **kwargs):  # type: ignore[no-untyped-def]
        raise AssertionError("a run started despite the bad option")

    monkeypatch.setattr(robots_system, "run_scenario", no_work)
    assert robots_cli.run(_args(*argv)) == 2
    err = capsys.readouterr().err.strip()
    assert message in err
    assert len(err.splitlines()) == 1


def test_cli_prints_the_cut_short_row_with_budgets(capsys) -> None:  # type: ignore[no-untyped-def]
    assert robots_cli.run(_args("--agents", "3", "--steps", "2", "--quiet", "--ac-budget", "1e-9")) == 0
    out = capsys.readouterr().out
    assert re.search(r"MPC solves cut short \(anytime\)\s+AC \d+ of \d+, BC \d+ of \d+", out)
    assert "AC budget 1e-09 s" in out
