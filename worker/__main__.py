"""``python -m worker``: one shadowgt worker, what ``shadowgt worker`` and ``shadowgt up`` run.

::

    python -m worker [--burst] [--queues preview,analysis,render]

Exit status: 0 after ``--burst`` emptied the queues or a warm shutdown, 2 without ``REDIS_URL``,
3 when the POV-Ray sandbox cannot run (:class:`worker.worker.SandboxRefused`), 4 for an unknown
``SHADOWGT_*`` variable (``shadowgt.cli.EXIT_BAD_SETTINGS``).
"""

from __future__ import annotations

import argparse
import gc
import logging
import sys
import time

from shadowgt.stack import REDIS_RECONNECT_MAX_S, REDIS_RECONNECT_MIN_S, WORKER_QUEUES, add_worker_options


def rq_queue_names(short: list[str]) -> list[str]:
    """RQ queue names of the short names ``shadowgt worker --queues`` takes, in the order given."""
    from shadowgt.queue import PREVIEW_QUEUE, RENDER_QUEUE
    from shadowgt.task import ANALYSIS_QUEUE

    names = {"preview": PREVIEW_QUEUE, "analysis": ANALYSIS_QUEUE, "render": RENDER_QUEUE}
    assert set(names) == set(WORKER_QUEUES)
    return [names[q] for q in short]


def work(burst: bool, queues: list[str]) -> int:
    """Run one worker on ``queues`` (short names) until it is stopped; its exit status."""
    import redis

    # Import the job code (pandas, pvlib, numpy) once here: RQ forks a work horse per
    # chunk, and a horse that inherits these modules starts rendering at once. pvlib is named:
    # shadowgt imports its clear-sky models (the frame table's irradiance) only when first used.
    import pvlib  # noqa: F401
    import worker.calibrations  # noqa: F401
    import worker.evaluations  # noqa: F401
    import worker.jobs  # noqa: F401
    import worker.preview  # noqa: F401
    from shadowgt.settings import get_settings
    from worker.worker import SandboxRefused, ShadowgtWorker, prepare_host

    settings = get_settings()
    # What the worker says of its own (abandoned chunks found, a task that failed) goes to stderr, timed.
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(logging.Formatter("%(asctime)s shadowgt %(message)s", "%H:%M:%S"))
    logging.getLogger("shadowgt").addHandler(handler)
    logging.getLogger("shadowgt").setLevel(logging.WARNING)
    if not settings.redis_url:
        print("shadowgt: REDIS_URL is not set", file=sys.stderr)
        return 2
    # What the imports made lives as long as the process: frozen, a horse's garbage collections
    # skip it (they were about 5 % of a chunk's CPU) and its pages stay shared with the worker.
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
            w = ShadowgtWorker(rq_queue_names(queues), connection=conn, sandbox=settings.sandbox)
            w.work(burst=burst, logging_level="WARNING", with_scheduler=True, dequeue_strategy="round_robin")
            return 0
        except (redis.ConnectionError, redis.TimeoutError) as e:
            # Redis went away (a restart, a failover): wait and join again. Chunks that were
            # running are found abandoned and retried once their heartbeat has expired.
            print(f"shadowgt worker: Redis unreachable ({e}); retrying in {delay_s:.0f} s", file=sys.stderr)
            time.sleep(delay_s)
            delay_s = min(delay_s * 2, REDIS_RECONNECT_MAX_S)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="shadowgt worker", description="one shadowgt worker (RQ)")
    add_worker_options(p)
    args = p.parse_args(argv)
    from shadowgt.cli import EXIT_BAD_SETTINGS
    from shadowgt.errors import SettingsError

    try:
        return work(args.burst, args.queues)
    except SettingsError as e:
        # A misspelled SHADOWGT_* variable stops the worker before it takes work.
        print(f"shadowgt: {e}", file=sys.stderr)
        return EXIT_BAD_SETTINGS


if __name__ == "__main__":
    sys.exit(main())
