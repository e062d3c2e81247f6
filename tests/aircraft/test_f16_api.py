"""The public API of bbverify.aircraft.f16 is exactly the documented list."""

from __future__ import annotations

import numpy as np
import pytest

import bbverify.aircraft.f16 as f16

DOCUMENTED = {
    # state indices and trim
    "VT", "ALPHA", "BETA", "PHI", "THETA", "PSI", "P", "Q", "R", "PN", "PE", "H", "POW",
    "INT_NZ", "INT_PS", "INT_NY_R", "NUM_STATES", "XEQUIL", "UEQUIL",
    # dynamics
    "derivative", "derivative_outputs", "DerivativeOutputs", "plant_derivative", "initial_state",
    # autopilots
    "Mode", "STRAIGHT_LEVEL", "BANK_HOLD", "CIRCLE", "WAYPOINT", "REF_SL", "REF_LEVEL",
    "CONSTANT", "NUM_PARAMS", "ADVISORY_BANK_DEG", "autopilot", "advisory_params",
    "turn_radius", "bank_for_radius",
    # limits
    "ModelLimits", "DEFAULT_LIMITS", "LIMIT_NAMES", "admissible", "limit_margins",
    # simulation
    "DT", "Rollout", "ModelDomainError", "rollout", "rollout_segments", "simulate",
    "simulate_segments", "simulate_waypoint_sequence",
    # reference scenario conventions
    "WP_EXAMPLE_WAYPOINTS", "acas_replay", "straight_ahead_waypoint",
}  # fmt: skip


def test_all_is_the_documented_api() -> None:
    assert set(f16.__all__) == DOCUMENTED
    assert len(f16.__all__) == len(set(f16.__all__))
    for name in f16.__all__:
        assert hasattr(f16, name), name


def test_state_layout_and_constants_are_read_only() -> None:
    assert (f16.VT, f16.PN, f16.PE, f16.H, f16.POW, f16.INT_NY_R, f16.NUM_STATES) == (
        0,
        9,
        10,
        11,
        12,
        15,
        16,
    )
    assert f16.XEQUIL.shape == (13,)
    assert f16.UEQUIL.shape == (4,)
    assert not f16.XEQUIL.flags.writeable
    assert not f16.UEQUIL.flags.writeable
    x = f16.initial_state(807.0, 1000.0, np.pi, 25000.0, 0.0)
    np.testing.assert_array_equal(
        x[[f16.VT, f16.PSI, f16.PN, f16.PE, f16.H]],
        [807.0, np.pi, 25000.0, 0.0, 1000.0],
    )
    np.testing.assert_array_equal(x[f16.INT_NZ :], 0.0)
    np.testing.assert_array_equal(
        x[[f16.ALPHA, f16.THETA, f16.POW]], f16.XEQUIL[[1, 4, 12]]
    )


def test_shapes_single_and_fleet() -> None:
    x = np.stack(
        [f16.initial_state(807.0, 1000.0, 0.1 * i, 0.0, 0.0) for i in range(3)]
    )
    assert f16.derivative(x[0], np.zeros(4)).shape == (16,)
    assert f16.derivative(x, np.zeros((3, 4))).shape == (3, 16)
    assert f16.derivative(x, np.zeros(4)).shape == (3, 16)  # one command for all
    params = np.tile([1000.0, 807.0, 0.0, 0.0], (3, 1))
    modes = np.full(3, f16.STRAIGHT_LEVEL)
    assert f16.autopilot(x, modes, params).shape == (3, 4)
    assert f16.rollout(x, modes, params, 1.0, record_every=3).shape == (11, 3, 16)
    seg = f16.rollout_segments(x, np.stack([modes] * 2), np.stack([params] * 2), 0.5)
    assert seg.shape == (31, 3, 16)
    r = f16.simulate_segments(
        x, np.stack([modes] * 2), np.stack([params] * 2), 0.5, record_every=5
    )
    assert r.states.shape == (7, 3, 16)
    assert r.positions.shape == (31, 3, 2)
    assert r.admissible.shape == (31, 3)
    assert r.times.shape == (7,)
    assert r.step_times.shape == (31,)
    assert not r.states.flags.writeable
    assert f16.limit_margins(x).shape == (3, len(f16.LIMIT_NAMES))
    assert f16.admissible(x).shape == (3,)


def test_reference_helpers() -> None:
    x = f16.initial_state(807.0, 1000.0, np.pi, 25000.0, 0.0)  # heading south
    east, north, h = f16.straight_ahead_waypoint(x)
    assert (east, north, h) == pytest.approx((0.0, -75000.0, 1000.0), abs=1e-6)
    x0 = np.stack([x, f16.initial_state(807.0, 1000.0, 0.0, 0.0, 0.0)])
    modes, params = f16.acas_replay(x0, np.array([[3], [1], [0]]))
    np.testing.assert_array_equal(modes, [[f16.BANK_HOLD, f16.WAYPOINT]] * 3)
    np.testing.assert_allclose(np.degrees(params[:, 0, 0]), [-54.0, -34.0, 0.0])
    np.testing.assert_allclose(
        params[:, 1], [[0.0, 100000.0, 1000.0, 807.0]] * 3, atol=1e-9
    )
