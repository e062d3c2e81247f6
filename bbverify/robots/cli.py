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
import sys
import time
from pathlib import Path

__all__ = ["add_arguments", "run"]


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
                        help="also require separation between samples")
    parser.add_argument("--seed", type=int, default=0, help="seed of the run (default 0)")
    parser.add_argument("--steps", type=int, default=None,
                        help="maximum number of steps (default: the scenario's)")
    parser.add_argument("--solver", choices=["slsqp", "scp"], default="slsqp",
                        help="MPC solver (default slsqp)")
    parser.add_argument("--out", type=Path, default=None,
                        help="write the trace, PNG figures and an animated GIF here")
    parser.add_argument("--no-gif", action="store_true", help="skip the animated GIF")
    parser.add_argument("--quiet", action="store_true", help="no progress on stderr")
    _add_deadline_arguments(parser)


#: The help text's copy of robots.system's defaults (tests/scale checks they agree).
_LBC_DEADLINE_HELP, _CHECK_DEADLINE_HELP = 0.2, 0.05


def _add_deadline_arguments(parser: argparse.ArgumentParser) -> None:
    """``--lbc-deadline``, ``--check-deadline``, ``--no-deadlines`` (defaults: robots.system)."""
    group = parser.add_argument_group("real time (one step every dt = 0.3 s)")
    group.add_argument("--lbc-deadline", type=float, default=None, metavar="S",
                       help=f"seconds the LBC may take; late = no proposal (default {_LBC_DEADLINE_HELP})")
    group.add_argument("--check-deadline", type=float, default=None, metavar="S",
                       help=f"seconds the DM's check may take; late = rejection (default {_CHECK_DEADLINE_HELP})")
    group.add_argument("--no-deadlines", action="store_true",
                       help="no deadlines (offline studies: results independent of the machine's speed)")


def deadline_options(args: argparse.Namespace) -> dict[str, float | None]:
    """The scenario's ``lbc_deadline`` and ``check_deadline`` chosen on the command line."""
    from bbverify.robots.system import DEFAULT_CHECK_DEADLINE, DEFAULT_LBC_DEADLINE

    if getattr(args, "no_deadlines", False):
        return {"lbc_deadline": None, "check_deadline": None}
    lbc = getattr(args, "lbc_deadline", None)
    check = getattr(args, "check_deadline", None)
    return {"lbc_deadline": DEFAULT_LBC_DEADLINE if lbc is None else lbc,
            "check_deadline": DEFAULT_CHECK_DEADLINE if check is None else check}


def _deadline_lines(trace, scenario) -> list[tuple[str, str]]:  # type: ignore[no-untyped-def]
    """Summary rows: deadlines, misses per controller, worst step."""
    import numpy as np

    lbc = sum(("lbc exceeded its deadline" in f) or ("MPCBudgetExceeded" in f) for f in trace.faults)
    check = sum("exceeded its deadline" in r or "re-check timed out" in r
                for r, acc, f in zip(trace.reasons, trace.accepted, trace.faults, strict=True)
                if not acc and not f)
    step = np.asarray(trace.ac_time) + np.asarray(trace.lbc_time) + np.asarray(trace.check_time)
    worst = f"{step.max():.3f} s at k = {int(np.argmax(step)) + 1}" if step.size else "n/a"
    if scenario.lbc_deadline is None and scenario.check_deadline is None:
        what = "off (--no-deadlines)"
    else:
        what = f"LBC {scenario.lbc_deadline} s, check {scenario.check_deadline} s (period 0.3 s)"
    return [("deadlines", what), ("deadline misses", f"LBC {lbc}, check {check} of {step.size} steps"),
            ("worst step (AC + LBC + check)", worst)]


def _scenario(args: argparse.Namespace):  # type: ignore[no-untyped-def]
    from bbverify.robots.system import paper_recovery_scenario, paper_stress_scenario

    overrides = {"n_agents": args.agents, "certificate": args.certificate, "seed": args.seed,
                 "solver": args.solver, "between_samples": args.between_samples,
                 **deadline_options(args)}
    if args.steps is not None:
        overrides["steps"] = args.steps
    if args.agents == 7:
        return paper_recovery_scenario(**overrides)
    return paper_stress_scenario(**overrides)


def run(args: argparse.Namespace) -> int:
    """Run the scenario; print progress (stderr), the summary table; write files."""
    prog = "bbverify run robots"
    if args.agents < 2:
        print(f"{prog}: --agents must be >= 2, got {args.agents}", file=sys.stderr)
        return 2
    if any(d is not None and not d > 0 for d in (args.lbc_deadline, args.check_deadline)):
        print(f"{prog}: --lbc-deadline and --check-deadline must be > 0 "
              "(use --no-deadlines to run without)", file=sys.stderr)
        return 2
    if args.steps is not None and args.steps < 0:
        print(f"{prog}: --steps must be >= 0, got {args.steps}", file=sys.stderr)
        return 2
    if args.uncertainty is not None:
        try:
            import bbverify.reachability_checker  # noqa: F401
            from bbverify.robots.uncertain import run_uncertain
        except ImportError as exc:
            print(f"{prog}: --uncertainty needs the reach library's ReachabilityChecker, "
                  f"which is not available here ({exc})", file=sys.stderr)
            return 2
        return int(run_uncertain(args))
    from bbverify.robots.system import run_scenario, step_printer

    scenario = _scenario(args)
    start = time.perf_counter()
    progress = step_printer(scenario.steps, quiet=args.quiet)

    result = run_scenario(scenario, progress=progress)
    print(f"Robots under Black-Box Simplex: {scenario.n_agents} agents, seed {scenario.seed}")
    rows = [*result.table(), *_deadline_lines(result.trace, scenario)]
    width = max(len(k) for k, _ in rows)
    for key, value in rows:
        print(f"  {key:<{width}}  {value}")
    print(f"  {'wall time':<{width}}  {time.perf_counter() - start:.1f} s")
    if args.out is not None:
        from bbverify.robots.plots import save_figures

        args.out.mkdir(parents=True, exist_ok=True)
        trace_path = args.out / f"robots_{scenario.n_agents}_trace.npz"
        result.trace.save(trace_path)
        for path in [trace_path, *save_figures(result, args.out, gif=not args.no_gif)]:
            print(f"  wrote {path}")
    return 0
