"""Case study 1: multi-robot coordination with MPC controllers under Black-Box Simplex.

Mehmood et al., section 3.1: n planar double-integrator agents start at rest on a
circle and cross to the opposite points. The advanced controller (AC) and the
baseline controller (BC) are centralised MPCs; the decision module checks each
proposal ``[ac(x), bc(x'), 0]`` by simulation, pairwise separation and a terminal
divergence certificate (:mod:`bbverify.kernel.divergence`).

Nothing in the trusted core (decision module, kernel, certificates, reach) imports
this package.
"""

from bbverify.robots.model import (
    RobotParams,
    agent_view,
    command_spec,
    initial_state,
    min_pair_distance,
    min_segment_distance,
    robot_extra,
    robot_plant,
    robot_spec,
    targets,
)
from bbverify.robots.mpc import MPCController, MPCWeights, SolveInfo
from bbverify.robots.system import (
    CERTIFICATES,
    RobotRun,
    RobotScenario,
    RobotSystem,
    make_checker,
    make_lbc,
    make_system,
    paper_recovery_scenario,
    paper_stress_scenario,
    run_scenario,
    zero_sequence,
)
from bbverify.robots.terminal import (
    DivergenceTerminal,
    PaperRayTerminal,
    closest_approach,
    rays_intersect,
)

__all__ = [
    "CERTIFICATES",
    "DivergenceTerminal",
    "MPCController",
    "MPCWeights",
    "PaperRayTerminal",
    "RobotParams",
    "RobotRun",
    "RobotScenario",
    "RobotSystem",
    "SolveInfo",
    "agent_view",
    "closest_approach",
    "command_spec",
    "initial_state",
    "make_checker",
    "make_lbc",
    "make_system",
    "min_pair_distance",
    "min_segment_distance",
    "paper_recovery_scenario",
    "paper_stress_scenario",
    "rays_intersect",
    "robot_extra",
    "robot_plant",
    "robot_spec",
    "run_scenario",
    "targets",
    "zero_sequence",
]
