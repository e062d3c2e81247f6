"""Discrete-time plant models ``x' = f(x, u, w)`` and safety specifications."""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from types import MappingProxyType
from typing import Any, Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray

from bbverify._validation import as_finite_array
from bbverify.errors import DimensionMismatch, InvalidArgument

__all__ = ["FeedbackModePlant", "FunctionPlant", "LinearPlant", "Plant", "SafetySpec"]

FloatArray = NDArray[np.float64]


@runtime_checkable
class Plant(Protocol):
    """A discrete-time plant ``x_{i+1} = f(x_i, u_i, w_i)``.

    Attributes
    ----------
    state_dim, command_dim, disturbance_dim
        n, m and the length of w (0 for a deterministic plant).
    """

    state_dim: int
    command_dim: int
    disturbance_dim: int

    def step(self, x: FloatArray, u: FloatArray, w: FloatArray | None = None) -> FloatArray:
        """Return the next state; ``w=None`` means the zero disturbance."""
        ...


class FunctionPlant:
    """A plant given by a Python function ``f(x, u, w) -> x_next``.

    Parameters
    ----------
    f
        The dynamics. It receives read-only float64 arrays ``x`` (n,), ``u`` (m,) and
        ``w`` (d,) (zeros when ``step`` is called with ``w=None``).
    state_dim, command_dim
        n and m.
    disturbance_dim
        d; 0 (the default) for a deterministic plant.

    Raises
    ------
    InvalidArgument
        On non-positive dimensions, or (from ``step``) when ``f`` returns a non-finite
        state.
    DimensionMismatch
        From ``step``, when an argument or ``f``'s result has the wrong shape.
    """

    def __init__(
        self,
        f: Callable[[FloatArray, FloatArray, FloatArray], Any],
        state_dim: int,
        command_dim: int,
        disturbance_dim: int = 0,
    ) -> None:
        if not callable(f):
            raise InvalidArgument(f"f: expected a callable f(x, u, w), got {type(f).__name__}")
        for name, value in (("state_dim", state_dim), ("command_dim", command_dim)):
            if int(value) != value or value < 1:
                raise InvalidArgument(f"{name}: expected an integer >= 1, got {value!r}")
        if int(disturbance_dim) != disturbance_dim or disturbance_dim < 0:
            raise InvalidArgument(
                f"disturbance_dim: expected an integer >= 0, got {disturbance_dim!r}"
            )
        self._f = f
        self.state_dim = int(state_dim)
        self.command_dim = int(command_dim)
        self.disturbance_dim = int(disturbance_dim)
        self._zero_w: FloatArray = np.zeros(self.disturbance_dim)
        self._zero_w.flags.writeable = False

    def step(self, x: FloatArray, u: FloatArray, w: FloatArray | None = None) -> FloatArray:
        """Return ``f(x, u, w)``, validated to a finite state of shape (n,)."""
        x = as_finite_array(x, "x", shape=(self.state_dim,))
        u = as_finite_array(u, "u", shape=(self.command_dim,))
        w = self._zero_w if w is None else as_finite_array(w, "w", shape=(self.disturbance_dim,))
        raw = self._f(x, u, w)
        try:
            out = np.asarray(raw, dtype=np.float64)
        except (TypeError, ValueError):
            raise InvalidArgument(
                f"plant: f returned {type(raw).__name__}, expected a numeric array of shape "
                f"({self.state_dim},)"
            ) from None
        if out.shape != (self.state_dim,):
            raise DimensionMismatch(
                f"plant: f returned shape {out.shape}, expected ({self.state_dim},)"
            )
        if not np.all(np.isfinite(out)):
            raise InvalidArgument("plant: f returned a non-finite state")
        return out


