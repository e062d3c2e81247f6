"""Run small dense solves with single-threaded BLAS (private).

SLSQP's subproblems here are small (a few hundred variables). Multi-threaded
OpenBLAS makes them 10-20x *slower* on a loaded 2-core machine (threads spin and
wait for each other), so the MPC solves run inside :func:`single_threaded_blas`.
This finds the OpenBLAS builds already loaded by numpy and scipy (Linux only, via
``/proc/self/maps``) and sets their thread count through ctypes, restoring it on
exit; elsewhere it does nothing.
"""

from __future__ import annotations

import ctypes
import threading
from collections.abc import Iterator
from contextlib import contextmanager

_LOCK = threading.Lock()
_HANDLES: list[tuple[object, object]] | None = None


def _handles() -> list[tuple[object, object]]:
    global _HANDLES
    if _HANDLES is not None:
        return _HANDLES
    found: list[tuple[object, object]] = []
    try:
        with open("/proc/self/maps") as fh:
            paths = {line.split()[-1] for line in fh if "openblas" in line.lower()}
    except OSError:
        paths = set()
    for path in sorted(paths):
        try:
            lib = ctypes.CDLL(path)
        except OSError:
            continue
        for get_name, set_name in (
            ("scipy_openblas_get_num_threads64_", "scipy_openblas_set_num_threads64_"),
            ("scipy_openblas_get_num_threads", "scipy_openblas_set_num_threads"),
            ("openblas_get_num_threads", "openblas_set_num_threads"),
        ):
            getter = getattr(lib, get_name, None)
            setter = getattr(lib, set_name, None)
            if getter is not None and setter is not None:
                getter.restype = ctypes.c_int
                setter.argtypes = [ctypes.c_int]
                found.append((getter, setter))
                break
    _HANDLES = found
    return found


@contextmanager
def single_threaded_blas() -> Iterator[None]:
    """Context manager: every loaded OpenBLAS uses one thread inside the block."""
    with _LOCK:
        handles = _handles()
        before = [int(g()) for g, _ in handles]  # type: ignore[operator]
        for _, s in handles:
            s(1)  # type: ignore[operator]
        try:
            yield
        finally:
            for (_, s), n in zip(handles, before):
                s(n)  # type: ignore[operator]
