"""``bbverify f16-check``: re-measure the F-16 model against the AeroBench reference vectors.

Prints the worst relative error of the closed-loop derivative on the 2000 rows of
``dynamics.npz`` for both aerodynamic models, and the worst horizontal position
error of the fixed-step integrator against the tight-integrator runs of
``trajectories.npz``. Exit status 0 when every figure is within its target
(derivatives <= 1e-8 relative, positions < 5 ft), 1 otherwise, 2 when the
reference folder is missing.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

import numpy as np

import bbverify.aircraft.f16 as f16
from bbverify._cli_checks import reports_usage_errors

__all__ = ["add_arguments", "run"]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the ``f16-check`` options to ``parser``.

    Parameters
    ----------
    parser : argparse.ArgumentParser
        The subcommand's parser.
    """
    parser.add_argument(
        "--shared",
        type=Path,
        default=None,
        help="the shared reference folder (default: $BBVERIFY_SHARED or ../shared)",
    )
    parser.add_argument(
        "--dt", type=float, default=f16.DT, help="RK4 step, s (default 1/30)"
    )


@reports_usage_errors
def run(args: argparse.Namespace) -> int:
    """Run the check and print a table; return the exit status.

    Parameters
    ----------
    args : argparse.Namespace
        Parsed options (``shared``, ``dt``).

    Returns
    -------
    int
        0 all within target, 1 some figure outside, 2 reference folder missing.
    """
    from bbverify._cli_checks import UsageError

    every = (1.0 / 30.0) / args.dt if args.dt > 0 else float("nan")
    if not (0 < args.dt <= 1.0 / 30.0) or abs(every - round(every)) > 1e-9:
        raise UsageError("bbverify f16-check",
                         f"--dt must divide the 1/30 s reference sample, got {args.dt:g}")
    shared = args.shared or Path(
        os.environ.get("BBVERIFY_SHARED", Path.cwd().parent / "shared")
    )
    ref = Path(shared) / "reference" / "f16"
    if not (ref / "dynamics.npz").is_file() or not (ref / "trajectories.npz").is_file():
        print(f"bbverify f16-check: no reference vectors under {ref} "
              "(give --shared or set BBVERIFY_SHARED)", file=sys.stderr)
        return 2
    ok = True
    with np.load(ref / "dynamics.npz") as d:
        for model in ("morelli", "stevens"):
            xd = f16.derivative(d["x"], d["u_ref"], model=model)
            expected = d[f"xd_{model}"]
            floor = 1e-9 * np.abs(expected).max(axis=0)
            rel = float(
                (np.abs(xd - expected) / np.maximum(np.abs(expected), floor)).max()
            )
            ok &= rel <= 1e-8
            print(f"derivative {model:8s} max relative error {rel:.2e} (target 1e-8)")
    with np.load(ref / "trajectories.npz") as t:
        for name in ("trim", "sl", "wp", "enc1", "enc2"):
            x_ref = t[f"{name}_tight_x"].reshape(1801, -1, 16)
            x0 = x_ref[0]
            every = round((1.0 / 30.0) / args.dt)
            if name == "trim":
                st = f16.rollout(
                    x0, [f16.CONSTANT], [[0.0] * 4], 60.0, args.dt, record_every=every
                )
            elif name == "sl":
                st = f16.rollout(
                    x0,
                    [f16.REF_SL],
                    [[3600.0, 550.0, 0.0, 0.0]],
                    60.0,
                    args.dt,
                    record_every=every,
                )
            elif name == "wp":
                r, _ = f16.simulate_waypoint_sequence(
                    x0[0], f16.WP_EXAMPLE_WAYPOINTS, 550.0, 60.0, args.dt
                )
                st = np.asarray(r.states)
            else:
                modes, params = f16.acas_replay(x0, t[f"{name}_tight_decision_cmd"], 30)
                st = f16.rollout_segments(
                    x0, modes, params, 2.0, args.dt, record_every=every
                )
            err = float(
                np.hypot(
                    st[..., f16.PN] - x_ref[..., f16.PN],
                    st[..., f16.PE] - x_ref[..., f16.PE],
                ).max()
            )
            ok &= err < 5.0
            print(
                f"trajectory {name:5s} max horizontal error {err:.3g} ft over 60 s (target < 5 ft)"
            )
    print("f16-check:", "all within target" if ok else "OUTSIDE TARGET")
    return 0 if ok else 1
