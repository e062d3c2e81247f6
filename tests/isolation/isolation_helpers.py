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
