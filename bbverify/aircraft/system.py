"""Assemble and run the aircraft case study: Black-Box Simplex and the original system.

Real time
---------
A decision is due every 2 s. The library functions run without deadlines by
default (offline studies: results depend on the decisions only, never on the
machine's speed); ``bbverify run aircraft`` and ``benchmarks/bench_aircraft.py`` run
with the defaults below, which leave the LBC and the DM's check budgets inside the
period:

* :data:`DEFAULT_LBC_DEADLINE` = 1.2 s for the LBC's look-ahead (a late LBC is no
  proposal: the stored sequence continues);
* :data:`DEFAULT_CHECK_DEADLINE` = 0.6 s for the DM's check with its kernel re-check
  (a late check is a rejection);
* the AC (waypoint following, microseconds) and the DM's bookkeeping use the rest.

Threads: :data:`DEFAULT_BLAS_THREADS` BLAS thread (the batched ACAS Xu evaluation
is small matrices; more threads only wait for each other on a busy machine) and
:data:`DEFAULT_NUMBA_THREADS` numba thread for the compiled rollouts of the LBC and
the check, chosen from ``benchmarks/bench_aircraft.py --parts threads`` on the shared
2-core machine (load ~11): 30 aircraft, same decisions, step median 0.54x the
libraries' defaults with BLAS 1 / numba 1, 0.63x with BLAS 1 / numba 2 (p95 5.3 s
against 7.0 s); a parallel region waits for its slowest thread, and on a busy machine
one of the two is usually descheduled. Batched ACAS Xu alone, 870 pairs: 22 ms with
one BLAS thread against 256 ms with OpenBLAS's default two. On an idle machine
``numba_threads=2`` may win; it is an argument of :func:`run_bsa`.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from numpy.typing import NDArray
from threadpoolctl import threadpool_limits

from bbverify.aircraft import f16
from bbverify.aircraft.acasxu.advisory import NetworkSet, load_networks
from bbverify.aircraft.certificates import ASSUMED_TAG, PROVED_TAG
from bbverify.aircraft.checker import FleetChecker, TerminalSettings
from bbverify.aircraft.controllers import (
    AcasXuFleet,
    AcasXuLBC,
    LbcStats,
    WaypointAC,
    original_commands,
    pinned_threads,
)
from bbverify.aircraft.fleet import CIRCLE, FleetModel, FleetPlant
from bbverify.aircraft.geometry import pair_indices, pairwise_distances
from bbverify.aircraft.scenarios import CircleScenario
from bbverify.architecture import BlackBoxSimplex, StepRecord
from bbverify.decision import DecisionModule
from bbverify.errors import InvalidArgument
from bbverify.sequence import CommandSequence
from bbverify.trace import Trace

__all__ = [
    "DEFAULT_BLAS_THREADS",
    "DEFAULT_CHECK_DEADLINE",
    "DEFAULT_LBC_DEADLINE",
    "DEFAULT_NUMBA_THREADS",
    "AircraftRun",
    "aircraft_system",
    "deadline_misses",
    "run_bsa",
    "run_original",
]

FloatArray = NDArray[np.float64]

#: Seconds the LBC may take per 2 s decision in real-time runs (CLI, benchmark).
DEFAULT_LBC_DEADLINE: float = 1.2
#: Seconds the DM's check (with the kernel re-check) may take in real-time runs.
DEFAULT_CHECK_DEADLINE: float = 0.6
#: BLAS threads in real-time runs (process-wide, threadpoolctl).
DEFAULT_BLAS_THREADS: int = 1
#: numba threads of the LBC's rollouts and of the DM's check in real-time runs.
DEFAULT_NUMBA_THREADS: int = 1


class _PinnedChecker:
    """The DM's checker, run with a fixed numba thread count in whichever thread calls it.

    Only ``check`` is wrapped; every other attribute (``problem``, ``model``, ...) is
    the checker's own, so the DM and the kernel re-check see the same objects.
    """

    def __init__(self, checker: FleetChecker, numba_threads: int) -> None:
        self._checker = checker
        self._numba_threads = numba_threads

    def check(self, x: FloatArray, proposal: CommandSequence) -> object:
        with pinned_threads(self._numba_threads):
            return self._checker.check(x, proposal)

    def __getattr__(self, name: str) -> object:
        if name.startswith("__") or name in ("_checker", "_numba_threads"):
            raise AttributeError(name)  # copy/pickle probe before __init__: no recursion
        return getattr(self._checker, name)

    def __repr__(self) -> str:
        return f"{self._checker!r} (numba threads {self._numba_threads})"


def deadline_misses(trace: Trace) -> dict[str, int]:
    """Steps whose LBC ran past its deadline (no proposal) and whose check did (rejection);
    :meth:`~bbverify.trace.Trace.deadline_misses` with the LBC's own budget exception."""
    return trace.deadline_misses(("LbcBudgetExceeded",))


