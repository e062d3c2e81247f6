"""Red team 2: the kernel's arithmetic, attacked at the rounding boundary.

Each test below takes one acceptance test of the trusted kernel, finds the quantity
whose sign decides it, and builds inputs where the *computed* value is on the passing
side while the *exact* value (``fractions.Fraction``, or mpmath at 200 digits where
square roots and cosines enter) might not be. Each asserts the sound outcome: whenever
the kernel accepts, the exact quantity passes too. A failing test is a hole. The
first red-team pass is ``tests/boundary/test_redteam.py``.
"""

from __future__ import annotations

import math
from fractions import Fraction

import mpmath
import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from bbverify import Verdict, kernel
from bbverify.kernel.divergence import (
    DEFAULT_ARENA,
    DEFAULT_HORIZON_STEPS,
    DivergenceCertificate,
    planar_agents_extra,
    rounding_deficit,
)
from bbverify.robots.model import RobotParams, robot_plant, robot_spec
from reach import _tolerance as tol

mpmath.mp.dps = 200
F = Fraction
finite = st.floats(allow_nan=False, allow_infinity=False)


# --------------------------------------------------------------------------------------
# divergence.py: the rounding deficit of the iterated float plant
# --------------------------------------------------------------------------------------
DT = 0.25


def _eta(V: np.ndarray, arena: float, n: int) -> np.ndarray:
    """The per-step position rounding bound of the module docstring (itself an upper bound)."""
    eta = np.minimum(tol.margin(arena + DT * np.abs(V), 4 * n),
                     DT * np.abs(V) * (1.0 + 8.0 * tol.UNIT_ROUNDOFF) + tol.TINY)
    return np.where(V != 0.0, eta, 0.0)


def _exact_deficit(P, V, W, arena=DEFAULT_ARENA, horizon=DEFAULT_HORIZON_STEPS) -> Fraction | None:
    """``K max(0, rho - dt w . dv)`` of pair (0, 1) in exact arithmetic (None: infinite)."""
    eta = _eta(V, arena, P.shape[0])
    k_agent = []
    for a in (0, 1):
        ks = []
        for c in range(2):
            step = F(DT) * abs(F(V[a, c])) - F(eta[a, c])
            if step > 0:
                room = F(arena) - (1 if V[a, c] > 0 else -1) * F(P[a, c])
                ks.append(math.floor(room / step) + 1)
        k_agent.append(min([*ks, F(horizon)]))
    K = min(k_agent)
    w = [F(W[0, 0]), F(W[0, 1])]
    rho = sum(abs(w[c]) * (F(eta[0, c]) + F(eta[1, c])) for c in range(2))
    closing = rho - F(DT) * sum(w[c] * (F(V[0, c]) - F(V[1, c])) for c in range(2))
    return K * max(F(0), closing)


def _grazing_pair(theta: float, tilt: float, arena: float = DEFAULT_ARENA):
    """Agent 0 moving at 1.2 along ``theta``, agent 1 at rest, and a unit witness almost
    perpendicular to the motion, tilted so that ``dt w . dv`` is within ``tilt`` (relative)
    of the rounding allowance ``rho``: the closing rate is a cancellation."""
    v = 1.2 * np.array([math.cos(theta), math.sin(theta)])
    V = np.array([v, [0.0, 0.0]])
    w = np.array([-math.sin(theta), math.cos(theta)])
    eta = _eta(V, arena, 2)
    rho = float((np.abs(w) * (eta[0] + eta[1])).sum()) * (1.0 + 1e-6)
    w = w + v / float(v @ v) * (rho / DT) * (1.0 + tilt)
    w = w / np.hypot(*w)
    return V, w[None, :]


@settings(max_examples=300, deadline=None)
@given(theta=st.floats(0.0, 2 * math.pi), tilt=st.floats(-1e-4, 1e-4),
       px=st.floats(-900.0, 900.0), py=st.floats(-900.0, 900.0))
def test_rounding_deficit_bounds_the_exact_deficit_when_the_closing_rate_cancels(theta, tilt, px, py):
    """rounding_deficit: the closing rate ``rho - dt w . dv`` decides whether any deficit
    is charged. Attack: ``w`` almost perpendicular to ``dv`` with ``dt w . dv ~ rho``, so
    the 2-term dot product cancels. Before red team 2 a computed rate <= 0 (no deficit)
    had an exact value > 0 (e.g. theta 0.3, tilt 0: 5e-18 per step over 4000 steps)."""
    V, W = _grazing_pair(theta, tilt)
    P = np.array([[px, py], [0.0, 0.0]])
    got = rounding_deficit(P, V, W, DT, DEFAULT_ARENA)[0]
    want = _exact_deficit(P, V, W)
    assert want is not None
    assert F(float(got)) >= want


