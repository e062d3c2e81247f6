"""Fuzz campaigns: hypothesis drives adversarial controllers against a target.

A campaign is a list of :class:`CampaignTask` (one target, DM variant, seed, number of
examples, parameters). :func:`run_task` runs one task in the current process: a
``@given`` function over (AC, LBC) pairs from :mod:`bbverify.testing`, a plan of
injected check faults and disturbances, executed programmatically with
``settings(max_examples=..., database=None)`` and ``hypothesis.seed(task.seed)``, so
a task is reproducible from its seed. Each example is one episode
(:func:`~bbverify.fuzz.episode.run_episode`). A violation makes hypothesis shrink
the example; the shrunk episode is saved as a replayable counterexample.

Every task returns one row of the results table with the fixed :data:`COLUMNS`,
whichever executor ran it, plus its per-step times for pooled percentiles.
"""

from __future__ import annotations

import hashlib
import importlib
import itertools
import json
import math
import time
from collections import Counter
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from bbverify.decision import Config, decide
from bbverify.errors import InvalidArgument
from bbverify.fuzz.episode import (
    EpisodeConfig,
    run_episode,
    save_counterexample,
)
from bbverify.fuzz.strategies import (
    FAULT_KINDS,
    HOSTILE,
    adversaries,
    check_fault_plans,
    disturbance_plans,
    hostile_adversaries,
    parse_faults,
)
from bbverify.fuzz.targets import FuzzTarget, System, load_target
from bbverify.isolation import check_clock

__all__ = [
    "COLUMNS",
    "FAULT_COLUMNS",
    "REJECTION_COLUMNS",
    "CampaignTask",
    "TaskOutcome",
    "hostile_tasks",
    "run_task",
    "split_task",
    "sweep",
]

REJECTION_COLUMNS = (
    "unsafe", "unknown", "check-timeout", "check-error", "check-garbage",
    "kernel-rejected", "kernel-failed", "no-kernel", "other",
)
FAULT_COLUMNS = (
    "ac-raise", "ac-hang", "ac-invalid", "ac-crash",
    "lbc-raise", "lbc-hang", "lbc-invalid", "lbc-wrong-first", "lbc-crash", "other-fault",
    *FAULT_KINDS,
)
COLUMNS = (
    "target", "dm", "seed", "params", "faults", "hostile", "isolation", "deadline_clock", "examples",
    "episodes", "steps", "accepted", "violations", "violating_episodes", "stored_losses",
    "escaped_exceptions", "hung_steps", "tampered", "leaked_fds",
    *(f"rejected:{c}" for c in REJECTION_COLUMNS),
    *(f"fault:{c}" for c in FAULT_COLUMNS),
    "median_step_ms", "p99_step_ms", "wall_s", "counterexample", "first_loss",
)
"""The columns of every results table, local or Dask."""


