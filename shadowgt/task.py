"""Calibrations, evaluations and fits as queued tasks: state in Redis, files in the data dir, a bound per key.

The API never calibrates or scores: it checks what is cheap to check, stores the
upload under ``SHADOWGT_DATA_DIR/<kind>s/<id>/`` and enqueues the task on
:data:`ANALYSIS_QUEUE`; a worker (``worker/calibrations.py``,
``worker/evaluations.py``) reads the files, does the work and writes
``result.json`` beside them. ``GET`` on the task's status URL answers its state
and, once finished, the result. A fit (``worker/fits.py``) also reports its
``progress`` and may be canceled (:meth:`TaskStore.cancel`).

Keys (``{kind}`` is ``calibration``, ``evaluation`` or ``fit``, ``{id}`` 32 hex digits)::

    shadowgt:{kind}:{id}                hash: status, owner, job_id, created_at, started_at,
                                        finished_at, error, errors (JSON list of {loc, msg}),
                                        progress (JSON, fits)
    shadowgt:{kind}s:active:{owner}     set: the owner's queued or running task ids

A task's state and files expire after :data:`TASK_TTL_S`. At most
``max_active_<kind>s_per_key`` tasks of a kind may be queued or running for one
key; one more is refused (:class:`TaskLimitReached`, a 429 in the API).
"""

from __future__ import annotations

import json
import shutil
import time
from enum import Enum
from pathlib import Path

import redis

from shadowgt.errors import JobNotFound, ShadowgtError
from shadowgt.queue import is_job_id, new_job_id, utc_now_iso
from shadowgt import quota
from shadowgt.store import atomic_write

ANALYSIS_QUEUE = "shadowgt-analysis"
"""RQ queue of calibrations and evaluations (workers take it in turn with previews and chunks)."""
TASK_TTL_S = 7 * 86400
"""How long a finished task's state and files are kept: a week."""
TASK_JOB_TIMEOUT_S = 3600
"""RQ's limit for one calibration or evaluation."""
RESULT_FILE = "result.json"
INPUT_DIR = "input"
PARAMS_FILE = "params.json"
CHARGE_FILE = "charge.json"
"""Who pays for the task's files and how many bytes (read when they go, after the Redis state expired)."""
ACTIVE = ("queued", "running")
CANCELED = "canceled"


class TaskKind(str, Enum):
    calibration = "calibration"
    evaluation = "evaluation"
    fit = "fit"

    @property
    def entry_point(self) -> str:
        return {"calibration": "worker.calibrations.run_calibration",
                "evaluation": "worker.evaluations.run_evaluation",
                "fit": "worker.fits.run_fit"}[self.value]

    @property
    def failure_callback(self) -> str:
        return "worker.tasks.on_task_failure"


class TaskLimitReached(ShadowgtError):
    """The key already has ``limit`` tasks of this kind (calibrations, evaluations, previews) queued or running."""

    def __init__(self, what: str, setting: str, limit: int):
        super().__init__(f"this key already has {limit} {what} queued or running; at most {limit} at once "
                         f"({setting}); retry when one has ended")
        self.what = what
        self.setting = setting
        self.limit = limit


def reserve_slot(connection: redis.Redis, set_key: str, member: str, limit: int, *, is_active, what: str,
                 setting: str) -> None:
    """Add ``member`` to the owner's set of active ids ``set_key`` unless that makes more than ``limit``.

    ``is_active(id)`` tells whether an id already in the set is still queued or running; ids that are
    not (ended, expired, a lost callback) are dropped first, so a slot is never held for ever.

    Raises
    ------
    TaskLimitReached
    """
    for raw in connection.smembers(set_key):
        if not is_active(raw.decode()):
            connection.srem(set_key, raw)
    pipe = connection.pipeline()
    pipe.sadd(set_key, member)
    pipe.scard(set_key)
    pipe.expire(set_key, TASK_TTL_S)
    _, count, _ = pipe.execute()
    if count > limit:
        # Two racing requests may both be refused here; neither passes the limit.
        connection.srem(set_key, member)
        raise TaskLimitReached(what, setting, limit)


