"""Closed-loop fleet simulation: fixed-step RK4 (the plant and the DM's model) and scipy RK45.

Array conventions: fleet states (N, 16) in the column order of
``bbverify.aircraft.f16``; ``modes`` (S, N) int64 and ``params`` (S, N, NUM_PARAMS)
float64 for S segments of equal duration (the autopilot modes in force during
each segment, e.g. one ACAS Xu decision every 2 s).

Fixed step
----------
``DT = 1/30 s``, the reference's own sample period, so that every reference
sample and every 2 s decision time falls on a step. The autopilot is evaluated
at every RK4 stage, as the reference's continuous autopilot is. Measured against
the reference's tight integrator (DOP853 at rtol = atol = 1e-10, the
``*_tight_`` runs of ``trajectories.npz``), the worst horizontal position error
over the 60 s runs is

============  ===========  ===========  ===========  ===========
run           dt = 1/15 s  dt = 1/20 s  dt = 1/30 s  dt = 1/60 s
============  ===========  ===========  ===========  ===========
trim          1.4e-5 ft    4.8e-6 ft    1.0e-6 ft    6.5e-8 ft
sl            4.1e-6 ft    1.3e-6 ft    2.5e-7 ft    1.6e-8 ft
wp            4.5 ft       (a)          4.9 ft       0.34 ft
enc1          0.062 ft     0.031 ft     0.017 ft     0.043 ft
enc2          0.47 ft      0.027 ft     0.022 ft     0.065 ft
n15 (b)       7.8 ft       0.83 ft      0.60 ft      0.34 ft
============  ===========  ===========  ===========  ===========

against up to 3.2 ft (wp) for the reference's own default RK45. (a) The
waypoint switch is checked every sample, 1/30 s in the reference; a 1/20 s step
cannot sample there, and checking at 20 Hz shifts the switches (61 ft), which
is logic, not integration error. (b) The 15-aircraft circle of
``scenarios.npz``, 100 s of its recorded advisories, against our RK45 at
rtol = atol = 1e-10 on the same replay. The ``wp`` run
flies long turns at the 65 deg bank limit, where the RK4 truncation error is
largest (it falls 15x from 1/30 to 1/60 s, fourth order); the ACAS Xu style runs
(banks <= 54 deg) stay at a few hundredths of a foot, where the remaining
differences come from the kinks of the saturations and clips in the closed loop,
not from the step. 1/30 s meets the < 5 ft target on every run at half the cost
of 1/60 s (15 aircraft for 60 s on this 2-core machine: ~36 ms on one thread,
~20 ms on both, against twice that at 1/60 s); pass ``dt=1/60`` where aggressive
65 deg turns need the extra accuracy.

Stability: RK4 at 1/30 s is stable for the closed loop's fastest pole only up to
a dynamic pressure of about 1400 lbf/ft^2 (Mach 0.95 at sea level); the default
admissibility limit ``qbar_max`` = 1200 lbf/ft^2 (see ``limits``) flags every
state beyond the verified-stable region, so a rollout that gets there is never
reported admissible.

Why not a larger step (measured with ``test_f16_stability``'s pole estimate):
the fastest pole is 30 rad/s at 807 ft/s and 1000 ft (qbar 750 lbf/ft^2), 51 at
900 ft/s near sea level (957), 60 at 950 (1066), 69 at 1000 (1181). RK4 is
stable for |lambda| <= 2.785 / dt: 84 rad/s at 1/30 s, 56 at 1/20 s, 42 at
1/15 s. With the same 15 % margin ``qbar_max`` would have to fall from 1200 to
about 920 lbf/ft^2 at 1/20 s and about 800 at 1/15 s, barely above the
scenarios' own 750; 1/15 s also misses the accuracy target (n15, and wp with no
margin). 1/20 s would be accurate enough and 1.5x cheaper, but it shrinks the
verified envelope by a quarter in dynamic pressure and leaves the reference's
1/30 s sample grid, so the default stays 1/30 s.

Admissibility is checked at every step (and, under RK45, at every sample), not
between steps.

Integrators
-----------
``integrator="rk4"`` (default) runs the whole loop (autopilot + derivative + RK4 +
admissibility) in one compiled kernel; fleets of two or more aircraft are cut
into one sub-fleet per numba thread (``parallel``, bit-identical results; see
``simulate_segments``). ``integrator="rk45"`` reproduces the
reference: scipy ``RK45`` (rtol 1e-3, atol 1e-6 by default) on the same compiled
closed-loop field, restarted whenever the segment's modes or parameters change,
and sampled on the same ``dt`` grid through its dense output.

Stopping
--------
The reference raises when a state leaves its domain (alpha outside (-2, 2) rad,
vt outside [200, 3000] ft/s, h outside (-10000, 100000) ft) or stops being
finite. Here the run stops at the last good step instead: ``Rollout.completed``
is False, the remaining rows repeat the last good state and are marked
inadmissible, so that no NaN and no fabricated motion reaches a safety check.
"""

