"""Discrete-time linear reachability ``x+ = A x + B u + w`` with zonotopes.

Two entry points, one semantics:

* :func:`reach_sequence` for a general (dense) linear system: a tuple of zonotopes
  ``X_0 .. X_K``.
* :class:`BlockReachPlan` / :func:`block_reach` for a product of ``N`` identical,
  independent agents ``x_i+ = A x_i + B u_i + w_i`` (the robot scene): the
  ``N s``-dimensional problem is never formed; generators stay in per-agent blocks
  and all steps are propagated in a handful of vectorised products.

Semantics (both): ``X_0 = c_0 + Z_0`` and ``X_{k+1} = A X_k ⊕ {B u_k} ⊕ W``, where the
known commands ``u_k`` are folded into the centre (never into generators) and ``W`` is
the per-step disturbance set (a zonotope or box, or none). ``X_k`` is the exact set of
states reachable at step k over all initial states in ``X_0`` and all disturbance
sequences in ``W^k``.

Floating point: the centres and generators are computed in floats; each step carries
an error radius ``e_k`` (a box) with a proof-level bound, so that the returned sets
(``Zonotope(c_k, [G_k, diag(e_k)])``) and every query on a :class:`BlockReachSequence`
contain the exact reach set. The bound (Higham-style, see :mod:`reach._tolerance`):
with ``P_k`` the computed ``A^k``, ``|P_k - A^k| <= E_k`` where ``E_0 = 0`` and
``E_k = |A| E_{k-1} + gamma_s |A| |P_{k-1}|``; every product ``fl(P x)`` then differs
from ``A^k x`` by at most ``(gamma_N |P| + E) |x|`` entrywise, and the per-step error
radius is the sum of these bounds over the centre, the generators, the commands and
the disturbance, inflated by 3 (second-order terms) and rounded up.

Pairwise queries at scale (:meth:`BlockReachSequence.prune_pairs`): outward-rounded
position boxes per agent and step, a sort-and-sweep on their lower x bounds, and the
tiers only for the (step, pair) entries whose boxes do not prove the separation
(:meth:`BlockReachSequence.separation_bounds_at`, :meth:`~BlockReachSequence.segment_bounds_at`,
entry by entry the numbers of the full-grid methods).
"""

from __future__ import annotations

import functools
import math
import threading
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from bbverify.errors import DimensionMismatch, InvalidArgument
from reach import _tolerance as tol
from reach import geometry2d
from reach._validate import as_matrix, frozen
from reach.sets.box import Box
from reach.sets.zonotope import Zonotope

__all__ = [
    "BlockLinearSystem",
    "BlockReachPlan",
    "BlockReachSequence",
    "PRUNE_SLACK",
    "PairCandidates",
    "block_reach",
    "direction_distance_bound",
    "reach_sequence",
]

FloatArray = NDArray[np.float64]


def _as_zonotope(S: Zonotope | Box | None, dim: int, where: str, name: str) -> Zonotope | None:
    if S is None:
        return None
    if isinstance(S, Box):
        S = S.to_zonotope()
    if not isinstance(S, Zonotope):
        raise InvalidArgument(f"{where}: {name} must be a Zonotope, Box or None, got {type(S).__name__}")
    if S.dim != dim:
        raise DimensionMismatch(f"{where}: {name} has dim {S.dim} but the system has {dim} states")
    return S


def _powers(A: FloatArray, K: int) -> tuple[FloatArray, FloatArray]:
    """Computed powers ``P_k`` of ``A`` (k = 0..K) and entrywise bounds of ``|P_k - A^k|``."""
    s = A.shape[0]
    P = np.empty((K + 1, s, s))
    E = np.zeros((K + 1, s, s))
    P[0] = np.eye(s)
    absA = np.abs(A)
    g = tol.gamma(s)
    for k in range(1, K + 1):
        P[k] = A @ P[k - 1]
        E[k] = tol.round_up(absA @ E[k - 1] + g * (absA @ np.abs(P[k - 1])), 2 * s + 2)
    return P, E


# ---------------------------------------------------------------------- dense systems
def reach_sequence(
    A: ArrayLike,
    B: ArrayLike,
    X0: Zonotope | Box,
    commands: ArrayLike,
    W: Zonotope | Box | None = None,
) -> tuple[Zonotope, ...]:
    """Return the reach sets ``X_0 .. X_K`` of ``x+ = A x + B u + w`` (sound in floats).

    Parameters
    ----------
    A : array_like, shape (n, n)
    B : array_like, shape (n, m)
    X0 : Zonotope or Box, dim n
        The initial set.
    commands : array_like, shape (K, m)
        Known commands, folded into the centres.
    W : Zonotope, Box or None
        Per-step disturbance set (dim n); ``None`` for none.

    Returns
    -------
    tuple of Zonotope
        ``K + 1`` zonotopes; ``X_k`` has the generators of ``A^k X_0``, one block per
        past disturbance, and ``n`` diagonal columns for the rounding radius.

    Notes
    -----
    Exact in real arithmetic; in floats each returned set contains the exact reach
    set (module docstring). Soundness: result ⊇ exact reach set at every step.
    """
    A_ = as_matrix(A, "reach_sequence", "A")
    n = A_.shape[0]
    if A_.shape != (n, n):
        raise DimensionMismatch(f"reach_sequence: A must be square, got shape {A_.shape}")
    B_ = as_matrix(B, "reach_sequence", "B", rows=n)
    U = as_matrix(commands, "reach_sequence", "commands", cols=B_.shape[1], allow_empty_rows=True)
    Z0 = _as_zonotope(X0, n, "reach_sequence", "X0")
    if Z0 is None:
        raise InvalidArgument("reach_sequence: X0 must be a Zonotope or Box, got None")
    Wz = _as_zonotope(W, n, "reach_sequence", "W")
    absA, absB = np.abs(A_), np.abs(B_)
    c, G = Z0.center.copy(), Z0.generators.copy()
    e = np.zeros(n)
    out = [Zonotope._trusted(c, np.hstack([G, np.diag(e)]))]
    for k in range(U.shape[0]):
        mag = absA @ (np.abs(c) + np.abs(G).sum(axis=1)) + absB @ np.abs(U[k])
        c = A_ @ c + B_ @ U[k]
        G = A_ @ G
        if Wz is not None:
            mag = mag + np.abs(Wz.center)
            c = c + Wz.center
            G = np.hstack([G, Wz.generators])
        nt = n + B_.shape[1] + 2
        e = tol.round_up(absA @ e + 3.0 * tol.gamma(nt) * mag, n + nt)
        out.append(Zonotope._trusted(c, np.hstack([G, np.diag(e)])))
    return tuple(out)


# ---------------------------------------------------------------------- block systems
@dataclass(frozen=True, eq=False)
class BlockLinearSystem:
    """``N`` identical independent agents ``x_i+ = A x_i + B u_i + w_i``.

    Parameters
    ----------
    A : array_like, shape (s, s)
        Per-agent state matrix.
    B : array_like, shape (s, m)
        Per-agent input matrix.
    n_agents : int
        ``N >= 1``.

    Notes
    -----
    The full state is ``x = [x_1, ..., x_N]`` (agent-major, ``N s`` entries) and the
    full command ``u = [u_1, ..., u_N]`` (``N m`` entries).
    """

    A: FloatArray = field(repr=False)
    B: FloatArray = field(repr=False)
    n_agents: int = 1

    def __post_init__(self) -> None:
        A = as_matrix(self.A, "BlockLinearSystem", "A")
        if A.shape[0] != A.shape[1]:
            raise DimensionMismatch(f"BlockLinearSystem: A must be square, got shape {A.shape}")
        B = as_matrix(self.B, "BlockLinearSystem", "B", rows=A.shape[0])
        if isinstance(self.n_agents, bool) or not isinstance(self.n_agents, (int, np.integer)) or self.n_agents < 1:
            raise InvalidArgument(f"BlockLinearSystem: n_agents must be an int >= 1, got {self.n_agents!r}")
        object.__setattr__(self, "A", A)
        object.__setattr__(self, "B", B)
        object.__setattr__(self, "n_agents", int(self.n_agents))

    @classmethod
    def double_integrator(cls, dt: float, n_agents: int) -> BlockLinearSystem:
        """Return ``N`` planar double integrators ``p+ = p + dt v``, ``v+ = v + dt a``.

        Agent state ``[px, py, vx, vy]``, command ``[ax, ay]``:
        ``A = [[ia, dt ia], [0, ia]]``, ``B = [[0], [dt ia]]``.
        """
        h = float(dt)
        if not np.isfinite(h) or h <= 0.0:
            raise InvalidArgument(f"BlockLinearSystem.double_integrator: dt must be finite and > 0, got {dt!r}")
        I2 = np.eye(2)
        A = np.block([[I2, h * I2], [np.zeros((2, 2)), I2]])
        B = np.vstack([np.zeros((2, 2)), h * I2])
        return cls(A, B, n_agents)

    @property
    def agent_states(self) -> int:
        """s, states per agent."""
        return int(self.A.shape[0])

    @property
    def agent_inputs(self) -> int:
        """m, commands per agent."""
        return int(self.B.shape[1])

    @property
    def state_dim(self) -> int:
        """``N s``."""
        return self.n_agents * self.agent_states

    @property
    def command_dim(self) -> int:
        """``N m``."""
        return self.n_agents * self.agent_inputs

    def dense(self) -> tuple[FloatArray, FloatArray]:
        """Return the block-diagonal ``(A_full, B_full)`` (for tests and replay only)."""
        eye = np.eye(self.n_agents)
        A: FloatArray = np.asarray(np.kron(eye, self.A), dtype=np.float64)
        B: FloatArray = np.asarray(np.kron(eye, self.B), dtype=np.float64)
        return A, B


