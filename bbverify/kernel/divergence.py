"""Trusted terminal certificates for planar agents coasting at constant velocity.

Two certificate types live here, both for a fleet of n planar double integrators
``p+ = p + dt v``, ``v+ = v + dt a`` whose state is laid out as
``x = [p1x, p1y, v1x, v1y, ..., pnx, pny, vnx, vny]`` (4 entries per agent) and whose
command is ``a = [a1x, a1y, ..., anx, any]``. Under the zero command repeated forever
each agent moves on the ray ``p_i + t v_i`` (``t >= 0``; the discrete states are the
samples ``t = k dt``), velocities never change, and every pair's relative position is
``dp + t dv`` with ``dp = p_i - p_j`` and ``dv = v_i - v_j``.

* :class:`DivergenceCertificate` (sound, the default): one unit witness direction
  ``w`` per pair with ``w.dp > d_min`` and ``w.dv >= 0``. Then for every ``t >= 0``,
  ``|dp + t dv| >= w.(dp + t dv) >= w.dp > d_min``: the pair never comes closer
  than ``d_min``, neither at the samples nor between them.
* :class:`PaperRayCertificate` (UNSOUND, for reproducing the paper only): the claim
  of Mehmood et al. (section 3.1) that the two rays from the positions along the
  velocities do not intersect. Non-intersecting rays can still pass within ``d_min``
  (an overtaking pair on parallel rays; one agent passing close to the start of
  another's ray), so a SAFE verdict on this certificate does **not** imply
  permanent safety. Its kernel check re-derives exactly the paper's claim (in exact
  rational arithmetic) and says in its reason that the claim is unsound.

The problem declares the agent layout in ``problem.extra["planar_agents"]`` (build it
with :func:`planar_agents_extra`): the number of agents, ``dt``, ``d_min`` and, for
every constraint of the safety specification, what it constrains. The kernel
refuses (UNKNOWN) a specification with an undeclared constraint, because it can only
prove "forever" for the kinds it knows:

``"pairwise_separation"``
    ``|p_i - p_j| >= d_min`` for every pair (at the samples);
``"pairwise_segment"``
    ``|dp + s dt dv| >= d_min`` for ``s`` in ``[0, 1]`` (between the samples, positions
    moving linearly); covered by the same witness, since the ray contains the segment;
``"velocity_only"``
    a function of the velocities alone; velocities are constant under the zero
    command, so checking it at the certified state covers every later state.

"Forever" in floating point
---------------------------
The witness argument above is about the real-valued rays. The plant the kernel
trusts is iterated in binary64: each step computes ``fl(A x + B u)``, whose position
rows have the nonzero entries 1 and dt, so (with ``u = 0``) the next position
coordinate is ``p + dt v + e`` with ``|e| <= eta = margin(|p| + dt |v|, 4n)``
(:func:`reach._tolerance.margin`, Higham's gamma bound for a dot product of 4n
terms; ``e = 0`` exactly when ``v = 0``), and the velocity rows (a single entry 1)
are exact. The effective increment therefore depends on the binade of ``p``, and two
agents with equal velocity can drift together (issue #14). The kernel makes the
claim true for the iterated float plant with a bounded **arena** ``|p|_inf <= A``
declared in the trusted problem (``planar_agents_extra(..., arena=A)``, default
:data:`DEFAULT_ARENA`):

* inside the arena ``eta_c <= eta(A) = margin(A + dt |v_c|, 4n)`` for every step, so
  after k steps ``w . r_k >= w . dp + k (dt w . dv - rho)`` with ``rho = sum_c |w_c|
  (eta_ic + eta_jc)`` (``r_k`` the computed relative position);
  (also ``eta_c <= dt |v_c| (1 + 8u)``: the computed position is the float nearest
  to ``p + fl(dt v)`` and ``p`` itself is a float);
* an agent with a coordinate ``dt |v_c| > eta_c`` moves monotonically in it by at
  least ``dt |v_c| - eta_c`` per step, so it leaves the arena within ``K_a`` steps;
  a pair's claim ends when one of its agents leaves, and after at most the
  problem's ``horizon_steps`` (default :data:`DEFAULT_HORIZON_STEPS`, 1e12 steps):
  ``K = min(K_i, K_j, horizon_steps)``;
* the kernel requires ``w . dp - d >= K max(0, rho - dt w . dv)`` on top of the
  witness test (``inf * 0 = 0``: a pair with ``dt w . dv >= rho`` never closes in).

**What a SAFE divergence verdict claims**: for every pair and every step
``k <= horizon_steps`` such that both agents stayed inside the arena at steps 0..k, the computed relative position
(and every point of the segment between consecutive computed samples) is farther
than ``d_min`` from the origin. Outside the arena the problem makes no claim: the
arena is an admissibility boundary of the problem (agents leaving it are out of
scope, as the ray argument says nothing about where they go). The state must lie
in the arena when certified (else UNKNOWN).

This module imports only the standard library, numpy and bbverify's plain-data
modules and the kernel (a test enforces it); it knows nothing of the robot case
study, its controllers or its solvers.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from fractions import Fraction
from typing import Any, ClassVar

import numpy as np
from numpy.typing import NDArray

from bbverify.certificates import TerminalCertificate, register_certificate
from bbverify.errors import InvalidArgument, MalformedCertificate
from bbverify.kernel import Problem, register
from bbverify.kernel._guard import guarded
from bbverify.verdict import CheckResult, Counterexample
from reach import _tolerance as tol

__all__ = [
    "CONSTRAINT_KINDS",
    "DEFAULT_ARENA",
    "DEFAULT_HORIZON_STEPS",
    "EXTRA_KEY",
    "STEP_RTOL",
    "WITNESS_RTOL",
    "DivergenceCertificate",
    "PaperRayCertificate",
    "check_divergence",
    "check_paper_rays",
    "pair_indices",
    "planar_agents_extra",
    "rounding_deficit",
]

FloatArray = NDArray[np.float64]

EXTRA_KEY = "planar_agents"
CONSTRAINT_KINDS = ("pairwise_separation", "pairwise_segment", "velocity_only")

#: Outward float margin of the witness inequalities, relative to the magnitudes
#: involved. Each inequality is a 2-term dot product of doubles, whose rounding error
#: is below 3 * 2**-53 (about 3.3e-16) times the sum of the absolute products; 1e-9
#: dominates that by more than six orders of magnitude, also covering the rounding of
#: ``dp = p_i - p_j`` and ``dv = v_i - v_j`` (relative 2**-53 each).
WITNESS_RTOL = 1e-9

#: Half-width (|p|_inf, in the scene's length unit) of the admissible arena when the
#: problem declares none: 1e3 (the robot scenes live within ~20 m of the origin).
#: Over it the per-step rounding of a position is below ~3e-12.
DEFAULT_ARENA = 1e3

#: Steps the divergence claim covers at most (with dt = 0.3 s, ~9,500 years): it caps
#: the rounding accumulated by agents too slow to be shown to leave the arena.
DEFAULT_HORIZON_STEPS = 1e12

#: Relative tolerance of the one-step structural check ``f(x, 0) == (p + dt v, v)``;
#: it only guards against a plant that is not the declared double integrator (a wrong
#: dt or a drifting velocity), and is far above rounding.
STEP_RTOL = 1e-9


def pair_indices(n_agents: int) -> tuple[NDArray[np.intp], NDArray[np.intp]]:
    """The agent pairs ``(i, j)``, ``i < j``, in lexicographic order.

    Parameters
    ----------
    n_agents
        n >= 1.

    Returns
    -------
    tuple of two integer arrays
        ``I, J`` of length ``n (n - 1) / 2``; witness row ``k`` belongs to pair
        ``(I[k], J[k])``.

    Examples
    --------
    >>> I, J = pair_indices(3)
    >>> [(int(i), int(j)) for i, j in zip(I, J)]
    [(0, 1), (0, 2), (1, 2)]
    """
    I, J = np.triu_indices(int(n_agents), k=1)
    return I.astype(np.intp), J.astype(np.intp)


def planar_agents_extra(
    n_agents: int, dt: float, d_min: float, constraints: Mapping[str, str],
    arena: float = DEFAULT_ARENA, horizon_steps: float = DEFAULT_HORIZON_STEPS,
) -> dict[str, Any]:
    """The ``problem.extra`` entry that declares a fleet of planar double integrators.

    Parameters
    ----------
    n_agents
        Number of agents n >= 2 (state dim 4n, command dim 2n).
    dt
        The sampling period (> 0) of ``p+ = p + dt v``.
    d_min
        The separation distance (>= 0) of the ``pairwise_*`` constraints.
    constraints
        For every constraint name of the safety specification, its kind, one of
        :data:`CONSTRAINT_KINDS`.
    arena
        Half-width ``A`` of the admissible arena ``|p|_inf <= A`` (module docstring,
        "Forever in floating point"): the divergence claim covers the time until an
        agent leaves it.
    horizon_steps
        The most steps the divergence claim covers (>= 1).

    Returns
    -------
    dict
        ``{"planar_agents": {...}}``, to merge into ``Problem.extra``.

    Raises
    ------
    InvalidArgument
        On a bad count, period, distance or constraint kind.
    """
    if int(n_agents) != n_agents or n_agents < 2:
        raise InvalidArgument(f"n_agents: expected an integer >= 2, got {n_agents!r}")
    if not np.isfinite(dt) or dt <= 0:
        raise InvalidArgument(f"dt: expected a finite number > 0, got {dt!r}")
    if not np.isfinite(d_min) or d_min < 0:
        raise InvalidArgument(f"d_min: expected a finite number >= 0, got {d_min!r}")
    if not (np.isfinite(arena) and 0 < arena <= 1e18):
        raise InvalidArgument(f"arena: expected a finite half-width in (0, 1e18], got {arena!r}")
    if not (np.isfinite(horizon_steps) and 1 <= horizon_steps <= 1e15):
        raise InvalidArgument(f"horizon_steps: expected a number of steps in [1, 1e15], got {horizon_steps!r}")
    for name, kind in constraints.items():
        if kind not in CONSTRAINT_KINDS:
            raise InvalidArgument(
                f"constraints: {name!r} has kind {kind!r}, expected one of {CONSTRAINT_KINDS}"
            )
    return {
        EXTRA_KEY: {
            "n_agents": int(n_agents),
            "dt": float(dt),
            "d_min": float(d_min),
            "arena": float(arena),
            "horizon_steps": float(horizon_steps),
            "layout": "per agent: p_x, p_y, v_x, v_y; command per agent: a_x, a_y",
            "dynamics": "double_integrator",
            "constraints": dict(constraints),
        }
    }


@register_certificate
@dataclass(frozen=True)
class DivergenceCertificate(TerminalCertificate):
    """Every pair of coasting agents stays farther apart than ``d_min`` forever.

    Attributes
    ----------
    state
        The certified state, shape ``(4n,)``.
    command
        The repeated command; must be exactly zero, shape ``(2n,)``.
    witnesses
        Shape ``(n (n - 1) / 2, 2)``: for pair ``k`` (see :func:`pair_indices`) a
        direction ``w`` (unit up to rounding) with ``w.dp > d_min |w|`` and
        ``w.dv >= 0``, where ``dp = p_i - p_j`` and ``dv = v_i - v_j``.

    Notes
    -----
    Claim: with zero acceleration forever, ``|dp + t dv| > d_min`` for all real
    ``t >= 0`` and every pair. Proof: ``|dp + t dv| |w| >= w.(dp + t dv) =
    w.dp + t w.dv >= w.dp > d_min |w|``. The witness exists whenever the claim holds
    for a point state (take ``w`` toward the closest point of the relative ray), so
    the certificate is complete up to the float margin :data:`WITNESS_RTOL` and the
    rounding allowance of the iterated float plant (module docstring, "Forever in
    floating point").

    Claims (re-derived): ``state``, ``command``, ``witnesses``. Parameters (from
    ``problem.extra["planar_agents"]``): ``n_agents``, ``dt``, ``d_min``, ``arena``,
    ``horizon_steps`` and the constraint kinds.
    """

    kind: ClassVar[str] = "planar_divergence"
    witnesses: FloatArray = field(default_factory=lambda: np.zeros((0, 2)), repr=False)


@register_certificate
@dataclass(frozen=True)
class PaperRayCertificate(TerminalCertificate):
    """The paper's terminal claim: no two rays ``p_i + t v_i`` (``t >= 0``) intersect.

    UNSOUND as a safety certificate: two agents on non-intersecting rays can still
    pass closer than ``d_min``. Kept only to reproduce Mehmood et al. honestly: the
    kernel re-derives exactly this claim, no more.

    Attributes
    ----------
    state
        The certified state, shape ``(4n,)``.
    command
        The repeated command; must be exactly zero, shape ``(2n,)``.
    """

    kind: ClassVar[str] = "paper_rays"


def _layout(problem: Problem, name: str) -> tuple[dict[str, Any] | None, str]:
    """The declared layout, or (None, why it does not fit the problem)."""
    decl = problem.extra.get(EXTRA_KEY)
    if not isinstance(decl, Mapping):
        return None, f"kernel: the problem does not declare {EXTRA_KEY!r} in extra"
    try:
        n = int(decl["n_agents"])
        dt = float(decl["dt"])
        d_min = float(decl["d_min"])
        arena = float(decl.get("arena", DEFAULT_ARENA))
        horizon_steps = float(decl.get("horizon_steps", DEFAULT_HORIZON_STEPS))
        kinds = dict(decl["constraints"])
    except (KeyError, TypeError, ValueError) as exc:
        return None, f"kernel: malformed {EXTRA_KEY!r} declaration ({exc})"
    if not (n >= 2 and dt > 0 and np.isfinite(dt) and d_min >= 0 and np.isfinite(d_min)
            and 0 < arena <= 1e18 and 1 <= horizon_steps <= 1e15):
        return None, f"kernel: malformed {EXTRA_KEY!r} declaration (n, dt, d_min or arena out of range)"
    if decl.get("dynamics") != "double_integrator":
        return None, "kernel: the problem does not declare double-integrator dynamics"
    plant = problem.plant
    if plant.state_dim != 4 * n or plant.command_dim != 2 * n:
        return None, (
            f"kernel: {n} agents need state dim {4 * n} and command dim {2 * n}, the "
            f"plant has {plant.state_dim} and {plant.command_dim}"
        )
    if plant.disturbance_dim != 0:
        return None, f"kernel: a point {name} is sound only for a deterministic plant"
    missing = [c for c in problem.spec.constraints if kinds.get(c) not in CONSTRAINT_KINDS]
    if missing:
        return None, (
            f"kernel: {name} cannot show constraints {missing} forever (their kind is "
            f"not declared as one of {CONSTRAINT_KINDS})"
        )
    return {"n": n, "dt": dt, "d_min": d_min, "arena": arena, "horizon_steps": horizon_steps,
            "kinds": kinds}, ""


def rounding_deficit(
    P: FloatArray, V: FloatArray, W: FloatArray, dt: float, arena: float,
    horizon_steps: float = 1e12,
) -> FloatArray:
    """Extra position margin each pair's witness needs for the iterated float plant.

    Parameters
    ----------
    P, V
        ``(n, 2)`` positions and velocities (inside the arena).
    W
        ``(P, 2)`` unit witnesses, rows in :func:`pair_indices` order.
    dt, arena, horizon_steps
        The declared period, arena half-width and step horizon.

    Returns
    -------
    ndarray
        ``(P,)``: ``K max(0, rho - dt w . dv)`` (module docstring), ``inf`` when a
        pair closes in by rounding and cannot be shown to leave the arena, ``0``
        when rounding cannot close it.
    """
    n = P.shape[0]
    I, J = pair_indices(n)
    with np.errstate(over="ignore", invalid="ignore"):
        # Per-step rounding of a position coordinate: Higham's bound over the arena,
        # and never more than the (rounded) increment itself (the result is the float
        # nearest to p + fl(dt v), and p is a float).
        eta = np.minimum(tol.margin(arena + dt * np.abs(V), 4 * n),
                         dt * np.abs(V) * (1.0 + 8.0 * tol.UNIT_ROUNDOFF) + tol.TINY)
        eta = np.where(V != 0.0, eta, 0.0)
        # Steps to leave the arena, per coordinate that provably moves. K must not
        # fall below the exact count (a smaller K hides deficit): the room is rounded
        # up, the per-step move down (fl(dt |v|) - eta has two roundings of at most u
        # of dt |v| + eta each, and dt |v| itself one), and the quotient up before
        # the floor (red team 2: a computed room / step just below an integer loses a
        # step).
        move = dt * np.abs(V)
        step = move - eta - tol.margin(move + eta, 2)
        room = arena - np.sign(V) * P
        room = room + tol.margin(arena + np.abs(P), 1)
        quot = room / np.where(step > 0, step, 1.0)
        k_c = np.where(step > 0, np.floor(quot + tol.margin(quot, 1)) + 1.0, np.inf)
        k_agent = np.minimum(k_c.min(axis=1), horizon_steps)
        K = np.minimum(k_agent[I], k_agent[J])
        rho = np.abs(W[:, 0]) * (eta[I, 0] + eta[J, 0]) + np.abs(W[:, 1]) * (eta[I, 1] + eta[J, 1])
        rho = rho * (1.0 + 1e-6)
        dv = V[I] - V[J]
        closing = rho - dt * (W[:, 0] * dv[:, 0] + W[:, 1] * dv[:, 1])
        # The closing rate rho - dt w . dv decides whether the pair can close in at all
        # and is a difference of nearly equal numbers exactly where that is in doubt
        # (w almost perpendicular to dv, dt w . dv ~ rho ~ 1e-12): the 2-term dot
        # product w . dv cancels, and its rounding (up to gamma_4 dt sum_c |w_c| |dv_c|,
        # with dv = fl(v_i - v_j) and the product by dt) is far above the 1e-6 relative
        # inflation of rho. Red team 2 found computed closing rates <= 0 (no deficit)
        # whose exact value was positive. Outward by Higham's bound on the magnitude;
        # two static agents (every eta zero, dv = 0) close at exactly 0.
        static = (eta[I] == 0.0).all(axis=1) & (eta[J] == 0.0).all(axis=1)
        mag = dt * (np.abs(W[:, 0]) * np.abs(dv[:, 0]) + np.abs(W[:, 1]) * np.abs(dv[:, 1])) + rho
        closing = np.where(static, closing, closing + tol.margin(mag + np.abs(closing), 4))
        out = np.where(closing > 0, K * np.where(closing > 0, closing, 0.0), 0.0)
    return np.where(np.isnan(out), np.inf, out)


def _vector(value: object, name: str, length: int) -> FloatArray:
    arr = np.asarray(value, dtype=np.float64)
    if arr.shape != (length,) or not np.all(np.isfinite(arr)):
        raise MalformedCertificate(
            f"certificate: {name} must be a finite array of shape ({length},), got "
            f"shape {arr.shape}"
        )
    return arr


def _common(
    cert: TerminalCertificate, problem: Problem, name: str
) -> tuple[CheckResult | None, dict[str, Any], FloatArray, FloatArray, FloatArray]:
    """Checks shared by both certificates; returns (failure or None, layout, x, P, V)."""
    empty = np.zeros(0)
    layout, why = _layout(problem, name)
    if layout is None:
        return CheckResult.unknown(why), {}, empty, empty, empty
    n, dt = layout["n"], layout["dt"]
    x = _vector(cert.state, "state", 4 * n)
    u = _vector(cert.command, "command", 2 * n)
    if np.any(u != 0.0):
        return CheckResult.unknown(
            f"kernel: {name} needs the zero command repeated, got max |a| = "
            f"{float(np.max(np.abs(u))):.3g}"
        ), layout, x, empty, empty
    margin_name, margin = problem.spec.min_margin(x)
    if not margin >= problem.tolerance:
        return CheckResult.unsafe(Counterexample(0, margin_name, margin, x.copy())), layout, x, empty, empty
    agents = x.reshape(n, 4)
    P, V = agents[:, :2], agents[:, 2:]
    # The declared structure, re-verified on the plant itself: one step with the
    # zero command advances every position by dt * v and keeps every velocity.
    nxt = np.asarray(problem.plant.step(x, u), dtype=np.float64).reshape(n, 4)
    want_p = P + dt * V
    scale = 1.0 + np.abs(P) + dt * np.abs(V)
    if not (np.all(np.abs(nxt[:, :2] - want_p) <= STEP_RTOL * scale)
            and np.all(np.abs(nxt[:, 2:] - V) <= STEP_RTOL * (1.0 + np.abs(V)))):
        return CheckResult.unknown(
            "kernel: one plant step with the zero command does not give p + dt v, v: "
            "the plant is not the declared double integrator"
        ), layout, x, P, V
    return None, layout, x, P, V


@register(DivergenceCertificate)
@guarded
def check_divergence(cert: DivergenceCertificate, problem: Problem) -> CheckResult:
    """Re-check a :class:`DivergenceCertificate`.

    Checks, in order: the problem declares the layout and every constraint's kind;
    the command is exactly zero; the state is admissible; one plant step gives
    ``(p + dt v, v)``; and, for every pair, with ``d = d_min + problem.tolerance``,

    ``w.dp - d |w| >= WITNESS_RTOL |w| (|dp| + d)`` and
    ``w.dv >= WITNESS_RTOL |w| |dv|``,

    evaluated in floats after scaling ``w`` to unit length (the right-hand sides are
    the stated outward margin; every intermediate value must be finite, so that no
    overflow can make a false inequality look true).

    Returns
    -------
    CheckResult
        SAFE with a lower bound on every future separation margin; UNKNOWN (naming
        the pair) when a witness fails; UNSAFE when the state itself is inadmissible.
    """
    failure, layout, x, P, V = _common(cert, problem, "divergence certificate")
    if failure is not None:
        return failure
    n = layout["n"]
    I, J = pair_indices(n)
    W = np.asarray(cert.witnesses, dtype=np.float64)
    if W.shape != (I.size, 2) or not np.all(np.isfinite(W)):
        raise MalformedCertificate(
            f"certificate: witnesses must be a finite array of shape ({I.size}, 2), got "
            f"shape {W.shape}"
        )
    d = layout["d_min"] + problem.tolerance
    dp = P[I] - P[J]
    dv = V[I] - V[J]
    # Normalise first: a huge witness would overflow a product to inf and make a
    # false inequality look true (inf - finite >= anything). Every intermediate
    # value must also be finite; a non-finite one fails its pair.
    raw = np.hypot(W[:, 0], W[:, 1])
    with np.errstate(all="ignore"):
        W = W / np.where(raw > 0, raw, 1.0)[:, None]
        wn = np.hypot(W[:, 0], W[:, 1])
        wdp = W[:, 0] * dp[:, 0] + W[:, 1] * dp[:, 1]
        wdv = W[:, 0] * dv[:, 0] + W[:, 1] * dv[:, 1]
        ok_p = wdp - d * wn >= WITNESS_RTOL * wn * (np.hypot(dp[:, 0], dp[:, 1]) + d)
        ok_v = wdv >= WITNESS_RTOL * wn * np.hypot(dv[:, 0], dv[:, 1])
    finite = np.isfinite(wdp) & np.isfinite(wdv) & np.isfinite(dp).all(axis=1) & np.isfinite(dv).all(axis=1)
    ok = ok_p & ok_v & (raw > 0) & finite
    if not np.all(ok):
        k = int(np.flatnonzero(~ok)[0])
        what = ("non-finite values" if not finite[k] else
                "w.dp <= d_min |w|" if not ok_p[k] else "w.dv < 0" if not ok_v[k] else "w = 0")
        return CheckResult.unknown(
            f"kernel: divergence witness of agents {int(I[k])} and {int(J[k])} fails "
            f"({what} with the outward margin)"
        )
    arena = layout["arena"]
    if not np.all(np.abs(P) <= arena):
        return CheckResult.unknown(
            f"kernel: an agent lies outside the admissible arena |p| <= {arena:g}; the "
            "divergence claim covers the arena only"
        )
    deficit = rounding_deficit(P, V, W, layout["dt"], arena, layout["horizon_steps"])
    with np.errstate(all="ignore"):
        ok_r = wdp - d * wn - deficit >= WITNESS_RTOL * wn * (np.hypot(dp[:, 0], dp[:, 1]) + d)
    if not np.all(ok_r):
        k = int(np.flatnonzero(~ok_r)[0])
        return CheckResult.unknown(
            f"kernel: divergence witness of agents {int(I[k])} and {int(J[k])} fails for the "
            f"iterated float plant (rounding may close the pair by {deficit[k]:.3g} before "
            f"an agent leaves the arena |p| <= {arena:g})"
        )
    sep = layout["d_min"]
    future = float(np.min((wdp - deficit) / wn)) - sep if I.size else np.inf
    now = problem.spec.min_margin(x)[1]
    return CheckResult.safe(
        cert, float(min(now, future)),
        "kernel: every pair diverges (witness directions re-checked with relative "
        f"margin {WITNESS_RTOL:g}; the float plant's rounding bounded while the agents "
        f"stay in the arena |p| <= {arena:g}, for at most {layout['horizon_steps']:g} steps: the "
        "claim's scope)",
    )


def _fractions(a: FloatArray) -> list[Fraction]:
    return [Fraction(float(v)) for v in a]


def _rays_intersect(pi: list[Fraction], vi: list[Fraction],
                    pj: list[Fraction], vj: list[Fraction]) -> bool:
    """Exact test: do ``{pi + s vi, s >= 0}`` and ``{pj + t vj, t >= 0}`` meet?"""

    def cross(a0: Fraction, a1: Fraction, b0: Fraction, b1: Fraction) -> Fraction:
        return a0 * b1 - a1 * b0

    d0, d1 = pj[0] - pi[0], pj[1] - pi[1]
    den = cross(vi[0], vi[1], vj[0], vj[1])
    if den != 0:
        # pi + s vi = pj + t vj  <=>  s vi - t vj = d.
        s = cross(d0, d1, vj[0], vj[1]) / den
        t = cross(d0, d1, vi[0], vi[1]) / den
        return s >= 0 and t >= 0
    # Parallel (or a degenerate ray): they meet only on a common line.
    zero_i = vi[0] == 0 and vi[1] == 0
    zero_j = vj[0] == 0 and vj[1] == 0
    if zero_i and zero_j:
        return d0 == 0 and d1 == 0
    if zero_i:
        # pi on ray j: pi = pj + t vj, t >= 0.
        return cross(-d0, -d1, vj[0], vj[1]) == 0 and (-d0 * vj[0] - d1 * vj[1]) >= 0
    if zero_j:
        return cross(d0, d1, vi[0], vi[1]) == 0 and (d0 * vi[0] + d1 * vi[1]) >= 0
    if cross(d0, d1, vi[0], vi[1]) != 0:
        return False  # parallel, distinct lines
    # Collinear: positions along the common direction vi.
    same = vi[0] * vj[0] + vi[1] * vj[1] > 0
    ahead = d0 * vi[0] + d1 * vi[1]  # > 0: pj lies ahead of pi along vi
    if same:
        return True  # both rays extend to infinity in the same direction
    # Opposite directions: they meet iff each points toward the other.
    return ahead >= 0


@register(PaperRayCertificate)
@guarded
def check_paper_rays(cert: PaperRayCertificate, problem: Problem) -> CheckResult:
    """Re-check the paper's ray claim exactly (rational arithmetic); UNSOUND claim.

    Checks the same structure as :func:`check_divergence` (layout, zero command,
    admissible state, one plant step), then that no two rays intersect, in exact
    ``Fraction`` arithmetic on the float inputs (no margin is needed).

    Returns
    -------
    CheckResult
        SAFE when no two rays meet; its reason states that this does not prove
        separation. UNKNOWN naming the first pair whose rays meet.
    """
    failure, layout, x, P, V = _common(cert, problem, "paper ray certificate")
    if failure is not None:
        return failure
    n = layout["n"]
    Pf = [_fractions(P[i]) for i in range(n)]
    Vf = [_fractions(V[i]) for i in range(n)]
    for i, j in zip(*pair_indices(n)):
        if _rays_intersect(Pf[i], Vf[i], Pf[j], Vf[j]):
            return CheckResult.unknown(
                f"kernel: the rays of agents {int(i)} and {int(j)} intersect (paper's check)"
            )
    return CheckResult.safe(
        cert, problem.spec.min_margin(x)[1],
        "kernel: no two rays intersect (the paper's check, re-derived exactly; "
        "UNSOUND: it does not imply separation after this state)",
    )
