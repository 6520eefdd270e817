"""RQ entry points: render one chunk of a job's frames; keep the data directory bounded.

A chunk reads the job's validated request from the data directory, plans only its own
frames from the job's stored instants (:mod:`shadowgt.timeline`), renders those not yet
done, and records each result (with the bytes of its files) in Redis as it ends. A retried
chunk therefore skips what an earlier try finished and overwrites what it half-wrote. Each
chunk that ends feeds the job's next chunk to the queue; the chunk that ends last writes
``frames.csv`` and finishes the job.

A chunk stops (between batches) when its job is canceled, failed or purged, when its key's
byte quota is used up, or when the data directory is nearly full; the last two fail the job
with the reason. ``sweep`` purges jobs past their retention and folders left without a job,
releases asset claims past theirs and removes expired calibrations and evaluations.
"""

from __future__ import annotations

import functools
import json
import logging
import shutil
import time
from pathlib import Path

import redis
from rq import get_current_job

from shadowgt import asset_claims
from shadowgt import settings as cfg
from shadowgt.assets import AssetStore
from shadowgt.errors import JobNotFound, RenderCanceled, StorageError
from shadowgt.daylight import sequence_exposure
from shadowgt.request import JobRequest, LightingModel
from shadowgt.queue import TERMINAL, JobQueue, JobStatus, errors_key, job_key
from shadowgt.settings import get_settings
from shadowgt.store import DataDir, FileKind, FrameStore
from shadowgt.pipeline import FRAME_TABLE_COLUMNS, FrameRenderer, FrameResult, FrameStatus
from shadowgt import truth
from shadowgt.overlay import footage_key
from shadowgt.povray import PovrayRunner
from shadowgt.task import TaskKind, TaskStore
from shadowgt.timeline import Timeline, table_rows
from shadowgt.footage.overlays import video_key
from shadowgt.footage.store import FootageStore
from shadowgt.request import TimeFootage
from worker.cancel import CancelWatch
from worker.footage_timed import enqueue_video

log = logging.getLogger("shadowgt.worker")


def _queue() -> JobQueue:
    job = get_current_job()
    conn = job.connection if job is not None else redis.Redis.from_url(get_settings().redis_url)
    return JobQueue(conn, chunks_ahead=get_settings().chunks_ahead)


def _renderer(job_id: str, request: JobRequest, plan, cancel=None) -> FrameRenderer:
    s = get_settings()
    store = DataDir(s.data_dir).job_store(job_id)
    runner = PovrayRunner(povray=s.povray, timeout_s=s.povray_timeout_s, sandbox=s.sandbox, cancel=cancel)
    exposure = None
    if request.scene.lighting.model is LightingModel.clear_sky:
        exposure = _sequence_exposure(job_id, store, request)
    return FrameRenderer(request, plan, store, runner=runner, processes=s.render_processes,
                         frames_per_process=s.frames_per_process, suns_per_frame=s.mask_suns_per_frame,
                         exposure=exposure)


@functools.lru_cache(maxsize=16)
def _exposure_of(job_id: str, request_text: str) -> float:
    request = JobRequest.model_validate_json(request_text)
    store = DataDir(get_settings().data_dir).job_store(job_id)
    timeline = Timeline(store, request.location, request)
    whole = timeline.plan_slice(0, len(timeline)).plan
    irr = whole.irradiance
    return sequence_exposure(irr["dni_w_m2"].to_numpy(), irr["dhi_w_m2"].to_numpy(), whole.sun_apparent_elevation_deg)


def _sequence_exposure(job_id: str, store: FrameStore, request: JobRequest) -> float:
    """One exposure for the whole sequence (every chunk lights its frames alike), cached per job."""
    return _exposure_of(job_id, request.model_dump_json())


def load_job_request(job_id: str) -> JobRequest:
    store = DataDir(get_settings().data_dir).job_store(job_id)
    return JobRequest.model_validate(json.loads(store.request_path.read_text(encoding="utf-8")))


def frame_bytes(store: FrameStore, index: int) -> int:
    """Bytes of every file frame ``index`` has in ``store`` that counts to the quota (mask, images, attached mask)."""
    total = 0
    for path in [f.path(store, index) for f in truth.frame_files() if f.counts_to_quota]:
        try:
            total += path.stat().st_size
        except FileNotFoundError:
            pass
    return total


def storage_stop_reason(q: JobQueue, job_id: str, data_dir: Path) -> str | None:
    """Why the job must stop writing (its key's quota, a nearly full disk), or None."""
    owner, quota = q.redis.hmget(job_key(job_id), "owner", "quota_bytes")
    quota = int(quota or 0)
    if quota:
        used = q.bytes_used((owner or b"").decode())
        if used >= quota:
            return (f"quota: this key's jobs have written {used} bytes, quota_bytes_per_key is {quota}: "
                    "purge jobs (DELETE /v1/jobs/{id}?purge=true) to free space")
    min_free = get_settings().min_free_disk_bytes
    if min_free:
        try:
            free = shutil.disk_usage(data_dir).free
        except OSError:
            return None
        if free < min_free:
            return f"storage: the data directory has {free} bytes free, less than min_free_disk_bytes {min_free}"
    return None


