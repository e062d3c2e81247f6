"""The multi-robot plant of Mehmood et al., section 3.1: n planar double integrators.

State layout (fixed everywhere in this package): ``x = [p1x, p1y, v1x, v1y, ...,
pnx, pny, vnx, vny]``, shape ``(4n,)``; command ``a = [a1x, a1y, ..., anx, any]``,
shape ``(2n,)``. Dynamics ``p+ = p + dt v``, ``v+ = v + dt a``.

Parameters (paper, section 3.1, "MPC Parameters"): ``dt = 0.3``, ``d_min = 1.7``,
``a_max = 1.5``, ``v_max = 2``, horizon 10; agents start at rest, evenly spaced on a
circle of radius 10 centred at the origin, each heading for the opposite point.

Safety (:func:`robot_spec`): every pair at least ``d_min`` apart in continuous time by
default, at the samples and on the straight segments between them (the model holds
each velocity over a step), with a sound rounded-down bound; ``separation="samples"``
is the paper's check at the sampling instants only.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from bbverify._validation import as_finite_array
from bbverify.errors import DimensionMismatch, InvalidArgument
from bbverify.kernel.divergence import pair_indices, planar_agents_extra
from bbverify.plant import LinearPlant, SafetySpec
from reach import _tolerance as tol
from reach.geometry2d import segment_origin_distance

__all__ = [
    "SEPARATIONS",
    "RobotParams",
    "agent_view",
    "command_spec",
    "initial_state",
    "min_pair_distance",
    "min_segment_distance",
    "min_trajectory_distance",
    "robot_extra",
    "robot_plant",
    "resolve_separation",
    "robot_spec",
    "sample_distance_lower",
    "segment_distance_lower",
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


def segment_distance_lower(
    P: FloatArray, V: FloatArray, dt: float, I: NDArray[np.intp], J: NDArray[np.intp]
) -> FloatArray:
    """Sound lower bounds of every pair's closest approach while positions move for ``dt``.

    Vectorised over pairs and over any leading (step) axes.

    Parameters
    ----------
    P, V
        Positions and velocities, shape ``(..., n, 2)``.
    dt
        The sampling period.
    I, J
        The pairs (:func:`~bbverify.kernel.divergence.pair_indices`).

    Returns
    -------
    ndarray, shape ``(..., P)``
        For every pair, a value ``<= min_{t in [0, dt]} |dp + t dv|`` with
        ``dp = p_i - p_j`` and ``dv = v_i - v_j``: the distance from the origin to the
        segment ``[a, a + e]``, ``a = dp``, ``e = dt dv``, rounded down.

    Notes
    -----
    The motion between samples is the plant's: ``p+ = p + dt v`` holds the velocity
    over the step, so between ``t_k`` and ``t_k + dt`` every position moves on the
    straight segment from ``p_k`` to ``p_k + dt v_k`` (quadratic arcs would belong to a
    zero-order-hold double integrator ``p+ = p + dt v + dt^2 a / 2``, which is not
    this model). Closest point: with ``s* = -a.e / |e|^2``, the distance is ``|a|``
    when ``a.e >= 0`` (``s* <= 0``), ``|a + e|`` when ``(a + e).e <= 0``
    (``s* >= 1``), and otherwise the distance to the line, ``|a x e| / |e|``.

    Soundness
    ---------
    Result <= the exact minimum, for the real segment from ``p_k`` to
    ``p_k + dt v_k`` and for the segment to the plant's floating-point next sample
    (they differ by the plant's rounding). The computed value is off by at most a
    few units of roundoff times ``|a| + |e|`` (the differences, ``hypot``, the cross
    product and the quotient; a wrong branch near ``s* = 0`` or ``1`` costs only a
    second-order ``O(u^2)`` term, because the branches agree to first order there),
    and the endpoints move by the plant step's rounding, at most
    ``gamma_(6 n) (|p_i| + |p_j| + dt (|v_i| + |v_j|))`` per coordinate; the
    distance is 1-Lipschitz in the endpoints. :func:`reach._tolerance.margin` of
    the sum of all those magnitudes, with ``6 n + 8`` terms, dominates every one of
    these errors and is subtracted.
    """
    P = np.asarray(P, dtype=np.float64)
    V = np.asarray(V, dtype=np.float64)
    n = P.shape[-2]
    with np.errstate(invalid="ignore", over="ignore"):
        a = P[..., I, :] - P[..., J, :]
        e = dt * (V[..., I, :] - V[..., J, :])
        dist = segment_origin_distance(a, e)
        aP, aV = np.abs(P), np.abs(V)
        scale = (aP[..., I, :] + aP[..., J, :] + dt * (aV[..., I, :] + aV[..., J, :])).sum(axis=-1)
        mag = np.hypot(a[..., 0], a[..., 1]) + np.hypot(e[..., 0], e[..., 1]) + np.sqrt(2.0) * scale
        out: FloatArray = dist - tol.margin(mag, 6 * n + 8)
    # A non-finite intermediate (overflow) must never look like a large distance.
    return np.where(np.isfinite(out), out, -np.inf)


def min_trajectory_distance(states: FloatArray, n_agents: int) -> float:
    """Smallest pairwise distance along a trajectory whose positions move linearly
    between consecutive states (the continuous-time separation of an executed trace).

    ``states`` has shape ``(T, 4 n)``; with one state, its sampled minimum.
    """
    X = np.asarray(states, dtype=np.float64).reshape(-1, n_agents, 4)
    I, J = pair_indices(n_agents)
    P = X[:, :, :2]
    if P.shape[0] < 2:
        d = P[:, I] - P[:, J]
        return float(np.min(np.hypot(d[..., 0], d[..., 1])))
    a = P[:-1, I] - P[:-1, J]
    e = (P[1:, I] - P[1:, J]) - a
    return float(np.min(segment_origin_distance(a, e)))


def sample_distance_lower(P: FloatArray, I: NDArray[np.intp], J: NDArray[np.intp]) -> FloatArray:
    """Sound lower bounds of every pair's distance ``|p_i - p_j|`` at the sample, ``(..., P)``.

    Soundness: result <= the exact distance (``hypot`` of a correctly rounded
    difference is off by at most 3 units of roundoff; the margin of
    :func:`reach._tolerance.margin` dominates that).
    """
    P = np.asarray(P, dtype=np.float64)
    with np.errstate(over="ignore", invalid="ignore"):
        a = P[..., I, :] - P[..., J, :]
        na = np.hypot(a[..., 0], a[..., 1])
        out: FloatArray = na - tol.margin(na, 4)
    return np.where(np.isfinite(out), out, -np.inf)


def min_segment_distance(x: FloatArray, n_agents: int, dt: float) -> float:
    """Smallest pairwise distance while positions move linearly from ``x`` for ``dt``.

    A sound lower bound (rounded down), see :func:`segment_distance_lower`.

    Notes
    -----
    Between samples the positions are ``p_i + s dt v_i``, ``s`` in ``[0, 1]`` (the
    double integrator's next positions depend on the current velocities only).

    Examples
    --------
    >>> x = np.array([-0.5, 1.6, 4.0, 0.0, 0.5, 0.0, -3.0, 0.0])  # they pass mid-step
    >>> round(min_segment_distance(x, 2, 0.3), 9)
    1.6
    """
    P, V = agent_view(x, n_agents)
    I, J = pair_indices(n_agents)
    return float(np.min(segment_distance_lower(P, V, dt, I, J)))


#: Separation semantics of the robots' safety specification: ``"continuous"``
#: (default; every pair ``>= d_min`` at every real time, samples and segments) or
#: ``"samples"`` (the paper's check, at the sampling instants only).
SEPARATIONS = ("continuous", "samples")


def resolve_separation(separation: str | None = None, between_samples: bool | None = None) -> str:
    """The separation mode of ``separation`` / ``between_samples`` (default ``"continuous"``)."""
    if between_samples is not None:
        if separation is not None and separation != ("continuous" if between_samples else "samples"):
            raise InvalidArgument(
                f"separation: {separation!r} contradicts between_samples={between_samples!r}"
            )
        separation = "continuous" if between_samples else "samples"
    if separation is None:
        separation = "continuous"
    if separation not in SEPARATIONS:
        raise InvalidArgument(f"separation: expected one of {SEPARATIONS}, got {separation!r}")
    return separation


def robot_spec(
    params: RobotParams, *, separation: str | None = None, between_samples: bool | None = None
) -> SafetySpec:
    """The admissible states: separation ``>= d_min`` and speed ``<= v_max``.

    Parameters
    ----------
    params
        Scene parameters.
    separation
        ``"continuous"`` (default): the separation holds at the samples and on the
        segment to the next sample (constraint ``"separation_between_samples"``);
        ``"samples"``: at the samples only (the paper's check).
    between_samples
        Older spelling: True for ``"continuous"``, False for ``"samples"``.

    Returns
    -------
    SafetySpec
        Constraints ``"separation"`` (min pair distance minus ``d_min``, rounded
        down), ``"speed"`` (``v_max`` minus the largest speed) and, for continuous
        separation, ``"separation_between_samples"`` (the smallest distance on the
        segment from ``x`` to its successor minus ``d_min``, rounded down; see
        :func:`segment_distance_lower`).

    Notes
    -----
    The segment margin is a function of the state alone (``p+ = p + dt v``: the
    next positions do not depend on the command), so the rollout check and the
    kernel's re-check evaluate it at every state of the rollout; the last state's
    segment, and every later one, lies on the coasting rays that the terminal
    divergence certificate covers for all real ``t >= 0``.
    """
    n, d_min, v_max, dt = params.n_agents, params.d_min, params.v_max, params.dt
    I, J = pair_indices(n)
    mode = resolve_separation(separation, between_samples)

    def separation_margin(x: FloatArray) -> float:
        P, _ = agent_view(x, n)
        return float(np.min(sample_distance_lower(P, I, J))) - d_min

    def speed(x: FloatArray) -> float:
        _, V = agent_view(x, n)
        return v_max - float(np.max(np.hypot(V[:, 0], V[:, 1])))

    def segment(x: FloatArray) -> float:
        P, V = agent_view(x, n)
        return float(np.min(segment_distance_lower(P, V, dt, I, J))) - d_min

    constraints = {"separation": separation_margin, "speed": speed}
    if mode == "continuous":
        constraints["separation_between_samples"] = segment
    return SafetySpec(constraints)


def command_spec(params: RobotParams) -> SafetySpec:
    """Admissible commands: every agent's ``|a_i| <= a_max`` (constraint ``"accel"``)."""
    n, a_max = params.n_agents, params.a_max

    def accel(u: FloatArray) -> float:
        a = np.asarray(u, dtype=np.float64).reshape(n, 2)
        return a_max - float(np.max(np.hypot(a[:, 0], a[:, 1])))

    return SafetySpec({"accel": accel})


def robot_extra(
    params: RobotParams, *, separation: str | None = None, between_samples: bool | None = None
) -> dict[str, object]:
    """The trusted ``Problem.extra`` that declares the agent layout to the kernel.

    ``separation`` / ``between_samples`` as in :func:`robot_spec` (default continuous).
    """
    kinds = {"separation": "pairwise_separation", "speed": "velocity_only"}
    if resolve_separation(separation, between_samples) == "continuous":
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
