"""Red team 3: the derivations the first two passes did not reach.

Three targets, each attacked where its deciding quantity meets the rounding:

* THM-ASL's own derivation (``proofs/THM-ASL.md``, ``_asl_verify``, ``_interval``,
  ``asl``): the stored constants against ground truth computed in mpmath on the
  same real-arithmetic model (the reduced field of ``_asl_field`` evaluated on
  mpmath numbers, float literals kept as their float values, as the proof reads the
  model), the interval Jacobian against finite differences at 50 digits, the
  certified eigenvalue bounds against mpmath eigenvalues, the run-time Lyapunov
  value against exact rationals, the libm assumption against mpmath.
* The hold terminal's ``beta`` (``rpi.hold_beta``) and ``rpi._reduce`` against
  exact rationals, with cancelling products and tiny, subnormal and huge scales.
* ``lyapunov._inverse_form_upper`` (an upper bound of ``a^T P^-1 a`` given
  ``p_low <= lambda_min(P)``) and the bounds built on it, against exact rationals.

Each test asserts the sound outcome: whenever the code accepts (or bounds), the
exact quantity passes too. Found and fixed here: the Lyapunov support and ellipsoid
bounds lost every allowance in gradual underflow (an ellipsoid was certified inside
``1e-200 x_1 <= 1e-250`` while containing ``x_1 = 1``), and the THM-ASL re-check
multiplied by powers of two without covering subnormal results. The earlier passes
are ``tests/boundary/test_redteam.py`` and ``tests/kernel/test_redteam_arithmetic.py``.
"""

from __future__ import annotations

import json
import math
import types
from contextlib import contextmanager
from fractions import Fraction
from importlib import resources

import mpmath
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from bbverify import Verdict, kernel
from bbverify.aircraft.f16 import _asl_field, _asl_verify, asl
from bbverify.aircraft.f16._interval import Iv, iv_const, iv_vars
from bbverify.kernel import lyapunov as lyap
from bbverify.kernel import rpi
from reach import _tolerance as tol

F = Fraction
U = 2.0**-53
MP_DPS = 50


# ======================================================================================
# lyapunov.py: _inverse_form_upper and the bounds built on it
# ======================================================================================
def _frac_solve(P: np.ndarray, a: np.ndarray) -> list[Fraction]:
    """P^-1 a in exact rationals (Gaussian elimination, P nonsingular)."""
    n = P.shape[0]
    M = [[F(float(P[i, j])) for j in range(n)] + [F(float(a[i]))] for i in range(n)]
    for c in range(n):
        piv = next(r for r in range(c, n) if M[r][c] != 0)
        M[c], M[piv] = M[piv], M[c]
        for r in range(n):
            if r != c and M[r][c] != 0:
                f = M[r][c] / M[c][c]
                M[r] = [x - f * y for x, y in zip(M[r], M[c])]
    return [M[i][n] / M[i][i] for i in range(n)]


def _exact_inverse_form(P: np.ndarray, a: np.ndarray) -> Fraction:
    x = _frac_solve(P, a)
    return sum((F(float(ai)) * xi for ai, xi in zip(a, x)), F(0))


def _spd(n: int, seed: int, log_cond: float, scale_exp: int) -> np.ndarray:
    """A bit-symmetric positive definite float matrix with condition ~10**log_cond times 2**scale_exp."""
    rng = np.random.default_rng(seed)
    Q, _ = np.linalg.qr(rng.normal(size=(n, n)))
    ev = np.logspace(0.0, -log_cond, n)
    P = (Q * ev) @ Q.T
    P = 0.5 * (P + P.T)
    return np.ldexp(P, scale_exp)


def test_a_tiny_constraint_row_is_not_accepted_on_the_unit_ball():
    """The hole: with ``a = (1e-200, 0)`` and ``P = I`` every term of the bound
    underflowed to 0 (exact ``a^T P^-1 a = 1e-400``), so the unit ball, which holds
    ``x = (1, 0)`` with ``1e-200 x_1 > 1e-250``, was certified inside the constraint
    ``1e-200 x_1 <= 1e-250`` (SAFE). The same with a tiny level, where
    ``level * q`` underflowed (1e-300 * 1e-40)."""
    for row, h, level in ((1e-200, 1e-250, 1.0), (1e-20, 1e-200, 1e-300)):
        system = lyap.ConstrainedLinearSystem(A=0.5 * np.eye(2), B=np.array([[0.0], [1.0]]),
                                              H=np.array([[row, 0.0]]), h=np.array([h]), umax=np.array([1.0]))
        # ground truth: the ellipsoid's support along the row exceeds h
        assert row * math.sqrt(level) > h
        result = kernel.check(lyap.LyapunovCertificate(P=np.eye(2), K=np.zeros((1, 2)), level=level),
                              lyap.linear_problem(system))
        assert result.verdict is not Verdict.SAFE
        assert "leaves constraint" in result.reason


@settings(max_examples=120, deadline=None)
@given(n=st.integers(1, 4), seed=st.integers(0, 2**32 - 1), log_cond=st.floats(0.0, 13.0),
       p_exp=st.integers(-990, 990), a_exp=st.integers(-1070, 1000), zeros=st.integers(0, 15))
