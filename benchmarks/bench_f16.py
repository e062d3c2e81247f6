"""Benchmark: simulated aircraft-seconds per wall second for F-16 fleets of 1, 3, 15.

Run on demand (never part of the test suite):

    /work/venv/bin/python benchmarks/bench_f16.py [--repeats 5] [--duration 60]

Contenders, all on the same closed loop (autopilot in the loop, Morelli model):

* ``rk4-numba``: ``bbverify.aircraft.f16.simulate`` (fixed-step RK4, dt = 1/30 s,
  the whole loop compiled), with its default ``parallel=None``: the aircraft
  spread over numba's threads (2 here) for 2 or more aircraft and at least 3000
  aircraft-steps, i.e. at 3 and 15 aircraft here;
* ``rk4-numba-1t``: the same with ``parallel=False`` (one thread; the numbers are
  bit-identical, only the speed differs);
* ``rk45-scipy``: scipy ``RK45`` (rtol 1e-3, atol 1e-6, the reference's setting)
  on our compiled closed-loop field (``integrator="rk45"``);
* ``rk45-pyloop``: scipy ``RK45`` (rtol 1e-3) whose right-hand side loops over
  the aircraft in Python, calling our public ``autopilot`` and ``derivative`` per
  aircraft: the structure of the reference's simulator (its 15-aircraft figure
  was ~7.8x real time, 117 aircraft-seconds per second);
* ``rk4-pyloop``: RK4 written in Python calling our compiled derivative and
  autopilot aircraft by aircraft (what a per-aircraft loop costs);
* ``rk4-numpy``: RK4 over a numpy-batched (N, 16) re-implementation of the same
  closed loop (defined below, checked against ours before timing), the design
  that the scalar numba kernels replaced.

Medians over ``--repeats`` runs, and ratios against the RK45 baseline measured in
the same run. The machine has 2 shared, noisy cores: read ratios, not absolutes
(the threaded figures in particular depend on whether the second core is free).

The issue's target is >= 30x the RK45 figure per aircraft-second at 15
aircraft. The last section prints why that is out of reach for RK4 at 1/30 s on
the same compiled field: RK45 at rtol 1e-3 needs fewer field evaluations for
60 s than RK4's 4 per step, so even an RK4 with zero overhead beyond its field
evaluations is bounded by their cost; the section measures that cost in a
compiled loop and prints the resulting ceiling.
"""

from __future__ import annotations

import argparse
import math
import statistics
import time
from collections.abc import Callable

import numpy as np
from numba import njit

import bbverify.aircraft.f16 as f16
from bbverify.aircraft.f16 import _constants as k
from bbverify.aircraft.f16 import _kernels


