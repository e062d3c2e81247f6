"""The aircraft case study as a fuzz target: the sound DM holds under every adversary."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("bbverify.testing")

from bbverify import InvalidArgument, Verdict
from bbverify.fuzz import CampaignTask, load_target, run_task


def test_aircraft_target_builds_a_certified_fleet():
    target = load_target("aircraft")
    system = target.make_system(0, {})
    assert set(target.dm_variants) == {"sound", "paper"}
    assert system.plant.command_dim == 3
    assert system.checker.check(system.x0, system.initial).verdict is Verdict.SAFE
    assert len(system.extra["command_choices"]) == 8
    assert np.all(system.nominal_ac(system.x0) == 5.0)
    with pytest.raises(InvalidArgument, match="unknown"):
        target.make_system(0, {"aircraft": 3})


NO_DEADLINES = {"ac_deadline": None, "lbc_deadline": None, "check_deadline": None}


def test_sound_aircraft_campaign_smoke(tmp_path):
    # Without deadlines nothing depends on the machine's speed: every fault that needs
    # no clock (exceptions, garbage, forged certificates, disturbances) is drawn, and
    # the counts are a function of the seed alone, so "accepted > 0" is a real check
    # that the sound DM still lets honest proposals through.
    row = run_task(CampaignTask("aircraft", examples=4, faults=("all",), seed=0,
                                out_dir=str(tmp_path), **NO_DEADLINES)).row
    assert row["steps"] == 4 * 12
    assert row["violations"] == 0
    assert row["stored_losses"] == 0
    assert row["accepted"] > 0


def test_sound_aircraft_campaign_with_deadlines_stays_safe(tmp_path):
    # With wall-clock deadlines (hangs, check timeouts) what is accepted depends on how
    # busy the machine is; safety does not: assert only the invariants.
    row = run_task(CampaignTask("aircraft", examples=2, faults=("all",), seed=0, out_dir=str(tmp_path))).row
    assert row["steps"] == 2 * 12
    assert row["violations"] == 0
    assert row["stored_losses"] == 0
