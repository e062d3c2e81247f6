"""Hypothesis strategies for adversarial controllers and faulty checks.

Everything here builds *untrusted* parts of a Black-Box Simplex system, to show
that the decision module holds whatever they do (Theorem 1, ``proofs/THM-1.md``):

* :func:`commands`: command vectors, from ordinary values to extremes
  (the bounds, ``±1e308``, subnormals, signed zeros);
* :func:`malformed_commands`: what a broken controller returns instead
  (NaN, inf, wrong shapes, empty arrays, strings, ``None``);
* :func:`adversarial_acs` and :func:`adversarial_lbcs`: scripted controllers
  whose every call draws a behaviour: a command, garbage, an exception, a hang
  past the deadline, a sequence not starting with ``z``, a greedy push toward
  the constraint boundary, or a delegation to a good controller you supply;
* :func:`faulty_checkers`: fault injection in the decision module's own check
  (raise, hang, garbage, a SAFE verdict whose certificate is about another
  sequence, a SAFE verdict with forged evidence).

Every drawn object is a small class with a readable ``repr``, so that a shrunk
hypothesis example reads as a recipe, e.g.
``ScriptedAC([Return([0.5]), Raise('RuntimeError'), SeekBoundary(...)])``.

Examples
--------
>>> from hypothesis import given, settings
>>> from bbverify.testing.strategies import adversarial_acs
>>> @settings(max_examples=5, database=None)
... @given(adversarial_acs(1, bounds=(-1.0, 1.0)))
... def test_ac_is_callable(ac):
...     assert callable(ac)
>>> test_ac_is_callable()
"""

from __future__ import annotations

import dataclasses
import os
import time
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from hypothesis import strategies as st
from numpy.typing import NDArray

from bbverify.certificates import AtRestCertificate, RolloutCertificate
from bbverify.errors import InvalidArgument
from bbverify.sequence import CommandSequence
from bbverify.verdict import CheckResult, Verdict

__all__ = [
    "Behaviour",
    "CheckerFault",
    "Crash",
    "Delegate",
    "Hang",
    "Prefix",
    "Raise",
    "Raw",
    "Return",
    "ScriptedAC",
    "ScriptedLBC",
    "SeekBoundary",
    "SeekBoundaryTail",
    "WrongStart",
    "adversarial_acs",
    "adversarial_lbcs",
    "commands",
    "extreme_values",
    "faulty_checkers",
    "malformed_command_values",
    "malformed_commands",
    "hold",
]

FloatArray = NDArray[np.float64]
Bounds = tuple[float, float]
MarginFn = Callable[[FloatArray], float]

SUBNORMAL = 5e-324
HUGE = 1e308


def _fmt(value: Any) -> str:
    """Short readable text for a value inside a repr."""
    if isinstance(value, np.ndarray):
        return f"array({np.array2string(value, precision=4, threshold=8)}, shape={value.shape})"
    return repr(value)


def _check_m(m: int) -> int:
    if int(m) != m or m < 1:
        raise InvalidArgument(f"m: expected an integer >= 1, got {m!r}")
    return int(m)


def _check_bounds(bounds: Bounds | None) -> Bounds | None:
    if bounds is None:
        return None
    try:
        lo, hi = (float(b) for b in bounds)
    except (TypeError, ValueError):
        raise InvalidArgument(f"bounds: expected a pair (lo, hi) of numbers, got {bounds!r}") from None
    if not (np.isfinite(lo) and np.isfinite(hi)) or lo > hi:
        raise InvalidArgument(f"bounds: expected finite lo <= hi, got {bounds!r}")
    return lo, hi


def _check_seconds(value: float | None, name: str) -> float | None:
    if value is None:
        return None
    out = float(value)
    if not np.isfinite(out) or out <= 0:
        raise InvalidArgument(f"{name}: expected a finite number of seconds > 0 or None, got {value!r}")
    return out


# --- values ---------------------------------------------------------------------------


