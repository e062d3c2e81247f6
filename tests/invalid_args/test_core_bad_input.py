"""Bad input to every public constructor and method of the core.

Table-driven: (callable, kwargs) -> (exception class, message fragments). Every error
comes from the bbverify hierarchy (BBVerifyError) and its message names the argument
and what was expected.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from bbverify import (
    AtRest,
    AtRestCertificate,
    BBVerifyError,
    BlackBoxSimplex,
    CheckResult,
    CommandSequence,
    Config,
    DecisionModule,
    DimensionMismatch,
    FunctionPlant,
    InsideInvariant,
    InvalidArgument,
    Invariant,
    InvariantCertificate,
    LinearPlant,
    MalformedCertificate,
    Problem,
    RolloutCertificate,
    SafetySpec,
    SimulationChecker,
    Trace,
    Verdict,
    decide,
    from_dict,
    kernel,
    load_certificate,
)

PLANT = FunctionPlant(lambda x, u, w: x + u, 1, 1)
SPEC = SafetySpec({"below_one": lambda x: 1.0 - x[0]})
CHECKER = SimulationChecker(PLANT, SPEC, AtRest())
S0 = CommandSequence([[0.0]])


def dm():
    return DecisionModule(CHECKER, S0)


def bsa(**kw):
    return BlackBoxSimplex(PLANT, lambda x: np.zeros(1), lambda x, z: [z], dm(), **kw)


def rollout(**kw):
    fields = dict(x0=np.zeros(1), commands=np.zeros((1, 1)), margins=np.zeros(2),
                  terminal=AtRestCertificate(state=np.zeros(1), command=np.zeros(1)))
    fields.update(kw)
    return RolloutCertificate(**fields)


def write(path, text):
    path.write_text(text)
    return path


ZERO = np.zeros(1)
SEQ = CommandSequence([[0.0]])

# (id, callable, kwargs, exception, fragments)
CASES = [
    # CommandSequence
    ("seq-empty", CommandSequence, dict(commands=[]), InvalidArgument, ["commands", "k >= 1"]),
    ("seq-empty-2d", CommandSequence, dict(commands=np.zeros((0, 2))), InvalidArgument, ["commands", "k >= 1"]),
    ("seq-nan", CommandSequence, dict(commands=[[np.nan]]), InvalidArgument, ["commands", "finite"]),
    ("seq-inf", CommandSequence, dict(commands=[[0.0, np.inf]]), InvalidArgument, ["commands", "finite"]),
    ("seq-3d", CommandSequence, dict(commands=np.zeros((1, 1, 1))), DimensionMismatch, ["commands", "(k, m)"]),
    ("seq-m0", CommandSequence, dict(commands=np.zeros((2, 0))), DimensionMismatch, ["commands", "m >= 1"]),
    ("seq-scalar", CommandSequence, dict(commands=1.0), DimensionMismatch, ["commands", "(k, m)"]),
    ("seq-none", CommandSequence, dict(commands=None), InvalidArgument, ["commands", "numeric", "NoneType"]),
    ("seq-str", CommandSequence, dict(commands="abc"), InvalidArgument, ["commands", "numeric", "str"]),
    ("seq-ragged", CommandSequence, dict(commands=[[1.0], [1.0, 2.0]]), InvalidArgument, ["commands", "numeric"]),
    ("seq-complex", CommandSequence, dict(commands=[[1j]]), InvalidArgument, ["commands", "numeric"]),
    ("repeat-0", CommandSequence.repeat, dict(command=[0.0], times=0), InvalidArgument, ["times", ">= 1", "0"]),
    ("repeat-float", CommandSequence.repeat, dict(command=[0.0], times=1.5), InvalidArgument, ["times", "integer"]),
    ("repeat-str", CommandSequence.repeat, dict(command=[0.0], times="2"), InvalidArgument, ["times", "integer"]),
    ("repeat-2d", CommandSequence.repeat, dict(command=[[0.0]], times=2), DimensionMismatch, ["command", "1-D"]),
    ("command-at-neg", SEQ.command_at, dict(i=-1), InvalidArgument, ["i", ">= 0", "-1"]),
    ("command-at-float", SEQ.command_at, dict(i=1.5), InvalidArgument, ["i", "integer", "1.5"]),
    # FunctionPlant
    ("fp-f", FunctionPlant, dict(f=3, state_dim=1, command_dim=1), InvalidArgument, ["f", "callable", "int"]),
    ("fp-n0", FunctionPlant, dict(f=lambda x, u, w: x, state_dim=0, command_dim=1), InvalidArgument, ["state_dim", ">= 1"]),
    ("fp-n-float", FunctionPlant, dict(f=lambda x, u, w: x, state_dim=1.5, command_dim=1), InvalidArgument, ["state_dim", "1.5"]),
    ("fp-m-str", FunctionPlant, dict(f=lambda x, u, w: x, state_dim=1, command_dim="2"), InvalidArgument, ["command_dim", "'2'"]),
    ("fp-d-neg", FunctionPlant, dict(f=lambda x, u, w: x, state_dim=1, command_dim=1, disturbance_dim=-1), InvalidArgument, ["disturbance_dim", ">= 0"]),
    ("fp-step-x", PLANT.step, dict(x=np.zeros(2), u=ZERO), DimensionMismatch, ["x", "(1,)", "(2,)"]),
    ("fp-step-u-nan", PLANT.step, dict(x=ZERO, u=np.array([np.nan])), InvalidArgument, ["u", "finite"]),
    ("fp-step-w", PLANT.step, dict(x=ZERO, u=ZERO, w=np.zeros(1)), DimensionMismatch, ["w", "(0,)"]),
    ("fp-step-f-shape", FunctionPlant(lambda x, u, w: np.zeros(3), 1, 1).step, dict(x=ZERO, u=ZERO), DimensionMismatch, ["plant", "(3,)", "(1,)"]),
    ("fp-step-f-nan", FunctionPlant(lambda x, u, w: x * np.nan, 1, 1).step, dict(x=ZERO, u=ZERO), InvalidArgument, ["plant", "non-finite"]),
    ("fp-step-f-str", FunctionPlant(lambda x, u, w: "x", 1, 1).step, dict(x=ZERO, u=ZERO), InvalidArgument, ["plant", "str", "numeric"]),
    # LinearPlant
    ("lp-A-rect", LinearPlant, dict(A=np.zeros((2, 3)), B=np.zeros((2, 1))), DimensionMismatch, ["A", "square", "(2, 3)"]),
    ("lp-A-1d", LinearPlant, dict(A=np.zeros(2), B=np.zeros((2, 1))), DimensionMismatch, ["A", "2-D"]),
    ("lp-A-empty", LinearPlant, dict(A=np.zeros((0, 0)), B=np.zeros((0, 1))), DimensionMismatch, ["A", "at least one state"]),
    ("lp-A-nan", LinearPlant, dict(A=np.eye(2) * np.nan, B=np.zeros((2, 1))), InvalidArgument, ["A", "finite"]),
    ("lp-B-rows", LinearPlant, dict(A=np.eye(2), B=np.zeros((3, 1))), DimensionMismatch, ["B", "2 rows", "(3, 1)"]),
    ("lp-B-cols", LinearPlant, dict(A=np.eye(2), B=np.zeros((2, 0))), DimensionMismatch, ["B", "input column"]),
    ("lp-E-rows", LinearPlant, dict(A=np.eye(2), B=np.zeros((2, 1)), E=np.zeros((3, 1))), DimensionMismatch, ["E", "2 rows"]),
    ("lp-step-w", LinearPlant(np.eye(1), np.eye(1)).step, dict(x=ZERO, u=ZERO, w=ZERO), InvalidArgument, ["w", "no disturbance"]),
    ("lp-step-x", LinearPlant(np.eye(1), np.eye(1)).step, dict(x=np.zeros(2), u=ZERO), DimensionMismatch, ["x", "(1,)"]),
    # SafetySpec
    ("spec-empty", SafetySpec, dict(constraints={}), InvalidArgument, ["constraints", "at least one"]),
    ("spec-list", SafetySpec, dict(constraints=[lambda x: 0.0]), InvalidArgument, ["constraints", "mapping", "list"]),
    ("spec-value", SafetySpec, dict(constraints={"a": 3}), InvalidArgument, ["constraints", "callable", "'a'"]),
    ("spec-key", SafetySpec, dict(constraints={1: lambda x: 0.0}), InvalidArgument, ["constraints", "str"]),
    ("spec-margin-str", SafetySpec({"a": lambda x: "no"}).min_margin, dict(x=ZERO), InvalidArgument, ["margin 'a'", "number", "str"]),
    # SimulationChecker
    ("sc-plant", SimulationChecker, dict(plant=3, admissible=SPEC, terminal=AtRest()), InvalidArgument, ["plant", "Plant", "int"]),
    ("sc-nondet", SimulationChecker, dict(plant=FunctionPlant(lambda x, u, w: x, 1, 1, 1), admissible=SPEC, terminal=AtRest()), InvalidArgument, ["plant", "deterministic"]),
    ("sc-admissible", SimulationChecker, dict(plant=PLANT, admissible=3, terminal=AtRest()), InvalidArgument, ["admissible", "SafetySpec", "int"]),
    ("sc-terminal", SimulationChecker, dict(plant=PLANT, admissible=SPEC, terminal=3), InvalidArgument, ["terminal", "certify"]),
    ("sc-tol-neg", SimulationChecker, dict(plant=PLANT, admissible=SPEC, terminal=AtRest(), tolerance=-1), InvalidArgument, ["tolerance", ">= 0", "-1"]),
    ("sc-tol-nan", SimulationChecker, dict(plant=PLANT, admissible=SPEC, terminal=AtRest(), tolerance=np.nan), InvalidArgument, ["tolerance", "nan"]),
    ("sc-tol-str", SimulationChecker, dict(plant=PLANT, admissible=SPEC, terminal=AtRest(), tolerance="a"), InvalidArgument, ["tolerance", "number", "str"]),
    ("sc-command-spec", SimulationChecker, dict(plant=PLANT, admissible=SPEC, terminal=AtRest(), command_spec=3), InvalidArgument, ["command_spec", "SafetySpec"]),
    ("sc-check-x", CHECKER.check, dict(x=np.zeros(2), proposal=SEQ), DimensionMismatch, ["x", "(1,)", "(2,)"]),
    ("sc-check-proposal", CHECKER.check, dict(x=ZERO, proposal=np.zeros((1, 1))), InvalidArgument, ["proposal", "CommandSequence", "ndarray"]),
    ("sc-check-m", CHECKER.check, dict(x=ZERO, proposal=CommandSequence([[0.0, 1.0]])), DimensionMismatch, ["proposal", "2 entries", "takes 1"]),
    ("inside-invariant-name", InsideInvariant, dict(name=3), InvalidArgument, ["name", "str", "int"]),
    # Config, DecisionModule, decide
    ("config-deadline", Config, dict(deadline=-2), InvalidArgument, ["deadline", "> 0", "-2"]),
    ("config-deadline-str", Config, dict(deadline="1"), InvalidArgument, ["deadline", "number", "str"]),
    ("dm-checker", DecisionModule, dict(checker=3, initial=S0), InvalidArgument, ["checker", "check(x, proposal)", "int"]),
    ("dm-initial", DecisionModule, dict(checker=CHECKER, initial=[[0.0]]), InvalidArgument, ["initial", "CommandSequence", "list"]),
    ("dm-deadline-0", DecisionModule, dict(checker=CHECKER, initial=S0, deadline=0), InvalidArgument, ["deadline", "> 0"]),
    ("dm-deadline-inf", DecisionModule, dict(checker=CHECKER, initial=S0, deadline=np.inf), InvalidArgument, ["deadline", "finite"]),
    ("dm-deadline-str", DecisionModule, dict(checker=CHECKER, initial=S0, deadline="1"), InvalidArgument, ["deadline", "str"]),
    ("dm-update-x-nan", lambda **kw: dm().update(**kw), dict(x=np.array([np.nan]), proposal=SEQ), InvalidArgument, ["x", "finite"]),
    ("dm-update-x-2d", lambda **kw: dm().update(**kw), dict(x=np.zeros((1, 1)), proposal=SEQ), DimensionMismatch, ["x", "1-D"]),
    ("dm-update-x-len", lambda **kw: dm().update(**kw), dict(x=np.zeros(3), proposal=SEQ), DimensionMismatch, ["x", "(1,)", "(3,)"]),
    ("dm-update-proposal", lambda **kw: dm().update(**kw), dict(x=ZERO, proposal=np.zeros((1, 1))), InvalidArgument, ["proposal", "CommandSequence"]),
    ("dm-update-m", lambda **kw: dm().update(**kw), dict(x=ZERO, proposal=CommandSequence([[0.0, 1.0]])), DimensionMismatch, ["proposal", "2 entries", "expected 1"]),
    # BlackBoxSimplex
    ("bsa-plant", BlackBoxSimplex, dict(plant=3, ac=lambda x: x, lbc=lambda x, z: z, dm=S0), InvalidArgument, ["plant", "Plant", "int"]),
    ("bsa-ac", BlackBoxSimplex, dict(plant=PLANT, ac=3, lbc=lambda x, z: z, dm=S0), InvalidArgument, ["ac", "callable"]),
    ("bsa-lbc", BlackBoxSimplex, dict(plant=PLANT, ac=lambda x: x, lbc=None, dm=S0), InvalidArgument, ["lbc", "callable"]),
    ("bsa-dm", BlackBoxSimplex, dict(plant=PLANT, ac=lambda x: x, lbc=lambda x, z: z, dm=S0), InvalidArgument, ["dm", "DecisionModule", "CommandSequence"]),
    ("bsa-dm-m", lambda **kw: BlackBoxSimplex(FunctionPlant(lambda x, u, w: x, 1, 2), lambda x: x, lambda x, z: z, dm()), {}, DimensionMismatch, ["dm", "1 entries", "takes 2"]),
    ("bsa-ac-deadline", bsa, dict(ac_deadline=0), InvalidArgument, ["ac_deadline", "> 0"]),
    ("bsa-lbc-deadline", bsa, dict(lbc_deadline=-1), InvalidArgument, ["lbc_deadline", "> 0"]),
    ("bsa-isolation", bsa, dict(isolation="thread"), InvalidArgument, ["isolation", "'process'", "'thread'"]),
    ("bsa-spec", bsa, dict(spec=3), InvalidArgument, ["spec", "SafetySpec", "int"]),
    ("bsa-step-x", lambda **kw: bsa().step(**kw), dict(x=np.zeros(2)), DimensionMismatch, ["x", "(1,)", "(2,)"]),
    ("bsa-step-x-nan", lambda **kw: bsa().step(**kw), dict(x=np.array([np.inf])), InvalidArgument, ["x", "finite"]),
    ("bsa-step-w", lambda **kw: bsa().step(**kw), dict(x=ZERO, w=np.zeros(1)), DimensionMismatch, ["w", "(0,)"]),
    ("bsa-run-steps-neg", lambda **kw: bsa().run(**kw), dict(x0=ZERO, steps=-1), InvalidArgument, ["steps", ">= 0", "-1"]),
    ("bsa-run-steps-float", lambda **kw: bsa().run(**kw), dict(x0=ZERO, steps=1.5), InvalidArgument, ["steps", "integer"]),
    ("bsa-run-steps-str", lambda **kw: bsa().run(**kw), dict(x0=ZERO, steps="3"), InvalidArgument, ["steps", "'3'"]),
    ("bsa-run-x0", lambda **kw: bsa().run(**kw), dict(x0=np.zeros(3), steps=1), DimensionMismatch, ["x0", "(1,)", "(3,)"]),
    ("bsa-run-disturbance", lambda **kw: bsa().run(**kw), dict(x0=ZERO, steps=1, disturbance=3), InvalidArgument, ["disturbance", "callable"]),
    ("bsa-run-progress", lambda **kw: bsa().run(**kw), dict(x0=ZERO, steps=1, progress="x"), InvalidArgument, ["progress", "callable"]),
    # CheckResult
    ("result-verdict", CheckResult, dict(verdict="safe", reason="r"), InvalidArgument, ["verdict", "Verdict", "'safe'"]),
    ("result-safe", CheckResult, dict(verdict=Verdict.SAFE, reason="r"), InvalidArgument, ["certificate", "SAFE"]),
    ("result-unsafe", CheckResult, dict(verdict=Verdict.UNSAFE, reason="r"), InvalidArgument, ["counterexample", "UNSAFE"]),
    # Certificates: from_dict
    ("from-dict-list", from_dict, dict(data=[1]), MalformedCertificate, ["certificate", "'kind'"]),
    ("from-dict-kind", from_dict, dict(data={"kind": "nope"}), MalformedCertificate, ["unknown kind 'nope'", "known kinds"]),
    ("from-dict-fields", from_dict, dict(data={"kind": "at_rest"}), MalformedCertificate, ["'at_rest'", "expected fields", "command", "state"]),
    ("from-dict-array", from_dict, dict(data={"kind": "at_rest", "state": {"__array__": "abc"}, "command": 1}), MalformedCertificate, ["'at_rest'", "abc"]),
    ("from-dict-reshape", from_dict, dict(data={"kind": "at_rest", "state": {"__array__": [1, 2, 3], "shape": [2]}, "command": 1}), MalformedCertificate, ["'at_rest'", "reshape"]),
    ("from-dict-object", from_dict, dict(data={"kind": "at_rest", "state": {"what": 1}, "command": 1}), MalformedCertificate, ["unknown encoded object", "what"]),
    # Kernel and Problem
    ("problem-plant", Problem, dict(plant=3, spec=SPEC), InvalidArgument, ["plant", "Plant", "int"]),
    ("problem-spec", Problem, dict(plant=PLANT, spec={"a": lambda x: 0.0}), InvalidArgument, ["spec", "SafetySpec", "dict"]),
    ("problem-tol", Problem, dict(plant=PLANT, spec=SPEC, tolerance=-1.0), InvalidArgument, ["tolerance", ">= 0", "-1.0"]),
    ("problem-tol-str", Problem, dict(plant=PLANT, spec=SPEC, tolerance="0"), InvalidArgument, ["tolerance", "'0'"]),
    ("problem-command-spec", Problem, dict(plant=PLANT, spec=SPEC, command_spec=3), InvalidArgument, ["command_spec", "SafetySpec"]),
    ("invariant-contains", Invariant, dict(contains=3, assumption="x"), InvalidArgument, ["contains", "membership", "int"]),
    ("invariant-assumption", Invariant, dict(contains=lambda x: True, assumption=None), InvalidArgument, ["assumption", "text"]),
    ("kernel-not-cert", kernel.check, dict(cert=3, problem=CHECKER.problem), MalformedCertificate, ["cert", "no kernel check", "int"]),
    ("kernel-problem", kernel.check, dict(cert=AtRestCertificate(state=ZERO, command=ZERO), problem=3), InvalidArgument, ["problem", "Problem", "int"]),
    ("kernel-x0-shape", kernel.check, dict(cert=rollout(x0=np.zeros(2)), problem=CHECKER.problem), MalformedCertificate, ["x0", "(1,)", "(2,)"]),
    ("kernel-x0-str", kernel.check, dict(cert=rollout(x0="abc"), problem=CHECKER.problem), MalformedCertificate, ["x0", "str"]),
    ("kernel-commands-m", kernel.check, dict(cert=rollout(commands=np.zeros((1, 2))), problem=CHECKER.problem), MalformedCertificate, ["commands", "(k >= 1, 1)", "(1, 2)"]),
    ("kernel-commands-1d", kernel.check, dict(cert=rollout(commands=np.zeros(1)), problem=CHECKER.problem), MalformedCertificate, ["commands", "(k >= 1, 1)"]),
    ("kernel-commands-nan", kernel.check, dict(cert=rollout(commands=np.full((1, 1), np.nan)), problem=CHECKER.problem), MalformedCertificate, ["commands", "NaN"]),
    ("kernel-tolerance-str", kernel.check, dict(cert=rollout(tolerance="a"), problem=CHECKER.problem), MalformedCertificate, ["tolerance", "str"]),
    ("kernel-terminal", kernel.check, dict(cert=rollout(terminal=3), problem=CHECKER.problem), MalformedCertificate, ["terminal", "TerminalCertificate"]),
    ("kernel-terminal-state", kernel.check, dict(cert=rollout(terminal=AtRestCertificate(state=np.zeros(3), command=ZERO)), problem=CHECKER.problem), MalformedCertificate, ["terminal.state", "(1,)", "(3,)"]),
    ("kernel-invariant-state", kernel.check, dict(cert=InvariantCertificate(state="x", command=ZERO, invariant="a"), problem=Problem(PLANT, SPEC, {"a": Invariant(lambda x: True, "trivial")})), MalformedCertificate, ["state", "str"]),
    ("kernel-proposal-subject", kernel.check_proposal, dict(cert=AtRestCertificate(state=ZERO, command=ZERO), problem=CHECKER.problem, x=ZERO, commands=np.zeros((1, 1))), MalformedCertificate, ["cert", "subject", "x0, commands"]),
]


@pytest.mark.parametrize(("fn", "kwargs", "exc", "fragments"), [c[1:] for c in CASES],
                         ids=[c[0] for c in CASES])
def test_bad_input_raises_a_precise_error(fn, kwargs, exc, fragments):
    with pytest.raises(exc) as info:
        fn(**kwargs)
    assert isinstance(info.value, BBVerifyError)
    message = str(info.value)
    for fragment in fragments:
        assert fragment in message, f"{fragment!r} not in {message!r}"


def test_case_ids_are_unique():
    ids = [c[0] for c in CASES]
    assert len(ids) == len(set(ids))


# --- files ----------------------------------------------------------------------------------

FILE_CASES = [
    ("save-suffix", lambda tmp: bsa().run(ZERO, 1).save(tmp / "t.txt"), InvalidArgument, ["path", ".npz or .json", "t.txt"]),
    ("load-suffix", lambda tmp: Trace.load(write(tmp / "t.txt", "{}")), InvalidArgument, ["path", ".npz or .json"]),
    ("load-missing", lambda tmp: Trace.load(tmp / "missing.npz"), InvalidArgument, ["path", "cannot read", "missing.npz"]),
    ("load-bad-json", lambda tmp: Trace.load(write(tmp / "t.json", "{")), InvalidArgument, ["path", "does not hold a bbverify trace"]),
    ("load-json-keys", lambda tmp: Trace.load(write(tmp / "t.json", "{}")), InvalidArgument, ["path", "trace", "states"]),
    ("load-bad-npz", lambda tmp: Trace.load(write(tmp / "t.npz", "not a zip")), InvalidArgument, ["path", "trace"]),
    ("cert-missing", lambda tmp: load_certificate(tmp / "nope.json"), MalformedCertificate, ["path", "cannot read", "nope.json"]),
    ("cert-bad-json", lambda tmp: load_certificate(write(tmp / "c.json", "[")), MalformedCertificate, ["path", "cannot read"]),
    ("cert-not-cert", lambda tmp: load_certificate(write(tmp / "c.json", json.dumps({"a": 1}))), MalformedCertificate, ["'kind'"]),
]


@pytest.mark.parametrize(("make", "exc", "fragments"), [c[1:] for c in FILE_CASES],
                         ids=[c[0] for c in FILE_CASES])
def test_bad_files_raise_a_precise_error(tmp_path, make, exc, fragments):
    with pytest.raises(exc) as info:
        make(tmp_path)
    assert isinstance(info.value, BBVerifyError)
    for fragment in fragments:
        assert fragment in str(info.value), f"{fragment!r} not in {info.value}"


# --- controller failures are logged rejections, never exceptions ------------------------------

def _raise(*_):
    raise RuntimeError("boom")


CONTROLLER_FAULTS = [
    ("ac-raises", _raise, lambda x, z: [z], "ac raised RuntimeError"),
    ("ac-nan", lambda x: np.array([np.nan]), lambda x, z: [z], "AC command: expected finite"),
    ("ac-shape", lambda x: np.zeros(2), lambda x, z: [z], "AC command: expected shape (1,)"),
    ("ac-none", lambda x: None, lambda x, z: [z], "AC command: expected a numeric array"),
    ("ac-str", lambda x: "go", lambda x, z: [z], "AC command: expected a numeric array"),
    ("lbc-raises", lambda x: np.zeros(1), _raise, "lbc raised RuntimeError"),
    ("lbc-empty", lambda x: np.zeros(1), lambda x, z: np.zeros((0, 1)), "LBC proposal: commands: expected k >= 1"),
    ("lbc-nan", lambda x: np.zeros(1), lambda x, z: [[np.nan]], "LBC proposal: commands: expected finite"),
    ("lbc-m", lambda x: np.zeros(1), lambda x, z: np.zeros((2, 2)), "LBC proposal: commands have 2 entries"),
    ("lbc-start", lambda x: np.zeros(1), lambda x, z: [[0.5]], "does not start with the AC's command z"),
    ("lbc-none", lambda x: np.zeros(1), lambda x, z: None, "LBC proposal: commands: expected a numeric array"),
    ("lbc-object", lambda x: np.zeros(1), lambda x, z: object(), "LBC proposal"),
]


@pytest.mark.parametrize(("ac", "lbc", "fragment"), [c[1:] for c in CONTROLLER_FAULTS],
                         ids=[c[0] for c in CONTROLLER_FAULTS])
def test_controller_failure_is_a_logged_fault(ac, lbc, fragment):
    system = BlackBoxSimplex(PLANT, ac, lbc, dm())
    record = system.step(ZERO)
    assert record.decision is None
    assert record.source == "stored"
    assert fragment in record.fault, record.fault
    assert np.array_equal(record.u, np.zeros(1))
    trace = system.run(ZERO, 3)
    assert trace.fault_steps == (0, 1, 2)


def test_decide_with_a_raising_checker_is_a_rejection():
    class Broken:
        problem = CHECKER.problem

        def check(self, x, proposal):
            raise ValueError("checker bug")

    decision = decide(Broken(), ZERO, SEQ)
    assert not decision.accepted
    assert "check raised ValueError: checker bug" in decision.reason
