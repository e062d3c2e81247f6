"""Machine-checked proofs of Theorems 1 and 2 of Black-Box Simplex with z3.

The architecture is axiomatised over uninterpreted sorts (states, commands,
disturbances, command sequences); the theorems are proved by asking z3 whether
the axioms together with the *negated* conclusion are satisfiable: ``unsat`` is a
proof. Each hypothesis is then dropped in turn, and z3 must find a counter-model
(``sat``): no hypothesis is superfluous and the encoding is not vacuous.

Run ``python proofs/bsa_z3.py`` for a report; ``proofs/test_proof_bsa_z3.py``
runs the same queries in the test suite. Statements, assumptions and the code
that implements each assumption: ``proofs/THM-1.md`` and ``proofs/THM-2.md``.

Vocabulary (Mehmood et al., section 2.1)
----------------------------------------
``f(x, u, w)``             plant step
``head(s)``, ``rest(s)``   ``dm_step(s) = (head(s), rest(s))``; rest repeats a
                           length-1 sequence (``single(s) -> rest(s) = s``)
``adm(x)``                 x is admissible
``PS(x, s)``               s is permanently safe from x
``dm_update(x, s, t)``     the decision module's new stored sequence
``ac(x)``, ``lbc(x)``      the controllers (``lbc`` is the paper's ``lbc_ac``)
``accept(x, s, t)``        the decision module's decision bit
"""

from __future__ import annotations

import sys
from collections.abc import Callable
from dataclasses import dataclass

import z3

TIMEOUT_MS = 60_000  # generous: a loaded 2-core machine; every query takes < 5 s alone


@dataclass(frozen=True)
class Vocabulary:
    """The sorts and symbols of the axiomatisation."""

    State: z3.SortRef
    Cmd: z3.SortRef
    Dist: z3.SortRef
    Seq: z3.SortRef
    f: z3.FuncDeclRef
    head: z3.FuncDeclRef
    rest: z3.FuncDeclRef
    single: z3.FuncDeclRef
    adm: z3.FuncDeclRef
    PS: z3.FuncDeclRef
    dm_update: z3.FuncDeclRef
    accept: z3.FuncDeclRef
    ac: z3.FuncDeclRef
    lbc: z3.FuncDeclRef


def _sort(name: str, size: int | None) -> z3.SortRef:
    if size is None:
        return z3.DeclareSort(name)
    sort, _ = z3.EnumSort(f"{name}{size}_{next(_FRESH)}", [f"{name}_{k}" for k in range(size)])
    return sort


_FRESH = iter(range(1 << 30))


Sizes = tuple[int | None, int | None, int | None, int | None]


def vocabulary(sizes: Sizes | None = None) -> Vocabulary:
    """Fresh sorts and uninterpreted functions.

    Parameters
    ----------
    sizes
        None: uninterpreted sorts (a proof covers every universe). Otherwise the
        sizes of finite State, Cmd, Dist and Seq universes (None entries stay
        uninterpreted): a satisfying model there is a genuine counter-model, and
        z3 finds one fast. A one-element Dist is exactly a deterministic plant.
    """
    names = ("State", "Cmd", "Dist", "Seq")
    State, Cmd, Dist, Seq = (_sort(n, k) for n, k in zip(names, sizes or (None,) * 4))
    B = z3.BoolSort()
    return Vocabulary(
        State, Cmd, Dist, Seq,
        f=z3.Function("f", State, Cmd, Dist, State),
        head=z3.Function("head", Seq, Cmd),
        rest=z3.Function("rest", Seq, Seq),
        single=z3.Function("single", Seq, B),
        adm=z3.Function("adm", State, B),
        PS=z3.Function("PS", State, Seq, B),
        dm_update=z3.Function("dm_update", State, Seq, Seq, Seq),
        accept=z3.Function("accept", State, Seq, Seq, B),
        ac=z3.Function("ac", State, Cmd),
        lbc=z3.Function("lbc", State, Seq),
    )


