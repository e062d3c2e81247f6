"""Kernel checks for rollout certificates and the built-in terminal certificates."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from bbverify.certificates import (
    AtRestCertificate,
    InvariantCertificate,
    RolloutCertificate,
    TerminalCertificate,
)
from bbverify.errors import MalformedCertificate
from bbverify.kernel import Problem, check, register
from bbverify.kernel._guard import guarded, identical
from bbverify.verdict import CheckResult, Counterexample, Verdict

FloatArray = NDArray[np.float64]


def _vector(value: object, name: str, length: int) -> FloatArray:
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise MalformedCertificate(
            f"certificate: {name} must be a finite array of shape ({length},), got "
            f"{type(value).__name__}"
        ) from None
    if arr.shape != (length,) or not np.all(np.isfinite(arr)):
        raise MalformedCertificate(
            f"certificate: {name} must be a finite array of shape ({length},), got "
            f"shape {arr.shape}"
        )
    return arr


def _admissible(problem: Problem, x: FloatArray, step: int) -> CheckResult | None:
    """None when ``x`` clears every margin, else the UNSAFE result."""
    name, margin = problem.spec.min_margin(x)
    if margin >= problem.tolerance:
        return None
    return CheckResult.unsafe(Counterexample(step, name, margin, x.copy()))


@register(RolloutCertificate)
@guarded
def check_rollout(cert: RolloutCertificate, problem: Problem) -> CheckResult:
    """Re-simulate the sequence, re-check every state and the terminal evidence."""
    n, m = problem.plant.state_dim, problem.plant.command_dim
    x = _vector(cert.x0, "x0", n)
    try:
        commands = np.asarray(cert.commands, dtype=np.float64)
        tolerance = float(cert.tolerance)
    except (TypeError, ValueError):
        raise MalformedCertificate(
            "certificate: commands must be a numeric array (k, m) and tolerance a number, got "
            f"{type(cert.commands).__name__} and {type(cert.tolerance).__name__}"
        ) from None
    if commands.ndim != 2 or commands.shape[1] != m or commands.shape[0] < 1:
        raise MalformedCertificate(
            f"certificate: commands must have shape (k >= 1, {m}), got {commands.shape}"
        )
    if not np.all(np.isfinite(commands)):
        raise MalformedCertificate("certificate: commands hold NaN or inf")
    if not tolerance >= problem.tolerance:
        return CheckResult.unknown(
            f"kernel: certificate tolerance {cert.tolerance} is below the problem's "
            f"{problem.tolerance}"
        )
    if problem.command_spec is not None:
        for i, u in enumerate(commands):
            name, margin = problem.command_spec.min_margin(u)
            if not margin >= problem.tolerance:
                return CheckResult.unsafe(Counterexample(i, f"command:{name}", margin, x.copy()))
    margins = np.empty(commands.shape[0] + 1)
    for i in range(commands.shape[0] + 1):
        _, margins[i] = problem.spec.min_margin(x)
        failure = _admissible(problem, x, i)
        if failure is not None:
            return failure
        if i < commands.shape[0]:
            x = problem.plant.step(x, commands[i])
    terminal = cert.terminal
    if not isinstance(terminal, TerminalCertificate):
        raise MalformedCertificate("certificate: terminal must be a TerminalCertificate")
    if not identical(_vector(terminal.state, "terminal.state", n), x):
        return CheckResult.unknown(
            "kernel: terminal certificate is about a different state than the re-simulated final state"
        )
    if not identical(_vector(terminal.command, "terminal.command", m), commands[-1]):
        return CheckResult.unknown(
            "kernel: terminal certificate is about a different command than the sequence's last"
        )
    result = check(terminal, problem)
    if result.verdict is not Verdict.SAFE:
        return result
    return CheckResult.safe(cert, float(min(margins.min(), result.min_margin)),
                            f"kernel: rollout re-simulated; terminal: {result.reason}")


@register(AtRestCertificate)
@guarded
def check_at_rest(cert: AtRestCertificate, problem: Problem) -> CheckResult:
    """The state must be admissible and an exact fixed point of the plant."""
    if problem.plant.disturbance_dim != 0:
        return CheckResult.unknown(
            "kernel: an at-rest certificate is sound only for a deterministic plant"
        )
    x = _vector(cert.state, "state", problem.plant.state_dim)
    u = _vector(cert.command, "command", problem.plant.command_dim)
    failure = _admissible(problem, x, 0)
    if failure is not None:
        return failure
    margin = problem.spec.min_margin(x)[1]
    x_next = problem.plant.step(x, u)
    if np.array_equal(x_next, x) and not identical(x_next, x):
        # The same values with other signs of zero (-0.0 + 0.0 is 0.0): the first step
        # settles them, and the settled state must be the fixed point, bit for bit.
        failure = _admissible(problem, x_next, 1)
        if failure is not None:
            return failure
        margin = min(margin, problem.spec.min_margin(x_next)[1])
        x, x_next = x_next, problem.plant.step(x_next, u)
        if np.array_equal(x_next, x) and not identical(x_next, x):
            return CheckResult.unknown("kernel: the plant keeps flipping the sign of a zero")
    if not identical(x_next, x):
        gap = float(np.max(np.abs(x_next - x)))
        return CheckResult.unsafe(
            Counterexample(1, "at_rest", -gap, x_next),
            f"kernel: state is not a fixed point of the plant (moves by {gap:.3g})",
        )
    return CheckResult.safe(cert, margin, "kernel: at rest")


@register(InvariantCertificate)
@guarded
def check_invariant(cert: InvariantCertificate, problem: Problem) -> CheckResult:
    """The state must be admissible and inside the named user invariant."""
    inv = problem.invariants.get(cert.invariant)
    if inv is None:
        return CheckResult.unknown(
            f"kernel: the problem has no invariant named {cert.invariant!r}"
        )
    x = _vector(cert.state, "state", problem.plant.state_dim)
    failure = _admissible(problem, x, 0)
    if failure is not None:
        return failure
    if not bool(inv.contains(x)):
        return CheckResult.unsafe(
            Counterexample(0, f"invariant:{cert.invariant}", -np.inf, x.copy()),
            f"kernel: final state is outside invariant {cert.invariant!r}",
        )
    return CheckResult.safe(
        cert, problem.spec.min_margin(x)[1],
        f"kernel: inside invariant {cert.invariant!r} (assumption: {inv.assumption})",
    )
