"""The SDP synthesis: every result re-checks in the kernel; infeasible problems raise."""

from __future__ import annotations

import numpy as np
import pytest

from bbverify import InvalidArgument, from_dict, kernel, to_dict
from bbverify.errors import InfeasibleSynthesis, SynthesisError
from bbverify.lyapunov import (
    ConstrainedLinearSystem,
    ellipsoid_volume,
    linear_problem,
    synthesize_lyapunov,
)

BOX2 = {"H": [[1, 0], [-1, 0], [0, 1], [0, -1]], "h": [1, 1, 1, 1]}


def test_double_integrator_certificate_rechecks_in_kernel(di_system, di_cert):
    result = kernel.check(di_cert, linear_problem(di_system))
    assert result.is_safe, result.reason
    assert np.array_equal(di_cert.P, di_cert.P.T)
    # Schur stable closed loop, and a sizeable ellipsoid (log det was maximised).
    acl = di_system.A + di_system.B @ di_cert.K
    assert np.max(np.abs(np.linalg.eigvals(acl))) < 1.0
    assert ellipsoid_volume(di_cert) > 0.5


@pytest.mark.parametrize(
    "system",
    [
        ConstrainedLinearSystem(A=[[1.2]], B=[[1.0]], H=[[1.0], [-1.0]], h=[1.0, 2.0], umax=[0.3]),
        ConstrainedLinearSystem(
            A=[[1.0, 0.1, 0.0], [0.0, 1.0, 0.1], [0.0, 0.0, 1.05]], B=[[0.0], [0.0], [0.1]],
            H=np.vstack([np.eye(3), -np.eye(3), [[1.0, 1.0, 0.0]]]), h=[1, 2, 3, 1, 2, 3, 1.5],
            umax=[2.0],
        ),
        ConstrainedLinearSystem(A=[[0.9, 0.2], [-0.1, 1.1]], B=[[1.0, 0.0], [0.0, 1.0]], umax=[0.5, 0.2], **BOX2),
    ],
    ids=["scalar-unstable", "triple-integrator-ish", "two-inputs"],
)
def test_synthesis_results_recheck_in_kernel(system):
    cert = synthesize_lyapunov(system)
    assert kernel.check(cert, linear_problem(system)).is_safe
    assert cert.invariance_margin > 0
    assert cert.state_margin >= 0
    assert cert.input_margin >= 0


def test_certificate_survives_json_and_rechecks(di_system, di_cert):
    again = from_dict(to_dict(di_cert))
    assert kernel.check(again, linear_problem(di_system)).is_safe


def test_unstabilisable_pair_is_infeasible():
    system = ConstrainedLinearSystem(A=[[1.1, 0.0], [0.0, 1.0]], B=[[0.0], [1.0]], umax=[1.0], **BOX2)
    with pytest.raises(InfeasibleSynthesis, match="stabilised"):
        synthesize_lyapunov(system)


def test_uncontrollable_marginal_mode_is_infeasible_at_a_decay_below_one():
    system = ConstrainedLinearSystem(A=[[1.0, 0.0], [0.0, 0.5]], B=[[0.0], [1.0]], umax=[1.0], **BOX2)
    with pytest.raises(InfeasibleSynthesis):
        synthesize_lyapunov(system, decay=0.99)


@pytest.mark.parametrize("h", [[1.0, 0.0, 1.0, 1.0], [1.0, -0.5, 1.0, 1.0]])
def test_constraints_excluding_the_origin_are_infeasible(h):
    system = ConstrainedLinearSystem(A=[[1.0, 0.1], [0.0, 1.0]], B=[[0.0], [0.1]], H=BOX2["H"], h=h, umax=[1.0])
    with pytest.raises(InfeasibleSynthesis, match="origin"):
        synthesize_lyapunov(system)


def test_infeasible_is_a_synthesis_error():
    assert issubclass(InfeasibleSynthesis, SynthesisError)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [({"decay": 0.0}, "decay"), ({"decay": 1.5}, "decay"), ({"decay": float("nan")}, "decay"),
     ({"backoff": 0.7}, "backoff"), ({"backoff": -1.0}, "backoff")],
)
def test_bad_synthesis_arguments(di_system, kwargs, match):
    with pytest.raises(InvalidArgument, match=match):
        synthesize_lyapunov(di_system, **kwargs)


def test_synthesis_needs_a_system():
    with pytest.raises(InvalidArgument, match="ConstrainedLinearSystem"):
        synthesize_lyapunov({"A": [[1.0]]})  # type: ignore[arg-type]


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"A": [[1.0, 0.0]], "B": [[1.0]], "H": [[1.0]], "h": [1.0], "umax": [1.0]}, "A"),
        ({"A": [[1.0]], "B": [[1.0], [2.0]], "H": [[1.0]], "h": [1.0], "umax": [1.0]}, "B"),
        ({"A": [[1.0]], "B": [[1.0]], "H": [[1.0, 2.0]], "h": [1.0], "umax": [1.0]}, "H"),
        ({"A": [[1.0]], "B": [[1.0]], "H": [[1.0]], "h": [1.0, 2.0], "umax": [1.0]}, "h"),
        ({"A": [[np.nan]], "B": [[1.0]], "H": [[1.0]], "h": [1.0], "umax": [1.0]}, "NaN"),
        ({"A": [[1.0]], "B": [[1.0]], "H": [[1.0]], "h": [1.0], "umax": [0.0]}, "umax"),
        ({"A": [[1.0]], "B": [[1.0]], "H": [[1.0]], "h": [np.inf], "umax": [1.0]}, "NaN or inf"),
        ({"A": [[1.0]], "B": [[1.0]], "H": [[1.0], [-1.0]], "h": [1.0, 1.0], "umax": [1.0],
          "names": ("a", "a")}, "names"),
    ],
)
def test_bad_systems_are_refused(kwargs, match):
    with pytest.raises(InvalidArgument, match=match):
        ConstrainedLinearSystem(**kwargs)


def test_importing_the_lyapunov_package_does_not_import_cvxpy():
    import json
    import subprocess
    import sys

    code = "import sys, json, bbverify.lyapunov, bbverify.simplex; print(json.dumps(sorted(sys.modules)))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    loaded = json.loads(out.stdout)
    assert not [m for m in loaded if m.split(".")[0] in {"cvxpy", "clarabel", "matplotlib"}]
