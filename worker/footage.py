"""RQ entry points for real footage: overlays of a job's shadows on its uploaded frames, and the objects' silhouette.

``POST /v1/jobs/{id}/footage`` checks the zip's names and the frames' headers,
stores the frames under the job's ``footage/`` as a new generation
(:mod:`shadowgt.footage`) and enqueues :func:`make_overlays` for it, which
decodes each frame (the heavy part) and writes ``overlays/000000.png``
(:func:`shadowgt.overlay.footage_overlay`), counting each file's bytes against
the job's key. State in Redis, hash ``shadowgt:job:<id>:footage``
(:func:`shadowgt.overlay.footage_key`): ``status`` (queued, running, finished, failed),
``frames``, ``overlays_done``, ``errors`` (JSON ``[{"loc", "msg"}]``: a frame
that cannot be decoded, a frame without a rendered mask), ``created_at``,
``finished_at``, ``generation``, ``bytes``. A task whose generation was
replaced stops at its next frame and writes no state.
"""

from __future__ import annotations

import json
import logging
import shutil
import tempfile
from pathlib import Path

import numpy as np
import redis
from PIL import Image

from shadowgt.footage import uploads as ft
from shadowgt.mask import encode_png, read_mask_png
from shadowgt.overlay import (FOOTAGE_DIR, FOOTAGE_NAME, OBJECTS_FILE, footage_overlay, objects_request,
                              objects_silhouette, overlay_path)
from shadowgt.queue import utc_now_iso
from shadowgt.settings import get_settings
from shadowgt.store import DataDir, FileKind, FrameStore, atomic_write

log = logging.getLogger("shadowgt.footage")

OBJECTS_SUN = (180.0, 45.0)
"""(scene azimuth, elevation) of the sun in the silhouette render: any sun above the horizon would do."""


def _connection() -> redis.Redis:
    from rq import get_current_job

    job = get_current_job()
    return job.connection if job is not None else redis.Redis.from_url(get_settings().redis_url)


def render_objects_mask(request_json: dict, work_dir: Path | str) -> np.ndarray:
    """Where the request's objects are seen: ``(H, W)`` bool, from one render of
    :func:`shadowgt.overlay.objects_request` (ground black, objects red)."""
    from shadowgt.request import JobRequest
    from shadowgt.pipeline import FrameRenderer, FrameStatus
    from shadowgt.plan import FramePlan
    from shadowgt.povray import PovrayRunner

    s = get_settings()
    request = JobRequest.model_validate(objects_request(request_json))
    store = FrameStore(work_dir)
    renderer = FrameRenderer(request, FramePlan.for_known_suns([OBJECTS_SUN]), store,
                             runner=PovrayRunner(povray=s.povray, timeout_s=s.povray_timeout_s), processes=1)
    [result] = renderer.render([0])
    if result.status is not FrameStatus.done:
        raise RuntimeError(f"the objects' silhouette could not be rendered: {result.error}")
    with Image.open(store.frame_path(FileKind.image, 0)) as im:
        return objects_silhouette(np.asarray(im.convert("RGB")))


def decode_frame(path: Path | str) -> np.ndarray:
    """A footage frame as ``(H, W, 3)`` uint8 (grey, palette and alpha images converted)."""
    with Image.open(path) as im:
        im.load()
        return np.asarray(im.convert("RGB"))


def backdrop_overlay(backdrop_path: Path | str, shadow_mask: np.ndarray, objects: np.ndarray) -> np.ndarray:
    """A preview's backdrop (the camera's size) shrunk to the mask's size, shadows tinted, objects outlined."""
    h, w = shadow_mask.shape
    with Image.open(backdrop_path) as im:
        im = im.convert("RGB")
        if im.size != (w, h):
            im = im.resize((w, h), Image.Resampling.LANCZOS)
        frame = np.asarray(im)
    return footage_overlay(frame, shadow_mask, objects)


def _written(conn: redis.Redis, job_id: str, gen: int | None, path: Path) -> bool:
    """Count a file just written against the job's key, unless upload ``gen`` was replaced meanwhile:
    then the file belongs to no upload and goes. Whether it counted."""
    if ft.charge_if_current(conn, job_id, gen, path.stat().st_size):
        return True
    path.unlink(missing_ok=True)
    return False


