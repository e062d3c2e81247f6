"""Bad input fails before the work: one line on stderr, exit status 2, no traceback.

Each test runs ``bbverify.cli.main`` in-process with the command's work replaced by
a function that fails the test if it is ever called ("before the work" is then a
fact, not a timing), and checks that no output file was written.
"""

from __future__ import annotations

import importlib.util
import subprocess
import sys
from pathlib import Path

import pytest

from bbverify.cli import main

ROOT = Path(__file__).resolve().parents[2]


def _no_work(*args: object, **kwargs: object) -> None:
    pytest.fail("the command started its work despite bad input")


@pytest.fixture
def no_simulation(monkeypatch: pytest.MonkeyPatch) -> None:
    """Every long-running entry point the CLIs call fails the test if reached."""
    import bbverify.aircraft.system as aircraft_system
    import bbverify.fuzz.cli as fuzz_cli
    import bbverify.lyapunov.scene as scene
    import bbverify.robots.system as robots_system

    monkeypatch.setattr(robots_system, "run_scenario", _no_work)
    monkeypatch.setattr(aircraft_system, "run_bsa", _no_work)
    monkeypatch.setattr(aircraft_system, "run_original", _no_work)
    monkeypatch.setattr(scene.Scene, "build", classmethod(_no_work))
    monkeypatch.setattr(fuzz_cli, "_execute", _no_work)


def _fails_in_one_line(capsys: pytest.CaptureFixture[str], argv: list[str], *needles: str) -> str:
    assert main(argv) == 2
    captured = capsys.readouterr()
    err = captured.err.strip()
    assert "Traceback" not in captured.err
    assert len(err.splitlines()) == 1, err
    for needle in needles:
        assert needle in err, err
    assert captured.out == ""
    return err


def _hide_modules(monkeypatch: pytest.MonkeyPatch, *names: str) -> None:
    real = importlib.util.find_spec

    def find_spec(name: str, *args: object, **kwargs: object) -> object:
        if name.split(".")[0] in names:
            return None
        return real(name, *args, **kwargs)  # type: ignore[arg-type]

    monkeypatch.setattr(importlib.util, "find_spec", find_spec)


def test_out_that_is_an_existing_file(capsys, tmp_path, no_simulation):
    out = tmp_path / "out"
    out.write_text("not a folder")
    _fails_in_one_line(capsys, ["run", "robots", "--out", str(out)], "--out", "not a directory")
    assert out.read_text() == "not a folder"


def test_out_on_an_unwritable_path(capsys, no_simulation):
    if not Path("/proc/self").is_dir():
        pytest.skip("needs Linux /proc, where nothing can be created even as root")
    out = Path("/proc/bbverify-newcomer/out")
    _fails_in_one_line(capsys, ["run", "robots", "--out", str(out)], "not a writable directory")


def test_out_under_a_file(capsys, tmp_path, no_simulation):
    blocker = tmp_path / "file"
    blocker.write_text("")
    _fails_in_one_line(capsys, ["run", "aircraft", "--out", str(blocker / "out")],
                       "not a writable directory")


def test_agents_absurdly_many_gives_the_allowed_range(capsys, tmp_path, no_simulation):
    err = _fails_in_one_line(capsys, ["run", "robots", "--agents", "100000", "--out",
                                      str(tmp_path / "out")], "--agents", "2..50", "100000")
    assert "MemoryError" not in err
    assert not (tmp_path / "out").exists() or not any((tmp_path / "out").iterdir())


def test_agents_too_few(capsys, no_simulation):
    _fails_in_one_line(capsys, ["run", "robots", "--agents", "1"], "--agents")


def test_matplotlib_missing_is_one_install_line_before_simulating(capsys, tmp_path, monkeypatch,
                                                                 no_simulation):
    _hide_modules(monkeypatch, "matplotlib")
    _fails_in_one_line(capsys, ["run", "robots", "--agents", "7", "--out", str(tmp_path / "o")],
                       "matplotlib", "pip install 'bbverify[plot]'")


def test_cvxpy_missing_for_compare_simplex(capsys, tmp_path, monkeypatch, no_simulation):
    _hide_modules(monkeypatch, "cvxpy")
    _fails_in_one_line(capsys, ["compare", "simplex", "--out", str(tmp_path / "o")],
                       "cvxpy", "pip install 'bbverify[mpc]'")
    assert not list((tmp_path / "o").glob("*"))


def test_aircraft_absurd_fleet(capsys, no_simulation):
    _fails_in_one_line(capsys, ["run", "aircraft", "--aircraft", "100000"], "--aircraft", "1..100")


def test_aircraft_negative_safety_distance(capsys, no_simulation):
    _fails_in_one_line(capsys, ["run", "aircraft", "--safety", "-5"], "--safety")


def test_aircraft_missing_networks_folder(capsys, tmp_path, no_simulation):
    _fails_in_one_line(capsys, ["run", "aircraft", "--networks", str(tmp_path / "none")],
                       "--networks", "not a directory")


def test_fuzz_table_with_an_unknown_suffix(capsys, tmp_path, no_simulation):
    _fails_in_one_line(capsys, ["fuzz", "demo", "--table", str(tmp_path / "t.txt"),
                                "--out", str(tmp_path / "o")], "--table", ".csv")


def test_fuzz_nonpositive_deadline(capsys, tmp_path, no_simulation):
    _fails_in_one_line(capsys, ["fuzz", "demo", "--deadline", "0", "--out", str(tmp_path)],
                       "--deadline")


def test_campaign_out_that_is_a_file(capsys, tmp_path, no_simulation):
    out = tmp_path / "f"
    out.write_text("")
    _fails_in_one_line(capsys, ["campaign", "--targets", "demo", "--out", str(out)], "--out")


def test_compare_simplex_zero_seeds(capsys, no_simulation):
    _fails_in_one_line(capsys, ["compare", "simplex", "--seeds", "0"], "--seeds")


def test_acasxu_report_zero_queries(capsys, tmp_path):
    _fails_in_one_line(capsys, ["acasxu", "report", "--queries", "0", "--out", str(tmp_path)],
                       "--queries")


def test_acasxu_build_out_that_is_a_file(capsys, tmp_path):
    out = tmp_path / "f"
    out.write_text("")
    _fails_in_one_line(capsys, ["acasxu", "build", "--out", str(out)], "--out")


def test_demo_out_with_an_unknown_suffix(capsys, tmp_path):
    _fails_in_one_line(capsys, ["demo", "--out", str(tmp_path / "trace.txt")], "--out", ".npz")
    assert not (tmp_path / "trace.txt").exists()


def test_demo_negative_steps(capsys):
    _fails_in_one_line(capsys, ["demo", "--steps", "-1"], "--steps")


def test_f16_check_bad_dt(capsys, tmp_path):
    _fails_in_one_line(capsys, ["f16-check", "--dt", "0.07", "--shared", str(tmp_path)], "--dt")


def test_broken_pipe_exits_quietly():
    """A reader that stops reading (``bbverify ... | head``) gets no traceback."""
    proc = subprocess.Popen(
        [sys.executable, "-m", "bbverify", "demo", "--steps", "5"], cwd=ROOT,
        stdout=subprocess.PIPE, stderr=subprocess.PIPE,
    )
    assert proc.stdout is not None
    assert proc.stderr is not None
    proc.stdout.close()  # the reader is gone before the command prints anything
    err = proc.stderr.read().decode()
    status = proc.wait(timeout=120)
    assert "Traceback" not in err, err
    assert "BrokenPipeError" not in err, err
    assert err.strip() == ""
    assert status in (0, 141)
