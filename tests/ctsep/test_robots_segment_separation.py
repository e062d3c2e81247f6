"""Continuous-time (segment) separation of the robots (issue #14, class 4).

The plant ``p+ = p + dt v`` holds each velocity over a step, so between two samples
every agent moves on a straight segment. The default safety specification checks
every pair on that segment with a sound lower bound; ``separation="samples"`` (and
the paper's certificate) keep the paper's check at the sampling instants only.
"""

from __future__ import annotations

from fractions import Fraction

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from bbverify import CommandSequence, Verdict, kernel
from bbverify.decision import DecisionModule
from bbverify.errors import InvalidArgument
from bbverify.kernel.divergence import pair_indices
from bbverify.robots import RobotParams, make_checker, robot_plant, robot_spec
from bbverify.robots.model import (
    min_trajectory_distance,
    sample_distance_lower,
    segment_distance_lower,
)
from bbverify.robots.system import paper_recovery_scenario
from reach import _tolerance as tol

DT = 0.3
coord = st.floats(-50, 50, allow_nan=False, allow_infinity=False)
vel = st.floats(-4, 4, allow_nan=False, allow_infinity=False)


def exact_min_sq(p: np.ndarray, v: np.ndarray, dt: float) -> Fraction:
    """min over s in [0, 1] of |a + s e|^2 in exact rationals (a = dp, e = dt dv),
    from the float inputs as given (the real-valued segment of the model)."""
    a = [Fraction(float(p[0, k])) - Fraction(float(p[1, k])) for k in range(2)]
    e = [Fraction(dt) * (Fraction(float(v[0, k])) - Fraction(float(v[1, k]))) for k in range(2)]
    ee = e[0] ** 2 + e[1] ** 2
    s = Fraction(0) if ee == 0 else min(max(-(a[0] * e[0] + a[1] * e[1]) / ee, Fraction(0)), Fraction(1))
    q = [a[k] + s * e[k] for k in range(2)]
    return q[0] ** 2 + q[1] ** 2


@given(st.lists(coord, min_size=4, max_size=4), st.lists(vel, min_size=4, max_size=4))
@settings(max_examples=400, deadline=None)
def test_segment_bound_is_below_the_exact_minimum_and_tight(pc, vc):
    """Lower bound <= the exact rational minimum, and within the stated margin of it."""
    P = np.array(pc, dtype=float).reshape(2, 2)
    V = np.array(vc, dtype=float).reshape(2, 2)
    I, J = pair_indices(2)
    lower = float(segment_distance_lower(P, V, DT, I, J)[0])
    exact_sq = exact_min_sq(P, V, DT)
    if lower > 0:
        assert Fraction(lower) ** 2 <= exact_sq
    # Tight: the gap is the subtracted margin (margin(M, 6 n + 8) with M <= the
    # function's magnitude) plus the computed value's own error (a few ulps of M).
    a = P[0] - P[1]
    e = DT * (V[0] - V[1])
    M = np.hypot(*a) + np.hypot(*e) + np.sqrt(2.0) * (np.abs(P).sum() + DT * np.abs(V).sum())
    derived = float(tol.margin(M, 6 * 2 + 8)) + 16 * tol.UNIT_ROUNDOFF * M
    # exact distance - lower <= derived, compared in rationals (a float square root of
    # exact_sq would itself lose digits when exact_sq is subnormal).
    assert exact_sq <= (Fraction(max(lower, 0.0)) + Fraction(derived)) ** 2


@given(st.lists(coord, min_size=12, max_size=12), st.lists(vel, min_size=12, max_size=12))
@settings(max_examples=200, deadline=None)
def test_segment_bound_is_below_dense_sampling_of_the_exact_trajectory(pc, vc):
    """Dense sampling of p + t v (t in [0, dt]) never goes below the bound; and the
    sampled minimum exceeds the bound by at most the sampling error |e| / (2 (N - 1))
    (the distance is 1-Lipschitz in t |dv|) plus the margin."""
    n, N = 6, 2001
    P = np.array(pc, dtype=float).reshape(n, 2)
    V = np.array(vc, dtype=float).reshape(n, 2)
    I, J = pair_indices(n)
    lower = segment_distance_lower(P, V, DT, I, J)
    t = np.linspace(0.0, DT, N)
    Q = P[None] + t[:, None, None] * V[None]
    d = Q[:, I] - Q[:, J]
    dense = np.hypot(d[..., 0], d[..., 1]).min(axis=0)
    assert np.all(lower <= dense)
    e = DT * np.hypot(*(V[I] - V[J]).T)
    assert np.all(dense - lower <= e / (2 * (N - 1)) + 1e-11)


def test_vectorised_over_steps_equals_per_state():
    rng = np.random.default_rng(3)
    P = rng.uniform(-10, 10, (5, 7, 2))
    V = rng.uniform(-2, 2, (5, 7, 2))
    I, J = pair_indices(7)
    batched = segment_distance_lower(P, V, DT, I, J)
    for k in range(5):
        np.testing.assert_array_equal(batched[k], segment_distance_lower(P[k], V[k], DT, I, J))
    assert batched.shape == (5, 21)