def test_inverse_form_upper_bounds_the_exact_form(n, seed, log_cond, p_exp, a_exp, zeros):
    """``_inverse_form_upper(P, p_low, a) >= a^T P^-1 a`` exactly, with ``p_low`` the
    kernel's own ``_eig_lower(P)`` (what it is called with), for ill-conditioned P
    (condition up to 1e13) at scales 2**-990 .. 2**990 and ``a`` from subnormal to
    huge, some entries exactly 0; and with ``p_low`` at the edge of its contract (the
    exact lambda_min, mpmath at 60 digits, rounded down). Attack: the sign of
    ``bound - exact`` in underflow and at the edge of ``p_low``."""
    P = _spd(n, seed, log_cond, p_exp)
    if not np.all(np.isfinite(P)):
        return
    with np.errstate(all="ignore"):
        p_low = lyap._eig_lower(P)
    if not (p_low > 0.0 and math.isfinite(p_low)):
        return
    rng = np.random.default_rng(seed + 1)
    a = np.ldexp(rng.normal(size=n), a_exp)
    a[[(zeros >> k) & 1 == 1 for k in range(n)]] = 0.0
    with mpmath.workdps(60):  # the tightest p_low the contract allows: lambda_min rounded down
        lam = min(mpmath.eigsy(mpmath.matrix(P.tolist()), eigvals_only=True))
        edge = float(lam)
        if mpmath.mpf(edge) > lam:
            edge = math.nextafter(edge, 0.0)
    exact = _exact_inverse_form(P, a)
    for low in (p_low, edge):
        if not low > 0.0:
            continue
        with np.errstate(all="ignore"):  # as in lyapunov_bounds, its only caller
            q = lyap._inverse_form_upper(P, low, a)
        if not math.isinf(q):
            assert F(q) >= exact


@settings(max_examples=80, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), log_cond=st.floats(0.0, 10.0), p_exp=st.integers(-400, 400),
       a_exp=st.integers(-700, 300), level_exp=st.integers(-1070, 600), b_rel=st.floats(0.5, 2.0))
def test_support_margin_is_below_the_exact_margin(seed, log_cond, p_exp, a_exp, level_exp, b_rel):
    """``_support_margin <= b - sqrt(level a^T P^-1 a)`` (mpmath at 200 digits of the
    exact rational form), ``b`` near the exact support so that the sign is close."""
    P = _spd(2, seed, log_cond, p_exp)
    with np.errstate(all="ignore"):
        p_low = lyap._eig_lower(P)
    if not p_low > 0.0:
        return
    a = np.ldexp(np.random.default_rng(seed).normal(size=2), a_exp)
    level = math.ldexp(1.0, level_exp)
    exact_q = _exact_inverse_form(P, a)
    with mpmath.workdps(200):
        exact_support = mpmath.sqrt(mpmath.mpf(level) * mpmath.mpf(exact_q.numerator) / exact_q.denominator)
        b = float(exact_support * b_rel)
        if not (math.isfinite(b) and b > 0.0):
            return
        with np.errstate(all="ignore"):  # as in lyapunov_bounds, its only caller
            m = lyap._support_margin(P, p_low, level, a, b)
        if m > -math.inf:
            assert mpmath.mpf(m) <= mpmath.mpf(b) - exact_support


def test_a_subnormal_state_just_outside_the_ellipsoid_is_not_proved_inside():
    """The hole in ``ellipsoid_margin`` (found by search, ~half of 20000 random tiny
    states): x ~ 1e-157, P = I, level = the float just below the exact x^T x (a
    subnormal, 5.7e-314). The products underflowed with an absolute error, the
    relative allowances vanished, and the margin came out 0.0 >= 0: "x in E" for a
    state outside E."""
    x = np.array([2.288207766221737e-157, 7.050979907963705e-158])
    quad = F(float(x[0])) ** 2 + F(float(x[1])) ** 2
    level = float(quad)
    if F(level) >= quad:
        level = math.nextafter(level, 0.0)
    assert 0.0 < level
    assert F(level) < quad
    assert lyap.ellipsoid_margin(np.eye(2), level, x) < 0.0


@settings(max_examples=80, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), p_exp=st.integers(-300, 300), x_exp=st.integers(-1070, 300),
       lv=st.floats(0.25, 4.0))
def test_ellipsoid_margin_is_below_the_exact_margin(seed, p_exp, x_exp, lv):
    """``ellipsoid_margin(P, level, x) <= level - x^T P x`` exactly, down to subnormal
    ``x`` and ``level`` (the products underflow: an absolute error)."""
    P = _spd(3, seed, 3.0, p_exp)
    x = np.ldexp(np.random.default_rng(seed).normal(size=3), x_exp)
    Pf = [[F(float(v)) for v in row] for row in P]
    xf = [F(float(v)) for v in x]
    quad = sum((Pf[i][j] * xf[i] * xf[j] for i in range(3) for j in range(3)), F(0))
    level = float(quad * F(lv)) if quad > 0 else math.ldexp(1.0, x_exp)
    if not (level > 0.0 and math.isfinite(level)):
        return
    m = lyap.ellipsoid_margin(P, level, x)
    if m > -math.inf:
        assert F(m) <= F(level) - quad


# ======================================================================================
# rpi.py: the hold terminal's beta and the generator reduction
# ======================================================================================
def _exact_matrix_near(Fl: np.ndarray, rng) -> list[list[Fraction]]:
    """An exact matrix whose correctly rounded floats are ``Fl`` (|A - F| <= u |F|)."""
    out = []
    for row in Fl:
        r = []
        for v in row:
            fv = F(float(v))
            off = F(rng.uniform(-0.49, 0.49)) * F(math.ulp(float(v))) if v != 0.0 else F(0)
            r.append(fv + off)
        out.append(r)
    return out


def _exact_beta(C, XH, G, A, w) -> list[Fraction]:
    """Per agent: max_r sup |(A e)_r| / w_r over e in Z(C - XH, G), exactly."""
    N, s = C.shape
    out = []
    for i in range(N):
        best = F(0)
        e = [F(float(C[i, j])) - F(float(XH[i, j])) for j in range(s)]
        for r in range(s):
            cen = abs(sum((A[r][j] * e[j] for j in range(s)), F(0)))
            rad = sum((abs(sum((A[r][j] * F(float(G[i, j, p])) for j in range(s)), F(0)))
                       for p in range(G.shape[2])), F(0))
            best = max(best, (cen + rad) / F(float(w[r])))
        out.append(best)
    return out