def render_chunk(job_id: str, first: int, stop: int) -> dict:
    """Render frames ``first`` to ``stop - 1`` of job ``job_id``."""
    q = _queue()
    status = q.status(job_id)
    if status is None:  # purged: nothing to record, nothing to feed
        return {"skipped": True}
    if status in (JobStatus.canceled, JobStatus.failed):
        _end_chunk(q, job_id, first)
        return {"skipped": True}
    q.set_status(job_id, JobStatus.running)
    q.chunk_started(job_id)
    maybe_sweep(q)
    settings = get_settings()
    request = load_job_request(job_id)
    store = DataDir(settings.data_dir).job_store(job_id)
    timeline = Timeline(store, request.location, request)
    plan = timeline.plan_slice(first, stop)
    watch = CancelWatch(q.redis, job_id)
    renderer = _renderer(job_id, request, plan, cancel=watch.event)
    done = q.frame_results(job_id, first, stop)
    todo = [
        i for i in range(first, stop)
        if not (done.get(i, ("",))[0] == FrameStatus.done.value and renderer.store.has_frame_file(FileKind.mask, i))
    ]

    def on_result(r: FrameResult) -> None:
        q.record_frame(job_id, r.index, r.status.value, r.shadow_pixels, r.error, r.reused_from,
                       nbytes=frame_bytes(store, r.index))

    def should_stop() -> bool:
        st = q.status(job_id)
        if st is None or st in (JobStatus.canceled, JobStatus.failed):
            return True
        reason = storage_stop_reason(q, job_id, settings.data_dir)
        if reason:
            q.set_status(job_id, JobStatus.failed, reason)
            return True
        return False

    try:
        if not should_stop():
            with watch:
                renderer.render(todo, on_result=on_result, should_stop=should_stop)
    except RenderCanceled:
        pass  # canceled (or failed elsewhere) while rendering: POV-Ray is already gone
    except StorageError as e:
        # A full disk or an unwritable data directory will not get better on retry.
        q.set_status(job_id, JobStatus.failed, f"storage: {e}")
        _end_chunk(q, job_id, first)
        return {"failed": str(e)}
    _end_chunk(q, job_id, first)
    return {"frames": len(todo)}


def _end_chunk(q: JobQueue, job_id: str, first: int) -> None:
    if q.status(job_id) is None:  # purged meanwhile
        return
    q.feed(job_id, 1)  # this chunk's place on the queue goes to the job's next chunk
    if q.chunk_ended(job_id, first):  # counted once per chunk, however often it reports
        finish_job(q, job_id)


def finish_job(q: JobQueue, job_id: str) -> None:
    """Write the frame table and set the job's final status."""
    try:
        request = load_job_request(job_id)
        store = DataDir(get_settings().data_dir).job_store(job_id)
        timeline = Timeline(store, request.location, request)

        def rows():
            for a, b in timeline.blocks():
                fr = q.frame_arrays(job_id, a, b)
                yield from table_rows(timeline.rows(a, b), fr.status, fr.shadow_pixels, fr.reused_from, fr.errors)

        store.write_frames_csv(FRAME_TABLE_COLUMNS, rows())
        if any(kind.job_files for kind in truth.active_kinds(request.output)):
            total = len(timeline)
            fr = q.frame_arrays(job_id, 0, total)
            truth.write_job_files(store, request, timeline.plan_slice(0, total), (fr.status == 1).nonzero()[0].tolist())
    except (OSError, StorageError) as e:
        q.set_status(job_id, JobStatus.failed, f"storage: cannot write frames.csv: {e}")
        return
    state = q.summary(job_id)
    if state.status in (JobStatus.canceled, JobStatus.failed):
        return
    if state.frames_total and state.frames_failed == state.frames_total:
        errors = q.redis.hgetall(errors_key(job_id))
        first = min(((int(k), v.decode()) for k, v in errors.items() if v), default=(0, "every frame failed"))[1]
        q.set_status(job_id, JobStatus.failed, f"every frame failed; first error: {first}")
    elif state.frames_done + state.frames_failed < state.frames_total:
        missing = state.frames_total - state.frames_done - state.frames_failed
        q.set_status(job_id, JobStatus.failed, f"{missing} frames were never rendered")
    else:
        q.set_status(job_id, JobStatus.finished)
    if timeline.footage_timed and isinstance(request.time, TimeFootage):
        footage = FootageStore(q.redis, get_settings().data_dir)
        footage.touch(request.time.footage)  # its retention counts from the job's end
        if q.status(job_id) is JobStatus.finished:
            enqueue_video(q, job_id)


