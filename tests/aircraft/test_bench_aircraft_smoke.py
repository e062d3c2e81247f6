"""Smoke run of ``benchmarks/bench_aircraft.py --quick`` (issue 16): it runs and prints
every table. No timing is asserted: speed lives in the benchmark, not in tests."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def test_bench_aircraft_quick_prints_every_table():
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    out = subprocess.run(
        [sys.executable, str(ROOT / "benchmarks" / "bench_aircraft.py"), "--quick", "--parts", "table", "scaling"],
        capture_output=True, text=True, env=env, timeout=600, check=False,
    )
    assert out.returncode == 0, out.stderr[-2000:]
    text = out.stdout
    assert "step median / p95 / p99 / max s" in text
    assert "AC share on / off" in text
    assert "whole step ms/aircraft" in text
    assert "| ratio 6 / 3 |" in text
    assert "| max / min over all sizes |" in text
    assert "LBC us per aircraft-period flown" in text
    assert "widest spread, per unit of work: " in text
    assert "widest spread, all columns: " in text
    # Both table rows (deadlines on and off) for the quick fleet.
    assert "| 3 (90,000 ft) | on |" in text
    assert "| 3 (90,000 ft) | off |" in text
