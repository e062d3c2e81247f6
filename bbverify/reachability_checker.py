"""ReachabilityChecker: the decision module's checker for uncertain linear multi-agent plants.

It checks a proposed command sequence for *every* initial state in the uncertainty
set around the measured state and every disturbance sequence: zonotope reach sets of
each agent (commands folded into the centres, per-agent generator blocks), pairwise
separation of the agents' position sets at every step (a cheap sound bound first, the
exact 2-D zonotope distance only where the bound is inconclusive), the speed bound
over the velocity sets, the acceleration bound on the commands, and the terminal
divergence certificate over the final set (zero command forever).

A SAFE result carries a :class:`~bbverify.kernel.reach_certificate.ReachCertificate`
that the kernel re-checks from scratch. A suspected violation is turned into a
concrete initial state and disturbance sequence (the generator coefficients of the
closest point) and replayed on the plant; only a replayed violation is UNSAFE.

Between samples (``separation="continuous"``, the default): every execution's
positions move on the segment from step k to step k+1, so the pair's relative
position lies in ``conv(D_k ∪ D_{k+1})``; its distance from the origin is bounded
below by a radius bound about the centre segment or by a direction found by an
angular search over the vertices of both difference zonotopes (untrusted; the
kernel evaluates the direction's support bound). ``separation="samples"`` is the
paper's check at the sampling instants only. After the horizon the straight-line
motion is covered for all real t >= 0 by the terminal certificate.

Not covered: a disturbance that persists after the horizon (then no terminal
certificate exists and the verdict is UNKNOWN).
"""

from __future__ import annotations

import argparse
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from bbverify._validation import as_finite_array
from bbverify.errors import DimensionMismatch, InvalidArgument
from bbverify.kernel import Problem
from bbverify.kernel.reach_certificate import (
    ReachCertificate,
    ReachSpec,
    acceleration_margins,
    terminal_lower_bounds,
    terminal_unsupported,
)
from bbverify.plant import LinearPlant, SafetySpec
from bbverify.sequence import CommandSequence
from bbverify.verdict import CheckResult, Counterexample
from reach import geometry2d
from reach.reachability import (
    BlockLinearSystem,
    BlockReachPlan,
    BlockReachSequence,
    direction_distance_bound,
    direction_distance_bound_one,
)
from reach.sets import Box, Zonotope

__all__ = ["GRID_KINDS", "ReachabilityChecker", "add_arguments", "grid_scene", "robot_scene", "run"]

FloatArray = NDArray[np.float64]


class PrefixEvidence(NamedTuple):
    """What :meth:`ReachabilityChecker.check_prefix` proved of a sequence's commands."""

    seq: BlockReachSequence
    separation_method: NDArray[np.int8]
    separation_directions: FloatArray
    margins: FloatArray
    segment_directions: FloatArray | None
    margin: float


