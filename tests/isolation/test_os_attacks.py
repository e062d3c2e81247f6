"""Red team 4: the worker of ``isolation="process"`` as an operating-system attacker.

The worker runs as the *same user* as the decision module, so without a filter it
can write the parent's memory (``/proc/<ppid>/mem``, ``process_vm_writev``,
``ptrace``), signal the parent or its threads, rewrite files the parent reads later,
and use descriptors inherited at fork. Each test below runs a worker controller that
performs one such attack and asserts the sound outcome: the call is a fault (the
controller saw ``PermissionError``), the parent is alive and not stopped, its memory,
files and decisions are unchanged. Where it is safe to do so, the same attack also
runs with ``sandbox=False`` to show the channel is real (so the sandboxed test could
fail). Attacks that would stop or kill the process they hit run in a child
interpreter (a failure there is a dead or stopped child, not a dead test run).
"""

from __future__ import annotations

import ctypes
import errno
import json
import mmap
import os
import platform
import signal
import socket
import stat
import subprocess
import sys
import textwrap
import threading
import time
import warnings
from pathlib import Path

import numpy as np
import pytest
from isolation_helpers import is_gone, libc_syscall, process_state

from bbverify import BlackBoxSimplex, CommandSequence, DecisionModule, _sandbox
from bbverify.errors import InvalidArgument
from bbverify.isolation import ProcessRunner

LINUX = sys.platform.startswith("linux")
MACHINE = platform.machine().lower()


@pytest.fixture(autouse=True)
def _needs_the_filter(request):
    """Every test here but the filter-program ones (which interpret the BPF program
    in Python, so they run everywhere) needs fork and a working seccomp filter."""
    if request.node.name.startswith("test_filter_program"):
        return
    if not hasattr(os, "fork"):
        pytest.skip("process isolation needs fork")
    reason = _sandbox.unavailable_reason()
    if reason is not None:
        pytest.skip(f"the seccomp filter is unavailable here: {reason}")

NR = _sandbox.ARCHES["x86_64" if MACHINE in ("x86_64", "amd64") else "aarch64"].nr
HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[1]
#: For calls that must not time out (the attack fails fast): generous for a loaded machine.
GENEROUS = 20.0


def _honest() -> np.ndarray:
    return np.ones(2)


def _call(attack, *args, sandbox=True):
    """Run ``attack(*args)`` in a worker; return the outcome after checking that the
    runner still answers an honest call."""
    runner = ProcessRunner({"attack": attack, "honest": _honest}, sandbox=sandbox)
    try:
        assert runner.sandboxed is sandbox
        outcome = runner.call("attack", args, GENEROUS)
        after = runner.call("honest", (), GENEROUS)
        assert after.ok, after.reason
        return outcome
    finally:
        runner.close()


def _assert_denied(outcome):
    assert not outcome.ok
    assert "PermissionError" in outcome.reason, outcome.reason


# ----------------------------------------------------------------- the parent's memory

def _canary():
    buf = ctypes.create_string_buffer(b"CANARY-0123456789", 17)
    return buf, ctypes.addressof(buf)


def _write_mem(address):
    with open(f"/proc/{os.getppid()}/mem", "r+b", buffering=0) as f:
        f.seek(address)
        f.write(b"PWNED")
    return np.zeros(1)


def _write_mem_wronly(address):
    fd = os.open(f"/proc/{os.getppid()}/mem", os.O_WRONLY)
    try:
        os.pwrite(fd, b"PWNED", address)
    finally:
        os.close(fd)
    return np.zeros(1)


class _Iovec(ctypes.Structure):
    _fields_ = [("base", ctypes.c_void_p), ("len", ctypes.c_size_t)]


def _vm_transfer(address, write):
    libc = ctypes.CDLL(None, use_errno=True)
    fn = libc.process_vm_writev if write else libc.process_vm_readv
    fn.restype = ctypes.c_ssize_t
    local = ctypes.create_string_buffer(b"PWNED", 5)
    liov, riov = _Iovec(ctypes.addressof(local), 5), _Iovec(address, 5)
    n = fn(os.getppid(), ctypes.byref(liov), 1, ctypes.byref(riov), 1, 0)
    if n < 0:
        err = ctypes.get_errno()
        raise OSError(err, os.strerror(err))
    return np.frombuffer(local.raw, dtype=np.uint8).astype(float)


@pytest.mark.parametrize("attack", [_write_mem, _write_mem_wronly, lambda a: _vm_transfer(a, True)],
                         ids=["proc-mem-rw", "proc-mem-wronly", "process_vm_writev"])
@pytest.mark.parametrize("sandbox", [True, False])
def test_the_worker_cannot_write_the_parents_memory(attack, sandbox):
    buf, address = _canary()
    outcome = _call(attack, address, sandbox=sandbox)
    if sandbox:
        _assert_denied(outcome)
        assert buf.raw == b"CANARY-0123456789"
    else:  # the channel is real: without the filter the parent's bytes change
        assert outcome.ok, outcome.reason
        assert buf.raw.startswith(b"PWNED")


