"""Red team 2: the kernel's arithmetic, attacked at the rounding boundary.

Each test below takes one acceptance test of the trusted kernel, finds the quantity
whose sign decides it, and builds inputs where the *computed* value is on the passing
side while the *exact* value (``fractions.Fraction``, or mpmath at 200 digits where
square roots and cosines enter) might not be. Each asserts the sound outcome: whenever
the kernel accepts, the exact quantity passes too. A failing test is a hole. The
first red-team pass is ``tests/boundary/test_redteam.py``.
"""

from __future__ import annotations

import itertools
import math
from fractions import Fraction

import mpmath
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from bbverify import Verdict, kernel
from bbverify.aircraft.geometry import ROUNDING, diverging_witness_margin
from bbverify.kernel import rpi
from bbverify.kernel.divergence import (
    DEFAULT_ARENA,
    DEFAULT_HORIZON_STEPS,
    DivergenceCertificate,
    planar_agents_extra,
    rounding_deficit,
)
from bbverify.robots.model import RobotParams, robot_plant, robot_spec
from reach import _tolerance as tol
from reach.reachability import direction_distance_bound

mpmath.mp.dps = 200
F = Fraction
finite = st.floats(allow_nan=False, allow_infinity=False)


# --------------------------------------------------------------------------------------
# divergence.py: the rounding deficit of the iterated float plant
# --------------------------------------------------------------------------------------
DT = 0.25


def _eta(V: np.ndarray, arena: float, n: int) -> np.ndarray:
    """The per-step position rounding bound of the module docstring (itself an upper bound)."""
    eta = np.minimum(tol.margin(arena + DT * np.abs(V), 4 * n),
                     DT * np.abs(V) * (1.0 + 8.0 * tol.UNIT_ROUNDOFF) + tol.TINY)
    return np.where(V != 0.0, eta, 0.0)


def _exact_deficit(P, V, W, arena=DEFAULT_ARENA, horizon=DEFAULT_HORIZON_STEPS) -> Fraction | None:
    """``K max(0, rho - dt w . dv)`` of pair (0, 1) in exact arithmetic (None: infinite)."""
    eta = _eta(V, arena, P.shape[0])
    k_agent = []
    for a in (0, 1):
        ks = []
        for c in range(2):
            step = F(DT) * abs(F(V[a, c])) - F(eta[a, c])
            if step > 0:
                room = F(arena) - (1 if V[a, c] > 0 else -1) * F(P[a, c])
                ks.append(math.floor(room / step) + 1)
        k_agent.append(min([*ks, F(horizon)]))
    K = min(k_agent)
    w = [F(W[0, 0]), F(W[0, 1])]
    rho = sum(abs(w[c]) * (F(eta[0, c]) + F(eta[1, c])) for c in range(2))
    closing = rho - F(DT) * sum(w[c] * (F(V[0, c]) - F(V[1, c])) for c in range(2))
    return K * max(F(0), closing)


def _grazing_pair(theta: float, tilt: float, arena: float = DEFAULT_ARENA):
    """Agent 0 moving at 1.2 along ``theta``, agent 1 at rest, and a unit witness almost
    perpendicular to the motion, tilted so that ``dt w . dv`` is within ``tilt`` (relative)
    of the rounding allowance ``rho``: the closing rate is a cancellation."""
    v = 1.2 * np.array([math.cos(theta), math.sin(theta)])
    V = np.array([v, [0.0, 0.0]])
    w = np.array([-math.sin(theta), math.cos(theta)])
    eta = _eta(V, arena, 2)
    rho = float((np.abs(w) * (eta[0] + eta[1])).sum()) * (1.0 + 1e-6)
    w = w + v / float(v @ v) * (rho / DT) * (1.0 + tilt)
    w = w / np.hypot(*w)
    return V, w[None, :]


@settings(max_examples=300, deadline=None)
@given(theta=st.floats(0.0, 2 * math.pi), tilt=st.floats(-1e-4, 1e-4),
       px=st.floats(-900.0, 900.0), py=st.floats(-900.0, 900.0))
def test_rounding_deficit_bounds_the_exact_deficit_when_the_closing_rate_cancels(theta, tilt, px, py):
    """rounding_deficit: the closing rate ``rho - dt w . dv`` decides whether any deficit
    is charged. Attack: ``w`` almost perpendicular to ``dv`` with ``dt w . dv ~ rho``, so
    the 2-term dot product cancels. Before red team 2 a computed rate <= 0 (no deficit)
    had an exact value > 0 (e.g. theta 0.3, tilt 0: 5e-18 per step over 4000 steps)."""
    V, W = _grazing_pair(theta, tilt)
    P = np.array([[px, py], [0.0, 0.0]])
    got = rounding_deficit(P, V, W, DT, DEFAULT_ARENA)[0]
    want = _exact_deficit(P, V, W)
    assert want is not None
    assert F(float(got)) >= want


