"""Trusted outer-loop autopilots: pure functions of the state, one mode code per aircraft.

A fleet with mixed modes is two arrays: ``modes`` (N,) int64 and ``params``
(N, NUM_PARAMS) float64 (unused trailing entries are ignored; fill them with 0).
:func:`autopilot` maps (x, modes, params) to the outer-loop command ``u_ref``
(N, 4) = [Nz_ref, ps_ref, Ny_r_ref, throttle delta]; it has no memory, so the
same function serves the plant, the decision module's rollouts and the tests.

Modes and their parameter rows
------------------------------
``STRAIGHT_LEVEL`` = 0, params ``[h_set, v_set, 0, 0]``
    Wings level, hold altitude and speed: ``BANK_HOLD`` with phi_cmd = 0.
``BANK_HOLD`` = 1, params ``[phi_cmd, h_set, v_set, 0]``
    The F-16 reference's ACAS Xu turn autopilot (AeroBench ``acasxu`` branch):
    ps_ref = 0.75 (phi_cmd - phi) - 0.5 p with phi_cmd clipped to +-65 deg;
    Nz_ref = 0.005 (h_set - h) - 0.02 hdot + (1/cos(phi) - 1), kept >= 0 when
    above h_set and banked 15 deg or more, then clipped to [-1, 4]
    (hdot = vt sin(gamma) from the path angle); throttle = 0.25 (v_set - vt)
    clipped to [0, 1]; Ny_r_ref = 0. The advisories fly bank set points
    ``ADVISORY_BANK_DEG`` = [0, -34, +34, -54, +54] deg (COC, WL, WR, SL, SR);
    see :func:`advisory_params`.
``CIRCLE`` = 2, params ``[phi_cmd, h_set, v_set, 0]``
    A steady circle: the same law as ``BANK_HOLD`` with a constant bank, positive
    = clockwise seen from above (right turn), negative = counterclockwise. The
    ideal level-turn radius is v^2 / (g tan|phi|) (:func:`turn_radius`): at
    807 ft/s, 30 013 ft for 34 deg and 14 708 ft for 54 deg. The model flies a
    slightly wider circle: measured at 807 ft/s and 1000 ft after the roll-in
    transient, the bank settles at phi_cmd (+0.1 deg) but the turn rate is
    3.04 deg/s instead of the ideal 3.14 deg/s, giving a radius of about
    15 200 ft for 54 deg and 31 070 ft for 34 deg (3.3 % and 3.5 % above ideal;
    ``test_circle_radius`` re-measures the 54 deg case).
``WAYPOINT`` = 3, params ``[E, N, h_set, v_set]``
    PD heading loop toward the point (east E, north N): phi_cmd = 5 psi_err -
    0.5 r clipped to +-65 deg, then the ``BANK_HOLD`` law. These are the gains of
    the reference's non-equipped aircraft and of its waypoint example.
``REF_SL`` = 4, params ``[h_set, v_set, 0, 0]``
    The reference's straight-and-level example autopilot: Nz_ref = 0.01 (h_set -
    h) - 15 (theta - alpha) clipped to [-1, 6], throttle = -0.5 (vt - v_set)
    (not clipped), ps_ref = Ny_r_ref = 0.
``REF_LEVEL`` = 5, params ``[h_set, v_set, 0, 0]``
    The reference waypoint autopilot's final "Done" mode: wings level with
    Nz_ref = 0.005 (h_set - h) - 0.02 hdot (no turn term) clipped to [-1, 4] and
    the ``BANK_HOLD`` roll and throttle laws.
``CONSTANT`` = 6, params ``[Nz_ref, ps_ref, Ny_r_ref, throttle]``
    A fixed command (the reference's ``trim`` run holds u_ref = 0).
"""

from __future__ import annotations

import math
from enum import IntEnum

import numpy as np
from numpy.typing import ArrayLike, NDArray

from bbverify.aircraft.f16 import _constants as k
from bbverify.aircraft.f16 import _kernels
from bbverify.aircraft.f16._validate import as_rows
from bbverify.errors import DimensionMismatch, InvalidArgument

