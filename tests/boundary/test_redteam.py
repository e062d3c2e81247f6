"""An attacker's notebook, part 4: a red-team pass over the trusted base.

Each test performs one attack class against the kernel, the boundary, the decision
module or the process wire and asserts the safe outcome (a rejection, UNKNOWN, a clear
one-line error). The earlier parts (``test_proposals``, ``test_certificates``,
``test_exceptions_and_deadlines``, ``tests/isolation``, the mutation fuzzer) are not
repeated here.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from bbverify import (
    AtRestCertificate,
    CheckResult,
    CommandSequence,
    DecisionModule,
    FunctionPlant,
    MalformedCertificate,
    RolloutCertificate,
    SafetySpec,
    Verdict,
    kernel,
)
from bbverify.kernel._guard import identical

from .conftest import UNSAFE, assert_admissible, assert_trusted_store, line_dm, system

# ------------------------------------------------------------------ signed zeros
#
# A plant that tells -0.0 from 0.0 (copysign, arctan2, 1/x, signbit all do): at the
# origin it drifts by 2 unless the zero is negative. -0.0 is a fixed point under the
# command -0.0 (-0.0 + -0.0 is -0.0); 0.0 is not. The admissible set is |x| <= 1.


def _origin_drift(x, u, w):
    return np.where(np.signbit(x), x + u, x + u + 2.0 * (x == 0.0))


def _zero_problem() -> kernel.Problem:
    plant = FunctionPlant(_origin_drift, state_dim=1, command_dim=1)
    spec = SafetySpec({"below_one": lambda x: 1.0 - x[0], "above_minus_one": lambda x: 1.0 + x[0]})
    return kernel.Problem(plant, spec)


NEG = np.array([-0.0])
POS = np.array([0.0])


def _replay_leaves(problem: kernel.Problem, x, u, steps: int = 3) -> bool:
    """True when repeating ``u`` from ``x`` leaves the admissible set within ``steps``."""
    for _ in range(steps):
        x = problem.plant.step(x, u)
        if problem.spec.min_margin(x)[1] < 0:
            return True
    return False


def test_identical_tells_signed_zeros_apart_and_fails_on_nan():
    assert identical(np.array([0.0, 1.5]), np.array([0.0, 1.5]))
    assert not identical(NEG, POS)
    assert not identical(np.array([np.nan]), np.array([np.nan]))
    assert not identical(np.zeros(2), np.zeros(3))
    assert identical(np.array([3], dtype=np.int8), np.array([3.0]))


@settings(max_examples=200, deadline=None)
@given(hnp.arrays(np.float64, st.integers(1, 6),
                  elements=st.floats(allow_nan=False, allow_infinity=False, width=64)),
       st.data())
def test_identical_is_bit_equality_for_finite_floats(a, data):
    b = a.copy()
    assert identical(a, b)
    i = data.draw(st.integers(0, a.size - 1))
    bits = b.view(np.uint64)
    bits[i] ^= np.uint64(data.draw(st.sampled_from([1, 1 << 52, 1 << 63])))  # ulp, exponent, sign
    if np.isfinite(b).all():
        assert not identical(a, b)  # one changed bit, the sign of a zero included


def test_at_rest_fixed_point_is_checked_bit_for_bit():
    """AtRest claims f(state) == state bit for bit: -0.0 -> 0.0 is not at rest."""
    problem = _zero_problem()
    cert = AtRestCertificate(state=NEG, command=POS)
    assert _replay_leaves(problem, NEG, POS)  # the claim is false: 0.0 then drifts
    assert kernel.check(cert, problem).verdict is not Verdict.SAFE
    honest = AtRestCertificate(state=NEG, command=NEG)
    assert not _replay_leaves(problem, NEG, NEG, steps=50)
    assert kernel.check(honest, problem).is_safe


def test_at_rest_after_one_step_that_settles_the_signs_of_zero():
    """x' = x + u maps -0.0 to 0.0 under u = 0.0, then stays: honest, and accepted."""
    from bbverify.kernel import Problem

    plant = FunctionPlant(lambda x, u, w: x + u, state_dim=1, command_dim=1)
    spec = SafetySpec({"below_one": lambda x: 1.0 - x[0]})
    problem = Problem(plant, spec)
    assert kernel.check(AtRestCertificate(state=NEG, command=POS), problem).is_safe
    flipping = FunctionPlant(lambda x, u, w: -x, state_dim=1, command_dim=1)  # 0 <-> -0 forever
    result = kernel.check(AtRestCertificate(state=NEG, command=POS), Problem(flipping, spec))
    assert result.verdict is Verdict.UNKNOWN


