"""THM-RPI (H6): separation between samples during the hold (statement in proofs/THM-RPI.md).

With ``separation="continuous"`` a certified ``[open loop ..., hold]`` sequence keeps
every pair farther apart than ``d_min`` at every instant, not only at the samples:
over the tracked hold steps and forever inside ``x_hold + (1 + beta) Omega``. Within
a step the position is the chord between the two samples plus ``sigma a_t`` with
``sigma in [-dt^2 / 8, dt^2 / 2]``; the tests fly three readings of that motion with
20 sub-steps per step:

* ``chord``: the plant model's own motion (velocity held over the step, sigma = 0);
* ``zoh``: ``p_t + s dt v_t + s^2 dt^2 a_t / 2`` plus the position disturbance
  accruing linearly (sigma = ``s^2 dt^2 / 2``), the brief's double-integrator arc;
* ``zoh_between``: a zero-order-hold arc through both samples
  (sigma = ``-s (1 - s) dt^2 / 2``).

The open-loop prefix is certified by the reach check, whose between-sample model is
the chord (``reach_certificate``): the arcs are flown from the hold's start on, the
chord before it. Attacks after acceptance: random vertices, switching vertices, a
greedy push toward the nearest neighbour, and the exact worst case of each pair's
closest-approach functional (linear in the disturbances, so a sign pattern
maximises it over all of ``W^k``).
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from bbverify import CommandSequence, Verdict, kernel
from bbverify.kernel.reach_certificate import ReachSpec
from bbverify.kernel.rpi import HoldReachCertificate, hold_terminal_margins
from bbverify.robots import uncertain
from bbverify.robots.hold import (
    HoldReachabilityChecker,
    hold_command,
    hold_points,
    make_hold_lbc,
)
from bbverify.robots.model import RobotParams
from reach.reachability import BlockLinearSystem

DT = 0.3
A1 = np.array([[1, 0, DT, 0], [0, 1, 0, DT], [0, 0, 1, 0], [0, 0, 0, 1]], dtype=float)
B1 = np.array([[0, 0], [0, 0], [DT, 0], [0, DT]], dtype=float)
SUB = 20
S_GRID = np.linspace(0.0, 1.0, SUB + 1)
READINGS = {
    "chord": np.zeros_like(S_GRID),
    "zoh": S_GRID**2 * DT**2 / 2,
    "zoh_between": -S_GRID * (1 - S_GRID) * DT**2 / 2,
}


@pytest.fixture(scope="module")
def checker() -> HoldReachabilityChecker:
    c = uncertain.uncertain_checker(RobotParams(), "disturbance")
    assert isinstance(c, HoldReachabilityChecker)
    assert c.spec.separation == "continuous"
    return c


@pytest.fixture(scope="module")
def pair_checkers():
    p = RobotParams(n_agents=2)
    return (uncertain.uncertain_checker(p, "disturbance"),
            uncertain.uncertain_checker(p, "disturbance", "samples"))


def _crossing(v=1.9, lateral=1.66, c0=0.45, n=2):
    """Two agents passing each other at speed v with a lateral offset below d_min.

    At hold step 0 they are ``c0`` apart along x, at step 1 ``2 v dt - c0`` the other
    way: both samples farther than d_min, the chord between them at ``lateral``.
    """
    x = np.array([-c0 / 2, lateral / 2, v, 0.0, c0 / 2, -lateral / 2, -v, 0.0])
    return x


def _pure_hold(checker, x):
    n = x.shape[0] // 4
    return CommandSequence(hold_command(hold_points(x, n, checker.hold.gain, DT))[None])


# ------------------------------------------------------------- simulation (sub-sampled)
def _simulate(x0, commands, gain, w, steps, disturb, x_err=None):
    """Fly ``commands`` (prefix, then hold) for ``steps`` steps on the disturbed model.

    ``disturb(k, X)`` returns signs ``(B, n, 4)`` (the disturbance is ``w * signs``);
    returns the sample positions ``(steps + 1, B, n, 2)``, the applied accelerations
    ``(steps, B, n, 2)``, and the velocities ``(steps + 1, B, n, 2)``.
    """
    U = np.asarray(commands)
    n = (U.shape[1] - 1) // 2
    Kp = U.shape[0] - 1
    XH = np.zeros((n, 4))
    XH[:, :2] = U[-1, :-1].reshape(n, 2)
    X = np.array(x0, dtype=float).reshape(1, n, 4)
    X = np.broadcast_to(X, (disturb(0, None).shape[0], n, 4)).copy()
    if x_err is not None:
        X += x_err
    P, V, Acc = [X[..., :2].copy()], [X[..., 2:].copy()], []
    for k in range(steps):
        a = (np.broadcast_to(U[k, :-1].reshape(n, 2), X[..., :2].shape) if k < Kp
             else -(X - XH) @ gain.T)
        signs = disturb(k, X)
        X = X @ A1.T + a @ B1.T + w * signs
        P.append(X[..., :2].copy())
        V.append(X[..., 2:].copy())
        Acc.append(np.array(a))
    return np.array(P), np.array(Acc), np.array(V)


def _min_distance_between(P, Acc, hold_from, reading):
    """Smallest pair distance over every step's motion (SUB sub-steps), per reading.

    Before ``hold_from`` the chord (the prefix's model), from it on the reading's arc.
    """
    n = P.shape[2]
    ia, ja = np.triu_indices(n, 1)
    sig = READINGS[reading][:, None, None, None, None]
    s = S_GRID[:, None, None, None, None]
    best = np.inf
    for k0 in range(0, Acc.shape[0], 50):  # in chunks of 50 steps (memory)
        k1 = min(k0 + 50, Acc.shape[0])
        pos = (1 - s) * P[None, k0:k1] + s * P[None, k0 + 1 : k1 + 1]  # (S, steps, B, n, 2)
        arc = sig * Acc[None, k0:k1]
        arc[:, : max(hold_from - k0, 0)] = 0.0
        pos = pos + arc
        d = pos[..., ia, :] - pos[..., ja, :]
        best = min(best, float(np.hypot(d[..., 0], d[..., 1]).min()))
    return best


def _worst_case(x0, commands, gain, w, k_star, s_star, sigma, d, i, j, n, extra):
    """Disturbance signs (k_star + 1 + extra, n, 4) minimising ``d . (p_i - p_j)`` at
    fraction ``s_star`` of step ``k_star`` (with the arc term ``sigma a_k``), exactly.

    The functional is linear in every disturbance and in the initial error, so the
    minimiser over the box is a sign pattern of its sensitivities.
    """
    U = np.asarray(commands)
    Kp = U.shape[0] - 1
    AK = A1 - B1 @ gain
    M = [A1 if k < Kp else AK for k in range(k_star + 1)]
    pos_row = np.array([[1.0, 0, 0, 0], [0, 1.0, 0, 0]])
    r_k = (1 - s_star) * d @ pos_row
    if k_star >= Kp:
        r_k = r_k + sigma * d @ (-gain)
    r_k1 = s_star * d @ pos_row
    # sens[j] = r_k Phi(k, j + 1) + r_k1 Phi(k + 1, j + 1), Phi(m, m) = I.
    sens = np.zeros((k_star + 1, 4))
    g1 = r_k1.copy()  # r_k1 Phi(k + 1, j + 1)
    g0 = r_k.copy()  # r_k Phi(k, j + 1)
    sens[k_star] = g1
    for jj in range(k_star - 1, -1, -1):
        g1 = g1 @ M[jj + 1]
        sens[jj] = g1 + g0
        g0 = g0 @ M[jj]  # now r_k Phi(k, jj)
    signs = np.random.default_rng(i * 97 + j).choice([-1.0, 1.0], size=(k_star + 1 + extra, n, 4))
    sg = np.sign(sens) + (sens == 0)
    signs[: k_star + 1, i] = -sg
    signs[: k_star + 1, j] = sg
    init = g1 @ M[0] + g0 if k_star >= 1 else r_k + r_k1 @ M[0]  # sensitivity to x0
    return signs, init, sens


def _attack(checker, x, prop, hold_steps, B=6, seed=0):
    """Random vertices, switching vertices and a greedy push, (B each); sub-sampled minima."""
    n = x.shape[0] // 4
    w = checker.hold.w
    rng = np.random.default_rng(seed)
    steps = prop.commands.shape[0] - 1 + hold_steps
    vert = rng.choice([-1.0, 1.0], size=(steps, B, n, 4))
    dwell = np.repeat(rng.choice([-1.0, 1.0], size=(steps // 5 + 1, B, n, 4)), 5, axis=0)[:steps]
    sw = np.where(rng.random((steps, B, 1, 1)) < 0.02, -dwell, dwell)

    def disturb(k, X):
        if X is None:
            return np.zeros((3 * B, n, 4))
        P = X[2 * B:, :, :2]
        dd = P[:, :, None, :] - P[:, None, :, :]
        dist = np.hypot(dd[..., 0], dd[..., 1]) + np.eye(n) * 1e9
        near = dist.argmin(axis=2)
        toward = -np.sign(np.take_along_axis(dd, near[..., None, None].repeat(2, -1), 2)[:, :, 0])
        greedy = np.concatenate([toward, toward], axis=2)
        greedy = greedy + (greedy == 0)
        return np.concatenate([vert[k], sw[k], greedy], axis=0)

    return _simulate(x, prop.commands, checker.hold.gain, w, steps, disturb)


def _scene(n=7, radius=6.0, speed=1.0, accel=0.6):
    ang = 2 * np.pi * np.arange(n) / n
    radial = np.stack([np.cos(ang), np.sin(ang)], axis=1)
    x = np.hstack([radius * radial, -speed * radial]).reshape(-1)
    U = np.tile((accel * radial).reshape(-1), (11, 1))
    return x, U


def _scene_proposal(checker, x, U):
    n = x.shape[0] // 4
    lbc = make_hold_lbc(lambda _x, _z: CommandSequence(np.vstack([U, np.zeros(2 * n)])), n,
                        checker.hold.gain, DT)
    return lbc(x, np.append(U[0], 0.0))


# ------------------------------------------------------------- the gap, closed
def test_thm_rpi_crossing_passes_samples_but_is_rejected_between_samples(pair_checkers):
    """The constructed scene: certified at the samples, dips to 1.66 < d_min between them.

    Fails on the main of issue 15's first part (hold steps certified at the samples only).
    """
    cont, samples = pair_checkers
    x = _crossing()
    prop = _pure_hold(cont, x)
    assert samples.check(x, prop).verdict is Verdict.SAFE
    result = cont.check(x, prop)
    assert result.verdict is not Verdict.SAFE
    assert "between hold steps 0 and 1" in result.reason
    # The dip is real: the nominal execution (no disturbance) comes within 1.66.
    P, Acc, _ = _simulate(x, prop.commands, cont.hold.gain, cont.hold.w, 3, lambda k, X: np.zeros((1, 2, 4)))
    P_samples = P[:, 0]
    sample_d = np.hypot(*(P_samples[:, 0] - P_samples[:, 1]).T)
    assert sample_d.min() > cont.spec.d_min
    for reading in READINGS:
        assert _min_distance_between(P, Acc, 0, reading) < cont.spec.d_min


def test_thm_rpi_kernel_rederives_the_between_sample_claim(pair_checkers):
    """A certificate the samples-only problem accepts is refused by the continuous problem."""
    cont, samples = pair_checkers
    x = _crossing()
    prop = _pure_hold(cont, x)
    cert = samples.check(x, prop).certificate
    assert isinstance(cert, HoldReachCertificate)
    assert kernel.check_proposal(cert, samples.problem, x, prop.commands).is_safe
    again = kernel.check_proposal(cert, cont.problem, x, prop.commands)
    assert again.verdict is Verdict.UNKNOWN
    assert "between hold steps" in again.reason


def test_thm_rpi_crossings_certified_between_samples_never_dip(pair_checkers):
    """200 random crossings: each one the continuous check certifies is flown against the
    exact worst case of its closest approach (all three readings) and stays > d_min;
    each one whose nominal motion dips below d_min is refused."""
    cont, samples = pair_checkers
    rng = np.random.default_rng(1515)
    d_min = cont.spec.d_min
    counts = {"safe": 0, "dips": 0, "samples_only": 0}
    for _ in range(200):
        x = _crossing(v=rng.uniform(0.6, 1.95), lateral=rng.uniform(1.5, 2.3), c0=rng.uniform(-0.2, 1.2))
        theta = rng.uniform(0, 2 * np.pi)
        R = np.array([[np.cos(theta), -np.sin(theta)], [np.sin(theta), np.cos(theta)]])
        X = x.reshape(2, 4)
        X = np.hstack([X[:, :2] @ R.T + rng.uniform(-3, 3, 2), X[:, 2:] @ R.T]).reshape(-1)
        prop = _pure_hold(cont, X)
        verdict = cont.check(X, prop).verdict
        s_verdict = samples.check(X, prop).verdict
        P, Acc, _ = _simulate(X, prop.commands, cont.hold.gain, cont.hold.w, 80,
                              lambda k, Y: np.zeros((1, 2, 4)))
        nominal = min(_min_distance_between(P, Acc, 0, r) for r in READINGS)
        if nominal <= d_min:
            counts["dips"] += 1
            assert verdict is not Verdict.SAFE
            counts["samples_only"] += s_verdict is Verdict.SAFE
        if verdict is not Verdict.SAFE:
            continue
        counts["safe"] += 1
        # The closest nominal approach: step k, fraction s, direction d.
        pos = (1 - S_GRID[:, None, None, None]) * P[None, :-1, 0] + S_GRID[:, None, None, None] * P[None, 1:, 0]
        rel = pos[..., 0, :] - pos[..., 1, :]
        si, k = np.unravel_index(np.argmin(np.hypot(rel[..., 0], rel[..., 1])), rel.shape[:2])
        d = rel[si, k] / np.hypot(*rel[si, k])
        for reading, sig in READINGS.items():
            signs, _, _ = _worst_case(X, prop.commands, cont.hold.gain, cont.hold.w, int(k), S_GRID[si],
                                   sig[si], d, 0, 1, 2, 80 - int(k) - 1)
            Pw, Aw, _ = _simulate(X, prop.commands, cont.hold.gain, cont.hold.w, 80,
                                  lambda kk, Y, sg=signs: sg[kk][None] if Y is not None else np.zeros((1, 2, 4)))
            assert _min_distance_between(Pw, Aw, 0, reading) > d_min
    assert counts["safe"] >= 20, counts
    assert counts["dips"] >= 5, counts
    assert counts["samples_only"] >= 1, counts  # the gap that H6 closes


def test_thm_rpi_certified_scene_never_dips_between_samples_under_attack(checker):
    """The 7-agent proposal, accepted, then 1000 hold steps (the 60 tracked and 940 inside
    (1 + beta) Omega) under vertex, switching and greedy attacks, 20 sub-steps each."""
    x, U = _scene()
    prop = _scene_proposal(checker, x, U)
    result = checker.check(x, prop)
    assert result.verdict is Verdict.SAFE, result.reason
    P, Acc, V = _attack(checker, x, prop, 1000)
    Kp = prop.commands.shape[0] - 1
    for reading in READINGS:
        assert _min_distance_between(P, Acc, Kp, reading) > checker.spec.d_min, reading
    assert np.hypot(V[..., 0], V[..., 1]).max() <= checker.spec.v_max
    assert np.hypot(Acc[..., 0], Acc[..., 1]).max() <= checker.spec.a_max


def test_thm_rpi_certified_scene_worst_case_closest_approach(checker):
    """For every pair, the exact worst-case disturbance of its closest nominal approach in
    the hold phase (per reading), flown with 20 sub-steps: every pair stays > d_min."""
    x, U = _scene()
    prop = _scene_proposal(checker, x, U)
    assert checker.check(x, prop).verdict is Verdict.SAFE
    n = 7
    Kp = prop.commands.shape[0] - 1
    T = checker.hold.transient
    steps = Kp + T + 5

    def zero(k, X):
        return np.zeros((1, n, 4))

    P, Acc, _ = _simulate(x, prop.commands, checker.hold.gain, checker.hold.w, steps, zero)
    ia, ja = np.triu_indices(n, 1)
    s = S_GRID[:, None, None, None]
    worst = np.inf
    for reading, sig in READINGS.items():
        pos = (1 - s) * P[None, :-1, 0] + s * P[None, 1:, 0] + sig[:, None, None, None] * Acc[None, :, 0]
        for i, j in zip(ia, ja):
            rel = pos[:, Kp:, i] - pos[:, Kp:, j]  # hold phase only
            si, kk = np.unravel_index(np.argmin(np.hypot(rel[..., 0], rel[..., 1])), rel.shape[:2])
            d = rel[si, kk] / np.hypot(*rel[si, kk])
            k_star = Kp + int(kk)
            signs, init, sens = _worst_case(x, prop.commands, checker.hold.gain, checker.hold.w, k_star,
                                      S_GRID[si], sig[si], d, int(i), int(j), n, steps - k_star - 1)
            err = np.zeros((1, n, 4))
            err[0, i] = -1e-6 * (np.sign(init) + (init == 0))  # the initial set's worst corner
            err[0, j] = 1e-6 * (np.sign(init) + (init == 0))
            Pw, Aw, _ = _simulate(x, prop.commands, checker.hold.gain, checker.hold.w, steps,
                                  lambda k, X, sg=signs: sg[k][None] if X is not None else np.zeros((1, n, 4)),
                                  x_err=err)
            # The optimiser is exact: the functional drops by the sum of |sensitivities|.
            def functional(P_, A_, k=k_star, sv=S_GRID[si], sg=sig[si], d=d, i=i, j=j):
                pt = (1 - sv) * P_[k, 0] + sv * P_[k + 1, 0] + sg * A_[k, 0]  # (n, 2)
                return float(d @ (pt[i] - pt[j]))

            f0, fw = functional(P, Acc), functional(Pw, Aw)
            drop = 2 * (np.abs(sens) @ checker.hold.w).sum() + 2e-6 * np.abs(init).sum()
            assert abs((f0 - fw) - drop) <= 1e-9 * (1 + drop)
            got = _min_distance_between(Pw, Aw, Kp, reading)
            worst = min(worst, got)
            assert got > checker.spec.d_min, (reading, i, j)
    assert np.isfinite(worst)


# ------------------------------------------------------------- hypotheses load-bearing
def test_thm_rpi_between_samples_needs_a_double_integrator(checker):
    # Imported here: new with H6, and the other tests must run (and fail) on older code.
    from bbverify.kernel.rpi import double_integrator_step

    assert double_integrator_step(checker.spec) == DT
    damped = np.array(A1)
    damped[2, 2] = damped[3, 3] = 0.99
    spec = ReachSpec(BlockLinearSystem(damped, B1, 7), checker.spec.initial, checker.spec.disturbance,
                     d_min=1.7, v_max=2.0, a_max=1.5)
    assert "double integrators" in double_integrator_step(spec)
    x, U = _scene()
    prop = _scene_proposal(checker, x, U)
    seq = checker.spec.plan(U.shape[0]).propagate(x, prop.commands[:-1, :-1])
    holds = prop.commands[-1, :-1].reshape(7, 2)
    _, why = hold_terminal_margins(seq, spec, checker.hold, checker.hold_set(), holds)
    assert "double integrators" in why
    samples = ReachSpec(BlockLinearSystem(damped, B1, 7), checker.spec.initial, checker.spec.disturbance,
                        d_min=1.7, v_max=2.0, a_max=1.5, separation="samples")
    assert hold_terminal_margins(seq, samples, checker.hold, checker.hold_set(), holds)[1] == ""


def test_thm_rpi_forever_phase_segments_carry_the_acceleration_term(pair_checkers):
    """Two agents held at rest, ``gap`` apart: just above the smallest gap the samples-only
    check accepts, the segments (the arc term over (1 + beta) K Omega) are refused;
    0.1 m farther both accept (the between-sample bound is not vacuous)."""
    cont, samples = pair_checkers

    def verdicts(gap):
        x = np.array([0.0, 0.0, 0.0, 0.0, gap, 0.0, 0.0, 0.0])
        seq = CommandSequence(hold_command(x.reshape(2, 4)[:, :2])[None])
        return samples.check(x, seq), cont.check(x, seq)

    lo, hi = 1.7, 5.0
    assert verdicts(hi)[0].verdict is Verdict.SAFE
    assert verdicts(lo)[0].verdict is not Verdict.SAFE
    for _ in range(40):
        mid = (lo + hi) / 2
        lo, hi = (lo, mid) if verdicts(mid)[0].verdict is Verdict.SAFE else (mid, hi)
    s_res, c_res = verdicts(hi + 1e-3)
    assert s_res.verdict is Verdict.SAFE
    assert c_res.verdict is not Verdict.SAFE
    assert "between samples inside" in c_res.reason or "between hold steps" in c_res.reason
    assert verdicts(hi + 0.1)[1].verdict is Verdict.SAFE


# ------------------------------------------------------------- mutated certificates
def _replay_min(checker, x0, commands, extra=40, batch=8, seed=0):
    """Smallest pair distance over sub-sampled flights of ``(x0, commands)``: the nominal
    one, per reading and pair the exact worst case of its closest approach, and
    ``batch`` random-vertex flights (each in every reading)."""
    U = np.asarray(commands)
    n = (U.shape[1] - 1) // 2
    Kp = U.shape[0] - 1
    steps = Kp + checker.hold.transient + extra
    gain, w = checker.hold.gain, checker.hold.w

    def zero(k, X):
        return np.zeros((1, n, 4))

    P, Acc, _ = _simulate(x0, U, gain, w, steps, zero)
    best = min(_min_distance_between(P, Acc, Kp, r) for r in READINGS)
    ia, ja = np.triu_indices(n, 1)
    s = S_GRID[:, None, None, None]
    for reading, sig in READINGS.items():
        arc = sig[:, None, None, None] * Acc[None, :, 0]
        arc[:, :Kp] = 0.0
        pos = (1 - s) * P[None, :-1, 0] + s * P[None, 1:, 0] + arc
        for i, j in zip(ia, ja):
            rel = pos[:, :, i] - pos[:, :, j]
            si, kk = np.unravel_index(np.argmin(np.hypot(rel[..., 0], rel[..., 1])), rel.shape[:2])
            norm = np.hypot(*rel[si, kk])
            if norm == 0:
                return 0.0
            signs, _, _ = _worst_case(x0, U, gain, w, int(kk), S_GRID[si], sig[si] if kk >= Kp else 0.0,
                                      rel[si, kk] / norm, int(i), int(j), n, steps - int(kk) - 1)
            Pw, Aw, _ = _simulate(x0, U, gain, w, steps,
                                  lambda k, X, sg=signs: sg[k][None] if X is not None else np.zeros((1, n, 4)))
            best = min(best, _min_distance_between(Pw, Aw, Kp, reading))
    vert = np.random.default_rng(seed).choice([-1.0, 1.0], size=(steps, batch, n, 4))
    Pv, Av, _ = _simulate(x0, U, gain, w, steps,
                          lambda k, X: vert[k] if X is not None else np.zeros((batch, n, 4)))
    return min(best, *(_min_distance_between(Pv, Av, Kp, r) for r in READINGS))


def _kernel_safe(cert, problem):
    from bbverify.errors import MalformedCertificate

    try:
        return kernel.check(cert, problem).verdict is Verdict.SAFE
    except MalformedCertificate:
        return False


def test_thm_rpi_mutated_crossing_certificates_are_refused_or_safe(pair_checkers):
    """A certified crossing's certificate, mutated 120 times (hold points, positions,
    velocities, modes): every mutant the kernel accepts is flown (nominal, worst case
    of each closest approach in every reading, random vertices, 20 sub-steps) and
    stays above d_min; mutants that dip are among the refused."""
    cont, _ = pair_checkers
    x = _crossing(v=1.9, lateral=1.95, c0=0.45)
    prop = _pure_hold(cont, x)
    cert = cont.check(x, prop).certificate
    assert isinstance(cert, HoldReachCertificate)
    rng = np.random.default_rng(2026)
    d_min = cont.spec.d_min
    accepted = refused = dipping_refused = 0
    for m in range(120):
        x0, C = np.array(cert.x0), np.array(cert.commands)
        kind = m % 4
        if kind == 0:  # hold points
            C[-1, :4] += rng.normal(0.0, 0.4, 4)
        elif kind == 1:  # lateral positions toward each other
            x0[1] -= rng.uniform(0.0, 0.3)
            x0[5] += rng.uniform(0.0, 0.3)
        elif kind == 2:  # velocities
            x0[[2, 3, 6, 7]] += rng.normal(0.0, 0.3, 4)
        else:  # the mode entry
            C[-1, -1] = rng.choice([0.0, 0.5, 1.0 + 1e-12, np.nan])
        mutant = HoldReachCertificate(x0=x0, commands=C, separation_method=cert.separation_method,
                                      separation_directions=cert.separation_directions, margins=cert.margins,
                                      segment_directions=cert.segment_directions)
        if _kernel_safe(mutant, cont.problem):
            accepted += 1
            assert _replay_min(cont, x0, C, seed=m) > d_min, m
        else:
            refused += 1
            if kind in (1, 2) and _replay_min(cont, x0, C, batch=1, seed=m) <= d_min:
                dipping_refused += 1
    assert accepted >= 10, (accepted, refused)
    assert refused >= 30, (accepted, refused)
    assert dipping_refused >= 1, (accepted, refused, dipping_refused)


def test_thm_rpi_mutated_scene_certificates_are_refused_or_safe(checker):
    """The 7-agent certificate, mutated (prefix commands, hold points, start state, the
    prefix's segment directions): every accepted mutant is flown and stays > d_min."""
    x, U = _scene()
    prop = _scene_proposal(checker, x, U)
    cert = checker.check(x, prop).certificate
    assert isinstance(cert, HoldReachCertificate)
    rng = np.random.default_rng(15)
    accepted = refused = 0
    for m in range(12):
        x0, C = np.array(cert.x0), np.array(cert.commands)
        seg = None if cert.segment_directions is None else np.array(cert.segment_directions)
        kind = m % 4
        if kind == 0:
            C[:-1, :-1] *= rng.uniform(0.0, 2.0)
        elif kind == 1:
            C[-1, :-1] = C[-1, :-1] * rng.uniform(0.5, 1.0)  # hold points pulled inward
        elif kind == 2:
            x0 = x0 + rng.normal(0.0, 0.3, x0.shape)
        elif seg is not None:
            seg = rng.normal(size=seg.shape)
        mutant = HoldReachCertificate(x0=x0, commands=C, separation_method=cert.separation_method,
                                      separation_directions=cert.separation_directions, margins=cert.margins,
                                      segment_directions=seg)
        if _kernel_safe(mutant, checker.problem):
            accepted += 1
            assert _replay_min(checker, x0, C, extra=10, batch=4, seed=m) > checker.spec.d_min, m
        else:
            refused += 1
    assert accepted >= 1, (accepted, refused)
    assert refused >= 1, (accepted, refused)


# ------------------------------------------------------------- properties (hypothesis)
@given(
    points=st.lists(st.tuples(st.floats(-2, 2), st.floats(-2, 2)), min_size=1, max_size=6),
    angle=st.floats(0, 2 * np.pi),
    sigma=st.floats(-1, 1),
)
def test_thm_rpi_acceleration_offsets_bound_every_sigma_and_point(points, angle, sigma):
    """``_accel_offsets``: for a finite set A (its exact supports) and every sigma in
    [-lo, hi], ``sigma d . a <= g+(d)`` and ``sigma (-d) . a <= g-(d)``."""
    from bbverify.kernel.rpi import _accel_offsets

    A = np.array(points)
    d = np.array([np.cos(angle), np.sin(angle)])
    hi, lo = DT**2 / 2, DT**2 / 8
    gp, gm = _accel_offsets(np.array([(A @ d).max()]), np.array([(-A @ d).max()]), hi, lo)
    s = hi * sigma if sigma >= 0 else lo * sigma
    assert np.all(s * (A @ d) <= gp[0])
    assert np.all(s * (-A @ d) <= gm[0])


@given(
    v=st.floats(0.5, 1.95), lateral=st.floats(1.4, 2.4), c0=st.floats(-0.3, 1.3),
    theta=st.floats(0, 2 * np.pi),
)
def test_thm_rpi_property_certified_crossings_hold_between_samples(pair_checkers, v, lateral, c0, theta):
    """Any crossing the continuous check certifies survives its worst-case flights."""
    cont, _ = pair_checkers
    R = np.array([[np.cos(theta), -np.sin(theta)], [np.sin(theta), np.cos(theta)]])
    X = _crossing(v=v, lateral=lateral, c0=c0).reshape(2, 4)
    x = np.hstack([X[:, :2] @ R.T, X[:, 2:] @ R.T]).reshape(-1)
    prop = _pure_hold(cont, x)
    if cont.check(x, prop).verdict is Verdict.SAFE:
        assert _replay_min(cont, x, prop.commands, extra=10, batch=2) > cont.spec.d_min
