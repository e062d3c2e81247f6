"""A horizontal collision-avoidance MDP in the ACAS Xu / HorizontalCAS style.

The state is the intruder's position and heading relative to the ownship,
``(rho, theta, psi)`` (ft, rad, rad; theta and psi counterclockwise positive, in
``[-pi, pi)``), for fixed ownship and intruder speeds, together with the previous
advisory. The ownship is always co-altitude with the intruder (tau = 0 forever), so the
problem is an infinite-horizon discounted MDP, solved by value iteration. The result is
a *score table*: the expected discounted cost ``Q(s, prev, a)`` of issuing advisory
``a`` in state ``s`` after advisory ``prev``; the minimum score wins, as for the
networks.

Model (one decision per ``dt`` = 1 s):

- Response delay: during the step after advisory ``a`` is chosen in state
  ``(s, prev)``, the ownship still flies ``prev``'s turn rate; ``a`` becomes the
  previous advisory of the next state. (HorizontalCAS models the pilot delay this way.)
- Turn-rate noise (sigma points, HorizontalCAS constants): COC: 0, +1.5, -1.5 deg/s
  with probabilities 0.34, 0.33, 0.33; WL: 1.5, 2.0, 1.25 deg/s and WR the mirror;
  SL: 3, 4, 2 deg/s and SR the mirror, with probabilities 0.5, 0.25, 0.25. The intruder
  flies 0, +1.5, -1.5 deg/s with probabilities 0.34, 0.33, 0.33. Both move on exact
  circular arcs at constant speed over the step.
- Costs (the negated rewards of HorizontalCAS ``rewards.jl``, version 6, at tau = 0):
  near mid-air collision 1 when ``rho <= 500`` ft, else ``exp(-(rho - 500)/500)``
  (a proximity cost); alerting ``5e-4`` (times 0.1 when already alerting), strong
  alert ``+2e-3`` (same factor); reversal ``5e-2``; strengthening ``1e-3``; weakening
  ``2e-4``; and for COC on a collision course ``1e-2 exp(-d_cpa/500) exp(-t_cpa/10)``
  (divided by 0.1 when already alerting), with the straight-line closest approach.
- Range: the grid extends past the ACAS Xu cut-off (60760 ft) to ``ranges[-1]``;
  beyond it the encounter is over and costs nothing more.
- Values between grid points are multilinear (theta and psi periodic).

Reference: K. D. Julian and M. J. Kochenderfer, "Guaranteeing safety for neural
network-based aircraft collision avoidance systems", DASC 2019, and its HorizontalCAS
code (github.com/sisl/HorizontalCAS), for the formulation and the constants above; our
infinite-horizon co-altitude version, the arc kinematics and the discount are our own.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from concurrent.futures import Executor
from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray

from bbverify.errors import DimensionMismatch, InvalidArgument

__all__ = [
    "DEFAULT_RANGES_FT",
    "MDPConfig",
    "ScoreTable",
    "cost_table",
    "solve_mdp",
    "solve_speed_pair",
    "step_relative",
    "transition_matrices",
]

#: Range cut points (ft): the HorizontalCAS grid, extended past the 60760 ft cut-off.
DEFAULT_RANGES_FT: tuple[float, ...] = (
    0.0, 25.0, 50.0, 75.0, 100.0, 150.0, 200.0, 300.0, 400.0, 500.0, 510.0, 750.0,
    1000.0, 1500.0, 2000.0, 3000.0, 4000.0, 5000.0, 7000.0, 9000.0, 11000.0, 13000.0,
    15000.0, 17000.0, 19000.0, 21000.0, 25000.0, 30000.0, 35000.0, 40000.0, 48000.0,
    56000.0, 62000.0, 68000.0,
)
_DEG = math.pi / 180.0
# Sigma-point turn-rate distributions (deg/s, probabilities): HorizontalCAS constants.jl.
_OWN_TURNS: tuple[tuple[tuple[float, ...], tuple[float, ...]], ...] = (
    ((0.0, 1.5, -1.5), (0.34, 0.33, 0.33)),
    ((1.5, 2.0, 1.25), (0.5, 0.25, 0.25)),
    ((-1.5, -1.25, -2.0), (0.5, 0.25, 0.25)),
    ((3.0, 4.0, 2.0), (0.5, 0.25, 0.25)),
    ((-3.0, -2.0, -4.0), (0.5, 0.25, 0.25)),
)
_INTRUDER_TURNS: tuple[tuple[float, ...], tuple[float, ...]] = ((0.0, 1.5, -1.5), (0.34, 0.33, 0.33))


@dataclass(frozen=True)
class MDPConfig:
    """Grid and solver settings of the collision-avoidance MDP (immutable).

    Parameters
    ----------
    ranges : tuple of float
        Increasing range cut points (ft), starting at 0.
    n_theta, n_psi : int
        Points of the periodic bearing and relative-heading grids,
        ``-pi + 2 pi k / n``.
    own_speeds, intruder_speeds : tuple of float
        Speed grids (ft/s); the case study flies 807 ft/s.
    dt : float
        Decision period (s).
    discount : float
        Discount per step, in (0, 1).
    tol : float
        Stop when the largest value change of a sweep is below ``tol``.
    max_iter : int
        Sweep cap; the solve reports whether it converged.
    """

    ranges: tuple[float, ...] = DEFAULT_RANGES_FT
    n_theta: int = 40
    n_psi: int = 40
    own_speeds: tuple[float, ...] = (700.0, 807.0, 900.0)
    intruder_speeds: tuple[float, ...] = (700.0, 807.0, 900.0)
    dt: float = 1.0
    discount: float = 0.95
    tol: float = 1e-7
    max_iter: int = 1000

    def __post_init__(self) -> None:
        r = np.asarray(self.ranges, dtype=float)
        if r.ndim != 1 or r.size < 2 or r[0] != 0.0 or np.any(np.diff(r) <= 0) or not np.all(np.isfinite(r)):
            raise InvalidArgument(f"MDPConfig: ranges must increase strictly from 0, got {self.ranges}")
        for name in ("n_theta", "n_psi"):
            v = getattr(self, name)
            if not isinstance(v, int) or v < 4:
                raise InvalidArgument(f"MDPConfig: {name} must be an int >= 4, got {v!r}")
        for name in ("own_speeds", "intruder_speeds"):
            v = np.asarray(getattr(self, name), dtype=float)
            if v.ndim != 1 or v.size < 1 or np.any(v <= 0) or np.any(np.diff(v) <= 0) or not np.all(np.isfinite(v)):
                raise InvalidArgument(f"MDPConfig: {name} must be increasing positive speeds, got {getattr(self, name)}")
        if not (self.dt > 0 and math.isfinite(self.dt)):
            raise InvalidArgument(f"MDPConfig: dt must be positive, got {self.dt}")
        if not (0.0 < self.discount < 1.0):
            raise InvalidArgument(f"MDPConfig: discount must be in (0, 1), got {self.discount}")
        if not (self.tol > 0):
            raise InvalidArgument(f"MDPConfig: tol must be positive, got {self.tol}")
        if not isinstance(self.max_iter, int) or self.max_iter < 1:
            raise InvalidArgument(f"MDPConfig: max_iter must be a positive int, got {self.max_iter!r}")

    @property
    def thetas(self) -> NDArray[np.float64]:
        """Bearing grid, ``-pi + 2 pi k / n_theta``."""
        return -math.pi + 2.0 * math.pi * np.arange(self.n_theta) / self.n_theta

    @property
    def psis(self) -> NDArray[np.float64]:
        """Relative-heading grid, ``-pi + 2 pi k / n_psi``."""
        return -math.pi + 2.0 * math.pi * np.arange(self.n_psi) / self.n_psi

    @property
    def n_states(self) -> int:
        """Relative states per speed pair (without the previous advisory)."""
        return len(self.ranges) * self.n_theta * self.n_psi


def _state_grid(cfg: MDPConfig) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    r, t, p = np.meshgrid(np.asarray(cfg.ranges), cfg.thetas, cfg.psis, indexing="ij")
    return r.ravel(), t.ravel(), p.ravel()


def _wrap(a: NDArray[np.float64]) -> NDArray[np.float64]:
    a = np.mod(a + math.pi, 2.0 * math.pi) - math.pi
    return a


def _arc(v: float, w: NDArray[np.float64] | float, dt: float) -> tuple[Any, Any]:
    """Displacement (forward, left) of a constant-speed, constant-turn-rate arc."""
    w = np.asarray(w, dtype=float)
    wd = w * dt
    small = np.abs(wd) < 1e-9
    wsafe = np.where(small, 1.0, w)
    fwd = np.where(small, v * dt, v * np.sin(wd) / wsafe)
    left = np.where(small, 0.5 * v * w * dt * dt, v * (1.0 - np.cos(wd)) / wsafe)
    return fwd, left


def step_relative(
    r: NDArray[np.float64], theta: NDArray[np.float64], psi: NDArray[np.float64],
    v_own: float, v_int: float, w_own: float, w_int: float, dt: float,
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Advance relative states ``(r, theta, psi)`` by one step of exact arc motion.

    Parameters
    ----------
    r, theta, psi : ndarray
        Range (ft), bearing and relative heading (rad, counterclockwise positive).
    v_own, v_int : float
        Speeds (ft/s).
    w_own, w_int : float
        Turn rates (rad/s, counterclockwise positive).
    dt : float

    Returns
    -------
    (r, theta, psi) : tuple of ndarray
        The next relative state, angles in ``[-pi, pi)``.
    """
    of, ol = _arc(v_own, w_own, dt)
    f, lft = _arc(v_int, w_int, dt)
    xi = r * np.cos(theta) + f * np.cos(psi) - lft * np.sin(psi) - of
    yi = r * np.sin(theta) + f * np.sin(psi) + lft * np.cos(psi) - ol
    d_own = w_own * dt
    return (
        np.hypot(xi, yi),
        _wrap(np.arctan2(yi, xi) - d_own),
        _wrap(psi + w_int * dt - d_own),
    )


