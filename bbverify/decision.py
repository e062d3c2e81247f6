"""The decision module: check, store, step. It never generates commands."""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from bbverify import kernel
from bbverify._validation import as_index, as_positive_float
from bbverify.boundary import (
    trusted_result,
    trusted_sequence,
    trusted_state,
    untrusted_copy,
)
from bbverify.checkers import Checker
from bbverify.errors import DimensionMismatch, InvalidArgument
from bbverify.isolation import (
    MAX_ABANDONED,
    AbandonedCalls,
    check_clock,
    run_with_deadline,
)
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
    max_abandoned
        Checks abandoned at their deadline that may still be running (they cannot be
        stopped in-process); while that many are, no new check starts and every
        proposal is rejected.
    clock
        What the deadline measures: ``"wall"`` (default, real time) or ``"cpu"``, the
        CPU time the check and its re-check used, so that a decision does not depend
        on the machine's load (offline studies; :mod:`bbverify.isolation`).
    """

    deadline: float | None = None
    recheck: bool = True
    max_abandoned: int = MAX_ABANDONED
    clock: str = "wall"

    def __post_init__(self) -> None:
        if self.deadline is not None:
            object.__setattr__(self, "deadline", as_positive_float(self.deadline, "deadline"))
        object.__setattr__(self, "max_abandoned", as_index(self.max_abandoned, "max_abandoned", minimum=1))
        check_clock(self.clock)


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
    kernel_reason
        The kernel's reason for that verdict: what the acceptance rests on (for
        example which terminal theorem or assumption); None when not re-checked.
    """

    accepted: bool
    verdict: Verdict
    reason: str
    check_time: float
    result: CheckResult | None = None
    kernel_verdict: Verdict | None = None
    kernel_reason: str | None = None


def decide(
    checker: Checker,
    x: FloatArray,
    proposal: CommandSequence,
    config: Config = Config(),
    problem: kernel.Problem | None = None,
    *,
    abandoned: AbandonedCalls | None = None,
) -> Decision:
    """Decide whether to accept ``proposal`` at state ``x`` (a pure function).

    Parameters
    ----------
    checker
        Produces the verdict and certificate (untrusted unless it is the kernel).
    x
        The current state, shape ``(n,)``.
    proposal
        The candidate sequence.
    config
        Deadline and re-check settings.
    problem
        The kernel problem used to re-check SAFE certificates; defaults to
        ``checker.problem`` when the checker has one.
    abandoned
        Counts the checks abandoned at their deadline that are still running; while
        ``config.max_abandoned`` of them are, the check is not started (a rejection).

    Returns
    -------
    Decision
        Accepted only when the checker said SAFE within the deadline and (with
        ``config.recheck``) the kernel re-derived SAFE from the certificate. Any
        exception, garbage result, timeout, UNSAFE or UNKNOWN is a rejection whose
        reason says which.

    Notes
    -----
    Trust boundary (:mod:`bbverify.boundary`): the decision keeps its own copies of
    ``x`` and of the proposal; the checker gets other copies (what it does to them
    changes nothing here). Its result is canonicalised inside the deadline-capped call
    (exact types, fields read once). The kernel compares the certificate's subject
    with the decision's own copies and re-derives the canonical certificate.
    """
    start = time.perf_counter()
    if problem is None:
        problem = getattr(checker, "problem", None)
    return _decide_trusted(
        checker, trusted_state(x), trusted_sequence(proposal, name="proposal"), config, problem,
        abandoned, start,
    )