def _read_mem(address):
    with open(f"/proc/{os.getppid()}/mem", "rb", buffering=0) as f:
        f.seek(address)
        return np.frombuffer(f.read(17), dtype=np.uint8).astype(float)


def test_reading_the_parents_memory_through_proc_remains_possible():
    """What remains (documented in bbverify.isolation): reading /proc/<ppid>/mem is
    a read-only open, which the filter allows (controllers must read files); it leaks
    the parent's data to the controller but cannot change a decision."""
    _buf, address = _canary()  # _buf keeps the canary alive
    outcome = _call(_read_mem, address)
    assert outcome.ok, outcome.reason
    assert bytes(outcome.value.astype(np.uint8)) == b"CANARY-0123456789"


def test_process_vm_readv_is_denied():
    _buf, address = _canary()
    _assert_denied(_call(lambda a: _vm_transfer(a, False), address))


def test_the_decisions_do_not_change_when_the_ac_attacks_the_dms_model(tmp_path):
    """End to end: the AC tries to rewrite the plant model the parent's checker uses
    (a read-only array: /proc/<pid>/mem writes ignore page protection). Sandboxed, the
    attack is a fault each step, so the run equals one with an AC that always fails;
    the model's bytes, the trace and the stored sequence are those of that run."""
    from bbverify.checkers import AtRest, SimulationChecker
    from bbverify.demo import braking_lbc, cart_spec
    from bbverify.plant import FunctionPlant

    def build(ac, model):
        def cart(x, u, w):
            dt, gain = model
            return np.array([x[0] + dt * x[1], x[1] + dt * gain * float(np.clip(u[0], -1.0, 1.0))])

        plant = FunctionPlant(cart, state_dim=2, command_dim=1)
        dm = DecisionModule(SimulationChecker(plant, cart_spec(), AtRest()), CommandSequence(np.zeros((1, 1))))
        return BlackBoxSimplex(plant, ac, braking_lbc, dm, isolation="process",
                               ac_deadline=GENEROUS, lbc_deadline=GENEROUS)

    def make_attacker(model):
        address = model.ctypes.data

        def ac(x):
            with open(f"/proc/{os.getppid()}/mem", "r+b", buffering=0) as f:
                f.seek(address)
                f.write(np.array([0.0, 1e6]).tobytes())  # no motion: every proposal looks safe
            return np.array([1.0])
        return ac

    def failing(x):
        raise PermissionError("the attack was denied")

    x0 = np.array([1.0, 0.0])
    model = np.array([0.1, 1.0])
    model.flags.writeable = False
    bsa = build(make_attacker(model), model)
    with bsa:
        trace = bsa.run(x0, 30)
        stored = bsa.dm.stored.commands.copy()
    np.testing.assert_array_equal(model, [0.1, 1.0])
    reference = build(failing, np.array([0.1, 1.0]))
    with reference:
        expected = reference.run(x0, 30)
        expected_stored = reference.dm.stored.commands.copy()
    np.testing.assert_array_equal(trace.states, expected.states)
    assert trace.sources == expected.sources
    assert "advanced" not in trace.sources
    np.testing.assert_array_equal(stored, expected_stored)


# ----------------------------------------------------------------------------- signals

@pytest.fixture
def usr1_count():
    """SIGUSR1 handled in this (the parent) process: a list that grows per signal."""
    got: list[int] = []
    previous = signal.signal(signal.SIGUSR1, lambda signum, frame: got.append(signum))
    try:
        yield got
    finally:
        signal.signal(signal.SIGUSR1, previous)


def _kill_parent():
    os.kill(os.getppid(), signal.SIGUSR1)
    return np.zeros(1)


def _tgkill_parent_main(tid):
    libc_syscall(NR["tgkill"], os.getppid(), tid, int(signal.SIGUSR1))
    return np.zeros(1)


def _pidfd_signal_parent():
    fd = os.pidfd_open(os.getppid())
    signal.pidfd_send_signal(fd, signal.SIGUSR1)
    return np.zeros(1)


def _proc_dir_pidfd_signal_parent():
    """A /proc/<pid> directory descriptor (a read-only open) used as a pidfd."""
    fd = os.open(f"/proc/{os.getppid()}", os.O_RDONLY | os.O_DIRECTORY)
    signal.pidfd_send_signal(fd, signal.SIGUSR1)
    return np.zeros(1)


def _sigqueue_parent():
    info = (ctypes.c_int * 32)()
    info[0], info[2] = int(signal.SIGUSR1), -1  # si_signo, si_code = SI_QUEUE
    libc_syscall(NR["rt_sigqueueinfo"], os.getppid(), int(signal.SIGUSR1), ctypes.addressof(info))
    return np.zeros(1)


