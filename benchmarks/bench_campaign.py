"""Fuzzed steps per second on the built-in targets, against plain BSA steps.

Run on demand (never a timed unit test)::

    python benchmarks/bench_campaign.py [--repeats 3] [--episodes 20]

For each target it measures, ``--repeats`` times, the steps per second of

* ``baseline``: the target's nominal AC and LBC under :class:`BlackBoxSimplex`
  with no deadlines (no threads) and no fuzzer checks;
* ``deadlines``: the same with the fuzzer's deadlines (each controller call and
  check runs in a thread with a timeout) and the fuzzer's per-step checks (oracle);
* ``fuzz``: a hypothesis-driven campaign task with every adversary and every
  fault kind (hangs and injected timeouts included),

and prints the medians and the ratio of each to the baseline measured in the
same run, and the time 10^5 fuzzed steps would take at the measured rate.
"""

from __future__ import annotations

import argparse
import statistics
import time
import warnings

import numpy as np

from bbverify.architecture import BlackBoxSimplex
from bbverify.fuzz import (
    CampaignTask,
    EpisodeConfig,
    load_target,
    run_episode,
    run_task,
)


def baseline_rate(name: str, episodes: int) -> float:
    target = load_target(name)
    system = target.make_system(0, {})
    steps = 0
    start = time.perf_counter()
    for _ in range(episodes):
        dm = target.build_dm(system, "sound", None)
        bsa = BlackBoxSimplex(system.plant, system.nominal_ac, system.nominal_lbc, dm)
        x = system.x0
        for _ in range(target.steps):
            x = bsa.step(x).x_next
            steps += 1
    return steps / (time.perf_counter() - start)


def deadline_rate(name: str, episodes: int) -> float:
    target = load_target(name)
    system = target.make_system(0, {})
    steps = 0
    start = time.perf_counter()
    for _ in range(episodes):
        r = run_episode(target, system, system.nominal_ac, system.nominal_lbc,
                        config=EpisodeConfig(steps=target.steps))
        steps += r.steps
    return steps / (time.perf_counter() - start)


def fuzz_rate(name: str, episodes: int, seed: int) -> tuple[float, float, float]:
    start = time.perf_counter()
    out = run_task(CampaignTask(name, examples=episodes, faults=("all",), seed=seed))
    wall = time.perf_counter() - start
    return out.row["steps"] / wall, out.row["median_step_ms"], out.row["p99_step_ms"]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--episodes", type=int, default=20, help="episodes per measurement")
    parser.add_argument("--targets", default="demo,robots")
    args = parser.parse_args()
    warnings.simplefilter("ignore")
    print(f"{'target':8} {'mode':10} {'steps/s (median)':>17} {'ratio':>7}  notes")
    for name in args.targets.split(","):
        base = [baseline_rate(name, args.episodes) for _ in range(args.repeats)]
        dl = [deadline_rate(name, args.episodes) for _ in range(args.repeats)]
        fz = [fuzz_rate(name, args.episodes, seed) for seed in range(args.repeats)]
        b = statistics.median(base)
        d = statistics.median(dl)
        f = statistics.median(r[0] for r in fz)
        med = statistics.median(r[1] for r in fz)
        p99 = statistics.median(r[2] for r in fz)
        print(f"{name:8} {'baseline':10} {b:17.0f} {1.0:7.2f}  runs: {np.round(base).tolist()}")
        print(f"{name:8} {'deadlines':10} {d:17.0f} {d / b:7.2f}  runs: {np.round(dl).tolist()}")
        print(f"{name:8} {'fuzz':10} {f:17.0f} {f / b:7.2f}  median step {med:.3f} ms, p99 {p99:.3f} ms; "
              f"10^5 steps in {1e5 / f / 60:.1f} min on one core")


if __name__ == "__main__":
    main()