@settings(max_examples=300, deadline=None)
@given(vx=st.floats(-2.0, 2.0), vy=st.floats(-2.0, 2.0), ux=st.floats(-2.0, 2.0), uy=st.floats(-2.0, 2.0),
       wa=st.floats(0.0, 2 * math.pi), p=st.tuples(*[st.floats(-1e3, 1e3)] * 4),
       arena=st.sampled_from([1e3, 7.0, 1e6, 2.0**40]))
def test_rounding_deficit_bounds_the_exact_deficit_everywhere(vx, vy, ux, uy, wa, p, arena):
    """rounding_deficit, broad: random velocities, witnesses and positions (inside the
    arena); the computed deficit is never below the exact one (its exit count K is
    rounded so that it never loses a step)."""
    P = np.clip(np.array(p).reshape(2, 2), -arena, arena)
    V = np.array([[vx, vy], [ux, uy]])
    W = np.array([[math.cos(wa), math.sin(wa)]])
    got = rounding_deficit(P, V, W, DT, arena)[0]
    want = _exact_deficit(P, V, W, arena)
    assert F(float(got)) >= want if math.isfinite(got) else True


def _tiny_dmin_problem(arena: float) -> kernel.Problem:
    params = RobotParams(n_agents=2, dt=DT, v_max=2.0, d_min=0.0)
    extra = planar_agents_extra(2, DT, 0.0, {"separation": "pairwise_separation", "speed": "velocity_only",
                                             "separation_between_samples": "pairwise_segment"}, arena=arena)
    return kernel.Problem(plant=robot_plant(params), spec=robot_spec(params), extra=extra)


def _exact_divergence_holds(x: np.ndarray, W: np.ndarray, d: float, arena: float) -> bool:
    """The certificate's claim in exact arithmetic: ``w . dv >= 0`` and
    ``w . dp - K max(0, rho - dt w . dv) > d |w|`` (w as the kernel normalises it)."""
    agents = x.reshape(2, 4)
    P, V = agents[:, :2], agents[:, 2:]
    W = W / np.hypot(W[:, 0], W[:, 1])[:, None]
    w = [F(W[0, 0]), F(W[0, 1])]
    dp = [F(P[0, c]) - F(P[1, c]) for c in range(2)]
    dv = [F(V[0, c]) - F(V[1, c]) for c in range(2)]
    if w[0] * dv[0] + w[1] * dv[1] < 0:
        return False
    lhs = w[0] * dp[0] + w[1] * dp[1] - _exact_deficit(P, V, W, arena)
    return lhs > 0 and lhs * lhs > F(d) ** 2 * (w[0] ** 2 + w[1] ** 2)


def test_a_divergence_certificate_resting_on_a_cancelled_closing_rate_holds_exactly():
    """check_divergence end to end, d_min = 0 (allowed), arena 1e6: a grazing witness
    (``dt w . dv`` within 2e-7 relative of ``rho``) and a position margin of 1e-10 over
    |dp| = 1e-2, so that any deficit the kernel misses over the ~3e6 steps to the arena's
    edge decides. Every SAFE verdict must hold in exact arithmetic. (Through the kernel the
    cancellation above is not reachable: ``w . dv >= 1e-9 |dv|`` forces
    ``rho >= 1e-9 dt |dv|``, whose 1e-6 inflation is ~4x the cancellation; this test
    keeps it so.)"""
    arena = 1e6
    problem = _tiny_dmin_problem(arena)
    safe = 0
    for theta in np.linspace(0.1, 6.2, 9):
        for tilt in np.linspace(-2e-7, 2e-7, 9):
            V, W = _grazing_pair(float(theta), float(tilt), arena)
            w = W[0]
            perp = np.array([-w[1], w[0]])
            dp = 1e-10 * w + 1e-2 * perp * (1 if perp @ V[0] > 0 else -1)
            x = np.concatenate([dp, V[0], np.zeros(4)])
            result = kernel.check(DivergenceCertificate(state=x, command=np.zeros(4), witnesses=W), problem)
            if result.verdict is Verdict.SAFE:
                safe += 1
                assert _exact_divergence_holds(x, W, 0.0, arena), (theta, tilt)
    assert safe > 0  # the sweep reaches the accepting side


# --------------------------------------------------------------------------------------
# reach_certificate.py / reachability.py: direction distances and acceleration margins
# --------------------------------------------------------------------------------------
def _fr_norm_sq(w) -> Fraction:
    return sum((F(float(c)) ** 2 for c in w), F(0))


