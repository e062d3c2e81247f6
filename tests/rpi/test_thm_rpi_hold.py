"""THM-RPI (hold terminal under persistent disturbance); statement and proof in proofs/THM-RPI.md.

A sequence ``[open loop ..., hold]`` that the kernel accepts keeps every agent, for
every disturbance in W at every step forever, inside the certified sets: the hold
feedback ``a = -K (x - (h, 0))`` within a_max, speeds within v_max, agents farther
apart than d_min. The tests attack the claim with disturbance sequences over 10^5
steps after acceptance (random vertices, switching patterns, and the exact
worst case of a linear functional, which maximises over all sequences in W), in
vectorised numpy, and count escapes from the certified sets.
"""

from __future__ import annotations

from fractions import Fraction

import numpy as np
import pytest

from bbverify import CommandSequence, Verdict, kernel
from bbverify.errors import MalformedCertificate
from bbverify.kernel.rpi import HoldReachCertificate, HoldSpec, verify_hold_set
from bbverify.robots import uncertain
from bbverify.robots.hold import (
    HoldModePlant,
    HoldReachabilityChecker,
    hold_command,
    make_hold_lbc,
)
from bbverify.robots.model import RobotParams

N_STEPS = 100_000
DT = 0.3
A1 = np.array([[1, 0, DT, 0], [0, 1, 0, DT], [0, 0, 1, 0], [0, 0, 0, 1]], dtype=float)
B1 = np.array([[0, 0], [0, 0], [DT, 0], [0, DT]], dtype=float)


@pytest.fixture(scope="module")
def checker() -> HoldReachabilityChecker:
    c = uncertain.uncertain_checker(RobotParams(), "disturbance")
    assert isinstance(c, HoldReachabilityChecker)
    return c


@pytest.fixture(scope="module")
def hset(checker):
    out = checker.hold_set()
    assert not isinstance(out, str), out
    return out


def _scene(n=7, radius=6.0, speed=1.0, accel=0.6):
    """Agents on a circle moving inward; the proposal brakes and turns them outward."""
    ang = 2 * np.pi * np.arange(n) / n
    radial = np.stack([np.cos(ang), np.sin(ang)], axis=1)
    x = np.hstack([radius * radial, -speed * radial]).reshape(-1)
    U = np.tile((accel * radial).reshape(-1), (11, 1))
    return x, U


def _proposal(checker, x, U):
    n = x.shape[0] // 4
    lbc = make_hold_lbc(lambda _x, _z: CommandSequence(np.vstack([U, np.zeros(2 * n)])), n,
                        checker.hold.gain, DT)
    return lbc(x, np.append(U[0], 0.0))


# ---------------------------------------------------------------- trusted setup
def test_thm_rpi_invariance_claim_is_exact(checker):
    """A_K^N W ⊆ alpha W re-derived here in Fractions, independently of the kernel."""
    hold = checker.hold
    AK = [[Fraction(float(v)) for v in row] for row in A1]
    BK = [[sum(Fraction(float(B1[i, k])) * Fraction(float(hold.gain[k, j])) for k in range(2)) for j in range(4)]
          for i in range(4)]
    AK = [[AK[i][j] - BK[i][j] for j in range(4)] for i in range(4)]
    P = [[Fraction(int(i == j)) for j in range(4)] for i in range(4)]
    for _ in range(hold.terms):
        P = [[sum(AK[i][k] * P[k][j] for k in range(4)) for j in range(4)] for i in range(4)]
    w = [Fraction(float(v)) for v in hold.w]
    for r in range(4):
        assert sum(abs(P[r][j]) * w[j] for j in range(4)) <= Fraction(hold.alpha) * w[r]


