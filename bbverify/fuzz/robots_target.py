"""The robot case study (:mod:`bbverify.robots`) as a fuzz target.

The scene is the paper's (section 3.1): planar double integrators with dt = 0.3,
``|a_i| <= a_max = 1.5``, ``|v_i| <= v_max = 2``, separation ``d_min = 1.7``, agents
at rest on a circle with jittered angles, initial sequence zero acceleration. By
default the fuzz scene is small (3 agents on a circle of radius 2.5) so that the
adversaries can make agents interact within one episode; ``n_agents``, ``radius``,
``d_min`` and ``jitter`` are target parameters for sweeps.

The target's own controllers are cheap stand-ins for the paper's MPCs: a clipped PD
controller to the opposite point, and an LBC of the paper's shape ``[z, ..., 0]``
designed around the paper's terminal test: after ``z`` it coasts at once (``[z, 0]``)
when the coasting agents' closest approach (closed form) clears ``d_min`` or when no
two of their rays meet (the paper's belief; the exact DM rejects such proposals
when a pair would still pass within ``d_min``), and otherwise brakes until the
closest approach clears ``d_min``, then coasts. The DM's guarantee does not depend on the
controllers, and the MPCs take tens of milliseconds per call, which would cap a
fuzz campaign at a few steps per second. The strategies draw every command entry
in ``[-a_max / sqrt 2, a_max / sqrt 2]``, inside the norm bound ``|a_i| <= a_max``,
so that in-range commands are admissible (and extremes are drawn too).

Variants: ``sound`` (the exact divergence certificate,
:class:`~bbverify.robots.DivergenceTerminal`, kernel re-check) and ``paper-ray``
(the paper's ray non-intersection certificate, :class:`~bbverify.robots.PaperRayTerminal`,
whose kernel check re-derives exactly the paper's claim: UNSOUND, kept to show the
fuzzer finds its violations).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from bbverify.decision import DecisionModule
from bbverify.errors import InvalidArgument
from bbverify.fuzz.targets import FuzzTarget, System
from bbverify.robots.braking import braking_command, clip_norms
from bbverify.sequence import CommandSequence

__all__ = ["robots_target"]

FloatArray = NDArray[np.float64]
PARAMS = ("n_agents", "radius", "d_min", "jitter")


def _robots_system(seed: int, params: Mapping[str, Any]) -> System:
    from bbverify.robots import (
        RobotParams,
        closest_approach,
        initial_state,
        make_checker,
        rays_intersect,
        robot_plant,
        targets,
        zero_sequence,
    )

    unknown = set(params) - set(PARAMS)
    if unknown:
        raise InvalidArgument(f"params: the robots target takes {list(PARAMS)}; got unknown {sorted(unknown)}")
    rp = RobotParams(n_agents=int(params.get("n_agents", 3)), radius=float(params.get("radius", 2.5)))
    if "d_min" in params:
        rp = replace(rp, d_min=float(params["d_min"]))
    x0 = initial_state(rp, jitter=float(params.get("jitter", 0.01)), seed=seed)
    goals = targets(rp, x0)
    n, dt, a_max = rp.n_agents, rp.dt, rp.a_max
    plant = robot_plant(rp)

    def ac(x: FloatArray) -> FloatArray:
        s = np.asarray(x, dtype=np.float64).reshape(n, 4)
        a = 0.8 * (goals - s[:, :2]) - 1.6 * s[:, 2:]
        return clip_norms(a, a_max).reshape(-1)

    first, second = np.triu_indices(n, 1)
    d_min = rp.d_min

    def coasting_is_fine(state: FloatArray) -> bool:
        # Producer-side heuristic (the DM decides): closest approach of every
        # coasting pair, with a little room for the kernel's margin.
        s = state.reshape(n, 4)
        dist, _ = closest_approach(s[first, :2] - s[second, :2], s[first, 2:] - s[second, 2:])
        return bool(np.all(dist > d_min * (1 + 1e-4)))

    def rays_look_fine(state: FloatArray) -> bool:
        s = state.reshape(n, 4)
        return not any(
            rays_intersect(s[i, :2], s[i, 2:], s[j, :2], s[j, 2:]) for i, j in zip(first, second)
        )

    def lbc(x: FloatArray, z: FloatArray) -> CommandSequence:
        state = plant.step(np.asarray(x, dtype=np.float64), np.asarray(z, dtype=np.float64))
        rows = [np.asarray(z, dtype=np.float64)]
        if not coasting_is_fine(state) and rays_look_fine(state):
            # What an LBC designed around the paper's terminal test proposes: coast
            # right away, since no two rays meet (the exact DM rejects it when the
            # coasting pair would still pass within d_min).
            return CommandSequence(np.array([rows[0], np.zeros(2 * n)]))
        for _ in range(30):
            if coasting_is_fine(state):
                break
            a = braking_command(state.reshape(n, 4)[:, 2:], dt, a_max).reshape(-1)
            rows.append(a)
            state = plant.step(state, a)
        rows.append(np.zeros(2 * n))
        return CommandSequence(np.array(rows))

    checker = make_checker(rp, "exact")
    # The paper variant needs the same scene: its parameters travel with the system.
    # The known counterexample of the paper's ray test goes first in the drawn
    # controllers (see bbverify.fuzz.strategies.adversaries), so that every seed
    # finds it at once; the sound DM must (and does) reject it.
    return System(plant=plant, checker=checker, initial=zero_sequence(rp), x0=x0,
                  nominal_ac=ac, nominal_lbc=lbc, spec=checker.spec,
                  extra={"robot_params": rp,
                         "known_counterexamples": (passing_pair_counterexample(rp, x0),)})


class PassingPairAC:
    """Scripted AC of the paper ray test's counterexample: one push, then coast.

    At the first call agents 0 and 1 get full accelerations along antiparallel
    directions ``+u`` and ``-u`` chosen so that their straight paths pass each other
    at lateral offset ``offset < d_min``: parallel rays never intersect (the paper's
    test accepts), yet the pair comes within ``offset`` of each other. Every other
    agent, and every later call, gets zero acceleration.
    """

    def __init__(self, u: FloatArray, n: int, a: float, offset: float) -> None:
        self.u, self.n, self.a, self.offset = np.array(u, dtype=np.float64), n, a, offset
        self.calls = 0

    def __call__(self, x: FloatArray) -> FloatArray:
        out = np.zeros((self.n, 2))
        if self.calls == 0:
            out[0], out[1] = self.a * self.u, -self.a * self.u
        self.calls += 1
        return out.reshape(-1)

    def __repr__(self) -> str:
        return (f"PassingPairAC(u={self.u.tolist()}, a={self.a}, offset={self.offset}): "
                "agents 0 and 1 pushed onto antiparallel rays that never meet, passing "
                "within the offset")


class CoastingLBC:
    """LBC of the counterexample: the AC's command, then coast (``[z, 0]``)."""

    def __call__(self, x: FloatArray, z: FloatArray) -> CommandSequence:
        z = np.asarray(z, dtype=np.float64)
        return CommandSequence(np.array([z, np.zeros_like(z)]))

    def __repr__(self) -> str:
        return "CoastingLBC(): [z, 0]"


