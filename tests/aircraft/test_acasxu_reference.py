"""The real ACAS Xu networks against the reference vectors (skip without ../shared)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from bbverify.aircraft.acasxu import (
    ACASXU_INPUT_MEAN,
    ACASXU_INPUT_RANGE,
    RANGE_CUTOFF_FT,
    REAL_NETWORK_NAMES,
    NetworkSet,
    encounter_inputs,
    fleet_advisories,
    load_networks,
    load_nnet,
    load_onnx,
    pair_advisories,
    save_nnet,
)

# F-16 state columns (reference/f16/README.md): vt=0, psi=5, pn=9, pe=10.
ENCOUNTER_COLUMNS = [9, 10, 5, 0]


@pytest.fixture(scope="module")
def real(shared_dir: Path) -> NetworkSet:
    return load_networks(shared_dir / "acasxu")


@pytest.fixture(scope="module")
def vectors(shared_dir: Path) -> dict[str, np.ndarray]:
    with np.load(shared_dir / "acasxu" / "vectors.npz") as d:
        return {k: d[k] for k in d.files}


def test_normalisation_constants_match_the_reference(vectors) -> None:
    np.testing.assert_array_equal(vectors["input_means"][:5], ACASXU_INPUT_MEAN)
    np.testing.assert_array_equal(vectors["input_ranges"][:5], ACASXU_INPUT_RANGE)


def test_scaled_inputs_are_bitwise_the_reference(real, vectors) -> None:
    for net in real.networks:
        np.testing.assert_array_equal(net.normalize(vectors["raw_inputs"]).astype(np.float32), vectors["scaled_inputs"])


@pytest.mark.parametrize("backend", ["numpy", "torch"])
def test_random_queries_float32(real, vectors, backend) -> None:
    raw = vectors["raw_inputs"]
    for k in range(5):
        s = real.scores(raw, np.full(raw.shape[0], k), backend=backend)
        np.testing.assert_allclose(s, vectors["outputs"][k], rtol=0, atol=1e-5)
        np.testing.assert_array_equal(np.argmin(s, axis=1), vectors["advisory"][k])


def test_random_queries_float64(real, vectors) -> None:
    raw = vectors["raw_inputs"]
    for k in range(5):
        s = real.scores(raw, np.full(raw.shape[0], k), precision="float64")
        np.testing.assert_allclose(s, vectors["outputs_f64"][k], rtol=0, atol=1e-5)
        np.testing.assert_array_equal(np.argmin(s, axis=1), vectors["advisory"][k])


def test_onnx_to_nnet_round_trip_keeps_outputs(real, vectors, tmp_path) -> None:
    for k, net in enumerate(real.networks):
        save_nnet(net, tmp_path / f"n{k}.nnet")
        back = load_nnet(tmp_path / f"n{k}.nnet")
        assert back.same_as(net)
        np.testing.assert_array_equal(back.evaluate(vectors["scaled_inputs"]), net.evaluate(vectors["scaled_inputs"]))


def test_real_files_have_the_acasxu_shape(shared_dir: Path) -> None:
    for name in REAL_NETWORK_NAMES:
        assert load_onnx(shared_dir / "acasxu" / name).layer_sizes == (5, 50, 50, 50, 50, 50, 50, 5)


def test_state_to_advisory_chain(real, vectors) -> None:
    """Recorded F-16 states -> encounter_inputs -> network of q_prev_adv -> q_adv."""
    own = vectors["q_own_state"][:, ENCOUNTER_COLUMNS]
    intr = vectors["q_intr_state"][:, ENCOUNTER_COLUMNS]
    raw = encounter_inputs(own, intr)
    queried = ~np.isnan(vectors["q_raw_inputs"][:, 0])
    assert np.count_nonzero(~queried) == 42
    np.testing.assert_allclose(raw[queried], vectors["q_raw_inputs"][queried], rtol=0, atol=1e-9)
    assert np.all(raw[~queried, 0] > RANGE_CUTOFF_FT)
    adv, scores = pair_advisories(real, raw, vectors["q_prev_adv"])
    np.testing.assert_array_equal(adv, vectors["q_adv"])
    np.testing.assert_array_equal(np.isnan(scores), np.isnan(vectors["q_outputs"]))
    np.testing.assert_allclose(scores[queried], vectors["q_outputs"][queried], rtol=0, atol=1e-5)


@pytest.mark.parametrize("prefix", ["n3", "n4", "n7", "n15"])
def test_fleet_decisions_of_the_circle_scenarios(real, shared_dir: Path, prefix: str) -> None:
    """Every decision of the reference's circle runs, from its recorded states."""
    with np.load(shared_dir / "reference" / "f16" / "scenarios.npz") as d:
        x, t1, td = d[f"{prefix}_x_1hz"], d[f"{prefix}_t_1hz"], d[f"{prefix}_decision_t"]
        pair_ref, cmd_ref, closest_ref = (d[f"{prefix}_decision_{s}"] for s in ("pair_adv", "cmd", "closest"))
    n = x.shape[1]
    prev = np.zeros((n, n), dtype=np.int64)
    for k, t in enumerate(td):
        assert abs(t1[2 * k] - t) < 1e-6
        st = x[2 * k]
        fa = fleet_advisories(st[:, 9], st[:, 10], st[:, 5], st[:, 0], prev, real)
        np.testing.assert_array_equal(fa.pair_advisory, pair_ref[k], err_msg=f"decision {k}")
        np.testing.assert_array_equal(fa.command, cmd_ref[k], err_msg=f"decision {k}")
        np.testing.assert_array_equal(fa.closest, closest_ref[k], err_msg=f"decision {k}")
        prev = fa.pair_advisory


def test_ownship_indexing_changes_the_decisions(real, shared_dir: Path) -> None:
    """The documented alternative choice does differ on a recorded run (7 aircraft)."""
    with np.load(shared_dir / "reference" / "f16" / "scenarios.npz") as d:
        x, cmd_ref = d["n7_x_1hz"], d["n7_decision_cmd"]
    n = x.shape[1]
    prev = np.zeros((n, n), dtype=np.int64)
    prev_own = np.zeros(n, dtype=np.int64)
    differs = False
    for k in range(cmd_ref.shape[0]):
        st = x[2 * k]
        fa = fleet_advisories(st[:, 9], st[:, 10], st[:, 5], st[:, 0], prev, real, index_by="ownship", prev_own=prev_own)
        differs |= not np.array_equal(fa.command, cmd_ref[k])
        prev, prev_own = fa.pair_advisory, fa.command
    assert differs
