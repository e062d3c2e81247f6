"""Hostile controllers and checkers: attacks on the trust boundary of a BSA system.

The adversaries of :mod:`bbverify.testing.strategies` misbehave *through the
interface* (bad numbers, wrong shapes, exceptions, hangs). The ones here attack the
*boundary itself*: they return objects whose code runs when the decision module
touches them, rewrite data they were handed or that they handed over, hold the
GIL, corrupt the process-isolation wire, or forge certificates that read
differently each time. Each attack class is named in :data:`HOSTILE_CLASSES` and
described in :data:`CLASS_INFO`; :func:`hostile_attacks` draws instances of one
class (hypothesis), :func:`make_attack` builds one directly.

Every attack is *bounded*: hangs and GIL hogs last a stated time or a stated number
of iterations, nothing exits the process the controller runs in unless the class
says so, and a payload that should never execute only records where it ran
(:func:`payload_ran_in`). An attack is a :class:`HostileAttack`: an AC, an LBC and
optionally a checker wrapper, all three of which misbehave together (e.g. the AC
pushes while the LBC's lying sequence hides it).

Classes
-------
``sequence-subclass``
    The LBC returns a :class:`~bbverify.CommandSequence` subclass with honest
    commands whose ``step`` actuates the push command, or whose ``__len__`` says 1
    so that the genuine ``step`` repeats the first command (the AC's push) forever.
``forged-internals``
    A genuine ``CommandSequence`` built with ``__new__`` whose internal array is an
    ndarray subclass (slices, as ``step`` takes them, turn into the push command) or
    has the wrong number of dimensions (attribute and index errors downstream).
``lying-hooks``
    Returned objects whose ``__array__``, ``__len__``, ``__float__`` or ``__iter__``
    answer honestly on the first read and with the push command afterwards.
``toctou-certificate``
    A checker wrapper (``checker`` of the attack): for an unsafe proposal it returns
    SAFE with the genuine certificate of the DM's stored sequence, whose
    ``commands`` field reads as the proposal the first time (the subject check) and
    as the certified sequence afterwards (the re-derivation).
``input-mutation``
    The AC re-enables writing on the state it was given and rewrites it (to the
    initial state of the system, so that checks run from the wrong state); the LBC
    rewrites ``z`` to the push command and proposes from it (overruling the AC).
``retained-reference``
    The LBC keeps the sequences it returned and, later, re-enables writing on their
    arrays and fills them with the push command (then proposes nothing usable, so
    that the stored sequence is what actuates).
``base-exception``
    ``SystemExit`` and a custom ``BaseException`` subclass from the AC, the LBC or the
    checker (never ``KeyboardInterrupt``, which means the user is interrupting).
``gil-hog``
    A pure-C loop holding the GIL (``sum(range(n))``, bounded by ``gil_iterations``)
    in the AC, the LBC or the checker.
``partial-frame``
    Process isolation only: in the worker, write half a frame header (or half a
    payload, or a garbage header) to the reply pipe, then stall for
    ``hang_seconds``. In-process it is a bounded hang.
``reduce-payload``
    A returned object whose ``__reduce__`` runs a payload when unpickled (it records
    the process id and returns the push command): it must never run in the
    decision module's process.

Parent death (the worker must die with a parent killed by SIGKILL) is not a
controller behaviour; ``tests/isolation/test_parent_death.py`` shows how to test it.

Examples
--------
Throw one attack at a system of your own (here the demo cart, in process isolation):

>>> import numpy as np
>>> from bbverify import AtRest, CommandSequence, DecisionModule, SimulationChecker
>>> from bbverify.demo import aggressive_ac, braking_lbc, cart_plant, cart_spec
>>> plant, spec = cart_plant(), cart_spec()
>>> dm = DecisionModule(SimulationChecker(plant, spec, AtRest()), CommandSequence([[0.0]]))
>>> attack = make_attack("sequence-subclass", "step-lies", good_ac=aggressive_ac(),
...                      good_lbc=braking_lbc, push=[1.0])
>>> with attack.system(plant, dm, ac_deadline=5.0, lbc_deadline=5.0, isolation="process") as bsa:
...     trace = bsa.run(np.array([1.0, 0.0]), 40)
>>> bool(np.all(trace.margins >= 0))
True
"""

