"""Bad input gets a clear error naming the argument (never a silent NaN)."""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

import bbverify.aircraft.f16 as f16
from bbverify.errors import DimensionMismatch, InvalidArgument

X0 = f16.initial_state(807.0, 1000.0, 0.0, 0.0, 0.0)
SL = [[1000.0, 807.0, 0.0, 0.0]]


def with_entry(i: int, value: float) -> np.ndarray:
    x = X0.copy()
    x[i] = value
    return x


CASES: list[tuple[str, Callable[..., Any], dict[str, Any], type[Exception], str]] = [
    (
        "x wrong width",
        f16.derivative,
        {"x": np.zeros(15), "u_ref": np.zeros(4)},
        DimensionMismatch,
        "x must have shape",
    ),
    (
        "x 3-D",
        f16.derivative,
        {"x": np.zeros((1, 1, 16)), "u_ref": np.zeros(4)},
        DimensionMismatch,
        "x must have shape",
    ),
    (
        "u wrong width",
        f16.derivative,
        {"x": X0, "u_ref": np.zeros(3)},
        DimensionMismatch,
        "u_ref must have shape",
    ),
    (
        "u rows",
        f16.derivative,
        {"x": np.stack([X0] * 3), "u_ref": np.zeros((2, 4))},
        DimensionMismatch,
        "u_ref has 2 rows",
    ),
    (
        "x nan",
        f16.derivative,
        {"x": with_entry(f16.PHI, math.nan), "u_ref": np.zeros(4)},
        InvalidArgument,
        "x must be finite",
    ),
    (
        "u inf",
        f16.derivative,
        {"x": X0, "u_ref": [0, math.inf, 0, 0]},
        InvalidArgument,
        "u_ref must be finite",
    ),
    (
        "x strings",
        f16.derivative,
        {"x": ["a"] * 16, "u_ref": np.zeros(4)},
        InvalidArgument,
        "x must be numeric",
    ),
    (
        "vt low",
        f16.derivative,
        {"x": with_entry(f16.VT, 150.0), "u_ref": np.zeros(4)},
        InvalidArgument,
        "vt = 150.0",
    ),
    (
        "alpha",
        f16.derivative,
        {"x": with_entry(f16.ALPHA, 2.5), "u_ref": np.zeros(4)},
        InvalidArgument,
        "alpha = 2.5",
    ),
    (
        "h",
        f16.derivative,
        {"x": with_entry(f16.H, -2e4), "u_ref": np.zeros(4)},
        InvalidArgument,
        "h = -20000.0",
    ),
    (
        "model",
        f16.derivative,
        {"x": X0, "u_ref": np.zeros(4), "model": "nasa"},
        InvalidArgument,
        "model must be one of",
    ),
    (
        "mode code",
        f16.autopilot,
        {"x": X0, "modes": 9, "params": SL[0]},
        InvalidArgument,
        "is not a mode code",
    ),
    (
        "mode float",
        f16.autopilot,
        {"x": X0, "modes": 1.0, "params": SL[0]},
        InvalidArgument,
        "integer codes",
    ),
    (
        "params shape",
        f16.autopilot,
        {"x": X0, "modes": 0, "params": [1.0, 2.0]},
        DimensionMismatch,
        "params must have shape",
    ),
    (
        "params nan",
        f16.autopilot,
        {"x": X0, "modes": 0, "params": [math.nan, 807, 0, 0]},
        InvalidArgument,
        "params must be finite",
    ),
    (
        "duration",
        f16.simulate,
        {"x0": X0, "modes": [0], "params": SL, "duration": 0.05},
        InvalidArgument,
        "whole number of steps",
    ),
    (
        "dt",
        f16.simulate,
        {"x0": X0, "modes": [0], "params": SL, "duration": 1.0, "dt": -1.0},
        InvalidArgument,
        "dt must be finite and > 0",
    ),
    (
        "record_every",
        f16.simulate,
        {"x0": X0, "modes": [0], "params": SL, "duration": 1.0, "record_every": 7},
        InvalidArgument,
        "must divide",
    ),
    (
        "integrator",
        f16.simulate,
        {"x0": X0, "modes": [0], "params": SL, "duration": 1.0, "integrator": "euler"},
        InvalidArgument,
        "integrator must be",
    ),
    (
        "segments shape",
        f16.simulate_segments,
        {"x0": X0, "modes": np.zeros((3, 1), dtype=int), "params": np.zeros((2, 1, 4))},
        DimensionMismatch,
        "params must have shape",
    ),
    (
        "x0 out of domain",
        f16.simulate,
        {"x0": with_entry(f16.VT, 100.0), "modes": [0], "params": SL, "duration": 1.0},
        InvalidArgument,
        "vt = 100.0",
    ),
    (
        "x0 nan",
        f16.rollout,
        {
            "x0": with_entry(f16.H, math.nan),
            "modes": [0],
            "params": SL,
            "duration": 1.0,
        },
        InvalidArgument,
        "x0 must be finite",
    ),
    (
        "margins shape",
        f16.limit_margins,
        {"x": np.zeros(12)},
        DimensionMismatch,
        "x must have shape",
    ),
    (
        "advisory",
        f16.advisory_params,
        {"advisory": 5, "h_set": 1000.0, "v_set": 807.0},
        InvalidArgument,
        "codes in 0..4",
    ),
    (
        "turn radius",
        f16.turn_radius,
        {"v": 807.0, "phi": 2.0},
        InvalidArgument,
        "|phi| < pi/2",
    ),
    (
        "initial nan",
        f16.initial_state,
        {"vt": math.nan, "h": 0, "psi": 0, "pn": 0, "pe": 0},
        InvalidArgument,
        "must be finite",
    ),
    (
        "replay cmd shape",
        f16.acas_replay,
        {"x0": np.stack([X0] * 2), "decision_cmd": np.zeros((3, 3), dtype=int)},
        DimensionMismatch,
        "decision_cmd must have shape",
    ),
    (
        "replay segments",
        f16.acas_replay,
        {
            "x0": np.stack([X0] * 2),
            "decision_cmd": np.zeros((3, 1), dtype=int),
            "n_segments": 4,
        },
        InvalidArgument,
        "n_segments must be in 1..3",
    ),
    (
        "replay advisory",
        f16.acas_replay,
        {"x0": np.stack([X0] * 2), "decision_cmd": np.full((3, 1), 7)},
        InvalidArgument,
        "codes in 0..4",
    ),
    (
        "ahead fleet",
        f16.straight_ahead_waypoint,
        {"x": np.stack([X0] * 2)},
        DimensionMismatch,
        "one state",
    ),
    (
        "waypoints",
        f16.simulate_waypoint_sequence,
        {"x0": X0, "waypoints": []},
        InvalidArgument,
        "waypoints must be",
    ),
]