class LinearPlant:
    """The linear plant ``x' = A x + B u + E w``.

    Parameters
    ----------
    A
        (n, n) state matrix.
    B
        (n, m) input matrix.
    E
        (n, d) disturbance matrix, or ``None`` (the default) for a deterministic plant.

    Raises
    ------
    DimensionMismatch
        If the matrices' shapes do not chain.
    """

    def __init__(self, A: Any, B: Any, E: Any | None = None) -> None:
        self.A = as_finite_array(A, "A", ndim=2)
        n = self.A.shape[0]
        if n == 0:
            raise DimensionMismatch("A: expected at least one state, got shape (0, 0)")
        if self.A.shape != (n, n):
            raise DimensionMismatch(f"A: expected a square matrix, got shape {self.A.shape}")
        self.B = as_finite_array(B, "B", ndim=2)
        if self.B.shape[0] != n:
            raise DimensionMismatch(f"B: expected {n} rows to match A, got shape {self.B.shape}")
        if self.B.shape[1] == 0:
            raise DimensionMismatch("B: expected at least one input column, got 0")
        self.E = None if E is None else as_finite_array(E, "E", ndim=2)
        if self.E is not None and self.E.shape[0] != n:
            raise DimensionMismatch(f"E: expected {n} rows to match A, got shape {self.E.shape}")
        self.state_dim = n
        self.command_dim = int(self.B.shape[1])
        self.disturbance_dim = 0 if self.E is None else int(self.E.shape[1])

    def step(self, x: FloatArray, u: FloatArray, w: FloatArray | None = None) -> FloatArray:
        """Return ``A x + B u + E w``."""
        x = as_finite_array(x, "x", shape=(self.state_dim,))
        u = as_finite_array(u, "u", shape=(self.command_dim,))
        if w is not None and self.E is None:
            raise InvalidArgument("w: this LinearPlant has no disturbance input")
        w_arr = None if w is None else as_finite_array(w, "w", shape=(self.disturbance_dim,))
        with np.errstate(over="ignore", invalid="ignore"):  # overflow is reported below
            out = self.A @ x + self.B @ u
            if w_arr is not None and self.E is not None:
                out = out + self.E @ w_arr
        if not np.all(np.isfinite(out)):
            # e.g. a command of 1e308 overflows: never hand a non-finite state on.
            raise InvalidArgument(
                "LinearPlant.step: the next state overflowed to inf or NaN; the command or "
                "state is outside the range the model can represent"
            )
        return out


class FeedbackModePlant:
    """The linear plant ``x' = A x + B v`` with a trusted feedback mode ``v = K x``.

    A command has ``m + 1`` entries ``[u_1 .. u_m, mode]``:

    * ``mode == 0``: open loop, the input is ``v = u``;
    * ``mode == 1``: "engage the trusted feedback", the input is ``v = K x`` and the
      ``u`` entries must be zero (so that the engage command is one fixed vector,
      :attr:`engage`).

    This is how a command *sequence* (whose last command repeats forever) can end in
    a state feedback: a sequence ending in :attr:`engage` hands the plant to ``K`` for
    good, which is what a Lyapunov terminal certificate
    (:class:`~bbverify.kernel.lyapunov.LyapunovRolloutCertificate`) certifies. The
    feedback is part of the trusted actuation layer, like the baseline controller of
    classical Simplex.

    Parameters
    ----------
    A
        (n, n) state matrix.
    B
        (n, m) input matrix.
    K
        (m, n) trusted feedback gain.

    Raises
    ------
    DimensionMismatch
        If the matrices' shapes do not chain.
    InvalidArgument
        From ``step``: a mode other than exactly 0 or 1, an engage command with
        non-zero ``u`` entries, or a state that overflows.

    Examples
    --------
    >>> plant = FeedbackModePlant([[1.0]], [[1.0]], [[-0.5]])
    >>> plant.step(np.array([2.0]), plant.open_loop([0.5]))
    array([2.5])
    >>> plant.step(np.array([2.0]), plant.engage)
    array([1.])
    """

    def __init__(self, A: Any, B: Any, K: Any) -> None:
        base = LinearPlant(A, B)
        self.A = base.A
        self.B = base.B
        n, m = base.state_dim, base.command_dim
        self.K = as_finite_array(K, "K", ndim=2)
        if self.K.shape != (m, n):
            raise DimensionMismatch(f"K: expected shape ({m}, {n}) to match B and A, got {self.K.shape}")
        self.state_dim = n
        self.input_dim = m
        self.command_dim = m + 1
        self.disturbance_dim = 0
        engage = np.zeros(m + 1)
        engage[m] = 1.0
        engage.flags.writeable = False
        self._engage: FloatArray = engage

    @property
    def engage(self) -> FloatArray:
        """The command ``[0 .. 0, 1]``: apply ``K x`` (read-only, shape ``(m + 1,)``)."""
        return self._engage

    def open_loop(self, u: Any) -> FloatArray:
        """The command ``[u, 0]`` that applies the input ``u`` (shape ``(m,)``) as is."""
        v = as_finite_array(u, "u", shape=(self.input_dim,))
        return np.append(v, 0.0)

    def is_engage(self, command: FloatArray) -> bool:
        """True iff ``command`` is exactly :attr:`engage`."""
        return bool(np.array_equal(command, self._engage))

    def applied_input(self, x: FloatArray, command: FloatArray) -> FloatArray:
        """The input ``v`` (shape ``(m,)``) that ``command`` applies at state ``x``."""
        x = as_finite_array(x, "x", shape=(self.state_dim,))
        c = as_finite_array(command, "command", shape=(self.command_dim,))
        m = self.input_dim
        mode = c[m]
        if mode == 0.0:
            return c[:m].copy()
        if mode == 1.0:
            if np.any(c[:m] != 0.0):
                raise InvalidArgument(
                    "command: an engage command (mode 1) must have zero input entries, got "
                    f"{c[:m].tolist()}"
                )
            with np.errstate(over="ignore", invalid="ignore"):
                out: FloatArray = self.K @ x
            return out
        raise InvalidArgument(
            f"command: the mode entry (index {m}) must be exactly 0 (open loop) or 1 "
            f"(engage K), got {mode!r}"
        )

    def step(self, x: FloatArray, u: FloatArray, w: FloatArray | None = None) -> FloatArray:
        """Return ``A x + B v`` with ``v`` the input the command ``u`` applies."""
        if w is not None:
            raise InvalidArgument("w: a FeedbackModePlant has no disturbance input")
        x = as_finite_array(x, "x", shape=(self.state_dim,))
        v = self.applied_input(x, u)
        with np.errstate(over="ignore", invalid="ignore"):
            out = self.A @ x + self.B @ v
        if not np.all(np.isfinite(out)):
            raise InvalidArgument(
                "FeedbackModePlant.step: the next state overflowed to inf or NaN; the command "
                "or state is outside the range the model can represent"
            )
        return out


