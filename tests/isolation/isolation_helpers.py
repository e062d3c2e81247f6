"""Helpers of the process-isolation tests: open descriptors and process liveness."""

from __future__ import annotations

import os


def open_fds() -> set[str]:
    """This process's open descriptors (Linux: /proc/self/fd)."""
    return set(os.listdir("/proc/self/fd"))


def is_gone(pid: int) -> bool:
    """True when ``pid`` no longer runs (absent, or a zombie awaiting its reaper)."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] == "Z"
    except FileNotFoundError:
        return True


def process_state(pid: int) -> str:
    """The one-letter state of ``pid`` from /proc (R, S, T = stopped, Z, ...)."""
    with open(f"/proc/{pid}/stat") as f:
        return f.read().rsplit(")", 1)[1].split()[0]


def libc_syscall(number: int, *args: int) -> int:
    """``syscall(number, *args)`` through the C library; :class:`OSError` on failure."""
    import ctypes

    libc = ctypes.CDLL(None, use_errno=True)
    libc.syscall.restype = ctypes.c_long
    result = libc.syscall(ctypes.c_long(number), *(ctypes.c_long(a) for a in args))
    if result == -1:
        err = ctypes.get_errno()
        raise OSError(err, f"syscall {number}: {os.strerror(err)}")
    return int(result)
