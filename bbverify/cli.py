"""The ``bbverify`` command.

Subcommands import their case study lazily, so ``bbverify --help`` stays fast and
the trusted core never imports a case study.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
from collections.abc import Callable, Sequence

__all__ = ["main"]

# (group, name) -> (module, add_arguments function, run function, help)
_COMMANDS: dict[tuple[str, ...], tuple[str, str, str, str]] = {
    ("demo",): ("bbverify._demo_cli", "add_arguments", "run",
                "run the built-in cart demo and print its summary"),
    ("run", "robots"): ("bbverify.robots.cli", "add_arguments", "run",
                        "run the multi-robot case study (Mehmood et al. 3.1): summary, figures, GIF"),
    ("run", "aircraft"): ("bbverify.aircraft.cli", "add_arguments", "run",
                          "F-16 fleet with ACAS Xu under Black-Box Simplex (or the original system)"),
    ("reach", "check"): ("bbverify.reachability_checker", "add_arguments", "run",
                         "check the uncertain 7-robot scene with zonotope reachability and "
                         "re-check the certificate in the kernel"),
    ("compare", "simplex"): ("bbverify.lyapunov.cli", "add_arguments", "run",
                             "classical Simplex (LMI-synthesised K and invariant ellipsoid) versus "
                             "Black-Box Simplex on a constrained double integrator: table and PNG"),
    ("fuzz",): ("bbverify.fuzz.cli", "add_arguments", "run",
                "fuzz a target's decision module with adversarial controllers and faults"),
    ("campaign",): ("bbverify.fuzz.cli", "add_campaign_arguments", "run_campaign",
                    "reliability campaign: >= 10^5 fuzzed steps over the built-in targets"),
    ("acasxu", "build"): ("bbverify.aircraft.acasxu.cli", "add_build_arguments", "run_build",
                          "solve the MDP and train our ACAS Xu-style networks (about 8 min on 2 cores)"),
    ("acasxu", "report"): ("bbverify.aircraft.acasxu.cli", "add_report_arguments", "run_report",
                           "agreement of ACAS Xu networks with the table and each other; policy plots"),
    ("f16-check",): ("bbverify.aircraft.f16.cli", "add_arguments", "run",
                     "re-measure the F-16 model's agreement with the reference vectors in ../shared"),
}


def _load(module: str, attr: str) -> Callable[..., object]:
    return getattr(importlib.import_module(module), attr)  # type: ignore[no-any-return]


def build_parser() -> argparse.ArgumentParser:
    """The argument parser with every registered subcommand."""
    parser = argparse.ArgumentParser(
        prog="bbverify",
        description="Runtime assurance with the Black-Box Simplex Architecture.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    groups: dict[str, argparse._SubParsersAction[argparse.ArgumentParser]] = {}
    for path, (module, add, run, help_text) in _COMMANDS.items():
        if len(path) == 1:
            p = sub.add_parser(path[0], help=help_text, description=help_text)
        else:
            if path[0] not in groups:
                group_parser = sub.add_parser(path[0], help=f"{path[0]} commands")
                groups[path[0]] = group_parser.add_subparsers(dest="subcommand", metavar="SUBCOMMAND")
                group_parser.set_defaults(_group_parser=group_parser)
            p = groups[path[0]].add_parser(path[1], help=help_text, description=help_text)
        try:
            _load(module, add)(p)
        except ImportError as exc:
            p.set_defaults(_import_error=str(exc))
        p.set_defaults(_run=(module, run))
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``bbverify`` console script."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if getattr(args, "_run", None) is None:
        target = getattr(args, "_group_parser", parser)
        target.print_help(sys.stderr)
        return 2
    if getattr(args, "_import_error", None):
        print(
            f"bbverify {args.command}: a dependency is missing ({args._import_error}); "
            "install the project with its extras: pip install -e '.[test]'",
            file=sys.stderr,
        )
        return 2
    from bbverify._cli_checks import UsageError

    module, run = args._run
    try:
        status = int(_load(module, run)(args) or 0)  # type: ignore[call-overload]
        # Flush inside the try: a reader that went away shows up here, not as an
        # "Exception ignored" message at interpreter exit.
        sys.stdout.flush()
        return status
    except UsageError as exc:
        print(exc, file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        # The reader went away (`bbverify ... | head`): stop quietly, like a
        # process killed by SIGPIPE. Point stdout at devnull so the interpreter's
        # final flush does not raise again.
        _silence_stdout()
        return 141


def _silence_stdout() -> None:
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
    except (OSError, ValueError):
        pass


if __name__ == "__main__":
    sys.exit(main())
