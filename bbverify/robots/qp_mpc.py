"""Sequential convex QP for the robot MPC, clarabel's native API (untrusted, private).

The MPC's problem (:mod:`bbverify.robots.mpc`) has convex constraints (second-order
cones ``|a_{t,i}| <= a_max`` and ``|v_{t,i}| <= v_max``, the velocities affine in the
accelerations) and a non-convex cost (the separation potential, and the BC's
divergence term). Each iteration solves, for the step ``d = a - a_k``,

    min  g^T d + 1/2 d^T (H + rho I) d
    s.t. |a_k + d|_{t,i} <= a_max,   |V(a_k + d)|_{t,i} <= v_max,
         [optional] u_{t,ij} . (D_{t,ij}(a_k) + dD_{t,ij}) >= d_sep - s,  s >= 0,

where ``g`` is the exact gradient of the MPC cost at ``a_k`` and ``H`` a convex
model of its Hessian: exact for the convex terms (input penalty, target seeking),
the positive semi-definite part for the non-convex ones (the divergence term's
Hessian in closed form, projected per step and agent), and each pair term's PSD
block put on each of its two agents alone (:data:`PAIR_FACTOR` times the block:
1, the pair Hessian's own diagonal blocks, measured 33% fewer AC subproblems at
20 agents than 2, the majoriser ``c (x - y)^2 <= 2 c x^2 + 2 c y^2``; the line
search keeps every accepted step a descent step either way), so that ``H`` has no
coupling between agents. The curvature lives on the predicted positions and
velocities, so the QP lifts them as variables (``4 x 4`` blocks per step and agent,
the double integrator's recursion as equality rows; see :class:`QPSolver`). The
sparsity of every matrix is fixed per controller: the clarabel solver is built once
and each iteration only updates ``P``'s values, ``q`` and ``b``
(``DefaultSolver.update``). A step is taken with Armijo backtracking on the true
cost (the constraints are convex, so every point between two feasible iterates is
feasible); ``rho`` grows when the model's step does not decrease the cost and
shrinks after full steps. Because the gradient is exact, a fixed point is a KKT
point of the MPC problem (up to the optional separation constraints).

Anytime (``ctrl.budget`` with ``ctrl.anytime``): before each iteration after the
first, the solve stops and returns its current iterate (feasible, and the best so
far: accepted steps decrease the cost) when the budget left is under
:data:`FORECAST_MARGIN` times this call's mean iteration time.

Separation constraints (``separation=d_sep``, off by default so that the MPC is
the paper's potential-field MPC): linearised around ``a_k`` (``|D| >= u . D`` for a
unit ``u``, so the linear constraint is a convex inner approximation of the
separation constraint), for the pairs whose predicted distance at the start of the
solve comes within ``d_sep + reach`` at some step of the horizon (``reach``: twice
the distance an agent can travel relative to its current plan, so pairs that
cannot meet are pruned); an L1-penalised slack keeps every subproblem feasible
(the first predicted state does not depend on the accelerations).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, Protocol

import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray

from bbverify.robots.model import RobotParams

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.intp]

__all__ = ["QPSolver", "is_feasible", "solve_qp"]

#: Penalty (per unit of slack, on the normalised cost) of a violated linearised separation.
SLACK_PENALTY = 1e3
#: Further clarabel settings of the subproblems (name: value; none by default:
#: equilibration off, the faer solver, other regularisation were within noise of
#: the defaults per subproblem, measured at 12 and 20 agents).
SOLVER_SETTINGS: dict[str, Any] = {}
#: Each pair term's PSD block, times this, on each of its agents (2 majorises the
#: pair term, ``c (x - y)^2 <= 2 c x^2 + 2 c y^2``; 1 is its Hessian's diagonal
#: blocks, the default: measured at 20 agents over 30 stress steps, 361 instead of
#: 536 AC subproblems; coupling the pairs exactly in P instead gave 3 instead of 5
#: AC subproblems per call at 12 agents, each 5x dearer: clarabel's KKT fills in).
PAIR_FACTOR = 1.0
#: clarabel's gap and feasibility tolerances of each subproblem (1e-6 saves 10-20%
#: of the interior-point iterations; kept at 1e-7: with ftol 1e-4 as well the stress
#: scene moved from 9 to 48 rejections, and the tolerance alone was not measured on
#: the whole scene).
SUBPROBLEM_TOL = 1e-7


class _Weights(Protocol):
    lam: float
    w_t: float
    w_s: float
    w_d: float
    eps: float


class MPCProblem(Protocol):
    """What the QP solver reads of a controller (``bbverify.robots.mpc.MPCController``)."""

    params: RobotParams
    role: str
    weights: _Weights
    a_bound: float
    v_bound: float
    goals: FloatArray | None
    center: FloatArray
    max_iter: int
    ftol: float
    separation: float | None
    anytime: bool
    clock: Callable[[], float]
    _Mp: FloatArray
    _Mv: FloatArray
    _k: FloatArray
    _I: IntArray
    _J: IntArray
    _qp: Any

    def check_budget(self, iterate: FloatArray | None = None, *, keep_warm: bool = True) -> None:
        """Raise when the solve is past the controller's time budget."""
        ...

    def time_left(self) -> float:
        """Seconds left of the solve's budget (``inf`` without one)."""
        ...

    def cost(self, x: FloatArray, a: FloatArray) -> tuple[float, FloatArray]: ...


