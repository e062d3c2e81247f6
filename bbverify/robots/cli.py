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
                        help="same as --separation continuous (kept for older scripts)")
    parser.add_argument("--separation", choices=["continuous", "samples"], default=None,
                        help="continuous: every pair >= d_min at all times, between samples "
                             "too (default); samples: at the sampling instants only (the "
                             "paper's check; the default with --certificate paper)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the run (default 0)")
    parser.add_argument("--steps", type=int, default=None,
                        help="maximum number of steps (default: the scenario's)")
    parser.add_argument("--solver", choices=["slsqp", "scp"], default="slsqp",
                        help="MPC solver (default slsqp)")
    parser.add_argument("--out", type=Path, default=None,
                        help="write the trace, PNG figures and an animated GIF here")
    parser.add_argument("--no-gif", action="store_true", help="skip the animated GIF")
    parser.add_argument("--quiet", action="store_true", help="no progress on stderr")


def _scenario(args: argparse.Namespace):  # type: ignore[no-untyped-def]
    from bbverify.robots.system import paper_recovery_scenario, paper_stress_scenario

    overrides = {"n_agents": args.agents, "certificate": args.certificate, "seed": args.seed,
                 "solver": args.solver, "separation": args.separation,
                 "between_samples": True if args.between_samples else None}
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
    width = max(len(k) for k, _ in result.table())
    for key, value in result.table():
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
