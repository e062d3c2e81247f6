"""Horizontal geometry of aircraft fleets: separations and the terminal-certificate math.

Positions are horizontal ``(north, east)`` pairs in feet, as in the F-16 state
(``pn``, ``pe``). Arrays of positions over time have shape ``(K, N, 2)``: K
samples, N aircraft. Pairs are enumerated once, ``i < j``, in the order of
``numpy.triu_indices(N, 1)``.

This module is part of the trusted base of the aircraft problem: the kernel checks of
the aircraft certificates (:mod:`bbverify.aircraft.certificates`) use it. It imports
only numpy.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

__all__ = [
    "circling_pair_min_distance",
    "diverging_witness_margin",
    "pair_indices",
    "pairwise_distances",
    "ray_min_distance",
    "swept_pairwise_distances",
]

FloatArray = NDArray[np.float64]

#: Relative outward allowance for float rounding in distance evaluations: every
#: distance compared with a threshold is first reduced by this fraction of the
#: magnitudes involved (positions up to ~1e6 ft, so about 1e-4 ft; far below any
#: physical tolerance used here, far above double rounding ~1e-16 relative).
ROUNDING = 1e-10


def pair_indices(n: int) -> tuple[NDArray[np.intp], NDArray[np.intp]]:
    """The pairs ``(i, j)``, ``i < j``, of ``n`` aircraft."""
    i, j = np.triu_indices(n, 1)
    return i, j


def pairwise_distances(positions: FloatArray) -> FloatArray:
    """Horizontal distance of every pair at every sample.

    Parameters
    ----------
    positions
        ``(K, N, 2)`` (or ``(N, 2)`` for one sample).

    Returns
    -------
    ndarray
        ``(K, P)`` (or ``(P,)``), P = N (N - 1) / 2, pairs in ``pair_indices`` order.
    """
    pos = np.asarray(positions, dtype=np.float64)
    single = pos.ndim == 2
    if single:
        pos = pos[None]
    i, j = pair_indices(pos.shape[1])
    d = pos[:, i, :] - pos[:, j, :]
    out = np.hypot(d[..., 0], d[..., 1])
    return out[0] if single else out


def swept_pairwise_distances(positions: FloatArray, curvature_allowance: float = 0.0) -> FloatArray:
    """Lower bound of every pair's distance over each integration step, ``(K, P)``.

    Between samples k and k+1 the relative position is taken along the chord from
    ``r_k`` to ``r_{k+1}``: the result is the exact distance from the origin to that
    segment, minus ``curvature_allowance`` (the bound on how far the true relative path
    strays from its chord; for two aircraft turning with radius >= R at speed v over a
    step dt it is at most ``2 (v dt)^2 / (8 R)``).

    Parameters
    ----------
    positions
        ``(K + 1, N, 2)`` samples.
    curvature_allowance
        Feet subtracted from every segment distance.
    """
    pos = np.asarray(positions, dtype=np.float64)
    i, j = pair_indices(pos.shape[1])
    rel = pos[:, i, :] - pos[:, j, :]
    a, b = rel[:-1], rel[1:]
    seg = b - a
    seg2 = np.einsum("kpi,kpi->kp", seg, seg)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.clip(np.where(seg2 > 0, -np.einsum("kpi,kpi->kp", a, seg) / seg2, 0.0), 0.0, 1.0)
    closest = a + t[..., None] * seg
    return np.hypot(closest[..., 0], closest[..., 1]) - curvature_allowance


def ray_min_distance(dp: FloatArray, dv: FloatArray) -> FloatArray:
    """Exact ``min over t >= 0 of |dp + t dv|`` for rows of relative position/velocity.

    Parameters
    ----------
    dp, dv
        ``(P, 2)`` relative positions and constant relative velocities.

    Returns
    -------
    ndarray
        ``(P,)``. When ``dp . dv >= 0`` (closest approach now or in the past) it is
        ``|dp|``; otherwise the distance from the origin to the line at the time of
        closest approach, ``|dp x dv| / |dv|``.
    """
    dp = np.asarray(dp, dtype=np.float64)
    dv = np.asarray(dv, dtype=np.float64)
    dot = np.einsum("ij,ij->i", dp, dv)
    speed = np.hypot(dv[:, 0], dv[:, 1])
    cross = np.abs(dp[:, 0] * dv[:, 1] - dp[:, 1] * dv[:, 0])
    now = np.hypot(dp[:, 0], dp[:, 1])
    with np.errstate(divide="ignore", invalid="ignore"):
        later = np.where(speed > 0, cross / np.where(speed > 0, speed, 1.0), now)
    return np.where(dot >= 0, now, later)


def _cos_bounds(angle_gap: FloatArray, tol: float) -> tuple[FloatArray, FloatArray]:
    """min and max of cos(g + a) over |a| <= tol, for gaps g wrapped to [-pi, pi]."""
    g = np.abs(np.mod(angle_gap + math.pi, 2 * math.pi) - math.pi)
    lo = np.cos(np.minimum(g + tol, math.pi))
    hi = np.cos(np.maximum(g - tol, 0.0))
    return lo, hi


def diverging_witness_margin(
    dp: FloatArray,
    witness: FloatArray,
    track_i: FloatArray,
    track_j: FloatArray,
    speed_i: FloatArray,
    speed_j: FloatArray,
    track_tol: float,
) -> tuple[FloatArray, FloatArray]:
    """Margins of the diverging-straight-flight test for rows of aircraft pairs.

    Parameters
    ----------
    dp
        ``(P, 2)`` relative position ``p_i - p_j`` now, (north, east) ft.
    witness
        ``(P, 2)`` unit witness directions w (north, east).
    track_i, track_j
        ``(P,)`` nominal ground-track angles (rad, from north, clockwise).
    speed_i, speed_j
        ``(P, 2)`` ground-speed intervals ``[lo, hi]`` (ft/s, lo >= 0).
    track_tol
        Every future ground track stays within this angle (rad) of the nominal one.

    Returns
    -------
    position_margin, velocity_margin
        ``w . dp`` and the minimum of ``w . (v_i - v_j)`` over every velocity allowed
        by the tolerances, both ``(P,)``.

    Notes
    -----
    If ``w . dp > d`` and ``w . (v_i(t) - v_j(t)) >= 0`` for all ``t >= 0`` then
    ``|p_i(t) - p_j(t)| >= w . (p_i(t) - p_j(t)) >= w . dp > d`` forever (|w| = 1).
    The velocity set of aircraft i is ``{s (cos c, sin c): s in speed_i,
    |c - track_i| <= track_tol}`` in (north, east) coordinates; the minimum of
    ``w . v_i`` over it and the maximum of ``w . v_j`` are closed-form (cos is
    monotone in the angle gap on [0, pi]).
    """
    w = np.asarray(witness, dtype=np.float64)
    w_angle = np.arctan2(w[:, 1], w[:, 0])  # from north toward east
    lo_i, _ = _cos_bounds(w_angle - track_i, track_tol)
    _, hi_j = _cos_bounds(w_angle - track_j, track_tol)
    # min over s in [a, b] of s c = a c if c >= 0 else b c; max likewise.
    min_i = np.where(lo_i >= 0, speed_i[:, 0] * lo_i, speed_i[:, 1] * lo_i)
    max_j = np.where(hi_j >= 0, speed_j[:, 1] * hi_j, speed_j[:, 0] * hi_j)
    pos_margin = np.einsum("ij,ij->i", w, dp)
    return pos_margin, min_i - max_j


def circling_pair_min_distance(
    center_i: FloatArray,
    radius_i: FloatArray,
    phase_i: FloatArray,
    center_j: FloatArray,
    radius_j: FloatArray,
    phase_j: FloatArray,
) -> FloatArray:
    """Exact minimum distance of two uniform circular motions with a common rate.

    Aircraft k is at ``c_k + r_k (cos(phase_k - w t), sin(phase_k - w t))`` with the
    same angular rate w for both (any sign; the minimum over a common period does
    not depend on it).

    Returns
    -------
    ndarray
        ``| |A| - |B| |`` with ``A = c_i - c_j`` and ``B = r_i e(phase_i) - r_j
        e(phase_j)``: ``p_i - p_j = A + R(-w t) B`` and a rotation sweeps B over the
        circle of radius |B| around A.
    """
    a = np.asarray(center_i, dtype=np.float64) - np.asarray(center_j, dtype=np.float64)
    b0 = radius_i * np.cos(phase_i) - radius_j * np.cos(phase_j)
    b1 = radius_i * np.sin(phase_i) - radius_j * np.sin(phase_j)
    out: FloatArray = np.abs(np.hypot(a[..., 0], a[..., 1]) - np.hypot(b0, b1))
    return out
