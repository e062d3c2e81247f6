"""Fixed costs of the counterexample (UNSAFE) and UNKNOWN paths (issue 16, "Reach at scale").

A counterexample usually costs one entry through each sample tier and one replay; an
UNKNOWN terminal usually searches one pair. Those single-entry computations now run
on fast paths with fewer numpy calls: the pair difference by basic indexing, the
exact tier's vertex error and margin in one pass
(:func:`reach.geometry2d.origin_distance_lower_one`, the box test before the edge
scaling in ``_polygon_distance_one``), tier 1 of the lead entry on Python floats
(``BlockReachSequence._tier1_one``), ``min_projection_at`` for one pair, the
terminal arc test of one pair and its distance bound on floats.

These tests hold every changed function to the implementation it replaced, copied
below verbatim (apart from the names) as the frozen oracle: the same bits (compared as
integers, so that ``-0.0`` and ``0.0`` count) on degenerate, parallel and tiny
generators, signed zeros, tiny and huge coordinates, query points inside, outside, on
vertices and edges (the zonotope batches of ``test_reach_small_batch.py``), random
directions including zero, signed-zero, tiny and huge ones, and whole checks: the
same :class:`~bbverify.verdict.CheckResult` (verdict, reason, margin bits,
counterexample fields, certificate arrays) and the same kernel re-check as the former
code on ``grid_scene`` and ``robot_scene`` variants.
"""
from __future__ import annotations

import contextlib
import math
from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.typing import NDArray

from bbverify import reachability_checker as rc
from bbverify.errors import InvalidArgument
from bbverify.kernel import check_proposal
from bbverify.reachability_checker import _TERMINAL_GRID, _TERMINAL_GRID_ABS
from bbverify.verdict import CheckResult, Counterexample
from reach import BlockLinearSystem, BlockReachPlan, geometry2d
from reach import _tolerance as tol
from reach.geometry2d import _PLUS_MINUS
from reach.reachability import (
    BlockReachSequence,
    _chunks,
    _dims_index,
    direction_distance_bound,
)
from tests.reach.test_reach_small_batch import _same_bits, zonotope_batches

FloatArray = NDArray[np.float64]
SEEDS = st.integers(0, 2**32 - 1)


# ----------------------------------------------------------------- the oracle
# The former implementations (commit 09c6b8b), copied verbatim apart from the names;
# methods take their object as ``self``. ``former_code()`` puts them back in place,
# so that a whole check (and an oracle calling another) runs the former code.
def _old_polygon_distance_one(
    V: NDArray[np.float64], q: NDArray[np.float64], vertex_error: float
) -> tuple[NDArray[np.float64], NDArray[np.intp], NDArray[np.float64]]:
    """:func:`_polygon_distance` for one zonotope problem (vertices ``(2, N)``, ``q``
    ``(2,)``, its vertex error), bit for bit: the same operations element by element,
    with the per-problem scalars (the scale, the box test, the chosen edge) as Python
    floats (the same IEEE operations; ``math.frexp`` and ``math.ldexp`` are exact like
    their numpy counterparts). The early exit's lead entry is one such problem."""
    n = V.shape[1]
    with np.errstate(over="ignore", divide="ignore", invalid="ignore"):
        Y = np.empty((3, 2, n))
        np.subtract(V[:, 1:], V[:, :-1], out=Y[2, :, :-1])
        np.subtract(V[:, 0], V[:, -1], out=Y[2, :, -1])
        np.subtract(q[:, None], V, out=Y[1])
        WE = Y[1:]
        aWE = np.abs(WE)
        ex = math.frexp(float(np.maximum.reduce(aWE, axis=None)))[1]
        sc = math.ldexp(1.0, min(max(-ex, -1020), 1020))  # 2^1020 stays finite
        WE *= sc
        np.multiply(Y[1, ::-1], _PLUS_MINUS, out=Y[0])
        P = Y * Y[2:3]
        S3 = P[:, 0] + P[:, 1]  # (3, N): cross, num, den
        cross, num, den = S3[0], S3[1], S3[2]
        e = vertex_error * sc
        aWE *= sc
        w1e1 = aWE[:, 0] + aWE[:, 1]  # (2, N): |W|_1, |E|_1
        t1 = w1e1[1] + w1e1[0]
        neg_slack = -8.0 * (e + tol.UNIT_ROUNDOFF * t1) * (t1 + 2.0 * e) * (1.0 + 2.0**-40)
        lo = np.minimum.reduce(V, axis=1)
        hi = np.maximum.reduce(V, axis=1)
        inside = bool(
            np.logical_and.reduce(cross >= neg_slack)
            and lo[0] - vertex_error <= q[0] and lo[1] - vertex_error <= q[1]
            and q[0] <= hi[0] + vertex_error and q[1] <= hi[1] + vertex_error
        )
        pos = den > 0.0
        s = np.where(pos, np.minimum(np.maximum(num / np.where(pos, den, 1.0), 0.0), 1.0), 0.0)
        T = WE[0] - s * WE[1]  # W - s E
        d = np.hypot(T[0], T[1])  # hypot: no underflow of tiny distances
    edge = int(np.argmin(d))
    if inside:
        return np.zeros(1), np.full(1, -1, dtype=np.intp), np.zeros(1)
    return np.array([d[edge] / sc]), np.array([edge], dtype=np.intp), np.array([s[edge]])