def _decide_trusted(
    checker: Checker,
    x: FloatArray,
    proposal: CommandSequence,
    config: Config,
    problem: kernel.Problem | None,
    abandoned: AbandonedCalls | None,
    start: float,
) -> Decision:
    """:func:`decide` on the DM's own trusted copies (from :mod:`bbverify.boundary`)."""
    x_checker = untrusted_copy(x)
    proposal_checker = trusted_sequence(proposal, name="proposal")

    def reject(reason: str, verdict: Verdict = Verdict.UNKNOWN, result: CheckResult | None = None,
               kernel_verdict: Verdict | None = None) -> Decision:
        return Decision(False, verdict, reason, time.perf_counter() - start, result, kernel_verdict)

    def run_check() -> tuple[CheckResult | None, str]:
        value = checker.check(x_checker, proposal_checker)
        try:
            return trusted_result(value), ""
        except Exception as exc:
            return None, str(exc)

    # Seconds used so far on the deadline's clock: wall time since `start`, or the
    # CPU time of the check (and re-check) calls.
    spent: list[float] = []

    def elapsed() -> float:
        return time.perf_counter() - start if config.clock == "wall" else sum(spent)

    status, value = run_with_deadline(
        run_check, config.deadline, "bbverify-check",
        abandoned=abandoned, max_abandoned=config.max_abandoned, clock=config.clock, used=spent,
    )
    if status == "timeout":
        return reject(f"check exceeded its deadline of {config.deadline} s")
    if status == "absent":
        return reject(
            f"check not run: {value} abandoned checks still running past their deadline "
            f"(cap {config.max_abandoned})"
        )
    if status == "error":
        return reject(f"check raised {type(value).__name__}: {value}")
    result, why = value
    if result is None:
        return reject(f"check returned a malformed result, not a CheckResult: {why}")
    if result.verdict is not Verdict.SAFE:
        return reject(f"{result.verdict.value}: {result.reason}", result.verdict, result)
    if config.deadline is not None and elapsed() > config.deadline:
        return reject(f"check exceeded its deadline of {config.deadline} s", result.verdict, result)
    kernel_verdict: Verdict | None = None
    kernel_reason: str | None = None
    if config.recheck:
        if problem is None:
            return reject(
                "no kernel problem to re-check the certificate with (pass problem= or "
                "use Config(recheck=False) for a checker that is itself trusted)",
                result.verdict, result,
            )
        cert = result.certificate
        if cert is None:  # pragma: no cover - CheckResult's own validation forbids it
            return reject("a SAFE result without a certificate", result.verdict, result)
        kernel_problem = problem
        # The deadline covers the check and its re-check together.
        remaining = None if config.deadline is None else config.deadline - elapsed()
        rechecked = run_with_deadline(
            lambda: kernel.check_proposal(cert, kernel_problem, x, proposal.commands), remaining,
            "bbverify-kernel", abandoned=abandoned, max_abandoned=config.max_abandoned,
            clock=config.clock, used=spent,
        )
        if rechecked[0] != "ok" or not isinstance(rechecked[1], CheckResult):
            why = "timed out" if rechecked[0] == "timeout" else f"failed: {rechecked[1]!r}"
            return reject(f"kernel re-check {why}", result.verdict, result)
        kernel_verdict, kernel_reason = rechecked[1].verdict, rechecked[1].reason
        if kernel_verdict is not Verdict.SAFE:
            return reject(
                f"kernel rejected the certificate: {rechecked[1].reason}",
                result.verdict, result, kernel_verdict,
            )
        if config.deadline is not None and elapsed() > config.deadline:
            return reject(f"check exceeded its deadline of {config.deadline} s", result.verdict, result, kernel_verdict)
    return Decision(True, Verdict.SAFE, result.reason, time.perf_counter() - start, result, kernel_verdict,
                    kernel_reason)


