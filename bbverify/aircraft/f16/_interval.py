"""Outward-rounded interval arithmetic with forward-mode interval gradients.

An :class:`Iv` is a closed interval ``[lo, hi]`` of reals together with an
interval gradient ``[glo, ghi]`` (arrays of length ``n``) with respect to ``n``
independent variables. Every operation returns an enclosure: for every real
point of the input boxes, the exact real result and its exact derivative lie in
the output's intervals.

Why here (``bbverify.aircraft.f16._interval``): the F-16 straight-and-level
proof (``proofs/THM-ASL.md``) and its trusted runtime check
(:mod:`bbverify.aircraft.f16.asl`) are its only users; it sits next to the model
it encloses, inside the trusted base, and imports numpy and the standard library
only.

Rounding
--------
IEEE-754 ``+ - * / sqrt`` are correctly rounded to nearest, so moving a result
one ulp outward (``math.nextafter``) encloses the exact value. Sums use TwoSum
(error-free in round-to-nearest) to round only in the direction of the actual
error, so exact results stay exact (a sum of exact zeros is exactly zero, which
the lateral-symmetry step of the proof relies on); products with an exact zero
factor are exactly zero. ``sin``, ``cos``, ``atan``, ``exp``, ``log`` and
``pow`` come from the platform libm, whose documented error (glibc: at most 1
ulp for these functions on x86-64) is covered by moving 4 ulps outward
(assumption LIBM in ``proofs/THM-ASL.md``). Gradients (arrays) are always moved
one ulp outward per operation.

Non-smooth pieces
-----------------
``clip``-style ``fmin``/``fmax`` return the exact branch where the input box
decides it and otherwise the hull of both pieces, with the gradient hull of
both slopes (a Clarke-style enclosure of the generalised derivative). Branch
tests that cannot be enclosed that way (``decide_gt``) raise
:class:`UndecidedBranch`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

__all__ = [
    "Iv",
    "UndecidedBranch",
    "decide_ge",
    "decide_gt",
    "fmax",
    "fmin",
    "iv_const",
    "iv_vars",
]

FloatArray = NDArray[np.float64]

_INF = math.inf
_LIBM_ULPS = 4


class UndecidedBranch(ValueError):
    """A branch of the model is not decided on the input box (the box straddles it)."""


def _dn(x: float) -> float:
    return math.nextafter(x, -_INF)


def _up(x: float) -> float:
    return math.nextafter(x, _INF)


def _dn_k(x: float, k: int) -> float:
    for _ in range(k):
        x = math.nextafter(x, -_INF)
    return x


def _up_k(x: float, k: int) -> float:
    for _ in range(k):
        x = math.nextafter(x, _INF)
    return x


def _add_dn(a: float, b: float) -> float:
    """Largest float <= a + b (exact real sum), via TwoSum's error sign."""
    s = a + b
    if not math.isfinite(s):
        return s  # overflow: a non-finite bound, rejected by Iv.is_finite
    bb = s - a
    err = (a - (s - bb)) + (b - bb)
    return _dn(s) if err < 0.0 else s


def _add_up(a: float, b: float) -> float:
    """Smallest float >= a + b."""
    s = a + b
    if not math.isfinite(s):
        return s
    bb = s - a
    err = (a - (s - bb)) + (b - bb)
    return _up(s) if err > 0.0 else s


def _mul_dn(a: float, b: float) -> float:
    if a == 0.0 or b == 0.0:
        return 0.0
    return _dn(a * b)


def _mul_up(a: float, b: float) -> float:
    if a == 0.0 or b == 0.0:
        return 0.0
    return _up(a * b)


def _vdn(x: FloatArray) -> FloatArray:
    return np.nextafter(x, -_INF)


def _vup(x: FloatArray) -> FloatArray:
    return np.nextafter(x, _INF)


