"""A seccomp-BPF filter for the controller worker process (Linux x86_64 / aarch64).

The worker of :class:`bbverify.isolation.ProcessRunner` runs untrusted controllers as
the *same user* as the decision module, so without a filter it could, through the
operating system, write the parent's memory (``/proc/<ppid>/mem``, ``ptrace``,
``process_vm_writev``), stop or kill it (``kill``, ``tgkill``, ``pidfd_send_signal``,
``SIGIO`` to an owner set by ``fcntl(F_SETOWN)``, ``SIGTRAP`` from a ``perf_event_open``
breakpoint, ``SIGXCPU`` after ``prlimit64`` on the parent), starve it
(``sched_setscheduler(ppid, SCHED_IDLE)``), or rewrite files the parent reads later
(sources it imports lazily, traces, certificates). :func:`install` sets
``PR_SET_NO_NEW_PRIVS`` and a filter that makes those system calls fail with
``EPERM`` (an ``OSError`` in the controller: a fault, never a crash of the parent):

* always denied: ``ptrace``, ``process_vm_readv``/``writev``, ``tkill``,
  ``rt_sigqueueinfo``, ``rt_tgsigqueueinfo``, ``pidfd_open``, ``pidfd_send_signal``,
  ``pidfd_getfd``, ``process_madvise``, ``io_uring_setup``, ``perf_event_open``,
  ``bpf``, ``openat2`` (its flags are in a struct the filter cannot read), ``creat``,
  ``open_by_handle_at``, ``fork``, ``vfork``, every file-modifying call (``rename*``,
  ``unlink*``, ``link*``, ``symlink*``, ``mkdir*``, ``rmdir``, ``mknod*``,
  ``truncate``, ``ftruncate``, ``chmod*``, ``chown*``, ``utime*``, ``*setxattr``,
  ``*removexattr``), ``setpriority`` and ``ioprio_set`` (they reach other processes
  of the user with ``who = 0``), ``add_key``, ``request_key`` and ``keyctl`` (the
  user's keyrings are shared with the parent); ``clone3`` fails with ``ENOSYS`` (its flags are in a
  struct; the C library then falls back to ``clone``);
* denied by argument: ``open``/``openat`` whose flags ask for writing (``O_WRONLY``,
  ``O_RDWR``, ``O_CREAT``, ``O_TRUNC``, ``O_APPEND``; ``O_TMPFILE`` needs one of the
  first two); ``kill``/``tgkill`` aimed at any process but the worker itself (so a
  controller may still kill itself, and ``abort()`` works); ``clone`` without
  ``CLONE_THREAD`` (threads yes, new processes no: a grandchild would escape the
  parent-death signal) or with ``CLONE_PARENT``; ``fcntl`` ``F_SETOWN``,
  ``F_SETOWN_EX``, ``F_SETSIG`` and ``ioctl`` ``FIOSETOWN``, ``SIOCSPGRP``,
  ``TIOCSPGRP``, ``TIOCSTI``, ``TIOCSCTTY`` (signal-on-I/O and terminal job control);
  ``prlimit64``, ``sched_setparam``, ``sched_setscheduler``, ``sched_setaffinity``,
  ``sched_setattr`` aimed at another process (pid not 0); ``socket(AF_UNIX, ...)``
  (a same-user service on a Unix socket, the user's D-Bus session and its systemd
  manager, an ssh or gpg agent, would act for the controller outside the filter;
  ``socketpair`` stays allowed: it reaches nobody);
* a call from another ABI (``int 0x80`` on x86_64: a different ``arch`` field) kills
  the worker (``SECCOMP_RET_KILL_PROCESS``); x32 calls (``nr | 0x40000000``) are
  denied.

Reads stay allowed: controllers import modules and read data lazily. What the filter
does not stop is in :mod:`bbverify.isolation`'s docstring.

Syscall numbers are those of the kernel's tables: x86_64 from
``arch/x86/entry/syscalls/syscall_64.tbl``, aarch64 (which uses the generic table)
from ``include/uapi/asm-generic/unistd.h``; the BPF and seccomp constants from
``include/uapi/linux/filter.h``, ``bpf_common.h``, ``seccomp.h`` and
``audit.h`` (``AUDIT_ARCH_*``); open flags and ``F_*`` from
``include/uapi/asm-generic/fcntl.h`` (the same on both architectures), ioctl numbers
from ``include/uapi/asm-generic/ioctls.h`` and ``include/uapi/linux/sockios.h``.
"""

