"""The seccomp filter bubblewrap loads for POV-Ray: system calls no renderer makes, refused.

Bubblewrap's ``--seccomp FD`` takes a compiled classic-BPF program (what libseccomp's
``seccomp_export_bpf`` writes); :func:`filter_program` writes one here, in a few dozen
instructions, so no library is needed on the host or in the image. The sandbox already runs
as an unprivileged uid with no capability in its own user namespace (``shadowgt.sandbox``),
so most of these calls would fail anyway; the filter is the wall behind that one, for the
kernel's own attack surface: mounting (the new mount API too), ``mknod``, ``ptrace`` and
``process_vm_*``, kernel modules and ``kexec``, ``bpf``, ``perf_event_open``,
``userfaultfd``, ``io_uring``, the key store, namespaces (``unshare``, ``setns``, ``clone``
with a ``CLONE_NEW*`` flag), clocks, host names, swap, ``reboot``, ``acct``, ``syslog``.
Each answers ``EPERM`` (``clone3`` answers ``ENOSYS``, so the C library falls back to
``clone``, whose flags the filter can read). A call made under another ABI than the host's
(32-bit ``int 0x80`` on x86-64, x32) kills the process: the numbers would mean other calls.

Known ABIs: x86-64 and AArch64. On any other machine :func:`filter_program` returns None and
the sandbox runs without a filter (still unprivileged, capability-free and namespaced).
"""

from __future__ import annotations

import errno
import os
import platform
import struct

# Classic BPF (linux/filter.h, linux/bpf_common.h) and seccomp (linux/seccomp.h, linux/audit.h).
_LD_W_ABS = 0x20
_JEQ_K, _JGE_K, _JSET_K = 0x15, 0x35, 0x45
_RET_K = 0x06
_RET_KILL_PROCESS = 0x80000000
_RET_ERRNO = 0x00050000
_RET_ALLOW = 0x7FFF0000
_NR_OFFSET, _ARCH_OFFSET, _ARG0_LOW_OFFSET = 0, 4, 16  # struct seccomp_data, little-endian
_X32_SYSCALL_BIT = 0x40000000
CLONE_NEW_FLAGS = 0x7E020000
"""CLONE_NEWNS | NEWCGROUP | NEWUTS | NEWIPC | NEWUSER | NEWPID | NEWNET."""

DENIED = {
    # name: (x86-64, AArch64) numbers, from asm/unistd_64.h and asm-generic/unistd.h; None: no such call
    "mount": (165, 40), "umount2": (166, 39), "pivot_root": (155, 41), "chroot": (161, 51),
    "fsopen": (430, 430), "fsconfig": (431, 431), "fsmount": (432, 432), "fspick": (433, 433),
    "move_mount": (429, 429), "open_tree": (428, 428), "mount_setattr": (442, 442),
    "mknod": (133, None), "mknodat": (259, 33),
    "ptrace": (101, 117), "process_vm_readv": (310, 270), "process_vm_writev": (311, 271), "pidfd_getfd": (438, 438),
    "kexec_load": (246, 104), "kexec_file_load": (320, 294),
    "init_module": (175, 105), "finit_module": (313, 273), "delete_module": (176, 106),
    "bpf": (321, 280), "perf_event_open": (298, 241), "userfaultfd": (323, 282),
    "io_uring_setup": (425, 425), "io_uring_enter": (426, 426), "io_uring_register": (427, 427),
    "keyctl": (250, 219), "add_key": (248, 217), "request_key": (249, 218),
    "unshare": (272, 97), "setns": (308, 268),
    "open_by_handle_at": (304, 265), "name_to_handle_at": (303, 264),
    "settimeofday": (164, 170), "clock_settime": (227, 112), "clock_adjtime": (305, 266), "adjtimex": (159, 171),
    "sethostname": (170, 161), "setdomainname": (171, 162),
    "swapon": (167, 224), "swapoff": (168, 225), "reboot": (169, 142), "acct": (163, 89),
    "quotactl": (179, 60), "quotactl_fd": (443, 443), "syslog": (103, 116), "vhangup": (153, 58),
    "iopl": (172, None), "ioperm": (173, None), "uselib": (134, None), "lookup_dcookie": (212, 18),
}
CLONE = (56, 220)
CLONE3 = (435, 435)
ARCHES = {"x86_64": (0, 0xC000003E), "aarch64": (1, 0xC00000B7)}
"""Machine (``platform.machine()``) → (column in DENIED, AUDIT_ARCH_* value)."""


def _ins(code: int, k: int, jt: int = 0, jf: int = 0) -> bytes:
    return struct.pack("=HBBI", code, jt, jf, k)


def filter_program(machine: str | None = None) -> bytes | None:
    """The filter as bubblewrap's ``--seccomp`` reads it (``struct sock_filter`` each 8 bytes);
    None for a machine whose system-call numbers are not known here."""
    machine = machine or platform.machine()
    if machine not in ARCHES:
        return None
    column, audit_arch = ARCHES[machine]
    denied = sorted(nrs[column] for nrs in DENIED.values() if nrs[column] is not None)
    head = [_ins(_LD_W_ABS, _ARCH_OFFSET), _ins(_JEQ_K, audit_arch, jt=1), _ins(_RET_K, _RET_KILL_PROCESS),
            _ins(_LD_W_ABS, _NR_OFFSET)]
    # Jumps are counted from the next instruction; the tail is: allow, clone's flag test, EPERM, ENOSYS.
    checks = len(denied) + 2 + (1 if machine == "x86_64" else 0)
    body = []

    def to(target_from_tail: int) -> int:
        return checks - len(body) - 1 + target_from_tail

    if machine == "x86_64":
        body.append(_ins(_JGE_K, _X32_SYSCALL_BIT, jt=to(4)))  # the x32 ABI: refused outright
    for nr in denied:
        body.append(_ins(_JEQ_K, nr, jt=to(4)))
    body.append(_ins(_JEQ_K, CLONE3[column], jt=to(5)))
    body.append(_ins(_JEQ_K, CLONE[column], jt=to(1)))
    tail = [_ins(_RET_K, _RET_ALLOW),
            _ins(_LD_W_ABS, _ARG0_LOW_OFFSET), _ins(_JSET_K, CLONE_NEW_FLAGS, jt=1), _ins(_RET_K, _RET_ALLOW),
            _ins(_RET_K, _RET_ERRNO | errno.EPERM), _ins(_RET_K, _RET_ERRNO | errno.ENOSYS)]
    assert len(body) == checks
    return b"".join(head + body + tail)


def filter_fd(machine: str | None = None) -> int | None:
    """A file descriptor holding :func:`filter_program`, at offset 0, for ``bwrap --seccomp FD``
    (the caller passes it to the child, ``pass_fds``, and closes it); None without a filter."""
    program = filter_program(machine)
    if program is None:
        return None
    fd = os.memfd_create("shadowgt-seccomp", os.MFD_CLOEXEC)
    try:
        os.write(fd, program)
        os.lseek(fd, 0, os.SEEK_SET)
    except OSError:
        os.close(fd)
        raise
    return fd