__all__ = [
    "ADVISORY_BANK_DEG",
    "BANK_HOLD",
    "CIRCLE",
    "CONSTANT",
    "NUM_PARAMS",
    "REF_LEVEL",
    "REF_SL",
    "STRAIGHT_LEVEL",
    "WAYPOINT",
    "Mode",
    "advisory_params",
    "autopilot",
    "bank_for_radius",
    "check_modes_params",
    "turn_radius",
]


class Mode(IntEnum):
    """Autopilot mode codes (see the module docstring for each parameter row)."""

    STRAIGHT_LEVEL = _kernels.MODE_STRAIGHT_LEVEL
    BANK_HOLD = _kernels.MODE_BANK_HOLD
    CIRCLE = _kernels.MODE_CIRCLE
    WAYPOINT = _kernels.MODE_WAYPOINT
    REF_SL = _kernels.MODE_REF_SL
    REF_LEVEL = _kernels.MODE_REF_LEVEL
    CONSTANT = _kernels.MODE_CONSTANT


STRAIGHT_LEVEL = int(Mode.STRAIGHT_LEVEL)
BANK_HOLD = int(Mode.BANK_HOLD)
CIRCLE = int(Mode.CIRCLE)
WAYPOINT = int(Mode.WAYPOINT)
REF_SL = int(Mode.REF_SL)
REF_LEVEL = int(Mode.REF_LEVEL)
CONSTANT = int(Mode.CONSTANT)
NUM_PARAMS = _kernels.NUM_PARAMS

#: Bank set point (deg) of each ACAS Xu advisory: COC, WL, WR, SL, SR (reference).
ADVISORY_BANK_DEG: tuple[float, ...] = (0.0, -34.0, 34.0, -54.0, 54.0)


def check_modes_params(
    func: str, modes: ArrayLike, params: ArrayLike, n: int
) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
    """Validate a fleet's (modes (n,), params (n, NUM_PARAMS)) and return contiguous copies.

    Raises
    ------
    DimensionMismatch
        Wrong shapes.
    InvalidArgument
        A mode that is not an integer code in ``Mode``, or non-finite parameters.
    """
    m = np.asarray(modes)
    if m.ndim == 0:
        m = np.full(n, m)
    if m.shape != (n,):
        raise DimensionMismatch(f"{func}: modes must have shape ({n},), got {m.shape}")
    if not np.issubdtype(m.dtype, np.integer):
        raise InvalidArgument(
            f"{func}: modes must be integer codes, got dtype {m.dtype}"
        )
    m = np.ascontiguousarray(m, dtype=np.int64)
    bad = (m < 0) | (m >= _kernels.NUM_MODES)
    if bad.any():
        i = int(np.argmax(bad))
        raise InvalidArgument(
            f"{func}: modes[{i}] = {int(m[i])} is not a mode code "
            f"(expected one of {[int(v) for v in Mode]})"
        )
    p = np.asarray(params, dtype=np.float64)
    if p.ndim == 1 and n == 1:
        p = p.reshape(1, -1)
    if p.ndim != 2 or p.shape[0] != n or p.shape[1] != NUM_PARAMS:
        raise DimensionMismatch(
            f"{func}: params must have shape ({n}, {NUM_PARAMS}), got {np.shape(params)}"
        )
    p, _ = as_rows(func, "params", p, NUM_PARAMS)
    return m, p


def autopilot(x: ArrayLike, modes: ArrayLike, params: ArrayLike) -> NDArray[np.float64]:
    """Outer-loop commands of a fleet, a pure function of the state.

    Parameters
    ----------
    x : array_like, (N, 16) or (16,)
        Fleet state (column order in ``bbverify.aircraft.f16``).
    modes : array_like of int, (N,) or scalar
        Mode code per aircraft (``Mode``).
    params : array_like, (N, NUM_PARAMS)
        Parameter row per aircraft (see the module docstring).

    Returns
    -------
    (N, 4) or (4,) float64
        u_ref = [Nz_ref, ps_ref, Ny_r_ref, throttle delta].

    Raises
    ------
    DimensionMismatch, InvalidArgument
        Wrong shapes, unknown modes, non-finite entries.

    Examples
    --------
    >>> import numpy as np
    >>> from bbverify.aircraft.f16 import autopilot, initial_state, BANK_HOLD
    >>> x = initial_state(807.0, 1000.0, 0.0, 0.0, 0.0)
    >>> u = autopilot(x, BANK_HOLD, [np.radians(34.0), 1000.0, 807.0, 0.0])
    >>> bool(u[1] > 0)  # rolls right toward +34 deg
    True
    """
    xs, single = as_rows("autopilot", "x", x, k.NUM_STATES)
    m, p = check_modes_params("autopilot", modes, params, xs.shape[0])
    u = np.empty((xs.shape[0], 4))
    _kernels.autopilot_batch(xs, m, p, u)
    if not np.isfinite(u).all():
        i = int(np.argwhere(~np.isfinite(u))[0, 0])
        raise InvalidArgument(
            f"autopilot: the command for x[{i}] is not finite (state {xs[i].tolist()})"
        )
    return u[0] if single else u


