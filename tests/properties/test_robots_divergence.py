"""Terminal certificates for coasting agents: the exact one holds, the paper's breaks.

Every SAFE verdict is replayed independently of the producer and the kernel: the
zero-acceleration motion is stepped with the plant for many samples, and the
distance between samples is sampled densely.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, find, given, settings
from hypothesis import strategies as st

from bbverify import Verdict, from_dict, kernel, to_dict
from bbverify.errors import MalformedCertificate
from bbverify.kernel.divergence import (
    DivergenceCertificate,
    PaperRayCertificate,
    _fractions,
    _rays_intersect,
    pair_indices,
)
from bbverify.robots.model import RobotParams, robot_plant
from bbverify.robots.system import make_checker
from bbverify.robots.terminal import (
    DivergenceTerminal,
    PaperRayTerminal,
    closest_approach,
)

PARAMS = RobotParams(n_agents=2)
D_MIN = PARAMS.d_min
coord = st.floats(-10, 10, allow_nan=False, width=64)
speed = st.floats(-2, 2, allow_nan=False, width=64)


@st.composite
def pair_states(draw):
    """Two agents at least d_min apart, with velocities of bounded size."""
    p1 = np.array([draw(coord), draw(coord)])
    p2 = np.array([draw(coord), draw(coord)])
    v1 = np.array([draw(speed), draw(speed)])
    v2 = np.array([draw(speed), draw(speed)])
    x = np.concatenate([p1, v1, p2, v2])
    return x


def replay_min_distance(x, n_agents=2, steps=400, substeps=8):
    """Smallest pair distance under zero acceleration, by replaying the motion.

    The plant is stepped once to confirm the coasting motion ``p + dt v``; then
    ``steps`` samples and ``substeps`` points between consecutive samples (positions
    moving linearly) are evaluated directly. A finite replay can miss a late closest
    approach (a very slow relative motion), which only makes a soundness test
    weaker, never wrong; the counterexample tests replay what they claim.
    """
    params = RobotParams(n_agents=n_agents)
    nxt = robot_plant(params).step(x, np.zeros(2 * n_agents)).reshape(n_agents, 4)
    agents = np.asarray(x).reshape(n_agents, 4)
    P, V = agents[:, :2], agents[:, 2:]
    np.testing.assert_allclose(nxt[:, :2], P + params.dt * V, rtol=1e-12, atol=1e-12)
    times = np.arange(steps * substeps) * (params.dt / substeps)
    Q = P[None] + times[:, None, None] * V[None]
    I, J = pair_indices(n_agents)
    d = Q[:, I] - Q[:, J]
    return float(np.min(np.hypot(d[..., 0], d[..., 1])))


def certify(x, variant):
    checker = make_checker(PARAMS, variant)
    terminal = DivergenceTerminal() if variant == "exact" else PaperRayTerminal()
    cert = terminal.certify(checker.problem, x, np.zeros(4))
    if isinstance(cert, str):
        return None, checker.problem
    return cert, checker.problem


@given(pair_states())
@settings(max_examples=300, deadline=None)
def test_exact_certificate_is_sound_under_replay(x):
    """Whenever the kernel accepts the exact certificate, the pair never collides."""
    cert, problem = certify(x, "exact")
    if cert is None:
        return
    result = kernel.check(cert, problem)
    if result.verdict is Verdict.SAFE:
        assert replay_min_distance(x, steps=1200, substeps=4) >= D_MIN


@given(pair_states(), st.lists(st.floats(-3, 3, allow_nan=False), min_size=2, max_size=2))
@settings(max_examples=300, deadline=None)
def test_kernel_is_sound_for_adversarial_witnesses(x, w):
    """A forged witness never makes the kernel accept a pair that later collides."""
    cert = DivergenceCertificate(state=x, command=np.zeros(4), witnesses=np.array([w]))
    problem = make_checker(PARAMS, "exact").problem
    result = kernel.check(cert, problem)
    if result.verdict is Verdict.SAFE:
        assert replay_min_distance(x, steps=1200, substeps=4) >= D_MIN


@given(pair_states())
@settings(max_examples=200, deadline=None)
def test_exact_certificate_is_complete_away_from_the_boundary(x):
    """If the closed-form closest approach clears d_min by a little, it certifies."""
    dp = (x[0:2] - x[4:6])[None]
    dv = (x[2:4] - x[6:8])[None]
    # The closed-form oracle squares dv: when that underflows (subnormal relative
    # velocities) it sees a static pair whose real ray still closes in; skip those.
    assume(not (np.any(dv != 0) and (dv @ dv.T).item() < np.finfo(np.float64).tiny))
    dist, _ = closest_approach(dp, dv)
    cert, problem = certify(x, "exact")
    # Complete up to the rounding allowance of the iterated float plant (issue #14:
    # slow pairs with equal velocities may drift together by rounding before they
    # leave the arena; the kernel needs that much more clearance).
    from bbverify.kernel.divergence import rounding_deficit

    W = (dp + (dv * max(0.0, -(dp @ dv.T).item() / max((dv @ dv.T).item(), 1e-300)))) if dist[0] > 0 else dp
    with np.errstate(invalid="ignore", divide="ignore"):
        W = W / np.hypot(*W[0])
    deficit = float(rounding_deficit(x.reshape(2, 4)[:, :2], x.reshape(2, 4)[:, 2:], W, PARAMS.dt, 1e3)[0])
    if cert is not None:
        assert dist[0] > D_MIN * (1 + 1e-6)
    elif dist[0] > D_MIN * (1 + 1e-6):
        assert not np.isfinite(deficit) or dist[0] - 2 * deficit <= D_MIN * (1 + 1e-5)
        return
    slow = max(np.hypot(*x[2:4]), np.hypot(*x[6:8])) <= PARAMS.v_max
    if dist[0] > D_MIN * (1 + 1e-5) and slow:
        assert kernel.check(cert, problem).verdict is Verdict.SAFE


def _paper_certifies_but_collides(x):
    cert, problem = certify(x, "paper")
    if cert is None or kernel.check(cert, problem).verdict is not Verdict.SAFE:
        return False
    return replay_min_distance(x, steps=200, substeps=4) < D_MIN


def test_hypothesis_finds_a_collision_the_paper_certificate_accepts():
    """The paper's ray check is unsound: hypothesis finds a counterexample by itself."""
    x = find(
        pair_states(), _paper_certifies_but_collides,
        settings=settings(max_examples=5000, database=None, derandomize=True,
                          suppress_health_check=list(HealthCheck)),
    )
    # Replay the counterexample: the paper's certificate re-checks in the kernel ...
    cert, problem = certify(x, "paper")
    assert kernel.check(cert, problem).verdict is Verdict.SAFE
    # ... but the agents come closer than d_min later, and the exact one refuses.
    assert replay_min_distance(x) < D_MIN
    assert certify(x, "exact")[0] is None