@dataclass(frozen=True)
class SafetySpec:
    """Admissible states as named constraints with margins.

    Parameters
    ----------
    constraints
        Mapping from a constraint's name to a function ``margin(x) -> float``. The
        state is admissible when every margin is ``>= 0``; the margin's magnitude is in
        the constraint's own unit (e.g. distance minus d_min).

    Examples
    --------
    >>> spec = SafetySpec({"wall": lambda x: 1.0 - abs(x[0])})
    >>> spec.min_margin(np.array([0.5, 0.0]))
    ('wall', 0.5)
    """

    constraints: Mapping[str, Callable[[FloatArray], float]]

    def __post_init__(self) -> None:
        if not isinstance(self.constraints, Mapping):
            raise InvalidArgument(
                f"constraints: expected a mapping name -> margin function, got "
                f"{type(self.constraints).__name__}"
            )
        if not self.constraints:
            raise InvalidArgument("constraints: expected at least one named constraint")
        for name, fn in self.constraints.items():
            if not isinstance(name, str) or not callable(fn):
                raise InvalidArgument(
                    f"constraints: expected str -> callable, got {name!r} -> {type(fn).__name__}"
                )
        # A read-only copy: the caller's mapping (which a checker or controller may also
        # hold) can change later without changing what this spec admits.
        object.__setattr__(self, "constraints", MappingProxyType(dict(self.constraints)))

    def margins(self, x: FloatArray) -> dict[str, float]:
        """Every constraint's margin at ``x``; NaN margins become ``-inf`` (violated)."""
        out: dict[str, float] = {}
        for name, fn in self.constraints.items():
            raw = fn(x)
            try:
                value = float(raw)
            except (TypeError, ValueError):
                raise InvalidArgument(
                    f"constraints: margin {name!r} returned {type(raw).__name__}, expected a number"
                ) from None
            out[name] = value if np.isfinite(value) or value == np.inf else -np.inf
        return out

    def min_margin(self, x: FloatArray) -> tuple[str, float]:
        """The tightest constraint at ``x`` and its margin."""
        margins = self.margins(x)
        name = min(margins, key=margins.__getitem__)
        return name, margins[name]
