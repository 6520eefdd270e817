"""RQ entry points: render one chunk of a job's frames; render a preview frame.

A chunk reads the job's validated request from the data directory, plans the
job's frames again (planning is deterministic and fast), renders the frames of
its slice that are not yet done, and records each result in Redis as it ends.
A retried chunk therefore skips what an earlier try finished and overwrites
what it half-wrote. The chunk that ends last writes ``frames.csv`` and
finishes the job.
"""

from __future__ import annotations

import json
import logging

import redis
from rq import get_current_job

from shadowgt.errors import RenderCanceled, StorageError
from shadowgt.models import JobRequest
from shadowgt.queue import JobQueue, JobStatus
from shadowgt.settings import get_settings
from shadowgt.store import DataDir, FileKind
from shadowgt.pipeline import FRAME_TABLE_COLUMNS, FrameRenderer, FrameResult, FrameStatus, frame_table_rows
from shadowgt.plan import plan_frames
from shadowgt.povray import PovrayRunner
from worker.cancel import CancelWatch

log = logging.getLogger("shadowgt.worker")


def _queue() -> JobQueue:
    job = get_current_job()
    conn = job.connection if job is not None else redis.Redis.from_url(get_settings().redis_url)
    return JobQueue(conn)


def _renderer(job_id: str, request: JobRequest, plan, cancel=None) -> FrameRenderer:
    s = get_settings()
    store = DataDir(s.data_dir).job_store(job_id)
    runner = PovrayRunner(povray=s.povray, timeout_s=s.povray_timeout_s, sandbox=s.sandbox, cancel=cancel)
    return FrameRenderer(request, plan, store, runner=runner, processes=s.render_processes)


def load_job_request(job_id: str) -> JobRequest:
    store = DataDir(get_settings().data_dir).job_store(job_id)
    return JobRequest.model_validate(json.loads(store.request_path.read_text(encoding="utf-8")))


def render_chunk(job_id: str, first: int, stop: int) -> dict:
    """Render frames ``first`` to ``stop - 1`` of job ``job_id``."""
    q = _queue()
    state = q.get(job_id)
    if state.status in (JobStatus.canceled, JobStatus.failed):
        _end_chunk(q, job_id)
        return {"skipped": True}
    q.set_status(job_id, JobStatus.running)
    request = load_job_request(job_id)
    plan = plan_frames(request)
    watch = CancelWatch(q.redis, job_id)
    renderer = _renderer(job_id, request, plan, cancel=watch.event)
    done = q.frame_results(job_id)
    todo = [
        i for i in range(first, stop)
        if not (done.get(i, ("",))[0] == FrameStatus.done.value and renderer.store.has_frame_file(FileKind.mask, i))
    ]

    def on_result(r: FrameResult) -> None:
        q.record_frame(job_id, r.index, r.status.value, r.shadow_pixels, r.error, r.reused_from)

    def should_stop() -> bool:
        return q.get(job_id).status in (JobStatus.canceled, JobStatus.failed)

    try:
        with watch:
            renderer.render(todo, on_result=on_result, should_stop=should_stop)
    except RenderCanceled:
        pass  # canceled (or failed elsewhere) while rendering: POV-Ray is already gone
    except StorageError as e:
        # A full disk or an unwritable data directory will not get better on retry.
        q.set_status(job_id, JobStatus.failed, f"storage: {e}")
        _end_chunk(q, job_id)
        return {"failed": str(e)}
    _end_chunk(q, job_id)
    return {"frames": len(todo)}


def _end_chunk(q: JobQueue, job_id: str) -> None:
    if q.chunk_ended(job_id):
        finish_job(q, job_id)


def finish_job(q: JobQueue, job_id: str) -> None:
    """Write the frame table and set the job's final status."""
    state = q.get(job_id)
    try:
        request = load_job_request(job_id)
        plan = plan_frames(request)
        results = {
            i: FrameResult(i, FrameStatus(s), px, err, reused) for i, (s, px, err, reused) in q.frame_results(job_id).items()
        }
        store = DataDir(get_settings().data_dir).job_store(job_id)
        store.write_frames_csv(FRAME_TABLE_COLUMNS, frame_table_rows(plan, results))
    except (OSError, StorageError) as e:
        q.set_status(job_id, JobStatus.failed, f"storage: cannot write frames.csv: {e}")
        return
    state = q.get(job_id)
    if state.status in (JobStatus.canceled, JobStatus.failed):
        return
    if state.frames_total and state.frames_failed == state.frames_total:
        first = next((r.error for r in results.values() if r.error), "every frame failed")
        q.set_status(job_id, JobStatus.failed, f"every frame failed; first error: {first}")
    elif state.frames_done + state.frames_failed < state.frames_total:
        missing = state.frames_total - state.frames_done - state.frames_failed
        q.set_status(job_id, JobStatus.failed, f"{missing} frames were never rendered")
    else:
        q.set_status(job_id, JobStatus.finished)


def on_chunk_failure(job, connection, exc_type, exc_value, traceback) -> None:
    """RQ failure callback: once a chunk has no retries left, the job cannot finish."""
    if job.retries_left:
        return
    job_id = job.args[0]
    q = JobQueue(connection)
    q.set_status(job_id, JobStatus.failed, f"chunk {job.args[1]}-{job.args[2] - 1} failed: {exc_type.__name__}: {exc_value}")
    _end_chunk(q, job_id)