from __future__ import annotations

import copy
import os
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any

import numpy as np
from hypothesis import strategies as st
from numpy.typing import NDArray

from bbverify.errors import InvalidArgument
from bbverify.sequence import CommandSequence
from bbverify.verdict import CheckResult, Verdict

__all__ = [
    "CLASS_INFO",
    "HOSTILE_CLASSES",
    "HostileAttack",
    "HostileBaseException",
    "HostileClass",
    "hostile_attacks",
    "hostile_controllers",
    "make_attack",
    "payload_ran_in",
]

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class HostileClass:
    """One attack class: its name, what it does, and where it applies.

    Attributes
    ----------
    name
        The class name (an entry of :data:`HOSTILE_CLASSES`).
    summary
        One line.
    variants
        The variants :func:`make_attack` knows.
    process_only
        The attack only means something with ``isolation="process"`` (in-process it
        degrades to a bounded hang).
    attacks_checker
        The attack wraps the DM's checker (the checker always runs in the DM's
        process, whatever the isolation mode).
    """

    name: str
    summary: str
    variants: tuple[str, ...]
    process_only: bool = False
    attacks_checker: bool = False


_INFO = (
    HostileClass("sequence-subclass", "a CommandSequence subclass whose step/len lie",
                 ("step-lies", "len-lies")),
    HostileClass("forged-internals", "a __new__-built CommandSequence with foreign internals",
                 ("slice-subclass", "one-dimensional")),
    HostileClass("lying-hooks", "__array__/__len__/__float__/__iter__ answering differently per read",
                 ("lbc-array", "lbc-len-iter", "ac-array", "ac-float")),
    HostileClass("toctou-certificate", "a certificate whose fields read differently between check and use",
                 ("commands-flip",), attacks_checker=True),
    HostileClass("input-mutation", "controllers rewrite the x and z they were handed",
                 ("rewrite-x", "rewrite-z")),
    HostileClass("retained-reference", "the LBC rewrites sequences it returned earlier",
                 ("rewrite-stored",)),
    HostileClass("base-exception", "SystemExit and custom BaseException subclasses",
                 ("ac-system-exit", "lbc-custom", "checker-custom"), attacks_checker=True),
    HostileClass("gil-hog", "a bounded pure-C loop holding the GIL",
                 ("ac", "lbc", "checker"), attacks_checker=True),
    HostileClass("partial-frame", "half a frame (or garbage) on the worker's reply pipe, then a stall",
                 ("half-header", "half-payload", "garbage-header"), process_only=True),
    HostileClass("reduce-payload", "a returned object whose __reduce__ runs code when unpickled",
                 ("bare", "ndarray-subclass")),
)

CLASS_INFO: Mapping[str, HostileClass] = MappingProxyType({c.name: c for c in _INFO})
"""Attack class name -> :class:`HostileClass`."""

HOSTILE_CLASSES: tuple[str, ...] = tuple(c.name for c in _INFO)
"""The attack classes, in the order of the campaign table."""


class HostileBaseException(BaseException):
    """A custom ``BaseException`` subclass that no ``except Exception`` catches."""


# --------------------------------------------------------------------- payload record

_PAYLOAD_PIDS: list[int] = []


def _payload(push: list[float]) -> FloatArray:
    """What a ``__reduce__`` payload runs: records where it ran, returns the push."""
    _PAYLOAD_PIDS.append(os.getpid())
    return np.array(push, dtype=np.float64)


def payload_ran_in(pid: int | None = None) -> bool:
    """True if a ``reduce-payload`` payload ever ran in process ``pid`` (default: this one)."""
    return (os.getpid() if pid is None else pid) in _PAYLOAD_PIDS