def test_overtaking_pair_is_the_classic_counterexample():
    """Parallel lanes 1 apart, one agent overtaking: the rays never meet, yet the
    agents pass within 1 < d_min."""
    x = np.array([0.0, 0.0, 2.0, 0.0, 5.0, 1.0, 0.5, 0.0])
    cert, problem = certify(x, "paper")
    assert cert is not None
    assert kernel.check(cert, problem).verdict is Verdict.SAFE
    assert replay_min_distance(x) < D_MIN
    assert certify(x, "exact")[0] is None


def _orient(a, b, c):
    v = (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0])
    return (v > 0) - (v < 0)


def _on_segment(a, b, c):
    """c on the segment ab, given that the three points are collinear."""
    return min(a[0], b[0]) <= c[0] <= max(a[0], b[0]) and min(a[1], b[1]) <= c[1] <= max(a[1], b[1])


def _segments_intersect(p1, q1, p2, q2):
    """Classic orientation test in exact integer arithmetic (degenerate segments too)."""
    o1, o2 = _orient(p1, q1, p2), _orient(p1, q1, q2)
    o3, o4 = _orient(p2, q2, p1), _orient(p2, q2, q1)
    if o1 != o2 and o3 != o4:
        return True
    return ((o1 == 0 and _on_segment(p1, q1, p2)) or (o2 == 0 and _on_segment(p1, q1, q2))
            or (o3 == 0 and _on_segment(p2, q2, p1)) or (o4 == 0 and _on_segment(p2, q2, q1)))


