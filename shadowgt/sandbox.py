"""The POV-Ray sandbox: bubblewrap around every POV-Ray process, and which workers run without it.

POV-Ray 3.7 as Debian ships it does not apply ``povray.conf`` to the scene
language's ``#fopen``; the scene filter (``povtemplates.foreign_words``) keeps
request text out, and this is the second wall: with ``SHADOWGT_SANDBOX=bwrap``
(the default) each POV-Ray runs under bubblewrap with

* the system read-only, and only the parts POV-Ray needs (``/usr``, the
  merged-``/usr`` links, ``/etc/povray``, the loader's cache): not the rest of
  ``/etc`` (hostname, passwd, keys), not ``/home``, ``/root``, ``/tmp`` or the data directory;
* its own scratch folder the only writable place;
* no network (``--unshare-net``), its own PID, IPC and UTS namespaces, a new
  session (no terminal injection), and death with its parent (``--die-with-parent``);
* its own user namespace as an unprivileged uid and gid (:data:`SANDBOX_UID`, nobody) with
  every capability dropped (``--cap-drop ALL``: effective, permitted and bounding sets empty
  even when the worker runs as root), and no further user namespaces (``--disable-userns``);
  files it writes in its folder belong to the worker's own uid outside;
* a seccomp filter (:mod:`shadowgt.seccomp`) refusing the system calls no renderer makes
  (mounts, mknod, ptrace, modules, bpf, namespaces, ...), on x86-64 and AArch64.

As a non-root worker (the container image's), bubblewrap makes the user namespace without any
capability, as it did before these options; as root it used to keep every capability inside.

A worker runs :func:`check_sandbox` once at start and refuses to start when it
fails, unless ``SHADOWGT_SANDBOX=off``; each worker also records its mode in
Redis (:func:`register_worker`) so ``/healthz`` can say when some run unconfined.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import tempfile
import time
from contextlib import contextmanager
from pathlib import Path
from typing import Iterator

from shadowgt.errors import SandboxUnavailable
from shadowgt.seccomp import filter_fd
from shadowgt.settings import SANDBOX_CHECK_TIMEOUT_S

SANDBOX_MODES = ("bwrap", "off")
WORKER_SANDBOX_KEY = "shadowgt:workers:sandbox:{mode}"
"""Sorted set a mode: worker name → when its registration lapses (Unix seconds)."""
WORKER_REGISTRATION_S = 60
"""A worker's registration lasts this long; its heartbeat renews it."""
SANDBOX_UID = 65534
"""The uid and gid inside the sandbox (nobody): no capability, no file of the system's own."""


def _system_mounts() -> list[str]:
    """bubblewrap arguments for the read-only system POV-Ray needs (merged-/usr aware)."""
    args = ["--ro-bind", "/usr", "/usr"]
    for top in ("/bin", "/sbin", "/lib", "/lib32", "/lib64", "/libx32"):
        if os.path.islink(top):
            args += ["--symlink", os.readlink(top), top]
        elif os.path.isdir(top):
            args += ["--ro-bind", top, top]
    # Only what POV-Ray reads from /etc: its system config and the loader's cache. Not the
    # rest (hostname, passwd, machine-id...), so a scene cannot read them either.
    for path in ("/etc/povray", "/etc/ld.so.cache", "/etc/alternatives"):
        args += ["--ro-bind-try", path, path]
    return args


