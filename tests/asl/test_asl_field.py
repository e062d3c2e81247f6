"""THM-ASL step 2: the generic reduced field is the flown model, and its enclosures hold.

* On floats, ``straight_level_terms`` equals the compiled closed loop
  (``_kernels.closed_loop_batch``, mode STRAIGHT_LEVEL, Morelli, flags 0)
  bit for bit: the source repeats the model's operations in the model's order,
  so the stated tolerance is 0 ulp (hypothesis, states near and far from trim).
* The 13 reduced derivatives do not depend on PSI, PN, PE.
* On interval boxes the enclosure contains the float field at points of the box
  (to the float's rounding, 1e-12 relative), and the interval Jacobian contains
  central finite differences up to their truncation + rounding error.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from bbverify.aircraft.f16 import _kernels
from bbverify.aircraft.f16._asl_field import LATERAL, REDUCED, straight_level_terms
from bbverify.aircraft.f16._interval import UndecidedBranch, iv_vars

H_CMD, V_CMD = 1000.0, 807.0
RED = list(REDUCED)
# the settled equilibrium (reduced), see proofs/THM-ASL.md
XSTAR = np.array([806.1252884318114, -0.007500010233405137, 0.0, 0.0, -0.007500010233405137,
                  0.0, 0.0, 0.0, 1000.0056249889828, 23.260072309540835, 0.15662425368376304,
                  0.0, 0.0])  # fmt: skip
# typical excursions of each reduced state (ft/s, rad, rad/s, ft, percent, integrators)
SPREAD = np.array(
    [60.0, 0.08, 0.05, 0.4, 0.1, 0.5, 0.3, 0.3, 800.0, 30.0, 1.0, 0.1, 0.1]
)


def numba_field(x16: np.ndarray) -> np.ndarray:
    out = np.empty((1, 16))
    _kernels.closed_loop_batch(
        x16.reshape(1, 16).copy(),
        np.array([_kernels.MODE_STRAIGHT_LEVEL]),
        np.array([[H_CMD, V_CMD, 0.0, 0.0]]),
        0,
        0,
        out,
    )
    return out[0]


def full_state(z: np.ndarray, psi: float, pn: float, pe: float) -> np.ndarray:
    x = np.zeros(16)
    x[RED] = z
    x[5], x[9], x[10] = psi, pn, pe
    return x


def reduced_states(scales=(1e-8, 1e-4, 1e-2, 0.3, 1.0)):
    scale = st.sampled_from(scales)
    unit = st.lists(st.floats(-1.0, 1.0), min_size=13, max_size=13)
    return st.tuples(scale, unit).map(lambda t: XSTAR + t[0] * np.array(t[1]) * SPREAD)


@given(z=reduced_states(), psi=st.floats(-10.0, 10.0), pn=st.floats(-1e6, 1e6),
       pe=st.floats(-1e6, 1e6))  # fmt: skip
@settings(max_examples=200)
def test_float_field_is_the_compiled_model_bit_for_bit(z, psi, pn, pe) -> None:
    ours = np.array(straight_level_terms([float(v) for v in z], H_CMD, V_CMD).xd)
    theirs = numba_field(full_state(z, psi, pn, pe))[RED]
    assert np.array_equal(ours, theirs), np.max(np.abs(ours - theirs))


@given(z=reduced_states(), a=st.tuples(st.floats(-10, 10), st.floats(-1e6, 1e6), st.floats(-1e6, 1e6)),
       b=st.tuples(st.floats(-10, 10), st.floats(-1e6, 1e6), st.floats(-1e6, 1e6)))  # fmt: skip
@settings(max_examples=100)
def test_reduced_derivatives_do_not_depend_on_psi_pn_pe(z, a, b) -> None:
    fa = numba_field(full_state(z, *a))[RED]
    fb = numba_field(full_state(z, *b))[RED]
    assert np.array_equal(fa, fb)


def test_heading_rate_and_track_match_the_model() -> None:
    rng = np.random.default_rng(3)
    for _ in range(50):
        z = XSTAR + 0.1 * rng.uniform(-1, 1, 13) * SPREAD
        psi = float(rng.uniform(-3, 3))
        f = numba_field(full_state(z, psi, 0.0, 0.0))
        t = straight_level_terms([float(v) for v in z], H_CMD, V_CMD)
        assert t.psi_dot == f[5]
        # ground velocity = (vn0, ve0) turned by psi; 1e-12 relative (one rotation)
        vn = t.vn0 * math.cos(psi) - t.ve0 * math.sin(psi)
        ve = t.vn0 * math.sin(psi) + t.ve0 * math.cos(psi)
        assert abs(vn - f[9]) <= 1e-12 * 900
        assert abs(ve - f[10]) <= 1e-12 * 900


@given(
    z=reduced_states((1e-8, 1e-4, 1e-2, 0.1)),
    w=st.floats(1e-7, 1e-3),
    fr=st.lists(st.floats(0, 1), min_size=13, max_size=13),
)
@settings(max_examples=25)
def test_interval_field_encloses_points_and_jacobian(z, w, fr) -> None:
    half = w * SPREAD
    lo, hi = z - half, z + half
    try:
        box = straight_level_terms(iv_vars(lo, hi), H_CMD, V_CMD)
    except UndecidedBranch:
        # a box across a model branch (throttle, power lag, ...) is refused, not enclosed
        assume(False)
    y = np.clip(lo + (hi - lo) * np.array(fr), lo, hi)
    f = straight_level_terms([float(v) for v in y], H_CMD, V_CMD).xd
    for i in range(13):
        tol = 1e-12 * max(1.0, abs(f[i]))
        assert box.xd[i].lo - tol <= f[i] <= box.xd[i].hi + tol, i
    # the exact derivative at y lies in the box gradient: the degenerate-box
    # enclosure at y (which contains it) must meet the box enclosure
    pt = straight_level_terms(iv_vars(y, y), H_CMD, V_CMD)
    for i in range(13):
        assert np.all(pt.xd[i].ghi >= box.xd[i].glo)
        assert np.all(pt.xd[i].glo <= box.xd[i].ghi)


def test_jacobian_against_finite_differences() -> None:
    """Central differences at x*: truncation O(h^2 f''') + rounding O(eps |f| / h)."""
    z = XSTAR.copy()
    pt = straight_level_terms(iv_vars(z, z), H_CMD, V_CMD)
    jl = np.array([v.glo for v in pt.xd])
    jh = np.array([v.ghi for v in pt.xd])
    for j in range(13):
        h = 1e-6 * SPREAD[j]
        e = np.zeros(13)
        e[j] = h
        fp = np.array(straight_level_terms(list(z + e), H_CMD, V_CMD).xd)
        fm = np.array(straight_level_terms(list(z - e), H_CMD, V_CMD).xd)
        fd = (fp - fm) / (2 * h)
        fmag = np.maximum(np.abs(fp), np.abs(fm)) + 1.0
        tol = 1e-4 * (np.abs(jl[:, j]) + 1.0) + 1e-13 * fmag / h
        assert np.all(fd >= jl[:, j] - tol), j
        assert np.all(fd <= jh[:, j] + tol), j


def test_lateral_zero_at_q_zero_is_exact() -> None:
    """Lateral states 0 and q = 0: the lateral derivatives vanish exactly (floats and boxes)."""
    rng = np.random.default_rng(5)
    for _ in range(30):
        z = XSTAR + 0.2 * rng.uniform(-1, 1, 13) * SPREAD
        z[list(LATERAL)] = 0.0
        z[6] = 0.0
        f = straight_level_terms([float(v) for v in z], H_CMD, V_CMD)
        assert all(f.xd[i] == 0.0 for i in LATERAL)
        assert f.psi_dot == 0.0
        assert f.ve0 == 0.0
    z = XSTAR.copy()
    z[6] = 1e-3  # a pitch rate excites roll and yaw through the engine's momentum
    f = straight_level_terms([float(v) for v in z], H_CMD, V_CMD)
    assert f.xd[5] != 0.0


@pytest.mark.parametrize("bad", [12, 14])
def test_wrong_length_is_rejected(bad: int) -> None:
    with pytest.raises(ValueError, match="expected 13"):
        straight_level_terms([0.0] * bad, H_CMD, V_CMD)


@given(
    a=st.floats(-12.0, 50.0),
    b=st.floats(-12.0, 50.0),
    t=st.floats(0, 1),
    j=st.integers(0, 8),
)
@settings(max_examples=150)
def test_damping_table_across_cells_is_enclosed(a, b, t, j) -> None:
    """Boxes of alpha (deg) spanning breakpoints and the extrapolated ends: hull of the pieces."""
    from bbverify.aircraft.f16._asl_field import _dampp
    from bbverify.aircraft.f16._model import stevens_dampp

    lo, hi = min(a, b), max(a, b)
    (x,) = iv_vars([lo], [hi])
    enc = _dampp(x, j)
    v = min(max(lo + (hi - lo) * t, lo), hi)
    out = np.empty(9)
    stevens_dampp(v, out)
    tol = 1e-12 * max(1.0, abs(out[j]))
    assert enc.lo - tol <= out[j] <= enc.hi + tol
    # one-sided slopes of the piecewise-linear table lie in the gradient hull
    for h in (1e-6, -1e-6):
        w = v + h
        if lo <= w <= hi:
            stevens_dampp(w, out2 := np.empty(9))
            slope = (out2[j] - out[j]) / h
            assert enc.glo[0] - 1e-6 <= slope <= enc.ghi[0] + 1e-6


@given(p=st.tuples(st.floats(0.0, 100.0), st.floats(0.0, 100.0)),
       h=st.tuples(st.floats(0.0, 60000.0), st.floats(0.0, 60000.0)),
       m=st.tuples(st.floats(0.0, 1.3), st.floats(0.0, 1.3)),
       t=st.tuples(st.floats(0, 1), st.floats(0, 1), st.floats(0, 1)))  # fmt: skip
@settings(max_examples=150)
def test_thrust_table_across_cells_is_enclosed(p, h, m, t) -> None:
    """Altitude/Mach boxes across thrust-table cells: hull of the cells' bilinear pieces."""
    from bbverify.aircraft.f16._asl_field import _thrust
    from bbverify.aircraft.f16._interval import UndecidedBranch
    from bbverify.aircraft.f16._model import thrust

    (plo, phi), (hlo, hhi), (mlo, mhi) = sorted(p), sorted(h), sorted(m)
    pw, alt, mach = iv_vars([plo, hlo, mlo], [phi, hhi, mhi])
    try:
        enc = _thrust(pw, alt, mach)
    except UndecidedBranch:
        assume(False)  # power straddles 50 %: a branch, not a continuous piece
    pv = min(max(plo + (phi - plo) * t[0], plo), phi)
    hv = min(max(hlo + (hhi - hlo) * t[1], hlo), hhi)
    mv = min(max(mlo + (mhi - mlo) * t[2], mlo), mhi)
    f = thrust(pv, hv, mv)
    tol = 1e-11 * max(1.0, abs(f))
    assert enc.lo - tol <= f <= enc.hi + tol
