"""Deliberately incorrect decision-module parts: the tests must catch them.

A safety test that cannot fail proves nothing. These mutants break exactly one
hypothesis of Theorem 1 (``proofs/THM-1.md``), "the decision module is correct",
in ways real implementations get wrong; the property tests and the bounded
checks in ``proofs/`` must find a violation with each of them.

Never use them to run a real system.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from bbverify.certificates import AtRestCertificate, RolloutCertificate
from bbverify.decision import DecisionModule
from bbverify.errors import InvalidArgument
from bbverify.plant import Plant, SafetySpec
from bbverify.sequence import CommandSequence
from bbverify.verdict import CheckResult, Counterexample

__all__ = ["HorizonOnlyChecker", "horizon_only_dm", "unchecked_dm"]

FloatArray = NDArray[np.float64]


class HorizonOnlyChecker:
    """INCORRECT: checks the rollout's states but forgets "then the last command forever".

    Parameters
    ----------
    plant, spec
        The (nominal, zero-disturbance) model and the admissible states.

    Notes
    -----
    It answers SAFE whenever the states ``x_0 .. x_k`` of the nominal rollout are
    admissible, with a certificate whose terminal part is a false at-rest claim.
    The kernel would reject that claim; a decision module without the kernel
    re-check (:func:`horizon_only_dm`) accepts unsafe proposals.
    """

    def __init__(self, plant: Plant, spec: SafetySpec) -> None:
        if not isinstance(spec, SafetySpec):
            raise InvalidArgument(f"spec: expected a SafetySpec, got {type(spec).__name__}")
        self.plant = plant
        self.spec = spec

    def __repr__(self) -> str:
        return "HorizonOnlyChecker()"

    def check(self, x: FloatArray, proposal: CommandSequence) -> CheckResult:
        """SAFE iff the finite rollout stays admissible (unsound)."""
        state = np.asarray(x, dtype=np.float64)
        margins = []
        for i in range(len(proposal) + 1):
            name, margin = self.spec.min_margin(state)
            margins.append(margin)
            if margin < 0:
                return CheckResult.unsafe(Counterexample(i, name, margin, state.copy()))
            if i < len(proposal):
                state = self.plant.step(state, proposal.commands[i])
        terminal = AtRestCertificate(state=state, command=proposal.last)
        cert = RolloutCertificate(x0=np.asarray(x, dtype=np.float64), commands=proposal.commands,
                                  margins=np.array(margins), terminal=terminal)
        return CheckResult.safe(cert, float(min(margins)), "horizon only (unsound)")


def horizon_only_dm(plant: Plant, spec: SafetySpec, initial: CommandSequence) -> DecisionModule:
    """INCORRECT decision module: :class:`HorizonOnlyChecker` without the kernel re-check."""
    return DecisionModule(HorizonOnlyChecker(plant, spec), initial, recheck=False)


def unchecked_dm(checker: Any, initial: CommandSequence, deadline: float | None = None) -> DecisionModule:
    """A decision module that trusts its checker's SAFE without the kernel re-check.

    Correct only when the checker is; with a lying checker (see
    :func:`bbverify.testing.strategies.faulty_checkers`) it is INCORRECT.
    """
    return DecisionModule(checker, initial, deadline, recheck=False)