class BlockReachPlan:
    """Precomputed reachability of a :class:`BlockLinearSystem` over a fixed horizon.

    Everything that depends only on the plant, the horizon, the shape of the initial
    uncertainty and the disturbance set is computed once here: the powers of ``A``
    with their rounding bounds, the propagated initial and disturbance generators,
    and their norms. :meth:`propagate` then only moves the centres (the measured
    state and the known commands) and costs a few small products per call.

    Parameters
    ----------
    system : BlockLinearSystem
    horizon : int
        K >= 0, the number of steps.
    initial : Zonotope, Box or array_like
        The initial uncertainty of each agent around its measured state: a set of
        dim s (its centre is a fixed offset), or a generator matrix ``(s, p)``
        (shared shape), or ``(N, s, p)`` (one per agent). Each agent's uncertainty is
        independent of the others'.
    disturbance : Zonotope, Box or None
        Per-agent, per-step disturbance ``W`` (dim s; independent across agents and
        steps).

    Raises
    ------
    InvalidArgument, DimensionMismatch
        Bad types, shapes, an empty generator matrix, or non-finite entries.
    """

    def __init__(
        self,
        system: BlockLinearSystem,
        horizon: int,
        initial: Zonotope | Box | ArrayLike,
        disturbance: Zonotope | Box | None = None,
    ) -> None:
        if not isinstance(system, BlockLinearSystem):
            raise InvalidArgument(f"BlockReachPlan: system must be a BlockLinearSystem, got {type(system).__name__}")
        if isinstance(horizon, bool) or not isinstance(horizon, (int, np.integer)) or horizon < 0:
            raise InvalidArgument(f"BlockReachPlan: horizon must be an int >= 0, got {horizon!r}")
        N, s, m, K = system.n_agents, system.agent_states, system.agent_inputs, int(horizon)
        offset, G0 = self._initial(initial, N, s)
        Wz = _as_zonotope(disturbance, s, "BlockReachPlan", "disturbance")
        self.system = system
        self.horizon = K
        self.disturbance = Wz
        self.initial_offset = offset
        self.initial_generators = G0
        P, Perr = _powers(system.A, K)
        # H[k, j] = P[k-1-j] for j < k: the transfer of an input at step j to step k.
        H = np.zeros((K + 1, K, s, s))
        Herr = np.zeros((K + 1, K, s, s))
        for k in range(1, K + 1):
            for j in range(k):
                H[k, j] = P[k - 1 - j]
                Herr[k, j] = Perr[k - 1 - j]
        n_terms = (K + 1) * (s + m) + 8  # >= the longest dot product below
        g = 3.0 * tol.gamma(n_terms)
        # Error coefficients are inflated once here, so that the per-call error radius
        # (a sum of three non-negative products) needs no further rounding up.
        up = 1.0 + 2.0 * tol.gamma(n_terms + 8)
        # Commands enter through H B, stored with column index (j, c) so that the
        # centres cost one matmul; the disturbance centre through H 1 c_W.
        HB = H @ system.B
        HBflat = HB.transpose(0, 2, 1, 3).reshape(K + 1, s, K * m)
        # All centres in one product: c_{k,i} = [P_k | HB_k] [c0_i; u_i] + H_k 1 c_W.
        self._M = frozen(np.ascontiguousarray(np.concatenate([P, HBflat], axis=2).reshape((K + 1) * s, s + K * m)))
        # Row sums bounding |c_k| from max|c0| and max|u| (for the rounding margin).
        P_row = np.abs(P).sum(axis=2).max(axis=1)
        HB_row = np.abs(HBflat).sum(axis=2).max(axis=1)
        PE = g * (np.abs(P) + Perr) + Perr
        HE = g * (np.abs(H) + Herr) + Herr
        PE_row = up * PE.sum(axis=2)
        HE_row = up * HE.sum(axis=(1, 3))
        b_row = float(np.abs(system.B).sum(axis=1).max())
        # Initial generators: A^k G0, exact up to (gamma |P| + Perr) |G0|.
        N0, p0 = G0.shape[0], G0.shape[2]
        gens = (P @ G0.transpose(1, 0, 2).reshape(s, N0 * p0)).reshape(K + 1, s, N0, p0)
        self.gens0 = frozen(np.ascontiguousarray(gens.transpose(0, 2, 1, 3)))
        err_fixed = up * (PE @ np.abs(G0).sum(axis=2).max(axis=0)) + tol.TINY  # (K+1, s)
        if Wz is None:
            self.n_w = 0
            self._Hcw = frozen(np.zeros((K + 1, s, 1)))
            Hcw_max = np.zeros(K + 1)
            cw_max = 0.0
            self.gens_w = frozen(np.zeros((K + 1, s, 0)))
        else:
            q = Wz.n_generators
            self.n_w = q
            self._Hcw = frozen(H.sum(axis=1) @ Wz.center[:, None])
            Hcw_max = tol.round_up(np.abs(self._Hcw).max(axis=(1, 2)), K * s)
            cw_max = float(np.abs(Wz.center).max())
            self.gens_w = frozen(np.einsum("kjab,bq->kajq", H, Wz.generators).reshape(K + 1, s, K * q))
            err_fixed = err_fixed + up * np.einsum("kjab,b->ka", HE, np.abs(Wz.generators).sum(axis=1))
        # Per-step generator data shared by every propagation.
        self.abs_rowsum = frozen(np.abs(self.gens0).sum(axis=3) + np.abs(self.gens_w).sum(axis=2)[:, None, :])
        self.gen_magnitude = frozen(self.abs_rowsum.sum(axis=2).max(axis=1))  # (K+1,)
        self.n_generators = p0 + self.gens_w.shape[2]
        # The per-step query margin is linear in max|c0| and max|u| (see _propagate):
        # margin_k = mA_k max|c0| + mB_k max|u| + mC_k, coefficients inflated by 8 ulps
        # for the three roundings of that evaluation.
        gam = 4.0 * tol.gamma(2 * self.n_generators + 20) * (1.0 + 8.0 * tol.UNIT_ROUNDOFF)
        sc = max(s, 2)
        mA = gam * (sc * P_row + 2.0 * PE_row.sum(axis=1))
        mB = gam * (sc * HB_row + 2.0 * HE_row.sum(axis=1) * b_row)
        mC = (
            gam * (sc * Hcw_max + 2.0 * self.gen_magnitude
                   + 2.0 * (HE_row.sum(axis=1) * cw_max + err_fixed.sum(axis=1)))
            + tol.TINY
        )
        # err, margin and the per-step err maximum of a propagation are linear in
        # (max|c0|, max|u|, 1): a (3, (K+1)(s+2)) coefficient matrix evaluates all three
        # with one product (rows 0-1) and one sum (row 2). The products precomputed
        # here are rounded up; the runtime 3-term sums of non-negative terms are covered
        # by the inflation ``up`` (err) and the 8 ulps of ``gam`` (margin) already in the
        # coefficients.
        # The last K+1 columns bound max_a err_{k,a} (each coefficient row's maximum).
        rows = [
            (PE_row, mA),
            (tol.round_up(HE_row * b_row, 2), mB),
            (tol.round_up(HE_row * cw_max + err_fixed, 2), mC),
        ]
        coef = np.vstack([np.concatenate([e.ravel(), mg, e.max(axis=1)]) for e, mg in rows])
        # Split for the runtime evaluation (max|c0|, max|u|) @ coef[:2] + coef[2].
        self._bound_coef = frozen(coef[:2].copy())
        self._bound_const = frozen(coef[2].copy())
        # Column groups of Z = [c0 | u] whose maxima are max|c0| and max|u|.
        self._group_starts: NDArray[np.intp] = np.array([0, s] if K else [0], dtype=np.intp)
        self._group_starts.flags.writeable = False
        self._shape = (N, s, m, K)
        self._has_offset = bool(np.any(offset))
        self._has_cw = bool(np.any(self._Hcw))
        # Shared generator shape: initial and disturbance columns side by side.
        self.gens_cat = frozen(np.concatenate([self.gens0[:, 0], self.gens_w], axis=2)) if N0 == 1 else None
        self._radius_cache: dict[tuple[int, ...], FloatArray] = {}
        self._pair_cache: dict[tuple[bytes, bytes], FloatArray] = {}
        self._last_pairs: tuple[NDArray[np.intp], NDArray[np.intp], FloatArray] | None = None
        self._group_cache: dict[tuple[int, tuple[tuple[int, ...], ...]], FloatArray] = {}
        # Per-thread scratch memory of min_projection_at (see scratch()).
        self._scratch = threading.local()

    @staticmethod
    def _initial(initial: Zonotope | Box | ArrayLike, N: int, s: int) -> tuple[FloatArray, FloatArray]:
        where = "BlockReachPlan"
        if isinstance(initial, Box):
            initial = initial.to_zonotope()
        if isinstance(initial, Zonotope):
            if initial.dim != s:
                raise DimensionMismatch(f"{where}: initial has dim {initial.dim} but each agent has {s} states")
            return initial.center, frozen(initial.generators[None].copy())
        G = np.array(initial, dtype=np.float64)
        if G.ndim == 2:
            G = G[None]
        if G.ndim != 3 or G.shape[0] not in (1, N) or G.shape[1] != s:
            raise DimensionMismatch(
                f"{where}: initial generators must have shape ({s}, p) or ({N}, {s}, p), got {np.shape(initial)}"
            )
        if G.shape[2] == 0:
            raise InvalidArgument(
                f"{where}: initial generators must have at least one column, got shape {np.shape(initial)}"
            )
        if not np.isfinite(G).all():
            raise InvalidArgument(f"{where}: initial generators must be finite, got NaN or inf")
        return frozen(np.zeros(s)), frozen(G)

    def radius(self, dims: tuple[int, ...]) -> FloatArray:
        """Return an upper bound of ``max |z|_2`` over each centred projected generator set, cached.

        Shape ``(K+1, N0)``, per step (and agent if not shared). With the rounding
        radius, it bounds how far any point of an agent's projected reach set lies
        from its centre.

        Two sound bounds, the smaller wins: the sum of the generators' Euclidean
        lengths (any dimension), and, for two coordinates, the largest vertex norm
        of the centred 2-D zonotope (exact in real arithmetic: a convex function
        peaks at a vertex) plus the rounding slack of the vertex sums. For the
        outer 16-gon of a disc the vertex bound is about 3 times smaller. Both are
        rounded up. Independent of the commands and the measured state, so it is
        computed once per plan.
        """
        out = self._radius_cache.get(dims)
        if out is None:
            key = tuple(int(d) for d in dims)
            d = list(key)
            G0 = self.gens0[:, :, d, :]
            Gw = self.gens_w[:, d, :]
            # hypot.reduce: Euclidean lengths without underflow or overflow.
            r = np.hypot.reduce(G0, axis=2).sum(axis=2) + np.hypot.reduce(Gw, axis=1).sum(axis=1)[:, None]
            out = tol.round_up(r, self.n_generators + 4)
            if len(d) == 2:
                out = np.minimum(out, self._vertex_radius(G0, Gw))
            out = frozen(out)
            self._radius_cache[key] = out
            self._radius_cache[tuple(dims)] = out
        return out

    def _vertex_radius(self, G0: FloatArray, Gw: FloatArray) -> FloatArray:
        """Upper bound of the largest vertex norm of each centred 2-D zonotope, (K+1, N0).

        ``G0`` is (K+1, N0, 2, p0), ``Gw`` (K+1, 2, K q). Each computed vertex
        coordinate is a sum of at most ``2 m + 2`` terms of magnitude at most
        ``3 sum_j |g_j|`` (the lowest vertex and twice a partial sum), so it is off by
        at most ``3 gamma_(2m+2) sum_j |g_j|`` per coordinate; that slack (as a 2-D
        norm) is added before rounding up.
        """
        K1, N0 = G0.shape[:2]
        G = np.concatenate([G0, np.broadcast_to(Gw[:, None], (K1, N0, *Gw.shape[1:]))], axis=3)
        G = G.reshape(K1 * N0, 2, -1)
        m = G.shape[2]
        V = geometry2d.zonotope_vertices(np.zeros((K1 * N0, 2)), G)
        vmax = np.hypot(V[..., 0], V[..., 1]).max(axis=1)
        a = np.abs(G).sum(axis=2)  # (B, 2)
        slack = 3.0 * tol.gamma(2 * m + 2) * np.hypot(a[:, 0], a[:, 1])
        return tol.round_up(vmax + slack, 4).reshape(K1, N0)

    def propagate(self, center0: ArrayLike, commands: ArrayLike) -> BlockReachSequence:
        """Return the reach sequence from the measured state ``center0`` under ``commands``.

        Parameters
        ----------
        center0 : array_like, shape (N s,) or (N, s)
            The measured state; agent i's initial set is
            ``center0_i + initial`` (offset and generators of the plan).
        commands : array_like, shape (K, N m)
            Known commands, folded into the centres.

        Returns
        -------
        BlockReachSequence

        Raises
        ------
        DimensionMismatch, InvalidArgument
            Wrong shapes or non-finite entries.

        Notes
        -----
        Soundness: every query of the result contains the exact reach set.
        """
        sysm = self.system
        N, s, m, K = sysm.n_agents, sysm.agent_states, sysm.agent_inputs, self.horizon
        c0 = np.asarray(center0, dtype=np.float64)
        if c0.shape == (N * s,):
            c0 = c0.reshape(N, s)
        if c0.shape != (N, s):
            raise DimensionMismatch(
                f"BlockReachPlan.propagate: center0 must have shape ({N * s},) or ({N}, {s}), got {c0.shape}"
            )
        U = np.asarray(commands, dtype=np.float64)
        if U.shape != (K, N * m):
            raise DimensionMismatch(f"BlockReachPlan.propagate: commands must have shape ({K}, {N * m}), got {U.shape}")
        if not (np.isfinite(c0).all() and np.isfinite(U).all()):
            raise InvalidArgument("BlockReachPlan.propagate: center0 and commands must be finite, got NaN or inf")
        return self._propagate(c0, U)

    def _propagate(self, c0: FloatArray, U: FloatArray) -> BlockReachSequence:
        N, s, m, K = self._shape
        if self._has_offset:
            c0 = c0 + self.initial_offset
        # c_k = P_k c0 + sum_j H_kj (B u_j + c_W): commands folded into the centre,
        # every step and agent in one product.
        Z = np.concatenate([c0, U.reshape(K, N, m).transpose(1, 0, 2).reshape(N, K * m)], axis=1)
        centers_t = (self._M @ Z.T).reshape(K + 1, s, N)
        if self._has_cw:
            centers_t += self._Hcw
        # Rounding radius (module docstring), every |x| entry bounded by the largest:
        # err_k = PE_k max|c0| + HE_k (|B| max|u| + max|c_W|) + err_fixed_k.
        # One rounding margin per step for every query that sums a centre (or a pair
        # difference of centres), the generators and the error radius, with |c_k|
        # bounded through the row sums of the propagation matrices:
        # 4 gamma mag with mag = max(s, 2) |c_k| + 2 sum|g| + 2 sum err (linear in mc
        # and mu): at least twice the magnitude of any such sum with |w|_1 <= 2.
        # Both come from one product with the plan's coefficient matrix.
        mags = np.maximum.reduceat(np.abs(Z).max(axis=0), self._group_starts)  # [max|c0|, max|u|]
        bounds = frozen(mags @ self._bound_coef[: mags.shape[0]] + self._bound_const)
        # err, margin and err_max are read-only views of ``bounds``.
        n_err = (K + 1) * s
        return BlockReachSequence(
            centers_t=frozen(centers_t), err=bounds[:n_err].reshape(K + 1, s),
            margin=bounds[n_err : n_err + K + 1], plan=self, err_max=bounds[n_err + K + 1 :],
        )

    def grouped_generators(self, k: int, dims_list: tuple[tuple[int, ...], ...]) -> FloatArray:
        """Shared generators of step k for coordinate groups side by side, (dd, R ng); cached."""
        key = (k, dims_list)
        out = self._group_cache.get(key)
        if out is None:
            if self.gens_cat is None:
                raise InvalidArgument("grouped_generators: needs a shared generator shape")
            out = frozen(np.concatenate([self.gens_cat[k][list(d)] for d in dims_list], axis=1))
            self._group_cache[key] = out
        return out

    def __getstate__(self) -> dict[str, Any]:
        """Pickle and deepcopy state: everything but the per-thread scratch memory."""
        state = self.__dict__.copy()
        del state["_scratch"]
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        self._scratch = threading.local()

    def scratch(self, rows: int, cols: int) -> FloatArray:
        """A C-contiguous (rows, cols) float buffer private to the calling thread,
        reused from call to call (its contents are garbage on entry).

        For the large temporary of :meth:`BlockReachSequence.min_projection_at`
        (generators x pairs): a fresh array of that size is mapped afresh by the
        allocator on every call (the heap top is trimmed between checks), about one
        page fault per 4 KiB, which cost more than the arithmetic. The buffer only
        holds a product until its sums are taken; nothing read from it outlives the
        call, and each thread has its own, so results never depend on it.
        """
        n = rows * cols
        buf: FloatArray | None = getattr(self._scratch, "buf", None)
        if buf is None or buf.shape[0] < n:
            buf = np.empty(n)
            self._scratch.buf = buf
        out: FloatArray = buf[:n].reshape(rows, cols)
        return out

    def pair_matrix(self, ia: NDArray[np.intp], ja: NDArray[np.intp]) -> FloatArray:
        """Return the (P, N) incidence matrix with ``+1`` at ``ia[p]`` and ``-1`` at ``ja[p]``.

        ``D @ X`` computes the pair differences ``X_i - X_j`` exactly as a subtraction
        would (the other terms are exact zeros). Cached per pair list.
        """
        last = self._last_pairs
        if last is not None and last[0] is ia and last[1] is ja:
            return last[2]  # the same (read-only) pair arrays as last time
        key = (np.asarray(ia).tobytes(), np.asarray(ja).tobytes())
        D = self._pair_cache.get(key)
        if D is None:
            P = len(ia)
            D = np.zeros((P, self.system.n_agents))
            D[np.arange(P), ia] = 1.0
            D[np.arange(P), ja] = -1.0
            D = frozen(D)
            self._pair_cache[key] = D
        if not (np.asarray(ia).flags.writeable or np.asarray(ja).flags.writeable):
            self._last_pairs = (ia, ja, D)
        return D


