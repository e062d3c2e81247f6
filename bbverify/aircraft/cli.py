"""``bbverify run aircraft``: the F-16 fleet case study from the command line."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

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


def _pct(a: np.ndarray, q: float) -> float:
    return float(np.percentile(a, q)) if a.size else float("nan")


def run(args: argparse.Namespace) -> int:
    """Run the scenario, print the summary table, write figures."""
    from bbverify.aircraft.acasxu.advisory import load_networks
    from bbverify.aircraft.scenarios import PAPER_RESULTS, CircleScenario
    from bbverify.aircraft.system import run_bsa, run_original
    from bbverify.errors import BBVerifyError

    if args.aircraft < 1 or args.steps < 1:
        print("bbverify run aircraft: --aircraft and --steps must be >= 1", file=sys.stderr)
        return 2
    try:
        networks = load_networks(args.networks)
        scenario = CircleScenario(args.aircraft, args.diameter)
    except BBVerifyError as exc:
        print(f"bbverify run aircraft: {exc}", file=sys.stderr)
        return 2
    start = time.perf_counter()

    def progress(i: int, record: object) -> None:
        if args.quiet:
            return
        d = record.decision  # type: ignore[attr-defined]
        what = "no proposal" if d is None else ("accepted" if d.accepted else "rejected")
        print(f"\r  step {i + 1:3d}/{args.steps}  t = {2 * (i + 1):4d} s  {what:<11s}"
              f"  ({time.perf_counter() - start:6.1f} s elapsed)", end="", file=sys.stderr, flush=True)

    try:
        if args.original:
            result = run_original(scenario, args.steps, networks, coc=args.coc)
        else:
            terminal = "paper" if args.certificate == "paper" else "diverging"
            result = run_bsa(scenario, args.steps, args.safety, networks, terminal, progress=progress)
    except BBVerifyError as exc:
        print(f"\nbbverify run aircraft: {exc}", file=sys.stderr)
        return 2
    if not args.quiet:
        print(file=sys.stderr)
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
            "  per-step time (s)        median      p95      max",
        ]
        for name in ("lbc", "check", "inference", "total"):
            a = result.timings[name]
            lines.append(f"    {name:<20s} {np.median(a):8.3f} {_pct(a, 95):8.3f} {a.max():8.3f}")
    else:
        lines.append(f"  wall time            {result.timings['total'][0]:10.2f} s")
    print("\n".join(lines))
    if args.out is not None:
        from bbverify.aircraft.figures import animate_run, plot_closest_approach

        args.out.mkdir(parents=True, exist_ok=True)
        stem = f"aircraft{args.aircraft}_{'original' if args.original else 'bsa'}"
        png = plot_closest_approach(result, args.out / f"{stem}.png")
        print(f"  figure: {png}")
        if not args.no_gif:
            print(f"  animation: {animate_run(result, args.out / f'{stem}.gif')}")
        if result.trace is not None:
            result.trace.save(args.out / f"{stem}_trace.npz")
            print(f"  trace: {args.out / f'{stem}_trace.npz'}")
    return 0