def _interp_weights(
    cfg: MDPConfig, r: NDArray[np.float64], theta: NDArray[np.float64], psi: NDArray[np.float64]
) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
    """Flat grid indices (M, 8) and multilinear weights (M, 8); weight 0 beyond the grid."""
    ranges = np.asarray(cfg.ranges)
    nr = ranges.size
    inside = r <= ranges[-1]
    rc = np.clip(r, 0.0, ranges[-1])
    i0 = np.clip(np.searchsorted(ranges, rc, side="right") - 1, 0, nr - 2)
    fr = (rc - ranges[i0]) / (ranges[i0 + 1] - ranges[i0])
    idx_r = (i0, i0 + 1)
    w_r = (1.0 - fr, fr)

    def periodic(a: NDArray[np.float64], n: int) -> tuple[tuple[Any, Any], tuple[Any, Any]]:
        u = (a + math.pi) * n / (2.0 * math.pi)
        j0 = np.floor(u)
        f = u - j0
        j0 = j0.astype(np.int64) % n
        return (j0, (j0 + 1) % n), (1.0 - f, f)

    idx_t, w_t = periodic(theta, cfg.n_theta)
    idx_p, w_p = periodic(psi, cfg.n_psi)
    idx = np.empty((r.size, 8), dtype=np.int64)
    wts = np.empty((r.size, 8))
    c = 0
    for a in range(2):
        for b in range(2):
            for d in range(2):
                idx[:, c] = (idx_r[a] * cfg.n_theta + idx_t[b]) * cfg.n_psi + idx_p[d]
                wts[:, c] = w_r[a] * w_t[b] * w_p[d] * inside
                c += 1
    return idx, wts