def _beta_inputs(seed, s, p, c_exp, g_exp, f_exp, cancel):
    rng = np.random.default_rng(seed)
    C = np.ldexp(rng.normal(size=(2, s)), c_exp)
    XH = C + np.ldexp(rng.normal(size=(2, s)), c_exp - 30) if cancel else np.ldexp(rng.normal(size=(2, s)), c_exp)
    G = np.ldexp(rng.normal(size=(2, s, p)), g_exp)
    Fl = np.ldexp(rng.normal(size=(s, s)), f_exp)
    if cancel and p:
        # rows of F nearly orthogonal to the generators and to the centre: the products cancel
        Fl[0, 1:] = -Fl[0, 0] * G[0, 0, 0] / np.where(G[0, 1:, 0] != 0.0, G[0, 1:, 0], 1.0) / max(s - 1, 1)
    return C, XH, G, Fl, rng


@settings(max_examples=120, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), s=st.integers(2, 4), p=st.integers(0, 6),
       c_exp=st.integers(-1000, 900), g_exp=st.integers(-1074, 900), f_exp=st.integers(-60, 60),
       w_exp=st.integers(-1074, 1000), cancel=st.booleans())
def test_hold_beta_bounds_the_exact_extent(seed, s, p, c_exp, g_exp, f_exp, w_exp, cancel):
    """``hold_beta >= max_r sup |(A_K^T e)_r| / w_r`` over ``e in Z - xh`` exactly, with
    ``A_K^T`` any exact matrix that ``F`` rounds (``|A - F| <= u |F|``), the centre
    difference computed in float as the kernel does, cancelling products, and
    ``w`` from subnormal to huge. Where the quotient underflows, ``beta`` may fall
    below the exact value by underflow only; the kernel uses it as
    ``f = (1 + beta)(1 + 4u)``, which must still cover ``1 + beta_exact``."""
    C, XH, G, Fl, rng = _beta_inputs(seed, s, p, c_exp, g_exp, f_exp, cancel)
    w = np.ldexp(np.abs(rng.normal(size=s)) + 0.1, w_exp)
    if not (np.all(np.isfinite(C)) and np.all(np.isfinite(XH)) and np.all(np.isfinite(G))
            and np.all(np.isfinite(Fl)) and np.all(w > 0.0) and np.all(np.isfinite(w))):
        return
    with np.errstate(all="ignore"):
        D = C - XH
        if not np.all(np.isfinite(D)):
            return
        magD = np.abs(C) + np.abs(XH)
        absG1 = np.abs(G).sum(axis=2)
        beta = rpi.hold_beta(D, magD, G, absG1, Fl, w)
        f = (1.0 + beta) * (1.0 + 4.0 * tol.UNIT_ROUNDOFF)
    A = _exact_matrix_near(Fl, rng)
    exact = _exact_beta(C, XH, G, A, w)
    if np.all(np.isfinite(beta)):
        for i in range(2):
            assert F(float(f[i])) >= 1 + exact[i]
            if exact[i] >= F(2.0**-1022):  # no underflow in the quotient: beta itself bounds
                assert F(float(beta[i])) >= exact[i]
    else:
        # a non-finite beta can only reject (inf or NaN fails every <= test downstream)
        assert not np.all(f <= 1e300)


def _hold_scene_with_leak(leak: float, radius: float):
    """The robots' hold checker (separation at the samples) on a model whose positions
    leak by ``leak`` per step, and a hold-only certificate: seven agents at rest on
    their hold points on a circle of ``radius`` (neighbours 0.87 radius apart)."""
    import dataclasses

    from bbverify.kernel import Problem
    from bbverify.robots import uncertain
    from bbverify.robots.model import RobotParams
    from reach.reachability import BlockLinearSystem

    c = uncertain.uncertain_checker(RobotParams(), "disturbance", "samples")
    spec, hold = c.spec, c.hold
    N = spec.system.n_agents
    A = np.array(spec.system.A, dtype=float)
    A[0, 0] = A[1, 1] = leak
    spec2 = dataclasses.replace(spec, system=BlockLinearSystem(A, spec.system.B, n_agents=N))
    problem = Problem(c.plant, c.problem.spec, extra={"reach": spec2, "hold": hold},
                      command_spec=c.problem.command_spec)
    ang = 2 * np.pi * np.arange(N) / N
    H = radius * np.stack([np.cos(ang), np.sin(ang)], 1)
    P = len(spec.pairs[0])
    cert = rpi.HoldReachCertificate(
        x0=np.hstack([H, np.zeros((N, 2))]).reshape(-1), commands=np.append(H.reshape(-1), 1.0)[None],
        separation_method=np.zeros((1, P), dtype=np.int8), separation_directions=np.zeros((1, P, 2)),
        margins=np.zeros(1))
    return problem, cert, A, spec.system.B, hold.gain, H, spec.d_min


@pytest.mark.parametrize(("leak", "radius"), [(1.0, 5.0), (0.9, 4.0)])
def test_a_hold_point_that_is_no_rest_point_is_not_certified(leak, radius):
    """THM-RPI's hold phase needs ``A xh = xh`` (then ``e+ = A_K e + w``). The kernel
    tested the double-integrator structure only for the between-samples bound, so with
    ``separation="samples"`` and positions leaking (A_pp = 0.9) it certified seven
    agents held 3.5 apart while the model itself, flown without any disturbance,
    draws them to 1.39 < d_min = 1.7 (the hole). Ground truth: the model's own
    iteration. With the double integrator (leak 1.0, a wider circle) it is SAFE."""
    problem, cert, A, B, K, H, d_min = _hold_scene_with_leak(leak, radius)
    result = kernel.check(cert, problem)
    X = np.hstack([H, np.zeros_like(H)])
    XH = X.copy()
    for _ in range(2000):
        X = X @ A.T + (-(X - XH) @ K.T) @ B.T
    n = H.shape[0]
    closest = min(float(np.hypot(*(X[i, :2] - X[j, :2]))) for i in range(n) for j in range(i + 1, n))
    if leak == 1.0:
        assert result.verdict is Verdict.SAFE
        assert closest > d_min
    else:
        assert closest < d_min  # the model is unsafe from this certificate's state
        assert result.verdict is not Verdict.SAFE
        assert "rest point" in result.reason


