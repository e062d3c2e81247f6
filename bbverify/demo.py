"""A small built-in demo: a cart between two walls under Black-Box Simplex.

The plant is a 1-D double integrator ``p' = p + dt v``, ``v' = v + dt a`` with
``dt = 0.25`` (a power of two, so that braking to an exact stop is exact in floating
point), walls at ``p = 0`` and ``p = 10``, speed limit 3 and acceleration limit 1.
The AC is an aggressive, unverified PD controller that chases a target close to the
far wall and overshoots; the LBC proposes ``[z, brake, ..., brake, 0]``. The DM checks
each proposal by simulation with an at-rest terminal certificate.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from bbverify.architecture import BlackBoxSimplex
from bbverify.checkers import AtRest, SimulationChecker
from bbverify.decision import DecisionModule
from bbverify.plant import FunctionPlant, SafetySpec
from bbverify.sequence import CommandSequence
from bbverify.trace import Trace

__all__ = ["cart_plant", "cart_spec", "demo_system", "run_demo"]

DT = 0.25
A_MAX = 1.0
V_MAX = 3.0
WALL_LO, WALL_HI = 0.0, 10.0

FloatArray = NDArray[np.float64]


def _cart(x: FloatArray, u: FloatArray, w: FloatArray) -> FloatArray:
    a = float(np.clip(u[0], -A_MAX, A_MAX))
    return np.array([x[0] + DT * x[1], x[1] + DT * a])


def cart_plant() -> FunctionPlant:
    """The deterministic cart; commands outside ``[-A_MAX, A_MAX]`` saturate."""
    return FunctionPlant(_cart, state_dim=2, command_dim=1)


def cart_spec() -> SafetySpec:
    """Walls and the speed limit, as margins."""
    return SafetySpec({
        "wall_low": lambda x: x[0] - WALL_LO,
        "wall_high": lambda x: WALL_HI - x[0],
        "speed": lambda x: V_MAX - abs(x[1]),
    })


def braking_lbc(x: FloatArray, z: FloatArray) -> CommandSequence:
    """Propose ``z``, then full braking, then the exact stopping command, then 0."""
    state = _cart(x, z, np.zeros(0))
    commands = [np.array(z, dtype=float)]
    for _ in range(200):
        v = state[1]
        if v == 0.0:
            break
        a = -v / DT if abs(v) <= A_MAX * DT else -np.sign(v) * A_MAX
        commands.append(np.array([a]))
        state = _cart(state, commands[-1], np.zeros(0))
    commands.append(np.zeros(1))
    return CommandSequence(np.array(commands))


def aggressive_ac(target: float = 9.0, gain: float = 2.5):
    """A PD controller with too much gain: it overshoots its target into the wall."""

    def ac(x: FloatArray) -> FloatArray:
        return np.array([np.clip(gain * (target - x[0]) - 0.3 * x[1], -A_MAX, A_MAX)])

    return ac


def demo_system(isolation: str | None = None) -> tuple[BlackBoxSimplex, FloatArray]:
    """The demo's Black-Box Simplex system and its initial state (at rest at p = 1)."""
    plant = cart_plant()
    checker = SimulationChecker(plant, cart_spec(), AtRest())
    dm = DecisionModule(checker, CommandSequence(np.zeros((1, 1))))
    bsa = BlackBoxSimplex(plant, aggressive_ac(), braking_lbc, dm, isolation=isolation)
    return bsa, np.array([1.0, 0.0])


def run_demo(steps: int = 80) -> Trace:
    """Run the demo and return its trace."""
    bsa, x0 = demo_system()
    with bsa:
        return bsa.run(x0, steps)
