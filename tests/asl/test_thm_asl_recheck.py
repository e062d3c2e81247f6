"""THM-ASL step 3: the stored proof data re-checks without a solver, and mutations are caught.

``verify_asl_proof`` recomputes the Jacobian enclosure over the box around S
from the stored P, xhat, rho, the Krawczyk test, every matrix inequality and
every claimed constant (proofs/THM-ASL.md). Perturbing rho up, c up, a claimed
constant the wrong way, or P must make it fail.
"""

from __future__ import annotations

import copy
import json
from importlib import resources

import numpy as np
import pytest

from bbverify.aircraft.f16 import asl
from bbverify.aircraft.f16._asl_verify import verify_asl_proof
from bbverify.errors import MalformedCertificate


@pytest.fixture(scope="module")
def data() -> dict:
    text = (
        resources.files("bbverify.aircraft.f16").joinpath("asl_proof.json").read_text()
    )
    return json.loads(text)


@pytest.fixture(scope="module")
def check(data):
    return verify_asl_proof(data)


def test_thm_asl_stored_proof_closes(check) -> None:
    assert check.ok, check.failures
    n = check.numbers
    assert n["contraction_lambda_min"] > 0.0
    assert n["lambda_min_P"] > 0.0
    assert n["krawczyk_margin"] > 0.0
    assert n["kink_boxes"] == 0.0


def test_thm_asl_claims_are_the_recomputed_ones(data, check) -> None:
    cl = data["claims"]
    n = check.numbers
    assert cl["track_a"] >= n["track_a"]
    assert cl["track_b"] >= n["track_b"]
    assert cl["speed_lo"] <= n["speed_lo"] <= n["speed_hi"] <= cl["speed_hi"]
    assert cl["alt_lo"] <= n["alt_lo"] <= n["alt_hi"] <= cl["alt_hi"]
    assert (data["model"], data["flags"], data["h_cmd"], data["v_cmd"]) == (
        0,
        0,
        1000.0,
        807.0,
    )


def _mutated(data: dict, **changes) -> dict:
    d = copy.deepcopy(data)
    for key, value in changes.items():
        if key.startswith("claims."):
            d["claims"][key.split(".", 1)[1]] = value
        else:
            d[key] = value
    return d


@pytest.mark.parametrize(
    ("label", "change"),
    [
        ("rho up 3 %", lambda d: {"rho": d["rho"] * 1.03}),
        ("c up 50 %", lambda d: {"c": d["c"] * 1.5}),
        ("P halved", lambda d: {"P": (np.array(d["P"]) * 0.5).tolist()}),
        ("P asymmetric", lambda d: {"P": _asym(d["P"])}),
        ("P off-diagonal", lambda d: {"P": _offdiag(d["P"])}),
        (
            "pinv bound down",
            lambda d: {
                "pinv_diag_bound": (np.array(d["pinv_diag_bound"]) * 0.9).tolist()
            },
        ),
        ("xhat moved", lambda d: {"xhat": _moved(d["xhat"])}),
        (
            "equilibrium box outside",
            lambda d: {
                "eq_box_lo": _moved(d["eq_box_lo"]),
                "eq_box_hi": _moved(d["eq_box_hi"]),
            },
        ),
        ("scale not power of two", lambda d: {"scale": [s * 1.5 for s in d["scale"]]}),
    ],
)
def test_thm_asl_mutation_is_caught(data, label, change) -> None:
    bad = _mutated(data, **change(data))
    assert not verify_asl_proof(bad).ok, label


def test_thm_asl_every_weakened_claim_is_caught_and_named(data) -> None:
    """Each claimed constant moved the wrong way is reported by name (one re-check)."""
    cl = data["claims"]
    bad = _mutated(
        data,
        **{
            "claims.track_a": cl["track_a"] * 0.9,
            "claims.track_b": cl["track_b"] * 0.5,
            "claims.speed_lo": cl["speed_lo"] + 0.01,
            "claims.speed_hi": cl["speed_hi"] - 0.01,
            "claims.alt_lo": cl["alt_lo"] + 0.01,
            "claims.alt_hi": cl["alt_hi"] - 0.01,
        },
    )
    failures = verify_asl_proof(bad).failures
    for key in ("track_a", "track_b", "speed_lo", "speed_hi", "alt_lo", "alt_hi"):
        assert any(f.startswith(f"claim {key} ") for f in failures), key
    assert len(failures) == 6  # nothing else changed


def _asym(p):
    a = np.array(p)
    a[0, 1] *= 1.0 + 1e-9
    return a.tolist()


def _offdiag(p):
    a = np.array(p)
    a[1, 6] = a[6, 1] = a[1, 6] + 0.4 * np.sqrt(a[1, 1] * a[6, 6])
    return a.tolist()


def _moved(x):
    a = np.array(x, dtype=float)
    a[0] += 5e-3  # 5 mm/s in speed: far outside the 1e-9-wide equilibrium box
    return a.tolist()


@pytest.mark.parametrize(
    ("key", "value", "match"),
    [
        ("rho", float("nan"), "rho"),
        ("P", [[1.0]], "P"),
        ("xhat", [0.0] * 12, "xhat"),
        ("theorem", "THM-X", "theorem"),
        ("scale", [3.0] * 13, "powers of two"),
    ],
)
def test_malformed_data_is_rejected_with_a_clear_error(data, key, value, match) -> None:
    bad = _mutated(data, **{key: value})
    with pytest.raises(MalformedCertificate, match=match):
        asl.load_invariant(bad)


def _check_script():
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parents[2] / "proofs" / "asl" / "check.py"
    spec = importlib.util.spec_from_file_location("asl_check_script", path)
    assert spec is not None
    assert spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_check_script_exit_status(data, tmp_path, capsys) -> None:
    """proofs/asl/check.py exits 0 on the stored data and 1 on a mutant."""
    script = _check_script()
    assert script.main([]) == 0
    bad = _mutated(data, rho=data["rho"] * 1.1)
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(bad))
    assert script.main([str(path)]) == 1
    assert "FAILED" in capsys.readouterr().err