magnitudes = st.one_of(st.floats(1e-300, 1e300), st.floats(-1e300, -1e-300), st.sampled_from([0.0, 1.0, -1.0]))


@settings(max_examples=500, deadline=None)
@given(m=st.one_of(st.floats(1e-300, 1e300), st.floats(0.5, 2.0)), w0=magnitudes, w1=magnitudes,
       nudge=st.integers(-3, 3))
def test_direction_distance_bound_never_exceeds_m_over_the_exact_norm(m, w0, w1, nudge):
    """direction_distance_bound: decides every reach and hold separation (``> d_min``).
    Attack: huge, tiny and unit directions, ``m`` a few ulps around ``|w|`` (the bound
    lands right at 1). Exact: ``b |w| <= m``, i.e. ``b^2 (w0^2 + w1^2) <= m^2``."""
    if nudge and w0 and w1:
        m = float(np.hypot(w0, w1))
        if not math.isfinite(m) or m == 0.0:
            return
        for _ in range(abs(nudge)):
            m = math.nextafter(m, math.inf if nudge > 0 else 0.0)
    w = np.array([w0, w1])
    b = float(direction_distance_bound(m, w))
    assert b >= 0.0
    if b == math.inf:
        # m / |w| overflows (m ~ 1e8 over |w| ~ 1e-300): inf is not the exact value but
        # the decision it feeds, b > d_min for a finite d_min, is right: the exact
        # quotient exceeds (nearly) the largest float.
        top = F(np.finfo(np.float64).max) * (1 - F(1, 2**40))
        assert F(m) ** 2 >= top**2 * _fr_norm_sq(w)
    elif b > 0.0:
        assert F(b) ** 2 * _fr_norm_sq(w) <= F(m) ** 2


@settings(max_examples=300, deadline=None)
@given(a_max=st.floats(1e-6, 1e6), angle=st.floats(0.0, 2 * math.pi), ulps=st.integers(-4, 4))
def test_acceleration_margin_is_below_the_exact_margin_at_the_limit(a_max, angle, ulps):
    """acceleration_margins: ``a_max - |a| >= 0`` decides the input limit. Attack: ``|a|``
    within a few ulps of ``a_max`` in every direction. Exact: computed margin <= a_max - |a|."""
    from bbverify.kernel.reach_certificate import acceleration_margins

    ax, ay = a_max * math.cos(angle), a_max * math.sin(angle)
    for _ in range(abs(ulps)):
        ax = math.nextafter(ax, math.inf if ulps > 0 else -math.inf)

    class _Sys:
        n_agents = 1

    class _Spec:
        system = _Sys()

    _Spec.a_max = a_max
    got = float(acceleration_margins(_Spec(), np.array([[ax, ay]]))[0, 0])  # type: ignore[arg-type]
    # got <= a_max - |a|  <=>  a_max - got >= |a|  (exact, both sides >= 0 when got <= a_max)
    lhs = F(a_max) - F(got)
    assert lhs >= 0
    assert lhs * lhs >= F(ax) ** 2 + F(ay) ** 2


# --------------------------------------------------------------------------------------
# rpi.py: the hold terminal's projections, pair bounds and norms
# --------------------------------------------------------------------------------------
DIRS = rpi.TEMPLATE_DIRECTIONS


def _dirs() -> np.ndarray:
    theta = 2.0 * np.pi * np.arange(DIRS) / DIRS
    return np.stack([np.cos(theta), np.sin(theta)], axis=1)


big = st.floats(-1e8, 1e8)
small_pos = st.floats(0.0, 1e3)


@settings(max_examples=300, deadline=None)
@given(cx=big, cy=big, k=st.integers(0, DIRS - 1), rot=st.booleans(),
       ri=small_pos, rj=small_pos, err=st.floats(0.0, 1e-3))
def test_pair_projections_are_below_the_exact_projection(cx, cy, k, rot, ri, rj, err):
    """rpi._pair_projections: ``d_k . cd - r_i - r_j - err`` rounded down feeds every
    between-samples bound. Attack: huge centre differences perpendicular to ``d_k``
    (the 2-term product cancels), radii comparable to the result."""
    dirs = _dirs()
    if rot:  # cd perpendicular to d_k, scaled: d_k . cd is a pure cancellation
        cx, cy = -dirs[k, 1] * cx, dirs[k, 0] * cx
    cd = np.array([cx, cy])
    out = rpi._pair_projections(cd, np.full(DIRS, err), np.full(DIRS, ri), np.full(DIRS, rj), dirs)
    for q in range(DIRS):
        exact = F(dirs[q, 0]) * F(cx) + F(dirs[q, 1]) * F(cy) - F(ri) - F(rj) - F(err)
        assert F(float(out[q])) <= exact


