"""Real footage with a job: ``POST /v1/jobs/{id}/footage``, its state, and the per-frame overlays.

The upload is multipart with one file, ``frames``: a zip of real frames named
like the masks (``000000.png`` or ``000000.jpg``, optionally under
``footage/``), each the camera's size. In the request, off the event loop, at
most :data:`CHECKS_PER_KEY` at once a key and one at a time a job, the zip's
directory is checked against the zip rules of :mod:`shadowgt.archive` (a zip
bomb: a member over 200:1 or the frames over 256 MiB in all) and the names;
the key's quota and the free disk are checked against what the frames inflate
to (507); then each frame is streamed to a staging folder one at a time and its
header checked from the file (each error a 422 naming the file), and the staged
frames are swapped into place as a new generation (:mod:`shadowgt.footage`): a
refused or failed upload leaves the previous footage, its overlays and its
state as they were. A worker (``worker.footage.make_overlays``) then decodes
them and writes ``overlays/000000.png``. The body is bounded by ``max_body_bytes``.
"""

from __future__ import annotations

import json
import shutil
import threading
from collections import Counter

from fastapi import APIRouter, File, HTTPException, UploadFile, status
from fastapi.responses import FileResponse
from pydantic import BaseModel, Field
from rq.job import Callback
from starlette.concurrency import run_in_threadpool

from service.auth import CallerDep, owned_job
from service.deps import DataDirDep, QueueDep, SettingsDep
from service.responses import STORAGE
from shadowgt import archive
from shadowgt.footage import uploads as ft
from shadowgt.errors import JobNotFound
from shadowgt.overlay import OBJECTS_FILE, footage_key, overlay_path
from shadowgt.queue import JobStatus, utc_now_iso
from shadowgt.quota import check_room, writing
from shadowgt.settings import Settings
from service.schemas import BAD_BODY, WarningItem

router = APIRouter(prefix="/v1/jobs", tags=["footage"])

CHECKS_PER_KEY = 2
"""Footage uploads of one key checked at once; more answer 429."""
OVERLAYS_TIMEOUT_S = 3600
_in_flight: Counter[str] = Counter()
_lock = threading.Lock()

RESPONSES = {**BAD_BODY, **STORAGE, 404: {"description": "no job with that id"},
             401: {"description": "an API key is required (when the service has keys)"},
             409: {"description": "the job is still queued or running (overlays need its masks), or another footage "
                                  "upload of this job is being stored"},
             413: {"description": "the upload is over max_body_bytes (SHADOWGT_MAX_BODY_BYTES)"},
             422: {"description": "not a zip, a zip bomb (a frame inflating over 200:1, the frames over 256 MiB "
                                  "uncompressed, a frame over 64 MiB), a name not like 000000.png/.jpg, a duplicate "
                                  "or out-of-range frame, a file that is not a PNG or JPEG, or a frame not the "
                                  "camera's size: names the file"},
             429: {"description": f"this key already has {CHECKS_PER_KEY} footage uploads being checked"}}


class FootageState(BaseModel):
    job_id: str
    status: str = Field(description="queued | running | finished | failed (the overlays)")
    frames: int = Field(description="real frames stored with the job")
    overlays_done: int
    errors: list[WarningItem] = Field(description="frames that got no overlay, and why")
    status_url: str
    created_at: str | None = None
    finished_at: str | None = None
    generation: int | None = Field(None, description="1 for the job's first footage upload, one more for each "
                                                     "upload that replaced it")


def _invalid(e: archive.ArchiveError) -> HTTPException:
    loc = ["body", "frames"] + ([] if e.name in ("", ft.LABEL) else [e.name])
    msg = e.msg if e.name in ("", ft.LABEL) or e.name in e.msg else f"{e.name}: {e.msg}"
    return HTTPException(status_code=422, detail=[{"type": "value_error", "loc": loc, "msg": msg}])


def check_and_store(upload, queue, job_id: str, job_root, owner: str, settings: Settings, frames_total: int,
                    width_px: int, height_px: int) -> tuple[int, int]:
    """Check the zip, stage its frames and swap them in as the job's footage: (frames, generation).

    Raises FootageError (a 422 naming the file), InsufficientStorage (507) or FootageBusy (409);
    whatever it raises, the job's earlier footage, overlays and state are as they were."""
    size = archive.archive_size(upload)
    try:
        zf = archive.open_zip(upload, ft.LABEL)
    except archive.ArchiveError as e:
        raise ft.FootageError(e.name, e.msg) from None
    with zf, ft.upload_lock(queue.redis, job_id):
        members = ft.footage_members(zf, frames_total, size)
        incoming = sum(info.file_size for info in members.values())
        before = int(queue.redis.hget(footage_key(job_id), "bytes") or 0)
        check_room(queue.redis, owner, settings.data_dir, quota_bytes=settings.quota_bytes_per_key,
                   min_free_disk_bytes=settings.min_free_disk_bytes, incoming_bytes=incoming, freed_bytes=before,
                   what="this footage")
        ft.remove_leftovers(job_root)
        with writing("the footage"):
            staging = ft.new_staging(job_root)
            try:
                nbytes = ft.stage_footage(zf, members, staging, width_px, height_px)
                trash, undo = ft.swap_into_place(job_root, staging)
            except BaseException:
                shutil.rmtree(staging, ignore_errors=True)
                raise
        try:
            gen = ft.commit_state(queue.redis, job_id, nbytes, status="queued", frames=len(members), overlays_done=0,
                                  errors="[]", created_at=utc_now_iso(), finished_at="")
        except BaseException:
            undo()
            shutil.rmtree(staging, ignore_errors=True)
            raise
        shutil.rmtree(trash, ignore_errors=True)
    return len(members), gen