def test_a_hold_mode_beyond_the_float_range_is_a_clear_reason_not_a_malformed_certificate():
    """w near the float maximum, or an unstable A_K iterated past 1e308: the exact
    Fraction bounds do not fit a float. Before, ``float(Fraction)`` raised
    OverflowError, which the kernel's guard reported as a malformed *certificate*."""
    dt = 0.3
    A = np.array([[1, 0, dt, 0], [0, 1, 0, dt], [0, 0, 1, 0], [0, 0, 0, 1.0]])
    B = np.array([[0, 0], [0, 0], [dt, 0], [0, dt]])
    K = np.array([[2.0 / 9.0, 0, 1, 0], [0, 2.0 / 9.0, 0, 1]])
    huge_w = rpi.HoldSpec(gain=K, w=np.full(4, 1e308), terms=40, alpha=0.5, transient=10)
    assert "binary64" in rpi.verify_hold_set(huge_w, A, B)
    unstable = rpi.HoldSpec(gain=-100 * K, w=np.ones(4), terms=400, alpha=0.5, transient=300)
    assert "binary64" in rpi.verify_hold_set(unstable, A, B)


@settings(max_examples=80, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), s=st.integers(2, 4), p=st.integers(0, 5), c_exp=st.integers(-1000, 900),
       g_exp=st.integers(-1074, 900), f_exp=st.integers(-40, 40), cancel=st.booleans())
def test_transient_supports_bound_the_exact_supports(seed, s, p, c_exp, g_exp, f_exp, cancel):
    """The transient's supports (``rpi._supports``, the same derivation as beta for
    ``t < T``): for every template direction ``d``, ``sum_p |d . R g_p| <= r`` and
    ``|d . (yc - R (c - xh))| <= ec`` exactly, ``R`` any exact matrix the float rows
    round, with cancelling rows and tiny to huge scales."""
    C, XH, G, Fl, rng = _beta_inputs(seed, s, p, c_exp, g_exp, f_exp, cancel)
    rows = np.stack([Fl[:2], Fl[1:3] if s > 2 else Fl[::-1][:2]])  # (T=2, 2, s)
    M = 6
    theta = 2.0 * np.pi * np.arange(M) / M
    dirs = np.stack([np.cos(theta), np.sin(theta)], axis=1)
    with np.errstate(all="ignore"):
        D = C - XH
        magD = np.abs(C) + np.abs(XH)
        absG1 = np.abs(G).sum(axis=2)
        yc, r, ec = rpi._supports(rows, D, G, magD, absG1, dirs)
    if not (np.isfinite(yc).all() and np.isfinite(r).all() and np.isfinite(ec).all()):
        return
    for t in range(2):
        R = _exact_matrix_near(rows[t], rng)
        for n in range(2):
            e = [F(float(C[n, j])) - F(float(XH[n, j])) for j in range(s)]
            Re = [sum((R[q][j] * e[j] for j in range(s)), F(0)) for q in range(2)]
            Rg = [[sum((R[q][j] * F(float(G[n, j, k])) for j in range(s)), F(0)) for q in range(2)]
                  for k in range(p)]
            for kk in range(M):
                d = (F(float(dirs[kk, 0])), F(float(dirs[kk, 1])))
                rad = sum((abs(d[0] * g[0] + d[1] * g[1]) for g in Rg), F(0))
                assert rad <= F(float(r[t, n, kk]))
                cen = abs(d[0] * (F(float(yc[t, n, 0])) - Re[0]) + d[1] * (F(float(yc[t, n, 1])) - Re[1]))
                assert cen <= F(float(ec[t, n, kk]))


def test_hold_beta_with_zero_extent_and_t_zero_is_still_an_upper_bound():
    """E = 0 (a point reach set on the hold point) and T = 0 (F = I): beta is >= 0
    and finite, never negative (a computed 0 is the exact 0 here plus TINY)."""
    D = np.zeros((1, 4))
    G = np.zeros((1, 4, 0))
    beta = rpi.hold_beta(D, np.zeros((1, 4)), G, np.zeros((1, 4)), np.eye(4), np.full(4, 1e-3))
    assert beta.shape == (1,)
    assert 0.0 <= beta[0] < 1e-290


def test_hold_beta_with_nan_or_inf_input_is_not_finite():
    """A NaN or an overflowing intermediate never yields a finite small beta."""
    D = np.array([[np.nan, 0.0]])
    beta = rpi.hold_beta(D, np.abs(D), np.zeros((1, 2, 0)), np.zeros((1, 2)), np.eye(2), np.ones(2))
    assert not np.isfinite(beta).all()
    D = np.array([[1e308, 1e308]])
    with np.errstate(all="ignore"):  # hold_terminal_margins runs under the kernel's guard
        beta = rpi.hold_beta(D, np.abs(D), np.zeros((1, 2, 0)), np.zeros((1, 2)), np.full((2, 2), 1e308), np.ones(2))
    assert not np.isfinite(beta).all()


@settings(max_examples=150, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), s=st.integers(1, 4), extra=st.integers(1, 30),
       g_exp=st.integers(-1074, 1000), spread=st.integers(0, 60))