@settings(max_examples=300, deadline=None)
@given(cx=big, cy=big, ri=small_pos, rj=small_pos, err=st.floats(0.0, 1e-3))
def test_pair_lower_is_below_the_exact_distance_bound(cx, cy, ri, rj, err):
    """rpi._pair_lower: decides the hold's separation at the samples (``> d_min``). Exact:
    with d the chosen template direction, ``b |d| <= d . cd - r_i - r_j - err``."""
    dirs = _dirs()
    cd = np.array([cx, cy])
    b = float(rpi._pair_lower(cd, np.full(DIRS, err), np.full(DIRS, ri), np.full(DIRS, rj), dirs))
    if b > 0.0:
        M = DIRS
        k = int(np.mod(np.rint(np.arctan2(cy, cx) / (2.0 * np.pi / M)), M))
        d = dirs[k]
        m = F(d[0]) * F(cx) + F(d[1]) * F(cy) - F(ri) - F(rj) - F(err)
        assert m > 0
        assert F(b) ** 2 * _fr_norm_sq(d) <= m * m


@settings(max_examples=200, deadline=None)
@given(m0=st.lists(big, min_size=DIRS, max_size=DIRS), m1=st.lists(big, min_size=DIRS, max_size=DIRS),
       gi=st.floats(0.0, 1e6), gj=st.floats(0.0, 1e6))
def test_segment_lower_is_below_every_exact_direction_bound(m0, m1, gi, gj):
    """rpi._segment_lower: the between-samples bound ``max_k (min(m0, m1) - g_i - g_j) / |d_k|``.
    Exact: the best direction's bound times ``|d_k|`` is at most its exact numerator."""
    dirs = _dirs()
    m0a, m1a = np.array(m0), np.array(m1)
    b = float(rpi._segment_lower(m0a, m1a, np.full(DIRS, gi), np.full(DIRS, gj), dirs))
    if b > 0.0:
        ok = False
        for q in range(DIRS):
            num = min(F(m0[q]), F(m1[q])) - F(gi) - F(gj)
            if num > 0 and F(b) ** 2 * _fr_norm_sq(dirs[q]) <= num * num:
                ok = True
                break
        assert ok


@settings(max_examples=300, deadline=None)
@given(cs=st.lists(st.floats(-1e6, 1e6), min_size=DIRS, max_size=DIRS),
       r=st.lists(st.floats(0.0, 1e6), min_size=DIRS, max_size=DIRS))
def test_max_norm_up_is_above_the_exact_polygon_value(cs, r):
    """rpi._max_norm_up: decides the hold's speed and input limits (``<= v_max``).
    Exact: result >= sec * max_k (c_k + r_k)."""
    sec = 1.0 / math.cos(math.pi / DIRS)
    out = float(rpi._max_norm_up(np.array(cs), np.array(r), sec))
    assert F(out) >= F(sec) * max(F(c) + F(q) for c, q in zip(cs, r))


def test_template_polygon_secant_bounds_every_norm_exactly():
    """HoldSet.sec: ``|y| <= sec max_k d_k . y`` for every y, with the *computed* template
    directions (not exactly unit, not exactly at 2 pi k / M). The worst y of each arc is
    where two neighbouring directions give equal projections; checked at 200 digits."""
    dirs = _dirs()
    hset_sec = math.nextafter(1.0 / (math.cos(math.pi / DIRS) - 1e-9), math.inf) * (1.0 + 4.0 * tol.UNIT_ROUNDOFF)
    mp = mpmath.mp
    worst = mp.mpf(10)
    for k in range(DIRS):
        a = [mp.mpf(float(v)) for v in dirs[k]]
        b = [mp.mpf(float(v)) for v in dirs[(k + 1) % DIRS]]
        # y perpendicular to a - b (unit), on the side of a + b
        y = [-(a[1] - b[1]), a[0] - b[0]]
        if y[0] * (a[0] + b[0]) + y[1] * (a[1] + b[1]) < 0:
            y = [-y[0], -y[1]]
        ny = mp.sqrt(y[0] ** 2 + y[1] ** 2)
        worst = min(worst, (a[0] * y[0] + a[1] * y[1]) / ny)
    assert mp.mpf(1) / worst <= mp.mpf(hset_sec)


def test_hold_chord_and_arc_sigma_bounds_are_rounded_up():
    """hold_terminal_margins: ``hi >= dt^2 / 2`` and ``lo >= dt^2 / 8`` exactly, for
    awkward periods (the between-samples arc term)."""
    for dt in (0.3, 0.1, 1.0 / 3.0, 0.7, 1e-3, 12.345):
        hi = float(tol.round_up(dt * dt * 0.5, 1))
        lo = float(tol.round_up(dt * dt * 0.125, 1))
        assert F(hi) >= F(dt) ** 2 / 2
        assert F(lo) >= F(dt) ** 2 / 8


