"""``bbverify run robots``: run a robot scenario, print its summary, write figures.

Examples
--------
``bbverify run robots --agents 7`` reproduces the paper's recovery scenario
(an unsafe proposal is rejected, the controllers are withheld, the stored sequence
recovers); ``--agents 12`` the stress test with reverse switching. Other fleet
sizes run the stress-test setup.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path
from typing import Any

from bbverify._cli_checks import (
    add_isolation_argument,
    isolation_option,
    reports_usage_errors,
)

__all__ = ["add_arguments", "run"]

#: ``--mpc`` choices (a copy of ``bbverify.robots.mpc.SOLVERS``; tests check they agree,
#: so that ``--help`` needs no numpy import) and the defaults: SLSQP without deadlines
#: (the CLI's default: the paper's figures, README's case-study table), the QP with them
#: (``--real-time``; measured 0.1-0.5x SLSQP's step median, and under the deadlines the
#: only one whose BC finishes at 12 agents; README "Robots' MPC solver").
MPC_SOLVERS = ("qp", "slsqp", "scp")
DEFAULT_MPC = "slsqp"
DEFAULT_MPC_REAL_TIME = "qp"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``bbverify run robots``."""
    parser.add_argument("--agents", type=int, default=7,
                        help="number of agents (7: the recovery scenario, 12: the stress test)")
    parser.add_argument("--uncertainty", choices=["sensor", "disturbance"], default=None,
                        help="check proposals over reachable sets (needs the reach library)")
    parser.add_argument("--certificate", choices=["exact", "paper"], default="exact",
                        help="terminal certificate: exact (sound, default) or the paper's "
                             "ray check (unsound, for reproduction)")
    parser.add_argument("--between-samples", action="store_true",
                        help="same as --separation continuous (kept for older scripts)")
    parser.add_argument("--separation", choices=["continuous", "samples"], default=None,
                        help="continuous: every pair >= d_min at all times, between samples "
                             "too (default); samples: at the sampling instants only (the "
                             "paper's check; the default with --certificate paper)")
    # RPI hold terminal (issue 15): the old zero-tail assumption, only on request.
    parser.add_argument("--transient-disturbance", action="store_true",
                        help="with --uncertainty disturbance: assume the disturbance stops after "
                             "each proposal's horizon (zero tail, divergence certificate) instead "
                             "of the default sound hold terminal under a persistent disturbance")
    parser.add_argument("--seed", type=int, default=0, help="seed of the run (default 0)")
    parser.add_argument("--steps", type=int, default=None,
                        help="maximum number of steps (default: the scenario's)")
    parser.add_argument("--mpc", "--solver", dest="solver", choices=list(MPC_SOLVERS), default=None,
                        help=f"MPC solver of the AC and the BC: qp = sequential convex QP on clarabel's "
                             "native API, slsqp = scipy SLSQP with analytic Jacobians, scp = cvxpy + "
                             f"clarabel SCP (default {DEFAULT_MPC}; {DEFAULT_MPC_REAL_TIME} with deadlines, "
                             "when clarabel is installed; --solver: older spelling)")
    parser.add_argument("--out", type=Path, default=None,
                        help="write the trace, PNG figures and an animated GIF here")
    parser.add_argument("--no-gif", action="store_true", help="skip the animated GIF")
    parser.add_argument("--quiet", action="store_true", help="no progress on stderr")
    add_isolation_argument(parser)
    _add_deadline_arguments(parser)



#: The help text's copy of robots.system's defaults (tests/scale checks they agree).
_AC_BUDGET_HELP, _LBC_DEADLINE_HELP, _CHECK_DEADLINE_HELP = None, 0.16, 0.10


def _add_deadline_arguments(parser: argparse.ArgumentParser) -> None:
    """``--ac-budget``, ``--lbc-deadline``, ``--check-deadline``, ``--no-deadlines``
    (defaults: robots.system)."""
    group = parser.add_argument_group(
        "real time (one step every dt = 0.3 s; deadlines are on by default, except with "
        "--uncertainty; --no-deadlines for offline studies and the paper's figures)")
    group.add_argument("--real-time", action="store_true",
                       help=f"the default: deadlines inside the period, LBC {_LBC_DEADLINE_HELP} s (late = no "
                            f"proposal; its MPC returns its best feasible plan a little earlier, or the LBC "
                            f"proposes z then braking to rest), check {_CHECK_DEADLINE_HELP} s (late = "
                            f"rejection); the AC is not capped unless --ac-budget is given")
    group.add_argument("--ac-budget", type=float, default=None, metavar="S",
                       help="seconds the AC's MPC may take (implies --real-time)")
    group.add_argument("--lbc-deadline", type=float, default=None, metavar="S",
                       help="seconds the LBC may take (implies --real-time)")
    group.add_argument("--check-deadline", type=float, default=None, metavar="S",
                       help="seconds the DM's check may take (implies --real-time)")
    group.add_argument("--no-deadlines", action="store_true",
                       help="no deadlines, no budgets (results independent of the machine's speed: offline "
                            "studies, the paper's figures)")


