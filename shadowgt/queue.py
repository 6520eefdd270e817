"""Jobs on the queue: splitting a job into chunks on RQ, and job state in Redis.

Keys (``{id}`` is a job id, 32 hex digits)::

    shadowgt:job:{id}           hash: status, counters, timestamps, error, request JSON, and
                                "head": the request's location, time and output (small)
    shadowgt:job:{id}:frames    hash: frame index → "status|shadow_pixels|error"
    shadowgt:job:{id}:chunks    set: ids (first frame index) of the chunks that have ended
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
from functools import cached_property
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


def chunks_key(job_id: str) -> str:
    return f"{KEY_PREFIX}:job:{job_id}:chunks"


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


# Count a chunk as ended once, however often it reports (a retried chunk whose first try
# was thought dead but finished): a chunk counted twice would finish its job early.
# KEYS: job hash, ended-chunks set. ARGV: chunk id. 1 for the report that ends the last chunk.
_CHUNK_ENDED = """
if redis.call('SADD', KEYS[2], ARGV[1]) == 0 then return 0 end
local ended = redis.call('HINCRBY', KEYS[1], 'chunks_ended', 1)
local total = tonumber(redis.call('HGET', KEYS[1], 'chunks_total') or '0')
if ended == total then return 1 end
return 0
"""
REQUEST_HEAD = ("location", "time", "output")
"""The parts of a request kept apart in the job hash, so listing and planning never parse a big scene."""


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
    request_text: str | None
    """The validated request as stored (JSON); read with ``with_request``, parsed on first use."""
    head_text: str | None
    owner: str

    @cached_property
    def request(self) -> dict:
        """The whole request (a scene may be megabytes: only what needs all of it asks)."""
        if self.request_text is None:
            raise RuntimeError("this JobState was read without its request (with_request=False)")
        return json.loads(self.request_text)

    @cached_property
    def head(self) -> dict:
        """The request's ``location``, ``time`` and ``output``: what planning and the frame table need."""
        if self.head_text is not None:
            return json.loads(self.head_text)
        return {k: self.request[k] for k in REQUEST_HEAD if k in self.request}  # a job stored before "head"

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
            # Read without its request (a listing): none is parsed, none is shown.
            "request": self.request if self.request_text is not None else None,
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


_STATE_FIELDS = ["status", "frames_total", "frames_done", "frames_failed", "created_at", "finished_at", "error",
                 "head", "owner"]
"""Job hash fields read without the request."""


class JobQueue:
    """Job state in Redis and chunks on RQ: what the API and the workers share."""

    def __init__(self, connection: redis.Redis):
        self.redis = connection
        self.render_queue = Queue(RENDER_QUEUE, connection=connection)
        self.preview_queue = Queue(PREVIEW_QUEUE, connection=connection)
        self._record = connection.register_script(_RECORD_FRAME)
        self._status = connection.register_script(_SET_STATUS)
        self._chunk_ended = connection.register_script(_CHUNK_ENDED)

    # -- creating ---------------------------------------------------------

    def create(self, job_id: str, request_json: dict | str, frames_total: int, *, owner: str = "",
               chunk_frames: int = CHUNK_FRAMES, head: dict | None = None) -> None:
        """Record a job and enqueue its chunks (a job with no frames finishes at once).

        ``request_json`` may be the request's JSON text (serialised once by the caller); then
        ``head`` gives its location, time and output."""
        if head is None:
            head = {k: request_json[k] for k in REQUEST_HEAD if k in request_json}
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
                "request": request_json if isinstance(request_json, str) else json.dumps(request_json),
                "head": json.dumps(head),
                "owner": owner,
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

    def get(self, job_id: str, *, with_request: bool = True) -> JobState:
        """The job's state; ``with_request=False`` leaves the (possibly megabytes of) request in Redis."""
        if not is_job_id(job_id):
            raise JobNotFound(job_id)
        if with_request:
            h = self.redis.hgetall(job_key(job_id))
        else:
            values = self.redis.hmget(job_key(job_id), _STATE_FIELDS)
            h = {k.encode(): v for k, v in zip(_STATE_FIELDS, values) if v is not None}
            if h and b"head" not in h:  # a job stored before "head": its head comes from the request
                h[b"request"] = self.redis.hget(job_key(job_id), "request") or b"{}"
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
            request_text=d.get("request"),
            head_text=d.get("head"),
            owner=d.get("owner", ""),
        )

    def frame_results(self, job_id: str) -> dict[int, tuple[str, int, str, int | None]]:
        raw = self.redis.hgetall(frames_key(job_id))
        return {int(k): decode_frame_result(v) for k, v in raw.items()}

    def recent(self, limit: int = 50, owner: str | None = None) -> list[JobState]:
        ids = [i.decode() for i in self.redis.zrevrange(JOBS_INDEX_KEY, 0, max(limit * 4, limit) - 1)]
        out = []
        for i in ids:
            try:
                st = self.get(i, with_request=False)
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

    def chunk_ended(self, job_id: str, chunk_id: int) -> bool:
        """Count chunk ``chunk_id`` (its first frame index) as ended, once; True for the
        report that ends the job's last chunk, False for any repeat."""
        return self._chunk_ended(keys=[job_key(job_id), chunks_key(job_id)], args=[int(chunk_id)]) == 1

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
