"""The LBC at scale (issue 16): incremental rollouts and the anytime rule.

Incremental rollouts must not change a single proposal: the same commands, bit for
bit, as flying every aircraft every period. The anytime rule must only ever cut a
proposal short at a prefix the straight-line screen passes, and never fire without a
budget. No test here depends on the machine's speed: the anytime rule is driven by
a planted cost estimate, not by a clock.
"""

from __future__ import annotations

import numpy as np
import pytest

from bbverify.aircraft import f16
from bbverify.aircraft.acasxu.advisory import load_networks
from bbverify.aircraft.checker import FleetChecker
from bbverify.aircraft.controllers import AcasXuLBC, WaypointAC
from bbverify.aircraft.fleet import STRAIGHT, FleetModel
from bbverify.aircraft.scenarios import CircleScenario
from bbverify.aircraft.system import run_bsa


@pytest.fixture(scope="module")
def networks():
    return load_networks(None)


def _fleet_with_bystanders(n_circle: int = 7, n_far: int = 4):
    """A circle of converging aircraft (conflicts) plus far bystanders (clear of conflict)."""
    sc = CircleScenario(n_circle, 70000.0)
    x = sc.initial_state()
    wp = sc.waypoints()
    far = np.empty((n_far, f16.NUM_STATES))
    for k in range(n_far):
        pn, pe = 400000.0 + 150000.0 * k, -300000.0
        far[k] = f16.initial_state(807.0, 1000.0, 0.3 * k, pn, pe)
    far_wp = far[:, [f16.PN, f16.PE]] + 1e5 * np.stack([np.cos(far[:, f16.PSI] + 0.4),
                                                        np.sin(far[:, f16.PSI] + 0.4)], 1)
    model = FleetModel(np.concatenate([wp, far_wp]), h_set=sc.altitude, v_set=sc.speed)
    return model, np.concatenate([x, far])


class _Scenario:
    """Duck-types CircleScenario for run_bsa."""

    def __init__(self, model: FleetModel, x0: np.ndarray) -> None:
        self._model, self._x0 = model, x0
        self.n, self.diameter = model.n, 70000.0

    def model(self, **kwargs: object) -> FleetModel:
        return self._model

    def initial_state(self) -> np.ndarray:
        return self._x0.copy()


@pytest.fixture(scope="module")
def bsa_states(networks):
    """Fleet states of a short Black-Box Simplex run (no deadlines: deterministic)."""
    model, x0 = _fleet_with_bystanders()
    run = run_bsa(_Scenario(model, x0), steps=14, networks=networks)
    return model, [np.asarray(s) for s in run.trace.states[:-1]]


def test_incremental_rollouts_give_the_full_rollouts_proposals(networks, bsa_states):
    model, states = bsa_states
    checker = FleetChecker(model, 1500.0)
    full = AcasXuLBC(model, networks, checker, incremental=False)
    inc = AcasXuLBC(model, networks, checker, incremental=True)
    for x in states:
        z = WaypointAC(model.n)(x)
        a, b = full(x, z), inc(x, z)
        np.testing.assert_array_equal(b.commands, a.commands)
    assert full.stats.reused_periods == 0
    # The comparison means something only if reuse happened.
    assert inc.stats.reused_periods > 0
    assert inc.stats.terminal_attempts == full.stats.terminal_attempts


def test_incremental_tail_equals_a_fresh_flight(networks):
    """The assembled tail (reused aircraft) is bit for bit the flight of the whole tail."""
    model, x0 = _fleet_with_bystanders()
    checker = FleetChecker(model, 1500.0)
    lbc = AcasXuLBC(model, networks, checker)
    x = x0.copy()
    periods = checker.straight_tail_periods
    straight = np.full(model.n, float(STRAIGHT))
    first = model.simulate(x, np.tile(straight, (periods, 1)), record_every=1)
    from bbverify.aircraft.controllers import _Tail

    prev = _Tail(first)
    reused = np.zeros(model.n, dtype=bool)
    reused[[0, 3, 8, 10]] = True
    u = np.where(reused, float(STRAIGHT), 1.0)
    end, _, _ = lbc._period(x, u, prev)
    tail = lbc._tail(end, prev, reused)
    fresh = model.simulate(end, np.tile(straight, (periods, 1)), record_every=1)
    np.testing.assert_array_equal(tail.states, fresh.states)
    np.testing.assert_array_equal(tail.positions, fresh.positions)
    np.testing.assert_array_equal(tail.admissible, fresh.admissible)
    assert tail.completed


