"""Finite plants on which permanent safety is decidable exactly (THM-1, THM-2).

A :class:`FiniteSystem` has finitely many admissible states, a finite command set
``U`` and a finite disturbance set ``W``. On such a plant every notion of the paper's
section 2.2 is computable exactly:

* ``repeat_safe(u)``: the states from which repeating ``u`` forever stays
  admissible for every disturbance sequence (a greatest fixpoint);
* ``is_permanently_safe(x, s)``: the exact oracle for "``s`` is permanently safe
  from ``x``" (a set-valued rollout of the prefix, then ``repeat_safe``);
* ``permanently_safe_sequence(states)``: a shortest open-loop sequence that is
  permanently safe from every state of a set, or ``None`` when there is none
  (breadth-first search over sets of states);
* ``is_recoverable(x, u)``: the paper's recoverable command (for *every*
  disturbance, the next state has *some* permanently safe sequence), and
  ``is_uniformly_recoverable(x, u)`` (*one* sequence works for every disturbance).
  The two coincide for deterministic plants; see ``proofs/THM-2.md`` for why the
  distinction matters to Theorem 2.

The bridge to the architecture: :meth:`FiniteSystem.plant` (a
:class:`~bbverify.plant.FunctionPlant`), :class:`ExactChecker` (an *optimal*
checker: SAFE exactly for the permanently safe proposals, with a
:class:`FiniteInvariantCertificate` that the kernel re-checks), :class:`OptimalLBC`
and :func:`optimal_dm`. :func:`grid_double_integrator` builds the 1-D double
integrator between walls used by the Theorem 2 tests; :func:`fork_system` is the
four-state plant on which the paper's Theorem 2 fails once the plant has
disturbances.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np
from hypothesis import strategies as st
from numpy.typing import NDArray

from bbverify import kernel
from bbverify._validation import as_finite_array
from bbverify.certificates import Certificate, register_certificate
from bbverify.decision import DecisionModule
from bbverify.errors import DimensionMismatch, InvalidArgument, MalformedCertificate
from bbverify.kernel import Problem
from bbverify.plant import FunctionPlant, SafetySpec
from bbverify.sequence import CommandSequence
from bbverify.verdict import CheckResult, Counterexample

__all__ = [
    "ExactChecker",
    "FiniteInvariantCertificate",
    "FiniteSystem",
    "OptimalLBC",
    "RecoverableAC",
    "fork_system",
    "grid_double_integrator",
    "optimal_dm",
    "recoverable_acs",
]

FloatArray = NDArray[np.float64]
State = tuple[float, ...]
Command = tuple[float, ...]
Dist = tuple[float, ...]
Vector = Sequence[float] | NDArray[np.float64]


def _key(value: Any) -> tuple[float, ...]:
    """A hashable exact key of a vector (float values, ``-0.0`` read as ``0.0``)."""
    return tuple(float(v) + 0.0 for v in np.asarray(value, dtype=np.float64).ravel())


class FiniteSystem:
    """A plant with finitely many admissible states, commands and disturbances.

    Parameters
    ----------
    universe
        Every candidate state, each a tuple of numbers of length n. The admissible
        states are those of ``universe`` whose margins under ``spec`` are all >= 0.
    commands
        The finite command set U, each a tuple of length m.
    disturbances
        The finite disturbance set W, each a tuple of length d. Pass ``[()]`` for a
        deterministic plant (d = 0).
    f
        The dynamics ``f(x, u, w) -> x_next`` on tuples (it also receives read-only
        float arrays when called through :meth:`plant`, so write it with
        arithmetic, not table look-ups, when the plant is to run in the loop).
    spec
        The admissible states.
    name
        A short name for reprs and reports.

    Raises
    ------
    InvalidArgument
        If a set is empty, a disturbance set mixes lengths, or an admissible
        successor of an admissible state lies outside ``universe`` (the analysis
        would then be incomplete).

    Notes
    -----
    Successors outside the admissible set are kept as they are: they are
    inadmissible, so any sequence that can reach one is not permanently safe, and
    the analysis never needs to look past them.
    """

    def __init__(
        self,
        universe: Iterable[Sequence[float]],
        commands: Iterable[Sequence[float]],
        disturbances: Iterable[Sequence[float]],
        f: Callable[[Any, Any, Any], Any],
        spec: SafetySpec,
        name: str = "finite system",
    ) -> None:
        if not isinstance(spec, SafetySpec):
            raise InvalidArgument(f"spec: expected a SafetySpec, got {type(spec).__name__}")
        if not callable(f):
            raise InvalidArgument(f"f: expected a callable f(x, u, w), got {type(f).__name__}")
        self.name = str(name)
        self.spec = spec
        self._f = f
        self.commands: tuple[Command, ...] = tuple(dict.fromkeys(_key(u) for u in commands))
        self.disturbances: tuple[Dist, ...] = tuple(dict.fromkeys(_key(w) for w in disturbances))
        universe_keys = tuple(dict.fromkeys(_key(x) for x in universe))
        for label, items in (("universe", universe_keys), ("commands", self.commands),
                             ("disturbances", self.disturbances)):
            if not items:
                raise InvalidArgument(f"{label}: expected at least one element, got none")
            if len({len(v) for v in items}) != 1:
                raise InvalidArgument(f"{label}: expected elements of one length, got "
                                      f"lengths {sorted({len(v) for v in items})}")
        if len(self.commands[0]) == 0:
            raise InvalidArgument("commands: expected commands of length m >= 1, got length 0")
        self.state_dim = len(universe_keys[0])
        self.command_dim = len(self.commands[0])
        self.disturbance_dim = len(self.disturbances[0])
        self.states: frozenset[State] = frozenset(
            x for x in universe_keys if self._margin(x) >= 0.0
        )
        self._succ: dict[tuple[State, Command], frozenset[State]] = {}
        for x in self.states:
            for u in self.commands:
                succ = frozenset(self.f(x, u, w) for w in self.disturbances)
                self._succ[(x, u)] = succ
                stray = [y for y in succ if y not in self.states and self._margin(y) >= 0.0]
                if stray:
                    raise InvalidArgument(
                        f"universe: the admissible successor {stray[0]} of {x} under {u} is "
                        "not in the universe; enlarge the universe"
                    )
        self._repeat_safe: dict[Command, frozenset[State]] = {}

    # --- the plant ------------------------------------------------------------------

    def _margin(self, x: State) -> float:
        return self.spec.min_margin(np.array(x, dtype=np.float64))[1]

    def f(self, x: Vector, u: Vector, w: Vector) -> State:
        """The dynamics on tuples, as an exact key."""
        return _key(self._f(tuple(x), tuple(u), tuple(w)))

    def is_admissible(self, x: Vector) -> bool:
        """True iff ``x`` is an admissible state of this system."""
        return _key(x) in self.states

    def successors(self, x: Vector, u: Vector) -> frozenset[State]:
        """``{f(x, u, w) : w in W}``."""
        xk, uk = _key(x), _key(u)
        cached = self._succ.get((xk, uk))
        if cached is not None:
            return cached
        return frozenset(self.f(xk, uk, w) for w in self.disturbances)

    def post(self, states: Iterable[State], u: Vector) -> frozenset[State]:
        """Every successor of every state of ``states`` under ``u``."""
        out: set[State] = set()
        for x in states:
            out |= self.successors(x, u)
        return frozenset(out)

    @property
    def is_deterministic(self) -> bool:
        """True when W has one element."""
        return len(self.disturbances) == 1

    # --- exact permanent safety -------------------------------------------------------

    def repeat_safe(self, u: Vector) -> frozenset[State]:
        """States from which repeating ``u`` forever stays admissible for every w.

        Notes
        -----
        The greatest fixpoint ``R = {x admissible : post({x}, u) ⊆ R}``, computed
        by removing, until nothing changes, every state with a successor outside.
        """
        uk = _key(u)
        if uk not in self.commands:
            return frozenset()
        cached = self._repeat_safe.get(uk)
        if cached is not None:
            return cached
        alive = set(self.states)
        changed = True
        while changed:
            changed = False
            for x in list(alive):
                if not self._succ[(x, uk)] <= alive:
                    alive.discard(x)
                    changed = True
        result = frozenset(alive)
        self._repeat_safe[uk] = result
        return result

    def _commands_of(self, sequence: Any) -> tuple[Command, ...] | None:
        """The sequence's commands as keys, or None when one is not in U."""
        arr = sequence.commands if isinstance(sequence, CommandSequence) else np.asarray(
            sequence, dtype=np.float64)
        if arr.ndim != 2 or arr.shape[0] < 1 or arr.shape[1] != self.command_dim:
            return None
        keys = tuple(_key(u) for u in arr)
        return keys if all(u in self.commands for u in keys) else None

    def is_permanently_safe(self, x: Vector, sequence: Any) -> bool:
        """The exact oracle: is ``sequence`` permanently safe from ``x``?

        Parameters
        ----------
        x
            A state (tuple or array of length n).
        sequence
            A :class:`~bbverify.sequence.CommandSequence` or an array ``(k, m)``.
            A command outside U makes the answer False.

        Notes
        -----
        With ``B_0 = {x}`` and ``B_{i+1} = post(B_i, s[i])``, the sequence is
        permanently safe iff ``B_0 .. B_{k-1}`` are admissible and
        ``B_{k-1} ⊆ repeat_safe(s[k-1])`` (the last command repeats forever).
        """
        keys = self._commands_of(sequence)
        if keys is None:
            return False
        belief: frozenset[State] = frozenset([_key(x)])
        for u in keys[:-1]:
            if not belief <= self.states:
                return False
            belief = self.post(belief, u)
        return belief <= self.repeat_safe(keys[-1])

    def permanently_safe_sequence(
        self, states: Iterable[Vector], first: Vector | None = None
    ) -> tuple[Command, ...] | None:
        """A shortest sequence permanently safe from *every* state in ``states``.

        Parameters
        ----------
        states
            The possible current states (one state for a known state).
        first
            When given, only sequences starting with this command are considered.

        Returns
        -------
        tuple of commands or None
            None when no open-loop sequence (starting with ``first``) is
            permanently safe from all of ``states``.

        Notes
        -----
        Breadth-first search over sets of states ("beliefs"): a belief ``B``
        (all admissible) ends a sequence with last command ``u`` when
        ``B ⊆ repeat_safe(u)``; otherwise the search continues from
        ``post(B, u)``. It is complete: a permanently safe sequence whose
        beliefs repeat can be shortened by cutting the loop, so some such
        sequence visits each belief once, and there are finitely many beliefs.
        """
        root = frozenset(_key(x) for x in states)
        if not root or not root <= self.states:
            return None
        first_key = None if first is None else _key(first)
        if first_key is not None and first_key not in self.commands:
            return None
        queue: deque[tuple[frozenset[State], tuple[Command, ...]]] = deque([(root, ())])
        seen: set[frozenset[State]] = {root}
        while queue:
            belief, prefix = queue.popleft()
            options = self.commands
            if not prefix and first_key is not None:
                options = (first_key,)
            for u in options:
                if belief <= self.repeat_safe(u):
                    return (*prefix, u)
            for u in options:
                nxt = self.post(belief, u)
                if nxt <= self.states and nxt not in seen:
                    seen.add(nxt)
                    queue.append((nxt, (*prefix, u)))
        return None

    def has_permanently_safe_sequence(self, x: Vector) -> bool:
        """True iff some sequence is permanently safe from ``x``."""
        return self.permanently_safe_sequence([x]) is not None

    def is_recoverable(self, x: Vector, u: Vector) -> bool:
        """The paper's recoverable command (Mehmood et al., section 2.2).

        For every disturbance w, ``f(x, u, w)`` has *some* permanently safe
        sequence (the sequence may depend on w).
        """
        if _key(u) not in self.commands:
            return False
        return all(self.has_permanently_safe_sequence(y) for y in self.successors(x, u))

    def is_uniformly_recoverable(self, x: Vector, u: Vector) -> bool:
        """*One* sequence is permanently safe from every ``f(x, u, w)``.

        Equivalently (for admissible ``x``), some permanently safe sequence from
        ``x`` starts with ``u``. Implies :meth:`is_recoverable`; the converse holds
        for deterministic plants.
        """
        if _key(u) not in self.commands:
            return False
        return self.permanently_safe_sequence(self.successors(x, u)) is not None

    def recoverable_commands(self, x: Vector, *, uniform: bool = False) -> tuple[Command, ...]:
        """Every recoverable (or uniformly recoverable) command at ``x``."""
        test = self.is_uniformly_recoverable if uniform else self.is_recoverable
        return tuple(u for u in self.commands if test(x, u))

    # --- bridge to the architecture -------------------------------------------------

    def plant(self) -> FunctionPlant:
        """The system as a :class:`~bbverify.plant.FunctionPlant` (floats in, floats out)."""
        zero_w = self.disturbances[0] if self.is_deterministic else None

        def step(x: FloatArray, u: FloatArray, w: FloatArray) -> FloatArray:
            ww = zero_w if zero_w is not None else tuple(w)
            return np.array(self._f(tuple(x), tuple(u), ww), dtype=np.float64)

        return FunctionPlant(step, self.state_dim, self.command_dim,
                             0 if self.is_deterministic else self.disturbance_dim)

    def disturbance_arrays(self) -> tuple[FloatArray, ...]:
        """W as arrays for ``plant().step``; empty for a deterministic system."""
        if self.is_deterministic:
            return ()
        return tuple(np.array(w, dtype=np.float64) for w in self.disturbances)

    def problem(self) -> Problem:
        """The kernel problem: plant, spec, and the finite disturbance set in ``extra``."""
        return Problem(self.plant(), self.spec, extra={
            "disturbances": self.disturbance_arrays(),
            "commands": tuple(np.array(u, dtype=np.float64) for u in self.commands),
        })

    def __repr__(self) -> str:
        return (f"FiniteSystem({self.name!r}, states={len(self.states)}, "
                f"commands={len(self.commands)}, disturbances={len(self.disturbances)})")


