"""The decision module: check, store, step. It never generates commands."""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from bbverify import kernel
from bbverify._validation import as_finite_array, as_positive_float
from bbverify.checkers import Checker
from bbverify.errors import DimensionMismatch, InvalidArgument
from bbverify.isolation import run_with_deadline
from bbverify.sequence import CommandSequence
from bbverify.verdict import CheckResult, Verdict

__all__ = ["Config", "Decision", "DecisionModule", "decide"]

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class Config:
    """Settings of a decision.

    Attributes
    ----------
    deadline
        Seconds a check may take; a later answer is a rejection. ``None``: no cap.
    recheck
        Re-check every SAFE certificate in the kernel before accepting (default).
        Turn off only when the checker *is* the kernel's own check.
    """

    deadline: float | None = None
    recheck: bool = True

    def __post_init__(self) -> None:
        if self.deadline is not None:
            object.__setattr__(self, "deadline", as_positive_float(self.deadline, "deadline"))


@dataclass(frozen=True)
class Decision:
    """The outcome of one ``dm_update``.

    Attributes
    ----------
    accepted
        True iff the proposal replaced the stored sequence.
    verdict
        The checker's verdict (UNKNOWN when the check failed to answer).
    reason
        Why the proposal was accepted or rejected.
    check_time
        Wall-clock seconds of the check (and kernel re-check).
    result
        The checker's result, when it produced one.
    kernel_verdict
        The kernel's verdict on the certificate (None when not re-checked).
    """

    accepted: bool
    verdict: Verdict
    reason: str
    check_time: float
    result: CheckResult | None = None
    kernel_verdict: Verdict | None = None


def decide(
    checker: Checker,
    x: FloatArray,
    proposal: CommandSequence,
    config: Config = Config(),
    problem: kernel.Problem | None = None,
) -> Decision:
    """Decide whether to accept ``proposal`` at state ``x`` (a pure function).

    Parameters
    ----------
    checker
        Produces the verdict and certificate.
    x
        The current state, shape ``(n,)``.
    proposal
        The candidate sequence.
    config
        Deadline and re-check settings.
    problem
        The kernel problem used to re-check SAFE certificates; defaults to
        ``checker.problem`` when the checker has one.

    Returns
    -------
    Decision
        Accepted only when the checker said SAFE within the deadline and (with
        ``config.recheck``) the kernel re-derived SAFE from the certificate. Any
        exception, garbage result, timeout, UNSAFE or UNKNOWN is a rejection whose
        reason says which.
    """
    start = time.perf_counter()
    if problem is None:
        problem = getattr(checker, "problem", None)

    def reject(reason: str, verdict: Verdict = Verdict.UNKNOWN, result: CheckResult | None = None,
               kernel_verdict: Verdict | None = None) -> Decision:
        return Decision(False, verdict, reason, time.perf_counter() - start, result, kernel_verdict)

    status, value = run_with_deadline(lambda: checker.check(x, proposal), config.deadline, "bbverify-check")
    if status == "timeout":
        return reject(f"check exceeded its deadline of {config.deadline} s")
    if status == "error":
        return reject(f"check raised {type(value).__name__}: {value}")
    if not isinstance(value, CheckResult):
        return reject(f"check returned {type(value).__name__}, not a CheckResult")
    result = value
    if result.verdict is not Verdict.SAFE:
        return reject(f"{result.verdict.value}: {result.reason}", result.verdict, result)
    if config.deadline is not None and time.perf_counter() - start > config.deadline:
        return reject(f"check exceeded its deadline of {config.deadline} s", result.verdict, result)
    kernel_verdict: Verdict | None = None
    if config.recheck:
        if problem is None:
            return reject(
                "no kernel problem to re-check the certificate with (pass problem= or "
                "use Config(recheck=False) for a checker that is itself trusted)",
                result.verdict, result,
            )
        cert = result.certificate
        assert cert is not None  # guaranteed by CheckResult's own validation
        # The deadline covers the check and its re-check together.
        remaining = None if config.deadline is None else config.deadline - (time.perf_counter() - start)
        rechecked = run_with_deadline(
            lambda: kernel.check_proposal(cert, problem, x, proposal.commands), remaining, "bbverify-kernel"
        )
        if rechecked[0] != "ok" or not isinstance(rechecked[1], CheckResult):
            why = "timed out" if rechecked[0] == "timeout" else f"failed: {rechecked[1]!r}"
            return reject(f"kernel re-check {why}", result.verdict, result)
        kernel_verdict = rechecked[1].verdict
        if kernel_verdict is not Verdict.SAFE:
            return reject(
                f"kernel rejected the certificate: {rechecked[1].reason}",
                result.verdict, result, kernel_verdict,
            )
        if config.deadline is not None and time.perf_counter() - start > config.deadline:
            return reject(f"check exceeded its deadline of {config.deadline} s", result.verdict, result, kernel_verdict)
    return Decision(True, Verdict.SAFE, result.reason, time.perf_counter() - start, result, kernel_verdict)


