"""The trust boundary: the one room where untrusted data becomes trusted data.

Untrusted are the advanced controller (AC), the lookahead baseline controller (LBC),
every object they return, any checker that is not the kernel, the Gymnasium agent and
every certificate until the kernel has re-derived it. Trusted are the kernel, the
decision module's own state and the problem. Data crosses from the first group to the
second **here and only here**, and always the same way: trusted code reads the value
once and builds plain data of exact types from what it read.

- Commands and states become fresh, C-contiguous, read-only float64 arrays
  (:func:`trusted_command`, :func:`trusted_state`); nothing is a view of an array the
  sender still holds.
- Proposals become an *exact* :class:`~bbverify.sequence.CommandSequence` owning such
  an array (:func:`trusted_sequence`). An instance of ``CommandSequence`` or of a
  subclass is never passed through: its slot is read through ``CommandSequence``'s own
  slot descriptor (so overridden ``step``, ``commands``, ``__getattribute__`` never
  run) and must hold an exact numeric ``numpy.ndarray``; anything else is converted by
  numpy, which runs the value's hooks (``__array__``, ``__len__``, ``__float__``, ...).
  Callers that receive values from controllers therefore convert *inside* the
  deadline-capped call, so that the hooks are time-bounded like the controller.
- Checker results and certificates (:func:`trusted_result`,
  :func:`trusted_certificate`) must be of an exact registered type (``type(x) is``,
  never ``isinstance``: ``__class__`` can be faked). They are rebuilt field by field,
  each field read exactly once and turned into a fresh read-only array or an exact
  Python scalar (``float``, ``int``, ``bool``, ``str``, ``None``, ``Fraction``, tuples
  of these (a list becomes a tuple), nested certificates of a registered type). Everything downstream (the
  subject comparison and the kernel's re-derivation) reads the canonical object, never
  the original: a field whose ``__array__`` answers differently on each read is
  rejected, not read twice.
- Outbound, controllers receive copies (:func:`untrusted_copy`): whatever they do to
  them (``flags.writeable = True`` and a write, keeping a reference) changes nothing
  the loop uses.

Every function either returns trusted data or raises
:class:`~bbverify.errors.InvalidArgument` (for certificates and results
:class:`~bbverify.errors.MalformedCertificate`); :func:`read_command` and
:func:`read_proposal` turn any ``Exception`` into a fault text instead. This module
imports only the standard library, numpy and bbverify's plain-data modules, so that the
kernel, the decision module and the architecture can all import it.

What this cannot do in-process: a controller running in the decision module's process
can rewrite this library in memory (monkeypatching, ``ctypes``); only process isolation
keeps such a controller out of the DM's memory.

Examples
--------
>>> import numpy as np
>>> from bbverify.sequence import CommandSequence
>>> class Steer(CommandSequence):
...     def step(self):
...         return np.array([9.0]), self
>>> t = trusted_sequence(Steer([[0.5], [0.0]]), 1)
>>> type(t) is CommandSequence, float(t.step()[0][0])
(True, 0.5)
>>> trusted_command([0.25, 1.0], 2).flags.writeable
False
"""

from __future__ import annotations

from dataclasses import fields
from fractions import Fraction
from typing import Any

import numpy as np
from numpy.typing import NDArray

from bbverify import certificates as _certificates
from bbverify.certificates import Certificate
from bbverify.errors import DimensionMismatch, InvalidArgument, MalformedCertificate
from bbverify.sequence import CommandSequence
from bbverify.verdict import CheckResult, Counterexample, Verdict

__all__ = [
    "read_command",
    "read_proposal",
    "trusted_certificate",
    "trusted_command",
    "trusted_result",
    "trusted_sequence",
    "trusted_state",
    "untrusted_copy",
]

FloatArray = NDArray[np.float64]

#: dtype kinds accepted from an exact ndarray: float, signed, unsigned, bool. Never
#: object ("O"), whose conversion runs every element's ``__float__``.
_NUMERIC_KINDS = "fiub"

# Captured once, at import: CommandSequence's own slot, whatever a subclass defines.
_COMMANDS_SLOT: Any = CommandSequence.__dict__["_commands"]

_VERDICTS = (Verdict.SAFE, Verdict.UNSAFE, Verdict.UNKNOWN)
_SCALARS = (float, int, bool, str)
_NUMPY_FLOATS = (np.float64, np.float32, np.float16)
_NUMPY_INTS = (np.int8, np.int16, np.int32, np.int64, np.uint8, np.uint16, np.uint32, np.uint64)
_MAX_DEPTH = 8


def _exact_numeric(arr: Any, name: str) -> None:
    if arr.dtype.kind not in _NUMERIC_KINDS:
        raise InvalidArgument(f"{name}: expected a numeric array, got dtype {arr.dtype}")