@dataclass(frozen=True)
class CampaignTask:
    """One unit of a campaign (runs in one process).

    Attributes
    ----------
    target
        Built-in target name or ``"module:attribute"``.
    dm
        Decision-module variant (``"sound"`` or a known-unsound one).
    seed
        Seeds hypothesis and the system factory.
    examples
        Hypothesis examples (episodes before shrinking).
    params
        Target parameters, as sorted ``(name, value)`` pairs (JSON-compatible values).
    faults
        Fault kinds to inject (subset of :data:`~bbverify.fuzz.strategies.FAULT_KINDS`).
    steps
        Steps per episode (None: the target's default).
    ac_deadline, lbc_deadline, check_deadline
        Seconds; see :class:`~bbverify.fuzz.episode.EpisodeConfig`.
    oracle
        Re-check the stored sequence with the sound checker after every step.
    shrink
        Let hypothesis shrink a violating example.
    out_dir
        Where counterexamples are saved (None: not saved).
    adversaries
        ``None`` (the strategies of :mod:`bbverify.testing`) or ``"module:attribute"``
        naming a factory ``(target, system, deadline) -> SearchStrategy[(ac, lbc)]``
        of your own (a string, so that the task still travels to worker processes).
    hostile
        With ``"hostile"`` in ``faults``: the attack class of
        :mod:`bbverify.testing.hostile` this task draws from (None: every class;
        :func:`hostile_tasks` makes one task per class).
    isolation
        ``None`` or ``"process"``: where the controllers run.
    deadline_clock
        ``"cpu"`` (default) or ``"wall"``; see :class:`~bbverify.fuzz.episode.EpisodeConfig`.
    """

    target: str
    dm: str = "sound"
    seed: int = 0
    examples: int = 100
    params: tuple[tuple[str, Any], ...] = ()
    faults: tuple[str, ...] = ()
    steps: int | None = None
    ac_deadline: float | None = 0.02
    lbc_deadline: float | None = 0.02
    check_deadline: float | None = 0.1
    oracle: bool = True
    shrink: bool = True
    out_dir: str | None = None
    adversaries: str | None = None
    hostile: str | None = None
    isolation: str | None = None
    deadline_clock: str = "cpu"

    def __post_init__(self) -> None:
        check_clock(self.deadline_clock, "deadline_clock")
        if int(self.examples) != self.examples or self.examples < 1:
            raise InvalidArgument(f"examples: expected an integer >= 1, got {self.examples!r}")
        if int(self.seed) != self.seed or self.seed < 0:
            raise InvalidArgument(f"seed: expected an integer >= 0, got {self.seed!r}")
        object.__setattr__(self, "faults", parse_faults(self.faults))
        if self.hostile is not None:
            from bbverify.testing.hostile import HOSTILE_CLASSES

            if self.hostile not in HOSTILE_CLASSES:
                raise InvalidArgument(f"hostile: expected one of {list(HOSTILE_CLASSES)}, got {self.hostile!r}")
            if HOSTILE not in self.faults:
                object.__setattr__(self, "faults", (*self.faults, HOSTILE))
        if self.isolation not in (None, "process"):
            raise InvalidArgument(f"isolation: expected None or 'process', got {self.isolation!r}")
        params = self.params.items() if isinstance(self.params, Mapping) else self.params
        object.__setattr__(self, "params", tuple(sorted((str(k), v) for k, v in params)))


@dataclass
class TaskOutcome:
    """A task's row of the results table and its raw per-step times (seconds)."""

    row: dict[str, Any]
    step_times: NDArray[np.float64] = field(repr=False)


class _Violation(Exception):
    """Raised inside the hypothesis body to make it shrink a violating episode."""


def _percentile_ms(times: NDArray[np.float64], q: float) -> float:
    return float(np.percentile(times, q) * 1e3) if times.size else math.nan


def _resolve(spec: str) -> Any:
    module_name, sep, attr = spec.partition(":")
    if not sep:
        raise InvalidArgument(f"adversaries: expected 'module:attribute', got {spec!r}")
    try:
        fn = getattr(importlib.import_module(module_name), attr)
    except (ImportError, AttributeError) as exc:
        raise InvalidArgument(f"adversaries: cannot load {spec!r} ({exc})") from None
    if not callable(fn):
        raise InvalidArgument(f"adversaries: {spec!r} is not callable")
    return fn


def _warm_up(target: FuzzTarget, system: System, dm: str) -> None:
    """One untimed decision on the initial sequence before the campaign starts.

    The first check of a process pays for lazy imports, compiled kernels and caches
    (measured on the robots target: 7 ms against 2 ms for the next ones). Inside a
    deadline that first-call cost is load-dependent noise, and a campaign's results
    must depend on its seed, not on the machine's mood: a real-time loop warms up
    before it goes live, and so does a campaign. The warm-up's outcome is discarded.
    """
    try:
        warm = target.build_dm(system, dm, None)
        decide(warm.checker, system.x0, system.initial, Config(), getattr(warm.checker, "problem", None))
    except Exception:  # the campaign itself reports what goes wrong
        return