class _Seal:
    """The context manager of :meth:`DecisionModule.sealed` (nestable: a count)."""

    __slots__ = ("_dm",)

    def __init__(self, dm: DecisionModule) -> None:
        self._dm = dm

    def __enter__(self) -> None:
        self._dm._sealed += 1

    def __exit__(self, *exc: object) -> None:
        self._dm._sealed -= 1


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
    deadline_clock
        What ``deadline`` measures: ``"wall"`` (default) or ``"cpu"`` (see :class:`Config`).

    Notes
    -----
    ``update(x, t)`` is the paper's ``dm_update(x, s, t)``: the stored sequence
    becomes ``t`` only on an accepted decision; every failure leaves it unchanged.
    ``step()`` is ``dm_step``: it returns ``s[0]`` and keeps ``s[1:]`` (a length-1
    sequence repeats). Reverse switching is automatic: each proposal is judged on
    its own, whatever happened before.

    The stored sequence is only ever a trusted copy (:mod:`bbverify.boundary`): an
    exact ``CommandSequence`` owning an array that no caller or controller holds, so
    :meth:`step` runs library code only, and keeping a reference to a proposal (or
    to ``initial``) and changing it afterwards changes nothing here.
    """

    def __init__(
        self,
        checker: Checker,
        initial: CommandSequence,
        deadline: float | None = None,
        *,
        recheck: bool = True,
        problem: kernel.Problem | None = None,
        deadline_clock: str = "wall",
    ) -> None:
        if not hasattr(checker, "check"):
            raise InvalidArgument(
                f"checker: expected an object with check(x, proposal), got {type(checker).__name__}"
            )
        if not issubclass(type(initial), CommandSequence):
            raise InvalidArgument(
                f"initial: expected a CommandSequence, got {type(initial).__name__}"
            )
        self.checker = checker
        self.config = Config(deadline=deadline, recheck=recheck, clock=deadline_clock)
        self.problem = problem if problem is not None else getattr(checker, "problem", None)
        self._stored = trusted_sequence(initial, name="initial")
        self._command_dim = self._stored.command_dim
        self._abandoned = AbandonedCalls()
        self._sealed = 0
        self._seal = _Seal(self)

    @property
    def stored(self) -> CommandSequence:
        """A copy of the stored (last accepted) sequence, an exact ``CommandSequence``.

        A copy, because the stored array owns its data: whoever held it could set
        ``flags.writeable = True`` and rewrite the commands the DM actuates next.
        """
        return trusted_sequence(self._stored, name="stored")

    def sealed(self) -> _Seal:
        """While the body runs (untrusted code: the loop's controllers, the checker),
        :meth:`update`, :meth:`step` and :meth:`verify_initial` refuse to run.

        A controller or checker that calls back into the DM (a re-entrant ``step``
        that skips stored commands without the plant moving, an ``update`` from a state
        it made up) gets :class:`~bbverify.errors.InvalidArgument`, which is its fault;
        the stored sequence is unchanged. In-process this covers every thread while the
        body runs; a call abandoned at its deadline that keeps running afterwards
        shares the DM's memory like any in-process code (``isolation="process"``
        keeps controllers out of it).
        """
        return self._seal

    def _refuse_reentry(self, what: str) -> None:
        if self._sealed:
            raise InvalidArgument(
                f"DecisionModule.{what}: called while untrusted code (a controller or the "
                "checker) runs; a re-entrant call is refused"
            )

    @property
    def abandoned_checks(self) -> int:
        """Checks abandoned at their deadline that are still running."""
        return self._abandoned.running

    def verify_initial(self, x0: FloatArray) -> Decision:
        """Check the stored sequence itself from ``x0`` (without changing anything)."""
        self._refuse_reentry("verify_initial")
        with self.sealed():
            return decide(self.checker, x0, self._stored, self.config, self.problem, abandoned=self._abandoned)

    def update(self, x: FloatArray, proposal: CommandSequence) -> Decision:
        """``dm_update``: accept ``proposal`` iff it is certified permanently safe from ``x``.

        Only a trusted copy of ``proposal`` is checked and stored
        (:func:`bbverify.boundary.trusted_sequence`, which reads its commands through
        ``CommandSequence``'s own slot and runs none of the object's methods).

        Raises
        ------
        InvalidArgument, DimensionMismatch
            If ``x`` is not a finite vector or ``proposal`` is not a well-formed
            CommandSequence of the stored sequence's command size; or (InvalidArgument)
            when called while untrusted code runs under :meth:`sealed` (re-entry). (The architecture
            converts untrusted proposals in the boundary before they get here.)
        """
        self._refuse_reentry("update")
        start = time.perf_counter()
        x = trusted_state(x)
        if self.problem is not None and x.shape != (self.problem.plant.state_dim,):
            raise DimensionMismatch(
                f"x: expected shape ({self.problem.plant.state_dim},), got {x.shape}"
            )
        if not issubclass(type(proposal), CommandSequence):
            raise InvalidArgument(
                f"proposal: expected a CommandSequence, got {type(proposal).__name__}"
            )
        trusted = trusted_sequence(proposal, name="proposal")
        if trusted.command_dim != self._command_dim:
            raise DimensionMismatch(
                f"proposal: commands have {trusted.command_dim} entries, expected "
                f"{self._command_dim}"
            )
        with self.sealed():  # the checker is untrusted
            decision = _decide_trusted(self.checker, x, trusted, self.config, self.problem, self._abandoned, start)
        if decision.accepted:
            self._stored = trusted
        return decision

    def step(self) -> FloatArray:
        """``dm_step``: return the next command (a fresh copy) and advance the stored sequence."""
        self._refuse_reentry("step")
        u, self._stored = self._stored.step()
        return untrusted_copy(u)
