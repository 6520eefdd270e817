"""``shadowgt up``, ``shadowgt api`` and ``shadowgt worker``: running the stack."""

from __future__ import annotations

import argparse
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

REDIS_START_TIMEOUT_S = 15.0
STOP_GRACE_S = 10.0
DEFAULT_API_PORT = 8000
DEFAULT_WORKERS = 2
REDIS_RECONNECT_MIN_S = 1.0
REDIS_RECONNECT_MAX_S = 10.0


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def start_local_redis(data_dir: Path, port: int | None = None) -> tuple[subprocess.Popen, str]:
    """A redis-server with append-only persistence under ``data_dir/redis``."""
    binary = shutil.which("redis-server")
    if binary is None:
        raise SystemExit("shadowgt: redis-server not found (apt-get install redis-server), or set REDIS_URL")
    port = port or free_port()
    redis_dir = data_dir / "redis"
    redis_dir.mkdir(parents=True, exist_ok=True)
    proc = subprocess.Popen(
        [binary, "--port", str(port), "--bind", "127.0.0.1", "--dir", str(redis_dir.resolve()), "--appendonly", "yes",
         "--save", "", "--protected-mode", "yes"],
        stdout=subprocess.DEVNULL,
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


def cmd_worker(args: argparse.Namespace) -> int:
    import redis

    # Import the job code (pandas, pvlib, numpy) once here: RQ forks a work horse per
    # chunk, and a horse that inherits these modules starts rendering at once.
    import worker.calibrations  # noqa: F401
    import worker.evaluations  # noqa: F401
    import worker.jobs  # noqa: F401
    import worker.preview  # noqa: F401
    from shadowgt.queue import PREVIEW_QUEUE, RENDER_QUEUE
    from shadowgt.task import ANALYSIS_QUEUE
    from worker.worker import SandboxRefused, ShadowgtWorker, prepare_host
    from shadowgt.settings import get_settings

    settings = get_settings()
    if not settings.redis_url:
        print("shadowgt: REDIS_URL is not set", file=sys.stderr)
        return 2
    # What the imports made lives as long as the process: frozen, a horse's garbage collections
    # skip it (they were about 5 % of a chunk's CPU) and its pages stay shared with the worker.
    import gc

    gc.collect()
    gc.freeze()
    try:
        prepare_host(settings.sandbox)
    except SandboxRefused as e:
        return int(e.code)
    delay_s = REDIS_RECONNECT_MIN_S
    while True:
        conn = redis.Redis.from_url(settings.redis_url)
        try:
            # Queues in turn (round robin): a lab preview is one frame and someone waits for it, but
            # 40 queued previews (or calibrations) must not stall job chunks behind them.
            worker = ShadowgtWorker([PREVIEW_QUEUE, ANALYSIS_QUEUE, RENDER_QUEUE], connection=conn,
                                    sandbox=settings.sandbox)
            worker.work(burst=args.burst, logging_level="WARNING", with_scheduler=True,
                        dequeue_strategy="round_robin")
            return 0
        except (redis.ConnectionError, redis.TimeoutError) as e:
            # Redis went away (a restart, a failover): wait and join again. Chunks that were
            # running are found abandoned and retried once their heartbeat has expired.
            print(f"shadowgt worker: Redis unreachable ({e}); retrying in {delay_s:.0f} s", file=sys.stderr)
            time.sleep(delay_s)
            delay_s = min(delay_s * 2, REDIS_RECONNECT_MAX_S)


def cmd_api(args: argparse.Namespace) -> int:
    import uvicorn

    from service.app import create_app

    uvicorn.run(create_app(), host=args.host, port=args.port, log_level="warning")
    return 0


def cmd_up(args: argparse.Namespace) -> int:
    from shadowgt.settings import get_settings

    settings = get_settings()
    data_dir = Path(settings.data_dir)
    data_dir.mkdir(parents=True, exist_ok=True)
    procs: list[subprocess.Popen] = []
    env = dict(os.environ, SHADOWGT_DATA_DIR=str(data_dir.resolve()))
    redis_proc = None
    if not settings.redis_url:
        redis_proc, url = start_local_redis(data_dir)
        env["REDIS_URL"] = url
        print(f"shadowgt: redis-server on {url} (append-only, data in {data_dir / 'redis'})", file=sys.stderr)
    me = [sys.executable, "-m", "shadowgt.cli"]
    for _ in range(args.workers):
        procs.append(subprocess.Popen(me + ["worker"], env=env))
    procs.append(subprocess.Popen(me + ["api", "--host", args.host, "--port", str(args.port)], env=env))
    print(f"shadowgt: {args.workers} workers; API and lab form on http://{args.host}:{args.port}/ (Ctrl-C stops all)",
          file=sys.stderr)

    stopping = False

    def stop(*_):
        nonlocal stopping
        stopping = True

    signal.signal(signal.SIGINT, stop)
    signal.signal(signal.SIGTERM, stop)
    code = 0
    try:
        while not stopping:
            for p in procs:
                if p.poll() is not None:
                    print(f"shadowgt: a child exited with status {p.returncode}; stopping", file=sys.stderr)
                    stopping, code = True, 1
            time.sleep(0.2)
    finally:
        for p in procs:
            if p.poll() is None:
                p.send_signal(signal.SIGTERM)
        deadline = time.monotonic() + STOP_GRACE_S
        for p in procs:
            try:
                p.wait(timeout=max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                p.kill()
        if redis_proc is not None:
            redis_proc.terminate()
            try:
                redis_proc.wait(timeout=STOP_GRACE_S)
            except subprocess.TimeoutExpired:
                redis_proc.kill()
    return code


def add_commands(sub) -> None:
    up = sub.add_parser("up", help="the whole stack: redis-server (when REDIS_URL is unset), workers and the API")
    up.add_argument("--workers", type=int, default=DEFAULT_WORKERS)
    up.add_argument("--host", default="127.0.0.1")
    up.add_argument("--port", type=int, default=DEFAULT_API_PORT)
    up.set_defaults(func=cmd_up)

    api = sub.add_parser("api", help="the HTTP API and the lab form")
    api.add_argument("--host", default="127.0.0.1")
    api.add_argument("--port", type=int, default=DEFAULT_API_PORT)
    api.set_defaults(func=cmd_api)

    w = sub.add_parser("worker", help="one render worker on the job queue")
    w.add_argument("--burst", action="store_true", help="quit when the queues are empty")
    w.set_defaults(func=cmd_worker)
