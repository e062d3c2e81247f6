"""The untrusted controllers of the aircraft case study: AC, ACAS Xu, and the LBC.

Nothing here is trusted: the DM checks whatever these propose.

* :class:`WaypointAC` - the advanced controller: every aircraft follows its waypoint
  (a collision course at the circle's centre in the paper's scenarios).
* :class:`AcasXuFleet` - ACAS Xu for a fleet: every aircraft queries every other
  with the network of *that pair's* previous advisory (the reference's choice); the
  closest intruder with a non-COC advisory wins.
* :class:`AcasXuLBC` - the look-ahead baseline controller: starts with the AC's
  command, then rolls the fleet model forward in closed loop with ACAS Xu every
  period until the rollout ends in a certifiable straight-and-level flight, or a
  horizon cap.
* :func:`original_commands` - the paper's "original system" policy (no DM).
* :func:`pinned_threads` - the thread counts the LBC's compiled rollouts and
  batched network evaluation use, so that they never oversubscribe the cores.
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from bbverify.aircraft import f16
from bbverify.aircraft.acasxu.advisory import NetworkSet, fleet_advisories
from bbverify.aircraft.checker import FleetChecker
from bbverify.aircraft.fleet import COC, STRAIGHT, WAYPOINT, FleetModel
from bbverify.aircraft.geometry import pairwise_distances
from bbverify.sequence import CommandSequence

__all__ = [
    "AcasXuFleet",
    "AcasXuLBC",
    "LbcBudgetExceeded",
    "LbcStats",
    "WaypointAC",
    "closer_than",
    "original_commands",
    "pinned_threads",
]

FloatArray = NDArray[np.float64]


@contextmanager
def pinned_threads(numba_threads: int | None) -> Iterator[None]:
    """Run the body with numba's thread count set to ``numba_threads`` (None: unchanged).

    numba's count is per calling thread (each deadline worker thread starts from
    ``NUMBA_NUM_THREADS``), so it is set here, in the thread that does the work, and
    restored on exit. BLAS threads are process-wide and pinned once per run by the
    runner (:func:`bbverify.aircraft.system.run_bsa`) with threadpoolctl.
    """
    if numba_threads is None:
        yield
        return
    import numba

    if numba.config.DISABLE_JIT:
        yield
        return
    previous = numba.get_num_threads()
    numba.set_num_threads(max(1, min(int(numba_threads), numba.config.NUMBA_NUM_THREADS)))
    try:
        yield
    finally:
        numba.set_num_threads(previous)


class LbcBudgetExceeded(TimeoutError):
    """The LBC ran past its time budget and gave up (no proposal).

    The architecture's ``lbc_deadline`` already discards a late answer; the LBC
    watching the same budget makes an abandoned call stop within one period's
    rollout instead of computing on, stealing the core from the DM's check and
    from the next step.
    """


class WaypointAC:
    """The AC: every aircraft flies toward its waypoint (code WAYPOINT)."""

    def __init__(self, n: int) -> None:
        self.n = n

    def __call__(self, x: FloatArray) -> FloatArray:
        """The fleet command."""
        return np.full(self.n, float(WAYPOINT))

    def __repr__(self) -> str:
        return f"WaypointAC(n={self.n})"


@dataclass
class AcasXuFleet:
    """ACAS Xu advisories for a fleet, remembering each pair's previous advisory.

    Attributes
    ----------
    networks
        The five networks.
    index_by
        ``"pair"`` (the reference: the pair's previous advisory picks the network)
        or ``"ownship"`` (the ownship's previous command).
    """

    networks: NetworkSet
    n: int
    index_by: Literal["pair", "ownship"] = "pair"
    prev_pair: NDArray[np.int64] = field(init=False)
    prev_own: NDArray[np.int64] = field(init=False)
    inference_time: float = 0.0
    calls: int = 0

    def __post_init__(self) -> None:
        self.reset()

    def reset(self) -> None:
        """Forget the previous advisories (all COC)."""
        self.prev_pair = np.zeros((self.n, self.n), dtype=np.int64)
        self.prev_own = np.zeros(self.n, dtype=np.int64)

    def advise(self, fleet_state: FloatArray) -> NDArray[np.int64]:
        """The advisory (0..4) of every aircraft for fleet state ``(N, 16)``; updates memory."""
        x = np.asarray(fleet_state).reshape(self.n, f16.NUM_STATES)
        start = time.perf_counter()
        advice = fleet_advisories(
            x[:, f16.PN], x[:, f16.PE], x[:, f16.PSI], x[:, f16.VT], self.prev_pair, self.networks,
            index_by=self.index_by, prev_own=self.prev_own, check_ranges=False,
        )
        self.inference_time += time.perf_counter() - start
        self.calls += 1
        self.prev_pair = np.array(advice.pair_advisory)
        self.prev_own = np.array(advice.command)
        return np.array(advice.command)


def closer_than(positions: FloatArray, bound: float, *, prune: bool | None = None) -> bool:
    """Whether some pair of aircraft comes closer than ``bound`` ft at some sample.

    Parameters
    ----------
    positions
        ``(K, N, 2)`` positions at K samples.
    bound
        Horizontal distance, ft.
    prune
        Look only at pairs that can reach ``bound``: by the triangle inequality a pair
        farther apart than ``bound + 2 D`` at the first sample, D the largest
        displacement of any aircraft from its first position, stays farther than
        ``bound`` at every sample. None (default): prune from
        :data:`~bbverify.aircraft.acasxu.advisory.PRUNE_MIN_AIRCRAFT` aircraft on.

    Returns
    -------
    bool
        The same answer as ``pairwise_distances(positions).min() < bound`` (the
        distances of the candidate pairs are computed the same way).
    """
    from bbverify.aircraft.acasxu.advisory import PRUNE_MIN_AIRCRAFT

    pos = np.asarray(positions, dtype=np.float64)
    n = pos.shape[1]
    if n < 2:
        return False
    if not (n >= PRUNE_MIN_AIRCRAFT if prune is None else prune):
        return bool(pairwise_distances(pos).min() < bound)
    from scipy.spatial import cKDTree

    reach = float(np.hypot(*(pos - pos[0]).transpose(2, 0, 1)).max())
    radius = (float(bound) + 2.0 * reach) * (1 + 1e-9) + 1e-6
    pairs = cKDTree(pos[0]).query_pairs(radius, output_type="ndarray")
    if pairs.shape[0] == 0:
        return False
    d = pos[:, pairs[:, 0], :] - pos[:, pairs[:, 1], :]
    return bool(np.hypot(d[..., 0], d[..., 1]).min() < bound)


def original_commands(advisory: NDArray[np.int64], coc: Literal["waypoint", "level"]) -> FloatArray:
    """The original system's fleet command: the advisory, or on COC the waypoint (paper) or wings level (reference)."""
    a = np.asarray(advisory, dtype=np.float64)
    return np.where(a == COC, float(WAYPOINT) if coc == "waypoint" else float(COC), a)


@dataclass
class LbcStats:
    """Where an LBC call spent its time."""

    calls: int = 0
    rollout_time: float = 0.0
    terminal_time: float = 0.0
    inference_time: float = 0.0
    terminal_attempts: int = 0
    gave_up: int = 0
    over_budget: int = 0
    lengths: list[int] = field(default_factory=list)


class AcasXuLBC:
    """Look-ahead baseline controller: AC command, then ACAS Xu in closed loop, then straight.

    Parameters
    ----------
    model
        The fleet model used for the look-ahead (the LBC's own copy; untrusted use).
    networks
        ACAS Xu networks.
    checker
        Used only to try terminal evidence early (``certify_terminal``); the DM
        checks the proposal again on its own.
    horizon
        Maximum number of advisory periods after the AC's command.
    coc
        What an aircraft flies on clear-of-conflict inside the look-ahead:
        ``"straight"`` (default: keep the diverted heading) or ``"waypoint"``.
    budget
        Seconds one call may take (None: no limit). Past it the call raises
        :class:`LbcBudgetExceeded` at the next period boundary: a late LBC is no
        proposal. Set it to the architecture's ``lbc_deadline``.
    numba_threads
        numba threads for the look-ahead rollouts (None: numba's default for the
        calling thread); see :func:`pinned_threads`.

    Notes
    -----
    The proposal is ``[z, a_1, ..., a_k, STRAIGHT]``: ``z`` the AC's command, ``a_i``
    the ACAS Xu fleet commands along the model's closed-loop prediction, and the
    terminal STRAIGHT. After each period the LBC asks whether ending now would
    certify (a cheap straight-line screen first, then the full terminal evidence).
    ACAS Xu memory starts from all-COC at every call, so the LBC is a function of
    the state.
    """

    def __init__(
        self,
        model: FleetModel,
        networks: NetworkSet,
        checker: FleetChecker,
        horizon: int = 40,
        coc: Literal["straight", "waypoint"] = "straight",
        budget: float | None = None,
        numba_threads: int | None = None,
    ) -> None:
        self.model = model
        self.networks = networks
        self.checker = checker
        self.horizon = int(horizon)
        self.coc = coc
        self.budget = None if budget is None else float(budget)
        self.numba_threads = numba_threads
        self.stats = LbcStats()

    def __repr__(self) -> str:
        return f"AcasXuLBC(n={self.model.n}, horizon={self.horizon}, coc={self.coc!r})"

    def __call__(self, x: FloatArray, z: FloatArray) -> CommandSequence:
        """The candidate sequence from fleet state ``x`` starting with the AC's ``z``.

        Raises
        ------
        LbcBudgetExceeded
            When the call runs past ``budget`` seconds.
        """
        with pinned_threads(self.numba_threads):
            return self._propose(x, z, time.perf_counter())

    def _propose(self, x: FloatArray, z: FloatArray, began: float) -> CommandSequence:
        m, st = self.model, self.stats
        st.calls += 1
        advisor = AcasXuFleet(self.networks, m.n)
        fleet = np.asarray(x, dtype=np.float64).reshape(m.n, f16.NUM_STATES)
        commands = [np.asarray(z, dtype=np.float64)]
        straight = np.full(m.n, float(STRAIGHT))
        on_coc = float(STRAIGHT) if self.coc == "straight" else float(WAYPOINT)
        try:
            for _ in range(self.horizon + 1):
                start = time.perf_counter()
                if self.budget is not None and start - began > self.budget:
                    st.over_budget += 1
                    raise LbcBudgetExceeded(
                        f"AcasXuLBC: past its budget of {self.budget} s after {len(commands) - 1} periods"
                    )
                rollout = m.simulate(fleet, commands[-1][None])
                st.rollout_time += time.perf_counter() - start
                if not rollout.completed:
                    break
                fleet = np.asarray(rollout.states[-1])
                if closer_than(np.asarray(rollout.positions), self.checker.safety_distance):
                    break  # already unsafe: no continuation can repair the past
                if self.checker.quick_diverging(fleet):
                    st.terminal_attempts += 1
                    start = time.perf_counter()
                    evidence = self.checker.certify_terminal(fleet.reshape(-1), straight)
                    st.terminal_time += time.perf_counter() - start
                    if not isinstance(evidence, str):
                        break
                if len(commands) > self.horizon:
                    st.gave_up += 1
                    break
                advisory = advisor.advise(fleet)
                commands.append(np.where(advisory == COC, on_coc, advisory.astype(np.float64)))
        finally:
            st.inference_time += advisor.inference_time
        commands.append(straight)
        st.lengths.append(len(commands))
        return CommandSequence(np.array(commands))
