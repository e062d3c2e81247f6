"""Round trip per controller call and cost per step of process isolation (run on demand).

    /work/venv/bin/python benchmarks/bench_isolation.py [--parts calls,scenes] [--calls N] [--steps K]

Part ``scenes``: the cost per BSA step of ``isolation="process"`` against
``isolation=None`` on the case studies, both systems built and stepped in the same
run, interleaved step by step (alternating which goes first), without deadlines (so
both make the same decisions, which is checked):

* ``robots-7``: the paper's recovery scene (7 agents), its first ``--steps`` steps
  (before the rejection at k = 11);
* ``aircraft-15``: 15 aircraft, 90000 ft circle, safety 1500 ft (as
  ``bbverify run aircraft --aircraft 15 --diameter 90000 --safety 1500``), the
  first ``--steps`` decisions.

It prints the median step (AC + LBC + check, wall clock of ``bsa.step``) of each
mode, the ratio process / in-process and the difference per step.

Part ``calls``: median and p95 of one ``runner.call`` for

1. an empty call (no arguments, an empty float64 array back), and
2. a 12-agent-robot-sized call: the state (12 agents x 4 = 48 floats) goes in, an LBC
   sequence of 12 commands x 24 entries (288 floats) comes back,

with :class:`~bbverify.isolation.ProcessRunner` (request pickled, reply a data-only
frame read under the deadline; with its seccomp filter, the default, with
``sandbox=False``, and as before red team 4: no filter and ``os.pipe`` channels
instead of Unix socket pairs) and :class:`~bbverify.isolation.InProcessRunner`
(with a deadline: a hand-off to a worker thread; without: a direct call), and the
ratios process / in-process. The machine has 2 shared, noisy cores: the numbers move
with the load.

Part ``startup``: median and p95 of a worker's start (``ProcessRunner(...)`` and its
first empty call: fork, set-up, filter, first reply), sandboxed and not, interleaved.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bbverify import isolation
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


def _robots(isolation):
    from bbverify.robots.system import make_system, paper_recovery_scenario

    system = make_system(paper_recovery_scenario(isolation=isolation))
    return system.bsa, system.x0


def _aircraft(isolation):
    from bbverify.aircraft.scenarios import CircleScenario
    from bbverify.aircraft.system import DEFAULT_NUMBA_THREADS, aircraft_system

    # The CLI's thread pins (numba here, BLAS around the steps): the thread counts
    # change the step time more than the isolation does (see aircraft.system).
    bsa, x0, _ = aircraft_system(CircleScenario(15, 90000.0), 1500.0, isolation=isolation,
                                 numba_threads=DEFAULT_NUMBA_THREADS)
    return bsa, x0


SCENES = {"robots-7": _robots, "aircraft-15": _aircraft}


def scenes(names: list[str], steps: int, repeats: int) -> None:
    from threadpoolctl import threadpool_limits

    print(f"cost per BSA step, in-process vs isolation='process', {repeats} x {steps} steps each, "
          "interleaved, no deadlines, BLAS 1 thread (seconds, medians)")
    print(f"{'scene':<12} {'in-process':>11} {'process':>9} {'ratio':>7} {'difference':>11}  decisions, faults")
    for name in names:
        with threadpool_limits(limits=1, user_api="blas"):
            _scene(name, steps, repeats)


def _scene(name: str, steps: int, repeats: int) -> None:
    times: dict[str | None, list[float]] = {None: [], "process": []}
    same, faults = True, 0
    for _ in range(repeats):
        systems = {iso: SCENES[name](iso) for iso in (None, "process")}
        states = {iso: x0 for iso, (_, x0) in systems.items()}
        decisions: dict[str | None, list[tuple[str, bool | None]]] = {None: [], "process": []}
        try:
            for k in range(steps):
                order = (None, "process") if k % 2 == 0 else ("process", None)
                for iso in order:
                    bsa = systems[iso][0]
                    t0 = time.perf_counter()
                    record = bsa.step(states[iso])
                    times[iso].append(time.perf_counter() - t0)
                    states[iso] = record.x_next
                    accepted = None if record.decision is None else record.decision.accepted
                    decisions[iso].append((record.source, accepted))
                    faults += bool(record.fault)
        finally:
            for bsa, _ in systems.values():
                bsa.close()
        same = same and decisions[None] == decisions["process"]
    inp, proc = float(np.median(times[None])), float(np.median(times["process"]))
    print(f"{name:<12} {inp:11.3f} {proc:9.3f} {proc / inp:6.2f}x {1e3 * (proc - inp):+9.1f} ms  "
          f"{'same' if same else 'DIFFER'}, {faults}", flush=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--parts", default="calls,scenes", help="calls, scenes, startup (comma-separated)")
    parser.add_argument("--starts", type=int, default=60, help="worker starts per mode (part startup)")
    parser.add_argument("--calls", type=int, default=2000)
    parser.add_argument("--steps", type=int, default=10,
                        help="steps per mode, scene and repeat (robots: <= 10, before the rejection)")
    parser.add_argument("--repeats", type=int, default=3, help="fresh systems per scene")
    parser.add_argument("--scenes", default="robots-7,aircraft-15")
    args = parser.parse_args()
    parts = args.parts.split(",")
    if "scenes" in parts:
        scenes(args.scenes.split(","), args.steps, args.repeats)
    if "calls" in parts:
        calls(args.calls)
    if "startup" in parts:
        startup(args.starts)


def startup(n_starts: int) -> None:
    times: dict[bool, list[float]] = {True: [], False: []}
    for i in range(2 * n_starts):
        sandbox = i % 2 == 0
        t0 = time.perf_counter()
        runner = ProcessRunner({"empty": _empty}, sandbox=sandbox)
        try:
            outcome = runner.call("empty", (), 10.0)
            times[sandbox].append(time.perf_counter() - t0)
        finally:
            runner.close()
        if not outcome.ok:
            raise SystemExit(f"startup: {outcome.reason}")
    print(f"worker start to first reply, {n_starts} starts each, interleaved (milliseconds)")
    for sandbox in (True, False):
        t = np.asarray(times[sandbox]) * 1e3
        print(f"  sandbox={sandbox!s:<5}  median {np.median(t):7.2f}  p95 {np.percentile(t, 95):7.2f}")
    print(f"ratio sandboxed / unsandboxed (medians): {np.median(times[True]) / np.median(times[False]):.2f}x")


def _pipe_runner(controllers: dict) -> ProcessRunner:
    """The runner as it was before red team 4: os.pipe channels, no filter."""
    channel = isolation._channel
    isolation._channel = os.pipe
    try:
        return ProcessRunner(controllers, sandbox=False)
    finally:
        isolation._channel = channel


def calls(n_calls: int) -> None:
    controllers = {"empty": _empty, "robot": _robot}
    runners = {
        "process (deadline 1 s)": ProcessRunner(controllers),
        "process, no sandbox (1 s)": ProcessRunner(controllers, sandbox=False),
        "process, pipes, no sandbox": _pipe_runner(controllers),
        "in-process (deadline 1 s)": InProcessRunner(controllers),
        "in-process (no deadline)": InProcessRunner(controllers),
    }
    deadlines = {"process (deadline 1 s)": 1.0, "process, no sandbox (1 s)": 1.0, "process, pipes, no sandbox": 1.0,
                 "in-process (deadline 1 s)": 1.0,
                 "in-process (no deadline)": None}
    results: dict[tuple[str, str], tuple[float, float]] = {}
    try:
        for call, cargs in (("empty", ()), ("robot", (STATE,))):
            for label, runner in runners.items():
                results[(call, label)] = _time(runner, call, cargs, deadlines[label], n_calls)
    finally:
        for runner in runners.values():
            runner.close()
    print(f"round trip per call, {n_calls} calls each (microseconds)")
    print(f"{'call':<8} {'runner':<28} {'median':>9} {'p95':>9}")
    for (call, label), (med, p95) in results.items():
        print(f"{call:<8} {label:<28} {med:9.1f} {p95:9.1f}")
    for call in ("empty", "robot"):
        proc = results[(call, "process (deadline 1 s)")][0]
        for base in ("process, no sandbox (1 s)", "process, pipes, no sandbox", "in-process (deadline 1 s)",
                     "in-process (no deadline)"):
            print(f"ratio {call}: process / {base}: {proc / results[(call, base)][0]:.2f}x")


if __name__ == "__main__":
    main()
