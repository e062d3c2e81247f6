"""The trusted kernel: re-checks certificates independently of their producers.

The kernel imports only the standard library, numpy, ``reach`` and the plain-data
modules of bbverify (certificates, verdicts, errors, the plant protocol). It never
imports a solver, torch, a controller or a case study (a test enforces this).

Every claim of a certificate is re-derived: rollouts are re-simulated with the
problem's plant, every margin is re-evaluated with the problem's safety
specification, and the terminal evidence is re-checked by the function registered
for its certificate type. Nothing the producer computed is reused except as the
thing to be checked.
"""

from __future__ import annotations

import numbers
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any, TypeVar

import numpy as np
from numpy.typing import NDArray

from bbverify.boundary import trusted_certificate, trusted_sequence, trusted_state
from bbverify.certificates import Certificate
from bbverify.errors import InvalidArgument, MalformedCertificate
from bbverify.kernel._guard import identical
from bbverify.plant import Plant, SafetySpec
from bbverify.verdict import CheckResult

__all__ = ["Invariant", "Problem", "check", "check_proposal", "register"]

FloatArray = NDArray[np.float64]
C = TypeVar("C", bound=Certificate)
CheckFn = Callable[[Any, "Problem"], CheckResult]

_CHECKS: dict[type[Certificate], CheckFn] = {}


@dataclass(frozen=True)
class Invariant:
    """A user-supplied invariant set for :class:`~bbverify.certificates.InvariantCertificate`.

    Attributes
    ----------
    contains
        Membership test ``x -> bool``.
    assumption
        The argument that makes the set forward invariant and admissible, in words
        (it is an assumption of the problem, reported with every verdict that uses it).
    """

    contains: Callable[[FloatArray], bool]
    assumption: str

    def __post_init__(self) -> None:
        if not callable(self.contains):
            raise InvalidArgument(
                f"contains: expected a membership test x -> bool, got {type(self.contains).__name__}"
            )
        if not isinstance(self.assumption, str):
            raise InvalidArgument(
                f"assumption: expected the invariance argument as text, got "
                f"{type(self.assumption).__name__}"
            )


@dataclass(frozen=True)
class Problem:
    """What the kernel trusts: the plant model and the admissible states.

    Attributes
    ----------
    plant
        The model; assumed equal to the real plant (the architecture's assumption).
    spec
        The admissible states.
    invariants
        Named user invariants, for invariant terminal certificates.
    tolerance
        Every margin must be ``>= tolerance`` (an outward allowance for rounding).
    extra
        Case-specific trusted parameters (e.g. agent layout), read by registered checks.
    command_spec
        Admissible commands (e.g. an acceleration bound), as margins over a command
        ``(m,)``; ``None`` admits every finite command.
    """

    plant: Plant
    spec: SafetySpec
    invariants: Mapping[str, Invariant] = field(default_factory=dict)
    tolerance: float = 0.0
    extra: Mapping[str, Any] = field(default_factory=dict)
    command_spec: SafetySpec | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.plant, Plant):
            raise InvalidArgument(
                f"plant: expected a Plant (state_dim, command_dim, disturbance_dim, step), got "
                f"{type(self.plant).__name__}"
            )
        if not isinstance(self.spec, SafetySpec):
            raise InvalidArgument(f"spec: expected a SafetySpec, got {type(self.spec).__name__}")
        if self.command_spec is not None and not isinstance(self.command_spec, SafetySpec):
            raise InvalidArgument(
                f"command_spec: expected a SafetySpec or None, got {type(self.command_spec).__name__}"
            )
        tol = self.tolerance
        if isinstance(tol, bool) or not isinstance(tol, numbers.Real) or not 0 <= tol < float("inf"):
            raise InvalidArgument(f"tolerance: expected a finite number >= 0, got {tol!r}")
        for name in ("invariants", "extra"):
            value = getattr(self, name)
            if not isinstance(value, Mapping):
                raise InvalidArgument(f"{name}: expected a mapping, got {type(value).__name__}")
            # Read-only copies: whoever else holds the mapping given here (a checker
            # the DM took this problem from, say) cannot change the problem later.
            object.__setattr__(self, name, MappingProxyType(dict(value)))