def _divergence_hessian(U: FloatArray, V: FloatArray, eps: float) -> FloatArray:
    """Hessian of ``1 - U.V / (|U| sqrt(|V|^2 + eps^2))`` in ``(U, V)``, shape ``(..., 4, 4)``.

    Closed form. With ``g = U.V``, ``a = |U|`` and ``b = sqrt(|V|^2 + eps^2)``, the
    gradient is ``(-V/(ab) + g U/(a^3 b), -U/(ab) + g V/(a b^3))`` and

        H_UU = (V U^T + U V^T + g I) / (a^3 b) - 3 g U U^T / (a^5 b)
        H_UV = -I/(ab) + V V^T/(a b^3) + U U^T/(a^3 b) - g U V^T/(a^3 b^3)
        H_VV = (U V^T + V U^T + g I) / (a b^3) - 3 g V V^T / (a b^5)

    (``a`` regularised as in the cost, ``sqrt(|U|^2 + 1e-12)``). A model only: its
    accuracy sets the convergence speed, never the fixed point.
    """
    a2 = np.sum(U * U, axis=-1) + 1e-12
    a = np.sqrt(a2)
    b2 = np.sum(V * V, axis=-1) + eps * eps
    b = np.sqrt(b2)
    g = np.sum(U * V, axis=-1)
    ab = (a * b)[..., None, None]
    ia2 = (1.0 / a2)[..., None, None]
    ib2 = (1.0 / b2)[..., None, None]
    gg = g[..., None, None]
    UU = U[..., :, None] * U[..., None, :]
    VV = V[..., :, None] * V[..., None, :]
    UV = U[..., :, None] * V[..., None, :]
    VU = np.swapaxes(UV, -1, -2)
    eye = np.eye(2)
    H = np.empty((*U.shape[:-1], 4, 4))
    H[..., :2, :2] = ((VU + UV + gg * eye) - 3.0 * gg * ia2 * UU) * ia2 / ab
    H[..., :2, 2:] = (-eye + VV * ib2 + UU * ia2 - gg * ia2 * ib2 * UV) / ab
    H[..., 2:, :2] = np.swapaxes(H[..., :2, 2:], -1, -2)
    H[..., 2:, 2:] = ((UV + VU + gg * eye) - 3.0 * gg * ib2 * VV) * ib2 / ab
    return H


