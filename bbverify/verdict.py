"""Three-valued verdicts that carry their evidence."""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from bbverify.errors import InvalidArgument

if TYPE_CHECKING:
    from bbverify.certificates import Certificate

__all__ = ["CheckResult", "Counterexample", "Verdict"]


class Verdict(enum.Enum):
    """The answer to "is this sequence permanently safe from this state?".

    ``SAFE`` is backed by a certificate, ``UNSAFE`` by a replayed counterexample, and
    ``UNKNOWN`` (timeout, numerical trouble, an unsupported case) never counts as safe.
    """

    SAFE = "safe"
    UNSAFE = "unsafe"
    UNKNOWN = "unknown"


@dataclass(frozen=True)
class Counterexample:
    """The first violation found on a replayed rollout.

    Attributes
    ----------
    step
        Index of the violating state (0 is the current state); for a terminal
        failure, the index of the final state.
    constraint
        Name of the violated constraint (or of the failed terminal condition).
    margin
        The constraint's margin there (negative means violated).
    state
        The violating state, shape ``(n,)``.
    """

    step: int
    constraint: str
    margin: float
    state: NDArray[np.float64] = field(repr=False)


@dataclass(frozen=True)
class CheckResult:
    """A checker's verdict with its evidence.

    Use the constructors :meth:`safe`, :meth:`unsafe` and :meth:`unknown`.
    """

    verdict: Verdict
    reason: str
    certificate: Certificate | None = field(default=None, repr=False)
    counterexample: Counterexample | None = None
    min_margin: float = math.nan

    def __post_init__(self) -> None:
        if not isinstance(self.verdict, Verdict):
            raise InvalidArgument(f"verdict: expected a Verdict, got {self.verdict!r}")
        if self.verdict is Verdict.SAFE and self.certificate is None:
            raise InvalidArgument("certificate: a SAFE result must carry a certificate")
        if self.verdict is Verdict.UNSAFE and self.counterexample is None:
            raise InvalidArgument("counterexample: an UNSAFE result must carry one")

    @classmethod
    def safe(cls, certificate: Certificate, min_margin: float, reason: str = "certified") -> CheckResult:
        """A SAFE result backed by ``certificate``."""
        return cls(Verdict.SAFE, reason, certificate=certificate, min_margin=min_margin)

    @classmethod
    def unsafe(cls, counterexample: Counterexample, reason: str | None = None) -> CheckResult:
        """An UNSAFE result with the first violation."""
        text = reason or (
            f"constraint {counterexample.constraint!r} violated at step "
            f"{counterexample.step} (margin {counterexample.margin:.6g})"
        )
        return cls(
            Verdict.UNSAFE, text, counterexample=counterexample,
            min_margin=counterexample.margin,
        )

    @classmethod
    def unknown(cls, reason: str) -> CheckResult:
        """An UNKNOWN result; treated as a rejection."""
        return cls(Verdict.UNKNOWN, reason)

    @property
    def is_safe(self) -> bool:
        """True only for a SAFE verdict."""
        return self.verdict is Verdict.SAFE