@given(st.lists(st.integers(-3, 3), min_size=8, max_size=8))
@settings(max_examples=400, deadline=None)
def test_exact_ray_intersection_matches_a_segment_test(values):
    """The kernel's exact ray test (Cramer's rule) agrees with an independent method:
    the orientation test on long segments. For integer data with |entries| <= 3 two
    rays that meet do so at ray parameters <= 36 (Cramer's rule bounds), so segments
    of parameter length 100 meet exactly when the rays do."""
    p_i, v_i, p_j, v_j = (values[k:k + 2] for k in range(0, 8, 2))
    got = _rays_intersect(*(_fractions(np.array(a, dtype=float)) for a in (p_i, v_i, p_j, v_j)))
    L = 100
    end_i = (p_i[0] + L * v_i[0], p_i[1] + L * v_i[1])
    end_j = (p_j[0] + L * v_j[0], p_j[1] + L * v_j[1])
    assert got == _segments_intersect(tuple(p_i), end_i, tuple(p_j), end_j)


# --- refusals ---------------------------------------------------------------


def _safe_cert():
    x = np.array([0.0, 0.0, -1.0, 0.0, 5.0, 0.0, 1.0, 0.0])
    cert, problem = certify(x, "exact")
    assert cert is not None
    return cert, problem


def test_kernel_refuses_nonzero_command():
    cert, problem = _safe_cert()
    bad = dataclasses.replace(cert, command=np.array([0.0, 1e-12, 0.0, 0.0]))
    assert kernel.check(bad, problem).verdict is Verdict.UNKNOWN


def test_kernel_refuses_without_declared_layout():
    cert, problem = _safe_cert()
    bare = dataclasses.replace(problem, extra={})
    assert "does not declare" in kernel.check(cert, bare).reason


def test_kernel_refuses_undeclared_constraints():
    from bbverify.plant import SafetySpec

    cert, problem = _safe_cert()
    spec = SafetySpec({**problem.spec.constraints, "arena": lambda x: 100 - abs(x[0])})
    result = kernel.check(cert, dataclasses.replace(problem, spec=spec))
    assert result.verdict is Verdict.UNKNOWN
    assert "arena" in result.reason


def test_kernel_refuses_a_plant_that_is_not_the_declared_integrator():
    cert, problem = _safe_cert()
    wrong = robot_plant(dataclasses.replace(PARAMS, dt=0.31))
    result = kernel.check(cert, dataclasses.replace(problem, plant=wrong))
    assert result.verdict is Verdict.UNKNOWN
    assert "double integrator" in result.reason


def test_kernel_refuses_a_plant_with_disturbances():
    cert, problem = _safe_cert()
    noisy = robot_plant(PARAMS, disturbance=True)
    assert kernel.check(cert, dataclasses.replace(problem, plant=noisy)).verdict is Verdict.UNKNOWN


def test_kernel_refuses_a_wrong_witness_and_names_the_pair():
    cert, problem = _safe_cert()
    bad = dataclasses.replace(cert, witnesses=-np.asarray(cert.witnesses))
    result = kernel.check(bad, problem)
    assert result.verdict is Verdict.UNKNOWN
    assert "agents 0 and 1" in result.reason


@pytest.mark.parametrize("witnesses", [np.zeros((2, 2)), np.full((1, 2), np.nan), np.zeros(2)])
def test_malformed_witnesses_raise(witnesses):
    cert, problem = _safe_cert()
    with pytest.raises(MalformedCertificate, match="witnesses"):
        kernel.check(dataclasses.replace(cert, witnesses=witnesses), problem)


def test_inadmissible_state_is_unsafe():
    x = np.array([0.0, 0.0, -1.0, 0.0, 1.0, 0.0, 1.0, 0.0])
    cert = DivergenceCertificate(state=x, command=np.zeros(4), witnesses=np.array([[-1.0, 0.0]]))
    problem = make_checker(PARAMS, "exact").problem
    assert kernel.check(cert, problem).verdict is Verdict.UNSAFE


def test_paper_kernel_names_the_intersecting_pair():
    x = np.array([0.0, 0.0, 1.0, 1.0, 5.0, 0.0, -1.0, 1.0])
    cert = PaperRayCertificate(state=x, command=np.zeros(4))
    result = kernel.check(cert, make_checker(PARAMS, "paper").problem)
    assert result.verdict is Verdict.UNKNOWN
    assert "agents 0 and 1 intersect" in result.reason