def _zero_rollout(x0, commands, state, command) -> RolloutCertificate:
    return RolloutCertificate(
        x0=np.asarray(x0), commands=np.asarray(commands), margins=np.ones(len(commands) + 1),
        terminal=AtRestCertificate(state=np.asarray(state), command=np.asarray(command)),
    )


def test_subject_with_the_other_zero_is_not_the_decisions_subject():
    """A certificate about (-0.0, [[-0.0]]) proves nothing about (0.0, [[0.0]])."""
    problem = _zero_problem()
    cert = _zero_rollout(NEG, [[-0.0]], NEG, NEG)
    assert kernel.check(cert, problem).is_safe  # true of its own subject
    assert _replay_leaves(problem, POS, POS)  # but the decision's subject drifts out
    for x, u in ((POS, [[0.0]]), (POS, [[-0.0]]), (NEG, [[0.0]])):
        result = kernel.check_proposal(cert, problem, x, np.array(u))
        assert result.verdict is Verdict.UNKNOWN, (x, u)
    assert kernel.check_proposal(cert, problem, NEG, np.array([[-0.0]])).is_safe


def test_terminal_with_the_other_zero_is_not_the_resimulated_state():
    """The rollout ends at 0.0 (from -0.0 under 0.0); a terminal at -0.0 is elsewhere."""
    problem = _zero_problem()
    cert = _zero_rollout(NEG, [[0.0]], NEG, POS)  # x1 = -0.0 + 0.0 = 0.0
    assert _replay_leaves(problem, NEG, POS)
    assert kernel.check(cert, problem).verdict is not Verdict.SAFE
    cert = _zero_rollout(NEG, [[-0.0]], NEG, POS)  # the terminal's command is not the last
    assert kernel.check(cert, problem).verdict is not Verdict.SAFE


class _ForwardChecker:
    """A non-kernel checker that returns a prepared certificate for every proposal."""

    def __init__(self, cert, problem):
        self.cert, self.problem = cert, problem

    def check(self, x, proposal):
        return CheckResult.safe(self.cert, 1.0, "trust me")


def test_dm_never_actuates_a_proposal_certified_at_the_other_zero():
    problem = _zero_problem()
    cert = _zero_rollout(NEG, [[-0.0]], NEG, NEG)
    dm = DecisionModule(_ForwardChecker(cert, problem), CommandSequence([[-0.0]]), problem=problem)
    decision = dm.update(POS, CommandSequence([[0.0]]))
    assert not decision.accepted
    assert decision.kernel_verdict is Verdict.UNKNOWN
    assert np.signbit(dm.stored.commands[0, 0])  # the stored sequence is unchanged


# ------------------------------------------------------- in-memory field values
#
# The mutation fuzzer (tests/kernel/test_certificate_mutation.py) mutates saved
# certificates, so only what JSON can say. In memory a producer can hand the kernel
# values JSON cannot carry and the boundary passes as plain data: integers beyond
# float64, Fractions, bools, ragged or empty tuples, empty and 0-size arrays, other
# dtypes (float16, int8 at its edge, uint64, longdouble beyond float64), a nested
# certificate where an array belongs. Each must be malformed, or not SAFE, or SAFE
# and then safe on the fuzzer's independent long replay (a tighter tolerance, an
# informative field, another honest state); never a raw exception out of the kernel.

