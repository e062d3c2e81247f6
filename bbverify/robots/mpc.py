"""Centralised MPC controllers of the robot case study (untrusted).

Both controllers solve Mehmood et al.'s problem (section 3.1, eq. for the
centralised MPC) over horizon T,

    min over a_0..a_{T-1} of  sum_{k=1..T} J(x_k) + lambda sum_{t} |a_t|^2
    s.t. |a_{t,i}| <= a_max, |v_{k,i}| <= v_max,

with the predicted states ``x_k`` of the double integrator, and

* AC: ``J_ac = w_s sum_{i<j} 1/|p_i - p_j|^2 + w_t sum_i |p_i - r_i|^2``;
* BC: ``J_bc = w_s sum_{i<j} 1/|p_i - p_j|^2 + w_d sum_i (1 - cos angle(p_i - c, v_i))``.

The paper does not publish ``w_s, w_t, w_d, lambda``; ours are in
:class:`MPCWeights` (chosen so that the paper's qualitative behaviour appears: the
AC reaches the targets, the potential field alone does not guarantee separation,
and an iteration-capped BC produces unsafe sequences). The cost at ``v = 0`` of the
divergence term is undefined; we use ``|v|_eps = sqrt(|v|^2 + eps^2)``.

The solver is scipy's SLSQP with analytic gradients and constraint Jacobians
(``solver="slsqp"``, the default), a sequential convex QP on clarabel's native API
(``solver="qp"``, :mod:`bbverify.robots.qp_mpc`: exact gradient, convex model of the
Hessian, matrices built once and updated in place; optional linearised separation
constraints, ``separation=``), or sequential convex programming with cvxpy
(``solver="scp"``); ``benchmarks/bench_robots.py`` compares them. The iteration
cap ``max_iter`` gives the paper's unsafe variants: SLSQP stops early and its
current iterate is used. Each call warm-starts from the previous solution shifted
by one step. The optimiser works with bounds shrunk by ``bound_margin`` and the
returned accelerations are saturated to ``|a_i| <= a_max``, so a command never
violates the acceleration bound by a rounding error.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from bbverify.errors import InvalidArgument
from bbverify.robots.model import RobotParams, agent_view

__all__ = ["CUT_SHORT", "SOLVERS", "MPCBudgetExceeded", "MPCController", "MPCWeights", "SolveInfo"]

#: The MPC solvers: the sequential convex QP on clarabel's native API, SLSQP, and the
#: cvxpy + clarabel SCP.
SOLVERS = ("qp", "slsqp", "scp")

FloatArray = NDArray[np.float64]

#: ``SolveInfo.status`` of an anytime solve cut short by its budget (the QP and
#: SLSQP): the plan is the best feasible iterate found in time.
CUT_SHORT = 10

# One BLAS thread for the SLSQP solves (issue 16): its subproblems are a few hundred
# variables, and multi-threaded OpenBLAS makes them 10-20x slower on a loaded 2-core
# machine (the threads spin and wait for each other). threadpoolctl's controller is
# built once (a fresh threadpool_limits() rescans the loaded libraries: ~25 ms under
# load, against 0.4 ms for controller.limit()); the pin is reference-counted so that
# overlapping solves (an abandoned late LBC thread and the next AC) never restore the
# original count under each other.
_BLAS_LOCK = threading.Lock()
_BLAS_STATE: dict[str, Any] = {"depth": 0, "limiter": None, "controller": None}


class MPCBudgetExceeded(TimeoutError):
    """A solve ran past the controller's ``budget`` and stopped (no plan).

    The architecture's deadline already discards a late answer; the solver watching
    the same budget makes an abandoned call stop at its next cost evaluation instead
    of solving on in a thread nobody waits for (late solves would pile up and steal
    the cores from the next steps).
    """


@contextmanager
def _one_blas_thread() -> Iterator[None]:
    from threadpoolctl import ThreadpoolController

    with _BLAS_LOCK:
        if _BLAS_STATE["controller"] is None:
            _BLAS_STATE["controller"] = ThreadpoolController()
        if _BLAS_STATE["depth"] == 0:
            _BLAS_STATE["limiter"] = _BLAS_STATE["controller"].limit(limits=1, user_api="blas")
        _BLAS_STATE["depth"] += 1
    try:
        yield
    finally:
        with _BLAS_LOCK:
            _BLAS_STATE["depth"] -= 1
            if _BLAS_STATE["depth"] == 0 and _BLAS_STATE["limiter"] is not None:
                _BLAS_STATE["limiter"].restore_original_limits()
                _BLAS_STATE["limiter"] = None


@dataclass(frozen=True)
class MPCWeights:
    """Cost weights (the paper leaves them unpublished; these are ours).

    Attributes
    ----------
    w_s
        Separation (potential field) weight.
    w_t
        Target-seeking weight (AC).
    w_d
        Radial divergence weight (BC).
    lam
        Input penalty lambda.
    eps
        Speed regularisation of the divergence term (m/s).
    """

    w_s: float = 20.0
    w_t: float = 1.0
    w_d: float = 20.0
    lam: float = 1.0
    eps: float = 0.05

    def __post_init__(self) -> None:
        for name in ("w_s", "w_t", "w_d", "lam", "eps"):
            value = getattr(self, name)
            if not np.isfinite(value) or value < 0:
                raise InvalidArgument(f"{name}: expected a finite number >= 0, got {value!r}")


@dataclass(frozen=True)
class SolveInfo:
    """What the last solve did: iterations, status, cost, seconds, and whether the
    budget cut it short (``cut_short``: the plan is the best feasible iterate found
    in time, status :data:`CUT_SHORT`)."""

    iterations: int
    status: int
    message: str
    cost: float
    seconds: float
    cut_short: bool = False


class MPCController:
    """Centralised MPC for the AC (``role="ac"``) or the BC (``role="bc"``).

    Parameters
    ----------
    params
        Scene parameters (dt, bounds, horizon, number of agents).
    role
        ``"ac"`` (target seeking; :meth:`__call__` returns the first command) or
        ``"bc"`` (radial divergence; :meth:`__call__` returns the whole sequence).
    goals
        The targets ``r_i``, shape ``(n, 2)`` (AC only).
    center
        The centre ``c`` of the divergence term (BC; default the origin).
    weights
        Cost weights.
    max_iter
        Iteration cap of the optimiser (small values give the unsafe variants).
    solver
        ``"slsqp"`` (default), ``"qp"`` (sequential convex QP, clarabel's native API;
        ``max_iter`` counts its subproblems) or ``"scp"`` (sequential convex
        programming with cvxpy and clarabel).
    bound_margin
        Relative shrink of ``a_max`` and ``v_max`` inside the optimiser.
    seed
        Seed of the tiny perturbation of the very first initial guess (it breaks the
        exact symmetry of the start, as a real solver's rounding would).
    ftol
        SLSQP's stopping tolerance on the normalised cost (cost / (T n)); 1e-5 gives
        the same costs as 1e-7 to about 1e-4 relative, 1.5-2x faster (measured).
        The QP stops when a step improves the normalised cost by less than
        ``ftol * max(1, normalised cost)``.
    budget
        Seconds one :meth:`plan` may take (None, the default: no limit). With
        ``anytime`` (the default) the QP stops before an iteration that its running
        estimate says would end past the budget, and SLSQP at its first cost
        evaluation past it; both return their best *feasible* iterate (the last
        accepted one: the iterates decrease the cost once feasible) and mark the solve
        ``cut_short``. Without a feasible iterate, or with ``anytime=False``, or with
        the SCP, a solve past its budget raises :class:`MPCBudgetExceeded`.
    anytime
        Return the best feasible iterate when the budget runs out (see ``budget``).
    clock
        The clock the budget is measured on (default ``time.perf_counter``; tests
        inject a fake one).
    separation
        ``solver="qp"`` only: keep every pair at least this far apart at the
        predicted steps, as linearised constraints with L1-penalised slacks, for the
        pairs within reach over the horizon (None, the default: the paper's
        potential-field MPC, no such constraints).

    Examples
    --------
    >>> from bbverify.robots.model import RobotParams, initial_state, targets
    >>> p = RobotParams(n_agents=3, horizon=4)
    >>> ac = MPCController(p, "ac", goals=targets(p))
    >>> a = ac(initial_state(p))
    >>> a.shape, bool(np.all(np.hypot(*a.reshape(3, 2).T) <= p.a_max))
    ((6,), True)
    """

    def __init__(
        self,
        params: RobotParams,
        role: str,
        *,
        goals: FloatArray | None = None,
        center: FloatArray | None = None,
        weights: MPCWeights = MPCWeights(),
        max_iter: int = 100,
        solver: str = "slsqp",
        bound_margin: float = 0.01,
        seed: int | None = 0,
        ftol: float = 1e-5,
        budget: float | None = None,
        separation: float | None = None,
        anytime: bool = True,
        clock: Callable[[], float] = time.perf_counter,
    ) -> None:
        if role not in ("ac", "bc"):
            raise InvalidArgument(f"role: expected 'ac' or 'bc', got {role!r}")
        if solver not in SOLVERS:
            raise InvalidArgument(f"solver: expected one of {', '.join(SOLVERS)}, got {solver!r}")
        if separation is not None and not (np.isfinite(separation) and separation > 0):
            raise InvalidArgument(f"separation: expected None or a finite number > 0, got {separation!r}")
        if separation is not None and solver != "qp":
            raise InvalidArgument(f"separation: linearised separation constraints need solver='qp', got {solver!r}")
        if budget is not None and not (np.isfinite(budget) and budget > 0):
            raise InvalidArgument(f"budget: expected None or a finite number > 0 (seconds), got {budget!r}")
        if int(max_iter) != max_iter or max_iter < 1:
            raise InvalidArgument(f"max_iter: expected an integer >= 1, got {max_iter!r}")
        if not 0 <= bound_margin < 0.5:
            raise InvalidArgument(f"bound_margin: expected a number in [0, 0.5), got {bound_margin!r}")
        n, T = params.n_agents, params.horizon
        if role == "ac":
            if goals is None:
                raise InvalidArgument("goals: the AC needs the targets, shape (n, 2)")
            goals = np.asarray(goals, dtype=np.float64)
            if goals.shape != (n, 2) or not np.all(np.isfinite(goals)):
                raise InvalidArgument(f"goals: expected a finite array of shape ({n}, 2), got shape {goals.shape}")
        self.params = params
        self.role = role
        self.goals = goals
        self.center = np.zeros(2) if center is None else np.asarray(center, dtype=np.float64).reshape(2)
        self.weights = weights
        self.max_iter = int(max_iter)
        self.solver = solver
        self.budget = None if budget is None else float(budget)
        self.anytime = bool(anytime)
        self.clock = clock
        self._ends_at = float("inf")
        self.a_bound = params.a_max * (1 - bound_margin)
        self.v_bound = params.v_max * (1 - bound_margin)
        dt = params.dt
        t = np.arange(T)
        # Predicted x_k for k = 1..T (row k-1): v_k = v0 + dt sum_{s<k} a_s and
        # p_k = p0 + k dt v0 + dt^2 sum_{s<k} (k-1-s) a_s.
        self._Mv = dt * (t[None, :] <= t[:, None]).astype(float)
        self._Mp = dt * dt * np.clip(t[:, None] - t[None, :], 0, None).astype(float)
        self._k = dt * (t + 1.0)
        self._I, self._J = np.triu_indices(n, k=1)
        self._rng = np.random.default_rng(seed)
        self._warm: FloatArray | None = None
        self.last_info: SolveInfo | None = None
        self.last_plan: FloatArray | None = None
        self._scp: Any = None
        self._qp: Any = None
        self.separation = None if separation is None else float(separation)
        if not (np.isfinite(ftol) and ftol > 0):
            raise InvalidArgument(f"ftol: expected a finite number > 0, got {ftol!r}")
        self.ftol = float(ftol)

    # --- prediction and cost -------------------------------------------------

    def predict(self, x: FloatArray, a: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Predicted positions and velocities ``(T, n, 2)`` for accelerations ``a (T, n, 2)``."""
        P0, V0 = agent_view(x, self.params.n_agents)
        P = P0[None] + self._k[:, None, None] * V0[None] + np.einsum("ts,snk->tnk", self._Mp, a)
        V = V0[None] + np.einsum("ts,snk->tnk", self._Mv, a)
        return P, V

    def cost(self, x: FloatArray, a_flat: FloatArray) -> tuple[float, FloatArray]:
        """The MPC cost and its gradient with respect to the flat accelerations."""
        n, T = self.params.n_agents, self.params.horizon
        w = self.weights
        a = a_flat.reshape(T, n, 2)
        P, V = self.predict(x, a)
        D = P[:, self._I] - P[:, self._J]  # (T, pairs, 2)
        r2 = np.einsum("tpk,tpk->tp", D, D)
        r2 = np.maximum(r2, 1e-9)
        inv = 1.0 / r2
        f = w.w_s * float(inv.sum()) + w.lam * float(np.einsum("tnk,tnk->", a, a))
        g_pair = (-2.0 * w.w_s) * D * (inv * inv)[:, :, None]
        gP = np.zeros_like(P)
        np.add.at(gP, (slice(None), self._I), g_pair)
        np.add.at(gP, (slice(None), self._J), -g_pair)
        gV = np.zeros_like(V)
        if self.role == "ac":
            E = P - self.goals[None]
            f += w.w_t * float(np.einsum("tnk,tnk->", E, E))
            gP += 2.0 * w.w_t * E
        else:
            U = P - self.center[None, None]
            nu = np.sqrt(np.einsum("tnk,tnk->tn", U, U) + 1e-12)
            nv = np.sqrt(np.einsum("tnk,tnk->tn", V, V) + w.eps ** 2)
            g = np.einsum("tnk,tnk->tn", U, V)
            cosang = g / (nu * nv)
            f += w.w_d * float(np.sum(1.0 - cosang))
            gP += -w.w_d * (V / (nu * nv)[..., None] - (g / (nu ** 3 * nv))[..., None] * U)
            gV += -w.w_d * (U / (nu * nv)[..., None] - (g / (nu * nv ** 3))[..., None] * V)
        grad = (
            np.einsum("ts,tnk->snk", self._Mp, gP)
            + np.einsum("ts,tnk->snk", self._Mv, gV)
            + 2.0 * w.lam * a
        )
        return f, grad.reshape(-1)

    def _constraints(self, x: FloatArray) -> list[dict[str, Any]]:
        n, T = self.params.n_agents, self.params.horizon
        a2 = self.a_bound ** 2
        v2 = self.v_bound ** 2
        _, V0 = agent_view(x, n)
        Mv = self._Mv
        eye_n = np.eye(n)

        def acc(a_flat: FloatArray) -> FloatArray:
            a = a_flat.reshape(T, n, 2)
            return (a2 - np.einsum("tnk,tnk->tn", a, a)).reshape(-1)

        def acc_jac(a_flat: FloatArray) -> FloatArray:
            a = a_flat.reshape(T, n, 2)
            jac = np.zeros((T, n, T, n, 2))
            tt, ii = np.meshgrid(np.arange(T), np.arange(n), indexing="ij")
            jac[tt, ii, tt, ii, :] = -2.0 * a
            return jac.reshape(T * n, T * n * 2)

        def vel(a_flat: FloatArray) -> FloatArray:
            V = V0[None] + np.einsum("ts,snk->tnk", Mv, a_flat.reshape(T, n, 2))
            return (v2 - np.einsum("tnk,tnk->tn", V, V)).reshape(-1)

        def vel_jac(a_flat: FloatArray) -> FloatArray:
            V = V0[None] + np.einsum("ts,snk->tnk", Mv, a_flat.reshape(T, n, 2))
            jac = -2.0 * np.einsum("ts,ij,tik->tisjk", Mv, eye_n, V)
            return jac.reshape(T * n, T * n * 2)

        return [
            {"type": "ineq", "fun": acc, "jac": acc_jac},
            {"type": "ineq", "fun": vel, "jac": vel_jac},
        ]

    # --- solving ---------------------------------------------------------------

    def _initial_guess(self) -> FloatArray:
        n, T = self.params.n_agents, self.params.horizon
        if self._warm is None:
            return self._rng.normal(0.0, 1e-3, T * n * 2)
        prev = self._warm.reshape(T, n, 2)
        guess = np.concatenate([prev[1:], np.zeros((1, n, 2))])
        return guess.reshape(-1)

    def plan(self, x: FloatArray) -> FloatArray:
        """Solve from ``x``; return the planned accelerations, shape ``(T, 2n)``.

        Every command is saturated to ``|a_i| <= a_max``.
        """
        n, T = self.params.n_agents, self.params.horizon
        x = np.asarray(x, dtype=np.float64)
        if x.shape != (4 * n,) or not np.all(np.isfinite(x)):
            raise InvalidArgument(f"x: expected a finite state of shape ({4 * n},), got shape {x.shape}")
        start = self.clock()
        self._ends_at = float("inf") if self.budget is None else start + self.budget
        guess = self._initial_guess()
        if self.solver == "slsqp":
            sol, iters, status, msg = self._solve_slsqp(x, guess)
        elif self.solver == "qp":
            from bbverify.robots.qp_mpc import solve_qp

            with _one_blas_thread():
                sol, iters, status, msg = solve_qp(self, x, guess)
        else:
            sol, iters, status, msg = self._solve_scp(x, guess)
        if not np.all(np.isfinite(sol)):
            sol = np.zeros_like(guess)
            status, msg = -1, "non-finite solution replaced by zeros"
        self._warm = sol.copy()
        a = sol.reshape(T, n, 2)
        norms = np.hypot(a[..., 0], a[..., 1])
        scale = np.minimum(1.0, self.params.a_max * (1 - 1e-9) / np.maximum(norms, 1e-300))
        a = a * scale[..., None]
        cost = self.cost(x, a.reshape(-1))[0]
        self.last_info = SolveInfo(iters, status, msg, cost, self.clock() - start, status == CUT_SHORT)
        self.last_plan = a.reshape(T, 2 * n)
        return self.last_plan

    def _solve_slsqp(self, x: FloatArray, guess: FloatArray) -> tuple[FloatArray, int, int, str]:
        from scipy.optimize import minimize

        # The cost grows with T n (and with the squared distances to the targets);
        # SLSQP's ftol is absolute, so the objective is normalised by T n.
        scale = 1.0 / (self.params.horizon * self.params.n_agents)

        # SLSQP's iterates (after each major iteration) for the anytime return; the
        # last feasible one is the best so far (SLSQP's merit function decreases, so
        # among feasible iterates the cost does too, up to its line search).
        accepted: dict[str, Any] = {"x": None, "nit": 0}

        def fun(a: FloatArray) -> tuple[float, FloatArray]:
            self.check_budget(a, keep_warm=not self._has_feasible(accepted))
            f, g = self.cost(x, a)
            return f * scale, g * scale

        def callback(a: FloatArray) -> None:
            accepted["nit"] += 1
            if self._feasible(x, a):
                accepted["x"] = np.array(a, dtype=np.float64)

        if self._feasible(x, guess):
            accepted["x"] = guess.copy()
        try:
            with _one_blas_thread():
                res = minimize(
                    fun, guess, jac=True, method="SLSQP", constraints=self._constraints(x),
                    options={"maxiter": self.max_iter, "ftol": self.ftol}, callback=callback,
                )
        except MPCBudgetExceeded:
            if not self._has_feasible(accepted):
                raise
            return accepted["x"], int(accepted["nit"]), CUT_SHORT, "budget: best feasible iterate"
        return np.asarray(res.x, dtype=np.float64), int(res.nit), int(res.status), str(res.message)

    def _has_feasible(self, accepted: dict[str, Any]) -> bool:
        return self.anytime and accepted["x"] is not None

    def _feasible(self, x: FloatArray, a: FloatArray, tol: float = 1e-9) -> bool:
        """Whether the flat accelerations ``a`` meet the optimiser's acceleration and
        speed bounds from ``x``."""
        n, T = self.params.n_agents, self.params.horizon
        a3 = np.asarray(a, dtype=np.float64).reshape(T, n, 2)
        _, V = self.predict(x, a3)
        return bool(np.all(np.einsum("tnk,tnk->tn", a3, a3) <= (self.a_bound + tol) ** 2)
                    and np.all(np.einsum("tnk,tnk->tn", V, V) <= (self.v_bound + tol) ** 2))

    def _solve_scp(self, x: FloatArray, guess: FloatArray) -> tuple[FloatArray, int, int, str]:
        from bbverify.robots._scp import solve_scp

        return solve_scp(self, x, guess)

    def time_left(self) -> float:
        """Seconds left of the current solve's budget (``inf`` without a budget)."""
        return self._ends_at - self.clock()

    def check_budget(self, iterate: FloatArray | None = None, *, keep_warm: bool = True) -> None:
        """Raise :class:`MPCBudgetExceeded` when the current solve is past its budget.

        The solver's current ``iterate`` (when given and finite, and ``keep_warm``)
        becomes the next call's warm start, so a solve cut short still hands its
        progress on: without it, a BC that misses its deadline once starts the next
        call cold, misses again, and never catches up.
        """
        if self.clock() > self._ends_at:
            if keep_warm and iterate is not None and np.all(np.isfinite(iterate)):
                self._warm = np.array(iterate, dtype=np.float64)
            raise MPCBudgetExceeded(f"MPCController({self.role}): solve past its budget of {self.budget} s")

    def __call__(self, x: FloatArray) -> FloatArray:
        """AC: the first command ``(2n,)``; BC: the whole sequence ``(T, 2n)``."""
        plan = self.plan(x)
        return plan[0].copy() if self.role == "ac" else plan.copy()

    def reset(self) -> None:
        """Forget the warm start (the next call starts from a fresh guess)."""
        self._warm = None
