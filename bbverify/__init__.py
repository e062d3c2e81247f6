"""bbverify: runtime assurance with the Black-Box Simplex Architecture.

The trusted part (decision module, checkers' certificates, the kernel, ``reach``)
is small and imports no controller, solver or case study. Controllers are black
boxes: the decision module accepts a proposed command sequence only when a
certificate of permanent safety re-checks in the kernel, and otherwise keeps
stepping through the last accepted sequence. Everything untrusted crosses into
trusted data in one module, :mod:`bbverify.boundary` (its ``trusted_*`` functions are
re-exported here).

The package in three layers (imports only run downwards; ``tests/test_import_layers.py``
and ``tests/test_import_rules.py`` hold it so):

* core, trusted: :mod:`bbverify.kernel`, :mod:`bbverify.boundary`,
  :mod:`bbverify.certificates`, :mod:`bbverify.verdict`, :mod:`bbverify.plant`,
  :mod:`bbverify.sequence`, :mod:`bbverify.errors` and the set library ``reach``
  (listed once in :mod:`bbverify._trusted`); above them the decision side,
  :mod:`bbverify.decision`, :mod:`bbverify.checkers`,
  :mod:`bbverify.reachability_checker`, :mod:`bbverify.architecture`,
  :mod:`bbverify.simplex`, :mod:`bbverify.isolation`;
* case studies: :mod:`bbverify.robots` (multi-robot MPC), :mod:`bbverify.aircraft`
  (F-16 fleets with ACAS Xu), :mod:`bbverify.lyapunov` (classical Simplex's LMI),
  :mod:`bbverify.demo` (a cart);
* tools: :mod:`bbverify.testing` (adversarial and hostile controllers),
  :mod:`bbverify.fuzz` (campaigns), :mod:`bbverify.gym` (a Gymnasium wrapper),
  :mod:`bbverify.cli` (the ``bbverify`` command).
"""

from bbverify.architecture import BlackBoxSimplex, StepRecord
from bbverify.boundary import (
    trusted_certificate,
    trusted_command,
    trusted_result,
    trusted_sequence,
    trusted_state,
)
from bbverify.certificates import (
    AtRestCertificate,
    Certificate,
    InvariantCertificate,
    RolloutCertificate,
    TerminalCertificate,
    from_dict,
    load_certificate,
    save_certificate,
    to_dict,
)
from bbverify.checkers import (
    AtRest,
    Checker,
    InsideInvariant,
    SimulationChecker,
    TerminalCondition,
)
from bbverify.decision import Config, Decision, DecisionModule, decide
from bbverify.errors import (
    BBVerifyError,
    ControllerFault,
    DimensionMismatch,
    InfeasibleSynthesis,
    InvalidArgument,
    MalformedCertificate,
    SynthesisError,
    UnsupportedOperation,
)
from bbverify.kernel import Invariant, Problem
from bbverify.plant import (
    FeedbackModePlant,
    FunctionPlant,
    LinearPlant,
    Plant,
    SafetySpec,
)
from bbverify.sequence import CommandSequence
from bbverify.simplex import ClassicalSimplex
from bbverify.trace import Trace
from bbverify.verdict import CheckResult, Counterexample, Verdict

__all__ = [
    "AtRest",
    "AtRestCertificate",
    "BBVerifyError",
    "BlackBoxSimplex",
    "Certificate",
    "CheckResult",
    "Checker",
    "ClassicalSimplex",
    "CommandSequence",
    "Config",
    "ControllerFault",
    "Counterexample",
    "Decision",
    "DecisionModule",
    "DimensionMismatch",
    "FeedbackModePlant",
    "FunctionPlant",
    "InsideInvariant",
    "InfeasibleSynthesis",
    "InvalidArgument",
    "Invariant",
    "InvariantCertificate",
    "LinearPlant",
    "MalformedCertificate",
    "Plant",
    "Problem",
    "RolloutCertificate",
    "SafetySpec",
    "SimulationChecker",
    "StepRecord",
    "SynthesisError",
    "TerminalCertificate",
    "TerminalCondition",
    "Trace",
    "UnsupportedOperation",
    "Verdict",
    "decide",
    "from_dict",
    "load_certificate",
    "save_certificate",
    "to_dict",
    "trusted_certificate",
    "trusted_command",
    "trusted_result",
    "trusted_sequence",
    "trusted_state",
]
__version__ = "0.1.0"
