"""Class 3 of issue #14: "forever" must hold for the iterated float plant.

The divergence witness proves separation of the real-valued rays; the plant computes
``fl(p + dt v)``. Near 2**52 two agents with equal velocity drift together in one
step. The kernel now bounds the rounding inside a trusted arena and refuses what it
cannot cover; every SAFE verdict is replayed with the plant itself.
"""

from __future__ import annotations

import numpy as np
import pytest

from bbverify import Verdict, kernel
from bbverify.kernel.divergence import DivergenceCertificate, planar_agents_extra
from bbverify.robots.model import RobotParams, robot_plant, robot_spec
from bbverify.robots.terminal import DivergenceTerminal

PARAMS = RobotParams(n_agents=2, dt=0.25, v_max=2.0, d_min=2.5)


def _problem(arena: float = 1e4) -> kernel.Problem:
    extra = planar_agents_extra(2, PARAMS.dt, PARAMS.d_min,
                                {"separation": "pairwise_separation", "speed": "velocity_only",
                                 "separation_between_samples": "pairwise_segment"})
    extra["planar_agents"]["arena"] = float(arena)  # the trusted problem's arena
    return kernel.Problem(plant=robot_plant(PARAMS), spec=robot_spec(PARAMS), extra=extra)


def _replay_min_distance(problem: kernel.Problem, x: np.ndarray, steps: int) -> float:
    """The plant's own arithmetic (``A @ x + B @ 0``), iterated ``steps`` times."""
    A, B, u = problem.plant.A, problem.plant.B, np.zeros(4)
    best = np.inf
    for _ in range(steps):
        p = x.reshape(2, 4)[:, :2]
        best = min(best, float(np.hypot(*(p[0] - p[1]))))
        x = A @ x + B @ u
    return best


def _near_2_52() -> tuple[np.ndarray, DivergenceCertificate]:
    big = 2.0**52
    # Agent 0 at an odd integer (rounds up by a tie), agent 1 at an even one (stays):
    # equal velocities, real rays 3 apart forever, the float plant closes to 2.
    x = np.array([big + 1, 0.0, 2.0, 0.0, big + 4, 0.0, 2.0, 0.0])
    cert = DivergenceCertificate(state=x, command=np.zeros(4), witnesses=np.array([[-1.0, 0.0]]))
    return x, cert


def test_equal_velocities_near_2_52_drift_together_and_are_refused():
    x, cert = _near_2_52()
    problem = _problem(arena=2.0**53)
    assert _replay_min_distance(problem, x, 3) < PARAMS.d_min  # the float plant is unsafe
    assert kernel.check(cert, problem).verdict is not Verdict.SAFE
    # With the default arena the state is out of scope altogether.
    assert kernel.check(cert, _problem()).verdict is not Verdict.SAFE


def test_rounding_deficit_is_zero_for_static_agents_and_finite_for_moving_ones():
    from bbverify.kernel.divergence import rounding_deficit

    P = np.array([[0.0, 0.0], [5.0, 0.0]])
    w = np.array([[-1.0, 0.0]])
    assert rounding_deficit(P, np.zeros((2, 2)), w, 0.25, 1e4)[0] == 0.0
    moving = np.array([[1.0, 0.0], [1.0, 0.0]])
    d = rounding_deficit(P, moving, w, 0.25, 1e4)[0]
    assert 0.0 < d < 1e-4


@pytest.mark.parametrize("seed", range(3))
def test_honest_divergence_certificates_hold_for_the_float_plant(seed):
    rng = np.random.default_rng(seed)
    problem = _problem()
    for _ in range(8):
        P = rng.uniform(-20, 20, (2, 2))
        V = rng.uniform(-1.4, 1.4, (2, 2))
        if rng.random() < 0.3:
            V[1] = V[0]  # equal velocities: the case rounding can break
        x = np.concatenate([P, V], axis=1).reshape(-1)
        cert = DivergenceTerminal().certify(problem, x, np.zeros(4))
        if isinstance(cert, str):
            continue
        result = kernel.check(cert, problem)
        assert result.verdict is Verdict.SAFE
        assert _replay_min_distance(problem, x, 10_000) >= PARAMS.d_min
