"""Public testing tools: adversarial hypothesis strategies and exact finite plants.

* :mod:`bbverify.testing.strategies`: hypothesis strategies for adversarial ACs and
  LBCs and for fault injection in the decision module's own check;
* :mod:`bbverify.testing.properties`: Theorem 1 and Theorem 2 as checks of one run
  (:func:`assert_safe_execution`, :func:`assert_transparent_execution`);
* :mod:`bbverify.testing.finite`: finite plants on which permanent safety is decided
  exactly, with an optimal checker, LBC and decision module;
* :mod:`bbverify.testing.mutants`: deliberately incorrect decision modules, to show
  that a test can fail;
* :mod:`bbverify.testing.hostile`: attacks on the trust boundary itself (sequence
  subclasses, forged internals, lying ``__array__``, time-of-check/time-of-use
  certificates, input mutation, retained references, ``BaseException``, GIL hogs,
  partial frames on the process wire, ``__reduce__`` payloads), one class per entry
  of :data:`HOSTILE_CLASSES`; ``bbverify fuzz TARGET --faults hostile`` runs them.

This package imports hypothesis; the trusted core never imports it.

Examples
--------
Fuzz a system of your own: any AC and LBC, the trajectory stays admissible.

>>> import numpy as np
>>> from hypothesis import given, settings
>>> from bbverify import (AtRest, BlackBoxSimplex, CommandSequence, DecisionModule,
...                       FunctionPlant, SafetySpec, SimulationChecker)
>>> from bbverify.testing import adversarial_acs, adversarial_lbcs, assert_safe_execution
>>> saturate = lambda u: np.clip(u, -0.5, 0.5)  # the actuator's limits
>>> plant = FunctionPlant(lambda x, u, w: x + saturate(u), state_dim=1, command_dim=1)
>>> spec = SafetySpec({"below_one": lambda x: 1.0 - x[0]})
>>> checker = SimulationChecker(plant, spec, AtRest())
>>> @settings(max_examples=20, database=None)
... @given(ac=adversarial_acs(1, bounds=(-0.5, 0.5)), lbc=adversarial_lbcs(1, bounds=(-0.5, 0.5)))
... def test_my_system_is_safe(ac, lbc):
...     dm = DecisionModule(checker, CommandSequence([[0.0]]))
...     bsa = BlackBoxSimplex(plant, ac, lbc, dm)
...     assert_safe_execution(bsa, np.zeros(1), 10, problem=checker.problem)
>>> test_my_system_is_safe()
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
from bbverify.testing.hostile import (
    CLASS_INFO,
    HOSTILE_CLASSES,
    HostileAttack,
    HostileBaseException,
    HostileClass,
    hostile_attacks,
    hostile_controllers,
    make_attack,
    payload_ran_in,
)
from bbverify.testing.properties import (
    TheoremViolation,
    assert_safe_execution,
    assert_transparent_execution,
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
    "CLASS_INFO",
    "HOSTILE_CLASSES",
    "CheckerFault",
    "ExactChecker",
    "FiniteInvariantCertificate",
    "FiniteSystem",
    "HostileAttack",
    "HostileBaseException",
    "HostileClass",
    "OptimalLBC",
    "RecoverableAC",
    "ScriptedAC",
    "ScriptedLBC",
    "TheoremViolation",
    "adversarial_acs",
    "adversarial_lbcs",
    "assert_safe_execution",
    "assert_transparent_execution",
    "commands",
    "extreme_values",
    "faulty_checkers",
    "fork_system",
    "grid_double_integrator",
    "hostile_attacks",
    "hostile_controllers",
    "make_attack",
    "malformed_commands",
    "optimal_dm",
    "payload_ran_in",
    "recoverable_acs",
]