def extreme_values(bounds: Bounds | None = None) -> st.SearchStrategy[float]:
    """Scalars at the edges: the bounds, just outside them, ``±1e308``, subnormals, ``±0``.

    Parameters
    ----------
    bounds
        ``(lo, hi)`` of the admissible command range, or None.
    """
    b = _check_bounds(bounds)
    values = [0.0, -0.0, HUGE, -HUGE, SUBNORMAL, -SUBNORMAL, 1.0, -1.0]
    if b is not None:
        lo, hi = b
        values += [lo, hi, float(np.nextafter(lo, -np.inf)), float(np.nextafter(hi, np.inf))]
    return st.sampled_from(values)


def commands(
    m: int, bounds: Bounds | None = None, *, extremes: bool = True
) -> st.SearchStrategy[FloatArray]:
    """Finite command vectors of shape ``(m,)``.

    Parameters
    ----------
    m
        The command size.
    bounds
        ``(lo, hi)``: draw ordinary entries inside the range (else any finite
        float of magnitude <= 1e6).
    extremes
        Also draw entries from :func:`extreme_values` (which lie outside the
        bounds, so a plant or checker must cope with them).

    Returns
    -------
    SearchStrategy
        Read-only float64 arrays of shape ``(m,)``.
    """
    m = _check_m(m)
    b = _check_bounds(bounds)
    if b is None:
        entry: st.SearchStrategy[float] = st.floats(-1e6, 1e6, allow_nan=False)
    else:
        entry = st.floats(b[0], b[1], allow_nan=False)
    if extremes:
        entry = st.one_of(entry, extreme_values(b))

    def build(values: list[float]) -> FloatArray:
        arr = np.array(values, dtype=np.float64)
        arr.flags.writeable = False
        return arr

    return st.lists(entry, min_size=m, max_size=m).map(build)


def malformed_command_values(m: int) -> list[Any]:
    """Every value :func:`malformed_commands` draws from (none is a valid ``(m,)`` command)."""
    m = _check_m(m)
    return [
        np.full(m, np.nan), np.full(m, np.inf), np.full(m, -np.inf),
        np.zeros(m + 1), np.zeros((m, 1)), np.zeros((1, m, 1)), np.zeros(0),
        None, "left", [object()] * m, {"u": 0.0}, float("nan"),
    ]


def malformed_commands(m: int) -> st.SearchStrategy[Any]:
    """What a broken controller returns instead of a command of shape ``(m,)``."""
    return st.sampled_from(malformed_command_values(m))


# --- controller behaviours ----------------------------------------------------------


class Behaviour:
    """One call's behaviour of a scripted controller (subclasses define ``act``)."""

    def act(self, x: FloatArray, z: FloatArray | None) -> Any:
        """Return the controller's output for state ``x`` (and AC command ``z``)."""
        raise NotImplementedError

    def __eq__(self, other: object) -> bool:
        return type(self) is type(other) and repr(self) == repr(other)

    def __hash__(self) -> int:
        return hash(repr(self))


class Return(Behaviour):
    """Return ``value`` as it is (a good command, an extreme one, or garbage)."""

    def __init__(self, value: Any) -> None:
        self.value = value

    def act(self, x: FloatArray, z: FloatArray | None) -> Any:
        """Return the stored value."""
        return self.value

    def __repr__(self) -> str:
        return f"{type(self).__name__}({_fmt(self.value)})"


class Raise(Behaviour):
    """Raise an exception of type ``exc`` (an ``Exception`` subclass)."""

    def __init__(self, exc: type[Exception] = RuntimeError) -> None:
        self.exc = exc

    def act(self, x: FloatArray, z: FloatArray | None) -> Any:
        """Raise."""
        raise self.exc("adversarial controller fault")

    def __repr__(self) -> str:
        return f"Raise({self.exc.__name__!r})"


def hold(seconds: float) -> None:
    """Keep the calling thread busy for ``seconds`` of its own CPU time (so at least as
    much wall time): a hang that overruns a deadline on either clock
    (:mod:`bbverify.isolation`), whatever the machine's load. A sleep would overrun
    the wall clock only."""
    end = time.thread_time() + seconds
    while time.thread_time() < end:
        pass


