"""Real components for end-to-end tests: a redis-server on a free port, worker
processes, and the API. They fail, never skip, when a component is missing."""

from __future__ import annotations

import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import redis

ROOT = Path(__file__).resolve().parent.parent


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class RedisServer:
    def __init__(self, workdir: Path, appendonly: bool = False):
        binary = shutil.which("redis-server")
        assert binary, "redis-server is not installed (apt-get install redis-server)"
        self.port = free_port()
        self.workdir = workdir
        workdir.mkdir(parents=True, exist_ok=True)
        self.args = [binary, "--port", str(self.port), "--bind", "127.0.0.1", "--dir", str(workdir), "--save", "",
                     "--appendonly", "yes" if appendonly else "no"]
        self.proc: subprocess.Popen | None = None
        self.start()

    @property
    def url(self) -> str:
        return f"redis://127.0.0.1:{self.port}/0"

    def start(self) -> None:
        self.proc = subprocess.Popen(self.args, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        client = redis.Redis.from_url(self.url, socket_connect_timeout=0.5)
        deadline = time.monotonic() + 10
        while True:
            try:
                if client.ping():
                    return
            except redis.RedisError:
                if time.monotonic() > deadline:
                    raise RuntimeError("redis-server did not start")
                time.sleep(0.05)

    def stop(self) -> None:
        if self.proc and self.proc.poll() is None:
            self.proc.terminate()
            self.proc.wait(timeout=10)

    def client(self) -> redis.Redis:
        return redis.Redis.from_url(self.url)


def stack_env(redis_url: str, data_dir: Path, **extra: str) -> dict:
    env = dict(os.environ, REDIS_URL=redis_url, SHADOWGT_DATA_DIR=str(data_dir), PYTHONPATH=str(ROOT))
    env.update(extra)
    return env


def start_worker(env: dict, *, burst: bool = False, log: Path | None = None,
                 queues: tuple[str, ...] | None = None) -> subprocess.Popen:
    args = [sys.executable, "-m", "shadowgt.cli", "worker"] + (["--burst"] if burst else [])
    args += ["--queues", ",".join(queues)] if queues else []
    out = open(log, "ab") if log else subprocess.DEVNULL
    return subprocess.Popen(args, env=env, cwd=ROOT, stdout=out, stderr=subprocess.STDOUT, start_new_session=True)


def stop_process(proc: subprocess.Popen, sig=signal.SIGTERM, timeout: float = 5) -> None:
    """Stop a test's worker or API: ``sig`` to its process group, SIGKILL after ``timeout`` s.

    A worker's warm shutdown waits for the chunk it is on, which a test that is done no longer
    needs (a SIGKILLed worker's horse and POV-Rays die with it): 20 s of waiting made some
    teardowns take 20 s."""
    if proc.poll() is None:
        try:
            os.killpg(proc.pid, sig)
        except ProcessLookupError:
            return
        try:
            proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(timeout=10)


def start_api(env: dict, port: int, log: Path | None = None) -> subprocess.Popen:
    out = open(log, "ab") if log else subprocess.DEVNULL
    proc = subprocess.Popen([sys.executable, "-m", "shadowgt.cli", "api", "--port", str(port)], env=env, cwd=ROOT,
                            stdout=out, stderr=subprocess.STDOUT, start_new_session=True)
    import httpx

    deadline = time.monotonic() + 30
    while time.monotonic() < deadline:
        try:
            httpx.get(f"http://127.0.0.1:{port}/healthz", timeout=1)
            return proc
        except httpx.TransportError:
            if proc.poll() is not None:
                raise RuntimeError("the API exited")
            time.sleep(0.1)
    raise RuntimeError("the API did not start")


def wait_for(predicate, timeout_s: float, interval_s: float = 0.2, what: str = "condition"):
    deadline = time.monotonic() + timeout_s
    while True:
        value = predicate()
        if value:
            return value
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout_s} s waiting for {what}")
        time.sleep(interval_s)


def kill_worker_tree(proc) -> list[tuple[int, str]]:
    """SIGKILL a worker, its RQ work horse and the horse's POV-Rays; (pid, name) of each.

    RQ 3's horse calls ``os.setpgrp()``: killing the worker's process group leaves it
    running as an orphan that finishes the chunk. The tree is found by parent links
    instead, frozen first so nothing forks while it is collected.
    """
    import psutil

    def each(procs, action):
        done = []
        for p in procs:
            try:
                action(p)
                done.append(p)
            except psutil.NoSuchProcess:  # a POV-Ray that ended on its own meanwhile
                pass
        return done

    root = psutil.Process(proc.pid)
    each([root] + root.children(recursive=True), psutil.Process.suspend)
    tree = [root] + root.children(recursive=True)  # the forking parents are frozen: complete
    names = {p.pid: p.name() for p in each(tree, psutil.Process.name)}
    tree = each(tree, psutil.Process.kill)
    names = [(p.pid, names.get(p.pid, "?")) for p in tree]
    proc.wait(timeout=10)

    def dead(p):
        try:
            return not p.is_running() or p.status() == psutil.STATUS_ZOMBIE
        except psutil.NoSuchProcess:
            return True

    wait_for(lambda: all(dead(p) for p in tree), 10, what="the killed processes to go")
    return names
