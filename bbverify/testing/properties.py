"""The theorems as executable properties of one run (THM-1, THM-2).

Call these from a hypothesis test with adversarial controllers drawn from
:mod:`bbverify.testing.strategies`; they raise :class:`TheoremViolation` (an
``AssertionError``) naming the step and the clause that failed.

* :func:`assert_safe_execution` (Theorem 1, ``proofs/THM-1.md``): every state of
  the run is admissible; optionally, every accepted proposal carries a SAFE
  verdict that the kernel re-derives, and the stored sequence is permanently
  safe from the current state after every step (by an oracle you supply, e.g.
  :meth:`bbverify.testing.finite.FiniteSystem.is_permanently_safe`).
* :func:`assert_transparent_execution` (Theorem 2, ``proofs/THM-2.md``): the AC's
  command actuates at every step.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np
from numpy.typing import NDArray

from bbverify import kernel
from bbverify.architecture import BlackBoxSimplex, StepRecord
from bbverify.errors import InvalidArgument
from bbverify.plant import SafetySpec
from bbverify.sequence import CommandSequence
from bbverify.verdict import Verdict

__all__ = ["TheoremViolation", "assert_safe_execution", "assert_transparent_execution"]

FloatArray = NDArray[np.float64]
Oracle = Callable[[FloatArray, CommandSequence], bool]

INADMISSIBLE = "inadmissible state"
UNCERTIFIED = "accepted without a kernel-checked SAFE certificate"
STORED_UNSAFE = "stored sequence not permanently safe"
NOT_TRANSPARENT = "AC command did not actuate"


class TheoremViolation(AssertionError):
    """A run broke a theorem's conclusion.

    Attributes
    ----------
    clause
        Which part failed (one of the module's clause constants).
    step
        The step index (states are indexed like ``Trace.states``).
    records
        The step records up to and including the failure.
    """

    def __init__(self, clause: str, step: int, detail: str, records: Sequence[StepRecord]) -> None:
        super().__init__(f"{clause} at step {step}: {detail}")
        self.clause = clause
        self.step = step
        self.records = tuple(records)


def _run(bsa: BlackBoxSimplex, x0: FloatArray, steps: int,
         disturbances: Sequence[FloatArray | None] | None,
         each: Callable[[int, StepRecord, list[StepRecord]], None]) -> list[StepRecord]:
    if not isinstance(bsa, BlackBoxSimplex):
        raise InvalidArgument(f"bsa: expected a BlackBoxSimplex, got {type(bsa).__name__}")
    if int(steps) != steps or steps < 0:
        raise InvalidArgument(f"steps: expected an integer >= 0, got {steps!r}")
    if disturbances is not None and len(disturbances) < steps:
        raise InvalidArgument(
            f"disturbances: expected at least {steps} entries, got {len(disturbances)}"
        )
    records: list[StepRecord] = []
    x = np.asarray(x0, dtype=np.float64)
    for i in range(int(steps)):
        w = None if disturbances is None else disturbances[i]
        record = bsa.step(x, w)
        records.append(record)
        each(i, record, records)
        x = record.x_next
    return records


def assert_safe_execution(
    bsa: BlackBoxSimplex,
    x0: FloatArray,
    steps: int,
    *,
    disturbances: Sequence[FloatArray | None] | None = None,
    spec: SafetySpec | None = None,
    problem: kernel.Problem | None = None,
    oracle: Oracle | None = None,
) -> list[StepRecord]:
    """Run ``bsa`` from ``x0`` and check Theorem 1's conclusion at every step.

    Parameters
    ----------
    bsa
        The system under test (its DM holds ``s0``, permanently safe from ``x0``).
    x0
        Initial state.
    steps
        Number of steps.
    disturbances
        ``w_i`` per step (None: zero disturbance).
    spec
        Admissible states; default ``bsa.spec``. Evaluated here, independently of
        the decision module.
    problem
        When given, every accepted proposal's certificate is re-checked in the
        kernel against this problem, for this state and this proposal, and must
        come out SAFE (the decision module's own verdicts are not trusted).
    oracle
        When given, ``oracle(x_{i+1}, dm.stored)`` must hold after every step:
        the stored sequence is permanently safe from the current state (the
        invariant in the proof of Theorem 1).

    Returns
    -------
    list of StepRecord
        The run.

    Raises
    ------
    TheoremViolation
        On the first failed clause.
    """
    if not isinstance(bsa, BlackBoxSimplex):
        raise InvalidArgument(f"bsa: expected a BlackBoxSimplex, got {type(bsa).__name__}")
    check_spec = spec if spec is not None else bsa.spec
    if not isinstance(check_spec, SafetySpec):
        raise InvalidArgument("spec: expected a SafetySpec (bsa has none to default to)")

    def admissible(x: FloatArray, i: int, records: list[StepRecord]) -> None:
        name, margin = check_spec.min_margin(x)
        if not margin >= 0:
            raise TheoremViolation(INADMISSIBLE, i, f"constraint {name!r} margin {margin:.6g}, "
                                   f"state {np.asarray(x).tolist()}", records)

    admissible(np.asarray(x0, dtype=np.float64), 0, [])

    def each(i: int, record: StepRecord, records: list[StepRecord]) -> None:
        decision = record.decision
        if decision is not None and decision.accepted:
            if decision.verdict is not Verdict.SAFE:
                raise TheoremViolation(UNCERTIFIED, i, f"verdict {decision.verdict}", records)
            if problem is not None:
                cert = None if decision.result is None else decision.result.certificate
                proposal = record.proposal
                if cert is None or proposal is None:
                    raise TheoremViolation(UNCERTIFIED, i, "no certificate", records)
                again = kernel.check_proposal(cert, problem, record.x, proposal.commands)
                if again.verdict is not Verdict.SAFE:
                    raise TheoremViolation(UNCERTIFIED, i, f"kernel says {again.reason}", records)
        admissible(record.x_next, i + 1, records)
        if oracle is not None and not oracle(record.x_next, bsa.dm.stored):
            raise TheoremViolation(STORED_UNSAFE, i + 1, f"stored {bsa.dm.stored.commands.tolist()} "
                                   f"from {np.asarray(record.x_next).tolist()}", records)

    return _run(bsa, x0, steps, disturbances, each)


def assert_transparent_execution(
    bsa: BlackBoxSimplex,
    x0: FloatArray,
    steps: int,
    *,
    disturbances: Sequence[FloatArray | None] | None = None,
) -> list[StepRecord]:
    """Run ``bsa`` and check Theorem 2's conclusion: ``u_i == z_i`` at every step.

    Raises
    ------
    TheoremViolation
        At the first step where the AC faulted, its proposal was rejected, or the
        actuated command differs from the AC's.
    """

    def each(i: int, record: StepRecord, records: list[StepRecord]) -> None:
        z = record.z
        if z is None or record.source != "advanced" or not np.array_equal(record.u, z):
            why = record.fault or (record.decision.reason if record.decision else "")
            raise TheoremViolation(NOT_TRANSPARENT, i, f"z={None if z is None else z.tolist()}, "
                                   f"u={record.u.tolist()}, reason: {why}", records)

    return _run(bsa, x0, steps, disturbances, each)