def _old_min_projection_at(
    self,
    k: int,
    ia: NDArray[np.intp],
    ja: NDArray[np.intp],
    W: FloatArray,
    dims_list: tuple[tuple[int, ...], ...],
) -> FloatArray:
    """:meth:`pair_min_projection` at one step for many pairs, one direction per pair
    applied to several coordinate groups at once (fast path).

    Parameters
    ----------
    k : int
        The step.
    ia, ja : int arrays, shape (P,)
        Agent pairs.
    W : ndarray, shape (P, dd)
        One direction per pair.
    dims_list : tuple of R tuples of dd ints
        Coordinate groups, e.g. ``((0, 1), (2, 3))`` for position and velocity.

    Returns
    -------
    ndarray, shape (R, P)
        Sound lower bounds of ``min w . (x_i - x_j)[dims]`` over the step-k reach
        sets: ``w . (c_i - c_j) - sum |w . g|`` over both agents' generators and
        the rounding radius, minus the margin.
    """
    W = np.asarray(W, dtype=np.float64)
    R = len(dims_list)
    gens_cat = self.plan.gens_cat
    if gens_cat is None:
        steps = np.full(len(ia), k, dtype=np.intp)
        return np.stack([self.pair_min_projection(steps, ia, ja, W, dims) for dims in dims_list])
    P, dd = W.shape
    pdk = self.pair_differences_at(k, ia, ja)  # (s, P)
    WT = np.ascontiguousarray(W.T)  # (dd, P): pairs along the contiguous axis
    # The coordinate groups' centre differences in one gather, (R, dd, P).
    val = (WT * pdk[_dims_index(sum(dims_list, ()))].reshape(R, dd, P)).sum(axis=1)  # (R, P)
    # Shared generator shape: both agents' independent copies give 2 sum |w . g|;
    # one product against the coordinate groups side by side, Gg (dd, R ng), laid
    # out (R ng, P) with the pairs on the contiguous axis, so that the sum over
    # the generators runs across pairs (never a short reduction per pair).
    T = self.plan.grouped_generators(k, tuple(dims_list)).T @ WT
    proj = np.abs(T, out=T).reshape(R, -1, P).sum(axis=1)  # (R, P)
    w1 = np.abs(WT).sum(axis=0)  # |w|_1 bounds |w . e| for |e|_inf <= max err
    # seq.margin[k] covers these sums for |w|_1 <= 2; scaled up for longer directions.
    margin = np.maximum(0.5 * w1, 1.0) * self.margin[k]
    out: FloatArray = val - 2.0 * (proj + w1 * self.err_max[k]) - margin
    return out


def _old_pair_difference(
    self, steps: NDArray[np.intp], ia: NDArray[np.intp], ja: NDArray[np.intp], dims: tuple[int, ...]
) -> tuple[FloatArray, FloatArray]:
    """Return the difference zonotopes ``X_i - X_j`` projected on ``dims``, batched.

    Parameters
    ----------
    steps, ia, ja : int arrays, shape (B,)
        One (step, i, j) triple per problem.
    dims : tuple of int

    Returns
    -------
    c : ndarray, shape (B, dd)
    G : ndarray, shape (B, dd, 2 p0 + 2 K q + dd)
        Columns: agent i's initial and disturbance generators, the negated ones of
        agent j, and the (diagonal) rounding radius ``2 err``.

    Notes
    -----
    Soundness: ``Z(c, G)`` ⊇ the exact set of differences (rounding radius
    included). The generator order is fixed, so coefficients can be mapped back
    to agent i's and agent j's initial states and disturbances
    (:meth:`split_coefficients`).
    """
    d = _dims_index(tuple(dims))
    dd = len(dims)
    steps = np.asarray(steps, dtype=np.intp)
    B = steps.shape[0]
    p0, kq = self.gens0.shape[3], self.gens_w.shape[2]
    # Columns written in place (no concatenation): the same numbers as
    # [gi, gw, -gj, -gw, 2 diag(err)].
    G = np.empty((B, dd, 2 * p0 + 2 * kq + dd))
    shared = self.shared_generators
    if isinstance(d, slice):  # views first, then gather only what is needed
        cs = self.centers_t[:, d, :]
        c = cs[steps, :, ia] - cs[steps, :, ja]  # (B, dd)
        g0 = self.gens0[:, :, d, :]
        gi = g0[steps, 0] if shared else g0[steps, ia]
        gj = gi if shared else g0[steps, ja]
        gw = self.gens_w[:, d, :][steps]
    else:
        c = self.centers[steps, ia][:, d] - self.centers[steps, ja][:, d]
        gi = self.gens0[steps, self._g(ia)][:, d, :]
        gj = gi if shared else self.gens0[steps, ja][:, d, :]
        gw = self.gens_w[steps][:, d, :]
    G[:, :, :p0] = gi
    np.negative(gj, out=G[:, :, p0 + kq : 2 * p0 + kq])
    G[:, :, p0 : p0 + kq] = gw
    np.negative(gw, out=G[:, :, 2 * p0 + kq : 2 * p0 + 2 * kq])
    tail = G[:, :, 2 * p0 + 2 * kq :]
    tail[...] = 0.0
    e = 2.0 * self.err[steps][:, d]
    for t in range(dd):
        tail[:, t, t] = e[:, t]
    return c, G


