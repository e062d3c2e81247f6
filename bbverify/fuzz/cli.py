"""``bbverify fuzz`` and ``bbverify campaign``.

``bbverify fuzz TARGET --examples N`` attacks one target with hypothesis-driven
adversarial controllers and exits 1 on any admissibility violation or
stored-sequence loss (each violation is shrunk and saved as a replayable JSON
counterexample in ``--out``); ``bbverify fuzz --replay FILE`` replays one.
``bbverify campaign --steps 100000`` runs the reliability campaign over the
built-in targets and prints the reliability table. With ``--faults hostile`` both run
the attack classes of :mod:`bbverify.testing.hostile` (one table row per class, with
violations, stored-sequence losses, escaped exceptions, hung steps and tampered
steps), and ``--isolation process`` runs the controllers in a worker process. Both
exit 1 on any violation, stored-sequence loss or escaped exception.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path
from typing import Any

from bbverify._cli_checks import reports_usage_errors
from bbverify.errors import BBVerifyError
from bbverify.fuzz.campaign import (
    CampaignTask,
    TaskOutcome,
    hostile_tasks,
    split_task,
    sweep,
)
from bbverify.fuzz.episode import load_counterexample, replay
from bbverify.fuzz.executors import make_executor
from bbverify.fuzz.reporting import (
    format_hostile_table,
    format_summary,
    summarize,
    write_table,
)
from bbverify.fuzz.strategies import FAULT_KINDS, HOSTILE, parse_faults
from bbverify.fuzz.targets import BUILTIN_TARGETS, load_target

__all__ = ["add_arguments", "add_campaign_arguments", "run", "run_campaign"]


def _param(text: str) -> tuple[str, Any]:
    name, sep, value = text.partition("=")
    if not sep or not name:
        raise argparse.ArgumentTypeError(f"--param: expected NAME=VALUE, got {text!r}")
    try:
        return name, json.loads(value)
    except json.JSONDecodeError:
        return name, value


def _sweep(text: str) -> tuple[str, list[Any]]:
    name, sep, values = text.partition("=")
    if not sep or not name or not values:
        raise argparse.ArgumentTypeError(f"--sweep: expected NAME=V1,V2,..., got {text!r}")
    return name, [_param(f"{name}={v}")[1] for v in values.split(",")]


def _common(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--faults", default="none",
                        help=f"comma-separated fault kinds to inject: {', '.join(FAULT_KINDS)}; 'all' or 'none' "
                             f"(default none); '{HOSTILE}' runs the attack classes of bbverify.testing.hostile "
                             "instead of the usual adversaries, one table row per class (not part of 'all')")
    parser.add_argument("--isolation", choices=("none", "process"), default="none",
                        help="where the controllers run: in-process (none, default) or in a worker process")
    parser.add_argument("--seed", type=int, default=0, help="hypothesis seed (default 0)")
    parser.add_argument("--workers", type=int, default=1, help="local worker processes (default 1)")
    parser.add_argument("--executor", choices=("local", "dask"), default="local",
                        help="where tasks run (default local)")
    parser.add_argument("--scheduler", default=None, help="Dask scheduler address (with --executor dask)")
    parser.add_argument("--out", type=Path, default=Path("bbverify-fuzz"),
                        help="directory for counterexamples (default ./bbverify-fuzz)")
    parser.add_argument("--table", type=Path, default=None, help="write the results table (.csv or .parquet)")
    parser.add_argument("--deadline", type=float, default=0.02,
                        help="controller deadline in seconds (default 0.02)")
    parser.add_argument("--check-deadline", type=float, default=0.1,
                        help="DM check deadline in seconds (default 0.1)")
    parser.add_argument("--wall-clock", action="store_true",
                        help="measure the deadlines in real time; by default they measure the CPU time "
                             "each call used, so that results do not depend on the machine's load")
    parser.add_argument("--no-oracle", action="store_true",
                        help="skip re-checking the stored sequence after every step")
    parser.add_argument("--quiet", action="store_true", help="no progress bar on stderr")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``bbverify fuzz``."""
    parser.add_argument("target", nargs="?", default=None,
                        help=f"built-in target ({', '.join(sorted(BUILTIN_TARGETS))}) or module.path:attribute")
    parser.add_argument("--examples", type=int, default=100, help="hypothesis examples (default 100)")
    parser.add_argument("--steps", type=int, default=None, help="steps per example (default: the target's)")
    parser.add_argument("--dm", default="sound",
                        help="decision-module variant: 'sound' (default) or a known-unsound one of the target "
                             "(demo: truncated; robots: paper-ray)")
    parser.add_argument("--param", type=_param, action="append", default=[],
                        help="target parameter NAME=VALUE (JSON value), repeatable")
    parser.add_argument("--sweep", type=_sweep, action="append", default=[],
                        help="sweep a target parameter: NAME=V1,V2,... (JSON values), repeatable; "
                             "every combination runs as its own task (one row of --table)")
    parser.add_argument("--seeds", type=int, default=1,
                        help="with --sweep: seeds per combination, from --seed on (default 1)")
    parser.add_argument("--replay", type=Path, default=None, help="replay a saved counterexample and exit")
    parser.add_argument("--adversaries", default=None,
                        help="module:attribute of your own (ac, lbc) strategy factory (default: bbverify.testing)")
    _common(parser)


