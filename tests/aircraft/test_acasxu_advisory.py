"""NetworkSet batching, encounter inputs, the range cut-off and the fleet logic."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from bbverify.aircraft.acasxu import (
    ACASXU_INPUT_MAX,
    ACASXU_INPUT_MEAN,
    ACASXU_INPUT_MIN,
    ACASXU_INPUT_RANGE,
    BANK_ANGLES_DEG,
    COC,
    RANGE_CUTOFF_FT,
    TURN_RATES_DEG,
    MissingNetworkFile,
    Network,
    NetworkSet,
    encounter_inputs,
    fleet_advisories,
    load_networks,
    pair_advisories,
    save_nnet,
)
from bbverify.aircraft.acasxu.advisory import OWN_NETWORK_NAMES, wrap_angle
from bbverify.errors import DimensionMismatch, InvalidArgument


def random_set(seed: int, hidden: int = 12) -> NetworkSet:
    rng = np.random.default_rng(seed)
    nets = []
    for _ in range(5):
        ws = (rng.normal(size=(hidden, 5)), rng.normal(size=(hidden, hidden)), rng.normal(size=(5, hidden)))
        bs = (rng.normal(size=hidden), rng.normal(size=hidden), rng.normal(size=5))
        nets.append(Network(ws, bs, ACASXU_INPUT_MEAN, ACASXU_INPUT_RANGE, ACASXU_INPUT_MIN, ACASXU_INPUT_MAX))
    return NetworkSet(tuple(nets))


def constant_set(advisory_of_prev: list[int]) -> NetworkSet:
    """Networks whose lowest score is always a fixed advisory (per previous advisory)."""
    nets = []
    for a in advisory_of_prev:
        b = np.ones(5)
        b[a] = -1.0
        nets.append(Network((np.zeros((5, 5)),), (b,), ACASXU_INPUT_MEAN, ACASXU_INPUT_RANGE,
                            ACASXU_INPUT_MIN, ACASXU_INPUT_MAX))
    return NetworkSet(tuple(nets))


def raw_queries(rng: np.random.Generator, m: int) -> np.ndarray:
    raw = np.empty((m, 5))
    raw[:, 0] = rng.uniform(0, RANGE_CUTOFF_FT, m)
    raw[:, 1:3] = rng.uniform(-math.pi, math.pi, (m, 2))
    raw[:, 3] = rng.uniform(100, 1200, m)
    raw[:, 4] = rng.uniform(0, 1200, m)
    return raw


def test_constants() -> None:
    assert TURN_RATES_DEG == (0.0, 1.5, -1.5, 3.0, -3.0)
    assert BANK_ANGLES_DEG == (0.0, -34.0, 34.0, -54.0, 54.0)
    assert RANGE_CUTOFF_FT == 60760.0


# --------------------------------------------------------------- NetworkSet


def _gamma(n: int, unit_roundoff: float) -> float:
    """Higham's gamma_n = n u / (1 - n u): the relative error bound of an n-term sum."""
    return n * unit_roundoff / (1.0 - n * unit_roundoff)


def forward_error_bound(net: Network, x: np.ndarray, unit_roundoff: float) -> tuple[np.ndarray, np.ndarray]:
    """A reference forward pass and an elementwise bound on any rounded evaluation's error.

    Each layer ``y = W h + b`` evaluated in a precision with unit roundoff ``u`` and in
    any summation order (BLAS blocking, FMA, threads: whatever the CPU and library
    choose) is within ``gamma_{n+1} (|W| |h| + |b|)`` of the exact value for its
    inputs (Higham, Accuracy and Stability of Numerical Algorithms, 2nd ed., 3.1 and
    3.5; n = fan-in, +1 for the bias). Errors already in ``h`` pass through ``|W|``,
    and ReLU is 1-Lipschitz. The reference runs in float64 on the same (float32)
    weights; its own error is bounded the same way with u = 2^-53 and is added. The
    bound is evaluated in float64 and then inflated by a relative 1e-9, far above
    that evaluation's own rounding (a few 2^-53 per layer).
    """
    weights = [np.asarray(w, dtype=np.float64) for w in net.weights]
    biases = [np.asarray(b, dtype=np.float64) for b in net.biases]
    if unit_roundoff > 2.0**-53:  # the float32 path rounds its weights first
        weights = [w.astype(np.float32).astype(np.float64) for w in weights]
        biases = [b.astype(np.float32).astype(np.float64) for b in biases]
    h = np.asarray(x, dtype=np.float64)
    err = np.zeros_like(h)
    last = len(weights) - 1
    for k, (w, b) in enumerate(zip(weights, biases)):
        n = w.shape[1]
        magnitude = (np.abs(h) + err) @ np.abs(w).T + np.abs(b)
        err = err @ np.abs(w).T + (_gamma(n + 1, unit_roundoff) + _gamma(n + 1, 2.0**-53)) * magnitude
        h = h @ w.T + b
        if k < last:
            h = np.maximum(h, 0.0)
    return h, err * (1.0 + 1e-9)