def _old_sample_tiers(
    self, ks: NDArray[np.intp], ia: NDArray[np.intp], ja: NDArray[np.intp], lower: FloatArray,
    dims: tuple[int, int], threshold: float, first_failure: bool,
) -> tuple[FloatArray, NDArray[np.int8], FloatArray]:
    """Tiers 1 and 2 on (step, i, j) entries whose tier-0 bound ``lower`` (B,) did
    not exceed ``threshold``; returns the new bounds, tiers and directions (B,).

    ``first_failure=True``: in order, the first entry alone through both tiers,
    then tier 1 in chunks of 256, 1024, ... entries, the exact tier on a chunk's
    remaining entries in chunks of 8, 16, ...; the first chunk holding an entry
    that fails both stops everything (later entries keep their tier-0 bounds), so
    a violation costs the work of its chunk, not of every entry. The lead entry
    goes alone because the exact tier is reached almost only next to a
    violation, whose first entry in (step, pair) order is usually the violating
    one (then one small batch of each tier is the whole cost; per-entry work is
    a quarter of the exact tier's time on a batch of 6). Entry by entry the
    numbers do not depend on the chunking.
    """
    lower = np.array(lower, dtype=np.float64)
    method = np.zeros(lower.shape, dtype=np.int8)
    directions = np.zeros((lower.shape[0], 2))
    d = _dims_index(tuple(dims))
    every = np.arange(lower.shape[0], dtype=np.intp)
    for chunk in _chunks(every, first_failure, 256, 4, lead=1):
        kc, ic, jc = ks[chunk], ia[chunk], ja[chunk]
        ci = self.centers[kc, ic][:, d]
        cj = self.centers[kc, jc][:, d]
        dc = ci - cj
        nrm = np.hypot.reduce(dc, axis=1)
        ok = nrm > 0.0
        if ok.all():  # the usual case: no subset to gather
            e1 = chunk
        else:
            e1 = chunk[ok]
            kc, ic, jc, ci, cj, dc, nrm = kc[ok], ic[ok], jc[ok], ci[ok], cj[ok], dc[ok], nrm[ok]
        if e1.size:
            # pair_min_projection on the centres gathered here (the same numbers).
            w = dc / nrm[:, None]
            lb1 = direction_distance_bound(self._min_projection(kc, ic, jc, w, dims, ci, cj, dc), w)
            better = lb1 > lower[e1]
            lower[e1[better]] = lb1[better]
            method[e1[better]] = 1
            directions[e1[better]] = w[better]
        for sub in _chunks(chunk[lower[chunk] <= threshold], first_failure, 8):
            lower[sub] = self.exact_pair_distance(ks[sub], ia[sub], ja[sub], dims)
            method[sub] = 2
            directions[sub] = 0.0
            if first_failure and not (lower[sub] > threshold).all():
                return lower, method, directions
    return lower, method, directions


def _old_exact_pair_distance(
    self, steps: NDArray[np.intp], ia: NDArray[np.intp], ja: NDArray[np.intp], dims: tuple[int, int]
) -> FloatArray:
    """Return sound lower bounds of the exact distance between agents' 2-D sets.

    ``max(0, computed - margin)`` for the distance from the origin to the
    difference zonotope of each (step, i, j) triple (shape (B,)).

    Soundness: result <= exact distance.
    """
    c, G = self.pair_difference(steps, ia, ja, dims)
    out, data = geometry2d.origin_distance_lower(c, G)
    # Kept for a witness of a failing entry (closest_point_coefficients_at):
    # the last batch only, read-only inputs, never part of a bound.
    self._cache["exact"] = (np.array(steps), np.array(ia), np.array(ja), tuple(dims), c, data)
    return out


def _old_closest_point_coefficients_at(self, k: int, i: int, j: int, dims: tuple[int, int]) -> FloatArray:
    """Coefficients of :meth:`pair_difference`'s generators at a closest point of
    ``X_i - X_j`` (step k, projected on ``dims``) to the origin, (m,).

    The same numbers as ``geometry2d.closest_point_coefficients`` on the
    pair's difference zonotope; when the last :meth:`exact_pair_distance` batch
    held the entry, its vertices and closest edge are reused (no second pass).
    A witness for a replay, not a bound: the replay decides.
    """
    hit = self._cache.get("exact")
    if hit is not None:
        ks, ia, ja, hdims, c, data = hit
        if hdims == tuple(dims):
            where = np.nonzero((ks == k) & (ia == i) & (ja == j))[0]
            if where.size:
                b = int(where[0])
                coef: FloatArray = data.coefficients(b, c[b], np.zeros(2))
                return coef
    c1, G1 = self.pair_difference(np.array([k]), np.array([i]), np.array([j]), dims)
    out: FloatArray = geometry2d.closest_point_coefficients(c1, G1, np.zeros((1, 2)))[0]
    return out