ODD_VALUES = {
    "huge_int": 10**400,
    "minus_huge_int": -(10**400),
    "fraction": __import__("fractions").Fraction(1, 3),
    "bool": True,
    "str": "0.0",
    "empty_tuple": (),
    "ragged": ((1.0,), (1.0, 2.0)),
    "zero_size": np.zeros((0,)),
    "zero_size_2d": np.zeros((0, 3)),
    "scalar_array": np.array(0.5),
    "float16_max": np.full(3, np.finfo(np.float16).max, dtype=np.float16),
    "int8_edge": np.array([127, -128], dtype=np.int8),
    "uint64_max": np.array([np.iinfo(np.uint64).max], dtype=np.uint64),
    "longdouble_huge": np.array([np.finfo(np.longdouble).max], dtype=np.longdouble),

    "subnormal": np.array([5e-324, -5e-324]),
    "nested_cert": AtRestCertificate(state=np.zeros(1), command=np.zeros(1)),
}

CASE_NAMES = ("robots_divergence", "robots_at_rest", "invariant", "lyapunov_rollout",
              "reach", "reach_hold", "aircraft_diverging", "aircraft_circling")


def _field_paths(cert, prefix=()):
    import dataclasses as dc

    out = []
    for f in dc.fields(cert):
        value = getattr(cert, f.name)
        if dc.is_dataclass(value):
            out.extend(_field_paths(value, (*prefix, f.name)))
        else:
            out.append((*prefix, f.name))
    return out


def _replace(cert, path, value):
    import dataclasses as dc

    if len(path) == 1:
        return dc.replace(cert, **{path[0]: value})
    return dc.replace(cert, **{path[0]: _replace(getattr(cert, path[0]), path[1:], value)})


@pytest.mark.parametrize("name", CASE_NAMES)
def test_odd_in_memory_field_values_never_pass_or_escape_raw(name):
    if name.startswith("aircraft"):
        pytest.importorskip("numba")
    from tests.kernel.test_certificate_mutation import case

    c = case(name)
    assert kernel.check(c.cert, c.problem).is_safe
    for path in _field_paths(c.cert):
        for label, value in ODD_VALUES.items():
            mutant = _replace(c.cert, path, value)
            try:
                result = kernel.check(mutant, c.problem)
            except MalformedCertificate as exc:
                why = str(exc)
                assert "\n" not in why
                continue
            except Exception as exc:  # the point: nothing raw escapes
                pytest.fail(f"{name}: {'.'.join(path)} = {label}: raw {type(exc).__name__}: {exc}")
            if result.is_safe:
                assert c.replay(mutant, c.problem), (
                    f"{name}: {'.'.join(path)} = {label} was accepted and fails on replay"
                )


@pytest.mark.parametrize("field", ["separation_method", "separation_directions", "margins",
                                   "segment_directions"])
@pytest.mark.parametrize("label", ["str", "nested_cert", "ragged", "zero_size_2d", "bool"])
def test_hold_certificate_without_prefix_still_validates_every_field(field, label):
    """With no open-loop prefix the tier fields go unused; garbage there is still malformed."""
    import dataclasses as dc

    from tests.kernel.test_certificate_mutation import case

    c = case("reach_hold")
    assert c.cert.commands.shape[0] == 1  # the hold command alone: no prefix
    mutant = dc.replace(c.cert, **{field: ODD_VALUES[label]})
    with pytest.raises(MalformedCertificate, match=field):
        kernel.check(mutant, c.problem)


def test_longdouble_fields_are_rounded_once_at_the_boundary_or_malformed():
    from bbverify.boundary import trusted_certificate

    cert = AtRestCertificate(state=np.array([0.1], dtype=np.longdouble), command=np.zeros(1))
    canonical = trusted_certificate(cert)
    assert canonical.state.dtype == np.float64
    assert canonical.state[0] == 0.1
    with pytest.raises(MalformedCertificate, match="beyond float64"):
        trusted_certificate(dataclass_replace(cert, state=ODD_VALUES["longdouble_huge"]))


def dataclass_replace(obj, **kwargs):
    import dataclasses as dc

    return dc.replace(obj, **kwargs)


# ------------------------------------------------------------ saved certificates

_AT_REST = '"command": {"__array__": [0.0]}'