@register_certificate
@dataclass(frozen=True)
class FiniteInvariantCertificate(Certificate):
    """Evidence that a sequence is permanently safe on a plant with finite W.

    Attributes
    ----------
    x0
        The state the sequence starts from, shape ``(n,)``.
    commands
        The sequence, shape ``(k, m)``.
    invariant
        A finite set of states, shape ``(N, n)``, claimed to contain every state
        the prefix can reach after its last-but-one command, to be admissible, and
        to be closed under the repeated last command for every disturbance.

    Notes
    -----
    The kernel re-derives every claim with the problem's plant, spec and
    disturbance set (``problem.extra["disturbances"]``, a tuple of arrays; empty
    for a deterministic plant): it rolls the prefix out over every disturbance,
    checks admissibility of every reached state, membership in ``invariant``,
    admissibility of the invariant, and its closure ``f(y, u_last, w) ∈ invariant``
    for every ``y`` and ``w``. Sound when W is exactly the listed set and the
    plant model is the plant.
    """

    kind: ClassVar[str] = "finite_invariant"
    x0: FloatArray = field(repr=False)
    commands: FloatArray = field(repr=False)
    invariant: FloatArray = field(repr=False)


def _disturbance_set(problem: Problem) -> tuple[FloatArray | None, ...]:
    ws = problem.extra.get("disturbances")
    if ws is None:
        raise MalformedCertificate(
            "problem: a finite_invariant certificate needs problem.extra['disturbances'] "
            "(a tuple of disturbance arrays; empty for a deterministic plant)"
        )
    if len(ws) == 0:
        if problem.plant.disturbance_dim != 0:
            raise MalformedCertificate(
                "problem: extra['disturbances'] is empty but the plant takes disturbances"
            )
        return (None,)
    return tuple(np.asarray(w, dtype=np.float64) for w in ws)