def _old_terminal_directions(self, seq: BlockReachSequence, ps: NDArray[np.intp]) -> FloatArray:
    """Pick a direction per pair for the terminal certificate (untrusted search).

    Tier 0 (closed form): with ``R_p, R_v`` the pair's radius bounds, the unit
    directions with ``w . dp_c >= d_min + R_p`` and ``w . dv_c >= R_v`` form two
    arcs; the midpoint of their intersection works for the exact supports too.
    Tier 1, for pairs where the arcs miss: a grid of 256 directions scored with
    the exact supports.
    """
    spec = self.spec
    ia, ja = self._I[ps], self._J[ps]
    K = seq.horizon
    C = seq.pair_differences_at(K, ia, ja).T  # (len(ps), s)
    dp = C[:, list(spec.position_dims)]
    dv = C[:, list(spec.velocity_dims)]
    # seq._radius(dims)[K] (the plan's radius plus the rounding radius' length),
    # with the rounding radius' length computed once for both groups.
    en, mk = seq._err_norm2()[K], seq.margin[K]
    Rp = 2.0 * (seq.plan.radius(spec.position_dims)[K] + en).max() + mk
    Rv = 2.0 * (seq.plan.radius(spec.velocity_dims)[K] + en).max() + mk
    na, nb = np.hypot(dv[:, 0], dv[:, 1]), np.hypot(dp[:, 0], dp[:, 1])
    with np.errstate(invalid="ignore", divide="ignore"):  # clip by min/max: fewer calls
        ha = np.arccos(np.minimum(np.maximum(Rv / na, -1.0), 1.0))
        hb = np.arccos(np.minimum(np.maximum((spec.d_min + Rp) / nb, -1.0), 1.0))
    ta = np.arctan2(dv[:, 1], dv[:, 0])
    # Signed angle from dv to dp in (-pi, pi].
    delta = np.arctan2(dv[:, 0] * dp[:, 1] - dv[:, 1] * dp[:, 0], (dv * dp).sum(axis=1))
    lo = np.maximum(-ha, delta - hb)
    hi = np.minimum(ha, delta + hb)
    ok = (na > Rv) & (nb > spec.d_min + Rp) & (lo < hi)
    if not ok.any():  # every arc pair misses (e.g. a lone UNKNOWN pair): the grid only
        return self._grid_directions(seq, ps)
    theta = ta + 0.5 * (lo + hi)
    W = np.stack([np.cos(theta), np.sin(theta)], axis=1)
    if not ok.all():
        W[~ok] = self._grid_directions(seq, ps[~ok])
    return W


def _old_separation_failure(
    self, seq: BlockReachSequence, x: FloatArray, U: FloatArray, k: int, p: int, bound: float
) -> CheckResult:
    """The separation bound of pair ``p`` at step ``k`` failed (``bound`` <= d_min):
    replay the closest point of the difference set (UNSAFE only when replayed)."""
    spec = self.spec
    i, j = int(self._I[p]), int(self._J[p])
    # The exact tier's vertices for this entry are reused when it computed them.
    alpha = seq.closest_point_coefficients_at(k, i, j, spec.position_dims)
    a0_i, aw_i, a0_j, aw_j = seq.split_coefficients(alpha)
    x_true, w_seq = self._witness(seq, x, {i: (a0_i, aw_i), j: (a0_j, aw_j)})
    trace = self._replay(x_true, U, w_seq, k)
    d = trace[k].reshape(spec.system.n_agents, -1)[:, list(spec.position_dims)]
    dist = float(np.hypot(*(d[i] - d[j])))
    if dist <= spec.d_min:
        return CheckResult.unsafe(
            Counterexample(k, f"separation({i},{j})", dist - spec.d_min, trace[k]),
            f"agents {i} and {j} can come within {dist:.6g} <= d_min at step {k} "
            "(replayed from an initial state and disturbances in the sets)",
        )
    return CheckResult.unknown(
        f"separation of agents {i} and {j} at step {k} not proved (lower bound "
        f"{bound:.6g}); the replayed closest point is at {dist:.6g} (rounding)"
    )


def _old_replay(self, x0: FloatArray, U: FloatArray, Wd: FloatArray, upto: int) -> list[FloatArray]:
    """The plant's states from ``x0`` under ``U`` and the disturbances ``Wd``, steps 0..upto.

    The same expression as :meth:`bbverify.plant.LinearPlant.step` (``A x + B u``,
    then ``+ E w``), so the states are bit for bit the plant's, without
    re-validating inputs this checker built itself (finite by construction; a
    non-finite state is still refused).
    """
    plant = self._plant
    A, B, E = plant.A, plant.B, plant.E
    states = [np.asarray(x0, dtype=np.float64)]
    with np.errstate(over="ignore", invalid="ignore"):
        for k in range(upto):
            out = A @ states[-1] + B @ U[k]
            if E is not None:
                out = out + E @ Wd[k]
            states.append(out)
    if not np.isfinite(states[-1]).all():
        raise InvalidArgument("replay: the state overflowed to inf or NaN")
    return states


