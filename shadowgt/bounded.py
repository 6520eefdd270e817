"""Run a function in a child process bounded in CPU time, memory and wall-clock time.

Parsing an uploaded file (a mesh, an image, a video's container) can cost
whatever the file's author wants it to: a GLB of 200,000 nodes instancing one
triangle held trimesh for minutes and gigabytes. Run inside the API's
interpreter, that cost stalls every other request (the GIL) and can take the
process down (the OOM killer). :func:`run_bounded` runs it in a child process
instead, with

* ``RLIMIT_CPU`` of ``cpu_s`` seconds (the kernel sends SIGXCPU, then SIGKILL one
  second later),
* ``RLIMIT_AS`` of ``memory_bytes`` more than the child maps when it starts (an
  allocation past it fails: Python raises ``MemoryError``, which the child
  reports),
* a wall-clock limit of ``timeout_s`` seconds, after which the parent kills the
  child (a process blocked on I/O or sleeping uses no CPU),
* optionally ``RLIMIT_FSIZE`` of ``file_bytes`` (0: the child may write no file),
* no core dumps (``RLIMIT_CORE`` 0: a SIGXCPU would otherwise write one),
* a lower scheduling priority (``nice``), so the parent's threads (an API
  answering ``/healthz``) win the CPU on a busy machine,
* and SIGKILL when the thread that started it dies (``PR_SET_PDEATHSIG``, Linux).

Usage::

    from shadowgt.bounded import run_bounded
    from shadowgt.errors import BoundedProcessError

    try:
        info = run_bounded(probe_video, path, cpu_s=20, memory_bytes=1 << 30, timeout_s=30)
    except BoundedProcessError as e:    # a bound was hit: e.limit, e.what; a 413 for an upload
        ...
    # an exception ``probe_video`` raised comes back as itself (a ValueError, an AssetError, …)

Rules for ``func`` and its arguments: ``func`` must be importable by name (a
module-level function, not a lambda or a closure), and its arguments and result
must pickle; they travel through pipes, so pass a path rather than hundreds of
megabytes of bytes where you can. The child is forked from a *fork server*
(``multiprocessing``'s ``"forkserver"`` start method): a clean process started
once, which imports the ``preload`` modules once (numpy, trimesh), so each call
costs a fork (milliseconds), not an interpreter start and the imports (seconds).
``preload`` is taken from the first call in the process (the fork server starts
then); later calls' ``preload`` add nothing (this module, and with it the
``shadowgt`` package, is always preloaded). ``start_method="spawn"`` starts a
fresh interpreter each call instead (slower, nothing shared).

The memory bound is an address-space bound (``RLIMIT_AS``) counted on top of
what the child maps when it starts (the fork server's imports: about 420 MB of
address space with numpy and trimesh, more on a machine whose BLAS reserves
buffers for many cores), not from zero: it is what ``func`` itself may add.
Address space is not resident memory (allocators reserve more than they
touch), so leave room.

Errors map into :mod:`shadowgt.errors`: :class:`~shadowgt.errors.BoundedTimeout`,
:class:`~shadowgt.errors.BoundedCpuExceeded`,
:class:`~shadowgt.errors.BoundedMemoryExceeded`,
:class:`~shadowgt.errors.BoundedProcessDied`, all
:class:`~shadowgt.errors.BoundedProcessError`. An exception raised by ``func``
is re-raised as it is (its traceback in the child is attached as a note); one
that cannot be pickled arrives as :class:`~shadowgt.errors.BoundedProcessDied`
with its text.
"""

from __future__ import annotations

import math
import multiprocessing
import os
import resource
import signal
import threading
import traceback
from typing import Any, Callable, Iterable

from shadowgt.errors import BoundedCpuExceeded, BoundedMemoryExceeded, BoundedProcessDied, BoundedTimeout

DEFAULT_NICE = 10
"""Niceness added to the child: it yields the CPU to the parent's threads."""
_START_LOCK = threading.Lock()


