"""``bbverify run aircraft``: the F-16 fleet case study from the command line."""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np

from bbverify._cli_checks import (
    add_isolation_argument,
    isolation_option,
    reports_usage_errors,
)

__all__ = ["add_arguments", "run"]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``bbverify run aircraft``."""
    parser.add_argument("--aircraft", type=int, default=3, help="number of aircraft (default 3)")
    parser.add_argument("--diameter", type=float, default=90000.0, help="circle diameter, ft (default 90000)")
    parser.add_argument("--safety", type=float, default=1500.0, help="DM safety distance, ft (default 1500)")
    parser.add_argument("--steps", type=int, default=50, help="2 s decisions to run (default 50 = 100 s)")
    parser.add_argument("--networks", type=Path, default=None,
                        help="folder of ACAS Xu networks (.onnx or .nnet); default: the project's own")
    parser.add_argument("--original", action="store_true",
                        help="run the original system (ACAS Xu only, no decision module)")
    parser.add_argument("--coc", choices=("waypoint", "level"), default="waypoint",
                        help="original system: what clear-of-conflict means (paper: waypoint; reference: level)")
    parser.add_argument("--certificate", choices=("default", "paper"), default="default",
                        help="terminal certificate: sound diverging straight flight (default) or the paper's")
    parser.add_argument("--out", type=Path, default=None, help="folder for the PNG figure, GIF and trace")
    parser.add_argument("--no-gif", action="store_true", help="skip the animated GIF")
    parser.add_argument("--quiet", action="store_true", help="no per-step progress")
    add_isolation_argument(parser)
    _add_deadline_arguments(parser)



#: The help text's copy of aircraft.system's defaults (importing it here would load
#: numba for every ``bbverify`` command; tests/scale checks the two agree).
_LBC_DEADLINE_HELP, _CHECK_DEADLINE_HELP = 1.2, 0.6


def _add_deadline_arguments(parser: argparse.ArgumentParser) -> None:
    """``--lbc-deadline``, ``--check-deadline``, ``--no-deadlines`` (defaults: aircraft.system)."""
    group = parser.add_argument_group("real time (one decision every 2 s)")
    group.add_argument("--lbc-deadline", type=float, default=None, metavar="S",
                       help=f"seconds the LBC may take; late = no proposal (default {_LBC_DEADLINE_HELP})")
    group.add_argument("--check-deadline", type=float, default=None, metavar="S",
                       help=f"seconds the DM's check may take; late = rejection (default {_CHECK_DEADLINE_HELP})")
    group.add_argument("--no-deadlines", action="store_true",
                       help="no deadlines (offline studies: results independent of the machine's speed)")


def deadline_options(args: argparse.Namespace) -> dict[str, float | int | None]:
    """The real-time keyword arguments of ``run_bsa`` chosen on the command line."""
    from bbverify.aircraft.system import (
        DEFAULT_BLAS_THREADS,
        DEFAULT_CHECK_DEADLINE,
        DEFAULT_LBC_DEADLINE,
        DEFAULT_NUMBA_THREADS,
    )

    off = getattr(args, "no_deadlines", False)
    lbc = DEFAULT_LBC_DEADLINE if getattr(args, "lbc_deadline", None) is None else args.lbc_deadline
    check = DEFAULT_CHECK_DEADLINE if getattr(args, "check_deadline", None) is None else args.check_deadline
    return {"lbc_deadline": None if off else lbc, "check_deadline": None if off else check,
            "blas_threads": DEFAULT_BLAS_THREADS, "numba_threads": DEFAULT_NUMBA_THREADS}


def _deadline_lines(result: object) -> list[str]:
    """The summary's real-time lines: deadlines, misses per controller, worst step."""
    lbc_d, check_d = result.deadlines  # type: ignore[attr-defined]
    misses = result.misses  # type: ignore[attr-defined]
    total = result.timings["total"]  # type: ignore[attr-defined]
    worst = int(np.argmax(total)) if total.size else 0
    if lbc_d is None and check_d is None:
        head = "  deadlines            off (--no-deadlines)"
    else:
        head = f"  deadlines            LBC {lbc_d:g} s, check {check_d:g} s (period 2 s)"
    return [
        head,
        f"  deadline misses      LBC {misses.get('lbc', 0)}, check {misses.get('check', 0)}"
        f" of {total.size} steps",
        f"  worst step           {total.max() if total.size else float('nan'):10.3f} s at step {worst + 1}",
    ]


#: Fleet sizes the batched pairwise check is sized for (pairs grow as aircraft^2).
MAX_AIRCRAFT = 100
MAX_STEPS = 10_000


def validate(args: argparse.Namespace) -> None:
    """Refuse bad options before any work (one line, exit status 2)."""
    from bbverify._cli_checks import (
        UsageError,
        check_dir_exists,
        check_float,
        check_int,
        check_out_dir,
        require,
    )

    prog = "bbverify run aircraft"
    check_int(prog, "--aircraft", args.aircraft, 1, MAX_AIRCRAFT)
    check_int(prog, "--steps", args.steps, 1, MAX_STEPS)
    check_float(prog, "--diameter", args.diameter)
    check_float(prog, "--safety", args.safety)
    check_dir_exists(prog, "--networks", args.networks)
    for flag, value in (("--lbc-deadline", args.lbc_deadline), ("--check-deadline", args.check_deadline)):
        if value is not None and not (math.isfinite(value) and value > 0):
            raise UsageError(prog, f"{flag} must be a number > 0, got {value} (use --no-deadlines to run without)")
    if args.original and isolation_option(args) is not None:
        raise UsageError(prog, "--isolation process needs the BSA system (the original system "
                               "has no decision module to isolate the controllers from)")
    check_out_dir(prog, args.out)
    if args.out is not None:
        require(prog, "matplotlib", "PIL", extra="plot", what="for the figure and GIF in --out")


