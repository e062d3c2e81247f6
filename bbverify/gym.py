"""A Gymnasium safety wrapper: the agent's action is the AC's command.

:class:`BlackBoxSimplexWrapper` puts a Black-Box Simplex decision module between an
agent and a Gymnasium environment. Each ``step(action)``:

1. reads the plant state ``x`` from the environment (``state_fn``);
2. treats ``action`` as the AC's command ``z`` and asks the LBC for a proposal
   ``t = lbc(x, z)`` starting with ``z``;
3. lets the DM accept or reject ``t`` (a rejected, missing or malformed proposal
   leaves the stored sequence in charge);
   The action and the proposal cross into trusted data in :mod:`bbverify.boundary`
   (a sequence subclass or a hand-built instance is never stored or stepped; a
   malformed one is a logged "no proposal", never an exception out of ``step``);
4. applies ``u = dm_step()`` (a fresh copy) to the environment and returns its 5-tuple, with the
   decision under ``info["bbverify"]``: ``proposed`` (z, or None when the action
   was malformed), ``applied`` (u), ``accepted``, ``source`` (``"advanced"`` or
   ``"stored"``), ``reason`` and ``margin`` (the new state's minimum safety margin).

Safety rests on the usual assumption: ``plant_model`` is the environment's
dynamics. :class:`PlanarRobotsEnv` is a small environment of our own (a few
double-integrator robots in a square arena) whose dynamics are exactly
:func:`planar_robots_plant`, for tests and examples.

This module imports gymnasium; the trusted core never imports it.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np
from numpy.typing import NDArray

from bbverify._validation import as_finite_array
from bbverify.architecture import _starts_with, call_converted
from bbverify.boundary import (
    read_command,
    read_proposal,
    trusted_sequence,
    untrusted_copy,
)
from bbverify.checkers import AtRest, Checker, SimulationChecker
from bbverify.decision import DecisionModule
from bbverify.errors import InvalidArgument
from bbverify.isolation import InProcessRunner
from bbverify.plant import FunctionPlant, Plant, SafetySpec
from bbverify.sequence import CommandSequence

__all__ = [
    "BlackBoxSimplexWrapper",
    "PlanarRobotsEnv",
    "planar_robots_braking_lbc",
    "planar_robots_checker",
    "planar_robots_plant",
    "planar_robots_spec",
]

FloatArray = NDArray[np.float64]


def _observation_state(env: gym.Env[Any, Any], obs: Any) -> FloatArray:
    return np.asarray(obs, dtype=np.float64)


class BlackBoxSimplexWrapper(gym.Wrapper):  # type: ignore[type-arg]
    """Wrap ``env`` so that every action passes through a Black-Box Simplex DM.

    Parameters
    ----------
    env
        The environment. Its action is the plant command, shape ``(m,)``.
    plant_model
        The DM's model of the environment's dynamics (assumed exact).
    checker
        The DM's checker (e.g. a :class:`~bbverify.checkers.SimulationChecker` on
        ``plant_model``).
    lbc
        ``lbc(x, z) -> t``, a sequence starting with ``z``.
    initial
        The initial stored sequence, permanently safe from every reset state.
    state_fn
        ``state_fn(env, obs) -> x``, the plant state ``(n,)`` (default: the
        observation itself).
    deadline
        Seconds the DM's check may take (None: no cap).
    lbc_deadline
        Seconds the LBC may take (None: no cap).
    spec
        Safety specification for ``info["bbverify"]["margin"]`` (default: the
        checker's ``spec``).
    verify_initial
        Check on every reset that ``initial`` is certified permanently safe from the
        reset state, and raise otherwise (default True: Theorem 1's hypothesis).

    Raises
    ------
    InvalidArgument
        On a malformed argument, or from :meth:`reset` when ``initial`` is not
        certified from the reset state.

    Examples
    --------
    >>> env = BlackBoxSimplexWrapper(PlanarRobotsEnv(n_agents=2), planar_robots_plant(2),
    ...     planar_robots_checker(2), planar_robots_braking_lbc(2), CommandSequence(np.zeros((1, 4))))
    >>> obs, info = env.reset(seed=0)
    >>> obs, reward, terminated, truncated, info = env.step(np.ones(4))
    >>> sorted(info["bbverify"])
    ['accepted', 'applied', 'margin', 'proposed', 'reason', 'source']
    """

    def __init__(
        self,
        env: gym.Env[Any, Any],
        plant_model: Plant,
        checker: Checker,
        lbc: Callable[[FloatArray, FloatArray], Any],
        initial: CommandSequence,
        state_fn: Callable[[gym.Env[Any, Any], Any], Any] | None = None,
        *,
        deadline: float | None = None,
        lbc_deadline: float | None = None,
        spec: SafetySpec | None = None,
        verify_initial: bool = True,
    ) -> None:
        super().__init__(env)
        if not isinstance(plant_model, Plant):
            raise InvalidArgument(f"plant_model: expected a Plant, got {type(plant_model).__name__}")
        if not hasattr(checker, "check"):
            raise InvalidArgument(f"checker: expected a Checker, got {type(checker).__name__}")
        if not callable(lbc):
            raise InvalidArgument(f"lbc: expected a callable lbc(x, z), got {type(lbc).__name__}")
        if not issubclass(type(initial), CommandSequence):
            raise InvalidArgument(f"initial: expected a CommandSequence, got {type(initial).__name__}")
        initial = trusted_sequence(initial, name="initial")
        if initial.command_dim != plant_model.command_dim:
            raise InvalidArgument(
                f"initial: commands have {initial.command_dim} entries, the plant takes "
                f"{plant_model.command_dim}"
            )
        self.plant_model = plant_model
        self.checker = checker
        self.initial = initial
        self.state_fn = state_fn or _observation_state
        self.deadline = deadline
        self.lbc_deadline = lbc_deadline
        self.safety_spec = spec if spec is not None else getattr(checker, "spec", None)
        self.verify_initial = verify_initial
        self._runner = InProcessRunner({"lbc": lbc})
        self.dm = DecisionModule(checker, initial, deadline)
        self._x: FloatArray | None = None

    def _state(self, obs: Any) -> FloatArray:
        return as_finite_array(
            self.state_fn(self.env, obs), "state_fn(env, obs)", shape=(self.plant_model.state_dim,)
        )

    def reset(self, **kwargs: Any) -> tuple[Any, dict[str, Any]]:
        """Reset the environment and the DM's stored sequence to ``initial``."""
        obs, info = self.env.reset(**kwargs)
        self.dm = DecisionModule(self.checker, self.initial, self.deadline)
        self._x = self._state(obs)
        if self.verify_initial:
            decision = self.dm.verify_initial(self._x)
            if not decision.accepted:
                raise InvalidArgument(
                    "initial: the initial stored sequence is not certified permanently safe "
                    f"from the reset state ({decision.reason})"
                )
        return obs, info

    def step(self, action: Any) -> tuple[Any, Any, bool, bool, dict[str, Any]]:
        """Propose ``action`` as the AC's command; apply the DM's command instead."""
        if self._x is None:
            raise InvalidArgument("step: call reset() before step()")
        x = self._x
        m = self.plant_model.command_dim
        # The agent's action and the LBC's proposal cross into trusted data in the
        # boundary; the LBC gets copies of x and z.
        z, fault = read_command(action, m, "AC command")
        proposal: CommandSequence | None = None
        if z is not None:
            proposal, fault = call_converted(
                self._runner, "lbc", (untrusted_copy(x), untrusted_copy(z)), self.lbc_deadline,
                lambda value: read_proposal(value, m, "LBC proposal"),
            )
            if proposal is not None:
                proposal, fault = _starts_with(proposal, z)
        decision = self.dm.update(x, proposal) if proposal is not None else None
        u = self.dm.step()
        accepted = decision is not None and decision.accepted
        obs, reward, terminated, truncated, info = self.env.step(untrusted_copy(u))
        self._x = self._state(obs)
        margin = float("nan") if self.safety_spec is None else float(self.safety_spec.min_margin(self._x)[1])
        info = dict(info)
        info["bbverify"] = {
            "proposed": None if z is None else z.copy(),
            "applied": u.copy(),
            "accepted": accepted,
            "source": "advanced" if accepted else "stored",
            "reason": fault if decision is None else decision.reason,
            "margin": margin,
        }
        return obs, reward, terminated, truncated, info


# ------------------------------------------------------------------ a robot scene

_DT = 0.25  # a power of two: braking to an exact stop is exact in floating point


def _robots_step(x: FloatArray, u: FloatArray, a_max: float) -> FloatArray:
    s = x.reshape(-1, 4)
    a = np.clip(u.reshape(-1, 2), -a_max, a_max)
    out = np.empty_like(s)
    out[:, :2] = s[:, :2] + _DT * s[:, 2:]
    out[:, 2:] = s[:, 2:] + _DT * a
    return out.reshape(-1)


def planar_robots_plant(n_agents: int = 3, a_max: float = 1.0) -> FunctionPlant:
    """n double-integrator robots: state ``[px, py, vx, vy] * n``, command ``[ax, ay] * n``.

    ``p' = p + dt v``, ``v' = v + dt clip(a, -a_max, a_max)`` with dt = 0.25.
    """
    if int(n_agents) != n_agents or n_agents < 1:
        raise InvalidArgument(f"n_agents: expected an integer >= 1, got {n_agents!r}")
    return FunctionPlant(lambda x, u, w: _robots_step(x, u, a_max), 4 * n_agents, 2 * n_agents)


def planar_robots_spec(n_agents: int = 3, *, half_width: float = 5.0, d_min: float = 1.0,
                       v_max: float = 2.0) -> SafetySpec:
    """Pairwise separation ``>= d_min``, inside the arena ``|p| <= half_width``, ``|v| <= v_max``
    (per component)."""

    def separation(x: FloatArray) -> float:
        p = x.reshape(-1, 4)[:, :2]
        if p.shape[0] < 2:
            return float("inf")
        diff = p[:, None, :] - p[None, :, :]
        dist = np.sqrt((diff**2).sum(-1))
        iu = np.triu_indices(p.shape[0], 1)
        return float(dist[iu].min() - d_min)

    return SafetySpec({
        "separation": separation,
        "arena": lambda x: float(half_width - np.abs(x.reshape(-1, 4)[:, :2]).max()),
        "speed": lambda x: float(v_max - np.abs(x.reshape(-1, 4)[:, 2:]).max()),
    })


def planar_robots_checker(n_agents: int = 3, a_max: float = 1.0, **spec_kwargs: float) -> SimulationChecker:
    """Rollout checker with the at-rest terminal certificate for the robot scene."""
    return SimulationChecker(planar_robots_plant(n_agents, a_max),
                             planar_robots_spec(n_agents, **spec_kwargs), AtRest())


def planar_robots_braking_lbc(n_agents: int = 3, a_max: float = 1.0) -> Callable[[FloatArray, FloatArray], CommandSequence]:
    """LBC: ``[z, brake, ..., brake, 0]``, braking every velocity component to exactly 0."""

    def lbc(x: FloatArray, z: FloatArray) -> CommandSequence:
        state = _robots_step(np.asarray(x, dtype=np.float64), np.asarray(z, dtype=np.float64), a_max)
        commands = [np.asarray(z, dtype=np.float64)]
        for _ in range(200):
            v = state.reshape(-1, 4)[:, 2:].reshape(-1)
            if not np.any(v):
                break
            a = np.where(np.abs(v) <= a_max * _DT, -v / _DT, -np.sign(v) * a_max)
            commands.append(a)
            state = _robots_step(state, a, a_max)
        commands.append(np.zeros(2 * n_agents))
        return CommandSequence(np.array(commands))

    return lbc


class PlanarRobotsEnv(gym.Env):  # type: ignore[type-arg]
    """n robots in a square arena, each flying to the opposite point of a circle.

    Observation: the plant state ``[px, py, vx, vy] * n`` (float64). Action:
    accelerations ``[ax, ay] * n`` in ``[-a_max, a_max]``. Reward: minus the mean
    distance to the goals. An episode terminates when the state leaves the
    admissible set (:func:`planar_robots_spec`) and is truncated after
    ``max_steps`` steps. Dynamics: exactly :func:`planar_robots_plant`.

    Parameters
    ----------
    n_agents
        Number of robots (>= 1).
    radius
        Start circle radius (robots start at rest, evenly spaced, slightly jittered
        by the reset seed).
    a_max, half_width, d_min, v_max
        Limits; see :func:`planar_robots_spec`.
    max_steps
        Truncation horizon.
    """

    metadata = {"render_modes": []}  # noqa: RUF012

    def __init__(self, n_agents: int = 3, *, radius: float = 3.0, a_max: float = 1.0,
                 half_width: float = 5.0, d_min: float = 1.0, v_max: float = 2.0,
                 max_steps: int = 200) -> None:
        if int(n_agents) != n_agents or n_agents < 1:
            raise InvalidArgument(f"n_agents: expected an integer >= 1, got {n_agents!r}")
        if not 0 < radius < half_width:
            raise InvalidArgument(f"radius: expected 0 < radius < half_width = {half_width}, got {radius!r}")
        self.n_agents = int(n_agents)
        self.radius = float(radius)
        self.a_max = float(a_max)
        self.max_steps = int(max_steps)
        self.safety_spec = planar_robots_spec(self.n_agents, half_width=half_width, d_min=d_min, v_max=v_max)
        self.action_space = gym.spaces.Box(-a_max, a_max, (2 * self.n_agents,), dtype=np.float64)
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (4 * self.n_agents,), dtype=np.float64)
        self._x = np.zeros(4 * self.n_agents)
        self._goals = np.zeros((self.n_agents, 2))
        self._t = 0

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[FloatArray, dict[str, Any]]:
        """Robots at rest on the start circle (angles jittered by the seed)."""
        super().reset(seed=seed)
        angles = 2 * np.pi * np.arange(self.n_agents) / self.n_agents
        angles = angles + self.np_random.uniform(-0.1, 0.1, self.n_agents)
        p = self.radius * np.stack([np.cos(angles), np.sin(angles)], axis=1)
        self._goals = -p
        self._x = np.concatenate([p, np.zeros_like(p)], axis=1).reshape(-1)
        self._t = 0
        return self._x.copy(), {}

    def step(self, action: Any) -> tuple[FloatArray, float, bool, bool, dict[str, Any]]:
        """Advance the plant by one step of dt = 0.25."""
        u = np.asarray(action, dtype=np.float64).reshape(2 * self.n_agents)
        self._x = _robots_step(self._x, u, self.a_max)
        self._t += 1
        p = self._x.reshape(-1, 4)[:, :2]
        reward = -float(np.linalg.norm(p - self._goals, axis=1).mean())
        terminated = self.safety_spec.min_margin(self._x)[1] < 0
        truncated = self._t >= self.max_steps
        return self._x.copy(), reward, bool(terminated), truncated, {}
