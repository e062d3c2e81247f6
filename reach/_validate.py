"""Input validation shared by the set constructors and queries.

Every message names the function and the argument, says what was expected and what
arrived (STYLE.md section 5). The functions return fresh, read-only float64 copies,
so that sets stay immutable whatever the caller does with its arrays afterwards.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from bbverify.errors import DimensionMismatch, InvalidArgument

__all__ = ["as_matrix", "as_vector", "frozen"]


def frozen(a: NDArray[np.float64]) -> NDArray[np.float64]:
    """Return ``a`` marked read-only (in place) for storage in an immutable set."""
    a.flags.writeable = False
    return a


def _to_float_array(value: Any, where: str, name: str) -> NDArray[np.float64]:
    if isinstance(value, (str, bytes)):
        raise InvalidArgument(f"{where}: {name} must be numeric, got {type(value).__name__}")
    try:
        arr = np.array(value, dtype=np.float64, copy=True)
    except (TypeError, ValueError) as exc:
        raise InvalidArgument(
            f"{where}: {name} must be a numeric array, got {type(value).__name__} ({exc})"
        ) from None
    return arr


def _check_finite(arr: NDArray[np.float64], where: str, name: str) -> None:
    if not np.all(np.isfinite(arr)):
        bad = np.argwhere(~np.isfinite(arr))[0]
        idx = tuple(int(i) for i in bad)
        raise InvalidArgument(
            f"{where}: {name} must be finite, but entry {idx if len(idx) != 1 else idx[0]}"
            f" is {float(arr[tuple(bad)])!r}"
        )


def as_vector(
    value: Any, where: str, name: str, dim: int | None = None
) -> NDArray[np.float64]:
    """Return ``value`` as a finite, read-only float64 vector of shape ``(dim,)``.

    Raises
    ------
    InvalidArgument
        Non-numeric, NaN or inf entries, or an empty vector.
    DimensionMismatch
        Wrong number of dimensions or wrong length.
    """
    arr = _to_float_array(value, where, name)
    if arr.ndim != 1:
        raise DimensionMismatch(
            f"{where}: {name} must be a 1-D array of shape (n,), got shape {arr.shape}"
        )
    if dim is not None and arr.shape[0] != dim:
        raise DimensionMismatch(
            f"{where}: {name} has shape {arr.shape} but the set has dim {dim}"
        )
    if arr.shape[0] == 0:
        raise InvalidArgument(f"{where}: {name} must not be empty, got shape (0,)")
    _check_finite(arr, where, name)
    return frozen(arr)


def as_matrix(
    value: Any,
    where: str,
    name: str,
    rows: int | None = None,
    cols: int | None = None,
    allow_empty_cols: bool = False,
    allow_empty_rows: bool = False,
) -> NDArray[np.float64]:
    """Return ``value`` as a finite, read-only float64 matrix.

    Raises
    ------
    InvalidArgument
        Non-numeric, NaN or inf entries; zero columns unless ``allow_empty_cols``.
    DimensionMismatch
        Not 2-D, or the number of rows/columns differs from ``rows``/``cols``.
    """
    arr = _to_float_array(value, where, name)
    if arr.ndim != 2:
        raise DimensionMismatch(
            f"{where}: {name} must be a 2-D array, got shape {arr.shape}"
        )
    if rows is not None and arr.shape[0] != rows:
        raise DimensionMismatch(
            f"{where}: {name} must have {rows} rows, got shape {arr.shape}"
        )
    if cols is not None and arr.shape[1] != cols:
        raise DimensionMismatch(
            f"{where}: {name} must have {cols} columns, got shape {arr.shape}"
        )
    if arr.shape[0] == 0 and not allow_empty_rows:
        raise InvalidArgument(f"{where}: {name} must have at least one row, got shape {arr.shape}")
    if arr.shape[1] == 0 and not allow_empty_cols:
        raise InvalidArgument(
            f"{where}: {name} must have at least one column, got shape {arr.shape}"
        )
    _check_finite(arr, where, name)
    return frozen(arr)
