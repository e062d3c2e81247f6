"""The in-process deadline runner: reused worker threads, abandoned on overrun."""

from __future__ import annotations

import multiprocessing as mp
import threading
import time

import pytest

from bbverify.isolation import run_with_deadline


def test_results_errors_and_timeouts_are_reported():
    assert run_with_deadline(lambda: 7, 1.0) == ("ok", 7)
    status, exc = run_with_deadline(lambda: 1 / 0, 1.0)
    assert status == "error"
    assert isinstance(exc, ZeroDivisionError)
    t0 = time.perf_counter()
    assert run_with_deadline(lambda: time.sleep(60.0), 0.05) == ("timeout", None)
    # Abandoned, not awaited: far less than the call's 60 s, whatever the load.
    assert time.perf_counter() - t0 < 30.0


def test_a_hung_call_does_not_block_the_next_one_of_the_same_name():
    release = threading.Event()
    assert run_with_deadline(release.wait, 0.05, "same")[0] == "timeout"
    # The worker is stuck in release.wait(); the next call gets a fresh worker.
    assert run_with_deadline(lambda: "next", 1.0, "same") == ("ok", "next")
    release.set()
    time.sleep(0.05)
    assert run_with_deadline(lambda: "again", 1.0, "same") == ("ok", "again")


def test_calls_run_off_the_caller_thread_and_reuse_one_worker():
    me = threading.get_ident()
    a = run_with_deadline(threading.get_ident, 1.0, "reuse")[1]
    b = run_with_deadline(threading.get_ident, 1.0, "reuse")[1]
    assert a == b != me
    assert run_with_deadline(threading.get_ident, None, "reuse") == ("ok", me)


def test_concurrent_callers_never_queue_behind_each_other():
    """Two threads with the same name: a slow call in one must not time out the other's."""
    out: dict[str, tuple[str, object]] = {}

    def slow() -> None:
        out["slow"] = run_with_deadline(lambda: time.sleep(0.5) or "slow", 2.0, "shared")

    t = threading.Thread(target=slow)
    t.start()
    time.sleep(0.05)
    out["fast"] = run_with_deadline(lambda: "fast", 0.2, "shared")
    t.join()
    assert out == {"slow": ("ok", "slow"), "fast": ("ok", "fast")}


def _in_child(queue) -> None:
    queue.put(run_with_deadline(lambda: "child", 2.0, "forked"))


@pytest.mark.skipif("fork" not in mp.get_all_start_methods(), reason="needs the fork start method")
def test_a_forked_child_starts_its_own_workers():
    assert run_with_deadline(lambda: "parent", 1.0, "forked") == ("ok", "parent")
    ctx = mp.get_context("fork")
    q = ctx.Queue()
    p = ctx.Process(target=_in_child, args=(q,))
    p.start()
    try:
        assert q.get(timeout=10) == ("ok", "child")
    finally:
        p.join(10)