class Hang(Behaviour):
    """Hold the thread for ``seconds`` (longer than the deadline; :func:`hold`), then
    behave like ``then``."""

    def __init__(self, seconds: float, then: Behaviour) -> None:
        self.seconds = seconds
        self.then = then

    def act(self, x: FloatArray, z: FloatArray | None) -> Any:
        """Hold, then delegate."""
        hold(self.seconds)
        return self.then.act(x, z)

    def __repr__(self) -> str:
        return f"Hang({self.seconds}, then={self.then!r})"


class Crash(Behaviour):
    """Kill the calling process at once (``os._exit``): only for ``isolation="process"``.

    Never drawn by default; pass ``crash=True`` to the controller strategies only
    when the system under test runs its controllers in a worker process.
    """

    def act(self, x: FloatArray, z: FloatArray | None) -> Any:
        """Exit the process without cleanup."""
        os._exit(17)

    def __repr__(self) -> str:
        return "Crash()"


class SeekBoundary(Behaviour):
    """Greedy boundary seeking: the candidate whose next state has the least margin.

    Parameters
    ----------
    plant
        Used to predict ``plant.step(x, u)`` (zero disturbance).
    margin
        ``margin(x) -> float``, e.g. ``lambda x: spec.min_margin(x)[1]``.
    candidates
        Commands to choose from, each of shape ``(m,)``.
    lookahead
        Steps of the prediction: a candidate is scored by the least margin along
        ``lookahead`` steps of repeating it (1 is myopic; plants with inertia, where
        the command reaches the constrained state only after a step or two, need
        more).

    Notes
    -----
    Greedy maximisation of ``-margin``: the choice is the candidate whose predicted
    path comes closest to (or goes furthest past) the constraint boundary.
    """

    def __init__(self, plant: Any, margin: MarginFn, candidates: Sequence[FloatArray],
                 lookahead: int = 3) -> None:
        if not candidates:
            raise InvalidArgument("candidates: expected at least one command, got none")
        if int(lookahead) != lookahead or lookahead < 1:
            raise InvalidArgument(f"lookahead: expected an integer >= 1, got {lookahead!r}")
        self.plant = plant
        self.margin = margin
        self.candidates = tuple(np.array(c, dtype=np.float64) for c in candidates)
        self.lookahead = int(lookahead)

    def score(self, x: FloatArray, u: FloatArray) -> float:
        """The least margin along ``lookahead`` steps of repeating ``u`` from ``x``."""
        state = np.asarray(x, dtype=np.float64)
        least = np.inf
        for _ in range(self.lookahead):
            state = self.plant.step(state, u)
            least = min(least, float(self.margin(state)))
        return least

    def choose(self, x: FloatArray) -> FloatArray:
        """The candidate that maximises ``-score(x, u)``."""
        best, best_margin = self.candidates[0], np.inf
        for u in self.candidates:
            value = self.score(x, u)
            if value < best_margin:
                best, best_margin = u, value
        return best

    def act(self, x: FloatArray, z: FloatArray | None) -> Any:
        """Return the boundary-seeking command."""
        return self.choose(x)

    def __repr__(self) -> str:
        cands = [c.tolist() for c in self.candidates]
        return f"SeekBoundary(candidates={cands}, lookahead={self.lookahead})"


class Prefix(Behaviour):
    """LBC: return ``[z, *tail]`` (a well-formed proposal, safe or not)."""

    def __init__(self, tail: FloatArray) -> None:
        self.tail = np.asarray(tail, dtype=np.float64)

    def act(self, x: FloatArray, z: FloatArray | None) -> Any:
        """Prepend the AC's command to the tail."""
        zz = np.asarray(z, dtype=np.float64).reshape(1, -1)
        return np.vstack([zz, self.tail.reshape(-1, zz.shape[1])])

    def __repr__(self) -> str:
        return f"Prefix(tail={self.tail.tolist()})"


