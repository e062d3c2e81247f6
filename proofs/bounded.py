"""Exhaustive bounded checks of Theorems 1 and 2 on small finite plants.

A configuration of a Black-Box Simplex run is ``(x, s)``: the plant state and the
decision module's stored sequence. From a configuration, *every* behaviour of the
controllers is explored: the AC may output any command of U or fault, the LBC may
output any sequence of at most ``K`` commands (starting with z or not) or fault,
and the plant may take every disturbance of W. Exploring the reachable
configurations to a fixpoint therefore covers every run of every pair of
controllers, including controllers whose outputs depend on the whole history; the
only bound is ``K``, the length of the proposals. The configuration graph is
finite, so the fixpoint is reached (no depth bound).

Two levels are checked:

* **definitions** (:func:`explore_definitions`): the paper's semantics on tuples,
  with the decision module given as a predicate ``accept(x, s, t)``; used for the
  optimal, a conservative-correct and several incorrect decision modules;
* **implementation** (:func:`explore_implementation`): every transition executes
  the real :meth:`bbverify.BlackBoxSimplex.step` with a real
  :class:`bbverify.DecisionModule` (checker :class:`bbverify.testing.ExactChecker`,
  kernel re-check on) and real faulty controllers (exceptions, NaN, wrong shapes).

Theorem 1 holds when every reachable configuration has an admissible state and a
stored sequence that the exact oracle finds permanently safe; Theorem 2 when, with
recoverable AC commands and an optimal LBC and DM, ``u = z`` on every transition.

Run ``python proofs/bounded.py`` for a report; ``proofs/test_proof_bounded.py``
runs the checks in the test suite.
"""

from __future__ import annotations

import itertools
import sys
from collections import deque
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from bbverify import BlackBoxSimplex, CommandSequence, DecisionModule
from bbverify.testing import ExactChecker, FiniteSystem, OptimalLBC

Cmd = tuple[float, ...]
Seq = tuple[Cmd, ...]
State = tuple[float, ...]
Config = tuple[State, Seq]
Accept = Callable[[State, Seq, Seq], bool]


@dataclass
class Exploration:
    """The result of an exhaustive exploration.

    Attributes
    ----------
    configs
        Number of reachable configurations.
    transitions
        Number of explored transitions.
    violation
        None, or the path (list of ``(config, label)``) to the first violation.
    reason
        What the violation is ("" without one).
    """

    configs: int = 0
    transitions: int = 0
    violation: list[tuple[Config, str]] | None = None
    reason: str = ""
    stats: dict[str, int] = field(default_factory=dict)

    @property
    def holds(self) -> bool:
        """True when no violation was found."""
        return self.violation is None


def sequences(system: FiniteSystem, max_len: int) -> list[Seq]:
    """Every command sequence over U of length 1 .. ``max_len``."""
    return [s for k in range(1, max_len + 1)
            for s in itertools.product(system.commands, repeat=k)]


def dm_step(s: Seq) -> tuple[Cmd, Seq]:
    """The paper's dm_step: ``(s[0], s[1:])``, a length-1 sequence repeats."""
    return s[0], (s if len(s) == 1 else s[1:])


def initial_configs(system: FiniteSystem, max_len: int) -> list[Config]:
    """Every ``(x0, s0)`` with ``s0`` (length <= max_len) permanently safe from ``x0``."""
    return [(x, s) for x in sorted(system.states) for s in sequences(system, max_len)
            if system.is_permanently_safe(x, np.array(s))]


