"""A fleet of F-16s as one discrete-time Black-Box Simplex plant (one step = 2 s).

Commands
--------
A fleet command is one code per aircraft, held for one decision period (2 s):

=====  ======================  ==================================================
code   name                    what the trusted autopilot flies
=====  ======================  ==================================================
0      ``COC``                 ACAS Xu clear-of-conflict: bank set point 0 (wings
                               level; the F-16 reference's meaning of COC)
1..4   ``WL WR SL SR``         ACAS Xu advisories: bank set points -34, +34, -54,
                               +54 deg (AeroBench ``acasxu`` branch)
5      ``WAYPOINT``            the AC: heading loop toward the aircraft's waypoint
6      ``STRAIGHT``            straight and level: wings level, hold altitude and
                               speed (the terminal command of LBC proposals)
7      ``CIRCLE``              steady clockwise circle at the model's circling bank
                               (the initial safe sequence s0)
=====  ======================  ==================================================

Altitude and speed set points are the fleet's (``h_set``, ``v_set``). Codes are
carried as floats in a :class:`~bbverify.sequence.CommandSequence` of shape
``(k, N)``; anything but an integer code in 0..7 is an invalid command.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from bbverify._validation import as_finite_array
from bbverify.aircraft import f16
from bbverify.errors import DimensionMismatch, InvalidArgument

__all__ = [
    "CIRCLE",
    "CODE_NAMES",
    "COC",
    "FleetModel",
    "FleetPlant",
    "NUM_CODES",
    "STRAIGHT",
    "WAYPOINT",
    "is_valid_codes",
]

FloatArray = NDArray[np.float64]

COC, WL, WR, SL, SR, WAYPOINT, STRAIGHT, CIRCLE = range(8)
NUM_CODES = 8
CODE_NAMES: tuple[str, ...] = ("COC", "WL", "WR", "SL", "SR", "WAYPOINT", "STRAIGHT", "CIRCLE")


def is_valid_codes(codes: FloatArray) -> bool:
    """True when every entry is an integer code in 0..7."""
    c = np.asarray(codes, dtype=np.float64)
    return bool(np.all(np.isfinite(c)) and np.all(c == np.round(c)) and np.all((c >= 0) & (c < NUM_CODES)))


@dataclass(frozen=True)
class FleetModel:
    """The trusted model of a fleet: F-16 dynamics plus the command-code autopilots.

    Attributes
    ----------
    waypoints
        ``(N, 2)`` (north, east) waypoint of each aircraft (for code 5), ft.
    h_set, v_set
        Altitude (ft) and speed (ft/s) every autopilot holds.
    circle_bank_deg
        Bank angle of code 7 (positive: clockwise seen from above).
    period
        Decision period, s (a whole number of integration steps).
    dt
        Fixed RK4 step, s (the F-16 model's default 1/30 s).
    model
        Aerodynamic model, ``"morelli"`` (default) or ``"stevens"``.
    integrator
        ``"rk4"`` (fixed step; the model the DM uses) or ``"rk45"`` (the reference's
        adaptive scipy integrator, for comparison only).
    """

    waypoints: FloatArray
    h_set: float = 1000.0
    v_set: float = 807.0
    circle_bank_deg: float = 54.0
    period: float = 2.0
    dt: float = f16.DT
    model: str = "morelli"
    integrator: str = "rk4"
    _bank: FloatArray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        wp = as_finite_array(self.waypoints, "waypoints", ndim=2)
        if wp.shape[1] != 2 or wp.shape[0] < 1:
            raise DimensionMismatch(f"waypoints: expected shape (N, 2), got {wp.shape}")
        object.__setattr__(self, "waypoints", wp)
        for name in ("h_set", "v_set", "period", "dt"):
            value = float(getattr(self, name))
            if not math.isfinite(value) or (name != "h_set" and value <= 0):
                raise InvalidArgument(f"{name}: expected a finite positive number, got {value!r}")
        if not 0 < abs(self.circle_bank_deg) < 80:
            raise InvalidArgument(
                f"circle_bank_deg: expected 0 < |bank| < 80 deg, got {self.circle_bank_deg!r}"
            )
        banks = np.radians(np.array([*f16.ADVISORY_BANK_DEG, 0.0, 0.0, self.circle_bank_deg]))
        banks.flags.writeable = False
        object.__setattr__(self, "_bank", banks)

    @property
    def n(self) -> int:
        """Number of aircraft."""
        return int(self.waypoints.shape[0])

    @property
    def steps_per_period(self) -> int:
        """Integration steps per decision period."""
        return round(self.period / self.dt)

    def autopilot_arrays(self, codes: FloatArray) -> tuple[NDArray[np.int64], FloatArray]:
        """F-16 autopilot modes ``(S, N)`` and parameter rows ``(S, N, 4)`` for codes ``(S, N)``.

        Raises
        ------
        InvalidArgument
            If a code is not an integer in 0..7.
        DimensionMismatch
            If ``codes`` is not ``(S, N)``.
        """
        c = np.asarray(codes, dtype=np.float64)
        if c.ndim == 1:
            c = c[None]
        if c.ndim != 2 or c.shape[1] != self.n:
            raise DimensionMismatch(f"codes: expected shape (S, {self.n}), got {np.shape(codes)}")
        if not is_valid_codes(c):
            raise InvalidArgument(f"codes: expected integer command codes in 0..{NUM_CODES - 1}, got {c}")
        ci = c.astype(np.int64)
        modes = np.where(ci == WAYPOINT, f16.WAYPOINT,
                         np.where(ci == CIRCLE, f16.CIRCLE, f16.BANK_HOLD)).astype(np.int64)
        params = np.zeros((*ci.shape, f16.NUM_PARAMS))
        bank = self._bank[ci]
        params[..., 0] = bank
        params[..., 1] = self.h_set
        params[..., 2] = self.v_set
        wp = ci == WAYPOINT
        if wp.any():
            s_idx, a_idx = np.nonzero(wp)
            # WAYPOINT rows are [E, N, h_set, v_set].
            params[s_idx, a_idx, 0] = self.waypoints[a_idx, 1]
            params[s_idx, a_idx, 1] = self.waypoints[a_idx, 0]
            params[s_idx, a_idx, 2] = self.h_set
            params[s_idx, a_idx, 3] = self.v_set
        return modes, params

    def simulate(self, x0: FloatArray, codes: FloatArray, *, record_every: int | None = None) -> f16.Rollout:
        """Fly the fleet through the command codes ``(S, N)``, one period each.

        Returns the F-16 :class:`~bbverify.aircraft.f16.Rollout`: full states at
        every period boundary (by default), positions and admissibility at every
        integration step.
        """
        x = np.asarray(x0, dtype=np.float64).reshape(self.n, f16.NUM_STATES)
        modes, params = self.autopilot_arrays(codes)
        return f16.simulate_segments(
            x, modes, params, self.period, self.dt,
            record_every=self.steps_per_period if record_every is None else record_every,
            model=self.model, integrator=self.integrator,
        )


class FleetPlant:
    """The fleet as a :class:`~bbverify.plant.Plant`: state ``(16 N,)``, command ``(N,)``.

    One step flies one decision period. A state outside the F-16 model's hard domain
    (where the simulation stops) raises :class:`~bbverify.errors.InvalidArgument`.
    """

    disturbance_dim = 0

    def __init__(self, model: FleetModel) -> None:
        if not isinstance(model, FleetModel):
            raise InvalidArgument(f"model: expected a FleetModel, got {type(model).__name__}")
        self.model = model
        self.state_dim = model.n * f16.NUM_STATES
        self.command_dim = model.n

    def step(self, x: FloatArray, u: FloatArray, w: FloatArray | None = None) -> FloatArray:
        """Fly one period with command codes ``u``."""
        if w is not None:
            raise InvalidArgument("w: the fleet plant is deterministic (no disturbance input)")
        x = as_finite_array(x, "x", shape=(self.state_dim,))
        u = as_finite_array(u, "u", shape=(self.command_dim,))
        rollout = self.model.simulate(x, u[None])
        if not rollout.completed:
            raise InvalidArgument(
                "x: the fleet left the F-16 model's domain during the step "
                "(alpha, vt or h out of range); the simulation cannot continue"
            )
        return np.array(rollout.states[-1].reshape(-1))