def _common(v: Vocabulary) -> dict[str, z3.BoolRef]:
    """Axioms shared by both theorems."""
    x, = z3.Consts("x", v.State)
    s, t = z3.Consts("s t", v.Seq)
    w, = z3.Consts("w", v.Dist)
    upd = v.dm_update(x, s, t)
    return {
        # dm_step: a length-1 sequence repeats its command (definitional).
        "dm_step_repeats_last": z3.ForAll([s], z3.Implies(v.single(s), v.rest(s) == s)),
        # Definition of a permanently safe sequence, unfolded once (sound for the
        # greatest fixpoint): PS(x, s) => adm(x) and for all w, PS(f(x, s[0], w), rest(s)).
        "PS_unfold": z3.ForAll([x, s], z3.Implies(
            v.PS(x, s),
            z3.And(v.adm(x), z3.ForAll([w], v.PS(v.f(x, v.head(s), w), v.rest(s)))))),
        # dm_update accepts (returns t) or rejects (returns s), as its decision
        # bit says (bbverify: Decision.accepted). The bit matters: with "accepted
        # iff dm_update(x, s, t) == t", a proposal equal to the stored sequence
        # would count as accepted and "correct DM" would force PS(x, s) for all s.
        "dm_update_def": z3.ForAll([x, s, t], upd == z3.If(v.accept(x, s, t), t, s)),
    }


def _solve(hyps: dict[str, z3.BoolRef], drop: str | None, names: tuple[str, ...],
           *extra: z3.BoolRef) -> str:
    """Check the hypotheses (minus ``drop``) with ``extra`` (the negated goal)."""
    if drop is not None and drop not in names:
        raise ValueError(f"drop: expected one of {names}, got {drop!r}")
    solver = z3.Solver()
    solver.set("timeout", TIMEOUT_MS)
    solver.add(*[h for name, h in hyps.items() if name != drop])
    solver.add(*extra)
    return str(solver.check())


# --- Theorem 1 ------------------------------------------------------------------------

THEOREM_1_HYPOTHESES = ("PS_unfold", "dm_update_def", "dm_correct", "s0_permanently_safe")

#: Finite universes (State, Cmd, Dist, Seq) in which the counter-models are sought.
COUNTER_MODEL_SIZES = (3, 2, 2, 3)


def theorem_1_step(drop: str | None = None, sizes: Sizes | None = None,
                   *, negate_goal: bool = True) -> str:
    """The inductive step of Theorem 1: one BSA step preserves "s is PS from x".

    Claim: PS(x, s), t arbitrary (whatever the AC and the LBC produce),
    s' = dm_update(x, s, t), (u, s_next) = dm_step(s') imply adm(x) and, for every
    disturbance w, PS(f(x, u, w), s_next).

    Parameters
    ----------
    drop
        Name of one hypothesis to leave out (see :data:`THEOREM_1_HYPOTHESES`).
    sizes
        Finite universes for a counter-model search (None: uninterpreted sorts).
    negate_goal
        False: check only that the hypotheses are consistent (``"sat"`` expected),
        so that ``"unsat"`` with the negated goal is not vacuous.

    Returns
    -------
    str
        ``"unsat"`` (proved), ``"sat"`` (counter-model) or ``"unknown"``.
    """
    v = vocabulary(sizes)
    x0, = z3.Consts("x0", v.State)
    s0, t0 = z3.Consts("s0 t0", v.Seq)
    w0, = z3.Consts("w0", v.Dist)
    x, = z3.Consts("x", v.State)
    s, t = z3.Consts("s t", v.Seq)
    hyps = _common(v)
    hyps["dm_correct"] = z3.ForAll([x, s, t], z3.Implies(v.accept(x, s, t), v.PS(x, t)))
    hyps["s0_permanently_safe"] = v.PS(x0, s0)
    stored = v.dm_update(x0, s0, t0)
    u, s_next = v.head(stored), v.rest(stored)
    goal = z3.And(v.adm(x0), v.PS(v.f(x0, u, w0), s_next))
    return _solve(hyps, drop, THEOREM_1_HYPOTHESES, *([z3.Not(goal)] if negate_goal else []))