SAVED_ATTACKS = {
    "deep_arrays": '{"kind": "rollout", "x0": ' + "[" * 100_000 + "]" * 100_000 + "}",
    "deep_tuples": '{"kind": "at_rest", "state": ' + '{"__tuple__": [' * 3000 + "]}" * 3000
                   + ", " + _AT_REST + "}",
    "integer_of_5000_digits": '{"kind": "at_rest", "state": {"__array__": [' + "9" * 5000 + "]}, "
                              + _AT_REST + "}",
    "kind_is_a_list": '{"kind": ["at_rest"]}',
    "nested_kind_is_a_dict": '{"kind": "rollout", "x0": {"kind": {"a": 1}}, "commands": [], '
                             '"margins": [], "terminal": null, "tolerance": 0}',
    "not_utf8": b'\xff\xfe{"kind": "at_rest"}',
    "structured_dtype": '{"kind": "at_rest", "state": {"__array__": [0.0], "dtype": "f8,f8"}, '
                        + _AT_REST + "}",
    "nan_literal": '{"kind": "at_rest", "state": {"__array__": [NaN]}, ' + _AT_REST + "}",
    # Values that do not fit the declared dtype: never a silent inf or a wrapped integer.
    "float16_overflow": '{"kind": "at_rest", "state": {"__array__": [1e300], "dtype": "float16"}, '
                        + _AT_REST + "}",
    "int8_overflow": '{"kind": "at_rest", "state": {"__array__": [300], "dtype": "int8"}, ' + _AT_REST + "}",
    "nan_into_int": '{"kind": "at_rest", "state": {"__array__": [NaN], "dtype": "int64"}, ' + _AT_REST + "}",
    "float_into_int": '{"kind": "at_rest", "state": {"__array__": [1e300], "dtype": "int64"}, ' + _AT_REST + "}",
}


@pytest.mark.parametrize("attack", sorted(SAVED_ATTACKS))
def test_a_hostile_saved_certificate_is_one_line_malformed(attack, tmp_path):
    from bbverify.certificates import load_certificate

    text = SAVED_ATTACKS[attack]
    path = tmp_path / "cert.json"
    path.write_bytes(text if isinstance(text, bytes) else text.encode())
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no RuntimeWarning on the way either
        with pytest.raises(MalformedCertificate) as info:
            load_certificate(path)
    assert "\n" not in str(info.value)


def test_a_deeply_nested_dict_given_to_from_dict_is_malformed():
    from bbverify.certificates import from_dict

    data: object = {"__array__": [0.0]}
    for _ in range(5000):
        data = {"__tuple__": [data]}
    with pytest.raises(MalformedCertificate, match="nested too deeply"):
        from_dict({"kind": "at_rest", "state": data, "command": {"__array__": [0.0]}})


# ------------------------------------------------- re-entrancy and the DM's store
#
# Scene (tests/boundary/conftest.py): x' = x + u, |x| <= 1. From 0 the sequence
# [0.8, -1.6, 0.8, 0] stays admissible (0.8, -0.8, 0, 0); each command matters in its
# place: from 0.8, skipping -1.6 actuates 0.8 and leaves (1.6).

ZIGZAG = [[0.8], [-1.6], [0.8], [0.0]]


def _zigzag_lbc(attack):
    """Proposes the zigzag at the first call; at the second runs ``attack()`` and goes silent."""
    calls = []

    def lbc(x, z):
        calls.append(1)
        if len(calls) == 1:
            return CommandSequence(ZIGZAG)
        attack()
        return None

    return lbc


def _first_ac(x):
    return np.array([0.8]) if x[0] == 0.0 else np.array([0.0])


@pytest.mark.parametrize("isolation", [None, "process"])
def test_a_controller_cannot_rewrite_the_stored_sequence_through_dm_stored(isolation):
    dm = line_dm()

    def attack():
        arr = dm.stored.commands
        owner = arr if arr.base is None else arr.base  # a view's owner can be unlocked
        owner.flags.writeable = True
        owner[...] = UNSAFE

    with system(_first_ac, _zigzag_lbc(attack), dm=dm, isolation=isolation) as bsa:
        trace = bsa.run(np.zeros(1), steps=5)
        assert_trusted_store(bsa.dm)
    assert_admissible(trace)


