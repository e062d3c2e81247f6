"""Running untrusted controllers: in-process with a deadline, or in a worker process.

In-process calls run in a daemon thread and are abandoned past their deadline (a
controller that never returns leaks its thread, and can still hurt the process: use
``isolation="process"`` for code you do not trust to that degree). In the worker
process, the decision module never runs untrusted code: the worker is killed and
restarted when it hangs or dies, and only plain data crosses back.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import queue
import threading
import traceback
from collections.abc import Callable
from multiprocessing.connection import Connection
from typing import Any

__all__ = ["CallOutcome", "InProcessRunner", "ProcessRunner", "run_with_deadline"]


class _Worker:
    """A daemon thread that runs submitted calls one at a time (reused across calls).

    Starting a thread costs about 80-120 us here, handing a call to a waiting one
    about 25 us; a decision step makes three deadline-capped calls. A worker whose
    call overran its deadline is abandoned: it finishes (or hangs in) that call and
    then exits, and the next call gets a fresh worker.
    """

    def __init__(self, name: str) -> None:
        self._tasks: queue.SimpleQueue[tuple[Callable[[], Any], dict[str, Any], threading.Event] | None] = (
            queue.SimpleQueue()
        )
        self.abandoned = False
        threading.Thread(target=self._serve, daemon=True, name=name).start()

    def _serve(self) -> None:
        while True:
            task = self._tasks.get()
            if task is None:  # abandoned: its caller stopped waiting
                return
            fn, box, done = task
            try:
                box["ok"] = fn()
            except BaseException as exc:  # reported to the caller, never raised here
                box["error"] = exc
            done.set()

    def run(self, fn: Callable[[], Any], deadline: float) -> tuple[str, Any]:
        box: dict[str, Any] = {}
        done = threading.Event()
        self._tasks.put((fn, box, done))
        if not done.wait(deadline):
            self.abandoned = True  # the next call gets a fresh worker
            self._tasks.put(None)  # this one exits once its late call ends
            return "timeout", None
        if "error" in box:
            return "error", box["error"]
        return "ok", box.get("ok")


#: Workers by (calling thread, name): a call never queues behind another caller's.
_WORKERS: dict[tuple[int, str], _Worker] = {}
_WORKERS_LOCK = threading.Lock()


def _forget_workers_after_fork() -> None:
    """A forked child has none of its parent's threads: start afresh."""
    global _WORKERS_LOCK
    _WORKERS.clear()
    _WORKERS_LOCK = threading.Lock()


os.register_at_fork(after_in_child=_forget_workers_after_fork)


def run_with_deadline(fn: Callable[[], Any], deadline: float | None, name: str = "bbverify-call") -> tuple[str, Any]:
    """Run ``fn()``; return ``("ok", value)``, ``("error", exc)`` or ``("timeout", None)``.

    Without a deadline ``fn`` runs here. With one it runs in a daemon worker thread
    (one per calling thread and ``name``, reused while its calls finish in time) that
    is abandoned, not awaited, when the deadline passes (it cannot be killed: use the
    worker process of :class:`ProcessRunner` for code that must be stopped).
    """
    if deadline is None:
        try:
            return "ok", fn()
        except Exception as exc:  # a failure is data for the caller
            return "error", exc
    key = (threading.get_ident(), name)
    with _WORKERS_LOCK:
        worker = _WORKERS.get(key)
        if worker is None or worker.abandoned:
            worker = _WORKERS[key] = _Worker(name)
    return worker.run(fn, deadline)


class CallOutcome:
    """Result of one controller call: ``ok`` with ``value``, or a fault with ``reason``."""

    __slots__ = ("ok", "reason", "value")

    def __init__(self, ok: bool, value: Any = None, reason: str = "") -> None:
        self.ok = ok
        self.value = value
        self.reason = reason


class InProcessRunner:
    """Call controllers in this process, each call capped by a deadline (seconds)."""

    def __init__(self, controllers: dict[str, Callable[..., Any]]) -> None:
        self._controllers = controllers

    def call(self, name: str, args: tuple[Any, ...], deadline: float | None) -> CallOutcome:
        """Call controller ``name`` with ``args``; faults become a failed outcome."""
        fn = self._controllers[name]
        status, value = run_with_deadline(lambda: fn(*args), deadline, name=f"bbverify-{name}")
        if status == "timeout":
            return CallOutcome(False, reason=f"{name} exceeded its deadline of {deadline} s")
        if status == "error":
            return CallOutcome(False, reason=f"{name} raised {type(value).__name__}: {value}")
        return CallOutcome(True, value)

    def close(self) -> None:
        """Nothing to release in-process."""


def _worker_main(conn: Connection, controllers: dict[str, Callable[..., Any]]) -> None:
    while True:
        try:
            message = conn.recv()
        except (EOFError, OSError):
            return
        if message is None:
            return
        name, args = message
        try:
            value = controllers[name](*args)
            conn.send(("ok", value))
        except BaseException as exc:
            try:
                conn.send(("error", f"{type(exc).__name__}: {exc}", traceback.format_exc(limit=3)))
            except Exception:
                conn.send(("error", f"{type(exc).__name__}", ""))


class ProcessRunner:
    """Call controllers in a worker process that is killed and restarted on faults.

    The worker is started with the ``fork`` method where available, so controllers
    need not be picklable; their return values must be.

    Parameters
    ----------
    controllers
        Name -> callable.
    """

    def __init__(self, controllers: dict[str, Callable[..., Any]]) -> None:
        self._controllers = controllers
        methods = mp.get_all_start_methods()
        self._ctx: Any = mp.get_context("fork" if "fork" in methods else "spawn")
        self._proc: Any = None
        self._conn: Connection | None = None
        self.restarts = 0
        self._start()

    def _start(self) -> None:
        parent, child = self._ctx.Pipe(duplex=True)
        proc = self._ctx.Process(
            target=_worker_main, args=(child, self._controllers), daemon=True,
            name="bbverify-controllers",
        )
        proc.start()
        child.close()
        self._proc, self._conn = proc, parent

    def _restart(self) -> None:
        self._kill()
        self.restarts += 1
        self._start()

    def _kill(self) -> None:
        if self._proc is not None and self._proc.is_alive():
            self._proc.kill()
        if self._proc is not None:
            self._proc.join(5)
        if self._conn is not None:
            self._conn.close()
        self._proc, self._conn = None, None

    def call(self, name: str, args: tuple[Any, ...], deadline: float | None) -> CallOutcome:
        """Call controller ``name`` in the worker; hangs and crashes restart it."""
        if self._conn is None or self._proc is None or not self._proc.is_alive():
            self._restart()
        conn = self._conn
        assert conn is not None
        try:
            conn.send((name, args))
            if not conn.poll(deadline):
                self._restart()
                return CallOutcome(False, reason=f"{name} exceeded its deadline of {deadline} s (worker restarted)")
            reply = conn.recv()
        except (EOFError, OSError, BrokenPipeError) as exc:
            self._restart()
            return CallOutcome(False, reason=f"{name}: worker process died ({type(exc).__name__}); restarted")
        except Exception as exc:
            self._restart()
            return CallOutcome(False, reason=f"{name}: could not transfer the result ({exc})")
        if reply[0] == "ok":
            return CallOutcome(True, reply[1])
        return CallOutcome(False, reason=f"{name} raised {reply[1]}")

    def close(self) -> None:
        """Stop the worker process."""
        if self._conn is not None:
            try:
                self._conn.send(None)
            except (OSError, BrokenPipeError):
                pass
        self._kill()
