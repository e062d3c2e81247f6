"""Synthesis of an invariant ellipsoid and a state feedback by semidefinite programming.

An untrusted producer: it solves the LMI of Seto and Sha's classical Simplex with
cvxpy and the Clarabel solver, then hands the result to the trusted kernel
(:func:`bbverify.kernel.check`) and returns it only if the kernel re-checks it as
SAFE. cvxpy is imported when a synthesis runs, not when this module is imported.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Mapping
from typing import Any

import numpy as np
from numpy.typing import NDArray

from bbverify import kernel
from bbverify._validation import as_positive_float
from bbverify.errors import InfeasibleSynthesis, InvalidArgument, SynthesisError
from bbverify.kernel.lyapunov import (
    ConstrainedLinearSystem,
    LyapunovCertificate,
    linear_problem,
    lyapunov_bounds,
)

__all__ = ["ellipsoid_volume", "synthesize_lyapunov"]

FloatArray = NDArray[np.float64]

_FEASIBLE = ("optimal", "optimal_inaccurate")
_INFEASIBLE = ("infeasible", "infeasible_inaccurate")
_UNBOUNDED = ("unbounded", "unbounded_inaccurate")


def synthesize_lyapunov(
    system: ConstrainedLinearSystem,
    *,
    decay: float = 0.99,
    backoff: float = 1e-6,
    solver_options: Mapping[str, Any] | None = None,
) -> LyapunovCertificate:
    """Find ``K`` and the largest invariant ellipsoid ``{x^T P x <= level}`` of ``A + B K``.

    Parameters
    ----------
    system
        ``x+ = A x + B v`` with admissible states ``H x <= h`` (the origin strictly
        inside: every ``h_i > 0``) and input bounds ``|v_j| <= umax_j``.
    decay
        ``rho`` in (0, 1]: the certificate's Lyapunov function decreases at least by
        the factor ``rho^2`` per step, ``Acl^T P Acl <= rho^2 P``. Below 1 (the
        default 0.99) it leaves a strictly positive invariance margin, which is what
        lets the kernel re-check the result despite solver and rounding error.
    backoff
        Relative slack (in [0, 0.5)) kept against every state and input bound, by
        shrinking the level: the solver's constraints hold only to its tolerance.
    solver_options
        Extra keyword arguments for Clarabel (through ``cvxpy.Problem.solve``).

    Returns
    -------
    LyapunovCertificate
        ``P``, ``K``, ``level`` and margins, already re-checked SAFE by the kernel.

    Raises
    ------
    InfeasibleSynthesis
        When no ellipsoid exists: a constraint excludes the origin (``h_i <= 0``), or
        the solver proves the LMI infeasible (e.g. ``(A, B)`` not stabilisable at
        the requested decay rate).
    SynthesisError
        When the solver fails or is inaccurate, the admissible set is unbounded
        (nothing bounds the ellipsoid), or the result does not re-check in the kernel
        even after backing off.
    InvalidArgument
        On a bad ``system``, ``decay`` or ``backoff``.

    Notes
    -----
    With ``Q = P^{-1}`` (level 1) and ``Y = K Q`` the problem is the SDP

    maximise ``log det Q`` subject to
    ``[[rho^2 Q, (A Q + B Y)^T], [A Q + B Y, Q]] >= 0`` (invariance with decay),
    ``a_i^T Q a_i <= b_i^2`` for every row (``E`` inside ``a_i^T x <= b_i``), and
    ``[[umax_j^2, e_j^T Y], [Y^T e_j, Q]] >= 0`` (``|K_j x| <= umax_j`` on ``E``).

    Then ``P = Q^{-1}`` (symmetrised exactly), ``K = Y Q^{-1}``; the level is shrunk
    until every re-derived state and input margin is at least ``backoff`` times its
    bound; the certificate claims slightly less than the re-derived margins, and is
    returned only after :func:`bbverify.kernel.check` says SAFE.

    Examples
    --------
    >>> from bbverify.kernel.lyapunov import ConstrainedLinearSystem
    >>> sys = ConstrainedLinearSystem(A=[[1.1]], B=[[1.0]], H=[[1.0], [-1.0]],
    ...                               h=[1.0, 1.0], umax=[0.5])
    >>> cert = synthesize_lyapunov(sys)
    >>> bool(abs(1.1 + cert.K[0, 0]) <= 0.99)
    True
    """
    if not isinstance(system, ConstrainedLinearSystem):
        raise InvalidArgument(f"system: expected a ConstrainedLinearSystem, got {type(system).__name__}")
    rho = as_positive_float(decay, "decay")
    if rho > 1.0:
        raise InvalidArgument(f"decay: expected a rate in (0, 1], got {decay!r}")
    backoff = as_positive_float(backoff, "backoff", allow_zero=True)
    if backoff >= 0.5:
        raise InvalidArgument(f"backoff: expected a relative slack in [0, 0.5), got {backoff!r}")
    bad = np.flatnonzero(~(system.h > 0.0))
    if bad.size:
        i = int(bad[0])
        raise InfeasibleSynthesis(
            f"h: constraint {system.names[i]!r} has h = {system.h[i]:.6g} <= 0, so it excludes the "
            "origin (or touches it), the centre of every candidate ellipsoid; shift the "
            "coordinates so that an equilibrium lies strictly inside the admissible set"
        )
    Q, Y, status = _solve(system, rho, dict(solver_options or {}))
    P, K = _gains(Q, Y)
    cert = _certify(system, P, K, backoff)
    result = kernel.check(cert, linear_problem(system))
    if not result.is_safe:
        raise SynthesisError(
            f"the solver's result (status {status!r}) does not re-check in the kernel: "
            f"{result.reason}; try a smaller decay or a larger backoff",
            status,
        )
    return cert


def ellipsoid_volume(cert: LyapunovCertificate) -> float:
    """The volume of ``{x^T P x <= level}`` divided by the unit ball's: ``sqrt(level^n / det P)``."""
    P = np.asarray(cert.P, dtype=np.float64)
    sign, logdet = np.linalg.slogdet(P)
    if sign <= 0:
        return math.nan
    return math.exp(0.5 * (P.shape[0] * math.log(cert.level) - logdet))