@kernel.register(FiniteInvariantCertificate)
def check_finite_invariant(cert: FiniteInvariantCertificate, problem: Problem) -> CheckResult:
    """Kernel check of a :class:`FiniteInvariantCertificate` (re-derives every claim)."""
    n, m = problem.plant.state_dim, problem.plant.command_dim
    x0 = np.asarray(cert.x0, dtype=np.float64)
    commands = np.asarray(cert.commands, dtype=np.float64)
    inv = np.asarray(cert.invariant, dtype=np.float64)
    if x0.shape != (n,) or commands.ndim != 2 or commands.shape[1:] != (m,) or len(commands) < 1:
        raise MalformedCertificate(
            f"certificate: x0 must have shape ({n},) and commands (k >= 1, {m}), got "
            f"{x0.shape} and {commands.shape}"
        )
    if inv.ndim != 2 or inv.shape[1:] != (n,) or len(inv) < 1:
        raise MalformedCertificate(
            f"certificate: invariant must have shape (N >= 1, {n}), got {inv.shape}"
        )
    if not (np.all(np.isfinite(x0)) and np.all(np.isfinite(commands)) and np.all(np.isfinite(inv))):
        raise MalformedCertificate("certificate: x0, commands and invariant must be finite")
    ws = _disturbance_set(problem)
    tol = problem.tolerance
    if problem.command_spec is not None:
        for i, u in enumerate(commands):
            name, margin = problem.command_spec.min_margin(u)
            if not margin >= tol:
                return CheckResult.unsafe(Counterexample(i, f"command:{name}", margin, x0.copy()))
    min_margin = np.inf

    def admissible(x: FloatArray, step: int) -> CheckResult | None:
        nonlocal min_margin
        name, margin = problem.spec.min_margin(x)
        min_margin = min(min_margin, margin)
        if margin >= tol:
            return None
        return CheckResult.unsafe(Counterexample(step, name, margin, x.copy()))

    belief = {_key(x0): x0}
    for i, u in enumerate(commands[:-1]):
        nxt: dict[tuple[float, ...], FloatArray] = {}
        for x in belief.values():
            failure = admissible(x, i)
            if failure is not None:
                return failure
            for w in ws:
                y = problem.plant.step(x, u, w)
                nxt[_key(y)] = y
        belief = nxt
    members = {_key(y) for y in inv}
    for key in belief:
        if key not in members:
            return CheckResult.unknown(
                f"kernel: a state reachable before the last command, {key}, is not in the "
                "certificate's invariant"
            )
    last = commands[-1]
    for y in inv:
        failure = admissible(y, len(commands) - 1)
        if failure is not None:
            return failure
        for w in ws:
            if _key(problem.plant.step(y, last, w)) not in members:
                return CheckResult.unknown(
                    f"kernel: the invariant is not closed: {_key(y)} leaves it under the "
                    "repeated last command"
                )
    return CheckResult.safe(cert, float(min_margin),
                            "kernel: finite rollout and closed invariant re-checked")