@settings(max_examples=200, deadline=None)
@given(hp=st.floats(-1e6, 1e6), hm=st.floats(-1e6, 1e6), dt=st.floats(1e-3, 2.0))
def test_accel_offsets_bound_the_exact_arc_term(hp, hm, dt):
    """rpi._accel_offsets: upper bounds of ``max sigma d . a`` over ``sigma in [-lo, hi]``."""
    hi = float(tol.round_up(dt * dt * 0.5, 1))
    lo = float(tol.round_up(dt * dt * 0.125, 1))
    gp, gm = rpi._accel_offsets(np.array([hp]), np.array([hm]), hi, lo)
    # max over sigma and a of sigma d.a with max d.a = hp, max -d.a = hm
    want_p = max(F(hi) * F(hp), F(lo) * F(hm), F(0))
    want_m = max(F(hi) * F(hm), F(lo) * F(hp), F(0))
    assert F(float(gp[0])) >= want_p
    assert F(float(gm[0])) >= want_m


def test_a_subnormal_direction_distance_is_no_bound():
    """direction_distance_bound (and its scalar twin): the quotient 1e-300 / 9.9e8 is
    subnormal and was rounded above the exact m / |w| (a bound above the true distance,
    decisive for a d_min between them). Now it says nothing (0), both forms alike."""
    from reach.reachability import direction_distance_bound_one

    m, w = 1e-300, np.array([1.0, 991468198.0])
    for b in (float(direction_distance_bound(m, w)), direction_distance_bound_one(m, 1.0, 991468198.0)):
        assert b == 0.0 or F(b) ** 2 * _fr_norm_sq(w) <= F(m) ** 2


@settings(max_examples=300, deadline=None)
@given(m=st.one_of(st.floats(1e-300, 1e300), st.floats(-1.0, 1.0)), w0=magnitudes, w1=magnitudes)
def test_direction_distance_bound_one_is_the_array_form_bit_for_bit(m, w0, w1):
    """The scalar form used by tier 1 and the terminal redo gives the same bits."""
    from reach.reachability import direction_distance_bound_one

    a = float(direction_distance_bound(m, np.array([w0, w1])))
    b = direction_distance_bound_one(m, w0, w1)
    assert np.float64(a).tobytes() == np.float64(b).tobytes() or (a == b == math.inf)


# --------------------------------------------------------------------------------------
# aircraft/geometry.py: the diverging check's cones (THM-ASL) and margins
# --------------------------------------------------------------------------------------
def _exact_min_velocity_margin(w, track_i, track_j, sp_i, sp_j, tol_i, tol_j) -> mpmath.mpf:
    """min over the two velocity cones of w . (v_i - v_j), at 200 digits (w as given)."""
    mp = mpmath.mp
    wa = mp.atan2(mp.mpf(float(w[1])), mp.mpf(float(w[0])))
    nw = mp.sqrt(mp.mpf(float(w[0])) ** 2 + mp.mpf(float(w[1])) ** 2)

    def extreme(track, tol_, speeds, lowest):
        g = wa - mp.mpf(float(track))
        g = abs(mp.atan2(mp.sin(g), mp.cos(g)))  # wrapped to [0, pi]
        t = mp.mpf(float(tol_))
        c = mp.cos(min(g + t, mp.pi)) if lowest else mp.cos(max(g - t, mp.mpf(0)))
        lo_s, hi_s = (mp.mpf(float(v)) for v in speeds)
        if lowest:
            return nw * (lo_s * c if c >= 0 else hi_s * c)
        return nw * (hi_s * c if c >= 0 else lo_s * c)

    return extreme(track_i, tol_i, sp_i, True) - extreme(track_j, tol_j, sp_j, False)


@settings(max_examples=200, deadline=None)
@given(wa=st.floats(-math.pi, math.pi), edge=st.floats(-2e-10, 2e-10), tol_i=st.floats(0.0, math.pi / 4),
       tol_j=st.floats(0.0, math.pi / 4), lo=st.floats(600.0, 900.0), spread=st.floats(0.0, 300.0),
       side=st.booleans(), wrap=st.integers(-1, 1))
