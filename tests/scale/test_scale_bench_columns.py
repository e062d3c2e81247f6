"""The scaling table's arithmetic (benchmarks/bench_aircraft.py, issue 16): the
per-unit-of-work columns and the ratio / spread lines, on made-up timings (no clock)."""

from __future__ import annotations

import importlib.util
import math
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def bench():
    spec = importlib.util.spec_from_file_location("bench_aircraft_cols", ROOT / "benchmarks" / "bench_aircraft.py")
    assert spec is not None
    assert spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod
    spec.loader.exec_module(mod)
    return mod


def test_scaling_row_divides_by_each_unit_of_work(bench) -> None:
    t = {"lbc": np.array([0.30, 0.60]), "check": np.array([0.10, 0.20]),
         "inference": np.array([0.03, 0.06]), "total": np.array([0.40, 0.80]), "cpu": np.array([0.2, 0.3])}
    row = bench.scaling_row(10, t, lengths=[10, 20], call_periods=[300, 600], call_queries=[100, 200])
    assert len(row) == len(bench.SCALING_COLUMNS)
    np.testing.assert_allclose(row[:4], [45.0, 15.0, 4.5, 60.0])  # median ms / aircraft
    np.testing.assert_allclose(row[4:8], [3000.0, 1000.0, 1000.0, 300.0])  # us per unit
    assert row[8] == pytest.approx(25.0)  # median CPU ms / aircraft


def test_scaling_row_without_cpu_timings_has_a_nan_cpu_column(bench) -> None:
    t = {k: np.array([0.1, 0.2]) for k in ("lbc", "check", "inference", "total")}
    row = bench.scaling_row(2, t, lengths=[1, 1], call_periods=[1, 1], call_queries=[1, 1])
    assert math.isnan(row[8])
    assert all(math.isfinite(v) for v in row[:8])


def test_scaling_row_is_nan_when_counts_do_not_line_up(bench) -> None:
    t = {k: np.array([0.1, 0.1, 0.1]) for k in ("lbc", "check", "inference", "total")}
    row = bench.scaling_row(5, t, lengths=[4, 4], call_periods=[0, 0, 0], call_queries=[])
    assert all(math.isnan(v) for v in row[4:])  # the CPU column too: no "cpu" timings
    assert all(math.isfinite(v) for v in row[:4])


def test_steps_without_the_work_are_left_out_of_its_median(bench) -> None:
    t = {k: np.array([0.001, 0.2, 0.4]) for k in ("lbc", "check", "inference", "total")}
    row = bench.scaling_row(1, t, lengths=[2, 2, 2], call_periods=[1, 1, 1], call_queries=[0, 100, 200])
    assert row[7] == pytest.approx(2000.0)  # median of 0.2 / 100 and 0.4 / 200, in us


def test_spread_is_max_over_min_and_ratio_is_last_over_first(bench) -> None:
    rows = [[2.0, 1.0], [4.0, 3.0], [1.0, 2.0]]
    ratio, spread = bench.spread_lines(rows, [15, 30, 60])
    np.testing.assert_allclose(ratio, [0.5, 2.0])
    np.testing.assert_allclose(spread, [4.0, 3.0])
