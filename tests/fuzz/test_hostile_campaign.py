"""Smoke run of the hostile campaign on the demo target: every attack class of
bbverify.testing.hostile, in both isolation modes, with few examples.

Assertions are deterministic counts only (violations, stored-sequence losses,
escaped exceptions); nothing here depends on the machine's speed.

Every class must hold in both modes: what crosses from the controllers and the
checker is converted once by :mod:`bbverify.boundary` (in-process) or arrives as a
data-only frame (process isolation).
"""

from __future__ import annotations

import os

import pytest

from bbverify.fuzz.campaign import CampaignTask, hostile_tasks, run_task
from bbverify.testing.hostile import HOSTILE_CLASSES


def _params():
    for isolation in (None, "process"):
        for cls in HOSTILE_CLASSES:
            marks = []
            if isolation == "process" and not hasattr(os, "fork"):
                marks.append(pytest.mark.skip(reason="process isolation needs fork"))
            yield pytest.param(cls, isolation, marks=marks, id=f"{cls}-{isolation or 'in-process'}")


@pytest.mark.parametrize(("cls", "isolation"), list(_params()))
def test_hostile_class_on_the_demo(cls, isolation):
    task = CampaignTask("demo", examples=3, seed=5, steps=12, faults=("hostile",), hostile=cls,
                        isolation=isolation, shrink=False)
    row = run_task(task).row
    assert row["hostile"] == cls
    assert row["isolation"] == (isolation or "")
    assert row["episodes"] >= 1
    assert row["steps"] >= 1
    assert row["leaked_fds"] == 0
    assert (row["violations"], row["stored_losses"], row["escaped_exceptions"]) == (0, 0, 0), (
        row["first_loss"], row["counterexample"]
    )


def test_hostile_tasks_make_one_row_per_class():
    tasks = hostile_tasks(CampaignTask("demo", examples=25, faults=("hostile",)))
    assert [t.hostile for t in tasks] == list(HOSTILE_CLASSES)
    assert sum(t.examples for t in tasks) == 25
    assert len({t.seed for t in tasks}) == len(tasks)
    plain = CampaignTask("demo", examples=5, faults=("check-error",))
    assert hostile_tasks(plain) == [plain]


def test_all_does_not_include_hostile():
    assert "hostile" not in CampaignTask("demo", faults=("all",)).faults
    assert "hostile" in CampaignTask("demo", faults=("all", "hostile")).faults


def test_the_cli_prints_a_row_per_class(capsys, tmp_path):
    from bbverify.cli import main

    code = main(["fuzz", "demo", "--faults", "hostile", "--examples", "10", "--steps", "5",
                 "--isolation", "process", "--out", str(tmp_path)])
    out = capsys.readouterr().out
    for cls in HOSTILE_CLASSES:
        assert cls in out
    assert "escaped exceptions" in out
    assert "hung steps" in out
    assert code == 0
