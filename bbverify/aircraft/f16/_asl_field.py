"""The STRAIGHT-mode closed loop of one F-16 on the 13 reduced states, generic in its numbers.

The same source evaluates on Python floats (where it reproduces the numba model
``_kernels._closed_loop_field`` for ``MODE_STRAIGHT_LEVEL``, default Morelli model
and default flags, to the last bits: ``tests/asl/test_asl_field.py``) and on
:class:`~bbverify.aircraft.f16._interval.Iv` (where it encloses the real-arithmetic
field and its Jacobian over a box). The expressions follow ``_model`` and
``_kernels`` operation by operation, in the same order, so that the float path
rounds exactly as the compiled model does.

Reduced state (13,): ``REDUCED`` = indices of VT, ALPHA, BETA, PHI, THETA, P, Q,
R, H, POW, INT_NZ, INT_PS, INT_NY_R in the 16-state layout. PSI, PN and PE do not
enter these 13 derivatives (they appear only in pn-dot, pe-dot and psi-dot): the
functions below do not even take them.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

from bbverify.aircraft.f16 import _constants as k
from bbverify.aircraft.f16._interval import (
    Iv,
    UndecidedBranch,
    decide_ge,
    decide_gt,
    fmax,
    fmin,
)

__all__ = [
    "LATERAL",
    "LONGITUDINAL",
    "REDUCED",
    "StraightTerms",
    "straight_level_terms",
]

Num = float | Iv

#: Indices of the reduced states in the 16-state layout.
REDUCED: tuple[int, ...] = (0, 1, 2, 3, 4, 6, 7, 8, 11, 12, 13, 14, 15)
#: Positions (in the reduced vector) of the longitudinal and lateral states.
LONGITUDINAL: tuple[int, ...] = (0, 1, 4, 6, 8, 9, 10)  # vt alpha theta q h pow int_nz
LATERAL: tuple[int, ...] = (2, 3, 5, 7, 11, 12)  # beta phi p r int_ps int_ny

_MAX_BANK = math.radians(65.0)
_DESCENT_BANK = math.radians(15.0)
_XEQ_ALPHA = float(k.XEQUIL[1])
_XEQ_BETA = float(k.XEQUIL[2])
_XEQ_P = float(k.XEQUIL[6])
_XEQ_Q = float(k.XEQUIL[7])
_XEQ_R = float(k.XEQUIL[8])
_UEQ = [float(v) for v in k.UEQUIL]
_KL = [[float(v) for v in row] for row in k.K_LQR]
_DAMPP = [[float(v) for v in row] for row in k.DAMPP_TABLE]
_T_IDLE = [[float(v) for v in row] for row in k.THRUST_IDLE]
_T_MIL = [[float(v) for v in row] for row in k.THRUST_MIL]
_T_MAX = [[float(v) for v in row] for row in k.THRUST_MAX]


def _f(name: str) -> list[float]:
    return [float(v) for v in getattr(k, name)]


_MA, _MB, _MC, _MD, _ME, _MF = _f("MORELLI_A"), _f("MORELLI_B"), _f("MORELLI_C"), _f("MORELLI_D"), _f("MORELLI_E"), _f("MORELLI_F")  # fmt: skip
_MG, _MH, _MI, _MJ, _MK, _ML = _f("MORELLI_G"), _f("MORELLI_H"), _f("MORELLI_I"), _f("MORELLI_J"), _f("MORELLI_K"), _f("MORELLI_L")  # fmt: skip
_MM, _MN, _MO, _MP, _MQ, _MR, _MS = _f("MORELLI_M"), _f("MORELLI_N"), _f("MORELLI_O"), _f("MORELLI_P"), _f("MORELLI_Q"), _f("MORELLI_R"), _f("MORELLI_S")  # fmt: skip


# ------------------------------------------------------------------ dispatch
def _sin(v: Num) -> Num:
    return v.sin() if isinstance(v, Iv) else math.sin(v)


def _cos(v: Num) -> Num:
    return v.cos() if isinstance(v, Iv) else math.cos(v)


def _sqrt(v: Num) -> Num:
    return v.sqrt() if isinstance(v, Iv) else math.sqrt(v)


def _abs_lt(v: Num, c: float) -> bool:
    """|v| < c, decided on the whole interval (else UndecidedBranch)."""
    if isinstance(v, Iv):
        if v.mag() < c:
            return True
        if min(abs(v.lo), abs(v.hi)) >= c and not v.contains(0.0):
            return False
        raise UndecidedBranch(f"|x| < {c!r} undecided on [{v.lo!r}, {v.hi!r}]")
    return abs(v) < c


def _fix(v: float) -> int:
    return math.floor(v) if v > 0.0 else math.ceil(v)


def _pieces(
    v: Num, cell: Callable[[float], int], edges: Callable[[int], tuple[float, float]]
) -> list[tuple[int, Num]]:
    """Cells of a piecewise formula met by v: (cell index, v restricted to that cell).

    ``cell(s)`` is the model's own cell choice at a float s, ``edges(i)`` the closed
    range of s where cell i is used. A float gives its one cell; an interval gives
    every cell between the cells of its end points, each with the interval cut to
    that cell (the formulas are continuous across cells, so the hull of the
    pieces encloses the function over the whole interval).
    """
    if not isinstance(v, Iv):
        return [(cell(v), v)]
    i0, i1 = cell(v.lo), cell(v.hi)
    out: list[tuple[int, Num]] = []
    for i in range(min(i0, i1), max(i0, i1) + 1):
        a, b = edges(i)
        if b < v.lo or a > v.hi:
            continue
        out.append((i, v.restrict(a, b)))
    return out


def _hull(vals: Sequence[Num]) -> Num:
    first = vals[0]
    if not isinstance(first, Iv):
        return first
    acc = first
    for w in vals[1:]:
        if isinstance(w, Iv):  # every piece has the input's type
            acc = acc.hull(w)
    return acc


# ------------------------------------------------------------------ tables
def _alpha_cell(s: float) -> int:
    kk = _fix(s)
    if kk <= -2:
        kk = -1
    if kk >= 9:
        kk = 8
    return kk


def _dampp_float(s: float, j: int) -> float:
    """The model's own formula T[kk] + |da| (T[ll] - T[kk]) at a float s = alpha_deg / 5."""
    kk = _alpha_cell(s)
    da = s - kk
    sg = -1.0 if da < 0.0 else (0.0 if da == 0.0 else 1.0)
    ll = kk + _fix(1.1 * sg)
    t0 = _DAMPP[kk + 2][j]
    return t0 + abs(da) * (_DAMPP[ll + 2][j] - t0)