def task_key(kind: TaskKind, task_id: str) -> str:
    return f"shadowgt:{kind.value}:{task_id}"


def active_key(kind: TaskKind, owner: str) -> str:
    return f"shadowgt:{kind.value}s:active:{owner or 'open'}"


class TaskStore:
    """Tasks of both kinds: what the API and the workers share."""

    def __init__(self, connection: redis.Redis, data_dir: Path | str):
        self.redis = connection
        self.data_dir = Path(data_dir)

    def folder(self, kind: TaskKind, task_id: str) -> Path:
        if not is_job_id(task_id):
            raise ValueError("not a task id")
        return self.data_dir / f"{kind.value}s" / task_id

    # -- the API side ---------------------------------------------------------

    def reserve(self, kind: TaskKind, owner: str, limit: int, setting: str, **fields) -> str:
        """A new task id, counted against ``owner``'s limit at once (before its upload is stored).

        Raises
        ------
        TaskLimitReached
            When ``owner`` already has ``limit`` tasks of ``kind`` queued or running.
        """
        task_id = new_job_id()
        pipe = self.redis.pipeline()
        pipe.hset(task_key(kind, task_id), mapping={"status": "queued", "owner": owner, "created_at": utc_now_iso(),
                                                    "error": "", "errors": "", **{k: str(v) for k, v in fields.items()}})
        pipe.expire(task_key(kind, task_id), TASK_TTL_S)
        pipe.execute()
        try:
            reserve_slot(self.redis, active_key(kind, owner), task_id, limit, what=f"{kind.value}s", setting=setting,
                         is_active=lambda tid: tid == task_id or (
                             self.redis.hget(task_key(kind, tid), "status") or b"").decode() in ACTIVE)
        except TaskLimitReached:
            self.redis.delete(task_key(kind, task_id))
            raise
        return task_id

    def discard(self, kind: TaskKind, task_id: str, owner: str) -> None:
        """Forget a reserved task whose upload was refused: its state, files (their bytes back) and slot."""
        pipe = self.redis.pipeline()
        pipe.delete(task_key(kind, task_id))
        pipe.srem(active_key(kind, owner), task_id)
        pipe.execute()
        self._remove(self.folder(kind, task_id))

    def charge(self, kind: TaskKind, task_id: str, owner: str) -> int:
        """Count the task's stored files against ``owner``'s quota (:mod:`shadowgt.quota`); the bytes.

        Written down in the folder, so that whoever removes it (:meth:`discard`, :meth:`prune_old`)
        gives them back."""
        folder = self.folder(kind, task_id)
        nbytes = sum(p.stat().st_size for p in folder.rglob("*") if p.is_file())
        quota.charge(self.redis, owner, nbytes)
        try:
            atomic_write(folder / CHARGE_FILE, json.dumps({"owner": owner, "bytes": nbytes}).encode())
        except BaseException:
            quota.charge(self.redis, owner, -nbytes)
            raise
        return nbytes

    def _remove(self, folder: Path) -> None:
        try:
            paid = json.loads((folder / CHARGE_FILE).read_text(encoding="utf-8"))
            quota.charge(self.redis, str(paid["owner"]), -int(paid["bytes"]))
        except (OSError, ValueError, KeyError, TypeError):
            pass  # never charged (refused before it was stored)
        shutil.rmtree(folder, ignore_errors=True)

    def enqueue(self, kind: TaskKind, task_id: str, *args, job_timeout_s: float = TASK_JOB_TIMEOUT_S) -> None:
        from rq import Queue
        from rq.job import Callback

        Queue(ANALYSIS_QUEUE, connection=self.redis).enqueue(
            kind.entry_point, task_id, *args,
            job_id=f"{kind.value}-{task_id}", job_timeout=int(job_timeout_s), result_ttl=600,
            failure_ttl=TASK_TTL_S, on_failure=Callback(kind.failure_callback),
        )

    def get(self, kind: TaskKind, task_id: str, owner: str) -> dict:
        """The task's state (``status``, timestamps, ``error``, ``errors``, ``result``); JobNotFound when it is
        unknown, expired or another key's."""
        h = self.redis.hgetall(task_key(kind, task_id)) if is_job_id(task_id) else {}
        st = {k.decode(): v.decode() for k, v in h.items()}
        if not st or st.get("owner", "") != owner:
            raise JobNotFound(task_id)
        result = None
        if st.get("status") == "finished":
            try:
                result = json.loads((self.folder(kind, task_id) / RESULT_FILE).read_text(encoding="utf-8"))
            except (OSError, ValueError):
                result = None
        return {
            "id": task_id,
            "status": st.get("status", "queued"),
            "created_at": st.get("created_at"),
            "started_at": st.get("started_at") or None,
            "finished_at": st.get("finished_at") or None,
            "error": st.get("error") or None,
            "errors": json.loads(st["errors"]) if st.get("errors") else [],
            "result": result,
            **({"job_id": st["job_id"]} if st.get("job_id") else {}),
            **({"progress": json.loads(st["progress"])} if st.get("progress") else {}),
        }

    def cancel(self, kind: TaskKind, task_id: str, owner: str) -> str:
        """Cancel a queued or running task of ``owner`` (a worker running it stops within about
        ``CANCEL_POLL_S``); its status afterwards. JobNotFound when it is unknown or another key's."""
        status = self.get(kind, task_id, owner)["status"]
        if status in ACTIVE:
            self._end(kind, task_id, CANCELED)
            return CANCELED
        return status

    # -- the worker side ------------------------------------------------------

    def state(self, kind: TaskKind, task_id: str) -> dict[str, str]:
        h = self.redis.hgetall(task_key(kind, task_id))
        return {k.decode(): v.decode() for k, v in h.items()}

    def start(self, kind: TaskKind, task_id: str) -> None:
        self.redis.hset(task_key(kind, task_id), mapping={"status": "running", "started_at": utc_now_iso()})

    def report(self, kind: TaskKind, task_id: str, progress: dict) -> None:
        """Store a running task's progress (JSON) where ``GET`` reads it."""
        self.redis.hset(task_key(kind, task_id), "progress", json.dumps(progress, allow_nan=False))

    def finish(self, kind: TaskKind, task_id: str, result: dict) -> None:
        atomic_write(self.folder(kind, task_id) / RESULT_FILE, json.dumps(result, allow_nan=False).encode())
        self._end(kind, task_id, "finished")

    def fail(self, kind: TaskKind, task_id: str, error: str, errors: list[dict] | None = None) -> None:
        self._end(kind, task_id, "failed", error=error[:2000], errors=json.dumps(errors or []))

    def _end(self, kind: TaskKind, task_id: str, status: str, **fields) -> None:
        key = task_key(kind, task_id)
        owner = (self.redis.hget(key, "owner") or b"").decode()
        pipe = self.redis.pipeline()
        pipe.hset(key, mapping={"status": status, "finished_at": utc_now_iso(), **fields})
        pipe.expire(key, TASK_TTL_S)
        pipe.srem(active_key(kind, owner), task_id)
        pipe.execute()

    def prune_old(self, kind: TaskKind, max_age_s: float = TASK_TTL_S, now_s: float | None = None) -> int:
        """Remove task folders older than ``max_age_s`` (their Redis state has expired), giving their bytes
        back to the key that paid; how many."""
        root = self.data_dir / f"{kind.value}s"
        if not root.is_dir():
            return 0
        now_s = time.time() if now_s is None else now_s
        removed = 0
        for d in root.iterdir():
            try:
                old = is_job_id(d.name) and d.is_dir() and now_s - d.stat().st_mtime > max_age_s
            except OSError:
                continue
            if old:
                self._remove(d)
                removed += 1
        return removed