def on_chunk_failure(job, connection, exc_type, exc_value, traceback) -> None:
    """RQ failure callback: once a chunk has no retries left, the job cannot finish."""
    if job.retries_left:
        return
    job_id = job.args[0]
    q = JobQueue(connection, chunks_ahead=get_settings().chunks_ahead)
    q.set_status(job_id, JobStatus.failed, f"chunk {job.args[1]}-{job.args[2] - 1} failed: {exc_type.__name__}: {exc_value}")
    _end_chunk(q, job_id, job.args[1])


# --- keeping the data directory bounded ----------------------------------------------------

def maybe_sweep(q: JobQueue) -> bool:
    """Put a retention sweep on the queue unless one was put there within the sweep interval."""
    s = get_settings()
    return bool(s.retention_days or s.asset_retention_days) and q.schedule_sweep(s.sweep_interval_s)


def remove_job_files(job_id: str, connection: redis.Redis | None = None) -> bool:
    """Remove a purged job's folder and its footage state (RQ runs it for ``DELETE …?purge=true``).
    The footage's bytes went back with the job's (the purge script)."""
    store = DataDir(get_settings().data_dir).job_store(job_id)
    existed = store.root.exists()
    shutil.rmtree(store.root, ignore_errors=True)
    (connection or _queue().redis).delete(footage_key(job_id), video_key(job_id))
    return existed


def purge_job(q: JobQueue, job_id: str) -> None:
    """Cancel, forget the job's state (its bytes go back to its key), remove its files."""
    q.set_status(job_id, JobStatus.canceled)
    q.purge_state(job_id)
    remove_job_files(job_id, q.redis)


def sweep_assets(q: JobQueue, now_s: float) -> int:
    """Release the asset claims unused for ``asset_retention_days`` (their bytes go back to the key), except
    those a queued or running job of the key uses (kept, and touched, while it runs); remove the assets
    no key claims any more. How many claims went."""
    s = get_settings()
    expired: dict[str, set[str]] = {}
    for owner, asset_id in asset_claims.expired(q.redis, now_s - s.asset_retention_days * 86400):
        expired.setdefault(owner, set()).add(asset_id)
    store = AssetStore.in_data_dir(s.data_dir)
    released = 0
    for owner, ids in expired.items():
        busy = asset_claims.used_by_active_jobs(q.redis, owner, ids, s.data_dir)
        asset_claims.touch(q.redis, owner, busy, now_s)
        for asset_id in sorted(ids - busy):
            asset_claims.release(q.redis, owner, asset_id)
            store.release(asset_id, owner)
            released += 1
    return released


def sweep_footage(q: JobQueue, now_s: float) -> int:
    """Remove footage inputs unused for ``retention_days`` (their bytes go back to the key), except those
    a queued or running job uses (kept, and touched); and upload folders a crash left. How many went."""
    s = get_settings()
    store = FootageStore(q.redis, s.data_dir)
    removed = 0
    if s.retention_days:
        for footage_id in store.unused_since(now_s - s.retention_days * 86400):
            if any(q.status(j) in (JobStatus.queued, JobStatus.running) for j in store.users(footage_id)):
                store.touch(footage_id)
                continue
            removed += store.remove(footage_id)
    for folder in store.orphans(cfg.ORPHAN_GRACE_S, now_s):
        shutil.rmtree(folder, ignore_errors=True)
    return removed


def sweep(now_s: float | None = None) -> dict:
    """Purge ended jobs older than the retention, and job folders that have no job (left by
    a purge that a running chunk outlived) once they are ``ORPHAN_GRACE_S`` old; release expired
    asset claims (:func:`sweep_assets`); remove calibrations' and evaluations' folders past their
    TTL, giving their bytes back; remove footage unused for the retention (:func:`sweep_footage`)."""
    s = get_settings()
    q = _queue()
    now_s = time.time() if now_s is None else now_s
    purged = orphans = assets = 0
    if s.asset_retention_days:
        assets = sweep_assets(q, now_s)
    tasks = TaskStore(q.redis, s.data_dir)
    pruned = sum(tasks.prune_old(kind) for kind in TaskKind)
    footage = sweep_footage(q, now_s)
    if s.retention_days:
        cutoff = now_s - s.retention_days * 86400
        for job_id in q.ended_before(cutoff, limit=100_000):
            try:
                st = q.summary(job_id)
            except JobNotFound:  # its keys expired: the index entry and any files go
                q.purge_state(job_id)
                remove_job_files(job_id)
                purged += 1
                continue
            if st.status in TERMINAL and (st.finished_ts or st.created_ts) < cutoff:
                purge_job(q, job_id)
                purged += 1
    jobs_dir = Path(s.data_dir) / "jobs"
    if jobs_dir.is_dir():
        for folder in jobs_dir.iterdir():
            try:
                if q.status(folder.name) is None and now_s - folder.stat().st_mtime > cfg.ORPHAN_GRACE_S:
                    shutil.rmtree(folder, ignore_errors=True)
                    orphans += 1
            except (OSError, ValueError):
                continue
    return {"purged": purged, "orphans": orphans, "assets_released": assets, "tasks_pruned": pruned,
            "footage_removed": footage}
