"""Sequential convex programming for the robot MPC (cvxpy + clarabel; private).

Each iteration linearises the non-convex part of the cost (the separation
potential, and the BC's divergence term) at the current iterate ``a_k`` and keeps
the convex part exact (target seeking, input penalty), adds a proximal term
``rho / 2 |a - a_k|^2`` and the second-order-cone constraints ``|a_{t,i}| <= a_max``
and ``|v_{t,i}| <= v_max``. A step is kept when the true cost decreases (then
``rho`` halves), otherwise ``rho`` grows four-fold. The convex problem is built once
per controller with cvxpy parameters (DPP), so each iteration only re-solves.
"""

from __future__ import annotations

from typing import Any, Protocol

import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray

from bbverify.robots.model import RobotParams

FloatArray = NDArray[np.float64]


class _Weights(Protocol):
    lam: float
    w_t: float


class MPCProblem(Protocol):
    """What the SCP solver reads of a controller (``bbverify.robots.mpc.MPCController``).

    Stated as a protocol so that this module depends on the data it reads, not on
    the controller module that calls it (which would be an import circle).
    """

    params: RobotParams
    role: str
    weights: _Weights
    a_bound: float
    v_bound: float
    goals: FloatArray | None
    max_iter: int
    _Mp: FloatArray
    _Mv: FloatArray
    _k: FloatArray
    _scp: Any

    def check_budget(self, iterate: FloatArray | None = None) -> None:
        """Raise when the solve is past the controller's time budget."""
        ...

    def cost(self, x: FloatArray, a: FloatArray) -> tuple[float, FloatArray]: ...


class _Convex:
    """The parametrised convex subproblem of one controller."""

    def __init__(self, ctrl: MPCProblem) -> None:
        import cvxpy as cp

        n, T = ctrl.params.n_agents, ctrl.params.horizon
        m = T * n * 2
        self.scale = 1.0 / (T * n)
        eye = sp.identity(2 * n, format="csr")
        self.Mp = sp.kron(sp.csr_matrix(ctrl._Mp), eye, format="csr")
        self.Mv = sp.kron(sp.csr_matrix(ctrl._Mv), eye, format="csr")
        # The variable is the step d = a - a_k, so that every parameter enters
        # affinely (DPP): the problem is compiled once and re-solved.
        self.d = cp.Variable(m)
        self.g = cp.Parameter(m)
        self.ak = cp.Parameter(m)
        self.rho = cp.Parameter(nonneg=True)
        self.cv = cp.Parameter(m)  # V(a_k)
        a = self.ak + self.d
        w = ctrl.weights
        obj = self.g @ self.d + w.lam * cp.sum_squares(a) + 0.5 * self.rho * cp.sum_squares(self.d)
        if ctrl.role == "ac":
            self.cpr = cp.Parameter(m)  # P(a_k) - r
            obj = obj + w.w_t * cp.sum_squares(self.cpr + self.Mp @ self.d)
        else:
            self.cpr = None
        acc = cp.reshape(a, (T * n, 2), order="C")
        vel = cp.reshape(self.cv + self.Mv @ self.d, (T * n, 2), order="C")
        cons = [cp.norm(acc, 2, axis=1) <= ctrl.a_bound, cp.norm(vel, 2, axis=1) <= ctrl.v_bound]
        self.problem = cp.Problem(cp.Minimize(self.scale * obj), cons)
        self.cp = cp

    def solve(self) -> FloatArray | None:
        try:
            self.problem.solve(solver=self.cp.CLARABEL)
        except self.cp.error.SolverError:
            return None
        if self.d.value is None or self.problem.status not in ("optimal", "optimal_inaccurate"):
            return None
        return np.asarray(self.ak.value + self.d.value, dtype=np.float64)


def solve_scp(ctrl: MPCProblem, x: FloatArray, guess: FloatArray) -> tuple[FloatArray, int, int, str]:
    """Run at most ``ctrl.max_iter`` SCP iterations from ``guess``."""
    if ctrl._scp is None:
        ctrl._scp = _Convex(ctrl)
    cvx: Any = ctrl._scp
    n, T = ctrl.params.n_agents, ctrl.params.horizon
    w = ctrl.weights
    P0, V0 = x.reshape(n, 4)[:, :2], x.reshape(n, 4)[:, 2:]
    # Affine parts of the predictions: P = cp + Mp a, V = cv + Mv a.
    cp_aff = (P0[None] + ctrl._k[:, None, None] * V0[None]).reshape(-1)
    cv_aff = np.broadcast_to(V0[None], (T, n, 2)).reshape(-1)
    goals = None if ctrl.goals is None else np.broadcast_to(ctrl.goals[None], (T, n, 2)).reshape(-1)
    a = guess.copy()
    # Start from a point inside the bounds (the proximal subproblem is then feasible
    # whenever the previous plan was).
    f, grad = ctrl.cost(x, a)
    rho = 1.0
    status, message = 9, "iteration limit reached"
    it = 0
    for it in range(1, ctrl.max_iter + 1):  # noqa: B007 - returned after the loop
        ctrl.check_budget(a)
        convex_grad = 2.0 * w.lam * a
        if ctrl.role == "ac":
            E = cp_aff + cvx.Mp @ a - goals
            convex_grad = convex_grad + 2.0 * w.w_t * (cvx.Mp.T @ E)
            cvx.cpr.value = E
        cvx.g.value = grad - convex_grad
        cvx.ak.value = a
        cvx.cv.value = cv_aff + cvx.Mv @ a
        cvx.rho.value = rho
        new = cvx.solve()
        if new is None:
            rho *= 4.0
            if rho > 1e6:
                status, message = 4, "convex subproblem failed"
                break
            continue
        f_new, grad_new = ctrl.cost(x, new)
        step = float(np.max(np.abs(new - a)))
        if f_new <= f:
            improvement = f - f_new
            a, f, grad = new, f_new, grad_new
            rho = max(rho / 2.0, 1e-3)
            if step < 1e-4 or improvement * cvx.scale < 1e-7:
                status, message = 0, "converged"
                break
        else:
            rho *= 4.0
            if step < 1e-6:
                status, message = 0, "converged (no further decrease)"
                break
    return a, it, status, message
