"""Benchmarks of the robot case study (run on demand, never in the test suite).

    /work/venv/bin/python benchmarks/bench_robots.py [--quick] [--skip-run]

Prints medians (and ratios against a baseline measured in the same run):

1. MPC time per controller call, SLSQP vs the sequential convex QP on clarabel's
   native API (QP) and the cvxpy + clarabel SCP, for 7 and 12 agents, AC and BC, on
   states along a 7/12-agent run (the baseline is SLSQP).
2. The DM check time: deterministic (rollout + exact divergence certificate, and
   the paper's ray check) and uncertain (the reach library's zonotope checker,
   sensor and disturbance), each with its kernel re-check; the baseline is the
   plain rollout of the deterministic check.
3. A whole 12-agent stress run (wall time, per-step medians).
4. Per step of the stress scenario at 7, 12, 16 and 20 agents, for each MPC solver
   (``--solvers``, default QP and SLSQP, in the same run; the ratio column is the
   whole-step median against SLSQP's): AC, BC (the LBC's solve), AC + BC per step, DM
   check and the whole step (AC + LBC + check), median and p95, against the 0.3 s
   period; without deadlines (the library default) and with the defaults of
   ``bbverify run robots --real-time`` (``robots.system.DEFAULT_AC_BUDGET``,
   ``DEFAULT_LBC_DEADLINE`` and ``DEFAULT_CHECK_DEADLINE``): misses per controller,
   the solves the anytime budgets cut short, and the AC's share of steps.
5. Closed loop on the paper's scenes (7 agents: recovery; 12 agents: stress test, to
   all targets), per solver: targets reached, rejections, minimum separation (at
   the samples and between them), whole-step median / p95.

The machine has 2 shared, noisy cores: medians over repeats, and the numbers move
with the load.
"""

from __future__ import annotations

import argparse
import itertools
import os
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bbverify import CommandSequence, kernel
from bbverify.robots import (
    MPCController,
    RobotParams,
    initial_state,
    make_checker,
    make_lbc,
    paper_recovery_scenario,
    paper_stress_scenario,
    robot_plant,
    run_scenario,
    targets,
)
from bbverify.robots.mpc import SOLVERS


def states_along_run(n: int, steps: int) -> list[np.ndarray]:
    """States visited by a (SLSQP) AC-only run from the start: early, crowded, late."""
    params = RobotParams(n_agents=n)
    x = initial_state(params, jitter=0.01, seed=0)
    ac = MPCController(params, "ac", goals=targets(params, x))
    plant = robot_plant(params)
    out = [x]
    for _ in range(steps):
        x = plant.step(x, ac(x))
        out.append(x)
    return out


def bench_mpc(n: int, samples: list[int], repeats: int) -> dict[str, float]:
    params = RobotParams(n_agents=n)
    states = states_along_run(n, max(samples) + 1)
    goals = targets(params, states[0])
    med = {}
    for solver in ("slsqp", "qp", "scp"):
        for role in ("ac", "bc"):
            times = []
            for k in samples:
                for _ in range(repeats):
                    # A fresh controller warm-started by one solve at the previous
                    # state: the situation of a call inside a run.
                    ctrl = MPCController(params, role, goals=goals if role == "ac" else None, solver=solver)
                    ctrl.plan(states[max(k - 1, 0)])
                    start = time.perf_counter()
                    ctrl.plan(states[k])
                    times.append(time.perf_counter() - start)
            med[f"{solver}/{role}"] = float(np.median(times))
    return med


def _timeit(fn, repeats: int) -> float:
    fn()
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return float(np.median(times))


