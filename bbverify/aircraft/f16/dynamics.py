"""Closed-loop F-16 derivative for a fleet, and reference-style initial states.

Array conventions (repeated in every docstring): a fleet state is ``x`` (N, 16),
one row per aircraft in the order VT, ALPHA, BETA, PHI, THETA, PSI, P, Q, R, PN,
PE, H, POW, INT_NZ, INT_PS, INT_NY_R; a fleet command is ``u_ref`` (N, 4) =
[Nz_ref (g, 0 = level 1 g flight), ps_ref (rad/s), Ny_r_ref, throttle delta]. A
single aircraft may be passed as (16,) / (4,), and then results are 1-D too.

What the model is, its sources and its reproduced quirks are documented in
``bbverify.aircraft.f16`` and ``bbverify.aircraft.f16._model``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from bbverify.aircraft.f16 import _constants as k
from bbverify.aircraft.f16 import _kernels, _model
from bbverify.aircraft.f16._validate import (
    as_rows,
    check_hard_domain,
    flags_code,
    model_code,
)
from bbverify.aircraft.f16.limits import DEFAULT_LIMITS, LIMIT_NAMES, limit_margins
from bbverify.errors import DimensionMismatch, InvalidArgument

__all__ = [
    "DerivativeOutputs",
    "derivative",
    "derivative_outputs",
    "initial_state",
    "plant_derivative",
]


@dataclass(frozen=True)
class DerivativeOutputs:
    """Everything the closed-loop derivative computes, for validation and logging.

    Attributes
    ----------
    xd : (N, 16) float64
        The time derivative of the state.
    nz, ps, ny_r : (N,) float64
        The measured outputs feeding the integrators: normal load factor at the
        pilot station (g, 0 = 1 g), stability roll rate (rad/s) and Ny + r.
    u_out : (N, 7) float64
        throttle (0..1 after clipping), elevator, aileron, rudder (rad), then
        Nz_ref, ps_ref, Ny_r_ref copied from u_ref (the reference's layout).
    extrapolated : (N,) bool
        True where the state lies outside the model's data: alpha outside
        [-10, 45] deg, |beta| > 30 deg, altitude outside [0, 50000] ft or Mach > 1
        (table breakpoints and Morelli's fit range). The value is still computed,
        extrapolating linearly exactly as the reference does; this flag is how a
        caller learns that it should not be trusted.
    """

    xd: NDArray[np.float64]
    nz: NDArray[np.float64]
    ps: NDArray[np.float64]
    ny_r: NDArray[np.float64]
    u_out: NDArray[np.float64]
    extrapolated: NDArray[np.bool_]


_TABLE_COLUMNS = [LIMIT_NAMES.index(name) for name in
                  ("alpha_min", "alpha_max", "beta_abs", "alt_min", "alt_max", "mach_max")]  # fmt: skip


def _extrapolated(x: NDArray[np.float64]) -> NDArray[np.bool_]:
    # The default limits on alpha, beta, altitude and Mach are the tables' ranges.
    margins = np.atleast_2d(limit_margins(x, DEFAULT_LIMITS))[:, _TABLE_COLUMNS]
    return np.asarray((margins < 0.0).any(axis=1), dtype=np.bool_)


def _evaluate(
    func: str,
    x: ArrayLike,
    u_ref: ArrayLike,
    model: str,
    fix_double_damping: bool,
    fix_ps_alpha: bool,
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], bool]:
    code = model_code(func, model)
    xs, single = as_rows(func, "x", x, k.NUM_STATES)
    us, single_u = as_rows(func, "u_ref", u_ref, k.NUM_INPUTS, n=None)
    if us.shape[0] != xs.shape[0]:
        if single_u and xs.shape[0] > 1:
            us = np.ascontiguousarray(np.broadcast_to(us, (xs.shape[0], k.NUM_INPUTS)))
        else:
            raise DimensionMismatch(
                f"{func}: u_ref has {us.shape[0]} rows but x has {xs.shape[0]}"
            )
    check_hard_domain(func, xs)
    xd = np.empty_like(xs)
    ext = np.empty((xs.shape[0], 10))
    _kernels.derivative_batch(
        xs, us, code, flags_code(fix_double_damping, fix_ps_alpha), xd, ext
    )
    if not np.isfinite(xd).all():  # pragma: no cover - guarded by the domain check
        i = int(np.argwhere(~np.isfinite(xd))[0, 0])
        raise InvalidArgument(f"{func}: the derivative at x[{i}] is not finite")
    return xs, xd, ext, single


def derivative(
    x: ArrayLike,
    u_ref: ArrayLike,
    model: str = "morelli",
    *,
    fix_double_damping: bool = False,
    fix_ps_alpha: bool = False,
) -> NDArray[np.float64]:
    """Time derivative of LQR-controlled F-16s under outer-loop commands.

    Parameters
    ----------
    x : array_like, (N, 16) or (16,)
        Fleet state (see the module docstring for the column order).
    u_ref : array_like, (N, 4) or (4,)
        Outer-loop commands [Nz_ref, ps_ref, Ny_r_ref, throttle delta]. A single
        (4,) command is applied to every aircraft.
    model : {"morelli", "stevens"}
        Aerodynamic model: Morelli's polynomials (the reference's default) or the
        Stevens & Lewis / NASA TP 1538 tables.
    fix_double_damping : bool, default False
        Count rate damping once under Morelli (the reference counts it twice).
    fix_ps_alpha : bool, default False
        Measure the stability roll rate with alpha itself instead of alpha's
        deviation from trim (the reference's integrator term).

    Returns
    -------
    (N, 16) or (16,) float64
        dx/dt: the 13 plant rates and the 3 integrator rates.

    Raises
    ------
    DimensionMismatch
        Wrong shapes.
    InvalidArgument
        Non-finite entries, an unknown model, or a state outside the reference's
        own domain (alpha in (-2, 2) rad, vt in [200, 3000] ft/s, h in
        (-10000, 100000) ft), which the reference also refuses.

    Notes
    -----
    Inside that domain but outside the aerodynamic and engine data (alpha outside
    [-10, 45] deg, ...), the tables extrapolate linearly as in the reference; use
    :func:`derivative_outputs` (its ``extrapolated`` flag) or
    :func:`bbverify.aircraft.f16.admissible` to detect it.

    Examples
    --------
    >>> import numpy as np
    >>> from bbverify.aircraft.f16 import derivative, initial_state, ALPHA
    >>> xd = derivative(initial_state(502.0, 1000.0, 0.0, 0.0, 0.0), np.zeros(4))
    >>> xd.shape, bool(xd[ALPHA] < 0)
    ((16,), True)
    """
    _xs, xd, _ext, single = _evaluate(
        "derivative", x, u_ref, model, fix_double_damping, fix_ps_alpha
    )
    return xd[0] if single else xd


def derivative_outputs(
    x: ArrayLike,
    u_ref: ArrayLike,
    model: str = "morelli",
    *,
    fix_double_damping: bool = False,
    fix_ps_alpha: bool = False,
) -> DerivativeOutputs:
    """Like :func:`derivative`, returning also Nz, ps, Ny_r, u_out and an extrapolation flag.

    Parameters and errors are those of :func:`derivative`. The result always has a
    leading fleet axis (N = 1 for a single aircraft).

    Returns
    -------
    DerivativeOutputs
        Frozen record with ``xd`` (N, 16), ``nz``, ``ps``, ``ny_r`` (N,),
        ``u_out`` (N, 7) and ``extrapolated`` (N,) bool.
    """
    xs, xd, ext, _single = _evaluate(
        "derivative_outputs", x, u_ref, model, fix_double_damping, fix_ps_alpha
    )
    arrays = (
        xd,
        ext[:, 0].copy(),
        ext[:, 1].copy(),
        ext[:, 2].copy(),
        ext[:, 3:].copy(),
        _extrapolated(xs),
    )
    for a in arrays:
        a.setflags(write=False)
    return DerivativeOutputs(*arrays)


def plant_derivative(
    x: ArrayLike,
    u_deg: ArrayLike,
    model: str = "morelli",
    *,
    fix_double_damping: bool = False,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Open-loop 13-state plant derivative at given surface commands.

    Parameters
    ----------
    x : array_like, (N, 13) or (N, 16)
        Plant states (integrator columns, if present, are ignored).
    u_deg : array_like, (N, 4)
        throttle (0..1), elevator, aileron, rudder in degrees, used as given
        (no saturation).
    model : {"morelli", "stevens"}
    fix_double_damping : bool, default False
        See :func:`derivative`.

    Returns
    -------
    xd : (N, 13) float64
    nz_ny_az_ay : (N, 4) float64
        Nz, Ny (g) and az, ay (ft/s^2) at the pilot station, as the reference's
        plant returns them.

    Raises
    ------
    DimensionMismatch, InvalidArgument
        As for :func:`derivative`.
    """
    func = "plant_derivative"
    code = model_code(func, model)
    arr = np.asarray(x, dtype=np.float64)
    width = arr.shape[-1] if arr.ndim >= 1 else 0
    if width not in (k.NUM_PLANT_STATES, k.NUM_STATES):
        raise DimensionMismatch(
            f"{func}: x must have 13 or 16 columns, got shape {arr.shape}"
        )
    xs, _ = as_rows(func, "x", arr, width)
    full = np.zeros((xs.shape[0], k.NUM_STATES))
    full[:, :width] = xs
    us, _ = as_rows(func, "u_deg", u_deg, 4, n=xs.shape[0])
    check_hard_domain(func, full)
    xd = np.empty((xs.shape[0], k.NUM_STATES))
    out = np.empty((xs.shape[0], 4))
    coef = np.empty(6)
    damp = np.empty(9)
    flags = flags_code(fix_double_damping, False)
    for i in range(xs.shape[0]):
        out[i] = _model.plant_derivative(full[i], us[i], code, flags, xd[i], coef, damp)
    return xd[:, :13], out


def initial_state(
    vt: float, h: float, psi: float, pn: float, pe: float
) -> NDArray[np.float64]:
    """A reference-style initial state: the trim point with speed, heading, position and altitude replaced.

    Parameters
    ----------
    vt : float
        True airspeed, ft/s.
    h : float
        Altitude, ft.
    psi : float
        Heading, rad (0 = north, positive toward east).
    pn, pe : float
        North and east position, ft.

    Returns
    -------
    (16,) float64
        ``XEQUIL`` (alpha, theta, power of the 502 ft/s trim) with those entries
        replaced and the three integrators at 0, as the reference scenarios build
        their aircraft. At any other speed than 502 ft/s this is not a trim, so a
        short transient follows.

    Raises
    ------
    InvalidArgument
        A non-finite argument.
    """
    vals = np.array([vt, h, psi, pn, pe], dtype=np.float64)
    if not np.isfinite(vals).all():
        raise InvalidArgument(
            f"initial_state: arguments must be finite, got {vals.tolist()}"
        )
    x = np.zeros(k.NUM_STATES)
    x[: k.NUM_PLANT_STATES] = k.XEQUIL
    x[k.VT], x[k.H], x[k.PSI], x[k.PN], x[k.PE] = vals
    return x
