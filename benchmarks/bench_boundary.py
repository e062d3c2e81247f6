"""Cost of the trust boundary's copies on the robot and aircraft scenes (on demand, never in CI).

    python benchmarks/bench_boundary.py [--repeats N] [--scene robots|aircraft|both]

In one run, on a 7-agent robot state and an LBC proposal (and on the 15-aircraft
circle's initial state and its LBC proposal), prints medians of:

1. the check and kernel re-check called directly on the objects (no boundary: what
   the DM did before issue #13);
2. the same decision through ``DecisionModule.update`` + ``step`` (every copy of the
   boundary: the DM's, the checker's, the kernel's, the canonical result and
   certificate);
3. the boundary conversions alone,

and the ratio 2 / 1. The machine has 2 shared, noisy cores: the ratio moves with
the load.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_robots import _timeit, states_along_run

from bbverify import CommandSequence, DecisionModule, kernel
from bbverify.boundary import (
    read_proposal,
    trusted_certificate,
    trusted_result,
    trusted_state,
    untrusted_copy,
)
from bbverify.robots import MPCController, RobotParams, make_checker, make_lbc, targets


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--repeats", type=int, default=30)
    parser.add_argument("--scene", choices=["robots", "aircraft", "both"], default="both")
    args = parser.parse_args()
    if args.scene in ("robots", "both"):
        robots(args.repeats)
    if args.scene in ("aircraft", "both"):
        aircraft(max(3, args.repeats // 3))


def compare(name: str, checker: object, x: np.ndarray, proposal: CommandSequence, repeats: int) -> None:
    """Interleaved medians: check + kernel re-check directly, and through the DM."""
    result = checker.check(x, proposal)  # type: ignore[attr-defined]
    if not result.is_safe:
        raise SystemExit(f"{name}: the benchmark proposal is not certified: {result.reason}")
    m = proposal.command_dim
    problem = checker.problem  # type: ignore[attr-defined]

    def direct() -> None:
        r = checker.check(x, proposal)  # type: ignore[attr-defined]
        kernel._check_canonical(r.certificate, problem)

    dm = DecisionModule(checker, CommandSequence(np.zeros((1, m))))  # type: ignore[arg-type]

    def through_dm() -> None:
        d = dm.update(x, proposal)
        assert d.accepted, d.reason
        dm.step()

    direct()
    through_dm()
    times: dict[str, list[float]] = {"direct": [], "dm": []}
    for _ in range(repeats):
        for key, fn in (("direct", direct), ("dm", through_dm)):
            start = time.perf_counter()
            fn()
            times[key].append(time.perf_counter() - start)
    t_direct = float(np.median(times["direct"]))
    t_dm = float(np.median(times["dm"]))
    print(f"{name}: check + kernel re-check, direct: {t_direct * 1e3:9.3f} ms")
    print(f"{name}: DecisionModule.update + step:    {t_dm * 1e3:9.3f} ms")
    print(f"{name}: ratio DM / direct:               {t_dm / t_direct:9.3f}")


def aircraft(repeats: int) -> None:
    """The 15-aircraft circle (90,000 ft, 1,500 ft): the initial state and a certified
    proposal (the LBC's when it is SAFE, else the stored circling sequence)."""
    from bbverify.aircraft.controllers import WaypointAC
    from bbverify.aircraft.scenarios import CircleScenario
    from bbverify.aircraft.system import aircraft_system

    scenario = CircleScenario(15, 90000.0)
    bsa, x0, lbc = aircraft_system(scenario, 1500.0)
    with bsa:
        z = np.asarray(WaypointAC(scenario.n)(x0), dtype=np.float64)
        proposal, _ = read_proposal(lbc(x0, z), scenario.n)
        if proposal is None or not bsa.dm.checker.check(x0, proposal).is_safe:
            proposal = bsa.dm.stored
        compare("aircraft 15", bsa.dm.checker, x0, proposal, repeats)


def robots(repeats: int) -> None:
    """The 7-agent paper scene, with the boundary conversions timed alone too."""
    params = RobotParams(n_agents=7)
    states = states_along_run(7, 10)
    x = states[10]
    bc = MPCController(params, "bc")
    ac = MPCController(params, "ac", goals=targets(params, states[0]))
    proposal = make_lbc(params, bc)(x, ac(x))
    checker = make_checker(params, "exact")
    result = checker.check(x, proposal)
    if not result.is_safe:
        raise SystemExit(f"the benchmark proposal is not certified: {result.reason}")
    m = proposal.command_dim

    def direct() -> None:
        r = checker.check(x, proposal)
        assert r.certificate is not None
        kernel._check_canonical(r.certificate, checker.problem)

    dm = DecisionModule(checker, CommandSequence(np.zeros((1, m))))

    def through_dm() -> None:
        dm.update(x, proposal)
        dm.step()

    def boundary_only() -> None:
        xs = trusted_state(x)
        untrusted_copy(xs)
        read_proposal(proposal, m)
        trusted_result(result)
        trusted_certificate(result.certificate)

    # Interleaved, so that a change in the machine's load hits both alike.
    direct()
    through_dm()
    times: dict[str, list[float]] = {"direct": [], "dm": []}
    for _ in range(repeats):
        for name, fn in (("direct", direct), ("dm", through_dm)):
            start = time.perf_counter()
            fn()
            times[name].append(time.perf_counter() - start)
    t_direct = float(np.median(times["direct"]))
    t_dm = float(np.median(times["dm"]))
    t_boundary = _timeit(boundary_only, repeats * 10)
    print(f"check + kernel re-check, direct:      {t_direct * 1e3:9.3f} ms")
    print(f"DecisionModule.update + step:         {t_dm * 1e3:9.3f} ms")
    print(f"boundary conversions alone:           {t_boundary * 1e6:9.1f} us")
    print(f"ratio DM / direct:                    {t_dm / t_direct:9.3f}")


if __name__ == "__main__":
    main()
