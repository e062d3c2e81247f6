"""A user's own system exposed as module attributes (``bbverify fuzz user_system``)."""

import numpy as np

from bbverify import CommandSequence, FunctionPlant, SafetySpec

plant = FunctionPlant(lambda x, u, w: np.array([x[0] + 0.5 * u[0]]), state_dim=1, command_dim=1)
spec = SafetySpec({"below_two": lambda x: 2.0 - x[0], "above_zero": lambda x: x[0]})
initial = CommandSequence([[0.0]])
x0 = np.array([1.0])
command_bounds = (-1.0, 1.0)
steps = 15


def ac(x):
    return np.array([1.0])


def lbc(x, z):
    return [z, [0.0]]
