"""``--isolation none|process`` on ``bbverify run robots`` and ``bbverify run aircraft``.

The flag is an argparse choice, reaches the case study's :class:`BlackBoxSimplex`,
names the output files, and (no deadlines, so the runs are deterministic) a run with
the controllers in a worker process makes the same decisions as one in-process.
"""

from __future__ import annotations

import numpy as np
import pytest

import bbverify.aircraft.system as aircraft_system
import bbverify.robots.system as robots_system
from bbverify.architecture import BlackBoxSimplex
from bbverify.cli import build_parser
from bbverify.isolation import InProcessRunner, ProcessRunner


def _args(*argv: str):
    return build_parser().parse_args(list(argv))


@pytest.mark.parametrize("case", ["robots", "aircraft"])
def test_a_bad_isolation_value_is_an_argparse_choices_error(case, capsys):
    with pytest.raises(SystemExit) as exc:
        _args("run", case, "--isolation", "thread")
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert "--isolation" in err
    assert "invalid choice: 'thread'" in err
    assert "'process'" in err


@pytest.mark.parametrize("case", ["robots", "aircraft"])
def test_isolation_defaults_to_in_process(case):
    assert _args("run", case).isolation == "none"


def test_the_robots_flag_reaches_the_black_box_simplex():
    from bbverify.robots.cli import _scenario

    for flag, expected, runner in (("none", None, InProcessRunner), ("process", "process", ProcessRunner)):
        scenario = _scenario(_args("run", "robots", "--agents", "3", "--steps", "1", "--isolation", flag))
        assert scenario.isolation == expected
        system = robots_system.make_system(scenario)
        try:
            assert system.bsa.isolation == expected
            assert type(system.bsa._runner) is runner
        finally:
            system.bsa.close()


def test_the_aircraft_flag_reaches_the_black_box_simplex(monkeypatch, capsys):
    from bbverify.cli import main

    seen: list[str | None] = []

    class Recording(BlackBoxSimplex):
        def __init__(self, *args, **kwargs):
            super().__init__(*args, **kwargs)
            seen.append(self.isolation)

    monkeypatch.setattr(aircraft_system, "BlackBoxSimplex", Recording)
    for flag, expected in (("none", None), ("process", "process")):
        code = main(["run", "aircraft", "--aircraft", "2", "--steps", "1", "--no-deadlines",
                     "--quiet", "--isolation", flag])
        assert code == 0
        assert seen[-1] == expected
        out = capsys.readouterr().out
        assert ("worker process" in out) == (expected == "process")


def test_the_aircraft_original_system_refuses_process_isolation(capsys):
    from bbverify.cli import main

    assert main(["run", "aircraft", "--original", "--isolation", "process"]) == 2
    assert "--isolation process" in capsys.readouterr().err


@pytest.mark.parametrize("case", ["robots", "aircraft"])
def test_output_names_carry_the_isolation_variant(case):
    from bbverify.aircraft.cli import output_stem as aircraft_stem
    from bbverify.robots.cli import output_stem as robots_stem

    stem = robots_stem if case == "robots" else aircraft_stem
    plain = stem(_args("run", case))
    isolated = stem(_args("run", case, "--isolation", "process"))
    assert plain != isolated
    assert isolated.endswith("process-isolation")
    assert stem(_args("run", case, "--isolation", "none")) == plain


def _same_decisions(a, b) -> None:
    assert a.steps == b.steps
    assert list(a.sources) == list(b.sources)
    assert list(a.accepted) == list(b.accepted)
    assert list(a.reasons) == list(b.reasons)
    np.testing.assert_array_equal(a.commands, b.commands)
    np.testing.assert_array_equal(a.states, b.states)


def test_three_robots_in_a_worker_process_decide_as_in_process():
    runs = {iso: robots_system.run_scenario(robots_system.paper_stress_scenario(
        n_agents=3, steps=4, isolation=iso)) for iso in (None, "process")}
    _same_decisions(runs[None].trace, runs["process"].trace)
    assert not any(runs["process"].trace.faults)
    # The controllers' clocks ran in the worker: the loop's per-call times stand in.
    assert runs["process"].ac_time.size == runs["process"].bc_time.size == 4


def test_three_aircraft_in_a_worker_process_decide_as_in_process():
    from bbverify.aircraft.scenarios import CircleScenario

    scenario = CircleScenario(3, 90000.0)
    runs = {iso: aircraft_system.run_bsa(scenario, 4, 1500.0, isolation=iso) for iso in (None, "process")}
    _same_decisions(runs[None].trace, runs["process"].trace)
    assert not any(runs["process"].trace.faults)
