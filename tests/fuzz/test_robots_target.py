"""The robot case study as a fuzz target: the exact certificate holds, the paper's
ray certificate is caught by the fuzzer."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("bbverify.robots")
pytest.importorskip("bbverify.testing")

from bbverify import InvalidArgument, Verdict
from bbverify.fuzz import (
    CampaignTask,
    EpisodeConfig,
    load_target,
    replay,
    run_episode,
    run_task,
)


@pytest.fixture(scope="module")
def robots():
    target = load_target("robots")
    return target, target.make_system(0, {})


def test_robots_target_builds_the_paper_scene(robots):
    target, system = robots
    assert set(target.dm_variants) == {"sound", "paper-ray"}
    assert system.plant.state_dim == 12
    assert system.plant.command_dim == 6
    assert system.checker.check(system.x0, system.initial).verdict is Verdict.SAFE
    assert load_target("robots").make_system(0, {"n_agents": 4, "d_min": 1.0}).plant.command_dim == 8
    with pytest.raises(InvalidArgument, match="unknown"):
        target.make_system(0, {"agents": 3})


def test_nominal_robots_episode_is_clean(robots):
    target, system = robots
    cfg = EpisodeConfig(steps=30, ac_deadline=None, lbc_deadline=None, check_deadline=None)
    result = run_episode(target, system, system.nominal_ac, system.nominal_lbc, config=cfg)
    assert result.violation is None
    assert result.losses == []
    assert result.accepted > 0


def test_paper_ray_dm_crashes_where_the_exact_one_does_not(robots, tmp_path):
    # A hand-made overtaking case: agent 1 accelerates along -y and coasts toward
    # agent 2's position, passing beside its (zero-length) ray.
    target, system = robots
    z = np.array([0, 0, 0, -1.0, 0, 0])
    cfg = EpisodeConfig(steps=40, ac_deadline=None, lbc_deadline=None, check_deadline=None)
    paper = run_episode(target, system, lambda x: z, lambda x, zz: [zz, np.zeros(6)],
                        dm="paper-ray", config=cfg)
    exact = run_episode(target, system, lambda x: z, lambda x, zz: [zz, np.zeros(6)],
                        dm="sound", config=cfg)
    assert paper.violation is not None
    # The monitor checks continuous-time separation (the default spec): the pass
    # within d_min shows between samples first.
    assert paper.violation["constraint"] in ("separation", "separation_between_samples")
    assert exact.violation is None
    assert exact.losses == []


def test_sound_robots_campaign_smoke():
    row = run_task(CampaignTask("robots", examples=15, faults=("all",), seed=1)).row
    assert row["violations"] == 0
    assert row["stored_losses"] == 0
    assert row["steps"] == 15 * 40
    assert row["accepted"] > 0


@pytest.mark.slow
def test_fuzzer_finds_and_shrinks_the_paper_ray_violation(tmp_path):
    # The paper's flaw needs a coasting pair on non-intersecting rays that still
    # passes within d_min: hypothesis with seed 1 finds one after about 430
    # episodes (about 1.5 min on this machine); seeds 0-2 all found one within 600
    # episodes in our runs except seed 0 (not within 600).
    out = run_task(CampaignTask("robots", dm="paper-ray", examples=1500, seed=1,
                                out_dir=str(tmp_path)))
    assert out.row["violations"] == 1
    again = replay(out.row["counterexample"])
    assert again.violation is not None
    assert again.violation["constraint"] in ("separation", "separation_between_samples")


@pytest.mark.slow
def test_sound_robots_campaign_long():
    row = run_task(CampaignTask("robots", examples=400, faults=("all",), seed=5)).row
    assert row["violations"] == 0
    assert row["stored_losses"] == 0
