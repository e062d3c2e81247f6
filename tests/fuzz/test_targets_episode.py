"""Targets, episodes, fault injection, stored-sequence checks and counterexample files."""

from __future__ import annotations

import json

import numpy as np
import pytest

from bbverify import (
    CommandSequence,
    InvalidArgument,
    Verdict,
    kernel,
)
from bbverify.decision import DecisionModule
from bbverify.fuzz import (
    CHECK_FAULTS,
    EpisodeConfig,
    FuzzTarget,
    TruncatedRolloutChecker,
    demo_target,
    load_counterexample,
    load_target,
    register_target,
    replay,
    run_episode,
    save_counterexample,
)
from bbverify.fuzz.episode import decode_value, encode_value
from bbverify.testing import CheckerFault

FAST = EpisodeConfig(steps=30, ac_deadline=None, lbc_deadline=None, check_deadline=0.05)


@pytest.fixture(scope="module")
def demo():
    target = demo_target()
    return target, target.make_system(0, {})


# --- targets ------------------------------------------------------------------------


def test_builtin_and_module_targets_resolve(demo):
    assert load_target("demo").name == "demo"
    assert load_target("bbverify.fuzz.targets:demo_target").name == "demo"
    target, _ = demo
    assert load_target(target) is target
    assert set(target.dm_variants) == {"sound", "truncated"}


@pytest.mark.parametrize(
    ("spec", "match"),
    [
        ("nope", "unknown built-in target 'nope'"),
        ("no_such_module_xyz:t", "cannot import module"),
        ("bbverify.fuzz.targets:missing", "has no attribute 'missing'"),
        ("bbverify.fuzz.targets:BUILTIN_TARGETS", "expected a FuzzTarget"),
        ("", "expected a name"),
    ],
)
def test_bad_target_names_say_what_is_wrong(spec, match):
    with pytest.raises(InvalidArgument, match=match):
        load_target(spec)


def test_robots_entry_is_registered():
    from bbverify.fuzz import BUILTIN_TARGETS

    assert "robots" in BUILTIN_TARGETS
    pytest.importorskip("bbverify.robots")
    assert load_target("robots").name == "robots"


def test_register_target_adds_a_name(demo, monkeypatch):
    from bbverify.fuzz import targets as module

    monkeypatch.setitem(module.BUILTIN_TARGETS, "cart2", demo_target)
    assert load_target("cart2").name == "demo"
    with pytest.raises(InvalidArgument, match="without ':'"):
        register_target("a:b", demo_target)


def test_fuzz_target_validates_its_fields(demo):
    target, _ = demo
    with pytest.raises(InvalidArgument, match="low <= high"):
        FuzzTarget("t", target.make_system, np.array([1.0]), np.array([0.0]))
    with pytest.raises(InvalidArgument, match="give both or neither"):
        FuzzTarget("t", target.make_system, np.zeros(1), np.ones(1), disturbance_low=np.zeros(1))
    with pytest.raises(InvalidArgument, match="steps"):
        FuzzTarget("t", target.make_system, np.zeros(1), np.ones(1), steps=0)
    with pytest.raises(InvalidArgument, match="no decision-module variant 'x'"):
        target.build_dm(target.make_system(0, {}), "x", None)
    with pytest.raises(TypeError):
        target.dm_variants["new"] = None  # read-only table


def test_demo_params_are_checked(demo):
    target, _ = demo
    assert target.make_system(0, {"start": 5.0}).x0[0] == 5.0
    with pytest.raises(InvalidArgument, match="unknown"):
        target.make_system(0, {"mass": 1.0})
    with pytest.raises(InvalidArgument, match="between the walls"):
        target.make_system(0, {"start": 11.0})


def test_truncated_checker_really_is_unsound_and_the_kernel_catches_it(demo):
    _, system = demo
    x = np.array([8.0, 2.0])  # fast, close to the far wall
    proposal = CommandSequence([[1.0]])  # keep accelerating forever
    lie = TruncatedRolloutChecker(system.plant, system.spec, k=2).check(x, proposal)
    assert lie.verdict is Verdict.SAFE
    assert system.checker.check(x, proposal).verdict is not Verdict.SAFE
    rechecked = kernel.check_proposal(lie.certificate, system.checker.problem, x, proposal.commands)
    assert rechecked.verdict is not Verdict.SAFE


# --- episodes -----------------------------------------------------------------------


def test_nominal_episode_is_clean_and_not_vacuous(demo):
    target, system = demo
    result = run_episode(target, system, system.nominal_ac, system.nominal_lbc, config=FAST)
    assert result.steps == 30
    assert result.violation is None
    assert result.losses == []
    assert result.accepted > 0
    assert sum(result.rejections.values()) > 0
    assert len(result.log) == 30
    assert len(result.step_times) == 30