# ------------------------------------------------------------------ scenario
def fleet(n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """n aircraft on a 90000 ft circle facing its centre, 807 ft/s, 1000 ft; mixed modes."""
    x0 = np.empty((n, 16))
    modes = np.empty(n, dtype=np.int64)
    params = np.empty((n, f16.NUM_PARAMS))
    radius = 45000.0
    for i in range(n):
        ang = -math.pi / 2 + 2 * math.pi * i / n
        pe, pn = radius * math.cos(ang), radius * math.sin(ang)
        psi = math.atan2(-pe, -pn)  # heading toward the centre (0 = north, clockwise)
        x0[i] = f16.initial_state(807.0, 1000.0, psi, pn, pe)
        kind = i % 3
        if kind == 0:
            modes[i] = f16.WAYPOINT
            params[i] = [-pe * 2.0, -pn * 2.0, 1000.0, 807.0]
        elif kind == 1:
            modes[i] = f16.BANK_HOLD
            params[i] = [math.radians(-34.0), 1000.0, 807.0, 0.0]
        else:
            modes[i] = f16.STRAIGHT_LEVEL
            params[i] = [1000.0, 807.0, 0.0, 0.0]
    return x0, modes, params


# ------------------------------------------------- numpy-batched baseline model
def _np_alpha_cell(alpha_deg: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    s = 0.2 * alpha_deg
    kk = np.trunc(s).astype(np.int64)
    kk = np.clip(kk, -1, 8)
    da = s - kk
    ll = kk + np.trunc(1.1 * np.sign(da)).astype(np.int64)
    return kk + 2, ll + 2, da


def _np_thrust(power: np.ndarray, alt: np.ndarray, rmach: np.ndarray) -> np.ndarray:
    alt = np.where(alt < 0.0, 0.01, alt)
    h = 0.0001 * alt
    i = np.minimum(np.trunc(h).astype(np.int64), 4)
    dh = h - i
    rm = 5.0 * rmach
    m = np.clip(np.trunc(rm).astype(np.int64), 0, 4)
    dm = rm - m
    cdh = 1.0 - dh

    def interp(t: np.ndarray) -> np.ndarray:
        s = t[i, m] * cdh + t[i + 1, m] * dh
        u = t[i, m + 1] * cdh + t[i + 1, m + 1] * dh
        return s + (u - s) * dm

    tmil = interp(k.THRUST_MIL)
    tidl = interp(k.THRUST_IDLE)
    tmax = interp(k.THRUST_MAX)
    return np.where(
        power < 50.0,
        tidl + (tmil - tidl) * power * 0.02,
        tmil + (tmax - tmil) * (power - 50.0) * 0.02,
    )


def _np_pdot(p3: np.ndarray, p1: np.ndarray) -> np.ndarray:
    def rtau(dp: np.ndarray) -> np.ndarray:
        return np.where(dp <= 25.0, 1.0, np.where(dp >= 50.0, 0.1, 1.9 - 0.036 * dp))

    hi_cmd, hi_cur = p1 >= 50.0, p3 >= 50.0
    p2 = np.where(hi_cmd, np.where(hi_cur, p1, 60.0), np.where(hi_cur, 40.0, p1))
    t = np.where(hi_cur, 5.0, rtau(p2 - p3))
    return t * (p2 - p3)


def _np_morelli(a, bb, de, da, dr, p, q, r, vt):
    c = k.MORELLI_COEFFICIENTS
    cbar, b = k.CBAR, k.B_SPAN
    phat, qhat, rhat = p * b / (2 * vt), q * cbar / (2 * vt), r * b / (2 * vt)

    def poly(name: str, v: np.ndarray) -> np.ndarray:
        co = c[name]
        out = np.zeros_like(v)
        for j in range(len(co) - 1, -1, -1):
            out = out * v + co[j]
        return out

    A, F, H, K, L, M, O, R, S = (c[x] for x in "afhklmors")
    a2, a3, b2 = a * a, a * a * a, bb * bb
    cx0 = (
        A[0]
        + A[1] * a
        + A[2] * de**2
        + A[3] * de
        + A[4] * a * de
        + A[5] * a2
        + A[6] * a3
    )
    cy0 = c["c"][0] * bb + c["c"][1] * da + c["c"][2] * dr
    cz0 = (F[0] + F[1] * a + F[2] * a2 + F[3] * a3 + F[4] * a2 * a2) * (1 - b2) + F[
        5
    ] * de
    cl0 = (H[0] * bb + H[1] * a * bb + H[2] * a2 * bb + H[3] * b2 + H[4] * a * b2 + H[5] * a3 * bb
           + H[6] * a2 * a2 * bb + H[7] * a2 * b2)  # fmt: skip
    clda = (
        K[0]
        + K[1] * a
        + K[2] * bb
        + K[3] * a2
        + K[4] * a * bb
        + K[5] * a2 * bb
        + K[6] * a3
    )
    cldr = (
        L[0]
        + L[1] * a
        + L[2] * bb
        + L[3] * a * bb
        + L[4] * a2 * bb
        + L[5] * a3 * bb
        + L[6] * b2
    )
    cm0 = (M[0] + M[1] * a + M[2] * de + M[3] * a * de + M[4] * de**2 + M[5] * a2 * de + M[6] * de**3
           + M[7] * a * de**2)  # fmt: skip
    cn0 = (
        O[0] * bb
        + O[1] * a * bb
        + O[2] * b2
        + O[3] * a * b2
        + O[4] * a2 * bb
        + O[5] * a2 * b2
        + O[6] * a3 * bb
    )
    cnda = (R[0] + R[1] * a + R[2] * bb + R[3] * a * bb + R[4] * a2 * bb + R[5] * a3 * bb + R[6] * a2
            + R[7] * a3 + R[8] * b2 * bb + R[9] * a * b2 * bb)  # fmt: skip
    cndr = S[0] + S[1] * a + S[2] * bb + S[3] * a * bb + S[4] * a2 * bb + S[5] * a2
    cx = cx0 + poly("b", a) * qhat
    cy = cy0 + poly("d", a) * phat + poly("e", a) * rhat
    cz = cz0 + poly("g", a) * qhat
    cl = cl0 + poly("i", a) * phat + poly("j", a) * rhat + clda * da + cldr * dr
    cm = cm0 + poly("n", a) * qhat
    cn = cn0 + poly("p", a) * phat + poly("q", a) * rhat + cnda * da + cndr * dr
    return cx, cy, cz, cl, cm, cn


def np_closed_loop(x: np.ndarray, u_ref: np.ndarray) -> np.ndarray:
    """Numpy-batched closed-loop derivative (Morelli, reference quirks), (N, 16)."""
    xe = k.XEQUIL
    e = np.stack([x[:, 1] - xe[1], x[:, 7] - xe[7], x[:, 13], x[:, 2] - xe[2], x[:, 6] - xe[6],
                  x[:, 8] - xe[8], x[:, 14], x[:, 15]], axis=1)  # fmt: skip
    surf = -(e @ k.K_LQR.T) + k.UEQUIL[1:]
    thr = np.clip(u_ref[:, 3] + k.UEQUIL[0], 0.0, 1.0)
    el = np.clip(surf[:, 0], -25.0, 25.0)
    ail = np.clip(surf[:, 1], -21.5, 21.5)
    rdr = np.clip(surf[:, 2], -30.0, 30.0)
    vt, alpha_r, beta_r, phi, theta, psi, p, q, r = (x[:, j] for j in range(9))
    alt, power = x[:, 11], x[:, 12]
    alpha, beta = alpha_r * k.RTOD, beta_r * k.RTOD
    tfac = 1.0 - 0.703e-5 * alt
    temp = np.where(alt >= 35000.0, 390.0, 519.0 * tfac)
    amach = vt / np.sqrt(1.4 * 1716.3 * temp)
    qbar = 0.5 * 2.377e-3 * tfac**4.14 * vt * vt
    cpow = np.where(thr <= 0.77, 64.94 * thr, 217.38 * thr - 117.38)
    xd = np.empty_like(x)
    xd[:, 12] = _np_pdot(power, cpow)
    t = _np_thrust(power, alt, amach)
    d2r = math.pi / 180.0
    cxt, cyt, czt, clt, cmt, cnt = _np_morelli(
        alpha * d2r, beta * d2r, el * d2r, ail * d2r, rdr * d2r, p, q, r, vt
    )
    kk, ll, da = _np_alpha_cell(alpha)
    d = k.DAMPP_TABLE[kk] + np.abs(da)[:, None] * (
        k.DAMPP_TABLE[ll] - k.DAMPP_TABLE[kk]
    )
    tvt = 0.5 / vt
    b2v = k.B_SPAN * tvt
    cq = k.CBAR * q * tvt
    cxt = cxt + cq * d[:, 0]
    cyt = cyt + b2v * (d[:, 1] * r + d[:, 2] * p)
    czt = czt + cq * d[:, 3]
    clt = clt + b2v * (d[:, 4] * r + d[:, 5] * p)
    cmt = cmt + cq * d[:, 6]
    cnt = cnt + b2v * (d[:, 7] * r + d[:, 8] * p)
    cbta = np.cos(beta_r)
    u, v, w = (
        vt * np.cos(alpha_r) * cbta,
        vt * np.sin(beta_r),
        vt * np.sin(alpha_r) * cbta,
    )
    sth, cth, sph, cph, spsi, cpsi = (
        np.sin(theta),
        np.cos(theta),
        np.sin(phi),
        np.cos(phi),
        np.sin(psi),
        np.cos(psi),
    )
    qs = qbar * k.S_WING
    qsb = qs * k.B_SPAN
    rmqs = k.RMASS * qs
    ay, az = rmqs * cyt, rmqs * czt
    udot = r * v - q * w - k.G0 * sth + k.RMASS * (qs * cxt + t)
    vdot = p * w - r * u + k.G0 * cth * sph + ay
    wdot = q * u - p * v + k.G0 * cth * cph + az
    dum = u * u + w * w
    xd[:, 0] = (u * udot + v * vdot + w * wdot) / vt
    xd[:, 1] = (u * wdot - w * udot) / dum
    xd[:, 2] = (vt * vdot - v * xd[:, 0]) * cbta / dum
    xd[:, 3] = p + (sth / cth) * (q * sph + r * cph)
    xd[:, 4] = q * cph - r * sph
    xd[:, 5] = (q * sph + r * cph) / cth
    he = k.HENG
    xd[:, 6] = (k.C2 * p + k.C1 * r + k.C4 * he) * q + qsb * (k.C3 * clt + k.C4 * cnt)
    xd[:, 7] = (
        (k.C5 * p - k.C7 * he) * r + k.C6 * (r * r - p * p) + qs * k.CBAR * k.C7 * cmt
    )
    xd[:, 8] = (k.C8 * p - k.C2 * r + k.C9 * he) * q + qsb * (k.C4 * clt + k.C9 * cnt)
    t1, t2, t3 = sph * cpsi, cph * sth, sph * spsi
    xd[:, 9] = u * cth * cpsi + v * (t1 * sth - cph * spsi) + w * (t2 * cpsi + t3)
    xd[:, 10] = u * cth * spsi + v * (t3 * sth + cph * cpsi) + w * (t2 * spsi - t1)
    xd[:, 11] = u * sth - v * sph * cth - w * cph * cth
    az = az - k.XA_PILOT * xd[:, 7]
    ay = ay + k.XA_PILOT * xd[:, 8]
    nz, ny = -az / k.G0 - 1.0, ay / k.G0
    a_ps = x[:, 1] - xe[1]
    ps = (p - xe[6]) * np.cos(a_ps) + (r - xe[8]) * np.sin(a_ps)
    xd[:, 13] = nz - u_ref[:, 0]
    xd[:, 14] = ps - u_ref[:, 1]
    xd[:, 15] = ny + (r - xe[8]) - u_ref[:, 2]
    return xd


def np_autopilot(x: np.ndarray, modes: np.ndarray, params: np.ndarray) -> np.ndarray:
    """Numpy autopilot for the benchmark's modes (WAYPOINT, BANK_HOLD, STRAIGHT_LEVEL)."""
    wp = modes == f16.WAYPOINT
    phi_cmd = np.where(modes == f16.BANK_HOLD, params[:, 0], 0.0)
    two_pi = 2 * math.pi

    def wrap(a: np.ndarray) -> np.ndarray:
        m = np.mod(a, two_pi)
        return np.where(m >= math.pi, m - two_pi, m)

    psi_cmd = wrap(
        math.pi / 2 - np.arctan2(params[:, 1] - x[:, 9], params[:, 0] - x[:, 10])
    )
    phi_wp = wrap(psi_cmd - wrap(x[:, 5])) * 5.0 - x[:, 8] * 0.5
    phi_cmd = np.clip(
        np.where(wp, phi_wp, phi_cmd), -math.radians(65), math.radians(65)
    )
    h_set = np.where(
        wp,
        params[:, 2],
        params[:, 1] * (modes == f16.BANK_HOLD)
        + params[:, 0] * (modes == f16.STRAIGHT_LEVEL),
    )
    v_set = np.where(
        wp,
        params[:, 3],
        params[:, 2] * (modes == f16.BANK_HOLD)
        + params[:, 1] * (modes == f16.STRAIGHT_LEVEL),
    )
    al, be, ph, th = x[:, 1], x[:, 2], x[:, 3], x[:, 4]
    gamma = np.arcsin(np.clip((np.cos(al) * np.sin(th) - np.sin(al) * np.cos(th) * np.cos(ph)) * np.cos(be)
                              - np.cos(th) * np.sin(ph) * np.sin(be), -1, 1))  # fmt: skip
    nz_alt = 0.005 * (h_set - x[:, 11]) - 0.02 * x[:, 0] * np.sin(gamma)
    nz = nz_alt + np.where(ph != 0.0, 1.0 / np.cos(ph) - 1.0, 0.0)
    nz = np.where(
        (h_set - x[:, 11] <= 0.0) & (np.abs(ph) >= math.radians(15)),
        np.maximum(0.0, nz),
        nz,
    )
    u = np.empty((x.shape[0], 4))
    u[:, 0] = np.clip(nz, -1.0, 4.0)
    u[:, 1] = (phi_cmd - ph) * 0.75 - x[:, 6] * 0.5
    u[:, 2] = 0.0
    u[:, 3] = np.clip(0.25 * (v_set - x[:, 0]), 0.0, 1.0)
    return u


def _rk4(f: Callable[[np.ndarray], np.ndarray], x: np.ndarray, duration: float) -> np.ndarray:
    """Classic RK4 at the model's step ``f16.DT`` for ``duration`` seconds."""
    dt = f16.DT
    for _ in range(round(duration / dt)):
        k1 = f(x)
        k2 = f(x + 0.5 * dt * k1)
        k3 = f(x + 0.5 * dt * k2)
        k4 = f(x + dt * k3)
        x = x + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
    return x


def np_rk4(
    x0: np.ndarray, modes: np.ndarray, params: np.ndarray, duration: float
) -> np.ndarray:
    def f(y: np.ndarray) -> np.ndarray:
        return np_closed_loop(y, np_autopilot(y, modes, params))

    return _rk4(f, x0, duration)


def py_loop_rk45(
    x0: np.ndarray, modes: np.ndarray, params: np.ndarray, duration: float
) -> np.ndarray:
    """scipy RK45 (rtol 1e-3) with a per-aircraft Python loop of the public API as RHS."""
    from scipy.integrate import solve_ivp

    n = x0.shape[0]

    def fun(_t: float, y: np.ndarray) -> np.ndarray:
        ys = y.reshape(n, 16)
        out = np.empty_like(ys)
        for i in range(n):
            u = f16.autopilot(ys[i], modes[i : i + 1], params[i : i + 1])
            out[i] = f16.derivative(ys[i], u)
        return out.reshape(-1)

    sol = solve_ivp(
        fun, (0.0, duration), x0.reshape(-1), method="RK45", rtol=1e-3, atol=1e-6
    )
    return sol.y[:, -1].reshape(n, 16)


def py_loop_rk4(
    x0: np.ndarray, modes: np.ndarray, params: np.ndarray, duration: float
) -> np.ndarray:
    """RK4 in Python, compiled derivative and autopilot called aircraft by aircraft."""
    n = x0.shape[0]
    u = np.empty((1, 4))
    ext = np.empty((1, 10))

    def f(y: np.ndarray) -> np.ndarray:
        out = np.empty_like(y)
        for i in range(n):
            row = y[i : i + 1]
            _kernels.autopilot_batch(row, modes[i : i + 1], params[i : i + 1], u)
            _kernels.derivative_batch(row, u, 0, 0, out[i : i + 1], ext)
        return out

    return _rk4(f, x0, duration)


@njit(cache=True)
def field_evaluations(
    x: np.ndarray, modes: np.ndarray, params: np.ndarray, count: int
) -> float:
    """``count`` compiled evaluations of the fleet field at x (no integrator around them)."""
    out = np.empty_like(x)
    u = np.empty(4)
    u_deg = np.empty(4)
    coef = np.empty(6)
    damp = np.empty(9)
    acc = 0.0
    for _ in range(count):
        _kernels._closed_loop_field(x, modes, params, 0, 0, out, u, u_deg, coef, damp)
        acc += out[0, 0]
    return acc


def rk45_field_evaluations(
    x0: np.ndarray, modes: np.ndarray, params: np.ndarray, duration: float
) -> int:
    """Number of fleet-field evaluations that ``integrator="rk45"`` makes."""
    calls = [0]
    original = _kernels.closed_loop_batch

    def counting(*args: object) -> None:
        calls[0] += 1
        original(*args)

    _kernels.closed_loop_batch = counting  # type: ignore[assignment]
    try:
        f16.simulate(x0, modes, params, duration, integrator="rk45")
    finally:
        _kernels.closed_loop_batch = original
    return calls[0]


# ----------------------------------------------------------------- harness
def median_time(fn: Callable[[], object], repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument(
        "--duration", type=float, default=60.0, help="simulated seconds per run"
    )
    ap.add_argument("--slow-duration", type=float, default=10.0,
                    help="simulated seconds for the Python-loop and numpy contenders")  # fmt: skip
    args = ap.parse_args()

    t0 = time.perf_counter()
    x0, modes, params = fleet(3)
    f16.simulate(x0, modes, params, 2.0)
    f16.simulate(x0, modes, params, 2.0, integrator="rk45")
    print(f"warm-up (import cache / JIT) {time.perf_counter() - t0:.2f} s")

    # the numpy baseline must compute the same thing
    x0, modes, params = fleet(15)
    ref = f16.derivative(x0, f16.autopilot(x0, modes, params))
    mine = np_closed_loop(x0, np_autopilot(x0, modes, params))
    print(
        f"numpy baseline vs model: max |dxdt| difference {np.abs(mine - ref).max():.2e}"
    )

    dur, slow = args.duration, args.slow_duration
    print(f"\nsimulated aircraft-seconds per wall second (median of {args.repeats}); "
          f"rk4/rk45 over {dur:g} s, pyloop/numpy over {slow:g} s")  # fmt: skip
    header = (
        f"{'N':>3} {'contender':>13} {'wall [ms]':>10} {'ac-s/s':>10} {'x RK45':>8}"
    )
    print(header)
    print("-" * len(header))
    summary: dict[int, dict[str, float]] = {}
    walls15_rk45 = walls15_1t = math.nan
    for n in (1, 3, 15):
        x0, modes, params = fleet(n)

        def run_numba(x0=x0, modes=modes, params=params) -> object:
            return f16.simulate(x0, modes, params, dur)

        def run_numba_1t(x0=x0, modes=modes, params=params) -> object:
            return f16.simulate(x0, modes, params, dur, parallel=False)

        def run_rk45(x0=x0, modes=modes, params=params) -> object:
            return f16.simulate(x0, modes, params, dur, integrator="rk45")

        def run_rk45_pyloop(x0=x0, modes=modes, params=params) -> object:
            return py_loop_rk45(x0, modes, params, slow)

        def run_pyloop(x0=x0, modes=modes, params=params) -> object:
            return py_loop_rk4(x0, modes, params, slow)

        def run_numpy(x0=x0, modes=modes, params=params) -> object:
            return np_rk4(x0, modes, params, slow)

        runs = {
            "rk4-numba": (run_numba, dur),
            "rk4-numba-1t": (run_numba_1t, dur),
            "rk45-scipy": (run_rk45, dur),
            "rk45-pyloop": (run_rk45_pyloop, slow),
            "rk4-pyloop": (run_pyloop, slow),
            "rk4-numpy": (run_numpy, slow),
        }
        rates = {}
        walls = {}
        for name, (fn, d) in runs.items():
            reps = (
                args.repeats
                if name in ("rk4-numba", "rk4-numba-1t", "rk45-scipy")
                else max(1, args.repeats // 2)
            )
            w = median_time(fn, reps)
            walls[name] = w
            rates[name] = n * d / w
        for name in runs:
            print(f"{n:>3} {name:>13} {walls[name] * 1e3:>10.1f} {rates[name]:>10.0f} "
                  f"{rates[name] / rates['rk45-scipy']:>8.1f}")  # fmt: skip

        summary[n] = rates
        if n == 15:
            walls15_rk45 = walls["rk45-scipy"]
            walls15_1t = walls["rk4-numba-1t"]

    r15 = summary[15]
    base = r15["rk45-scipy"]
    print("\nat 15 aircraft, aircraft-seconds per second relative to each baseline:")
    for name in ("rk4-numba", "rk4-numba-1t"):
        print(
            f"  {name:>13}: {r15[name] / base:6.1f}x rk45-scipy (compiled field),"
            f" {r15[name] / r15['rk45-pyloop']:5.0f}x rk45-pyloop,"
            f" {r15[name] / r15['rk4-pyloop']:4.1f}x rk4-pyloop,"
            f" {r15[name] / r15['rk4-numpy']:4.0f}x rk4-numpy,"
            f" {r15[name] / 117.0:4.0f}x the reference's quoted 117 aircraft-s/s"
        )
    best = max(r15["rk4-numba"], r15["rk4-numba-1t"]) / base
    print(f"  target >= 30x rk45-scipy: {'MET' if best >= 30 else 'NOT MET'} "
          f"(best {best:.1f}x; >= 30x on the compiled-field reading needs {dur:g} s of 15 aircraft "
          f"in {walls15_rk45 * 1e3 / 30:.1f} ms)")  # fmt: skip

    # why: field evaluations. RK4 at dt makes 4 per step; RK45 (rtol 1e-3) fewer.
    x0, modes, params = fleet(15)
    n_rk45 = rk45_field_evaluations(x0, modes, params, dur)
    n_rk4 = 4 * round(dur / f16.DT)
    field_evaluations(x0, modes, params, 10)
    w_field = median_time(
        lambda: field_evaluations(x0, modes, params, n_rk4), args.repeats
    )
    per_eval = {
        "rk45-scipy (all costs)": walls15_rk45 / (15 * n_rk45),
        "rk4-numba-1t (all costs)": walls15_1t / (15 * n_rk4),
        "the field alone": w_field / (15 * n_rk4),
        "needed for 30x": walls15_rk45 / 30 / (15 * n_rk4),
    }
    print(f"  field evaluations for {dur:g} s of 15 aircraft: RK45 {n_rk45}, RK4 {n_rk4}"
          " (4 per step); wall time per aircraft and evaluation:")  # fmt: skip
    for label, v in per_eval.items():
        print(f"    {label:>25}: {v * 1e9:6.0f} ns")
    print(f"  so even with zero integrator overhead one-thread RK4 at dt = 1/30 s is at most "
          f"{walls15_rk45 / w_field:.1f}x rk45-scipy (times the thread count with ideal threads); "
          f"30x needs a derivative ~{w_field / (walls15_rk45 / 30):.0f}x cheaper than ours, "
          "or fewer evaluations (a larger step: see the accuracy and stability table in "
          "bbverify/aircraft/f16/simulate.py)")  # fmt: skip

    # the headline: a 60 s, 15-aircraft rollout with modes changing every 2 s
    x0, modes, params = fleet(15)
    seg_modes = np.stack([modes] * 30)
    seg_params = np.stack([params] * 30)
    seg_params[1::2, :, 0] = np.where(
        modes == f16.BANK_HOLD, math.radians(34.0), seg_params[1::2, :, 0]
    )
    for label, par in (("default (threads)", None), ("one thread", False)):
        w = median_time(
            lambda par=par: f16.simulate_segments(
                x0, seg_modes, seg_params, 2.0, parallel=par
            ),
            args.repeats,
        )
        print(f"\nheadline, {label}: 60 s of 15 aircraft, 30 segments of 2 s, RK4 dt = 1/30 s: "
              f"{w * 1e3:.1f} ms ({15 * 60 / w:.0f} aircraft-s/s, {60 / w:.0f}x real time for the fleet)")  # fmt: skip


if __name__ == "__main__":
    main()
