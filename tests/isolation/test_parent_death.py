"""The worker dies with its parent, and holds none of the parent's descriptors.

A supervisor that runs a script with ``capture_output=True`` waits for the script's
stdout to close; a worker that inherited it would keep the supervisor waiting after
the script was killed. Bounds are generous (60 s for the run, 30 s for the worker
to disappear), not measurements.
"""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
import time

import pytest
from isolation_helpers import is_gone

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="needs fork and /proc")

SCRIPT = textwrap.dedent(
    """
    import os, signal, sys, time
    import numpy as np
    from bbverify.isolation import ProcessRunner

    runner = ProcessRunner({"hang": lambda: time.sleep(3600), "ok": lambda: np.zeros(1)})
    assert runner.call("ok", (), 30.0).ok
    print(runner.pid, flush=True)
    # Call the hanging controller from a thread (no deadline), then die abruptly.
    import threading
    threading.Thread(target=runner.call, args=("hang", (), None), daemon=True).start()
    time.sleep(0.2)
    os.kill(os.getpid(), signal.SIGKILL)
    """
)


@pytest.mark.parametrize("pdeathsig", [True, False], ids=["pdeathsig", "watchdog-only"])
def test_the_worker_dies_with_a_parent_killed_by_sigkill(tmp_path, pdeathsig):
    script = tmp_path / "parent.py"
    source = SCRIPT
    if not pdeathsig:  # the portable watchdog pipe alone must do it
        source = "import bbverify.isolation as iso; iso._SET_PDEATHSIG = None\n" + source
    script.write_text(source)
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([os.getcwd(), *sys.path])}
    proc = subprocess.run([sys.executable, str(script)], capture_output=True, timeout=60, env=env)
    assert proc.returncode == -9, proc.stderr.decode()[-2000:]
    pid = int(proc.stdout.split()[0])
    give_up = time.monotonic() + 30.0
    while not is_gone(pid) and time.monotonic() < give_up:
        time.sleep(0.05)
    assert is_gone(pid), f"worker {pid} outlived its parent"


def test_the_worker_keeps_only_its_own_pipes(tmp_path):
    from bbverify.isolation import ProcessRunner

    def fds():
        return sorted(int(f) for f in os.listdir("/proc/self/fd"))

    def stdio():
        return [os.readlink(f"/proc/self/fd/{i}") for i in (0, 1, 2)]

    extra = open(tmp_path / "held", "w")  # a descriptor the worker must not inherit
    runner = ProcessRunner({"fds": lambda: [float(f) for f in fds()], "stdio": lambda: float(all(p == os.devnull for p in stdio()))})
    try:
        outcome = runner.call("fds", (), 30.0)
        assert outcome.ok
        held = [int(f) for f in outcome.value]
        # 0, 1, 2, its three pipe ends, and the descriptor listdir itself opened.
        assert extra.fileno() not in held
        assert len(held) <= 7
        assert runner.call("stdio", (), 30.0).value.item() == 1.0
    finally:
        runner.close()
        extra.close()


def test_a_parent_without_stdin_still_gets_a_working_worker(tmp_path):
    """With fd 0 closed, os.pipe() hands out 0 for a pipe end; the worker must keep it."""
    script = tmp_path / "nostdin.py"
    script.write_text(textwrap.dedent(
        """
        import os
        os.close(0)
        import numpy as np
        from bbverify.isolation import ProcessRunner
        runner = ProcessRunner({"f": lambda: np.ones(2)})
        outcome = runner.call("f", (), 30.0)
        runner.close()
        print("ok" if outcome.ok else outcome.reason)
        """
    ))
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([os.getcwd(), *sys.path])}
    proc = subprocess.run([sys.executable, str(script)], capture_output=True, timeout=60, env=env)
    assert proc.stdout.decode().strip() == "ok", proc.stderr.decode()[-2000:]
