"""The F-16 model's validity limits as an admissibility predicate.

A state is admissible when it is finite and every margin of :func:`limit_margins`
is >= 0. The default bounds, and where each comes from:

================  ==========================  =============================================
margin            default bound               source
================  ==========================  =============================================
``alpha_min``     alpha >= -10 deg            Morelli's fit range [M] and the first alpha
                                              breakpoint of the TP 1538 tables [SL]
``alpha_max``     alpha <= 45 deg             same, last breakpoint; beyond it the model
                                              extrapolates (post-stall is not modelled)
``beta_abs``      abs(beta) <= 30 deg         Morelli's fit range and the tables' beta range
``vt_min``        vt >= 200 ft/s              the reference simulator refuses vt < 200
``vt_max``        vt <= 3000 ft/s             the reference simulator refuses vt > 3000
``alt_min``       h >= 0 ft                   the thrust tables start at 0 ft (the reference
                                              clamps negative altitudes); also the ground
``alt_max``       h <= 50000 ft               last altitude breakpoint of the thrust tables
``mach_max``      Mach <= 1.0                 last Mach breakpoint of the thrust tables
``qbar_max``      qbar <= 1200 lbf/ft^2       numerical: stability of the fixed-step RK4 at
                                              ``DT`` = 1/30 s (see below)
================  ==========================  =============================================

Why a dynamic-pressure limit: the LQR-controlled aircraft has a fast real pole
that grows with dynamic pressure. Measured from finite-difference Jacobians of the
closed loop at settled flight (straight, and in 65 deg turns, which change it by
< 1 %): 23 rad/s at 600 ft/s near sea level (426 lbf/ft^2), 30 rad/s at 807 ft/s
and 1000 ft (750), 55 rad/s at 1022, 69 rad/s at 1181 and 87 rad/s at Mach 0.99
near sea level (1428). RK4 is stable on the negative real axis only for
|lambda| dt <= 2.785; at dt = 1/30 s that is 83.6 rad/s, so near Mach 1 at low
altitude the default integrator becomes (slowly) oscillatory and its rollouts
stop being the model's trajectories. 1200 lbf/ft^2 keeps |lambda| dt below about
2.35 at dt = 1/30 s (15 % margin) and leaves the whole table envelope below
about 1005 ft/s at sea level. ``test_f16_stability.py`` re-measures both sides.
For dt = 1/60 s the numerical bound doubles and ``qbar_max`` may be
raised to 2400 (the Mach limit then binds first).

The reference's own hard refusals (alpha in (-2, 2) rad, vt in [200, 3000] ft/s,
h in (-10000, 100000) ft) are enforced separately by the derivative and the
integrators, which stop there; every state they accept but these limits reject is
one where the model extrapolates.

Margins are in the natural unit of each quantity: rad for the angles, ft/s, ft,
Mach and lbf/ft^2. A non-finite state gets -inf in every margin (never NaN) and is never
admissible.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from bbverify.aircraft.f16 import _constants as k
from bbverify.aircraft.f16 import _kernels
from bbverify.errors import DimensionMismatch, InvalidArgument

__all__ = [
    "DEFAULT_LIMITS",
    "LIMIT_NAMES",
    "ModelLimits",
    "admissible",
    "limit_margins",
]

LIMIT_NAMES: tuple[str, ...] = (
    "alpha_min", "alpha_max", "beta_abs", "vt_min", "vt_max", "alt_min", "alt_max", "mach_max",
    "qbar_max",
)  # fmt: skip


@dataclass(frozen=True)
class ModelLimits:
    """Bounds of the admissible region (see the module docstring for sources).

    Attributes
    ----------
    alpha_min, alpha_max, beta_abs_max : float
        rad.
    vt_min, vt_max : float
        ft/s.
    alt_min, alt_max : float
        ft.
    mach_max : float
        Mach number.
    qbar_max : float
        Dynamic pressure, lbf/ft^2 (a numerical limit of the fixed-step RK4).
    """

    alpha_min: float = math.radians(k.TABLE_ALPHA_DEG[0])
    alpha_max: float = math.radians(k.TABLE_ALPHA_DEG[1])
    beta_abs_max: float = math.radians(k.TABLE_BETA_DEG[1])
    vt_min: float = _kernels.HARD_VT_MIN
    vt_max: float = _kernels.HARD_VT_MAX
    alt_min: float = k.TABLE_ALT_FT[0]
    alt_max: float = k.TABLE_ALT_FT[1]
    mach_max: float = k.TABLE_MACH[1]
    qbar_max: float = 1200.0

    def __post_init__(self) -> None:
        """Reject non-finite bounds and empty ranges."""
        vals = self.as_array()
        if not np.isfinite(vals).all():
            raise InvalidArgument(
                f"ModelLimits: bounds must be finite, got {vals.tolist()}"
            )
        for lo, hi in (
            ("alpha_min", "alpha_max"),
            ("vt_min", "vt_max"),
            ("alt_min", "alt_max"),
        ):
            if getattr(self, lo) > getattr(self, hi):
                raise InvalidArgument(
                    f"ModelLimits: {lo} = {getattr(self, lo)} exceeds {hi} = {getattr(self, hi)}"
                )
        if self.beta_abs_max < 0 or self.mach_max < 0 or self.qbar_max < 0:
            raise InvalidArgument(
                "ModelLimits: beta_abs_max, mach_max and qbar_max must be >= 0"
            )

    def as_array(self) -> NDArray[np.float64]:
        """Bounds in kernel order [alpha_min, alpha_max, beta_abs_max, vt_min, vt_max, alt_min, alt_max, mach_max, qbar_max]."""
        return np.array(
            [self.alpha_min, self.alpha_max, self.beta_abs_max, self.vt_min, self.vt_max,
             self.alt_min, self.alt_max, self.mach_max, self.qbar_max]
        )  # fmt: skip


DEFAULT_LIMITS = ModelLimits()


def _rows(func: str, x: ArrayLike) -> tuple[NDArray[np.float64], bool]:
    arr = np.array(x, dtype=np.float64, order="C", copy=True)
    single = arr.ndim == 1
    if single:
        arr = arr.reshape(1, -1)
    if arr.ndim != 2 or arr.shape[1] != k.NUM_STATES:
        raise DimensionMismatch(
            f"{func}: x must have shape (16,) or (N, 16), got {np.shape(x)}"
        )
    return arr, single


def limit_margins(
    x: ArrayLike, limits: ModelLimits = DEFAULT_LIMITS
) -> NDArray[np.float64]:
    """Signed distance of each state to each model limit (>= 0 inside).

    Parameters
    ----------
    x : array_like, (N, 16) or (16,)
        Fleet state. Non-finite entries are allowed here: they are what this
        function flags.
    limits : ModelLimits
        The bounds (default: ``DEFAULT_LIMITS``).

    Returns
    -------
    (N, 9) or (9,) float64
        Columns in ``LIMIT_NAMES`` order. A row whose state is not finite is all
        -inf.

    Raises
    ------
    DimensionMismatch
        x is not (16,) or (N, 16).
    """
    xs, single = _rows("limit_margins", x)
    bounds = limits.as_array()
    out = np.empty((xs.shape[0], len(LIMIT_NAMES)))
    for i in range(xs.shape[0]):
        _kernels.margins_row(xs[i], bounds, out[i])
    return out[0] if single else out


def admissible(x: ArrayLike, limits: ModelLimits = DEFAULT_LIMITS) -> NDArray[np.bool_]:
    """Whether each state is finite and inside every model limit.

    Parameters
    ----------
    x : array_like, (N, 16) or (16,)
        Fleet state.
    limits : ModelLimits
        The bounds (default: ``DEFAULT_LIMITS``).

    Returns
    -------
    (N,) bool, or a numpy bool scalar for a single state.

    Raises
    ------
    DimensionMismatch
        x is not (16,) or (N, 16).

    Examples
    --------
    >>> from bbverify.aircraft.f16 import admissible, initial_state
    >>> bool(admissible(initial_state(807.0, 1000.0, 0.0, 0.0, 0.0)))
    True
    """
    m = limit_margins(x, limits)
    ok: NDArray[np.bool_] = np.all(m >= 0.0, axis=-1)
    return ok
