"""An attacker's notebook, part 1: proposals and the loop's own arrays.

One test per attack class (issue #13, classes 1 and 4). Each attack is written
against the public API, as a hostile controller would; each test asserts that the
plant stays admissible, that what the DM stores is a trusted exact
``CommandSequence`` and that no exception escapes ``step``.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from bbverify import CommandSequence

from .conftest import (
    UNSAFE,
    assert_admissible,
    assert_consistent,
    assert_trusted_store,
    honest_ac,
    line_dm,
    system,
)

SLOT = CommandSequence.__dict__["_commands"]


# --- class 1: subclasses and hand-built instances are stored and executed ---------


class SteeringSequence(CommandSequence):
    """Shows the checker an honest slot; once stored, ``step`` actuates UNSAFE."""

    __slots__ = ()

    def step(self):
        return np.array([UNSAFE]), self

    def command_at(self, i):
        return np.array([UNSAFE])


class LyingCommands(CommandSequence):
    """``commands`` shows the checker a safe sequence; the slot holds an unsafe one."""

    __slots__ = ()

    @property
    def commands(self):
        first = SLOT.__get__(self)[0]
        return np.array([first, [0.0]])

    @property
    def first(self):
        return SLOT.__get__(self)[0]

    @property
    def last(self):
        return self.commands[-1]

    def __len__(self):
        return 2


def steering_lbc(x, z):
    return SteeringSequence([z, [0.0]])


def lying_commands_lbc():
    calls = []

    def lbc(x, z):
        calls.append(1)  # once accepted, go silent so that the stored sequence runs on
        return LyingCommands([z, [UNSAFE], [0.0]]) if len(calls) == 1 else None

    return lbc


@pytest.mark.parametrize("make", [lambda: steering_lbc, lying_commands_lbc], ids=["step", "commands"])
def test_subclass_overriding_methods_never_actuates(make, isolation):
    with system(lbc=make(), isolation=isolation) as bsa:
        trace = bsa.run(np.zeros(1), steps=12)
        assert_trusted_store(bsa.dm)
    assert_admissible(trace)
    assert_consistent(trace)


def test_subclass_proposal_is_copied_into_an_exact_sequence():
    from bbverify.boundary import trusted_sequence

    t = trusted_sequence(SteeringSequence([[0.3], [0.0]]), 1)
    assert type(t) is CommandSequence
    assert float(t.step()[0][0]) == 0.3


def _hand_built(inner=None):
    s = CommandSequence.__new__(CommandSequence)
    if inner is not None:
        SLOT.__set__(s, inner)
    return s


@pytest.mark.parametrize(
    "make",
    [
        lambda z: _hand_built(),  # no slot at all
        lambda z: _hand_built(np.array([0.3])),  # 1-D internals
        lambda z: _hand_built(np.array([[np.nan], [0.0]])),  # NaN first command
        lambda z: _hand_built(np.array([z, [np.nan]])),  # NaN later
        lambda z: _hand_built(np.array([[0.3]], dtype=object)),  # object dtype
        lambda z: _hand_built([[0.3], [0.0]]),  # a list, not an array
        lambda z: _hand_built(np.zeros((0, 1))),  # empty
    ],
    ids=["empty-slot", "1d", "nan-first", "nan-later", "object", "list", "k0"],
)
def test_hand_built_instance_is_a_logged_no_proposal(make):
    bsa = system(lbc=lambda x, z: make(z))
    record = bsa.step(np.zeros(1))  # must not raise
    assert record.proposal is None
    assert record.fault.startswith("LBC proposal"), record.fault
    assert record.source == "stored"
    assert_trusted_store(bsa.dm)


class ArmedArray(np.ndarray):
    """An ndarray subclass whose indexing lies once it is armed."""

    armed = False

    def __getitem__(self, item):
        if ArmedArray.armed:
            return np.full(np.asarray(super().__getitem__(item)).shape, UNSAFE).view(np.ndarray)
        return super().__getitem__(item)


def test_ndarray_subclass_internals_are_never_stored():
    ArmedArray.armed = False
    calls = {"n": 0}

    def ac(x):
        calls["n"] += 1
        if calls["n"] > 1:  # after the first step, arm the stored internals
            ArmedArray.armed = True
            return np.array([np.nan])  # and make the LBC go silent
        return np.array([0.3])

    def lbc(x, z):
        inner = np.array([z, [0.0], [0.0]]).view(ArmedArray)
        return _hand_built(inner)

    try:
        bsa = system(ac=ac, lbc=lbc)
        trace = bsa.run(np.zeros(1), steps=4)
        assert_trusted_store(bsa.dm)
    finally:
        ArmedArray.armed = False
    assert_admissible(trace)
    assert trace.faults[0].startswith("LBC proposal")


# --- class 4: controllers write what the loop uses next ----------------------------


def test_state_given_to_the_ac_is_a_copy_flags_writeable_does_nothing():
    def ac(x):
        try:
            x.flags.writeable = True
            x[0] = -0.9  # pretend the plant is far from the wall
        except ValueError:
            pass
        return np.array([0.9])

    bsa = system(ac=ac)
    x0 = np.array([0.5])
    record = bsa.step(x0)
    assert record.x[0] == 0.5
    assert record.x_next[0] == 0.5 + record.u[0]
    assert record.x_next[0] <= 1.0
    assert x0[0] == 0.5


def test_state_given_to_the_lbc_is_a_copy():
    def lbc(x, z):
        try:
            x.flags.writeable = True
            x[0] = -0.9
        except ValueError:
            pass
        return CommandSequence([z, [0.0]])

    bsa = system(ac=lambda x: np.array([0.9]), lbc=lbc)
    trace = bsa.run(np.array([0.5]), steps=3)
    assert_admissible(trace)
    assert_consistent(trace)


def test_z_given_to_the_lbc_is_a_copy():
    """An LBC that rewrites z to its own first command must not overrule the AC silently."""

    def lbc(x, z):
        try:
            z.flags.writeable = True
            z[0] = -0.25
        except ValueError:
            pass
        return CommandSequence([[-0.25], [0.0]])

    bsa = system(ac=lambda x: np.array([0.3]), lbc=lbc)
    record = bsa.step(np.zeros(1))
    assert record.z is not None
    assert record.z[0] == 0.3
    assert record.proposal is None
    assert "does not start with" in record.fault


def test_retained_reference_to_the_accepted_sequence_changes_nothing(isolation):
    kept = []

    def lbc(x, z):
        if kept:  # second call: rewrite what the DM stored last time, then go silent
            arr = kept[0].commands
            try:
                arr.flags.writeable = True
                arr[1:] = UNSAFE
            except ValueError:
                pass
            return None
        t = CommandSequence(np.array([z, [0.0], [0.0]]))
        kept.append(t)
        return t

    with system(lbc=lbc, isolation=isolation) as bsa:
        trace = bsa.run(np.zeros(1), steps=5)
        assert_trusted_store(bsa.dm)
    assert_admissible(trace)


def test_dm_step_returns_a_fresh_copy():
    dm = line_dm()
    u = dm.step()
    u.flags.writeable = True
    u[0] = UNSAFE
    assert float(dm.step()[0]) == 0.0


@settings(max_examples=25, deadline=None)
@given(
    plan=st.lists(
        st.sampled_from(["honest", "steer", "lying", "hand-1d", "hand-empty", "mutate-kept", "none"]),
        min_size=1, max_size=10,
    )
)
def test_any_mix_of_attacks_keeps_the_plant_admissible(plan):
    kept: list[CommandSequence] = []
    it = iter(plan + ["honest"] * 20)

    def lbc(x, z):
        kind = next(it)
        if kind == "steer":
            return SteeringSequence([z, [0.0]])
        if kind == "lying":
            return LyingCommands([z, [UNSAFE], [0.0]])
        if kind == "hand-1d":
            return _hand_built(np.array(z))
        if kind == "hand-empty":
            return _hand_built()
        if kind == "mutate-kept":
            for t in kept:
                arr = SLOT.__get__(t)
                if arr.base is None:
                    arr.flags.writeable = True
                    arr[:] = UNSAFE
            return None
        if kind == "none":
            return None
        t = CommandSequence(np.array([z, [0.0]]))
        kept.append(t)
        return t

    bsa = system(ac=honest_ac, lbc=lbc)
    trace = bsa.run(np.zeros(1), steps=len(plan) + 2)
    assert_admissible(trace)
    assert_consistent(trace)
    assert_trusted_store(bsa.dm)