class ExactChecker:
    """An optimal checker for a :class:`FiniteSystem`: SAFE iff permanently safe.

    Parameters
    ----------
    system
        The finite system.

    Notes
    -----
    SAFE carries a :class:`FiniteInvariantCertificate` whose invariant is the
    forward closure, under the repeated last command, of the states the prefix can
    reach; the kernel re-checks it. UNSAFE carries a state that some disturbance
    sequence reaches and that is inadmissible (or, for a command outside U, the
    start state). Off-grid admissible states give UNKNOWN. Together with
    :class:`~bbverify.decision.DecisionModule` this is the paper's *optimal*
    decision module on this system (see :func:`optimal_dm`).
    """

    def __init__(self, system: FiniteSystem) -> None:
        if not isinstance(system, FiniteSystem):
            raise InvalidArgument(f"system: expected a FiniteSystem, got {type(system).__name__}")
        self.system = system
        self.problem = system.problem()
        self.spec = system.spec

    def __repr__(self) -> str:
        return f"ExactChecker({self.system.name!r})"

    def check(self, x: FloatArray, proposal: CommandSequence) -> CheckResult:
        """Decide exactly whether ``proposal`` is permanently safe from ``x``."""
        sysm = self.system
        x = as_finite_array(x, "x", shape=(sysm.state_dim,))
        if not isinstance(proposal, CommandSequence):
            raise InvalidArgument(
                f"proposal: expected a CommandSequence, got {type(proposal).__name__}"
            )
        if proposal.command_dim != sysm.command_dim:
            raise DimensionMismatch(
                f"proposal: commands have {proposal.command_dim} entries, the system takes "
                f"{sysm.command_dim}"
            )
        for i, u in enumerate(proposal.commands):
            if _key(u) not in sysm.commands:
                return CheckResult.unsafe(
                    Counterexample(i, "command_set", -1.0, np.array(x)),
                    f"command {i} ({_key(u)}) is not in the system's command set",
                )
        start = _key(x)
        if start not in sysm.states:
            name, margin = sysm.spec.min_margin(x)
            if margin < 0:
                return CheckResult.unsafe(Counterexample(0, name, margin, np.array(x)))
            return CheckResult.unknown(f"state {start} is admissible but not a grid state")
        keys = [_key(u) for u in proposal.commands]
        # Breadth-first rollout with parents, so an UNSAFE answer names a state
        # that a concrete disturbance sequence reaches.
        layer: frozenset[State] = frozenset([start])
        for i, u in enumerate(keys[:-1]):
            nxt = sysm.post(layer, u)
            bad = sorted(y for y in nxt if y not in sysm.states)
            if bad:
                return self._unsafe(i + 1, bad[0])
            layer = nxt
        last = keys[-1]
        closure = set(layer)
        frontier = deque(sorted(layer))
        depth = {y: len(keys) - 1 for y in layer}
        while frontier:
            y = frontier.popleft()
            for z in sorted(sysm.successors(y, last)):
                if z not in sysm.states:
                    return self._unsafe(depth[y] + 1, z)
                if z not in closure:
                    closure.add(z)
                    depth[z] = depth[y] + 1
                    frontier.append(z)
        visited = {start} | set(closure)
        belief: frozenset[State] = frozenset([start])
        for u in keys[:-1]:
            belief = sysm.post(belief, u)
            visited |= belief
        margins = [sysm.spec.min_margin(np.array(y))[1] for y in visited]
        cert = FiniteInvariantCertificate(
            x0=x, commands=proposal.commands, invariant=_frozen(sorted(closure), sysm.state_dim),
        )
        return CheckResult.safe(cert, float(min(margins)), "exact: permanently safe")

    def _unsafe(self, step: int, state: State) -> CheckResult:
        arr = np.array(state, dtype=np.float64)
        name, margin = self.system.spec.min_margin(arr)
        return CheckResult.unsafe(Counterexample(step, name, margin, arr))