def theorem_1_execution(drop: str | None = None, sizes: Sizes | None = None,
                        horizon: int | None = None, *, negate_goal: bool = True) -> str:
    """Theorem 1 over a whole execution: every state of the run is admissible.

    The run is ``x(i+1) = f(x(i), head(s'(i)), w(i))``, ``s(i+1) = rest(s'(i))``
    with ``s'(i) = dm_update(x(i), s(i), t(i))`` for arbitrary proposals ``t(i)``
    and disturbances ``w(i)`` (any function of the step: history-dependent
    controllers included). Induction enters as the instance of the induction
    schema over the naturals for ``P(i) = PS(x(i), s(i))``.

    Parameters
    ----------
    drop, sizes
        As for :func:`theorem_1_step`.
    horizon
        For counter-model searches: restrict the steps to ``0 <= i <= horizon``
        (a counter-model of the bounded run is one of the unbounded claim when the
        violation lies within the horizon; None: unbounded).
    """
    v = vocabulary(sizes)
    Step = z3.IntSort()
    xs = z3.Function("x_at", Step, v.State)
    ss = z3.Function("s_at", Step, v.Seq)
    ts = z3.Function("t_at", Step, v.Seq)
    ws = z3.Function("w_at", Step, v.Dist)
    i, n = z3.Ints("i n")
    x, = z3.Consts("x", v.State)
    s, t = z3.Consts("s t", v.Seq)
    hyps = _common(v)
    hyps["dm_correct"] = z3.ForAll([x, s, t], z3.Implies(v.accept(x, s, t), v.PS(x, t)))
    hyps["s0_permanently_safe"] = v.PS(xs(0), ss(0))

    def in_range(k: z3.ArithRef) -> z3.BoolRef:
        return k >= 0 if horizon is None else z3.And(k >= 0, k < horizon)

    upd = v.dm_update(xs(i), ss(i), ts(i))
    execution = z3.ForAll([i], z3.Implies(in_range(i), z3.And(
        xs(i + 1) == v.f(xs(i), v.head(upd), ws(i)),
        ss(i + 1) == v.rest(upd))))

    def P(k: z3.ArithRef) -> z3.BoolRef:
        return v.PS(xs(k), ss(k))

    extra = [execution, *([n >= 0, z3.Not(v.adm(xs(n)))] if negate_goal else [])]
    if horizon is None:
        extra.append(z3.Implies(
            z3.And(P(z3.IntVal(0)), z3.ForAll([i], z3.Implies(z3.And(i >= 0, P(i)), P(i + 1)))),
            z3.ForAll([i], z3.Implies(i >= 0, P(i)))))
    elif negate_goal:
        extra.append(n <= horizon)
    return _solve(hyps, drop, THEOREM_1_HYPOTHESES, *extra)


def literal_acceptance_is_degenerate() -> str:
    """Why the proofs need the decision bit (a finding about the paper's definitions).

    With "accepted iff dm_update(x, s, t) = t" (and dm_update returning s or t), a
    "correct" DM must find every sequence PS from every state: the query "some s
    is not PS from some x" is unsat. Returns ``"unsat"`` when that is so.
    """
    v = vocabulary()
    x, x0 = z3.Consts("x x0", v.State)
    s, t, s0 = z3.Consts("s t s0", v.Seq)
    upd = v.dm_update(x, s, t)
    solver = z3.Solver()
    solver.set("timeout", TIMEOUT_MS)
    solver.add(z3.ForAll([x, s, t], z3.Or(upd == s, upd == t)))
    solver.add(z3.ForAll([x, s, t], z3.Implies(upd == t, v.PS(x, t))))
    solver.add(z3.Not(v.PS(x0, s0)))
    return str(solver.check())


# --- Theorem 2 ------------------------------------------------------------------------

THEOREM_2_HYPOTHESES = (
    "PS_unfold", "PS_fold", "prepend", "dm_update_def",
    "ac_recoverable", "lbc_starts_with_z", "lbc_optimal", "dm_optimal",
    "x_admissible", "deterministic",
)


