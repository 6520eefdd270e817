"""What calibrations and evaluations share on the worker side: the store, and RQ's failure callback."""

from __future__ import annotations

import redis
from rq import get_current_job

from shadowgt.settings import get_settings
from shadowgt.task import TaskKind, TaskStore


def task_store() -> TaskStore:
    job = get_current_job()
    s = get_settings()
    conn = job.connection if job is not None else redis.Redis.from_url(s.redis_url)
    return TaskStore(conn, s.data_dir)


def on_task_failure(job, connection, exc_type, exc_value, traceback) -> None:
    """RQ failure callback (a timeout, a killed work horse): the task failed, its slot is free again."""
    kind = TaskKind(job.id.split("-", 1)[0])
    store = TaskStore(connection, get_settings().data_dir)
    store.fail(kind, job.args[0], f"{exc_type.__name__}: {exc_value}")
