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
  hold even against GIL-holding C code, a reply that stalls mid-frame, garbage or a
  dead worker. Only a data-only frame of float64 bytes crosses back
  (:mod:`bbverify._wire`): nothing the worker sends is unpickled or executed in this
  process. The decision module's own check always runs in-process.

In-process, a controller shares the decision module's memory: it can rewrite the
library itself (monkeypatching, ``ctypes``), which no in-process check can stop.

The worker as an operating-system attacker. The worker runs as the same user as the
decision module. Before any controller runs (and before it starts a thread) it closes
every inherited descriptor but its three channel ends (0, 1 and 2 become /dev/null),
leaves the parent's session and process group (``setsid``), makes itself the
out-of-memory killer's first choice, and (``sandbox=True``, the default, on Linux
x86_64 and aarch64) installs the seccomp filter of :mod:`bbverify._sandbox`: writing
or modifying files, writing or tracing other processes' memory (``/proc/<pid>/mem``
opened for writing, ``process_vm_writev``, ``ptrace``), signalling any process but
itself (directly, by pidfd, or by an I/O owner), changing other processes' limits
or scheduling, starting processes and Unix-socket connections all fail with
``EPERM``: a ``PermissionError`` in the controller, so a fault and no proposal
(``tests/isolation/test_os_attacks.py`` attacks each channel). What remains:

- *Reading*. Reads stay allowed (controllers import modules and read data lazily),
  so a controller can read ``/proc/<ppid>/mem``, ``/proc/<ppid>/environ`` and every
  file the user can read, including, read-only through ``/proc/<ppid>/fd/<n>``, the
  files the parent has open: a confidentiality leak, not a safety hole (nothing it
  reads changes a decision). The runners' channels are Unix socket pairs, not pipes,
  because /proc reopens a pipe (read-only, past the filter) and a worker could then
  drain another runner's requests; a socket it does not reopen.
- *Lazy imports and later reads* of the parent see files the worker can no longer
  write; a process other than the worker (anything the controller started before the
  filter, i.e. nothing bbverify starts) is outside this runner's reach.
- *Resources*. CPU, memory and threads are not capped: a worker can slow the machine
  (its calls are still cut at their deadlines) or use up the user's process limit
  (``RLIMIT_NPROC`` counts threads), so that the parent cannot start threads or
  re-fork a worker. TCP/IP sockets stay allowed: a same-user service listening on
  the network could act for the controller.
- *Shared memory*. A writable ``MAP_SHARED`` mapping the parent holds at fork time is
  shared with the worker, and a System V shared-memory segment the parent attached is
  reachable by its key (bbverify creates neither; POSIX shared memory needs a
  writable open, which is denied).