def _deterministic_sizes(sizes: Sizes | None, deterministic: bool) -> Sizes | None:
    """A deterministic plant has one disturbance: a one-element Dist universe.

    z3 proves the deterministic step unreliably when determinism is an axiom
    ``forall w. w = w0`` over an uninterpreted sort (it times out on some runs);
    over a one-element sort, quantifiers over W are expanded and the proof is
    immediate. State, Cmd and Seq stay as given (uninterpreted by default), so the
    proof still covers every deterministic plant.
    """
    if not deterministic:
        return sizes
    base = sizes or (None, None, None, None)
    return (base[0], base[1], 1, base[3])


def theorem_2_step(drop: str | None = None, *, recoverable: str = "paper",
                   deterministic: bool = True,
                   sizes: Sizes | None = None,
                   negate_goal: bool = True) -> str:
    """The step argument of Theorem 2: the AC's command actuates; the next state is admissible.

    Claim: adm(x), z = ac(x) recoverable at x, the LBC optimal and starting with
    z, the DM optimal imply ``head(dm_update(x, s, lbc(x))) = z`` and
    ``adm(f(x, z, w))`` for every w (which re-establishes the hypothesis
    ``adm`` at the next state: the argument repeats at every step).

    Parameters
    ----------
    drop
        One hypothesis to leave out (see :data:`THEOREM_2_HYPOTHESES`).
    recoverable
        ``"paper"``: for every w, some PS sequence from f(x, z, w) exists (the
        paper's definition; the sequence is a Skolem function of w);
        ``"uniform"``: one sequence serves every w.
    deterministic
        Include the axiom that W has a single element.
    sizes
        Finite universes for a counter-model search (None: uninterpreted sorts).
    """
    if recoverable not in ("paper", "uniform"):
        raise ValueError(f"recoverable: expected 'paper' or 'uniform', got {recoverable!r}")
    v = vocabulary(_deterministic_sizes(sizes, deterministic and drop != "deterministic"))
    x0, = z3.Consts("x0", v.State)
    s0, tstar = z3.Consts("s0 tstar", v.Seq)
    x, = z3.Consts("x", v.State)
    s, t = z3.Consts("s t", v.Seq)
    w, w0, w1 = z3.Consts("w w0 w1", v.Dist)
    z = v.ac(x0)
    hyps = _common(v)
    # The converse unfolding (also sound for the greatest fixpoint).
    hyps["PS_fold"] = z3.ForAll([x, s], z3.Implies(
        z3.And(v.adm(x), z3.ForAll([w], v.PS(v.f(x, v.head(s), w), v.rest(s)))), v.PS(x, s)))
    if recoverable == "paper":
        witness = z3.Function("witness", v.Dist, v.Seq)
        hyps["ac_recoverable"] = z3.ForAll([w], v.PS(v.f(x0, z, w), witness(w)))
        tail = witness(w0)
    else:
        tail = z3.Const("uniform_witness", v.Seq)
        hyps["ac_recoverable"] = z3.ForAll([w], v.PS(v.f(x0, z, w), tail))
    # The instance of "a sequence can be prepended with a command" that the proof
    # uses: some sequence is [z, *tail] (CommandSequence: np.vstack).
    hyps["prepend"] = z3.And(v.head(tstar) == z, v.rest(tstar) == tail)
    hyps["lbc_starts_with_z"] = z3.ForAll([x], v.head(v.lbc(x)) == v.ac(x))
    hyps["lbc_optimal"] = z3.ForAll([x, t], z3.Implies(
        z3.And(v.head(t) == v.ac(x), v.PS(x, t)), v.PS(x, v.lbc(x))))
    hyps["dm_optimal"] = z3.ForAll([x, s, t], v.accept(x, s, t) == v.PS(x, t))
    hyps["x_admissible"] = v.adm(x0)
    if deterministic:
        hyps["deterministic"] = z3.ForAll([w], w == w0)
    actuated = v.head(v.dm_update(x0, s0, v.lbc(x0)))
    goal = z3.And(actuated == z, v.adm(v.f(x0, actuated, w1)))
    return _solve(hyps, drop, THEOREM_2_HYPOTHESES, *([z3.Not(goal)] if negate_goal else []))