@pytest.mark.parametrize("scale", [1e-156, 1e-300, 5e-324, 1e150, 1e300])
def test_tiny_and_huge_scales_stay_below_the_exact_minimum(scale):
    """Gradual underflow (found by hypothesis at 1e-156) and near-overflow scales."""
    rng = np.random.default_rng(11)
    I, J = pair_indices(2)
    for _ in range(50):
        P = rng.normal(size=(2, 2)) * scale
        V = rng.normal(size=(2, 2)) * scale / DT
        lower = float(segment_distance_lower(P, V, DT, I, J)[0])
        if lower > 0:
            assert Fraction(lower) ** 2 <= exact_min_sq(P, V, DT)


def test_overflow_never_looks_like_a_large_distance():
    P = np.array([[1e308, 0.0], [-1e308, 0.0]])
    V = np.array([[1e308, 0.0], [-1e308, 0.0]])
    I, J = pair_indices(2)
    assert segment_distance_lower(P, V, DT, I, J)[0] == -np.inf
    assert sample_distance_lower(P, I, J)[0] == -np.inf


def near_miss_state(d: float = 1.70001, speed: float = 1.99) -> np.ndarray:
    """Two agents passing each other: distance d at both samples, closest mid-step at
    sqrt(d^2 - (speed dt)^2) ~ 1.59."""
    h = speed * DT
    y = np.sqrt(d**2 - h**2)
    return np.array([-h / 2, y / 2, speed, 0.0, h / 2, -y / 2, -speed, 0.0])


def test_regression_near_miss_between_samples_is_rejected_by_default():
    """Issue #14 class 4: 1.70001 at both samples, ~1.59 between them."""
    params = RobotParams(n_agents=2)
    x = near_miss_state()
    seq = CommandSequence(np.zeros((1, 4)))
    x1 = robot_plant(params).step(x, np.zeros(4))
    for state in (x, x1):
        assert np.hypot(*(state[:2] - state[4:6])) == pytest.approx(1.70001, abs=1e-12)
    dip = min_trajectory_distance(np.stack([x, x1]), 2)
    assert 1.58 < dip < 1.6

    default = make_checker(params).check(x, seq)
    assert default.verdict is Verdict.UNSAFE
    assert default.counterexample.constraint == "separation_between_samples"
    assert default.counterexample.step == 0
    assert not DecisionModule(make_checker(params), seq).update(x, seq).accepted

    for checker in (make_checker(params, separation="samples"), make_checker(params, "paper")):
        sampled = checker.check(x, seq)
        assert sampled.verdict is Verdict.SAFE
        again = kernel.check_proposal(sampled.certificate, checker.problem, x, seq.commands)
        assert again.verdict is Verdict.SAFE
        # The kernel re-derives the margins from the *problem's* spec: the same
        # certificate does not pass against the continuous problem.
        strict = kernel.check_proposal(sampled.certificate, make_checker(params).problem, x, seq.commands)
        assert strict.verdict is not Verdict.SAFE


def test_continuous_check_accepts_what_truly_clears_between_samples():
    params = RobotParams(n_agents=2)
    x = near_miss_state(d=2.4)  # mid-step ~2.33
    seq = CommandSequence(np.zeros((1, 4)))
    checker = make_checker(params)
    result = checker.check(x, seq)
    assert result.verdict is Verdict.SAFE
    assert kernel.check_proposal(result.certificate, checker.problem, x, seq.commands).is_safe


def test_separation_modes_and_errors():
    params = RobotParams(n_agents=3)
    assert "separation_between_samples" in robot_spec(params).constraints
    assert "separation_between_samples" not in robot_spec(params, separation="samples").constraints
    assert "separation_between_samples" in make_checker(params).spec.constraints
    assert "separation_between_samples" not in make_checker(params, "paper").spec.constraints
    assert "separation_between_samples" in make_checker(params, "paper", separation="continuous").spec.constraints
    assert paper_recovery_scenario().separation_mode == "continuous"
    assert paper_recovery_scenario(certificate="paper").separation_mode == "samples"
    assert paper_recovery_scenario(between_samples=False).separation_mode == "samples"
    with pytest.raises(InvalidArgument, match="separation"):
        robot_spec(params, separation="between")
    with pytest.raises(InvalidArgument, match="separation"):
        robot_spec(params, separation="samples", between_samples=True)


def test_cli_separation_option(capsys):
    from bbverify.cli import main

    assert main(["run", "robots", "--agents", "3", "--steps", "1", "--quiet",
                 "--separation", "samples"]) == 0
    out = capsys.readouterr().out
    assert "separation checked            samples" in out or "samples" in out.split("separation checked")[1]
    assert main(["run", "robots", "--agents", "3", "--steps", "1", "--quiet"]) == 0
    out = capsys.readouterr().out
    assert "continuous" in out.split("separation checked")[1].splitlines()[0]
    assert "between samples" in out