def _finite_float64(value: Any, name: str) -> FloatArray:
    """A fresh, C-contiguous, read-only, finite float64 array built from ``value``."""
    if type(value) is np.ndarray:
        _exact_numeric(value, name)
        source: Any = value
    elif value is None or issubclass(type(value), str | bytes):
        raise InvalidArgument(f"{name}: expected a numeric array, got {type(value).__name__}")
    else:
        source = value  # numpy runs the value's hooks here (callers bound them by deadline)
    try:
        arr = np.array(source, dtype=np.float64, order="C", copy=True)
    except (TypeError, ValueError) as exc:
        raise InvalidArgument(
            f"{name}: expected a numeric array, got {type(value).__name__} ({exc})"
        ) from None
    if type(arr) is not np.ndarray:  # pragma: no cover - np.array never returns a subclass here
        raise InvalidArgument(f"{name}: numpy returned a {type(arr).__name__}")
    if not np.isfinite(arr).all():
        bad = int(arr.size - np.count_nonzero(np.isfinite(arr)))
        raise InvalidArgument(
            f"{name}: expected finite values, got {bad} NaN or inf entr{'y' if bad == 1 else 'ies'}"
        )
    arr.flags.writeable = False
    return arr


def untrusted_copy(arr: FloatArray) -> FloatArray:
    """A fresh read-only copy of a trusted array, to hand to untrusted code.

    The copy owns its data, so untrusted code may set ``flags.writeable = True`` and
    write to it; that changes only the copy.
    """
    out = np.array(arr, dtype=np.float64, order="C", copy=True)
    out.flags.writeable = False
    return out


def trusted_state(value: Any, n: int | None = None, name: str = "x") -> FloatArray:
    """Return ``value`` as a fresh read-only finite float64 state of shape ``(n,)``.

    Raises
    ------
    InvalidArgument
        If ``value`` is not numeric or holds NaN or inf.
    DimensionMismatch
        If it is not a vector (of length ``n`` when given).
    """
    arr = _finite_float64(value, name)
    if arr.ndim != 1:
        raise DimensionMismatch(f"{name}: expected a 1-D array, got shape {arr.shape}")
    if n is not None and arr.shape[0] != n:
        raise DimensionMismatch(f"{name}: expected shape ({n},), got {arr.shape}")
    return arr


def trusted_command(value: Any, m: int, name: str = "command") -> FloatArray:
    """Return ``value`` as a fresh read-only finite float64 command of shape ``(m,)``.

    Raises
    ------
    InvalidArgument
        If ``value`` is not numeric (an object-dtype array included) or not finite.
    DimensionMismatch
        If its shape is not ``(m,)``.
    """
    arr = _finite_float64(value, name)
    if arr.shape != (m,):
        raise DimensionMismatch(f"{name}: expected shape ({m},), got {arr.shape}")
    return arr


def trusted_sequence(value: Any, m: int | None = None, name: str = "commands") -> CommandSequence:
    """Return an exact ``CommandSequence`` owning a fresh copy of ``value``'s commands.

    Parameters
    ----------
    value
        A ``CommandSequence`` (of any subclass; only its slot is read, through
        ``CommandSequence``'s own descriptor) or anything numpy reads as ``(k, m)``
        (or ``(m,)``, one command).
    m
        Required command length (None: any).
    name
        Name used in error messages.

    Returns
    -------
    CommandSequence
        ``type(result) is CommandSequence``; its array is fresh, C-contiguous,
        float64, finite, read-only and shared with nobody.

    Raises
    ------
    InvalidArgument
        If the commands are missing (an instance built with ``__new__``), not an
        exact numeric ``ndarray``, empty, or not finite.
    DimensionMismatch
        On a wrong shape or command length.
    """
    if issubclass(type(value), CommandSequence):
        try:
            inner = _COMMANDS_SLOT.__get__(value)
        except AttributeError:
            raise InvalidArgument(f"{name}: the CommandSequence holds no commands (built by hand?)") from None
        if type(inner) is not np.ndarray:
            raise InvalidArgument(
                f"{name}: the CommandSequence holds a {type(inner).__name__}, not a numpy array"
            )
        _exact_numeric(inner, name)
        if inner.ndim != 2:
            raise DimensionMismatch(f"{name}: expected shape (k, m), got {inner.shape}")
        value = inner
    arr = _finite_float64(value, name)
    if arr.ndim == 1:
        if arr.shape[0] == 0:
            raise InvalidArgument(f"{name}: expected k >= 1 commands, got an empty sequence")
        arr = arr.reshape(1, -1)
        arr.flags.writeable = False
    if arr.ndim != 2:
        raise DimensionMismatch(f"{name}: expected shape (k, m), got {arr.shape}")
    if arr.shape[0] == 0:
        raise InvalidArgument(f"{name}: expected k >= 1 commands, got an empty sequence")
    if arr.shape[1] == 0:
        raise DimensionMismatch(f"{name}: expected m >= 1 entries per command, got 0")
    if m is not None and arr.shape[1] != m:
        raise DimensionMismatch(f"{name} have {arr.shape[1]} entries, expected {m}")
    out: CommandSequence = CommandSequence.__new__(CommandSequence)
    _COMMANDS_SLOT.__set__(out, arr)
    return out


