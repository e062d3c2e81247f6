"""Braking plans and a producer-side screen for the robots' LBC (untrusted).

The robots' LBC proposes ``[z, bc(x'), 0]`` (:func:`bbverify.robots.system.make_lbc`).
Under a deadline the BC's MPC may return a plan cut short (anytime) or none at all;
the LBC then falls back on the simplest plan that could be certified: apply ``z``,
brake every agent to rest (full braking, the last command of each agent chosen so
that its velocity becomes exactly 0 in floating point), then stay at rest. Agents
at rest keep their distances forever, so such a plan is permanently safe exactly
when no pair comes within ``d_min`` while braking, which the DM checks like any
other proposal (continuous-time separation, the kernel re-check). :func:`looks_safe`
is the LBC's own cheap guess of the DM's answer, used only to choose between the
BC's plan and the braking plan; safety never depends on it.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from bbverify.robots.model import RobotParams, robot_plant
from bbverify.robots.terminal import closest_approach

__all__ = ["braking_command", "braking_plan", "clip_norms", "looks_safe"]

FloatArray = NDArray[np.float64]


def clip_norms(a: FloatArray, a_max: float) -> FloatArray:
    """Rows of ``a`` (shape ``(n, 2)``) scaled to norm just inside ``a_max``."""
    norms = np.hypot(a[:, 0], a[:, 1])
    scale = np.where(norms > a_max, a_max / np.where(norms > 0, norms, 1.0), 1.0)
    # Just inside the bound: the command spec is |a_i| <= a_max, checked in floats.
    return np.asarray(a * scale[:, None] * (1 - 1e-9), dtype=np.float64)


def braking_command(v: FloatArray, dt: float, a_max: float) -> FloatArray:
    """Full braking for velocities ``v`` (shape ``(n, 2)``): ``-v / dt`` clipped to
    ``a_max``; an agent that can stop this step gets the command that makes
    ``v + dt a`` exactly 0 in floating point (so that it is then exactly at rest)."""
    a = clip_norms(-v / dt, a_max)
    can_stop = np.hypot(v[:, 0], v[:, 1]) * (1 + 1e-6) <= a_max * dt
    for i in np.flatnonzero(can_stop):
        for k in range(2):
            ak = -v[i, k] / dt
            for _ in range(8):
                rest = v[i, k] + dt * ak
                if rest == 0.0:
                    break
                ak = float(np.nextafter(ak, -np.inf if rest > 0 else np.inf))
            a[i, k] = ak
    return a


def braking_plan(params: RobotParams, x: FloatArray, max_steps: int = 64) -> FloatArray:
    """Commands ``(k, 2n)`` that brake every agent from state ``x`` to rest (``k >= 1``;
    the last row is all zeros once every agent is at rest, or after ``max_steps``)."""
    plant = robot_plant(params)
    n = params.n_agents
    state = np.asarray(x, dtype=np.float64).reshape(-1)
    rows = []
    for _ in range(max_steps):
        v = state.reshape(n, 4)[:, 2:]
        if not np.any(v):
            break
        u = braking_command(v, params.dt, params.a_max).reshape(-1)
        rows.append(u)
        state = plant.step(state, u)
    rows.append(np.zeros(2 * n))
    return np.asarray(rows, dtype=np.float64)


def looks_safe(params: RobotParams, x: FloatArray, commands: FloatArray, margin: float = 1e-3) -> bool:
    """The LBC's guess whether the DM will accept ``commands`` from ``x``: the samples
    of the rollout keep every pair ``(1 + margin) d_min`` apart and within the speed
    bound, and the agents coasting on the last command's end state never close in
    below ``d_min``. A screen, not a check (between samples it does not look)."""
    plant = robot_plant(params)
    n = params.n_agents
    i, j = np.triu_indices(n, 1)
    state = np.asarray(x, dtype=np.float64).reshape(-1)
    bound = params.d_min * (1 + margin)
    for u in np.asarray(commands, dtype=np.float64).reshape(-1, 2 * n):
        state = plant.step(state, u)
        s = state.reshape(n, 4)
        d = s[i, :2] - s[j, :2]
        if n > 1 and np.min(np.hypot(d[:, 0], d[:, 1])) <= bound:
            return False
        if np.max(np.hypot(s[:, 2], s[:, 3])) > params.v_max:
            return False
    s = state.reshape(n, 4)
    if n > 1:
        dist, _ = closest_approach(s[i, :2] - s[j, :2], s[i, 2:] - s[j, 2:])
        if not np.all(dist > bound):
            return False
    return bool(np.all(np.isfinite(state)))