def test_reduce_contains_the_original_zonotope_exactly(seed, s, extra, g_exp, spread):
    """``_reduce``: the kept generators are original columns bit for bit, every
    original column is kept or boxed, and the box's half-widths are >= the exact
    ``sum |g_rest|`` (so the reduced zonotope contains the original, in rationals),
    with generators from subnormal to huge and magnitudes spread over 2**spread."""
    rng = np.random.default_rng(seed)
    p = rpi.KEPT_GENERATORS + s + extra
    with np.errstate(over="ignore"):
        G = np.ldexp(rng.normal(size=(2, s, p)), g_exp + rng.integers(-spread, spread + 1, size=(2, s, p)))
    if not np.all(np.isfinite(G)):
        return
    with np.errstate(all="ignore"):
        R = rpi._reduce(G)
    k = rpi.KEPT_GENERATORS
    assert R.shape == (2, s, k + s)
    for i in range(2):
        cols = [tuple(G[i, :, j]) for j in range(p)]
        kept = [tuple(R[i, :, j]) for j in range(k)]
        remaining = list(cols)
        for col in kept:
            remaining.remove(col)  # raises if a kept column is not an original one
        box = R[i, :, k:]
        assert np.array_equal(box, np.diag(np.diag(box)))
        for r in range(s):
            need = sum((abs(F(float(col[r]))) for col in remaining), F(0))
            assert F(float(box[r, r])) >= need


def test_reduce_leaves_few_generators_alone():
    G = np.arange(2 * 3 * (rpi.KEPT_GENERATORS + 3), dtype=float).reshape(2, 3, -1)
    assert rpi._reduce(G) is G


# ======================================================================================
# THM-ASL: the stored proof against ground truth on the same model
# ======================================================================================
@pytest.fixture(scope="module")
def proof() -> dict:
    return json.loads(resources.files("bbverify.aircraft.f16").joinpath("asl_proof.json").read_text())


@contextmanager
def _mp_model():
    """The reduced field evaluated in mpmath: ``_asl_field``'s own source, its float
    literals and literal-only sub-expressions kept as floats (the proof's reading of
    the model), every operation on the state in 50-digit arithmetic."""
    shim = types.SimpleNamespace(sin=mpmath.sin, cos=mpmath.cos, sqrt=mpmath.sqrt, floor=math.floor,
                                 ceil=math.ceil, inf=math.inf, pi=math.pi)
    saved = _asl_field.math
    _asl_field.math = shim
    try:
        with mpmath.workdps(MP_DPS):
            yield
    finally:
        _asl_field.math = saved


def _terms(proof, z):
    return _asl_field.straight_level_terms(list(z), float(proof["h_cmd"]), float(proof["v_cmd"]))


def _mp_state(proof, w):
    """x = xhat + D w as mpmath numbers (w in scaled coordinates)."""
    return [mpmath.mpf(float(x)) + mpmath.mpf(float(s)) * w[i]
            for i, (x, s) in enumerate(zip(proof["xhat"], proof["scale"]))]


def _mp_matrix(a):
    return mpmath.matrix([[mpmath.mpf(float(v)) for v in row] for row in a])


def _scaled_field(proof, w):
    t = _terms(proof, _mp_state(proof, w))
    return [t.xd[i] / mpmath.mpf(float(proof["scale"][i])) for i in range(13)], t


def _scaled_jacobian(proof, w):
    """D^-1 J D at x = xhat + D w by central differences (50 digits: error ~1e-30)."""
    h = mpmath.mpf("1e-18")
    J = mpmath.matrix(13, 13)
    for j in range(13):
        wp = list(w)
        wm = list(w)
        wp[j] += h
        wm[j] -= h
        fp, _ = _scaled_field(proof, wp)
        fm, _ = _scaled_field(proof, wm)
        for i in range(13):
            J[i, j] = (fp[i] - fm[i]) / (2 * h)
    return J


def _boundary_point(Pinv, g, rho):
    """argmax of g . w over V(w) = w^T P w <= rho: sqrt(rho) P^-1 g / sqrt(g^T P^-1 g)."""
    v = Pinv * g
    return [mpmath.sqrt(rho) * v[i] / mpmath.sqrt((g.T * v)[0]) for i in range(13)]


def test_the_shims_model_is_the_float_model_to_rounding(proof):
    """Sanity of the ground truth: at xhat the mpmath field differs from the float
    field by rounding only (|difference| <= 1e-12 of the magnitudes involved)."""
    z = [float(v) for v in proof["xhat"]]
    tf = _terms(proof, z)
    with _mp_model():
        tm = _terms(proof, [mpmath.mpf(v) for v in z])
        for a, b in zip(tf.xd, tm.xd):
            assert abs(mpmath.mpf(a) - b) <= 1e-11
        assert abs(tm.vn0 - tf.vn0) < 1e-9


def test_stored_pinv_diagonal_bounds_hold_and_one_ulp_less_is_refused(proof):
    """Step 1: the stored ``t_i >= (P^-1)_ii`` against mpmath (50 digits); and the
    re-check refuses ``t_i`` one float below the exact value (the Schur test cannot
    certify a bound that is false)."""
    P = np.array(proof["P"])
    t = np.array(proof["pinv_diag_bound"])
    with mpmath.workdps(MP_DPS):
        Pinv = _mp_matrix(P) ** -1
        exact = [Pinv[i, i] for i in range(13)]
        for i in range(13):
            assert mpmath.mpf(float(t[i])) >= exact[i]
        i = int(np.argmin([float(mpmath.mpf(float(t[i])) / exact[i]) for i in range(13)]))
        below = float(exact[i])
        if mpmath.mpf(below) >= exact[i]:
            below = math.nextafter(below, 0.0)
    bad = json.loads(json.dumps(proof))
    bad["pinv_diag_bound"][i] = below
    out = _asl_verify.verify_asl_proof(bad)
    assert any(f"(P^-1)_{i}{i}" in msg for msg in out.failures)


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), lam=st.floats(1e-14, 1.0), rad=st.floats(0.0, 2.0), n=st.integers(2, 6))
def test_certified_lambda_min_is_below_every_symmetric_member(seed, lam, rad, n):
    """``certified_lambda_min([M - r, M + r])`` is a lower bound of lambda_min of every
    symmetric member: checked against mpmath eigenvalues of the midpoint, of the
    member pushed against the midpoint's smallest eigenvector (-r sign(v v^T), the
    worst vertex direction) and of random symmetric members; near-singular
    midpoints (lambda_min down to 1e-14) and radii up to twice lambda_min."""
    rng = np.random.default_rng(seed)
    Q, _ = np.linalg.qr(rng.normal(size=(n, n)))
    M = (Q * np.linspace(lam, 1.0, n)) @ Q.T
    M = 0.5 * (M + M.T)
    r = np.full((n, n), rad * lam / n)
    lo, hi = M - r, M + r
    bound = _asl_verify.certified_lambda_min(lo, hi)
    if bound == -math.inf:
        return
    v = np.linalg.eigh(M)[1][:, 0]
    members = [M, M - r * np.sign(np.outer(v, v))]
    for _ in range(4):
        S = rng.uniform(-1.0, 1.0, size=(n, n))
        members.append(M + r * 0.5 * (S + S.T))
    with mpmath.workdps(40):
        for X in members:
            X = np.clip(X, lo, hi)
            X = np.triu(X) + np.triu(X, 1).T  # exactly symmetric, inside the box
            ev = mpmath.eigsy(_mp_matrix(X), eigvals_only=True)
            assert mpmath.mpf(bound) <= min(ev)