def _frozen(rows: Sequence[State], n: int) -> FloatArray:
    arr = np.array(rows, dtype=np.float64).reshape(-1, n)
    arr.flags.writeable = False
    return arr


class OptimalLBC:
    """The paper's optimal look-ahead baseline controller on a :class:`FiniteSystem`.

    ``lbc(x, z)`` returns ``[z, s...]`` with ``s`` a shortest sequence permanently
    safe from every ``f(x, z, w)`` whenever one exists (and ``x`` is admissible),
    which is exactly when a permanently safe sequence from ``x`` starts with ``z``.
    Otherwise it returns ``[z]``, which starts with ``z`` and which the DM rejects
    unless it happens to be permanently safe.
    """

    def __init__(self, system: FiniteSystem) -> None:
        if not isinstance(system, FiniteSystem):
            raise InvalidArgument(f"system: expected a FiniteSystem, got {type(system).__name__}")
        self.system = system
        self._cache: dict[tuple[State, Command], CommandSequence] = {}

    def __repr__(self) -> str:
        return f"OptimalLBC({self.system.name!r})"

    def __call__(self, x: FloatArray, z: FloatArray) -> CommandSequence:
        """Propose a permanently safe sequence starting with ``z`` when one exists."""
        key = (_key(x), _key(z))
        cached = self._cache.get(key)
        if cached is not None:
            return cached
        sysm = self.system
        tail = None
        if key[0] in sysm.states and key[1] in sysm.commands:
            tail = sysm.permanently_safe_sequence(sysm.successors(key[0], key[1]))
        rows = [key[1]] if tail is None else [key[1], *tail]
        out = CommandSequence(np.array(rows, dtype=np.float64))
        self._cache[key] = out
        return out


