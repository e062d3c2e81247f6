"""The sequential convex QP MPC (``solver="qp"``): constraints, closed loop, CLI, benchmark.

Tolerances: clarabel stops at feasibility residuals of 1e-7 relative to the data
(``tol_feas``), whose entries here are at most ~10 (positions, speeds); 1e-6 on
norms of order 1 covers that with room. Both MPC bounds sit 1% inside the plant's
(``bound_margin``), so a 1e-6 overshoot of ``a_bound`` / ``v_bound`` still leaves
the commands inside ``a_max`` / ``v_max``.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

pytest.importorskip("clarabel")

from bbverify.errors import InvalidArgument
from bbverify.robots import (
    MPCController,
    MPCWeights,
    RobotParams,
    min_pair_distance,
    paper_recovery_scenario,
    paper_stress_scenario,
    run_scenario,
)
from bbverify.robots.qp_mpc import _predict, solve_qp

ROOT = Path(__file__).resolve().parents[2]
TOL = 1e-6


@st.composite
def scenes(draw: st.DrawFn) -> tuple[RobotParams, np.ndarray, str, float | None]:
    """A random fleet: positions at least d_min apart, speeds below 0.9 v_bound."""
    n = draw(st.integers(2, 5))
    horizon = draw(st.integers(2, 6))
    params = RobotParams(n_agents=n, horizon=horizon)
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    spread = draw(st.floats(2.0, 8.0))
    P = np.zeros((n, 2))
    for i in range(n):  # rejection sampling of separated positions
        for _ in range(200):
            p = rng.uniform(-spread, spread, 2)
            if i == 0 or np.min(np.hypot(*(P[:i] - p).T)) >= params.d_min:
                break
        P[i] = p
    speed = rng.uniform(0.0, 0.9 * 0.99 * params.v_max, n)
    angle = rng.uniform(0, 2 * np.pi, n)
    V = np.stack([speed * np.cos(angle), speed * np.sin(angle)], axis=1)
    x = np.concatenate([P, V], axis=1).reshape(-1)
    role = draw(st.sampled_from(["ac", "bc"]))
    separation = draw(st.sampled_from([None, params.d_min, 1.0]))
    return params, x, role, separation


def _controller(params: RobotParams, role: str, separation: float | None, **kw) -> MPCController:  # type: ignore[no-untyped-def]
    goals = -np.asarray(np.arange(2 * params.n_agents), dtype=float).reshape(-1, 2) if role == "ac" else None
    return MPCController(params, role, goals=goals, solver="qp", separation=separation, **kw)


@given(scenes())
def test_qp_solution_meets_acceleration_and_speed_bounds(scene) -> None:  # type: ignore[no-untyped-def]
    """The SCP's iterate (before plan()'s saturation) meets |a| <= a_bound and
    |v| <= v_bound at every step; hence the plan is within a_max and v_max."""
    params, x, role, separation = scene
    ctrl = _controller(params, role, separation, max_iter=15)
    guess = np.zeros(params.horizon * params.n_agents * 2)
    a, _, status, _ = solve_qp(ctrl, x, guess)
    assert status in (0, 9)
    _, V = _predict(ctrl, x, a)
    assert np.max(np.hypot(*a.reshape(-1, 2).T)) <= ctrl.a_bound + TOL
    assert np.max(np.hypot(*V.reshape(-1, 2).T)) <= ctrl.v_bound + TOL
    assert ctrl.a_bound + TOL < params.a_max
    assert ctrl.v_bound + TOL < params.v_max


@given(scenes())
def test_qp_subproblem_meets_its_linearised_separation_constraints(scene) -> None:  # type: ignore[no-untyped-def]
    """One subproblem's step: every linearised separation row holds up to its slack
    (slack >= 0); rows with zero slack keep the true predicted distance >= d_sep
    (|D| >= u . D, the inner approximation); and pairs pruned as out of reach stay
    >= d_sep apart at every step (the reach bound is a bound for every plan)."""
    params, x, role, separation = scene
    d_sep = params.d_min if separation is None else separation
    ctrl = _controller(params, role, d_sep)
    solve_qp(ctrl, x, np.zeros(params.horizon * params.n_agents * 2))  # builds ctrl._qp
    qp = ctrl._qp
    a = np.zeros(params.horizon * params.n_agents * 2)
    qp.prepare(x, a)
    grad = ctrl.cost(x, a)[1]
    d = qp.solve_step(x, a, grad, 0.0)
    assert d is not None
    slack = qp.last_slack
    assert np.all(slack >= -TOL)
    t, i, j = qp.separation_rows
    P0, _ = _predict(ctrl, x, a)
    P1, _ = _predict(ctrl, x, a + d)
    D0 = P0[t, i] - P0[t, j]
    u = D0 / np.hypot(*D0.T)[:, None]
    D1 = P1[t, i] - P1[t, j]
    assert np.all(np.einsum("qk,qk->q", u, D1) >= d_sep - slack - TOL)
    tight = slack <= TOL
    assert np.all(np.hypot(*D1[tight].T) >= d_sep - 2 * TOL)
    # Pruned pairs: every (t >= 1, pair) not among the rows is >= d_sep apart.
    rows = set(zip(t.tolist(), i.tolist(), j.tolist()))
    for tt in range(1, params.horizon):
        for ii, jj in zip(ctrl._I.tolist(), ctrl._J.tolist()):
            if (tt, ii, jj) not in rows:
                assert np.hypot(*(P1[tt, ii] - P1[tt, jj])) >= d_sep - TOL


def test_separation_constraints_keep_a_head_on_pair_apart() -> None:
    """Two agents on a collision course: with separation constraints (zero slack
    possible: they can brake) the QP's plan keeps them d_min apart at every
    predicted step; the potential-field MPC alone does not promise it."""
    params = RobotParams(n_agents=2, horizon=8)
    x = np.array([-2.5, 0.0, 1.5, 0.0, 2.5, 0.0, -1.5, 0.0])
    goals = np.array([[5.0, 0.0], [-5.0, 0.0]])
    ctrl = MPCController(params, "ac", goals=goals, solver="qp", separation=params.d_min,
                         weights=MPCWeights(w_s=0.0))
    plan = ctrl.plan(x)
    P, _ = _predict(ctrl, x, plan.reshape(-1))
    assert np.min(np.hypot(*(P[1:, 0] - P[1:, 1]).T)) >= params.d_min - TOL
    free = MPCController(params, "ac", goals=goals, solver="qp",
                         weights=MPCWeights(w_s=0.0))
    P_free, _ = _predict(free, x, free.plan(x).reshape(-1))
    assert np.min(np.hypot(*(P_free[1:, 0] - P_free[1:, 1]).T)) < params.d_min


def test_qp_reaches_slsqps_cost_on_a_fleet_state() -> None:
    """Same problem, two solvers: the QP's cost is within 0.1% of SLSQP's (both are
    local solvers from the same start; a different local minimum would show here)."""
    from bbverify.robots import initial_state, targets

    params = RobotParams(n_agents=7)
    x = initial_state(params, jitter=0.01, seed=0)
    for role in ("ac", "bc"):
        goals = targets(params, x) if role == "ac" else None
        costs = []
        for solver in ("slsqp", "qp"):
            ctrl = MPCController(params, role, goals=goals, solver=solver)
            ctrl.plan(x)
            costs.append(ctrl.last_info.cost)
        assert costs[1] <= costs[0] * 1.001 + 1e-9, (role, costs)


def test_qp_recovery_scenario_outcomes_match_the_slsqp_acceptance_numbers() -> None:
    """The paper's 7-agent recovery scene with the QP MPC: today's SLSQP figures are
    1 rejection, 0 of 7 targets (controllers withheld after it by design) and minimum
    separation 1.78; the QP must give rejections within 1 +- 2, the same targets and a
    separation >= d_min. Deterministic: the same run twice is the same run."""
    run = run_scenario(paper_recovery_scenario(solver="qp"))
    again = run_scenario(paper_recovery_scenario(solver="qp"))
    np.testing.assert_array_equal(run.trace.states, again.trace.states)
    n, p = run.params.n_agents, run.params
    assert 1 <= len(run.trace.rejections) <= 3, run.trace.reasons
    assert run.targets_reached == 0
    assert run.withheld_from is not None
    assert run.min_separation >= p.d_min
    assert run.min_continuous_separation >= p.d_min
    for xs in run.trace.states:
        assert min_pair_distance(xs, n) >= p.d_min
        assert np.max(np.hypot(*xs.reshape(n, 4)[:, 2:].T)) <= p.v_max
    assert run.trace.min_margin >= 0


@pytest.mark.slow
def test_qp_stress_scenario_outcomes_match_the_slsqp_acceptance_numbers() -> None:
    """12 agents, stress test, no deadlines: SLSQP gives 9 rejections, 12 / 12 targets,
    minimum separation 1.727; the QP: rejections 7-11 (9 +- 2), all targets, minimum
    separation >= 1.7 (issue 16's bar for a faster solver), at the samples and between."""
    run = run_scenario(paper_stress_scenario(solver="qp"))
    assert 7 <= len(run.trace.rejections) <= 11
    assert run.targets_reached == 12
    assert run.min_separation >= 1.7
    assert run.min_continuous_separation >= 1.7


def test_bad_solver_and_separation_options_raise_one_line_errors() -> None:
    params = RobotParams(n_agents=3)
    with pytest.raises(InvalidArgument, match="solver: expected one of qp, slsqp, scp"):
        MPCController(params, "bc", solver="osqp")
    with pytest.raises(InvalidArgument, match="separation: expected None or a finite number > 0"):
        MPCController(params, "bc", solver="qp", separation=float("nan"))
    with pytest.raises(InvalidArgument, match="need solver='qp'"):
        MPCController(params, "bc", solver="slsqp", separation=1.7)


def test_cli_mpc_flag_is_validated_before_any_work() -> None:
    out = subprocess.run([sys.executable, "-m", "bbverify", "run", "robots", "--mpc", "osqp"],
                         capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert out.returncode == 2
    assert "invalid choice: 'osqp'" in out.stderr
    assert out.stdout == ""


def test_cli_solver_choices_are_the_mpc_modules() -> None:
    from bbverify.robots import cli, mpc

    assert cli.MPC_SOLVERS == mpc.SOLVERS
    assert cli.DEFAULT_MPC in mpc.SOLVERS


def test_cli_runs_with_the_qp_mpc() -> None:
    out = subprocess.run([sys.executable, "-m", "bbverify", "run", "robots", "--agents", "3", "--steps", "3",
                          "--mpc", "qp", "--quiet"], capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert out.returncode == 0, out.stderr
    assert "rejections" in out.stdout


def test_bench_robots_quick_smoke() -> None:
    """The benchmark's --quick mode runs and prints both solvers' rows (no timing assert)."""
    cmd = [sys.executable, str(ROOT / "benchmarks" / "bench_robots.py"), "--quick", "--skip-dm", "--skip-run",
           "--mpc-sizes", "3", "--sizes", "3", "--steps", "2", "--no-deadline-runs",
           "--closed-loop-sizes", "3"]
    out = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT, timeout=900)
    assert out.returncode == 0, out.stderr[-2000:]
    text = out.stdout
    assert "QP / SLSQP" in text
    assert "| 3 | qp | off |" in text
    assert "| 3 | slsqp | off |" in text
    assert "5. Closed loop" in text
    assert "| 3 (stress) | qp |" in text


def test_qp_solve_honours_its_budget() -> None:
    """Without the anytime return, a QP solve past its budget stops with
    MPCBudgetExceeded (the architecture counts it as a deadline miss) and hands its
    iterate on as the next warm start."""
    from bbverify.robots import initial_state
    from bbverify.robots.mpc import MPCBudgetExceeded

    params = RobotParams(n_agents=3, horizon=4)
    x = initial_state(params, jitter=0.01, seed=0)
    bc = MPCController(params, "bc", solver="qp", budget=1e-9, anytime=False)
    with pytest.raises(MPCBudgetExceeded, match="past its budget"):
        bc(x)
    assert MPCController(params, "bc", solver="qp")(x).shape == (4, 6)


@pytest.mark.parametrize(("argv", "expected"), [
    ([], "qp"),  # deadlines are on by default
    (["--real-time"], "qp"),
    (["--lbc-deadline", "0.25"], "qp"),
    (["--real-time", "--mpc", "slsqp"], "slsqp"),
    (["--solver", "scp"], "scp"),
    (["--no-deadlines"], "slsqp"),
])
def test_cli_mpc_default_is_qp_with_deadlines_and_slsqp_offline(argv, expected) -> None:  # type: ignore[no-untyped-def]
    import argparse

    from bbverify.robots import cli

    parser = argparse.ArgumentParser()
    cli.add_arguments(parser)
    assert cli.mpc_solver(parser.parse_args(argv)) == expected


@pytest.mark.parametrize("role", ["ac", "bc"])
def test_qp_from_a_state_faster_than_the_bounds_still_returns_bounded_commands(role) -> None:  # type: ignore[no-untyped-def]
    """Adversarial start: every agent at 1.5 v_max (a state no plan of the controller
    reaches, so the speed cones are infeasible at the first steps). The solver must
    not raise or return NaN; the commands stay within a_max (plan() saturates), and
    the DM, not the controller, is what keeps such a state safe."""
    params = RobotParams(n_agents=3, horizon=4)
    rng = np.random.default_rng(5)
    P = np.array([[0.0, 0.0], [4.0, 0.0], [0.0, 4.0]])
    angle = rng.uniform(0, 2 * np.pi, 3)
    V = 1.5 * params.v_max * np.stack([np.cos(angle), np.sin(angle)], axis=1)
    x = np.concatenate([P, V], axis=1).reshape(-1)
    ctrl = _controller(params, role, None)
    plan = ctrl.plan(x)
    assert np.all(np.isfinite(plan))
    assert np.max(np.hypot(*plan.reshape(-1, 2).T)) <= params.a_max
