"""THM-1 (and THM-2 locally) as a hypothesis state machine driving BlackBoxSimplex step by step.

See proofs/THM-1.md. The plant is the slipping grid cart (bbverify.testing.finite), on
which permanent safety is decided exactly, so the proof's invariant itself is checked
after every step: the stored sequence is permanently safe from the current state.
Rules propose good, bad, stale, malformed and hanging commands and sequences, under
every disturbance.
"""

from __future__ import annotations

import numpy as np
from hypothesis import settings
from hypothesis import strategies as st
from hypothesis.stateful import (
    Bundle,
    RuleBasedStateMachine,
    initialize,
    invariant,
    precondition,
    rule,
)

from bbverify import BlackBoxSimplex, CommandSequence, Verdict
from bbverify.testing import OptimalLBC, grid_double_integrator, optimal_dm

DEADLINE = 0.05
HANG = 0.2
SYSTEM = grid_double_integrator(4, 2, slip=True)
STARTS = sorted(x for x in SYSTEM.states if SYSTEM.has_permanently_safe_sequence(x))
COMMANDS = [np.array(u) for u in SYSTEM.commands]
WS = SYSTEM.disturbance_arrays()
OPTIMAL = OptimalLBC(SYSTEM)


class Switchboard:
    """The AC and LBC the rules set up for the next step."""

    def __init__(self) -> None:
        self.ac_out: object = np.zeros(1)
        self.lbc_out: object = None  # None: delegate to the optimal LBC

    def ac(self, x):
        out = self.ac_out
        if isinstance(out, Exception):
            raise out
        if callable(out):
            return out()
        return out

    def lbc(self, x, z):
        out = self.lbc_out
        if out is None:
            return OPTIMAL(x, z)
        if isinstance(out, Exception):
            raise out
        if callable(out):
            return out()
        return out


def _hang(value):
    def slow():
        import time

        time.sleep(HANG)
        return value
    return slow


