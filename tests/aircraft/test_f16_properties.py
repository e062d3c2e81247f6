"""Property-based tests that try to break the model's and the integrator's claims.

Claims under attack:
* batching is exact: a fleet is the same as its aircraft one by one, in any order
  (so the DM's rollout model is the plant, whatever the fleet size);
* the per-step admissibility flags of a rollout are exactly ``admissible`` of the
  states it produced, and every recorded state and position is finite (no NaN
  reaches a safety check), including runs that leave the model's domain;
* ``limit_margins`` never returns NaN, and ``admissible`` is "finite and every
  margin >= 0";
* the autopilots respect their documented command ranges;
* segments with unchanged modes are the same as one long run.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import bbverify.aircraft.f16 as f16

finite = st.floats(allow_nan=False, allow_infinity=False)


@st.composite
def states(draw: st.DrawFn, n: int | None = None) -> np.ndarray:
    """Fleet states inside the reference's hard domain, often outside the tables."""
    n = draw(st.integers(1, 4)) if n is None else n
    rows = []
    for _ in range(n):
        x = np.zeros(16)
        x[f16.VT] = draw(st.floats(250.0, 1100.0))
        x[f16.ALPHA] = draw(st.floats(-0.3, 0.9))
        x[f16.BETA] = draw(st.floats(-0.4, 0.4))
        x[f16.PHI] = draw(st.floats(-math.pi, math.pi))
        x[f16.THETA] = draw(st.floats(-1.2, 1.2))
        x[f16.PSI] = draw(st.floats(-7.0, 7.0))
        x[f16.P] = draw(st.floats(-2.0, 2.0))
        x[f16.Q] = draw(st.floats(-1.0, 1.0))
        x[f16.R] = draw(st.floats(-1.0, 1.0))
        x[f16.PN] = draw(st.floats(-1e5, 1e5))
        x[f16.PE] = draw(st.floats(-1e5, 1e5))
        x[f16.H] = draw(st.floats(-500.0, 55000.0))
        x[f16.POW] = draw(st.floats(0.0, 100.0))
        x[13:] = [draw(st.floats(-2.0, 2.0)) for _ in range(3)]
        rows.append(x)
    return np.array(rows)


@st.composite
def mode_rows(draw: st.DrawFn, n: int) -> tuple[np.ndarray, np.ndarray]:
    modes = np.array(
        [draw(st.sampled_from(list(f16.Mode))) for _ in range(n)], dtype=np.int64
    )
    params = np.zeros((n, f16.NUM_PARAMS))
    for i, m in enumerate(modes):
        h = draw(st.floats(0.0, 40000.0))
        v = draw(st.floats(300.0, 1000.0))
        if m in (f16.BANK_HOLD, f16.CIRCLE):
            params[i] = [draw(st.floats(-1.5, 1.5)), h, v, 0.0]
        elif m == f16.WAYPOINT:
            params[i] = [draw(st.floats(-1e5, 1e5)), draw(st.floats(-1e5, 1e5)), h, v]
        elif m == f16.CONSTANT:
            params[i] = [
                draw(st.floats(-1.0, 6.0)),
                draw(st.floats(-1.0, 1.0)),
                draw(st.floats(-0.5, 0.5)),
                draw(st.floats(-0.2, 1.2)),
            ]
        else:
            params[i] = [h, v, 0.0, 0.0]
    return modes, params


@given(x=states(), data=st.data(), model=st.sampled_from(["morelli", "stevens"]))
def test_batched_derivative_equals_rows_in_any_order(
    x: np.ndarray, data: st.DataObject, model: str
) -> None:
    u = np.array([[data.draw(st.floats(-1.0, 6.0)), data.draw(st.floats(-2.0, 2.0)),
                   data.draw(st.floats(-1.0, 1.0)), data.draw(st.floats(-0.2, 1.2))] for _ in range(len(x))])  # fmt: skip
    batch = f16.derivative(x, u, model=model)
    assert np.isfinite(batch).all()
    for i in range(len(x)):
        np.testing.assert_array_equal(f16.derivative(x[i], u[i], model=model), batch[i])
    perm = np.array(data.draw(st.permutations(range(len(x)))))
    np.testing.assert_array_equal(
        f16.derivative(x[perm], u[perm], model=model), batch[perm]
    )


