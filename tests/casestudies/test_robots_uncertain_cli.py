"""Robot case study: the uncertain scenes (set-based DM) and the command line."""

from __future__ import annotations

import argparse

import numpy as np
import pytest

from bbverify import CommandSequence, Verdict, kernel
from bbverify.errors import InvalidArgument
from bbverify.robots import cli, min_pair_distance, robot_plant

uncertain = pytest.importorskip("bbverify.robots.uncertain")


@pytest.mark.parametrize("kind", ["sensor", "disturbance"])
def test_uncertain_smoke_run_is_safe_and_accepts_only_kernel_checked_sets(kind):
    run = uncertain.run_uncertain_scenario(uncertain.uncertain_scenario(kind, steps=4), kind)
    n, p = run.params.n_agents, run.params
    for x in run.trace.states:
        assert min_pair_distance(x, n) >= p.d_min
    checker = uncertain.uncertain_checker(p, kind)
    for k in range(run.trace.steps):
        if run.trace.accepted[k]:
            seen = run.trace.states[k] if run.observed is None else run.observed[k]
            result = checker.check(seen, CommandSequence(run.proposals[k]))
            assert result.verdict is Verdict.SAFE
            again = kernel.check_proposal(result.certificate, checker.problem, seen, run.proposals[k])
            assert again.verdict is Verdict.SAFE
    if kind == "sensor":
        # The DM saw a measurement within 0.1 (position and velocity) of the truth.
        err = (run.observed - run.trace.states[:-1]).reshape(-1, 2)
        assert np.all(np.hypot(err[:, 0], err[:, 1]) <= uncertain.SENSOR_ERROR)


def test_reach_sets_contain_the_nominal_rollout():
    run = uncertain.run_uncertain_scenario(uncertain.uncertain_scenario("sensor", steps=2), "sensor")
    checker = uncertain.uncertain_checker(run.params, "sensor")
    x, commands = run.observed[1], run.proposals[1]
    sets = uncertain.reach_sets(checker, x, commands)
    plant = robot_plant(run.params)
    n = run.params.n_agents
    for k, polys in enumerate(sets):
        P = x.reshape(n, 4)[:, :2]
        for i, verts in enumerate(polys):
            # Inside a counter-clockwise convex polygon: left of every edge.
            edges = np.roll(verts, -1, axis=0) - verts
            rel = P[i] - verts
            assert np.all(edges[:, 0] * rel[:, 1] - edges[:, 1] * rel[:, 0] >= -1e-9)
        if k < len(commands):
            x = plant.step(x, commands[k])


def test_unknown_uncertainty_is_a_clear_error():
    with pytest.raises(InvalidArgument, match="uncertainty"):
        uncertain.uncertain_scenario("wind")


def _cli(argv):
    parser = argparse.ArgumentParser()
    cli.add_arguments(parser)
    return cli.run(parser.parse_args(argv))


def test_cli_runs_prints_the_table_and_writes_figures(tmp_path, capsys):
    code = _cli(["--agents", "3", "--steps", "3", "--out", str(tmp_path), "--no-gif"])
    assert code == 0
    out, err = capsys.readouterr()
    for row in ("minimum separation", "rejections", "targets reached", "DM check time"):
        assert row in out
    assert "\r" not in err  # no progress bar drawn into a non-terminal stderr
    for name in ("robots_3_trajectories.png", "robots_3_snapshots.png", "robots_3_trace.npz"):
        assert (tmp_path / name).stat().st_size > 0


def test_cli_uncertain_run_writes_the_reach_figure(tmp_path, capsys):
    code = _cli(["--agents", "3", "--steps", "2", "--uncertainty", "sensor", "--out", str(tmp_path),
                 "--no-gif", "--quiet"])
    assert code == 0
    out, _ = capsys.readouterr()
    assert "zonotope reachability (sensor)" in out
    assert (tmp_path / "robots_3_sensor_reach.png").stat().st_size > 0


def test_cli_rejects_bad_arguments(capsys):
    assert _cli(["--agents", "1"]) == 2
    assert "--agents must be in 2..50" in capsys.readouterr().err