def bench_dm(repeats: int) -> dict[str, float]:
    params = RobotParams(n_agents=7)
    states = states_along_run(7, 10)
    x = states[10]
    bc = MPCController(params, "bc")
    ac = MPCController(params, "ac", goals=targets(params, states[0]))
    proposal = make_lbc(params, bc)(x, ac(x))
    out = {}
    for variant in ("exact", "paper"):
        checker = make_checker(params, variant)
        result = checker.check(x, proposal)
        out[f"deterministic {variant}: check"] = _timeit(lambda: checker.check(x, proposal), repeats)
        if result.certificate is not None:
            out[f"deterministic {variant}: kernel re-check"] = _timeit(
                lambda: kernel.check_proposal(result.certificate, checker.problem, x, proposal.commands), repeats)
    plant = robot_plant(params)
    spec = make_checker(params).spec

    def rollout() -> None:
        s = x
        for u in proposal.commands:
            spec.min_margin(s)
            s = plant.step(s, u)

    out["baseline: plain rollout with margins"] = _timeit(rollout, repeats)
    try:
        from bbverify.robots.uncertain import (
            run_uncertain_scenario,
            uncertain_checker,
            uncertain_scenario,
        )
    except ImportError:
        return out
    # Each uncertain scene's own proposal at k = 10 (controllers planning below the
    # limits, see bbverify.robots.uncertain.BOUND_MARGINS), from the state the DM sees
    # (the measured state under sensor error, the true state under disturbance).
    for kind in ("sensor", "disturbance"):
        urun = run_uncertain_scenario(uncertain_scenario(kind, steps=10), kind)
        ux = urun.observed[9] if urun.observed is not None else urun.trace.states[9]
        uprop = CommandSequence(urun.proposals[9])
        checker = uncertain_checker(params, kind)
        result = checker.check(ux, uprop)
        out[f"uncertain {kind}: check ({result.verdict.name})"] = _timeit(
            lambda c=checker: c.check(ux, uprop), repeats)
        if result.certificate is not None:
            out[f"uncertain {kind}: kernel re-check"] = _timeit(
                lambda c=checker, r=result: kernel.check_proposal(r.certificate, c.problem, ux, uprop.commands),
                repeats)
    # The paper's scene of the reach issue (box bounds of the reach sets at all steps).
    from bbverify.reachability_checker import robot_scene

    for case, kind in (("A", "sensor"), ("B", "disturbance")):
        checker, xs, prop = robot_scene(case)
        out[f"reach-issue scene {case} ({kind}): check"] = _timeit(lambda: checker.check(xs, prop), repeats)
        plan = checker.spec.plan(len(prop))
        out[f"reach-issue scene {case} ({kind}): box bounds, all steps"] = _timeit(
            lambda: plan.propagate(xs, prop.commands).box_bounds(), repeats)
    return out


def _p(a: np.ndarray, q: float) -> float:
    return float(np.percentile(a, q)) if a.size else float("nan")


def _ms(a: np.ndarray) -> str:
    return f"{1e3 * np.median(a):.0f} / {1e3 * _p(a, 95):.0f}" if a.size else "n/a"


def _step_times(run) -> np.ndarray:  # type: ignore[no-untyped-def]
    tr = run.trace
    return np.asarray(tr.ac_time) + np.asarray(tr.lbc_time) + np.asarray(tr.check_time)


def _ac_plus_bc(run) -> np.ndarray:  # type: ignore[no-untyped-def]
    """AC + BC seconds per step with both calls (each BC call follows its step's AC call;
    a step whose LBC missed its deadline counts the deadline, the LBC's time)."""
    tr = run.trace
    called = np.asarray(tr.ac_time) > 0
    return (np.asarray(tr.ac_time) + np.asarray(tr.lbc_time))[called & (np.asarray(tr.lbc_time) > 0)]


