"""THM-ASL step 1: the outward-rounded interval arithmetic encloses values and derivatives.

For random boxes and random points inside, the float value of every operation
lies in the interval value (after the float's own rounding, which the outward
rounding must cover: the exact value is within 1 ulp of a correctly rounded
float and within a few ulps for libm), and the exact derivative (an analytic
formula, evaluated in float with a relative allowance of 1e-12, far above its
few-ulp error) lies in the interval gradient. A deliberately shrunk enclosure
is caught by the same checks.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from bbverify.aircraft.f16._interval import (
    Iv,
    UndecidedBranch,
    decide_ge,
    decide_gt,
    fmax,
    fmin,
    iv_vars,
)

# operation name -> (interval op, float op, float derivative, domain (lo, hi))
UNARY = {
    "neg": (lambda x: -x, lambda v: -v, lambda v: -1.0, (-5.0, 5.0)),
    "sqr": (lambda x: x * x, lambda v: v * v, lambda v: 2 * v, (-5.0, 5.0)),
    "recip": (lambda x: x.recip(), lambda v: 1 / v, lambda v: -1 / v**2, (0.1, 50.0)),
    "sqrt": (lambda x: x.sqrt(), math.sqrt, lambda v: 0.5 / math.sqrt(v), (0.01, 1e4)),
    "sin": (lambda x: x.sin(), math.sin, math.cos, (-8.0, 8.0)),
    "cos": (lambda x: x.cos(), math.cos, lambda v: -math.sin(v), (-8.0, 8.0)),
    "atan": (lambda x: x.atan(), math.atan, lambda v: 1 / (1 + v * v), (-20.0, 20.0)),
    "pow4.14": (lambda x: x**4.14, lambda v: v**4.14, lambda v: 4.14 * v**3.14, (0.5, 1.5)),
    "pow-1.5": (lambda x: x**-1.5, lambda v: v**-1.5, lambda v: -1.5 * v**-2.5, (0.5, 3.0)),
    "rdiv": (lambda x: 3.0 / x, lambda v: 3.0 / v, lambda v: -3.0 / v**2, (0.2, 9.0)),
    "cmul": (lambda x: x * -2.7, lambda v: v * -2.7, lambda v: -2.7, (-9.0, 9.0)),
    "cdiv": (lambda x: x / 7.3, lambda v: v / 7.3, lambda v: 1 / 7.3, (-9.0, 9.0)),
    "cadd": (lambda x: 0.1 + x, lambda v: 0.1 + v, lambda v: 1.0, (-9.0, 9.0)),
    "rsub": (lambda x: 0.3 - x, lambda v: 0.3 - v, lambda v: -1.0, (-9.0, 9.0)),
    "fmin": (lambda x: fmin(x, 0.5), lambda v: min(v, 0.5), lambda v: 1.0 if v < 0.5 else 0.0, (-3.0, 3.0)),
    "fmax": (lambda x: fmax(x, -0.5), lambda v: max(v, -0.5), lambda v: 1.0 if v > -0.5 else 0.0, (-3.0, 3.0)),
}  # fmt: skip

BINARY = {
    "add": (lambda x, y: x + y, lambda a, b: a + b, lambda a, b: (1.0, 1.0)),
    "sub": (lambda x, y: x - y, lambda a, b: a - b, lambda a, b: (1.0, -1.0)),
    "mul": (lambda x, y: x * y, lambda a, b: a * b, lambda a, b: (b, a)),
    "div": (lambda x, y: x / y, lambda a, b: a / b, lambda a, b: (1 / b, -a / b**2)),
}


def _box(lo: float, hi: float, a: float, b: float) -> tuple[float, float]:
    """Sub-interval of [lo, hi] from two fractions."""
    u, v = sorted((a, b))
    return lo + (hi - lo) * u, lo + (hi - lo) * v


def _inside(v: float, lo: float, hi: float, rel: float = 0.0) -> bool:
    tol = rel * max(1.0, abs(v))
    return lo - tol <= v <= hi + tol


def _check_unary(
    name: str, fr: tuple[float, float], t: float, shrink: float = 0.0
) -> bool:
    op, fop, dop, (dlo, dhi) = UNARY[name]
    lo, hi = _box(dlo, dhi, *fr)
    (x,) = iv_vars([lo], [hi])
    y = op(x)
    if not isinstance(y, Iv):
        raise TypeError(name)
    ylo, yhi = y.lo, y.hi - shrink * (y.hi - y.lo)
    v = min(
        max(lo + (hi - lo) * t, lo), hi
    )  # a point of the box (rounding may overshoot)
    if not _inside(fop(v), ylo, yhi):
        return False
    # the float value is within a few ulps of the exact one; the enclosure must
    # contain the exact value, so compare the float one against the enclosure
    # widened by 8 ulps only where libm is involved: no widening needed here as
    # the enclosure is itself >= 4 ulps outward for libm functions
    d = dop(v)
    if name in ("fmin", "fmax"):
        return _inside(d, float(y.glo[0]), float(y.ghi[0]))
    return _inside(d, float(y.glo[0]), float(y.ghi[0]), rel=1e-12)


fractions = st.tuples(st.floats(0.0, 1.0), st.floats(0.0, 1.0))


@pytest.mark.parametrize("name", sorted(UNARY))
@given(fr=fractions, t=st.floats(0.0, 1.0))
@settings(max_examples=150)
def test_unary_encloses_value_and_derivative(
    name: str, fr: tuple[float, float], t: float
) -> None:
    assert _check_unary(name, fr, t)


@pytest.mark.parametrize("name", sorted(BINARY))
@given(fx=fractions, fy=fractions, s=st.floats(0.0, 1.0), t=st.floats(0.0, 1.0),
       neg=st.booleans())  # fmt: skip
@settings(max_examples=150)
def test_binary_encloses_value_and_gradient(
    name: str, fx, fy, s: float, t: float, neg: bool
) -> None:
    op, fop, dop = BINARY[name]
    xlo, xhi = _box(-10.0, 10.0, *fx)
    ylo, yhi = _box(0.2, 10.0, *fy) if name == "div" else _box(-10.0, 10.0, *fy)
    if neg and name == "div":
        ylo, yhi = -yhi, -ylo
    x, y = iv_vars([xlo, ylo], [xhi, yhi])
    z = op(x, y)
    a = min(max(xlo + (xhi - xlo) * s, xlo), xhi)
    b = min(max(ylo + (yhi - ylo) * t, ylo), yhi)
    assert z.lo <= fop(a, b) <= z.hi
    ga, gb = dop(a, b)
    assert _inside(ga, z.glo[0], z.ghi[0], 1e-12)
    assert _inside(gb, z.glo[1], z.ghi[1], 1e-12)


@given(fr=fractions, t=st.floats(0.0, 1.0))
def test_composite_chain_rule(fr: tuple[float, float], t: float) -> None:
    """sin(x) * sqrt(x) / (1 + x^2): a composition, against its analytic derivative."""
    lo, hi = _box(0.1, 6.0, *fr)
    (x,) = iv_vars([lo], [hi])
    y = x.sin() * x.sqrt() / (x * x + 1.0)
    v = min(max(lo + (hi - lo) * t, lo), hi)
    f = math.sin(v) * math.sqrt(v) / (v * v + 1)
    df = (
        (math.cos(v) * math.sqrt(v) + math.sin(v) * 0.5 / math.sqrt(v)) * (v * v + 1)
        - math.sin(v) * math.sqrt(v) * 2 * v
    ) / (v * v + 1) ** 2
    assert y.lo <= f <= y.hi
    assert _inside(df, y.glo[0], y.ghi[0], 1e-12)


def test_shrunk_enclosure_is_caught() -> None:
    """Mutation: cutting 5 % off the top of each enclosure must make the checks fail."""
    rng = np.random.default_rng(7)
    for name in ("sqr", "sin", "cos", "atan", "sqrt", "pow4.14", "recip"):
        caught = False
        for _ in range(400):
            fr = (float(rng.random()), float(rng.random()))
            if abs(fr[0] - fr[1]) < 0.05:
                continue
            if not _check_unary(
                name, fr, 1.0 - 1e-3 * float(rng.random()), shrink=0.05
            ) or not _check_unary(name, fr, float(rng.random()), shrink=0.05):
                caught = True
                break
        assert caught, name


def test_exact_zero_stays_exact() -> None:
    """Sums and products of exact zeros are exact (the lateral-symmetry step relies on it)."""
    (x,) = iv_vars([0.0], [0.0])
    y = (x * 3.7 + x.sin() * 2.0 - x * x) / (x.cos() + 1.0)
    assert (y.lo, y.hi) == (0.0, 0.0)
    z = x + 0.1 - 0.1
    assert z.lo <= 0.0 <= z.hi


def test_outward_rounding_of_an_inexact_sum() -> None:
    (x,) = iv_vars([0.1], [0.1])
    y = x + 0.2
    assert y.lo < y.hi  # 0.1 + 0.2 is inexact: both sides enclosed
    from fractions import Fraction

    exact = Fraction(0.1) + Fraction(0.2)
    assert Fraction(y.lo) <= exact <= Fraction(y.hi)


def test_branches_and_domain_errors() -> None:
    (x,) = iv_vars([-1.0], [1.0])
    with pytest.raises(UndecidedBranch):
        decide_gt(x, 0.0)
    with pytest.raises(UndecidedBranch):
        decide_ge(x, 0.5)
    with pytest.raises(UndecidedBranch):
        x.recip()
    with pytest.raises(UndecidedBranch):
        x.sqrt()
    assert decide_gt(x, -2.0)
    assert not decide_ge(x, 1.5)
    h = fmin(x, 0.0)
    assert isinstance(h, Iv)
    assert (h.glo[0], h.ghi[0]) == (0.0, 1.0)  # hull of both slopes
    with pytest.raises(ValueError, match="lo <= hi"):
        Iv(1.0, 0.0, np.zeros(1), np.zeros(1))