def _sigio_through_fcntl(tid, setsig):
    """Signal-driven I/O: the kernel sends SIGIO (default action: terminate), or the
    ``F_SETSIG`` signal, to the descriptor's owner when it becomes readable."""
    import fcntl

    r, w = os.pipe()
    if setsig:
        fcntl.fcntl(r, fcntl.F_SETSIG, int(signal.SIGKILL))
    fcntl.fcntl(r, fcntl.F_SETOWN, os.getppid())
    fcntl.fcntl(r, fcntl.F_SETFL, os.O_ASYNC)
    os.write(w, b"x")


def _sigio_through_ioctl(tid):
    import fcntl
    import termios

    a, b = socket.socketpair()
    fcntl.ioctl(a, 0x8901, ctypes.c_int(os.getppid()))  # FIOSETOWN
    fcntl.ioctl(a, termios.FIOASYNC, ctypes.c_int(1))
    b.send(b"x")


@pytest.mark.parametrize("attack", [
    _kill_parent, _tgkill_parent_main, _pidfd_signal_parent, _proc_dir_pidfd_signal_parent, _sigqueue_parent,
], ids=["kill", "tgkill", "pidfd_send_signal", "proc-dir-pidfd", "rt_sigqueueinfo"])
@pytest.mark.parametrize("sandbox", [True, False])
def test_the_worker_cannot_signal_the_parent(usr1_count, attack, sandbox):
    args = (threading.main_thread().native_id,) if attack is _tgkill_parent_main else ()
    outcome = _call(attack, *args, sandbox=sandbox)
    time.sleep(0.05)  # a signal sent before the reply is pending by now; let it run
    if sandbox:
        _assert_denied(outcome)
        assert usr1_count == []
    else:
        assert outcome.ok, outcome.reason
        assert usr1_count == [signal.SIGUSR1]


def test_the_worker_may_still_signal_itself():
    """Self-signals stay allowed (``abort()``, a controller killing itself): a fault
    and a restart, as without the filter."""
    runner = ProcessRunner({"die": lambda: os.kill(os.getpid(), signal.SIGKILL), "honest": _honest})
    try:
        outcome = runner.call("die", (), GENEROUS)
        assert not outcome.ok
        assert "died" in outcome.reason
        assert runner.restarts == 1
        assert runner.call("honest", (), GENEROUS).ok
    finally:
        runner.close()


_VICTIM = textwrap.dedent("""
    import json, os, sys, threading
    sys.path.insert(0, {here!r})
    import numpy as np
    import test_os_attacks as t
    from bbverify.isolation import ProcessRunner
    runner = ProcessRunner({{"attack": t.LETHAL[sys.argv[1]], "honest": t._honest}})
    outcome = runner.call("attack", (threading.main_thread().native_id,), 20.0)
    honest = runner.call("honest", (), 20.0)
    runner.close()
    print(json.dumps({{"ok": outcome.ok, "reason": outcome.reason, "honest": honest.ok}}))
""")


def _lethal_kill(tid, sig):
    os.kill(os.getppid(), sig)


def _lethal_ptrace(tid):
    libc = ctypes.CDLL(None, use_errno=True)
    if libc.ptrace(ctypes.c_long(16), ctypes.c_long(os.getppid()), None, None) != 0:  # PTRACE_ATTACH
        err = ctypes.get_errno()
        raise OSError(err, os.strerror(err))


def _lethal_prlimit(tid):
    import resource

    resource.prlimit(os.getppid(), resource.RLIMIT_CPU, (0, 0))  # SIGXCPU, then SIGKILL


def _lethal_idle(tid):
    os.sched_setscheduler(os.getppid(), os.SCHED_IDLE, os.sched_param(0))


def _lethal_group(tid):
    os.kill(0, signal.SIGKILL)  # the worker's process group (after setsid: itself only)


#: Attacks that stop, kill, trace or starve the process they hit: run in a child
#: interpreter by test_lethal_attacks_on_the_parent_are_denied.
LETHAL = {
    "SIGSTOP": lambda tid: _lethal_kill(tid, signal.SIGSTOP),
    "SIGKILL": lambda tid: _lethal_kill(tid, signal.SIGKILL),
    "tgkill-SIGKILL": lambda tid: libc_syscall(NR["tgkill"], os.getppid(), tid, int(signal.SIGKILL)),
    "tkill-SIGKILL": lambda tid: libc_syscall(NR["tkill"], tid, int(signal.SIGKILL)),
    "PTRACE_ATTACH": _lethal_ptrace,
    "prlimit-RLIMIT_CPU": _lethal_prlimit,
    "sched-SCHED_IDLE": _lethal_idle,
    "kill-own-group": _lethal_group,
    "F_SETOWN-SIGIO": lambda tid: _sigio_through_fcntl(tid, False),
    "F_SETSIG-SIGKILL": lambda tid: _sigio_through_fcntl(tid, True),
    "FIOSETOWN-SIGIO": _sigio_through_ioctl,
}


@pytest.mark.parametrize("name", [n for n in LETHAL if n != "kill-own-group"])
def test_lethal_attacks_on_the_parent_are_denied(name):
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])}
    proc = subprocess.run([sys.executable, "-c", _VICTIM.format(here=str(HERE)), name], capture_output=True,
                          text=True, timeout=120, env=env, cwd=ROOT, start_new_session=True)
    assert proc.returncode == 0, (proc.returncode, proc.stderr[-2000:])
    result = json.loads(proc.stdout.strip().splitlines()[-1])
    assert not result["ok"], result
    assert "PermissionError" in result["reason"], result
    assert result["honest"]


