"""Input validation shared by the public boundary of bbverify (private)."""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from bbverify.errors import DimensionMismatch, InvalidArgument


def as_finite_array(
    value: Any, name: str, *, ndim: int | None = None, shape: tuple[int | None, ...] | None = None
) -> NDArray[np.float64]:
    """Return ``value`` as a read-only float64 copy, rejecting NaN, inf and bad shapes.

    Parameters
    ----------
    value
        Anything numpy can turn into a float array.
    name
        The argument's name, used in error messages.
    ndim
        Required number of dimensions, if any.
    shape
        Required shape; ``None`` entries match any length.

    Raises
    ------
    InvalidArgument
        If ``value`` is not numeric or holds NaN or inf.
    DimensionMismatch
        If the number of dimensions or the shape differ from what is required.
    """
    if value is None or isinstance(value, str | bytes):
        raise InvalidArgument(
            f"{name}: expected a numeric array, got {type(value).__name__}"
        )
    try:
        arr = np.array(value, dtype=np.float64, copy=True)
    except (TypeError, ValueError) as exc:
        raise InvalidArgument(
            f"{name}: expected a numeric array, got {type(value).__name__} ({exc})"
        ) from None
    if ndim is not None and arr.ndim != ndim:
        raise DimensionMismatch(
            f"{name}: expected a {ndim}-D array, got shape {arr.shape}"
        )
    if shape is not None:
        if arr.ndim != len(shape) or any(
            want is not None and want != got for want, got in zip(shape, arr.shape)
        ):
            want_text = "(" + ", ".join("*" if s is None else str(s) for s in shape) + (
                ",)" if len(shape) == 1 else ")")
            raise DimensionMismatch(
                f"{name}: expected shape {want_text}, got {arr.shape}"
            )
    if not np.all(np.isfinite(arr)):
        bad = int(np.size(arr) - np.count_nonzero(np.isfinite(arr)))
        raise InvalidArgument(
            f"{name}: expected finite values, got {bad} NaN or inf entr"
            f"{'y' if bad == 1 else 'ies'}"
        )
    arr.flags.writeable = False
    return arr


def as_positive_float(value: Any, name: str, *, allow_zero: bool = False) -> float:
    """Return ``value`` as a finite float > 0 (or >= 0 with ``allow_zero``)."""
    if isinstance(value, str | bytes | bool) or value is None:
        raise InvalidArgument(f"{name}: expected a number, got {type(value).__name__}")
    try:
        out = float(value)
    except (TypeError, ValueError):
        raise InvalidArgument(
            f"{name}: expected a number, got {type(value).__name__}"
        ) from None
    if not np.isfinite(out) or out < 0 or (out == 0 and not allow_zero):
        want = "a finite number >= 0" if allow_zero else "a finite number > 0"
        raise InvalidArgument(f"{name}: expected {want}, got {value!r}")
    return out


def as_index(value: Any, name: str, *, minimum: int = 0) -> int:
    """Return ``value`` as an int >= ``minimum``; floats, strings and bools are refused."""
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < minimum:
        raise InvalidArgument(f"{name}: expected an integer >= {minimum}, got {value!r}")
    return int(value)
