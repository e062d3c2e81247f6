"""The fixed step is numerically stable wherever the state is admissible (qbar limit).

RK4 is stable on the negative real axis for |lambda| dt <= 2.785. The closed
loop's fastest pole grows with dynamic pressure; ``ModelLimits.qbar_max`` = 1200
lbf/ft^2 is chosen so that |lambda| DT <= ~2.45 inside the limit. These tests
re-measure the pole (finite-difference Jacobian of the compiled closed loop at
settled flight, straight and in a 65 deg bank) on both sides of the limit, and
show the oscillation that the limit rules out.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

import bbverify.aircraft.f16 as f16
from bbverify.aircraft.f16 import _kernels, _model

RK4_REAL_AXIS_LIMIT = 2.785


def _field(x: np.ndarray, mode: int, prm: list[float]) -> np.ndarray:
    out = np.empty((1, 16))
    _kernels.closed_loop_batch(
        x[None].copy(), np.array([mode]), np.array([prm]), 0, 0, out
    )
    return out[0]


def _fastest_pole(x: np.ndarray, mode: int, prm: list[float]) -> float:
    jac = np.empty((16, 16))
    for j in range(16):
        d = np.zeros(16)
        d[j] = 1e-6 * max(1.0, abs(x[j]))
        jac[:, j] = (_field(x + d, mode, prm) - _field(x - d, mode, prm)) / (2 * d[j])
    return float(np.abs(np.linalg.eigvals(jac)).max())


def _settled(vt: float, h: float, mode: int, prm: list[float]) -> np.ndarray:
    x0 = f16.initial_state(vt, h, 0.0, 0.0, 0.0)
    r = f16.simulate(x0, [mode], [prm], 20.0, 1.0 / 60.0, record_every=1200)
    return np.asarray(r.states)[-1, 0]


@pytest.mark.parametrize(
    ("vt", "h"),
    [
        (807.0, 1000.0),
        (900.0, 100.0),
        (1000.0, 100.0),
        (1000.0, 5000.0),
        (1050.0, 10000.0),
        (600.0, 100.0),
    ],
)
def test_fastest_pole_inside_the_limit_is_rk4_stable(vt: float, h: float) -> None:
    for mode, prm in (
        (f16.STRAIGHT_LEVEL, [h, vt, 0.0, 0.0]),
        (f16.BANK_HOLD, [math.radians(65.0), h, vt, 0.0]),
    ):
        x = _settled(vt, h, mode, prm)
        qbar = _model.adc(x[f16.VT], x[f16.H])[1]
        assert qbar <= f16.DEFAULT_LIMITS.qbar_max
        assert f16.admissible(x)
        assert _fastest_pole(x, mode, prm) * f16.DT < 2.5 < RK4_REAL_AXIS_LIMIT


def test_beyond_the_limit_the_step_is_unstable_and_flagged() -> None:
    vt, h = (
        1100.0,
        100.0,
    )  # Mach 0.99 near sea level: inside the tables, outside qbar_max
    x = _settled(vt, h, f16.STRAIGHT_LEVEL, [h, vt, 0.0, 0.0])
    assert (
        _fastest_pole(x, f16.STRAIGHT_LEVEL, [h, vt, 0.0, 0.0]) * f16.DT
        > RK4_REAL_AXIS_LIMIT
    )
    assert not f16.admissible(x)
    names = list(f16.LIMIT_NAMES)
    margins = f16.limit_margins(x)
    assert margins[names.index("qbar_max")] < 0
    assert (np.delete(margins, names.index("qbar_max")) >= 0).all()
    # and the oscillation is real: dt = 1/30 s departs from dt = 1/60 s
    x0 = f16.initial_state(vt, h, 0.0, 0.0, 0.0)
    coarse = f16.rollout(x0, [f16.STRAIGHT_LEVEL], [[h, vt, 0.0, 0.0]], 30.0, f16.DT)
    fine = f16.rollout(
        x0, [f16.STRAIGHT_LEVEL], [[h, vt, 0.0, 0.0]], 30.0, f16.DT / 2, record_every=2
    )
    assert (
        np.abs(coarse[-30:, 0, f16.Q]).max() > 100 * np.abs(fine[-30:, 0, f16.Q]).max()
    )