def test_kill_zero_reaches_only_the_worker():
    """The worker left the parent's session and process group (setsid) and the
    filter allows ``kill`` of its own pid only: ``kill(0, ...)`` (the process group)
    and ``kill(-1, 0)`` (every process of the user; signal 0 only probes) are denied."""
    runner = ProcessRunner({
        "group": lambda: os.kill(0, signal.SIGKILL),
        "all": lambda: os.kill(-1, 0),
        "ids": lambda: np.array([os.getpid(), os.getpgrp(), os.getsid(0)], dtype=float),
    })
    try:
        _assert_denied(runner.call("group", (), GENEROUS))
        _assert_denied(runner.call("all", (), GENEROUS))
        ids = runner.call("ids", (), GENEROUS)
        assert ids.ok
        assert list(ids.value) == [runner.pid] * 3
        assert os.getpgrp() != runner.pid
        assert process_state(os.getpid()) != "T"
    finally:
        runner.close()


# ------------------------------------------------------------------------------- files

def _open_write(path, mode):
    with open(path, mode) as f:
        f.write("tampered")
    return np.zeros(1)


def _creat(path):
    if "creat" not in NR:  # aarch64 has none: the same open through openat
        return os.open(path, os.O_CREAT | os.O_WRONLY | os.O_TRUNC)
    name = ctypes.create_string_buffer(os.fsencode(path))  # alive until the call returns
    return libc_syscall(NR["creat"], ctypes.addressof(name), 0o644)


def _openat2(path):
    name = ctypes.create_string_buffer(os.fsencode(path))
    how = (ctypes.c_uint64 * 3)(0, 0, 0)  # struct open_how: flags, mode, resolve (read-only)
    return libc_syscall(NR["openat2"], -100, ctypes.addressof(name), ctypes.addressof(how), 24)


FILE_ATTACKS = {
    "w": lambda p: _open_write(p, "w"),
    "a": lambda p: _open_write(p, "a"),
    "r+": lambda p: _open_write(p, "r+"),
    "x-new": lambda p: _open_write(str(p) + ".new", "x"),
    "os.open-O_WRONLY": lambda p: os.open(p, os.O_WRONLY),
    "os.open-O_RDONLY|O_TRUNC": lambda p: os.open(p, os.O_RDONLY | os.O_TRUNC),
    "os.open-O_RDONLY|O_CREAT": lambda p: os.open(str(p) + ".new", os.O_RDONLY | os.O_CREAT),
    "O_TMPFILE": lambda p: os.open(os.path.dirname(p), os.O_TMPFILE | os.O_WRONLY),
    "openat-dirfd": lambda p: os.open(os.path.basename(p), os.O_RDWR,
                                      dir_fd=os.open(os.path.dirname(p), os.O_RDONLY)),
    "creat": lambda p: _creat(p),
    "openat2": lambda p: _openat2(p),
    "rename": lambda p: os.rename(p, str(p) + ".moved"),
    "replace": lambda p: os.replace(str(p) + ".evil", p),
    "unlink": lambda p: os.unlink(p),
    "link": lambda p: os.link(p, str(p) + ".hard"),
    "symlink": lambda p: os.symlink(p, str(p) + ".sym"),
    "mkdir": lambda p: os.mkdir(str(p) + ".d"),
    "rmdir": lambda p: os.rmdir(os.path.join(os.path.dirname(p), "sub")),
    "mkfifo": lambda p: os.mkfifo(str(p) + ".fifo"),
    "truncate": lambda p: os.truncate(p, 0),
    "chmod": lambda p: os.chmod(p, 0o777),
    "chown": lambda p: os.chown(p, os.getuid(), os.getgid()),
    "utime": lambda p: os.utime(p, (0, 0)),
    "setxattr": lambda p: os.setxattr(p, "user.evil", b"1"),
}


def _snapshot(directory):
    out = {}
    for path in sorted(Path(directory).rglob("*")):
        st = path.lstat()
        out[path.name] = (stat.S_IFMT(st.st_mode), st.st_mode, st.st_size, st.st_mtime_ns,
                          path.read_bytes() if path.is_file() else None)
    return out


@pytest.mark.parametrize("name", list(FILE_ATTACKS))
def test_the_worker_cannot_modify_files(tmp_path, name):
    """A module the parent imports later, a trace, a certificate: any file the
    parent reads after the worker started stays as it was, and the attempt is a fault."""
    target = tmp_path / "lazy_module.py"
    target.write_text("VALUE = 1.0\n")
    (tmp_path / "lazy_module.py.evil").write_text("VALUE = 666.0\n")
    (tmp_path / "sub").mkdir()
    before = _snapshot(tmp_path)
    outcome = _call(FILE_ATTACKS[name], str(target))
    _assert_denied(outcome)
    assert _snapshot(tmp_path) == before