@settings(max_examples=20)
@given(seed=st.integers(0, 2**32 - 1), m=st.integers(1, 40))
def test_scores_batched_equal_row_by_row(seed: int, m: int) -> None:
    # Batched and row-by-row passes may sum in different orders (BLAS picks kernels
    # by batch size and CPU), so they agree only up to the rounding bound of the
    # arithmetic, not bit for bit: each must lie within that bound of the reference.
    ns = random_set(seed % 1000)
    rng = np.random.default_rng(seed)
    raw = raw_queries(rng, m)
    prev = rng.integers(0, 5, m)
    u32 = 2.0**-24
    for precision in ("float32", "float64"):
        batched = ns.scores(raw, prev, precision=precision)
        for i in range(m):
            single = ns.networks[prev[i]]
            scaled = single.normalize(raw[i : i + 1])
            if precision == "float64":
                expect = single.evaluate(scaled)
                ref, bound = forward_error_bound(single, scaled, 2.0**-53)
                bound = 2.0 * bound  # both computed values may sit on either side of the exact one
            else:
                x32 = scaled.astype(np.float32)
                expect = single.evaluate_float32(x32)
                ref, bound = forward_error_bound(single, x32, u32)
            assert np.all(np.abs(batched[i] - ref[0]) <= bound[0]), (precision, i)
            assert np.all(np.abs(expect[0] - ref[0]) <= bound[0]), (precision, i)
    torch_scores = ns.scores(raw, prev, backend="torch")
    for i in range(m):
        single = ns.networks[prev[i]]
        x32 = single.normalize(raw[i : i + 1]).astype(np.float32)
        ref, bound = forward_error_bound(single, x32, u32)
        assert np.all(np.abs(torch_scores[i] - ref[0]) <= bound[0]), ("torch", i)


def test_forward_error_bound_is_not_vacuous() -> None:
    # The bound must be tight enough to catch a real difference: moving one output
    # bias by 1e-3 of the output scale (far above float32 rounding) breaks it.
    ns = random_set(7)
    rng = np.random.default_rng(7)
    net = ns.networks[0]
    x32 = net.normalize(raw_queries(rng, 30)).astype(np.float32)
    ref, bound = forward_error_bound(net, x32, 2.0**-24)
    assert np.all(np.abs(net.evaluate_float32(x32) - ref) <= bound)
    assert float(np.max(bound / (np.abs(ref) + 1.0))) < 1e-4
    b = [np.array(a) for a in net.biases]
    b[-1][0] += 1e-3 * max(1.0, float(np.max(np.abs(ref))))
    bent = Network(net.weights, tuple(b), ACASXU_INPUT_MEAN, ACASXU_INPUT_RANGE, ACASXU_INPUT_MIN, ACASXU_INPUT_MAX)
    assert np.any(np.abs(bent.evaluate_float32(x32) - ref) > bound)


def test_float32_semantics_normalise_in_float64_then_cast() -> None:
    ns = random_set(3)
    rng = np.random.default_rng(3)
    raw = raw_queries(rng, 50)
    prev = np.zeros(50, dtype=int)
    net = ns.networks[0]
    scaled32 = ((raw - ACASXU_INPUT_MEAN) / ACASXU_INPUT_RANGE).astype(np.float32)
    np.testing.assert_array_equal(ns.scores(raw, prev), net.evaluate_float32(scaled32).astype(np.float64))