@settings(max_examples=200, deadline=None)
@given(x=st.floats(-1e5, 1e5), base=st.floats(0.5, 2.0), e=st.sampled_from([4.14, -1.0, 0.5, 2.5]))
def test_interval_libm_encloses_the_exact_functions(x, base, e):
    """Assumption LIBM: the 4-ulp widening of ``sin``, ``cos``, ``atan`` and ``pow``
    encloses the exact value (mpmath, 50 digits) at large arguments and near the
    extrema and zeros (where range reduction and cancellation are hardest)."""
    pts = [x, x * 1e-12, round(x / (math.pi / 2)) * (math.pi / 2)]
    with mpmath.workdps(MP_DPS):
        for p in pts:
            v = iv_vars([p], [p])[0]
            for iv, exact in ((v.sin(), mpmath.sin(p)), (v.cos(), mpmath.cos(p)), (v.atan(), mpmath.atan(p))):
                assert mpmath.mpf(iv.lo) <= exact <= mpmath.mpf(iv.hi)
        b = iv_vars([base], [base])[0]
        pw = b ** e
        assert mpmath.mpf(pw.lo) <= mpmath.power(mpmath.mpf(base), mpmath.mpf(e)) <= mpmath.mpf(pw.hi)


@settings(max_examples=100, deadline=None)
@given(x=st.floats(-1e300, 1e300), k=st.integers(-1074, 60))
def test_scale_pow2_encloses_the_exact_product(x, k):
    """The scalings of the THM-ASL re-check (D^-1 J D and the gradients times D) are
    products by powers of two, exact unless the result is subnormal; the enclosure
    must hold there too (the plain product rounds to nearest: e.g. 3 * 2**-1075)."""
    f = np.array([math.ldexp(1.0, k)])
    lo, hi = _asl_verify.scale_pow2(np.array([x]), f)
    exact = F(x) * F(float(f[0]))
    if np.isfinite(lo[0]) and np.isfinite(hi[0]):
        assert F(float(lo[0])) <= exact <= F(float(hi[0]))
    # the hole the helper closes: an odd subnormal multiple times 1/2 is not exact
    y = 3 * 2.0**-1074
    lo, hi = _asl_verify.scale_pow2(np.array([y]), np.array([0.5]))
    assert F(float(lo[0])) <= F(y) / 2 <= F(float(hi[0]))
    assert lo[0] < hi[0]


@pytest.fixture(scope="module")
def asl_check(proof):
    check = _asl_verify.verify_asl_proof(proof)
    assert check.ok
    return check


@pytest.fixture(scope="module")
def equilibrium(proof):
    """x* by Newton on the 7 longitudinal equations (lateral states 0) in mpmath."""
    lon = list(_asl_field.LONGITUDINAL)
    with _mp_model():
        y = [mpmath.mpf(float(proof["xhat"][i])) for i in lon]

        def f(yy):
            z = [mpmath.mpf(0)] * 13
            for j, i in enumerate(lon):
                z[i] = yy[j]
            t = _terms(proof, z)
            return [t.xd[i] for i in lon], t

        for _ in range(6):
            f0, _t = f(y)
            J = mpmath.matrix(7, 7)
            for j in range(7):
                h = mpmath.mpf("1e-20") * (1 + abs(y[j]))
                yp = list(y)
                yp[j] += h
                fp, _t = f(yp)
                for i in range(7):
                    J[i, j] = (fp[i] - f0[i]) / h
            dy = mpmath.lu_solve(J, mpmath.matrix(f0))
            y = [y[j] - dy[j] for j in range(7)]
        f0, t = f(y)
        z = [mpmath.mpf(0)] * 13
        for j, i in enumerate(lon):
            z[i] = y[j]
        return z, t, max(abs(v) for v in f0)


def test_the_equilibrium_lies_in_e_with_zero_heading_rate_and_track_offset(proof, equilibrium, asl_check):
    """Step 5 against ground truth: the mpmath zero of the longitudinal equations lies in
    the stored box E, has q = 0 (to the Newton residual), the lateral derivatives,
    the heading rate and the east ground speed are exactly 0 there, and
    ||x* - xhat||_P <= e_P."""
    z, _t, resid = equilibrium
    with _mp_model():
        assert resid < mpmath.mpf("1e-30")
        for i in range(13):
            assert mpmath.mpf(float(proof["eq_box_lo"][i])) <= z[i] <= mpmath.mpf(float(proof["eq_box_hi"][i]))
        assert abs(z[6]) < mpmath.mpf("1e-35")
        z0 = list(z)
        z0[6] = mpmath.mpf(0)  # q* = 0 exactly (theta' = q at lateral 0)
        t0 = _terms(proof, z0)
        for i in _asl_field.LATERAL:
            assert t0.xd[i] == 0
        assert t0.psi_dot == 0
        assert t0.ve0 == 0
        w = [(z[i] - mpmath.mpf(float(proof["xhat"][i]))) / mpmath.mpf(float(proof["scale"][i])) for i in range(13)]
        wv = mpmath.matrix(w)
        ep = mpmath.sqrt((wv.T * _mp_matrix(proof["P"]) * wv)[0])
        assert ep <= mpmath.mpf(asl_check.numbers["e_P"])