- *numba's cache*. numba writes its cache next to a module: a ``cache=True`` function
  first decorated or compiled inside the worker is a fault (the cache write is
  denied); one the parent compiled before the runner started runs (the F-16 model:
  the parent's checker compiles it).
- *No filter*. With ``sandbox=False``, on other systems or architectures, or where
  seccomp is unavailable (then a ``RuntimeWarning`` says so and
  :attr:`ProcessRunner.sandboxed` is False) none of the above holds beyond the
  descriptor hygiene. Kernel bugs and side channels are out of scope.

The real answer is a different user (or container, or machine) for the worker: then
the kernel's permission checks, not a filter list, keep it from the parent.

Two clocks (``clock=``): ``"wall"`` (the default, real time: a call is late when the
caller has waited ``deadline`` seconds) and ``"cpu"``: a call is late when its worker
thread has *used* ``deadline`` seconds of CPU time (Linux's per-thread CPU clock), or,
whatever it used, after :data:`CPU_WALL_BACKSTOP` times its deadline of wall-clock time
(a call that sleeps or blocks). With the CPU clock an outcome does not depend on the
machine's load nor on other threads holding the GIL, so offline studies (fuzz
campaigns, their replays) get the same decisions on a loaded machine as on an idle
one; a real-time loop measures real time and keeps the wall clock.
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import pickle
import queue
import signal
import struct
import sys
import threading
import time
import warnings
import weakref
from collections.abc import Callable
from typing import Any

from bbverify import _sandbox, _wire
from bbverify.errors import InvalidArgument, UnsupportedOperation

__all__ = [
    "CLOCKS",
    "CPU_WALL_BACKSTOP",
    "MAX_ABANDONED",
    "AbandonedCalls",
    "CallOutcome",
    "InProcessRunner",
    "ProcessRunner",
    "run_with_deadline",
]

#: Default cap on abandoned calls still running, per controller (and per DM check).
MAX_ABANDONED = 2

#: The clocks a deadline can be measured on (see the module docstring).
CLOCKS = ("wall", "cpu")

#: With ``clock="cpu"``, a call is abandoned after this many times its deadline of
#: wall-clock time even when it has used less CPU time (it sleeps, waits or is
#: starved): a hang that burns no CPU still ends.
CPU_WALL_BACKSTOP = 20.0


def check_clock(clock: object, name: str = "clock") -> str:
    """``clock`` if it is one of :data:`CLOCKS` (and the CPU clock is available here),
    else :class:`InvalidArgument` in one line."""
    if not isinstance(clock, str) or clock not in CLOCKS:
        raise InvalidArgument(f"{name}: expected one of {CLOCKS}, got {clock!r}")
    if clock == "cpu" and not hasattr(time, "pthread_getcpuclockid"):
        raise InvalidArgument(f"{name}: 'cpu' needs per-thread CPU clocks (time.pthread_getcpuclockid), "
                              "which this platform lacks; use 'wall'")
    return clock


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
    __slots__ = ("abandoned", "box", "cpu_start", "cpu_used", "done", "fn", "tracker")

    def __init__(self, fn: Callable[[], Any], tracker: AbandonedCalls | None) -> None:
        self.fn = fn
        self.tracker = tracker
        self.box: dict[str, Any] = {}
        self.done = threading.Event()
        self.abandoned = False
        #: The worker thread's CPU clock when the call started (None: not started yet).
        self.cpu_start: float | None = None
        #: CPU seconds the call used (set when it returns).
        self.cpu_used = 0.0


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
        thread = threading.Thread(target=self._serve, daemon=True, name=name)
        thread.start()  # returns once the thread runs, so its ident is known
        self._cpu_clock: int | None = None
        if hasattr(time, "pthread_getcpuclockid") and thread.ident is not None:
            self._cpu_clock = time.pthread_getcpuclockid(thread.ident)

    def _serve(self) -> None:
        while True:
            task = self._tasks.get()
            if task is None:  # abandoned: its caller stopped waiting
                return
            task.cpu_start = self._cpu_now()
            try:
                task.box["ok"] = task.fn()
            except BaseException as exc:  # reported to the caller, never raised here
                task.box["error"] = exc
            task.cpu_used = self._cpu_now() - task.cpu_start
            task.fn = _done  # drop the controller's closure and its arguments
            with self._lock:
                task.done.set()
                if task.abandoned and task.tracker is not None:
                    task.tracker._finish()

    def _cpu_now(self) -> float:
        """This worker thread's CPU clock (0 where the platform has none)."""
        return 0.0 if self._cpu_clock is None else time.clock_gettime(self._cpu_clock)

    def _cpu_used(self, task: _Task) -> float:
        if task.done.is_set():
            return task.cpu_used
        start = task.cpu_start
        return 0.0 if start is None else self._cpu_now() - start

    def _wait_cpu(self, task: _Task, deadline: float) -> bool:
        """Wait until the call returns (True) or has used ``deadline`` CPU seconds or
        :data:`CPU_WALL_BACKSTOP` deadlines of wall time (False)."""
        give_up = time.monotonic() + CPU_WALL_BACKSTOP * deadline
        while True:
            left = deadline - self._cpu_used(task)
            wall_left = give_up - time.monotonic()
            if left <= 0.0 or wall_left <= 0.0:
                return task.done.is_set()
            # The call cannot use more CPU than wall time: waiting `left` is never too long.
            # A floor of 0.5 ms keeps a starved worker's last microseconds from turning
            # this loop into a spin (a call that ends over budget is late anyway).
            if task.done.wait(max(min(left, wall_left), 5e-4)):
                return True

    def run(
        self, fn: Callable[[], Any], deadline: float, tracker: AbandonedCalls | None = None,
        clock: str = "wall", used: list[float] | None = None,
    ) -> tuple[str, Any]:
        task = _Task(fn, tracker)
        began = time.perf_counter()
        self._tasks.put(task)
        finished = task.done.wait(deadline) if clock == "wall" else self._wait_cpu(task, deadline)
        if used is not None:
            took = time.perf_counter() - began if clock == "wall" else task.cpu_used
            used.append(took if finished else deadline)
        if not finished:
            with self._lock:
                if not task.done.is_set():
                    task.abandoned = True
                    if tracker is not None:
                        tracker._add()
            self.abandoned = True  # the next call gets a fresh worker
            self._tasks.put(None)  # this one exits once its late call ends
            return "timeout", None
        if clock == "cpu" and task.cpu_used > deadline:
            # Returned, but over its CPU budget: late, whatever the waiter saw (so the
            # outcome depends on the CPU the call used only). The worker is free again.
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
    clock: str = "wall",
    used: list[float] | None = None,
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
    clock
        ``"wall"`` or ``"cpu"`` (the module docstring says what each measures).
    used
        When given, the seconds the call took on ``clock`` are appended (a call
        abandoned or over its budget counts as its whole deadline).
    """
    check_clock(clock)
    if deadline is None:
        now = time.perf_counter if clock == "wall" else time.thread_time  # this thread runs it
        began = now()
        try:
            return "ok", fn()
        except KeyboardInterrupt:
            raise
        except BaseException as exc:  # a failure is data for the caller
            return "error", exc
        finally:
            if used is not None:
                used.append(now() - began)
    if abandoned is not None and max_abandoned is not None and abandoned.running >= max_abandoned:
        return "absent", abandoned.running
    key = (threading.get_ident(), name)
    with _WORKERS_LOCK:
        worker = _WORKERS.get(key)
        if worker is None or worker.abandoned:
            worker = _WORKERS[key] = _Worker(name)
    return worker.run(fn, deadline, abandoned, clock, used)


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
    clock
        What the deadlines measure: ``"wall"`` (default) or ``"cpu"`` (module docstring).
    """

    def __init__(
        self, controllers: dict[str, Callable[..., Any]], max_abandoned: int = MAX_ABANDONED,
        clock: str = "wall",
    ) -> None:
        self._controllers = dict(controllers)
        self.max_abandoned = int(max_abandoned)
        self.clock = check_clock(clock)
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
            call, deadline, name=f"bbverify-{name}", abandoned=tracker, max_abandoned=self.max_abandoned,
            clock=self.clock,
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


# --------------------------------------------------------------------- process isolation

_LEN = struct.Struct("<Q")
#: Bytes of one request (parent -> worker); requests are the DM's own data.
_MAX_REQUEST = 1 << 30
#: The reply channel's descriptor inside a worker process (None elsewhere). Exposed for
#: the hostile-controller library (bbverify.testing.hostile), which writes partial
#: frames to it; hostile code could find the descriptor in /proc/self/fd anyway.
_WORKER_REPLY_FD: int | None = None


def _load_prctl() -> Callable[[], None] | None:
    """``prctl(PR_SET_PDEATHSIG, SIGKILL)`` for a forked child (Linux only), resolved
    in the parent so that the child does no dynamic loading."""
    if not sys.platform.startswith("linux"):
        return None
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        prctl = libc.prctl
    except (OSError, AttributeError):  # pragma: no cover - no libc prctl
        return None
    pr_set_pdeathsig = 1

    def set_pdeathsig() -> None:
        prctl(pr_set_pdeathsig, int(signal.SIGKILL), 0, 0, 0)

    return set_pdeathsig


_SET_PDEATHSIG = _load_prctl()


def _read_request(fd: int) -> Any:
    """One length-prefixed request (blocking; the worker has nothing else to do)."""
    head = b""
    while len(head) < _LEN.size:
        chunk = os.read(fd, _LEN.size - len(head))
        if not chunk:
            return None
        head += chunk
    (n,) = _LEN.unpack(head)
    if n > _MAX_REQUEST:
        return None
    parts: list[bytes] = []
    got = 0
    while got < n:
        chunk = os.read(fd, min(n - got, 1 << 20))
        if not chunk:
            return None
        parts.append(chunk)
        got += len(chunk)
    return pickle.loads(b"".join(parts))  # the parent's own data: trusted


def _watch_parent(fd: int) -> None:
    """Exit the worker when the parent's end of the watchdog channel closes (it died)."""
    try:
        while os.read(fd, 1):
            pass
    finally:
        os._exit(0)


def _worker_main(
    req_fd: int, rep_fd: int, watchdog_fd: int, parent_pid: int, controllers: dict[str, Callable[..., Any]],
    pdeathsig: bool = True, sandbox: bool = False,
) -> None:
    """The body of a forked worker process; never returns (``os._exit``).

    Detaches from everything of the parent's but its three channel ends: every other
    descriptor is closed and fds 0, 1, 2 point to /dev/null (so a supervisor that
    waits for the parent's stdout to close is not held up by the worker). The
    worker dies with its parent: ``PR_SET_PDEATHSIG`` on Linux, and everywhere a
    watchdog thread that exits when the parent's end of the watchdog channel closes.
    (Linux sends the parent-death signal when the *thread* that forked exits, so it
    is only armed, ``pdeathsig``, for workers forked by the main thread.)
    The worker then leaves the parent's session (``setsid``: no controlling
    terminal, its own process group), raises its OOM score to the maximum and, with
    ``sandbox``, installs the seccomp filter of :mod:`bbverify._sandbox` before it
    starts any thread or runs any controller; if
    the kernel refuses the filter the worker exits (every call is then a fault: fail
    closed, never an unfiltered worker the caller believes filtered).
    Each request ``(seq, name, args)`` is answered by one frame of :mod:`bbverify._wire`.
    """
    global _WORKER_REPLY_FD
    code = 0
    try:
        if pdeathsig and _SET_PDEATHSIG is not None:
            _SET_PDEATHSIG()
        if os.getppid() != parent_pid:  # the parent died before prctl took effect
            os._exit(0)
        # The user's Ctrl-C is the parent's to handle (it then closes the runner).
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        # A parent started with a closed stdio descriptor may have handed us a channel
        # end as 0, 1 or 2: move it clear of the /dev/null redirection first.
        import fcntl  # POSIX only, like fork: imported here so that Windows imports bbverify

        req_fd, rep_fd, watchdog_fd = (
            fcntl.fcntl(fd, fcntl.F_DUPFD, 3) if fd <= 2 else fd for fd in (req_fd, rep_fd, watchdog_fd)
        )
        devnull = os.open(os.devnull, os.O_RDWR)
        for fd in (0, 1, 2):
            if devnull != fd:
                os.dup2(devnull, fd)
        keep = sorted({0, 1, 2, req_fd, rep_fd, watchdog_fd})
        for lo, hi in zip(keep, [*keep[1:], _max_fd()]):
            if hi > lo + 1:
                os.closerange(lo + 1, hi)
        _WORKER_REPLY_FD = rep_fd
        # No controlling terminal, no share in the parent's process group (a
        # group-wide signal or job control from the worker reaches itself only).
        with contextlib.suppress(OSError):  # already a group leader: keep going
            os.setsid()
        # The out-of-memory killer takes the worker first (raising one's own score
        # needs no privilege), not the decision module.
        with contextlib.suppress(OSError), open("/proc/self/oom_score_adj", "w") as f:
            f.write("1000")
        if sandbox:
            _sandbox.install()  # before any thread: threads inherit the filter
        threading.Thread(target=_watch_parent, args=(watchdog_fd,), daemon=True, name="bbverify-watchdog").start()
        while True:
            message = _read_request(req_fd)
            if message is None:
                break
            seq, name, args = message
            try:
                value = controllers[name](*args)
                frame = _wire.encode_value(value, seq)
            except BaseException as exc:  # the controller's fault, reported as data
                frame = _wire.encode_error(_wire.describe_exception(exc), seq)
            try:
                _wire.write_all(rep_fd, frame, None)
            except _wire.WireError:
                break
    except BaseException:
        code = 1
    finally:
        os._exit(code)


def _max_fd() -> int:
    try:
        return max(int(os.sysconf("SC_OPEN_MAX")), 256)
    except (ValueError, OSError):  # pragma: no cover
        return 65536


def _channel() -> tuple[int, int]:
    """A one-way byte channel ``(read_fd, write_fd)``, like ``os.pipe()`` but a Unix
    socket pair shut down the other way: a socket cannot be reopened through
    ``/proc/<pid>/fd/<n>`` (a pipe can, read-only even under the worker's filter), so
    a controller in one worker cannot drain or read another runner's channels."""
    import socket  # stdlib; here so that importing bbverify does not load it

    reader, writer = socket.socketpair(socket.AF_UNIX, socket.SOCK_STREAM)
    reader.shutdown(socket.SHUT_WR)
    writer.shutdown(socket.SHUT_RD)
    return reader.detach(), writer.detach()


class _WorkerProcess:
    """One forked worker: its pid and the parent's ends of its three channels."""

    __slots__ = ("pid", "rep_r", "req_w", "wd_w")

    def __init__(self, controllers: dict[str, Callable[..., Any]], sandbox: bool = False) -> None:
        req_r, req_w = _channel()
        rep_r, rep_w = _channel()
        wd_r, wd_w = _channel()
        parent_pid = os.getpid()
        pdeathsig = threading.current_thread() is threading.main_thread()
        pid = os.fork()
        if pid == 0:  # the child
            _worker_main(req_r, rep_w, wd_r, parent_pid, controllers, pdeathsig, sandbox)
        for fd in (req_r, rep_w, wd_r):
            os.close(fd)
        os.set_blocking(req_w, False)  # writes are bounded by the call's deadline
        self.pid: int | None = pid
        self.rep_r, self.req_w, self.wd_w = rep_r, req_w, wd_w

    def alive(self) -> bool:
        if self.pid is None:
            return False
        try:
            done, _ = os.waitpid(self.pid, os.WNOHANG)
        except ChildProcessError:
            done = self.pid
        if done:
            self.pid = None
        return self.pid is not None

    def kill(self) -> None:
        """SIGKILL, reap, close the channels (idempotent)."""
        for name in ("req_w", "rep_r", "wd_w"):
            fd = getattr(self, name)
            if fd >= 0:
                with contextlib.suppress(OSError):
                    os.close(fd)
                setattr(self, name, -1)
        pid, self.pid = self.pid, None
        if pid is None:
            return
        with contextlib.suppress(ProcessLookupError):
            os.kill(pid, signal.SIGKILL)
        # A SIGKILLed process is reaped at once unless it is stuck in the kernel;
        # do not let such a one hang the decision module: give up after 5 s.
        give_up = time.monotonic() + 5.0
        while True:
            try:
                done, _ = os.waitpid(pid, os.WNOHANG)
            except ChildProcessError:
                return
            if done or time.monotonic() > give_up:
                return
            time.sleep(0.001)


def _kill_all(box: list[_WorkerProcess | None]) -> None:
    worker, box[0] = box[0], None
    if worker is not None:
        worker.kill()


class ProcessRunner:
    """Call controllers in a worker process that is killed and restarted on faults.

    The worker is forked (POSIX only), so controllers need not be picklable; their
    arguments must be. A reply crosses back as a data-only frame
    (:mod:`bbverify._wire`): the worker converts the return value to a float64
    array (a ``CommandSequence`` by its commands), and the parent builds a fresh
    read-only array from the bytes; it never unpickles worker data and runs none of
    the returned object's code.

    A call (request and whole reply) is bounded by its deadline: a worker that hangs,
    sends part of a frame and stalls, sends a malformed frame, or dies is killed
    and restarted (``restarts`` counts them), and the call is a fault. Without a
    deadline a call waits until the worker answers or dies.

    The worker holds only its own channel ends (one-way Unix socket pairs, which
    unlike pipes cannot be reopened through /proc; no other descriptor of the parent, and
    /dev/null as stdin, stdout and stderr) and dies with the parent: by
    ``PR_SET_PDEATHSIG`` on Linux for workers started from the main thread (Linux
    delivers that signal when the *thread* that forked exits, so a worker started
    from another thread relies on the watchdog alone), and everywhere when the
    parent's end of a watchdog channel closes.

    Parameters
    ----------
    controllers
        Name -> callable.
    sandbox
        Install the seccomp filter of :mod:`bbverify._sandbox` in the worker (default
        on): the controllers cannot write files, signal, trace or write the memory of
        other processes, nor start processes. Where it cannot be installed (not
        Linux, an unknown architecture, no seccomp) a ``RuntimeWarning`` says so and
        the runner works without it (:attr:`sandboxed` is False, :attr:`sandbox_reason`
        says why). ``sandbox=False`` is for controllers that must write files.

    Attributes
    ----------
    sandboxed : bool
        Whether the workers run under the filter.
    sandbox_reason : str or None
        Why they do not (None when they do, or when ``sandbox=False``).

    Notes
    -----
    What process isolation guarantees, each tested in ``tests/isolation``:

    - nothing the worker sends executes in the parent (no unpickling, no hooks of
      returned objects; ``__reduce__`` payloads, lying ``__array__``/``__len__``/
      ``__float__``/``__iter__`` run, if at all, in the worker);
    - with a deadline, every call returns within it plus the time to kill and
      re-fork the worker, whether the worker hangs, holds the GIL, sends part of a
      frame and stalls, stops reading requests, or sends garbage or stale frames;
    - exits, signals and segfaults in the worker are faults, followed by a restart;
    - the worker never outlives the parent and holds none of its descriptors;
    - sandboxed (the default, Linux x86_64/aarch64), the worker cannot write files,
      write or trace the parent's memory, signal, re-limit or reschedule any other
      process, start processes, nor reach Unix-socket services (the module docstring
      lists what remains: reading, resources, TCP/IP);
    - ``close()`` leaves no process, thread or descriptor behind.

    What it does not: the DM's checker still runs in the parent (its results and
    certificates are canonicalised by the trusted boundary, not by this runner);
    without a deadline a hung worker blocks the call; arguments are pickled (they
    are the DM's own data); and, as with any fork of a multi-threaded process, a
    lock held by another parent thread at fork time stays held in the worker (a
    controller that waits for it hangs, which the deadline then handles).
    """

    def __init__(self, controllers: dict[str, Callable[..., Any]], sandbox: bool = True) -> None:
        if not hasattr(os, "fork"):
            raise UnsupportedOperation("isolation='process' needs os.fork (POSIX)")
        if not isinstance(sandbox, bool):
            raise InvalidArgument(f"sandbox: expected True or False, got {sandbox!r}")
        self.sandbox_reason = _sandbox.unavailable_reason() if sandbox else None
        self.sandboxed = sandbox and self.sandbox_reason is None
        if self.sandbox_reason is not None:
            warnings.warn(f"isolation='process': the worker runs without its seccomp filter "
                          f"({self.sandbox_reason})", RuntimeWarning, stacklevel=2)
        self._controllers = dict(controllers)
        self._box: list[_WorkerProcess | None] = [None]
        self._finalizer = weakref.finalize(self, _kill_all, self._box)
        self._lock = threading.Lock()
        self._seq = 0
        self._closed = False
        self.restarts = 0
        self._box[0] = _WorkerProcess(self._controllers, self.sandboxed)

    @property
    def pid(self) -> int | None:
        """The current worker's process id (None when there is none)."""
        worker = self._box[0]
        return None if worker is None else worker.pid

    def _restart(self) -> None:
        _kill_all(self._box)
        self.restarts += 1
        self._box[0] = _WorkerProcess(self._controllers, self.sandboxed)

    def call(self, name: str, args: tuple[Any, ...], deadline: float | None) -> CallOutcome:
        """Call controller ``name`` in the worker; hangs, bad frames and crashes restart it."""
        with self._lock:
            return self._call(name, args, deadline)

    def _call(self, name: str, args: tuple[Any, ...], deadline: float | None) -> CallOutcome:
        if self._closed:
            raise InvalidArgument("ProcessRunner.call: the runner is closed")
        deadline_at = None if deadline is None else time.monotonic() + deadline
        worker = self._box[0]
        if worker is None or not worker.alive():
            self._restart()
            worker = self._box[0]
        assert worker is not None
        self._seq = (self._seq + 1) & 0xFFFFFFFF
        seq = self._seq
        data = pickle.dumps((seq, name, args), protocol=pickle.HIGHEST_PROTOCOL)
        try:
            _wire.write_all(worker.req_w, _LEN.pack(len(data)) + data, deadline_at)
            frame = _wire.read_frame(worker.rep_r, deadline_at)
            if frame.seq != seq:
                raise _wire.MalformedFrame(f"reply to call {frame.seq}, expected {seq}")
        except _wire.FrameTimeout:
            self._restart()
            return CallOutcome(False, reason=f"{name} exceeded its deadline of {deadline} s (worker restarted)")
        except _wire.FrameClosed as exc:
            self._restart()
            return CallOutcome(False, reason=f"{name}: worker process died ({exc}); restarted")
        except _wire.MalformedFrame as exc:
            self._restart()
            return CallOutcome(False, reason=f"{name}: worker sent a malformed reply ({exc}); worker restarted")
        if frame.status == _wire.STATUS_OK:
            return CallOutcome(True, frame.array)
        if frame.status == _wire.STATUS_UNREADABLE:
            return CallOutcome(False, reason=f"{name} returned an unreadable value ({frame.message})")
        return CallOutcome(False, reason=f"{name} raised {frame.message}")

    def close(self) -> None:
        """Kill the worker process and close its channels (idempotent; later calls raise)."""
        with self._lock:
            self._closed = True
            self._finalizer()
