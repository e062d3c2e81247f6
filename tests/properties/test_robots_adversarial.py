"""Adversarial controllers on the robot plant: with the exact certificate the DM
keeps every pair separated and every speed bounded, whatever AC and LBC do
(Theorem 1 of Mehmood et al. on this plant).

The AC and LBC are driven by hypothesis: arbitrary accelerations (inside and far
outside the bounds), garbage (NaN, wrong shapes, exceptions), sequences that do not
start with the AC's command, and plausible-looking sequences ending in zero
acceleration that are sometimes permanently safe and often not.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings, target
from hypothesis import strategies as st

from bbverify import BlackBoxSimplex, DecisionModule
from bbverify.robots import (
    RobotParams,
    initial_state,
    make_checker,
    min_pair_distance,
    robot_plant,
    zero_sequence,
)

N = 3
PARAMS = RobotParams(n_agents=N, radius=2.5)
# Mostly inside the bound |a_i| <= a_max (so that proposals get accepted and the
# agents move), sometimes far outside it.
inside = st.tuples(st.floats(0.0, 1.5), st.floats(0.0, 2 * np.pi)).map(
    lambda rt: [rt[0] * np.cos(rt[1]), rt[0] * np.sin(rt[1])]
)
anywhere = st.lists(st.floats(-5.0, 5.0, allow_nan=False, width=64), min_size=2, max_size=2)
agent_acc = st.one_of(inside, inside, inside, inside, anywhere)
command = st.lists(agent_acc, min_size=N, max_size=N).map(lambda a: np.array(a).reshape(-1))


@st.composite
def ac_output(draw):
    kind = draw(st.sampled_from(["ok", "ok", "ok", "nan", "shape", "raise"]))
    if kind == "nan":
        return np.full(2 * N, np.nan)
    if kind == "shape":
        return np.zeros(2 * N + 1)
    if kind == "raise":
        return RuntimeError("AC crashed")
    return draw(command)


@st.composite
def lbc_output(draw, z):
    kind = draw(st.sampled_from(["plausible", "plausible", "random", "wrong_start", "garbage"]))
    if kind == "garbage":
        return draw(st.sampled_from([None, "x", np.full((2, 2 * N), np.inf), []]))
    k = draw(st.integers(0, 4))
    body = [draw(command) for _ in range(k)]
    if kind == "plausible":
        # Small accelerations then coasting: often certifiable, sometimes not.
        body = [0.3 * b for b in body] + [np.zeros(2 * N)]
    if kind == "wrong_start":
        return np.array([z + 0.1, *body]) if body else np.array([z + 0.1])
    return np.array([z, *body])


def run_adversarial(data, variant, steps):
    checker = make_checker(PARAMS, variant)
    dm = DecisionModule(checker, zero_sequence(PARAMS))

    def ac(x):
        out = data.draw(ac_output())
        if isinstance(out, Exception):
            raise out
        return out

    def lbc(x, z):
        return data.draw(lbc_output(np.asarray(z)))

    bsa = BlackBoxSimplex(robot_plant(PARAMS), ac, lbc, dm)
    return bsa.run(initial_state(PARAMS), steps), dm.stored


@given(st.data())
@settings(max_examples=40, deadline=None)
def test_exact_dm_keeps_every_pair_separated_under_adversarial_controllers(data):
    trace, stored = run_adversarial(data, "exact", steps=15)
    for x in trace.states:
        assert min_pair_distance(x, N) >= PARAMS.d_min
        assert np.max(np.hypot(*x.reshape(N, 4)[:, 2:].T)) <= PARAMS.v_max
    for u in trace.commands:
        assert np.max(np.hypot(*u.reshape(N, 2).T)) <= PARAMS.a_max
    assert trace.min_margin >= 0
    # Steer the search toward runs that move a lot and come close to d_min.
    target(float(trace.accepted.sum()), label="accepted steps")
    target(-trace.min_margin, label="closeness")
    # The stored sequence at the end is still permanently safe: replay it from the
    # final state, then its last command for 600 more steps.
    plant = robot_plant(PARAMS)
    x = trace.states[-1]
    for i in range(len(stored) + 600):
        x = plant.step(x, stored.command_at(i))
        assert min_pair_distance(x, N) >= PARAMS.d_min


def _radial_bc_sequence(x):
    """A cheap stand-in BC for the public strategies' "good" delegate: push every
    agent radially outward at half the bound for 4 steps (not always safe)."""
    P = x.reshape(N, 4)[:, :2]
    r = np.hypot(P[:, 0], P[:, 1])[:, None]
    push = 0.75 * P / np.where(r > 0, r, 1.0)
    return np.tile(push.reshape(-1), (4, 1))


def test_public_adversarial_strategies_cannot_break_the_exact_dm():
    """The adversarial AC and LBC strategies of bbverify.testing (when available)
    as controllers of the robot plant: no collision, no speed or acceleration
    violation, ever."""
    testing = pytest.importorskip("bbverify.testing")
    spec = make_checker(PARAMS, "exact").spec
    plant = robot_plant(PARAMS)

    def margin(x):
        return spec.min_margin(x)[1]

    def good_lbc(x, z):
        nxt = plant.step(x, z)
        return np.vstack([z, _radial_bc_sequence(nxt), np.zeros(2 * N)])

    @given(
        testing.adversarial_acs(2 * N, bounds=(-1.0, 1.0), plant=plant, margin=margin),
        testing.adversarial_lbcs(2 * N, bounds=(-1.0, 1.0), plant=plant, margin=margin, good=good_lbc),
    )
    @settings(max_examples=30, deadline=None)
    def run(ac, lbc):
        dm = DecisionModule(make_checker(PARAMS, "exact"), zero_sequence(PARAMS))
        trace = BlackBoxSimplex(plant, ac, lbc, dm).run(initial_state(PARAMS), 12)
        for x in trace.states:
            assert min_pair_distance(x, N) >= PARAMS.d_min
            assert np.max(np.hypot(*x.reshape(N, 4)[:, 2:].T)) <= PARAMS.v_max
        for u in trace.commands:
            assert np.max(np.hypot(*u.reshape(N, 2).T)) <= PARAMS.a_max

    run()