def _solve(system: ConstrainedLinearSystem, rho: float, options: dict[str, Any]) -> tuple[FloatArray, FloatArray, str]:
    try:
        import cvxpy as cp
    except ImportError as exc:  # pragma: no cover - the [mpc] extra is a test dependency
        raise SynthesisError(
            f"synthesis needs cvxpy and clarabel: pip install 'bbverify[mpc]' ({exc})"
        ) from None
    A, B, H, h, umax = system.A, system.B, system.H, system.h, system.umax
    n, m = system.state_dim, system.input_dim
    Q = cp.Variable((n, n), symmetric=True)
    Y = cp.Variable((m, n))
    AQBY = A @ Q + B @ Y
    inv = cp.bmat([[rho**2 * Q, AQBY.T], [AQBY, Q]])
    constraints = [0.5 * (inv + inv.T) >> 0]
    constraints += [cp.quad_form(H[i], Q) <= float(h[i]) ** 2 for i in range(H.shape[0])]
    for j in range(m):
        row = Y[j:j + 1, :]
        blk = cp.bmat([[np.array([[float(umax[j]) ** 2]]), row], [row.T, Q]])
        constraints.append(0.5 * (blk + blk.T) >> 0)
    problem = cp.Problem(cp.Maximize(cp.log_det(Q)), constraints)
    status = _run(cp, problem, options)
    if status not in _FEASIBLE and status not in _UNBOUNDED:
        # Interior-point methods detect infeasibility poorly with the log-det
        # (exponential) cones; the problem is feasible iff the homogeneous LMI is
        # (every h_i, umax_j > 0: scale Q down), a plain SDP whose infeasibility
        # Clarabel certifies reliably.
        homogeneous = cp.Problem(cp.Minimize(cp.trace(Q)), [constraints[0], Q >> np.eye(n)])
        if _run(cp, homogeneous, options) in _INFEASIBLE:
            status = "infeasible"
    if status in _INFEASIBLE:
        raise InfeasibleSynthesis(
            f"no invariant ellipsoid exists (solver status {status!r}): the pair (A, B) cannot be "
            f"stabilised with decay rate {rho} inside the constraints; check stabilisability, "
            "or raise decay toward 1",
            status,
        )
    if status in _UNBOUNDED:
        raise SynthesisError(
            f"the ellipsoid is unbounded (solver status {status!r}): the admissible polytope "
            "does not bound every state direction; add constraints H x <= h that do",
            status,
        )
    if status not in _FEASIBLE or Q.value is None or Y.value is None:
        raise SynthesisError(f"Clarabel did not solve the invariant-ellipsoid SDP (status {status!r})", status)
    Qv = np.asarray(Q.value, dtype=np.float64)
    Yv = np.asarray(Y.value, dtype=np.float64)
    if not (np.all(np.isfinite(Qv)) and np.all(np.isfinite(Yv))):
        raise SynthesisError(f"the solver returned non-finite values (status {status!r})", status)
    return Qv, Yv, status