from __future__ import annotations

import ctypes
import errno
import os
import platform
import struct
import sys

__all__ = ["ARCHES", "build_filter", "install", "unavailable_reason"]

# BPF instruction classes and fields (include/uapi/linux/bpf_common.h).
_BPF_LD = 0x00
_BPF_JMP = 0x05
_BPF_RET = 0x06
_BPF_W = 0x00
_BPF_ABS = 0x20
_BPF_K = 0x00
_BPF_JEQ = 0x10
_BPF_JGE = 0x30
_BPF_JSET = 0x40

# Filter return values (include/uapi/linux/seccomp.h).
_RET_KILL_PROCESS = 0x80000000
_RET_ERRNO = 0x00050000
_RET_ALLOW = 0x7FFF0000
_PR_SET_SECCOMP = 22
_PR_GET_SECCOMP = 21
_PR_SET_NO_NEW_PRIVS = 38
_SECCOMP_MODE_FILTER = 2

# struct seccomp_data: int nr; __u32 arch; __u64 instruction_pointer; __u64 args[6].
_OFF_NR = 0
_OFF_ARCH = 4


def _off_arg(i: int) -> int:
    """Offset of the low 32 bits of argument ``i`` (both architectures are little-endian)."""
    return 16 + 8 * i


#: ``__X32_SYSCALL_BIT``: x32-ABI calls arrive with AUDIT_ARCH_X86_64 and this bit set.
_X32_BIT = 0x40000000

# Open flags (asm-generic/fcntl.h; x86_64 and arm64 share them).
_O_WRONLY = 0o1
_O_RDWR = 0o2
_O_CREAT = 0o100
_O_TRUNC = 0o1000
_O_APPEND = 0o2000
#: The open flags that ask for writing.
OPEN_WRITE_FLAGS = _O_WRONLY | _O_RDWR | _O_CREAT | _O_TRUNC | _O_APPEND

_F_SETOWN = 8
_F_SETSIG = 10
_F_SETOWN_EX = 15
_FIOSETOWN = 0x8901
_SIOCSPGRP = 0x8902
_TIOCSCTTY = 0x540E
_TIOCSPGRP = 0x5410
_TIOCSTI = 0x5412
#: include/linux/socket.h
_AF_UNIX = 1
_CLONE_PARENT = 0x00008000
_CLONE_THREAD = 0x00010000

#: System calls denied whatever their arguments.
_ALWAYS = (
    "ptrace", "process_vm_readv", "process_vm_writev", "tkill", "rt_sigqueueinfo",
    "rt_tgsigqueueinfo", "pidfd_open", "pidfd_send_signal", "pidfd_getfd", "process_madvise",
    "io_uring_setup", "perf_event_open", "bpf", "openat2", "creat", "open_by_handle_at",
    "fork", "vfork", "rename", "renameat", "renameat2", "unlink", "unlinkat", "link", "linkat",
    "symlink", "symlinkat", "mkdir", "mkdirat", "rmdir", "mknod", "mknodat", "truncate",
    "ftruncate", "chmod", "fchmod", "fchmodat", "fchmodat2", "chown", "fchown", "lchown",
    "fchownat", "utime", "utimes", "futimesat", "utimensat", "setxattr", "lsetxattr",
    "fsetxattr", "removexattr", "lremovexattr", "fremovexattr", "setpriority", "ioprio_set",
    "add_key", "request_key", "keyctl",
)
#: System calls denied when the given argument is not 0 (another process's pid).
_PID_ARG0 = ("prlimit64", "sched_setparam", "sched_setscheduler", "sched_setaffinity", "sched_setattr")


