"""The kernel's reach re-check with box pruning (issue 16): it derives the pruning from
its own reach sets (the certificate says nothing about it), validates every entry of
every field, and reads tier claims only where its boxes do not decide."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from bbverify import Verdict
from bbverify.errors import MalformedCertificate
from bbverify.kernel import check
from bbverify.reachability_checker import ReachabilityChecker, grid_scene, robot_scene


@pytest.fixture(scope="module")
def grid():
    checker, x, proposal = grid_scene(56, 12)
    result = checker.check(x, proposal)
    assert result.verdict is Verdict.SAFE
    return checker, result.certificate


@pytest.fixture(scope="module")
def close():
    """The paper's close call (radius 3.338), with pruning at any size."""
    scene, x, proposal = robot_scene("A", radius=3.338)
    spec = scene.spec
    checker = ReachabilityChecker(spec.system, spec.initial, spec.disturbance, d_min=spec.d_min,
                                  v_max=spec.v_max, a_max=spec.a_max,
                                  persistent_disturbance=spec.persistent_disturbance, prune_above=0)
    result = checker.check(x, proposal)
    assert result.verdict is Verdict.SAFE
    return checker, result.certificate


def _blank(cert):
    """The certificate with every tier claim and direction erased."""
    return dataclasses.replace(
        cert,
        separation_method=np.zeros_like(np.asarray(cert.separation_method)),
        separation_directions=np.zeros_like(np.asarray(cert.separation_directions)),
        segment_directions=np.zeros_like(np.asarray(cert.segment_directions)),
    )


def test_kernel_derives_the_pruning_itself(grid, close):
    """Where the kernel's boxes prove every pair, no claim is needed; where they do
    not (a close call), erased claims fail: the kernel never takes pruning on trust."""
    checker, cert = grid
    assert check(_blank(cert), checker.problem).verdict is Verdict.SAFE
    checker_c, cert_c = close
    assert check(cert_c, checker_c.problem).verdict is Verdict.SAFE
    assert check(_blank(cert_c), checker_c.problem).verdict is Verdict.UNKNOWN


def test_unread_entries_are_still_validated(grid):
    """A NaN or inf in an entry the kernel's pruning never reads is still malformed."""
    checker, cert = grid
    for field, idx in (("separation_directions", (3, 5, 0)), ("segment_directions", (2, 7, 1)),
                       ("margins", (4,))):
        for bad in (np.nan, np.inf, -np.inf):
            arr = np.array(getattr(cert, field), dtype=np.float64)
            arr[idx] = bad
            with pytest.raises(MalformedCertificate, match=field):
                check(dataclasses.replace(cert, **{field: arr}), checker.problem)
    for bad in (3, -1, 2**40):
        m = np.array(cert.separation_method, dtype=np.int64)
        m[5, 9] = bad
        with pytest.raises(MalformedCertificate, match="separation_method"):
            check(dataclasses.replace(cert, separation_method=m), checker.problem)
    m = np.array(cert.separation_method, dtype=np.float64)
    m[1, 2] = 0.5
    with pytest.raises(MalformedCertificate, match="separation_method"):
        check(dataclasses.replace(cert, separation_method=m), checker.problem)


def test_huge_finite_entries_are_data_not_errors(grid):
    """Entries whose sum overflows are finite: the one-pass finiteness test falls back
    to the exact test (and the kernel's verdict does not depend on unread claims)."""
    checker, cert = grid
    d = np.array(cert.separation_directions, dtype=np.float64)
    d[:, :, 0] = 1e308
    result = check(dataclasses.replace(cert, separation_directions=d), checker.problem)
    assert result.verdict is Verdict.SAFE


@pytest.mark.parametrize("dtype", [np.int8, np.int64, np.uint8, np.float64, np.float32])
def test_tier_codes_in_any_real_dtype(close, dtype):
    checker, cert = close
    m = np.asarray(cert.separation_method).astype(dtype)
    assert check(dataclasses.replace(cert, separation_method=m), checker.problem).verdict is Verdict.SAFE


def test_kernel_margin_bounds_every_sampled_execution(close):
    """The pruned kernel's margin (boxes where they decide, tiers elsewhere) is below
    the separation margin of every sampled execution at every step."""
    checker, cert = close
    margin = check(cert, checker.problem).min_margin
    spec = checker.spec
    N = spec.system.n_agents
    A, B = spec.system.dense()
    G0 = spec.initial.generators
    U = np.asarray(cert.commands)
    X = np.asarray(cert.x0).reshape(N, 4)
    ia, ja = spec.pairs
    rng = np.random.default_rng(5)
    worst = np.inf
    for _ in range(200):
        coef = rng.choice([-1.0, 1.0], size=(G0.shape[1], N)) * rng.uniform(0.8, 1.0, size=(1, N))
        x = (X + (G0 @ coef).T).reshape(-1)
        for k in range(U.shape[0] + 1):
            P = x.reshape(N, 4)[:, :2]
            worst = min(worst, float(np.hypot(*(P[ia] - P[ja]).T).min()) - spec.d_min)
            if k < U.shape[0]:
                x = A @ x + B @ U[k]
    assert 0.0 < margin <= worst
