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

Assumption (stated, as in the reach library): for the disturbance scene the
terminal certificate assumes the disturbance stops after the proposal's horizon
(``persistent_disturbance=False``); a disturbance acting forever on a double
integrator admits no terminal divergence certificate.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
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
    make_system,
    proposals_of,
    step_printer,
    zero_sequence,
)

__all__ = [
    "DISTURBANCE",
    "SENSOR_ERROR",
    "UNCERTAINTIES",
    "reach_sets",
    "run_uncertain",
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


def uncertain_checker(params: RobotParams, uncertainty: str, separation: str = "continuous") -> Any:
    """The DM's set-based checker for ``uncertainty`` ("sensor" or "disturbance").

    ``separation``: ``"continuous"`` (default, between samples too) or ``"samples"``.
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
    return ReachabilityChecker(
        system, initial, disturbance, d_min=params.d_min, v_max=params.v_max,
        a_max=params.a_max, persistent_disturbance=False, separation=separation,
    )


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
) -> RobotRun:
    """Run ``scenario`` with the set-based DM check and simulated uncertainty.

    The trace holds the *true* states; each record's ``x`` is what the controllers
    and the DM saw (the measurement, in the sensor scene).
    """
    system = make_system(scenario)
    params = system.params
    checker = uncertain_checker(params, uncertainty, scenario.separation_mode)
    system.bsa.dm = DecisionModule(checker, zero_sequence(params))
    real = robot_plant(params, disturbance=uncertainty == "disturbance")
    rng = np.random.default_rng(scenario.seed + 1000)
    n = params.n_agents
    records: list[StepRecord] = []
    x_true = system.x0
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
    trace = system.bsa._trace(system.x0, records)
    observed = np.array([r.x for r in records]).reshape(-1, 4 * n) if uncertainty == "sensor" else None
    return RobotRun(scenario, params, trace, system.goals, proposals_of(records),
                    np.array(system.timings["ac"]), np.array(system.timings["bc"]), observed)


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


def run_uncertain(args: argparse.Namespace) -> int:
    """The CLI path of ``bbverify run robots --uncertainty ...``."""
    overrides: dict[str, Any] = {"n_agents": args.agents, "seed": args.seed, "solver": args.solver,
                                 "separation": getattr(args, "separation", None)}
    if args.steps is not None:
        overrides["steps"] = args.steps
    scenario = uncertain_scenario(args.uncertainty, **overrides)
    if args.certificate != "exact":
        print("bbverify run robots: --uncertainty always uses the set-based divergence "
              "certificate; --certificate paper is ignored", file=sys.stderr)
    start = time.perf_counter()
    progress = step_printer(scenario.steps, quiet=args.quiet)

    result = run_uncertain_scenario(scenario, args.uncertainty, progress)
    print(f"Robots under Black-Box Simplex with {args.uncertainty} uncertainty: "
          f"{scenario.n_agents} agents, seed {scenario.seed}")
    rows = [(k, v) for k, v in result.table() if k != "certificate"]
    rows.insert(2, ("DM check", f"zonotope reachability ({args.uncertainty})"))
    width = max(len(k) for k, _ in rows)
    for key, value in rows:
        print(f"  {key:<{width}}  {value}")
    print(f"  {'wall time':<{width}}  {time.perf_counter() - start:.1f} s")
    if args.out is not None:
        from bbverify.robots.plots import plot_reach_sets, save_figures

        args.out.mkdir(parents=True, exist_ok=True)
        trace_path = args.out / f"robots_{scenario.n_agents}_{args.uncertainty}_trace.npz"
        result.trace.save(trace_path)
        paths = [trace_path, *save_figures(result, args.out, gif=not args.no_gif,
                                           stem=f"robots_{scenario.n_agents}_{args.uncertainty}")]
        checker = uncertain_checker(result.params, args.uncertainty, scenario.separation_mode)
        k = next((j for j, p in enumerate(result.proposals) if p is not None and result.trace.accepted[j]), None)
        if k is not None:
            # The last accepted proposal before the first rejection (or the last one).
            acc = [j for j, p in enumerate(result.proposals) if p is not None and result.trace.accepted[j]]
            rej = result.trace.rejections
            k = max([j for j in acc if not rej or j < rej[0]] or acc)
            path = args.out / f"robots_{scenario.n_agents}_{args.uncertainty}_reach.png"
            import matplotlib.pyplot as plt

            fig = plot_reach_sets(result, checker, k, path)
            plt.close(fig)
            paths.append(path)
        for path in paths:
            print(f"  wrote {path}")
    return 0