class _Arch:
    __slots__ = ("audit", "machines", "nr")

    def __init__(self, audit: int, machines: tuple[str, ...], nr: dict[str, int]) -> None:
        self.audit = audit
        self.machines = machines
        self.nr = nr


# arch/x86/entry/syscalls/syscall_64.tbl (common/64 entries).
_X86_64 = {
    "open": 2, "ioctl": 16, "socket": 41, "clone": 56, "fork": 57, "vfork": 58, "kill": 62, "fcntl": 72,
    "truncate": 76, "ftruncate": 77, "rename": 82, "mkdir": 83, "rmdir": 84, "creat": 85,
    "link": 86, "unlink": 87, "symlink": 88, "chmod": 90, "fchmod": 91, "chown": 92,
    "fchown": 93, "lchown": 94, "ptrace": 101, "rt_sigqueueinfo": 129, "utime": 132,
    "mknod": 133, "setpriority": 141, "sched_setparam": 142, "sched_setscheduler": 144,
    "setxattr": 188, "lsetxattr": 189, "fsetxattr": 190, "removexattr": 197,
    "lremovexattr": 198, "fremovexattr": 199, "tkill": 200, "sched_setaffinity": 203,
    "tgkill": 234, "utimes": 235, "add_key": 248, "request_key": 249, "keyctl": 250, "ioprio_set": 251, "openat": 257, "mkdirat": 258,
    "mknodat": 259, "fchownat": 260, "futimesat": 261, "unlinkat": 263, "renameat": 264,
    "linkat": 265, "symlinkat": 266, "fchmodat": 268, "utimensat": 280,
    "rt_tgsigqueueinfo": 297, "perf_event_open": 298, "prlimit64": 302,
    "open_by_handle_at": 304, "process_vm_readv": 310, "process_vm_writev": 311,
    "sched_setattr": 314, "renameat2": 316, "bpf": 321, "pidfd_send_signal": 424,
    "io_uring_setup": 425, "pidfd_open": 434, "clone3": 435, "openat2": 437,
    "pidfd_getfd": 438, "process_madvise": 440, "fchmodat2": 452,
}
# include/uapi/asm-generic/unistd.h (arm64 has no open, creat, fork, rename, ... of
# the legacy calls; renameat is in, arm64 sets __ARCH_WANT_RENAMEAT).
_AARCH64 = {
    "ioctl": 29, "ioprio_set": 30, "mknodat": 33, "mkdirat": 34, "unlinkat": 35,
    "symlinkat": 36, "linkat": 37, "renameat": 38, "truncate": 45, "ftruncate": 46,
    "fchmod": 52, "fchmodat": 53, "fchownat": 54, "fchown": 55, "openat": 56,
    "setxattr": 5, "lsetxattr": 6, "fsetxattr": 7, "removexattr": 14, "lremovexattr": 15,
    "fremovexattr": 16, "fcntl": 25, "utimensat": 88, "ptrace": 117, "sched_setparam": 118,
    "sched_setscheduler": 119, "sched_setaffinity": 122, "kill": 129, "tkill": 130,
    "tgkill": 131, "rt_sigqueueinfo": 138, "setpriority": 140, "socket": 198, "add_key": 217, "request_key": 218,
    "keyctl": 219, "clone": 220,
    "rt_tgsigqueueinfo": 240, "perf_event_open": 241, "prlimit64": 261,
    "open_by_handle_at": 265, "process_vm_readv": 270, "process_vm_writev": 271,
    "sched_setattr": 274, "renameat2": 276, "bpf": 280, "pidfd_send_signal": 424,
    "io_uring_setup": 425, "pidfd_open": 434, "clone3": 435, "openat2": 437,
    "pidfd_getfd": 438, "process_madvise": 440, "fchmodat2": 452,
}