@dataclass(frozen=True)
class AircraftRun:
    """A finished aircraft run with the flown trajectory at every integration step.

    Attributes
    ----------
    scenario
        The scenario.
    positions
        ``(K + 1, N, 2)`` (north, east) at every integration step.
    times
        ``(K + 1,)`` s.
    headings
        ``(K + 1, N)`` psi, rad.
    commands
        ``(steps, N)`` the codes that actuated.
    trace
        The Black-Box Simplex trace (None for the original system).
    safety_distance
        The DM's bound (NaN for the original system).
    timings
        Per-step seconds: ``lbc``, ``check``, ``inference``, ``total`` (wall clock), and
        ``cpu``, the calling thread's CPU time over the whole step (Black-Box Simplex
        runs only). ``cpu`` holds all of a step's work only when the run has no
        deadlines and no process isolation (then the controllers and the check run in
        the calling thread, BLAS and numba pinned to it); it does not count time spent
        descheduled, so it measures the work whatever the machine's load.
    deadlines
        ``(lbc_deadline, check_deadline)`` of the run, s (None: no cap).
    misses
        Deadline misses per controller, ``{"lbc": ..., "check": ...}``
        (see :func:`deadline_misses`).
    lbc_stats
        The LBC's :class:`~bbverify.aircraft.controllers.LbcStats` (None for the
        original system, or when the LBC ran in a worker process).
    straight_basis
        Accepted proposals ending in diverging straight flight, by what the kernel's
        forever rests on: ``{"THM-ASL": proved for every aircraft, "A-SL": some
        aircraft under the assumption}`` (see :func:`straight_basis`).
    """

    scenario: CircleScenario
    positions: FloatArray
    times: FloatArray
    headings: FloatArray
    commands: FloatArray
    trace: Trace | None
    safety_distance: float
    timings: dict[str, FloatArray] = field(default_factory=dict)
    label: str = ""
    deadlines: tuple[float | None, float | None] = (None, None)
    misses: dict[str, int] = field(default_factory=dict)
    lbc_stats: LbcStats | None = None
    straight_basis: dict[str, int] = field(default_factory=dict)

    @property
    def min_separation(self) -> tuple[float, float, int, int]:
        """(distance ft, time s, i, j) of the closest approach over the whole flight."""
        n = self.positions.shape[1]
        if n < 2:
            return math.inf, 0.0, 0, 0
        dist = pairwise_distances(self.positions)
        k, p = np.unravel_index(int(np.argmin(dist)), dist.shape)
        i, j = pair_indices(n)
        return float(dist[k, p]), float(self.times[k]), int(i[p]), int(j[p])


def straight_basis(kernel_reason: str | None) -> str | None:
    """``"THM-ASL"`` or ``"A-SL"`` for an accepted diverging-flight verdict's reason, else None."""
    if kernel_reason is None or "straight flight" not in kernel_reason:
        return None
    if PROVED_TAG in kernel_reason:
        return "THM-ASL"
    return "A-SL" if ASSUMED_TAG in kernel_reason else None