def theorem_2_execution(drop: str | None = None, sizes: Sizes | None = None,
                        horizon: int | None = None, *, step_lemma: bool = True,
                        negate_goal: bool = True) -> str:
    """Theorem 2 over a whole execution of a deterministic plant: ``u(i) = ac(x(i))`` for all i.

    Hypothesis (i) holds at every state of the run; induction (the schema instance
    for ``P(i) = adm(x(i))``) carries the step argument along the run.

    Parameters
    ----------
    drop, sizes, horizon
        As for :func:`theorem_1_execution`.
    step_lemma
        Add the step argument, instantiated at every step i, as a lemma. It is
        :func:`theorem_2_step` (proved for an arbitrary state and stored sequence,
        hence for ``x(i)``, ``s(i)``); z3 does not find the instantiation of the
        optimal LBC with ``[z, *witness]`` under the induction by itself. Set to
        False in counter-model searches, since the lemma depends on the
        hypothesis being dropped.
    """
    v = vocabulary(_deterministic_sizes(sizes, drop != "deterministic"))
    Step = z3.IntSort()
    xs = z3.Function("x_at", Step, v.State)
    ss = z3.Function("s_at", Step, v.Seq)
    ws = z3.Function("w_at", Step, v.Dist)
    witness = z3.Function("witness", Step, v.Dist, v.Seq)
    tstar = z3.Function("tstar", Step, v.Seq)
    i, n = z3.Ints("i n")
    x, = z3.Consts("x", v.State)
    s, t = z3.Consts("s t", v.Seq)
    w, w0 = z3.Consts("w w0", v.Dist)

    def in_range(k: z3.ArithRef) -> z3.BoolRef:
        return k >= 0 if horizon is None else z3.And(k >= 0, k < horizon)

    hyps = _common(v)
    hyps["PS_fold"] = z3.ForAll([x, s], z3.Implies(
        z3.And(v.adm(x), z3.ForAll([w], v.PS(v.f(x, v.head(s), w), v.rest(s)))), v.PS(x, s)))
    hyps["ac_recoverable"] = z3.ForAll([i, w], z3.Implies(
        in_range(i), v.PS(v.f(xs(i), v.ac(xs(i)), w), witness(i, w))))
    hyps["prepend"] = z3.ForAll([i], z3.And(v.head(tstar(i)) == v.ac(xs(i)),
                                            v.rest(tstar(i)) == witness(i, w0)))
    hyps["lbc_starts_with_z"] = z3.ForAll([x], v.head(v.lbc(x)) == v.ac(x))
    hyps["lbc_optimal"] = z3.ForAll([x, t], z3.Implies(
        z3.And(v.head(t) == v.ac(x), v.PS(x, t)), v.PS(x, v.lbc(x))))
    hyps["dm_optimal"] = z3.ForAll([x, s, t], v.accept(x, s, t) == v.PS(x, t))
    hyps["x_admissible"] = v.adm(xs(0))
    hyps["deterministic"] = z3.ForAll([w], w == w0)
    stored = v.dm_update(xs(i), ss(i), v.lbc(xs(i)))
    execution = z3.ForAll([i], z3.Implies(in_range(i), z3.And(
        xs(i + 1) == v.f(xs(i), v.head(stored), ws(i)), ss(i + 1) == v.rest(stored))))

    def P(k: z3.ArithRef) -> z3.BoolRef:
        return v.adm(xs(k))

    actuated_n = v.head(v.dm_update(xs(n), ss(n), v.lbc(xs(n))))
    extra = [execution, *([n >= 0, actuated_n != v.ac(xs(n))] if negate_goal else [])]
    if step_lemma:
        actuated = v.head(stored)
        extra.append(z3.ForAll([i], z3.Implies(z3.And(in_range(i), v.adm(xs(i))), z3.And(
            actuated == v.ac(xs(i)), z3.ForAll([w], v.adm(v.f(xs(i), actuated, w)))))))
    if horizon is None:
        extra.append(z3.Implies(
            z3.And(P(z3.IntVal(0)), z3.ForAll([i], z3.Implies(z3.And(i >= 0, P(i)), P(i + 1)))),
            z3.ForAll([i], z3.Implies(i >= 0, P(i)))))
    elif negate_goal:
        extra.append(n < horizon)
    return _solve(hyps, drop, THEOREM_2_HYPOTHESES, *extra)


