"""The threaded fleet RK4 gives the serial kernel's bits, and is safe to call anywhere.

Claims:
* ``rk4_segments_parallel`` (aircraft spread over numba's threads) equals
  ``rk4_segments`` exactly, also when one aircraft leaves the hard domain and
  the whole fleet stops there, and with ``record_every`` > 1;
* ``simulate_segments(parallel=...)`` gives the same Rollout for True, False, None,
  and the default picks threads only for enough work;
* a fork()ed child can simulate after the parent used the threads (GNU OpenMP
  would terminate it: the wrapper runs serially there), and Python threads may
  call it concurrently (numba's workqueue layer would abort: one threaded call at
  a time, the others serially).
"""

from __future__ import annotations

import importlib
import math
import multiprocessing as mp
import threading

import numpy as np
import pytest

import bbverify.aircraft.f16 as f16
from bbverify.aircraft.f16 import _kernels


def _fleet(n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """n aircraft on a circle, mixed modes, 6 segments of 1 s (bank flips sign)."""
    x0 = np.empty((n, 16))
    modes = np.empty((6, n), dtype=np.int64)
    params = np.zeros((6, n, f16.NUM_PARAMS))
    for i in range(n):
        ang = 2 * math.pi * i / n
        pe, pn = 30000.0 * math.cos(ang), 30000.0 * math.sin(ang)
        x0[i] = f16.initial_state(
            807.0, 1000.0 + 100.0 * i, math.atan2(-pe, -pn), pn, pe
        )
        if i % 3 == 0:
            modes[:, i] = f16.WAYPOINT
            params[:, i] = [-pe, -pn, 1000.0, 807.0]
        elif i % 3 == 1:
            modes[:, i] = f16.BANK_HOLD
            params[:, i] = [math.radians(30.0), 1000.0, 807.0, 0.0]
            params[1::2, i, 0] *= -1.0
        else:
            modes[:, i] = f16.STRAIGHT_LEVEL
            params[:, i] = [1200.0, 700.0, 0.0, 0.0]
    return x0, modes, params


def _kernel_run(
    kernel: object,
    x0: np.ndarray,
    modes: np.ndarray,
    params: np.ndarray,
    record_every: int,
    threads: int = 0,
) -> tuple[int, np.ndarray, np.ndarray, np.ndarray]:
    sps = 30
    n = x0.shape[0]
    total = modes.shape[0] * sps
    states = np.empty((total // record_every + 1, n, 16))
    pos = np.empty((total + 1, n, 2))
    adm = np.empty((total + 1, n), dtype=np.bool_)
    extra = (threads,) if threads else ()
    done = kernel(  # type: ignore[operator]
        x0, modes, params, sps, f16.DT, 0, 0, record_every,
        f16.DEFAULT_LIMITS.as_array(), states, pos, adm, *extra,
    )  # fmt: skip
    return int(done), states, pos, adm


@pytest.mark.parametrize("record_every", [1, 5])
@pytest.mark.parametrize("n", [1, 2, 5])
@pytest.mark.parametrize("failing", [False, True])
def test_parallel_kernel_is_bit_identical(
    record_every: int, n: int, failing: bool
) -> None:
    x0, modes, params = _fleet(n)
    if failing:
        # the last aircraft pushes over 50 ft above the hard -10000 ft floor
        x0[-1, f16.H] = -9950.0
        modes[:, -1] = f16.CONSTANT
        params[:, -1] = [-1.0, 0.0, 0.0, 0.0]
    serial = _kernel_run(_kernels.rk4_segments, x0, modes, params, record_every)
    assert (serial[0] < 180) == failing
    for threads in (1, 2, 3, 8):
        # more sub-fleets than numba threads is allowed (prange shares them out)
        threaded = _kernel_run(
            _kernels.rk4_segments_parallel, x0, modes, params, record_every, threads
        )
        assert serial[0] == threaded[0]
        for a, b in zip(serial[1:], threaded[1:], strict=True):
            np.testing.assert_array_equal(a, b)
    if failing:
        done, states, pos, adm = serial
        # every aircraft stops at the fleet's stop, flagged from there on
        assert not adm[done + 1 :].any()
        np.testing.assert_array_equal(
            pos[done + 1 :], np.broadcast_to(pos[done], pos[done + 1 :].shape)
        )
        first = done // record_every + 1
        # the padded records all hold the state at the stop (not a recorded step)
        np.testing.assert_array_equal(
            states[first:, :, 9:11],
            np.broadcast_to(pos[done], states[first:, :, 9:11].shape),
        )
        np.testing.assert_array_equal(
            states[first:], np.broadcast_to(states[first], states[first:].shape)
        )


def test_parallel_option_changes_nothing_but_speed() -> None:
    x0, modes, params = _fleet(4)
    runs = [
        f16.simulate_segments(x0, modes, params, 1.0, parallel=p)
        for p in (None, True, False)
    ]
    for r in runs[1:]:
        np.testing.assert_array_equal(r.states, runs[0].states)
        np.testing.assert_array_equal(r.positions, runs[0].positions)
        np.testing.assert_array_equal(r.admissible, runs[0].admissible)
        assert r.completed_steps == runs[0].completed_steps


def test_default_uses_threads_only_for_enough_work(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    sim = importlib.import_module("bbverify.aircraft.f16.simulate")
    calls: list[str] = []
    serial, threaded = _kernels.rk4_segments, _kernels.rk4_segments_parallel

    def spy_serial(*args: object) -> int:
        calls.append("serial")
        return int(serial(*args))

    def spy_threaded(*args: object) -> int:
        calls.append("threaded")
        return int(threaded(*args))

    monkeypatch.setattr(_kernels, "rk4_segments", spy_serial)
    monkeypatch.setattr(_kernels, "rk4_segments_parallel", spy_threaded)
    monkeypatch.setattr(sim, "_numba_threads", lambda: 2)
    x0, modes, params = _fleet(4)
    f16.simulate_segments(x0[:1], modes[:, :1], params[:, :1], 10.0)  # 1 aircraft
    f16.simulate_segments(x0, modes, params, 1.0)  # 4 x 180 steps: too little work
    f16.simulate_segments(x0, modes, params, 5.0)  # 4 x 900 steps
    f16.simulate_segments(x0, modes, params, 5.0, parallel=False)
    f16.simulate_segments(x0, modes, params, 1.0, parallel=True)
    assert calls == ["serial", "serial", "threaded", "serial", "threaded"]


def _child(queue: mp.Queue) -> None:  # type: ignore[type-arg]
    x0, modes, params = _fleet(3)
    r = f16.simulate_segments(x0, modes, params, 1.0, parallel=True)
    queue.put(np.asarray(r.positions[-1]).tolist())


@pytest.mark.skipif("fork" not in mp.get_all_start_methods(), reason="needs fork")
def test_forked_child_can_simulate_after_the_parent_used_threads() -> None:
    x0, modes, params = _fleet(3)
    here = f16.simulate_segments(x0, modes, params, 1.0, parallel=True)
    ctx = mp.get_context("fork")
    queue = ctx.Queue()
    proc = ctx.Process(target=_child, args=(queue,))
    proc.start()
    proc.join(120)
    if proc.is_alive():
        proc.kill()
    assert proc.exitcode == 0
    np.testing.assert_array_equal(np.array(queue.get(timeout=10)), here.positions[-1])


def test_concurrent_threads_get_the_same_results() -> None:
    x0, modes, params = _fleet(3)
    expected = f16.simulate_segments(x0, modes, params, 1.0, parallel=False).positions
    results: list[np.ndarray] = []
    lock = threading.Lock()

    def work() -> None:
        r = f16.simulate_segments(x0, modes, params, 1.0, parallel=True)
        with lock:
            results.append(np.asarray(r.positions))

    threads = [threading.Thread(target=work) for _ in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(120)
    assert len(results) == 4
    for r in results:
        np.testing.assert_array_equal(r, expected)
