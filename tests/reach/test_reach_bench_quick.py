"""``benchmarks/bench_reach.py --quick`` runs and prints its scaling table (no timing assertion)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def test_bench_reach_quick_prints_the_scaling_table():
    env = dict(os.environ)
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    out = subprocess.run(
        [sys.executable, str(ROOT / "benchmarks" / "bench_reach.py"), "--quick"],
        capture_output=True, text=True, env=env, cwd=ROOT, timeout=600, check=False,
    )
    assert out.returncode == 0, out.stderr
    text = out.stdout
    assert "Reach at scale" in text
    for row in ("7 x 12", "14 x 12", "7 x 48"):
        assert row in text
    for verdict in ("SAFE", "UNSAFE", "UNKNOWN"):
        assert verdict in text
    assert "cost per agent-step, largest / smallest size" in text
    assert "kernel re-check (safe)" in text
    # Per horizon: the fleet-size scaling, the fit, the 2-agent floor and the cost above it.
    per_k = [ln for ln in text.splitlines() if ln.strip().startswith("K = 12") and "floor" in ln]
    assert len(per_k) == 3
    assert all("above it" in ln and "fit" in ln for ln in per_k)
    for label in ("per agent-step", "above the floor"):
        assert f"widest spread per horizon, {label}: " in text
    assert "unsafe / safe, unknown / safe, kernel / check" in text
    # One ratio line per size, each with the three ratios.
    for row in ("7 x 12", "14 x 12", "7 x 48"):
        lines = [ln for ln in text.splitlines() if ln.strip().startswith(row) and "unsafe/safe" in ln]
        assert len(lines) == 1
        assert "kernel/check" in lines[0]


def test_bench_reach_rejects_bad_arguments():
    out = subprocess.run(
        [sys.executable, str(ROOT / "benchmarks" / "bench_reach.py"), "--rounds", "0"],
        capture_output=True, text=True, cwd=ROOT, timeout=120, check=False,
        env={**os.environ, "PYTHONPATH": str(ROOT)},
    )
    assert out.returncode != 0
    assert "--rounds" in out.stderr