@pytest.mark.parametrize("variant", ["exact", "paper"])
def test_certificates_round_trip_through_json_and_recheck(variant):
    x = np.array([0.0, 0.0, -1.0, 0.5, 5.0, 0.0, 1.0, 0.0])
    cert, problem = certify(x, variant)
    back = from_dict(to_dict(cert))
    assert type(back) is type(cert)
    assert kernel.check(back, problem).verdict is Verdict.SAFE


def test_divergence_kernel_module_imports_nothing_untrusted():
    """bbverify.kernel.divergence is trusted: no case study, solver or plotting."""
    import json
    import subprocess
    import sys

    code = ("import sys, json, bbverify.kernel.divergence; "
            "print(json.dumps(sorted(sys.modules)))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    loaded = json.loads(out.stdout)
    forbidden = ("bbverify.robots", "bbverify.aircraft", "scipy", "cvxpy", "torch", "matplotlib")
    assert not [m for m in loaded if any(m == f or m.startswith(f + ".") for f in forbidden)]


def test_a_huge_forged_witness_cannot_overflow_the_check_into_safe():
    """Regression: with w = (1e308, 1e308) the products overflow to +inf and the
    unnormalised inequalities read inf >= ...; this pair closes to 0.27 < d_min."""
    x = np.array([1.9, -1.7, -0.95, 1.05, 0.0, 0.0, 0.95, -1.05])
    assert replay_min_distance(x) < D_MIN
    cert = DivergenceCertificate(state=x, command=np.zeros(4), witnesses=np.array([[1e308, 1e308]]))
    result = kernel.check(cert, make_checker(PARAMS, "exact").problem)
    assert result.verdict is Verdict.UNKNOWN


@given(pair_states(), st.lists(st.floats(-1e308, 1e308, allow_nan=False), min_size=2, max_size=2))
@settings(max_examples=200, deadline=None)
def test_kernel_is_sound_for_witnesses_of_any_magnitude(x, w):
    cert = DivergenceCertificate(state=x, command=np.zeros(4), witnesses=np.array([w]))
    result = kernel.check(cert, make_checker(PARAMS, "exact").problem)
    if result.verdict is Verdict.SAFE:
        assert replay_min_distance(x, steps=1200, substeps=4) >= D_MIN


@st.composite
def two_agent_proposals(draw):
    """Two agents at rest 5.1 apart, and a few admissible accelerations then zero."""
    k = draw(st.integers(1, 6))
    inside = st.tuples(st.floats(0.0, 1.5), st.floats(0.0, 2 * np.pi)).map(
        lambda rt: [rt[0] * np.cos(rt[1]), rt[0] * np.sin(rt[1])]
    )
    rows = [np.array(draw(inside) + draw(inside)) for _ in range(k)]
    return np.vstack([*rows, np.zeros(4)])


def test_hypothesis_finds_a_proposal_the_paper_dm_accepts_that_collides_later():
    """In DM terms: with the paper's check the decision module accepts a sequence
    after which the agents collide (replayed); the exact DM rejects the same one."""
    from bbverify import CommandSequence, decide

    x0 = np.array([0.0, 0.0, 0.0, 0.0, 5.0, 1.0, 0.0, 0.0])
    plant = robot_plant(PARAMS)
    paper = make_checker(PARAMS, "paper")

    def end_state(commands):
        x = x0
        for u in commands:
            x = plant.step(x, u)
        return x

    def accepted_then_collides(commands):
        if not decide(paper, x0, CommandSequence(commands)).accepted:
            return False
        return replay_min_distance(end_state(commands), steps=200, substeps=4) < D_MIN

    commands = find(
        two_agent_proposals(), accepted_then_collides,
        settings=settings(max_examples=3000, database=None, derandomize=True,
                          suppress_health_check=list(HealthCheck)),
    )
    assert decide(paper, x0, CommandSequence(commands)).accepted
    assert replay_min_distance(end_state(commands)) < D_MIN
    assert not decide(make_checker(PARAMS, "exact"), x0, CommandSequence(commands)).accepted