def _bfs(roots: Iterable[Config], successors: Callable[[Config], Iterator[tuple[str, Config]]],
         bad: Callable[[Config], str]) -> Exploration:
    out = Exploration()
    parent: dict[Config, tuple[Config | None, str]] = {}
    queue: deque[Config] = deque()
    for root in roots:
        if root not in parent:
            parent[root] = (None, "initial")
            queue.append(root)

    def path(c: Config) -> list[tuple[Config, str]]:
        steps: list[tuple[Config, str]] = []
        cur: Config | None = c
        while cur is not None:
            prev, label = parent[cur]
            steps.append((cur, label))
            cur = prev
        return steps[::-1]

    for root in list(queue):
        why = bad(root)
        if why:
            out.violation, out.reason = path(root), why
            return out
    while queue:
        c = queue.popleft()
        for label, nxt in successors(c):
            out.transitions += 1
            if label.startswith("VIOLATION"):
                parent.setdefault(nxt, (c, label))
                out.violation, out.reason = path(nxt), label
                out.configs = len(parent)
                return out
            if nxt in parent:
                continue
            parent[nxt] = (c, label)
            why = bad(nxt)
            if why:
                out.violation, out.reason = path(nxt), why
                out.configs = len(parent)
                return out
            queue.append(nxt)
    out.configs = len(parent)
    return out


def _theorem_1_bad(system: FiniteSystem, invariant: bool = True) -> Callable[[Config], str]:
    def bad(c: Config) -> str:
        x, s = c
        if x not in system.states:
            return f"inadmissible state {x}"
        if invariant and not system.is_permanently_safe(x, np.array(s)):
            return f"stored sequence {s} is not permanently safe from {x}"
        return ""
    return bad


# --- definitions level ------------------------------------------------------------------


def explore_definitions(system: FiniteSystem, accept: Accept, max_len: int,
                        roots: Iterable[Config] | None = None, *,
                        invariant: bool = True) -> Exploration:
    """Theorem 1 on the paper's semantics, every proposal at every step.

    Parameters
    ----------
    system
        The finite plant.
    accept
        The decision module's decision ``accept(x, s, t)``.
    max_len
        K, the longest proposal.
    roots
        Initial configurations (default: :func:`initial_configs`).
    invariant
        Also require the proof's invariant (stored sequence permanently safe from
        the current state); False checks only the theorem's conclusion (every
        state admissible), and then explores past invariant violations.
    """
    props: list[Seq | None] = [None, *sequences(system, max_len)]
    bad = _theorem_1_bad(system, invariant)

    def successors(c: Config) -> Iterator[tuple[str, Config]]:
        x, s = c
        if x not in system.states:
            return
        for t in props:
            # None: no proposal (AC or LBC fault, malformed, not starting with z).
            stored = t if (t is not None and accept(x, s, t)) else s
            u, s_next = dm_step(stored)
            for y in system.successors(x, u):
                yield f"t={t} u={u} -> {y}", (y, s_next)

    return _bfs(initial_configs(system, max_len) if roots is None else roots, successors, bad)


def optimal_accept(system: FiniteSystem) -> Accept:
    """The optimal DM: accept iff the proposal is permanently safe."""
    return lambda x, s, t: system.is_permanently_safe(x, np.array(t))


def conservative_accept(system: FiniteSystem, longest: int = 1) -> Accept:
    """Correct, not optimal: accept only permanently safe proposals of length <= longest."""
    return lambda x, s, t: len(t) <= longest and system.is_permanently_safe(x, np.array(t))


def horizon_only_accept(system: FiniteSystem) -> Accept:
    """INCORRECT: every state of the finite rollout admissible (forgets "forever")."""
    def accept(x: State, s: Seq, t: Seq) -> bool:
        belief = frozenset([x])
        for u in t:
            if not belief <= system.states:
                return False
            belief = system.post(belief, u)
        return belief <= system.states
    return accept


def nominal_only_accept(system: FiniteSystem, nominal: FiniteSystem) -> Accept:
    """INCORRECT on a plant with disturbances: checks the disturbance-free model only."""
    return lambda x, s, t: nominal.is_permanently_safe(x, np.array(t))


# --- implementation level ----------------------------------------------------------------


class _Fault(Exception):
    pass


def _raise(*_: Any) -> Any:
    raise _Fault("controller fault")


