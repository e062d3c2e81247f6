"""Terminal conditions for coasting agents: the exact one (default) and the paper's.

These are untrusted *producers*; the kernel checks in
:mod:`bbverify.kernel.divergence` decide.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from bbverify.certificates import TerminalCertificate
from bbverify.kernel import Problem
from bbverify.kernel.divergence import (
    DEFAULT_ARENA,
    DEFAULT_HORIZON_STEPS,
    EXTRA_KEY,
    WITNESS_RTOL,
    DivergenceCertificate,
    PaperRayCertificate,
    pair_indices,
    rounding_deficit,
)

__all__ = ["DivergenceTerminal", "PaperRayTerminal", "closest_approach", "rays_intersect"]

FloatArray = NDArray[np.float64]

# Tilt of the witness toward dv: makes w.dv clearly positive where the closest-point
# direction would give w.dv = 0 up to rounding, at the price of ~1e-6 relative
# separation (the kernel's margin is 1e-9 relative).
_TILT = 1e-6


def closest_approach(dp: FloatArray, dv: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Closed-form ``min over t >= 0 of |dp + t dv|`` per row, and its minimiser.

    Parameters
    ----------
    dp, dv
        Relative positions and velocities, shape ``(k, 2)``.

    Returns
    -------
    distance, t_star
        Shape ``(k,)``: the minimum distance and the time where it occurs
        (``t* = max(0, -dp.dv / |dv|^2)``, 0 when ``dv = 0``).

    Examples
    --------
    >>> d, t = closest_approach(np.array([[-4.0, 1.0]]), np.array([[1.0, 0.0]]))
    >>> float(d[0]), float(t[0])
    (1.0, 4.0)
    """
    dp = np.asarray(dp, dtype=np.float64)
    dv = np.asarray(dv, dtype=np.float64)
    # Work with the unit direction of dv: |dv|^2 underflows for tiny (even
    # subnormal) velocities whose closest approach is still finite in distance.
    vn = np.hypot(dv[:, 0], dv[:, 1])
    moving = vn > 0
    with np.errstate(over="ignore", divide="ignore", invalid="ignore"):
        unit = np.where(moving[:, None], dv / np.where(moving, vn, 1.0)[:, None], 0.0)
        along = np.einsum("ij,ij->i", dp, unit)
        approaching = moving & (along < 0)
        q = dp - np.where(approaching, along, 0.0)[:, None] * unit
        t = np.where(approaching, -along / np.where(moving, vn, 1.0), 0.0)
    return np.hypot(q[:, 0], q[:, 1]), t


def _witnesses(dp: FloatArray, dv: FloatArray) -> FloatArray:
    """Unit directions toward the closest point of each relative ray, tilted to dv."""
    d, _ = closest_approach(dp, dv)
    vn = np.hypot(dv[:, 0], dv[:, 1])
    unit = np.where((vn > 0)[:, None], dv / np.where(vn > 0, vn, 1.0)[:, None], 0.0)
    along = np.einsum("ij,ij->i", dp, unit)
    q = dp - np.where(along < 0, along, 0.0)[:, None] * unit
    qn = np.where(d > 0, d, 1.0)
    base = q / qn[:, None]
    w = base + _TILT * unit
    return w / np.hypot(w[:, 0], w[:, 1])[:, None]


def _coasting_agents(problem: Problem, x: FloatArray, u: FloatArray) -> tuple[int, FloatArray, FloatArray] | str:
    """``(n, positions, velocities)`` of agents that coast (zero command) from ``x``, or why not."""
    if np.any(np.asarray(u) != 0.0):
        return "the last command is not zero acceleration"
    decl = problem.extra.get(EXTRA_KEY)
    if not isinstance(decl, dict):
        return f"the problem does not declare {EXTRA_KEY!r}"
    n = int(decl["n_agents"])
    agents = np.asarray(x, dtype=np.float64).reshape(n, 4)
    return n, agents[:, :2], agents[:, 2:]