def _old_grid_directions(self, seq: BlockReachSequence, ps: NDArray[np.intp]) -> FloatArray:
    spec = self.spec
    grid = _TERMINAL_GRID  # (G, 2)
    steps = np.full(ps.shape[0], seq.horizon, dtype=np.intp)
    ia, ja = self._I[ps], self._J[ps]
    scores = []
    K = seq.horizon
    gens = seq.plan.gens_cat
    C = seq.pair_differences_at(K, ia, ja)  # (s, B)
    for dims in (spec.position_dims, spec.velocity_dims):
        d = list(dims)
        if gens is not None:
            # Shared generator shape: the support part, 2 sum_g |w . g| plus the
            # rounding box, is the same for every pair; one row per direction.
            # Its generator term depends only on the plan: computed once per
            # plan, step and coordinates (the same numbers).
            spread = self._grid_spread(seq.plan, K, dims) + 2.0 * (_TERMINAL_GRID_ABS @ seq.err[K][d])
            scores.append(C[d].T @ grid.T - spread)
        else:
            c, G = seq.pair_difference(steps, ia, ja, dims)
            scores.append(c @ grid.T - np.abs(np.einsum("gd,bdn->bgn", grid, G)).sum(axis=2))
    score = np.minimum(scores[0] - spec.d_min, scores[1])
    out: FloatArray = grid[np.argmax(score, axis=1)]
    return out

def _old_distance_bound(m: float, w: FloatArray) -> float:
    """The former check's bound of one redo pair: ``direction_distance_bound(m[0], W_redo)``."""
    return float(direction_distance_bound(np.array([m]), w[None, :])[0])


@contextlib.contextmanager
def former_code() -> Iterator[None]:
    """Run the former implementations in place of the changed ones."""
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(geometry2d, "_polygon_distance_one", _old_polygon_distance_one)
        for name, fn in [("pair_difference", _old_pair_difference), ("_sample_tiers", _old_sample_tiers),
                         ("exact_pair_distance", _old_exact_pair_distance),
                         ("closest_point_coefficients_at", _old_closest_point_coefficients_at),
                         ("min_projection_at", _old_min_projection_at)]:
            mp.setattr(BlockReachSequence, name, fn)
        for name, fn in [("_terminal_directions", _old_terminal_directions), ("_grid_directions", _old_grid_directions),
                         ("_separation_failure", _old_separation_failure), ("_replay", _old_replay)]:
            mp.setattr(rc.ReachabilityChecker, name, fn)
        mp.setattr(rc, "direction_distance_bound_one", lambda m, w0, w1: _old_distance_bound(m, np.array([w0, w1])))
        yield


# ----------------------------------------------------------------- scenes
def _scene(draw: Any, rng: np.random.Generator) -> tuple[rc.ReachabilityChecker, FloatArray, Any]:
    """A grid or robot scene (shared generators; case B with disturbance generators),
    its state perturbed."""
    kind = draw(st.sampled_from(["grid", "grid", "robotA", "robotB"]))
    N = draw(st.sampled_from([2, 3, 5, 7]))
    K = draw(st.sampled_from([1, 3, 12]))
    if kind == "grid":
        checker, x, proposal = rc.grid_scene(
            N, K, draw(st.sampled_from(rc.GRID_KINDS)), spacing=float(rng.uniform(1.6, 3.2)),
            spread=float(rng.choice([0.0, 0.05, 0.1])),
        )
    else:
        checker, x, proposal = rc.robot_scene(kind[-1], N, K, radius=float(rng.uniform(1.0, 4.5)))
    x = x + rng.normal(size=x.shape) * float(rng.choice([0.0, 0.02, 0.3]))
    return checker, x, proposal


def _separate_plan_seq(rng: np.random.Generator, N: int, K: int) -> BlockReachSequence:
    """A reach sequence whose agents have their own generator shapes (no gens_cat)."""
    system = BlockLinearSystem.double_integrator(0.3, N)
    G0 = rng.normal(size=(N, 4, 3)) * 0.05
    G0[0, :, 0] = 0.0
    plan = BlockReachPlan(system, K, G0)
    x = rng.normal(size=N * 4) * 2.0
    return plan.propagate(x, rng.normal(size=(K, 2 * N)) * 0.3)


def _directions(rng: np.random.Generator, n: int, dd: int, how: str) -> FloatArray:
    W = rng.normal(size=(n, dd))
    if how == "zero":
        W[rng.integers(0, n)] = 0.0
    elif how == "signed_zero":
        W[:, 0] = rng.choice([0.0, -0.0], size=n)
    elif how == "tiny":
        W *= 2.0**-1070
    elif how == "huge":
        W *= 2.0**600
    elif how == "axis":
        W = np.round(W)
    return W


# ----------------------------------------------------------------- geometry2d
@settings(max_examples=400, deadline=None)
@given(zonotope_batches(one=True))
def test_polygon_distance_one_has_the_former_bits(batch):
    """The single-problem polygon distance (box test first, an inside point returns
    before the edge projections): the former distance, edge and position, bit for
    bit, for points inside, outside, on vertices and edges."""
    c, G, q = batch
    with np.errstate(all="ignore"):
        Hs, _, _ = geometry2d._canonical_generators(G)
        V = geometry2d._vertices(c, Hs)
        ve = float(geometry2d.vertex_error(c, G)[0])
        want = _old_polygon_distance_one(V[0], q[0], ve)
        got = geometry2d._polygon_distance_one(V[0], q[0], ve)
    for g, w in zip(got, want, strict=True):
        _same_bits(g, w)