def output_stem(args: argparse.Namespace) -> str:
    """File-name stem: fleet, architecture and every non-default variant."""
    if args.original:
        parts = [f"aircraft{args.aircraft}", "original"]
        if args.coc != "waypoint":
            parts.append(f"coc-{args.coc}")
    else:
        parts = [f"aircraft{args.aircraft}", "bsa"]
        if args.safety != 1500.0:
            parts.append(f"safety{args.safety:g}")
        if args.certificate != "default":
            parts.append(f"{args.certificate}-certificate")
        if isolation_option(args) is not None:
            parts.append(f"{isolation_option(args)}-isolation")
    if args.diameter != 90000.0:
        parts.append(f"d{args.diameter:g}")
    if args.networks is not None:
        parts.append(args.networks.name or "networks")
    return "_".join(parts)


def _basis_line(result: object) -> str:
    """What the accepted straight-flight certificates' "forever" rests on."""
    basis: dict[str, int] = getattr(result, "straight_basis", {})
    total = sum(basis.values())
    if total == 0:
        return "  straight-flight certs          0 accepted"
    proved = basis.get("THM-ASL", 0)
    return (f"  straight-flight certs {total:9d} accepted: {proved} proved forever by THM-ASL "
            f"({100 * proved / total:.0f}%), {total - proved} under assumption A-SL")


def _pct(a: np.ndarray, q: float) -> float:
    return float(np.percentile(a, q)) if a.size else float("nan")


@reports_usage_errors
def run(args: argparse.Namespace) -> int:
    """Run the scenario, print the summary table, write figures."""
    from bbverify._cli_checks import progress_bar
    from bbverify.aircraft.acasxu.advisory import load_networks
    from bbverify.aircraft.scenarios import PAPER_RESULTS, CircleScenario
    from bbverify.aircraft.system import run_bsa, run_original
    from bbverify.errors import BBVerifyError

    validate(args)
    try:
        networks = load_networks(args.networks)
        scenario = CircleScenario(args.aircraft, args.diameter)
    except BBVerifyError as exc:
        print(f"bbverify run aircraft: {exc}", file=sys.stderr)
        return 2
    try:
        if args.original:
            result = run_original(scenario, args.steps, networks, coc=args.coc)
        else:
            terminal = "paper" if args.certificate == "paper" else "diverging"
            with progress_bar(args.steps, f"aircraft {args.aircraft}", quiet=args.quiet,
                              unit="decision") as bar:

                def progress(i: int, record: object) -> None:
                    d = record.decision  # type: ignore[attr-defined]
                    what = "no proposal" if d is None else ("accepted" if d.accepted else "rejected")
                    bar.update(1)
                    bar.set_postfix_str(f"t = {2 * (i + 1)} s, {what}", refresh=False)

                result = run_bsa(scenario, args.steps, args.safety, networks, terminal,
                                 progress=progress, isolation=isolation_option(args),
                                 **deadline_options(args))  # type: ignore[arg-type]
    except BBVerifyError as exc:
        print(f"bbverify run aircraft: {exc}", file=sys.stderr)
        return 2
    dmin, tmin, i, j = result.min_separation
    paper = PAPER_RESULTS.get((args.aircraft, int(args.diameter)), {})
    key = "original" if args.original else f"bsa_{int(args.safety)}"
    lines = [
        f"{result.label}: {args.aircraft} aircraft, {args.diameter:g} ft circle, {args.steps * 2} s",
        f"  minimum separation   {dmin:10.1f} ft at t = {tmin:.1f} s (aircraft {i}-{j})"
        + (f"   [paper: {paper[key]}]" if key in paper else ""),
    ]
    if result.trace is not None:
        tr = result.trace
        lines += [
            f"  safety distance      {args.safety:10.1f} ft   -> {'SAFE' if dmin >= args.safety else 'VIOLATED'}",
            f"  AC actuated          {sum(s == 'advanced' for s in tr.sources):10d} of {tr.steps} steps"
            f" ({100 * tr.transparency:.0f}%)",
            f"  rejections           {len(tr.rejections):10d}" + (f" at steps {list(tr.rejections)[:15]}" if tr.rejections else ""),
            _basis_line(result),
            "  controllers run      " + ("in-process" if isolation_option(args) is None
                                         else "in a worker process (--isolation process)"),
            "  per-step time (s)        median      p95      max",
        ]
        for name in ("lbc", "check", "inference", "total"):
            a = result.timings[name]
            lines.append(f"    {name:<20s} {np.median(a):8.3f} {_pct(a, 95):8.3f} {a.max():8.3f}")
        lines += _deadline_lines(result)
    else:
        lines.append(f"  wall time            {result.timings['total'][0]:10.2f} s")
    print("\n".join(lines))
    if args.out is not None:
        from bbverify.aircraft.figures import animate_run, plot_closest_approach

        args.out.mkdir(parents=True, exist_ok=True)
        stem = output_stem(args)
        png = plot_closest_approach(result, args.out / f"{stem}.png")
        print(f"  figure: {png}")
        if not args.no_gif:
            print(f"  animation: {animate_run(result, args.out / f'{stem}.gif')}")
        if result.trace is not None:
            result.trace.save(args.out / f"{stem}_trace.npz")
            print(f"  trace: {args.out / f'{stem}_trace.npz'}")
    return 0
