"""The leaner fleet-advisory path (issue 16) against the code it replaced, bit for bit.

``fleet_advisories`` and ``AcasXuFleet.advise`` now group the rows by network with one
stable sort, take the arg-min of the float32 outputs, pick the nearest alerting
intruder from the list of pairs in range instead of N x N matrices, and (in the LBC)
skip re-validating their own previous advisories. The reference below is the
replaced implementation, copied verbatim (dense N x N ``dist2``, one ``p == k`` mask
per network, float64 score array). Every advisory, command and closest intruder must
be equal, on random encounters (hypothesis, with exact range and distance ties) and
along a short Black-Box Simplex run, whose decisions must be equal too.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from bbverify.aircraft import f16
from bbverify.aircraft.acasxu.advisory import (
    COC,
    RANGE_CUTOFF_FT,
    FleetAdvice,
    NetworkSet,
    _encounter_inputs,
    fleet_advisories,
    load_networks,
    pairs_in_range,
)
from bbverify.aircraft.controllers import AcasXuFleet, closer_than
from bbverify.aircraft.geometry import pairwise_distances


def reference_scores(ns: NetworkSet, raw: np.ndarray, p: np.ndarray) -> np.ndarray:
    """The replaced ``NetworkSet._scores`` (float32, numpy backend), verbatim."""
    out = np.empty((raw.shape[0], 5), dtype=np.float64)
    if raw.shape[0] == 0:
        return out
    if ns._same_norm:
        net0 = ns.networks[0]
        scaled_all = (raw - net0.input_mean) / net0.input_range
    for k in np.unique(p):
        net = ns.networks[int(k)]
        rows = np.flatnonzero(p == k)
        scaled = scaled_all[rows] if ns._same_norm else (raw[rows] - net.input_mean) / net.input_range
        out[rows] = net._forward32(scaled.astype(np.float32))
    return out


def reference_fleet(pn, pe, psi, vt, prev, ns, index_by="pair", prev_own=None, prune=None) -> FleetAdvice:
    """The replaced ``fleet_advisories`` body (after validation), verbatim."""
    pn_a, pe_a, psi_a, vt_a = (np.asarray(a, dtype=np.float64) for a in (pn, pe, psi, vt))
    n = pn_a.shape[0]
    net_idx = prev if index_by == "pair" else np.broadcast_to(np.asarray(prev_own)[:, None], (n, n))
    ii, jj = pairs_in_range(pn_a, pe_a, RANGE_CUTOFF_FT, prune=prune)
    raw = _encounter_inputs(pn_a[ii], pe_a[ii], psi_a[ii], vt_a[ii], pn_a[jj], pe_a[jj], psi_a[jj], vt_a[jj])
    near = raw[:, 0] <= RANGE_CUTOFF_FT
    pair_adv = np.zeros((n, n), dtype=np.int64)
    if near.any():
        q_raw = raw[near]
        q_prev = net_idx[ii[near], jj[near]]
        s = reference_scores(ns, q_raw, q_prev)
        pair_adv[ii[near], jj[near]] = np.argmin(s, axis=1)
    dist2 = np.full((n, n), np.inf)
    dn = pn_a[jj] - pn_a[ii]
    de = pe_a[jj] - pe_a[ii]
    dist2[ii, jj] = de * de + dn * dn
    dist2[pair_adv == COC] = np.inf
    closest = np.argmin(dist2, axis=1)
    has = np.isfinite(dist2[np.arange(n), closest])
    closest = np.where(has, closest, -1)
    command = np.where(has, pair_adv[np.arange(n), np.maximum(closest, 0)], COC)
    return FleetAdvice(command=command, pair_advisory=pair_adv, closest=closest)


@pytest.fixture(scope="module", params=["shipped", "real"])
def networks(request) -> NetworkSet:
    if request.param == "shipped":
        return load_networks(None)
    from tests.conftest import shared_path

    shared = shared_path()
    if shared is None or not (shared / "acasxu").is_dir():
        pytest.skip("the real ACAS Xu networks (../shared/acasxu) are not on this machine")
    return load_networks(Path(shared) / "acasxu")


@st.composite
def encounters(draw, max_n: int = 24):
    """Fleets in and around range, with exact ties: copies of one relative geometry
    (same rho, same squared range to the last bit) and pairs at the cut-off."""
    n = draw(st.integers(1, max_n))
    span = draw(st.sampled_from([3e3, 2e4, 6e4, 2e5]))
    coord = st.floats(-span, span, allow_nan=False, allow_infinity=False)
    pn = np.array(draw(st.lists(coord, min_size=n, max_size=n)))
    pe = np.array(draw(st.lists(coord, min_size=n, max_size=n)))
    if n >= 3 and draw(st.booleans()):
        # Two intruders at exactly the same squared range of aircraft 0 (mirror image).
        pn[2], pe[2] = pn[0] - (pn[1] - pn[0]), pe[0] - (pe[1] - pe[0])
    if n >= 2 and draw(st.booleans()):
        angle = draw(st.floats(0, 2 * math.pi))
        r = RANGE_CUTOFF_FT * (1 + draw(st.sampled_from([-1e-12, 0.0, 1e-12])))
        pn[1], pe[1] = pn[0] + r * math.cos(angle), pe[0] + r * math.sin(angle)
    psi = np.array(draw(st.lists(st.floats(-10, 10), min_size=n, max_size=n)))
    vt = np.array(draw(st.lists(st.floats(100, 1200), min_size=n, max_size=n)))
    prev = np.array(draw(st.lists(st.integers(0, 4), min_size=n * n, max_size=n * n))).reshape(n, n)
    if draw(st.booleans()):
        prev[:] = draw(st.integers(0, 4))  # one network only: the whole batch in one group
    return pn, pe, psi, vt, prev


def _assert_same(a: FleetAdvice, b: FleetAdvice) -> None:
    np.testing.assert_array_equal(a.pair_advisory, b.pair_advisory)
    np.testing.assert_array_equal(a.command, b.command)
    np.testing.assert_array_equal(a.closest, b.closest)


@settings(max_examples=80, deadline=None)
@given(fleet=encounters(), index_by=st.sampled_from(["pair", "ownship"]), prune=st.sampled_from([None, True, False]))
def test_fleet_advisories_equal_the_replaced_code(networks, fleet, index_by, prune) -> None:
    pn, pe, psi, vt, prev = fleet
    prev_own = prev[:, -1].copy()
    new = fleet_advisories(pn, pe, psi, vt, prev, networks, index_by=index_by, prev_own=prev_own,
                           check_ranges=False, prune=prune)
    _assert_same(new, reference_fleet(pn, pe, psi, vt, prev, networks, index_by, prev_own, prune))


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), m=st.integers(0, 300))
def test_scores_and_argmin_equal_the_replaced_grouping(networks, seed, m) -> None:
    rng = np.random.default_rng(seed)
    raw = np.column_stack([rng.uniform(0, RANGE_CUTOFF_FT, m), rng.uniform(-math.pi, math.pi, (m, 2)),
                           rng.uniform(100, 1200, m), rng.uniform(0, 1200, m)])
    p = rng.integers(0, rng.integers(1, 6), m)
    ref = reference_scores(networks, raw, p)
    np.testing.assert_array_equal(networks.scores(raw, p), ref)
    np.testing.assert_array_equal(networks._argmin(raw, p, "float32", "numpy"), np.argmin(ref, axis=1))


def test_fleet_memory_equals_the_replaced_code_along_a_closed_loop(networks) -> None:
    """AcasXuFleet (no re-validation, read-only memory) flying the 15-aircraft circle
    in closed loop against the replaced code fed the same states: same advisories at
    every decision, so the same memory and the same flight."""
    from bbverify.aircraft.scenarios import CircleScenario

    sc = CircleScenario(15, 90000.0)
    model = sc.model()
    x = sc.initial_state()
    fleet = AcasXuFleet(networks, 15)
    prev = np.zeros((15, 15), dtype=np.int64)
    alerts = 0
    for _ in range(25):
        got = fleet.advise(x)
        ref = reference_fleet(x[:, f16.PN], x[:, f16.PE], x[:, f16.PSI], x[:, f16.VT], prev, networks)
        np.testing.assert_array_equal(got, ref.command)
        np.testing.assert_array_equal(fleet.prev_pair, ref.pair_advisory)
        prev = np.array(ref.pair_advisory)
        alerts += int(np.count_nonzero(got))
        x = np.asarray(model.simulate(x, np.where(got == COC, 6.0, got).astype(float)[None]).states[-1])
    assert alerts > 0  # the run exercised the networks' advisories, not only COC
    assert fleet.queries > 0


def test_fleet_rejects_an_unknown_index_choice(networks) -> None:
    with pytest.raises(ValueError, match="index_by must be"):
        AcasXuFleet(networks, 3, index_by="intruder")  # type: ignore[arg-type]


@settings(max_examples=80, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(1, 40), k=st.integers(1, 8),
       bound=st.sampled_from([500.0, 1500.0, 6000.0]), spread=st.sampled_from([2e3, 2e4, 2e5]))
def test_closer_than_equals_the_brute_force(seed, n, k, bound, spread) -> None:
    """The small-fleet pruning (one distance per pair at the first sample) and the
    tree give the brute-force answer, including pairs placed exactly at the bound."""
    rng = np.random.default_rng(seed)
    start = rng.uniform(-spread, spread, (n, 2))
    if n >= 2:
        a = rng.uniform(0, 2 * math.pi)
        start[1] = start[0] + bound * np.array([math.cos(a), math.sin(a)])
    steps = np.cumsum(rng.normal(0, 300, (k, n, 2)), axis=0)
    pos = np.concatenate([start[None], start[None] + steps])
    brute = bool(pairwise_distances(pos).min() < bound) if n >= 2 else False
    for prune in (None, True, False):
        assert closer_than(pos, bound, prune=prune) is brute


def _reference_advise(self: AcasXuFleet, fleet_state: np.ndarray) -> np.ndarray:
    """The replaced ``AcasXuFleet.advise``: public fleet_advisories path, copied memory."""
    x = np.asarray(fleet_state).reshape(self.n, f16.NUM_STATES)
    advice = reference_fleet(x[:, f16.PN], x[:, f16.PE], x[:, f16.PSI], x[:, f16.VT], self.prev_pair,
                             self.networks, self.index_by, self.prev_own)
    self.calls += 1
    self.prev_pair = np.array(advice.pair_advisory)
    self.prev_own = np.array(advice.command)
    return np.array(advice.command)


def test_a_short_bsa_run_takes_the_replaced_codes_decisions(networks, monkeypatch) -> None:
    from bbverify.aircraft.scenarios import CircleScenario
    from bbverify.aircraft.system import run_bsa

    def run():
        records = []
        result = run_bsa(CircleScenario(7, 70000.0), steps=4, networks=networks,
                         progress=lambda i, r: records.append(r))
        return result, records

    new, new_records = run()
    with monkeypatch.context() as m:
        m.setattr(AcasXuFleet, "advise", _reference_advise)
        old, old_records = run()
    np.testing.assert_array_equal(new.commands, old.commands)
    np.testing.assert_array_equal(new.positions, old.positions)
    assert len(new_records) == len(old_records) == 4
    for a, b in zip(new_records, old_records):
        assert (a.proposal is None) == (b.proposal is None)
        if a.proposal is not None:
            np.testing.assert_array_equal(np.asarray(a.proposal.commands), np.asarray(b.proposal.commands))
        assert (a.decision is None) == (b.decision is None)
        if a.decision is not None:
            assert (a.decision.accepted, a.decision.reason) == (b.decision.accepted, b.decision.reason)
    assert new.lbc_stats is not None
    assert new.lbc_stats.queries > 0


def test_bad_memory_is_rejected_not_skipped(networks) -> None:
    """The unchecked core never leaves rows of an unknown network unscored."""
    fleet = AcasXuFleet(networks, 2)
    fleet.prev_pair = np.array([[0, 7], [0, 0]])
    x = np.zeros((2, f16.NUM_STATES))
    x[:, f16.VT] = 807.0
    x[1, f16.PN] = 5000.0
    with pytest.raises(ValueError, match=r"advisories 0\.\.4"):
        fleet.advise(x)