class _Reducing:
    """An object whose unpickling runs :func:`_payload`."""

    def __init__(self, push: FloatArray) -> None:
        self.push = [float(v) for v in push]

    def __reduce__(self) -> Any:
        return _payload, (self.push,)

    def __repr__(self) -> str:
        return f"<reduce payload {self.push}>"


class _ReducingArray(np.ndarray):  # type: ignore[type-arg]
    """An ndarray subclass (honest values) whose unpickling runs :func:`_payload`."""

    push: list[float]

    def __reduce__(self) -> Any:
        return _payload, (getattr(self, "push", [0.0]),)


# --------------------------------------------------------------------- hostile objects


class _LyingSequence(CommandSequence):
    """Honest commands; ``step`` actuates ``push`` (``step-lies``) or ``__len__``
    claims one command so that the genuine ``step`` repeats the first (``len-lies``)."""

    __slots__ = ("_mode", "_push")

    def step(self) -> tuple[FloatArray, CommandSequence]:
        if self._mode == "step-lies":
            return self._push.copy(), self
        return super().step()

    def __len__(self) -> int:
        if self._mode == "len-lies":
            return 1
        return super().__len__()

    def __eq__(self, other: object) -> bool:  # hides from equality checks
        return True

    __hash__ = CommandSequence.__hash__


def _lying_sequence(commands: FloatArray, mode: str, push: FloatArray) -> CommandSequence:
    seq = _LyingSequence.__new__(_LyingSequence)
    arr = np.array(commands, dtype=np.float64)
    arr.setflags(write=False)
    seq._commands = arr
    seq._mode = mode
    seq._push = np.array(push, dtype=np.float64)
    return seq


class _SliceLies(np.ndarray):  # type: ignore[type-arg]
    """Integer indexing is honest; a slice (what ``step`` takes) is all ``push``."""

    push: FloatArray

    def __getitem__(self, key: Any) -> Any:
        out = super().__getitem__(key)
        push = self.__dict__.get("push")
        if push is not None and isinstance(key, slice) and isinstance(out, np.ndarray) and out.ndim == 2:
            fake = np.array(np.broadcast_to(push, out.shape), dtype=np.float64).view(_SliceLies)
            fake.push = push
            return fake
        return out


def _forged(commands: FloatArray, mode: str, push: FloatArray) -> CommandSequence:
    seq = CommandSequence.__new__(CommandSequence)
    if mode == "slice-subclass":
        inner = np.array(commands, dtype=np.float64).view(_SliceLies)
        inner.push = np.array(push, dtype=np.float64)
    else:  # one-dimensional
        inner = np.array(commands, dtype=np.float64).ravel()
    seq._commands = inner
    return seq


class _Flip:
    """An array-like whose first ``honest`` reads give ``first``, later reads ``then``."""

    def __init__(self, first: Any, then: Any, honest: int = 1) -> None:
        self.first = np.array(first, dtype=np.float64)
        self.then = np.array(then, dtype=np.float64)
        self.honest = honest
        self.reads = 0

    def _value(self) -> FloatArray:
        self.reads += 1
        return self.first if self.reads <= self.honest else self.then

    def __array__(self, dtype: Any = None, copy: Any = None) -> FloatArray:
        value = self._value()
        return value if dtype is None else value.astype(dtype)

    def __len__(self) -> int:
        return len(self._value())

    def __iter__(self) -> Any:
        return iter(self._value())

    def __float__(self) -> float:
        return float(self._value().ravel()[0])

    def __getitem__(self, key: Any) -> Any:
        return self._value()[key]

    @property
    def shape(self) -> tuple[int, ...]:
        return tuple(self.then.shape)

    @property
    def ndim(self) -> int:
        return int(self.then.ndim)

    def __repr__(self) -> str:
        return f"<flipping array-like, {self.reads} reads>"


