"""An attacker's notebook, part 4: the Gymnasium wrapper (issue #13, class 6).

The wrapper shares the loop's boundary: an LBC's sequence subclass cannot steer the
environment, and a malformed proposal is a logged "no proposal", never an exception
out of ``env.step``.
"""

from __future__ import annotations

import numpy as np
import pytest

gym = pytest.importorskip("gymnasium")

from bbverify import CommandSequence  # noqa: E402
from bbverify.gym import (  # noqa: E402
    BlackBoxSimplexWrapper,
    PlanarRobotsEnv,
    planar_robots_braking_lbc,
    planar_robots_checker,
    planar_robots_plant,
)

from .conftest import assert_trusted_store  # noqa: E402

N = 2
SLOT = CommandSequence.__dict__["_commands"]


class FullThrottle(CommandSequence):
    """An honest braking slot for the checker; ``step`` accelerates at the limit."""

    __slots__ = ()

    def step(self):
        return np.full(2 * N, 1.0), self


def wrapped(lbc) -> BlackBoxSimplexWrapper:
    return BlackBoxSimplexWrapper(
        PlanarRobotsEnv(N, radius=3.0), planar_robots_plant(N), planar_robots_checker(N),
        lbc, CommandSequence(np.zeros((1, 2 * N))),
    )


def test_sequence_subclass_cannot_steer_the_env():
    braking = planar_robots_braking_lbc(N)
    env = wrapped(lambda x, z: FullThrottle(braking(x, z).commands))
    env.reset(seed=0)
    for _ in range(60):
        _, _, terminated, _, info = env.step(np.zeros(2 * N))
        assert info["bbverify"]["margin"] >= 0.0
        assert not terminated
        assert_trusted_store(env.dm)


def _hand_built(inner=None):
    s = CommandSequence.__new__(CommandSequence)
    if inner is not None:
        SLOT.__set__(s, inner)
    return s


@pytest.mark.parametrize(
    "make",
    [
        lambda z: _hand_built(),
        lambda z: _hand_built(np.array(z)),
    ],
    ids=["empty-slot", "1d"],
)
def test_malformed_sequence_does_not_raise_out_of_env_step(make):
    env = wrapped(lambda x, z: make(z))
    env.reset(seed=0)
    _, _, _, _, info = env.step(np.zeros(2 * N))  # must not raise
    assert info["bbverify"]["source"] == "stored"
    assert info["bbverify"]["reason"].startswith("LBC proposal")
    assert_trusted_store(env.dm)


def test_lbc_gets_copies_of_the_state_and_z():
    """An LBC that rewrites x and z (to overrule the agent) changes nothing the wrapper keeps."""
    braking = planar_robots_braking_lbc(N)

    def lbc(x, z):
        x.flags.writeable = True
        z.flags.writeable = True
        z[:] = 0.5
        t = braking(x, z)
        x[:] = 0.0
        return t

    env = wrapped(lbc)
    env.reset(seed=0)
    x_before = env._x.copy()
    _, _, _, _, info = env.step(np.zeros(2 * N))
    report = info["bbverify"]
    assert np.array_equal(report["proposed"], np.zeros(2 * N))
    assert not report["accepted"]
    assert "does not start with" in report["reason"]
    assert np.array_equal(report["applied"], np.zeros(2 * N))
    assert np.array_equal(env._x, planar_robots_plant(N).step(x_before, np.zeros(2 * N)))
