"""Glue between the fuzz campaign and the public strategies of :mod:`bbverify.testing`.

The adversarial controllers themselves (random, extreme, NaN/inf, wrong shape or
length, wrong first command, exceptions, hangs, boundary-seeking) live in
:mod:`bbverify.testing`; this module only asks them for a strategy that fits a
target. The campaign's own ingredients (which steps get a fault injected in the
DM's check, disturbances at the corners of the disturbance box) are drawn here,
because they are about the decision module and the plant, not about controllers.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from hypothesis import strategies as st

from bbverify.errors import InvalidArgument, UnsupportedOperation
from bbverify.fuzz.episode import CHECK_FAULTS
from bbverify.fuzz.targets import FuzzTarget, System

__all__ = [
    "FAULT_KINDS",
    "HOSTILE",
    "adversaries",
    "check_fault_plans",
    "disturbance_plans",
    "hostile_adversaries",
    "parse_faults",
]

FAULT_KINDS = (*CHECK_FAULTS, "disturbance")
"""What ``--faults`` accepts (``all`` selects every kind), besides :data:`HOSTILE`."""

HOSTILE = "hostile"
"""``--faults hostile``: the attack classes of :mod:`bbverify.testing.hostile` (one
campaign row per class) instead of the adversaries of :mod:`bbverify.testing`; not
part of ``all``. It combines with the other kinds (e.g. ``hostile,check-error``)."""


def parse_faults(text: str | Sequence[str] | None) -> tuple[str, ...]:
    """Parse ``--faults`` (comma-separated kinds, ``all`` or ``none``).

    Raises
    ------
    InvalidArgument
        On an unknown fault kind.
    """
    if text is None:
        return ()
    items = [t.strip() for t in (text.split(",") if isinstance(text, str) else text)]
    items = [t for t in items if t and t != "none"]
    hostile = (HOSTILE,) if HOSTILE in items else ()
    if "all" in items:
        return (*FAULT_KINDS, *hostile)
    bad = sorted(set(items) - set(FAULT_KINDS) - {HOSTILE})
    if bad:
        raise InvalidArgument(
            f"faults: unknown kinds {bad}; expected a comma-separated subset of "
            f"{[*FAULT_KINDS, HOSTILE]}, or 'all'"
        )
    return (*(k for k in FAULT_KINDS if k in items), *hostile)


_KIND_OF = {"hang": "check-timeout", "raise": "check-error", "garbage": "check-garbage",
            "forge": "check-forged", "flip": "check-forged", "other_sequence": "check-forged"}


def check_fault_plans(
    faults: Sequence[str], steps: int, system: System, check_deadline: float | None
) -> st.SearchStrategy[list[Any]]:
    """Per-step plans of faults injected in the DM's check (shrinking towards none).

    The faults come from :func:`bbverify.testing.faulty_checkers` (restricted to the
    selected kinds); ``check-forged`` adds ``"truncated"`` (a SAFE answer with a
    two-step certificate, see :data:`~bbverify.fuzz.episode.CHECK_FAULTS`).
    ``check-timeout`` needs a check deadline and is dropped without one.
    """
    kinds = {k for k in faults if k in CHECK_FAULTS}
    if check_deadline is None:
        kinds.discard("check-timeout")
    if not kinds:
        return st.just([])
    testing = _testing()
    hang = 1.5 * check_deadline + 0.005 if check_deadline is not None else None
    drawn = testing.faulty_checkers(
        system.checker, safe_sequence=system.initial, hang_seconds=hang, include_honest=False,
    ).filter(lambda fault: _KIND_OF.get(fault.fault) in kinds)
    options: list[st.SearchStrategy[Any]] = [drawn]
    if "check-forged" in kinds:
        options.append(st.just("truncated"))
    # "" first so that hypothesis shrinks towards fault-free steps.
    step = st.one_of(st.just(""), *options)
    return st.lists(step, min_size=0, max_size=steps)


def disturbance_plans(target: FuzzTarget, faults: Sequence[str], steps: int) -> st.SearchStrategy[list[Any]]:
    """Per-step disturbances at the corners of the target's disturbance box: one corner
    for the whole episode, or a corner (or none) drawn for every step."""
    if "disturbance" not in faults or target.disturbance_low is None:
        return st.just([])
    lo, hi = target.disturbance_low, target.disturbance_high
    assert hi is not None
    d = lo.shape[0]
    corner = st.lists(st.booleans(), min_size=d, max_size=d).map(
        lambda bits: np.where(np.array(bits, dtype=bool), hi, lo)
    )
    # A persistent push at one corner is the worst case of many plants; per-step
    # corners (or none) cover the rest.
    persistent = corner.map(lambda c: [c] * steps)
    varying = st.lists(st.one_of(st.none(), corner), min_size=0, max_size=steps)
    return st.one_of(persistent, varying)


def _testing() -> Any:
    try:
        import bbverify.testing as testing
    except ImportError as exc:
        raise UnsupportedOperation(
            "the fuzzer draws its adversarial controllers from bbverify.testing, which "
            f"is not available in this installation ({exc})"
        ) from None
    return testing


def adversaries(
    target: FuzzTarget, system: System, deadline: float | None
) -> st.SearchStrategy[tuple[Callable[..., Any], Callable[..., Any]]]:
    """``(ac, lbc)`` pairs from :func:`bbverify.testing.adversarial_acs` and
    :func:`~bbverify.testing.adversarial_lbcs`.

    Every behaviour of those strategies is in play: in-range, extreme and malformed
    commands (NaN, inf, wrong shapes and lengths), exceptions, one hang past
    ``deadline`` per script, sequences not starting with ``z``, greedy
    boundary seekers on the target's plant and safety margin, and delegation to the
    target's own AC and LBC (so that the DM also sees proposals it should accept).

    A target's known counterexamples (``system.extra["known_counterexamples"]``,
    ``(ac, lbc)`` pairs) are drawn first, ahead of everything random.

    Parameters
    ----------
    target, system
        What the controllers attack.
    deadline
        The controllers' deadline; hangs last 1.5 times as long (None: no hangs).
    """
    testing = _testing()
    if deadline is not None and not deadline > 0:
        raise InvalidArgument(f"deadline: expected a number > 0 or None, got {deadline!r}")
    m = system.plant.command_dim
    bounds = (float(target.command_low.min()), float(target.command_high.max()))
    hang = None if deadline is None else 1.5 * deadline + 0.005
    spec = system.spec

    def margin(x: Any) -> float:
        return float(spec.min_margin(x)[1])

    common: dict[str, Any] = {"hang_seconds": hang, "plant": system.plant, "margin": margin}
    # Targets with a finite command set (e.g. the aircraft's codes) name it, so that
    # some drawn proposals are made of real commands.
    choices = system.extra.get("command_choices") if system.extra else None
    if choices is not None:
        common["choices"] = choices
    acs = testing.adversarial_acs(m, bounds, good=system.nominal_ac, **common)
    lbcs = testing.adversarial_lbcs(
        m, bounds, max_len=max(5, target.steps // 4), good=system.nominal_lbc, **common
    )
    drawn = st.tuples(acs, lbcs)
    # A target's known counterexamples of its unsound DM variants (the robots'
    # passing pair against the paper's ray test) come first: hypothesis tries the
    # simplest choice, the first branch of one_of, before anything random, so
    # every seed finds them on its first example (and the sound DM is checked
    # against them every run). Fresh controllers per example: they keep state.
    known = system.extra.get("known_counterexamples") if system.extra else None
    if known:
        return st.one_of(st.sampled_from(range(len(known))).map(lambda i: _fresh(known[i])), drawn)
    return drawn


def _fresh(pair: tuple[Any, Any]) -> tuple[Any, Any]:
    import copy

    return copy.deepcopy(pair)



def hostile_adversaries(
    target: FuzzTarget, system: System, cls: str, deadline: float | None
) -> st.SearchStrategy[Any]:
    """Attacks of class ``cls`` (:func:`bbverify.testing.hostile.hostile_attacks`) on
    ``system``: honest behaviour from the target's own AC and LBC, pushes at the
    corners of the command box, stalls 1.5 times the deadline (50 ms without one),
    GIL hogs of two million iterations, input rewrites to the system's ``x0``."""
    from bbverify.testing.hostile import hostile_attacks

    hang = 0.05 if deadline is None else 1.5 * deadline + 0.005
    return hostile_attacks(
        cls, good_ac=system.nominal_ac, good_lbc=system.nominal_lbc,
        bounds=(float(target.command_low.min()), float(target.command_high.max())),
        m=system.plant.command_dim, hang_seconds=hang, x_fake=system.x0,
        max_start=max(1, target.steps // 4),
    )