from __future__ import annotations

import math
import os
import threading
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from bbverify.aircraft.f16 import _constants as k
from bbverify.aircraft.f16 import _kernels
from bbverify.aircraft.f16._validate import (
    as_rows,
    check_hard_domain,
    flags_code,
    model_code,
    positive_finite,
)
from bbverify.aircraft.f16.autopilots import (
    NUM_PARAMS,
    REF_LEVEL,
    WAYPOINT,
    check_modes_params,
)
from bbverify.aircraft.f16.limits import DEFAULT_LIMITS, ModelLimits, admissible
from bbverify.errors import BBVerifyError, DimensionMismatch, InvalidArgument

__all__ = [
    "DT",
    "ModelDomainError",
    "Rollout",
    "rollout",
    "rollout_segments",
    "simulate",
    "simulate_segments",
    "simulate_waypoint_sequence",
]

DT = 1.0 / 30.0

_STEP_TOL = 1e-9

PARALLEL_MIN_AIRCRAFT = 2
"""By default (``parallel=None``) threads need at least this many aircraft ..."""
PARALLEL_MIN_WORK = 3000
"""... and at least this many aircraft-steps (N x steps; ~4 ms of one-thread work)."""

# Guards of the threaded kernel (it gives the same bits as the serial one, so falling
# back is always allowed). GNU OpenMP (numba's "omp" layer, the one found here)
# terminates a fork()ed child that launches a parallel region, and the project forks
# (isolation.ProcessRunner); numba's "workqueue" layer aborts the whole process on
# concurrent launches from two Python threads, and the DM's deadline threads can
# overlap. So: threads only in the process that imported this module, and only one
# threaded call at a time (the others run serially).
_IMPORT_PID = os.getpid()
_THREADS_LOCK = threading.Lock()


def _numba_threads() -> int:
    import numba

    if getattr(numba.config, "DISABLE_JIT", False):
        return 1
    return int(numba.get_num_threads())


def _run_rk4(parallel: bool | None, n: int, steps: int, *args: object) -> int:
    """The serial or the threaded RK4 kernel (same results); see ``simulate_segments``."""
    if parallel is None:
        want = n >= PARALLEL_MIN_AIRCRAFT and n * steps >= PARALLEL_MIN_WORK
    else:
        want = bool(parallel)
    threads = _numba_threads() if want and n > 1 and os.getpid() == _IMPORT_PID else 1
    kernels: Any = _kernels  # numba dispatchers: typed by their compiled signatures
    if threads > 1:
        if _THREADS_LOCK.acquire(blocking=False):
            try:
                return int(kernels.rk4_segments_parallel(*args, threads))
            finally:
                _THREADS_LOCK.release()
    return int(kernels.rk4_segments(*args))


class ModelDomainError(BBVerifyError):
    """A simulated state left the model's domain (or stopped being finite).

    Raised by the array-returning :func:`rollout` and :func:`rollout_segments`;
    :func:`simulate_segments` reports the same event through ``Rollout.completed``.
    """


