"""THM-ASL at run time: is a settled STRAIGHT-mode F-16 inside the proved invariant set?

``proofs/THM-ASL.md`` proves, for the default model (Morelli aerodynamics,
reference quirks kept) under the STRAIGHT autopilot at the stored set points,
that the set S = {x : (z - zhat)^T P (z - zhat) <= rho} of reduced states z
(13 states, PSI/PN/PE excluded; z scaled by the stored powers of two) is forward
invariant for the ODE, that the closed loop contracts on S at rate c, and that
from any state of S the ground track stays forever within
``track_a * sqrt(V) + track_b`` of the heading of that state, the horizontal
ground speed in ``[speed_lo, speed_hi]`` and the altitude in ``[alt_lo, alt_hi]``.
The proof data is ``asl_proof.json`` (package data), re-checked without a solver
by ``tests/asl/test_thm_asl_recheck.py``.

This module only reads that data and evaluates V with an explicit rounding
allowance; it imports numpy and the standard library only.
"""

from __future__ import annotations

import functools
import json
import math
from dataclasses import dataclass
from importlib import resources
from typing import Any

import numpy as np
from numpy.typing import NDArray

from bbverify.errors import MalformedCertificate

__all__ = ["ProvedCone", "StraightLevelInvariant", "load_invariant", "proved_invariant"]

FloatArray = NDArray[np.float64]

#: Indices of the 13 reduced states in the 16-state layout (PSI, PN, PE left out).
REDUCED_INDICES: tuple[int, ...] = (0, 1, 2, 3, 4, 6, 7, 8, 11, 12, 13, 14, 15)
_N = 13
_PSI = 5
#: Relative allowance on the float value of V: covers the rounding of x - xhat
#: (2u + u^2 relative on each product z_i z_j) and of the 169 products and
#: their sum (gamma_171 = 171 u / (1 - 171 u)), both times sum |P_ij||z_i||z_j|;
#: 200 u / (1 - 200 u) > 2u + u^2 + gamma_171, and 1e-13 > that.
_V_REL_ALLOWANCE = 1e-13
#: Absolute allowance for underflow (169 products, each off by < 2^-1074 twice).
_V_ABS_ALLOWANCE = 1e-300


@dataclass(frozen=True)
class ProvedCone:
    """What holds for every t >= the settled time, forever (THM-ASL).

    Attributes
    ----------
    track_center : float
        rad, the heading psi of the covered state; the ground-track angle of the
        horizontal ground velocity stays within ``track_halfwidth`` of it.
    track_halfwidth : float
        rad.
    speed_lo, speed_hi : float
        Horizontal ground speed bounds, ft/s.
    alt_lo, alt_hi : float
        Altitude bounds, ft.
    """

    track_center: float
    track_halfwidth: float
    speed_lo: float
    speed_hi: float
    alt_lo: float
    alt_hi: float


