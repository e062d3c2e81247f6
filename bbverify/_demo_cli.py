"""``bbverify demo``: the built-in cart demo."""

from __future__ import annotations

import argparse
from pathlib import Path

from bbverify._cli_checks import reports_usage_errors
from bbverify.demo import run_demo


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``bbverify demo``."""
    parser.add_argument("--steps", type=int, default=80, help="number of steps (default 80)")
    parser.add_argument("--out", type=Path, default=None, help="save the trace here (.npz or .json)")


@reports_usage_errors
def run(args: argparse.Namespace) -> int:
    """Run the demo, print its summary, optionally save the trace."""
    from bbverify._cli_checks import check_int, check_out_file

    check_int("bbverify demo", "--steps", args.steps, 0, 1_000_000)
    check_out_file("bbverify demo", args.out, "--out", (".npz", ".json"))
    trace = run_demo(args.steps)
    print("Cart between walls at 0 and 10 under Black-Box Simplex (aggressive AC)")
    print(trace.summary())
    if args.out is not None:
        trace.save(args.out)
        print(f"trace saved to {args.out}")
    return 0