def sandbox_command(argv: list[str], work_dir: Path, binary: str, seccomp_fd: int | None = None) -> list[str]:
    """``argv`` wrapped in bubblewrap: read-only system, ``work_dir`` writable, no network, own PID
    namespace, an unprivileged uid without capabilities; the seccomp filter read from ``seccomp_fd``
    (which the child must inherit: use :func:`sandboxed`)."""
    bwrap = shutil.which("bwrap")
    if bwrap is None:
        raise SandboxUnavailable("bubblewrap (bwrap) is not installed: apt-get install bubblewrap, "
                                 "or set SHADOWGT_SANDBOX=off")
    args = [bwrap, "--die-with-parent", "--new-session", "--unshare-pid", "--unshare-net", "--unshare-ipc",
            "--unshare-uts", "--unshare-cgroup-try",
            "--unshare-user", "--uid", str(SANDBOX_UID), "--gid", str(SANDBOX_UID), "--disable-userns",
            "--cap-drop", "ALL",
            *_system_mounts(), "--dev", "/dev", "--proc", "/proc"]
    if seccomp_fd is not None:
        args += ["--seccomp", str(seccomp_fd)]
    real = os.path.realpath(binary)
    if not real.startswith("/usr/"):
        # A POV-Ray (or a stand-in) outside /usr: its folder, read-only.
        args += ["--ro-bind", os.path.dirname(real), os.path.dirname(real)]
    args += ["--bind", str(work_dir), str(work_dir),
             # bubblewrap's own root and /dev are writable tmpfs: make them read-only too, so the
             # scratch folder is the one place a scene can write (and fill memory).
             "--remount-ro", "/dev", "--remount-ro", "/", "--chdir", str(work_dir), "--", *argv]
    return args


@contextmanager
def sandboxed(argv: list[str], work_dir: Path, binary: str) -> Iterator[tuple[list[str], tuple[int, ...]]]:
    """``(args, pass_fds)`` for ``subprocess.Popen``: :func:`sandbox_command` with the seccomp
    filter in a file descriptor the child inherits, closed here once the child has started."""
    fd = filter_fd()
    try:
        yield sandbox_command(argv, work_dir, binary, seccomp_fd=fd), (() if fd is None else (fd,))
    finally:
        if fd is not None:
            os.close(fd)


def check_sandbox(mode: str, timeout_s: float = SANDBOX_CHECK_TIMEOUT_S) -> str | None:
    """Run a trivial command in the sandbox ``mode``; None when it works, else why not."""
    if mode == "off":
        return None
    if mode not in SANDBOX_MODES:
        return f"unknown sandbox {mode!r}; use one of {', '.join(SANDBOX_MODES)}"
    with tempfile.TemporaryDirectory(prefix="shadowgt-sandbox-check-") as work:
        try:
            with sandboxed(["/bin/sh", "-c", "echo ok > probe"], Path(work), "/bin/sh") as (cmd, fds):
                out = subprocess.run(cmd, capture_output=True, timeout=timeout_s, stdin=subprocess.DEVNULL, pass_fds=fds)
        except SandboxUnavailable as e:
            return str(e)
        except (OSError, subprocess.TimeoutExpired) as e:
            return f"bubblewrap could not run: {type(e).__name__}: {e}"
        if out.returncode != 0 or (Path(work) / "probe").read_text(errors="replace").strip() != "ok":
            why = out.stderr.decode("utf-8", "replace").strip()[-500:] or f"exit status {out.returncode}"
            return f"bubblewrap could not run a sandboxed command: {why}"
    return None


def register_worker(connection, name: str, mode: str, ttl_s: float = WORKER_REGISTRATION_S) -> None:
    """Record that worker ``name`` runs POV-Ray with sandbox ``mode`` (renewed by its heartbeat)."""
    now = time.time()
    pipe = connection.pipeline()
    for m in SANDBOX_MODES:
        key = WORKER_SANDBOX_KEY.format(mode=m)
        if m == mode:
            pipe.zadd(key, {name: now + ttl_s})
        else:
            pipe.zrem(key, name)
        pipe.zremrangebyscore(key, "-inf", now)
    pipe.execute()


def workers_by_sandbox(connection) -> dict[str, int]:
    """Live workers per sandbox mode, e.g. ``{"bwrap": 2, "off": 0}``."""
    now = time.time()
    return {m: int(connection.zcount(WORKER_SANDBOX_KEY.format(mode=m), now, "+inf")) for m in SANDBOX_MODES}