def _dampp(alpha_deg: Num, j: int) -> Num:
    if not isinstance(alpha_deg, Iv):
        return _dampp_float(0.2 * alpha_deg, j)
    s = alpha_deg * 0.2
    # linear pieces between integer nodes -2..9, extended beyond both ends
    node_lo, node_hi = math.floor(s.lo), math.floor(s.hi)
    node_lo = min(max(node_lo, -2), 8)
    node_hi = min(max(node_hi, -2), 8)
    vals: list[Num] = []
    for nd in range(node_lo, node_hi + 1):
        a = -math.inf if nd == -2 else float(nd)
        b = math.inf if nd == 8 else float(nd + 1)
        if b < s.lo or a > s.hi:
            continue
        piece = s.restrict(a, b)
        t_lo, t_hi = _DAMPP[nd + 2][j], _DAMPP[nd + 3][j]
        vals.append((piece - float(nd)) * (t_hi - t_lo) + t_lo)
    return _hull(vals)


def _thrust_cells_h(h: float) -> int:
    i = _fix(h)
    return 4 if i >= 5 else i


def _thrust_cells_m(rm: float) -> int:
    m = _fix(rm)
    if m >= 5:
        return 4
    return max(m, 0)


def _edges_h(i: int) -> tuple[float, float]:
    return (float(i), math.inf if i == 4 else float(i + 1))