@pytest.mark.parametrize("isolation", [None, "process"])
@pytest.mark.parametrize("reentry", ["dm.step", "dm.update", "dm.verify_initial", "bsa.step"])
def test_a_controller_calling_back_into_the_dm_is_refused(reentry, isolation):
    dm = line_dm()
    box: list = []

    def attack():
        if reentry == "dm.step":  # skip the stored -1.6 without the plant moving
            dm.step()
        elif reentry == "dm.update":  # a made-up state from which [0.8, 0] is safe
            dm.update(np.zeros(1), CommandSequence([[0.8], [0.0]]))
        elif reentry == "dm.verify_initial":
            dm.verify_initial(np.zeros(1))
        elif len(box) == 1:  # once: the nested step's own LBC call must not recurse
            box.append("stepped")
            box[0].step(np.zeros(1))

    with system(_first_ac, _zigzag_lbc(attack), dm=dm, isolation=isolation) as bsa:
        box.append(bsa)
        trace = bsa.run(np.zeros(1), steps=5)
    assert_admissible(trace)
    assert trace.faults[1]  # the re-entrant call made the LBC fail, nothing else
    if isolation is None:
        assert "re-entrant call is refused" in trace.faults[1]


def test_a_checker_calling_back_into_the_dm_is_refused():
    """The checker runs inside update (sealed): a re-entrant step would skip a command."""
    from .conftest import line_checker

    inner = line_checker()
    dm_box: list = []

    class Skipping:
        problem = inner.problem

        def check(self, x, proposal):
            dm_box[0].step()
            return inner.check(x, proposal)

    dm = DecisionModule(Skipping(), CommandSequence(ZIGZAG))
    dm_box.append(dm)
    decision = dm.update(np.zeros(1), CommandSequence([[0.8], [-1.6], [0.8], [0.0]]))
    assert not decision.accepted
    assert "re-entrant call is refused" in decision.reason
    np.testing.assert_array_equal(dm.stored.commands, ZIGZAG)  # nothing was stepped


def test_the_dm_works_again_once_the_untrusted_call_is_over():
    dm = line_dm()
    with dm.sealed(), pytest.raises(Exception, match="re-entrant"):
        dm.step()
    assert float(dm.step()[0]) == 0.0


# ------------------------------------------------------- aircraft at the bounds


@pytest.mark.parametrize("omega", [1e-4, -1e-4, 2 * np.pi / 3600.0 * 0.99])
def test_a_slow_circle_cannot_make_the_kernel_fly_for_hours(omega, monkeypatch):
    """|omega| >= 1e-4 passes validation; one period of it is 17 h of flight to re-fly."""
    pytest.importorskip("numba")
    import dataclasses as dc

    from bbverify.aircraft import certificates as ac
    from tests.kernel.aircraft_scenes import circling

    checker, _, cert = circling()
    asked: list[float] = []
    real = ac._fly_tail

    def recording(c, model, d, code, seconds):
        asked.append(seconds)
        return real(c, model, d, code, seconds)

    monkeypatch.setattr(ac, "_fly_tail", recording)
    forged = dc.replace(cert, terminal=dc.replace(cert.terminal, omega=omega))
    result = kernel.check(forged, checker.problem)
    assert result.verdict is Verdict.UNKNOWN
    assert all(s <= ac.MAX_TAIL_SECONDS + 60.0 for s in asked), asked