def _sub_box_data(proof):
    """Per sub-box: bounds, certified contraction bound and scaled interval Jacobian."""
    xhat = np.array(proof["xhat"])
    scale = np.array(proof["scale"])
    P = np.array(proof["P"])
    blo, bhi = _asl_verify._box_of_s(xhat, scale, float(proof["rho"]), np.array(proof["pinv_diag_bound"]))
    ratio = scale[None, :] / scale[:, None]
    out = []
    for slo, shi in _asl_verify.sub_boxes(blo, bhi, [int(s) for s in proof["splits"]]):
        t = _terms(proof, iv_vars(slo, shi))
        jlo, jhi = _asl_verify._jac(t.xd)
        sj_lo = _asl_verify.scale_pow2(jlo, ratio)[0]
        sj_hi = _asl_verify.scale_pow2(jhi, ratio)[1]
        pj_lo, pj_hi = _asl_verify.imatmul(P, P, sj_lo, sj_hi)
        two_c_p = 2.0 * float(proof["c"]) * P
        m_lo = -np.nextafter(np.nextafter(pj_hi + pj_hi.T, np.inf) + np.nextafter(two_c_p, np.inf), np.inf)
        m_hi = -np.nextafter(np.nextafter(pj_lo + pj_lo.T, -np.inf) + np.nextafter(two_c_p, -np.inf), -np.inf)
        out.append((slo, shi, _asl_verify.certified_lambda_min(m_lo, m_hi), sj_lo, sj_hi))
    return out


def test_interval_jacobian_and_contraction_bound_hold_at_the_worst_sub_boxes_points(proof):
    """Steps 2-3 against ground truth: in the two sub-boxes with the smallest certified
    contraction bound, at the centre and at six corners, the 50-digit finite-difference
    Jacobian (D^-1 J D) lies in the interval Jacobian (up to the 1e-20 difference
    error), and lambda_min(-(P J + J^T P + 2 c P)) in mpmath is >= the certified bound."""
    boxes = _sub_box_data(proof)
    worst = sorted(range(len(boxes)), key=lambda k: boxes[k][2])[:2]
    xhat = np.array(proof["xhat"])
    scale = np.array(proof["scale"])
    rng = np.random.default_rng(3)
    with _mp_model():
        P = _mp_matrix(proof["P"])
        c = mpmath.mpf(float(proof["c"]))
        for k in worst:
            slo, shi, cert, sj_lo, sj_hi = boxes[k]
            assert cert > 0.0
            pts = [0.5 * (slo + shi)] + [np.where(rng.random(13) < 0.5, slo, shi) for _ in range(6)]
            for x in pts:
                w = [(mpmath.mpf(float(x[i])) - mpmath.mpf(float(xhat[i]))) / mpmath.mpf(float(scale[i]))
                     for i in range(13)]
                J = _scaled_jacobian(proof, w)
                for i in range(13):
                    for j in range(13):
                        slack = mpmath.mpf("1e-20") * (1 + abs(J[i, j]))
                        assert mpmath.mpf(float(sj_lo[i, j])) - slack <= J[i, j] <= mpmath.mpf(float(sj_hi[i, j])) + slack
                M = -(P * J + J.T * P + 2 * c * P)
                M = (M + M.T) / 2
                assert min(mpmath.eigsy(M, eigvals_only=True)) >= mpmath.mpf(cert)


def test_the_cone_speed_altitude_and_invariance_hold_at_the_extreme_points_of_s(proof, equilibrium, asl_check):
    """Steps 4 and 6 against ground truth at the points of the boundary of S that
    maximise (and minimise) the linearised altitude, ground speed, heading rate and
    track offset, and at 12 random boundary points: altitude and ground speed inside
    the claimed bands; |psi'| <= L_psi ||x - x*||_P and |delta| <= L_delta ||x - x*||_P;
    the track offset at T inside the cone a sqrt(V) + b; and V' < 0 (invariance)."""
    nums, claims = asl_check.numbers, proof["claims"]
    z_star = equilibrium[0]
    rng = np.random.default_rng(11)
    with _mp_model():
        P = _mp_matrix(proof["P"])
        Pinv = P ** -1
        rho = mpmath.mpf(float(proof["rho"]))
        scale = [mpmath.mpf(float(s)) for s in proof["scale"]]
        w_star = [(z_star[i] - mpmath.mpf(float(proof["xhat"][i]))) / scale[i] for i in range(13)]
        zero = [mpmath.mpf(0)] * 13

        def quantities(w):
            _f, t = _scaled_field(proof, w)
            return [_mp_state(proof, w)[8], mpmath.sqrt(t.vn0 ** 2 + t.ve0 ** 2), t.psi_dot,
                    mpmath.atan(t.ve0 / t.vn0)]

        q0 = quantities(zero)
        dirs = []
        h = mpmath.mpf("1e-15")
        for qi in range(4):
            g = mpmath.matrix(13, 1)
            for j in range(13):
                wp = list(zero)
                wp[j] = h
                g[j] = (quantities(wp)[qi] - q0[qi]) / h
            dirs += [g, -g]
        for _ in range(12):
            dirs.append(mpmath.matrix([mpmath.mpf(float(v)) for v in rng.normal(size=13)]))
        for g in dirs:
            w = _boundary_point(Pinv, g, rho)
            alt, spd, psid, delta = quantities(w)
            assert mpmath.mpf(float(claims["alt_lo"])) <= alt <= mpmath.mpf(float(claims["alt_hi"]))
            assert mpmath.mpf(float(claims["speed_lo"])) <= spd <= mpmath.mpf(float(claims["speed_hi"]))
            d = mpmath.matrix([w[i] - w_star[i] for i in range(13)])
            dist = mpmath.sqrt((d.T * P * d)[0])
            assert abs(psid) <= mpmath.mpf(nums["L_psi_dot"]) * dist
            assert abs(delta) <= mpmath.mpf(nums["L_delta"]) * dist
            wv = mpmath.matrix(w)
            V = (wv.T * P * wv)[0]
            assert abs(delta) <= mpmath.mpf(float(claims["track_a"])) * mpmath.sqrt(V) + mpmath.mpf(float(claims["track_b"]))
            fw, _ = _scaled_field(proof, w)
            vdot = 2 * (wv.T * P * mpmath.matrix(fw))[0]
            assert vdot < 0