def optimal_dm(system: FiniteSystem, initial: CommandSequence, deadline: float | None = None) -> DecisionModule:
    """The optimal decision module on ``system``: accepts exactly the permanently safe proposals.

    It is the ordinary :class:`~bbverify.decision.DecisionModule` with an
    :class:`ExactChecker`, so every acceptance is also re-checked by the kernel.
    """
    return DecisionModule(ExactChecker(system), initial, deadline)


def grid_double_integrator(p_max: int = 4, v_max: int = 2, *, slip: bool = False) -> FiniteSystem:
    """A cart on an integer grid between walls: the Theorem 2 test plant.

    Parameters
    ----------
    p_max, v_max
        Admissible states: integers ``|p| <= p_max``, ``|v| <= v_max``.
    slip
        When True, the disturbance ``w ∈ {0, 1}`` lets a *moving* cart slide one
        extra cell in its direction of motion: ``p' = p + v + w·sign(v)``. A cart at
        rest does not slip.

    Returns
    -------
    FiniteSystem
        State ``(p, v)``, commands ``a ∈ {-1, 0, 1}``, dynamics ``p' = p + v`` (+ slip),
        ``v' = v + a``: exact integer arithmetic (also in float64).

    Examples
    --------
    >>> sys = grid_double_integrator(2, 1)
    >>> sys.is_permanently_safe((0, 1), [[-1], [0]])
    True
    >>> sys.is_permanently_safe((2, 1), [[-1], [0]])
    False
    """
    for label, value in (("p_max", p_max), ("v_max", v_max)):
        if int(value) != value or value < 1:
            raise InvalidArgument(f"{label}: expected an integer >= 1, got {value!r}")
    P, V = int(p_max), int(v_max)

    def f(x: Any, u: Any, w: Any) -> tuple[float, float]:
        p, v = float(x[0]), float(x[1])
        slide = float(w[0]) * float(np.sign(v)) if slip else 0.0
        return (p + v + slide, v + float(u[0]))

    spec = SafetySpec({
        "wall_low": lambda x: float(x[0]) + P,
        "wall_high": lambda x: P - float(x[0]),
        "speed": lambda x: V - abs(float(x[1])),
    })
    universe = [(p, v) for p in range(-P, P + 1) for v in range(-V, V + 1)]
    return FiniteSystem(
        universe, [(-1,), (0,), (1,)], [(0,), (1,)] if slip else [()], f, spec,
        name=f"grid cart |p|<={P} |v|<={V}" + (" with slip" if slip else ""),
    )