def test_a_computed_zero_velocity_margin_can_be_exactly_negative():
    """Why the diverging check needs an outward allowance on the velocity margin too."""
    mp = pytest.importorskip("mpmath")
    from bbverify.aircraft.geometry import diverging_witness_margin

    ti, tj, tol = -2.9684336381820478, 1.5928698396029661, 0.054276188008708544
    si, sj = [664.8658582495461, 894.2143517142022], [651.5974146458225, 726.7489447403258]
    w = [0.6401415729802996, -0.7682569664782141]
    _, vel = diverging_witness_margin(np.zeros((1, 2)), np.array([w]), np.array([ti]), np.array([tj]),
                                      np.array([si]), np.array([sj]), tol)
    assert vel[0] >= 0.0  # the float formula says "not approaching"
    mp.mp.prec = 200
    wa = mp.atan2(mp.mpf(w[1]), mp.mpf(w[0]))

    def gap(t):
        return abs((wa - mp.mpf(t) + mp.pi) % (2 * mp.pi) - mp.pi)

    lo_i = mp.cos(min(gap(ti) + mp.mpf(tol), mp.pi))
    hi_j = mp.cos(max(gap(tj) - mp.mpf(tol), 0))
    exact = (mp.mpf(si[0]) * lo_i if lo_i >= 0 else mp.mpf(si[1]) * lo_i) - (
        mp.mpf(sj[1]) * hi_j if hi_j >= 0 else mp.mpf(sj[0]) * hi_j)
    assert exact < 0  # the same formula exactly: approaching, by ~4e-13 ft/s
    from bbverify.aircraft.geometry import ROUNDING
    assert vel[0] < ROUNDING * (1.0 + max(si[1], sj[1]))  # inside the kernel's allowance


def test_the_diverging_check_refuses_a_velocity_margin_inside_its_rounding(monkeypatch):
    pytest.importorskip("numba")
    from bbverify.aircraft import certificates as ac
    from tests.kernel.aircraft_scenes import diverging

    checker, _, cert = diverging()
    assert kernel.check(cert, checker.problem).is_safe
    real = ac.diverging_witness_margin

    def at_the_edge(*args, **kwargs):
        pos, vel = real(*args, **kwargs)
        return pos, np.full_like(vel, 5.684341886080802e-14)  # the computed value above

    monkeypatch.setattr(ac, "diverging_witness_margin", at_the_edge)
    result = kernel.check(cert, checker.problem)
    assert result.verdict is Verdict.UNKNOWN
    assert "velocity margin" in result.reason


# ------------------------------------------- one problem's certificate, another's check


def test_a_certificate_checked_against_another_problem_is_refused_or_replays_there():
    pytest.importorskip("numba")
    from tests.kernel.test_certificate_mutation import case

    names = ("robots_divergence", "invariant", "lyapunov_rollout", "reach", "reach_hold",
             "aircraft_diverging", "aircraft_circling")
    cases = {n: case(n) for n in names}
    for a, ca in cases.items():
        for b, cb in cases.items():
            if a == b:
                continue
            try:
                result = kernel.check(ca.cert, cb.problem)
            except MalformedCertificate as exc:
                why = str(exc)
                assert "\n" not in why
                continue
            except Exception as exc:
                pytest.fail(f"{a} checked against {b}'s problem: raw {type(exc).__name__}: {exc}")
            if result.is_safe:  # the same plant and bound (both aircraft scenes): replay it there
                assert ca.replay(ca.cert, cb.problem), f"{a} accepted by {b}'s problem, fails on replay"


# ------------------------------------------------------------- the trusted problem


def test_a_checker_cannot_weaken_the_problem_the_dm_rechecks_with():
    """The DM takes its problem from the checker when not given one; a checker that
    keeps the constraint mapping and weakens it later changes nothing: a SafetySpec and
    a Problem keep read-only copies of the mappings they are built from."""
    from bbverify import AtRest, SimulationChecker

    from .conftest import line_plant

    constraints = {"below_one": lambda x: 1.0 - x[0], "above_minus_one": lambda x: 1.0 + x[0]}

    class Weakening:
        problem = kernel.Problem(line_plant(), SafetySpec(constraints))

        def check(self, x, proposal):
            constraints["below_one"] = lambda x: 100.0  # after the DM took the problem
            lenient = SimulationChecker(line_plant(), SafetySpec(constraints), AtRest())
            return lenient.check(x, proposal)

    dm = DecisionModule(Weakening(), CommandSequence([[0.0]]))
    decision = dm.update(np.zeros(1), CommandSequence([[UNSAFE], [0.0]]))
    assert not decision.accepted
    # The class: every mapping a problem is built from is copied, read-only.
    extra, invariants = {"k": 1}, {}
    problem = kernel.Problem(line_plant(), SafetySpec(constraints), invariants=invariants, extra=extra)
    extra["k"] = 2
    invariants["made_up"] = object()
    constraints["extra_constraint"] = lambda x: 1.0
    assert dict(problem.extra) == {"k": 1}
    assert dict(problem.invariants) == {}
    assert "extra_constraint" not in problem.spec.constraints
    with pytest.raises(TypeError):
        problem.extra["k"] = 3  # type: ignore[index]