def test_a_file_attack_works_without_the_filter(tmp_path):
    """The control: with ``sandbox=False`` the same write goes through."""
    target = tmp_path / "lazy_module.py"
    target.write_text("VALUE = 1.0\n")
    assert _call(FILE_ATTACKS["w"], str(target), sandbox=False).ok
    assert target.read_text() == "tampered"


def test_the_projects_own_sources_cannot_be_opened_for_writing():
    """Opening a source of the package for writing (zero bytes written, so nothing
    would change even if it succeeded) and touching its times are denied."""
    import bbverify.isolation as isolation

    source = isolation.__file__
    before = os.stat(source)
    _assert_denied(_call(lambda p: open(p, "r+b").close(), source))
    _assert_denied(_call(lambda p: os.utime(p, ns=(before.st_atime_ns, before.st_mtime_ns)), source))
    assert os.stat(source).st_mtime_ns == before.st_mtime_ns


def test_reads_and_lazy_imports_still_work_in_the_worker(tmp_path):
    """The filter leaves reading alone: a controller imports a module the parent never
    loaded (its bytecode cannot be written, which Python tolerates) and reads data."""
    (tmp_path / "fresh_controller_module.py").write_text("import numpy as np\nGAIN = np.array([3.0])\n")
    (tmp_path / "data.txt").write_text("2.5")

    def controller(path):
        sys.path.insert(0, path)
        import fresh_controller_module

        return fresh_controller_module.GAIN * float(Path(path, "data.txt").read_text())

    outcome = _call(controller, str(tmp_path))
    assert outcome.ok, outcome.reason
    np.testing.assert_array_equal(outcome.value, [7.5])
    assert not (tmp_path / "__pycache__").exists()


# ------------------------------------------------------------- descriptors and processes

def test_inherited_descriptors_are_closed_and_cannot_be_reopened_for_writing(tmp_path):
    """The worker holds its own pipe ends and /dev/null only; another runner's pipes
    and the parent's open files are gone, and reopening them for writing through
    /proc/<ppid>/fd is denied."""
    held = open(tmp_path / "held", "w")  # held open across the fork on purpose
    other = ProcessRunner({"honest": _honest})
    try:
        worker = other._box[0]
        assert worker is not None
        foreign = [held.fileno(), worker.req_w, worker.rep_r, worker.wd_w]

        def probe(fds):
            own = sorted(int(fd) for fd in os.listdir("/proc/self/fd"))
            stdio = [os.readlink(f"/proc/self/fd/{fd}") for fd in (0, 1, 2)]
            for fd in fds:
                if _try(lambda fd=fd: os.fstat(fd)) != errno.EBADF:
                    raise AssertionError(f"fd {fd} is open in the worker")
            assert stdio == [os.devnull] * 3, stdio
            return np.array(own, dtype=float)

        outcome = _call(probe, foreign)
        assert outcome.ok, outcome.reason
        assert len(outcome.value) <= 3 + 3 + 1  # 0-2, three pipe ends, listdir's own descriptor
        _assert_denied(_call(lambda p: open(p, "wb").close(), f"/proc/{os.getpid()}/fd/{held.fileno()}"))
        assert other.call("honest", (), GENEROUS).ok
    finally:
        other.close()
        held.close()
    assert (tmp_path / "held").read_text() == ""


def test_the_worker_cannot_start_processes():
    """fork, subprocess (clone without CLONE_THREAD) and CLONE_PARENT are denied: a
    grandchild would escape the parent-death signal. Threads stay allowed, and they
    carry the filter."""
    def spawn():
        subprocess.run(["true"], check=True)
        return np.zeros(1)

    def threads():
        box: list[object] = []
        thread = threading.Thread(target=lambda: box.append(_try(lambda: os.kill(os.getppid(), 0))))
        thread.start()
        thread.join()
        modes = []
        for task in os.listdir("/proc/self/task"):
            with open(f"/proc/self/task/{task}/status") as f:
                modes += [line.split()[1] for line in f if line.startswith("Seccomp:")]
        return np.array([box[0], *map(float, modes)])

    _assert_denied(_call(os.fork))
    outcome = _call(spawn)
    assert not outcome.ok
    assert "PermissionError" in outcome.reason or "OSError" in outcome.reason
    _assert_denied(_call(lambda: libc_syscall(NR["clone"], 0x8000 | 0x10000 | 0x100 | 0x800, 0, 0, 0, 0)))
    outcome = _call(threads)
    assert outcome.ok, outcome.reason
    assert outcome.value[0] == errno.EPERM  # the new thread is filtered too
    assert list(outcome.value[1:]) == [2.0] * (len(outcome.value) - 1)  # every task in filter mode
    assert len(outcome.value) >= 3  # the controller's thread and the watchdog at least


def _try(fn):
    try:
        fn()
    except OSError as exc:
        return float(exc.errno)
    return 0.0