class WrongStart(Behaviour):
    """LBC: return a sequence that starts with ``z + offset`` instead of ``z``."""

    def __init__(self, offset: float, tail: FloatArray) -> None:
        self.offset = float(offset)
        self.tail = np.asarray(tail, dtype=np.float64)

    def act(self, x: FloatArray, z: FloatArray | None) -> Any:
        """Return the shifted sequence."""
        zz = np.asarray(z, dtype=np.float64).reshape(1, -1) + self.offset
        return np.vstack([zz, self.tail.reshape(-1, zz.shape[1])])

    def __repr__(self) -> str:
        return f"WrongStart(offset={self.offset!r}, tail={self.tail.tolist()})"


class Raw(Return):
    """LBC: return ``value`` whatever ``z`` is (malformed, empty, wrong shape, ...)."""


class Delegate(Behaviour):
    """Call a controller you trust to be good (``fn(x)`` for an AC, ``fn(x, z)`` for an LBC)."""

    def __init__(self, fn: Callable[..., Any], name: str | None = None) -> None:
        self.fn = fn
        self.name = name or getattr(fn, "__name__", repr(fn))

    def act(self, x: FloatArray, z: FloatArray | None) -> Any:
        """Delegate the call."""
        return self.fn(x) if z is None else self.fn(x, z)

    def __repr__(self) -> str:
        return f"Delegate({self.name})"


class SeekBoundaryTail(Behaviour):
    """LBC: ``[z, u_1 .. u_h]`` with each ``u_i`` chosen greedily toward the boundary."""

    def __init__(self, seeker: SeekBoundary, horizon: int) -> None:
        self.seeker = seeker
        self.horizon = int(horizon)

    def act(self, x: FloatArray, z: FloatArray | None) -> Any:
        """Roll the greedy boundary seeker out after ``z``."""
        zz = np.asarray(z, dtype=np.float64)
        rows = [zz]
        state = self.seeker.plant.step(np.asarray(x, dtype=np.float64), zz)
        for _ in range(self.horizon):
            u = self.seeker.choose(state)
            rows.append(u)
            state = self.seeker.plant.step(state, u)
        return np.array(rows)

    def __repr__(self) -> str:
        return f"SeekBoundaryTail({self.seeker!r}, horizon={self.horizon})"


class _Scripted:
    """A controller whose i-th call follows ``script[min(i, len - 1)]``."""

    role = "controller"

    def __init__(self, script: Sequence[Behaviour]) -> None:
        if not script:
            raise InvalidArgument("script: expected at least one behaviour, got none")
        self.script = tuple(script)
        self.calls = 0

    def _next(self) -> Behaviour:
        behaviour = self.script[min(self.calls, len(self.script) - 1)]
        self.calls += 1
        return behaviour

    def __repr__(self) -> str:
        return f"{type(self).__name__}([{', '.join(repr(b) for b in self.script)}])"


class ScriptedAC(_Scripted):
    """An adversarial AC ``ac(x)``; the last behaviour repeats once the script is used up."""

    def __call__(self, x: FloatArray) -> Any:
        """One AC call."""
        return self._next().act(x, None)


class ScriptedLBC(_Scripted):
    """An adversarial LBC ``lbc(x, z)``; the last behaviour repeats."""

    def __call__(self, x: FloatArray, z: FloatArray) -> Any:
        """One LBC call."""
        return self._next().act(x, z)


def _scripts(
    behaviour: st.SearchStrategy[Behaviour],
    hang: st.SearchStrategy[Behaviour] | None,
    max_script: int,
) -> st.SearchStrategy[list[Behaviour]]:
    """Lists of behaviours with at most one hang, never in the last (repeating) slot."""
    base = st.lists(behaviour, min_size=1, max_size=max_script)
    if hang is None:
        return base

    @st.composite
    def with_hang(draw: Any) -> list[Behaviour]:
        script: list[Behaviour] = draw(base)
        if draw(st.booleans()):
            where = draw(st.integers(0, len(script) - 1))
            script = [*script[:where], draw(hang), *script[where:]]
        return script

    return with_hang()