def mpc_solver(args: argparse.Namespace) -> str:
    """The MPC solver: ``--mpc`` if given, else the QP with deadlines (when clarabel is
    installed) and SLSQP without."""
    chosen = getattr(args, "solver", None)
    if chosen is not None:
        return str(chosen)
    return default_mpc(args)


def default_mpc(args: argparse.Namespace) -> str:
    """The solver without ``--mpc``: the QP with deadlines (when clarabel is installed),
    SLSQP without."""
    import importlib.util

    if deadline_options(args)["lbc_deadline"] is not None and importlib.util.find_spec("clarabel") is not None:
        return DEFAULT_MPC_REAL_TIME
    return DEFAULT_MPC


def deadline_options(args: argparse.Namespace) -> dict[str, float | None]:
    """The scenario's ``ac_budget``, ``lbc_deadline`` and ``check_deadline`` chosen on the
    command line: by default (``--real-time`` says the same) the defaults of
    :mod:`bbverify.robots.system` for those not given; none with ``--no-deadlines`` or
    ``--uncertainty`` (whose runner has none)."""
    from bbverify.robots.system import (
        DEFAULT_AC_BUDGET,
        DEFAULT_CHECK_DEADLINE,
        DEFAULT_LBC_DEADLINE,
    )

    ac = getattr(args, "ac_budget", None)
    lbc = getattr(args, "lbc_deadline", None)
    check = getattr(args, "check_deadline", None)
    if getattr(args, "no_deadlines", False) or getattr(args, "uncertainty", None) is not None:
        return {"ac_budget": None, "lbc_deadline": None, "check_deadline": None}
    return {"ac_budget": DEFAULT_AC_BUDGET if ac is None else ac,
            "lbc_deadline": DEFAULT_LBC_DEADLINE if lbc is None else lbc,
            "check_deadline": DEFAULT_CHECK_DEADLINE if check is None else check}


def _deadline_lines(result, scenario) -> list[tuple[str, str]]:  # type: ignore[no-untyped-def]
    """Summary rows: deadlines, misses per controller, worst step."""
    import numpy as np

    trace = result.trace
    misses = trace.deadline_misses(("MPCBudgetExceeded",))
    lbc, check = misses["lbc"], misses["check"]
    step = np.asarray(trace.ac_time) + np.asarray(trace.lbc_time) + np.asarray(trace.check_time)
    worst = f"{step.max():.3f} s at k = {int(np.argmax(step)) + 1}" if step.size else "n/a"
    if scenario.lbc_deadline is None and scenario.check_deadline is None and scenario.ac_budget is None:
        what = "off (--no-deadlines or --uncertainty)"
    else:
        ac_budget = "none" if scenario.ac_budget is None else f"{scenario.ac_budget} s"
        what = (f"AC budget {ac_budget}, LBC {scenario.lbc_deadline} s, "
                f"check {scenario.check_deadline} s (period 0.3 s)")
    # (the solves cut short by the budgets are a row of result.rows() when budgets are set)
    return [("deadlines", what), ("deadline misses", f"LBC {lbc}, check {check} of {step.size} steps"),
            ("worst step (AC + LBC + check)", worst)]


#: Fleet sizes the dense MPC handles: its cost has agents^2 pair terms per step.
MAX_AGENTS = 50
MAX_STEPS = 10_000


def _scenario(args: argparse.Namespace):  # type: ignore[no-untyped-def]
    from bbverify.robots.system import paper_recovery_scenario, paper_stress_scenario

    overrides = {"n_agents": args.agents, "certificate": args.certificate, "seed": args.seed,
                 "solver": mpc_solver(args), "separation": args.separation,
                 "between_samples": True if args.between_samples else None,
                 "isolation": isolation_option(args), **deadline_options(args)}
    if args.steps is not None:
        overrides["steps"] = args.steps
    if args.agents == 7:
        return paper_recovery_scenario(**overrides)
    return paper_stress_scenario(**overrides)


