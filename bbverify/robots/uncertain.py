"""The uncertain robot scenes (Mehmood et al., section 3.1, "Handling Uncertainty").

The controllers are unchanged (they ignore the uncertainty); only the DM's check
changes, to :class:`~bbverify.reachability_checker.ReachabilityChecker` (zonotope
reach sets per agent, pairwise separation over sets, the speed and acceleration
bounds, and the divergence certificate over the final set):

``"sensor"``
    The measured state is off by at most 0.1 in position and 0.1 in velocity (L2,
    each agent), bounded by the outer 16-gon of each disc: 8 + 8 generators per
    agent, 112 for 7 agents, constant over the horizon. In the simulation the true
    state evolves on the plant and the controllers and the DM see a measurement
    drawn (seeded) inside that set.
``"disturbance"``
    Each state component of each agent receives an additive disturbance in
    ``[-0.02, 0.02]`` every step (4 new generators per agent and step; 364 for 7
    agents after 13 steps); the initial error is a tiny box (1e-6). The simulated
    plant draws the disturbances (seeded) from that box.

Disturbance acting forever (default, issue 15, ``proofs/THM-RPI.md``): a
disturbance acting forever on a double integrator admits no terminal divergence
certificate, so the disturbance scene ends every sequence in the terminal *hold*
mode (:mod:`bbverify.robots.hold`): the LBC proposes ``[ac, bc, ..., hold]`` with a
hold point per agent, the plant applies the trusted feedback ``a = -K (x - (h, 0))``
from then on, and the DM's check (:class:`~bbverify.robots.hold.HoldReachabilityChecker`)
proves that every agent stays in a robust positively invariant set around its hold
point, separated and within the limits, for every disturbance at every step.
``persistent_disturbance=False`` keeps the earlier, weaker option: the zero tail
and the divergence certificate under the explicit assumption that the disturbance
stops after the proposal's horizon.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import NDArray

from bbverify.architecture import StepRecord
from bbverify.decision import DecisionModule
from bbverify.errors import InvalidArgument
from bbverify.robots.model import RobotParams, robot_plant
from bbverify.robots.mpc import MPCWeights
from bbverify.robots.system import (
    RobotRun,
    RobotScenario,
    controller_times,
    make_system,
    proposals_of,
    zero_sequence,
)

__all__ = [
    "DISTURBANCE",
    "SENSOR_ERROR",
    "UNCERTAINTIES",
    "reach_sets",
    "run_uncertain_scenario",
    "uncertain_checker",
    "uncertain_scenario",
]

FloatArray = NDArray[np.float64]
UNCERTAINTIES = ("sensor", "disturbance")
#: Paper: sensor error in position and in velocity within an L2 ball of radius 0.1.
SENSOR_ERROR = 0.1
#: Paper: per-step disturbance in [-0.02, 0.02] on every state component.
DISTURBANCE = 0.02


def uncertain_checker(params: RobotParams, uncertainty: str, separation: str = "continuous", *,
                      persistent_disturbance: bool = True) -> Any:
    """The DM's set-based checker for ``uncertainty`` ("sensor" or "disturbance").

    ``separation``: ``"continuous"`` (default, between samples too) or ``"samples"``.
    For "disturbance", ``persistent_disturbance=True`` (default) gives the hold-mode
    checker (sound for a disturbance acting forever, commands of ``2 n + 1``
    entries); False the zero-tail checker that assumes the disturbance stops after
    the horizon (commands of ``2 n`` entries).
    """
    from bbverify.reachability_checker import ReachabilityChecker
    from reach.reachability import BlockLinearSystem
    from reach.sets import Box, Polygon

    if uncertainty not in UNCERTAINTIES:
        raise InvalidArgument(f"uncertainty: expected one of {UNCERTAINTIES}, got {uncertainty!r}")
    system = BlockLinearSystem.double_integrator(params.dt, params.n_agents)
    if uncertainty == "sensor":
        disc = Polygon.outer_regular([0.0, 0.0], SENSOR_ERROR, 16).to_zonotope()
        initial = disc.cartesian_product(disc)
        disturbance = None
    else:
        initial = Box(-1e-6 * np.ones(4), 1e-6 * np.ones(4)).to_zonotope()
        disturbance = Box(-DISTURBANCE * np.ones(4), DISTURBANCE * np.ones(4))
    # RPI hold terminal (issue 15): sound under a persistent disturbance by default.
    hold = disturbance is not None and persistent_disturbance
    checker = ReachabilityChecker(
        system, initial, disturbance, d_min=params.d_min, v_max=params.v_max,
        a_max=params.a_max, persistent_disturbance=hold, separation=separation,
    )
    if hold:
        from bbverify.robots.hold import (
            HoldReachabilityChecker,
            disturbance_box,
            hold_spec,
        )

        return HoldReachabilityChecker(checker, hold_spec(params.dt, disturbance_box(checker.spec)))
    return checker


#: Relative shrink of the MPCs' bounds in the uncertain scenes (ours): the
#: controllers still ignore the uncertainty, but plan below the limits by this much,
#: so that the set-based check is not bound to fail on the speed limit alone (with
#: the deterministic scenes' 1%, every proposal near full speed is rejected).
BOUND_MARGINS = {"sensor": 0.15, "disturbance": 0.25}
#: The BC's speed regularisation in the disturbance scene (ours): with eps = 1 m/s
#: the divergence term rewards outward *speed*, not only direction, so the final
#: relative velocities exceed the velocity spread of the disturbance (12 x 0.02
#: per component) and divergence is provable over the final set.
DISTURBANCE_EPS = 1.0


def uncertain_scenario(uncertainty: str, **overrides: Any) -> RobotScenario:
    """The 7-agent scene of the paper's uncertainty study, run to the targets.

    Reverse switching is on (the controllers are not withheld after a rejection),
    the MPCs plan with :data:`BOUND_MARGINS` below the limits (and, for the
    disturbance scene, the BC uses :data:`DISTURBANCE_EPS`), and the run stops when
    every agent is at its target (at most 70 steps).
    """
    if uncertainty not in UNCERTAINTIES:
        raise InvalidArgument(f"uncertainty: expected one of {UNCERTAINTIES}, got {uncertainty!r}")
    base: dict[str, Any] = {"n_agents": 7, "steps": 70, "stop_when_reached": True,
                            "bound_margin": BOUND_MARGINS[uncertainty]}
    if uncertainty == "disturbance":
        base["weights"] = MPCWeights(eps=DISTURBANCE_EPS)
    base.update(overrides)
    return RobotScenario(**base)


def _in_disc(rng: np.random.Generator, n: int, radius: float) -> FloatArray:
    """n points uniform in the disc of ``radius`` (inside the outer 16-gon)."""
    r = radius * np.sqrt(rng.uniform(0, 1, n))
    t = rng.uniform(0, 2 * np.pi, n)
    return np.stack([r * np.cos(t), r * np.sin(t)], axis=1)


def run_uncertain_scenario(
    scenario: RobotScenario, uncertainty: str,
    progress: Callable[[int, StepRecord], None] | None = None,
    *, persistent_disturbance: bool = True,
) -> RobotRun:
    """Run ``scenario`` with the set-based DM check and simulated uncertainty.

    The trace holds the *true* states; each record's ``x`` is what the controllers
    and the DM saw (the measurement, in the sensor scene). In the disturbance scene
    the disturbance acts at every step; by default the sequences end in the hold
    mode (commands and proposals of ``2 n + 1`` entries, see
    :mod:`bbverify.robots.hold`); ``persistent_disturbance=False`` runs the
    zero-tail check that assumes it stops after each horizon.
    """
    system = make_system(scenario)
    params = system.params
    checker = uncertain_checker(params, uncertainty, scenario.separation_mode,
                                persistent_disturbance=persistent_disturbance)
    real: Any
    # RPI hold terminal (issue 15): the hold-mode loop and plant.
    if uncertainty == "disturbance" and persistent_disturbance:
        from bbverify.robots.hold import HoldModePlant, hold_simplex

        system.bsa.close()
        system.bsa = hold_simplex(system, checker)
        real = HoldModePlant(params.dt, params.n_agents, checker.hold.gain, disturbance=True)
    else:
        system.bsa.dm = DecisionModule(checker, zero_sequence(params))
        real = robot_plant(params, disturbance=uncertainty == "disturbance")
    rng = np.random.default_rng(scenario.seed + 1000)
    n = params.n_agents
    records: list[StepRecord] = []
    x_true = system.x0
    try:
        for i in range(scenario.steps):
            if scenario.stop_when_reached and i > 0 and system.targets_reached(x_true):
                break
            if uncertainty == "sensor":
                noise = np.concatenate([_in_disc(rng, n, SENSOR_ERROR), _in_disc(rng, n, SENSOR_ERROR)], axis=1)
                x_seen = x_true + noise.reshape(-1)
                record = system.bsa.step(x_seen)
                x_next = real.step(x_true, record.u)
            else:
                w = rng.uniform(-DISTURBANCE, DISTURBANCE, 4 * n)
                record = system.bsa.step(x_true)
                x_next = real.step(x_true, record.u, w)
            record = dataclasses.replace(record, x_next=x_next)
            records.append(record)
            system.after_step(i, record)
            if progress is not None:
                progress(i, record)
            x_true = x_next
    finally:
        system.bsa.close()
    trace = system.bsa._trace(system.x0, records)
    observed = np.array([r.x for r in records]).reshape(-1, 4 * n) if uncertainty == "sensor" else None
    ac_time, bc_time = controller_times(system, records)
    return RobotRun(scenario, params, trace, system.goals, proposals_of(records), ac_time, bc_time, observed)


def reach_sets(checker: Any, x: FloatArray, commands: FloatArray) -> list[list[FloatArray]]:
    """Each agent's position reach set at every step, as polygon vertices.

    Returns
    -------
    list
        ``out[k][i]``: vertices ``(v, 2)`` (counter-clockwise) of agent ``i``'s
        position set at step ``k = 0 .. K``. Soundness: each polygon contains the
        exact reachable positions (the reach library's zonotopes).
    """
    commands = np.asarray(commands, dtype=np.float64)
    seq = checker.spec.plan(commands.shape[0]).propagate(x, commands)
    n = seq.n_agents
    return [[seq.agent(k, i, (0, 1)).vertices() for i in range(n)] for k in range(seq.horizon + 1)]


# RPI hold terminal (issue 15): plotting views of a hold-mode run.
class ProposalVerdict:
    """A checker stand-in for the reach figure: the reach spec, and the verdict of
    the hold checker on the actual (hold-mode) proposal."""

    def __init__(self, checker: Any, proposal: FloatArray) -> None:
        self.spec = checker.spec
        self._checker = checker
        self._proposal = proposal

    def check(self, x: FloatArray, _: Any) -> Any:
        from bbverify.sequence import CommandSequence

        return self._checker.check(x, CommandSequence(self._proposal))


def acceleration_view(result: RobotRun, checker: Any) -> RobotRun:
    """``result`` with each hold-mode proposal replaced by its nominal accelerations
    (the open-loop part, then the hold feedback's nominal accelerations)."""
    from bbverify.robots.hold import open_loop_view

    views = tuple(None if p is None else open_loop_view(p, result.trace.states[k], checker.plant)
                  for k, p in enumerate(result.proposals))
    return dataclasses.replace(result, proposals=views)
