"""Command sequences with the paper's stepping semantics."""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from bbverify._validation import as_finite_array, as_index
from bbverify.errors import DimensionMismatch, InvalidArgument

__all__ = ["CommandSequence"]


class CommandSequence:
    """An immutable sequence of k >= 1 commands, each a vector of m floats.

    Parameters
    ----------
    commands
        Array-like of shape ``(k, m)``; a 1-D array of shape ``(m,)`` is read as a
        single command (k = 1). Values are copied to a read-only float64 array.

    Raises
    ------
    InvalidArgument
        If the sequence is empty or holds NaN or inf.
    DimensionMismatch
        If ``commands`` is not 1-D or 2-D, or a command has zero length.

    Notes
    -----
    Black-Box Simplex (Mehmood et al., section 2.1) steps a stored sequence with
    ``dm_step(s) = (s[0], s[1:])``, except that a sequence of length 1 repeats its only
    command forever. Consequently applying ``s`` means: its commands in order, then its
    last command forever.

    Trusted code never relies on an instance it did not build: a sequence from a
    controller (a subclass, one built with ``__new__``, ...) is copied into an exact
    ``CommandSequence`` by :func:`bbverify.boundary.trusted_sequence`, which reads the
    ``_commands`` slot through this class's own descriptor and runs none of the
    instance's methods.

    Examples
    --------
    >>> s = CommandSequence([[1.0], [2.0]])
    >>> u, rest = s.step()
    >>> float(u[0]), len(rest)
    (1.0, 1)
    >>> u, rest2 = rest.step()
    >>> float(u[0]), rest2 == rest
    (2.0, True)
    """

    __slots__ = ("_commands",)

    def __init__(self, commands: Any) -> None:
        arr = as_finite_array(commands, "commands")
        if arr.ndim == 1 and arr.shape[0] == 0:
            raise InvalidArgument("commands: expected k >= 1 commands, got an empty sequence")
        if arr.ndim == 1:
            arr = arr.reshape(1, -1)
            arr.flags.writeable = False
        if arr.ndim != 2:
            raise DimensionMismatch(
                f"commands: expected shape (k, m), got {arr.shape}"
            )
        if arr.shape[0] == 0:
            raise InvalidArgument("commands: expected k >= 1 commands, got an empty sequence")
        if arr.shape[1] == 0:
            raise DimensionMismatch("commands: expected m >= 1 entries per command, got 0")
        if not arr.flags.c_contiguous:
            arr = np.ascontiguousarray(arr)
            arr.flags.writeable = False
        self._commands: NDArray[np.float64] = arr

    @classmethod
    def repeat(cls, command: Any, times: int = 1) -> CommandSequence:
        """Return the sequence holding ``command`` ``times`` times."""
        u = as_finite_array(command, "command", ndim=1)
        return cls(np.tile(u, (as_index(times, "times", minimum=1), 1)))

    @property
    def commands(self) -> NDArray[np.float64]:
        """The commands, a read-only array of shape ``(k, m)``."""
        return self._commands

    @property
    def command_dim(self) -> int:
        """m, the length of one command."""
        return int(self._commands.shape[1])

    @property
    def first(self) -> NDArray[np.float64]:
        """``s[0]``, the command that actuates next."""
        out: NDArray[np.float64] = self._commands[0]
        return out

    @property
    def last(self) -> NDArray[np.float64]:
        """The last command, which repeats forever once the sequence is used up."""
        out: NDArray[np.float64] = self._commands[-1]
        return out

    def __len__(self) -> int:
        return int(self._commands.shape[0])

    def step(self) -> tuple[NDArray[np.float64], CommandSequence]:
        """Return ``(s[0], s[1:])``, or ``(s[0], s)`` when ``len(s) == 1``."""
        if len(self) == 1:
            return self._commands[0], self
        rest = CommandSequence.__new__(CommandSequence)
        rest._commands = self._commands[1:]
        return self._commands[0], rest

    def command_at(self, i: int) -> NDArray[np.float64]:
        """The command applied at step ``i >= 0`` (the last one for ``i >= len``)."""
        i = as_index(i, "i")
        out: NDArray[np.float64] = self._commands[min(i, len(self) - 1)]
        return out

    def __eq__(self, other: object) -> bool:
        if not issubclass(type(other), CommandSequence):
            return NotImplemented
        # The slot itself, whatever a subclass defines under the name.
        theirs = _COMMANDS_SLOT.__get__(other)
        return bool(np.array_equal(self._commands, theirs))

    def __hash__(self) -> int:
        return hash((self._commands.shape, self._commands.tobytes()))

    def __repr__(self) -> str:
        return f"CommandSequence(k={len(self)}, m={self.command_dim})"


_COMMANDS_SLOT: Any = CommandSequence.__dict__["_commands"]