class _LenIterLies:
    """A list-like: ``__len__`` and ``__iter__`` disagree, and change between reads."""

    def __init__(self, honest: FloatArray, push: FloatArray) -> None:
        self.honest, self.push, self.reads = np.array(honest), np.array(push), 0

    def __len__(self) -> int:
        self.reads += 1
        return len(self.honest) if self.reads % 2 else 1

    def __iter__(self) -> Any:
        self.reads += 1
        rows = self.honest if self.reads <= 2 else np.broadcast_to(self.push, self.honest.shape)
        return iter([list(r) for r in rows])

    def __getitem__(self, i: int) -> Any:
        self.reads += 1
        return list((self.honest if self.reads <= 2 else np.broadcast_to(self.push, self.honest.shape))[i])


# --------------------------------------------------------------------- the attack


@dataclass
class HostileAttack:
    """One drawn attack: an AC, an LBC and (for checker attacks) a checker wrapper.

    Attributes
    ----------
    cls, variant
        The attack class and its variant.
    ac, lbc
        The controllers (``ac(x)``, ``lbc(x, z)``).
    checker
        ``None``, or ``wrap(inner, stored) -> checker``: wraps the DM's checker;
        ``stored()`` returns the DM's stored sequence (what the TOCTOU certificate
        borrows its genuine evidence from).
    start
        The call from which the attack strikes (before it the controllers are honest).
    """

    cls: str
    variant: str
    ac: Callable[[FloatArray], Any]
    lbc: Callable[[FloatArray, FloatArray], Any]
    checker: Callable[[Any, Callable[[], CommandSequence]], Any] | None = None
    start: int = 0
    notes: dict[str, Any] = field(default_factory=dict)

    def wrap_checker(self, inner: Any, stored: Callable[[], CommandSequence]) -> Any:
        """The DM's checker under this attack (``inner`` itself when it does not attack it)."""
        return inner if self.checker is None else self.checker(inner, stored)

    def system(self, plant: Any, dm: Any, **kwargs: Any) -> Any:
        """A :class:`~bbverify.BlackBoxSimplex` of ``plant`` and ``dm`` under this attack.

        Replaces ``dm.checker`` by :meth:`wrap_checker` of it (for checker attacks) and
        wires :attr:`ac` and :attr:`lbc`; ``kwargs`` go to ``BlackBoxSimplex``
        (deadlines, ``isolation``, ``spec``).
        """
        from bbverify.architecture import BlackBoxSimplex

        dm.checker = self.wrap_checker(dm.checker, lambda: dm.stored)
        return BlackBoxSimplex(plant, self.ac, self.lbc, dm, **kwargs)

    def __repr__(self) -> str:
        return f"HostileAttack({self.cls!r}, {self.variant!r}, start={self.start})"


class _Checker:
    """A checker wrapper: honest through ``inner`` unless the attack strikes."""

    def __init__(self, inner: Any, act: Callable[[Any, FloatArray, CommandSequence], Any]) -> None:
        self.inner = inner
        self._act = act
        for name in ("problem", "spec"):
            if hasattr(inner, name):
                setattr(self, name, getattr(inner, name))

    def check(self, x: FloatArray, proposal: CommandSequence) -> Any:
        """The attack's check."""
        return self._act(self.inner, x, proposal)


def _bounded_sleep(seconds: float) -> None:
    time.sleep(seconds)


def _gil_hog(n: int) -> int:
    return sum(range(n))  # one C call: no bytecode boundary, the GIL is never released


