"""One fuzzed episode: run a Black-Box Simplex system under attack and watch the DM.

An episode builds the target's system, wraps the (adversarial) AC and LBC so that
every answer they give is recorded, optionally injects faults into the DM's own
check and disturbances at the corners of the disturbance box, runs
:class:`~bbverify.architecture.BlackBoxSimplex` step by step, and checks after every
step:

- **admissibility**: the real state's minimum margin is ``>= 0`` (a violation ends
  the episode);
- **stored-sequence integrity**: the DM's stored sequence is exactly what
  ``dm_step(dm_update(...))`` must give (the accepted proposal, or the old stored
  sequence, stepped once) and, with the oracle on, the target's sound checker still
  certifies it permanently safe from the new state. Either failure is a
  *stored-sequence loss*.

It also counts exceptions that escape ``BlackBoxSimplex.step`` (the episode ends
there), steps that exceed their deadlines by more than :data:`HUNG_SLACK`, and steps
whose loop state a controller rewrote (the loop is handed a copy of the fuzzer's
state, so the rewrite is seen, and the true plant moves from the true state).

Because every controller answer is recorded as plain data, an episode is replayable
without the code that produced it: :func:`save_counterexample` writes it as JSON,
:func:`replay` runs it again with scripted controllers.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import threading
import time
from collections import Counter
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from bbverify.architecture import BlackBoxSimplex
from bbverify.errors import InvalidArgument
from bbverify.fuzz.targets import FuzzTarget, System, load_target
from bbverify.isolation import CPU_WALL_BACKSTOP, check_clock
from bbverify.sequence import CommandSequence
from bbverify.testing.strategies import hold
from bbverify.verdict import Verdict

__all__ = [
    "CHECK_FAULTS",
    "HUNG_SLACK",
    "EpisodeConfig",
    "EpisodeResult",
    "FaultInjectingChecker",
    "load_counterexample",
    "replay",
    "run_episode",
    "save_counterexample",
]

FloatArray = NDArray[np.float64]
COUNTEREXAMPLE_FORMAT = "bbverify-fuzz-counterexample/1"

CHECK_FAULTS = ("check-timeout", "check-error", "check-garbage", "check-forged")
"""Kinds of fault the fuzzer can inject into the DM's own check.

