"""Compiled per-aircraft autopilots, batched drivers and the fixed-step RK4 kernel.

Same rule as ``_model``: scalar numba code that also runs with NUMBA_DISABLE_JIT=1.
The public, validating wrappers live in ``dynamics``, ``autopilots``, ``limits``
and ``simulate``.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from bbverify.aircraft.f16._model import adc, closed_loop_row

__all__: list[str] = []

# Autopilot mode codes (documented in bbverify.aircraft.f16.autopilots).
MODE_STRAIGHT_LEVEL = 0
MODE_BANK_HOLD = 1
MODE_CIRCLE = 2
MODE_WAYPOINT = 3
MODE_REF_SL = 4
MODE_REF_LEVEL = 5
MODE_CONSTANT = 6
NUM_MODES = 7
NUM_PARAMS = 4

_TWO_PI = 2.0 * math.pi
_MAX_BANK = math.radians(65.0)  # np.deg2rad(65) in the reference
_DESCENT_BANK = math.radians(15.0)

# Reference hard domain: the reference simulator raises outside it.
HARD_ALPHA = 2.0  # |alpha| < 2 rad
HARD_VT_MIN = 200.0
HARD_VT_MAX = 3000.0
HARD_H_MIN = -10000.0
HARD_H_MAX = 100000.0


@njit(cache=True)
def wrap_to_pi(a: float) -> float:
    """Angle in [-pi, pi): ``a % (2 pi)`` (Python semantics, also in numba), shifted."""
    m = a % _TWO_PI
    if m >= math.pi:
        m -= _TWO_PI
    return m


@njit(cache=True)
def _sin_path_angle(x: np.ndarray) -> float:
    """sin(gamma), gamma the flight-path angle (the reference forms asin of this)."""
    alpha = x[1]
    beta = x[2]
    phi = x[3]
    theta = x[4]
    s = (
        math.cos(alpha) * math.sin(theta)
        - math.sin(alpha) * math.cos(theta) * math.cos(phi)
    ) * math.cos(beta) - (math.cos(theta) * math.sin(phi)) * math.sin(beta)
    # The value is a direction cosine; rounding can push it a hair past 1, where
    # the reference's asin would return NaN. Clamping only changes such cases.
    if s > 1.0:
        s = 1.0
    elif s < -1.0:
        s = -1.0
    return s


@njit(cache=True)
def _nz_wings_level(x: np.ndarray, h_cmd: float) -> float:
    # The reference takes h_dot = vt sin(asin(s)); vt s is the same up to rounding
    # (<= 1 ulp) and saves the asin and the sin (~5 % of a closed-loop evaluation).
    h_dot = x[0] * _sin_path_angle(x)
    return float(0.005 * (h_cmd - x[11]) - 0.02 * h_dot)


@njit(cache=True)
def _nz_track_altitude(x: np.ndarray, h_cmd: float) -> float:
    phi = x[3]
    nz_alt = _nz_wings_level(x, h_cmd)
    nz_roll = 0.0
    if phi != 0.0:
        nz_roll = 1.0 / math.cos(phi) - 1.0
    if h_cmd - x[11] > 0.0:
        return nz_alt + nz_roll
    if abs(phi) < _DESCENT_BANK:
        return nz_alt + nz_roll
    return max(0.0, nz_alt + nz_roll)


@njit(cache=True)
def _bank_law(
    x: np.ndarray, phi_cmd: float, h_cmd: float, v_cmd: float, u: np.ndarray
) -> None:
    phi_cmd = min(max(phi_cmd, -_MAX_BANK), _MAX_BANK)
    ps = (phi_cmd - x[3]) * 0.75 - x[6] * 0.5
    nz = _nz_track_altitude(x, h_cmd)
    nz = max(-1.0, min(4.0, nz))
    thr = 0.25 * (v_cmd - x[0])
    thr = max(min(thr, 1.0), 0.0)
    u[0] = nz
    u[1] = ps
    u[2] = 0.0
    u[3] = thr


@njit(cache=True)
def autopilot_row(x: np.ndarray, mode: int, prm: np.ndarray, u: np.ndarray) -> None:
    """Outer-loop command u = [Nz_ref, ps_ref, Ny_r_ref, throttle] for one aircraft.

    Unknown mode codes give NaN commands; the public wrappers reject them first.
    """
    if mode == MODE_STRAIGHT_LEVEL:
        _bank_law(x, 0.0, prm[0], prm[1], u)
    elif mode == MODE_BANK_HOLD or mode == MODE_CIRCLE:
        _bank_law(x, prm[0], prm[1], prm[2], u)
    elif mode == MODE_WAYPOINT:
        d_e = prm[0] - x[10]
        d_n = prm[1] - x[9]
        psi_cmd = wrap_to_pi(math.pi / 2.0 - math.atan2(d_n, d_e))
        psi = wrap_to_pi(x[5])
        psi_err = wrap_to_pi(psi_cmd - psi)
        phi_cmd = psi_err * 5.0 - x[8] * 0.5
        _bank_law(x, phi_cmd, prm[2], prm[3], u)
    elif mode == MODE_REF_SL:
        gamma = x[4] - x[1]
        nz = 0.01 * (prm[0] - x[11]) - 15.0 * gamma
        u[0] = min(max(-1.0, nz), 6.0)
        u[1] = 0.0
        u[2] = 0.0
        u[3] = -0.5 * (x[0] - prm[1])
    elif mode == MODE_REF_LEVEL:
        nz = _nz_wings_level(x, prm[0])
        u[0] = max(-1.0, min(4.0, nz))
        u[1] = (0.0 - x[3]) * 0.75 - x[6] * 0.5
        u[2] = 0.0
        thr = 0.25 * (prm[1] - x[0])
        u[3] = max(min(thr, 1.0), 0.0)
    elif mode == MODE_CONSTANT:
        u[0] = prm[0]
        u[1] = prm[1]
        u[2] = prm[2]
        u[3] = prm[3]
    else:
        u[0] = np.nan
        u[1] = np.nan
        u[2] = np.nan
        u[3] = np.nan


# ------------------------------------------------------------- batched drivers
@njit(cache=True)
def derivative_batch(
    x: np.ndarray,
    u_ref: np.ndarray,
    model: int,
    flags: int,
    xd: np.ndarray,
    ext: np.ndarray,
) -> None:
    """xd[i] = f(x[i], u_ref[i]); ext[i] = [Nz, ps, Ny_r, u_out(7)]."""
    u_deg = np.empty(4)
    coef = np.empty(6)
    damp = np.empty(9)
    d2r = math.pi / 180.0
    for i in range(x.shape[0]):
        nz, ps, ny_r = closed_loop_row(
            x[i], u_ref[i], model, flags, xd[i], u_deg, coef, damp
        )
        ext[i, 0] = nz
        ext[i, 1] = ps
        ext[i, 2] = ny_r
        ext[i, 3] = u_deg[0]
        ext[i, 4] = u_deg[1] * d2r
        ext[i, 5] = u_deg[2] * d2r
        ext[i, 6] = u_deg[3] * d2r
        ext[i, 7] = u_ref[i, 0]
        ext[i, 8] = u_ref[i, 1]
        ext[i, 9] = u_ref[i, 2]


@njit(cache=True)
def autopilot_batch(
    x: np.ndarray, modes: np.ndarray, params: np.ndarray, u: np.ndarray
) -> None:
    """u[i] = autopilot(x[i], modes[i], params[i])."""
    for i in range(x.shape[0]):
        autopilot_row(x[i], modes[i], params[i], u[i])


@njit(cache=True)
def _closed_loop_field(
    x: np.ndarray, modes: np.ndarray, params: np.ndarray, model: int, flags: int,
    out: np.ndarray, u: np.ndarray, u_deg: np.ndarray, coef: np.ndarray, damp: np.ndarray,
) -> None:  # fmt: skip
    for i in range(x.shape[0]):
        autopilot_row(x[i], modes[i], params[i], u)
        closed_loop_row(x[i], u, model, flags, out[i], u_deg, coef, damp)


@njit(cache=True)
def closed_loop_batch(
    x: np.ndarray,
    modes: np.ndarray,
    params: np.ndarray,
    model: int,
    flags: int,
    out: np.ndarray,
) -> None:
    """out[i] = f(x[i], autopilot(x[i])): the autonomous fleet vector field."""
    u = np.empty(4)
    u_deg = np.empty(4)
    coef = np.empty(6)
    damp = np.empty(9)
    _closed_loop_field(x, modes, params, model, flags, out, u, u_deg, coef, damp)


# ------------------------------------------------------------------- limits
@njit(cache=True)
def margins_row(x: np.ndarray, bounds: np.ndarray, out: np.ndarray) -> bool:
    """Limit margins of one state (positive = inside); False when x is not finite.

    bounds = [alpha_min, alpha_max, beta_abs_max, vt_min, vt_max, h_min, h_max,
    mach_max, qbar_max]; out (9,) receives the margins in the same order (rad,
    rad, rad, ft/s, ft/s, ft, ft, Mach, lbf/ft^2). A non-finite state gets -inf in
    every margin; so do the air-data margins where the atmosphere model has no
    meaning (1 - 0.703e-5 h <= 0), so that no margin is ever NaN.
    """
    finite = True
    for j in range(x.shape[0]):
        if not math.isfinite(x[j]):
            finite = False
            break
    if not finite:
        for j in range(out.shape[0]):
            out[j] = -np.inf
        return False
    vt = x[0]
    h = x[11]
    out[0] = x[1] - bounds[0]
    out[1] = bounds[1] - x[1]
    out[2] = bounds[2] - abs(x[2])
    out[3] = vt - bounds[3]
    out[4] = bounds[4] - vt
    out[5] = h - bounds[5]
    out[6] = bounds[6] - h
    if 1.0 - 0.703e-5 * h > 0.0:
        mach, qbar = adc(vt, h)
        out[7] = bounds[7] - mach if math.isfinite(mach) else -np.inf
        out[8] = bounds[8] - qbar if math.isfinite(qbar) else -np.inf
    else:
        # above ~142000 ft the atmosphere model has no meaning (negative density base)
        out[7] = -np.inf
        out[8] = -np.inf
    return True


@njit(cache=True)
def in_hard_domain(x: np.ndarray) -> bool:
    """Finite and inside the reference simulator's own domain (it raises outside)."""
    for j in range(x.shape[0]):
        if not math.isfinite(x[j]):
            return False
    if not (-HARD_ALPHA < x[1] < HARD_ALPHA):
        return False
    if not (HARD_VT_MIN <= x[0] <= HARD_VT_MAX):
        return False
    return bool(HARD_H_MIN < x[11] < HARD_H_MAX)


