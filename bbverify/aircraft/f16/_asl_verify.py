"""Re-check of the THM-ASL proof data without a solver (outward-rounded intervals only).

:func:`verify_asl_proof` takes the stored proof data (the dict of
``asl_proof.json``) and re-derives every inequality of ``proofs/THM-ASL.md`` with
:mod:`bbverify.aircraft.f16._interval`: positive definiteness of P, the bounds on
the diagonal of P^-1 that give the box B around S, the robust contraction
inequality P J + J^T P <= -2 c P for every J in the interval Jacobian of every
sub-box of B, the invariance margin, the Krawczyk test for the equilibrium with
zero lateral states, and every constant of the forever cone. It returns the list
of failures (empty: the proof closes) together with the recomputed constants.

Matrix inequalities are certified in float with explicit allowances: for an
interval matrix [M] (every symmetric member of which is to be shown positive
definite) a float Cholesky factor L of mid(M) - delta I is computed, the residual
[R] = [M] - delta I - L L^T is enclosed in outward-rounded interval arithmetic,
and lambda_min(M) >= delta - ||R||_inf follows (L L^T is positive semidefinite
exactly; ||R||_2 <= ||R||_inf for symmetric R; Weyl).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from itertools import product
from typing import Any

import numpy as np
from numpy.typing import NDArray

from bbverify.aircraft.f16 import _constants as k
from bbverify.aircraft.f16._asl_field import (
    LATERAL,
    LONGITUDINAL,
    StraightTerms,
    straight_level_terms,
)
from bbverify.aircraft.f16._interval import Iv, UndecidedBranch, iv_const, iv_vars

__all__ = [
    "AslCheck",
    "certified_lambda_min",
    "imatmul",
    "scale_pow2",
    "sub_boxes",
    "verify_asl_proof",
]

FloatArray = NDArray[np.float64]
_INF = math.inf
N = 13
# Reference hard domain (_kernels.HARD_*) and default limits (limits.DEFAULT_LIMITS),
# restated here as numbers so that this module needs no compiled code.
_HARD_ALPHA = 2.0
_HARD_VT = (200.0, 3000.0)
_HARD_H = (-10000.0, 100000.0)


def _dn(x: FloatArray) -> FloatArray:
    return np.nextafter(x, -_INF)


def _up(x: FloatArray) -> FloatArray:
    return np.nextafter(x, _INF)


def _sdn(x: float) -> float:
    return math.nextafter(x, -_INF)


def _sup(x: float) -> float:
    return math.nextafter(x, _INF)


def scale_pow2(x: FloatArray, f: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Enclosure ``[lo, hi]`` of the exact products ``x * f`` for powers of two ``f``.

    The product by a power of two is exact unless it leaves the normal range: a
    nonzero product below the smallest normal float (subnormal, or 0 by underflow)
    carries an absolute rounding error (red team 3), so there the result is moved
    one ulp outward (ulp = 2**-1074 >= that error). Exact zeros stay exact; an
    overflow gives an infinite bound, which every caller rejects.

    Soundness: lo <= x * f <= hi, elementwise.
    """
    y = x * f
    inexact = (np.abs(y) < np.finfo(np.float64).tiny) & (x != 0.0)
    return np.where(inexact, _dn(y), y), np.where(inexact, _up(y), y)


