"""Run ``bbverify campaign`` in this process and count what it leaves behind (on demand).

    /work/venv/bin/python benchmarks/campaign_leaks.py --faults hostile --targets demo --steps 20000

Every argument goes to ``bbverify campaign`` unchanged (keep ``--workers 1``, the
default, so the episodes run in this process). Before the campaign it records this
process's threads, child processes and open descriptors; after it (every system is
closed by then) it prints what is new, at once and again after a grace of
``GRACE`` seconds (abandoned in-process calls that were still running return by then
or are counted as leaked threads). Linux only for processes and descriptors.
"""

from __future__ import annotations

import os
import sys
import threading
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bbverify.cli import main as bbverify_main

GRACE = 5.0
REUSED = {"bbverify-check", "bbverify-kernel", "bbverify-ac", "bbverify-lbc", "tqdm_monitor"}


def _children() -> set[int]:
    me = str(os.getpid())
    out = set()
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            with open(f"/proc/{entry}/stat") as f:
                fields = f.read().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if fields[1] == me and fields[0] != "Z":
            out.add(int(entry))
    return out


def _snapshot() -> tuple[set[int], set[int], set[str]]:
    threads = {t.ident for t in threading.enumerate() if t.ident is not None}
    return threads, _children(), set(os.listdir("/proc/self/fd"))


def _report(label: str, before: tuple[set[int], set[int], set[str]]) -> tuple[int, int, int]:
    threads, children, fds = _snapshot()
    new = [t for t in threading.enumerate() if t.ident in threads - before[0]]
    # bbverify's reused daemon worker threads (one per calling thread and name, kept
    # idle between calls) and tqdm's monitor are not leaks; a second thread of one
    # name (an abandoned call still running) is.
    names = [t.name for t in new]
    pool = {n for n in names if n in REUSED}
    leaked = (len(names) - len(pool), len(children - before[1]), len(fds - before[2]))
    print(f"leaked after close() {label}: threads {leaked[0]}, processes {leaked[1]}, "
          f"descriptors {leaked[2]}; reused worker threads alive: {sorted(pool) or 'none'}"
          + (f"; new threads: {names}" if leaked[0] else ""))
    return leaked


def main() -> int:
    before = _snapshot()
    start = time.perf_counter()
    code = bbverify_main(["campaign", *sys.argv[1:]])
    print(f"campaign exit status {code}, wall {time.perf_counter() - start:.1f} s")
    _report("(at once)", before)
    time.sleep(GRACE)
    leaked = _report(f"(after {GRACE:g} s)", before)
    with open("/proc/loadavg") as f:
        print(f"load average: {' '.join(f.read().split()[:3])}")
    return code or int(any(leaked))


if __name__ == "__main__":
    sys.exit(main())
