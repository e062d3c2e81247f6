"""The kernel's extra time for THM-ASL on diverging-flight certificates (on demand, never in CI).

    python benchmarks/bench_thm_asl.py [--aircraft N] [--steps K] [--repeats R] [--quick]

Runs Black-Box Simplex on the paper's circle scenario (own networks, no deadlines),
keeps every accepted rollout certificate ending in diverging straight flight, and
times the kernel's re-check of each terminal certificate two ways, interleaved in
the same run:

* ``A-SL``: the problem withholds the theorem (``AircraftAssumptions(thm_asl=False)``),
  the check as it was before THM-ASL;
* ``THM-ASL``: the default, where each aircraft's end state is tested against the
  proved invariant set and the pair witnesses use the proved cones (the flight may
  be longer: ``proved_after``).

It prints medians, p95 and max of both, their ratio, the cost of
``StraightLevelInvariant.covers`` per aircraft, and the worst THM-ASL check against
the 2 s control period. Times are wall clock on a shared machine: read the ratio.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bbverify import kernel
from bbverify.aircraft.certificates import (
    ASSUMPTIONS_KEY,
    PROVED_TAG,
    AircraftAssumptions,
    DivergingFlightCertificate,
    proved_straight_level,
)
from bbverify.aircraft.checker import fleet_problem
from bbverify.aircraft.scenarios import CircleScenario
from bbverify.aircraft.system import run_bsa

PERIOD = 2.0


def _certificates(n: int, steps: int, diameter: float, safety: float) -> list[DivergingFlightCertificate]:
    found: list[DivergingFlightCertificate] = []

    def keep(_i: int, record: object) -> None:
        d = record.decision  # type: ignore[attr-defined]
        if d is None or not d.accepted or d.result is None:
            return
        term = getattr(d.result.certificate, "terminal", None)
        if isinstance(term, DivergingFlightCertificate):
            found.append(term)

    run_bsa(CircleScenario(n, diameter), steps, safety, None, "diverging", progress=keep)
    return found


def _pct(a: list[float], q: float) -> float:
    return float(np.percentile(np.array(a), q))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--aircraft", type=int, default=15)
    parser.add_argument("--diameter", type=float, default=90000.0)
    parser.add_argument("--safety", type=float, default=1500.0)
    parser.add_argument("--steps", type=int, default=30)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--quick", action="store_true", help="3 aircraft, 6 steps, 1 repeat (smoke)")
    args = parser.parse_args()
    if args.quick:
        args.aircraft, args.steps, args.repeats = 3, 6, 1
    for name, lo in (("--aircraft", 2), ("--steps", 1), ("--repeats", 1)):
        if getattr(args, name[2:]) < lo:
            parser.error(f"{name} must be >= {lo}")

    scenario = CircleScenario(args.aircraft, args.diameter)
    model = scenario.model()
    proved = fleet_problem(model, args.safety)
    withheld = dataclasses.replace(
        proved, extra={**proved.extra, ASSUMPTIONS_KEY: AircraftAssumptions(thm_asl=False)})
    certs = _certificates(args.aircraft, args.steps, args.diameter, args.safety)
    if not certs:
        raise SystemExit("no diverging-flight certificate was accepted in this run")
    t_asl: list[float] = []
    t_thm: list[float] = []
    n_proved = 0
    for _ in range(args.repeats):
        for cert in certs:
            for problem, out in ((withheld, t_asl), (proved, t_thm)):
                start = time.perf_counter()
                result = kernel.check(cert, problem)
                out.append(time.perf_counter() - start)
                if problem is proved and result.is_safe and PROVED_TAG in result.reason:
                    n_proved += 1
    invariant = proved_straight_level(model)
    x = np.asarray(certs[0].state).reshape(args.aircraft, -1)
    covers: list[float] = []
    if invariant is not None:
        for _ in range(200):
            start = time.perf_counter()
            invariant.covers(x[0])
            covers.append(time.perf_counter() - start)

    print(f"THM-ASL in the kernel: {args.aircraft} aircraft, {len(certs)} accepted diverging-flight "
          f"certificates x {args.repeats} repeats")
    print(f"{'kernel check':<22s} {'median ms':>10s} {'p95 ms':>10s} {'max ms':>10s}")
    for label, t in (("A-SL (withheld)", t_asl), ("THM-ASL (default)", t_thm)):
        print(f"{label:<22s} {1e3 * np.median(t):10.2f} {1e3 * _pct(t, 95):10.2f} {1e3 * max(t):10.2f}")
    print(f"ratio THM-ASL / A-SL    median {np.median(t_thm) / np.median(t_asl):.2f}x, "
          f"p95 {_pct(t_thm, 95) / _pct(t_asl, 95):.2f}x")
    if covers:
        print(f"covers() per aircraft   median {1e6 * np.median(covers):.0f} us")
    print(f"proved by THM-ASL       {n_proved} of {len(t_thm)} checks")
    print(f"worst THM-ASL check     {max(t_thm):.3f} s of the {PERIOD:g} s control period "
          f"({100 * max(t_thm) / PERIOD:.1f}%)")


if __name__ == "__main__":
    main()
