"""The multi-robot plant of Mehmood et al., section 3.1: n planar double integrators.

State layout (fixed everywhere in this package): ``x = [p1x, p1y, v1x, v1y, ...,
pnx, pny, vnx, vny]``, shape ``(4n,)``; command ``a = [a1x, a1y, ..., anx, any]``,
shape ``(2n,)``. Dynamics ``p+ = p + dt v``, ``v+ = v + dt a``.

Parameters (paper, section 3.1, "MPC Parameters"): ``dt = 0.3``, ``d_min = 1.7``,
``a_max = 1.5``, ``v_max = 2``, horizon 10; agents start at rest, evenly spaced on a
circle of radius 10 centred at the origin, each heading for the opposite point.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from bbverify._validation import as_finite_array
from bbverify.errors import DimensionMismatch, InvalidArgument
from bbverify.kernel.divergence import pair_indices, planar_agents_extra
from bbverify.plant import LinearPlant, SafetySpec

__all__ = [
    "RobotParams",
    "agent_view",
    "command_spec",
    "initial_state",
    "min_pair_distance",
    "min_segment_distance",
    "robot_extra",
    "robot_plant",
    "robot_spec",
    "targets",
]

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class RobotParams:
    """Physical and scene parameters (defaults: the paper's).

    Attributes
    ----------
    n_agents
        Number of agents (>= 2).
    dt, v_max, a_max, d_min
        Sampling period, speed bound, acceleration bound and separation distance.
    radius
        Radius of the start circle (centred at the origin).
    horizon
        MPC horizon T (the BC's sequence length).
    """

    n_agents: int = 7
    dt: float = 0.3
    v_max: float = 2.0
    a_max: float = 1.5
    d_min: float = 1.7
    radius: float = 10.0
    horizon: int = 10

    def __post_init__(self) -> None:
        if int(self.n_agents) != self.n_agents or self.n_agents < 2:
            raise InvalidArgument(f"n_agents: expected an integer >= 2, got {self.n_agents!r}")
        if int(self.horizon) != self.horizon or self.horizon < 1:
            raise InvalidArgument(f"horizon: expected an integer >= 1, got {self.horizon!r}")
        for name in ("dt", "v_max", "a_max", "radius"):
            value = getattr(self, name)
            if not np.isfinite(value) or value <= 0:
                raise InvalidArgument(f"{name}: expected a finite number > 0, got {value!r}")
        if not np.isfinite(self.d_min) or self.d_min < 0:
            raise InvalidArgument(f"d_min: expected a finite number >= 0, got {self.d_min!r}")

    @property
    def state_dim(self) -> int:
        """4n."""
        return 4 * self.n_agents

    @property
    def command_dim(self) -> int:
        """2n."""
        return 2 * self.n_agents


def agent_view(x: FloatArray, n_agents: int) -> tuple[FloatArray, FloatArray]:
    """Positions and velocities of a state, each ``(n, 2)`` (views, not copies).

    Raises
    ------
    DimensionMismatch
        If ``x`` is not of shape ``(4 n,)``.
    """
    x = np.asarray(x, dtype=np.float64)
    if x.shape != (4 * n_agents,):
        raise DimensionMismatch(f"x: expected shape ({4 * n_agents},), got {x.shape}")
    agents = x.reshape(n_agents, 4)
    return agents[:, :2], agents[:, 2:]


def robot_plant(params: RobotParams, *, disturbance: bool = False) -> LinearPlant:
    """The block-diagonal double integrator as a :class:`~bbverify.plant.LinearPlant`.

    Parameters
    ----------
    params
        Scene parameters.
    disturbance
        Add ``E = I`` (an additive disturbance on every state component).

    Examples
    --------
    >>> plant = robot_plant(RobotParams(n_agents=2))
    >>> plant.step(np.array([0, 0, 1, 0, 5, 0, 0, 0.]), np.array([0, 1, 0, 0.])).tolist()
    [0.3, 0.0, 1.0, 0.3, 5.0, 0.0, 0.0, 0.0]
    """
    dt = params.dt
    a1 = np.array([[1, 0, dt, 0], [0, 1, 0, dt], [0, 0, 1, 0], [0, 0, 0, 1]], dtype=float)
    b1 = np.array([[0, 0], [0, 0], [dt, 0], [0, dt]], dtype=float)
    n = params.n_agents
    A = np.kron(np.eye(n), a1)
    B = np.kron(np.eye(n), b1)
    E = np.eye(4 * n) if disturbance else None
    return LinearPlant(A, B, E)


def min_pair_distance(x: FloatArray, n_agents: int) -> float:
    """Smallest distance between two agents' positions in state ``x``."""
    P, _ = agent_view(x, n_agents)
    I, J = pair_indices(n_agents)
    d = P[I] - P[J]
    return float(np.min(np.hypot(d[:, 0], d[:, 1])))


def min_segment_distance(x: FloatArray, n_agents: int, dt: float) -> float:
    """Smallest pairwise distance while positions move linearly from ``x`` for ``dt``.

    Notes
    -----
    Between samples the positions are ``p_i + s dt v_i``, ``s`` in ``[0, 1]`` (the
    double integrator's next positions depend on the current velocities only). The
    relative motion ``dp + s e`` with ``e = dt dv`` is closest to 0 at
    ``s* = clip(-dp.e / |e|^2, 0, 1)``.
    """
    P, V = agent_view(x, n_agents)
    I, J = pair_indices(n_agents)
    dp = P[I] - P[J]
    e = dt * (V[I] - V[J])
    ee = np.einsum("ij,ij->i", e, e)
    with np.errstate(invalid="ignore", divide="ignore"):
        s = np.where(ee > 0, -np.einsum("ij,ij->i", dp, e) / np.where(ee > 0, ee, 1.0), 0.0)
    s = np.clip(s, 0.0, 1.0)
    q = dp + s[:, None] * e
    return float(np.min(np.hypot(q[:, 0], q[:, 1])))


def robot_spec(params: RobotParams, *, between_samples: bool = False) -> SafetySpec:
    """The admissible states: separation ``>= d_min`` and speed ``<= v_max``.

    Parameters
    ----------
    params
        Scene parameters.
    between_samples
        Also require the separation between samples (positions moving linearly),
        constraint ``"separation_between_samples"``.

    Returns
    -------
    SafetySpec
        Constraints ``"separation"`` (min pair distance minus ``d_min``), ``"speed"``
        (``v_max`` minus the largest speed) and optionally
        ``"separation_between_samples"``.
    """
    n, d_min, v_max, dt = params.n_agents, params.d_min, params.v_max, params.dt

    def separation(x: FloatArray) -> float:
        return min_pair_distance(x, n) - d_min

    def speed(x: FloatArray) -> float:
        _, V = agent_view(x, n)
        return v_max - float(np.max(np.hypot(V[:, 0], V[:, 1])))

    constraints = {"separation": separation, "speed": speed}
    if between_samples:
        constraints["separation_between_samples"] = lambda x: min_segment_distance(x, n, dt) - d_min
    return SafetySpec(constraints)


def command_spec(params: RobotParams) -> SafetySpec:
    """Admissible commands: every agent's ``|a_i| <= a_max`` (constraint ``"accel"``)."""
    n, a_max = params.n_agents, params.a_max

    def accel(u: FloatArray) -> float:
        a = np.asarray(u, dtype=np.float64).reshape(n, 2)
        return a_max - float(np.max(np.hypot(a[:, 0], a[:, 1])))

    return SafetySpec({"accel": accel})


def robot_extra(params: RobotParams, *, between_samples: bool = False) -> dict[str, object]:
    """The trusted ``Problem.extra`` that declares the agent layout to the kernel."""
    kinds = {"separation": "pairwise_separation", "speed": "velocity_only"}
    if between_samples:
        kinds["separation_between_samples"] = "pairwise_segment"
    return planar_agents_extra(params.n_agents, params.dt, params.d_min, kinds)


def initial_state(params: RobotParams, *, jitter: float = 0.0, seed: int | None = None) -> FloatArray:
    """Agents at rest, evenly spaced on the start circle (agent 0 at angle 0).

    Parameters
    ----------
    params
        Scene parameters.
    jitter
        Standard deviation of a Gaussian perturbation of the start angles, in
        radians (0: the paper's exact symmetric start).
    seed
        Seed of the perturbation.
    """
    if not np.isfinite(jitter) or jitter < 0:
        raise InvalidArgument(f"jitter: expected a finite number >= 0, got {jitter!r}")
    n = params.n_agents
    angles = 2 * np.pi * np.arange(n) / n
    if jitter > 0:
        angles = angles + np.random.default_rng(seed).normal(0.0, jitter, n)
    x = np.zeros((n, 4))
    x[:, 0] = params.radius * np.cos(angles)
    x[:, 1] = params.radius * np.sin(angles)
    return x.reshape(-1)


def targets(params: RobotParams, x0: FloatArray | None = None) -> FloatArray:
    """Each agent's target, the point opposite its start, shape ``(n, 2)``."""
    if x0 is None:
        x0 = initial_state(params)
    x0 = as_finite_array(x0, "x0", shape=(params.state_dim,))
    P, _ = agent_view(x0, params.n_agents)
    return -P.copy()