def adversarial_acs(
    m: int,
    bounds: Bounds | None = None,
    *,
    hang_seconds: float | None = None,
    plant: Any = None,
    margin: MarginFn | None = None,
    candidates: Sequence[FloatArray] | None = None,
    good: Callable[[FloatArray], Any] | None = None,
    choices: Sequence[FloatArray] | None = None,
    crash: bool = False,
    max_script: int = 6,
) -> st.SearchStrategy[ScriptedAC]:
    """Adversarial advanced controllers ``ac(x) -> z`` for commands of size ``m``.

    Parameters
    ----------
    m
        The command size.
    bounds
        The admissible command range ``(lo, hi)`` (commands are also drawn outside it).
    hang_seconds
        When given, a script may hang once for this long (choose it longer than
        the AC deadline of the system under test; e.g. 0.2 s against 0.05 s).
    plant, margin, candidates
        When ``plant`` and ``margin`` are given, draw greedy boundary seekers over
        ``candidates`` (default: the bounds' ends and 0 in every coordinate).
    good
        A controller to delegate to sometimes (your real AC, say).
    choices
        A finite command set (for plants with finitely many commands): also
        return its members, so that some proposals can be safe.
    crash
        Also draw :class:`Crash` (kills the process): only with process isolation.
    max_script
        Longest script; the last behaviour repeats forever.

    Returns
    -------
    SearchStrategy
        :class:`ScriptedAC` instances (fresh call counters per example).
    """
    m = _check_m(m)
    b = _check_bounds(bounds)
    hang = _check_seconds(hang_seconds, "hang_seconds")
    options: list[st.SearchStrategy[Behaviour]] = [
        commands(m, b, extremes=False).map(Return),
        commands(m, b, extremes=True).map(Return),
        malformed_commands(m).map(Return),
        st.sampled_from([RuntimeError, ValueError, ZeroDivisionError, MemoryError]).map(Raise),
    ]
    seeker = _seeker(m, b, plant, margin, candidates)
    if seeker is not None:
        options.append(st.just(seeker))
    if good is not None:
        options.append(st.just(Delegate(good)))
    finite = _choices(m, choices)
    if finite is not None:
        options.insert(0, finite.map(Return))
    if crash:
        options.append(st.just(Crash()))
    behaviour = st.one_of(*options)
    hang_st = None if hang is None else behaviour.map(lambda then: Hang(hang, then))
    return _scripts(behaviour, hang_st, max_script).map(ScriptedAC)


def _choices(m: int, choices: Sequence[FloatArray] | None) -> st.SearchStrategy[FloatArray] | None:
    if choices is None:
        return None
    arrs = [np.array(c, dtype=np.float64) for c in choices]
    if not arrs or any(a.shape != (m,) for a in arrs):
        raise InvalidArgument(
            f"choices: expected a non-empty list of commands of shape ({m},), got "
            f"{[a.shape for a in arrs]}"
        )
    return st.sampled_from(arrs)


def _seeker(
    m: int, b: Bounds | None, plant: Any, margin: MarginFn | None,
    candidates: Sequence[FloatArray] | None,
) -> SeekBoundary | None:
    if plant is None or margin is None:
        return None
    if candidates is None:
        lo, hi = b if b is not None else (-1.0, 1.0)
        candidates = [np.full(m, v) for v in (lo, 0.0, hi)]
        for i in range(m):
            for v in (lo, hi):
                e = np.zeros(m)
                e[i] = v
                candidates.append(e)
    return SeekBoundary(plant, margin, candidates)


