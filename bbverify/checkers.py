"""Checkers: untrusted producers of verdicts and certificates.

A checker answers "is the proposal permanently safe from x?" with a
:class:`~bbverify.verdict.CheckResult`. A SAFE result carries a certificate that the
kernel re-checks before the decision module accepts (see
:class:`~bbverify.decision.DecisionModule`), so a wrong checker can cost
transparency, never safety.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray

from bbverify._validation import as_finite_array, as_positive_float
from bbverify.certificates import (
    AtRestCertificate,
    InvariantCertificate,
    RolloutCertificate,
    TerminalCertificate,
)
from bbverify.errors import DimensionMismatch, InvalidArgument
from bbverify.kernel import Invariant, Problem
from bbverify.plant import Plant, SafetySpec
from bbverify.sequence import CommandSequence
from bbverify.verdict import CheckResult, Counterexample

__all__ = [
    "AtRest",
    "Checker",
    "InsideInvariant",
    "SimulationChecker",
    "TerminalCondition",
]

FloatArray = NDArray[np.float64]


@runtime_checkable
class Checker(Protocol):
    """Anything with ``check(x, proposal) -> CheckResult``.

    A checker may also expose ``problem`` (a :class:`~bbverify.kernel.Problem`), which
    the decision module then uses to re-check SAFE certificates in the kernel.
    """

    def check(self, x: FloatArray, proposal: CommandSequence) -> CheckResult:
        """Decide whether ``proposal`` is permanently safe from ``x``."""
        ...


class TerminalCondition(Protocol):
    """Producer of terminal evidence for a final state and the repeated last command."""

    name: str

    def certify(
        self, problem: Problem, x: FloatArray, u: FloatArray
    ) -> TerminalCertificate | str:
        """Return a certificate, or a string saying why none could be built."""
        ...


class AtRest:
    """Terminal condition: the final state is a fixed point under the last command."""

    name = "at_rest"

    def certify(self, problem: Problem, x: FloatArray, u: FloatArray) -> TerminalCertificate | str:
        """Certify when ``f(x, u) == x`` bit for bit."""
        if np.array_equal(problem.plant.step(x, u), x):
            return AtRestCertificate(state=x, command=u)
        return "final state is not at rest under the last command"


class InsideInvariant:
    """Terminal condition: the final state lies in a user invariant.

    Parameters
    ----------
    name
        The invariant's name in the problem's ``invariants``.
    """

    def __init__(self, name: str) -> None:
        if not isinstance(name, str):
            raise InvalidArgument(f"name: expected an invariant's name (str), got {type(name).__name__}")
        self.name = name

    def certify(self, problem: Problem, x: FloatArray, u: FloatArray) -> TerminalCertificate | str:
        """Certify when the invariant's membership test accepts ``x``."""
        inv = problem.invariants.get(self.name)
        if inv is None:
            return f"no invariant named {self.name!r} in the problem"
        if inv.contains(x):
            return InvariantCertificate(state=x, command=u, invariant=self.name)
        return f"final state is outside invariant {self.name!r}"