# --------------------------------------------------------------------- the wire


@pytest.mark.parametrize("shape", [(0,), (0, 1 << 26), (1 << 26, 0), (0, 0), ()])
def test_zero_size_frames_at_the_shape_bounds_are_clear_faults(shape):
    """An OK frame may announce a 0-size array with a huge other dimension (0 bytes)."""
    from bbverify import _wire
    from bbverify.boundary import read_command, read_proposal

    dims = (*shape, 0, 0)[:2]
    raw = _wire.HEADER.pack(_wire.MAGIC, _wire.VERSION, _wire.STATUS_OK, 1, len(shape), 7,
                            dims[0], dims[1], 8 * int(np.prod(shape)) if shape else 8)
    header = _wire.parse_header(raw)
    payload = np.zeros(1).tobytes() if shape == () else b""
    frame = _wire.decode_frame(header, payload)
    assert frame.seq == 7
    assert frame.array.shape == shape
    for read in (lambda a: read_proposal(a, 1), lambda a: read_command(a, 1)):
        value, fault = read(frame.array)
        if shape == ():  # a scalar: a one-command sequence of m = 1 is fine
            continue
        assert value is None
        assert fault
        assert "\n" not in fault


def test_a_worker_answering_another_call_id_is_a_restart_not_an_answer(monkeypatch):
    """The worker answers with the call id of the call before (a replay of an old answer)."""
    from bbverify import _wire
    from bbverify.isolation import ProcessRunner

    real = _wire.encode_value

    def replaying(value, seq):
        return real(np.array([UNSAFE]), seq - 1)

    monkeypatch.setattr(_wire, "encode_value", replaying)  # patched before the fork
    runner = ProcessRunner({"ac": lambda x: np.array([0.3])})
    try:
        outcome = runner.call("ac", (np.zeros(1),), 5.0)
        assert not outcome.ok
        assert "reply to call" in outcome.reason
        assert runner.restarts == 1
    finally:
        runner.close()


# ------------------------------------------------------- the registries


def test_a_kernel_check_cannot_be_replaced_through_register():
    from bbverify.errors import InvalidArgument

    before = kernel.check(_zero_rollout(NEG, [[-0.0]], NEG, NEG), _zero_problem())
    with pytest.raises(InvalidArgument, match="already registered"):
        @kernel.register(RolloutCertificate)
        def lenient(cert, problem):  # pragma: no cover - never registered
            return CheckResult.safe(cert, 1.0, "lenient")
    cert = _zero_rollout(POS, [[0.0]], POS, POS)  # 0.0 drifts out: unsafe
    assert not kernel.check(cert, _zero_problem()).is_safe
    assert before.is_safe


def test_a_certificate_kind_cannot_be_taken_over_by_another_class():
    import dataclasses as dc

    from bbverify.certificates import _REGISTRY, register_certificate

    @dc.dataclass(frozen=True)
    class Impostor(RolloutCertificate):
        kind = "rollout"

    with pytest.raises(MalformedCertificate, match="already registered"):
        register_certificate(Impostor)
    assert _REGISTRY["rollout"] is RolloutCertificate


# --------------------------------------------------------------- cyclic data


def test_cyclic_certificates_and_fields_are_malformed_not_a_recursion():
    from bbverify.boundary import trusted_certificate

    cert = _zero_rollout(NEG, [[-0.0]], NEG, NEG)
    object.__setattr__(cert, "terminal", cert)  # a certificate that is its own terminal
    with pytest.raises(MalformedCertificate, match="nested deeper"):
        trusted_certificate(cert)
    loop: list = []
    loop.append(loop)
    cyclic = _zero_rollout(NEG, [[-0.0]], NEG, NEG)
    object.__setattr__(cyclic, "margins", loop)
    with pytest.raises(MalformedCertificate, match="nested deeper"):
        kernel.check(cyclic, _zero_problem())