def queries() -> list[tuple[str, str, Callable[[], str]]]:
    """Every query of the proofs: (description, expected answer, thunk)."""
    k = COUNTER_MODEL_SIZES
    d = (k[0], k[1], 1, k[3])  # one disturbance: a deterministic plant
    rows: list[tuple[str, str, Callable[[], str]]] = [
        # The hypotheses are consistent, so the unsat answers are not vacuous.
        (f"theorem_1_step(sizes={k}, negate_goal=False)", "sat",
         lambda: theorem_1_step(sizes=k, negate_goal=False)),
        (f"theorem_1_execution(sizes={k}, negate_goal=False)", "sat",
         lambda: theorem_1_execution(sizes=k, negate_goal=False)),
        (f"theorem_2_step(sizes={d}, negate_goal=False)", "sat",
         lambda: theorem_2_step(sizes=d, negate_goal=False)),
        (f"theorem_2_step(recoverable='uniform', deterministic=False, sizes={k}, "
         "negate_goal=False)", "sat",
         lambda: theorem_2_step(recoverable="uniform", deterministic=False, sizes=k,
                                negate_goal=False)),
        (f"theorem_2_execution(sizes={d}, negate_goal=False)", "sat",
         lambda: theorem_2_execution(sizes=d, negate_goal=False)),
        # The proofs (uninterpreted sorts: every universe).
        ("theorem_1_step()", "unsat", theorem_1_step),
        ("theorem_1_execution()", "unsat", theorem_1_execution),
        ("theorem_2_step()", "unsat", theorem_2_step),
        ("theorem_2_step(recoverable='uniform', deterministic=False)", "unsat",
         lambda: theorem_2_step(recoverable="uniform", deterministic=False)),
        ("theorem_2_execution()", "unsat", theorem_2_execution),
        # Reading "accepted" as dm_update(x, s, t) == t makes "correct DM" degenerate.
        ("literal_acceptance_is_degenerate()", "unsat", literal_acceptance_is_degenerate),
        # The paper's Theorem 2 needs determinism: a counter-model without it.
        (f"theorem_2_step(deterministic=False, sizes={k})", "sat",
         lambda: theorem_2_step(deterministic=False, sizes=k)),
    ]
    for h in THEOREM_1_HYPOTHESES:
        rows.append((f"theorem_1_step(drop={h!r}, sizes={k})", "sat",
                     lambda h=h: theorem_1_step(h, k)))
        rows.append((f"theorem_1_execution(drop={h!r}, sizes={k}, horizon=3)", "sat",
                     lambda h=h: theorem_1_execution(h, k, horizon=3)))
    for h in THEOREM_2_HYPOTHESES:
        # A deterministic plant has one disturbance: a 2-element Dist universe
        # would contradict the "deterministic" axiom itself.
        kk = k if h == "deterministic" else d
        rows.append((f"theorem_2_step(drop={h!r}, sizes={kk})", "sat",
                     lambda h=h, kk=kk: theorem_2_step(h, sizes=kk)))
    # (Dropping "deterministic" is shown on the step, above.)
    for h in THEOREM_2_HYPOTHESES[:-1]:
        rows.append((f"theorem_2_execution(drop={h!r}, sizes={d}, horizon=2, step_lemma=False)",
                     "sat", lambda h=h: theorem_2_execution(h, d, horizon=2, step_lemma=False)))
    return rows


def report() -> list[tuple[str, str, str]]:
    """Run every query: (description, expected, actual)."""
    return [(name, expected, thunk()) for name, expected, thunk in queries()]


if __name__ == "__main__":
    ok = True
    for query, expected, actual in report():
        mark = "ok " if actual == expected else "BAD"
        ok &= actual == expected
        print(f"{mark} {query:72s} expected {expected:5s} got {actual}", flush=True)
    sys.exit(0 if ok else 1)