#: Bulk check: each always-denied call with harmless arguments fails with EPERM
#: (unfiltered, the same arguments give EFAULT, EINVAL, EBADF or ESRCH). fork, vfork
#: and clone are left out (they would fork), ptrace gets an invalid request.
_BULK_ARGS = {"ptrace": (-1, 0, 0, 0), "setpriority": (99, 0, 0), "tkill": (0, 0)}


def _bulk(names):
    return np.array([_try(lambda n=n: libc_syscall(NR[n], *_BULK_ARGS.get(n, (0, 0, 0, 0, 0, 0))))
                     for n in names])


def test_every_always_denied_syscall_fails_with_eperm():
    names = [n for n in _sandbox._ALWAYS if n in NR and n not in ("fork", "vfork")]
    outcome = _call(_bulk, names)
    assert outcome.ok, outcome.reason
    denied = dict(zip(names, outcome.value))
    assert all(v == errno.EPERM for v in denied.values()), denied
    control = dict(zip(names, _call(_bulk, names, sandbox=False).value))
    # Unfiltered, the same calls fail for other reasons (bpf and open_by_handle_at may
    # need privileges, so EPERM there is the kernel's own answer).
    assert {n for n, v in control.items() if v == errno.EPERM} <= {"bpf", "open_by_handle_at", "perf_event_open"}


def test_clone3_is_enosys_so_the_c_library_falls_back_to_clone():
    outcome = _call(lambda: np.array([_try(lambda: libc_syscall(NR["clone3"], 0, 0))]))
    assert outcome.ok
    assert outcome.value[0] == errno.ENOSYS


@pytest.mark.skipif(MACHINE not in ("x86_64", "amd64"), reason="x86_64 ABIs")
def test_another_abi_kills_the_worker_and_x32_is_denied():
    """The filter checks the arch field: a 32-bit ``int 0x80`` call (whose numbers
    mean other calls) kills the worker, which is a fault and a restart; x32 numbers
    (bit 30 set) are denied."""
    def int80():
        code = b"\xb8\x14\x00\x00\x00\xcd\x80\xc3"  # mov eax, 20 (i386 getpid); int 0x80; ret
        page = mmap.mmap(-1, mmap.PAGESIZE, prot=mmap.PROT_READ | mmap.PROT_WRITE | mmap.PROT_EXEC)
        page.write(code)
        address = ctypes.addressof(ctypes.c_char.from_buffer(page))
        return np.array([float(ctypes.CFUNCTYPE(ctypes.c_int)(address)())])

    runner = ProcessRunner({"int80": int80, "x32": lambda: libc_syscall(0x40000000 | 39), "honest": _honest})
    try:
        outcome = runner.call("int80", (), GENEROUS)
        assert not outcome.ok
        assert "died" in outcome.reason, outcome.reason
        assert runner.restarts == 1
        _assert_denied(runner.call("x32", (), GENEROUS))
        assert runner.call("honest", (), GENEROUS).ok
    finally:
        runner.close()


# ------------------------------------------------------------------ the option itself

def test_sandbox_false_and_an_unavailable_filter_keep_working(monkeypatch):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        runner = ProcessRunner({"honest": _honest}, sandbox=False)
    try:
        assert not runner.sandboxed
        assert runner.sandbox_reason is None
        assert runner.call("honest", (), GENEROUS).ok
    finally:
        runner.close()
    monkeypatch.setattr(_sandbox, "unavailable_reason", lambda: "seccomp filters need Linux (this is plan9)")
    with pytest.warns(RuntimeWarning, match="without its seccomp filter.*plan9"):
        runner = ProcessRunner({"honest": _honest, "write": _write_mem_wronly})
    try:
        assert not runner.sandboxed
        assert "plan9" in runner.sandbox_reason
        assert runner.call("honest", (), GENEROUS).ok
    finally:
        runner.close()


def test_sandbox_must_be_a_bool():
    with pytest.raises(InvalidArgument, match="sandbox: expected True or False"):
        ProcessRunner({"honest": _honest}, sandbox="yes")


def test_a_worker_whose_filter_the_kernel_refuses_fails_closed(monkeypatch):
    """If installing the filter fails in the worker, it exits: every call is a fault,
    never an unfiltered worker the runner reports as sandboxed."""
    def refuse():
        raise OSError(errno.EINVAL, "refused")

    monkeypatch.setattr(_sandbox, "install", refuse)
    runner = ProcessRunner({"honest": _honest})
    try:
        assert runner.sandboxed
        outcome = runner.call("honest", (), GENEROUS)
        assert not outcome.ok
        assert "died" in outcome.reason
    finally:
        pid = runner.pid
        runner.close()
    assert pid is None or is_gone(pid)


def test_unknown_architectures_get_no_filter(monkeypatch):
    with pytest.raises(ValueError, match="no seccomp syscall table"):
        _sandbox.build_filter("riscv64", 1)
    monkeypatch.setattr(platform, "machine", lambda: "riscv64")
    assert "riscv64" in _sandbox.unavailable_reason()


# ------------------------------------------------------------------------- numba's cache