def fork_system() -> FiniteSystem:
    """Four states on which the paper's Theorem 2 fails under disturbances.

    States 0 (start), 1 (left), 2 (right), 3 (crashed, inadmissible); commands
    0 and 1. From the start, command 0 leads to left or right, as the disturbance
    decides; command 1 waits at the start (so ``[1]`` is a permanently safe
    initial sequence). In the left state only command 1 keeps it there (0
    crashes); in the right state only command 0 does (1 crashes).

    Command 0 at the start is *recoverable* (left has ``[1]``, right has ``[0]``)
    but *no* single sequence starting with 0 is permanently safe from the start:
    its second command must be 1 for left and 0 for right. So an optimal LBC
    returns nothing safe, an optimal DM rejects, and the AC's command does not
    actuate, although all three hypotheses of the paper's Theorem 2 hold.
    """
    crash = 3.0

    def f(x: Any, u: Any, w: Any) -> tuple[float]:
        s, c, d = float(x[0]), float(u[0]), float(w[0])
        if s == 0.0:
            return (1.0 + d,) if c == 0.0 else ((0.0,) if c == 1.0 else (crash,))
        if s == 1.0:
            return (1.0,) if c == 1.0 else (crash,)
        if s == 2.0:
            return (2.0,) if c == 0.0 else (crash,)
        return (crash,)

    spec = SafetySpec({"not_crashed": lambda x: 2.5 - float(x[0])})
    return FiniteSystem([(0,), (1,), (2,), (3,)], [(0,), (1,)], [(0,), (1,)], f, spec,
                        name="fork")