def test_diverging_velocity_margin_at_the_cone_edge_is_sound_with_its_slack(wa, edge, tol_i, tol_j, lo, spread,
                                                                           side, wrap):
    """diverging_witness_margin + check_diverging's ``vel_m >= vslack``: the velocity
    margin decides "forever". Attack: witness directions exactly perpendicular to a cone
    edge (cos ~ 0, where the sign of w . v flips), tracks wrapped by 2 pi, both cones.
    Exact (200 digits): whenever the computed margin clears the kernel's slack, the exact
    minimum over both cones is >= 0."""
    w = np.array([[math.cos(wa), math.sin(wa)]])
    # aircraft i's cone edge at +90 deg from w (w . v_i = 0 on the edge); j's opposite
    track_i = wa + (1 if side else -1) * (math.pi / 2 + tol_i + edge) + 2 * math.pi * wrap
    track_j = wa - (1 if side else -1) * (math.pi / 2 + tol_j - edge)
    sp = np.array([[lo, lo + spread]])
    _, vel = diverging_witness_margin(np.zeros((1, 2)), w, np.array([track_i]), np.array([track_j]),
                                      sp, sp, np.array([tol_i]), np.array([tol_j]))
    vslack = ROUNDING * (1.0 + lo + spread)
    if vel[0] >= vslack:
        exact = _exact_min_velocity_margin(w[0], track_i, track_j, sp[0], sp[0], tol_i, tol_j)
        assert exact >= 0


@settings(max_examples=200, deadline=None)
@given(dx=st.floats(-1e6, 1e6), dy=st.floats(-1e6, 1e6), wa=st.floats(-math.pi, math.pi))
def test_diverging_position_margin_with_its_slack_is_below_the_exact_projection(dx, dy, wa):
    """check_diverging's ``pos_m - slack > d``: the position margin ``w . dp`` of the
    normalised witness. Exact: ``w . dp - slack <= exact w . dp / |w|``."""
    w = np.array([[math.cos(wa), math.sin(wa)]])
    w = w / np.hypot(w[:, 0], w[:, 1])[:, None]
    dp = np.array([[dx, dy]])
    pos, _ = diverging_witness_margin(dp, w, np.zeros(1), np.zeros(1), np.ones((1, 2)), np.ones((1, 2)), 0.0)
    slack = ROUNDING * (1.0 + max(abs(dx), abs(dy)))
    mp = mpmath.mp
    exact = (mp.mpf(float(w[0, 0])) * mp.mpf(dx) + mp.mpf(float(w[0, 1])) * mp.mpf(dy)) / mp.sqrt(
        mp.mpf(float(w[0, 0])) ** 2 + mp.mpf(float(w[0, 1])) ** 2)
    assert mp.mpf(float(pos[0])) - mp.mpf(slack) <= exact


# --------------------------------------------------------------------------------------
# aircraft/certificates.py: check_circling's circle bound
# --------------------------------------------------------------------------------------
def test_circling_bound_allows_each_fit_its_own_slack(monkeypatch):
    """check_circling: ``low > d`` with ``low`` the ideal motions' minimum distance minus
    the deviations; each fit passes up to ``dev + slack``. Attack: deviations forged to
    ``err - 0.9 slack`` (both fits still pass) and the problem's distance put just below the
    old ``low``. Exact (200 digits): the kernel's SAFE margin must not exceed the ideal
    minimum minus ``(dev_i + slack) + (dev_j + slack)``, what the fits allow."""
    import dataclasses as dc

    pytest.importorskip("numba")
    from bbverify.aircraft import certificates as ac
    from bbverify.aircraft.checker import FleetChecker
    from tests.kernel.aircraft_scenes import circling, model_for

    checker, x0, cert = circling()
    term = cert.terminal
    flown: list = []
    real = ac._fly_tail

    def recording(c, model, d, code, seconds):
        out = real(c, model, d, code, seconds)
        flown.append(out)
        return out

    monkeypatch.setattr(ac, "_fly_tail", recording)
    assert kernel.check(cert, checker.problem).is_safe
    model = checker.problem.plant.model if hasattr(checker.problem.plant, "model") else model_for(x0)
    rollout = flown[-1]
    a = ac.assumptions_of(checker.problem)
    settle = max(float(term.settle), a.circle_settle)
    settle_steps = round(math.ceil(settle / model.period - 1e-9) * model.period / model.dt)
    pos = np.asarray(rollout.positions[settle_steps:])
    t = np.arange(pos.shape[0]) * model.dt
    c, r, ph, omega = (np.asarray(term.center), np.asarray(term.radius), np.asarray(term.phase),
                       float(term.omega))
    ang = ph[None, :] + omega * t[:, None]
    ideal = c[None] + r[None, :, None] * np.stack([np.cos(ang), np.sin(ang)], axis=-1)
    err = np.hypot(*(pos - ideal).transpose(2, 0, 1)).max(axis=0)
    slack = ROUNDING * (1.0 + np.abs(pos).max())
    dev = err - 0.9 * slack
    mp = mpmath.mp
    A = [mp.mpf(float(c[0, k])) - mp.mpf(float(c[1, k])) for k in range(2)]
    B = [mp.mpf(float(r[0])) * f(mp.mpf(float(ph[0]))) - mp.mpf(float(r[1])) * f(mp.mpf(float(ph[1])))
         for f in (mp.cos, mp.sin)]
    ideal_min = abs(mp.sqrt(A[0] ** 2 + A[1] ** 2) - mp.sqrt(B[0] ** 2 + B[1] ** 2))
    allowed = ideal_min - (mp.mpf(float(dev[0])) + slack) - (mp.mpf(float(dev[1])) + slack)
    old_low = float(ideal_min) - dev[0] - dev[1] - slack
    d = float(old_low) - 0.05 * slack  # between what the fits allow and the old bound
    forged = dc.replace(cert, terminal=dc.replace(term, deviation=dev))
    problem = FleetChecker(model_for(x0), d).problem
    # Isolate the circle bound: the flown tail is the honest one (the same commands fly
    # the same states; only its in-flight separation test against the new d is skipped),
    # and the flown minimum (the transient comes closer than the circles) is taken out,
    # so that the fits and ``low > d`` alone decide.
    monkeypatch.setattr(ac, "_fly_tail", lambda *args: rollout)
    monkeypatch.setattr(ac, "min_pairwise_distance", lambda positions: math.inf)
    result = kernel.check(forged, problem)
    assert "circle" in result.reason  # decided by the circle bound, either way
    if result.is_safe:
        assert mp.mpf(result.min_margin) <= allowed - d