def _exact_powers(gain, n):
    A = [[Fraction(float(v)) for v in row] for row in A1]
    BK = [[sum(Fraction(float(B1[i, k])) * Fraction(float(gain[k, j])) for k in range(2)) for j in range(4)]
          for i in range(4)]
    AK = [[A[i][j] - BK[i][j] for j in range(4)] for i in range(4)]
    P = [[Fraction(int(i == j)) for j in range(4)] for i in range(4)]
    out = []
    for _ in range(n):
        out.append(P)
        P = [[sum(AK[i][k] * P[k][j] for k in range(4)) for j in range(4)] for i in range(4)]
    return out


def test_thm_rpi_template_supports_bound_the_exact_ones(checker, hset):
    """h_{F_t}(d_k) recomputed in Fractions: the kernel's floats are >= and within 1e-12."""
    hold = checker.hold
    powers = _exact_powers(hold.gain, hold.terms)
    w = [Fraction(float(v)) for v in hold.w]
    for k in (0, 3, 7, 13, 22):
        d = [Fraction(float(v)) for v in hset.directions[k]]
        for rows, table in (((0, 1), hset.partial_position), ((2, 3), hset.partial_velocity)):
            exact = Fraction(0)
            for t, P in enumerate([*powers, None]):
                if t in (1, 5, 20, hold.terms):
                    assert Fraction(float(table[t, k])) >= exact
                    assert float(table[t, k]) - float(exact) <= 1e-12 * (1 + float(exact))
                if P is None:
                    break
                exact += sum(abs(d[0] * P[rows[0]][c] + d[1] * P[rows[1]][c]) * w[c] for c in range(4))


def test_thm_rpi_polygon_norm_factor_bounds_every_norm(hset):
    y = np.random.default_rng(3).normal(size=(100_000, 2))
    assert np.all(np.hypot(y[:, 0], y[:, 1]) <= hset.sec * (y @ hset.directions.T).max(axis=1))


def test_thm_rpi_false_alpha_claim_is_refused(checker):
    bad = HoldSpec(checker.hold.gain, checker.hold.w, terms=2, alpha=0.05)
    assert "not inside" in verify_hold_set(bad, A1, B1)
    problem = kernel.Problem(checker.problem.plant, checker.problem.spec,
                             extra={"reach": checker.spec, "hold": bad})
    x = np.zeros(28)
    x[0::4] = 10 * np.cos(2 * np.pi * np.arange(7) / 7)
    x[1::4] = 10 * np.sin(2 * np.pi * np.arange(7) / 7)
    seq = CommandSequence(hold_command(x.reshape(7, 4)[:, :2])[None])
    cert = checker.check(x, seq).certificate
    assert cert is not None
    assert kernel.check_proposal(cert, problem, x, seq.commands).verdict is Verdict.UNKNOWN


def test_thm_rpi_disturbance_outside_the_hold_box_is_refused(checker):
    small = HoldSpec(checker.hold.gain, checker.hold.w / 2, checker.hold.terms, checker.hold.alpha)
    assert HoldReachabilityChecker(checker.base, small).check(
        np.zeros(28), CommandSequence(np.append(np.zeros(14), 1.0)[None])
    ).verdict is Verdict.UNKNOWN


# ---------------------------------------------------------------- the certificate
def test_thm_rpi_checker_and_kernel_agree_on_the_scene(checker):
    x, U = _scene()
    prop = _proposal(checker, x, U)
    result = checker.check(x, prop)
    assert result.verdict is Verdict.SAFE, result.reason
    again = kernel.check_proposal(result.certificate, checker.problem, x, prop.commands)
    assert again.verdict is Verdict.SAFE, again.reason


def test_thm_rpi_hold_points_too_close_are_not_certified(checker):
    x, U = _scene()
    prop = _proposal(checker, x, U)
    C = np.array(prop.commands)
    C[-1, 2:4] = C[-1, 0:2] + 1.0  # agent 1 holds 1.4 m from agent 0
    result = checker.check(x, CommandSequence(C))
    assert result.verdict is not Verdict.SAFE


