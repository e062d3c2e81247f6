"""Certificates: frozen, plain-data evidence that a command sequence is permanently safe.

A certificate holds no search logic. The kernel (:mod:`bbverify.kernel`) re-derives
every claim from the plant model and the safety specification; a certificate is
therefore only as strong as the kernel's check of it, never as the producer's word.

Every certificate serialises to a JSON-compatible dict (:func:`to_dict`) and back
(:func:`from_dict`), so that it can be stored and re-checked elsewhere.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
from numpy.typing import NDArray

from bbverify.errors import MalformedCertificate

__all__ = [
    "AtRestCertificate",
    "Certificate",
    "InvariantCertificate",
    "RolloutCertificate",
    "TerminalCertificate",
    "from_dict",
    "load_certificate",
    "register_certificate",
    "save_certificate",
    "to_dict",
]

FloatArray = NDArray[np.float64]

_REGISTRY: dict[str, type[Certificate]] = {}


def register_certificate(cls: type[Certificate]) -> type[Certificate]:
    """Class decorator: make a certificate type known to :func:`from_dict`.

    A kind, once registered, keeps its class: registering another class under it
    (which would make the kernel refuse every certificate of the original class and
    load files as the newcomer) raises :class:`~bbverify.errors.MalformedCertificate`.
    """
    known = _REGISTRY.get(cls.kind)
    if known is not None and known is not cls:
        raise MalformedCertificate(
            f"register_certificate: kind {cls.kind!r} is already registered to "
            f"{known.__module__}.{known.__qualname__}"
        )
    _REGISTRY[cls.kind] = cls
    return cls


@dataclass(frozen=True)
class Certificate:
    """Base of all certificates. Subclasses are frozen dataclasses of plain data."""

    kind: ClassVar[str] = "certificate"
    #: Fields allowed to be +-inf at load (informative values such as a single
    #: aircraft's "minimum separation"); every other float must be finite. NaN is
    #: never allowed.
    infinite_ok: ClassVar[frozenset[str]] = frozenset({"margins"})

    def validate(self) -> None:
        """Type-specific load-time checks (physical bounds); raise MalformedCertificate.

        Called by :func:`from_dict` after the generic checks (no NaN anywhere, no inf
        outside :attr:`infinite_ok`). The kernel re-validates what it uses: this is
        defence in depth, not the proof.
        """


@dataclass(frozen=True)
class TerminalCertificate(Certificate):
    """Evidence that repeating ``command`` forever from ``state`` stays admissible.

    Attributes
    ----------
    state
        The final state of the rollout, shape ``(n,)``.
    command
        The repeated last command, shape ``(m,)``.
    """

    kind: ClassVar[str] = "terminal"
    state: FloatArray = field(repr=False)
    command: FloatArray = field(repr=False)


@register_certificate
@dataclass(frozen=True)
class AtRestCertificate(TerminalCertificate):
    """The state is a fixed point of the plant under the repeated command.

    Claim: ``f(state, command, 0) == state`` exactly (bit for bit), and ``state`` is
    admissible. Then repeating the command keeps the state forever, so it stays
    admissible. Sound for deterministic plants only. The float plant is a
    deterministic function, so the iterated float plant stays at ``state`` too: no
    rounding allowance is needed.

    Claims (re-derived): ``state``, ``command``. Parameters: none.
    """

    kind: ClassVar[str] = "at_rest"


@register_certificate
@dataclass(frozen=True)
class InvariantCertificate(TerminalCertificate):
    """The state lies in a user-supplied invariant set.

    Claim: ``state`` is in the set named ``invariant`` of the problem. The problem's
    author asserts (and is responsible for) the set being forward invariant under
    the repeated command for every disturbance and contained in the admissible
    states; the kernel checks membership and admissibility of ``state``.

    Claims (re-derived): ``state``, ``command``. Parameter: ``invariant`` names a set
    the problem owns (its invariance is the problem's assumption).
    """

    kind: ClassVar[str] = "invariant"
    invariant: str = ""


@register_certificate
@dataclass(frozen=True)
class RolloutCertificate(Certificate):
    """A deterministic rollout of a sequence and its terminal evidence.

    Attributes
    ----------
    x0
        The state the sequence starts from, shape ``(n,)``.
    commands
        The sequence, shape ``(k, m)``.
    margins
        The producer's minimum constraint margin at states ``x0 .. x_k``, shape
        ``(k + 1,)``. Informative only: the kernel recomputes them.
    terminal
        Evidence for the final state ``x_k`` with the last command repeated.
    tolerance
        The margin every state had to clear (>= 0), an outward allowance for
        rounding between the producer's arithmetic and the plant's.

    Notes
    -----
    Claims (re-derived): ``x0``, ``commands``, ``terminal``; ``margins`` is
    informative only. ``tolerance`` is a parameter that may only tighten: the kernel
    refuses one below ``problem.tolerance``.
    """

    kind: ClassVar[str] = "rollout"
    x0: FloatArray = field(repr=False)
    commands: FloatArray = field(repr=False)
    margins: FloatArray = field(repr=False)
    terminal: TerminalCertificate
    tolerance: float = 0.0

    @property
    def horizon(self) -> int:
        """k, the number of commands in the sequence."""
        return int(self.commands.shape[0])


def _encode(value: Any) -> Any:
    if isinstance(value, Certificate):
        return to_dict(value)
    if isinstance(value, np.ndarray):
        return {"__array__": value.tolist(), "dtype": str(value.dtype), "shape": list(value.shape)}
    if isinstance(value, tuple):
        return {"__tuple__": [_encode(v) for v in value]}
    if isinstance(value, float | int | str | bool) or value is None:
        if isinstance(value, float) and not np.isfinite(value):
            return {"__float__": repr(value)}
        return value
    raise MalformedCertificate(f"certificate field: cannot serialise {type(value).__name__}")


def _numeric_dtype(name: object) -> bool:
    """True for the names of real numeric numpy dtypes (bool, ints, floats)."""
    if not isinstance(name, str):
        return False
    try:
        return np.dtype(name).kind in "biuf"
    except TypeError:
        return False


def _decode(value: Any) -> Any:
    if isinstance(value, dict):
        if "__array__" in value:
            dtype = value.get("dtype", "float64")
            if not _numeric_dtype(dtype):
                raise MalformedCertificate(f"certificate: array dtype {dtype!r} is not numeric")
            try:
                # A value that does not fit the declared dtype is malformed, never a
                # silent inf (numpy only warns on an overflowing float cast).
                with np.errstate(over="raise", invalid="raise"):
                    arr = np.array(value["__array__"], dtype=dtype)
            except FloatingPointError as exc:
                raise MalformedCertificate(f"certificate: array values do not fit dtype {dtype!r}") from exc
            arr = arr.reshape(value.get("shape", arr.shape))
            arr.flags.writeable = False
            return arr
        if "__tuple__" in value:
            return tuple(_decode(v) for v in value["__tuple__"])
        if "__float__" in value:
            return float(value["__float__"])
        if "kind" in value:
            return from_dict(value)
        raise MalformedCertificate(f"certificate: unknown encoded object with keys {sorted(value)}")
    if isinstance(value, list):
        return [_decode(v) for v in value]
    return value


def to_dict(cert: Certificate) -> dict[str, Any]:
    """Serialise ``cert`` to a JSON-compatible dict (arrays as nested lists)."""
    out: dict[str, Any] = {"kind": cert.kind}
    for f in fields(cert):
        out[f.name] = _encode(getattr(cert, f.name))
    return out


def from_dict(data: dict[str, Any]) -> Certificate:
    """Rebuild a certificate from :func:`to_dict`'s output.

    Raises
    ------
    MalformedCertificate
        If the kind is unknown or the fields do not match the kind.
    """
    if not isinstance(data, dict) or "kind" not in data:
        raise MalformedCertificate("certificate: expected a dict with a 'kind' entry")
    kind = data["kind"]
    if type(kind) is not str:
        raise MalformedCertificate(f"certificate: 'kind' must be a string, got {type(kind).__name__}")
    cls = _REGISTRY.get(kind)
    if cls is None:
        raise MalformedCertificate(
            f"certificate: unknown kind {kind!r}; known kinds: {sorted(_REGISTRY)}"
        )
    names = {f.name for f in fields(cls)}
    given = set(data) - {"kind"}
    if given != names:
        raise MalformedCertificate(
            f"certificate {kind!r}: expected fields {sorted(names)}, got {sorted(given)}"
        )
    try:
        cert = cls(**{name: _decode(data[name]) for name in names})
    except MalformedCertificate:
        raise
    except RecursionError:  # nesting deeper than the interpreter's stack
        raise MalformedCertificate(f"certificate {kind!r}: nested too deeply") from None
    except (TypeError, ValueError, OverflowError, KeyError, AttributeError) as exc:
        raise MalformedCertificate(f"certificate {kind!r}: {exc}") from None
    _validate_numbers(cert)
    try:
        cert.validate()
    except MalformedCertificate:
        raise
    except (TypeError, ValueError, OverflowError) as exc:
        raise MalformedCertificate(f"certificate {kind!r}: {exc}") from None
    return cert


def _validate_numbers(cert: Certificate) -> None:
    """No NaN in any numeric field; no inf outside ``cert.infinite_ok``."""
    for f in fields(cert):
        value = getattr(cert, f.name)
        declared = f.type if isinstance(f.type, str) else getattr(f.type, "__name__", "")
        if declared in ("float", "int"):
            if isinstance(value, bool) or not isinstance(value, float | int):
                raise MalformedCertificate(
                    f"certificate {cert.kind!r}: field {f.name} must be a number, got "
                    f"{type(value).__name__}"
                )
        elif "Array" in declared and not isinstance(value, np.ndarray) and not (
            value is None and "None" in declared  # an optional array left out
        ):
            raise MalformedCertificate(
                f"certificate {cert.kind!r}: field {f.name} must be an encoded array, got "
                f"{type(value).__name__}"
            )
        if isinstance(value, Certificate) or isinstance(value, str) or value is None:
            continue
        if isinstance(value, bool):
            continue
        try:
            arr = np.asarray(value, dtype=np.float64)
        except (TypeError, ValueError, OverflowError):
            raise MalformedCertificate(
                f"certificate {cert.kind!r}: field {f.name} is not numeric"
            ) from None
        if np.isnan(arr).any():
            raise MalformedCertificate(f"certificate {cert.kind!r}: field {f.name} holds NaN")
        if f.name not in cert.infinite_ok and not np.isfinite(arr).all():
            raise MalformedCertificate(f"certificate {cert.kind!r}: field {f.name} holds inf")


def save_certificate(cert: Certificate, path: str | Path) -> None:
    """Write ``cert`` as JSON to ``path``."""
    Path(path).write_text(json.dumps(to_dict(cert)))


def load_certificate(path: str | Path) -> Certificate:
    """Read a certificate written by :func:`save_certificate`.

    Raises
    ------
    MalformedCertificate
        On anything that is not such a certificate: an unreadable file, invalid UTF-8
        or JSON, nesting deeper than the interpreter's stack, integers beyond Python's
        string-conversion limit, an unknown kind or malformed fields (one line each).
    """
    try:
        data = json.loads(Path(path).read_text(encoding="utf-8"))
    except RecursionError:
        raise MalformedCertificate(f"path: cannot read a certificate from {path}: nested too deeply") from None
    except (OSError, ValueError) as exc:  # ValueError: bad JSON, bad UTF-8, an integer of > 4300 digits
        raise MalformedCertificate(f"path: cannot read a certificate from {path}: {exc}") from None
    return from_dict(data)
