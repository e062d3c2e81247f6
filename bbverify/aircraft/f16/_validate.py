"""Input checks shared by the public F-16 functions (private)."""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from bbverify.aircraft.f16 import _kernels, _model
from bbverify.errors import DimensionMismatch, InvalidArgument

__all__: list[str] = []

MODELS = {"morelli": _model.MODEL_MORELLI, "stevens": _model.MODEL_STEVENS}
_STATE_NAMES = (
    "vt", "alpha", "beta", "phi", "theta", "psi", "p", "q", "r", "pn", "pe", "h",
    "pow", "int_Nz", "int_ps", "int_Ny_r",
)  # fmt: skip


def model_code(func: str, model: object) -> int:
    """Map a model name to its kernel code, or raise InvalidArgument."""
    if not isinstance(model, str) or model not in MODELS:
        raise InvalidArgument(
            f"{func}: model must be one of {sorted(MODELS)}, got {model!r}"
        )
    return MODELS[model]


def flags_code(fix_double_damping: bool, fix_ps_alpha: bool) -> int:
    """Bit mask of the documented corrections (both off reproduces the reference)."""
    return (_model.FIX_DOUBLE_DAMPING if fix_double_damping else 0) | (
        _model.FIX_PS_ALPHA if fix_ps_alpha else 0
    )


def as_rows(
    func: str, name: str, value: Any, width: int, n: int | None = None
) -> tuple[NDArray[np.float64], bool]:
    """Return ``value`` as a C-contiguous float64 (N, width) copy and whether it was 1-D.

    Raises DimensionMismatch for other shapes (or a row count different from
    ``n``) and InvalidArgument for non-numeric or non-finite entries, naming the
    first offending row and column.
    """
    try:
        arr = np.array(value, dtype=np.float64, order="C", copy=True)
    except (TypeError, ValueError) as exc:
        raise InvalidArgument(
            f"{func}: {name} must be numeric, got {type(value).__name__}"
        ) from exc
    single = arr.ndim == 1
    if single:
        arr = arr.reshape(1, -1)
    if arr.ndim != 2 or arr.shape[1] != width:
        raise DimensionMismatch(
            f"{func}: {name} must have shape ({width},) or (N, {width}), got {np.shape(value)}"
        )
    if n is not None and arr.shape[0] != n:
        raise DimensionMismatch(f"{func}: {name} has {arr.shape[0]} rows but x has {n}")
    bad = ~np.isfinite(arr)
    if bad.any():
        i, j = np.argwhere(bad)[0]
        raise InvalidArgument(
            f"{func}: {name} must be finite, got {arr[i, j]} at row {i}, column {j}"
        )
    return arr, single


def check_hard_domain(func: str, x: NDArray[np.float64]) -> None:
    """Refuse states outside the reference simulator's own domain, as it does.

    alpha in (-2, 2) rad, vt in [200, 3000] ft/s, h in (-10000, 100000) ft.
    """
    checks = (
        (np.abs(x[:, 1]) < _kernels.HARD_ALPHA, "alpha", "in (-2, 2) rad"),
        (
            (x[:, 0] >= _kernels.HARD_VT_MIN) & (x[:, 0] <= _kernels.HARD_VT_MAX),
            "vt",
            "in [200, 3000] ft/s",
        ),
        (
            (x[:, 11] > _kernels.HARD_H_MIN) & (x[:, 11] < _kernels.HARD_H_MAX),
            "h",
            "in (-10000, 100000) ft",
        ),
    )
    for ok, name, expected in checks:
        if not ok.all():
            i = int(np.argmin(ok))
            col = _STATE_NAMES.index(name)
            raise InvalidArgument(
                f"{func}: x[{i}] has {name} = {x[i, col]}, outside the model's domain "
                f"(expected {name} {expected})"
            )


def positive_finite(func: str, name: str, value: object) -> float:
    """Return ``value`` as a float > 0, or raise InvalidArgument."""
    try:
        v = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError) as exc:
        raise InvalidArgument(
            f"{func}: {name} must be a number, got {value!r}"
        ) from exc
    if not np.isfinite(v) or v <= 0.0:
        raise InvalidArgument(f"{func}: {name} must be finite and > 0, got {value!r}")
    return v