@dataclass(frozen=True)
class StraightLevelInvariant:
    """The proved invariant set S of THM-ASL for one set point and model.

    Attributes
    ----------
    h_cmd, v_cmd : float
        Altitude (ft) and speed (ft/s) set points of the STRAIGHT autopilot.
    model, flags : int
        Model code and flag bits the proof holds for (``_model.MODEL_MORELLI``, 0).
    xhat : (13,) float64
        Centre of S (reduced states).
    scale : (13,) float64
        Powers of two: z = (x_reduced - xhat) / scale.
    p_matrix : (13, 13) float64
        The metric P (scaled coordinates), symmetric positive definite.
    rho : float
        S = {V <= rho}, V = z^T P z.
    rate : float
        Contraction rate c (1/s).
    track_a, track_b : float
        Track-cone constants: halfwidth = track_a sqrt(V) + track_b.
    speed_lo, speed_hi, alt_lo, alt_hi : float
        Forever bounds on S (ft/s, ft).
    """

    h_cmd: float
    v_cmd: float
    model: int
    flags: int
    xhat: FloatArray
    scale: FloatArray
    p_matrix: FloatArray
    rho: float
    rate: float
    track_a: float
    track_b: float
    speed_lo: float
    speed_hi: float
    alt_lo: float
    alt_hi: float

    def lyapunov_upper(self, x16: FloatArray) -> float:
        """Upper bound on V(x) (exact real value) for a finite 16-state x; inf if not finite.

        Notes
        -----
        V is evaluated in float and enlarged by ``1e-13 sum |P_ij||z_i||z_j| + 1e-300``,
        which bounds every rounding of the evaluation (see ``_V_REL_ALLOWANCE``).
        """
        x = np.asarray(x16, dtype=np.float64)
        if x.shape != (16,) or not bool(np.all(np.isfinite(x))):
            return math.inf
        z = (x[list(REDUCED_INDICES)] - self.xhat) / self.scale
        outer = np.outer(z, z)
        v = float(np.sum(self.p_matrix * outer))
        w = float(np.sum(np.abs(self.p_matrix) * np.abs(outer)))
        if not (math.isfinite(v) and math.isfinite(w)):
            return math.inf
        return v + _V_REL_ALLOWANCE * w + _V_ABS_ALLOWANCE

    def covers(self, x16: FloatArray) -> ProvedCone | None:
        """The forever cone of a state in S, or None (not in S, wrong shape, NaN/inf).

        The cone holds for the aircraft flying STRAIGHT at (``h_cmd``, ``v_cmd``)
        from this state on, with the model and flags of the proof (the caller
        checks that; :func:`proved_invariant` only hands out matching invariants).

        Parameters
        ----------
        x16 : (16,) float64
            One aircraft's full state (the heading is read from PSI).

        Returns
        -------
        ProvedCone or None
        """
        x = np.asarray(x16, dtype=np.float64)
        if x.shape != (16,) or not bool(np.all(np.isfinite(x))):
            return None
        v = self.lyapunov_upper(x)
        if not v <= self.rho:
            return None
        half = math.nextafter(self.track_a * math.sqrt(v), math.inf)
        half = math.nextafter(half + self.track_b, math.inf)
        return ProvedCone(
            track_center=float(x[_PSI]),
            track_halfwidth=half,
            speed_lo=self.speed_lo,
            speed_hi=self.speed_hi,
            alt_lo=self.alt_lo,
            alt_hi=self.alt_hi,
        )


def _num(d: dict[str, Any], key: str, where: str = "asl proof") -> float:
    if key not in d:
        raise MalformedCertificate(f"{where}: missing field {key!r}")
    v = d[key]
    if (
        isinstance(v, bool)
        or not isinstance(v, int | float)
        or not math.isfinite(float(v))
    ):
        raise MalformedCertificate(f"{where}: {key} must be a finite number, got {v!r}")
    return float(v)