@settings(max_examples=400, deadline=None)
@given(zonotope_batches(one=True), st.booleans())
def test_origin_distance_lower_one_has_the_former_bits(batch, strided):
    """The fused single-zonotope exact tier: the former bound and every field of the
    data behind it (distance, edge, position, flip signs, order, vertices); a
    non-contiguous generator matrix takes the batched path, with the same bits."""
    c, G, _ = batch
    G1 = np.asfortranarray(G[0]) if strided else G[0]
    with np.errstate(all="ignore"):
        with former_code():
            want_lower, want = geometry2d.origin_distance_lower(c, G)
        got_lower, got = geometry2d.origin_distance_lower_one(c[0], G1)
    _same_bits(got_lower, want_lower)
    for g, w in zip(got, want, strict=True):
        _same_bits(g, w)


# ----------------------------------------------------------------- reach sequences
@settings(max_examples=120, deadline=None)
@given(st.data(), SEEDS, st.sampled_from([(0, 1), (2, 3), (0, 2), (1, 0), (3, 1)]), st.booleans())
def test_pair_difference_one_has_the_former_bits(data, seed, dims, separate):
    """One (step, i, j) entry by basic indexing: the former centre and generator
    columns (shared, disturbance and per-agent generator shapes; contiguous and
    gathered coordinates; i > j and negative indices)."""
    rng = np.random.default_rng(seed)
    if separate:
        seq = _separate_plan_seq(rng, int(rng.integers(2, 6)), int(rng.integers(1, 6)))
    else:
        checker, x, proposal = _scene(data.draw, rng)
        seq = checker.spec.plan(proposal.commands.shape[0]).propagate(x, proposal.commands)
    N, K = seq.n_agents, seq.horizon
    k, i = int(rng.integers(-1, K + 1)), int(rng.integers(-1, N))
    j = int(rng.choice([v for v in range(N) if v != i % N]))
    args = (np.array([k]), np.array([i]), np.array([j]), dims)
    for g, w in zip(seq.pair_difference(*args), _old_pair_difference(seq, *args), strict=True):
        _same_bits(g, w)
    with pytest.raises(IndexError):
        seq.pair_difference(np.array([K + 1]), np.array([0]), np.array([1]), dims)


@settings(max_examples=120, deadline=None)
@given(st.data(), SEEDS, st.booleans(), st.booleans(), st.integers(1, 12))
def test_sample_tiers_lead_entry_has_the_former_bits(data, seed, first_failure, coincide, n):
    """The sample tiers with the lead entry's tier 1 on floats: every bound, tier and
    direction bit for bit the former ones (the same chunking), including coincident
    centres (no tier-1 direction), thresholds that every entry, some or none pass,
    and the exact tier's witness afterwards."""
    rng = np.random.default_rng(seed)
    checker, x, proposal = _scene(data.draw, rng)
    spec = checker.spec
    if coincide:
        x[4:6] = x[0:2]
    seq = spec.plan(proposal.commands.shape[0]).propagate(x, proposal.commands)
    ia, ja = spec.pairs
    K = seq.horizon
    ks = np.sort(rng.integers(0, K + 1, size=n)).astype(np.intp)
    ps = rng.integers(0, ia.size, size=n)
    if coincide:
        ps[0] = 0
    lower0 = seq.radius_separation_at(ks, ia[ps], ja[ps], spec.position_dims)
    thr = float(rng.choice([spec.d_min, 0.0, 3.0, 1e3, -1e3]))
    args = (ks, ia[ps], ja[ps], lower0, spec.position_dims, thr, first_failure)
    with np.errstate(all="ignore"):
        with former_code():
            want = seq._sample_tiers(*args)
            want_cx = [_old_closest_point_coefficients_at(seq, int(ks[b]), int(ia[ps[b]]), int(ja[ps[b]]),
                                                          spec.position_dims) for b in range(min(n, 3))]
        got = seq._sample_tiers(*args)
        got_cx = [seq.closest_point_coefficients_at(int(ks[b]), int(ia[ps[b]]), int(ja[ps[b]]), spec.position_dims)
                  for b in range(min(n, 3))]
    for g, w in zip(got, want, strict=True):
        _same_bits(g, w)
    for g, w in zip(got_cx, want_cx, strict=True):
        _same_bits(g, w)


@settings(max_examples=150, deadline=None)
@given(st.data(), SEEDS, st.sampled_from(["generic", "zero", "signed_zero", "tiny", "huge", "axis"]),
       st.sampled_from([((0, 1), (2, 3)), ((0, 1),), ((2, 3), (0, 1)), ((1, 0), (3, 2))]))
def test_min_projection_at_one_pair_has_the_former_bits(data, seed, how, dims_list):
    """One pair's projections on floats: the former bounds, for zero, signed-zero,
    tiny, huge and unnormalised directions and any coordinate groups."""
    rng = np.random.default_rng(seed)
    checker, x, proposal = _scene(data.draw, rng)
    seq = checker.spec.plan(proposal.commands.shape[0]).propagate(x, proposal.commands)
    ia, ja = checker.spec.pairs
    p = int(rng.integers(0, ia.size))
    k = int(rng.integers(0, seq.horizon + 1))
    W = _directions(rng, 1, 2, how)
    with np.errstate(all="ignore"):
        want = _old_min_projection_at(seq, k, ia[p : p + 1], ja[p : p + 1], W, dims_list)
        got = seq.min_projection_at(k, ia[p : p + 1], ja[p : p + 1], W, dims_list)
    _same_bits(got, want)