def _fly(model: FleetModel, x0: FloatArray, commands: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
    rollout = model.simulate(x0, commands, record_every=1)
    states = np.asarray(rollout.states)
    return np.asarray(rollout.positions), np.asarray(rollout.step_times), states[..., f16.PSI]


def aircraft_system(
    scenario: CircleScenario,
    safety_distance: float = 1500.0,
    networks: NetworkSet | str | None = None,
    terminal: Literal["diverging", "paper"] = "diverging",
    horizon: int = 40,
    lbc_coc: Literal["straight", "waypoint"] = "straight",
    recheck: bool = True,
    isolation: str | None = None,
    *,
    lbc_deadline: float | None = None,
    check_deadline: float | None = None,
    numba_threads: int | None = None,
) -> tuple[BlackBoxSimplex, FloatArray, AcasXuLBC]:
    """Build the BSA system of a scenario; returns (system, x0, lbc).

    The initial stored sequence is "every aircraft circles clockwise forever"; it is
    verified (circling certificate, without a deadline) before the system is returned.

    ``lbc_deadline`` and ``check_deadline`` (seconds, None: no cap) are the
    architecture's LBC deadline (also the LBC's own budget, so an abandoned call
    stops early) and the DM's check deadline; real-time runs pass
    :data:`DEFAULT_LBC_DEADLINE` and :data:`DEFAULT_CHECK_DEADLINE`.
    ``numba_threads`` pins the thread count of the LBC's rollouts and of the check.

    Raises
    ------
    InvalidArgument
        If the initial circling sequence cannot be certified at this safety distance.
    """
    nets = networks if isinstance(networks, NetworkSet) else load_networks(networks)
    model = scenario.model()
    # The LBC may hand its flights to the producer only when the kernel re-flies them.
    checker = FleetChecker(model, safety_distance, TerminalSettings(kind=terminal), accept_flights=recheck)
    s0 = CommandSequence(np.full((1, scenario.n), float(CIRCLE)))
    x0 = scenario.initial_state().reshape(-1)
    first = DecisionModule(checker, s0, recheck=recheck).verify_initial(x0)
    if not first.accepted:
        raise InvalidArgument(
            f"scenario: the initial circling sequence is not certified permanently safe at "
            f"{safety_distance} ft ({first.reason}); use a larger circle or a smaller safety distance"
        )
    dm_checker = checker if numba_threads is None else _PinnedChecker(checker, numba_threads)
    dm = DecisionModule(dm_checker, s0, check_deadline, recheck=recheck)  # type: ignore[arg-type]
    lbc = AcasXuLBC(model, nets, checker, horizon=horizon, coc=lbc_coc, budget=lbc_deadline,
                    numba_threads=numba_threads)
    bsa = BlackBoxSimplex(FleetPlant(model), WaypointAC(scenario.n), lbc, dm, isolation=isolation,
                          lbc_deadline=lbc_deadline)
    return bsa, x0, lbc


def run_bsa(
    scenario: CircleScenario,
    steps: int = 50,
    safety_distance: float = 1500.0,
    networks: NetworkSet | str | None = None,
    terminal: Literal["diverging", "paper"] = "diverging",
    horizon: int = 40,
    recheck: bool = True,
    progress: Callable[[int, StepRecord], None] | None = None,
    *,
    lbc_deadline: float | None = None,
    check_deadline: float | None = None,
    blas_threads: int | None = None,
    numba_threads: int | None = None,
    isolation: str | None = None,
) -> AircraftRun:
    """Run Black-Box Simplex on a scenario for ``steps`` decisions of 2 s.

    Deadlines and thread counts as :func:`aircraft_system` (``blas_threads``: BLAS
    threads for the whole run, via threadpoolctl; None: unchanged). Without
    deadlines (the default) the run depends on the decisions only; with them, a late
    LBC is no proposal and a late check a rejection, counted in ``run.misses``.
    ``isolation`` (None: in-process, or ``"process"``) is :class:`BlackBoxSimplex`'s;
    with ``"process"`` the LBC's network time is counted in the worker, so the
    ``inference`` timings are 0 and ``lbc`` includes the round trip.
    """
    bsa, x0, lbc = aircraft_system(
        scenario, safety_distance, networks, terminal, horizon, recheck=recheck, isolation=isolation,
        lbc_deadline=lbc_deadline, check_deadline=check_deadline, numba_threads=numba_threads,
    )
    lbc_times: list[float] = []
    check_times: list[float] = []
    inference: list[float] = []
    totals: list[float] = []
    cpu: list[float] = []
    seen_inference = 0.0  # the LBC's cumulative network time at the previous step
    seen_cpu = 0.0  # the calling thread's CPU clock at the end of the previous step
    basis = {"THM-ASL": 0, "A-SL": 0}

    def on_step(i: int, record: StepRecord) -> None:
        nonlocal seen_inference, seen_cpu
        now = time.thread_time()
        cpu.append(now - seen_cpu)
        seen_cpu = now
        lbc_times.append(record.lbc_time)
        check_times.append(0.0 if record.decision is None else record.decision.check_time)
        inference.append(lbc.stats.inference_time - seen_inference)
        seen_inference = lbc.stats.inference_time
        totals.append(record.ac_time + record.lbc_time + check_times[-1])
        if record.decision is not None and record.decision.accepted:
            b = straight_basis(record.decision.kernel_reason)
            if b is not None:
                basis[b] += 1
        if progress is not None:
            progress(i, record)

    with bsa, threadpool_limits(limits=blas_threads, user_api="blas"):
        seen_cpu = time.thread_time()
        trace = bsa.run(x0, steps, progress=on_step)
    model = bsa.dm.checker.model  # type: ignore[attr-defined]
    pos, times, psi = _fly(model, x0, trace.commands)
    return AircraftRun(
        scenario, pos, times, psi, trace.commands, trace, float(safety_distance),
        {"lbc": np.array(lbc_times), "check": np.array(check_times),
         "inference": np.array(inference), "total": np.array(totals), "cpu": np.array(cpu)},
        label=f"Black-Box Simplex ({terminal} certificate, {safety_distance:g} ft)",
        deadlines=(lbc_deadline, check_deadline),
        misses=deadline_misses(trace),
        lbc_stats=None if isolation == "process" else lbc.stats,
        straight_basis=basis,
    )


def run_original(
    scenario: CircleScenario,
    steps: int = 50,
    networks: NetworkSet | str | None = None,
    coc: Literal["waypoint", "level"] = "waypoint",
    index_by: Literal["pair", "ownship"] = "pair",
    integrator: str = "rk4",
) -> AircraftRun:
    """The original system: ACAS Xu drives every aircraft, no DM.

    ``coc="waypoint"`` is the paper's architecture (clear-of-conflict hands back to the
    AC's waypoint following); ``coc="level"`` is the F-16 reference's (wings level),
    which reproduces its ``scenarios.npz`` runs.
    """
    if coc not in ("waypoint", "level"):
        raise InvalidArgument(f"coc: expected 'waypoint' or 'level', got {coc!r}")
    nets = networks if isinstance(networks, NetworkSet) else load_networks(networks)
    model = scenario.model(integrator=integrator)
    advisor = AcasXuFleet(nets, scenario.n, index_by=index_by)
    x = scenario.initial_state()
    commands = []
    start = time.perf_counter()
    for _ in range(steps):
        u = original_commands(advisor.advise(x), coc)
        commands.append(u)
        rollout = model.simulate(x, u[None])
        if not rollout.completed:
            break
        x = np.asarray(rollout.states[-1])
    cmds = np.array(commands)
    pos, times, psi = _fly(model, scenario.initial_state(), cmds)
    total = time.perf_counter() - start
    return AircraftRun(
        scenario, pos, times, psi, cmds, None, math.nan, {"total": np.array([total])},
        label=f"original system (COC = {coc})",
    )
