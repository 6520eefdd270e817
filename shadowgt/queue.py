"""Jobs on the queue: feeding a job's chunks to RQ, and job state in Redis.

Keys (``{id}`` is a job id, 32 hex digits; ``{o}`` an owner tag: the key's digest, or ``open``)::

    shadowgt:job:{id}            hash: status, counters, timestamps, error, request JSON, bytes
    shadowgt:job:{id}:results    string: 13 bytes a frame (status, shadow pixels, reused, bytes)
    shadowgt:job:{id}:errors     hash: frame index → error text (failed frames only)
    shadowgt:job:{id}:feed       string: the next chunk to put on the render queue
    shadowgt:jobs                sorted set: every job id by creation time (the retention sweep)
    shadowgt:owner:{o}:jobs      sorted set: the owner's job ids by creation time (listing)
    shadowgt:owner:{o}:active    set: the owner's queued or running jobs (the active-job limit)
    shadowgt:owner:{o}:bytes     integer: bytes of files the owner's jobs have written (the quota)

Frame results are recorded by one Lua script that also moves the counters and the byte
totals, so ``frames_done``, ``frames_failed`` and the bytes count every frame exactly once
however often a retried chunk reports it. The status script keeps the active set exact: a
job leaves it in the same script that ends it. Chunks are fed lazily: the POST puts
``chunks_ahead`` chunks on the queue, each chunk that ends puts the next one (claiming it
and enqueueing it in one transaction, so no chunk is fed twice or lost); a canceled job is
simply not fed. The last chunk to end finishes the job.
"""

from __future__ import annotations

import json
import struct
import time
import uuid
from dataclasses import dataclass
from datetime import datetime, timezone
from enum import Enum

import numpy as np
import redis
from rq import Queue, Retry
from rq.job import Callback

from shadowgt import settings as cfg
from shadowgt.errors import JobNotFound, ShadowgtError

RENDER_QUEUE = "shadowgt-render"
PREVIEW_QUEUE = "shadowgt-preview"
CHUNK_FRAMES = 24
"""Fewest frames in one RQ job (a short job's chunks): small enough that progress moves and work
spreads over workers."""
CHUNK_FRAMES_MAX = 96
"""Most frames in one RQ job. A chunk's frames are spread over its worker's POV-Ray processes, so a
24-frame chunk gives each of 16 processes one or two frames and pays POV-Ray's start-up for each;
96 gives them six (the urban block: 1.17× the frames/s of 48-frame chunks, within 7 % of 240-frame
ones). Larger chunks would also hold a worker longer while previews wait their turn."""
CHUNKS_SPREAD = 16
"""A job is cut into at least this many chunks when that keeps them at ``CHUNK_FRAMES`` or more, so
that up to this many workers share it."""
CHUNK_TIMEOUT_S = 3600
"""RQ's limit for one chunk (POV-Ray's own per-process limits are much tighter)."""
CHUNK_RETRIES = 2
"""A failed or abandoned chunk is re-queued at once (a delayed retry would wait on
RQ's scheduler, whose lock a Redis restart can leave held)."""
KEY_PREFIX = "shadowgt"
RETENTION_SLACK_S = 2 * 86400
"""Redis keys of an ended job expire this long after its retention, so the sweep (which also
removes the files and gives the bytes back) normally gets there first."""


