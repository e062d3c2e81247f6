"""One test per attack class on ``isolation="process"``: whatever the worker's
controller returns or does, the parent runs none of its code, every call returns
within its deadline plus a stated slack, and a broken worker is restarted.

SLACK (5 s) is the stated allowance over a call's deadline for killing and
re-forking the worker on a loaded machine; the tests assert nothing tighter.
"""

from __future__ import annotations

import faulthandler
import os
import signal
import time
from pathlib import Path

import numpy as np
import pytest
from isolation_helpers import is_gone

from bbverify import _wire
from bbverify.isolation import ProcessRunner

SLACK = 5.0
DEADLINE = 0.3

pytestmark = pytest.mark.skipif(not hasattr(os, "fork"), reason="process isolation needs fork")


def _honest(x):
    return np.asarray(x, dtype=float) + 1.0


#: For calls that must *not* time out (crashes, garbage, payloads): generous, so that a
#: loaded machine that schedules the worker late cannot turn the fault into a timeout.
GENEROUS = 20.0


def _run(fn, *args, deadline=GENEROUS):
    runner = ProcessRunner({"f": fn, "honest": _honest})
    try:
        start = time.monotonic()
        outcome = runner.call("f", args, deadline)
        elapsed = time.monotonic() - start
        after = runner.call("honest", (np.zeros(2),), 10.0)  # the runner still works
        assert after.ok, after.reason
        np.testing.assert_array_equal(after.value, np.ones(2))
        return outcome, elapsed, runner.restarts
    finally:
        runner.close()


def _write_marker(path):
    Path(path).write_text(f"payload ran in {os.getpid()}")
    return 0.0


class _Reducing:
    """An object whose unpickling would run ``payload(*args)``."""

    def __init__(self, payload, *args):
        self.payload, self.args = payload, args

    def __reduce__(self):
        return self.payload, self.args


@pytest.mark.parametrize("make", [
    lambda marker: _Reducing(_write_marker, str(marker)),
    lambda marker: [_Reducing(_write_marker, str(marker))],
    lambda marker: _Reducing(os._exit, 17),
    lambda marker: _Reducing(time.sleep, 3600),
])
def test_reduce_payload_never_runs_in_the_parent(tmp_path, make):
    marker = tmp_path / "ran"
    outcome, elapsed, _ = _run(lambda: make(marker))
    assert not outcome.ok
    assert "unreadable" in outcome.reason
    assert not marker.exists()
    assert elapsed < GENEROUS + SLACK  # and we are alive to say so


class _Lying:
    """Hooks that answer differently on each call and record where they ran."""

    def __init__(self, log):
        self.log, self.calls = log, 0

    def _note(self):
        self.calls += 1
        with open(self.log, "a") as f:
            f.write(f"{os.getpid()}\n")
        return self.calls

    def __array__(self, dtype=None, copy=None):
        return np.full(2, float(self._note()))

    def __len__(self):
        return self._note()

    def __float__(self):
        return float(self._note())

    def __iter__(self):
        return iter([float(self._note())] * self._note())

    def __getitem__(self, i):
        return float(self._note())


@pytest.mark.parametrize("hook", ["__array__", "__len__", "__float__", "__iter__"])
def test_lying_hooks_run_only_in_the_worker(tmp_path, hook):
    log = tmp_path / "hooks"
    cls = type("OnlyHook", (_Lying,), {h: None for h in ("__array__", "__len__", "__float__", "__iter__") if h != hook})
    outcome, _, _ = _run(lambda: cls(log))
    if outcome.ok:  # a clean array: fresh, float64, read-only, ours
        assert type(outcome.value) is np.ndarray
        assert outcome.value.dtype == np.float64
        assert not outcome.value.flags.writeable
        assert outcome.value.flags.owndata
    else:
        assert "unreadable" in outcome.reason
    pids = {int(p) for p in log.read_text().split()} if log.exists() else set()
    assert os.getpid() not in pids


def _write_reply(data: bytes) -> None:
    from bbverify import isolation

    assert isolation._WORKER_REPLY_FD is not None
    os.write(isolation._WORKER_REPLY_FD, data)