@pytest.fixture(scope="module")
def invariant():
    inv = asl.proved_invariant(1000.0, 807.0, 0, 0)
    assert inv is not None
    return inv


@settings(max_examples=150, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), ulps=st.integers(-40, 40), psi=st.floats(-10.0, 10.0))
def test_covers_and_its_cone_bound_the_exact_lyapunov_value(invariant, seed, ulps, psi):
    """``covers`` decides ``V(x) <= rho``: attack at the boundary (states a few ulps of
    V inside and outside), ground truth V in exact rationals of the float state. Sound
    outcome: ``lyapunov_upper >= V_exact``; a covered state has ``V_exact <= rho``;
    its half-width is >= ``a sqrt(V_exact) + b`` (mpmath)."""
    rng = np.random.default_rng(seed)
    P = invariant.p_matrix
    u = rng.normal(size=13)
    u *= math.sqrt(invariant.rho / float(u @ P @ u)) * (1.0 + ulps * 1e-15)
    x16 = np.zeros(16)
    x16[list(asl.REDUCED_INDICES)] = invariant.xhat + u * invariant.scale
    x16[asl._PSI] = psi
    z = [(F(float(x16[j])) - F(float(xh))) / F(float(s))
         for j, xh, s in zip(asl.REDUCED_INDICES, invariant.xhat, invariant.scale)]
    V = sum((F(float(P[i, j])) * z[i] * z[j] for i in range(13) for j in range(13)), F(0))
    assert F(invariant.lyapunov_upper(x16)) >= V
    cone = invariant.covers(x16)
    if cone is not None:
        assert V <= F(invariant.rho)
        with mpmath.workdps(60):
            need = (mpmath.mpf(invariant.track_a) * mpmath.sqrt(mpmath.mpf(V.numerator) / V.denominator)
                    + mpmath.mpf(invariant.track_b))
            assert mpmath.mpf(cone.track_halfwidth) >= need
        assert cone.track_center == psi


def test_krawczyk_and_lateral_zero_steps_use_exact_zeros(proof):
    """Step 5's exact-zero argument in the interval code: the lateral derivatives over
    the longitudinal box E with q = 0 are the interval [0, 0] (an enclosure of the
    real values, so they are exactly 0), and with q's exact zero replaced by the tiny
    interval [-1e-300, 1e-300] they are no longer [0, 0] (the check is not vacuous:
    q couples into the lateral equations through the engine's angular momentum)."""
    lon = list(_asl_field.LONGITUDINAL)
    elo = np.array(proof["eq_box_lo"])
    ehi = np.array(proof["eq_box_hi"])
    for q_iv in (iv_const(0.0, 7), None):
        vals = iv_vars(elo[lon], ehi[lon])
        jq = lon.index(6)
        vals[jq] = q_iv if q_iv is not None else Iv(-1e-300, 1e-300, np.zeros(7), np.zeros(7))
        z = [iv_const(0.0, 7) for _ in range(13)]
        for j, i in enumerate(lon):
            z[i] = vals[j]
        t = _terms(proof, z)
        zeros = all(t.xd[i].lo == 0.0 and t.xd[i].hi == 0.0 for i in _asl_field.LATERAL)
        assert zeros is (q_iv is not None)


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), spread=st.sampled_from([1e-6, 1e-3, 1.0]), psi=st.floats(-10.0, 10.0))
def test_the_fleets_straight_code_flies_the_proved_field(proof, seed, spread, psi):
    """The theorem's use in ``certificates.py``: the fleet's STRAIGHT code (BANK_HOLD at
    bank 0 with the fleet's set points) is the field THM-ASL is proved for, bit for
    bit on the 13 reduced derivatives, and the model's (pn', pe') is (vn0, ve0) turned
    by psi (so the ground track is psi + atan(ve0 / vn0), the proof's chi)."""
    from bbverify.aircraft import fleet
    from bbverify.aircraft.f16 import _kernels

    fm = fleet.FleetModel(waypoints=np.zeros((1, 2)))
    modes, params = fm.autopilot_arrays(np.array([[fleet.STRAIGHT]]))
    rng = np.random.default_rng(seed)
    z = np.array(proof["xhat"]) + spread * np.array(proof["scale"]) * rng.normal(size=13) * 20.0
    x16 = np.zeros(16)
    x16[list(asl.REDUCED_INDICES)] = z
    x16[asl._PSI] = psi
    out = np.empty((1, 16))
    _kernels.closed_loop_batch(x16.reshape(1, 16).copy(), modes[0], params[0], 0, 0, out)
    t = _terms(proof, [float(v) for v in z])
    assert np.array_equal(out[0, list(asl.REDUCED_INDICES)], np.array(t.xd))
    assert fm.h_set == proof["h_cmd"]
    assert fm.v_set == proof["v_cmd"]
    assert fm.model == "morelli"
    pn, pe = t.vn0 * math.cos(psi) - t.ve0 * math.sin(psi), t.vn0 * math.sin(psi) + t.ve0 * math.cos(psi)
    assert abs(out[0, 9] - pn) <= 1e-12 * 1000.0
    assert abs(out[0, 10] - pe) <= 1e-12 * 1000.0
    assert abs(out[0, 5] - t.psi_dot) <= 1e-15 * (1.0 + abs(t.psi_dot))
