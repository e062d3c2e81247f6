"""The Black-Box Simplex execution loop (Mehmood et al., section 2.1).

One step i from state x_i, with the decision module holding s_i:

1. z_i = ac(x_i)                               (untrusted, capped by ac_deadline)
2. t_i = lbc(x_i, z_i), with t_i[0] = z_i      (untrusted, capped by lbc_deadline)
3. s'_i = dm_update(x_i, s_i, t_i)             (trusted: check, store)
4. (u_i, s_{i+1}) = dm_step(s'_i)              (trusted)
5. x_{i+1} = f(x_i, u_i, w_i)

A controller that raises, hangs past its deadline, or returns NaN, a wrong shape, or
a sequence not starting with z_i produces *no proposal*: step 3 is skipped, the fault
is logged, and the stored sequence continues. No controller failure escapes
:meth:`BlackBoxSimplex.step` as an exception (``KeyboardInterrupt`` alone is
re-raised: that is the user interrupting the run).

Trust boundary (:mod:`bbverify.boundary`): the AC gets a fresh copy of x_i, the LBC
fresh copies of x_i and z_i; what they return is converted into trusted data (a
fresh command array, an exact ``CommandSequence`` owning a fresh array) inside their
deadline-capped call; ``t_i[0] = z_i`` is checked against the loop's own z_i. A
controller that writes to its arguments, keeps a reference to what it returned, or
returns a ``CommandSequence`` subclass or a hand-built instance changes nothing the
loop or the decision module uses.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from bbverify._validation import as_finite_array, as_index, as_positive_float
from bbverify.boundary import read_command, read_proposal, trusted_state, untrusted_copy
from bbverify.decision import Decision, DecisionModule
from bbverify.errors import DimensionMismatch, InvalidArgument
from bbverify.isolation import InProcessRunner, ProcessRunner, check_clock
from bbverify.plant import Plant, SafetySpec
from bbverify.sequence import CommandSequence
from bbverify.trace import SOURCE_ADVANCED, SOURCE_STORED, Trace

__all__ = ["BlackBoxSimplex", "StepRecord"]

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class StepRecord:
    """One executed step.

    Attributes
    ----------
    x, x_next
        The state before and after.
    z
        The AC's command (None when the AC faulted).
    proposal
        The LBC's validated proposal (None when there was none).
    fault
        Why there was no proposal ("" when there was one).
    decision
        The DM's decision on the proposal (None without a proposal).
    u
        The command that actuated.
    source
        ``"advanced"`` (the AC's command, through an accepted proposal) or ``"stored"``.
    ac_time, lbc_time
        Seconds spent in the controllers.
    """

    x: FloatArray
    z: FloatArray | None
    proposal: CommandSequence | None
    fault: str
    decision: Decision | None
    u: FloatArray
    source: str
    x_next: FloatArray
    ac_time: float
    lbc_time: float


def _validate_command(value: Any, m: int) -> tuple[FloatArray | None, str]:
    """The AC's command through the boundary: ``(z, "")`` or ``(None, fault)``."""
    return read_command(value, m, "AC command")


def _validate_proposal(value: Any, z: FloatArray) -> tuple[CommandSequence | None, str]:
    """The LBC's proposal through the boundary, checked to start with the trusted ``z``."""
    t, fault = read_proposal(value, int(z.shape[0]), "LBC proposal")
    if t is None:
        return None, fault
    return _starts_with(t, z)


def _starts_with(t: CommandSequence, z: FloatArray) -> tuple[CommandSequence | None, str]:
    # t is a trusted copy and z the loop's own: nothing the LBC holds is compared.
    if not np.array_equal(t.first, z):
        return None, "LBC proposal: does not start with the AC's command z"
    return t, ""


def call_converted(
    runner: InProcessRunner | ProcessRunner,
    name: str,
    args: tuple[Any, ...],
    deadline: float | None,
    convert: Callable[[Any], tuple[Any, str]],
) -> tuple[Any, str]:
    """Call controller ``name`` and turn its value into trusted data, ``(value, fault)``.

    In-process, ``convert`` (a :mod:`bbverify.boundary` reader) runs inside the
    controller's deadline-capped call, so the hooks of the returned object are
    bounded by the same deadline. From a worker process the value arrives as data
    and is converted here. Nothing but ``KeyboardInterrupt`` escapes.
    """
    if type(runner) is InProcessRunner:
        outcome = runner.call(name, args, deadline, convert=convert)
        if not outcome.ok:
            return None, outcome.reason
        value, fault = outcome.value
        return value, fault
    outcome = runner.call(name, args, deadline)
    if not outcome.ok:
        return None, outcome.reason
    # The worker's reply is data (the wire decodes plain arrays, see ProcessRunner),
    # so reading it here runs no controller code and needs no thread of its own.
    try:
        value, fault = convert(outcome.value)
    except KeyboardInterrupt:
        raise
    except BaseException as exc:
        return None, f"{name}: unreadable result ({type(exc).__name__}: {exc})"
    return value, fault


class BlackBoxSimplex:
    """Wire a plant, an untrusted AC and LBC, and a decision module.

    Parameters
    ----------
    plant
        The real plant (simulated here); the DM's checker has its own model.
    ac
        ``ac(x) -> z``, one command of shape ``(m,)``.
    lbc
        ``lbc(x, z) -> t``, a sequence (CommandSequence or array ``(k, m)``) with
        ``t[0] == z``.
    dm
        The decision module, holding the initial safe sequence.
    ac_deadline, lbc_deadline
        Seconds each controller call may take (None: no cap).
    isolation
        ``None`` (call in-process) or ``"process"`` (a worker process that is killed
        and restarted when a controller hangs or crashes). In-process, a call past its
        deadline is abandoned (at most 2 per controller are left running; then the
        controller counts as absent until they return), a deadline cannot preempt
        code that holds the GIL (a long C loop), and a controller can rewrite the
        library in memory; the worker process stops all three. See
        :mod:`bbverify.isolation` and the README's "Trust boundary" table.
    spec
        Safety specification used to log each state's margin in the trace; defaults
        to the DM checker's ``spec`` when it has one.
    deadline_clock
        What the controllers' deadlines measure: ``"wall"`` (default, real time) or
        ``"cpu"`` (the CPU time each call used, so that an offline study's decisions
        do not depend on the machine's load; in-process only, see
        :mod:`bbverify.isolation`). The DM's check has its own (``DecisionModule``).
    sandbox
        With ``isolation="process"``: run the worker under its seccomp filter
        (default; :class:`~bbverify.isolation.ProcessRunner`). ``False`` is for
        controllers that must write files.

    Examples
    --------
    >>> import numpy as np
    >>> from bbverify import (FunctionPlant, SafetySpec, SimulationChecker, AtRest,
    ...                       DecisionModule, CommandSequence)
    >>> plant = FunctionPlant(lambda x, u, w: x + u, state_dim=1, command_dim=1)
    >>> spec = SafetySpec({"below_one": lambda x: 1.0 - x[0]})
    >>> dm = DecisionModule(SimulationChecker(plant, spec, AtRest()), CommandSequence([[0.0]]))
    >>> bsa = BlackBoxSimplex(plant, ac=lambda x: np.array([0.3]),
    ...                       lbc=lambda x, z: [z, [0.0]], dm=dm)
    >>> trace = bsa.run(np.zeros(1), steps=5)
    >>> trace.sources
    ('advanced', 'advanced', 'advanced', 'stored', 'stored')
    >>> float(trace.states[-1][0]) <= 1.0
    True
    """

    def __init__(
        self,
        plant: Plant,
        ac: Callable[[FloatArray], Any],
        lbc: Callable[[FloatArray, FloatArray], Any],
        dm: DecisionModule,
        ac_deadline: float | None = None,
        lbc_deadline: float | None = None,
        isolation: str | None = None,
        spec: SafetySpec | None = None,
        deadline_clock: str = "wall",
        sandbox: bool = True,
    ) -> None:
        if not isinstance(plant, Plant):
            raise InvalidArgument(f"plant: expected a Plant, got {type(plant).__name__}")
        if not callable(ac) or not callable(lbc):
            raise InvalidArgument("ac, lbc: expected callables ac(x) and lbc(x, z)")
        if not isinstance(dm, DecisionModule):
            raise InvalidArgument(f"dm: expected a DecisionModule, got {type(dm).__name__}")
        if dm.stored.command_dim != plant.command_dim:
            raise DimensionMismatch(
                f"dm: stored commands have {dm.stored.command_dim} entries, the plant takes "
                f"{plant.command_dim}"
            )
        self.ac_deadline = None if ac_deadline is None else as_positive_float(ac_deadline, "ac_deadline")
        self.lbc_deadline = None if lbc_deadline is None else as_positive_float(lbc_deadline, "lbc_deadline")
        controllers: dict[str, Callable[..., Any]] = {"ac": ac, "lbc": lbc}
        check_clock(deadline_clock, "deadline_clock")
        if isolation is None:
            self._runner: InProcessRunner | ProcessRunner = InProcessRunner(controllers, clock=deadline_clock)
        elif isolation == "process":
            if deadline_clock != "wall":
                raise InvalidArgument("deadline_clock: a worker process's calls are capped on the wall "
                                      "clock; 'cpu' needs isolation=None")
            self._runner = ProcessRunner(controllers, sandbox=sandbox)
        else:
            raise InvalidArgument(f"isolation: expected None or 'process', got {isolation!r}")
        if spec is not None and not isinstance(spec, SafetySpec):
            raise InvalidArgument(f"spec: expected a SafetySpec or None, got {type(spec).__name__}")
        self.plant = plant
        self.dm = dm
        self.isolation = isolation
        self.spec = spec if spec is not None else getattr(dm.checker, "spec", None)

    def close(self) -> None:
        """Stop the controller worker process, if any."""
        self._runner.close()

    @property
    def abandoned_calls(self) -> dict[str, int]:
        """In-process: calls abandoned at their deadline still running, by controller.

        Empty with process isolation (a hung worker is killed, not abandoned).
        """
        if type(self._runner) is InProcessRunner:
            return self._runner.abandoned_calls
        return {}

    def __enter__(self) -> BlackBoxSimplex:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def step(self, x: FloatArray, w: FloatArray | None = None) -> StepRecord:
        """Run one step of the execution semantics from ``x`` with disturbance ``w``."""
        x = trusted_state(x, self.plant.state_dim)  # the loop's own copy
        m = self.plant.command_dim
        z: FloatArray | None = None
        proposal: CommandSequence | None = None
        decision: Decision | None = None
        lbc_time = 0.0

        # The controllers are untrusted: while they run, the DM refuses re-entrant calls.
        with self.dm.sealed():
            start = time.perf_counter()
            z, fault = call_converted(
                self._runner, "ac", (untrusted_copy(x),), self.ac_deadline,
                lambda value: read_command(value, m, "AC command"),
            )
            ac_time = time.perf_counter() - start
            if z is not None:
                start = time.perf_counter()
                proposal, fault = call_converted(
                    self._runner, "lbc", (untrusted_copy(x), untrusted_copy(z)), self.lbc_deadline,
                    lambda value: read_proposal(value, m, "LBC proposal"),
                )
                lbc_time = time.perf_counter() - start
                if proposal is not None:
                    proposal, fault = _starts_with(proposal, z)
        if proposal is not None:
            decision = self.dm.update(x, proposal)
        u = self.dm.step()
        source = SOURCE_ADVANCED if decision is not None and decision.accepted else SOURCE_STORED
        x_next = self.plant.step(x, u, w)
        return StepRecord(x, z, proposal, fault, decision, u, source, x_next, ac_time, lbc_time)

    def run(
        self,
        x0: FloatArray,
        steps: int,
        disturbance: Callable[[int, FloatArray], FloatArray | None] | None = None,
        progress: Callable[[int, StepRecord], None] | None = None,
    ) -> Trace:
        """Run ``steps`` steps from ``x0``.

        Parameters
        ----------
        x0
            Initial state, shape ``(n,)``.
        steps
            Number of steps (>= 0).
        disturbance
            ``disturbance(i, x_i) -> w_i`` (None: the zero disturbance).
        progress
            Called after every step with ``(i, record)``.
        """
        steps = as_index(steps, "steps")
        if disturbance is not None and not callable(disturbance):
            raise InvalidArgument(
                f"disturbance: expected a callable disturbance(i, x) or None, got "
                f"{type(disturbance).__name__}"
            )
        if progress is not None and not callable(progress):
            raise InvalidArgument(
                f"progress: expected a callable progress(i, record) or None, got "
                f"{type(progress).__name__}"
            )
        x = as_finite_array(x0, "x0", shape=(self.plant.state_dim,))
        records: list[StepRecord] = []
        for i in range(int(steps)):
            w = None if disturbance is None else disturbance(i, x)
            record = self.step(x, w)
            records.append(record)
            if progress is not None:
                progress(i, record)
            x = record.x_next
        return self._trace(x0=as_finite_array(x0, "x0"), records=records)

    def _margin(self, x: FloatArray) -> float:
        if self.spec is None:
            return float("nan")
        return self.spec.min_margin(x)[1]

    def _trace(self, x0: FloatArray, records: list[StepRecord]) -> Trace:
        return records_to_trace(x0, records, self.plant.state_dim, self.plant.command_dim, self._margin)


def records_to_trace(
    x0: FloatArray,
    records: list[StepRecord],
    state_dim: int,
    command_dim: int,
    margin: Callable[[FloatArray], float],
    meta: dict[str, Any] | None = None,
) -> Trace:
    """Assemble the :class:`~bbverify.trace.Trace` of a run from its step records.

    Shared by the runners (Black-Box Simplex, classical Simplex) so that their traces
    compare alike; ``margin(x)`` gives each state's safety margin.
    """
    states = np.empty((len(records) + 1, state_dim))
    states[0] = x0
    for i, r in enumerate(records):
        states[i + 1] = r.x_next
    nan_cmd = np.full(command_dim, np.nan)
    return Trace(
        states=states,
        commands=np.array([r.u for r in records]).reshape(-1, command_dim),
        ac_commands=np.array([nan_cmd if r.z is None else r.z for r in records]).reshape(-1, command_dim),
        sources=tuple(r.source for r in records),
        accepted=np.array([r.decision is not None and r.decision.accepted for r in records], dtype=bool),
        reasons=tuple(r.fault if r.decision is None else r.decision.reason for r in records),
        faults=tuple(r.fault for r in records),
        ac_time=np.array([r.ac_time for r in records]),
        lbc_time=np.array([r.lbc_time for r in records]),
        check_time=np.array([0.0 if r.decision is None else r.decision.check_time for r in records]),
        margins=np.array([margin(s) for s in states]),
        meta={} if meta is None else meta,
    )