def _psd_part(H: FloatArray) -> FloatArray:
    """The positive semi-definite part of symmetric matrices ``(..., m, m)``."""
    w, Q = np.linalg.eigh(H)
    return np.einsum("...ij,...j,...kj->...ik", Q, np.maximum(w, 0.0), Q)


class QPSolver:
    """The clarabel problem of one controller: fixed sparsity, values updated per iteration.

    Variables: the step ``d`` of the controller's flat accelerations ``a[t, i, k]``
    (``(T, n, 2)`` flattened, ``m = 2 T n`` of them), then the steps ``dp`` and ``dv``
    of the predicted positions and velocities (same order; lifted, see below), then
    one slack per separation row when separation constraints are on.

    The lifting: the cost's curvature lives on the predicted positions and
    velocities, one ``4 x 4`` block per step and agent, and ``dp``, ``dv`` follow
    ``d`` through the double integrator's recursion (``dv_t = dv_{t-1} + dt d_t``,
    ``dp_t = dp_{t-1} + dt dv_{t-1}``, equality rows). The QP is the same as with
    ``P = M^T W M`` on ``d`` alone (dense ``2T x 2T`` blocks per agent, velocity cones
    dense in time), but its KKT system is banded in time: clarabel's factorisation
    has no dense per-agent block to fill in (measured, 20 agents: see the README).
    """

    def __init__(self, ctrl: MPCProblem) -> None:
        import clarabel

        self.clarabel = clarabel
        n, T = ctrl.params.n_agents, ctrl.params.horizon
        self.n, self.T = n, T
        m = T * n * 2
        self.m = m
        self.scale = 1.0 / (T * n)
        self.ctrl = ctrl
        dt = ctrl.params.dt
        # P: the diagonal on d, then the upper triangle of each (t, i)'s 4 x 4 block
        # on (dp, dv)[t, i, :], local index 2 * alpha + k (alpha 0: p, 1: v).
        r4, c4 = np.triu_indices(4)
        self._r4, self._c4 = r4, c4
        base = 2 * np.arange(T * n)[:, None]  # (t n + i) * 2

        def lifted(local: IntArray) -> IntArray:
            return np.asarray(base + m + (local // 2)[None, :] * m + (local % 2)[None, :], dtype=np.intp)

        self._P_rows = np.concatenate([np.arange(m), lifted(r4).ravel()]).astype(np.intp)
        self._P_cols = np.concatenate([np.arange(m), lifted(c4).ravel()]).astype(np.intp)
        # Constant rows of A: acceleration cones (on d), velocity cones (on dv), then
        # the recursion's equality rows (zero cone).
        flat = np.arange(m).reshape(T, n, 2)
        P_of, V_of = m + flat, 2 * m + flat
        rows: list[IntArray] = []
        cols: list[IntArray] = []
        vals: list[FloatArray] = []
        cone = 3 * np.arange(T * n).reshape(T, n, 1) + 1 + np.arange(2)  # rows of a cone's vector part

        def add(r: IntArray, c: IntArray, v: float) -> None:
            rows.append(np.asarray(r, np.intp).ravel())
            cols.append(np.asarray(c, np.intp).ravel())
            vals.append(np.full(np.asarray(r).size, v))

        add(cone, flat, -1.0)  # s = (a_bound, a_k + d)
        add(3 * T * n + cone, V_of, -1.0)  # s = (v_bound, V_k + dv)
        eq_v = 6 * T * n + flat
        eq_p = 6 * T * n + m + flat
        add(eq_v, V_of, 1.0)
        add(eq_v[1:], V_of[:-1], -1.0)
        add(eq_v, flat, -dt)
        add(eq_p, P_of, 1.0)
        add(eq_p[1:], P_of[:-1], -1.0)
        add(eq_p[1:], V_of[:-1], -dt)
        self._cone_rows = 6 * T * n + 2 * m
        self._A_cone = (np.concatenate(rows), np.concatenate(cols), np.concatenate(vals))
        self._solver: Any = None
        self._pairs: tuple[IntArray, IntArray, IntArray] | None = None  # (t, i, j) of separation rows
        self._P_perm: IntArray | None = None
        self._A_perm: IntArray | None = None
        #: Interior-point iterations of clarabel over the controller's life.
        self.ip_iterations = 0
        #: clarabel's own solve time over the controller's life (seconds).
        self.solve_seconds = 0.0
        incidence = np.zeros((n, ctrl._I.size))
        incidence[ctrl._I, np.arange(ctrl._I.size)] = 1.0
        incidence[ctrl._J, np.arange(ctrl._J.size)] = 1.0
        self._incidence = incidence

    # --- model ------------------------------------------------------------------

    def hessian_values(self, x: FloatArray, a: FloatArray, rho: float) -> FloatArray:
        """Values of the convex model's Hessian (normalised), in ``_P_rows/_P_cols`` order;
        ``rho`` is the proximal weight."""
        ctrl, n, T = self.ctrl, self.n, self.T
        w = ctrl.weights
        P, V = _predict(ctrl, x, a)
        # W[t, i, alpha, k, beta, l]: curvature on (P if alpha = 0 else V)[t, i, k].
        W = np.zeros((T, n, 2, 2, 2, 2))
        if ctrl.role == "ac":
            W[:, :, 0, 0, 0, 0] += 2.0 * w.w_t
            W[:, :, 0, 1, 0, 1] += 2.0 * w.w_t
        else:
            Hd = _psd_part(_divergence_hessian(P - ctrl.center[None, None], V, w.eps)) * w.w_d
            W += Hd.reshape(T, n, 2, 2, 2, 2)
        D = P[:, ctrl._I] - P[:, ctrl._J]
        r2 = np.maximum(np.einsum("tpk,tpk->tp", D, D), 1e-9)
        # PSD part of the Hessian of w_s / |D|^2: 6 w_s / r^4 along D (the
        # perpendicular -2 w_s / r^4 is dropped); doubled onto each agent (majoriser).
        coef = PAIR_FACTOR * 6.0 * w.w_s / (r2 * r2 * r2)  # PAIR_FACTOR * 6 / r^4 * (D D^T / r^2)
        C = coef[:, :, None, None] * D[:, :, :, None] * D[:, :, None, :]
        # Each pair's block onto both of its agents: the unsigned incidence matrix
        # (n, pairs) times the blocks (a matmul; np.add.at was 3x dearer).
        Cp = np.matmul(self._incidence, C.reshape(T, -1, 4)).reshape(T, n, 2, 2)
        W[:, :, 0, :, 0, :] += Cp
        blocks = W.reshape(T * n, 4, 4)[:, self._r4, self._c4].ravel()
        return self.scale * np.concatenate([np.full(self.m, 2.0 * w.lam + rho), blocks])

    # --- clarabel -----------------------------------------------------------------

    def _separation_rows(self, x: FloatArray, a: FloatArray) -> tuple[IntArray, IntArray, IntArray]:
        """Pairs and steps (t >= 1, 0-based; t = 0 does not depend on ``a``) within reach."""
        ctrl = self.ctrl
        d_sep = float(ctrl.separation or 0.0)
        P, _ = _predict(ctrl, x, a)
        dist = np.hypot(*(P[:, ctrl._I] - P[:, ctrl._J]).transpose(2, 0, 1))  # (T, pairs)
        # How far a plan can move an agent from its current prediction by step t:
        # |dp_t| <= sum_s Mp[t, s] |da_s| <= 2 a_max sum_s Mp[t, s].
        reach = 2.0 * 2.0 * ctrl.params.a_max * ctrl._Mp.sum(axis=1)  # both agents
        near = dist < d_sep + reach[:, None]
        near[0] = False
        t, p = np.nonzero(near)
        return t.astype(np.intp), ctrl._I[p].astype(np.intp), ctrl._J[p].astype(np.intp)

    def _build(self, pairs: tuple[IntArray, IntArray, IntArray]) -> None:
        n, T, m = self.n, self.T, self.m
        t, i, j = pairs
        ns = t.size
        nx = 3 * m  # d, dp, dv
        nv = nx + ns
        # P: the model's blocks, then a zero diagonal for the slacks (kept explicit so
        # that the pattern never changes).
        rows = np.concatenate([self._P_rows, np.arange(nx, nv)])
        cols = np.concatenate([self._P_cols, np.arange(nx, nv)])
        self._P_shape = (nv, nv)
        self._P_perm = _csc_order(rows, cols, self._P_shape)
        self._P_rc = (rows, cols)
        # A: cones (constant) + separation rows (values change) + slack >= 0 rows.
        ar, ac, av = self._A_cone
        sep_r, sep_c = [], []
        for q in range(ns):
            for s_ in range(t[q]):
                for kk in range(2):
                    sep_r.extend([q, q])
                    sep_c.extend([(s_ * n + i[q]) * 2 + kk, (s_ * n + j[q]) * 2 + kk])
        sep_r_arr = np.asarray(sep_r, dtype=np.intp)
        sep_c_arr = np.asarray(sep_c, dtype=np.intp)
        base = self._cone_rows
        rows_a = np.concatenate([ar, base + sep_r_arr, base + np.arange(ns), base + ns + np.arange(ns)])
        cols_a = np.concatenate([ac, sep_c_arr, nx + np.arange(ns), nx + np.arange(ns)])
        self._A_shape = (base + 2 * ns, nv)
        self._A_perm = _csc_order(rows_a, cols_a, self._A_shape)
        self._A_rc = (rows_a, cols_a)
        self._A_fixed = (av, -np.ones(ns), -np.ones(ns))
        self._sep_rc = (sep_r_arr, sep_c_arr)
        self._pairs = pairs
        cones = [self.clarabel.SecondOrderConeT(3)] * (2 * T * n) + [self.clarabel.ZeroConeT(2 * m)]
        if ns:
            cones.append(self.clarabel.NonnegativeConeT(2 * ns))
        self._cones = cones
        self._solver = None

    def _A_values(self, x: FloatArray, a: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Values of A (CSC order) and the separation part of b at iterate ``a``."""
        ctrl = self.ctrl
        assert self._pairs is not None
        t, i, j = self._pairs
        ns = t.size
        av, sl1, sl2 = self._A_fixed
        if ns == 0:
            return av[self._A_perm], np.zeros(0)
        d_sep = float(ctrl.separation or 0.0)
        P, _ = _predict(ctrl, x, a)
        D = P[t, i] - P[t, j]
        u = D / np.maximum(np.hypot(D[:, 0], D[:, 1]), 1e-9)[:, None]
        # Row q: -u . (dP_i - dP_j) - s_q <= u . D - d_sep,  dP_{t} = sum_s Mp[t, s] da_s.
        sep_r, sep_c = self._sep_rc
        kk = sep_c % 2
        s_ = sep_c // (2 * self.n)
        agent = (sep_c // 2) % self.n
        sign = np.where(agent == i[sep_r], 1.0, -1.0)
        vals = -sign * u[sep_r, kk] * ctrl._Mp[t[sep_r], s_]
        allv = np.concatenate([av, vals, sl1, sl2])
        b_sep = np.concatenate([np.einsum("qk,qk->q", u, D) - d_sep, np.zeros(ns)])
        return allv[self._A_perm], b_sep

    def solve_step(
        self, x: FloatArray, a: FloatArray, grad: FloatArray, rho: float
    ) -> FloatArray | None:
        """The step ``d`` of the subproblem at iterate ``a`` (None if clarabel fails)."""
        ctrl, m = self.ctrl, self.m
        assert self._pairs is not None
        assert self._P_perm is not None
        ns = self._pairs[0].size
        hv = np.concatenate([self.hessian_values(x, a, rho), np.zeros(ns)])[self._P_perm]
        q = np.concatenate([self.scale * grad, np.zeros(2 * m), np.full(ns, SLACK_PENALTY * self.scale)])
        _, V = _predict(ctrl, x, a)
        a3 = a.reshape(self.T, self.n, 2)
        b_acc = np.concatenate([np.full((self.T, self.n, 1), ctrl.a_bound), a3], axis=2).ravel()
        b_vel = np.concatenate([np.full((self.T, self.n, 1), ctrl.v_bound), V], axis=2).ravel()
        av, b_sep = self._A_values(x, a)
        b = np.concatenate([b_acc, b_vel, np.zeros(2 * m), b_sep])
        solver = self._solver
        if solver is None:
            Pm = sp.csc_matrix((hv, *_csc_indices(self._P_perm, self._P_rc, self._P_shape)), shape=self._P_shape)
            Am = sp.csc_matrix((av, *_csc_indices(self._A_perm, self._A_rc, self._A_shape)), shape=self._A_shape)
            settings = self.clarabel.DefaultSettings()
            settings.verbose = False
            settings.presolve_enable = False
            settings.tol_gap_abs = SUBPROBLEM_TOL
            settings.tol_gap_rel = SUBPROBLEM_TOL
            settings.tol_feas = SUBPROBLEM_TOL
            # Iterative refinement roughly doubles each solve here (measured, 12
            # agents: 41 vs 75 ms under load, solutions equal to 3e-9); a subproblem
            # that fails without it only raises rho.
            settings.iterative_refinement_enable = False
            settings.max_threads = 1
            for key, value in SOLVER_SETTINGS.items():
                setattr(settings, key, value)
            self._Pm, self._Am = Pm, Am
            solver = self.clarabel.DefaultSolver(Pm, q, Am, b, self._cones, settings)
            self._solver = solver
        else:
            solver.update(P=hv, q=q, A=av, b=b)
        sol = solver.solve()
        self.ip_iterations += int(sol.iterations)
        self.solve_seconds += float(sol.solve_time)
        status = str(sol.status)
        if not status.startswith(("Solved", "AlmostSolved")):
            return None
        sx = np.asarray(sol.x, dtype=np.float64)
        d = sx[:m]
        #: The separation slacks of the last subproblem (zeros when none).
        self.last_slack = sx[3 * m:]
        return d if np.all(np.isfinite(d)) else None

    def prepare(self, x: FloatArray, a: FloatArray) -> None:
        """Choose the separation rows for this solve (rebuilding clarabel's problem only
        when they change)."""
        pairs: tuple[IntArray, IntArray, IntArray]
        if self.ctrl.separation is None:
            pairs = (np.zeros(0, np.intp), np.zeros(0, np.intp), np.zeros(0, np.intp))
        else:
            pairs = self._separation_rows(x, a)
        old = self._pairs
        if old is None or any(p.shape != o.shape or not np.array_equal(p, o) for p, o in zip(pairs, old)):
            self._build(pairs)

    @property
    def separation_rows(self) -> tuple[IntArray, IntArray, IntArray]:
        """``(t, i, j)`` of the linearised separation constraints of the last solve (``t`` 0-based)."""
        if self._pairs is None:
            empty = np.zeros(0, np.intp)
            return empty, empty, empty
        return self._pairs


def _csc_order(rows: IntArray, cols: IntArray, shape: tuple[int, int]) -> IntArray:
    """The permutation that sorts COO entries into CSC order (column, then row)."""
    return np.lexsort((rows, cols)).astype(np.intp)


def _csc_indices(
    perm: IntArray, rc: tuple[IntArray, IntArray], shape: tuple[int, int]
) -> tuple[IntArray, IntArray]:
    rows, cols = rc
    r, c = rows[perm], cols[perm]
    indptr = np.zeros(shape[1] + 1, dtype=np.intp)
    np.add.at(indptr, c + 1, 1)
    return r.astype(np.intp), np.cumsum(indptr).astype(np.intp)


def _predict(ctrl: MPCProblem, x: FloatArray, a_flat: FloatArray) -> tuple[FloatArray, FloatArray]:
    n, T = ctrl.params.n_agents, ctrl.params.horizon
    a = a_flat.reshape(T, n, 2)
    agents = x.reshape(n, 4)
    P0, V0 = agents[:, :2], agents[:, 2:]
    P = P0[None] + ctrl._k[:, None, None] * V0[None] + np.einsum("ts,snk->tnk", ctrl._Mp, a)
    V = V0[None] + np.einsum("ts,snk->tnk", ctrl._Mv, a)
    return P, V


def is_feasible(ctrl: MPCProblem, x: FloatArray, a: FloatArray, tol: float = 1e-9) -> bool:
    """Whether ``a`` meets the controller's acceleration and speed bounds."""
    _, V = _predict(ctrl, x, a)
    an = np.hypot(*a.reshape(-1, 2).T)
    vn = np.hypot(*V.reshape(-1, 2).T)
    return bool(np.all(an <= ctrl.a_bound + tol) and np.all(vn <= ctrl.v_bound + tol))


#: ``solve_qp``'s status of a solve cut short by its budget (``mpc.CUT_SHORT``).
CUT_SHORT = 10
#: Margin of the anytime forecast: the next iteration is started only when the
#: budget has this many times the estimated iteration time left.
FORECAST_MARGIN = 1.5


def solve_qp(ctrl: MPCProblem, x: FloatArray, guess: FloatArray) -> tuple[FloatArray, int, int, str]:
    """Run at most ``ctrl.max_iter`` sequential QP iterations from ``guess``.

    Returns ``(a, iterations, status, message)`` with status 0 (converged), 9
    (iteration limit), 4 (the subproblem failed) or :data:`CUT_SHORT` (anytime:
    the budget would not fit the next iteration, so the current iterate, feasible
    and the best so far, is returned). The forecast is a running estimate of one
    iteration's time (subproblem and line search) in this call, times
    :data:`FORECAST_MARGIN`; the first iteration always runs (the hard deadline
    of the call that uses the plan keeps a margin for it). Without a feasible iterate (an infeasible warm start
    before its first step), or with ``ctrl.anytime`` off, a solve past its budget
    raises ``MPCBudgetExceeded`` as before.
    """
    if ctrl._qp is None:
        ctrl._qp = QPSolver(ctrl)
    qp: QPSolver = ctrl._qp
    a = guess.copy()
    qp.prepare(x, a)
    feasible = is_feasible(ctrl, x, a)
    f, grad = ctrl.cost(x, a)
    f += _separation_penalty(qp, x, a)
    rho = 0.0
    status, message = 9, "iteration limit reached"
    it = 0
    spent = 0.0  # seconds of this call's iterations so far
    for it in range(1, ctrl.max_iter + 1):
        began = ctrl.clock()
        # The forecast uses this call's iterations only: an estimate carried across
        # calls that once grew past the budget (one slow iteration under load) would
        # cut every later call before its first iteration, for good.
        if feasible and ctrl.anytime:
            if it > 1 and ctrl.time_left() < FORECAST_MARGIN * spent / (it - 1):
                return a, it - 1, CUT_SHORT, "budget: best feasible iterate"
        else:
            ctrl.check_budget(a)  # no feasible iterate to return: past the budget, raise
        step = _iterate(ctrl, qp, x, a, f, grad, rho, feasible)
        spent += ctrl.clock() - began
        rho = step.rho
        if step.status is not None:
            status, message = step.status, step.message
            break
        if step.a is None:
            continue
        a, f, grad, feasible = step.a, step.f, step.grad, True
        if step.converged:
            status, message = 0, "converged"
            break
    return a, it, status, message


class _Step:
    """The outcome of one iteration of :func:`solve_qp`."""

    __slots__ = ("a", "converged", "f", "grad", "message", "rho", "status")

    def __init__(self, rho: float, a: FloatArray | None = None, f: float = 0.0,
                 grad: FloatArray | None = None, converged: bool = False,
                 status: int | None = None, message: str = "") -> None:
        self.rho, self.a, self.f, self.grad = rho, a, f, grad
        self.converged, self.status, self.message = converged, status, message


def _iterate(ctrl: MPCProblem, qp: QPSolver, x: FloatArray, a: FloatArray, f: float,
             grad: FloatArray, rho: float, feasible: bool) -> _Step:
    """One sequential-QP iteration from ``a``: the subproblem, the line search, the
    proximal weight's update and the stopping test."""
    d = qp.solve_step(x, a, grad, rho)
    if d is None:
        rho = max(10.0 * rho, 1.0)
        if rho > 1e6:
            return _Step(rho, status=4, message="convex subproblem failed")
        return _Step(rho)
    slope = float(grad @ d)
    tau = 1.0
    accepted = False
    for _ in range(6):
        new = a + tau * d
        f_new, g_new = ctrl.cost(x, new)
        f_new += _separation_penalty(qp, x, new)
        # An infeasible start (the BC's warm start from another state) takes the
        # first full step: it lands inside the bounds.
        if not feasible or f_new <= f + 1e-4 * tau * min(slope, 0.0):
            accepted = True
            break
        tau *= 0.5
    if not accepted:
        rho = max(10.0 * rho, 1.0)
        if float(np.max(np.abs(d))) < 1e-6 or rho > 1e6:
            return _Step(rho, status=0, message="converged (no further decrease)")
        return _Step(rho)
    if tau == 1.0 and feasible:
        # The model drops the potential's negative curvature and majorises the
        # pair terms, so it is conservative: try longer steps along d while they
        # stay inside the bounds and keep decreasing the true cost.
        for _ in range(3):
            longer = a + 2.0 * tau * d
            if not is_feasible(ctrl, x, longer):
                break
            f_long, g_long = ctrl.cost(x, longer)
            f_long += _separation_penalty(qp, x, longer)
            if f_long >= f_new:
                break
            tau *= 2.0
            new, f_new, g_new = longer, f_long, g_long
    improvement = f - f_new
    step = tau * float(np.max(np.abs(d)))
    # The proximal weight: relaxed after full steps, raised after short ones.
    rho = rho / 4.0 if tau >= 1.0 else max(rho, 1e-2) * 2.0
    # Relative to the normalised cost: on the crowded crossing states the iterates
    # creep along the active speed bounds (the majoriser overcharges agents moving
    # together) by 1e-4 of the cost per step for ~80 steps; an absolute ftol
    # waited for all of them (12 agents: 9 rejections, 12 / 12 targets either way,
    # whole-step median 213 vs 602 ms).
    converged = feasible and (
        step < 1e-4 or improvement * qp.scale < ctrl.ftol * max(1.0, abs(f_new) * qp.scale))
    return _Step(rho, new, f_new, g_new, converged)


def _separation_penalty(qp: QPSolver, x: FloatArray, a: FloatArray) -> float:
    """The exact L1 penalty of the (true, not linearised) separation shortfall on the
    constrained rows, in the cost's units (so that line searches see the constraints)."""
    ctrl = qp.ctrl
    t, i, j = qp.separation_rows
    if ctrl.separation is None or t.size == 0:
        return 0.0
    P, _ = _predict(ctrl, x, a)
    dist = np.hypot(*(P[t, i] - P[t, j]).T)
    return SLACK_PENALTY * float(np.sum(np.maximum(ctrl.separation - dist, 0.0)))
