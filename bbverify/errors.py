"""The exception hierarchy of bbverify and reach.

Exceptions mean malformed input or a programming error. A proposal that fails its
safety check is *not* an exception: it is a rejection with a verdict and a reason.
"""

from __future__ import annotations

__all__ = [
    "BBVerifyError",
    "ControllerFault",
    "DimensionMismatch",
    "InvalidArgument",
    "InfeasibleSynthesis",
    "MalformedCertificate",
    "SynthesisError",
    "UnsupportedOperation",
]


class BBVerifyError(Exception):
    """Root of every exception raised on purpose by bbverify and reach."""


class InvalidArgument(BBVerifyError, ValueError):
    """An argument has the wrong type, value or content (NaN, inf, lo > hi, ...)."""


class DimensionMismatch(InvalidArgument):
    """Array shapes or set dimensions do not agree."""


class UnsupportedOperation(BBVerifyError, NotImplementedError):
    """The operation is not defined for these arguments (e.g. exact vertices in 5-D)."""


class MalformedCertificate(InvalidArgument):
    """A certificate cannot even be read: wrong fields, shapes or non-finite data.

    A well-formed certificate whose claims are false is not malformed: the kernel
    returns an UNSAFE or UNKNOWN verdict for it instead.
    """


class ControllerFault(BBVerifyError):
    """A black-box controller misbehaved (raised, hung, returned garbage).

    Raised only inside the isolation layer; ``BlackBoxSimplex.step`` turns it into a
    logged rejection and never lets it escape.
    """


class SynthesisError(BBVerifyError):
    """An untrusted synthesis (an SDP, an LMI) could not produce a certificate.

    Raised when the solver fails, reports an inaccurate or unknown status, or returns
    a result that the kernel does not re-check as SAFE even after backing off. A
    synthesis never returns an unchecked result: it raises this instead.

    Attributes
    ----------
    status
        The solver's status string ("" when the solver was not reached).
    """

    def __init__(self, message: str, status: str = "") -> None:
        super().__init__(message)
        self.status = status


class InfeasibleSynthesis(SynthesisError):
    """The synthesis problem has no solution (e.g. an unstabilisable pair (A, B), or
    constraints that exclude the origin, the centre of every candidate ellipsoid)."""