def test_controller_faults_are_counted_by_kind(demo):
    target, system = demo
    calls = {"n": 0}

    def ac(x):
        calls["n"] += 1
        k = calls["n"] % 4
        if k == 0:
            raise RuntimeError("boom")
        if k == 1:
            return np.array([np.nan])
        return np.array([0.5])

    def lbc(x, z):
        return [[-z[0]], [0.0]] if calls["n"] % 4 == 2 else [z, [-0.5]]

    result = run_episode(target, system, ac, lbc, config=FAST)
    assert result.violation is None
    assert result.losses == []
    assert result.faults["ac-raise"] > 0
    assert result.faults["ac-invalid"] > 0
    assert result.faults["lbc-wrong-first"] > 0


@pytest.mark.parametrize(("clock", "hang"), [
    ("wall", "sleep"), ("wall", "hold"),
    ("cpu", "hold"),  # the CPU clock counts the CPU a call used
    ("cpu", "sleep-past-backstop"),  # a call that sleeps is caught by the wall backstop
])
def test_hangs_past_the_deadline_are_faults(demo, clock, hang):
    import time

    from bbverify.isolation import CPU_WALL_BACKSTOP
    from bbverify.testing.strategies import hold

    target, system = demo
    deadline = 0.01

    def ac(x):
        if hang == "hold":
            hold(5 * deadline)
        elif hang == "sleep":
            time.sleep(5 * deadline)
        else:
            time.sleep(2 * CPU_WALL_BACKSTOP * deadline)
        return np.zeros(1)

    cfg = EpisodeConfig(steps=3, ac_deadline=deadline, lbc_deadline=deadline, check_deadline=0.05,
                        deadline_clock=clock)
    result = run_episode(target, system, ac, system.nominal_lbc, config=cfg)
    assert result.faults["ac-hang"] == 3
    assert all(entry["ac"] == {"hang": True} for entry in result.log)


def test_on_the_cpu_clock_a_short_sleep_is_not_a_hang(demo):
    """The CPU clock measures work, not waiting: a call that sleeps longer than its
    deadline but less than the wall backstop, using next to no CPU, is on time."""
    import time

    target, system = demo

    def ac(x):
        time.sleep(0.03)
        return np.zeros(1)

    cfg = EpisodeConfig(steps=2, ac_deadline=0.01, lbc_deadline=0.01, check_deadline=0.05,
                        deadline_clock="cpu")
    result = run_episode(target, system, ac, system.nominal_lbc, config=cfg)
    assert result.faults.get("ac-hang", 0) == 0


CHECK_FAULT_CASES = [
    ("hang", lambda s: CheckerFault(s.checker, "hang", seconds=0.08), "check-timeout", "check-timeout"),
    ("raise", lambda s: CheckerFault(s.checker, "raise"), "check-error", "check-error"),
    ("garbage", lambda s: CheckerFault(s.checker, "garbage", value=Verdict.SAFE), "check-garbage", "check-garbage"),
    ("other", lambda s: CheckerFault(s.checker, "other_sequence", other=s.initial), "check-forged", "kernel-rejected"),
    ("forge", lambda s: CheckerFault(s.checker, "forge", other=s.initial), "check-forged", None),
    ("truncated", lambda s: "truncated", "check-forged", "kernel-rejected"),
]


@pytest.mark.parametrize(("name", "make", "kind", "rejection"), CHECK_FAULT_CASES,
                         ids=[c[0] for c in CHECK_FAULT_CASES])
def test_injected_check_faults_never_cost_safety(demo, name, make, kind, rejection):
    target, system = demo
    # The aggressive AC with the braking LBC: proposals an honest check would accept.
    result = run_episode(target, system, system.nominal_ac, system.nominal_lbc,
                         config=FAST, check_faults=[make(system)] * 30)
    assert result.violation is None
    assert result.losses == []
    assert result.faults[kind] == 30
    if rejection is not None:
        assert result.rejections[rejection] > 0
    if name in ("hang", "raise", "garbage", "other"):
        assert result.accepted == 0
    assert set(CHECK_FAULTS) >= {kind}


def test_unknown_check_faults_are_refused(demo):
    target, system = demo
    with pytest.raises(InvalidArgument, match="check_faults"):
        run_episode(target, system, system.nominal_ac, system.nominal_lbc, config=FAST,
                    check_faults=[object()])
    with pytest.raises(InvalidArgument, match="plan"):
        run_episode(target, system, system.nominal_ac, system.nominal_lbc, config=FAST,
                    check_faults=[{"fault": "melt"}])


