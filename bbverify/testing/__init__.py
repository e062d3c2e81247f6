"""Public testing tools: adversarial hypothesis strategies and exact finite plants.

Import the strategies to fuzz your own controllers and decision module
(:mod:`bbverify.testing.strategies`), and the finite plants to check the theorems
where permanent safety is decidable exactly (:mod:`bbverify.testing.finite`).
This package imports hypothesis; the trusted core never imports it.
"""

from bbverify.testing.finite import (
    ExactChecker,
    FiniteInvariantCertificate,
    FiniteSystem,
    OptimalLBC,
    RecoverableAC,
    fork_system,
    grid_double_integrator,
    optimal_dm,
    recoverable_acs,
)
from bbverify.testing.strategies import (
    CheckerFault,
    ScriptedAC,
    ScriptedLBC,
    adversarial_acs,
    adversarial_lbcs,
    commands,
    extreme_values,
    faulty_checkers,
    malformed_commands,
)

__all__ = [
    "CheckerFault",
    "ExactChecker",
    "FiniteInvariantCertificate",
    "FiniteSystem",
    "OptimalLBC",
    "RecoverableAC",
    "ScriptedAC",
    "ScriptedLBC",
    "adversarial_acs",
    "adversarial_lbcs",
    "commands",
    "extreme_values",
    "faulty_checkers",
    "fork_system",
    "grid_double_integrator",
    "malformed_commands",
    "optimal_dm",
    "recoverable_acs",
]
