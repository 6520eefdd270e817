"""The worker's side of footage-timed jobs: the overlay video at the job's end.

A chunk of a job timed by footage (``time: {"footage": id}``) writes each frame's
``footage/000000.jpg`` and ``overlays/000000.png`` with its masks: a kind of truth
(:mod:`shadowgt.truth.overlay`), whose bytes count to the key with the frame's. The chunk that
finishes the job enqueues
:func:`make_overlay_video`, which encodes the overlays into ``overlay.mp4`` (H.264, one video frame
a job frame, at :func:`shadowgt.footage.overlays.default_fps`). Its state is the Redis hash
``shadowgt:job:<id>:video`` (:func:`video_key`): ``status`` (queued, running, finished, failed),
``fps``, ``frames``, ``error``, ``finished_at``. ``GET /v1/jobs/{id}/overlay.mp4`` serves it.
"""

from __future__ import annotations

import logging

import redis
from rq.job import Callback

from shadowgt.errors import StorageError
from shadowgt.footage.overlays import VIDEO_FILE, default_fps, video_key, write_overlay_video
from shadowgt.footage.reference import FootageRef
from shadowgt.footage.store import FootageNotFound, FootageStore
from shadowgt.request import JobRequest, TimeFootage
from shadowgt.quota import charge_job
from shadowgt.queue import utc_now_iso
from shadowgt.settings import get_settings
from shadowgt.store import DataDir
from shadowgt.timeline import Timeline

log = logging.getLogger("shadowgt.footage")

VIDEO_TIMEOUT_S = 6 * 3600
"""RQ's limit for one overlay video (an encode of 100,000 1080p frames takes about 2 h on one core)."""


def footage_ref(connection: redis.Redis, request: JobRequest) -> FootageRef | None:
    """The stored footage of a footage-timed request (None when timed otherwise, or when it is gone)."""
    if not isinstance(request.time, TimeFootage):
        return None
    store = FootageStore(connection, get_settings().data_dir)
    try:
        return FootageRef(store.info(request.time.footage), store.source(request.time.footage), request.time.footage)
    except (FootageNotFound, StorageError) as e:
        log.warning("the footage %s of a footage-timed job is gone (%s): no overlays", request.time.footage, e)
        return None


def enqueue_video(queue, job_id: str) -> None:
    """Put :func:`make_overlay_video` on the render queue for a footage-timed job that has ended."""
    queue.redis.hset(video_key(job_id), mapping={"status": "queued", "error": "", "finished_at": ""})
    queue.render_queue.enqueue("worker.footage_timed.make_overlay_video", job_id, job_timeout=VIDEO_TIMEOUT_S,
                               result_ttl=600, failure_ttl=7 * 86400,
                               on_failure=Callback("worker.footage_timed.on_video_failure"))


def make_overlay_video(job_id: str) -> dict:
    """RQ entry point: encode a footage-timed job's overlays into ``overlay.mp4``."""
    from rq import get_current_job

    current = get_current_job()
    conn = current.connection if current is not None else redis.Redis.from_url(get_settings().redis_url)
    conn.hset(video_key(job_id), "status", "running")
    try:
        store = DataDir(get_settings().data_dir).job_store(job_id)
        request = JobRequest.model_validate_json(store.request_path.read_text(encoding="utf-8"))
        timeline = Timeline(store, request.location, request)
        ref = footage_ref(conn, request)
        numbers = timeline.footage_frames()
        fps = default_fps(ref.info.pts_s[numbers]) if ref is not None and len(numbers) else 30.0
        cam = request.camera
        path = write_overlay_video(store.root, len(timeline), (cam.width_px, cam.height_px), fps)
        charge_job(conn, job_id, path.stat().st_size)
    except Exception as e:  # the person waiting needs the reason, not a status stuck at running
        log.exception("the overlay video of job %s failed", job_id)
        conn.hset(video_key(job_id), mapping={"status": "failed", "error": f"{type(e).__name__}: {e}"[:2000],
                                              "finished_at": utc_now_iso()})
        return {"failed": str(e)}
    conn.hset(video_key(job_id), mapping={"status": "finished", "fps": repr(fps), "frames": len(timeline),
                                          "finished_at": utc_now_iso(), "file": VIDEO_FILE})
    return {"frames": len(timeline), "fps": fps}


def on_video_failure(job, connection, exc_type, exc_value, traceback) -> None:
    """RQ failure callback (a timeout or a killed work horse): mark the video failed."""
    connection.hset(video_key(job.args[0]), mapping={"status": "failed", "finished_at": utc_now_iso(),
                                                     "error": f"{exc_type.__name__}: {exc_value}"[:2000]})
