"""Benchmark: Black-Box Simplex for F-16 fleets against the 2 s control period.

Run on demand::

    python benchmarks/bench_aircraft.py [--networks DIR] [--steps 45] [--sizes 15 30 60]
                                        [--parts table threads scaling] [--quick]

Three parts, each reporting ratios against a baseline measured in the same run (the
machine is shared, so absolute times are noisy; look at medians, tails and ratios):

``table``
    For each fleet size, the paper's circle scenario under Black-Box Simplex, with
    the default deadlines (``aircraft.system.DEFAULT_LBC_DEADLINE`` and
    ``DEFAULT_CHECK_DEADLINE``) and without: per-step time (AC + LBC + DM check with
    its kernel re-check) median, p95, p99, max; deadline misses per controller; the
    AC's share of actuated steps; the minimum separation.
``threads``
    The same run (no deadlines, so the decisions are identical) with the libraries'
    default threads (OpenBLAS and numba each as many as cores) and pinned (1 BLAS
    thread, numba threads 1 or 2 for the rollouts and the check), plus the batched
    ACAS Xu evaluation alone under 1 BLAS thread and the default.
``scaling``
    Cost per aircraft at 15/30/60/120/240 aircraft at constant density (the circle's
    diameter grows with the fleet: 6,000 ft per aircraft, the 15-aircraft scenario's
    spacing): fleet advisories with and without the k-d tree pair pruning, one LBC
    call, one DM check, from the initial state.

The real networks are read from ``--networks`` (default ``../shared/acasxu`` when it
exists); without them the project's own networks are used, and the header says so.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np
from threadpoolctl import threadpool_limits

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # this checkout, not an installed copy

from bbverify import CommandSequence
from bbverify.aircraft import f16
from bbverify.aircraft.acasxu.advisory import (
    NetworkSet,
    fleet_advisories,
    load_networks,
    pairs_in_range,
)
from bbverify.aircraft.checker import FleetChecker
from bbverify.aircraft.controllers import AcasXuLBC, WaypointAC, pinned_threads
from bbverify.aircraft.scenarios import CircleScenario
from bbverify.aircraft.system import (
    DEFAULT_BLAS_THREADS,
    DEFAULT_CHECK_DEADLINE,
    DEFAULT_LBC_DEADLINE,
    DEFAULT_NUMBA_THREADS,
    AircraftRun,
    run_bsa,
)

#: Circle diameters (ft) of the benchmark scenarios; the paper's for 15 aircraft.
SCENARIOS = {3: 90000.0, 7: 70000.0, 15: 90000.0, 30: 120000.0, 60: 120000.0}
SPACING_DIAMETER_PER_AIRCRAFT = 6000.0
TABLE_VARIANTS: tuple[bool, ...] = (True, False)
REAL = Path(__file__).resolve().parents[2] / "shared" / "acasxu"


def _networks(path: Path | None) -> tuple[NetworkSet, str]:
    candidates = [path] if path is not None else [REAL, Path("/work/shared/acasxu")]
    for p in candidates:
        if p is not None and p.is_dir():
            try:
                return load_networks(p), f"real networks ({p})"
            except Exception as exc:  # a broken folder: say so, fall back
                print(f"cannot load {p}: {exc}; falling back to the project's networks")
    return load_networks(None), "the project's own networks (real ones not found)"


def _q(a: np.ndarray) -> tuple[float, float, float, float]:
    return (float(np.median(a)), float(np.percentile(a, 95)), float(np.percentile(a, 99)), float(a.max()))


def _load() -> str:
    one, five, _ = os.getloadavg()
    return f"load {one:.1f} / {five:.1f} (1 / 5 min) on {os.cpu_count()} cores"


def _run(n: int, steps: int, networks: NetworkSet, *, deadlines: bool,
         blas: int | None = DEFAULT_BLAS_THREADS, numba: int | None = DEFAULT_NUMBA_THREADS) -> AircraftRun:
    return run_bsa(
        CircleScenario(n, SCENARIOS.get(n, SPACING_DIAMETER_PER_AIRCRAFT * n)), steps=steps, networks=networks,
        lbc_deadline=DEFAULT_LBC_DEADLINE if deadlines else None,
        check_deadline=DEFAULT_CHECK_DEADLINE if deadlines else None,
        blas_threads=blas, numba_threads=numba,
    )


def part_table(sizes: list[int], steps: int, networks: NetworkSet) -> None:
    print(f"## step time with and without deadlines (LBC {DEFAULT_LBC_DEADLINE} s, check "
          f"{DEFAULT_CHECK_DEADLINE} s; threads: BLAS {DEFAULT_BLAS_THREADS}, numba {DEFAULT_NUMBA_THREADS})")
    print("| fleet | deadlines | step median / p95 / p99 / max s | LBC median / p95 s | check median / p95 s "
          "| LBC misses | check misses | AC share | min sep ft | load |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for n in sizes:
        _run(n, 1, networks, deadlines=False)  # compile, warm caches
        for on in TABLE_VARIANTS:
            run = _run(n, steps, networks, deadlines=on)
            med, p95, p99, mx = _q(run.timings["total"])
            tr = run.trace
            assert tr is not None
            lbc, chk = run.timings["lbc"], run.timings["check"]
            print(f"| {n} ({run.scenario.diameter:,.0f} ft) | {'on' if on else 'off'} | {med:.2f} / {p95:.2f} / "
                  f"{p99:.2f} / {mx:.2f} | {np.median(lbc):.2f} / {np.percentile(lbc, 95):.2f} | "
                  f"{np.median(chk):.2f} / {np.percentile(chk, 95):.2f} | {run.misses['lbc']} | {run.misses['check']} | "
                  f"{100 * tr.transparency:.0f}% | {run.min_separation[0]:.0f} | {_load()} |", flush=True)


def part_threads(n: int, steps: int, networks: NetworkSet) -> None:
    print(f"\n## threads, {n} aircraft, {steps} steps, 2 interleaved repetitions (without deadlines "
          "the decisions must be identical; with them, the LBC and the check run in worker threads)")
    settings = [("library defaults (BLAS 2, numba 2)", None, None, False),
                ("pinned BLAS 1, numba 2", 1, 2, False),
                ("pinned BLAS 1, numba 1", 1, 1, False),
                ("pinned BLAS 1, numba 2, deadlines on", 1, 2, True),
                ("pinned BLAS 1, numba 1, deadlines on", 1, 1, True)]
    _run(n, 1, networks, deadlines=False)
    runs = []
    # Interleave repetitions so that a load change hits every setting alike.
    for _ in range(2):
        for label, blas, numba, on in settings:
            runs.append((label, _run(n, steps, networks, deadlines=on, blas=blas, numba=numba)))
    base = np.concatenate([r.timings["total"] for lab, r in runs if lab == settings[0][0]])
    ref = runs[0][1].commands
    print("| threads | step median / p95 / max s | median ratio to defaults | same decisions | load |")
    print("|---|---|---|---|---|")
    for label, *_ in settings:
        t = np.concatenate([r.timings["total"] for lab, r in runs if lab == label])
        same = all(np.array_equal(r.commands, ref) for lab, r in runs if lab == label)
        med, p95, _, mx = _q(t)
        print(f"| {label} | {med:.2f} / {p95:.2f} / {mx:.2f} | {med / np.median(base):.2f} | {same} | {_load()} |")
    # The batched network evaluation alone, at the fleet's densest moment.
    x = CircleScenario(n, SCENARIOS.get(n, 6000.0 * n)).initial_state()
    x[:, f16.PN] *= 0.1  # squeeze the circle: every pair in range
    x[:, f16.PE] *= 0.1
    args = (x[:, f16.PN], x[:, f16.PE], x[:, f16.PSI], x[:, f16.VT], np.zeros((n, n), np.int64), networks)
    pairs = pairs_in_range(x[:, f16.PN], x[:, f16.PE])[0].shape[0]
    out = {}
    for blas in (None, 1, None, 1):
        with threadpool_limits(limits=blas, user_api="blas"):
            ts = []
            for _ in range(15):
                t0 = time.perf_counter()
                fleet_advisories(*args, check_ranges=False)
                ts.append(time.perf_counter() - t0)
        out.setdefault(blas, []).extend(ts)
    d, o = np.median(out[None]), np.median(out[1])
    print(f"\nbatched ACAS Xu, {pairs} pairs: BLAS default {1e3 * d:.1f} ms (p95 "
          f"{1e3 * np.percentile(out[None], 95):.1f}), 1 thread {1e3 * o:.1f} ms (p95 "
          f"{1e3 * np.percentile(out[1], 95):.1f}); ratio default / 1 thread {d / o:.2f}; {_load()}")


def _median_time(fn, repeats: int) -> float:  # type: ignore[no-untyped-def]
    ts = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
    return float(np.median(ts))


def part_scaling(sizes: list[int], networks: NetworkSet, repeats: int) -> None:
    print(f"\n## cost per aircraft at constant density ({SPACING_DIAMETER_PER_AIRCRAFT:,.0f} ft of "
          f"diameter per aircraft), from the initial state; threads BLAS {DEFAULT_BLAS_THREADS}, "
          f"numba {DEFAULT_NUMBA_THREADS}")
    print("| fleet | pairs in range | advisories brute / pruned ms | per aircraft us (brute / pruned) "
          "| LBC call ms (per aircraft) | DM check ms (per aircraft) | load |")
    print("|---|---|---|---|---|---|---|")
    with threadpool_limits(limits=DEFAULT_BLAS_THREADS, user_api="blas"), pinned_threads(DEFAULT_NUMBA_THREADS):
        for n in sizes:
            scenario = CircleScenario(n, SPACING_DIAMETER_PER_AIRCRAFT * n)
            model = scenario.model()
            x = scenario.initial_state()
            args = (x[:, f16.PN], x[:, f16.PE], x[:, f16.PSI], x[:, f16.VT], np.zeros((n, n), np.int64), networks)
            pairs = pairs_in_range(x[:, f16.PN], x[:, f16.PE], prune=True)[0].shape[0]
            brute = _median_time(lambda: fleet_advisories(*args, check_ranges=False, prune=False), 5 * repeats)
            pruned = _median_time(lambda: fleet_advisories(*args, check_ranges=False, prune=True), 5 * repeats)
            checker = FleetChecker(model, 1500.0)
            lbc = AcasXuLBC(model, networks, checker)
            flat = x.reshape(-1)
            z = WaypointAC(n)(flat)
            proposal = CommandSequence(lbc(flat, z).commands)
            t_lbc = _median_time(lambda: lbc(flat, z), repeats)
            t_check = _median_time(lambda: checker.check(flat, proposal), repeats)
            print(f"| {n} | {pairs} | {1e3 * brute:.1f} / {1e3 * pruned:.1f} | {1e6 * brute / n:.0f} / "
                  f"{1e6 * pruned / n:.0f} | {1e3 * t_lbc:.0f} ({1e3 * t_lbc / n:.2f}) | "
                  f"{1e3 * t_check:.0f} ({1e3 * t_check / n:.2f}) | {_load()} |", flush=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=(__doc__ or "").split("\n")[0])
    parser.add_argument("--networks", type=Path, default=None)
    parser.add_argument("--steps", type=int, default=45)
    parser.add_argument("--sizes", type=int, nargs="+", default=[15, 30, 60])
    parser.add_argument("--scaling-sizes", type=int, nargs="+", default=[15, 30, 60, 120, 240])
    parser.add_argument("--threads-size", type=int, default=30)
    parser.add_argument("--parts", nargs="+", choices=("table", "threads", "scaling"),
                        default=["table", "threads", "scaling"])
    parser.add_argument("--quick", action="store_true", help="few steps and small fleets (a smoke run)")
    parser.add_argument("--lbc-deadline", type=float, default=None, help="override the default LBC deadline")
    parser.add_argument("--check-deadline", type=float, default=None, help="override the default check deadline")
    parser.add_argument("--deadlines-only", action="store_true", help="table: only the runs with deadlines")
    args = parser.parse_args()
    if args.quick:
        args.steps, args.sizes, args.scaling_sizes, args.threads_size = 4, [15], [15, 30], 15
    global DEFAULT_LBC_DEADLINE, DEFAULT_CHECK_DEADLINE, TABLE_VARIANTS
    if args.lbc_deadline is not None:
        DEFAULT_LBC_DEADLINE = args.lbc_deadline
    if args.check_deadline is not None:
        DEFAULT_CHECK_DEADLINE = args.check_deadline
    if args.deadlines_only:
        TABLE_VARIANTS = (True,)
    networks, which = _networks(args.networks)
    print(f"# bench_aircraft: {which}; {args.steps} decisions of 2 s; {_load()}\n")
    if "table" in args.parts:
        part_table(args.sizes, args.steps, networks)
    if "threads" in args.parts:
        part_threads(args.threads_size, args.steps, networks)
    if "scaling" in args.parts:
        part_scaling(args.scaling_sizes, networks, 1 if args.quick else 3)


if __name__ == "__main__":
    main()
