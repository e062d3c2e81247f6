"""Run small dense solves with single-threaded BLAS (private).

SLSQP's subproblems here are small (a few hundred variables). Multi-threaded
OpenBLAS makes them 10-20x *slower* on a loaded 2-core machine (threads spin and
wait for each other), so the MPC solves run inside :func:`single_threaded_blas`.
threadpoolctl finds every BLAS already loaded by numpy and scipy (OpenBLAS, MKL,
BLIS; on every platform) and limits it, restoring the previous counts on exit.
"""

from __future__ import annotations

import threading
from collections.abc import Iterator
from contextlib import contextmanager

from threadpoolctl import ThreadpoolController

_LOCK = threading.Lock()
_CONTROLLER: ThreadpoolController | None = None


def _controller() -> ThreadpoolController:
    # Inspecting the loaded libraries costs about a millisecond; the MPC calls this
    # every solve, so the controller is built once (numpy and scipy are loaded by then).
    global _CONTROLLER
    if _CONTROLLER is None:
        _CONTROLLER = ThreadpoolController()
    return _CONTROLLER


@contextmanager
def single_threaded_blas() -> Iterator[None]:
    """Context manager: every loaded BLAS uses one thread inside the block."""
    with _LOCK, _controller().limit(limits=1, user_api="blas"):
        yield