@njit(cache=True)
def _admissible_row(x: np.ndarray, bounds: np.ndarray, scratch: np.ndarray) -> bool:
    if not margins_row(x, bounds, scratch):
        return False
    for j in range(scratch.shape[0]):
        if not scratch[j] >= 0.0:
            return False
    return True


# --------------------------------------------------------------- RK4 kernel
@njit(cache=True)
def _sub_fleet_field(
    x: np.ndarray, modes: np.ndarray, params: np.ndarray, s: int, lo: int, model: int,
    flags: int, out: np.ndarray, u: np.ndarray, u_deg: np.ndarray, coef: np.ndarray,
    damp: np.ndarray,
) -> None:  # fmt: skip
    """out[i] = f(x[i]) for aircraft lo + i of the fleet, in segment s."""
    for i in range(x.shape[0]):
        autopilot_row(x[i], modes[s, lo + i], params[s, lo + i], u)
        closed_loop_row(x[i], u, model, flags, out[i], u_deg, coef, damp)


@njit(cache=True)
def _rk4_chunk(
    lo: int, hi: int, x0: np.ndarray, modes: np.ndarray, params: np.ndarray,
    steps_per_segment: int, dt: float, model: int, flags: int, record_every: int,
    bounds: np.ndarray, max_steps: int, states: np.ndarray, positions: np.ndarray,
    admissible: np.ndarray,
) -> int:  # fmt: skip
    """RK4 of the sub-fleet lo..hi-1 for at most ``max_steps`` steps; its columns of the outputs.

    The aircraft of a fleet are independent inside the integrator (each has its
    own autopilot mode and parameters; the pairwise ACAS Xu logic acts only at
    segment boundaries, outside), so any sub-fleet can be integrated on its own
    with exactly the arithmetic of the whole fleet. Every stage loops over the
    sub-fleet's aircraft inside the time step: consecutive derivative
    evaluations are then independent, which the CPU overlaps (running one
    aircraft through the whole run instead chains every evaluation on the
    previous one and was ~10-15 % slower at 15 aircraft). Returns the steps
    completed: fewer than ``max_steps`` when an aircraft of the sub-fleet left
    the hard domain; its rows after that repeat the last good state and are
    marked inadmissible.
    """
    n = hi - lo
    nseg = modes.shape[0]
    total = nseg * steps_per_segment
    limit = min(total, max_steps)
    x = x0[lo:hi].copy()
    xs = np.empty_like(x)
    k1 = np.empty_like(x)
    k2 = np.empty_like(x)
    k3 = np.empty_like(x)
    k4 = np.empty_like(x)
    u = np.empty(4)
    u_deg = np.empty(4)
    coef = np.empty(6)
    damp = np.empty(9)
    scratch = np.empty(9)
    nv = x.shape[1]
    half = 0.5 * dt
    sixth = dt / 6.0

    states[0, lo:hi] = x
    ok = True
    for i in range(n):
        positions[0, lo + i, 0] = x[i, 9]
        positions[0, lo + i, 1] = x[i, 10]
        admissible[0, lo + i] = _admissible_row(x[i], bounds, scratch)
        if not in_hard_domain(x[i]):
            ok = False
    step = 0
    while ok and step < limit:
        s = step // steps_per_segment
        _sub_fleet_field(
            x, modes, params, s, lo, model, flags, k1, u, u_deg, coef, damp
        )
        for i in range(n):
            for j in range(nv):
                xs[i, j] = x[i, j] + half * k1[i, j]
        _sub_fleet_field(
            xs, modes, params, s, lo, model, flags, k2, u, u_deg, coef, damp
        )
        for i in range(n):
            for j in range(nv):
                xs[i, j] = x[i, j] + half * k2[i, j]
        _sub_fleet_field(
            xs, modes, params, s, lo, model, flags, k3, u, u_deg, coef, damp
        )
        for i in range(n):
            for j in range(nv):
                xs[i, j] = x[i, j] + dt * k3[i, j]
        _sub_fleet_field(
            xs, modes, params, s, lo, model, flags, k4, u, u_deg, coef, damp
        )
        for i in range(n):
            for j in range(nv):
                xs[i, j] = x[i, j] + sixth * (
                    k1[i, j] + 2.0 * k2[i, j] + 2.0 * k3[i, j] + k4[i, j]
                )
        for i in range(n):
            if not in_hard_domain(xs[i]):
                ok = False
        if not ok:
            break
        for i in range(n):
            for j in range(nv):
                x[i, j] = xs[i, j]
        step += 1
        for i in range(n):
            positions[step, lo + i, 0] = x[i, 9]
            positions[step, lo + i, 1] = x[i, 10]
            admissible[step, lo + i] = _admissible_row(x[i], bounds, scratch)
        if step % record_every == 0:
            states[step // record_every, lo:hi] = x
    # keep the last good state; flag every remaining step
    for kk in range(step + 1, total + 1):
        for i in range(n):
            positions[kk, lo + i, 0] = x[i, 9]
            positions[kk, lo + i, 1] = x[i, 10]
            admissible[kk, lo + i] = False
    for r in range(step // record_every + 1, states.shape[0]):
        states[r, lo:hi] = x
    return step


@njit(cache=True)
def _stop_fleet_at_first_failure(
    lo: np.ndarray, done: np.ndarray, x0: np.ndarray, modes: np.ndarray,
    params: np.ndarray, steps_per_segment: int, dt: float, model: int, flags: int,
    record_every: int, bounds: np.ndarray, states: np.ndarray, positions: np.ndarray,
    admissible: np.ndarray,
) -> int:  # fmt: skip
    """The fleet stops when its first sub-fleet does: rerun the others up to that step.

    Sub-fleet c is aircraft lo[c]..lo[c+1]-1 and completed done[c] steps. Only
    reached when some aircraft left the hard domain (rare); the rerun repeats
    the same arithmetic, so the rows up to the stop are unchanged and the rows
    after it hold every aircraft's state at the stop, flagged inadmissible.
    """
    stop = done.min()
    for c in range(done.shape[0]):
        if done[c] > stop:
            _rk4_chunk(
                lo[c], lo[c + 1], x0, modes, params, steps_per_segment, dt, model, flags,
                record_every, bounds, stop, states, positions, admissible,
            )  # fmt: skip
    return int(stop)


@njit(cache=True)
def rk4_segments(
    x0: np.ndarray, modes: np.ndarray, params: np.ndarray, steps_per_segment: int,
    dt: float, model: int, flags: int, record_every: int, bounds: np.ndarray,
    states: np.ndarray, positions: np.ndarray, admissible: np.ndarray,
) -> int:  # fmt: skip
    """Fixed-step RK4 of the closed loop, autopilot evaluated at every stage.

    Segment s (steps_per_segment steps) uses modes[s] and params[s]. Writes
    states[j] = x at step j*record_every, positions[k] = (pn, pe) and
    admissible[k] at every step k. Returns the number of steps completed: less
    than the total when a state left the reference's hard domain (or stopped
    being finite); the remaining rows then repeat the last good state and are
    marked inadmissible. One thread; :func:`rk4_segments_parallel` computes the
    same numbers with the aircraft spread over numba's threads.
    """
    total = modes.shape[0] * steps_per_segment
    return _rk4_chunk(
        0, x0.shape[0], x0, modes, params, steps_per_segment, dt, model, flags,
        record_every, bounds, total, states, positions, admissible,
    )  # fmt: skip


@njit(cache=True, parallel=True)
def rk4_segments_parallel(
    x0: np.ndarray, modes: np.ndarray, params: np.ndarray, steps_per_segment: int,
    dt: float, model: int, flags: int, record_every: int, bounds: np.ndarray,
    states: np.ndarray, positions: np.ndarray, admissible: np.ndarray, threads: int,
) -> int:  # fmt: skip
    """:func:`rk4_segments` with the aircraft spread over ``threads`` of numba's threads.

    One fork/join per call: the fleet is cut into one contiguous sub-fleet per
    thread, and each thread runs its sub-fleet through the whole time loop
    (``_rk4_chunk``), which is possible because the aircraft are independent
    between segment boundaries. Bit-identical to the serial kernel. Under
    NUMBA_DISABLE_JIT=1 ``prange`` is ``range`` and this is the serial loop.
    """
    n = x0.shape[0]
    total = modes.shape[0] * steps_per_segment
    nch = max(1, min(n, threads))
    lo = np.empty(nch + 1, dtype=np.int64)
    for c in range(nch + 1):
        lo[c] = c * n // nch
    done = np.empty(nch, dtype=np.int64)
    for c in prange(nch):
        done[c] = _rk4_chunk(
            lo[c], lo[c + 1], x0, modes, params, steps_per_segment, dt, model, flags,
            record_every, bounds, total, states, positions, admissible,
        )  # fmt: skip
    return _stop_fleet_at_first_failure(
        lo, done, x0, modes, params, steps_per_segment, dt, model, flags,
        record_every, bounds, states, positions, admissible,
    )  # fmt: skip
