"""Running untrusted controllers: in-process with a deadline, or in a worker process.

In-process calls run in a daemon thread and are abandoned past their deadline. An
abandoned call cannot be stopped: it keeps running until it returns by itself. Such
calls are bounded: each controller (and each decision module's check) may have at
most ``max_abandoned`` (default :data:`MAX_ABANDONED`) abandoned calls still running;
beyond that it is treated as absent ("no proposal") until they return, so that a
controller that hangs on every call cannot pile up threads and starve honest calls.
The counts are reported (:meth:`InProcessRunner.abandoned`, and in the fault text).

What each mode enforces:

- In-process (``isolation=None``), no deadline: the call runs on the caller's thread;
  every exception it raises, ``BaseException`` s included (``SystemExit``,
  ``GeneratorExit``, custom subclasses), is a logged fault. Only ``KeyboardInterrupt``
  is re-raised: in-process it cannot be told apart from the user interrupting the run
  (Ctrl-C), which must stop the run.
- In-process with a deadline: the caller stops waiting at the deadline. Python code
  that holds the GIL in a long C loop (a big numpy call, a C extension that does not
  release the GIL) delays every thread, the decision module's included, so an
  in-process deadline cannot preempt it: not for controllers, not for the DM's check.
  A ``KeyboardInterrupt`` raised *by the controller* on its worker thread is a fault
  like any other (the user's Ctrl-C arrives on the calling thread).
- Process isolation (``isolation="process"``, :class:`ProcessRunner`): controllers run
  in a worker process that is killed and restarted when it hangs or dies, so deadlines
  hold even against GIL-holding C code. The decision module's own check always runs
  in-process.

In-process, a controller shares the decision module's memory: it can rewrite the
library itself (monkeypatching, ``ctypes``), which no in-process check can stop.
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

__all__ = [
    "MAX_ABANDONED",
    "AbandonedCalls",
    "CallOutcome",
    "InProcessRunner",
    "ProcessRunner",
    "run_with_deadline",
]

#: Default cap on abandoned calls still running, per controller (and per DM check).
MAX_ABANDONED = 2


class AbandonedCalls:
    """Thread-safe count of calls abandoned at their deadline that are still running."""

    __slots__ = ("_lock", "_running", "total")

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._running = 0
        #: Every call ever abandoned (finished or not).
        self.total = 0

    @property
    def running(self) -> int:
        """Abandoned calls that have not returned yet."""
        return self._running

    def _add(self) -> None:
        with self._lock:
            self._running += 1
            self.total += 1

    def _finish(self) -> None:
        with self._lock:
            self._running -= 1


class _Task:
    __slots__ = ("abandoned", "box", "done", "fn", "tracker")

    def __init__(self, fn: Callable[[], Any], tracker: AbandonedCalls | None) -> None:
        self.fn = fn
        self.tracker = tracker
        self.box: dict[str, Any] = {}
        self.done = threading.Event()
        self.abandoned = False


class _Worker:
    """A daemon thread that runs submitted calls one at a time (reused across calls).

    Starting a thread costs about 80-120 us here, handing a call to a waiting one
    about 25 us; a decision step makes three deadline-capped calls. A worker whose
    call overran its deadline is abandoned: it finishes (or hangs in) that call and
    then exits, and the next call gets a fresh worker. When the late call returns, it
    is taken off its tracker's count of abandoned calls.
    """

    def __init__(self, name: str) -> None:
        self._tasks: queue.SimpleQueue[_Task | None] = queue.SimpleQueue()
        self._lock = threading.Lock()
        self.abandoned = False
        threading.Thread(target=self._serve, daemon=True, name=name).start()

    def _serve(self) -> None:
        while True:
            task = self._tasks.get()
            if task is None:  # abandoned: its caller stopped waiting
                return
            try:
                task.box["ok"] = task.fn()
            except BaseException as exc:  # reported to the caller, never raised here
                task.box["error"] = exc
            task.fn = _done  # drop the controller's closure and its arguments
            with self._lock:
                task.done.set()
                if task.abandoned and task.tracker is not None:
                    task.tracker._finish()

    def run(self, fn: Callable[[], Any], deadline: float, tracker: AbandonedCalls | None = None) -> tuple[str, Any]:
        task = _Task(fn, tracker)
        self._tasks.put(task)
        if not task.done.wait(deadline):
            with self._lock:
                if not task.done.is_set():
                    task.abandoned = True
                    if tracker is not None:
                        tracker._add()
            self.abandoned = True  # the next call gets a fresh worker
            self._tasks.put(None)  # this one exits once its late call ends
            return "timeout", None
        if "error" in task.box:
            return "error", task.box["error"]
        return "ok", task.box.get("ok")


def _done() -> None:
    return None


#: Workers by (calling thread, name): a call never queues behind another caller's.
_WORKERS: dict[tuple[int, str], _Worker] = {}
_WORKERS_LOCK = threading.Lock()


def _forget_workers_after_fork() -> None:
    """A forked child has none of its parent's threads: start afresh."""
    global _WORKERS_LOCK
    _WORKERS.clear()
    _WORKERS_LOCK = threading.Lock()


