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

from bbverify.errors import MalformedCertificate
from bbverify.verdict import CheckResult

__all__ = ["guarded"]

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
