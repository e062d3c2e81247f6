"""Robot case study: smoke runs of both paper scenarios; the full runs are slow."""

from __future__ import annotations

import numpy as np
import pytest

from bbverify import CommandSequence, Verdict, kernel
from bbverify.errors import InvalidArgument
from bbverify.robots import (
    MPCController,
    RobotParams,
    initial_state,
    make_checker,
    make_lbc,
    min_pair_distance,
    paper_recovery_scenario,
    paper_stress_scenario,
    robot_plant,
    run_scenario,
    targets,
)


def assert_safe_run(run):
    """Every executed state is admissible and every accepted step carries a kernel SAFE."""
    n, p = run.params.n_agents, run.params
    for x in run.trace.states:
        assert min_pair_distance(x, n) >= p.d_min
        assert np.max(np.hypot(*x.reshape(n, 4)[:, 2:].T)) <= p.v_max
    for u in run.trace.commands:
        assert np.max(np.hypot(*u.reshape(n, 2).T)) <= p.a_max
    assert run.trace.min_margin >= 0


def test_recovery_scenario_smoke_rejects_and_recovers_on_the_stored_sequence():
    """Scenario 1, cut short after the first rejection: the DM rejects an unsafe
    proposal, the controllers are withheld, the stored sequence keeps everyone safe."""
    run = run_scenario(paper_recovery_scenario(steps=20))
    assert_safe_run(run)
    rej = run.trace.rejections
    assert len(rej) == 1, run.trace.reasons
    k = rej[0]
    assert "violated" in run.trace.reasons[k] or "not certified" in run.trace.reasons[k]
    assert all(s == "advanced" for s in run.trace.sources[:k])
    assert all(s == "stored" for s in run.trace.sources[k:])
    assert all("withheld" in f for f in run.trace.faults[k + 1:])


def test_stress_scenario_smoke_first_steps_are_accepted():
    run = run_scenario(paper_stress_scenario(steps=4))
    assert_safe_run(run)
    assert run.trace.accepted.all()
    assert run.trace.steps == 4


def test_same_seed_same_run_and_another_seed_differs():
    a = run_scenario(paper_stress_scenario(n_agents=4, steps=3, seed=3))
    b = run_scenario(paper_stress_scenario(n_agents=4, steps=3, seed=3))
    c = run_scenario(paper_stress_scenario(n_agents=4, steps=3, seed=4))
    np.testing.assert_array_equal(a.trace.states, b.trace.states)
    assert not np.array_equal(a.trace.states, c.trace.states)


def test_lbc_proposal_is_ac_then_bc_then_zero():
    params = RobotParams(n_agents=3)
    x = initial_state(params)
    ac = MPCController(params, "ac", goals=targets(params))
    bc = MPCController(params, "bc")
    z = ac(x)
    t = make_lbc(params, bc)(x, z)
    assert len(t) == params.horizon + 2
    np.testing.assert_array_equal(t.first, z)
    np.testing.assert_array_equal(t.last, np.zeros(6))
    np.testing.assert_array_equal(t.commands[1:-1], bc.last_plan)


def test_initial_zero_sequence_is_certified_by_both_variants():
    params = RobotParams(n_agents=7)
    x0 = initial_state(params)
    for variant in ("exact", "paper"):
        checker = make_checker(params, variant)
        result = checker.check(x0, CommandSequence(np.zeros((1, 14))))
        assert result.verdict is Verdict.SAFE
        again = kernel.check_proposal(result.certificate, checker.problem, x0, np.zeros((1, 14)))
        assert again.verdict is Verdict.SAFE


def test_between_samples_option_catches_a_pass_through_between_samples():
    """Two agents swap places within one step: both samples are 2 apart, the
    straight-line motion between them passes through each other."""
    params = RobotParams(n_agents=2, v_max=10.0)
    v = 2.0 / params.dt
    x = np.array([-1.0, 0.0, v, 0.0, 1.0, 0.0, -v, 0.0])
    seq = CommandSequence(np.zeros((1, 4)))
    # Both samples are admissible and the agents diverge afterwards, so the sampled
    # check (the paper's, separation="samples") certifies the sequence ...
    assert min_pair_distance(robot_plant(params).step(x, np.zeros(4)), 2) >= params.d_min
    assert make_checker(params, separation="samples").check(x, seq).verdict is Verdict.SAFE
    # ... while the default continuous check finds the pass-through at step 0.
    between = make_checker(params).check(x, seq)
    assert between.verdict is Verdict.UNSAFE
    assert between.counterexample.constraint == "separation_between_samples"
    assert between.counterexample.step == 0


def test_bad_inputs_raise_clear_errors():
    with pytest.raises(InvalidArgument, match="certificate"):
        make_checker(RobotParams(), "rays")
    with pytest.raises(InvalidArgument, match="n_agents"):
        RobotParams(n_agents=1)
    with pytest.raises(InvalidArgument, match="goals"):
        MPCController(RobotParams(n_agents=3), "ac")
    with pytest.raises(InvalidArgument, match="x: expected"):
        MPCController(RobotParams(n_agents=3), "bc")(np.full(12, np.nan))


@pytest.mark.slow
def test_paper_recovery_scenario_full():
    run = run_scenario(paper_recovery_scenario())
    assert_safe_run(run)
    assert len(run.trace.rejections) == 1
    assert run.trace.steps == 32


@pytest.mark.slow
def test_paper_stress_scenario_full_reverse_switching_and_all_targets():
    run = run_scenario(paper_stress_scenario())
    assert_safe_run(run)
    rej = run.trace.rejections
    assert len(rej) >= 1
    # Reverse switching: after some rejection the AC's command actuates again.
    assert any(run.trace.sources[k + 1:].count("advanced") for k in rej)
    assert run.targets_reached == run.params.n_agents


def test_public_api_is_the_documented_list():
    import bbverify.robots as robots

    documented = {
        "CERTIFICATES", "DivergenceTerminal", "MPCController", "MPCWeights", "PaperRayTerminal",
        "RobotParams", "RobotRun", "RobotScenario", "RobotSystem", "SolveInfo", "agent_view",
        "closest_approach", "command_spec", "initial_state", "make_checker", "make_lbc",
        "make_system", "min_pair_distance", "min_segment_distance", "paper_recovery_scenario",
        "paper_stress_scenario", "rays_intersect", "robot_extra", "robot_plant", "robot_spec",
        "run_scenario", "targets", "zero_sequence",
    }
    assert set(robots.__all__) == documented
    assert all(hasattr(robots, name) for name in robots.__all__)
