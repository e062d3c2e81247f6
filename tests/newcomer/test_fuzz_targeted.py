"""`bbverify fuzz robots --dm paper-ray` finds the paper's counterexample on every seed;
`--executor dask` without `--scheduler` runs on a LocalCluster."""

from __future__ import annotations

import json

import pytest

from bbverify.cli import main
from bbverify.fuzz import CampaignTask, replay, run_task


def test_paper_ray_counterexample_with_the_default_seed(capsys, tmp_path):
    # The README's command, default seed and examples.
    assert main(["fuzz", "robots", "--dm", "paper-ray", "--out", str(tmp_path)]) == 1
    out = capsys.readouterr().out
    assert "violations               1" in out
    files = list(tmp_path.glob("robots-paper-ray-seed0-*.json"))
    assert len(files) == 1
    data = json.loads(files[0].read_text())
    assert data["dm"] == "paper-ray"
    assert replay(files[0]).violation is not None


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_paper_ray_counterexample_is_the_first_example_of_any_seed(seed):
    row = run_task(CampaignTask("robots", dm="paper-ray", seed=seed, examples=1,
                                shrink=False)).row
    assert row["violations"] == 1
    assert row["episodes"] <= 2  # the first example, and hypothesis's final replay of it


def test_the_sound_dm_rejects_the_known_counterexample():
    row = run_task(CampaignTask("robots", seed=0, examples=1, shrink=False)).row
    assert row["episodes"] == 1
    assert row["violations"] == 0
    assert row["stored_losses"] == 0
    # The first example is the known one: the push is refused (the exact certificate
    # cannot clear a pair that passes within d_min), coasting from rest is accepted.
    rejected = sum(v for k, v in row.items() if k.startswith("rejected:"))
    assert rejected == 1
    assert row["accepted"] == row["steps"] - 1


def test_dask_executor_without_a_scheduler_starts_a_local_cluster(capsys, tmp_path):
    pytest.importorskip("distributed")
    code = main(["fuzz", "demo", "--examples", "4", "--executor", "dask", "--workers", "1",
                 "--out", str(tmp_path), "--deadline", "0.05"])
    assert code == 0
    assert "examples / episodes      4 / 4" in capsys.readouterr().out