def imatmul(
    alo: FloatArray, ahi: FloatArray, blo: FloatArray, bhi: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """Enclosure of {A B : A in [alo, ahi], B in [blo, bhi]} (outward-rounded).

    Soundness: result ⊇ exact set, elementwise.
    """
    n, m = alo.shape[0], blo.shape[1]
    clo = np.zeros((n, m))
    chi = np.zeros((n, m))
    for kk in range(alo.shape[1]):
        a1, a2 = alo[:, kk : kk + 1], ahi[:, kk : kk + 1]
        b1, b2 = blo[kk : kk + 1, :], bhi[kk : kk + 1, :]
        p = (a1 * b1, a1 * b2, a2 * b1, a2 * b2)
        plo = np.minimum(np.minimum(p[0], p[1]), np.minimum(p[2], p[3]))
        phi = np.maximum(np.maximum(p[0], p[1]), np.maximum(p[2], p[3]))
        clo = _dn(clo + _dn(plo))
        chi = _up(chi + _up(phi))
    return clo, chi


def _row_abs_sum_up(rlo: FloatArray, rhi: FloatArray) -> float:
    a = _up(np.maximum(np.abs(rlo), np.abs(rhi)))
    acc = np.zeros(a.shape[0])
    for j in range(a.shape[1]):
        acc = _up(acc + a[:, j])
    return float(acc.max())


def certified_lambda_min(mlo: FloatArray, mhi: FloatArray) -> float:
    """A lower bound on lambda_min of every symmetric matrix in [mlo, mhi] (-inf if none found).

    Notes
    -----
    delta = half the float smallest eigenvalue of the midpoint; L = float Cholesky
    of mid - delta I; [R] = [M] - delta I - L L^T enclosed outward; the bound is
    delta - max_i sum_j |R_ij| rounded down. Only the sign and the value of the
    returned bound are trusted, not the eigenvalue routine.
    """
    mid = 0.5 * (mlo + mhi)
    mid = 0.5 * (mid + mid.T)
    if not np.all(np.isfinite(mid)):
        return -_INF
    lam = float(np.linalg.eigvalsh(mid).min())
    if not lam > 0.0:
        return -_INF
    delta = 0.5 * lam
    n = mid.shape[0]
    try:
        L = np.asarray(np.linalg.cholesky(mid - delta * np.eye(n)), dtype=np.float64)
    except np.linalg.LinAlgError:
        return -_INF
    llo, lhi = imatmul(L, L, L.T, L.T)
    d = np.zeros((n, n))
    np.fill_diagonal(d, delta)
    rlo = _dn(_dn(mlo - d) - lhi)
    rhi = _up(_up(mhi - d) - llo)
    return _sdn(delta - _row_abs_sum_up(rlo, rhi))


def sub_boxes(
    lo: FloatArray, hi: FloatArray, splits: Sequence[int]
) -> list[tuple[FloatArray, FloatArray]]:
    """The grid of sub-boxes of [lo, hi] with splits[i] parts along axis i.

    Adjacent sub-boxes share their float edge, so their union is exactly [lo, hi].
    """
    edges = []
    for i, s in enumerate(splits):
        e = [float(lo[i])] + [
            float(lo[i] + (hi[i] - lo[i]) * j / s) for j in range(1, s)
        ]
        e.append(float(hi[i]))
        edges.append(e)
    out = []
    for idx in product(*[range(s) for s in splits]):
        blo = np.array([edges[i][j] for i, j in enumerate(idx)])
        bhi = np.array([edges[i][j + 1] for i, j in enumerate(idx)])
        out.append((blo, bhi))
    return out


def _iv(v: float | Iv) -> Iv:
    if not isinstance(v, Iv):
        raise TypeError("internal: an interval evaluation returned a float")
    return v


def _jac(terms: Sequence[Iv]) -> tuple[FloatArray, FloatArray]:
    return np.array([t.glo for t in terms]), np.array([t.ghi for t in terms])


def _quad_form_sup(p: FloatArray, zlo: FloatArray, zhi: FloatArray) -> float:
    """Upper bound on z^T P z over the box [zlo, zhi]."""
    plo, phi = imatmul(p, p, zlo[:, None], zhi[:, None])
    _qlo, qhi = imatmul(zlo[None, :], zhi[None, :], plo, phi)
    return float(qhi[0, 0])


@dataclass
class AslCheck:
    """Outcome of :func:`verify_asl_proof`: failures (empty = the proof closes) and the numbers."""

    failures: list[str] = field(default_factory=list)
    numbers: dict[str, float] = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        """True when every inequality closed."""
        return not self.failures


def _arr(data: Mapping[str, Any], key: str, shape: tuple[int, ...]) -> FloatArray:
    a = np.array(data[key], dtype=np.float64)
    if a.shape != shape or not np.all(np.isfinite(a)):
        raise ValueError(
            f"asl proof data: {key} must be finite with shape {shape}, got {a.shape}"
        )
    return a


def _box_of_s(
    xhat: FloatArray, scale: FloatArray, rho: float, tdiag: FloatArray
) -> tuple[FloatArray, FloatArray]:
    half = np.array([_sup(math.sqrt(_sup(rho * float(t)))) for t in tdiag])
    w = _up(half * scale)
    return _dn(xhat - w), _up(xhat + w)


def _krawczyk(
    data: Mapping[str, Any], out: AslCheck, h_cmd: float, v_cmd: float
) -> None:
    lon = list(LONGITUDINAL)
    elo = _arr(data, "eq_box_lo", (N,))
    ehi = _arr(data, "eq_box_hi", (N,))
    xhat = _arr(data, "xhat", (N,))
    lat = list(LATERAL)
    if np.any(elo[lat] != 0.0) or np.any(ehi[lat] != 0.0) or np.any(xhat[lat] != 0.0):
        out.failures.append("equilibrium box / xhat: lateral states must be exactly 0")
        return
    m = xhat[lon]
    n7 = len(lon)

    def lift(vals: Sequence[Iv]) -> list[Iv]:
        z = [iv_const(0.0, n7) for _ in range(N)]
        for j, i in enumerate(lon):
            z[i] = vals[j]
        return z

    if not (np.all(elo[lon] < m) and np.all(m < ehi[lon])):
        out.failures.append("equilibrium box does not contain xhat in its interior")
        return
    # theta_dot = q cos(phi) - r sin(phi) is exactly q at lateral = 0, so a zero of
    # the longitudinal field has q = 0, where the lateral derivatives vanish (below)
    box_terms = straight_level_terms(lift(iv_vars(elo[lon], ehi[lon])), h_cmd, v_cmd)
    pt_terms = straight_level_terms(lift(iv_vars(m, m)), h_cmd, v_cmd)
    flo = np.array([_iv(pt_terms.xd[i]).lo for i in lon])[:, None]
    fhi = np.array([_iv(pt_terms.xd[i]).hi for i in lon])[:, None]
    jlo, jhi = _jac([_iv(box_terms.xd[i]) for i in lon])
    y = np.asarray(np.linalg.inv(0.5 * (jlo + jhi)), dtype=np.float64)
    yf_lo, yf_hi = imatmul(y, y, flo, fhi)
    yj_lo, yj_hi = imatmul(y, y, jlo, jhi)
    eye = np.eye(n7)
    a_lo, a_hi = _dn(eye - yj_hi), _up(eye - yj_lo)
    d_lo = _dn(elo[lon] - m)[:, None]
    d_hi = _up(ehi[lon] - m)[:, None]
    t_lo, t_hi = imatmul(a_lo, a_hi, d_lo, d_hi)
    k_lo = _dn(_dn(m[:, None] - yf_hi) + t_lo)[:, 0]
    k_hi = _up(_up(m[:, None] - yf_lo) + t_hi)[:, 0]
    inside = bool(np.all(k_lo > elo[lon]) and np.all(k_hi < ehi[lon]))
    out.numbers["krawczyk_margin"] = float(
        min(np.min(k_lo - elo[lon]), np.min(ehi[lon] - k_hi))
    )
    if not inside:
        out.failures.append("Krawczyk: K(E) is not inside the interior of E")
    # lateral derivatives vanish exactly where lateral = 0 and q = 0
    qpos = 6
    vals = iv_vars(elo[lon], ehi[lon])
    jq = lon.index(qpos)
    vals[jq] = iv_const(0.0, n7)
    zt = straight_level_terms(lift(vals), h_cmd, v_cmd)
    for i in lat:
        zi = _iv(zt.xd[i])
        if not (zi.lo == 0.0 and zi.hi == 0.0):
            out.failures.append(
                f"lateral derivative {i} is not exactly 0 at lateral = 0, q = 0"
            )


def _check_terms(t: StraightTerms, out: AslCheck, where: str) -> None:
    checks: list[tuple[str, Iv, float, float]] = []
    for name, v, lo, hi in (
        ("sin_gamma", t.sin_gamma, -1.0, 1.0),
        ("nz_cmd", t.nz_cmd, -1.0, 4.0),
        ("thr_raw", t.thr_raw, 0.0, 1.0),
        ("throttle", t.throttle, k.THROTTLE_MIN, k.THROTTLE_MAX),
        ("elevator", t.surf[0], -k.ELEVATOR_MAX_DEG, k.ELEVATOR_MAX_DEG),
        ("aileron", t.surf[1], -k.AILERON_MAX_DEG, k.AILERON_MAX_DEG),
        ("rudder", t.surf[2], -k.RUDDER_MAX_DEG, k.RUDDER_MAX_DEG),
        ("mach", t.mach, -_INF, 1.0),
        ("qbar", t.qbar, -_INF, 1200.0),
    ):
        if isinstance(v, Iv):
            checks.append((name, v, lo, hi))
    for name, v, lo, hi in checks:
        if not (v.lo > lo and v.hi < hi):
            out.failures.append(
                f"{where}: {name} [{v.lo}, {v.hi}] not strictly inside ({lo}, {hi})"
            )


def verify_asl_proof(data: Mapping[str, Any]) -> AslCheck:
    """Re-derive every claim of the stored THM-ASL proof data; see the module docstring.

    Parameters
    ----------
    data : mapping
        The parsed ``asl_proof.json``.

    Returns
    -------
    AslCheck
        ``failures`` lists every inequality that does not close (empty: proved);
        ``numbers`` the recomputed margins and constants.

    Raises
    ------
    ValueError
        Malformed data (missing key, wrong shape, non-finite number).
    """
    out = AslCheck()
    h_cmd = float(data["h_cmd"])
    v_cmd = float(data["v_cmd"])
    xhat = _arr(data, "xhat", (N,))
    scale = _arr(data, "scale", (N,))
    p = _arr(data, "P", (N, N))
    tdiag = _arr(data, "pinv_diag_bound", (N,))
    rho = float(data["rho"])
    c = float(data["c"])
    splits = [int(s) for s in data["splits"]]
    if len(splits) != N or min(splits) < 1:
        raise ValueError("asl proof data: splits must be 13 positive integers")
    if not (rho > 0.0 and c > 0.0 and math.isfinite(rho) and math.isfinite(c)):
        raise ValueError("asl proof data: rho and c must be finite and positive")
    if not np.array_equal(p, p.T):
        out.failures.append("P is not exactly symmetric")
    if not np.all(np.frexp(scale)[0] == 0.5):
        out.failures.append("scale entries must be powers of two (exact scaling)")
    # --- P > 0 and diag(P^-1) <= t (Schur: P - e e^T / t >= 0)
    lam_p = certified_lambda_min(p, p)
    out.numbers["lambda_min_P"] = lam_p
    if not lam_p > 0.0:
        out.failures.append("P is not certified positive definite")
    for i in range(N):
        e = np.zeros((N, N))
        if not tdiag[i] > 0.0:
            out.failures.append(f"pinv_diag_bound[{i}] must be positive")
            continue
        e[i, i] = 1.0 / float(tdiag[i])
        slo, shi = _dn(p - _up(e)), _up(p - _dn(e))
        # the Schur complement test needs >= 0; a tiny negative bound is a failure
        if not certified_lambda_min(slo, shi) >= 0.0:
            out.failures.append(f"(P^-1)_{i}{i} <= {tdiag[i]} not certified")
    # --- equilibrium: Krawczyk + exact lateral zeros
    _krawczyk(data, out, h_cmd, v_cmd)
    elo = _arr(data, "eq_box_lo", (N,))
    ehi = _arr(data, "eq_box_hi", (N,))
    e_p2 = _quad_form_sup(p, _dn((elo - xhat) / scale), _up((ehi - xhat) / scale))
    e_p = _sup(math.sqrt(max(e_p2, 0.0)))
    out.numbers["e_P"] = e_p
    if not e_p2 < rho:
        out.failures.append("the equilibrium box is not inside S")
    # --- invariance: c sqrt(rho) > |f(xhat)|_P
    pt = straight_level_terms(iv_vars(xhat, xhat), h_cmd, v_cmd)
    flo = np.array([t.lo for t in pt.xd if isinstance(t, Iv)])
    fhi = np.array([t.hi for t in pt.xd if isinstance(t, Iv)])
    f_p = _sup(
        math.sqrt(max(_quad_form_sup(p, _dn(flo / scale), _up(fhi / scale)), 0.0))
    )
    out.numbers["residual_P"] = f_p
    if not _sdn(c * _sdn(math.sqrt(rho))) > f_p:
        out.failures.append("invariance: c sqrt(rho) <= |f(xhat)|_P")
    # --- the box B around S and the robust contraction inequality on every sub-box
    blo, bhi = _box_of_s(xhat, scale, rho, tdiag)
    out.numbers["box_halfwidth_max_scaled"] = float(np.max((bhi - blo) / scale) / 2)
    for name, lo, hi in (
        ("alpha", -_HARD_ALPHA, _HARD_ALPHA),
        ("vt", *_HARD_VT),
        ("h", *_HARD_H),
    ):
        i = {"alpha": 1, "vt": 0, "h": 8}[name]
        if not (blo[i] > lo and bhi[i] < hi):
            out.failures.append(f"B leaves the hard domain in {name}")
    if not (
        bhi[8] > 0.0
        and blo[8] > 0.0
        and blo[1] > math.radians(-10.0)
        and bhi[1] < math.radians(45.0)
    ):
        out.failures.append(
            "B leaves the default limits (alt >= 0, alpha in [-10, 45] deg)"
        )
    if not (max(abs(blo[2]), abs(bhi[2])) < math.radians(30.0)):
        out.failures.append("B leaves the default limit |beta| <= 30 deg")
    if not max(abs(blo[3]), abs(bhi[3])) < math.radians(15.0):
        out.failures.append(
            "B leaves |phi| < 15 deg (the _nz_track_altitude descent branch)"
        )
    two_c = 2.0 * c
    lam_min = _INF
    g_psi = np.zeros(N)
    g_del = np.zeros(N)
    del_max = 0.0
    spd_lo, spd_hi = _INF, -_INF
    kinks = 0
    for slo, shi in sub_boxes(blo, bhi, splits):
        try:
            t = straight_level_terms(iv_vars(slo, shi), h_cmd, v_cmd)
        except UndecidedBranch as exc:
            out.failures.append(f"a branch of the model is undecided on B: {exc}")
            break
        xd = [v for v in t.xd if isinstance(v, Iv)]
        if len(xd) != N or not all(v.is_finite() for v in xd):
            out.failures.append("non-finite field enclosure on B")
            break
        _check_terms(t, out, "B")
        a_s = _dn(_dn(slo[1] * k.RTOD) * 0.2)
        b_s = _up(_up(shi[1] * k.RTOD) * 0.2)
        if math.floor(a_s) != math.floor(b_s) or math.floor(b_s) == b_s:
            kinks += 1
        # thrust-table cells (altitude / 10^4 ft, 5 Mach): one cell, no breakpoint
        mach = _iv(t.mach)
        ma_lo, ma_hi = _sdn(5.0 * mach.lo), _sup(5.0 * mach.hi)
        hh_lo, hh_hi = _sdn(1e-4 * float(slo[8])), _sup(1e-4 * float(shi[8]))
        if math.floor(ma_lo) != math.floor(ma_hi) or math.floor(hh_lo) != math.floor(hh_hi):
            kinks += 1
        jlo, jhi = _jac(xd)
        # scaled Jacobian D^-1 J D (exact: powers of two)
        ratio = scale[None, :] / scale[:, None]  # exact: a ratio of powers of two
        sj_lo = scale_pow2(jlo, ratio)[0]
        sj_hi = scale_pow2(jhi, ratio)[1]
        pj_lo, pj_hi = imatmul(p, p, sj_lo, sj_hi)
        m_lo = -_up(_up(pj_hi + pj_hi.T) + _up(two_c * p))
        m_hi = -_dn(_dn(pj_lo + pj_lo.T) + _dn(two_c * p))
        lam_min = min(lam_min, certified_lambda_min(m_lo, m_hi))
        psi_dot = t.psi_dot
        vn0, ve0 = t.vn0, t.ve0
        if not (
            isinstance(psi_dot, Iv) and isinstance(vn0, Iv) and isinstance(ve0, Iv)
        ):
            out.failures.append("internal: interval evaluation lost its type")
            break
        g_psi = np.maximum(g_psi, scale_pow2(psi_dot.gmag(), scale)[1])
        if not vn0.lo > 0.0:
            out.failures.append("north ground speed at heading 0 not positive on B")
            break
        delta = (ve0 / vn0).atan()
        g_del = np.maximum(g_del, scale_pow2(delta.gmag(), scale)[1])
        del_max = max(del_max, delta.mag())
        spd = (vn0 * vn0 + ve0 * ve0).sqrt()
        spd_lo, spd_hi = min(spd_lo, spd.lo), max(spd_hi, spd.hi)
    out.numbers["kink_boxes"] = float(kinks)
    if kinks:
        out.failures.append(
            f"{kinks} sub-boxes of B meet a breakpoint of the damping or thrust tables"
        )
    out.numbers["contraction_lambda_min"] = lam_min
    if not lam_min > 0.0:
        out.failures.append(
            f"robust contraction P J + J^T P + 2 c P < 0 not certified (lambda_min bound {lam_min})"
        )
    sq_t = np.array([_sup(math.sqrt(float(t))) for t in tdiag])
    l_psi = 0.0
    l_del = 0.0
    for i in range(N):
        l_psi = _sup(l_psi + _sup(float(g_psi[i]) * float(sq_t[i])))
        l_del = _sup(l_del + _sup(float(g_del[i]) * float(sq_t[i])))
    a_tr = _sup(_sup(l_psi / c) + l_del)
    b_tr = _sup(a_tr * e_p)
    out.numbers.update(
        L_psi_dot=l_psi, L_delta=l_del, track_a=a_tr, track_b=b_tr, delta_max=del_max,
        speed_lo=spd_lo, speed_hi=spd_hi, alt_lo=float(blo[8]), alt_hi=float(bhi[8]),
    )  # fmt: skip
    cl = data["claims"]
    for key, op in (("track_a", ">="), ("track_b", ">="), ("speed_lo", "<="),
                    ("speed_hi", ">="), ("alt_lo", "<="), ("alt_hi", ">=")):  # fmt: skip
        claimed = float(cl[key])
        got = out.numbers[key]
        if not math.isfinite(claimed) or not (
            claimed >= got if op == ">=" else claimed <= got
        ):
            out.failures.append(
                f"claim {key} = {claimed} is not {op} the recomputed {got}"
            )
    return out