# --------------------------------------------------------------------------------------
# lyapunov.py: the LMI re-check in gradual underflow
# --------------------------------------------------------------------------------------
def _unstable_subnormal_case():
    from bbverify.kernel.lyapunov import ConstrainedLinearSystem

    th, g = 0.31010671418598235, 1.0000980396310832  # P = 368 * 2**-1074 I (the test)
    A = g * np.array([[math.cos(th), -math.sin(th)], [math.sin(th), math.cos(th)]])
    system = ConstrainedLinearSystem(A=A, B=np.array([[0.0], [1.0]]), H=np.array([[1.0, 0.0]]),
                                     h=np.array([1.0]), umax=np.array([1.0]))
    return system, A


@settings(max_examples=150, deadline=None)
@given(th=st.floats(0.0, 2 * math.pi), grow=st.floats(1e-5, 1e-3), units=st.integers(20, 5000),
       off=st.floats(-0.3, 0.3))
def test_an_unstable_loop_never_gets_a_positive_invariance_margin(th, grow, units, off):
    """lyapunov_bounds: ``lambda_min(P - Acl^T P Acl) > 0`` decides invariance. Attack: an
    *unstable* closed loop (a rotation scaled by 1 + 1e-5 .. 1e-3: no P can satisfy the
    LMI, so the exact value is < 0 for every P) with P in gradual underflow, where each
    product's rounding is absolute and np.linalg.norm squares the entries to 0. Before
    red team 2 six in 20000 such P got a margin of 5e-324 > 0."""
    from bbverify.kernel.lyapunov import ConstrainedLinearSystem, lyapunov_bounds

    A = (1.0 + grow) * np.array([[math.cos(th), -math.sin(th)], [math.sin(th), math.cos(th)]])
    system = ConstrainedLinearSystem(A=A, B=np.array([[0.0], [1.0]]), H=np.array([[1.0, 0.0]]),
                                     h=np.array([1.0]), umax=np.array([1.0]))
    s = units * 2.0**-1074
    o = math.floor(off * units) * 2.0**-1074
    P = np.array([[s, o], [o, s]])
    b = lyapunov_bounds(system, P, np.zeros((1, 2)), 1e-300)
    assert not (b.invariance > 0.0 and b.p_min > 0.0)


def test_the_found_subnormal_lyapunov_certificate_is_not_safe():
    """check_lyapunov end to end on the case the search found (it was stopped before only
    by a division by the underflowed |P|_F in the float-iteration factor)."""
    from bbverify.kernel.lyapunov import (
        LyapunovCertificate,
        linear_problem,
        lyapunov_bounds,
    )

    system, _ = _unstable_subnormal_case()
    P = np.array([[368 * 2.0**-1074, 0.0], [0.0, 368 * 2.0**-1074]])
    assert not (lyapunov_bounds(system, P, np.zeros((1, 2)), 1e-300).invariance > 0.0)
    cert = LyapunovCertificate(P=P, K=np.zeros((1, 2)), level=1e-300)
    result = kernel.check(cert, linear_problem(system))
    assert result.verdict is not Verdict.SAFE


