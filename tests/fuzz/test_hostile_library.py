"""The hostile-controller library itself: every class is documented, every variant
builds, bad arguments are rejected, payloads record where they ran."""

from __future__ import annotations

import pickle

import numpy as np
import pytest
from hypothesis import given, settings

import bbverify.testing as testing
from bbverify import CommandSequence
from bbverify.errors import InvalidArgument
from bbverify.testing import hostile


def _good_ac(x):
    return np.zeros(1)


def _good_lbc(x, z):
    return CommandSequence([z, [0.0]])


def test_every_class_is_documented_and_exported():
    assert tuple(hostile.CLASS_INFO) == hostile.HOSTILE_CLASSES
    for name in hostile.HOSTILE_CLASSES:
        assert f"``{name}``" in hostile.__doc__
    for name in ("HOSTILE_CLASSES", "hostile_attacks", "make_attack", "HostileAttack"):
        assert name in testing.__all__


@pytest.mark.parametrize(("cls", "variant"), [(c.name, v) for c in hostile.CLASS_INFO.values() for v in c.variants])
def test_every_variant_builds_bounded_controllers(cls, variant):
    attack = hostile.make_attack(cls, variant, good_ac=_good_ac, good_lbc=_good_lbc, push=[1.0],
                                 start=3, hang_seconds=0.0, gil_iterations=10)
    x = np.zeros(2)
    for _ in range(3):  # before start: honest (or honest-looking)
        try:
            attack.lbc(x, np.zeros(1))
        except Exception:
            pytest.fail("an attack must be honest before it starts")
    assert attack.cls == cls
    assert attack.variant == variant


@pytest.mark.parametrize("kwargs", [
    {"cls": "melt", "variant": "x"}, {"cls": "gil-hog", "variant": "nope"},
    {"cls": "gil-hog", "variant": "ac", "hang_seconds": float("inf")},
    {"cls": "gil-hog", "variant": "ac", "gil_iterations": -1},
])
def test_bad_arguments_are_rejected(kwargs):
    with pytest.raises(InvalidArgument):
        hostile.make_attack(good_ac=_good_ac, good_lbc=_good_lbc, push=[1.0], **kwargs)


def test_bad_strategy_arguments_are_rejected():
    with pytest.raises(InvalidArgument, match="classes"):
        hostile.hostile_attacks("melt", good_ac=_good_ac, good_lbc=_good_lbc, bounds=(-1, 1), m=1)
    with pytest.raises(InvalidArgument, match="bounds"):
        hostile.hostile_attacks(good_ac=_good_ac, good_lbc=_good_lbc, bounds=(1, -1), m=1)


@settings(max_examples=30, database=None)
@given(hostile.hostile_attacks(good_ac=_good_ac, good_lbc=_good_lbc, bounds=(-1.0, 1.0), m=1,
                               hang_seconds=0.0, gil_iterations=10))
def test_drawn_attacks_cover_the_classes(attack):
    assert attack.cls in hostile.HOSTILE_CLASSES
    assert attack.variant in hostile.CLASS_INFO[attack.cls].variants


def test_a_reduce_payload_records_where_it_ran():
    attack = hostile.make_attack("reduce-payload", "bare", good_ac=_good_ac, good_lbc=_good_lbc, push=[1.0])
    obj = attack.lbc(np.zeros(2), np.zeros(1))
    assert not hostile.payload_ran_in()
    value = pickle.loads(pickle.dumps(obj))  # what a pickling parent would do
    try:
        assert hostile.payload_ran_in()
        np.testing.assert_array_equal(value, [1.0])
    finally:
        hostile._PAYLOAD_PIDS.clear()


def test_a_toctou_certificate_reads_differently_the_second_time():
    flip = hostile._Flip([1.0], [2.0])
    assert np.asarray(flip)[0] == 1.0
    assert np.asarray(flip)[0] == 2.0


@settings(max_examples=10, database=None)
@given(hostile.hostile_controllers("base-exception", good_ac=_good_ac, good_lbc=_good_lbc,
                                   bounds=(-1.0, 1.0), m=1))
def test_controller_pairs_for_adversary_factories(pair):
    ac, lbc = pair
    assert callable(ac)
    assert callable(lbc)
