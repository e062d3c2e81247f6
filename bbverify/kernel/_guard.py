"""One rule for every registered kernel check: a malformed field is MalformedCertificate.

A certificate's fields come from an untrusted producer (or a file). Whatever numpy or
Python raises while a check reads them (``ValueError`` from a bad shape,
``TypeError`` from a string, ``OverflowError`` from a huge integer) means the
certificate is malformed: :func:`guarded` turns those into
:class:`~bbverify.errors.MalformedCertificate`, so no raw exception escapes the kernel.
Float traps (``FloatingPointError`` under ``np.errstate(..., "raise")``) pass through
to :func:`bbverify.kernel.check`, which reports them as UNKNOWN.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import Any, TypeVar

import numpy as np

from bbverify.errors import MalformedCertificate
from bbverify.verdict import CheckResult

__all__ = ["guarded", "identical"]

_C = TypeVar("_C")
_P = TypeVar("_P")

_RAW = (ValueError, TypeError, OverflowError, ZeroDivisionError, IndexError, KeyError, AttributeError)


def guarded(fn: Callable[[_C, _P], CheckResult]) -> Callable[[_C, _P], CheckResult]:
    """Wrap a registered check so that raw errors from malformed fields are malformed."""

    @functools.wraps(fn)
    def wrapper(cert: _C, problem: _P) -> CheckResult:
        try:
            return fn(cert, problem)
        except MalformedCertificate:
            raise
        except _RAW as exc:
            name: Any = type(cert).__name__
            raise MalformedCertificate(f"certificate {name}: malformed field ({type(exc).__name__}: {exc})") from None

    return wrapper


def identical(a: Any, b: Any) -> bool:
    """True iff ``a`` and ``b`` hold the same numbers, signs of zero included.

    ``np.array_equal`` calls ``-0.0`` and ``0.0`` equal, yet a plant may tell them
    apart (``copysign``, ``arctan2``, ``1 / x``, ``signbit``), and ``-0.0 + 0.0`` is
    ``0.0``: a claim checked at one zero is not a claim about the other. Every place
    where the kernel accepts that two values are *the same* (a certificate's subject
    and the decision's own state and sequence; a terminal's state and the
    re-simulated one; a fixed point and its image) asks this instead. NaN is never
    identical to anything (every acceptance test fails on NaN).
    """
    if (type(a) is np.ndarray and type(b) is np.ndarray and a.shape == b.shape
            and a.dtype == np.float64 and b.dtype == np.float64):
        # Native float64 of one shape (the common case): the same bytes, and no NaN.
        return a.tobytes() == b.tobytes() and not bool(np.isnan(a).any())
    if not np.array_equal(a, b):
        return False
    return bool(np.array_equal(np.signbit(a), np.signbit(b)))
