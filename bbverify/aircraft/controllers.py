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
from bbverify.aircraft.acasxu.advisory import NetworkSet, _fleet_advice, _float_array
from bbverify.aircraft.checker import FleetChecker
from bbverify.aircraft.fleet import COC, STRAIGHT, WAYPOINT, FleetModel
from bbverify.aircraft.geometry import pair_indices
from bbverify.errors import InvalidArgument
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
    inference_time, calls, queries
        Seconds in :meth:`advise`, its calls, and the pair queries the networks
        answered (ordered pairs within the range cut-off), summed over the calls.
    """

    networks: NetworkSet
    n: int
    index_by: Literal["pair", "ownship"] = "pair"
    prev_pair: NDArray[np.int64] = field(init=False)
    prev_own: NDArray[np.int64] = field(init=False)
    inference_time: float = 0.0
    calls: int = 0
    queries: int = 0

    def __post_init__(self) -> None:
        if self.index_by not in ("pair", "ownship"):
            raise InvalidArgument(f"AcasXuFleet: index_by must be 'pair' or 'ownship', got {self.index_by!r}")
        self.reset()

    def reset(self) -> None:
        """Forget the previous advisories (all COC)."""
        self.prev_pair = np.zeros((self.n, self.n), dtype=np.int64)
        self.prev_own = np.zeros(self.n, dtype=np.int64)

    def advise(self, fleet_state: FloatArray) -> NDArray[np.int64]:
        """The advisory (0..4) of every aircraft for fleet state ``(N, 16)``; updates memory.

        The same advisories as :func:`~bbverify.aircraft.acasxu.advisory.fleet_advisories`
        with ``check_ranges=False``; the previous advisories are this object's own
        output (int64 codes 0..4, N x N), so they are not validated again.
        """
        x = _float_array("fleet_state", fleet_state, None, "AcasXuFleet.advise").reshape(self.n, f16.NUM_STATES)
        start = time.perf_counter()
        advice, queries = _fleet_advice(
            x[:, f16.PN], x[:, f16.PE], x[:, f16.PSI], x[:, f16.VT], self.prev_pair,
            self.prev_own if self.index_by == "ownship" else None, self.networks,
        )
        self.inference_time += time.perf_counter() - start
        self.calls += 1
        self.queries += queries
        self.prev_pair = advice.pair_advisory  # read-only: only ever read, never written
        self.prev_own = advice.command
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
        Both ways look only at pairs that can reach ``bound``: by the triangle
        inequality a pair farther apart than ``bound + 2 D`` at the first sample, D
        the largest displacement of any aircraft from its first position, stays
        farther than ``bound`` at every sample. True: a k-d tree finds those pairs;
        False: one distance per pair at the first sample does (cheaper for small
        fleets). None (default): the tree from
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
    # By the triangle inequality a pair farther apart than bound + 2 D at the first
    # sample (D the largest displacement from the first position) stays farther than
    # bound at every sample; the pad covers the rounding of both distance
    # computations, so the candidates' distances decide, computed as
    # pairwise_distances computes them (same elementwise hypot, same bits).
    reach = float(np.hypot(*(pos - pos[0]).transpose(2, 0, 1)).max())
    radius = (float(bound) + 2.0 * reach) * (1 + 1e-9) + 1e-6
    if not (n >= PRUNE_MIN_AIRCRAFT if prune is None else prune):
        i, j = pair_indices(n)
        d0 = pos[0, i] - pos[0, j]
        keep = np.hypot(d0[:, 0], d0[:, 1]) <= radius
        if not keep.any():
            return False
        i, j = i[keep], j[keep]
        pairs = np.stack([i, j], 1)
    else:
        from scipy.spatial import cKDTree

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
    """Where an LBC call spent its time.

    ``reused_periods`` counts aircraft-periods taken from an earlier flight of the
    same call instead of flown again (incremental rollouts); ``queries`` the ACAS Xu
    pair queries (ordered pairs within range, summed over periods); ``call_periods``
    and ``call_queries`` the same two units of work (aircraft-periods flown or
    reused, pair queries) of each call, in call order; ``anytime`` the calls
    that returned a screened but not yet certified proposal because the budget left
    no time for the terminal evidence.
    """

    calls: int = 0
    rollout_time: float = 0.0
    terminal_time: float = 0.0
    inference_time: float = 0.0
    terminal_attempts: int = 0
    gave_up: int = 0
    over_budget: int = 0
    anytime: int = 0
    flown_periods: int = 0
    reused_periods: int = 0
    queries: int = 0
    lengths: list[int] = field(default_factory=list)
    call_periods: list[int] = field(default_factory=list)
    call_queries: list[int] = field(default_factory=list)


class _Tail:
    """The STRAIGHT tail flown from the current state by the last terminal attempt."""

    __slots__ = ("rollout",)

    def __init__(self, rollout: f16.Rollout) -> None:
        self.rollout = rollout


def _rollout(states: FloatArray, positions: FloatArray, admissible: NDArray[np.bool_], dt: float) -> f16.Rollout:
    """A completed Rollout of assembled arrays (``states`` at evenly spaced steps)."""
    steps = positions.shape[0] - 1
    step_times = np.arange(steps + 1) * dt
    times = step_times[::steps // (states.shape[0] - 1)].copy() if states.shape[0] > 1 else step_times[:1].copy()
    for a in (states, positions, admissible, step_times, times):
        a.flags.writeable = False
    return f16.Rollout(states, times, positions, step_times, admissible, steps, dt)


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
    incremental
        Reuse flights within a call (default True; same proposals as False, tested):
        see Notes.
    anytime
        Under a ``budget``, stop at the first screened prefix when the time left
        would not cover its terminal evidence (default True); see Notes.

    Notes
    -----
    The proposal is ``[z, a_1, ..., a_k, STRAIGHT]``: ``z`` the AC's command, ``a_i``
    the ACAS Xu fleet commands along the model's closed-loop prediction, and the
    terminal STRAIGHT. After each period the LBC asks whether ending now would
    certify (a cheap straight-line screen first, then the full terminal evidence).
    ACAS Xu memory starts from all-COC at every call, so the LBC is a function of
    the state.

    *Incremental rollouts.* Each aircraft's flight depends only on its own state and
    command codes (the autopilots are per aircraft; neighbours enter only through the
    advisories, which are recomputed every period), and the fixed-step integrator
    gives the same bits for an aircraft whichever other aircraft share the call. So
    when the last terminal attempt flew the STRAIGHT tail from the current state,
    an aircraft whose next command is STRAIGHT (clear of conflict) takes its next
    period from that tail, and the next terminal attempt takes all but the last
    period of its tail from it too: only aircraft whose advisory changed fly again.

    *Anytime.* The prefixes are tried shortest first. With a budget, when the time
    left is less than the slowest terminal attempt of this call or the previous one, a prefix that passes
    the straight-line screen is returned without the LBC's own terminal evidence
    (the DM builds and checks it anyway): a large fleet then degrades to proposals
    the DM may reject (fewer AC steps), not to a missed period. Without a screened
    prefix the call still raises at its budget.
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
        *,
        incremental: bool = True,
        anytime: bool = True,
    ) -> None:
        self.model = model
        self.networks = networks
        self.checker = checker
        self.horizon = int(horizon)
        self.coc = coc
        self.budget = None if budget is None else float(budget)
        self.numba_threads = numba_threads
        self.incremental = bool(incremental)
        self.anytime = bool(anytime)
        self.stats = LbcStats()
        # Slowest terminal attempt (s) of the previous call and of this one: the
        # anytime rule's estimate of what the next attempt costs.
        self._attempt_cost_previous = 0.0
        self._attempt_cost = 0.0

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

    # --- flights, full or incremental ------------------------------------------------
    def _fly(self, x: FloatArray, codes: FloatArray, idx: NDArray[np.intp], record_every: int) -> f16.Rollout:
        """Fly aircraft ``idx`` (their states ``x[idx]``) through the fleet codes ``(S, N)``."""
        m = self.model
        modes, params = m.autopilot_arrays(codes)
        return f16.simulate_segments(
            x[idx], modes[:, idx], params[:, idx], m.period, m.dt, record_every=record_every,
            model=m.model, integrator=m.integrator,
        )

    def _period(
        self, fleet: FloatArray, u: FloatArray, tail: _Tail | None
    ) -> tuple[FloatArray, FloatArray, NDArray[np.bool_]] | None:
        """End states ``(N, 16)``, positions ``(spp + 1, N, 2)`` and admissibility
        ``(spp + 1, N)`` of one period of ``u`` (None when the flight leaves the model's
        domain)."""
        m, st = self.model, self.stats
        spp = m.steps_per_period
        reuse = np.zeros(m.n, dtype=bool) if tail is None else (u == STRAIGHT)
        fly = np.flatnonzero(~reuse)
        end = np.empty((m.n, f16.NUM_STATES))
        pos = np.empty((spp + 1, m.n, 2))
        adm = np.empty((spp + 1, m.n), dtype=bool)
        if fly.size:
            r = self._fly(fleet, u[None], fly, spp)
            if not r.completed:
                return None
            end[fly] = r.states[-1]
            pos[:, fly] = r.positions
            adm[:, fly] = r.admissible
        if tail is not None and reuse.any():
            t = tail.rollout
            end[reuse] = t.states[spp, reuse]
            pos[:, reuse] = t.positions[:spp + 1, reuse]
            adm[:, reuse] = t.admissible[:spp + 1, reuse]
        st.flown_periods += int(fly.size)
        st.reused_periods += int(m.n - fly.size)
        return end, pos, adm

    def _tail(self, fleet: FloatArray, previous: _Tail | None, reused: NDArray[np.bool_]) -> f16.Rollout | None:
        """The STRAIGHT tail from ``fleet``, every state recorded; aircraft ``reused``
        (which flew the first period of ``previous``) take all but its last period from it."""
        m, st = self.model, self.stats
        spp, periods = m.steps_per_period, self.checker.straight_tail_periods
        k = periods * spp
        straight = np.full(m.n, float(STRAIGHT))
        if previous is None:
            reused = np.zeros(m.n, dtype=bool)
        states = np.empty((k + 1, m.n, f16.NUM_STATES))
        positions = np.empty((k + 1, m.n, 2))
        adm = np.empty((k + 1, m.n), dtype=bool)
        fresh = np.flatnonzero(~reused)
        if fresh.size:
            r = self._fly(fleet, np.tile(straight, (periods, 1)), fresh, 1)
            if not r.completed:
                return None
            states[:, fresh], positions[:, fresh], adm[:, fresh] = r.states, r.positions, r.admissible
        if previous is not None and reused.any():
            p, old = previous.rollout, np.flatnonzero(reused)
            states[:k - spp + 1, old] = p.states[spp:, old]
            positions[:k - spp + 1, old] = p.positions[spp:, old]
            adm[:k - spp + 1, old] = p.admissible[spp:, old]
            r = self._fly(np.asarray(p.states[-1]), straight[None], old, 1)
            if not r.completed:
                return None
            states[k - spp + 1:, old] = r.states[1:]
            positions[k - spp + 1:, old] = r.positions[1:]
            adm[k - spp + 1:, old] = r.admissible[1:]
        st.flown_periods += periods * int(fresh.size) + int(m.n - fresh.size)
        st.reused_periods += (periods - 1) * int(m.n - fresh.size)
        return _rollout(states, positions, adm, m.dt)

    def _can_reuse(self) -> bool:
        return (self.incremental and self.model.integrator == "rk4"
                and self.checker.terminal.kind == "diverging" and self.checker.model is self.model)

    # --- the look-ahead -------------------------------------------------------------
    def _propose(self, x: FloatArray, z: FloatArray, began: float) -> CommandSequence:
        m, st = self.model, self.stats
        st.calls += 1
        periods_before = st.flown_periods + st.reused_periods
        self._attempt_cost_previous, self._attempt_cost = self._attempt_cost, 0.0
        advisor = AcasXuFleet(self.networks, m.n)
        fleet = np.asarray(x, dtype=np.float64).reshape(m.n, f16.NUM_STATES)
        commands = [np.asarray(z, dtype=np.float64)]
        straight = np.full(m.n, float(STRAIGHT))
        on_coc = float(STRAIGHT) if self.coc == "straight" else float(WAYPOINT)
        reuse = self._can_reuse()
        tail: _Tail | None = None
        flight: list[tuple[FloatArray, NDArray[np.bool_]]] = []  # positions, admissibility per period
        certified: f16.Rollout | None = None
        try:
            for _ in range(self.horizon + 1):
                start = time.perf_counter()
                if self.budget is not None and start - began > self.budget:
                    st.over_budget += 1
                    raise LbcBudgetExceeded(
                        f"AcasXuLBC: past its budget of {self.budget} s after {len(commands) - 1} periods"
                    )
                u = commands[-1]
                flown = self._period(fleet, u, tail if reuse else None)
                st.rollout_time += time.perf_counter() - start
                if flown is None:
                    break
                fleet, positions, admissible = flown
                flight.append((positions, admissible))
                previous, reused = tail, (u == STRAIGHT)
                tail = None
                if closer_than(positions, self.checker.safety_distance):
                    break  # already unsafe: no continuation can repair the past
                if self.checker.quick_diverging(fleet):
                    estimate = max(self._attempt_cost, self._attempt_cost_previous)
                    if (self.anytime and self.budget is not None and estimate > 0
                            and time.perf_counter() - began + estimate > self.budget):
                        st.anytime += 1
                        break  # screened, not certified here: the DM decides
                    st.terminal_attempts += 1
                    start = time.perf_counter()
                    rollout = self._tail(fleet, previous, reused) if reuse else None
                    if rollout is not None:
                        tail = _Tail(rollout)
                        evidence = self.checker.diverging_from_tail(fleet.reshape(-1), rollout)
                    else:
                        evidence = self.checker.certify_terminal(fleet.reshape(-1), straight)
                    spent = time.perf_counter() - start
                    st.terminal_time += spent
                    self._attempt_cost = max(self._attempt_cost, spent)
                    if not isinstance(evidence, str):
                        certified = rollout
                        break
                if len(commands) > self.horizon:
                    st.gave_up += 1
                    break
                advisory = advisor.advise(fleet)
                commands.append(np.where(advisory == COC, on_coc, advisory.astype(np.float64)))
        finally:
            st.inference_time += advisor.inference_time
            st.queries += advisor.queries
            st.call_periods.append(st.flown_periods + st.reused_periods - periods_before)
            st.call_queries.append(advisor.queries)
        commands.append(straight)
        st.lengths.append(len(commands))
        proposal = np.array(commands)
        if certified is not None and self.checker.accept_flights:
            self._offer(x, proposal, flight, certified)
        return CommandSequence(proposal)

    def _offer(
        self, x: FloatArray, proposal: FloatArray,
        flight: list[tuple[FloatArray, NDArray[np.bool_]]], tail: f16.Rollout,
    ) -> None:
        """Hand the DM's checker the flight of ``proposal`` and the tail after it.

        The proposal's last period is the first period of the certified tail, and
        the DM's terminal evidence starts one period later: its tail is this one's
        periods 2.. plus one more period (flown here, every aircraft reused).
        """
        m = self.model
        spp = m.steps_per_period
        final = np.asarray(tail.states[spp])
        dm_tail = self._tail(final, _Tail(tail), np.ones(m.n, dtype=bool))
        if dm_tail is None:
            return
        positions = np.concatenate([flight[0][0]] + [p[1:] for p, _ in flight[1:]]
                                   + [np.asarray(tail.positions[1:spp + 1])])
        adm = np.concatenate([flight[0][1]] + [a[1:] for _, a in flight[1:]]
                             + [np.asarray(tail.admissible[1:spp + 1])])
        x0 = np.asarray(x, dtype=np.float64).reshape(m.n, f16.NUM_STATES)
        self.checker.offer_flight(np.asarray(x, dtype=np.float64).reshape(-1), proposal,
                                  _rollout(np.stack([x0, final]), positions, adm, m.dt), dm_tail)