@dataclass(frozen=True)
class Rollout:
    """Result of a closed-loop simulation (all arrays read-only).

    Attributes
    ----------
    states : (J+1, N, 16) float64
        States every ``record_every`` steps, starting with x0.
    times : (J+1,) float64
        Their times, s.
    positions : (K+1, N, 2) float64
        (north, east) position at every step, ft: what a separation check needs.
    step_times : (K+1,) float64
        Times of every step, s.
    admissible : (K+1, N) bool
        ``bbverify.aircraft.f16.admissible`` at every step.
    completed_steps : int
        Steps actually integrated (== K unless the run stopped).
    dt : float
        The step (or, for RK45, the sample period), s.
    """

    states: NDArray[np.float64]
    times: NDArray[np.float64]
    positions: NDArray[np.float64]
    step_times: NDArray[np.float64]
    admissible: NDArray[np.bool_]
    completed_steps: int
    dt: float

    @property
    def completed(self) -> bool:
        """True when every requested step was integrated."""
        return bool(self.completed_steps == self.positions.shape[0] - 1)

    @property
    def all_admissible(self) -> bool:
        """True when the run completed and every aircraft was admissible at every step."""
        return self.completed and bool(self.admissible.all())

    def first_inadmissible_step(self) -> int | None:
        """Index of the first step with an inadmissible aircraft, or None."""
        bad = ~self.admissible.all(axis=1)
        return int(np.argmax(bad)) if bad.any() else None


def _steps_for(func: str, duration: float, dt: float) -> int:
    steps = duration / dt
    n = round(steps)
    if n < 1 or abs(steps - n) > 1e-6 * max(1.0, steps):
        raise InvalidArgument(
            f"{func}: duration {duration} s must be a positive whole number of steps dt = {dt} s"
        )
    return n


def _check_fleet(
    func: str, x0: ArrayLike, modes: ArrayLike, params: ArrayLike
) -> tuple[NDArray[np.float64], NDArray[np.int64], NDArray[np.float64]]:
    xs, _single = as_rows(func, "x0", x0, k.NUM_STATES)
    n = xs.shape[0]
    m = np.asarray(modes)
    p = np.asarray(params, dtype=np.float64)
    if m.ndim == 1:
        m = m.reshape(1, -1)
    if p.ndim == 2:
        p = p.reshape(1, *p.shape)
    if m.ndim != 2 or m.shape[1] != n:
        raise DimensionMismatch(
            f"{func}: modes must have shape (S, {n}), got {np.shape(modes)}"
        )
    if p.ndim != 3 or p.shape[:2] != m.shape or p.shape[2] != NUM_PARAMS:
        raise DimensionMismatch(
            f"{func}: params must have shape ({m.shape[0]}, {n}, {NUM_PARAMS}), got {np.shape(params)}"
        )
    mm = np.empty(m.shape, dtype=np.int64)
    pp = np.empty(p.shape)
    for s in range(m.shape[0]):
        mm[s], pp[s] = check_modes_params(f"{func} (segment {s})", m[s], p[s], n)
    return xs, mm, pp