def _edges_m(m: int) -> tuple[float, float]:
    return (-math.inf if m == 0 else float(m), math.inf if m == 4 else float(m + 1))


def _thrust(power: Num, alt: Num, rmach: Num) -> Num:
    if not decide_ge(alt, 0.0):
        alt = 0.01
    h = 0.0001 * alt
    rm = 5.0 * rmach
    low_power = not decide_ge(power, 50.0)
    vals: list[Num] = []
    for i, hh in _pieces(h, _thrust_cells_h, _edges_h):
        for m, rr in _pieces(rm, _thrust_cells_m, _edges_m):
            dh = hh - float(i)
            dm = rr - float(m)
            cdh = 1.0 - dh
            s = _T_MIL[i][m] * cdh + _T_MIL[i + 1][m] * dh
            t = _T_MIL[i][m + 1] * cdh + _T_MIL[i + 1][m + 1] * dh
            tmil = s + (t - s) * dm
            if low_power:
                s = _T_IDLE[i][m] * cdh + _T_IDLE[i + 1][m] * dh
                t = _T_IDLE[i][m + 1] * cdh + _T_IDLE[i + 1][m + 1] * dh
                tidl = s + (t - s) * dm
                vals.append(tidl + (tmil - tidl) * power * 0.02)
            else:
                s = _T_MAX[i][m] * cdh + _T_MAX[i + 1][m] * dh
                t = _T_MAX[i][m + 1] * cdh + _T_MAX[i + 1][m + 1] * dh
                tmax = s + (t - s) * dm
                vals.append(tmil + (tmax - tmil) * (power - 50.0) * 0.02)
    return _hull(vals)


# --------------------------------------------------------- engine and air data
def _adc(vt: Num, alt: Num) -> tuple[Num, Num]:
    tfac = 1.0 - 0.703e-5 * alt
    t = 390.0 if decide_ge(alt, 35000.0) else 519.0 * tfac
    rho = 2.377e-3 * tfac**4.14
    a = _sqrt(1.4 * 1716.3 * t)
    return vt / a, 0.5 * rho * vt * vt


def _tgear(thtl: Num) -> Num:
    if not decide_gt(thtl, 0.77):
        return 64.94 * thtl
    return 217.38 * thtl - 117.38


def _rtau(dp: Num) -> Num:
    if not decide_gt(dp, 25.0):
        return 1.0
    if decide_ge(dp, 50.0):
        return 0.1
    return 1.9 - 0.036 * dp


def _pdot(p3: Num, p1: Num) -> Num:
    t: Num
    p2: Num
    if decide_ge(p1, 50.0):
        if decide_ge(p3, 50.0):
            t = 5.0
            p2 = p1
        else:
            p2 = 60.0
            t = _rtau(p2 - p3)
    elif decide_ge(p3, 50.0):
        t = 5.0
        p2 = 40.0
    else:
        p2 = p1
        t = _rtau(p2 - p3)
    return t * (p2 - p3)


def _morelli(
    alpha: Num, beta: Num, de: Num, da: Num, dr: Num, p: Num, q: Num, r: Num, vt: Num
) -> tuple[Num, Num, Num, Num, Num, Num]:
    b = k.B_SPAN
    cbar = k.CBAR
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
    xr = k.XCG_REF - k.XCG
    cl = cl0 + clp * phat + clr * rhat + clda * da + cldr * dr
    cm = cm0 + cmq * qhat + cz * xr
    cn = cn0 + cnp * phat + cnr * rhat + cnda * da + cndr * dr - cy * xr * (cbar / b)
    return cx, cy, cz, cl, cm, cn