def _array(d: dict[str, Any], key: str, shape: tuple[int, ...]) -> FloatArray:
    if key not in d:
        raise MalformedCertificate(f"asl proof: missing field {key!r}")
    try:
        a = np.array(d[key], dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise MalformedCertificate(f"asl proof: {key} is not numeric ({exc})") from None
    if a.shape != shape:
        raise MalformedCertificate(
            f"asl proof: {key} has shape {a.shape}, expected {shape}"
        )
    if not bool(np.all(np.isfinite(a))):
        raise MalformedCertificate(f"asl proof: {key} has non-finite entries")
    a.setflags(write=False)
    return a


def load_invariant(data: dict[str, Any]) -> StraightLevelInvariant:
    """Validate parsed proof data and build the invariant (the check of the data is separate).

    Raises
    ------
    MalformedCertificate
        A field is missing, not finite, of the wrong shape, or inconsistent.
    """
    if not isinstance(data, dict):
        raise MalformedCertificate("asl proof: expected a JSON object")
    if data.get("theorem") != "THM-ASL":
        raise MalformedCertificate(
            f"asl proof: theorem must be 'THM-ASL', got {data.get('theorem')!r}"
        )
    if tuple(data.get("state_indices", ())) != REDUCED_INDICES:
        raise MalformedCertificate(
            "asl proof: state_indices differ from the reduced layout"
        )
    model, flags = data.get("model"), data.get("flags")
    if not (isinstance(model, int) and isinstance(flags, int)) or isinstance(
        model, bool
    ):
        raise MalformedCertificate("asl proof: model and flags must be integers")
    scale = _array(data, "scale", (_N,))
    if not bool(np.all(scale > 0.0)) or not bool(np.all(np.frexp(scale)[0] == 0.5)):
        raise MalformedCertificate(
            "asl proof: scale entries must be positive powers of two"
        )
    p = _array(data, "P", (_N, _N))
    if not np.array_equal(p, p.T):
        raise MalformedCertificate("asl proof: P is not symmetric")
    claims = data.get("claims")
    if not isinstance(claims, dict):
        raise MalformedCertificate("asl proof: missing claims")
    rho, c = _num(data, "rho"), _num(data, "c")
    if not (rho > 0.0 and c > 0.0):
        raise MalformedCertificate("asl proof: rho and c must be positive")
    vals = {key: _num(claims, key, "asl proof claims") for key in
            ("track_a", "track_b", "speed_lo", "speed_hi", "alt_lo", "alt_hi")}  # fmt: skip
    if not (vals["track_a"] >= 0.0 and vals["track_b"] >= 0.0):
        raise MalformedCertificate("asl proof: track constants must be >= 0")
    if not (vals["speed_lo"] <= vals["speed_hi"] and vals["alt_lo"] <= vals["alt_hi"]):
        raise MalformedCertificate("asl proof: speed / altitude bounds have lo > hi")
    return StraightLevelInvariant(
        h_cmd=_num(data, "h_cmd"), v_cmd=_num(data, "v_cmd"), model=model, flags=flags,
        xhat=_array(data, "xhat", (_N,)), scale=scale, p_matrix=p, rho=rho, rate=c,
        track_a=vals["track_a"], track_b=vals["track_b"], speed_lo=vals["speed_lo"],
        speed_hi=vals["speed_hi"], alt_lo=vals["alt_lo"], alt_hi=vals["alt_hi"],
    )  # fmt: skip


@functools.cache
def _stored() -> StraightLevelInvariant:
    text = (
        resources.files("bbverify.aircraft.f16").joinpath("asl_proof.json").read_text()
    )
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise MalformedCertificate(
            f"asl_proof.json is not valid JSON ({exc})"
        ) from None
    return load_invariant(data)


def proved_invariant(
    h_cmd: float, v_cmd: float, model: int, flags: int
) -> StraightLevelInvariant | None:
    """The stored THM-ASL invariant if it covers these set points, model and flags, else None.

    Parameters
    ----------
    h_cmd, v_cmd : float
        STRAIGHT-mode set points (ft, ft/s); they must equal the proved ones exactly.
    model, flags : int
        Model code and flag bits; the proof holds for Morelli (0) with flags 0.

    Raises
    ------
    MalformedCertificate
        The stored proof data is malformed.

    Examples
    --------
    >>> import numpy as np
    >>> inv = proved_invariant(1000.0, 807.0, 0, 0)
    >>> x = np.zeros(16)
    >>> x[list(REDUCED_INDICES)] = inv.xhat
    >>> cone = inv.covers(x)
    >>> cone.speed_lo < 806.13 < cone.speed_hi
    True
    >>> proved_invariant(1000.0, 806.0, 0, 0) is None
    True
    """
    inv = _stored()
    if (float(h_cmd), float(v_cmd), int(model), int(flags)) != (
        inv.h_cmd,
        inv.v_cmd,
        inv.model,
        inv.flags,
    ):
        return None
    return inv
