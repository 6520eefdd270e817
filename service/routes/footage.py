"""Real footage with a job: ``POST /v1/jobs/{id}/footage``, its state, and the per-frame overlays.

The upload is multipart with one file, ``frames``: a zip of real frames named
like the masks (``000000.png`` or ``000000.jpg``, optionally under
``footage/``), each the camera's size. In the request, off the event loop and
at most :data:`CHECKS_PER_KEY` at once a key, the zip's directory and every
frame's header are checked (names, duplicates, frame indices, PNG/JPEG, size:
each error a 422 naming the file), and the frames are stored as uploaded; a
worker (``worker.footage.make_overlays``) then decodes them and writes
``overlays/000000.png``. The body is bounded by ``max_body_bytes``.
"""

from __future__ import annotations

import json
import shutil
import threading
import zipfile
from collections import Counter

from fastapi import APIRouter, File, HTTPException, UploadFile, status
from fastapi.responses import FileResponse
from PIL import Image
from pydantic import BaseModel, Field
from rq.job import Callback
from starlette.concurrency import run_in_threadpool

from service.auth import CallerDep, owned_job
from service.deps import DataDirDep, QueueDep
from shadowgt import settings as limits
from shadowgt.errors import JobNotFound
from shadowgt.overlay import FOOTAGE_DIR, FOOTAGE_NAME, OBJECTS_FILE, OVERLAYS_DIR, footage_key, footage_path, overlay_path
from shadowgt.queue import JobStatus, utc_now_iso
from shadowgt.store import atomic_write
from service.schemas import BAD_BODY, WarningItem

router = APIRouter(prefix="/v1/jobs", tags=["footage"])

CHECKS_PER_KEY = 2
"""Footage uploads of one key checked at once; more answer 429."""
OVERLAYS_TIMEOUT_S = 3600
_IGNORED = ("__MACOSX/",)
_in_flight: Counter[str] = Counter()
_lock = threading.Lock()

