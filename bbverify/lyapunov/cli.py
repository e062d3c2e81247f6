"""``bbverify compare simplex``: classical Simplex versus Black-Box Simplex, table and PNG."""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

from bbverify._cli_checks import reports_usage_errors

__all__ = ["add_arguments", "run"]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``bbverify compare simplex``."""
    parser.add_argument("--seeds", type=int, default=10, help="number of seeds 0 .. N-1 (default 10)")
    parser.add_argument("--steps", type=int, default=200, help="steps per run (default 200, dt = 0.1 s)")
    parser.add_argument("--out", type=Path, default=Path("out"),
                        help="directory of the PNG (phase plane of seed 0) and table (default out/)")
    parser.add_argument("--quiet", action="store_true", help="no progress on stderr")


@reports_usage_errors
def run(args: argparse.Namespace) -> int:
    """Synthesise the ellipsoid, run the comparison, print the table, write the PNG."""
    from bbverify._cli_checks import check_int, check_out_dir, progress_bar, require

    prog = "bbverify compare simplex"
    check_int(prog, "--seeds", args.seeds, 1, 10_000)
    check_int(prog, "--steps", args.steps, 1, 1_000_000)
    check_out_dir(prog, args.out)
    require(prog, "cvxpy", "clarabel", extra="mpc", what="to synthesise K and the ellipsoid")
    require(prog, "matplotlib", extra="plot", what="for the phase-plane PNG")

    from bbverify.lyapunov.scene import (
        ComparisonRow,
        Scene,
        compare,
        format_table,
        plot_comparison,
    )
    from bbverify.lyapunov.synthesis import ellipsoid_volume

    start = time.perf_counter()
    scene = Scene.build()
    cert = scene.certificate
    if not args.quiet:
        print(f"synthesised K = {cert.K.round(4).tolist()}, ellipsoid level {cert.level:.6g}, "
              f"area {math.pi * ellipsoid_volume(cert):.4g} (box: 4), re-checked by the kernel "
              f"({time.perf_counter() - start:.1f} s)", file=sys.stderr)

    with progress_bar(args.seeds, "compare simplex", quiet=args.quiet, unit="seed") as bar:

        def progress(k: int, total: int, row: ComparisonRow) -> None:
            bar.update(1)

        rows, runs = compare(range(args.seeds), args.steps, scene, progress)
    table = format_table(rows)
    print(table)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "compare_simplex.md").write_text(table + "\n")
    png = plot_comparison(scene, runs[rows[0].seed], args.out / "compare_simplex.png", rows[0].seed)
    print(f"wrote {png} and {args.out / 'compare_simplex.md'}")
    bad = [r.seed for r in rows if r.classical_violations or r.bsa_violations]
    if bad:
        print(f"VIOLATIONS under runtime assurance for seeds {bad}", file=sys.stderr)
        return 1
    return 0