class ReachabilityChecker:
    """Set-based checker for N identical, independent linear agents under uncertainty.

    Parameters
    ----------
    system : reach.BlockLinearSystem
        Per-agent dynamics ``x_i+ = A x_i + B u_i + w_i``, 2 commands (an
        acceleration) per agent.
    initial : Zonotope or Box
        Each agent's initial uncertainty around its measured state (dim s), e.g. the
        product of two outer 16-gons of L2 discs (position and velocity).
    disturbance : Zonotope, Box or None
        Per-agent, per-step disturbance set (dim s).
    d_min, v_max, a_max : float
        Separation (``> d_min``), speed (``<= v_max``) and acceleration
        (``<= a_max``) bounds.
    position_dims, velocity_dims : (int, int)
        Coordinates of position and velocity in the agent state.
    persistent_disturbance : bool
        Whether the disturbance keeps acting after the horizon (default True: then
        no terminal certificate exists and every proposal is UNKNOWN; see
        :class:`~bbverify.kernel.reach_certificate.ReachSpec`).
    separation : {"continuous", "samples"}
        Check the separation between samples too (default) or at the samples only
        (the paper's check).
    prune : bool
        Prune the pairwise stage by boxes first (default True) when the scene is
        larger than ``prune_above`` (steps + 1) x pairs: only pairs whose boxes do
        not prove the separation, step by step, go through the tiers, and a failure
        stops the search at the first violation. False runs every pair and step
        through the tiers (the reference; same verdicts and the same first
        violation).
    prune_above : int
        :attr:`~bbverify.kernel.reach_certificate.ReachSpec.prune_above` (default
        8192; 0 prunes always).

    Notes
    -----
    ``check(x, proposal)`` follows the checker protocol of
    :class:`~bbverify.checkers.Checker`; ``problem`` is the kernel problem its
    certificates are re-checked against.

    Examples
    --------
    >>> from bbverify.reachability_checker import robot_scene
    >>> checker, x, proposal = robot_scene("A")
    >>> checker.check(x, proposal).verdict.name
    'SAFE'
    """

    def __init__(
        self,
        system: BlockLinearSystem,
        initial: Zonotope | Box,
        disturbance: Zonotope | Box | None = None,
        *,
        d_min: float,
        v_max: float,
        a_max: float,
        position_dims: tuple[int, int] = (0, 1),
        velocity_dims: tuple[int, int] = (2, 3),
        persistent_disturbance: bool = True,
        separation: str = "continuous",
        prune: bool = True,
        prune_above: int = 8192,
    ) -> None:
        if not isinstance(prune, (bool, np.bool_)):
            raise InvalidArgument(f"prune: expected a bool, got {prune!r}")
        self.prune = bool(prune)
        spec = ReachSpec(
            system, initial, disturbance, d_min, v_max, a_max,  # type: ignore[arg-type]
            position_dims, velocity_dims, bool(persistent_disturbance), separation,
            prune_above=prune_above,
        )
        self.spec = spec
        A, B = system.dense()
        n = system.state_dim
        plant = LinearPlant(A, B, np.eye(n) if spec.disturbance is not None else None)
        self._plant = plant
        ia, ja = spec.pairs
        self._I, self._J = ia, ja
        pos, vel = list(spec.position_dims), list(spec.velocity_dims)
        N, s = system.n_agents, system.agent_states
        self._agents_states = (N, s)
        (p0, p1), (v0, v1) = spec.position_dims, spec.velocity_dims
        self._xy_rows = np.array([p0, v0, p1, v1], dtype=np.intp)
        self._spread_cache: dict[tuple[int, tuple[int, int]], tuple[BlockReachPlan, FloatArray]] = {}

        def min_separation(x: FloatArray) -> float:
            X = np.asarray(x).reshape(N, s)
            d = X[ia][:, pos] - X[ja][:, pos]
            return float(np.hypot(d[:, 0], d[:, 1]).min() - spec.d_min)

        def max_speed(x: FloatArray) -> float:
            V = np.asarray(x).reshape(N, s)[:, vel]
            return float(spec.v_max - np.hypot(V[:, 0], V[:, 1]).max())

        def accel(u: FloatArray) -> float:
            A2 = np.asarray(u).reshape(N, 2)
            return float(spec.a_max - np.hypot(A2[:, 0], A2[:, 1]).max())

        # The point-wise spec serves replays and simulations; set-based claims are
        # re-derived by the registered kernel check from extra["reach"].
        self.problem = Problem(
            plant,
            SafetySpec({"separation": min_separation, "speed": max_speed}),
            extra={"reach": spec},
            command_spec=SafetySpec({"acceleration": accel}) if N * 2 == system.command_dim else None,
        )

    # ------------------------------------------------------------------ protocol
    def check(self, x: FloatArray, proposal: CommandSequence) -> CheckResult:
        """Check ``proposal`` from the measured state ``x`` for every state in the set.

        Returns
        -------
        CheckResult
            SAFE with a :class:`ReachCertificate`; UNSAFE with a replayed concrete
            counterexample (an initial state in the set, a disturbance sequence in
            the set, and the violating state); UNKNOWN when a bound is inconclusive
            without a replayable violation, or no terminal certificate is found.
        """
        spec = self.spec
        N, s = self._agents_states
        x = np.asarray(x, dtype=np.float64)
        if x.shape != (N * s,) or not np.isfinite(x).all():
            x = as_finite_array(x, "x", shape=(N * s,))  # raises the precise error
        if not isinstance(proposal, CommandSequence):
            raise InvalidArgument(f"proposal: expected a CommandSequence, got {type(proposal).__name__}")
        U = proposal.commands
        K, m = U.shape
        if m != 2 * N:
            raise DimensionMismatch(f"proposal: commands have {m} entries, the plant takes {2 * N}")
        if K > spec.max_horizon:
            # Never emit a certificate the kernel would not re-check.
            return CheckResult.unknown(f"horizon {K} exceeds the problem's max_horizon {spec.max_horizon}")
        prefix = self.check_prefix(x, U)
        if isinstance(prefix, CheckResult):
            return prefix
        seq, method, dirs, margins, seg_dirs, prefix_margin = prefix
        ia, ja = self._I, self._J
        why = terminal_unsupported(spec, U)
        if why:
            return CheckResult.unknown(f"terminal: {why}")
        W = self._terminal_guess(seq)
        dp_min, dv_min = terminal_lower_bounds(seq, spec, W)
        term_margin = float(dp_min.min()) - spec.d_min
        if not (term_margin > 0.0 and dv_min.min() >= 0.0):
            # Only the pairs whose first guess failed are searched and re-bounded
            # (the kernel re-derives every pair's bound from the final directions).
            redo = np.nonzero(~((dp_min > spec.d_min) & (dv_min >= 0.0)))[0]
            W_redo = self._terminal_directions(seq, redo)
            W[redo] = W_redo
            m = seq.min_projection_at(  # terminal_lower_bounds on those pairs
                seq.horizon, ia[redo], ja[redo], W_redo, (spec.position_dims, spec.velocity_dims)
            )
            if redo.shape[0] == 1:
                # One pair: direction_distance_bound on floats, and only that pair
                # can still fail (every other pair passed with its first guess).
                r = int(redo[0])
                dp_r = direction_distance_bound_one(float(m[0, 0]), *W_redo[0].tolist())
                dv_r = float(m[1, 0])
                dp_min[r], dv_min[r] = dp_r, dv_r
                term_margin = float(dp_min.min()) - spec.d_min
                if not (dp_r > spec.d_min and dv_r >= 0.0):
                    return self._terminal_unknown(r, dp_min[r], dv_min[r])
                bad = None
            else:
                dp_min[redo], dv_min[redo] = direction_distance_bound(m[0], W_redo), m[1]
                term_margin = float(dp_min.min()) - spec.d_min
                bad = ~((dp_min > spec.d_min) & (dv_min >= 0.0))
        else:
            bad = None
        if bad is not None and bad.any():
            p = int(np.argmax(bad))
            return self._terminal_unknown(p, dp_min[p], dv_min[p])
        cert = ReachCertificate(
            x0=x, commands=U, separation_method=method, separation_directions=dirs,
            terminal_directions=W, margins=margins, segment_directions=seg_dirs,
        )
        margin = min(prefix_margin, term_margin)
        return CheckResult.safe(cert, margin, "reach sets separated, within limits, diverging forever")

    def _terminal_unknown(self, p: int, dp: np.float64, dv: np.float64) -> CheckResult:
        """The UNKNOWN result of pair ``p`` without a divergence direction (its best
        bounds ``dp``, ``dv``)."""
        return CheckResult.unknown(
            f"terminal: no divergence direction found for agents ({int(self._I[p])}, {int(self._J[p])}) over the "
            f"final set (best min w.dp = {dp:.6g}, min w.dv = {dv:.6g})"
        )

    def check_prefix(self, x: FloatArray, U: FloatArray) -> CheckResult | PrefixEvidence:
        """The claims of the ``K`` commands ``U`` from ``x`` (validated), before any terminal:
        accelerations, separation at every step and (continuous) between steps, speeds.

        Returns the failure as a :class:`CheckResult` (UNSAFE with a replayed
        counterexample, or UNKNOWN), else the evidence for a certificate. Shared by
        this checker and the hold-mode checker (:mod:`bbverify.robots.hold`).
        """
        spec = self.spec
        N, s = self._agents_states
        acc = acceleration_margins(spec, U)
        acc_min = float(acc.min())
        if not acc_min >= 0.0:
            k, i = np.argwhere(~(acc >= 0.0))[0]
            return CheckResult.unsafe(
                Counterexample(int(k), f"acceleration[{int(i)}]", float(acc[k, i]), np.array(x)),
                f"command {int(k)} exceeds a_max for agent {int(i)} (margin {acc[k, i]:.6g})",
            )
        seq = spec.plan(U.shape[0])._propagate(x.reshape(N, s), U)
        if self.prune and spec.prunes(U.shape[0]):
            found = self._pruned_separation(seq, x, U)
        else:  # small scenes: the grid tiers, still stopping at the first violation
            found = self._full_separation(seq, x, U, first_failure=self.prune)
        if isinstance(found, CheckResult):
            return found
        method, dirs, margins, seg_dirs, sep_margin = found
        vmax = seq.max_norm_upper(spec.velocity_dims, spec.v_max)
        speed_margin = spec.v_max - float(vmax.max())
        if not speed_margin >= 0.0:
            return self._speed_failure(seq, x, U, vmax)
        return PrefixEvidence(seq, method, dirs, margins, seg_dirs, min(sep_margin, speed_margin, acc_min))

    def _pruned_separation(
        self, seq: BlockReachSequence, x: FloatArray, U: FloatArray
    ) -> CheckResult | tuple[NDArray[np.int8], FloatArray, FloatArray, FloatArray | None, float]:
        """Separation at (and between) the samples with box pruning first.

        Only the pairs whose boxes do not prove the separation
        (:meth:`~reach.reachability.BlockReachSequence.prune_pairs`; every pair in
        scenes below ``spec.prune_above``) go through the tiers, in (step, pair)
        order, stopping at the first failing chunk: the same verdict and the same
        first violation as :meth:`_full_separation`.
        """
        spec = self.spec
        pos, d_min = spec.position_dims, spec.d_min
        K1, P = seq.horizon + 1, self._I.shape[0]
        prune = spec.prunes(seq.horizon)
        cand = seq.prune_pairs(pos, d_min) if prune else seq.all_pairs(K1)
        lower, meth, dirs_c, first = seq.separation_bounds_at(
            cand.rows, cand.ia, cand.ja, pos, d_min, first_failure=True
        )
        if first >= 0:
            return self._separation_failure(seq, x, U, int(cand.rows[first]), int(cand.pairs[first]), float(lower[first]))
        method = np.zeros((K1, P), dtype=np.int8)
        method[cand.rows, cand.pairs] = meth
        dirs = np.zeros((K1, P, 2))
        dirs[cand.rows, cand.pairs] = dirs_c
        step_min = cand.floor.copy()
        np.minimum.at(step_min, cand.rows, lower)
        margins = step_min - d_min
        sep_margin = float(margins.min())
        seg_dirs = None
        if spec.separation == "continuous":
            sc = seq.prune_pairs(pos, d_min, segments=True) if prune else seq.all_pairs(K1 - 1)
            slower, sdirs, sfirst = seq.segment_bounds_at(sc.rows, sc.ia, sc.ja, pos, d_min, first_failure=True)
            if sfirst >= 0:
                return self._segment_failure(seq, x, U, int(sc.rows[sfirst]), int(sc.pairs[sfirst]), float(slower[sfirst]))
            seg_dirs = np.zeros((K1 - 1, P, 2))
            seg_dirs[sc.rows, sc.pairs] = sdirs
            seg_min = float(min(sc.floor.min(), slower.min() if slower.size else np.inf))
            sep_margin = min(sep_margin, seg_min - d_min)
        return method, dirs, margins, seg_dirs, sep_margin

    def _full_separation(
        self, seq: BlockReachSequence, x: FloatArray, U: FloatArray, *, first_failure: bool = False
    ) -> CheckResult | tuple[NDArray[np.int8], FloatArray, FloatArray, FloatArray | None, float]:
        """Separation with every pair and step through the tiers (small scenes; with
        ``prune=False`` the reference, without the early exit)."""
        spec = self.spec
        ia, ja = self._I, self._J
        lower, method, dirs = seq.separation_lower_bounds(
            ia, ja, spec.position_dims, spec.d_min, first_failure=first_failure
        )
        sep = lower - spec.d_min
        margins = sep.min(axis=1)  # per step
        sep_margin = float(margins.min())
        if not sep_margin > 0.0:
            k, p = (int(v) for v in np.argwhere(~(sep > 0.0))[0])
            return self._separation_failure(seq, x, U, k, p, float(lower[k, p]))
        seg_dirs = None
        if spec.separation == "continuous":
            seg_lower, seg_dirs = seq.segment_separation_lower_bounds(
                ia, ja, spec.position_dims, spec.d_min, first_failure=first_failure
            )
            seg_margin = seg_lower - spec.d_min
            if not (seg_margin > 0.0).all():
                k, p = (int(v) for v in np.argwhere(~(seg_margin > 0.0))[0])
                return self._segment_failure(seq, x, U, k, p, float(seg_lower[k, p]))
            sep_margin = min(sep_margin, float(seg_margin.min()))
        return method, dirs, margins, seg_dirs, sep_margin

    # ------------------------------------------------------------------ terminal
    def _terminal_guess(self, seq: BlockReachSequence) -> FloatArray:
        """First guess per pair (untrusted): the bisector of the relative position and
        velocity directions at step K, which works for clearly diverging pairs."""
        pd = seq.pair_differences_at(seq.horizon, self._I, self._J)  # (s, P)
        # Q[0] holds the x components of dp and dv, Q[1] the y components: (2, 2, P).
        Q = pd[self._xy_rows].reshape(2, 2, -1)
        # The sum of the two unit vectors (a zero vector stays zero), not normalised: the
        # bounds divide by |w| themselves. A zero sum gives a zero direction, whose
        # bounds fail, and the pair goes to the refined search.
        out: FloatArray = (Q / np.maximum(np.hypot(Q[0], Q[1]), 1e-300)).sum(axis=1).T  # (P, 2)
        return out

    def _terminal_directions(self, seq: BlockReachSequence, ps: NDArray[np.intp]) -> FloatArray:
        """Pick a direction per pair for the terminal certificate (untrusted search).

        Tier 0 (closed form): with ``R_p, R_v`` the pair's radius bounds, the unit
        directions with ``w . dp_c >= d_min + R_p`` and ``w . dv_c >= R_v`` form two
        arcs; the midpoint of their intersection works for the exact supports too.
        Tier 1, for pairs where the arcs miss: a grid of 256 directions scored with
        the exact supports.
        """
        spec = self.spec
        K = seq.horizon
        # seq._radius(dims)[K] (the plan's radius plus the rounding radius' length),
        # with the rounding radius' length computed once for both groups.
        en, mk = seq._err_norm2()[K], seq.margin[K]
        rp, rv = seq.plan.radius(spec.position_dims)[K], seq.plan.radius(spec.velocity_dims)[K]
        if ps.shape[0] == 1 and rp.shape[0] == 1:
            # One pair (the usual UNKNOWN), shared generator shape: the same
            # operations on Python floats (the max over one agent's radius is that
            # radius; numpy's hypot, arccos, arctan2, cos and sin on the scalars).
            enf, mkf = float(en), float(mk)
            Rp1 = 2.0 * (float(rp[0]) + enf) + mkf
            Rv1 = 2.0 * (float(rv[0]) + enf) + mkf
            return self._terminal_direction_one(seq, int(ps[0]), Rp1, Rv1)
        ia, ja = self._I[ps], self._J[ps]
        C = seq.pair_differences_at(K, ia, ja).T  # (len(ps), s)
        Rp = 2.0 * (rp + en).max() + mk
        Rv = 2.0 * (rv + en).max() + mk
        dp = C[:, list(spec.position_dims)]
        dv = C[:, list(spec.velocity_dims)]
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

    def _terminal_direction_one(self, seq: BlockReachSequence, p: int, Rp: float, Rv: float) -> FloatArray:
        """:meth:`_terminal_directions` for one pair ``p`` (radius bounds ``Rp``,
        ``Rv``): the same bits, shape (1, 2).

        The arc test's elementwise operations on Python floats (the same IEEE
        operations; a numpy sum of two terms is ``(0 + a) + b``), and numpy's own
        ``hypot``, ``arccos``, ``arctan2``, ``cos`` and ``sin`` on the scalars. The
        clipping ``min(max(r, -1), 1)`` of the batched path matters only where the
        arcs exist (``r`` in [0, 1) there); elsewhere the grid decides, as before."""
        spec = self.spec
        (p0, p1), (v0, v1) = spec.position_dims, spec.velocity_dims
        ct = seq.centers_t[seq.horizon]
        c = ct[:, int(self._I[p])] - ct[:, int(self._J[p])]  # pair_differences_at(K, [i], [j])[:, 0]
        cl = c.tolist()
        dp0, dp1, dv0, dv1 = cl[p0], cl[p1], cl[v0], cl[v1]
        na, nb = float(np.hypot(dv0, dv1)), float(np.hypot(dp0, dp1))
        reach_p = spec.d_min + Rp
        ps = np.array([p], dtype=np.intp)
        if not (na > Rv and nb > reach_p):
            return self._grid_directions(seq, ps, c)
        ha = float(np.arccos(min(max(Rv / na, -1.0), 1.0)))
        hb = float(np.arccos(min(max(reach_p / nb, -1.0), 1.0)))
        ta = float(np.arctan2(dv1, dv0))
        delta = float(np.arctan2(dv0 * dp1 - dv1 * dp0, (0.0 + dv0 * dp0) + dv1 * dp1))
        if delta != delta:  # NaN (an overflowed product): numpy's max/min keep it, lo < hi fails
            return self._grid_directions(seq, ps, c)
        lo = max(-ha, delta - hb)
        hi = min(ha, delta + hb)
        if not lo < hi:
            return self._grid_directions(seq, ps, c)
        theta = ta + 0.5 * (lo + hi)
        return np.array([[float(np.cos(theta)), float(np.sin(theta))]])

    def _grid_directions(
        self, seq: BlockReachSequence, ps: NDArray[np.intp], c1: FloatArray | None = None
    ) -> FloatArray:
        """The terminal grid search on pairs ``ps`` (see :meth:`_terminal_directions`);
        ``c1`` (s,): the step-K centre difference of a lone pair, when known."""
        spec = self.spec
        grid = _TERMINAL_GRID  # (G, 2)
        if ps.shape[0] == 1 and seq.plan.gens_cat is not None:
            return self._grid_direction_one(seq, int(ps[0]), c1)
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

    def _grid_direction_one(self, seq: BlockReachSequence, p: int, c: FloatArray | None = None) -> FloatArray:
        """:meth:`_grid_directions` of one pair ``p`` with a shared generator shape,
        (1, 2): the same bits. ``grid.dot(c)`` and ``|grid|.dot(e)`` are the BLAS
        gemv calls that ``c @ grid.T`` (a row times the transposed grid) and
        ``|grid| @ e`` make on these C-contiguous float64 operands, with less
        dispatch; the best direction is the first maximum, as ``argmax``."""
        spec = self.spec
        K = seq.horizon
        if c is None:
            ct = seq.centers_t[K]
            c = ct[:, int(self._I[p])] - ct[:, int(self._J[p])]  # pair_differences_at(K, [i], [j])[:, 0]
        err = seq.err[K]
        scores = []
        for dims in (spec.position_dims, spec.velocity_dims):
            d = list(dims)
            spread = self._grid_spread(seq.plan, K, dims) + 2.0 * _TERMINAL_GRID_ABS.dot(err[d])
            scores.append(_TERMINAL_GRID.dot(c[d]) - spread)
        score = np.minimum(scores[0] - spec.d_min, scores[1])
        out: FloatArray = _TERMINAL_GRID[int(score.argmax())][None, :].copy()
        return out

    def _grid_spread(self, plan: BlockReachPlan, K: int, dims: tuple[int, int]) -> FloatArray:
        """``2 sum_g |w . g|`` over the plan's shared step-K generators on ``dims``, one
        entry per direction of the terminal grid (read-only, cached per plan)."""
        key = (K, tuple(dims))
        hit = self._spread_cache.get(key)
        if hit is not None and hit[0] is plan:
            return hit[1]
        gens = plan.gens_cat
        if gens is None:
            raise InvalidArgument("_grid_spread: needs a shared generator shape")
        out: FloatArray = 2.0 * np.abs(_TERMINAL_GRID @ gens[K][list(dims)]).sum(axis=1)
        out.flags.writeable = False
        if len(self._spread_cache) >= 16:  # bounded: horizons come from proposals
            self._spread_cache.pop(next(iter(self._spread_cache)))
        self._spread_cache[key] = (plan, out)
        return out

    # ------------------------------------------------------------------ failures
    def _separation_failure(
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
        # The replayed positions' difference, coordinate by coordinate (the same
        # subtractions and hypot as on the (N, 2) position rows).
        s_, (p0, p1) = spec.system.agent_states, spec.position_dims
        xk = trace[k]
        dist = float(np.hypot(xk[i * s_ + p0] - xk[j * s_ + p0], xk[i * s_ + p1] - xk[j * s_ + p1]))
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

    def _segment_failure(
        self, seq: BlockReachSequence, x: FloatArray, U: FloatArray, k: int, p: int, bound: float
    ) -> CheckResult:
        """A segment bound failed: replay the closest points of the two step sets
        (UNSAFE only when a replayed execution comes within d_min between samples)."""
        spec = self.spec
        i, j = int(self._I[p]), int(self._J[p])
        best = np.inf
        best_trace: list[FloatArray] | None = None
        for step in (k, k + 1):
            alpha = seq.closest_point_coefficients_at(step, i, j, spec.position_dims)
            a0_i, aw_i, a0_j, aw_j = seq.split_coefficients(alpha)
            x_true, w_seq = self._witness(seq, x, {i: (a0_i, aw_i), j: (a0_j, aw_j)})
            trace = self._replay(x_true, U, w_seq, k + 1)
            N = spec.system.n_agents
            pk = trace[k].reshape(N, -1)[:, list(spec.position_dims)]
            pk1 = trace[k + 1].reshape(N, -1)[:, list(spec.position_dims)]
            a = (pk[i] - pk[j])[None]
            dist = float(geometry2d.segment_origin_distance(a, (pk1[i] - pk1[j])[None] - a)[0])
            if dist < best:
                best, best_trace = dist, trace
        if best <= spec.d_min and best_trace is not None:
            return CheckResult.unsafe(
                Counterexample(k, f"separation_between_samples({i},{j})", best - spec.d_min, best_trace[k]),
                f"agents {i} and {j} can come within {best:.6g} <= d_min between steps {k} and {k + 1} "
                "(replayed from an initial state and disturbances in the sets)",
            )
        return CheckResult.unknown(
            f"separation of agents {i} and {j} between steps {k} and {k + 1} not proved (lower bound "
            f"{bound:.6g}); the replayed closest points pass at {best:.6g}"
        )

    def _speed_failure(self, seq: BlockReachSequence, x: FloatArray, U: FloatArray, vmax: FloatArray) -> CheckResult:
        spec = self.spec
        k, i = (int(v) for v in np.argwhere(~(vmax <= spec.v_max))[0])
        Z = seq.agent(k, i, spec.velocity_dims)
        V = Z.vertices()
        far = V[int(np.argmax(np.hypot(V[:, 0], V[:, 1])))]
        alpha = np.sign(far @ Z.generators)  # columns: initial, disturbance blocks j < k, rounding
        p0, q = seq.gens0.shape[3], seq.plan.n_w
        aw = np.zeros((seq.horizon, q))
        aw[:k] = alpha[p0 : p0 + k * q].reshape(k, q)
        x_true, w_seq = self._witness(seq, x, {i: (alpha[:p0], aw)})
        trace = self._replay(x_true, U, w_seq, k)
        v = trace[k].reshape(spec.system.n_agents, -1)[i, list(spec.velocity_dims)]
        speed = float(np.hypot(v[0], v[1]))
        if speed > spec.v_max:
            return CheckResult.unsafe(
                Counterexample(k, f"speed[{i}]", spec.v_max - speed, trace[k]),
                f"agent {i} can reach speed {speed:.6g} > v_max at step {k} (replayed)",
            )
        return CheckResult.unknown(
            f"speed bound of agent {i} at step {k} not proved (upper bound {vmax[k, i]:.6g}); "
            f"replayed farthest vertex has speed {speed:.6g}"
        )

    def _witness(
        self, seq: BlockReachSequence, x: FloatArray, coefficients: dict[int, tuple[FloatArray, FloatArray]]
    ) -> tuple[FloatArray, FloatArray]:
        """Map generator coefficients to a concrete initial state and disturbances.

        ``coefficients[i] = (a0, aw)``: agent i's initial-generator coefficients
        ``(p0,)`` and disturbance coefficients ``(K, q)`` (row j for the disturbance
        of step j). Other agents sit at their centres. Returns the full initial state
        and the disturbance sequence ``(K, N s)``.
        """
        spec = self.spec
        N, s = spec.system.n_agents, spec.system.agent_states
        K = seq.horizon
        G0 = seq.plan.initial_generators
        X0 = x.reshape(N, s) + seq.plan.initial_offset
        Wd = np.zeros((K, N, s))
        if spec.disturbance is not None:
            Wd[:] = spec.disturbance.center
        for agent, (a0, aw) in coefficients.items():
            X0[agent] = X0[agent] + G0[0 if G0.shape[0] == 1 else agent] @ a0
            if spec.disturbance is not None and aw.size:
                Wd[:, agent] = spec.disturbance.center + aw @ spec.disturbance.generators.T
        return X0.reshape(-1), Wd.reshape(K, N * s)

    def _replay(self, x0: FloatArray, U: FloatArray, Wd: FloatArray, upto: int) -> list[FloatArray]:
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
        if not np.logical_and.reduce(np.isfinite(states[-1])):
            raise InvalidArgument("replay: the state overflowed to inf or NaN")
        return states


#: The terminal search's grid of 256 unit directions (read-only, built once).
_TERMINAL_GRID = np.stack(
    [np.cos(np.linspace(-np.pi, np.pi, 256, endpoint=False)), np.sin(np.linspace(-np.pi, np.pi, 256, endpoint=False))],
    axis=1,
)
_TERMINAL_GRID.flags.writeable = False
_TERMINAL_GRID_ABS = np.abs(_TERMINAL_GRID)
_TERMINAL_GRID_ABS.flags.writeable = False


# ---------------------------------------------------------------------- robot scene
def robot_scene(
    case: str = "A", n_agents: int = 7, horizon: int = 12, radius: float = 4.0
) -> tuple[ReachabilityChecker, FloatArray, CommandSequence]:
    """Return the paper's uncertain robot scene: a checker, a measured state, a proposal.

    Agents evenly spaced on a circle of ``radius`` (default 4: the paper's 7 agents
    after they have converged part-way to the centre), moving inward at 1 m/s; the
    proposal brakes and turns every agent radially outward at 0.8 m/s^2 for
    ``horizon - 1`` steps, then holds zero acceleration (so the agents diverge
    forever). Double integrator, dt = 0.3, d_min = 1.7, v_max = 2, a_max = 1.5
    (paper section 3.1). With 7 agents, radius 3.338 is a close call that is still
    SAFE and 3.337 is UNSAFE (a replayed counterexample).

    This is a synthetic proposal in the paper's setting (not the MPC's output), for
    examples, tests and the benchmark.

    Case "A": position and velocity each uncertain in an L2 disc of radius 0.1,
    bounded by an outer 16-gon (8 + 8 generators per agent, 112 in all).
    Case "B": a tiny initial box (1e-6) and a per-step disturbance in
    [-0.02, 0.02] on each of the 4 components of each agent (28 new generators a
    step), with the disturbance assumed to stop after the horizon.
    """
    system = BlockLinearSystem.double_integrator(0.3, n_agents)
    if case == "A":
        disc = _outer_16gon(0.1)
        initial = disc.cartesian_product(disc)
        disturbance: Box | None = None
    elif case == "B":
        initial = Box(-1e-6 * np.ones(4), 1e-6 * np.ones(4)).to_zonotope()
        disturbance = Box(-0.02 * np.ones(4), 0.02 * np.ones(4))
    else:
        raise InvalidArgument(f"case: expected 'A' or 'B', got {case!r}")
    checker = ReachabilityChecker(
        system, initial, disturbance, d_min=1.7, v_max=2.0, a_max=1.5,
        persistent_disturbance=False,
    )
    ang = 2.0 * np.pi * np.arange(n_agents) / n_agents
    radial = np.stack([np.cos(ang), np.sin(ang)], axis=1)
    X = np.hstack([float(radius) * radial, -1.0 * radial])
    U = np.zeros((horizon, n_agents, 2))
    U[: horizon - 1] = 0.8 * radial
    return checker, X.reshape(-1), CommandSequence(U.reshape(horizon, -1))


#: Scene kinds of :func:`grid_scene`.
GRID_KINDS = ("safe", "unsafe", "unknown")


def grid_scene(
    n_agents: int, horizon: int = 12, kind: str = "safe", *, spacing: float = 3.0, spread: float = 0.1
) -> tuple[ReachabilityChecker, FloatArray, CommandSequence]:
    """Return a scalable uncertain robot scene: a checker, a measured state, a proposal.

    The agents stand on a square grid (``ceil(sqrt(N))`` columns, ``spacing`` apart,
    centred at the origin) and move outward with velocity ``spread * p`` (a uniform
    expansion, so every pair diverges); the proposal is zero acceleration for
    ``horizon`` steps. Uncertainty as in :func:`robot_scene` case "A" (sensor
    error 0.1 in position and velocity, outer 16-gons); d_min = 1.7, v_max = 2,
    a_max = 1.5, dt = 0.3. Neighbours separate at 0.3 m/s, faster than their
    relative uncertainty grows (0.2 m/s), so the scene is SAFE for 7 to 56 agents
    and 12 or 48 steps.

    ``kind``:

    * ``"safe"``: as above;
    * ``"unsafe"``: agent 1 closes on agent 0 at 0.4 m/s (relative): some
      executions come within ``d_min`` at step 6 or 7 (a replayed counterexample);
    * ``"unknown"``: agents 0 and 1 separate at only 0.15 m/s: separated over the
      horizon, but no divergence direction exists over the final set (the
      velocity difference set contains directions that converge), so the terminal
      claim fails.

    A synthetic proposal for the benchmark and the tests (not an MPC's output).
    """
    if isinstance(n_agents, bool) or not isinstance(n_agents, (int, np.integer)) or n_agents < 2:
        raise InvalidArgument(f"grid_scene: n_agents must be an int >= 2, got {n_agents!r}")
    if isinstance(horizon, bool) or not isinstance(horizon, (int, np.integer)) or horizon < 1:
        raise InvalidArgument(f"grid_scene: horizon must be an int >= 1, got {horizon!r}")
    if kind not in GRID_KINDS:
        raise InvalidArgument(f"grid_scene: kind must be one of {GRID_KINDS}, got {kind!r}")
    N = int(n_agents)
    checker, _, _ = robot_scene("A", N, 1)
    cols = int(np.ceil(np.sqrt(N)))
    idx = np.arange(N)
    P = spacing * np.stack([idx % cols, idx // cols], axis=1).astype(np.float64)
    P -= P.mean(axis=0)
    V = spread * P
    if kind != "safe":
        rel = {"unsafe": -0.4, "unknown": 0.15}[kind]
        e = (P[1] - P[0]) / np.hypot(*(P[1] - P[0]))
        V[1] = V[0] + rel * e
    X = np.hstack([P, V])
    return checker, X.reshape(-1), CommandSequence(np.zeros((int(horizon), 2 * N)))


def _outer_16gon(radius: float) -> Zonotope:
    """Zonotope of the outer 16-gon of an L2 disc of ``radius`` centred at 0 (8 generators)."""
    from reach.sets import Polygon

    return Polygon.outer_regular([0.0, 0.0], radius, 16).to_zonotope()


# ---------------------------------------------------------------------- CLI
def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the ``reach-check`` subcommand's arguments."""
    parser.add_argument("--case", choices=["A", "B"], default="A", help="uncertainty case of the robot scene")
    parser.add_argument("--agents", type=int, default=7, help="number of agents (default 7)")


def run(args: argparse.Namespace) -> int:
    """Check the robot scene's proposal under uncertainty and re-check it in the kernel."""
    from bbverify.kernel import check_proposal

    checker, x, proposal = robot_scene(args.case, args.agents)
    result = checker.check(x, proposal)
    print(f"checker: {result.verdict.name} ({result.reason}); min margin {result.min_margin:.6g}")
    if result.certificate is None:
        return 1
    again = check_proposal(result.certificate, checker.problem, x, proposal.commands)
    print(f"kernel:  {again.verdict.name} ({again.reason})")
    return 0 if again.is_safe else 1