@pytest.mark.parametrize(
    ("label", "func", "kwargs", "exc", "message"), CASES, ids=[c[0] for c in CASES]
)
def test_bad_input_raises_clear_error(
    label: str,
    func: Callable[..., Any],
    kwargs: dict[str, Any],
    exc: type[Exception],
    message: str,
) -> None:
    with pytest.raises(
        exc, match=message.replace("|", r"\|").replace("(", r"\(").replace(")", r"\)")
    ):
        func(**kwargs)


def test_limits_reject_empty_ranges() -> None:
    with pytest.raises(InvalidArgument, match="vt_min"):
        f16.ModelLimits(vt_min=500.0, vt_max=400.0)
    with pytest.raises(InvalidArgument, match="finite"):
        f16.ModelLimits(alt_max=math.inf)


@given(
    i=st.integers(0, 15),
    bad=st.sampled_from([math.nan, math.inf, -math.inf]),
    n=st.integers(1, 5),
    row=st.integers(0, 4),
)
def test_any_non_finite_entry_is_refused(i: int, bad: float, n: int, row: int) -> None:
    x = np.stack([X0] * n)
    x[row % n, i] = bad
    with pytest.raises(
        InvalidArgument,
        match=rf"x must be finite, got {bad} at row {row % n}, column {i}",
    ):
        f16.derivative(x, np.zeros(4))
    with pytest.raises(InvalidArgument):
        f16.autopilot(x, np.zeros(n, dtype=np.int64), np.tile(SL[0], (n, 1)))
    with pytest.raises(InvalidArgument):
        f16.simulate(x, np.zeros(n, dtype=np.int64), np.tile(SL[0], (n, 1)), 0.1)
    assert not f16.admissible(x)[row % n]