@settings(max_examples=30)
@given(x=states(), data=st.data())
def test_fleet_rollout_equals_solo_rollouts_and_flags_are_exact(
    x: np.ndarray, data: st.DataObject
) -> None:
    modes, params = data.draw(mode_rows(len(x)))
    r = f16.simulate(x, modes, params, 1.0)
    states_all = np.asarray(r.states)
    assert np.isfinite(states_all).all()
    assert np.isfinite(r.positions).all()
    # flags are exactly the predicate on the produced states (up to a stop; after
    # it every step is flagged for every aircraft, checked below)
    for kk in range(r.completed_steps + 1):
        np.testing.assert_array_equal(r.admissible[kk], f16.admissible(states_all[kk]))
    np.testing.assert_array_equal(r.positions[:, :, 0], states_all[:, :, f16.PN])
    np.testing.assert_array_equal(r.positions[:, :, 1], states_all[:, :, f16.PE])
    for i in range(len(x)):
        solo = f16.simulate(x[i : i + 1], modes[i : i + 1], params[i : i + 1], 1.0)
        if r.completed:
            np.testing.assert_array_equal(
                np.asarray(solo.states)[:, 0], states_all[:, i]
            )
    if not r.completed:
        stop = r.completed_steps
        assert not r.admissible[stop + 1 :].any()
        np.testing.assert_array_equal(
            states_all[stop + 1 :],
            np.broadcast_to(states_all[stop], states_all[stop + 1 :].shape),
        )


@settings(max_examples=30)
@given(x=states(n=2), data=st.data())
def test_unchanged_segments_equal_one_run(x: np.ndarray, data: st.DataObject) -> None:
    modes, params = data.draw(mode_rows(2))
    one = f16.simulate(x, modes, params, 1.0)
    seg = f16.simulate_segments(x, np.stack([modes] * 5), np.stack([params] * 5), 0.2)
    np.testing.assert_array_equal(np.asarray(one.states), np.asarray(seg.states))
    np.testing.assert_array_equal(one.admissible, seg.admissible)


@given(
    x=st.lists(
        st.one_of(finite, st.just(math.nan), st.just(math.inf), st.just(-math.inf)),
        min_size=16,
        max_size=16,
    )
)
def test_margins_never_nan(x: list[float]) -> None:
    arr = np.array(x)
    m = f16.limit_margins(arr)
    assert m.shape == (len(f16.LIMIT_NAMES),)
    assert not np.isnan(m).any()
    ok = bool(f16.admissible(arr))
    assert ok == (bool(np.isfinite(arr).all()) and bool((m >= 0).all()))
    if not np.isfinite(arr).all():
        assert not ok
        assert (m == -np.inf).all()


@given(x=states())
def test_admissible_matches_documented_bounds(x: np.ndarray) -> None:
    lim = f16.DEFAULT_LIMITS
    h = x[:, f16.H]
    temp = np.where(h >= 35000.0, 390.0, 519.0 * (1 - 0.703e-5 * h))
    mach = x[:, f16.VT] / np.sqrt(1.4 * 1716.3 * temp)
    expected = (
        (x[:, f16.ALPHA] >= math.radians(-10)) & (x[:, f16.ALPHA] <= math.radians(45))
        & (np.abs(x[:, f16.BETA]) <= math.radians(30))
        & (x[:, f16.VT] >= 200) & (x[:, f16.VT] <= 3000)
        & (h >= 0) & (h <= 50000) & (mach <= 1.0)
        & (0.5 * 2.377e-3 * (1 - 0.703e-5 * h) ** 4.14 * x[:, f16.VT] ** 2 <= 1200.0)
    )  # fmt: skip
    assert lim.alpha_max == pytest.approx(math.radians(45))
    np.testing.assert_array_equal(f16.admissible(x), expected)


@given(x=states(), data=st.data())
def test_autopilot_command_ranges(x: np.ndarray, data: st.DataObject) -> None:
    modes, params = data.draw(mode_rows(len(x)))
    u = f16.autopilot(x, modes, params)
    assert np.isfinite(u).all()
    bounded = np.isin(
        modes,
        [f16.STRAIGHT_LEVEL, f16.BANK_HOLD, f16.CIRCLE, f16.WAYPOINT, f16.REF_LEVEL],
    )
    assert (u[bounded, 0] >= -1.0).all()
    assert (u[bounded, 0] <= 4.0).all()
    assert (u[bounded, 3] >= 0.0).all()
    assert (u[bounded, 3] <= 1.0).all()
    assert (u[bounded, 2] == 0.0).all()
    sl = modes == f16.REF_SL
    assert (u[sl, 0] >= -1.0).all()
    assert (u[sl, 0] <= 6.0).all()
    # the roll law with the +-65 deg clip, for the bank modes
    bank = np.isin(modes, [f16.BANK_HOLD, f16.CIRCLE])
    phi_cmd = np.clip(params[bank, 0], -math.radians(65), math.radians(65))
    np.testing.assert_allclose(
        u[bank, 1],
        0.75 * (phi_cmd - x[bank, f16.PHI]) - 0.5 * x[bank, f16.P],
        rtol=1e-12,
        atol=1e-12,
    )


