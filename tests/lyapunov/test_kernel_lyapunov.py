"""The kernel's re-check of Lyapunov certificates: sound against an exact oracle,
complete with a gap, and rejecting forged, perturbed and malformed certificates."""

from __future__ import annotations

from dataclasses import replace
from fractions import Fraction

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from bbverify import MalformedCertificate, kernel
from bbverify.kernel.lyapunov import (
    LyapunovCertificate,
    ellipsoid_margin,
    linear_problem,
)


def _F(a):
    return [[Fraction(float(v)) for v in row] for row in np.atleast_2d(a)]


def _mul(X, Y):
    return [[sum(X[i][k] * Y[k][j] for k in range(len(Y))) for j in range(len(Y[0]))] for i in range(len(X))]


def _psd2(M, shift=Fraction(0)):
    """Exact: is the symmetric 2x2 matrix M - shift I positive semidefinite?"""
    a, b, c, d = M[0][0] - shift, M[0][1], M[1][0], M[1][1] - shift
    assert b == c
    return a >= 0 and d >= 0 and a * d - b * c >= 0


def exact_truth(system, cert):
    """Decide every claim of a 2-D certificate in exact rational arithmetic."""
    P, K = _F(cert.P), _F(cert.K)
    if not (P[0][0] > 0 and P[0][0] * P[1][1] - P[0][1] * P[1][0] > 0):
        return False
    acl = [[a + bk for a, bk in zip(ra, rb)] for ra, rb in zip(_F(system.A), _mul(_F(system.B), K))]
    aclT = [list(r) for r in zip(*acl)]
    APA = _mul(aclT, _mul(P, acl))
    M = [[P[i][j] - APA[i][j] for j in range(2)] for i in range(2)]
    if not _psd2(M, Fraction(cert.invariance_margin)):
        return False
    det = P[0][0] * P[1][1] - P[0][1] * P[1][0]
    Pinv = [[P[1][1] / det, -P[0][1] / det], [-P[1][0] / det, P[0][0] / det]]
    level = Fraction(cert.level)

    def support_ok(a, bound):
        a = [Fraction(float(v)) for v in a]
        q = sum(a[i] * Pinv[i][j] * a[j] for i in range(2) for j in range(2))
        return bound >= 0 and level * q <= bound * bound

    rows = all(support_ok(system.H[i], Fraction(float(system.h[i])) - Fraction(cert.state_margin))
               for i in range(system.H.shape[0]))
    inputs = all(support_ok(np.asarray(cert.K)[j], Fraction(float(system.umax[j])) - Fraction(cert.input_margin))
                 for j in range(system.umax.shape[0]))
    return rows and inputs


def exact_gap(system, cert, gap):
    """Every claim holds with room ``gap`` to spare (claims raised by gap)."""
    return exact_truth(system, replace(
        cert, invariance_margin=cert.invariance_margin + gap,
        state_margin=cert.state_margin + gap, input_margin=cert.input_margin + gap))


def _sym(P):
    P = np.asarray(P, dtype=np.float64)
    return 0.5 * (P + P.T)


perturbations = st.fixed_dictionaries({
    "scale": st.sampled_from([0.0, 1e-14, 1e-10, 1e-7, 1e-5, 1e-3, 1e-2, 0.1, 0.5]),
    "dP": st.lists(st.floats(-1, 1), min_size=3, max_size=3),
    "dK": st.lists(st.floats(-1, 1), min_size=2, max_size=2),
    "level": st.sampled_from([1.0, 1.0 - 1e-9, 1.0 + 1e-9, 1.0 + 1e-6, 1.01, 0.5, 2.0]),
    "claims": st.lists(st.sampled_from([0.0, 1.0, 1.0 + 1e-9, 1.001, 2.0, 10.0]), min_size=3, max_size=3),
})


def _perturbed(cert, d):
    s = d["scale"]
    dp = np.array([[d["dP"][0], d["dP"][1]], [d["dP"][1], d["dP"][2]]])
    P = _sym(np.asarray(cert.P) + s * dp * np.abs(cert.P).max())
    K = np.asarray(cert.K) + s * np.array([d["dK"]]) * np.abs(cert.K).max()
    c = d["claims"]
    return LyapunovCertificate(
        P=P, K=K, level=cert.level * d["level"],
        invariance_margin=cert.invariance_margin * c[0], state_margin=cert.state_margin * c[1],
        input_margin=cert.input_margin * c[2],
    )


@settings(max_examples=150, deadline=None)
@given(d=perturbations)
def test_kernel_never_accepts_a_false_claim(di_system, di_cert, d):
    cert = _perturbed(di_cert, d)
    result = kernel.check(cert, linear_problem(di_system))
    if result.is_safe:
        assert exact_truth(di_system, cert), "the kernel accepted a claim that is false in exact arithmetic"


