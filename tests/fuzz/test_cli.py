"""``bbverify fuzz`` and ``bbverify campaign`` through their argparse entry points."""

from __future__ import annotations

import argparse

import pytest

from bbverify.fuzz import cli

pytest.importorskip("bbverify.testing")


def _fuzz(argv):
    parser = argparse.ArgumentParser()
    cli.add_arguments(parser)
    return cli.run(parser.parse_args(argv))


def _campaign(argv):
    parser = argparse.ArgumentParser()
    cli.add_campaign_arguments(parser)
    return cli.run_campaign(parser.parse_args(argv))


def test_fuzz_sound_demo_exits_zero_and_reports(capsys, tmp_path):
    code = _fuzz(["demo", "--examples", "10", "--faults", "check-error,check-garbage",
                  "--out", str(tmp_path), "--table", str(tmp_path / "t.csv")])
    out = capsys.readouterr().out
    assert code == 0
    assert "steps fuzzed             400" in out
    assert "violations               0" in out
    assert "rejections by reason" in out
    assert "time per step" in out
    assert (tmp_path / "t.csv").exists()


def test_fuzz_unsound_dm_exits_one_and_replay_reproduces(capsys, tmp_path):
    assert _fuzz(["demo", "--examples", "60", "--dm", "truncated", "--out", str(tmp_path)]) == 1
    files = list(tmp_path.glob("*.json"))
    assert len(files) == 1
    capsys.readouterr()
    assert _fuzz(["--replay", str(files[0])]) == 1
    assert "VIOLATION reproduced" in capsys.readouterr().out


def test_fuzz_with_two_workers_splits_the_examples(capsys, tmp_path):
    assert _fuzz(["demo", "--examples", "6", "--workers", "2", "--out", str(tmp_path),
                  "--deadline", "0.05"]) == 0
    assert "examples / episodes      6 / 6" in capsys.readouterr().out


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["nope"], "unknown built-in target"),
        (["demo", "--dm", "paper-ray"], "no decision-module variant 'paper-ray'"),
        (["demo", "--faults", "melt"], "unknown kinds"),
        ([], "give a TARGET"),
        (["demo", "--examples", "0"], "must be >= 1"),
    ],
)
def test_fuzz_usage_errors_exit_two(capsys, argv, message):
    assert _fuzz(argv) == 2
    assert message in capsys.readouterr().err


def test_replay_of_a_non_counterexample_exits_two(capsys, tmp_path):
    bad = tmp_path / "x.json"
    bad.write_text("{}")
    assert _fuzz(["--replay", str(bad)]) == 2
    assert "not a bbverify fuzz counterexample" in capsys.readouterr().err


def test_campaign_prints_the_reliability_table(capsys, tmp_path):
    code = _campaign(["--steps", "400", "--targets", "demo", "--out", str(tmp_path)])
    out = capsys.readouterr().out
    assert code == 0
    for text in ("steps fuzzed", "faults by kind", "violations               0",
                 "stored-sequence losses   0", "median", "p99", "target met: True"):
        assert text in out, text


def test_fuzz_sweep_writes_one_row_per_combination(capsys, tmp_path):
    table = tmp_path / "sweep.csv"
    code = _fuzz(["demo", "--examples", "3", "--sweep", "start=1.0,6.0", "--sweep", "gain=1.0,2.5",
                  "--seeds", "2", "--deadline", "0.05", "--out", str(tmp_path), "--table", str(table)])
    assert code == 0
    import csv

    rows = list(csv.DictReader(table.open()))
    assert len(rows) == 2 * 2 * 2
    assert {(r["params"], r["seed"]) for r in rows} == {
        (f'{{"gain": {g}, "start": {s}}}', str(seed))
        for g in (1.0, 2.5) for s in (1.0, 6.0) for seed in (0, 1)}
