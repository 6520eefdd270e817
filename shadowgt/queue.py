"""Jobs on the queue: splitting a job into chunks on RQ, and job state in Redis.

Keys (``{id}`` is a job id, 32 hex digits)::

    shadowgt:job:{id}           hash: status, counters, timestamps, error, request JSON
    shadowgt:job:{id}:frames    hash: frame index → "status|shadow_pixels|error"
    shadowgt:jobs               sorted set: job ids by creation time

Frame results are recorded by one Lua script that also moves the counters, so
``frames_done`` and ``frames_failed`` count every frame exactly once however
often a retried chunk reports it. The last chunk to end finishes the job.
"""

from __future__ import annotations

import json
import time
import uuid
from dataclasses import dataclass
from datetime import datetime, timezone
from enum import Enum

import redis
from rq import Queue, Retry
from rq.job import Callback

from shadowgt.errors import JobNotFound

RENDER_QUEUE = "shadowgt-render"
PREVIEW_QUEUE = "shadowgt-preview"
CHUNK_FRAMES = 24
"""Frames in one RQ job: small enough that progress moves and work spreads over workers."""
CHUNK_TIMEOUT_S = 3600
"""RQ's limit for one chunk (POV-Ray's own per-process limits are much tighter)."""
CHUNK_RETRIES = 2
"""A failed or abandoned chunk is re-queued at once (a delayed retry would wait on
RQ's scheduler, whose lock a Redis restart can leave held)."""
KEY_PREFIX = "shadowgt"


class JobStatus(str, Enum):
    queued = "queued"
    running = "running"
    finished = "finished"
    failed = "failed"
    canceled = "canceled"


TERMINAL = {JobStatus.finished, JobStatus.failed, JobStatus.canceled}


def job_key(job_id: str) -> str:
    return f"{KEY_PREFIX}:job:{job_id}"


def frames_key(job_id: str) -> str:
    return f"{KEY_PREFIX}:job:{job_id}:frames"


JOBS_INDEX_KEY = f"{KEY_PREFIX}:jobs"


def new_job_id() -> str:
    return uuid.uuid4().hex


def is_job_id(text: str) -> bool:
    return len(text) == 32 and all(c in "0123456789abcdef" for c in text)


def utc_now_iso() -> str:
    return datetime.now(timezone.utc).isoformat(timespec="milliseconds").replace("+00:00", "Z")


# Record one frame's result; move counters only when its status changes.
# KEYS: job hash, frames hash. ARGV: index, status, encoded result.
_RECORD_FRAME = """
local prev = redis.call('HGET', KEYS[2], ARGV[1])
redis.call('HSET', KEYS[2], ARGV[1], ARGV[3])
local was = nil
if prev then was = string.match(prev, '^([^|]*)') end
if was == ARGV[2] then return 0 end
if was == 'done' then redis.call('HINCRBY', KEYS[1], 'frames_done', -1) end
if was == 'failed' then redis.call('HINCRBY', KEYS[1], 'frames_failed', -1) end
if ARGV[2] == 'done' then redis.call('HINCRBY', KEYS[1], 'frames_done', 1) end
if ARGV[2] == 'failed' then redis.call('HINCRBY', KEYS[1], 'frames_failed', 1) end
return 1
"""

# Move a job to a new status unless it already ended. KEYS: job hash. ARGV: status, now, error.
_SET_STATUS = """
local cur = redis.call('HGET', KEYS[1], 'status')
if not cur then return -1 end
if cur == 'finished' or cur == 'failed' or cur == 'canceled' then return 0 end
redis.call('HSET', KEYS[1], 'status', ARGV[1])
if ARGV[1] == 'finished' or ARGV[1] == 'failed' or ARGV[1] == 'canceled' then
  redis.call('HSET', KEYS[1], 'finished_at', ARGV[2])
end
if ARGV[3] ~= '' then redis.call('HSET', KEYS[1], 'error', ARGV[3]) end
return 1
"""


@dataclass
class JobState:
    id: str
    status: JobStatus
    frames_total: int
    frames_done: int
    frames_failed: int
    created_at: str
    finished_at: str | None
    error: str | None
    request: dict
    owner: str
    warnings: list | None = None

    def public(self) -> dict:
        return {
            "id": self.id,
            "status": self.status.value,
            "frames_total": self.frames_total,
            "frames_done": self.frames_done,
            "frames_failed": self.frames_failed,
            "created_at": self.created_at,
            "finished_at": self.finished_at,
            "error": self.error,
            "request": self.request,
            "warnings": self.warnings or [],
        }


def encode_frame_result(status: str, shadow_pixels: int, error: str, reused_from: int | None = None) -> str:
    reused = "" if reused_from is None else str(int(reused_from))
    return f"{status}|{int(shadow_pixels)}|{reused}|{error}"


def decode_frame_result(text: str | bytes) -> tuple[str, int, str, int | None]:
    """(status, shadow_pixels, error, reused_from)."""
    if isinstance(text, bytes):
        text = text.decode()
    status, pixels, reused, error = text.split("|", 3)
    return status, int(pixels), error, (int(reused) if reused else None)