def test_anytime_returns_a_screened_prefix_of_the_full_proposal(networks, bsa_states):
    model, states = bsa_states
    checker = FleetChecker(model, 1500.0)
    full = AcasXuLBC(model, networks, checker)
    fired = 0
    for x in states:
        z = WaypointAC(model.n)(x)
        ref = full(x, z)
        # A huge budget never runs out; a planted attempt cost larger than it makes the
        # rule fire at the first screened prefix (no clock involved).
        lbc = AcasXuLBC(model, networks, checker, budget=1e6)
        lbc._attempt_cost = 1e9
        p = lbc(x, z)
        assert lbc.stats.terminal_attempts == 0
        k = len(p) - 1
        np.testing.assert_array_equal(p.commands[:k], ref.commands[:k])
        assert np.all(p.commands[-1] == STRAIGHT)
        if lbc.stats.anytime:
            fired += 1
            end = model.simulate(x.reshape(model.n, -1), p.commands[:k])
            assert checker.quick_diverging(np.asarray(end.states[-1]))
    assert fired > 0


def test_anytime_never_fires_without_a_budget(networks):
    model, x0 = _fleet_with_bystanders()
    checker = FleetChecker(model, 1500.0)
    a = AcasXuLBC(model, networks, checker)
    a._attempt_cost = 1e9
    b = AcasXuLBC(model, networks, checker, anytime=False, budget=1e6)
    b._attempt_cost = 1e9
    x = x0.reshape(-1)
    z = WaypointAC(model.n)(x)
    np.testing.assert_array_equal(a(x, z).commands, b(x, z).commands)
    assert a.stats.anytime == 0
    assert b.stats.anytime == 0


def _same_result(a, b):
    assert (a.verdict, a.reason, repr(a.min_margin)) == (b.verdict, b.reason, repr(b.min_margin))
    ca, cb = a.certificate, b.certificate
    assert (ca is None) == (cb is None)
    if ca is not None:
        np.testing.assert_array_equal(ca.commands, cb.commands)
        assert ca.min_separation == cb.min_separation
        for name in ("state", "track", "speed_lo", "speed_hi", "witness"):
            np.testing.assert_array_equal(getattr(ca.terminal, name), getattr(cb.terminal, name))


def test_offered_flights_give_the_flown_checks_results(networks, bsa_states):
    """The DM's producer with the LBC's flights returns what flying returns, bit for bit,
    and the kernel (which flies everything itself) agrees."""
    from bbverify import kernel

    model, states = bsa_states
    offered = FleetChecker(model, 1500.0, accept_flights=True)
    flying = FleetChecker(model, 1500.0)
    lbc = AcasXuLBC(model, networks, offered)
    used = 0
    for x in states:
        p = lbc(x, WaypointAC(model.n)(x))
        used += offered._take_offer(x, p.commands) is not None
        a, b = offered.check(x, p), flying.check(x, p)
        _same_result(a, b)
        if a.certificate is not None:
            assert kernel.check(a.certificate, offered.problem).verdict == b.verdict
    assert used > 0


def test_an_offer_for_another_sequence_or_state_is_ignored(networks, bsa_states):
    model, states = bsa_states
    checker = FleetChecker(model, 1500.0, accept_flights=True)
    lbc = AcasXuLBC(model, networks, checker)
    for x in states:  # the first state whose proposal the LBC certified (so offered)
        p = lbc(x, WaypointAC(model.n)(x))
        if checker._take_offer(x, p.commands) is not None:
            break
    else:
        pytest.fail("no proposal was certified by the LBC along the run")
    other = p.commands.copy()
    other[0, 0] = 1.0
    assert checker._take_offer(x, other) is None
    y = x.copy()
    y[0] += 1e-9
    assert checker._take_offer(y, p.commands) is None
    # A checker that does not accept flights never takes one.
    plain = FleetChecker(model, 1500.0)
    AcasXuLBC(model, networks, plain)(x, WaypointAC(model.n)(x))
    assert plain._take_offer(x, p.commands) is None
