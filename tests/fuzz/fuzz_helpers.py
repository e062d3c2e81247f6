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