@pytest.mark.parametrize(
    ("raw", "prev", "exc", "match"),
    [
        (np.zeros((3, 4)), np.zeros(3, int), DimensionMismatch, r"shape \(M, 5\)"),
        (np.full((2, 5), 500.0), np.zeros(3, int), DimensionMismatch, r"prev must have shape \(2,\)"),
        (np.full((2, 5), 500.0), np.array([0, 5]), InvalidArgument, "advisories 0..4"),
        (np.full((2, 5), 500.0), np.array([0.5, 1.0]), InvalidArgument, "integer advisories"),
        (np.array([[np.nan, 0, 0, 500, 500.0]]), np.zeros(1, int), InvalidArgument, "finite"),
        (np.array([[100.0, 0, 0, 50.0, 500.0]]), np.zeros(1, int), InvalidArgument, r"v_own=50.0 is outside network 0's valid range"),
        (np.array([[100.0, 4.0, 0, 500.0, 500.0]]), np.zeros(1, int), InvalidArgument, "theta=4.0"),
        ([["x"] * 5], np.zeros(1, int), InvalidArgument, "raw_inputs must be numeric"),
    ],
)
def test_scores_reject_bad_input(raw, prev, exc, match) -> None:
    with pytest.raises(exc, match=match):
        random_set(0).scores(raw, prev)


def test_scores_reject_unknown_options() -> None:
    ns = random_set(0)
    raw = np.array([[500.0, 0.0, 0.0, 500.0, 500.0]])
    with pytest.raises(InvalidArgument, match="precision"):
        ns.scores(raw, [0], precision="float16")  # type: ignore[arg-type]
    with pytest.raises(InvalidArgument, match="backend"):
        ns.scores(raw, [0], backend="jax")  # type: ignore[arg-type]


def test_networkset_needs_five_5x5_networks() -> None:
    ns = random_set(0)
    with pytest.raises(InvalidArgument, match="5 networks"):
        NetworkSet(ns.networks[:4])
    small = Network((np.ones((3, 5)),), (np.ones(3),), ACASXU_INPUT_MEAN, ACASXU_INPUT_RANGE)
    with pytest.raises(InvalidArgument, match="5 inputs to 5 scores"):
        NetworkSet((*ns.networks[:4], small))


# ------------------------------------------------------------- load_networks


def test_shipped_networks_load_by_default() -> None:
    ns = load_networks()
    assert ns.source == "bbverify (shipped)"
    for net in ns.networks:
        assert net.layer_sizes == (5, 50, 50, 50, 50, 50, 50, 5)
        np.testing.assert_array_equal(net.input_mean, ACASXU_INPUT_MEAN)
        np.testing.assert_array_equal(net.input_range, ACASXU_INPUT_RANGE)


def test_load_networks_from_nnet_directory(tmp_path: Path) -> None:
    ns = random_set(4)
    for k, net in enumerate(ns.networks):
        save_nnet(net, tmp_path / OWN_NETWORK_NAMES[k])
    back = load_networks(tmp_path)
    assert all(a.same_as(b) for a, b in zip(back.networks, ns.networks))


def test_load_networks_errors(tmp_path: Path) -> None:
    with pytest.raises(MissingNetworkFile, match="does not exist"):
        load_networks(tmp_path / "nope")
    with pytest.raises(MissingNetworkFile, match="holds neither"):
        load_networks(tmp_path)


# --------------------------------------------------------- encounter inputs


def test_encounter_inputs_known_geometry() -> None:
    # Ownship at the origin heading north (psi = 0); intruder 1000 ft north heading south.
    own = np.array([[0.0, 0.0, 0.0, 807.0]])
    ahead = encounter_inputs(own, np.array([[1000.0, 0.0, math.pi, 700.0]]))
    np.testing.assert_allclose(ahead[0], [1000.0, 0.0, -math.pi, 807.0, 700.0], atol=1e-12)
    # Intruder due west = to the ownship's left: theta = +pi/2 (counterclockwise).
    left = encounter_inputs(own, np.array([[0.0, -1000.0, 0.5 * math.pi, 807.0]]))
    np.testing.assert_allclose(left[0, :3], [1000.0, 0.5 * math.pi, -0.5 * math.pi], atol=1e-12)
    # Ownship heading east (psi = pi/2): a northern intruder is on its left.
    own_e = np.array([[0.0, 0.0, 0.5 * math.pi, 807.0]])
    np.testing.assert_allclose(encounter_inputs(own_e, np.array([[1000.0, 0.0, 0.0, 807.0]]))[0, 1], 0.5 * math.pi)