def output_stem(args: argparse.Namespace) -> str:
    """File-name stem of a run's outputs: the fleet size and every non-default variant,
    so runs with different options can share one ``--out`` without overwriting."""
    parts = [f"robots_{args.agents}"]
    if args.uncertainty is not None:
        parts.append(args.uncertainty)
        if getattr(args, "transient_disturbance", False):
            parts.append("transient")
    elif args.certificate != "exact":
        parts.append(f"{args.certificate}-certificate")
    default_separation = "samples" if args.certificate == "paper" else "continuous"
    separation = "continuous" if args.between_samples else (getattr(args, "separation", None) or default_separation)
    if separation != default_separation:
        parts.append(f"{separation}-separation")
    if mpc_solver(args) != default_mpc(args):
        parts.append(mpc_solver(args))
    if args.seed != 0:
        parts.append(f"seed{args.seed}")
    if isolation_option(args) is not None:
        parts.append(f"{isolation_option(args)}-isolation")
    return "_".join(parts)


def isolation_text(isolation: str | None) -> str:
    """The summary row of where the controllers ran."""
    return "in-process" if isolation is None else "in a worker process (--isolation process)"


def validate(args: argparse.Namespace) -> None:
    """Refuse bad options before any work (:class:`~bbverify._cli_checks.UsageError`)."""
    from bbverify._cli_checks import UsageError, check_int, check_out_dir, require

    prog = "bbverify run robots"
    check_int(prog, "--agents", args.agents, 2, MAX_AGENTS,
              " (the dense MPC grows as agents^2 per step)")
    check_int(prog, "--steps", args.steps, 0, MAX_STEPS)
    timing = (("--ac-budget", args.ac_budget), ("--lbc-deadline", args.lbc_deadline),
              ("--check-deadline", args.check_deadline))
    for flag, value in timing:
        if value is not None and not (math.isfinite(value) and value > 0):
            raise UsageError(prog, f"{flag} must be a number > 0, got {value}")
    given = [flag for flag, value in timing if value is not None] + (["--real-time"] if args.real_time else [])
    if args.no_deadlines and given:
        raise UsageError(prog, f"--no-deadlines contradicts {', '.join(given)}")
    if args.uncertainty is not None and given:
        raise UsageError(prog, f"--uncertainty runs have no deadlines; drop {', '.join(given)}")
    if args.between_samples and args.separation == "samples":
        raise UsageError(prog, "--between-samples contradicts --separation samples")
    check_out_dir(prog, args.out)
    if args.out is not None:
        require(prog, "matplotlib", "PIL", extra="plot", what="for the figures and GIF in --out")
    if args.solver == "scp":
        require(prog, "cvxpy", "clarabel", extra="mpc", what="for --mpc scp")
    if args.solver == "qp":  # the real-time default falls back to SLSQP without clarabel
        require(prog, "clarabel", extra="mpc", what="for --mpc qp")


def step_progress(bar, steps: int, *, quiet: bool = False):  # type: ignore[no-untyped-def]
    """A ``progress(i, record)`` callback that advances ``bar`` and writes notable steps
    (rejections, the first withheld step) above it, also when no bar is drawn."""
    from bbverify.robots.system import describe_step

    last = {"withheld": False}

    def progress(i: int, record) -> None:  # type: ignore[no-untyped-def]
        what = describe_step(record)
        bar.update(1)
        bar.set_postfix_str(f"{record.source}: {what[:40]}", refresh=False)
        withheld = what.startswith("controllers withheld")
        notable = what.startswith("REJECTED") or (withheld and not last["withheld"])
        last["withheld"] = withheld
        if notable and not bar.disable:
            bar.write(f"  k = {i + 1:3d}/{steps}  {what[:110]}", file=sys.stderr)
        elif notable and not quiet:
            print(f"  k = {i + 1:3d}/{steps}  {what[:110]}", file=sys.stderr, flush=True)

    return progress


