"""The ``f16-check`` subcommand module (wired into ``bbverify`` by the lead)."""

from __future__ import annotations

import argparse
from pathlib import Path

import pytest

from bbverify.aircraft.f16 import cli


def _parse(argv: list[str]) -> argparse.Namespace:
    parser = argparse.ArgumentParser()
    cli.add_arguments(parser)
    return parser.parse_args(argv)


def test_check_passes_on_the_reference(
    shared_dir: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert cli.run(_parse(["--shared", str(shared_dir)])) == 0
    out = capsys.readouterr().out
    assert "derivative morelli" in out
    assert "trajectory wp" in out
    assert "all within target" in out


def test_check_reports_missing_reference(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert cli.run(_parse(["--shared", str(tmp_path)])) == 2
    assert "no reference vectors" in capsys.readouterr().err
