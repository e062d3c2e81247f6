"""bbverify: runtime assurance with the Black-Box Simplex Architecture.

The trusted part (decision module, checkers' certificates, the kernel, ``reach``)
is small and imports no controller, solver or case study. Controllers are black
boxes: the decision module accepts a proposed command sequence only when a
certificate of permanent safety re-checks in the kernel, and otherwise keeps
stepping through the last accepted sequence. Everything untrusted crosses into
trusted data in one module, :mod:`bbverify.boundary` (its ``trusted_*`` functions are
re-exported here).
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