class DivergenceTerminal:
    """Exact terminal condition: coasting pairs never come within ``d_min``.

    For every pair, ``min over t >= 0 of |dp + t dv|`` (closed form, continuous
    time, so it also covers the motion between samples) must exceed ``d_min``; the
    certificate carries one witness direction per pair for the kernel. Like the
    kernel, it also requires every agent inside the problem's arena and the witness
    to cover the iterated float plant's rounding until an agent leaves the arena
    (:func:`~bbverify.kernel.divergence.rounding_deficit`), so that it never emits a
    certificate the problem does not grant.
    """

    name = "divergence"

    def certify(self, problem: Problem, x: FloatArray, u: FloatArray) -> TerminalCertificate | str:
        """Return a :class:`DivergenceCertificate` or the reason none exists."""
        got = _coasting_agents(problem, x, u)
        if isinstance(got, str):
            return got
        n, P, V = got
        d_min = float(problem.extra[EXTRA_KEY]["d_min"]) + problem.tolerance
        I, J = pair_indices(n)
        dp, dv = P[I] - P[J], V[I] - V[J]
        dist, t = closest_approach(dp, dv)
        bad = np.flatnonzero(dist <= d_min * (1 + 1e-6))
        if bad.size:
            k = int(bad[np.argmin(dist[bad])])
            return (
                f"agents {int(I[k])} and {int(J[k])} coast to distance {dist[k]:.4g} "
                f"< d_min {d_min:g} after {t[k]:.3g} s"
            )
        decl = problem.extra[EXTRA_KEY]
        arena = float(decl.get("arena", DEFAULT_ARENA))
        if not np.all(np.abs(P) <= arena):
            return f"an agent lies outside the admissible arena |p| <= {arena:g}"
        W = _witnesses(dp, dv)
        horizon = float(decl.get("horizon_steps", DEFAULT_HORIZON_STEPS))
        deficit = rounding_deficit(P, V, W, float(decl["dt"]), arena, horizon)
        wdp = np.einsum("ij,ij->i", W, dp)
        # The kernel's test with twice its outward margin.
        need = 2 * WITNESS_RTOL * (np.hypot(dp[:, 0], dp[:, 1]) + d_min)
        short = ~(wdp - deficit - d_min >= need)
        if short.any():
            k = int(np.flatnonzero(short)[0])
            return (
                f"agents {int(I[k])} and {int(J[k])}: rounding of the float plant may close "
                f"them by {deficit[k]:.3g} before one leaves the arena"
            )
        return DivergenceCertificate(state=x, command=np.asarray(u), witnesses=W)


def rays_intersect(p_i: FloatArray, v_i: FloatArray, p_j: FloatArray, v_j: FloatArray) -> bool:
    """Float test: do the rays ``p_i + s v_i`` and ``p_j + t v_j`` (``s, t >= 0``) meet?

    A fast producer-side version of the kernel's exact test; the kernel decides.
    """
    d = p_j - p_i
    den = v_i[0] * v_j[1] - v_i[1] * v_j[0]
    if den != 0:
        with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
            s = (d[0] * v_j[1] - d[1] * v_j[0]) / den
            t = (d[0] * v_i[1] - d[1] * v_i[0]) / den
        if np.isfinite(s) and np.isfinite(t):
            return bool(s >= 0 and t >= 0)
    # Parallel, degenerate or out of float range: the exact kernel test (rare).
    from bbverify.kernel.divergence import _fractions, _rays_intersect

    return _rays_intersect(_fractions(p_i), _fractions(v_i), _fractions(p_j), _fractions(v_j))


class PaperRayTerminal:
    """The paper's terminal condition (UNSOUND): no two rays intersect.

    Mehmood et al. (section 3.1) accept a final state when, for every pair, the rays
    from the positions along the velocities do not intersect. That does not imply
    separation: two agents on parallel rays (one overtaking the other), or an agent
    passing just beside the start of another's ray, get closer than ``d_min`` without
    their rays meeting. Use only to reproduce the paper.
    """

    name = "paper_rays"

    def certify(self, problem: Problem, x: FloatArray, u: FloatArray) -> TerminalCertificate | str:
        """Return a :class:`PaperRayCertificate` or the first pair whose rays meet."""
        got = _coasting_agents(problem, x, u)
        if isinstance(got, str):
            return got
        n, P, V = got
        for i, j in zip(*pair_indices(n)):
            if rays_intersect(P[i], V[i], P[j], V[j]):
                return f"the rays of agents {int(i)} and {int(j)} intersect"
        return PaperRayCertificate(state=x, command=np.asarray(u))