def test_run_leaving_the_domain_stops_and_is_flagged() -> None:
    """A hard pull at low speed bleeds speed below 200 ft/s: the run must stop, flag
    every later step, keep positions finite and frozen, and rollout() must raise."""
    x0 = f16.initial_state(230.0, 5000.0, 0.0, 0.0, 0.0)
    x0[f16.ALPHA] = 0.3
    x0[f16.THETA] = 0.8
    params = [[6.0, 0.0, 0.0, -1.0]]
    r = f16.simulate(x0, [f16.CONSTANT], params, 30.0)
    assert not r.completed
    stop = r.completed_steps
    assert 0 < stop < r.positions.shape[0] - 1
    assert not r.admissible[stop + 1 :].any()
    assert not r.all_admissible
    assert np.isfinite(np.asarray(r.states)).all()
    np.testing.assert_array_equal(
        r.positions[stop + 1 :],
        np.broadcast_to(r.positions[stop], r.positions[stop + 1 :].shape),
    )
    first_bad = r.first_inadmissible_step()
    assert first_bad is not None
    assert first_bad <= stop + 1
    with pytest.raises(f16.ModelDomainError):
        f16.rollout(x0, [f16.CONSTANT], params, 30.0)
    r45 = f16.simulate(x0, [f16.CONSTANT], params, 30.0, integrator="rk45")
    assert not r45.completed
    assert np.isfinite(np.asarray(r45.states)).all()
    assert not r45.admissible[r45.completed_steps + 1 :].any()


def test_straight_and_level_hold() -> None:
    """From the 502 ft/s trim point sped up to 807 ft/s, STRAIGHT_LEVEL settles to the set points."""
    x0 = f16.initial_state(807.0, 1000.0, 0.3, 0.0, 0.0)
    r = f16.simulate(x0, [f16.STRAIGHT_LEVEL], [[1000.0, 807.0, 0.0, 0.0]], 60.0)
    last = np.asarray(r.states)[-600:, 0]
    assert r.all_admissible
    assert np.abs(last[:, f16.H] - 1000.0).max() < 15.0
    assert np.abs(last[:, f16.VT] - 807.0).max() < 2.0
    assert np.abs(last[:, f16.PHI]).max() < 1e-3
    assert np.abs(last[:, f16.PSI] - 0.3).max() < 0.01


def test_circle_radius() -> None:
    """CIRCLE at 807 ft/s and 54 deg bank flies the documented circle (~15 200 ft)."""
    x0 = f16.initial_state(807.0, 1000.0, 0.0, 0.0, 0.0)
    r = f16.simulate(
        x0,
        [f16.CIRCLE],
        [[math.radians(54.0), 1000.0, 807.0, 0.0]],
        120.0,
        record_every=3,
    )
    xs = np.asarray(r.states)[r.states.shape[0] // 2 :, 0]  # after the transient
    pn, pe = xs[:, f16.PN], xs[:, f16.PE]
    # algebraic circle fit
    a = np.column_stack([pn, pe, np.ones_like(pn)])
    sol, *_ = np.linalg.lstsq(a, pn**2 + pe**2, rcond=None)
    cn, ce = sol[0] / 2, sol[1] / 2
    radius = math.sqrt(sol[2] + cn**2 + ce**2)
    ideal = f16.turn_radius(807.0, math.radians(54.0))
    assert ideal == pytest.approx(14708.0, rel=1e-3)
    # documented: the flown circle is ~3.3 % wider than the ideal level turn
    assert radius == pytest.approx(15200.0, rel=0.01)
    assert 1.0 < radius / ideal < 1.05
    # clockwise: heading increases
    assert xs[-1, f16.PSI] > xs[0, f16.PSI]
    assert np.std(np.hypot(pn - cn, pe - ce)) < 20.0
    assert r.all_admissible
    assert f16.bank_for_radius(807.0, ideal) == pytest.approx(
        math.radians(54.0), rel=1e-12
    )


@settings(max_examples=20)
@given(x=states(n=3), data=st.data(), every=st.sampled_from([2, 3, 5, 10]))
def test_record_every_subsamples_states_but_keeps_every_position(
    x: np.ndarray, data: st.DataObject, every: int
) -> None:
    """Recording fewer states must not thin the positions/flags a safety check reads."""
    modes, params = data.draw(mode_rows(3))
    full = f16.simulate(x, modes, params, 1.0)
    thin = f16.simulate(x, modes, params, 1.0, record_every=every)
    np.testing.assert_array_equal(
        np.asarray(thin.states), np.asarray(full.states)[::every]
    )
    np.testing.assert_array_equal(thin.positions, full.positions)
    np.testing.assert_array_equal(thin.admissible, full.admissible)
    np.testing.assert_array_equal(thin.times, full.step_times[::every])
