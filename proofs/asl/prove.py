"""THM-ASL producer: search the proof data for the F-16 straight-and-level invariant.

Run from the project root::

    python proofs/asl/prove.py [--out bbverify/aircraft/f16/asl_proof.json]

Offline and untrusted (numba rollout for a starting point, numpy Newton, cvxpy +
clarabel for the metric P). It then re-checks its own result with the solver-free
:func:`bbverify.aircraft.f16._asl_verify.verify_asl_proof` and exits with status 1
(writing nothing) if any inequality does not close. See ``proofs/THM-ASL.md``.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

from bbverify.aircraft.f16._asl_field import (
    LATERAL,
    LONGITUDINAL,
    REDUCED,
    straight_level_terms,
)
from bbverify.aircraft.f16._asl_verify import verify_asl_proof
from bbverify.aircraft.f16._interval import iv_vars

H_CMD, V_CMD = 1000.0, 807.0
MODEL, FLAGS = 0, 0  # Morelli, default flags (reference quirks kept)
C_RATE = 0.05  # contraction rate proved (the slowest eigenvalue has real part -0.339)
# natural units of the 13 reduced states (powers of two, so scaling is exact)
SCALE = np.exp2(np.round(np.log2(np.array(
    [1.0, 1e-3, 1e-3, 1e-2, 1e-3, 1e-2, 1e-3, 1e-3, 1.0, 0.3, 1e-3, 1e-3, 1e-3]
))))  # fmt: skip


def field(z: np.ndarray) -> np.ndarray:
    return np.array(straight_level_terms([float(v) for v in z], H_CMD, V_CMD).xd)


def point_jacobian(z: np.ndarray) -> np.ndarray:
    t = straight_level_terms(iv_vars(z, z), H_CMD, V_CMD)
    return np.array([0.5 * (v.glo + v.ghi) for v in t.xd])


def equilibrium() -> np.ndarray:
    """Newton on the longitudinal states with the lateral ones exactly 0."""
    from bbverify.aircraft import f16
    from bbverify.aircraft.scenarios import CircleScenario

    x0 = CircleScenario(3, 90000).initial_state()[:1]
    prm = np.array([[H_CMD, V_CMD, 0.0, 0.0]])
    xs = f16.rollout(x0, [0], prm, 120.0, record_every=3600)
    z = xs[-1, 0][list(REDUCED)].copy()
    lon = list(LONGITUDINAL)
    z[list(LATERAL)] = 0.0
    for _ in range(30):
        f = field(z)[lon]
        j = point_jacobian(z)[np.ix_(lon, lon)]
        step = np.linalg.solve(j, -f)
        z[lon] += step
        if np.max(np.abs(step) / (1.0 + np.abs(z[lon]))) < 1e-17:
            break
    return z


def _kappa_lmi(a: np.ndarray, c: float, kappa: float, diag_w: bool):
    import cvxpy as cp

    n = a.shape[0]
    p = cp.Variable((n, n), symmetric=True)
    if diag_w:
        w = cp.Variable(n)
        wm = cp.diag(w)
        cons = [w >= 1e-4, w <= 1e4]
    else:
        w = None
        wm = np.eye(n)
        cons = []
    cons += [p >> wm, p << kappa * wm, p @ a + a.T @ p + 2 * c * p << -1e-3 * wm]
    prob = cp.Problem(cp.Minimize(0), cons)
    try:
        prob.solve(solver=cp.CLARABEL)
    except Exception:
        return None
    if prob.status != "optimal":
        return None
    return np.array(p.value), (np.array(w.value) if w is not None else None)


def _min_kappa(a: np.ndarray, c: float, diag_w: bool):
    lo, hi, best = 1.0, 1e5, None
    for _ in range(16):
        kap = math.sqrt(lo * hi)
        r = _kappa_lmi(a, c, kap, diag_w)
        if r is None:
            lo = kap
        else:
            hi, best = kap, r
    return hi, best


def _max_margin(a: np.ndarray, c: float, kappa: float) -> np.ndarray:
    """P with I <= P <= kappa I maximising mu in P A + A^T P + 2 c P <= -mu I."""
    import cvxpy as cp

    n = a.shape[0]
    p = cp.Variable((n, n), symmetric=True)
    mu = cp.Variable()
    cons = [
        p >> np.eye(n),
        p << kappa * np.eye(n),
        p @ a + a.T @ p + 2 * c * p << -mu * np.eye(n),
    ]
    cp.Problem(cp.Maximize(mu), cons).solve(solver=cp.CLARABEL)
    pv = np.array(p.value)
    return 0.5 * (pv + pv.T)


def metric(
    a0: np.ndarray, c: float, kappa_factor: float
) -> tuple[np.ndarray, np.ndarray]:
    """Scaling D (powers of two) and P (scaled coordinates) with P A + A^T P + 2 c P < 0.

    First a diagonal W with W <= P <= kappa W, kappa minimal (the best diagonal
    scaling for this rate), then D = SCALE W^-1/2 rounded to powers of two and
    P with I <= P <= kappa I, kappa minimal, in those coordinates.
    """
    a = a0 * SCALE[None, :] / SCALE[:, None]
    kap, best = _min_kappa(a, c, diag_w=True)
    if best is None:
        raise RuntimeError("no contraction metric at this rate")
    w = best[1]
    scale = np.exp2(np.round(np.log2(SCALE / np.sqrt(w))))
    a = a0 * scale[None, :] / scale[:, None]
    kap, best = _min_kappa(a, c, diag_w=False)
    if best is None:
        raise RuntimeError("no contraction metric in the rounded scaling")
    pv = _max_margin(a, c, kappa_factor * kap)
    print(
        f"kappa_min = {kap:.4g}, used {kappa_factor * kap:.4g}, scaling {scale.tolist()}"
    )
    return scale, pv / np.linalg.eigvalsh(pv).min()


def build(
    rho: float,
    xhat: np.ndarray,
    p: np.ndarray,
    t: np.ndarray,
    eq_lo,
    eq_hi,
    splits,
    c,
    scale,
):
    return {
        "theorem": "THM-ASL",
        "description": "F-16 STRAIGHT_LEVEL closed loop: contraction metric, invariant sublevel set and forever cone",
        "model": MODEL,
        "flags": FLAGS,
        "mode": "STRAIGHT_LEVEL",
        "h_cmd": H_CMD,
        "v_cmd": V_CMD,
        "state_indices": list(REDUCED),
        "xhat": [float(v) for v in xhat],
        "scale": [float(v) for v in scale],
        "P": [[float(v) for v in row] for row in p],
        "pinv_diag_bound": [float(v) for v in t],
        "rho": rho,
        "c": c,
        "splits": [int(s) for s in splits],
        "eq_box_lo": [float(v) for v in eq_lo],
        "eq_box_hi": [float(v) for v in eq_hi],
        "claims": {},
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="bbverify/aircraft/f16/asl_proof.json")
    ap.add_argument("--c", type=float, default=C_RATE)
    ap.add_argument("--kappa-factor", type=float, default=16.0)
    ap.add_argument("--splits", default="1221143111121", help="13 digits: sub-boxes per state")
    args = ap.parse_args(argv)
    t0 = time.time()
    c = float(args.c)
    splits = [int(ch) for ch in args.splits]
    xhat = equilibrium()
    print("xhat", xhat.tolist())
    lon = list(LONGITUDINAL)
    rad = np.zeros(13)
    rad[lon] = 1e-9 * (1.0 + np.abs(xhat[lon]))
    eq_lo, eq_hi = xhat - rad, xhat + rad
    a0 = point_jacobian(xhat)
    ev = np.linalg.eigvals(a0)
    print("eigenvalues (max real part)", ev[np.argmax(ev.real)])
    scale, p = metric(a0, c, float(args.kappa_factor))
    print("cond(P)", np.linalg.cond(p))
    t = np.diag(np.linalg.inv(p)) * 1.001 + 1e-300

    # largest rho on a doubling/bisection search with the solver-free check
    def closes(rho: float) -> bool:
        d = build(rho, xhat, p, t, eq_lo, eq_hi, splits, c, scale)
        d["claims"] = {"track_a": math.inf, "track_b": math.inf, "speed_lo": -math.inf,
                       "speed_hi": math.inf, "alt_lo": -math.inf, "alt_hi": math.inf}  # fmt: skip
        try:
            r = verify_asl_proof(d)
        except ValueError:
            return False
        bad = [f for f in r.failures if not f.startswith("claim ")]
        print(
            f"  rho={rho:.4g}: lam={r.numbers.get('contraction_lambda_min')}, {len(bad)} failures {bad[:2]}"
        )
        return not bad

    lo, hi = 0.0, 1e-4
    while closes(hi):
        lo, hi = hi, hi * 4.0
        if hi > 1e6:
            break
    for _ in range(8):
        mid = math.sqrt(lo * hi) if lo > 0 else hi / 4.0
        if lo == 0.0 and not closes(mid):
            hi = mid
            if hi < 1e-12:
                break
            continue
        if closes(mid):
            lo = mid
        else:
            hi = mid
    if lo == 0.0:
        print(
            "FAILED: the contraction inequality does not close for any rho tried",
            file=sys.stderr,
        )
        return 1
    rho = lo * 0.999
    d = build(rho, xhat, p, t, eq_lo, eq_hi, splits, c, scale)
    d["claims"] = {"track_a": math.inf, "track_b": math.inf, "speed_lo": -math.inf,
                   "speed_hi": math.inf, "alt_lo": -math.inf, "alt_hi": math.inf}  # fmt: skip
    r = verify_asl_proof(d)
    nums = r.numbers
    d["claims"] = {
        "track_a": nums["track_a"], "track_b": nums["track_b"],
        "speed_lo": nums["speed_lo"], "speed_hi": nums["speed_hi"],
        "alt_lo": nums["alt_lo"], "alt_hi": nums["alt_hi"],
    }  # fmt: skip
    d["recomputed"] = {k: v for k, v in nums.items()}
    r = verify_asl_proof(d)
    if not r.ok:
        print("FAILED:", r.failures, file=sys.stderr)
        return 1
    Path(args.out).write_text(json.dumps(d, indent=1) + "\n")
    print(f"proved: rho={rho:.6g} c={c} ({time.time() - t0:.1f} s)")
    for k2, v in nums.items():
        print(f"  {k2} = {v!r}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
