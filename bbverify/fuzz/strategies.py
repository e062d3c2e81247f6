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

__all__ = ["FAULT_KINDS", "adversaries", "check_fault_plans", "disturbance_plans", "parse_faults"]

FAULT_KINDS = (*CHECK_FAULTS, "disturbance")
"""What ``--faults`` accepts (``all`` selects every kind)."""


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
    if "all" in items:
        return FAULT_KINDS
    bad = sorted(set(items) - set(FAULT_KINDS))
    if bad:
        raise InvalidArgument(f"faults: unknown kinds {bad}; expected a comma-separated subset of {list(FAULT_KINDS)}, or 'all'")
    return tuple(k for k in FAULT_KINDS if k in items)


def check_fault_plans(faults: Sequence[str], steps: int) -> st.SearchStrategy[list[str]]:
    """Per-step plans of injected check faults (mostly none, shrinking towards none)."""
    kinds = [k for k in faults if k in CHECK_FAULTS]
    if not kinds:
        return st.just([])
    # "" first so that hypothesis shrinks towards fault-free steps.
    step = st.one_of(st.just(""), st.sampled_from(kinds))
    return st.lists(step, min_size=0, max_size=steps)


def disturbance_plans(target: FuzzTarget, faults: Sequence[str], steps: int) -> st.SearchStrategy[list[Any]]:
    """Per-step disturbances at the corners of the target's disturbance box."""
    if "disturbance" not in faults or target.disturbance_low is None:
        return st.just([])
    lo, hi = target.disturbance_low, target.disturbance_high
    assert hi is not None
    d = lo.shape[0]
    corner = st.lists(st.booleans(), min_size=d, max_size=d).map(
        lambda bits: np.where(np.array(bits, dtype=bool), hi, lo)
    )
    return st.lists(st.one_of(st.none(), corner), min_size=0, max_size=steps)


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
    """A strategy of ``(ac, lbc)`` pairs from every strategy in :mod:`bbverify.testing`.

    Parameters
    ----------
    target, system
        What the controllers attack (command bounds, plant, spec, nominal LBC).
    deadline
        The controllers' deadline; hanging controllers hang past it.
    """
    testing = _testing()
    factory = getattr(testing, "adversarial_pairs", None)
    if factory is None:
        raise UnsupportedOperation(
            "bbverify.testing has no adversarial_pairs(...) strategy: update "
            "bbverify.fuzz.strategies.adversaries to its interface"
        )
    if deadline is not None and deadline <= 0:
        raise InvalidArgument(f"deadline: expected a number > 0 or None, got {deadline!r}")
    return factory(
        plant=system.plant, spec=system.spec, low=target.command_low,
        high=target.command_high, nominal_lbc=system.nominal_lbc, deadline=deadline,
    )  # type: ignore[no-any-return]
