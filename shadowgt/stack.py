"""``shadowgt up``, ``shadowgt api`` and ``shadowgt worker``: running the stack.

``shadowgt api`` and ``shadowgt worker`` become ``python -m service`` and ``python -m worker``
(``os.execv``: same process, same exit status); ``shadowgt up`` starts redis-server (when
``REDIS_URL`` is unset), the workers and the API as processes and watches them, so nothing in
``shadowgt`` imports either half.

What ``up`` does when a process ends:

- a worker: it is restarted, after ``RESTART_MIN_S`` doubling to ``RESTART_MAX_S`` while it keeps
  dying (a worker that ran ``RESTART_STABLE_S`` starts again from the minimum), and stderr says
  which worker, its exit status and when it restarts. A worker that refuses to start (no Redis
  URL, no sandbox, a misspelled setting: exit status 2, 3 or 4) stops everything instead.
- redis-server or the API: everything stops, and ``up`` exits 1.
- Ctrl-C or SIGTERM: everything stops, and ``up`` exits 0.

Each child leads a session of its own. Stopping sends SIGTERM to each child's process group,
waits ``STOP_GRACE_S`` (a second Ctrl-C cuts it short), then SIGKILLs every process left below
``up``. Groups alone are not enough: RQ's work horse leads a group of its own (``os.setpgrp``)
and so does each POV-Ray, so ``up`` makes itself the child subreaper and walks its process tree;
an orphan (the horse of a killed worker) stays below it and is killed at once.
"""

from __future__ import annotations

import argparse
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

REDIS_START_TIMEOUT_S = 15.0
STOP_GRACE_S = 10.0
"""How long ``up`` waits for its children to end after SIGTERM before it SIGKILLs what is left."""
DEFAULT_API_PORT = 8000
DEFAULT_WORKERS = 2
REDIS_RECONNECT_MIN_S = 1.0
REDIS_RECONNECT_MAX_S = 10.0
RESTART_MIN_S = 1.0
"""A dead worker is restarted after this long the first time."""
RESTART_MAX_S = 30.0
"""Longest wait before restarting a worker that keeps dying (the wait doubles each time)."""
RESTART_STABLE_S = 60.0
"""A worker that ran this long before it died is restarted after ``RESTART_MIN_S`` again."""
REFUSED_TO_START = {2, 3, 4}
"""Worker exit statuses that say it cannot run here (no Redis URL, no sandbox, a bad setting)."""
WATCH_INTERVAL_S = 0.2
"""How often ``up`` looks at its children."""
WORKER_QUEUES = ("preview", "analysis", "render")
"""The queues a worker may take (``shadowgt worker --queues``), in the default order: taken in turn."""
RENDER_WORKER_QUEUES = ("preview", "render")
"""What one of ``up``'s workers takes when there are two or more: renders always have a worker."""


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def start_local_redis(data_dir: Path, port: int | None = None) -> tuple[subprocess.Popen, str]:
    """A redis-server with append-only persistence under ``data_dir/redis``, in a session of its own."""
    binary = shutil.which("redis-server")
    if binary is None:
        raise SystemExit("shadowgt: redis-server not found (apt-get install redis-server), or set REDIS_URL")
    port = port or free_port()
    redis_dir = data_dir / "redis"
    redis_dir.mkdir(parents=True, exist_ok=True)
    # Its own session: a Ctrl-C in the terminal reaches `up` alone, which stops Redis last.
    proc = subprocess.Popen(
        [binary, "--port", str(port), "--bind", "127.0.0.1", "--dir", str(redis_dir.resolve()), "--appendonly", "yes",
         "--save", "", "--protected-mode", "yes"],
        stdout=subprocess.DEVNULL, start_new_session=True,
    )
    url = f"redis://127.0.0.1:{port}/0"
    import redis

    deadline = time.monotonic() + REDIS_START_TIMEOUT_S
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            raise SystemExit(f"shadowgt: redis-server exited with status {proc.returncode}")
        try:
            if redis.Redis.from_url(url, socket_connect_timeout=0.5).ping():
                return proc, url
        except redis.RedisError:
            time.sleep(0.1)
    proc.kill()
    raise SystemExit("shadowgt: redis-server did not start")


def worker_queues(workers: int) -> list[tuple[str, ...]]:
    """The queues each of ``up``'s ``workers`` takes: with two or more, the first takes renders and
    previews only, so job chunks always have a worker whatever calibrations and evaluations are queued.

    >>> worker_queues(1), worker_queues(3)[0]
    ([('preview', 'analysis', 'render')], ('preview', 'render'))
    """
    if workers <= 1:
        return [WORKER_QUEUES] * workers
    return [RENDER_WORKER_QUEUES] + [WORKER_QUEUES] * (workers - 1)


def queue_list(text: str) -> list[str]:
    """``--queues``: a comma-separated list of ``WORKER_QUEUES``, each once."""
    names = [n.strip() for n in text.split(",") if n.strip()]
    bad = [n for n in names if n not in WORKER_QUEUES]
    if not names or bad or len(set(names)) != len(names):
        raise argparse.ArgumentTypeError(f"give some of {', '.join(WORKER_QUEUES)}, comma-separated, each once"
                                         + (f" (not {', '.join(bad)})" if bad else ""))
    return names