class StraightTerms:
    """What the proof needs of one evaluation: the 13 reduced derivatives and more.

    Attributes
    ----------
    xd : list of 13
        Derivatives of the reduced states (order ``REDUCED``).
    psi_dot : heading rate, rad/s.
    vn0, ve0 : ground velocity (north, east) at heading 0, ft/s; the ground
        velocity at heading psi is that vector turned by psi.
    nz_cmd, thr_raw, throttle, surf : the outer-loop Nz command before its clip,
        the throttle command before its clip, the throttle after ``UEQ`` before
        the low-level clip, and the three surface commands (deg) before theirs.
    sin_gamma, mach, qbar : sine of the flight-path angle before its clip to
        [-1, 1], Mach number, dynamic pressure (lbf/ft^2).
    """

    __slots__ = ("mach", "nz_cmd", "psi_dot", "qbar", "sin_gamma", "surf", "thr_raw",
                 "throttle", "ve0", "vn0", "xd")  # fmt: skip

    def __init__(self, xd: list[Num], psi_dot: Num, vn0: Num, ve0: Num, nz_cmd: Num,
                 thr_raw: Num, throttle: Num, surf: list[Num], sin_gamma: Num, mach: Num,
                 qbar: Num) -> None:  # fmt: skip
        self.sin_gamma = sin_gamma
        self.mach = mach
        self.qbar = qbar
        self.xd = xd
        self.psi_dot = psi_dot
        self.vn0 = vn0
        self.ve0 = ve0
        self.nz_cmd = nz_cmd
        self.thr_raw = thr_raw
        self.throttle = throttle
        self.surf = surf


