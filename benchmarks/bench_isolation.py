"""Round trip per controller call: process isolation against in-process (run on demand).

    /work/venv/bin/python benchmarks/bench_isolation.py [--calls N]

Measures, in one run, median and p95 of one ``runner.call`` for

1. an empty call (no arguments, an empty float64 array back), and
2. a 12-agent-robot-sized call: the state (12 agents x 4 = 48 floats) goes in, an LBC
   sequence of 12 commands x 24 entries (288 floats) comes back,

with :class:`~bbverify.isolation.ProcessRunner` (request pickled, reply a data-only
frame read under the deadline) and :class:`~bbverify.isolation.InProcessRunner`
(with a deadline: a hand-off to a worker thread; without: a direct call), and the
ratios process / in-process. The machine has 2 shared, noisy cores: the numbers move
with the load.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bbverify.isolation import InProcessRunner, ProcessRunner

STATE = np.linspace(0.0, 1.0, 48)
REPLY = np.linspace(-1.0, 1.0, 12 * 24).reshape(12, 24)


def _empty() -> np.ndarray:
    return np.empty(0)


def _robot(x: np.ndarray) -> np.ndarray:
    return REPLY


def _time(runner, name, args, deadline, calls):
    for _ in range(20):  # warm-up
        runner.call(name, args, deadline)
    out = np.empty(calls)
    for i in range(calls):
        t0 = time.perf_counter()
        outcome = runner.call(name, args, deadline)
        out[i] = time.perf_counter() - t0
        if not outcome.ok:
            raise SystemExit(f"{name}: {outcome.reason}")
    return float(np.median(out) * 1e6), float(np.percentile(out, 95) * 1e6)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--calls", type=int, default=2000)
    args = parser.parse_args()
    controllers = {"empty": _empty, "robot": _robot}
    runners = {
        "process (deadline 1 s)": ProcessRunner(controllers),
        "in-process (deadline 1 s)": InProcessRunner(controllers),
        "in-process (no deadline)": InProcessRunner(controllers),
    }
    deadlines = {"process (deadline 1 s)": 1.0, "in-process (deadline 1 s)": 1.0, "in-process (no deadline)": None}
    results: dict[tuple[str, str], tuple[float, float]] = {}
    try:
        for call, cargs in (("empty", ()), ("robot", (STATE,))):
            for label, runner in runners.items():
                results[(call, label)] = _time(runner, call, cargs, deadlines[label], args.calls)
    finally:
        for runner in runners.values():
            runner.close()
    print(f"round trip per call, {args.calls} calls each (microseconds)")
    print(f"{'call':<8} {'runner':<28} {'median':>9} {'p95':>9}")
    for (call, label), (med, p95) in results.items():
        print(f"{call:<8} {label:<28} {med:9.1f} {p95:9.1f}")
    for call in ("empty", "robot"):
        proc = results[(call, "process (deadline 1 s)")][0]
        for base in ("in-process (deadline 1 s)", "in-process (no deadline)"):
            print(f"ratio {call}: process / {base}: {proc / results[(call, base)][0]:.1f}x")


if __name__ == "__main__":
    main()
