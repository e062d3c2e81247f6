"""THM-ASL step 4: the trusted runtime API, and simulations that try to break the theorem.

``covers`` returns a cone for settled states of the paper's scenarios, None
outside S and for NaN/inf; then states drawn in S (mostly on its boundary) are
flown for a long time with the project's RK4 and every recorded state must stay
in S (invariance), inside the claimed altitude and ground-speed bounds and
inside the claimed track cone around the starting heading.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from bbverify.aircraft import f16
from bbverify.aircraft.f16 import asl
from bbverify.aircraft.f16._asl_field import REDUCED, straight_level_terms
from bbverify.aircraft.scenarios import CircleScenario

H_CMD, V_CMD = 1000.0, 807.0
RED = list(REDUCED)


@pytest.fixture(scope="module")
def inv() -> asl.StraightLevelInvariant:
    got = asl.proved_invariant(H_CMD, V_CMD, 0, 0)
    assert got is not None
    return got


def test_proved_invariant_only_for_the_proved_setpoints_model_and_flags() -> None:
    assert asl.proved_invariant(H_CMD, V_CMD, 0, 0) is not None
    assert asl.proved_invariant(H_CMD, 806.0, 0, 0) is None
    assert asl.proved_invariant(2000.0, V_CMD, 0, 0) is None
    assert asl.proved_invariant(H_CMD, V_CMD, 1, 0) is None  # Stevens tables
    assert asl.proved_invariant(H_CMD, V_CMD, 0, 1) is None  # FIX_DOUBLE_DAMPING
    assert asl.proved_invariant(H_CMD, V_CMD, 0, 2) is None  # FIX_PS_ALPHA


def _straight(x0: np.ndarray, seconds: float, record_every: int = 30) -> np.ndarray:
    n = x0.shape[0]
    prm = np.tile([H_CMD, V_CMD, 0.0, 0.0], (n, 1))
    return f16.rollout(
        x0, [f16.STRAIGHT_LEVEL] * n, prm, seconds, record_every=record_every
    )


@pytest.mark.parametrize(
    ("n", "diameter"), [(3, 90000), (4, 70000), (7, 70000), (15, 90000)]
)
def test_covers_settled_scenario_states(inv, n: int, diameter: float) -> None:
    """After settle (10 s) + window (6 s) of STRAIGHT flight every aircraft is in S."""
    xs = _straight(CircleScenario(n, diameter).initial_state(), 16.0)
    for x in xs[-1]:
        cone = inv.covers(x)
        assert cone is not None
        assert cone.track_center == x[f16.PSI]
        assert 0.0 < cone.track_halfwidth < math.radians(1.0)
        assert cone.speed_lo <= V_CMD <= cone.speed_hi + 1.0
    # at the settle time alone they are not yet inside (measured V / rho ~ 13)
    assert (
        inv.covers(_straight(CircleScenario(n, diameter).initial_state(), 10.0)[-1][0])
        is None
    )


def test_covers_states_settled_after_a_turn(inv) -> None:
    """20 s of a 30 deg bank, then STRAIGHT: outside S at 10 s, inside at 16 s (measured)."""
    x0 = CircleScenario(3, 90000).initial_state()[:1]
    xb = f16.rollout(
        x0, [f16.BANK_HOLD], [[math.radians(30.0), H_CMD, V_CMD, 0.0]], 20.0
    )[-1]
    xs = _straight(xb, 16.0)
    assert inv.covers(xs[10][0]) is None
    cone = inv.covers(xs[16][0])
    assert cone is not None
    assert cone.track_halfwidth < math.radians(0.2)


def test_covers_rejects_states_outside_s_and_bad_input(inv) -> None:
    x = np.zeros(16)
    x[RED] = inv.xhat
    assert inv.covers(x) is not None
    for j, d in ((0, 5.0), (11, 50.0), (3, 0.01), (1, 0.01)):
        y = x.copy()
        y[j] += d
        assert inv.covers(y) is None, j
    for bad in (np.nan, np.inf, -np.inf):
        y = x.copy()
        y[7] = bad
        assert inv.covers(y) is None
    y = x.copy()
    y[f16.PSI] = np.nan  # the heading is the cone's centre: NaN is rejected too
    assert inv.covers(y) is None
    assert inv.covers(np.zeros(15)) is None


def test_rounding_allowance_is_conservative(inv) -> None:
    """lyapunov_upper >= V computed exactly in rationals, on states near the boundary."""
    from fractions import Fraction

    rng = np.random.default_rng(11)
    for _ in range(20):
        x = _boundary_state(inv, rng.normal(size=13), 0.0, float(rng.uniform(-3, 3)))
        z = [(Fraction(float(a)) - Fraction(float(b))) / Fraction(float(s))
             for a, b, s in zip(x[RED], inv.xhat, inv.scale, strict=True)]  # fmt: skip
        exact = sum(
            Fraction(float(inv.p_matrix[i, j])) * z[i] * z[j]
            for i in range(13)
            for j in range(13)
        )
        assert Fraction(inv.lyapunov_upper(x)) >= exact


def _boundary_state(inv, u: np.ndarray, shrink: float, psi: float) -> np.ndarray:
    u = np.asarray(u, dtype=float)
    # Only the direction matters: normalise it so that u^T P u cannot underflow
    # (hypothesis draws subnormal entries).
    top = float(np.max(np.abs(u)))
    u = np.ones(13) if top == 0.0 else u / top
    v = float(u @ inv.p_matrix @ u)
    z = u * math.sqrt(inv.rho * (1.0 - 1e-9) * (1.0 - shrink) / v)
    x = np.zeros(16)
    x[RED] = inv.xhat + z * inv.scale
    x[f16.PSI] = psi
    return x


@given(u=st.lists(st.floats(-1, 1), min_size=13, max_size=13), psi=st.floats(-4.0, 4.0))
@settings(max_examples=60)
def test_covers_boundary_is_sharp(inv, u, psi) -> None:
    """Just inside the boundary of S: a cone; just outside (1e-7 relative in V): None."""
    inside = _boundary_state(inv, np.array(u), 1e-7, psi)
    outside = _boundary_state(inv, np.array(u), -2e-7, psi)
    assert inv.covers(inside) is not None
    assert inv.covers(outside) is None


def _track_and_speed(x: np.ndarray) -> tuple[float, float]:
    t = straight_level_terms([float(v) for v in x[RED]], H_CMD, V_CMD)
    return x[f16.PSI] + math.atan2(t.ve0, t.vn0), math.hypot(t.vn0, t.ve0)


def _fly_and_check(inv, x0: np.ndarray, seconds: float) -> None:
    cone = inv.covers(x0)
    assert cone is not None
    xs = _straight(x0[None], seconds, record_every=15)[:, 0]
    v = [inv.lyapunov_upper(x) for x in xs]
    assert max(v) <= inv.rho, "left S"
    # V decreases (contraction towards x* inside S), up to RK4 and rounding noise
    assert v[-1] <= v[0]
    assert np.all(xs[:, f16.H] >= cone.alt_lo)
    assert np.all(xs[:, f16.H] <= cone.alt_hi)
    for x in xs[:: max(1, len(xs) // 400)]:
        track, speed = _track_and_speed(x)
        assert abs(track - cone.track_center) <= cone.track_halfwidth
        assert cone.speed_lo <= speed <= cone.speed_hi


@given(u=st.lists(st.floats(-1, 1), min_size=13, max_size=13),
       shrink=st.sampled_from([0.0, 0.0, 0.0, 0.5, 0.99]), psi=st.floats(-4.0, 4.0))  # fmt: skip
@settings(max_examples=12)
@example(u=[0.0] * 12 + [2.2250738585072014e-308], shrink=0.0, psi=0.0)  # once underflowed u^T P u
def test_thm_asl_trajectories_from_s_stay_in_the_cone(inv, u, shrink, psi) -> None:
    """States on (or inside) the boundary of S flown 10 min with RK4 at dt = 1/30 s."""
    _fly_and_check(inv, _boundary_state(inv, np.array(u), shrink, psi), 600.0)


@pytest.mark.slow
@given(u=st.lists(st.floats(-1, 1), min_size=13, max_size=13), psi=st.floats(-4.0, 4.0))
@settings(max_examples=40)
def test_thm_asl_trajectories_from_s_stay_in_the_cone_30_min(inv, u, psi) -> None:
    _fly_and_check(inv, _boundary_state(inv, np.array(u), 0.0, psi), 1800.0)
