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
    "chunk_boxes",
    "circling_pair_min_distance",
    "diverging_witness_margin",
    "min_pairwise_distance",
    "near_box_pairs",
    "pair_indices",
    "pair_index",
    "pairwise_distances",
    "ray_min_distance",
    "swept_low_pairs",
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


def _chord_distances(a: FloatArray, b: FloatArray) -> FloatArray:
    """Distance from the origin to each chord from ``a[..., :]`` to ``b[..., :]`` (last axis 2).

    Elementwise operations only (no reductions whose order could depend on the array
    shape), so the pruned and the brute-force checks get bit-identical distances.
    """
    s0 = b[..., 0] - a[..., 0]
    s1 = b[..., 1] - a[..., 1]
    seg2 = s0 * s0 + s1 * s1
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.clip(np.where(seg2 > 0, -(a[..., 0] * s0 + a[..., 1] * s1) / seg2, 0.0), 0.0, 1.0)
    out: FloatArray = np.hypot(a[..., 0] + t * s0, a[..., 1] + t * s1)
    return out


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
    return _chord_distances(rel[:-1], rel[1:]) - curvature_allowance


def pair_index(i: NDArray[np.intp], j: NDArray[np.intp], n: int) -> NDArray[np.intp]:
    """Position of the pairs ``(i, j)``, ``i < j``, in :func:`pair_indices` order."""
    i = np.asarray(i, dtype=np.intp)
    j = np.asarray(j, dtype=np.intp)
    out: NDArray[np.intp] = i * n - (i * (i + 1)) // 2 + (j - i - 1)
    return out


def chunk_boxes(positions: FloatArray, chunk: int) -> tuple[FloatArray, FloatArray, NDArray[np.intp]]:
    """Per-aircraft bounding boxes of the samples of each run of ``chunk`` steps.

    Parameters
    ----------
    positions
        ``(K + 1, N, 2)`` samples (K >= 1 steps).
    chunk
        Steps per chunk (>= 1).

    Returns
    -------
    lo, hi
        ``(C, N, 2)``: box c holds samples ``starts[c] .. min(starts[c] + chunk, K)``,
        so every step's chord (k to k + 1, a convex combination of two samples) lies
        in the box of its chunk.
    starts
        ``(C,)`` first step of each chunk.
    """
    pos = np.asarray(positions, dtype=np.float64)
    steps = pos.shape[0] - 1
    starts = np.arange(0, max(steps, 1), chunk, dtype=np.intp)
    ends = np.minimum(starts + chunk, max(steps, 0)) + 1
    # Samples [start, end); the last sample of a chunk is the first of the next.
    lo = np.stack([pos[s:e].min(axis=0) for s, e in zip(starts, ends, strict=True)])
    hi = np.stack([pos[s:e].max(axis=0) for s, e in zip(starts, ends, strict=True)])
    return lo, hi, starts


def near_box_pairs(lo: FloatArray, hi: FloatArray, reach: float) -> tuple[NDArray[np.intp], NDArray[np.intp]]:
    """Every pair ``(i, j)``, ``i < j``, whose boxes are within ``reach`` of each other.

    Parameters
    ----------
    lo, hi
        ``(N, 2)`` finite box corners (``lo <= hi``).
    reach
        Distance, ft.

    Returns
    -------
    i, j
        The pairs whose computed box gap (Euclidean distance between the boxes) is
        ``<= reach``, in :func:`pair_indices` order. Every other pair has a computed
        gap ``> reach``; callers that need the exact gap above a bound pass ``reach``
        = bound plus a rounding allowance (the computed gap is one subtraction and one
        ``hypot`` from the exact one: relative error ~1e-16 of the coordinates).

    Notes
    -----
    Sort and sweep on north: with the boxes sorted by ``lo`` north, box b can be
    within ``reach`` of an earlier box a only if ``lo_b <= hi_a + reach`` (else the
    north gap alone exceeds reach); ``searchsorted`` gives each box's run of such
    partners, and the Euclidean gap filters them. O(N log N + candidates).
    """
    n = lo.shape[0]
    order = np.argsort(lo[:, 0], kind="stable")
    lo_s, hi_s = lo[order], hi[order]
    end = np.searchsorted(lo_s[:, 0], hi_s[:, 0] + reach, side="right")
    first = np.arange(n, dtype=np.intp) + 1
    counts = np.maximum(end - first, 0)
    total = int(counts.sum())
    if total == 0:
        empty = np.zeros(0, dtype=np.intp)
        return empty, empty
    a = np.repeat(np.arange(n, dtype=np.intp), counts)
    offsets = np.arange(total, dtype=np.intp) - np.repeat(np.cumsum(counts) - counts, counts)
    b = a + 1 + offsets
    gap_n = np.maximum(np.maximum(lo_s[b, 0] - hi_s[a, 0], lo_s[a, 0] - hi_s[b, 0]), 0.0)
    gap_e = np.maximum(np.maximum(lo_s[b, 1] - hi_s[a, 1], lo_s[a, 1] - hi_s[b, 1]), 0.0)
    keep = np.hypot(gap_n, gap_e) <= reach
    ia, ib = order[a[keep]], order[b[keep]]
    i, j = np.minimum(ia, ib), np.maximum(ia, ib)
    idx = np.lexsort((j, i))
    return i[idx].astype(np.intp), j[idx].astype(np.intp)


def _allowance(pos: FloatArray) -> float:
    """Outward allowance (ft) for the rounding of box gaps of these positions."""
    return ROUNDING * (1.0 + float(np.abs(pos).max()))