def _validate(args: argparse.Namespace, prog: str) -> None:
    """Options shared by ``fuzz`` and ``campaign``, checked before any work."""
    from bbverify._cli_checks import (
        check_float,
        check_int,
        check_out_dir,
        check_out_file,
        require,
    )

    check_int(prog, "--workers", args.workers, 1, 256)
    check_float(prog, "--deadline", args.deadline)
    check_float(prog, "--check-deadline", args.check_deadline)
    check_out_dir(prog, args.out)
    check_out_file(prog, args.table, "--table", (".csv", ".parquet"))
    if args.table is not None and args.table.suffix == ".parquet":
        require(prog, "pandas", "pyarrow", extra="dask", what="for a .parquet --table")
    if args.executor == "dask":
        require(prog, "distributed", extra="dask", what="for --executor dask")


def _execute(tasks: list[CampaignTask], args: argparse.Namespace) -> list[TaskOutcome]:
    from bbverify._cli_checks import progress_bar

    executor = make_executor(args.executor, workers=args.workers, scheduler=args.scheduler)
    steps = 0
    try:
        with progress_bar(len(tasks), "fuzz tasks", unit="task",
                          quiet=getattr(args, "quiet", False)) as bar:

            def progress(done: int, total: int, outcome: TaskOutcome) -> None:
                nonlocal steps
                steps += int(outcome.row.get("steps", 0))
                bar.update(1)
                bar.set_postfix_str(f"{steps} steps", refresh=False)

            return executor.run(tasks, progress=progress)
    finally:
        executor.close()


def _replay(path: Path) -> int:
    data = load_counterexample(path)
    result = replay(data)
    print(f"replayed {path}: target {data['target']}, dm {data['dm']}, {result.steps} steps")
    if result.violation is not None:
        v = result.violation
        print(f"VIOLATION reproduced: {v['constraint']!r} margin {v['margin']:.6g} after step {v['step']}, state {v['state']}")
        return 1
    print("no violation on replay (the saved run no longer reproduces)")
    return 0


@reports_usage_errors
def run(args: argparse.Namespace) -> int:
    """Run ``bbverify fuzz``; 0 clean, 1 violation or stored-sequence loss, 2 bad usage."""
    try:
        if args.replay is not None:
            return _replay(args.replay)
        if args.target is None:
            print("bbverify fuzz: give a TARGET (or --replay FILE)", file=sys.stderr)
            return 2
        if args.examples < 1 or args.workers < 1:
            print("bbverify fuzz: --examples and --workers must be >= 1", file=sys.stderr)
            return 2
        _validate(args, "bbverify fuzz")
        load_target(args.target)  # fail early, in this process, on a bad name
        task = CampaignTask(
            args.target, dm=args.dm, seed=args.seed, examples=args.examples,
            params=tuple(args.param), faults=parse_faults(args.faults), steps=args.steps,
            ac_deadline=args.deadline, lbc_deadline=args.deadline,
            check_deadline=args.check_deadline, oracle=not args.no_oracle,
            out_dir=str(args.out), adversaries=args.adversaries, isolation=_isolation(args),
            deadline_clock="wall" if args.wall_clock else "cpu",
        )
        if HOSTILE in task.faults:
            if args.sweep or args.adversaries:
                print("bbverify fuzz: --faults hostile does not combine with --sweep or --adversaries", file=sys.stderr)
                return 2
            tasks = hostile_tasks(task)
        elif args.sweep:
            if args.seeds < 1:
                print("bbverify fuzz: --seeds must be >= 1", file=sys.stderr)
                return 2
            fields = {k: v for k, v in task.__dict__.items() if k not in ("target", "seed", "params")}
            base = dict(task.params)
            grid = dict(args.sweep)
            tasks = [
                CampaignTask(t.target, seed=t.seed, params={**base, **dict(t.params)}, **fields)
                for t in sweep(args.target, grid, range(args.seed, args.seed + args.seeds))
            ]
        elif args.workers > 1 or args.executor == "dask":
            tasks = split_task(task, args.workers)
        else:
            tasks = [task]
        start = time.perf_counter()
        outcomes = _execute(tasks, args)
        wall = time.perf_counter() - start
    except BBVerifyError as exc:
        print(f"bbverify fuzz: {exc}", file=sys.stderr)
        return 2
    summary = summarize(outcomes)
    if HOSTILE in task.faults:
        print(format_hostile_table(outcomes))
    print(format_summary(summary, wall))
    if args.table is not None:
        print(f"results table written to {write_table(outcomes, args.table)}")
    return _exit_code(summary)