#: ``platform.machine()`` names -> (AUDIT_ARCH value, syscall table). AUDIT_ARCH_X86_64
#: is EM_X86_64 (62) | 64BIT | LE, AUDIT_ARCH_AARCH64 is EM_AARCH64 (183) | 64BIT | LE.
ARCHES: dict[str, _Arch] = {
    "x86_64": _Arch(0xC000003E, ("x86_64", "amd64"), _X86_64),
    "aarch64": _Arch(0xC00000B7, ("aarch64", "arm64"), _AARCH64),
}


def _arch_of(machine: str) -> _Arch | None:
    for arch in ARCHES.values():
        if machine.lower() in arch.machines:
            return arch
    return None


def _stmt(code: int, k: int) -> bytes:
    return struct.pack("=HBBI", code, 0, 0, k & 0xFFFFFFFF)


def _jump(code: int, k: int, jt: int, jf: int) -> bytes:
    return struct.pack("=HBBI", code, jt, jf, k & 0xFFFFFFFF)


def _load(offset: int) -> bytes:
    return _stmt(_BPF_LD | _BPF_W | _BPF_ABS, offset)


def _ret(value: int) -> bytes:
    return _stmt(_BPF_RET | _BPF_K, value)


def _deny(err: int = errno.EPERM) -> bytes:
    return _ret(_RET_ERRNO | err)


def _jeq(k: int, jt: int, jf: int) -> bytes:
    return _jump(_BPF_JMP | _BPF_JEQ | _BPF_K, k, jt, jf)


def _rule_always(nr: int, err: int = errno.EPERM) -> list[bytes]:
    return [_jeq(nr, 0, 1), _deny(err)]


def _rule_bits(nr: int, arg: int, mask: int) -> list[bytes]:
    """Deny ``nr`` when argument ``arg`` has any bit of ``mask`` set."""
    test = _jump(_BPF_JMP | _BPF_JSET | _BPF_K, mask, 0, 1)
    return [_jeq(nr, 0, 4), _load(_off_arg(arg)), test, _deny(), _ret(_RET_ALLOW)]


def _rule_clone(nr: int) -> list[bytes]:
    """Deny ``clone`` (flags in argument 0) without ``CLONE_THREAD`` or with ``CLONE_PARENT``."""
    return [
        _jeq(nr, 0, 5),
        _load(_off_arg(0)),
        _jump(_BPF_JMP | _BPF_JSET | _BPF_K, _CLONE_THREAD, 0, 2),  # no CLONE_THREAD: deny
        _jump(_BPF_JMP | _BPF_JSET | _BPF_K, _CLONE_PARENT, 1, 0),  # CLONE_PARENT: deny
        _ret(_RET_ALLOW),
        _deny(),
    ]


def _rule_values(nr: int, arg: int, values: tuple[int, ...]) -> list[bytes]:
    """Deny ``nr`` when argument ``arg`` equals one of ``values``."""
    n = len(values)
    body = [_load(_off_arg(arg))]
    # value i jumps over the remaining n - 1 - i tests and the ALLOW to the DENY.
    body += [_jeq(v, n - i, 0) for i, v in enumerate(values)]
    body += [_ret(_RET_ALLOW), _deny()]
    return [_jeq(nr, 0, len(body)), *body]


def _rule_not(nr: int, arg: int, allowed: int) -> list[bytes]:
    """Deny ``nr`` unless argument ``arg`` equals ``allowed``."""
    return [_jeq(nr, 0, 4), _load(_off_arg(arg)), _jeq(allowed, 1, 0), _deny(), _ret(_RET_ALLOW)]