class JobQueue:
    """Job state in Redis and chunks on RQ: what the API and the workers share."""

    def __init__(self, connection: redis.Redis):
        self.redis = connection
        self.render_queue = Queue(RENDER_QUEUE, connection=connection)
        self.preview_queue = Queue(PREVIEW_QUEUE, connection=connection)
        self._record = connection.register_script(_RECORD_FRAME)
        self._status = connection.register_script(_SET_STATUS)

    # -- creating ---------------------------------------------------------

    def create(self, job_id: str, request_json: dict, frames_total: int, *, owner: str = "", chunk_frames: int = CHUNK_FRAMES,
               warnings: list | None = None) -> None:
        """Record a job and enqueue its chunks (a job with no frames finishes at once).

        ``warnings`` (``[{"loc", "msg"}]``, e.g. a time zone that does not match the
        coordinates) are kept with the job and returned by :meth:`get`."""
        chunks = [(a, min(a + chunk_frames, frames_total)) for a in range(0, frames_total, chunk_frames)]
        now = utc_now_iso()
        pipe = self.redis.pipeline()
        pipe.hset(
            job_key(job_id),
            mapping={
                "status": JobStatus.queued.value,
                "frames_total": frames_total,
                "frames_done": 0,
                "frames_failed": 0,
                "chunks_total": len(chunks),
                "chunks_ended": 0,
                "created_at": now,
                "request": json.dumps(request_json),
                "owner": owner,
                "warnings": json.dumps(warnings or []),
            },
        )
        pipe.zadd(JOBS_INDEX_KEY, {job_id: time.time()})
        pipe.execute()
        if not chunks:
            self.set_status(job_id, JobStatus.finished)
            return
        for a, b in chunks:
            self.render_queue.enqueue(
                "worker.jobs.render_chunk",
                job_id,
                a,
                b,
                job_id=f"{job_id}-{a:06d}",
                job_timeout=CHUNK_TIMEOUT_S,
                retry=Retry(max=CHUNK_RETRIES),
                on_failure=Callback("worker.jobs.on_chunk_failure"),
                result_ttl=600,
                failure_ttl=7 * 86400,
            )

    # -- reading ----------------------------------------------------------

    def get(self, job_id: str) -> JobState:
        h = self.redis.hgetall(job_key(job_id)) if is_job_id(job_id) else {}
        if not h:
            raise JobNotFound(job_id)
        d = {k.decode(): v.decode() for k, v in h.items()}
        return JobState(
            id=job_id,
            status=JobStatus(d["status"]),
            frames_total=int(d["frames_total"]),
            frames_done=int(d.get("frames_done", 0)),
            frames_failed=int(d.get("frames_failed", 0)),
            created_at=d["created_at"],
            finished_at=d.get("finished_at"),
            error=d.get("error") or None,
            request=json.loads(d["request"]),
            owner=d.get("owner", ""),
            warnings=json.loads(d.get("warnings") or "[]"),
        )

    def frame_results(self, job_id: str) -> dict[int, tuple[str, int, str, int | None]]:
        raw = self.redis.hgetall(frames_key(job_id))
        return {int(k): decode_frame_result(v) for k, v in raw.items()}

    def recent(self, limit: int = 50, owner: str | None = None) -> list[JobState]:
        ids = [i.decode() for i in self.redis.zrevrange(JOBS_INDEX_KEY, 0, max(limit * 4, limit) - 1)]
        out = []
        for i in ids:
            try:
                st = self.get(i)
            except JobNotFound:
                continue
            if owner is None or st.owner == owner:
                out.append(st)
            if len(out) >= limit:
                break
        return out

    def active_jobs(self, owner: str) -> int:
        """Queued or running jobs of ``owner`` among the most recent ones."""
        return sum(1 for s in self.recent(500, owner=owner) if s.status not in TERMINAL)

    # -- changing ---------------------------------------------------------

    def set_status(self, job_id: str, status: JobStatus, error: str = "") -> bool:
        """Move the job to ``status`` unless it has already ended; True when it moved."""
        return self._status(keys=[job_key(job_id)], args=[status.value, utc_now_iso(), error]) == 1

    def record_frame(self, job_id: str, index: int, status: str, shadow_pixels: int, error: str = "",
                     reused_from: int | None = None) -> None:
        self._record(keys=[job_key(job_id), frames_key(job_id)],
                     args=[index, status, encode_frame_result(status, shadow_pixels, error, reused_from)])

    def chunk_ended(self, job_id: str) -> bool:
        """Count a chunk as ended; True for the last one."""
        pipe = self.redis.pipeline()
        pipe.hincrby(job_key(job_id), "chunks_ended", 1)
        pipe.hget(job_key(job_id), "chunks_total")
        ended, total = pipe.execute()
        return int(ended) >= int(total)

    def cancel(self, job_id: str) -> JobState:
        """Cancel: no further frames are rendered; what is done stays."""
        self.set_status(job_id, JobStatus.canceled)
        state = self.get(job_id)
        for job in self.render_queue.get_jobs():
            if job.id.startswith(job_id + "-"):
                try:
                    job.cancel()
                except Exception:  # already started or gone: the chunk sees the status and stops
                    pass
        return state

    def ping(self) -> bool:
        try:
            return bool(self.redis.ping())
        except redis.RedisError:
            return False