@settings(max_examples=300, deadline=None)
@given(th=st.floats(0.0, 2 * math.pi), ulps=st.integers(1, 64), scale=st.sampled_from([2.0**-900, 2.0**-700, 1.0]),
       off=st.floats(-0.3, 0.3))
def test_a_barely_unstable_loop_never_gets_a_positive_invariance_margin(th, ulps, scale, off):
    """lyapunov_bounds, normal range: the closed loop grows by a few ulps per step (the
    exact margin is ~-1e-15 of P: pure rounding decides), P of size 1, 2**-700 and
    2**-900 (there np.linalg.norm squared the entries to 0 and the allowances vanished)."""
    from bbverify.kernel.lyapunov import ConstrainedLinearSystem, lyapunov_bounds

    g = 1.0 + ulps * tol.UNIT_ROUNDOFF * 2
    A = g * np.array([[math.cos(th), -math.sin(th)], [math.sin(th), math.cos(th)]])
    system = ConstrainedLinearSystem(A=A, B=np.array([[0.0], [1.0]]), H=np.array([[1.0, 0.0]]),
                                     h=np.array([1.0]), umax=np.array([1.0]))
    P = scale * np.array([[1.0, off], [off, 1.0]])
    b = lyapunov_bounds(system, P, np.zeros((1, 2)), 1.0)
    # exact: Acl is g R with g > 1 (R orthogonal in exact arithmetic up to rounding of cos/sin;
    # the computed entries give det(A) = g^2 (cos^2 + sin^2) > 1 - 4u... check exactly)
    Af = [[F(float(v)) for v in row] for row in A]
    det = Af[0][0] * Af[1][1] - Af[0][1] * Af[1][0]
    if det > 1:  # |det Acl| > 1: an eigenvalue outside the unit disc, no P satisfies the LMI
        assert not (b.invariance > 0.0 and b.p_min > 0.0)


# --------------------------------------------------------------------------------------
# reach/reachability.py: the speed bound (max_norm_upper)
# --------------------------------------------------------------------------------------
def _exact_max_norm_sq(c, G) -> Fraction:
    """max |x|^2 over the 2-D zonotope Z(c, G), exact over the vertices found by sweeping
    the support direction between the generators' critical angles (a missed vertex can
    only lower the value, so the comparison below stays a sound test)."""
    c = [F(float(v)) for v in c]
    cols = [(F(float(G[0, j])), F(float(G[1, j]))) for j in range(G.shape[1])
            if G[0, j] != 0.0 or G[1, j] != 0.0]
    crit = sorted({math.atan2(float(g1), float(g0)) + s * math.pi / 2 for g0, g1 in cols for s in (-1, 1)})
    crit = [*crit, crit[0] + 2 * math.pi] if crit else [0.0, 2 * math.pi]
    best = F(0)
    for a, b in itertools.pairwise(crit):
        t = 0.5 * (a + b)
        d = (F(math.cos(t)), F(math.sin(t)))
        x0, x1 = c
        for g0, g1 in cols:
            s = 1 if d[0] * g0 + d[1] * g1 >= 0 else -1
            x0, x1 = x0 + s * g0, x1 + s * g1
        best = max(best, x0 * x0 + x1 * x1)
    return best


@settings(max_examples=40, deadline=None)
@given(n=st.integers(2, 4), k=st.integers(1, 4), seed=st.integers(0, 2**32 - 1),
       scale=st.sampled_from([1e-8, 1.0, 1e6]), w=st.sampled_from([0.0, 0.02]), threshold=st.sampled_from([0.0, math.inf]))
def test_max_norm_upper_is_above_the_exact_speed(n, k, seed, scale, w, threshold):
    """BlockReachSequence.max_norm_upper: decides the speed limit of every reach step.
    Attack: tiny and huge scales, both paths (cheap bound, and the vertex enumeration
    forced by threshold 0). Exact: result^2 >= max |v|^2 over the (sound) agent zonotope."""
    from reach import Box
    from reach.reachability import BlockLinearSystem, BlockReachPlan

    rng = np.random.default_rng(seed)
    system = BlockLinearSystem.double_integrator(0.3, n)
    G0 = rng.normal(size=(4, 3)) * 0.1 * scale
    W = None if w == 0 else Box(-w * scale * np.ones(4), w * scale * np.ones(4))
    seq = BlockReachPlan(system, k, G0, W).propagate(rng.normal(size=4 * n) * 3 * scale,
                                                     rng.normal(size=(k, 2 * n)) * scale)
    out = seq.max_norm_upper((2, 3), threshold)
    for step in range(k + 1):
        for i in range(n):
            Z = seq.agent(step, i, (2, 3))
            want = _exact_max_norm_sq(np.asarray(Z.center), np.asarray(Z.generators))
            assert F(float(out[step, i])) ** 2 >= want