@reports_usage_errors
def run(args: argparse.Namespace) -> int:
    """Run the scenario; print progress (stderr), the summary table; write files."""
    validate(args)
    if args.uncertainty is not None:
        try:
            import bbverify.reachability_checker  # noqa: F401
        except ImportError as exc:
            print(f"bbverify run robots: --uncertainty needs the reach library's "
                  f"ReachabilityChecker, which is not available here ({exc})", file=sys.stderr)
            return 2
        return _run_uncertain(args)
    from bbverify._cli_checks import progress_bar
    from bbverify.robots.system import format_rows, run_scenario

    scenario = _scenario(args)
    start = time.perf_counter()
    with progress_bar(scenario.steps, f"robots {scenario.n_agents}", quiet=args.quiet) as bar:
        result = run_scenario(scenario, progress=step_progress(bar, scenario.steps, quiet=args.quiet))
    print(f"Robots under Black-Box Simplex: {scenario.n_agents} agents, seed {scenario.seed}")
    rows = [*result.rows(), ("MPC solver", scenario.solver), ("controllers run", isolation_text(scenario.isolation)),
            *_deadline_lines(result, scenario),
            ("wall time", f"{time.perf_counter() - start:.1f} s")]
    print(format_rows(rows))
    if args.out is not None:
        from bbverify.robots.plots import save_figures

        args.out.mkdir(parents=True, exist_ok=True)
        stem = output_stem(args)
        trace_path = args.out / f"{stem}_trace.npz"
        result.trace.save(trace_path)
        for path in [trace_path, *save_figures(result, args.out, gif=not args.no_gif, stem=stem)]:
            print(f"  wrote {path}")
    return 0


def _run_uncertain(args: argparse.Namespace) -> int:
    """The CLI path of ``bbverify run robots --uncertainty ...``."""
    from bbverify._cli_checks import progress_bar
    from bbverify.robots.system import format_rows
    from bbverify.robots.uncertain import (
        ProposalVerdict,
        acceleration_view,
        run_uncertain_scenario,
        uncertain_checker,
        uncertain_scenario,
    )

    overrides: dict[str, Any] = {"n_agents": args.agents, "seed": args.seed, "solver": mpc_solver(args),
                                 "separation": getattr(args, "separation", None),
                                 "isolation": isolation_option(args)}
    if args.steps is not None:
        overrides["steps"] = args.steps
    scenario = uncertain_scenario(args.uncertainty, **overrides)
    if args.certificate != "exact":
        print("bbverify run robots: --uncertainty always uses the set-based divergence "
              "certificate; --certificate paper is ignored", file=sys.stderr)

    start = time.perf_counter()
    # RPI hold terminal (issue 15): under persistent disturbance every sequence ends in hold.
    hold = args.uncertainty == "disturbance" and not getattr(args, "transient_disturbance", False)
    with progress_bar(scenario.steps, f"robots {scenario.n_agents} ({args.uncertainty})",
                      quiet=args.quiet) as bar:
        result = run_uncertain_scenario(
            scenario, args.uncertainty, step_progress(bar, scenario.steps, quiet=args.quiet),
            persistent_disturbance=not getattr(args, "transient_disturbance", False),
        )
    print(f"Robots under Black-Box Simplex with {args.uncertainty} uncertainty: "
          f"{scenario.n_agents} agents, seed {scenario.seed}")
    rows = [(k, v) for k, v in result.rows() if k != "certificate"]
    terminal = "RPI hold, persistent disturbance" if hold else "divergence"
    rows.insert(2, ("DM check", f"zonotope reachability ({args.uncertainty}), terminal: {terminal}"))
    rows.append(("controllers run", isolation_text(scenario.isolation)))
    rows.append(("wall time", f"{time.perf_counter() - start:.1f} s"))
    print(format_rows(rows))
    if args.out is not None:
        from bbverify.robots.plots import plot_reach_sets, save_figures

        args.out.mkdir(parents=True, exist_ok=True)
        stem = output_stem(args)
        trace_path = args.out / f"{stem}_trace.npz"
        result.trace.save(trace_path)
        checker = uncertain_checker(result.params, args.uncertainty, scenario.separation_mode,
                                    persistent_disturbance=hold)
        # RPI hold terminal (issue 15): the figures draw plain accelerations.
        figures = acceleration_view(result, checker) if hold else result
        paths = [trace_path, *save_figures(figures, args.out, gif=not args.no_gif, stem=stem)]
        k = next((j for j, p in enumerate(result.proposals) if p is not None and result.trace.accepted[j]), None)
        if k is not None:
            # The last accepted proposal before the first rejection (or the last one).
            acc = [j for j, p in enumerate(result.proposals) if p is not None and result.trace.accepted[j]]
            rej = result.trace.rejections
            k = max([j for j in acc if not rej or j < rej[0]] or acc)
            path = args.out / f"{stem}_reach.png"
            import matplotlib.pyplot as plt

            fig = plot_reach_sets(figures, ProposalVerdict(checker, result.proposals[k]) if hold else checker,
                                  k, path)
            plt.close(fig)
            paths.append(path)
        for path in paths:
            print(f"  wrote {path}")
    return 0