@dataclass(frozen=True, eq=False)
class BlockReachSequence:
    """Reach sets of a block system for steps ``0..K``, per agent (frozen).

    Attributes
    ----------
    centers_t : ndarray, shape (K+1, s, N)
        Centres ``c_{k,i}`` (commands folded in), coordinate-major; :attr:`centers`
        is the (K+1, N, s) view.
    err : ndarray, shape (K+1, s)
        Rounding radius, shared by all agents: the exact reach set of agent i at step
        k is contained in ``Z(c_{k,i}, [gens0, gens_w]) ⊕ Box(±err_k)``.
    margin : ndarray, shape (K+1,)
        Rounding margin of any query at step k that sums a centre (or a pair
        difference of centres), the generators and ``err`` with weights ``|w|_1 <= 2``
        (unit directions): ``4 gamma_(2p+20) (max(s, 2) |c|_max + 2 sum |g| + 2 sum
        err)``, see :mod:`reach._tolerance`.
    err_max : ndarray, shape (K+1,)
        An upper bound of ``max(err[k])`` per step.
    plan : BlockReachPlan
        The plan holding the generators: ``gens0`` of shape (K+1, N0, s, p0), the
        images ``A^k G0`` of the initial generators (``N0 = 1`` when every agent has
        the same uncertainty shape: each agent still has its own independent copy),
        and ``gens_w`` of shape (K+1, s, K q), whose block j is ``A^{k-1-j} G_W`` for
        ``j < k`` and zero otherwise.

    Notes
    -----
    Agents are independent, so the joint reach set is the Cartesian product of the
    agents' sets, and the set of differences ``x_i - x_j`` (``i != j``) is the zonotope
    with centre ``c_i - c_j`` and generators ``[G_i, -G_j]``; with shared generator
    shapes this is ``c_i - c_j + 2 Z(0, G)``.
    """

    centers_t: FloatArray = field(repr=False)
    err: FloatArray = field(repr=False)
    margin: FloatArray = field(repr=False)
    err_max: FloatArray = field(repr=False)
    plan: BlockReachPlan = field(repr=False)
    _cache: dict[str, Any] = field(
        default_factory=dict, repr=False, compare=False
    )

    @property
    def centers(self) -> FloatArray:
        """Centres ``c_{k,i}``, shape (K+1, N, s) (a read-only view of ``centers_t``)."""
        out: FloatArray = self.centers_t.transpose(0, 2, 1)
        return out

    def pair_differences(self, ia: NDArray[np.intp], ja: NDArray[np.intp]) -> FloatArray:
        """Centre differences ``c_i - c_j`` of every step and pair, shape (K+1, s, P).

        The last result is reused when called again with the same read-only arrays.
        """
        last = self._cache.get("last")
        if last is not None and last[0] is ia and last[1] is ja:
            hit: FloatArray = last[2]  # the same read-only pair arrays as the previous call
            return hit
        # A gather and one subtraction per entry (exact up to the one rounding a
        # product with the +-1 incidence matrix also has), never a BLAS call whose
        # threads would fight the caller's.
        out: FloatArray = frozen(self.centers_t[:, :, ia] - self.centers_t[:, :, ja])
        if not (np.asarray(ia).flags.writeable or np.asarray(ja).flags.writeable):
            self._cache["last"] = (ia, ja, out)
        return out

    def pair_differences_at(self, k: int, ia: NDArray[np.intp], ja: NDArray[np.intp]) -> FloatArray:
        """Centre differences ``c_i - c_j`` at step k only, shape (s, P) (the same values
        as ``pair_differences(ia, ja)[k]``).

        Called again with the same step and the same read-only pair arrays (the
        checker's terminal guess, then the terminal bounds), the last result (read-only)
        is reused.
        """
        last = self._cache.get("at")
        if last is not None and last[0] == k and last[1] is ia and last[2] is ja:
            hit: FloatArray = last[3]
            return hit
        ck = self.centers_t[k]
        # np.take along the pair axis gathers the same entries as ck[:, ia] with a
        # cheaper inner loop (one contiguous row at a time).
        out: FloatArray = np.take(ck, ia, axis=1) - np.take(ck, ja, axis=1)
        if not (np.asarray(ia).flags.writeable or np.asarray(ja).flags.writeable):
            self._cache["at"] = (k, ia, ja, frozen(out))
        return out

    @property
    def horizon(self) -> int:
        """K."""
        return int(self.centers_t.shape[0] - 1)

    @property
    def n_agents(self) -> int:
        """N."""
        return int(self.centers_t.shape[2])

    @property
    def agent_states(self) -> int:
        """s."""
        return int(self.centers_t.shape[1])

    @property
    def gens0(self) -> FloatArray:
        """Propagated initial generators, shape (K+1, N0, s, p0)."""
        return self.plan.gens0

    @property
    def gens_w(self) -> FloatArray:
        """Disturbance generators, shape (K+1, s, K q)."""
        return self.plan.gens_w

    @property
    def shared_generators(self) -> bool:
        """True when all agents have the same generator shape (``N0 = 1``)."""
        return int(self.plan.gens0.shape[1]) == 1

    def _g(self, i: NDArray[np.intp]) -> NDArray[np.intp]:
        return np.zeros_like(i) if self.shared_generators else i

    def agent(self, k: int, i: int, dims: tuple[int, ...] | None = None) -> Zonotope:
        """Return agent i's reach set at step k (optionally projected on ``dims``).

        Soundness: result ⊇ exact reach set (the rounding radius is included as
        diagonal generators).
        """
        if not 0 <= k <= self.horizon:
            raise InvalidArgument(f"BlockReachSequence.agent: step k must be in [0, {self.horizon}], got {k}")
        if not 0 <= i < self.n_agents:
            raise InvalidArgument(f"BlockReachSequence.agent: agent i must be in [0, {self.n_agents}), got {i}")
        g0 = self.gens0[k, 0 if self.shared_generators else i]
        cols = [g0, self.gens_w[k][:, : k * self.plan.n_w], np.diag(self.err[k])]
        Z = Zonotope._trusted(self.centers[k, i], np.hstack(cols))
        return Z if dims is None else Z.project(list(dims))

    def joint(self, k: int) -> Zonotope:
        """Return the full ``N s``-dimensional reach set at step k (block-diagonal).

        Soundness: result ⊇ exact reach set. For tests and small problems only.
        """
        Z = self.agent(k, 0)
        for i in range(1, self.n_agents):
            Z = Z.cartesian_product(self.agent(k, i))
        return Z

    def box_bounds(self) -> tuple[FloatArray, FloatArray]:
        """Return the interval hulls of every agent at every step, outward-rounded.

        Returns
        -------
        lo, hi : ndarray, shape (K+1, N, s)

        Notes
        -----
        Soundness: ``[lo, hi]`` ⊇ the exact reach set of each agent at each step
        (radius ``|G| 1 + err`` plus the margin of the sums).
        """
        r = self.plan.abs_rowsum + (self.err + self.margin[:, None])[:, None, :]
        return self.centers - r, self.centers + r

    # -------------------------------------------------------------- pair queries
    def pair_min_projection(
        self,
        steps: NDArray[np.intp],
        ia: NDArray[np.intp],
        ja: NDArray[np.intp],
        W: FloatArray,
        dims: tuple[int, ...],
    ) -> FloatArray:
        """Return sound lower bounds of ``min w . (x_i - x_j)[dims]`` over the reach sets.

        Parameters
        ----------
        steps, ia, ja : int arrays, shape (B,)
            One (step, i, j) triple per problem (``i != j``).
        W : ndarray, shape (B, len(dims))
            One direction ``w`` per problem (any length).
        dims : tuple of int
            Coordinates of the agent state projected on (e.g. position ``(0, 1)``).

        Returns
        -------
        ndarray, shape (B,)
            ``w . (c_i - c_j) - sum |w . g|`` over the generators of both agents and
            the rounding radius, minus the margin: the exact minimum of the linear
            function over the difference set (it is ``-rho(-w)``), rounded down.
        """
        d = _dims_index(tuple(dims))
        W = np.asarray(W, dtype=np.float64)
        ci = self.centers[steps, ia][:, d]
        cj = self.centers[steps, ja][:, d]
        return self._min_projection(steps, ia, ja, W, dims, ci, cj, ci - cj)

    def _min_projection(
        self, steps: NDArray[np.intp], ia: NDArray[np.intp], ja: NDArray[np.intp], W: FloatArray,
        dims: tuple[int, ...], ci: FloatArray, cj: FloatArray, dc: FloatArray,
    ) -> FloatArray:
        """:meth:`pair_min_projection` from the gathered centres ``ci``, ``cj`` (B, dd)
        and their difference ``dc = ci - cj`` (the tier-1 caller has them already)."""
        d = _dims_index(tuple(dims))
        val = (W * dc).sum(axis=1)
        gens_cat = self.plan.gens_cat
        if gens_cat is not None:
            # Both agents carry independent copies of the same generators.
            Gs = gens_cat[steps][:, d, :]
            rad = 2.0 * np.abs(np.einsum("bd,bdg->bg", W, Gs)).sum(axis=1)
        else:
            gw = self.gens_w[steps][:, d, :]
            rad = (
                np.abs(np.einsum("bd,bdg->bg", W, self.gens0[steps, ia][:, d, :])).sum(axis=1)
                + np.abs(np.einsum("bd,bdg->bg", W, self.gens0[steps, ja][:, d, :])).sum(axis=1)
                + 2.0 * np.abs(np.einsum("bd,bdg->bg", W, gw)).sum(axis=1)
            )
        aW = np.abs(W)
        rad = rad + 2.0 * (aW * self.err[steps][:, d]).sum(axis=1)
        mag = (aW * (np.abs(ci) + np.abs(cj))).sum(axis=1) + rad
        out: FloatArray = val - rad - tol.margin(mag, self._projection_terms(dims))
        return out

    def _projection_terms(self, dims: tuple[int, ...]) -> int:
        """The rounding chain length of :meth:`pair_min_projection`'s bound (one definition
        for the batched and the one-entry tier 1)."""
        return int(2 * self.plan.n_generators + 2 * len(dims) + 4)

    def min_projection_at(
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
        if P == 1:
            return self._min_projection_one(k, int(ia[0]), int(ja[0]), W, dims_list)
        pdk = self.pair_differences_at(k, ia, ja)  # (s, P)
        WT = np.ascontiguousarray(W.T)  # (dd, P): pairs along the contiguous axis
        # The coordinate groups' centre differences in one gather, (R, dd, P).
        val = (WT * pdk[_dims_index(sum(dims_list, ()))].reshape(R, dd, P)).sum(axis=1)  # (R, P)
        # Shared generator shape: both agents' independent copies give 2 sum |w . g|;
        # one product against the coordinate groups side by side, Gg (dd, R ng), laid
        # out (R ng, P) with the pairs on the contiguous axis, so that the sum over
        # the generators runs across pairs (never a short reduction per pair).
        Gg = self.plan.grouped_generators(k, tuple(dims_list))
        # The product written into per-thread scratch memory: the same matmul (the
        # same operands, shapes and layouts; only the destination differs), without
        # faulting in a fresh (R ng, P) array on every call.
        T = np.matmul(Gg.T, WT, out=self.plan.scratch(Gg.shape[1], P))
        proj = np.abs(T, out=T).reshape(R, -1, P).sum(axis=1)  # (R, P)
        w1 = np.abs(WT).sum(axis=0)  # |w|_1 bounds |w . e| for |e|_inf <= max err
        # seq.margin[k] covers these sums for |w|_1 <= 2; scaled up for longer directions.
        margin = np.maximum(0.5 * w1, 1.0) * self.margin[k]
        out: FloatArray = val - 2.0 * (proj + w1 * self.err_max[k]) - margin
        return out

    def _min_projection_one(
        self, k: int, i: int, j: int, W: FloatArray, dims_list: tuple[tuple[int, ...], ...]
    ) -> FloatArray:
        """:meth:`min_projection_at` (shared generator shape) for one pair, (R, 1): the
        same bits. The generator projections and their sums as the batched path
        computes them (the same product and reduction on a batch of one); the
        centre term, ``|w|_1`` and the margin on Python floats (a numpy sum of
        ``dd`` terms is ``((0 + a) + b) + ...``)."""
        R = len(dims_list)
        dd = W.shape[1]
        ct = self.centers_t[k]
        pd = (ct[:, i] - ct[:, j]).tolist()  # pair_differences_at(k, [i], [j])[:, 0]
        WT = np.ascontiguousarray(W.T)  # (dd, 1)
        T = self.plan.grouped_generators(k, tuple(dims_list)).T @ WT
        proj = np.abs(T, out=T).reshape(R, -1, 1).sum(axis=1)[:, 0].tolist()  # (R,)
        w = W[0].tolist()
        w1 = 0.0
        for t in range(dd):
            w1 += abs(w[t])
        margin = max(0.5 * w1, 1.0) * float(self.margin[k])
        e = w1 * float(self.err_max[k])
        out = np.empty((R, 1))
        for r, dims in enumerate(dims_list):
            val = 0.0
            for t in range(dd):
                val += w[t] * pd[dims[t]]
            out[r, 0] = val - 2.0 * (proj[r] + e) - margin
        return out

    def pair_difference(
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
        if B == 1 and steps.ndim == 1:
            return self._pair_difference_one(int(steps[0]), int(ia[0]), int(ja[0]), d, dd, p0, kq)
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

    def _pair_difference_one(
        self, k: int, i: int, j: int, d: slice | list[int], dd: int, p0: int, kq: int
    ) -> tuple[FloatArray, FloatArray]:
        """:meth:`pair_difference` of one (step, i, j) entry by basic indexing (no
        gathers; negative or out-of-range indices behave as numpy's indexing):
        the same numbers, shapes (1, dd) and (1, dd, 2 p0 + 2 kq + dd)."""
        ct = self.centers_t[k]
        c = (ct[d, i] - ct[d, j])[None, :]
        G = np.empty((1, dd, 2 * p0 + 2 * kq + dd))
        g = G[0]
        g0 = self.gens0[k]
        gi = g0[0 if self.shared_generators else i][d]
        gj = gi if self.shared_generators else g0[j][d]
        g[:, :p0] = gi
        np.negative(gj, out=g[:, p0 + kq : 2 * p0 + kq])
        if kq:
            gw = self.gens_w[k][d]
            g[:, p0 : p0 + kq] = gw
            np.negative(gw, out=g[:, 2 * p0 + kq : 2 * p0 + 2 * kq])
        tail = g[:, 2 * p0 + 2 * kq :]
        tail[...] = 0.0
        e = (2.0 * self.err[k][d]).tolist()
        for t in range(dd):
            tail[t, t] = e[t]
        return c, G

    def split_coefficients(self, alpha: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        """Split coefficients of :meth:`pair_difference` generators per agent.

        Returns ``(a0_i, aw_i, a0_j, aw_j)``: initial-generator coefficients
        ``(p0,)`` and disturbance coefficients ``(K, q)`` of agents i and j, with the
        sign convention ``x_i - x_j = c + G alpha``: agent i's point is
        ``c_i + G0 a0_i + ...`` and agent j's is ``c_j + G0 a0_j + ...``.
        """
        p0 = self.gens0.shape[3]
        kq = self.gens_w.shape[2]
        K, q = self.horizon, self.plan.n_w
        a = np.asarray(alpha, dtype=np.float64)
        a0_i = a[:p0]
        aw_i = a[p0 : p0 + kq]
        a0_j = a[p0 + kq : 2 * p0 + kq]
        aw_j = a[2 * p0 + kq : 2 * p0 + 2 * kq]
        return a0_i, aw_i.reshape(K, q), a0_j, aw_j.reshape(K, q)

    def separation_lower_bounds(
        self,
        ia: NDArray[np.intp],
        ja: NDArray[np.intp],
        dims: tuple[int, int],
        threshold: float,
        *,
        first_failure: bool = False,
    ) -> tuple[FloatArray, NDArray[np.int8], FloatArray]:
        """Return sound lower bounds of the distance between agents' projected sets.

        Three tiers, each used only where the cheaper one is inconclusive (bound
        ``<= threshold``):

        0. radius bound ``|c_i - c_j| - R_i - R_j``, with ``R`` the sum of the
           generators' Euclidean lengths plus ``|err|`` (no direction needed);
        1. separating direction ``w = (c_i - c_j) / |c_i - c_j|``:
           ``min_{z in X_i - X_j} w . z / |w|`` (:meth:`pair_min_projection`);
        2. exact distance from the origin to the 2-D difference zonotope (vertices by
           angular sort), minus its rounding margin.

        Parameters
        ----------
        ia, ja : int arrays, shape (P,)
            Agent pairs.
        dims : (int, int)
            The two position coordinates of the agent state.
        threshold : float
            The distance that must be exceeded (e.g. ``d_min``).

        first_failure : bool
            Evaluate the exact tier in chunks in (step, pair) order and stop after
            the first chunk with a failing entry: the first failing (step, pair) is
            the same, later entries keep their cheaper bounds.

        Returns
        -------
        lower : ndarray, shape (K+1, P)
            Soundness: ``lower <= exact distance`` between the two agents' sets.
        method : int8 ndarray, shape (K+1, P)
            The tier that produced each entry (0, 1 or 2).
        directions : ndarray, shape (K+1, P, 2)
            The tier-1 directions (zero elsewhere).
        """
        lower = self.radius_separation(ia, ja, dims)
        method = np.zeros(lower.shape, dtype=np.int8)
        directions = np.zeros((*lower.shape, 2))
        if lower.min() <= threshold:
            ks, ps = np.nonzero(lower <= threshold)  # in (step, pair) order
            lo, me, di = self._sample_tiers(ks, ia[ps], ja[ps], lower[ks, ps], dims, threshold, first_failure)
            lower[ks, ps], method[ks, ps], directions[ks, ps] = lo, me, di
        return lower, method, directions

    def _sample_tiers(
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
        gens_cat = self.plan.gens_cat
        for chunk in _chunks(every, first_failure, 256, 4, lead=1):
            if chunk.size == 1 and gens_cat is not None:
                # One entry (the lead): tier 1 on Python floats, the same bits.
                b = int(chunk[0])
                lb_w = self._tier1_one(gens_cat, int(ks[b]), int(ia[b]), int(ja[b]), d, dims)
                if lb_w is not None and lb_w[0] > lower[b]:
                    lower[b], method[b], directions[b] = lb_w[0], 1, lb_w[1]
                if lower[b] <= threshold:
                    lower[chunk] = self.exact_pair_distance(ks[chunk], ia[chunk], ja[chunk], dims)
                    method[b], directions[b] = 2, 0.0
                    if first_failure and not lower[b] > threshold:
                        return lower, method, directions
                continue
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

    def _tier1_one(
        self, gens_cat: FloatArray, k: int, i: int, j: int, d: slice | list[int], dims: tuple[int, int]
    ) -> tuple[float, FloatArray] | None:
        """Tier 1 of :meth:`_sample_tiers` on one (step, i, j) entry with a shared
        generator shape: ``(bound, direction)``, or None for coincident centres.

        The same bits as the batched path on a batch of one (the centre difference,
        ``hypot.reduce``, the direction, the generator projections and their
        pairwise sum in numpy; the two-term sums ``(0 + a) + b`` as numpy sums
        them, the margin and :func:`direction_distance_bound` on Python floats)."""
        ck = self.centers_t[k]
        ci, cj = ck[d, i], ck[d, j]
        dc = (ci - cj)[None, :]
        nrm = np.hypot.reduce(dc, axis=1)
        if not nrm[0] > 0.0:
            return None
        w = dc / nrm[:, None]
        rad_g = float(2.0 * np.abs(np.einsum("bd,bdg->bg", w, gens_cat[k][d][None])).sum(axis=1)[0])
        (w0, w1), (d0, d1) = w[0].tolist(), dc[0].tolist()
        (i0, i1), (j0, j1) = ci.tolist(), cj.tolist()
        e0, e1 = self.err[k][d].tolist()
        a0, a1 = abs(w0), abs(w1)
        val = (0.0 + w0 * d0) + w1 * d1
        rad = rad_g + 2.0 * ((0.0 + a0 * e0) + a1 * e1)
        mag = ((0.0 + a0 * (abs(i0) + abs(j0))) + a1 * (abs(i1) + abs(j1))) + rad
        mp = val - rad - float(tol.margin(mag, self._projection_terms(dims)))
        return direction_distance_bound_one(mp, w0, w1), w[0]

    def radius_separation(self, ia: NDArray[np.intp], ja: NDArray[np.intp], dims: tuple[int, int]) -> FloatArray:
        """Return the tier-0 bound ``|c_i - c_j| - R_i - R_j`` (rounded down), (K+1, P).

        Soundness: result <= exact distance between the two agents' projected sets
        (every point of a set lies within ``R`` of its centre).
        """
        pd = self.pair_differences(ia, ja)
        nrm = np.hypot(pd[:, dims[0]], pd[:, dims[1]])  # (K+1, P)
        R = self._radius(dims)
        if self.shared_generators:
            out: FloatArray = nrm - (2.0 * R[:, 0] + self.margin)[:, None]
            return out
        return nrm - R[:, ia] - R[:, ja] - self.margin[:, None]

    def pair_radius(self, ia: NDArray[np.intp], ja: NDArray[np.intp], dims: tuple[int, int]) -> FloatArray:
        """Return ``rho`` with ``X_i - X_j`` (projected on ``dims``) inside the disc of
        radius ``rho`` about ``c_i - c_j``, shape (K+1, P), rounded up (it includes the
        step's query margin)."""
        R = self._radius(dims)
        if self.shared_generators:
            out: FloatArray = np.broadcast_to((2.0 * R[:, 0] + self.margin)[:, None], (R.shape[0], len(ia)))
            return out
        return R[:, ia] + R[:, ja] + self.margin[:, None]

    # ---------------------------------------------------------- between samples
    def segment_radius_separation(
        self, ia: NDArray[np.intp], ja: NDArray[np.intp], dims: tuple[int, int]
    ) -> FloatArray:
        """Tier-0 lower bound of the distance over the segment between steps k and k+1, (K, P).

        The positions of one execution move on the segment from their step-k to their
        step-(k+1) values, so every relative position between the two samples lies in
        ``conv(D_k ∪ D_{k+1})``, ``D_k = X_i - X_j`` at step k. With ``D_k`` inside the
        disc ``(d_k, rho_k)`` (:meth:`pair_radius`), that hull lies within
        ``max(rho_k, rho_{k+1})`` of the centre segment ``[d_k, d_{k+1}]``; the bound
        is ``dist(0, [d_k, d_{k+1}]) - max(rho_k, rho_{k+1})``.

        Soundness: result <= the exact distance from the origin to
        ``conv(D_k ∪ D_{k+1})``. The segment distance is rounded down by
        :func:`reach.geometry2d.segment_distance_lower`, whose margin
        (``24 u (|a| + |e|)``) also covers the rounding of ``e = d_{k+1} - d_k``
        (``u |e|``; the distance is 1-Lipschitz in the endpoint); the last subtraction
        is rounded down by one more margin.
        """
        pd = self.pair_differences(ia, ja)  # (K+1, s, P)
        x, y = pd[:, dims[0]], pd[:, dims[1]]  # (K+1, P)
        R = self._radius(dims)
        if self.shared_generators:
            rho = 2.0 * R[:, 0] + self.margin  # (K+1,), the same for every pair
            r = np.maximum(rho[:-1], rho[1:])[:, None]
        else:
            rho2 = R[:, ia] + R[:, ja] + self.margin[:, None]
            r = np.maximum(rho2[:-1], rho2[1:])
        return _segment_tier0(x[:-1], y[:-1], x[1:], y[1:], r)

    def segment_direction_bound(
        self,
        ks: NDArray[np.intp],
        ia: NDArray[np.intp],
        ja: NDArray[np.intp],
        W: FloatArray,
        dims: tuple[int, int],
    ) -> FloatArray:
        """Tier-1 lower bound over the segment between steps ``ks`` and ``ks + 1``, (B,).

        ``min over conv(D_k ∪ D_{k+1}) of w . z = min(min_{D_k} w . z, min_{D_{k+1}} w . z)``
        (a linear function on a hull is smallest at a point of one of the two sets);
        both minima are :meth:`pair_min_projection` (rounded down) and
        :func:`direction_distance_bound` turns the smaller into a distance (0 when
        not positive, also for NaN).

        Soundness: result <= the exact distance from the origin to
        ``conv(D_k ∪ D_{k+1})``, for any direction ``w`` (unit length not required).
        """
        ks = np.asarray(ks, dtype=np.intp)
        W = np.asarray(W, dtype=np.float64)
        m0 = self.pair_min_projection(ks, ia, ja, W, dims)
        m1 = self.pair_min_projection(ks + 1, ia, ja, W, dims)
        return direction_distance_bound(np.minimum(m0, m1), W)

    def segment_separation_lower_bounds(
        self,
        ia: NDArray[np.intp],
        ja: NDArray[np.intp],
        dims: tuple[int, int],
        threshold: float,
        *,
        first_failure: bool = False,
    ) -> tuple[FloatArray, FloatArray]:
        """Return lower bounds of the distance between two agents' position sets on
        the segments between consecutive steps, and the directions that prove them.

        Tier 0 (:meth:`segment_radius_separation`) everywhere; where it does not
        exceed ``threshold``, tier 1 (:meth:`segment_direction_bound`) with the
        direction to the closest point of the centre segment, and where that still
        fails, with a direction refined by an angular search over the vertices of
        both difference zonotopes (it maximises ``min_v w . v``, which tends to the
        distance to ``conv(D_k ∪ D_{k+1})``). The search is not trusted: only the
        bound of the chosen direction counts.

        Returns
        -------
        lower : ndarray, shape (K, P)
            Soundness: ``lower <=`` the exact distance over segment k.
        directions : ndarray, shape (K, P, 2)
            The tier-1 directions (zero where tier 0 sufficed).
        """
        lower = self.segment_radius_separation(ia, ja, dims)
        directions = np.zeros((*lower.shape, 2))
        if lower.size == 0 or lower.min() > threshold:
            return lower, directions
        ks, ps = np.nonzero(lower <= threshold)  # in (segment, pair) order
        lo, di = self._segment_tiers(ks, ia[ps], ja[ps], lower[ks, ps], dims, threshold, first_failure)
        lower[ks, ps], directions[ks, ps] = lo, di
        return lower, directions

    def _segment_search(
        self, ks: NDArray[np.intp], ia: NDArray[np.intp], ja: NDArray[np.intp], dims: tuple[int, int],
        w0: FloatArray,
    ) -> FloatArray:
        """Directions maximising ``min_v w . v`` over the vertices of ``D_k`` and
        ``D_{k+1}`` (untrusted search: a coarse angular grid, then four refinements)."""
        c0, G0 = self.pair_difference(ks, ia, ja, dims)
        c1, G1 = self.pair_difference(ks + 1, ia, ja, dims)
        V = np.concatenate([geometry2d.zonotope_vertices(c0, G0), geometry2d.zonotope_vertices(c1, G1)], axis=1)

        def score(theta: FloatArray) -> FloatArray:  # theta (B, A) -> (B, A)
            out: FloatArray = np.min(
                np.cos(theta)[:, :, None] * V[:, None, :, 0] + np.sin(theta)[:, :, None] * V[:, None, :, 1], axis=2
            )
            return out

        base = np.arctan2(w0[:, 1], w0[:, 0])
        theta = base[:, None] + np.linspace(-np.pi, np.pi, 64, endpoint=False)[None]
        best = theta[np.arange(len(ks)), np.argmax(score(theta), axis=1)]
        span = 2.0 * np.pi / 64
        for _ in range(4):
            theta = best[:, None] + np.linspace(-span, span, 33)[None]
            best = theta[np.arange(len(ks)), np.argmax(score(theta), axis=1)]
            span /= 16.0
        return np.stack([np.cos(best), np.sin(best)], axis=1)

    # ---------------------------------------------------------- box pruning
    def position_boxes(self, dims: tuple[int, int]) -> tuple[FloatArray, FloatArray]:
        """Return outward-rounded boxes of every agent's projected set, ``lo, hi`` (K+1, N, 2).

        Soundness: ``[lo, hi]`` ⊇ the exact projected reach set of each agent at each
        step (the centre ± the generators' absolute row sums, the rounding radius and
        the step's margin, as in :meth:`box_bounds`).
        """
        d = _dims_index(tuple(dims))
        r = self.plan.abs_rowsum[:, :, d] + (self.err[:, d] + self.margin[:, None])[:, None, :]
        c = self.centers[:, :, d]
        return c - r, c + r

    def pruning_allowance(self, dims: tuple[int, int]) -> FloatArray:
        """Rounding allowance of the exact tier per step, (K+1,): a pair whose box gap
        exceeds ``threshold`` by more than this passes every tier of
        :meth:`separation_lower_bounds` (the computed exact distance minus its margin
        is at least the exact distance minus twice the margin, and the box gap is at
        most the exact distance). Four times the largest margin of
        :func:`reach.geometry2d.distance_margin` over the step's pairs."""
        d = _dims_index(tuple(dims))
        c1 = np.abs(self.centers[:, :, d]).sum(axis=2).max(axis=1)  # max |c_i|_1 per step
        S = self.plan.abs_rowsum[:, :, d].sum(axis=2).max(axis=1)  # max sum_j |g_j|_1
        e1 = self.err[:, d].sum(axis=1)
        m = 2 * self.gens0.shape[3] + 2 * self.gens_w.shape[2] + 2
        out: FloatArray = 4.0 * tol.margin(tol.round_up(2.0 * c1 + 4.0 * S + 8.0 * e1, 4), m + 16)
        return out

    def prune_pairs(
        self, dims: tuple[int, int], threshold: float, *, segments: bool = False, method: str = "auto"
    ) -> PairCandidates:
        """Return the pairs whose boxes do not prove the separation, per step (or segment).

        A pair ``i < j`` is pruned at step k when the Euclidean gap between the two
        agents' boxes (:meth:`position_boxes`), rounded down, exceeds
        ``threshold + allowance_k + PRUNE_SLACK (gap + diam_i + diam_j)``: then the
        distance between the two sets exceeds ``threshold`` (the gap is a lower
        bound of it), and every tier of the full check would prove it too
        (``allowance_k`` is :meth:`pruning_allowance`; the relative slack covers the
        angular search of the segment tier). With ``segments=True`` the boxes are the
        hulls of each agent's boxes at steps k and k+1, which contain every position
        an execution takes between the two samples, rows ``k = 0 .. K-1``.

        ``method="sweep"`` sorts each row's boxes by their lower x bound
        and sweeps: for an anchor box, partners further along the order have larger
        lower x bounds, so their x gaps (and hence their box gaps) only grow; the
        sweep stops for the anchor at the first partner whose x gap alone is past
        the largest threshold of the row. ``method="all"`` tests every pair (the
        reference); ``"auto"`` (default) tests every pair for small problems
        (rows x pairs <= :data:`AUTO_ALL`, fewer numpy calls) and sweeps otherwise.
        All return the same candidates; the sweep's ``floor`` may be lower.

        Returns
        -------
        PairCandidates
            Candidate entries sorted by (row, pair) and ``floor``, per row a sound
            lower bound of the distance of every pruned pair (``inf`` when none).

        Soundness: every pair not returned is separated by more than ``threshold``
        at that step (or on that segment).
        """
        if method not in ("auto", "sweep", "all"):
            raise InvalidArgument(f"prune_pairs: method must be 'auto', 'sweep' or 'all', got {method!r}")
        # The samples' and the segments' pruning share the boxes and the allowance:
        # computed once per sequence and coordinates (read-only, never handed out).
        key = f"boxes{tuple(int(d) for d in dims)}"
        hit = self._cache.get(key)
        if hit is None:
            lo, hi = self.position_boxes(dims)
            hit = (frozen(lo), frozen(hi), frozen(self.pruning_allowance(dims)))
            self._cache[key] = hit
        lo, hi, alw = hit
        if segments:
            lo = np.minimum(lo[:-1], lo[1:])
            hi = np.maximum(hi[:-1], hi[1:])
            alw = np.maximum(alw[:-1], alw[1:])
        return _box_candidates(lo, hi, float(threshold) + alw, method)

    def _grid_pairs(
        self, ks: NDArray[np.intp], ia: NDArray[np.intp], ja: NDArray[np.intp], rows: int
    ) -> tuple[NDArray[np.intp], NDArray[np.intp]] | None:
        """The pairs ``a < b`` (P,) when ``(ks, ia, ja)`` are :meth:`all_pairs`' own
        (read-only, cached) arrays for ``rows`` rows, else None."""
        if rows < 1:
            return None
        r, a, b, _ = _all_pairs(rows, self.n_agents)
        if ks is r and ia is a and ja is b:
            return _triu_pairs(self.n_agents)
        return None

    def all_pairs(self, rows: int) -> PairCandidates:
        """Every (row, pair) for ``rows`` rows as candidates (no pruning; ``floor`` inf).

        The arrays are cached and read-only (the same objects on every call, which
        :meth:`radius_separation_at` and :meth:`segment_radius_separation_at`
        recognise)."""
        r, a, b, p = _all_pairs(int(rows), self.n_agents)
        return PairCandidates(r, p, a, b, _inf_floor(int(rows)))

    def separation_bounds_at(
        self,
        ks: NDArray[np.intp],
        ia: NDArray[np.intp],
        ja: NDArray[np.intp],
        dims: tuple[int, int],
        threshold: float,
        *,
        first_failure: bool = False,
    ) -> tuple[FloatArray, NDArray[np.int8], FloatArray, int]:
        """The tiers of :meth:`separation_lower_bounds` on a list of (step, i, j) entries.

        Entry by entry the same numbers as the full grid; ``first_failure=True``
        evaluates the exact tier in chunks, in the order of the entries, and stops
        after the first chunk holding an entry whose bound does not exceed
        ``threshold`` (entries after that chunk are left at their cheaper bounds).

        Returns
        -------
        lower, method, directions
            Shapes (B,), (B,) and (B, 2). Soundness: ``lower <=`` the exact distance.
        first : int
            Index of the first entry with ``not lower > threshold``, else -1.
        """
        ks = np.asarray(ks, dtype=np.intp)
        lower = self.radius_separation_at(ks, ia, ja, dims)
        method = np.zeros(lower.shape, dtype=np.int8)
        directions = np.zeros((lower.shape[0], 2))
        rest = np.nonzero(lower <= threshold)[0]
        if rest.size:
            lo, me, di = self._sample_tiers(ks[rest], ia[rest], ja[rest], lower[rest], dims, threshold, first_failure)
            lower[rest], method[rest], directions[rest] = lo, me, di
        bad = np.nonzero(~(lower > threshold))[0]
        return lower, method, directions, int(bad[0]) if bad.size else -1

    def radius_separation_at(
        self, ks: NDArray[np.intp], ia: NDArray[np.intp], ja: NDArray[np.intp], dims: tuple[int, int]
    ) -> FloatArray:
        """:meth:`radius_separation` at (step, i, j) entries, shape (B,) (same values).

        The entries of :meth:`all_pairs` (the same read-only arrays) take the grid
        path: one gather of the pair differences instead of four, the same
        operations entry by entry, so the same bits.
        """
        grid = self._grid_pairs(ks, ia, ja, self.horizon + 1)
        if grid is not None:
            out_grid: FloatArray = self.radius_separation(grid[0], grid[1], dims).ravel()
            return out_grid
        x = self.centers_t[ks, dims[0], ia] - self.centers_t[ks, dims[0], ja]
        y = self.centers_t[ks, dims[1], ia] - self.centers_t[ks, dims[1], ja]
        nrm = np.hypot(x, y)
        R = self._radius(dims)
        if self.shared_generators:
            out: FloatArray = nrm - (2.0 * R[:, 0] + self.margin)[ks]
        else:
            out = nrm - R[ks, ia] - R[ks, ja] - self.margin[ks]
        return out

    def segment_radius_separation_at(
        self, ks: NDArray[np.intp], ia: NDArray[np.intp], ja: NDArray[np.intp], dims: tuple[int, int]
    ) -> FloatArray:
        """:meth:`segment_radius_separation` at (segment, i, j) entries, (B,) (same values;
        the entries of :meth:`all_pairs` take the grid path, as in
        :meth:`radius_separation_at`)."""
        grid = self._grid_pairs(ks, ia, ja, self.horizon)
        if grid is not None:
            out_grid: FloatArray = self.segment_radius_separation(grid[0], grid[1], dims).ravel()
            return out_grid
        ct = self.centers_t
        ax = ct[ks, dims[0], ia] - ct[ks, dims[0], ja]
        ay = ct[ks, dims[1], ia] - ct[ks, dims[1], ja]
        bx = ct[ks + 1, dims[0], ia] - ct[ks + 1, dims[0], ja]
        by = ct[ks + 1, dims[1], ia] - ct[ks + 1, dims[1], ja]
        R = self._radius(dims)
        if self.shared_generators:
            rho = 2.0 * R[:, 0] + self.margin
            r = np.maximum(rho[ks], rho[ks + 1])
        else:
            r = np.maximum(R[ks, ia] + R[ks, ja] + self.margin[ks], R[ks + 1, ia] + R[ks + 1, ja] + self.margin[ks + 1])
        return _segment_tier0(ax, ay, bx, by, r)

    def segment_bounds_at(
        self,
        ks: NDArray[np.intp],
        ia: NDArray[np.intp],
        ja: NDArray[np.intp],
        dims: tuple[int, int],
        threshold: float,
        *,
        first_failure: bool = False,
    ) -> tuple[FloatArray, FloatArray, int]:
        """The tiers of :meth:`segment_separation_lower_bounds` on (segment, i, j) entries.

        Entry by entry the same numbers as the full grid; ``first_failure=True``
        runs the angular search in chunks and stops after the first chunk with a
        failing entry.

        Returns
        -------
        lower, directions
            Shapes (B,) and (B, 2). Soundness: ``lower <=`` the exact distance over
            the segment.
        first : int
            Index of the first entry with ``not lower > threshold``, else -1.
        """
        ks = np.asarray(ks, dtype=np.intp)
        lower = self.segment_radius_separation_at(ks, ia, ja, dims)
        directions = np.zeros((lower.shape[0], 2))
        sel = np.nonzero(lower <= threshold)[0]
        if sel.size:
            lo, di = self._segment_tiers(ks[sel], ia[sel], ja[sel], lower[sel], dims, threshold, first_failure)
            lower[sel], directions[sel] = lo, di
        bad = np.nonzero(~(lower > threshold))[0]
        return lower, directions, int(bad[0]) if bad.size else -1

    def _segment_tiers(
        self, ks: NDArray[np.intp], ia: NDArray[np.intp], ja: NDArray[np.intp], lower: FloatArray,
        dims: tuple[int, int], threshold: float, first_failure: bool,
    ) -> tuple[FloatArray, FloatArray]:
        """Tier 1 of the segments (direction to the closest point of the centre
        segment, then the angular search) on (segment, i, j) entries whose tier-0
        bound ``lower`` (B,) did not exceed ``threshold``; returns the new bounds and
        directions. Chunked as :meth:`_sample_tiers` (tier 1 in chunks of 256, 1024,
        ..., the search in chunks of 32, 64, ...) when ``first_failure``."""
        lower = np.array(lower, dtype=np.float64)
        directions = np.zeros((lower.shape[0], 2))
        ct = self.centers_t
        for chunk in _chunks(np.arange(lower.shape[0], dtype=np.intp), first_failure, 256, 4):
            k1, i1, j1 = ks[chunk], ia[chunk], ja[chunk]
            a = np.stack([ct[k1, dims[0], i1] - ct[k1, dims[0], j1], ct[k1, dims[1], i1] - ct[k1, dims[1], j1]], axis=-1)
            e = np.stack(
                [ct[k1 + 1, dims[0], i1] - ct[k1 + 1, dims[0], j1], ct[k1 + 1, dims[1], i1] - ct[k1 + 1, dims[1], j1]],
                axis=-1,
            ) - a
            ee = (e * e).sum(axis=1)
            with np.errstate(invalid="ignore", divide="ignore"):
                t = np.minimum(np.maximum(np.where(ee > 0, -(a * e).sum(axis=1) / np.where(ee > 0, ee, 1.0), 0.0), 0.0), 1.0)
            q = a + t[:, None] * e
            nq = np.hypot(q[:, 0], q[:, 1])
            w = np.where(nq[:, None] > 0, q / np.where(nq > 0, nq, 1.0)[:, None], 0.0)
            lb = self.segment_direction_bound(k1, i1, j1, w, dims)
            stop = False
            for sub in _chunks(np.nonzero(lb <= threshold)[0], first_failure):  # in order
                w2 = self._segment_search(k1[sub], i1[sub], j1[sub], dims, w[sub])
                lb2 = self.segment_direction_bound(k1[sub], i1[sub], j1[sub], w2, dims)
                better = lb2 > lb[sub]
                idx = sub[better]
                lb[idx], w[idx] = lb2[better], w2[better]
                if first_failure and not (np.fmax(lb[sub], lower[chunk[sub]]) > threshold).all():
                    stop = True
                    break
            better = lb > lower[chunk]
            lower[chunk[better]] = lb[better]
            directions[chunk[better]] = w[better]
            if stop:
                break
        return lower, directions

    def _radius(self, dims: tuple[int, int]) -> FloatArray:
        """How far any point of an agent's projected (2-D) set lies from its centre, (K+1, N0)."""
        return self.plan.radius(dims) + self._err_norm2()[:, None]

    def _err_norm2(self) -> FloatArray:
        """Upper bound of the rounding radius' 2-D length per step: ``sqrt(2) err_max``
        (rounded up), for any two coordinates."""
        return self.err_max * _SQRT2_UP

    def exact_pair_distance(
        self, steps: NDArray[np.intp], ia: NDArray[np.intp], ja: NDArray[np.intp], dims: tuple[int, int]
    ) -> FloatArray:
        """Return sound lower bounds of the exact distance between agents' 2-D sets.

        ``max(0, computed - margin)`` for the distance from the origin to the
        difference zonotope of each (step, i, j) triple (shape (B,)).

        Soundness: result <= exact distance.
        """
        c, G = self.pair_difference(steps, ia, ja, dims)
        if c.shape[0] == 1:  # the early exit's lead entry: the same bits, fewer calls
            out, data = geometry2d.origin_distance_lower_one(c[0], G[0])
        else:
            out, data = geometry2d.origin_distance_lower(c, G)
        # Kept for a witness of a failing entry (closest_point_coefficients_at):
        # the last batch only, read-only inputs, never part of a bound.
        self._cache["exact"] = (np.array(steps), np.array(ia), np.array(ja), tuple(dims), c, data)
        return out

    def closest_point_coefficients_at(self, k: int, i: int, j: int, dims: tuple[int, int]) -> FloatArray:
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

    def max_norm_upper(self, dims: tuple[int, int], threshold: float) -> FloatArray:
        """Return sound upper bounds of ``max |x[dims]|_2`` over each agent's set.

        Cheap bounds first: ``|c| + R + |err|`` (``R`` the sum of generator lengths)
        and the farthest corner of the interval hull; where the smaller exceeds
        ``threshold``, the exact maximum over the 2-D zonotope's vertices (plus
        margin) replaces it.

        Returns
        -------
        ndarray, shape (K+1, N)
            Soundness: each entry >= the exact maximum norm over the reach set.
        """
        cx, cy = self.centers_t[:, dims[0]], self.centers_t[:, dims[1]]  # (K+1, N)
        margin = self.margin[:, None]
        out = np.hypot(cx, cy) + self._radius(dims) + margin
        if out.max() <= threshold:
            return out
        d = _dims_index(tuple(dims))
        e = self.err[:, d]
        # Second sound bound, the smaller wins: the farthest corner of the interval
        # hull (exact for axis-aligned generators, e.g. a box disturbance).
        r = self.plan.abs_rowsum[:, :, d] + e[:, None, :]
        corner = np.hypot(np.abs(cx) + r[..., 0], np.abs(cy) + r[..., 1]) + margin
        out = np.minimum(out, corner)
        ks, iis = np.nonzero(out > threshold)
        if ks.size:
            eye = np.eye(2)
            G = np.concatenate(
                [self.gens0[ks, self._g(iis)][:, d, :], self.gens_w[ks][:, d, :], e[ks][:, :, None] * eye[None]],
                axis=2,
            )
            V = geometry2d.zonotope_vertices(self.centers[ks, iis][:, d], G)
            exact = np.hypot(V[..., 0], V[..., 1]).max(axis=1)
            out[ks, iis] = exact + np.broadcast_to(margin, out.shape)[ks, iis]
        return out


#: Relative slack of box pruning (see :meth:`BlockReachSequence.prune_pairs`): a pair
#: is pruned only when its box gap exceeds the threshold by this fraction of the
#: gap and the two boxes' diameters, so that pruning never skips a pair that the
#: full check's angular segment search (converged to ~1e-6 rad) would not prove.
PRUNE_SLACK = 1e-5
#: ``1 - 8 u``: a computed box gap times this is at most the exact gap.
_DOWN8 = 1.0 - 8.0 * tol.UNIT_ROUNDOFF
#: ``prune_pairs(method="auto")`` tests every pair up to this many (row, pair) entries.
AUTO_ALL = 2048


class PairCandidates(NamedTuple):
    """Pairs left after box pruning (:meth:`BlockReachSequence.prune_pairs`).

    ``rows``, ``pairs``, ``ia``, ``ja`` (B,): the step (or segment) and the pair
    (index into ``numpy.triu_indices(N, 1)`` order, ``ia < ja`` its agents), sorted
    by (row, pair). ``floor`` (R,): per row, a sound lower bound of the distance of
    every pruned pair of that row (``inf`` when no pair was pruned).
    """

    rows: NDArray[np.intp]
    pairs: NDArray[np.intp]
    ia: NDArray[np.intp]
    ja: NDArray[np.intp]
    floor: FloatArray


def _chunks(
    idx: NDArray[np.intp], first_failure: bool, first: int = 32, growth: int = 2, *, lead: int = 0
) -> Iterator[NDArray[np.intp]]:
    """``idx`` whole, or in chunks of ``first``, ``first * growth``, ... (early exit on a
    failure; default 32, 64, 128, ...), after a first chunk of ``lead`` entries when
    ``lead > 0``."""
    if not first_failure:
        if idx.size:
            yield idx
        return
    start, size = 0, first
    if lead > 0 and idx.size:
        yield idx[:lead]
        start = lead
    while start < idx.size:
        yield idx[start : start + size]
        start += size
        size *= growth


def _box_gap_lower(
    lox_a: FloatArray, loy_a: FloatArray, hix_a: FloatArray, hiy_a: FloatArray,
    lox_b: FloatArray, loy_b: FloatArray, hix_b: FloatArray, hiy_b: FloatArray,
) -> FloatArray:
    """Sound lower bound of the Euclidean gap between boxes ``a`` and ``b`` (1-D arrays
    of their bounds).

    Per axis ``max(lo_b - hi_a, lo_a - hi_b, 0)`` (each difference within one rounding
    of the exact one), then the larger of the ``hypot`` and the axis gaps (``hypot``
    is within 2 ulps), times ``1 - 8 u``.
    """
    gx = np.maximum(np.maximum(lox_b - hix_a, lox_a - hix_b), 0.0)
    gy = np.maximum(np.maximum(loy_b - hiy_a, loy_a - hiy_b), 0.0)
    out: FloatArray = np.maximum(np.hypot(gx, gy), np.maximum(gx, gy)) * _DOWN8
    return out


def _pair_gap_lower(
    lox: FloatArray, loy: FloatArray, hix: FloatArray, hiy: FloatArray,
    fa: NDArray[np.intp], fb: NDArray[np.intp],
) -> FloatArray:
    """:func:`_box_gap_lower` of the boxes ``fa`` and ``fb`` (indices into the flat
    bounds ``lox, loy, hix, hiy``): the same operations on the same operands in the
    same order, gathered one axis at a time and evaluated in place (fewer live
    temporaries of the pairs' length)."""
    gx = lox[fb]
    gx -= hix[fa]
    t = lox[fa]
    t -= hix[fb]
    np.maximum(gx, t, out=gx)
    np.maximum(gx, 0.0, out=gx)
    gy = loy[fb]
    gy -= hiy[fa]
    np.subtract(loy[fa], hiy[fb], out=t)
    np.maximum(gy, t, out=gy)
    np.maximum(gy, 0.0, out=gy)
    out: FloatArray = np.hypot(gx, gy)
    np.maximum(gx, gy, out=gx)
    np.maximum(out, gx, out=out)
    out *= _DOWN8
    return out


@functools.lru_cache(maxsize=32)
def _inf_floor(R: int) -> FloatArray:
    """``R`` infinities (read-only): the floor of rows where nothing was pruned."""
    out = np.full(R, np.inf)
    out.flags.writeable = False
    return out


@functools.lru_cache(maxsize=32)
def _triu_pairs(N: int) -> tuple[NDArray[np.intp], NDArray[np.intp]]:
    """Agents ``a < b`` of every pair, ``numpy.triu_indices`` order (read-only)."""
    a, b = (v.astype(np.intp) for v in np.triu_indices(N, 1))
    a.flags.writeable = False
    b.flags.writeable = False
    return a, b


@functools.lru_cache(maxsize=32)
def _all_pairs(R: int, N: int) -> tuple[NDArray[np.intp], NDArray[np.intp], NDArray[np.intp], NDArray[np.intp]]:
    """Rows, agents ``a < b`` and pair indices of every (row, pair), (row, pair) order (read-only)."""
    a, b = np.triu_indices(N, 1)
    P = a.size
    out = (
        np.repeat(np.arange(R, dtype=np.intp), P), np.tile(a.astype(np.intp), R),
        np.tile(b.astype(np.intp), R), np.tile(np.arange(P, dtype=np.intp), R),
    )
    for arr in out:
        arr.flags.writeable = False
    return out

#: Partner offsets of the first block of :func:`_sweep_windows` (then doubling).
_SWEEP_BLOCK = 8


@functools.lru_cache(maxsize=32)
def _sweep_layout(R: int, N: int) -> tuple[NDArray[np.intp], NDArray[np.bool_], NDArray[np.intp]]:
    """The first block's fixed arrays of :func:`_sweep_windows` for ``R`` rows of ``N``
    (read-only): ``left`` (R N,), ``N - 1 - t`` partners after flat rank position
    ``r N + t``; ``past`` (D, R N), offset ``1 + j`` beyond the row's end; ``n_valid``
    (R N,), the offsets of the block each position has partners for."""
    D = min(_SWEEP_BLOCK, N - 1)
    left = np.tile(np.arange(N - 1, -1, -1, dtype=np.intp), R)
    past = np.arange(1, D + 1, dtype=np.intp)[:, None] > left
    n_valid = np.minimum(left, D)
    for arr in (left, past, n_valid):
        arr.flags.writeable = False
    return left, past, n_valid


def _sweep_windows(
    slo: FloatArray, shi: FloatArray, stop_rhs: FloatArray, c_stop: float, R: int, N: int
) -> tuple[NDArray[np.intp], NDArray[np.intp], NDArray[np.intp], FloatArray]:
    """The sweep of :func:`_box_candidates` over rows of ``N`` boxes sorted by their
    lower x bound: flat rank positions ``r N + t``, ``slo`` and ``shi`` (R N,) the
    sorted lower and matching upper x bounds, ``stop_rhs`` (R N,) each anchor's stop
    threshold.

    Anchor t meets its partners t + 1, t + 2, ... in its row and stops at the first
    partner u with ``fl(slo[u] - shi[t]) * c_stop > stop_rhs[t]``; the partners
    before the stop (all after t in the row when it never stops) are its candidates.

    Returns ``(flat_t, flat_u, stop_t, stop_xg)``: the candidate (anchor, partner)
    positions, and the stopped anchors with the x gap ``fl(slo[u] - shi[t])`` at
    their stop; both ordered by offset ``d = u - t`` first and position second.

    Notes
    -----
    This is the loop "for d = 1, 2, ...: every anchor still sweeping tests partner
    t + d, then stops or records the pair" run a block of offsets at a time (8, then
    doubling, for the anchors that neither stopped nor ran out of partners), the
    anchors along the contiguous axis: the same predicate on the same two floats for
    every (anchor, offset) the loop tests; per anchor the first offset that stops it
    or lies past its row's end (``argmax`` over the block with a sentinel row), the
    records before it listed offset-major (``flatnonzero`` over the (offset,
    anchor) layout) and the stops sorted stably by offset, so that all four arrays
    are the loop's, element for element and in its order. Tests past an anchor's
    stop or past its row's end are evaluated too (on padding or the next row's
    values) but masked out: they decide nothing. The block's floating-point
    warnings are silenced (those tests could raise warnings the loop never did;
    the values are the same either way).
    """
    empty_i = np.zeros(0, dtype=np.intp)
    if R * N == 0 or N < 2:
        return empty_i, empty_i, empty_i, np.zeros(0)
    RN = R * N
    left, past1, n_valid1 = _sweep_layout(R, N)
    # Partners past the last row's end read this padding (masked out).
    pad = np.concatenate([slo, np.zeros(N)])
    got_t: list[NDArray[np.intp]] = []
    got_d: list[NDArray[np.intp]] = []
    stop_t: list[NDArray[np.intp]] = []
    stop_xg: list[FloatArray] = []
    at: NDArray[np.intp] | None = None  # None: every position (the first block)
    d0, D = 1, min(_SWEEP_BLOCK, N - 1)
    with np.errstate(invalid="ignore", over="ignore"):
        while D > 0:
            offs = np.arange(d0, d0 + D, dtype=np.intp)[:, None]  # (D, 1)
            if at is None:
                # Row j is pad[d0 + j : d0 + j + R N]: a strided view, no gather.
                win: FloatArray = np.ndarray(
                    shape=(D, RN), dtype=np.float64, buffer=pad, offset=d0 * pad.itemsize,
                    strides=(pad.itemsize, pad.itemsize),
                )
                sh, rhs, lf, past, n_valid = shi, stop_rhs, left, past1, n_valid1
            else:
                win = pad[offs + at]
                sh, rhs, lf = shi[at], stop_rhs[at], left[at]
                past = offs > lf
                n_valid = np.minimum(np.maximum(lf - (d0 - 1), 0), D)
            xg = win - sh  # (D, n)
            n = xg.shape[1]
            blocked = np.empty((D + 1, n), dtype=np.bool_)
            np.greater(xg * c_stop, rhs, out=blocked[:D])
            blocked[:D] |= past
            blocked[D] = True  # sentinel: no stop and partners left in later blocks
            first = blocked.argmax(axis=0)  # first stop or row end; records before it
            has = first < n_valid  # a stop (not the row's end, not the sentinel)
            j, i = np.divmod(np.flatnonzero(np.arange(D, dtype=np.intp)[:, None] < first), n)
            i_s = np.flatnonzero(has)
            js = first[i_s]
            # A stable sort's permutation depends only on the key order; small
            # integer keys (offsets < D) take numpy's radix sort.
            by_offset = np.argsort(js.astype(np.int16) if D <= 32767 else js, kind="stable")
            i_s, js = i_s[by_offset], js[by_offset]
            if at is None:
                got_t.append(i)
                stop_t.append(i_s)
            else:
                got_t.append(at[i])
                stop_t.append(at[i_s])
            got_d.append(j + d0)
            stop_xg.append(xg[js, i_s])
            more = first == D  # neither stopped nor out of partners in this block
            more &= lf >= d0 + D
            at = more.nonzero()[0] if at is None else at[more]
            d0 += D
            D = min(2 * D, N - d0) if at.size else 0
    ft = np.concatenate(got_t)
    return ft, ft + np.concatenate(got_d), np.concatenate(stop_t), np.concatenate(stop_xg)


def _box_candidates(lo: FloatArray, hi: FloatArray, thr: FloatArray, method: str) -> PairCandidates:
    """The candidate pairs of boxes ``lo, hi`` (R, N, 2) for per-row thresholds ``thr`` (R,).

    A pair (a, b) of row r is pruned iff
    ``gap (1 - PRUNE_SLACK) > thr_r + PRUNE_SLACK (diam_a + diam_b)`` with ``gap``
    from :func:`_box_gap_lower` (the test of :meth:`BlockReachSequence.prune_pairs`).
    Everything works on flat, contiguous 1-D arrays indexed ``r N + agent``.
    """
    R, N = lo.shape[:2]
    lox, loy = np.ascontiguousarray(lo[..., 0]).ravel(), np.ascontiguousarray(lo[..., 1]).ravel()
    hix, hiy = np.ascontiguousarray(hi[..., 0]).ravel(), np.ascontiguousarray(hi[..., 1]).ravel()
    diam = np.hypot(hix - lox, hiy - loy)  # (R N,)
    floor = np.full(R, np.inf)
    brute = method == "all" or (method == "auto" and R * N * (N - 1) <= 2 * AUTO_ALL)
    if brute:
        r, a, b, pp = _all_pairs(R, N)
        fa, fb = r * N + a, r * N + b
    else:
        # Sort-and-sweep on the lower x bounds. For anchor position t and partner
        # t + d the computed x gap fl(lo_x[t+d] - hi_x[t]) grows with d (sorted,
        # and rounding is monotone), and every box gap is at least its x gap; the
        # sweep stops for the anchor once that x gap alone clears the row's largest
        # threshold (partner diameter bounded by the row's largest).
        base = (np.arange(R, dtype=np.intp) * N)[:, None]
        order = (np.argsort(lo[:, :, 0], axis=1, kind="stable") + base).ravel()  # flat agent index by rank
        slo, shi = lox[order], hix[order]
        row_rhs = thr + PRUNE_SLACK * diam.reshape(R, N).max(axis=1)  # (R,)
        stop_rhs = (row_rhs[:, None] + PRUNE_SLACK * diam[order].reshape(R, N)).ravel()
        flat_t, flat_u, stop_t, stop_xg = _sweep_windows(slo, shi, stop_rhs, _DOWN8 * (1.0 - PRUNE_SLACK), R, N)
        if stop_t.size:
            # Every later partner of a stopped anchor is at least this far.
            np.minimum.at(floor, stop_t // N, stop_xg * _DOWN8)
        oa, ob = order[flat_t], order[flat_u]
        fa, fb = np.minimum(oa, ob), np.maximum(oa, ob)  # same row: smaller flat = smaller agent
        r = flat_t // N
    gap = _pair_gap_lower(lox, loy, hix, hiy, fa, fb)
    # thr_r + PRUNE_SLACK (diam_a + diam_b), evaluated in that order, in place.
    rhs = diam[fa]
    rhs += diam[fb]
    rhs *= PRUNE_SLACK
    np.add(thr[r], rhs, out=rhs)
    pruned = gap * (1.0 - PRUNE_SLACK) > rhs
    if pruned.all():
        np.minimum.at(floor, r, gap)  # the same entries in the same order as r[pruned]
    elif pruned.any():
        np.minimum.at(floor, r[pruned], gap[pruned])
    keep = ~pruned
    if brute:
        # Already in (row, pair) order.
        return PairCandidates(r[keep], pp[keep], a[keep], b[keep], floor)
    r, fa, fb = r[keep], fa[keep], fb[keep]
    a, b = fa - r * N, fb - r * N
    p = a * (2 * N - a - 1) // 2 + (b - a - 1)
    srt = np.lexsort((p, r))
    return PairCandidates(r[srt], p[srt], a[srt], b[srt], floor)

def _segment_tier0(
    ax: FloatArray, ay: FloatArray, bx: FloatArray, by: FloatArray, r: FloatArray
) -> FloatArray:
    """The segments' tier-0 bound from the centre differences ``a`` (step k) and ``b``
    (step k+1) of each (segment, pair) entry and the radius ``r`` (broadcast) that
    contains both difference sets about their centres:
    ``dist(0, [a, b]) - r``, rounded down (the one formula of
    :meth:`BlockReachSequence.segment_radius_separation` and its entry form).

    Soundness: result <= the exact distance from the origin to ``conv(D_k ∪ D_{k+1})``
    when ``D_k ⊆ disc(a, r)`` and ``D_{k+1} ⊆ disc(b, r)``: the segment distance is
    rounded down by :func:`reach.geometry2d.segment_distance_lower_xy` (its margin
    also covers the rounding of ``b - a``), the subtraction by one more margin.
    """
    seg = geometry2d.segment_distance_lower_xy(ax, ay, bx - ax, by - ay)
    out: FloatArray = seg - r - tol.margin(np.abs(seg) + r, 2)
    return out


#: sqrt(2) rounded up, times one ulp for the product's rounding.
_SQRT2_UP = math.nextafter(math.nextafter(math.sqrt(2.0), math.inf), math.inf)


@functools.lru_cache(maxsize=64)
def _dims_index(dims: tuple[int, ...]) -> slice | list[int]:
    """A slice for contiguous coordinates (a view, no copy), else a list."""
    d = [int(x) for x in dims]
    if d == list(range(d[0], d[0] + len(d))):
        return slice(d[0], d[0] + len(d))
    return d


def direction_distance_bound(min_projection: float | FloatArray, w: FloatArray) -> FloatArray:
    """Turn ``m = min_{z in D} w . z`` into a sound lower bound of ``dist(0, D)``.

    For ``m > 0``, every ``z`` in D has ``|z| >= w . z / |w| >= m / |w|``; the norm is
    rounded up and the quotient down. Returns ``m / |w|`` (rounded down) where
    positive, else 0 (the bound says nothing). Shapes broadcast: ``w`` is ``(..., d)``.
    """
    w = np.asarray(w, dtype=np.float64)
    d = w.shape[-1]
    # The computed norm h (hypot, or hypot.reduce for d > 2) has |w| <= h (1 + 4 d u).
    # With the quotient's and the product's roundings, fl(fl(m / h) c) <= m / |w| for
    # m > 0 when c = 1 - (4 d + 4) u (exact in binary64):
    # (1 + u)^2 (1 - (4 d + 4) u) <= 1 / (1 + 4 d u).
    h = np.hypot(w[..., 0], w[..., 1]) if d == 2 else np.hypot.reduce(w, axis=-1)
    # A zero direction has m = -margin < 0 (pair_min_projection), so m / 0 is -inf.
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        val = np.asarray(min_projection, dtype=np.float64) / h * _distance_factor(d)
    # m <= 0 (or w = 0) says nothing: 0. fmax also maps a NaN (0 / 0) to 0, and a zero
    # (or non-finite) norm never gives a bound, whatever m claims. A subnormal quotient
    # carries an absolute, not a relative, rounding error (red team 2: m = 1e-300 over
    # |w| = 1e9 gave 1.0086e-309 > m / |w|), so it says nothing either: 0. Every normal
    # result keeps its bits.
    useful = (h > 0) & np.isfinite(h) & ~((val > 0.0) & (val < _SMALLEST_NORMAL))
    out: FloatArray = np.where(useful, np.fmax(val, 0.0), 0.0)
    return out


#: The smallest positive normal binary64 number (below it, quotients lose relative accuracy).
_SMALLEST_NORMAL = float(np.finfo(np.float64).tiny)


def _distance_factor(d: int) -> float:
    """``1 - (4 d + 4) u``: the factor of :func:`direction_distance_bound` (exact in binary64)."""
    return 1.0 - (4.0 * d + 4.0) * tol.UNIT_ROUNDOFF


def direction_distance_bound_one(min_projection: float, w0: float, w1: float) -> float:
    """:func:`direction_distance_bound` of one bound and one 2-D direction ``(w0, w1)``
    on Python floats, bit for bit: the norm by numpy's ``hypot``, the quotient and
    :func:`_distance_factor` as floats, ``fmax(val, 0)`` (0 for a negative or NaN
    quotient; a zero quotient through numpy's ``fmax``, whose sign of zero it keeps),
    and 0 for a zero or non-finite norm."""
    h = float(np.hypot(w0, w1))
    if not (h > 0.0 and math.isfinite(h)):
        return 0.0
    val = min_projection / h * _distance_factor(2)
    if val >= _SMALLEST_NORMAL:
        return val
    if val > 0.0:
        return 0.0  # subnormal: no relative accuracy (direction_distance_bound)
    return float(np.fmax(val, 0.0)) if val == 0.0 else 0.0


def block_reach(
    system: BlockLinearSystem,
    center0: ArrayLike,
    initial: Zonotope | Box | ArrayLike,
    commands: ArrayLike,
    disturbance: Zonotope | Box | None = None,
) -> BlockReachSequence:
    """Return the reach sequence of a block system (a one-shot :class:`BlockReachPlan`).

    See :class:`BlockReachPlan` and :meth:`BlockReachPlan.propagate` for the
    parameters. For repeated checks of the same plant, horizon and uncertainty, build
    the plan once and call ``propagate``.
    """
    U = np.asarray(commands, dtype=np.float64)
    if U.ndim != 2:
        raise DimensionMismatch(f"block_reach: commands must have shape (K, N m), got {U.shape}")
    return BlockReachPlan(system, U.shape[0], initial, disturbance).propagate(center0, U)