def test_partial_frame_then_stall_is_a_hang(monkeypatch):
    def stall():
        _write_reply(_wire.encode_value(np.zeros(3), 1)[: _wire.HEADER.size // 2])
        time.sleep(3600)

    outcome, elapsed, restarts = _run(stall, deadline=DEADLINE)
    assert not outcome.ok
    assert "exceeded its deadline" in outcome.reason
    assert elapsed < DEADLINE + SLACK
    assert restarts == 1


def test_partial_payload_then_stall_is_a_hang():
    def stall():
        frame = _wire.encode_value(np.zeros(1000), 1)
        _write_reply(frame[: _wire.HEADER.size + 100])
        time.sleep(3600)

    outcome, elapsed, restarts = _run(stall, deadline=DEADLINE)
    assert not outcome.ok
    assert "exceeded its deadline" in outcome.reason
    assert elapsed < DEADLINE + SLACK
    assert restarts == 1


def test_the_monkeypatched_worker_that_sends_half_a_header(monkeypatch):
    """The worker's own reply writer replaced (as a compromised worker would)."""

    def half_then_sleep(fd, data, deadline_at):
        os.write(fd, data[: _wire.HEADER.size // 2])
        time.sleep(3600)

    monkeypatch.setattr(_wire, "write_all", half_then_sleep)
    runner = ProcessRunner({"f": _honest})  # forked with the patched writer
    monkeypatch.undo()  # the parent writes requests with the real one
    try:
        start = time.monotonic()
        outcome = runner.call("f", (np.zeros(1),), DEADLINE)
        assert time.monotonic() - start < DEADLINE + SLACK
        assert not outcome.ok
        assert "exceeded its deadline" in outcome.reason
        assert runner.restarts == 1
        assert runner.call("f", (np.zeros(1),), 10.0).ok  # the fresh worker is honest
    finally:
        runner.close()


@pytest.mark.parametrize("garbage", [
    b"\x00" * _wire.HEADER.size,
    b"GARBAGE" * 10,
    _wire.HEADER.pack(_wire.MAGIC, 1, 0, 1, 1, 1, 2**40, 0, 2**43),  # oversized length
    _wire.HEADER.pack(_wire.MAGIC, 1, 1, 0, 0, 1, 0, 0, 2**20),  # oversized message
])
def test_garbage_frame_is_a_fault_and_restarts(garbage):
    def send_garbage():
        _write_reply(garbage)
        return np.zeros(1)  # and then a genuine frame, which must not be read as the answer

    outcome, elapsed, restarts = _run(send_garbage)
    assert not outcome.ok
    assert "malformed" in outcome.reason
    assert restarts == 1
    assert elapsed < GENEROUS + SLACK


def test_a_stale_frame_is_not_taken_as_the_answer():
    def two_frames():
        _write_reply(_wire.encode_value(np.full(1, 99.0), 12345))
        return np.zeros(1)

    outcome, _, restarts = _run(two_frames)
    assert not outcome.ok
    assert "malformed" in outcome.reason
    assert restarts == 1


def _segfault():
    faulthandler.disable()  # a real crash, without a traceback dump
    os.kill(os.getpid(), signal.SIGSEGV)


@pytest.mark.parametrize("crash", [lambda: os._exit(3), _segfault, lambda: os.kill(os.getpid(), signal.SIGKILL)])
def test_worker_death_restarts(crash):
    outcome, elapsed, restarts = _run(crash)
    assert not outcome.ok
    assert "worker process died" in outcome.reason
    assert restarts == 1
    assert elapsed < GENEROUS + SLACK


@pytest.mark.parametrize("exc", [SystemExit(3), KeyboardInterrupt(), type("Custom", (BaseException,), {})("x")])
def test_base_exceptions_in_the_worker_are_faults(exc):
    def throw():
        raise exc

    outcome, _, restarts = _run(throw)
    assert not outcome.ok
    assert "raised" in outcome.reason
    assert restarts == 0


def test_a_gil_hog_is_stopped_by_the_deadline():
    outcome, elapsed, restarts = _run(lambda: sum(range(10**11)), deadline=DEADLINE)  # hours of C loop holding the GIL
    assert not outcome.ok
    assert "exceeded its deadline" in outcome.reason
    assert restarts == 1
    assert elapsed < DEADLINE + SLACK


def test_a_worker_that_stops_reading_requests_cannot_block_the_parent():
    """The controller forges the reply to its own call, then never lets the worker
    read again: the next request (larger than the pipe buffer) cannot be written,
    and that too is bounded by the call's deadline."""

    def forge_then_sleep():
        _write_reply(_wire.encode_value(np.zeros(1), 1))  # the first call is number 1
        time.sleep(3600)

    runner = ProcessRunner({"f": forge_then_sleep, "g": lambda x: x})
    try:
        first = runner.call("f", (), DEADLINE)
        assert first.ok  # the forged frame is plain data: accepted as the answer
        start = time.monotonic()
        outcome = runner.call("g", (np.zeros(2_000_000),), DEADLINE)
        assert time.monotonic() - start < DEADLINE + SLACK
        assert not outcome.ok
        assert "exceeded its deadline" in outcome.reason
        assert runner.restarts == 1
    finally:
        runner.close()


def test_close_leaks_no_process_thread_or_descriptor(no_leaks):
    runner = ProcessRunner({"f": _honest, "hang": lambda: time.sleep(3600), "die": lambda: os._exit(1)})
    pids = {runner.pid}
    assert runner.call("f", (np.zeros(1),), 10.0).ok
    runner.call("hang", (), 0.05)
    pids.add(runner.pid)
    runner.call("die", (), 10.0)
    pids.add(runner.pid)
    assert runner.call("f", (np.zeros(1),), 10.0).ok
    runner.close()
    runner.close()  # idempotent
    assert runner.pid is None
    assert all(p is not None and is_gone(p) for p in pids)


def test_a_forgotten_runner_is_cleaned_up_when_collected(no_leaks):
    import gc

    runner = ProcessRunner({"f": _honest})
    pid = runner.pid
    assert pid is not None
    del runner
    gc.collect()
    assert is_gone(pid)


def test_a_worker_started_from_a_thread_outlives_that_thread():
    """Linux's parent-death signal follows the forking *thread*: it is not armed
    there, so the worker must not die when that thread ends."""
    import threading

    box = {}
    t = threading.Thread(target=lambda: box.setdefault("runner", ProcessRunner({"f": _honest})))
    t.start()
    t.join()
    runner = box["runner"]
    try:
        time.sleep(0.2)  # a parent-death signal, if armed, would have been sent by now
        outcome = runner.call("f", (np.zeros(1),), 10.0)
        assert outcome.ok
        assert runner.restarts == 0
    finally:
        runner.close()


def test_without_a_deadline_a_dead_worker_is_still_a_fault():
    """No deadline: the call waits for the reply, but a worker that dies ends the wait."""
    outcome, _, restarts = _run(lambda: os._exit(5), deadline=None)
    assert not outcome.ok
    assert "worker process died" in outcome.reason
    assert restarts == 1


def test_a_closed_runner_refuses_calls():
    from bbverify.errors import InvalidArgument

    runner = ProcessRunner({"f": _honest})
    runner.close()
    with pytest.raises(InvalidArgument, match="closed"):
        runner.call("f", (np.zeros(1),), 1.0)