def test_thm_rpi_kernel_refuses_forged_modes(checker):
    x, U = _scene()
    prop = _proposal(checker, x, U)
    cert = checker.check(x, prop).certificate
    C = np.array(prop.commands)
    C[-1, -1] = 0.0  # the last command is no longer a hold: a zero tail in disguise
    forged = HoldReachCertificate(x0=cert.x0, commands=C, separation_method=cert.separation_method,
                                  separation_directions=cert.separation_directions, margins=cert.margins)
    with pytest.raises(MalformedCertificate, match="modes"):
        kernel.check(forged, checker.problem)


def test_thm_rpi_kernel_refuses_a_forged_prefix(checker):
    x, U = _scene()
    prop = _proposal(checker, x, U)
    cert = checker.check(x, prop).certificate
    far = np.array(x)
    far[0:2] = far[4:6] + 0.5  # agents 0 and 1 start 0.7 m apart: the prefix claim fails
    forged = HoldReachCertificate(x0=far, commands=cert.commands, separation_method=cert.separation_method,
                                  separation_directions=cert.separation_directions, margins=cert.margins,
                                  segment_directions=cert.segment_directions)
    assert kernel.check(forged, checker.problem).verdict is not Verdict.SAFE


def test_thm_rpi_initial_hold_sequence_is_permanently_safe(checker):
    """THM-1's s0: the scene's stored start sequence (hold every agent where it stands)."""
    from bbverify.robots.hold import hold_simplex
    from bbverify.robots.system import make_system

    system = make_system(uncertain.uncertain_scenario("disturbance", steps=1))
    bsa = hold_simplex(system, checker)
    s0 = bsa.dm.stored
    result = checker.check(system.x0, s0)
    assert result.verdict is Verdict.SAFE, result.reason
    assert kernel.check_proposal(result.certificate, checker.problem, system.x0, s0.commands).is_safe


def test_thm_rpi_certificate_round_trips_and_rechecks(checker, tmp_path):
    from bbverify.certificates import load_certificate, save_certificate

    x, U = _scene()
    prop = _proposal(checker, x, U)
    cert = checker.check(x, prop).certificate
    path = tmp_path / "hold.json"
    save_certificate(cert, path)
    again = load_certificate(path)
    assert isinstance(again, HoldReachCertificate)
    assert kernel.check_proposal(again, checker.problem, x, prop.commands).verdict is Verdict.SAFE


def test_thm_rpi_zero_tail_escapes_under_persistent_disturbance(checker):
    """Why the hold mode exists: with zero command the velocity error is a random walk
    and leaves any bounded set; under hold the same disturbances stay in Omega."""
    rng = np.random.default_rng(7)
    w = checker.hold.w
    D = rng.choice([-1.0, 1.0], size=(20_000, 4)) * w
    v_drift = np.abs(np.cumsum(D[:, 2:], axis=0)).max()
    assert v_drift > 10 * checker.hold_set().omega[2]


# ---------------------------------------------------------------- 10^5 steps of attack
def _hold_loop(K, e0, w, disturbances):
    """Vectorised hold: e+ = A_K e + w_t for a batch (B, 4); yields every state."""
    AK = A1 - B1 @ K
    e = e0.copy()
    for t in range(disturbances.shape[0]):
        yield t, e
        e = e @ AK.T + w * disturbances[t]


def _worst_case_signs(K, direction, steps):
    """The disturbance signs maximising ``direction . e_steps`` over all of W^steps
    (exact: the functional is linear, so w_j = w sign(direction^T A_K^(steps-1-j)))."""
    AK = A1 - B1 @ K
    out = np.empty((steps, 4))
    row = np.asarray(direction, dtype=float)
    for j in range(steps - 1, -1, -1):
        out[j] = np.sign(row) + (row == 0)
        row = row @ AK
    return out


