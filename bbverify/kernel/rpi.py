"""Kernel check of the robots' terminal *hold* mode: a robust positively invariant set (THM-RPI).

A command sequence for N agents in hold mode has ``2 N + 1`` entries per command:

* ``[a_1x, a_1y, ..., a_Nx, a_Ny, 0]``: open loop, the accelerations are applied;
* ``[h_1x, h_1y, ..., h_Nx, h_Ny, 1]``: *hold*, every agent i applies the fixed linear
  feedback ``a_i = -K (x_i - xh_i)`` with ``xh_i = (h_i, 0)`` (its hold point at rest).

A sequence ending in a hold command hands every agent to its feedback for good (the
last command repeats forever), as :class:`bbverify.plant.FeedbackModePlant` does for
the Lyapunov case.

Trusted setup (once per problem, :func:`verify_hold_set`, exact rational arithmetic):
with ``A_K = A - B K`` (exact, from the float matrices) and the disturbance box
``W = [-w, w]``, the set

    Omega = (1 - alpha)^-1 (W ⊕ A_K W ⊕ ... ⊕ A_K^(N-1) W)

is robust positively invariant, ``A_K Omega ⊕ W ⊆ Omega``, as soon as
``A_K^N W ⊆ alpha W`` (Rakovic, Kerrigan, Kouramas, Mayne, "Invariant approximations
of the minimal robust positively invariant set", IEEE TAC 50(3), 2005, Theorem 1;
proof in ``proofs/THM-RPI.md``). The containment of a zonotope in a box is exact
(row sums of absolute values); the kernel evaluates it in ``fractions.Fraction``, so
no solver and no rounding enters the invariance claim. The interval hulls of
``Omega`` and of ``K Omega`` are computed exactly and rounded up once.

Per certificate (:func:`hold_terminal_margins`, outward-rounded floats): with the
final reach set ``X`` of each agent (a sound zonotope from the reach library) and
``E = X - xh``, every later state satisfies ``x_{K+t} - xh ∈ A_K^t E ⊕ Omega`` for
``t < T``, and ``x_{K+t} - xh ∈ (1 + beta) Omega`` for ``t >= T`` when
``A_K^T E ⊆ beta W``. The kernel checks the speed, input and pairwise-separation
bounds over the interval hulls of these sets (``T`` transient steps, then the
enlarged invariant set forever).

Between samples (the problem's ``separation="continuous"``, the default; THM-RPI
(H6)): within a hold step the position is the chord between the two samples plus
``sigma a_t``, ``sigma in [-dt^2 / 8, dt^2 / 2]`` (the model's own straight motion, or
a zero-order-hold arc of the double integrator such as
``p_t + s dt v_t + s^2 dt^2 a_t / 2``), so every pair's relative position lies in the
convex hull of the two samples' difference sets plus the acceleration term; the
kernel bounds it for every tracked step and pair (a cheap endpoint bound, then the
best template direction where that fails), and once for every step after ``T``
(both samples in the same convex set). ``separation="samples"`` checks the samples
only (the paper's check).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from fractions import Fraction
from typing import Any, ClassVar

import numpy as np
from numpy.typing import NDArray

from bbverify.certificates import Certificate, register_certificate
from bbverify.errors import InvalidArgument, MalformedCertificate
from bbverify.kernel import Problem, register
from bbverify.kernel._guard import guarded
from bbverify.kernel.reach_certificate import (
    ReachCertificate,
    ReachSpec,
    _array,
    check_reach_certificate,
)
from bbverify.verdict import CheckResult
from reach import _tolerance as tol
from reach.reachability import BlockReachSequence, direction_distance_bound

__all__ = [
    "HOLD",
    "OPEN_LOOP",
    "HoldReachCertificate",
    "HoldSet",
    "HoldSpec",
    "check_hold_reach_certificate",
    "disturbance_covered",
    "double_integrator_step",
    "hold_beta",
    "hold_points_at_rest",
    "hold_terminal_margins",
    "split_hold_commands",
    "verify_hold_set",
]

FloatArray = NDArray[np.float64]
Matrix = list[list[Fraction]]

#: Mode codes (the last entry of a command).
OPEN_LOOP, HOLD = 0.0, 1.0


@dataclass(frozen=True, eq=False)
class HoldSpec:
    """The trusted hold mode of a problem (goes in ``Problem.extra["hold"]``).

    Attributes
    ----------
    gain
        ``K``, shape ``(m, s)``: agent i applies ``a_i = -K (x_i - xh_i)`` in hold.
    w
        Half-widths ``(s,)`` of the per-step disturbance box ``W = [-w, w]`` (it must
        contain the reach problem's disturbance set).
    terms
        ``N >= 1``, the number of Minkowski terms of ``Omega``.
    alpha
        In ``[0, 1)``: the claim ``A_K^N W ⊆ alpha W``.
    transient
        ``T >= 0``: steps of the converging phase tracked explicitly.
    """

    gain: FloatArray
    w: FloatArray
    terms: int
    alpha: float
    transient: int = 60
    _cache: dict[str, Any] = field(default_factory=dict, repr=False, compare=False)

    def __post_init__(self) -> None:
        K = np.array(self.gain, dtype=np.float64)
        w = np.array(self.w, dtype=np.float64)
        if K.ndim != 2 or not np.isfinite(K).all():
            raise InvalidArgument(f"gain: expected a finite (m, s) matrix, got shape {K.shape}")
        if w.shape != (K.shape[1],) or not np.isfinite(w).all() or not (w > 0.0).all():
            raise InvalidArgument(f"w: expected {K.shape[1]} finite half-widths > 0, got {self.w!r}")
        for name, lo in (("terms", 1), ("transient", 0)):
            v = getattr(self, name)
            if isinstance(v, bool) or int(v) != v or v < lo:
                raise InvalidArgument(f"{name}: expected an integer >= {lo}, got {v!r}")
            object.__setattr__(self, name, int(v))
        a = float(self.alpha)
        if not 0.0 <= a < 1.0:
            raise InvalidArgument(f"alpha: expected a number in [0, 1), got {self.alpha!r}")
        K.flags.writeable = False
        w.flags.writeable = False
        object.__setattr__(self, "gain", K)
        object.__setattr__(self, "w", w)
        object.__setattr__(self, "alpha", a)


@dataclass(frozen=True)
class HoldSet:
    """The verified invariant set of a :class:`HoldSpec` (derived by the kernel).

    Attributes
    ----------
    omega
        ``(s,)`` upper bounds of the half-widths of the interval hull of ``Omega``.
    omega_input
        ``(m,)`` upper bounds of the half-widths of the interval hull of ``K Omega``.
    powers
        ``(T + 1, s, s)`` the entries of ``A_K^t`` rounded to nearest.
    input_powers
        ``(T + 1, m, s)`` the entries of ``K A_K^t`` rounded to nearest.
    directions
        ``(M, 2)`` the template directions ``(cos, sin)(2 pi k / M)``.
    support_position, support_velocity, support_input
        ``(M,)`` upper bounds of the support functions of the position and velocity
        projections of ``Omega`` and of ``K Omega`` in the template directions.
    partial_position, partial_velocity, partial_input
        ``(T + 1, M)``: the same for ``F_t = W ⊕ A_K W ⊕ ... ⊕ A_K^(t-1) W`` (the
        disturbances collected during the first t hold steps; ``F_0 = {0}``), and the
        supports of ``Omega`` where ``t > N`` (``F_t ⊆ Omega`` for every t).
    sec
        An upper bound of ``1 / (cos(pi / M) - 1e-9)``: for a set S symmetric about
        its centre, ``max |y| over S <= sec * max_k h_S(d_k)``.
    """

    omega: FloatArray
    omega_input: FloatArray
    powers: FloatArray
    input_powers: FloatArray
    directions: FloatArray
    support_position: FloatArray
    support_velocity: FloatArray
    support_input: FloatArray
    partial_position: FloatArray
    partial_velocity: FloatArray
    partial_input: FloatArray
    sec: float


def _frac_matrix(a: FloatArray) -> Matrix:
    return [[Fraction(float(v)) for v in row] for row in np.asarray(a, dtype=np.float64)]


def _matmul(a: Matrix, b: Matrix) -> Matrix:
    return [[sum((a[i][k] * b[k][j] for k in range(len(b))), Fraction(0)) for j in range(len(b[0]))]
            for i in range(len(a))]


def _float_or_inf(q: Fraction) -> float:
    """``float(q)`` (correctly rounded), or +-inf where ``|q|`` is beyond the binary64 range."""
    try:
        return float(q)
    except OverflowError:
        return math.inf if q > 0 else -math.inf


def _up(q: Fraction) -> float:
    """The smallest float >= q (q finite; inf beyond the binary64 range)."""
    f = _float_or_inf(q)
    if not math.isfinite(f):
        return f
    return f if Fraction(f) >= q else math.nextafter(f, math.inf)


def _abs_rowsums(m: Matrix, w: list[Fraction]) -> list[Fraction]:
    return [sum((abs(v) * wj for v, wj in zip(row, w)), Fraction(0)) for row in m]


#: Number of template directions for the 2-D norms and distances (ours: the
#: polygon bound overestimates a norm by at most 1 / cos(pi / 24) - 1 = 0.9%).
TEMPLATE_DIRECTIONS = 24


def verify_hold_set(
    hold: HoldSpec, A: FloatArray, B: FloatArray,
    position_dims: tuple[int, int] = (0, 1), velocity_dims: tuple[int, int] = (2, 3),
) -> HoldSet | str:
    """Verify ``A_K^N W ⊆ alpha W`` exactly and derive :class:`HoldSet` (or say why not).

    Parameters
    ----------
    hold
        The hold mode.
    A, B
        One agent's dynamics ``x+ = A x + B a + w`` (floats, taken as exact).

    Returns
    -------
    HoldSet or str
        The set's bounds, or the reason the invariance claim fails. Cached on
        ``hold`` per ``(A, B)``.

    Notes
    -----
    Exact rational arithmetic (``fractions.Fraction``) for the invariance claim and
    the hulls of ``Omega`` and ``K Omega``, each rounded up once at the end.
    """
    A = np.asarray(A, dtype=np.float64)
    B = np.asarray(B, dtype=np.float64)
    s, m = B.shape
    if A.shape != (s, s) or hold.gain.shape != (m, s) or m != 2:
        return f"hold: gain has shape {hold.gain.shape}, the agent has {m} inputs (need 2) and {s} states"
    key = A.tobytes() + B.tobytes() + repr((position_dims, velocity_dims)).encode()
    cached = hold._cache.get("set")
    if cached is not None and cached[0] == key:
        out: HoldSet | str = cached[1]
        return out
    Kf = _frac_matrix(hold.gain)
    BK = _matmul(_frac_matrix(B), Kf)
    Af = _frac_matrix(A)
    AK = [[Af[i][j] - BK[i][j] for j in range(s)] for i in range(s)]
    w = [Fraction(float(v)) for v in hold.w]
    alpha = Fraction(hold.alpha)
    scale = 1 / (1 - alpha)
    N, T = hold.terms, hold.transient
    power: Matrix = [[Fraction(int(i == j)) for j in range(s)] for i in range(s)]
    omega = [Fraction(0)] * s
    omega_u = [Fraction(0)] * m
    M = TEMPLATE_DIRECTIONS
    theta = 2.0 * np.pi * np.arange(M) / M
    dirs = np.stack([np.cos(theta), np.sin(theta)], axis=1)
    pos, vel = list(position_dims), list(velocity_dims)
    powers = np.empty((T + 1, s, s))
    input_powers = np.empty((T + 1, m, s))
    partial = np.empty((3, T + 1, M))
    result: HoldSet | str
    # Rounded-to-nearest powers (|F_t - A_K^t| <= u |F_t| entrywise) for the
    # template supports, which are float sums made sound by tol.round_up.
    Fw = np.empty((N, 3, 2, s))
    for t in range(max(N, T) + 1):
        KP = _matmul(Kf, power)
        F = np.array([[_float_or_inf(v) for v in row] for row in power])
        FK = np.array([[_float_or_inf(v) for v in row] for row in KP])
        if not (np.isfinite(F).all() and np.isfinite(FK).all()):
            # Red team 3: a Fraction beyond the float range raised OverflowError, which
            # the guard reported as a malformed *certificate*; it is the problem's hold mode.
            result = f"hold: A_K^{t} or K A_K^{t} leaves the binary64 range (the hold mode cannot be checked)"
            hold._cache["set"] = (key, result)
            return result
        if t <= T:
            powers[t] = F
            input_powers[t] = FK
        if t < N:
            Fw[t] = np.stack([F[pos], F[vel], FK]) * hold.w
        if t < N:
            omega = [o + r for o, r in zip(omega, _abs_rowsums(power, w))]
            omega_u = [o + r for o, r in zip(omega_u, _abs_rowsums(KP, w))]
        if t == N:
            rows = _abs_rowsums(power, w)
            bad = [r for r in range(s) if not rows[r] <= alpha * w[r]]
            if bad:
                result = (f"hold: A_K^{N} W is not inside {hold.alpha:g} W (row {bad[0]}: "
                          f"{_float_or_inf(rows[bad[0]]):.6g} > {_float_or_inf(alpha * w[bad[0]]):.6g})")
                hold._cache["set"] = (key, result)
                return result
        power = _matmul(AK, power)
    for arr in (powers, input_powers):
        arr.flags.writeable = False
    om = np.array([_up(scale * o) for o in omega])
    ou = np.array([_up(scale * o) for o in omega_u])
    if not (np.isfinite(om).all() and np.isfinite(ou).all()):
        result = "hold: the hull of Omega or K Omega leaves the binary64 range (w too large)"
        hold._cache["set"] = (key, result)
        return result
    om.flags.writeable = False
    ou.flags.writeable = False
    # h_{F_t}(d) = sum_{j<t} sum_c |d . F_j[:, c]| w_c, cumulative over j. The inner
    # 2-term dot products may cancel, so the margin is taken on the magnitude
    # sum_{j<t} sum_c sum_r |d_r| |F_j[r, c]| w_c (Higham's bound for a chain of at most
    # 2 + s + N terms), which also covers the u |F| error of the rounded powers and
    # the rounding of the products by w (each at most u of the same magnitude).
    terms = np.abs(np.einsum("kr,jqrc->jqkc", dirs, Fw)).sum(axis=3)  # (N, 3, M)
    mags = np.einsum("kr,jqrc->jqk", np.abs(dirs), np.abs(Fw))
    cum = np.concatenate([np.zeros((1, 3, M)), np.cumsum(terms, axis=0)])  # (N + 1, 3, M)
    cum_mag = np.concatenate([np.zeros((1, 3, M)), np.cumsum(mags, axis=0)])
    cum = cum + tol.margin(cum_mag, 2 * N * s + 8) + tol.margin(cum, 1)
    scale_up = _up(scale)
    sup = [tol.round_up(cum[N, q] * scale_up, 2) for q in range(3)]
    for q in range(3):
        partial[q, : min(T, N) + 1] = cum[: min(T, N) + 1, q]
        partial[q, N + 1 :] = sup[q]
    for arr in (*sup, dirs, *partial):
        arr.flags.writeable = False
    sec = math.nextafter(1.0 / (math.cos(math.pi / M) - 1e-9), math.inf) * (1.0 + 4.0 * tol.UNIT_ROUNDOFF)
    result = HoldSet(om, ou, powers, input_powers, dirs, sup[0], sup[1], sup[2],
                     partial[0], partial[1], partial[2], sec)
    hold._cache["set"] = (key, result)
    return result


def split_hold_commands(commands: FloatArray, n_agents: int) -> tuple[FloatArray, FloatArray] | str:
    """Split a hold-mode sequence into its open-loop prefix and hold points.

    Returns
    -------
    (prefix, holds) or str
        ``prefix`` ``(K - 1, 2 N)`` accelerations and ``holds`` ``(N, 2)``; or the
        reason the sequence is not "open loop, ..., open loop, hold" (modes must be
        exactly 0 then exactly 1).
    """
    U = np.asarray(commands, dtype=np.float64)
    if U.ndim != 2 or U.shape[0] < 1 or U.shape[1] != 2 * n_agents + 1:
        return f"hold: commands must have shape (K >= 1, {2 * n_agents + 1}), got {U.shape}"
    if not np.isfinite(U).all():
        return "hold: commands hold NaN or inf"
    modes = U[:, -1]
    if not (np.all(modes[:-1] == OPEN_LOOP) and modes[-1] == HOLD):
        return "hold: the modes must be 0 (open loop) on every command but the last, and 1 (hold) on the last"
    return U[:-1, :-1], U[-1, :-1].reshape(n_agents, 2)


def _supports(rows: FloatArray, D: FloatArray, G: FloatArray, magD: FloatArray, absG1: FloatArray,
              dirs: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Centres, radius supports and centre error bounds of the images ``R_t (Z_i - xh_i)``.

    ``rows`` is ``(T, 2, s)`` (rows of ``F_t`` or ``K F_t``). Returns ``yc``
    ``(T, N, 2)`` the computed centres, ``r`` ``(T, N, M)`` upper bounds of
    ``sum_p |d_k . (R_t g_p)|`` (``R_t`` the exact matrix that ``rows`` rounds,
    within ``u |rows|`` per entry), and ``ec`` ``(T, N, M)`` bounds of
    ``|d_k . (yc - R_t (c - xh))|``.
    """
    n_terms = G.shape[2] + D.shape[1] + 8
    T, M, s = rows.shape[0], dirs.shape[0], rows.shape[2]
    yc = (rows.reshape(T * 2, s) @ D.T).reshape(T, 2, -1).transpose(0, 2, 1)
    DR = (dirs @ rows).reshape(T * M, s)  # d_k . R_t, (T M, s)
    N, p = G.shape[0], G.shape[2]
    G2 = G.transpose(1, 0, 2).reshape(s, N * p)
    r = np.abs(DR @ G2).reshape(T, M, N, p).sum(axis=3).transpose(0, 2, 1)  # (T, N, M)
    ADR = (np.abs(dirs) @ np.abs(rows)).reshape(T * M, s)
    mag_g = (absG1 @ ADR.T).reshape(-1, T, M).transpose(1, 0, 2)
    mag_c = (magD @ ADR.T).reshape(-1, T, M).transpose(1, 0, 2)
    return yc, r + tol.margin(mag_g + r, n_terms), tol.margin(mag_c, n_terms)


def _max_norm_up(center_support: FloatArray, radius: FloatArray, sec: float) -> FloatArray:
    """``sec * max_k (d_k . c + r_k)`` rounded up, over the last axis: a bound of the largest norm."""
    h = center_support + radius
    h = h + tol.margin(np.abs(center_support) + radius, 2)
    top = h.max(axis=-1)
    out: FloatArray = top * sec + tol.margin(top * sec, 2)
    return out


def _pair_lower(cd: FloatArray, err: FloatArray, ri: FloatArray, rj: FloatArray, dirs: FloatArray) -> FloatArray:
    """Lower bounds of ``|y|`` over pair difference sets ``cd ± (r_i + r_j)`` (per pair).

    ``cd`` is ``(..., 2)``, ``err, ri, rj`` are ``(..., M)``. The direction is the
    template direction nearest to the centre difference; any direction gives a sound
    bound (``|y| >= d . y / |d|``).
    """
    M = dirs.shape[0]
    k = np.mod(np.rint(np.arctan2(cd[..., 1], cd[..., 0]) / (2.0 * np.pi / M)), M).astype(np.intp)
    d = dirs[k]
    pick = k[..., None]
    proj = (d * cd).sum(axis=-1)
    rad = np.take_along_axis(ri, pick, -1)[..., 0] + np.take_along_axis(rj, pick, -1)[..., 0]
    e = np.take_along_axis(err, pick, -1)[..., 0]
    m = proj - rad - e - tol.margin((np.abs(d) * np.abs(cd)).sum(axis=-1) + rad + e, 4)
    return direction_distance_bound(m, d)


def _pair_projections(cd: FloatArray, err: FloatArray, ri: FloatArray, rj: FloatArray,
                      dirs: FloatArray) -> FloatArray:
    """Lower bounds ``(..., M)`` of ``min d_k . y`` over pair difference sets, every template direction.

    ``cd`` is ``(..., 2)`` (the computed centre differences), ``err, ri, rj`` are
    ``(..., M)`` (centre error and the two radius supports). Each entry is
    ``d_k . cd - r_i - r_j - err``, rounded down (the 2-term products and the three
    subtractions, inside ``tol.margin`` of their magnitude).
    """
    proj = cd @ dirs.T
    rad = ri + rj
    out: FloatArray = proj - rad - err - tol.margin(np.abs(cd) @ np.abs(dirs).T + rad + err, 4)
    return out


def double_integrator_step(spec: Any) -> float | str:
    """The step ``dt`` of the problem's agents if they are planar double integrators, else why not.

    Exact structure test: ``A = [[I, dt I], [0, I]]`` and ``B = [[0], [dt I]]`` on the
    spec's position and velocity coordinates (4 states, 2 inputs), bit for bit. The
    between-samples bound of the hold phase (:func:`hold_terminal_margins`) rests on
    this model of the motion within a step.
    """
    A = np.asarray(spec.system.A, dtype=np.float64)
    B = np.asarray(spec.system.B, dtype=np.float64)
    why = "hold: separation between samples needs planar double integrators (A = [[I, dt I], [0, I]], B = [[0], [dt I]])"
    if A.shape != (4, 4) or B.shape != (4, 2):
        return why
    pos, vel = list(spec.position_dims), list(spec.velocity_dims)
    dt = float(A[pos[0], vel[0]])
    if not (math.isfinite(dt) and dt > 0.0):
        return why
    want_a = np.eye(4)
    want_a[pos, vel] = dt
    want_b = np.zeros((4, 2))
    want_b[vel, [0, 1]] = dt
    if not (np.array_equal(A, want_a) and np.array_equal(B, want_b)):
        return why
    return dt


def _accel_offsets(h_plus: FloatArray, h_minus: FloatArray, hi: float, lo: float) -> tuple[FloatArray, FloatArray]:
    """Upper bounds of ``max sigma d . a`` and ``max sigma (-d) . a`` over ``sigma in [-lo, hi]``, ``a in A``.

    ``h_plus``, ``h_minus`` are upper bounds of ``max_A d . a`` and ``max_A -d . a``
    (any sign), ``hi, lo >= 0`` rounded up. ``max_sigma sigma x = max(hi x, -lo x)``
    and the maximum over ``A`` of each branch is ``hi h_plus`` or ``lo h_minus``
    (``sigma = 0`` gives 0). Each product is rounded up by ``tol.margin``.
    """
    gp = np.maximum(np.maximum(hi * h_plus, lo * h_minus), 0.0)
    gm = np.maximum(np.maximum(hi * h_minus, lo * h_plus), 0.0)
    return gp + tol.margin(gp, 1), gm + tol.margin(gm, 1)


def _segment_lower(m0: FloatArray, m1: FloatArray, gm_i: FloatArray, gp_j: FloatArray,
                   dirs: FloatArray) -> FloatArray:
    """Lower bounds of ``|p_i(s) - p_j(s)|`` over a step, best template direction, ``(...)``.

    ``m0, m1`` ``(..., M)`` lower-bound ``min d_k . y`` over the pair's difference
    sets at the step's two samples (so over their convex hull: a linear function on
    a hull is smallest at a point of one of the sets); ``gm_i`` and ``gp_j`` bound the
    acceleration terms ``max sigma (-d_k) . a_i`` and ``max sigma d_k . a_j``. The
    difference ``min(m0, m1) - gm_i - gp_j`` (rounded down) bounds ``min d_k . (p_i(s) - p_j(s))``,
    :func:`direction_distance_bound` turns it into a distance for each ``k``, and
    the best ``k`` is kept (each one is sound).
    """
    lo = np.minimum(m0, m1)
    g = gm_i + gp_j
    m = lo - g - tol.margin(np.abs(lo) + g, 2)
    out: FloatArray = direction_distance_bound(m, dirs).max(axis=-1)
    return out


#: Generators kept per agent before the hold terminal's transient (ours): the rest
#: go into their interval hull (Girard's reduction), a sound outer approximation.
KEPT_GENERATORS = 8


def _reduce(G: FloatArray) -> FloatArray:
    """Outer approximation ``Z(c, [G_keep, diag(sum |G_rest|)]) ⊇ Z(c, G)`` per agent.

    Soundness: result ⊇ exact set (``sum_j |g_j|`` rounded up by ``tol.round_up``).
    """
    _, s, p = G.shape
    if p <= KEPT_GENERATORS + s:
        return G
    norms = np.abs(G).sum(axis=1)  # (N, p)
    order = np.argsort(-norms, axis=1, kind="stable")
    keep = np.take_along_axis(G, order[:, None, :KEPT_GENERATORS], axis=2)
    rest = np.take_along_axis(G, order[:, None, KEPT_GENERATORS:], axis=2)
    box = tol.round_up(np.abs(rest).sum(axis=2), p)  # (N, s)
    out: FloatArray = np.concatenate([keep, box[:, :, None] * np.eye(s)[None]], axis=2)
    return out


def hold_beta(D: FloatArray, magD: FloatArray, G: FloatArray, absG1: FloatArray, F: FloatArray,
              w: FloatArray) -> FloatArray:
    """``beta_i`` with ``A_K^T (Z_i - xh_i) ⊆ beta_i W`` for every agent, ``(N,)``.

    ``D`` ``(N, s)`` are the computed centres ``c_i - xh_i`` (within ``u magD``),
    ``G`` ``(N, s, p)`` the generators, ``absG1 = sum_p |G|``, ``F`` the rounded
    ``A_K^T`` (within ``u |F|`` per entry) and ``w`` the half-widths of ``W``.
    ``ext`` bounds the exact support ``|(A_K^T (c - xh))_r| + sum_p |(A_K^T g_p)_r|``
    from above: the centre's product, the radius's products and sum and the
    errors of ``D`` and ``F`` all lie inside ``tol.margin`` of the magnitude
    ``magD |F|^T + absG1 |F|^T + rad`` (chains of at most ``p + s + 8`` terms; the
    ``TINY`` there covers underflow). The quotient by ``w`` and the maximum lose at
    most ``u`` relative, or ``2**-1075`` absolute in underflow; the factor
    ``1 + 4 u`` covers the first, and the caller's ``(1 + beta) (1 + 4 u)`` the second.

    Soundness: result >= the exact ``max_r sup |(A_K^T e)_r| / w_r`` over ``e in Z_i - xh_i``.
    """
    s = D.shape[1]
    ce = D @ F.T
    rad = np.abs(np.einsum("rs,nsp->nrp", F, G)).sum(axis=2)
    mag = magD @ np.abs(F).T + absG1 @ np.abs(F).T + rad
    ext = np.abs(ce) + rad + tol.margin(mag, G.shape[2] + s + 8)
    out: FloatArray = (ext / w).max(axis=1) * (1.0 + 4.0 * tol.UNIT_ROUNDOFF)
    return out


def hold_terminal_margins(
    seq: BlockReachSequence, spec: Any, hold: HoldSpec, hset: HoldSet, holds: FloatArray
) -> tuple[float, str]:
    """Check the hold terminal over the final reach set; return ``(margin, reason)``.

    Parameters
    ----------
    seq
        The reach sequence of the open-loop prefix (its last step is where the hold
        starts).
    spec
        The :class:`~bbverify.kernel.reach_certificate.ReachSpec` (limits, dims, and
        ``separation``: with ``"continuous"`` the pairs are also checked between
        samples, over every hold step, forever).
    hold, hset
        The hold mode and its verified set.
    holds
        ``(N, 2)`` hold points.

    Returns
    -------
    (float, str)
        The smallest margin and ``''`` when every bound holds; otherwise the failing
        margin and the reason.

    Notes
    -----
    For agent i with final set ``Z(c, G) ⊇ X`` and ``xh = (h, 0)``: for ``t <= T``
    every state lies in ``xh + A_K^t (Z - xh) ⊕ F_t`` (``F_t ⊆ Omega``), whose
    projections have the support ``d . R (c - xh) + sum_p |d . R g_p| + h_F_t(d)`` (``R`` the rows of
    ``A_K^t`` or ``K A_K^t``); for ``t >= T``, ``beta_i`` bounds ``A_K^T (Z - xh)``
    in units of ``w`` and every later state lies in ``xh + (1 + beta_i) Omega``.
    Norms are bounded by the template polygon (``sec * max_k h(d_k)``), distances at
    the samples by the template direction nearest to the centre difference, all
    rounded outward (``F_t`` differs from ``A_K^t`` by at most ``u |F_t|`` per entry,
    inside the margins' magnitudes).

    Between samples (``separation="continuous"``, THM-RPI (H6)): during hold step t
    agent i's position at ``s in [0, 1]`` is ``(1 - s) p_t + s p_(t+1) + sigma a_t``
    with ``sigma in [-dt^2 / 8, dt^2 / 2]`` (``sigma = 0`` is the model's own motion,
    velocity held over the step; ``s^2 dt^2 / 2`` the zero-order-hold path
    ``p_t + s dt v_t + s^2 dt^2 a_t / 2`` with the position disturbance accruing
    linearly; ``-s (1 - s) dt^2 / 2`` a zero-order hold between the samples), and
    ``a_t = -K e_t``. So ``d . (p_i - p_j)`` is at least
    ``min(m_t(d), m_(t+1)(d)) - max sigma (-d) . a_i - max sigma d . a_j``, with
    ``m_t(d)`` the minimum of ``d . y`` over the pair's difference set at sample t;
    the kernel takes the best of the template directions for every step
    ``t = 0 .. T - 1`` (steps ``T - 1 -> T`` included) and, after ``T``, for the
    segments inside ``xh + (1 + beta_i) Omega`` (both ends in the same convex set,
    ``a_t`` in ``(1 + beta_i) K Omega``).
    """
    N, s = seq.n_agents, seq.agent_states
    K = seq.horizon
    pos, vel = list(spec.position_dims), list(spec.velocity_dims)
    holds = np.asarray(holds, dtype=np.float64)
    why = hold_points_at_rest(spec.system.A, holds, spec.position_dims)
    if why:
        return -math.inf, why
    continuous = spec.separation == "continuous"
    hi = lo = dt = 0.0
    if continuous:
        step = double_integrator_step(spec)
        if isinstance(step, str):
            return -math.inf, step
        dt = step
        # sigma in [-dt^2 / 8, dt^2 / 2], both ends rounded up (one rounding in dt * dt,
        # the scalings by powers of two are exact).
        hi = float(tol.round_up(dt * dt * 0.5, 1))
        lo = float(tol.round_up(dt * dt * 0.125, 1))
    C = np.empty((N, s))
    Gs = []
    for i in range(N):
        Z = seq.agent(K, i)
        C[i] = Z.center
        Gs.append(np.asarray(Z.generators))
    G = _reduce(np.stack(Gs))  # (N, s, p)
    XH = np.zeros((N, s))
    XH[:, pos] = holds
    D = C - XH  # rounding: |D - (C - XH)| <= u |D|, inside the magnitude |C| + |XH|
    magD = np.abs(C) + np.abs(XH)
    absG1 = np.abs(G).sum(axis=2)  # (N, s)
    T = hold.transient
    dirs, sec = hset.directions, hset.sec
    ad = np.abs(dirs).T
    ia, ja = spec.pairs
    worst = math.inf
    if T:
        F, FK = hset.powers[: T + 1], hset.input_powers[:T]
        vc, vr, ve = _supports(F[:T, vel], D, G, magD, absG1, dirs)
        speed = _max_norm_up(vc @ dirs.T + ve, vr + hset.partial_velocity[:T, None], sec)  # (T, N)
        if not (speed <= spec.v_max).all():
            t, i = (int(v) for v in np.argwhere(~(speed <= spec.v_max))[0])
            return spec.v_max - float(speed[t, i]), (
                f"hold: speed bound {speed[t, i]:.6g} > v_max for agent {i} at hold step {t}")
        uc, ur, ue = _supports(FK, D, G, magD, absG1, dirs)
        acc = _max_norm_up(uc @ dirs.T + ue, ur + hset.partial_input[:T, None], sec)
        if not (acc <= spec.a_max).all():
            t, i = (int(v) for v in np.argwhere(~(acc <= spec.a_max))[0])
            return spec.a_max - float(acc[t, i]), (
                f"hold: input bound {acc[t, i]:.6g} > a_max for agent {i} at hold step {t}")
        # Positions at hold steps 0 .. T (step T closes the last tracked segment).
        pc, pr, pe = _supports(F[:, pos], D, G, magD, absG1, dirs)
        absolute = pc + holds  # (T + 1, N, 2)
        err = pe + tol.margin(np.abs(pc) + np.abs(holds), 2) @ ad
        r_all = pr + hset.partial_position[: T + 1, None]
        cd = absolute[:, ia] - absolute[:, ja]
        err_p = err[:, ia] + err[:, ja] + tol.margin(np.abs(absolute[:, ia]) + np.abs(absolute[:, ja]), 2) @ ad
        sep_all = _pair_lower(cd, err_p, r_all[:, ia], r_all[:, ja], dirs)  # (T + 1, P)
        sep = sep_all[:T]
        if not (sep > spec.d_min).all():
            t, q = (int(v) for v in np.argwhere(~(sep > spec.d_min))[0])
            return float(sep[t, q]) - spec.d_min, (
                f"hold: agents ({int(ia[q])}, {int(ja[q])}) not separated at hold step {t} "
                f"(lower bound {sep[t, q]:.6g} <= d_min)")
        worst = min(worst, float((spec.v_max - speed).min()), float((spec.a_max - acc).min()),
                    float(sep.min()) - spec.d_min)
        if continuous:
            # Tier 0 (cheap, every step and pair): |y(s)| >= min(|y_t|, |y_(t+1)|) - |y_(t+1) - y_t| / 2
            # on the chord, |y_(t+1) - y_t| <= dt (|v_i| + |v_j|) + |w_i| + |w_j| (position parts),
            # and the arc term moves it by at most hi (|a_i| + |a_j|) (hi >= lo).
            w_pos = math.nextafter(math.hypot(float(hold.w[pos[0]]), float(hold.w[pos[1]])), math.inf)
            chord = tol.round_up(dt * (speed[:, ia] + speed[:, ja]) + 2.0 * w_pos, 3)
            arc = tol.round_up(hi * (acc[:, ia] + acc[:, ja]), 2)
            near = np.minimum(sep_all[:-1], sep_all[1:])
            slack = 0.5 * chord + arc
            seg = near - slack - tol.margin(np.abs(near) + slack, 2)  # (T, P)
            ts, qs = np.nonzero(~(seg > spec.d_min))
            if ts.size:
                # Tier 1 where tier 0 does not suffice: the best template direction over the
                # hull of the two samples' difference sets, minus the arc term's support.
                # Supports of K e over the input sets (centre projection, its error, the
                # radius, F_t's part; one more margin for the 2-term products and the sums),
                # for d_k and -d_k (the radius parts are even in d).
                cen = uc @ dirs.T  # (T, N, M)
                spread = ue + ur + hset.partial_input[:T, None]
                spread = spread + tol.margin(np.abs(uc) @ ad + spread, 4)
                # a = -K e: max_a d . a = max_{K e} (-d) . (K e).
                gp, gm = _accel_offsets(spread - cen, spread + cen, hi, lo)
                i_s, j_s = ia[qs], ja[qs]
                m0 = _pair_projections(cd[ts, qs], err_p[ts, qs], r_all[ts, i_s], r_all[ts, j_s], dirs)
                m1 = _pair_projections(cd[ts + 1, qs], err_p[ts + 1, qs], r_all[ts + 1, i_s],
                                       r_all[ts + 1, j_s], dirs)
                seg[ts, qs] = np.maximum(seg[ts, qs], _segment_lower(m0, m1, gm[ts, i_s], gp[ts, j_s], dirs))
            if not (seg > spec.d_min).all():
                t, q = (int(v) for v in np.argwhere(~(seg > spec.d_min))[0])
                return float(seg[t, q]) - spec.d_min, (
                    f"hold: agents ({int(ia[q])}, {int(ja[q])}) not separated between hold steps {t} "
                    f"and {t + 1} (lower bound {seg[t, q]:.6g} <= d_min)")
            worst = min(worst, float(seg.min()) - spec.d_min)
    beta = hold_beta(D, magD, G, absG1, hset.powers[T], hold.w)
    f = (1.0 + beta) * (1.0 + 4.0 * tol.UNIT_ROUNDOFF)  # (N,)
    zero = np.zeros((N, dirs.shape[0]))
    speed_f = _max_norm_up(zero, f[:, None] * hset.support_velocity, sec)
    acc_f = _max_norm_up(zero, f[:, None] * hset.support_input, sec)
    if not (speed_f <= spec.v_max).all():
        i = int(np.argmax(speed_f))
        return spec.v_max - float(speed_f[i]), f"hold: speed bound {speed_f[i]:.6g} > v_max over (1 + beta) Omega"
    if not (acc_f <= spec.a_max).all():
        i = int(np.argmax(acc_f))
        return spec.a_max - float(acc_f[i]), f"hold: input bound {acc_f[i]:.6g} > a_max over (1 + beta) Omega"
    r_f = f[:, None] * hset.support_position
    r_f = r_f + tol.margin(r_f, 2)
    cd_f = holds[ia] - holds[ja]
    err_f = tol.margin((np.abs(holds[ia]) + np.abs(holds[ja])) @ np.abs(dirs).T, 2)
    sep_f = _pair_lower(cd_f, err_f, r_f[ia], r_f[ja], dirs)
    if not (sep_f > spec.d_min).all():
        q = int(np.argmin(sep_f))
        return float(sep_f[q]) - spec.d_min, (
            f"hold: hold points of agents ({int(ia[q])}, {int(ja[q])}) too close: lower bound {sep_f[q]:.6g} "
            f"<= d_min (hold points farther apart than d_min plus both sets' radii)")
    worst = min(worst, float((spec.v_max - speed_f).min()), float((spec.a_max - acc_f).min()),
                float(sep_f.min()) - spec.d_min)
    if continuous:
        # Forever: both ends of every later segment lie in xh + (1 + beta) Omega (convex),
        # and a_t in (1 + beta) K Omega, symmetric: its support is the same for d and -d.
        proj_f = _pair_projections(cd_f, err_f, r_f[ia], r_f[ja], dirs)  # (P, M)
        h_u = f[:, None] * hset.support_input
        h_u = h_u + tol.margin(h_u, 2)
        gp_f, gm_f = _accel_offsets(h_u, h_u, hi, lo)
        seg_f = _segment_lower(proj_f, proj_f, gm_f[ia], gp_f[ja], dirs)  # (P,)
        if not (seg_f > spec.d_min).all():
            q = int(np.argmin(seg_f))
            return float(seg_f[q]) - spec.d_min, (
                f"hold: agents ({int(ia[q])}, {int(ja[q])}) not separated between samples inside their "
                f"(1 + beta) Omega sets (lower bound {seg_f[q]:.6g} <= d_min)")
        worst = min(worst, float(seg_f.min()) - spec.d_min)
    return worst, ""


@register_certificate
@dataclass(frozen=True)
class HoldReachCertificate(Certificate):
    """Evidence that an "open loop ..., hold" sequence is permanently safe (THM-RPI).

    Attributes
    ----------
    x0
        The measured state, ``(N s,)``.
    commands
        ``(K, 2 N + 1)``: ``K - 1`` open-loop commands (mode 0), then the hold command.
    separation_method, separation_directions, margins
        The open-loop prefix's separation evidence, as in
        :class:`~bbverify.kernel.reach_certificate.ReachCertificate` (steps ``0 .. K-1``;
        empty for ``K = 1``).
    segment_directions
        ``(K - 1, P, 2)`` or None: the prefix's between-sample separation directions,
        required when the problem checks separation between samples (as for
        :class:`~bbverify.kernel.reach_certificate.ReachCertificate`).
    """

    kind: ClassVar[str] = "reach_hold"
    x0: FloatArray = field(repr=False)
    commands: FloatArray = field(repr=False)
    separation_method: NDArray[np.int8] = field(repr=False)
    separation_directions: FloatArray = field(repr=False)
    margins: FloatArray = field(repr=False)
    segment_directions: FloatArray | None = field(default=None, repr=False)


@register(HoldReachCertificate)
@guarded
def check_hold_reach_certificate(cert: HoldReachCertificate, problem: Problem) -> CheckResult:
    """Re-derive every claim of a hold certificate: the prefix, then the hold terminal."""
    spec = problem.extra.get("reach")
    hold = problem.extra.get("hold")
    if not isinstance(spec, ReachSpec) or not isinstance(hold, HoldSpec):
        return CheckResult.unknown("kernel: the problem has no ReachSpec/HoldSpec under extra['reach'/'hold']")
    N, s = spec.system.n_agents, spec.system.agent_states
    try:
        x0 = np.asarray(cert.x0, dtype=np.float64)
    except (TypeError, ValueError):
        raise MalformedCertificate("certificate: x0 must be numeric") from None
    if x0.shape != (N * s,) or not np.isfinite(x0).all():
        raise MalformedCertificate(f"certificate: x0 must be a finite array of shape ({N * s},), got {x0.shape}")
    try:
        split = split_hold_commands(np.asarray(cert.commands, dtype=np.float64), N)
    except (TypeError, ValueError):
        raise MalformedCertificate("certificate: commands must be numeric") from None
    if isinstance(split, str):
        raise MalformedCertificate(f"certificate: {split}")
    prefix, holds = split
    why = disturbance_covered(spec, hold)
    if why:
        return CheckResult.unknown(f"kernel: {why}")
    hset = verify_hold_set(hold, spec.system.A, spec.system.B, spec.position_dims, spec.velocity_dims)
    if isinstance(hset, str):
        return CheckResult.unknown(f"kernel: {hset}")
    Kp = prefix.shape[0]
    P = spec.pairs[0].shape[0]
    margin = math.inf
    if Kp == 0:
        # No prefix: the tier fields go unused, but a field that is not what the
        # format says is malformed, as in every other certificate (the prefix check
        # validates them when there is a prefix).
        _array(cert.separation_method, "separation_method", (1, P), integral=True)
        _array(cert.separation_directions, "separation_directions", (1, P, 2))
        _array(cert.margins, "margins", (1,))
        if cert.segment_directions is not None:
            _array(cert.segment_directions, "segment_directions", (0, P, 2))
    if Kp >= 1:
        inner = ReachCertificate(
            x0=x0, commands=prefix, separation_method=cert.separation_method,
            separation_directions=cert.separation_directions, terminal_directions=np.zeros((P, 2)),
            margins=cert.margins, segment_directions=cert.segment_directions,
        )
        pre = check_reach_certificate(inner, problem, prefix_only=True)  # type: ignore[call-arg]
        if not pre.is_safe:
            return pre if pre.verdict.name == "UNSAFE" else CheckResult.unknown(pre.reason)
        margin = pre.min_margin
    seq = spec.plan(Kp).propagate(x0, prefix)
    term, why = hold_terminal_margins(seq, spec, hold, hset, holds)
    if why:
        return CheckResult.unknown(f"kernel: {why}")
    where = "at and between samples" if spec.separation == "continuous" else "at the samples"
    return CheckResult.safe(cert, min(margin, term),
                            f"kernel: prefix reach sets and the RPI hold terminal re-derived (separation {where})")


def hold_points_at_rest(A: FloatArray, holds: FloatArray, position_dims: tuple[int, int] = (0, 1)) -> str:
    """'' when every hold point ``xh_i = (h_i, 0)`` is a rest point of the agent, ``A xh_i = xh_i``.

    THM-RPI's hold phase rests on ``e_{t+1} = A_K e_t + w_t`` for ``e = x - xh``, which
    holds exactly when ``A xh = xh`` (then ``x+ = A x - B K e + w`` gives
    ``e+ = A_K e + (A xh - xh) + w``). The double integrator satisfies it for every
    ``h``; any other ``A`` the problem may declare (with ``separation="samples"``
    nothing else tests the structure of ``A``) must too. Red team 3: with the
    positions leaking (``A_pp = 0.9``) seven agents held 3.5 apart on a circle were
    certified while the model itself contracts them to 1.39 < d_min = 1.7. Exact:
    ``fractions.Fraction``.
    """
    A = np.asarray(A, dtype=np.float64)
    s = A.shape[0]
    pos = list(position_dims)
    if np.array_equal(A[:, pos], np.eye(s)[:, pos]):
        return ""  # A's position columns are unit columns: A xh = xh for every h (exactly)
    Af = _frac_matrix(A)
    for i, h in enumerate(np.asarray(holds, dtype=np.float64)):
        xh = [Fraction(0)] * s
        for d, v in zip(pos, h):
            xh[d] = Fraction(float(v))
        for r in range(s):
            if sum((Af[r][d] * xh[d] for d in pos), Fraction(0)) != xh[r]:
                return (f"hold: the hold point of agent {i} is not a rest point of the agent's dynamics "
                        f"(A xh != xh in row {r}); THM-RPI needs e+ = A_K e + w")
    return ""


def disturbance_covered(spec: Any, hold: HoldSpec) -> str:
    """'' when the reach problem's per-step disturbance lies in the hold box ``[-w, w]``.

    Exact: ``|c_r| + sum_j |G_rj| <= w_r`` per row, in ``fractions.Fraction``.
    """
    W = spec.disturbance
    if W is None:
        return ""
    c, G = np.asarray(W.center, dtype=np.float64), np.asarray(W.generators, dtype=np.float64)
    if c.shape != hold.w.shape:
        return "hold: the reach problem's disturbance has another dimension than the hold box W"
    for r in range(c.shape[0]):
        ext = abs(Fraction(float(c[r]))) + sum((abs(Fraction(float(g))) for g in G[r]), Fraction(0))
        if not ext <= Fraction(float(hold.w[r])):
            return f"hold: the reach problem's disturbance is not inside the hold mode's box W (row {r})"
    return ""
