"""``bbverify acasxu build`` and ``bbverify acasxu report``: argparse pairs for the lead's CLI.

Wiring (in ``bbverify/cli.py``)::

    from bbverify.aircraft.acasxu import cli as acas_cli
    acas = sub.add_parser("acasxu").add_subparsers(dest="acasxu_command", required=True)
    b = acas.add_parser("build", help="solve the MDP and train our ACAS Xu-style networks")
    acas_cli.add_build_arguments(b); b.set_defaults(func=acas_cli.run_build)
    r = acas.add_parser("report", help="agreement figures and policy plots")
    acas_cli.add_report_arguments(r); r.set_defaults(func=acas_cli.run_report)

``python -m bbverify.aircraft.acasxu.cli build|report ...`` works without that wiring.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from bbverify._cli_checks import (
    UsageError,
    check_dir_exists,
    check_int,
    check_out_dir,
    progress_bar,
    reports_usage_errors,
    require,
)
from bbverify.errors import BBVerifyError

__all__ = ["add_build_arguments", "add_report_arguments", "main", "run_build", "run_report"]


def add_build_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``bbverify acasxu build``."""
    parser.add_argument(
        "--out", type=Path, default=None,
        help="output folder (default: the package's shipped data folder, overwriting it)",
    )
    parser.add_argument("--workers", type=int, default=None, help="worker processes (default: min(2, CPUs))")
    parser.add_argument("--epochs", type=int, default=None, help="training epochs (default: TrainConfig().epochs)")
    parser.add_argument("--seed", type=int, default=None, help="base training seed (default: TrainConfig().seed)")
    parser.add_argument("--quiet", action="store_true", help="no progress bar on stderr")


@reports_usage_errors
def run_build(args: argparse.Namespace) -> int:
    """Run the build; prints convergence, training agreement and timings."""
    from dataclasses import replace

    from bbverify.aircraft.acasxu.advisory import shipped_network_dir
    from bbverify.aircraft.acasxu.build import build_networks
    from bbverify.aircraft.acasxu.train import TrainConfig

    prog = "bbverify acasxu build"
    check_int(prog, "--workers", args.workers, 1, 64)
    check_int(prog, "--epochs", args.epochs, 1, 100_000)
    check_out_dir(prog, args.out)
    require(prog, "torch", extra="nn", what="to train the networks")
    tcfg = TrainConfig()
    if args.epochs is not None:
        tcfg = replace(tcfg, epochs=args.epochs)
    if args.seed is not None:
        tcfg = replace(tcfg, seed=args.seed)
    out = args.out if args.out is not None else shipped_network_dir()
    t0 = time.perf_counter()
    try:
        with progress_bar(None, "acasxu build", quiet=args.quiet, unit="task") as bar:

            def progress(stage: str, done: int, total: int) -> None:
                if bar.total != total or bar.desc != f"acasxu build: {stage}":
                    bar.reset(total=total)
                    bar.set_description_str(f"acasxu build: {stage}")
                bar.n = done
                bar.refresh()

            res = build_networks(out, train_config=tcfg, workers=args.workers, progress=progress)
    except BBVerifyError as exc:
        print(f"bbverify acasxu build: {exc}", file=sys.stderr)
        return 2
    t = res.table
    print(f"value iteration: {t.config.n_states} states x 5 previous advisories per speed pair, "
          f"{t.q.shape[0] * t.q.shape[1]} speed pairs, sweeps {t.iterations.min()}..{t.iterations.max()}, "
          f"max residual {t.residuals.max():.2e}, converged: {t.converged}")
    for k, r in enumerate(res.results):
        print(f"network prev={k}: training loss {r.final_loss:.5f}, "
              f"advisory agreement with the table on its training set {100 * r.train_agreement:.2f}%")
    print(f"time: MDP {res.seconds_mdp:.1f} s, training {res.seconds_train:.1f} s, "
          f"total {time.perf_counter() - t0:.1f} s")
    print("wrote: " + ", ".join(str(f) for f in res.files))
    return 0


def add_report_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``bbverify acasxu report``."""
    parser.add_argument(
        "--networks", type=Path, default=None,
        help="folder with the real ACAS Xu networks (ONNX or .nnet) to compare with",
    )
    parser.add_argument("--ours", type=Path, default=None, help="our networks (default: the shipped ones)")
    parser.add_argument("--out", type=Path, default=Path("acasxu_report"), help="folder for the PNG plots")
    parser.add_argument("--queries", type=int, default=20000, help="queries per query set")
    parser.add_argument("--seed", type=int, default=0, help="query sampling seed")
    parser.add_argument("--workers", type=int, default=None, help="worker processes for the table solve")
    parser.add_argument("--quiet", action="store_true", help="no progress bar on stderr")


@reports_usage_errors
def run_report(args: argparse.Namespace) -> int:
    """Print the agreement tables and write the policy plots."""
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor

    from bbverify.aircraft.acasxu.advisory import load_networks
    from bbverify.aircraft.acasxu.mdp import solve_mdp
    from bbverify.aircraft.acasxu.report import format_agreements
    from bbverify.aircraft.acasxu.report import run_report as _run
    from bbverify.aircraft.acasxu.train import default_workers

    prog = "bbverify acasxu report"
    check_int(prog, "--queries", args.queries, 1, 10_000_000)
    check_int(prog, "--workers", args.workers, 1, 64)
    check_dir_exists(prog, "--networks", args.networks)
    check_dir_exists(prog, "--ours", args.ours)
    check_out_dir(prog, args.out)
    require(prog, "matplotlib", extra="plot", what="for the policy plots")
    try:
        ours = load_networks(args.ours)
        real = load_networks(args.networks) if args.networks is not None else None
        workers = default_workers() if args.workers is None else args.workers
        t0 = time.perf_counter()
        if not args.quiet:
            print("bbverify acasxu report: re-solving the score table by value iteration "
                  "(about 2-4 min on 2 cores)", file=sys.stderr, flush=True)
        with progress_bar(None, "acasxu report: solving the score table", quiet=args.quiet,
                          unit="speed pair") as bar:

            def progress(done: int, total: int) -> None:
                bar.total = total
                bar.n = done
                bar.refresh()

            if workers > 1:
                with ProcessPoolExecutor(workers, mp_context=mp.get_context("spawn")) as ex:
                    table = solve_mdp(executor=ex, progress=progress)
            else:
                table = solve_mdp(progress=progress)
        print(f"score table re-solved in {time.perf_counter() - t0:.1f} s (converged: {table.converged})")
        rows, pngs = _run(ours, table, real, args.out, queries=args.queries, seed=args.seed)
    except BBVerifyError as exc:
        print(f"bbverify acasxu report: {exc}", file=sys.stderr)
        return 2
    print(f"ours: {ours.source}" + (f"; real: {real.source}" if real is not None else ""))
    print(format_agreements(rows))
    print("plots: " + ", ".join(str(p) for p in pngs))
    return 0


def main(argv: list[str] | None = None) -> int:
    """Stand-alone entry point: ``python -m bbverify.aircraft.acasxu.cli build|report``."""
    parser = argparse.ArgumentParser(prog="bbverify acasxu")
    sub = parser.add_subparsers(dest="command", required=True)
    add_build_arguments(sub.add_parser("build"))
    add_report_arguments(sub.add_parser("report"))
    args = parser.parse_args(argv)
    try:
        return run_build(args) if args.command == "build" else run_report(args)
    except UsageError as exc:
        print(exc, file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