# --- the process tree ---------------------------------------------------------------------

def children_of(pid: int) -> set[int]:
    """Live (or zombie) children of ``pid``, from every thread's ``/proc/…/children`` (Linux)."""
    out: set[int] = set()
    try:
        tasks = os.listdir(f"/proc/{pid}/task")
    except OSError:
        return out
    for tid in tasks:
        try:
            with open(f"/proc/{pid}/task/{tid}/children") as f:
                out.update(int(c) for c in f.read().split())
        except OSError:
            continue
    return out


def descendants_of(pid: int) -> set[int]:
    out, todo = set(), [pid]
    while todo:
        for c in children_of(todo.pop()):
            if c not in out:
                out.add(c)
                todo.append(c)
    return out


def kill_tree(pids: set[int]) -> None:
    """SIGKILL each of ``pids`` and everything below them, until nothing is left to find."""
    for _ in range(20):
        found = set(pids)
        for p in pids:
            found |= descendants_of(p)
        alive = [p for p in found if _alive(p)]
        if not alive:
            return
        for p in alive:
            _signal(p, signal.SIGKILL)
        time.sleep(0.05)


def _alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rpartition(")")[2].split()[0] != "Z"
    except OSError:
        return False


def _signal(pid: int, sig: int, group: bool = False) -> None:
    try:
        (os.killpg if group else os.kill)(pid, sig)
    except (ProcessLookupError, PermissionError):
        pass


def die_with_parent() -> None:
    """In a child: get SIGKILL when the thread that started it dies (Linux ``PR_SET_PDEATHSIG``; elsewhere
    a no-op). Check ``os.getppid()`` after: the parent may have died before the call."""
    try:
        import ctypes

        PR_SET_PDEATHSIG = 1
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGKILL)
    except (OSError, AttributeError):
        pass


def become_subreaper() -> bool:
    """Orphans below this process are reparented to it, not to init (Linux ``PR_SET_CHILD_SUBREAPER``)."""
    try:
        import ctypes

        PR_SET_CHILD_SUBREAPER = 36
        return ctypes.CDLL("libc.so.6", use_errno=True).prctl(PR_SET_CHILD_SUBREAPER, 1) == 0
    except (OSError, AttributeError):
        return False


def exit_status(code: int) -> str:
    if code < 0:
        try:
            return f"{code} ({signal.Signals(-code).name})"
        except ValueError:
            return str(code)
    return str(code)


# --- supervising ---------------------------------------------------------------------------

@dataclass
class Child:
    name: str
    argv: list[str]
    restart: bool
    """A worker: restarted when it exits. Redis and the API are not: their end stops everything."""
    proc: subprocess.Popen | None = None
    started_at: float = 0.0
    restart_at: float | None = None
    delay_s: float = RESTART_MIN_S


class Supervisor:
    """Starts ``up``'s children, restarts dead workers, and stops everything leaving no process behind."""

    def __init__(self, env: dict, out=sys.stderr):
        self.env = env
        self.out = out
        self.children: list[Child] = []
        self.stopping = False
        self.hurry = False
        self.code = 0

    def say(self, text: str) -> None:
        print(f"shadowgt: {text}", file=self.out, flush=True)

    def start(self, child: Child) -> None:
        child.proc = subprocess.Popen(child.argv, env=self.env, start_new_session=True)
        child.started_at = time.monotonic()
        child.restart_at = None

    def adopt(self, child: Child, proc: subprocess.Popen) -> None:
        child.proc, child.started_at = proc, time.monotonic()
        self.children.append(child)

    def on_signal(self, *_) -> None:
        self.hurry = self.stopping  # a second Ctrl-C: no grace
        self.stopping = True

    def watch(self) -> int:
        """Until a signal, or Redis or the API ending: restart workers, kill orphans. The exit status."""
        while not self.stopping:
            now = time.monotonic()
            for c in self.children:
                if c.proc is not None and c.proc.poll() is not None:
                    self._ended(c, now)
                elif c.proc is None and c.restart_at is not None and now >= c.restart_at and not self.stopping:
                    self.start(c)
                    self.say(f"{c.name} restarted (pid {c.proc.pid})")
            self._kill_orphans()
            time.sleep(WATCH_INTERVAL_S)
        return self.code

    def _ended(self, c: Child, now: float) -> None:
        code, pid = c.proc.returncode, c.proc.pid
        _signal(pid, signal.SIGKILL, group=True)  # what the dead worker left in its group (RQ's scheduler)
        if not c.restart or code in REFUSED_TO_START:
            self.say(f"{c.name} (pid {pid}) exited with status {exit_status(code)}; stopping everything")
            self.stopping, self.code = True, 1
            return
        ran_s = now - c.started_at
        if ran_s >= RESTART_STABLE_S:
            c.delay_s = RESTART_MIN_S
        at = time.strftime("%H:%M:%S", time.localtime(time.time() + c.delay_s))
        self.say(f"{c.name} (pid {pid}) exited with status {exit_status(code)} after {ran_s:.0f} s; "
                 f"restarting it in {c.delay_s:.0f} s (at {at})")
        c.proc, c.restart_at = None, now + c.delay_s
        c.delay_s = min(2 * c.delay_s, RESTART_MAX_S)

    def _managed(self) -> set[int]:
        return {c.proc.pid for c in self.children if c.proc is not None}

    def _kill_orphans(self) -> None:
        """Every child of ``up`` that it did not start is an orphan of a dead child: kill and reap it."""
        orphans = children_of(os.getpid()) - self._managed()
        if orphans:
            kill_tree(orphans)
            for p in orphans:
                try:
                    os.waitpid(p, os.WNOHANG)
                except ChildProcessError:
                    pass

    def stop(self, last: Child | None = None) -> None:
        """Stop every child, ``last`` (Redis) after the others, leaving no process below ``up``."""
        kept = last if last is not None and last.proc is not None else None
        self._stop([c for c in self.children if c is not last and c.proc is not None],
                   keep={kept.proc.pid} if kept else set())
        if kept:
            self._stop([kept], keep=set())

    def _stop(self, group: list[Child], keep: set[int]) -> None:
        """SIGTERM each child's process group, wait up to ``STOP_GRACE_S``, then SIGKILL every process
        below ``up`` but ``keep``: horses and POV-Rays lead groups of their own."""
        for c in group:
            if c.proc.poll() is None:
                _signal(c.proc.pid, signal.SIGTERM, group=True)
        deadline = time.monotonic() + STOP_GRACE_S
        while time.monotonic() < deadline and not self.hurry and any(c.proc.poll() is None for c in group):
            time.sleep(WATCH_INTERVAL_S)
        kill_tree(descendants_of(os.getpid()) - keep)
        for c in group:
            c.proc.wait()
        self._kill_orphans()