def transition_matrices(cfg: MDPConfig, v_own: float, v_int: float) -> list[sp.csr_matrix]:
    """One sparse transition matrix per flown advisory (the previous advisory).

    Returns
    -------
    list of 5 scipy.sparse.csr_matrix, shape (n_states, n_states)
        Row sums are 1 except where the intruder can leave the range grid (the mass
        that leaves costs nothing more).
    """
    r, t, p = _state_grid(cfg)
    n = r.size
    mats = []
    int_rates, int_probs = _INTRUDER_TURNS
    for own_rates, own_probs in _OWN_TURNS:
        rows, cols, vals = [], [], []
        for wo, po in zip(own_rates, own_probs):
            for wi, pi_ in zip(int_rates, int_probs):
                r2, t2, p2 = step_relative(r, t, p, v_own, v_int, wo * _DEG, wi * _DEG, cfg.dt)
                idx, wts = _interp_weights(cfg, r2, t2, p2)
                rows.append(np.repeat(np.arange(n), 8))
                cols.append(idx.ravel())
                vals.append((wts * (po * pi_)).ravel())
        m = sp.csr_matrix(
            (np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(n, n)
        )
        m.sum_duplicates()
        m.eliminate_zeros()
        mats.append(m)
    return mats


def cost_table(cfg: MDPConfig, v_own: float, v_int: float) -> NDArray[np.float64]:
    """Immediate costs ``C[s, prev, a]``, shape (n_states, 5, 5).

    Notes
    -----
    The negated HorizontalCAS (v6) rewards at tau = 0; see the module docstring.
    """
    r, t, p = _state_grid(cfg)
    relx, rely = r * np.cos(t), r * np.sin(t)
    dx, dy = v_int * np.cos(p) - v_own, v_int * np.sin(p)
    dv2 = dx * dx + dy * dy
    t_cpa = np.where(dv2 > 0, -(relx * dx + rely * dy) / np.where(dv2 > 0, dv2, 1.0), 0.0)
    t_cpa = np.maximum(t_cpa, 0.0)
    d_cpa = np.hypot(relx + dx * t_cpa, rely + dy * t_cpa)
    prox = np.where(r <= 500.0, 1.0, np.exp(-(r - 500.0) / 500.0))
    coc_pen = 1e-2 * np.exp(-d_cpa / 500.0) * np.exp(-t_cpa / 10.0)
    c = np.empty((r.size, 5, 5))
    for prev in range(5):
        factor = 1.0 if prev == 0 else 0.1
        for a in range(5):
            if a == 0:
                c[:, prev, a] = prox + coc_pen / factor
                continue
            extra = 5e-4 * factor + (2e-3 * factor if a >= 3 else 0.0)
            if prev != 0 and (prev % 2) != (a % 2):
                extra += 5e-2  # reversal
            elif a > prev:
                extra += 1e-3  # strengthening (prev COC -> alert included, as in HCAS)
            elif a < prev:
                extra += 2e-4  # weakening
            c[:, prev, a] = prox + extra
    return c


@dataclass(frozen=True)
class _SpeedSolution:
    q: NDArray[np.float32]  # (5 prev, n_states, 5 actions)
    iterations: int
    residual: float


def solve_speed_pair(cfg: MDPConfig, v_own: float, v_int: float) -> _SpeedSolution:
    """Value iteration for one speed pair; ``Q[prev, s, a]`` in float32.

    Notes
    -----
    ``V(s, prev) = min_a Q(s, prev, a)`` with
    ``Q(s, prev, a) = C(s, prev, a) + discount * sum_s' P_prev(s, s') V(s', a)``.
    One sweep is five sparse-times-dense products ``P_prev @ V`` (V is (n, 5)).
    Jacobi sweeps in float64 until the largest change is below ``cfg.tol``.
    """
    mats = transition_matrices(cfg, v_own, v_int)
    cost = cost_table(cfg, v_own, v_int)
    n = cfg.n_states
    v = np.zeros((n, 5))
    q = np.empty((5, n, 5))
    residual = math.inf
    it = 0
    while it < cfg.max_iter:
        it += 1
        for prev in range(5):
            q[prev] = cost[:, prev, :] + cfg.discount * (mats[prev] @ v)
        v_new = q.min(axis=2).T
        residual = float(np.max(np.abs(v_new - v)))
        v = v_new
        if residual < cfg.tol:
            break
    return _SpeedSolution(q=q.astype(np.float32), iterations=it, residual=residual)


@dataclass(frozen=True, eq=False)
class ScoreTable:
    """The solved score table ``Q[iv_own, iv_int, prev, s, a]`` on the MDP grid (immutable).

    Attributes
    ----------
    config : MDPConfig
    q : ndarray, float32, shape (n_own_speeds, n_intruder_speeds, 5, n_states, 5)
        States ``s`` flatten ``(range, theta, psi)`` in C order.
    iterations, residuals : ndarray, shape (n_own_speeds, n_intruder_speeds)
        Value-iteration sweeps and the last sweep's largest change, per speed pair.
    """

    config: MDPConfig
    q: NDArray[np.float32]
    iterations: NDArray[np.int64]
    residuals: NDArray[np.float64]

    def __post_init__(self) -> None:
        c = self.config
        shape = (len(c.own_speeds), len(c.intruder_speeds), 5, c.n_states, 5)
        if self.q.shape != shape:
            raise DimensionMismatch(f"ScoreTable: q must have shape {shape}, got shape {self.q.shape}")
        for name in ("q", "iterations", "residuals"):
            arr = np.array(getattr(self, name), copy=True)
            arr.flags.writeable = False
            object.__setattr__(self, name, arr)

    @property
    def converged(self) -> bool:
        """Whether every speed pair met the tolerance."""
        return bool(np.all(self.residuals < self.config.tol))

    def grid_inputs(self, iv_own: int, iv_int: int) -> NDArray[np.float64]:
        """Raw inputs ``(rho, theta, psi, v_own, v_int)`` of the grid states, (n_states, 5)."""
        r, t, p = _state_grid(self.config)
        out = np.empty((r.size, 5))
        out[:, 0], out[:, 1], out[:, 2] = r, t, p
        out[:, 3] = self.config.own_speeds[iv_own]
        out[:, 4] = self.config.intruder_speeds[iv_int]
        return out

    def scores(self, raw_inputs: Any, prev: Any) -> NDArray[np.float64]:
        """Multilinearly interpolated table scores of raw ACAS Xu inputs.

        Parameters
        ----------
        raw_inputs : array_like, shape (M, 5)
            ``(rho, theta, psi, v_own, v_int)``; speeds are clamped to the speed grid
            and rho to the range grid (beyond it the table is not defined).
        prev : array_like of int, shape (M,)

        Returns
        -------
        ndarray, shape (M, 5), float64

        Raises
        ------
        DimensionMismatch, InvalidArgument
            Wrong shapes, NaN/inf, advisories outside 0..4.
        """
        raw = np.asarray(raw_inputs, dtype=np.float64)
        if raw.ndim != 2 or raw.shape[1] != 5:
            raise DimensionMismatch(f"ScoreTable.scores: raw_inputs must have shape (M, 5), got shape {raw.shape}")
        if not np.all(np.isfinite(raw)):
            raise InvalidArgument("ScoreTable.scores: raw_inputs must be finite, got NaN/inf entries")
        p = np.asarray(prev)
        if p.shape != (raw.shape[0],) or (p.size and (not np.issubdtype(p.dtype, np.integer) or p.min() < 0 or p.max() > 4)):
            raise InvalidArgument(f"ScoreTable.scores: prev must be (M,) advisories 0..4, got shape {p.shape}, dtype {p.dtype}")
        c = self.config
        idx, wts = _interp_weights(c, np.minimum(raw[:, 0], c.ranges[-1]), raw[:, 1], raw[:, 2])

        def lin(v: NDArray[np.float64], grid: tuple[float, ...]) -> tuple[tuple[Any, Any], tuple[Any, Any]]:
            g = np.asarray(grid)
            if g.size == 1:
                z = np.zeros(v.size, dtype=np.int64)
                return (z, z), (np.ones(v.size), np.zeros(v.size))
            vc = np.clip(v, g[0], g[-1])
            i0 = np.clip(np.searchsorted(g, vc, side="right") - 1, 0, g.size - 2)
            f = (vc - g[i0]) / (g[i0 + 1] - g[i0])
            return (i0, i0 + 1), (1.0 - f, f)

        io, wo = lin(raw[:, 3], c.own_speeds)
        ii, wi = lin(raw[:, 4], c.intruder_speeds)
        out = np.zeros((raw.shape[0], 5))
        for a in range(2):
            for b in range(2):
                wab = wo[a] * wi[b]
                for k in range(8):
                    w = wab * wts[:, k]
                    out += w[:, None] * self.q[io[a], ii[b], p, idx[:, k]]
        return out

    def advisories(self, raw_inputs: Any, prev: Any) -> NDArray[np.int64]:
        """Arg-min of :meth:`scores` (ties to the lowest index)."""
        return np.asarray(np.argmin(self.scores(raw_inputs, prev), axis=1), dtype=np.int64)


def _solve_task(args: tuple[MDPConfig, float, float]) -> _SpeedSolution:
    return solve_speed_pair(*args)


def solve_mdp(
    cfg: MDPConfig | None = None, *, executor: Executor | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> ScoreTable:
    """Solve the MDP for every speed pair of ``cfg`` by value iteration.

    Parameters
    ----------
    cfg : MDPConfig, optional
        Default: :class:`MDPConfig` ().
    executor : concurrent.futures.Executor, optional
        Runs the speed pairs in parallel (each solve is deterministic and independent,
        so the table does not depend on the executor).
    progress : callable, optional
        ``progress(done, total)`` after each speed pair is solved.

    Returns
    -------
    ScoreTable
    """
    cfg = MDPConfig() if cfg is None else cfg
    if not isinstance(cfg, MDPConfig):
        raise InvalidArgument(f"solve_mdp: cfg must be an MDPConfig, got {type(cfg).__name__}")
    tasks = [(cfg, vo, vi) for vo in cfg.own_speeds for vi in cfg.intruder_speeds]
    results = executor.map(_solve_task, tasks) if executor is not None else map(_solve_task, tasks)
    sols = []
    for sol in results:
        sols.append(sol)
        if progress is not None:
            progress(len(sols), len(tasks))
    no, ni = len(cfg.own_speeds), len(cfg.intruder_speeds)
    q = np.stack([s.q for s in sols]).reshape(no, ni, 5, cfg.n_states, 5)
    its = np.array([s.iterations for s in sols]).reshape(no, ni)
    res = np.array([s.residual for s in sols]).reshape(no, ni)
    return ScoreTable(config=cfg, q=q, iterations=its, residuals=res)
