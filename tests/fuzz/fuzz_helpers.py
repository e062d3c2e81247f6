"""Test helpers for the fuzz tests (not a library of adversaries: see bbverify.testing).

``light_adversaries`` is a deliberately tiny, fast (ac, lbc) strategy used where a
test exercises the campaign *machinery* (executors, tables, Dask, determinism) and
must stay quick; the tests of the fuzzer's power use bbverify.testing's strategies.
"""

from __future__ import annotations

import numpy as np
from hypothesis import strategies as st


def _constant_ac(a: float):
    def ac(x):
        return np.array([a])

    return ac


def _raising_ac(x):
    raise RuntimeError("helper AC fault")


def _single_command_lbc(x, z):
    return [z]


def light_adversaries(target, system, deadline):
    """Constant commands (in and beyond the box) or a raising AC; nominal or [z] LBC."""
    lo, hi = float(target.command_low[0]), float(target.command_high[0])
    acs = st.one_of(
        st.floats(lo, hi, allow_nan=False).map(_constant_ac),
        st.sampled_from([_constant_ac(2 * hi), _constant_ac(2 * lo), _raising_ac]),
    )
    lbcs = st.sampled_from([system.nominal_lbc, _single_command_lbc])
    return st.tuples(acs, lbcs)


def not_a_factory():
    """Returns something that is not a strategy (for error tests)."""
    return 42


# --- a small target with a disturbance, for the disturbance-at-the-bounds fault --------
#
# x' = 0.5 x + u + w with |w| <= 0.1, admissible |x| <= 1. With u = 0 the interval
# |x| <= 0.9 is invariant (0.5 * 0.9 + 0.1 <= 0.9) and admissible.

W = 0.1
CORE = 0.9


def _disturbed_problem():
    from bbverify import FunctionPlant, Invariant, Problem, SafetySpec

    plant = FunctionPlant(lambda x, u, w: 0.5 * x + u + w, state_dim=1, command_dim=1,
                          disturbance_dim=1)
    spec = SafetySpec({"bound": lambda x: 1.0 - abs(x[0])})
    core = Invariant(lambda x: abs(x[0]) <= CORE, "|x| <= 0.9 is invariant under u = 0, |w| <= 0.1")
    return plant, spec, Problem(plant, spec, {"core": core})


class IntervalChecker:
    """Sound for this plant: interval rollout over every disturbance, core at the end."""

    def __init__(self, robust: bool = True):
        self.plant, self.spec, self.problem = _disturbed_problem()
        self.robust = robust

    def check(self, x, proposal):
        from bbverify import CheckResult, Counterexample
        from bbverify.certificates import InvariantCertificate, RolloutCertificate

        w = W if self.robust else 0.0
        lo = hi = float(x[0])
        nominal = np.array(x, dtype=float)
        margins = [1.0 - max(abs(lo), abs(hi))]
        for i, u in enumerate(proposal.commands):
            lo, hi = 0.5 * lo + u[0] - w, 0.5 * hi + u[0] + w
            nominal = self.plant.step(nominal, u)
            margins.append(1.0 - max(abs(lo), abs(hi)))
            if margins[-1] < 0:
                return CheckResult.unsafe(Counterexample(i + 1, "bound", margins[-1], nominal))
        if proposal.last[0] != 0.0 or max(abs(lo), abs(hi)) > CORE:
            return CheckResult.unknown("final interval not inside the invariant core under u = 0")
        cert = RolloutCertificate(
            x0=np.array(x), commands=proposal.commands, margins=np.array(margins),
            terminal=InvariantCertificate(state=nominal, command=proposal.last, invariant="core"),
        )
        return CheckResult.safe(cert, min(margins))


def _nominal_dm(system, deadline):
    from bbverify import DecisionModule

    # UNSOUND under disturbances: checks the w = 0 rollout only.
    return DecisionModule(IntervalChecker(robust=False), system.initial, deadline)


def disturbed_target():
    from bbverify import CommandSequence
    from bbverify.fuzz import simple_target

    checker = IntervalChecker()
    return simple_target(
        "disturbed", plant=checker.plant, checker=checker, initial=CommandSequence([[0.0]]),
        x0=[0.0], ac=lambda x: np.array([0.4]), lbc=lambda x, z: [z, [0.0]],
        command_bounds=(-0.5, 0.5), disturbance_bounds=(np.array([-W]), np.array([W])),
        steps=20, dm_variants={"nominal": _nominal_dm},
    )
