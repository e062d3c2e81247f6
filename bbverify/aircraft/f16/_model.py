"""Scalar, per-aircraft F-16 model functions, compiled with numba.

This is the one implementation of the model. Every function here works on Python
floats (or on one aircraft's row of an array) and is decorated with
``numba.njit(cache=True)``; with ``NUMBA_DISABLE_JIT=1`` the very same source runs
as plain Python, which is how the tests check that compilation changes nothing.

Why scalar numba rather than numpy over (N, 16)
-----------------------------------------------
A numpy-batched derivative pays roughly a microsecond of dispatch per array
operation and the closed loop needs several hundred of them per evaluation, so a
fleet of 15 costs about as much as a fleet of 1 and both are slow (~1.5 ms per
evaluation here). Compiled scalar code costs about 0.3 us per aircraft per
evaluation. ``benchmarks/bench_f16.py`` times both on the same closed loop (its
numpy version is checked against this one to 1e-13): RK4 over the numpy-batched
model reaches ~21 / 60 / 300 simulated aircraft-seconds per second for 1 / 3 /
15 aircraft, the compiled kernel on one thread ~19000 / 17000-23000 / 23000-26000,
i.e. 80x to 900x faster at every fleet size we care about, so the scalar design
is kept.

Reference behaviour reproduced on purpose (quirks)
--------------------------------------------------
* Rate damping counted twice under Morelli: Morelli's polynomials already contain
  their rate derivatives, and the reference plant adds the Stevens ``dampp`` terms
  on top for either model (see ``plant_derivative``). Bit ``FIX_DOUBLE_DAMPING`` of
  ``flags`` turns the second count off under Morelli (not the default).
* Roll-rate integrator term: the low-level controller measures the stability roll
  rate as ``p cos(alpha - alpha_trim) + r sin(alpha - alpha_trim)``, with the
  *deviation* of alpha from trim in place of alpha (see ``closed_loop_row``). Bit
  ``FIX_PS_ALPHA`` uses alpha itself (not the default).
* The table lookups extrapolate linearly outside their breakpoints (they never
  clamp), and the thrust table replaces negative altitudes by 0.01 ft.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from bbverify.aircraft.f16 import _constants as k

__all__: list[str] = []

MODEL_MORELLI = 0
MODEL_STEVENS = 1
FIX_DOUBLE_DAMPING = 1
FIX_PS_ALPHA = 2

# numba freezes module-level arrays and tuples into the compiled code.
_CX = k.CX_TABLE
_CZ = k.CZ_TABLE
_CM = k.CM_TABLE
_CL = k.CL_TABLE
_CN = k.CN_TABLE
_DLDA = k.DLDA_TABLE
_DLDR = k.DLDR_TABLE
_DNDA = k.DNDA_TABLE
_DNDR = k.DNDR_TABLE
_DAMPP = k.DAMPP_TABLE
_T_IDLE = k.THRUST_IDLE
_T_MIL = k.THRUST_MIL
_T_MAX = k.THRUST_MAX
_MA = k.MORELLI_A
_MB = k.MORELLI_B
_MC = k.MORELLI_C
_MD = k.MORELLI_D
_ME = k.MORELLI_E
_MF = k.MORELLI_F
_MG = k.MORELLI_G
_MH = k.MORELLI_H
_MI = k.MORELLI_I
_MJ = k.MORELLI_J
_MK = k.MORELLI_K
_ML = k.MORELLI_L
_MM = k.MORELLI_M
_MN = k.MORELLI_N
_MO = k.MORELLI_O
_MP = k.MORELLI_P
_MQ = k.MORELLI_Q
_MR = k.MORELLI_R
_MS = k.MORELLI_S
_XEQ_ALPHA = float(k.XEQUIL[1])
_XEQ_BETA = float(k.XEQUIL[2])
_XEQ_P = float(k.XEQUIL[6])
_XEQ_Q = float(k.XEQUIL[7])
_XEQ_R = float(k.XEQUIL[8])
_UEQ0 = float(k.UEQUIL[0])
_UEQ1 = float(k.UEQUIL[1])
_UEQ2 = float(k.UEQUIL[2])
_UEQ3 = float(k.UEQUIL[3])
_KL = k.K_LQR


# ------------------------------------------------------------------ helpers
@njit(cache=True)
def _fix(v: float) -> int:
    """Round toward zero (MATLAB ``fix``), as the Stevens lookups do."""
    if v > 0.0:
        return math.floor(v)
    return math.ceil(v)


@njit(cache=True)
def _sign(v: float) -> float:
    if v < 0.0:
        return -1.0
    if v == 0.0:
        return 0.0
    return 1.0


@njit(cache=True)
def _alpha_cell(alpha_deg: float) -> tuple[int, int, float]:
    """Cell of the 5-deg alpha grid: (index, neighbour index, signed fraction).

    The neighbour is on the side of the fraction's sign; the end cells are reused
    outside the grid, which makes the lookup extrapolate linearly.
    """
    s = 0.2 * alpha_deg
    kk = _fix(s)
    if kk <= -2:
        kk = -1
    if kk >= 9:
        kk = 8
    da = s - kk
    ll = kk + _fix(1.1 * _sign(da))
    return kk + 2, ll + 2, da


@njit(cache=True)
def _el_cell(el_deg: float) -> tuple[int, int, float]:
    s = el_deg / 12.0
    m = _fix(s)
    if m <= -2:
        m = -1
    if m >= 2:
        m = 1
    de = s - m
    n = m + _fix(1.1 * _sign(de))
    return m + 2, n + 2, de


@njit(cache=True)
def _abs_beta_cell(beta_deg: float) -> tuple[int, int, float]:
    s = 0.2 * abs(beta_deg)
    m = _fix(s)
    if m == 0:
        m = 1
    if m >= 6:
        m = 5
    db = s - m
    n = m + _fix(1.1 * _sign(db))
    return m, n, db


@njit(cache=True)
def _beta_cell(beta_deg: float) -> tuple[int, int, float]:
    s = 0.1 * beta_deg
    m = _fix(s)
    if m <= -3:
        m = -2
    if m >= 3:
        m = 2
    db = s - m
    n = m + _fix(1.1 * _sign(db))
    return m + 3, n + 3, db


@njit(cache=True)
def _bilinear(
    a: np.ndarray, kk: int, ll: int, da: float, m: int, n: int, db: float
) -> float:
    t = a[kk, m]
    u = a[kk, n]
    v = t + abs(da) * (a[ll, m] - t)
    w = u + abs(da) * (a[ll, n] - u)
    return float(v + (w - v) * abs(db))


# ------------------------------------------------------- Stevens & Lewis tables
@njit(cache=True)
def stevens_cx(alpha_deg: float, el_deg: float) -> float:
    """Axial force coefficient CX(alpha, elevator), angles in degrees [SL]."""
    kk, ll, da = _alpha_cell(alpha_deg)
    m, n, de = _el_cell(el_deg)
    return _bilinear(_CX, kk, ll, da, m, n, de)


@njit(cache=True)
def stevens_cy(beta_deg: float, ail_deg: float, rdr_deg: float) -> float:
    """Side force coefficient CY(beta, aileron, rudder), degrees [SL]."""
    return -0.02 * beta_deg + 0.021 * (ail_deg / 20.0) + 0.086 * (rdr_deg / 30.0)


@njit(cache=True)
def stevens_cz(alpha_deg: float, beta_deg: float, el_deg: float) -> float:
    """Normal force coefficient CZ(alpha, beta, elevator), degrees [SL]."""
    kk, ll, da = _alpha_cell(alpha_deg)
    s = _CZ[kk] + abs(da) * (_CZ[ll] - _CZ[kk])
    return float(s * (1.0 - (beta_deg / 57.3) ** 2) - 0.19 * (el_deg / 25.0))


@njit(cache=True)
def stevens_cm(alpha_deg: float, el_deg: float) -> float:
    """Pitching moment coefficient CM(alpha, elevator), degrees [SL]."""
    kk, ll, da = _alpha_cell(alpha_deg)
    m, n, de = _el_cell(el_deg)
    return _bilinear(_CM, kk, ll, da, m, n, de)


@njit(cache=True)
def stevens_cl(alpha_deg: float, beta_deg: float) -> float:
    """Rolling moment coefficient CL(alpha, beta), odd in beta, degrees [SL]."""
    kk, ll, da = _alpha_cell(alpha_deg)
    m, n, db = _abs_beta_cell(beta_deg)
    return _bilinear(_CL, kk, ll, da, m, n, db) * _sign(beta_deg)


@njit(cache=True)
def stevens_cn(alpha_deg: float, beta_deg: float) -> float:
    """Yawing moment coefficient CN(alpha, beta), odd in beta, degrees [SL]."""
    kk, ll, da = _alpha_cell(alpha_deg)
    m, n, db = _abs_beta_cell(beta_deg)
    return _bilinear(_CN, kk, ll, da, m, n, db) * _sign(beta_deg)


@njit(cache=True)
def stevens_dlda(alpha_deg: float, beta_deg: float) -> float:
    """Rolling moment due to ailerons (per 20 deg), degrees [SL]."""
    kk, ll, da = _alpha_cell(alpha_deg)
    m, n, db = _beta_cell(beta_deg)
    return _bilinear(_DLDA, kk, ll, da, m, n, db)


@njit(cache=True)
def stevens_dldr(alpha_deg: float, beta_deg: float) -> float:
    """Rolling moment due to rudder (per 30 deg), degrees [SL]."""
    kk, ll, da = _alpha_cell(alpha_deg)
    m, n, db = _beta_cell(beta_deg)
    return _bilinear(_DLDR, kk, ll, da, m, n, db)


@njit(cache=True)
def stevens_dnda(alpha_deg: float, beta_deg: float) -> float:
    """Yawing moment due to ailerons (per 20 deg), degrees [SL]."""
    kk, ll, da = _alpha_cell(alpha_deg)
    m, n, db = _beta_cell(beta_deg)
    return _bilinear(_DNDA, kk, ll, da, m, n, db)


@njit(cache=True)
def stevens_dndr(alpha_deg: float, beta_deg: float) -> float:
    """Yawing moment due to rudder (per 30 deg), degrees [SL]."""
    kk, ll, da = _alpha_cell(alpha_deg)
    m, n, db = _beta_cell(beta_deg)
    return _bilinear(_DNDR, kk, ll, da, m, n, db)


@njit(cache=True)
def stevens_dampp(alpha_deg: float, out: np.ndarray) -> None:
    """Damping derivatives at alpha (deg) into ``out`` (9,) [SL].

    Order: CXq, CYr, CYp, CZq, Clr, Clp, Cmq, Cnr, Cnp.
    """
    kk, ll, da = _alpha_cell(alpha_deg)
    for i in range(9):
        out[i] = _DAMPP[kk, i] + abs(da) * (_DAMPP[ll, i] - _DAMPP[kk, i])


# ---------------------------------------------------------------- Morelli [M]
@njit(cache=True)
def morelli(
    alpha: float, beta: float, de: float, da: float, dr: float,
    p: float, q: float, r: float, cbar: float, b: float, vt: float,
    xcg: float, xcgref: float, out: np.ndarray,
) -> None:  # fmt: skip
    """Morelli's global polynomial F-16 model into ``out`` (6,): Cx, Cy, Cz, Cl, Cm, Cn.

    Angles in radians, rates in rad/s. The totals include Morelli's own rate terms
    with q-hat = q cbar / (2 vt), p-hat = p b / (2 vt), r-hat = r b / (2 vt).
    """
    phat = p * b / (2.0 * vt)
    qhat = q * cbar / (2.0 * vt)
    rhat = r * b / (2.0 * vt)
    a = alpha
    a2 = a * a
    a3 = a2 * a
    a4 = a3 * a
    a5 = a4 * a
    bb = beta
    b2 = bb * bb
    b3 = b2 * bb
    A, B, C, D, E, F, G, H = _MA, _MB, _MC, _MD, _ME, _MF, _MG, _MH
    I, J, K, L, M, N, O, P = _MI, _MJ, _MK, _ML, _MM, _MN, _MO, _MP
    Qc, Rc, Sc = _MQ, _MR, _MS
    cx0 = (
        A[0]
        + A[1] * a
        + A[2] * de * de
        + A[3] * de
        + A[4] * a * de
        + A[5] * a2
        + A[6] * a3
    )
    cxq = B[0] + B[1] * a + B[2] * a2 + B[3] * a3 + B[4] * a4
    cy0 = C[0] * bb + C[1] * da + C[2] * dr
    cyp = D[0] + D[1] * a + D[2] * a2 + D[3] * a3
    cyr = E[0] + E[1] * a + E[2] * a2 + E[3] * a3
    cz0 = (F[0] + F[1] * a + F[2] * a2 + F[3] * a3 + F[4] * a4) * (1.0 - b2) + F[5] * de
    czq = G[0] + G[1] * a + G[2] * a2 + G[3] * a3 + G[4] * a4
    cl0 = (
        H[0] * bb + H[1] * a * bb + H[2] * a2 * bb + H[3] * b2 + H[4] * a * b2
        + H[5] * a3 * bb + H[6] * a4 * bb + H[7] * a2 * b2
    )  # fmt: skip
    clp = I[0] + I[1] * a + I[2] * a2 + I[3] * a3
    clr = J[0] + J[1] * a + J[2] * a2 + J[3] * a3 + J[4] * a4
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
    cm0 = (
        M[0] + M[1] * a + M[2] * de + M[3] * a * de + M[4] * de * de
        + M[5] * a2 * de + M[6] * de * de * de + M[7] * a * de * de
    )  # fmt: skip
    cmq = N[0] + N[1] * a + N[2] * a2 + N[3] * a3 + N[4] * a4 + N[5] * a5
    cn0 = (
        O[0] * bb + O[1] * a * bb + O[2] * b2 + O[3] * a * b2 + O[4] * a2 * bb
        + O[5] * a2 * b2 + O[6] * a3 * bb
    )  # fmt: skip
    cnp = P[0] + P[1] * a + P[2] * a2 + P[3] * a3 + P[4] * a4
    cnr = Qc[0] + Qc[1] * a + Qc[2] * a2
    cnda = (
        Rc[0] + Rc[1] * a + Rc[2] * bb + Rc[3] * a * bb + Rc[4] * a2 * bb
        + Rc[5] * a3 * bb + Rc[6] * a2 + Rc[7] * a3 + Rc[8] * b3 + Rc[9] * a * b3
    )  # fmt: skip
    cndr = (
        Sc[0] + Sc[1] * a + Sc[2] * bb + Sc[3] * a * bb + Sc[4] * a2 * bb + Sc[5] * a2
    )
    cx = cx0 + cxq * qhat
    cy = cy0 + cyp * phat + cyr * rhat
    cz = cz0 + czq * qhat
    out[0] = cx
    out[1] = cy
    out[2] = cz
    out[3] = cl0 + clp * phat + clr * rhat + clda * da + cldr * dr
    out[4] = cm0 + cmq * qhat + cz * (xcgref - xcg)
    out[5] = (
        cn0
        + cnp * phat
        + cnr * rhat
        + cnda * da
        + cndr * dr
        - cy * (xcgref - xcg) * (cbar / b)
    )


# ----------------------------------------------------- air data and engine [SL]
@njit(cache=True)
def adc(vt: float, alt: float) -> tuple[float, float]:
    """Air-data computer: (Mach, dynamic pressure lbf/ft^2) at speed vt, altitude alt.

    Density 2.377e-3 (1 - 0.703e-5 h)^4.14 slug/ft^3 at every altitude; temperature
    519 (1 - 0.703e-5 h) R below 35000 ft and 390 R above [SL, pp. 63-65].
    """
    tfac = 1.0 - 0.703e-5 * alt
    if alt >= 35000.0:
        t = 390.0
    else:
        t = 519.0 * tfac
    rho = 2.377e-3 * tfac**4.14
    a = math.sqrt(1.4 * 1716.3 * t)
    return vt / a, 0.5 * rho * vt * vt


@njit(cache=True)
def tgear(thtl: float) -> float:
    """Commanded power (percent) from throttle (0..1) [SL]."""
    if thtl <= 0.77:
        return 64.94 * thtl
    return 217.38 * thtl - 117.38


@njit(cache=True)
def rtau(dp: float) -> float:
    """Reciprocal time constant of the power lag [SL]."""
    if dp <= 25.0:
        return 1.0
    if dp >= 50.0:
        return 0.1
    return 1.9 - 0.036 * dp


@njit(cache=True)
def pdot(p3: float, p1: float) -> float:
    """Power-lag derivative at current power p3 and commanded power p1 [SL]."""
    if p1 >= 50.0:
        if p3 >= 50.0:
            t = 5.0
            p2 = p1
        else:
            p2 = 60.0
            t = rtau(p2 - p3)
    else:
        if p3 >= 50.0:
            t = 5.0
            p2 = 40.0
        else:
            p2 = p1
            t = rtau(p2 - p3)
    return t * (p2 - p3)


@njit(cache=True)
def thrust(power: float, alt: float, rmach: float) -> float:
    """Engine thrust (lbf) from the idle/military/maximum tables [SL].

    Bilinear in altitude and Mach, extrapolated from the last interval above
    50000 ft and Mach 1.0; a negative altitude is replaced by 0.01 ft as in the
    reference.
    """
    if alt < 0.0:
        alt = 0.01
    h = 0.0001 * alt
    i = _fix(h)
    if i >= 5:
        i = 4
    dh = h - i
    rm = 5.0 * rmach
    m = _fix(rm)
    if m >= 5:
        m = 4
    elif m <= 0:
        m = 0
    dm = rm - m
    cdh = 1.0 - dh
    s = _T_MIL[i, m] * cdh + _T_MIL[i + 1, m] * dh
    t = _T_MIL[i, m + 1] * cdh + _T_MIL[i + 1, m + 1] * dh
    tmil = s + (t - s) * dm
    if power < 50.0:
        s = _T_IDLE[i, m] * cdh + _T_IDLE[i + 1, m] * dh
        t = _T_IDLE[i, m + 1] * cdh + _T_IDLE[i + 1, m + 1] * dh
        tidl = s + (t - s) * dm
        return float(tidl + (tmil - tidl) * power * 0.02)
    s = _T_MAX[i, m] * cdh + _T_MAX[i + 1, m] * dh
    t = _T_MAX[i, m + 1] * cdh + _T_MAX[i + 1, m + 1] * dh
    tmax = s + (t - s) * dm
    return float(tmil + (tmax - tmil) * (power - 50.0) * 0.02)


# ------------------------------------------------------------------- the plant
@njit(cache=True)
def plant_derivative(
    x: np.ndarray, u_deg: np.ndarray, model: int, flags: int, xd: np.ndarray,
    coef: np.ndarray, damp: np.ndarray,
) -> tuple[float, float, float, float]:  # fmt: skip
    """Open-loop 13-state derivative (Stevens & Lewis, Appendix A) into ``xd[:13]``.

    ``u_deg`` = throttle (0..1), elevator, aileron, rudder (deg). ``coef`` (6,) and
    ``damp`` (9,) are scratch arrays. Returns (Nz, Ny, az, ay) at the pilot station.
    """
    vt = x[0]
    alpha = x[1] * k.RTOD
    beta = x[2] * k.RTOD
    phi = x[3]
    theta = x[4]
    psi = x[5]
    p = x[6]
    q = x[7]
    r = x[8]
    alt = x[11]
    power = x[12]
    thtlc = u_deg[0]
    el = u_deg[1]
    ail = u_deg[2]
    rdr = u_deg[3]
    b = k.B_SPAN
    cbar = k.CBAR

    amach, qbar = adc(vt, alt)
    cpow = tgear(thtlc)
    xd[12] = pdot(power, cpow)
    t = thrust(power, alt, amach)
    dail = ail / 20.0
    drdr = rdr / 30.0

    if model == MODEL_STEVENS:
        cxt = stevens_cx(alpha, el)
        cyt = stevens_cy(beta, ail, rdr)
        czt = stevens_cz(alpha, beta, el)
        clt = (
            stevens_cl(alpha, beta)
            + stevens_dlda(alpha, beta) * dail
            + stevens_dldr(alpha, beta) * drdr
        )
        cmt = stevens_cm(alpha, el)
        cnt = (
            stevens_cn(alpha, beta)
            + stevens_dnda(alpha, beta) * dail
            + stevens_dndr(alpha, beta) * drdr
        )
    else:
        d2r = math.pi / 180.0
        morelli(
            alpha * d2r, beta * d2r, el * d2r, ail * d2r, rdr * d2r, p, q, r,
            cbar, b, vt, k.XCG, k.XCG_REF, coef,
        )  # fmt: skip
        cxt, cyt, czt, clt, cmt, cnt = (
            coef[0],
            coef[1],
            coef[2],
            coef[3],
            coef[4],
            coef[5],
        )

    # QUIRK (reference): the Stevens damping derivatives are added for either model,
    # so under Morelli the rate damping is counted twice. FIX_DOUBLE_DAMPING drops
    # the second count for Morelli.
    tvt = 0.5 / vt
    b2v = b * tvt
    cq = cbar * q * tvt
    if model == MODEL_STEVENS or (flags & FIX_DOUBLE_DAMPING) == 0:
        stevens_dampp(alpha, damp)
        cxt = cxt + cq * damp[0]
        cyt = cyt + b2v * (damp[1] * r + damp[2] * p)
        czt = czt + cq * damp[3]
        clt = clt + b2v * (damp[4] * r + damp[5] * p)
        cmt = cmt + cq * damp[6] + czt * (k.XCG_REF - k.XCG)
        cnt = (
            cnt
            + b2v * (damp[7] * r + damp[8] * p)
            - cyt * (k.XCG_REF - k.XCG) * cbar / b
        )
    else:
        cmt = cmt + czt * (k.XCG_REF - k.XCG)
        cnt = cnt - cyt * (k.XCG_REF - k.XCG) * cbar / b

    cbta = math.cos(x[2])
    u = vt * math.cos(x[1]) * cbta
    v = vt * math.sin(x[2])
    w = vt * math.sin(x[1]) * cbta
    sth = math.sin(theta)
    cth = math.cos(theta)
    sph = math.sin(phi)
    cph = math.cos(phi)
    spsi = math.sin(psi)
    cpsi = math.cos(psi)
    qs = qbar * k.S_WING
    qsb = qs * b
    rmqs = k.RMASS * qs
    gcth = k.G0 * cth
    qsph = q * sph
    ay = rmqs * cyt
    az = rmqs * czt

    udot = r * v - q * w - k.G0 * sth + k.RMASS * (qs * cxt + t)
    vdot = p * w - r * u + gcth * sph + ay
    wdot = q * u - p * v + gcth * cph + az
    dum = u * u + w * w
    xd[0] = (u * udot + v * vdot + w * wdot) / vt
    xd[1] = (u * wdot - w * udot) / dum
    xd[2] = (vt * vdot - v * xd[0]) * cbta / dum

    xd[3] = p + (sth / cth) * (qsph + r * cph)
    xd[4] = q * cph - r * sph
    xd[5] = (qsph + r * cph) / cth

    he = k.HENG
    xd[6] = (k.C2 * p + k.C1 * r + k.C4 * he) * q + qsb * (k.C3 * clt + k.C4 * cnt)
    xd[7] = (k.C5 * p - k.C7 * he) * r + k.C6 * (r * r - p * p) + qs * cbar * k.C7 * cmt
    xd[8] = (k.C8 * p - k.C2 * r + k.C9 * he) * q + qsb * (k.C4 * clt + k.C9 * cnt)

    t1 = sph * cpsi
    t2 = cph * sth
    t3 = sph * spsi
    s1 = cth * cpsi
    s2 = cth * spsi
    s3 = t1 * sth - cph * spsi
    s4 = t3 * sth + cph * cpsi
    s5 = sph * cth
    s6 = t2 * cpsi + t3
    s7 = t2 * spsi - t1
    s8 = cph * cth
    xd[9] = u * s1 + v * s3 + w * s6
    xd[10] = u * s2 + v * s4 + w * s7
    xd[11] = u * sth - v * s5 - w * s8

    # accelerations moved to the pilot station, 15 ft ahead of the cg
    az = az - k.XA_PILOT * xd[7]
    ay = ay + k.XA_PILOT * xd[8]
    nz = (-az / k.G0) - 1.0
    ny = ay / k.G0
    return nz, ny, az, ay


@njit(cache=True)
def surface_commands(x: np.ndarray, u_ref: np.ndarray, u_deg: np.ndarray) -> None:
    """LQR low-level controller: saturated surface commands (deg) into ``u_deg`` (4,).

    elevator, aileron, rudder = -K_lqr x_ctrl + trim surfaces, with
    x_ctrl = [alpha, q, int_Nz, beta, p, r, int_ps, int_Ny_r] (trim subtracted
    from the first six kinds of entry); throttle = u_ref[3] + trim throttle. Then
    throttle is clipped to [0, 1], elevator to +-25, aileron to +-21.5 and rudder
    to +-30 deg [H].
    """
    e0 = x[1] - _XEQ_ALPHA
    e1 = x[7] - _XEQ_Q
    e2 = x[13]
    e3 = x[2] - _XEQ_BETA
    e4 = x[6] - _XEQ_P
    e5 = x[8] - _XEQ_R
    e6 = x[14]
    e7 = x[15]
    for j in range(3):
        acc = (
            _KL[j, 0] * e0 + _KL[j, 1] * e1 + _KL[j, 2] * e2 + _KL[j, 3] * e3
            + _KL[j, 4] * e4 + _KL[j, 5] * e5 + _KL[j, 6] * e6 + _KL[j, 7] * e7
        )  # fmt: skip
        u_deg[j + 1] = -acc
    u_deg[0] = u_ref[3] + _UEQ0
    u_deg[1] += _UEQ1
    u_deg[2] += _UEQ2
    u_deg[3] += _UEQ3
    u_deg[0] = max(min(u_deg[0], k.THROTTLE_MAX), k.THROTTLE_MIN)
    u_deg[1] = max(min(u_deg[1], k.ELEVATOR_MAX_DEG), -k.ELEVATOR_MAX_DEG)
    u_deg[2] = max(min(u_deg[2], k.AILERON_MAX_DEG), -k.AILERON_MAX_DEG)
    u_deg[3] = max(min(u_deg[3], k.RUDDER_MAX_DEG), -k.RUDDER_MAX_DEG)


@njit(cache=True)
def closed_loop_row(
    x: np.ndarray, u_ref: np.ndarray, model: int, flags: int, xd: np.ndarray,
    u_deg: np.ndarray, coef: np.ndarray, damp: np.ndarray,
) -> tuple[float, float, float]:  # fmt: skip
    """Derivative of one LQR-controlled aircraft (16 states) into ``xd`` (16,).

    Returns (Nz, ps, Ny_r), the measured outputs that feed the integrators.
    ``u_deg`` (4,) receives the saturated surface commands; ``coef`` (6,) and
    ``damp`` (9,) are scratch space.
    """
    surface_commands(x, u_ref, u_deg)
    nz, ny, _az, _ay = plant_derivative(x, u_deg, model, flags, xd, coef, damp)
    # QUIRK (reference, "not v2" integrators): ps uses alpha's deviation from trim
    # where the stability-axis roll rate needs alpha itself. FIX_PS_ALPHA uses alpha.
    p_dev = x[6] - _XEQ_P
    r_dev = x[8] - _XEQ_R
    if flags & FIX_PS_ALPHA:
        a_ps = x[1]
    else:
        a_ps = x[1] - _XEQ_ALPHA
    ps = p_dev * math.cos(a_ps) + r_dev * math.sin(a_ps)
    ny_r = ny + r_dev
    xd[13] = nz - u_ref[0]
    xd[14] = ps - u_ref[1]
    xd[15] = ny_r - u_ref[2]
    return nz, ps, ny_r
