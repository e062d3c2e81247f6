"""Fuzz targets: what the fuzzer needs to build a system and attack it.

A target is a small frozen description of a user's system (or a case study): a
factory ``make_system(seed, params) -> System`` plus the bounds that the
adversarial strategies use (command box, disturbance box) and named decision
module variants (the sound default and, for demonstrations, known-unsound ones).

Targets are named ``"module.path:attribute"`` (user code; the attribute is a
:class:`FuzzTarget` or a zero-argument callable returning one) or by a built-in
name from :data:`BUILTIN_TARGETS` (``"demo"``, ``"robots"``). Adding a target
(e.g. the aircraft case study) is a factory returning a :class:`FuzzTarget` and one
:func:`register_target` call (or one entry in :data:`BUILTIN_TARGETS`).
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from bbverify._validation import as_finite_array
from bbverify.certificates import AtRestCertificate, RolloutCertificate
from bbverify.checkers import Checker
from bbverify.decision import DecisionModule
from bbverify.errors import InvalidArgument, UnsupportedOperation
from bbverify.plant import Plant, SafetySpec
from bbverify.sequence import CommandSequence
from bbverify.verdict import CheckResult, Counterexample

__all__ = [
    "BUILTIN_TARGETS",
    "FuzzTarget",
    "System",
    "TruncatedRolloutChecker",
    "demo_target",
    "load_target",
    "register_target",
    "simple_target",
    "target_from_module",
]

FloatArray = NDArray[np.float64]


class System(NamedTuple):
    """One instance of a target, ready to run.

    Attributes
    ----------
    plant
        The plant that is simulated (assumed equal to the checker's model).
    checker
        The sound checker of the target (also used as the fuzzer's oracle).
    initial
        The initial stored sequence ``s0``, permanently safe from ``x0``.
    x0
        The initial state, shape ``(n,)``.
    nominal_ac
        The target's own AC, ``ac(x) -> z``.
    nominal_lbc
        The target's own LBC, ``lbc(x, z) -> t`` with ``t[0] == z``.
    spec
        The admissible states; a state with a negative margin is a violation.
    extra
        Target-specific data for the decision-module variants (e.g. scene
        parameters); empty by default.
    """

    plant: Plant
    checker: Checker
    initial: CommandSequence
    x0: FloatArray
    nominal_ac: Callable[[FloatArray], Any]
    nominal_lbc: Callable[[FloatArray, FloatArray], Any]
    spec: SafetySpec
    extra: Mapping[str, Any] = MappingProxyType({})


DMFactory = Callable[[System, "float | None"], DecisionModule]


def sound_dm(system: System, deadline: float | None) -> DecisionModule:
    """The default decision module: the target's checker, kernel re-check on."""
    return DecisionModule(system.checker, system.initial, deadline, recheck=True)


@dataclass(frozen=True)
class FuzzTarget:
    """A system the fuzzer can build and attack.

    Attributes
    ----------
    name
        Short name, used in reports and result tables.
    make_system
        ``make_system(seed, params) -> System``; ``params`` is a mapping of
        target-specific parameters (e.g. agent count, safety distance) for sweeps.
    command_low, command_high
        Bounds of the command entries that the adversarial strategies draw "in
        range" values from (they also draw outside on purpose); the strategies use
        the range ``[min(command_low), max(command_high)]`` for every entry, so a
        length-1 array serves targets whose command size depends on a parameter.
    disturbance_low, disturbance_high
        The disturbance box ``(d,)`` (``None`` for a deterministic plant); the fuzzer
        draws disturbances at its corners.
    steps
        Steps per fuzzed episode (one hypothesis example).
    dm_variants
        Named decision-module factories ``(system, deadline) -> DecisionModule``.
        ``"sound"`` is always present; the others are known-unsound variants kept to
        show that the fuzzer finds real violations.
    description
        One line for ``--help`` and reports.
    """

    name: str
    make_system: Callable[[int, Mapping[str, Any]], System]
    command_low: FloatArray
    command_high: FloatArray
    disturbance_low: FloatArray | None = None
    disturbance_high: FloatArray | None = None
    steps: int = 40
    dm_variants: Mapping[str, DMFactory] = field(default_factory=dict)
    description: str = ""

    def __post_init__(self) -> None:
        lo = as_finite_array(self.command_low, "command_low", ndim=1)
        hi = as_finite_array(self.command_high, "command_high", shape=lo.shape)
        if np.any(lo > hi):
            raise InvalidArgument(
                f"command_low, command_high: expected low <= high, got {lo} > {hi}"
            )
        object.__setattr__(self, "command_low", lo)
        object.__setattr__(self, "command_high", hi)
        if (self.disturbance_low is None) != (self.disturbance_high is None):
            raise InvalidArgument(
                "disturbance_low, disturbance_high: give both or neither"
            )
        if self.disturbance_low is not None:
            dlo = as_finite_array(self.disturbance_low, "disturbance_low", ndim=1)
            dhi = as_finite_array(self.disturbance_high, "disturbance_high", shape=dlo.shape)
            if np.any(dlo > dhi):
                raise InvalidArgument(
                    f"disturbance_low, disturbance_high: expected low <= high, got {dlo} > {dhi}"
                )
            object.__setattr__(self, "disturbance_low", dlo)
            object.__setattr__(self, "disturbance_high", dhi)
        if int(self.steps) != self.steps or self.steps < 1:
            raise InvalidArgument(f"steps: expected an integer >= 1, got {self.steps!r}")
        variants = dict(self.dm_variants)
        variants.setdefault("sound", sound_dm)
        object.__setattr__(self, "dm_variants", _FrozenMapping(variants))

    def build_dm(self, system: System, dm: str, deadline: float | None) -> DecisionModule:
        """The decision module variant ``dm`` for ``system``.

        Raises
        ------
        InvalidArgument
            If the target has no such variant.
        """
        factory = self.dm_variants.get(dm)
        if factory is None:
            raise InvalidArgument(
                f"dm: target {self.name!r} has no decision-module variant {dm!r}; "
                f"known: {sorted(self.dm_variants)}"
            )
        return factory(system, deadline)


class _FrozenMapping(Mapping[str, Any]):
    """A read-only mapping (targets are frozen, so are their variant tables)."""

    def __init__(self, data: Mapping[str, Any]) -> None:
        self._data = dict(data)

    def __getitem__(self, key: str) -> Any:
        return self._data[key]

    def __iter__(self) -> Any:
        return iter(self._data)

    def __len__(self) -> int:
        return len(self._data)

    def __repr__(self) -> str:
        return f"{{{', '.join(sorted(self._data))}}}"


class TruncatedRolloutChecker:
    """A deliberately UNSOUND checker: it checks only the first ``k`` states.

    It rolls the proposal out for ``k`` steps, skips the rest of the sequence and the
    terminal condition, and answers SAFE with a certificate whose terminal part is a
    false at-rest claim. The kernel would reject that certificate, so this checker is
    only "unsound" inside a decision module that trusts it (``recheck=False``), which
    is exactly how the demo's ``truncated`` variant is built. It exists to show that
    the fuzzer finds and shrinks real admissibility violations; never use it.

    Parameters
    ----------
    plant, spec
        The model and the admissible states.
    k
        Number of steps checked (>= 0).
    """

    def __init__(self, plant: Plant, spec: SafetySpec, k: int = 2) -> None:
        if int(k) != k or k < 0:
            raise InvalidArgument(f"k: expected an integer >= 0, got {k!r}")
        self.plant = plant
        self.spec = spec
        self.k = int(k)

    def check(self, x: FloatArray, proposal: CommandSequence) -> CheckResult:
        """Check states ``x_0 .. x_k`` only (UNSOUND: see the class docstring)."""
        state = np.asarray(x, dtype=np.float64)
        margins = []
        for i in range(self.k + 1):
            name, margin = self.spec.min_margin(state)
            if not margin >= 0:
                return CheckResult.unsafe(Counterexample(i, name, margin, state.copy()))
            margins.append(margin)
            if i < self.k:
                state = self.plant.step(state, proposal.command_at(i))
        lie = AtRestCertificate(state=state, command=proposal.last)
        cert = RolloutCertificate(
            x0=np.array(x), commands=proposal.commands, margins=np.array(margins),
            terminal=lie,
        )
        return CheckResult.safe(cert, float(min(margins)), f"UNSOUND: only {self.k} steps checked")


def simple_target(
    name: str,
    *,
    plant: Plant,
    checker: Checker,
    initial: CommandSequence,
    x0: Any,
    ac: Callable[[FloatArray], Any],
    lbc: Callable[[FloatArray, FloatArray], Any],
    command_bounds: tuple[float, float],
    spec: SafetySpec | None = None,
    disturbance_bounds: tuple[Any, Any] | None = None,
    steps: int = 40,
    dm_variants: Mapping[str, DMFactory] | None = None,
    description: str = "",
) -> FuzzTarget:
    """A target for one fixed system of your own, in a few lines.

    Parameters
    ----------
    name
        Name in reports.
    plant, checker, initial, x0, ac, lbc
        Your system: the plant, the DM's checker, the initial stored sequence
        (permanently safe from ``x0``), the initial state and your controllers.
    command_bounds
        ``(lo, hi)`` for every command entry (the strategies also draw outside).
    spec
        The admissible states (default: ``checker.spec``).
    disturbance_bounds
        ``(low, high)`` arrays of the disturbance box, for plants with disturbances.
    steps, dm_variants, description
        See :class:`FuzzTarget`.

    Raises
    ------
    InvalidArgument
        If no safety specification is given or found on the checker; and, from
        ``make_system``, when parameters are passed (this target has none).

    Examples
    --------
    >>> from bbverify import demo
    >>> from bbverify.checkers import AtRest, SimulationChecker
    >>> t = simple_target("cart", plant=demo.cart_plant(),
    ...     checker=SimulationChecker(demo.cart_plant(), demo.cart_spec(), AtRest()),
    ...     initial=CommandSequence([[0.0]]), x0=[1.0, 0.0], ac=demo.aggressive_ac(),
    ...     lbc=demo.braking_lbc, command_bounds=(-1.0, 1.0))
    >>> t.make_system(0, {}).x0.tolist()
    [1.0, 0.0]
    """
    spec = spec if spec is not None else getattr(checker, "spec", None)
    if not isinstance(spec, SafetySpec):
        raise InvalidArgument("spec: give the safety specification (the checker has no .spec)")
    if not isinstance(initial, CommandSequence):
        raise InvalidArgument(f"initial: expected a CommandSequence, got {type(initial).__name__}")
    state = as_finite_array(x0, "x0", shape=(plant.state_dim,))
    system = System(plant, checker, initial, state, ac, lbc, spec)

    def make_system(seed: int, params: Mapping[str, Any]) -> System:
        if params:
            raise InvalidArgument(f"params: target {name!r} takes no parameters, got {sorted(params)}")
        return system

    lo, hi = command_bounds
    dlo, dhi = (None, None) if disturbance_bounds is None else disturbance_bounds
    return FuzzTarget(
        name=name, make_system=make_system, command_low=np.array([float(lo)]),
        command_high=np.array([float(hi)]),
        disturbance_low=None if dlo is None else np.asarray(dlo, dtype=np.float64),
        disturbance_high=None if dhi is None else np.asarray(dhi, dtype=np.float64),
        steps=steps, dm_variants=dict(dm_variants or {}), description=description,
    )


# ----------------------------------------------------------------------------- demo


def _demo_system(seed: int, params: Mapping[str, Any]) -> System:
    from bbverify import demo
    from bbverify.checkers import AtRest, SimulationChecker

    unknown = set(params) - {"start", "target", "gain"}
    if unknown:
        raise InvalidArgument(
            f"params: the demo target takes start, target, gain; got unknown {sorted(unknown)}"
        )
    start = float(params.get("start", 1.0))
    if not demo.WALL_LO <= start <= demo.WALL_HI:
        raise InvalidArgument(
            f"params: start must lie between the walls [{demo.WALL_LO}, {demo.WALL_HI}], got {start}"
        )
    plant = demo.cart_plant()
    spec = demo.cart_spec()
    checker = SimulationChecker(plant, spec, AtRest())
    ac = demo.aggressive_ac(float(params.get("target", 9.0)), float(params.get("gain", 2.5)))
    return System(
        plant=plant, checker=checker, initial=CommandSequence(np.zeros((1, 1))),
        x0=np.array([start, 0.0]), nominal_ac=ac, nominal_lbc=demo.braking_lbc, spec=spec,
    )


def _demo_truncated_dm(system: System, deadline: float | None) -> DecisionModule:
    # The DM trusts an unsound checker: no kernel re-check (see TruncatedRolloutChecker).
    checker = TruncatedRolloutChecker(system.plant, system.spec, k=2)
    return DecisionModule(checker, system.initial, deadline, recheck=False)


def demo_target() -> FuzzTarget:
    """The built-in cart between walls (:mod:`bbverify.demo`).

    Variants: ``sound`` (simulation + at-rest certificate, kernel re-check) and
    ``truncated`` (UNSOUND: trusts a checker that looks two steps ahead only).
    Parameters: ``start`` (initial position), ``target`` and ``gain`` (nominal AC).
    """
    from bbverify import demo

    return FuzzTarget(
        name="demo",
        make_system=_demo_system,
        command_low=np.array([-demo.A_MAX]),
        command_high=np.array([demo.A_MAX]),
        steps=40,
        dm_variants={"truncated": _demo_truncated_dm},
        description="cart between walls at 0 and 10 (bbverify.demo), dt = 0.25",
    )


def _case_study_target(name: str, case_study: str, factory: str) -> Callable[[], FuzzTarget]:
    """A built-in target of a case study, loaded by name when first asked for.

    The factory is named as ``"module:function"`` and imported only then, so this
    module (the target types and the registry) never imports the case-study targets
    that build on it, and a missing case study is a clear error, not an import error.
    """

    def load() -> FuzzTarget:
        try:
            importlib.import_module(case_study)
        except ImportError as exc:
            raise UnsupportedOperation(
                f"target {name!r}: the {name} case study is not available ({exc})"
            ) from None
        module_name, _, attribute = factory.partition(":")
        target: FuzzTarget = getattr(importlib.import_module(module_name), attribute)()
        return target

    load.__name__ = f"{name}_target"
    return load


_robots_target = _case_study_target("robots", "bbverify.robots", "bbverify.fuzz.robots_target:robots_target")
_aircraft_target = _case_study_target(
    "aircraft", "bbverify.aircraft.checker", "bbverify.fuzz.aircraft_target:aircraft_target"
)


BUILTIN_TARGETS: dict[str, Callable[[], FuzzTarget]] = {
    "demo": demo_target,
    "robots": _robots_target,
    "aircraft": _aircraft_target,
}
"""Built-in target name -> zero-argument factory. Extend with :func:`register_target`."""


def register_target(name: str, factory: Callable[[], FuzzTarget]) -> None:
    """Make ``factory`` available as the built-in target ``name``.

    Raises
    ------
    InvalidArgument
        If ``name`` is empty, contains ``":"`` or ``factory`` is not callable.
    """
    if not isinstance(name, str) or not name or ":" in name:
        raise InvalidArgument(f"name: expected a non-empty name without ':', got {name!r}")
    if not callable(factory):
        raise InvalidArgument(f"factory: expected a callable, got {type(factory).__name__}")
    BUILTIN_TARGETS[name] = factory


_MODULE_NAMES = ("plant", "initial", "x0", "ac", "lbc", "command_bounds")


def target_from_module(module: Any) -> FuzzTarget:
    """The target a user module exposes.

    The module either has a ``fuzz_target`` (a :class:`FuzzTarget` or a callable
    returning one), or exposes its system as module attributes: ``plant``,
    ``checker`` (or ``spec``, checked by simulation with the at-rest terminal
    condition), ``initial``, ``x0``, ``ac``, ``lbc`` and ``command_bounds``
    (``(lo, hi)``), optionally ``disturbance_bounds`` and ``steps``.

    Raises
    ------
    InvalidArgument
        If an attribute is missing.
    """
    name = getattr(module, "__name__", "module")
    found = getattr(module, "fuzz_target", None)
    if found is not None:
        found = found() if callable(found) and not isinstance(found, FuzzTarget) else found
        if not isinstance(found, FuzzTarget):
            raise InvalidArgument(f"target: {name}.fuzz_target is not a FuzzTarget")
        return found
    missing = [a for a in _MODULE_NAMES if not hasattr(module, a)]
    if not hasattr(module, "checker") and not hasattr(module, "spec"):
        missing.append("checker (or spec)")
    if missing:
        raise InvalidArgument(
            f"target: module {name!r} has no fuzz_target and lacks {missing} "
            f"(expected {list(_MODULE_NAMES)} and a checker or spec)"
        )
    checker = getattr(module, "checker", None)
    spec = getattr(module, "spec", None)
    if checker is None:
        from bbverify.checkers import AtRest, SimulationChecker

        checker = SimulationChecker(module.plant, spec, AtRest())
    return simple_target(
        name, plant=module.plant, checker=checker, initial=module.initial, x0=module.x0,
        ac=module.ac, lbc=module.lbc, command_bounds=module.command_bounds, spec=spec,
        disturbance_bounds=getattr(module, "disturbance_bounds", None),
        steps=int(getattr(module, "steps", 40)),
    )


def load_target(spec: str | FuzzTarget) -> FuzzTarget:
    """Resolve a target by built-in name, ``"module.path:attribute"`` or module path.

    A module path without ``":"`` names a module that exposes its system (see
    :func:`target_from_module`).

    Raises
    ------
    InvalidArgument
        If the name is unknown, the module cannot be imported or the attribute is
        not a FuzzTarget (or a callable returning one).
    UnsupportedOperation
        If a built-in target is registered but not available in this installation.
    """
    if isinstance(spec, FuzzTarget):
        return spec
    if not isinstance(spec, str) or not spec:
        raise InvalidArgument(f"target: expected a name or 'module:attribute', got {spec!r}")
    if ":" not in spec:
        factory = BUILTIN_TARGETS.get(spec)
        if factory is not None:
            return factory()
        try:
            module = importlib.import_module(spec)
        except ImportError:
            raise InvalidArgument(
                f"target: unknown built-in target {spec!r}; known: {sorted(BUILTIN_TARGETS)} "
                "(or give 'module.path:attribute', or a module exposing the system)"
            ) from None
        return target_from_module(module)
    module_name, _, attr = spec.partition(":")
    try:
        module = importlib.import_module(module_name)
    except ImportError as exc:
        raise InvalidArgument(f"target: cannot import module {module_name!r} ({exc})") from None
    obj = getattr(module, attr, None)
    if obj is None:
        raise InvalidArgument(f"target: module {module_name!r} has no attribute {attr!r}")
    if not isinstance(obj, FuzzTarget) and callable(obj):
        obj = obj()
    if not isinstance(obj, FuzzTarget):
        raise InvalidArgument(
            f"target: {spec!r} is a {type(obj).__name__}, expected a FuzzTarget or a "
            "callable returning one"
        )
    return obj