def read_command(value: Any, m: int, name: str = "AC command") -> tuple[FloatArray | None, str]:
    """:func:`trusted_command`, with every ``Exception`` turned into a fault text.

    Returns ``(z, "")`` or ``(None, why)``.
    """
    try:
        return trusted_command(value, m, name), ""
    except InvalidArgument as exc:
        return None, str(exc)
    except Exception as exc:
        return None, f"{name}: unreadable ({type(exc).__name__}: {exc})"


def read_proposal(value: Any, m: int, name: str = "LBC proposal") -> tuple[CommandSequence | None, str]:
    """:func:`trusted_sequence`, with every ``Exception`` turned into a fault text.

    Returns ``(t, "")`` or ``(None, why)``.
    """
    try:
        return trusted_sequence(value, m), ""
    except InvalidArgument as exc:
        return None, f"{name}: {exc}"
    except Exception as exc:
        return None, f"{name}: unreadable ({type(exc).__name__}: {exc})"


# ------------------------------------------------------------------ certificates

_FIELDS: dict[int, tuple[type[Certificate], tuple[str, ...]]] = {}


def _registered(tp: type) -> type[Certificate] | None:
    """The registered certificate class that *is* ``tp`` (identity, no hooks), or None."""
    # Identity, not ``in`` or a dict lookup by type: those would run a metaclass's
    # __eq__ / __hash__.
    for cls in tuple(_certificates._REGISTRY.values()):
        if cls is tp:
            return cls
    return None


def _field_names(cls: type[Certificate]) -> tuple[str, ...]:
    entry = _FIELDS.get(id(cls))
    if entry is None or entry[0] is not cls:
        entry = (cls, tuple(f.name for f in fields(cls)))
        _FIELDS[id(cls)] = entry
    return entry[1]


def _plain(value: Any, where: str, depth: int) -> Any:
    """Canonical plain data for one certificate field value, read once."""
    tp = type(value)
    if tp is np.ndarray:
        if value.dtype.kind not in _NUMERIC_KINDS:
            raise MalformedCertificate(f"{where}: expected a numeric array, got dtype {value.dtype}")
        if value.dtype.kind == "f" and value.dtype.itemsize > 8:
            # longdouble: no check computes in it, and its range exceeds float64's (a
            # value that becomes inf in a check's float64 cast). Rounded here, once.
            with np.errstate(over="raise", invalid="raise"):
                try:
                    arr = np.array(value, dtype=np.float64, order="C", copy=True)
                except FloatingPointError:
                    raise MalformedCertificate(f"{where}: a {value.dtype} value beyond float64's range") from None
            arr.flags.writeable = False
            return arr
        arr = np.array(value, order="C", copy=True)
        arr.flags.writeable = False
        return arr
    if value is None or tp in _SCALARS:
        return value
    if tp in _NUMPY_FLOATS:
        return float(value)
    if tp in _NUMPY_INTS:
        return int(value)
    if tp is np.bool_:
        return bool(value)
    if tp is Fraction:
        num = Fraction.__dict__["_numerator"].__get__(value)
        den = Fraction.__dict__["_denominator"].__get__(value)
        if type(num) is not int or type(den) is not int or den <= 0:
            raise MalformedCertificate(f"{where}: a Fraction with non-integer parts")
        return Fraction(num, den)
    if depth >= _MAX_DEPTH:
        raise MalformedCertificate(f"{where}: nested deeper than {_MAX_DEPTH} levels")
    if tp is tuple or tp is list:  # a list becomes a tuple: plain and immutable
        return tuple(_plain(v, f"{where}[{i}]", depth + 1) for i, v in enumerate(value))
    if _registered(tp) is not None:
        return _certificate(value, where, depth + 1)
    raise MalformedCertificate(
        f"{where}: expected an array, a number, a string, a tuple or a certificate, got "
        f"{tp.__name__}"
    )