class DecisionModule:
    """The Black-Box Simplex decision module: holds the stored command sequence.

    Parameters
    ----------
    checker
        Checks proposals (see :class:`~bbverify.checkers.Checker`).
    initial
        The initial stored sequence ``s0``; it must be permanently safe from the
        initial state (Theorem 1's hypothesis; check it with :meth:`verify_initial`).
    deadline
        Seconds a check may take (``None``: no cap).
    recheck
        Re-check SAFE certificates in the kernel before accepting (default True).
    problem
        Kernel problem for the re-check (default: ``checker.problem``).

    Notes
    -----
    ``update(x, t)`` is the paper's ``dm_update(x, s, t)``: the stored sequence
    becomes ``t`` only on an accepted decision; every failure leaves it unchanged.
    ``step()`` is ``dm_step``: it returns ``s[0]`` and keeps ``s[1:]`` (a length-1
    sequence repeats). Reverse switching is automatic: each proposal is judged on
    its own, whatever happened before.
    """

    def __init__(
        self,
        checker: Checker,
        initial: CommandSequence,
        deadline: float | None = None,
        *,
        recheck: bool = True,
        problem: kernel.Problem | None = None,
    ) -> None:
        if not hasattr(checker, "check"):
            raise InvalidArgument(
                f"checker: expected an object with check(x, proposal), got {type(checker).__name__}"
            )
        if not isinstance(initial, CommandSequence):
            raise InvalidArgument(
                f"initial: expected a CommandSequence, got {type(initial).__name__}"
            )
        self.checker = checker
        self.config = Config(deadline=deadline, recheck=recheck)
        self.problem = problem if problem is not None else getattr(checker, "problem", None)
        self._stored = initial
        self._command_dim = initial.command_dim

    @property
    def stored(self) -> CommandSequence:
        """The stored (last accepted) sequence."""
        return self._stored

    def verify_initial(self, x0: FloatArray) -> Decision:
        """Check the stored sequence itself from ``x0`` (without changing anything)."""
        return decide(self.checker, x0, self._stored, self.config, self.problem)

    def update(self, x: FloatArray, proposal: CommandSequence) -> Decision:
        """``dm_update``: accept ``proposal`` iff it is certified permanently safe from ``x``.

        Raises
        ------
        InvalidArgument, DimensionMismatch
            If ``x`` is not a finite vector or ``proposal`` is not a CommandSequence
            of the stored sequence's command size. (The architecture validates
            untrusted proposals before they get here.)
        """
        x = as_finite_array(x, "x", ndim=1)
        if self.problem is not None and x.shape != (self.problem.plant.state_dim,):
            raise DimensionMismatch(
                f"x: expected shape ({self.problem.plant.state_dim},), got {x.shape}"
            )
        if not isinstance(proposal, CommandSequence):
            raise InvalidArgument(
                f"proposal: expected a CommandSequence, got {type(proposal).__name__}"
            )
        if proposal.command_dim != self._command_dim:
            raise DimensionMismatch(
                f"proposal: commands have {proposal.command_dim} entries, expected "
                f"{self._command_dim}"
            )
        decision = decide(self.checker, x, proposal, self.config, self.problem)
        if decision.accepted:
            self._stored = proposal
        return decision

    def step(self) -> FloatArray:
        """``dm_step``: return the next command and advance the stored sequence."""
        u, self._stored = self._stored.step()
        return u