def register(cert_type: type[C]) -> Callable[[Callable[[C, Problem], CheckResult]], Callable[[C, Problem], CheckResult]]:
    """Decorator: register the kernel check for one certificate type.

    A registered check is part of the trusted base of every problem that uses its
    certificate type; it must re-derive every claim. A check, once registered, is
    never replaced: importing some other module cannot swap the kernel's check of a
    certificate type for a lenient one through this API.

    Raises
    ------
    InvalidArgument
        If another check is already registered for ``cert_type``.
    """

    def wrap(fn: Callable[[C, Problem], CheckResult]) -> Callable[[C, Problem], CheckResult]:
        known = _CHECKS.get(cert_type)
        if known is not None and known is not fn:
            raise InvalidArgument(
                f"register: a kernel check for {cert_type.__name__} is already registered "
                f"({getattr(known, '__qualname__', known)!s}); checks are never replaced"
            )
        _CHECKS[cert_type] = fn
        return fn

    return wrap


def check(cert: Certificate, problem: Problem) -> CheckResult:
    """Re-check ``cert`` against ``problem``.

    ``cert`` is first canonicalised by :func:`bbverify.boundary.trusted_certificate`
    (exact registered type, every field read once into plain data); the registered
    check then reads only that canonical copy.

    Returns
    -------
    CheckResult
        SAFE (with the canonical copy of ``cert``) when every claim re-derives, UNSAFE
        with the first violation found on replay, UNKNOWN when the kernel cannot decide
        (e.g. numerical trouble).

    Raises
    ------
    MalformedCertificate
        If ``cert`` has no registered check or malformed fields.
    """
    if not isinstance(problem, Problem):
        raise InvalidArgument(f"problem: expected a kernel Problem, got {type(problem).__name__}")
    return _check_canonical(trusted_certificate(cert), problem)


def _check_canonical(cert: Certificate, problem: Problem) -> CheckResult:
    """Run the registered check on a certificate that came through the boundary."""
    fn = _CHECKS.get(type(cert))
    if fn is None:
        raise MalformedCertificate(
            f"cert: no kernel check is registered for {type(cert).__name__}; "
            f"known: {sorted(t.__name__ for t in _CHECKS)}"
        )
    try:
        return fn(cert, problem)
    except MalformedCertificate:
        raise
    except FloatingPointError as exc:
        return CheckResult.unknown(f"kernel: floating-point trouble: {exc}")


def check_proposal(
    cert: Certificate, problem: Problem, x: FloatArray, commands: FloatArray
) -> CheckResult:
    """Re-check ``cert`` as evidence for the sequence ``commands`` applied from ``x``.

    A sequence-level certificate names its subject in two fields, ``x0`` (the state
    the sequence starts from) and ``commands`` (the sequence, shape ``(k, m)``). Both
    must equal the decision's own state and proposal bit for bit (signs of zero
    included, :func:`bbverify.kernel._guard.identical`); otherwise the
    certificate proves something about another sequence and the result is UNKNOWN.
    Then :func:`check` re-derives the certificate's claims.

    The certificate is canonicalised once, first
    (:func:`bbverify.boundary.trusted_certificate`); the subject comparison and the
    re-derivation both read that one canonical copy, never ``cert`` again, so a field
    that answers differently on each read cannot pass the comparison with one value and
    the re-check with another.
    """
    if not isinstance(problem, Problem):
        raise InvalidArgument(f"problem: expected a kernel Problem, got {type(problem).__name__}")
    canonical = trusted_certificate(cert)
    x = trusted_state(x, name="x")
    commands = trusted_sequence(commands, name="commands").commands
    subject_x = getattr(canonical, "x0", None)
    subject_u = getattr(canonical, "commands", None)
    if subject_x is None or subject_u is None:
        raise MalformedCertificate(
            f"cert: {type(canonical).__name__} does not name its subject (fields x0, commands)"
        )
    if not identical(subject_x, x):
        return CheckResult.unknown("kernel: the certificate is about a different state")
    if not identical(subject_u, commands):
        return CheckResult.unknown("kernel: the certificate is about a different sequence")
    return _check_canonical(canonical, problem)


# The built-in checks register themselves on import.
from bbverify.kernel import _rollout as _rollout  # noqa: E402
from bbverify.kernel import divergence as _divergence  # noqa: E402, F401
from bbverify.kernel import lyapunov as _lyapunov  # noqa: E402, F401
from bbverify.kernel import reach_certificate as _reach_certificate  # noqa: E402, F401
from bbverify.kernel import rpi as _rpi  # noqa: E402, F401  # RPI hold terminal (issue 15)
