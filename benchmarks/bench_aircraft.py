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
    Cost per aircraft at 15/30/60/120/240 aircraft with the work per aircraft held
    constant: copies of the paper's 15-aircraft scenario (90,000 ft circle, headings
    perturbed by up to 0.05 rad, the same in every copy) tiled 400,000 ft apart
    (beyond the networks' 60,760 ft range and the look-ahead's reach), so every
    aircraft meets the same conflicts whatever the fleet size
    (a single circle of growing diameter changes the conflicts instead: at 240
    aircraft, 18,850 ft apart, nobody diverges within the LBC's horizon). A short
    Black-Box Simplex run per size, no deadlines: per-step LBC, DM check (with its
    kernel re-check), ACAS Xu inference and whole step, median per aircraft; the LBC
    and the check per aircraft-period of the step's proposal (the DM accepts or
    rejects the whole fleet's proposal, so the copies' look-aheads couple through it
    and the proposals grow with the number of copies); the LBC per aircraft-period
    its look-ahead flew (proposal and terminal tails) and the inference per pair
    query, the two costs per unit of work that do not depend on the decisions; then
    per column the ratio of the largest fleet's cost to the smallest's and the
    spread (max / min) over all sizes, and the widest spread twice: among the
    costs per unit of work (:data:`UNIT_COLUMNS`) and among all columns. The copies do not make the work per aircraft
    constant: the diverging-flight certificate needs every pair to separate, and an
    aircraft and its copy in another tile fly parallel at the same speed (relative
    velocity ~0, inside the certificate's track and speed cones), so from two copies
    on no proposal that the single tile certifies is certified: the LBC's terminal
    attempts fail (30 and 60 aircraft) or its straight-line screen already fails
    (120, 240), proposals run to the horizon cap, and the per-aircraft columns
    follow those decisions (the "terminal attempts / horizon cap" column).

The real networks are read from ``--networks`` (default ``../shared/acasxu`` when it
exists); without them the project's own networks are used, and the header says so.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
from pathlib import Path

import numpy as np
from threadpoolctl import threadpool_limits

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # this checkout, not an installed copy

from bbverify.aircraft import f16
from bbverify.aircraft.acasxu.advisory import (
    NetworkSet,
    fleet_advisories,
    load_networks,
    pairs_in_range,
)
from bbverify.aircraft.fleet import FleetModel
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
TILE = CircleScenario(15, 90000.0)
TILE_SPACING = 400000.0
#: Heading perturbation (rad) of the tiles, the same pattern in every tile: the exact
#: circle is a tie that ACAS Xu breaks on last bits, which the offsets change, so exact
#: copies drift apart (proposal lengths 23 / 23 / 18 / 18 for 1 / 2 / 4 / 8 copies);
#: perturbed copies take the same decisions.
TILE_HEADING_JITTER = 0.05


class TiledScenario:
    """``tiles`` copies of the 15-aircraft circle scenario on a square grid, far apart.

    Duck-types :class:`CircleScenario` for :func:`run_bsa` (``n``, ``diameter``,
    ``initial_state``, ``model``). Every copy's headings are perturbed by the same
    pattern (``heading_jitter``, see :data:`TILE_HEADING_JITTER`); the waypoints stay
    the unperturbed scenario's.
    """

    def __init__(self, tiles: int, base: CircleScenario = TILE, spacing: float = TILE_SPACING,
                 heading_jitter: float = TILE_HEADING_JITTER) -> None:
        self.tiles, self.base, self.spacing, self.heading_jitter = tiles, base, spacing, heading_jitter
        self.n = tiles * base.n
        self.diameter = base.diameter

    def _offsets(self) -> np.ndarray:
        cols = math.ceil(math.sqrt(self.tiles))
        k = np.arange(self.tiles)
        return np.repeat(np.stack([(k // cols) * self.spacing, (k % cols) * self.spacing], 1), self.base.n, axis=0)

    def initial_state(self) -> np.ndarray:
        x = np.concatenate([self.base.initial_state()] * self.tiles)
        off = self._offsets()
        x[:, f16.PN] += off[:, 0]
        x[:, f16.PE] += off[:, 1]
        k = np.arange(self.n) % self.base.n
        x[:, f16.PSI] += self.heading_jitter * np.sin(1.7 * k + 0.3)
        return x

    def model(self, **kwargs: object) -> FleetModel:
        wp = np.concatenate([self.base.waypoints()] * self.tiles) + self._offsets()
        return FleetModel(wp, h_set=self.base.altitude, v_set=self.base.speed, **kwargs)  # type: ignore[arg-type]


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
    summary = []
    for n in sizes:
        _run(n, 1, networks, deadlines=False)  # compile, warm caches
        share: dict[bool, float] = {}
        extra: dict[bool, tuple[int, int, int, int]] = {}
        for on in TABLE_VARIANTS:
            run = _run(n, steps, networks, deadlines=on)
            med, p95, p99, mx = _q(run.timings["total"])
            tr = run.trace
            assert tr is not None
            lbc, chk = run.timings["lbc"], run.timings["check"]
            share[on] = 100 * tr.transparency
            st = run.lbc_stats
            extra[on] = (run.misses["lbc"], len(tr.commands), st.anytime if st else 0,
                         round(100 * st.reused_periods / max(1, st.reused_periods + st.flown_periods)) if st else 0)
            print(f"| {n} ({run.scenario.diameter:,.0f} ft) | {'on' if on else 'off'} | {med:.2f} / {p95:.2f} / "
                  f"{p99:.2f} / {mx:.2f} | {np.median(lbc):.2f} / {np.percentile(lbc, 95):.2f} | "
                  f"{np.median(chk):.2f} / {np.percentile(chk, 95):.2f} | {run.misses['lbc']} | {run.misses['check']} | "
                  f"{share[on]:.0f}% | {run.min_separation[0]:.0f} | {_load()} |", flush=True)
        summary.append((n, share, extra))
    print("\n| fleet | LBC misses (share of steps, deadlines on) | AC share on / off (difference, points) "
          "| LBC anytime returns (on) | reused rollout periods (on / off) |")
    print("|---|---|---|---|---|")
    for n, share, extra in summary:
        on = extra.get(True, (0, 1, 0, 0))
        off = extra.get(False, (0, 1, 0, 0))
        diff = share.get(True, math.nan) - share.get(False, math.nan)
        print(f"| {n} | {on[0]} of {on[1]} ({100 * on[0] / on[1]:.1f}%) | {share.get(True, math.nan):.0f}% / "
              f"{share.get(False, math.nan):.0f}% ({diff:+.0f}) | {on[2]} | {on[3]}% / {off[3]}% |")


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


#: Columns of the scaling table that are costs (the ratio and max / min lines cover these).
SCALING_COLUMNS = (
    "LBC ms/aircraft", "DM check ms/aircraft", "ACAS Xu inference ms/aircraft", "whole step ms/aircraft",
    "LBC us per aircraft-period of the proposal", "DM check us per aircraft-period of the proposal",
    "LBC us per aircraft-period flown", "ACAS Xu inference us per pair query",
    "whole step CPU ms/aircraft",
)


#: The costs per unit of work that do not follow the decisions (see the module docstring):
#: the LBC per aircraft-period its look-ahead flew, the DM's check per aircraft-period of
#: the proposal it flies, the networks per pair query they answered.
UNIT_COLUMNS = (
    "LBC us per aircraft-period flown", "DM check us per aircraft-period of the proposal",
    "ACAS Xu inference us per pair query",
)


def widest_line(label: str, columns: tuple[str, ...], spread: list[float]) -> str:
    """One summary line: the widest max / min spread among ``columns`` and whether all are within 2x."""
    values = {c: spread[SCALING_COLUMNS.index(c)] for c in columns}
    finite = {c: v for c, v in values.items() if math.isfinite(v)}
    if not finite:
        return f"widest spread, {label}: no finite values"
    worst = max(finite, key=finite.__getitem__)
    return (f"widest spread, {label}: {worst} {finite[worst]:.2f}x; within 2x: "
            f"{all(v <= 2.0 for v in finite.values())}")


def scaling_row(n: int, timings: dict[str, np.ndarray], lengths: list[int], call_periods: list[int],
                call_queries: list[int]) -> list[float]:
    """The cost columns of one fleet size (see :data:`SCALING_COLUMNS`), medians over steps.

    Per aircraft: the step's time over the fleet size. Per aircraft-period of the
    proposal: over fleet size x proposal length (the DM's check flies the proposal and
    its tail). Per aircraft-period flown: the LBC's time over the aircraft-periods its
    look-ahead flew or reused (proposal and terminal tails: the LBC's own unit of work,
    which the proposal length undercounts when terminal attempts fail). Per pair
    query: the network time over the pairs in range it scored. Last, the whole step's
    CPU time per aircraft (``timings["cpu"]``, NaN when absent): the calling thread's
    CPU clock, which time spent descheduled on a loaded machine does not inflate. Steps without that
    work (a proposal certified before any query) are left out of its median; NaN
    where the LBC's per-call counts do not line up with the steps (a worker process,
    a missed call) or no step did the work.
    """
    t = timings
    steps = len(t["lbc"])
    per = [1e3 * float(np.median(t[k])) / n for k in ("lbc", "check", "inference", "total")]

    def per_unit(key: str, work: list[int] | np.ndarray, scale: float = 1e6) -> float:
        w = np.asarray(work, dtype=float)
        if w.size != steps or not np.any(w > 0):
            return math.nan
        some = w > 0
        return scale * float(np.median(t[key][some] / w[some]))

    lengths_a = np.asarray(lengths, dtype=float)
    per += [per_unit("lbc", n * lengths_a), per_unit("check", n * lengths_a),
            per_unit("lbc", call_periods), per_unit("inference", call_queries)]
    per.append(1e3 * float(np.median(t["cpu"])) / n if "cpu" in t and len(t["cpu"]) else math.nan)
    return per


def spread_lines(rows: list[list[float]], sizes: list[int]) -> tuple[list[float], list[float]]:
    """Per column: the largest fleet's value over the smallest's, and max / min over all sizes."""
    a = np.array(rows, dtype=float)
    ratio = list(a[-1] / a[0])
    with np.errstate(invalid="ignore"):
        spread = list(np.nanmax(a, axis=0) / np.nanmin(a, axis=0))
    return ratio, spread


def part_scaling(sizes: list[int], networks: NetworkSet, steps: int, rounds: int = 3) -> None:
    print(f"\n## cost per aircraft with constant work per aircraft (tiles of the {TILE.n}-aircraft scenario "
          f"{TILE_SPACING:,.0f} ft apart, headings perturbed by up to {TILE_HEADING_JITTER} rad), {steps} BSA "
          f"steps without deadlines per size and round, {rounds} interleaved rounds, medians over all "
          f"{rounds * steps} steps; threads BLAS {DEFAULT_BLAS_THREADS}, numba {DEFAULT_NUMBA_THREADS}")
    # One unmeasured run of the first size, as long as the measured ones: the first
    # calls of each compiled function (numba's cache loads) and library (scipy's tree)
    # cost once per process, and a one-step warm-up does not reach every path (tail
    # reuse, offered flights, accepted proposals).
    first = TiledScenario(max(1, round(sizes[0] / TILE.n)), TILE)
    run_bsa(first, steps=steps, networks=networks, blas_threads=DEFAULT_BLAS_THREADS,  # type: ignore[arg-type]
            numba_threads=DEFAULT_NUMBA_THREADS)
    # Rounds interleave the sizes (15, 30, ..., 240, 15, 30, ...) so that a change of
    # the machine's load hits every size alike: on the shared 2-core machine at load
    # ~4 one size's 8-step median moved by up to 1.7x from one repetition to the next.
    runs: dict[int, list[AircraftRun]] = {n: [] for n in sizes}
    loads: dict[int, list[str]] = {n: [] for n in sizes}
    for _ in range(rounds):
        for n in sizes:
            run = run_bsa(TiledScenario(max(1, round(n / TILE.n)), TILE), steps=steps,  # type: ignore[arg-type]
                          networks=networks, blas_threads=DEFAULT_BLAS_THREADS, numba_threads=DEFAULT_NUMBA_THREADS)
            runs[n].append(run)
            loads[n].append(_load().split(" (")[0].removeprefix("load "))
    print("| fleet | pairs in range | " + " | ".join(SCALING_COLUMNS[:4]) + " | proposal length median "
          "| LBC / DM check us per aircraft-period of the proposal | LBC us per aircraft-period flown "
          "| inference us per pair query | whole step CPU ms/aircraft | terminal attempts / horizon cap per round "
          "| whole step: round medians max / min | same decisions every round | load (1 / 5 min) per round |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    rows = []
    for n in sizes:
        scenario = TiledScenario(max(1, round(n / TILE.n)), TILE)
        x = scenario.initial_state()
        pairs = pairs_in_range(x[:, f16.PN], x[:, f16.PE], prune=True)[0].shape[0]
        rs = runs[n]
        stats = [r.lbc_stats for r in rs]
        timings = {k: np.concatenate([r.timings[k] for r in rs])
                   for k in ("lbc", "check", "inference", "total", "cpu")}

        def joined(name: str) -> list[int]:
            return [v for s in stats if s is not None for v in getattr(s, name, [])]

        lengths = joined("lengths")
        per = scaling_row(scenario.n, timings, lengths, joined("call_periods"), joined("call_queries"))
        rows.append(per)
        medians = [float(np.median(r.timings["total"])) for r in rs]
        same = all(np.array_equal(r.commands, rs[0].commands) for r in rs)
        st = stats[0]
        print(f"| {scenario.n} | {pairs} | {per[0]:.2f} | {per[1]:.2f} | {per[2]:.2f} | {per[3]:.2f} | "
              f"{np.median(lengths) if lengths else math.nan:.0f} | {per[4]:.0f} / {per[5]:.0f} | {per[6]:.0f} | "
              f"{per[7]:.2f} | {per[8]:.2f} | {st.terminal_attempts if st else 0} / {st.gave_up if st else 0} | "
              f"{max(medians) / min(medians):.2f} | {same} | {', '.join(loads[n])} |", flush=True)
    if len(rows) > 1:
        ratio, spread = spread_lines(rows, sizes)
        for label, r in ((f"ratio {sizes[-1]} / {sizes[0]}", ratio), ("max / min over all sizes", spread)):
            print(f"| {label} | | {r[0]:.2f} | {r[1]:.2f} | {r[2]:.2f} | {r[3]:.2f} | | {r[4]:.2f} / {r[5]:.2f} "
                  f"| {r[6]:.2f} | {r[7]:.2f} | {r[8]:.2f} | | | | |")
        print()
        for label, columns in (("per unit of work", UNIT_COLUMNS), ("all columns", SCALING_COLUMNS)):
            print(widest_line(label, columns, spread))


def main() -> None:
    parser = argparse.ArgumentParser(description=(__doc__ or "").split("\n")[0])
    parser.add_argument("--networks", type=Path, default=None)
    parser.add_argument("--steps", type=int, default=45)
    parser.add_argument("--sizes", type=int, nargs="+", default=[15, 30, 60])
    parser.add_argument("--scaling-sizes", type=int, nargs="+", default=[15, 30, 60, 120, 240])
    parser.add_argument("--threads-size", type=int, default=30)
    parser.add_argument("--parts", nargs="+", choices=("table", "threads", "scaling"),
                        default=["table", "threads", "scaling"])
    parser.add_argument("--scaling-steps", type=int, default=8)
    parser.add_argument("--scaling-rounds", type=int, default=3, help="interleaved repetitions of the scaling sizes")
    parser.add_argument("--quick", action="store_true", help="few steps and small fleets (a smoke run)")
    parser.add_argument("--lbc-deadline", type=float, default=None, help="override the default LBC deadline")
    parser.add_argument("--check-deadline", type=float, default=None, help="override the default check deadline")
    parser.add_argument("--deadlines-only", action="store_true", help="table: only the runs with deadlines")
    args = parser.parse_args()
    if args.scaling_rounds < 1 or args.scaling_steps < 1:
        parser.error(f"--scaling-rounds and --scaling-steps must be at least 1, got {args.scaling_rounds} "
                     f"and {args.scaling_steps}")
    global DEFAULT_LBC_DEADLINE, DEFAULT_CHECK_DEADLINE, TABLE_VARIANTS
    if args.quick:
        global TILE
        args.steps, args.sizes, args.threads_size, args.scaling_steps, args.scaling_rounds = 2, [3], 3, 1, 2
        TILE, args.scaling_sizes = CircleScenario(3, 90000.0), [3, 6]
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
        part_scaling(args.scaling_sizes, networks, args.scaling_steps, args.scaling_rounds)


if __name__ == "__main__":
    main()
