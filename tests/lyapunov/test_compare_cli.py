"""Smoke test of ``bbverify compare simplex`` (few seeds and steps)."""

from __future__ import annotations

from bbverify.cli import main


def test_compare_simplex_prints_table_and_writes_png(tmp_path, capsys):
    assert main(["compare", "simplex", "--seeds", "2", "--steps", "40", "--out", str(tmp_path), "--quiet"]) == 0
    out = capsys.readouterr().out
    assert "| mean |" in out
    assert "BSA" in out
    png = tmp_path / "compare_simplex.png"
    assert png.exists()
    assert png.stat().st_size > 10_000
    assert (tmp_path / "compare_simplex.md").read_text().count("\n") >= 4


def test_compare_simplex_refuses_zero_seeds(tmp_path):
    assert main(["compare", "simplex", "--seeds", "0", "--out", str(tmp_path)]) == 2