def make_overlays(job_id: str, generation: int | None = None) -> dict:
    """RQ entry point: decode the job's stored footage and write one overlay per frame.

    ``generation`` is the upload this task serves (:mod:`shadowgt.footage`): once a newer upload
    replaced it, the task stops at its next frame and leaves the state to the newer one's task
    (None, a task queued before generations: always current)."""
    from worker.jobs import load_job_request

    conn = _connection()
    s = get_settings()
    store = DataDir(s.data_dir).job_store(job_id)
    superseded = {"superseded": True}
    if not ft.set_state_if_current(conn, job_id, generation, status="running", started_at=utc_now_iso()):
        return superseded
    errors: list[dict] = []
    done = 0
    try:
        request_json = load_job_request(job_id).model_dump(mode="json")
        frames = sorted((store.root / FOOTAGE_DIR).iterdir()) if (store.root / FOOTAGE_DIR).is_dir() else []
        work = Path(tempfile.mkdtemp(prefix=".objects-", dir=store.root))
        try:
            objects = render_objects_mask(request_json, work)
        finally:
            shutil.rmtree(work, ignore_errors=True)
        if not ft.is_current(conn, job_id, generation):
            return superseded
        atomic_write(store.root / OBJECTS_FILE, encode_png(objects.astype(np.uint8) * 255))
        if not _written(conn, job_id, generation, store.root / OBJECTS_FILE):
            return superseded
        for path in frames:
            m = FOOTAGE_NAME.fullmatch(path.name)
            if m is None:
                continue
            if not ft.is_current(conn, job_id, generation):
                log.info("footage of job %s: upload %s was replaced; its overlays stop", job_id, generation)
                return superseded
            i = int(m.group(1))
            mask_file = store.frame_path(FileKind.mask, i)
            if not mask_file.is_file():
                errors.append({"loc": ["frames", path.name], "msg": f"frame {i} has no rendered mask (not done)"})
                continue
            try:
                frame = decode_frame(path)
            except Exception as e:  # Pillow raises many types on a corrupt frame: that frame has no overlay
                errors.append({"loc": ["frames", path.name], "msg": f"cannot be decoded ({type(e).__name__})"})
                continue
            mask = read_mask_png(mask_file)
            if frame.shape[:2] != mask.shape:
                errors.append({"loc": ["frames", path.name], "msg": "differs in size from the frame's mask"})
                continue
            atomic_write(overlay_path(store.root, i), encode_png(footage_overlay(frame, mask, objects)))
            if not _written(conn, job_id, generation, overlay_path(store.root, i)):
                return superseded
            done += 1
            if done % 24 == 0:
                ft.set_state_if_current(conn, job_id, generation, overlays_done=done)
        ft.set_state_if_current(conn, job_id, generation, status="finished", overlays_done=done,
                                errors=json.dumps(errors[:1000]), finished_at=utc_now_iso())
        return {"overlays": done, "errors": len(errors)}
    except Exception as e:  # the person waiting needs the reason, not a status stuck at running
        log.exception("footage overlays of job %s failed", job_id)
        ft.set_state_if_current(conn, job_id, generation, status="failed", overlays_done=done,
                                errors=json.dumps(errors[:1000] + [{"loc": ["frames"],
                                                                    "msg": f"{type(e).__name__}: {e}"[:2000]}]),
                                finished_at=utc_now_iso())
        return {"failed": str(e)}


def on_overlays_failure(job, connection, exc_type, exc_value, traceback) -> None:
    """RQ failure callback (a timeout or a killed work horse): mark the footage failed, unless a newer
    upload replaced the one the task served."""
    gen = job.args[1] if len(job.args) > 1 else None
    ft.set_state_if_current(connection, job.args[0], gen, status="failed", finished_at=utc_now_iso(),
                            errors=json.dumps([{"loc": ["frames"], "msg": f"{exc_type.__name__}: {exc_value}"[:2000]}]))