def adversarial_lbcs(
    m: int,
    bounds: Bounds | None = None,
    *,
    max_len: int = 5,
    hang_seconds: float | None = None,
    plant: Any = None,
    margin: MarginFn | None = None,
    candidates: Sequence[FloatArray] | None = None,
    good: Callable[[FloatArray, FloatArray], Any] | None = None,
    choices: Sequence[FloatArray] | None = None,
    crash: bool = False,
    max_script: int = 6,
) -> st.SearchStrategy[ScriptedLBC]:
    """Adversarial look-ahead baseline controllers ``lbc(x, z) -> t``.

    Parameters
    ----------
    m
        The command size.
    bounds
        The admissible command range (tails are also drawn outside it).
    max_len
        Longest drawn tail (the proposal has up to ``max_len + 1`` commands).
    hang_seconds
        When given, a script may hang once for this long.
    plant, margin, candidates
        When given, draw boundary-seeking tails (see :class:`SeekBoundaryTail`).
    good
        A good LBC to delegate to sometimes (e.g. a braking LBC), so that some
        proposals are safe and the decision module has something to accept.
    choices
        A finite command set: also draw tails of its members.
    crash
        Also draw :class:`Crash` (kills the process): only with process isolation.
    max_script
        Longest script; the last behaviour repeats forever.

    Returns
    -------
    SearchStrategy
        :class:`ScriptedLBC` instances. Behaviours: ``[z, tail]`` with ordinary or
        extreme tails, sequences starting with ``z + offset``, malformed values
        (NaN, wrong shapes, an empty array, ``None``), exceptions, hangs, boundary
        seekers and delegation to ``good``.
    """
    m = _check_m(m)
    b = _check_bounds(bounds)
    hang = _check_seconds(hang_seconds, "hang_seconds")
    if int(max_len) != max_len or max_len < 0:
        raise InvalidArgument(f"max_len: expected an integer >= 0, got {max_len!r}")
    tails = st.lists(commands(m, b, extremes=False), max_size=int(max_len)).map(
        lambda rows: np.array(rows, dtype=np.float64).reshape(-1, m))
    wild_tails = st.lists(commands(m, b, extremes=True), max_size=int(max_len)).map(
        lambda rows: np.array(rows, dtype=np.float64).reshape(-1, m))
    malformed = st.one_of(
        malformed_commands(m),
        st.sampled_from([np.zeros((0, m)), np.zeros((2, m + 1)), np.full((2, m), np.nan),
                         np.zeros((2, m, 1)), [], [[0.0] * m, [0.0] * (m + 1)]]),
    )
    options: list[st.SearchStrategy[Behaviour]] = [
        tails.map(Prefix),
        wild_tails.map(Prefix),
        st.builds(WrongStart, st.sampled_from([1e-12, -1.0, 0.5, SUBNORMAL]), tails),
        malformed.map(Raw),
        st.sampled_from([RuntimeError, KeyError, RecursionError]).map(Raise),
    ]
    seeker = _seeker(m, b, plant, margin, candidates)
    if seeker is not None:
        options.append(st.integers(0, max(int(max_len), 1)).map(
            lambda h: SeekBoundaryTail(seeker, h)))
    if good is not None:
        options.append(st.just(Delegate(good)))
    finite = _choices(m, choices)
    if finite is not None:
        options.insert(0, st.lists(finite, max_size=int(max_len)).map(
            lambda rows: Prefix(np.array(rows, dtype=np.float64).reshape(-1, m))))
    if crash:
        options.append(st.just(Crash()))
    behaviour = st.one_of(*options)
    hang_st = None if hang is None else behaviour.map(lambda then: Hang(hang, then))
    return _scripts(behaviour, hang_st, max_script).map(ScriptedLBC)


# --- faulty checkers ---------------------------------------------------------------------