def advisory_params(
    advisory: ArrayLike, h_set: float, v_set: float
) -> NDArray[np.float64]:
    """BANK_HOLD parameter rows flying ACAS Xu advisories (0 COC .. 4 SR).

    Parameters
    ----------
    advisory : int or array_like of int, (N,)
        Advisory codes: 0 clear-of-conflict, 1 weak-left, 2 weak-right,
        3 strong-left, 4 strong-right.
    h_set, v_set : float
        Altitude (ft) and speed (ft/s) to hold.

    Returns
    -------
    (N, NUM_PARAMS) float64
        Rows [phi_cmd (rad), h_set, v_set, 0] with phi_cmd from ``ADVISORY_BANK_DEG``.

    Raises
    ------
    InvalidArgument
        An advisory code outside 0..4 or non-finite set points.
    """
    a = np.atleast_1d(np.asarray(advisory))
    if (
        not np.issubdtype(a.dtype, np.integer)
        or a.ndim != 1
        or ((a < 0) | (a > 4)).any()
    ):
        raise InvalidArgument(
            f"advisory_params: advisory must be integer codes in 0..4, got {advisory!r}"
        )
    if not (math.isfinite(h_set) and math.isfinite(v_set)):
        raise InvalidArgument(
            f"advisory_params: h_set and v_set must be finite, got {h_set}, {v_set}"
        )
    out = np.zeros((a.shape[0], NUM_PARAMS))
    out[:, 0] = np.radians(np.asarray(ADVISORY_BANK_DEG)[a])
    out[:, 1] = h_set
    out[:, 2] = v_set
    return out


def turn_radius(v: float, phi: float) -> float:
    """Ideal level coordinated-turn radius v^2 / (g tan|phi|) in ft (inf for phi = 0).

    Parameters
    ----------
    v : float
        Speed, ft/s.
    phi : float
        Bank angle, rad, |phi| < pi/2.

    Returns
    -------
    float
        The radius, ft, with g = 32.17 ft/s^2 (the model's value).

    Raises
    ------
    InvalidArgument
        Non-finite input, v <= 0 or |phi| >= pi/2.
    """
    if (
        not (math.isfinite(v) and math.isfinite(phi))
        or v <= 0.0
        or abs(phi) >= math.pi / 2
    ):
        raise InvalidArgument(
            f"turn_radius: need v > 0 and |phi| < pi/2, got v={v}, phi={phi}"
        )
    t = math.tan(abs(phi))
    return math.inf if t == 0.0 else v * v / (k.G0 * t)


def bank_for_radius(v: float, radius: float) -> float:
    """Bank angle magnitude (rad) of an ideal level turn of the given radius at speed v.

    Parameters
    ----------
    v : float
        Speed, ft/s.
    radius : float
        Turn radius, ft (> 0).

    Returns
    -------
    float
        atan(v^2 / (g radius)), rad; give it a sign for the direction (CIRCLE).

    Raises
    ------
    InvalidArgument
        Non-finite or non-positive input.
    """
    if not (math.isfinite(v) and math.isfinite(radius)) or v <= 0.0 or radius <= 0.0:
        raise InvalidArgument(
            f"bank_for_radius: need v > 0 and radius > 0, got v={v}, radius={radius}"
        )
    return math.atan(v * v / (k.G0 * radius))
