"""Soak test: hung and crashing controllers in the worker process never cost the DM
its stored sequence (process isolation under load)."""

from __future__ import annotations

import faulthandler
import multiprocessing as mp
import os
import signal
import time

import numpy as np
import pytest

from bbverify import BlackBoxSimplex, DecisionModule, Verdict
from bbverify.fuzz import demo_target

# Behaviour of the controllers at call i, from a fixed pseudo-random schedule.
BEHAVIOURS = ("ok", "ok", "ok", "hang", "crash", "segfault", "raise", "nan")


def _schedule(n: int, seed: int) -> list[str]:
    rng = np.random.default_rng(seed)
    return [BEHAVIOURS[k] for k in rng.integers(0, len(BEHAVIOURS), n)]


def _misbehave(kind: str):
    if kind == "hang":
        time.sleep(60)  # killed long before
    elif kind == "crash":
        os._exit(3)
    elif kind == "segfault":
        faulthandler.disable()  # a real crash, without pytest's traceback dump
        os.kill(os.getpid(), signal.SIGSEGV)
    elif kind == "raise":
        raise RuntimeError("soak: controller exception")


def _run_soak(steps: int, seed: int, deadline: float = 0.25) -> dict[str, int]:
    target = demo_target()
    system = target.make_system(0, {})
    # Shared memory survives the worker's kill and restart (a forked child inherits it).
    counter = mp.get_context("fork").Value("i", 0)
    ac_plan = _schedule(steps, seed)
    lbc_plan = _schedule(steps, seed + 1)

    def ac(x):
        i = counter.value
        kind = ac_plan[i % steps]
        _misbehave(kind)
        if kind == "nan":
            return np.array([np.nan])
        return system.nominal_ac(x)

    def lbc(x, z):
        i = counter.value
        kind = lbc_plan[i % steps]
        _misbehave(kind)
        if kind == "nan":
            return [[np.nan]]
        return system.nominal_lbc(x, z)

    dm = DecisionModule(system.checker, system.initial)
    counts = {"accepted": 0, "faults": 0, "losses": 0, "violations": 0}
    x = system.x0
    with BlackBoxSimplex(system.plant, ac, lbc, dm, ac_deadline=deadline,
                         lbc_deadline=deadline, isolation="process") as bsa:
        for i in range(steps):
            counter.value = i
            before = dm.stored
            rec = bsa.step(x)
            chosen = rec.proposal if rec.decision is not None and rec.decision.accepted else before
            if dm.stored != chosen.step()[1]:
                counts["losses"] += 1
            x = rec.x_next
            if system.checker.check(x, dm.stored).verdict is not Verdict.SAFE:
                counts["losses"] += 1
            if system.spec.min_margin(x)[1] < 0:
                counts["violations"] += 1
            counts["accepted"] += int(rec.decision is not None and rec.decision.accepted)
            counts["faults"] += int(bool(rec.fault))
        counts["restarts"] = bsa._runner.restarts
    counts["hang_or_crash_calls"] = sum(
        k in ("hang", "crash", "segfault") for k in ac_plan
    ) + sum(k in ("hang", "crash", "segfault") for k in lbc_plan)
    return counts


def _assert_held(counts: dict[str, int]) -> None:
    assert counts["violations"] == 0
    assert counts["losses"] == 0
    # Not vacuous: the worker really was killed and restarted, and the AC still
    # got through between faults.
    assert counts["restarts"] >= 3
    assert counts["accepted"] >= 3
    assert counts["faults"] >= counts["restarts"]


@pytest.mark.skipif("fork" not in mp.get_all_start_methods(), reason="needs fork")
def test_soak_short_hung_and_crashing_workers_keep_the_stored_sequence():
    _assert_held(_run_soak(steps=40, seed=7))


@pytest.mark.slow
@pytest.mark.skipif("fork" not in mp.get_all_start_methods(), reason="needs fork")
@pytest.mark.parametrize("seed", [1, 2, 3])
def test_soak_long(seed):
    _assert_held(_run_soak(steps=400, seed=seed))