def test_a_dm_that_drops_its_stored_sequence_is_caught(demo):
    target, system = demo

    class ForgetfulDM(DecisionModule):
        def step(self):
            u = super().step()
            self._stored = CommandSequence([[1.0]])  # loses the safe sequence
            return u

    broken = FuzzTarget(
        "forgetful", target.make_system, target.command_low, target.command_high,
        dm_variants={"sound": lambda s, d: ForgetfulDM(s.checker, s.initial, d)},
    )
    result = run_episode(broken, system, system.nominal_ac, system.nominal_lbc, config=FAST)
    assert any("without an accepted decision" in loss for loss in result.losses)
    assert any("not certified permanently safe" in loss for loss in result.losses)


def test_unsound_variant_violates_with_an_extreme_controller_and_replays(demo, tmp_path):
    target, system = demo
    ac = lambda x: np.array([1.0])  # noqa: E731
    lbc = lambda x, z: [z]  # noqa: E731
    result = run_episode(target, system, ac, lbc, dm="truncated", config=FAST)
    assert result.violation is not None
    sound = run_episode(target, system, ac, lbc, dm="sound", config=FAST)
    assert sound.violation is None
    assert sound.losses == []
    path = save_counterexample(tmp_path / "cx.json", target="demo", params={}, dm="truncated",
                               seed=0, config=FAST, result=result)
    again = replay(path)
    assert again.violation == result.violation
    assert again.steps == result.steps


def test_replay_reproduces_faults_hangs_and_garbage(demo, tmp_path):
    # The deadlines are generous (honest calls take microseconds; a loaded machine may
    # stall one for tens of milliseconds) and the hang is far past them, so which
    # steps time out does not depend on the machine's speed.
    target, system = demo
    seq = iter(["raise", "hang", "garbage", "ok", "nan"] * 10)

    def ac(x):
        kind = next(seq)
        if kind == "raise":
            raise ValueError("x")
        if kind == "hang":
            import time
            time.sleep(0.6)
        if kind == "garbage":
            return object()
        if kind == "nan":
            return [float("nan")]
        return np.array([1.0])

    cfg = EpisodeConfig(steps=10, ac_deadline=0.25, lbc_deadline=0.25, check_deadline=1.0)
    result = run_episode(target, system, ac, lambda x, z: [z], dm="truncated", config=cfg,
                         check_faults=[CheckerFault(system.checker, "raise"), ""] * 5)
    path = save_counterexample(tmp_path / "f.json", target="demo", params={}, dm="truncated",
                               seed=0, config=cfg, result=result)
    again = replay(path)
    assert again.faults == result.faults
    assert again.rejections == result.rejections
    assert again.accepted == result.accepted


def test_counterexample_file_errors(tmp_path, demo):
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"format": "other"}))
    with pytest.raises(InvalidArgument, match="not a bbverify fuzz counterexample"):
        load_counterexample(bad)
    with pytest.raises(InvalidArgument, match="cannot read"):
        load_counterexample(tmp_path / "missing.json")
    target, system = demo
    result = run_episode(target, system, system.nominal_ac, system.nominal_lbc,
                         config=FAST, record=False)
    with pytest.raises(InvalidArgument, match="no recorded log"):
        save_counterexample(tmp_path / "x.json", target="demo", params={}, dm="sound",
                            seed=0, config=FAST, result=result)


@pytest.mark.parametrize(
    "value",
    [np.array([1.5, -2.0]), [[np.nan], [np.inf]], CommandSequence([[1.0], [2.0]]), 3.0],
)
def test_encoding_round_trips_exactly(value):
    raw = value.commands if isinstance(value, CommandSequence) else value
    back = decode_value(json.loads(json.dumps(encode_value(value))))
    np.testing.assert_array_equal(back, np.asarray(raw, dtype=float))


def test_unreadable_answers_stay_unreadable():
    back = decode_value(encode_value(object()))
    with pytest.raises(TypeError):
        np.asarray(back, dtype=float)


def test_episode_config_validates():
    with pytest.raises(InvalidArgument, match="steps"):
        EpisodeConfig(steps=0)
    with pytest.raises(InvalidArgument, match="ac_deadline"):
        EpisodeConfig(ac_deadline=float("nan"))


def test_a_module_exposing_its_system_is_a_target():
    target = load_target("user_system")
    assert target.name == "user_system"
    assert target.steps == 15
    system = target.make_system(0, {})
    result = run_episode(target, system, system.nominal_ac, system.nominal_lbc, config=FAST)
    assert result.violation is None
    assert result.accepted > 0
    assert sum(result.rejections.values()) > 0
    with pytest.raises(InvalidArgument, match="lacks"):
        load_target("fuzz_helpers")
    with pytest.raises(InvalidArgument, match="takes no parameters"):
        target.make_system(0, {"x": 1})
