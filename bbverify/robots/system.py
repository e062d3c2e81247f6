"""Wiring of the robot case study: checker, LBC, Black-Box Simplex, scenario runs.

The decision module's check (Mehmood et al., section 3.1): every state of the
rollout of the proposal has all pairs at distance ``>= d_min`` (and speeds
``<= v_max``), every command has ``|a_i| <= a_max``, and the final state carries a
terminal certificate for the zero acceleration repeated forever:

* ``certificate="exact"`` (default): :class:`~bbverify.robots.terminal.DivergenceTerminal`,
  sound;
* ``certificate="paper"``: :class:`~bbverify.robots.terminal.PaperRayTerminal`, the
  paper's ray non-intersection check, UNSOUND (reproduction only).

Separation (``separation=``):

* ``"continuous"`` (default with the exact certificate): every pair is at least
  ``d_min`` apart at every real time, at the samples and on the straight segments
  between them (the plant holds the velocity over a step), checked with a sound
  lower bound of each segment's closest approach
  (:func:`~bbverify.robots.model.segment_distance_lower`);
* ``"samples"``: at the sampling instants only, the paper's check (default with
  ``certificate="paper"``, so that it reproduces the paper).
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from bbverify.architecture import BlackBoxSimplex, StepRecord
from bbverify.checkers import SimulationChecker
from bbverify.decision import DecisionModule
from bbverify.errors import InvalidArgument
from bbverify.robots.model import (
    RobotParams,
    agent_view,
    command_spec,
    initial_state,
    min_pair_distance,
    min_trajectory_distance,
    resolve_separation,
    robot_extra,
    robot_plant,
    robot_spec,
    targets,
)
from bbverify.robots.mpc import MPCController, MPCWeights
from bbverify.robots.terminal import DivergenceTerminal, PaperRayTerminal
from bbverify.sequence import CommandSequence
from bbverify.trace import SOURCE_STORED, WITHHELD, Trace

__all__ = [
    "CERTIFICATES",
    "RobotRun",
    "RobotScenario",
    "RobotSystem",
    "default_separation",
    "format_rows",
    "make_checker",
    "make_lbc",
    "make_system",
    "paper_recovery_scenario",
    "paper_stress_scenario",
    "run_scenario",
    "zero_sequence",
]

FloatArray = NDArray[np.float64]
CERTIFICATES = ("exact", "paper")

# --- real time (issue 16): defaults of `bbverify run robots` (on unless
# --no-deadlines or --uncertainty); the library runs without deadlines unless a scenario sets them, so that its results
# depend on the seed only. The period is dt = 0.3 s; the LBC and the check get
# 0.26 s of it together, and the AC, like the aircraft's, is not capped by default:
# cutting the AC short changed the stress scene's outcome (20-35 rejections against
# 9), while the LBC's anytime plan with the braking fallback does not.
#: Seconds the AC's MPC may take per step (None: uncapped; with a budget the solve
#: is anytime and returns its best feasible iterate, which the DM gates like any
#: other AC command). ``--ac-budget S`` sets one.
DEFAULT_AC_BUDGET: float | None = None
#: Seconds the LBC may take per step (the architecture's hard deadline: a late LBC
#: is no proposal). The BC's MPC is anytime inside it, and a plan cut short that
#: does not look safe is replaced by ``[z, brake to rest]`` (:func:`make_lbc`).
DEFAULT_LBC_DEADLINE: float = 0.16
#: Seconds the DM's check and its kernel re-check may take together (late:
#: rejection). 0.05 s was too tight under load: at load 4-5, 20 of 30 rejections
#: of the 12-agent stress scene were re-checks timed out.
DEFAULT_CHECK_DEADLINE: float = 0.10
#: The BC's anytime budget is the LBC deadline less this: room for the LBC's
#: prediction step and the forecast's error, so that the anytime plan arrives before
#: the hard deadline.
LBC_MARGIN: float = 0.02
# --- end real time


def make_checker(
    params: RobotParams,
    certificate: str = "exact",
    *,
    separation: str | None = None,
    between_samples: bool | None = None,
) -> SimulationChecker:
    """The DM's deterministic checker for the robot plant.

    Parameters
    ----------
    params
        Scene parameters.
    certificate
        ``"exact"`` (sound divergence certificate, default) or ``"paper"`` (the
        paper's unsound ray check).
    separation
        ``"continuous"`` (samples and the segments between them) or ``"samples"``
        (sampling instants only); default: continuous with the exact certificate,
        samples with the paper's (the paper's check).
    between_samples
        Older spelling: True for ``"continuous"``, False for ``"samples"``.

    Raises
    ------
    InvalidArgument
        On an unknown ``certificate`` or ``separation``.
    """
    if certificate not in CERTIFICATES:
        raise InvalidArgument(f"certificate: expected one of {CERTIFICATES}, got {certificate!r}")
    mode = default_separation(certificate, separation, between_samples)
    terminal = DivergenceTerminal() if certificate == "exact" else PaperRayTerminal()
    return SimulationChecker(
        robot_plant(params),
        robot_spec(params, separation=mode),
        terminal,
        command_spec=command_spec(params),
        extra=robot_extra(params, separation=mode),
    )


def default_separation(
    certificate: str, separation: str | None = None, between_samples: bool | None = None
) -> str:
    """The separation mode: explicit if given, else continuous (samples for ``"paper"``)."""
    if separation is None and between_samples is None and certificate == "paper":
        return "samples"
    return resolve_separation(separation, between_samples)


def zero_sequence(params: RobotParams) -> CommandSequence:
    """The initial safe sequence: zero acceleration for every agent (repeated)."""
    return CommandSequence(np.zeros((1, params.command_dim)))


def make_lbc(
    params: RobotParams,
    bc: Callable[[FloatArray], FloatArray],
    *,
    braking_fallback: bool = False,
    cut_short: Callable[[], bool] | None = None,
    on_fallback: Callable[[], None] | None = None,
) -> Callable[[FloatArray, FloatArray], CommandSequence]:
    """The paper's LBC: ``[z, bc(x'), 0]`` with ``x' = f(x, z)``.

    Parameters
    ----------
    params
        Scene parameters (for the model used to predict ``x'``).
    bc
        The baseline controller, ``bc(x) -> (T, 2n)`` sequence.
    braking_fallback
        Real time (issue 16): when the BC's solve was cut short by its budget
        (``cut_short()`` says so) or ran out of it without a plan
        (:class:`~bbverify.robots.mpc.MPCBudgetExceeded`), propose the BC's plan only
        if :func:`~bbverify.robots.braking.looks_safe` says the DM may take it, else
        ``[z, full braking to rest, 0]`` (:func:`~bbverify.robots.braking.braking_plan`).
        Off (the paper's LBC) by default; a BC that finishes is always proposed as is.
    on_fallback
        Called each time the braking plan is proposed (for the run's counts).
    """
    from bbverify.robots.braking import braking_plan, looks_safe
    from bbverify.robots.mpc import MPCBudgetExceeded

    plant = robot_plant(params)
    zero = np.zeros((1, params.command_dim))

    def lbc(x: FloatArray, z: FloatArray) -> CommandSequence:
        x_next = plant.step(x, z)
        first = np.asarray(z).reshape(1, -1)
        try:
            seq: FloatArray | None = np.asarray(bc(x_next), dtype=np.float64).reshape(-1, params.command_dim)
        except MPCBudgetExceeded:
            if not braking_fallback:
                raise
            seq = None
        if braking_fallback and (seq is None or (cut_short is not None and cut_short())):
            if seq is None or not looks_safe(params, x_next, np.concatenate([seq, zero])):
                if on_fallback is not None:
                    on_fallback()
                return CommandSequence(np.concatenate([first, braking_plan(params, x_next)]))
        assert seq is not None
        return CommandSequence(np.concatenate([first, seq, zero]))

    return lbc


@dataclass(frozen=True)
class RobotScenario:
    """Everything that defines one reproducible run.

    Attributes
    ----------
    n_agents, steps
        Fleet size and the maximum number of steps.
    certificate
        ``"exact"`` or ``"paper"``.
    separation
        ``"continuous"``, ``"samples"`` or None (continuous, samples for the paper's
        certificate); see :func:`make_checker`.
    between_samples
        Older spelling of ``separation`` (True: continuous, False: samples).
    ac_max_iter, bc_max_iter
        Iteration caps of the AC's and BC's optimisers (small: unsafe variants).
    withhold_ac_after_rejection
        After the first rejection, stop proposing (the controllers are withheld and
        the stored sequence runs out), as in the paper's recovery figure.
    jitter
        Std. dev. (radians) of the seeded perturbation of the start angles; it breaks
        the exact symmetry that would otherwise deadlock every agent at the centre.
    seed
        Seed of every random choice of the run.
    weights
        MPC cost weights.
    solver
        ``"slsqp"`` (default), ``"qp"`` or ``"scp"``
        (:data:`bbverify.robots.mpc.SOLVERS`).
    target_tol
        An agent has reached its target within this distance.
    stop_when_reached
        End the run at the first step where every agent is at its target.
    params
        Physical parameters other than ``n_agents`` (defaults: the paper's).
    bound_margin
        Relative shrink of ``a_max`` and ``v_max`` inside both MPCs (default 1%);
        larger values leave room for uncertainty the controllers ignore.
    lbc_deadline, check_deadline
        Seconds the LBC and the DM's check may take per step (None, the default: no
        cap, so the run depends on its seed only). ``bbverify run robots --real-time``
        uses :data:`DEFAULT_LBC_DEADLINE` and :data:`DEFAULT_CHECK_DEADLINE`. With an LBC
        deadline, the BC's MPC solves under an anytime budget of ``lbc_deadline -
        LBC_MARGIN`` (at least half the deadline) and returns its best feasible plan
        in time; the hard deadline stays the backstop.
    ac_budget
        Seconds the AC's MPC may take per step, anytime (None, the default: no
        cap). ``bbverify run robots --real-time`` uses :data:`DEFAULT_AC_BUDGET`.
    isolation
        Where the AC and the LBC run: None (in-process, default) or ``"process"`` (a
        worker process with a data-only wire); passed to :class:`BlackBoxSimplex`.
        With ``"process"`` the AC and BC solve times are the loop's per-call times
        (round trip included), since the controllers' own clocks run in the worker.
    """

    n_agents: int = 7
    steps: int = 40
    certificate: str = "exact"
    separation: str | None = None
    between_samples: bool | None = None
    ac_max_iter: int = 100
    bc_max_iter: int = 100
    withhold_ac_after_rejection: bool = False
    jitter: float = 0.01
    seed: int = 0
    weights: MPCWeights = field(default_factory=MPCWeights)
    solver: str = "slsqp"
    target_tol: float = 0.5
    stop_when_reached: bool = False
    params: RobotParams = field(default_factory=RobotParams)
    bound_margin: float = 0.01
    lbc_deadline: float | None = None  # real time (issue 16)
    check_deadline: float | None = None  # real time (issue 16)
    ac_budget: float | None = None  # real time (issue 16)
    isolation: str | None = None  # trust boundary (issue 13)

    @property
    def bc_budget(self) -> float | None:
        """The BC's anytime budget: ``lbc_deadline - LBC_MARGIN`` (at least half of
        the deadline), None without an LBC deadline."""
        if self.lbc_deadline is None:
            return None
        return max(self.lbc_deadline - LBC_MARGIN, 0.5 * self.lbc_deadline)

    @property
    def separation_mode(self) -> str:
        """The resolved separation mode, ``"continuous"`` or ``"samples"``."""
        return default_separation(self.certificate, self.separation, self.between_samples)

    @property
    def robot_params(self) -> RobotParams:
        """The parameters with this scenario's fleet size."""
        return replace(self.params, n_agents=self.n_agents)


class _Gate:
    """Withholds the controllers after the first rejection (scenario option)."""

    def __init__(self) -> None:
        self.closed_at: int | None = None

    @property
    def text(self) -> str:
        return (f"{WITHHELD} controllers withheld by the scenario since the rejection "
                f"at k = {(self.closed_at or 0) + 1}; the stored sequence runs")

    def check(self) -> None:
        # Only reached when the loop is driven by BlackBoxSimplex.run directly;
        # run_scenario does not call the controllers once they are withheld. With
        # isolation="process" this runs in the worker, whose copy of the gate never
        # closes: drive such a system with run_scenario (or withheld_step).
        if self.closed_at is not None:
            raise RuntimeError(self.text)


@dataclass
class RobotSystem:
    """A wired system: the BSA loop, its parts and its start."""

    scenario: RobotScenario
    params: RobotParams
    bsa: BlackBoxSimplex
    ac: MPCController
    bc: MPCController
    x0: FloatArray
    goals: FloatArray
    gate: _Gate
    timings: dict[str, list[float]]

    def targets_reached(self, x: FloatArray) -> bool:
        """Whether every agent of state ``x`` is within the scenario's tolerance of its target."""
        P, _ = agent_view(x, self.params.n_agents)
        return bool(np.all(np.hypot(*(P - self.goals).T) <= self.scenario.target_tol))

    def withheld_step(self, x: FloatArray) -> StepRecord:
        """One step with the controllers withheld: the DM steps its stored sequence.

        No controller is called, so nothing can fault; the record carries the
        :data:`WITHHELD` text (the trace's "no proposal" channel), so the step
        counts neither as a rejection nor as a controller fault in :meth:`RobotRun.rows`.
        """
        u = self.bsa.dm.step()
        x_next = self.bsa.plant.step(x, u, None)
        return StepRecord(x, None, None, self.gate.text, None, u, SOURCE_STORED, x_next, 0.0, 0.0)

    def after_step(self, i: int, record: StepRecord) -> None:
        """Per-step bookkeeping shared by the runs: withhold the controllers after the
        first rejection when the scenario asks for it (as in the paper's figure)."""
        if (self.scenario.withhold_ac_after_rejection and self.gate.closed_at is None
                and record.decision is not None and not record.decision.accepted):
            self.gate.closed_at = i


def make_system(scenario: RobotScenario) -> RobotSystem:
    """Build the BSA loop of ``scenario`` (controllers, LBC, checker, DM)."""
    if scenario.certificate not in CERTIFICATES:
        raise InvalidArgument(
            f"certificate: expected one of {CERTIFICATES}, got {scenario.certificate!r}"
        )
    params = scenario.robot_params
    x0 = initial_state(params, jitter=scenario.jitter, seed=scenario.seed)
    goals = targets(params, x0)
    ac = MPCController(params, "ac", goals=goals, weights=scenario.weights,
                       max_iter=scenario.ac_max_iter, solver=scenario.solver, seed=scenario.seed,
                       bound_margin=scenario.bound_margin,
                       budget=scenario.ac_budget)  # real time (issue 16): anytime AC
    bc = MPCController(params, "bc", weights=scenario.weights, max_iter=scenario.bc_max_iter,
                       solver=scenario.solver, seed=scenario.seed + 1,
                       bound_margin=scenario.bound_margin,
                       budget=scenario.bc_budget)  # real time (issue 16): anytime BC
    gate = _Gate()
    timings: dict[str, list[float]] = {"ac": [], "bc": [], "ac_cut": [], "bc_cut": [], "braking": []}

    # Every call is recorded, also one that raises (no plan in time): its time was spent.
    def timed_ac(x: FloatArray) -> FloatArray:
        gate.check()
        start = time.perf_counter()
        try:
            return ac(x)
        finally:
            timings["ac"].append(time.perf_counter() - start)
            timings["ac_cut"].append(float(ac.last_info is not None and ac.last_info.cut_short))

    def timed_bc(x: FloatArray) -> FloatArray:
        start = time.perf_counter()
        try:
            return bc(x)
        finally:
            timings["bc"].append(time.perf_counter() - start)
            timings["bc_cut"].append(float(bc.last_info is not None and bc.last_info.cut_short))

    checker = make_checker(params, scenario.certificate, separation=scenario.separation_mode)
    dm = DecisionModule(checker, zero_sequence(params), scenario.check_deadline)
    lbc = make_lbc(params, timed_bc, braking_fallback=scenario.bc_budget is not None,
                   cut_short=lambda: bool(bc.last_info is not None and bc.last_info.cut_short),
                   on_fallback=lambda: timings["braking"].append(float(len(timings["bc"]))))
    bsa = BlackBoxSimplex(robot_plant(params), timed_ac, lbc, dm,
                          lbc_deadline=scenario.lbc_deadline, isolation=scenario.isolation)
    return RobotSystem(scenario, params, bsa, ac, bc, x0, goals, gate, timings)


@dataclass(frozen=True)
class RobotRun:
    """The outcome of :func:`run_scenario`.

    Attributes
    ----------
    scenario, params
        What was run.
    trace
        The execution trace.
    goals
        The targets, ``(n, 2)``.
    proposals
        Per step, the proposal's commands ``(k, 2n)`` (None without a proposal).
    ac_time, bc_time
        Seconds of every AC and BC solve.
    observed
        ``(steps, 4n)``: the state the controllers and the DM saw at each step, when
        it differs from the true state (sensor uncertainty); ``None`` otherwise.
    ac_cut, bc_cut
        Per AC and BC call, whether its budget cut the solve short (anytime: the
        plan is the best feasible iterate found in time); ``None`` when the
        controllers ran in a worker process (their solve records stay there).
    braking_calls
        The BC calls (numbered from 1) after which the LBC proposed its braking plan
        (``make_lbc(..., braking_fallback=True)``); ``None`` as for ``ac_cut``.
    """

    scenario: RobotScenario
    params: RobotParams
    trace: Trace
    goals: FloatArray
    proposals: tuple[FloatArray | None, ...]
    ac_time: FloatArray
    bc_time: FloatArray
    observed: FloatArray | None = None
    ac_cut: FloatArray | None = None
    bc_cut: FloatArray | None = None
    braking_calls: FloatArray | None = None

    @property
    def braking_text(self) -> str:
        """``"b of M LBC calls"``: how often the anytime LBC proposed ``z`` then full
        braking to rest instead of a cut or missing BC plan."""
        if self.braking_calls is None:
            return "n/a (not recorded: controllers in a worker process)"
        return f"{self.braking_calls.size} of {self.bc_time.size} BC calls"

    @property
    def cut_short_text(self) -> str:
        """``"AC a of N, BC b of M"``: the solves the anytime budgets cut short."""
        if self.ac_cut is None or self.bc_cut is None:
            return "n/a (not recorded: controllers in a worker process)"
        return (f"AC {int(np.sum(self.ac_cut))} of {self.ac_cut.size}, "
                f"BC {int(np.sum(self.bc_cut))} of {self.bc_cut.size}")

    @property
    def min_separation(self) -> float:
        """Smallest pairwise distance over the executed states."""
        n = self.params.n_agents
        return float(min(min_pair_distance(x, n) for x in self.trace.states))

    @property
    def min_continuous_separation(self) -> float:
        """Smallest pairwise distance over the executed motion, between samples too
        (positions moving linearly from each state to the next)."""
        return min_trajectory_distance(np.asarray(self.trace.states), self.params.n_agents)

    @property
    def distances_to_targets(self) -> FloatArray:
        """Final distance of every agent to its target, ``(n,)``."""
        P, _ = agent_view(self.trace.states[-1], self.params.n_agents)
        return np.hypot(*(P - self.goals).T)

    @property
    def targets_reached(self) -> int:
        """Number of agents within ``target_tol`` of their targets at the end."""
        return int(np.sum(self.distances_to_targets <= self.scenario.target_tol))

    @property
    def withheld_from(self) -> int | None:
        """First step (0-based) on which the controllers were withheld, or None."""
        return next((i for i, f in enumerate(self.trace.faults) if f.startswith(WITHHELD)), None)

    def rows(self) -> list[tuple[str, str]]:
        """Rows ``(quantity, value)`` of the summary table (see :meth:`table`)."""
        tr = self.trace
        rej = tr.rejections
        withheld = self.withheld_from
        n = self.params.n_agents
        reached = f"{self.targets_reached} / {n} (within {self.scenario.target_tol})"
        if withheld is not None and self.targets_reached < n:
            # By design: the paper's recovery figure stops the controllers after the
            # rejection, and the stored sequence only brings the fleet out safely.
            reached += ("; not the goal here: the controllers are withheld after the rejection "
                        "and the stored sequence steers the fleet clear")
        return [
            ("agents", str(n)),
            ("steps", str(tr.steps)),
            ("certificate", self.scenario.certificate),
            ("separation checked", self.scenario.separation_mode),
            ("rejections", f"{len(rej)}" + (f" at k = {', '.join(str(k + 1) for k in rej)}" if rej else "")),
            ("steps on the stored sequence", str(sum(s == "stored" for s in tr.sources))),
            ("controllers withheld", "no" if withheld is None
             else f"from k = {withheld + 1} (after the rejection; {tr.steps - withheld} steps)"),
            ("controller faults", str(len(tr.fault_steps))),
            ("minimum separation", f"{self.min_separation:.4f} at samples, "
             f"{self.min_continuous_separation:.4f} between samples (d_min {self.params.d_min})"),
            ("targets reached", reached),
            ("AC time per call (median)", _ms(self.ac_time)),
            ("BC time per call (median)", _ms(self.bc_time)),
            ("DM check time (median)", _ms(tr.check_time[tr.check_time > 0])),
            *([("MPC solves cut short (anytime)", self.cut_short_text)]
              if self.scenario.ac_budget is not None or self.scenario.lbc_deadline is not None else []),
            *([("LBC braking fallbacks (z, then brake to rest)", self.braking_text)]
              if self.scenario.bc_budget is not None else []),
        ]

    def table(self) -> str:
        """The summary table as aligned text, one ``quantity  value`` row per line.

        Examples
        --------
        ``print(run_scenario(paper_recovery_scenario()).table())``
        """
        return format_rows(self.rows())


def format_rows(rows: Sequence[tuple[str, str]], indent: str = "  ") -> str:
    """Aligned two-column text of ``(quantity, value)`` rows."""
    width = max((len(k) for k, _ in rows), default=0)
    return "\n".join(f"{indent}{key:<{width}}  {value}" for key, value in rows)


def _ms(a: FloatArray) -> str:
    return f"{1e3 * float(np.median(a)):.2f} ms" if a.size else "n/a"


def run_scenario(
    scenario: RobotScenario, progress: Callable[[int, StepRecord], None] | None = None
) -> RobotRun:
    """Run ``scenario`` (reproducibly: same scenario, same run).

    Parameters
    ----------
    scenario
        The run's definition.
    progress
        Called after each step with ``(i, record)``.
    """
    system = make_system(scenario)
    x = system.x0
    records: list[StepRecord] = []
    try:
        for i in range(scenario.steps):
            record = system.withheld_step(x) if system.gate.closed_at is not None else system.bsa.step(x)
            records.append(record)
            system.after_step(i, record)
            if progress is not None:
                progress(i, record)
            x = record.x_next
            if scenario.stop_when_reached and system.targets_reached(x):
                break
    finally:
        system.bsa.close()
    trace = system.bsa._trace(system.x0, records)
    ac_time, bc_time = controller_times(system, records)
    ac_cut, bc_cut = controller_cuts(system)
    braking = None if scenario.isolation is not None else np.array(system.timings["braking"])
    return RobotRun(scenario, system.params, trace, system.goals, proposals_of(records), ac_time, bc_time,
                    ac_cut=ac_cut, bc_cut=bc_cut, braking_calls=braking)


def controller_cuts(system: RobotSystem) -> tuple[FloatArray | None, FloatArray | None]:
    """Per AC and BC call, 1.0 where the anytime budget cut the solve short (None
    with process isolation: the controllers' solve records stay in the worker)."""
    if system.scenario.isolation is not None:
        return None, None
    return np.array(system.timings["ac_cut"]), np.array(system.timings["bc_cut"])


def controller_times(system: RobotSystem, records: list[StepRecord]) -> tuple[FloatArray, FloatArray]:
    """Seconds per AC and BC call: the controllers' own clocks in-process; with
    process isolation (the clocks ran in the worker) the loop's per-call times of the
    AC and of the LBC, round trip included."""
    if system.scenario.isolation is None:
        return np.array(system.timings["ac"]), np.array(system.timings["bc"])
    called = [r for r in records if r.source != SOURCE_STORED or r.ac_time > 0]
    return (np.array([r.ac_time for r in called if r.ac_time > 0]),
            np.array([r.lbc_time for r in called if r.lbc_time > 0]))


def proposals_of(records: list[StepRecord]) -> tuple[FloatArray | None, ...]:
    """Each step's proposed commands (None where the LBC gave no proposal)."""
    return tuple(None if r.proposal is None else np.array(r.proposal.commands) for r in records)


def paper_recovery_scenario(**overrides: Any) -> RobotScenario:
    """Scenario 1: 7 agents, an iteration-capped BC proposes an unsafe sequence.

    The DM rejects it and the stored sequence recovers the fleet; the controllers
    are withheld afterwards, as in the paper's figure (paper: rejection at k = 11,
    final configuration at k = 32).
    """
    base: dict[str, Any] = {"n_agents": 7, "steps": 32, "bc_max_iter": 3,
                            "withhold_ac_after_rejection": True}
    base.update(overrides)
    return RobotScenario(**base)


def paper_stress_scenario(**overrides: Any) -> RobotScenario:
    """Scenario 2: 12 agents, reverse switching, all agents reach their targets.

    Paper: 10 rejections, all targets reached, minimum separation 1.724.
    """
    base: dict[str, Any] = {"n_agents": 12, "steps": 150, "ac_max_iter": 100,
                            "bc_max_iter": 100, "stop_when_reached": True}
    base.update(overrides)
    return RobotScenario(**base)


def describe_step(record: StepRecord) -> str:
    """One phrase for a step: accepted, REJECTED (why), withheld, or no proposal (fault)."""
    d = record.decision
    if d is not None:
        return "accepted" if d.accepted else f"REJECTED: {d.reason}"
    if record.fault.startswith(WITHHELD):
        return "controllers withheld (stored sequence)"
    return f"no proposal ({record.fault})"


def step_printer(steps: int, *, quiet: bool = False) -> Callable[[int, StepRecord], None]:
    """A progress callback for :func:`run_scenario`: one line per step on stderr."""
    start = time.perf_counter()

    def progress(i: int, record: StepRecord) -> None:
        if quiet:
            return
        what = describe_step(record)
        print(f"[{time.perf_counter() - start:7.1f} s] k = {i + 1:3d}/{steps}  "
              f"{record.source:8s}  {what[:100]}", file=sys.stderr, flush=True)

    return progress