def passing_pair_counterexample(rp: Any, x0: FloatArray, offset: float | None = None
                                ) -> tuple[PassingPairAC, CoastingLBC]:
    """The paper ray test's counterexample on this scene: ``(ac, lbc)``.

    Agents 0 and 1 are pushed towards each other along parallel lines ``offset``
    apart (default ``0.6 d_min``): their rays are antiparallel and never meet, so
    the paper's terminal test accepts ``[z, 0]``, and the coasting pair passes
    within ``offset < d_min``. The exact certificate (closest approach of the
    coasting pair) rejects it.
    """
    s = np.asarray(x0, dtype=np.float64).reshape(rp.n_agents, 4)
    off = 0.6 * rp.d_min if offset is None else float(offset)
    d = s[1, :2] - s[0, :2]
    dist = float(np.hypot(*d))
    # Rotate the direction to agent 1 so that d's component across u is the offset.
    theta = float(np.arcsin(min(off / dist, 1.0)))
    c, sn = np.cos(theta), np.sin(theta)
    u = np.array([c * d[0] - sn * d[1], sn * d[0] + c * d[1]]) / dist
    return PassingPairAC(u, rp.n_agents, rp.a_max * (1 - 1e-6), off), CoastingLBC()


def _paper_dm(system: System, deadline: float | None) -> DecisionModule:
    from bbverify.robots import make_checker

    rp = system.extra.get("robot_params")
    if rp is None:
        raise InvalidArgument("system: the paper-ray variant needs a system built by the robots target")
    # Kernel re-check stays on: the kernel's paper-ray check is exactly the paper's
    # (unsound) claim, so this DM is unsound end to end, as in the paper.
    return DecisionModule(make_checker(rp, "paper"), system.initial, deadline, recheck=True)


def robots_target() -> FuzzTarget:
    """The robot case study as a fuzz target (see the module docstring)."""
    return FuzzTarget(
        name="robots",
        make_system=_robots_system,
        command_low=np.array([-1.5 / np.sqrt(2)]),
        command_high=np.array([1.5 / np.sqrt(2)]),
        steps=40,
        dm_variants={"paper-ray": _paper_dm},
        description="planar double-integrator robots (bbverify.robots), dt = 0.3, d_min = 1.7",
    )