def build_filter(machine: str, own_pid: int) -> bytes:
    """The filter program (``struct sock_filter`` array) for ``machine``, for a worker
    whose process id is ``own_pid``; :class:`ValueError` for an unknown architecture.
    """
    arch = _arch_of(machine)
    if arch is None:
        raise ValueError(f"no seccomp syscall table for architecture {machine!r}")
    nr = arch.nr
    prog = [
        _load(_OFF_ARCH),
        _jeq(arch.audit, 1, 0),
        _ret(_RET_KILL_PROCESS),  # another ABI (i386 int 0x80, ...): its numbers differ
        _load(_OFF_NR),
    ]
    if arch is ARCHES["x86_64"]:
        prog += [_jump(_BPF_JMP | _BPF_JGE | _BPF_K, _X32_BIT, 0, 1), _deny()]
    for name in _ALWAYS:
        if name in nr:
            prog += _rule_always(nr[name])
    prog += _rule_always(nr["clone3"], errno.ENOSYS)
    if "open" in nr:
        prog += _rule_bits(nr["open"], 1, OPEN_WRITE_FLAGS)
    prog += _rule_bits(nr["openat"], 2, OPEN_WRITE_FLAGS)
    prog += _rule_clone(nr["clone"])
    prog += _rule_not(nr["kill"], 0, own_pid)
    prog += _rule_not(nr["tgkill"], 0, own_pid)
    prog += _rule_values(nr["fcntl"], 1, (_F_SETOWN, _F_SETOWN_EX, _F_SETSIG))
    prog += _rule_values(nr["ioctl"], 1, (_FIOSETOWN, _SIOCSPGRP, _TIOCSPGRP, _TIOCSTI, _TIOCSCTTY))
    prog += _rule_values(nr["socket"], 0, (_AF_UNIX,))
    for name in _PID_ARG0:
        prog += _rule_not(nr[name], 0, 0)
    prog.append(_ret(_RET_ALLOW))
    return b"".join(prog)


def unavailable_reason() -> str | None:
    """Why the filter cannot be installed here (None: it can)."""
    if not sys.platform.startswith("linux"):
        return f"seccomp filters need Linux (this is {sys.platform})"
    if _arch_of(platform.machine()) is None:
        return f"no seccomp syscall table for architecture {platform.machine()!r}"
    if struct.calcsize("P") != 8:
        return "seccomp filter: a 64-bit Python is needed"
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        prctl = libc.prctl
    except (OSError, AttributeError):
        return "seccomp filter: no prctl in the C library"
    prctl.restype = ctypes.c_int
    if prctl(ctypes.c_int(_PR_GET_SECCOMP), ctypes.c_ulong(0), ctypes.c_ulong(0),
             ctypes.c_ulong(0), ctypes.c_ulong(0)) < 0:
        return f"seccomp unavailable: prctl(PR_GET_SECCOMP): {os.strerror(ctypes.get_errno())}"
    return None


class _SockFprog(ctypes.Structure):
    _fields_ = [("len", ctypes.c_ushort), ("filter", ctypes.c_void_p)]


def install() -> None:
    """Set ``PR_SET_NO_NEW_PRIVS`` and the filter on the calling thread (threads it
    starts later inherit it; so do children, which the filter lets it create only as
    threads). Call it before the process starts any other thread. :class:`OSError`
    when the kernel refuses.
    """
    program = build_filter(platform.machine(), os.getpid())
    count = len(program) // 8
    if count > 4096:  # BPF_MAXINSNS
        raise OSError(errno.E2BIG, f"seccomp filter of {count} instructions")
    buffer = ctypes.create_string_buffer(program, len(program))
    fprog = _SockFprog(count, ctypes.cast(buffer, ctypes.c_void_p).value)
    libc = ctypes.CDLL(None, use_errno=True)
    prctl = libc.prctl
    prctl.restype = ctypes.c_int
    zero = ctypes.c_ulong(0)
    if prctl(ctypes.c_int(_PR_SET_NO_NEW_PRIVS), ctypes.c_ulong(1), zero, zero, zero) != 0:
        err = ctypes.get_errno()
        raise OSError(err, f"prctl(PR_SET_NO_NEW_PRIVS): {os.strerror(err)}")
    if prctl(ctypes.c_int(_PR_SET_SECCOMP), ctypes.c_ulong(_SECCOMP_MODE_FILTER),
             ctypes.c_void_p(ctypes.addressof(fprog)), zero, zero) != 0:
        err = ctypes.get_errno()
        raise OSError(err, f"prctl(PR_SET_SECCOMP): {os.strerror(err)}")