def _isolation(args: argparse.Namespace) -> str | None:
    return None if getattr(args, "isolation", "none") == "none" else str(args.isolation)


def _exit_code(summary: dict[str, Any]) -> int:
    return 1 if summary["violations"] or summary["stored_losses"] or summary["escaped_exceptions"] else 0


def add_campaign_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``bbverify campaign`` (the reliability campaign)."""
    parser.add_argument("--steps", type=int, default=100_000, help="fuzzed steps in total (default 100000)")
    parser.add_argument("--targets", default=None,
                        help="comma-separated targets (default: every available built-in target)")
    _common(parser)
    parser.set_defaults(faults="all")


@reports_usage_errors
def run_campaign(args: argparse.Namespace) -> int:
    """Run the reliability campaign and print its table; 1 on any violation or loss."""
    _validate(args, "bbverify campaign")
    try:
        names = [t for t in (args.targets or "").split(",") if t] or sorted(BUILTIN_TARGETS)
        targets = []
        for name in names:
            try:
                targets.append((name, load_target(name)))
            except BBVerifyError as exc:
                if args.targets:
                    raise
                print(f"skipping target {name!r}: {exc}")
        if not targets or args.steps < 1 or args.workers < 1:
            print("bbverify campaign: nothing to run (need a target, --steps >= 1, --workers >= 1)", file=sys.stderr)
            return 2
        faults = parse_faults(args.faults)
        tasks: list[CampaignTask] = []
        share = math.ceil(args.steps / len(targets))
        shards = max(1, args.workers) * 2
        for i, (name, target) in enumerate(targets):
            examples = max(1, math.ceil(share / target.steps))
            task = CampaignTask(
                name, seed=args.seed + 1000 * i, examples=examples, faults=faults,
                ac_deadline=args.deadline, lbc_deadline=args.deadline,
                check_deadline=args.check_deadline, oracle=not args.no_oracle,
                out_dir=str(args.out), isolation=_isolation(args),
                deadline_clock="wall" if args.wall_clock else "cpu",
            )
            if HOSTILE in faults:
                for per_class in hostile_tasks(task):
                    tasks.extend(split_task(per_class, max(1, args.workers)))
            else:
                tasks.extend(split_task(task, shards))
        start = time.perf_counter()
        outcomes = _execute(tasks, args)
        wall = time.perf_counter() - start
    except BBVerifyError as exc:
        print(f"bbverify campaign: {exc}", file=sys.stderr)
        return 2
    print("Reliability campaign (hypothesis-driven adversarial controllers, sound DM)")
    for name, _ in targets:
        part = [o for o in outcomes if o.row["target"] == load_target(name).name]
        s = summarize(part)
        print(f"-- {name}: {s['steps']} steps, {s['violations']} violations, "
              f"{s['stored_losses']} stored-sequence losses, median {s['median_step_ms']:.3f} ms, "
              f"p99 {s['p99_step_ms']:.3f} ms")
    summary = summarize(outcomes)
    if HOSTILE in faults:
        print(format_hostile_table(outcomes))
    print(format_summary(summary, wall))
    print(f"target met: {summary['steps'] >= args.steps} steps >= {args.steps} "
          f"in {wall / 60:.1f} min (goal: within 60 min)")
    if args.table is not None:
        print(f"results table written to {write_table(outcomes, args.table)}")
    return _exit_code(summary)
