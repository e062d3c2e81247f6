"""The AeroBench F-16: 13 plant states + 3 low-level-controller integrators, batched.

The model of Heidlauf et al. (ARCH 2018, public code AeroBenchVVPython), with the
rigid-body equations, atmosphere, engine and tables of Stevens & Lewis (Appendix A,
aerodynamics from NASA TP 1538) and, by default, Morelli's polynomial
aerodynamics (ACC 1998). It reproduces the reference's numbers (derivatives to
~1e-12 relative on the reference vectors) including its quirks:

* the trim point ``XEQUIL`` is an equilibrium of the Stevens tables, not of the
  default Morelli model (at trim under Morelli vt_dot = 0.33 ft/s^2, q_dot =
  -0.187 rad/s^2 and Nz = +0.145 g), so an aircraft released at trim drifts;
* under Morelli the rate damping is counted twice (optional fix:
  ``fix_double_damping=True``);
* the roll-rate integrator uses alpha's deviation from trim (optional fix:
  ``fix_ps_alpha=True``);
* tables extrapolate linearly outside their breakpoints (flagged by
  ``derivative_outputs(...).extrapolated`` and by :func:`admissible`).

State layout: one row of 16 per aircraft, columns ``VT, ALPHA, BETA, PHI, THETA,
PSI, P, Q, R, PN, PE, H, POW, INT_NZ, INT_PS, INT_NY_R``; a fleet is (N, 16).
Commands ``u_ref`` (N, 4) = [Nz_ref, ps_ref, Ny_r_ref, throttle delta].

Main entry points: :func:`derivative`, :func:`autopilot`, :func:`rollout`,
:func:`rollout_segments`, :func:`simulate_segments` (positions and admissibility
at every step), :func:`admissible`, :func:`limit_margins`, :func:`initial_state`.

Design: the model is written once, as scalar per-aircraft functions compiled with
numba (``_model``, ``_kernels``); fleets are loops over aircraft inside compiled
code, and the whole fixed-step RK4 loop (autopilot at every stage, derivative,
admissibility) runs in one compiled kernel, with the aircraft spread over
numba's threads for fleets of two or more (bit-identical to one thread). The same source runs as plain Python
under ``NUMBA_DISABLE_JIT=1``. The default step ``DT`` = 1/30 s is justified by
accuracy against the reference's tight integrator (``simulate``) and by
numerical stability, which the admissibility limit ``qbar_max`` guards
(``limits``). First use compiles the kernels (tens of seconds, cached on disk in
``__pycache__`` afterwards).
"""

from __future__ import annotations

from bbverify.aircraft.f16._constants import (
    ALPHA,
    BETA,
    INT_NY_R,
    INT_NZ,
    INT_PS,
    NUM_STATES,
    PE,
    PHI,
    PN,
    POW,
    PSI,
    THETA,
    VT,
    H,
    P,
    Q,
    R,
)
from bbverify.aircraft.f16._constants import UEQUIL as UEQUIL
from bbverify.aircraft.f16._constants import XEQUIL as XEQUIL
from bbverify.aircraft.f16.autopilots import (
    ADVISORY_BANK_DEG,
    BANK_HOLD,
    CIRCLE,
    CONSTANT,
    NUM_PARAMS,
    REF_LEVEL,
    REF_SL,
    STRAIGHT_LEVEL,
    WAYPOINT,
    Mode,
    advisory_params,
    autopilot,
    bank_for_radius,
    turn_radius,
)
from bbverify.aircraft.f16.dynamics import (
    DerivativeOutputs,
    derivative,
    derivative_outputs,
    initial_state,
    plant_derivative,
)
from bbverify.aircraft.f16.limits import (
    DEFAULT_LIMITS,
    LIMIT_NAMES,
    ModelLimits,
    admissible,
    limit_margins,
)
from bbverify.aircraft.f16.reference import (
    WP_EXAMPLE_WAYPOINTS,
    acas_replay,
    straight_ahead_waypoint,
)
from bbverify.aircraft.f16.simulate import (
    DT,
    ModelDomainError,
    Rollout,
    rollout,
    rollout_segments,
    simulate,
    simulate_segments,
    simulate_waypoint_sequence,
)

__all__ = [
    "ADVISORY_BANK_DEG",
    "ALPHA",
    "BANK_HOLD",
    "BETA",
    "CIRCLE",
    "CONSTANT",
    "DEFAULT_LIMITS",
    "DT",
    "H",
    "INT_NY_R",
    "INT_NZ",
    "INT_PS",
    "LIMIT_NAMES",
    "NUM_PARAMS",
    "NUM_STATES",
    "P",
    "PE",
    "PHI",
    "PN",
    "POW",
    "PSI",
    "Q",
    "R",
    "REF_LEVEL",
    "REF_SL",
    "STRAIGHT_LEVEL",
    "THETA",
    "UEQUIL",
    "VT",
    "WAYPOINT",
    "WP_EXAMPLE_WAYPOINTS",
    "XEQUIL",
    "DerivativeOutputs",
    "Mode",
    "ModelDomainError",
    "ModelLimits",
    "Rollout",
    "acas_replay",
    "admissible",
    "advisory_params",
    "autopilot",
    "bank_for_radius",
    "derivative",
    "derivative_outputs",
    "initial_state",
    "limit_margins",
    "plant_derivative",
    "rollout",
    "rollout_segments",
    "simulate",
    "simulate_segments",
    "simulate_waypoint_sequence",
    "straight_ahead_waypoint",
    "turn_radius",
]