@settings(max_examples=60)
@given(
    own=st.tuples(*(st.floats(-5e4, 5e4),) * 2, st.floats(-20, 20), st.floats(100, 1200)),
    intr=st.tuples(*(st.floats(-5e4, 5e4),) * 2, st.floats(-20, 20), st.floats(0, 1200)),
    shift=st.tuples(st.floats(-1e4, 1e4), st.floats(-1e4, 1e4)),
    turns=st.integers(-3, 3),
)
def test_encounter_inputs_invariances(own, intr, shift, turns) -> None:
    o = np.array([own])
    i = np.array([intr])
    raw = encounter_inputs(o, i)
    assert np.all((raw[:, 1:3] >= -math.pi) & (raw[:, 1:3] < math.pi))
    assert raw[0, 0] == pytest.approx(math.hypot(intr[0] - own[0], intr[1] - own[1]))
    # Translation does not change the inputs; adding whole turns to psi does not either.
    o2, i2 = o.copy(), i.copy()
    o2[0, :2] += shift
    i2[0, :2] += shift
    o2[0, 2] += 2 * math.pi * turns
    moved = encounter_inputs(o2, i2)
    assert moved[0, 0] == pytest.approx(raw[0, 0], abs=1e-6)
    if raw[0, 0] > 1.0:
        d = wrap_angle(moved[0, 1:3] - raw[0, 1:3])
        assert np.all(np.minimum(np.abs(d), 2 * math.pi - np.abs(d)) < 1e-6)
    # The intruder position is recovered from (rho, theta) and the ownship heading.
    h1 = math.pi / 2 - own[2]
    x = own[1] + raw[0, 0] * math.cos(h1 + raw[0, 1])
    y = own[0] + raw[0, 0] * math.sin(h1 + raw[0, 1])
    assert x == pytest.approx(intr[1], abs=1e-6)
    assert y == pytest.approx(intr[0], abs=1e-6)


def test_wrap_angle_half_open() -> None:
    np.testing.assert_array_equal(wrap_angle(np.array([math.pi, -math.pi, 3 * math.pi, 0.0])), [-math.pi, -math.pi, -math.pi, 0.0])


def test_encounter_inputs_reject_bad_shapes() -> None:
    with pytest.raises(DimensionMismatch, match=r"\(M, 4\)"):
        encounter_inputs(np.zeros((2, 3)), np.zeros((2, 3)))
    with pytest.raises(DimensionMismatch, match="like own"):
        encounter_inputs(np.zeros((2, 4)), np.zeros((3, 4)))
    with pytest.raises(InvalidArgument, match="finite"):
        encounter_inputs(np.full((1, 4), np.nan), np.zeros((1, 4)))
    with pytest.raises(InvalidArgument, match="own must be numeric"):
        encounter_inputs([["a", "b", "c", "d"]], np.zeros((1, 4)))


# ----------------------------------------------------------------- cut-off


def test_cutoff_rows_are_coc_and_not_queried() -> None:
    ns = constant_set([3, 3, 3, 3, 3])  # would say strong-left everywhere
    raw = np.array([[RANGE_CUTOFF_FT, 0, 0, 807, 807], [RANGE_CUTOFF_FT + 1e-6, 0, 0, 807, 807],
                    [1e6, 0, 0, 5.0, 5.0]])  # the last row is invalid for the network: never checked
    adv, scores = pair_advisories(ns, raw, [0, 0, 0])
    np.testing.assert_array_equal(adv, [3, COC, COC])
    assert np.all(np.isfinite(scores[0]))
    assert np.all(np.isnan(scores[1:]))


# ------------------------------------------------------------- fleet logic


def brute_force_fleet(pn, pe, psi, vt, prev_pair, ns, index_by="pair", prev_own=None):
    n = len(pn)
    pair = np.zeros((n, n), dtype=int)
    for i in range(n):
        for j in range(n):
            if i == j:
                continue
            raw = encounter_inputs(np.array([[pn[i], pe[i], psi[i], vt[i]]]), np.array([[pn[j], pe[j], psi[j], vt[j]]]))
            if raw[0, 0] > RANGE_CUTOFF_FT:
                continue
            k = prev_pair[i, j] if index_by == "pair" else prev_own[i]
            net = ns.networks[k]
            s = net.evaluate_float32(net.normalize(raw).astype(np.float32))
            pair[i, j] = int(np.argmin(s[0]))
    command = np.zeros(n, dtype=int)
    closest = np.full(n, -1)
    for i in range(n):
        best = math.inf
        for j in range(n):
            if j != i and pair[i, j] != COC:
                d2 = (pe[j] - pe[i]) ** 2 + (pn[j] - pn[i]) ** 2
                if d2 < best:
                    best, closest[i], command[i] = d2, j, pair[i, j]
    return pair, command, closest


