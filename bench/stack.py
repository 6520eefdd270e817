"""A real shadowgt stack for the benchmark: redis-server on a free port, worker
processes (``python -m shadowgt.cli worker``) and the API (``python -m shadowgt.cli api``)."""

from __future__ import annotations

import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

from bench.common import ROOT


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Stack:
    """Start with ``with Stack(workdir, workers=2) as st:``; ``st.api`` is the API's base URL."""

    def __init__(self, workdir: Path, workers: int = 2, extra_env: dict | None = None, root: Path = ROOT):
        self.workdir = Path(workdir)
        self.root = Path(root)
        """The code the processes run (another checkout: a baseline in the same run); its folder is
        their working directory and PYTHONPATH, so ``python -m`` imports it, not this tree."""
        self.n_workers = workers
        self.extra_env = extra_env or {}
        self.procs: list[subprocess.Popen] = []
        self.redis: subprocess.Popen | None = None

    def __enter__(self) -> "Stack":
        try:
            self._start()
        except BaseException:
            self.stop()
            raise
        return self

    def __exit__(self, *exc) -> None:
        self.stop()

    def _start(self) -> None:
        import httpx
        import redis
        from rq import Worker

        binary = shutil.which("redis-server")
        if binary is None:
            raise RuntimeError("redis-server is not installed")
        rdir = self.workdir / "redis"
        rdir.mkdir(parents=True, exist_ok=True)
        port = free_port()
        self.redis_url = f"redis://127.0.0.1:{port}/0"
        self.redis = subprocess.Popen([binary, "--port", str(port), "--bind", "127.0.0.1", "--dir", str(rdir),
                                       "--save", "", "--appendonly", "no"],
                                      stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        conn = redis.Redis.from_url(self.redis_url, socket_connect_timeout=0.5)
        _wait(lambda: _ping(conn), 15, "redis-server")
        self.data_dir = self.workdir / "data"
        self.data_dir.mkdir(parents=True, exist_ok=True)
        env = dict(os.environ, REDIS_URL=self.redis_url, SHADOWGT_DATA_DIR=str(self.data_dir),
                   PYTHONPATH=str(self.root) + os.pathsep + os.environ.get("PYTHONPATH", ""))
        env.update(self.extra_env)
        self.log = self.workdir / "stack.log"
        out = open(self.log, "ab")
        me = [sys.executable, "-m", "shadowgt.cli"]
        for _ in range(self.n_workers):
            self.procs.append(subprocess.Popen(me + ["worker"], env=env, cwd=self.root, stdout=out,
                                               stderr=subprocess.STDOUT, start_new_session=True))
        api_port = free_port()
        self.api = f"http://127.0.0.1:{api_port}"
        self.procs.append(subprocess.Popen(me + ["api", "--port", str(api_port)], env=env, cwd=self.root, stdout=out,
                                           stderr=subprocess.STDOUT, start_new_session=True))

        def api_up():
            for p in self.procs:
                if p.poll() is not None:
                    raise RuntimeError(f"a stack process exited ({p.returncode}); log:\n{self.log_tail()}")
            try:
                return httpx.get(f"{self.api}/healthz", timeout=1).status_code == 200
            except httpx.TransportError:
                return False

        _wait(api_up, 60, "the API")
        # Every worker registered and idle before the clock starts.
        _wait(lambda: len(Worker.all(connection=redis.Redis.from_url(self.redis_url))) >= self.n_workers, 60,
              "the workers")

    def log_tail(self, chars: int = 3000) -> str:
        try:
            return self.log.read_text(errors="replace")[-chars:]
        except OSError:
            return ""

    def stop(self) -> None:
        for p in self.procs:
            if p.poll() is None:
                try:
                    os.killpg(p.pid, signal.SIGTERM)
                except ProcessLookupError:
                    pass
        for p in self.procs:
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                try:
                    os.killpg(p.pid, signal.SIGKILL)
                except ProcessLookupError:
                    pass
                p.wait(timeout=10)
        self.procs = []
        if self.redis is not None and self.redis.poll() is None:
            self.redis.terminate()
            try:
                self.redis.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self.redis.kill()
                self.redis.wait(timeout=10)
        self.redis = None


def _ping(conn) -> bool:
    import redis

    try:
        return bool(conn.ping())
    except redis.RedisError:
        return False


def _wait(pred, timeout_s: float, what: str, interval_s: float = 0.1):
    deadline = time.monotonic() + timeout_s
    while True:
        v = pred()
        if v:
            return v
        if time.monotonic() > deadline:
            raise RuntimeError(f"timed out after {timeout_s:.0f} s waiting for {what}")
        time.sleep(interval_s)


def run_job(api: str, request: dict, timeout_s: float = 1800, poll_s: float = 0.1, progress=None) -> dict:
    """Submit a job and wait for it to end: wall seconds from submit until a terminal status."""
    import httpx

    with httpx.Client(base_url=api, timeout=60) as c:
        t0 = time.perf_counter()
        r = c.post("/v1/jobs", json=request)
        if r.status_code != 202:
            raise RuntimeError(f"job rejected ({r.status_code}): {r.text[:500]}")
        t_accepted = time.perf_counter() - t0
        job = r.json()
        first = None
        deadline = time.monotonic() + timeout_s
        while True:
            st = c.get(job["status_url"]).json()
            now = time.perf_counter() - t0
            if first is None and st["frames_done"] > 0:
                first = now
            if progress is not None:
                progress(now, st)
            if st["status"] in ("finished", "failed", "canceled"):
                break
            if time.monotonic() > deadline:
                raise RuntimeError(f"job did not end within {timeout_s:.0f} s: {st}")
            time.sleep(poll_s)
        wall = time.perf_counter() - t0
    return {"id": job["id"], "wall_s": wall, "accepted_s": t_accepted, "first_frame_s": first, "status": st["status"],
            "frames_total": st["frames_total"], "frames_done": st["frames_done"], "frames_failed": st["frames_failed"],
            "error": st.get("error")}