def _state(queue, job_id: str) -> dict:
    return {k.decode(): v.decode() for k, v in queue.redis.hgetall(footage_key(job_id)).items()}


def _public(job_id: str, st: dict) -> FootageState:
    return FootageState(job_id=job_id, status=st.get("status", "queued"), frames=int(st.get("frames") or 0),
                        overlays_done=int(st.get("overlays_done") or 0), errors=json.loads(st.get("errors") or "[]"),
                        status_url=f"/v1/jobs/{job_id}/footage", created_at=st.get("created_at") or None,
                        finished_at=st.get("finished_at") or None,
                        generation=int(st["generation"]) if st.get("generation") else None)


@router.post("/{job_id}/footage", status_code=status.HTTP_202_ACCEPTED, response_model=FootageState, responses=RESPONSES)
async def upload_footage(job_id: str, queue: QueueDep, data: DataDirDep, owner: CallerDep, settings: SettingsDep,
                         frames: UploadFile = File(description="zip of real frames named like the masks: 000000.png "
                                                             "or 000000.jpg, each the camera's size")) -> FootageState:
    """Store real frames with a job and have a worker lay its cast shadows over each of them.

    Then ``GET /v1/jobs/{id}/frames/{n}/footage-overlay.png`` exists for those
    frames, and the archive holds ``footage/`` and ``overlays/``. Uploading
    again replaces the footage (and its overlays) once the new upload is wholly
    stored; an upload that is refused leaves the earlier one as it was.
    """
    state = await run_in_threadpool(owned_job, queue, job_id, owner)
    if state.status in (JobStatus.queued, JobStatus.running):
        raise HTTPException(status_code=409, detail=f"the job is {state.status.value}: upload footage once it has ended")
    cam = state.request["camera"]
    with _lock:
        if _in_flight[owner] >= CHECKS_PER_KEY:
            raise HTTPException(status_code=429, detail=f"{CHECKS_PER_KEY} footage uploads of this key are being "
                                                        "checked; retry when one has answered", headers={"Retry-After": "2"})
        _in_flight[owner] += 1
    try:
        n, gen = await run_in_threadpool(check_and_store, frames.file, queue, job_id, data.job_store(job_id).root, owner,
                                         settings, state.frames_total, int(cam["width_px"]), int(cam["height_px"]))
    except ft.FootageError as e:
        raise _invalid(e) from None
    except ft.FootageBusy as e:
        raise HTTPException(status_code=409, detail=str(e), headers={"Retry-After": "2"}) from None
    finally:
        with _lock:
            _in_flight[owner] -= 1
            if _in_flight[owner] <= 0:
                del _in_flight[owner]
    queue.render_queue.enqueue("worker.footage.make_overlays", job_id, gen, job_timeout=OVERLAYS_TIMEOUT_S,
                               result_ttl=600, failure_ttl=7 * 86400, on_failure=Callback("worker.footage.on_overlays_failure"))
    return _public(job_id, _state(queue, job_id))


@router.get("/{job_id}/footage", response_model=FootageState, responses={404: RESPONSES[404], 401: RESPONSES[401]})
def footage_state(job_id: str, queue: QueueDep, owner: CallerDep) -> FootageState:
    """Whether the overlays of the job's footage are made, and which frames got none."""
    owned_job(queue, job_id, owner)
    st = _state(queue, job_id)
    if not st:
        raise JobNotFound("no footage uploaded for this job")
    return _public(job_id, st)


@router.get("/{job_id}/frames/{index}/footage-overlay.png", response_class=FileResponse,
            responses={404: {"description": "no job, or no overlay for that frame (yet)"},
                       200: {"content": {"image/png": {}}, "description": "the real frame, cast shadows tinted and "
                                                                          "outlined, objects outlined"}})
def footage_overlay_file(job_id: str, index: int, queue: QueueDep, data: DataDirDep, owner: CallerDep):
    """Frame ``index``'s footage with the rendered cast shadows tinted and the objects' outlines drawn."""
    owned_job(queue, job_id, owner)
    if index < 0:
        raise JobNotFound("no such frame")
    path = overlay_path(data.job_store(job_id).root, index)
    if not path.is_file():
        raise JobNotFound("no overlay for this frame (no footage, or not made yet)")
    return FileResponse(path, media_type="image/png")


@router.get("/{job_id}/objects.png", response_class=FileResponse,
            responses={404: {"description": "no job, or no footage processed yet"},
                       200: {"content": {"image/png": {}}, "description": "255 where an object is seen"}})
def objects_file(job_id: str, queue: QueueDep, data: DataDirDep, owner: CallerDep):
    """Where the scene's objects are seen (made with the footage overlays)."""
    owned_job(queue, job_id, owner)
    path = data.job_store(job_id).root / OBJECTS_FILE
    if not path.is_file():
        raise JobNotFound("not made yet")
    return FileResponse(path, media_type="image/png")