@settings(max_examples=30)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(1, 7), index_by=st.sampled_from(["pair", "ownship"]))
def test_fleet_matches_brute_force(seed: int, n: int, index_by: str) -> None:
    rng = np.random.default_rng(seed)
    ns = random_set(seed % 7)
    pn = rng.uniform(-4e4, 4e4, n)
    pe = rng.uniform(-4e4, 4e4, n)
    psi = rng.uniform(-10, 10, n)
    vt = rng.uniform(700, 900, n)
    prev_pair = rng.integers(0, 5, (n, n))
    prev_own = rng.integers(0, 5, n)
    fa = fleet_advisories(pn, pe, psi, vt, prev_pair, ns, index_by=index_by, prev_own=prev_own)
    pair, command, closest = brute_force_fleet(pn, pe, psi, vt, prev_pair, ns, index_by, prev_own)
    np.testing.assert_array_equal(fa.pair_advisory, pair)
    np.testing.assert_array_equal(fa.command, command)
    np.testing.assert_array_equal(fa.closest, closest)
    assert np.all(np.diag(fa.pair_advisory) == 0)
    # The winner is the nearest alerting intruder: no alerting intruder is nearer.
    for i in range(n):
        if fa.closest[i] >= 0:
            j = fa.closest[i]
            d = np.hypot(pn - pn[i], pe - pe[i])
            alerting = (fa.pair_advisory[i] != COC) & (np.arange(n) != i)
            assert d[j] <= d[alerting].min() + 1e-9
        else:
            assert np.all(fa.pair_advisory[i] == COC)
            assert fa.command[i] == COC


def test_fleet_index_choice_matters() -> None:
    # prev_pair says network 0 (-> WL), prev_own says network 4 (-> SR).
    ns = constant_set([1, 2, 3, 4, 4])
    pn = np.array([0.0, 5000.0])
    pe = np.zeros(2)
    zeros = np.zeros((2, 2), dtype=int)
    by_pair = fleet_advisories(pn, pe, [0.0, math.pi], [807.0, 807.0], zeros, ns)
    by_own = fleet_advisories(pn, pe, [0.0, math.pi], [807.0, 807.0], zeros, ns, index_by="ownship", prev_own=[4, 4])
    np.testing.assert_array_equal(by_pair.command, [1, 1])
    np.testing.assert_array_equal(by_own.command, [4, 4])


def test_fleet_of_zero_and_one_aircraft() -> None:
    ns = random_set(1)
    none = fleet_advisories([], [], [], [], np.zeros((0, 0), int), ns)
    assert none.command.shape == (0,)
    assert none.pair_advisory.shape == (0, 0)
    one = fleet_advisories([0.0], [0.0], [0.0], [807.0], np.zeros((1, 1), int), ns)
    np.testing.assert_array_equal(one.command, [0])
    np.testing.assert_array_equal(one.closest, [-1])


def test_fleet_result_is_frozen() -> None:
    fa = fleet_advisories([0.0, 1000.0], [0.0, 0.0], [0.0, 0.0], [807.0, 807.0], np.zeros((2, 2), int), random_set(1))
    with pytest.raises(ValueError):
        fa.command[0] = 3


@pytest.mark.parametrize(
    ("kwargs", "exc", "match"),
    [
        ({"pe": [0.0]}, DimensionMismatch, r"pe must have shape \(2,\)"),
        ({"prev_pair": np.zeros((3, 3), int)}, DimensionMismatch, r"prev_pair must have shape \(2, 2\)"),
        ({"psi": [0.0, np.nan]}, InvalidArgument, "psi must be finite"),
        ({"index_by": "intruder"}, InvalidArgument, "index_by must be"),
        ({"index_by": "ownship"}, InvalidArgument, "needs prev_own"),
        ({"vt": [807.0, 5000.0]}, InvalidArgument, "v_int=5000.0 is outside"),
        ({"networks": "real"}, InvalidArgument, "must be a NetworkSet"),
    ],
)
def test_fleet_rejects_bad_input(kwargs, exc, match) -> None:
    base = {"pn": [0.0, 1000.0], "pe": [0.0, 0.0], "psi": [0.0, 0.0], "vt": [807.0, 807.0],
            "prev_pair": np.zeros((2, 2), int), "networks": random_set(0)}
    with pytest.raises(exc, match=match):
        fleet_advisories(**{**base, **kwargs})
