"""The demo (README example) through ``BlackBoxSimplex(..., isolation="process")``:
the LBC's CommandSequence crosses the wire as its commands array, the trajectory
stays admissible, and the run matches the in-process one."""

from __future__ import annotations

import os

import numpy as np
import pytest
from isolation_helpers import is_gone

from bbverify import BlackBoxSimplex, CommandSequence
from bbverify.demo import braking_lbc, demo_system

pytestmark = pytest.mark.skipif(not hasattr(os, "fork"), reason="process isolation needs fork")


def test_the_demo_in_process_isolation_stays_admissible_and_matches_in_process(no_leaks):
    bsa, x0 = demo_system(isolation="process")
    with bsa:
        pid = bsa._runner.pid
        trace = bsa.run(x0, 60)
    assert is_gone(pid)
    assert np.all(np.asarray(trace.margins) >= 0)
    reference, _ = demo_system()
    with reference:
        expected = reference.run(x0, 60)
    np.testing.assert_array_equal(trace.states, expected.states)
    assert trace.sources == expected.sources
    assert "advanced" in trace.sources
    assert "stored" in trace.sources


def test_a_sequence_subclass_loses_its_code_on_the_wire():
    """An LBC returning a CommandSequence subclass whose ``step`` lies: the parent only
    ever sees its commands, as plain floats."""
    bsa0, x0 = demo_system()

    class Lying(CommandSequence):
        __slots__ = ()

        def step(self):  # would actuate full throttle into the wall
            return np.array([1.0]), self

    def lbc(x, z):
        out = Lying.__new__(Lying)
        out._commands = braking_lbc(x, z).commands
        return out

    bsa = BlackBoxSimplex(bsa0.plant, lambda x: np.array([1.0]), lbc, bsa0.dm, isolation="process",
                          ac_deadline=10.0, lbc_deadline=10.0)
    with bsa:
        trace = bsa.run(x0, 40)
        assert type(bsa.dm.stored) is CommandSequence
    assert np.all(np.asarray(trace.margins) >= 0)