def run_task(task: CampaignTask) -> TaskOutcome:
    """Run one campaign task in this process and return its row.

    Notes
    -----
    ``violations`` is 1 when hypothesis found (and shrank) a violating example and
    0 otherwise (hypothesis stops at its first failure); ``violating_episodes``
    counts every episode that ended in a violation, shrinking replays included.
    ``steps`` counts every executed step, shrinking replays included.
    """
    from hypothesis import HealthCheck, Phase, given, settings
    from hypothesis import seed as hseed
    from hypothesis import strategies as st

    started = time.perf_counter()
    target = load_target(task.target)
    params = dict(task.params)
    system = target.make_system(task.seed, params)
    _warm_up(target, system, task.dm)
    steps = int(task.steps or target.steps)
    config = EpisodeConfig(
        steps=steps, ac_deadline=task.ac_deadline, lbc_deadline=task.lbc_deadline,
        check_deadline=task.check_deadline, oracle=task.oracle, isolation=task.isolation,
        deadline_clock=task.deadline_clock,
    )
    totals: dict[str, Any] = {
        "episodes": 0, "steps": 0, "accepted": 0, "violating": 0, "losses": 0,
        "rejections": Counter(), "faults": Counter(), "first_loss": "",
        "escaped": 0, "hung": 0, "tampered": 0, "leaked_fds": 0,
    }
    hostile = HOSTILE in task.faults
    times: list[float] = []
    last_failure: dict[str, Any] = {}

    if hostile:
        from bbverify.testing.hostile import HOSTILE_CLASSES

        classes = HOSTILE_CLASSES if task.hostile is None else (task.hostile,)
        controllers: Any = st.one_of(*(hostile_adversaries(target, system, c, task.ac_deadline) for c in classes))
    else:
        factory = adversaries if task.adversaries is None else _resolve(task.adversaries)
        controllers = factory(target, system, task.ac_deadline)
    strategy = st.tuples(
        controllers,
        check_fault_plans(task.faults, steps, system, task.check_deadline),
        disturbance_plans(target, task.faults, steps),
    )

    def body(drawn: tuple[Any, list[str], list[Any]]) -> None:
        pair, plan, ws = drawn
        attack = pair if hostile else None
        ac, lbc = (pair.ac, pair.lbc) if hostile else pair
        result = run_episode(
            target, system, ac, lbc, dm=task.dm, config=config,
            check_faults=plan, disturbances=ws, attack=attack,
            # Recording reads the controllers' answers, which a hostile answer notices.
            record=not hostile,
        )
        totals["episodes"] += 1
        totals["steps"] += result.steps
        totals["accepted"] += result.accepted
        totals["losses"] += len(result.losses)
        if result.losses and not totals["first_loss"]:
            totals["first_loss"] = result.losses[0]
        totals["rejections"].update(result.rejections)
        totals["faults"].update(result.faults)
        totals["escaped"] += result.escaped
        totals["hung"] += result.hung
        totals["tampered"] += result.tampered
        totals["leaked_fds"] += result.leaked_fds
        if result.escapes and not totals["first_loss"]:
            totals["first_loss"] = f"escaped: {result.escapes[0]}"
        times.extend(result.step_times)
        if result.violation is not None:
            totals["violating"] += 1
            last_failure["result"] = result
            last_failure["recipe"] = {"ac": repr(ac)[:2000], "lbc": repr(lbc)[:2000],
                                      "check_faults": repr(plan)[:2000], "attack": repr(attack)}
            raise _Violation(json.dumps(result.violation))

    phases = [Phase.explicit, Phase.generate] + ([Phase.shrink] if task.shrink else [])
    test = settings(
        max_examples=task.examples, database=None, deadline=None, phases=phases,
        suppress_health_check=list(HealthCheck), report_multiple_bugs=False,
        print_blob=False, derandomize=False,
    )(given(strategy)(body))
    test = hseed(task.seed)(test)
    violations = 0
    counterexample = ""
    row_params = json.dumps(params, sort_keys=True)
    try:
        test()
    except _Violation:
        violations = 1
        # Hypothesis re-runs the shrunk example last, so this is the minimal one.
        failure = last_failure["result"]
        recipe = last_failure["recipe"]
        if hostile:
            # Hostile episodes are not recorded (see body): report the attack instead.
            counterexample = f"{recipe['attack']}: {failure.violation}"[:500]
        elif task.out_dir is not None:
            digest = hashlib.sha1(row_params.encode()).hexdigest()[:8]
            name = f"{target.name}-{task.dm}-seed{task.seed}-{digest}.json"
            path = save_counterexample(
                Path(task.out_dir) / name, target=task.target, params=params, dm=task.dm,
                seed=task.seed, config=config, result=failure, recipe=recipe,
            )
            counterexample = str(path)
    arr = np.asarray(times, dtype=np.float64)
    row: dict[str, Any] = {
        "target": target.name, "dm": task.dm, "seed": task.seed,
        "params": row_params, "faults": ",".join(task.faults),
        "hostile": task.hostile or ("all" if hostile else ""), "isolation": task.isolation or "",
        "deadline_clock": task.deadline_clock,
        "examples": task.examples, "episodes": totals["episodes"], "steps": totals["steps"],
        "accepted": totals["accepted"], "violations": violations,
        "violating_episodes": totals["violating"], "stored_losses": totals["losses"],
        "escaped_exceptions": totals["escaped"], "hung_steps": totals["hung"],
        "tampered": totals["tampered"], "leaked_fds": totals["leaked_fds"],
    }
    for c in REJECTION_COLUMNS:
        row[f"rejected:{c}"] = int(totals["rejections"].get(c, 0))
    for c in FAULT_COLUMNS:
        row[f"fault:{c}"] = int(totals["faults"].get(c, 0))
    row.update({
        "median_step_ms": _percentile_ms(arr, 50), "p99_step_ms": _percentile_ms(arr, 99),
        "wall_s": time.perf_counter() - started, "counterexample": counterexample,
        "first_loss": totals["first_loss"],
    })
    return TaskOutcome(row={c: row[c] for c in COLUMNS}, step_times=arr)