def _vmul(
    alo: float, ahi: float, glo: FloatArray, ghi: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """Enclosure of [alo, ahi] * [glo, ghi] elementwise (interval scalar times vector)."""
    p1 = alo * glo
    p2 = alo * ghi
    p3 = ahi * glo
    p4 = ahi * ghi
    lo = np.minimum(np.minimum(p1, p2), np.minimum(p3, p4))
    hi = np.maximum(np.maximum(p1, p2), np.maximum(p3, p4))
    return _vdn(lo), _vup(hi)


class Iv:
    """Interval value ``[lo, hi]`` with interval gradient ``[glo, ghi]`` (arrays, (n,)).

    Parameters
    ----------
    lo, hi : float
        Bounds of the value, ``lo <= hi``.
    glo, ghi : (n,) float64
        Bounds of the gradient; ``glo <= ghi`` elementwise.

    Notes
    -----
    Python operators work with floats on either side (a float is an exact point
    with zero gradient). ``x * x`` (the same object twice) is the square, which
    is tighter than the product when the interval contains 0.
    """

    __slots__ = ("ghi", "glo", "hi", "lo")

    def __init__(self, lo: float, hi: float, glo: FloatArray, ghi: FloatArray) -> None:
        if not lo <= hi:
            raise ValueError(f"Iv: expected lo <= hi, got [{lo!r}, {hi!r}]")
        self.lo = float(lo)
        self.hi = float(hi)
        self.glo = glo
        self.ghi = ghi

    # ----------------------------------------------------------- basics
    @property
    def n(self) -> int:
        """Number of variables of the gradient."""
        return int(self.glo.shape[0])

    def width(self) -> float:
        """Upper bound on hi - lo."""
        return _add_up(self.hi, -self.lo)

    def mag(self) -> float:
        """max |v| over the interval."""
        return max(abs(self.lo), abs(self.hi))

    def gmag(self) -> FloatArray:
        """Elementwise max |g_i| over the gradient intervals."""
        return np.maximum(np.abs(self.glo), np.abs(self.ghi))

    def is_finite(self) -> bool:
        """True when every bound (value and gradient) is finite."""
        return (
            math.isfinite(self.lo)
            and math.isfinite(self.hi)
            and bool(np.all(np.isfinite(self.glo)))
            and bool(np.all(np.isfinite(self.ghi)))
        )

    def contains(self, v: float) -> bool:
        """True when ``lo <= v <= hi``."""
        return self.lo <= v <= self.hi

    def restrict(self, lo: float, hi: float) -> Iv:
        """The same quantity known to lie in [lo, hi] (intersection); gradient unchanged."""
        return Iv(max(self.lo, lo), min(self.hi, hi), self.glo, self.ghi)

    def hull(self, other: Iv) -> Iv:
        """Smallest interval (value and gradient) containing both."""
        return Iv(
            min(self.lo, other.lo),
            max(self.hi, other.hi),
            np.minimum(self.glo, other.glo),
            np.maximum(self.ghi, other.ghi),
        )

    def _zero_grad(self) -> FloatArray:
        return np.zeros_like(self.glo)

    def _lift(self, c: float) -> Iv:
        z = self._zero_grad()
        return Iv(c, c, z, z)

    def __repr__(self) -> str:
        return f"Iv([{self.lo!r}, {self.hi!r}], n={self.n})"

    # ----------------------------------------------------------- arithmetic
    def __neg__(self) -> Iv:
        return Iv(-self.hi, -self.lo, -self.ghi, -self.glo)

    def __add__(self, other: float | Iv) -> Iv:
        if isinstance(other, Iv):
            return Iv(
                _add_dn(self.lo, other.lo),
                _add_up(self.hi, other.hi),
                _vdn(self.glo + other.glo),
                _vup(self.ghi + other.ghi),
            )
        c = float(other)
        return Iv(_add_dn(self.lo, c), _add_up(self.hi, c), self.glo, self.ghi)

    __radd__ = __add__

    def __sub__(self, other: float | Iv) -> Iv:
        if isinstance(other, Iv):
            return self + (-other)
        return self + (-float(other))

    def __rsub__(self, other: float) -> Iv:
        return (-self) + float(other)

    def _mul_value(self, alo: float, ahi: float) -> tuple[float, float]:
        blo, bhi = self.lo, self.hi
        lo = min(
            _mul_dn(alo, blo), _mul_dn(alo, bhi), _mul_dn(ahi, blo), _mul_dn(ahi, bhi)
        )
        hi = max(
            _mul_up(alo, blo), _mul_up(alo, bhi), _mul_up(ahi, blo), _mul_up(ahi, bhi)
        )
        return lo, hi

    def __mul__(self, other: float | Iv) -> Iv:
        if isinstance(other, Iv):
            if other is self:
                return self.sqr()
            lo, hi = self._mul_value(other.lo, other.hi)
            a_lo, a_hi = _vmul(self.lo, self.hi, other.glo, other.ghi)
            b_lo, b_hi = _vmul(other.lo, other.hi, self.glo, self.ghi)
            return Iv(lo, hi, _vdn(a_lo + b_lo), _vup(a_hi + b_hi))
        c = float(other)
        lo, hi = self._mul_value(c, c)
        glo, ghi = _vmul(c, c, self.glo, self.ghi)
        return Iv(lo, hi, glo, ghi)

    __rmul__ = __mul__

    def sqr(self) -> Iv:
        """x^2 (tight when the interval contains 0); derivative 2 x."""
        a, b = self.lo, self.hi
        hi = max(_mul_up(a, a), _mul_up(b, b))
        lo = 0.0 if a <= 0.0 <= b else min(_mul_dn(a, a), _mul_dn(b, b))
        two_lo, two_hi = 2.0 * a, 2.0 * b  # exact (power of two)
        glo, ghi = _vmul(two_lo, two_hi, self.glo, self.ghi)
        return Iv(lo, hi, glo, ghi)

    def recip(self) -> Iv:
        """1 / x for an interval not containing 0; derivative -1/x^2."""
        if self.lo <= 0.0 <= self.hi:
            raise UndecidedBranch(
                f"recip: interval [{self.lo!r}, {self.hi!r}] contains 0"
            )
        lo = _dn(1.0 / self.hi)
        hi = _up(1.0 / self.lo)
        r = Iv(lo, hi, self._zero_grad(), self._zero_grad())
        d = -(r.sqr())
        glo, ghi = _vmul(d.lo, d.hi, self.glo, self.ghi)
        return Iv(lo, hi, glo, ghi)

    def __truediv__(self, other: float | Iv) -> Iv:
        if isinstance(other, Iv):
            if (
                self.lo == 0.0
                and self.hi == 0.0
                and bool(np.all(self.glo == 0.0))
                and bool(np.all(self.ghi == 0.0))
            ):
                other.recip()  # still reject a divisor containing 0
                return self
            return self * other.recip()
        c = float(other)
        if c == 0.0:
            raise UndecidedBranch("division by the constant 0")
        lo = min(self.lo / c, self.hi / c)
        hi = max(self.lo / c, self.hi / c)
        if self.lo != 0.0 or self.hi != 0.0:
            lo, hi = _dn(lo), _up(hi)
        g1 = self.glo / c
        g2 = self.ghi / c
        return Iv(lo, hi, _vdn(np.minimum(g1, g2)), _vup(np.maximum(g1, g2)))

    def __rtruediv__(self, other: float) -> Iv:
        return self.recip() * float(other)

    def __pow__(self, e: float) -> Iv:
        """x ** e for x > 0 and a float exponent e (monotone pieces); derivative e x^(e-1)."""
        e = float(e)
        if e == 2.0:
            return self.sqr()
        if not self.lo > 0.0:
            raise UndecidedBranch(
                f"pow: base [{self.lo!r}, {self.hi!r}] is not positive"
            )
        lo, hi = _pow_range(self.lo, self.hi, e)
        dlo, dhi = _pow_range(self.lo, self.hi, e - 1.0)
        z = self._zero_grad()
        d = Iv(dlo, dhi, z, z) * e
        glo, ghi = _vmul(d.lo, d.hi, self.glo, self.ghi)
        return Iv(lo, hi, glo, ghi)

    # ----------------------------------------------------------- functions
    def sqrt(self) -> Iv:
        """Square root of an interval with lo > 0; derivative 1 / (2 sqrt x)."""
        if not self.lo > 0.0:
            raise UndecidedBranch(f"sqrt: [{self.lo!r}, {self.hi!r}] is not positive")
        lo = _dn(math.sqrt(self.lo))
        hi = _up(math.sqrt(self.hi))
        z = self._zero_grad()
        d = Iv(lo, hi, z, z).recip() * 0.5
        glo, ghi = _vmul(d.lo, d.hi, self.glo, self.ghi)
        return Iv(max(lo, 0.0), hi, glo, ghi)

    def _is_exact_zero(self) -> bool:
        return self.lo == 0.0 and self.hi == 0.0

    def sin(self) -> Iv:
        """sin x; derivative cos x."""
        if self._is_exact_zero():
            return Iv(0.0, 0.0, self.glo, self.ghi)  # sin 0 = 0, cos 0 = 1 exactly
        lo, hi = _sin_range(self.lo, self.hi)
        clo, chi = _sin_range(
            self.lo + math.pi / 2.0, self.hi + math.pi / 2.0, slack=True
        )
        glo, ghi = _vmul(clo, chi, self.glo, self.ghi)
        return Iv(lo, hi, glo, ghi)

    def cos(self) -> Iv:
        """cos x; derivative -sin x."""
        if self._is_exact_zero():
            z = self._zero_grad()
            return Iv(1.0, 1.0, z, z)
        lo, hi = _sin_range(
            self.lo + math.pi / 2.0, self.hi + math.pi / 2.0, slack=True
        )
        slo, shi = _sin_range(self.lo, self.hi)
        glo, ghi = _vmul(-shi, -slo, self.glo, self.ghi)
        return Iv(lo, hi, glo, ghi)

    def atan(self) -> Iv:
        """arctan x (monotone); derivative 1 / (1 + x^2)."""
        lo = max(_dn_k(math.atan(self.lo), _LIBM_ULPS), -math.pi / 2.0 - 1e-15)
        hi = min(_up_k(math.atan(self.hi), _LIBM_ULPS), math.pi / 2.0 + 1e-15)
        z = self._zero_grad()
        base = Iv(self.lo, self.hi, z, z)
        d = (base.sqr() + 1.0).recip()
        glo, ghi = _vmul(d.lo, d.hi, self.glo, self.ghi)
        return Iv(lo, hi, glo, ghi)


def _pow_range(lo: float, hi: float, e: float) -> tuple[float, float]:
    """Enclosure of x**e over [lo, hi], 0 < lo (monotone in x)."""
    a = math.pow(lo, e)
    b = math.pow(hi, e)
    r_lo, r_hi = (a, b) if e >= 0.0 else (b, a)
    return max(_dn_k(r_lo, _LIBM_ULPS), 0.0), _up_k(r_hi, _LIBM_ULPS)


def _sin_range(a: float, b: float, *, slack: bool = False) -> tuple[float, float]:
    """Enclosure of sin over [a, b] (a, b floats; with ``slack`` the endpoints are
    themselves rounded sums, so the range is taken over [a - ulp, b + ulp])."""
    if slack:
        # a, b are rounded sums x + pi/2 (the float pi/2 is itself 6e-17 off)
        a, b = _dn(a - 1e-15 * (1.0 + abs(a))), _up(b + 1e-15 * (1.0 + abs(b)))
    if not (math.isfinite(a) and math.isfinite(b)):
        return -1.0, 1.0
    if b - a >= 2.0 * math.pi:
        return -1.0, 1.0
    sa, sb = math.sin(a), math.sin(b)
    lo = max(_dn_k(min(sa, sb), _LIBM_ULPS), -1.0)
    hi = min(_up_k(max(sa, sb), _LIBM_ULPS), 1.0)
    # critical points pi/2 + k pi; a small relative slack covers the rounding of
    # k pi + pi/2 (including an extremum that is not there only widens the result)
    eps = 1e-12 * (1.0 + abs(a) + abs(b))
    k0 = math.floor((a - eps - math.pi / 2.0) / math.pi) - 1
    k1 = math.ceil((b + eps - math.pi / 2.0) / math.pi) + 1
    for kk in range(k0, k1 + 1):
        c = math.pi / 2.0 + kk * math.pi
        if a - eps <= c <= b + eps:
            if kk % 2 == 0:
                hi = 1.0
            else:
                lo = -1.0
    return lo, hi


# ----------------------------------------------------------------- helpers
def iv_const(c: float, n: int) -> Iv:
    """The exact constant ``c`` with a zero gradient of length n."""
    z = np.zeros(n)
    return Iv(c, c, z, z)


def iv_vars(
    lo: Sequence[float] | FloatArray, hi: Sequence[float] | FloatArray
) -> list[Iv]:
    """Independent variables x_i in [lo_i, hi_i], gradient e_i (identity)."""
    lo_a = np.asarray(lo, dtype=np.float64)
    hi_a = np.asarray(hi, dtype=np.float64)
    n = lo_a.shape[0]
    out = []
    for i in range(n):
        g = np.zeros(n)
        g[i] = 1.0
        out.append(Iv(float(lo_a[i]), float(hi_a[i]), g, g.copy()))
    return out


def fmax(x: float | Iv, c: float) -> float | Iv:
    """max(x, c) for a float constant c: exact branch where decided, else the hull."""
    if not isinstance(x, Iv):
        return max(x, c)
    if x.lo >= c:
        return x
    if x.hi <= c:
        return x._lift(c)
    z = x._zero_grad()
    return Iv(c, x.hi, np.minimum(z, x.glo), np.maximum(z, x.ghi))


def fmin(x: float | Iv, c: float) -> float | Iv:
    """min(x, c) for a float constant c: exact branch where decided, else the hull."""
    if not isinstance(x, Iv):
        return min(x, c)
    if x.hi <= c:
        return x
    if x.lo >= c:
        return x._lift(c)
    z = x._zero_grad()
    return Iv(x.lo, c, np.minimum(z, x.glo), np.maximum(z, x.ghi))


def decide_ge(x: float | Iv, c: float) -> bool:
    """``x >= c``, decided on the whole interval, else :class:`UndecidedBranch`."""
    if not isinstance(x, Iv):
        return x >= c
    if x.lo >= c:
        return True
    if x.hi < c:
        return False
    raise UndecidedBranch(f"branch x >= {c!r} undecided on [{x.lo!r}, {x.hi!r}]")


def decide_gt(x: float | Iv, c: float) -> bool:
    """``x > c``, decided on the whole interval, else :class:`UndecidedBranch`."""
    if not isinstance(x, Iv):
        return x > c
    if x.lo > c:
        return True
    if x.hi <= c:
        return False
    raise UndecidedBranch(f"branch x > {c!r} undecided on [{x.lo!r}, {x.hi!r}]")