@settings(max_examples=100, deadline=None)
@given(d=perturbations)
def test_kernel_accepts_what_holds_with_a_gap(di_system, di_cert, d):
    cert = replace(_perturbed(di_cert, d), invariance_margin=0.0, state_margin=0.0, input_margin=0.0)
    if exact_gap(di_system, cert, Fraction(1, 10**7)):
        assert kernel.check(cert, linear_problem(di_system)).is_safe


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), scale=st.sampled_from([1e-3, 1e-2, 0.1, 0.3]))
def test_kernel_rejects_a_destabilising_gain(di_system, di_cert, seed, scale):
    """A K perturbed until P is no longer a Lyapunov matrix of A + B K is rejected."""
    rng = np.random.default_rng(seed)
    K = np.asarray(di_cert.K) + scale * rng.standard_normal((1, 2))
    acl = di_system.A + di_system.B @ K
    lam = np.linalg.eigvalsh(np.asarray(di_cert.P) - acl.T @ np.asarray(di_cert.P) @ acl).min()
    cert = replace(di_cert, K=K, invariance_margin=0.0)
    verdict = kernel.check(cert, linear_problem(di_system))
    if lam < -1e-9:  # independently decided: not invariant, with a clear gap
        assert not verdict.is_safe


def test_forged_margins_are_rejected(di_system, di_cert):
    problem = linear_problem(di_system)
    for name in ("invariance_margin", "state_margin", "input_margin"):
        forged = replace(di_cert, **{name: getattr(di_cert, name) * 1.5 + 1e-3})
        result = kernel.check(forged, problem)
        assert result.verdict.name == "UNKNOWN", name


def test_a_larger_level_is_rejected(di_system, di_cert):
    result = kernel.check(replace(di_cert, level=di_cert.level * 1.01), linear_problem(di_system))
    assert not result.is_safe
    assert "constraint" in result.reason


def test_a_gain_for_another_plant_is_rejected(di_system, di_cert):
    from bbverify.lyapunov.scene import double_integrator

    other = double_integrator(dt=0.3)
    assert not kernel.check(di_cert, linear_problem(other)).is_safe


def test_problem_without_the_declared_system_is_unknown(di_system, di_cert):
    problem = linear_problem(di_system)
    bare = kernel.Problem(problem.plant, problem.spec)
    assert kernel.check(di_cert, bare).verdict.name == "UNKNOWN"


@pytest.mark.parametrize(
    ("change", "match"),
    [
        ({"P": np.full((2, 2), np.nan)}, "NaN"),
        ({"P": np.eye(3)}, "shape"),
        ({"K": np.zeros((2, 2))}, "shape"),
        ({"K": [[np.inf, 0.0]]}, "NaN"),
        ({"P": np.array([[1.0, 0.1], [0.2, 1.0]])}, "symmetric"),
        ({"level": 0.0}, "level"),
        ({"level": float("nan")}, "level"),
        ({"level": "1"}, "level"),
        ({"state_margin": -1.0}, "state_margin"),
        ({"invariance_margin": float("inf")}, "invariance_margin"),
        ({"P": "not a matrix"}, "P"),
    ],
)
def test_malformed_certificates_raise(di_system, di_cert, change, match):
    with pytest.raises(MalformedCertificate, match=match):
        kernel.check(replace(di_cert, **change), linear_problem(di_system))


def test_negative_definite_P_is_rejected(di_system, di_cert):
    cert = replace(di_cert, P=-np.asarray(di_cert.P), invariance_margin=0.0, state_margin=0.0, input_margin=0.0)
    result = kernel.check(cert, linear_problem(di_system))
    assert result.verdict.name == "UNKNOWN"
    assert "positive definite" in result.reason


@settings(max_examples=80, deadline=None)
@given(angle=st.floats(0, 2 * np.pi), radius=st.floats(0, 1), steps=st.integers(1, 80))
def test_states_in_the_ellipsoid_stay_there_under_K(di_system, di_cert, angle, radius, steps):
    """Sampled states of E, rolled out in closed loop: in E, admissible, inputs in bounds."""
    P, K, level = np.asarray(di_cert.P), np.asarray(di_cert.K), di_cert.level
    L = np.linalg.cholesky(P / level)
    x = np.linalg.solve(L.T, radius * np.array([np.cos(angle), np.sin(angle)]))
    x *= 1.0 - 1e-12  # strictly inside, past the rounding of the construction
    acl = di_system.A + di_system.B @ K
    for _ in range(steps):
        assert float(x @ P @ x) <= level * (1 + 1e-12)
        assert np.all(di_system.state_margins(x) >= -1e-12)
        assert np.all(np.abs(K @ x) <= di_system.umax + 1e-12)
        x = acl @ x
    assert float(x @ P @ x) <= level * (1 + 1e-12)


def test_ellipsoid_margin_is_conservative(di_cert):
    P, level = np.asarray(di_cert.P), di_cert.level
    L = np.linalg.cholesky(P / level)
    on_boundary = np.linalg.solve(L.T, np.array([1.0, 0.0]))
    assert ellipsoid_margin(P, level, 0.999 * on_boundary) > 0
    assert ellipsoid_margin(P, level, 1.001 * on_boundary) < 0
    assert ellipsoid_margin(P, level, 0.999 * on_boundary, error=0.01) < 0
