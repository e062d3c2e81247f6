"""Campaigns: the sound DM holds under fuzzing, the unsound one is caught and shrunk,
results tables have the same columns locally and on Dask."""

from __future__ import annotations

import csv
import json

import pytest

from bbverify import InvalidArgument
from bbverify.fuzz import (
    COLUMNS,
    CampaignTask,
    LocalExecutor,
    load_counterexample,
    replay,
    run_task,
    split_task,
    summarize,
    sweep,
    write_table,
)

pytest.importorskip("bbverify.testing")

# Controllers without hangs (deadline None) make a task's counts exactly reproducible.
NO_HANG = {"ac_deadline": None, "lbc_deadline": None}
STEP_COUNTS = ("examples", "episodes", "steps", "accepted", "violations", "stored_losses")


def test_sound_dm_holds_under_every_adversary_and_fault():
    out = run_task(CampaignTask("demo", examples=40, faults=("all",), seed=3))
    row = out.row
    assert row["violations"] == 0
    assert row["violating_episodes"] == 0
    assert row["stored_losses"] == 0
    assert row["steps"] == 40 * 40  # no episode ended early
    # Not vacuous: proposals were accepted, and the adversaries did misbehave.
    assert row["accepted"] > 0
    for kind in ("ac-invalid", "lbc-invalid", "lbc-wrong-first", "lbc-raise"):
        assert row[f"fault:{kind}"] > 0, kind
    assert sum(row[f"fault:{k}"] for k in ("check-timeout", "check-error", "check-garbage", "check-forged")) > 0
    assert out.step_times.shape == (row["steps"],)


def test_fuzzer_finds_shrinks_and_saves_a_real_violation_of_the_unsound_dm(tmp_path):
    shrunk = run_task(CampaignTask("demo", dm="truncated", examples=60, out_dir=str(tmp_path)))
    assert shrunk.row["violations"] == 1
    path = shrunk.row["counterexample"]
    data = load_counterexample(path)
    assert data["dm"] == "truncated"
    assert data["violation"]["margin"] < 0
    assert len(data["log"]) == data["violation"]["step"]  # the episode stops at it
    # Replaying the file with the current code reproduces the same violation ...
    again = replay(path)
    assert again.violation == data["violation"]
    # ... and the same recorded controller answers do not break the sound DM.
    data["dm"] = "sound"
    assert replay(data).violation is None
    # Shrinking made it no bigger than the first failure hypothesis found.
    raw = run_task(CampaignTask("demo", dm="truncated", examples=60, shrink=False,
                                out_dir=str(tmp_path / "raw")))
    raw_data = load_counterexample(raw.row["counterexample"])
    assert len(data["recipe"]["ac"]) + len(data["recipe"]["lbc"]) <= (
        len(raw_data["recipe"]["ac"]) + len(raw_data["recipe"]["lbc"]))


def test_tasks_are_reproducible_from_their_seed():
    a = run_task(CampaignTask("demo", examples=15, seed=11, faults=("check-error",), **NO_HANG))
    b = run_task(CampaignTask("demo", examples=15, seed=11, faults=("check-error",), **NO_HANG))
    c = run_task(CampaignTask("demo", examples=15, seed=12, faults=("check-error",), **NO_HANG))
    keys = [k for k in COLUMNS if k not in ("median_step_ms", "p99_step_ms", "wall_s")]
    assert {k: a.row[k] for k in keys} == {k: b.row[k] for k in keys}
    assert {k: a.row[k] for k in keys} != {k: c.row[k] for k in keys}


def test_task_validation_and_splitting():
    with pytest.raises(InvalidArgument, match="examples"):
        CampaignTask("demo", examples=0)
    with pytest.raises(InvalidArgument, match="faults"):
        CampaignTask("demo", faults=("melt",))
    task = CampaignTask("demo", examples=10, seed=5, params={"start": 2.0})
    parts = split_task(task, 3)
    assert [p.examples for p in parts] == [4, 3, 3]
    assert [p.seed for p in parts] == [5, 6, 7]
    assert all(p.params == (("start", 2.0),) for p in parts)
    assert len(split_task(task, 50)) == 10


def test_sweep_covers_the_grid():
    tasks = sweep("demo", {"start": [1.0, 5.0], "gain": [1.0, 2.5, 4.0]}, seeds=[0, 1], examples=3)
    assert len(tasks) == 12
    assert {t.params for t in tasks} == {
        (("gain", g), ("start", s)) for g in (1.0, 2.5, 4.0) for s in (1.0, 5.0)}
    with pytest.raises(InvalidArgument, match="non-empty list"):
        sweep("demo", {"start": []}, seeds=[0])