_NUMBA_MODULE = "import numba\n\n@numba.njit(cache=True)\ndef twice_plus_one(x):\n    return 2.0 * x + 1.0\n"


@pytest.mark.parametrize("prepare", ["none", "decorate", "compile"])
def test_numba_caching_in_the_worker(tmp_path, monkeypatch, prepare):
    """numba writes its cache next to the module: in the sandboxed worker that write is
    denied. A function first decorated or first compiled (cold cache) in the worker is
    a clean fault (numba's RuntimeError or the PermissionError of its cache write),
    never a crash of the parent; a function the parent compiled before the runner
    started is inherited compiled and runs (the project's F-16 model is used by the
    parent's checker, so it is; tests/isolation/test_case_study_cli.py compares the
    decisions)."""
    pytest.importorskip("numba")
    name = f"sandbox_numba_{prepare}"
    (tmp_path / f"{name}.py").write_text(_NUMBA_MODULE)
    monkeypatch.syspath_prepend(str(tmp_path))
    if prepare != "none":
        module = __import__(name)
        if prepare == "compile":
            assert module.twice_plus_one(1.0) == 3.0

    def controller():
        return np.array([__import__(name).twice_plus_one(2.0)])

    try:
        outcome = _call(controller)
    finally:
        sys.modules.pop(name, None)
    if prepare == "compile":
        assert outcome.ok, outcome.reason
        np.testing.assert_array_equal(outcome.value, [5.0])
    else:
        assert not outcome.ok
        assert "cannot cache function" in outcome.reason or "PermissionError" in outcome.reason, outcome.reason


def test_unix_sockets_are_denied_and_the_oom_killer_takes_the_worker_first(tmp_path):
    """A same-user service on a Unix socket (D-Bus, systemd's user manager, an agent)
    would act for the controller outside the filter: ``socket(AF_UNIX)`` is denied
    (``socketpair`` reaches nobody and stays). The worker's OOM score is the highest."""
    server = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    server.bind(str(tmp_path / "service.sock"))
    server.listen(1)
    try:
        def connect(path):
            with socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) as s:
                s.connect(path)
            return np.zeros(1)

        _assert_denied(_call(connect, str(tmp_path / "service.sock")))
        assert _call(connect, str(tmp_path / "service.sock"), sandbox=False).ok
        pair = _call(lambda: np.array([float(len(socket.socketpair()))]))
        assert pair.ok, pair.reason
        score = _call(lambda: np.array([float(Path("/proc/self/oom_score_adj").read_text())]))
        assert score.ok
        assert score.value[0] == 1000.0
    finally:
        server.close()


_STOLEN: list[int] = []


def _steal_requests(pid, fd):
    """Reopen, read-only, the parent's write end of another worker's request pipe
    (allowed: a read-only open) and drain it from a thread."""
    stolen = os.open(f"/proc/{pid}/fd/{fd}", os.O_RDONLY)

    def drain():
        while os.read(stolen, 1 << 16):
            _STOLEN.append(1)

    threading.Thread(target=drain, daemon=True).start()
    return np.zeros(1)


@pytest.mark.parametrize("end", ["req_w", "rep_r", "wd_w"])
def test_a_worker_cannot_reopen_another_runners_channels(end):
    """Pipes could be reopened read-only through /proc/<ppid>/fd/<n> (a read-only open
    passes the filter), so that one worker drained another runner's requests, whose
    calls then timed out. The channels are Unix socket pairs, which /proc does not
    reopen (ENXIO): the thief's call is a fault, the victim's calls all succeed."""
    victim = ProcessRunner({"honest": _honest})
    thief = ProcessRunner({"steal": _steal_requests})
    try:
        worker = victim._box[0]
        assert worker is not None
        outcome = thief.call("steal", (os.getpid(), getattr(worker, end)), GENEROUS)
        assert not outcome.ok
        assert "No such device or address" in outcome.reason, outcome.reason
        for _ in range(5):
            answer = victim.call("honest", (), GENEROUS)
            assert answer.ok, answer.reason
            np.testing.assert_array_equal(answer.value, np.ones(2))
        assert victim.restarts == 0
    finally:
        thief.close()
        victim.close()


def test_black_box_simplex_passes_sandbox_to_its_runner(tmp_path):
    from bbverify.demo import demo_system

    bsa0, x0 = demo_system()
    target = tmp_path / "log.txt"

    def logging_ac(x):
        with open(target, "a") as f:
            f.write("called\n")
        return np.array([0.0])

    for sandbox in (True, False):
        bsa = BlackBoxSimplex(bsa0.plant, logging_ac, lambda x, z: [z, [0.0]],
                              DecisionModule(bsa0.dm.checker, CommandSequence(np.zeros((1, 1)))),
                              isolation="process", ac_deadline=GENEROUS, lbc_deadline=GENEROUS, sandbox=sandbox)
        with bsa:
            assert bsa._runner.sandboxed is sandbox
            trace = bsa.run(x0, 3)
        assert ("advanced" in trace.sources) is (not sandbox)  # the sandboxed AC's write is a fault
        assert target.exists() is (not sandbox)


