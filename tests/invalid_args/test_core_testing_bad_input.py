"""Bad input to the public testing tools (bbverify.testing): precise errors, one hierarchy."""

from __future__ import annotations

import numpy as np
import pytest

from bbverify import BBVerifyError, InvalidArgument, SafetySpec
from bbverify.demo import demo_system
from bbverify.testing import (
    ExactChecker,
    FiniteSystem,
    OptimalLBC,
    RecoverableAC,
    adversarial_acs,
    adversarial_lbcs,
    assert_safe_execution,
    assert_transparent_execution,
    commands,
    extreme_values,
    faulty_checkers,
    grid_double_integrator,
    malformed_commands,
    recoverable_acs,
)
from bbverify.testing.strategies import CheckerFault, ScriptedAC, SeekBoundary

SPEC = SafetySpec({"a": lambda x: 1.0 - abs(x[0])})
GRID = grid_double_integrator(2, 1)


def finite(**kw):
    args = dict(universe=[(0,), (1,)], commands=[(0,)], disturbances=[()],
                f=lambda x, u, w: x, spec=SPEC)
    args.update(kw)
    return FiniteSystem(**args)


CASES = [
    ("fs-spec", finite, dict(spec={"a": lambda x: 0.0}), ["spec", "SafetySpec", "dict"]),
    ("fs-f", finite, dict(f=3), ["f", "callable", "int"]),
    ("fs-universe-empty", finite, dict(universe=[]), ["universe", "at least one"]),
    ("fs-commands-empty", finite, dict(commands=[]), ["commands", "at least one"]),
    ("fs-disturbances-empty", finite, dict(disturbances=[]), ["disturbances", "at least one"]),
    ("fs-mixed-lengths", finite, dict(commands=[(0,), (0, 1)]), ["commands", "one length"]),
    ("fs-command-m0", finite, dict(commands=[()]), ["commands", "m >= 1"]),
    ("fs-not-closed", finite, dict(universe=[(0,)], f=lambda x, u, w: (x[0] + 0.5,)),
     ["universe", "(0.5,)", "enlarge"]),
    ("grid-p", grid_double_integrator, dict(p_max=0), ["p_max", ">= 1"]),
    ("grid-v", grid_double_integrator, dict(v_max=1.5), ["v_max", "1.5"]),
    ("exact-checker", ExactChecker, dict(system=3), ["system", "FiniteSystem", "int"]),
    ("optimal-lbc", OptimalLBC, dict(system=None), ["system", "FiniteSystem"]),
    ("recoverable-ac-picks", RecoverableAC, dict(system=GRID, picks=[]), ["picks", "at least one"]),
    ("recoverable-acs", recoverable_acs, dict(system="grid"), ["system", "FiniteSystem", "str"]),
    ("commands-m", commands, dict(m=0), ["m", ">= 1", "0"]),
    ("commands-m-float", commands, dict(m=1.5), ["m", "1.5"]),
    ("commands-bounds-order", commands, dict(m=1, bounds=(1.0, 0.0)), ["bounds", "lo <= hi"]),
    ("commands-bounds-nan", commands, dict(m=1, bounds=(np.nan, 1.0)), ["bounds", "finite"]),
    ("commands-bounds-shape", commands, dict(m=1, bounds=1.0), ["bounds", "pair"]),
    ("extremes-bounds", extreme_values, dict(bounds=("a", "b")), ["bounds", "pair"]),
    ("malformed-m", malformed_commands, dict(m=-1), ["m", ">= 1"]),
    ("acs-hang", adversarial_acs, dict(m=1, hang_seconds=0), ["hang_seconds", "> 0"]),
    ("acs-choices", adversarial_acs, dict(m=1, choices=[np.zeros(2)]), ["choices", "(1,)"]),
    ("lbcs-max-len", adversarial_lbcs, dict(m=1, max_len=-1), ["max_len", ">= 0"]),
    ("lbcs-hang", adversarial_lbcs, dict(m=1, hang_seconds=np.inf), ["hang_seconds", "finite"]),
    ("faulty-hang", faulty_checkers, dict(checker=None, hang_seconds=-1.0), ["hang_seconds"]),
    ("scripted-empty", ScriptedAC, dict(script=[]), ["script", "at least one"]),
    ("seeker-candidates", SeekBoundary, dict(plant=None, margin=None, candidates=[]), ["candidates", "at least one"]),
    ("seeker-lookahead", SeekBoundary, dict(plant=None, margin=None, candidates=[np.zeros(1)], lookahead=0), ["lookahead", ">= 1"]),
    ("checker-fault-kind", lambda **kw: CheckerFault(None, "nonsense").check(np.zeros(1), None), {}, ["fault", "nonsense"]),
    ("safe-run-bsa", assert_safe_execution, dict(bsa=3, x0=np.zeros(2), steps=1), ["bsa", "BlackBoxSimplex", "int"]),
    ("safe-run-steps", lambda **kw: assert_safe_execution(demo_system()[0], **kw), dict(x0=np.zeros(2), steps=-1), ["steps", ">= 0"]),
    ("safe-run-disturbances", lambda **kw: assert_safe_execution(demo_system()[0], **kw), dict(x0=np.zeros(2), steps=3, disturbances=[None]), ["disturbances", "at least 3", "got 1"]),
    ("transparent-run-steps", lambda **kw: assert_transparent_execution(demo_system()[0], **kw), dict(x0=np.zeros(2), steps=0.5), ["steps", "0.5"]),
]


@pytest.mark.parametrize(("fn", "kwargs", "fragments"), [c[1:] for c in CASES], ids=[c[0] for c in CASES])
def test_testing_tools_reject_bad_input(fn, kwargs, fragments):
    with pytest.raises(InvalidArgument) as info:
        fn(**kwargs)
    assert isinstance(info.value, BBVerifyError)
    for fragment in fragments:
        assert fragment in str(info.value), f"{fragment!r} not in {info.value}"
