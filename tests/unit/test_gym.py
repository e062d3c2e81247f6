"""The Gymnasium safety wrapper on our own robot scene: random and adversarial agents
never leave the admissible set."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

gym = pytest.importorskip("gymnasium")

from bbverify import CommandSequence, InvalidArgument  # noqa: E402
from bbverify.gym import (  # noqa: E402
    BlackBoxSimplexWrapper,
    PlanarRobotsEnv,
    planar_robots_braking_lbc,
    planar_robots_checker,
    planar_robots_plant,
)


def wrapped(n: int, radius: float = 3.0, **limits) -> BlackBoxSimplexWrapper:
    # The DM's model and specification must be the environment's own.
    return BlackBoxSimplexWrapper(
        PlanarRobotsEnv(n, radius=radius, **limits), planar_robots_plant(n),
        planar_robots_checker(n, **limits),
        planar_robots_braking_lbc(n), CommandSequence(np.zeros((1, 2 * n))),
    )


def test_robot_env_passes_gymnasiums_checker():
    from gymnasium.utils.env_checker import check_env

    check_env(PlanarRobotsEnv(3), skip_render_check=True)


def test_random_policy_unwrapped_does_violate():
    # The property below could fail: without the DM, random actions crash.
    env = PlanarRobotsEnv(3)
    env.action_space.seed(0)
    env.reset(seed=1)
    crashed = False
    for _ in range(200):
        _, _, terminated, _truncated, _ = env.step(env.action_space.sample())
        if terminated:
            crashed = True
            break
    assert crashed


@settings(max_examples=8, deadline=None)
@given(seed=st.integers(0, 2**16), n=st.integers(2, 4))
def test_random_policy_through_the_wrapper_has_zero_violations(seed, n):
    env = wrapped(n)
    env.action_space.seed(seed)
    env.reset(seed=seed)
    accepted = 0
    for _ in range(120):
        obs, _, terminated, truncated, info = env.step(env.action_space.sample())
        d = info["bbverify"]
        assert d["margin"] >= 0
        assert not terminated
        assert env.safety_spec.min_margin(obs)[1] >= 0
        if d["accepted"]:
            accepted += 1
            np.testing.assert_array_equal(d["applied"], d["proposed"])
        if truncated:
            break
    assert accepted > 0


@settings(max_examples=8, deadline=None)
@given(data=st.data())
def test_adversarial_agent_through_the_wrapper_has_zero_violations(data):
    testing = pytest.importorskip("bbverify.testing")
    n = 2
    env = wrapped(n, radius=1.5, half_width=3.0)
    env.reset(seed=data.draw(st.integers(0, 100)))
    action = st.one_of(testing.commands(2 * n, (-1.0, 1.0)), testing.malformed_commands(2 * n))
    for _ in range(60):
        _obs, _, terminated, _, info = env.step(data.draw(action))
        assert info["bbverify"]["margin"] >= 0
        assert not terminated


def test_info_and_malformed_actions():
    env = wrapped(2)
    env.reset(seed=0)
    _, _, _, _, info = env.step(np.array([np.nan, 0.0, 0.0, 0.0]))
    d = info["bbverify"]
    assert d["proposed"] is None
    assert not d["accepted"]
    assert d["source"] == "stored"
    assert "finite" in d["reason"]
    np.testing.assert_array_equal(d["applied"], np.zeros(4))
    _, _, _, _, info = env.step(np.full(4, 0.5))
    assert info["bbverify"]["accepted"]
    assert info["bbverify"]["source"] == "advanced"


def test_reset_restores_the_initial_sequence_and_checks_it():
    env = wrapped(2)
    env.reset(seed=0)
    env.step(np.full(4, 0.5))
    assert env.dm.stored != env.initial
    env.reset(seed=0)
    assert env.dm.stored == env.initial
    bad = BlackBoxSimplexWrapper(
        PlanarRobotsEnv(2), planar_robots_plant(2), planar_robots_checker(2),
        planar_robots_braking_lbc(2), CommandSequence(np.ones((1, 4))),
    )
    with pytest.raises(InvalidArgument, match="not certified permanently safe"):
        bad.reset(seed=0)


def test_wrapper_argument_errors():
    env = PlanarRobotsEnv(2)
    plant, checker, lbc = planar_robots_plant(2), planar_robots_checker(2), planar_robots_braking_lbc(2)
    with pytest.raises(InvalidArgument, match="plant_model"):
        BlackBoxSimplexWrapper(env, object(), checker, lbc, CommandSequence(np.zeros((1, 4))))
    with pytest.raises(InvalidArgument, match="initial: commands have 2 entries"):
        BlackBoxSimplexWrapper(env, plant, checker, lbc, CommandSequence(np.zeros((1, 2))))
    with pytest.raises(InvalidArgument, match="lbc"):
        BlackBoxSimplexWrapper(env, plant, checker, 3, CommandSequence(np.zeros((1, 4))))
    with pytest.raises(InvalidArgument, match="reset"):
        BlackBoxSimplexWrapper(env, plant, checker, lbc, CommandSequence(np.zeros((1, 4)))).step(np.zeros(4))
    with pytest.raises(InvalidArgument, match="radius"):
        PlanarRobotsEnv(2, radius=9.0)