def bench_steps(sizes: list[int], steps: int, deadlines: bool, solvers: list[str]) -> None:
    from dataclasses import replace

    from bbverify.robots.system import (
        DEFAULT_AC_BUDGET,
        DEFAULT_CHECK_DEADLINE,
        DEFAULT_LBC_DEADLINE,
    )

    print(f"\n4. Per-step times, stress scenario, {steps} steps per size (ms, median / p95; "
          "period 300 ms; ratio: whole-step median / SLSQP's, same run)")
    print("| agents | MPC | deadlines | AC | BC | AC + BC | DM check | whole step | ratio | steps over 0.3 s "
          "| LBC / check misses | cut short AC / BC | AC share | rejections | min sep | load |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for n in sizes:
        base_median: dict[str, float] = {}
        # SLSQP first: the other solvers' ratios refer to its medians of this run.
        for solver in sorted(solvers, key=lambda s: s != "slsqp"):
            base = paper_stress_scenario(n_agents=n, steps=steps, stop_when_reached=False, solver=solver)
            variants = [("off", base)]
            if deadlines:
                variants.append(("on", replace(base, ac_budget=DEFAULT_AC_BUDGET, lbc_deadline=DEFAULT_LBC_DEADLINE,
                                                check_deadline=DEFAULT_CHECK_DEADLINE)))
            for label, scenario in variants:
                run = run_scenario(scenario)
                tr = run.trace
                step = _step_times(run)
                check = np.asarray(tr.check_time)[np.asarray(tr.check_time) > 0]
                misses = tr.deadline_misses(("MPCBudgetExceeded",))
                med = float(np.median(step))
                if solver == "slsqp":
                    base_median[label] = med
                ref = base_median.get(label)
                ratio = f"{med / ref:.2f}" if ref else "-"
                both = _ac_plus_bc(run)
                cuts = "n/a" if run.ac_cut is None or run.bc_cut is None else (
                    f"{int(np.sum(run.ac_cut))} / {int(np.sum(run.bc_cut))}")
                print(f"| {n} | {solver} | {label} | {_ms(run.ac_time)} | {_ms(run.bc_time)} | {_ms(both)} | "
                      f"{_ms(check)} | {_ms(step)} | {ratio} | {int(np.sum(step > 0.3))} of {step.size} | "
                      f"{misses['lbc']} / {misses['check']} | {cuts} | {100 * tr.transparency:.0f}% | "
                      f"{len(tr.rejections)} | {run.min_separation:.3f} | {os.getloadavg()[0]:.1f} |",
                      flush=True)


def bench_closed_loop(sizes: list[int], solvers: list[str], steps: int | None, with_deadlines: bool = False) -> None:
    from bbverify.robots.system import (
        DEFAULT_AC_BUDGET,
        DEFAULT_CHECK_DEADLINE,
        DEFAULT_LBC_DEADLINE,
    )

    on = {"ac_budget": DEFAULT_AC_BUDGET, "lbc_deadline": DEFAULT_LBC_DEADLINE,
          "check_deadline": DEFAULT_CHECK_DEADLINE}
    print("\n5. Closed loop on the paper's scenes: outcomes per MPC solver"
          + (" and deadline setting (on: the --real-time defaults)" if with_deadlines else " (no deadlines)"))
    print("| scene | MPC | deadlines | steps | targets | rejections (k) | min sep samples / between | "
          "AC | BC | AC + BC | whole step (ms, median / p95) | cut short AC / BC | load |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for n, solver, label in itertools.product(sizes, solvers, ("off", "on") if with_deadlines else ("off",)):
        extra: dict[str, Any] = {} if steps is None else {"steps": steps}
        if label == "on":
            extra.update(on)
        scenario = (paper_recovery_scenario(solver=solver, **extra) if n == 7
                    else paper_stress_scenario(n_agents=n, solver=solver, **extra))
        run = run_scenario(scenario)
        tr = run.trace
        rej = ", ".join(str(k + 1) for k in tr.rejections)
        cuts = "n/a" if run.ac_cut is None or run.bc_cut is None else (
            f"{int(np.sum(run.ac_cut))} / {int(np.sum(run.bc_cut))}")
        print(f"| {n} ({'recovery' if n == 7 else 'stress'}) | {solver} | {label} | {tr.steps} | "
              f"{run.targets_reached} / {n} | {len(tr.rejections)} ({rej}) | "
              f"{run.min_separation:.4f} / {run.min_continuous_separation:.4f} | {_ms(run.ac_time)} | "
              f"{_ms(run.bc_time)} | {_ms(_ac_plus_bc(run))} | {_ms(_step_times(run))} | {cuts} | "
              f"{os.getloadavg()[0]:.1f} |", flush=True)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--quick", action="store_true", help="fewer samples")
    parser.add_argument("--skip-run", action="store_true", help="skip the whole 12-agent run")
    parser.add_argument("--skip-mpc", action="store_true", help="skip the MPC comparison")
    parser.add_argument("--skip-dm", action="store_true", help="skip the DM check timings")
    parser.add_argument("--sizes", type=int, nargs="+", default=[7, 12, 16, 20],
                        help="fleet sizes of the per-step table (part 4)")
    parser.add_argument("--steps", type=int, default=None,
                        help="steps per size in part 4 (default 30; --quick: 4)")
    parser.add_argument("--no-deadline-runs", action="store_true",
                        help="part 4 without the runs under the default deadlines")
    parser.add_argument("--only-steps", action="store_true", help="run part 4 only")
    parser.add_argument("--mpc-sizes", type=int, nargs="+", default=[7, 12],
                        help="fleet sizes of the MPC comparison (part 1)")
    parser.add_argument("--only-mpc", action="store_true", help="run part 1 only")
    parser.add_argument("--solvers", nargs="+", default=["qp", "slsqp"], choices=list(SOLVERS),
                        help="MPC solvers of parts 4 and 5 (default: qp slsqp)")
    parser.add_argument("--closed-loop-sizes", type=int, nargs="+", default=None,
                        help="fleet sizes of part 5 (default 7 12; --quick: 7)")
    parser.add_argument("--skip-closed-loop", action="store_true", help="skip part 5")
    parser.add_argument("--closed-loop-deadlines", action="store_true",
                        help="part 5 also with the --real-time defaults")
    parser.add_argument("--only-closed-loop", action="store_true", help="run part 5 only")
    args = parser.parse_args()
    if args.only_closed_loop:
        args.skip_mpc = args.skip_dm = args.skip_run = True
    if args.only_steps:
        args.skip_mpc = args.skip_dm = args.skip_run = args.skip_closed_loop = True
    repeats = 1 if args.quick else 3
    samples = [3, 12] if args.quick else [2, 8, 12, 16, 20]
    print(f"bench_robots  (pid {os.getpid()}, load average {os.getloadavg()[0]:.2f})")
    print("\n1. MPC time per controller call (median over states along a run)")
    for n in () if args.skip_mpc else args.mpc_sizes:
        med = bench_mpc(n, samples, repeats)
        for role in ("ac", "bc"):
            s, q, c = med[f"slsqp/{role}"], med[f"qp/{role}"], med[f"scp/{role}"]
            print(f"   {n:2d} agents {role.upper()}: SLSQP {1e3 * s:8.1f} ms   QP {1e3 * q:8.1f} ms   "
                  f"SCP {1e3 * c:8.1f} ms   QP / SLSQP = {q / s:5.2f}   SCP / SLSQP = {c / s:5.2f}")
    if args.only_mpc:
        args.skip_dm = args.skip_run = True
    if not args.skip_dm:
        print("\n2. DM check time, 7 agents, a 12-command proposal at k = 10 (median)")
        dm = bench_dm(20 if args.quick else 100)
        base = dm["baseline: plain rollout with margins"]
        for key, value in dm.items():
            print(f"   {key:55s} {1e3 * value:8.3f} ms   x{value / base:6.2f} of the baseline")
    if not args.skip_run:
        print("\n3. Whole 12-agent stress run (SLSQP, exact certificate)")
        start = time.perf_counter()
        run = run_scenario(paper_stress_scenario())
        wall = time.perf_counter() - start
        tr = run.trace
        print(f"   steps {tr.steps}, rejections {len(tr.rejections)}, min separation "
              f"{run.min_separation:.4f}, targets {run.targets_reached}/12")
        print(f"   wall {wall:.1f} s = {wall / tr.steps:.3f} s per step; medians: AC "
              f"{1e3 * np.median(run.ac_time):.1f} ms, BC {1e3 * np.median(run.bc_time):.1f} ms, "
              f"DM check {1e3 * np.median(tr.check_time):.2f} ms")
    if args.only_mpc:
        return 0
    steps = args.steps if args.steps is not None else (4 if args.quick else 30)
    if not args.only_closed_loop:
        bench_steps(args.sizes, steps, deadlines=not args.no_deadline_runs, solvers=args.solvers)
    if not args.skip_closed_loop:
        sizes = args.closed_loop_sizes or ([7] if args.quick else [7, 12])
        bench_closed_loop(sizes, args.solvers, 6 if args.quick else None, args.closed_loop_deadlines)
    print(f"\nload average at the end {os.getloadavg()[0]:.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