def _run(cp: Any, problem: Any, options: dict[str, Any]) -> str:
    with warnings.catch_warnings():
        # cvxpy warns on inaccurate solutions; the status says so, and the kernel decides.
        warnings.simplefilter("ignore", UserWarning)
        try:
            problem.solve(solver=cp.CLARABEL, **options)
        except cp.error.SolverError as exc:
            raise SynthesisError(f"Clarabel failed on the invariant-ellipsoid SDP: {exc}", "solver_error") from None
    return str(problem.status)


def _gains(Q: FloatArray, Y: FloatArray) -> tuple[FloatArray, FloatArray]:
    Q = 0.5 * (Q + Q.T)
    try:
        P = np.linalg.inv(Q)
        K = np.linalg.solve(Q, Y.T).T  # Q symmetric: K = Y Q^{-1}
    except np.linalg.LinAlgError:
        raise SynthesisError("the solver's ellipsoid matrix Q is singular") from None
    P = 0.5 * (P + P.T)  # exactly symmetric: IEEE addition commutes
    return P, np.ascontiguousarray(K)


def _claim(bound: float) -> float:
    """What the certificate claims: a hair below the re-derived bound (never negative)."""
    return max(0.0, bound * (1.0 - 1e-6)) if math.isfinite(bound) else 0.0


def _certify(system: ConstrainedLinearSystem, P: FloatArray, K: FloatArray, backoff: float) -> LyapunovCertificate:
    b = lyapunov_bounds(system, P, K, 1.0)
    if not b.p_min > 0.0:
        raise SynthesisError(f"the solver's P is not positive definite (lambda_min >= {b.p_min:.3g})")
    if not b.invariance > 0.0:
        raise SynthesisError(
            f"the solver's feedback is not shown invariant (lambda_min(P - Acl^T P Acl) >= "
            f"{b.invariance:.3g}); use a decay rate below 1"
        )
    bounds = np.concatenate([system.h, system.umax])
    supports = bounds - np.concatenate([b.state, b.inputs])  # support of E at level 1 (upper bounds)
    scale = np.where(supports > 0, (1.0 - backoff) * bounds / np.where(supports > 0, supports, 1.0), np.inf)
    level = float(min(1.0, float(np.min(scale)) ** 2))
    if not level > 0.0 or not math.isfinite(level):
        raise SynthesisError(f"cannot back the ellipsoid off inside the constraints (level {level!r})")
    for _ in range(8):  # the bounds are not exactly homogeneous in sqrt(level): re-check
        b = lyapunov_bounds(system, P, K, level)
        if np.all(b.state > 0.0) and np.all(b.inputs > 0.0):
            break
        level *= 1.0 - max(backoff, 1e-9)
    else:
        raise SynthesisError("the ellipsoid's margins stay negative after backing off the level")
    return LyapunovCertificate(
        P=_readonly(P), K=_readonly(K), level=level,
        invariance_margin=_claim(b.invariance),
        state_margin=_claim(float(b.state.min())),
        input_margin=_claim(float(b.inputs.min())),
    )


def _readonly(a: FloatArray) -> FloatArray:
    out = np.array(a, dtype=np.float64)
    out.flags.writeable = False
    return out