os.register_at_fork(after_in_child=_forget_workers_after_fork)


def run_with_deadline(
    fn: Callable[[], Any],
    deadline: float | None,
    name: str = "bbverify-call",
    *,
    abandoned: AbandonedCalls | None = None,
    max_abandoned: int | None = None,
) -> tuple[str, Any]:
    """Run ``fn()``; return ``("ok", value)``, ``("error", exc)``, ``("timeout", None)``
    or ``("absent", n)``.

    Without a deadline ``fn`` runs here, and every ``BaseException`` it raises except
    ``KeyboardInterrupt`` (the user interrupting the run) is returned as an error.
    With one it runs in a daemon worker thread (one per calling thread and ``name``,
    reused while its calls finish in time) that is abandoned, not awaited, when the
    deadline passes (it cannot be killed, nor preempted while it holds the GIL: use
    the worker process of :class:`ProcessRunner` for code that must be stopped).

    Parameters
    ----------
    abandoned
        Counts this caller's abandoned calls still running; with ``max_abandoned``,
        a call is not started while ``abandoned.running >= max_abandoned`` and the
        result is ``("absent", abandoned.running)``.
    """
    if deadline is None:
        try:
            return "ok", fn()
        except KeyboardInterrupt:
            raise
        except BaseException as exc:  # a failure is data for the caller
            return "error", exc
    if abandoned is not None and max_abandoned is not None and abandoned.running >= max_abandoned:
        return "absent", abandoned.running
    key = (threading.get_ident(), name)
    with _WORKERS_LOCK:
        worker = _WORKERS.get(key)
        if worker is None or worker.abandoned:
            worker = _WORKERS[key] = _Worker(name)
    return worker.run(fn, deadline, abandoned)


class CallOutcome:
    """Result of one controller call: ``ok`` with ``value``, or a fault with ``reason``."""

    __slots__ = ("ok", "reason", "value")

    def __init__(self, ok: bool, value: Any = None, reason: str = "") -> None:
        self.ok = ok
        self.value = value
        self.reason = reason


class InProcessRunner:
    """Call controllers in this process, each call capped by a deadline (seconds).

    Parameters
    ----------
    controllers
        Name -> callable.
    max_abandoned
        Per controller, the number of calls abandoned at their deadline that may
        still be running; while that many are, the controller is not called and the
        outcome is a fault ("treated as absent").
    """

    def __init__(self, controllers: dict[str, Callable[..., Any]], max_abandoned: int = MAX_ABANDONED) -> None:
        self._controllers = dict(controllers)
        self.max_abandoned = int(max_abandoned)
        self._abandoned = {name: AbandonedCalls() for name in self._controllers}

    def abandoned(self, name: str) -> int:
        """Abandoned calls of controller ``name`` still running."""
        return self._abandoned[name].running

    @property
    def abandoned_calls(self) -> dict[str, int]:
        """Abandoned calls still running, by controller."""
        return {name: a.running for name, a in self._abandoned.items()}

    def call(
        self,
        name: str,
        args: tuple[Any, ...],
        deadline: float | None,
        convert: Callable[[Any], Any] | None = None,
    ) -> CallOutcome:
        """Call controller ``name`` with ``args``; faults become a failed outcome.

        ``convert``, when given, turns the controller's return value into trusted data
        (see :mod:`bbverify.boundary`) inside the same deadline-capped call, so that
        the hooks of the returned object run under the controller's deadline.
        """
        fn = self._controllers[name]
        tracker = self._abandoned[name]
        if convert is None:
            def call() -> Any:
                return fn(*args)
        else:
            def call() -> Any:
                return convert(fn(*args))
        status, value = run_with_deadline(
            call, deadline, name=f"bbverify-{name}", abandoned=tracker, max_abandoned=self.max_abandoned
        )
        if status == "timeout":
            return CallOutcome(
                False,
                reason=f"{name} exceeded its deadline of {deadline} s ({tracker.running} abandoned "
                f"call(s) still running)",
            )
        if status == "absent":
            return CallOutcome(
                False,
                reason=f"{name} treated as absent (no proposal): {value} abandoned calls still "
                f"running past their deadline (cap {self.max_abandoned})",
            )
        if status == "error":
            return CallOutcome(False, reason=f"{name} raised {type(value).__name__}: {value}")
        return CallOutcome(True, value)

    def close(self) -> None:
        """Nothing to release in-process (abandoned calls end when they return)."""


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