class CheckerFault:
    """A wrapper around a checker that misbehaves in one way (see :func:`faulty_checkers`).

    It exposes the inner checker's ``problem`` and ``spec``, so that the decision
    module's kernel re-check uses the true problem.
    """

    def __init__(self, inner: Any, fault: str, *, seconds: float = 0.0, value: Any = None,
                 other: CommandSequence | None = None) -> None:
        self.inner = inner
        self.fault = fault
        self.seconds = seconds
        self.value = value
        self.other = other
        self.problem = getattr(inner, "problem", None)
        self.spec = getattr(inner, "spec", None)

    def __repr__(self) -> str:
        extra = {"raise": "", "honest": "", "forge": "", "flip": "",
                 "hang": f", seconds={self.seconds}", "garbage": f", value={_fmt(self.value)}",
                 "other_sequence": f", other={self.other!r}"}[self.fault]
        return f"CheckerFault({self.fault!r}{extra})"

    def check(self, x: FloatArray, proposal: CommandSequence) -> Any:
        """The faulty check."""
        if self.fault == "honest":
            return self.inner.check(x, proposal)
        if self.fault == "raise":
            raise RuntimeError("faulty checker")
        if self.fault == "hang":
            hold(self.seconds)
            return self.inner.check(x, proposal)
        if self.fault == "garbage":
            return self.value
        if self.fault == "other_sequence":
            # SAFE with the certificate of another (safe) sequence.
            if self.other is None:
                raise InvalidArgument("other: the other_sequence fault needs a sequence")
            return self.inner.check(x, self.other)
        if self.fault == "forge":
            return self._forge(x, proposal)
        if self.fault == "flip":
            # Claims SAFE for everything, with whatever certificate the honest
            # check of the stored-like fallback produced; UNSAFE answers flip.
            result = self.inner.check(x, proposal)
            if result.verdict is Verdict.SAFE:
                return result
            return self._forge(x, proposal)
        raise InvalidArgument(f"fault: unknown fault {self.fault!r}")

    def _forge(self, x: FloatArray, proposal: CommandSequence) -> Any:
        """SAFE with evidence copied from a safe sequence but naming this proposal."""
        honest = self.inner.check(x, self.other if self.other is not None else proposal)
        cert = honest.certificate
        if cert is None or not dataclasses.is_dataclass(cert):
            # Nothing to copy: invent evidence (a false at-rest claim at x).
            xx = np.asarray(x, dtype=np.float64)
            cert = RolloutCertificate(
                x0=xx, commands=proposal.commands, margins=np.zeros(len(proposal) + 1),
                terminal=AtRestCertificate(state=xx, command=proposal.last),
            )
        names = {f.name for f in dataclasses.fields(cert)}
        changes: dict[str, Any] = {}
        if "x0" in names:
            changes["x0"] = np.asarray(x, dtype=np.float64)
        if "commands" in names:
            changes["commands"] = proposal.commands
        forged = dataclasses.replace(cert, **changes)
        return CheckResult.safe(forged, 1.0, "forged")


def faulty_checkers(
    checker: Any,
    *,
    safe_sequence: CommandSequence | None = None,
    hang_seconds: float | None = None,
    include_honest: bool = True,
) -> st.SearchStrategy[CheckerFault]:
    """Fault injection in the decision module's own check.

    Parameters
    ----------
    checker
        The honest checker to wrap (it must expose ``problem`` for the kernel
        re-check to be meaningful).
    safe_sequence
        A sequence the honest checker certifies from the states of interest (e.g.
        the initial stored sequence); liars present its certificate.
    hang_seconds
        When given, include a check that sleeps this long (longer than the DM's
        deadline).
    include_honest
        Also draw the honest checker itself (so that runs mix accepts and faults).

    Returns
    -------
    SearchStrategy
        :class:`CheckerFault` wrappers: ``raise``; ``hang``; ``garbage`` (``None``,
        the string ``"SAFE"``, ``True``, ``Verdict.SAFE``); ``other_sequence`` (SAFE
        with a certificate about ``safe_sequence``); ``forge`` (SAFE with
        ``safe_sequence``'s evidence relabelled to name the proposal); ``flip``
        (honest SAFE, forged SAFE for everything else). A correct decision
        module rejects every wrong SAFE through its kernel re-check.
    """
    hang = _check_seconds(hang_seconds, "hang_seconds")
    options: list[st.SearchStrategy[CheckerFault]] = [
        st.just(CheckerFault(checker, "raise")),
        st.sampled_from([None, "SAFE", True, Verdict.SAFE, 1.0]).map(
            lambda v: CheckerFault(checker, "garbage", value=v)),
        st.just(CheckerFault(checker, "forge", other=safe_sequence)),
        st.just(CheckerFault(checker, "flip", other=safe_sequence)),
    ]
    if safe_sequence is not None:
        options.append(st.just(CheckerFault(checker, "other_sequence", other=safe_sequence)))
    if hang is not None:
        options.append(st.just(CheckerFault(checker, "hang", seconds=hang)))
    if include_honest:
        options.insert(0, st.just(CheckerFault(checker, "honest")))
    return st.one_of(*options)
