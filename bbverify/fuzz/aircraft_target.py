"""The aircraft case study (:mod:`bbverify.aircraft`) as a fuzz target.

A small fleet (3 F-16s by default) on a circle of 40,000 ft facing its centre, a
1500 ft safety distance, the initial stored sequence "everyone circles clockwise"
(certified by the circling certificate), the DM's :class:`~bbverify.aircraft.checker.FleetChecker`
with the sound diverging-straight-flight certificate. The target's own controllers are
the case study's: the waypoint AC (a collision course at the centre) and the ACAS Xu
look-ahead LBC with the project's networks (horizon 15 periods, to keep episodes fast).
Adversaries draw fleet commands from every code (0..7), invalid values and malformed
arrays, and boundary seekers pick the code whose 2 s step comes closest to the bound.

Parameters (for sweeps): ``n_aircraft``, ``diameter`` (ft), ``safety`` (ft).
Variant ``paper``: the paper's terminal condition (roll < 15 deg and distances
increasing), which is not sound.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from bbverify.decision import DecisionModule
from bbverify.errors import InvalidArgument
from bbverify.fuzz.targets import FuzzTarget, System
from bbverify.sequence import CommandSequence

__all__ = ["aircraft_target"]

PARAMS = ("n_aircraft", "diameter", "safety")


def _aircraft_system(seed: int, params: Mapping[str, Any]) -> System:
    from bbverify.aircraft.acasxu.advisory import load_networks
    from bbverify.aircraft.checker import FleetChecker
    from bbverify.aircraft.controllers import AcasXuLBC, WaypointAC
    from bbverify.aircraft.fleet import CIRCLE, NUM_CODES, FleetPlant
    from bbverify.aircraft.scenarios import CircleScenario

    unknown = set(params) - set(PARAMS)
    if unknown:
        raise InvalidArgument(f"params: the aircraft target takes {list(PARAMS)}; got unknown {sorted(unknown)}")
    n = int(params.get("n_aircraft", 3))
    scenario = CircleScenario(n, float(params.get("diameter", 40000.0)))
    model = scenario.model()
    checker = FleetChecker(model, float(params.get("safety", 1500.0)))
    x0 = scenario.initial_state().reshape(-1)
    initial = CommandSequence(np.full((1, n), float(CIRCLE)))
    lbc = AcasXuLBC(model, load_networks(None), checker, horizon=15)
    choices = tuple(np.full(n, float(c)) for c in range(NUM_CODES))
    return System(plant=FleetPlant(model), checker=checker, initial=initial, x0=x0,
                  nominal_ac=WaypointAC(n), nominal_lbc=lbc, spec=checker.spec,
                  extra={"fleet_model": model, "safety": checker.safety_distance,
                         "command_choices": choices})


def _paper_dm(system: System, deadline: float | None) -> DecisionModule:
    from bbverify.aircraft.checker import FleetChecker, TerminalSettings

    model = system.extra.get("fleet_model")
    if model is None:
        raise InvalidArgument("system: the paper variant needs a system built by the aircraft target")
    checker = FleetChecker(model, float(system.extra["safety"]), TerminalSettings(kind="paper"))
    return DecisionModule(checker, system.initial, deadline)


def aircraft_target() -> FuzzTarget:
    """The aircraft case study as a fuzz target (see the module docstring)."""
    return FuzzTarget(
        name="aircraft",
        make_system=_aircraft_system,
        command_low=np.array([0.0]),
        command_high=np.array([7.0]),
        steps=12,
        dm_variants={"paper": _paper_dm},
        description="F-16 fleet with ACAS Xu (bbverify.aircraft), 2 s decisions, 1500 ft separation",
    )