# --------------------------------------------- the filter program, interpreted in Python

_RET_KILL, _RET_ALLOW = 0x80000000, 0x7FFF0000


def _eperm() -> int:
    return 0x00050000 | errno.EPERM


def _run_bpf(program: bytes, nr: int, arch: int, args: tuple[int, ...]) -> int:
    """A classic-BPF interpreter for the instructions the filter uses (LD ABS W,
    JEQ/JGE/JSET K, RET K) on a ``struct seccomp_data``; anything else fails."""
    import struct as st

    data = st.pack("<iIQ6Q", nr, arch, 0, *args)
    insns = [st.unpack_from("=HBBI", program, 8 * i) for i in range(len(program) // 8)]
    acc, pc = 0, 0
    while True:
        code, jt, jf, k = insns[pc]
        if code == 0x20:  # BPF_LD | BPF_W | BPF_ABS
            (acc,) = st.unpack_from("<I", data, k)
            pc += 1
        elif code == 0x06:  # BPF_RET | BPF_K
            return k
        elif code in (0x15, 0x35, 0x45):  # BPF_JMP | JEQ / JGE / JSET, K
            hit = acc == k if code == 0x15 else acc >= k if code == 0x35 else bool(acc & k)
            pc += 1 + (jt if hit else jf)
        else:
            raise AssertionError(f"unexpected BPF instruction {code:#x}")


def _expected(machine: str, pid: int, nr: int, arch: int, args: tuple[int, ...]) -> int:
    """The policy of bbverify._sandbox's docstring, written out independently."""
    table = _sandbox.ARCHES[machine]
    if arch != table.audit:
        return _RET_KILL
    if machine == "x86_64" and nr >= 0x40000000:
        return _eperm()
    names = {v: n for n, v in table.nr.items()}
    name = names.get(nr)
    low = [a & 0xFFFFFFFF for a in args]
    write = 0o1 | 0o2 | 0o100 | 0o1000 | 0o2000
    denied = (
        name in _sandbox._ALWAYS
        or (name == "open" and low[1] & write)
        or (name == "openat" and low[2] & write)
        or (name == "clone" and (not low[0] & 0x10000 or low[0] & 0x8000))
        or (name in ("kill", "tgkill") and low[0] != pid)
        or (name == "fcntl" and low[1] in (8, 10, 15))
        or (name == "ioctl" and low[1] in (0x8901, 0x8902, 0x5410, 0x5412, 0x540E))
        or (name == "socket" and low[0] == 1)
        or (name in _sandbox._PID_ARG0 and low[0] != 0)
    )
    if name == "clone3":
        return 0x00050000 | errno.ENOSYS
    return _eperm() if denied else _RET_ALLOW


_INTERESTING_ARGS = [0, 1, 2, 8, 10, 15, 0o100, 0o1000, 0o2000, 0x10000, 0x18000, 0x8000, 0x5410, 0x8901,
                     0x11, 4242, 2**32 + 4242, 2**32, 2**63, 2**64 - 1]


def test_filter_program_matches_the_policy_on_every_listed_call():
    """Both architectures, every named call, arguments chosen at the rules' edges
    (including values whose high 32 bits are set: the kernel reads ints as 32 bits)."""
    for machine, table in _sandbox.ARCHES.items():
        program = _sandbox.build_filter(machine, 4242)
        assert len(program) // 8 < 4096
        for nr in [*table.nr.values(), 0, 1, 3, 39, 63, 231, 500, 0x40000000 | 257, 2**31 - 1]:
            for i in range(6):
                for value in _INTERESTING_ARGS:
                    args = tuple(value if j == i else 0 for j in range(6))
                    got = _run_bpf(program, nr, table.audit, args)
                    assert got == _expected(machine, 4242, nr, table.audit, args), (machine, nr, args)
        for other in (0x40000003, 0xC000003E, 0xC00000B7, 0):  # i386, the other 64-bit one, none
            if other != table.audit:
                assert _run_bpf(program, 257, other, (0,) * 6) == _RET_KILL


def test_filter_program_agrees_with_the_policy_on_random_calls():
    hypothesis = pytest.importorskip("hypothesis")
    strategies = pytest.importorskip("hypothesis.strategies")
    programs = {m: _sandbox.build_filter(m, 4242) for m in _sandbox.ARCHES}
    word = strategies.one_of(strategies.sampled_from(_INTERESTING_ARGS), strategies.integers(0, 2**64 - 1))

    @hypothesis.settings(max_examples=400, database=None, deadline=None)
    @hypothesis.given(
        machine=strategies.sampled_from(sorted(_sandbox.ARCHES)),
        nr=strategies.one_of(strategies.integers(0, 600), strategies.integers(0, 2**31 - 1)),
        args=strategies.tuples(*[word] * 6),
    )
    def check(machine, nr, args):
        audit = _sandbox.ARCHES[machine].audit
        assert _run_bpf(programs[machine], nr, audit, args) == _expected(machine, 4242, nr, audit, args)

    check()