def run_bounded(func: Callable[..., Any], *args, cpu_s: float, memory_bytes: int, timeout_s: float,
                kwargs: dict | None = None, file_bytes: int | None = None, nice: int = DEFAULT_NICE,
                start_method: str = "forkserver", preload: Iterable[str] = (), what: str | None = None) -> Any:
    """``func(*args, **kwargs)`` in a child process within the given bounds; its result.

    Parameters
    ----------
    func : callable
        A module-level function (it is pickled by name).
    *args
        Its positional arguments (pickled).
    cpu_s : float
        CPU seconds the child may use (rounded up to whole seconds: ``RLIMIT_CPU``).
    memory_bytes : int
        Address space the child may map, bytes, on top of what it maps at its start
        (``RLIMIT_AS`` is set to the sum).
    timeout_s : float
        Wall-clock seconds from the start of the child to its answer; then it is killed.
    kwargs : dict, optional
        Keyword arguments of ``func``.
    file_bytes : int, optional
        Largest file the child may write, bytes (``RLIMIT_FSIZE``); None: no limit.
    nice : int
        Niceness added to the child (0 keeps the parent's priority).
    start_method : {"forkserver", "spawn", "fork"}
        How the child starts. ``"fork"`` copies the caller (its threads' locks too): avoid it
        in a threaded server.
    preload : iterable of str
        Modules the fork server imports once when it starts (``"forkserver"`` only).
    what : str, optional
        What the child does, for the errors' messages (default: the function's name).

    Returns
    -------
    object
        What ``func`` returned.

    Raises
    ------
    BoundedTimeout, BoundedCpuExceeded, BoundedMemoryExceeded, BoundedProcessDied
        A bound was reached, or the child died without an answer.
    Exception
        Whatever ``func`` raised, re-raised in the caller.
    """
    what = what or getattr(func, "__name__", "the bounded process")
    ctx = _context(start_method, tuple(preload))
    receiver, sender = ctx.Pipe(duplex=False)
    proc = ctx.Process(target=_child, args=(sender, func, args, kwargs or {}, cpu_s, memory_bytes, file_bytes, nice),
                       daemon=True, name=f"bounded:{what}")
    with _START_LOCK:  # multiprocessing's start() is not meant to race with itself
        proc.start()
    sender.close()  # the child holds the only writer: EOF here means it died
    try:
        try:
            ready = receiver.poll(timeout_s)
        except (EOFError, OSError):
            ready = True
        if not ready:
            raise BoundedTimeout(what, timeout_s)
        try:
            kind, payload, note = receiver.recv()
        except (EOFError, OSError):
            proc.join(5)
            raise _death(what, proc.exitcode, cpu_s, memory_bytes) from None
    finally:
        receiver.close()
        if proc.is_alive():
            proc.kill()
        proc.join(5)
    if kind == "ok":
        return payload
    if kind == "memory":
        raise BoundedMemoryExceeded(what, memory_bytes)
    if kind == "unpicklable":
        raise BoundedProcessDied(what, f"raised {payload}")
    if note:
        payload.add_note(note)
    raise payload


def _context(start_method: str, preload: tuple[str, ...]):
    ctx = multiprocessing.get_context(start_method)
    if start_method == "forkserver":
        with _START_LOCK:
            # This module (and so the shadowgt package) always: each child would import it otherwise.
            ctx.set_forkserver_preload([__name__, *preload])  # ignored once the server runs
    return ctx


def _death(what: str, exitcode: int | None, cpu_s: float, memory_bytes: int) -> Exception:
    if exitcode == -signal.SIGXCPU:  # the soft CPU limit (its default action ends the process)
        return BoundedCpuExceeded(what, cpu_s)
    if exitcode in (-signal.SIGSEGV, -signal.SIGABRT, -signal.SIGBUS):
        # C code that meets a failed allocation often aborts rather than reporting it.
        return BoundedProcessDied(what, f"was killed by signal {-exitcode} (possibly its {memory_bytes}-byte "
                                        "memory limit)")
    return BoundedProcessDied(what, f"exited with status {exitcode} and no answer")


def _child(conn, func, args, kwargs, cpu_s, memory_bytes, file_bytes, nice) -> None:
    try:
        _die_with_parent()
        cpu = max(1, math.ceil(cpu_s))
        resource.setrlimit(resource.RLIMIT_CORE, (0, 0))
        resource.setrlimit(resource.RLIMIT_CPU, (cpu, cpu + 1))
        address_space = _address_space_bytes() + int(memory_bytes)
        resource.setrlimit(resource.RLIMIT_AS, (address_space, address_space))
        if file_bytes is not None:
            resource.setrlimit(resource.RLIMIT_FSIZE, (int(file_bytes), int(file_bytes)))
            signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # a write past it fails with EFBIG instead
        if nice:
            os.nice(nice)
        message = ("ok", func(*args, **kwargs), "")
    except MemoryError:
        message = ("memory", None, "")
    except BaseException as e:  # everything goes back to the caller, who decides
        message = ("error", e, "in the bounded process:\n" + "".join(traceback.format_exception(e))[-4000:])
    try:
        conn.send(message)
    except MemoryError:
        conn.send(("memory", None, ""))
    except Exception as e:  # an exception (or result) that does not pickle
        conn.send(("unpicklable", f"{type(message[1]).__name__}: {message[1]}"[:2000] + f" ({e})", ""))
    finally:
        conn.close()


def _address_space_bytes() -> int:
    """What this process maps now (``VmSize``), bytes; 0 where /proc is not there."""
    try:
        with open("/proc/self/status", encoding="ascii") as f:
            for line in f:
                if line.startswith("VmSize:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError):
        pass
    return 0


def _die_with_parent() -> None:
    try:
        import ctypes

        PR_SET_PDEATHSIG = 1
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGKILL)
    except (OSError, AttributeError):
        pass