def hostile_tasks(task: CampaignTask) -> list[CampaignTask]:
    """One task per attack class of :mod:`bbverify.testing.hostile` when ``task``
    injects ``hostile`` without naming a class (a campaign row per class), else ``[task]``.

    The examples are shared out over the classes (at least one each), seeds are
    consecutive.
    """
    if HOSTILE not in task.faults or task.hostile is not None:
        return [task]
    from bbverify.testing.hostile import HOSTILE_CLASSES

    n = len(HOSTILE_CLASSES)
    base, extra = divmod(task.examples, n)
    return [
        CampaignTask(**{**task.__dict__, "hostile": cls, "seed": task.seed + i,
                        "examples": max(1, base + (i < extra))})
        for i, cls in enumerate(HOSTILE_CLASSES)
    ]


def split_task(task: CampaignTask, parts: int) -> list[CampaignTask]:
    """Split ``task`` into ``parts`` tasks with consecutive seeds and shared examples."""
    if int(parts) != parts or parts < 1:
        raise InvalidArgument(f"parts: expected an integer >= 1, got {parts!r}")
    parts = min(int(parts), task.examples)
    base, extra = divmod(task.examples, parts)
    out = []
    for i in range(parts):
        fields = {**task.__dict__, "seed": task.seed + i, "examples": base + (i < extra)}
        out.append(CampaignTask(**fields))
    return out


def sweep(
    target: str,
    grid: Mapping[str, Sequence[Any]],
    seeds: Iterable[int],
    **task_fields: Any,
) -> list[CampaignTask]:
    """The tasks of a parameter sweep: every combination of ``grid`` for every seed.

    Examples
    --------
    >>> tasks = sweep("demo", {"start": [1.0, 5.0]}, seeds=range(3), examples=10)
    >>> len(tasks), tasks[0].params
    (6, (('start', 1.0),))
    """
    names = sorted(grid)
    for name in names:
        if isinstance(grid[name], str) or not isinstance(grid[name], Sequence) or not grid[name]:
            raise InvalidArgument(f"grid: {name!r} must map to a non-empty list of values")
    tasks = []
    for values in itertools.product(*(grid[n] for n in names)):
        for s in seeds:
            tasks.append(CampaignTask(target, seed=int(s), params=tuple(zip(names, values)), **task_fields))
    return tasks