def cmd_worker(args: argparse.Namespace) -> int:
    _exec_module("worker", (["--burst"] if args.burst else []) + ["--queues", ",".join(args.queues)])


def cmd_api(args: argparse.Namespace) -> int:
    _exec_module("service", ["--host", args.host, "--port", str(args.port)])


def _exec_module(module: str, argv: list[str]):
    sys.stdout.flush()
    sys.stderr.flush()
    os.execv(sys.executable, [sys.executable, "-m", module, *argv])


def cmd_up(args: argparse.Namespace) -> int:
    from shadowgt.settings import get_settings

    settings = get_settings()
    data_dir = Path(settings.data_dir)
    data_dir.mkdir(parents=True, exist_ok=True)
    env = dict(os.environ, SHADOWGT_DATA_DIR=str(data_dir.resolve()))
    become_subreaper()
    sup = Supervisor(env)
    redis_child = None
    if not settings.redis_url:
        proc, url = start_local_redis(data_dir)
        env["REDIS_URL"] = url
        redis_child = Child("redis-server", [], restart=False)
        sup.adopt(redis_child, proc)
        sup.say(f"redis-server on {url} (append-only, data in {data_dir / 'redis'})")
    py = [sys.executable, "-m"]
    for k, queues in enumerate(worker_queues(args.workers), start=1):
        sup.children.append(Child(f"worker {k}", py + ["worker", "--queues", ",".join(queues)], restart=True))
    sup.children.append(Child("API", py + ["service", "--host", args.host, "--port", str(args.port)], restart=False))
    signal.signal(signal.SIGINT, sup.on_signal)
    signal.signal(signal.SIGTERM, sup.on_signal)
    try:
        for c in sup.children:
            if c.proc is None:
                sup.start(c)
        sup.say(f"{args.workers} workers; API and lab form on http://{args.host}:{args.port}/ (Ctrl-C stops all)")
        return sup.watch()
    finally:
        sup.say("stopping")
        sup.stop(last=redis_child)


def add_api_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--host", default="127.0.0.1")
    p.add_argument("--port", type=int, default=DEFAULT_API_PORT)


def add_worker_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--burst", action="store_true", help="quit when the queues are empty")
    p.add_argument("--queues", type=queue_list, default=list(WORKER_QUEUES), metavar="Q,Q",
                   help=f"the queues to take, in turn: some of {', '.join(WORKER_QUEUES)} (default: all)")


def add_commands(sub) -> None:
    up = sub.add_parser("up", help="the whole stack: redis-server (when REDIS_URL is unset), workers and the API")
    up.add_argument("--workers", type=int, default=DEFAULT_WORKERS)
    add_api_options(up)
    up.set_defaults(func=cmd_up)

    api = sub.add_parser("api", help="the HTTP API and the lab form (python -m service)")
    add_api_options(api)
    api.set_defaults(func=cmd_api)

    w = sub.add_parser("worker", help="one render worker on the job queues (python -m worker)")
    add_worker_options(w)
    w.set_defaults(func=cmd_worker)