@settings(max_examples=100, deadline=None)
@given(st.data(), SEEDS, st.integers(1, 6))
def test_exact_pair_distance_has_the_former_bits(data, seed, n):
    """The exact tier on one entry (the fused path) and on a batch: the former bounds,
    and the witness coefficients of every entry, from the cache or a fresh pass."""
    rng = np.random.default_rng(seed)
    checker, x, proposal = _scene(data.draw, rng)
    spec = checker.spec
    seq = spec.plan(proposal.commands.shape[0]).propagate(x, proposal.commands)
    ia, ja = spec.pairs
    ks = rng.integers(0, seq.horizon + 1, size=n).astype(np.intp)
    ps = rng.integers(0, ia.size, size=n)
    dims = spec.position_dims if rng.random() < 0.8 else spec.velocity_dims
    entries = [(int(ks[b]), int(ia[ps[b]]), int(ja[ps[b]])) for b in range(n)]
    with np.errstate(all="ignore"):
        with former_code():
            want = seq.exact_pair_distance(ks, ia[ps], ja[ps], dims)
            want_cx = [seq.closest_point_coefficients_at(*e, dims) for e in entries]
            want_miss = seq.closest_point_coefficients_at(0, int(ia[-1]), int(ja[-1]), dims)
        got = seq.exact_pair_distance(ks, ia[ps], ja[ps], dims)
        got_cx = [seq.closest_point_coefficients_at(*e, dims) for e in entries]
        got_miss = seq.closest_point_coefficients_at(0, int(ia[-1]), int(ja[-1]), dims)
    _same_bits(got, want)
    for g, w in zip(got_cx, want_cx, strict=True):
        _same_bits(g, w)
    _same_bits(got_miss, want_miss)


@settings(max_examples=80, deadline=None)
@given(st.data(), SEEDS)
def test_separation_failure_has_the_former_result(data, seed):
    """A failed separation bound at any (step, pair), replayed: the former result
    (UNSAFE with its counterexample when the replay comes within d_min, else UNKNOWN
    with the replayed distance), after the exact tier ran on that entry or not."""
    rng = np.random.default_rng(seed)
    checker, x, proposal = _scene(data.draw, rng)
    spec = checker.spec
    U = proposal.commands
    seq = spec.plan(U.shape[0]).propagate(x, U)
    k, p = int(rng.integers(0, seq.horizon + 1)), int(rng.integers(0, spec.pairs[0].size))
    if rng.random() < 0.5:  # the exact tier's cache holds the entry
        seq.exact_pair_distance(np.array([k]), spec.pairs[0][p : p + 1], spec.pairs[1][p : p + 1], spec.position_dims)
    bound = float(rng.uniform(0.0, 2.0))
    with np.errstate(all="ignore"):
        with former_code():
            want = checker._separation_failure(seq, x, U, k, p, bound)
        got = checker._separation_failure(seq, x, U, k, p, bound)
    _same_result(got, want)


# ----------------------------------------------------------------- the checker
@settings(max_examples=100, deadline=None)
@given(st.data(), SEEDS, st.sampled_from([1.0, 1e150, 1e-150]))
def test_terminal_direction_of_one_pair_has_the_former_bits(data, seed, scale):
    """The arc test and the grid search of one pair (the checker's redo of a failed
    guess): the former directions for pairs whose arcs meet, miss, or overflow (huge
    states)."""
    rng = np.random.default_rng(seed)
    checker, x, proposal = _scene(data.draw, rng)
    with np.errstate(all="ignore"):
        seq = checker.spec.plan(proposal.commands.shape[0]).propagate(x * scale, proposal.commands)
        for p in rng.permutation(checker.spec.pairs[0].size)[:4]:
            ps = np.array([p], dtype=np.intp)
            got, got_grid = checker._terminal_directions(seq, ps), checker._grid_directions(seq, ps)
            with former_code():
                want, want_grid = checker._terminal_directions(seq, ps), checker._grid_directions(seq, ps)
            _same_bits(got, want)
            _same_bits(got_grid, want_grid)


FLOATS = st.sampled_from([0.0, -0.0, 1.0, -1.0, 2.0**-1074, -(2.0**-1074), 1e-300, 1e300, math.inf, -math.inf,
                          math.nan, 0.7, -3.5])


@settings(max_examples=400, deadline=None)
@given(st.one_of(FLOATS, st.floats(allow_nan=True, allow_infinity=True)), FLOATS,
       st.one_of(FLOATS, st.floats(allow_nan=False, allow_infinity=True)))
def test_distance_bound_of_one_pair_matches_direction_distance_bound(m, w0, w1):
    """The redo pair's distance bound on floats is ``direction_distance_bound`` bit
    for bit, for zero, signed-zero, subnormal, huge, infinite and NaN inputs."""
    w = np.array([w0, w1])
    with np.errstate(all="ignore"):
        _same_bits(np.float64(rc.direction_distance_bound_one(m, *w.tolist())), np.float64(_old_distance_bound(m, w)))