def straight_level_terms(z: Sequence[Num], h_cmd: float, v_cmd: float) -> StraightTerms:
    """STRAIGHT-mode closed loop (default Morelli model, default flags) on reduced state z.

    Parameters
    ----------
    z : sequence of 13 floats or Iv
        Reduced state (order ``REDUCED``).
    h_cmd, v_cmd : float
        Altitude (ft) and speed (ft/s) set points of the STRAIGHT autopilot.

    Returns
    -------
    StraightTerms

    Raises
    ------
    UndecidedBranch
        When z is an interval box on which a branch of the model is not decided
        and cannot be enclosed by a hull.
    """
    if len(z) != 13:
        raise ValueError(f"straight_level_terms: z has {len(z)} entries, expected 13")
    vt, x1, x2, phi, theta, p, q, r, alt, power, i_nz, i_ps, i_ny = z

    # ---- outer loop (_kernels._bank_law with phi_cmd = 0)
    phi_cmd = min(max(0.0, -_MAX_BANK), _MAX_BANK)
    ps_ref = (phi_cmd - phi) * 0.75 - p * 0.5
    s = (_cos(x1) * _sin(theta) - _sin(x1) * _cos(theta) * _cos(phi)) * _cos(x2) - (
        _cos(theta) * _sin(phi)
    ) * _sin(x2)
    sin_gamma = s
    s = fmax(fmin(s, 1.0), -1.0)
    h_dot = vt * s
    nz_alt = 0.005 * (h_cmd - alt) - 0.02 * h_dot
    nz_roll: Num = 0.0
    if isinstance(phi, Iv) or phi != 0.0:
        nz_roll = 1.0 / _cos(phi) - 1.0
    nz_sum = nz_alt + nz_roll
    if _abs_lt(phi, _DESCENT_BANK) or decide_gt(h_cmd - alt, 0.0):
        nz_cmd = nz_sum
    else:
        nz_cmd = fmax(nz_sum, 0.0)
    nz_ref = fmax(fmin(nz_cmd, 4.0), -1.0)
    thr_raw = 0.25 * (v_cmd - vt)
    thr = fmax(fmin(thr_raw, 1.0), 0.0)

    # ---- low-level LQR (_model.surface_commands)
    e = [
        x1 - _XEQ_ALPHA,
        q - _XEQ_Q,
        i_nz,
        x2 - _XEQ_BETA,
        p - _XEQ_P,
        r - _XEQ_R,
        i_ps,
        i_ny,
    ]
    surf: list[Num] = []
    for j in range(3):
        kr = _KL[j]
        acc = (
            kr[0] * e[0] + kr[1] * e[1] + kr[2] * e[2] + kr[3] * e[3]
            + kr[4] * e[4] + kr[5] * e[5] + kr[6] * e[6] + kr[7] * e[7]
        )  # fmt: skip
        surf.append(-acc + _UEQ[j + 1])
    throttle = thr + _UEQ[0]
    thtlc = fmax(fmin(throttle, k.THROTTLE_MAX), k.THROTTLE_MIN)
    el = fmax(fmin(surf[0], k.ELEVATOR_MAX_DEG), -k.ELEVATOR_MAX_DEG)
    ail = fmax(fmin(surf[1], k.AILERON_MAX_DEG), -k.AILERON_MAX_DEG)
    rdr = fmax(fmin(surf[2], k.RUDDER_MAX_DEG), -k.RUDDER_MAX_DEG)

    # ---- plant (_model.plant_derivative, Morelli, double damping kept)
    alpha = x1 * k.RTOD
    beta = x2 * k.RTOD
    b = k.B_SPAN
    cbar = k.CBAR
    amach, qbar = _adc(vt, alt)
    cpow = _tgear(thtlc)
    pow_dot = _pdot(power, cpow)
    t = _thrust(power, alt, amach)
    d2r = math.pi / 180.0
    cxt, cyt, czt, clt, cmt, cnt = _morelli(
        alpha * d2r, beta * d2r, el * d2r, ail * d2r, rdr * d2r, p, q, r, vt
    )
    tvt = 0.5 / vt
    b2v = b * tvt
    cq = cbar * q * tvt
    dmp = [_dampp(alpha, j) for j in range(9)]
    cxt = cxt + cq * dmp[0]
    cyt = cyt + b2v * (dmp[1] * r + dmp[2] * p)
    czt = czt + cq * dmp[3]
    clt = clt + b2v * (dmp[4] * r + dmp[5] * p)
    cmt = cmt + cq * dmp[6] + czt * (k.XCG_REF - k.XCG)
    cnt = cnt + b2v * (dmp[7] * r + dmp[8] * p) - cyt * (k.XCG_REF - k.XCG) * cbar / b

    cbta = _cos(x2)
    u = vt * _cos(x1) * cbta
    v = vt * _sin(x2)
    w = vt * _sin(x1) * cbta
    sth = _sin(theta)
    cth = _cos(theta)
    sph = _sin(phi)
    cph = _cos(phi)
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
    xd0 = (u * udot + v * vdot + w * wdot) / vt
    xd1 = (u * wdot - w * udot) / dum
    xd2 = (vt * vdot - v * xd0) * cbta / dum
    xd3 = p + (sth / cth) * (qsph + r * cph)
    xd4 = q * cph - r * sph
    psi_dot = (qsph + r * cph) / cth
    he = k.HENG
    xd6 = (k.C2 * p + k.C1 * r + k.C4 * he) * q + qsb * (k.C3 * clt + k.C4 * cnt)
    xd7 = (k.C5 * p - k.C7 * he) * r + k.C6 * (r * r - p * p) + qs * cbar * k.C7 * cmt
    xd8 = (k.C8 * p - k.C2 * r + k.C9 * he) * q + qsb * (k.C4 * clt + k.C9 * cnt)
    vn0 = u * cth + v * (sph * sth) + w * (cph * sth)
    ve0 = v * cph - w * sph
    xd11 = u * sth - v * (sph * cth) - w * (cph * cth)
    az = az - k.XA_PILOT * xd7
    ay = ay + k.XA_PILOT * xd8
    nz = (-az / k.G0) - 1.0
    ny = ay / k.G0

    # ---- integrators (_model.closed_loop_row, default flags)
    p_dev = p - _XEQ_P
    r_dev = r - _XEQ_R
    a_ps = x1 - _XEQ_ALPHA
    ps = p_dev * _cos(a_ps) + r_dev * _sin(a_ps)
    ny_r = ny + r_dev
    xd = [xd0, xd1, xd2, xd3, xd4, xd6, xd7, xd8, xd11, pow_dot,
          nz - nz_ref, ps - ps_ref, ny_r - 0.0]  # fmt: skip
    return StraightTerms(
        xd, psi_dot, vn0, ve0, nz_cmd, thr_raw, throttle, surf, sin_gamma, amach, qbar
    )