def swept_low_pairs(
    positions: FloatArray, bound: float, curvature_allowance: float, slack: float, chunk: int = 60
) -> tuple[NDArray[np.intp], NDArray[np.intp], FloatArray]:
    """The (step, pair) entries where ``swept_pairwise_distances - slack >= bound`` fails.

    Same answers as the brute force over all pairs (bit for bit: the distances of the
    candidate pairs are computed by the same elementwise arithmetic), with pairs
    pruned per chunk of steps by their bounding boxes.

    Parameters
    ----------
    positions
        ``(K + 1, N, 2)`` finite samples.
    bound, curvature_allowance, slack
        The test is ``chord distance - curvature_allowance - slack >= bound``.
    chunk
        Steps per pruning box.

    Returns
    -------
    steps, pairs, dist
        The failing entries (step k, pair index p in :func:`pair_indices` order, the
        value of ``swept_pairwise_distances``), sorted by (k, p): the first is the
        brute force's first failure in row-major order.

    Notes
    -----
    Soundness of the pruning: every point of a step's chord, for either aircraft, lies
    in that aircraft's box of the chunk, so the exact chord distance of the relative
    path is at least the exact box gap. A pair is skipped only when its computed gap
    exceeds ``bound + curvature_allowance + slack`` by a further allowance of
    ``ROUNDING (1 + max |position|)`` (far above the ~1e-16 relative rounding of the
    gap and of the brute force's own chord distance), so the brute force would pass
    it too.
    """
    pos = np.asarray(positions, dtype=np.float64)
    n = pos.shape[1]
    steps = pos.shape[0] - 1
    none = (np.zeros(0, dtype=np.intp), np.zeros(0, dtype=np.intp), np.zeros(0))
    if n < 2 or steps < 1:
        return none
    if not np.all(np.isfinite(pos)):
        # No sound pruning without finite boxes: the brute force (NaN fails).
        dist = swept_pairwise_distances(pos, curvature_allowance)
        ks, ps = np.nonzero(~(dist - slack >= bound))
        return ks.astype(np.intp), ps.astype(np.intp), dist[ks, ps]
    lo, hi, starts = chunk_boxes(pos, chunk)
    reach = bound + curvature_allowance + slack + 2.0 * _allowance(pos)
    out_k: list[NDArray[np.intp]] = []
    out_p: list[NDArray[np.intp]] = []
    out_d: list[FloatArray] = []
    for c, s in enumerate(starts):
        i, j = near_box_pairs(lo[c], hi[c], reach)
        if i.size == 0:
            continue
        e = min(int(s) + chunk, steps)
        rel = pos[s:e + 1, i, :] - pos[s:e + 1, j, :]
        dist = _chord_distances(rel[:-1], rel[1:]) - curvature_allowance
        ks, ps = np.nonzero(~(dist - slack >= bound))
        if ks.size:
            out_k.append(ks.astype(np.intp) + int(s))
            out_p.append(pair_index(i[ps], j[ps], n))
            out_d.append(dist[ks, ps])
    if not out_k:
        return none
    k_all, p_all, d_all = np.concatenate(out_k), np.concatenate(out_p), np.concatenate(out_d)
    idx = np.lexsort((p_all, k_all))
    return k_all[idx], p_all[idx], d_all[idx]


def min_pairwise_distance(positions: FloatArray, chunk: int = 60) -> float:
    """``pairwise_distances(positions).min()``, bit for bit, with pairs pruned by boxes.

    Parameters
    ----------
    positions
        ``(K, N, 2)`` samples.
    chunk
        Samples per pruning box (consecutive boxes share one sample).

    Returns
    -------
    float
        The smallest distance of any pair at any sample (``inf`` for one aircraft).

    Notes
    -----
    T = the smallest pair distance at the first sample is >= the answer. Pairs whose
    computed box gap exceeds T plus the rounding allowance have every sample
    distance > T, so the smallest distance among the remaining (candidate) pairs,
    which is <= T, is the minimum over all pairs.
    """
    pos = np.asarray(positions, dtype=np.float64)
    n = pos.shape[1]
    if n < 2:
        return math.inf
    if pos.shape[0] < 2 or not np.all(np.isfinite(pos)):
        return float(pairwise_distances(pos).min())
    radius = float(pairwise_distances(pos[0]).min())
    lo, hi, starts = chunk_boxes(pos, chunk)
    steps = pos.shape[0] - 1
    reach = radius + 2.0 * _allowance(pos)
    best = radius
    for c, s in enumerate(starts):
        i, j = near_box_pairs(lo[c], hi[c], reach)
        if i.size:
            e = min(int(s) + chunk, steps)
            d = pos[s:e + 1, i, :] - pos[s:e + 1, j, :]
            best = min(best, float(np.hypot(d[..., 0], d[..., 1]).min()))
    return best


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


def _cos_bounds(angle_gap: FloatArray, tol: float | FloatArray) -> tuple[FloatArray, FloatArray]:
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
    track_tol: float | FloatArray,
    track_tol_j: float | FloatArray | None = None,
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
        Every future ground track stays within this angle (rad) of the nominal one: a
        number, or ``(P,)`` per pair for aircraft i.
    track_tol_j
        The same for aircraft j (default: ``track_tol``).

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
    _, hi_j = _cos_bounds(w_angle - track_j, track_tol if track_tol_j is None else track_tol_j)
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