def test_thm_rpi_no_escape_from_omega_over_1e5_steps(checker, hset):
    """Start in Omega (at the hold point); attack with vertices, switching and worst cases."""
    K, w = checker.hold.gain, checker.hold.w
    rng = np.random.default_rng(15)
    B = 16
    vert = rng.choice([-1.0, 1.0], size=(N_STEPS, B, 4))
    # Switching: one vertex held for 20 steps, then another (per batch member).
    switching = np.repeat(rng.choice([-1.0, 1.0], size=(N_STEPS // 20, B, 4)), 20, axis=0)
    # Worst case of the supports in the template directions (position, velocity, input),
    # repeated: each block of 200 steps drives one functional to its maximum.
    dirs = hset.directions
    rows = [np.array([d[0], d[1], 0, 0]) for d in dirs] + [np.array([0, 0, d[0], d[1]]) for d in dirs]
    rows += [d @ K for d in dirs]
    blocks = [_worst_case_signs(K, rows[b % len(rows)], 200) for b in range(B)]
    worst = np.tile(np.stack(blocks, axis=1), (N_STEPS // 200, 1, 1))
    D = np.concatenate([vert, switching, worst], axis=1)  # (steps, 3B, 4)
    e0 = np.zeros((D.shape[1], 4))
    escapes = 0
    sup_p, sup_v, sup_u = hset.support_position, hset.support_velocity, hset.support_input
    for _, e in _hold_loop(K, e0, w, D):
        u = e @ K.T
        escapes += int(np.count_nonzero(e[:, :2] @ dirs.T > sup_p))
        escapes += int(np.count_nonzero(e[:, 2:] @ dirs.T > sup_v))
        escapes += int(np.count_nonzero(u @ dirs.T > sup_u))
        escapes += int(np.count_nonzero(np.abs(e) > hset.omega))
    assert escapes == 0


@pytest.mark.parametrize("n_steps", [
    20_000,  # the default suite's run (a few seconds)
    pytest.param(N_STEPS, marks=pytest.mark.slow, id="1e5"),
])
def test_thm_rpi_certified_sequence_then_1e5_steps_of_attack(checker, hset, n_steps):
    """Accept a proposal, run it on the disturbed plant, then hold under attack for 10^5
    steps (``-m slow``; 2 x 10^4 in the default suite).

    Three groups of trajectories: random vertices at every step; switching vertices
    (each held for a random dwell of 1..50 steps); and a greedy optimiser that at
    step picks the vertex of W driving each agent's position and velocity straight
    at its nearest neighbour (the maximiser of the instantaneous decrease of the
    pair distance; the neighbour is re-optimised every 25 steps, every step during
    the open-loop part). Every state must keep the certified bounds (separation >
    d_min, speed <= v_max, hold input <= a_max), and after the transient every agent
    must stay inside the template supports of 2 Omega around its hold point.
    """
    x, U = _scene()
    prop = _proposal(checker, x, U)
    assert checker.check(x, prop).verdict is Verdict.SAFE
    n = 7
    K, w = checker.hold.gain, checker.hold.w
    rng = np.random.default_rng(1515)
    B = 9
    X = np.tile(x.reshape(n, 4), (B, 1, 1))  # (B, n, 4)
    holds = prop.commands[-1, :-1].reshape(n, 2)
    ia, ja = np.triu_indices(n, 1)
    AK = A1 - B1 @ K
    XH = np.zeros((n, 4))
    XH[:, :2] = holds
    dwell_left = np.zeros(B, dtype=int)
    held = rng.choice([-1.0, 1.0], size=(B, n, 4))
    stats = {"sep": np.inf, "speed": 0.0, "acc": 0.0, "escapes": 0}
    dirs = hset.directions
    clock = [0]
    cache: list[np.ndarray] = []

    def pattern(S):
        out = rng.choice([-1.0, 1.0], size=(B, n, 4))  # group 0: vertices
        nonlocal held
        renew = dwell_left <= 0
        held[renew] = rng.choice([-1.0, 1.0], size=(int(renew.sum()), n, 4))
        dwell_left[renew] = rng.integers(1, 51, size=int(renew.sum()))
        dwell_left[:] -= 1
        out[3:6] = held[3:6]  # group 1: switching
        clock[0] += 1
        if clock[0] % 25 != 1 and cache and clock[0] > 12:  # the neighbours settle: refresh every 25 steps
            out[6:] = cache[0]
            return out
        P = S[6:, :, :2]
        d = P[:, :, None, :] - P[:, None, :, :]
        dist = np.hypot(d[..., 0], d[..., 1]) + np.eye(n) * 1e9
        nearest = dist.argmin(axis=2)
        toward = -np.sign(np.take_along_axis(d, nearest[..., None, None].repeat(2, -1), 2)[:, :, 0])
        greedy = np.concatenate([toward, toward], axis=2)
        greedy = greedy + (greedy == 0)
        cache[:] = [greedy]
        out[6:] = greedy
        return out  # group 2: greedy toward the nearest neighbour

    def observe(S, acc=None):
        d = S[:, ia, :2] - S[:, ja, :2]
        stats["sep"] = min(stats["sep"], float(np.hypot(d[..., 0], d[..., 1]).min()))
        stats["speed"] = max(stats["speed"], float(np.hypot(S[..., 2], S[..., 3]).max()))
        if acc is not None:
            stats["acc"] = max(stats["acc"], float(np.hypot(acc[..., 0], acc[..., 1]).max()))

    for k in range(prop.commands.shape[0] - 1):
        observe(X)
        a = prop.commands[k, :-1].reshape(n, 2)
        X = X @ A1.T + a @ B1.T + w * pattern(X)
    E = X - XH
    for t in range(n_steps):
        acc = -E @ K.T
        observe(E + XH, acc)
        if t >= checker.hold.transient:
            stats["escapes"] += int(np.count_nonzero(E[..., :2] @ dirs.T > 2 * hset.support_position))
            stats["escapes"] += int(np.count_nonzero(E[..., 2:] @ dirs.T > 2 * hset.support_velocity))
        E = E @ AK.T + w * pattern(E + XH)
    assert stats["sep"] > checker.spec.d_min
    assert stats["speed"] <= checker.spec.v_max
    assert stats["acc"] <= checker.spec.a_max
    assert stats["escapes"] == 0


def test_thm_rpi_hold_mode_plant_matches_the_feedback(checker):
    plant = HoldModePlant(DT, 2, checker.hold.gain, disturbance=True)
    x = np.array([1.0, 2.0, 0.5, -0.5, 5.0, 5.0, 0.0, 0.0])
    h = np.array([1.5, 2.0, 5.0, 5.0])
    got = plant.step(x, np.append(h, 1.0))
    e = x.reshape(2, 4) - np.array([[1.5, 2.0, 0, 0], [5.0, 5.0, 0, 0]])
    want = (x.reshape(2, 4) @ A1.T - (e @ checker.hold.gain.T) @ B1.T).reshape(-1)
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-15)
    assert np.array_equal(plant.step(x, np.append(h, 1.0)), plant.step(x, np.append(h, 1.0)))
    with pytest.raises(ValueError, match="mode"):
        plant.step(x, np.append(h, 0.5))


@pytest.mark.slow
def test_thm_rpi_seven_agent_disturbance_run_reaches_targets_and_stays_safe():
    run = uncertain.run_uncertain_scenario(uncertain.uncertain_scenario("disturbance"), "disturbance")
    assert run.targets_reached == 7
    assert run.min_separation > run.params.d_min
    assert run.min_continuous_separation > run.params.d_min  # between samples too (THM-RPI H6)
    speeds = np.hypot(run.trace.states.reshape(len(run.trace.states), -1, 4)[..., 2],
                      run.trace.states.reshape(len(run.trace.states), -1, 4)[..., 3])
    assert speeds.max() <= run.params.v_max
    assert run.trace.commands.shape[1] == 2 * 7 + 1  # hold-mode commands