@settings(max_examples=100, deadline=None)
@given(st.data(), SEEDS, st.booleans())
def test_replay_has_the_former_and_the_plants_bits(data, seed, fortran):
    """The replay: the former states and the plant's own ``step``, bit for bit, for
    C- and Fortran-ordered commands; an overflow is refused as before."""
    rng = np.random.default_rng(seed)
    checker, x, proposal = _scene(data.draw, rng)
    K = proposal.commands.shape[0]
    n = x.size
    U = np.array(proposal.commands) + rng.normal(size=proposal.commands.shape) * float(rng.choice([0.0, 1.0, 1e5]))
    if fortran:
        U = np.asfortranarray(U)
    Wd = rng.normal(size=(K, n)) * 0.01
    x0 = x * float(rng.choice([1.0, 1e-300, 1e200]))
    got = checker._replay(x0, U, Wd, K)
    want = _old_replay(checker, x0, U, Wd, K)
    plant = checker._plant
    state = x0
    for k in range(K + 1):
        _same_bits(got[k], want[k])
        _same_bits(got[k], state)
        if k < K:
            state = plant.step(state, U[k], Wd[k] if plant.E is not None else None)
    huge = np.full(n, 1.7e308)  # p + dt v overflows in the first step
    with pytest.raises(InvalidArgument, match="overflowed"):
        checker._replay(huge, U, Wd, K)
    with pytest.raises(InvalidArgument, match="overflowed"):
        _old_replay(checker, huge, U, Wd, K)


def _same_result(got: CheckResult, want: CheckResult) -> None:
    assert got.verdict == want.verdict
    assert got.reason == want.reason
    _same_bits(np.float64(got.min_margin), np.float64(want.min_margin))
    assert (got.counterexample is None) == (want.counterexample is None)
    if want.counterexample is not None:
        gc, wc = got.counterexample, want.counterexample
        assert (gc.step, gc.constraint) == (wc.step, wc.constraint)
        _same_bits(np.float64(gc.margin), np.float64(wc.margin))
        _same_bits(gc.state, wc.state)
    assert (got.certificate is None) == (want.certificate is None)
    if want.certificate is not None:
        for f in ("x0", "commands", "separation_method", "separation_directions", "terminal_directions",
                  "margins", "segment_directions"):
            g, w = getattr(got.certificate, f), getattr(want.certificate, f)
            assert (g is None) == (w is None), f
            if w is not None:
                _same_bits(g, w)


@settings(max_examples=120, deadline=None)
@given(st.data(), SEEDS, st.booleans())
def test_checks_have_the_former_results(data, seed, unpruned):
    """Whole checks: the former CheckResult (verdict, reason, margin bits, the
    counterexample's step, constraint, margin and state, the certificate's arrays)
    and the former kernel re-check, on grid and robot scenes of every kind."""
    rng = np.random.default_rng(seed)
    checker, x, proposal = _scene(data.draw, rng)
    if unpruned:
        checker.prune = False
    with np.errstate(all="ignore"):
        with former_code():
            want = checker.check(x, proposal)
            want_k = None if want.certificate is None else check_proposal(
                want.certificate, checker.problem, x, proposal.commands)
        got = checker.check(x, proposal)
        got_k = None if got.certificate is None else check_proposal(got.certificate, checker.problem, x, proposal.commands)
    _same_result(got, want)
    if want_k is not None:
        assert got_k is not None
        assert (got_k.verdict, got_k.reason) == (want_k.verdict, want_k.reason)


@pytest.mark.parametrize("kind", rc.GRID_KINDS)
@pytest.mark.parametrize(("N", "K"), [(7, 12), (14, 12), (7, 48), (56, 12)])
def test_benchmark_scenes_have_the_former_results(N, K, kind):
    """The benchmark's scaling scenes: the former results (UNSAFE replayed at step 7,
    UNKNOWN on the terminal, SAFE with its certificate)."""
    checker, x, proposal = rc.grid_scene(N, K, kind)
    with former_code():
        want = checker.check(x, proposal)
    got = checker.check(x, proposal)
    assert got.verdict.name == kind.upper()
    _same_result(got, want)


def test_the_comparisons_can_fail():
    """The result comparison sees one ulp of margin and a sign of zero in a state."""
    checker, x, proposal = rc.grid_scene(7, 12, "unsafe")
    r = checker.check(x, proposal)
    cx = r.counterexample
    assert cx is not None
    nudged = CheckResult.unsafe(Counterexample(cx.step, cx.constraint, math.nextafter(cx.margin, 1.0), cx.state),
                                r.reason)
    with pytest.raises(AssertionError):
        _same_result(nudged, r)
    state = np.array(cx.state)
    state[np.nonzero(state == 0.0)[0][:1] if (state == 0.0).any() else 0] = -0.0 if (state == 0.0).any() else 1.0
    flipped = CheckResult.unsafe(Counterexample(cx.step, cx.constraint, cx.margin, state), r.reason)
    with pytest.raises(AssertionError):
        _same_result(flipped, r)