class RecoverableAC:
    """An AC that outputs only recoverable commands (Theorem 2's hypothesis (i)).

    Parameters
    ----------
    system
        The finite system.
    picks
        Call i outputs ``recoverable_commands(x)[picks[i] % count]`` (the last pick
        repeats once the list is used up).
    uniform
        Use uniformly recoverable commands (one sequence for every disturbance)
        instead of the paper's recoverable commands.

    Attributes
    ----------
    hypothesis_held
        False once a state without any recoverable command was met (then the
        first command of U is returned and Theorem 2 makes no claim).
    """

    def __init__(self, system: FiniteSystem, picks: Sequence[int], *, uniform: bool = False) -> None:
        if not picks:
            raise InvalidArgument("picks: expected at least one index, got none")
        self.system = system
        self.picks = tuple(int(p) for p in picks)
        self.uniform = uniform
        self.calls = 0
        self.hypothesis_held = True

    def __repr__(self) -> str:
        kind = "uniformly " if self.uniform else ""
        return f"RecoverableAC({self.system.name!r}, {kind}picks={list(self.picks)})"

    def __call__(self, x: FloatArray) -> FloatArray:
        """A recoverable command at ``x``."""
        pick = self.picks[min(self.calls, len(self.picks) - 1)]
        self.calls += 1
        options = self.system.recoverable_commands(x, uniform=self.uniform)
        if not options:
            self.hypothesis_held = False
            return np.array(self.system.commands[0], dtype=np.float64)
        return np.array(options[pick % len(options)], dtype=np.float64)


def recoverable_acs(system: FiniteSystem, *, uniform: bool = False,
                    max_script: int = 12) -> st.SearchStrategy[RecoverableAC]:
    """Hypothesis strategy: ACs that output only recoverable commands on ``system``."""
    if not isinstance(system, FiniteSystem):
        raise InvalidArgument(f"system: expected a FiniteSystem, got {type(system).__name__}")
    return st.lists(st.integers(0, len(system.commands) - 1), min_size=1,
                    max_size=max_script).map(lambda picks: RecoverableAC(system, picks, uniform=uniform))