def _certificate(cert: Any, where: str, depth: int) -> Certificate:
    cls = _registered(type(cert))
    if cls is None:
        known = sorted(c.__name__ for c in _certificates._REGISTRY.values())
        raise MalformedCertificate(
            f"{where}: {type(cert).__name__} is not exactly a registered certificate type "
            f"(no kernel check is registered for it); known: {known}"
        )
    values: dict[str, Any] = {}
    for name in _field_names(cls):
        try:
            raw = object.__getattribute__(cert, name)  # read once
        except AttributeError:
            raise MalformedCertificate(f"{where}: {cls.__name__} has no field {name!r}") from None
        values[name] = _plain(raw, f"{where}.{name}", depth)
    out = object.__new__(cls)
    for name, v in values.items():
        object.__setattr__(out, name, v)
    return out


def trusted_certificate(cert: Any) -> Certificate:
    """Return a canonical copy of ``cert``: exact registered type, plain fields read once.

    Parameters
    ----------
    cert
        A certificate from an untrusted producer.

    Returns
    -------
    Certificate
        A new instance of ``type(cert)`` whose fields are fresh read-only arrays
        (numeric dtypes only; floats wider than float64 rounded to float64), exact Python scalars, ``Fraction`` s, tuples of these,
        or canonical nested certificates. Nothing of ``cert`` is read again.

    Raises
    ------
    MalformedCertificate
        If ``cert`` (or a nested certificate) is not exactly of a registered type, a
        field is missing, or a field holds anything else (an ndarray subclass, an
        object with ``__array__``, a dict, an object-dtype array, ...). Lists become
        tuples.
    """
    try:
        return _certificate(cert, "cert", 0)
    except MalformedCertificate:
        raise
    except Exception as exc:  # e.g. RecursionError, MemoryError-free oddities
        raise MalformedCertificate(f"cert: unreadable ({type(exc).__name__}: {exc})") from None


def _float(value: Any, where: str) -> float:
    tp = type(value)
    if tp is float or tp in _NUMPY_FLOATS or (tp is int):
        return float(value)
    raise MalformedCertificate(f"{where}: expected a float, got {tp.__name__}")


def _read_fields(value: Any, names: tuple[str, ...], where: str) -> list[Any]:
    """Each field of an exact-typed dataclass instance, read once (no hooks run)."""
    out = []
    for name in names:
        try:
            out.append(object.__getattribute__(value, name))
        except AttributeError:
            raise MalformedCertificate(f"{where}: has no field {name!r} (built by hand?)") from None
    return out


def _counterexample(value: Any) -> Counterexample:
    if type(value) is not Counterexample:
        raise MalformedCertificate(
            f"result.counterexample: expected a Counterexample (exactly), got {type(value).__name__}"
        )
    step, constraint, margin, state = _read_fields(
        value, ("step", "constraint", "margin", "state"), "result.counterexample"
    )
    if type(step) not in (int, *_NUMPY_INTS):
        raise MalformedCertificate(f"result.counterexample.step: expected an int, got {type(step).__name__}")
    if type(constraint) is not str:
        raise MalformedCertificate(
            f"result.counterexample.constraint: expected a str, got {type(constraint).__name__}"
        )
    if type(state) is not np.ndarray:
        raise MalformedCertificate(
            f"result.counterexample.state: expected a numpy array, got {type(state).__name__}"
        )
    return Counterexample(
        int(step), constraint, _float(margin, "result.counterexample.margin"),
        _plain(state, "result.counterexample.state", 0),
    )


def trusted_result(value: Any) -> CheckResult:
    """Return a canonical copy of a non-kernel checker's ``CheckResult``.

    The result must be exactly a :class:`~bbverify.verdict.CheckResult` (no subclass,
    no faked ``__class__``); its verdict one of the three ``Verdict`` members; its
    reason an exact ``str``; its certificate canonicalised by
    :func:`trusted_certificate` and its counterexample rebuilt. Each field is read once.

    Raises
    ------
    MalformedCertificate
        On anything else.
    """
    if type(value) is not CheckResult:
        raise MalformedCertificate(f"result: expected a CheckResult (exactly), got {type(value).__name__}")
    verdict, reason, cert, cex, min_margin = _read_fields(
        value, ("verdict", "reason", "certificate", "counterexample", "min_margin"), "result"
    )
    canonical_verdict = next((v for v in _VERDICTS if verdict is v), None)
    if canonical_verdict is None:
        raise MalformedCertificate(f"result.verdict: expected a Verdict member, got {type(verdict).__name__}")
    if type(reason) is not str:
        raise MalformedCertificate(f"result.reason: expected a str, got {type(reason).__name__}")
    try:
        return CheckResult(
            canonical_verdict,
            reason,
            certificate=None if cert is None else trusted_certificate(cert),
            counterexample=None if cex is None else _counterexample(cex),
            min_margin=_float(min_margin, "result.min_margin"),
        )
    except MalformedCertificate:
        raise
    except InvalidArgument as exc:  # CheckResult's own validation
        raise MalformedCertificate(f"result: {exc}") from None