def explore_implementation(system: FiniteSystem, max_len: int,
                           roots: Iterable[Config] | None = None) -> Exploration:
    """Theorem 1 through the real :class:`~bbverify.BlackBoxSimplex` loop.

    Every transition builds a :class:`~bbverify.DecisionModule` holding ``s`` (with
    the :class:`~bbverify.testing.ExactChecker`, kernel re-check on) and runs one
    real ``step(x, w)`` with an AC that returns z, raises or returns NaN, and an
    LBC that returns any sequence of length <= K, raises, returns NaN or a wrong
    shape. The next configuration is read back from the real objects.
    """
    checker = ExactChecker(system)
    plant = system.plant()
    ws: list[np.ndarray | None] = list(system.disturbance_arrays()) or [None]
    m = system.command_dim
    ac_outputs: list[tuple[str, Any]] = [(f"z={u}", np.array(u)) for u in system.commands]
    ac_outputs += [("ac raises", _raise), ("ac NaN", np.full(m, np.nan))]
    lbc_outputs: list[tuple[str, Any]] = [(f"t={t}", np.array(t)) for t in sequences(system, max_len)]
    lbc_outputs += [("lbc raises", _raise), ("lbc NaN", np.full((2, m), np.nan)),
                    ("lbc shape", np.zeros((2, m + 1)))]
    bad = _theorem_1_bad(system)
    stats = {"accepted": 0, "rejected": 0, "no proposal": 0}

    def controller(value: Any) -> Callable[..., Any]:
        if value is _raise:
            return _raise
        return lambda *_: value

    def successors(c: Config) -> Iterator[tuple[str, Config]]:
        x, s = c
        for ac_label, ac_value in ac_outputs:
            lbcs = lbc_outputs if ac_label.startswith("z=") else [("lbc not called", None)]
            for lbc_label, lbc_value in lbcs:
                for w in ws:
                    dm = DecisionModule(checker, CommandSequence(np.array(s)))
                    bsa = BlackBoxSimplex(plant, controller(ac_value), controller(lbc_value), dm)
                    record = bsa.step(np.array(x), w)
                    if record.decision is None:
                        stats["no proposal"] += 1
                    elif record.decision.accepted:
                        stats["accepted"] += 1
                        if record.decision.kernel_verdict is None:
                            yield "VIOLATION accepted without a kernel verdict", c
                    else:
                        stats["rejected"] += 1
                    nxt = (tuple(float(v) for v in record.x_next),
                           tuple(tuple(float(v) for v in u) for u in dm.stored.commands))
                    yield f"{ac_label}, {lbc_label}, w={w}", nxt

    out = _bfs(initial_configs(system, max_len) if roots is None else roots, successors, bad)
    out.stats = stats
    return out


# --- Theorem 2 ------------------------------------------------------------------------------


def shortest_needed(system: FiniteSystem, *, uniform: bool) -> int:
    """The longest shortest-permanently-safe-sequence starting with a recoverable command.

    An optimal LBC must find those sequences, so the bound K of an exhaustive
    check of Theorem 2 must be at least this long.
    """
    longest = 1
    for x in system.states:
        for z in system.recoverable_commands(x, uniform=uniform):
            tail = system.permanently_safe_sequence(system.successors(x, z))
            if tail is not None:
                longest = max(longest, 1 + len(tail))
    return longest