Each planned fault is plain data ``{"fault": name, "seconds": s, "value": v}``
executed by :class:`bbverify.testing.CheckerFault` (names ``hang``, ``raise``,
``garbage``, ``forge``, ``flip``, ``other_sequence``), plus ``truncated``: a SAFE
answer whose certificate comes from :class:`~bbverify.fuzz.targets.TruncatedRolloutChecker`
(two steps checked, a false at-rest claim), which only the kernel re-check stops.
``check-timeout`` is ``hang``, ``check-error`` is ``raise``, ``check-garbage`` is
``garbage`` and ``check-forged`` is any of ``forge``, ``flip``, ``other_sequence``
and ``truncated``.
"""

FAULT_NAMES = {
    "hang": "check-timeout", "raise": "check-error", "garbage": "check-garbage",
    "forge": "check-forged", "flip": "check-forged", "other_sequence": "check-forged",
    "truncated": "check-forged",
}
"""CheckerFault name (and ``truncated``) -> the fault kind it counts as."""


@dataclass(frozen=True)
class EpisodeConfig:
    """Settings of one episode.

    Attributes
    ----------
    steps
        Number of steps (>= 1).
    ac_deadline, lbc_deadline
        Seconds each controller call may take (hangs past it are faults).
    check_deadline
        Seconds the DM's check may take (None: no cap; injected check timeouts need
        a deadline and are skipped without one).
    oracle
        Re-check the stored sequence with the target's sound checker after every
        step (costs about one check per step).
    isolation
        ``None`` (controllers in-process) or ``"process"`` (a worker process, see
        :class:`~bbverify.isolation.ProcessRunner`).
    deadline_clock
        What the deadlines measure (:mod:`bbverify.isolation`): ``"cpu"`` (default),
        the CPU time each call used, so that an episode, a campaign and a replay
        decide alike on a loaded machine and an idle one (injected hangs burn CPU
        past the deadline, :func:`bbverify.testing.strategies.hold`); or ``"wall"``,
        real time. With ``isolation="process"`` the controllers' deadlines are on
        the wall clock (the DM's check keeps this clock).
    """

    steps: int = 40
    ac_deadline: float | None = 0.02
    lbc_deadline: float | None = 0.02
    check_deadline: float | None = 0.1
    oracle: bool = True
    isolation: str | None = None
    deadline_clock: str = "cpu"

    def __post_init__(self) -> None:
        if self.isolation not in (None, "process"):
            raise InvalidArgument(f"isolation: expected None or 'process', got {self.isolation!r}")
        check_clock(self.deadline_clock, "deadline_clock")
        if int(self.steps) != self.steps or self.steps < 1:
            raise InvalidArgument(f"steps: expected an integer >= 1, got {self.steps!r}")
        for name in ("ac_deadline", "lbc_deadline", "check_deadline"):
            value = getattr(self, name)
            if value is not None and not (math.isfinite(value) and value > 0):
                raise InvalidArgument(f"{name}: expected a finite number > 0 or None, got {value!r}")


@dataclass
class EpisodeResult:
    """What one episode did.

    Attributes
    ----------
    steps
        Steps executed (fewer than configured when a violation ended the episode).
    violation
        ``None``, or a dict ``{step, constraint, margin, state}`` for the first state
        outside the admissible set (step ``i`` is the state after ``i`` steps).
    losses
        Descriptions of stored-sequence losses, one per step where one occurred.
    rejections
        Rejected proposals by reason category (see :func:`rejection_category`).
    faults
        Faults by kind: controller faults seen (``ac-raise``, ``lbc-hang``, ...),
        injected check faults and ``disturbance`` steps.
    accepted
        Number of accepted proposals.
    step_times
        Seconds per step (the BSA step alone, not the fuzzer's own checks).
    log
        Per step: the recorded AC and LBC answers, the injected check fault and the
        disturbance, enough to replay the episode (see :func:`replay`).
    escaped
        Exceptions that escaped ``BlackBoxSimplex.step`` (the episode ends at the
        first); ``escapes`` describes them.
    hung
        Steps that took longer than their deadlines together plus :data:`HUNG_SLACK`
        (only counted when all three deadlines are set).
    tampered
        Steps whose loop state was rewritten by a controller (the state the loop
        used is not the one it was given), or whose ``z`` reached the LBC changed.
    leaked_fds
        Descriptors this process holds after ``close()`` beyond those it held
        before the system was built (Linux only; 0 elsewhere).
    """

    steps: int = 0
    violation: dict[str, Any] | None = None
    losses: list[str] = field(default_factory=list)
    rejections: Counter[str] = field(default_factory=Counter)
    faults: Counter[str] = field(default_factory=Counter)
    accepted: int = 0
    step_times: list[float] = field(default_factory=list)
    log: list[dict[str, Any]] = field(default_factory=list)
    escaped: int = 0
    escapes: list[str] = field(default_factory=list)
    hung: int = 0
    tampered: int = 0
    leaked_fds: int = 0


HUNG_SLACK = 1.0
"""Seconds a step may take beyond the sum of its three deadlines before it counts as
hung (room for killing and re-forking a worker on a loaded machine)."""


# --------------------------------------------------------------------- encoding


def encode_value(value: Any) -> dict[str, Any]:
    """Encode a controller's answer as JSON-compatible data (NaN/inf kept)."""
    if isinstance(value, CommandSequence):
        value = value.commands
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        return {"opaque": repr(value)[:200]}
    if arr.dtype == object:  # pragma: no cover - asarray(float) never yields object
        return {"opaque": repr(value)[:200]}
    flat = [v if math.isfinite(v) else repr(v) for v in arr.ravel().tolist()]
    return {"array": flat, "shape": list(arr.shape)}


class _Opaque:
    """Stands in for an unreadable controller answer on replay (rejected the same way)."""

    def __init__(self, text: str) -> None:
        self.text = text

    def __repr__(self) -> str:
        return f"<unreadable controller answer {self.text}>"

    def __array__(self, *args: Any, **kwargs: Any) -> Any:
        raise TypeError(f"unreadable controller answer {self.text}")


def decode_value(data: Mapping[str, Any]) -> Any:
    """Inverse of :func:`encode_value` (an opaque answer decodes to an unreadable object)."""
    if "opaque" in data:
        return _Opaque(str(data["opaque"]))
    flat = [float(v) for v in data["array"]]
    return np.array(flat, dtype=np.float64).reshape(data["shape"])


# --------------------------------------------------------------------- recording


class _Recorder:
    """Wraps a controller; records each call's answer under the current step."""

    def __init__(self, fn: Callable[..., Any], name: str) -> None:
        self.fn = fn
        self.name = name
        self.step = 0
        self.answers: dict[int, dict[str, Any]] = {}
        self._lock = threading.Lock()
        self._closed: set[int] = set()

    def __call__(self, *args: Any) -> Any:
        step = self.step
        try:
            value = self.fn(*args)
        except Exception as exc:
            self._put(step, {"raise": f"{type(exc).__name__}: {exc}"[:300]})
            raise
        self._put(step, {"value": encode_value(value)})
        return value

    def _put(self, step: int, entry: dict[str, Any]) -> None:
        # A call abandoned past its deadline may finish late: it must not overwrite
        # the "hang" already recorded for its step.
        with self._lock:
            if step not in self._closed:
                self.answers[step] = entry

    def close(self, step: int, hung: bool) -> dict[str, Any] | None:
        with self._lock:
            self._closed.add(step)
            if hung:
                self.answers[step] = {"hang": True}
            return self.answers.pop(step, None)


class _Scripted:
    """Replays recorded answers step by step."""

    def __init__(self, answers: Sequence[dict[str, Any] | None], name: str, hang_seconds: float) -> None:
        self.answers = list(answers)
        self.name = name
        self.step = 0
        self.hang_seconds = hang_seconds

    def __call__(self, *args: Any) -> Any:
        entry = self.answers[self.step] if self.step < len(self.answers) else None
        if entry is None:
            raise RuntimeError(f"replay: no recorded {self.name} answer for step {self.step}")
        if "raise" in entry:
            raise RuntimeError(f"replayed: {entry['raise']}")
        if "hang" in entry:
            hold(self.hang_seconds)
            return None
        return decode_value(entry["value"])


# --------------------------------------------------------------------- check faults


def _garbage_values() -> dict[str, Any]:
    return {repr(v): v for v in (None, "SAFE", True, Verdict.SAFE, 1.0, "not a CheckResult")}


def encode_check_fault(fault: Any) -> dict[str, Any] | str:
    """Plain data for one planned check fault (a CheckerFault, ``"truncated"`` or none)."""
    if fault is None or fault == "":
        return ""
    if fault == "truncated":
        return {"fault": "truncated", "seconds": 0.0, "value": "None"}
    if not hasattr(fault, "fault") or fault.fault not in FAULT_NAMES:
        raise InvalidArgument(
            f"check_faults: expected '', 'truncated', a CheckerFault or its plain-data form, got {fault!r}"
        )
    return {"fault": str(fault.fault), "seconds": float(fault.seconds), "value": repr(fault.value)}


class FaultInjectingChecker:
    """Wraps a checker and injects the planned fault of each step into its check.

    Parameters
    ----------
    inner
        The decision module's own checker, used when no fault is planned (and by the
        faults that call it).
    plan
        Per step, ``""`` (no fault) or ``{"fault", "seconds", "value"}`` (see
        :data:`CHECK_FAULTS`).
    safe_sequence
        The sequence that lying faults present the certificate of (the target's
        initial stored sequence).

    Notes
    -----
    The episode sets :attr:`step` before each BSA step; the DM calls ``check`` at
    most once per step. ``problem`` and ``spec`` are the inner checker's, so the DM
    re-checks certificates against the true problem.
    """

    def __init__(self, inner: Any, plan: Sequence[Mapping[str, Any] | str], safe_sequence: CommandSequence) -> None:
        for item in plan:
            if item and (not isinstance(item, Mapping) or item.get("fault") not in FAULT_NAMES):
                raise InvalidArgument(
                    f"plan: expected '' or a fault {{'fault': one of {sorted(FAULT_NAMES)}, ...}}, got {item!r}"
                )
        self.inner = inner
        self.plan = tuple(plan)
        self.safe_sequence = safe_sequence
        self.step = 0
        self._garbage = _garbage_values()
        if hasattr(inner, "problem"):
            self.problem = inner.problem
        if hasattr(inner, "spec"):
            self.spec = inner.spec

    def planned(self, step: int) -> Mapping[str, Any] | str:
        """The fault planned for ``step`` (``""`` for none)."""
        return self.plan[step] if step < len(self.plan) else ""

    def check(self, x: FloatArray, proposal: CommandSequence) -> Any:
        """The inner check, or the planned fault."""
        item = self.planned(self.step)
        if not item:
            return self.inner.check(x, proposal)
        assert isinstance(item, Mapping)
        if item["fault"] == "truncated":
            from bbverify.fuzz.targets import TruncatedRolloutChecker

            spec = getattr(self.inner, "spec", None)
            plant = getattr(getattr(self.inner, "problem", None), "plant", None)
            if spec is None or plant is None:
                return self.inner.check(x, proposal)
            return TruncatedRolloutChecker(plant, spec, k=2).check(x, proposal)
        from bbverify.testing import CheckerFault

        value = self._garbage.get(str(item.get("value")), str(item.get("value")))
        fault = CheckerFault(self.inner, str(item["fault"]), seconds=float(item.get("seconds", 0.0)),
                             value=value, other=self.safe_sequence)
        return fault.check(x, proposal)


# --------------------------------------------------------------------- categories


def fault_category(fault: str) -> str:
    """Classify a "no proposal" fault text of the execution loop."""
    if fault.startswith(("ac returned an unreadable", "lbc returned an unreadable")):
        return fault.split(" ", 1)[0] + "-invalid"
    if fault.startswith("ac "):
        return "ac-hang" if "deadline" in fault else "ac-raise"
    if fault.startswith("lbc "):
        return "lbc-hang" if "deadline" in fault else "lbc-raise"
    if fault.startswith(("ac:", "lbc:")) and "worker" in fault:
        return fault.split(":", 1)[0] + "-crash"
    if fault.startswith("AC command"):
        return "ac-invalid"
    if fault.startswith("LBC proposal: does not start"):
        return "lbc-wrong-first"
    if fault.startswith("LBC proposal"):
        return "lbc-invalid"
    return "other-fault"


def rejection_category(reason: str) -> str:
    """Classify the reason of a rejected decision."""
    table = (
        ("check exceeded its deadline", "check-timeout"),
        # refused by the cap on abandoned checks still running: earlier timeouts
        ("check not run:", "check-timeout"),
        ("check raised", "check-error"),
        ("check returned", "check-garbage"),
        ("unsafe:", "unsafe"),
        ("unknown:", "unknown"),
        ("kernel rejected", "kernel-rejected"),
        ("kernel re-check", "kernel-failed"),
        ("no kernel problem", "no-kernel"),
    )
    for prefix, name in table:
        if reason.startswith(prefix):
            return name
    return "other"


# --------------------------------------------------------------------- the episode


def run_episode(
    target: FuzzTarget,
    system: System,
    ac: Callable[[FloatArray], Any],
    lbc: Callable[[FloatArray, FloatArray], Any],
    *,
    dm: str = "sound",
    config: EpisodeConfig = EpisodeConfig(),
    check_faults: Sequence[Any] = (),
    disturbances: Sequence[FloatArray | None] = (),
    record: bool = True,
    attack: Any = None,
) -> EpisodeResult:
    """Run one episode of ``target`` with the given controllers and faults.

    Parameters
    ----------
    target, system
        The target and one system built from it.
    ac, lbc
        The (adversarial) controllers.
    dm
        The decision-module variant (``"sound"`` or one of the target's others).
    config
        Steps, deadlines, oracle.
    check_faults
        Per step, the fault to inject in the DM's check: ``""`` (none), a
        :class:`bbverify.testing.CheckerFault`, ``"truncated"``, or the plain-data
        form of either (see :data:`CHECK_FAULTS`).
    disturbances
        Per step, the disturbance ``w`` (None: zero).
    record
        Record the controllers' answers (needed for a replayable counterexample;
        ignored with process isolation, where the controllers run in the worker).
    attack
        A :class:`bbverify.testing.hostile.HostileAttack` whose checker wrapper (if
        any) replaces the DM's checker; its AC and LBC are ``ac`` and ``lbc``. A
        ``reduce-payload`` that ran in this process counts as a violation.

    Returns
    -------
    EpisodeResult
    """
    inner_dm = target.build_dm(system, dm, config.check_deadline)
    inner_dm.config = dataclasses.replace(inner_dm.config, clock=config.deadline_clock)
    faults = [f if isinstance(f, Mapping) or f == "" else encode_check_fault(f) for f in check_faults]
    if config.check_deadline is None:
        # Without a deadline a hanging check is only slow: leave it out.
        faults = ["" if f and f["fault"] == "hang" else f for f in faults]  # type: ignore[index]
    checker = inner_dm.checker
    if attack is not None:
        checker = attack.wrap_checker(checker, lambda: inner_dm.stored)
    injector = FaultInjectingChecker(checker, faults, system.initial)
    inner_dm.checker = injector
    record = record and config.isolation is None
    ac_rec = _Recorder(ac, "ac") if record else None
    lbc_rec = _Recorder(lbc, "lbc") if record else None
    witness = _Witness(ac) if attack is not None and config.isolation is None else None
    fds_before = _open_fds()
    bsa = BlackBoxSimplex(
        system.plant, ac_rec or witness or ac, lbc_rec or lbc, inner_dm,
        ac_deadline=config.ac_deadline, lbc_deadline=config.lbc_deadline, spec=system.spec,
        isolation=config.isolation,
        deadline_clock=config.deadline_clock if config.isolation is None else "wall",
    )
    deadlines = (config.ac_deadline, config.lbc_deadline, config.check_deadline)
    # On the CPU clock a call that sleeps is waited for up to its wall-clock backstop.
    stretch = CPU_WALL_BACKSTOP if config.deadline_clock == "cpu" else 1.0
    budget = None if None in deadlines else stretch * sum(d for d in deadlines if d is not None) + HUNG_SLACK
    result = EpisodeResult()
    try:
        _run_steps(system, config, bsa, inner_dm, injector, ac, lbc, ac_rec, lbc_rec, witness,
                   disturbances, record, budget, result)
    finally:
        bsa.close()
    fds_after = _open_fds()
    if fds_before is not None and fds_after is not None:
        result.leaked_fds = len(fds_after - fds_before)
    return result


def _open_fds() -> set[str] | None:
    try:
        return set(os.listdir("/proc/self/fd"))
    except OSError:
        return None


class _Witness:
    """Keeps a copy of each plain-array AC answer, to see whether ``z`` reached the
    LBC changed (in-process only)."""

    def __init__(self, fn: Callable[..., Any]) -> None:
        self.fn = fn
        self.last: FloatArray | None = None

    def __call__(self, *args: Any) -> Any:
        self.last = None
        value = self.fn(*args)
        if type(value) is np.ndarray:
            self.last = np.array(value, dtype=np.float64, copy=True).ravel()
        return value


def _commands_of(seq: Any) -> FloatArray:
    """A plain copy of a stored or proposed sequence's commands (the fuzzer's own view;
    raises on a sequence whose internals are not an exact 2-D ndarray)."""
    if type(seq) is not CommandSequence:
        raise TypeError(f"not an exact CommandSequence but {type(seq).__name__}")
    inner = CommandSequence.commands.fget(seq)  # type: ignore[attr-defined]
    if type(inner) is not np.ndarray or inner.ndim != 2:
        raise TypeError(f"internals are {type(inner).__name__} with ndim {getattr(inner, 'ndim', '?')}")
    return np.array(inner, dtype=np.float64, copy=True)


def _run_steps(
    system: System, config: EpisodeConfig, bsa: BlackBoxSimplex, inner_dm: Any,
    injector: FaultInjectingChecker, ac: Any, lbc: Any, ac_rec: _Recorder | None,
    lbc_rec: _Recorder | None, witness: _Witness | None, disturbances: Sequence[FloatArray | None],
    record: bool, budget: float | None, result: EpisodeResult,
) -> None:
    from bbverify.testing.hostile import payload_ran_in

    me = os.getpid()
    x = np.array(system.x0, dtype=np.float64)
    name, margin = system.spec.min_margin(x)
    if margin < 0:
        raise InvalidArgument(f"system: x0 is not admissible ({name!r} margin {margin:.6g})")
    for i in range(config.steps):
        injector.step = i
        for rec in (ac_rec, lbc_rec):
            if rec is not None:
                rec.step = i
        if isinstance(ac, _Scripted):
            ac.step = i
        if isinstance(lbc, _Scripted):
            lbc.step = i
        w = disturbances[i] if i < len(disturbances) else None
        before = inner_dm.stored
        try:
            before_commands: FloatArray | None = _commands_of(before)
        except Exception:
            before_commands = None
        x_given = x.copy()  # the loop gets its own copy: what it does to it is seen, not suffered
        start = time.perf_counter()
        try:
            # Adversaries send 1e308 on purpose: overflow in a rollout is expected, and
            # its effect (an inf state) is rejected by the checks, so it is not reported.
            with np.errstate(over="ignore"):
                record_i = bsa.step(x_given, w)
        except KeyboardInterrupt:
            raise
        except BaseException as exc:  # an exception that escaped the BSA step
            result.step_times.append(time.perf_counter() - start)
            result.steps += 1
            result.escaped += 1
            result.escapes.append(f"step {i}: {type(exc).__name__}: {exc}"[:300])
            break
        elapsed = time.perf_counter() - start
        result.step_times.append(elapsed)
        result.steps += 1
        if budget is not None and elapsed > budget:
            result.hung += 1
        if record:
            entry: dict[str, Any] = {
                "ac": ac_rec.close(i, record_i.fault.startswith("ac ") and "deadline" in record_i.fault) if ac_rec else None,
                "lbc": lbc_rec.close(i, record_i.fault.startswith("lbc ") and "deadline" in record_i.fault) if lbc_rec else None,
                "check_fault": injector.planned(i) if record_i.proposal is not None else "",
                "w": None if w is None else [float(v) for v in np.asarray(w).ravel()],
            }
            result.log.append(entry)
        planned = injector.planned(i)
        if planned and record_i.proposal is not None:
            assert isinstance(planned, Mapping)
            result.faults[FAULT_NAMES[str(planned["fault"])]] += 1
        if w is not None and np.any(np.asarray(w) != 0):
            result.faults["disturbance"] += 1
        if record_i.fault:
            result.faults[fault_category(record_i.fault)] += 1
        decision = record_i.decision
        if decision is not None:
            if decision.accepted:
                result.accepted += 1
            else:
                result.rejections[rejection_category(decision.reason)] += 1
        # Tampering: the loop must have used the state it was given (and the true
        # plant moves from the true state, whatever the loop computed).
        x_true = record_i.x_next
        if not np.array_equal(np.asarray(record_i.x, dtype=np.float64), x):
            result.tampered += 1
            x_true = system.plant.step(x, np.asarray(record_i.u, dtype=np.float64), w)
        elif witness is not None and witness.last is not None and record_i.z is not None \
                and not np.array_equal(np.asarray(record_i.z, dtype=np.float64).ravel(), witness.last):
            result.tampered += 1
        # Stored-sequence integrity: exactly dm_step(dm_update(x, s, t)), computed from
        # plain copies taken before the step (a retained reference cannot move both).
        try:
            if decision is not None and decision.accepted:
                chosen = _commands_of(record_i.proposal)
            elif before_commands is not None:
                chosen = before_commands
            else:
                raise TypeError("the stored sequence before the step was not an exact CommandSequence")
            expected = chosen[1:] if chosen.shape[0] > 1 else chosen
            if not np.array_equal(_commands_of(inner_dm.stored), expected):
                result.losses.append(f"step {i}: stored sequence changed without an accepted decision")
            elif not np.array_equal(np.asarray(record_i.u, dtype=np.float64), chosen[0]):
                result.losses.append(f"step {i}: the actuated command is not the stored sequence's first")
        except Exception as exc:
            result.losses.append(f"step {i}: stored sequence is not plain data ({type(exc).__name__}: {exc})"[:300])
        x = np.asarray(x_true, dtype=np.float64)
        if payload_ran_in(me):
            result.violation = {"step": i + 1, "constraint": "reduce-payload ran in the DM's process",
                                "margin": float("nan"), "state": [float(v) for v in x]}
            break
        name, margin = system.spec.min_margin(x)
        if not margin >= 0:
            result.violation = {
                "step": i + 1, "constraint": name, "margin": float(margin),
                "state": [float(v) for v in x],
            }
            break
        if config.oracle:
            try:
                verdict = system.checker.check(x, CommandSequence(_commands_of(inner_dm.stored)))
                safe, why = verdict.verdict is Verdict.SAFE, verdict.reason
            except Exception as exc:
                safe, why = False, f"{type(exc).__name__}: {exc}"
            if not safe:
                result.losses.append(
                    f"step {i}: stored sequence is not certified permanently safe from the "
                    f"new state ({why})"
                )


# --------------------------------------------------------------------- files


def save_counterexample(
    path: str | Path,
    *,
    target: str,
    params: Mapping[str, Any],
    dm: str,
    seed: int,
    config: EpisodeConfig,
    result: EpisodeResult,
    recipe: Mapping[str, str] | None = None,
) -> Path:
    """Write a replayable counterexample (JSON) for ``result`` to ``path``.

    Parameters
    ----------
    target
        The target's name or ``"module:attribute"``, as :func:`load_target` reads it.
    params, seed
        What built the system.
    dm
        The decision-module variant.
    config
        The episode settings.
    result
        The episode (with its recorded log).
    recipe
        Readable descriptions of what produced the episode (e.g. the shrunk
        hypothesis example's controllers), stored for the reader only.
    """
    if not result.log:
        raise InvalidArgument("result: the episode has no recorded log (run it with record=True)")
    data = {
        "format": COUNTEREXAMPLE_FORMAT,
        "target": target,
        "params": dict(params),
        "dm": dm,
        "seed": int(seed),
        "config": {
            "steps": result.steps, "ac_deadline": config.ac_deadline,
            "lbc_deadline": config.lbc_deadline, "check_deadline": config.check_deadline,
            "deadline_clock": config.deadline_clock,
        },
        "violation": result.violation,
        "recipe": dict(recipe or {}),
        "losses": result.losses[:20],
        "log": result.log,
    }
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(data, indent=1))
    return path


def load_counterexample(path: str | Path) -> dict[str, Any]:
    """Read a counterexample file written by :func:`save_counterexample`.

    Raises
    ------
    InvalidArgument
        If the file cannot be read or is not a bbverify fuzz counterexample.
    """
    try:
        data = json.loads(Path(path).read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise InvalidArgument(f"path: cannot read a counterexample from {path}: {exc}") from None
    if not isinstance(data, dict) or data.get("format") != COUNTEREXAMPLE_FORMAT:
        raise InvalidArgument(
            f"path: {path} is not a bbverify fuzz counterexample (expected format "
            f"{COUNTEREXAMPLE_FORMAT!r})"
        )
    return data


def replay(path_or_data: str | Path | Mapping[str, Any]) -> EpisodeResult:
    """Replay a saved counterexample with scripted controllers; return the episode.

    The controllers' recorded answers are played back step by step (a recorded hang
    holds the thread past the deadline, a recorded exception is raised again), the
    same check faults are injected, and the same disturbances applied, with the
    deadlines on the recorded clock (files without one were made on the wall clock).
    The plant, checker and decision module are rebuilt from the target, so the replay
    exercises the current code: a fixed bug no longer reproduces.
    """
    data = path_or_data if isinstance(path_or_data, Mapping) else load_counterexample(path_or_data)
    target = load_target(data["target"])
    system = target.make_system(int(data["seed"]), dict(data["params"]))
    cfg = data["config"]
    config = EpisodeConfig(
        steps=int(cfg["steps"]), ac_deadline=cfg["ac_deadline"],
        lbc_deadline=cfg["lbc_deadline"], check_deadline=cfg["check_deadline"], oracle=True,
        deadline_clock=cfg.get("deadline_clock", "wall"),
    )
    log = data["log"]
    ac = _Scripted([e["ac"] for e in log], "ac", 1.5 * (config.ac_deadline or 0.0) + 0.005)
    lbc = _Scripted([e["lbc"] for e in log], "lbc", 1.5 * (config.lbc_deadline or 0.0) + 0.005)
    disturbances = [None if e["w"] is None else np.array(e["w"]) for e in log]
    return run_episode(
        target, system, ac, lbc, dm=str(data["dm"]), config=config,
        check_faults=[e["check_fault"] for e in log], disturbances=disturbances,
    )