def test_custom_adversaries_hook_and_its_errors():
    out = run_task(CampaignTask("demo", examples=5, adversaries="fuzz_helpers:light_adversaries"))
    assert out.row["steps"] == 5 * 40
    assert out.row["violations"] == 0
    with pytest.raises(InvalidArgument, match="module:attribute"):
        run_task(CampaignTask("demo", examples=1, adversaries="nocolon"))
    with pytest.raises(InvalidArgument, match="cannot load"):
        run_task(CampaignTask("demo", examples=1, adversaries="fuzz_helpers:nope"))


def test_tables_have_the_fixed_columns(tmp_path):
    outcomes = LocalExecutor(1).run(sweep("demo", {"start": [1.0, 6.0]}, seeds=[0], examples=4,
                                          **NO_HANG))
    path = write_table(outcomes, tmp_path / "t.csv")
    with path.open() as fh:
        rows = list(csv.DictReader(fh))
    assert tuple(rows[0]) == COLUMNS
    assert len(rows) == 2
    assert [json.loads(r["params"]) for r in rows] == [{"start": 1.0}, {"start": 6.0}]
    pd = pytest.importorskip("pandas")
    pytest.importorskip("pyarrow")
    pq = write_table(outcomes, tmp_path / "t.parquet")
    frame = pd.read_parquet(pq)
    assert tuple(frame.columns) == COLUMNS
    with pytest.raises(InvalidArgument, match=r"\.csv or \.parquet"):
        write_table(outcomes, tmp_path / "t.txt")
    summary = summarize(outcomes)
    assert summary["steps"] == sum(o.row["steps"] for o in outcomes)


def test_local_process_pool_gives_the_same_rows_as_in_process():
    tasks = split_task(CampaignTask("demo", examples=8, seed=2, **NO_HANG), 2)
    serial = LocalExecutor(1).run(tasks)
    pooled = LocalExecutor(2).run(tasks)
    assert [{k: o.row[k] for k in STEP_COUNTS} for o in serial] == [
        {k: o.row[k] for k in STEP_COUNTS} for o in pooled]


def test_dask_local_cluster_gives_the_same_table_as_a_local_run():
    distributed = pytest.importorskip("distributed")
    from bbverify.fuzz import DaskExecutor

    tasks = split_task(CampaignTask("demo", examples=6, seed=4, **NO_HANG), 2)
    local = LocalExecutor(1).run(tasks)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster, \
            distributed.Client(cluster) as client:
        remote = DaskExecutor(client=client).run(tasks)
    assert [tuple(o.row) for o in remote] == [COLUMNS, COLUMNS]
    assert [{k: o.row[k] for k in STEP_COUNTS} for o in remote] == [
        {k: o.row[k] for k in STEP_COUNTS} for o in local]


def test_unknown_executor_and_bad_dask_workers_are_refused():
    pytest.importorskip("distributed")
    from bbverify.fuzz import DaskExecutor, make_executor

    with pytest.raises(InvalidArgument, match="workers"):
        DaskExecutor(workers=0)
    with pytest.raises(InvalidArgument, match="'local' or 'dask'"):
        make_executor("cloud")


def test_disturbances_at_the_bounds_hold_for_a_robust_dm_and_break_a_nominal_one(tmp_path):
    sound = run_task(CampaignTask("fuzz_helpers:disturbed_target", examples=30,
                                  faults=("disturbance",), **NO_HANG))
    assert sound.row["violations"] == 0
    assert sound.row["stored_losses"] == 0
    assert sound.row["fault:disturbance"] > 0
    assert sound.row["accepted"] > 0
    broken = run_task(CampaignTask("fuzz_helpers:disturbed_target", dm="nominal", examples=300,
                                   faults=("disturbance",), out_dir=str(tmp_path), **NO_HANG))
    assert broken.row["violations"] == 1
    data = load_counterexample(broken.row["counterexample"])
    assert any(entry["w"] is not None for entry in data["log"])
    assert replay(data).violation == data["violation"]
    # Without disturbances the nominal check is enough: the fault is what finds it.
    calm = run_task(CampaignTask("fuzz_helpers:disturbed_target", dm="nominal", examples=30,
                                 **NO_HANG))
    assert calm.row["violations"] == 0