class SimulationChecker:
    """Rollout checker for deterministic plants.

    Parameters
    ----------
    plant
        The deterministic plant model (``disturbance_dim == 0``).
    admissible
        The safety specification (a :class:`~bbverify.plant.SafetySpec`, or a mapping
        of constraint names to margin functions).
    terminal
        The terminal condition for the final state and the repeated last command.
    tolerance
        Every margin must be ``>= tolerance`` (default 0).
    invariants
        Named user invariants, for :class:`InsideInvariant`.
    command_spec
        Admissible commands (margins over one command ``(m,)``), checked for every
        command of the sequence; ``None`` admits every finite command.
    extra
        Case-specific trusted parameters for the kernel's registered checks (e.g. an
        agent layout read by a terminal certificate's check); see
        :class:`~bbverify.kernel.Problem`.

    Notes
    -----
    The sequence ``s`` of length k is applied from ``x``: states ``x_0 = x``,
    ``x_{i+1} = f(x_i, s[i])`` for ``i < k``. Every state ``x_0 .. x_k`` must be
    admissible, and the terminal condition must certify ``(x_k, s[k-1])``, which
    covers the last command repeated forever. The first violated state is returned
    as an UNSAFE counterexample; a final state the terminal condition cannot certify
    gives UNKNOWN (no violation was replayed, but "forever" is not shown).

    Examples
    --------
    >>> import numpy as np
    >>> from bbverify import FunctionPlant, SafetySpec, CommandSequence
    >>> plant = FunctionPlant(lambda x, u, w: x + u, state_dim=1, command_dim=1)
    >>> spec = SafetySpec({"below_one": lambda x: 1.0 - x[0]})
    >>> checker = SimulationChecker(plant, spec, AtRest())
    >>> checker.check(np.zeros(1), CommandSequence([[0.5], [0.0]])).verdict.name
    'SAFE'
    >>> checker.check(np.zeros(1), CommandSequence([[0.5], [0.6], [0.0]])).verdict.name
    'UNSAFE'
    """

    def __init__(
        self,
        plant: Plant,
        admissible: SafetySpec | Mapping[str, object],
        terminal: TerminalCondition,
        *,
        tolerance: float = 0.0,
        invariants: Mapping[str, Invariant] | None = None,
        command_spec: SafetySpec | None = None,
        extra: Mapping[str, Any] | None = None,
    ) -> None:
        if not isinstance(plant, Plant):
            raise InvalidArgument(
                f"plant: expected a Plant (state_dim, command_dim, disturbance_dim, step), "
                f"got {type(plant).__name__}"
            )
        if plant.disturbance_dim != 0:
            raise InvalidArgument(
                "plant: SimulationChecker needs a deterministic plant (disturbance_dim 0); "
                "use a reachability checker for plants with disturbances"
            )
        if not isinstance(admissible, SafetySpec | Mapping):
            raise InvalidArgument(
                f"admissible: expected a SafetySpec or a mapping name -> margin function, got "
                f"{type(admissible).__name__}"
            )
        spec = admissible if isinstance(admissible, SafetySpec) else SafetySpec(dict(admissible))  # type: ignore[arg-type]
        if not hasattr(terminal, "certify"):
            raise InvalidArgument(
                f"terminal: expected a TerminalCondition with certify(), got {type(terminal).__name__}"
            )
        tolerance = as_positive_float(tolerance, "tolerance", allow_zero=True)
        self.terminal = terminal
        if command_spec is not None and not isinstance(command_spec, SafetySpec):
            raise InvalidArgument(
                f"command_spec: expected a SafetySpec or None, got {type(command_spec).__name__}"
            )
        if extra is not None and not isinstance(extra, Mapping):
            raise InvalidArgument(f"extra: expected a mapping or None, got {type(extra).__name__}")
        self.problem = Problem(
            plant, spec, dict(invariants or {}), float(tolerance), dict(extra or {}),
            command_spec=command_spec,
        )

    @property
    def spec(self) -> SafetySpec:
        """The safety specification."""
        return self.problem.spec

    def check(self, x: FloatArray, proposal: CommandSequence) -> CheckResult:
        """Roll ``proposal`` out from ``x`` and certify it, or return the first violation."""
        problem = self.problem
        x = as_finite_array(x, "x", shape=(problem.plant.state_dim,))
        if not isinstance(proposal, CommandSequence):
            raise InvalidArgument(
                f"proposal: expected a CommandSequence, got {type(proposal).__name__}"
            )
        if proposal.command_dim != problem.plant.command_dim:
            raise DimensionMismatch(
                f"proposal: commands have {proposal.command_dim} entries, the plant takes "
                f"{problem.plant.command_dim}"
            )
        commands = proposal.commands
        if problem.command_spec is not None:
            for i, u in enumerate(commands):
                name, margin = problem.command_spec.min_margin(u)
                if not margin >= problem.tolerance:
                    return CheckResult.unsafe(
                        Counterexample(i, f"command:{name}", margin, np.array(x)),
                        f"command {i} violates {name!r} (margin {margin:.6g})",
                    )
        margins = np.empty(len(proposal) + 1)
        state = x
        for i in range(len(proposal) + 1):
            name, margin = problem.spec.min_margin(state)
            margins[i] = margin
            if not margin >= problem.tolerance:
                return CheckResult.unsafe(Counterexample(i, name, margin, np.array(state)))
            if i < len(proposal):
                state = problem.plant.step(state, commands[i])
        evidence = self.terminal.certify(problem, state, commands[-1])
        if isinstance(evidence, str):
            # Failing to certify "forever" is not a replayed violation: UNKNOWN.
            return CheckResult.unknown(
                f"terminal condition {self.terminal.name!r} not certified at step "
                f"{len(proposal)}: {evidence}"
            )
        cert = RolloutCertificate(
            x0=x, commands=commands, margins=margins, terminal=evidence,
            tolerance=problem.tolerance,
        )
        return CheckResult.safe(cert, float(margins.min()))