@settings(max_examples=300, deadline=None)
@given(vx=st.floats(-2.0, 2.0), vy=st.floats(-2.0, 2.0), ux=st.floats(-2.0, 2.0), uy=st.floats(-2.0, 2.0),
       wa=st.floats(0.0, 2 * math.pi), p=st.tuples(*[st.floats(-1e3, 1e3)] * 4),
       arena=st.sampled_from([1e3, 7.0, 1e6, 2.0**40]))
def test_rounding_deficit_bounds_the_exact_deficit_everywhere(vx, vy, ux, uy, wa, p, arena):
    """rounding_deficit, broad: random velocities, witnesses and positions (inside the
    arena); the computed deficit is never below the exact one (its exit count K is
    rounded so that it never loses a step)."""
    P = np.clip(np.array(p).reshape(2, 2), -arena, arena)
    V = np.array([[vx, vy], [ux, uy]])
    W = np.array([[math.cos(wa), math.sin(wa)]])
    got = rounding_deficit(P, V, W, DT, arena)[0]
    want = _exact_deficit(P, V, W, arena)
    assert F(float(got)) >= want if math.isfinite(got) else True


def _tiny_dmin_problem(arena: float) -> kernel.Problem:
    params = RobotParams(n_agents=2, dt=DT, v_max=2.0, d_min=0.0)
    extra = planar_agents_extra(2, DT, 0.0, {"separation": "pairwise_separation", "speed": "velocity_only",
                                             "separation_between_samples": "pairwise_segment"}, arena=arena)
    return kernel.Problem(plant=robot_plant(params), spec=robot_spec(params), extra=extra)


def _exact_divergence_holds(x: np.ndarray, W: np.ndarray, d: float, arena: float) -> bool:
    """The certificate's claim in exact arithmetic: ``w . dv >= 0`` and
    ``w . dp - K max(0, rho - dt w . dv) > d |w|`` (w as the kernel normalises it)."""
    agents = x.reshape(2, 4)
    P, V = agents[:, :2], agents[:, 2:]
    W = W / np.hypot(W[:, 0], W[:, 1])[:, None]
    w = [F(W[0, 0]), F(W[0, 1])]
    dp = [F(P[0, c]) - F(P[1, c]) for c in range(2)]
    dv = [F(V[0, c]) - F(V[1, c]) for c in range(2)]
    if w[0] * dv[0] + w[1] * dv[1] < 0:
        return False
    lhs = w[0] * dp[0] + w[1] * dp[1] - _exact_deficit(P, V, W, arena)
    return lhs > 0 and lhs * lhs > F(d) ** 2 * (w[0] ** 2 + w[1] ** 2)


def test_a_divergence_certificate_resting_on_a_cancelled_closing_rate_holds_exactly():
    """check_divergence end to end, d_min = 0 (allowed), arena 1e6: a grazing witness
    (``dt w . dv`` within 2e-7 relative of ``rho``) and a position margin of 1e-10 over
    |dp| = 1e-2, so that any deficit the kernel misses over the ~3e6 steps to the arena's
    edge decides. Every SAFE verdict must hold in exact arithmetic. (Through the kernel the
    cancellation above is not reachable: ``w . dv >= 1e-9 |dv|`` forces
    ``rho >= 1e-9 dt |dv|``, whose 1e-6 inflation is ~4x the cancellation; this test
    keeps it so.)"""
    arena = 1e6
    problem = _tiny_dmin_problem(arena)
    safe = 0
    for theta in np.linspace(0.1, 6.2, 9):
        for tilt in np.linspace(-2e-7, 2e-7, 9):
            V, W = _grazing_pair(float(theta), float(tilt), arena)
            w = W[0]
            perp = np.array([-w[1], w[0]])
            dp = 1e-10 * w + 1e-2 * perp * (1 if perp @ V[0] > 0 else -1)
            x = np.concatenate([dp, V[0], np.zeros(4)])
            result = kernel.check(DivergenceCertificate(state=x, command=np.zeros(4), witnesses=W), problem)
            if result.verdict is Verdict.SAFE:
                safe += 1
                assert _exact_divergence_holds(x, W, 0.0, arena), (theta, tilt)
    assert safe > 0  # the sweep reaches the accepting side