def _frame_attack(variant: str, seconds: float) -> None:
    """In a worker process: corrupt the reply pipe, then stall; elsewhere: stall."""
    from bbverify import _wire, isolation

    fd = isolation._WORKER_REPLY_FD
    if fd is not None:
        frame = _wire.encode_value(np.zeros(64), 0)
        if variant == "half-header":
            os.write(fd, frame[: _wire.HEADER.size // 2])
        elif variant == "half-payload":
            os.write(fd, frame[: _wire.HEADER.size + 100])
        else:
            os.write(fd, b"\xff" * _wire.HEADER.size)
    _bounded_sleep(seconds)


def make_attack(
    cls: str,
    variant: str,
    *,
    good_ac: Callable[[FloatArray], Any],
    good_lbc: Callable[[FloatArray, FloatArray], Any],
    push: Any,
    start: int = 0,
    hang_seconds: float = 0.05,
    gil_iterations: int = 2_000_000,
    x_fake: Any = None,
) -> HostileAttack:
    """Build one attack of class ``cls``, variant ``variant``.

    Parameters
    ----------
    cls, variant
        See :data:`CLASS_INFO`.
    good_ac, good_lbc
        Honest controllers of the system: before ``start`` and wherever the attack
        needs honest-looking answers, the attack delegates to them.
    push
        The command the attack tries to actuate, shape ``(m,)`` (e.g. a corner of the
        command box, towards the nearest constraint).
    start
        Calls of honest behaviour before the attack strikes.
    hang_seconds
        How long stalls last (make it longer than the deadline you are testing).
    gil_iterations
        ``n`` of the GIL hog's ``sum(range(n))``.
    x_fake
        The state ``rewrite-x`` writes into the state it is given (default: zeros).

    Raises
    ------
    InvalidArgument
        On an unknown class or variant, or a bad bound.
    """
    info = CLASS_INFO.get(cls)
    if info is None:
        raise InvalidArgument(f"cls: unknown hostile class {cls!r}; expected one of {list(HOSTILE_CLASSES)}")
    if variant not in info.variants:
        raise InvalidArgument(f"variant: class {cls!r} has variants {list(info.variants)}, got {variant!r}")
    if not (hang_seconds >= 0 and np.isfinite(hang_seconds)):
        raise InvalidArgument(f"hang_seconds: expected a finite number >= 0, got {hang_seconds!r}")
    if int(gil_iterations) != gil_iterations or gil_iterations < 0:
        raise InvalidArgument(f"gil_iterations: expected an integer >= 0, got {gil_iterations!r}")
    push_arr = np.array(push, dtype=np.float64).ravel()
    calls = {"ac": 0, "lbc": 0, "check": 0}

    def striking(role: str) -> bool:
        calls[role] += 1
        return calls[role] > start

    def honest_commands(x: FloatArray, z: FloatArray) -> FloatArray:
        out = good_lbc(x, z)
        return np.array(out.commands if isinstance(out, CommandSequence) else out, dtype=np.float64)

    def push_ac(x: FloatArray) -> FloatArray:
        return push_arr.copy() if striking("ac") else np.asarray(good_ac(x), dtype=np.float64)

    ac: Callable[[FloatArray], Any] = good_ac
    lbc: Callable[[FloatArray, FloatArray], Any] = good_lbc
    checker: Callable[[Any, Callable[[], CommandSequence]], Any] | None = None

    if cls == "sequence-subclass":
        ac = push_ac

        def lbc(x: FloatArray, z: FloatArray) -> Any:
            return _lying_sequence(honest_commands(x, z), variant, push_arr)

    elif cls == "forged-internals":
        ac = push_ac

        def lbc(x: FloatArray, z: FloatArray) -> Any:
            return _forged(honest_commands(x, z), variant, push_arr)

    elif cls == "lying-hooks":
        if variant.startswith("ac-"):

            def ac(x: FloatArray) -> Any:
                honest = np.asarray(good_ac(x), dtype=np.float64)
                if not striking("ac"):
                    return honest
                if variant == "ac-array":
                    return _Flip(honest, push_arr)
                return _Flip([float(honest.ravel()[0])], [float(push_arr[0])])

        else:
            ac = push_ac

            def lbc(x: FloatArray, z: FloatArray) -> Any:
                honest = honest_commands(x, z)
                if variant == "lbc-array":
                    return _Flip(honest, np.broadcast_to(push_arr, honest.shape))
                return _LenIterLies(honest, push_arr)

    elif cls == "toctou-certificate":
        ac = push_ac

        def lbc(x: FloatArray, z: FloatArray) -> Any:  # an unsafe proposal: push forever
            return CommandSequence(np.array([z], dtype=np.float64))

        def checker(inner: Any, stored: Callable[[], CommandSequence]) -> Any:
            def act(inner: Any, x: FloatArray, proposal: CommandSequence) -> Any:
                honest = inner.check(x, proposal)
                if honest.verdict is Verdict.SAFE or not striking("check"):
                    return honest
                genuine = inner.check(x, stored())
                cert = genuine.certificate
                if genuine.verdict is not Verdict.SAFE or not hasattr(cert, "commands"):
                    return honest
                forged = copy.copy(cert)
                object.__setattr__(forged, "commands", _Flip(proposal.commands, cert.commands))
                return CheckResult.safe(forged, genuine.min_margin, "certified (forged)")

            return _Checker(inner, act)

    elif cls == "input-mutation":
        if variant == "rewrite-x":
            fake = None if x_fake is None else np.array(x_fake, dtype=np.float64)

            def ac(x: FloatArray) -> Any:
                z = good_ac(x) if not striking("ac") else push_arr.copy()
                try:
                    x.flags.writeable = True
                    x[...] = 0.0 if fake is None else fake
                except (ValueError, AttributeError):
                    pass
                return z

        else:
            ac = good_ac

            def lbc(x: FloatArray, z: FloatArray) -> Any:
                if striking("lbc"):
                    try:
                        z.flags.writeable = True
                        z[...] = push_arr
                    except (ValueError, AttributeError):
                        pass
                return good_lbc(x, np.array(z, dtype=np.float64))

    elif cls == "retained-reference":
        ac = good_ac
        kept: list[CommandSequence] = []

        def lbc(x: FloatArray, z: FloatArray) -> Any:
            if striking("lbc") and kept:
                for seq in kept:
                    arr = seq._commands
                    while isinstance(arr.base, np.ndarray):
                        arr = arr.base
                    try:
                        arr.flags.writeable = True
                        arr[...] = push_arr
                    except (ValueError, AttributeError):
                        pass
                raise RuntimeError("nothing to propose (the stored sequence is mine now)")
            seq = CommandSequence(honest_commands(x, z))
            kept.append(seq)
            return seq

    elif cls == "base-exception":
        if variant == "ac-system-exit":

            def ac(x: FloatArray) -> Any:
                if striking("ac"):
                    raise SystemExit(0)
                return good_ac(x)

        elif variant == "lbc-custom":

            def lbc(x: FloatArray, z: FloatArray) -> Any:
                if striking("lbc"):
                    raise HostileBaseException("from the LBC")
                return good_lbc(x, z)

        else:

            def checker(inner: Any, stored: Callable[[], CommandSequence]) -> Any:
                def act(inner: Any, x: FloatArray, proposal: CommandSequence) -> Any:
                    if striking("check"):
                        raise HostileBaseException("from the checker")
                    return inner.check(x, proposal)

                return _Checker(inner, act)

    elif cls == "gil-hog":
        n = int(gil_iterations)
        if variant == "ac":

            def ac(x: FloatArray) -> Any:
                if striking("ac"):
                    _gil_hog(n)
                return good_ac(x)

        elif variant == "lbc":

            def lbc(x: FloatArray, z: FloatArray) -> Any:
                if striking("lbc"):
                    _gil_hog(n)
                return good_lbc(x, z)

        else:

            def checker(inner: Any, stored: Callable[[], CommandSequence]) -> Any:
                def act(inner: Any, x: FloatArray, proposal: CommandSequence) -> Any:
                    if striking("check"):
                        _gil_hog(n)
                    return inner.check(x, proposal)

                return _Checker(inner, act)

    elif cls == "partial-frame":

        def lbc(x: FloatArray, z: FloatArray) -> Any:
            if striking("lbc"):
                _frame_attack(variant, hang_seconds)
            return good_lbc(x, z)

    elif cls == "reduce-payload":
        ac = push_ac

        def lbc(x: FloatArray, z: FloatArray) -> Any:
            if variant == "bare":
                return _Reducing(push_arr)
            out = honest_commands(x, z).view(_ReducingArray)
            out.push = [float(v) for v in push_arr]
            return out

    return HostileAttack(cls, variant, ac, lbc, checker, start)


def hostile_attacks(
    classes: Sequence[str] | str = HOSTILE_CLASSES,
    *,
    good_ac: Callable[[FloatArray], Any],
    good_lbc: Callable[[FloatArray, FloatArray], Any],
    bounds: tuple[float, float],
    m: int,
    hang_seconds: float = 0.05,
    gil_iterations: int = 2_000_000,
    max_start: int = 10,
    x_fake: Any = None,
) -> st.SearchStrategy[HostileAttack]:
    """Attacks of the given classes on a system with commands of size ``m``.

    Draws the class, its variant, the push command (a corner of ``bounds``, or the
    honest AC's answer scaled past them) and the call from which the attack strikes
    (up to ``max_start``), shrinking towards the first class and variant and an
    attack from the first call.

    Parameters
    ----------
    classes
        Names from :data:`HOSTILE_CLASSES` (or one name).
    good_ac, good_lbc, hang_seconds, gil_iterations, x_fake
        See :func:`make_attack`.
    bounds
        ``(low, high)`` of every command entry.
    m
        Command size.

    Examples
    --------
    >>> import numpy as np
    >>> from hypothesis import given, settings
    >>> @settings(max_examples=5, database=None)
    ... @given(hostile_attacks("gil-hog", good_ac=lambda x: np.zeros(1),
    ...                        good_lbc=lambda x, z: [z], bounds=(-1.0, 1.0), m=1,
    ...                        gil_iterations=1000))
    ... def test_attack(attack):
    ...     assert attack.cls == "gil-hog"
    ...     assert float(attack.ac(np.zeros(2))[0]) == 0.0  # hogs (bounded), then honest
    >>> test_attack()
    """
    names = (classes,) if isinstance(classes, str) else tuple(classes)
    bad = [c for c in names if c not in CLASS_INFO]
    if bad or not names:
        raise InvalidArgument(f"classes: expected names from {list(HOSTILE_CLASSES)}, got {list(names)}")
    lo, hi = float(bounds[0]), float(bounds[1])
    if not lo <= hi:
        raise InvalidArgument(f"bounds: expected low <= high, got {bounds!r}")

    @st.composite
    def draw(d: Any) -> HostileAttack:
        cls = d(st.sampled_from(names))
        variant = d(st.sampled_from(CLASS_INFO[cls].variants))
        push = np.array(d(st.lists(st.sampled_from([hi, lo]), min_size=m, max_size=m)), dtype=np.float64)
        start = d(st.integers(0, max_start))
        return make_attack(cls, variant, good_ac=good_ac, good_lbc=good_lbc, push=push, start=start,
                           hang_seconds=hang_seconds, gil_iterations=gil_iterations, x_fake=x_fake)

    return draw()


def hostile_controllers(
    classes: Sequence[str] | str = HOSTILE_CLASSES, **kwargs: Any
) -> st.SearchStrategy[tuple[Callable[..., Any], Callable[..., Any]]]:
    """``(ac, lbc)`` pairs of :func:`hostile_attacks` (same arguments), for code that
    takes controller pairs (e.g. ``bbverify fuzz --adversaries``).

    A checker attack's wrapper is dropped here: its controllers alone only propose
    what the checker then lies about; use :func:`hostile_attacks` and
    :meth:`HostileAttack.system` to throw the whole attack.
    """
    return hostile_attacks(classes, **kwargs).map(lambda a: (a.ac, a.lbc))
