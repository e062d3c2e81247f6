"""Benchmark: one Black-Box Simplex step for F-16 fleets, against the 2 s control period.

Run on demand::

    python benchmarks/bench_aircraft.py [--networks DIR] [--steps 40] [--sizes 3 7 15]

For each fleet size it runs the paper's circle scenario under Black-Box Simplex and
prints the per-step time distribution (median, p95, max) of the whole step (AC + LBC
rollouts + the DM's check including the kernel re-check), split into LBC, DM check and
network inference, and the ratio of the median step to the 2 s period. The baseline,
measured in the same run on the same decisions, is the DM check with the reference's
integrator (scipy RK45, rtol 1e-3, as in the paper's implementation) instead of the
fixed-step compiled RK4: it shows what the design choice buys.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from bbverify import CommandSequence
from bbverify.aircraft.acasxu.advisory import load_networks
from bbverify.aircraft.checker import FleetChecker
from bbverify.aircraft.scenarios import CircleScenario
from bbverify.aircraft.system import run_bsa

SCENARIOS = {3: 90000.0, 4: 70000.0, 7: 70000.0, 15: 90000.0}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--networks", type=Path, default=None)
    parser.add_argument("--steps", type=int, default=40)
    parser.add_argument("--sizes", type=int, nargs="+", default=[3, 7, 15])
    parser.add_argument("--baseline-samples", type=int, default=3)
    args = parser.parse_args()
    networks = load_networks(args.networks)
    print(f"networks: {'project default' if args.networks is None else args.networks}; "
          f"{args.steps} decisions of 2 s per scenario\n")
    header = f"{'n':>3} {'part':<10} {'median s':>9} {'p95 s':>8} {'max s':>8}"
    for n in args.sizes:
        scenario = CircleScenario(n, SCENARIOS.get(n, 90000.0))
        run_bsa(scenario, steps=2, networks=networks)  # compile and warm caches
        run = run_bsa(scenario, steps=args.steps, networks=networks)
        t = run.timings
        print(header)
        for part in ("total", "lbc", "check", "inference"):
            a = t[part]
            print(f"{n:>3} {part:<10} {np.median(a):9.3f} {np.percentile(a, 95):8.3f} {a.max():8.3f}")
        print(f"    median step / 2 s period = {np.median(t['total']) / 2.0:.3f}; "
              f"max step / period = {t['total'].max() / 2.0:.3f}; "
              f"min separation {run.min_separation[0]:.0f} ft")
        # Baseline in the same run: the same DM check of accepted proposals, RK45 model.
        trace = run.trace
        accepted = [i for i in range(trace.steps) if trace.accepted[i]][: args.baseline_samples]
        fast = FleetChecker(scenario.model(), 1500.0)
        slow = FleetChecker(scenario.model(integrator="rk45"), 1500.0)
        ratios = []
        for i in accepted:
            x = trace.states[i]
            proposal = _proposal_at(run, i, networks)
            if proposal is None:
                continue
            t0 = time.perf_counter()
            fast.check(x, proposal)
            t1 = time.perf_counter()
            slow.check(x, proposal)
            t2 = time.perf_counter()
            ratios.append((t2 - t1) / (t1 - t0))
        if ratios:
            print(f"    DM check, RK45 baseline / compiled RK4: median ratio {np.median(ratios):.1f}x "
                  f"over {len(ratios)} accepted proposals\n")


def _proposal_at(run, i, networks):
    """Rebuild the proposal the LBC made at step i (the LBC is a function of the state)."""
    from bbverify.aircraft.controllers import AcasXuLBC, WaypointAC

    scenario = run.scenario
    model = scenario.model()
    lbc = AcasXuLBC(model, networks, FleetChecker(model, run.safety_distance))
    x = run.trace.states[i]
    try:
        return CommandSequence(lbc(x, WaypointAC(scenario.n)(x)).commands)
    except Exception:
        return None


if __name__ == "__main__":
    main()
