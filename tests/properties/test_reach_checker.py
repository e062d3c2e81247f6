"""ReachabilityChecker: hypothesis tries to break SAFE verdicts and the kernel re-check.

Whenever the checker says SAFE, no trajectory sampled from the uncertainty sets
(initial states at cube vertices and inside, disturbances likewise) may violate the
separation (at every step and, along the constant-velocity tail, for all t >= 0),
the speed bound or the acceleration bound. Certificates re-check in the kernel, and
tampered ones do not. UNSAFE verdicts carry a replayed violation.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from bbverify import CommandSequence, DecisionModule, Verdict
from bbverify.kernel import check, check_proposal
from bbverify.kernel.reach_certificate import ReachCertificate
from bbverify.reachability_checker import ReachabilityChecker, robot_scene
from reach import BlockLinearSystem, Box, Polygon

SEEDS = st.integers(0, 2**32 - 1)
D_MIN, V_MAX, A_MAX = 1.0, 2.0, 1.5


def _checker(N, r_pos, r_vel, w, dt=0.3):
    system = BlockLinearSystem.double_integrator(dt, N)
    disc_p = Polygon.outer_regular([0, 0], r_pos, 8).to_zonotope()
    disc_v = Polygon.outer_regular([0, 0], r_vel, 8).to_zonotope()
    W = None if w == 0 else Box(-w * np.ones(4), w * np.ones(4))
    return ReachabilityChecker(
        system, disc_p.cartesian_product(disc_v), W, d_min=D_MIN, v_max=V_MAX, a_max=A_MAX,
        persistent_disturbance=False,
    )


@st.composite
def scenes(draw):
    N = draw(st.integers(2, 3))
    K = draw(st.integers(1, 6))
    r_pos = draw(st.floats(1e-3, 0.3))
    r_vel = draw(st.floats(1e-3, 0.3))
    w = draw(st.sampled_from([0.0, 0.0, 0.01, 0.05]))
    rng = np.random.default_rng(draw(SEEDS))
    # Positions spread so that some scenes are safe and some are close calls.
    spread = draw(st.floats(1.0, 6.0))
    X = np.zeros((N, 4))
    X[:, :2] = rng.uniform(-spread, spread, size=(N, 2))
    X[:, 2:] = rng.uniform(-1.2, 1.2, size=(N, 2))
    if draw(st.booleans()):  # push agents apart so terminal certificates exist
        X[:, 2:] += 0.8 * X[:, :2] / (np.hypot(*X[:, :2].T)[:, None] + 1e-9)
    U = rng.uniform(-1.6, 1.6, size=(K, N, 2)) * draw(st.sampled_from([0.0, 0.3, 1.0]))
    U[-1] = 0.0
    return _checker(N, r_pos, r_vel, w), X.reshape(-1), CommandSequence(U.reshape(K, -1))


def _sample_trajectories(checker, x, U, rng, n=60):
    spec = checker.spec
    N, s, K = spec.system.n_agents, 4, U.shape[0]
    G0 = spec.initial.generators
    A, B = spec.system.A, spec.system.B
    out = np.empty((n, K + 1, N, s))
    for t in range(n):
        a = rng.uniform(-1, 1, size=(N, G0.shape[1]))
        if t % 2 == 0:
            a = np.sign(a)
        X = x.reshape(N, s) + spec.initial.center + a @ G0.T
        out[t, 0] = X
        for k in range(K):
            X = X @ A.T + U[k].reshape(N, 2) @ B.T
            if spec.disturbance is not None:
                b = rng.uniform(-1, 1, size=(N, spec.disturbance.n_generators))
                if t % 3 == 0:
                    b = np.sign(b)
                X = X + spec.disturbance.center + b @ spec.disturbance.generators.T
            out[t, k + 1] = X
    return out


def _tail_min_distance(dp, dv):
    """min over t >= 0 of |dp + t dv| (closed form), vectorised."""
    vv = (dv * dv).sum(-1)
    t = np.where(vv > 0, np.maximum(-(dp * dv).sum(-1) / np.where(vv > 0, vv, 1.0), 0.0), 0.0)
    q = dp + t[..., None] * dv
    return np.hypot(q[..., 0], q[..., 1])


@settings(max_examples=60, suppress_health_check=[HealthCheck.too_slow], deadline=None)
@given(scenes(), SEEDS)
def test_safe_verdict_survives_sampled_trajectories(scene, seed):
    checker, x, proposal = scene
    result = checker.check(x, proposal)
    event(f"verdict {result.verdict.name}")
    U = proposal.commands
    N = checker.spec.system.n_agents
    if result.verdict is Verdict.SAFE:
        traj = _sample_trajectories(checker, x, U, np.random.default_rng(seed))
        ia, ja = np.triu_indices(N, 1)
        dp = traj[:, :, ia, :2] - traj[:, :, ja, :2]
        assert np.all(np.hypot(dp[..., 0], dp[..., 1]) > D_MIN)
        assert np.all(np.hypot(traj[..., 2], traj[..., 3]) <= V_MAX)
        assert np.all(np.hypot(*U.reshape(len(U), N, 2).transpose(2, 0, 1)) <= A_MAX)
        dv = traj[:, -1, ia, 2:] - traj[:, -1, ja, 2:]
        assert np.all(_tail_min_distance(dp[:, -1], dv) > D_MIN)
        again = check_proposal(result.certificate, checker.problem, x, U)
        assert again.verdict is Verdict.SAFE, again.reason
    elif result.verdict is Verdict.UNSAFE:
        cx = result.counterexample
        assert cx.margin <= 0.0
        state = cx.state.reshape(N, 4)
        if cx.constraint.startswith("separation("):  # not separation_between_samples(i,j)
            i, j = (int(v) for v in cx.constraint[len("separation("):-1].split(","))
            assert np.hypot(*(state[i, :2] - state[j, :2])) <= D_MIN
        elif cx.constraint.startswith("speed"):
            i = int(cx.constraint[len("speed["):-1])
            assert np.hypot(*state[i, 2:]) > V_MAX


def _safe_scene():
    checker, x, proposal = robot_scene("A")
    result = checker.check(x, proposal)
    assert result.verdict is Verdict.SAFE, result.reason
    return checker, x, proposal, result.certificate


def test_robot_scenes_certify_and_recheck():
    for case in "AB":
        checker, x, proposal = robot_scene(case)
        result = checker.check(x, proposal)
        assert result.verdict is Verdict.SAFE, result.reason
        assert check_proposal(result.certificate, checker.problem, x, proposal.commands).is_safe


def test_persistent_disturbance_gives_unknown():
    checker, x, proposal = robot_scene("B")
    spec = checker.spec
    strict = ReachabilityChecker(
        spec.system, spec.initial, spec.disturbance, d_min=spec.d_min, v_max=spec.v_max,
        a_max=spec.a_max, persistent_disturbance=True,
    )
    result = strict.check(x, proposal)
    assert result.verdict is Verdict.UNKNOWN
    assert "persistent disturbance" in result.reason


def test_at_rest_with_velocity_uncertainty_is_not_certified():
    """Zero command forever with uncertain velocity can drift into a collision: no certificate."""
    checker = _checker(2, 0.05, 0.05, 0.0)
    x = np.array([0.0, 0.0, 0.0, 0.0, 3.0, 0.0, 0.0, 0.0])
    result = checker.check(x, CommandSequence(np.zeros((3, 4))))
    assert result.verdict is Verdict.UNKNOWN
    assert "terminal" in result.reason


def test_collision_course_is_unsafe_with_replayed_counterexample():
    checker = _checker(2, 0.1, 0.1, 0.0)
    x = np.array([0.0, 0.0, 1.0, 0.0, 4.0, 0.0, -1.0, 0.0])
    result = checker.check(x, CommandSequence(np.zeros((8, 4))))
    assert result.verdict is Verdict.UNSAFE
    cx = result.counterexample
    s = cx.state.reshape(2, 4)
    assert np.hypot(*(s[0, :2] - s[1, :2])) <= D_MIN
    assert cx.constraint == "separation(0,1)"


def test_over_acceleration_is_unsafe():
    checker, x, proposal = robot_scene("A")
    U = proposal.commands.copy()
    U[0, 0] = 1.6
    result = checker.check(x, CommandSequence(U))
    assert result.verdict is Verdict.UNSAFE
    assert result.counterexample.constraint.startswith("acceleration")


def test_decision_module_accepts_certified_and_keeps_stored_on_unsafe():
    checker, x, proposal = robot_scene("A")
    dm = DecisionModule(checker, CommandSequence(np.zeros((1, 14))))
    assert dm.update(x, proposal).accepted
    bad = proposal.commands.copy()
    bad[:, :] = 0.0
    bad[:3, 0] = 1.5  # agent 0 swerves: still within a_max, but terminal fails or collides
    decision = dm.update(x, CommandSequence(bad))
    assert not decision.accepted
    assert dm.stored == proposal


# ---------------------------------------------------------------------- tampering
def _tamper(cert, **changes):
    return dataclasses.replace(cert, **changes)


def test_kernel_rejects_tampered_terminal_direction():
    checker, _x, _proposal, cert = _safe_scene()
    bad = _tamper(cert, terminal_directions=-cert.terminal_directions)
    assert check(bad, checker.problem).verdict is not Verdict.SAFE


def test_kernel_rejects_tampered_state():
    checker, x, proposal, cert = _safe_scene()
    x_bad = x.copy()
    x_bad[4:6] = x_bad[0:2] + 0.5  # agent 1 next to agent 0
    bad = _tamper(cert, x0=x_bad)
    assert check(bad, checker.problem).verdict is not Verdict.SAFE
    assert check_proposal(cert, checker.problem, x_bad, proposal.commands).verdict is Verdict.UNKNOWN


def test_kernel_rejects_tampered_commands():
    checker, _x, _proposal, cert = _safe_scene()
    U = cert.commands.copy()
    U[-1, :] = 0.5  # last command no longer zero: no terminal certificate
    assert check(_tamper(cert, commands=U), checker.problem).verdict is not Verdict.SAFE
    U2 = cert.commands.copy()
    U2[0, 0] = 9.0
    assert check(_tamper(cert, commands=U2), checker.problem).verdict is Verdict.UNSAFE


@settings(max_examples=20, deadline=None)
@given(st.integers(0, 2**32 - 1))
def test_kernel_rejects_downgraded_or_rotated_separation_claims(seed):
    """A close pass needs tier 1/2; claiming tier 0 there, or rotating the direction, fails."""
    rng = np.random.default_rng(seed)
    checker = _checker(2, 0.1, 0.05, 0.0)
    # The outer octagon of the 0.1 disc has apothem 0.1 (face normal at pi/8) and
    # circumradius 0.108. Along (nearly) a face normal, |dc| between the exact
    # clearance (d_min + 2 x 0.1009) and the radius bound's (d_min + 2 x 0.1082):
    # tier 0 cannot prove the first step, tiers 1/2 can.
    gap, angle = rng.uniform(1.205, 1.214), np.pi / 8 + rng.uniform(-0.02, 0.02)
    x = np.array([0.0, 0.0, 0.0, 0.0, gap * np.cos(angle), gap * np.sin(angle), 0.0, 0.0])
    x[6:8] = 0.8 * x[4:6] / gap  # agent 1 moves away
    U = np.zeros((3, 4))
    result = checker.check(x, CommandSequence(U))
    assert result.verdict is Verdict.SAFE, result.reason
    cert = result.certificate
    m = cert.separation_method
    assert m[0, 0] > 0
    downgraded = np.where(m > 0, 0, m).astype(np.int8)
    lower0 = check(_tamper(cert, separation_method=downgraded), checker.problem)
    assert lower0.verdict is not Verdict.SAFE
    if np.any(m == 1):
        rot = cert.separation_directions @ np.array([[0.0, 1.0], [-1.0, 0.0]])
        assert check(_tamper(cert, separation_directions=rot), checker.problem).verdict is not Verdict.SAFE


def test_certificate_round_trips_through_json(tmp_path):
    from bbverify import load_certificate, save_certificate

    checker, x, proposal, cert = _safe_scene()
    path = tmp_path / "reach.json"
    save_certificate(cert, path)
    back = load_certificate(path)
    assert isinstance(back, ReachCertificate)
    assert check_proposal(back, checker.problem, x, proposal.commands).is_safe


def test_malformed_certificate_raises():
    from bbverify import MalformedCertificate

    checker, _x, _proposal, cert = _safe_scene()
    with pytest.raises(MalformedCertificate, match="terminal_directions"):
        check(_tamper(cert, terminal_directions=np.zeros((3, 2))), checker.problem)
    with pytest.raises(MalformedCertificate, match="NaN"):
        check(_tamper(cert, terminal_directions=np.full_like(cert.terminal_directions, np.nan)), checker.problem)


def test_close_call_is_decided_sharply():
    """Radius 3.338: SAFE; 3.337: UNSAFE, and the replayed counterexample is a real
    trajectory from the uncertainty set: the verdict is sharp to a millimetre."""
    checker, x, proposal = robot_scene("A", radius=3.338)
    safe = checker.check(x, proposal)
    assert safe.verdict is Verdict.SAFE
    assert check_proposal(safe.certificate, checker.problem, x, proposal.commands).is_safe
    checker, x, proposal = robot_scene("A", radius=3.337)
    bad = checker.check(x, proposal)
    assert bad.verdict is Verdict.UNSAFE
    assert bad.counterexample.margin < 0.0