RESPONSES = {**BAD_BODY, 404: {"description": "no job with that id"},
             401: {"description": "an API key is required (when the service has keys)"},
             409: {"description": "the job is still queued or running (overlays need its masks)"},
             413: {"description": "the upload is over max_body_bytes (SHADOWGT_MAX_BODY_BYTES)"},
             422: {"description": "not a zip, a name not like 000000.png/.jpg, a duplicate or out-of-range frame, a "
                                  "file that is not a PNG or JPEG, or a frame not the camera's size: names the file"},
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


def _invalid(msg: str, *loc) -> HTTPException:
    return HTTPException(status_code=422, detail=[{"type": "value_error", "loc": ["body", "frames", *loc], "msg": msg}])


def check_and_store(upload, job_root, frames_total: int, width_px: int, height_px: int) -> int:
    """Check the zip's names and frame headers, then store the frames; how many. Raises a 422 naming the file."""
    try:
        zf = zipfile.ZipFile(upload)
    except (zipfile.BadZipFile, OSError, ValueError, EOFError):
        raise _invalid("is not a zip file") from None
    with zf:
        members: dict[int, tuple[zipfile.ZipInfo, str]] = {}
        for info in zf.infolist():
            name = info.filename
            base = name.rsplit("/", 1)[-1]
            if info.is_dir() or any(name.startswith(p) for p in _IGNORED) or base.startswith("."):
                continue
            shown = name[:200]
            m = FOOTAGE_NAME.fullmatch(name)
            if m is None:
                raise _invalid(f"{shown!r} is not a frame name: use 000000.png or 000000.jpg (six-digit frame index)", shown)
            i = int(m.group(1))
            if i >= frames_total:
                raise _invalid(f"{shown}: the job has frames 0 to {frames_total - 1}", shown)
            if i in members:
                raise _invalid(f"frame {i} is in the zip twice ({members[i][0].filename} and {shown})", shown)
            if info.file_size > limits.MAX_FOOTAGE_MEMBER_BYTES:
                raise _invalid(f"{shown} is {info.file_size} bytes uncompressed; at most {limits.MAX_FOOTAGE_MEMBER_BYTES}",
                               shown)
            if len(members) >= limits.MAX_FOOTAGE_FRAMES:
                raise _invalid(f"more than {limits.MAX_FOOTAGE_FRAMES} frames", shown)
            members[i] = (info, shown)
        if not members:
            raise _invalid("the zip holds no frame (000000.png or 000000.jpg)")
        blobs: dict[int, tuple[bytes, str]] = {}
        for i, (info, shown) in sorted(members.items()):
            try:
                with zf.open(info) as f:
                    blob = f.read(limits.MAX_FOOTAGE_MEMBER_BYTES + 1)
            except (zipfile.BadZipFile, OSError, RuntimeError, ValueError, EOFError, NotImplementedError) as e:
                raise _invalid(f"{shown} cannot be read from the zip ({type(e).__name__})", shown) from None
            try:
                import io

                # Only the header is read here; decoding is the worker's.
                with Image.open(io.BytesIO(blob)) as im:
                    fmt, size = im.format, im.size
            except Exception as e:  # Pillow raises several types for bytes that are not an image
                raise _invalid(f"{shown} is not an image ({type(e).__name__})", shown) from None
            if fmt not in ("PNG", "JPEG"):
                raise _invalid(f"{shown} is a {fmt} image; frames must be PNG or JPEG", shown)
            if size != (width_px, height_px):
                raise _invalid(f"{shown} is {size[0]}×{size[1]} px; the camera is {width_px}×{height_px} px", shown)
            blobs[i] = (blob, "png" if fmt == "PNG" else "jpg")
    # Only a wholly valid upload replaces earlier footage and its overlays.
    for folder in (FOOTAGE_DIR, OVERLAYS_DIR):
        shutil.rmtree(job_root / folder, ignore_errors=True)
    for i, (blob, ext) in blobs.items():
        atomic_write(footage_path(job_root, i, ext), blob)
    return len(blobs)


def _state(queue, job_id: str) -> dict:
    return {k.decode(): v.decode() for k, v in queue.redis.hgetall(footage_key(job_id)).items()}


def _public(job_id: str, st: dict) -> FootageState:
    return FootageState(job_id=job_id, status=st.get("status", "queued"), frames=int(st.get("frames") or 0),
                        overlays_done=int(st.get("overlays_done") or 0), errors=json.loads(st.get("errors") or "[]"),
                        status_url=f"/v1/jobs/{job_id}/footage", created_at=st.get("created_at") or None,
                        finished_at=st.get("finished_at") or None)


@router.post("/{job_id}/footage", status_code=status.HTTP_202_ACCEPTED, response_model=FootageState, responses=RESPONSES)
async def upload_footage(job_id: str, queue: QueueDep, data: DataDirDep, owner: CallerDep,
                         frames: UploadFile = File(description="zip of real frames named like the masks: 000000.png "
                                                             "or 000000.jpg, each the camera's size")) -> FootageState:
    """Store real frames with a job and have a worker lay its cast shadows over each of them.

    Then ``GET /v1/jobs/{id}/frames/{n}/footage-overlay.png`` exists for those
    frames, and the archive holds ``footage/`` and ``overlays/``. Uploading
    again replaces the footage.
    """
    state = owned_job(queue, job_id, owner)
    if state.status in (JobStatus.queued, JobStatus.running):
        raise HTTPException(status_code=409, detail=f"the job is {state.status.value}: upload footage once it has ended")
    cam = state.request["camera"]
    with _lock:
        if _in_flight[owner] >= CHECKS_PER_KEY:
            raise HTTPException(status_code=429, detail=f"{CHECKS_PER_KEY} footage uploads of this key are being "
                                                        "checked; retry when one has answered", headers={"Retry-After": "2"})
        _in_flight[owner] += 1
    try:
        n = await run_in_threadpool(check_and_store, frames.file, data.job_store(job_id).root, state.frames_total,
                                    int(cam["width_px"]), int(cam["height_px"]))
    finally:
        with _lock:
            _in_flight[owner] -= 1
            if _in_flight[owner] <= 0:
                del _in_flight[owner]
    fields = {"status": "queued", "frames": n, "overlays_done": 0, "errors": "[]", "created_at": utc_now_iso(),
              "finished_at": ""}
    queue.redis.hset(footage_key(job_id), mapping=fields)
    queue.render_queue.enqueue("worker.footage.make_overlays", job_id, job_timeout=OVERLAYS_TIMEOUT_S,
                               result_ttl=600, failure_ttl=7 * 86400, on_failure=Callback("worker.footage.on_overlays_failure"))
    return _public(job_id, fields | {"frames": str(n)})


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