def simulate_segments(
    x0: ArrayLike,
    modes: ArrayLike,
    params: ArrayLike,
    segment_duration: float = 2.0,
    dt: float = DT,
    *,
    record_every: int = 1,
    model: str = "morelli",
    integrator: str = "rk4",
    limits: ModelLimits = DEFAULT_LIMITS,
    rtol: float = 1e-3,
    atol: float = 1e-6,
    fix_double_damping: bool = False,
    fix_ps_alpha: bool = False,
    parallel: bool | None = None,
) -> Rollout:
    """Simulate a fleet whose autopilot modes change at segment boundaries.

    Parameters
    ----------
    x0 : array_like, (N, 16) or (16,)
        Initial fleet state.
    modes : array_like of int, (S, N)
        Mode code of each aircraft in each segment (a (N,) array means S = 1).
    params : array_like, (S, N, NUM_PARAMS)
        Parameter rows (a (N, NUM_PARAMS) array means S = 1).
    segment_duration : float
        Duration of each segment, s; a whole number of steps.
    dt : float
        Fixed RK4 step (RK45: the sample period), s. Default ``DT`` = 1/30 s.
    record_every : int
        Keep the full state every this many steps (positions and admissibility
        are kept at every step). The total number of steps must be a multiple.
    model : {"morelli", "stevens"}
    integrator : {"rk4", "rk45"}
    limits : ModelLimits
        Bounds for the per-step admissibility flags.
    rtol, atol : float
        RK45 tolerances (the reference's scipy defaults).
    fix_double_damping, fix_ps_alpha : bool
        The documented corrections of ``derivative`` (off = the reference).
    parallel : bool or None
        RK4 only: spread the aircraft over numba's threads (True), or not (False);
        None (default) uses threads for fleets of ``PARALLEL_MIN_AIRCRAFT`` = 2 or
        more aircraft with at least ``PARALLEL_MIN_WORK`` = 3000 aircraft-steps
        (e.g. 15 aircraft for 7 s, 2 for 50 s). The results are bit-identical
        either way: only the speed changes.
        Threads are skipped, whatever this says, under NUMBA_DISABLE_JIT, with one
        numba thread (``NUMBA_NUM_THREADS=1``), in a fork()ed child process, and
        while another thread runs a threaded rollout (see Notes).

    Returns
    -------
    Rollout

    Raises
    ------
    DimensionMismatch, InvalidArgument
        Bad shapes, non-finite input, unknown modes or model, a duration that is
        not a whole number of steps, or an x0 outside the model's hard domain.

    Notes
    -----
    The aircraft are independent inside the integrator (the pairwise ACAS Xu
    logic acts at segment boundaries, outside it), so the threaded kernel runs
    one contiguous sub-fleet per thread through the whole time loop: one
    fork/join per call. On this project's 2-core machine, shared with other work, 441 interleaved
    pairs per case gave these one-thread / two-thread ratios (10th percentile,
    median, 90th): 2 aircraft for 60 s 0.90 / 1.53 / 1.78, 3 for 60 s 0.86 / 1.26
    / 1.63, 15 for 60 s 0.95 / 1.19 / 1.91, 15 for 10 s 1.02 / 1.45 / 1.93, but 3
    aircraft for 10 s (900 aircraft-steps, ~1.4 ms) 0.20 / 0.84 / 1.55: when the
    second core is busy a short call waits for the other thread's time slice, hence
    the work threshold of the default. One aircraft always runs serially. The
    guards exist because GNU OpenMP (numba's ``omp`` layer) terminates a fork()ed
    child that starts a parallel region, and numba's ``workqueue`` layer aborts
    the process on concurrent parallel calls from two Python threads.

    Examples
    --------
    >>> import numpy as np
    >>> from bbverify.aircraft.f16 import STRAIGHT_LEVEL, initial_state, simulate_segments
    >>> x0 = initial_state(807.0, 1000.0, 0.0, 0.0, 0.0)
    >>> r = simulate_segments(x0, [STRAIGHT_LEVEL], [[1000.0, 807.0, 0.0, 0.0]], 2.0)
    >>> r.positions.shape, r.all_admissible
    ((61, 1, 2), True)
    """
    func = "simulate_segments"
    code = model_code(func, model)
    flags = flags_code(fix_double_damping, fix_ps_alpha)
    dt = positive_finite(func, "dt", dt)
    segment_duration = positive_finite(func, "segment_duration", segment_duration)
    xs, mm, pp = _check_fleet(func, x0, modes, params)
    check_hard_domain(func, xs)
    sps = _steps_for(func, segment_duration, dt)
    if not isinstance(record_every, (int, np.integer)) or record_every < 1:
        raise InvalidArgument(
            f"{func}: record_every must be a positive int, got {record_every!r}"
        )
    total = mm.shape[0] * sps
    if total % record_every:
        raise InvalidArgument(
            f"{func}: record_every = {record_every} must divide the number of steps {total}"
        )
    if not isinstance(limits, ModelLimits):
        raise InvalidArgument(
            f"{func}: limits must be a ModelLimits, got {type(limits).__name__}"
        )
    n = xs.shape[0]
    states = np.empty((total // record_every + 1, n, k.NUM_STATES))
    positions = np.empty((total + 1, n, 2))
    adm = np.empty((total + 1, n), dtype=np.bool_)
    bounds = limits.as_array()
    if integrator == "rk4":
        done = _run_rk4(
            parallel, n, total, xs, mm, pp, sps, dt, code, flags, int(record_every),
            bounds, states, positions, adm,
        )  # fmt: skip
    elif integrator == "rk45":
        done = _rk45_segments(
            xs, mm, pp, sps, dt, code, flags, int(record_every), bounds, states, positions, adm,
            float(rtol), float(atol),
        )  # fmt: skip
    else:
        raise InvalidArgument(
            f"{func}: integrator must be 'rk4' or 'rk45', got {integrator!r}"
        )
    step_times = np.arange(total + 1) * dt
    times = step_times[::record_every].copy()
    for a in (states, positions, adm, step_times, times):
        a.setflags(write=False)
    return Rollout(states, times, positions, step_times, adm, int(done), dt)


def simulate(
    x0: ArrayLike,
    modes: ArrayLike,
    params: ArrayLike,
    duration: float,
    dt: float = DT,
    **kwargs: object,
) -> Rollout:
    """Simulate a fleet under fixed modes for ``duration`` seconds.

    ``modes`` (N,), ``params`` (N, NUM_PARAMS); other arguments as in
    :func:`simulate_segments` (keyword-only options pass through).

    Returns
    -------
    Rollout
    """
    return simulate_segments(x0, modes, params, duration, dt, **kwargs)  # type: ignore[arg-type]


def rollout(
    x0: ArrayLike,
    modes: ArrayLike,
    params: ArrayLike,
    duration: float,
    dt: float = DT,
    record_every: int = 1,
    model: str = "morelli",
    **kwargs: object,
) -> NDArray[np.float64]:
    """Fixed-step RK4 rollout of a fleet under fixed modes: states (K+1, N, 16).

    Parameters
    ----------
    x0 : array_like, (N, 16)
    modes : array_like of int, (N,)
    params : array_like, (N, NUM_PARAMS)
    duration : float
        s, a whole number of steps.
    dt : float
        Step, s (default ``DT``).
    record_every : int
        Keep every this many steps; K = duration / (dt record_every).
    model : {"morelli", "stevens"}
    **kwargs
        Further keyword options of :func:`simulate_segments`.

    Returns
    -------
    (K+1, N, 16) float64

    Raises
    ------
    ModelDomainError
        The run left the model's hard domain; use :func:`simulate` to get the
        partial run with flags instead.
    """
    r = simulate_segments(
        x0,
        modes,
        params,
        duration,
        dt,
        record_every=record_every,
        model=model,
        **kwargs,  # type: ignore[arg-type]
    )
    if not r.completed:
        raise ModelDomainError(
            f"rollout: a state left the model's domain after {r.completed_steps} of "
            f"{r.positions.shape[0] - 1} steps"
        )
    return r.states


def rollout_segments(
    x0: ArrayLike,
    modes: ArrayLike,
    params: ArrayLike,
    segment_duration: float = 2.0,
    dt: float = DT,
    record_every: int = 1,
    model: str = "morelli",
    **kwargs: object,
) -> NDArray[np.float64]:
    """Like :func:`rollout` with modes (S, N) and params (S, N, P) per segment: states (K+1, N, 16).

    Raises
    ------
    ModelDomainError
        The run left the model's hard domain (see :func:`simulate_segments`).
    """
    r = simulate_segments(
        x0,
        modes,
        params,
        segment_duration,
        dt,
        record_every=record_every,
        model=model,
        **kwargs,  # type: ignore[arg-type]
    )
    if not r.completed:
        raise ModelDomainError(
            f"rollout_segments: a state left the model's domain after {r.completed_steps} of "
            f"{r.positions.shape[0] - 1} steps"
        )
    return r.states


class _Stop(Exception):
    pass


def _rk45_segments(
    xs: NDArray[np.float64], mm: NDArray[np.int64], pp: NDArray[np.float64], sps: int,
    dt: float, code: int, flags: int, record_every: int, bounds: NDArray[np.float64],
    states: NDArray[np.float64], positions: NDArray[np.float64], adm: NDArray[np.bool_],
    rtol: float, atol: float,
) -> int:  # fmt: skip
    """scipy RK45 on the compiled closed-loop field, restarted when the modes change."""
    from scipy.integrate import RK45

    n = xs.shape[0]
    total = mm.shape[0] * sps
    scratch = np.empty(9)
    field = np.empty_like(xs)
    tol = _STEP_TOL * dt

    def record(step: int, x: NDArray[np.float64]) -> None:
        positions[step, :, 0] = x[:, k.PN]
        positions[step, :, 1] = x[:, k.PE]
        for i in range(n):
            adm[step, i] = _kernels._admissible_row(x[i], bounds, scratch)
        if step % record_every == 0:
            states[step // record_every] = x

    def fill_from(step: int, x: NDArray[np.float64]) -> None:
        positions[step + 1 :, :, 0] = x[:, k.PN]
        positions[step + 1 :, :, 1] = x[:, k.PE]
        adm[step + 1 :] = False
        states[step // record_every + 1 :] = x

    def in_domain(x: NDArray[np.float64]) -> bool:
        return all(_kernels.in_hard_domain(x[i]) for i in range(n))

    def make_fun(
        md: NDArray[np.int64], pr: NDArray[np.float64]
    ) -> Callable[[float, NDArray[np.float64]], NDArray[np.float64]]:
        def fun(_t: float, y: NDArray[np.float64]) -> NDArray[np.float64]:
            yy = np.ascontiguousarray(y.reshape(n, k.NUM_STATES))
            if not in_domain(yy):
                raise _Stop
            _kernels.closed_loop_batch(yy, md, pr, code, flags, field)
            return field.reshape(-1).copy()

        return fun

    x = xs.copy()
    record(0, x)
    if not in_domain(x):
        fill_from(0, x)
        return 0
    step = 0
    solver = None
    try:
        for s in range(mm.shape[0]):
            changed = s > 0 and not (
                np.array_equal(mm[s], mm[s - 1]) and np.array_equal(pp[s], pp[s - 1])
            )
            if solver is None or changed:
                # like the reference: a new integrator from the sampled state
                solver = RK45(
                    make_fun(mm[s], pp[s]),
                    step * dt,
                    x.reshape(-1),
                    total * dt,
                    rtol=rtol,
                    atol=atol,
                )
            seg_end = (s + 1) * sps
            while step < seg_end:
                target_t = (step + 1) * dt
                while solver.t < target_t - tol and solver.status == "running":
                    solver.step()
                if solver.status == "failed" or solver.t < target_t - tol:
                    raise _Stop
                dense = solver.dense_output()
                while step < seg_end and (step + 1) * dt <= solver.t + tol:
                    xn = np.ascontiguousarray(
                        np.asarray(dense((step + 1) * dt)).reshape(n, k.NUM_STATES)
                    )
                    if not in_domain(xn):
                        raise _Stop
                    x = xn
                    step += 1
                    record(step, x)
    except _Stop:
        fill_from(step, x)
    return step


def simulate_waypoint_sequence(
    x0: ArrayLike,
    waypoints: Sequence[tuple[float, float, float]],
    v_set: float = 550.0,
    duration: float = 60.0,
    dt: float = DT,
    *,
    sample_dt: float = 1.0 / 30.0,
    capture_radius: float = 250.0,
    model: str = "morelli",
) -> tuple[Rollout, NDArray[np.int64]]:
    """The reference's waypoint autopilot for one aircraft, with its discrete waypoint index.

    Flies ``WAYPOINT`` toward waypoints[i] = (E, N, h) and switches to i + 1 when the
    slant range drops below ``capture_radius`` at a sample time (every
    ``sample_dt``, as the reference checks). After the last waypoint it flies the
    reference's "Done" mode (``REF_LEVEL`` at the last waypoint's altitude).

    Parameters
    ----------
    x0 : array_like, (16,)
    waypoints : sequence of (E, N, h)
    v_set : float
        Airspeed set point, ft/s (the reference uses 550).
    duration : float
        s, a whole number of samples.
    dt : float
        RK4 step; ``sample_dt`` must be a whole number of steps.
    sample_dt : float
        Period of the discrete mode checks, s.
    capture_radius : float
        ft.
    model : {"morelli", "stevens"}

    Returns
    -------
    rollout : Rollout
        With states recorded at every sample.
    waypoint_index : (M+1,) int64
        The waypoint index in force after the check at each sample.

    Raises
    ------
    InvalidArgument
        Bad input (as :func:`simulate_segments`), or an empty waypoint list.
    """
    func = "simulate_waypoint_sequence"
    wps = np.asarray(waypoints, dtype=np.float64)
    if (
        wps.ndim != 2
        or wps.shape[1] != 3
        or wps.shape[0] == 0
        or not np.isfinite(wps).all()
    ):
        raise InvalidArgument(
            f"{func}: waypoints must be a non-empty finite (M, 3) list, got {np.shape(waypoints)}"
        )
    xs, _ = as_rows(func, "x0", x0, k.NUM_STATES)
    if xs.shape[0] != 1:
        raise DimensionMismatch(
            f"{func}: x0 must be one aircraft (16,), got {xs.shape[0]} rows"
        )
    sps = _steps_for(func, sample_dt, dt)
    samples = _steps_for(func, duration, sample_dt)
    x = xs
    idx = 0
    states = [x[0].copy()]
    positions = [x[None, :, [k.PN, k.PE]].copy()]
    adms = [np.atleast_1d(admissible(x[0]))]
    index_hist = [0]

    def check(xx: NDArray[np.float64], i: int) -> int:
        if i < wps.shape[0]:
            d = wps[i] - np.array([xx[k.PE], xx[k.PN], xx[k.H]])
            if math.sqrt(float(d @ d)) < capture_radius:
                i += 1
        return i

    idx = check(x[0], idx)
    index_hist[0] = idx
    completed = 0
    for _ in range(samples):
        if idx < wps.shape[0]:
            mode = WAYPOINT
            prm = [wps[idx, 0], wps[idx, 1], wps[idx, 2], v_set]
        else:
            mode = REF_LEVEL
            prm = [wps[-1, 2], v_set, 0.0, 0.0]
        r = simulate_segments(
            x, [mode], [prm], sample_dt, dt, record_every=sps, model=model
        )
        positions.append(r.positions[1:])
        adms.append(r.admissible[1:, 0])
        completed += r.completed_steps
        x = np.ascontiguousarray(r.states[-1])
        states.append(x[0].copy())
        if not r.completed:
            # pad the remaining samples with the last good state, flagged
            remaining = (samples - len(states) + 1) * sps
            positions.append(
                np.repeat(x[None, :, [k.PN, k.PE]].reshape(1, 1, 2), remaining, axis=0)
            )
            adms.append(np.zeros(remaining, dtype=bool))
            states.extend([x[0].copy()] * (samples - len(states) + 1))
            index_hist.extend([idx] * (samples - len(index_hist) + 1))
            break
        idx = check(x[0], idx)
        index_hist.append(idx)
    st = np.array(states)[:, None, :]
    pos = np.concatenate(positions, axis=0)
    adm = np.concatenate([a.reshape(-1, 1) for a in adms], axis=0)
    step_times = np.arange(pos.shape[0], dtype=np.float64) * dt
    times = np.arange(st.shape[0], dtype=np.float64) * sample_dt
    for a in (st, pos, adm, step_times, times):
        a.setflags(write=False)
    return Rollout(st, times, pos, step_times, adm, completed, dt), np.array(
        index_hist, dtype=np.int64
    )