def explore_transparency(system: FiniteSystem, max_len: int, *, uniform: bool = False,
                         implementation: bool = False) -> Exploration:
    """Theorem 2: recoverable AC, optimal LBC, optimal DM => ``u = z`` at every step.

    Definitions level: from each configuration, the AC outputs *every* recoverable
    (or, with ``uniform``, uniformly recoverable) command z; the optimal LBC outputs
    *every* permanently safe sequence of length <= K starting with z (every optimal
    LBC's possible answer), or, when there is none, every sequence starting with z;
    the optimal DM accepts exactly the permanently safe ones. Implementation level:
    the real loop with :class:`~bbverify.testing.OptimalLBC` and the optimal DM.
    Initial configurations: every state with a permanently safe sequence, holding
    its shortest one.
    """
    seqs = sequences(system, max_len)
    roots = []
    for x in sorted(system.states):
        s0 = system.permanently_safe_sequence([x])
        if s0 is not None:
            roots.append((x, s0))
    checker = ExactChecker(system)
    plant = system.plant()
    lbc = OptimalLBC(system)
    ws: list[np.ndarray | None] = list(system.disturbance_arrays()) or [None]

    def bad(c: Config) -> str:
        x, _ = c
        if not system.recoverable_commands(x, uniform=uniform):
            return f"hypothesis (i) cannot hold: no recoverable command at {x}"
        return ""

    def successors(c: Config) -> Iterator[tuple[str, Config]]:
        x, s = c
        for z in system.recoverable_commands(x, uniform=uniform):
            if implementation:
                for w in ws:
                    dm = DecisionModule(checker, CommandSequence(np.array(s)))
                    bsa = BlackBoxSimplex(plant, lambda _x, z=z: np.array(z), lbc, dm)
                    record = bsa.step(np.array(x), w)
                    nxt = (tuple(float(v) for v in record.x_next),
                           tuple(tuple(float(v) for v in u) for u in dm.stored.commands))
                    if record.source != "advanced" or tuple(record.u) != z:
                        yield f"VIOLATION z={z} rejected at {x}", nxt
                        return
                    yield f"z={z}, w={w}", nxt
                continue
            starting = [t for t in seqs if t[0] == z]
            safe = [t for t in starting if system.is_permanently_safe(x, np.array(t))]
            for t in (safe or starting):
                stored = t if system.is_permanently_safe(x, np.array(t)) else s
                u, s_next = dm_step(stored)
                for y in system.successors(x, u):
                    if u != z:
                        yield f"VIOLATION z={z} rejected at {x} (proposal {t})", (y, s_next)
                        return
                    yield f"z={z}, t={t} -> {y}", (y, s_next)

    return _bfs(roots, successors, bad)


def main() -> int:
    """Print the bounded checks of the report."""
    from bbverify.testing import fork_system, grid_double_integrator

    grid = grid_double_integrator(2, 1)
    slip = grid_double_integrator(2, 1, slip=True)
    rows = [
        ("THM-1 definitions, optimal DM, grid", explore_definitions(grid, optimal_accept(grid), 3), True),
        ("THM-1 definitions, optimal DM, slip", explore_definitions(slip, optimal_accept(slip), 3), True),
        ("THM-1 definitions, conservative DM, slip",
         explore_definitions(slip, conservative_accept(slip), 3), True),
        ("THM-1 definitions, horizon-only DM, grid",
         explore_definitions(grid, horizon_only_accept(grid), 3), False),
        ("THM-1 definitions, nominal-only DM, slip",
         explore_definitions(slip, nominal_only_accept(slip, grid), 3), False),
        ("THM-1 implementation, slip", explore_implementation(slip, 2), True),
        ("THM-2 definitions, grid", explore_transparency(grid, shortest_needed(grid, uniform=False)), True),
        ("THM-2 implementation, grid",
         explore_transparency(grid, 2, implementation=True), True),
        ("THM-2 definitions, slip, uniform",
         explore_transparency(slip, shortest_needed(slip, uniform=True), uniform=True), True),
        ("THM-2 definitions, fork, paper's recoverable", explore_transparency(fork_system(), 3), False),
    ]
    ok = True
    for name, result, expected in rows:
        good = result.holds == expected
        ok &= good
        print(f"{'ok ' if good else 'BAD'} {name:48s} holds={result.holds!s:5s} "
              f"configs={result.configs:5d} transitions={result.transitions:7d} {result.reason}")
        if result.violation is not None:
            for config, label in result.violation:
                print(f"      {label:60s} -> {config}")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