def chunk_frames_for(frames_total: int) -> int:
    """Frames a chunk of a ``frames_total``-frame job holds: ``frames_total / CHUNKS_SPREAD`` rounded up,
    within ``CHUNK_FRAMES`` … ``CHUNK_FRAMES_MAX``.

    >>> chunk_frames_for(100), chunk_frames_for(1000), chunk_frames_for(17_640)
    (24, 63, 96)
    """
    return int(min(CHUNK_FRAMES_MAX, max(CHUNK_FRAMES, -(-int(frames_total) // CHUNKS_SPREAD))))


class JobStatus(str, Enum):
    queued = "queued"
    running = "running"
    finished = "finished"
    failed = "failed"
    canceled = "canceled"


TERMINAL = {JobStatus.finished, JobStatus.failed, JobStatus.canceled}


def job_key(job_id: str) -> str:
    return f"{KEY_PREFIX}:job:{job_id}"


def results_key(job_id: str) -> str:
    return f"{KEY_PREFIX}:job:{job_id}:results"


def errors_key(job_id: str) -> str:
    return f"{KEY_PREFIX}:job:{job_id}:errors"


def chunks_key(job_id: str) -> str:
    return f"{KEY_PREFIX}:job:{job_id}:chunks"


def feed_key(job_id: str) -> str:
    return f"{KEY_PREFIX}:job:{job_id}:feed"


def owner_tag(owner: str) -> str:
    # Owners are 32 hex digits (a key's digest) or "" for the open service.
    return owner or "open"


def owner_jobs_key(owner: str) -> str:
    return f"{KEY_PREFIX}:owner:{owner_tag(owner)}:jobs"


def owner_active_key(owner: str) -> str:
    return f"{KEY_PREFIX}:owner:{owner_tag(owner)}:active"


def owner_bytes_key(owner: str) -> str:
    return f"{KEY_PREFIX}:owner:{owner_tag(owner)}:bytes"


JOBS_INDEX_KEY = f"{KEY_PREFIX}:jobs"
SWEEP_LOCK_KEY = f"{KEY_PREFIX}:sweep:lock"


def new_job_id() -> str:
    return uuid.uuid4().hex


def is_job_id(text: str) -> bool:
    return len(text) == 32 and all(c in "0123456789abcdef" for c in text)


def utc_now_iso() -> str:
    return datetime.now(timezone.utc).isoformat(timespec="milliseconds").replace("+00:00", "Z")


def chunk_id(job_id: str, first: int) -> str:
    return f"{job_id}-{first:06d}"


class ActiveJobLimit(ShadowgtError):
    """The owner already has ``max_active_jobs_per_key`` queued or running jobs."""

    def __init__(self, active: int, limit: int):
        super().__init__(f"{active} jobs are queued or running for this key; max_active_jobs_per_key is {limit}: "
                         "wait for one to end or cancel one")
        self.active = active
        self.limit = limit


# --- frame results, packed ---------------------------------------------------
RECORD = struct.Struct(">BIII")
"""One frame's result in the results string: status code, shadow pixels, reused_from + 1
(0 = none), bytes of its files. 13 bytes a frame: 13 MB for a million frames."""
RECORD_DTYPE = np.dtype([("status", ">u1"), ("pixels", ">u4"), ("reused", ">u4"), ("bytes", ">u4")])
STATUS_CODES = {"pending": 0, "done": 1, "failed": 2}
STATUS_NAMES = {v: k for k, v in STATUS_CODES.items()}

# Record one frame's result; move counters and byte totals only by what changed.
# KEYS: job hash, results string, errors hash. ARGV: index, status code, packed record, error, bytes.
# A job that is gone (purged) records nothing: a straggling chunk must not bring its keys back.
_RECORD_FRAME = """
if redis.call('EXISTS', KEYS[1]) == 0 then return -1 end
-- A canceled job records nothing more: a frame that ends after the cancel is dropped.
if redis.call('HGET', KEYS[1], 'status') == 'canceled' then return -1 end
local size = %d
local off = tonumber(ARGV[1]) * size
local prev = redis.call('GETRANGE', KEYS[2], off, off + size - 1)
local was, old_bytes = 0, 0
if string.len(prev) == size then
  was = string.byte(prev, 1)
  old_bytes = ((string.byte(prev, 10) * 256 + string.byte(prev, 11)) * 256 + string.byte(prev, 12)) * 256
              + string.byte(prev, 13)
end
redis.call('SETRANGE', KEYS[2], off, ARGV[3])
if ARGV[4] ~= '' then redis.call('HSET', KEYS[3], ARGV[1], ARGV[4]) else redis.call('HDEL', KEYS[3], ARGV[1]) end
local ttl = redis.call('TTL', KEYS[1])
if ttl > 0 then
  redis.call('EXPIRE', KEYS[2], ttl)
  redis.call('EXPIRE', KEYS[3], ttl)
end
local delta = tonumber(ARGV[5]) - old_bytes
if delta ~= 0 then
  redis.call('HINCRBY', KEYS[1], 'bytes', delta)
  local bk = redis.call('HGET', KEYS[1], 'bytes_key')
  if bk then redis.call('INCRBY', bk, delta) end
end
local now = tonumber(ARGV[2])
if was == now then return 0 end
if was == 1 then redis.call('HINCRBY', KEYS[1], 'frames_done', -1) end
if was == 2 then redis.call('HINCRBY', KEYS[1], 'frames_failed', -1) end
if now == 1 then redis.call('HINCRBY', KEYS[1], 'frames_done', 1) end
if now == 2 then redis.call('HINCRBY', KEYS[1], 'frames_failed', 1) end
return 1
""" % RECORD.size

# Move a job to a new status unless it already ended. Ending it takes it out of its owner's
# active set and sets its keys to expire. KEYS: job hash, results, errors, feed.
# ARGV: status, now (ISO), error, now (s since the epoch), expiry (s, 0 = none), job id.
_SET_STATUS = """
local cur = redis.call('HGET', KEYS[1], 'status')
if not cur then return -1 end
if cur == 'finished' or cur == 'failed' or cur == 'canceled' then return 0 end
redis.call('HSET', KEYS[1], 'status', ARGV[1])
if ARGV[1] == 'finished' or ARGV[1] == 'failed' or ARGV[1] == 'canceled' then
  redis.call('HSET', KEYS[1], 'finished_at', ARGV[2], 'finished_ts', ARGV[4])
  local active = redis.call('HGET', KEYS[1], 'active_key')
  if active then redis.call('SREM', active, ARGV[6]) end
  local ttl = tonumber(ARGV[5])
  if ttl > 0 then
    for i = 1, 4 do redis.call('EXPIRE', KEYS[i], ttl) end
  end
end
if ARGV[3] ~= '' then redis.call('HSET', KEYS[1], 'error', ARGV[3]) end
return 1
"""

# Remove a job's state and give its bytes back. KEYS: job hash, results, errors, feed, all-jobs index.
# ARGV: job id.
# Count a chunk as ended once, however often it reports (a retried chunk whose first try
# was thought dead but finished): a chunk counted twice would finish its job early.
# KEYS: job hash, ended-chunks set. ARGV: chunk id. 1 for the report that ends the last chunk.
_CHUNK_ENDED = """
if redis.call('SADD', KEYS[2], ARGV[1]) == 0 then return 0 end
local ended = redis.call('HINCRBY', KEYS[1], 'chunks_ended', 1)
local ttl = redis.call('TTL', KEYS[1])
if ttl > 0 then redis.call('EXPIRE', KEYS[2], ttl) end
local total = tonumber(redis.call('HGET', KEYS[1], 'chunks_total') or '0')
if ended == total then return 1 end
return 0
"""

# A chunk starts rendering: count it, and note when the job's first chunk started. A job that is gone
# records nothing. KEYS: job hash. ARGV: now (ISO). A retried chunk counts again (readers clamp).
_CHUNK_STARTED = """
if redis.call('EXISTS', KEYS[1]) == 0 then return -1 end
redis.call('HINCRBY', KEYS[1], 'chunks_started', 1)
redis.call('HSETNX', KEYS[1], 'started_at', ARGV[1])
return 1
"""

_PURGE = """
local h = redis.call('HMGET', KEYS[1], 'bytes', 'bytes_key', 'active_key', 'jobs_key')
if h[2] then
  local b = tonumber(h[1] or '0') or 0
  if b ~= 0 then redis.call('DECRBY', h[2], b) end
  redis.call('SREM', h[3], ARGV[1])
  redis.call('ZREM', h[4], ARGV[1])
end
redis.call('ZREM', KEYS[5], ARGV[1])
return redis.call('DEL', KEYS[1], KEYS[2], KEYS[3], KEYS[4])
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
    request: dict | None
    """The request; None when read as a summary (listing never parses requests)."""
    owner: str
    bytes_written: int = 0
    created_ts: float = 0.0
    finished_ts: float | None = None
    warnings: list | None = None
    """``[{"loc", "msg", "suggested"}]`` found at submission (a time zone that does not match the place)."""
    activity: dict | None = None
    """What the job's chunks are doing (:func:`chunk_activity`); None when read as a summary."""

    @property
    def head(self) -> dict:
        """The request's ``location``, ``time`` and ``output`` (from the whole request when it was read)."""
        if self.request is None:
            raise RuntimeError("read with JobQueue.meta(job_id): this state was read without its request")
        return {k: self.request[k] for k in ("location", "time", "output") if k in self.request}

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
            **(self.activity or {}),
        }


_SUMMARY_FIELDS = ("status", "frames_total", "frames_done", "frames_failed", "created_at", "finished_at", "error",
                   "owner", "bytes", "created_ts", "finished_ts")


def _state(job_id: str, d: dict, request: dict | None) -> JobState:
    return JobState(
        id=job_id,
        status=JobStatus(d["status"]),
        frames_total=int(d["frames_total"]),
        frames_done=int(d.get("frames_done") or 0),
        frames_failed=int(d.get("frames_failed") or 0),
        created_at=d["created_at"],
        finished_at=d.get("finished_at") or None,
        error=d.get("error") or None,
        request=request,
        owner=d.get("owner") or "",
        bytes_written=int(d.get("bytes") or 0),
        created_ts=float(d.get("created_ts") or 0.0),
        finished_ts=float(d["finished_ts"]) if d.get("finished_ts") else None,
        warnings=json.loads(d.get("warnings") or "[]"),
        activity=chunk_activity(d) if request is not None else None,
    )


def chunk_activity(d: dict) -> dict:
    """A job's chunks from its hash: how many there are, how many are on the queue, rendering and
    done, the frames a chunk holds, and when the first one started (None before)."""
    total = int(d.get("chunks_total") or 0)
    ended = int(d.get("chunks_ended") or 0)
    fed = min(total, int(d.get("_fed") or 0))
    started = int(d.get("chunks_started") or 0)
    running = max(0, min(started - ended, fed - ended))
    return {"chunks_total": total, "chunks_queued": max(0, fed - ended - running), "chunks_running": running,
            "chunks_ended": ended, "chunk_frames": int(d.get("chunk_frames") or 0), "started_at": d.get("started_at") or None}


def encode_frame_result(status: str, shadow_pixels: int, reused_from: int | None = None, nbytes: int = 0) -> bytes:
    """The packed record of one frame (see :data:`RECORD`)."""
    return RECORD.pack(STATUS_CODES[status], int(shadow_pixels), 0 if reused_from is None else int(reused_from) + 1,
                       min(int(nbytes), 2**32 - 1))


@dataclass
class FrameResults:
    """Results of frames ``first…``: arrays of shape ``(N,)``, pending frames with status 0."""

    first: int
    status: np.ndarray
    shadow_pixels: np.ndarray
    reused_from: np.ndarray
    """-1 where the frame was rendered (not reused)."""
    bytes: np.ndarray
    errors: dict[int, str]

    def status_name(self, i: int) -> str:
        return STATUS_NAMES.get(int(self.status[i - self.first]), "pending")


class JobStateReader:
    """Reading job state: one job's status and frame results, an owner's jobs and totals.

    Needs ``self.redis`` (the connection) and, for a job's chunk activity, ``fed_chunks`` (:class:`ChunkFeeder`).
    """

    def get(self, job_id: str, *, with_request: bool = True) -> JobState:
        """The job's state; ``with_request=False`` is :meth:`summary` (the request stays in Redis)."""
        if not with_request:
            return self.summary(job_id)
        h = self.redis.hgetall(job_key(job_id)) if is_job_id(job_id) else {}
        if not h:
            raise JobNotFound(job_id)
        d = {k.decode(): v.decode() for k, v in h.items()}
        d["_fed"] = self.fed_chunks(job_id)
        return _state(job_id, d, json.loads(d["request"]))

    def summary(self, job_id: str) -> JobState:
        """The job without its request (no request is read or parsed)."""
        vals = self.redis.hmget(job_key(job_id), _SUMMARY_FIELDS) if is_job_id(job_id) else [None]
        if vals[0] is None:
            raise JobNotFound(job_id)
        return _state(job_id, {k: (v.decode() if v is not None else None) for k, v in zip(_SUMMARY_FIELDS, vals)},
                      None)

    def meta(self, job_id: str) -> dict:
        """The request's ``location``, ``time`` and ``output`` sections (small, unlike the scene)."""
        raw = self.redis.hget(job_key(job_id), "meta")
        if raw is None:
            return {k: self.get(job_id).request.get(k) for k in ("location", "time", "output")}
        return json.loads(raw)

    def status(self, job_id: str) -> JobStatus | None:
        """The job's status alone (None when there is no such job): cheap enough to poll."""
        s = self.redis.hget(job_key(job_id), "status")
        return JobStatus(s.decode()) if s else None

    def frame_arrays(self, job_id: str, first: int = 0, stop: int | None = None) -> FrameResults:
        """Results of frames ``first…stop - 1`` (to the job's last frame when ``stop`` is None),
        read with one GETRANGE: a page costs its own size, not the job's."""
        if stop is None:
            stop = int(self.redis.hget(job_key(job_id), "frames_total") or 0)
        n = max(0, stop - first)
        raw = self.redis.getrange(results_key(job_id), first * RECORD.size, stop * RECORD.size - 1) if n else b""
        recs = np.zeros(n, dtype=RECORD_DTYPE)
        got = len(raw) // RECORD.size
        if got:
            recs[:got] = np.frombuffer(raw[: got * RECORD.size], dtype=RECORD_DTYPE)
        failed = np.flatnonzero(recs["status"] == STATUS_CODES["failed"]) + first
        errors: dict[int, str] = {}
        if failed.size:
            vals = self.redis.hmget(errors_key(job_id), [int(i) for i in failed])
            errors = {int(i): (v.decode() if v else "") for i, v in zip(failed, vals)}
        return FrameResults(first, recs["status"].astype(np.uint8), recs["pixels"].astype(np.int64),
                            recs["reused"].astype(np.int64) - 1, recs["bytes"].astype(np.int64), errors)

    def frame_results(self, job_id: str, first: int = 0, stop: int | None = None
                      ) -> dict[int, tuple[str, int, str, int | None]]:
        """{index: (status, shadow_pixels, error, reused_from)} of the frames in the range that have a result."""
        fr = self.frame_arrays(job_id, first, stop)
        out = {}
        for k in np.flatnonzero(fr.status):
            i = first + int(k)
            reused = int(fr.reused_from[k])
            out[i] = (STATUS_NAMES[int(fr.status[k])], int(fr.shadow_pixels[k]), fr.errors.get(i, ""),
                      None if reused < 0 else reused)
        return out

    def recent(self, limit: int = 50, owner: str | None = None) -> list[JobState]:
        """The owner's newest jobs, newest first, from the owner's own index (exact at any number
        of jobs of other keys); every job's when ``owner`` is None. Requests are not read."""
        index = JOBS_INDEX_KEY if owner is None else owner_jobs_key(owner)
        out: list[JobState] = []
        start = 0
        while len(out) < limit:
            ids = [i.decode() for i in self.redis.zrevrange(index, start, start + limit - 1)]
            if not ids:
                break
            start += len(ids)
            pipe = self.redis.pipeline(transaction=False)
            for i in ids:
                pipe.hmget(job_key(i), _SUMMARY_FIELDS)
            gone = []
            for i, vals in zip(ids, pipe.execute()):
                if vals[0] is None:  # expired or purged: drop it from the index
                    gone.append(i)
                    continue
                out.append(_state(i, {k: (v.decode() if v is not None else None)
                                      for k, v in zip(_SUMMARY_FIELDS, vals)}, None))
                if len(out) >= limit:
                    break
            if gone:
                self.redis.zrem(index, *gone)
                start -= len(gone)
        return out

    def active_jobs(self, owner: str) -> int:
        """Queued or running jobs of ``owner``: exact, kept by the status script."""
        return int(self.redis.scard(owner_active_key(owner)))

    def bytes_used(self, owner: str) -> int:
        """Bytes of files the owner's jobs have written and not purged."""
        return int(self.redis.get(owner_bytes_key(owner)) or 0)

    def ended_before(self, before_ts: float, limit: int = 1000) -> list[str]:
        """Ids of jobs created before ``before_ts`` (s since the epoch), oldest first: the sweep's candidates."""
        return [i.decode() for i in self.redis.zrangebyscore(JOBS_INDEX_KEY, "-inf", before_ts, start=0, num=limit)]


class JobStateWriter:
    """Changing job state through the Lua scripts: status, frame results and their counters,
    ended chunks, cancel and purge.

    Needs ``self.redis`` and the registered scripts ``_status``, ``_record``, ``_chunk_ended`` and
    ``_purge`` (:class:`JobQueue` sets them up); ``cancel`` answers through ``get``.
    """

    def set_status(self, job_id: str, status: JobStatus, error: str = "") -> bool:
        """Move the job to ``status`` unless it has already ended; True when it moved."""
        ttl = 0
        if status in TERMINAL:
            retention = float(self.redis.hget(job_key(job_id), "retention_s") or 0)
            ttl = int(retention + RETENTION_SLACK_S) if retention > 0 else 0
        return self._status(keys=[job_key(job_id), results_key(job_id), errors_key(job_id), feed_key(job_id)],
                            args=[status.value, utc_now_iso(), error, repr(time.time()), ttl, job_id]) == 1

    def record_frame(self, job_id: str, index: int, status: str, shadow_pixels: int, error: str = "",
                     reused_from: int | None = None, nbytes: int = 0) -> bool:
        """Record one frame's result and the bytes of its files; False when the job is gone."""
        return self._record(keys=[job_key(job_id), results_key(job_id), errors_key(job_id)],
                            args=[index, STATUS_CODES[status], encode_frame_result(status, shadow_pixels, reused_from,
                                                                                 nbytes),
                                  error, int(nbytes)]) != -1

    def chunk_started(self, job_id: str) -> None:
        """A chunk of the job began rendering (its activity: ``chunks_running``, ``started_at``)."""
        self._chunk_started(keys=[job_key(job_id)], args=[utc_now_iso()])

    def chunk_ended(self, job_id: str, chunk_id: int) -> bool:
        """Count chunk ``chunk_id`` (its first frame index) as ended, once; True for the
        report that ends the job's last chunk, False for any repeat."""
        return self._chunk_ended(keys=[job_key(job_id), chunks_key(job_id)], args=[int(chunk_id)]) == 1

    def cancel(self, job_id: str) -> JobState:
        """Cancel: no further frames are rendered; what is done stays.

        Nothing is scanned: the job's chunks still on the queue see the status and skip, and
        the chunks not yet fed are never fed.
        """
        self.set_status(job_id, JobStatus.canceled)
        return self.get(job_id)

    def purge_state(self, job_id: str) -> bool:
        """Remove the job's Redis state (cancel it first) and give its bytes back to its owner."""
        gone = self._purge(keys=[job_key(job_id), results_key(job_id), errors_key(job_id), feed_key(job_id),
                                 JOBS_INDEX_KEY], args=[job_id]) > 0
        self.redis.delete(chunks_key(job_id))
        return gone


class ChunkFeeder:
    """Creating jobs and feeding their chunks to RQ (and the sweep and file removal on the same queue).

    Needs ``self.redis``, ``self.render_queue``, ``self.chunks_ahead`` and ``set_status``.
    """

    def create(self, job_id: str, request_json: dict, frames_total: int, *, owner: str = "",
               chunk_frames: int | None = None, max_active: int | None = None, quota_bytes: int = 0,
               retention_s: float = 0.0, warnings: list | None = None) -> None:
        """Record a job and put its first chunks on the queue (a job with no frames finishes at once).

        With ``max_active`` the owner's active jobs are counted and the job added in one
        transaction, so concurrent POSTs cannot pass the limit together.

        Raises
        ------
        ActiveJobLimit
            When the owner already has ``max_active`` queued or running jobs.
        """
        chunk_frames = int(chunk_frames or chunk_frames_for(frames_total))
        n_chunks = -(-frames_total // chunk_frames)
        first_feed = min(n_chunks, self.chunks_ahead)
        now_ts = time.time()
        mapping = {
            "status": JobStatus.queued.value,
            "frames_total": frames_total,
            "frames_done": 0,
            "frames_failed": 0,
            "chunks_total": n_chunks,
            "chunks_ended": 0,
            "chunk_frames": chunk_frames,
            "created_at": utc_now_iso(),
            "created_ts": repr(now_ts),
            "request": json.dumps(request_json),
            # What paging the frame table needs, so a page never reads or parses the whole request.
            "meta": json.dumps({**{k: request_json.get(k) for k in ("location", "time", "output")},
                                "linke_turbidity": ((request_json.get("scene") or {}).get("lighting") or {})
                                .get("linke_turbidity")}),
            "owner": owner,
            "bytes": 0,
            "quota_bytes": int(quota_bytes),
            "retention_s": repr(float(retention_s)),
            "active_key": owner_active_key(owner),
            "jobs_key": owner_jobs_key(owner),
            "bytes_key": owner_bytes_key(owner),
            "warnings": json.dumps(warnings or []),
        }
        active_key = owner_active_key(owner)
        with self.redis.pipeline() as pipe:
            while True:
                try:
                    pipe.watch(active_key)
                    if max_active is not None:
                        active = pipe.scard(active_key)
                        if active >= max_active:
                            raise ActiveJobLimit(active, max_active)
                    pipe.multi()
                    pipe.hset(job_key(job_id), mapping=mapping)
                    pipe.zadd(JOBS_INDEX_KEY, {job_id: now_ts})
                    pipe.zadd(owner_jobs_key(owner), {job_id: now_ts})
                    if n_chunks:
                        pipe.sadd(active_key, job_id)
                    pipe.set(feed_key(job_id), first_feed)
                    self._enqueue_chunks(pipe, job_id, 0, first_feed, chunk_frames, frames_total)
                    pipe.execute()
                    break
                except redis.WatchError:
                    continue
        if not n_chunks:
            self.set_status(job_id, JobStatus.finished)

    def _enqueue_chunks(self, pipe, job_id: str, a: int, b: int, chunk_frames: int, frames_total: int) -> None:
        """Put chunks ``a…b - 1`` on the render queue, inside ``pipe``'s transaction."""
        if b <= a:
            return
        datas = []
        for c in range(a, b):
            first = c * chunk_frames
            stop = min(first + chunk_frames, frames_total)
            datas.append(Queue.prepare_data(
                "worker.jobs.render_chunk",
                args=(job_id, first, stop),
                job_id=chunk_id(job_id, first),
                timeout=CHUNK_TIMEOUT_S,
                retry=Retry(max=CHUNK_RETRIES),
                on_failure=Callback("worker.jobs.on_chunk_failure"),
                result_ttl=600,
                failure_ttl=7 * 86400,
            ))
        self.render_queue.enqueue_many(datas, pipeline=pipe)

    def feed(self, job_id: str, count: int = 1) -> int:
        """Put up to ``count`` more of the job's chunks on the queue (none once it has ended);
        the number fed. Claiming them and enqueueing them is one transaction."""
        with self.redis.pipeline() as pipe:
            while True:
                try:
                    pipe.watch(feed_key(job_id))
                    nxt = pipe.get(feed_key(job_id))
                    status, total, chunk_frames, frames_total = pipe.hmget(
                        job_key(job_id), "status", "chunks_total", "chunk_frames", "frames_total")
                    if nxt is None or status is None or JobStatus(status.decode()) in TERMINAL:
                        pipe.unwatch()
                        return 0
                    a, total = int(nxt), int(total)
                    b = min(total, a + count)
                    if b <= a:
                        pipe.unwatch()
                        return 0
                    pipe.multi()
                    pipe.set(feed_key(job_id), b)
                    self._enqueue_chunks(pipe, job_id, a, b, int(chunk_frames or CHUNK_FRAMES), int(frames_total))
                    pipe.execute()
                    return b - a
                except redis.WatchError:
                    continue

    def schedule_sweep(self, interval_s: float) -> bool:
        """Put a retention sweep (``worker.jobs.sweep``) at the front of the render queue unless one
        was put there within ``interval_s``; True when this call did."""
        if self.redis.set(SWEEP_LOCK_KEY, 1, nx=True, ex=max(1, int(interval_s))):
            self.render_queue.enqueue("worker.jobs.sweep", job_timeout=CHUNK_TIMEOUT_S, result_ttl=600, at_front=True)
            return True
        return False

    def remove_files_later(self, job_id: str) -> None:
        """Have a worker remove a purged job's folder (the API does no heavy file work)."""
        self.render_queue.enqueue("worker.jobs.remove_job_files", job_id, job_timeout=CHUNK_TIMEOUT_S,
                                  result_ttl=600, at_front=True)

    def fed_chunks(self, job_id: str) -> int:
        """How many of the job's chunks have been put on the queue so far."""
        return int(self.redis.get(feed_key(job_id)) or 0)


class JobQueue(ChunkFeeder, JobStateWriter, JobStateReader):
    """Job state in Redis and chunks on RQ: what the API and the workers share.

    One connection, the render and preview queues and the registered scripts; the methods come
    from :class:`ChunkFeeder` (creating, feeding), :class:`JobStateWriter` (status, frames,
    counters) and :class:`JobStateReader` (state, results, listings).
    """

    def __init__(self, connection: redis.Redis, *, chunks_ahead: int = cfg.CHUNKS_AHEAD):
        self.redis = connection
        self.chunks_ahead = chunks_ahead
        self.render_queue = Queue(RENDER_QUEUE, connection=connection)
        self.preview_queue = Queue(PREVIEW_QUEUE, connection=connection)
        self._record = connection.register_script(_RECORD_FRAME)
        self._status = connection.register_script(_SET_STATUS)
        self._purge = connection.register_script(_PURGE)
        self._chunk_ended = connection.register_script(_CHUNK_ENDED)
        self._chunk_started = connection.register_script(_CHUNK_STARTED)

    def ping(self) -> bool:
        try:
            return bool(self.redis.ping())
        except redis.RedisError:
            return False
