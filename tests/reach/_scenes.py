"""The reach tests' shared scene: agents with octagon position and velocity discs."""

from __future__ import annotations

import numpy as np

from bbverify.reachability_checker import ReachabilityChecker
from reach import BlockLinearSystem, Box, Polygon

D_MIN = 1.0


def disc_checker(
    N: int, r_pos: float, r_vel: float, w: float, *, separation: str = "continuous",
    prune: bool = True, prune_above: int = 8192,
) -> ReachabilityChecker:
    """N double-integrator agents (dt 0.3), initial uncertainty an outer octagon of
    radius ``r_pos`` (position) times one of ``r_vel`` (velocity), a per-step
    disturbance box of half-width ``w`` (none for 0); d_min 1, v_max 2, a_max 1.5."""
    system = BlockLinearSystem.double_integrator(0.3, N)
    disc_p = Polygon.outer_regular([0, 0], r_pos, 8).to_zonotope()
    disc_v = Polygon.outer_regular([0, 0], r_vel, 8).to_zonotope()
    W = None if w == 0 else Box(-w * np.ones(4), w * np.ones(4))
    return ReachabilityChecker(
        system, disc_p.cartesian_product(disc_v), W, d_min=D_MIN, v_max=2.0, a_max=1.5,
        persistent_disturbance=False, separation=separation, prune=prune, prune_above=prune_above,
    )