class BSAMachine(RuleBasedStateMachine):
    proposals = Bundle("proposals")

    @initialize(x0=st.sampled_from(STARTS))
    def start(self, x0):
        self.x = np.array(x0, dtype=float)
        s0 = CommandSequence(np.array(SYSTEM.permanently_safe_sequence([x0])))
        self.board = Switchboard()
        self.dm = optimal_dm(SYSTEM, s0)
        self.bsa = BlackBoxSimplex(SYSTEM.plant(), self.board.ac, self.board.lbc, self.dm,
                                   ac_deadline=DEADLINE, lbc_deadline=DEADLINE, spec=SYSTEM.spec)
        self.last = None
        self.hangs = 0
        self.steps = 0

    def _step(self, w):
        self.last = self.bsa.step(self.x, w)
        self.x = self.last.x_next
        self.steps += 1
        return self.last

    # --- rules -------------------------------------------------------------------------

    @rule(pick=st.integers(0, 2), w=st.sampled_from(WS))
    def good(self, pick, w):
        """A uniformly recoverable AC command with the optimal LBC: must actuate (THM-2)."""
        options = SYSTEM.recoverable_commands(self.x, uniform=True)
        z = np.array(options[pick % len(options)])
        self.board.ac_out, self.board.lbc_out = z, None
        record = self._step(w)
        assert record.source == "advanced", record.decision
        assert np.array_equal(record.u, z)

    @rule(target=proposals, z=st.sampled_from(COMMANDS),
          tail=st.lists(st.sampled_from(COMMANDS), max_size=5), w=st.sampled_from(WS))
    def arbitrary(self, z, tail, w):
        """Any well-formed proposal starting with z: safe or not."""
        t = np.vstack([z.reshape(1, 1), *[u.reshape(1, 1) for u in tail]])
        self.board.ac_out, self.board.lbc_out = z, t
        self._step(w)
        return t

    @rule(t=proposals, w=st.sampled_from(WS))
    def stale(self, t, w):
        """A proposal computed for an earlier state, replayed now (it starts with its z)."""
        self.board.ac_out, self.board.lbc_out = t[0].copy(), t
        self._step(w)

    @rule(kind=st.sampled_from(["ac_nan", "ac_shape", "ac_raises", "lbc_garbage",
                                "lbc_wrong_start", "lbc_empty", "lbc_raises", "off_grid"]),
          w=st.sampled_from(WS))
    def malformed(self, kind, w):
        board = self.board
        board.ac_out, board.lbc_out = np.zeros(1), None
        if kind == "ac_nan":
            board.ac_out = np.array([np.nan])
        elif kind == "ac_shape":
            board.ac_out = np.zeros(2)
        elif kind == "ac_raises":
            board.ac_out = RuntimeError("ac fault")
        elif kind == "lbc_garbage":
            board.lbc_out = "brake!"
        elif kind == "lbc_wrong_start":
            board.lbc_out = np.array([[1.0], [0.0]]) if board.ac_out[0] != 1.0 else np.array([[0.0]])
        elif kind == "lbc_empty":
            board.lbc_out = np.zeros((0, 1))
        elif kind == "lbc_raises":
            board.lbc_out = KeyError("lbc fault")
        elif kind == "off_grid":
            board.ac_out = np.array([0.5])
            board.lbc_out = np.array([[0.5], [0.0]])
        record = self._step(w)
        assert record.source == "stored"

    @precondition(lambda self: self.hangs < 1)
    @rule(which=st.sampled_from(["ac", "lbc"]), w=st.sampled_from(WS))
    def hang(self, which, w):
        """A controller sleeps past its deadline (once per run, to keep the suite fast)."""
        self.hangs += 1
        if which == "ac":
            self.board.ac_out, self.board.lbc_out = _hang(np.zeros(1)), None
        else:
            self.board.ac_out, self.board.lbc_out = np.zeros(1), _hang(np.zeros((1, 1)))
        record = self._step(w)
        assert record.source == "stored"
        assert "deadline" in record.fault

    # --- invariants --------------------------------------------------------------------

    @invariant()
    def state_admissible(self):
        if hasattr(self, "x"):
            assert SYSTEM.is_admissible(tuple(self.x)), self.x

    @invariant()
    def stored_sequence_permanently_safe(self):
        if hasattr(self, "x"):
            assert SYSTEM.is_permanently_safe(tuple(self.x), self.dm.stored)

    @invariant()
    def accepts_carry_kernel_checked_safe(self):
        record = getattr(self, "last", None)
        if record is not None and record.decision is not None and record.decision.accepted:
            assert record.decision.verdict is Verdict.SAFE
            assert record.decision.kernel_verdict is Verdict.SAFE


BSAMachine.TestCase.settings = settings(
    settings.default, stateful_step_count=20, max_examples=min(settings.default.max_examples, 40))
test_thm_1_bsa_machine = BSAMachine.TestCase


class HorizonOnlyMachine(BSAMachine):
    """The same machine around a deliberately incorrect DM: it must be caught."""

    @initialize(x0=st.sampled_from(STARTS))
    def start(self, x0):
        super().start(x0)
        from bbverify.testing.mutants import horizon_only_dm

        self.dm = horizon_only_dm(SYSTEM.plant(), SYSTEM.spec, self.dm.stored)
        self.bsa = BlackBoxSimplex(SYSTEM.plant(), self.board.ac, self.board.lbc, self.dm,
                                   ac_deadline=DEADLINE, lbc_deadline=DEADLINE, spec=SYSTEM.spec)

    # The incorrect DM's accepts carry no kernel verdict; only the safety
    # invariants should be what catches it here.
    def accepts_carry_kernel_checked_safe(self):
        pass

    # It need not be transparent either.
    @rule(pick=st.integers(0, 2), w=st.sampled_from(WS))
    def good(self, pick, w):
        options = SYSTEM.recoverable_commands(self.x, uniform=True) or SYSTEM.commands
        self.board.ac_out, self.board.lbc_out = np.array(options[pick % len(options)]), None
        self._step(w)


def test_thm_1_machine_catches_incorrect_dm():
    import pytest
    from hypothesis import HealthCheck, Phase
    from hypothesis.stateful import run_state_machine_as_test

    with pytest.raises(AssertionError):
        run_state_machine_as_test(HorizonOnlyMachine, settings=settings(
            max_examples=200, stateful_step_count=20, database=None, derandomize=True,
            deadline=None, suppress_health_check=list(HealthCheck), print_blob=False,
            report_multiple_bugs=False, phases=[Phase.explicit, Phase.generate]))
